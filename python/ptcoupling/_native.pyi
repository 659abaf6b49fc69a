"""Type stubs of the compiled core (``rust/python/mod.rs``); use the public API instead."""

from typing import Optional, Tuple, final

import numpy as np
import numpy.typing as npt
from typing_extensions import Self

__all__ = [
    "CONDITION_LIMIT",
    "CoupledCore",
    "FIXED_POINT_MAX_ITERATIONS",
    "FIXED_POINT_TOLERANCE",
    "FREE_POLE_RATIO",
    "NEUMANN_MAX_TERMS",
    "NEUMANN_TOLERANCE",
    "RIGID_MOUNT_RATIO",
    "UNRESTRAINED_RATIO",
    "mount_kinematics",
    "mount_stiffness",
    "simd_level",
]

_F64 = npt.NDArray[np.float64]
_I64 = npt.NDArray[np.int64]
_C128 = npt.NDArray[np.complex128]

@final
class CoupledCore:
    """The frequency-independent part of a model (rows of Φ at the mounts, β, M^p, mounts)."""

    def __new__(cls, shapes: _F64, attach_rows: _I64, omega_modes: _F64, damping: _F64,
                mass_matrix: _F64, offsets: _F64, axes: _F64, route: str = "auto") -> Self: ...
    # (name, reason): "elimination", "complex_modes" or "dense"; computes the complex modes if needed.
    def route(self) -> Tuple[str, str]: ...
    # powertrain_load: (F, 6, L) for L load cases; the results are flat, row-major
    # (F, 6, L), (F, n, L), (F, k, L), (F, 3 Nm, L); modal=False (exact only) leaves the modal array empty.
    def frequency_response(
        self, shapes: _F64, output_rows: _I64, load_rows: _I64, frequencies: _F64, stiffness: _F64,
        mount_damping: _F64, loss_factor: _F64, powertrain_load: _C128, chassis_load: _C128, method: str,
        order: Optional[int], tolerance: float, max_terms: int, modal: bool = True,
    ) -> Tuple[_C128, _C128, _C128, _C128, npt.NDArray[np.bool_], npt.NDArray[np.uint32]]: ...
    def spectral_radius(self, frequencies: _F64, stiffness: _F64, mount_damping: _F64, loss_factor: _F64) -> _F64: ...
    def coupling_matrix(self, frequency: float, stiffness: _F64, mount_damping: _F64,
                        loss_factor: _F64) -> Tuple[_C128, _C128, _C128, _C128, float]: ...
    def with_mounts(self, offsets: _F64, axes: _F64) -> "CoupledCore": ...
    # D designs: properties (D R, Nm, 3), (D R, Nm, 3), (D R, Nm), R = 1 or F; geometry (D Nm, 3)
    # and (D Nm, 3, 3) or empty; flat row-major (D, F, 6), (D, F, k), (D, F, 3 Nm), empty unless kept.
    def design_responses(
        self, shapes: _F64, output_rows: _I64, load_rows: _I64, frequencies: _F64, designs: int,
        stiffness: _F64, mount_damping: _F64, loss_factor: _F64, offsets: _F64, axes: _F64,
        powertrain_load: _C128, chassis_load: _C128, method: str, order: Optional[int], tolerance: float,
        max_terms: int, keep_powertrain: bool, keep_outputs: bool, keep_mount_forces: bool,
    ) -> Tuple[_C128, _C128, _C128]: ...
    # Derivatives with respect to P design variables, flat row-major (F, 6, P), (F, k, P), (F, 3 Nm, P).
    def sensitivity(
        self, shapes: _F64, output_rows: _I64, load_rows: _I64, frequencies: _F64, stiffness: _F64,
        mount_damping: _F64, loss_factor: _F64, powertrain_load: _C128, chassis_load: _C128,
        d_stiffness: _F64, d_damping: _F64, d_loss_factor: _F64, d_offsets: _F64, spins: _F64,
    ) -> Tuple[_C128, _C128, _C128]: ...
    # The gradient (P,) of a real objective with dJ = Re sum_f g^T dX from the forward and adjoint
    # solutions at the mounts (CG motion (F, 6), interface displacements (F, 3 Nm)).
    def gradient(
        self, frequencies: _F64, stiffness: _F64, mount_damping: _F64, loss_factor: _F64, d_stiffness: _F64,
        d_damping: _F64, d_loss_factor: _F64, d_offsets: _F64, spins: _F64, forward_powertrain: _C128,
        forward_interface: _C128, adjoint_powertrain: _C128, adjoint_interface: _C128, force_weights: _C128,
    ) -> _F64: ...
    # rho(D) (F,) and its exact derivatives with respect to P design variables, flat row-major (F, P);
    # NaN at the frequencies where rho is not differentiable.
    def spectral_radius_sensitivity(
        self, frequencies: _F64, stiffness: _F64, mount_damping: _F64, loss_factor: _F64, d_stiffness: _F64,
        d_damping: _F64, d_loss_factor: _F64, d_offsets: _F64, spins: _F64,
    ) -> Tuple[_F64, _F64]: ...

NEUMANN_TOLERANCE: float
CONDITION_LIMIT: float
RIGID_MOUNT_RATIO: float
NEUMANN_MAX_TERMS: int
UNRESTRAINED_RATIO: float
FIXED_POINT_TOLERANCE: float
FIXED_POINT_MAX_ITERATIONS: int
FREE_POLE_RATIO: float

def simd_level() -> str: ...
def mount_kinematics(offsets: _F64) -> _F64: ...
def mount_stiffness(stiffness: _F64, damping: _F64, loss_factor: _F64, axes: _F64, frequencies: _F64) -> _C128: ...
