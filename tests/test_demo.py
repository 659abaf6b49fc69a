"""`ptcoupling demo -o out/` (the README's main job): the city bus end to end.

Runs the command as a user would, then checks its files against independent computations:
ρ(D) against the eigenvalues of the dense coupling matrix D, the exact outputs against the
dense solve of eq. 25 (tests/reference.py style: numpy on the paper's blocks), the CSV against
the npz, and the report rendered by headless chromium with every figure.
"""

import csv
import os
import subprocess
import sys

import numpy as np
import pytest

import ptcoupling as ptc
from test_report import rendered_count

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def demo(tmp_path_factory, city_bus_cache):
    out = tmp_path_factory.mktemp("demo") / "out"
    env = {**os.environ, "PTCOUPLING_CACHE": str(city_bus_cache[2])}
    run = subprocess.run([sys.executable, "-m", "ptcoupling", "demo", "-o", str(out), "--quiet"],
                         capture_output=True, text=True, timeout=1800, env=env)
    assert run.returncode == 0, run.stderr[-3000:]
    return out, run.stdout


@pytest.fixture(scope="module")
def bus(city_bus_cache):
    """The example the demo ran on: loaded from the cache folder the demo read (a basis built
    again elsewhere would differ from it at round-off, which resonances amplify)."""
    return city_bus_cache[1]


def test_demo_writes_every_file(demo):
    out, stdout = demo
    for name in ("results.npz", "outputs.csv", "spectral_radius.csv", "mount_forces.csv", "report.html",
                 "fig4_spectral_radius.png", "fig5_response.png", "fig6_diagonal.png", "mount_forces.png",
                 "powertrain.png", "responses/exact_full_basis.npz", "responses/second_order_condensed.npz",
                 "responses/diagonal_condensed.npz"):
        assert (out / name).is_file(), name
    assert "64146 DOF" in stdout and "vs direct FE solution" in stdout


def test_demo_results_against_the_dense_coupling_matrix(demo, bus):
    out, _ = demo
    model = bus.model()
    with np.load(out / "results.npz", allow_pickle=False) as data:
        f = data["frequencies_hz"]
        rho = data["spectral_radius_full"]
        exact = data["exact_full_basis_outputs"]
    np.testing.assert_array_equal(f, bus.frequencies)
    row = bus.basis.row(*bus.outputs[0])
    phi_out = bus.basis.shapes[row]
    for i in (0, 150, 400, 590):
        cm = model.coupling_matrix(f[i])
        assert abs(rho[i] - np.abs(np.linalg.eigvals(cm.D)).max()) <= 1e-9 * rho[i]
        # The exact solution by a dense solve of (I - D) x = x0, x0 = [Z^p F; 0] (eqs. 29-31).
        n = cm.Zc.shape[0]
        x0 = np.concatenate([cm.Zp @ bus.powertrain_load, np.zeros(n)])
        q = np.linalg.solve(np.eye(6 + n) - cm.D, x0)[6:]
        want = phi_out @ q
        assert abs(exact[i, 0] - want) <= 1e-8 * abs(want)


