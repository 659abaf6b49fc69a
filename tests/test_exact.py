"""The exact method vs the dense (6+n) solve of eq. 25 written in tests/reference.py."""
import numpy as np
import pytest

import reference as ref

TWO_PI = 2.0 * np.pi
SWEEP = np.linspace(0.5, 80.0, 50)
RTOL = 1e-10


@pytest.fixture(scope="module")
def ptc():
    import ptcoupling

    return ptcoupling


CASES = {
    "diag_beta": dict(seed=11),
    "full_beta": dict(seed=12, full_beta=True),
    "tables": dict(seed=13, tables=True),
    "tables_full_beta": dict(seed=14, tables=True, full_beta=True),
    "shared_node": dict(seed=15, shared_node=True),
    "shared_node_full_beta": dict(seed=16, shared_node=True, full_beta=True, tables=True),
    "one_mount": dict(seed=17, n_mounts=1),
    "four_mounts": dict(seed=18, n_mounts=4, n_nodes=6, n_modes=12),
    "zero_frequency_mode": dict(seed=19, zero_frequency_mode=True),
    "many_modes": dict(seed=20, n_nodes=10, n_modes=40),
    "axis_aligned_no_loss": dict(seed=21, rotated=False, eta_range=(0.0, 0.0)),
    "loss_only": dict(seed=22, c_range=(0.0, 0.0), eta_range=(0.1, 0.3)),
    "interface_exceeds_modes": dict(seed=23, n_nodes=6, n_modes=4, n_mounts=6),
    "interface_exceeds_modes_full_beta": dict(seed=24, n_nodes=6, n_modes=4, n_mounts=6, full_beta=True),
    "large_basis": dict(seed=25, n_nodes=40, n_modes=200, freq_range=(1.0, 120.0)),
}


def outputs_for(model):
    return [(int(model.nodes[0]), 3), (int(model.nodes[-1]), 1), (int(model.nodes[1]), 5),
            (int(model.mounts[0].node), 2)]


def check_against_dense(ptc, model, freqs, Fp, cl, outs, **kw):
    pm = ref.to_package(model, ptc)
    r = pm.frequency_response(freqs, powertrain_load=Fp, chassis_load=cl, outputs=outs, **kw)
    Q, q = ref.solve_dense(model, freqs, Fp, cl)
    ref.assert_close(ref.stack(r.powertrain, r.modal), ref.stack(Q, q), RTOL, "[Q;q] vs dense")
    if outs:
        o = ref.outputs(model, q, outs)
        ref.assert_close(r.outputs, o, RTOL, "outputs")
        w = TWO_PI * np.asarray(freqs)
        ref.assert_close(r.velocity, 1j * w[:, None] * o, RTOL, "velocity")
        ref.assert_close(r.acceleration, -(w[:, None] ** 2) * o, RTOL, "acceleration")
    f = ref.mount_forces(model, freqs, Q, q)
    ref.assert_close(r.mount_forces, f, RTOL, "mount forces (global)")
    ref.assert_close(r.mount_forces_local(), ref.mount_forces_local(model, f), RTOL, "mount forces (local)")
    return r


@pytest.mark.parametrize("case", list(CASES))
def test_exact_both_loads(ptc, case):
    model = ref.random_model(**CASES[case])
    Fp, cl = ref.random_loads(100 + CASES[case]["seed"], model, len(SWEEP))
    r = check_against_dense(ptc, model, SWEEP, Fp, cl, outputs_for(model), method="exact")
    assert r.method == "exact"
    np.testing.assert_array_equal(r.frequencies, SWEEP)
    np.testing.assert_allclose(r.omega, TWO_PI * SWEEP, rtol=1e-15)
    assert [tuple(x) for x in r.output_labels] == outputs_for(model)
    assert np.asarray(r.powertrain).shape == (len(SWEEP), 6)
    assert np.asarray(r.modal).shape == (len(SWEEP), model.n_modes)
    assert np.asarray(r.mount_forces).shape == (len(SWEEP), len(model.mounts), 3)
    assert r.terms is None and r.converged is None


@pytest.mark.parametrize("case", ["diag_beta", "full_beta", "tables", "shared_node"])
def test_exact_powertrain_load_only(ptc, case):
    model = ref.random_model(**CASES[case])
    Fp, _ = ref.random_loads(200 + CASES[case]["seed"], model, len(SWEEP))
    check_against_dense(ptc, model, SWEEP, Fp, None, outputs_for(model))  # default method


