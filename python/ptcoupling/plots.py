"""Figures of the coupling analysis (matplotlib, headless): the paper's figures 4, 5 and 6, and more.

Every function builds a ``matplotlib.figure.Figure`` directly on an Agg canvas and returns
it; pyplot and its global state (current figure, backend, rcParams) are never touched, so the
functions work headless, in threads (one figure per thread) and in notebooks (a returned
Figure displays itself). Pass ``ax=`` to draw into an axes of your own figure instead; the
function then returns that axes' figure. Save with :func:`save` or :func:`to_png_bytes`.

matplotlib is imported on the first call of a plotting function, never by ``import
ptcoupling`` nor by ``import ptcoupling.plots``; :func:`weak_coupling_bands` needs numpy only.

SI units throughout: frequencies in Hz, displacements in m, rotations in rad, forces in N.
"""

from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from ._files import replaced_atomically
from .errors import InputError
from ._validate import complex_array, real_array

if TYPE_CHECKING:       # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .engine import RunUp
    from .mounting import RigidBodyModes
    from .response import Response

__all__ = [
    "amplitude_phase",
    "campbell",
    "design_result",
    "idle_firing_frequency",
    "kinetic_energy",
    "method_bands",
    "mount_forces",
    "mount_layout",
    "sensitivity_ranking",
    "tolerance_envelope",
    "mount_system_frequencies",
    "order_cuts",
    "powertrain_response",
    "response_comparison",
    "run_up_colormap",
    "save",
    "spectral_radius",
    "to_png_bytes",
    "weak_coupling_bands",
]

#: Default figure size (inches) and resolution (dots per inch) of :func:`to_png_bytes`.
FIGSIZE = (7.0, 4.2)
DPI = 100

#: Colours of the weak-coupling shading and of the ρ = 1 line.
_BAND_COLOUR = "#2ca02c"
_UNIT_COLOUR = "#444444"

#: The ``gid`` of the artists a caller or a test may look for.
GID_RHO_ONE = "rho=1"
GID_WEAK_BAND = "weak-coupling-band"


# --------------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------------

def _frequencies(value: Any, name: str = "frequencies") -> np.ndarray:
    """A 1-D, finite, strictly increasing array of frequencies (Hz), at least one point."""
    f = real_array(value, name, unit="Hz")
    if f.ndim != 1 or f.size == 0:
        raise InputError(f"{name}: expected a non-empty 1-D array of frequencies in Hz, got shape {f.shape}")
    if f.size > 1 and not (np.diff(f) > 0).all():
        raise InputError(f"{name}: expected strictly increasing frequencies")
    return f


def _real_curve(value: Any, name: str, n: int) -> np.ndarray:
    return real_array(value, name, (n,))


def _complex_curve(value: Any, name: str, n: int) -> np.ndarray:
    return complex_array(value, name, (n,))


def _plain(text: str) -> str:
    """User text (names, titles) shown as written: a ``$`` would start matplotlib's mathtext,
    and a name such as ``seat $\\frac{a$`` would fail to draw."""
    return text.replace("$", r"\$")


def _labels(value: Any, name: str, count: int) -> List[str]:
    """``count`` label strings, as plain text (see :func:`_plain`)."""
    if isinstance(value, str) or not isinstance(value, Sequence) or len(value) != count:
        raise InputError(f"{name}: expected {count} label strings, got {value!r}")
    if not all(isinstance(v, str) for v in value):
        raise InputError(f"{name}: expected label strings, got {value!r}")
    return [_plain(v) for v in value]


def _case(array: np.ndarray, case: Optional[int], name: str) -> np.ndarray:
    """One load case of a response array whose trailing axis may be the load case."""
    if case is None:
        return array
    if isinstance(case, (bool, np.bool_)) or not isinstance(case, (int, np.integer)):
        raise InputError(f"case: expected a load-case index, got {case!r}")
    if not -array.shape[-1] <= case < array.shape[-1]:
        raise InputError(f"case: {case} out of range for {array.shape[-1]} load cases of {name}")
    return array[..., case]


# --------------------------------------------------------------------------------------------
# Weak-coupling bands (numpy only)
# --------------------------------------------------------------------------------------------

def weak_coupling_bands(frequencies: Any, rho: Any, threshold: float = 1.0) -> List[Tuple[float, float]]:
    """The frequency intervals where ρ(D) < ``threshold`` (1: weak coupling, Neumann series converges).

    ρ is taken as the piecewise-linear interpolant of its samples: each band starts and ends where
    that interpolant crosses ``threshold``, i.e. between consecutive grid points ``f_i``, ``f_i+1``
    with ``ρ_i`` and ``ρ_i+1`` on either side the crossing is
    ``f_i + (threshold − ρ_i) / (ρ_i+1 − ρ_i) · (f_i+1 − f_i)``. A band that reaches the end of
    the sweep is closed at the first or last frequency (it may extend beyond; nothing is known
    there). A point where ρ equals the threshold exactly is not weak: it ends one band and may
    start the next (the two share that frequency). A single frequency with ρ < threshold gives
    a band around it (of width zero on a one-point sweep).

    Parameters
    ----------
    frequencies : array (F,)
        Strictly increasing, Hz.
    rho : array (F,)
        Spectral radius at each frequency (finite).
    threshold : float, default 1

    Returns
    -------
    list of (f_lo, f_hi)
        In increasing order, Hz; empty when ρ ≥ threshold everywhere.

    Examples
    --------
    >>> weak_coupling_bands([0.0, 5.0, 15.0, 20.0], [0.0, 0.5, 1.5, 2.0])
    [(0.0, 10.0)]
    """
    f = _frequencies(frequencies)
    r = _real_curve(rho, "rho", f.size)
    t = _threshold(threshold)
    weak = r < t
    if not weak.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], weak.astype(np.int8), [0]])))
    bands = []
    for first, stop in zip(edges[::2], edges[1::2]):
        last = stop - 1
        lo = f[0] if first == 0 else _crossing(f, r, first - 1, t)
        hi = f[-1] if last == f.size - 1 else _crossing(f, r, last, t)
        bands.append((float(lo), float(hi)))
    return bands


