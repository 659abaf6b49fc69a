"""The exact derivatives of the grounded rigid-body modes (ptcoupling._mode_derivatives) against
independent computations: central finite differences of ``ptcoupling.mounting.grounded_modes``
itself on mounts rebuilt at ``p ± h``, and the closed forms of a decoupled layout.

Each design variable below is a map from p to the mounts (rates, positions, axes: a rate scaled or
shifted, a mount moved along a line, axes turned about a global axis, a mount turned about a pivot
with its axes), written here with its derivative at p = 0. The finite-difference step follows the
kind of variable: a relative step of 1e-6 of the stiffness a variable changes (h = 1e-6 with p a
relative scale, or p in units of the stiffness it adds), 1e-6 m for a position, 1e-6 rad for an
angle; a variable of mixed kinds is scaled so that one unit of p is a relative change of order 1,
1 m or 1 rad, and takes h = 1e-6. Central differences then carry a truncation error of order h²
and a round-off of order 1e-16 / h relative, both well below the tolerances: 1e-6 relative (to
the largest frequency derivative of the variable) for the frequency derivatives and 1e-5 percent
per unit absolute for the energy derivatives.
"""
from dataclasses import dataclass
from typing import Callable, Tuple

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

import ptcoupling as ptc
from ptcoupling._mode_derivatives import REPEATED_FREQUENCY_GAP, grounded_mode_derivatives
from ptcoupling.mounting import grounded_modes

TWO_PI = 2 * np.pi
FREQUENCY_RTOL = 1e-6
ENERGY_ATOL = 1e-5          # percent per unit of the variable

# A powertrain with a full inertia tensor and its CG off the origin, on four anisotropic mounts
# turned every way: no two frequencies are close.
INERTIA = np.array([[14.2, -1.3, 2.1], [-1.3, 26.5, 0.8], [2.1, 0.8, 31.7]])
POWERTRAIN = ptc.Powertrain(185.0, [0.12, -0.07, 0.21], INERTIA)
POSITIONS = np.array([[0.55, 0.32, 0.05], [0.48, -0.36, 0.12], [-0.52, 0.05, -0.08], [-0.35, -0.28, 0.30]])
RATES = np.array([[1.1e5, 2.3e5, 3.4e5], [0.9e5, 1.7e5, 4.1e5], [2.2e5, 1.2e5, 2.9e5], [1.5e5, 1.9e5, 2.5e5]])
AXES = np.stack([Rotation.from_rotvec(v).as_matrix() for v in
                 ([0.3, -0.2, 0.5], [-0.6, 0.1, 0.2], [0.15, 0.45, -0.35], [0.05, -0.5, -0.7])])
NM = len(POSITIONS)
CRANK = np.array([0.95, 0.2, -0.1])


def rot_z(angle):
    """The rotation by ``angle`` (rad) about the global z axis, written out."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class Variable:
    """A design variable: how the mounts' (rates, positions, axes) depend on p, the derivatives
    at p = 0 in the function's arguments, and the finite-difference step."""

    name: str
    move: Callable[[float, np.ndarray, np.ndarray, np.ndarray], Tuple[np.ndarray, np.ndarray, np.ndarray]]
    d_stiffness: np.ndarray
    d_offsets: np.ndarray
    spins: np.ndarray
    step: float


def _zeros():
    return np.zeros((NM, 3))


