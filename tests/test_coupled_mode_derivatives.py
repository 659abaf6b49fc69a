"""The exact derivatives of the undamped coupled modes' frequencies
(ptcoupling._mode_derivatives.coupled_mode_derivatives) against independent computations: central
finite differences of ``CoupledModel.coupled_modes`` itself on models rebuilt with perturbed
mounts (through ``DesignSpace.model``, or mounts built here), and the sum rule
``Σ_r dλ_r = trace(M⁻¹ dK)`` over all 6 + n modes, written out by hand for a one-mode chassis.

Steps: a relative step of 1e-6 of the rate a stiffness variable changes (1e-6 of the table values
for a shift of a table), 1e-5 m for a position, 1e-5 rad for an angle. Central differences then
carry a truncation error of order (h / L)² and a round-off of order 1e-16 / h relative, both well
below the tolerance: 1e-6 relative to the largest frequency derivative of the variable.
"""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import ptcoupling as ptc
from ptcoupling._mode_derivatives import REPEATED_FREQUENCY_GAP, coupled_mode_derivatives
from ptcoupling.mounting import UNRESTRAINED_RATIO

TWO_PI = 2 * np.pi
FREQUENCY_RTOL = 1e-6
ATTACH_NODES = (2, 3, 4)


def _model(tables=False, seed=1, basis=None):
    """The random model of ``tests/test_design.py`` with a diagonal β (modal damping ratios);
    ``tables``: mount 1's stiffness a table that grows with frequency, mount 2's loss factor a
    table (the undamped modes do not see it)."""
    rng = np.random.default_rng(seed)
    n = 8
    omega = np.linspace(8.0, 60.0, n)
    shapes = 0.05 * rng.standard_normal((60, n))
    if basis is None:
        basis = ptc.ModalBasis(shapes, omega, damping=0.03)
    pt = ptc.Powertrain(300.0, [0.1, -0.05, 0.2], np.array([[20, 1, 0.5], [1, 30, 2], [0.5, 2, 25.0]]))
    mounts = []
    for i, p in enumerate([[0.5, 0.3, 0.0], [-0.5, 0.35, 0.1], [0.05, -0.4, -0.1]]):
        axes = Rotation.from_rotvec(rng.standard_normal(3) * 0.4).as_matrix()
        k = rng.uniform(2e5, 8e5, 3)
        stiffness = ptc.Table([0, 30, 80], np.outer([1, 1.3, 1.8], k)) if (tables and i == 1) else k
        loss = ptc.Table([0, 50], [0.1, 0.2]) if (tables and i == 2) else 0.1
        mounts.append(ptc.Mount(p, stiffness, rng.uniform(100, 500, 3), loss_factor=loss, axes=axes,
                                node=ATTACH_NODES[i]))
    return ptc.CoupledModel(pt, mounts, basis)


def _space(model, rates=True):
    """Linked and single rates (constant stiffness only), two positions and two turns; the
    design x has a position and an angle away from 0."""
    space = ptc.DesignSpace(model)
    if rates:
        space.add("stiffness", [0, 1], axis="w", bounds=(0.01, 1e7))
        space.add("stiffness", 2, bounds=(1e3, 1e7))
    first = space.add("position", 0, axis="y", bounds=(-0.1, 0.1))
    space.add("position", 2, axis="x", bounds=(-0.1, 0.1))
    turn = space.add("rotation", 1, axis="z", bounds=(-1.0, 1.0))
    space.add("rotation", 2, axis="x", bounds=(-1.0, 1.0))
    x = space.x0.copy()
    x[first], x[turn] = 0.02, 0.1
    return space, x


def _step(space, x, p):
    kind = space.variables[p].kind
    return 1e-6 * abs(x[p]) if kind == "stiffness" else 1e-5


