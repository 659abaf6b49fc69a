"""Objectives and constraints of a mount design, each with its value and exact gradient.

An objective is evaluated on a :class:`~ptcoupling.DesignSpace` at a design x:
``value, gradient = objective.evaluate(space, x)``. The response objectives
(:func:`band_level`, :func:`mount_force`, :func:`run_up_level`) get their gradient from one
adjoint solve per frequency in the core; the mount-system objectives (:func:`mode_frequency`,
:func:`mode_window`, :func:`mode_energy`, :func:`decoupling`, :func:`static_deflection`) from
the eigenvalue and eigenvector derivatives of the grounded rigid-body modes, and the static
solution's derivative. Objectives compose: ``2 * a + b``, :func:`maximum`; a bound makes a
constraint: ``a <= 0.1``, ``b >= 80``. :func:`from_response` wraps a user callable on a
:class:`~ptcoupling.Response` with a finite-difference gradient (``exact`` is False).
"""

from __future__ import annotations

import math
from typing import Any, Callable, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from .errors import InputError
from ._validate import dof_label, frequencies as _frequencies, integer, is_sequence, real_array, real_scalar

QUANTITIES = ("displacement", "velocity", "acceleration")
NORMS = ("rms", "max")
#: The frequency step (Hz) of a band objective's sweep when no frequencies are given.
BAND_STEP = 0.1
#: Step of the finite-difference gradient of :func:`from_response`, in the space's normalised
#: coordinates (each variable mapped to [0, 1] between its bounds).
FINITE_DIFFERENCE_STEP = 1e-6

Gradient = Optional[np.ndarray]


class Objective:
    """A real function of a design with its gradient (the base of every objective).

    Attributes
    ----------
    label : str
        What it measures, with its unit.
    exact : bool
        Whether the gradient is exact (False: finite differences).
    """

    label: str = "objective"
    exact: bool = True

    def evaluate(self, space: Any, x: Any, gradient: bool = True) -> Tuple[float, Gradient]:
        """``(value, dvalue/dx)`` at design ``x`` of ``space``; the gradient (P,) is None when not
        asked for."""
        raise NotImplementedError

    def __call__(self, space: Any, x: Any) -> float:
        return self.evaluate(space, x, gradient=False)[0]

    # -- composition -------------------------------------------------------------------------
    def __add__(self, other: Any) -> "Objective":
        if isinstance(other, (int, float)) and other == 0:
            return self
        return Sum([(1.0, self), (1.0, _objective(other, "other"))])

    def __radd__(self, other: Any) -> "Objective":
        return self.__add__(other)

    def __sub__(self, other: Any) -> "Objective":
        return Sum([(1.0, self), (-1.0, _objective(other, "other"))])

    def __mul__(self, weight: Any) -> "Objective":
        return Sum([(real_scalar(weight, "weight"), self)])

    def __rmul__(self, weight: Any) -> "Objective":
        return self.__mul__(weight)

    def __neg__(self) -> "Objective":
        return Sum([(-1.0, self)])

    def __le__(self, bound: Any) -> "Constraint":         # type: ignore[override]
        return Constraint(self, upper=real_scalar(bound, "bound"))

    def __ge__(self, bound: Any) -> "Constraint":         # type: ignore[override]
        return Constraint(self, lower=real_scalar(bound, "bound"))

    def __repr__(self) -> str:
        return f"<objective {self.label}>"


def _objective(value: Any, name: str) -> Objective:
    if not isinstance(value, Objective):
        raise InputError(f"{name}: expected a ptcoupling objective, got {type(value).__name__}")
    return value


def _mount_indices(mounts: Any) -> List[int]:
    """Mount indices, each once (a repeated one would count twice)."""
    items = list(mounts) if is_sequence(mounts) else [mounts]
    out = [integer(m, "mounts") for m in items]
    if not out:
        raise InputError("mounts: at least one mount index, or None for all")
    if len(set(out)) != len(out):
        raise InputError(f"mounts: each mount once, got {out}")
    return out


def _finite(value: float, gradient: Gradient, label: str) -> Tuple[float, Gradient]:
    if not math.isfinite(value) or (gradient is not None and not np.isfinite(gradient).all()):
        raise InputError(f"objective {label}: its value or gradient is not finite ({value!r})")
    return value, gradient


class Sum(Objective):
    """``Σ w_i f_i``: a weighted sum of objectives."""

    def __init__(self, terms: Sequence[Tuple[float, Objective]]) -> None:
        flat: List[Tuple[float, Objective]] = []
        for w, o in terms:
            if isinstance(o, Sum):
                flat.extend((w * w2, o2) for w2, o2 in o.terms)
            else:
                flat.append((float(w), _objective(o, "term")))
        self.terms = flat
        self.exact = all(o.exact for _, o in flat)
        self.label = " + ".join(o.label if w == 1 else f"{w:g}·{o.label}" for w, o in flat)

    def evaluate(self, space: Any, x: Any, gradient: bool = True) -> Tuple[float, Gradient]:
        total, grad = 0.0, (np.zeros(len(space)) if gradient else None)
        for w, o in self.terms:
            v, g = o.evaluate(space, x, gradient)
            total += w * v
            if grad is not None and g is not None:
                grad += w * g
        return total, grad


class Maximum(Objective):
    """``max_i f_i``; its gradient is that of the largest (a subgradient where two tie)."""

    def __init__(self, objectives: Sequence[Objective]) -> None:
        if not objectives:
            raise InputError("objectives: at least one is needed")
        self.objectives = [_objective(o, f"objectives[{i}]") for i, o in enumerate(objectives)]
        self.exact = all(o.exact for o in self.objectives)
        self.label = "max(" + ", ".join(o.label for o in self.objectives) + ")"

    def evaluate(self, space: Any, x: Any, gradient: bool = True) -> Tuple[float, Gradient]:
        results = [o.evaluate(space, x, gradient) for o in self.objectives]
        i = int(np.argmax([v for v, _ in results]))
        return results[i]


