"""Many designs of a :class:`~ptcoupling.DesignSpace` in one call of the core.

:func:`evaluate` (also ``DesignSpace.evaluate``) sends D designs to the Rust core at once:
their mount properties (and geometry, for moved or turned mounts) are formed here with numpy,
for all designs together, and the core sweeps them all, in parallel over designs and
frequencies, reusing what does not depend on the mounts. :mod:`ptcoupling.sweep` splits a large
set of designs into chunks of such calls, in process or on a Dask cluster.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, List, Optional, Sequence, Tuple

import numpy as np

from .errors import InputError
from ._validate import frequencies as _frequencies, is_sequence
from .model import NEUMANN_MAX_TERMS, NEUMANN_TOLERANCE, CoupledModel
from .objectives import Maximum, Objective, Sum, _SweepObjective

#: The arrays a batched evaluation can keep, each (D, F, ...).
KEEP = ("powertrain", "outputs", "mount_forces")
#: The methods a batched evaluation takes (the Neumann series needs its convergence flags per
#: frequency: use a model's ``frequency_response`` for it).
BATCH_METHODS = ("exact", "second_order", "diagonal")


@dataclass
class DesignSweep:
    """The responses of D designs over F frequencies (:meth:`DesignSpace.evaluate`).

    Attributes
    ----------
    designs : ndarray (D, P)
        The designs, in the variables' units.
    names : list of str
        The P variables' names.
    frequencies : ndarray (F,)
        Hz.
    output_labels : list of (node, component)
        The k outputs.
    powertrain : ndarray (D, F, 6) complex or None
        CG motion (m, rad), when kept.
    outputs : ndarray (D, F, k) complex or None
        Displacement at the outputs (m or rad), when kept.
    mount_forces : ndarray (D, F, Nm, 3) complex or None
        Force of each mount on the chassis, global axes (N), when kept.
    metrics : ndarray (D, m)
        The value of each metric (objective) for each design, in its unit.
    metric_labels : list of str
    method : str
    """

    designs: np.ndarray
    names: List[str]
    frequencies: np.ndarray
    output_labels: List[Tuple[int, int]]
    powertrain: Optional[np.ndarray]
    outputs: Optional[np.ndarray]
    mount_forces: Optional[np.ndarray]
    metrics: np.ndarray
    metric_labels: List[str] = field(default_factory=list)
    method: str = "exact"

    def __len__(self) -> int:
        return int(self.designs.shape[0])

    def __repr__(self) -> str:
        kept = [k for k in KEEP if getattr(self, k) is not None]
        return (f"DesignSweep({len(self)} designs × {self.frequencies.size} frequencies, method={self.method!r}, "
                f"kept: {', '.join(kept) or 'none'}; {len(self.metric_labels)} metrics)")


def design_arrays(space: Any, designs: np.ndarray, f: np.ndarray) -> Tuple[np.ndarray, ...]:
    """The core's arrays for designs (D, P) at frequencies f: stiffness and damping (D·R, Nm, 3),
    loss factors (D·R, Nm) with R = F when a mount property is tabulated (else 1), and the
    mount offsets (D·Nm, 3) and axes (D·Nm, 3, 3), empty when no variable moves or turns a mount.

    The same mapping as ``space.mounts(x)``, for all designs at once: a driven property is its
    nominal value times ``value / reference`` (or the value, for a zero reference), a position
    is added to the mount point, a rotation turns the local axes about a global axis.
    """
    model: CoupledModel = space.base_model
    d, nm = designs.shape[0], len(model.mounts)
    stiffness, damping, loss = model._mount_arrays(f)
    rows = stiffness.shape[0]
    k = np.repeat(stiffness[None], d, axis=0)
    c = np.repeat(damping[None], d, axis=0)
    eta = np.repeat(loss[None], d, axis=0)
    offsets = axes = None
    for p, v in enumerate(space.variables):
        value = designs[:, p]
        factor = value / v.reference if v.reference != 0 else None
        for i in v.mounts:
            if v.kind in ("stiffness", "damping"):
                target = k if v.kind == "stiffness" else c
                for a in v.axis_indices():
                    target[:, :, i, a] = (target[:, :, i, a] * factor[:, None] if factor is not None
                                          else value[:, None])
            elif v.kind == "loss_factor":
                eta[:, :, i] = eta[:, :, i] * factor[:, None] if factor is not None else value[:, None]
            else:
                if offsets is None:
                    offsets = np.repeat(model._offsets[None], d, axis=0)
                    axes = np.repeat(model._axes[None], d, axis=0)
                g = "xyz".index(v.axis)
                if v.kind == "position":
                    offsets[:, i, g] += value
                else:
                    axes[:, i] = _rotations(g, value) @ axes[:, i]      # type: ignore[index]
    shape = (d * rows, nm)
    geometry = ((np.zeros((0, 3)), np.zeros((0, 3, 3))) if offsets is None else
                (np.ascontiguousarray(offsets.reshape(d * nm, 3)),
                 np.ascontiguousarray(axes.reshape(d * nm, 3, 3))))   # type: ignore[union-attr]
    return (np.ascontiguousarray(k.reshape(shape + (3,))), np.ascontiguousarray(c.reshape(shape + (3,))),
            np.ascontiguousarray(eta.reshape(shape)), *geometry)


def _rotations(axis: int, angles: np.ndarray) -> np.ndarray:
    """(D, 3, 3) rotations by ``angles`` (rad) about global axis ``axis`` (right-hand rule)."""
    c, s = np.cos(angles), np.sin(angles)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.repeat(np.eye(3)[None], angles.size, axis=0)
    r[:, i, i], r[:, i, j], r[:, j, i], r[:, j, j] = c, -s, s, c
    return r


def _responses(space: Any, designs: np.ndarray, f: np.ndarray, powertrain_load: Any, chassis_load: Any,
               outputs: Any, method: str, keep: Sequence[str]) -> Tuple[Any, ...]:
    """The core's responses (D, F, 6), (D, F, k), (D, F, Nm, 3), None where not kept."""
    model: CoupledModel = space.base_model
    d, nf, nm = designs.shape[0], f.size, len(model.mounts)
    fp = model._powertrain_load(powertrain_load, nf)
    load_rows, load_amps = model._chassis_load(chassis_load, nf)
    out_rows, labels = model._output_rows(outputs)
    arrays = design_arrays(space, designs, f)
    pt, out, forces = model._core.design_responses(
        model.chassis.shapes, out_rows, load_rows, f, d, *arrays, np.ascontiguousarray(fp), load_amps,
        method, None, NEUMANN_TOLERANCE, NEUMANN_MAX_TERMS, "powertrain" in keep, "outputs" in keep,
        "mount_forces" in keep)
    return (pt.reshape(d, nf, 6) if "powertrain" in keep else None,
            out.reshape(d, nf, len(labels)) if "outputs" in keep else None,
            forces.reshape(d, nf, nm, 3) if "mount_forces" in keep else None, labels)


