"""Case files (ptcoupling.case) and the command line (ptcoupling.cli).

The case errors: each wrong or missing field gives a CaseError naming the field and what was
expected. The whole path TOML -> model -> results.npz is checked against the full physical FE
solution (fe.direct_response) on the full modal basis, where the modal solution is exact.
"""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import ptcoupling as ptc
from ptcoupling.case import CaseError, read_case

GOOD = """
title = "t"
[chassis]
source = "basis.npz"
[powertrain]
mass = 150.0
cg = [1.5, 0.05, 0.25]
inertia = [[6, 0.3, 0], [0.3, 8, 0.2], [0, 0.2, 9]]
[[mounts]]
position = [1.0, -0.4, 0.0]
node = 5
stiffness = [1.5e5, 1.5e5, 3e5]
damping = [60, 60, 120]
[loads]
powertrain = [0, 0, 100, 20, 0, 0]
[frequencies]
start = 1.0
stop = 100.0
count = 5
[[outputs]]
node = 232
component = 3
"""


@pytest.fixture
def folder(tmp_path):
    """A folder with a basis file the case can point at."""
    basis = ptc.ModalBasis(np.eye(6 * 300)[:, :3], [1.0, 2.0, 3.0], damping=0.01)
    basis.save(tmp_path / "basis.npz")
    return tmp_path


def case_error(folder, text):
    path = folder / "case.toml"
    path.write_text(textwrap.dedent(text))
    with pytest.raises(CaseError) as err:
        read_case(path)
    return str(err.value)


def edit(old, new, text=GOOD):
    assert old in text
    return text.replace(old, new, 1)


