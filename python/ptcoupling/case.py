"""Case files: a whole study in one TOML file (SI units), read and checked field by field.

A case names the chassis modal basis (an OP2, UFF, ``.npz``/``.h5`` file, or a built-in
example), the powertrain, the mounts, the loads, the frequency grid, the outputs, an optional
mode selection and the methods to run. :func:`read_case` checks every field and raises
:class:`CaseError` with the field's path (``mounts[2].stiffness``), the expected type and the
unit; :mod:`ptcoupling.study` runs it. A complete example::

    title = "Engine on a ladder frame"

    [chassis]
    source = "chassis.op2"         # .op2 .uff/.unv .npz .h5, or "example:city_bus"
    scale = "in-lbf-s"             # OP2 only: unit system of the file (default: SI)
    damping = 0.02                 # modal damping ratio of the modes the file leaves undamped

    [chassis.select]               # optional condensation (ModalBasis.select)
    band = [0.0, 200.0]            # Hz
    count = 60                     # modes of highest participation at mounts + outputs

    [powertrain]
    mass = 150.0                   # kg
    cg = [0.0, 0.0, 0.3]           # m
    inertia = [[10, 0, 0], [0, 12, 0], [0, 0, 8]]   # kg m², at the CG

    [[mounts]]
    name = "front left"
    position = [0.4, -0.3, 0.1]    # m
    node = 1201                    # chassis node the mount holds
    stiffness = [2e5, 2e5, 4e5]    # N/m along u, v, w (or one number, or a table below)
    damping = 300.0                # N s/m
    loss_factor = 0.1
    # axes = [[1,0,0],[0,1,0],[0,0,1]]   # columns u, v, w in global axes
    # stiffness = { frequencies = [0, 100], values = [[2e5, 2e5, 4e5], [3e5, 3e5, 6e5]] }

    [loads]
    powertrain = [0, 0, 0, 220, 0, 0]   # Fx Fy Fz (N) Mx My Mz (N m) at the CG
    # powertrain = { real = [...], imag = [...] }
    # [[loads.chassis]]  node = 3, component = 3, value = 100.0

    [frequencies]                  # Hz: start/stop/count (spacing "linear" or "log"), or values
    start = 1.0
    stop = 200.0
    count = 400

    [[outputs]]
    name = "seat z"
    node = 4401
    component = 3                  # 1-3 translations (m), 4-6 rotations (rad)

    [analysis]
    methods = ["exact", "second_order", "diagonal"]   # also "neumann"
    quantity = "acceleration"      # of the outputs in tables and plots
    direct_check = 0               # frequencies checked against the full FE solution (examples)

    [mounting]                     # optional: the mount-system analysis (ptcoupling.mounting)
    crank_axis = [0.0, 1.0, 0.0]   # direction of the crankshaft, global
    idle_rpm = 750.0               # with cylinders: the idle firing frequency and its isolation limit
    cylinders = 4
    strokes = 4
    gravity = [0.0, 0.0, -9.81]    # m/s²
    static_torque = 150.0          # N m about crank_axis, carried by the mounts
    deflection_limit = 0.008       # m, along each mount's local axes
    frame = "global"               # of the energy distribution: "global", "principal" or "tra"

    [engine]                       # optional (a built-in example may carry one): the order excitation
    cylinders = 4                  # in line along crank_axis from first_throw, pitch apart
    first_throw = [-0.2, 0.0, 0.1] # m, global: cylinder 1's crank throw
    pitch = 0.09                   # m between throws
    crank_axis = [0.0, 1.0, 0.0]
    cylinder_axis = [0.0, 0.0, 1.0]   # from the crank towards the heads
    # cylinder_positions = [[...], ...] and cylinder_axes = [[...], ...] for other layouts
    bore = 0.082                   # m
    stroke = 0.09                  # m
    conrod = 0.145                 # m
    reciprocating_mass = 0.55      # kg per cylinder
    firing_order = [1, 3, 4, 2]
    strokes = 4
    [engine.pressure]              # the cylinder pressure: a synthetic curve ...
    imep = 1.2e6                   # Pa
    compression_ratio = 16.0
    # ... or file = "pressure.csv" (columns: crank angle in deg from firing TDC, absolute Pa)

    [run_up]                       # optional: the order response over engine speeds
    rpm = { start = 800.0, stop = 4500.0, count = 186 }
    orders = { start = 0.5, stop = 8.0, step = 0.5 }   # or a list
    method = "exact"
"""

from __future__ import annotations

import difflib
import functools
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from ._files import file_problem
from .errors import InputError
from .mount import Mount
from .powertrain import Powertrain
from .table import Table

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

METHODS = ("exact", "neumann", "second_order", "diagonal")
QUANTITIES = ("displacement", "velocity", "acceleration")
EXAMPLES = ("city_bus", "beam_validation")
BASIS_SUFFIXES = (".op2", ".uff", ".unv", ".npz", ".h5", ".hdf5")
MAX_FREQUENCIES = 10_000_000   # a typo guard: 10 M frequencies already need GBs per output array


class CaseError(InputError):
    """A case-file field is missing or wrong; the message starts with the field's path."""


@dataclass
class Selection:
    """``[chassis.select]``: the arguments of :meth:`ptcoupling.ModalBasis.select` (dofs default to the
    mount nodes' translations and the outputs)."""

    band: Optional[Tuple[float, float]] = None
    count: Optional[int] = None
    threshold: Optional[float] = None
    weighting: str = "flexibility"
    criterion: str = "participation"


@dataclass
class MountingSettings:
    """``[mounting]``: the mount-system analysis of :mod:`ptcoupling.mounting` (SI units)."""

    crank_axis: Optional[np.ndarray] = None
    idle_rpm: Optional[float] = None
    cylinders: Optional[int] = None
    strokes: int = 4
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))
    static_torque: Optional[float] = None
    deflection_limit: Optional[float] = None
    frame: str = "global"


@dataclass
class RunUpSettings:
    """``[run_up]``: the engine speeds (rpm), the orders and the method of the run-up."""

    rpm: np.ndarray
    orders: np.ndarray
    method: str = "exact"


