"""A case file's mount optimisation: the design space, objective and constraints of its
``[design]``, ``[objective]`` and ``[[constraints]]`` sections, the run, and what it writes (the
optimised case file, the history, the report section)."""

from __future__ import annotations

import copy
import csv
import dataclasses
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Sequence, Tuple

import numpy as np

from . import objectives as ob
from ._files import write_bytes_atomically
from .case import Case, CaseError, DesignSettings
from .design import DesignSpace
from .errors import InputError
from .model import CoupledModel
from .mount import Mount
from .optimization import DesignResult, optimize
from .table import Table


@dataclass
class DesignStudy:
    """The optimisation of a study: its result and the names it reports."""

    result: DesignResult
    output_names: List[str]
    mount_names: List[str]


def _mount_index(ref: Any, mounts: Sequence[Mount], field: str) -> int:
    if isinstance(ref, str):
        names = [m.name for m in mounts]
        if ref not in names:
            raise CaseError(f"{field}: no mount named {ref!r}; the mounts are {', '.join(repr(n) for n in names)}")
        return names.index(ref)
    if not 0 <= ref < len(mounts):
        raise CaseError(f"{field}: mount index {ref} is out of range 0..{len(mounts) - 1}")
    return int(ref)


def _objective(fields: Dict[str, Any], model: CoupledModel, case: Case, f: np.ndarray, load: Any,
               outputs: List[Tuple[int, int]], engine: Any, names: Sequence[str] = ()) -> ob.Objective:
    path = fields["path"]
    kind = fields["kind"]
    chassis_load = case.chassis_load or None
    try:
        if kind in ("band_level", "run_up_level"):
            k = fields["output"]
            if k >= len(outputs):
                raise CaseError(f"{path}.output: output index {k} is out of range 0..{len(outputs) - 1}")
        if kind == "band_level":
            return ob.band_level(outputs[k], fields["band"], fields["quantity"], fields["norm"], frequencies=f,
                                 powertrain_load=load, chassis_load=chassis_load,
                                 name=names[k] if k < len(names) else None)
        if kind == "mount_force":
            mounts = None if fields["mounts"] is None else [
                _mount_index(r, model.mounts, f"{path}.mounts") for r in fields["mounts"]]
            return ob.mount_force(fields["band"], mounts, fields["norm"], frequencies=f, powertrain_load=load,
                                  chassis_load=chassis_load)
        if kind == "spectral_radius":
            return ob.spectral_radius(fields["band"], fields["norm"], frequencies=f)
        if kind == "run_up_level":
            run = case.run_up
            return ob.run_up_level(engine, run.rpm, run.orders, outputs[k], fields["quantity"], fields["norm"],
                                   name=names[k] if k < len(names) else None)
        axis = case.mounting.crank_axis if case.mounting is not None else None
        if kind == "mode_frequency":
            return ob.mode_frequency(fields["mode"], fields["frame"], axis)
        if kind == "mode_energy":
            return ob.mode_energy(fields["mode"], fields["dof"], fields["frame"], axis)
        if kind == "static_deflection":
            m = case.mounting
            mounts = None if fields["mounts"] is None else [
                _mount_index(r, model.mounts, f"{path}.mounts") for r in fields["mounts"]]
            return ob.static_deflection(mounts, fields["axis"], gravity=m.gravity if m is not None else (0.0, 0.0, -9.81),
                                        torque=m.static_torque if m is not None else None,
                                        crank_axis=m.crank_axis if m is not None and m.static_torque is not None
                                        else None)
    except InputError as err:
        if isinstance(err, CaseError):
            raise
        raise CaseError(f"{path}: {err}") from None
    raise CaseError(f"{path}.kind: {kind!r} is not an objective")


def _constraints(fields: Dict[str, Any], model: CoupledModel, case: Case, f: np.ndarray, load: Any,
                 outputs: List[Tuple[int, int]], engine: Any, names: Sequence[str] = ()) -> List[ob.Constraint]:
    """A case constraint as smooth constraints: a mode window as ``low <= f_mode <= high``,
    decoupling as ``energy share >= min_percent`` per mode (gradient optimisers need their
    constraints' gradients non-zero at the boundary, which the penalty forms are not)."""
    kind = fields["kind"]
    axis = case.mounting.crank_axis if case.mounting is not None else None
    try:
        if kind == "mode_window":
            return [ob.Constraint(ob.mode_frequency(fields["mode"], fields["frame"], axis), fields["low"], fields["high"])]
        if kind == "decoupling":
            modes = fields["modes"] if fields["modes"] is not None else list(range(6))
            return [ob.mode_energy(m, None, fields["frame"], axis) >= fields["min_percent"] for m in modes]
    except InputError as err:
        if isinstance(err, CaseError):
            raise
        raise CaseError(f"{fields['path']}: {err}") from None
    objective = _objective(fields, model, case, f, load, outputs, engine, names)
    return [ob.Constraint(objective, fields["lower"], fields["upper"])]