def _metric_list(metrics: Any) -> List[Objective]:
    if metrics is None:
        return []
    if isinstance(metrics, Objective):
        metrics = [metrics]
    if not is_sequence(metrics):
        raise InputError("metrics: expected a sequence of objectives (ptcoupling.objectives)")
    for i, m in enumerate(metrics):
        if not isinstance(m, Objective):
            raise InputError(f"metrics[{i}]: expected an objective (ptcoupling.objectives), got {type(m).__name__}")
    return list(metrics)


def _batched(objective: Objective) -> bool:
    """Whether the objective's value comes from a sweep the core can batch over designs."""
    if isinstance(objective, Sum):
        return all(_batched(o) for _, o in objective.terms)
    if isinstance(objective, Maximum):
        return all(_batched(o) for o in objective.objectives)
    return (isinstance(objective, _SweepObjective)
            and type(objective)._amplitudes is not _SweepObjective._amplitudes)


def metric_values(space: Any, designs: np.ndarray, metrics: Sequence[Objective], swept: Any = None) -> np.ndarray:
    """(D, m): each metric's value for each design. Band, force and run-up levels (and their
    sums and maxima) come from one batched sweep of all designs per metric, or from ``swept``
    (the call's own sweep: frequencies, loads, output labels, outputs, mount forces) when the
    metric asks for those same frequencies and loads; the others (modes, static deflection,
    ρ(D), a user's function) are evaluated design by design."""
    out = np.empty((designs.shape[0], len(metrics)))
    for j, m in enumerate(metrics):
        out[:, j] = _values(space, designs, m, swept)
    return out


def _reuse(sweep: Any, space: Any, swept: Any) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """The outputs and forces of ``swept`` as the metric ``sweep`` wants them, if it has them."""
    if swept is None:
        return None
    f, powertrain_load, chassis_load, labels, outputs, forces, method = swept
    if method != "exact":          # the objectives are levels of the exact response
        return None
    pl, cl = sweep._loads(space)
    if not (np.array_equal(sweep.frequencies, f) and pl is powertrain_load and cl is chassis_load):
        return None
    if sweep.needs_forces and forces is None:
        return None
    if outputs is None or not all(tuple(o) in labels for o in sweep.outputs):
        return None
    columns = [labels.index(tuple(o)) for o in sweep.outputs]
    return outputs[:, :, columns], forces


