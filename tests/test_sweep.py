"""Batched design evaluation (DesignSpace.evaluate) and design sweeps (ptcoupling.sweep):
every design against its own model's sweep, the distributed path against the in-process one
bit for bit, a worker killed mid-sweep, a resumed store, the generators' stratification, and the
post-processing against closed forms."""

import os
import signal

import numpy as np
import pytest

import ptcoupling as ptc
from ptcoupling import objectives as ob
from ptcoupling import sweep

LOAD = [0.0, 0.0, 100.0, 20.0, 5.0, 0.0]
OUTPUTS = [(4, 3), (5, 1)]


def _model(full_damping=False, table=False, n=8, seed=0):
    rng = np.random.default_rng(seed)
    freqs = np.linspace(8.0, 60.0, n)
    shapes = 0.03 * rng.standard_normal((60, n))
    if full_damping:
        a = rng.standard_normal((n, n))
        beta = np.diag(2 * 0.02 * 2 * np.pi * freqs) + 0.5 * a @ a.T / n
        basis = ptc.ModalBasis(shapes, freqs, damping_matrix=beta)
    else:
        basis = ptc.ModalBasis(shapes, freqs, damping=0.02)
    pt = ptc.Powertrain(200.0, [0.0, 0.0, 0.1], np.diag([10.0, 14.0, 16.0]))
    stiff = ptc.Table([0.0, 30.0, 100.0], [[3e5, 4e5, 6e5], [4e5, 5e5, 8e5], [5e5, 6e5, 9e5]]) if table else [3e5, 4e5, 6e5]
    positions = [[0.4, 0.3, 0.0], [-0.4, 0.3, 0.0], [0.0, -0.4, 0.0]]
    mounts = [ptc.Mount(p, stiff if i == 0 else [3e5, 4e5, 6e5], [100.0, 100.0, 100.0], loss_factor=0.05, node=i + 1)
              for i, p in enumerate(positions)]
    return ptc.CoupledModel(pt, mounts, basis)


def _space(model, geometry=True):
    space = ptc.DesignSpace(model)
    table = isinstance(model.mounts[0].stiffness, ptc.Table)
    space.add("stiffness", 0, axis="w", bounds=(0.3, 3.0) if table else (1e5, 2e6))
    space.add("damping", [1, 2], bounds=(10.0, 1000.0))
    space.add("loss_factor", 2, bounds=(0.01, 0.3))
    if geometry:
        space.add("position", 1, axis="x", bounds=(-0.05, 0.05))
        space.add("rotation", 0, axis="z", bounds=(-0.3, 0.3))
    return space


def _designs(space, count, seed=0):
    rng = np.random.default_rng(seed)
    return np.array([space.from_unit(u) for u in rng.random((count, len(space)))])


def _rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


@pytest.mark.parametrize("full_damping,table,geometry", [(False, False, True), (True, False, True),
                                                          (False, True, False), (False, False, False)])
def test_evaluate_equals_each_designs_own_sweep(full_damping, table, geometry):
    model = _model(full_damping, table)
    space = _space(model, geometry)
    x = _designs(space, 6)
    f = np.linspace(1.0, 80.0, 41)
    chassis = {(6, 2): np.linspace(1.0, 3.0, f.size) * (1 + 0.5j)}
    r = space.evaluate(x, f, powertrain_load=LOAD, chassis_load=chassis, outputs=OUTPUTS)
    assert r.outputs.shape == (6, f.size, 2) and r.mount_forces.shape == (6, f.size, 3, 3)
    for d, xd in enumerate(x):
        ref = space.model(xd).frequency_response(f, powertrain_load=LOAD, chassis_load=chassis, outputs=OUTPUTS)
        assert _rel(r.outputs[d], ref.outputs) < 1e-12
        assert _rel(r.powertrain[d], ref.powertrain) < 1e-12
        assert _rel(r.mount_forces[d], ref.mount_forces) < 1e-12


