"""Validation ladder level 1 and 4 (docs/method.md) on a small FE ladder frame.

- Level 1: with the full modal basis (count = all free DOFs, dense eigensolution) the modal coupled
  solution (CoupledModel, method="exact") equals the physical solution of
  ``[K − ω²M + jωC]`` assembled with the powertrain and the mounts (ptcoupling.fe.direct_response).
- direct_response itself equals a dense numpy assembly written here from docs/method.md (eq. 9 T_i,
  mount blocks [[TᵀkT, −Tᵀk], [−kT, k]], M^p = diag(m I3, I_G)).
- Level 4: truncated bases converge to the direct solution as modes are added.

Round-off: direct_response and the dense assembly here agree to ~1e-11. The modal route carries the
error of the dense eigensolution (backward error ~eps·‖K‖ with ‖K‖/‖M‖ ~ 1e11 on this frame), amplified
near the lightly damped suspension modes: observed up to 4e-9 at 5.37 Hz (next to the 5.378 Hz mode)
with Rayleigh damping, ~3e-10 elsewhere; the bound is the brief's 1e-8. (A plain scipy eigh basis gives
1.1e-9 there, a diag(M)^-1/2-scaled one 4e-10: the dense path of fe/eigen.py scales.)
"""
import numpy as np
import pytest

import ptcoupling as ptc

TWO_PI = 2.0 * np.pi
RTOL = 1e-8
FREQS = np.linspace(1.0, 60.0, 28)
OUTPUTS = [(4, 3), (22, 2), (23, 3), (14, 6), (3, 1), (1, 3)]
PT_LOAD = np.array([50.0, -20.0, 100.0, 30.0, 220.0, -40.0])


def rotation(seed):
    q, r = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def ladder(dampers=False, rayleigh=True, supports=False):
    """Two rails (7 nodes each) and three cross members on four corner springs: 17 nodes, 102 DOF."""
    frame = ptc.fe.Frame()
    x = np.linspace(0.0, 2.4, 7)
    frame.add_nodes(np.arange(1, 8), np.column_stack([x, np.full(7, 0.45), np.zeros(7)]))
    frame.add_nodes(np.arange(11, 18), np.column_stack([x, np.full(7, -0.45), np.zeros(7)]))
    frame.add_nodes([21, 22, 23], [[0.0, 0.0, 0.02], [1.6, 0.0, 0.02], [2.4, 0.0, 0.02]])
    steel = ptc.fe.Material(210e9, 0.3, 7850.0)
    rail = ptc.fe.BeamSection.rectangular_tube(0.05, 0.10, 0.003)
    cross = ptc.fe.BeamSection.rectangular_tube(0.04, 0.06, 0.003, nonstructural_mass=2.0)
    frame.add_beams(np.column_stack([np.arange(1, 7), np.arange(2, 8)]), rail, steel)
    frame.add_beams(np.column_stack([np.arange(11, 17), np.arange(12, 18)]), rail, steel, orientation=(0.1, 0.0, 1.0))
    frame.add_beams([[1, 21], [21, 11], [5, 22], [22, 15], [7, 23], [23, 17]], cross, steel)
    for n in (2, 4, 12, 14):
        frame.add_mass(n, 15.0, inertia=np.diag([0.2, 0.3, 0.25]))
    for n in (1, 7, 11, 17):
        if supports and n in (1, 11):
            continue
        frame.add_spring(n, [1.5e4, 1.5e4, 3e4], damping=[300.0, 300.0, 800.0] if dampers else None)
    if dampers:
        frame.add_spring(3, np.zeros(6), damping=[0, 0, 150.0, 5.0, 0, 0], to=13)
    if rayleigh:
        frame.rayleigh_damping(1.5, 2e-5)
    if supports:
        frame.fix([1, 11])
        frame.fix(23, components=(3,))      # a mount node with a supported translation
    return frame


def powertrain():
    inertia = np.array([[6.0, 0.4, -0.3], [0.4, 9.0, 0.5], [-0.3, 0.5, 8.0]])
    return ptc.Powertrain(180.0, [1.25, 0.02, 0.35], inertia)


def mounts():
    """Three mounts with rotated axes, loss factors and damping; the last two share node 23."""
    return [ptc.Mount([0.8, 0.45, 0.12], [2e5, 1.5e5, 3e5], damping=[200.0, 150.0, 300.0], loss_factor=0.1,
                      axes=rotation(1), node=3),
            ptc.Mount([2.4, 0.12, 0.10], [1e5, 2e5, 2.5e5], damping=[100.0, 120.0, 80.0], loss_factor=0.05,
                      axes=rotation(2), node=23),
            ptc.Mount([2.4, -0.12, 0.14], [1.2e5, 1.8e5, 2.2e5], damping=0.0, loss_factor=0.15,
                      axes=rotation(3), node=23)]


