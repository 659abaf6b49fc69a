#!/usr/bin/env python3
"""How the exact sweep's cost grows with the number of modes n and of mounts.

    python benches/scaling.py                  # n in {105, 270, 1000, 2000} with 3 mounts; 3, 6, 12 mounts at n = 105
    python benches/scaling.py --quick

Same synthetic bus-scale model as benches/sweep.py (N = 64 146 DOF, random mass-normalised-like
shapes, ζ = 0.02, the paper's powertrain, k = 1e6 N/m and c = 15 000 N s/m per direction, 220 N m
about x, F = 2000 frequencies 0.5-60 Hz, one output DOF). Extra mounts (6, 12) are placed on a
ring around the powertrain's CG, each on its own chassis node. Each configuration runs in turn for
several rounds, best kept. The interface elimination costs O(n (3Nm)²) for H and O((6 + 3Nm)³)
for the small solve per frequency, so the cost is linear in n and grows faster than linearly in
the number of mounts; the table gives the measured growth against those two references.
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import sweep  # noqa: E402  (the model of benches/sweep.py)

import ptcoupling as ptc  # noqa: E402


def mount_ring(count):
    """The paper's three mounts, then more on a ring around the CG (m)."""
    base = list(sweep.MOUNT_POSITIONS)
    for i in range(count - 3):
        angle = 2 * np.pi * i / max(count - 3, 1)
        base.append(sweep.PT_CG + np.array([0.7 * np.cos(angle), 0.5 * np.sin(angle), -0.2 + 0.1 * (i % 2)]))
    return np.array(base[:count])


def build(n, n_mounts, n_freq):
    inp = sweep.build_inputs(n, n_freq)
    basis = ptc.ModalBasis(inp["phi"], inp["modal_hz"], damping=sweep.ZETA, nodes=sweep.NODE_IDS)
    nodes = [int(sweep.NODE_IDS[1234 + 731 * i]) for i in range(n_mounts)]
    mounts = [ptc.Mount(p, (sweep.MOUNT_K,) * 3, damping=(sweep.MOUNT_C,) * 3, node=nd)
              for p, nd in zip(mount_ring(n_mounts), nodes)]
    model = ptc.CoupledModel(ptc.Powertrain(sweep.PT_MASS, sweep.PT_CG, sweep.PT_INERTIA), mounts, basis)
    return model, inp


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[105, 270, 1000, 2000])
    ap.add_argument("--mounts", type=int, nargs="+", default=[3, 6, 12])
    ap.add_argument("--freqs", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    if args.quick:
        args.n, args.mounts, args.freqs, args.repeat, args.rounds = [105, 270], [3, 6], 400, 2, 1
    configs = [(n, 3) for n in args.n] + [(args.n[0], m) for m in args.mounts if m != 3]
    built = {c: build(c[0], c[1], args.freqs) for c in configs}

    def sweep_of(c):
        model, inp = built[c]
        return lambda: model.frequency_response(inp["freqs"], powertrain_load=sweep.LOAD, outputs=[inp["output"]])

    best, _ = sweep.best_of_rounds({c: sweep_of(c) for c in configs}, args.rounds, args.repeat)
    print(f"ptcoupling {ptc.__version__} (vector kernels: {ptc._native.simd_level()}), {os.cpu_count()} cores, "
          f"N = {sweep.N_DOF}, F = {args.freqs}, best of {args.repeat} x {args.rounds} rounds")
    print()
    print("| n | mounts | frequencies/s | µs per frequency (2 cores) | cost / (n = %d, 3 mounts) | "
          "reference growth |" % args.n[0])
    print("|---:|---:|---:|---:|---:|---:|")
    base = best[(args.n[0], 3)]
    for n, nm in configs:
        t = best[(n, nm)]
        if nm == 3:
            ref = f"n: {n / args.n[0]:.2f}x"
        else:
            ref = f"(3Nm)²: {(nm / 3) ** 2:.2f}x"
        print(f"| {n} | {nm} | {args.freqs / t:,.0f} | {1e6 * t / args.freqs:.2f} | {t / base:.2f}x | {ref} |")


if __name__ == "__main__":
    main()