def _variables():
    out = []

    # Mount 0's v rate scaled by (1 + p).
    ds = _zeros(); ds[0, 1] = RATES[0, 1]

    def scale_v(p, k, x, r):
        k = k.copy(); k[0, 1] *= 1 + p
        return k, x, r
    out.append(Variable("scale mount 0 v", scale_v, ds, _zeros(), _zeros(), 1e-6))

    # Mount 1's rates shifted by p times (0.4, -0.2, 1.0) 1e5 N/m.
    shift = np.array([0.4, -0.2, 1.0]) * 1e5
    ds = _zeros(); ds[1] = shift

    def shift_rates(p, k, x, r):
        k = k.copy(); k[1] += p * shift
        return k, x, r
    out.append(Variable("shift mount 1 rates", shift_rates, ds, _zeros(), _zeros(), 1e-6))

    # Mount 2 moved along a line (m).
    line = np.array([0.3, -0.5, 0.8])
    do = _zeros(); do[2] = line

    def move_2(p, k, x, r):
        x = x.copy(); x[2] += p * line
        return k, x, r
    out.append(Variable("move mount 2", move_2, _zeros(), do, _zeros(), 1e-6))

    # Mounts 0 and 1 spread apart laterally (m).
    do = _zeros(); do[0, 1], do[1, 1] = 1.0, -1.0

    def spread(p, k, x, r):
        x = x.copy(); x[0, 1] += p; x[1, 1] -= p
        return k, x, r
    out.append(Variable("spread mounts 0 and 1", spread, _zeros(), do, _zeros(), 1e-6))

    # Mount 3's axes turned by the angle p about a global axis (scipy's rotation vector).
    axis = np.array([0.2, 0.9, -0.4]) / np.linalg.norm([0.2, 0.9, -0.4])
    sp = _zeros(); sp[3] = axis

    def turn_3(p, k, x, r):
        r = r.copy(); r[3] = Rotation.from_rotvec(p * axis).as_matrix() @ r[3]
        return k, x, r
    out.append(Variable("turn mount 3 axes", turn_3, _zeros(), _zeros(), sp, 1e-6))

    # Mount 1 turned by the angle p about the vertical through a pivot: its position and its
    # axes both turn (an explicit rotation matrix).
    pivot = np.array([0.1, 0.2, -0.3])
    do = _zeros(); do[1] = np.cross([0.0, 0.0, 1.0], POSITIONS[1] - pivot)
    sp = _zeros(); sp[1] = [0.0, 0.0, 1.0]

    def swing_1(p, k, x, r):
        x, r = x.copy(), r.copy()
        x[1] = pivot + rot_z(p) @ (x[1] - pivot)
        r[1] = rot_z(p) @ r[1]
        return k, x, r
    out.append(Variable("swing mount 1 about a pivot", swing_1, _zeros(), do, sp, 1e-6))

    # All at once: mount 0's w rate scaled, mount 2 moved, mount 3 turned about x.
    ds = _zeros(); ds[0, 2] = RATES[0, 2]
    do = _zeros(); do[2] = [-0.2, 0.1, 0.4]
    sp = _zeros(); sp[3] = [1.0, 0.0, 0.0]

    def combined(p, k, x, r):
        k, x, r = k.copy(), x.copy(), r.copy()
        k[0, 2] *= 1 + p
        x[2] += p * np.array([-0.2, 0.1, 0.4])
        r[3] = Rotation.from_rotvec([p, 0.0, 0.0]).as_matrix() @ r[3]
        return k, x, r
    out.append(Variable("combined", combined, ds, do, sp, 1e-6))
    return out


VARIABLES = _variables()


def build(rates=RATES, positions=POSITIONS, axes=AXES):
    return [ptc.Mount(x, k, axes=r) for k, x, r in zip(rates, positions, axes)]


def moved(variable, p):
    return build(*variable.move(p, RATES, POSITIONS, AXES))


def stacked(variables):
    """The (P, Nm, 3) arguments of the variables."""
    return tuple(np.stack([getattr(v, a) for v in variables]) for a in ("d_stiffness", "d_offsets", "spins"))


def central_difference(variable, frame="global", crank_axis=None, make=moved, **options):
    """(frequencies, energy, shapes) derivatives by central differences of grounded_modes."""
    h = variable.step
    up = grounded_modes(POWERTRAIN, make(variable, h), frame=frame, crank_axis=crank_axis, **options)
    down = grounded_modes(POWERTRAIN, make(variable, -h), frame=frame, crank_axis=crank_axis, **options)
    return tuple((getattr(up, a) - getattr(down, a)) / (2 * h) for a in ("frequencies", "energy", "shapes"))


def assert_frequencies_close(exact, fd, name):
    err = np.abs(exact - fd).max()
    assert err <= FREQUENCY_RTOL * np.abs(fd).max(), (name, exact, fd)


def test_the_test_model_has_well_separated_frequencies():
    f = grounded_modes(POWERTRAIN, build()).frequencies
    assert (np.diff(f ** 2) / f[1:] ** 2).min() > 0.05


