"""The design space of a mount system: variables, the designs they make, exact sensitivities."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any, List, Optional, Sequence, Tuple, Union

import numpy as np

from .errors import InputError
from ._validate import frequencies as _frequencies, integer, is_sequence, real_array
from .model import CoupledModel
from .mount import Mount
from .response import Response
from .table import Table

KINDS = ("stiffness", "damping", "loss_factor", "position", "rotation")
SCALES = ("linear", "log")
_LOCAL_AXES = {"u": 0, "v": 1, "w": 2}
_GLOBAL_AXES = {"x": 0, "y": 1, "z": 2}
_UNITS = {"stiffness": "N/m", "damping": "N s/m", "loss_factor": "", "position": "m", "rotation": "rad"}
#: A value may lie this far outside its bounds (relative to their width) and count as inside:
#: optimisers return bounds to round-off.
BOUNDS_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Variable:
    """One design variable of a :class:`DesignSpace`.

    Attributes
    ----------
    kind : str
        ``"stiffness"``, ``"damping"``, ``"loss_factor"``, ``"position"`` or ``"rotation"``.
    mounts : tuple of int
        The mounts it drives (linked: one value for all).
    axis : str or None
        Local ``"u"``, ``"v"``, ``"w"`` (None: all three) for rates; global ``"x"``, ``"y"``,
        ``"z"`` for positions and rotations.
    lower, upper : float
        Bounds, in the variable's unit.
    scale : str
        ``"linear"`` or ``"log"``: how an optimiser or a sampler spreads it between its bounds.
    name : str
    nominal : float
        Its value for the model's own mounts (``space.x0``).
    reference : float
        The value the driven properties are scaled against: a property is
        ``nominal property × value / reference`` (see :meth:`DesignSpace.add`).
    unit : str
        ``"N/m"``, ``"N s/m"``, ``"m"``, ``"rad"``, ``""`` (a loss factor), or ``"factor"`` (a
        dimensionless multiplier of a tabulated property).
    """

    kind: str
    mounts: Tuple[int, ...]
    axis: Optional[str]
    lower: float
    upper: float
    scale: str
    name: str
    nominal: float
    reference: float
    unit: str

    def axis_indices(self) -> Tuple[int, ...]:
        """The local axes (0, 1, 2 for u, v, w) a rate variable drives."""
        return (0, 1, 2) if self.axis is None else (_LOCAL_AXES[self.axis],)


class Sensitivity:
    """The response of a design and its exact derivatives with respect to the variables.

    Attributes
    ----------
    x : ndarray, shape (P,)
        The design.
    names : list of str
        The variables, in the order of the last axis.
    response : Response
        The exact response at ``x``.
    powertrain : ndarray, shape (F, 6, P), complex
        ``dQ^p/dx_p``: m (rad) per unit of each variable.
    outputs : ndarray, shape (F, k, P), complex
        Derivatives of the output displacements.
    mount_forces : ndarray, shape (F, Nm, 3, P), complex
        Derivatives of the mount forces on the chassis (global axes, N per unit).
    """

    def __init__(self, x: np.ndarray, names: List[str], response: Response, powertrain: np.ndarray,
                 outputs: np.ndarray, mount_forces: np.ndarray) -> None:
        self.x = x
        self.names = names
        self.response = response
        self.powertrain = powertrain
        self.outputs = outputs
        self.mount_forces = mount_forces

    def __repr__(self) -> str:
        f, k, p = self.outputs.shape
        return f"Sensitivity({f} frequencies, {k} outputs, {p} variables)"


@dataclass
class _DesignArrays:
    """How the variables move the mounts, as the core takes it (see ``DesignSpace._arrays``)."""

    stiffness: np.ndarray       # (R, P, Nm, 3): R = 1 or F
    damping: np.ndarray         # (R, P, Nm, 3)
    loss_factor: np.ndarray     # (R, P, Nm)
    offsets: np.ndarray         # (P, Nm, 3)
    spins: np.ndarray           # (P, Nm, 3)


class DesignSpace:
    """Design variables that map a vector x (P,) to a mount set of ``model``.

    Each variable drives one property of one or several mounts (linked: a symmetric pair shares
    one rate); :meth:`model` gives the :class:`CoupledModel` of a design cheaply, and
    :meth:`sensitivity` the exact derivatives of its response.

    Parameters
    ----------
    model : CoupledModel
        The nominal design: its mounts give ``x0``.

    Examples
    --------
    >>> import numpy as np, ptcoupling as ptc
    >>> rng = np.random.default_rng(0)
    >>> basis = ptc.ModalBasis(0.03 * rng.standard_normal((18, 2)), [12.0, 30.0], damping=0.02)
    >>> pt = ptc.Powertrain(1000.0, [0, 0, 0], np.diag([40.0, 60.0, 70.0]))
    >>> mounts = [ptc.Mount(p, 1e6, 1e3, node=i + 1) for i, p in enumerate(
    ...     [[0.5, 0.3, 0.0], [-0.5, 0.3, 0.0], [0.0, -0.4, 0.0]])]
    >>> space = ptc.DesignSpace(ptc.CoupledModel(pt, mounts, basis))
    >>> space.add("stiffness", [0, 1], axis="w", bounds=(2e5, 5e6), scale="log")
    0
    >>> space.add("position", 2, axis="x", bounds=(-0.05, 0.05))
    1
    >>> space.names, space.x0
    (['stiffness[0,1].w', 'position[2].x'], array([1000000.,       0.]))
    >>> s = space.sensitivity([2e6, 0.01], np.linspace(5, 40, 8), powertrain_load=[0, 0, 0, 200, 0, 0],
    ...                       outputs=[(2, 3)])
    >>> s.outputs.shape
    (8, 1, 2)
    """

    def __init__(self, model: CoupledModel) -> None:
        if not isinstance(model, CoupledModel):
            raise InputError(f"model: expected a ptcoupling.CoupledModel, got {type(model).__name__}")
        self._base = model
        self._variables: List[Variable] = []
        self._cache: Optional[Tuple[bytes, CoupledModel]] = None
        #: The grounded-mode derivatives of the last design the mode objectives asked for.
        self._mode_cache: Optional[Tuple[Any, Any]] = None

    # -- building the space ------------------------------------------------------------------
    def add(self, kind: str, mounts: Any, axis: Optional[str] = None, bounds: Any = None,
            scale: str = "linear", name: Optional[str] = None) -> int:
        """Adds a variable; returns its index in x.

        Parameters
        ----------
        kind : {"stiffness", "damping", "loss_factor", "position", "rotation"}
            - ``"stiffness"`` (N/m), ``"damping"`` (N s/m): the rate along the local ``axis``
              (``"u"``, ``"v"``, ``"w"``; None: all three scaled together);
            - ``"loss_factor"``: the mount's loss factor (one per mount: ``axis`` must be None);
            - ``"position"``: an offset (m, nominal 0) of the mount point along the global
              ``axis`` (``"x"``, ``"y"``, ``"z"``). The chassis node stays where it is, as in the
              mount model (the mount is a point spring between a powertrain point and a node);
            - ``"rotation"``: an angle (rad, nominal 0) about the global ``axis`` by which the
              mount's local axes turn (its position stays).
        mounts : int or sequence of int
            The mount(s) it drives; several are linked (one value for all).
        axis : str, optional
        bounds : (float, float)
            Lower and upper bound, in the variable's unit; rates and loss factors >= 0, and > 0
            with ``scale="log"``. The nominal value must lie inside.
        scale : {"linear", "log"}
            How an optimiser or a sampler spreads the variable between its bounds (log: evenly in
            its logarithm, for rates over decades).
        name : str, optional
            Default ``"kind[mounts].axis"``.

        Notes
        -----
        A rate or loss-factor variable scales the properties it drives: each becomes
        ``nominal × value / reference``, the reference being the nominal value of the first
        one driven, so linked mounts keep their ratios and the value reads in N/m (N s/m). A
        ``Table``-valued property is scaled the same way (its shape over frequency is kept),
        and the variable is then a dimensionless factor (nominal 1). Properties that are all 0
        are set to the value instead.
        """
        if not isinstance(kind, str) or kind not in KINDS:
            raise InputError(f"kind: expected one of {', '.join(KINDS)}, got {kind!r}")
        indices = self._mount_indices(mounts)
        if not isinstance(scale, str) or scale not in SCALES:
            raise InputError(f"scale: expected 'linear' or 'log', got {scale!r}")
        if kind in ("position", "rotation"):
            if axis not in _GLOBAL_AXES:
                raise InputError(f"axis: a {kind} variable needs a global axis 'x', 'y' or 'z', got {axis!r}")
        elif kind == "loss_factor":
            if axis is not None:
                raise InputError("axis: a mount has one loss factor for its three axes; pass axis=None")
        elif axis is not None and axis not in _LOCAL_AXES:
            raise InputError(f"axis: expected a local axis 'u', 'v', 'w' or None (all three), got {axis!r}")
        nominal, reference, unit = self._nominal(kind, indices, axis)
        if bounds is None:
            raise InputError("bounds: each variable needs (lower, upper) bounds")
        b = real_array(bounds, "bounds", (2,))
        lower, upper = float(b[0]), float(b[1])
        if not lower < upper:
            raise InputError(f"bounds: expected lower < upper, got ({lower:g}, {upper:g})")
        if kind in ("stiffness", "damping", "loss_factor") and lower < 0:
            raise InputError(f"bounds: a {kind} cannot be negative, got a lower bound of {lower:g}")
        if scale == "log" and not lower > 0:
            raise InputError(f"bounds: scale='log' needs a lower bound > 0, got {lower:g}")
        if not lower - BOUNDS_TOLERANCE * (upper - lower) <= nominal <= upper + BOUNDS_TOLERANCE * (upper - lower):
            raise InputError(f"bounds: the nominal value {nominal:g} {unit} is outside ({lower:g}, {upper:g})")
        label = name if name is not None else (f"{kind}[{','.join(map(str, indices))}]"
                                               + (f".{axis}" if axis is not None else ""))
        if not isinstance(label, str) or not label:
            raise InputError(f"name: expected a non-empty string, got {name!r}")
        if any(v.name == label for v in self._variables):
            raise InputError(f"name: a variable named {label!r} exists already")
        self._check_overlap(kind, indices, axis)
        self._variables.append(Variable(kind, indices, axis, lower, upper, scale, label, nominal, reference, unit))
        self._cache = self._mode_cache = None
        return len(self._variables) - 1

    def _mount_indices(self, mounts: Any) -> Tuple[int, ...]:
        nm = len(self._base.mounts)
        items = list(mounts) if is_sequence(mounts) else [mounts]
        if not items:
            raise InputError("mounts: at least one mount index is needed")
        out = []
        for j, item in enumerate(items):
            i = integer(item, f"mounts[{j}]" if is_sequence(mounts) else "mounts")
            if not 0 <= i < nm:
                raise InputError(f"mounts: the model has mounts 0..{nm - 1}, got {i}")
            if i in out:
                raise InputError(f"mounts: mount {i} is listed twice")
            out.append(i)
        return tuple(out)

    def _check_overlap(self, kind: str, indices: Tuple[int, ...], axis: Optional[str]) -> None:
        def cells(k: str, ms: Tuple[int, ...], a: Optional[str]) -> set:
            if k in ("stiffness", "damping"):
                axes = ("u", "v", "w") if a is None else (a,)
                return {(k, m, ax) for m in ms for ax in axes}
            if k == "rotation":
                return {(k, m) for m in ms}      # one rotation per mount: turns do not commute
            return {(k, m, a) for m in ms}
        new = cells(kind, indices, axis)
        for v in self._variables:
            if cells(v.kind, v.mounts, v.axis) & new:
                raise InputError(f"mounts: variable {v.name!r} drives the same {kind} already")

    def _nominal(self, kind: str, indices: Tuple[int, ...], axis: Optional[str]) -> Tuple[float, float, str]:
        if kind in ("position", "rotation"):
            return 0.0, 1.0, _UNITS[kind]
        props = [getattr(self._base.mounts[i], kind) for i in indices]
        if any(isinstance(p, Table) for p in props):
            return 1.0, 1.0, "factor"
        if kind == "loss_factor":
            values = [float(p) for p in props]
        else:
            cols = (0, 1, 2) if axis is None else (_LOCAL_AXES[axis],)
            values = [float(np.asarray(p)[c]) for p in props for c in cols]
        first = values[0]
        if any(v == 0.0 for v in values) and any(v != 0.0 for v in values):
            raise InputError(f"mounts: the {kind} values these mounts share a variable for are 0 and non-zero "
                             f"({values}); a linked variable scales them (a 0 would stay 0): link only all-zero "
                             f"or all-non-zero values")
        return first, (first if first != 0.0 else 0.0), _UNITS[kind]

    # -- the space ---------------------------------------------------------------------------
    @property
    def variables(self) -> List[Variable]:
        """The variables, in the order of x."""
        return list(self._variables)

    @property
    def size(self) -> int:
        """P, the number of variables."""
        return len(self._variables)

    def __len__(self) -> int:
        return len(self._variables)

    @property
    def names(self) -> List[str]:
        return [v.name for v in self._variables]

    @property
    def x0(self) -> np.ndarray:
        """The nominal design (P,): the values of the model's own mounts."""
        return np.array([v.nominal for v in self._variables], dtype=np.float64)

    @property
    def bounds(self) -> np.ndarray:
        """(P, 2): lower and upper bounds."""
        return np.array([[v.lower, v.upper] for v in self._variables], dtype=np.float64).reshape(-1, 2)

    @property
    def base_model(self) -> CoupledModel:
        """The nominal model the space was made from."""
        return self._base

    def check(self, x: Any, name: str = "x") -> np.ndarray:
        """``x`` as a float array (P,) inside the bounds, or an InputError naming the entry."""
        if not self._variables:
            raise InputError("space: no variables; add some with space.add(...)")
        return self._inside(real_array(x, name, (len(self._variables),)), name)

    def check_designs(self, designs: Any, name: str = "designs") -> np.ndarray:
        """``designs`` as a float array (D, P) inside the bounds, or an InputError naming the
        first design and variable outside them (as :meth:`check`, one design per row)."""
        if not self._variables:
            raise InputError("space: no variables; add some with space.add(...)")
        return self._inside(real_array(designs, name, (None, len(self._variables))), name)

    def _inside(self, arr: np.ndarray, name: str) -> np.ndarray:
        """``arr`` (..., P) clipped to the bounds, or an InputError naming the first entry
        outside them by more than :data:`BOUNDS_TOLERANCE` of their width."""
        lower, upper = self.bounds.T
        slack = BOUNDS_TOLERANCE * (upper - lower)
        outside = np.argwhere((arr < lower - slack) | (arr > upper + slack))
        if outside.size:
            index = tuple(int(i) for i in outside[0])
            v = self._variables[index[-1]]
            raise InputError(f"{name}[{', '.join(map(str, index))}] ({v.name}): {arr[index]:g} {v.unit} is outside "
                             f"the bounds ({v.lower:g}, {v.upper:g})")
        return np.clip(arr, lower, upper)

    def mounts(self, x: Any) -> List[Mount]:
        """The mounts of design ``x`` (new :class:`Mount` objects; the model's are unchanged)."""
        return self._mounts(self.check(x))

    def _mounts(self, x: np.ndarray) -> List[Mount]:
        out = [copy.copy(m) for m in self._base.mounts]
        for v, value in zip(self._variables, x):
            for i in v.mounts:
                m = out[i]
                if v.kind in ("stiffness", "damping"):
                    setattr(m, v.kind, _scaled_axes(getattr(m, v.kind), v.axis_indices(), value, v.reference))
                elif v.kind == "loss_factor":
                    m.loss_factor = _scaled_scalar(m.loss_factor, value, v.reference)
                elif v.kind == "position":
                    p = m.position.copy()
                    p[_GLOBAL_AXES[v.axis]] += value     # type: ignore[index]
                    m.position = p
                else:
                    m.axes = _rotation(_GLOBAL_AXES[v.axis], value) @ m.axes     # type: ignore[index]
        return out

    def model(self, x: Any) -> CoupledModel:
        """The coupled model of design ``x``.

        Cheap: the chassis rows at the mounts, the modes and the damping are the nominal
        model's; a design that changes only rates, damping or loss factors reuses the model's
        core as it is, one that moves or turns mounts rebuilds the mount geometry only. The
        last design's model is kept (objectives and constraints ask for the same x in turn).
        """
        arr = self.check(x)
        key = arr.tobytes()
        cached = self._cache          # one read: another thread may replace it (threaded searches)
        if cached is not None and cached[0] == key:
            return cached[1]
        model = self._base._with_mounts(self._mounts(arr))
        self._cache = (key, model)
        return model

    def _cache_clear(self) -> None:
        """Forgets the last design's model (benchmarks time the rebuild)."""
        self._cache = None

    def describe(self, x: Any = None) -> str:
        """A table of the variables: name, kind, mounts, axis, value, bounds, unit, scale."""
        values = self.x0 if x is None else self.check(x)
        head = ["variable", "kind", "mounts", "axis", "value", "lower", "upper", "unit", "scale"]
        rows = [[v.name, v.kind, ",".join(map(str, v.mounts)), v.axis or "-", f"{value:.6g}", f"{v.lower:.6g}",
                 f"{v.upper:.6g}", v.unit or "-", v.scale] for v, value in zip(self._variables, values)]
        widths = [max(len(r[c]) for r in [head] + rows) for c in range(len(head))]
        lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in [head] + rows]
        return "\n".join(lines)

    # -- normalised coordinates of the optimisers and samplers -------------------------------
    def to_unit(self, x: Any) -> np.ndarray:
        """x mapped to [0, 1]^P: linearly between the bounds, or in the logarithm (``scale="log"``)."""
        arr = self.check(x)
        b = self.bounds
        log = np.array([v.scale == "log" for v in self._variables])
        u = (arr - b[:, 0]) / (b[:, 1] - b[:, 0])
        with np.errstate(divide="ignore", invalid="ignore"):
            ul = np.log(arr / b[:, 0]) / np.log(b[:, 1] / b[:, 0])
        return np.where(log, ul, u)

    def from_unit(self, u: Any) -> np.ndarray:
        """The inverse of :meth:`to_unit`; ``u`` (P,) or, for many designs, (D, P) is clipped to
        [0, 1]."""
        pv = len(self._variables)
        arr = real_array(u, "u")
        if arr.ndim not in (1, 2) or arr.shape[-1] != pv:
            raise InputError(f"u: expected shape ({pv},) or (D, {pv}), got {arr.shape}")
        arr = np.clip(arr, 0.0, 1.0)
        b = self.bounds
        log = np.array([v.scale == "log" for v in self._variables])
        with np.errstate(divide="ignore", invalid="ignore"):
            xl = b[:, 0] * (b[:, 1] / b[:, 0]) ** arr
        x = np.where(log, xl, b[:, 0] + arr * (b[:, 1] - b[:, 0]))
        return np.clip(x, b[:, 0], b[:, 1])

    def unit_jacobian(self, x: Any) -> np.ndarray:
        """dx/du (P,) at x, the chain rule from x to the normalised coordinates."""
        arr = self.check(x)
        b = self.bounds
        log = np.array([v.scale == "log" for v in self._variables])
        with np.errstate(divide="ignore", invalid="ignore"):
            dl = arr * np.log(b[:, 1] / b[:, 0])
        return np.where(log, dl, b[:, 1] - b[:, 0])

    # -- many designs at once ----------------------------------------------------------------
    def evaluate(self, designs: Any, frequencies: Any, powertrain_load: Any = None, chassis_load: Any = None,
                 outputs: Sequence[Tuple[int, int]] = (), method: str = "exact", metrics: Any = (),
                 keep: Sequence[str] = ("powertrain", "outputs", "mount_forces")) -> Any:
        """The responses of D designs in one call of the core.

        The designs' mount properties (and geometry, when variables move or turn mounts) are
        formed for all designs at once; the core sweeps every design over the same frequencies
        and loads, in parallel over designs and frequencies, reusing the chassis rows, modes and
        damping: no Python runs per design, and the result equals a loop of
        ``space.model(x).frequency_response(...)`` to round-off.

        Parameters
        ----------
        designs : array_like, shape (D, P)
            One design per row, in the variables' units, inside the bounds.
        frequencies : array_like, shape (F,)
            Hz, >= 0.
        powertrain_load : array_like, shape (6,) or (F, 6), complex, optional
            At the CG, global axes (N, N m), as :meth:`CoupledModel.frequency_response`.
        chassis_load : mapping, optional
            ``{(node, component): amplitude}`` (N, N m), as :meth:`CoupledModel.frequency_response`.
        outputs : sequence of (node, component)
            Chassis DOFs whose displacement is kept.
        method : {"exact", "second_order", "diagonal"}
        metrics : sequence of Objective, optional
            Scalar values per design (:mod:`ptcoupling.objectives`): band, force and run-up levels
            (and their sums and maxima) are batched like the response, each over its own
            frequencies and loads; mode, static-deflection, ρ(D) and user-function objectives are
            evaluated design by design.
        keep : sequence of {"powertrain", "outputs", "mount_forces"}
            Which response arrays to return (each D × F × ...); ``()`` keeps only the metrics,
            for memory.

        Returns
        -------
        DesignSweep
            ``powertrain`` (D, F, 6), ``outputs`` (D, F, k), ``mount_forces`` (D, F, Nm, 3) (None
            where not kept) and ``metrics`` (D, m).

        Raises
        ------
        InputError
            Bad arguments; a design outside the bounds (named by its row and variable).
        SingularSystemError
            A design's system is singular at some frequency (the message names the design).
        """
        from .batch import evaluate
        return evaluate(self, designs, frequencies, powertrain_load, chassis_load, outputs, method, metrics, keep)

    def _on_model(self, model: CoupledModel) -> "DesignSpace":
        """The same variables on another model of the same mounts (a sweep's worker gets the
        model on the chassis rows it needs only)."""
        new = copy.copy(self)
        new._base = model
        new._cache = None
        new._mode_cache = None
        return new

    # -- derivatives -------------------------------------------------------------------------
    def _arrays(self, x: np.ndarray, f: np.ndarray) -> _DesignArrays:
        """The derivatives of the mounts' local properties, offsets and axes with respect to
        each variable: (R, P, Nm, 3) rate derivatives with R = F when a driven property is a
        Table (it depends on frequency), else 1."""
        nm, pv = len(self._base.mounts), len(self._variables)
        tabulated = any(isinstance(getattr(self._base.mounts[i], v.kind), Table)
                        for v in self._variables if v.kind in ("stiffness", "damping", "loss_factor")
                        for i in v.mounts)
        rows = f.size if tabulated else 1
        out = _DesignArrays(np.zeros((rows, pv, nm, 3)), np.zeros((rows, pv, nm, 3)), np.zeros((rows, pv, nm)),
                            np.zeros((pv, nm, 3)), np.zeros((pv, nm, 3)))
        at = f if tabulated else f[:1]
        for p, v in enumerate(self._variables):
            for i in v.mounts:
                nominal = self._base.mounts[i]
                if v.kind in ("stiffness", "damping"):
                    prop = getattr(nominal, v.kind)
                    values = (np.broadcast_to(_per_axis_values(prop, at), (rows, 3)) if isinstance(prop, Table)
                              else np.broadcast_to(prop, (rows, 3)))
                    target = out.stiffness if v.kind == "stiffness" else out.damping
                    for d in v.axis_indices():
                        target[:, p, i, d] = values[:, d] / v.reference if v.reference != 0 else 1.0
                elif v.kind == "loss_factor":
                    prop = nominal.loss_factor
                    values = prop(at) if isinstance(prop, Table) else np.full(rows, float(prop))
                    out.loss_factor[:, p, i] = values / v.reference if v.reference != 0 else 1.0
                elif v.kind == "position":
                    out.offsets[p, i, _GLOBAL_AXES[v.axis]] = 1.0      # type: ignore[index]
                else:
                    out.spins[p, i, _GLOBAL_AXES[v.axis]] = 1.0        # type: ignore[index]
        return out

    def _mount_arguments(self, model: CoupledModel, f: np.ndarray, x: np.ndarray) -> Tuple[np.ndarray, ...]:
        """The mounts' properties at ``f`` and the design derivatives, as the core's design
        kernels take them: stiffness, damping, loss factor, then their derivatives (R·P, Nm, 3),
        (R·P, Nm, 3), (R·P, Nm), and the offset and axis-rate derivatives (P, Nm, 3)."""
        stiffness, damping, loss = model._mount_arrays(f)
        arrays = self._arrays(x, f)
        pv, nm = len(self._variables), len(model.mounts)
        return (stiffness, damping, loss, arrays.stiffness.reshape(-1, nm, 3), arrays.damping.reshape(-1, nm, 3),
                arrays.loss_factor.reshape(-1, nm), arrays.offsets.reshape(pv, nm, 3), arrays.spins.reshape(pv, nm, 3))

    def _core_arguments(self, model: CoupledModel, f: np.ndarray, x: np.ndarray, powertrain_load: Any,
                        chassis_load: Any, outputs: Any) -> Tuple[Tuple[Any, ...], List[Tuple[int, int]]]:
        fp = model._powertrain_load(powertrain_load, f.size)
        load_rows, load_amps = model._chassis_load(chassis_load, f.size)
        out_rows, labels = model._output_rows(outputs)
        mounts = self._mount_arguments(model, f, x)
        args = (model.chassis.shapes, out_rows, load_rows, f, *mounts[:3], np.ascontiguousarray(fp), load_amps,
                *mounts[3:])
        return args, labels

    def sensitivity(self, x: Any, frequencies: Any, powertrain_load: Any = None, chassis_load: Any = None,
                    outputs: Sequence[Tuple[int, int]] = (), method: str = "exact") -> Sensitivity:
        """The response of design ``x`` and its exact derivatives with respect to every variable.

        Direct differentiation of eq. 25 in the core: one factorisation per frequency and the
        responses to the 6 + 3Nm unit loads at the CG and the mounts' nodes, which every
        variable's right-hand side combines (the cost does not grow with P beyond a few
        products per variable). Not finite differences.

        Parameters
        ----------
        x : array_like, shape (P,)
        frequencies : array_like, shape (F,)
            Hz.
        powertrain_load, chassis_load, outputs
            As :meth:`CoupledModel.frequency_response` (one load case).
        method : {"exact"}
            Derivatives are of the exact solution.

        Returns
        -------
        Sensitivity
            ``response`` and the derivatives ``powertrain`` (F, 6, P), ``outputs`` (F, k, P),
            ``mount_forces`` (F, Nm, 3, P) (complex; per unit of each variable).

        Raises
        ------
        InputError
            Bad arguments, x outside the bounds.
        SingularSystemError
            The coupled system is singular at some frequency.
        """
        if method != "exact":
            raise InputError(f"method: sensitivities are of the exact solution; expected 'exact', got {method!r}")
        arr = self.check(x)
        model = self.model(arr)
        f = _frequencies(frequencies)
        response = model.frequency_response(f, powertrain_load=powertrain_load, chassis_load=chassis_load,
                                            outputs=outputs, modal=False)
        args, labels = self._core_arguments(model, f, arr, powertrain_load, chassis_load, outputs)
        dpt, dy, dforces = self._call(model, f, args, model._core.sensitivity)
        pv, nm = len(self._variables), len(model.mounts)
        return Sensitivity(arr, self.names, response, dpt.reshape(f.size, 6, pv), dy.reshape(f.size, len(labels), pv),
                           dforces.reshape(f.size, nm, 3, pv))

    def _mode_arrays(self, x: np.ndarray, what: str) -> _DesignArrays:
        """The design derivatives at 0 Hz for the mode sensitivities, which take a stiffness
        derivative that is the same at every frequency: a variable that scales a tabulated
        stiffness is refused."""
        for v in self._variables:
            if v.kind == "stiffness" and any(isinstance(self._base.mounts[i].stiffness, Table) for i in v.mounts):
                raise InputError(f"{what}: variable {v.name!r} scales a tabulated stiffness; the mode sensitivities "
                                 f"differentiate constant stiffness only")
        return self._arrays(x, np.zeros(1))

    def mode_sensitivity(self, x: Any, frame: Any = "global", crank_axis: Any = None,
                         repeated: str = "raise") -> Any:
        """The grounded rigid-body modes of design ``x`` and their exact derivatives.

        Eigenvalue derivatives ``d(ω²) = φᵀ dK φ`` and eigenvector derivatives over the other
        five modes (exact for the 6-DOF system), through the kinetic-energy distribution.

        Parameters
        ----------
        x : array_like, shape (P,)
        frame, crank_axis
            As :func:`ptcoupling.mounting.grounded_modes`.
        repeated : {"raise", "mean"}, default "raise"
            Modes of (nearly) repeated frequency: an InputError, or (``"mean"``, what the mode
            objectives use) the derivative of the cluster's mean ``ω²`` for their frequencies
            and NaN shape and energy derivatives, the modes named in ``repeated`` (see
            :func:`ptcoupling._mode_derivatives.grounded_mode_derivatives`).

        Returns
        -------
        GroundedModeDerivatives
            ``frequencies`` (6,) Hz, ``d_frequencies`` (6, P), ``energy`` (6 DOF, 6 modes) %,
            ``d_energy`` (6, 6, P), as :func:`ptcoupling.mounting.grounded_modes` in ``frame``.

        Raises
        ------
        InputError
            Repeated frequencies with ``repeated="raise"`` (their shapes are not unique), a
            tabulated stiffness scaled by a variable.
        """
        from ._mode_derivatives import grounded_mode_derivatives
        arr = self.check(x)
        if repeated not in ("raise", "mean"):
            raise InputError(f"repeated: expected 'raise' or 'mean', got {repeated!r}")
        # The mode objectives and constraints of one design share its eigen-solution.
        axis = None if crank_axis is None else np.asarray(crank_axis, dtype=float).tobytes()
        key = (arr.tobytes(), repr(frame) if isinstance(frame, str) else np.asarray(frame, dtype=float).tobytes(), axis)
        cached = self._mode_cache
        if cached is not None and cached[0] == key:
            result = cached[1]
        else:
            a = self._mode_arrays(arr, "mode_sensitivity")
            result = grounded_mode_derivatives(self._base.powertrain, self._mounts(arr), a.stiffness[0], a.offsets,
                                               a.spins, frame=frame, crank_axis=crank_axis, repeated="mean")
            self._mode_cache = (key, result)
        if repeated == "raise" and result.repeated:
            raise InputError(next(iter(result.repeated.values())))
        return result

    def coupled_mode_sensitivity(self, x: Any, count: Optional[int] = None,
                                 max_frequency: Optional[float] = None) -> Any:
        """The undamped coupled modes of design ``x`` (powertrain on the flexible chassis,
        :meth:`CoupledModel.coupled_modes`) and the exact derivatives of their frequencies,
        ``d(ω²) = xᵀ dK x`` for mass-normalised shapes.

        Returns
        -------
        CoupledModeDerivatives
            ``frequencies`` (m,) Hz and ``d_frequencies`` (m, P) Hz per unit of each variable.
        """
        from ._mode_derivatives import coupled_mode_derivatives
        arr = self.check(x)
        a = self._mode_arrays(arr, "coupled_mode_sensitivity")
        return coupled_mode_derivatives(self.model(arr), a.stiffness[0], a.offsets, a.spins, count=count,
                                        max_frequency=max_frequency)

    def attach_outputs(self) -> List[Tuple[int, int]]:
        """The DOFs (node, 1-3) of every mount's chassis node, mount by mount: appended to a
        forward sweep's outputs, they give the interface displacements a gradient needs."""
        return [(m.node, c) for m in self._base.mounts for c in (1, 2, 3)]     # type: ignore[misc]

    def _gradient(self, x: np.ndarray, frequencies: np.ndarray, forward: Response, outputs: int,
                  weight_powertrain: Optional[np.ndarray] = None, weight_outputs: Optional[np.ndarray] = None,
                  weight_forces: Optional[np.ndarray] = None) -> np.ndarray:
        """dJ/dx (P,) for a real J with ``dJ = Re Σ_f gᵀ dX``, g on the CG motion (F, 6), the first
        ``outputs`` outputs of ``forward`` (F, k) and the mount forces (F, Nm, 3).

        ``forward`` is the design's exact response with :meth:`attach_outputs` after its first
        ``outputs`` outputs. The adjoint solution is one more sweep, with the load that g puts on
        the CG, the outputs and (through ``f = K (T Q − u)``) the mounts; the core contracts the
        two solutions with each variable's load."""
        model = self.model(x)
        f = frequencies
        nm = len(model.mounts)
        labels = forward.output_labels[:outputs]
        attach = self.attach_outputs()
        if forward.output_labels[outputs:outputs + 3 * nm] != attach:
            raise InputError("forward: expected the attachment DOFs after the objective's outputs")
        c_pt = np.zeros((f.size, 6), dtype=complex)
        if weight_powertrain is not None:
            c_pt += weight_powertrain
        loads: dict = {}

        def add(key: Tuple[int, int], amplitude: np.ndarray) -> None:
            loads[key] = loads.get(key, 0) + amplitude
        if weight_outputs is not None:
            for r, key in enumerate(labels):
                add(key, weight_outputs[:, r])
        g_f = None
        if weight_forces is not None:
            g_f = np.ascontiguousarray(np.asarray(weight_forces, dtype=complex).reshape(f.size, nm, 3))
            for i, m in enumerate(model.mounts):
                kg = np.einsum("fab,fb->fa", m.complex_stiffness(f), g_f[:, i])       # k_i symmetric
                c_pt[:, :3] += kg
                c_pt[:, 3:] += np.cross(model._offsets[i], kg)
                for d in range(3):
                    add((m.node, d + 1), -kg[:, d])
        adjoint = model.frequency_response(f, powertrain_load=c_pt, chassis_load=loads or None, outputs=attach,
                                           modal=False)
        args = (f, *self._mount_arguments(model, f, x), np.ascontiguousarray(forward.powertrain),
                np.ascontiguousarray(forward.outputs[:, outputs:outputs + 3 * nm]),
                np.ascontiguousarray(adjoint.powertrain), np.ascontiguousarray(adjoint.outputs),
                np.zeros((0, 3 * nm), dtype=complex) if g_f is None else g_f.reshape(f.size, 3 * nm))
        return model._core.gradient(*args)

    def spectral_radius_sensitivity(self, x: Any, frequencies: Any) -> Tuple[np.ndarray, np.ndarray]:
        """ρ(D) of design ``x`` and its exact derivatives with respect to every variable.

        ``ρ(D)² = |λ|``, λ the eigenvalue of the 6×6 product AB of largest modulus (as
        :meth:`CoupledModel.spectral_radius`); the core differentiates AB exactly (the mount
        blocks, Z^p and the chassis receptance at the mounts, resonance included) and takes
        ``dλ = wᵀ d(AB) v / wᵀ v`` with the right and left eigenvectors v, w of λ, so
        ``dρ = Re(conj(λ) dλ) / (2 |λ| ρ)``: one evaluation per frequency for all the variables.
        Not finite differences.

        Parameters
        ----------
        x : array_like, shape (P,)
        frequencies : array_like, shape (F,)
            Hz.

        Returns
        -------
        rho : ndarray, shape (F,)
            ρ(D) at each frequency.
        drho : ndarray, shape (F, P)
            ``dρ/dx_p``, per unit of each variable.

        Raises
        ------
        InputError
            Bad arguments, x outside the bounds, or a frequency where ρ is not differentiable:
            there the largest modulus belongs to two eigenvalues of AB (ρ is the larger of two
            moduli that cross, or ρ = 0), and the error names those frequencies.
        SingularSystemError
            Z^p or the grounded chassis is singular at some frequency.
        """
        arr = self.check(x)
        model = self.model(arr)
        f = _frequencies(frequencies)
        pv = len(self._variables)
        args = self._mount_arguments(model, f, arr)
        rho, drho = model._solve(f, *args[:3], model._core.spectral_radius_sensitivity, f, *args)
        drho = drho.reshape(f.size, pv)
        bad = ~np.isfinite(drho).all(axis=1)
        if bad.any():
            listed = ", ".join(f"{v:g}" for v in f[bad][:10]) + (", ..." if bad.sum() > 10 else "")
            raise InputError(f"frequencies: rho(D) is not differentiable at {bad.sum()} of them ({listed} Hz): the "
                             f"largest modulus of the eigenvalues of AB is shared by two eigenvalues there (rho is the "
                             f"larger of two moduli that cross, or 0); leave those frequencies out")
        return rho, drho

    @staticmethod
    def _call(model: CoupledModel, f: np.ndarray, args: Tuple[Any, ...], kernel: Any) -> Any:
        stiffness, damping, loss = args[4], args[5], args[6]
        return model._solve(f, stiffness, damping, loss, kernel, *args)

    def __repr__(self) -> str:
        return f"DesignSpace({len(self._variables)} variables: {', '.join(self.names)})"