def maximum(*objectives: Objective) -> Maximum:
    """The largest of several objectives (e.g. the worst of several outputs); its gradient is the
    largest one's.

    Parameters
    ----------
    *objectives : Objective

    Returns
    -------
    Maximum
    """
    return Maximum(objectives)


class Constraint:
    """``lower <= objective <= upper`` (either bound may be None).

    Made by comparing an objective with a number, ``band_level(...) <= 0.5``,
    ``mode_energy("roll") >= 80``, or directly with both bounds (a chained comparison
    ``a <= f <= b`` would keep only the second).
    """

    def __init__(self, objective: Objective, lower: Optional[float] = None, upper: Optional[float] = None) -> None:
        self.objective = _objective(objective, "objective")
        lower = None if lower is None else real_scalar(lower, "lower")
        upper = None if upper is None else real_scalar(upper, "upper")
        if lower is None and upper is None:
            raise InputError("constraint: needs a lower or an upper bound")
        if lower is not None and upper is not None and not lower <= upper:
            raise InputError(f"constraint: lower bound {lower:g} above upper bound {upper:g}")
        self.lower, self.upper = lower, upper

    def __bool__(self) -> bool:
        raise InputError("a constraint has no truth value: a chained comparison `a <= objective <= b` would keep only "
                         "its second bound; use Constraint(objective, lower=a, upper=b)")

    def violation(self, value: float) -> float:
        """How far ``value`` is outside the bounds (0 inside)."""
        low = 0.0 if self.lower is None else max(0.0, self.lower - value)
        high = 0.0 if self.upper is None else max(0.0, value - self.upper)
        return low + high

    @property
    def label(self) -> str:
        lo = "" if self.lower is None else f"{self.lower:g} <= "
        hi = "" if self.upper is None else f" <= {self.upper:g}"
        return f"{lo}{self.objective.label}{hi}"

    def __repr__(self) -> str:
        return f"<constraint {self.label}>"


# -- levels over frequencies and their adjoint weights ----------------------------------------
def _levels(a: np.ndarray, norm: str, scale: float = 1.0) -> np.ndarray:
    """The levels of amplitudes ``a`` (..., G, c), one per leading index: per group g the energy
    ``e_g = scale Σ_c |a_gc|²``; ``"rms"``: ``sqrt(mean_g e_g)``, ``"max"``: ``sqrt(max_g e_g)``."""
    energy = scale * (np.abs(a) ** 2).sum(axis=-1)
    return np.sqrt(energy.mean(axis=-1) if norm == "rms" else energy.max(axis=-1))


def _level(a: np.ndarray, norm: str, scale: float = 1.0) -> Tuple[float, np.ndarray]:
    """The level J of the complex amplitudes ``a`` (G, c) (:func:`_levels`) and the weights
    w (G, c) with ``dJ = Re Σ w da``."""
    level = float(_levels(a, norm, scale))
    w = np.zeros_like(a)
    if level > 0:
        if norm == "rms":
            w = scale * np.conj(a) / (a.shape[0] * level)
        else:
            g = int(np.argmax((np.abs(a) ** 2).sum(axis=1)))
            w[g] = scale * np.conj(a[g]) / level
    return level, w


def _quantity_factor(quantity: str, f: np.ndarray) -> np.ndarray:
    jw = 2j * np.pi * f
    return {"displacement": np.ones_like(jw), "velocity": jw, "acceleration": jw * jw}[quantity]


def _choice(value: Any, options: Sequence[str], name: str) -> str:
    if not isinstance(value, str) or value not in options:
        raise InputError(f"{name}: expected one of {', '.join(options)}, got {value!r}")
    return value


def _band(band: Any, frequencies: Any) -> Tuple[Tuple[float, float], np.ndarray, Optional[np.ndarray]]:
    """The band (Hz), the sweep's frequencies inside it, and which of the given ones those are."""
    b = real_array(band, "band", (2,), nonnegative=True, unit="Hz")
    lo, hi = float(b[0]), float(b[1])
    if not lo < hi:
        raise InputError(f"band: expected (low, high) with low < high in Hz, got ({lo:g}, {hi:g})")
    if frequencies is None:
        count = max(2, int(math.ceil((hi - lo) / BAND_STEP)) + 1)
        return (lo, hi), np.linspace(lo, hi, count), None
    f = _frequencies(frequencies)
    if f.size == 0 or lo < f.min() - 1e-9 or hi > f.max() + 1e-9:
        span = "none" if f.size == 0 else f"{f.min():g}-{f.max():g} Hz"
        raise InputError(f"band: ({lo:g}, {hi:g}) Hz is outside the frequencies given ({span})")
    inside = np.flatnonzero((f >= lo - 1e-9) & (f <= hi + 1e-9))
    if inside.size == 0:
        raise InputError(f"band: no frequency given lies in ({lo:g}, {hi:g}) Hz")
    return (lo, hi), f[inside], inside


def _band_load(load: Any, inside: Optional[np.ndarray], given: int) -> Any:
    """A per-frequency load given on the objective's frequencies ((F, 6) at the CG, (F,) at a
    chassis DOF), cut to those in the band."""
    if load is None or inside is None:
        return load
    arr = np.asarray(load)
    if arr.ndim in (1, 2) and arr.shape[0] == given and arr.shape != (6,):
        return arr[inside]
    return load


def _band_chassis_load(load: Any, inside: Optional[np.ndarray], given: int) -> Any:
    if load is None or inside is None:
        return load
    if not isinstance(load, Mapping):
        raise InputError(f"chassis_load: expected a mapping {{(node, component): amplitude}}, got {type(load).__name__}")
    return {k: _band_load(v, inside, given) for k, v in load.items()}