def chassis_load(nfreq):
    ramp = np.linspace(0.5, 2.0, nfreq)
    return {(4, 3): 100.0, (22, 1): 50j * ramp, (13, 5): 8.0 - 3.0j, (23, 3): 40.0}


def worst(a, b):
    """max over frequencies of ‖a_f − b_f‖ / ‖b_f‖."""
    a = np.asarray(a).reshape(len(a), -1)
    b = np.asarray(b).reshape(len(b), -1)
    return float((np.linalg.norm(a - b, axis=1) / np.linalg.norm(b, axis=1)).max())


# ------------------------------------------------------------------------------------------
# independent dense assembly of the physical system
# ------------------------------------------------------------------------------------------
def T_matrix(position, cg):
    x, y, z = np.asarray(position, dtype=float) - np.asarray(cg, dtype=float)
    return np.array([[1.0, 0.0, 0.0, 0.0, z, -y],
                     [0.0, 1.0, 0.0, -z, 0.0, x],
                     [0.0, 0.0, 1.0, y, -x, 0.0]])


def mount_k(mount_spec, omega):
    k, c, eta, axes = mount_spec
    return axes @ np.diag(k * (1 + 1j * eta) + 1j * omega * c) @ axes.T


MOUNT_SPECS = [  # the same data as mounts(), written out (k, c, η, R)
    (np.array([2e5, 1.5e5, 3e5]), np.array([200.0, 150.0, 300.0]), 0.1, rotation(1)),
    (np.array([1e5, 2e5, 2.5e5]), np.array([100.0, 120.0, 80.0]), 0.05, rotation(2)),
    (np.array([1.2e5, 1.8e5, 2.2e5]), np.zeros(3), 0.15, rotation(3)),
]


def dense_physical(frame, freqs, pt_load=None, ch_load=None):
    """Q^p (F, 6), chassis field (F, N), mount forces (F, Nm, 3) of the dense physical system."""
    ms = mounts()      # positions and nodes only: M^p, CG and k(ω) are written out below
    k, m, c = (a.toarray() for a in frame.matrices())
    n = frame.n_dofs
    index = {int(v): i for i, v in enumerate(frame.node_ids)}
    keep = np.concatenate([frame.free_dofs(), n + np.arange(6)])
    mp = np.zeros((6, 6))
    mp[:3, :3] = 180.0 * np.eye(3)
    mp[3:, 3:] = [[6.0, 0.4, -0.3], [0.4, 9.0, 0.5], [-0.3, 0.5, 8.0]]
    cg = np.array([1.25, 0.02, 0.35])
    q_pt = np.zeros((len(freqs), 6), dtype=complex)
    field = np.zeros((len(freqs), n), dtype=complex)
    forces = np.zeros((len(freqs), len(ms), 3), dtype=complex)
    for j, f in enumerate(freqs):
        w = TWO_PI * f
        a = np.zeros((n + 6, n + 6), dtype=complex)
        a[:n, :n] = k - w ** 2 * m + 1j * w * c
        a[n:, n:] = -w ** 2 * mp
        rhs = np.zeros(n + 6, dtype=complex)
        if pt_load is not None:
            rhs[n:] = pt_load[j] if np.ndim(pt_load) == 2 else pt_load
        for (node, comp), amp in (ch_load or {}).items():
            rhs[6 * index[node] + comp - 1] += np.broadcast_to(amp, (len(freqs),))[j]
        blocks = []
        for mnt, spec in zip(ms, MOUNT_SPECS):
            t = T_matrix(mnt.position, cg)
            kg = mount_k(spec, w)
            rows = np.concatenate([n + np.arange(6), 6 * index[mnt.node] + np.arange(3)])
            block = np.block([[t.T @ kg @ t, -t.T @ kg], [-kg @ t, kg]])
            a[np.ix_(rows, rows)] += block
            blocks.append((t, kg, 6 * index[mnt.node] + np.arange(3)))
        x = np.zeros(n + 6, dtype=complex)
        x[keep] = np.linalg.solve(a[np.ix_(keep, keep)], rhs[keep])
        q_pt[j] = x[n:]
        field[j] = x[:n]
        for i, (t, kg, rows) in enumerate(blocks):
            forces[j, i] = kg @ (t @ x[n:] - x[rows])
    return q_pt, field, forces