@dataclass
class DesignVariable:
    """``[[design.variables]]``: one variable of :meth:`ptcoupling.DesignSpace.add`; ``mounts``
    are indices (0 = the first mount) or mount names, resolved when the study runs."""

    kind: str
    mounts: List[Union[int, str]]
    axis: Optional[str]
    bounds: Tuple[float, float]
    scale: str = "linear"
    start: Optional[float] = None
    name: Optional[str] = None


@dataclass
class DesignSettings:
    """``[design]``, ``[objective]`` and ``[[constraints]]``: a mount optimisation
    (:func:`ptcoupling.optimize`). The objective and each constraint are tables of the fields
    their kind takes (checked when read; the outputs and mounts they name when the study runs)."""

    variables: List[DesignVariable]
    objective: Dict[str, Any]
    constraints: List[Dict[str, Any]]
    method: str = "SLSQP"
    max_iterations: int = 100
    seed: Optional[int] = None


@dataclass
class SweepSettings:
    """``[sweep]``: a tolerance study of the ``[[design.variables]]`` about the case's own mounts
    (:mod:`ptcoupling.sweep`): ``samples`` designs from ``generator``, each swept for the
    ``[objective]`` (the metric) and the objective's output over its band (the envelope)."""

    generator: str = "monte_carlo"
    samples: int = 2000
    seed: int = 0
    distribution: str = "normal"
    tolerance: Any = 15.0              # percent of each variable's nominal value: one, or one per variable
    limit: Optional[float] = None      # in the objective's unit: the share of designs within it
    chunk: Optional[int] = None
    levels: Optional[int] = None       # generator = "grid": values per variable
    #: ``[[sweep.metrics]]``: more metrics than the objective, as objective tables.
    metrics: List[Dict[str, Any]] = field(default_factory=list)


@dataclass
class Case:
    """A checked case file. Fields left out of an example case are taken from the example
    when the study runs (``None`` here)."""

    title: str
    source: str                       # "example:<name>" or a file path (resolved)
    path: Optional[Path] = None       # the case file, when read from one
    subcase: Optional[int] = None
    scale: Any = None
    damping: Optional[float] = None
    max_frequency: Optional[float] = None      # example sources: modes up to this (Hz)
    residual_vectors: Optional[bool] = None    # example sources: add residual vectors (None: the example's default)
    panels: Optional[bool] = None              # example:city_bus: None the default (panels), False the beam bus
    selection: Optional[Selection] = None
    powertrain: Optional[Powertrain] = None
    mounts: Optional[List[Mount]] = None
    powertrain_load: Optional[np.ndarray] = None
    chassis_load: Dict[Tuple[int, int], complex] = field(default_factory=dict)
    frequencies: Optional[np.ndarray] = None
    outputs: Optional[List[Tuple[int, int]]] = None
    output_names: Optional[List[str]] = None
    methods: Tuple[str, ...] = ("exact", "second_order", "diagonal")
    quantity: str = "acceleration"
    spectral_radius: bool = True
    direct_check: int = 0
    mounting: Optional[MountingSettings] = None
    engine: Optional[Any] = None               # a ptcoupling.Engine, from [engine]
    run_up: Optional[RunUpSettings] = None
    design: Optional[DesignSettings] = None
    sweep: Optional[SweepSettings] = None
    settings: Dict[str, Any] = field(default_factory=dict)
    #: The TOML data as read (the optimised case file is written from it).
    raw: Dict[str, Any] = field(default_factory=dict)

    @property
    def example(self) -> Optional[str]:
        """The built-in example's name, or None for a file source."""
        return self.source[len("example:"):] if self.source.startswith("example:") else None