class _SweepObjective(Objective):
    """An objective on one exact sweep of a design: subclasses give the value and its weights."""

    frequencies: np.ndarray
    outputs: List[Tuple[int, int]]

    def _loads(self, space: Any) -> Tuple[Any, Any]:
        raise NotImplementedError

    def _value(self, response: Any) -> Tuple[float, Any, Any, Any]:
        """The value and the weights on the CG motion, outputs and mount forces (or None)."""
        raise NotImplementedError

    #: Whether the value needs the mount forces (else the outputs).
    needs_forces = False

    def _amplitudes(self, outputs: np.ndarray, forces: np.ndarray) -> Tuple[np.ndarray, float]:
        """The amplitudes the level is taken of, (..., G, c), from outputs (..., F, k) and
        mount forces (..., F, Nm, 3) with any leading axes, and the energy's scale."""
        raise NotImplementedError

    def values(self, outputs: np.ndarray, forces: np.ndarray) -> np.ndarray:
        """The objective for many designs at once, from their responses over
        :attr:`frequencies`: outputs (D, F, k) at :attr:`outputs`, mount forces (D, F, Nm, 3)."""
        a, scale = self._amplitudes(outputs, forces)
        return _levels(a, self.norm, scale)

    def response(self, space: Any, x: Any) -> Any:
        """The design's exact response over this objective's frequencies."""
        powertrain_load, chassis_load = self._loads(space)
        return space.model(x).frequency_response(self.frequencies, powertrain_load=powertrain_load,
                                                 chassis_load=chassis_load, outputs=self.outputs, modal=False)

    def evaluate(self, space: Any, x: Any, gradient: bool = True) -> Tuple[float, Gradient]:
        arr = space.check(x)
        powertrain_load, chassis_load = self._loads(space)
        # With a gradient, the forward sweep also gives the interface displacements it needs.
        outputs = self.outputs + (space.attach_outputs() if gradient else [])
        response = space.model(arr).frequency_response(self.frequencies, powertrain_load=powertrain_load,
                                                       chassis_load=chassis_load, outputs=outputs, modal=False)
        value, w_pt, w_out, w_forces = self._value(response)
        grad = None
        if gradient:
            grad = space._gradient(arr, self.frequencies, response, len(self.outputs), weight_powertrain=w_pt,
                                   weight_outputs=w_out, weight_forces=w_forces)
        return _finite(value, grad, self.label)


class BandLevel(_SweepObjective):
    """The level of one output over a band (see :func:`band_level`)."""

    def __init__(self, output: Any, band: Any, quantity: str, norm: str, frequencies: Any,
                 powertrain_load: Any, chassis_load: Any, name: Optional[str] = None) -> None:
        self.output = dof_label(output, "output")
        self.quantity = _choice(quantity, QUANTITIES, "quantity")
        self.norm = _choice(norm, NORMS, "norm")
        given = None if frequencies is None else _frequencies(frequencies).size
        self.band, self.frequencies, inside = _band(band, frequencies)
        if powertrain_load is None and chassis_load is None:
            raise InputError("powertrain_load, chassis_load: a band objective needs a load")
        self.powertrain_load = _band_load(powertrain_load, inside, given or 0)
        self.chassis_load = _band_chassis_load(chassis_load, inside, given or 0)
        self.outputs = [self.output]
        unit = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s²"}[self.quantity]
        self.axis_label = f"{self.quantity} ({unit})"
        where = name or f"{self.output[0]}:{self.output[1]}"
        self.label = f"{self.norm} {self.quantity} at {where}, {self.band[0]:g}-{self.band[1]:g} Hz ({unit})"

    def _loads(self, space: Any) -> Tuple[Any, Any]:
        return self.powertrain_load, self.chassis_load

    def _amplitudes(self, outputs: np.ndarray, forces: np.ndarray) -> Tuple[np.ndarray, float]:
        c = _quantity_factor(self.quantity, self.frequencies)
        return (outputs[..., 0] * c)[..., None], 1.0

    def _value(self, response: Any) -> Tuple[float, Any, Any, Any]:
        c = _quantity_factor(self.quantity, self.frequencies)
        a, _ = self._amplitudes(response.outputs, response.mount_forces)
        level, w = _level(a, self.norm)
        return level, None, w * c[:, None], None

    def spectrum(self, response: Any) -> np.ndarray:
        """The quantity's magnitude over the frequencies (F,)."""
        return np.abs(response.outputs[:, 0] * _quantity_factor(self.quantity, self.frequencies))


def band_level(output: Any, band: Any, quantity: str = "acceleration", norm: str = "rms", *,
               frequencies: Any = None, powertrain_load: Any = None, chassis_load: Any = None,
               name: Optional[str] = None) -> BandLevel:
    """The level of a chassis output over a frequency band.

    ``"rms"``: ``sqrt(mean_f |a(f)|²)`` over the band's frequencies (a the complex amplitude of
    the quantity); ``"max"``: ``max_f |a(f)|``, whose gradient is the one at the peak frequency (a
    subgradient where the peak moves: prefer ``"rms"`` with gradient optimisers).

    Parameters
    ----------
    output : (node, component)
    band : (float, float)
        Hz.
    quantity : {"acceleration", "velocity", "displacement"}
    norm : {"rms", "max"}
    frequencies : array_like, optional
        Hz; the sweep's frequencies (those inside the band are used; the band must lie within
        them). Default: the band every :data:`BAND_STEP` Hz.
    powertrain_load, chassis_load
        As :meth:`CoupledModel.frequency_response`; a per-frequency load is given on
        ``frequencies``.
    name : str, optional
        The output's name in the label (default ``node:component``).
    """
    return BandLevel(output, band, quantity, norm, frequencies, powertrain_load, chassis_load, name)