@pytest.mark.parametrize("case", ["diag_beta", "full_beta", "tables", "shared_node"])
def test_exact_chassis_load_only(ptc, case):
    model = ref.random_model(**CASES[case])
    _, cl = ref.random_loads(300 + CASES[case]["seed"], model, len(SWEEP), n_chassis=4)
    check_against_dense(ptc, model, SWEEP, None, cl, outputs_for(model), method="exact")


@pytest.mark.parametrize("case", ["diag_beta", "full_beta"])
def test_exact_frequency_dependent_powertrain_load(ptc, case):
    model = ref.random_model(**CASES[case])
    rng = np.random.default_rng(7)
    Fp = (rng.uniform(100, 1000, (len(SWEEP), 6)) * np.exp(1j * rng.uniform(0, TWO_PI, (len(SWEEP), 6))))
    _, cl = ref.random_loads(8, model, len(SWEEP))
    check_against_dense(ptc, model, SWEEP, Fp, cl, outputs_for(model), method="exact")


def test_exact_linear_superposition(ptc):
    model = ref.random_model(**CASES["tables"])
    Fp, cl = ref.random_loads(9, model, len(SWEEP))
    pm = ref.to_package(model, ptc)
    r1 = pm.frequency_response(SWEEP, powertrain_load=Fp)
    r2 = pm.frequency_response(SWEEP, chassis_load=cl)
    r12 = pm.frequency_response(SWEEP, powertrain_load=Fp, chassis_load=cl)
    ref.assert_close(ref.stack(r1.powertrain + r2.powertrain, r1.modal + r2.modal),
                     ref.stack(r12.powertrain, r12.modal), 1e-12, "superposition")


# ---------------------------------------------------------------------------------------------
# frequencies at / within 1e-9 relative of lightly damped and undamped chassis natural frequencies
# ---------------------------------------------------------------------------------------------
OFFSETS = [0.0, 1e-12, -1e-12, 1e-10, -1e-10, 1e-9, -1e-9]


def near_resonance_freqs(fk):
    fk = [f for f in fk if 0.5 <= f <= 80.0]
    return np.sort(np.array([f * (1 + d) for f in fk for d in OFFSETS]))


@pytest.mark.parametrize("zeta", [1e-4, 0.0])
@pytest.mark.parametrize("full_beta", [False, True])
@pytest.mark.parametrize("tables", [False, True])
def test_exact_near_chassis_resonance(ptc, zeta, full_beta, tables):
    if full_beta and zeta == 0.0:
        # full beta that is zero except a coupling between two modes (undamped natural frequencies
        # of the diagonal kept exactly: beta_kk = 0 for most modes)
        model = ref.random_model(51, n_modes=10, zeta=0.0, tables=tables)
        b = np.zeros((10, 10))
        b[2, 2] = b[5, 5] = 0.3
        b[2, 5] = b[5, 2] = 0.2
        model.beta_full, model.zeta = b, None
    else:
        model = ref.random_model(51, n_modes=10, zeta=zeta, full_beta=full_beta, tables=tables)
    freqs = np.sort(np.concatenate([near_resonance_freqs(model.frequencies), SWEEP[::5]]))
    Fp, cl = ref.random_loads(52, model, len(freqs))
    check_against_dense(ptc, model, freqs, Fp, cl, outputs_for(model), method="exact")


@pytest.mark.parametrize("tables", [False, True])
def test_exact_approaching_undamped_resonance(ptc, tables):
    """zeta = 0, frequencies from 1e-9 to 1e-1 relative away from each natural frequency: covers
    both sides of any switch between a low-rank and a dense treatment of the chassis."""
    model = ref.random_model(55, n_modes=10, zeta=0.0, tables=tables)
    rel = np.logspace(-9, -1, 17)
    fk = [f for f in model.frequencies if 0.5 <= f <= 80.0]
    freqs = np.sort(np.array([f * (1 + s * d) for f in fk for d in rel for s in (-1.0, 1.0)]))
    Fp, cl = ref.random_loads(56, model, len(freqs))
    check_against_dense(ptc, model, freqs, Fp, cl, outputs_for(model), method="exact")


def test_exact_near_resonance_many_modes(ptc):
    model = ref.random_model(53, n_nodes=8, n_modes=30, zeta=0.0, freq_range=(1.0, 79.0))
    freqs = near_resonance_freqs(model.frequencies)
    Fp, cl = ref.random_loads(54, model, len(freqs))
    check_against_dense(ptc, model, freqs, Fp, cl, outputs_for(model), method="exact")


