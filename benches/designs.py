#!/usr/bin/env python3
"""Batched design evaluation (DesignSpace.evaluate) and the design sweep (ptcoupling.sweep.run).

    python benches/designs.py            # D = 10 000 designs x F = 500, memory at D = 100 000
    python benches/designs.py --quick    # D = 500 (sweep.run: 1 000), memory at D = 5 000
    python benches/designs.py --parts 2  # only the sweep.run table (1: evaluate, 3: memory)

Same synthetic bus-scale model as benches/sweep.py (N = 64 146 DOF, n = 105 random modes, ζ =
0.02 diagonal β, the paper's powertrain on its three mounts, 220 N m about x at the CG, one
vertical output DOF). The design variables are the nine stiffnesses of the three mounts (u, v, w
of each), 3e5-3e6 N/m on a log scale; the designs are a Latin hypercube (seed 0); F = 500
frequencies 5-40 Hz; the metric is ``band_level(output, (5, 40))``, the RMS acceleration over
all 500 frequencies.

1. In process, ``space.evaluate`` of D designs in one call (outputs kept; and metrics only,
   keep=()) in design-frequencies per second, against the frequencies per second of one
   500-frequency sweep ``model.frequency_response(..., outputs=[out], modal=False)`` of a
   model built beforehand (the reference, best of several repeats), and against a Python loop
   of ``space.model(x).frequency_response(...)`` over distinct designs. Rounds of all variants
   in turn, best kept. Target: evaluate / single sweep >= 0.8.

2. ``ptcoupling.sweep.run`` (keep=(), the one metric, progress off, default chunks) in process,
   and on a ``ptcoupling.sweep.local_cluster`` of 1 worker (2 core threads) and of 2 workers
   (1 core thread each). The wall time is taken around ``run`` (checks, the reduced model, the
   broadcast of the task, the tasks, the Dataset); best of several repeats. Cluster start-up
   (``local_cluster`` + ``Client`` + all workers up) and the first, tiny sweep on each cluster
   (the workers import ptcoupling and unpickle their first task) are not in the wall time and
   are reported separately. Target: 2 workers / in process >= 0.7. ``local_cluster`` keeps
   glibc's malloc defaults in the workers (Dask's nanny would set MALLOC_TRIM_THRESHOLD_, which
   turns off the dynamic mmap threshold, so that every large buffer a task allocates is a fresh
   mmap, page-faulted in again); the minor page faults of the worker processes (getrusage,
   summed over the workers, around the timed run; in process, this process's) per
   design show the mechanism.

   Per-task overhead = (wall time x workers - pure compute time) / tasks, where the pure
   compute time is the sum over the tasks of their "compute" intervals as Dask's task stream
   records them on the workers (``get_task_stream``): the worker time per task not spent in
   the task's own function (scheduling, sending the designs and the results, the client's
   handling of each result, idle time at the end). The workers' compute itself is compared
   with the in-process run in a note (sum of compute / workers against the in-process wall
   time).

3. Memory: ``sweep.run`` in process with keep=() and the metric, in a fresh Python process per
   case (so that no earlier case's resident heap hides an allocation): the peak resident set
   during the call (VmHWM, its counter reset through /proc/self/clear_refs just before) against
   the RSS after building the model and the RSS just before the call (after the designs and a
   32-design sweep, which makes run()'s imports and the core's threads resident), and beside the
   D x F x 16 B that an array of the outputs would take. Cases: the largest D with the default
   chunks, a tenth of it, and the largest D with a fixed chunk, so that the table shows what the
   peak grows with.

4. Full β (the damping matrix of benches/dense.py, a dense positive semi-definite β of the same
   modal damping): ``space.evaluate`` of D designs (default 2 000) through the chassis
   receptance formed once per frequency from the chassis's complex modes, against one sweep of
   one design by the dense route
   (``frequency_response``, outputs only), in design-frequencies per second.

Agreement checks (printed; exit status 1 beyond 1e-10): evaluate's outputs against the single
sweeps of the same designs, its metric against the objective evaluated design by design, every
sweep.run's metrics against evaluate's.
"""

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import sweep as bench  # noqa: E402  (the model and header of benches/sweep.py)