class MountForce(_SweepObjective):
    """The force transmitted by mounts over a band (see :func:`mount_force`)."""

    def __init__(self, band: Any, mounts: Any, norm: str, frequencies: Any, powertrain_load: Any,
                 chassis_load: Any) -> None:
        self.norm = _choice(norm, NORMS, "norm")
        given = None if frequencies is None else _frequencies(frequencies).size
        self.band, self.frequencies, inside = _band(band, frequencies)
        if powertrain_load is None and chassis_load is None:
            raise InputError("powertrain_load, chassis_load: a band objective needs a load")
        self.powertrain_load = _band_load(powertrain_load, inside, given or 0)
        self.chassis_load = _band_chassis_load(chassis_load, inside, given or 0)
        self.mounts: Optional[List[int]] = None if mounts is None else _mount_indices(mounts)
        self.outputs = []
        which = "all mounts" if self.mounts is None else "mounts " + ",".join(map(str, self.mounts))
        self.axis_label = "force (N)"
        self.label = f"{self.norm} force of {which}, {self.band[0]:g}-{self.band[1]:g} Hz (N)"

    def _loads(self, space: Any) -> Tuple[Any, Any]:
        nm = len(space.base_model.mounts)
        if self.mounts is not None and not all(0 <= m < nm for m in self.mounts):
            raise InputError(f"mounts: the model has mounts 0..{nm - 1}, got {self.mounts}")
        return self.powertrain_load, self.chassis_load

    def _selected(self, nm: int) -> np.ndarray:
        return np.arange(nm) if self.mounts is None else np.asarray(self.mounts)

    needs_forces = True

    def _amplitudes(self, outputs: np.ndarray, forces: np.ndarray) -> Tuple[np.ndarray, float]:
        sel = self._selected(forces.shape[-2])
        return forces[..., sel, :].reshape(forces.shape[:-2] + (-1,)), 1.0

    def _value(self, response: Any) -> Tuple[float, Any, Any, Any]:
        forces = response.mount_forces
        sel = self._selected(forces.shape[1])
        a, _ = self._amplitudes(response.outputs, forces)
        level, w = _level(a, self.norm)
        weights = np.zeros_like(forces)
        weights[:, sel, :] = w.reshape(forces.shape[0], sel.size, 3)
        return level, None, None, weights

    def spectrum(self, response: Any) -> np.ndarray:
        forces = response.mount_forces
        sel = self._selected(forces.shape[1])
        return np.sqrt((np.abs(forces[:, sel, :]) ** 2).sum(axis=(1, 2)))


def mount_force(band: Any, mounts: Any = None, norm: str = "rms", *, frequencies: Any = None,
                powertrain_load: Any = None, chassis_load: Any = None) -> MountForce:
    """The force the mounts pass to the chassis over a band (N).

    Per frequency the magnitude of the selected mounts' forces together,
    ``sqrt(Σ_i Σ_d |f_id|²)`` (global components); ``"rms"`` and ``"max"`` over the band as in
    :func:`band_level`.

    Parameters
    ----------
    band : (float, float)
        Hz.
    mounts : int or sequence of int, optional
        Mount indices, each once (default: all).
    norm : {"rms", "max"}
    frequencies, powertrain_load, chassis_load
        As :func:`band_level`.

    Returns
    -------
    MountForce
    """
    return MountForce(band, mounts, norm, frequencies, powertrain_load, chassis_load)


class RunUpLevel(_SweepObjective):
    """The overall level of an output over a run-up (see :func:`run_up_level`)."""

    def __init__(self, engine: Any, rpm: Any, orders: Any, output: Any, quantity: str, norm: str,
                 name: Optional[str] = None) -> None:
        from .engine import Engine, OrderLoads, _orders, _rpm
        self.output = dof_label(output, "output")
        self.quantity = _choice(quantity, QUANTITIES, "quantity")
        self.norm = _choice(norm, NORMS, "norm")
        if isinstance(engine, Engine):
            if rpm is None or orders is None:
                raise InputError("rpm, orders: an Engine needs the speeds and the orders of the run-up")
            self.rpm, self.orders = _rpm(rpm), _orders(orders, engine.strokes)
            self._loads_at: Any = None
        elif isinstance(engine, OrderLoads):
            if rpm is not None or orders is not None:
                raise InputError("rpm, orders: an OrderLoads carries its own speeds and orders")
            self.rpm, self.orders = engine.rpm, engine.orders
            self._loads_at = engine.loads.reshape(-1, 6)
        else:
            raise InputError(f"engine: expected a ptcoupling.Engine or ptcoupling.OrderLoads, got {type(engine).__name__}")
        self.engine = engine
        self.frequencies = (self.orders[None, :] * self.rpm[:, None] / 60.0).reshape(-1)
        self.outputs = [self.output]
        self._cg: Optional[bytes] = None
        unit = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s²"}[self.quantity]
        self.axis_label = f"overall {self.quantity} ({unit} RMS)"
        where = name or f"{self.output[0]}:{self.output[1]}"
        self.label = (f"{self.norm} over speed of the overall {self.quantity} at {where}, "
                      f"{self.rpm.min():g}-{self.rpm.max():g} rpm")

    def _loads(self, space: Any) -> Tuple[Any, Any]:
        from .engine import Engine
        if isinstance(self.engine, Engine):
            cg = space.base_model.powertrain.cg
            if self._cg != cg.tobytes():
                self._loads_at = self.engine.excitation(self.rpm, self.orders, cg).reshape(-1, 6)
                self._cg = cg.tobytes()
        return self._loads_at, None

    def _amplitudes(self, outputs: np.ndarray, forces: np.ndarray) -> Tuple[np.ndarray, float]:
        c = _quantity_factor(self.quantity, self.frequencies)
        a = outputs[..., 0] * c
        return a.reshape(a.shape[:-1] + (self.rpm.size, self.orders.size)), 0.5

    def _value(self, response: Any) -> Tuple[float, Any, Any, Any]:
        c = _quantity_factor(self.quantity, self.frequencies)
        a, _ = self._amplitudes(response.outputs, response.mount_forces)
        level, w = _level(a, self.norm, scale=0.5)
        return level, None, (w.reshape(-1) * c)[:, None], None

    def spectrum(self, response: Any) -> np.ndarray:
        """The overall level per speed (R,), as :meth:`RunUp.overall`."""
        c = _quantity_factor(self.quantity, self.frequencies)
        a = (response.outputs[:, 0] * c).reshape(self.rpm.size, self.orders.size)
        return np.sqrt((np.abs(a) ** 2).sum(axis=1) / 2.0)


