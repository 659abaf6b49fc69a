"""ptcoupling.plots against independent computations.

weak_coupling_bands on closed-form ρ curves (exact crossings of piecewise-linear ρ, a sine's
known zeros) and against a brute-force fine-grid scan of the interpolant; the figures' line
data against |z| and the phase in degrees computed here with arctan2, their shaded bands
against the brute-force bands, the ρ = 1 line; PNG sizes; no pyplot, no matplotlib on
``import ptcoupling``; errors naming the argument.
"""

import doctest
import math
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import ptcoupling as ptc
from ptcoupling import plots

matplotlib = pytest.importorskip("matplotlib")
from matplotlib.figure import Figure  # noqa: E402


# --------------------------------------------------------------------------------------------
# Independent helpers
# --------------------------------------------------------------------------------------------

def brute_force_bands(f, rho, threshold=1.0, points=400_001):
    """Bands of the piecewise-linear interpolant of ρ found by scanning a fine grid.

    Returns the intervals and the fine-grid step (the edges are within one step)."""
    fine = np.linspace(f[0], f[-1], points)
    below = np.interp(fine, f, rho) < threshold
    bands, start = [], None
    for x, b in zip(fine, below):
        if b and start is None:
            start = x
        if not b and start is not None:
            bands.append((start, x))
            start = None
    if start is not None:
        bands.append((start, fine[-1]))
    return bands, fine[1] - fine[0]


def amplitude(z):
    z = np.asarray(z)
    return np.hypot(z.real, z.imag)


def phase_degrees(z):
    z = np.asarray(z)
    return np.arctan2(z.imag, z.real) * 180.0 / math.pi


def lines_by_label(ax):
    return {line.get_label(): line for line in ax.get_lines()}


def band_extents(ax):
    """x-extents (data coordinates) of the shaded weak-coupling patches, sorted."""
    out = []
    for patch in ax.patches:
        if patch.get_gid() != plots.GID_WEAK_BAND:
            continue
        xy = patch.get_patch_transform().transform(patch.get_path().vertices)
        out.append((xy[:, 0].min(), xy[:, 0].max()))
    return sorted(out)


def assert_same_data(line, x, y):
    np.testing.assert_array_equal(np.asarray(line.get_xdata(), dtype=float), x)
    np.testing.assert_allclose(np.asarray(line.get_ydata(), dtype=float), y, rtol=1e-15, atol=0)


def png_size(data):
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert data[12:16] == b"IHDR"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


# --------------------------------------------------------------------------------------------
# Beam-validation data (small)
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def beam():
    case = ptc.examples.beam_validation()
    f = np.linspace(1.0, 100.0, 240)
    model = case.model()
    exact = model.frequency_response(f, case.powertrain_load, outputs=case.outputs)
    diagonal = model.frequency_response(f, case.powertrain_load, outputs=case.outputs, method="diagonal")
    dofs = [(m.node, c) for m in case.mounts for c in (1, 2, 3)] + list(case.outputs)
    condensed = case.basis.select(dofs=dofs, count=8)
    return dict(case=case, f=f, exact=exact, diagonal=diagonal, rho=model.spectral_radius(f),
                rho_condensed=case.model(condensed).spectral_radius(f))


# --------------------------------------------------------------------------------------------
# weak_coupling_bands
# --------------------------------------------------------------------------------------------

def test_bands_linear_rho_crosses_at_10_hz():
    f = np.linspace(1.0, 100.0, 1000)          # 10 Hz is not a grid point
    assert not np.isclose(f, 10.0, rtol=0, atol=1e-6).any()
    bands = plots.weak_coupling_bands(f, f / 10.0)
    assert len(bands) == 1
    assert bands[0][0] == 1.0
    assert bands[0][1] == pytest.approx(10.0, abs=1e-12)


def test_bands_rho_equal_to_one_on_a_grid_point_is_not_weak():
    assert plots.weak_coupling_bands([0.0, 5.0, 10.0, 15.0], [0.0, 0.5, 1.0, 1.5]) == [(0.0, 10.0)]
    # ρ touches 1 at 10 Hz between two weak stretches: two bands sharing that frequency.
    assert plots.weak_coupling_bands([0.0, 10.0, 20.0], [0.5, 1.0, 0.5]) == [(0.0, 10.0), (10.0, 20.0)]