def _per_axis_values(prop: Table, f: np.ndarray) -> np.ndarray:
    v = prop(f)
    return np.repeat(v[:, None], 3, axis=1) if v.ndim == 1 else v


def _scaled_axes(prop: Union[np.ndarray, Table], axes: Tuple[int, ...], value: float,
                 reference: float) -> Union[np.ndarray, Table]:
    """A per-axis property with the columns ``axes`` set by a variable (see DesignSpace.add)."""
    if isinstance(prop, Table):
        values = prop.values if prop.values.ndim == 2 else np.repeat(prop.values[:, None], 3, axis=1)
        values = values.copy()
        for d in axes:
            values[:, d] *= value / reference
        return Table(prop.frequencies_hz, values)
    out = np.array(prop, dtype=np.float64)
    for d in axes:
        out[d] = out[d] * value / reference if reference != 0 else value
    return out


def _scaled_scalar(prop: Union[float, Table], value: float, reference: float) -> Union[float, Table]:
    if isinstance(prop, Table):
        return Table(prop.frequencies_hz, prop.values * (value / reference))
    return float(prop) * value / reference if reference != 0 else float(value)


def _rotation(axis: int, angle: float) -> np.ndarray:
    """The rotation by ``angle`` (rad) about global axis ``axis`` (right-hand rule)."""
    c, s = math.cos(angle), math.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


__all__ = ["DesignSpace", "Sensitivity", "Variable"]
