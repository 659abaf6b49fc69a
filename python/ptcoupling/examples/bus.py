"""A 12 m city-bus chassis of beams with the paper's powertrain, mounts, suspension and torque.

Geometry, sections and masses are designed (the paper gives only the appendix tables), see
:func:`city_bus`. The modal basis (the slow part) is cached on disk as ``.npz``.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from .._files import replaced_atomically
from ..errors import InputError
from .._progress import Progress, enabled
from .._validate import real_scalar
from ..basis import ModalBasis
from ..fe import BeamSection, Frame, Material
from ..mount import Mount
from ..powertrain import Powertrain
from ._example import Example

#: Bumped whenever the cache file layout or the meaning of its arrays changes.
CACHE_FORMAT = 2

# -- geometry (m): x rearward (front at x = -6), y to the right, z up; origin at the chassis CG --
X_FRONT, X_REAR = -6.0, 6.0
X_SEGMENTS = 240                      # 50 mm elements along every longitudinal line
RING_EVERY = 10                       # body ring frames every 0.5 m (25 rings)
FLOOR_CROSS_OFFSET = 5                # floor-only cross-members half-way between rings
LADDER_CROSS_EVERY = 30               # ladder cross-members every 1.5 m
HALF_WIDTH = 1.25
RAIL_Y, RAIL_Z = 0.5, -0.95           # ladder frame rails
FLOOR_Z = -0.75
FLOOR_STRINGERS_Y = (-1.25, -0.75, -0.25, 0.25, 0.75, 1.25)
WAIST_Z, WINDOW_Z, CANTRAIL_Z = 0.10, 1.15, 1.50
ROOF_CROWN = 0.20                     # roof centre above the cantrails
ROOF_LINES_Y = (-0.9, -0.45, 0.0, 0.45, 0.9)
CROSS_STEP = 0.05                     # element length along the ring frames (m)
POST_SEGMENTS = 4                     # rail-to-floor outrigger posts
#: Door bays on the right side (y > 0): no skirt diagonal there. Bay k spans ring k to k+1.
DOOR_BAYS = (1, 2, 12, 13, 19, 20)    # front door x -5.5..-4.5, middle -0..1, rear 3.5..4.5
BRACKET_SPREAD = 0.15                 # minimum distance between the feet of a bracket (m)
TARGET_NODES = 10691                  # the paper's mesh: 64 146 DOF
TARGET_ELEMENTS = 11885

# -- the paper's appendix (SI) --
CHASSIS_MASS = 8008.0                 # Table 2
POWERTRAIN_MASS = 1147.0              # Table 1
POWERTRAIN_CG = (4.61, -0.67, -0.53)
POWERTRAIN_INERTIA = dict(ixx=57.55, iyy=328.14, izz=335.31, ixy=37.60, ixz=-32.77, iyz=8.45)
MOUNT_POSITIONS = ((4.14, -1.01, -0.44), (4.23, -0.15, -0.79), (5.47, -0.83, -0.35))   # Table 3
MOUNT_STIFFNESS = 1e6                 # N/m, all directions
MOUNT_DAMPING = 15000.0               # N s/m, all directions
SUSPENSION = (                        # Table 4: position (m), stiffness (N/m) x, y, z
    ((-3.67, 0.61, -0.17), (8.0e6, 8.0e6, 1.2e5)),     # front right
    ((-3.67, -0.69, -0.17), (8.0e6, 8.0e6, 1.2e5)),    # front left
    ((3.15, 0.79, -0.64), (2.6e7, 2.6e7, 2.4e5)),      # rear right
    ((3.15, -0.87, -0.64), (2.6e7, 2.6e7, 2.4e5)),     # rear left
)
#: Vertical suspension dampers: this fraction of critical on the rigid bounce mode, shared in
#: proportion to the vertical stiffness (the paper gives no damper).
BOUNCE_DAMPING_RATIO = 0.25
#: Structural Rayleigh damping: these damping ratios at 10 Hz and 60 Hz.
STRUCTURAL_DAMPING = ((10.0, 0.005), (60.0, 0.015))
TORQUE = 220.0                        # N m about the crankshaft, taken along global x
DRIVER_SEAT = (-5.25, -0.75, FLOOR_Z)  # floor node under the driver's seat (front left)

STEEL = dict(young=210e9, poisson=0.3, density=7850.0)
#: Rectangular steel tubes: (width along local y, height along local z, wall) in m.
SECTIONS = {
    "rail": (0.08, 0.20, 0.006),          # ladder rails, 200 mm deep
    "ladder_cross": (0.08, 0.15, 0.005),
    "post": (0.08, 0.08, 0.005),          # rail-to-floor outriggers
    "floor": (0.04, 0.06, 0.003),         # floor stringers and cross-members
    "window_rail": (0.04, 0.06, 0.003),   # waist and upper window rails (carry the glazing)
    "side_rail": (0.04, 0.06, 0.003),     # cant rails
    "pillar": (0.05, 0.08, 0.003),        # 80 mm along x
    "roof": (0.04, 0.04, 0.002),          # roof stringers
    "roof_bow": (0.04, 0.05, 0.002),
    "diagonal": (0.04, 0.04, 0.003),      # skirt diagonals below the windows
    "bracket": (0.12, 0.12, 0.010),       # mount and suspension brackets
}
#: Glazing carried by the waist and window rails as non-structural mass (kg/m), and the total
#: of the equipment lumped on the ladder frame (kg); the floor and roof trims are solved for
#: (see _masses).
GLAZING_TRIM = 10.0
EQUIPMENT_MASS = 1500.0


def _camber(y: np.ndarray) -> np.ndarray:
    """Roof height (m) across the width: a parabola from the cantrails to the crown."""
    return CANTRAIL_Z + ROOF_CROWN * (1.0 - (np.asarray(y) / HALF_WIDTH) ** 2)


def _polyline(points: np.ndarray, segments: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Subdivide the legs of polylines: ``points`` (m, 2, 3) start/end, ``segments`` (m,).

    Returns the points (sum(segments + 1), 3) and the local element pairs into them.
    """
    segments = np.asarray(segments, dtype=np.int64)
    counts = segments + 1
    leg = np.repeat(np.arange(segments.size), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    step = np.arange(counts.sum()) - first[leg]
    t = (step / segments[leg])[:, None]
    xyz = points[leg, 0] + (points[leg, 1] - points[leg, 0]) * t
    starts = np.flatnonzero(step < segments[leg])
    return xyz, np.column_stack([starts, starts + 1])


class _Mesh:
    """Points and element pairs by section kind, merged by coordinates (1 µm grid)."""

    def __init__(self) -> None:
        self.points: List[np.ndarray] = []
        self.pairs: List[Tuple[str, np.ndarray, np.ndarray]] = []   # kind, pairs, orientation
        self.count = 0

    def add(self, kind: str, xyz: np.ndarray, pairs: np.ndarray, orientation: Any) -> None:
        self.points.append(xyz)
        self.pairs.append((kind, pairs + self.count, np.broadcast_to(np.asarray(orientation, float), (len(pairs), 3))))
        self.count += len(xyz)

    def lines_x(self, kind: str, y: Any, z: Any) -> None:
        """Full-length longitudinal lines at the given (y, z)."""
        y, z = np.broadcast_arrays(np.asarray(y, float), np.asarray(z, float))
        ends = np.stack([np.column_stack([np.full(y.size, X_FRONT), y, z]),
                         np.column_stack([np.full(y.size, X_REAR), y, z])], axis=1)
        xyz, pairs = _polyline(ends, np.full(y.size, X_SEGMENTS))
        self.add(kind, xyz, pairs, (0, 0, 1))

    def transverse(self, kind: str, x: np.ndarray, yz: np.ndarray, segments: np.ndarray, orientation: Any) -> None:
        """The same polyline in the plane x = const at each station: ``yz`` (legs, 2, 2)."""
        legs = yz.shape[0]
        ends = np.zeros((x.size * legs, 2, 3))
        ends[:, :, 0] = np.repeat(x, legs)[:, None]
        ends[:, :, 1:] = np.tile(yz, (x.size, 1, 1))
        xyz, pairs = _polyline(ends, np.tile(segments, x.size))
        self.add(kind, xyz, pairs, orientation)

    def merge(self) -> Tuple[np.ndarray, List[Tuple[str, np.ndarray, np.ndarray]]]:
        xyz = np.vstack(self.points)
        keys = np.round(xyz * 1e6).astype(np.int64)
        uniq, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        inverse = inverse.reshape(-1)
        coords = xyz[first]
        out = []
        seen = set()
        for kind, pairs, orient in self.pairs:
            p = inverse[pairs]
            ordered = np.sort(p, axis=1)
            # Legs that overlap another member's (shared edges) are kept once.
            code = ordered[:, 0] * len(coords) + ordered[:, 1]
            fresh = np.array([c not in seen for c in code.tolist()])
            seen.update(code[fresh].tolist())
            out.append((kind, p[fresh], orient[fresh]))
        return coords, out


def _chassis_mesh() -> Tuple[np.ndarray, List[Tuple[str, np.ndarray, np.ndarray]], Dict[str, np.ndarray]]:
    """Node coordinates and beams of the body and ladder frame (without brackets)."""
    mesh = _Mesh()
    x = np.linspace(X_FRONT, X_REAR, X_SEGMENTS + 1)
    ring_x = x[::RING_EVERY]
    mesh.lines_x("rail", [-RAIL_Y, RAIL_Y], RAIL_Z)
    mesh.lines_x("floor", FLOOR_STRINGERS_Y, FLOOR_Z)
    mesh.lines_x("window_rail", [-HALF_WIDTH] * 2 + [HALF_WIDTH] * 2, [WAIST_Z, WINDOW_Z] * 2)
    mesh.lines_x("side_rail", [-HALF_WIDTH, HALF_WIDTH], CANTRAIL_Z)
    mesh.lines_x("roof", ROOF_LINES_Y, _camber(np.array(ROOF_LINES_Y)))
    width_segments = int(round(2 * HALF_WIDTH / CROSS_STEP))
    floor_leg = np.array([[[-HALF_WIDTH, FLOOR_Z], [HALF_WIDTH, FLOOR_Z]]])
    # Body rings: floor cross-member, two pillars, a cambered roof bow (legs of one step).
    mesh.transverse("floor", ring_x, floor_leg, np.array([width_segments]), (0, 0, 1))
    pillar_segments = int(round((CANTRAIL_Z - FLOOR_Z) / CROSS_STEP))
    pillars = np.array([[[-HALF_WIDTH, FLOOR_Z], [-HALF_WIDTH, CANTRAIL_Z]],
                        [[HALF_WIDTH, FLOOR_Z], [HALF_WIDTH, CANTRAIL_Z]]])
    mesh.transverse("pillar", ring_x, pillars, np.array([pillar_segments] * 2), (1, 0, 0))
    bow_y = np.linspace(-HALF_WIDTH, HALF_WIDTH, width_segments + 1)
    bow = np.stack([np.column_stack([bow_y[:-1], _camber(bow_y[:-1])]),
                    np.column_stack([bow_y[1:], _camber(bow_y[1:])])], axis=1)
    mesh.transverse("roof_bow", ring_x, bow, np.ones(width_segments, dtype=np.int64), (1, 0, 0))
    mesh.transverse("floor", x[FLOOR_CROSS_OFFSET::RING_EVERY], floor_leg, np.array([width_segments]), (0, 0, 1))
    ladder_segments = int(round(2 * RAIL_Y / CROSS_STEP))
    mesh.transverse("ladder_cross", x[::LADDER_CROSS_EVERY], np.array([[[-RAIL_Y, RAIL_Z], [RAIL_Y, RAIL_Z]]]),
                    np.array([ladder_segments]), (0, 0, 1))
    posts = np.array([[[-RAIL_Y, RAIL_Z], [-RAIL_Y, FLOOR_Z]], [[RAIL_Y, RAIL_Z], [RAIL_Y, FLOOR_Z]]])
    mesh.transverse("post", ring_x, posts, np.array([POST_SEGMENTS] * 2), (1, 0, 0))
    # Skirt diagonals (floor edge to waist rail) in every bay but the right-side door bays;
    # their subdivision makes up the node count of the paper's mesh.
    bays = [(side, k) for side in (-1, 1) for k in range(ring_x.size - 1) if not (side > 0 and k in DOOR_BAYS)]
    trial, _ = mesh.merge()
    spare = TARGET_NODES - trial.shape[0] - len(MOUNT_POSITIONS) - len(SUSPENSION)
    if spare < len(bays):
        raise AssertionError(f"city bus: {trial.shape[0]} nodes leave too few for the diagonals")  # pragma: no cover
    inner, extra = divmod(spare, len(bays))
    segments = np.full(len(bays), inner + 1)
    segments[np.linspace(0, len(bays) - 1, extra).round().astype(int) if extra else []] += 1
    ends = np.zeros((len(bays), 2, 3))
    for i, (side, k) in enumerate(bays):
        # Alternate the slope so the skirt forms a Warren truss.
        lo, hi = (ring_x[k], ring_x[k + 1]) if k % 2 == 0 else (ring_x[k + 1], ring_x[k])
        ends[i] = [[lo, side * HALF_WIDTH, FLOOR_Z], [hi, side * HALF_WIDTH, WAIST_Z]]
    xyz, pairs = _polyline(ends, segments)
    mesh.add("diagonal", xyz, pairs, (0, 1, 0))
    coords, beams = mesh.merge()
    return coords, beams, {"ring_x": ring_x}


def _orientation_off_axis(axis: np.ndarray) -> np.ndarray:
    """For each beam axis (e, 3), the global unit vector least aligned with it (a valid local z)."""
    pick = np.argmin(np.abs(axis), axis=1)
    out = np.zeros_like(axis)
    out[np.arange(axis.shape[0]), pick] = 1.0
    return out


def _rayleigh() -> Tuple[float, float]:
    """α (1/s), β (s) giving the damping ratios of STRUCTURAL_DAMPING at its two frequencies."""
    (f1, z1), (f2, z2) = STRUCTURAL_DAMPING
    w1, w2 = 2 * np.pi * f1, 2 * np.pi * f2
    # ζ = α/(2ω) + βω/2 at both: α + βω² = 2ζω.
    beta = (2 * z2 * w2 - 2 * z1 * w1) / (w2 ** 2 - w1 ** 2)
    alpha = 2 * z1 * w1 - beta * w1 ** 2
    return float(alpha), float(beta)


def _suspension_damping() -> np.ndarray:
    """Vertical damper of each suspension point (N s/m): ζ of critical on bounce, ∝ stiffness."""
    kz = np.array([k[2] for _, k in SUSPENSION])
    critical = 2.0 * np.sqrt(kz.sum() * CHASSIS_MASS)
    return BOUNCE_DAMPING_RATIO * critical * kz / kz.sum()


def _build_frame() -> Tuple[Frame, Dict[str, Any]]:
    """The bus chassis with its brackets, masses, suspension and damping; and node bookkeeping."""
    coords, beams, info = _chassis_mesh()
    n_struct = coords.shape[0]
    attach = np.array([p for p in MOUNT_POSITIONS] + [p for p, _ in SUSPENSION], dtype=float)
    ids = np.arange(1, n_struct + attach.shape[0] + 1)
    frame = Frame()
    frame.add_nodes(ids, np.vstack([coords, attach]))
    steel = Material(**STEEL)
    sections = {k: BeamSection.rectangular_tube(*v) for k, v in SECTIONS.items()}
    # Brackets: each attachment node to three frame nodes (a stiff tripod): the nearest one, then
    # the nearest at least BRACKET_SPREAD from those already taken, so the legs are not collinear.
    distance = np.linalg.norm(coords[None, :, :] - attach[:, None, :], axis=2)
    if distance.min() < 1e-6:
        raise AssertionError("city bus: an attachment point coincides with a frame node")  # pragma: no cover
    feet = []
    for row in distance:
        chosen: List[int] = []
        for _ in range(3):
            d = row.copy()
            for c in chosen:
                d[np.linalg.norm(coords - coords[c], axis=1) < BRACKET_SPREAD] = np.inf
            chosen.append(int(np.argmin(d)))
        feet.append(chosen)
    bracket = np.column_stack([np.repeat(np.arange(attach.shape[0]) + n_struct, 3), np.array(feet).reshape(-1)])
    axis = coords[bracket[:, 1]] - attach[bracket[:, 0] - n_struct]
    beams = beams + [("bracket", bracket, _orientation_off_axis(axis))]
    # Trims as non-structural mass on the members (kg/m), floor and roof solved for (see _masses).
    trims, lumped = _masses(np.vstack([coords, attach]), n_struct, beams, sections, steel)
    kinds = {}
    for kind, pairs, orient in beams:
        kinds.setdefault(kind, []).append((pairs, orient))
    for kind, parts in kinds.items():
        w, h, t = SECTIONS[kind]
        nsm = trims.get(kind, 0.0)
        section = BeamSection.rectangular_tube(w, h, t, nonstructural_mass=nsm)
        pairs = np.vstack([p for p, _ in parts])
        orient = np.vstack([o for _, o in parts])
        frame.add_beams(ids[pairs], section, steel, orientation=orient)
    for node, mass in zip(lumped[0], lumped[1]):
        frame.add_mass(int(ids[node]), float(mass))
    for (_position, stiffness), node, c in zip(SUSPENSION, range(len(MOUNT_POSITIONS), attach.shape[0]),
                                             _suspension_damping()):
        frame.add_spring(int(ids[n_struct + node]), stiffness, damping=[0.0, 0.0, c])
    frame.rayleigh_damping(*_rayleigh())
    info.update(n_struct=n_struct, mount_nodes=[int(ids[n_struct + i]) for i in range(len(MOUNT_POSITIONS))],
                suspension_nodes=[int(ids[n_struct + len(MOUNT_POSITIONS) + i]) for i in range(len(SUSPENSION))],
                trims=trims)
    driver = int(np.argmin(np.linalg.norm(coords - np.array(DRIVER_SEAT), axis=1)))
    info["driver_node"] = int(ids[driver])
    return frame, info


def _masses(coords: np.ndarray, n_struct: int, beams: List[Tuple[str, np.ndarray, np.ndarray]],
            sections: Dict[str, BeamSection], steel: Material
            ) -> Tuple[Dict[str, float], Tuple[np.ndarray, np.ndarray]]:
    """The trims (kg/m by member kind) and lumped masses giving 8008 kg with the CG at the origin.

    Fixed: the steel, the glazing on the window rails (GLAZING_TRIM) and the mean equipment mass
    (EQUIPMENT_MASS). Solved for, so that the total mass and the three first moments come out
    exactly: a uniform floor trim μ_f on the floor members (panels, covering, seats), a uniform
    roof trim μ_r on the roof stringers and bows (panels, lining, ducts), and the gradients
    (b, c) of the equipment masses on the ladder-frame nodes ``m_i = a + b x_i + c y_i``
    (batteries, tanks, air system, heating). The number of lumped masses makes the element
    count the paper's 11 885.
    """
    n_beams = sum(len(p) for _, p, _ in beams)
    n_masses = TARGET_ELEMENTS - n_beams - len(SUSPENSION)

    def beam_moments(per_length: Dict[str, float]) -> np.ndarray:
        """Mass (kg) and first moments (kg m) of the members of these kinds, kg/m each."""
        out = np.zeros(4)
        for kind, pairs, _ in beams:
            if kind in per_length:
                a, b = coords[pairs[:, 0]], coords[pairs[:, 1]]
                m = per_length[kind] * np.linalg.norm(b - a, axis=1)
                out += np.concatenate([[m.sum()], m @ ((a + b) / 2)])
        return out

    fixed = beam_moments({k: steel.density * sections[k].area for k in SECTIONS})
    fixed += beam_moments({"window_rail": GLAZING_TRIM})
    floor_unit = beam_moments({"floor": 1.0})
    roof_unit = beam_moments({"roof": 1.0, "roof_bow": 1.0})
    body = coords[:n_struct]
    # Candidates: the ladder frame's nodes (rails and cross-members, all at z = RAIL_Z), by x.
    ladder = np.flatnonzero(np.isclose(body[:, 2], RAIL_Z) & (np.abs(body[:, 1]) <= RAIL_Y + 1e-9))
    ladder = ladder[np.lexsort((body[ladder, 1], body[ladder, 0]))]
    if not 0 < n_masses <= ladder.size:
        raise AssertionError(f"city bus: {n_masses} masses for {ladder.size} ladder nodes")  # pragma: no cover
    equipment = ladder[np.linspace(0, ladder.size - 1, n_masses).round().astype(int)]
    xe = coords[equipment]
    mean = EQUIPMENT_MASS / n_masses
    fixed += mean * np.concatenate([[n_masses], xe.sum(axis=0)])
    # Unknowns (μ_f, μ_r, b, c); rows: total mass, first moments along x, y, z.
    gradient_x = np.concatenate([[xe[:, 0].sum()], xe[:, 0] @ xe])
    gradient_y = np.concatenate([[xe[:, 1].sum()], xe[:, 1] @ xe])
    system = np.column_stack([floor_unit, roof_unit, gradient_x, gradient_y])
    target = np.array([CHASSIS_MASS, 0.0, 0.0, 0.0]) - fixed
    mu_floor, mu_roof, b, c = np.linalg.solve(system, target)
    m_equipment = mean + b * xe[:, 0] + c * xe[:, 1]
    if mu_floor < 0 or mu_roof < 0 or (m_equipment < 0).any():
        raise AssertionError(f"city bus: mass tuning gave a negative mass (floor {mu_floor:g} kg/m, roof "
                             f"{mu_roof:g} kg/m, equipment min {m_equipment.min():g} kg)")  # pragma: no cover
    trims = {"floor": float(mu_floor), "roof": float(mu_roof), "roof_bow": float(mu_roof), "window_rail": GLAZING_TRIM}
    return trims, (equipment, m_equipment)

def bus_engine(powertrain: Powertrain) -> Any:
    """The bus's engine for run-ups: a six-cylinder in-line four-stroke diesel, longitudinal
    (crankshaft along global x), cylinders vertical, firing order 1-5-3-6-2-4.

    Bore 110 mm and stroke 135 mm (7.7 l) are the published figures of the Mercedes-Benz OM 936,
    a city-bus engine (Daimler's technical data). The rest is assumed, typical of engines of
    that size, and is not from a published source: conrod 215 mm (λ = 0.31), reciprocating
    mass 2.8 kg per cylinder, throw pitch 135 mm centred on the powertrain's CG along x, the
    crank axis 0.15 m below the CG, and a synthetic cylinder pressure of IMEP 1.5 MPa with a
    compression ratio of 17.5 (:meth:`ptcoupling.CylinderPressure.synthetic`).
    """
    from ..engine import CylinderPressure, Engine
    bore, stroke, conrod = 0.110, 0.135, 0.215
    pitch = 0.135
    x = powertrain.cg[0] + pitch * (np.arange(6) - 2.5)
    positions = np.column_stack([x, np.full(6, powertrain.cg[1]), np.full(6, powertrain.cg[2] - 0.15)])
    pressure = CylinderPressure.synthetic(imep=1.5e6, compression_ratio=17.5, bore=bore, stroke=stroke, conrod=conrod)
    return Engine(positions, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], bore, stroke, conrod, 2.8,
                  firing_order=[1, 5, 3, 6, 2, 4], pressure=pressure)


