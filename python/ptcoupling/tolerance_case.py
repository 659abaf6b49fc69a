"""A case file's tolerance study (``[sweep]``): the ``[[design.variables]]`` scattered about the
case's own mounts, each design swept for the ``[objective]`` and for the objective's output over
its band; the envelope, the share within a limit, the variables' ranking, the report section and
the design table it writes."""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from . import objectives as ob
from . import sweep as _sweep
from ._files import write_bytes_atomically
from .case import Case, CaseError
from .errors import InputError

#: The percentiles of the envelope and of the metric's table.
PERCENTILES = (5.0, 50.0, 95.0)


@dataclass
class ToleranceStudy:
    """The result of a case's ``[sweep]``."""

    dataset: Any                      # xarray.Dataset of ptcoupling.sweep.run
    envelope: Any                     # xarray.DataArray (percentile, frequency)
    nominal: np.ndarray               # the nominal design's level over the frequencies
    nominal_metric: float
    ranking: List[Tuple[str, float]]
    share: Optional[float]
    limit: Optional[float]
    output_label: str
    metric_label: str
    quantity: str
    description: str


def run_tolerance(case: Case, prepared: Any, progress: Any = True, client: Any = None,
                  store: Any = None) -> ToleranceStudy:
    """Runs ``case.sweep`` on a prepared design (``design_case.prepare_design``)."""
    settings = case.sweep
    assert settings is not None
    space, objective = prepared.space, prepared.objective
    if not isinstance(objective, ob.BandLevel):
        raise CaseError("sweep: the tolerance study's envelope is an output's level over a band: it needs a "
                        f"band_level [objective], not {objective.label!r}")
    nominal = space.x0
    try:
        if settings.generator == "monte_carlo":
            designs = _sweep.monte_carlo(space, nominal, settings.tolerance, settings.samples, settings.seed,
                                         settings.distribution)
            description = (f"{settings.samples} designs, each variable {settings.distribution} about the case's mounts "
                           f"(±{_percent(settings.tolerance)} %" + (", 3 standard deviations)"
                                                                   if settings.distribution == "normal" else ", uniform)"))
        elif settings.generator == "grid":
            designs = _sweep.grid(space, settings.levels)
            description = (f"{designs.shape[0]} designs, a grid of {settings.levels} values per variable between "
                           f"the bounds")
        elif settings.generator == "latin_hypercube":
            designs = _sweep.latin_hypercube(space, settings.samples, settings.seed)
            description = f"{settings.samples} designs, a Latin hypercube between the variables' bounds"
        else:
            designs = _sweep.sobol(space, settings.samples, settings.seed)
            description = f"{settings.samples} designs, a scrambled Sobol' sequence between the variables' bounds"
        f = objective.frequencies
        powertrain_load, chassis_load = objective._loads(space)
        ds = _sweep.run(space, designs, f, powertrain_load=powertrain_load, chassis_load=chassis_load,
                        outputs=[objective.output], metrics=[objective] + list(prepared.metrics),
                        client=client, store=store,
                        chunk=settings.chunk, progress=progress, keep=("outputs",))
    except InputError as err:
        if isinstance(err, CaseError):
            raise
        raise CaseError(f"sweep: {err}") from None
    label = f"{objective.output[0]}:{objective.output[1]}"
    quantity = objective.quantity
    envelope = _sweep.envelope(ds, label, quantity, PERCENTILES)
    k = int(case.design.objective.get("output", 0) or 0) if case.design is not None else 0
    names = prepared.output_names
    envelope.name = f"{objective.axis_label} at {names[k] if k < len(names) else label}"
    # The nominal design's level over the band and its metric, from one sweep.
    ref = objective.response(space, nominal)
    level = objective.spectrum(ref)
    nominal_metric = float(objective.values(ref.outputs[None], ref.mount_forces[None])[0])
    share = None if settings.limit is None else _sweep.share_within(ds, settings.limit, metric=0)
    return ToleranceStudy(ds, envelope, level, nominal_metric, _sweep.ranking(ds, 0), share,
                          settings.limit, label, objective.label, quantity, description)


def _percent(tolerance: Any) -> str:
    values = np.atleast_1d(np.asarray(tolerance, dtype=float))
    return f"{values[0]:g}" if np.all(values == values[0]) else f"{values.min():g}-{values.max():g}"


def tolerance_tables(study: ToleranceStudy, output_name: str) -> List[Tuple[str, List[str], List[List[Any]]]]:
    """The report's tables: each metric's spread (the objective first), and the variables'
    ranking for the objective."""
    values = np.asarray(study.dataset["metrics"].values)
    labels = [str(v) for v in study.dataset["metric"].values]
    rows = []
    for j, label in enumerate(labels):
        p = np.percentile(values[:, j], PERCENTILES)
        nominal = f"{study.nominal_metric:.4g}" if j == 0 else "-"
        rows.append([label, nominal] + [f"{v:.4g}" for v in p] + [f"{values[:, j].min():.4g}",
                                                                   f"{values[:, j].max():.4g}"])
    a = study.dataset.attrs
    head = ["metric", "nominal design"] + [f"P{q:g}" for q in PERCENTILES] + ["min", "max"]
    tables = [(f"The metrics over the designs ({study.description}; {a['designs']} designs in {a['seconds']:.1f} s, "
               f"{a['designs_per_second']:.0f} designs/s, {a['where']})", head, rows)]
    if study.share is not None:
        tables.append((f"The share of designs within the limit of {study.metric_label}",
                       ["limit", "share"], [[f"{study.limit:g}", f"{100 * study.share:.1f} %"]]))
    ranking = [[name, f"{rho:+.3f}"] for name, rho in study.ranking]
    tables.append((f"Variables ranked by their influence on {study.metric_label} (Spearman's rank correlation)",
                   ["variable", "rank correlation"], ranking))
    return tables


def write_tolerance_files(study: ToleranceStudy, out: Path) -> Dict[str, Path]:
    """``tolerance_designs.csv``: one row per design, its variables' values and the metrics (the
    objective first)."""
    ds = study.dataset
    names = [str(v) for v in ds["variable"].values]
    table = np.asarray(ds["design_table"].values)
    metrics = np.asarray(ds["metrics"].values)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["design"] + names + [str(v) for v in ds["metric"].values])
    for d in range(table.shape[0]):
        w.writerow([d] + [f"{v:.12g}" for v in table[d]] + [f"{v:.12g}" for v in metrics[d]])
    path = out / "tolerance_designs.csv"
    write_bytes_atomically(path, buf.getvalue().encode("utf-8"))
    return {"tolerance_designs": path}


__all__ = ["PERCENTILES", "ToleranceStudy", "run_tolerance", "tolerance_tables", "write_tolerance_files"]