@pytest.mark.parametrize("old, new, message", [
    ('mass = 150.0', 'mass = "heavy"', "powertrain.mass: expected a number in kg, got the string 'heavy'"),
    ('mass = 150.0', 'mass = -1.0', "powertrain.mass: expected a number > 0 in kg"),
    ('mass = 150.0\n', '', "powertrain.mass: missing (required)"),
    ('cg = [1.5, 0.05, 0.25]', 'cg = [1.5, 0.05]', "powertrain.cg: expected a list of 3 numbers in m, got a list of 2"),
    ('inertia = [[6, 0.3, 0], [0.3, 8, 0.2], [0, 0.2, 9]]', 'inertia = [[6, 0, 0], [0, 8, 0], [0, 0, "x"]]',
     "powertrain.inertia[2][2]: expected a number in kg m²"),
    ('inertia = [[6, 0.3, 0], [0.3, 8, 0.2], [0, 0.2, 9]]', 'inertia = [[6, 0, 0], [0, 8, 0], [0, 0, -9]]',
     "powertrain: inertia"),
    ('stiffness = [1.5e5, 1.5e5, 3e5]', 'stiffness = [1.5e5, 3e5]',
     "mounts[0].stiffness: expected a list of 3 numbers in N/m"),
    ('stiffness = [1.5e5, 1.5e5, 3e5]', 'stiffness = [1.5e5, -1, 3e5]',
     "mounts[0].stiffness[1]: expected a number >= 0 in N/m, got -1"),
    ('stiffness = [1.5e5, 1.5e5, 3e5]\n', '', "mounts[0].stiffness: missing (required), in N/m"),
    ('stiffness = [1.5e5, 1.5e5, 3e5]', 'stiffness = { frequencies = [0, 10], values = [[1, 2, 3]] }',
     "mounts[0].stiffness.values: expected a list of 2 entries (one per frequency) in N/m, got a list of 1"),
    ('node = 5\n', 'node = 5.5\n', "mounts[0].node: expected an integer, got the number 5.5"),
    ('damping = [60, 60, 120]', 'damping = [60, 60, 120]\naxes = [[1, 0, 0], [0, 1, 0], [0, 1, 0]]',
     "mounts[0]: axes"),
    ('damping = [60, 60, 120]', 'dampng = [60, 60, 120]', "mounts[0].dampng: unknown field; did you mean 'damping'?"),
    ('[[outputs]]', '[analysis]\nmethod = ["exact"]\n[[outputs]]',
     "analysis.method: unknown field; did you mean 'methods'?"),
    ('[[outputs]]', '[analysis]\nmethods = ["exact", "fast"]\n[[outputs]]', "analysis.methods: unknown method 'fast'"),
    ('[[outputs]]', '[analysis]\nquantity = "jerk"\n[[outputs]]',
     "analysis.quantity: expected one of 'displacement', 'velocity', 'acceleration', got 'jerk'"),
    ('[[outputs]]', '[analysis]\ndirect_check = 4\n[[outputs]]', "analysis.direct_check: the full FE solution needs"),
    ('source = "basis.npz"', 'source = "basis.npz"\nresidual_vectors = true', "chassis.residual_vectors: only for example"),
    ('source = "basis.npz"', 'source = "basis.npz"\nmax_frequency = 90.0', "chassis.max_frequency: only for example"),
    ('source = "basis.npz"', 'source = "basis.npz"\npanels = true', "chassis.panels: only for source"),
    ('source = "basis.npz"', 'source = "example:beam_validation"\npanels = true', "chassis.panels: only for source"),
    ('source = "basis.npz"', 'source = "example:city_bus"\nmax_frequency = 0.0', "chassis.max_frequency: expected"),
    ('source = "basis.npz"', 'source = "example:city_bus"\nresidual_vectors = 1',
     "chassis.residual_vectors: expected true or false"),
    ('component = 3', 'component = 7', "outputs[0].component: expected 1..6"),
    ('stop = 100.0', 'stop = 0.5', "frequencies.stop: expected stop >= start (1 Hz), got 0.5 Hz"),
    ('count = 5', 'count = 5\nvalues = [1, 2]', "give either frequencies.values or start/stop/count"),
    ('count = 5', 'count = 0', "frequencies.count: expected an integer >= 1, got 0"),
    ('start = 1.0', 'start = 0.0\nspacing = "log"', "frequencies.start: expected a number > 0 in Hz with spacing = 'log'"),
    ('powertrain = [0, 0, 100, 20, 0, 0]', 'powertrain = [0, 0, 100]',
     "loads.powertrain: expected a list of 6 numbers in N and N m"),
    ('powertrain = [0, 0, 100, 20, 0, 0]', 'powertrain = { imag = [0, 0, 1, 0, 0, 0] }',
     "loads.powertrain.real: missing (required)"),
    ('powertrain = [0, 0, 100, 20, 0, 0]', '', "loads: expected loads.powertrain and/or [[loads.chassis]]"),
    ('source = "basis.npz"', 'source = "missing.npz"', "chassis.source: file"),
    ('source = "basis.npz"', 'source = "basis.txt"', "chassis.source: expected a modal basis file"),
    ('source = "basis.npz"', 'source = "example:truck"', "chassis.source: unknown example 'truck'"),
    ('source = "basis.npz"', 'source = "basis.npz"\nsubcase = 2', "chassis.subcase: only for OP2 sources"),
    ('source = "basis.npz"', 'source = "basis.npz"\n[chassis.select]\nthreshold = 2.0',
     "chassis.select.threshold: expected a participation in 0..1"),
    ('[powertrain]', 'extra = 1\n[powertrain]', "chassis.extra: unknown field"),
    ('count = 5', 'count = 100000000', "frequencies.count: expected at most 10000000 frequencies"),
    ('count = 5', 'step = 1e-9', "frequencies.step: 1e-09 Hz gives 99000000001 frequencies"),
    ('start = 1.0\nstop = 100.0\ncount = 5', 'values = [30.0, 10.0, 20.0]',
     "frequencies.values[1]: expected strictly increasing frequencies, got 10 Hz after 30 Hz"),
    ('stop = 100.0', 'stop = 1.0', "frequencies.stop: expected stop > start (1 Hz) for 5 frequencies"),
    ('damping = [60, 60, 120]', 'damping = [60, 60, 120]\nloss_factor = { frequencies = 5, values = [0.1] }',
     "mounts[0].loss_factor.frequencies: expected a list of frequencies in Hz, got the number 5"),
    ('damping = [60, 60, 120]', 'damping = [60, 60, 120]\nloss_factor = { frequencies = [5], values = 0.1 }',
     "mounts[0].loss_factor.values: expected a list of 1 entries (one per frequency), got the number 0.1"),
    ('powertrain = [0, 0, 100, 20, 0, 0]', 'powertrain = [0, 0, 100, 20, 0, 0]\n'
     '[[loads.chassis]]\nnode = 6\ncomponent = 3\nvalue = 10.0\n[[loads.chassis]]\nnode = 6\ncomponent = 3\nvalue = 5.0',
     "loads.chassis[1]: a second load on node 6 component 3"),
    ('title = "t"', 'title = "t"\ncolour = "red"', "colour: unknown field"),
    ('[powertrain]\nmass = 150.0\ncg = [1.5, 0.05, 0.25]\ninertia = [[6, 0.3, 0], [0.3, 8, 0.2], [0, 0.2, 9]]\n', '',
     "powertrain: missing (required)"),
])
def test_case_errors_name_the_field(folder, old, new, message):
    assert message in case_error(folder, edit(old, new))