def _powertrain() -> Powertrain:
    """Table 1; the tensor entries are minus the products of inertia."""
    p = POWERTRAIN_INERTIA
    inertia = [[p["ixx"], -p["ixy"], -p["ixz"]], [-p["ixy"], p["iyy"], -p["iyz"]], [-p["ixz"], -p["iyz"], p["izz"]]]
    return Powertrain(POWERTRAIN_MASS, POWERTRAIN_CG, inertia)


def _residual_dofs(info: Dict[str, Any]) -> List[Tuple[int, int]]:
    """The residual vectors' loads: the mount nodes' translations and the driver's seat
    (the suspension dampers' DOFs are added by frame.modes)."""
    return [(n, c) for n in info["mount_nodes"] for c in (1, 2, 3)] + [(info["driver_node"], 3)]


def _modal_basis(frame: Frame, max_frequency: float, residual_dofs: Optional[List[Tuple[int, int]]],
                 show: bool) -> ModalBasis:
    """Modes up to ``max_frequency`` (one Lanczos run: frame.modes counts them first)."""
    return frame.modes(max_frequency=max_frequency, progress=show, residual_dofs=residual_dofs)


def cache_folder() -> Path:
    """Where :func:`city_bus` keeps its modal basis.

    ``$PTCOUPLING_CACHE`` if set, else ``$XDG_CACHE_HOME/ptcoupling``, else
    ``~/.cache/ptcoupling``. The folder is created on first write.

    Examples
    --------
    >>> import os, ptcoupling as ptc
    >>> folder = ptc.examples.cache_folder()
    >>> folder.name == "ptcoupling" or "PTCOUPLING_CACHE" in os.environ
    True
    """
    env = os.environ.get("PTCOUPLING_CACHE")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "ptcoupling"


