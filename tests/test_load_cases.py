"""CoupledModel.load_cases (several powertrain load cases per sweep) vs the dense (6+n) solve of
eq. 25 in tests/reference.py, one load case at a time."""
import numpy as np
import pytest

import reference as ref

TWO_PI = 2.0 * np.pi
RTOL = 1e-10
SWEEP = np.linspace(0.5, 80.0, 37)


@pytest.fixture(scope="module")
def ptc():
    import ptcoupling

    return ptcoupling


CASES = {
    "diag_beta": dict(seed=31),
    "full_beta": dict(seed=32, full_beta=True),
    "tables_shared_node": dict(seed=33, tables=True, shared_node=True),
    "one_mount": dict(seed=34, n_mounts=1),
    "interface_exceeds_modes": dict(seed=35, n_nodes=6, n_modes=4, n_mounts=6),
    "large_basis": dict(seed=36, n_nodes=40, n_modes=120, freq_range=(1.0, 120.0)),
}


def outputs_for(model):
    return [(int(model.nodes[0]), 3), (int(model.nodes[-1]), 1), (int(model.mounts[0].node), 5)]


def check_cases(ptc, model, freqs, loads):
    """loads: (6, L) or (F, 6, L); every case against its own dense solve."""
    pm = ref.to_package(model, ptc)
    outs = outputs_for(model)
    r = pm.load_cases(freqs, loads, outputs=outs)
    F, L = len(freqs), np.shape(loads)[-1]
    full = np.broadcast_to(loads, (F, 6, L))
    assert r.powertrain.shape == (F, 6, L) and r.modal.shape == (F, model.n_modes, L)
    assert r.outputs.shape == (F, len(outs), L) and r.mount_forces.shape == (F, len(model.mounts), 3, L)
    w = TWO_PI * np.asarray(freqs)
    for c in range(L):
        Q, q = ref.solve_dense(model, freqs, full[:, :, c])
        ref.assert_close(ref.stack(r.powertrain[..., c], r.modal[..., c]), ref.stack(Q, q), RTOL, f"[Q;q] case {c}")
        o = ref.outputs(model, q, outs)
        ref.assert_close(r.outputs[..., c], o, RTOL, f"outputs case {c}")
        ref.assert_close(r.acceleration[..., c], -(w[:, None] ** 2) * o, RTOL, f"acceleration case {c}")
        f = ref.mount_forces(model, freqs, Q, q)
        ref.assert_close(r.mount_forces[..., c], f, RTOL, f"mount forces case {c}")
        ref.assert_close(r.mount_forces_local()[..., c], ref.mount_forces_local(model, f), RTOL,
                         f"local mount forces case {c}")
    return r


@pytest.mark.parametrize("case", list(CASES))
def test_unit_loads_give_the_transfer_matrix(ptc, case):
    model = ref.random_model(**CASES[case])
    check_cases(ptc, model, SWEEP, np.eye(6))


@pytest.mark.parametrize("full_beta", [False, True])
def test_frequency_dependent_load_cases(ptc, full_beta):
    model = ref.random_model(41, full_beta=full_beta)
    rng = np.random.default_rng(5)
    loads = rng.standard_normal((SWEEP.size, 6, 3)) + 1j * rng.standard_normal((SWEEP.size, 6, 3))
    check_cases(ptc, model, SWEEP, 100.0 * loads)


@pytest.mark.parametrize("full_beta", [False, True])
def test_outputs_without_modal_coordinates(ptc, full_beta):
    # modal=False: the outputs through the output receptance (β diagonal) or the dense path.
    model = ref.random_model(48, full_beta=full_beta)
    pm = ref.to_package(model, ptc)
    outs = outputs_for(model)
    fk = np.asarray(model.frequencies)
    freqs = np.sort(np.concatenate([SWEEP, fk[[1]]]))
    r = pm.load_cases(freqs, np.eye(6), outputs=outs, modal=False)
    assert r.modal is None and r.outputs.shape == (freqs.size, len(outs), 6)
    for c in range(6):
        Q, q = ref.solve_dense(model, freqs, np.eye(6)[c])
        ref.assert_close(r.powertrain[..., c], Q, RTOL, f"Q case {c}")
        ref.assert_close(r.outputs[..., c], ref.outputs(model, q, outs), RTOL, f"outputs case {c}")
        ref.assert_close(r.mount_forces[..., c], ref.mount_forces(model, freqs, Q, q), RTOL, f"forces case {c}")
    with pytest.raises(ptc.InputError, match="modal"):
        pm.load_cases(freqs, np.eye(6), modal="no")