N_FREQ = 500
BAND = (5.0, 40.0)
K_BOUNDS = (3e5, 3e6)
MEMORY_MARK = "DESIGNS-MEMORY "
#: This process's environment at start (see part_sweep_run).
ENVIRON = dict(os.environ)


def build(d_designs=0):
    """(inputs, model, space, frequencies, output, metric, designs): the bench model with the
    nine stiffness variables and ``d_designs`` Latin-hypercube designs."""
    import ptcoupling as ptc
    from ptcoupling import objectives as ob
    from ptcoupling import sweep as psweep
    inp = bench.build_inputs(105, 2)
    model = bench.setup_ptc(inp)
    space = ptc.DesignSpace(model)
    for i in range(3):
        for axis in "uvw":
            space.add("stiffness", i, axis=axis, bounds=K_BOUNDS, scale="log")
    f = np.linspace(BAND[0], BAND[1], N_FREQ)
    out = inp["output"]
    metric = ob.band_level(out, BAND, frequencies=f, powertrain_load=bench.LOAD)
    x = psweep.latin_hypercube(space, d_designs, seed=0) if d_designs else None
    return inp, model, space, f, out, metric, x


def best_of(fn, repeat):
    best, res = float("inf"), None
    for _ in range(repeat):
        res = None
        t0 = time.perf_counter()
        res = fn()
        best = min(best, time.perf_counter() - t0)
    return best, res


def rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def fmt(r):
    return bench.fmt_rate(r)


def verdict(ratio, target):
    return "met (>= %.1f)" % target if ratio >= target else "MISSED (< %.1f)" % target


