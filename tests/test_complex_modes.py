"""The complex-mode route of a full modal damping β against the dense (6 + n) factorisation.

The dense route (``route="dense"``) solves eq. 25 as it stands and is the reference: every
quantity of a Response through the chassis's complex modes must equal it to round-off (1e-10
relative), for random PSD β, a β dominated by one discrete damper, a diagonal β through the
complex modes on request, frequency tables on the mounts, several load cases, chassis loads,
the approximations and ρ(D), and at the exact resonance of an undamped and of a lightly damped
mode. The physical direct FE solve of a frame with discrete dampers is in test_fe_direct.py.
"""
import numpy as np
import pytest

import ptcoupling as ptc
from ptcoupling.errors import InputError

RTOL = 1e-10
NODES = [1, 2, 3, 4]


def worst(a, b):
    """max over frequencies of ‖a_f − b_f‖ / ‖b_f‖."""
    a = np.asarray(a).reshape(len(a), -1)
    b = np.asarray(b).reshape(len(b), -1)
    return float((np.linalg.norm(a - b, axis=1) / np.linalg.norm(b, axis=1)).max())


def basis_with(beta_kind, n=24, seed=0, undamped=None, zeta_light=None):
    """A random basis on 4 nodes × 6 DOF + a few more nodes, with a β of the given kind."""
    rng = np.random.default_rng(seed)
    n_nodes = 8
    shapes = 0.05 * rng.standard_normal((6 * n_nodes, n))
    hz = np.sort(rng.uniform(4.0, 80.0, n))
    w = 2 * np.pi * hz
    if beta_kind == "random":
        g = rng.standard_normal((n, n))
        c = g @ g.T / n
        d = np.sqrt(np.diag(c))
        beta = np.outer(np.sqrt(0.04 * w), np.sqrt(0.04 * w)) * c / np.outer(d, d)
    elif beta_kind == "damper":
        # A discrete damper (rank one, dominant) on light proportional damping.
        v = shapes[6 * 6 + 2]  # node 7, z
        beta = 4e4 * np.outer(v, v) + np.diag(2 * 0.005 * w)
    elif beta_kind == "diagonal":
        beta = np.diag(2 * 0.03 * w)
    else:
        raise ValueError(beta_kind)
    if undamped is not None:
        beta[undamped, :] = 0.0
        beta[:, undamped] = 0.0
    if zeta_light is not None:
        k, zeta = zeta_light
        beta[k, :] = 0.0
        beta[:, k] = 0.0
        beta[k, k] = 2 * zeta * w[k]
    beta = 0.5 * (beta + beta.T)
    return ptc.ModalBasis(shapes, hz, damping_matrix=beta, nodes=np.arange(1, n_nodes + 1))


def mounts(table=False):
    k = [ptc.Table([1.0, 100.0], [[3e5, 4e5, 6e5], [5e5, 6e5, 9e5]]) if table else [3e5, 4e5, 6e5],
         [2e5, 3e5, 5e5], [4e5, 2e5, 3e5]]
    axes = np.array([[0.6, -0.8, 0.0], [0.8, 0.6, 0.0], [0.0, 0.0, 1.0]])
    return [ptc.Mount([0.5, 0.3, 0.1], k[0], damping=[150.0, 100.0, 200.0], loss_factor=0.08, node=1),
            ptc.Mount([-0.5, 0.3, 0.0], k[1], damping=80.0, loss_factor=0.1, axes=axes, node=2),
            ptc.Mount([0.0, -0.4, 0.05], k[2], damping=0.0, loss_factor=0.12, node=3)]


def powertrain():
    return ptc.Powertrain(250.0, [0.0, 0.0, 0.2], np.array([[12.0, 0.5, 0.0], [0.5, 18.0, 1.0], [0.0, 1.0, 20.0]]))


def models(basis, table=False):
    m = mounts(table)
    return (ptc.CoupledModel(powertrain(), m, basis),
            ptc.CoupledModel(powertrain(), m, basis, route="dense"))


LOAD = np.array([20.0, -5.0, 40.0, 120.0, 30.0, -15.0])
OUTPUTS = [(4, 3), (5, 1), (7, 3), (2, 6)]
CHASSIS = {(6, 3): 50.0, (8, 2): 10.0 - 4.0j}
FREQS = np.linspace(0.5, 90.0, 157)


