"""Exact derivatives of the grounded rigid-body modes with respect to mount design variables.

The modes of :func:`ptcoupling.mounting.grounded_modes` solve ``K φ = ω² M φ`` with
``K = Σ_i T_iᵀ k_i T_i`` (``k_i = Re k_i``, the mounts' storage stiffness in global axes, and
``T_i = [I | −S(r_i)]``, ``r_i = p_i − G``) and the powertrain's constant mass matrix M. A design
variable p moves the mounts: the rates along their local axes, their positions and the turn of
their axes. Then

- ``dk_i = R_i diag(dk_local) R_iᵀ + W_i k_i − k_i W_i`` (``dR_i = W_i R_i``, ``W_i`` the skew
  matrix of the axes' angular rate), ``dT_i = [0 | −S(dp_i)]`` (the CG does not move), and
  ``dK = Σ_i (dT_iᵀ k_i T_i + T_iᵀ dk_i T_i + T_iᵀ k_i dT_i)``;
- for mass-normalised modes, ``dλ_r = φ_rᵀ dK φ_r`` (``λ = ω²``) and, the six modes being a
  complete basis of the six DOF, exactly
  ``dφ_r = Σ_{s≠r} φ_s (φ_sᵀ dK φ_r) / (λ_r − λ_s)`` (no φ_r term: M does not change);
- the kinetic-energy distribution ``E_kr = 100 a_k (M' a)_k / (aᵀ M' a)`` of ``a = Bᵀ φ_r``
  (``B = blockdiag(R, R)`` the frame, ``M' = Bᵀ M B``) is differentiated by the product and
  quotient rules.

A table-valued stiffness is read where :func:`~ptcoupling.mounting.grounded_modes` reads it: at
``frequency`` when one is given (the stiffness then does not depend on the modes), otherwise at
each mode's own frequency, found by the fixed point ``f_r = f_r(K(f_r))``. There the frequency
moves the stiffness too, and the derivative of the fixed point is
``dλ_r (1 − φ_rᵀ K' φ_r / (8π² f_r)) = φ_rᵀ dK φ_r`` with ``K' = ∂K/∂f`` the slope of the
tables (linear interpolation: constant between two table points, 0 outside the table), and the
shape derivative of mode r uses ``dK + K' df_r`` in the basis of the stiffness read at f_r.

Two modes of (nearly) repeated frequency (``REPEATED_FREQUENCY_GAP``) have no shape
derivatives, and their frequencies are not differentiable either: along a direction dp they
split by the eigenvalues of ``Φ_cᵀ dK Φ_c`` (``Φ_c`` the cluster's modes), which differ from
one direction to the next. With ``repeated="mean"`` each of them is given the derivative of the
cluster's mean ``ω²``, ``trace(Φ_cᵀ dK Φ_c) / m``: it does not depend on the basis chosen in the
cluster, and it lies in the generalised (Clarke) gradient of each of the cluster's
frequencies, which is what a gradient optimiser needs to pass such a point, for instance a
constraint that holds the lowest mode at a bound while a second mode comes down to meet it.
With tables read at the modes' own frequencies the cluster's fixed points move by
``(I − S) dΛ = Φ_cᵀ dK Φ_c``, ``S = Φ_cᵀ K' Φ_c / (8π² f)``, and the mean's derivative is
``trace((I − S)⁻¹ Φ_cᵀ dK Φ_c) / m``. Modes nearly but not exactly repeated (a gap up to
``REPEATED_FREQUENCY_GAP``) do have derivatives, of size 1/gap in their shapes; they are
treated as repeated all the same, the mean being the part of them that round-off leaves
meaningful.

The undamped coupled modes of :meth:`ptcoupling.CoupledModel.coupled_modes` solve
``K x = ω² M x`` of order 6 + n with ``M = diag(M^p, I)`` (constant) and
``K = Σ_i G_iᵀ k_i G_i + diag(0, Λ)``, ``G_i = [T_i | −Φ_i]`` (``Φ_i`` the mount's three
attachment rows of the chassis basis, which the variables do not move). With ``dG_i = [dT_i | 0]``,
``dK = Σ_i (G_iᵀ dk_i G_i + dG_iᵀ k_i G_i + G_iᵀ k_i dG_i)``, and for a mass-normalised mode
``dλ_r = x_rᵀ dK x_r = Σ_i (u_iᵀ dk_i u_i + 2 (dG_i x_r)ᵀ k_i u_i)`` with ``u_i = G_i x_r`` the
mount's deflection in the mode. Tables are followed along their slope as above, with
``K' = Σ_i G_iᵀ k'_i G_i`` (Λ does not depend on frequency). Only the undamped frequencies are
differentiated (see :func:`coupled_mode_derivatives`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Sequence, Tuple, Union

import numpy as np

from ._validate import real_array
from .errors import InputError
from .model import CoupledModel
from .mount import Mount
from .mounting import (UNRESTRAINED_RATIO, CoupledModes, RigidBodyModes, _CoupledSystem, _generalised_eigh,
                       _kinematics, _mounts, _powertrain, _storage_stiffness, _stiffness_tabulated,
                       grounded_modes)
from .powertrain import Powertrain
from .table import Table

__all__ = [
    "FREE_MOTION_TOLERANCE",
    "REPEATED_FREQUENCY_GAP",
    "TABLE_POINT_GAP",
    "CoupledModeDerivatives",
    "GroundedModeDerivatives",
    "coupled_mode_derivatives",
    "grounded_mode_derivatives",
]

#: Two modes whose ``ω²`` differ by at most this fraction of the larger are taken as repeated:
#: their shapes (and so their energy distributions) have no derivative, and the frequencies of
#: the pair are not differentiable functions of several variables either.
REPEATED_FREQUENCY_GAP: float = 1e-6
#: A mode whose frequency lies within this fraction of a point of a table it reads (the fixed
#: point of a table-valued stiffness) sits where the interpolated stiffness has a kink: its
#: derivative is undefined unless the table's slope is the same on both sides.
TABLE_POINT_GAP: float = 1e-8

#: A free motion of the coupled system (``ω²`` at most ``UNRESTRAINED_RATIO`` of the largest) stays
#: free for a variable that moves no mount across it: ``|dp_i × θ|`` at most this fraction of
#: ``|dp_i| (|θ| + |u| / 1 m)`` over the free motions' rotations θ and translations u (round-off
#: of a rigid translation's rotation part).
FREE_MOTION_TOLERANCE: float = 1e-8

_TWO_PI = 2 * np.pi


@dataclass
class GroundedModeDerivatives:
    """The grounded rigid-body modes and their derivatives with respect to P design variables.

    Attributes
    ----------
    frequencies : ndarray, shape (6,)
        Hz, ascending: ``grounded_modes(...).frequencies``.
    d_frequencies : ndarray, shape (6, P)
        Hz per unit of each variable; row r is mode r.
    energy : ndarray, shape (6, 6)
        Kinetic energy distribution in percent, ``grounded_modes(...).energy``: rows (first
        index) the DOF of the frame, columns (second index) the modes; each column sums to 100.
    d_energy : ndarray, shape (6, 6, P)
        Percent per unit of each variable: ``d_energy[k, r, p] = ∂ energy[k, r] / ∂p``; each
        ``d_energy[:, r, p]`` sums to 0.
    shapes : ndarray, shape (6, 6)
        ``grounded_modes(...).shapes``: columns the mass-normalised modes at the CG, global axes
        (m, rad), each column's largest component positive.
    d_shapes : ndarray, shape (6, 6, P)
        ``∂ shapes[j, r] / ∂p`` (m, rad per unit of the variable), for those signs.
    dof_names : tuple of str
        The names of the rows of ``energy``.
    modes : RigidBodyModes
        The modes the derivatives are of.
    repeated : dict of int to str
        With ``repeated="mean"``: the modes (0-based indices, as the rows of ``d_frequencies``)
        whose frequency is (nearly) repeated, each with the reason its shape has no derivative
        (the message names the pair, counting from 1). Row r of ``d_frequencies`` is then
        ``d(mean ω² of the cluster) / (8π² f_r)``, and ``d_shapes[:, r]`` and
        ``d_energy[:, r]`` are NaN. Empty when every frequency is separated.
    """

    frequencies: np.ndarray
    d_frequencies: np.ndarray
    energy: np.ndarray
    d_energy: np.ndarray
    shapes: np.ndarray
    d_shapes: np.ndarray
    dof_names: Tuple[str, ...]
    modes: RigidBodyModes = field(repr=False)
    repeated: Dict[int, str] = field(default_factory=dict, repr=False)

    def __repr__(self) -> str:
        return (f"GroundedModeDerivatives({self.frequencies.size} modes, "
                f"{self.d_frequencies.shape[1]} variables, frame={self.modes.frame_name!r})")


def _design_array(value: Any, name: str, n_mounts: int, variables: Optional[int], unit: str) -> np.ndarray:
    """One of the (P, Nm, 3) design derivatives, with P the same as the first one's."""
    arr = real_array(value, name, unit=unit)
    if arr.ndim != 3 or arr.shape[1:] != (n_mounts, 3):
        raise InputError(f"{name}: expected shape (P, Nm, 3) = (P, {n_mounts}, 3) (P variables, "
                         f"{n_mounts} mounts, 3 components), got {arr.shape}")
    if variables is not None and arr.shape[0] != variables:
        raise InputError(f"{name}: expected {variables} variables like d_stiffness (shape "
                         f"({variables}, {n_mounts}, 3)), got {arr.shape[0]}")
    return arr