def _model_hash(frame: Frame, max_frequency: float, residual_dofs: Optional[List[Tuple[int, int]]] = None) -> str:
    """SHA-256 of everything the basis depends on: the assembled K, M, C, the supports, the
    cutoff, the residual vectors' load DOFs."""
    digest = hashlib.sha256()
    digest.update(json.dumps({"format": CACHE_FORMAT, "max_frequency": max_frequency,
                              "residual_dofs": residual_dofs}, sort_keys=True).encode())
    for mat in frame.matrices():
        mat = mat.tocsr()
        mat.sort_indices()
        for part in (mat.indptr.astype(np.int64), mat.indices.astype(np.int64), mat.data):
            digest.update(np.ascontiguousarray(part).tobytes())
    digest.update(frame.fixed_dofs().tobytes())
    digest.update(frame.node_ids.astype(np.int64).tobytes())
    digest.update(np.ascontiguousarray(frame.coordinates).tobytes())
    return digest.hexdigest()[:20]


_CACHE_KEYS = ("format", "shapes", "frequencies", "damping_matrix", "node_ids", "coordinates", "residuals",
               "residual", "residual_dofs")


def _save(path: Path, basis: ModalBasis) -> None:
    """Write the basis atomically (a temporary file in the same folder, then os.replace)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with replaced_atomically(path) as tmp, open(tmp, "wb") as handle:
        np.savez(handle, format=np.int64(CACHE_FORMAT), shapes=basis.shapes, frequencies=basis.frequencies,
                 damping_matrix=basis.modal_damping_matrix(), node_ids=basis.node_ids,
                 coordinates=basis.coordinates, residuals=basis.residuals, residual=basis.residual,
                 residual_dofs=np.zeros((0, 2), dtype=np.int64) if basis.residual_dofs is None else basis.residual_dofs)


def _load(path: Path, frame: Frame) -> Optional[ModalBasis]:
    """The cached basis, or None when the file is missing, unreadable, partial or for another model."""
    try:
        # Our own handle: np.load leaks its file when the zip directory is unreadable.
        with open(path, "rb") as handle, np.load(handle, allow_pickle=False) as data:
            if set(_CACHE_KEYS) - set(data.files) or int(data["format"]) != CACHE_FORMAT:
                return None
            arrays = {k: data[k] for k in _CACHE_KEYS[1:]}
    except Exception:    # noqa: BLE001 - whatever a damaged file raises, the cure is a rebuild
        return None
    n = arrays["frequencies"].shape[0] if arrays["frequencies"].ndim == 1 else -1
    if (arrays["shapes"].shape != (frame.n_dofs, n) or arrays["damping_matrix"].shape != (n, n)
            or arrays["residuals"].shape != (n,) or not np.array_equal(arrays["node_ids"], frame.node_ids)
            or arrays["residual"].shape != (n,) or arrays["residual"].dtype != bool
            or arrays["residual_dofs"].ndim != 2 or arrays["residual_dofs"].shape[1:] != (2,)
            or not np.array_equal(arrays["coordinates"], frame.coordinates)):
        return None
    try:
        basis = ModalBasis(arrays["shapes"], arrays["frequencies"], damping_matrix=arrays["damping_matrix"],
                           nodes=arrays["node_ids"], coordinates=arrays["coordinates"], residual=arrays["residual"])
    except InputError:
        return None
    basis.residuals = arrays["residuals"]
    basis.residual_dofs = arrays["residual_dofs"].astype(np.int64) if arrays["residual_dofs"].size else None
    return basis


def _identify(basis: ModalBasis, frame: Frame, m: Any) -> Dict[str, Tuple[int, float]]:
    """Index and frequency (Hz) of the bounce (vertical) and pitch (about y) suspension modes.

    By the shape: the mass-weighted share of each mode on the rigid vertical translation and on
    the rigid rotation about the y axis through the CG; the mode with the largest share wins.
    """
    xyz = frame.coordinates
    share_x = m @ _translation(frame.n_dofs, 0)
    cg = np.array([(m @ _translation(frame.n_dofs, a))[a::6] @ xyz[:, a] for a in range(3)]) / share_x[0::6].sum()
    vertical = np.zeros(frame.n_dofs)
    vertical[2::6] = 1.0
    pitch = np.zeros(frame.n_dofs)
    pitch[0::6] = xyz[:, 2] - cg[2]          # rotation θ about y: u = θ z, w = −θ x
    pitch[2::6] = -(xyz[:, 0] - cg[0])
    pitch[4::6] = 1.0
    out = {}
    for name, rigid in (("bounce", vertical), ("pitch", pitch)):
        mr = m @ rigid
        share = np.where(basis.residual, -1.0, (basis.shapes.T @ mr) ** 2 / (rigid @ mr))
        k = int(np.argmax(share))
        out[name] = (k, float(basis.frequencies[k]))
    return out


def _translation(n_dofs: int, axis: int) -> np.ndarray:
    """The rigid unit translation along ``axis`` (0, 1, 2) as a DOF vector."""
    r = np.zeros(n_dofs)
    r[axis::6] = 1.0
    return r


def city_bus(cache: bool = True, progress: Optional[bool] = None, max_frequency: float = 90.0,
             residual_vectors: bool = True) -> Example:
    """A 12 m city bus: a beam chassis (64 146 DOF) with the paper's powertrain, mounts and torque.

    The chassis (x rearward from the front at x = -6 m to the rear at +6 m, y to the right,
    z up, origin at its centre of mass, like the paper's appendix):

    - a ladder frame: two rails (steel tubes 80 × 200 × 6 mm) at y = ±0.5 m, z = -0.95 m, nine
      cross-members every 1.5 m, outrigger posts up to the floor at every ring;
    - a floor at z = -0.75 m: six stringers (y = ±0.25, ±0.75, ±1.25 m)
      and cross-members every 0.25 m (40 × 60 × 3 mm);
    - 25 body ring frames every 0.5 m (floor cross-member, pillars 50 × 80 × 3 mm up to the
      cant rails at z = 1.5 m, a roof bow cambered to z = 1.7 m), waist rails (z = 0.1 m) and
      window rails (z = 1.15 m) along both sides, five roof stringers, Warren skirt diagonals
      between the floor edge and the waist rail except in the three right-side door bays;
    - 50 mm elements everywhere (the diagonals' subdivision makes the count exactly 10 691 nodes,
      64 146 DOF); 11 332 beams + 549 lumped masses + 4 springs = 11 885 elements, as the paper.

    Masses (8008 kg, CG at the origin to round-off, Table 2): 3.41 t of steel, glazing 10 kg/m on
    the waist and window rails (0.48 t), 1.5 t of equipment lumped on 549 ladder-frame nodes
    with a linear gradient in x and y, and floor (5.6 kg/m, 1.1 t) and roof (12.4 kg/m, 1.5 t)
    trims solved for so that the total mass and the three first moments are exact. Inertia tensor at the CG (kg m², tensor entries;
    Table 2 in brackets): Ixx 14 542 (12 253), Iyy 110 584 (119 154), Izz 106 439 (117 990),
    off-diagonal entries 264 (xy), 50 (xz), 70 (yz) (Table 2: -1781, 2, -66).

    Suspension (Table 4): springs to ground at the four positions, front Kx = Ky = 8e6,
    Kz = 1.2e5 N/m, rear Kx = Ky = 2.6e7, Kz = 2.4e5 N/m, with vertical viscous dampers of
    25 % of critical on the rigid bounce, shared in proportion to Kz (6 328 N s/m front,
    12 656 N s/m rear; the paper gives none). The chassis nodes there, and at the three mount
    positions of Table 3 (the engine cradle), are each joined by a tripod of stiff brackets
    (120 × 120 × 10 mm, legs 0.05-0.6 m) to three nearby frame nodes at least 0.15 m apart. Structural Rayleigh damping ``C = α M + β K`` with
    ζ = 0.5 % at 10 Hz and 1.5 % at 60 Hz (α = 0.323 1/s, β = 7.73e-5 s). The dampers make the
    modal damping matrix full.

    Powertrain (Table 1): 1147 kg, CG (4.61, -0.67, -0.53) m, inertia
    ``[[Ixx, -Ixy, -Ixz], [-Ixy, Iyy, -Iyz], [-Ixz, -Iyz, Izz]]`` from Ixx 57.55, Iyy 328.14,
    Izz 335.31, Ixy 37.60, Ixz -32.77, Iyz 8.45 kg m². Three mounts (Table 3) with
    k = 1e6 N/m and c = 15 000 N s/m in each direction. Load: a 220 N m dynamic torque about
    the crankshaft, taken along global x: ``(0, 0, 0, 220, 0, 0)``. ``engine``: a six-cylinder
    in-line diesel for run-ups (:func:`bus_engine`, which says which figures are published
    and which assumed). Output: vertical
    displacement (component 3) of the floor node at (-5.25, -0.75, -0.75) m, under the
    driver's seat (front left). Default sweep: 1-60 Hz, 591 points.

    The modes come from shift-invert Lanczos on the 64 146 DOF, the number below
    ``max_frequency`` counted first from the inertia of K - ω²M; the first call takes a while,
    later ones load the cached basis. The model has fewer modes below 60 Hz than the paper's
    (89 against 270: its model has plates), 141 below the default 90 Hz. The suspension modes (roll, pitch and bounce, the last two coupled
    because the front and rear stiffness moments differ) lie below 3 Hz, below the first
    elastic mode. ρ(D) of the default case exceeds 1 in bands at the low end of the sweep and
    stays below 1 over its upper part: the Neumann series converges there, as in the paper.
    ``details`` of the returned example records the times of this build and the bounce and
    pitch modes.

    Parameters
    ----------
    cache : bool, default True
        Load the modal basis from, and save it to, :func:`cache_folder` as an ``.npz`` (no
        pickle) named ``city_bus-<hash>.npz``; the hash covers the assembled K, M, C, the
        supports, ``max_frequency`` and the cache format, so a changed model is rebuilt. A
        missing, corrupted or partial file is rebuilt (written to a temporary file, then
        renamed).
    progress : bool, optional
        Report the stages on stderr (default: when stderr is a terminal).
    max_frequency : float, default 90
        Keep the chassis modes up to this frequency (Hz): 1.5 times the top of the default
        sweep, the usual rule for an accurate response up to f being modes to 1.5-2 f with
        residual vectors.
    residual_vectors : bool, default True
        Add residual vectors (:func:`ptcoupling.fe.modes`) for loads at the three mount nodes'
        translations, the driver's seat and the four suspension dampers. They take the
        truncated modes' static share there: with them the full basis to 90 Hz follows the
        direct FE solution closely over 1-60 Hz, without them it misses the dampers' and the
        brackets' static flexibility (see ``ptcoupling demo``'s accuracy budget).

    Returns
    -------
    Example
        ``details``: ``build_time``, ``modal_time`` (0 when loaded), ``load_time`` (s),
        ``cached`` (bool), ``cache_file`` (str or None), ``n_modes`` (eigenvectors),
        ``n_residual`` (residual vectors), ``bounce`` and
        ``pitch`` (mode index, Hz), ``driver_node``, ``mount_nodes``, ``suspension_nodes``,
        ``trims`` (the non-structural masses, kg/m, by member kind).

    Examples
    --------
    The first call extracts the modes (the long part), later ones load them from the cache:

    >>> import ptcoupling as ptc
    >>> bus = ptc.examples.city_bus()                           # doctest: +SKIP
    >>> bus.frame.n_dofs, bus.basis.n_modes, bus.basis.n_residual  # doctest: +SKIP
    (64146, 155, 14)
    >>> response = bus.frequency_response(method="second_order")  # doctest: +SKIP
    >>> response.acceleration.shape                             # doctest: +SKIP
    (591, 1)
    """
    max_frequency = real_scalar(max_frequency, "max_frequency", positive=True, unit="Hz")
    if not isinstance(cache, (bool, np.bool_)):
        raise InputError(f"cache: expected True or False, got {cache!r}")
    if not isinstance(residual_vectors, (bool, np.bool_)):
        raise InputError(f"residual_vectors: expected True or False, got {residual_vectors!r}")
    show = enabled(progress)
    with Progress("city bus", enabled=show) as bar:
        start = time.perf_counter()
        frame, info = _build_frame()
        build_time = time.perf_counter() - start
        bar.stage(f"frame built: {frame!r} in {build_time:.2f} s")
        residual_dofs = _residual_dofs(info) if residual_vectors else None
        path = (cache_folder() / f"city_bus-{_model_hash(frame, max_frequency, residual_dofs)}.npz"
                if cache else None)
        basis, modal_time, load_time = None, 0.0, 0.0
        if path is not None and path.exists():
            t0 = time.perf_counter()
            basis = _load(path, frame)
            load_time = time.perf_counter() - t0
            bar.stage(f"modal basis loaded from {path} in {load_time:.2f} s" if basis is not None
                      else f"cache file {path} unreadable or stale: rebuilding")
        cached = basis is not None
        if basis is None:
            t0 = time.perf_counter()
            basis = _modal_basis(frame, max_frequency, residual_dofs, show)
            modal_time = time.perf_counter() - t0
            bar.stage(f"{basis.n_modes - basis.n_residual} modes up to {max_frequency:g} Hz"
                      + (f" + {basis.n_residual} residual vectors" if basis.n_residual else "")
                      + f" in {modal_time:.1f} s")
            if path is not None:
                try:
                    _save(path, basis)
                    bar.stage(f"modal basis saved to {path}")
                except OSError as exc:    # a read-only cache folder must not lose the result
                    bar.stage(f"could not save the modal basis to {path}: {exc}")
    modes = _identify(basis, frame, frame.matrices()[1])
    mount_nodes = info["mount_nodes"]
    mounts = [Mount(p, stiffness=MOUNT_STIFFNESS, damping=MOUNT_DAMPING, node=n, name=f"mount {i + 1}")
              for i, (p, n) in enumerate(zip(MOUNT_POSITIONS, mount_nodes))]
    details: Dict[str, Any] = dict(build_time=build_time, modal_time=modal_time, load_time=load_time, cached=cached,
                                   cache_file=None if path is None else str(path),
                                   n_modes=basis.n_modes - basis.n_residual, n_residual=basis.n_residual,
                                   bounce=modes["bounce"], pitch=modes["pitch"], driver_node=info["driver_node"],
                                   mount_nodes=mount_nodes, suspension_nodes=info["suspension_nodes"],
                                   trims=info["trims"])
    powertrain = _powertrain()
    return Example(
        frame=frame, basis=basis, powertrain=powertrain, mounts=mounts, engine=bus_engine(powertrain),
        powertrain_load=np.array([0, 0, 0, TORQUE, 0, 0], dtype=complex),
        outputs=[(info["driver_node"], 3)], frequencies=np.linspace(1.0, 60.0, 591),
        description=(f"City bus (paper section 5): beam chassis {frame.n_nodes} nodes / {frame.n_dofs} DOF / "
                     f"{frame.n_elements} elements, 8008 kg; {basis.n_modes - basis.n_residual} modes up to "
                     f"{max_frequency:g} Hz{f' + {basis.n_residual} residual vectors' if basis.n_residual else ''} "
                     f"(bounce {modes['bounce'][1]:.2f} Hz, pitch {modes['pitch'][1]:.2f} Hz); powertrain 1147 kg "
                     f"on 3 mounts; 220 N m torque about x; output: floor under the driver's seat, vertical."),
        details=details)