def run_up_level(engine: Any, rpm: Any, orders: Any, output: Any, quantity: str = "acceleration",
                 norm: str = "max", name: Optional[str] = None) -> RunUpLevel:
    """The overall level of an output over an engine run-up.

    Per speed the overall level ``sqrt(Σ_n |X_n|² / 2)`` over the orders (as
    :meth:`RunUp.overall`); ``"max"``: its largest value over the speeds, ``"rms"``: its root
    mean square over them.

    Parameters
    ----------
    engine : Engine or OrderLoads
        With an Engine, its loads at ``rpm`` × ``orders`` at the model's CG; an OrderLoads
        carries its speeds and orders (pass None for both).
    rpm, orders : array_like
    output : (node, component)
    quantity : {"acceleration", "velocity", "displacement"}
    norm : {"max", "rms"}
    name : str, optional
        The output's name in the label.
    """
    return RunUpLevel(engine, rpm, orders, output, quantity, norm, name)


class StaticDeflection(Objective):
    """The largest static deflection of mounts (m) (see :func:`static_deflection`)."""

    def __init__(self, mounts: Any, axis: Optional[str], gravity: Any, torque: Optional[float],
                 crank_axis: Any) -> None:
        self.mounts: Optional[List[int]] = None if mounts is None else _mount_indices(mounts)
        if axis is not None and axis not in ("u", "v", "w"):
            raise InputError(f"axis: expected a local axis 'u', 'v', 'w' or None (all three), got {axis!r}")
        self.axis = axis
        self.gravity = real_array(gravity, "gravity", (3,), unit="m/s^2")
        self.torque = None if torque is None else real_scalar(torque, "torque", unit="N m")
        if self.torque is not None and crank_axis is None:
            raise InputError("crank_axis: a static torque needs the crank axis (a direction (3,), global)")
        self.crank_axis = None if crank_axis is None else real_array(crank_axis, "crank_axis", (3,))
        which = "all mounts" if self.mounts is None else "mounts " + ",".join(map(str, self.mounts))
        self.label = f"static deflection of {which}{'' if axis is None else f' along {axis}'} (m)"

    def evaluate(self, space: Any, x: Any, gradient: bool = True) -> Tuple[float, Gradient]:
        from ._mode_derivatives import _stiffness_derivative
        from .mounting import _kinematics, _storage_stiffness, static_deflection as deflection
        arr = space.check(x)
        mounts = space.mounts(arr)
        nm = len(mounts)
        if self.mounts is not None and not all(0 <= m < nm for m in self.mounts):
            raise InputError(f"mounts: the model has mounts 0..{nm - 1}, got {self.mounts}")
        pt = space.base_model.powertrain
        static = deflection(pt, mounts, gravity=self.gravity, torque=self.torque, crank_axis=self.crank_axis)
        local = static.mount_deflections                       # (Nm, 3) along the local axes
        sel = np.zeros((nm, 3), dtype=bool)
        rows = range(nm) if self.mounts is None else self.mounts
        cols = [0, 1, 2] if self.axis is None else ["uvw".index(self.axis)]
        for i in rows:
            sel[i, cols] = True
        masked = np.where(sel, np.abs(local), -np.inf)
        i, d = np.unravel_index(int(np.argmax(masked)), masked.shape)
        value = float(abs(local[i, d]))
        if not gradient:
            return _finite(value, None, self.label)
        # δ_i = R_iᵀ T_i x with K x = F: dδ = (W R_i)ᵀ T_i x + R_iᵀ dT_i x − R_iᵀ T_i K⁻¹ dK x.
        t = _kinematics(pt, mounts)
        k = _storage_stiffness(mounts, 0.0)
        axes = np.stack([m.axes for m in mounts])
        arrays = space._arrays(arr, np.zeros(1))
        dkg = _stiffness_derivative(t, k, axes, arrays.stiffness[0], arrays.offsets, arrays.spins)
        kg = np.einsum("mai,mab,mbj->ij", t, k, t)
        q = static.powertrain
        dq = -np.linalg.solve(kg, np.einsum("pij,j->ip", dkg, q))               # (6, P)
        point = t[i] @ q                                                        # T_i x, global
        a = axes[i][:, d]
        spin = arrays.spins[:, i, :]                                            # (P, 3)
        turn = np.einsum("pj,j->p", np.cross(spin, a), point)                   # (d a)·(T x), d a = s × a
        move = np.einsum("j,pj->p", a, np.cross(q[3:], arrays.offsets[:, i, :]))   # a·(θ × dr)
        along = a @ (t[i] @ dq)                                                  # a·(T_i dx)
        grad = np.sign(local[i, d]) * (turn + move + along)
        return _finite(value, grad, self.label)