def _design_derivatives(space, x):
    """``(d_stiffness, d_offsets, spins)`` (P, Nm, 3) of the space at x (constant rates)."""
    arrays = space._arrays(x, np.zeros(1))
    assert arrays.stiffness.shape[0] == 1
    return arrays.stiffness[0], arrays.offsets, arrays.spins


def _central_difference(space, x, p, **options):
    h = _step(space, x, p)
    up, down = x.copy(), x.copy()
    up[p] += h
    down[p] -= h
    return (space.model(up).coupled_modes(**options).frequencies
            - space.model(down).coupled_modes(**options).frequencies) / (2 * h)


def _assert_close(exact, fd, name):
    err = np.abs(exact - fd).max()
    assert err <= FREQUENCY_RTOL * np.abs(fd).max(), (name, exact, fd)


def _relative_gaps(f):
    lam = np.sort(f) ** 2
    return np.diff(lam) / lam[1:]


# -- the models ----------------------------------------------------------------------------------
@pytest.mark.parametrize("tables", [False, True], ids=["constant", "tables"])
def test_the_test_models_have_well_separated_frequencies(tables):
    space, x = _space(_model(tables=tables), rates=not tables)
    f = space.model(x).coupled_modes().frequencies
    assert f.size == 14 and _relative_gaps(f).min() > 0.05


OPTIONS = [{}, {"count": 5}, {"max_frequency": 25.0}]


@pytest.mark.parametrize("options", OPTIONS, ids=["all", "count", "max_frequency"])
def test_the_frequencies_are_those_of_coupled_modes(options):
    space, x = _space(_model())
    model = space.model(x)
    d = coupled_mode_derivatives(model, *_design_derivatives(space, x), **options)
    modes = model.coupled_modes(**options)
    np.testing.assert_array_equal(d.frequencies, modes.frequencies)
    assert d.d_frequencies.shape == (modes.frequencies.size, space.size)
    assert not d.free.any()
    assert repr(d) == f"CoupledModeDerivatives({modes.frequencies.size} modes, {space.size} variables)"


# -- against central differences ------------------------------------------------------------------
@pytest.mark.parametrize("options", OPTIONS, ids=["all", "count", "max_frequency"])
def test_frequency_derivatives_equal_central_differences_of_coupled_modes(options):
    space, x = _space(_model())
    d = coupled_mode_derivatives(space.model(x), *_design_derivatives(space, x), **options)
    for p, v in enumerate(space.variables):
        fd = _central_difference(space, x, p, **options)
        _assert_close(d.d_frequencies[:, p], fd, v.name)
        # The test has something to find: every variable moves some frequency (by more than
        # 0.01 Hz per relative change of a rate, per m or per rad).
        assert np.abs(fd).max() * (abs(x[p]) if v.kind == "stiffness" else 1.0) > 1e-2


TABLE_SHIFT = np.array([3e4, -2e4, 5e4])           # N/m per unit of p at every table point


def _shifted(model, p):
    """``model`` with p ``TABLE_SHIFT`` added to every point of mount 1's stiffness table."""
    mounts = [m for m in model.mounts]
    table = mounts[1].stiffness
    changed = ptc.Mount(mounts[1].position, ptc.Table(table.frequencies_hz, table.values + p * TABLE_SHIFT),
                        mounts[1].damping, loss_factor=mounts[1].loss_factor, axes=mounts[1].axes,
                        node=mounts[1].node)
    mounts[1] = changed
    return ptc.CoupledModel(model.powertrain, mounts, model.chassis)


