"""The city bus's accuracy budget and what it costs: modal extraction, direct FE solves.

For the shell-panel bus (the default) and the beam bus (``--beam``): the modes to 90 Hz with
residual vectors extracted afresh (no cache), the direct FE solution at ``--check`` frequencies
over 1-60 Hz, and the accuracy budget (``ptcoupling.accuracy.accuracy_budget``) of the full
basis, the full basis without its residual vectors, the modes to 60 Hz with and without, and
condensed bases of 105 and 150 modes below 60 Hz chosen by the global criterion (panel bus
only) and by participation. Baseline of the direct solve: one frequency factorised as before (SuperLU with threshold pivoting on the
diagonal in the same symmetric ordering), against `direct_response`'s solve, same run.

    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python benches/bus_accuracy.py [--beam] [--check 30]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import scipy.sparse.linalg as spla

import ptcoupling as ptc
from ptcoupling.accuracy import accuracy_budget
from ptcoupling.fe import direct_response


def cpu() -> str:
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--beam", action="store_true", help="the beam-only bus (city_bus(panels=False))")
    parser.add_argument("--check", type=int, default=30, help="direct FE frequencies over 1-60 Hz")
    args = parser.parse_args()
    print(f"CPU: {cpu()}, {os.cpu_count()} cores; simd_level {ptc._native.simd_level()}; numpy {np.__version__}")

    t = time.perf_counter()
    bus = ptc.examples.city_bus(cache=False, progress=False, panels=not args.beam)
    extraction = time.perf_counter() - t
    basis, frame = bus.basis, bus.frame
    eigen = ~basis.residual
    print(f"{'beam' if args.beam else 'panel'} bus: {frame!r}")
    print(f"modes below 60 Hz: {int((eigen & (basis.frequencies <= 60)).sum())}, below 90 Hz: {int(eigen.sum())}, "
          f"residual vectors: {basis.n_residual}; build + extraction {extraction:.1f} s "
          f"(build {bus.details['build_time']:.2f} s, modes {bus.details['modal_time']:.1f} s)")

    # The direct solve of one frequency: direct_response's factorisation against the threshold
    # pivoting it used before, on the same assembled system.
    k, m, c = frame.matrices()
    free = frame.free_dofs()
    k, m, c = (x[free][:, free].tocsc() for x in (k, m, c))
    w = 2 * np.pi * 30.0
    a = (k + 1j * w * c - w * w * m).tocsc()
    timings = {}
    for label, threshold in (("no pivoting (direct_response)", 0.0), ("threshold pivoting 0.01 (baseline)", 0.01)):
        t = time.perf_counter()
        lu = spla.splu(a, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=threshold, options=dict(SymmetricMode=True))
        timings[label] = time.perf_counter() - t
        print(f"  LU of the chassis system at 30 Hz, {label}: {timings[label]:.2f} s, nnz(L+U) {lu.L.nnz + lu.U.nnz}")
    base, ours = timings["threshold pivoting 0.01 (baseline)"], timings["no pivoting (direct_response)"]
    print(f"  ratio baseline / direct_response's: {base / ours:.1f}x")

    f_check = np.linspace(1.0, 60.0, args.check)
    t = time.perf_counter()
    ref = direct_response(frame, bus.powertrain, bus.mounts, f_check, powertrain_load=bus.powertrain_load,
                          outputs=bus.outputs, progress=False)
    print(f"direct FE solution at {f_check.size} frequencies: {time.perf_counter() - t:.1f} s")

    dofs = [(mt.node, comp) for mt in bus.mounts for comp in (1, 2, 3)] + list(bus.outputs)
    bases = [("full basis (modes to 90 Hz + residual vectors)", basis),
             ("full basis without residual vectors", basis.select(residual=False)),
             ("modes to 60 Hz + residual vectors", basis.select(band=(0.0, 60.0))),
             ("modes to 60 Hz", basis.select(band=(0.0, 60.0), residual=False)),
             ]
    for count in (105, 150):
        if basis.frame_energy is not None:        # the global criterion needs the panels
            bases.append((f"{count} global modes below 60 Hz + residual vectors",
                          basis.select(band=(0.0, 60.0), count=count, criterion="global")))
        bases.append((f"{count} modes below 60 Hz by participation + residual vectors",
                      basis.select(band=(0.0, 60.0), count=count, dofs=dofs)))
    models = {}

    def model(b):
        return models.setdefault(id(b), ptc.CoupledModel(bus.powertrain, bus.mounts, b))

    rows = accuracy_budget(
        bases, lambda b, f: model(b).frequency_response(f, bus.powertrain_load, outputs=bus.outputs).outputs,
        lambda b: model(b).spectral_radius(bus.frequencies), f_check, ref.outputs, ["driver seat"])
    print("| basis | modes + residual | median | 95th pct | max | 1/3-oct max dB | max ρ | ρ vs full (ρ > 0.5) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r.label} | {r.n_modes} + {r.n_residual} | {100 * r.median:.3g} % | {100 * r.p95:.3g} % | "
              f"{100 * r.max:.3g} % | {r.band_db:.2f} | {r.rho_max:.3g} | {100 * r.rho_deviation:.2g} % |")


if __name__ == "__main__":
    main()
