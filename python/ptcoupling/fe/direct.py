"""The full model in physical coordinates: frame + powertrain + mounts, one sparse LU per frequency.

This is the reference the modal (condensed) solution is checked against: no modal truncation,
no coupling-matrix algebra, only ``[K − ω²M + jωC] x = F`` assembled from the pieces.
"""

from __future__ import annotations

from typing import Any, List, Mapping, Optional, Sequence, Tuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .._native import CONDITION_LIMIT
from ..errors import InputError, SingularSystemError
from .._progress import Progress, enabled
from .._validate import chassis_loads, dof_label, frequencies as _frequencies, is_sequence
from .._validate import powertrain_load as powertrain_load_array
from ..mount import Mount, mount_list
from ..powertrain import Powertrain
from ..response import Response
from .frame import COMPONENTS, Frame


def transfer_matrix(offset: np.ndarray) -> np.ndarray:
    """``T_i`` (3, 6) of eq. 9: CG motion to the translation of a point at ``offset`` = p − G.

    Written here on purpose, apart from the core's: the direct physical solution is the
    independent reference the coupled solution is checked against."""
    x, y, z = offset
    return np.array([[1, 0, 0, 0, z, -y],
                     [0, 1, 0, -z, 0, x],
                     [0, 0, 1, y, -x, 0]], dtype=np.float64)


class _Assembly:
    """The coupled sparse system with a fixed pattern; only the values change with frequency."""

    def __init__(self, frame: Frame, powertrain: Powertrain, mounts: Sequence[Mount]) -> None:
        k, m, c = frame.matrices()
        self.free = frame.free_dofs()
        nf = self.free.size
        self.n = nf + 6
        # Frame row -> free index (-1 where supported).
        self.position = np.full(frame.n_dofs, -1, dtype=np.int64)
        self.position[self.free] = np.arange(nf)
        parts = []
        for tag, mat in enumerate((k, m, c)):
            sub = mat[self.free][:, self.free].tocoo()
            parts.append((sub.row.astype(np.int64), sub.col.astype(np.int64), sub.data, tag))
        pt = np.arange(nf, nf + 6)
        mp = powertrain.mass_matrix
        rr, cc = np.meshgrid(pt, pt, indexing="ij")
        parts.append((rr.reshape(-1), cc.reshape(-1), mp.reshape(-1), 1))
        # Mount i couples the 6 powertrain DOFs and the free translations of its node.
        self.mount_dofs: List[np.ndarray] = []
        self.mount_maps: List[np.ndarray] = []
        mount_rows, mount_cols = [], []
        for i, mnt in enumerate(mounts):
            base = COMPONENTS * int(frame.index(mnt.node, f"mounts[{i}].node"))
            node_rows = self.position[base:base + 3]
            dofs = np.concatenate([pt, node_rows])      # -1 marks a supported translation
            self.mount_dofs.append(dofs)
            r, q = np.meshgrid(dofs, dofs, indexing="ij")
            ok = (r >= 0) & (q >= 0)
            mount_rows.append(r[ok])
            mount_cols.append(q[ok])
            self.mount_maps.append(ok.reshape(-1))
        rows = np.concatenate([p[0] for p in parts] + mount_rows)
        cols = np.concatenate([p[1] for p in parts] + mount_cols)
        keys = cols * self.n + rows          # CSC order: by column, then row
        uniq, inverse = np.unique(keys, return_inverse=True)
        self.indices = (uniq % self.n).astype(np.int32)
        counts = np.bincount(uniq // self.n, minlength=self.n)
        self.indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
        # K, M, C values on the common pattern (the powertrain's M^p joins M).
        self.values = [np.zeros(uniq.size) for _ in range(3)]
        start = 0
        for r_, _, d_, t_ in parts:
            self.values[t_] += np.bincount(inverse[start:start + r_.size], weights=d_, minlength=uniq.size)
            start += r_.size
        self.mount_positions: List[np.ndarray] = []
        for r_ in mount_rows:
            self.mount_positions.append(inverse[start:start + r_.size])
            start += r_.size
        self.offsets = [mnt.position - powertrain.cg for mnt in mounts]
        self.transfers = [transfer_matrix(o) for o in self.offsets]

    def mount_block(self, i: int, k_global: np.ndarray) -> np.ndarray:
        """The 9×9 block of mount i over (powertrain 6, node translations 3): [[TᵀkT, −Tᵀk], [−kT, k]]."""
        t = self.transfers[i]
        block = np.empty((9, 9), dtype=complex)
        block[:6, :6] = t.T @ k_global @ t
        block[:6, 6:] = -t.T @ k_global
        block[6:, :6] = -k_global @ t
        block[6:, 6:] = k_global
        return block

    def matrix(self, omega: float, mount_stiffness: Sequence[np.ndarray]) -> sp.csc_matrix:
        k, m, c = self.values
        data = (k - omega ** 2 * m) + 1j * omega * c
        for i, kg in enumerate(mount_stiffness):
            block = self.mount_block(i, kg).reshape(-1)[self.mount_maps[i]]
            np.add.at(data, self.mount_positions[i], block)
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))


