"""Mode selection (condensation): each criterion against a direct numpy computation."""

import numpy as np
import pytest

import ptcoupling as ptc


@pytest.fixture
def basis():
    rng = np.random.default_rng(7)
    n_nodes, n = 20, 12
    shapes = rng.standard_normal((6 * n_nodes, n))
    freqs = np.sort(rng.uniform(0.5, 80.0, n))
    beta = rng.standard_normal((n, n)) * 0.1
    beta = beta @ beta.T + np.diag(np.linspace(0.5, 2.0, n))
    b = ptc.ModalBasis(shapes, freqs, damping_matrix=beta, nodes=np.arange(101, 101 + n_nodes))
    return b, shapes, freqs, beta


def test_band_keeps_the_modes_inside(basis):
    b, shapes, freqs, beta = basis
    s = b.select(band=(10.0, 50.0))
    expect = np.flatnonzero((freqs >= 10.0) & (freqs <= 50.0))
    assert s.kept_modes.tolist() == expect.tolist()
    np.testing.assert_array_equal(s.shapes, shapes[:, expect])
    np.testing.assert_array_equal(s.frequencies, freqs[expect])
    np.testing.assert_array_equal(s.modal_damping_matrix(), beta[np.ix_(expect, expect)])
    assert f"{expect.size} of 12 modes kept" in s.selection


@pytest.mark.parametrize("weighting", ["flexibility", "amplitude"])
def test_participation_and_count(basis, weighting):
    b, shapes, freqs, _ = basis
    dofs = [(101, 1), (101, 2), (101, 3), (110, 3)]
    rows = [0, 1, 2, 9 * 6 + 2]
    energy = (shapes[rows] ** 2).sum(axis=0)
    if weighting == "flexibility":
        energy = energy / np.maximum(2 * np.pi * freqs, 2 * np.pi * 1.0) ** 2
    np.testing.assert_allclose(b.participation(dofs, weighting), energy / energy.max(), rtol=1e-14)
    s = b.select(dofs=dofs, count=5, weighting=weighting)
    best = np.sort(np.argsort(-energy)[:5])
    assert s.kept_modes.tolist() == best.tolist()
    t = b.select(dofs=dofs, threshold=0.3, weighting=weighting)
    assert t.kept_modes.tolist() == np.flatnonzero(energy / energy.max() >= 0.3).tolist()


def test_flexibility_floor_for_rigid_body_modes():
    shapes = np.eye(6)[:, :3]
    b = ptc.ModalBasis(shapes, [0.0, 0.5, 4.0])
    dofs = [(1, 1), (1, 2), (1, 3)]
    # ω floored at 2π·2 Hz: the 0 and 0.5 Hz modes tie, the 4 Hz mode has (2/4)² of their share.
    np.testing.assert_allclose(b.participation(dofs, reference_frequency=2.0), [1.0, 1.0, 0.25], rtol=1e-14)


def test_criteria_combine_and_indices(basis):
    b, shapes, freqs, _ = basis
    s = b.select(band=(0.0, 40.0), indices=[0, 1, 2, 11])
    expect = [i for i in (0, 1, 2, 11) if freqs[i] <= 40.0]
    assert s.kept_modes.tolist() == expect
    assert s.node_ids.tolist() == b.node_ids.tolist()


def test_selected_basis_solves_like_the_truncated_one(basis):
    """A model on the selected basis equals one built by hand from the same columns."""
    b, shapes, freqs, beta = basis
    s = b.select(band=(5.0, 80.0))
    k = s.kept_modes
    by_hand = ptc.ModalBasis(shapes[:, k], freqs[k], damping_matrix=beta[np.ix_(k, k)],
                             nodes=np.arange(101, 121))
    pt = ptc.Powertrain(200.0, [0, 0, 0], np.diag([5.0, 6.0, 7.0]))
    mounts = [ptc.Mount([0.3 * i, 0.1, 0.0], 1e5, 100.0, node=101 + i) for i in range(3)]
    f = np.linspace(1, 60, 7)
    r1 = ptc.CoupledModel(pt, mounts, s).frequency_response(f, powertrain_load=[0, 0, 1, 0, 0, 0], outputs=[(105, 3)])
    r2 = ptc.CoupledModel(pt, mounts, by_hand).frequency_response(f, powertrain_load=[0, 0, 1, 0, 0, 0],
                                                                   outputs=[(105, 3)])
    np.testing.assert_array_equal(r1.outputs, r2.outputs)


@pytest.mark.parametrize("kwargs, match", [
    (dict(band=(50.0, 10.0)), "band"),
    (dict(band=(1.0,)), "band"),
    (dict(count=3), "dofs"),
    (dict(dofs=[(101, 1)], count=0), "count"),
    (dict(dofs=[(101, 1)], threshold=1.5), "threshold"),
    (dict(dofs=[(999, 1)], threshold=0.5), "node 999"),
    (dict(indices=[12]), "indices"),
    (dict(band=(1000.0, 2000.0)), "no mode"),
    (dict(dofs=[(101, 1)], count=2, weighting="energy"), "weighting"),
    (dict(dofs=[(101, 1)], count=2, reference_frequency=0.0), "reference_frequency"),
])
def test_bad_selections(basis, kwargs, match):
    with pytest.raises(ptc.InputError, match=match):
        basis[0].select(**kwargs)


def test_with_diagonal_damping_keeps_the_diagonal_of_beta(basis):
    b, shapes, freqs, beta = basis
    d = b.with_diagonal_damping()
    assert d.is_diagonal_damping and not b.is_diagonal_damping
    np.testing.assert_array_equal(d.modal_damping_matrix(), np.diag(np.diag(beta)))
    assert d.shapes is b.shapes
