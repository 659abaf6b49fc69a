"""A small 3D frame FE model: nodes, beams, shells, lumped masses, springs, dampers, supports."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from .._validate import integer, integer_array, real_array, real_scalar
from . import elements, shells

if TYPE_CHECKING:  # pragma: no cover
    from ..basis import ModalBasis

COMPONENTS = 6


@dataclass(frozen=True)
class Material:
    """An isotropic elastic material.

    Parameters
    ----------
    young : float
        Young's modulus E (Pa), > 0.
    poisson : float
        Poisson's ratio ν, in (-1, 0.5); the shear modulus is ``E / (2 (1 + ν))``.
    density : float
        Mass density ρ (kg/m³), >= 0.
    """

    young: float
    poisson: float
    density: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "young", real_scalar(self.young, "young", positive=True, unit="Pa"))
        nu = real_scalar(self.poisson, "poisson")
        if not -1.0 < nu < 0.5:
            raise InputError(f"poisson: expected a Poisson's ratio in (-1, 0.5), got {nu:g}")
        object.__setattr__(self, "poisson", nu)
        object.__setattr__(self, "density", real_scalar(self.density, "density", nonnegative=True, unit="kg/m^3"))

    @property
    def shear(self) -> float:
        """Shear modulus G (Pa)."""
        return self.young / (2.0 * (1.0 + self.poisson))


@dataclass(frozen=True)
class BeamSection:
    """Cross-section properties of a beam.

    Parameters
    ----------
    area : float
        A (m²), > 0.
    iy, iz : float
        Second moments of area about the local y and z axes (m⁴), > 0. ``iy`` resists
        deflection along local z, ``iz`` deflection along local y.
    j : float
        Torsion constant J (m⁴), > 0.
    nonstructural_mass : float, default 0
        Extra mass per length carried by the beam (kg/m), e.g. trim; adds to ρA.
    """

    area: float
    iy: float
    iz: float
    j: float
    nonstructural_mass: float = 0.0

    def __post_init__(self) -> None:
        for name, unit in (("area", "m^2"), ("iy", "m^4"), ("iz", "m^4"), ("j", "m^4")):
            object.__setattr__(self, name, real_scalar(getattr(self, name), name, positive=True, unit=unit))
        object.__setattr__(self, "nonstructural_mass",
                           real_scalar(self.nonstructural_mass, "nonstructural_mass", nonnegative=True, unit="kg/m"))

    @staticmethod
    def rectangular_tube(width: float, height: float, thickness: float, nonstructural_mass: float = 0.0
                         ) -> "BeamSection":
        """A thin-walled rectangular tube: ``width`` along local y, ``height`` along local z (m).

        Uses the centre-line thin-wall formulas (Bredt for J).
        """
        b = real_scalar(width, "width", positive=True, unit="m")
        h = real_scalar(height, "height", positive=True, unit="m")
        t = real_scalar(thickness, "thickness", positive=True, unit="m")
        if not 2 * t < min(b, h):
            raise InputError(f"thickness: {t:g} m is too thick for a {b:g} x {h:g} m tube")
        bm, hm = b - t, h - t
        area = 2 * t * (bm + hm)
        iy = t * hm ** 3 / 6 + t * bm * hm ** 2 / 2   # about y: the webs bend, the flanges at ±h/2
        iz = t * bm ** 3 / 6 + t * hm * bm ** 2 / 2
        j = 2 * t * bm ** 2 * hm ** 2 / (bm + hm)
        return BeamSection(area, iy, iz, j, nonstructural_mass)


class Frame:
    """A 3D frame of Euler-Bernoulli beams and flat shells with lumped masses, springs and
    dampers (SI units).

    Rows of the matrices are node-major, 6 per node in the order the nodes were added:
    ``T1 T2 T3 R1 R2 R3`` (m, rad), global axes.

    Examples
    --------
    A steel cantilever, 1 m long, in 10 elements:

    >>> import numpy as np, ptcoupling as ptc
    >>> frame = ptc.fe.Frame()
    >>> frame.add_nodes(np.arange(1, 12), np.column_stack([np.linspace(0, 1, 11), np.zeros(11), np.zeros(11)]))
    >>> steel = ptc.fe.Material(210e9, 0.3, 7850.0)
    >>> frame.add_beams(np.column_stack([np.arange(1, 11), np.arange(2, 12)]),
    ...                 ptc.fe.BeamSection(1e-4, 1e-9, 1e-9, 2e-9), steel)
    >>> frame.fix(1)
    >>> basis = frame.modes(count=2)
    >>> round(float(basis.frequencies[0]), 2)    # Euler-Bernoulli: 1.8751² sqrt(EI/ρA)/(2π L²)
    9.15
    """

    def __init__(self) -> None:
        self._ids: List[np.ndarray] = []
        self._coords: List[np.ndarray] = []
        self._index: Dict[int, int] = {}
        self._beams: List[Tuple[np.ndarray, BeamSection, Material, np.ndarray]] = []
        self._shells: List[Tuple[np.ndarray, np.ndarray, Material, np.ndarray]] = []
        self._masses: List[Tuple[int, float, np.ndarray]] = []
        self._springs: List[Tuple[int, Optional[int], np.ndarray, np.ndarray]] = []
        self._fixed: Dict[int, set] = {}
        self.alpha = 0.0
        self.beta = 0.0

    # -- building ------------------------------------------------------------------------------
    @property
    def node_ids(self) -> np.ndarray:
        """Node ids (k,) in row order."""
        return np.concatenate(self._ids) if self._ids else np.zeros(0, dtype=np.int64)

    @property
    def coordinates(self) -> np.ndarray:
        """Node coordinates (k, 3) in m, in row order."""
        return np.concatenate(self._coords) if self._coords else np.zeros((0, 3))

    @property
    def n_nodes(self) -> int:
        """Number of nodes."""
        return len(self._index)

    @property
    def n_dofs(self) -> int:
        """Number of rows of the matrices: 6 per node."""
        return COMPONENTS * self.n_nodes

    @property
    def n_beams(self) -> int:
        """Number of beam elements."""
        return sum(b[0].shape[0] for b in self._beams)

    @property
    def n_shells(self) -> int:
        """Number of shell elements (quads and triangles)."""
        return sum(s[0].shape[0] for s in self._shells)

    @property
    def n_elements(self) -> int:
        """Beams plus shells plus lumped masses plus springs."""
        return self.n_beams + self.n_shells + len(self._masses) + len(self._springs)

    def add_nodes(self, ids: Any, coordinates: Any) -> None:
        """Add nodes: ``ids`` (k,) unique integers, ``coordinates`` (k, 3) in m."""
        ids = integer_array(ids, "ids")
        if ids.ndim == 0:
            ids = ids.reshape(1)
        if ids.ndim != 1:
            raise InputError(f"ids: expected a 1-D array of node ids, got shape {ids.shape}")
        xyz = real_array(coordinates, "coordinates", unit="m")
        if xyz.shape == (3,) and ids.size == 1:
            xyz = xyz.reshape(1, 3)
        if xyz.shape != (ids.size, 3):
            raise InputError(f"coordinates: expected shape ({ids.size}, 3), got {xyz.shape}")
        uniq, counts = np.unique(ids, return_counts=True)
        if (counts > 1).any():
            raise InputError(f"ids: duplicate node ids {uniq[counts > 1][:5].tolist()}")
        clash = [int(i) for i in ids if int(i) in self._index]
        if clash:
            raise InputError(f"ids: nodes {clash[:5]} already exist")
        start = len(self._index)
        for k, i in enumerate(ids):
            self._index[int(i)] = start + k
        self._ids.append(ids.copy())
        self._coords.append(np.array(xyz, dtype=np.float64))

    def index(self, nodes: Any, name: str = "node") -> np.ndarray:
        """Row-order index of each node id (same shape as ``nodes``); InputError for an unknown id."""
        arr = integer_array(nodes, name)
        flat = arr.reshape(-1)
        out = np.empty(flat.size, dtype=np.int64)
        for k, v in enumerate(flat):
            i = self._index.get(int(v))
            if i is None:
                raise InputError(f"{name}: node {int(v)} does not exist in the frame")
            out[k] = i
        return out.reshape(arr.shape)

    def add_beams(self, pairs: Any, section: BeamSection, material: Material, orientation: Any = (0, 0, 1)) -> None:
        """Add beams between node pairs.

        Parameters
        ----------
        pairs : array_like of int, shape (e, 2)
            Node ids of the two ends.
        section : BeamSection
        material : Material
        orientation : array_like, shape (3,) or (e, 3), default (0, 0, 1)
            A vector giving the local z axis (its part normal to the beam); must not be parallel
            to the beam.
        """
        p = integer_array(pairs, "pairs")
        if p.ndim == 1 and p.size == 2:
            p = p.reshape(1, 2)
        if p.ndim != 2 or p.shape[1] != 2:
            raise InputError(f"pairs: expected shape (e, 2) node-id pairs, got {p.shape}")
        if not isinstance(section, BeamSection):
            raise InputError(f"section: expected a ptcoupling.fe.BeamSection, got {type(section).__name__}")
        if not isinstance(material, Material):
            raise InputError(f"material: expected a ptcoupling.fe.Material, got {type(material).__name__}")
        idx = self.index(p, "pairs")
        same = idx[:, 0] == idx[:, 1]
        if same.any():
            raise InputError(f"pairs: beam {int(np.flatnonzero(same)[0])} joins node {int(p[same][0, 0])} to itself")
        xyz = self.coordinates
        length = np.linalg.norm(xyz[idx[:, 1]] - xyz[idx[:, 0]], axis=1)
        if (length <= 0).any():
            k = int(np.flatnonzero(length <= 0)[0])
            raise InputError(f"pairs: beam {k} ({p[k, 0]}-{p[k, 1]}) has zero length (coincident nodes)")
        v = real_array(orientation, "orientation")
        if v.shape == (3,):
            v = np.broadcast_to(v, (p.shape[0], 3))
        if v.shape != (p.shape[0], 3):
            raise InputError(f"orientation: expected shape (3,) or ({p.shape[0]}, 3), got {v.shape}")
        try:
            elements.local_axes(xyz[idx[:, 0]], xyz[idx[:, 1]], v)
        except ValueError as exc:
            k = exc.args[0]
            raise InputError(f"orientation: parallel to beam {k} ({p[k, 0]}-{p[k, 1]}); "
                             "give a vector off the beam axis (local z)") from None
        self._beams.append((p.copy(), section, material, np.array(v, dtype=np.float64)))

    def add_shells(self, quads: Any, thickness: Any, material: Material, nonstructural_mass: Any = 0.0) -> None:
        """Add flat four-node shells (MITC4 bending, bilinear membrane), or triangles.

        Each element is a membrane (plane stress, bilinear) plus a Mindlin plate whose
        transverse shear is the MITC4 assumed strain of Dvorkin and Bathe, which does not lock
        for thin plates, plus a small drilling stiffness tying the rotation about the normal to
        the in-plane rotation; the consistent mass includes the rotary inertia. All six DOFs
        of each node are used. See :mod:`ptcoupling.fe.shells` for the formulation.

        Parameters
        ----------
        quads : array_like of int, shape (e, 4) or (e, 3)
            Node ids of each element, in order round it (either sense). A triangle is a row
            of 3 ids, or of 4 whose 4th repeats the 3rd. No other repeated node.
        thickness : float or array_like, shape (e,)
            Shell thickness t (m), > 0.
        material : Material
        nonstructural_mass : float or array_like, shape (e,), default 0
            Extra mass per area (kg/m²), >= 0, e.g. trim; adds to ρ t (and, as if spread
            through the thickness, to the rotary inertia).

        Notes
        -----
        An element is flat: a quad whose nodes are not coplanar is modelled by its projection
        on the mean plane (normal along the cross product of the diagonals), tied to its nodes
        by rigid links, which keeps rigid-body motions stress-free but otherwise ignores the
        warping. A collapsed element (zero area), a concave one or one with an interior angle
        within about 1° of 0° or 180°, and one warped by more than a tenth of its diagonal, are
        refused.
        """
        q = integer_array(quads, "quads")
        if q.ndim == 1 and q.size in (3, 4):
            q = q.reshape(1, -1)
        if q.ndim != 2 or q.shape[1] not in (3, 4) or q.shape[0] == 0:
            raise InputError(f"quads: expected shape (e, 4) or (e, 3) node ids, got {q.shape}")
        if q.shape[1] == 3:
            q = np.column_stack([q, q[:, 2]])
        e = q.shape[0]
        if not isinstance(material, Material):
            raise InputError(f"material: expected a ptcoupling.fe.Material, got {type(material).__name__}")

        def per_element(value: Any, name: str, unit: str, positive: bool) -> np.ndarray:
            arr = real_array(value, name, unit=unit)
            if arr.ndim == 0:
                arr = np.full(e, float(arr))
            if arr.shape != (e,):
                raise InputError(f"{name}: expected a scalar or shape ({e},), got {arr.shape}")
            worst = float(arr.min())
            if positive and not worst > 0:
                raise InputError(f"{name}: expected values > 0 ({unit}), got a minimum of {worst:g}")
            if not positive and worst < 0:
                raise InputError(f"{name}: expected values >= 0 ({unit}), got a minimum of {worst:g}")
            return np.array(arr, dtype=np.float64)

        t = per_element(thickness, "thickness", "m", True)
        nsm = per_element(nonstructural_mass, "nonstructural_mass", "kg/m^2", False)
        idx = self.index(q, "quads")
        triangle = idx[:, 3] == idx[:, 2]
        pairs = [(a, b) for a in range(4) for b in range(a + 1, 4)]
        for k in range(e):
            repeated = [(a, b) for a, b in pairs if idx[k, a] == idx[k, b]]
            if repeated and not (triangle[k] and repeated == [(2, 3)]):
                raise InputError(f"quads: element {k} ({'-'.join(str(int(v)) for v in q[k])}) repeats node "
                                 f"{int(q[k, repeated[0][0]])}; a triangle is given as 3 ids or with its 4th "
                                 "id equal to its 3rd")
        try:
            shells.geometry(self.coordinates[idx], triangle)
        except ValueError as exc:
            k, reason = exc.args
            raise InputError(f"quads: element {k} ({'-'.join(str(int(v)) for v in q[k])}) {reason}") from None
        self._shells.append((q.copy(), t, material, nsm))

    def add_mass(self, node: int, mass: float, inertia: Any = None) -> None:
        """A lumped mass (kg) at ``node``, with an optional 3×3 rotary inertia (kg m², global axes)."""
        self.index(integer(node, "node"))
        m = real_scalar(mass, "mass", nonnegative=True, unit="kg")
        if inertia is None:
            j = np.zeros((3, 3))
        else:
            j = real_array(inertia, "inertia", unit="kg m^2")
            if j.shape == (3,):
                j = np.diag(j)
            if j.shape != (3, 3):
                raise InputError(f"inertia: expected shape (3, 3) or (3,), got {j.shape}")
            if np.abs(j - j.T).max() > 1e-12 * max(np.abs(j).max(), 1e-300):
                raise InputError("inertia: expected a symmetric tensor")
            if np.linalg.eigvalsh(j).min() < -1e-12 * max(np.abs(j).max(), 1e-300):
                raise InputError("inertia: expected a positive semi-definite tensor")
        self._masses.append((int(node), m, np.array(j, dtype=np.float64)))

    def add_spring(self, node: int, stiffness: Any, damping: Any = None, to: Optional[int] = None) -> None:
        """A spring (and dashpot) in global axes from ``node`` to ground, or to node ``to``.

        Parameters
        ----------
        stiffness : array_like, shape (6,) or (3,)
            Diagonal stiffness per component (N/m for T1-T3, N m/rad for R1-R3); 3 values are
            translational only. >= 0.
        damping : array_like, shape (6,) or (3,), optional
            Viscous damping per component (N s/m, N m s/rad), >= 0. A damper makes the modal
            damping matrix of the frame's basis full (non-proportional).
        to : int, optional
            The other node; ground by default.
        """
        self.index(integer(node, "node"))
        if to is not None:
            self.index(integer(to, "to"), "to")
            if int(to) == int(node):
                raise InputError(f"to: a spring from node {node} to itself has no effect")

        def six(value: Any, name: str, unit: str) -> np.ndarray:
            arr = real_array(value, name, nonnegative=True, unit=unit)
            if arr.ndim == 0:
                raise InputError(f"{name}: expected 3 or 6 values (per component), got a scalar")
            if arr.shape == (3,):
                arr = np.concatenate([arr, np.zeros(3)])
            if arr.shape != (6,):
                raise InputError(f"{name}: expected shape (6,) or (3,), got {arr.shape}")
            return arr.copy()

        k = six(stiffness, "stiffness", "N/m and N m/rad")
        c = np.zeros(6) if damping is None else six(damping, "damping", "N s/m and N m s/rad")
        self._springs.append((int(node), None if to is None else int(to), k, c))

    def fix(self, nodes: Any, components: Sequence[int] = (1, 2, 3, 4, 5, 6)) -> None:
        """Clamp ``components`` (1..6) of ``nodes``: those DOFs are removed from the solves."""
        ids = integer_array(nodes, "nodes").reshape(-1)
        self.index(ids, "nodes")
        comps = integer_array(components, "components").reshape(-1)
        if comps.size == 0 or ((comps < 1) | (comps > 6)).any():
            raise InputError("components: expected values in 1..6 (T1 T2 T3 R1 R2 R3)")
        for i in ids:
            self._fixed.setdefault(int(i), set()).update(int(c) for c in comps)

    def rayleigh_damping(self, alpha: float, beta: float) -> None:
        """Proportional damping ``C = α M + β K`` (α in 1/s, β in s), added to the dampers.

        The modal damping is then ``β_kk = α + β ω_k²``, i.e. ``ζ_k = α/(2ω_k) + β ω_k/2``.
        """
        self.alpha = real_scalar(alpha, "alpha", nonnegative=True, unit="1/s")
        self.beta = real_scalar(beta, "beta", nonnegative=True, unit="s")

    # -- matrices ------------------------------------------------------------------------------
    @property
    def has_dampers(self) -> bool:
        """True when a spring carries a viscous damper (non-proportional damping)."""
        return any(c.any() for *_, c in self._springs)

    def damper_dofs(self) -> List[Tuple[int, int]]:
        """The ``(node, component)`` DOFs where a viscous damper acts (both ends of a two-node
        one), in the order the dampers were added, without repeats."""
        out: Dict[Tuple[int, int], None] = {}
        for node, other, _, c in self._springs:
            for comp in np.flatnonzero(c) + 1:
                out[(node, int(comp))] = None
                if other is not None:
                    out[(other, int(comp))] = None
        return list(out)

    def fixed_dofs(self) -> np.ndarray:
        """Rows (int64, sorted) clamped by :meth:`fix`."""
        rows = [COMPONENTS * self._index[n] + c - 1 for n, comps in self._fixed.items() for c in comps]
        return np.array(sorted(rows), dtype=np.int64)

    def free_dofs(self) -> np.ndarray:
        """Rows (int64, sorted) not clamped."""
        mask = np.ones(self.n_dofs, dtype=bool)
        mask[self.fixed_dofs()] = False
        return np.flatnonzero(mask)

    def matrices(self, include_shells: bool = True) -> Tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
        """Stiffness K, mass M and damping C (scipy.sparse CSR, N × N, N = 6 per node).

        Supports are not applied (see :meth:`free_dofs`). ``C = α M + β K + dampers``.
        ``include_shells=False`` leaves the shells out (their stiffness and mass): the matrices
        of the frame alone, e.g. for the share of a mode's energy in it.
        """
        if not isinstance(include_shells, (bool, np.bool_)):
            raise InputError(f"include_shells: expected True or False, got {include_shells!r}")
        if self.n_nodes == 0:
            raise InputError("frame: has no nodes")
        n = self.n_dofs
        xyz = self.coordinates
        k_parts: List[Tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        m_parts: List[Tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        c_parts: List[Tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        for pairs, sec, mat, orient in self._beams:
            idx = self.index(pairs, "pairs")
            length, rot = elements.local_axes(xyz[idx[:, 0]], xyz[idx[:, 1]], orient)
            ones = np.ones_like(length)
            kl = elements.local_stiffness(length, mat.young * sec.area * ones, mat.shear * sec.j * ones,
                                          mat.young * sec.iy * ones, mat.young * sec.iz * ones)
            rho_a = mat.density * sec.area + sec.nonstructural_mass
            ml = elements.local_consistent_mass(length, rho_a * ones, mat.density * (sec.iy + sec.iz) * ones)
            dofs = (COMPONENTS * idx[:, :, None] + np.arange(COMPONENTS)).reshape(-1, 12)
            rows = np.repeat(dofs, 12, axis=1).reshape(-1)
            cols = np.tile(dofs, (1, 12)).reshape(-1)
            k_parts.append((rows, cols, elements.to_global(kl, rot).reshape(-1)))
            m_parts.append((rows, cols, elements.to_global(ml, rot).reshape(-1)))
        for quads, thickness, mat, nsm in (self._shells if include_shells else []):
            idx = self.index(quads, "quads")
            triangle = idx[:, 3] == idx[:, 2]
            rot, xy, offset, _ = shells.geometry(xyz[idx], triangle)
            transform = shells.transformation(rot, offset)
            kl = shells.local_stiffness(xy, thickness, mat.young, mat.poisson, triangle, shells.DRILLING)
            ml = shells.local_consistent_mass(xy, mat.density * thickness + nsm, thickness)
            dofs = (COMPONENTS * idx[:, :, None] + np.arange(COMPONENTS)).reshape(-1, 24)
            rows = np.repeat(dofs, 24, axis=1).reshape(-1)
            cols = np.tile(dofs, (1, 24)).reshape(-1)
            k_parts.append((rows, cols, shells.to_global(kl, transform).reshape(-1)))
            m_parts.append((rows, cols, shells.to_global(ml, transform).reshape(-1)))
        for node, mass, inertia in self._masses:
            base = COMPONENTS * self._index[node]
            r = base + np.arange(3)
            m_parts.append((r, r, np.full(3, mass)))
            rr, cc = np.meshgrid(base + 3 + np.arange(3), base + 3 + np.arange(3), indexing="ij")
            m_parts.append((rr.reshape(-1), cc.reshape(-1), inertia.reshape(-1)))
        for node, other, kd, cd in self._springs:
            a = COMPONENTS * self._index[node] + np.arange(6)
            for target, values in ((k_parts, kd), (c_parts, cd)):
                target.append((a, a, values))
                if other is not None:
                    b = COMPONENTS * self._index[other] + np.arange(6)
                    target.append((b, b, values))
                    target.append((a, b, -values))
                    target.append((b, a, -values))

        def build(parts: List[Tuple[np.ndarray, np.ndarray, np.ndarray]]) -> sp.csr_matrix:
            if not parts:
                return sp.csr_matrix((n, n))
            rows = np.concatenate([p[0] for p in parts])
            cols = np.concatenate([p[1] for p in parts])
            vals = np.concatenate([p[2] for p in parts])
            out = sp.coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()
            out.sum_duplicates()
            return out

        k, m, c = build(k_parts), build(m_parts), build(c_parts)
        if self.alpha or self.beta:
            c = (c + self.alpha * m + self.beta * k).tocsr()
        return k, m, c

    def total_mass(self) -> Tuple[float, np.ndarray]:
        """Total mass (kg) and centre of mass (3,) in m, from the mass matrix (rigid translations)."""
        _, m, _ = self.matrices()
        xyz = self.coordinates
        weights = []
        for a in range(3):
            rigid = np.zeros(self.n_dofs)
            rigid[a::COMPONENTS] = 1.0
            # Nodal share of the mass moving with a rigid translation along a (consistent beam
            # mass puts half of each beam at each end, and the bilinear shells' shares ∫ N_i dA
            # reproduce linear functions of the position, so first moments are exact; a warped
            # shell's mass lies on its mean plane).
            weights.append((m @ rigid)[a::COMPONENTS])
        total = float(weights[0].sum())
        moment = np.array([float(xyz[:, a] @ weights[a]) for a in range(3)])
        return total, moment / total if total > 0 else np.full(3, np.nan)

    # -- analysis ------------------------------------------------------------------------------
    def modes(self, count: Optional[int] = None, max_frequency: Optional[float] = None, *,
              dense: Optional[bool] = None, progress: Optional[bool] = None,
              residual_dofs: Optional[Sequence[Any]] = None, damper_residuals: bool = True) -> "ModalBasis":
        """Mass-normalised modes of the frame (with its springs and supports, without mounts),
        with residual vectors at ``residual_dofs`` if given.

        See :func:`ptcoupling.fe.modes` for the parameters.
        """
        from .eigen import modes
        return modes(self, count=count, max_frequency=max_frequency, dense=dense, progress=progress,
                     residual_dofs=residual_dofs, damper_residuals=damper_residuals)

    def __repr__(self) -> str:
        return (f"Frame({self.n_nodes} nodes, {self.n_dofs} DOF, {self.n_beams} beams, {self.n_shells} shells, "
                f"{len(self._masses)} masses, {len(self._springs)} springs)")