def test_frequency_and_shape_derivatives_equal_central_differences_of_grounded_modes():
    d = grounded_mode_derivatives(POWERTRAIN, build(), *stacked(VARIABLES))
    assert d.d_frequencies.shape == (6, len(VARIABLES)) and d.d_shapes.shape == (6, 6, len(VARIABLES))
    for p, v in enumerate(VARIABLES):
        fd_f, _, fd_shapes = central_difference(v)
        assert_frequencies_close(d.d_frequencies[:, p], fd_f, v.name)
        np.testing.assert_allclose(d.d_shapes[:, :, p], fd_shapes, rtol=0,
                                   atol=1e-6 * np.abs(fd_shapes).max(), err_msg=v.name)


FRAMES = [("global", None), ("principal", None), ("tra", CRANK),
          (Rotation.from_euler("zyx", [0.4, -0.3, 0.7]).as_matrix(), None)]


@pytest.mark.parametrize("frame, crank_axis", FRAMES, ids=["global", "principal", "tra", "custom"])
def test_energy_derivatives_equal_central_differences_in_each_frame(frame, crank_axis):
    d = grounded_mode_derivatives(POWERTRAIN, build(), *stacked(VARIABLES), frame=frame, crank_axis=crank_axis)
    for p, v in enumerate(VARIABLES):
        fd_f, fd_e, _ = central_difference(v, frame=frame, crank_axis=crank_axis)
        assert_frequencies_close(d.d_frequencies[:, p], fd_f, v.name)
        np.testing.assert_allclose(d.d_energy[:, :, p], fd_e, rtol=0, atol=ENERGY_ATOL, err_msg=v.name)
        # The test has something to find: every variable moves the distribution.
        assert np.abs(fd_e).max() > 1.0


@pytest.mark.parametrize("frame, crank_axis", FRAMES[:3], ids=["global", "principal", "tra"])
def test_the_modes_and_the_energy_axes_are_those_of_grounded_modes(frame, crank_axis):
    modes = grounded_modes(POWERTRAIN, build(), frame=frame, crank_axis=crank_axis)
    d = grounded_mode_derivatives(POWERTRAIN, build(), *stacked(VARIABLES), frame=frame, crank_axis=crank_axis)
    np.testing.assert_array_equal(d.frequencies, modes.frequencies)
    np.testing.assert_array_equal(d.energy, modes.energy)
    np.testing.assert_array_equal(d.shapes, modes.shapes)
    assert d.dof_names == modes.dof_names
    # Rows the DOF, columns the modes: each column holds a mode's whole energy.
    np.testing.assert_allclose(d.energy.sum(axis=0), 100.0, rtol=1e-12)
    np.testing.assert_allclose(d.d_energy.sum(axis=0), 0.0, atol=1e-9 * np.abs(d.d_energy).max())


def test_a_decoupled_layout_follows_its_closed_forms():
    """Four mounts at (±a, ±b, 0) with global-axis rates round a CG at the origin: the modes are
    pure, ``ω² = 4 k / m`` for the translations, ``4 k_w b² / I_x`` for roll and so on, and a
    change of the rates of all four keeps them pure (their energy derivatives vanish)."""
    ku, kv, kw, a, b, m = 1.2e5, 2.1e5, 3.3e5, 0.5, 0.3, 180.0
    inertia = np.array([9.0, 14.0, 16.5])
    pt = ptc.Powertrain(m, [0, 0, 0], np.diag(inertia))
    mounts = [ptc.Mount([sx * a, sy * b, 0.0], [ku, kv, kw]) for sx in (1, -1) for sy in (1, -1)]
    ds = np.zeros((3, 4, 3))
    for axis in range(3):
        ds[axis, :, axis] = 1.0                      # p adds 1 N/m to that rate of every mount
    zeros = np.zeros_like(ds)
    d = grounded_mode_derivatives(pt, mounts, ds, zeros, zeros)

    def hz(w2):
        return np.sqrt(w2) / TWO_PI

    # d f / d k of each closed form f(ku, kv, kw) = sqrt(c · Σ rates) / 2π: f / (2 Σ) · ∂Σ/∂k.
    closed = {"fore-aft": (4 * ku / m, [4 / m, 0, 0]), "lateral": (4 * kv / m, [0, 4 / m, 0]),
              "bounce": (4 * kw / m, [0, 0, 4 / m]), "roll": (4 * kw * b ** 2 / inertia[0], [0, 0, 4 * b ** 2 / inertia[0]]),
              "pitch": (4 * kw * a ** 2 / inertia[1], [0, 0, 4 * a ** 2 / inertia[1]]),
              "yaw": (4 * (ku * b ** 2 + kv * a ** 2) / inertia[2], [4 * b ** 2 / inertia[2], 4 * a ** 2 / inertia[2], 0])}
    for r, name in enumerate(d.modes.dominant):
        w2, grad = closed[name]
        np.testing.assert_allclose(d.frequencies[r], hz(w2), rtol=1e-12)
        np.testing.assert_allclose(d.d_frequencies[r], hz(w2) / (2 * w2) * np.array(grad), rtol=1e-9, atol=1e-16)
    np.testing.assert_allclose(d.d_energy, 0.0, atol=1e-12)