def test_invalid_toml_says_where(folder):
    message = case_error(folder, GOOD.replace("mass = 150.0", "mass = = 150.0"))
    assert "not valid TOML" in message and "line" in message


def test_missing_case_file(tmp_path):
    with pytest.raises(CaseError, match="case file: .* does not exist"):
        read_case(tmp_path / "none.toml")


def test_case_values_reach_the_objects(folder):
    """Table-valued stiffness, complex loads, chassis loads and a log grid, against the same
    objects built directly in Python."""
    text = edit('stiffness = [1.5e5, 1.5e5, 3e5]',
                'stiffness = { frequencies = [0, 50, 100], values = [[1e5, 1e5, 2e5], [2e5, 2e5, 3e5], 4e5] }')
    text = edit('powertrain = [0, 0, 100, 20, 0, 0]',
                'powertrain = { real = [0, 0, 100, 20, 0, 0], imag = [0, 5, 0, 0, 0, 1] }\n'
                '[[loads.chassis]]\nnode = 3\ncomponent = 2\nvalue = { real = 1.0, imag = -2.0 }', text)
    text = edit('count = 5', 'count = 5\nspacing = "log"', text)
    path = folder / "case.toml"
    path.write_text(text)
    case = read_case(path)
    table = ptc.Table([0, 50, 100], [[1e5, 1e5, 2e5], [2e5, 2e5, 3e5], [4e5, 4e5, 4e5]])
    want = ptc.Mount([1.0, -0.4, 0.0], table, damping=[60, 60, 120], node=5)
    f = np.array([3.0, 25.0, 75.0])
    np.testing.assert_array_equal(case.mounts[0].complex_stiffness(f), want.complex_stiffness(f))
    np.testing.assert_array_equal(case.powertrain_load, [0, 5j, 100, 20, 0, 1j])
    assert case.chassis_load == {(3, 2): 1 - 2j}
    np.testing.assert_allclose(case.frequencies, np.geomspace(1, 100, 5), rtol=1e-15)
    assert case.frequencies[0] == 1.0 and case.frequencies[-1] == 100.0