def design_space(settings: DesignSettings, model: CoupledModel) -> Tuple[DesignSpace, np.ndarray]:
    """The design space of ``[[design.variables]]`` on ``model`` and the start design."""
    space = DesignSpace(model)
    start = []
    for i, v in enumerate(settings.variables):
        path = f"design.variables[{i}]"
        mounts = [_mount_index(r, model.mounts, f"{path}.mounts") for r in v.mounts]
        try:
            space.add(v.kind, mounts, axis=v.axis, bounds=v.bounds, scale=v.scale, name=v.name)
        except InputError as err:
            raise CaseError(f"{path}: {err}") from None
        start.append(space.x0[-1] if v.start is None else v.start)
    x0 = np.array(start, dtype=float)
    try:
        space.check(x0, "start")
    except InputError as err:
        raise CaseError(f"design.variables: {err}") from None
    return space, x0


@dataclass
class PreparedDesign:
    """A case's design space, start, objective and constraints, built on the study's model
    (before its sweeps, so that a wrong output, mount or mode name stops the run at once)."""

    space: DesignSpace
    x0: np.ndarray
    objective: ob.Objective
    constraints: List[ob.Constraint]
    output_names: List[str]
    #: The ``[[sweep.metrics]]`` of a tolerance study.
    metrics: List[ob.Objective] = dataclasses.field(default_factory=list)


def prepare_design(case: Case, model: CoupledModel, f: np.ndarray, load: Any, outputs: List[Tuple[int, int]],
                   output_names: List[str], engine: Any) -> PreparedDesign:
    """The optimisation of ``case`` on ``model`` (the full basis), checked, not yet run: the
    objective and constraints are evaluated once at the start design."""
    settings = case.design
    assert settings is not None
    space, x0 = design_space(settings, model)
    objective = _objective(settings.objective, model, case, f, load, outputs, engine, output_names)
    constraints = []
    for i, fields in enumerate(settings.constraints):
        for c in _constraints(fields, model, case, f, load, outputs, engine, output_names):
            try:
                c.objective.evaluate(space, x0, gradient=False)
            except InputError as err:
                raise CaseError(f"constraints[{i}]: {err}") from None
            constraints.append(c)
    try:
        objective.evaluate(space, x0, gradient=False)
    except InputError as err:
        raise CaseError(f"objective: {err}") from None
    metrics = []
    for i, fields in enumerate(case.sweep.metrics if case.sweep is not None else []):
        metric = _objective(fields, model, case, f, load, outputs, engine, output_names)
        try:
            metric.evaluate(space, space.x0, gradient=False)
        except InputError as err:
            raise CaseError(f"sweep.metrics[{i}]: {err}") from None
        metrics.append(metric)
    return PreparedDesign(space, x0, objective, constraints, output_names, metrics)


def run_design(case: Case, prepared: PreparedDesign) -> DesignStudy:
    """Runs a prepared optimisation."""
    settings = case.design
    assert settings is not None
    options: Dict[str, Any] = {"maxiter": settings.max_iterations}
    if settings.method == "differential_evolution" and settings.seed is not None:
        options["seed"] = settings.seed
    try:
        result = optimize(prepared.space, prepared.objective, prepared.constraints, x0=prepared.x0,
                          method=settings.method, options=options)
    except InputError as err:
        raise CaseError(f"design: {err}") from None
    model = prepared.space.base_model
    names = [m.name or f"mount {i + 1}" for i, m in enumerate(model.mounts)]
    return DesignStudy(result, prepared.output_names, names)


