#!/usr/bin/env python3
"""Full-β benchmark: the dense (6 + n) factorisation of eq. 25 per frequency,
ptcoupling against numpy's batched np.linalg.solve on the same systems, in one run.

    python benches/dense.py                       # n in {105, 270, 1000}
    python benches/dense.py --n 105 --freqs 400
    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python benches/dense.py

Model: the synthetic bus-scale model of benches/sweep.py with a full modal damping matrix
β = diag(s) C diag(s), s_k = sqrt(2 ζ ω_k), C a random correlation matrix (non-proportional
damping), so ptcoupling takes its dense path. F frequencies 0.5-60 Hz, evenly spaced; at large n
both variants solve the same evenly spaced subset (--freqs, default 2000 / 400 / 24 for n = 105 /
270 / 1000) and report frequencies per second.

Variants: ptcoupling CoupledModel(..., route="dense").frequency_response(method="exact") (a full β
otherwise takes the complex modes: benches/complex_modes.py); numpy: the (6+n) systems
built in chunks and solved by batched np.linalg.solve (benches/sweep.py's dense variant, with the
full β), 2 Python threads, BLAS limited to 1 thread. Rounds of both in turn, best kept.
Agreement: max over frequencies of ||q_numpy − q_ptc|| / ||q_ptc|| (round-off: <= 1e-10).
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import sweep  # noqa: E402


def full_beta(inp, seed=7):
    rng = np.random.default_rng(seed)
    wk = 2 * np.pi * inp["modal_hz"]
    n = wk.size
    s = np.sqrt(2 * sweep.ZETA * wk)
    g = rng.standard_normal((n, max(1, n // 2)))
    c = g @ g.T
    d = np.sqrt(np.diag(c))
    c = c / np.outer(d, d)
    beta = np.outer(s, s) * c
    return 0.5 * (beta + beta.T)


def setup_ptc_full(inp, beta, route="dense"):
    """The model with the full β; ``route="dense"`` (this bench's subject) unless asked otherwise."""
    import ptcoupling as ptc
    basis = ptc.ModalBasis(inp["phi"], inp["modal_hz"], damping_matrix=beta, nodes=sweep.NODE_IDS)
    mounts = [ptc.Mount(p, (sweep.MOUNT_K,) * 3, damping=(sweep.MOUNT_C,) * 3, node=nd)
              for p, nd in zip(sweep.MOUNT_POSITIONS, inp["mount_nodes"])]
    return ptc.CoupledModel(ptc.Powertrain(sweep.PT_MASS, sweep.PT_CG, sweep.PT_INERTIA), mounts, basis,
                            route=route)


def memory_results(n, nf):
    """The peak memory of the full-β sweep at n and nf frequencies (in a --memory-child process)."""
    inp = sweep.build_inputs(n, nf)
    beta = full_beta(inp)
    model = setup_ptc_full(inp, beta)

    def ptc_response():
        return model.frequency_response(inp["freqs"], powertrain_load=sweep.LOAD, outputs=[inp["output"]])
    return [sweep.memory_bound("n = %d, ptcoupling dense" % n, ptc_response,
                                [inp["phi"], inp["modal_hz"], beta, inp["freqs"]], nf)]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[105, 270, 1000])
    ap.add_argument("--freqs", type=int, default=None, help="frequencies solved (default by n, see above)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--memory-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.memory_child:
        sweep.limit_blas_threads()
        sweep.print_memory_results(memory_results(args.n[0], args.freqs))
        return 0
    threads = args.threads or sweep.usable_cores()
    blas = sweep.limit_blas_threads()
    for line in sweep.machine_header():
        print(line)
    print("Full β, dense (6+n) LU per frequency; best of %d repeats x %d rounds; numpy: %d Python threads, %s"
          % (args.repeat, args.rounds, threads, blas))
    pool = sweep.ChunkPool(threads)
    rows, checks, mem = [], [], []
    for n in args.n:
        nf = args.freqs or (2000 if n <= 150 else 400 if n <= 400 else 24)
        inp = sweep.build_inputs(n, nf)
        beta = full_beta(inp)
        mm = sweep.model_matrices(inp)
        dm = sweep.setup_dense(mm)
        dm["g1"] = mm["phi_a"].T @ mm["kcc1"] @ mm["phi_a"] + beta
        model = setup_ptc_full(inp, beta)
        freqs = inp["freqs"]
        chunk = sweep.default_dense_chunk(n, nf, threads)

        def ptc_run():
            return model.frequency_response(freqs, powertrain_load=sweep.LOAD, outputs=[inp["output"]]).modal

        mem.extend(sweep.memory_in_fresh_process(__file__, ["--n", str(n), "--freqs", str(nf)]))
        fns = {"ptc": ptc_run, "numpy": lambda: sweep.run_dense(mm, dm, freqs, chunk, pool)[1]}
        best, result = sweep.best_of_rounds(fns, args.rounds, args.repeat)
        diff = sweep.rel_diff(result["numpy"], result["ptc"])
        ratio = best["numpy"] / best["ptc"]
        checks.append((n, ratio, diff))
        rows.append([str(n), str(nf), sweep.fmt_rate(nf / best["ptc"]), sweep.fmt_rate(nf / best["numpy"]),
                     "%.2fx" % ratio, "%.1e" % diff])
    print()
    print("| n | frequencies solved | ptcoupling dense (freq/s) | numpy batched solve (freq/s) | ptcoupling / numpy "
          "| max rel diff (modal) |")
    print("|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    print()
    sweep.print_memory(mem)
    ok = True
    for n, ratio, diff in checks:
        if diff > 1e-10:
            ok = False
            print("- FAIL n = %d: max rel diff %.1e > 1e-10" % (n, diff))
        print("- n = %d: ptcoupling's full-β sweep / numpy's batched solve: %.2fx" % (n, ratio))
    if hasattr(os, "getloadavg"):
        print("- load average at end: %s" % " ".join("%.2f" % x for x in os.getloadavg()))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
