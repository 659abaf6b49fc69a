"""The ``ptcoupling`` command: run a case file, the city-bus demo, or describe a basis file.

::

    ptcoupling run case.toml -o out/      results (CSV, npz, UFF), figures and out/report.html
    ptcoupling demo -o out/               the city-bus example end to end
    ptcoupling check case.toml            check a case file without running it
    ptcoupling info chassis.op2           nodes, modes, frequency range, normalisation, frames

Errors in the input print one line naming the field or argument and exit with status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from importlib import resources
from pathlib import Path
from typing import Any, List, Optional

import numpy as np

from . import __version__
from ._files import file_problem
from .errors import InputError

DEMOS = ("city_bus", "beam_validation")


def _folder(text: str) -> Path:
    """An output folder: an empty name would mean the current folder, which is never meant."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder name, got an empty string")
    return Path(text)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ptcoupling", description="Powertrain-chassis coupling by the coupling-matrix "
                                "method: case files, the city-bus demo, modal basis files.")
    p.add_argument("--version", action="version", version=f"ptcoupling {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run a TOML case file", description="Run a TOML case file (see "
                         "`python -c 'import ptcoupling.case; help(ptcoupling.case)'` for its fields).")
    run.add_argument("case", type=Path, help="the case file (.toml)")
    run.add_argument("-o", "--output", type=_folder, default=Path("out"), help="output folder (default: out/)")
    run.add_argument("-q", "--quiet", action="store_true", help="no progress, only the summary")
    run.add_argument("--no-plots", action="store_true", help="skip the figures and report.html")

    opt = sub.add_parser("optimize", help="run a case file's mount optimisation ([design], [objective], "
                         "[[constraints]]) with its study", description="Run a case file with a [design] section: "
                         "the study, the mount optimisation, the optimised case file (optimized_case.toml, runnable "
                         "with `ptcoupling run`) and the report's Mount optimisation section.")
    opt.add_argument("case", type=Path, help="the case file (.toml)")
    opt.add_argument("-o", "--output", type=_folder, default=Path("out"), help="output folder (default: out/)")
    opt.add_argument("-q", "--quiet", action="store_true", help="no progress, only the summary")
    opt.add_argument("--no-plots", action="store_true", help="skip the figures and report.html")

    swp = sub.add_parser("sweep", help="run a case file with its tolerance study ([sweep]), in process or on Dask",
                         description="Run a case file with a [sweep] section: the study and its tolerance study, "
                         "streamed into the Zarr store OUTPUT/sweep.zarr (chunked by design), on this machine or on a "
                         "Dask cluster; --resume completes an interrupted store instead of replacing it. Needs the "
                         "distributed extra (pip install 'ptcoupling[distributed]': Dask and Zarr).")
    swp.add_argument("case", type=Path, help="the case file (.toml)")
    swp.add_argument("-o", "--output", type=_folder, default=Path("out"), help="output folder (default: out/)")
    where = swp.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", help="a Dask scheduler's address (tcp://host:8786)")
    where.add_argument("--workers", type=int, metavar="N", help="a local Dask cluster of N worker processes")
    swp.add_argument("--resume", action="store_true", help="compute only the chunks OUTPUT/sweep.zarr lacks")
    swp.add_argument("-q", "--quiet", action="store_true", help="no progress, only the summary")
    swp.add_argument("--no-plots", action="store_true", help="skip the figures and report.html")

    demo = sub.add_parser("demo", help="run a built-in example end to end (default: the city bus)")
    demo.add_argument("-o", "--output", type=_folder, default=Path("out"), help="output folder (default: out/)")
    demo.add_argument("--example", choices=DEMOS, default="city_bus", help="which example (default: city_bus)")
    demo.add_argument("-q", "--quiet", action="store_true", help="no progress, only the summary")
    demo.add_argument("--print-case", action="store_true", help="print the demo's case file and exit")

    check = sub.add_parser("check", help="check a case file without running it")
    check.add_argument("case", type=Path)

    info = sub.add_parser("info", help="summarise a modal basis file (.op2, .uff/.unv, .npz, .h5)")
    info.add_argument("file", type=Path)
    info.add_argument("--subcase", type=int, default=None, help="OP2 subcase")
    info.add_argument("--scale", default=None, help="OP2 unit preset (see ModalBasis.from_op2)")
    return p