def test_bands_several_crossings_of_a_piecewise_linear_rho():
    # ρ = 2 − |f − 50| / 20 is < 1 below 30 Hz and above 70 Hz; ρ = |f − 50| / 20 between them.
    f = np.sort(np.concatenate([np.linspace(0.0, 100.0, 178), [50.0]]))     # kink on the grid
    assert not np.isclose(f, 30.0, atol=1e-6).any() and not np.isclose(f, 70.0, atol=1e-6).any()
    outer = plots.weak_coupling_bands(f, 2.0 - np.abs(f - 50.0) / 20.0)
    np.testing.assert_allclose(outer, [(0.0, 30.0), (70.0, 100.0)], rtol=0, atol=1e-12)
    inner = plots.weak_coupling_bands(f, np.abs(f - 50.0) / 20.0)
    np.testing.assert_allclose(inner, [(30.0, 70.0)], rtol=0, atol=1e-12)
    # A "W", ρ = | |f − 50| − 20 | / 10 (kinks at 30, 50, 70 Hz on the grid): < 1 on (20, 40), (60, 80).
    kinks = np.sort(np.concatenate([f, [30.0, 70.0]]))
    w = np.abs(np.abs(kinks - 50.0) - 20.0) / 10.0
    np.testing.assert_allclose(plots.weak_coupling_bands(kinks, w), [(20.0, 40.0), (60.0, 80.0)], atol=1e-12)


def test_bands_of_a_sine_match_its_zeros_and_the_brute_force_scan():
    # ρ = 1 + 0.8 sin(2π f / 17) < 1 exactly on (8.5 (2k+1), 8.5 (2k+2)).
    f = np.linspace(0.3, 99.7, 2001)
    rho = 1.0 + 0.8 * np.sin(2 * np.pi * f / 17.0)
    bands = plots.weak_coupling_bands(f, rho)
    exact = [(8.5 * (2 * k + 1), min(8.5 * (2 * k + 2), f[-1])) for k in range(6)]
    np.testing.assert_allclose(bands, exact, rtol=0, atol=2e-4)      # interpolation error O(h²)
    brute, step = brute_force_bands(f, rho)
    assert len(brute) == len(bands)
    np.testing.assert_allclose(bands, brute, rtol=0, atol=step)


def test_bands_random_curves_match_the_brute_force_scan():
    rng = np.random.default_rng(7)
    for _ in range(5):
        f = np.cumsum(rng.uniform(0.1, 1.0, 120))
        rho = np.exp(rng.normal(0.0, 0.6, f.size))
        brute, step = brute_force_bands(f, rho)
        bands = plots.weak_coupling_bands(f, rho)
        # Isolated grid crossings closer than the fine step could merge in the scan; not here.
        assert len(bands) == len(brute)
        np.testing.assert_allclose(bands, brute, rtol=0, atol=step)


def test_bands_all_none_single_point_threshold():
    f = np.linspace(2.0, 40.0, 50)
    assert plots.weak_coupling_bands(f, np.full(f.size, 0.3)) == [(2.0, 40.0)]
    assert plots.weak_coupling_bands(f, np.full(f.size, 1.0)) == []
    assert plots.weak_coupling_bands(f, 1.0 + f) == []
    # One weak sample: a band around it, between the two interpolated crossings.
    rho = np.full(5, 2.0)
    rho[2] = 0.0
    assert plots.weak_coupling_bands([0.0, 1.0, 2.0, 3.0, 4.0], rho) == [(1.5, 2.5)]
    assert plots.weak_coupling_bands([7.0], [0.5]) == [(7.0, 7.0)]
    assert plots.weak_coupling_bands([7.0], [1.5]) == []
    assert plots.weak_coupling_bands(f, f / 10.0, threshold=2.0)[0][1] == pytest.approx(20.0, abs=1e-12)


