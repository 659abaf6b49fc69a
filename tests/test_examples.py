"""The worked examples (ptcoupling.examples) against independent computations.

beam_validation: the modal solution on the full dense basis equals the physical solution of
``fe.direct_response``; truncated bases converge to it; the Neumann partial sums converge where
ρ(D) < 1 and grow where ρ(D) > 1.

city_bus: mesh counts, mass and centre of mass from the assembled mass matrix, the suspension
bounce and pitch modes recognised by their shapes, and the on-disk cache (bitwise round trip,
a corrupted file rebuilt). The bus modal extraction takes one to three minutes; it runs once.
"""

import doctest
from pathlib import Path

import numpy as np
import pytest

import ptcoupling as ptc
from ptcoupling.examples import _example as example_module
from ptcoupling.examples import beam as beam_module
from ptcoupling.examples import bus as bus_module


def relative(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


# --------------------------------------------------------------------------------------------
# beam_validation
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def beam_full():
    return ptc.examples.beam_validation(max_frequency=None)


@pytest.fixture(scope="module")
def beam_direct(beam_full):
    f = np.linspace(1.0, 100.0, 45)
    return f, beam_full.direct_response(f, progress=False)


def test_beam_is_small_and_keeps_every_mode_below_its_cutoff():
    case = ptc.examples.beam_validation()
    assert case.frame.n_dofs <= 1500
    assert case.basis.frequencies[-1] <= beam_module.DEFAULT_MAX_FREQUENCY
    # The truncation keeps every mode up to the cutoff: the next one of the full basis is above.
    full = ptc.examples.beam_validation(max_frequency=None)
    assert full.basis.n_modes == full.frame.n_dofs
    assert full.basis.frequencies[case.basis.n_modes] > beam_module.DEFAULT_MAX_FREQUENCY
    assert isinstance(case.model(), ptc.CoupledModel)


def test_beam_full_basis_equals_direct_solution(beam_full, beam_direct):
    f, direct = beam_direct
    modal = beam_full.frequency_response(f)
    assert relative(modal.outputs, direct.outputs) <= 1e-8
    assert relative(modal.powertrain, direct.powertrain) <= 1e-8
    assert relative(modal.mount_forces, direct.mount_forces) <= 1e-8


def test_beam_truncated_bases_converge_to_direct(beam_full, beam_direct):
    f, direct = beam_direct
    errors = []
    for cutoff in (80.0, 300.0, 1500.0):
        case = ptc.examples.beam_validation(max_frequency=cutoff)
        assert case.basis.n_modes < beam_full.basis.n_modes
        errors.append(relative(case.frequency_response(f).outputs, direct.outputs))
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 1e-2


def test_beam_neumann_converges_in_weak_and_diverges_in_strong_coupling():
    case = ptc.examples.beam_validation()
    model = case.model()
    f = case.frequencies
    rho = model.spectral_radius(f)
    # The default sweep has both regimes.
    assert (rho < 1).any() and (rho > 1).any()
    low, high = f < 5.0, f > 40.0             # the two weak bands: below ~5 Hz, above ~39 Hz
    weak = np.array([f[low][np.argmin(rho[low])], f[high][np.argmin(rho[high])]])
    strong = f[np.argmax(rho)][None]
    radius = model.spectral_radius(np.concatenate([weak, strong]))
    assert radius[0] < 1 and radius[1] < 0.1 and radius[2] > 2
    probe = np.concatenate([weak, strong])
    exact = model.frequency_response(probe, powertrain_load=case.powertrain_load, outputs=case.outputs)
    errors = []
    for order in (2, 6, 12, 24, 48):
        partial = model.frequency_response(probe, powertrain_load=case.powertrain_load, outputs=case.outputs,
                                           method="neumann", order=order)
        errors.append(np.abs(partial.outputs - exact.outputs)[:, 0] / np.abs(exact.outputs[:, 0]))
    errors = np.array(errors)                 # (orders, frequencies)
    assert ((np.diff(errors[:, :2], axis=0) < 0) | (errors[1:, :2] < 1e-13)).all()
    # The error shrinks like ρ^K: slowly at ρ ≈ 0.9, to round-off at ρ < 0.1.
    assert errors[-1, 0] < 0.1 * errors[0, 0] and errors[-1, 0] < 2 * radius[0] ** 48
    assert errors[-1, 1] < 1e-10
    assert (np.diff(errors[:, 2]) > 0).all() and errors[-1, 2] > 1e6


def test_beam_bad_arguments():
    with pytest.raises(ptc.InputError, match="max_frequency"):
        ptc.examples.beam_validation(max_frequency=-1.0)
    with pytest.raises(ptc.InputError, match="count"):
        ptc.examples.beam_validation(count=0)


@pytest.mark.parametrize("module", [beam_module, bus_module, example_module], ids=lambda m: m.__name__)
def test_examples_docstrings_run(module):
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


# --------------------------------------------------------------------------------------------
# city_bus (slow: the modal extraction of 64 146 DOF)
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def bus(city_bus_cache):
    """(built, loaded, cache folder): the first call built and saved, the second loaded."""
    return city_bus_cache


def rigid_translation(frame, axis):
    r = np.zeros(frame.n_dofs)
    r[axis::6] = 1.0
    return r


@pytest.mark.slow
def test_bus_mesh_counts(bus):
    frame = bus[0].frame
    assert frame.n_nodes == 10691
    assert frame.n_dofs == 64146
    assert frame.n_elements == 11885
    xyz = frame.coordinates
    assert xyz[:, 0].min() == pytest.approx(-6.0) and xyz[:, 0].max() == pytest.approx(6.0)


@pytest.mark.slow
def test_bus_mass_and_centre_of_mass_from_the_mass_matrix(bus):
    frame = bus[0].frame
    _, m, _ = frame.matrices()
    xyz = frame.coordinates
    for axis in range(3):
        r = rigid_translation(frame, axis)
        mass = r @ (m @ r)
        assert mass == pytest.approx(8008.0, rel=1e-3)
        # First moment: the nodal forces of a rigid unit acceleration, times the coordinates.
        nodal = (m @ r)[axis::6]
        centre = nodal @ xyz / nodal.sum()
        assert np.abs(centre).max() < 0.05


@pytest.mark.slow
def test_bus_has_bounce_and_pitch_below_3_hz(bus):
    case = bus[0]
    basis = case.basis
    xyz = case.frame.coordinates
    low = np.flatnonzero((basis.frequencies > 0.1) & (basis.frequencies < 3.0))
    kinds = {}
    for k in low:
        shape = basis.shapes[:, k].reshape(-1, 6)
        w, theta_y = shape[:, 2], shape[:, 4]
        # Rigid-body fit of the vertical motion: w = a + b x (b = -θy of a pitch about y).
        a, b = np.linalg.lstsq(np.column_stack([np.ones(len(xyz)), xyz[:, 0]]), w, rcond=None)[0]
        vertical_share = np.sum(w ** 2) / np.sum(shape[:, :3] ** 2)
        fit = 1 - np.sum((w - a - b * xyz[:, 0]) ** 2) / np.sum(w ** 2)
        if vertical_share > 0.8 and fit > 0.99:
            assert np.median(theta_y / -b) == pytest.approx(1.0, abs=0.05)   # rotations agree
            # Bounce: translation over the whole length (no node inside the wheelbase);
            # pitch: the vertical motion changes sign between the axles.
            node_x = -a / b
            kinds["pitch" if -3.67 < node_x < 3.15 else "bounce"] = basis.frequencies[k]
    assert set(kinds) == {"bounce", "pitch"}, kinds
    assert case.details["bounce"][1] == pytest.approx(kinds["bounce"])
    assert case.details["pitch"][1] == pytest.approx(kinds["pitch"])
    # And the frequencies agree with the Rayleigh quotients of the shapes (K from the frame).
    k, _, _ = case.frame.matrices()
    phi = basis.shapes[:, low]
    assert np.sqrt(np.einsum("ij,ij->j", phi, k @ phi)) / (2 * np.pi) == pytest.approx(basis.frequencies[low],
                                                                                         rel=1e-8)


@pytest.mark.slow
def test_bus_modes_are_mass_normalised_eigenvectors(bus):
    case = bus[0]
    k, m, _ = case.frame.matrices()
    phi = case.basis.shapes
    assert np.abs(phi.T @ (m @ phi) - np.eye(phi.shape[1])).max() < 1e-8
    lam = case.basis.omega ** 2
    residual = np.linalg.norm(k @ phi - (m @ phi) * lam, axis=0) / np.linalg.norm(k @ phi, axis=0).clip(1e-300)
    modes = ~case.basis.residual
    assert residual[modes & (case.basis.frequencies > 0.5)].max() < 1e-5
    assert case.basis.frequencies[modes].max() <= 90.0
    # The residual vectors are stiffness-orthogonal too, with their pseudo-frequencies.
    kr = phi.T @ (k @ phi)
    assert np.abs(kr - np.diag(lam)).max() < 1e-8 * lam.max()
    assert case.basis.n_residual == len(case.basis.residual_dofs) == 14
    assert case.details["n_modes"] == case.basis.n_modes - case.basis.n_residual > 100


@pytest.mark.slow
def test_bus_cache_round_trip_is_bitwise(bus):
    built, loaded, folder = bus
    assert not built.details["cached"] and loaded.details["cached"]
    files = list(folder.glob("city_bus_panels-*.npz"))
    assert [str(p) for p in files] == [built.details["cache_file"]]
    assert not list(folder.glob("*.tmp"))
    for name in ("shapes", "frequencies", "node_ids", "coordinates", "residuals", "residual", "residual_dofs"):
        a, b = getattr(built.basis, name), getattr(loaded.basis, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert np.array_equal(built.basis.modal_damping_matrix(), loaded.basis.modal_damping_matrix())
    with np.load(files[0], allow_pickle=False) as data:
        assert int(data["format"]) == bus_module.CACHE_FORMAT


@pytest.mark.parametrize("damage", ["truncate", "garbage", "wrong shape"])
@pytest.mark.slow
def test_bus_corrupted_cache_is_rebuilt(bus, tmp_path, monkeypatch, damage):
    built = bus[0]
    monkeypatch.setenv("PTCOUPLING_CACHE", str(tmp_path))
    path = tmp_path / pathname(built)
    good = Path(built.details["cache_file"]).read_bytes()
    if damage == "truncate":
        path.write_bytes(good[: len(good) // 3])
    elif damage == "garbage":
        path.write_bytes(b"not a zip file" * 100)
    else:
        np.savez(path, format=np.int64(bus_module.CACHE_FORMAT), shapes=np.zeros((6, 1)), frequencies=np.ones(1),
                 damping_matrix=np.zeros((1, 1)), node_ids=np.ones(1, dtype=np.int64), coordinates=np.zeros((1, 3)),
                 residuals=np.zeros(1))
    calls = []

    def rebuild(frame, max_frequency, residual_dofs, show):     # stands in for the minute-long extraction
        calls.append(max_frequency)
        return built.basis

    monkeypatch.setattr(bus_module, "_modal_basis", rebuild)
    again = ptc.examples.city_bus(progress=False)
    assert calls == [90.0] and not again.details["cached"]
    assert path.read_bytes() == good                 # rewritten whole
    assert not list(tmp_path.glob("*.tmp"))
    reloaded = ptc.examples.city_bus(progress=False)
    assert reloaded.details["cached"] and calls == [90.0]
    assert np.array_equal(reloaded.basis.shapes, built.basis.shapes)


def pathname(case):
    return Path(case.details["cache_file"]).name


@pytest.mark.slow
def test_bus_changed_model_gets_another_cache_file(bus, tmp_path, monkeypatch):
    built = bus[0]
    frame = built.frame
    dofs = bus_module._residual_dofs(built.details)
    key = bus_module._model_hash(frame, 90.0, dofs, panels=True)
    assert bus_module._model_hash(frame, 50.0, dofs, panels=True) != key
    assert key in built.details["cache_file"]
    assert bus_module._model_hash(frame, 90.0, panels=True) != key
    frame2, _ = bus_module._build_panel_frame()
    assert bus_module._model_hash(frame2, 90.0, dofs, panels=True) == key
    frame2.add_mass(1, 1.0)
    assert bus_module._model_hash(frame2, 90.0, dofs, panels=True) != key


@pytest.mark.slow
def test_bus_paper_data(bus):
    case = bus[0]
    assert case.powertrain.mass == 1147.0
    assert case.powertrain.inertia[0, 1] == -37.60 and case.powertrain.inertia[0, 2] == 32.77
    assert [m.position.tolist() for m in case.mounts] == [list(p) for p in bus_module.MOUNT_POSITIONS]
    xyz = case.frame.coordinates
    for m in case.mounts:
        assert np.array_equal(xyz[case.frame.index(m.node)], m.position)
    assert np.array_equal(case.powertrain_load, [0, 0, 0, 220, 0, 0])
    driver = xyz[case.frame.index(case.outputs[0][0])]
    assert driver[0] < -4.5 and driver[1] < 0 and case.outputs[0][1] == 3


def test_bus_bad_arguments():
    with pytest.raises(ptc.InputError, match="max_frequency"):
        ptc.examples.city_bus(max_frequency=0.0)
    with pytest.raises(ptc.InputError, match="cache"):
        ptc.examples.city_bus(cache="yes")