def _skew(v: np.ndarray) -> np.ndarray:
    """``S(v)`` with ``S(v) x = v × x`` for each v of ``v`` (..., 3) → (..., 3, 3)."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _symmetric(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + np.swapaxes(a, -1, -2))


def _stiffness_derivative(t: np.ndarray, k: np.ndarray, axes: np.ndarray, d_stiffness: np.ndarray,
                          d_offsets: np.ndarray, spins: np.ndarray) -> np.ndarray:
    """``dK`` (P, 6, 6) for the mounts' ``T_i`` (Nm, 3, 6), storage stiffness ``k_i`` (Nm, 3, 3)
    and axes ``R_i`` (Nm, 3, 3), and the design derivatives (P, Nm, 3)."""
    w = _skew(spins)
    dk = np.einsum("mac,pmc,mbc->pmab", axes, d_stiffness, axes)
    dk += np.einsum("pmae,meb->pmab", w, k) - np.einsum("mae,pmeb->pmab", k, w)
    dt = np.zeros(d_offsets.shape[:2] + (3, 6))
    dt[..., 3:] = -_skew(d_offsets)
    from_offsets = np.einsum("pmai,mab,mbj->pij", dt, k, t)
    dkg = from_offsets + np.swapaxes(from_offsets, 1, 2) + np.einsum("mai,pmab,mbj->pij", t, dk, t)
    return _symmetric(dkg)


def _table_slope(table: Table, at: float, name: str, mode: int, what: str = "grounded mode") -> np.ndarray:
    """``d stiffness / df`` (3,) N/m per Hz of a table read by linear interpolation at ``at``
    (held constant outside its points); an InputError when ``at`` is on a point where the slope
    changes (``what`` and ``mode`` name the mode that reads it)."""
    fk = table.frequencies_hz
    values = table.values if table.values.ndim == 2 else np.repeat(table.values[:, None], 3, axis=1)
    inner = np.diff(values, axis=0) / np.diff(fk)[:, None]
    # Slope of interval j: below the first point (j = 0), between points j-1 and j, beyond the last.
    slopes = np.vstack([np.zeros((1, 3)), inner, np.zeros((1, 3))])
    near = np.flatnonzero(np.abs(fk - at) <= TABLE_POINT_GAP * max(at, float(fk[-1])))
    for j in near:
        if not np.allclose(slopes[j], slopes[j + 1], rtol=1e-12, atol=0.0):
            raise InputError(f"{name}: {what} {mode + 1} reads this table at {at:.10g} Hz, its point "
                             f"{fk[j]:g} Hz where the interpolated stiffness has a kink: the derivative of "
                             f"the mode's frequency is undefined there")
    return slopes[int(np.searchsorted(fk, at, side="right"))]


def _frequency_slope(t: np.ndarray, mounts: Sequence[Mount], at: float, mode: int) -> np.ndarray:
    """``∂K/∂f`` (6, 6) N/m per Hz (and so on) at ``at`` from the mounts' stiffness tables."""
    per_axis = np.zeros((len(mounts), 3))
    for i, m in enumerate(mounts):
        if isinstance(m.stiffness, Table):
            per_axis[i] = _table_slope(m.stiffness, at, f"mounts[{i}].stiffness", mode)
    axes = np.stack([m.axes for m in mounts])
    k_f = np.einsum("mac,mc,mbc->mab", axes, per_axis, axes)
    return _symmetric(np.einsum("mai,mab,mbj->ij", t, k_f, t))


