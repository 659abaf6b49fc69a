"""ModalBasis.with_damping, a diagonal β given in rad/s, and readers' damping= (closed forms)."""
import numpy as np
import pytest

import ptcoupling as ptc

SHAPES = np.eye(24)[:, :4]
FREQS = np.array([0.0, 2.0, 5.0, 9.0])


def test_with_damping_replaces_or_fills_in_and_leaves_the_original():
    basis = ptc.ModalBasis(SHAPES, FREQS, damping=[0.0, 0.03, 0.0, 0.01])
    before = basis.modal_damping_diagonal()
    omega = 2 * np.pi * FREQS
    replaced = basis.with_damping(0.02)
    np.testing.assert_array_equal(replaced.modal_damping_diagonal(), 2 * 0.02 * omega)
    filled = basis.with_damping([0.1, 0.2, 0.3, 0.4], only_undamped=True)
    np.testing.assert_array_equal(filled.modal_damping_diagonal(), 2 * np.array([0.1, 0.03, 0.3, 0.01]) * omega)
    np.testing.assert_array_equal(basis.modal_damping_diagonal(), before)
    # β in rad/s, also for the 0 Hz mode, which has no damping ratio.
    rates = np.array([0.7, 0.0, 1.5, 2.5])
    by_rates = basis.with_damping(damping_matrix=rates)
    assert by_rates.is_diagonal_damping
    np.testing.assert_array_equal(by_rates.modal_damping_diagonal(), rates)
    np.testing.assert_array_equal(ptc.ModalBasis(SHAPES, FREQS, damping_matrix=rates).modal_damping_matrix(),
                                  np.diag(rates))
    full = np.array([[1.0, 0.2, 0, 0], [0.2, 1.0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0.5]])
    mixed = ptc.ModalBasis(SHAPES, FREQS, damping_matrix=full).with_damping(0.05, only_undamped=True)
    want = full.copy()
    want[2, 2] = 2 * 0.05 * omega[2]
    np.testing.assert_array_equal(mixed.modal_damping_matrix(), want)


@pytest.mark.parametrize("kwargs, match", [
    (dict(), "either zeta or damping_matrix"),
    (dict(zeta=0.1, damping_matrix=np.ones(4)), "either zeta or damping_matrix"),
    (dict(zeta=[0.1, 0.2]), r"zeta: expected a scalar or shape \(4,\)"),
    (dict(zeta=-0.1), "zeta: expected values >= 0"),
    (dict(damping_matrix=np.ones(3)), r"damping_matrix: expected shape \(4, 4\) or \(4,\)"),
    (dict(damping_matrix=np.ones(4), only_undamped=True), "only_undamped: applies to zeta"),
])
def test_with_damping_refuses_bad_arguments(kwargs, match):
    with pytest.raises(ptc.InputError, match=match):
        ptc.ModalBasis(SHAPES, FREQS).with_damping(**kwargs)


def test_layout_is_public():
    assert ptc.ModalBasis(SHAPES, FREQS, nodes=[7, 8, 9, 10]).layout == "nodes"
    dofs = [(1, c) for c in (1, 2, 3)] + [(2, c) for c in (1, 2, 3)]
    assert ptc.ModalBasis(np.eye(6)[:, :2], [1.0, 2.0], dofs=dofs).layout == "dofs"


def test_from_uff_damping_keeps_the_ratios_the_file_has(tmp_path):
    pytest.importorskip("pyuff")
    zeta = np.array([0.0, 0.05, 0.0, 0.01])
    shapes = np.random.default_rng(1).uniform(-1, 1, (24, 4))
    ptc.ModalBasis(shapes, FREQS + 1.0, damping=zeta, nodes=[1, 2, 3, 4]).to_uff(tmp_path / "b.uff")
    read = ptc.ModalBasis.from_uff(tmp_path / "b.uff", damping=0.02)
    # Dataset 55 holds 6 significant digits.
    got = read.modal_damping_diagonal() / (2 * read.omega)
    np.testing.assert_allclose(got, [0.02, 0.05, 0.02, 0.01], rtol=1e-5)


def test_a_damping_matrix_with_a_negative_direction_is_refused():
    # Every diagonal entry is positive, yet (1, -1) / √2 has damping 1 - 3 = -2 rad/s.
    beta = np.array([[1.0, 3.0, 0, 0], [3.0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])
    assert np.linalg.eigvalsh(beta)[0] < 0
    with pytest.raises(ptc.InputError, match="damping_matrix: expected a positive semi-definite matrix.*-2 rad/s"):
        ptc.ModalBasis(SHAPES, FREQS, damping_matrix=beta)
    # Semi-definite (a rank-one damper) is accepted.
    v = np.array([1.0, -2.0, 0.5, 0.0])
    assert not ptc.ModalBasis(SHAPES, FREQS, damping_matrix=np.outer(v, v)).is_diagonal_damping