def static_deflection(mounts: Any = None, axis: Optional[str] = None, gravity: Any = (0.0, 0.0, -9.81),
                      torque: Optional[float] = None, crank_axis: Any = None) -> StaticDeflection:
    """The largest static deflection (m) of the selected mounts along their local axes under the
    powertrain's weight and a static engine torque (as :func:`ptcoupling.mounting.static_deflection`,
    the stiffness read at 0 Hz): ``static_deflection(axis="w") <= 0.008`` keeps every mount within
    8 mm along w. ``mounts``: indices (None: all); ``axis``: ``"u"``, ``"v"``, ``"w"`` or None (all
    three). The gradient is exact (``dx = −K⁻¹ dK x``) at the largest one (a subgradient where two
    tie).

    Parameters
    ----------
    mounts : int or sequence of int, optional
    axis : {"u", "v", "w"}, optional
    gravity : array_like, shape (3,)
        m/s², global axes.
    torque : float, optional
        N m about ``crank_axis``.
    crank_axis : array_like, shape (3,), optional

    Returns
    -------
    StaticDeflection
    """
    return StaticDeflection(mounts, axis, gravity, torque, crank_axis)


class _ModeObjective(Objective):
    """An objective on the grounded rigid-body modes of a design (the chassis held fixed)."""

    def __init__(self, mode: Any, frame: Any, crank_axis: Any) -> None:
        from .mounting import GLOBAL_NAMES, PRINCIPAL_NAMES, TRA_NAMES
        if isinstance(mode, str):
            self.mode: Any = mode
        else:
            self.mode = integer(mode, "mode")
            if not 0 <= self.mode < 6:
                raise InputError(f"mode: expected an index 0..5 (ascending frequency) or a DOF name, got {self.mode}")
        self.frame, self.crank_axis = frame, crank_axis
        if not isinstance(frame, str) or frame not in ("global", "principal", "tra"):
            raise InputError(f"frame: expected 'global', 'principal' or 'tra', got {frame!r}")
        if frame == "tra" and crank_axis is None:
            raise InputError("crank_axis: frame='tra' needs the crank axis (a direction (3,), global)")
        names = {"global": GLOBAL_NAMES, "principal": PRINCIPAL_NAMES, "tra": TRA_NAMES}[frame]
        if isinstance(self.mode, str) and self.mode not in names:
            raise InputError(f"mode: expected a DOF name of the {frame} frame ({', '.join(names)}), got {self.mode!r}")

    def _modes(self, space: Any, x: Any) -> Tuple[Any, int, int]:
        """The derivatives of the design's grounded modes, the mode's index and its DOF."""
        arr = space.check(x)
        d = space.mode_sensitivity(arr, frame=self.frame, crank_axis=self.crank_axis, repeated="mean")
        if isinstance(self.mode, str):
            if self.mode not in d.dof_names:
                raise InputError(f"mode: expected a DOF name of the {self.frame} frame ({', '.join(d.dof_names)}), "
                                 f"got {self.mode!r}")
            dof = d.dof_names.index(self.mode)
            r = int(np.argmax(d.energy[dof]))
        else:
            r = self.mode
            dof = int(np.argmax(d.energy[:, r]))
        return d, r, dof


class ModeFrequency(_ModeObjective):
    """A grounded rigid-body mode's frequency (Hz) (see :func:`mode_frequency`)."""

    def __init__(self, mode: Any, frame: str, crank_axis: Any) -> None:
        super().__init__(mode, frame, crank_axis)
        self.label = (f"frequency of the {self.mode} mode (Hz)" if isinstance(self.mode, str)
                      else f"frequency of mode {self.mode + 1} (Hz)")

    def evaluate(self, space: Any, x: Any, gradient: bool = True) -> Tuple[float, Gradient]:
        d, r, _ = self._modes(space, x)
        return _finite(float(d.frequencies[r]), d.d_frequencies[r].copy() if gradient else None, self.label)


def mode_frequency(mode: Any, frame: str = "global", crank_axis: Any = None) -> ModeFrequency:
    """The frequency (Hz) of one grounded rigid-body mode: ``mode`` an index (0-5, ascending
    frequency) or a DOF name of ``frame`` (``"roll"``, ``"bounce"``, ...: the mode with the
    largest kinetic energy in it). Its gradient is the eigenvalue derivative ``φᵀ dK φ``; where
    the mode's frequency is (nearly) repeated, and so not differentiable, the derivative of the
    cluster's mean ``ω²`` (an element of its generalised gradient), so that an optimiser can
    pass the point where a second mode comes to meet it.

    Parameters
    ----------
    mode : int or str
    frame : {"global", "principal", "tra"}
        The frame of the DOF names (and of the energy that picks the mode).
    crank_axis : array_like, shape (3,), optional
        For ``frame="tra"``.

    Returns
    -------
    ModeFrequency
    """
    return ModeFrequency(mode, frame, crank_axis)


class ModeWindow(_ModeObjective):
    """A penalty on a mode outside a frequency window (see :func:`mode_window`)."""

    def __init__(self, mode: Any, low: float, high: float, frame: str, crank_axis: Any) -> None:
        super().__init__(mode, frame, crank_axis)
        self.low, self.high = real_scalar(low, "low", nonnegative=True), real_scalar(high, "high")
        if not self.low < self.high:
            raise InputError(f"low, high: expected low < high in Hz, got ({self.low:g}, {self.high:g})")
        name = self.mode if isinstance(self.mode, str) else f"mode {self.mode + 1}"
        self.label = f"{name} outside {self.low:g}-{self.high:g} Hz (Hz²)"

    def evaluate(self, space: Any, x: Any, gradient: bool = True) -> Tuple[float, Gradient]:
        d, r, _ = self._modes(space, x)
        f = float(d.frequencies[r])
        below, above = max(0.0, self.low - f), max(0.0, f - self.high)
        grad = (2 * (above - below) * d.d_frequencies[r]) if gradient else None
        return _finite(below ** 2 + above ** 2, grad, self.label)