def _beam_case_text(example, source):
    """The beam_validation example written out as a case file of its own (no example defaults)."""
    pt = example.powertrain
    lines = ['title = "beam as a case file"', "[chassis]", f'source = "{source}"', "[powertrain]",
             f"mass = {pt.mass!r}", f"cg = {pt.cg.tolist()!r}", f"inertia = {pt.inertia.tolist()!r}"]
    for m in example.mounts:
        lines += ["[[mounts]]", f'name = "{m.name}"', f"position = {m.position.tolist()!r}", f"node = {m.node}",
                  f"stiffness = {np.asarray(m.stiffness).tolist()!r}", f"damping = {np.asarray(m.damping).tolist()!r}",
                  f"axes = {m.axes.tolist()!r}"]
    load = example.powertrain_load
    lines += ["[loads]", f"powertrain = {{ real = {load.real.tolist()!r}, imag = {load.imag.tolist()!r} }}",
              "[frequencies]", "values = [3.0, 17.5, 42.0, 88.0]"]
    for node, comp in example.outputs:
        lines += ["[[outputs]]", f"node = {node}", f"component = {comp}"]
    lines += ["[analysis]", 'methods = ["exact", "second_order"]', 'quantity = "displacement"']
    return "\n".join(lines) + "\n"


def test_case_run_equals_the_full_fe_solution(tmp_path):
    """TOML -> basis file -> model -> results.npz, on the full modal basis (228 modes), against
    the physical solution of the whole FE model: exact to round-off."""
    example = ptc.examples.beam_validation(max_frequency=None)
    example.basis.save(tmp_path / "beam.npz")
    (tmp_path / "case.toml").write_text(_beam_case_text(example, "beam.npz"))
    from ptcoupling.study import run_case
    result = run_case(read_case(tmp_path / "case.toml"), tmp_path / "out", progress=False, plots=False)
    direct = example.direct_response([3.0, 17.5, 42.0, 88.0])
    with np.load(tmp_path / "out" / "results.npz", allow_pickle=False) as data:
        got = data["exact_full_basis_outputs"]
        np.testing.assert_array_equal(data["frequencies_hz"], [3.0, 17.5, 42.0, 88.0])
    err = np.abs(got - direct.outputs).max() / np.abs(direct.outputs).max()
    assert err < 1e-8
    np.testing.assert_allclose(result.responses["exact (full basis)"].mount_forces, direct.mount_forces,
                               rtol=1e-7, atol=1e-8 * np.abs(direct.mount_forces).max())
    rows = (tmp_path / "out" / "outputs.csv").read_text().splitlines()
    assert len(rows) == 5 and rows[0].startswith("frequency_hz")
    amp = np.array([float(r.split(",")[1]) for r in rows[1:]])
    np.testing.assert_allclose(amp, np.abs(direct.outputs[:, 0]), rtol=1e-7)


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "ptcoupling", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=600)


def test_cli_error_is_one_line_naming_the_field(folder):
    path = folder / "case.toml"
    path.write_text(edit('mass = 150.0', 'mass = "heavy"'))
    done = run_cli("run", str(path), "-o", str(folder / "out"))
    assert done.returncode == 2
    assert done.stderr.strip() == ("ptcoupling: error: powertrain.mass: expected a number in kg, "
                                   "got the string 'heavy'")
    done = run_cli("check", str(path))
    assert done.returncode == 2 and "powertrain.mass" in done.stderr


def test_cli_check_and_print_case(folder):
    path = folder / "case.toml"
    path.write_text(GOOD)
    done = run_cli("check", str(path))
    assert done.returncode == 0 and "ok" in done.stdout
    done = run_cli("demo", "--print-case")
    assert done.returncode == 0
    case = read_case("demo.toml", text=done.stdout)
    assert case.example == "city_bus" and case.selection.count == 105 and case.direct_check == 24
    assert case.selection.criterion == "global" and case.panels is None
    assert case.max_frequency == 90.0 and case.residual_vectors and case.selection.band == (0.0, 60.0)


def test_cli_info_on_a_saved_basis(folder):
    done = run_cli("info", str(folder / "basis.npz"))
    assert done.returncode == 0, done.stderr
    assert "nodes: 300" in done.stdout and "modes: 3, 1-3 Hz" in done.stdout
    done = run_cli("info", str(folder / "nothing.op2"))
    assert done.returncode == 2 and "does not exist" in done.stderr


