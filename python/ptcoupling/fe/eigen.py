"""Modal extraction of a frame: shift-invert Lanczos (scipy's ARPACK) or a dense solve."""

from __future__ import annotations

from typing import Any, Optional, Sequence, TYPE_CHECKING

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import InputError
from .._progress import Progress, enabled
from .._validate import dof_label, integer, real_scalar
from ..basis import RESIDUAL_SHIFT_HZ, RESIDUAL_SPANNED, ModalBasis, residual_ritz

if TYPE_CHECKING:  # pragma: no cover
    from .frame import Frame

#: Below this many free DOFs the eigenproblem is solved densely by default.
DENSE_LIMIT = 2000
#: Above this many free DOFs a dense eigensolution is refused (memory).
DENSE_MAX = 20000
#: Shift of the shift-invert Lanczos, in Hz below zero: ``σ = -(2π·SHIFT_HZ)²`` keeps
#: ``K − σM`` positive definite for a free structure (rigid-body modes). The residual vectors'
#: static shapes use the same factorisation.
SHIFT_HZ = RESIDUAL_SHIFT_HZ


def modes(frame: "Frame", count: Optional[int] = None, max_frequency: Optional[float] = None, *,
          dense: Optional[bool] = None, progress: Optional[bool] = None,
          residual_dofs: Optional[Sequence[Any]] = None, damper_residuals: bool = True) -> ModalBasis:
    """Mass-normalised modes of ``frame`` (``Φᵀ M Φ = I``), lowest first.

    Parameters
    ----------
    frame : Frame
    count : int, optional
        Keep at most this many modes.
    max_frequency : float, optional
        Keep the modes up to this frequency (Hz). Give ``count``, ``max_frequency`` or both.
    dense : bool, optional
        Solve the generalised eigenproblem densely (scipy.linalg.eigh). Default: when the frame
        has at most 2000 free DOFs and a positive definite mass matrix. Otherwise shift-invert
        Lanczos about ``σ = -(2π·1 Hz)²``, with more modes requested until ``max_frequency``
        is passed.
    progress : bool, optional
        Print the stages on stderr (default: when stderr is a terminal).
    residual_dofs : sequence of (node, component), optional
        Add residual vectors for unit loads at these DOFs (typically the mount attachments'
        translations, the outputs and the chassis-load points): the static deflection under
        each load, ``(K − σM)⁻¹ f`` with the shift of the Lanczos run (so a free structure
        needs no inertia relief), M-orthogonalised against the modes and then made mass- and
        stiffness-orthogonal among themselves by a Rayleigh-Ritz eigen-solution on their span
        (as Nastran's RESVEC). They stand in for the modes above the cut-off: their static
        share at those DOFs, which a truncated basis misses, is the main error of a modal
        solution towards the top of its band. Directions the modes already span (to
        ``RESIDUAL_SPANNED`` of the vector's M-norm) or that repeat another vector are dropped;
        so is the part of a static shape that lies on DOFs without mass (a node held only by
        springs): a basis of M-orthonormal columns cannot hold it. The vectors come after
        the modes, with their pseudo-frequencies ``sqrt(φᵀKφ)/2π``; ``basis.residual`` marks
        them and ``basis.residual_dofs`` lists the load DOFs.
    damper_residuals : bool, default True
        With ``residual_dofs``, add the DOFs of the frame's viscous dampers
        (:meth:`Frame.damper_dofs`; their ends on fixed DOFs left out) to them, as Nastran's
        RESVEC does by default: a damper's force is a load on the chassis at every frequency,
        and without its static shape the truncated modes misrepresent it.

    Returns
    -------
    ModalBasis
        Rows for every DOF of the frame (6 per node, zero at supported DOFs), the node ids and
        coordinates of the frame, frequencies in Hz (rigid-body modes at exactly 0), and the
        modal damping ``β = Φᵀ C Φ``: ``diag(α + β ω_k²)`` for Rayleigh damping alone, full when
        the frame has dampers. ``basis.residuals`` holds the backward error of each mode,
        ``‖Kφ − ω²Mφ‖ / ((‖K‖₁ + ω²‖M‖₁) ‖φ‖)`` (large for a residual vector, which is not an
        eigenvector), ``basis.residual`` which columns are residual vectors, and
        ``basis.frame_energy`` the share of each column's kinetic energy in the frame's own mass
        (beams and lumped masses, not the shells; None for a frame without shells).

    Raises
    ------
    InputError
        Neither ``count`` nor ``max_frequency``; a DOF with neither stiffness nor mass; a
        stiffness matrix with a negative eigenvalue; a residual DOF that does not exist or is
        fixed.
    """
    if count is None and max_frequency is None:
        raise InputError("count: give count, max_frequency or both")
    if count is not None:
        count = integer(count, "count")
        if count < 1:
            raise InputError(f"count: expected at least 1 mode, got {count}")
    if max_frequency is not None:
        max_frequency = real_scalar(max_frequency, "max_frequency", positive=True, unit="Hz")
    show = enabled(progress)
    with Progress("modes", enabled=show) as bar:
        k_full, m_full, c_full = frame.matrices()
        free = frame.free_dofs()
        if free.size == 0:
            raise InputError("frame: every DOF is fixed")
        if not isinstance(damper_residuals, (bool, np.bool_)):
            raise InputError(f"damper_residuals: expected True or False, got {damper_residuals!r}")
        residual_rows = _residual_rows(frame, free, residual_dofs)
        if residual_dofs is not None and damper_residuals:
            # A damper's end on a fixed DOF takes no load: only its free ends count.
            fixed = set(frame.fixed_dofs().tolist())
            dampers = [(n, c) for n, c in frame.damper_dofs() if 6 * int(frame.index(n)) + c - 1 not in fixed]
            residual_rows = np.union1d(residual_rows, _residual_rows(frame, free, dampers))
        kf = k_full[free][:, free].tocsc()
        mf = m_full[free][:, free].tocsc()
        dk, dm = kf.diagonal(), mf.diagonal()
        empty = (dk == 0) & (dm == 0)
        if empty.any():
            row = int(free[np.flatnonzero(empty)[0]])
            node = int(frame.node_ids[row // 6])
            raise InputError(f"frame: node {node} component {row % 6 + 1} has neither stiffness nor mass "
                             f"(an unconnected node or rotation?); fix it or connect it")
        nf = free.size
        # Massless DOFs (lumped translational masses, no rotary inertia) have no finite mode:
        # the spectrum has as many finite eigenvalues as DOFs with mass.
        massive = int((dm > 0).sum())
        if dense is not None and not isinstance(dense, (bool, np.bool_)):
            raise InputError(f"dense: expected True, False or None, got {dense!r}")
        if dense is None:
            dense = nf <= DENSE_LIMIT
        if not dense and count is not None and count >= massive - 1:
            dense = True     # ARPACK finds at most (finite modes - 2) eigenpairs
        if dense and nf > DENSE_MAX:
            raise InputError(f"dense: {nf} free DOFs is too many for a dense eigensolution "
                             f"({8 * nf * nf / 2**30:.1f} GiB per matrix); ask for fewer modes (count < {nf - 1})")
        bar.stage(f"{frame.n_dofs} DOF ({nf} free), {'dense' if dense else 'shift-invert Lanczos'}")
        factor = None
        if dense:
            # Scaling by diag(M)^-1/2 first balances translations and rotations (kg vs kg m²),
            # which makes the coupled solution's errors much smaller than the unscaled problem's.
            lam, vec = _dense_modes(kf, mf, dm)
        else:
            lam, vec, factor = _lanczos(kf, mf, count, max_frequency, bar)
            # Rayleigh-Ritz on the subspace found: M-orthonormal and sorted to round-off.
            kr = vec.T @ (kf @ vec)
            mr = vec.T @ (mf @ vec)
            lam, rot = la.eigh((kr + kr.T) / 2, (mr + mr.T) / 2)
            vec = vec @ rot
        k_norm = spla.norm(kf, 1)
        m_norm = spla.norm(mf, 1)
        # A rigid-body eigenvalue is round-off of the mode's own stiffness scale |φ|ᵀ|K||φ|
        # (a few ulps of it, elastic modes many orders more), not of a global ‖K‖/‖M‖ which
        # would zero the first elastic modes of a slender or finely meshed frame.
        tol = 1e3 * np.finfo(float).eps * np.einsum("ik,ik->k", np.abs(vec), abs(kf) @ np.abs(vec))
        if (lam < -tol).any():
            raise InputError(f"frame: the stiffness matrix has a negative eigenvalue ({lam.min():.3g} rad²/s²); "
                             "check for negative springs")
        lam = np.where(np.abs(lam) <= tol, 0.0, lam)
        freq = np.sqrt(lam) / (2 * np.pi)
        keep = np.ones(lam.size, dtype=bool)
        if max_frequency is not None:
            keep &= freq <= max_frequency
        idx = np.flatnonzero(keep)
        if count is not None:
            idx = idx[:count]
        if lam.size == 0:
            raise InputError("frame: no finite mode: no DOF has mass (zero density and no point masses?)")
        if idx.size == 0:
            raise InputError(f"max_frequency: no mode at or below {max_frequency:g} Hz "
                             f"(the lowest is {freq.min():.4g} Hz)")
        lam, freq, vec = lam[idx], freq[idx], vec[:, idx]
        n_eigen = idx.size
        if residual_rows.size:
            lam_r, vec_r = residual_vectors(kf, mf, vec, residual_rows, factor)
            bar.stage(f"{lam_r.size} residual vectors of {residual_rows.size} DOFs"
                      + (f", {np.sqrt(lam_r.min()) / (2 * np.pi):.4g}-{np.sqrt(lam_r.max()) / (2 * np.pi):.4g} Hz"
                         if lam_r.size else " (the modes span them all)"))
            lam = np.concatenate([lam, lam_r])
            freq = np.concatenate([freq, np.sqrt(lam_r) / (2 * np.pi)])
            vec = np.hstack([vec, vec_r])
        residual = (np.linalg.norm(kf @ vec - (mf @ vec) * lam, axis=0)
                    / ((k_norm + lam * m_norm) * np.linalg.norm(vec, axis=0)))
        shapes = np.zeros((frame.n_dofs, vec.shape[1]))
        shapes[free] = vec
        mask = np.arange(vec.shape[1]) >= n_eigen
        if frame.has_dampers:
            beta = vec.T @ (c_full[free][:, free] @ vec)
            damping = (beta + beta.T) / 2
        else:
            # Exact for the residual vectors too: they are K- and M-orthogonal to every column.
            damping = np.diag(frame.alpha + frame.beta * lam)
        basis = ModalBasis(shapes, freq, damping_matrix=damping, nodes=frame.node_ids,
                           coordinates=frame.coordinates, residual=mask)
        basis.residuals = residual
        # Each column's kinetic energy in the frame's own mass (beams, lumped masses), of a total
        # of 1 (Φᵀ M Φ = I): near the frame's share of the mass for a mode of the body structure,
        # near 0 for a local mode of a panel. ModalBasis.select(criterion="global") ranks by it;
        # without shells every mode is the frame's and there is nothing to record.
        if frame.n_shells:
            m_frame = frame.matrices(include_shells=False)[1][free][:, free]
            basis.frame_energy = np.einsum("ik,ik->k", vec, m_frame @ vec)
        if residual_rows.size:
            rows = free[residual_rows]
            basis.residual_dofs = np.column_stack([frame.node_ids[rows // 6], rows % 6 + 1]).astype(np.int64)
        bar.stage(f"{n_eigen} modes, {freq[0]:.4g}-{freq[n_eigen - 1]:.4g} Hz, max backward error "
                  f"{residual[:n_eigen].max():.1e}")
    return basis


def _labels(residual_dofs: Any) -> Any:
    if isinstance(residual_dofs, (str, bytes)) or not hasattr(residual_dofs, "__iter__"):
        raise InputError(f"residual_dofs: expected a sequence of (node, component) pairs, got {residual_dofs!r}")
    return residual_dofs


def _residual_rows(frame: "Frame", free: np.ndarray, residual_dofs: Optional[Sequence[Any]]) -> np.ndarray:
    """Positions in ``free`` of the residual DOFs (sorted, unique); InputError for a bad one."""
    if residual_dofs is None:
        return np.zeros(0, dtype=np.int64)
    residual_dofs = _labels(residual_dofs)
    position = np.full(frame.n_dofs, -1, dtype=np.int64)
    position[free] = np.arange(free.size)
    out = []
    for i, label in enumerate(residual_dofs):
        node, comp = dof_label(label, f"residual_dofs[{i}]")
        row = 6 * int(frame.index(node, f"residual_dofs[{i}]")) + comp - 1
        if position[row] < 0:
            raise InputError(f"residual_dofs[{i}]: node {node} component {comp} is fixed (no load can act there)")
        out.append(int(position[row]))
    return np.unique(np.asarray(out, dtype=np.int64))


def _shifted_factor(kf: sp.csc_matrix, mf: sp.csc_matrix) -> Any:
    """Sparse LU of ``K − σM`` (σ = -(2π·SHIFT_HZ)²), symmetric ordering, no pivoting.

    K − σM is symmetric positive definite for a positive semi-definite K, so the diagonal
    pivots are safe (a 64k-DOF frame factorises in about a second this way, against minutes
    with SuperLU's default pivoting).
    """
    sigma = -(2 * np.pi * SHIFT_HZ) ** 2
    try:
        return spla.splu((kf - sigma * mf).tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                         options=dict(SymmetricMode=True))
    except RuntimeError:
        raise InputError("frame: K - σM is singular (a mechanism without mass?)") from None


def residual_vectors(kf: sp.spmatrix, mf: sp.spmatrix, vec: np.ndarray, rows: np.ndarray,
                     factor: Any = None) -> "tuple[np.ndarray, np.ndarray]":
    """Residual vectors for unit loads at ``rows`` of the free DOFs, orthogonal to the modes ``vec``.

    Returns ``(λ, X)``: pseudo-eigenvalues (rad²/s², ascending) and the vectors (nf, r'),
    ``Xᵀ M X = I``, ``Xᵀ K X = diag(λ)``, ``Xᵀ M vec = 0``, ``Xᵀ K vec = 0`` for
    M-orthonormal eigenvectors ``vec``; r' <= len(rows) after dropping the directions the
    modes or the other vectors already span (:data:`ptcoupling.basis.RESIDUAL_SPANNED`).
    ``factor``: a factorisation of ``K − σM`` with a ``solve`` method, if one is at hand.
    """
    nf = kf.shape[0]
    loads = np.zeros((nf, rows.size))
    loads[rows, np.arange(rows.size)] = 1.0
    lu = _shifted_factor(kf, mf) if factor is None else factor
    x = lu.solve(loads)
    norm0 = np.sqrt(np.einsum("ij,ij->j", x, mf @ x))
    # Twice: one Gram-Schmidt pass against M-orthonormal modes leaves round-off of the size of
    # the removed part, the second takes it to round-off of what remains.
    for _ in range(2):
        x -= vec @ (vec.T @ (mf @ x))
    norm = np.sqrt(np.maximum(np.einsum("ij,ij->j", x, mf @ x), 0.0))
    fresh = norm > RESIDUAL_SPANNED * norm0
    if not fresh.any():
        return np.zeros(0), np.zeros((nf, 0))
    x = x[:, fresh] / norm[fresh]
    lam, t = residual_ritz(x.T @ (mf @ x), x.T @ (kf @ x))
    x = x @ t
    x -= vec @ (vec.T @ (mf @ x))
    return lam, x


def _dense_modes(kf: sp.csc_matrix, mf: sp.csc_matrix, dm: np.ndarray) -> "tuple[np.ndarray, np.ndarray]":
    """All finite eigenpairs by a dense solve; massless DOFs are condensed out statically (exact)."""
    has_mass = dm > 0
    k_dense = kf.toarray()
    m_dense = mf.toarray()
    slave = ~has_mass
    if slave.any():
        if np.abs(m_dense[slave]).max() > 0:
            raise InputError("frame: the mass matrix couples DOFs without mass to others (not positive semi-definite)")
        kss = k_dense[np.ix_(slave, slave)]
        ksm = k_dense[np.ix_(slave, has_mass)]
        try:
            recover = -la.solve(kss, ksm, assume_a="sym")     # u_s = -K_ss⁻¹ K_sm u_m
        except la.LinAlgError:
            raise InputError("frame: the DOFs without mass are not held by any stiffness (a mechanism)") from None
        k_dense = k_dense[np.ix_(has_mass, has_mass)] + k_dense[np.ix_(has_mass, slave)] @ recover
        m_dense = m_dense[np.ix_(has_mass, has_mass)]
    # Scaling by diag(M)^-1/2 first balances translations and rotations (kg vs kg m²), which
    # makes the coupled solution's errors much smaller than the unscaled problem's.
    scale = 1.0 / np.sqrt(dm[has_mass])
    ks = k_dense * scale[:, None] * scale[None, :]
    ms = m_dense * scale[:, None] * scale[None, :]
    try:
        lam, v = la.eigh((ks + ks.T) / 2, (ms + ms.T) / 2)
    except la.LinAlgError:
        raise InputError("frame: the mass matrix is not positive definite on the DOFs with mass") from None
    v = v * scale[:, None]
    vec = np.zeros((dm.size, v.shape[1]))
    vec[has_mass] = v
    if slave.any():
        vec[slave] = recover @ v
    return lam, vec


def _modes_below(kf: sp.csc_matrix, mf: sp.csc_matrix, max_frequency: float) -> Optional[int]:
    """How many eigenvalues lie below (2π f_max)², from the signs of the pivots of K − ω²M.

    Sylvester's law of inertia: for P(K − ω²M)Pᵀ = L D Lᵀ the number of negative entries of D
    is the number of eigenvalues below ω². SuperLU in symmetric mode without pivoting gives
    that factorisation (checked: row and column permutations equal). None when it could not
    (a pivot had to leave the diagonal, or ω² is an eigenvalue to machine precision).
    """
    shift = (2 * np.pi * max_frequency) ** 2
    try:
        lu = spla.splu((kf - shift * mf).tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options=dict(SymmetricMode=True))
    except RuntimeError:
        return None
    if not np.array_equal(lu.perm_r, lu.perm_c):
        return None
    pivots = lu.U.diagonal()
    if not np.isfinite(pivots).all() or (pivots == 0).any():
        return None
    return int((pivots < 0).sum())


def _lanczos(kf: sp.csc_matrix, mf: sp.csc_matrix, count: Optional[int], max_frequency: Optional[float],
             bar: Progress) -> "tuple[np.ndarray, np.ndarray, Any]":
    """Eigenpairs nearest above σ by shift-invert.

    With ``max_frequency`` the number of modes below it is counted first (one more sparse
    factorisation) so one Lanczos run suffices; if it cannot be counted, more modes are
    requested until max_frequency is passed.
    """
    sigma = -(2 * np.pi * SHIFT_HZ) ** 2
    lu = _shifted_factor(kf, mf)
    # K is positive semi-definite, so K − σM (σ < 0) is positive definite: a negative pivot
    # reveals a negative stiffness even where no computed eigenvalue would show it.
    if np.array_equal(lu.perm_r, lu.perm_c) and (lu.U.diagonal() < 0).any():
        raise InputError("frame: the stiffness matrix is not positive semi-definite (negative springs?)")
    op = spla.LinearOperator(kf.shape, matvec=lu.solve, dtype=np.float64)
    bar.stage(f"factorised K - σM (nnz(L+U) = {lu.L.nnz + lu.U.nnz})")
    limit = max(1, int((mf.diagonal() > 0).sum()) - 2)     # finite modes ARPACK can return
    wanted = count
    below = None if max_frequency is None else _modes_below(kf, mf, max_frequency)
    if below is not None:
        bar.stage(f"{below} modes below {max_frequency:g} Hz (Sylvester inertia of K - ω²M)")
        if below == 0:
            raise InputError(f"max_frequency: no mode at or below {max_frequency:g} Hz")
        # One Lanczos run for exactly the modes wanted, plus one to see past the cut-off.
        wanted = below + 1 if count is None else min(count, below + 1)
    k = wanted if wanted is not None else 40
    while True:
        k = min(k, limit)
        ncv = min(limit + 2, max(2 * k + 1, k + 40))
        try:
            lam, vec = spla.eigsh(kf, k=k, M=mf, sigma=sigma, which="LM", OPinv=op, ncv=ncv)
        except spla.ArpackError as exc:
            raise InputError(f"count: the Lanczos run for {k} modes failed ({exc}); ask for fewer modes "
                             f"or use dense=True") from None
        order = np.argsort(lam)
        lam, vec = lam[order], vec[:, order]
        top = np.sqrt(max(lam[-1], 0.0)) / (2 * np.pi)
        bar.stage(f"{k} modes up to {top:.4g} Hz")
        # Done when past the cut-off, or when the modes asked for are all there; a low
        # inertia count (it should not happen) falls through to growing the request.
        if max_frequency is None or top > max_frequency or (count is not None and k >= count) or k >= limit:
            return lam, vec, lu
        # Not past max_frequency yet: grow the request by the observed mode density.
        k = int(min(2.0, 1.15 * max_frequency / max(top, 1e-12)) * k) + 10
