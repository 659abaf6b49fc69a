"""The paper's validation case: a rigid body on four mounts on a small steel beam frame.

The paper validates the method on "an undeformable solid on a structure composed of beams"
without giving its data; this is a documented stand-in, small enough for a full dense modal
basis (228 DOF) and a direct physical solution in milliseconds.
"""

from __future__ import annotations

import time
from typing import Optional

import numpy as np

from ..errors import InputError
from .._validate import integer, real_scalar
from ..fe import BeamSection, Frame, Material
from ..mount import Mount
from ..powertrain import Powertrain
from ._example import Example

#: Frame length along x and rail spacing along y (m).
LENGTH = 3.0
WIDTH = 0.8
#: Elements along each rail and along each cross-member.
RAIL_ELEMENTS = 12
CROSS_ELEMENTS = 4
#: Cross-members at these rail stations (x = 0, 1, 2, 3 m).
CROSS_STATIONS = (0, 4, 8, 12)
#: Corner supports: translational springs to ground (N/m) along x, y, z.
SUPPORT_STIFFNESS = (2e5, 2e5, 1e5)
#: Rayleigh damping C = α M + β K of the frame (1/s, s).
RAYLEIGH_ALPHA = 0.5
RAYLEIGH_BETA = 2e-5
#: The default sweep (Hz) and the default truncation: modes up to 3× its top.
SWEEP = (1.0, 100.0, 991)
DEFAULT_MAX_FREQUENCY = 300.0

LEFT_RAIL_FIRST = 1        # node ids 1..13 along y = -WIDTH/2
RIGHT_RAIL_FIRST = 101     # node ids 101..113 along y = +WIDTH/2
CROSS_FIRST = 201          # cross-member c has interior nodes 201 + 10 c ...


def _frame() -> Frame:
    frame = Frame()
    x = np.linspace(0.0, LENGTH, RAIL_ELEMENTS + 1)
    n = x.size
    left = np.arange(LEFT_RAIL_FIRST, LEFT_RAIL_FIRST + n)
    right = np.arange(RIGHT_RAIL_FIRST, RIGHT_RAIL_FIRST + n)
    frame.add_nodes(left, np.column_stack([x, np.full(n, -WIDTH / 2), np.zeros(n)]))
    frame.add_nodes(right, np.column_stack([x, np.full(n, WIDTH / 2), np.zeros(n)]))
    steel = Material(210e9, 0.3, 7850.0)
    rail = BeamSection.rectangular_tube(0.05, 0.10, 0.004)     # 100 mm deep in z
    cross = BeamSection.rectangular_tube(0.04, 0.06, 0.003)
    frame.add_beams(np.vstack([np.column_stack([left[:-1], left[1:]]),
                               np.column_stack([right[:-1], right[1:]])]), rail, steel)
    y_inner = np.linspace(-WIDTH / 2, WIDTH / 2, CROSS_ELEMENTS + 1)[1:-1]
    pairs = []
    for c, station in enumerate(CROSS_STATIONS):
        inner = np.arange(CROSS_FIRST + 10 * c, CROSS_FIRST + 10 * c + y_inner.size)
        frame.add_nodes(inner, np.column_stack([np.full(inner.size, x[station]), y_inner, np.zeros(inner.size)]))
        chain = np.concatenate([[left[station]], inner, [right[station]]])
        pairs.append(np.column_stack([chain[:-1], chain[1:]]))
    frame.add_beams(np.vstack(pairs), cross, steel)
    for corner in (left[0], left[-1], right[0], right[-1]):
        frame.add_spring(int(corner), SUPPORT_STIFFNESS)
    frame.rayleigh_damping(RAYLEIGH_ALPHA, RAYLEIGH_BETA)
    return frame