TABLE_POINTS = np.array([0.0, 5.0, 11.0, 30.0])
TABLE_GROWTH = np.array([1.0, 1.15, 1.4, 2.0])
TABLE_SHIFT = np.array([2e3, -1e3, 4e3])          # N/m per unit of p, every table point


def tabulated(variable, p):
    """The mounts of ``variable`` at p with mounts 0 and 2 on tables that grow with frequency
    (their rates at 0 Hz as before); ``TABLE_SHIFT`` p added to mount 0's at every point."""
    rates, positions, axes = variable.move(p, RATES, POSITIONS, AXES)
    out = []
    for i, (k, x, r) in enumerate(zip(rates, positions, axes)):
        if i in (0, 2):
            k = ptc.Table(TABLE_POINTS, TABLE_GROWTH[:, None] * k[None, :] + (p * TABLE_SHIFT if i == 0 else 0.0))
        out.append(ptc.Mount(x, k, axes=r))
    return out


def _with_table_shift(variable):
    """``variable`` with the shift of mount 0's table added (the change of a tabulated stiffness
    the same at every frequency, as ``d_stiffness`` describes it)."""
    ds = variable.d_stiffness.copy()
    ds[0] += TABLE_SHIFT
    return Variable(variable.name, variable.move, ds, variable.d_offsets, variable.spins, variable.step)


#: The variables that move and turn mounts only (a scaled rate would scale a whole table).
GEOMETRIC = [v for v in VARIABLES if not v.d_stiffness.any()]


@pytest.mark.parametrize("frequency", [None, 8.0], ids=["own frequency", "8 Hz"])
def test_table_stiffness_derivatives_equal_central_differences(frequency):
    """With ``frequency=None`` each mode reads the tables at its own frequency (a fixed point that
    the derivatives follow along the tables' slopes); with a frequency the tables are read there."""
    variables = [_with_table_shift(v) for v in GEOMETRIC]
    base = grounded_modes(POWERTRAIN, tabulated(variables[0], 0.0), frequency=frequency)
    if frequency is None:
        assert (base.iterations > 1).all()
        # The modes read the tables at different frequencies, inside its slopes.
        assert np.unique(np.searchsorted(TABLE_POINTS, base.stiffness_frequencies)).size > 1
    d = grounded_mode_derivatives(POWERTRAIN, tabulated(variables[0], 0.0), *stacked(variables),
                                  frame="principal", frequency=frequency)
    for p, v in enumerate(variables):
        fd_f, fd_e, _ = central_difference(v, frame="principal", make=tabulated, frequency=frequency)
        assert_frequencies_close(d.d_frequencies[:, p], fd_f, v.name)
        np.testing.assert_allclose(d.d_energy[:, :, p], fd_e, rtol=0, atol=ENERGY_ATOL, err_msg=v.name)


def test_the_fixed_point_moves_the_frequency_by_more_than_the_stiffness_alone():
    """The table's slope enters: ``dλ = φᵀ dK φ / (1 − φᵀ K' φ / 8π²f)`` differs from ``φᵀ dK φ``
    read at a frozen frequency (the 8 Hz case of the test above is that frozen reading)."""
    v = _with_table_shift(GEOMETRIC[0])
    own = grounded_mode_derivatives(POWERTRAIN, tabulated(v, 0.0), *stacked([v]))
    modes = own.modes
    frozen = np.array([grounded_mode_derivatives(POWERTRAIN, tabulated(v, 0.0), *stacked([v]),
                                                 frequency=float(f)).d_frequencies[r, 0]
                       for r, f in enumerate(modes.stiffness_frequencies)])
    assert np.abs(own.d_frequencies[:, 0] - frozen).max() > 1e-2 * np.abs(frozen).max()


