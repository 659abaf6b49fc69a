#!/usr/bin/env python3
"""The gradient of a band objective with respect to every mount rate, against one forward sweep.

    python benches/design.py            # F = 2000, n = 105
    python benches/design.py --quick

Same synthetic bus-scale model as benches/sweep.py (N = 64 146 DOF, n = 105, ζ = 0.02, the
paper's powertrain on three mounts, one output DOF). The variables are every rate of the three
mounts: stiffness and damping along u, v, w and the loss factor (one per mount in the mount
model), 21 in all. The objective is the RMS acceleration at the output over 5-40 Hz; its
exact gradient is one forward sweep and one adjoint pass in the core. Baselines in the same run:
the forward sweep alone (``frequency_response``, outputs only), and the gradient by central
differences (2P + 1 sweeps). Also: ``space.model(x)`` plus a sweep against the sweep alone, for
a design that changes rates (the core reused) and one that moves a mount (its geometry
rebuilt), and ``space.sensitivity`` (every derivative array). Best of several rounds.
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import sweep  # noqa: E402  (the model of benches/sweep.py)

import ptcoupling as ptc  # noqa: E402
from ptcoupling import objectives as ob  # noqa: E402


def best_of(fn, repeat):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="F = 500, 1 round")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    n_freq = 500 if args.quick else 2000
    rounds = 1 if args.quick else args.rounds
    header = sweep.machine_header()
    print("\n".join(header) if isinstance(header, (list, tuple)) else header)
    inp = sweep.build_inputs(105, 2)
    model = sweep.setup_ptc(inp)
    out = [inp["output"]]
    space = ptc.DesignSpace(model)
    for i in range(3):
        for axis in "uvw":
            space.add("stiffness", i, axis=axis, bounds=(1e4, 1e8), scale="log")
            space.add("damping", i, axis=axis, bounds=(1.0, 1e6), scale="log")
        space.add("loss_factor", i, bounds=(0.0, 1.0))
    moving = ptc.DesignSpace(model)
    moving.add("position", 0, axis="x", bounds=(-0.05, 0.05))
    x = space.x0.copy()
    x[0] *= 1.1
    freqs = np.linspace(5.0, 40.0, n_freq)
    objective = ob.band_level(out[0], (5.0, 40.0), frequencies=freqs, powertrain_load=sweep.LOAD)

    def central():
        h = 1e-6 * space.unit_jacobian(x)
        for p in range(space.size):
            e = np.zeros(space.size)
            e[p] = h[p]
            objective(space, np.clip(x + e, *space.bounds.T))
            objective(space, np.clip(x - e, *space.bounds.T))
        return objective(space, x)

    sweep_alone = "forward sweep (frequency_response, outputs only)"
    calls = {
        sweep_alone: lambda: model.frequency_response(freqs, sweep.LOAD, outputs=out, modal=False),
        f"objective value and exact gradient ({space.size} variables)": lambda: objective.evaluate(space, x),
        f"gradient by central differences ({2 * space.size + 1} sweeps)": central,
        "space.sensitivity (every derivative array)":
            lambda: space.sensitivity(x, freqs, powertrain_load=sweep.LOAD, outputs=out),
        "space.model(x) + sweep, rates changed":
            lambda: (space._cache_clear(), space.model(x).frequency_response(freqs, sweep.LOAD, outputs=out, modal=False)),
        "space.model(x) + sweep, a mount moved":
            lambda: (moving._cache_clear(), moving.model([0.01]).frequency_response(freqs, sweep.LOAD, outputs=out,
                                                                                     modal=False)),
    }
    best = {k: float("inf") for k in calls}
    for _ in range(rounds):
        for k, fn in calls.items():
            best[k] = min(best[k], best_of(fn, 1 if "central" in k else args.repeat))
    # The exact gradient against central differences (the check the ratio rests on).
    _, grad = objective.evaluate(space, x)
    fd = np.zeros(space.size)
    for p in range(space.size):
        h = 1e-6 * max(abs(x[p]), 1e-3)
        xp, xm = x.copy(), x.copy()
        xp[p] += h
        xm[p] = max(x[p] - h, 0.0)
        fd[p] = (objective(space, xp) - objective(space, xm)) / (xp[p] - xm[p])
    diff = float(np.abs(grad - fd).max() / np.abs(fd).max())
    ref = best[sweep_alone]
    print()
    print(f"F = {n_freq} frequencies (5-40 Hz), n = 105, N = {sweep.N_DOF}, 3 mounts, best of {args.repeat} x {rounds}")
    print()
    print("| variant | time (ms) | / forward sweep |")
    print("|---|---:|---:|")
    for k, t in best.items():
        print(f"| {k} | {t * 1e3:.2f} | {t / ref:.2f}x |")
    print()
    print(f"- max rel diff exact gradient vs central differences: {diff:.1e}")
    if hasattr(os, "getloadavg"):
        print("- load average at end: %s" % " ".join("%.2f" % x for x in os.getloadavg()))
    return 0 if diff <= 1e-5 else 1


if __name__ == "__main__":
    sys.exit(main())