def _demo_case_text(name: str) -> str:
    return resources.files("ptcoupling").joinpath("cases", f"{name}.toml").read_text(encoding="utf-8")


def _summary(result) -> List[str]:
    lines = [f"{result.case.title}",
             f"  chassis: {result.basis!r}"]
    if result.condensed is not None:
        lines.append(f"  condensed: {result.condensed.selection}")
    f = result.frequencies
    lines.append(f"  {f.size} frequencies {f[0]:g}-{f[-1]:g} Hz; methods: {', '.join(result.responses)}")
    if result.rho_full is not None:
        weak = [(lo, hi) for lo, hi, text in result.bands if text.startswith("weak")]
        # The edges are rounded to the sweep's resolution already (plots.method_bands).
        spans = ", ".join(f"{lo:g}-{hi:g}" for lo, hi in weak) or "none"
        which = "condensed" if result.rho_condensed is not None else "full"
        line = f"  rho(D): max {result.rho_full.max():.3g} on the full basis"
        if result.rho_condensed is not None:
            line += f", {result.rho_condensed.max():.3g} condensed"
        lines.append(f"{line}; weak coupling (rho < 1, {which} basis) at {spans} Hz")
    for row in result.agreement:
        lines.append(f"  {row[0]} vs {row[1]}, {row[2]}: median error {row[3]} (rho < 1), {row[5]} (rho >= 1)")
    budget = getattr(result, "accuracy", None)
    if budget:
        d = result.direct.frequencies
        lines.append(f"  accuracy budget against the direct FE solution ({d.size} frequencies {d[0]:g}-{d[-1]:g} Hz; "
                     f"median / p95 / max error, max 1/3-octave band error, max rho):")
        for row in budget:
            lines.append(f"    {row.label}, {row.output}: {100 * row.median:.3g} % / {100 * row.p95:.3g} % / "
                         f"{100 * row.max:.3g} %, {row.band_db:.2f} dB, rho {row.rho_max:.3g}")
    system = getattr(result, "mount_system", None)
    if system is not None:
        g, match = system.grounded, system.coupled.grounded_match
        lines.append("  mount system: grounded rigid-body modes (Hz, dominant DOF, decoupling) -> matched coupled mode")
        for r in range(6):
            lines.append(f"    {g.frequencies[r]:7.2f} Hz {g.dominant[r]:<9s} {g.decoupling[r]:5.1f} % -> "
                         f"{match.frequencies[r]:7.2f} Hz (MAC {match.mac[r]:.2f})")
        if system.torque_roll_axis is not None:
            a = system.torque_roll_axis
            lines.append(f"    torque roll axis ({a[0]:.3f}, {a[1]:.3f}, {a[2]:.3f}), residual {system.tra_residual:.3g}")
        flagged = system.static.flagged
        if flagged:
            names = [result.mounts[i].name or f"mount {i + 1}" for i in flagged]
            lines.append(f"    static deflection over the limit: {', '.join(names)}")
    run = getattr(result, "run_up", None)
    if run is not None:
        quantity = result.case.quantity
        peaks = sorted(((float(run.order_cut(o, 0, quantity).max()), float(o)) for o in run.orders), reverse=True)
        best = ", ".join(f"{o:g} ({level:.3g})" for level, o in peaks[:4] if level > 1e-9 * peaks[0][0])
        lines.append(f"  run-up: {run.rpm.size} speeds {run.rpm[0]:g}-{run.rpm[-1]:g} rpm, {run.orders.size} orders; "
                     f"highest orders at {result.output_names[0]} (max RMS {quantity}, SI): {best}; "
                     f"{result.campbell.critical.shape[0]} critical speeds in the range")
    design = getattr(result, "design", None)
    if design is not None:
        d = design.result
        lines.append(f"  mount optimisation ({d.method}, {'success' if d.success else 'failed'}): {d.objective.label} "
                     f"{d.objective_before:.4g} -> {d.objective_after:.4g} in {d.evaluations} evaluations; "
                     f"the optimised case: {result.files.get('optimized_case')}")
        for c, before, after in zip(d.constraints, d.constraints_before, d.constraints_after):
            lines.append(f"    {c.label}: {before:.4g} -> {after:.4g}")
    tolerance = getattr(result, "tolerance", None)
    if tolerance is not None:
        values = np.asarray(tolerance.dataset["metrics"].values)[:, 0]
        p5, p50, p95 = np.percentile(values, [5, 50, 95])
        a = tolerance.dataset.attrs
        share = "" if tolerance.share is None else f"; {100 * tolerance.share:.1f} % within {tolerance.limit:g}"
        lines.append(f"  tolerance study ({a['designs']} designs, {a['where']}, {a['chunks_computed']} of {a['chunks']} "
                     f"chunks computed in {a['seconds']:.1f} s): {tolerance.metric_label} P5 {p5:.4g}, P50 {p50:.4g}, "
                     f"P95 {p95:.4g} (nominal {tolerance.nominal_metric:.4g}){share}; most influential: "
                     + ", ".join(f"{n} ({r:+.2f})" for n, r in tolerance.ranking[:3]))
    for note in result.notes:
        lines.append(f"  note: {note}")
    lines.append("  time: " + ", ".join(f"{k} {v:.1f} s" for k, v in result.timings.items()))
    report = result.files.get("report")
    lines.append(f"  wrote {len(result.files)} files to {Path(result.files['results']).parent}"
                 + (f"; open {report}" if report else ""))
    return lines