def test_exact_at_blocked_powertrain_resonance(ptc):
    """Undamped mounts: Z^p is singular at the blocked powertrain natural frequencies, yet the coupled
    system (eq. 25) is regular there; the exact method must still match the dense solve."""
    model = ref.random_model(61, c_range=(0.0, 0.0), eta_range=(0.0, 0.0))
    b = ref.blocks(model, 1.0)  # Kp real and frequency independent here
    lam = np.linalg.eigvals(np.linalg.solve(b["Mp"], b["Kp"].real))
    fp = np.sqrt(np.sort(lam.real)) / TWO_PI
    freqs = np.sort(np.array([f * (1 + d) for f in fp for d in OFFSETS]))
    Fp, cl = ref.random_loads(62, model, len(freqs))
    check_against_dense(ptc, model, freqs, Fp, cl, outputs_for(model), method="exact")


# ---------------------------------------------------------------------------------------------
# basis given by (node, component) pairs in a different row order / a subset of rows
# ---------------------------------------------------------------------------------------------
def test_exact_dofs_basis_shuffled_subset(ptc):
    model = ref.random_model(71, n_nodes=6, n_modes=10, full_beta=False, tables=True, shared_node=True)
    outs = outputs_for(model)
    Fp, cl = ref.random_loads(72, model, len(SWEEP))
    needed = {(m.node, c) for m in model.mounts for c in (1, 2, 3)} | set(outs) | set(cl)
    extra = {(int(model.nodes[-2]), 6), (int(model.nodes[-2]), 4)}
    labels = sorted(needed | extra)
    rng = np.random.default_rng(73)
    labels = [labels[i] for i in rng.permutation(len(labels))]
    rows = [model.row(n, c) for n, c in labels]
    basis = ptc.ModalBasis(model.shapes[rows].copy(), model.frequencies, damping=model.zeta,
                           dofs=np.array(labels, dtype=np.int64))
    for (n, c), rw in zip(labels, range(len(labels))):
        assert basis.row(n, c) == rw
    absent = next((int(n), c) for n in model.nodes for c in range(1, 7) if (int(n), c) not in labels)
    with pytest.raises(ValueError):
        basis.row(*absent)
    r = ref.to_package(model, ptc, basis=basis).frequency_response(SWEEP, Fp, cl, outs)
    Q, q = ref.solve_dense(model, SWEEP, Fp, cl)
    ref.assert_close(ref.stack(r.powertrain, r.modal), ref.stack(Q, q), RTOL, "[Q;q] dofs basis")
    ref.assert_close(r.outputs, ref.outputs(model, q, outs), RTOL, "outputs dofs basis")
    ref.assert_close(r.mount_forces, ref.mount_forces(model, SWEEP, Q, q), RTOL, "forces dofs basis")


# ---------------------------------------------------------------------------------------------
# building blocks exposed by the API
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("tables", [False, True])
def test_mount_complex_stiffness(ptc, tables):
    model = ref.random_model(81, tables=tables)
    freqs = np.concatenate([[0.0, 0.5, 1.9, 2.0, 2.1], SWEEP, [60.0, 61.0, 200.0]])
    for m in model.mounts:
        conv = (lambda p: ptc.Table(p.frequencies, p.values) if isinstance(p, ref.Table) else p)
        mt = ptc.Mount(m.position, conv(m.stiffness), damping=conv(m.damping),
                       loss_factor=conv(m.loss_factor), axes=m.axes, node=m.node, name=m.name)
        got = np.asarray(mt.complex_stiffness(freqs))
        want = ref.mount_global_stiffness(m, freqs)
        ref.assert_close(got, want, 1e-14, "complex_stiffness")
        np.testing.assert_allclose(got, np.transpose(got, (0, 2, 1)), rtol=0, atol=1e-9)
        np.testing.assert_allclose(mt.position, m.position)
        np.testing.assert_allclose(mt.axes, m.axes)
        assert mt.node == m.node and mt.name == m.name


def test_powertrain_mass_matrix(ptc):
    model = ref.random_model(82)
    pt = ptc.Powertrain(model.mass, model.cg, model.inertia)
    np.testing.assert_allclose(pt.mass_matrix, ref.mass_matrix(model), rtol=1e-15, atol=0)


@pytest.mark.parametrize("full_beta", [False, True])
def test_modal_basis_damping(ptc, full_beta):
    model = ref.random_model(83, full_beta=full_beta, zero_frequency_mode=True)
    basis = ref.to_package_basis(model, ptc)
    assert bool(basis.is_diagonal_damping) is (not full_beta)
    assert basis.n_modes == model.n_modes and basis.n_dofs == model.shapes.shape[0]
    np.testing.assert_allclose(basis.omega, model.omega_k, rtol=1e-15)
    for n in model.nodes:
        for c in range(1, 7):
            assert basis.row(int(n), c) == model.row(n, c)
    # API: .modal_damping_matrix() -> (n, n) real always
    np.testing.assert_allclose(basis.modal_damping_matrix(), model.beta(), rtol=1e-14, atol=0)


