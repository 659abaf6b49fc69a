#!/usr/bin/env python3
"""Full-β benchmark: the chassis's complex modes against the dense (6 + n) route, in one run.

    python benches/complex_modes.py                 # n in {105, 270, 1000}, F = 2000
    python benches/complex_modes.py --n 105 --freqs 2000
    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python benches/complex_modes.py

Model: benches/dense.py's (the synthetic bus-scale model of benches/sweep.py, N = 64 146, three
mounts, a full β = diag(s) C diag(s) with a random correlation matrix C). F frequencies 0.5-60 Hz.

Variants, each on the same model and frequencies:
- "complex modes": ``CoupledModel(...)`` (route "auto" takes the complex modes for a full β), the
  eigen-solution done once beforehand (timed on its own as "eigen-solution"), with the modal array
  and with ``modal=False`` (outputs only);
- "dense": ``route="dense"``, the (6 + n) factorisation per frequency, on an evenly spaced subset
  of the frequencies at large n (``--dense-freqs``, default all at n <= 300, else 48), reported
  per frequency;
- "diagonal": the same model with β replaced by its diagonal (the interface elimination), the
  reference of the outputs-only target;
- "complex GEMM": numpy's complex matrix product of the shapes of the recovery of q, (n × 2n) by
  (2n × F), for the throughput of that step (one BLAS thread per core, as the route's threads).
Agreement: max over the dense subset of ||q_complex − q_dense|| / ||q_dense||.

``--bus``: the beam city bus (``city_bus(panels=False)``, small enough for the dense route; its
full β: the suspension's dampers), the exact sweeps on the full basis and on the 50-mode
condensed one (the modes of highest participation at the mounts and the driver's seat) over its
frequency grid, and the
run-up's 181 × 24 order points, ρ(D) over the grid and the derivative arrays of the nine mount
rates (``space.sensitivity``, 500 frequencies), each by the dense route and through the complex
modes (for the last two rows the difference is the largest entry's, relative to the largest).
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import dense  # noqa: E402
import sweep  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[105, 270, 1000])
    ap.add_argument("--freqs", type=int, default=2000)
    ap.add_argument("--dense-freqs", type=int, default=None)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--bus", action="store_true", help="the bus demo's sweeps instead")
    args = ap.parse_args(argv)
    import ptcoupling as ptc
    if args.bus:
        return bus(args)
    blas = sweep.limit_blas_threads()
    for line in sweep.machine_header():
        print(line)
    print("Full β through the chassis's complex modes vs the dense route; F = %d; best of %d repeats x %d "
          "rounds; %s" % (args.freqs, args.repeat, args.rounds, blas))
    rows, checks = [], []
    for n in args.n:
        inp = sweep.build_inputs(n, args.freqs)
        beta = dense.full_beta(inp)
        model = dense.setup_ptc_full(inp, beta, route="auto")
        t0 = time.perf_counter()
        route = model.route
        eigen = time.perf_counter() - t0
        if route != "complex_modes":
            print("- n = %d: route %s (%s)" % (n, route, model.route_reason))
            return 1
        dense_model = ptc.CoupledModel(model.powertrain, model.mounts, model.chassis, route="dense")
        diagonal_basis = ptc.ModalBasis(inp["phi"], inp["modal_hz"], damping_matrix=np.diag(np.diag(beta)),
                                        nodes=sweep.NODE_IDS)
        diagonal = ptc.CoupledModel(model.powertrain, model.mounts, diagonal_basis)
        freqs = inp["freqs"]
        nd = args.dense_freqs or (freqs.size if n <= 300 else 48)
        subset = np.unique(np.linspace(0, freqs.size - 1, nd).round().astype(int))
        out = [inp["output"]]

        def run(m, f, modal=True):
            return lambda: m.frequency_response(f, powertrain_load=sweep.LOAD, outputs=out, modal=modal)

        rng = np.random.default_rng(0)
        shapes = rng.standard_normal((n, 2 * n)) + 1j * rng.standard_normal((n, 2 * n))
        coefficients = rng.standard_normal((2 * n, freqs.size)) + 1j * rng.standard_normal((2 * n, freqs.size))
        fns = {"complex": run(model, freqs), "complex_outputs": run(model, freqs, False),
               "dense": run(dense_model, freqs[subset]), "diagonal_outputs": run(diagonal, freqs, False),
               "gemm": lambda: shapes @ coefficients}
        best, result = sweep.best_of_rounds(fns, args.rounds, args.repeat)
        reference = dense_model.frequency_response(freqs[subset], powertrain_load=sweep.LOAD, outputs=out)
        diff = sweep.rel_diff(result["complex"].modal[subset], reference.modal)
        rate = {k: (subset.size if k == "dense" else freqs.size) / v for k, v in best.items() if k != "gemm"}
        amortised = freqs.size / (best["complex"] + eigen)
        # The recovery of q is a real (n × 2n) by (2n × 2F) product: half a complex GEMM's flops.
        gemm_rate = freqs.size / best["gemm"]
        checks.append((n, rate["complex"] / rate["dense"], rate["complex_outputs"] / rate["dense"],
                       rate["complex_outputs"] / rate["diagonal_outputs"], diff))
        rows.append([str(n), "%.3f s" % eigen, sweep.fmt_rate(rate["dense"]), sweep.fmt_rate(rate["complex"]),
                     sweep.fmt_rate(amortised), "%.0fx" % (rate["complex"] / rate["dense"]),
                     sweep.fmt_rate(rate["complex_outputs"]), "%.0fx" % (rate["complex_outputs"] / rate["dense"]),
                     sweep.fmt_rate(rate["diagonal_outputs"]),
                     "%.2f" % (rate["complex_outputs"] / rate["diagonal_outputs"]),
                     sweep.fmt_rate(gemm_rate), "%.1e" % diff])
    print()
    print("| n | eigen-solution (once) | dense (f/s) | complex modes, modal (f/s) | same, eigen-solution amortised "
          "over F | / dense | complex modes, outputs only (f/s) | / dense | diagonal β, outputs only (f/s) "
          "| complex / diagonal | complex GEMM n×2n·2n×F (columns/s) | max rel diff (modal) |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    print()
    ok = True
    for n, modal_ratio, outputs_ratio, vs_diagonal, diff in checks:
        if diff > 1e-10:
            ok = False
            print("- FAIL n = %d: max rel diff %.1e > 1e-10" % (n, diff))
        print("- n = %d: complex modes / dense: %.0fx with the modal array, %.0fx outputs only; outputs only "
              "%.2f of the diagonal-β sweep" % (n, modal_ratio, outputs_ratio, vs_diagonal))
    if hasattr(os, "getloadavg"):
        print("- load average at end: %s" % " ".join("%.2f" % x for x in os.getloadavg()))
    return 0 if ok else 1


def bus(args):
    import ptcoupling as ptc
    for line in sweep.machine_header():
        print(line)
    ex = ptc.examples.city_bus(panels=False)
    full = ex.basis
    dofs = [(m.node, c) for m in ex.mounts for c in (1, 2, 3)] + list(ex.outputs)
    condensed = full.select(dofs=dofs, count=50)
    rpm = np.linspace(600.0, 2400.0, 181)
    orders = np.arange(0.5, 12.01, 0.5)
    run_up_f = (rpm[:, None] / 60.0 * orders[None, :]).ravel()
    print("Beam bus sweeps (n = %d full, %d condensed, full β), best of %d repeats x %d rounds"
          % (full.n_modes, condensed.n_modes, args.repeat, args.rounds))
    rows = []
    for name, basis, f in [("study, full basis", full, ex.frequencies), ("study, condensed", condensed, ex.frequencies),
                           ("run-up order points, full basis", full, run_up_f)]:
        fast = ptc.CoupledModel(ex.powertrain, ex.mounts, basis)
        t0 = time.perf_counter()
        route = fast.route
        eigen = time.perf_counter() - t0
        slow = ptc.CoupledModel(ex.powertrain, ex.mounts, basis, route="dense")

        def run(m):
            return lambda: m.frequency_response(f, powertrain_load=ex.powertrain_load, outputs=ex.outputs)
        best, result = sweep.best_of_rounds({"dense": run(slow), "complex": run(fast)}, args.rounds, args.repeat)
        diff = sweep.rel_diff(result["complex"].outputs, result["dense"].outputs)
        rows.append([name, str(f.size), route, "%.3f" % eigen, "%.3f" % best["dense"], "%.3f" % best["complex"],
                     "%.1fx" % (best["dense"] / best["complex"]), "%.1e" % diff])
    # ρ(D) over the study's grid, and the derivative arrays of the nine mount rates (5-40 Hz).
    fast = ptc.CoupledModel(ex.powertrain, ex.mounts, full)
    slow = ptc.CoupledModel(ex.powertrain, ex.mounts, full, route="dense")
    assert fast.route == "complex_modes", fast.route_reason
    spaces = []
    for m in (slow, fast):
        space = ptc.DesignSpace(m)
        for i in range(len(ex.mounts)):
            for axis in "uvw":
                space.add("stiffness", i, axis=axis, bounds=(3e5, 3e6), scale="log")
        spaces.append(space)
    f_design = np.linspace(5.0, 40.0, 500)
    for name, fns, n_f in [
            ("spectral_radius, full basis", {"dense": lambda: slow.spectral_radius(ex.frequencies),
                                             "complex": lambda: fast.spectral_radius(ex.frequencies)},
             ex.frequencies.size),
            ("space.sensitivity, 9 rates, full basis",
             {"dense": lambda: spaces[0].sensitivity(spaces[0].x0, f_design, powertrain_load=ex.powertrain_load,
                                                     outputs=ex.outputs).outputs,
              "complex": lambda: spaces[1].sensitivity(spaces[1].x0, f_design, powertrain_load=ex.powertrain_load,
                                                       outputs=ex.outputs).outputs}, f_design.size)]:
        best, result = sweep.best_of_rounds(fns, args.rounds, args.repeat)
        a, b = np.asarray(result["complex"]), np.asarray(result["dense"])
        diff = float(np.abs(a - b).max() / np.abs(b).max())
        rows.append([name, str(n_f), "complex_modes", "-", "%.3f" % best["dense"], "%.3f" % best["complex"],
                     "%.1fx" % (best["dense"] / best["complex"]), "%.1e" % diff])
    print()
    print("| sweep | frequencies | route | eigen-solution (s) | dense (s) | complex modes (s) | dense / complex "
          "| max rel diff (outputs) |")
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
