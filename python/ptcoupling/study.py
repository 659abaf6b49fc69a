"""Run a case (:mod:`ptcoupling.case`): the sweeps, the agreement between methods, the files.

:func:`run_case` loads the chassis basis, condenses it when the case asks, runs the exact
solution on the full basis (the reference) and each requested method on the condensed one,
computes ρ(D) on both, optionally checks against the full FE solution, and writes into the
output folder:

- ``results.npz``: frequencies, ρ, and every method's outputs, powertrain motion and mount
  forces (complex arrays, no pickle);
- ``outputs.csv``, ``spectral_radius.csv``, ``mount_forces.csv``: plain tables for other tools;
- ``responses/<name>.npz``: each :class:`Response` (``Response.load``), and ``response.uff``
  (dataset 58b spectra of the outputs) of the reference;
- ``fig4_spectral_radius.png``, ``fig5_response.png``, ``fig6_diagonal.png``,
  ``mount_forces.png``, ``powertrain.png``, and ``report.html`` with all of them;
- with a ``[mounting]`` section: ``rigid_body_modes.csv`` (the grounded modes, their energy
  distribution and the coupled modes they match), ``mount_energy.png``,
  ``mount_frequencies.png``, ``mount_layout.png``, and the report's "Mount system" section;
- with a ``[run_up]`` section: ``run_up.npz`` (:meth:`ptcoupling.RunUp.load`),
  ``order_cuts.csv``, ``run_up_order_cuts.png``, ``run_up_colormap.png``, ``campbell.png``
  and the report's "Run-up" section.

Every warning raised during the run (a file reader's :class:`~ptcoupling.io.NonSIUnitsWarning`,
the :class:`~ptcoupling.ConvergenceWarning` of a Neumann series, numpy's, matplotlib's, ...)
is recorded, whatever the caller's warning filters: each distinct one (category and message)
is one of the report's notes and of :attr:`StudyResult.notes`, and is issued again to the
caller, once, when the run ends.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import re
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Iterator, List, Optional, Tuple

import numpy as np

from . import _progress
from ._files import replaced_atomically, write_bytes_atomically, write_text_atomically
from .accuracy import RHO_COMPARED_ABOVE, accuracy_budget
from .errors import DivergenceError, InputError, SingularSystemError
from .basis import ModalBasis
from . import mounting
from .case import Case, CaseError, MountingSettings
from .io.op2 import NonSIUnitsWarning
from .model import CoupledModel
from .response import Response

UNITS = {"displacement": ("m", "rad"), "velocity": ("m/s", "rad/s"), "acceleration": ("m/s²", "rad/s²")}


@dataclass
class MountSystem:
    """The mount-system analysis of a case's ``[mounting]`` section (see :mod:`ptcoupling.mounting`)."""

    settings: MountingSettings
    grounded: mounting.RigidBodyModes
    coupled: mounting.CoupledModes            # on the full basis, up to twice the top grounded mode
    elastic_centre: np.ndarray                # m, global
    static: mounting.StaticDeflection
    torque_roll_axis: Optional[np.ndarray] = None
    tra_residual: Optional[float] = None

    def geometry_rows(self, cg: np.ndarray) -> List[List[Any]]:
        """(quantity, value) rows: the elastic centre, the TRA and their distances."""
        ec = self.elastic_centre
        rows: List[List[Any]] = [["elastic centre (m)", _vector_text(ec)],
                                 ["distance elastic centre - CG (m)", float(np.linalg.norm(ec - cg))]]
        if self.torque_roll_axis is not None:
            a = self.torque_roll_axis
            rows += [["crank axis (global)", _vector_text(self.settings.crank_axis / np.linalg.norm(self.settings.crank_axis))],
                     ["torque roll axis through the CG (global)", _vector_text(a)],
                     ["angle TRA - crank axis (deg)",
                      float(np.degrees(np.arccos(np.clip(a @ self.settings.crank_axis / np.linalg.norm(self.settings.crank_axis), -1, 1))))],
                     ["distance elastic centre - TRA line (m)", float(np.linalg.norm(np.cross(ec - cg, a)))],
                     ["TRA residual ‖Kx − μMx‖ / ‖Kx‖", float(self.tra_residual)]]
        return rows


