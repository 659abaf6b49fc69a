"""The chassis modal basis."""

from __future__ import annotations

from typing import Any, Dict, Iterable, List, Optional, Tuple

import numpy as np

from .errors import InputError
from ._validate import dof_label, integer, integer_array, real_array, real_scalar


def _modal_damping(damping_matrix: Any, n: int) -> Tuple[Optional[np.ndarray], Optional[np.ndarray]]:
    """(full β or None, diagonal β or None) from a ``damping_matrix`` argument: (n, n), or (n,)
    for the diagonal, in rad/s; symmetric and positive semi-definite (a negative direction
    would feed energy in)."""
    beta = real_array(damping_matrix, "damping_matrix", unit="rad/s")
    if beta.shape == (n,):
        if (beta < 0).any():
            raise InputError("damping_matrix: expected diagonal entries >= 0 (negative damping)")
        return None, beta
    if beta.shape != (n, n):
        raise InputError(f"damping_matrix: expected shape ({n}, {n}) or ({n},) (the diagonal of β) in rad/s, "
                         f"got {beta.shape}")
    scale = max(np.abs(beta).max(), 1e-300)
    if np.abs(beta - beta.T).max() > 1e-9 * scale:
        raise InputError("damping_matrix: expected a symmetric matrix (β = Φᵀ C Φ)")
    if (np.diag(beta) < 0).any():
        raise InputError("damping_matrix: expected diagonal entries >= 0 (negative damping)")
    if np.count_nonzero(beta - np.diag(np.diag(beta))) == 0:
        # A diagonal β given as a matrix takes the fast diagonal path.
        return None, _read_only(np.diag(beta).copy())
    # Exactly symmetric (the dense solve reads one triangle or both depending on its route).
    beta = 0.5 * (beta + beta.T)
    # Positive semi-definite up to rounding: Cholesky of β shifted by a few ulps of its size.
    try:
        np.linalg.cholesky(beta + (n * 1e-13 * scale) * np.eye(n))
    except np.linalg.LinAlgError:
        low = float(np.linalg.eigvalsh(beta)[0])
        raise InputError(f"damping_matrix: expected a positive semi-definite matrix (β = Φᵀ C Φ with C >= 0); "
                         f"its smallest eigenvalue is {low:.3g} rad/s, negative damping") from None
    return _read_only(beta), None


#: Static shapes of residual vectors are ``(K − σM)⁻¹ f`` with ``σ = -(2π·RESIDUAL_SHIFT_HZ)²``:
#: positive definite for a free structure (no inertia relief needed), and the shift of the
#: Lanczos factorisation of :mod:`ptcoupling.fe`, whose factors the vectors reuse.
RESIDUAL_SHIFT_HZ = 1.0
#: A residual direction whose share left after removing what the other columns span is below
#: this (relative, in the M-norm) is already in the basis, and is dropped.
RESIDUAL_SPANNED = 1e-8