def _type_name(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


class _Fields:
    """One TOML table being read: typed getters that name the field, and a check for unknown keys."""

    def __init__(self, data: Any, path: str) -> None:
        if not isinstance(data, dict):
            raise CaseError(f"{path}: expected a table, got {_type_name(data)}")
        self.data, self.path, self.used = data, path, set()

    def name(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, required: bool = False) -> Any:
        self.used.add(key)
        if key not in self.data:
            if required:
                raise CaseError(f"{self.name(key)}: missing (required)")
            return None
        return self.data[key]

    def number(self, key: str, unit: str, required: bool = False, default: Optional[float] = None,
               minimum: Optional[float] = None, positive: bool = False) -> Optional[float]:
        value = self.raw(key, required)
        if value is None:
            return default
        return _number(value, self.name(key), unit, minimum=minimum, positive=positive)

    def integer(self, key: str, required: bool = False, default: Optional[int] = None,
                minimum: Optional[int] = None) -> Optional[int]:
        value = self.raw(key, required)
        if value is None:
            return default
        if isinstance(value, bool) or not isinstance(value, int):
            raise CaseError(f"{self.name(key)}: expected an integer, got {_type_name(value)}")
        if minimum is not None and value < minimum:
            raise CaseError(f"{self.name(key)}: expected an integer >= {minimum}, got {value}")
        return value

    def string(self, key: str, required: bool = False, default: Optional[str] = None,
               choices: Optional[Sequence[str]] = None) -> Optional[str]:
        value = self.raw(key, required)
        if value is None:
            return default
        if not isinstance(value, str):
            raise CaseError(f"{self.name(key)}: expected a string, got {_type_name(value)}")
        if choices is not None and value not in choices:
            raise CaseError(f"{self.name(key)}: expected one of {', '.join(map(repr, choices))}, got {value!r}")
        return value

    def boolean(self, key: str, default: Optional[bool]) -> Optional[bool]:
        value = self.raw(key)
        if value is None:
            return default
        if not isinstance(value, bool):
            raise CaseError(f"{self.name(key)}: expected true or false, got {_type_name(value)}")
        return value

    def vector(self, key: str, length: int, unit: str, required: bool = False,
               minimum: Optional[float] = None) -> Optional[np.ndarray]:
        value = self.raw(key, required)
        if value is None:
            return None
        return _vector(value, self.name(key), length, unit, minimum)

    def table(self, key: str, required: bool = False) -> Optional["_Fields"]:
        value = self.raw(key, required)
        return None if value is None else _Fields(value, self.name(key))

    def tables(self, key: str, required: bool = False) -> Optional[List["_Fields"]]:
        value = self.raw(key, required)
        if value is None:
            return None
        if not isinstance(value, list) or not value:
            raise CaseError(f"{self.name(key)}: expected one or more [[{self.name(key)}]] tables, "
                            f"got {_type_name(value)}")
        return [_Fields(item, f"{self.name(key)}[{i}]") for i, item in enumerate(value)]

    def finish(self) -> None:
        """Unknown keys are errors (a misspelt field would otherwise be silently ignored)."""
        for key in self.data:
            if key not in self.used:
                near = difflib.get_close_matches(key, sorted(self.used), n=1)
                hint = f"; did you mean {near[0]!r}?" if near else f"; known fields: {', '.join(sorted(self.used))}"
                raise CaseError(f"{self.name(key)}: unknown field{hint}")


def _number(value: Any, name: str, unit: str, minimum: Optional[float] = None, positive: bool = False) -> float:
    text = f" in {unit}" if unit else ""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CaseError(f"{name}: expected a number{text}, got {_type_name(value)}")
    x = float(value)
    if not math.isfinite(x):
        raise CaseError(f"{name}: expected a finite number{text}, got {value!r}")
    if positive and x <= 0:
        raise CaseError(f"{name}: expected a number > 0{text}, got {value!r}")
    if minimum is not None and x < minimum:
        raise CaseError(f"{name}: expected a number >= {minimum:g}{text}, got {value!r}")
    return x


def _vector(value: Any, name: str, length: int, unit: str, minimum: Optional[float] = None) -> np.ndarray:
    text = f" in {unit}" if unit else ""
    if not isinstance(value, list) or len(value) != length:
        raise CaseError(f"{name}: expected a list of {length} numbers{text}, got {_type_name(value)}")
    return np.array([_number(v, f"{name}[{i}]", unit, minimum) for i, v in enumerate(value)])


def _matrix3(value: Any, name: str, unit: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != 3:
        raise CaseError(f"{name}: expected a 3x3 matrix (a list of 3 rows of 3 numbers) in {unit}, "
                        f"got {_type_name(value)}")
    return np.array([_vector(row, f"{name}[{i}]", 3, unit) for i, row in enumerate(value)])


def _wrap(name: str, build: Any) -> Any:
    """Run a constructor; its InputError becomes a CaseError on the case field ``name``."""
    try:
        return build()
    except CaseError:
        raise
    except InputError as err:
        raise CaseError(f"{name}: {err}") from None


def _table(value: Dict[str, Any], name: str, unit: str, per_axis: bool) -> Table:
    """``{frequencies = [...], values = [...]}``: a :class:`Table`. With ``per_axis`` each value
    is 3 numbers (u, v, w) or one number for all three; else one number."""
    t = _Fields(value, name)
    f = t.raw("frequencies", required=True)
    v = t.raw("values", required=True)
    t.finish()
    if not isinstance(f, list) or not f:
        raise CaseError(f"{name}.frequencies: expected a list of frequencies in Hz, got {_type_name(f)}")
    freqs = [_number(x, f"{name}.frequencies[{i}]", "Hz", minimum=0) for i, x in enumerate(f)]
    if not isinstance(v, list) or len(v) != len(freqs):
        raise CaseError(f"{name}.values: expected a list of {len(freqs)} entries (one per frequency)"
                        f"{' in ' + unit if unit else ''}, got {_type_name(v)}")
    if per_axis:
        rows: Any = np.array([(_vector(r, f"{name}.values[{i}]", 3, unit, 0) if isinstance(r, list)
                               else np.full(3, _number(r, f"{name}.values[{i}]", unit, 0)))
                              for i, r in enumerate(v)])
    else:
        rows = [_number(r, f"{name}.values[{i}]", unit, 0) for i, r in enumerate(v)]
    return _wrap(name, lambda: Table(freqs, rows))


def _axis_property(fields: _Fields, key: str, unit: str, default: Any) -> Any:
    """A mount property: a number, 3 numbers (u, v, w), or {frequencies, values} (a Table)."""
    value = fields.raw(key)
    name = fields.name(key)
    if value is None:
        return default
    if isinstance(value, dict):
        return _table(value, name, unit, per_axis=True)
    if isinstance(value, list):
        return _vector(value, name, 3, unit, 0)
    return _number(value, name, unit, minimum=0)


def _complex_vector(value: Any, name: str, length: int, unit: str) -> np.ndarray:
    """Real list, or {real = [...], imag = [...]} (TOML has no complex numbers)."""
    if isinstance(value, dict):
        t = _Fields(value, name)
        re = t.vector("real", length, unit, required=True)
        im = t.vector("imag", length, unit)
        t.finish()
        return re + 1j * (np.zeros(length) if im is None else im)
    return _vector(value, name, length, unit).astype(complex)


def _complex_number(value: Any, name: str, unit: str) -> complex:
    if isinstance(value, dict):
        t = _Fields(value, name)
        re = t.number("real", unit, required=True)
        im = t.number("imag", unit, default=0.0)
        t.finish()
        return complex(re, im)
    return complex(_number(value, name, unit))


def _frequencies(t: _Fields) -> np.ndarray:
    if t.has("values"):
        for other in ("start", "stop", "count", "step", "spacing"):
            if t.has(other):
                raise CaseError(f"{t.name(other)}: give either {t.name('values')} or start/stop/count, not both")
        v = t.raw("values")
        if not isinstance(v, list) or not v:
            raise CaseError(f"{t.name('values')}: expected a list of frequencies in Hz, got {_type_name(v)}")
        f = np.array([_number(x, f"{t.name('values')}[{i}]", "Hz", minimum=0) for i, x in enumerate(v)])
        bad = np.flatnonzero(np.diff(f) <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise CaseError(f"{t.name('values')}[{i}]: expected strictly increasing frequencies, got {f[i]:g} Hz "
                            f"after {f[i - 1]:g} Hz")
    else:
        start = t.number("start", "Hz", required=True, minimum=0)
        stop = t.number("stop", "Hz", required=True, minimum=0)
        if stop < start:
            raise CaseError(f"{t.name('stop')}: expected stop >= start ({start:g} Hz), got {stop:g} Hz")
        spacing = t.string("spacing", default="linear", choices=("linear", "log"))
        if t.has("step") and t.has("count"):
            raise CaseError(f"{t.name('step')}: give either step or count, not both")
        if t.has("step"):
            if spacing != "linear":
                raise CaseError(f"{t.name('step')}: only with spacing = 'linear'")
            step = t.number("step", "Hz", positive=True)
            count = int(math.floor((stop - start) / step + 1e-9)) + 1
            if count > MAX_FREQUENCIES:
                raise CaseError(f"{t.name('step')}: {step:g} Hz gives {count} frequencies, more than "
                                f"{MAX_FREQUENCIES}")
            f = start + step * np.arange(count)
        else:
            count = t.integer("count", required=True, minimum=1)
            if count > MAX_FREQUENCIES:
                raise CaseError(f"{t.name('count')}: expected at most {MAX_FREQUENCIES} frequencies, got {count}")
            if count > 1 and stop == start:
                raise CaseError(f"{t.name('stop')}: expected stop > start ({start:g} Hz) for {count} frequencies")
            if spacing == "log":
                if start <= 0:
                    raise CaseError(f"{t.name('start')}: expected a number > 0 in Hz with spacing = 'log', got {start:g}")
                f = np.geomspace(start, stop, count)
            else:
                f = np.linspace(start, stop, count)
    t.finish()
    return f


def _scale(value: Any, name: str) -> Any:
    """OP2 unit scaling: a preset name or {length = m per unit, mass | force | input_mass = ...},
    checked by the OP2 reader's own rules (numpy only; pyNastran is not imported)."""
    if value is None:
        return None
    if not isinstance(value, (str, dict)):
        raise CaseError(f"{name}: expected a preset name (string) or a table of factors, got {_type_name(value)}")
    from .io.op2 import check_scale
    try:
        check_scale(value)
    except InputError as err:
        raise CaseError(str(err).replace("scale", name, 1)) from None
    return value


def read_case(source: Union[str, Path], *, text: Optional[str] = None) -> Case:
    """Read and check a TOML case file.

    Parameters
    ----------
    source : str or Path
        The case file. Relative paths inside it resolve against its folder.
    text : str, optional
        The TOML text itself (``source`` then names it in messages and is the base folder).

    Returns
    -------
    Case

    Raises
    ------
    CaseError
        A field is missing, unknown or of the wrong type or value; the message starts with the
        field's path and says the expected type and unit. Also for invalid TOML (with its line).
    """
    path = Path(source)
    if text is None:
        problem = file_problem(path)
        if problem:
            raise CaseError(f"case file: {str(path)!r} {problem}")
        # utf-8-sig: a byte-order mark (as some Windows editors write) is not part of the TOML.
        try:
            text = path.read_text(encoding="utf-8-sig")
        except UnicodeDecodeError as err:
            raise CaseError(f"case file {str(path)!r}: not UTF-8 text (byte {err.object[err.start]:#04x} at offset "
                            f"{err.start}); TOML files are UTF-8: save it in that encoding") from None
        except OSError as err:
            raise CaseError(f"case file {str(path)!r}: cannot be read ({err.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise CaseError(f"case file {str(path)!r}: not valid TOML ({err})") from None
    except RecursionError:
        raise CaseError(f"case file {str(path)!r}: arrays or tables nested too deeply to read") from None
    base = path.resolve().parent if path.suffix else Path.cwd()
    root = _Fields(data, "")
    title = root.string("title", default=path.stem or "case")

    chassis = root.table("chassis", required=True)
    src = chassis.string("source", required=True)
    if src.startswith("example:"):
        name = src[len("example:"):]
        if name not in EXAMPLES:
            raise CaseError(f"chassis.source: unknown example {name!r}; built-in examples: "
                            f"{', '.join('example:' + e for e in EXAMPLES)}")
    else:
        file = Path(src).expanduser()
        file = file if file.is_absolute() else base / file
        if file.suffix.lower() not in BASIS_SUFFIXES:
            raise CaseError(f"chassis.source: expected a modal basis file ({', '.join(BASIS_SUFFIXES)}) or "
                            f"'example:<name>', got {src!r}")
        problem = file_problem(file)
        if problem:
            raise CaseError(f"chassis.source: file {str(file)!r} {problem}")
        src = str(file)
    case = Case(title=title, source=src, path=path if path.suffix else None)
    case.subcase = chassis.integer("subcase", minimum=1)
    case.scale = _scale(chassis.raw("scale"), chassis.name("scale"))
    if (case.subcase is not None or case.scale is not None) and not src.lower().endswith(".op2"):
        raise CaseError(f"chassis.{'subcase' if case.subcase is not None else 'scale'}: only for OP2 sources")
    case.damping = chassis.number("damping", "", minimum=0)
    case.max_frequency = chassis.number("max_frequency", "Hz", minimum=0)
    if case.max_frequency is not None and case.max_frequency <= 0:
        raise CaseError(f"chassis.max_frequency: expected a frequency > 0 Hz, got {case.max_frequency:g}")
    case.residual_vectors = chassis.boolean("residual_vectors", default=None)
    case.panels = chassis.boolean("panels", default=None)
    if case.panels is not None and src != "example:city_bus":
        raise CaseError("chassis.panels: only for source = \"example:city_bus\" (false: its beam-only variant)")
    if (case.max_frequency is not None or case.residual_vectors is not None) and not src.startswith("example:"):
        raise CaseError(f"chassis.{'max_frequency' if case.max_frequency is not None else 'residual_vectors'}: "
                        f"only for example sources (a basis file holds the modes it was made with; make residual "
                        f"vectors with ptcoupling.fe.modes(residual_dofs=...) or Nastran's RESVEC)")
    sel = chassis.table("select")
    if sel is not None:
        band = sel.vector("band", 2, "Hz", minimum=0)
        if band is not None and band[0] > band[1]:
            raise CaseError(f"chassis.select.band: expected [f_min, f_max] with f_min <= f_max, got {band.tolist()}")
        case.selection = Selection(
            band=None if band is None else (float(band[0]), float(band[1])),
            count=sel.integer("count", minimum=1),
            threshold=sel.number("threshold", "", minimum=0),
            weighting=sel.string("weighting", default="flexibility", choices=("flexibility", "amplitude")),
            criterion=sel.string("criterion", default="participation", choices=("participation", "global")))
        if case.selection.threshold is not None and case.selection.threshold > 1:
            raise CaseError(f"chassis.select.threshold: expected a participation in 0..1, got {case.selection.threshold:g}")
        sel.finish()
    chassis.finish()

    example = case.example
    need = example is None  # a file source has no defaults for the rest

    pt = root.table("powertrain", required=need)
    if pt is not None:
        mass = pt.number("mass", "kg", required=True, positive=True)
        cg = pt.vector("cg", 3, "m", required=True)
        inertia = _matrix3(pt.raw("inertia", required=True), pt.name("inertia"), "kg m²")
        pt.finish()
        case.powertrain = _wrap("powertrain", lambda: Powertrain(mass, cg, inertia))

    mounts = root.tables("mounts", required=need)
    if mounts is not None:
        case.mounts = []
        for m in mounts:
            position = m.vector("position", 3, "m", required=True)
            node = m.integer("node", required=True)
            stiffness = _axis_property(m, "stiffness", "N/m", None)
            if stiffness is None:
                raise CaseError(f"{m.name('stiffness')}: missing (required), in N/m")
            damping = _axis_property(m, "damping", "N s/m", (0.0, 0.0, 0.0))
            loss = m.raw("loss_factor")
            if isinstance(loss, dict):
                loss = _table(loss, m.name("loss_factor"), "", per_axis=False)
            elif loss is None:
                loss = 0.0
            else:
                loss = _number(loss, m.name("loss_factor"), "", minimum=0)
            axes = m.raw("axes")
            axes = None if axes is None else _matrix3(axes, m.name("axes"), "(unit vectors as columns)")
            name = m.string("name", default=f"mount {len(case.mounts) + 1}")
            m.finish()
            case.mounts.append(_wrap(m.path, functools.partial(Mount, position, stiffness, damping, loss, axes, node, name)))

    loads = root.table("loads", required=need)
    if loads is not None:
        value = loads.raw("powertrain")
        if value is not None:
            case.powertrain_load = _complex_vector(value, loads.name("powertrain"), 6, "N and N m")
        chassis_loads = loads.tables("chassis")
        for c in chassis_loads or []:
            node = c.integer("node", required=True)
            comp = c.integer("component", required=True, minimum=1)
            if comp > 6:
                raise CaseError(f"{c.name('component')}: expected 1..6 (T1 T2 T3 R1 R2 R3), got {comp}")
            if (node, comp) in case.chassis_load:
                raise CaseError(f"{c.path}: a second load on node {node} component {comp}; give one entry per DOF")
            case.chassis_load[(node, comp)] = _complex_number(c.raw("value", required=True), c.name("value"), "N or N m")
            c.finish()
        loads.finish()
        if case.powertrain_load is None and not case.chassis_load:
            raise CaseError("loads: expected loads.powertrain and/or [[loads.chassis]] entries")

    freq = root.table("frequencies", required=need)
    if freq is not None:
        case.frequencies = _frequencies(freq)

    outputs = root.tables("outputs", required=need)
    if outputs is not None:
        case.outputs, case.output_names = [], []
        for o in outputs:
            node = o.integer("node", required=True)
            comp = o.integer("component", required=True, minimum=1)
            if comp > 6:
                raise CaseError(f"{o.name('component')}: expected 1..6 (T1 T2 T3 R1 R2 R3), got {comp}")
            case.outputs.append((node, comp))
            case.output_names.append(o.string("name", default=f"node {node} component {comp}"))
            o.finish()

    an = root.table("analysis")
    if an is not None:
        methods = an.raw("methods")
        if methods is not None:
            if not isinstance(methods, list) or not methods or not all(isinstance(x, str) for x in methods):
                raise CaseError(f"analysis.methods: expected a list of method names ({', '.join(METHODS)}), "
                                f"got {_type_name(methods)}")
            bad = [x for x in methods if x not in METHODS]
            if bad:
                raise CaseError(f"analysis.methods: unknown method {bad[0]!r}; expected some of {', '.join(METHODS)}")
            case.methods = tuple(dict.fromkeys(methods))
        case.quantity = an.string("quantity", default="acceleration", choices=QUANTITIES)
        case.spectral_radius = an.boolean("spectral_radius", True)
        case.direct_check = an.integer("direct_check", default=0, minimum=0)
        an.finish()
    mnt = root.table("mounting")
    if mnt is not None:
        case.mounting = _mounting(mnt)
    eng = root.table("engine")
    if eng is not None:
        case.engine = _engine(eng, base)
    run = root.table("run_up")
    if run is not None:
        case.run_up = _run_up(run)
        if case.engine is None and case.example != "city_bus":
            raise CaseError("engine: missing: [run_up] needs an [engine] section (only example:city_bus has one built in)")
        strokes = case.engine.strokes if case.engine is not None else 4
        step = 0.5 if strokes == 4 else 1.0
        bad = case.run_up.orders[np.abs(case.run_up.orders / step - np.round(case.run_up.orders / step)) > 1e-9]
        if bad.size:
            raise CaseError(f"run_up.orders: a {strokes}-stroke engine has orders in steps of {step:g}; got {bad[0]:g}")
    elif case.engine is not None:
        raise CaseError("engine: given without a [run_up] section, which says the speeds and orders to run")
    design = root.table("design")
    objective = root.table("objective")
    constraints = root.tables("constraints")
    if design is not None:
        if objective is None:
            raise CaseError("objective: missing: [design] needs an [objective] section, the quantity to minimise")
        case.design = _design(design, objective, constraints or [], case)
    elif objective is not None or constraints is not None:
        raise CaseError(f"{'objective' if objective is not None else 'constraints'}: given without a [design] "
                        f"section, which says the variables")
    sweep = root.table("sweep")
    if sweep is not None:
        if case.design is None:
            raise CaseError("sweep: a tolerance study varies the [[design.variables]] and evaluates the [objective]: "
                            "give a [design] section")
        case.sweep = _sweep(sweep, case)
    if case.direct_check and example is None:
        raise CaseError("analysis.direct_check: the full FE solution needs the FE model, which only the built-in "
                        "examples carry; set it to 0 for a file source")
    root.finish()
    case.settings = _flat_settings(data)
    case.raw = data
    return case


def _mounting(t: _Fields) -> MountingSettings:
    out = MountingSettings()
    axis = t.vector("crank_axis", 3, "(a direction, global)")
    if axis is not None:
        if not np.linalg.norm(axis) > 0:
            raise CaseError(f"{t.name('crank_axis')}: expected a direction of non-zero length, got {axis.tolist()}")
        out.crank_axis = axis
    out.idle_rpm = t.number("idle_rpm", "rpm", positive=True)
    out.cylinders = t.integer("cylinders", minimum=1)
    out.strokes = t.integer("strokes", default=4, minimum=2)
    if out.strokes not in (2, 4):
        raise CaseError(f"{t.name('strokes')}: expected 2 or 4, got {out.strokes}")
    if (out.idle_rpm is None) != (out.cylinders is None):
        missing = "cylinders" if out.cylinders is None else "idle_rpm"
        raise CaseError(f"{t.name(missing)}: missing: idle_rpm and cylinders go together (the idle firing frequency)")
    gravity = t.vector("gravity", 3, "m/s²")
    if gravity is not None:
        out.gravity = gravity
    out.static_torque = t.number("static_torque", "N m")
    out.deflection_limit = t.number("deflection_limit", "m", positive=True)
    out.frame = t.string("frame", default="global", choices=("global", "principal", "tra"))
    if (out.static_torque is not None or out.frame == "tra") and out.crank_axis is None:
        what = "static_torque" if out.static_torque is not None else "frame = \"tra\""
        raise CaseError(f"{t.name('crank_axis')}: missing: {what} needs the crank axis")
    t.finish()
    return out


def _engine(t: _Fields, base: Path) -> Any:
    from .engine import CylinderPressure, Engine
    crank = t.vector("crank_axis", 3, "(a unit vector, global)", required=True)
    if t.has("cylinder_positions"):
        for other in ("cylinders", "first_throw", "pitch", "cylinder_axis"):
            if t.has(other):
                raise CaseError(f"{t.name(other)}: give cylinder_positions and cylinder_axes, or cylinders, "
                                f"first_throw, pitch and cylinder_axis, not both")
        raw = t.raw("cylinder_positions")
        if not isinstance(raw, list) or not raw:
            raise CaseError(f"{t.name('cylinder_positions')}: expected a list of [x, y, z] in m")
        positions = np.array([_vector(p, f"{t.name('cylinder_positions')}[{i}]", 3, "m") for i, p in enumerate(raw)])
        axes_raw = t.raw("cylinder_axes", required=True)
        if isinstance(axes_raw, list) and axes_raw and all(isinstance(a, list) for a in axes_raw):
            axes = np.array([_vector(a, f"{t.name('cylinder_axes')}[{i}]", 3, "") for i, a in enumerate(axes_raw)])
        else:
            axes = _vector(axes_raw, t.name("cylinder_axes"), 3, "")
    else:
        count = t.integer("cylinders", required=True, minimum=1)
        first = t.vector("first_throw", 3, "m", required=True)
        pitch = t.number("pitch", "m", required=True, minimum=0)
        axes = t.vector("cylinder_axis", 3, "(a unit vector)", required=True)
        norm = float(np.linalg.norm(crank))
        direction = crank / norm if norm > 0 else crank
        positions = first[None, :] + pitch * np.arange(count)[:, None] * direction[None, :]
    bore = t.number("bore", "m", required=True, positive=True)
    stroke = t.number("stroke", "m", required=True, positive=True)
    conrod = t.number("conrod", "m", required=True, positive=True)
    m_rec = t.number("reciprocating_mass", "kg", required=True, minimum=0)
    unbalance = t.number("rotating_unbalance", "kg m", default=0.0, minimum=0)
    strokes = t.integer("strokes", default=4, minimum=2)
    order = t.raw("firing_order")
    angles = t.raw("firing_angles")
    if order is not None and (not isinstance(order, list) or not all(isinstance(c, int) and not isinstance(c, bool)
                                                                      for c in order)):
        raise CaseError(f"{t.name('firing_order')}: expected a list of cylinder numbers, got {_type_name(order)}")
    if angles is not None:
        angles = _vector(angles, t.name("firing_angles"), len(positions), "deg")
    pressure = None
    pt = t.table("pressure")
    if pt is not None:
        if pt.has("file"):
            for other in ("imep", "compression_ratio"):
                if pt.has(other):
                    raise CaseError(f"{pt.name(other)}: give a pressure file or a synthetic curve, not both")
            file = Path(pt.string("file", required=True)).expanduser()
            file = file if file.is_absolute() else base / file
            problem = file_problem(file)
            if problem:
                raise CaseError(f"{pt.name('file')}: {str(file)!r} {problem}")
            try:
                table = np.loadtxt(file, delimiter=",", skiprows=1, ndmin=2)
            except ValueError as err:
                raise CaseError(f"{pt.name('file')}: {str(file)!r} is not a CSV table of numbers ({err})") from None
            if table.shape[1] != 2:
                raise CaseError(f"{pt.name('file')}: expected 2 columns (crank angle deg, pressure Pa), got {table.shape[1]}")
            crankcase = pt.number("crankcase", "Pa", default=1e5, minimum=0)
            pressure = _wrap(pt.name("file"), lambda: CylinderPressure(table[:, 0], table[:, 1], crankcase=crankcase))
        else:
            imep = pt.number("imep", "Pa", required=True, positive=True)
            ratio = pt.number("compression_ratio", "", required=True, positive=True)
            pressure = _wrap(pt.path, lambda: CylinderPressure.synthetic(imep=imep, compression_ratio=ratio, bore=bore,
                                                                         stroke=stroke, conrod=conrod, strokes=strokes))
        pt.finish()
    t.finish()
    return _wrap(t.path, lambda: Engine(positions, axes, crank, bore, stroke, conrod, m_rec, firing_angles=angles,
                                        firing_order=order, strokes=strokes, rotating_unbalance=unbalance,
                                        pressure=pressure))


def _run_up(t: _Fields) -> RunUpSettings:
    rpm_t = t.table("rpm", required=True)
    start = rpm_t.number("start", "rpm", required=True, positive=True)
    stop = rpm_t.number("stop", "rpm", required=True, positive=True)
    count = rpm_t.integer("count", required=True, minimum=1)
    if stop < start:
        raise CaseError(f"{rpm_t.name('stop')}: expected stop >= start ({start:g} rpm), got {stop:g}")
    if count > 100_000:
        raise CaseError(f"{rpm_t.name('count')}: expected at most 100000 speeds, got {count}")
    rpm_t.finish()
    raw = t.raw("orders", required=True)
    if isinstance(raw, list):
        orders = np.array([_number(x, f"{t.name('orders')}[{i}]", "", positive=True) for i, x in enumerate(raw)])
    elif isinstance(raw, dict):
        ot = t.table("orders")
        o0 = ot.number("start", "", required=True, positive=True)
        o1 = ot.number("stop", "", required=True, positive=True)
        step = ot.number("step", "", required=True, positive=True)
        ot.finish()
        if o1 < o0:
            raise CaseError(f"{ot.name('stop')}: expected stop >= start ({o0:g}), got {o1:g}")
        n = int(math.floor((o1 - o0) / step + 1e-9)) + 1
        if n > 10_000:
            raise CaseError(f"{ot.name('step')}: gives {n} orders, more than 10000")
        orders = o0 + step * np.arange(n)
    else:
        raise CaseError(f"{t.name('orders')}: expected a list of orders or {{start, stop, step}}, got {_type_name(raw)}")
    method = t.string("method", default="exact", choices=METHODS)
    t.finish()
    return RunUpSettings(rpm=np.linspace(start, stop, count), orders=orders, method=method)


DESIGN_KINDS = ("stiffness", "damping", "loss_factor", "position", "rotation")
DESIGN_METHODS = ("SLSQP", "trust-constr", "differential_evolution")
#: The objective kinds of a case file and the constraint kinds (each takes its own fields).
OBJECTIVE_KINDS = ("band_level", "mount_force", "run_up_level", "spectral_radius")
CONSTRAINT_KINDS = OBJECTIVE_KINDS + ("mode_frequency", "mode_window", "mode_energy", "decoupling", "static_deflection")
MODE_FRAMES = ("global", "principal", "tra")


def _mount_refs(t: _Fields, key: str) -> List[Union[int, str]]:
    raw = t.raw(key, required=True)
    items = raw if isinstance(raw, list) else [raw]
    if not items:
        raise CaseError(f"{t.name(key)}: expected a mount index or name, or a list of them")
    out: List[Union[int, str]] = []
    for i, item in enumerate(items):
        if isinstance(item, bool) or not isinstance(item, (int, str)) or (isinstance(item, int) and item < 0):
            raise CaseError(f"{t.name(key)}[{i}]: expected a mount index (0 = the first mount) or a mount name, "
                            f"got {_type_name(item)}")
        out.append(item)
    return out


def _objective_fields(t: _Fields, kinds: Sequence[str], case: "Case") -> Dict[str, Any]:
    """The fields of an objective or a constraint, by kind (the outputs and mounts they name are
    resolved when the study runs)."""
    kind = t.string("kind", required=True, choices=kinds)
    out: Dict[str, Any] = {"kind": kind, "path": t.path}
    if kind in ("band_level", "mount_force", "spectral_radius"):
        band = t.vector("band", 2, "Hz", required=True, minimum=0.0)
        if not band[0] < band[1]:
            raise CaseError(f"{t.name('band')}: expected [low, high] with low < high in Hz, got {band.tolist()}")
        out["band"] = (float(band[0]), float(band[1]))
    if kind in ("band_level", "run_up_level"):
        out["output"] = t.integer("output", default=0, minimum=0)
        out["quantity"] = t.string("quantity", default=case.quantity, choices=QUANTITIES)
    if kind in ("mount_force", "static_deflection"):
        out["mounts"] = _mount_refs(t, "mounts") if t.has("mounts") else None
    if kind == "static_deflection":
        out["axis"] = t.string("axis", choices=("u", "v", "w"))
    if kind in OBJECTIVE_KINDS:
        out["norm"] = t.string("norm", default="rms" if kind in ("band_level", "mount_force") else "max",
                               choices=("rms", "max"))
    if kind == "run_up_level" and case.run_up is None:
        raise CaseError(f"{t.name('kind')}: 'run_up_level' needs the case's [run_up] section (speeds and orders)")
    if kind.startswith("mode") or kind == "decoupling":
        frame = t.string("frame", default=case.mounting.frame if case.mounting and isinstance(case.mounting.frame, str)
                         and case.mounting.frame in MODE_FRAMES else "global", choices=MODE_FRAMES)
        out["frame"] = frame
        if frame == "tra" and (case.mounting is None or case.mounting.crank_axis is None):
            raise CaseError(f"{t.name('frame')}: 'tra' needs mounting.crank_axis")
    if kind in ("mode_frequency", "mode_window", "mode_energy"):
        mode = t.raw("mode", required=True)
        if isinstance(mode, bool) or not isinstance(mode, (int, str)) or (isinstance(mode, int) and not 0 <= mode < 6):
            raise CaseError(f"{t.name('mode')}: expected a mode index 0..5 (ascending frequency) or a DOF name such "
                            f"as 'roll', got {mode!r}")
        out["mode"] = mode
    if kind == "mode_window":
        low = t.number("low", "Hz", required=True, minimum=0.0)
        high = t.number("high", "Hz", required=True, positive=True)
        if not low < high:
            raise CaseError(f"{t.name('high')}: expected high > low ({low:g} Hz), got {high:g}")
        out["low"], out["high"] = low, high
    if kind == "mode_energy":
        out["dof"] = t.string("dof")
    if kind == "decoupling":
        pct = t.number("min_percent", "%", required=True, minimum=0.0)
        if pct > 100:
            raise CaseError(f"{t.name('min_percent')}: expected at most 100 %, got {pct:g}")
        out["min_percent"] = pct
        modes = t.raw("modes")
        if modes is not None and (not isinstance(modes, list) or not modes
                                  or not all(isinstance(m, (int, str)) and not isinstance(m, bool) for m in modes)):
            raise CaseError(f"{t.name('modes')}: expected a list of mode indices or DOF names, got {_type_name(modes)}")
        out["modes"] = modes
    return out


def _design(t: _Fields, objective: _Fields, constraints: List[_Fields], case: "Case") -> DesignSettings:
    method = t.string("method", default="SLSQP", choices=DESIGN_METHODS)
    iterations = t.integer("max_iterations", default=100, minimum=1)
    seed = t.integer("seed", minimum=0)
    if seed is not None and method != "differential_evolution":
        raise CaseError(f"{t.name('seed')}: only method = 'differential_evolution' draws at random; {method} does not")
    variables = []
    for v in t.tables("variables", required=True) or []:
        kind = v.string("kind", required=True, choices=DESIGN_KINDS)
        mounts = _mount_refs(v, "mounts")
        axis = v.string("axis", choices=("u", "v", "w") if kind in ("stiffness", "damping") else ("x", "y", "z"))
        unit = {"stiffness": "N/m", "damping": "N s/m", "loss_factor": "", "position": "m", "rotation": "rad"}[kind]
        bounds = v.vector("bounds", 2, unit, required=True)
        if not bounds[0] < bounds[1]:
            raise CaseError(f"{v.name('bounds')}: expected [lower, upper] with lower < upper, got {bounds.tolist()}")
        scale = v.string("scale", default="linear", choices=("linear", "log"))
        start = v.number("start", unit)
        name = v.string("name")
        v.finish()
        variables.append(DesignVariable(kind, mounts, axis, (float(bounds[0]), float(bounds[1])), scale, start, name))
    t.finish()
    obj = _objective_fields(objective, OBJECTIVE_KINDS, case)
    objective.finish()
    cons = []
    for c in constraints:
        fields = _objective_fields(c, CONSTRAINT_KINDS, case)
        if fields["kind"] in ("mode_window", "decoupling"):
            pass            # satisfied inside the window / above the percentage: no bound to give
        else:
            lower, upper = c.number("lower", ""), c.number("upper", "")
            if lower is None and upper is None:
                raise CaseError(f"{c.name('upper')}: a {fields['kind']} constraint needs a lower or an upper bound")
            if lower is not None and upper is not None and not lower <= upper:
                raise CaseError(f"{c.name('upper')}: expected upper >= lower ({lower:g}), got {upper:g}")
            fields["lower"], fields["upper"] = lower, upper
        c.finish()
        cons.append(fields)
    return DesignSettings(variables, obj, cons, method, iterations, seed)


SWEEP_GENERATORS = ("monte_carlo", "latin_hypercube", "sobol", "grid")
#: What a tolerance study can evaluate for each design besides its objective.
METRIC_KINDS = OBJECTIVE_KINDS + ("mode_frequency", "mode_energy", "static_deflection")


def _sweep(t: _Fields, case: "Case") -> SweepSettings:
    generator = t.string("generator", default="monte_carlo", choices=SWEEP_GENERATORS)
    assert case.design is not None
    count = len(case.design.variables)
    raw = t.raw("tolerance")
    if raw is None:
        tolerance: Any = 15.0
    elif isinstance(raw, list):
        if len(raw) != count:
            raise CaseError(f"{t.name('tolerance')}: expected one percentage or {count} (one per "
                            f"[[design.variables]]), got {len(raw)}")
        tolerance = [_number(v, f"{t.name('tolerance')}[{i}]", "%", minimum=0.0) for i, v in enumerate(raw)]
    else:
        tolerance = _number(raw, t.name("tolerance"), "%", minimum=0.0)
    out = SweepSettings(
        generator=generator,
        samples=t.integer("samples", default=2000, minimum=1),
        seed=t.integer("seed", default=0, minimum=0),
        distribution=t.string("distribution", default="normal", choices=("normal", "uniform")),
        tolerance=tolerance,
        limit=t.number("limit", "", positive=True),
        chunk=t.integer("chunk", minimum=1),
        levels=t.integer("levels", minimum=1))
    if generator != "monte_carlo" and (t.has("distribution") or t.has("tolerance")):
        raise CaseError(f"{t.name('tolerance')}: distribution and tolerance describe generator = 'monte_carlo'; "
                        f"{generator!r} spreads the designs between the variables' bounds")
    if (generator == "grid") != t.has("levels"):
        raise CaseError(f"{t.name('levels')}: the values per variable of generator = 'grid' (and of it only)")
    if generator == "grid" and t.has("samples"):
        raise CaseError(f"{t.name('samples')}: a grid has levels ** variables designs; give levels, not samples")
    for m in t.tables("metrics") or []:
        out.metrics.append(_objective_fields(m, METRIC_KINDS, case))
        m.finish()
    t.finish()
    return out


def _flat_settings(data: Dict[str, Any], prefix: str = "") -> Dict[str, Any]:
    """The case as ``{"a.b": value}`` text for the report (long lists shortened)."""
    out: Dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flat_settings(value, name + "."))
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for i, item in enumerate(value):
                out.update(_flat_settings(item, f"{name}[{i}]."))
        else:
            text = repr(value) if not isinstance(value, str) else value
            out[name] = text if len(text) <= 120 else text[:117] + "..."
    return out