def _vector_text(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"


def _mount_system(settings: MountingSettings, powertrain: Any, mounts: List[Any], model: CoupledModel) -> MountSystem:
    try:
        grounded = mounting.grounded_modes(powertrain, mounts, frame=settings.frame, crank_axis=settings.crank_axis)
        coupled = model.coupled_modes(max_frequency=2.0 * float(grounded.frequencies.max()))
        static = mounting.static_deflection(powertrain, mounts, gravity=settings.gravity, torque=settings.static_torque,
                                            crank_axis=settings.crank_axis, limits=settings.deflection_limit)
        centre = mounting.elastic_centre(mounts)
        tra = residual = None
        if settings.crank_axis is not None:
            tra = mounting.torque_roll_axis(powertrain, settings.crank_axis)
            residual = mounting.tra_residual(powertrain, mounts, settings.crank_axis)
    except InputError as err:
        raise CaseError(f"mounting: {err}") from None
    return MountSystem(settings=settings, grounded=grounded, coupled=coupled, elastic_centre=centre, static=static,
                       torque_roll_axis=tra, tra_residual=residual)


def _run_up(case: Case, example: Any, model: CoupledModel, outputs: List[Tuple[int, int]]) -> Tuple[Any, Any]:
    """The run-up of ``[run_up]`` on the full basis and its Campbell diagram (the undamped coupled
    modes up to the highest order's frequency)."""
    settings = case.run_up
    engine = case.engine if case.engine is not None else getattr(example, "engine", None)
    try:
        run = model.run_up(engine, settings.rpm, settings.orders, outputs=outputs, method=settings.method,
                           quantity=case.quantity)
        diagram = run.campbell()
    except InputError as err:
        raise CaseError(f"run_up: {err}") from None
    return run, diagram


def run_up_tables(run: Any, diagram: Any, output_name: str, quantity: str) -> List[Tuple[str, List[str], List[List[Any]]]]:
    """The report's run-up tables: the dominant orders of the first output, the critical speeds."""
    unit = UNITS[quantity][0]
    peaks = []
    for o in run.orders:
        cut = run.order_cut(o, 0, quantity)
        i = int(np.argmax(cut))
        peaks.append((float(cut[i]), float(o), float(run.rpm[i]), float(run.frequencies[i, list(run.orders).index(o)])))
    peaks.sort(reverse=True)
    dominant = [[o, level, speed, freq] for level, o, speed, freq in peaks[:8]]
    critical = [[float(o), float(fr), float(speed)] for o, fr, speed in diagram.critical[:30]]
    return [
        (f"{output_name}: the orders of highest level over the run-up (RMS {quantity}, {unit}).",
         ["order", f"max level ({unit})", "at rpm", "frequency (Hz)"], dominant),
        ("Critical speeds inside the run-up: an order's frequency equal to a coupled natural frequency "
         "(undamped, full basis), by speed" + (" (the first 30)" if diagram.critical.shape[0] > 30 else "") + ".",
         ["order", "natural frequency (Hz)", "rpm"], critical),
    ]


def mount_system_tables(system: MountSystem, cg: np.ndarray, mount_names: List[str]
                        ) -> List[Tuple[str, List[str], List[List[Any]]]]:
    """The report's mount-system tables: (caption, header, rows) each."""
    g, match = system.grounded, system.coupled.grounded_match
    modes = [[r + 1, float(g.frequencies[r]), g.dominant[r], float(g.decoupling[r]),
              float(match.frequencies[r]), float(match.shift[r]), float(match.mac[r]),
              float(system.coupled.powertrain_energy[match.mode[r]])] for r in range(6)]
    header, ked = g.table()
    ked = [[row[0], row[1], row[2]] + row[4:] for row in ked]
    st = system.static
    static = []
    for i, name in enumerate(mount_names):
        row: List[Any] = [name] + [float(x * 1e3) for x in st.mount_deflections[i]] + [float(x) for x in st.mount_forces[i]]
        if st.exceeds is not None:
            row.append("exceeds" if st.exceeds[i].any() else "ok")
        static.append(row)
    static_header = ["mount", "δu (mm)", "δv (mm)", "δw (mm)", "Fu (N)", "Fv (N)", "Fw (N)"]
    if st.exceeds is not None:
        static_header.append(f"limit {system.settings.deflection_limit * 1e3:g} mm")
    torque = system.settings.static_torque
    return [
        ("Rigid-body modes on a grounded chassis and the coupled modes (flexible chassis, full basis) they match "
         "by mass-weighted MAC on the powertrain DOF.",
         ["mode", "grounded (Hz)", "dominant", "decoupling (%)", "coupled (Hz)", "shift (Hz)", "MAC",
          "powertrain energy share"], modes),
        (f"Kinetic energy distribution (%) of the grounded modes, {g.frame_name} frame: rows are modes.",
         ["mode", "frequency (Hz)", "dominant"] + [f"{n} (%)" for n in g.dof_names], ked),
        ("Elastic centre and torque roll axis.", ["quantity", "value"], system.geometry_rows(cg)),
        ("Static deflection and force of each mount (local u, v, w axes) under the weight"
         + (f" and a {torque:g} N m engine torque" if torque else "") + ".", static_header, static),
    ]


def mount_system_csv(system: MountSystem, path: Path) -> None:
    """``rigid_body_modes.csv``: one row per grounded mode (frequencies, KED, matched coupled mode)."""
    g, match = system.grounded, system.coupled.grounded_match
    with _csv_file(path) as w:
        w.writerow(["mode", "frequency_hz", "dominant", "decoupling_percent"]
                   + [_csv_text(f"ked_{n}_percent") for n in g.dof_names]
                   + ["coupled_frequency_hz", "shift_hz", "mac", "coupled_powertrain_energy_share"])
        for r in range(6):
            w.writerow([r + 1, f"{g.frequencies[r]:.9g}", g.dominant[r], f"{g.decoupling[r]:.6g}"]
                       + [f"{x:.6g}" for x in g.energy[:, r]]
                       + [f"{match.frequencies[r]:.9g}", f"{match.shift[r]:.9g}", f"{match.mac[r]:.6g}",
                          f"{system.coupled.powertrain_energy[match.mode[r]]:.6g}"])


@dataclass
class StudyResult:
    """What :func:`run_case` computed and wrote (all arrays over ``frequencies``, Hz)."""

    case: Case
    basis: ModalBasis
    condensed: Optional[ModalBasis]
    frequencies: np.ndarray
    responses: Dict[str, Response]          # "exact (full basis)", "second_order (condensed)", ...
    reference: str                          # the key of the reference response
    rho_full: Optional[np.ndarray]
    rho_condensed: Optional[np.ndarray]
    agreement: List[Tuple[str, ...]]        # rows of the agreement table
    bands: List[Tuple[float, float, str]]   # (f_lo, f_hi, method used there), see plots.method_bands
    notes: List[str]                        # the report's notes; the run's warnings among them
    mounts: List[Any] = field(default_factory=list)
    output_names: List[str] = field(default_factory=list)
    files: Dict[str, Path] = field(default_factory=dict)
    timings: Dict[str, float] = field(default_factory=dict)
    direct: Optional[Response] = None
    accuracy: List[Any] = field(default_factory=list)   # ptcoupling.accuracy.BudgetRow, with direct_check
    warnings: List[Tuple[str, str]] = field(default_factory=list)   # (category, message) of each, once
    mount_system: Optional[MountSystem] = None
    powertrain: Any = None                  # the Powertrain the study used
    run_up: Any = None                      # a ptcoupling.RunUp, with [run_up]
    campbell: Any = None                    # its ptcoupling.engine.Campbell
    design: Any = None                      # a ptcoupling.design_case.DesignStudy, with [design]
    tolerance: Any = None                   # a ptcoupling.tolerance_case.ToleranceStudy, with [sweep]


def _unit(quantity: str, component: int) -> str:
    """SI unit of an output: translations (components 1-3) in m..., rotations (4-6) in rad..."""
    return UNITS[quantity][int(component) > 3]


def _quantity(response: Response, quantity: str) -> np.ndarray:
    return {"displacement": response.outputs, "velocity": response.velocity,
            "acceleration": response.acceleration}[quantity]


def _node_fields(case: Case) -> Dict[int, str]:
    """Chassis node id -> the first case field that names it (for error messages)."""
    fields: Dict[int, str] = {}
    for i, m in enumerate(case.mounts or []):
        fields.setdefault(m.node, f"mounts[{i}].node")
    for i, (node, _) in enumerate(case.outputs or []):
        fields.setdefault(node, f"outputs[{i}].node")
    for i, (node, _) in enumerate(case.chassis_load):
        fields.setdefault(node, f"loads.chassis[{i}].node")
    return fields


def _load_chassis(case: Case, progress: bool, needed_nodes: List[int]) -> Tuple[ModalBasis, Any]:
    """(basis, example or None) for the case's chassis source."""
    name = case.example
    if name is not None:
        from . import examples
        # The example's own defaults for what the case leaves out.
        options: Dict[str, Any] = {}
        if case.max_frequency is not None:
            options["max_frequency"] = case.max_frequency
        if case.residual_vectors is not None:
            options["residual_vectors"] = case.residual_vectors
        if name == "city_bus":
            if case.panels is not None:
                options["panels"] = case.panels
            example = examples.city_bus(progress=progress, **options)
        else:
            example = examples.beam_validation(**options)
        return example.basis, example
    suffix = Path(case.source).suffix.lower()
    try:
        if suffix == ".op2":
            basis = ModalBasis.from_op2(case.source, subcase=case.subcase, nodes=sorted(set(needed_nodes)),
                                        scale=case.scale)
        elif suffix in (".uff", ".unv"):
            basis = ModalBasis.from_uff(case.source)
        else:
            basis = ModalBasis.load(case.source)
    except CaseError:
        raise
    except InputError as err:
        unknown = getattr(err, "unknown_nodes", None)
        if unknown:
            fields = _node_fields(case)
            named = ", ".join(f"{fields.get(n, 'node')} = {n}" for n in unknown[:5])
            raise CaseError(f"{fields.get(unknown[0], 'nodes')}: node {unknown[0]} is not in {case.source!r} "
                            f"(unknown: {named})") from None
        raise CaseError(f"chassis.source: {err}") from None
    return basis, None


def _relative_error(approx: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """|approx - ref| / |ref| per entry (floored at 1e-12 of the output's peak); NaN for an
    output whose reference is zero at every frequency (nothing to compare against)."""
    scale = np.abs(ref)
    peak = scale.max(axis=0, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        err = np.abs(approx - ref) / np.maximum(scale, 1e-12 * peak)
    err[:, (peak == 0).reshape(-1)] = np.nan
    return err


def _error_text(x: float) -> str:
    """A relative error as a percentage; a diverged series as a plain factor; "-" for none."""
    if not np.isfinite(x):
        return "-"
    return f"{100 * x:.3g} %" if x < 10 else f"{x:.2g}x (diverged)"


def _span_text(values: np.ndarray) -> Tuple[str, str]:
    if values.size == 0:
        return "-", "-"
    if np.isnan(values).any():
        return "n/a (zero reference)", "n/a (zero reference)"
    return _error_text(float(np.median(values))), _error_text(float(values.max()))


def accuracy_tables(result: StudyResult) -> List[Tuple[str, List[str], List[List[Any]]]]:
    """The report's accuracy-budget table: (caption, header, rows)."""
    case = result.case
    direct = result.direct
    header = ["basis", "output", "median error", "95th percentile", "max error", "1/3-octave bands, max |ΔL|",
              "max ρ(D)", f"ρ(D) vs full basis (where ρ > {RHO_COMPARED_ABOVE:g})"]
    rows = [[r.label, r.output, _error_text(r.median), _error_text(r.p95), _error_text(r.max),
             f"{r.band_db:.2f} dB", f"{r.rho_max:.3g}",
             "—" if not np.isfinite(r.rho_deviation) else f"{100 * r.rho_deviation:.2g} %"] for r in result.accuracy]
    caption = (f"Accuracy budget: each basis's {case.quantity} against the direct FE solution at "
               f"{direct.frequencies.size} frequencies from {direct.frequencies[0]:g} to {direct.frequencies[-1]:g} Hz "
               f"(relative errors; band levels 10 log10 Σ|a|² of the 1/3-octave bands over those frequencies), and ρ(D) "
               f"over the sweep against the full basis's.")
    return [(caption, header, rows)]


def _budget_bases(case: Case, basis: ModalBasis, condensed: Optional[ModalBasis], top: float,
                  dofs: List[Tuple[int, int]]) -> List[Tuple[str, ModalBasis]]:
    """The bases of the accuracy budget: the full basis first, then the variants it implies."""
    def label(b: ModalBasis, what: str) -> str:
        eigen = b.frequencies[~b.residual]
        text = f"{what}: {eigen.size} modes to {eigen.max():.4g} Hz"
        return text + (f" + {b.n_residual} residual vectors" if b.n_residual else "")

    out = [(label(basis, "full basis"), basis)]
    if basis.n_residual:
        plain = basis.select(residual=False)
        out.append((label(plain, "full basis without residual vectors"), plain))
    eigen_top = float(basis.frequencies[~basis.residual].max())
    if eigen_top > 1.05 * top and ((basis.frequencies <= top) & ~basis.residual).any():
        band = basis.select(band=(0.0, top))
        out.append((label(band, f"modes to the sweep's top ({top:g} Hz)"), band))
        if band.n_residual:
            plain = basis.select(band=(0.0, top), residual=False)
            out.append((label(plain, f"modes to the sweep's top ({top:g} Hz), no residual vectors"), plain))
    if condensed is not None:
        out.append((label(condensed, "condensed"), condensed))
        if condensed.n_residual and case.selection is not None:
            s = case.selection
            plain = basis.select(band=s.band, dofs=dofs, threshold=s.threshold, count=s.count,
                                 weighting=s.weighting, criterion=s.criterion, residual=False)
            out.append((label(plain, "condensed without residual vectors"), plain))
    return out


def _accuracy_budget(case: Case, basis: ModalBasis, condensed: Optional[ModalBasis], model: Any, f: np.ndarray,
                     load: Any, outputs: List[Tuple[int, int]], names: List[str], direct: Response) -> List[Any]:
    """Each basis's output against the direct FE solution at the check frequencies (quantity of
    the case), and its ρ(D) over the sweep against the full basis's."""
    dofs = [(m.node, c) for m in model(basis).mounts for c in (1, 2, 3)] + list(outputs)
    bases = _budget_bases(case, basis, condensed, float(f[-1]), dofs)

    def response(b: ModalBasis, freqs: np.ndarray) -> np.ndarray:
        r = model(b).frequency_response(freqs, powertrain_load=load, chassis_load=case.chassis_load or None,
                                        outputs=outputs)
        return _quantity(r, case.quantity)

    def radius(b: ModalBasis) -> np.ndarray:
        return model(b).spectral_radius(f)

    return accuracy_budget(bases, response, radius if case.spectral_radius else None, direct.frequencies,
                           _quantity(direct, case.quantity), names)


def _distinct(caught: List[warnings.WarningMessage]) -> List[warnings.WarningMessage]:
    """The first of the warnings with each category and message, in order."""
    first: Dict[Tuple[type, str], warnings.WarningMessage] = {}
    for w in caught:
        first.setdefault((w.category, str(w.message)), w)
    return list(first.values())


def _module_of(filename: str) -> Optional[str]:
    """The name of the imported module of that file, for the filters that name a module (None:
    warn_explicit then makes one of the file name)."""
    for name, module in list(sys.modules.items()):
        if getattr(module, "__file__", None) == filename:
            return name
    return None


def _issue_again(caught: List[warnings.WarningMessage], failed: bool) -> None:
    """Each distinct recorded warning, issued again once where it was first raised, through the
    caller's filters. When the run failed, a warning that a filter turns into an error is left
    out: the run's own exception is the one to report."""
    for w in _distinct(caught):
        try:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, module=_module_of(w.filename),
                                   source=w.source)
        except Warning:
            if not failed:
                raise


@contextlib.contextmanager
def _recorded_warnings() -> Iterator[List[warnings.WarningMessage]]:
    """A list of every warning raised in the block, whatever the caller's filters (an ignored
    one too, for the report). When the block ends, the caller gets each distinct one once, as
    its filters say: shown, ignored, or, with an "error" filter, raised then."""
    caught: List[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            yield caught
    except BaseException:
        _issue_again(caught, failed=True)
        raise
    _issue_again(caught, failed=False)


def _note_warnings(result: "StudyResult", caught: List[warnings.WarningMessage]) -> None:
    """Adds each warning recorded so far that the result does not hold yet to its warnings and
    notes, as "Category: message"."""
    for w in _distinct(caught):
        key = (w.category.__name__, str(w.message))
        if key not in result.warnings:
            result.warnings.append(key)
            result.notes.append(f"{key[0]}: {key[1]}")


def run_case(case: Case, out_dir: Any, progress: Optional[bool] = None, plots: bool = True,
             sweep_client: Any = None, sweep_store: Any = None) -> StudyResult:
    """Run ``case`` and write its results, figures and report into ``out_dir`` (created).

    Every warning raised during the run is recorded whatever the warning filters, and is among
    the report's notes (and ``StudyResult.notes``) once, as "Category: message"; a warning of a
    sweep names the sweep (``"neumann (condensed): the Neumann series did not converge ..."``).
    When the run ends each is issued again, once, through the caller's filters: shown, ignored,
    or raised if a filter says "error" (the files are written by then).

    Parameters
    ----------
    case : Case
        From :func:`ptcoupling.case.read_case`.
    out_dir : str or Path
        Output folder; existing files of the same names are overwritten.
    progress : bool, optional
        Progress on stderr (default: when stderr is a terminal).
    plots : bool, default True
        Write the figures and ``report.html`` (needs matplotlib).
    sweep_client, sweep_store
        The ``[sweep]`` tolerance study's ``client`` and ``store`` (:func:`ptcoupling.sweep.run`):
        by default in process, in memory.

    Returns
    -------
    StudyResult
    """
    with _recorded_warnings() as caught:
        return _run_case(case, out_dir, progress, plots, caught, sweep_client, sweep_store)


def _run_case(case: Case, out_dir: Any, progress: Optional[bool], plots: bool,
              caught: List[warnings.WarningMessage], sweep_client: Any = None, sweep_store: Any = None) -> StudyResult:
    show = _progress.enabled(progress)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"out_dir: cannot create {str(out)!r} ({err.strerror})") from None
    folder = _RunFolder(out, case.title)
    folder.start()
    timings: Dict[str, float] = {}
    notes: List[str] = []
    t0 = time.perf_counter()

    with _progress.Progress("chassis", enabled=show) as bar:
        needed = [m.node for m in (case.mounts or [])] + [n for n, _ in (case.outputs or [])] + \
                 [n for n, _ in case.chassis_load]
        basis, example = _load_chassis(case, show, needed)
        bar.stage(f"{basis!r}")
    timings["chassis"] = time.perf_counter() - t0

    powertrain = case.powertrain or (example.powertrain if example else None)
    mounts = case.mounts or (example.mounts if example else None)
    if case.powertrain_load is None and not case.chassis_load and example is not None:
        load = example.powertrain_load
    else:
        load = case.powertrain_load
    f = case.frequencies if case.frequencies is not None else example.frequencies
    outputs = case.outputs or list(example.outputs)
    names = case.output_names or (["driver seat, vertical"] if case.example == "city_bus" and not case.outputs
                                  else [f"node {n} component {c}" for n, c in outputs])
    if case.damping is not None:
        undamped = int(np.count_nonzero(basis.modal_damping_diagonal() == 0))
        basis = basis.with_damping(case.damping, only_undamped=True)
        notes.append(f"Modal damping ratio {case.damping:g} on the {undamped} of {basis.n_modes} modes the "
                     f"basis had no damping for (chassis.damping); the others keep theirs.")
    elif not np.any(basis.modal_damping_matrix()):
        notes.append("The chassis basis has no damping: responses are unbounded at the coupled resonances "
                     "(set chassis.damping).")
    for key, value in basis.metadata.items():
        if key in ("normalisation", "scale", "source"):
            notes.append(f"Basis {key}: {value}")
    if "units_warning" in basis.metadata and not any(issubclass(w.category, NonSIUnitsWarning) for w in caught):
        # A basis saved from an OP2 read without a scale keeps what the reader found, not its warning.
        warnings.warn(NonSIUnitsWarning(
            f"{case.source}: the OP2 file this basis was made from suggests non-SI units "
            f"({basis.metadata['units_warning']}) and was read as SI: if it is not, make the basis "
            f"again with a scale (chassis.scale on the OP2 file, or ModalBasis.from_op2(scale=...))"), stacklevel=3)

    model_of = {}

    def model(b: ModalBasis) -> CoupledModel:
        key = id(b)
        if key not in model_of:
            try:
                model_of[key] = CoupledModel(powertrain, mounts, b)
            except InputError as err:
                raise CaseError(f"mounts: {err}") from None
        return model_of[key]

    condensed = None
    if case.selection is not None:
        s = case.selection
        dofs = [(m.node, c) for m in mounts for c in (1, 2, 3)] + list(outputs)
        try:
            condensed = basis.select(band=s.band, dofs=dofs, threshold=s.threshold, count=s.count,
                                     weighting=s.weighting, criterion=s.criterion)
        except InputError as err:
            raise CaseError(f"chassis.select: {err}") from None
        notes.append(f"Condensed basis: {condensed.selection}.")

    def sweep(b: ModalBasis, method: str, label: str) -> Response:
        # A sweep's warnings name it (a ConvergenceWarning does not say which series), then go
        # on to the run's record.
        raised: List[warnings.WarningMessage] = []
        try:
            with warnings.catch_warnings(record=True) as raised:
                warnings.simplefilter("always")
                return model(b).frequency_response(f, powertrain_load=load, chassis_load=case.chassis_load or None,
                                                   outputs=outputs, method=method)
        except CaseError:
            raise
        except SingularSystemError as err:
            raise CaseError(f"frequencies: {err} (a free chassis or powertrain has rigid-body modes at 0 Hz: "
                            f"start the sweep above 0)") from None
        except (InputError, DivergenceError) as err:
            raise CaseError(f"analysis: {method} failed: {err}") from None
        finally:
            for w in raised:
                warnings.warn_explicit(f"{label}: {w.message}", w.category, w.filename, w.lineno, source=w.source)

    prepared = None
    if case.design is not None:
        # Checked before the sweeps: a wrong output, mount or mode name stops the run at once.
        from .design_case import prepare_design
        engine = case.engine if case.engine is not None else getattr(example, "engine", None)
        prepared = prepare_design(case, model(basis), f, load, outputs, names, engine)

    responses: Dict[str, Response] = {}
    t = time.perf_counter()
    with _progress.Progress("sweeps", enabled=show) as bar:
        reference = "exact (full basis)"
        responses[reference] = sweep(basis, "exact", reference)
        target, tag = (condensed, "condensed") if condensed is not None else (basis, "full basis")
        for method in case.methods:
            key = f"{method} ({tag})"
            if key in responses:
                continue
            b = target
            if method == "diagonal" and not b.is_diagonal_damping:
                b = b.with_diagonal_damping()
                notes.append("diagonal: the off-diagonal modal damping terms were dropped (its eq. 40 needs a "
                             "diagonal β); the other methods keep the full β.")
            responses[key] = sweep(b, method, key)
            bar.stage(key)
        rho_full = rho_cond = None
        if case.spectral_radius:
            try:
                rho_full = model(basis).spectral_radius(f)
                rho_cond = model(condensed).spectral_radius(f) if condensed is not None else None
            except SingularSystemError as err:
                raise CaseError(f"frequencies: {err}") from None
            bar.stage("spectral radius")
    timings["sweeps"] = time.perf_counter() - t

    direct = None
    if case.direct_check:
        t = time.perf_counter()
        from .fe import direct_response
        f_check = np.linspace(f[0], f[-1], case.direct_check)
        # The whole FE model with the powertrain, mounts, loads and outputs this study uses.
        direct = direct_response(example.frame, powertrain, mounts, f_check, powertrain_load=load,
                                 chassis_load=case.chassis_load or None, outputs=outputs, progress=show)
        timings["direct"] = time.perf_counter() - t

    # Agreement with the reference, split at rho = 1 (weak / strong coupling).
    ref_q = _quantity(responses[reference], case.quantity)
    rho = rho_cond if rho_cond is not None else rho_full
    weak = rho < 1 if rho is not None else np.ones(f.size, dtype=bool)
    agreement: List[Tuple[str, ...]] = []
    for key, r in responses.items():
        if key == reference:
            continue
        err = _relative_error(_quantity(r, case.quantity), ref_q)
        for j, name in enumerate(names):
            agreement.append((key, reference, name, *_span_text(err[weak, j]), *_span_text(err[~weak, j])))
    if direct is not None:
        check = model(basis).frequency_response(direct.frequencies, powertrain_load=load,
                                                chassis_load=case.chassis_load or None, outputs=outputs)
        err = _relative_error(check.outputs, direct.outputs)
        weak_check = (model(basis).spectral_radius(direct.frequencies) < 1 if rho is not None
                      else np.ones(direct.frequencies.size, dtype=bool))
        for j, name in enumerate(names):
            agreement.append((f"exact (full basis), {direct.frequencies.size} frequencies", "direct FE solution",
                              name, *_span_text(err[weak_check, j]), *_span_text(err[~weak_check, j])))

    accuracy: List[Any] = []
    if direct is not None:
        t = time.perf_counter()
        accuracy = _accuracy_budget(case, basis, condensed, model, f, load, outputs, names, direct)
        timings["accuracy budget"] = time.perf_counter() - t

    bands: List[Tuple[float, float, str]] = []
    if rho is not None:
        from .plots import method_bands
        bands = method_bands(f, rho,
                             weak="weak coupling (ρ < 1): the Neumann series converges; the second-order and "
                                  "diagonal approximations (eqs. 36-40) apply",
                             strong="strong coupling (ρ ≥ 1): the exact solution (eq. 25); the series diverges")

    system = None
    if case.mounting is not None:
        t = time.perf_counter()
        system = _mount_system(case.mounting, powertrain, list(mounts), model(basis))
        timings["mount system"] = time.perf_counter() - t
    run = diagram = None
    if case.run_up is not None:
        t = time.perf_counter()
        run, diagram = _run_up(case, example, model(basis), outputs)
        timings["run-up"] = time.perf_counter() - t
        top_order = float(run.frequencies.max())
        top_mode = float(basis.frequencies[~basis.residual].max())
        if top_order > top_mode:
            notes.append(f"Run-up: order frequencies reach {top_order:.4g} Hz, beyond the basis's highest mode "
                         f"({top_mode:.4g} Hz); there the truncated basis leaves out the modes that "
                         f"would respond.")
    design = None
    if prepared is not None:
        from .design_case import run_design
        t = time.perf_counter()
        with _progress.Progress("mount optimisation", enabled=show) as bar:
            design = run_design(case, prepared)
            bar.stage(repr(design.result))
        timings["mount optimisation"] = time.perf_counter() - t
        if not design.result.success:
            notes.append(f"Mount optimisation: {design.result.message}")
    tolerance = None
    if prepared is not None and case.sweep is not None:
        from .tolerance_case import run_tolerance
        t = time.perf_counter()
        tolerance = run_tolerance(case, prepared, progress=show, client=sweep_client, store=sweep_store)
        timings["tolerance study"] = time.perf_counter() - t
    result = StudyResult(case=case, basis=basis, condensed=condensed, frequencies=f, responses=responses,
                         reference=reference, rho_full=rho_full, rho_condensed=rho_cond, agreement=agreement,
                         bands=bands, notes=notes, mounts=list(mounts), output_names=names, timings=timings,
                         direct=direct, accuracy=accuracy, mount_system=system, powertrain=powertrain,
                         run_up=run, campbell=diagram, design=design, tolerance=tolerance)
    _note_warnings(result, caught)
    t = time.perf_counter()
    _write_tables(result, out, names, folder)
    if plots:
        with _progress.Progress("figures and report", enabled=show):
            _write_figures(result, out, names, folder, caught)
    timings["files"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0
    folder.finish()
    _note_warnings(result, caught)
    return result


MANIFEST = "manifest.json"
MARKER = "RUN-INCOMPLETE.txt"


#: The names a run writes (relative to its folder): only files so named are ever removed as an
#: earlier run's outputs, whatever a manifest lists.
_OUTPUT_NAME = re.compile(r"(results\.npz|outputs\.csv|spectral_radius\.csv|mount_forces\.csv|response\.uff"
                          r"|rigid_body_modes\.csv|run_up\.npz|order_cuts\.csv|report\.html|optimized_case\.toml|design_history\.csv|design\.txt|tolerance_designs\.csv|accuracy_budget\.csv|[A-Za-z0-9_]+\.png|responses/[A-Za-z0-9_]+\.npz)")


class _RunFolder:
    """The output folder of one run: ``manifest.json`` lists the files the run wrote (kept up to
    date as it writes them) and says whether it finished; ``RUN-INCOMPLETE.txt`` stands in the
    folder from the start of the run until its end, so a run that was interrupted or failed
    says so. When a run finishes it removes the files an earlier run's manifest lists that it
    did not write itself (results of another case, or of methods this run does not compute);
    until then the earlier results stay, so a run that fails destroys nothing. Only files with
    the names a run writes, inside this folder, are ever removed."""

    def __init__(self, out: Path, title: str) -> None:
        self.out, self.title = out, title
        self.files: List[str] = []
        self.earlier: List[str] = []
        self.started = time.strftime("%Y-%m-%dT%H:%M:%S%z")

    def start(self) -> None:
        self.earlier = self._earlier_files()
        write_text_atomically(self.out / MARKER, (
            f"The run of {self.title!r} that began writing into this folder at {self.started} has not "
            "finished: it is running, or it was interrupted or failed. Files here may be partial, from an "
            f"earlier run, or missing (report.html among them); {MANIFEST} lists those this run wrote. Run "
            "the case again for a complete set.\n"))
        self._manifest("running")

    def record(self, result: "StudyResult", key: str, path: Path) -> None:
        result.files[key] = path
        self.files.append(Path(path).relative_to(self.out).as_posix())
        self._manifest("running")

    def finish(self) -> None:
        for name in self.earlier:
            if name not in self.files:
                target = self._inside(name)
                if target is not None and target.is_file():
                    target.unlink()
        self._manifest("complete")
        (self.out / MARKER).unlink(missing_ok=True)

    def _manifest(self, status: str) -> None:
        from . import __version__
        data: Dict[str, Any] = {"format": "ptcoupling-run", "version": 1, "status": status, "case": self.title,
                                "started": self.started, "ptcoupling": __version__, "files": self.files}
        if status == "complete":
            data["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        else:
            # Should this run not finish, the next one still knows what the earlier ones left.
            data["earlier_files"] = [name for name in self.earlier if name not in self.files]
        write_text_atomically(self.out / MANIFEST, json.dumps(data, indent=1, ensure_ascii=False) + "\n")

    def _inside(self, name: str) -> Optional[Path]:
        """``out/name`` if ``name`` is one a run writes and the path stays inside the folder
        (no ``..``, no symbolic link out of it), else None."""
        if not _OUTPUT_NAME.fullmatch(name):
            return None
        target = self.out / name
        try:
            if target.is_symlink() or not target.resolve().is_relative_to(self.out.resolve()):
                return None
        except OSError:
            return None
        return target

    def _earlier_files(self) -> List[str]:
        """The files an earlier run's manifest lists as written or left by the runs before it
        (a manifest that is not ours, or not valid, lists nothing)."""
        try:
            data = json.loads((self.out / MANIFEST).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return []
        if not isinstance(data, dict) or data.get("format") != "ptcoupling-run":
            return []
        names = []
        for key in ("files", "earlier_files"):
            listed = data.get(key, [])
            if isinstance(listed, list):
                names += [name for name in listed if isinstance(name, str) and self._inside(name) is not None]
        return list(dict.fromkeys(names))


@contextlib.contextmanager
def _csv_file(path: Path) -> Iterator[Any]:
    """A csv.writer whose rows go to ``path`` (UTF-8) atomically when the block ends."""
    buffer = io.StringIO(newline="")
    yield csv.writer(buffer)
    write_text_atomically(path, buffer.getvalue())


def _csv_text(text: str) -> str:
    """A header cell from user text: a leading = + - @, TAB or CR would make a spreadsheet
    evaluate it (the characters OWASP lists for CSV injection)."""
    return "'" + text if text[:1] in ("=", "+", "-", "@", "\t", "\r") else text


def _write_tables(result: StudyResult, out: Path, names: List[str], folder: "_RunFolder") -> None:
    f = result.frequencies
    case = result.case
    arrays: Dict[str, np.ndarray] = {"frequencies_hz": f}
    if result.rho_full is not None:
        arrays["spectral_radius_full"] = result.rho_full
    if result.rho_condensed is not None:
        arrays["spectral_radius_condensed"] = result.rho_condensed
    (out / "responses").mkdir(exist_ok=True)
    for key, r in result.responses.items():
        slug = key.replace(" (", "_").replace(")", "").replace(" ", "_")
        arrays[f"{slug}_outputs"] = r.outputs
        arrays[f"{slug}_powertrain"] = r.powertrain
        arrays[f"{slug}_mount_forces"] = r.mount_forces
        path = out / "responses" / f"{slug}.npz"
        r.save(path)
        folder.record(result, f"response {key}", path)
    with replaced_atomically(out / "results.npz") as tmp, open(tmp, "wb") as handle:
        np.savez(handle, **arrays)
    folder.record(result, "results", out / "results.npz")

    labels = result.responses[result.reference].output_labels
    with _csv_file(out / "outputs.csv") as w:
        header = ["frequency_hz"]
        for key in result.responses:
            for name, (_, comp) in zip(names, labels):
                header += [f"{name} | {key} | |{case.quantity}| ({_unit(case.quantity, comp)})",
                           f"{name} | {key} | phase (deg)"]
        w.writerow([_csv_text(h) for h in header])
        cols = []
        for r in result.responses.values():
            q = _quantity(r, case.quantity)
            for j in range(len(names)):
                cols += [np.abs(q[:, j]), np.degrees(np.angle(q[:, j]))]
        for i in range(f.size):
            w.writerow([f"{f[i]:.9g}"] + [f"{c[i]:.9g}" for c in cols])
    folder.record(result, "outputs", out / "outputs.csv")

    if result.accuracy:
        with _csv_file(out / "accuracy_budget.csv") as w:
            w.writerow(["basis", "modes", "residual_vectors", "output", f"median_rel_error_{case.quantity}",
                        "p95_rel_error", "max_rel_error", "max_third_octave_error_db", "max_rho",
                        f"max_rho_deviation_where_full_rho_gt_{RHO_COMPARED_ABOVE:g}"])
            for row in result.accuracy:
                w.writerow([_csv_text(row.label), row.n_modes, row.n_residual, _csv_text(row.output),
                            f"{row.median:.6g}", f"{row.p95:.6g}", f"{row.max:.6g}", f"{row.band_db:.6g}",
                            f"{row.rho_max:.6g}", f"{row.rho_deviation:.6g}"])
        folder.record(result, "accuracy budget", out / "accuracy_budget.csv")

    if result.rho_full is not None:
        with _csv_file(out / "spectral_radius.csv") as w:
            w.writerow(["frequency_hz", "rho_full"] + (["rho_condensed"] if result.rho_condensed is not None else []))
            for i in range(f.size):
                row = [f"{f[i]:.9g}", f"{result.rho_full[i]:.9g}"]
                if result.rho_condensed is not None:
                    row.append(f"{result.rho_condensed[i]:.9g}")
                w.writerow(row)
        folder.record(result, "spectral_radius", out / "spectral_radius.csv")

    ref = result.responses[result.reference]
    mounts = _mount_names(result)
    with _csv_file(out / "mount_forces.csv") as w:
        w.writerow(["frequency_hz"] + [_csv_text(f"{m} | F{a} | {p}") for m in mounts for a in "xyz"
                                       for p in ("|F| (N)", "phase (deg)")])
        forces = ref.mount_forces
        for i in range(f.size):
            row = [f"{f[i]:.9g}"]
            for m in range(forces.shape[1]):
                for a in range(3):
                    row += [f"{abs(forces[i, m, a]):.9g}", f"{np.degrees(np.angle(forces[i, m, a])):.9g}"]
            w.writerow(row)
    folder.record(result, "mount_forces", out / "mount_forces.csv")

    if result.run_up is not None:
        result.run_up.save(out / "run_up.npz")
        folder.record(result, "run_up", out / "run_up.npz")
        result.run_up.to_csv(out / "order_cuts.csv", quantity=case.quantity)
        folder.record(result, "order_cuts", out / "order_cuts.csv")
    if result.mount_system is not None:
        mount_system_csv(result.mount_system, out / "rigid_body_modes.csv")
        folder.record(result, "rigid_body_modes", out / "rigid_body_modes.csv")
    if result.design is not None:
        from .design_case import write_design_files
        for key, path in write_design_files(result.design, case, out).items():
            folder.record(result, key, path)
    if result.tolerance is not None:
        from .tolerance_case import write_tolerance_files
        for key, path in write_tolerance_files(result.tolerance, out).items():
            folder.record(result, key, path)

    # Dataset 58b is written by our own code; reading it back elsewhere needs pyuff or any UFF tool.
    ref.to_uff(out / "response.uff", quantity=case.quantity)
    folder.record(result, "uff", out / "response.uff")


def _mount_names(result: StudyResult) -> List[str]:
    return [m.name or f"mount {i + 1}" for i, m in enumerate(result.mounts)]


def _write_figures(result: StudyResult, out: Path, names: List[str], folder: "_RunFolder",
                   caught: List[warnings.WarningMessage]) -> None:
    from . import plots
    from .report import write_report

    case, f = result.case, result.frequencies
    unit = _unit(case.quantity, result.responses[result.reference].output_labels[0][1])
    figures = []

    def add(caption: str, fig: Any, filename: str) -> None:
        # Rendered once: the same PNG goes to its file and into the report.
        png = plots.to_png_bytes(fig)
        path = out / filename
        write_bytes_atomically(path, png)
        folder.record(result, filename, path)
        figures.append((caption, png))

    if result.rho_full is not None:
        add("Spectral radius ρ(D) of the coupling matrix (the paper's Fig. 4): weak coupling where ρ < 1 "
            "(shaded), full against condensed basis.",
            plots.spectral_radius(f, result.rho_full, result.rho_condensed), "fig4_spectral_radius.png")
    ref = result.responses[result.reference]
    curves = {result.reference: _quantity(ref, case.quantity)[:, 0]}
    for key, r in result.responses.items():
        if key != result.reference and not key.startswith("neumann"):
            curves[key] = _quantity(r, case.quantity)[:, 0]
    add(f"{names[0]}: {case.quantity} of each method (the paper's Fig. 5).",
        plots.response_comparison(f, curves, quantity=case.quantity, unit=unit, title=names[0]), "fig5_response.png")
    diag = next((k for k in result.responses if k.startswith("diagonal")), None)
    if diag is not None:
        add(f"{names[0]}: amplitude and phase of the diagonal approximation against the complete calculation "
            "(the paper's Fig. 6).",
            plots.amplitude_phase(f, curves[result.reference], _quantity(result.responses[diag], case.quantity)[:, 0],
                                  labels=(result.reference, diag)), "fig6_diagonal.png")
    mount_names = _mount_names(result)
    add("Force of each mount on the chassis (reference solution), global axes.",
        plots.mount_forces(ref, names=mount_names), "mount_forces.png")
    add("Powertrain motion at its centre of gravity (reference solution).",
        plots.powertrain_response(ref), "powertrain.png")

    sections = []
    system = result.mount_system
    if system is not None:
        before = len(figures)
        cg = result.powertrain.cg
        add("Kinetic energy distribution of the six rigid-body modes on a grounded chassis.",
            plots.kinetic_energy(system.grounded), "mount_energy.png")
        idle = system.settings
        add("Grounded rigid-body frequencies and the coupled modes (flexible chassis) they match"
            + (", against the idle firing frequency and its isolation limit." if idle.idle_rpm else "."),
            plots.mount_system_frequencies(system.grounded, system.coupled, idle_rpm=idle.idle_rpm,
                                           cylinders=idle.cylinders, strokes=idle.strokes), "mount_frequencies.png")
        add("The powertrain's CG, its mounts, the torque roll axis and the elastic centre.",
            plots.mount_layout(result.powertrain, result.mounts, crank_axis=idle.crank_axis,
                               elastic_centre=system.elastic_centre, names=mount_names), "mount_layout.png")
        sections.append(("Mount system", mount_system_tables(system, cg, mount_names), figures[before:]))
        del figures[before:]
    run = result.run_up
    if run is not None:
        before = len(figures)
        peak = {float(o): float(run.order_cut(o, 0, case.quantity).max()) for o in run.orders}
        top = max(peak.values())
        # The six highest orders; an order the engine does not excite (round-off) is left out.
        ranked = [o for o in sorted(peak, key=lambda o: -peak[o]) if peak[o] > 1e-9 * top][:6]
        add(f"{names[0]}: order cuts over the run-up (RMS {case.quantity}) of the highest orders (at most six), and "
            f"the overall level of all {run.orders.size}.",
            plots.order_cuts(run, sorted(ranked), quantity=case.quantity, title=f"Order cuts: {names[0]}"),
            "run_up_order_cuts.png")
        add(f"{names[0]}: the run-up map, each order's line coloured by its RMS {case.quantity}.",
            plots.run_up_colormap(run, quantity=case.quantity, title=f"Run-up: {names[0]}"), "run_up_colormap.png")
        add("Campbell diagram: the order lines against the coupled natural frequencies (full basis, undamped), "
            "the critical speeds marked.", plots.campbell(result.campbell), "campbell.png")
        sections.append(("Run-up", run_up_tables(run, result.campbell, names[0], case.quantity), figures[before:]))
        del figures[before:]
    if result.design is not None:
        from .design_case import design_tables
        before = len(figures)
        dr = result.design.result
        add(f"Mount optimisation ({dr.method}): the objective over the evaluations, its response at the start and at "
            f"the optimum, and the grounded modes' decoupling at both.", dr.plot(), "design_result.png")
        sections.append(("Mount optimisation", design_tables(result.design), figures[before:]))
        del figures[before:]
    if result.accuracy:
        sections.append(("Accuracy budget", accuracy_tables(result), []))
    if result.tolerance is not None:
        from .tolerance_case import tolerance_tables
        tol = result.tolerance
        before = len(figures)
        add(f"Tolerance study: the envelope of the {tol.quantity} at {tol.output_label} over the "
            f"designs ({tol.description}), P5-P95 shaded, the median and the nominal design.",
            plots.tolerance_envelope(tol.envelope, tol.nominal), "tolerance_envelope.png")
        add("Tolerance study: the variables ranked by their rank correlation with the metric.",
            plots.sensitivity_ranking(tol.ranking), "tolerance_ranking.png")
        sections.append(("Tolerance study", tolerance_tables(tol, names[0]), figures[before:]))
        del figures[before:]

    settings = dict(case.settings)
    settings["chassis basis"] = repr(result.basis)
    if result.condensed is not None:
        settings["condensed basis"] = repr(result.condensed)
    settings["frequencies"] = f"{f.size} from {f[0]:g} to {f[-1]:g} Hz"
    for key, value in result.timings.items():
        settings[f"time: {key}"] = f"{value:.2f} s"
    header = ("method", "against", "output", "median error, ρ < 1", "max error, ρ < 1",
              "median error, ρ ≥ 1", "max error, ρ ≥ 1")
    _note_warnings(result, caught)      # those of the figures too
    notes = list(result.notes) + [f"Agreement: relative error of the outputs' {case.quantity} against the "
                                  f"reference, split where ρ(D) of the basis used is below or above 1."]
    path = write_report(out / "report.html", case.title, settings=settings, figures=figures,
                        agreement=(list(header), [list(r) for r in result.agreement]), bands=result.bands,
                        notes=notes, sections=sections)
    folder.record(result, "report", Path(path))