def _cluster(lam: np.ndarray, mode: int) -> np.ndarray:
    """Indices of the eigenvalues of ``lam`` (ascending) in the run of (nearly) equal ones that
    holds ``lam[mode]``: neighbours whose relative gap is at most REPEATED_FREQUENCY_GAP, chained,
    so that every mode of a run finds the same run."""
    def near(a: int, b: int) -> bool:
        return abs(lam[a] - lam[b]) <= REPEATED_FREQUENCY_GAP * max(abs(lam[a]), abs(lam[b]))
    lo, hi = mode, mode
    while lo > 0 and near(lo - 1, lo):
        lo -= 1
    while hi < lam.size - 1 and near(hi, hi + 1):
        hi += 1
    return np.arange(lo, hi + 1)


def _repeated_message(frequencies: np.ndarray, mode: int, basis_of: str) -> str:
    """Why grounded mode ``mode`` (0-based; ``frequencies`` Hz of the six, ascending) has no
    derivative: it and its nearest neighbour have (nearly) repeated frequencies."""
    others = [s for s in range(frequencies.size) if s != mode]
    partner = min(others, key=lambda s: abs(frequencies[s] - frequencies[mode]))
    a, b = sorted((mode, partner))
    la, lb = (2 * np.pi * frequencies[a]) ** 2, (2 * np.pi * frequencies[b]) ** 2
    gap = abs(la - lb) / max(la, lb)
    return (f"mounts: grounded modes {a + 1} and {b + 1}{basis_of} have (nearly) repeated "
            f"frequencies ({frequencies[a]:.8g} Hz and {frequencies[b]:.8g} Hz, relative gap in ω² {gap:.3g} <= "
            f"{REPEATED_FREQUENCY_GAP:g}): the derivatives of their shapes and energy "
            f"distributions are undefined for repeated frequencies, and so are those of "
            f"the frequencies of the pair (the mode objectives take the derivative of the "
            f"pair's mean for their frequencies: repeated='mean')")


