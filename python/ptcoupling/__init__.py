"""ptcoupling: powertrain-chassis dynamic coupling by the coupling-matrix method.

A rigid powertrain on elastic mounts and a flexible chassis known through its modal basis,
solved exactly (eq. 25 of the paper) or through the coupling matrix D: its spectral radius,
the Neumann series, the second-order and diagonal approximations. SI units throughout;
frequencies in Hz.
"""

from importlib.metadata import PackageNotFoundError, version

from .errors import DivergenceError, InputError, InternalError, PtcouplingError, SingularSystemError
from .basis import ModalBasis
from .design import DesignSpace, Sensitivity
from .engine import CylinderPressure, Engine, OrderLoads, RunUp
from .field import field_response, recover_field
from .model import ConvergenceWarning, CoupledModel
from .mount import Mount
from .powertrain import Powertrain
from .response import CouplingMatrix, Response
from .table import Table
from . import accuracy, mounting, objectives
from .optimization import DesignResult, optimize

__all__ = [
    "ConvergenceWarning",
    "CoupledModel",
    "CylinderPressure",
    "DesignResult",
    "DesignSpace",
    "CouplingMatrix",
    "DivergenceError",
    "Engine",
    "InputError",
    "InternalError",
    "ModalBasis",
    "Mount",
    "OrderLoads",
    "Powertrain",
    "PtcouplingError",
    "Response",
    "RunUp",
    "Sensitivity",
    "SingularSystemError",
    "Table",
    "accuracy",
    "field_response",
    "mounting",
    "objectives",
    "optimize",
    "recover_field",
]
try:
    # One place for the version: Cargo.toml, which maturin writes into the package metadata.
    __version__ = version("ptcoupling")
except PackageNotFoundError:  # imported from a source tree that was never installed
    __version__ = "0+unknown"

# Submodules that pull in scipy or xarray load on first use: ``ptc.fe``, ``ptc.examples``, ``ptc.sweep``.
_LAZY = ("fe", "examples", "sweep")


def __getattr__(name: str):
    if name in _LAZY:
        import importlib
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'ptcoupling' has no attribute {name!r}")