def test_demo_csv_matches_the_npz(demo):
    out, _ = demo
    with open(out / "outputs.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], np.array(rows[1:], dtype=float)
    with np.load(out / "results.npz", allow_pickle=False) as data:
        exact = data["exact_full_basis_outputs"][:, 0]
        f = data["frequencies_hz"]
    col = header.index("driver seat, vertical | exact (full basis) | |acceleration| (m/s²)")
    np.testing.assert_allclose(body[:, 0], f, rtol=1e-8)
    np.testing.assert_allclose(body[:, col], (2 * np.pi * f) ** 2 * np.abs(exact), rtol=1e-8)


def test_demo_report_renders_every_figure(demo, tmp_path):
    out, _ = demo
    rendered, total = rendered_count(tmp_path, out / "report.html")
    html = (out / "report.html").read_text(encoding="utf-8")
    # The method figures (5), the mount system's (3), the run-up's (3), the optimisation's (1) and
    # the tolerance study's (2).
    assert total == html.count('<figure id="figure-') == 14 and rendered == total


def test_demo_mount_system_against_a_dense_grounded_solution(demo, bus):
    from test_mounting import grounded_k, mass_matrix
    import scipy.linalg as sla
    out, stdout = demo
    lam = sla.eigh(grounded_k(bus.powertrain, bus.mounts), mass_matrix(bus.powertrain), eigvals_only=True)
    with open(out / "rigid_body_modes.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    np.testing.assert_allclose([float(r["frequency_hz"]) for r in rows], np.sqrt(lam) / (2 * np.pi), rtol=1e-8)
    for r in rows:
        ked = [float(r[k]) for k in r if k.startswith("ked_")]
        assert abs(sum(ked) - 100.0) < 1e-3 and abs(max(ked) - float(r["decoupling_percent"])) < 1e-3
    assert "mount system: grounded rigid-body modes" in stdout and "torque roll axis" in stdout
    html = (out / "report.html").read_text(encoding="utf-8")
    assert '<section id="mount-system"><h2>Mount system</h2>' in html
    for name in ("mount_energy.png", "mount_frequencies.png", "mount_layout.png"):
        assert (out / name).is_file(), name


def test_demo_run_up_keeps_the_inline_six_orders_and_matches_a_sweep(demo, bus):
    out, stdout = demo
    run = ptc.RunUp.load(out / "run_up.npz")
    # An evenly firing in-line six excites only orders that are multiples of 3 at the seat
    # (its inertia forces and moments of orders 1 and 2 cancel, its gas torque keeps 3, 6, ...).
    level = np.abs(run.outputs[..., 0])
    triple = np.isclose(np.mod(run.orders, 3.0), 0.0)
    assert level[:, ~triple].max() <= 1e-9 * level[:, triple].max()
    # The run-up's outputs are the sweep of its loads at its frequencies.
    f = run.frequencies.reshape(-1)
    sweep = bus.model().frequency_response(f, powertrain_load=run.loads.reshape(-1, 6), outputs=bus.outputs)
    # The run-up takes the outputs-only route, the sweep the one with the modal array: the bus's
    # full β makes both a dense solve, whose conditioning near a resonance leaves ~1e-10 between
    # them. Orders the engine does not excite sit at round-off of the others: judged against the
    # largest.
    np.testing.assert_allclose(run.outputs.reshape(-1, 1), sweep.outputs, rtol=1e-9,
                               atol=1e-12 * np.abs(sweep.outputs).max())
    assert "run-up: 181 speeds 600-2400 rpm, 24 orders" in stdout
    with open(out / "order_cuts.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    np.testing.assert_allclose([float(r[0]) for r in rows[1:]], run.rpm)


def test_demo_mount_optimisation_meets_its_constraints_on_the_optimised_mounts(demo, bus):
    """The bus's optimised case: its mounts, read back, lower the seat level the report says and
    hold the constraints, checked by the mount-system functions and a sweep of their own."""
    from ptcoupling.case import read_case
    out, stdout = demo
    assert "mount optimisation (SLSQP, success)" in stdout
    optimised = read_case(out / "optimized_case.toml")
    modes = ptc.mounting.grounded_modes(bus.powertrain, optimised.mounts)
    roll = int(np.argmax(modes.energy[3]))
    bounce = int(np.argmax(modes.energy[2]))
    assert modes.energy[3, roll] >= 80 - 1e-4 and modes.energy[2, bounce] >= 80 - 1e-4
    assert 12.0 - 1e-4 <= modes.frequencies[roll] <= 16.0 + 1e-4 and modes.frequencies[0] >= 5.0 - 1e-4
    static = ptc.mounting.static_deflection(bus.powertrain, optimised.mounts, torque=220.0, crank_axis=[1, 0, 0])
    assert np.abs(static.mount_deflections).max() <= 0.01 + 1e-8
    f = bus.frequencies[(bus.frequencies >= 5.0) & (bus.frequencies <= 40.0)]

    def seat_rms(mounts):
        r = ptc.CoupledModel(bus.powertrain, mounts, bus.basis).frequency_response(
            f, powertrain_load=bus.powertrain_load, outputs=bus.outputs)
        return float(np.sqrt(np.mean(np.abs((2 * np.pi * f) ** 2 * r.outputs[:, 0]) ** 2)))
    summary = (out / "design.txt").read_text()
    before, after = (float(v) for v in summary.splitlines()[1].split(":")[-1].split("->"))
    assert seat_rms(optimised.mounts) == pytest.approx(after, rel=1e-5)
    assert after < before
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "<h2>Mount optimisation</h2>" in html


def test_demo_tolerance_study_against_designs_solved_one_by_one(demo, bus):
    """The bus's tolerance study: the nine rates scatter as a normal distribution of 5 % standard
    deviation about the case's mounts (±15 % at three), and the metric of the designs in
    tolerance_designs.csv equals the seat level of those mounts, each solved on its own."""
    from ptcoupling.case import read_case
    from ptcoupling.design_case import design_space
    out, stdout = demo
    assert "tolerance study (2000 designs, in process" in stdout
    with open(out / "tolerance_designs.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert len(rows) == 2001 and len(rows[0]) == 13      # design, 9 rates, 3 metrics
    table = np.array([[float(v) for v in r[1:10]] for r in rows[1:]])
    metric = np.array([float(r[10]) for r in rows[1:]])
    case = read_case(str(ptc.__path__[0]) + "/cases/city_bus.toml")
    space, _ = design_space(case.design, bus.model())
    nominal = space.x0
    ratio = table / nominal
    np.testing.assert_allclose(ratio.mean(axis=0), 1.0, atol=2e-3)
    np.testing.assert_allclose(ratio.std(axis=0), 0.05, rtol=0.03)
    f = bus.frequencies[(bus.frequencies >= 5.0) & (bus.frequencies <= 40.0)]
    for d in (0, 777, 1999):
        r = space.model(table[d]).frequency_response(f, powertrain_load=bus.powertrain_load, outputs=bus.outputs)
        seat = float(np.sqrt(np.mean(np.abs((2 * np.pi * f) ** 2 * r.outputs[:, 0]) ** 2)))
        assert metric[d] == pytest.approx(seat, rel=1e-10)
        modes = ptc.mounting.grounded_modes(bus.powertrain, space.mounts(table[d]))
        roll = int(np.argmax(modes.energy[3]))
        assert float(rows[1 + d][12]) == pytest.approx(modes.frequencies[roll], rel=1e-10)
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "<h2>Tolerance study</h2>" in html
    for name in ("tolerance_envelope.png", "tolerance_ranking.png"):
        assert (out / name).is_file(), name
