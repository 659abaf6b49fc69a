"""A case file's mount optimisation: the [design], [objective] and [[constraints]] sections, the
`ptcoupling optimize` command, and the optimised case file it writes."""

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
[mounting]
frame = "global"

[design]
method = "SLSQP"
max_iterations = 40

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

[[constraints]]
kind = "mode_frequency"
mode = 0
lower = 4.0

[[constraints]]
kind = "static_deflection"
axis = "w"
upper = 0.01
"""


def _case_file(tmp_path, extra=DESIGN, base=BASE):
    path = tmp_path / "case.toml"
    path.write_text(base.replace("direct_check = 6", "direct_check = 0") + extra)
    return path


def test_optimize_writes_a_runnable_optimised_case_whose_mounts_give_the_reported_optimum(tmp_path):
    path = _case_file(tmp_path)
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-m", "ptcoupling", "optimize", str(path), "-o", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "mount optimisation (SLSQP, success)" in done.stdout
    for name in ("optimized_case.toml", "design_history.csv", "design.txt", "design_result.png", "report.html"):
        assert (out / name).is_file(), name
    assert "Mount optimisation" in (out / "report.html").read_text()
    optimised = read_case(out / "optimized_case.toml")
    assert optimised.design is None and len(optimised.mounts) == 4
    # The optimised mounts against the variables' last values in the history, and the reported
    # objective recomputed from them with the public API.
    with open(out / "design_history.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    example = ptc.examples.beam_validation()
    model = ptc.CoupledModel(example.powertrain, optimised.mounts, example.basis)
    objective = ob.band_level(example.outputs[0], (5.0, 60.0), frequencies=example.frequencies,
                              powertrain_load=example.powertrain_load)
    space = ptc.DesignSpace(model)
    space.add("stiffness", 0, axis="w", bounds=(1e5, 1e6))
    value = objective(space, space.x0)
    summary = (out / "design.txt").read_text()
    reported = float(summary.splitlines()[1].split("->")[1])
    assert value == pytest.approx(reported, rel=1e-5)
    w = [m.stiffness[2] for m in optimised.mounts[:2]]
    assert w[0] == pytest.approx(w[1], rel=1e-12)      # a linked pair
    row = next(line.split() for line in summary.splitlines() if line.startswith("stiffness[0,1].w"))
    assert float(row[4]) == pytest.approx(w[0], rel=1e-5)
    assert len(rows) > 2 and len(header) == 1 + 2 + 1 + 2 + 1
    # Constraints hold at the optimum, checked by the mount-system functions themselves.
    modes = ptc.mounting.grounded_modes(example.powertrain, optimised.mounts)
    assert modes.frequencies[0] >= 4.0 - 1e-6
    static = ptc.mounting.static_deflection(example.powertrain, optimised.mounts)
    assert np.abs(static.mount_deflections[:, 2]).max() <= 0.01 + 1e-9
    # And it runs as a case of its own.
    again = subprocess.run([sys.executable, "-m", "ptcoupling", "run", str(out / "optimized_case.toml"), "-o",
                            str(tmp_path / "again"), "--quiet", "--no-plots"], capture_output=True, text=True,
                           timeout=600)
    assert again.returncode == 0, again.stderr


@pytest.mark.parametrize("extra, message", [
    ("\n[objective]\nkind = \"band_level\"\nband = [5.0, 60.0]\n", "objective: given without a [design]"),
    (DESIGN.replace('[objective]\nkind = "band_level"\nband = [5.0, 60.0]\n', ""), "objective: missing"),
    (DESIGN.replace('kind = "damping"', 'kind = "mass"'), "design.variables[1].kind"),
    (DESIGN.replace('mounts = ["mount 1", "mount 2"]', 'mounts = ["mount 9"]'), "no mount named 'mount 9'"),
    (DESIGN.replace("band = [5.0, 60.0]", "band = [5.0, 600.0]"), "outside the frequencies"),
    (DESIGN.replace("bounds = [1e5, 1e6]", "bounds = [1e6, 1e5]"), "design.variables[0].bounds"),
    (DESIGN.replace("upper = 0.01", ""), "needs a lower or an upper bound"),
    (DESIGN.replace("mode = 0\n", "mode = 7\n"), "constraints[0].mode"),
    (DESIGN.replace("max_iterations = 40", "max_iteration = 40"), "did you mean 'max_iterations'"),
])
def test_bad_design_sections_name_the_field(tmp_path, extra, message):
    from ptcoupling.study import run_case
    path = _case_file(tmp_path, extra)
    with pytest.raises(CaseError, match=message.replace("[", r"\[").replace("]", r"\]")):
        case = read_case(path)
        run_case(case, tmp_path / "out", progress=False, plots=False)


def test_the_bus_case_carries_a_design_that_the_demo_runs():
    text = resources.files("ptcoupling").joinpath("cases/city_bus.toml").read_text()
    case = read_case("city_bus.toml", text=text)
    assert case.design is not None and len(case.design.variables) == 9
    assert case.design.objective["kind"] == "band_level"
    kinds = [c["kind"] for c in case.design.constraints]
    assert {"decoupling", "mode_window", "static_deflection"} <= set(kinds)