def design_tables(study: DesignStudy) -> List[Tuple[str, List[str], List[List[Any]]]]:
    """The report's tables: the variables before and after, the objective and constraints."""
    r = study.result
    variables = [[v.name, v.kind, ", ".join(study.mount_names[i] for i in v.mounts), v.axis or "-", float(a),
                  float(b), f"{v.lower:g} to {v.upper:g}", v.unit or "-"]
                 for v, a, b in zip(r.space.variables, r.x0, r.x)]
    values = [["objective: " + r.objective.label, float(r.objective_before), float(r.objective_after), "minimised"]]
    for c, before, after in zip(r.constraints, r.constraints_before, r.constraints_after):
        state = "met" if c.violation(after) <= r.tolerance else f"violated by {c.violation(after):.3g}"
        values.append(["constraint: " + c.label, float(before), float(after), state])
    summary = [[r.method, "success" if r.success else "failed", r.message, r.evaluations, r.gradient_evaluations,
                "exact" if r.exact_gradient else "finite differences", f"{r.time:.2f} s"]]
    return [
        ("Design variables: start and optimum", ["variable", "kind", "mounts", "axis", "start", "optimum", "bounds",
                                                 "unit"], variables),
        ("Objective and constraints", ["quantity", "start", "optimum", "status"], values),
        ("Optimiser", ["method", "outcome", "message", "model evaluations", "gradient calls", "gradients", "time"],
         summary),
    ]


def history_csv(result: DesignResult) -> str:
    """Every evaluation: its index, the variables, the objective and the constraint values."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["evaluation"] + result.space.names + [f"objective: {result.objective.label}"]
               + [f"constraint: {c.label}" for c in result.constraints] + ["gradient"])
    for i, e in enumerate(result.history):
        w.writerow([i + 1] + [repr(float(v)) for v in e.x] + [repr(float(e.objective))]
                   + [repr(float(v)) for v in e.constraints] + [int(e.gradient)])
    return buf.getvalue()


def _property(value: Any) -> Any:
    if isinstance(value, Table):
        return {"frequencies": value.frequencies_hz.tolist(), "values": value.values.tolist()}
    arr = np.asarray(value, dtype=float)
    return float(arr) if arr.ndim == 0 else arr.tolist()


def optimised_case_text(case: Case, mounts: Sequence[Mount], result: DesignResult) -> str:
    """The case file with the optimum's mounts, runnable as it is: the ``[[mounts]]`` written out in
    full, the design sections left out (the case describes the optimised design; a ``[sweep]``
    too, which varies the design's variables), and file paths made absolute (the file is
    written elsewhere)."""
    import tomli_w

    data = copy.deepcopy(case.raw)
    for key in ("design", "objective", "constraints", "sweep"):
        data.pop(key, None)
    base = case.path.resolve().parent if case.path is not None and case.path.suffix else Path.cwd()
    src = data.get("chassis", {}).get("source")
    if isinstance(src, str) and not src.startswith("example:"):
        p = Path(src).expanduser()
        data["chassis"]["source"] = str(p if p.is_absolute() else (base / p).resolve())
    pressure = data.get("engine", {}).get("pressure", {})
    if isinstance(pressure, dict) and isinstance(pressure.get("file"), str):
        p = Path(pressure["file"]).expanduser()
        pressure["file"] = str(p if p.is_absolute() else (base / p).resolve())
    rows = []
    for m in mounts:
        row: Dict[str, Any] = {}
        if m.name:
            row["name"] = m.name
        row.update({"position": m.position.tolist(), "node": int(m.node), "stiffness": _property(m.stiffness),
                    "damping": _property(m.damping), "loss_factor": _property(m.loss_factor),
                    "axes": m.axes.tolist()})
        rows.append(row)
    data["mounts"] = rows
    head = (f"# The optimum of {case.path.name if case.path else case.title}: {result.objective.label} "
            f"{result.objective_before:.6g} -> {result.objective_after:.6g} ({result.method}, "
            f"{'success' if result.success else 'not converged'}).\n"
            f"# Written by ptcoupling; run it with `ptcoupling run` like any case file.\n")
    return head + tomli_w.dumps(data)


def write_design_files(study: DesignStudy, case: Case, out: Path) -> Dict[str, Path]:
    """``optimized_case.toml``, ``design_history.csv`` and ``design.txt`` in ``out``."""
    r = study.result
    files = {
        "optimized_case": (out / "optimized_case.toml", optimised_case_text(case, r.mounts, r)),
        "design_history": (out / "design_history.csv", history_csv(r)),
        "design_summary": (out / "design.txt", r.describe() + "\n"),
    }
    written = {}
    for key, (path, text) in files.items():
        write_bytes_atomically(path, text.encode("utf-8"))
        written[key] = path
    return written


__all__ = ["DesignStudy", "PreparedDesign", "design_space", "design_tables", "history_csv", "optimised_case_text",
           "prepare_design", "run_design", "write_design_files"]