def test_cli_demo_beam_writes_everything(tmp_path):
    """The small demo end to end: every file, and its agreement figures equal a recomputation."""
    done = run_cli("demo", "--example", "beam_validation", "-o", str(tmp_path / "out"), "--quiet")
    assert done.returncode == 0, done.stderr
    out = tmp_path / "out"
    for name in ("results.npz", "outputs.csv", "spectral_radius.csv", "mount_forces.csv", "report.html",
                 "fig4_spectral_radius.png", "fig5_response.png", "fig6_diagonal.png", "mount_forces.png",
                 "powertrain.png", "responses/exact_full_basis.npz"):
        assert (out / name).is_file(), name
    example = ptc.examples.beam_validation()
    with np.load(out / "results.npz", allow_pickle=False) as data:
        f = data["frequencies_hz"]
        rho = data["spectral_radius_full"]
        exact = data["exact_full_basis_outputs"]
    np.testing.assert_array_equal(f, example.frequencies)
    # ρ against the eigenvalues of the dense coupling matrix D. The demo ran in another process,
    # which extracted the modes again with a multithreaded BLAS: round-off apart.
    model = example.model()
    for i in (0, 300, 700, 990):
        assert abs(rho[i] - np.abs(np.linalg.eigvals(model.coupling_matrix(f[i]).D)).max()) <= 1e-8 * rho[i]
    loaded = ptc.Response.load(out / "responses" / "exact_full_basis.npz")
    np.testing.assert_array_equal(loaded.outputs, exact)
    assert "rho(D): max" in done.stdout and "on the full basis" in done.stdout


def test_readme_case_file_is_valid(folder):
    """The README's case-file example, pointed at a basis file that exists, reads without error."""
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    start = text.index("```toml") + len("```toml")
    block = text[start:text.index("```", start)].replace('"chassis.op2"', '"basis.npz"')
    (folder / "readme.toml").write_text(block)
    case = read_case(folder / "readme.toml")
    assert case.mounts[0].node == 1201 and case.outputs == [(4401, 3)] and case.frequencies.size == 400
    assert case.selection.count == 60 and case.damping == 0.02


def op2_case(folder, *, mounts_node=3, output=(11, 3), extra=""):
    """A case on the real beam_modes OP2 (MSC, MAX-normalised with generalised masses)."""
    op2 = Path(__file__).resolve().parent / "data" / "nastran" / "beam_modes" / "beam_modes_m1.op2"
    text = GOOD.replace('source = "basis.npz"', f'source = "{op2.as_posix()}"\ndamping = 0.02' + extra)
    text = text.replace("node = 5\n", f"node = {mounts_node}\n").replace("node = 232\ncomponent = 3",
                                                                       f"node = {output[0]}\ncomponent = {output[1]}")
    (folder / "op2.toml").write_text(text)
    return folder / "op2.toml"


@pytest.mark.op2
def test_op2_scale_checked_when_the_case_is_read(folder):
    pytest.importorskip("pyNastran")
    with pytest.raises(CaseError, match="chassis.scale: unknown unit system 'furlong'"):
        read_case(op2_case(folder, extra='\nscale = "furlong"'))
    with pytest.raises(CaseError, match=r"chassis.scale: unknown keys \['extra'\]"):
        read_case(op2_case(folder, extra="\nscale = { length = 0.001, mass = 1000.0, extra = 2.0 }"))


@pytest.mark.op2
def test_op2_unknown_node_names_the_case_field(folder):
    pytest.importorskip("pyNastran")
    from ptcoupling.study import run_case
    with pytest.raises(CaseError, match=r"mounts\[0\].node: node 999 is not in"):
        run_case(read_case(op2_case(folder, mounts_node=999)), folder / "out", progress=False, plots=False)