@pytest.mark.parametrize("method", ["second_order", "diagonal"])
def test_evaluate_approximations_equal_each_designs_own(method):
    model = _model()
    space = _space(model, geometry=False)
    x = _designs(space, 4, seed=3)
    f = np.linspace(1.0, 60.0, 30)
    r = space.evaluate(x, f, powertrain_load=LOAD, outputs=OUTPUTS, method=method)
    for d, xd in enumerate(x):
        ref = space.model(xd).frequency_response(f, powertrain_load=LOAD, outputs=OUTPUTS, method=method)
        assert _rel(r.outputs[d], ref.outputs) < 1e-12


def test_metrics_equal_the_objectives_design_by_design():
    model = _model(full_damping=True)
    space = _space(model)
    x = _designs(space, 5, seed=1)
    band = ob.band_level((4, 3), (5, 50), powertrain_load=LOAD)
    force = ob.mount_force((5, 50), mounts=[0, 2], norm="max", powertrain_load=LOAD)
    engine = ptc.Engine([[0.1 * i - 0.15, 0.0, 0.1] for i in range(4)], [[0, 0, 1]] * 4, [1, 0, 0],
                        bore=0.1, stroke=0.1, conrod=0.16, reciprocating_mass=0.6, firing_order=[1, 3, 4, 2],
                        rotating_unbalance=0.002)
    metrics = [band, force, ob.mode_frequency(2), band + 2.0 * force, ob.maximum(band, force),
               ob.static_deflection(), ob.run_up_level(engine, np.linspace(1000, 3000, 5), [2.0, 4.0], (4, 3))]
    r = space.evaluate(x, np.linspace(1, 10, 4), powertrain_load=LOAD, metrics=metrics, keep=())
    assert r.outputs is None and r.metrics.shape == (5, len(metrics))
    for d, xd in enumerate(x):
        want = [m(space, xd) for m in metrics]
        np.testing.assert_allclose(r.metrics[d], want, rtol=1e-11)
    assert r.metric_labels == [m.label for m in metrics]


def test_evaluate_refuses_bad_input():
    space = _space(_model())
    x = _designs(space, 3)
    f = np.linspace(1, 10, 5)
    bad = x.copy()
    bad[2, 1] = 1e5
    with pytest.raises(ptc.InputError, match=r"designs\[2, 1\] \(damping"):
        space.evaluate(bad, f, powertrain_load=LOAD)
    with pytest.raises(ptc.InputError, match="designs"):
        space.evaluate(x[:, :2], f, powertrain_load=LOAD)
    with pytest.raises(ptc.InputError, match="method"):
        space.evaluate(x, f, powertrain_load=LOAD, method="neumann")
    with pytest.raises(ptc.InputError, match="keep"):
        space.evaluate(x, f, powertrain_load=LOAD, keep=("modal",))
    with pytest.raises(ptc.InputError, match="metrics"):
        space.evaluate(x, f, powertrain_load=LOAD, metrics=[lambda r: 1.0])


def test_a_singular_design_is_named():
    """A design whose mounts leave the powertrain free at 0 Hz: the error names that design."""
    model = _model()
    space = ptc.DesignSpace(model)
    space.add("stiffness", [0, 1, 2], bounds=(0.0, 1e6))
    space.add("damping", [0, 1, 2], bounds=(0.0, 1e3))
    space.add("loss_factor", [0, 1, 2], bounds=(0.0, 0.3))
    x = np.array([[3e5, 100.0, 0.05], [3e5, 100.0, 0.05], [0.0, 0.0, 0.0]])
    with pytest.raises(ptc.SingularSystemError, match="design 2"):
        space.evaluate(x, [0.0, 5.0], powertrain_load=LOAD)


