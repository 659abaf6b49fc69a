"""city_bus(): the shell-panel bus (the default), and the beam bus it keeps apart.

Fast: the mesh counts of the paper's model, the mass, centre of mass and inertia tensor from
the assembled mass matrix against Table 2, the seats and door pillars where the docstring puts
them, the mount and output nodes; the beam bus's own counts and mass. Slow: the number of modes
below 60 Hz (the paper: 270), and the beam bus's basis.
"""

import numpy as np
import pytest

import ptcoupling as ptc
from ptcoupling.examples import bus as bus_module

TABLE2 = {"mass": 8008.0, "ixx": 12253.0, "iyy": 119154.0, "izz": 117990.0}
#: Table 2's products of inertia ∫xy dm, ∫xz dm, ∫yz dm (the tensor's entries are their negatives).
TABLE2_PRODUCTS = {"xy": -1781.0, "xz": 2.0, "yz": -66.0}


@pytest.fixture(scope="module")
def built():
    return bus_module._build_panel_frame()


def rigid_motions(frame, centre):
    """(n_dofs, 6): unit translations along x, y, z, then unit rotations about axes through ``centre``."""
    xyz = frame.coordinates - centre
    r = np.zeros((frame.n_dofs, 6))
    for a in range(3):
        r[a::6, a] = 1.0
        axis = np.zeros(3)
        axis[a] = 1.0
        u = np.cross(axis, xyz)              # θ × (r - c)
        for c in range(3):
            r[c::6, 3 + a] = u[:, c]
        r[3 + a::6, 3 + a] = 1.0
    return r


def test_panel_bus_counts(built):
    frame, _ = built
    assert frame.n_nodes == 10691
    assert frame.n_dofs == 64146
    assert frame.n_elements == 11885
    assert (frame.n_beams, frame.n_shells, len(frame._masses)) == (3440, 8400, 41)
    assert frame.n_beams + frame.n_shells + len(frame._masses) + len(frame._springs) == 11885
    assert len(frame._springs) == 4
    xyz = frame.coordinates
    assert xyz[:, 0].min() == pytest.approx(-6.0) and xyz[:, 0].max() == pytest.approx(6.0)


def test_panel_bus_mass_centre_and_inertia_from_the_mass_matrix(built):
    frame, _ = built
    mass, centre = frame.total_mass()
    assert mass == pytest.approx(TABLE2["mass"], rel=1e-9)
    assert np.abs(centre).max() < 1e-9
    _, m, _ = frame.matrices()
    r = rigid_motions(frame, centre)
    rigid = r.T @ (m @ r)
    # Translations: the mass on every axis, no static moment about the CG.
    assert np.diag(rigid)[:3] == pytest.approx([mass] * 3, rel=1e-9)
    assert np.abs(rigid[:3, 3:]).max() < 1e-6 * mass
    inertia = rigid[3:, 3:]
    for a, key in enumerate(("ixx", "iyy", "izz")):
        assert inertia[a, a] == pytest.approx(TABLE2[key], rel=0.03), key
    # Products as Table 2 (the mass solve leaves out only the sections' rotary inertia, which
    # has no products in these axes), so the whole tensor is Table 2's to within 3 %.
    for (a, b), key in (((0, 1), "xy"), ((0, 2), "xz"), ((1, 2), "yz")):
        assert -inertia[a, b] == pytest.approx(TABLE2_PRODUCTS[key], abs=1.0), key
    table = np.diag([TABLE2["ixx"], TABLE2["iyy"], TABLE2["izz"]])
    for (a, b), key in (((0, 1), "xy"), ((0, 2), "xz"), ((1, 2), "yz")):
        table[a, b] = table[b, a] = -TABLE2_PRODUCTS[key]
    assert np.linalg.norm(inertia - table) <= 0.03 * np.linalg.norm(table)


def test_panel_bus_mounts_suspension_and_output(built):
    frame, info = built
    xyz = frame.coordinates
    for node, position in zip(info["mount_nodes"], bus_module.MOUNT_POSITIONS):
        assert np.array_equal(xyz[frame.index(node)], np.array(position))
    for node, (position, _) in zip(info["suspension_nodes"], bus_module.SUSPENSION):
        assert np.array_equal(xyz[frame.index(node)], np.array(position))
    driver = xyz[frame.index(info["driver_node"])]
    assert driver[2] == pytest.approx(bus_module.FLOOR_Z)
    assert np.linalg.norm(driver - np.array(bus_module.DRIVER_SEAT)) < 0.1
    assert frame.has_dampers


def test_panel_bus_keeps_the_beam_bus_apart(built):
    frame, info = built
    beam, beam_info = bus_module._build_frame()
    assert beam.n_shells == 0 and beam.n_nodes == frame.n_nodes
    dofs = bus_module._residual_dofs(info)
    assert (bus_module._model_hash(frame, 90.0, dofs, panels=True)
            != bus_module._model_hash(frame, 90.0, dofs))
    with pytest.raises(ptc.InputError):
        ptc.examples.city_bus(panels="yes")


