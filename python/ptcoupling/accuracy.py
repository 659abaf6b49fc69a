"""How far a modal solution is from the whole FE model's: the accuracy budget of a set of bases.

A truncated modal basis misses the modes above its cut-off; residual vectors and a higher
cut-off bring them back, condensation (:meth:`ptcoupling.ModalBasis.select`) drops more. The
budget puts numbers on each choice at once: for every basis, the relative error of the
output against the direct FE solution (:func:`ptcoupling.fe.direct_response`) at the check
frequencies (median, 95th percentile, maximum), the error of the 1/3-octave band levels in
dB, and ρ(D) of the basis against that of a reference basis.

:func:`third_octave_levels` gives the band levels; :func:`accuracy_budget` the rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, List, Optional, Sequence, Tuple

import numpy as np

from .errors import InputError
from ._validate import real_array

__all__ = ["BudgetRow", "accuracy_budget", "third_octave_levels"]

#: ρ(D) of a basis is compared with the reference basis's where the latter exceeds this: the
#: coupling is then strong enough that the approximations' choice depends on it.
RHO_COMPARED_ABOVE = 0.5


def third_octave_levels(frequencies: Any, amplitude: Any) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Levels of ``amplitude`` in the 1/3-octave bands (base-10 series) its frequencies fall in.

    The band of centre ``f_c = 1000 · 10^(k/10)`` Hz spans ``f_c · 10^(±1/20)``; its level is
    ``10 log10 Σ |a(f)|²`` over the frequencies in it (dB re 1 of the amplitude's unit): the
    energy sum a spectrum analyser forms, here on whatever frequency grid is given.

    Parameters
    ----------
    frequencies : array_like, shape (F,)
        Hz, > 0.
    amplitude : array_like, shape (F,) or (F, k), real or complex

    Returns
    -------
    centres : ndarray (b,)
        Exact base-10 centres (Hz; 19.95 for the nominal 20) of the bands holding at least one
        frequency.
    levels : ndarray (b,) or (b, k)
        dB; ``-inf`` for a band whose amplitudes are all zero.
    counts : ndarray (b,) of int
        How many frequencies each band holds.

    Examples
    --------
    >>> import numpy as np, ptcoupling as ptc
    >>> c, L, n = ptc.accuracy.third_octave_levels([9.0, 10.0, 11.0, 20.0], [1.0, 1.0, 1.0, 10.0])
    >>> c.round(3).tolist(), L.round(3).tolist(), n.tolist()
    ([10.0, 19.953], [4.771, 20.0], [3, 1])
    """
    f = real_array(frequencies, "frequencies", (None,), unit="Hz")
    if f.size == 0 or (f <= 0).any():
        raise InputError("frequencies: expected at least one frequency, all > 0 Hz")
    a = np.asarray(amplitude)
    if a.shape[:1] != f.shape or a.ndim > 2:
        raise InputError(f"amplitude: expected shape ({f.size},) or ({f.size}, k), got {a.shape}")
    if not np.isfinite(a).all():
        raise InputError("amplitude: expected finite values")
    band = np.round(10.0 * np.log10(f / 1000.0)).astype(np.int64)
    ids, inverse, counts = np.unique(band, return_inverse=True, return_counts=True)
    power = np.abs(a) ** 2
    total = np.zeros((ids.size,) + power.shape[1:])
    np.add.at(total, inverse.reshape(-1), power)
    with np.errstate(divide="ignore"):
        levels = 10.0 * np.log10(total)
    return 1000.0 * 10.0 ** (ids / 10.0), levels, counts


@dataclass(frozen=True)
class BudgetRow:
    """One basis's accuracy at one output (errors relative, levels in dB)."""

    label: str              # what the basis is
    n_modes: int            # eigenvectors
    n_residual: int         # residual vectors
    output: str
    median: float           # |z − z_direct| / |z_direct| over the check frequencies
    p95: float
    max: float
    band_db: float          # the largest |ΔL| over the 1/3-octave bands, dB
    rho_max: float          # max ρ(D) over the sweep
    rho_deviation: float    # max |ρ/ρ_ref − 1| where ρ_ref > RHO_COMPARED_ABOVE (NaN if nowhere)


def accuracy_budget(bases: Sequence[Tuple[str, Any]], response: Callable[[Any, np.ndarray], np.ndarray],
                    radius: Optional[Callable[[Any], np.ndarray]], direct_frequencies: Any, direct_outputs: Any,
                    output_names: Sequence[str]) -> List[BudgetRow]:
    """The budget rows of each basis at each output.

    Parameters
    ----------
    bases : sequence of (label, ModalBasis)
        The first is the reference of the ρ(D) comparison (the full basis).
    response : callable(basis, frequencies) -> ndarray (F, k)
        The outputs of the coupled modal solution on ``basis``.
    radius : callable(basis) -> ndarray (F_sweep,), optional
        ρ(D) of ``basis`` over the sweep; None leaves the ρ columns NaN.
    direct_frequencies : array_like, shape (F,)
        Hz, where the direct FE solution is known.
    direct_outputs : array_like, shape (F, k)
        The direct FE solution's outputs there (same quantity as ``response``). The relative
        errors of an output leave out the frequencies where its direct value is zero (NaN
        when it is zero at all of them).
    output_names : sequence of str, length k
    """
    f = real_array(direct_frequencies, "direct_frequencies", (None,), unit="Hz")
    ref = np.asarray(direct_outputs)
    if ref.ndim != 2 or ref.shape[0] != f.size or ref.shape[1] != len(output_names):
        raise InputError(f"direct_outputs: expected shape ({f.size}, {len(output_names)}), got {ref.shape}")
    _, ref_levels, _ = third_octave_levels(f, ref)
    radii = [radius(basis) if radius is not None else None for _, basis in bases]
    rho_ref = radii[0]
    rows: List[BudgetRow] = []
    for (label, basis), rho in zip(bases, radii):
        z = response(basis, f)
        scale = np.abs(ref)
        with np.errstate(invalid="ignore", divide="ignore"):
            err = np.abs(z - ref) / np.maximum(scale, 1e-300)
        _, levels, _ = third_octave_levels(f, z)
        with np.errstate(invalid="ignore"):
            band = np.abs(levels - ref_levels)
        rho_max = float(rho.max()) if rho is not None else float("nan")
        deviation = float("nan")
        if rho is not None and rho_ref is not None:
            strong = rho_ref > RHO_COMPARED_ABOVE
            if strong.any():
                deviation = float(np.max(np.abs(rho[strong] / rho_ref[strong] - 1.0)))
        for j, name in enumerate(output_names):
            e = err[scale[:, j] > 0, j]          # a relative error means nothing where z_direct = 0
            stats = (float(np.median(e)), float(np.percentile(e, 95)), float(e.max())) if e.size else (float("nan"),) * 3
            rows.append(BudgetRow(label, basis.n_modes - basis.n_residual, basis.n_residual, name, *stats,
                                  float(np.nanmax(band[:, j])) if np.isfinite(band[:, j]).any() else float("nan"),
                                  rho_max, deviation))
    return rows