# -- generators --------------------------------------------------------------------------------
def test_latin_hypercube_and_sobol_are_stratified_inside_the_bounds():
    space = _space(_model())
    space.add("stiffness", 2, axis="u", bounds=(1e5, 1e7), scale="log")
    b = space.bounds
    for generator in (sweep.latin_hypercube, sweep.sobol):
        x = generator(space, 64, seed=4)
        assert x.shape == (64, len(space))
        assert ((x >= b[:, 0]) & (x <= b[:, 1])).all()
        u = np.array([space.to_unit(row) for row in x])
        # One point in each of the 64 equal strata of every variable's normalised range.
        for p in range(len(space)):
            strata = np.floor(u[:, p] * 64).clip(0, 63).astype(int)
            assert sorted(strata) == list(range(64)), (generator.__name__, p)
    assert not np.array_equal(sweep.sobol(space, 8, seed=1), sweep.sobol(space, 8, seed=2))
    np.testing.assert_array_equal(sweep.latin_hypercube(space, 8, seed=5), sweep.latin_hypercube(space, 8, seed=5))


def test_grid_spans_the_bounds_linearly_and_in_the_logarithm():
    model = _model()
    space = ptc.DesignSpace(model)
    space.add("stiffness", 0, axis="w", bounds=(1e5, 1e7), scale="log")
    space.add("damping", 1, axis="u", bounds=(10.0, 190.0))
    g = sweep.grid(space, [3, 2])
    np.testing.assert_allclose(g, [[1e5, 10], [1e5, 190], [1e6, 10], [1e6, 190], [1e7, 10], [1e7, 190]], rtol=1e-14)
    np.testing.assert_allclose(sweep.grid(space, 1), [[1e6, 100.0]], rtol=1e-14)
    with pytest.raises(ptc.InputError, match="levels"):
        sweep.grid(space, [2, 2, 2])


def test_monte_carlo_distributions():
    space = _space(_model(), geometry=False)
    x0 = np.array([5e5, 200.0, 0.1])
    x = sweep.monte_carlo(space, x0, tolerances=[15.0, 0.0, 30.0], samples=400, seed=2, distribution="uniform")
    assert (x[:, 1] == 200.0).all()
    # Uniform over ±15 %: one sample in each of the 400 equal strata of [0.85, 1.15] x0.
    strata = np.floor((x[:, 0] / x0[0] - 0.85) / 0.3 * 400).clip(0, 399).astype(int)
    assert sorted(strata) == list(range(400))
    n = sweep.monte_carlo(space, x0, tolerances=15.0, samples=4000, seed=3)
    # Normal with sigma = tolerance / 3: the sample's spread and quantiles.
    assert abs(n[:, 0].std() / (0.05 * x0[0]) - 1) < 0.02
    assert abs(np.percentile(n[:, 0], 97.5) / x0[0] - (1 + 0.05 * 1.959964)) < 0.003
    with pytest.raises(ptc.InputError, match="leaves the bounds"):
        sweep.monte_carlo(space, x0, tolerances=[15.0, 0.0, 300.0], samples=10, distribution="uniform")
    space.add("position", 1, axis="x", bounds=(-0.05, 0.05))
    with pytest.raises(ptc.InputError, match="zero nominal"):
        sweep.monte_carlo(space, tolerances=10.0, samples=10)