def beam_validation(max_frequency: Optional[float] = DEFAULT_MAX_FREQUENCY, count: Optional[int] = None,
                    residual_vectors: bool = False) -> Example:
    """A 150 kg rigid body on four mounts on a 3 m × 0.8 m steel ladder frame on corner springs.

    The frame: two rails (rectangular steel tubes 50 × 100 × 4 mm, 12 elements of 250 mm each)
    along x from 0 to 3 m at y = ±0.4 m, z = 0, joined by four cross-members (40 × 60 × 3 mm,
    4 elements each) at x = 0, 1, 2, 3 m; 38 nodes, 228 DOF, 68 kg. The mesh is coarse on
    purpose: its highest mode (23 kHz) over its lowest (11.5 Hz) bounds the accuracy of the full
    dense basis (eigenvalue errors ~ eps λ_max), here ~2e-9 relative on the response. Each corner rests on
    translational springs to ground (2e5, 2e5, 1e5 N/m along x, y, z); Rayleigh damping
    ``C = 0.5 M + 2e-5 K`` (ζ = 0.5 % at 10 Hz, 0.7 % at 100 Hz; diagonal modal damping).

    The rigid body: 150 kg, CG (1.5, 0.05, 0.25) m, inertia
    ``[[6, 0.3, 0], [0.3, 8, 0.2], [0, 0.2, 9]]`` kg m², on four mounts at the rail nodes at
    x = 1 and 2 m (y = ±0.4 m, z = 0), each with k = (1.5e5, 1.5e5, 3e5) N/m and
    c = (60, 60, 120) N s/m along x, y, z. Load at the CG: 100 N vertical force and a 20 N m
    roll torque, ``(0, 0, 100, 20, 0, 0)``. Output: vertical displacement (component 3) of
    node 232, the middle of the end cross-member at x = 3 m.

    Over the default sweep (1-100 Hz, 991 points) the coupling is weak (ρ(D) < 1, the Neumann
    series converges) below about 5 Hz and above about 39 Hz, strong (ρ > 1, it diverges) in
    between, where the frame's first modes (11-66 Hz) meet the body's suspension modes.

    Parameters
    ----------
    max_frequency : float or None, default 300
        Keep the chassis modes up to this frequency (Hz): 3× the top of the sweep by default
        (19 modes). ``None`` (with ``count=None``) keeps the full basis, all 228 modes.
    count : int, optional
        Keep at most this many modes (lowest first), alone or with ``max_frequency``.
    residual_vectors : bool, default False
        Add residual vectors (:func:`ptcoupling.fe.modes`) for loads at the four mount nodes'
        translations and the output.

    Returns
    -------
    Example
        ``details`` holds ``build_time`` and ``modal_time`` (s) and ``n_modes``.

    Examples
    --------
    >>> import ptcoupling as ptc
    >>> case = ptc.examples.beam_validation()
    >>> case.frame.n_dofs, case.basis.n_modes
    (228, 19)
    >>> full = ptc.examples.beam_validation(max_frequency=None)
    >>> full.basis.n_modes
    228
    >>> rho = case.model().spectral_radius([2.0, 20.0, 80.0])
    >>> [bool(r < 1) for r in rho]
    [True, False, True]
    """
    if max_frequency is not None:
        max_frequency = real_scalar(max_frequency, "max_frequency", positive=True, unit="Hz")
    if count is not None:
        count = integer(count, "count")
        if count < 1:
            raise InputError(f"count: expected at least 1 mode, got {count}")
    if not isinstance(residual_vectors, (bool, np.bool_)):
        raise InputError(f"residual_vectors: expected True or False, got {residual_vectors!r}")
    start = time.perf_counter()
    frame = _frame()
    built = time.perf_counter()
    if max_frequency is None and count is None:
        count = frame.n_dofs
    station_1, station_2 = CROSS_STATIONS[1], CROSS_STATIONS[2]
    attach = [(LEFT_RAIL_FIRST + station_1, -1), (RIGHT_RAIL_FIRST + station_1, 1),
              (LEFT_RAIL_FIRST + station_2, -1), (RIGHT_RAIL_FIRST + station_2, 1)]
    output = (CROSS_FIRST + 10 * 3 + (CROSS_ELEMENTS - 1) // 2, 3)
    residual_dofs = [(n, c) for n, _ in attach for c in (1, 2, 3)] + [output] if residual_vectors else None
    basis = frame.modes(count=count, max_frequency=max_frequency, dense=True, progress=False,
                        residual_dofs=residual_dofs)
    done = time.perf_counter()
    powertrain = Powertrain(150.0, [1.5, 0.05, 0.25], [[6.0, 0.3, 0.0], [0.3, 8.0, 0.2], [0.0, 0.2, 9.0]])
    step = LENGTH / RAIL_ELEMENTS
    mounts = []
    for i, (node, side) in enumerate(attach):
        station = station_1 if i < 2 else station_2
        mounts.append(Mount([station * step, side * WIDTH / 2, 0.0], stiffness=[1.5e5, 1.5e5, 3e5],
                            damping=[60.0, 60.0, 120.0], node=node, name=f"mount {i + 1}"))
    return Example(
        frame=frame, basis=basis, powertrain=powertrain, mounts=mounts,
        powertrain_load=np.array([0, 0, 100.0, 20.0, 0, 0], dtype=complex),
        outputs=[output],
        frequencies=np.linspace(*SWEEP[:2], SWEEP[2]),
        description=("Validation case: a 150 kg rigid body on 4 mounts on a 3 m x 0.8 m steel ladder frame "
                     f"(228 DOF) on corner springs; {basis.n_modes - basis.n_residual} modes up to "
                     f"{basis.frequencies[~basis.residual].max():.4g} Hz"
                     f"{f' + {basis.n_residual} residual vectors' if basis.n_residual else ''}; "
                     "load 100 N vertical + 20 N m roll at the CG; output node 232 vertical."),
        details={"build_time": built - start, "modal_time": done - built, "n_modes": basis.n_modes})