def direct_response(frame: Frame, powertrain: Powertrain, mounts: Sequence[Mount], frequencies: Any,
                    powertrain_load: Any = None, chassis_load: Optional[Mapping[Tuple[int, int], Any]] = None,
                    outputs: Sequence[Tuple[int, int]] = (), *, field: bool = False,
                    progress: Optional[bool] = None) -> Response:
    """The coupled response of the full physical model (no modal truncation): the ground truth.

    The frame's K, M, C (supports removed), the powertrain's 6 DOFs at its CG and the mounts'
    complex stiffness ``k_i(ω)`` are assembled into one sparse complex system, factorised by
    SuperLU at each frequency.

    Parameters
    ----------
    frame : Frame
    powertrain : Powertrain
    mounts : sequence of Mount
        Each with ``node`` set to a node of ``frame``.
    frequencies : array_like, shape (F,)
        Hz, >= 0.
    powertrain_load : array_like, shape (6,) or (F, 6), complex, optional
        ``(Fx, Fy, Fz, Mx, My, Mz)`` at the CG in global axes (N, N m).
    chassis_load : mapping, optional
        ``{(node, component): amplitude}`` (N or N m), a scalar or shape (F,).
    outputs : sequence of (node, component)
        Frame DOFs returned in ``Response.outputs`` (m or rad).
    field : bool, default False
        Also keep the whole chassis displacement field as ``response.field`` (F, 6·nodes),
        complex (16 bytes per DOF and frequency).
    progress : bool, optional
        A progress bar on stderr (default: when stderr is a terminal).

    Returns
    -------
    Response
        ``method="direct"``; ``modal`` has no columns (there are no modal coordinates) and
        ``spectral_radius`` is not defined.

    Raises
    ------
    InputError
        Bad arguments (the message names the argument).
    SingularSystemError
        The system is singular at a frequency (e.g. an undamped resonance hit exactly).
    """
    if not isinstance(frame, Frame):
        raise InputError(f"frame: expected a ptcoupling.fe.Frame, got {type(frame).__name__}")
    if not isinstance(powertrain, Powertrain):
        raise InputError(f"powertrain: expected a ptcoupling.Powertrain, got {type(powertrain).__name__}")
    mounts = mount_list(mounts)
    f = _frequencies(frequencies)
    nfreq = f.size
    fp = powertrain_load_array(powertrain_load, nfreq)
    asm = _Assembly(frame, powertrain, mounts)
    load_rows, load_amps = _chassis_load(frame, asm, chassis_load, nfreq)
    if not is_sequence(outputs):
        raise InputError("outputs: expected a sequence of (node, component) pairs")
    labels = [dof_label(o, f"outputs[{i}]") for i, o in enumerate(outputs)]
    out_pos = np.array([asm.position[COMPONENTS * int(frame.index(nd, f"outputs[{i}]")) + c - 1]
                        for i, (nd, c) in enumerate(labels)], dtype=np.int64)
    stiffness = [mnt.complex_stiffness(f) for mnt in mounts]          # (F, 3, 3) each
    nf = asm.free.size
    q_pt = np.zeros((nfreq, 6), dtype=complex)
    out = np.zeros((nfreq, len(labels)), dtype=complex)
    forces = np.zeros((nfreq, len(mounts), 3), dtype=complex)
    full = np.zeros((nfreq, frame.n_dofs), dtype=complex) if field else None
    with Progress("direct solve", total=nfreq, enabled=enabled(progress)) as bar:
        for j, fj in enumerate(f):
            omega = 2 * np.pi * fj
            kg = [s[j] for s in stiffness]
            a = asm.matrix(omega, kg)
            rhs = np.zeros(asm.n, dtype=complex)
            rhs[nf:] = fp[j]
            np.add.at(rhs, load_rows, load_amps[j])
            try:
                x = _solve(a, rhs)
            except RuntimeError:
                raise SingularSystemError(f"the full system is singular at {fj:g} Hz") from None
            if not np.isfinite(x).all():
                raise SingularSystemError(f"the full system is singular at {fj:g} Hz")
            q_pt[j] = x[nf:]
            xe = np.append(x[:nf], 0.0)      # index -1 reads the 0 of a supported DOF
            out[j] = xe[out_pos]
            for i, t in enumerate(asm.transfers):
                u = xe[asm.mount_dofs[i][6:]]
                forces[j, i] = kg[i] @ (t @ q_pt[j] - u)
            if full is not None:
                full[j, asm.free] = x[:nf]
            bar.update()
    axes = np.ascontiguousarray([mnt.axes for mnt in mounts], dtype=np.float64)

    def no_radius() -> np.ndarray:
        raise InputError("spectral_radius: the direct (physical) solution has no coupling matrix; "
                         "use CoupledModel.spectral_radius")

    response = Response(frequencies=f, powertrain=q_pt, modal=np.zeros((nfreq, 0), dtype=complex), outputs=out,
                        output_labels=labels, mount_forces=forces, mount_axes=axes, method="direct",
                        converged=None, terms=None, spectral_radius=no_radius)
    response.field = full
    return response