def test_monte_carlo_envelope_matches_the_analytic_percentiles():
    """One variable, uniform over ±20 %: at a frequency where the level is monotone in the
    variable, the p-th percentile of the level is the level of the design at the variable's
    p-th percentile, x0 (0.8 + 0.4 p / 100). With a Latin hypercube each of the n strata holds one
    sample, so the sample percentile lies between the levels at p ∓ 2/n."""
    model = _model()
    space = ptc.DesignSpace(model)
    space.add("stiffness", [0, 1, 2], axis="w", bounds=(1e5, 2e6))
    n, x0 = 1000, 6e5
    x = sweep.monte_carlo(space, [x0], tolerances=20.0, samples=n, seed=7, distribution="uniform")
    f = np.linspace(2.0, 40.0, 20)
    ds = sweep.run(space, x, f, powertrain_load=LOAD, outputs=[(4, 3)], progress=False, keep=("outputs",))
    env = sweep.envelope(ds, (4, 3), quantity="acceleration", percentiles=(5, 50, 95))
    assert env.dims == ("percentile", "frequency")

    def level(value):
        r = space.model([value]).frequency_response(f, powertrain_load=LOAD, outputs=[(4, 3)])
        return np.abs(r.outputs[:, 0] * (2j * np.pi * f) ** 2)

    probe = np.array([level(v) for v in np.linspace(0.8 * x0, 1.2 * x0, 9)])
    d = np.diff(probe, axis=0)
    rising, falling = (d > 0).all(axis=0), (d < 0).all(axis=0)
    assert rising.sum() >= 3 and falling.sum() >= 3
    for i, p in enumerate((5, 50, 95)):
        # A falling level's p-th percentile is that of the design at the (100 - p)-th.
        for mask, q in ((rising, p / 100), (falling, 1 - p / 100)):
            lo, hi = level(x0 * (0.8 + 0.4 * (q - 2 / n))), level(x0 * (0.8 + 0.4 * (q + 2 / n)))
            low, high = np.minimum(lo, hi), np.maximum(lo, hi)
            got = env.values[i]
            assert ((got >= low * (1 - 1e-12)) & (got <= high * (1 + 1e-12)))[mask].all()


def test_ranking_and_share_against_closed_forms():
    """The static deflection depends on the vertical rates only, monotonically: its rank
    correlation with the linked vertical rate is -1 exactly, with a damping ~0; the share of
    designs within a deflection limit is the share of rates above the rate that gives it."""
    model = _model()
    space = ptc.DesignSpace(model)
    space.add("stiffness", [0, 1, 2], axis="w", bounds=(2e5, 1e6))
    space.add("damping", [0, 1, 2], bounds=(10.0, 1000.0))
    n = 500
    x = sweep.latin_hypercube(space, n, seed=11)
    deflection = ob.static_deflection(axis="w")
    ds = sweep.run(space, x, [5.0], powertrain_load=LOAD, metrics=[deflection], keep=(), progress=False)
    rank = sweep.ranking(ds, deflection.label)
    assert rank[0][0] == space.names[0] and rank[0][1] == pytest.approx(-1.0, abs=1e-12)
    assert abs(rank[1][1]) < 0.15
    k_star = 5e5
    limit = deflection(space, [k_star, 100.0])
    share = sweep.share_within(ds, limit, metric=0)
    assert abs(share - (1e6 - k_star) / (1e6 - 2e5)) <= 1.0 / n + 1e-12


# -- the sweep: in process, store and resume ---------------------------------------------------
def test_run_in_process_equals_evaluate_and_builds_the_dataset():
    space = _space(_model())
    x = _designs(space, 23, seed=2)
    f = np.linspace(1, 50, 17)
    band = ob.band_level((4, 3), (5, 40), powertrain_load=LOAD)
    ds = sweep.run(space, x, f, powertrain_load=LOAD, outputs=OUTPUTS, metrics=[band], chunk=5, progress=False)
    ref = space.evaluate(x, f, powertrain_load=LOAD, outputs=OUTPUTS, metrics=[band])
    assert ds["outputs"].dims == ("design", "frequency", "output")
    assert ds["mount_forces"].dims == ("design", "frequency", "mount", "axis")
    assert list(ds["output"].values) == ["4:3", "5:1"] and list(ds["variable"].values) == space.names
    np.testing.assert_array_equal(ds["design_table"].values, x)
    assert _rel(ds["outputs"].values, ref.outputs) < 1e-13
    assert _rel(ds["metrics"].values, ref.metrics) < 1e-13
    assert ds.attrs["chunks"] == 5 and ds.attrs["chunks_computed"] == 5


class _Stop(Exception):
    pass