def test_table_stiffness_derivatives_equal_central_differences():
    """Mount 1's stiffness a table read at each mode's own frequency (a fixed point that the
    derivatives follow along the table's slope): the geometric variables of a design space, and
    a shift of the whole table."""
    space, x = _space(_model(tables=True), rates=False)
    model = space.model(x)
    modes = model.coupled_modes()
    assert (modes.iterations > 1).all()
    # The modes read the table at different frequencies, on both of its slopes.
    assert np.unique(np.searchsorted([0.0, 30.0, 80.0], modes.stiffness_frequencies)).size == 2
    ds, doff, spins = _design_derivatives(space, x)
    shift = np.zeros((1,) + ds.shape[1:])
    shift[0, 1] = TABLE_SHIFT
    none = np.zeros_like(shift)
    d = coupled_mode_derivatives(model, np.concatenate([ds, shift]), np.concatenate([doff, none]),
                                 np.concatenate([spins, none]))
    for p, v in enumerate(space.variables):
        _assert_close(d.d_frequencies[:, p], _central_difference(space, x, p), v.name)
    h = 1e-6 * np.abs(model.mounts[1].stiffness.values).max() / np.abs(TABLE_SHIFT).max()
    fd = (_shifted(model, h).coupled_modes().frequencies - _shifted(model, -h).coupled_modes().frequencies) / (2 * h)
    _assert_close(d.d_frequencies[:, -1], fd, "table shift")


def test_the_fixed_point_moves_the_frequency_by_more_than_the_stiffness_alone():
    """The table's slope enters: against the same mode with the table frozen at the stiffness it
    reads (a constant stiffness), every variable's derivative is multiplied by the same
    ``1 / (1 − x_rᵀ K' x_r / 8π²f_r)``, above 1 for a table that stiffens with frequency."""
    space, x = _space(_model(tables=True), rates=False)
    model = space.model(x)
    d = coupled_mode_derivatives(model, *_design_derivatives(space, x))
    factors = []
    for r, at in enumerate(d.modes.stiffness_frequencies):
        mounts = list(model.mounts)
        m = mounts[1]
        mounts[1] = ptc.Mount(m.position, m.stiffness(at)[0], m.damping, loss_factor=m.loss_factor, axes=m.axes,
                              node=m.node)
        frozen_model = ptc.CoupledModel(model.powertrain, mounts, model.chassis)
        frozen = coupled_mode_derivatives(frozen_model, *_design_derivatives(space, x))
        assert frozen.frequencies[r] == pytest.approx(d.frequencies[r], rel=1e-9)
        ratio = d.d_frequencies[r] / frozen.d_frequencies[r]
        np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9)
        assert ratio[0] > 1 + 1e-5, r
        factors.append(ratio[0])
    assert max(factors) > 1.01


def test_a_mode_at_a_kink_of_its_table_is_refused():
    """A table on mount 1 through its constant stiffness at the frequency f* of a mode, whose
    slope changes there: f* is that mode's fixed point, at the kink."""
    model = _model()
    r = 3
    f_star = float(model.coupled_modes().frequencies[r])
    k = model.mounts[1].stiffness
    m = model.mounts[1]
    table = ptc.Table([0.0, f_star, 3 * f_star], np.outer([0.9, 1.0, 1.4], k))
    mounts = list(model.mounts)
    mounts[1] = ptc.Mount(m.position, table, m.damping, loss_factor=m.loss_factor, axes=m.axes, node=m.node)
    kinked = ptc.CoupledModel(model.powertrain, mounts, model.chassis)
    assert np.isclose(kinked.coupled_modes().frequencies[r], f_star, rtol=1e-10)
    zeros = np.zeros((1, 3, 3))
    with pytest.raises(ptc.InputError, match=rf"mounts\[1\]\.stiffness: coupled mode {r + 1} reads this table "
                                             r"at .* kink"):
        coupled_mode_derivatives(kinked, zeros, zeros, zeros)


