"""A 12 m city-bus chassis (by default beams, shell panels and lumped masses, as the paper's; or
beams only) with the paper's powertrain, mounts, suspension and torque.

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
CACHE_FORMAT = 4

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


def _brackets(coords: np.ndarray, attach: np.ndarray, candidates: Optional[np.ndarray] = None
              ) -> Tuple[str, np.ndarray, np.ndarray]:
    """The bracket beams joining each attachment node (numbered after the ``coords`` nodes) to
    three frame nodes (a stiff tripod): the nearest one, then the nearest at least BRACKET_SPREAD
    from those already taken, so the legs are not collinear. ``candidates`` (bool per node):
    the nodes a foot may take (default: all)."""
    n_struct = coords.shape[0]
    distance = np.linalg.norm(coords[None, :, :] - attach[:, None, :], axis=2)
    if distance.min() < 1e-6:
        raise AssertionError("city bus: an attachment point coincides with a frame node")  # pragma: no cover
    if candidates is not None:
        distance[:, ~candidates] = np.inf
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
    return "bracket", bracket, _orientation_off_axis(axis)


def _frame_with_attachments(coords: np.ndarray) -> Tuple[Frame, np.ndarray, np.ndarray]:
    """A frame of the structure's nodes followed by one node at each mount and suspension point
    (Tables 3 and 4): (frame, node ids in row order, the attachment points)."""
    attach = np.array([p for p in MOUNT_POSITIONS] + [p for p, _ in SUSPENSION], dtype=float)
    ids = np.arange(1, coords.shape[0] + attach.shape[0] + 1)
    frame = Frame()
    frame.add_nodes(ids, np.vstack([coords, attach]))
    return frame, ids, attach


def _attachment_nodes(ids: np.ndarray, n_struct: int) -> Dict[str, List[int]]:
    """The node ids of the mount and suspension points (after the ``n_struct`` structure nodes)."""
    return dict(mount_nodes=[int(ids[n_struct + i]) for i in range(len(MOUNT_POSITIONS))],
                suspension_nodes=[int(ids[n_struct + len(MOUNT_POSITIONS) + i]) for i in range(len(SUSPENSION))])


def _suspend(frame: Frame, ids: np.ndarray, n_struct: int) -> None:
    """The suspension springs and vertical dampers (Table 4) to ground, and the structural damping."""
    for (_position, stiffness), i, c in zip(SUSPENSION, range(len(SUSPENSION)), _suspension_damping()):
        frame.add_spring(int(ids[n_struct + len(MOUNT_POSITIONS) + i]), stiffness, damping=[0.0, 0.0, c])
    frame.rayleigh_damping(*_rayleigh())


def _build_frame() -> Tuple[Frame, Dict[str, Any]]:
    """The bus chassis with its brackets, masses, suspension and damping; and node bookkeeping."""
    coords, beams, info = _chassis_mesh()
    frame, ids, attach = _frame_with_attachments(coords)
    n_struct = coords.shape[0]
    steel = Material(**STEEL)
    sections = {k: BeamSection.rectangular_tube(*v) for k, v in SECTIONS.items()}
    beams = beams + [_brackets(coords, attach)]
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
    _suspend(frame, ids, n_struct)
    info.update(n_struct=n_struct, **_attachment_nodes(ids, n_struct),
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


# -- the shell-panel bus, city_bus()'s default: a skin of shells on a lighter beam frame --
PANEL_X_SEGMENTS = 120                # 100 mm along x (121 stations)
PANEL_STEP = 0.1                      # element size aimed at around the section (m)
PANEL_RING_EVERY = 5                  # window pillars every 0.5 m (25 rings, the beam bus's stations)
#: Rings (0..24, ring k at x = -6 + 0.5 k) with a full hoop: a floor cross-member, skirt and
#: upper pillars and a roof bow. Every second one: the element count leaves no more beams.
PANEL_HOOP_RINGS = tuple(range(0, 25, 2))
PANEL_FLOOR_Y = (-1.25, -0.75, -0.5, 0.5, 0.75, 1.25)   # floor grid breakpoints (posts at ±0.5)
PANEL_LADDER_CROSS_EVERY = 15         # ladder cross-members every 1.5 m
PANEL_POST_SEGMENTS = 2
#: Skin thickness (m) by panel group (the material: PANEL_MATERIAL).
PANEL_THICKNESS = {"floor": 0.018, "side": 0.002, "roof": 0.001}
#: Panel material by group (STEEL where not given).
PANEL_MATERIAL: Dict[str, Dict[str, float]] = {"floor": dict(young=9e9, poisson=0.3, density=600.0)}
#: Nominal masses the solve starts from and stays near: trims (kg/m² of panel) and lumped
#: equipment (kg per group). The end equipment and the seats come in groups by side and by end
#: (front x < 0, rear x ≥ 0) so that the solve can give the mass Table 2's Σm xy: the steel
#: alone, with its door openings on the right, has a product of the other sign.
PANEL_NOMINAL = {"floor": 5.0, "roof": 2.0, "side_left": 2.0, "side_right": 2.0,
                 "front_left": 250.0, "front_right": 250.0, "rear_left": 350.0, "rear_right": 350.0,
                 "middle": 300.0, "roof_front": 250.0, "roof_rear": 350.0,
                 "wall_left": 500.0, "wall_right": 500.0,
                 "seats_left_front": 350.0, "seats_left_rear": 350.0,
                 "seats_right_front": 350.0, "seats_right_rear": 350.0}
#: Smallest share of its nominal mass an equipment group may be given.
PANEL_MIN_SHARE = 0.05
#: Share of the lumped masses left after the seats (the element count's free part) each
#: equipment group takes (the remainder of the rounding one more each, in this order).
PANEL_LUMP_SHARE = {"front_left": 0.1, "front_right": 0.1, "rear_left": 0.1, "rear_right": 0.1,
                    "middle": 0.1, "roof_front": 0.1, "roof_rear": 0.1, "wall_left": 0.15, "wall_right": 0.15}
#: Seat pedestals (PANEL_SECTIONS["seat_post"]) from the floor cross-member at y = ±PANEL_SEAT_Y
#: up to the seats' lumped masses at z = PANEL_SEAT_Z (a node of the skirt's grid), with an arm
#: of the same tube to the skirt pillar, at the hoop rings but the end ones and none in a door;
#: elements per post and per arm.
PANEL_SEAT_Y, PANEL_SEAT_Z, PANEL_SEAT_SEGMENTS = 0.75, FLOOR_Z + 5 / 8 * (WAIST_Z - FLOOR_Z), (2, 2)
PANEL_SECTIONS = dict(SECTIONS, seat_post=(0.08, 0.08, 0.005))
#: Second moments of the mass about the CG from Table 2's inertias: Σm x², Σm y², Σm z² (kg m²).
TABLE2_INERTIA = (12253.0, 119154.0, 117990.0)
#: Table 2's products of inertia Σm xy, Σm xz, Σm yz (kg m²; the tensor's entries are their
#: negatives, as for the powertrain's Table 1).
TABLE2_PRODUCTS = (-1781.0, 2.0, -66.0)


def _panel_material(group: str) -> Material:
    return Material(**PANEL_MATERIAL.get("side" if group.startswith("side") else group, STEEL))


def _second_moments_target() -> np.ndarray:
    ixx, iyy, izz = TABLE2_INERTIA
    return 0.5 * np.array([iyy + izz - ixx, ixx + izz - iyy, ixx + iyy - izz])


class _PanelMesh(_Mesh):
    """_Mesh with quads (by panel group), merged by the same coordinates."""

    def __init__(self) -> None:
        super().__init__()
        self.quads: List[Tuple[str, np.ndarray]] = []

    def add_quads(self, group: str, xyz: np.ndarray, quads: np.ndarray) -> None:
        self.points.append(xyz)
        self.quads.append((group, quads + self.count))
        self.count += len(xyz)

    def merge_all(self) -> Tuple[np.ndarray, List[Tuple[str, np.ndarray, np.ndarray]], List[Tuple[str, np.ndarray]]]:
        """Coordinates, beams and quads with coincident points merged and unused points dropped."""
        xyz = np.vstack(self.points)
        keys = np.round(xyz * 1e6).astype(np.int64)
        _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        inverse = inverse.reshape(-1)
        beams = []
        seen: set = set()
        n = first.size
        for kind, pairs, orient in self.pairs:
            p = inverse[pairs]
            ordered = np.sort(p, axis=1)
            code = ordered[:, 0] * n + ordered[:, 1]
            fresh = np.array([c not in seen for c in code.tolist()], dtype=bool)
            seen.update(code[fresh].tolist())
            beams.append((kind, p[fresh], orient[fresh]))
        quads = [(g, inverse[q]) for g, q in self.quads]
        used = np.zeros(n, dtype=bool)
        for _, p, _ in beams:
            used[p.reshape(-1)] = True
        for _, q in quads:
            used[q.reshape(-1)] = True
        renumber = np.cumsum(used) - 1
        coords = xyz[first][used]
        return (coords, [(k, renumber[p], o) for k, p, o in beams], [(g, renumber[q]) for g, q in quads])


def _door_edges() -> List[int]:
    """Rings at an edge of a door opening (bays DOOR_BAYS on the right side)."""
    bays = set(DOOR_BAYS)
    return [k for k in range(PANEL_X_SEGMENTS // PANEL_RING_EVERY + 1) if (k - 1 in bays) != (k in bays)]


def _door_middles() -> List[int]:
    """Rings inside a door opening: the bays on both sides of the ring are door bays."""
    bays = set(DOOR_BAYS)
    return [k for k in range(PANEL_X_SEGMENTS // PANEL_RING_EVERY + 1) if k - 1 in bays and k in bays]


def _subdivided(breaks: Any) -> np.ndarray:
    """Points of a polyline in the (y, z) plane: legs cut into elements of about PANEL_STEP."""
    b = np.asarray(breaks, dtype=float)
    out = [b[:1]]
    for a, c in zip(b[:-1], b[1:]):
        n = max(1, int(round(np.linalg.norm(c - a) / PANEL_STEP)))
        out.append(a + (c - a) * (np.arange(1, n + 1)[:, None] / n))
    return np.vstack(out)


def _panel_section() -> List[Tuple[np.ndarray, np.ndarray]]:
    """The two skin pieces of the cross-section (points (n, 2) and each leg's panel group):
    the lower one from the left waist rail down, across the floor and up to the right waist
    rail; the upper one from the left window rail up, over the cambered roof and down to the
    right window rail (the window band between is open)."""
    h = HALF_WIDTH
    lower = np.vstack([_subdivided([(-h, WAIST_Z), (-h, FLOOR_Z)]),
                       _subdivided([(y, FLOOR_Z) for y in PANEL_FLOOR_Y])[1:],
                       _subdivided([(h, FLOOR_Z), (h, WAIST_Z)])[1:]])
    roof_y = np.linspace(-h, h, int(round(2 * h / PANEL_STEP)) + 1)
    upper = np.vstack([_subdivided([(-h, WINDOW_Z), (-h, CANTRAIL_Z)]),
                       np.column_stack([roof_y, _camber(roof_y)])[1:],
                       _subdivided([(h, CANTRAIL_Z), (h, WINDOW_Z)])[1:]])
    pieces = []
    for pts in (lower, upper):
        a, b = pts[:-1], pts[1:]
        side = np.isclose(np.abs(a[:, 0]), h) & np.isclose(a[:, 0], b[:, 0])
        group = np.where(side, np.where(a[:, 0] < 0, "side_left", "side_right"),
                         np.where(np.isclose(a[:, 1], FLOOR_Z) & np.isclose(b[:, 1], FLOOR_Z), "floor", "roof"))
        pieces.append((pts, group))
    return pieces


def _panel_mesh() -> Tuple[np.ndarray, List[Tuple[str, np.ndarray, np.ndarray]], List[Tuple[str, np.ndarray]],
                           Dict[str, Any]]:
    """Node coordinates, beams (without brackets) and quads of the panel bus."""
    mesh = _PanelMesh()
    x = np.linspace(X_FRONT, X_REAR, PANEL_X_SEGMENTS + 1)
    ring_x = x[::PANEL_RING_EVERY]
    nx = x.size
    for pts, group in _panel_section():
        n = pts.shape[0]
        xyz = np.zeros((nx, n, 3))
        xyz[:, :, 0] = x[:, None]
        xyz[:, :, 1:] = pts[None]
        i, j = np.meshgrid(np.arange(nx - 1), np.arange(n - 1), indexing="ij")
        i, j = i.reshape(-1), j.reshape(-1)
        quads = np.column_stack([i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1])
        g = group[j]
        door = (g == "side_right") & np.isin(i // PANEL_RING_EVERY, DOOR_BAYS)
        for name in ("floor", "side_left", "side_right", "roof"):
            keep = (g == name) & ~door
            if keep.any():
                mesh.add_quads(name, xyz.reshape(-1, 3), quads[keep])
        # Hoops: floor cross-members, skirt and upper pillars, roof bows at the hoop rings.
        kinds = np.where(g[:n - 1] == "floor", "floor", np.where(g[:n - 1] == "roof", "roof_bow", "pillar"))[: n - 1]
        legs = np.stack([pts[:-1], pts[1:]], axis=1)
        for kind, orient in (("floor", (0, 0, 1)), ("pillar", (1, 0, 0)), ("roof_bow", (1, 0, 0))):
            sel = kinds == kind
            if not sel.any():
                continue
            for k in PANEL_HOOP_RINGS:
                use = sel.copy()
                if kind == "pillar" and k in _door_middles():
                    use &= group[: n - 1] != "side_right"       # no pillar through the middle of a door
                if use.any():
                    mesh.transverse(kind, ring_x[k:k + 1], legs[use], np.ones(int(use.sum()), dtype=np.int64), orient)
            if kind == "pillar":
                # Door pillars: at each edge of a door opening that no hoop has, floor to waist
                # in two elements (the element count leaves no more).
                chain = legs[sel & (group[: n - 1] == "side_right")]
                if chain.size and (group == "floor").any():
                    points = np.vstack([chain[:, 0], chain[-1:, 1]])
                    half = points[[0, points.shape[0] // 2, -1]]
                    door_legs = np.stack([half[:-1], half[1:]], axis=1)
                    edges = [k for k in _door_edges() if k not in PANEL_HOOP_RINGS]
                    mesh.transverse(kind, ring_x[edges], door_legs, np.ones(2, dtype=np.int64), orient)
    # Longitudinal members on the skin: waist and window rails (the window openings' edges).
    lines = _PanelLines(mesh, x)
    lines.add("window_rail", [-HALF_WIDTH] * 2 + [HALF_WIDTH] * 2, [WAIST_Z, WINDOW_Z] * 2)
    # Ladder frame: rails, cross-members, posts up to the floor at every ring.
    lines.add("rail", [-RAIL_Y, RAIL_Y], RAIL_Z)
    ladder_segments = int(round(2 * RAIL_Y / PANEL_STEP))
    mesh.transverse("ladder_cross", x[::PANEL_LADDER_CROSS_EVERY], np.array([[[-RAIL_Y, RAIL_Z], [RAIL_Y, RAIL_Z]]]),
                    np.array([ladder_segments]), (0, 0, 1))
    posts = np.array([[[-RAIL_Y, RAIL_Z], [-RAIL_Y, FLOOR_Z]], [[RAIL_Y, RAIL_Z], [RAIL_Y, FLOOR_Z]]])
    mesh.transverse("post", ring_x, posts, np.array([PANEL_POST_SEGMENTS] * 2), (1, 0, 0))
    for side in (-1.0, 1.0):
        # No seat in a door opening (on the right side).
        xs = ring_x[[k for k in PANEL_HOOP_RINGS[1:-1] if side < 0 or k not in _door_middles()]]
        legs = np.array([[[side * PANEL_SEAT_Y, FLOOR_Z], [side * PANEL_SEAT_Y, PANEL_SEAT_Z]],
                         [[side * PANEL_SEAT_Y, PANEL_SEAT_Z], [side * HALF_WIDTH, PANEL_SEAT_Z]]])
        mesh.transverse("seat_post", xs, legs, np.array(PANEL_SEAT_SEGMENTS), (1, 0, 0))
    # Window pillars (waist to window rail) at every ring: their subdivision makes up the node
    # count of the paper's mesh.
    windows = np.array([[[-HALF_WIDTH, WAIST_Z], [-HALF_WIDTH, WINDOW_Z]], [[HALF_WIDTH, WAIST_Z], [HALF_WIDTH, WINDOW_Z]]])
    trial, _, _ = mesh.merge_all()
    n_pillars = 2 * ring_x.size
    spare = TARGET_NODES - trial.shape[0] - len(MOUNT_POSITIONS) - len(SUSPENSION)
    if spare < 0:
        raise AssertionError(f"city bus panels: {trial.shape[0]} nodes before the window pillars")  # pragma: no cover
    inner, extra = divmod(spare, n_pillars)
    segments = np.full(n_pillars, inner + 1)
    segments[np.linspace(0, n_pillars - 1, extra).round().astype(int) if extra else []] += 1
    ends = np.zeros((n_pillars, 2, 3))
    ends[:, :, 0] = np.repeat(ring_x, 2)[:, None]
    ends[:, :, 1:] = np.tile(windows, (ring_x.size, 1, 1))
    xyz, pairs = _polyline(ends, segments)
    mesh.add("pillar", xyz, pairs, (1, 0, 0))
    coords, beams, quads = mesh.merge_all()
    return coords, beams, quads, {"ring_x": ring_x, "window_segments": segments}


class _PanelLines:
    """Full-length lines along x through the panel bus's stations."""

    def __init__(self, mesh: _Mesh, x: np.ndarray) -> None:
        self.mesh, self.x = mesh, x

    def add(self, kind: str, y: Any, z: Any) -> None:
        y, z = np.broadcast_arrays(np.asarray(y, float), np.asarray(z, float))
        for yy, zz in zip(y, z):
            xyz = np.column_stack([self.x, np.full(self.x.size, yy), np.full(self.x.size, zz)])
            starts = np.arange(self.x.size - 1)
            self.mesh.add(kind, xyz, np.column_stack([starts, starts + 1]), (0, 0, 1))


def _products(p: np.ndarray) -> np.ndarray:
    """(1, x, y, z, x², y², z², xy, xz, yz) of points ``p`` (..., 3), shape (..., 10)."""
    x, y, z = p[..., 0:1], p[..., 1:2], p[..., 2:3]
    return np.concatenate([np.ones_like(x), p, p ** 2, x * y, x * z, y * z], axis=-1)


def _quad_moments(xyz: np.ndarray) -> np.ndarray:
    """∫ (1, x, y, z, x², y², z², xy, xz, yz) dA over bilinear quads with corners ``xyz``
    (e, 4, 3), per quad (e, 10)."""
    from ..fe.shells import GAUSS, shape_functions
    n, dn = shape_functions(GAUSS)
    pts = np.einsum("pi,eia->epa", n, xyz)
    dxi = np.einsum("pi,eia->epa", dn[:, :, 0], xyz)
    deta = np.einsum("pi,eia->epa", dn[:, :, 1], xyz)
    da = np.linalg.norm(np.cross(dxi, deta), axis=2)          # unit Gauss weights
    return np.einsum("ep,epk->ek", da, _products(pts))


def _beam_moments(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """∫ (1, x, y, z, x², y², z², xy, xz, yz) ds along straight members a → b (e, 3), per
    member (e, 10): the two-point Gauss rule, exact for these quadratics."""
    length = np.linalg.norm(b - a, axis=1)[:, None]
    g = 0.5 / np.sqrt(3.0)
    return length * 0.5 * (_products((0.5 - g) * a + (0.5 + g) * b) + _products((0.5 + g) * a + (0.5 - g) * b))


def _panel_masses(coords: np.ndarray, beams: List[Tuple[str, np.ndarray, np.ndarray]],
                  quads: List[Tuple[str, np.ndarray]], steel: Material, n_masses: int
                  ) -> Tuple[Dict[str, float], Dict[str, Tuple[np.ndarray, float]], np.ndarray]:
    """Trims (kg/m² by panel group) and equipment (nodes, kg per node, by group) giving 8008 kg,
    the CG at the origin, Table 2's second moments and its three products.

    Fixed: the beams' steel, the skin (PANEL_MATERIAL, PANEL_THICKNESS), the glazing on the
    window rails (GLAZING_TRIM). Solved for, non-negative and as near the nominal PANEL_NOMINAL
    as the ten conditions allow: the trims on the floor, roof and left and right side panels,
    and thirteen groups of lumped masses (equal masses in a group): at the front and rear ends
    of the floor and ladder frame, left and right, on the ladder frame between them, on the
    roof at the front and rear (heating and air conditioning), along both side walls at seat
    height, and the seats by side and by end. Conditions: the total mass, the three first
    moments, Σm x², Σm y², Σm z² (whence Ixx, Iyy, Izz), Σm xy, Σm xz and Σm yz. Returns the
    trims, the groups and the achieved (mass, first moments, Σm x², Σm y², Σm z², Σm xy, Σm xz,
    Σm yz).
    """
    from scipy.optimize import lsq_linear
    fixed = np.zeros(10)
    for kind, pairs, _ in beams:
        mu = steel.density * BeamSection.rectangular_tube(*PANEL_SECTIONS[kind]).area
        mu += GLAZING_TRIM if kind == "window_rail" else 0.0
        fixed += mu * _beam_moments(coords[pairs[:, 0]], coords[pairs[:, 1]]).sum(axis=0)
    unit: Dict[str, np.ndarray] = {}
    for group, q in quads:
        moments = _quad_moments(coords[q]).sum(axis=0)
        thick = PANEL_THICKNESS["side" if group.startswith("side") else group]
        fixed += _panel_material(group).density * thick * moments
        unit[group] = unit.get(group, 0.0) + moments
    # Equipment candidates.
    x, y, z = coords.T
    floor = np.isclose(z, FLOOR_Z)
    ladder = np.isclose(z, RAIL_Z) & (np.abs(y) <= RAIL_Y + 1e-9)
    roof = (z > CANTRAIL_Z + 0.05) & (np.abs(y) <= 0.75)
    seat = np.isclose(np.abs(y), PANEL_SEAT_Y) & np.isclose(z, PANEL_SEAT_Z)
    hoop = np.isin(np.round(x, 6), np.round(X_FRONT + 0.5 * np.array(PANEL_HOOP_RINGS), 6))
    wall = np.isclose(np.abs(y), HALF_WIDTH) & (z > FLOOR_Z + 0.2) & (z < WAIST_Z - 0.2) & hoop
    central = (floor | ladder) & (np.abs(y) <= RAIL_Y + 1e-9)
    left, right, rear = y < 0, y > 0, x >= 0
    candidates = {"front_left": central & (x <= -4.5) & left, "front_right": central & (x <= -4.5) & right,
                  "rear_left": central & (x >= 4.5) & left, "rear_right": central & (x >= 4.5) & right,
                  "middle": ladder & (np.abs(x) < 4.5), "roof_front": roof & (x > -5.0) & (x < -3.0),
                  "roof_rear": roof & (x > 2.0) & (x < 5.0), "wall_left": wall & left, "wall_right": wall & right}
    seat_groups = {"seats_left_front": seat & left & ~rear, "seats_left_rear": seat & left & rear,
                   "seats_right_front": seat & right & ~rear, "seats_right_rear": seat & right & rear}
    candidates.update(seat_groups)
    names = list(PANEL_LUMP_SHARE)
    n_seats = int(seat.sum())
    sizes = np.floor(np.array([PANEL_LUMP_SHARE[k] for k in names]) * (n_masses - n_seats)).astype(int)
    sizes[:n_masses - n_seats - sizes.sum()] += 1
    names += list(seat_groups)
    sizes = np.concatenate([sizes, [int(c.sum()) for c in seat_groups.values()]])
    nodes = {}
    for name, size in zip(names, sizes):
        pool = np.flatnonzero(candidates[name])
        pool = pool[np.lexsort((coords[pool, 1], coords[pool, 0]))]
        if not 0 < size <= pool.size:
            raise AssertionError(f"city bus panels: {size} masses for {pool.size} {name} nodes")  # pragma: no cover
        nodes[name] = pool[np.linspace(0, pool.size - 1, size).round().astype(int)]
        p = coords[nodes[name]]
        unit[name] = _products(p).mean(axis=0)
    groups = list(PANEL_NOMINAL)
    a = np.column_stack([unit[g] for g in groups])
    target = np.concatenate([[CHASSIS_MASS], np.zeros(3), _second_moments_target(), TABLE2_PRODUCTS])
    b = target - fixed
    p0 = np.array([PANEL_NOMINAL[g] for g in groups])
    second = _second_moments_target()
    scale = np.concatenate([[CHASSIS_MASS] * 4, second, np.sqrt(second[[0, 0, 1]] * second[[1, 2, 2]])])
    reg = 1e-5
    system = np.vstack([a * p0 / scale[:, None], reg * np.eye(len(groups))])
    rhs = np.concatenate([b / scale, reg * np.ones(len(groups))])
    # Every equipment group keeps at least PANEL_MIN_SHARE of its nominal mass.
    lower = np.array([0.0 if g in unit and g not in nodes else PANEL_MIN_SHARE for g in groups])
    q = lsq_linear(system, rhs, bounds=(lower, np.inf), method="bvls").x
    p = q * p0
    # Exact in the conditions on the groups off their bounds (a minimum-norm correction).
    active = q > lower + 1e-9
    delta = np.linalg.lstsq(a[:, active] / scale[:, None], (b - a @ p) / scale, rcond=None)[0]
    p[active] += delta
    if (p < 0).any():
        raise AssertionError(f"city bus panels: negative group mass {dict(zip(groups, p))}")  # pragma: no cover
    trims = {g: float(v) for g, v in zip(groups, p) if g in unit and g in ("floor", "roof", "side_left", "side_right")}
    lumps = {g: (nodes[g], float(v) / nodes[g].size) for g, v in zip(groups, p) if g in nodes}
    return trims, lumps, fixed + a @ p


def _build_panel_frame() -> Tuple[Frame, Dict[str, Any]]:
    """The panel bus: skin shells, beams, brackets, masses, suspension and damping."""
    coords, beams, quads, info = _panel_mesh()
    frame, ids, attach = _frame_with_attachments(coords)
    n_struct = coords.shape[0]
    steel = Material(**STEEL)
    on_beam = np.zeros(n_struct, dtype=bool)
    for _, pairs, _ in beams:
        on_beam[pairs.reshape(-1)] = True
    beams = beams + [_brackets(coords, attach, on_beam)]
    n_beams = sum(len(p) for _, p, _ in beams)
    n_shells = sum(len(q) for _, q in quads)
    n_masses = TARGET_ELEMENTS - n_beams - n_shells - len(SUSPENSION)
    trims, lumps, achieved = _panel_masses(np.vstack([coords, attach]), beams, quads, steel, n_masses)
    kinds: Dict[str, List[Tuple[np.ndarray, np.ndarray]]] = {}
    for kind, pairs, orient in beams:
        kinds.setdefault(kind, []).append((pairs, orient))
    for kind, parts in kinds.items():
        section = BeamSection.rectangular_tube(*PANEL_SECTIONS[kind],
                                               nonstructural_mass=GLAZING_TRIM if kind == "window_rail" else 0.0)
        frame.add_beams(ids[np.vstack([p for p, _ in parts])], section, steel,
                        orientation=np.vstack([o for _, o in parts]))
    for group, q in quads:
        thick = PANEL_THICKNESS["side" if group.startswith("side") else group]
        frame.add_shells(ids[q], thick, _panel_material(group), nonstructural_mass=trims[group])
    for _group, (nodes, mass) in lumps.items():
        for node in nodes:
            frame.add_mass(int(ids[node]), mass)
    _suspend(frame, ids, n_struct)
    floor = np.isclose(coords[:, 2], FLOOR_Z)
    # The nearest floor node: two are equally near (x = -5.3 and -5.2 m); argmin takes the
    # first, the front one (the nodes are numbered in order of x).
    driver = np.flatnonzero(floor)[np.argmin(np.linalg.norm(coords[floor] - np.array(DRIVER_SEAT), axis=1))]
    info.update(n_struct=n_struct, **_attachment_nodes(ids, n_struct),
                trims=dict(trims, window_rail=GLAZING_TRIM), driver_node=int(ids[driver]),
                equipment={g: (int(n.size), m * n.size) for g, (n, m) in lumps.items()}, achieved=achieved)
    return frame, info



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


def _model_hash(frame: Frame, max_frequency: float, residual_dofs: Optional[List[Tuple[int, int]]] = None,
                panels: bool = False) -> str:
    """SHA-256 of everything the basis depends on: the assembled K, M, C, the supports, the
    cutoff, the residual vectors' load DOFs (and, for the panel bus only, ``panels``, so that
    adding the variant left the beam bus's key as it was)."""
    digest = hashlib.sha256()
    head = {"format": CACHE_FORMAT, "max_frequency": max_frequency, "residual_dofs": residual_dofs}
    if panels:
        head["panels"] = True
    digest.update(json.dumps(head, sort_keys=True).encode())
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
               "residual", "residual_dofs", "frame_energy")


def _save(path: Path, basis: ModalBasis) -> None:
    """Write the basis atomically (a temporary file in the same folder, then os.replace)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with replaced_atomically(path) as tmp, open(tmp, "wb") as handle:
        np.savez(handle, format=np.int64(CACHE_FORMAT), shapes=basis.shapes, frequencies=basis.frequencies,
                 damping_matrix=basis.modal_damping_matrix(), node_ids=basis.node_ids,
                 coordinates=basis.coordinates, residuals=basis.residuals, residual=basis.residual,
                 residual_dofs=np.zeros((0, 2), dtype=np.int64) if basis.residual_dofs is None else basis.residual_dofs,
                 frame_energy=np.zeros(0) if basis.frame_energy is None else basis.frame_energy)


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
            or arrays["frame_energy"].shape not in ((n,), (0,))
            or not np.array_equal(arrays["coordinates"], frame.coordinates)):
        return None
    try:
        basis = ModalBasis(arrays["shapes"], arrays["frequencies"], damping_matrix=arrays["damping_matrix"],
                           nodes=arrays["node_ids"], coordinates=arrays["coordinates"], residual=arrays["residual"])
        basis.residual_dofs = arrays["residual_dofs"] if arrays["residual_dofs"].size else None
        basis.frame_energy = arrays["frame_energy"] if arrays["frame_energy"].size else None
    except InputError:
        return None
    basis.residuals = arrays["residuals"]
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
             residual_vectors: bool = True, panels: bool = True) -> Example:
    """A 12 m city bus, the paper's industrial case: a chassis of 64 146 DOF with the paper's
    powertrain, mounts and torque.

    The chassis (x rearward from the front at x = -6 m to the rear at +6 m, y to the right,
    z up, origin at its centre of mass, like the paper's appendix) is, by default, a body of
    beams, plates and concentrated masses as the paper's, with its counts (10 691 nodes,
    64 146 DOF, 11 885 elements):

    - a skin of 8 400 flat four-node shells on a 100 mm grid (121 stations along x; about
      100 mm round the section): the floor at z = -0.75 m (18 mm plywood, E = 9 GPa,
      600 kg/m³), the side skirts from the floor to the waist rail at z = 0.1 m and the upper
      side strips from the window rail (z = 1.15 m) to the cant at z = 1.5 m (2 mm steel), the
      roof cambered to z = 1.7 m (1 mm steel). The window band between the waist and window
      rails is open, and so are the skirts of the six right-side door bays (front door
      x -5.5..-4.5 m, middle 0..1 m, rear 3.5..4.5 m);
    - beams on the shell grid lines (shared nodes): waist and window rails along both sides
      (40 × 60 × 3 mm, glazing 10 kg/m), and at every second ring (every 1 m) a hoop of a floor
      cross-member (40 × 60 × 3 mm), skirt and upper pillars (50 × 80 × 3 mm, none through the
      middle of a door) and a roof bow (40 × 50 × 2 mm); door pillars floor to waist at the
      door edges no hoop has (two elements each);
    - window pillars (50 × 80 × 3 mm) at every ring (every 0.5 m) across the open window band,
      whose subdivision (29-30 elements each) makes the node count exactly 10 691;
    - the ladder frame: two rails (steel tubes 80 × 200 × 6 mm) at y = ±0.5 m, z = -0.95 m, nine
      cross-members every 1.5 m, posts up to the floor at every ring;
    - 20 seats (11 left, 9 right: none in a door) at the hoops but the end ones, each on a
      pedestal (80 × 80 × 5 mm) from the floor cross-member at y = ±0.75 m up to the seat at
      z = -0.22 m and an arm of the same tube to the skirt pillar, so that the seats move with
      the body rather than sway on their own;
    - brackets to the mount and suspension points (below), their feet taken on beam nodes;
    - 3 440 beams + 8 400 shells + 41 lumped masses + 4 springs = 11 885 elements: the number of
      lumped masses is what the beams and shells leave of the paper's count.

    Masses (8008 kg): 2.06 t of beam steel, 0.25 t of brackets, the skin (plywood 0.32 t, side steel 0.40 t, roof
    steel 0.24 t), glazing 10 kg/m on the waist and window rails; solved for (non-negative,
    near nominal values, by a bounded least-squares solve): trims on the floor, roof and side
    panels (kg/m²) and thirteen groups of equal lumped masses: the seats by side and by end
    (0.19 t front left, 0.71 t rear left, 0.73 t front right, 0.18 t rear right), the front
    (0.45 t) and rear (0.44 t) ends of the floor and ladder frame, each left and right, the
    ladder frame between them (0.20 t), the roof at the front (0.44 t, heating and air
    conditioning) and rear (0.49 t), and the side walls at the hoops at seat height (0.03 t
    left, at its lower bound, and 0.1 t right). The solve is exact in the total mass, the three
    first moments (CG at the origin), Σm x², Σm y², Σm z² and the three products of Table 2:
    inertia tensor at the CG Ixx 12 253, Iyy 119 154, Izz 117 990 kg m² as Table 2 but for the
    sections' rotary inertia, which the solve leaves out, and off-diagonal entries 1 781 (xy),
    -2 (xz) and 66 (yz), the negatives of Table 2's products. The groups by side and end are
    what Σm xy needs, and it costs masses far from their nominal values (a seat weighs about
    four times as much in the heavier seat groups as in the lighter ones, the front end's left
    group a tenth of its nominal mass): the right side's door openings give the steel a product
    of the other sign. The panels'
    local modes bring the count below 60 Hz within 10 % of the paper's 270; their kinetic
    energy lies mostly in the skin, where a mode of the body structure's lies mostly in the
    frame (``basis.frame_energy``, ``select(criterion="global")``).

    With ``panels=False`` the chassis is a smaller beam model (faster to extract and to solve
    directly, far fewer modes below 60 Hz, Table 2's inertias 7-19 % off), with its own cache
    file (``city_bus-<hash>.npz``):

    - a ladder frame as above;
    - a floor at z = -0.75 m: six stringers (y = ±0.25, ±0.75, ±1.25 m)
      and cross-members every 0.25 m (40 × 60 × 3 mm);
    - 25 body ring frames every 0.5 m (floor cross-member, pillars 50 × 80 × 3 mm up to the
      cant rails at z = 1.5 m, a roof bow cambered to z = 1.7 m), waist rails (z = 0.1 m) and
      window rails (z = 1.15 m) along both sides, five roof stringers, Warren skirt diagonals
      between the floor edge and the waist rail except in the six right-side door bays;
    - 50 mm elements everywhere (the diagonals' subdivision makes the count exactly 10 691 nodes,
      64 146 DOF); 11 332 beams + 549 lumped masses + 4 springs = 11 885 elements.

    Masses of the beam bus (8008 kg, CG at the origin to round-off): 3.41 t of steel, glazing
    10 kg/m on the waist and window rails (0.48 t), 1.5 t of equipment lumped on 549
    ladder-frame nodes with a linear gradient in x and y, and floor (5.6 kg/m, 1.1 t) and roof
    (12.4 kg/m, 1.5 t) trims solved for so that the total mass and the three first moments are
    exact. Inertia tensor at the CG (kg m²; Table 2 in brackets): Ixx 14 542 (12 253),
    Iyy 110 584 (119 154), Izz 106 439 (117 990), off-diagonal entries 264 (xy), 50 (xz),
    70 (yz) (the negatives of Table 2's products: 1781, -2, 66).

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
    displacement (component 3) of the floor node under the driver's seat (front left), at
    (-5.25, -0.75, -0.75) m on the beam bus and the nearest floor node, (-5.3, -0.75, -0.75) m, on
    the panel bus. Default sweep: 1-60 Hz, 591 points.

    The modes come from shift-invert Lanczos on the 64 146 DOF, the number below
    ``max_frequency`` counted first from the inertia of K - ω²M; the first call takes a while,
    later ones load the cached basis. The suspension modes (roll, pitch and bounce, the last two coupled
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
    panels : bool, default True
        The shell-panel chassis described above; ``False``: the beam chassis.

    Returns
    -------
    Example
        ``details``: ``build_time``, ``modal_time`` (0 when loaded), ``load_time`` (s),
        ``cached`` (bool), ``cache_file`` (str or None), ``n_modes`` (eigenvectors),
        ``n_residual`` (residual vectors), ``bounce`` and
        ``pitch`` (mode index, Hz), ``driver_node``, ``mount_nodes``, ``suspension_nodes``,
        ``trims`` (the non-structural masses: kg/m by member kind on the beam bus; kg/m² by
        panel group, and kg/m on the window rails, on the panel bus).

    Examples
    --------
    The first call extracts the modes (the long part), later ones load them from the cache:

    >>> import ptcoupling as ptc
    >>> bus = ptc.examples.city_bus()                           # doctest: +SKIP
    >>> bus.frame.n_dofs, bus.basis.n_residual                  # doctest: +SKIP
    (64146, 14)
    >>> response = bus.frequency_response(method="second_order")  # doctest: +SKIP
    >>> response.acceleration.shape                             # doctest: +SKIP
    (591, 1)
    """
    max_frequency = real_scalar(max_frequency, "max_frequency", positive=True, unit="Hz")
    if not isinstance(cache, (bool, np.bool_)):
        raise InputError(f"cache: expected True or False, got {cache!r}")
    if not isinstance(residual_vectors, (bool, np.bool_)):
        raise InputError(f"residual_vectors: expected True or False, got {residual_vectors!r}")
    if not isinstance(panels, (bool, np.bool_)):
        raise InputError(f"panels: expected True or False, got {panels!r}")
    panels = bool(panels)
    show = enabled(progress)
    with Progress("city bus", enabled=show) as bar:
        start = time.perf_counter()
        frame, info = _build_panel_frame() if panels else _build_frame()
        build_time = time.perf_counter() - start
        bar.stage(f"frame built: {frame!r} in {build_time:.2f} s")
        residual_dofs = _residual_dofs(info) if residual_vectors else None
        stem = "city_bus_panels" if panels else "city_bus"
        path = (cache_folder() / f"{stem}-{_model_hash(frame, max_frequency, residual_dofs, panels)}.npz"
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
        description=(f"City bus (paper section 5): {'panel' if panels else 'beam'} chassis {frame.n_nodes} nodes / {frame.n_dofs} DOF / "
                     f"{frame.n_elements} elements, 8008 kg; {basis.n_modes - basis.n_residual} modes up to "
                     f"{max_frequency:g} Hz{f' + {basis.n_residual} residual vectors' if basis.n_residual else ''} "
                     f"(bounce {modes['bounce'][1]:.2f} Hz, pitch {modes['pitch'][1]:.2f} Hz); powertrain 1147 kg "
                     f"on 3 mounts; 220 N m torque about x; output: floor under the driver's seat, vertical."),
        details=details)