@pytest.mark.op2
def test_rotation_output_units_and_zero_reference(folder):
    """A rotational output gets rad/s² in the CSV; an output DOF with zero modal amplitude
    (grid 12 of beam_modes is not connected) is reported as n/a, not as 0 % error."""
    pytest.importorskip("pyNastran")
    from ptcoupling.study import run_case
    result = run_case(read_case(op2_case(folder, output=(11, 5))), folder / "out", progress=False, plots=False)
    header = (folder / "out" / "outputs.csv").read_text(encoding="utf-8").splitlines()[0]
    assert "|acceleration| (rad/s²)" in header and "(m/s²)" not in header
    result = run_case(read_case(op2_case(folder, output=(12, 3))), folder / "out2", progress=False, plots=False)
    assert np.all(result.responses["exact (full basis)"].outputs == 0)
    assert all(row[3] == "n/a (zero reference)" for row in result.agreement)


def test_zero_hertz_sweep_is_a_case_error(folder):
    path = folder / "case.toml"
    path.write_text(GOOD.replace("start = 1.0", "start = 0.0").replace(
        'source = "basis.npz"', 'source = "basis.npz"'))
    basis = ptc.ModalBasis(np.eye(6 * 300)[:, :3], [0.0, 0.0, 3.0], damping=0.01)
    basis.save(folder / "basis.npz")
    done = run_cli("run", str(path), "-o", str(folder / "out"), "--no-plots")
    assert done.returncode == 2, done.stderr
    assert done.stderr.startswith("ptcoupling: error: frequencies:") and "0 Hz" in done.stderr


def test_direct_check_uses_the_case_values(tmp_path):
    """An example case whose load and outputs are overridden is checked against the full FE
    solution with that load and those outputs."""
    from ptcoupling.study import run_case
    text = textwrap.dedent("""
        [chassis]
        source = "example:beam_validation"
        [loads]
        powertrain = [0, 0, 0, 0, 50, 0]
        [frequencies]
        values = [4.0, 30.0, 70.0]
        [[outputs]]
        node = 232
        component = 3
        [[outputs]]
        node = 232
        component = 1
        [analysis]
        methods = ["exact"]
        direct_check = 3
        """)
    (tmp_path / "case.toml").write_text(text)
    result = run_case(read_case(tmp_path / "case.toml"), tmp_path / "out", progress=False, plots=False)
    example = ptc.examples.beam_validation()
    np.testing.assert_array_equal(result.direct.frequencies, [4.0, 37.0, 70.0])   # spread over the sweep
    want = ptc.fe.direct_response(example.frame, example.powertrain, example.mounts, [4.0, 37.0, 70.0],
                                  powertrain_load=[0, 0, 0, 0, 50, 0], outputs=[(232, 3), (232, 1)])
    np.testing.assert_array_equal(result.direct.outputs, want.outputs)


def test_csv_header_cells_are_not_formulas(folder):
    """A name starting with '=' reaches the CSV as text, not as a spreadsheet formula."""
    from ptcoupling.study import run_case
    path = folder / "case.toml"
    path.write_text(GOOD.replace("node = 232\ncomponent = 3", 'node = 232\ncomponent = 3\nname = "=HYPERLINK(1)"')
                    .replace("damping = [60, 60, 120]", 'damping = [60, 60, 120]\nname = "@mount"'))
    ptc.ModalBasis(np.eye(6 * 300)[:, :3], [1.0, 2.0, 3.0], damping=0.01).save(folder / "basis.npz")
    run_case(read_case(path), folder / "out", progress=False, plots=False)
    import csv as csv_module
    with open(folder / "out" / "outputs.csv", newline="", encoding="utf-8") as fh:
        header = next(csv_module.reader(fh))
    assert header[1].startswith("'=HYPERLINK(1) | exact (full basis)")
    with open(folder / "out" / "mount_forces.csv", newline="", encoding="utf-8") as fh:
        header = next(csv_module.reader(fh))
    assert header[1] == "'@mount | Fx | |F| (N)"