def mode_window(mode: Any, low: float, high: float, frame: str = "global", crank_axis: Any = None) -> ModeWindow:
    """``max(0, low − f)² + max(0, f − high)²`` (Hz²) for the grounded mode ``mode`` (as
    :func:`mode_frequency`): 0 inside the window, smooth at its edges; ``mode_window(...) <= 0``
    as a constraint keeps the mode inside (``Constraint(mode_frequency(mode), low, high)`` is the
    smooth form gradient optimisers prefer).

    Parameters
    ----------
    mode : int or str
        As :func:`mode_frequency`.
    low, high : float
        Hz.
    frame, crank_axis
        As :func:`mode_frequency`.

    Returns
    -------
    ModeWindow
    """
    return ModeWindow(mode, low, high, frame, crank_axis)


class ModeEnergy(_ModeObjective):
    """A grounded mode's kinetic-energy share in one DOF (percent) (see :func:`mode_energy`)."""

    def __init__(self, mode: Any, dof: Optional[str], frame: str, crank_axis: Any) -> None:
        super().__init__(mode, frame, crank_axis)
        self.dof = dof
        name = f"the {self.mode} mode" if isinstance(self.mode, str) else f"mode {self.mode + 1}"
        self.label = f"kinetic energy of {name} in {dof or 'its dominant DOF'} (%)"

    def evaluate(self, space: Any, x: Any, gradient: bool = True) -> Tuple[float, Gradient]:
        d, r, dof = self._modes(space, x)
        if self.dof is not None:
            if self.dof not in d.dof_names:
                raise InputError(f"dof: expected a DOF name of the {self.frame} frame ({', '.join(d.dof_names)}), "
                                 f"got {self.dof!r}")
            dof = d.dof_names.index(self.dof)
        if gradient and r in d.repeated:
            raise InputError(d.repeated[r])
        return _finite(float(d.energy[dof, r]), d.d_energy[dof, r].copy() if gradient else None, self.label)


def mode_energy(mode: Any, dof: Optional[str] = None, frame: str = "global", crank_axis: Any = None) -> ModeEnergy:
    """The percentage of a grounded mode's kinetic energy in one DOF of ``frame`` (default: the
    DOF the mode is named for, or its dominant one): ``mode_energy("roll") >= 80`` asks for a
    roll mode decoupled to 80 %. Its gradient is exact (the eigenvector derivatives over the
    other five modes); a mode of repeated frequency raises an InputError when its gradient is
    asked for (its shape is not unique; the other modes' are differentiated as usual).

    Parameters
    ----------
    mode : int or str
        As :func:`mode_frequency`.
    dof : str, optional
        A DOF name of ``frame``.
    frame, crank_axis
        As :func:`mode_frequency`.

    Returns
    -------
    ModeEnergy
    """
    return ModeEnergy(mode, dof, frame, crank_axis)


class Decoupling(Objective):
    """A penalty on poorly decoupled grounded modes (see :func:`decoupling`)."""

    def __init__(self, min_percent: float, modes: Any, frame: str, crank_axis: Any) -> None:
        self.min_percent = real_scalar(min_percent, "min_percent", nonnegative=True)
        if self.min_percent > 100:
            raise InputError(f"min_percent: expected at most 100, got {self.min_percent:g}")
        chosen = list(range(6)) if modes is None else (list(modes) if is_sequence(modes) else [modes])
        self.terms = [ModeEnergy(m, None, frame, crank_axis) for m in chosen]
        self.label = f"decoupling below {self.min_percent:g} % (%²)"

    def evaluate(self, space: Any, x: Any, gradient: bool = True) -> Tuple[float, Gradient]:
        total, grad = 0.0, (np.zeros(len(space)) if gradient else None)
        for term in self.terms:
            e, _ = term.evaluate(space, x, gradient=False)
            short = max(0.0, self.min_percent - e)
            total += short ** 2
            if grad is not None and short > 0:
                # Only a mode short of the bound has a gradient to give (a mode of repeated
                # frequency has none: ModeEnergy refuses it).
                grad -= 2 * short * term.evaluate(space, x, gradient=True)[1]
        return _finite(total, grad, self.label)


def decoupling(min_percent: float, modes: Any = None, frame: str = "global", crank_axis: Any = None) -> Decoupling:
    """``Σ_r max(0, min_percent − E_r)²`` (%²) over grounded modes ``modes`` (indices or DOF
    names, default all six), ``E_r`` the mode's kinetic-energy share in the DOF it is named for
    (or its dominant one): 0 when every mode is decoupled to ``min_percent``, so
    ``decoupling(80, ["roll", "bounce"]) <= 0`` is the usual constraint (``mode_energy(m) >= 80``
    per mode is the smooth form gradient optimisers prefer). Its gradient asks for the energy
    gradients of the modes short of ``min_percent`` only, so a mode of repeated frequency
    (whose energy has no gradient) is refused only when it is short.

    Parameters
    ----------
    min_percent : float
        0-100.
    modes : sequence of int or str, optional
    frame, crank_axis
        As :func:`mode_frequency`.

    Returns
    -------
    Decoupling
    """
    return Decoupling(min_percent, modes, frame, crank_axis)


class SpectralRadius(Objective):
    """The coupling strength ρ(D) over a band (see :func:`spectral_radius`)."""

    def __init__(self, band: Any, norm: str, frequencies: Any) -> None:
        self.norm = _choice(norm, NORMS, "norm")
        self.band, self.frequencies, _ = _band(band, frequencies)
        self.axis_label = "spectral radius ρ(D)"
        self.label = f"{self.norm} spectral radius ρ(D), {self.band[0]:g}-{self.band[1]:g} Hz"

    def response(self, space: Any, x: Any) -> np.ndarray:
        """ρ(D) of design ``x`` over the objective's frequencies (F,)."""
        return space.model(x).spectral_radius(self.frequencies)

    def spectrum(self, response: Any) -> np.ndarray:
        """What a design's figure plots over frequency: ρ(D) itself (F,), from :meth:`response`."""
        return np.asarray(response, dtype=np.float64)

    def evaluate(self, space: Any, x: Any, gradient: bool = True) -> Tuple[float, Gradient]:
        arr = space.check(x)
        if self.norm == "max":
            rho = self.response(space, arr)
            i = int(np.argmax(rho))
            grad = None
            if gradient:
                # The derivative at the peak frequency alone (a subgradient where the peak moves).
                grad = space.spectral_radius_sensitivity(arr, self.frequencies[i:i + 1])[1][0]
            return _finite(float(rho[i]), grad, self.label)
        if not gradient:
            rho = self.response(space, arr)
            return _finite(math.sqrt(float(np.mean(rho ** 2))), None, self.label)
        rho, drho = space.spectral_radius_sensitivity(arr, self.frequencies)
        value = math.sqrt(float(np.mean(rho ** 2)))
        grad = rho @ drho / (rho.size * value) if value > 0 else np.zeros(drho.shape[1])
        return _finite(value, grad, self.label)