def _check_mount_specs():
    for mnt, (k, c, eta, axes) in zip(mounts(), MOUNT_SPECS):
        np.testing.assert_array_equal(mnt.stiffness, k)
        np.testing.assert_array_equal(mnt.damping, c)
        assert mnt.loss_factor == eta
        np.testing.assert_array_equal(mnt.axes, axes)


# ------------------------------------------------------------------------------------------
# level 1: full modal basis vs direct
# ------------------------------------------------------------------------------------------
FRAMES = {
    "rayleigh": dict(),
    "dampers": dict(dampers=True),
    "supports": dict(supports=True),
    "supports_dampers_no_rayleigh": dict(supports=True, dampers=True, rayleigh=False),
}
LOADS = ["powertrain", "chassis", "both"]


@pytest.fixture(scope="module")
def full_bases():
    out = {}
    for name, kw in FRAMES.items():
        frame = ladder(**kw)
        out[name] = (frame, frame.modes(count=frame.free_dofs().size, dense=True))
    return out


def loads(which, nfreq):
    pt = None
    if which in ("powertrain", "both"):
        # (F, 6) for "both": a frequency-dependent load.
        pt = PT_LOAD if which == "powertrain" else PT_LOAD[None, :] * np.linspace(1, 2, nfreq)[:, None] * (1 + 0.5j)
    ch = chassis_load(nfreq) if which in ("chassis", "both") else None
    return pt, ch


@pytest.mark.parametrize("load", LOADS)
@pytest.mark.parametrize("case", list(FRAMES))
def test_full_modal_basis_equals_direct(full_bases, case, load):
    frame, basis = full_bases[case]
    assert basis.n_modes == frame.free_dofs().size
    assert basis.is_diagonal_damping == (not FRAMES[case].get("dampers", False))
    pt_load, ch_load = loads(load, FREQS.size)
    model = ptc.CoupledModel(powertrain(), mounts(), basis)
    # Discrete dampers make β full: the chassis's complex modes solve it.
    assert model.route == ("complex_modes" if FRAMES[case].get("dampers") else "elimination"), model.route_reason
    modal = model.frequency_response(
        FREQS, powertrain_load=pt_load, chassis_load=ch_load, outputs=OUTPUTS, method="exact")
    direct = ptc.fe.direct_response(frame, powertrain(), mounts(), FREQS, powertrain_load=pt_load,
                                    chassis_load=ch_load, outputs=OUTPUTS)
    assert direct.method == "direct"
    assert direct.powertrain.shape == (FREQS.size, 6)
    assert direct.outputs.shape == (FREQS.size, len(OUTPUTS))
    assert direct.mount_forces.shape == (FREQS.size, 3, 3)
    assert [tuple(o) for o in direct.output_labels] == OUTPUTS
    errors = {"powertrain": worst(modal.powertrain, direct.powertrain),
              "outputs": worst(modal.outputs, direct.outputs),
              "mount_forces": worst(modal.mount_forces, direct.mount_forces)}
    assert max(errors.values()) < RTOL, errors
    # The local-axes forces come from the same global ones.
    assert worst(modal.mount_forces_local(), direct.mount_forces_local()) < RTOL
    if FRAMES[case].get("supports"):
        # (1, 3) is supported: zero in both.
        assert np.all(direct.outputs[:, OUTPUTS.index((1, 3))] == 0)
        assert np.all(direct.outputs[:, OUTPUTS.index((23, 3))] == 0)


def test_direct_equals_dense_physical_assembly():
    _check_mount_specs()
    for kw in FRAMES.values():
        frame = ladder(**kw)
        for load in LOADS:
            pt_load, ch_load = loads(load, FREQS.size)
            direct = ptc.fe.direct_response(frame, powertrain(), mounts(), FREQS, powertrain_load=pt_load,
                                            chassis_load=ch_load, outputs=OUTPUTS, field=True)
            q_pt, field, forces = dense_physical(frame, FREQS, pt_load, ch_load)
            assert worst(direct.powertrain, q_pt) < 1e-10, (kw, load)
            assert worst(direct.field, field) < 1e-10, (kw, load)
            assert worst(direct.mount_forces, forces) < 1e-10, (kw, load)