def _run(case, output: Path, quiet: bool, plots: bool = True, client: Any = None, store: Any = None) -> int:
    from .study import run_case
    result = run_case(case, output, progress=False if quiet else None, plots=plots, sweep_client=client,
                      sweep_store=store)
    print("\n".join(_summary(result)))
    return 0


def _sweep(args: argparse.Namespace, read_case: Any) -> int:
    case = read_case(args.case)
    if case.sweep is None:
        raise InputError(f"{args.case}: no [sweep] section: `ptcoupling sweep` needs the tolerance study's settings "
                         f"(and a [design] section with its variables and [objective])")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers: expected an integer >= 1, got {args.workers}")
    store = Path(args.output) / "sweep.zarr"
    if store.exists() and not args.resume:
        import shutil
        shutil.rmtree(store)
    if args.resume and not store.exists():
        raise InputError(f"--resume: {str(store)!r} does not exist; run without --resume first")
    client = cluster = None
    try:
        if args.scheduler or args.workers:
            try:
                from dask.distributed import Client
            except ImportError:
                raise InputError("--scheduler/--workers need dask.distributed "
                                 "(pip install 'ptcoupling[distributed]')") from None
            from .sweep import local_cluster
            if args.scheduler:
                client = Client(args.scheduler)
            else:
                cluster = local_cluster(workers=args.workers)
                client = Client(cluster)
        Path(args.output).mkdir(parents=True, exist_ok=True)
        return _run(case, args.output, args.quiet, plots=not args.no_plots, client=client, store=store)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def _info(path: Path, subcase: Optional[int], scale: Optional[str]) -> int:
    from .basis import ModalBasis
    problem = file_problem(path)
    if problem:
        raise InputError(f"file: {str(path)!r} {problem}")
    suffix = path.suffix.lower()
    if suffix != ".op2" and (subcase is not None or scale is not None):
        raise InputError(f"--{'subcase' if subcase is not None else 'scale'}: only for OP2 files, not {path.name!r}")
    if suffix == ".op2":
        basis = ModalBasis.from_op2(path, subcase=subcase, scale=scale)
    elif suffix in (".uff", ".unv"):
        basis = ModalBasis.from_uff(path)
    elif suffix in (".npz", ".h5", ".hdf5"):
        basis = ModalBasis.load(path)
    else:
        raise InputError(f"file: expected .op2, .uff/.unv, .npz or .h5, got {path.name!r}")
    f = basis.frequencies
    modal = f[~basis.residual]
    rigid = int(np.count_nonzero(modal < 1e-3 * max(modal.max(), 1e-300))) if modal.size else 0
    comps = np.bincount(basis.dofs[:, 1], minlength=7)[1:]
    print(f"{path}")
    print(f"  nodes: {basis.node_ids.size} (ids {basis.node_ids.min()}-{basis.node_ids.max()}), "
          f"DOF rows: {basis.n_dofs} (T1-T3 {comps[:3].sum()}, R1-R3 {comps[3:].sum()})")
    eigen = f[~basis.residual]
    if eigen.size:
        print(f"  modes: {eigen.size}, {eigen.min():.6g}-{eigen.max():.6g} Hz, {rigid} rigid-body (0 Hz)")
    else:
        print("  modes: none (residual vectors only)")
    if basis.n_residual:
        pseudo = f[basis.residual]
        print(f"  residual vectors: {basis.n_residual}, pseudo-frequencies {pseudo.min():.6g}-{pseudo.max():.6g} Hz")
    else:
        print("  residual vectors: none")
    print(f"  damping: {'diagonal' if basis.is_diagonal_damping else 'full'} β, "
          f"max ζ {np.max(np.diag(basis.modal_damping_matrix()) / np.maximum(2 * basis.omega, 1e-300)):.3g}")
    print(f"  coordinates: {'yes' if basis.coordinates is not None else 'none in file'}")
    for key, value in basis.metadata.items():
        text = " ".join(str(value).split())      # Nastran titles are padded with blanks
        if text:
            print(f"  {key}: {text}")
    return 0


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings as one line, without the source line of the library that raised them."""
    print(f"ptcoupling: warning: {message}", file=sys.stderr)


def _command(args: argparse.Namespace, read_case: Any) -> int:
    if args.command == "run":
        return _run(read_case(args.case), args.output, args.quiet, plots=not args.no_plots)
    if args.command == "optimize":
        case = read_case(args.case)
        if case.design is None:
            raise InputError(f"{args.case}: no [design] section: `ptcoupling optimize` needs the variables "
                             f"([design] with [[design.variables]]) and an [objective]")
        return _run(case, args.output, args.quiet, plots=not args.no_plots)
    if args.command == "sweep":
        return _sweep(args, read_case)
    if args.command == "demo":
        text = _demo_case_text(args.example)
        if args.print_case:
            print(text, end="")
            return 0
        return _run(read_case(f"{args.example}.toml", text=text), args.output, args.quiet)
    if args.command == "check":
        case = read_case(args.case)
        print(f"{args.case}: ok ({case.title}; chassis {case.source}; methods {', '.join(case.methods)})")
        return 0
    if args.command == "info":
        return _info(args.file, args.subcase, args.scale)
    return 2  # pragma: no cover - argparse rejects unknown commands


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of the ``ptcoupling`` command; returns the exit status."""
    args = _parser().parse_args(argv)
    from .case import read_case
    shown, warnings.showwarning = warnings.showwarning, _show_warning
    try:
        status = _command(args, read_case)
        # Written out here, so that a closed pipe is met inside the handlers below and not by
        # the interpreter's flush at exit.
        sys.stdout.flush()
        return status
    except InputError as err:
        print(f"ptcoupling: error: {err}", file=sys.stderr)
        return 2
    except ImportError as err:
        print(f"ptcoupling: error: {err}", file=sys.stderr)
        return 2
    except MemoryError as err:
        print(f"ptcoupling: error: {err or 'out of memory'}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ptcoupling: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (`ptcoupling info ... | head`): stop writing, no traceback, and
        # keep the interpreter's own flush at exit from failing too.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        print("ptcoupling: error: standard output was closed before the end", file=sys.stderr)
        return 2
    except OSError as err:
        # A file that cannot be written: a folder where a file goes, a full disk, no permission
        # (an atomic replacement names the temporary file first and the target second).
        name = err.filename2 or err.filename
        where = f"{os.fspath(name)!r}: " if name else ""
        print(f"ptcoupling: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    finally:
        warnings.showwarning = shown


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