def test_a_mode_at_a_kink_of_its_table_is_refused():
    """Fore-aft of a decoupled layout at ``sqrt(4 k_u / m) / 2π``: a table with a point there,
    whose slope changes, holds the fixed point at that point."""
    m, ku = 180.0, 1.2e5
    f_star = np.sqrt(4 * ku / m) / TWO_PI
    table = ptc.Table([0.0, f_star, 3 * f_star], [[0.9 * ku, 2e5, 3e5], [ku, 2.1e5, 3.3e5], [1.4 * ku, 2.4e5, 3.9e5]])
    pt = ptc.Powertrain(m, [0, 0, 0], np.diag([9.0, 14.0, 16.5]))
    mounts = [ptc.Mount([sx * 0.5, sy * 0.3, 0.0], table) for sx in (1, -1) for sy in (1, -1)]
    modes = grounded_modes(pt, mounts)
    assert np.isclose(modes.frequencies, f_star, rtol=1e-12).any()
    zeros = np.zeros((1, 4, 3))
    with pytest.raises(ptc.InputError, match=r"mounts\[0\]\.stiffness: grounded mode \d reads this table at .* kink"):
        grounded_mode_derivatives(pt, mounts, zeros, zeros, zeros)
    # At a given frequency the table is read there and the kink does not matter.
    d = grounded_mode_derivatives(pt, mounts, zeros, zeros, zeros, frequency=f_star)
    np.testing.assert_array_equal(d.d_frequencies, 0.0)


@pytest.mark.parametrize("relative_gap", [0.0, 1e-8])
def test_repeated_frequencies_are_refused_with_the_modes_named(relative_gap):
    """Fore-aft and lateral of a decoupled layout with ``k_v = k_u (1 + gap)``: ω² differ by the gap."""
    ku = 0.4e5
    pt = ptc.Powertrain(180.0, [0, 0, 0], np.diag([9.0, 14.0, 16.5]))
    mounts = [ptc.Mount([sx * 0.5, sy * 0.3, 0.0], [ku, ku * (1 + relative_gap), 3.3e5])
              for sx in (1, -1) for sy in (1, -1)]
    f = grounded_modes(pt, mounts).frequencies
    assert (f[1] ** 2 - f[0] ** 2) / f[1] ** 2 <= REPEATED_FREQUENCY_GAP
    zeros = np.zeros((1, 4, 3))
    with pytest.raises(ptc.InputError, match=r"grounded modes 1 and 2 have \(nearly\) repeated frequencies.*"
                                             r"undefined for repeated frequencies"):
        grounded_mode_derivatives(pt, mounts, zeros, zeros, zeros)


#: A layout symmetric about the plane y = 0 (the CG and the inertia too): its modes fall into
#: a symmetric family (x, z, pitch) and an antisymmetric one (y, roll, yaw), coupled within
#: each, so one rate can bring a mode of each to the same frequency.
_MIRRORED = ptc.Powertrain(180.0, [0.05, 0.0, 0.1], np.array([[9.0, 0, -1.2], [0, 14.0, 0], [-1.2, 0, 16.5]]))


def _mirrored_mounts(c, p=(0.0, 0.0), tables=False):
    """u rates ``c`` × 40 kN/m; ``p`` (N/m) adds to mount 0's u rate and to mount 3's v rate.
    ``tables``: every rate a table over 0-40 Hz, u growing 8 %/Hz and v 0.5 %/Hz (so the
    tables' slopes differ between the modes of a pair), read at each mode's own frequency."""
    out = []
    for i, position in enumerate([(0.5, 0.3, 0.0), (0.5, -0.3, 0.0), (-0.4, 0.35, -0.05), (-0.4, -0.35, -0.05)]):
        rates = np.array([c * 4e4, 6e4, 3.3e5])
        freqs = np.array([0.0, 40.0]) if tables else np.zeros(1)
        values = rates * np.stack([1.0 + np.array([0.08, 0.005, 0.0]) * f for f in freqs])
        values[:, 0] += p[0] if i == 0 else 0.0
        values[:, 1] += p[1] if i == 3 else 0.0
        out.append(ptc.Mount(position, ptc.Table(freqs, values) if tables else values[0]))
    return out