def test_case_file_with_a_byte_order_mark_reads_as_without(folder):
    """A UTF-8 byte-order mark (as some editors write) is not part of the TOML."""
    plain, marked = folder / "plain.toml", folder / "marked.toml"
    plain.write_text(GOOD, encoding="utf-8")
    marked.write_bytes(b"\xef\xbb\xbf" + GOOD.encode("utf-8"))
    assert read_case(marked).title == read_case(plain).title
    assert read_case(marked).frequencies.tolist() == read_case(plain).frequencies.tolist()
    assert read_case(marked).outputs == read_case(plain).outputs


def test_csv_cells_starting_with_tab_or_cr_are_quoted():
    """TAB and CR lead a formula too in some spreadsheets (OWASP's list): quoted like '='."""
    from ptcoupling.study import _csv_text
    for lead in ("=", "+", "-", "@", "\t", "\r"):
        assert _csv_text(lead + "SUM(A1)") == "'" + lead + "SUM(A1)"
    assert _csv_text("seat z") == "seat z"


def test_cli_refuses_an_empty_output_folder(folder):
    """`-o ''` would write into the current folder: refused, exit status 2, nothing written."""
    (folder / "case.toml").write_text(GOOD)
    before = sorted(p.name for p in folder.iterdir())
    proc = run_cli("run", str(folder / "case.toml"), "-o", "", cwd=folder)
    assert proc.returncode == 2
    assert "--output" in proc.stderr and "empty" in proc.stderr
    assert sorted(p.name for p in folder.iterdir()) == before


def test_paths_that_are_folders_or_devices_are_named_as_such(folder):
    """A folder or a device where a file is expected is not reported as missing."""
    sub = folder / "a_folder.toml"
    sub.mkdir()
    with pytest.raises(CaseError, match="is a folder, not a file"):
        read_case(sub)
    with pytest.raises(CaseError, match="does not exist"):
        read_case(folder / "absent.toml")
    if os.path.exists("/dev/null"):
        with pytest.raises(CaseError, match="is not a regular file"):
            read_case("/dev/null")
    other = folder / "other"
    (other / "basis.npz").mkdir(parents=True)
    (other / "case.toml").write_text(GOOD)
    with pytest.raises(CaseError, match="chassis.source: .*is a folder, not a file"):
        read_case(other / "case.toml")
    proc = run_cli("info", str(other / "basis.npz"))
    assert proc.returncode == 2 and "is a folder, not a file" in proc.stderr


def test_chassis_damping_applies_only_to_the_modes_the_file_leaves_undamped(folder):
    # "modal damping ratio when the file has none": a ratio the file holds is kept, and the
    # response is the one a basis built with those ratios directly gives.
    from ptcoupling.study import run_case
    zeta_file = np.array([0.0, 0.05, 0.0])
    ptc.ModalBasis(np.eye(6 * 300)[:, :3], [1.0, 2.0, 3.0], damping=zeta_file).save(folder / "basis.npz")
    path = folder / "case.toml"
    path.write_text(GOOD.replace('source = "basis.npz"', 'source = "basis.npz"\ndamping = 0.02'))
    result = run_case(read_case(path), folder / "out", progress=False, plots=False)
    want = np.array([0.02, 0.05, 0.02])
    np.testing.assert_allclose(result.basis.modal_damping_diagonal(), 2 * want * result.basis.omega, rtol=1e-15)
    direct = ptc.ModalBasis(np.eye(6 * 300)[:, :3], [1.0, 2.0, 3.0], damping=want)
    case = read_case(path)
    model = ptc.CoupledModel(case.powertrain, case.mounts, direct)
    r = model.frequency_response(result.frequencies, powertrain_load=case.powertrain_load, outputs=case.outputs)
    np.testing.assert_allclose(result.responses["exact (full basis)"].outputs, r.outputs, rtol=1e-13)
    assert any("the 2 of 3 modes" in n for n in result.notes), result.notes