def test_method_bands_partition_the_sweep():
    f = np.linspace(0.0, 100.0, 177)
    rho = 2.0 - np.abs(f - 50.0) / 20.0
    rows = plots.method_bands(f, rho, "second_order", "exact")
    assert [r[2] for r in rows] == ["second_order", "exact", "second_order"]
    np.testing.assert_allclose([r[:2] for r in rows], [(0, 30), (30, 70), (70, 100)], atol=1e-12)
    assert plots.method_bands(f, rho + 5, "n", "exact") == [(0.0, 100.0, "exact")]
    assert plots.method_bands(f, rho * 0, "n", "exact") == [(0.0, 100.0, "n")]
    inner = plots.method_bands(f, np.abs(f - 50.0) / 20.0, "n", "e")
    assert [r[2] for r in inner] == ["e", "n", "e"]
    for a, b in zip(inner, inner[1:]):
        assert a[1] == b[0]


@pytest.mark.parametrize("args, match", [
    (([1.0, 2.0, 3.0], [0.5, 0.5]), r"rho: expected shape \(3,\)"),
    (([1.0, 2.0, 3.0], [[0.5, 0.5, 0.5]]), r"rho: expected shape \(3,\)"),
    (([1.0, 3.0, 2.0], [0.5, 0.5, 0.5]), "frequencies: expected strictly increasing"),
    (([[1.0, 2.0]], [0.5, 0.5]), "frequencies: expected a non-empty 1-D"),
    (([], []), "frequencies: expected a non-empty 1-D"),
    (([1.0, 2.0], [0.5, np.nan]), "rho: contains NaN"),
    (([1.0, 2.0], [0.5j, 1]), "rho: expected real values"),
    (("abc", [0.5]), "frequencies"),
])
def test_bands_errors_name_the_argument(args, match):
    with pytest.raises(ptc.InputError, match=match):
        plots.weak_coupling_bands(*args)
    with pytest.raises(ptc.InputError, match=match):
        plots.spectral_radius(*args)


