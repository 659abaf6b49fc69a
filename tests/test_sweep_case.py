"""A case file's tolerance study: the [sweep] section, `ptcoupling sweep` in process and on a
local Dask cluster, its store, its resume and the design table it writes."""

import csv
import subprocess
import sys
from importlib import resources

import numpy as np
import pytest

import ptcoupling as ptc
from ptcoupling import objectives as ob
from ptcoupling.case import CaseError, read_case

BASE = resources.files("ptcoupling").joinpath("cases/beam_validation.toml").read_text()
DESIGN = """
[design]
[[design.variables]]
kind = "stiffness"
mounts = ["mount 1", "mount 2"]
axis = "w"
bounds = [1e5, 1e6]
scale = "log"

[[design.variables]]
kind = "damping"
mounts = [2, 3]
bounds = [20.0, 400.0]
scale = "log"

[objective]
kind = "band_level"
band = [5.0, 60.0]
"""
SWEEP = """
[sweep]
samples = 48
seed = 3
tolerance = [20.0, 10.0]
chunk = 8

[[sweep.metrics]]
kind = "static_deflection"
axis = "w"
"""


def _case_file(tmp_path, extra=DESIGN + SWEEP):
    path = tmp_path / "case.toml"
    path.write_text(BASE.replace("direct_check = 6", "direct_check = 0") + extra)
    return path


def _run(*args):
    return subprocess.run([sys.executable, "-m", "ptcoupling", *map(str, args)], capture_output=True, text=True,
                          timeout=900)


def test_sweep_command_on_workers_writes_the_store_the_table_and_the_report_and_resumes(tmp_path):
    pytest.importorskip("dask.distributed")
    xr = pytest.importorskip("xarray")
    path = _case_file(tmp_path)
    out = tmp_path / "out"
    done = _run("sweep", path, "-o", out, "--workers", "2", "--quiet")
    assert done.returncode == 0, done.stderr
    assert "tolerance study (48 designs, dask, 6 of 6 chunks" in done.stdout
    for name in ("tolerance_designs.csv", "tolerance_envelope.png", "tolerance_ranking.png", "report.html"):
        assert (out / name).is_file(), name
    assert "Tolerance study" in (out / "report.html").read_text()
    store = xr.open_zarr(out / "sweep.zarr")
    with open(out / "tolerance_designs.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert len(rows) == 49
    assert rows[0][3:] == [str(v) for v in store["metric"].values] and len(rows[0]) == 5
    table = np.array([[float(v) for v in r[1:3]] for r in rows[1:]])
    metric = np.array([float(r[3]) for r in rows[1:]])
    deflection = np.array([float(r[4]) for r in rows[1:]])
    np.testing.assert_allclose(table, store["design_table"].values, rtol=1e-9)
    # Metrics recomputed design by design with the public API (a model per design, not the
    # batched kernel), on the case's own design space.
    from ptcoupling.design_case import design_space
    example = ptc.examples.beam_validation()
    case = read_case(path)
    model = ptc.CoupledModel(example.powertrain, case.mounts or example.mounts, example.basis)
    space, _ = design_space(case.design, model)
    objective = ob.band_level(example.outputs[0], (5.0, 60.0), frequencies=example.frequencies,
                              powertrain_load=example.powertrain_load)
    static = ob.static_deflection(axis="w")
    for d in (0, 17, 47):
        assert metric[d] == pytest.approx(objective(space, table[d]), rel=1e-10)
        assert deflection[d] == pytest.approx(static(space, table[d]), rel=1e-10)
    # The two variables scatter by their own tolerances (normal, a third of it as deviation).
    spread = table.std(axis=0) / space.x0
    assert 0.05 < spread[0] < 0.085 and 0.025 < spread[1] < 0.042
    # A rerun with --resume on the finished store computes nothing again.
    again = _run("sweep", path, "-o", out, "--resume", "--quiet", "--no-plots")
    assert again.returncode == 0, again.stderr
    assert "0 of 6 chunks computed" in again.stdout


def test_sweep_section_errors(tmp_path):
    with pytest.raises(CaseError, match=r"sweep: .*\[design\]"):
        read_case(_case_file(tmp_path, SWEEP))
    with pytest.raises(CaseError, match="sweep.generator"):
        read_case(_case_file(tmp_path, DESIGN + SWEEP.replace("samples = 48", 'generator = "halton"')))
    with pytest.raises(CaseError, match="sweep.tolerance"):
        read_case(_case_file(tmp_path, DESIGN + SWEEP.replace("samples = 48", 'generator = "sobol"')))
    with pytest.raises(CaseError, match="sweep.samples"):
        read_case(_case_file(tmp_path, DESIGN + SWEEP.replace("samples = 48", "samples = 0")))
    with pytest.raises(CaseError, match=r"sweep.tolerance: expected one percentage or 2"):
        read_case(_case_file(tmp_path, DESIGN + SWEEP.replace("[20.0, 10.0]", "[20.0]")))
    with pytest.raises(CaseError, match="sweep.levels"):
        read_case(_case_file(tmp_path, DESIGN + SWEEP.replace("samples = 48", 'generator = "grid"')
                             .replace("tolerance = [20.0, 10.0]\n", "")))
    with pytest.raises(CaseError, match=r"sweep.metrics\[0\].kind"):
        read_case(_case_file(tmp_path, DESIGN + SWEEP.replace('"static_deflection"', '"decoupling"')))
    grid = read_case(_case_file(tmp_path, DESIGN + SWEEP.replace("samples = 48", 'generator = "grid"\nlevels = 3')
                                .replace("tolerance = [20.0, 10.0]\n", "")))
    assert grid.sweep.generator == "grid" and grid.sweep.levels == 3
    done = _run("sweep", _case_file(tmp_path, DESIGN), "-o", tmp_path / "o", "--quiet")
    assert done.returncode == 2 and "no [sweep] section" in done.stderr
    done = _run("sweep", _case_file(tmp_path), "-o", tmp_path / "o2", "--resume", "--quiet")
    assert done.returncode == 2 and "--resume" in done.stderr


def test_sweep_command_on_a_running_scheduler(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    from ptcoupling.sweep import local_cluster
    path = _case_file(tmp_path)
    with local_cluster(workers=1) as cluster:
        done = _run("sweep", path, "-o", tmp_path / "out", "--scheduler", cluster.scheduler_address, "--quiet",
                    "--no-plots")
        assert done.returncode == 0, done.stderr
        assert "tolerance study (48 designs, dask, 6 of 6 chunks" in done.stdout
        with distributed.Client(cluster) as client:
            # The command's client has gone; the cluster's worker ran the chunks.
            assert len(client.scheduler_info(n_workers=-1)["workers"]) == 1
    local = _run("sweep", path, "-o", tmp_path / "here", "--quiet", "--no-plots")
    assert local.returncode == 0, local.stderr
    with open(tmp_path / "out" / "tolerance_designs.csv") as a, open(tmp_path / "here" / "tolerance_designs.csv") as b:
        assert a.read() == b.read()
