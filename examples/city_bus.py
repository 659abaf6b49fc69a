"""The paper's industrial case end to end: powertrain on a 64 146-DOF city-bus chassis.

Builds the bus chassis (cached modal basis after the first run), condenses its basis, and
compares at the driver's seat:
- the spectral radius rho(D), full basis vs condensed (the paper's Fig. 4);
- the exact coupled solution on the full basis, the second-order approximation on the
  condensed basis (Fig. 5) and the diagonal approximation (Fig. 6);
- the modal solutions against the physical direct solution of the whole FE model, at a few
  frequencies (the ground truth).

Run: python examples/city_bus.py [--quiet]
"""

import sys
import time

import numpy as np

import ptcoupling as ptc


def bands(freqs, mask):
    """'a-b Hz' intervals where mask is True."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    spans = [f"{freqs[a]:.1f}-{freqs[b - 1]:.1f}" for a, b in zip(edges[::2], edges[1::2])]
    return ", ".join(spans) + " Hz" if spans else "none"


def main(progress: bool) -> None:
    t0 = time.perf_counter()
    bus = ptc.examples.city_bus(progress=progress)
    basis = bus.basis
    print(f"chassis: {bus.frame}, {basis.n_modes} modes {basis.frequencies[0]:.2f}-{basis.frequencies[-1]:.1f} Hz "
          f"({'loaded from cache' if bus.details['cached'] else 'extracted'} in {time.perf_counter() - t0:.1f} s)")
    print(f"suspension modes: pitch {bus.details['pitch'][1]:.2f} Hz, bounce {bus.details['bounce'][1]:.2f} Hz")

    # Condensation as the paper's: of the modes below 60 Hz, the 105 "global" ones (those with
    # most of their kinetic energy in the body's frame rather than its panels).
    condensed = basis.select(band=(0.0, 60.0), count=105, criterion="global")
    print(f"condensed basis: {condensed.selection}")

    f = bus.frequencies
    torque = bus.powertrain_load
    full_model, cond_model = bus.model(), bus.model(condensed)
    t = time.perf_counter()
    exact = full_model.frequency_response(f, torque, outputs=bus.outputs)
    second_full = full_model.frequency_response(f, torque, outputs=bus.outputs, method="second_order")
    condensed_exact = cond_model.frequency_response(f, torque, outputs=bus.outputs)
    second = cond_model.frequency_response(f, torque, outputs=bus.outputs, method="second_order")
    diagonal = bus.model(condensed.with_diagonal_damping()).frequency_response(
        f, torque, outputs=bus.outputs, method="diagonal")
    rho_full, rho_cond = full_model.spectral_radius(f), cond_model.spectral_radius(f)
    print(f"modal sweeps ({f.size} frequencies x 5 + rho x 2): {time.perf_counter() - t:.2f} s")

    weak = rho_full < 1
    print(f"rho(D) full basis: max {rho_full.max():.2f}; weak coupling (rho < 1) at {bands(f, weak)}")
    print(f"rho(D) condensed vs full: max difference {np.abs(rho_cond - rho_full).max():.3f}")
    acc = exact.acceleration[:, 0]
    for name, r in (("second order, full basis", second_full), ("exact, condensed", condensed_exact),
                    ("second order, condensed", second), ("diagonal, condensed", diagonal)):
        err = np.abs(r.acceleration[:, 0] - acc) / np.abs(acc)
        print(f"driver-seat acceleration, {name} vs exact full: median error {np.median(err[weak]):.1%} "
              f"where rho < 1, {np.median(err[~weak]):.1%} where rho >= 1")

    # The whole FE model in physical coordinates, at 12 frequencies (a sparse factorisation each).
    f_check = np.linspace(f[0], f[-1], 12)
    t = time.perf_counter()
    direct = bus.direct_response(f_check, progress=progress)
    check = full_model.frequency_response(f_check, torque, outputs=bus.outputs)
    err = np.abs(check.outputs[:, 0] - direct.outputs[:, 0]) / np.abs(direct.outputs[:, 0])
    print(f"exact modal ({basis.n_modes} modes) vs direct FE solution at {f_check.size} frequencies "
          f"({time.perf_counter() - t:.1f} s): median {np.median(err):.1%}, max {err.max():.1%} (modal truncation)")
    peak = np.argmax(np.abs(acc))
    print(f"peak driver-seat vertical acceleration {np.abs(acc[peak]):.3g} m/s^2 at {f[peak]:.1f} Hz; "
          f"peak mount force {np.abs(exact.mount_forces).max():.0f} N")
    print(f"total {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main(progress="--quiet" not in sys.argv[1:])