def residual_ritz(gram: np.ndarray, stiffness: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Rayleigh-Ritz on the span of candidate residual vectors, dropping dependent directions.

    ``gram`` (r, r) = ``Xᵀ M X`` and ``stiffness`` (r, r) = ``Xᵀ K X`` of candidates X
    already M-orthogonal to the modes. Returns ``(λ, T)``: pseudo-eigenvalues (rad²/s²,
    ascending, >= 0) and T (r, r') with ``(XT)ᵀ M (XT) = I``, ``(XT)ᵀ K (XT) = diag(λ)``;
    the directions of ``gram`` below ``RESIDUAL_SPANNED`` of its largest are left out.
    """
    w, q = np.linalg.eigh((gram + gram.T) / 2)
    # Eigenvalues of the Gram matrix are squared M-norms.
    keep = w > RESIDUAL_SPANNED ** 2 * max(float(w.max()), 0.0) if w.size else np.zeros(0, dtype=bool)
    if not keep.any():
        return np.zeros(0), np.zeros((gram.shape[0], 0))
    s = q[:, keep] / np.sqrt(w[keep])
    kr = s.T @ stiffness @ s
    lam, rot = np.linalg.eigh((kr + kr.T) / 2)
    return np.maximum(lam, 0.0), s @ rot


def _read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


class ModalBasis:
    """Mass-normalised mode shapes of the chassis (with its suspension, without the mounts).

    Parameters
    ----------
    shapes : array_like, shape (N, n)
        Real mode shapes Φ, mass-normalised (``Φᵀ M Φ = I``), translations in m and rotations in
        rad per unit modal coordinate, global axes. The basis keeps its own read-only copy, so
        that changing the caller's array afterwards changes nothing; a read-only float64 array
        (``a.flags.writeable = False``, a read-only memory map) is kept without the copy.
    frequencies : array_like, shape (n,)
        Natural frequencies in Hz, >= 0 (rigid-body modes at 0).
    damping : float or array_like of shape (n,), default 0
        Modal damping ratio ζ_k, >= 0: ``β = diag(2 ζ_k ω_k)``.
    damping_matrix : array_like, shape (n, n) or (n,), optional
        The full modal damping matrix ``β = Φᵀ C Φ`` in rad/s (symmetric, positive
        semi-definite), for non-proportional damping such as discrete dampers; or, shape (n,),
        the diagonal of a diagonal β in rad/s (``β_kk = 2 ζ_k ω_k``, also for 0 Hz modes, which
        have no ratio). Excludes a nonzero ``damping``.
    nodes : array_like of int, shape (N/6,), optional
        Node ids, rows node-major ``T1 T2 T3 R1 R2 R3`` per node.
    dofs : array_like of int, shape (N, 2), optional
        ``(node id, component 1..6)`` of each row, for other layouts (solids have 3 DOF per node).
        Give ``nodes`` or ``dofs``, not both; with neither, ``nodes = 1 .. N/6``.
    coordinates : array_like, shape (N_nodes, 3), optional
        Node coordinates (m), in the order of ``node_ids``.
    residual : array_like of bool, shape (n,), optional
        True for the columns that are residual vectors (static shapes added to the modes to
        stand in for the truncated ones, made mass- and stiffness-orthogonal, each with a
        pseudo-frequency; see :func:`ptcoupling.fe.modes`) rather than eigenvectors. Default:
        none. They enter the coupled solution like modes; :meth:`select` keeps them.

    Attributes
    ----------
    shapes : ndarray (N, n), read-only
        Φ as given (or the basis's own copy).
    frequencies : ndarray (n,)
        Natural frequencies (Hz).
    node_ids : ndarray (N_nodes,) of int
        The node ids, in the order of their first row.
    dofs : ndarray (N, 2) of int
        ``(node id, component 1..6)`` of each row of ``shapes``.
    coordinates : ndarray (N_nodes, 3) or None
        Node coordinates (m), in the order of ``node_ids``.
    residual : ndarray (n,) of bool, read-only
        True for the columns that are residual vectors (see the parameter); ``n_residual``
        counts them.
    residual_dofs : ndarray (r, 2) of int or None
        ``(node, component)`` of the unit loads the residual vectors were made for, when known
        (:func:`ptcoupling.fe.modes` records them); :meth:`select` re-forms the vectors from
        them.
    frame_energy : ndarray (n,) or None
        The share of each column's kinetic energy in the chassis's frame (beams and lumped
        masses, not the panels), of 1, when the basis was computed here from a frame with
        shells (:func:`ptcoupling.fe.modes`): high for a mode of the body structure, near 0
        for a local panel mode; :meth:`select` ranks by it with ``criterion="global"``. NaN
        for a residual vector re-formed by :meth:`select`.
    residuals : ndarray (n,) or None
        Backward error of each column when the basis was computed here (:mod:`ptcoupling.fe`),
        ``‖Kφ − ω²Mφ‖ / ((‖K‖₁ + ω²‖M‖₁) ‖φ‖)``: round-off for a mode, large for a residual
        vector (not an eigenvector).
    kept_modes : ndarray (n,) of int or None
        After :meth:`select`: the index of each column in the basis it was selected from
        (-1 for a residual vector re-formed there).
    selection : str or None
        After :meth:`select`: what was kept and why.
    metadata : dict
        Where the basis came from (``source``, ``normalisation``, unit scaling, frames...), as
        plain str/number values; filled by the readers, kept by :meth:`save`.

    Examples
    --------
    >>> import numpy as np, ptcoupling as ptc
    >>> basis = ptc.ModalBasis(np.eye(12)[:, :2], [5.0, 8.0], damping=0.02, nodes=[10, 20])
    >>> basis.row(20, 3), basis.n_modes
    (8, 2)
    """

    def __init__(self, shapes: Any, frequencies: Any, damping: Any = 0.0, damping_matrix: Any = None,
                 nodes: Any = None, dofs: Any = None, coordinates: Any = None, residual: Any = None) -> None:
        phi = real_array(shapes, "shapes", (None, None))
        n_dof, n = phi.shape
        if n == 0 or n_dof == 0:
            raise InputError(f"shapes: expected at least one mode and one DOF, got shape {phi.shape}")
        self.shapes = phi
        self.frequencies = real_array(frequencies, "frequencies", (n,), nonnegative=True, unit="Hz")
        zeta = real_array(damping, "damping", nonnegative=True)
        if zeta.ndim == 0:
            zeta = np.full(n, float(zeta))
        elif zeta.shape != (n,):
            raise InputError(f"damping: expected a scalar or shape ({n},) modal damping ratios, got {zeta.shape}")
        if damping_matrix is not None:
            if (zeta != 0).any():
                raise InputError("damping: give either modal damping ratios or damping_matrix, not both")
            self._beta_full, self._beta_diag = _modal_damping(damping_matrix, n)
        else:
            self._beta_full = None
            self._beta_diag = 2.0 * zeta * self.omega
        self._labels(nodes, dofs, n_dof)
        if residual is None:
            mask = np.zeros(n, dtype=bool)
        else:
            mask = np.asarray(residual)
            if mask.dtype != bool or mask.shape != (n,):
                raise InputError(f"residual: expected a boolean mask of shape ({n},), got {mask.dtype} {mask.shape}")
            mask = mask.copy()
        self.residual = _read_only(mask)
        self._residual_dofs: Optional[np.ndarray] = None
        self._frame_energy: Optional[np.ndarray] = None
        self.residuals: Optional[np.ndarray] = None
        self.kept_modes: Optional[np.ndarray] = None
        self.selection: Optional[str] = None
        self.metadata: Dict[str, Any] = {}
        if coordinates is None:
            self.coordinates = None
        else:
            self.coordinates = real_array(coordinates, "coordinates", (len(self.node_ids), 3), unit="m")

    def _labels(self, nodes: Any, dofs: Any, n_dof: int) -> None:
        if nodes is not None and dofs is not None:
            raise InputError("nodes: give either nodes or dofs, not both")
        if dofs is None:
            if n_dof % 6:
                raise InputError(f"nodes: shapes has {n_dof} rows, not 6 per node; give dofs=(N, 2) labels instead")
            ids = (np.arange(1, n_dof // 6 + 1, dtype=np.int64) if nodes is None
                   else integer_array(nodes, "nodes", (n_dof // 6,)))
            uniq, counts = np.unique(ids, return_counts=True)
            if (counts > 1).any():
                raise InputError(f"nodes: duplicate node ids {uniq[counts > 1][:5].tolist()}")
            self.node_ids = ids
            self._node_index: Optional[Dict[int, int]] = {int(v): i for i, v in enumerate(ids)}
            self._dof_row: Optional[Dict[Tuple[int, int], int]] = None
            self.dofs = np.column_stack([np.repeat(ids, 6), np.tile(np.arange(1, 7), ids.size)])
        else:
            lab = integer_array(dofs, "dofs", (n_dof, 2))
            if ((lab[:, 1] < 1) | (lab[:, 1] > 6)).any():
                raise InputError("dofs: components must be 1..6 (T1 T2 T3 R1 R2 R3)")
            uniq, counts = np.unique(lab, axis=0, return_counts=True)
            if (counts > 1).any():
                raise InputError(f"dofs: duplicate (node, component) labels {uniq[counts > 1][:5].tolist()}")
            self.dofs = lab
            _, first = np.unique(lab[:, 0], return_index=True)
            self.node_ids = lab[np.sort(first), 0]
            self._node_index = None
            self._dof_row = {(int(a), int(b)): i for i, (a, b) in enumerate(lab)}

    @property
    def n_modes(self) -> int:
        """Number of modes n (columns of ``shapes``)."""
        return self.shapes.shape[1]

    @property
    def residual_dofs(self) -> Optional[np.ndarray]:
        """``(node, component)`` (r, 2) of the residual vectors' unit loads, read-only, or None."""
        return self._residual_dofs

    @residual_dofs.setter
    def residual_dofs(self, value: Any) -> None:
        if value is None:
            self._residual_dofs = None
            return
        labels = integer_array(value, "residual_dofs")
        if labels.ndim != 2 or labels.shape[1] != 2:
            raise InputError(f"residual_dofs: expected shape (r, 2) (node, component), got {labels.shape}")
        self.rows([tuple(r) for r in labels], "residual_dofs")     # every load on a row of the basis
        self._residual_dofs = _read_only(labels.astype(np.int64, copy=True))

    @property
    def frame_energy(self) -> Optional[np.ndarray]:
        """Each column's share of kinetic energy in the chassis's frame (n,), read-only, or None."""
        return self._frame_energy

    @frame_energy.setter
    def frame_energy(self, value: Any) -> None:
        if value is None:
            self._frame_energy = None
            return
        share = np.array(value, dtype=np.float64)
        if share.shape != (self.n_modes,):
            raise InputError(f"frame_energy: expected shape ({self.n_modes},), got {share.shape}")
        self._frame_energy = _read_only(share)

    @property
    def n_residual(self) -> int:
        """Number of residual vectors among the columns (see :attr:`residual`)."""
        return int(self.residual.sum())

    @property
    def n_dofs(self) -> int:
        """Number of DOF rows N of ``shapes``."""
        return self.shapes.shape[0]

    @property
    def omega(self) -> np.ndarray:
        """Natural angular frequencies ω_k (rad/s), shape (n,)."""
        return 2.0 * np.pi * self.frequencies

    @property
    def layout(self) -> str:
        """How the rows are labelled: ``"nodes"`` (six rows per node, node-major, see
        ``node_ids``) or ``"dofs"`` (a ``(node, component)`` per row, see ``dofs``)."""
        return "nodes" if self._node_index is not None else "dofs"

    @property
    def is_diagonal_damping(self) -> bool:
        """True when β is diagonal (ratios given, or a damping_matrix with no off-diagonal entry)."""
        return self._beta_full is None

    def modal_damping_diagonal(self) -> np.ndarray:
        """The diagonal of β (n,) in rad/s (``2 ζ_k ω_k`` for damping ratios), a copy; with
        :attr:`is_diagonal_damping` the whole of β, without forming the n × n matrix."""
        return (self._beta_diag if self._beta_full is None else np.diag(self._beta_full)).copy()

    def modal_damping_matrix(self) -> np.ndarray:
        """β (n, n) in rad/s: ``diag(2 ζ_k ω_k)`` or the full matrix given."""
        return np.diag(self._beta_diag) if self._beta_full is None else self._beta_full.copy()

    def row(self, node: int, component: int, name: str = "node") -> int:
        """Row of Φ holding (node, component 1..6); :class:`~ptcoupling.InputError` if absent or not integers."""
        node, component = integer(node, f"{name} id"), integer(component, f"{name} component")
        if not 1 <= component <= 6:
            raise InputError(f"{name}: component must be 1..6 (T1 T2 T3 R1 R2 R3), got {component}")
        if self._node_index is not None:
            index = self._node_index.get(node)
            if index is None:
                raise InputError(f"{name}: node {node} is not in the chassis basis")
            return 6 * index + component - 1
        row = self._dof_row.get((node, component))
        if row is None:
            if not any(k[0] == node for k in self._dof_row):
                raise InputError(f"{name}: node {node} is not in the chassis basis")
            raise InputError(f"{name}: node {node} has no component {component} in the chassis basis")
        return row

    def rows(self, labels: Iterable[Any], name: str = "outputs") -> np.ndarray:
        """Rows of Φ for a sequence of (node, component) labels, shape (k,) int64."""
        out: List[int] = []
        for i, label in enumerate(labels):
            node, comp = dof_label(label, f"{name}[{i}]")
            out.append(self.row(node, comp, f"{name}[{i}]"))
        return np.asarray(out, dtype=np.int64)

    def with_damping(self, zeta: Any = None, damping_matrix: Any = None, *,
                     only_undamped: bool = False) -> "ModalBasis":
        """The same basis with another modal damping (this one is left as it is).

        Parameters
        ----------
        zeta : float or array_like of shape (n,), optional
            Modal damping ratios ζ_k >= 0: ``β = diag(2 ζ_k ω_k)``.
        damping_matrix : array_like, shape (n, n) or (n,), optional
            β in rad/s, as for the constructor. Give ``zeta`` or ``damping_matrix``.
        only_undamped : bool, default False
            Give the new damping only to the modes that have none (a zero row and column of
            β; ``zeta`` only): what a reader's ``damping=`` and a case file's
            ``chassis.damping`` mean, so that damping the file holds is kept.

        Examples
        --------
        >>> import numpy as np, ptcoupling as ptc
        >>> basis = ptc.ModalBasis(np.eye(12)[:, :2], [5.0, 8.0], damping=[0.0, 0.05])
        >>> basis.with_damping(0.02, only_undamped=True).modal_damping_matrix().diagonal() / (2 * basis.omega)
        array([0.02, 0.05])
        """
        if (zeta is None) == (damping_matrix is None):
            raise InputError("zeta: give either zeta or damping_matrix")
        n = self.n_modes
        if zeta is not None:
            ratios = real_array(zeta, "zeta", nonnegative=True)
            if ratios.shape not in ((), (n,)):
                raise InputError(f"zeta: expected a scalar or shape ({n},) modal damping ratios, got {ratios.shape}")
            new = np.diag(np.broadcast_to(2.0 * ratios * self.omega, (n,)))
        else:
            if only_undamped:
                raise InputError("only_undamped: applies to zeta (damping ratios), not to a damping_matrix")
            full, diagonal = _modal_damping(damping_matrix, n)
            new = full if full is not None else np.diag(diagonal)
        if only_undamped:
            if self.is_diagonal_damping:
                old = self.modal_damping_diagonal()
                new = np.diag(np.where(old == 0, new.diagonal(), old))
            else:
                old = self.modal_damping_matrix()
                undamped = ~(old != 0).any(axis=0)
                new = np.where(np.outer(undamped, undamped), new, old)
        out = self._derived(self.shapes, self.frequencies, new)
        out.residuals, out.kept_modes, out.selection = self.residuals, self.kept_modes, self.selection
        out.residual_dofs, out.frame_energy = self.residual_dofs, self.frame_energy
        return out

    def with_diagonal_damping(self) -> "ModalBasis":
        """The same basis with only the diagonal of β kept (the assumption of the paper's §4.3).

        Needed by ``method="diagonal"`` (eq. 40) on a basis with non-proportional damping; the
        dropped off-diagonal terms are a further approximation, to be checked against the
        full β (e.g. with ``method="exact"`` on the original basis).
        """
        out = self._derived(self.shapes, self.frequencies, np.diag(self.modal_damping_matrix().diagonal()))
        out.residuals, out.kept_modes, out.selection = self.residuals, self.kept_modes, self.selection
        out.residual_dofs, out.frame_energy = self.residual_dofs, self.frame_energy
        return out

    def with_residual(self, residual: Any, residual_dofs: Any = None) -> "ModalBasis":
        """The same columns with ``residual`` (bool mask (n,), or column indices) marking the
        residual vectors; e.g. for a basis read from a file that does not say which they are
        (Nastran's OP2 does not, see :func:`ptcoupling.io.op2.read_op2`). ``residual_dofs``
        ((r, 2) node, component), if known, lets :meth:`select` re-form them.

        Examples
        --------
        >>> import numpy as np, ptcoupling as ptc
        >>> b = ptc.ModalBasis(np.eye(12)[:, :3], [5.0, 8.0, 140.0], damping=0.02).with_residual([2])
        >>> b.residual.tolist(), b.n_residual
        ([False, False, True], 1)
        """
        n = self.n_modes
        mask = np.asarray(residual)
        if mask.dtype != bool:
            idx = integer_array(residual, "residual").reshape(-1)
            if ((idx < 0) | (idx >= n)).any():
                raise InputError(f"residual: expected column indices in 0..{n - 1} or a boolean mask of shape ({n},)")
            mask = np.zeros(n, dtype=bool)
            mask[idx] = True
        elif mask.shape != (n,):
            raise InputError(f"residual: expected a boolean mask of shape ({n},), got {mask.shape}")
        out = self._derived(self.shapes, self.frequencies, self.modal_damping_matrix() if not self.is_diagonal_damping
                            else self.modal_damping_diagonal(), mask)
        out.residuals, out.kept_modes, out.selection = self.residuals, self.kept_modes, self.selection
        out.frame_energy = self.frame_energy
        out.residual_dofs = self.residual_dofs if residual_dofs is None else residual_dofs
        return out

    # Readers and writers live in ptcoupling.io (optional dependencies load on first use).
    @classmethod
    def from_op2(cls, path: Any, subcase: Optional[int] = None, nodes: Any = None,
                 scale: Any = None, damping: Any = None) -> "ModalBasis":
        """Read a Nastran SOL 103 OP2 file (needs the ``nastran`` extra); see
        :func:`ptcoupling.io.op2.read_op2`. SOL 103 eigenvectors carry no damping:
        ``damping`` (ζ, a scalar or one per mode) gives it, as
        ``with_damping(damping, only_undamped=True)``."""
        from .io.op2 import read_op2
        basis = read_op2(path, subcase=subcase, nodes=nodes, scale=scale)
        return basis if damping is None else basis.with_damping(damping, only_undamped=True)

    @classmethod
    def from_uff(cls, path: Any, damping: Any = None, **options: Any) -> "ModalBasis":
        """Read a Universal File (datasets 15/2411 nodes, 55 modes, 164 units; needs the ``uff``
        extra); see :func:`ptcoupling.io.uff.read_uff_basis` for the options. ``damping`` (ζ)
        is given only to the modes whose damping ratio in the file is zero (the file's own
        ratios are kept): ``with_damping(damping, only_undamped=True)``."""
        from .io.uff import read_uff_basis
        basis = read_uff_basis(path, **options)
        return basis if damping is None else basis.with_damping(damping, only_undamped=True)

    def to_uff(self, path: Any, **options: Any) -> None:
        """Write the basis as Universal File datasets 164, 2411 and 55; see
        :func:`ptcoupling.io.uff.write_uff_basis`. Dataset 55's fixed E13.5 fields hold 6
        significant digits: use :meth:`save` for a lossless copy."""
        from .io.uff import write_uff_basis
        write_uff_basis(self, path, **options)

    def save(self, path: Any) -> None:
        """Save to ``.npz`` (no pickle) or ``.h5``/``.hdf5`` (h5py); see
        :func:`ptcoupling.io.native.save_basis`."""
        from .io.native import save_basis
        save_basis(self, path)

    @classmethod
    def load(cls, path: Any) -> "ModalBasis":
        """Load a basis written by :meth:`save`; see :func:`ptcoupling.io.native.load_basis`."""
        from .io.native import load_basis
        return load_basis(path)

    def _derived(self, shapes: np.ndarray, frequencies: np.ndarray, damping_matrix: np.ndarray,
                 residual: Optional[np.ndarray] = None) -> "ModalBasis":
        """A basis with this one's row labels and coordinates (and residual mask, same columns)."""
        labels = dict(nodes=self.node_ids) if self._node_index is not None else dict(dofs=self.dofs)
        out = ModalBasis(shapes, frequencies, damping_matrix=damping_matrix, coordinates=self.coordinates,
                         residual=self.residual if residual is None else residual, **labels)
        out.metadata = dict(self.metadata)
        return out

    def participation(self, dofs: Iterable[Any], weighting: str = "flexibility",
                      reference_frequency: float = 1.0) -> np.ndarray:
        """Share of each mode at the given DOFs, shape (n,), the largest eigenvector's equal to 1.

        Parameters
        ----------
        dofs : sequence of (node, component)
            Where the chassis is coupled and observed (the mount nodes' translations, outputs).
        weighting : {"flexibility", "amplitude"}, default "flexibility"
            ``"flexibility"``: ``p_k ∝ Σ_r φ_rk² / max(ω_k, ω_ref)²``, the mode's share of the
            receptance at those DOFs below its resonance (for mass-normalised shapes), so a
            low mode that moves the mounts outranks a high one of the same amplitude.
            ``"amplitude"``: ``p_k ∝ Σ_r φ_rk²``, the plain share of motion there ("global"
            modes high, local modes of a panel or bracket near 0).
        reference_frequency : float, default 1
            ``ω_ref / 2π`` (Hz), the floor of ω_k in the flexibility weighting (rigid-body
            modes have ω_k = 0).

        Notes
        -----
        On the beam city bus (mounts and driver's seat), selecting by flexibility kept the
        seat response's peaks far better than selecting by amplitude, which dropped a
        suspension mode.
        """
        rows = self.rows(dofs, "dofs")
        if rows.size == 0:
            raise InputError("dofs: expected at least one (node, component) pair")
        energy = np.einsum("rk,rk->k", self.shapes[rows], self.shapes[rows])
        if weighting == "flexibility":
            w_ref = 2 * np.pi * real_scalar(reference_frequency, "reference_frequency", positive=True, unit="Hz")
            energy = energy / np.maximum(self.omega, w_ref) ** 2
        elif weighting != "amplitude":
            raise InputError(f"weighting: expected 'flexibility' or 'amplitude', got {weighting!r}")
        # Scaled by the largest eigenvector's share: a residual vector (a static shape at
        # these very DOFs) would otherwise set the scale of a threshold.
        eigen = energy[~self.residual] if (~self.residual).any() else energy
        top = eigen.max()
        return energy / top if top > 0 else energy

    def select(self, band: Any = None, *, dofs: Optional[Iterable[Any]] = None, threshold: Optional[float] = None,
               count: Optional[int] = None, indices: Any = None, weighting: str = "flexibility",
               reference_frequency: float = 1.0, residual: bool = True,
               criterion: str = "participation") -> "ModalBasis":
        """A basis with a subset of the modes (condensation), saying which it kept.

        The criteria combine (a mode is kept when it passes all of those given):

        Parameters
        ----------
        band : (f_min, f_max), optional
            Keep the modes with f_min <= f <= f_max (Hz).
        dofs : sequence of (node, component), optional
            The DOFs the participation is measured at (typically the mount nodes' translations
            and the outputs), see :meth:`participation`. Needed by ``threshold`` and ``count``.
        weighting, reference_frequency
            How participation is measured, see :meth:`participation`.
        criterion : {"participation", "global"}, default "participation"
            What ``threshold`` and ``count`` rank by. ``"participation"``: the participation at
            ``dofs`` (see :meth:`participation`). ``"global"``: the share of the mode's kinetic
            energy in the chassis's frame (:attr:`frame_energy`: beams and lumped masses, not
            the panels), which keeps the modes of the body structure and drops the local modes
            of the panels, the paper's "global" modes; ``dofs`` is not needed.
        threshold : float, optional
            Keep the modes whose participation at ``dofs`` (normalised to a largest of 1), or
            whose frame energy share (``criterion="global"``), is at least this (0..1).
        count : int, optional
            Keep the ``count`` modes that rank highest (after ``band`` and ``threshold``), e.g.
            the paper's 105 global modes of 270.
        indices : array_like of int, optional
            Keep these modes (0-based, into this basis).
        residual : bool, default True
            Keep residual vectors whatever the criteria: they stand in for the modes the
            basis leaves out, and more so once modes are dropped. The criteria (``band``,
            ``threshold``, ``count``, ``indices``) choose among the eigenvectors only. When
            the basis knows the vectors' load DOFs (:attr:`residual_dofs`) and modes above
            the highest kept one are dropped, the vectors are re-formed so that they hold
            the static share of those modes as well: from those columns ``ψ_k`` and the old
            vectors, ``x_j = Σ_k ψ_k ψ_kᵀ f_j / (ω_k² − σ)`` for each load ``f_j`` (σ the
            residual shift), then made mass- and stiffness-orthogonal by Rayleigh-Ritz on
            their span, with β restricted to it (exact within the span of this basis; no FE
            model is needed). Dropped modes below the highest kept one are left out, not
            folded in: above its resonance a mode moves against its static shape, so in the
            band its static share would be worse than none. Without ``residual_dofs`` the
            vectors are kept as they are. ``False`` drops them.

        Returns
        -------
        ModalBasis
            Same rows, labels and coordinates; modes in ascending frequency; β restricted to the
            kept modes (rows and columns of a full β). ``kept_modes`` gives their indices in this
            basis and ``selection`` a description.

        Examples
        --------
        >>> import numpy as np, ptcoupling as ptc
        >>> b = ptc.ModalBasis(np.eye(12)[:, :4], [1.0, 5.0, 9.0, 40.0], damping=0.02)
        >>> s = b.select(band=(2.0, 30.0))
        >>> s.kept_modes.tolist(), s.selection
        ([1, 2], 'band 2-30 Hz: 2 of 4 modes kept')
        """
        n = self.n_modes
        if not isinstance(residual, (bool, np.bool_)):
            raise InputError(f"residual: expected True or False, got {residual!r}")
        keep = ~self.residual
        notes = []
        if indices is not None:
            idx = integer_array(indices, "indices").reshape(-1)
            if ((idx < 0) | (idx >= n)).any():
                raise InputError(f"indices: expected mode indices in 0..{n - 1}")
            chosen = np.zeros(n, dtype=bool)
            chosen[idx] = True
            keep &= chosen
            notes.append(f"indices ({idx.size} given)")
        if band is not None:
            lims = real_array(band, "band", (2,), nonnegative=True, unit="Hz")
            if lims[0] > lims[1]:
                raise InputError(f"band: expected (f_min, f_max) with f_min <= f_max, got {lims.tolist()}")
            keep &= (self.frequencies >= lims[0]) & (self.frequencies <= lims[1])
            notes.append(f"band {lims[0]:g}-{lims[1]:g} Hz")
        if criterion not in ("participation", "global"):
            raise InputError(f"criterion: expected 'participation' or 'global', got {criterion!r}")
        if criterion == "global":
            if self.frame_energy is None:
                raise InputError("criterion: 'global' ranks modes by their kinetic energy in the chassis's frame, "
                                 "which only a basis computed by ptcoupling.fe from a frame with shells records "
                                 "(basis.frame_energy; a frame without panels has no local panel modes to drop); "
                                 "rank by participation at dofs instead")
            part = np.where(np.isnan(self.frame_energy), -np.inf, self.frame_energy)
            measure = "frame energy share"
        else:
            if (threshold is not None or count is not None) and dofs is None:
                raise InputError("dofs: threshold and count rank modes by their participation at dofs; give dofs")
            part = self.participation(dofs, weighting, reference_frequency) if dofs is not None else None
            measure = f"{weighting} participation"
        if threshold is not None:
            t = real_scalar(threshold, "threshold", nonnegative=True)
            if t > 1:
                raise InputError(f"threshold: expected a share in 0..1, got {t:g}")
            keep &= part >= t
            notes.append(f"{measure} >= {t:g}")
        if count is not None:
            c = integer(count, "count")
            if c < 1:
                raise InputError(f"count: expected at least 1 mode, got {c}")
            candidates = np.flatnonzero(keep)
            if candidates.size > c:
                best = candidates[np.argsort(-part[candidates], kind="stable")[:c]]
                keep[:] = False
                keep[best] = True
            notes.append(f"{c} of highest {measure}")
        if not keep.any():
            raise InputError(f"select: no mode passes {', '.join(notes) or 'the criteria'}")
        n_eigen = int(keep.sum())
        if residual:
            keep |= self.residual
        n_res = self.n_residual
        eigen = keep & ~self.residual
        above = ~keep & ~self.residual & (self.frequencies > self.frequencies[eigen].max())
        if residual and self.residual_dofs is not None and above.any():
            out = self._reformed(eigen, above | self.residual)
            out.selection = (f"{', '.join(notes) or 'all'}: {n_eigen} of {n - n_res} modes kept + "
                             f"{out.n_residual} residual vectors re-formed with the {int(above.sum())} "
                             f"dropped modes above them")
            return out
        kept = np.flatnonzero(keep)
        if self._beta_full is not None:
            damping_matrix = self._beta_full[np.ix_(kept, kept)]
        else:
            damping_matrix = np.diag(self._beta_diag[kept])
        out = self._derived(self.shapes[:, kept], self.frequencies[kept], damping_matrix, self.residual[kept])
        if self.residuals is not None:
            out.residuals = self.residuals[kept]
        out.kept_modes = kept
        out.residual_dofs = self.residual_dofs if residual else None
        out.frame_energy = None if self.frame_energy is None else self.frame_energy[kept]
        out.selection = f"{', '.join(notes) or 'all'}: {n_eigen} of {n - n_res} modes kept"
        if n_res:
            out.selection += (f" + {n_res} residual vectors" if residual else f"; {n_res} residual vectors dropped")
        return out

    def _reformed(self, eigen: np.ndarray, folded: np.ndarray) -> "ModalBasis":
        """The modes ``eigen`` (mask) with residual vectors re-formed from the columns ``folded``.

        Those columns ψ_k (dropped modes and the old residual vectors) are M-orthonormal
        and K-orthogonal with ``ψ_kᵀKψ_k = ω_k²``, so within their span the static shapes
        ``(K − σM)⁻¹ f_j`` minus the kept modes' part are ``Ψ_d C``,
        ``C = diag(1/(ω_k² − σ)) Ψ_dᵀ F``, and Rayleigh-Ritz needs only ``CᵀC`` and ``CᵀΛC``.
        """
        kept = np.flatnonzero(eigen)
        other = np.flatnonzero(folded)
        sigma = -(2 * np.pi * RESIDUAL_SHIFT_HZ) ** 2
        lam_d = self.omega[other] ** 2
        rows = self.rows([tuple(r) for r in self.residual_dofs], "residual_dofs")
        c = self.shapes[rows][:, other].T / (lam_d - sigma)[:, None]
        # Unit M-norm columns, as fe.residual_vectors has them: the dependence test is relative.
        norm = np.linalg.norm(c, axis=0)
        c = c[:, norm > 0] / norm[norm > 0]
        lam_r, t = residual_ritz(c.T @ c, c.T @ (lam_d[:, None] * c))
        transform = c @ t                                   # (n_other, r')
        shapes = np.hstack([self.shapes[:, kept], self.shapes[:, other] @ transform])
        freqs = np.concatenate([self.frequencies[kept], np.sqrt(lam_r) / (2 * np.pi)])
        n_k, n_r = kept.size, lam_r.size
        beta = np.zeros((n_k + n_r, n_k + n_r))
        full = self.modal_damping_matrix()
        beta[:n_k, :n_k] = full[np.ix_(kept, kept)]
        beta[:n_k, n_k:] = full[np.ix_(kept, other)] @ transform
        beta[n_k:, :n_k] = beta[:n_k, n_k:].T
        beta[n_k:, n_k:] = transform.T @ full[np.ix_(other, other)] @ transform
        if self.is_diagonal_damping:
            # Diagonal β = diag(α + b ω²) (Rayleigh) stays diagonal on K- and M-orthogonal
            # combinations; any other diagonal β gives a full one, kept as it comes.
            off = beta - np.diag(np.diag(beta))
            if np.abs(off).max(initial=0.0) <= 1e-12 * max(np.abs(beta).max(initial=0.0), 1e-300):
                beta = np.diag(np.diag(beta))
        mask = np.arange(n_k + n_r) >= n_k
        out = self._derived(shapes, freqs, 0.5 * (beta + beta.T), mask)
        # A re-formed vector is no column of this basis: -1.
        out.kept_modes = np.concatenate([kept, np.full(n_r, -1, dtype=np.int64)])
        out.residual_dofs = self.residual_dofs
        if self.frame_energy is not None:
            out.frame_energy = np.concatenate([self.frame_energy[kept], np.full(n_r, np.nan)])
        return out

    def _native_damping(self) -> np.ndarray:
        """β for the core: (1, n) diagonal or (n, n) full."""
        if self._beta_full is None:
            return np.ascontiguousarray(self._beta_diag.reshape(1, -1))
        return np.ascontiguousarray(self._beta_full)

    def __repr__(self) -> str:
        f = self.frequencies[~self.residual]
        modes = f"{f.size} modes, {f.min():.4g}-{f.max():.4g} Hz" if f.size else "no modes"
        extra = f" + {self.n_residual} residual vectors" if self.n_residual else ""
        return (f"ModalBasis({self.n_dofs} DOF, {modes}{extra}, "
                f"{'diagonal' if self.is_diagonal_damping else 'full'} damping)")