# ----------------------------------------------------------------------------------------------
# 1. In-process evaluate against single sweeps
# ----------------------------------------------------------------------------------------------
def part_evaluate(model, space, f, out, metric, x, args, checks):
    load = bench.LOAD
    d = x.shape[0]
    x0 = x[0]
    single_model = space.model(x0)
    loop_x = x[:args.loop]

    def single():
        return single_model.frequency_response(f, powertrain_load=load, outputs=[out], modal=False)

    def loop():
        for xi in loop_x:
            space.model(xi).frequency_response(f, powertrain_load=load, outputs=[out], modal=False)

    def batched():
        return space.evaluate(x, f, powertrain_load=load, outputs=[out], keep=("outputs",))

    def batched_metric():
        return space.evaluate(x, f, powertrain_load=load, outputs=[out], keep=(), metrics=[metric])

    names = {"single": "one sweep, model.frequency_response (F = %d, outputs only; the reference)" % N_FREQ,
             "loop": "loop of space.model(x).frequency_response over %d designs" % loop_x.shape[0],
             "batched": "space.evaluate, keep=(\"outputs\",)",
             "metric": "space.evaluate, keep=(), one band_level metric"}
    fns = {"single": (single, args.repeat_single), "loop": (loop, 1), "batched": (batched, 1),
           "metric": (batched_metric, 1)}
    work = {"single": N_FREQ, "loop": loop_x.shape[0] * N_FREQ, "batched": d * N_FREQ, "metric": d * N_FREQ}
    designs = {"single": 1, "loop": loop_x.shape[0], "batched": d, "metric": d}
    for fn, _ in fns.values():  # warm-up: the thread pool, the space's cache, page faults
        fn()
    best = {k: float("inf") for k in fns}
    results = {}
    for rnd in range(args.rounds):
        for k, (fn, rep) in fns.items():
            print("  evaluate round %d: %s ..." % (rnd + 1, k), file=sys.stderr, flush=True)
            t, res = best_of(fn, rep)
            best[k] = min(best[k], t)
            if k in ("batched", "metric"):
                results[k] = res
            res = None
    ref_rate = work["single"] / best["single"]
    rows = []
    for k in fns:
        rate = work[k] / best[k]
        ratio = rate / ref_rate
        target = verdict(ratio, 0.8) if k == "batched" else ""
        rows.append([names[k], "{:,}".format(designs[k]), "%.4f" % best[k] if best[k] < 1 else "%.2f" % best[k],
                     fmt(rate), "%.2fx" % ratio, target])
    # Agreement: evaluate's outputs against single sweeps of the same designs, its metric against
    # the objective design by design.
    pick = sorted({0, d // 2, d - 1})
    diff_out = max(rel(results["batched"].outputs[i, :, 0],
                       space.model(x[i]).frequency_response(f, powertrain_load=load, outputs=[out],
                                                            modal=False).outputs[:, 0]) for i in pick)
    diff_metric = max(rel(results["metric"].metrics[i, 0], metric(space, x[i])) for i in pick)
    checks.append(("evaluate outputs vs single sweeps (designs %s)" % pick, diff_out))
    checks.append(("evaluate metric vs the objective design by design", diff_metric))
    return rows, ref_rate, best, results["metric"].metrics[:, 0]


# ----------------------------------------------------------------------------------------------
# 2. sweep.run in process and on local clusters
# ----------------------------------------------------------------------------------------------
def timed_run(space, x, f, out, metric, client):
    from ptcoupling import sweep as psweep
    t0 = time.perf_counter()
    ds = psweep.run(space, x, f, powertrain_load=bench.LOAD, outputs=[out], metrics=[metric], client=client,
                    keep=(), progress=False)
    wall = time.perf_counter() - t0
    return wall, ds


def minor_faults():
    """Minor page faults of this process so far (getrusage)."""
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


def compute_intervals(records):
    """Seconds of "compute" of the sweep's chunk tasks in a Dask task stream, and their count."""
    total, count = 0.0, 0
    for r in records:
        if "_run_chunk" not in str(r.get("key", "")):
            continue
        count += 1
        for ss in r.get("startstops", ()):
            if ss.get("action") == "compute":
                total += ss["stop"] - ss["start"]
    return total, count


def part_sweep_run(space, f, out, metric, x, args, ref_metric, checks):
    import dask
    from dask.distributed import Client, get_task_stream
    from ptcoupling import sweep as psweep
    cores = os.cpu_count() or 1
    d = x.shape[0]
    res = {}

    def in_process(label):
        best = None
        for rep in range(args.repeat_run):
            print("  sweep.run in process (%s), repeat %d ..." % (label, rep + 1), file=sys.stderr, flush=True)
            faults = minor_faults()
            wall, ds = timed_run(space, x, f, out, metric, None)
            faults = minor_faults() - faults
            if best is None or wall < best["wall"]:
                best = dict(wall=wall, attrs=dict(ds.attrs), metrics=np.asarray(ds["metrics"].values)[:, 0],
                            faults=faults)
            ds = None
        return best

    # A tiny sweep first: run()'s imports (xarray, pandas) are not the sweep's.
    psweep.run(space, x[:32], f, powertrain_load=bench.LOAD, outputs=[out], metrics=[metric], keep=(),
               progress=False)
    first = in_process("before the clusters")
    configs = [(w, True) for w in args.workers]
    for workers, trim in configs:
        print("  starting a LocalCluster of %d worker(s)%s ..." % (workers, "" if trim else ", glibc malloc defaults"),
              file=sys.stderr, flush=True)
        environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ"))
        if not trim:
            environ.pop("MALLOC_TRIM_THRESHOLD_", None)
        cluster = client = None
        t0 = time.perf_counter()
        try:
            with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}):
                cluster = psweep.local_cluster(workers=workers)
            client = Client(cluster)
            client.wait_for_workers(workers)
            startup = time.perf_counter() - t0
            # The first sweep on the cluster: the workers import ptcoupling and build the core.
            warm_x = x[:2 * workers]
            t0 = time.perf_counter()
            psweep.run(space, warm_x, f, powertrain_load=bench.LOAD, outputs=[out], metrics=[metric], client=client,
                       keep=(), progress=False, chunk=1)
            first_sweep = time.perf_counter() - t0
            threads = client.run(lambda: os.environ.get("RAYON_NUM_THREADS", "?"))
            trims = client.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_", "unset"))
            best = None
            for rep in range(args.repeat_run):
                print("  sweep.run on %d worker(s), repeat %d ..." % (workers, rep + 1), file=sys.stderr, flush=True)
                faults = client.run(minor_faults)
                with get_task_stream(client) as ts:
                    wall, ds = timed_run(space, x, f, out, metric, client)
                faults = sum(v - faults[k] for k, v in client.run(minor_faults).items())
                compute, counted = compute_intervals(ts.data)
                if best is None or wall < best["wall"]:
                    best = dict(wall=wall, attrs=dict(ds.attrs), compute=compute, counted=counted,
                                metrics=np.asarray(ds["metrics"].values)[:, 0], faults=faults)
                ds = None
            best.update(startup=startup, first_sweep=first_sweep, workers=workers,
                        threads=",".join(sorted(set(str(v) for v in threads.values()))),
                        trim=",".join(sorted(set(str(v) for v in trims.values()))))
            res[(workers, trim)] = best
        finally:
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()
            # The nanny writes its pre-spawn variables into this process's environment, where
            # the next cluster's workers and the memory cases' processes would inherit them.
            os.environ.clear()
            os.environ.update(ENVIRON)
    last = in_process("after the clusters")
    inproc = first if first["wall"] <= last["wall"] else last
    rate_in = d / inproc["wall"]
    rows = []
    a = inproc["attrs"]
    rows.append(["in process", "1 x %d (the core's threads)" % cores, "{:,}".format(a["chunk_designs"]),
                 str(a["chunks"]), "-", "%.2f" % inproc["wall"], "%.2f" % a["seconds"], fmt(rate_in), "1.00x",
                 "%.1f" % (1e3 * inproc["wall"] / a["chunks"]), "-", "%.1f" % (inproc["faults"] / d), ""])
    checks.append(("sweep.run in process metrics vs evaluate", rel(inproc["metrics"], ref_metric)))
    notes = []
    for (workers, trim), r in res.items():
        a = r["attrs"]
        tasks = a["chunks"]
        rate = d / r["wall"]
        ratio = rate / rate_in
        overhead = (r["wall"] * workers - r["compute"]) / tasks
        target = verdict(ratio, 0.7) if workers == 2 else ""
        where = "LocalCluster" + ("" if trim else ", MALLOC_TRIM_THRESHOLD_ unset")
        label = "%d worker(s)%s" % (workers, "" if trim else " (malloc defaults)")
        rows.append([where, "%d x %s" % (workers, r["threads"]), "{:,}".format(a["chunk_designs"]),
                     str(tasks), "%.1f + %.1f" % (r["startup"], r["first_sweep"]), "%.2f" % r["wall"],
                     "%.2f" % a["seconds"], fmt(rate), "%.2fx" % ratio,
                     "%.1f" % (1e3 * r["compute"] / max(r["counted"], 1)), "%.1f" % (1e3 * overhead),
                     "%.1f" % (r["faults"] / d), target])
        checks.append(("sweep.run on %s metrics vs evaluate" % label, rel(r["metrics"], ref_metric)))
        notes.append("%s, MALLOC_TRIM_THRESHOLD_ in the workers: %s; their pure compute, the sum over %d tasks / %d = "
                     "%.2f s, against the in-process wall time %.2f s (%.2fx); the rest of the wall time, %.2f s, is "
                     "the overhead"
                     % (label, r["trim"], r["counted"], workers, r["compute"] / workers, inproc["wall"],
                        r["compute"] / workers / inproc["wall"], r["wall"] - r["compute"] / workers))
    notes.append("in process: best of %d before and %d after the clusters: %.2f s and %.2f s"
                 % (args.repeat_run, args.repeat_run, first["wall"], last["wall"]))
    return rows, notes