@pytest.mark.parametrize("tables", [False, True], ids=["constant", "tables"])
def test_a_repeated_pair_gets_the_derivative_of_its_mean(tables):
    """The u rate that puts the lowest symmetric mode (fore-aft) on the lowest antisymmetric one
    (lateral), by root finding. ``repeated="mean"``: the pair's frequency derivatives are the
    central difference of the pair's mean ω² (smooth: the trace over the pair; with tables the
    mean of the two fixed points), between the one-sided differences of its lower and its upper
    frequency; the other modes' frequency and energy derivatives are the central differences of
    grounded_modes as usual; the pair's shape and energy derivatives are NaN and the pair is
    named."""
    def split(c):
        m = grounded_modes(_MIRRORED, _mirrored_mounts(c, tables=tables))
        anti = m.energy[[1, 3, 5]].sum(axis=0) > 50
        return m.frequencies[~anti].min() - m.frequencies[anti].min()

    scan = np.linspace(0.3, 3.0, 28)
    i = int(np.flatnonzero(np.diff(np.sign([split(c) for c in scan])))[0])
    c = brentq(split, scan[i], scan[i + 1], xtol=1e-15, rtol=1e-15)
    mounts = _mirrored_mounts(c, tables=tables)
    f = grounded_modes(_MIRRORED, mounts).frequencies
    assert (f[1] ** 2 - f[0] ** 2) / f[1] ** 2 <= REPEATED_FREQUENCY_GAP
    ds = np.zeros((2, 4, 3)); ds[0, 0, 0] = 1.0; ds[1, 3, 1] = 1.0
    zeros = np.zeros_like(ds)
    with pytest.raises(ptc.InputError, match=r"grounded modes 1 and 2 (\(the stiffness read at .* Hz\) )?have "
                                             r"\(nearly\) repeated frequencies"):
        grounded_mode_derivatives(_MIRRORED, mounts, ds, zeros, zeros)
    d = grounded_mode_derivatives(_MIRRORED, mounts, ds, zeros, zeros, repeated="mean")
    assert sorted(d.repeated) == [0, 1]
    assert all(m.startswith("mounts: grounded modes 1 and 2") and "have (nearly) repeated frequencies" in m
               for m in d.repeated.values())
    assert np.isnan(d.d_shapes[:, :2]).all() and np.isnan(d.d_energy[:, :2]).all()
    assert np.isfinite(d.d_shapes[:, 2:]).all() and np.isfinite(d.d_energy[:, 2:]).all()
    h = 4.0                                      # N/m: 1e-4 of the rates
    for p in range(2):
        step = np.eye(2)[p] * h
        up, down = (grounded_modes(_MIRRORED, _mirrored_mounts(c, sign * step, tables)) for sign in (1.0, -1.0))
        lam_up, lam_down = (TWO_PI * up.frequencies) ** 2, (TWO_PI * down.frequencies) ** 2
        mean_fd = (lam_up[:2].mean() - lam_down[:2].mean()) / (2 * h) / (8 * np.pi ** 2 * f[0])
        np.testing.assert_allclose(d.d_frequencies[:2, p], mean_fd, rtol=1e-6)
        one_sided = (up.frequencies[:2] - f[:2]) / h        # the lower and the upper of the pair
        assert one_sided[1] - one_sided[0] > 0.5 * abs(mean_fd)     # the pair splits
        assert one_sided[0] - 1e-9 * abs(mean_fd) <= d.d_frequencies[0, p] <= one_sided[1] + 1e-9 * abs(mean_fd)
        fd_f = (up.frequencies[2:] - down.frequencies[2:]) / (2 * h)
        np.testing.assert_allclose(d.d_frequencies[2:, p], fd_f, rtol=1e-6, atol=1e-6 * np.abs(fd_f).max())
        fd_energy = (up.energy[:, 2:] - down.energy[:, 2:]) / (2 * h)
        assert np.abs(fd_energy).max() > 0
        assert np.abs(d.d_energy[:, 2:, p] - fd_energy).max() <= 1e-5 * np.abs(fd_energy).max()
    with pytest.raises(ptc.InputError, match="repeated: expected 'raise' or 'mean'"):
        grounded_mode_derivatives(_MIRRORED, mounts, ds, zeros, zeros, repeated="skip")