def spectral_radius(band: Any, norm: str = "max", frequencies: Any = None) -> SpectralRadius:
    """ρ(D), the spectral radius of the coupling matrix, over a frequency band: how strongly the
    powertrain and the chassis couple (below 1 the Neumann series converges).

    ``"max"``: ``max_f ρ(f)`` over the band's frequencies, whose gradient is the one at the peak
    frequency (a subgradient where the peak moves); ``"rms"``: ``sqrt(mean_f ρ(f)²)``. The
    gradient is exact (:meth:`DesignSpace.spectral_radius_sensitivity`); a frequency where ρ is
    not differentiable (the largest eigenvalue modulus of AB shared by two eigenvalues) raises an
    :class:`InputError` naming it (with ``"max"``, only the peak frequency matters).
    ``spectral_radius((5, 60)) <= 0.8`` as a constraint keeps the coupling weak over the band.

    Parameters
    ----------
    band : (float, float)
        Hz.
    norm : {"max", "rms"}
    frequencies : array_like, optional
        Hz; the frequencies (those inside the band are used; the band must lie within them).
        Default: the band every :data:`BAND_STEP` Hz.
    """
    return SpectralRadius(band, norm, frequencies)


class ResponseFunction(_SweepObjective):
    """A user's function of a :class:`Response`, with a finite-difference gradient."""

    exact = False

    def __init__(self, function: Callable[[Any], float], frequencies: Any, powertrain_load: Any,
                 chassis_load: Any, outputs: Any, label: Optional[str]) -> None:
        if not callable(function):
            raise InputError(f"function: expected a callable taking a Response, got {type(function).__name__}")
        self.function = function
        self.frequencies = _frequencies(frequencies)
        if powertrain_load is None and chassis_load is None:
            raise InputError("powertrain_load, chassis_load: the response a function is given needs a load")
        self.powertrain_load, self.chassis_load = powertrain_load, chassis_load
        self.outputs = [dof_label(o, f"outputs[{i}]") for i, o in enumerate(outputs or ())]
        name = label or getattr(function, "__name__", "function")
        self.label = f"{name} (finite-difference gradient)"

    def _loads(self, space: Any) -> Tuple[Any, Any]:
        return self.powertrain_load, self.chassis_load

    def _scalar(self, space: Any, x: np.ndarray) -> float:
        value = self.function(self.response(space, x))
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise InputError(f"function: expected a real number from {self.label}, got {type(value).__name__}") from None
        if not math.isfinite(v):
            raise InputError(f"function: {self.label} returned {v!r} at x = {np.asarray(x).tolist()}")
        return v

    def evaluate(self, space: Any, x: Any, gradient: bool = True) -> Tuple[float, Gradient]:
        arr = space.check(x)
        value = self._scalar(space, arr)
        if not gradient:
            return value, None
        u = space.to_unit(arr)
        grad = np.zeros(arr.size)
        dxdu = space.unit_jacobian(arr)
        for p in range(arr.size):
            h = FINITE_DIFFERENCE_STEP
            up, um = u.copy(), u.copy()
            up[p] = min(1.0, u[p] + h)
            um[p] = max(0.0, u[p] - h)
            vp = self._scalar(space, space.from_unit(up))
            vm = self._scalar(space, space.from_unit(um))
            grad[p] = (vp - vm) / (up[p] - um[p]) / dxdu[p]
        return value, grad


def from_response(function: Callable[[Any], float], frequencies: Any, powertrain_load: Any = None,
                  chassis_load: Any = None, outputs: Sequence[Any] = (), label: Optional[str] = None) -> ResponseFunction:
    """An objective from a user's function of the design's :class:`Response` (a real number).

    Its gradient is by central finite differences in the space's normalised coordinates (step
    :data:`FINITE_DIFFERENCE_STEP`, one-sided at a bound): 2P extra sweeps, and ``exact`` is
    False, which the optimisation result reports. A function that returns NaN or infinity
    raises an :class:`InputError`.

    Parameters
    ----------
    function : callable
        ``function(response) -> float`` on the design's exact :class:`Response` (outputs only).
    frequencies : array_like, shape (F,)
        Hz.
    powertrain_load, chassis_load, outputs
        As :meth:`CoupledModel.frequency_response` (a load is needed).
    label : str, optional

    Returns
    -------
    ResponseFunction
    """
    return ResponseFunction(function, frequencies, powertrain_load, chassis_load, outputs, label)


__all__ = ["BAND_STEP", "BandLevel", "Constraint", "Decoupling", "FINITE_DIFFERENCE_STEP", "Maximum", "ModeEnergy",
           "ModeFrequency", "ModeWindow", "MountForce", "Objective", "ResponseFunction", "RunUpLevel", "SpectralRadius",
           "StaticDeflection", "Sum",
           "band_level", "decoupling", "from_response", "maximum", "mode_energy", "mode_frequency", "mode_window",
           "mount_force", "run_up_level", "spectral_radius", "static_deflection"]