# ----------------------------------------------------------------------------------------------
# 3. Memory in a fresh process
# ----------------------------------------------------------------------------------------------
def memory_child(d, chunk):
    from ptcoupling import sweep as psweep
    inp, model, space, f, out, metric, _ = build()
    del inp  # the model holds its own copy of the shapes; the bench's Phi goes
    bench.release_free_memory()
    rss_model = bench.rss_kib()
    x = psweep.latin_hypercube(space, d, seed=0)
    # A tiny sweep first: the imports run() makes (xarray, pandas), the core's thread pool and
    # its workspaces are resident before the measured call, as they are after any first sweep.
    psweep.run(space, x[:32], f, powertrain_load=bench.LOAD, outputs=[out], metrics=[metric], keep=(),
               progress=False)
    bench.release_free_memory()
    rss_before = bench.rss_kib()
    reset = bench.reset_peak()
    t0 = time.perf_counter()
    ds = psweep.run(space, x, f, powertrain_load=bench.LOAD, outputs=[out], metrics=[metric], keep=(),
                    progress=False, chunk=chunk)
    wall = time.perf_counter() - t0
    peak = bench.peak_rss_kib()
    res = dict(d=d, chunk=int(ds.attrs["chunk_designs"]), chunks=int(ds.attrs["chunks"]), wall=wall,
               rss_model_mb=rss_model / bench.KIB, rss_before_mb=rss_before / bench.KIB, peak_mb=peak / bench.KIB,
               reset=reset, designs_mb=x.nbytes / bench.MB,
               metrics_mb=np.asarray(ds["metrics"].values).nbytes / bench.MB)
    print(MEMORY_MARK + json.dumps(res))