def _energy_derivative(phi: np.ndarray, d_phi: np.ndarray, mass: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """``d E_k`` (6, P) percent of the energy distribution of one mode ``phi`` (6,) of
    ``_energy`` for its derivatives ``d_phi`` (6, P)."""
    b6 = np.zeros((6, 6))
    b6[:3, :3] = rotation
    b6[3:, 3:] = rotation
    m_local = b6.T @ mass @ b6
    a, da = b6.T @ phi, b6.T @ d_phi
    weighted, d_weighted = m_local @ a, m_local @ da
    total = float(a @ weighted)
    d_total = 2.0 * (a @ d_weighted)
    share = a * weighted
    d_share = da * weighted[:, None] + a[:, None] * d_weighted
    return 100.0 * (d_share * total - share[:, None] * d_total[None, :]) / total ** 2


def grounded_mode_derivatives(powertrain: Powertrain, mounts: Sequence[Mount], d_stiffness: Any, d_offsets: Any,
                              spins: Any, frame: Union[str, Any] = "global", crank_axis: Any = None,
                              frequency: Optional[float] = None, repeated: str = "raise") -> GroundedModeDerivatives:
    """Exact derivatives of the grounded rigid-body modes with respect to mount design variables
    (and, at a repeated frequency, the derivative of the cluster's mean: ``repeated``).

    The modes are those of :func:`ptcoupling.mounting.grounded_modes` (same order, signs and
    frame); their derivatives are analytic: ``dλ_r = φ_rᵀ dK φ_r`` and the complete modal
    expansion of ``dφ_r`` over the other five modes (see the module's docstring).

    Parameters
    ----------
    powertrain : Powertrain
    mounts : sequence of Mount, length Nm
        Their chassis nodes are not used.
    d_stiffness : array_like, shape (P, Nm, 3)
        Derivative of each mount's local storage stiffness along its u, v, w axes (N/m per unit
        of the variable). A table-valued stiffness read at each mode's own frequency
        (``frequency=None``) changes by this amount at every frequency of the table.
    d_offsets : array_like, shape (P, Nm, 3)
        Derivative of each mount's position, global axes (m per unit of the variable); the CG
        does not move.
    spins : array_like, shape (P, Nm, 3)
        Angular rate of each mount's local axes, ``dR_i/dp = W(spin) R_i`` with
        ``W(s) v = s × v``, global axes (rad per unit of the variable).
    frame : {"global", "principal", "tra"} or array_like (3, 3), default "global"
        The axes of the energy distribution, as in :func:`~ptcoupling.mounting.grounded_modes`
        (the frames depend on the powertrain only, so they do not move with the variables).
    crank_axis : array_like, shape (3,), optional
        The crankshaft's direction (global), for ``frame="tra"``.
    frequency : float, optional
        Hz, as in :func:`~ptcoupling.mounting.grounded_modes`: where table-valued stiffness is
        read. None reads each table at the mode's own frequency, and the derivatives include the
        move of that frequency along the table (its slope between two table points, 0 outside
        the table).
    repeated : {"raise", "mean"}, default "raise"
        What to do with modes of (nearly) repeated frequency: ``"raise"`` an InputError;
        ``"mean"`` give each the derivative of the cluster's mean ``ω²`` (see the module's
        docstring), NaN shape and energy derivatives, and name them in ``repeated``.

    Returns
    -------
    GroundedModeDerivatives
        ``frequencies`` (6,) Hz and ``d_frequencies`` (6, P) Hz per unit; ``energy`` (6 DOF,
        6 modes) percent and ``d_energy`` (6 DOF, 6 modes, P) percent per unit; ``shapes``
        (6, 6) and ``d_shapes`` (6, 6, P); with ``repeated="mean"``, ``repeated`` names the
        modes of repeated frequency, whose ``d_shapes`` and ``d_energy`` columns are NaN.

    Raises
    ------
    InputError
        Bad arguments (the message names the argument); a design derivative not of shape
        (P, Nm, 3), or with another P than ``d_stiffness``; mounts that leave a rigid-body
        motion unrestrained; with ``repeated="raise"``, two modes whose ``ω²`` differ by at
        most :data:`REPEATED_FREQUENCY_GAP` of the larger (their derivatives are undefined: the
        message names the modes); a mode that reads a table at one of its points where the
        slope changes (the message names ``mounts[i].stiffness``), or whose fixed point has the
        slope 1 in frequency.

    Examples
    --------
    >>> import numpy as np, ptcoupling as ptc
    >>> from ptcoupling._mode_derivatives import grounded_mode_derivatives
    >>> pt = ptc.Powertrain(200.0, [0, 0, 0], np.diag([10.0, 12.0, 14.0]))
    >>> mounts = [ptc.Mount([x, y, 0.0], [1e5, 2e5, 3e5]) for x in (-0.4, 0.4) for y in (-0.3, 0.3)]
    >>> scale = np.zeros((1, 4, 3)); scale[0, :, 0] = 1e5     # every u rate scaled by (1 + p)
    >>> none = np.zeros((1, 4, 3))
    >>> d = grounded_mode_derivatives(pt, mounts, scale, none, none)
    >>> d.d_frequencies.shape, d.d_energy.shape
    ((6, 1), (6, 6, 1))
    >>> bool(np.isclose(d.d_frequencies[0, 0], d.frequencies[0] / 2))   # the fore-aft mode
    True
    """
    powertrain, mounts = _powertrain(powertrain), _mounts(mounts)
    if repeated not in ("raise", "mean"):
        raise InputError(f"repeated: expected 'raise' or 'mean', got {repeated!r}")
    nm = len(mounts)
    ds = _design_array(d_stiffness, "d_stiffness", nm, None, "N/m")
    variables = ds.shape[0]
    doff = _design_array(d_offsets, "d_offsets", nm, variables, "m")
    spin = _design_array(spins, "spins", nm, variables, "rad")
    modes = grounded_modes(powertrain, mounts, frequency=frequency, frame=frame, crank_axis=crank_axis)
    own_frequency = frequency is None and any(isinstance(m.stiffness, Table) for m in mounts)

    t = _kinematics(powertrain, mounts)
    axes = np.stack([m.axes for m in mounts])
    mass = powertrain.mass_matrix
    shapes = modes.shapes
    # The eigen-solution and dK at each stiffness frequency (one for constant mounts).
    systems: Dict[float, Tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    d_lam = np.empty((6, variables))
    d_shapes = np.empty((6, 6, variables))
    clustered: Dict[int, str] = {}
    for r in range(6):
        at = float(modes.stiffness_frequencies[r])
        if at not in systems:
            k = _storage_stiffness(mounts, at)
            lam, phi = _generalised_eigh(_symmetric(np.einsum("mai,mab,mbj->ij", t, k, t)), mass)
            systems[at] = (lam, phi, _stiffness_derivative(t, k, axes, ds, doff, spin))
        lam, phi, dk = systems[at]
        # The eigen-pair of this system that is mode r (the same solution as grounded_modes').
        overlap = phi.T @ mass @ shapes[:, r]
        j = int(np.argmax(np.abs(overlap)))
        sign = 1.0 if overlap[j] > 0 else -1.0
        cluster = _cluster(lam, j)
        if cluster.size > 1:
            message = _repeated_message(modes.frequencies, r,
                                        f" (the stiffness read at {at:.6g} Hz)" if own_frequency else "")
            if repeated == "raise":
                raise InputError(message)
            clustered[r] = message
        phi_r = phi[:, j]
        coupling = np.einsum("as,pab,b->sp", phi, dk, phi_r)        # φ_sᵀ dK φ_r, (6, P)
        on = phi[:, cluster]
        a_c = np.einsum("ac,pab,bd->pcd", on, dk, on)                  # Φ_cᵀ dK Φ_c, (P, m, m)
        if own_frequency:
            f_r = np.sqrt(lam[j]) / _TWO_PI
            k_f = _frequency_slope(t, mounts, at, r)
            # d f_r(K(f)) / df on the cluster: the fixed points' derivatives solve
            # (I − S) dλ = Φ_cᵀ dK Φ_c in the cluster, S = Φ_cᵀ K' Φ_c / (8π² f_r).
            slopes = _symmetric(on.T @ k_f @ on) / (8 * np.pi ** 2 * f_r)
            if not (np.abs(1.0 - np.linalg.eigvalsh(slopes)) > 1e-12).all():
                raise InputError(f"mounts: the stiffness tables give grounded mode {r + 1} a fixed point "
                                 f"f = f_mode(K(f)) of slope 1 at {f_r:.6g} Hz: its derivative is undefined")
            d_mean = np.trace(np.linalg.solve(np.eye(cluster.size) - slopes, a_c), axis1=1, axis2=2)
        else:
            d_mean = np.trace(a_c, axis1=1, axis2=2)
        # A separated mode's dλ_r; a cluster's mean dλ, the same for any basis of the cluster.
        d_lam[r] = d_mean / cluster.size
        if cluster.size > 1:
            d_shapes[:, r] = np.nan
            continue
        if own_frequency:
            d_f = d_lam[r] / (8 * np.pi ** 2 * f_r)
            coupling = coupling + np.outer(phi.T @ k_f @ phi_r, d_f)
        others = [s for s in range(6) if s != j]
        d_phi = phi[:, others] @ (coupling[others] / (lam[j] - lam[others])[:, None])
        d_shapes[:, r] = sign * d_phi
    # d f = d λ / (2 ω 2π) = d λ / (8 π² f)
    d_frequencies = d_lam / (8 * np.pi ** 2 * modes.frequencies[:, None])
    d_energy = np.stack([_energy_derivative(shapes[:, r], d_shapes[:, r], mass, modes.frame) for r in range(6)],
                        axis=1)
    return GroundedModeDerivatives(frequencies=modes.frequencies, d_frequencies=d_frequencies,
                                   energy=modes.energy, d_energy=d_energy, shapes=shapes, d_shapes=d_shapes,
                                   dof_names=modes.dof_names, modes=modes, repeated=clustered)


# -- the coupled modes ---------------------------------------------------------------------------
@dataclass
class CoupledModeDerivatives:
    """The undamped coupled modes and the derivatives of their frequencies with respect to P
    design variables.

    Attributes
    ----------
    frequencies : ndarray, shape (m,)
        Hz, ascending: ``model.coupled_modes(count, max_frequency).frequencies`` (undamped).
    d_frequencies : ndarray, shape (m, P)
        Hz per unit of each variable; row r is mode r. 0 for a free motion (0 Hz) that stays
        free.
    free : ndarray of bool, shape (m,)
        The modes that are free motions of the coupled system (0 Hz up to round-off).
    modes : CoupledModes
        The modes the derivatives are of (their shapes, the stiffness frequencies).
    """

    frequencies: np.ndarray
    d_frequencies: np.ndarray
    free: np.ndarray
    modes: CoupledModes = field(repr=False)

    def __repr__(self) -> str:
        return f"CoupledModeDerivatives({self.frequencies.size} modes, {self.d_frequencies.shape[1]} variables)"


def _mount_stiffness_derivative(k: np.ndarray, axes: np.ndarray, d_stiffness: np.ndarray,
                                spins: np.ndarray) -> np.ndarray:
    """``dk_i = R_i diag(dk_local) R_iᵀ + W_i k_i − k_i W_i`` (P, Nm, 3, 3) for the storage
    stiffness ``k_i`` (Nm, 3, 3) N/m and axes ``R_i`` (Nm, 3, 3) of the mounts and the design
    derivatives ``d_stiffness`` (P, Nm, 3) N/m and ``spins`` (P, Nm, 3) rad per unit."""
    w = _skew(spins)
    dk = np.einsum("mac,pmc,mbc->pmab", axes, d_stiffness, axes)
    dk += np.einsum("pmae,meb->pmab", w, k) - np.einsum("mae,pmeb->pmab", k, w)
    return _symmetric(dk)


def _coupled_kinematics(system: _CoupledSystem) -> np.ndarray:
    """``G_i = [T_i | −Φ_i]`` (Nm, 3, 6 + n): each mount's deflection ``G_i x`` in a coupled
    motion x (powertrain DOF at the CG, then the chassis modal coordinates)."""
    nm = system.t.shape[0]
    g = np.empty((nm, 3, system.size))
    g[..., :6] = system.t
    g[..., 6:] = -system.phi_a
    return g


def _check_coupled_separated(lam: np.ndarray, free: np.ndarray, j: int, mode: int, at: float,
                             tabulated: bool) -> None:
    """InputError when the eigenvalue ``lam[j]`` of the system with the stiffness read at ``at``
    (coupled mode ``mode``) is (nearly) repeated in ``lam`` (free motions excepted)."""
    for s in range(lam.size):
        if s == j or free[s]:
            continue
        gap = abs(lam[j] - lam[s]) / max(abs(lam[j]), abs(lam[s]))
        if gap > REPEATED_FREQUENCY_GAP:
            continue
        fj, fs = (np.sqrt(max(lam[i], 0.0)) / _TWO_PI for i in (j, s))
        if tabulated:
            which = (f"coupled mode {mode + 1} ({fj:.8g} Hz) and mode {s + 1} ({fs:.8g} Hz) of the system with "
                     f"the stiffness read at {at:.6g} Hz")
        else:
            (a, fa), (b, fb) = sorted([(j, fj), (s, fs)])
            which = f"coupled modes {a + 1} and {b + 1} ({fa:.8g} Hz and {fb:.8g} Hz)"
        raise InputError(f"mounts: {which} have (nearly) repeated frequencies (relative gap in ω² {gap:.3g} <= "
                         f"{REPEATED_FREQUENCY_GAP:g}): the frequencies of a repeated pair are not differentiable "
                         f"functions of the design variables")


def _check_stays_free(free_shapes: np.ndarray, d_offsets: np.ndarray, modes: Sequence[int]) -> None:
    """InputError when a variable moves a mount across a free motion of the coupled system
    (columns of ``free_shapes`` (6 + n, c)): the motion then gains stiffness of second order,
    ``f ∝ |dp|``, and its frequency has no derivative."""
    theta, u = free_shapes[3:6], free_shapes[:3]
    scale = np.linalg.norm(theta) + np.linalg.norm(u)           # rad, and m over 1 m
    # dG_i x = [0 | −S(dp_i)] x = −dp_i × θ for every free motion x.
    moved = np.linalg.norm(np.cross(d_offsets[..., None, :], theta.T[None, None]), axis=(2, 3))    # (P, Nm)
    bad = np.argwhere(moved > FREE_MOTION_TOLERANCE * np.linalg.norm(d_offsets, axis=2) * scale)
    if bad.size:
        p, i = (int(v) for v in bad[0])
        names = ", ".join(str(r + 1) for r in modes)
        raise InputError(f"d_offsets: variable {p} moves mount {i} across a free (0 Hz) rotation of the coupled "
                         f"system (coupled modes {names}): the frequency it gives that motion grows as |dp|, "
                         f"which has no derivative at the design")


def _mount_frequency_slopes(mounts: Sequence[Mount], at: float, mode: int) -> np.ndarray:
    """``∂k_i/∂f`` (Nm, 3, 3) N/m per Hz, global axes, of the mounts' stiffness tables at ``at``
    (0 for a constant stiffness), read by coupled mode ``mode``."""
    per_axis = np.zeros((len(mounts), 3))
    for i, m in enumerate(mounts):
        if isinstance(m.stiffness, Table):
            per_axis[i] = _table_slope(m.stiffness, at, f"mounts[{i}].stiffness", mode, what="coupled mode")
    axes = np.stack([m.axes for m in mounts])
    return np.einsum("mac,mc,mbc->mab", axes, per_axis, axes)


def coupled_mode_derivatives(model: CoupledModel, d_stiffness: Any, d_offsets: Any, spins: Any,
                             count: Optional[int] = None,
                             max_frequency: Optional[float] = None) -> CoupledModeDerivatives:
    """Exact derivatives of the undamped coupled modes' frequencies with respect to mount design
    variables.

    The modes are those of ``model.coupled_modes(count, max_frequency)`` (undamped; same order
    and frequencies). For the system ``K x = ω² M x`` of order 6 + n, ``M = diag(M^p, I)`` does
    not depend on the mounts and ``K = Σ_i G_iᵀ k_i G_i + diag(0, Λ)``, ``G_i = [T_i | −Φ_i]``,
    so for a mass-normalised mode ``dλ_r = x_rᵀ dK x_r`` (``λ = ω²``) with
    ``dK = Σ_i (G_iᵀ dk_i G_i + dG_iᵀ k_i G_i + G_iᵀ k_i dG_i)``, ``dG_i = [0 | −S(dp_i) | 0]``
    and ``dk_i = R_i diag(dk_local) R_iᵀ + W_i k_i − k_i W_i``; then ``df = dλ / (8π² f)``.

    Damped poles (``damped=True`` of :meth:`~ptcoupling.CoupledModel.coupled_modes`) are not
    differentiated: the mounts' damping and loss factors do not enter the undamped modes.

    Parameters
    ----------
    model : CoupledModel
        Its mounts (Nm of them) and chassis basis (n modes).
    d_stiffness : array_like, shape (P, Nm, 3)
        Derivative of each mount's local storage stiffness along its u, v, w axes (N/m per unit
        of the variable); for a table-valued stiffness, the change at every frequency of the
        table (a variable that scales a table changes it by different amounts at different
        frequencies, which this argument cannot describe).
    d_offsets : array_like, shape (P, Nm, 3)
        Derivative of each mount's position on the powertrain, global axes (m per unit of the
        variable); the CG and the chassis nodes do not move.
    spins : array_like, shape (P, Nm, 3)
        Angular rate of each mount's local axes, ``dR_i/dp = W(spin) R_i`` with
        ``W(s) v = s × v``, global axes (rad per unit of the variable).
    count : int, optional
        The lowest ``count`` modes, as :meth:`~ptcoupling.CoupledModel.coupled_modes`.
    max_frequency : float, optional
        Hz: only the modes at or below it, as :meth:`~ptcoupling.CoupledModel.coupled_modes`.

    Returns
    -------
    CoupledModeDerivatives
        ``frequencies`` (m,) Hz and ``d_frequencies`` (m, P) Hz per unit of each variable.

    Notes
    -----
    A table-valued stiffness is read at each mode's own frequency, the fixed point
    ``f_r = f_r(K(f_r))`` of :meth:`~ptcoupling.CoupledModel.coupled_modes`; the derivative
    follows the move of that frequency along the tables: ``dλ_r (1 − x_rᵀ K' x_r / (8π² f_r)) =
    x_rᵀ dK x_r`` with ``K' = Σ_i G_iᵀ ∂k_i/∂f G_i`` the slope of the tables (linear
    interpolation: constant between two table points, 0 outside the table).

    A free motion of the coupled system (a mode whose ``ω²`` is at most ``UNRESTRAINED_RATIO``
    of the largest: a translation of the powertrain with a free chassis, say) stays free when no
    variable moves a mount across its rotation (:data:`FREE_MOTION_TOLERANCE`): its derivative
    is then 0, exactly.

    Raises
    ------
    InputError
        Bad arguments (the message names the argument); a design derivative not of shape
        (P, Nm, 3), or with another P than ``d_stiffness``; those of
        :meth:`~ptcoupling.CoupledModel.coupled_modes`; a mode whose ``ω²`` and another mode's
        (asked for or not) differ by at most :data:`REPEATED_FREQUENCY_GAP` of the larger (the
        message names both); a mode that reads a table at one of its points where the slope
        changes (the message names ``mounts[i].stiffness``), or whose fixed point has the slope
        1 in frequency; a variable that moves a mount across a free rotation (the frequency of
        that motion grows as ``|dp|``).

    Examples
    --------
    >>> import numpy as np, ptcoupling as ptc
    >>> from ptcoupling._mode_derivatives import coupled_mode_derivatives
    >>> rng = np.random.default_rng(0)
    >>> basis = ptc.ModalBasis(0.03 * rng.standard_normal((18, 2)), [12.0, 30.0], damping=0.02)
    >>> pt = ptc.Powertrain(1000.0, [0, 0, 0], np.diag([40.0, 60.0, 70.0]))
    >>> mounts = [ptc.Mount(p, 1e6, 1e3, node=i + 1) for i, p in enumerate(
    ...     [[0.5, 0.3, 0.0], [-0.5, 0.3, 0.0], [0.0, -0.4, 0.0]])]
    >>> model = ptc.CoupledModel(pt, mounts, basis)
    >>> scale = np.zeros((1, 3, 3)); scale[0] = 1e6      # every rate scaled by (1 + p)
    >>> none = np.zeros((1, 3, 3))
    >>> d = coupled_mode_derivatives(model, scale, none, none, count=4)
    >>> d.frequencies.shape, d.d_frequencies.shape
    ((4,), (4, 1))
    >>> bool((d.d_frequencies > 0).all())
    True
    """
    if not isinstance(model, CoupledModel):
        raise InputError(f"model: expected a ptcoupling.CoupledModel, got {type(model).__name__}")
    mounts = model.mounts
    nm = len(mounts)
    ds = _design_array(d_stiffness, "d_stiffness", nm, None, "N/m")
    variables = ds.shape[0]
    doff = _design_array(d_offsets, "d_offsets", nm, variables, "m")
    spin = _design_array(spins, "spins", nm, variables, "rad")
    modes = model.coupled_modes(count=count, max_frequency=max_frequency)
    tabulated = _stiffness_tabulated(mounts)

    system = _CoupledSystem(model.powertrain, mounts, model.chassis, model._attach_rows)
    mass = system.mass()
    g = _coupled_kinematics(system)
    axes = np.stack([m.axes for m in mounts])
    x = np.vstack([modes.shapes.powertrain, modes.shapes.modal])          # (6 + n, m), xᵀ M x = 1
    # The eigen-solution, Re k_i and dk_i at each stiffness frequency (one for constant mounts).
    systems: Dict[float, Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
    d_lam = np.zeros((x.shape[1], variables))
    free_modes = np.zeros(x.shape[1], dtype=bool)
    for r in range(x.shape[1]):
        at = float(modes.stiffness_frequencies[r])
        if at not in systems:
            k = _storage_stiffness(mounts, at)
            lam, vec = system.undamped_modes(at, mount_stiffness=k)
            systems[at] = (lam, vec, k, _mount_stiffness_derivative(k, axes, ds, spin))
        lam, vec, k, dk = systems[at]
        free = lam <= UNRESTRAINED_RATIO * max(float(lam.max()), 0.0)
        # The eigen-pair of this system that is mode r (the same solution as coupled_modes').
        j = int(np.argmax(np.abs(vec.T @ mass @ x[:, r])))
        if free[j]:
            free_modes[r] = True        # checked below: 0 Hz at every design, d_lam stays 0
            continue
        _check_coupled_separated(lam, free, j, r, at, tabulated)
        x_r = x[:, r]
        u = g @ x_r                                                        # (Nm, 3) m
        moved = -np.cross(doff, x_r[3:6])                                   # dG_i x_r, (P, Nm, 3)
        d_lam[r] = (np.einsum("ma,pmab,mb->p", u, dk, u)
                    + 2.0 * np.einsum("pma,mab,mb->p", moved, k, u))
        if tabulated:
            f_r = np.sqrt(lam[j]) / _TWO_PI
            k_f = _mount_frequency_slopes(mounts, at, r)
            slope = float(np.einsum("ma,mab,mb->", u, k_f, u)) / (8 * np.pi ** 2 * f_r)   # d f_r(K(f)) / df
            if not abs(1.0 - slope) > 1e-12:
                raise InputError(f"mounts: the stiffness tables give coupled mode {r + 1} a fixed point "
                                 f"f = f_mode(K(f)) of slope 1 at {f_r:.6g} Hz: its derivative is undefined")
            d_lam[r] /= 1.0 - slope
    live = ~free_modes
    d_frequencies = np.zeros_like(d_lam)
    # d f = d λ / (2 ω 2π) = d λ / (8 π² f)
    d_frequencies[live] = d_lam[live] / (8 * np.pi ** 2 * modes.frequencies[live, None])
    if free_modes.any():
        # The free motions of each system a free mode was read from (the message names them all).
        for at in sorted({float(f) for f in modes.stiffness_frequencies[free_modes]}):
            lam, vec = systems[at][:2]
            _check_stays_free(vec[:, lam <= UNRESTRAINED_RATIO * max(float(lam.max()), 0.0)], doff,
                              list(np.flatnonzero(free_modes)))
    return CoupledModeDerivatives(frequencies=modes.frequencies, d_frequencies=d_frequencies, free=free_modes,
                                  modes=modes)