def test_a_stopped_sweep_resumes_on_its_store(tmp_path):
    pytest.importorskip("zarr")
    space = _space(_model())
    x = _designs(space, 30, seed=5)
    f = np.linspace(1, 50, 11)
    band = ob.band_level((4, 3), (5, 40), powertrain_load=LOAD)
    args = dict(powertrain_load=LOAD, outputs=OUTPUTS, metrics=[band], chunk=4)
    whole = sweep.run(space, x, f, progress=False, store=tmp_path / "whole.zarr", **args)
    seen = []

    def stop_after_three(done, total):
        seen.append(done)
        if len(seen) == 3:
            raise _Stop

    store = tmp_path / "stopped.zarr"
    with pytest.raises(_Stop):
        sweep.run(space, x, f, progress=stop_after_three, store=store, **args)
    ran = []
    resumed = sweep.run(space, x, f, progress=lambda done, total: ran.append(done), store=store, **args)
    assert resumed.attrs["chunks"] == 8 and resumed.attrs["chunks_computed"] == 5 and len(ran) == 5
    for name in ("outputs", "mount_forces", "powertrain", "metrics", "design_table"):
        np.testing.assert_array_equal(resumed[name].values, whole[name].values)
    # Another sweep on the same store is refused unless asked.
    with pytest.raises(ptc.InputError, match="another sweep"):
        sweep.run(space, x[:20], f, progress=False, store=store, **args)
    again = sweep.run(space, x[:20], f, progress=False, store=store, overwrite=True, **args)
    assert again.sizes["design"] == 20