@pytest.mark.parametrize("full_beta", [False, True])
def test_frequency_response_without_modal_coordinates(ptc, full_beta):
    # frequency_response(modal=False) with powertrain and chassis loads, at a resonance too.
    model = ref.random_model(49, full_beta=full_beta, zeta=0.0 if not full_beta else 0.02)
    pm = ref.to_package(model, ptc)
    outs = outputs_for(model)
    fk = np.asarray(model.frequencies)
    freqs = np.sort(np.concatenate([SWEEP, fk[[1, 4]]])) if not full_beta else SWEEP
    load = np.array([10.0, -5.0, 3.0, 220.0, 1.0, -2.0], dtype=complex)
    chassis = {(int(model.nodes[2]), 2): 150.0 + 20.0j}
    r = pm.frequency_response(freqs, powertrain_load=load, chassis_load=chassis, outputs=outs, modal=False)
    assert r.modal is None and r.outputs.shape == (freqs.size, len(outs))
    Q, q = ref.solve_dense(model, freqs, load, chassis)
    ref.assert_close(r.powertrain, Q, RTOL, "Q")
    ref.assert_close(r.outputs, ref.outputs(model, q, outs), RTOL, "outputs")
    ref.assert_close(r.mount_forces, ref.mount_forces(model, freqs, Q, q), RTOL, "mount forces")
    for bad, what in [("no", "modal"), (None, "modal")]:
        with pytest.raises(ptc.InputError, match=what):
            pm.frequency_response(freqs, powertrain_load=load, modal=bad)
    with pytest.raises(ptc.InputError, match="modal: only method='exact'"):
        pm.frequency_response(freqs, powertrain_load=load, method="second_order", modal=False)


@pytest.mark.parametrize("n_outputs", [1, 8, 12])
def test_outputs_only_receptance_and_modal_routes(ptc, n_outputs):
    # modal=False without a chassis load: up to 8 outputs come from the output receptance
    # Phi_o Delta^-1 Phi_a^T (precomputed products, pair-sum kernel) when that is cheaper,
    # otherwise from Phi_o q; one and six load cases, against the dense solve of eq. 25.
    model = ref.random_model(51, n_nodes=5, n_modes=23)
    pm = ref.to_package(model, ptc)
    outs = [(int(node), comp) for node in model.nodes for comp in range(1, 7)][:n_outputs]
    load = np.array([10.0, -5.0, 3.0, 220.0, 1.0, -2.0], dtype=complex)
    r = pm.frequency_response(SWEEP, powertrain_load=load, outputs=outs, modal=False)
    Q, q = ref.solve_dense(model, SWEEP, load)
    ref.assert_close(r.outputs, ref.outputs(model, q, outs), RTOL, f"{n_outputs} outputs")
    ref.assert_close(r.powertrain, Q, RTOL, "Q")
    cases = pm.load_cases(SWEEP, np.eye(6), outputs=outs, modal=False)
    for c in range(6):
        Q, q = ref.solve_dense(model, SWEEP, np.eye(6)[c])
        ref.assert_close(cases.outputs[..., c], ref.outputs(model, q, outs), RTOL, f"{n_outputs} outputs, case {c}")


def test_one_case_equals_frequency_response(ptc):
    model = ref.random_model(42)
    pm = ref.to_package(model, ptc)
    load = np.array([10.0, -5.0, 3.0, 220.0, 1.0, -2.0], dtype=complex)
    outs = outputs_for(model)
    r1 = pm.load_cases(SWEEP, load[:, None], outputs=outs)
    r0 = pm.frequency_response(SWEEP, powertrain_load=load, outputs=outs)
    Q, q = ref.solve_dense(model, SWEEP, load)
    ref.assert_close(ref.stack(r1.powertrain[..., 0], r1.modal[..., 0]), ref.stack(Q, q), RTOL, "one case")
    ref.assert_close(ref.stack(r0.powertrain, r0.modal), ref.stack(Q, q), RTOL, "frequency_response")