def beam_pairs(frame):
    """Every beam as a set of its two node coordinates (rounded to the mm)."""
    xyz = frame.coordinates
    out = set()
    for pairs, *_ in frame._beams:
        for a, b in frame.index(pairs, "pairs"):
            out.add(frozenset((tuple(np.round(xyz[a], 3)), tuple(np.round(xyz[b], 3)))))
    return out


def test_panel_bus_seats_and_door_pillars(built):
    """Seats: a lumped mass at each hoop ring but the end ones, on a post from the floor
    cross-member and an arm to the skirt pillar, none in the middle of a door; door pillars at
    the door edges the hoops miss, floor to waist in two elements."""
    frame, _ = built
    xyz = frame.coordinates
    z_seat = bus_module.PANEL_SEAT_Z
    seats = [xyz[frame.index(node)] for node, _, _ in frame._masses
             if np.isclose(xyz[frame.index(node)][2], z_seat) and np.isclose(abs(xyz[frame.index(node)][1]), 0.75)]
    hoops = -6.0 + 0.5 * np.array(bus_module.PANEL_HOOP_RINGS[1:-1])
    left = sorted(p[0] for p in seats if p[1] < 0)
    right = sorted(p[0] for p in seats if p[1] > 0)
    np.testing.assert_allclose(left, hoops)
    door_middles = [-6.0 + 0.5 * k for k in (2, 13, 20)]          # rings inside a door
    np.testing.assert_allclose(right, [x for x in hoops if not np.isclose(door_middles, x).any()])
    pairs = beam_pairs(frame)
    for x, y in [(x, -0.75) for x in left] + [(x, 0.75) for x in right]:
        seat, foot, wall = (x, y, z_seat), (x, y, bus_module.FLOOR_Z), (x, np.sign(y) * 1.25, z_seat)
        mid_post = (x, y, round((z_seat + bus_module.FLOOR_Z) / 2, 3))
        mid_arm = (x, round(y + np.sign(y) * 0.25, 3), z_seat)
        for a, b in ((foot, mid_post), (mid_post, seat), (seat, mid_arm), (mid_arm, wall)):
            key = frozenset((tuple(np.round(a, 3)), tuple(np.round(b, 3))))
            assert key in pairs, (a, b)
        # The post's foot is on the floor cross-member of the hoop.
        assert frozenset(((x, round(y + 0.1, 3), -0.75), (x, y, -0.75))) in pairs or \
            frozenset(((x, round(y - 0.1, 3), -0.75), (x, y, -0.75))) in pairs
    z_mid = round((bus_module.FLOOR_Z + bus_module.WAIST_Z) / 2, 3)
    for x in (-5.5, -4.5, 3.5, 4.5):
        for a, b in (((x, 1.25, -0.75), (x, 1.25, z_mid)), ((x, 1.25, z_mid), (x, 1.25, 0.1))):
            assert frozenset((a, b)) in pairs, (a, b)


def test_beam_bus_counts_and_mass():
    frame, _ = bus_module._build_frame()
    assert (frame.n_nodes, frame.n_beams, frame.n_shells, len(frame._masses), len(frame._springs)) == \
        (10691, 11332, 0, 549, 4)
    mass, centre = frame.total_mass()
    assert mass == pytest.approx(8008.0, rel=1e-9) and np.abs(centre).max() < 1e-9


@pytest.mark.slow
def test_panel_bus_has_about_the_papers_270_modes_below_60_hz(city_bus_cache):
    basis = city_bus_cache[0].basis                      # the default bus: this one
    assert city_bus_cache[0].frame.n_shells > 0
    n = int(((basis.frequencies <= 60.0) & ~basis.residual).sum())
    assert 243 <= n <= 297


@pytest.mark.slow
def test_beam_bus_basis_has_its_own_cache_file_and_no_frame_energy(tmp_path, monkeypatch):
    monkeypatch.setenv("PTCOUPLING_CACHE", str(tmp_path))
    bus = ptc.examples.city_bus(panels=False, progress=False)
    assert bus.frame.n_shells == 0 and not bus.details["cached"]
    assert [p.name.split("-")[0] for p in tmp_path.glob("*.npz")] == ["city_bus"]
    basis = bus.basis
    assert basis.frame_energy is None and basis.n_residual == 14
    # Its modes are eigenvectors of its own model (residual below 1e-5 of K φ).
    k, m, _ = bus.frame.matrices()
    phi = basis.shapes[:, ~basis.residual]
    lam = basis.omega[~basis.residual] ** 2
    res = np.linalg.norm(k @ phi - (m @ phi) * lam, axis=0) / np.linalg.norm(k @ phi, axis=0).clip(1e-300)
    assert res[basis.frequencies[~basis.residual] > 0.5].max() < 1e-5
    assert bus.details["bounce"][1] < 3.0 and bus.details["pitch"][1] < 3.0
    with pytest.raises(ptc.InputError, match="frame"):
        basis.select(band=(0.0, 60.0), count=50, criterion="global")