# -- the sweep on a Dask cluster ---------------------------------------------------------------
@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("dask.distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                       env={"RAYON_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_distributed_equals_in_process_bitwise_and_sends_the_task_once(client):
    space = _space(_model(full_damping=True))
    x = _designs(space, 40, seed=8)
    f = np.linspace(1, 60, 29)
    band = ob.band_level((4, 3), (5, 40), powertrain_load=LOAD)
    args = dict(powertrain_load=LOAD, outputs=OUTPUTS, metrics=[band, ob.mode_frequency(1)], chunk=3)
    local = sweep.run(space, x, f, progress=False, **args)
    before = client.run(sweep.tasks_received)
    remote = sweep.run(space, x, f, progress=False, client=client, **args)
    after = client.run(sweep.tasks_received)
    assert remote.attrs["where"] == "dask" and remote.attrs["chunks"] == 14
    for name in ("outputs", "mount_forces", "powertrain", "metrics"):
        np.testing.assert_array_equal(remote[name].values, local[name].values)
    # The shared data reached each worker once for the 14 tasks.
    assert {w: after[w] - before.get(w, 0) for w in after} == {w: 1 for w in after}
    # A scheduler's address: a client of its own for the sweep, the same bits.
    by_address = sweep.run(space, x, f, progress=False, client=client.scheduler.address, **args)
    np.testing.assert_array_equal(by_address["outputs"].values, local["outputs"].values)
    with pytest.raises(ptc.InputError, match="client"):
        sweep.run(space, x, f, progress=False, client="nowhere", **args)


def test_a_worker_killed_mid_sweep_loses_nothing(client, tmp_path):
    space = _space(_model(full_damping=True, n=60, seed=2), geometry=False)
    x = _designs(space, 48, seed=9)
    f = np.linspace(1, 60, 400)
    args = dict(powertrain_load=LOAD, outputs=OUTPUTS, chunk=2, keep=("outputs",))
    local = sweep.run(space, x, f, progress=False, **args)
    pids = client.run(os.getpid)
    victim = sorted(pids.values())[0]
    killed = []

    def kill_once(done, total):
        if not killed:
            os.kill(victim, signal.SIGKILL)
            killed.append(done)

    remote = sweep.run(space, x, f, progress=kill_once, client=client, store=tmp_path / "s.zarr", **args)
    assert killed and killed[0] < remote.attrs["chunks"]
    assert victim not in client.run(os.getpid).values()
    assert bool(remote["computed"].values.all())
    np.testing.assert_array_equal(remote["outputs"].values, local["outputs"].values)


def test_differential_evolution_on_the_workers_matches_in_process(client, monkeypatch):
    # A cache smaller than a population: it is cleared between populations, never inside one.
    import ptcoupling.optimization
    monkeypatch.setattr(ptcoupling.optimization, "CACHE_DESIGNS", 8)
    model = _model()
    space = ptc.DesignSpace(model)
    space.add("stiffness", 0, axis="w", bounds=(1e5, 2e6), scale="log")
    space.add("stiffness", 1, axis="w", bounds=(1e5, 2e6), scale="log")
    objective = ob.band_level((4, 3), (5, 50), powertrain_load=LOAD)
    constraint = ob.static_deflection() <= 0.01
    options = dict(maxiter=4, popsize=5, seed=1, polish=False)
    remote = ptc.optimize(space, objective, [constraint], method="differential_evolution",
                          options=dict(options, workers=sweep.mapper(client)))
    local = ptc.optimize(space, objective, [constraint], method="differential_evolution",
                         options=dict(options, workers=map))
    np.testing.assert_allclose(remote.x, local.x, rtol=1e-12)
    # Every member of the 4 + 1 populations of 10 was evaluated (at least once: the small cache
    # makes scipy's repeated requests evaluate some again).
    assert remote.evaluations >= 50 and len(remote.history) == remote.evaluations
    for e in remote.history:
        assert e.objective == pytest.approx(objective(space, e.x), rel=1e-12)
        assert e.constraints[0] == pytest.approx(constraint.objective(space, e.x), rel=1e-12)
    with pytest.raises(ptc.InputError, match="Client"):
        sweep.mapper("local")


def test_a_metric_on_the_sweeps_own_frequencies_and_loads_reuses_it():
    space = _space(_model(full_damping=True))
    x = _designs(space, 4, seed=12)
    band = ob.band_level((5, 1), (5, 40), quantity="velocity", powertrain_load=LOAD)
    force = ob.mount_force((5, 40), mounts=[1], powertrain_load=band.powertrain_load)
    r = space.evaluate(x, band.frequencies, powertrain_load=band.powertrain_load, outputs=OUTPUTS,
                       metrics=[band, force], keep=("outputs",))
    np.testing.assert_allclose(r.metrics[:, 0], [band(space, xd) for xd in x], rtol=1e-11)
    np.testing.assert_allclose(r.metrics[:, 1], [force(space, xd) for xd in x], rtol=1e-11)
    assert r.mount_forces is None


def test_envelope_and_ranking_plots_draw_the_data():
    import xarray as xr
    from ptcoupling import plots
    f = np.linspace(1.0, 10.0, 7)
    values = np.array([np.full(7, 1.0), np.linspace(2, 3, 7), np.full(7, 4.0)])
    env = xr.DataArray(values, dims=("percentile", "frequency"), coords={"percentile": [5.0, 50.0, 95.0], "frequency": f},
                       name="acceleration (m/s²) at seat")
    nominal = np.linspace(2.1, 3.1, 7)
    fig = plots.tolerance_envelope(env, nominal, limit=3.5)
    ax = fig.axes[0]
    lines = {line.get_label(): line for line in ax.get_lines()}
    np.testing.assert_allclose(lines["P50"].get_ydata(), values[1])
    np.testing.assert_allclose(lines["nominal"].get_ydata(), nominal)
    np.testing.assert_allclose(lines["limit 3.5"].get_ydata(), [3.5, 3.5])
    band = ax.collections[0].get_paths()[0].vertices
    assert band[:, 1].min() == pytest.approx(1.0) and band[:, 1].max() == pytest.approx(4.0)
    fig = plots.sensitivity_ranking([("a", -0.9), ("b", 0.4), ("c", 0.0)])
    widths = [p.get_width() for p in fig.axes[0].patches]
    np.testing.assert_allclose(widths, [-0.9, 0.4, 0.0])
    with pytest.raises(ptc.InputError, match="ranking"):
        plots.sensitivity_ranking([])
    with pytest.raises(ptc.InputError, match="envelope"):
        plots.tolerance_envelope(env.isel(percentile=[0]))


def test_store_fingerprint_covers_loads_method_and_model(tmp_path):
    pytest.importorskip("zarr")
    space = _space(_model(), geometry=False)
    x = _designs(space, 12, seed=3)
    f = np.linspace(1, 40, 9)
    store = tmp_path / "s.zarr"

    def stop(done, total):
        raise _Stop

    with pytest.raises(_Stop):
        sweep.run(space, x, f, powertrain_load=LOAD, outputs=OUTPUTS, chunk=4, store=store, progress=stop)
    for changed in (dict(powertrain_load=[10 * v for v in LOAD]), dict(powertrain_load=LOAD, method="diagonal")):
        with pytest.raises(ptc.InputError, match="another sweep"):
            sweep.run(space, x, f, outputs=OUTPUTS, chunk=4, store=store, progress=False, **changed)
    other = _space(_model(seed=4), geometry=False)
    with pytest.raises(ptc.InputError, match="another sweep"):
        sweep.run(other, x, f, powertrain_load=LOAD, outputs=OUTPUTS, chunk=4, store=store, progress=False)
    # Without an explicit chunk a resumed store keeps its own.
    done = sweep.run(space, x, f, powertrain_load=LOAD, outputs=OUTPUTS, store=store, progress=False)
    assert done.attrs["chunk_designs"] == 4 and done.attrs["chunks_computed"] == 2


def test_a_singular_design_is_named_by_its_index_in_the_sweep():
    model = _model()
    space = ptc.DesignSpace(model)
    space.add("stiffness", [0, 1, 2], bounds=(0.0, 1e6))
    space.add("damping", [0, 1, 2], bounds=(0.0, 1e3))
    space.add("loss_factor", [0, 1, 2], bounds=(0.0, 0.3))
    x = np.tile([3e5, 100.0, 0.05], (7, 1))
    x[5] = 0.0
    with pytest.raises(ptc.SingularSystemError, match="design 5"):
        sweep.run(space, x, [0.0, 5.0], powertrain_load=LOAD, chunk=2, progress=False)


def test_a_metric_is_not_taken_from_an_approximate_sweep():
    space = _space(_model())
    x = _designs(space, 3, seed=13)
    band = ob.band_level((4, 3), (5, 40), powertrain_load=LOAD)
    r = space.evaluate(x, band.frequencies, powertrain_load=band.powertrain_load, outputs=[(4, 3)], metrics=[band],
                       method="second_order")
    np.testing.assert_allclose(r.metrics[:, 0], [band(space, xd) for xd in x], rtol=1e-11)


def test_no_design_and_nothing_kept():
    space = _space(_model())
    f = np.linspace(1, 10, 4)
    r = space.evaluate(np.zeros((0, len(space))), f, powertrain_load=LOAD, outputs=OUTPUTS)
    assert r.outputs.shape == (0, 4, 2) and r.mount_forces.shape == (0, 4, 3, 3) and r.metrics.shape == (0, 0)
    r = space.evaluate(_designs(space, 2), f, powertrain_load=LOAD, keep=())
    assert r.outputs is None and r.powertrain is None and r.metrics.shape == (2, 0)


def test_a_local_cluster_is_closed_when_the_sweep_is_refused(tmp_path, monkeypatch):
    """client="local" with a store of another sweep: the InputError comes after the cluster
    started, which is closed all the same."""
    pytest.importorskip("dask.distributed")
    closed = []
    real = sweep.local_cluster

    def tracked(*args, **kwargs):
        cluster = real(*args, **{**kwargs, "workers": 1})
        close = cluster.close
        cluster.close = lambda *a, **k: (closed.append(True), close(*a, **k))
        return cluster

    monkeypatch.setattr(sweep, "local_cluster", tracked)
    space = _space(_model(), geometry=False)
    x = _designs(space, 6, seed=1)
    store = tmp_path / "s.zarr"
    sweep.run(space, x, [5.0, 10.0], powertrain_load=LOAD, chunk=3, store=store, progress=False)
    with pytest.raises(ptc.InputError, match="another sweep"):
        sweep.run(space, x[:4], [5.0, 10.0], powertrain_load=LOAD, chunk=3, store=store, progress=False,
                  client="local")
    assert closed == [True]
