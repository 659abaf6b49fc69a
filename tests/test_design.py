"""Design spaces, exact sensitivities, objectives and optimisation, against finite differences of
the model itself, a brute-force grid and the first-order conditions."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import ptcoupling as ptc
from ptcoupling import objectives as ob

LOAD = [10.0, -5.0, 30.0, 200.0, 50.0, -80.0]
CHASSIS_LOAD = {(5, 2): 50.0}
OUTPUTS = [(3, 3), (7, 1), (9, 5)]
FREQUENCIES = np.linspace(3.0, 70.0, 25)


def _model(full_damping=False, tables=False, seed=1):
    rng = np.random.default_rng(seed)
    n = 8
    omega = np.linspace(8.0, 60.0, n)
    shapes = 0.05 * rng.standard_normal((60, n))
    if full_damping:
        b = 0.01 * rng.standard_normal((n, n))
        beta = b @ b.T + np.diag(2 * 0.03 * 2 * np.pi * omega)
        basis = ptc.ModalBasis(shapes, omega, damping_matrix=beta)
    else:
        basis = ptc.ModalBasis(shapes, omega, damping=0.03)
    pt = ptc.Powertrain(300.0, [0.1, -0.05, 0.2], np.array([[20, 1, 0.5], [1, 30, 2], [0.5, 2, 25.0]]))
    mounts = []
    for i, p in enumerate([[0.5, 0.3, 0.0], [-0.5, 0.35, 0.1], [0.05, -0.4, -0.1]]):
        axes = Rotation.from_rotvec(rng.standard_normal(3) * 0.4).as_matrix()
        k = rng.uniform(2e5, 8e5, 3)
        stiffness = ptc.Table([0, 30, 80], np.outer([1, 1.3, 1.8], k)) if (tables and i == 1) else k
        loss = ptc.Table([0, 50], [0.1, 0.2]) if (tables and i == 2) else 0.1
        mounts.append(ptc.Mount(p, stiffness, rng.uniform(100, 500, 3), loss_factor=loss, axes=axes, node=i + 2))
    return ptc.CoupledModel(pt, mounts, basis)


def _space(model):
    space = ptc.DesignSpace(model)
    space.add("stiffness", [0, 1], axis="w", bounds=(0.01, 1e7))
    space.add("stiffness", 2, bounds=(1e3, 1e7))
    space.add("damping", 1, axis="u", bounds=(0.0, 1e4))
    space.add("loss_factor", [0, 1, 2], bounds=(0.0, 10.0))
    space.add("position", 0, axis="y", bounds=(-0.1, 0.1))
    space.add("position", 2, axis="x", bounds=(-0.1, 0.1))
    space.add("rotation", 1, axis="z", bounds=(-1.0, 1.0))
    space.add("rotation", 2, axis="x", bounds=(-1.0, 1.0))
    x = space.x0.copy()
    x[4], x[6] = 0.02, 0.1
    return space, x


def _step(space, x, p):
    """The central-difference step: 1e-6 of the value for rates and loss factors (a relative
    step balances truncation against round-off), 1e-5 m or rad for positions and angles."""
    kind = space.variables[p].kind
    return 1e-5 if kind in ("position", "rotation") else 1e-6 * abs(x[p])


def _central(space, x, p, evaluate):
    h = _step(space, x, p)
    xp, xm = x.copy(), x.copy()
    xp[p] += h
    xm[p] -= h
    return (evaluate(xp) - evaluate(xm)) / (2 * h)


def _relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


@pytest.mark.parametrize("full_damping", [False, True], ids=["diagonal-beta", "full-beta"])
@pytest.mark.parametrize("tables", [False, True], ids=["constant", "tables"])
def test_response_derivatives_match_central_differences_for_every_variable_kind(full_damping, tables):
    model = _model(full_damping, tables)
    space, x = _space(model)
    s = space.sensitivity(x, FREQUENCIES, powertrain_load=LOAD, chassis_load=CHASSIS_LOAD, outputs=OUTPUTS)
    assert s.powertrain.shape == (25, 6, 8) and s.outputs.shape == (25, 3, 8) and s.mount_forces.shape == (25, 3, 3, 8)
    for p in range(space.size):
        def sweep(xx):
            r = space.model(xx).frequency_response(FREQUENCIES, LOAD, CHASSIS_LOAD, OUTPUTS)
            return np.concatenate([r.powertrain.ravel(), r.outputs.ravel(), r.mount_forces.ravel()])
        fd = _central(space, x, p, sweep)
        exact = np.concatenate([s.powertrain[..., p].ravel(), s.outputs[..., p].ravel(),
                                s.mount_forces[..., p].ravel()])
        assert _relative(exact, fd) < 1e-6, space.names[p]
    # The response is the design's own.
    direct = space.model(x).frequency_response(FREQUENCIES, LOAD, CHASSIS_LOAD, OUTPUTS)
    np.testing.assert_allclose(s.response.outputs, direct.outputs, rtol=1e-13)


@pytest.mark.parametrize("full_damping", [False, True], ids=["diagonal-beta", "full-beta"])
def test_the_adjoint_gradient_equals_the_contraction_of_the_direct_derivatives(full_damping):
    model = _model(full_damping, tables=True)
    space, x = _space(model)
    s = space.sensitivity(x, FREQUENCIES, powertrain_load=LOAD, chassis_load=CHASSIS_LOAD, outputs=OUTPUTS)
    r = s.response
    rng = np.random.default_rng(3)
    gy = rng.standard_normal(r.outputs.shape) + 1j * rng.standard_normal(r.outputs.shape)
    gf = rng.standard_normal(r.mount_forces.shape) * 1e-4 + 0j
    gp = rng.standard_normal(r.powertrain.shape) * 1e3 + 0j
    forward = space.model(x).frequency_response(FREQUENCIES, LOAD, CHASSIS_LOAD, OUTPUTS + space.attach_outputs(),
                                                modal=False)
    g = space._gradient(x, FREQUENCIES, forward, len(OUTPUTS), weight_powertrain=gp, weight_outputs=gy,
                        weight_forces=gf)
    ref = np.real(np.einsum("fk,fkp->p", gy, s.outputs) + np.einsum("fij,fijp->p", gf, s.mount_forces)
                  + np.einsum("fi,fip->p", gp, s.powertrain))
    np.testing.assert_allclose(g, ref, rtol=1e-11, atol=1e-11 * np.abs(ref).max())


def _objectives():
    f = np.linspace(3.0, 70.0, 60)
    return [
        ob.band_level((7, 1), (10, 50), powertrain_load=LOAD),
        ob.band_level((3, 3), (10, 50), norm="max", quantity="velocity", frequencies=f,
                      powertrain_load=np.tile(LOAD, (60, 1))),
        ob.band_level((9, 5), (5, 60), quantity="displacement", chassis_load=CHASSIS_LOAD),
        ob.mount_force((5, 60), mounts=[0, 2], chassis_load=CHASSIS_LOAD),
        ob.mount_force((5, 60), norm="max", powertrain_load=LOAD),
        2 * ob.band_level((7, 1), (10, 50), powertrain_load=LOAD) + 1e-4 * ob.mount_force((5, 60), powertrain_load=LOAD),
        ob.maximum(ob.band_level((7, 1), (10, 50), powertrain_load=LOAD),
                   ob.band_level((3, 3), (10, 50), powertrain_load=LOAD)),
    ]


@pytest.mark.parametrize("index", range(7))
def test_objective_gradients_match_central_differences(index):
    space, x = _space(_model())
    objective = _objectives()[index]
    value, grad = objective.evaluate(space, x)
    assert value > 0 and objective.exact
    fd = np.array([_central(space, x, p, lambda xx: objective(space, xx)) for p in range(space.size)])
    assert _relative(grad, fd) < 1e-6


@pytest.mark.parametrize("source", ["engine", "order_loads"])
def test_run_up_level_gradient_matches_central_differences_and_the_run_up(source):
    model = _model()
    space, x = _space(model)
    rpm, orders = np.linspace(1000.0, 3000.0, 9), np.array([1.0, 2.0, 4.0])
    if source == "engine":
        engine = ptc.Engine([[0.1 * i - 0.15, 0.0, 0.1] for i in range(4)], [[0, 0, 1]] * 4, [1, 0, 0],
                            bore=0.1, stroke=0.1, conrod=0.16, reciprocating_mass=0.6, firing_order=[1, 3, 4, 2],
                            rotating_unbalance=0.002)
        args = (engine, rpm, orders)
    else:
        loads = np.random.default_rng(0).standard_normal((9, 3, 6)) * 50 + 0j
        engine = ptc.OrderLoads(rpm=rpm, orders=orders, loads=loads)
        args = (engine, None, None)
    for norm in ("max", "rms"):
        objective = ob.run_up_level(*args, (7, 1), norm=norm)
        value, grad = objective.evaluate(space, x)
        overall = space.model(x).run_up(*args, outputs=[(7, 1)]).overall(0)
        expected = overall.max() if norm == "max" else np.sqrt((overall ** 2).mean())
        assert value == pytest.approx(expected, rel=1e-12)
        fd = np.array([_central(space, x, p, lambda xx, o=objective: o(space, xx)) for p in range(space.size)])
        assert _relative(grad, fd) < 1e-6


def test_a_user_function_gets_a_finite_difference_gradient_and_says_so():
    space, x = _space(_model())
    fn = ob.from_response(lambda r: float(np.abs(r.outputs[:, 0]).sum()), FREQUENCIES, powertrain_load=LOAD,
                          outputs=[(7, 1)], label="sum")
    value, grad = fn.evaluate(space, x)
    assert not fn.exact and "finite-difference" in fn.label
    exact = ob.band_level((7, 1), (3, 70), frequencies=FREQUENCIES, quantity="displacement", powertrain_load=LOAD)
    # The same quantity through the exact route: d Σ|y| = Re Σ conj(y)/|y| dy.
    s = space.sensitivity(x, FREQUENCIES, powertrain_load=LOAD, outputs=[(7, 1)])
    y = s.response.outputs[:, 0]
    ref = np.real(np.einsum("f,fp->p", np.conj(y) / np.abs(y), s.outputs[:, 0, :]))
    assert value == pytest.approx(np.abs(y).sum(), rel=1e-12)
    np.testing.assert_allclose(grad, ref, rtol=1e-4, atol=1e-4 * np.abs(ref).max())
    assert exact.exact
    bad = ob.from_response(lambda r: float("nan"), FREQUENCIES, powertrain_load=LOAD)
    with pytest.raises(ptc.InputError, match="returned nan"):
        bad.evaluate(space, x)


def _two_variable_problem():
    model = _model()
    space = ptc.DesignSpace(model)
    space.add("stiffness", [0, 1], axis="w", bounds=(5e4, 5e6), scale="log")
    space.add("damping", [0, 1, 2], bounds=(10.0, 1e4), scale="log")
    objective = ob.band_level((7, 1), (10, 40), powertrain_load=LOAD, frequencies=np.linspace(10, 40, 61))
    return space, objective


def test_slsqp_finds_the_minimum_of_a_brute_force_grid_and_satisfies_the_first_order_conditions():
    space, objective = _two_variable_problem()
    result = ptc.optimize(space, objective, options={"ftol": 1e-14, "maxiter": 200})
    assert result.success, result.message
    g1, g2 = np.geomspace(5e4, 5e6, 41), np.geomspace(10.0, 1e4, 41)
    grid = np.array([[objective(space, [a, b]) for b in g2] for a in g1])
    i, j = np.unravel_index(grid.argmin(), grid.shape)
    assert result.objective_after <= grid.min() + 1e-12
    assert abs(np.log(result.x[0] / g1[i])) <= np.log(g1[1] / g1[0]) + 1e-12
    assert abs(np.log(result.x[1] / g2[j])) <= np.log(g2[1] / g2[0]) + 1e-12
    u = space.to_unit(result.x)
    assert ((u > 1e-6) & (u < 1 - 1e-6)).all()          # an interior optimum
    _, g0 = objective.evaluate(space, space.x0)
    _, g = objective.evaluate(space, result.x)
    scale = space.unit_jacobian(result.x)
    assert np.abs(g * scale).max() <= 1e-6 * np.abs(g0 * space.unit_jacobian(space.x0)).max()
    assert result.evaluations >= result.gradient_evaluations > 0
    assert len(result.history) == result.evaluations


def test_trust_constr_and_differential_evolution_respect_a_constraint():
    space, objective = _two_variable_problem()
    force = ob.mount_force((10, 40), powertrain_load=LOAD, frequencies=np.linspace(10, 40, 61))
    limit = 0.97 * force(space, space.x0)
    for method, options in (("trust-constr", {"maxiter": 300}),
                            ("differential_evolution", {"seed": 1, "maxiter": 15, "popsize": 8, "workers": 2})):
        result = ptc.optimize(space, objective, [force <= limit], method=method, options=options)
        assert result.success, (method, result.message)
        assert result.objective_after <= result.objective_before or result.constraints_before[0] > limit
        assert len(result.history) == result.evaluations > 2 * options["maxiter"] * (method != "trust-constr")
        assert force(space, result.x) <= limit * (1 + 1e-6), method
        assert result.constraints_after[0] == pytest.approx(force(space, result.x), rel=1e-12)
        assert result.objective_after == pytest.approx(objective(space, result.x), rel=1e-12)
        assert "constraint" in result.describe()


def test_a_design_model_reuses_the_core_unless_the_geometry_changes_and_leaves_the_nominal_mounts():
    model = _model()
    space, x = _space(model)
    rates = space.x0.copy()
    rates[0] *= 1.5
    assert space.model(rates)._core is model._core
    moved = space.model(x)
    assert moved._core is not model._core
    assert np.array_equal(model.mounts[0].position, [0.5, 0.3, 0.0])
    mounts = space.mounts(x)
    assert mounts[0].position[1] == pytest.approx(0.32)
    np.testing.assert_allclose(mounts[1].axes, Rotation.from_rotvec([0, 0, 0.1]).as_matrix() @ model.mounts[1].axes,
                               atol=1e-15)
    # Linked mounts keep their ratio; the variable reads in N/m of the first.
    ratio = model.mounts[1].stiffness[2] / model.mounts[0].stiffness[2]
    m2 = space.mounts(rates)
    assert m2[0].stiffness[2] == pytest.approx(rates[0])
    assert m2[1].stiffness[2] / m2[0].stiffness[2] == pytest.approx(ratio)
    # A model rebuilt from scratch gives the same response.
    fresh = ptc.CoupledModel(model.powertrain, mounts, model.chassis)
    a = moved.frequency_response(FREQUENCIES, LOAD, outputs=OUTPUTS).outputs
    b = fresh.frequency_response(FREQUENCIES, LOAD, outputs=OUTPUTS).outputs
    np.testing.assert_allclose(a, b, rtol=1e-13)
    assert "stiffness[0,1].w" in space.describe(x)


def test_bad_design_input_is_refused_with_the_argument_named():
    model = _model()
    space = ptc.DesignSpace(model)
    with pytest.raises(ptc.InputError, match="kind"):
        space.add("mass", 0, bounds=(0, 1))
    with pytest.raises(ptc.InputError, match="mounts"):
        space.add("stiffness", 7, bounds=(1, 1e7))
    with pytest.raises(ptc.InputError, match="cannot be negative"):
        space.add("stiffness", 0, bounds=(-1e5, 1e7))
    with pytest.raises(ptc.InputError, match="loss_factor cannot be negative"):
        space.add("loss_factor", 0, bounds=(-0.1, 1))
    with pytest.raises(ptc.InputError, match="outside"):
        space.add("stiffness", 0, axis="u", bounds=(1e7, 2e7))
    with pytest.raises(ptc.InputError, match="axis"):
        space.add("position", 0, bounds=(-0.1, 0.1))
    with pytest.raises(ptc.InputError, match="log"):
        space.add("damping", 0, bounds=(0, 1e4), scale="log")
    space.add("stiffness", 0, bounds=(1e3, 1e7))
    with pytest.raises(ptc.InputError, match="drives the same"):
        space.add("stiffness", [1, 0], axis="w", bounds=(1e3, 1e7))
    with pytest.raises(ptc.InputError, match=r"x\[0\].*outside the bounds"):
        space.model([2e7])
    with pytest.raises(ptc.InputError, match="x"):
        space.model([np.nan])
    with pytest.raises(ptc.InputError, match="band"):
        ob.band_level((7, 1), (10, 90), frequencies=FREQUENCIES, powertrain_load=LOAD)
    with pytest.raises(ptc.InputError, match="load"):
        ob.band_level((7, 1), (10, 50))
    with pytest.raises(ptc.InputError, match="method"):
        ptc.optimize(space, ob.band_level((7, 1), (10, 50), powertrain_load=LOAD), method="nelder")
    with pytest.raises(ptc.InputError, match="x0"):
        ptc.optimize(space, ob.band_level((7, 1), (10, 50), powertrain_load=LOAD), x0=[1.0])


@pytest.mark.parametrize("make", [
    lambda: ob.mode_frequency("roll"),
    lambda: ob.mode_frequency(2, frame="principal"),
    lambda: ob.mode_window("bounce", 30.0, 40.0),
    lambda: ob.mode_window(0, 1.0, 2.0),
    lambda: ob.mode_energy("roll"),
    lambda: ob.mode_energy(3, dof="u1", frame="principal"),
    lambda: ob.decoupling(95.0, ["roll", "bounce", "yaw"]),
], ids=["frequency", "frequency-principal", "window-below", "window-above", "energy", "energy-dof", "decoupling"])
def test_grounded_mode_objectives_match_central_differences(make):
    model = _model()
    space = ptc.DesignSpace(model)
    for axis in "uvw":
        space.add("stiffness", [0, 1], axis=axis, bounds=(1e3, 1e7))
    space.add("position", 2, axis="x", bounds=(-0.1, 0.1))
    space.add("rotation", 1, axis="y", bounds=(-1.0, 1.0))
    x = space.x0.copy()
    x[3], x[4] = 0.02, 0.1
    objective = make()
    value, grad = objective.evaluate(space, x)
    assert value > 0
    fd = np.array([_central(space, x, p, lambda xx: objective(space, xx)) for p in range(space.size)])
    assert _relative(grad, fd) < 1e-6
    modes = ptc.mounting.grounded_modes(model.powertrain, space.mounts(x), frame=objective.terms[0].frame
                                        if isinstance(objective, ob.Decoupling) else objective.frame)
    if isinstance(objective, ob.ModeFrequency) and objective.mode == "roll":
        assert value == pytest.approx(modes.frequencies[int(np.argmax(modes.energy[3]))], rel=1e-12)


def test_an_optimum_keeps_a_mode_in_its_window_and_decoupled():
    model = _model()
    space = ptc.DesignSpace(model)
    for axis in "uvw":
        space.add("stiffness", [0, 1, 2], axis=axis, bounds=(5e4, 5e6), scale="log")
    seat = ob.band_level((7, 1), (10, 40), powertrain_load=LOAD, frequencies=np.linspace(10, 40, 61))
    roll = ob.mode_frequency("roll")
    result = ptc.optimize(space, seat, [ob.mode_window("roll", 9.0, 12.0) <= 0, ob.decoupling(60, ["roll"]) <= 0],
                          options={"maxiter": 100})
    assert result.success, result.message
    assert 9.0 - 1e-3 <= roll(space, result.x) <= 12.0 + 1e-3
    assert ob.mode_energy("roll")(space, result.x) >= 60 - 1e-3
    assert result.objective_after <= result.objective_before


@pytest.mark.parametrize("axis", [None, "w"])
def test_static_deflection_objective_matches_the_mount_system_and_central_differences(axis):
    model = _model()
    space = ptc.DesignSpace(model)
    space.add("stiffness", [0, 1], axis="w", bounds=(1e3, 1e7))
    space.add("stiffness", 2, bounds=(1e3, 1e7))
    space.add("position", 0, axis="y", bounds=(-0.1, 0.1))
    space.add("rotation", 2, axis="x", bounds=(-1.0, 1.0))
    space.add("rotation", 1, axis="z", bounds=(-1.0, 1.0))
    x = space.x0.copy()
    x[2], x[3], x[4] = 0.02, 0.15, -0.1
    objective = ob.static_deflection(axis=axis, torque=300.0, crank_axis=[1, 0, 0])
    value, grad = objective.evaluate(space, x)
    static = ptc.mounting.static_deflection(model.powertrain, space.mounts(x), torque=300.0, crank_axis=[1, 0, 0])
    local = np.abs(static.mount_deflections)
    assert value == pytest.approx(local.max() if axis is None else local[:, 2].max(), rel=1e-12)
    fd = np.array([_central(space, x, p, lambda xx: objective(space, xx)) for p in range(space.size)])
    assert _relative(grad, fd) < 1e-6


def test_mode_sensitivities_of_a_design_match_central_differences():
    model = _model()
    space = ptc.DesignSpace(model)
    space.add("stiffness", [0, 1], axis="w", bounds=(1e3, 1e7))
    space.add("position", 2, axis="x", bounds=(-0.1, 0.1))
    space.add("rotation", 1, axis="y", bounds=(-1.0, 1.0))
    x = space.x0.copy()
    x[1], x[2] = 0.02, 0.1
    grounded = space.mode_sensitivity(x)
    coupled = space.coupled_mode_sensitivity(x, count=8)
    for p in range(space.size):
        fd_g = _central(space, x, p, lambda xx: ptc.mounting.grounded_modes(model.powertrain, space.mounts(xx)).energy)
        fd_c = _central(space, x, p, lambda xx: space.model(xx).coupled_modes(count=8).frequencies)
        assert np.abs(grounded.d_energy[..., p] - fd_g).max() <= 1e-5 * np.abs(fd_g).max()
        assert _relative(coupled.d_frequencies[:, p], fd_c) < 1e-6
    tabulated = ptc.DesignSpace(_model(tables=True))
    tabulated.add("stiffness", 1, axis="w", bounds=(0.01, 100.0))
    with pytest.raises(ptc.InputError, match="tabulated stiffness"):
        tabulated.mode_sensitivity(tabulated.x0)


def test_mode_objectives_at_a_repeated_pair():
    """A design whose fore-aft and lateral modes coincide (a layout symmetric about y = 0, the u
    rate found by root finding): the frequency objective's gradient is the derivative of the
    pair's mean, the central difference of that mean over the design; the energy of a mode of
    the pair has no gradient (an InputError naming the pair), the energy of another mode has
    its central difference; mode_sensitivity refuses the design unless asked for the mean."""
    from scipy.optimize import brentq
    pt = ptc.Powertrain(180.0, [0.05, 0.0, 0.1], np.array([[9.0, 0, -1.2], [0, 14.0, 0], [-1.2, 0, 16.5]]))
    positions = [(0.5, 0.3, 0.0), (0.5, -0.3, 0.0), (-0.4, 0.35, -0.05), (-0.4, -0.35, -0.05)]
    basis = ptc.ModalBasis(0.05 * np.random.default_rng(3).standard_normal((30, 4)), [30.0, 45.0, 60.0, 80.0],
                           damping=0.03)

    def model(ku):
        return ptc.CoupledModel(pt, [ptc.Mount(p, [ku, 6e4, 3.3e5], node=i + 1) for i, p in enumerate(positions)],
                                basis)

    def split(ku):
        m = ptc.mounting.grounded_modes(pt, model(ku).mounts)
        anti = m.energy[[1, 3, 5]].sum(axis=0) > 50
        return m.frequencies[~anti].min() - m.frequencies[anti].min()

    ku = brentq(split, 4.8e4, 6e4, xtol=1e-9, rtol=1e-15)
    space = ptc.DesignSpace(model(ku))
    space.add("stiffness", 0, axis="u", bounds=(1e4, 1e6))
    space.add("stiffness", 3, axis="v", bounds=(1e4, 1e6))
    x = space.x0.copy()
    with pytest.raises(ptc.InputError, match=r"grounded modes 1 and 2 have \(nearly\) repeated"):
        space.mode_sensitivity(x)
    value, grad = ob.mode_frequency(0).evaluate(space, x)
    f = ptc.mounting.grounded_modes(pt, space.mounts(x)).frequencies
    assert value == pytest.approx(f[0], rel=1e-12)
    for p in range(space.size):
        mean_lam = _central(space, x, p, lambda xx: np.mean(
            (2 * np.pi * ptc.mounting.grounded_modes(pt, space.mounts(xx)).frequencies[:2]) ** 2))
        assert grad[p] == pytest.approx(mean_lam / (8 * np.pi ** 2 * f[0]), rel=1e-6)
    np.testing.assert_allclose(ob.mode_frequency(1).evaluate(space, x)[1], grad, rtol=1e-12)
    with pytest.raises(ptc.InputError, match=r"grounded modes 1 and 2 have \(nearly\) repeated"):
        ob.mode_energy(0).evaluate(space, x)
    assert np.isfinite(ob.mode_energy(0).evaluate(space, x, gradient=False)[0])
    value, grad = ob.mode_energy(2).evaluate(space, x)
    fd = np.array([_central(space, x, p, lambda xx: ptc.mounting.grounded_modes(pt, space.mounts(xx)).energy[
        int(np.argmax(ptc.mounting.grounded_modes(pt, space.mounts(x)).energy[:, 2])), 2]) for p in range(space.size)])
    assert np.abs(fd).max() > 0 and _relative(grad, fd) < 1e-5
    # decoupling needs the energy gradient of a mode short of its bound only.
    value, grad = ob.decoupling(1.0, [0]).evaluate(space, x)
    assert value == 0.0 and np.array_equal(grad, np.zeros(space.size))
    with pytest.raises(ptc.InputError, match=r"grounded modes 1 and 2 have \(nearly\) repeated"):
        ob.decoupling(100.0, [0]).evaluate(space, x)
    with pytest.raises(ptc.InputError, match="repeated: expected 'raise' or 'mean'"):
        space.mode_sensitivity(x, repeated="ignore")


def test_objective_arguments_are_checked_and_per_frequency_loads_cut_to_the_band():
    space, x = _space(_model())
    with pytest.raises(ptc.InputError, match="each mount once"):
        ob.mount_force((5, 60), mounts=[0, 0], powertrain_load=LOAD)
    with pytest.raises(ptc.InputError, match="at least one mount"):
        ob.static_deflection(mounts=[])
    with pytest.raises(ptc.InputError, match="chassis_load"):
        ob.band_level((7, 1), (10, 40), frequencies=FREQUENCIES, chassis_load=[1.0])
    with pytest.raises(ptc.InputError, match="upper"):
        ob.Constraint(ob.band_level((7, 1), (10, 40), powertrain_load=LOAD), upper=float("nan"))
    with pytest.raises(ptc.InputError, match="chained comparison"):
        bool(0.1 <= ob.band_level((7, 1), (10, 40), powertrain_load=LOAD) <= 0.5)
    with pytest.raises(ptc.InputError, match="options"):
        ptc.optimize(space, ob.band_level((7, 1), (10, 40), powertrain_load=LOAD), options=[1])
    # A chassis amplitude given per frequency on the objective's frequencies: the band's part is
    # used, the same as a constant amplitude over the band.
    f = np.linspace(5.0, 50.0, 10)
    per_frequency = ob.band_level((7, 1), (10, 40), frequencies=f, chassis_load={(5, 2): np.full(10, 50.0)})
    constant = ob.band_level((7, 1), (10, 40), frequencies=f, chassis_load={(5, 2): 50.0})
    v1, g1 = per_frequency.evaluate(space, x)
    v2, g2 = constant.evaluate(space, x)
    assert v1 == pytest.approx(v2, rel=1e-14)
    np.testing.assert_allclose(g1, g2, rtol=1e-12)