def _crossing(f: np.ndarray, r: np.ndarray, i: int, t: float) -> float:
    """Where the line through (f_i, ρ_i), (f_i+1, ρ_i+1) meets ρ = t (one side < t, the other ≥ t)."""
    s = (t - r[i]) / (r[i + 1] - r[i])
    return float(f[i] + min(max(s, 0.0), 1.0) * (f[i + 1] - f[i]))


def method_bands(frequencies: Any, rho: Any, weak: str, strong: str,
                 threshold: float = 1.0) -> List[Tuple[float, float, str]]:
    """The sweep cut into bands of weak and strong coupling, each with the method used there, at
    the resolution of the frequency grid: the rows of the report's "method used per frequency
    band" table.

    Returns ``(f_lo, f_hi, weak)`` where ρ < ``threshold`` and ``(f_lo, f_hi, strong)`` where
    ρ ≥ ``threshold``, alternating, covering ``[frequencies[0], frequencies[-1]]`` in order
    (each band's ``f_hi`` is the next one's ``f_lo``). ``weak`` and ``strong`` are free texts
    (e.g. ``"second_order (ρ < 1)"`` and ``"exact"``).

    A band ends where the piecewise-linear interpolant of ρ crosses the threshold, as in
    :func:`weak_coupling_bands`. ρ is only known at the grid frequencies, so a band narrower than
    the local step (the width of the grid interval that holds its middle; it varies along a
    log grid) is not resolved, and is merged so that none is left:

    - a weak band narrower than the step (ρ just below the threshold at a frequency or two) joins
      its strong neighbours: the strong-coupling method is valid there too;
    - a strong band narrower than the step (ρ at or just above the threshold at a frequency or
      two) is widened to the nearest grid frequencies on either side, where ρ < threshold was
      computed; the weak neighbours give up that much, and one left narrower than a step joins
      the strong band in turn. The weak-coupling method is thus never given over a grid
      frequency where ρ ≥ threshold.

    Each edge is then rounded to the decimals that tell adjacent grid frequencies apart where it
    lies: the fewest ``d ≥ 0`` with ``10**-d`` no larger than the local step (more if the two
    grid frequencies around it, or the band's two edges, would still round alike). On a log grid
    the low edges thus get more decimals than the high ones. A one-frequency sweep has no step:
    its single band is returned as it is.

    Examples
    --------
    >>> f = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    >>> method_bands(f, [0.5, 0.5, 0.5, 0.5, 2.0, 2.0, 2.0], "series", "exact")
    [(0.0, 0.3, 'series'), (0.3, 0.6, 'exact')]

    ρ just above 1 at 0.3 Hz only: a sliver of strong coupling, widened to 0.2-0.4 Hz.

    >>> method_bands(f, [0.5, 0.5, 0.5, 1.01, 0.5, 0.5, 0.5], "series", "exact")
    [(0.0, 0.2, 'series'), (0.2, 0.4, 'exact'), (0.4, 0.6, 'series')]
    """
    if not isinstance(weak, str) or not isinstance(strong, str):
        raise InputError(f"weak, strong: expected method names (strings), got {weak!r}, {strong!r}")
    f = _frequencies(frequencies)
    r = _real_curve(rho, "rho", f.size)
    t = _threshold(threshold)
    below = r < t
    if f.size == 1:
        return [(float(f[0]), float(f[0]), weak if below[0] else strong)]

    # The runs of consecutive grid frequencies on one side of the threshold.
    starts = np.concatenate([[0], np.flatnonzero(below[1:] != below[:-1]) + 1]).tolist()
    stops = [s - 1 for s in starts[1:]] + [f.size - 1]
    bands: List[_Band] = []
    for first, last in zip(starts, stops):
        lo = float(f[0]) if first == 0 else bands[-1].hi
        hi = float(f[-1]) if last == f.size - 1 else _crossing(f, r, last, t)
        bands.append(_Band(bool(below[first]), lo, hi, first, last))

    bands = _join_narrow_weak(f, bands)
    for k, band in enumerate(bands):
        if not band.weak and band.narrow(f):
            band.lo = float(f[max(band.first - 1, 0)])
            band.hi = float(f[min(band.last + 1, f.size - 1)])
            if k > 0:
                bands[k - 1].hi = band.lo
            if k + 1 < len(bands):
                bands[k + 1].lo = band.hi
    bands = _join_narrow_weak(f, bands)

    edges = [bands[0].lo] + [band.hi for band in bands]
    decimals = [_decimals(f, x) for x in edges]
    for _ in range(_MAX_DECIMALS):
        # A band whose two edges still round alike (edges of unlike decimals, at a binary tie).
        out = [float(round(x, d)) for x, d in zip(edges, decimals)]
        alike = [k for k in range(len(bands)) if out[k] >= out[k + 1]]
        if not alike:
            break
        for k in alike:
            decimals[k] = decimals[k + 1] = min(max(decimals[k], decimals[k + 1]) + 1, _MAX_DECIMALS)
    return [(out[k], out[k + 1], weak if band.weak else strong) for k, band in enumerate(bands)]


#: The most decimals a band edge is given (frequencies in Hz).
_MAX_DECIMALS = 12


@dataclass
class _Band:
    """A band of :func:`method_bands` being formed: which side of the threshold, its edges (Hz)
    and the first and last grid frequencies in it."""

    weak: bool
    lo: float
    hi: float
    first: int
    last: int

    def narrow(self, f: np.ndarray) -> bool:
        """Narrower than the step of the grid interval that holds its middle."""
        j = _interval(f, 0.5 * (self.lo + self.hi))
        return self.hi - self.lo < f[j + 1] - f[j]


def _join_narrow_weak(f: np.ndarray, bands: List[_Band]) -> List[_Band]:
    """The bands with each narrow weak one made strong, and neighbours of one kind joined."""
    out: List[_Band] = []
    for band in bands:
        if band.weak and band.narrow(f):
            band.weak = False
        if out and out[-1].weak == band.weak:
            out[-1].hi, out[-1].last = band.hi, band.last
        else:
            out.append(band)
    return out