def memory_case(d, chunk):
    cmd = [sys.executable, os.path.abspath(__file__), "--memory-child", str(d)]
    if chunk:
        cmd += ["--chunk", str(chunk)]
    print("  memory: sweep.run of %d designs (chunk %s) in a fresh process ..." % (d, chunk or "default"),
          file=sys.stderr, flush=True)
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError("memory child failed: %s\n%s" % (" ".join(cmd), done.stderr[-2000:]))
    line = next(s for s in done.stdout.splitlines() if s.startswith(MEMORY_MARK))
    return json.loads(line[len(MEMORY_MARK):])


def part_memory(args):
    cases = [(args.memory_designs, None), (args.memory_designs // 10, None), (args.memory_designs, args.memory_chunk)]
    rows = []
    for d, chunk in cases:
        r = memory_case(d, chunk)
        extra = r["peak_mb"] - r["rss_before_mb"]
        full = 16.0 * d * N_FREQ / bench.MB
        per_chunk = 16.0 * r["chunk"] * N_FREQ / bench.MB
        rows.append(["{:,}".format(d), "{:,}".format(r["chunk"]) + ("" if chunk else " (default)"), str(r["chunks"]),
                     "%.0f" % r["rss_model_mb"], "%.0f" % r["rss_before_mb"], "%.0f" % r["peak_mb"], "%.1f" % extra,
                     "%.1f" % per_chunk, "%.1fx" % (extra / per_chunk), "%.0f" % full, "%.1f" % r["wall"],
                     fmt(d / r["wall"]) + ("" if r["reset"] else " (peak counter not reset)")])
    return rows


# ----------------------------------------------------------------------------------------------
def part_full_beta(args, checks):
    """Full β: space.evaluate against one dense sweep (design-frequencies per second)."""
    import ptcoupling as ptc
    import dense as dense_bench
    inp = bench.build_inputs(105, 2)
    model = dense_bench.setup_ptc_full(inp, dense_bench.full_beta(inp), route="auto")
    reference = ptc.CoupledModel(model.powertrain, model.mounts, model.chassis, route="dense")
    space = ptc.DesignSpace(model)
    for i in range(3):
        for axis in "uvw":
            space.add("stiffness", i, axis=axis, bounds=K_BOUNDS, scale="log")
    from ptcoupling import sweep as psweep
    x = psweep.latin_hypercube(space, args.full_designs, seed=0)
    f = np.linspace(BAND[0], BAND[1], N_FREQ)
    out = inp["output"]
    rows = []
    t_single, ref = best_of(lambda: reference.frequency_response(f, powertrain_load=bench.LOAD, outputs=[out],
                                                                 modal=False), 3)
    single = N_FREQ / t_single
    rows.append(["one sweep, dense route (F = %d, outputs only; the reference)" % N_FREQ, "1", "%.4f" % t_single,
                 fmt(single), "1.00x"])
    t_eval, r = best_of(lambda: space.evaluate(x, f, powertrain_load=bench.LOAD, outputs=[out], keep=("outputs",)),
                        max(1, args.rounds - 1))
    rate = x.shape[0] * N_FREQ / t_eval
    rows.append(["space.evaluate through the complex modes' receptance, keep=(\"outputs\",)",
                 "{:,}".format(x.shape[0]),
                 "%.2f" % t_eval, fmt(rate), "%.1fx" % (rate / single)])
    for d in (0, x.shape[0] - 1):
        one = ptc.CoupledModel(model.powertrain, space.mounts(x[d]), model.chassis, route="dense").frequency_response(
            f, powertrain_load=bench.LOAD, outputs=[out], modal=False)
        checks.append(("full beta, evaluate vs the dense sweep of design %d" % d, rel(r.outputs[d], one.outputs)))
    return rows


def table(head, rows, right):
    print("| " + " | ".join(head) + " |")
    print("|" + "|".join("---:" if i in right else "---" for i in range(len(head))) + "|")
    for r in rows:
        print("| " + " | ".join(r) + " |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="D = 500 (sweep.run: 1 000), memory at 5 000 designs, 1 round")
    ap.add_argument("--designs", type=int, default=None, help="D for space.evaluate (default 10 000)")
    ap.add_argument("--run-designs", type=int, default=None, help="D for sweep.run (default 10 000)")
    ap.add_argument("--memory-designs", type=int, default=None, help="D for the memory case (default 100 000)")
    ap.add_argument("--memory-chunk", type=int, default=None,
                    help="the fixed chunk of the third memory case (default: the largest D / 160)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="LocalCluster sizes")
    ap.add_argument("--parts", type=int, nargs="+", default=[1, 2, 3, 4], choices=[1, 2, 3, 4],
                    help="which measurements to run (default: all four)")
    ap.add_argument("--full-designs", type=int, default=None, help="D of the full-beta case (default 2 000)")
    ap.add_argument("--rounds", type=int, default=None, help="rounds of the evaluate variants (default 3)")
    ap.add_argument("--repeat-single", type=int, default=20, help="repeats of the single sweep per round")
    ap.add_argument("--repeat-run", type=int, default=None, help="repeats of each sweep.run (default 2)")
    ap.add_argument("--loop", type=int, default=200, help="designs in the Python loop baseline")
    ap.add_argument("--memory-child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--chunk", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.memory_child is not None:
        memory_child(args.memory_child, args.chunk)
        return 0
    q = args.quick
    args.designs = args.designs or (500 if q else 10000)
    args.run_designs = args.run_designs or (1000 if q else 10000)
    args.memory_designs = args.memory_designs or (5000 if q else 100000)
    args.memory_chunk = args.memory_chunk or max(1, args.memory_designs // 160)
    args.rounds = args.rounds or (1 if q else 3)
    args.full_designs = args.full_designs or (200 if q else 2000)
    args.repeat_run = args.repeat_run or (1 if q else 2)
    args.loop = min(args.loop, args.designs)
    for line in bench.machine_header():
        print(line)
    try:
        import dask
        import distributed
        import xarray
        versions = "dask %s, distributed %s, xarray %s" % (dask.__version__, distributed.__version__,
                                                           xarray.__version__)
    except ImportError as err:
        raise SystemExit("designs.py needs dask.distributed and xarray: %s" % err) from None
    print("Model: N = %d chassis DOF, n = 105, 3 mounts, 9 stiffness variables %g-%g N/m (log), Latin hypercube "
          "(seed 0); F = %d frequencies %g-%g Hz, 1 output DOF; metric: RMS acceleration over %g-%g Hz; %s"
          % (bench.N_DOF, K_BOUNDS[0], K_BOUNDS[1], N_FREQ, BAND[0], BAND[1], BAND[0], BAND[1], versions))
    sys.stdout.flush()
    checks = []
    _, model, space, f, out, metric, x = build(max(args.designs, args.run_designs))
    x_eval, x_run = x[:args.designs], x[:args.run_designs]
    metric_eval = None
    if 1 in args.parts:
        rows1, _, _, metric_eval = part_evaluate(model, space, f, out, metric, x_eval, args, checks)
    if 2 in args.parts:
        if metric_eval is not None and args.run_designs == args.designs:
            ref_metric = metric_eval
        else:
            ref_metric = space.evaluate(x_run, f, powertrain_load=bench.LOAD, outputs=[out], keep=(),
                                        metrics=[metric]).metrics[:, 0]
        rows2, notes2 = part_sweep_run(space, f, out, metric, x_run, args, ref_metric, checks)
    if 3 in args.parts:
        rows3 = part_memory(args)
    if 4 in args.parts:
        rows4 = part_full_beta(args, checks)

    if 1 in args.parts:
        print()
        print("1. In process: space.evaluate of D = {:,} designs x F = {} against single sweeps (best of {} rounds; "
              "the single sweep best of {} per round)".format(args.designs, N_FREQ, args.rounds, args.repeat_single))
        print()
        table(["variant", "designs", "time (s)", "design-frequencies/s", "/ one sweep", "target"], rows1, (1, 2, 3, 4))
    if 2 in args.parts:
        print()
        print("2. sweep.run, D = {:,} designs x F = {}, keep=(), one band_level metric (best of {})"
              .format(args.run_designs, N_FREQ, args.repeat_run))
        print()
        table(["where", "workers x core threads", "chunk (designs/task)", "tasks", "start-up + first sweep (s)",
               "wall (s)", "attrs seconds", "designs/s", "/ in process", "compute per task (ms)",
               "overhead per task (ms)", "minor page faults per design", "target"], rows2,
              (2, 3, 4, 5, 6, 7, 8, 9, 10, 11))
        print()
        for s in notes2:
            print("- " + s)
        print("- overhead per task = (wall x workers - sum of the tasks' compute intervals in Dask's task stream) / "
              "tasks; in process the \"compute per task\" column is the wall time / chunks; minor page faults: "
              "getrusage of every worker process (of this process, in process) around the timed run, / D")
    if 3 in args.parts:
        print()
        print("3. Memory: sweep.run in process, keep=(), one metric, each case in a fresh process")
        print()
        table(["designs", "chunk (designs)", "chunks", "RSS after the model (MB)", "RSS before the sweep (MB)",
               "peak RSS (MB)", "peak - before (MB)", "chunk x F x 16 B (MB)", "peak - before / chunk x F x 16 B",
               "D x F x 16 B (MB)", "time (s)", "designs/s"], rows3, tuple(range(12)))
        print()
        print("- peak RSS = VmHWM during the measured sweep.run, its counter reset (/proc/self/clear_refs) just "
              "before; RSS before the sweep = after the model, the designs (D x 9 x 8 B) and a 32-design sweep.run "
              "(its imports, the core's threads and workspaces); D x F x 16 B is what keeping the outputs would take")
    if 4 in args.parts:
        print()
        print("4. Full beta: space.evaluate of D = {:,} designs x F = {} through the chassis receptance, against one "
              "dense sweep".format(args.full_designs, N_FREQ))
        print()
        table(["variant", "designs", "time (s)", "design-frequencies/s", "/ one dense sweep"], rows4, (1, 2, 3, 4))
    ok = True
    for label, diff in checks:
        flag = "" if diff <= 1e-10 else "  FAIL (> 1e-10)"
        ok = ok and diff <= 1e-10
        print("- max rel diff, %s: %.1e%s" % (label, diff, flag))
    if hasattr(os, "getloadavg"):
        print("- load average at end: %s" % " ".join("%.2f" % v for v in os.getloadavg()))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