def test_docstring_examples():
    result = doctest.testmod(plots, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


def test_bands_bad_threshold():
    with pytest.raises(ptc.InputError, match="threshold"):
        plots.weak_coupling_bands([1.0, 2.0], [0.5, 0.5], threshold=math.inf)


# --------------------------------------------------------------------------------------------
# spectral_radius (Fig. 4)
# --------------------------------------------------------------------------------------------

def test_spectral_radius_figure(beam):
    f, rho, rho_c = beam["f"], beam["rho"], beam["rho_condensed"]
    fig = plots.spectral_radius(f, rho, rho_c, labels=("full (19 modes)", "condensed (8 modes)"))
    assert isinstance(fig, Figure)
    (ax,) = fig.axes
    lines = lines_by_label(ax)
    assert_same_data(lines["full (19 modes)"], f, rho)
    assert_same_data(lines["condensed (8 modes)"], f, rho_c)
    one = [line for line in ax.get_lines() if line.get_gid() == plots.GID_RHO_ONE]
    assert len(one) == 1 and np.all(np.asarray(one[0].get_ydata(), dtype=float) == 1.0)
    assert ax.get_yscale() == "log" and "Hz" in ax.get_xlabel() and "ρ" in ax.get_ylabel()
    # The shading: the weak bands of the full-basis ρ, checked against the brute-force scan.
    brute, step = brute_force_bands(f, rho)
    shaded = band_extents(ax)
    assert len(shaded) == len(brute) == 2          # below ~5 Hz and above ~39 Hz (beam docstring)
    np.testing.assert_allclose(shaded, brute, rtol=0, atol=step)
    assert shaded[0][0] == f[0] and shaded[-1][1] == f[-1]
    assert 4.0 < shaded[0][1] < 7.0 and 35.0 < shaded[1][0] < 42.0


def test_spectral_radius_without_condensed_linear_axes_and_own_axes():
    f = np.linspace(1.0, 100.0, 1000)
    fig = Figure()
    ax = fig.add_subplot()
    out = plots.spectral_radius(f, f / 10.0, log=False, title=None, ax=ax)
    assert out is fig and fig.axes == [ax]
    assert ax.get_yscale() == "linear"
    assert len([line for line in ax.get_lines() if line.get_gid() != plots.GID_RHO_ONE]) == 1
    np.testing.assert_allclose(band_extents(ax), [(1.0, 10.0)], atol=1e-12)
    with pytest.raises(ptc.InputError, match="rho_condensed: expected shape"):
        plots.spectral_radius(f, f / 10, f[:-1] / 10)
    with pytest.raises(ptc.InputError, match="labels"):
        plots.spectral_radius(f, f / 10, labels="full")
    with pytest.raises(ptc.InputError, match="ax"):
        plots.spectral_radius(f, f / 10, ax="axes")


def test_no_band_no_shading():
    f = np.linspace(1.0, 10.0, 20)
    assert band_extents(plots.spectral_radius(f, 1.0 + f).axes[0]) == []


# --------------------------------------------------------------------------------------------
# response_comparison (Fig. 5) and amplitude_phase (Fig. 6)
# --------------------------------------------------------------------------------------------

def test_response_comparison(beam):
    f = beam["f"]
    a_exact, a_diag = beam["exact"].acceleration[:, 0], beam["diagonal"].acceleration[:, 0]
    bands = plots.weak_coupling_bands(f, beam["rho"])
    fig = plots.response_comparison(f, {"exact": a_exact, "diagonal": a_diag}, title="driver seat",
                                    bands=bands)
    (ax,) = fig.axes
    lines = lines_by_label(ax)
    assert list(lines) == ["exact", "diagonal"]
    assert_same_data(lines["exact"], f, amplitude(a_exact))
    assert_same_data(lines["diagonal"], f, amplitude(a_diag))
    assert ax.get_ylabel() == "|acceleration| (m/s²)" and ax.get_yscale() == "log"
    assert ax.get_title() == "driver seat"
    np.testing.assert_allclose(band_extents(ax), bands, rtol=0, atol=0)
    # Another quantity, linear axis; an exact zero is a gap, not an error, on a log axis.
    z = np.ones(f.size, dtype=complex)
    z[3] = 0
    fig = plots.response_comparison(f, {"x": z}, quantity="displacement", unit="m", log=False)
    assert fig.axes[0].get_ylabel() == "|displacement| (m)"
    plots.to_png_bytes(plots.response_comparison(f, {"x": z}))


def test_response_comparison_errors():
    f = np.linspace(1.0, 2.0, 5)
    with pytest.raises(ptc.InputError, match=r"curves\['b'\]: expected shape \(5,\)"):
        plots.response_comparison(f, {"a": np.ones(5), "b": np.ones(4)})
    with pytest.raises(ptc.InputError, match="curves: expected a non-empty dict"):
        plots.response_comparison(f, {})
    with pytest.raises(ptc.InputError, match="curves: expected a non-empty dict"):
        plots.response_comparison(f, [np.ones(5)])
    with pytest.raises(ptc.InputError, match="bands"):
        plots.response_comparison(f, {"a": np.ones(5)}, bands=[(2.0, 1.0)])


def test_amplitude_phase(beam):
    f = beam["f"]
    ref, app = beam["exact"].acceleration[:, 0], beam["diagonal"].acceleration[:, 0]
    fig = plots.amplitude_phase(f, ref, app, labels=("complete", "diagonal"))
    top, bottom = fig.axes
    assert top.get_ylabel() == "|acceleration| (m/s²)" and bottom.get_ylabel() == "phase (°)"
    assert top.get_yscale() == "log" and "Hz" in bottom.get_xlabel()
    assert_same_data(lines_by_label(top)["complete"], f, amplitude(ref))
    assert_same_data(lines_by_label(top)["diagonal"], f, amplitude(app))
    for label, z in (("complete", ref), ("diagonal", app)):
        np.testing.assert_allclose(np.asarray(lines_by_label(bottom)[label].get_ydata(), dtype=float),
                                   phase_degrees(z), rtol=0, atol=1e-12)
    unwrapped = plots.amplitude_phase(f, ref, app, labels=("complete", "diagonal"), unwrap=True)
    y = np.asarray(lines_by_label(unwrapped.axes[1])["complete"].get_ydata(), dtype=float)
    assert np.abs(np.diff(y)).max() <= 180.0
    offset = (y - phase_degrees(ref)) / 360.0
    np.testing.assert_allclose(offset, np.round(offset), atol=1e-9)


def test_amplitude_phase_errors():
    f = np.linspace(1.0, 2.0, 5)
    with pytest.raises(ptc.InputError, match=r"approximation: expected shape \(5,\)"):
        plots.amplitude_phase(f, np.ones(5), np.ones(6))
    with pytest.raises(ptc.InputError, match=r"reference: expected shape \(5,\)"):
        plots.amplitude_phase(f, np.ones((5, 1)), np.ones(5))
    with pytest.raises(ptc.InputError, match="reference: contains NaN"):
        plots.amplitude_phase(f, np.full(5, np.nan), np.ones(5))


# --------------------------------------------------------------------------------------------
# mount_forces and powertrain_response
# --------------------------------------------------------------------------------------------

def rotated_beam_response(f):
    """The beam case with mount 2's local axes turned 30° about z and mount 3's about x."""
    case = ptc.examples.beam_validation()
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    turns = {1: np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]), 2: np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])}
    mounts = [ptc.Mount(m.position, stiffness=[1.5e5, 1.5e5, 3e5], damping=[60.0, 60.0, 120.0],
                        axes=turns.get(i), node=m.node, name=m.name) for i, m in enumerate(case.mounts)]
    model = ptc.CoupledModel(case.powertrain, mounts, case.basis)
    return model.frequency_response(f, case.powertrain_load, outputs=case.outputs), mounts


