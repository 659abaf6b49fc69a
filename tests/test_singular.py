"""A singular coupled system raises SingularSystemError in every route, and only where it is.

A powertrain held by one mount, by two, or by mounts all at one point is free to rotate at
0 Hz: the coupled system of eq. 25 is singular there. Each route (the batched compliance form,
its general form, the per-frequency scalar route, the dense full-β route, each SIMD path, and
the FE model's direct solve) must say so instead of returning rounding noise that looks like a
response. The independent check is numpy: the condition number of the dense eq. 25 matrix, rows
and columns equilibrated, is beyond any useful precision at 0 Hz, and ordinary a little above
it, where the package must still agree with numpy's dense solve.
"""
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import ptcoupling as ptc
import reference as ref

TESTS = pathlib.Path(__file__).parent

#: Mount sets that leave the powertrain a rigid-body motion at 0 Hz.
UNDER_RESTRAINED = ("one mount", "two mounts", "all at one point")


def _model(kind, *, full_beta=False, zero_axis=False, seed=3):
    model = ref.random_model(seed, n_nodes=6, n_modes=10, n_mounts=3, full_beta=full_beta)
    mounts = model.mounts
    if kind == "one mount":
        mounts = mounts[:1]
    elif kind == "two mounts":
        mounts = mounts[:2]
    elif kind == "all at one point":
        mounts = [ref.replace(m, position=mounts[0].position) for m in mounts]
    if zero_axis:
        # No stiffness along one local axis: the compliance form has no K⁻¹ and declines.
        mounts = [ref.replace(m, stiffness=np.array([m.stiffness[0], m.stiffness[1], 0.0])) for m in mounts]
    return ref.replace(model, mounts=mounts)


def _equilibrated_condition(a):
    """κ₂ of a with rows, then columns, scaled by their largest magnitudes (numpy's SVD)."""
    m = np.abs(a)
    r = m.max(axis=1)
    c = (m / r[:, None]).max(axis=0)
    sigma = np.linalg.svd(a / r[:, None] / c[None, :], compute_uv=False)
    return sigma[0] / sigma[-1]


LOAD = np.array([100.0, -40.0, 250.0, 30.0, -20.0, 10.0], dtype=complex)


@pytest.mark.parametrize("kind", UNDER_RESTRAINED)
@pytest.mark.parametrize("route", ["compliance form", "general form", "dense (full beta)"])
def test_under_restrained_powertrain_at_zero_hz_is_singular_in_every_exact_route(kind, route):
    model = _model(kind, full_beta=route == "dense (full beta)", zero_axis=route == "general form")
    assert _equilibrated_condition(ref.dense_matrix(model, 0.0)) > 1e14
    pm = ref.to_package(model, ptc)
    freqs = np.array([0.0, 3.0, 7.0])
    outputs = [(int(model.nodes[0]), 3)]
    with pytest.raises(ptc.SingularSystemError, match=r"singular at 0(\.0)? Hz"):
        pm.frequency_response(freqs, powertrain_load=LOAD, outputs=outputs, method="exact")
    with pytest.raises(ptc.SingularSystemError, match=r"singular at 0(\.0)? Hz"):
        pm.load_cases(freqs, powertrain_loads=np.eye(6), outputs=outputs)
    # A frequency batch that does not hold 0 Hz is solved, and agrees with numpy.
    freqs = np.linspace(0.05, 9.0, 11)
    r = pm.frequency_response(freqs, powertrain_load=LOAD, outputs=outputs, method="exact")
    Q, q = ref.solve_dense(model, freqs, LOAD)
    ref.assert_close(r.powertrain, Q, 1e-9, f"{kind}, {route}: Q^p above 0 Hz")


@pytest.mark.parametrize("kind", UNDER_RESTRAINED)
def test_approximations_and_spectral_radius_refuse_the_same_systems(kind):
    pm = ref.to_package(_model(kind), ptc)
    for method in ("neumann", "second_order", "diagonal"):
        with pytest.raises(ptc.SingularSystemError, match=r"at 0(\.0)? Hz"):
            pm.frequency_response([0.0, 3.0], powertrain_load=LOAD, method=method)
    with pytest.raises(ptc.SingularSystemError, match=r"at 0(\.0)? Hz"):
        pm.spectral_radius([0.0, 3.0])


#: The same sweep in a process of its own, with the environment choosing the kernels.
SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
import numpy as np
import ptcoupling as ptc
import test_singular as ts
for kind in ts.UNDER_RESTRAINED:
    pm = ts.ref.to_package(ts._model(kind), ptc)
    try:
        pm.frequency_response(np.linspace(0.0, 10.0, 20), powertrain_load=ts.LOAD, method="exact")
    except ptc.SingularSystemError as err:
        assert "singular at 0" in str(err), err
    else:
        raise SystemExit(kind + ": no SingularSystemError")