@pytest.mark.parametrize("case", ["diag_beta", "full_beta"])
def test_a_model_keeps_the_inputs_it_was_built_from(ptc, case):
    # The model and its results depend on what was validated: changing the caller's arrays in
    # place afterwards (shapes, frequencies, damping, a mount's stiffness, a table, the inertia)
    # must change nothing, and the package's own copies refuse to be changed in place.
    model = ref.random_model(**CASES[case], tables=True)
    Fp, _ = ref.random_loads(400 + CASES[case]["seed"], model, len(SWEEP))
    outs = outputs_for(model)
    Q, q = ref.solve_dense(model, SWEEP, Fp)
    shapes, freqs = model.shapes.copy(), np.asarray(model.frequencies, float).copy()
    if model.beta_full is not None:
        damping = np.asarray(model.beta_full, float).copy()
        basis = ptc.ModalBasis(shapes, freqs, damping_matrix=damping, nodes=model.nodes)
    else:
        damping = np.asarray(model.zeta, float).copy()
        basis = ptc.ModalBasis(shapes, freqs, damping=damping, nodes=model.nodes)
    tables = [(m.stiffness.frequencies.copy(), m.stiffness.values.copy()) for m in model.mounts]
    positions = [np.asarray(m.position, float).copy() for m in model.mounts]
    mounts = [ptc.Mount(p, ptc.Table(tf, tv), damping=ptc.Table(m.damping.frequencies, m.damping.values),
                        loss_factor=ptc.Table(m.loss_factor.frequencies, m.loss_factor.values),
                        axes=m.axes, node=m.node) for p, (tf, tv), m in zip(positions, tables, model.mounts)]
    inertia, cg = np.asarray(model.inertia, float).copy(), np.asarray(model.cg, float).copy()
    pm = ptc.CoupledModel(ptc.Powertrain(model.mass, cg, inertia), mounts, basis)
    first = pm.frequency_response(SWEEP, powertrain_load=Fp, outputs=outs)
    for a in [shapes, freqs, damping, inertia, cg, *positions, *(v for t in tables for v in t)]:
        a *= 1.5
    again = pm.frequency_response(SWEEP, powertrain_load=Fp, outputs=outs)
    np.testing.assert_array_equal(again.outputs, first.outputs)
    np.testing.assert_array_equal(again.powertrain, first.powertrain)
    ref.assert_close(again.powertrain, Q, 1e-10, "Q^p after the caller changed its arrays")
    ref.assert_close(again.outputs, ref.outputs(model, q, outs), 1e-10, "outputs after the caller changed its arrays")
    for own in [pm.chassis.shapes, pm.chassis.frequencies, mounts[0].stiffness.values, pm.powertrain.inertia]:
        with pytest.raises(ValueError, match="read-only"):
            own[0] *= 2.0


def test_a_mount_keeps_its_own_stiffness_damping_and_axes(ptc):
    # Arrays given to a Mount and changed afterwards (a negative stiffness among them) change
    # neither the mount nor a model built from it: the model answers as the dense solve of the
    # values that were validated.
    model = ref.random_model(**CASES["diag_beta"])
    Fp, _ = ref.random_loads(7, model, len(SWEEP))
    Q, q = ref.solve_dense(model, SWEEP, Fp)
    given = [(np.asarray(m.stiffness, float).copy(), np.asarray(m.damping, float).copy(),
              np.asarray(m.axes, float).copy()) for m in model.mounts]
    mounts = [ptc.Mount(m.position, k, damping=c, loss_factor=m.loss_factor, axes=ax, node=m.node)
              for m, (k, c, ax) in zip(model.mounts, given)]
    pm = ptc.CoupledModel(ptc.Powertrain(model.mass, model.cg, model.inertia), mounts, ref.to_package_basis(model, ptc))
    for k, c, ax in given:
        k *= -1.0
        c *= 3.0
        ax[:] = ax[::-1]
    r = pm.frequency_response(SWEEP, powertrain_load=Fp)
    ref.assert_close(r.powertrain, Q, 1e-10, "Q^p after the caller changed the mount arrays")
    assert all((np.asarray(m.stiffness) > 0).all() for m in mounts)