def _interval(f: np.ndarray, x: float) -> int:
    """The index ``j`` of the grid interval ``[f[j], f[j + 1]]`` that holds ``x`` (the last one
    for ``f[-1]``)."""
    return min(max(int(np.searchsorted(f, x, side="right")) - 1, 0), f.size - 2)


def _decimals(f: np.ndarray, x: float) -> int:
    """The decimals that tell the grid frequencies around ``x`` apart: the fewest ``d ≥ 0`` with
    ``10**-d`` no larger than their step, more while the two still round to the same value."""
    j = _interval(f, x)
    lo, hi = float(f[j]), float(f[j + 1])
    # The tolerance keeps a step of 0.1 that is 0.0999...9 in binary at one decimal.
    d = min(max(0, math.ceil(-math.log10(hi - lo) - 1e-9)), _MAX_DECIMALS)
    while round(lo, d) == round(hi, d) and d < _MAX_DECIMALS:
        d += 1
    return d


def _threshold(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not np.isfinite(value):
        raise InputError(f"threshold: expected a finite real number, got {value!r}")
    return float(value)


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------

def _new_figure(nrows: int = 1, ncols: int = 1, figsize: Optional[Tuple[float, float]] = None,
                sharex: bool = True, sharey: bool = False) -> Tuple["Figure", np.ndarray]:
    """A Figure on its own Agg canvas (no pyplot) and its axes, as a 2-D array."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize or FIGSIZE, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, sharex=sharex, sharey=sharey, squeeze=False)
    return fig, axes


def _target(ax: Optional["Axes"], **figure: Any) -> Tuple["Figure", "Axes"]:
    if ax is None:
        fig, axes = _new_figure(**figure)
        return fig, axes[0, 0]
    if not hasattr(ax, "plot") or not hasattr(ax, "figure"):
        raise InputError(f"ax: expected a matplotlib Axes, got {type(ax).__name__}")
    return ax.figure, ax


def _frequency_axis(ax: "Axes", f: np.ndarray, log: bool, label: bool = True) -> None:
    if label:
        ax.set_xlabel("frequency (Hz)")
    if log and f[0] > 0:
        ax.set_xscale("log")
    if f.size > 1:
        ax.set_xlim(f[0], f[-1])
    _grid(ax)


def _grid(ax: "Axes") -> None:
    ax.grid(True, which="major", alpha=0.35)
    ax.grid(True, which="minor", alpha=0.1)


def _shade_bands(ax: "Axes", bands: Sequence[Tuple[float, float]], label: Optional[str]) -> None:
    for i, (lo, hi) in enumerate(bands):
        ax.axvspan(lo, hi, color=_BAND_COLOUR, alpha=0.12, lw=0, gid=GID_WEAK_BAND,
                   label=label if i == 0 else None, zorder=0)


def _positive(y: np.ndarray) -> np.ndarray:
    """Amplitudes for a log axis: exact zeros become NaN (a gap) instead of a masked warning."""
    return np.where(y > 0, y, np.nan)


def spectral_radius(frequencies: Any, rho: Any, rho_condensed: Any = None, *,
                    labels: Sequence[str] = ("full basis", "condensed basis"),
                    title: Optional[str] = "Spectral radius of the coupling matrix",
                    log: bool = True, log_frequency: bool = False,
                    ax: Optional["Axes"] = None) -> "Figure":
    """ρ(D) against frequency, the ρ = 1 line and the weak-coupling bands (ρ < 1) shaded (the
    paper's figure 4).

    Parameters
    ----------
    frequencies : array (F,)
        Hz, strictly increasing.
    rho : array (F,)
        ρ(D) on the full basis; its bands (:func:`weak_coupling_bands`) are shaded.
    rho_condensed : array (F,), optional
        ρ(D) on a condensed basis, drawn dashed for comparison.
    labels : (str, str)
        Legend entries of ``rho`` and ``rho_condensed``.
    log : bool, default True
        Logarithmic ρ axis. ``log_frequency`` makes the frequency axis logarithmic.
    """
    f = _frequencies(frequencies)
    r = _real_curve(rho, "rho", f.size)
    rc = None if rho_condensed is None else _real_curve(rho_condensed, "rho_condensed", f.size)
    names = _labels(labels, "labels", 2)
    fig, a = _target(ax)
    _shade_bands(a, weak_coupling_bands(f, r), "weak coupling (ρ < 1)")
    a.plot(f, _positive(r) if log else r, color="C0", lw=1.6, label=names[0])
    if rc is not None:
        a.plot(f, _positive(rc) if log else rc, color="C1", lw=1.3, ls="--", label=names[1])
    a.axhline(1.0, color=_UNIT_COLOUR, lw=1.0, ls=":", gid=GID_RHO_ONE, label="ρ = 1")
    if log:
        a.set_yscale("log")
    a.set_ylabel("spectral radius ρ(D) (–)")
    _frequency_axis(a, f, log_frequency)
    a.legend(loc="best", fontsize="small")
    if title:
        a.set_title(_plain(title))
    return fig


def response_comparison(frequencies: Any, curves: Mapping[str, Any], *, quantity: str = "acceleration",
                        unit: str = "m/s²", title: Optional[str] = None,
                        bands: Optional[Sequence[Tuple[float, float]]] = None, log: bool = True,
                        log_frequency: bool = False, ax: Optional["Axes"] = None) -> "Figure":
    """Amplitudes ``|z|`` of several solutions of one quantity against frequency (the paper's figure 5).

    Parameters
    ----------
    frequencies : array (F,)
    curves : dict label -> complex array (F,)
        E.g. ``{"exact, full basis": a_full, "second order, condensed": a_cond}``; drawn in order
        (the first solid, the others dashed).
    quantity, unit : str
        For the axis label, ``"|acceleration| (m/s²)"``.
    bands : list of (f_lo, f_hi), optional
        Weak-coupling bands to shade (from :func:`weak_coupling_bands`).
    log : bool, default True
        Logarithmic amplitude axis.
    """
    f = _frequencies(frequencies)
    if not isinstance(curves, Mapping) or not curves:
        raise InputError(f"curves: expected a non-empty dict of label -> complex array, got {type(curves).__name__}")
    data = {}
    for label, z in curves.items():
        if not isinstance(label, str):
            raise InputError(f"curves: labels must be strings, got {label!r}")
        data[label] = _complex_curve(z, f"curves[{label!r}]", f.size)
    fig, a = _target(ax)
    if bands:
        _shade_bands(a, _band_list(bands), "weak coupling (ρ < 1)")
    for i, (label, z) in enumerate(data.items()):
        y = np.abs(z)
        a.plot(f, _positive(y) if log else y, lw=1.6 if i == 0 else 1.2, ls="-" if i == 0 else "--",
               color=f"C{i}", label=_plain(label))
    if log:
        a.set_yscale("log")
    a.set_ylabel(f"|{quantity}| ({unit})")
    _frequency_axis(a, f, log_frequency)
    a.legend(loc="best", fontsize="small")
    if title:
        a.set_title(_plain(title))
    return fig


def _band_list(bands: Any) -> List[Tuple[float, float]]:
    try:
        arr = np.asarray(bands, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"bands: expected a list of (f_lo, f_hi) pairs in Hz ({exc})") from None
    if arr.ndim != 2 or arr.shape[1] != 2 or not np.isfinite(arr).all() or (arr[:, 1] < arr[:, 0]).any():
        raise InputError(f"bands: expected (f_lo, f_hi) pairs with f_lo <= f_hi, in Hz; got {bands!r}")
    return [(float(lo), float(hi)) for lo, hi in arr]


def amplitude_phase(frequencies: Any, reference: Any, approximation: Any, *,
                    labels: Sequence[str] = ("complete calculation", "diagonal approximation"),
                    quantity: str = "acceleration", unit: str = "m/s²", title: Optional[str] = None,
                    log: bool = True, log_frequency: bool = False, unwrap: bool = False) -> "Figure":
    """Amplitude and phase (two stacked axes) of an approximation against a reference (the
    paper's figure 6).

    The phase is ``angle(z)`` in degrees, in (−180°, 180°] (``unwrap=True``: continuous, by
    ``numpy.unwrap``).
    """
    f = _frequencies(frequencies)
    ref = _complex_curve(reference, "reference", f.size)
    app = _complex_curve(approximation, "approximation", f.size)
    names = _labels(labels, "labels", 2)
    fig, axes = _new_figure(2, 1, figsize=(FIGSIZE[0], FIGSIZE[1] * 1.45))
    amp, ph = axes[0, 0], axes[1, 0]
    for z, name, style in ((ref, names[0], dict(color="C0", lw=1.6)),
                           (app, names[1], dict(color="C3", lw=1.2, ls="--"))):
        y = np.abs(z)
        amp.plot(f, _positive(y) if log else y, label=name, **style)
        angle = np.angle(z)
        ph.plot(f, np.degrees(np.unwrap(angle) if unwrap else angle), label=name, **style)
    if log:
        amp.set_yscale("log")
    amp.set_ylabel(f"|{quantity}| ({unit})")
    ph.set_ylabel("phase (°)")
    if not unwrap:
        ph.set_ylim(-180, 180)
        ph.set_yticks([-180, -90, 0, 90, 180])
    _frequency_axis(ph, f, log_frequency)
    _grid(amp)
    amp.legend(loc="best", fontsize="small")
    if title:
        amp.set_title(_plain(title))
    return fig


def mount_forces(response: "Response", names: Optional[Sequence[str]] = None, *, local: bool = False,
                 case: Optional[int] = None, title: Optional[str] = None, log: bool = True,
                 log_frequency: bool = False) -> "Figure":
    """Force amplitude of each mount on the chassis (N), one axes per mount, three directions.

    ``local=False``: global x, y, z (``Response.mount_forces``); ``local=True``: the mount's
    u, v, w axes (:meth:`ptcoupling.Response.mount_forces_local`). ``names``: one title per mount (e.g.
    ``[m.name for m in mounts]``), default "mount 1", "mount 2", ... ``case``: the load case of a
    :meth:`ptcoupling.CoupledModel.load_cases` response (required there).
    """
    f = _frequencies(getattr(response, "frequencies", None), "response.frequencies")
    forces = np.asarray(response.mount_forces_local() if local else response.mount_forces)
    forces = _case(forces, case, "response.mount_forces") if forces.ndim == 4 else forces
    if forces.ndim != 3 or forces.shape[0] != f.size or forces.shape[2] != 3:
        hint = "; pass case= to pick a load case" if forces.ndim == 4 else ""
        raise InputError(f"response.mount_forces: expected shape ({f.size}, Nm, 3), got {forces.shape}{hint}")
    n_mounts = forces.shape[1]
    if n_mounts == 0:
        raise InputError("response.mount_forces: the response has no mounts")
    titles = [f"mount {i + 1}" for i in range(n_mounts)] if names is None else _labels(names, "names", n_mounts)
    ncols = 1 if n_mounts == 1 else 2
    nrows = (n_mounts + ncols - 1) // ncols
    fig, axes = _new_figure(nrows, ncols, figsize=(FIGSIZE[0] * (1.0 if ncols == 1 else 1.35),
                                                   2.6 * nrows + 0.6), sharey=True)
    directions = ("u", "v", "w") if local else ("x", "y", "z")
    for m in range(n_mounts):
        a = axes[m // ncols, m % ncols]
        for d in range(3):
            y = np.abs(forces[:, m, d])
            a.plot(f, _positive(y) if log else y, color=f"C{d}", lw=1.2, label=f"F{directions[d]}")
        if log:
            a.set_yscale("log")
        a.set_title(titles[m], fontsize="medium")
        if m % ncols == 0:
            a.set_ylabel("|force| (N)")
        _frequency_axis(a, f, log_frequency, label=m + ncols >= n_mounts)
        a.legend(loc="best", fontsize="x-small")
    for m in range(n_mounts, nrows * ncols):       # an odd count: the empty slot goes, the axes
        axes[m // ncols, m % ncols].set_visible(False)      # above it shows its frequencies
        axes[m // ncols - 1, m % ncols].xaxis.set_tick_params(labelbottom=True)
    fig.suptitle(_plain(title) if title else f"Mount forces on the chassis ({'local u, v, w' if local else 'global x, y, z'} axes)")
    return fig


def powertrain_response(response: "Response", *, case: Optional[int] = None, title: Optional[str] = None,
                        log: bool = True, log_frequency: bool = False) -> "Figure":
    """Amplitudes of the powertrain CG motion: translations x, y, z (m) and rotations (rad)."""
    f = _frequencies(getattr(response, "frequencies", None), "response.frequencies")
    q = np.asarray(response.powertrain)
    q = _case(q, case, "response.powertrain") if q.ndim == 3 else q
    if q.shape != (f.size, 6):
        hint = "; pass case= to pick a load case" if q.ndim == 3 else ""
        raise InputError(f"response.powertrain: expected shape ({f.size}, 6), got {q.shape}{hint}")
    fig, axes = _new_figure(2, 1, figsize=(FIGSIZE[0], FIGSIZE[1] * 1.45))
    for a, cols, names, unit, what in ((axes[0, 0], range(3), ("x", "y", "z"), "m", "translation"),
                                       (axes[1, 0], range(3, 6), ("θx", "θy", "θz"), "rad", "rotation")):
        for i, (c, name) in enumerate(zip(cols, names)):
            y = np.abs(q[:, c])
            a.plot(f, _positive(y) if log else y, color=f"C{i}", lw=1.2, label=name)
        if log:
            a.set_yscale("log")
        a.set_ylabel(f"|{what}| ({unit})")
        _grid(a)
        a.legend(loc="best", fontsize="small")
    _frequency_axis(axes[1, 0], f, log_frequency)
    axes[0, 0].set_title(_plain(title) if title else "Powertrain motion at the centre of gravity")
    return fig


# --------------------------------------------------------------------------------------------
# The mount system
# --------------------------------------------------------------------------------------------

def _rigid_body_modes(modes: Any) -> "RigidBodyModes":
    from .mounting import RigidBodyModes
    if not isinstance(modes, RigidBodyModes):
        raise InputError(f"modes: expected a ptcoupling.mounting.RigidBodyModes, got {type(modes).__name__}")
    return modes


def kinetic_energy(modes: "RigidBodyModes", *, title: Optional[str] = None,
                   ax: Optional["Axes"] = None) -> "Figure":
    """Heat map of the kinetic energy distribution (percent) of the six rigid-body modes.

    Rows: the DOF of the modes' frame; columns: the modes, labelled by frequency (Hz) and
    dominant DOF; each cell shows its percentage.
    """
    modes = _rigid_body_modes(modes)
    fig, a = _target(ax, figsize=(FIGSIZE[0], FIGSIZE[1] * 1.15), sharex=False)
    energy = np.clip(modes.energy, 0.0, 100.0)
    image = a.imshow(energy, cmap="Blues", vmin=0.0, vmax=100.0, aspect="auto")
    for k in range(energy.shape[0]):
        for r in range(energy.shape[1]):
            value = modes.energy[k, r]
            a.text(r, k, f"{value:.1f}", ha="center", va="center", fontsize="small",
                   color="white" if value > 55 else "black")
    a.set_xticks(range(modes.frequencies.size))
    a.set_xticklabels([f"{f:.2f} Hz\n{d}" for f, d in zip(modes.frequencies, modes.dominant)], fontsize="small")
    a.set_yticks(range(len(modes.dof_names)))
    a.set_yticklabels(modes.dof_names)
    a.set_xlabel("mode")
    a.set_ylabel(f"DOF ({modes.frame_name} frame)")
    fig.colorbar(image, ax=a, label="kinetic energy (%)")
    a.set_title(_plain(title) if title else "Kinetic energy distribution of the rigid-body modes")
    return fig


def _spectrum_objective(objective: Any) -> Any:
    """The first term of an objective that has a response spectrum (a band or run-up level)."""
    if hasattr(objective, "spectrum"):
        return objective
    for term in [o for _, o in getattr(objective, "terms", ())] + list(getattr(objective, "objectives", ())):
        found = _spectrum_objective(term)
        if found is not None:
            return found
    return None


def tolerance_envelope(envelope: Any, nominal: Any = None, limit: Optional[float] = None, *,
                       title: Optional[str] = None, ax: Any = None) -> "Figure":
    """A design sweep's envelope (:func:`ptcoupling.sweep.envelope`): the P5-P95 band (or the
    outermost percentiles given) shaded, the median, the nominal design's level and a limit line.

    Parameters
    ----------
    envelope : xarray.DataArray
        Dims (percentile, frequency).
    nominal : array_like, shape (F,), optional
        The nominal design's level.
    limit : float, optional
        A level drawn as a horizontal line.
    """
    f = _frequencies(np.asarray(envelope["frequency"].values))
    p = np.asarray(envelope["percentile"].values, dtype=float)
    values = np.asarray(envelope.values, dtype=float)
    if values.shape != (p.size, f.size) or p.size < 2:
        raise InputError("envelope: expected a DataArray (percentile, frequency) with at least two percentiles")
    fig, ax = _target(ax)
    lo, hi = int(np.argmin(p)), int(np.argmax(p))
    ax.fill_between(f, _positive(values[lo]), _positive(values[hi]), alpha=0.3, label=f"P{p[lo]:g}-P{p[hi]:g}")
    mid = int(np.argmin(np.abs(p - 50.0)))
    ax.semilogy(f, _positive(values[mid]), lw=1.2, label=f"P{p[mid]:g}")
    if nominal is not None:
        ax.semilogy(f, _positive(_real_curve(nominal, "nominal", f.size)), "k--", lw=1, label="nominal")
    if limit is not None:
        ax.axhline(float(limit), color="tab:red", lw=1, label=f"limit {float(limit):g}")
    ax.set_yscale("log")
    _frequency_axis(ax, f, log=False)
    ax.set_ylabel(_plain(str(envelope.name or "level")))
    ax.set_title(_plain(title or f"envelope of {envelope.name}"), fontsize="medium")
    ax.legend(fontsize="small")
    _grid(ax)
    return fig


def sensitivity_ranking(ranking: Sequence[Tuple[str, float]], *, title: Optional[str] = None,
                        ax: Any = None) -> "Figure":
    """The variables' ranking of :func:`ptcoupling.sweep.ranking` as horizontal bars (rank
    correlation with the metric, most influential on top)."""
    if not ranking:
        raise InputError("ranking: expected at least one (variable, correlation) pair")
    names = [_plain(str(n)) for n, _ in ranking]
    rho = np.array([float(r) for _, r in ranking])
    fig, ax = _target(ax)
    y = np.arange(len(names))[::-1]
    ax.barh(y, rho, color=np.where(rho >= 0, "tab:blue", "tab:orange"))
    ax.set_yticks(y)
    ax.set_yticklabels(names, fontsize="small")
    ax.set_xlim(-1.0, 1.0)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel("Spearman rank correlation with the metric")
    ax.set_title(_plain(title or "variables ranked by influence"), fontsize="medium")
    _grid(ax)
    return fig


def design_result(result: Any, *, ax: Any = None) -> "Figure":
    """An optimisation's outcome (:class:`ptcoupling.optimization.DesignResult`): the objective
    over the evaluations; the objective's response (its spectrum over frequency or speed) before
    and after; the grounded rigid-body modes' decoupling (the largest kinetic-energy share of
    each mode, global frame) before and after. ``ax``: a sequence of three axes, optional."""
    from .mounting import grounded_modes

    if ax is None:
        fig, axes = _new_figure(1, 3, figsize=(FIGSIZE[0] * 2.0, FIGSIZE[1]), sharex=False)
        a_hist, a_resp, a_ked = axes[0]
    else:
        if len(ax) != 3:
            raise InputError("ax: expected three matplotlib Axes")
        a_hist, a_resp, a_ked = ax
        fig = a_hist.figure
    values = np.array([e.objective for e in result.history])
    a_hist.plot(np.arange(1, values.size + 1), values, marker=".", lw=1)
    a_hist.set_xlabel("evaluation")
    a_hist.set_ylabel("objective")
    a_hist.set_title(_plain(f"{result.method}: {result.objective_before:.4g} -> {result.objective_after:.4g}"),
                     fontsize="medium")
    _grid(a_hist)
    band = _spectrum_objective(result.objective)
    if band is not None:
        space = result.space
        before = band.spectrum(band.response(space, result.x0))
        after = band.spectrum(band.response(space, result.x))
        run_up = hasattr(band, "rpm")
        axis = band.rpm if run_up else band.frequencies
        a_resp.semilogy(axis, _positive(before), label="start")
        a_resp.semilogy(axis, _positive(after), label="optimum")
        a_resp.set_xlabel("engine speed (rpm)" if run_up else "frequency (Hz)")
        a_resp.set_ylabel(_plain(band.axis_label))
        a_resp.set_title(_plain(band.label), fontsize="small")
        a_resp.legend(fontsize="small")
        _grid(a_resp)
    else:
        a_resp.set_axis_off()
    space = result.space
    pt = space.base_model.powertrain
    modes = [grounded_modes(pt, space.mounts(x)) for x in (result.x0, result.x)]
    width = 0.38
    idx = np.arange(6)
    for shift, (m, name) in zip((-width / 2, width / 2), zip(modes, ("start", "optimum"))):
        a_ked.bar(idx + shift, m.decoupling, width, label=name)
    a_ked.set_xticks(idx)
    a_ked.set_xticklabels([f"{b:.1f} Hz {db}\n{a:.1f} Hz {da}" for b, a, db, da in
                           zip(modes[0].frequencies, modes[1].frequencies, modes[0].dominant, modes[1].dominant)],
                          fontsize="xx-small", rotation=30, ha="right")
    a_ked.set_ylim(0, 119)
    a_ked.set_ylabel("decoupling (%)")
    a_ked.set_title("Grounded modes in ascending order (start above, optimum below):\nlargest kinetic-energy share",
                    fontsize="small")
    a_ked.legend(fontsize="small", loc="upper center", ncol=2)
    _grid(a_ked)
    return fig


#: The ``gid`` of the isolation-limit band in :func:`mount_system_frequencies`.
GID_ISOLATION = "isolation-limit"


def idle_firing_frequency(idle_rpm: float, cylinders: int, strokes: int = 4) -> float:
    """The firing frequency at idle (Hz): ``rpm / 60 × cylinders × 2 / strokes``."""
    return float(idle_rpm) / 60.0 * int(cylinders) * 2.0 / int(strokes)


def mount_system_frequencies(grounded: "RigidBodyModes", coupled: Any = None, *, idle_rpm: Optional[float] = None,
                             cylinders: Optional[int] = None, strokes: int = 4, title: Optional[str] = None,
                             ax: Optional["Axes"] = None) -> "Figure":
    """The six grounded rigid-body frequencies and, with ``coupled`` (a
    :class:`~ptcoupling.mounting.CoupledModes`), the coupled modes each one matches, against
    the idle firing frequency and its isolation limit ``f_idle / √2`` (given ``idle_rpm`` and
    ``cylinders``): above that limit a mount transmits more than it isolates.
    """
    grounded = _rigid_body_modes(grounded)
    fig, a = _target(ax, sharex=False)
    y = np.arange(grounded.frequencies.size)
    a.scatter(grounded.frequencies, y, marker="o", s=42, color="C0", label="grounded chassis", zorder=3)
    top = float(grounded.frequencies.max())
    if coupled is not None:
        match = getattr(coupled, "grounded_match", None)
        if match is None:
            raise InputError(f"coupled: expected a ptcoupling.mounting.CoupledModes, got {type(coupled).__name__}")
        a.scatter(match.frequencies, y, marker="x", s=52, color="C3", label="flexible chassis (matched mode)", zorder=3)
        for yi, f0, f1 in zip(y, grounded.frequencies, match.frequencies):
            a.plot([f0, f1], [yi, yi], color="0.6", lw=0.8, zorder=2)
        top = max(top, float(match.frequencies.max()))
    if (idle_rpm is None) != (cylinders is None):
        raise InputError("idle_rpm, cylinders: give both (the idle firing frequency needs both) or neither")
    if idle_rpm is not None:
        if not isinstance(idle_rpm, (int, float, np.integer, np.floating)) or not idle_rpm > 0:
            raise InputError(f"idle_rpm: expected a positive speed in rpm, got {idle_rpm!r}")
        if isinstance(cylinders, bool) or not isinstance(cylinders, (int, np.integer)) or cylinders < 1:
            raise InputError(f"cylinders: expected a positive integer, got {cylinders!r}")
        if strokes not in (2, 4):
            raise InputError(f"strokes: expected 2 or 4, got {strokes!r}")
        firing = idle_firing_frequency(idle_rpm, cylinders, strokes)
        limit = firing / math.sqrt(2.0)
        top = max(top, firing)
        a.axvspan(limit, 1.1 * top, color="C1", alpha=0.15, lw=0, gid=GID_ISOLATION,
                  label=f"above f_idle/√2 = {limit:.1f} Hz: a mode there amplifies at idle")
        a.axvline(firing, color="C1", lw=1.2, label=f"idle firing {firing:.1f} Hz")
    a.set_yticks(y)
    a.set_yticklabels([f"{r + 1}: {d}" for r, d in enumerate(grounded.dominant)])
    a.set_xlim(0.0, 1.1 * top)
    a.set_xlabel("frequency (Hz)")
    _grid(a)
    a.legend(loc="lower right", fontsize="x-small")
    a.set_title(_plain(title) if title else "Rigid-body modes of the mount system")
    return fig


def mount_layout(powertrain: Any, mounts: Sequence[Any], *, crank_axis: Any = None, elastic_centre: Any = None,
                 names: Optional[Sequence[str]] = None, title: Optional[str] = None) -> "Figure":
    """The powertrain's CG, its mounts, the torque roll axis (given ``crank_axis``) and the
    elastic centre (given, or computed) in three orthographic views: top (x-y), side (x-z) and
    front (y-z), global coordinates in m.
    """
    from . import mounting

    powertrain = mounting._powertrain(powertrain)
    mounts = mounting._mounts(mounts)
    points = np.array([m.position for m in mounts])
    labels = [m.name or f"mount {i + 1}" for i, m in enumerate(mounts)] if names is None \
        else _labels(names, "names", len(mounts))
    centre = mounting.elastic_centre(mounts) if elastic_centre is None \
        else real_array(elastic_centre, "elastic_centre", (3,), unit="m")
    tra = None if crank_axis is None else mounting.torque_roll_axis(powertrain, crank_axis)
    everything = np.vstack([points, powertrain.cg, centre])
    span = float(np.ptp(everything, axis=0).max()) or 1.0
    fig, axes = _new_figure(1, 3, figsize=(FIGSIZE[0] * 1.6, FIGSIZE[1]), sharex=False)
    for a, (i, j), view in zip(axes[0], ((0, 1), (0, 2), (1, 2)), ("top (x-y)", "side (x-z)", "front (y-z)")):
        a.scatter(points[:, i], points[:, j], marker="^", s=46, color="C0", label="mounts", zorder=3)
        for p, text in zip(points, labels):
            a.annotate(text, (p[i], p[j]), textcoords="offset points", xytext=(4, 4), fontsize="x-small")
        a.scatter([powertrain.cg[i]], [powertrain.cg[j]], marker="o", s=60, color="k", label="CG", zorder=4)
        a.scatter([centre[i]], [centre[j]], marker="s", s=40, facecolor="none", edgecolor="C2",
                  label="elastic centre", zorder=4)
        if tra is not None:
            ends = powertrain.cg[None, :] + np.outer([-0.6 * span, 0.6 * span], tra)
            a.plot(ends[:, i], ends[:, j], color="C3", lw=1.2, label="torque roll axis")
        a.set_aspect("equal", adjustable="datalim")
        a.set_xlabel(f"{'xyz'[i]} (m)")
        a.set_ylabel(f"{'xyz'[j]} (m)")
        a.set_title(view, fontsize="medium")
        _grid(a)
    axes[0, 0].legend(loc="best", fontsize="x-small")
    fig.suptitle(_plain(title) if title else "Powertrain, mounts, torque roll axis and elastic centre")
    return fig


# --------------------------------------------------------------------------------------------
# Engine run-ups
# --------------------------------------------------------------------------------------------

def _run_up(value: Any) -> "RunUp":
    from .engine import RunUp
    if not isinstance(value, RunUp):
        raise InputError(f"run_up: expected a ptcoupling.RunUp, got {type(value).__name__}")
    return value


def _level_label(quantity: str, unit: str, reference: Optional[float]) -> str:
    return f"{quantity} (dB re {reference:g} {unit})" if reference else f"{quantity} rms ({unit})"


def order_cuts(run_up: "RunUp", orders: Optional[Sequence[float]] = None, *, output: int = 0,
               quantity: str = "acceleration", reference: Optional[float] = None, overall: bool = True,
               title: Optional[str] = None, ax: Optional["Axes"] = None) -> "Figure":
    """Order cuts (RMS) of one output against rpm, and the overall level; ``reference`` (in the
    quantity's SI unit) gives levels in dB re it (``20 log10(x / reference)``), else linear on a
    log axis. ``orders``: the orders to draw (default: all of the run-up's)."""
    ru = _run_up(run_up)
    if orders is None:
        chosen = list(ru.orders)
    else:
        values = real_array(orders, "orders")
        if values.ndim != 1:
            raise InputError("orders: expected a sequence of orders, e.g. [3.0, 6.0]")
        chosen = [float(o) for o in values]
    if reference is not None:
        from ._validate import real_scalar
        reference = real_scalar(reference, "reference", positive=True)
    fig, a = _target(ax, sharex=False)
    unit = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s²"}.get(quantity, "")

    def level(x: np.ndarray) -> np.ndarray:
        return 20 * np.log10(np.maximum(x, 1e-300) / reference) if reference else _positive(x)

    for i, o in enumerate(chosen):
        a.plot(ru.rpm, level(ru.order_cut(o, output, quantity)), lw=1.1, color=f"C{i % 10}", label=f"order {o:g}")
    if overall:
        a.plot(ru.rpm, level(ru.overall(output, quantity)), lw=2.0, color="k", label="overall")
    if not reference:
        a.set_yscale("log")
    a.set_xlabel("engine speed (rpm)")
    a.set_ylabel(_level_label(quantity, unit, reference))
    _grid(a)
    a.legend(loc="best", fontsize="x-small", ncol=2)
    node, comp = ru.output_labels[output]
    a.set_title(_plain(title) if title else f"Order cuts, node {node} component {comp}")
    return fig


def run_up_colormap(run_up: "RunUp", *, output: int = 0, quantity: str = "acceleration",
                    title: Optional[str] = None, ax: Optional["Axes"] = None) -> "Figure":
    """The rpm × frequency map of one output: each order's line carries its RMS level (log
    colour scale)."""
    from matplotlib.colors import LogNorm

    ru = _run_up(run_up)
    fig, a = _target(ax, sharex=False)
    levels = np.stack([ru.order_cut(o, output, quantity) for o in ru.orders], axis=1)     # (R, O)
    positive = levels[levels > 0]
    if positive.size == 0:
        raise InputError("run_up: the output has no response to map")
    norm = LogNorm(vmin=max(positive.min(), positive.max() * 1e-6), vmax=positive.max())
    rpm = np.repeat(ru.rpm[:, None], ru.orders.size, axis=1)
    order = np.argsort(levels, axis=None)
    art = a.scatter(rpm.reshape(-1)[order], ru.frequencies.reshape(-1)[order], c=np.maximum(levels.reshape(-1)[order],
                    norm.vmin), norm=norm, cmap="viridis", s=6, marker="s", lw=0)
    unit = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s²"}.get(quantity, "")
    fig.colorbar(art, ax=a, label=f"{quantity} rms ({unit})")
    a.set_xlabel("engine speed (rpm)")
    a.set_ylabel("frequency (Hz)")
    _grid(a)
    node, comp = ru.output_labels[output]
    a.set_title(_plain(title) if title else f"Run-up colormap, node {node} component {comp}")
    return fig


#: The ``gid`` of the critical-speed marks of :func:`campbell`.
GID_CRITICAL = "critical-speed"


def campbell(diagram: Any, *, title: Optional[str] = None, ax: Optional["Axes"] = None) -> "Figure":
    """The Campbell diagram: the order lines ``f = n rpm / 60``, the natural frequencies as
    horizontal lines, and the critical speeds (their crossings inside the speed range) marked."""
    from .engine import Campbell
    if not isinstance(diagram, Campbell):
        raise InputError(f"diagram: expected a ptcoupling.engine.Campbell, got {type(diagram).__name__}")
    fig, a = _target(ax, sharex=False)
    rpm = np.array([diagram.rpm.min(), diagram.rpm.max()])
    top = max(float(diagram.orders.max()) * rpm[1] / 60.0, 1e-9)
    for fr in diagram.natural_frequencies:
        if fr <= top:
            a.axhline(fr, color="0.75", lw=0.7, zorder=1)
    for o in diagram.orders:
        a.plot(rpm, o * rpm / 60.0, color="C0", lw=0.8, zorder=2)
        a.annotate(f"{o:g}", (rpm[1], o * rpm[1] / 60.0), fontsize="xx-small", xytext=(2, 0),
                   textcoords="offset points", va="center")
    if diagram.critical.size:
        a.scatter(diagram.critical[:, 2], diagram.critical[:, 1], s=14, color="C3", zorder=3, gid=GID_CRITICAL,
                  label="critical speed")
        a.legend(loc="upper left", fontsize="x-small")
    a.set_xlim(rpm[0], rpm[1])
    a.set_ylim(0.0, top)
    a.set_xlabel("engine speed (rpm)")
    a.set_ylabel("frequency (Hz)")
    _grid(a)
    a.set_title(_plain(title) if title else "Campbell diagram: orders and coupled natural frequencies")
    return fig


# --------------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------------

def _check_figure(fig: Any) -> None:
    if not hasattr(fig, "savefig"):
        raise InputError(f"fig: expected a matplotlib Figure, got {type(fig).__name__}")


def _check_dpi(dpi: Any) -> float:
    if isinstance(dpi, bool) or not isinstance(dpi, (int, float, np.integer, np.floating)) \
            or not np.isfinite(dpi) or dpi <= 0:
        raise InputError(f"dpi: expected a positive number of dots per inch, got {dpi!r}")
    return float(dpi)


def save(fig: "Figure", path: Any, dpi: float = 150) -> Path:
    """Write ``fig`` to ``path``; the format follows the suffix (.png, .svg, .pdf, ...). Returns the path.

    The image is exactly ``fig.get_size_inches() * dpi`` pixels (no tight cropping).
    """
    _check_figure(fig)
    dpi = _check_dpi(dpi)
    if not isinstance(path, (str, os.PathLike)):
        raise InputError(f"path: expected a file path, got {type(path).__name__}")
    out = Path(path)
    if not out.suffix:
        raise InputError(f"path: needs a suffix naming the format (.png, .svg, .pdf), got {str(out)!r}")
    with replaced_atomically(out) as tmp:
        fig.savefig(tmp, dpi=dpi, format=out.suffix[1:].lower())
    return out


def to_png_bytes(fig: "Figure", dpi: float = DPI) -> bytes:
    """``fig`` as PNG bytes, ``fig.get_size_inches() * dpi`` pixels (for embedding in a report)."""
    _check_figure(fig)
    dpi = _check_dpi(dpi)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    return buffer.getvalue()