# -- a closed form: the sum rule -----------------------------------------------------------------
def test_the_sum_over_all_modes_is_the_trace_of_the_stiffness_derivative_written_by_hand():
    """A one-mode chassis under three mounts with global axes: 7 modes, and exactly
    ``Σ_r dλ_r = trace(M⁻¹ dK)`` with, per mount, ``trace(M⁻¹ G_iᵀ k G_i) = trace(k A_i)``,
    ``A_i = I/m + S(r_i) I⁻¹ S(r_i)ᵀ + φ_i φ_iᵀ`` (``r_i`` the offset from the CG, φ_i the
    mount's three attachment entries of the chassis mode). For

    - a rate k_x of mount 0: ``dΣ/dk_x = 1/m + (r_y² / I_z + r_z² / I_y) + φ_x²``;
    - mount 1 (isotropic, k) moved along y: ``dΣ/dy = 2 k r_y (1/I_x + 1/I_z)``;
    - mount 2 (diag(a, b, c)) turned about z: ``dk = W k − k W`` has only the xy entries
      ``a − b``, so ``dΣ/dθ = 2 (a − b) A_xy = 2 (a − b) (−r_x r_y / I_z + φ_x φ_y)``.
    """
    m, inertia = 220.0, np.array([11.0, 17.0, 23.0])
    cg = np.array([0.05, -0.02, 0.1])
    pt = ptc.Powertrain(m, cg, np.diag(inertia))
    positions = np.array([[0.45, 0.3, 0.05], [-0.4, 0.25, 0.15], [0.1, -0.35, -0.05]])
    rates = [np.array([1.5e5, 2.5e5, 3.5e5]), np.full(3, 2.2e5), np.array([3.1e5, 1.3e5, 2.6e5])]
    rng = np.random.default_rng(7)
    shapes = 0.3 * rng.standard_normal((30, 1))
    basis = ptc.ModalBasis(shapes, [21.0])
    mounts = [ptc.Mount(p, k, node=node) for p, k, node in zip(positions, rates, ATTACH_NODES)]
    model = ptc.CoupledModel(pt, mounts, basis)
    modes = model.coupled_modes()
    assert modes.frequencies.size == 7 and _relative_gaps(modes.frequencies).min() > 0.02

    ds, doff, spins = np.zeros((3, 3, 3)), np.zeros((3, 3, 3)), np.zeros((3, 3, 3))
    ds[0, 0, 0] = 1.0                    # N/m per unit
    doff[1, 1, 1] = 1.0                  # m per unit
    spins[2, 2, 2] = 1.0                 # rad per unit
    d = coupled_mode_derivatives(model, ds, doff, spins)
    d_lam_sum = (8 * np.pi ** 2 * d.frequencies[:, None] * d.d_frequencies).sum(axis=0)

    phi = [shapes[6 * (node - 1):6 * (node - 1) + 3, 0] for node in ATTACH_NODES]
    r = positions - cg
    a, b = rates[2][0], rates[2][1]
    by_hand = np.array([
        1 / m + r[0, 1] ** 2 / inertia[2] + r[0, 2] ** 2 / inertia[1] + phi[0][0] ** 2,
        2 * rates[1][0] * r[1, 1] * (1 / inertia[0] + 1 / inertia[2]),
        2 * (a - b) * (-r[2, 0] * r[2, 1] / inertia[2] + phi[2][0] * phi[2][1]),
    ])
    np.testing.assert_allclose(d_lam_sum, by_hand, rtol=1e-9)
    # And the sum itself: Σ λ_r = trace(M⁻¹ K) = Σ_i Σ_c k_ic (A_i)_cc + Λ.
    total = (TWO_PI * 21.0) ** 2
    for k, (rx, ry, rz), p in zip(rates, r, phi):
        a_diagonal = 1 / m + np.array([rz ** 2 / inertia[1] + ry ** 2 / inertia[2],
                                       rz ** 2 / inertia[0] + rx ** 2 / inertia[2],
                                       ry ** 2 / inertia[0] + rx ** 2 / inertia[1]]) + p ** 2
        total += float(k @ a_diagonal)
    np.testing.assert_allclose(((TWO_PI * d.frequencies) ** 2).sum(), total, rtol=1e-10)