def test_field_rows_agree_with_outputs():
    frame = ladder(supports=True, dampers=True)
    every = [(int(nd), c) for nd in frame.node_ids for c in range(1, 7)]
    r = ptc.fe.direct_response(frame, powertrain(), mounts(), FREQS[::4], powertrain_load=PT_LOAD,
                               chassis_load=chassis_load(FREQS[::4].size), outputs=every, field=True)
    assert r.field.shape == (FREQS[::4].size, frame.n_dofs)
    assert r.field.dtype == np.complex128
    # Row order of the field is the frame's: node-major, 6 per node.
    np.testing.assert_array_equal(r.field, r.outputs)
    assert np.all(r.field[:, frame.fixed_dofs()] == 0)
    # Node 21 only joins the two clamped nodes 1 and 11 and carries no load: it stays at rest.
    moving = np.setdiff1d(frame.free_dofs(), 6 * 14 + np.arange(6))
    assert list(frame.node_ids).index(21) == 14
    assert np.all(r.field[:, 6 * 14:6 * 15] == 0) and np.abs(r.field[:, moving]).min() > 0
    plain = ptc.fe.direct_response(frame, powertrain(), mounts(), FREQS[::4], powertrain_load=PT_LOAD,
                                   chassis_load=chassis_load(FREQS[::4].size), outputs=OUTPUTS)
    assert plain.field is None
    np.testing.assert_array_equal(plain.outputs, r.outputs[:, [every.index(o) for o in OUTPUTS]])


def test_direct_mount_forces_balance_powertrain():
    # Free powertrain: M^p (−ω²) Q^p = F^p − Σ T_iᵀ f_i (f_i the force on the chassis).
    frame = ladder()
    r = ptc.fe.direct_response(frame, powertrain(), mounts(), FREQS, powertrain_load=PT_LOAD)
    mp = powertrain().mass_matrix
    cg = powertrain().cg
    for j, f in enumerate(FREQS):
        w = TWO_PI * f
        lhs = -w ** 2 * mp @ r.powertrain[j]
        rhs = PT_LOAD - sum(T_matrix(m.position, cg).T @ r.mount_forces[j, i] for i, m in enumerate(mounts()))
        assert np.linalg.norm(lhs - rhs) < 1e-9 * np.linalg.norm(PT_LOAD)


# ------------------------------------------------------------------------------------------
# level 4: truncation
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["rayleigh", "dampers"])
def test_truncated_bases_converge(case):
    frame = ladder(**FRAMES[case])
    levels = [8, 24, 64, frame.free_dofs().size]
    first = frame.modes(count=levels[0], dense=True)
    freqs = np.linspace(1.0, 0.9 * first.frequencies[-1], 24)     # below the highest kept mode
    direct = ptc.fe.direct_response(frame, powertrain(), mounts(), freqs, powertrain_load=PT_LOAD, outputs=OUTPUTS)
    errors = []
    for n in levels:
        basis = frame.modes(count=n, dense=True)
        r = ptc.CoupledModel(powertrain(), mounts(), basis).frequency_response(
            freqs, powertrain_load=PT_LOAD, outputs=OUTPUTS)
        errors.append(max(worst(r.powertrain, direct.powertrain), worst(r.outputs, direct.outputs),
                          worst(r.mount_forces, direct.mount_forces)))
    assert errors[0] > 1e-2                         # the coarsest basis is visibly truncated
    assert all(b < 0.5 * a for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < RTOL


def test_direct_falls_back_to_partial_pivoting_when_the_symmetric_factorisation_fails(monkeypatch):
    """A symmetric-mode factorisation that returns garbage must not reach the user: the solve
    retries with SuperLU's partial pivoting and still equals the dense physical solution."""
    from ptcoupling.fe import direct as direct_module
    real_splu = direct_module.spla.splu

    class Garbage:
        def solve(self, rhs):
            return np.full_like(rhs, np.nan)

    def splu(a, **kwargs):
        return Garbage() if kwargs.get("options", {}).get("SymmetricMode") else real_splu(a, **kwargs)

    monkeypatch.setattr(direct_module.spla, "splu", splu)
    frame = ladder()
    freqs = np.array([3.0, 17.0])
    load = np.array([0, 0, 40.0, 15.0, -8.0, 0])
    got = ptc.fe.direct_response(frame, powertrain(), mounts(), freqs, powertrain_load=load, field=True)
    q_pt, field, forces = dense_physical(frame, freqs, pt_load=load)
    assert worst(got.powertrain, q_pt) < 1e-10
    assert worst(got.field, field) < 1e-10