def _solve(a: sp.csc_matrix, rhs: np.ndarray) -> np.ndarray:
    """Sparse LU keeping the symmetric structure, one step of iterative refinement, and an
    acceptance test on the residual; tried in the order of their cost: diagonal pivots in the
    symmetric ordering without any pivoting (the complex-symmetric system of a damped structure
    factorises like a real one: off-diagonal pivots, even rare ones, multiply the fill-in of a
    shell model several times), threshold pivoting on the diagonal, then SuperLU's full partial
    pivoting. RuntimeError when none gives an acceptable solution, or when the matrix is
    singular by its condition number (see `_condition`): a small residual alone does not show
    that the solution means anything."""
    def refined(lu: Any) -> Tuple[np.ndarray, float]:
        x = lu.solve(rhs)
        x = x + lu.solve(rhs - a @ x)
        if not np.isfinite(x).all():
            return x, np.inf
        scale = abs_max * np.abs(x).max() + np.abs(rhs).max()
        residual = np.abs(a @ x - rhs).max() / scale if scale > 0 else 0.0
        return x, residual

    abs_max = np.abs(a.data).max() if a.nnz else 0.0
    tolerance = 1e-12
    lu = None
    for threshold in (0.0, 0.01):
        try:
            lu = spla.splu(a, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=threshold,
                           options=dict(SymmetricMode=True))
            x, residual = refined(lu)
            if np.isfinite(residual) and residual <= tolerance:
                break
        except RuntimeError:
            pass
        lu = None
    if lu is None:
        lu = spla.splu(a, permc_spec="MMD_AT_PLUS_A")
        x, residual = refined(lu)
        if not (np.isfinite(residual) and residual <= tolerance):
            raise RuntimeError(f"residual {residual:.1e} after refinement")
    condition = _condition(a, lu)
    if not condition <= CONDITION_LIMIT:
        raise RuntimeError(f"condition number {condition:.1e}")
    return x


def _condition(a: sp.csc_matrix, lu: Any) -> float:
    """κ₁ of the matrix with its rows, then its columns, scaled by their largest entries (the
    unknowns and equations have mixed units), estimated by scipy's `onenormest` from solves with
    the factors: the same test, and the same limit, as the core's routes."""
    magnitude = abs(a).tocsr()
    rows = magnitude.max(axis=1).toarray().ravel()
    if not (rows > 0).all():
        return np.inf
    scaled = sp.diags(1.0 / rows) @ magnitude
    cols = scaled.max(axis=0).toarray().ravel()
    if not (cols > 0).all():
        return np.inf
    norm = (scaled @ sp.diags(1.0 / cols)).sum(axis=0).max()
    # (R⁻¹ A C⁻¹)⁻¹ = C A⁻¹ R and its adjoint R A⁻ᴴ C.
    inverse = spla.LinearOperator(
        a.shape, dtype=complex,
        matvec=lambda v: cols * lu.solve(rows * np.asarray(v, dtype=complex).ravel()),
        rmatvec=lambda v: rows * lu.solve(cols * np.asarray(v, dtype=complex).ravel(), trans="H"))
    with np.errstate(all="ignore"):
        return float(norm * spla.onenormest(inverse))


def _chassis_load(frame: Frame, asm: _Assembly, value: Any, nfreq: int) -> Tuple[np.ndarray, np.ndarray]:
    rows, amps = [], []
    for key, node, comp, a in chassis_loads(value, nfreq):
        pos = asm.position[COMPONENTS * int(frame.index(node, f"chassis_load key {key!r}")) + comp - 1]
        if pos >= 0:      # a load on a supported DOF goes straight to the support
            rows.append(pos)
            amps.append(a)
    if not rows:
        return np.zeros(0, dtype=np.int64), np.zeros((nfreq, 0), dtype=complex)
    return np.asarray(rows, dtype=np.int64), np.stack(amps, axis=1)