def test_near_and_at_undamped_resonance(ptc):
    # zeta = 0: frequencies at (and next to) the natural frequencies send the batched kernel to
    # the scalar path, which keeps those modes as unknowns.
    model = ref.random_model(43, zeta=0.0, n_modes=10)
    fk = np.asarray(model.frequencies)
    freqs = np.sort(np.concatenate([SWEEP[:20], fk[[2, 5]], fk[[3]] * (1 + 1e-9)]))
    check_cases(ptc, model, freqs, np.eye(6)[:, [0, 3, 5]])
    outs = outputs_for(model)
    r2 = ref.to_package(model, ptc).load_cases(freqs, np.eye(6)[:, [0, 3, 5]], outputs=outs, modal=False)
    for c, unit in enumerate([0, 3, 5]):
        Q, q = ref.solve_dense(model, freqs, np.eye(6)[unit])
        ref.assert_close(r2.outputs[..., c], ref.outputs(model, q, outs), RTOL, f"outputs without modal, case {c}")


@pytest.mark.parametrize("simd", ["baseline", "avx2"])
def test_other_kernel_paths(simd):
    # The vector paths below the best one, in a subprocess (the level is read once per process):
    # load cases (interface and dense paths) and the batched spectral radius.
    import os
    import subprocess
    import sys

    code = (
        "import numpy as np, reference as ref, ptcoupling as ptc\n"
        "m = ref.random_model(44)\n"
        "f = np.linspace(0.5, 80.0, 29)\n"
        "r = ref.to_package(m, ptc).load_cases(f, np.eye(6))\n"
        "for c in range(6):\n"
        "    Q, q = ref.solve_dense(m, f, np.eye(6)[:, c])\n"
        "    ref.assert_close(ref.stack(r.powertrain[..., c], r.modal[..., c]), ref.stack(Q, q), 1e-10, 'case')\n"
        "mf = ref.random_model(49, full_beta=True)\n"
        "rf = ref.to_package(mf, ptc).load_cases(f, np.eye(6)[:, :2])\n"
        "for c in range(2):\n"
        "    Q, q = ref.solve_dense(mf, f, np.eye(6)[:, c])\n"
        "    ref.assert_close(ref.stack(rf.powertrain[..., c], rf.modal[..., c]), ref.stack(Q, q), 1e-10, 'full beta')\n"
        "rho = ref.to_package(m, ptc).spectral_radius(f)\n"
        "want = np.array([ref.spectral_radius_full(m, x) for x in f])\n"
        "np.testing.assert_allclose(rho, want, rtol=1e-9, atol=0)\n"
    )
    env = dict(os.environ, PTCOUPLING_SIMD=simd, PYTHONPATH=os.path.dirname(__file__))
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr


@pytest.mark.parametrize("bad, what", [
    (np.zeros((5, 2)), "powertrain_loads"),
    (np.zeros((6,)), "powertrain_loads"),
    (np.zeros((3, 6, 2)), "powertrain_loads"),  # F = 37 frequencies
    (np.zeros((6, 0)), "powertrain_loads"),
    (np.full((6, 2), np.nan), "powertrain_loads"),
    ("eye", "powertrain_loads"),
])
def test_bad_loads_raise_input_error(ptc, bad, what):
    pm = ref.to_package(ref.random_model(45), ptc)
    with pytest.raises(ptc.InputError, match=what):
        pm.load_cases(SWEEP, bad)


def test_bad_frequencies_and_outputs_raise_input_error(ptc):
    model = ref.random_model(46)
    pm = ref.to_package(model, ptc)
    with pytest.raises(ptc.InputError, match="frequencies"):
        pm.load_cases([-1.0], np.eye(6))
    with pytest.raises(ptc.InputError, match="outputs"):
        pm.load_cases(SWEEP, np.eye(6), outputs=[(99999, 1)])


def test_singular_frequency_is_named(ptc):
    # One mount at the CG: no rotational stiffness at 0 Hz.
    model = ref.random_model(47, n_mounts=1)
    m0 = model.mounts[0]
    model.mounts[0] = ref.Mount(position=model.cg.copy(), stiffness=m0.stiffness, damping=m0.damping,
                                loss_factor=m0.loss_factor, axes=m0.axes, node=m0.node)
    pm = ref.to_package(model, ptc)
    with pytest.raises(ptc.SingularSystemError, match="0 Hz"):
        pm.load_cases([5.0, 0.0], np.eye(6))