def test_mount_forces_global_and_local():
    f = np.linspace(2.0, 80.0, 60)
    response, mounts = rotated_beam_response(f)
    names = [m.name for m in mounts]
    fig = plots.mount_forces(response, names)
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in axes] == names
    for m, ax in enumerate(axes):
        lines = lines_by_label(ax)
        assert list(lines) == ["Fx", "Fy", "Fz"]
        for d, label in enumerate(("Fx", "Fy", "Fz")):
            assert_same_data(lines[label], f, amplitude(response.mount_forces[:, m, d]))
        assert ax.get_yscale() == "log"
    assert fig.axes[0].get_ylabel() == "|force| (N)"
    # Local axes: F_local = Rᵀ F_global, with R the mount's axes (columns u, v, w), computed here.
    local = plots.mount_forces(response, names, local=True)
    for m, ax in enumerate(local.axes):
        expected = response.mount_forces[:, m, :] @ mounts[m].axes       # rows Fᵀ R = (Rᵀ F)ᵀ
        lines = lines_by_label(ax)
        assert list(lines) == ["Fu", "Fv", "Fw"]
        for d, label in enumerate(("Fu", "Fv", "Fw")):
            np.testing.assert_allclose(np.asarray(lines[label].get_ydata(), dtype=float),
                                       amplitude(expected[:, d]), rtol=1e-12)
    # Mount 2 turned: its local and global components differ; mount 1 not turned: equal.
    assert not np.allclose(lines_by_label(local.axes[1])["Fu"].get_ydata(), lines_by_label(axes[1])["Fx"].get_ydata())
    np.testing.assert_allclose(lines_by_label(local.axes[0])["Fu"].get_ydata(), lines_by_label(axes[0])["Fx"].get_ydata())
    assert plots.to_png_bytes(local)[:8] == b"\x89PNG\r\n\x1a\n"


def test_mount_forces_default_names_odd_count_and_errors(beam):
    class ThreeMounts:
        frequencies = beam["f"]
        mount_forces = beam["exact"].mount_forces[:, :3]
    fig = plots.mount_forces(ThreeMounts())
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in visible] == ["mount 1", "mount 2", "mount 3"]
    assert len(fig.axes) == 4 and not fig.axes[3].get_visible()
    with pytest.raises(ptc.InputError, match="names: expected 4 label strings"):
        plots.mount_forces(beam["exact"], ["a", "b"])
    bad = ThreeMounts()
    bad.mount_forces = beam["exact"].mount_forces[:-1]
    with pytest.raises(ptc.InputError, match=r"response.mount_forces: expected shape \(240, Nm, 3\)"):
        plots.mount_forces(bad)