def compare(fast, dense, modal=True):
    errors = {"powertrain": worst(fast.powertrain, dense.powertrain),
              "outputs": worst(fast.outputs, dense.outputs),
              "mount_forces": worst(fast.mount_forces, dense.mount_forces)}
    if modal:
        errors["modal"] = worst(fast.modal, dense.modal)
    assert max(errors.values()) < RTOL, errors


@pytest.mark.parametrize("kind", ["random", "damper"])
@pytest.mark.parametrize("table", [False, True])
def test_every_quantity_equals_the_dense_route(kind, table):
    fast_model, dense_model = models(basis_with(kind, seed=3), table)
    assert fast_model.route == "complex_modes", fast_model.route_reason
    assert dense_model.route == "dense"
    for chassis in (None, CHASSIS):
        fast = fast_model.frequency_response(FREQS, powertrain_load=LOAD, chassis_load=chassis, outputs=OUTPUTS)
        dense = dense_model.frequency_response(FREQS, powertrain_load=LOAD, chassis_load=chassis, outputs=OUTPUTS)
        compare(fast, dense)
        outputs_only = fast_model.frequency_response(FREQS, powertrain_load=LOAD, chassis_load=chassis,
                                                     outputs=OUTPUTS, modal=False)
        assert outputs_only.modal is None
        compare(outputs_only, dense, modal=False)


def test_a_diagonal_damping_on_request():
    basis = basis_with("diagonal", seed=4)
    assert basis.is_diagonal_damping
    elimination = ptc.CoupledModel(powertrain(), mounts(), basis)
    complex_modes = ptc.CoupledModel(powertrain(), mounts(), basis, route="complex_modes")
    assert elimination.route == "elimination"
    assert complex_modes.route == "complex_modes"
    a = complex_modes.frequency_response(FREQS, powertrain_load=LOAD, chassis_load=CHASSIS, outputs=OUTPUTS)
    b = elimination.frequency_response(FREQS, powertrain_load=LOAD, chassis_load=CHASSIS, outputs=OUTPUTS)
    compare(a, b)


def test_several_load_cases_share_the_route():
    fast_model, dense_model = models(basis_with("random", seed=5), table=True)
    cases = np.random.default_rng(1).standard_normal((6, 4)) * 50 + 10j
    fast = fast_model.load_cases(FREQS, cases, outputs=OUTPUTS)
    dense = dense_model.load_cases(FREQS, cases, outputs=OUTPUTS)
    for name in ("powertrain", "modal", "outputs", "mount_forces"):
        a, b = getattr(fast, name), getattr(dense, name)
        assert a.shape == b.shape
        # One case at a time (the case axis last).
        for c in range(cases.shape[1]):
            assert worst(a[..., c], b[..., c]) < RTOL, name


@pytest.mark.parametrize("method", ["second_order", "neumann"])
def test_the_approximations_and_the_spectral_radius(method):
    fast_model, dense_model = models(basis_with("damper", seed=6))
    # A fixed number of Neumann terms: the series diverges where ρ(D) >= 1 (in this model's band).
    extra = {"order": 4} if method == "neumann" else {}
    fast = fast_model.frequency_response(FREQS, powertrain_load=LOAD, chassis_load=CHASSIS, outputs=OUTPUTS,
                                         method=method, **extra)
    dense = dense_model.frequency_response(FREQS, powertrain_load=LOAD, chassis_load=CHASSIS, outputs=OUTPUTS,
                                           method=method, **extra)
    compare(fast, dense)
    rho_fast = fast_model.spectral_radius(FREQS)
    rho_dense = dense_model.spectral_radius(FREQS)
    np.testing.assert_allclose(rho_fast, rho_dense, rtol=1e-10, atol=0)


@pytest.mark.parametrize("light", [None, 1e-7])
def test_resonances_of_undamped_and_lightly_damped_modes_hit_exactly(light):
    k = 7
    basis = (basis_with("random", seed=8, undamped=k) if light is None
             else basis_with("random", seed=8, zeta_light=(k, light)))
    fast_model, dense_model = models(basis)
    assert fast_model.route == "complex_modes"
    f0 = basis.frequencies[k]
    freqs = np.sort(np.concatenate([FREQS, [f0, f0 * (1 + 1e-9), f0 * (1 - 1e-6)]]))
    fast = fast_model.frequency_response(freqs, powertrain_load=LOAD, chassis_load=CHASSIS, outputs=OUTPUTS)
    dense = dense_model.frequency_response(freqs, powertrain_load=LOAD, chassis_load=CHASSIS, outputs=OUTPUTS)
    compare(fast, dense)
    assert np.all(np.isfinite(fast.modal))