def _values(space: Any, designs: np.ndarray, objective: Objective, swept: Any = None) -> np.ndarray:
    if isinstance(objective, Sum) and _batched(objective):
        return sum(w * _values(space, designs, o, swept) for w, o in objective.terms)  # type: ignore[return-value]
    if isinstance(objective, Maximum) and _batched(objective):
        return np.max([_values(space, designs, o, swept) for o in objective.objectives], axis=0)
    if _batched(objective):
        sweep: Any = objective
        reused = _reuse(sweep, space, swept)
        if reused is not None:
            return sweep.values(*reused)
        powertrain_load, chassis_load = sweep._loads(space)
        keep = ("outputs", "mount_forces") if sweep.needs_forces else ("outputs",)
        _, outputs, forces, _ = _responses(space, designs, sweep.frequencies, powertrain_load, chassis_load,
                                           sweep.outputs, "exact", keep)
        return sweep.values(outputs, forces)
    return np.array([objective.evaluate(space, x, gradient=False)[0] for x in designs])


def evaluate(space: Any, designs: Any, frequencies: Any, powertrain_load: Any = None,
             chassis_load: Any = None, outputs: Sequence[Tuple[int, int]] = (), method: str = "exact",
             metrics: Any = (), keep: Sequence[str] = KEEP) -> DesignSweep:
    """The responses of many designs in one call of the core (see ``DesignSpace.evaluate``)."""
    x = space.check_designs(designs)
    f = _frequencies(frequencies)
    if not isinstance(method, str) or method not in BATCH_METHODS:
        raise InputError(f"method: expected one of {', '.join(BATCH_METHODS)}, got {method!r} (the Neumann "
                         f"series reports its convergence per frequency: use model.frequency_response)")
    if method == "diagonal" and not space.base_model.chassis.is_diagonal_damping:
        raise InputError("method: 'diagonal' (eq. 40) needs a diagonal modal damping; the basis has a full damping_matrix")
    keep = _keep(keep)
    objectives = _metric_list(metrics)
    labels = space.base_model._output_rows(outputs)[1]
    pt = out = forces = None
    # The call's sweep also gives the mount forces a metric on its frequencies and loads needs
    # (the core computes them anyway; only keeping them costs).
    probe = (f, powertrain_load, chassis_load, [tuple(label) for label in labels], np.zeros((0, 0, len(labels))),
             np.zeros(0), method)
    solve = tuple(k for k in KEEP if k in keep or (k == "mount_forces" and "outputs" in keep and any(
        _reuse_wants_forces(m, space, probe) for m in objectives)))
    if x.shape[0] and keep:
        pt, out, forces, labels = _responses(space, x, f, powertrain_load, chassis_load, outputs, method, solve)
    elif keep:          # no design: empty arrays of the kept shapes
        nm = len(space.base_model.mounts)
        empty = {"powertrain": (0, f.size, 6), "outputs": (0, f.size, len(labels)), "mount_forces": (0, f.size, nm, 3)}
        pt, out, forces = (np.zeros(empty[k], dtype=complex) if k in keep else None for k in KEEP)
    swept = (f, powertrain_load, chassis_load, [tuple(label) for label in labels], out, forces, method)
    values = metric_values(space, x, objectives, swept)
    return DesignSweep(designs=x, names=space.names, frequencies=f, output_labels=labels, powertrain=pt,
                       outputs=out, mount_forces=forces if "mount_forces" in keep else None, metrics=values,
                       metric_labels=[m.label for m in objectives], method=method)


def _reuse_wants_forces(objective: Objective, space: Any, probe: Any) -> bool:
    """Whether ``objective`` (or a term of it) would reuse the call's sweep and needs its forces."""
    if isinstance(objective, Sum):
        return any(_reuse_wants_forces(o, space, probe) for _, o in objective.terms)
    if isinstance(objective, Maximum):
        return any(_reuse_wants_forces(o, space, probe) for o in objective.objectives)
    return (_batched(objective) and getattr(objective, "needs_forces", False)
            and _reuse(objective, space, probe) is not None)


def _keep(keep: Any) -> Tuple[str, ...]:
    if isinstance(keep, str) or not is_sequence(keep):
        raise InputError(f"keep: expected a sequence of {', '.join(KEEP)}, got {keep!r}")
    for k in keep:
        if k not in KEEP:
            raise InputError(f"keep: expected names among {', '.join(KEEP)}, got {k!r}")
    return tuple(k for k in KEEP if k in keep)


__all__ = ["BATCH_METHODS", "DesignSweep", "KEEP", "design_arrays", "evaluate", "metric_values"]
