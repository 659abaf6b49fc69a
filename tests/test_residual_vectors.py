"""Residual vectors (``frame.modes(residual_dofs=...)``) and how bases carry them.

Checked against independent computations: the frame's own K, M and C (orthogonality, the
modal damping), a sparse direct solve of the static problem the vectors must reproduce, and
the coupled solution of the whole FE model (``direct_response``).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import scipy.sparse.linalg as spla

import ptcoupling as ptc
from ptcoupling import InputError
from ptcoupling.basis import RESIDUAL_SHIFT_HZ
from ptcoupling.fe import direct_response

SIGMA = -(2 * np.pi * RESIDUAL_SHIFT_HZ) ** 2


@pytest.fixture(scope="module")
def example():
    ex = ptc.examples.beam_validation()
    # A damper makes β full and gives damper_residuals something to add.
    ex.frame.add_spring(int(ex.mounts[0].node), [0.0, 0.0, 0.0], damping=[0.0, 0.0, 400.0])
    return ex


def load_dofs(ex):
    return [(m.node, c) for m in ex.mounts for c in (1, 2, 3)] + list(ex.outputs)


def free_matrices(frame):
    k, m, c = frame.matrices()
    free = frame.free_dofs()
    return free, k[free][:, free].tocsc(), m[free][:, free].tocsc(), c[free][:, free].tocsc()


def test_augmented_basis_is_mass_and_stiffness_orthogonal_with_the_frames_damping(example):
    basis = example.frame.modes(count=6, residual_dofs=load_dofs(example))
    free, k, m, c = free_matrices(example.frame)
    psi = basis.shapes[free]
    lam = basis.omega ** 2
    assert basis.n_residual > 0 and basis.residual[-basis.n_residual:].all() and not basis.residual[:6].any()
    np.testing.assert_allclose(psi.T @ (m @ psi), np.eye(basis.n_modes), atol=1e-10)
    kr = psi.T @ (k @ psi)
    np.testing.assert_allclose(kr, np.diag(lam), atol=1e-9 * lam.max())
    np.testing.assert_allclose(basis.modal_damping_matrix(), psi.T @ (c @ psi), atol=1e-10 * np.abs(c).max())
    assert (basis.frequencies[basis.residual] > 0).all()


def test_damper_dofs_are_added_unless_asked_not_to(example):
    node = int(example.mounts[0].node)
    assert (node, 3) in example.frame.damper_dofs()
    with_dampers = example.frame.modes(count=6, residual_dofs=[example.outputs[0]])
    without = example.frame.modes(count=6, residual_dofs=[example.outputs[0]], damper_residuals=False)
    assert [tuple(r) for r in without.residual_dofs] == [tuple(example.outputs[0])]
    assert (node, 3) in [tuple(r) for r in with_dampers.residual_dofs]
    assert with_dampers.n_residual == without.n_residual + 1


def test_the_basis_reproduces_the_static_deflection_at_every_residual_dof(example):
    # The exact solution of (K − σM) u = f lies in the span of the modes and the vectors, so the
    # Galerkin solution on the basis is exact: Ψ diag(1/(ω² − σ)) Ψᵀ f = (K − σM)⁻¹ f.
    dofs = load_dofs(example)
    basis = example.frame.modes(count=4, residual_dofs=dofs)
    free, k, m, _ = free_matrices(example.frame)
    psi = basis.shapes[free]
    truncated = example.frame.modes(count=4).shapes[free]
    for node, comp in dofs:
        f = np.zeros(basis.n_dofs)
        f[basis.row(node, comp)] = 1.0
        exact = spla.spsolve((k - SIGMA * m).tocsc(), f[free])
        modal = psi @ ((psi.T @ f[free]) / (basis.omega ** 2 - SIGMA))
        np.testing.assert_allclose(modal, exact, rtol=0, atol=1e-9 * np.abs(exact).max())
        # Without the vectors the same static deflection is far off.
        modes_only = truncated @ ((truncated.T @ f[free]) / (basis.omega[:4] ** 2 - SIGMA))
        assert np.abs(modes_only - exact).max() > 1e-3 * np.abs(exact).max()


def test_residual_vectors_bring_the_coupled_response_to_the_direct_fe_solution(example):
    # Modes to 1.5 times the top of the band, the usual rule; the vectors then take the
    # truncated modes' static share, which is most of what the basis misses.
    f = np.linspace(5.0, 100.0, 40)
    ref = direct_response(example.frame, example.powertrain, example.mounts, f,
                          powertrain_load=example.powertrain_load, outputs=example.outputs)

    def error(basis):
        r = ptc.CoupledModel(example.powertrain, example.mounts, basis).frequency_response(
            f, powertrain_load=example.powertrain_load, outputs=example.outputs)
        e = np.abs(r.outputs - ref.outputs) / np.abs(ref.outputs)
        return np.median(e), e.max()

    plain = error(example.frame.modes(max_frequency=150.0))
    augmented = error(example.frame.modes(max_frequency=150.0, residual_dofs=load_dofs(example)))
    assert augmented[0] < 0.01 * plain[0] and augmented[1] < 0.05 * plain[1]
    assert augmented[0] < 1e-4 and augmented[1] < 1e-2


def test_a_complete_basis_leaves_no_residual_vector(example):
    full = example.frame.modes(count=10 ** 6, dense=True, residual_dofs=load_dofs(example))
    assert full.n_residual == 0
    # The load DOFs stay recorded: a selection from the complete basis forms the vectors from
    # the modes it drops.
    assert len(full.residual_dofs) == len(set(load_dofs(example)) | set(example.frame.damper_dofs()))
    sub = full.select(band=(0.0, 150.0))
    assert sub.n_residual == len(full.residual_dofs)


def test_select_keeps_reforms_or_drops_the_vectors(example):
    dofs = load_dofs(example)
    basis = example.frame.modes(count=12, residual_dofs=dofs)
    free, k, m, c = free_matrices(example.frame)

    # Re-formed from the dropped modes: still M- and K-orthogonal, β still ΦᵀCΦ, and the static
    # deflection at each load DOF that the whole basis gave is kept exactly.
    sub = basis.select(dofs=dofs, count=5)
    assert "re-formed" in sub.selection and (~sub.residual).sum() == 5
    assert (sub.kept_modes[sub.residual] == -1).all()
    np.testing.assert_array_equal(sub.kept_modes[~sub.residual], np.sort(sub.kept_modes[~sub.residual]))
    psi = sub.shapes[free]
    np.testing.assert_allclose(psi.T @ (m @ psi), np.eye(sub.n_modes), atol=1e-10)
    np.testing.assert_allclose(psi.T @ (k @ psi), np.diag(sub.omega ** 2), atol=1e-9 * sub.omega.max() ** 2)
    np.testing.assert_allclose(sub.modal_damping_matrix(), psi.T @ (c @ psi), atol=1e-10 * np.abs(c).max())
    whole = basis.shapes[free]
    for node, comp in dofs:
        f = np.zeros(basis.n_dofs)
        f[basis.row(node, comp)] = 1.0
        before = whole @ ((whole.T @ f[free]) / (basis.omega ** 2 - SIGMA))
        after = psi @ ((psi.T @ f[free]) / (sub.omega ** 2 - SIGMA))
        np.testing.assert_allclose(after, before, atol=1e-9 * np.abs(before).max())

    # Without the load DOFs the vectors are kept as they are; residual=False drops them.
    basis.residual_dofs = None
    kept = basis.select(dofs=dofs, count=5)
    np.testing.assert_array_equal(kept.shapes[:, kept.residual], basis.shapes[:, basis.residual])
    assert kept.n_residual == basis.n_residual and "residual vectors" in kept.selection
    bare = basis.select(dofs=dofs, count=5, residual=False)
    assert bare.n_residual == 0 and bare.n_modes == 5 and "dropped" in bare.selection
    # Nothing dropped: the same columns.
    same = basis.select(band=(0.0, 1e6))
    np.testing.assert_array_equal(same.shapes, basis.shapes)
    with pytest.raises(InputError, match="residual"):
        basis.select(band=(0.0, 1e6), residual="yes")


def test_participation_is_scaled_by_the_eigenvectors(example):
    dofs = load_dofs(example)
    basis = example.frame.modes(count=6, residual_dofs=dofs)
    share = basis.participation(dofs, weighting="amplitude")
    rows = basis.rows(dofs, "dofs")
    energy = np.einsum("rk,rk->k", basis.shapes[rows], basis.shapes[rows])
    np.testing.assert_allclose(share, energy / energy[:6].max())
    assert share[~basis.residual].max() == 1.0


def test_save_load_and_info_keep_the_vectors(example, tmp_path):
    dofs = load_dofs(example)
    sub = example.frame.modes(count=8, residual_dofs=dofs).select(dofs=dofs, count=4)
    for suffix in (".npz",):
        path = tmp_path / f"basis{suffix}"
        sub.save(path)
        back = ptc.ModalBasis.load(path)
        np.testing.assert_array_equal(back.residual, sub.residual)
        np.testing.assert_array_equal(back.residual_dofs, sub.residual_dofs)
        np.testing.assert_array_equal(back.kept_modes, sub.kept_modes)
        assert back.frame_energy is None and sub.frame_energy is None      # a frame without shells
        np.testing.assert_array_equal(back.shapes, sub.shapes)
    done = subprocess.run([sys.executable, "-m", "ptcoupling", "info", str(tmp_path / "basis.npz")],
                          capture_output=True, text=True, check=True)
    assert f"residual vectors: {sub.n_residual}" in done.stdout and "modes: 4," in done.stdout


def test_bad_residual_input_is_refused(example):
    frame = example.frame
    with pytest.raises(InputError, match="residual_dofs"):
        frame.modes(count=4, residual_dofs="mounts")
    with pytest.raises(InputError, match=r"residual_dofs\[0\]"):
        frame.modes(count=4, residual_dofs=[(99999, 1)])
    with pytest.raises(InputError, match=r"residual_dofs\[0\]"):
        frame.modes(count=4, residual_dofs=[(int(example.mounts[0].node), 7)])
    with pytest.raises(InputError, match="damper_residuals"):
        frame.modes(count=4, residual_dofs=[example.outputs[0]], damper_residuals=1)
    fixed = ptc.fe.Frame()
    fixed.add_nodes([1, 2], [[0, 0, 0], [1, 0, 0]])
    fixed.add_beams([[1, 2]], ptc.fe.BeamSection(1e-4, 1e-9, 1e-9, 2e-9), ptc.fe.Material(210e9, 0.3, 7850.0))
    fixed.fix(1)
    with pytest.raises(InputError, match=r"residual_dofs\[0\].*fixed"):
        fixed.modes(count=2, residual_dofs=[(1, 3)])
    with pytest.raises(InputError, match="residual"):
        ptc.ModalBasis(np.eye(12)[:, :2], [1.0, 2.0], residual=[1, 0])
    with pytest.raises(InputError, match="residual"):
        ptc.ModalBasis(np.eye(12)[:, :2], [1.0, 2.0], residual=np.zeros(3, dtype=bool))


def test_with_residual_marks_columns_read_from_elsewhere(example):
    dofs = load_dofs(example)
    made = example.frame.modes(count=6, residual_dofs=dofs)
    # As a reader would give it: the same columns, none marked.
    read = ptc.ModalBasis(made.shapes, made.frequencies, damping_matrix=made.modal_damping_matrix(),
                          nodes=made.node_ids)
    assert read.n_residual == 0
    marked = read.with_residual(np.flatnonzero(made.residual), residual_dofs=made.residual_dofs)
    np.testing.assert_array_equal(marked.residual, made.residual)
    # Selections from it agree with those from the basis made here.
    a = made.select(dofs=dofs, count=3)
    b = marked.select(dofs=dofs, count=3)
    np.testing.assert_allclose(b.shapes, a.shapes, atol=1e-12 * np.abs(a.shapes).max())
    np.testing.assert_array_equal(b.residual, a.residual)
    with pytest.raises(InputError, match="residual"):
        read.with_residual([read.n_modes])
    with pytest.raises(InputError, match="residual_dofs"):
        read.with_residual([5], residual_dofs=[(99999, 1)])


def test_a_case_on_the_validation_frame_reports_the_accuracy_budget(tmp_path):
    """run_case with residual vectors and direct_check: every budget row is recomputed here
    from the bases and the direct FE solution."""
    import csv
    import textwrap

    from ptcoupling.accuracy import third_octave_levels
    from ptcoupling.case import read_case
    from ptcoupling.study import run_case
    (tmp_path / "case.toml").write_text(textwrap.dedent("""
        [chassis]
        source = "example:beam_validation"
        max_frequency = 150.0
        residual_vectors = true
        [chassis.select]
        count = 6
        [frequencies]
        start = 5.0
        stop = 100.0
        count = 96
        [analysis]
        methods = ["exact"]
        quantity = "displacement"
        direct_check = 20
        """))
    result = run_case(read_case(tmp_path / "case.toml"), tmp_path / "out", progress=False, plots=False)
    ex = ptc.examples.beam_validation(max_frequency=150.0, residual_vectors=True)
    f = np.linspace(5.0, 100.0, 20)
    ref = direct_response(ex.frame, ex.powertrain, ex.mounts, f, powertrain_load=ex.powertrain_load,
                          outputs=ex.outputs).outputs
    labels = [r.label for r in result.accuracy]
    assert labels[0].startswith("full basis: ") and "residual vectors" in labels[0]
    assert any(label.startswith("full basis without residual vectors") for label in labels)
    assert any(label.startswith("modes to the sweep's top") for label in labels)
    assert any(label.startswith("condensed without residual vectors") for label in labels)
    bases = {"full basis": ex.basis, "full basis without residual vectors": ex.basis.select(residual=False)}
    for row in result.accuracy:
        key = row.label.split(":")[0]
        if key not in bases:
            continue
        z = ptc.CoupledModel(ex.powertrain, ex.mounts, bases[key]).frequency_response(
            f, powertrain_load=ex.powertrain_load, outputs=ex.outputs).outputs
        e = np.abs(z - ref)[:, 0] / np.abs(ref)[:, 0]
        assert row.median == pytest.approx(np.median(e), rel=1e-6)
        assert row.p95 == pytest.approx(np.percentile(e, 95), rel=1e-6)
        assert row.max == pytest.approx(e.max(), rel=1e-6)
        _, lz, _ = third_octave_levels(f, z[:, 0])
        _, lr, _ = third_octave_levels(f, ref[:, 0])
        assert row.band_db == pytest.approx(np.abs(lz - lr).max(), rel=1e-6, abs=1e-12)
    full = result.accuracy[0]
    plain = next(r for r in result.accuracy if r.label.startswith("full basis without"))
    assert full.median < 0.01 * plain.median and full.rho_deviation == 0.0
    with open(tmp_path / "out" / "accuracy_budget.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    assert len(rows) == len(result.accuracy) + 1 and rows[1][0] == full.label


def test_third_octave_levels_sum_the_energy_per_band():
    from ptcoupling.accuracy import third_octave_levels
    f = np.array([1.0, 1.1, 1.12, 50.0, 63.0])
    a = np.array([1.0, 2.0, 1j, 3.0, 4.0])
    centres, levels, counts = third_octave_levels(f, a)
    # Bands of the base-10 series: edges at f_c·10^(±1/20) with f_c = 10^(k/10).
    edges = lambda c: (c * 10 ** -0.05, c * 10 ** 0.05)   # noqa: E731
    for c, level, n in zip(centres, levels, counts):
        lo, hi = edges(c)
        inside = (f >= lo) & (f < hi)
        assert inside.sum() == n
        assert level == pytest.approx(10 * np.log10(np.sum(np.abs(a[inside]) ** 2)))
    assert counts.sum() == f.size
    with pytest.raises(InputError, match="frequencies"):
        third_octave_levels([0.0, 1.0], [1.0, 1.0])
    with pytest.raises(InputError, match="amplitude"):
        third_octave_levels([1.0, 2.0], [1.0])


def test_accuracy_budget_leaves_out_the_frequencies_where_the_direct_output_is_zero():
    """The relative-error statistics of an output skip a zero direct value (its relative error is
    undefined) and are NaN when every value is zero; recomputed with numpy on the others."""
    from types import SimpleNamespace

    from ptcoupling.accuracy import accuracy_budget
    f = np.linspace(1.0, 20.0, 9)
    ref = np.column_stack([np.linspace(1.0, 2.0, 9) + 0.5j, np.zeros(9)])
    ref[3, 0] = 0.0
    z = ref * (1.0 + 0.01 * np.arange(9))[:, None] + np.array([0.0, 1e-3])
    basis = SimpleNamespace(n_modes=5, n_residual=1)
    rows = accuracy_budget([("b", basis)], lambda b, freqs: z, None, f, ref, ["a", "zero"])
    keep = np.arange(9) != 3
    want = np.abs(z[keep, 0] - ref[keep, 0]) / np.abs(ref[keep, 0])
    assert rows[0].median == pytest.approx(np.median(want), rel=1e-12)
    assert rows[0].p95 == pytest.approx(np.percentile(want, 95), rel=1e-12)
    assert rows[0].max == pytest.approx(want.max(), rel=1e-12) and np.isfinite(rows[0].max)
    assert np.isnan(rows[1].median) and np.isnan(rows[1].p95) and np.isnan(rows[1].max)


def test_a_damper_to_a_fixed_node_and_loads_of_very_different_flexibility():
    """A damper whose other end is a fixed node adds only its free end; select re-forms a vector
    for every independent load however small its static flexibility is next to another's."""
    frame = ptc.fe.Frame()
    x = np.linspace(0.0, 2.0, 21)
    frame.add_nodes(np.arange(1, 22), np.column_stack([x, np.zeros(21), np.zeros(21)]))
    frame.add_nodes([99], [[1.0, 0.0, -0.5]])
    steel = ptc.fe.Material(210e9, 0.3, 7850.0)
    frame.add_beams(np.column_stack([np.arange(1, 21), np.arange(2, 22)]),
                    ptc.fe.BeamSection(1e-4, 1e-8, 1e-8, 2e-8), steel)
    frame.add_mass(99, 1.0)
    frame.fix(99)
    frame.add_spring(11, [0.0, 0.0, 1e5], damping=[0.0, 0.0, 50.0], to=99)
    for end in (1, 21):
        frame.add_spring(end, [1e5, 1e5, 1e5])
    basis = frame.modes(count=8, residual_dofs=[(2, 3), (16, 2)])
    assert sorted(tuple(r) for r in basis.residual_dofs) == [(2, 3), (11, 3), (16, 2)]
    # A load right next to a support (tiny flexibility) and one mid-span: both re-formed.
    free, k, m, _ = free_matrices(frame)
    sub = basis.select(indices=[0, 1, 2])
    assert sub.n_residual == len(basis.residual_dofs)
    psi, whole = sub.shapes[free], basis.shapes[free]
    for node, comp in basis.residual_dofs:
        f = np.zeros(basis.n_dofs)
        f[basis.row(int(node), int(comp))] = 1.0
        before = whole @ ((whole.T @ f[free]) / (basis.omega ** 2 - SIGMA))
        after = psi @ ((psi.T @ f[free]) / (sub.omega ** 2 - SIGMA))
        np.testing.assert_allclose(after, before, atol=1e-9 * np.abs(before).max())


def test_the_load_dofs_and_frame_energy_are_the_basis_own_read_only_copies(example):
    labels = np.array(load_dofs(example))
    basis = example.frame.modes(count=6, residual_dofs=labels)
    given = basis.residual_dofs.copy()
    copy = basis.with_damping(0.01)
    with pytest.raises(ValueError):
        copy.residual_dofs[0, 0] = 1
    np.testing.assert_array_equal(basis.residual_dofs, given)
    energy = np.linspace(0.0, 1.0, basis.n_modes)
    basis.frame_energy = energy
    energy[:] = 5.0                                  # the caller reuses its buffer
    assert basis.frame_energy.max() == 1.0
    with pytest.raises(InputError, match="residual_dofs"):
        basis.residual_dofs = [(99999, 1)]
    with pytest.raises(InputError, match="frame_energy"):
        basis.frame_energy = np.ones(3)