def test_a_critically_damped_mode_keeps_the_dense_route():
    basis = basis_with("diagonal", seed=9)
    beta = basis.modal_damping_matrix().copy()
    w = 2 * np.pi * basis.frequencies
    beta[3, 3] = 2 * w[3]          # ζ = 1: a defective double pole
    beta[5, 6] = beta[6, 5] = 1.0  # and a full β
    critical = ptc.ModalBasis(basis.shapes, basis.frequencies, damping_matrix=beta, dofs=basis.dofs)
    model = ptc.CoupledModel(powertrain(), mounts(), critical)
    assert model.route == "dense"
    assert "defective" in model.route_reason
    reference = ptc.CoupledModel(powertrain(), mounts(), critical, route="dense")
    a = model.frequency_response(FREQS, powertrain_load=LOAD, outputs=OUTPUTS)
    b = reference.frequency_response(FREQS, powertrain_load=LOAD, outputs=OUTPUTS)
    compare(a, b)


def test_designs_use_the_route():
    """Batched designs with a full β (the sweeps' receptance) equal each design's dense sweep."""
    fast_model, dense_model = models(basis_with("damper", seed=10))
    space = ptc.DesignSpace(fast_model)
    space.add("stiffness", 0, axis="w", bounds=(1e5, 2e6), scale="log")
    space.add("stiffness", 2, axis="u", bounds=(1e5, 2e6), scale="log")
    x = space.from_unit(np.random.default_rng(2).uniform(size=(5, 2)))
    swept = space.evaluate(x, FREQS, powertrain_load=LOAD, chassis_load=CHASSIS, outputs=OUTPUTS,
                           keep=("outputs", "mount_forces"))
    for d in range(len(x)):
        m = ptc.CoupledModel(powertrain(), space.mounts(x[d]), dense_model.chassis, route="dense")
        ref = m.frequency_response(FREQS, powertrain_load=LOAD, chassis_load=CHASSIS, outputs=OUTPUTS)
        assert worst(swept.outputs[d], ref.outputs) < RTOL
        assert worst(swept.mount_forces[d], ref.mount_forces) < RTOL


def test_bad_route_is_refused():
    with pytest.raises(InputError, match="route"):
        ptc.CoupledModel(powertrain(), mounts(), basis_with("random"), route="fast")


def test_overdamped_modes_give_real_poles_on_the_route():
    """A mode at ζ = 3, coupled to the others by the damping: two real poles, solved exactly."""
    basis = basis_with("random", seed=11)
    beta = basis.modal_damping_matrix().copy()
    w = 2 * np.pi * basis.frequencies
    beta[2, 2] = 6 * w[2]
    fast_model, dense_model = models(ptc.ModalBasis(basis.shapes, basis.frequencies, damping_matrix=beta,
                                                    dofs=basis.dofs))
    assert fast_model.route == "complex_modes", fast_model.route_reason
    fast = fast_model.frequency_response(FREQS, powertrain_load=LOAD, chassis_load=CHASSIS, outputs=OUTPUTS)
    dense = dense_model.frequency_response(FREQS, powertrain_load=LOAD, chassis_load=CHASSIS, outputs=OUTPUTS)
    compare(fast, dense)


def test_a_short_sweep_of_a_large_basis_does_not_wait_for_the_eigen_solution():
    """Beyond a few hundred modes a sweep of a few frequencies takes the dense route (its size
    decides, not whether the complex modes exist yet); both sweeps equal the dense reference."""
    rng = np.random.default_rng(12)
    n = 420
    shapes = 0.05 * rng.standard_normal((24, n))
    hz = np.sort(rng.uniform(2.0, 200.0, n))
    s = np.sqrt(0.04 * 2 * np.pi * hz)
    g = rng.standard_normal((n, 8))
    beta = np.outer(s, s) * (np.eye(n) + 0.1 * (g @ g.T) / 8)
    basis = ptc.ModalBasis(shapes, hz, damping_matrix=0.5 * (beta + beta.T), nodes=NODES)
    fast_model, dense_model = models(basis)
    f = np.linspace(1.0, 50.0, 5)
    short = fast_model.frequency_response(f, powertrain_load=LOAD, outputs=[(4, 3)])
    assert fast_model.route == "complex_modes"     # what a long sweep takes (computes the modes)
    after = fast_model.frequency_response(f, powertrain_load=LOAD, outputs=[(4, 3)])
    f_long, outputs = np.linspace(1.0, 50.0, 300), [(4, 3), (4, 1), (3, 2)]
    long = fast_model.frequency_response(f_long, powertrain_load=LOAD, outputs=outputs)
    long_reference = dense_model.frequency_response(f_long, powertrain_load=LOAD, outputs=outputs)
    compare(long, long_reference)
    reference = dense_model.frequency_response(f, powertrain_load=LOAD, outputs=[(4, 3)])
    compare(short, reference)
    compare(after, reference)