# -- repeated frequencies --------------------------------------------------------------------------
def _with_idle_pair(relative_gap):
    """The random model with two more chassis modes at 100 Hz apart by ``relative_gap`` in ω²,
    zero at the mounts' nodes: untouched by the mounts, the top two coupled modes (15 and 16)."""
    rng = np.random.default_rng(3)
    shapes = np.hstack([0.05 * rng.standard_normal((60, 8)), rng.standard_normal((60, 2))])
    for node in ATTACH_NODES:
        shapes[6 * (node - 1):6 * (node - 1) + 3, 8:] = 0.0
    freqs = np.concatenate([np.linspace(8.0, 60.0, 8), [100.0, 100.0 * np.sqrt(1 + relative_gap)]])
    return _model(basis=ptc.ModalBasis(shapes, freqs, damping=0.03))


@pytest.mark.parametrize("relative_gap", [0.0, 1e-8])
def test_repeated_frequencies_are_refused_with_the_modes_named(relative_gap):
    model = _with_idle_pair(relative_gap)
    f = model.coupled_modes().frequencies
    assert f.size == 16 and (f[15] ** 2 - f[14] ** 2) / f[15] ** 2 <= REPEATED_FREQUENCY_GAP
    zeros = np.zeros((1, 3, 3))
    for count in (None, 15):         # the partner of mode 15 need not be asked for
        with pytest.raises(ptc.InputError, match=r"coupled modes 15 and 16 \(.* Hz and .* Hz\) have \(nearly\) "
                                                 r"repeated frequencies.*not differentiable"):
            coupled_mode_derivatives(model, zeros, zeros, zeros, count=count)
    # Below the pair, the modes are differentiated.
    d = coupled_mode_derivatives(model, zeros, zeros, zeros, count=14)
    np.testing.assert_array_equal(d.d_frequencies, 0.0)


def test_a_gap_above_the_threshold_is_differentiated():
    model = _with_idle_pair(1e-4)
    space, x = _space(model)
    d = coupled_mode_derivatives(space.model(x), *_design_derivatives(space, x))
    for p, v in enumerate(space.variables):
        _assert_close(d.d_frequencies[:, p], _central_difference(space, x, p), v.name)
    # The idle pair does not move.
    np.testing.assert_allclose(d.d_frequencies[-2:], 0.0, atol=1e-12 * np.abs(d.d_frequencies).max())


# -- free motions ---------------------------------------------------------------------------------
NODE_POSITIONS = {2: [0.5, 0.3, 0.0], 3: [-0.5, 0.35, 0.1], 4: [0.05, -0.4, -0.1]}


def _free_chassis(rotations):
    """A chassis basis with its rigid translations (and, ``rotations``, its rigid rotations about
    the origin, the nodes of the mounts at the mounts' own positions) at 0 Hz, then 8 elastic
    modes."""
    rng = np.random.default_rng(5)
    n_nodes = 10
    coordinates = rng.standard_normal((n_nodes, 3))
    for node, p in NODE_POSITIONS.items():
        coordinates[node - 1] = p
    rigid = []
    for e in np.eye(3):
        column = np.zeros((n_nodes, 6))
        column[:, :3] = e
        rigid.append(column.reshape(-1))
    if rotations:
        for e in np.eye(3):
            column = np.zeros((n_nodes, 6))
            column[:, :3] = np.cross(e, coordinates)
            column[:, 3:] = e
            rigid.append(column.reshape(-1))
    shapes = np.hstack([np.column_stack(rigid), 0.05 * rng.standard_normal((6 * n_nodes, 8))])
    freqs = np.concatenate([np.zeros(len(rigid)), np.linspace(8.0, 60.0, 8)])
    return ptc.ModalBasis(shapes, freqs, damping=0.03)