def test_a_gap_above_the_threshold_is_differentiated():
    """``k_v = k_u (1 + 1e-4)``: close but distinct modes, still the derivative of grounded_modes."""
    ku = 0.4e5
    pt = ptc.Powertrain(180.0, [0, 0, 0.02], np.diag([9.0, 14.0, 16.5]))
    base = np.array([ku, ku * (1 + 1e-4), 3.3e5])

    def make(p):
        return [ptc.Mount([sx * 0.5, sy * 0.3, 0.0], base + (p * np.array([1.0, 0.0, 0.0]) if i == 0 else 0.0))
                for i, (sx, sy) in enumerate([(1, 1), (1, -1), (-1, 1), (-1, -1)])]

    ds = np.zeros((1, 4, 3)); ds[0, 0, 0] = 1.0
    zeros = np.zeros_like(ds)
    d = grounded_mode_derivatives(pt, make(0.0), ds, zeros, zeros)
    h = 1e-6 * ku
    up, down = grounded_modes(pt, make(h)), grounded_modes(pt, make(-h))
    fd = (up.frequencies - down.frequencies) / (2 * h)
    np.testing.assert_allclose(d.d_frequencies[:, 0], fd, rtol=0, atol=1e-6 * np.abs(fd).max())


def test_bad_input_is_refused_with_the_argument_named():
    mounts = build()
    good = np.zeros((2, NM, 3))
    cases = [
        (dict(d_stiffness=np.zeros((2, NM + 1, 3))), r"d_stiffness: expected shape \(P, Nm, 3\) = \(P, 4, 3\)"),
        (dict(d_stiffness=np.zeros((NM, 3))), r"d_stiffness: expected shape \(P, Nm, 3\)"),
        (dict(d_offsets=np.zeros((3, NM, 3))), r"d_offsets: expected 2 variables like d_stiffness"),
        (dict(spins=np.zeros((2, NM, 2))), r"spins: expected shape \(P, Nm, 3\)"),
        (dict(spins=np.full((2, NM, 3), np.nan)), r"spins: contains NaN"),
        (dict(d_offsets="none"), r"d_offsets: expected a real array"),
        (dict(d_stiffness=good + 1j), r"d_stiffness: expected real values"),
        (dict(frame="body"), r"frame: expected 'global', 'principal', 'tra'"),
        (dict(frame="tra"), r"crank_axis: frame='tra' needs the crank axis"),
        (dict(frequency=-1.0), r"frequency: expected a value >= 0"),
    ]
    for change, message in cases:
        args = dict(d_stiffness=good, d_offsets=good, spins=good) | change
        with pytest.raises(ptc.InputError, match=message):
            grounded_mode_derivatives(POWERTRAIN, mounts, **args)
    with pytest.raises(ptc.InputError, match=r"powertrain: expected a ptcoupling.Powertrain"):
        grounded_mode_derivatives("engine", mounts, good, good, good)
    with pytest.raises(ptc.InputError, match=r"mounts\[1\]: expected a ptcoupling.Mount"):
        grounded_mode_derivatives(POWERTRAIN, [mounts[0], "mount"], good[:, :2], good[:, :2], good[:, :2])
    with pytest.raises(ptc.InputError, match=r"unrestrained"):
        grounded_mode_derivatives(POWERTRAIN, mounts[:1], good[:, :1], good[:, :1], good[:, :1])


def test_variables_that_change_nothing_have_zero_derivatives():
    d = grounded_mode_derivatives(POWERTRAIN, build(), *(np.zeros((3, NM, 3)),) * 3)
    assert d.d_frequencies.shape == (6, 3) and d.d_energy.shape == (6, 6, 3)
    np.testing.assert_array_equal(d.d_frequencies, 0.0)
    np.testing.assert_array_equal(d.d_energy, 0.0)