def test_load_case_responses_need_a_case(beam):
    case, f = beam["case"], beam["f"][:40]
    loads = np.stack([case.powertrain_load, 2 * case.powertrain_load], axis=-1)     # (6, 2)
    cases = case.model().load_cases(f, loads, outputs=case.outputs)
    with pytest.raises(ptc.InputError, match="pass case="):
        plots.mount_forces(cases)
    with pytest.raises(ptc.InputError, match="pass case="):
        plots.powertrain_response(cases)
    with pytest.raises(ptc.InputError, match="case: 2 out of range"):
        plots.powertrain_response(cases, case=2)
    fig = plots.mount_forces(cases, case=1)
    assert_same_data(lines_by_label(fig.axes[0])["Fz"], f, amplitude(cases.mount_forces[:, 0, 2, 1]))
    fig = plots.powertrain_response(cases, case=0)
    assert_same_data(lines_by_label(fig.axes[0])["z"], f, amplitude(cases.powertrain[:, 2, 0]))


def test_powertrain_response(beam):
    response, f = beam["exact"], beam["f"]
    fig = plots.powertrain_response(response)
    top, bottom = fig.axes
    assert top.get_ylabel() == "|translation| (m)" and bottom.get_ylabel() == "|rotation| (rad)"
    for ax, cols, labels in ((top, (0, 1, 2), ("x", "y", "z")), (bottom, (3, 4, 5), ("θx", "θy", "θz"))):
        lines = lines_by_label(ax)
        assert list(lines) == list(labels)
        for c, label in zip(cols, labels):
            assert_same_data(lines[label], f, amplitude(response.powertrain[:, c]))


# --------------------------------------------------------------------------------------------
# Output, headless, threads
# --------------------------------------------------------------------------------------------

def test_png_size_and_save_formats(beam, tmp_path):
    fig = plots.spectral_radius(beam["f"], beam["rho"], beam["rho_condensed"])
    w, h = fig.get_size_inches()
    for dpi in (50, 100, 120):
        assert png_size(plots.to_png_bytes(fig, dpi=dpi)) == (round(w * dpi), round(h * dpi))
    out = plots.save(fig, tmp_path / "rho.png", dpi=80)
    assert png_size(out.read_bytes()) == (round(w * 80), round(h * 80))
    assert (plots.save(fig, tmp_path / "rho.svg")).read_text(encoding="utf-8").lstrip().startswith("<?xml")
    assert plots.save(fig, str(tmp_path / "rho.pdf")).read_bytes()[:5] == b"%PDF-"
    with pytest.raises(ptc.InputError, match="path: needs a suffix"):
        plots.save(fig, tmp_path / "rho")
    with pytest.raises(ptc.InputError, match="dpi"):
        plots.to_png_bytes(fig, dpi=0)
    with pytest.raises(ptc.InputError, match="fig: expected a matplotlib Figure"):
        plots.to_png_bytes(b"png")


def test_no_pyplot_and_import_ptcoupling_does_not_import_matplotlib():
    code = (
        "import sys, numpy as np\n"
        "import ptcoupling, ptcoupling.plots as p, ptcoupling.report\n"
        "assert 'matplotlib' not in sys.modules, 'import pulled matplotlib in'\n"
        "p.weak_coupling_bands([1.0, 2.0], [0.5, 2.0])\n"
        "assert 'matplotlib' not in sys.modules, 'weak_coupling_bands pulled matplotlib in'\n"
        "f = np.linspace(1, 10, 20)\n"
        "p.to_png_bytes(p.spectral_radius(f, f / 5)); p.to_png_bytes(p.amplitude_phase(f, f + 0j, f * 1j))\n"
        "assert 'matplotlib' in sys.modules and 'matplotlib.pyplot' not in sys.modules\n"
        "print('ok')\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    env.pop("MPLBACKEND", None)
    run = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True, text=True, timeout=120,
                         env=env)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "ok"


def test_figures_in_threads_render_like_serial(beam):
    f, rho = beam["f"], beam["rho"]
    jobs = [lambda: plots.spectral_radius(f, rho), lambda: plots.powertrain_response(beam["exact"]),
            lambda: plots.amplitude_phase(f, beam["exact"].outputs[:, 0], beam["diagonal"].outputs[:, 0])]
    serial = [plots.to_png_bytes(job(), dpi=60) for job in jobs]
    with ThreadPoolExecutor(max_workers=3) as pool:
        threaded = list(pool.map(lambda job: plots.to_png_bytes(job(), dpi=60), jobs))
    for a, b in zip(serial, threaded):
        assert png_size(a) == png_size(b)
        assert a == b