def test_free_translations_stay_free_and_the_other_modes_are_differentiated():
    model = _model(basis=_free_chassis(rotations=False))
    space, x = _space(model)
    d = coupled_mode_derivatives(space.model(x), *_design_derivatives(space, x))
    np.testing.assert_array_equal(d.free, np.arange(d.frequencies.size) < 3)
    lam = (TWO_PI * d.frequencies) ** 2
    assert (lam[:3] <= UNRESTRAINED_RATIO * lam.max()).all()
    np.testing.assert_array_equal(d.d_frequencies[:3], 0.0)
    for p, v in enumerate(space.variables):
        fd = _central_difference(space, x, p)
        _assert_close(d.d_frequencies[3:, p], fd[3:], v.name)


def test_a_mount_moved_across_a_free_rotation_is_refused():
    """Mounts at their nodes on a free chassis: the six rigid motions of the assembly are free,
    and moving a mount off its node gives the rotations a frequency of the order of the move."""
    model = _model(basis=_free_chassis(rotations=True))
    zeros = np.zeros((1, 3, 3))
    moved = zeros.copy()
    moved[0, 2, 0] = 1.0
    with pytest.raises(ptc.InputError, match=r"d_offsets: variable 0 moves mount 2 across a free \(0 Hz\) "
                                             r"rotation of the coupled system \(coupled modes 1, 2, 3, 4, 5, 6\)"):
        coupled_mode_derivatives(model, zeros, moved, zeros)
    # Rates and turns of the mounts keep the motions free.
    rates, spins = zeros.copy(), zeros.copy()
    rates[0, 0] = [1e5, 2e5, 3e5]
    spins[0, 1] = [0.3, -0.2, 0.9]
    d = coupled_mode_derivatives(model, np.concatenate([rates, zeros]), np.concatenate([zeros, zeros]),
                                 np.concatenate([zeros, spins]))
    np.testing.assert_array_equal(d.free, np.arange(d.frequencies.size) < 6)
    np.testing.assert_array_equal(d.d_frequencies[:6], 0.0)
    assert (np.abs(d.d_frequencies[6:]) > 0).all()


# -- inputs ----------------------------------------------------------------------------------------
def test_bad_input_is_refused_with_the_argument_named():
    model = _model()
    good = np.zeros((2, 3, 3))
    cases = [
        (dict(d_stiffness=np.zeros((2, 4, 3))), r"d_stiffness: expected shape \(P, Nm, 3\) = \(P, 3, 3\)"),
        (dict(d_stiffness=np.zeros((3, 3))), r"d_stiffness: expected shape \(P, Nm, 3\)"),
        (dict(d_offsets=np.zeros((3, 3, 3))), r"d_offsets: expected 2 variables like d_stiffness"),
        (dict(spins=np.zeros((2, 3, 2))), r"spins: expected shape \(P, Nm, 3\)"),
        (dict(spins=np.full((2, 3, 3), np.nan)), r"spins: contains NaN"),
        (dict(d_offsets="none"), r"d_offsets: expected a real array"),
        (dict(d_stiffness=good + 1j), r"d_stiffness: expected real values"),
        (dict(count=0), r"count: expected a positive integer"),
        (dict(count=2.5), r"count: expected a positive integer"),
        (dict(max_frequency=-1.0), r"max_frequency: expected a value > 0"),
        (dict(max_frequency=1.0), r"max_frequency: no coupled mode at or below 1 Hz"),
    ]
    for change, message in cases:
        args = dict(d_stiffness=good, d_offsets=good, spins=good) | change
        with pytest.raises(ptc.InputError, match=message):
            coupled_mode_derivatives(model, **args)
    with pytest.raises(ptc.InputError, match=r"model: expected a ptcoupling.CoupledModel, got list"):
        coupled_mode_derivatives(list(model.mounts), good, good, good)


def test_variables_that_change_nothing_have_zero_derivatives():
    d = coupled_mode_derivatives(_model(), *(np.zeros((3, 3, 3)),) * 3)
    assert d.d_frequencies.shape == (14, 3)
    np.testing.assert_array_equal(d.d_frequencies, 0.0)
