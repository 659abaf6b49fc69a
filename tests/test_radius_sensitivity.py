"""The exact derivatives of ρ(D) with respect to the design variables, and the spectral-radius
objective, against central differences of the model's own ρ(D)."""

import numpy as np
import pytest

import ptcoupling as ptc
from ptcoupling import objectives as ob
from test_design import _model

FREQUENCIES = np.linspace(3.0, 70.0, 25)
#: Two eigenvalues of AB whose moduli are closer than this (relatively) at a test frequency would
#: put a kink of ρ within reach of the difference steps: the test frequencies keep clear of it.
GAP = 1e-3


def _space(model):
    """Every variable kind: a rate along one axis (linked mounts) and along all three, damping, a
    loss factor (all mounts linked), positions and rotations."""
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


def _derivative(space, x, p, evaluate):
    """Fourth-order central differences with a step of 1e-5 of the value for rates and loss
    factors, 1e-5 m or rad for positions and angles: ρ bends sharply near the coupled
    resonances, where a second-order difference would need steps small enough for round-off to
    show."""
    kind = space.variables[p].kind
    h = 1e-5 if kind in ("position", "rotation") else 1e-5 * abs(x[p])

    def at(t):
        xx = x.copy()
        xx[p] += t
        return evaluate(xx)
    return (8 * (at(h) - at(-h)) - (at(2 * h) - at(-2 * h))) / (12 * h)


def _relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def _eigenvalue_gap(model, frequencies):
    """Per frequency, the relative gap between the two largest eigenvalue moduli of AB."""
    gaps = []
    for f in frequencies:
        c = model.coupling_matrix(f)
        m = np.sort(np.abs(np.linalg.eigvals(c.A @ c.B)))[::-1]
        gaps.append((m[0] - m[1]) / m[0])
    return np.array(gaps)


@pytest.mark.parametrize("full_damping", [False, True], ids=["diagonal-beta", "full-beta"])
@pytest.mark.parametrize("tables", [False, True], ids=["constant", "tables"])
def test_radius_derivatives_match_central_differences_for_every_variable_kind(full_damping, tables):
    model = _model(full_damping, tables)
    space, x = _space(model)
    assert _eigenvalue_gap(space.model(x), FREQUENCIES).min() > GAP
    rho, drho = space.spectral_radius_sensitivity(x, FREQUENCIES)
    assert rho.shape == (25,) and drho.shape == (25, space.size)
    np.testing.assert_allclose(rho, space.model(x).spectral_radius(FREQUENCIES), rtol=1e-10)
    for p in range(space.size):
        fd = _derivative(space, x, p, lambda xx: space.model(xx).spectral_radius(FREQUENCIES))
        assert _relative(drho[:, p], fd) < 1e-6, space.names[p]


@pytest.mark.parametrize("norm", ["max", "rms"])
@pytest.mark.parametrize("full_damping", [False, True], ids=["diagonal-beta", "full-beta"])
def test_the_spectral_radius_objective_and_its_gradient(norm, full_damping):
    model = _model(full_damping, tables=True)
    space, x = _space(model)
    given = np.linspace(3.0, 70.0, 90)
    objective = ob.spectral_radius((10, 50), norm=norm, frequencies=given)
    assert objective.exact and "spectral radius" in objective.label
    inside = given[(given >= 10) & (given <= 50)]
    np.testing.assert_array_equal(objective.frequencies, inside)
    rho = space.model(x).spectral_radius(inside)
    value, grad = objective.evaluate(space, x)
    want = rho.max() if norm == "max" else np.sqrt(np.mean(rho ** 2))
    assert value == pytest.approx(want, rel=1e-12)
    assert objective(space, x) == pytest.approx(value, rel=1e-12)
    # What a design's figure plots over the band: ρ itself.
    np.testing.assert_array_equal(objective.spectrum(objective.response(space, x)), rho)
    fd = np.array([_derivative(space, x, p, lambda xx: objective(space, xx)) for p in range(space.size)])
    assert grad.shape == (space.size,)
    assert _relative(grad, fd) < 1e-6
    # The default frequencies: the band every BAND_STEP Hz.
    default = ob.spectral_radius((10, 50))
    assert default.frequencies[0] == 10 and default.frequencies[-1] == 50
    assert np.diff(default.frequencies).max() <= ob.BAND_STEP + 1e-12
    # Composes and bounds like the other objectives.
    constraint = 2.0 * objective <= 3.0
    assert constraint.objective.evaluate(space, x)[0] == pytest.approx(2 * value, rel=1e-12)


def _triangle_model():
    """Three mounts with isotropic rates at the corners of a triangle centred on the CG, all on
    one chassis node whose receptance is isotropic (three modes of one frequency with unit shapes
    there): AB = α diag(I, 0), a triple eigenvalue of largest modulus at every frequency."""
    shapes = np.zeros((12, 3))
    shapes[:3, :3] = 0.05 * np.eye(3)
    shapes[6:, :] = 0.02
    basis = ptc.ModalBasis(shapes, [20.0, 20.0, 20.0], damping=0.02)
    pt = ptc.Powertrain(300.0, [0.0, 0.0, 0.0], np.diag([20.0, 30.0, 40.0]))
    r, s = 0.4, np.sqrt(3) / 2
    corners = [[r, 0.0, 0.0], [-0.5 * r, s * r, 0.0], [-0.5 * r, -s * r, 0.0]]
    mounts = [ptc.Mount(c, [4e5, 4e5, 4e5], [200.0, 200.0, 200.0], loss_factor=0.1, node=1) for c in corners]
    return ptc.CoupledModel(pt, mounts, basis)


def test_a_shared_largest_modulus_raises_an_input_error_naming_the_frequencies():
    space = ptc.DesignSpace(_triangle_model())
    space.add("stiffness", 0, axis="u", bounds=(1e3, 1e7))
    assert np.isfinite(space.model(space.x0).spectral_radius([5.0, 17.0, 33.0])).all()
    with pytest.raises(ptc.InputError, match=r"not differentiable at 3 of them \(5, 17, 33 Hz\)"):
        space.spectral_radius_sensitivity(space.x0, [5.0, 17.0, 33.0])
    for norm in ("max", "rms"):
        objective = ob.spectral_radius((5, 33), norm=norm, frequencies=[5.0, 17.0, 33.0])
        # The value needs no derivative; the gradient does.
        assert np.isfinite(objective(space, space.x0))
        with pytest.raises(ptc.InputError, match="not differentiable"):
            objective.evaluate(space, space.x0)


def test_bad_arguments():
    space, x = _space(_model())
    with pytest.raises(ptc.InputError, match="frequencies"):
        space.spectral_radius_sensitivity(x, [-1.0, 5.0])
    with pytest.raises(ptc.InputError, match="outside the bounds"):
        space.spectral_radius_sensitivity(x * 0 + 1e9, FREQUENCIES)
    with pytest.raises(ptc.InputError, match="norm"):
        ob.spectral_radius((10, 50), norm="mean")
    with pytest.raises(ptc.InputError, match="band"):
        ob.spectral_radius((50, 10))
