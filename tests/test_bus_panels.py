"""city_bus(panels=True): the shell-panel variant of the city bus.

Fast: the mesh counts of the paper's model, the mass, centre of mass and inertia tensor from
the assembled mass matrix against Table 2, the mount and output nodes. Slow: the number of
modes below 60 Hz (the paper: 270).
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
    assert frame.n_shells > 8000 and frame.n_beams > 0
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
    # Products: xz and yz as Table 2 (the solve leaves out only the sections' rotary inertia,
    # which has no products in these axes); xy is not matched, the tensor as a whole is.
    for (a, b), key in (((0, 2), "xz"), ((1, 2), "yz")):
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


@pytest.mark.slow
def test_panel_bus_has_about_the_papers_270_modes_below_60_hz(city_bus_cache):
    basis = city_bus_cache[0].basis                      # the default bus: this one
    assert city_bus_cache[0].frame.n_shells > 0
    n = int(((basis.frequencies <= 60.0) & ~basis.residual).sum())
    assert 243 <= n <= 297