print("ok")
"""


@pytest.mark.parametrize("env", [{"PTCOUPLING_SIMD": "baseline"}, {"PTCOUPLING_SIMD": "avx2"},
                                 {"PTCOUPLING_INTERFACE": "general"}],
                         ids=["baseline", "avx2", "general form only"])
def test_every_kernel_path_refuses_the_singular_systems(env):
    if env.get("PTCOUPLING_SIMD") == "avx2":
        flags = pathlib.Path("/proc/cpuinfo").read_text() if pathlib.Path("/proc/cpuinfo").exists() else ""
        if " avx2" not in flags or " fma" not in flags:
            pytest.skip("this CPU lacks AVX2+FMA")
    proc = subprocess.run([sys.executable, "-c", SCRIPT.format(tests=str(TESTS))],
                          env=dict(os.environ, **env), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0 and proc.stdout.split()[-1] == "ok", proc.stderr[-3000:] + proc.stdout


def _free_free_frame():
    """The README's frame without its suspension springs: six rigid-body modes at 0 Hz."""
    frame = ptc.fe.Frame()
    x = np.linspace(0.0, 3.0, 7)
    frame.add_nodes(np.arange(1, 8), np.column_stack([x, np.full(7, -0.4), np.zeros(7)]))
    frame.add_nodes(np.arange(101, 108), np.column_stack([x, np.full(7, 0.4), np.zeros(7)]))
    steel = ptc.fe.Material(young=210e9, poisson=0.3, density=7850.0)
    rail = ptc.fe.BeamSection.rectangular_tube(width=0.05, height=0.1, thickness=0.004)
    frame.add_beams([(i, i + 1) for i in range(1, 7)] + [(i, i + 1) for i in range(101, 107)], rail, steel)
    frame.add_beams([(i, i + 100) for i in (1, 4, 7)], rail, steel, orientation=(0, 0, 1))
    frame.rayleigh_damping(alpha=0.0, beta=2e-5)
    powertrain = ptc.Powertrain(150.0, cg=[1.5, 0.0, 0.25], inertia=np.diag([4.0, 8.0, 9.0]))
    mounts = [ptc.Mount(p, stiffness=1.5e5, damping=60.0, node=n)
              for p, n in (([1.0, -0.4, 0.1], 3), ([1.0, 0.4, 0.1], 103), ([2.0, 0.0, 0.1], 105))]
    return frame, powertrain, mounts


def test_free_free_chassis_at_zero_hz_is_singular_in_the_modal_and_the_direct_solution():
    frame, powertrain, mounts = _free_free_frame()
    basis = frame.modes(max_frequency=400.0)
    assert np.sum(basis.frequencies < 1e-3) == 6, basis.frequencies[:8]
    # The direct solve's residual is small at 0 Hz: only the condition number shows it singular.
    with pytest.raises(ptc.SingularSystemError, match=r"singular at 0(\.0)? Hz"):
        ptc.fe.direct_response(frame, powertrain, mounts, [0.0, 5.0], powertrain_load=LOAD, outputs=[(7, 3)])
    # Six modes at resonance at 0 Hz: more than the batched solve keeps as unknowns, so the
    # scalar route solves that frequency (with diagonal and with full damping).
    for b in (basis.with_diagonal_damping(), basis):
        model = ptc.CoupledModel(powertrain, mounts, b)
        with pytest.raises(ptc.SingularSystemError, match=r"singular at 0(\.0)? Hz"):
            model.frequency_response([0.0, 5.0], powertrain_load=LOAD, outputs=[(7, 3)])
    # Above 0 Hz the free-free system is regular: modal and direct solutions agree.
    freqs = np.array([0.5, 5.0, 40.0])
    full = ptc.fe.direct_response(frame, powertrain, mounts, freqs, powertrain_load=LOAD, outputs=[(7, 3)])
    modal = ptc.CoupledModel(powertrain, mounts, frame.modes(max_frequency=4000.0)).frequency_response(
        freqs, powertrain_load=LOAD, outputs=[(7, 3)])
    ref.assert_close(modal.powertrain, full.powertrain, 1e-3, "free-free frame above 0 Hz")


@pytest.mark.parametrize("field, value", [("stiffness", 1e19), ("stiffness", 1e100), ("stiffness", 1e154),
                                          ("stiffness", 1e300), ("damping", 1e300), ("loss_factor", 1e300)])
def test_a_mount_too_stiff_for_double_precision_is_named(field, value):
    # Such a mount used to give exact zeros (the response of a rigid link is not zero) or
    # "singular": now the error names the mount and says what to do.
    model = _model("three mounts")
    m = ref.replace(model.mounts[1], **{field: np.full(3, value) if field != "loss_factor" else value})
    pm = ref.to_package(ref.replace(model, mounts=[model.mounts[0], m, model.mounts[2]]), ptc)
    for call in (lambda: pm.frequency_response([5.0, 20.0], powertrain_load=LOAD),
                 lambda: pm.load_cases([5.0, 20.0], powertrain_loads=np.eye(6))):
        with pytest.raises(ptc.InputError, match=r"mounts\[1\] \('m1'\): its dynamic stiffness reaches"):
            call()


def test_stiff_mounts_within_double_precision_are_solved():
    # A thousand times stiffer than the chassis at its node is an ordinary, if stiff, mount.
    model = _model("three mounts")
    model = ref.replace(model, mounts=[ref.replace(m, stiffness=np.full(3, 1e10)) for m in model.mounts])
    freqs = np.array([5.0, 20.0])
    r = ref.to_package(model, ptc).frequency_response(freqs, powertrain_load=LOAD)
    Q, q = ref.solve_dense(model, freqs, LOAD)
    ref.assert_close(r.powertrain, Q, 1e-8, "stiff mounts")