def test_rigid_body_modes():
    """An undamped mode at 0 Hz is a defective double pole: refused, the dense route solves.
    With damping on it (a free chassis held by dampers) its poles are 0 and −β_kk: accepted."""
    basis = basis_with("random", seed=13)
    hz = basis.frequencies.copy()
    hz[0] = 0.0
    beta = basis.modal_damping_matrix().copy()
    beta[0, :] = beta[:, 0] = 0.0
    free = ptc.ModalBasis(basis.shapes, hz, damping_matrix=beta, dofs=basis.dofs)
    model = ptc.CoupledModel(powertrain(), mounts(), free)
    assert model.route == "dense"
    assert "rigid-body" in model.route_reason
    beta[0, 0] = 3.0
    beta[0, 4] = beta[4, 0] = 0.5
    damped = ptc.ModalBasis(basis.shapes, hz, damping_matrix=beta, dofs=basis.dofs)
    fast_model, dense_model = models(damped)
    assert fast_model.route == "complex_modes", fast_model.route_reason
    fast = fast_model.frequency_response(FREQS, powertrain_load=LOAD, chassis_load=CHASSIS, outputs=OUTPUTS)
    dense = dense_model.frequency_response(FREQS, powertrain_load=LOAD, chassis_load=CHASSIS, outputs=OUTPUTS)
    compare(fast, dense)


def test_repeated_natural_frequencies():
    """Pairs of equal natural frequencies (a symmetric structure): the check's test frequencies
    avoid them, the route is taken and agrees with the dense one."""
    basis = basis_with("damper", seed=14)
    hz = basis.frequencies.copy()
    hz[1::2] = hz[0::2]
    repeated = ptc.ModalBasis(basis.shapes, hz, damping_matrix=basis.modal_damping_matrix(), dofs=basis.dofs)
    fast_model, dense_model = models(repeated)
    assert fast_model.route == "complex_modes", fast_model.route_reason
    fast = fast_model.frequency_response(FREQS, powertrain_load=LOAD, outputs=OUTPUTS)
    dense = dense_model.frequency_response(FREQS, powertrain_load=LOAD, outputs=OUTPUTS)
    compare(fast, dense)


def test_sensitivities_take_the_route():
    """Exact derivatives with respect to mount rates, positions and loss factors through the
    complex modes (a pole hit exactly among the frequencies) equal the dense route's, and
    central differences of the response."""
    k = 5
    basis = basis_with("damper", seed=15, undamped=k)
    fast_model, dense_model = models(basis)
    freqs = np.sort(np.concatenate([FREQS[::3], [basis.frequencies[k]]]))
    spaces = []
    for model in (fast_model, dense_model):
        space = ptc.DesignSpace(model)
        space.add("stiffness", 0, axis="w", bounds=(1e5, 2e6), scale="log")
        space.add("position", 1, axis="x", bounds=(-0.05, 0.05))
        space.add("loss_factor", 2, bounds=(0.05, 0.3))
        spaces.append(space)
    x = spaces[0].x0
    fast, dense = (s.sensitivity(x, freqs, powertrain_load=LOAD, chassis_load=CHASSIS, outputs=OUTPUTS)
                   for s in spaces)
    for name in ("powertrain", "outputs", "mount_forces"):
        a, b = getattr(fast, name), getattr(dense, name)
        for p in range(len(x)):
            assert worst(a[..., p], b[..., p]) < 1e-9, (name, p)
    # Central differences of the stiffness variable, on the complex-mode route.
    h = 1e-4 * x[0]
    up, down = (spaces[0].model(x + s * np.array([h, 0, 0])).frequency_response(
        freqs, powertrain_load=LOAD, chassis_load=CHASSIS, outputs=OUTPUTS) for s in (1, -1))
    fd = (up.outputs - down.outputs) / (2 * h)
    assert worst(fast.outputs[..., 0], fd) < 1e-5
