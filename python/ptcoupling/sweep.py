"""Design sweeps: many designs of a :class:`~ptcoupling.DesignSpace`, in process or on Dask.

- Generators of designs (D, P): :func:`grid`, :func:`latin_hypercube`, :func:`sobol`
  (scipy.stats.qmc) and :func:`monte_carlo` for production tolerances.
- :func:`run`: the designs in chunks (each chunk one batched call of the core,
  :meth:`DesignSpace.evaluate`), in process or as tasks of a ``dask.distributed`` cluster, into
  an xarray Dataset or a Zarr store that a rerun completes.
- Post-processing: :func:`envelope` (percentiles over the designs of an output's level),
  :func:`share_within` (the share of designs meeting a limit), :func:`ranking` (a global
  sensitivity ranking by Spearman's rank correlation).
- :func:`mapper`: a map over a Dask client, for ``optimize(..., method="differential_evolution",
  options={"workers": mapper(client)})``.

What every task needs — the powertrain, the mounts, the chassis rows at the mounts, outputs and
loads, the modes and damping (never the whole Φ), the frequencies, loads and metrics — travels
to each worker once (``client.scatter(..., broadcast=True)``); a task carries only its designs.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import time
import warnings
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from . import _progress
from .basis import ModalBasis
from .batch import KEEP, BATCH_METHODS, evaluate
from .errors import InputError, PtcouplingError
from ._validate import frequencies as _frequencies, integer, is_sequence, real_array
from .model import CoupledModel

#: Labels of the six CG components and of the three global axes in the datasets.
DOF_LABELS = ("x", "y", "z", "rx", "ry", "rz")
AXIS_LABELS = ("x", "y", "z")
DISTRIBUTIONS = ("normal", "uniform")
#: Bytes of response a chunk of designs holds at most, by default (chunks are tasks and
#: the unit of a store's writes).
CHUNK_BYTES = 64 << 20
#: Default chunks per worker: enough to balance the load and show progress.
CHUNKS_PER_WORKER = 8


# -- generators ------------------------------------------------------------------------------
def _samples(samples: Any, name: str = "samples") -> int:
    n = integer(samples, name)
    if n < 1:
        raise InputError(f"{name}: expected an integer >= 1, got {n}")
    return n


def grid(space: Any, levels: Any) -> np.ndarray:
    """Every combination of ``levels`` values per variable, evenly spread between the bounds
    (in the logarithm for ``scale="log"`` variables).

    Parameters
    ----------
    space : DesignSpace
    levels : int or sequence of int
        Values per variable (>= 1; 1 gives the midpoint), one count for all or one per variable.

    Returns
    -------
    ndarray, shape (Π levels, P)
        The first variable varies slowest.
    """
    pv = len(space)
    counts = [levels] * pv if not is_sequence(levels) else list(levels)
    if len(counts) != pv:
        raise InputError(f"levels: expected one count or {pv} (one per variable), got {len(counts)}")
    counts = [_samples(c, f"levels[{i}]") for i, c in enumerate(counts)]
    axes = [np.linspace(0.0, 1.0, c) if c > 1 else np.array([0.5]) for c in counts]
    mesh = np.meshgrid(*axes, indexing="ij")
    return space.from_unit(np.stack([m.reshape(-1) for m in mesh], axis=1))


def latin_hypercube(space: Any, samples: Any, seed: Any = None) -> np.ndarray:
    """A Latin hypercube between the bounds (scipy.stats.qmc.LatinHypercube): each variable's
    range (in the logarithm for ``scale="log"``) cut into ``samples`` equal strata, one design in
    each.

    Parameters
    ----------
    space : DesignSpace
    samples : int
    seed : int, optional

    Returns
    -------
    ndarray, shape (samples, P)
    """
    from scipy.stats import qmc
    n = _samples(samples)
    return space.from_unit(qmc.LatinHypercube(d=len(space), seed=_seed(seed)).random(n))


def sobol(space: Any, samples: Any, seed: Any = None) -> np.ndarray:
    """A scrambled Sobol' sequence between the bounds (scipy.stats.qmc.Sobol). Its balance
    properties hold for a power of 2 samples; other counts take the first ``samples`` points.

    Parameters
    ----------
    space : DesignSpace
    samples : int
    seed : int, optional

    Returns
    -------
    ndarray, shape (samples, P)
    """
    from scipy.stats import qmc
    n = _samples(samples)
    engine = qmc.Sobol(d=len(space), scramble=True, seed=_seed(seed))
    m = int(math.ceil(math.log2(n)))
    return space.from_unit(engine.random_base2(m)[:n])


def _seed(seed: Any) -> Optional[int]:
    return None if seed is None else integer(seed, "seed")


def monte_carlo(space: Any, nominal: Any = None, tolerances: Any = 15.0, samples: Any = 1000,
                seed: Any = None, distribution: str = "normal") -> np.ndarray:
    """Production scatter of the variables about a nominal design.

    Each variable varies independently by ``tolerances`` percent of its nominal value:
    ``"normal"``: a normal distribution whose standard deviation is a third of the tolerance
    (99.7 % of parts within ±tolerance), truncated at the space's bounds; ``"uniform"``: uniform
    over ±tolerance. The samples are a Latin hypercube in probability (scipy.stats.qmc) mapped
    through the distribution's inverse (scipy.stats): each variable's sample is stratified.

    Parameters
    ----------
    space : DesignSpace
    nominal : array_like, shape (P,), optional
        The nominal design (default ``space.x0``).
    tolerances : float or array_like of shape (P,)
        Percent of the nominal value, >= 0 (a variable with a zero nominal, a position or an
        angle, needs a zero tolerance).
    samples : int
    seed : int, optional
    distribution : {"normal", "uniform"}

    Returns
    -------
    ndarray, shape (samples, P)
        Inside the bounds (a uniform range that leaves them raises an InputError).
    """
    from scipy.stats import qmc, truncnorm, uniform
    pv = len(space)
    x0 = space.x0 if nominal is None else space.check(nominal, "nominal")
    tol = real_array(tolerances, "tolerances", None, nonnegative=True)
    if tol.ndim == 0:
        tol = np.full(pv, float(tol))
    elif tol.shape != (pv,):
        raise InputError(f"tolerances: expected one percentage or {pv} (one per variable), got shape {tol.shape}")
    if not isinstance(distribution, str) or distribution not in DISTRIBUTIONS:
        raise InputError(f"distribution: expected one of {', '.join(DISTRIBUTIONS)}, got {distribution!r}")
    n = _samples(samples)
    b = space.bounds
    half = np.abs(x0) * tol / 100.0
    for p, v in enumerate(space.variables):
        if x0[p] == 0 and tol[p] > 0:
            raise InputError(f"tolerances[{p}] ({v.name}): a percentage of a zero nominal value is zero; "
                             "give this variable a zero tolerance")
        if distribution == "uniform" and (x0[p] - half[p] < b[p, 0] - 1e-12 * abs(x0[p])
                                          or x0[p] + half[p] > b[p, 1] + 1e-12 * abs(x0[p])):
            raise InputError(f"tolerances[{p}] ({v.name}): ±{tol[p]:g} % of {x0[p]:g} leaves the bounds "
                             f"({v.lower:g}, {v.upper:g})")
    u = qmc.LatinHypercube(d=pv, seed=_seed(seed)).random(n)
    out = np.repeat(x0[None], n, axis=0)
    for p in range(pv):
        if half[p] == 0:
            continue
        if distribution == "uniform":
            out[:, p] = uniform(loc=x0[p] - half[p], scale=2 * half[p]).ppf(u[:, p])
        else:
            sigma = half[p] / 3.0
            lo, hi = (b[p, 0] - x0[p]) / sigma, (b[p, 1] - x0[p]) / sigma
            out[:, p] = truncnorm(lo, hi, loc=x0[p], scale=sigma).ppf(u[:, p])
    return np.clip(out, b[:, 0], b[:, 1])


# -- the work of one chunk --------------------------------------------------------------------
#: Tasks this process has received (unpickled): the broadcast sends each worker one.
_TASKS_RECEIVED = 0


def tasks_received() -> int:
    """How many sweep tasks this process has been sent (each worker should get one per sweep)."""
    return _TASKS_RECEIVED


class _SweepTask:
    """What every chunk of a sweep needs: the design space on a model reduced to the chassis rows
    it uses, and the sweep's arguments. Pickled once per worker; the model's core is built
    again there, once."""

    def __init__(self, space: Any, frequencies: np.ndarray, powertrain_load: Any, chassis_load: Any,
                 outputs: List[Tuple[int, int]], method: str, metrics: List[Any], keep: Tuple[str, ...]) -> None:
        self.space = space
        self.frequencies = frequencies
        self.powertrain_load = powertrain_load
        self.chassis_load = chassis_load
        self.outputs = outputs
        self.method = method
        self.metrics = metrics
        self.keep = keep

    def compute(self, designs: np.ndarray, start: int = 0) -> Dict[str, np.ndarray]:
        """The chunk of ``designs`` that begins at design ``start`` of the sweep (an error names
        the sweep's design, not the chunk's)."""
        try:
            r = evaluate(self.space, designs, self.frequencies, self.powertrain_load, self.chassis_load,
                         self.outputs, self.method, self.metrics, self.keep)
        except PtcouplingError as err:
            found = re.match(r"design (\d+): (.*)", str(err), re.S)
            if found is None or start == 0:
                raise
            raise type(err)(f"design {start + int(found[1])}: {found[2]}") from None
        out = {"metrics": r.metrics}
        for k in self.keep:
            out[k] = getattr(r, k)
        return out

    def __getstate__(self) -> Dict[str, Any]:
        model: CoupledModel = self.space.base_model
        basis = model.chassis
        space = self.space._on_model(model)
        space._base = None
        state = dict(self.__dict__)
        state["space"] = space
        state["model"] = (model.powertrain, model.mounts, basis.shapes, basis.frequencies, _damping(basis),
                          basis.dofs, model._route_request)
        return state

    def __setstate__(self, state: Dict[str, Any]) -> None:
        global _TASKS_RECEIVED
        powertrain, mounts, shapes, frequencies, damping, dofs, route = state.pop("model")
        basis = ModalBasis(shapes, frequencies, damping_matrix=damping, dofs=dofs)
        space = state["space"]
        space._base = CoupledModel(powertrain, mounts, basis, route=route)
        self.__dict__.update(state)
        _TASKS_RECEIVED += 1


def _reduced_model(model: CoupledModel, dofs: List[Tuple[int, int]]) -> CoupledModel:
    """The model on a basis holding only the rows of ``dofs`` and of the mounts' nodes (the
    same values, so the same results to the bit)."""
    basis = model.chassis
    wanted = [(m.node, c) for m in model.mounts for c in (1, 2, 3)] + list(dofs)
    rows = sorted({basis.row(node, comp, "dof") for node, comp in wanted})
    damping = _damping(basis)
    reduced = ModalBasis(basis.shapes[rows], basis.frequencies, damping_matrix=damping, dofs=basis.dofs[rows])
    return CoupledModel(model.powertrain, model.mounts, reduced, route=model._route_request)


def _damping(basis: ModalBasis) -> np.ndarray:
    """β as the basis holds it: its diagonal (n,) or the full matrix (n, n), rad/s."""
    return basis.modal_damping_diagonal() if basis.is_diagonal_damping else basis.modal_damping_matrix()


def _load_dofs(chassis_load: Any) -> List[Tuple[int, int]]:
    return [tuple(k) for k in chassis_load] if chassis_load else []      # type: ignore[misc]


def _metric_dofs(metrics: Sequence[Any]) -> List[Tuple[int, int]]:
    from .objectives import Maximum, Sum
    out: List[Tuple[int, int]] = []
    for m in metrics:
        if isinstance(m, Sum):
            out += _metric_dofs([o for _, o in m.terms])
        elif isinstance(m, Maximum):
            out += _metric_dofs(m.objectives)
        else:
            out += [tuple(o) for o in getattr(m, "outputs", [])]           # type: ignore[misc]
            out += _load_dofs(getattr(m, "chassis_load", None))
    return out


def _run_chunk(task: _SweepTask, designs: np.ndarray, start: int = 0) -> Dict[str, np.ndarray]:
    """A Dask task: one chunk of designs, the first being design ``start`` of the sweep."""
    return task.compute(designs, start)


# -- the sweep ---------------------------------------------------------------------------------
def run(space: Any, designs: Any, frequencies: Any, powertrain_load: Any = None, chassis_load: Any = None,
        outputs: Sequence[Tuple[int, int]] = (), method: str = "exact", metrics: Any = (), client: Any = None,
        store: Any = None, chunk: Optional[int] = None, progress: Any = True,
        keep: Sequence[str] = KEEP, overwrite: bool = False) -> Any:
    """Sweeps many designs, in process or on a Dask cluster, into an xarray Dataset.

    The designs are cut into chunks; each chunk is one batched call of the core
    (:meth:`DesignSpace.evaluate`) and, with a cluster, one task. The results equal
    ``space.evaluate`` on the same chunks to the bit, wherever they ran.

    Parameters
    ----------
    space : DesignSpace
    designs : array_like, shape (D, P)
        From :func:`grid`, :func:`latin_hypercube`, :func:`sobol`, :func:`monte_carlo` or any.
    frequencies, powertrain_load, chassis_load, outputs, method, metrics, keep
        As :meth:`DesignSpace.evaluate`.
    client : None, "local", a scheduler address or dask.distributed.Client
        None: in this process (the core's threads use every core). ``"local"``: a
        ``LocalCluster`` of worker processes started for this sweep and closed after it, one
        core thread each (workers × threads = cores). An address (``"tcp://host:8786"``): a
        client of that scheduler for this sweep. A ``Client`` is used as given. The workers need
        ptcoupling installed.
    store : path, optional
        A Zarr store (a folder) the results stream into, chunk by chunk, chunked by design:
        a rerun of the same sweep on the same store computes only the chunks it lacks (after an
        interruption, or a failure). Default: an in-memory Dataset.
    chunk : int, optional
        Designs per chunk; default: about eight chunks per worker (or per core in process),
        each holding at most 64 MiB of response.
    progress : bool or callable, default True
        A progress bar on stderr; or ``progress(done, total)`` called after each chunk (an
        exception it raises stops the sweep; the chunks done stay in the store).
    overwrite : bool, default False
        Replace a store that holds another sweep (by default that is an InputError).

    Returns
    -------
    xarray.Dataset
        Data variables ``powertrain`` (design, frequency, dof), ``outputs`` (design, frequency,
        output), ``mount_forces`` (design, frequency, mount, axis) — those kept — and
        ``metrics`` (design, metric); coordinates the designs' values ``design_table`` (design,
        variable), ``variable``, ``frequency`` (Hz), ``output`` ("node:component"), ``metric``
        (labels). Attributes: a summary (designs, chunks computed, seconds, designs per second,
        workers). With a store, the Dataset is opened from it (lazily, with dask).
    """
    x = space.check_designs(designs)
    f = _frequencies(frequencies)
    if not isinstance(method, str) or method not in BATCH_METHODS:
        raise InputError(f"method: expected one of {', '.join(BATCH_METHODS)}, got {method!r}")
    from .batch import _keep, _metric_list
    keep_t = _keep(keep)
    metric_list = _metric_list(metrics)
    labels = space.base_model._output_rows(outputs)[1]
    if x.shape[0] == 0:
        raise InputError("designs: expected at least one design")
    own_cluster = None
    if client is None:
        workers = max(1, os.cpu_count() or 1)
    else:
        client, own_cluster = _client(client)
    try:
        if client is not None:
            workers = max(1, len(client.scheduler_info(n_workers=-1)["workers"]))
        return _run_chunks(space, x, f, labels, powertrain_load, chassis_load, method, metric_list, keep_t, client,
                           workers, store, chunk, progress, overwrite)
    finally:
        if own_cluster is not None:
            client.close()
            own_cluster.close()


def _run_chunks(space: Any, x: np.ndarray, f: np.ndarray, labels: List[Tuple[int, int]], powertrain_load: Any,
                chassis_load: Any, method: str, metric_list: List[Any], keep_t: Tuple[str, ...], client: Any,
                workers: int, store: Any, chunk: Any, progress: Any, overwrite: bool) -> Any:
    """The body of :func:`run`, once the client is there (run closes one it made)."""
    import xarray as xr
    d, nm = x.shape[0], len(space.base_model.mounts)
    # What a chunk's designs hold while they are solved: the call's response (kept or not) and
    # each batched metric's own sweep, twice over (the core's arrays and numpy's copies).
    entries = f.size * (6 + len(labels) + 3 * nm) + sum(
        np.size(getattr(m, "frequencies", [])) * (len(getattr(m, "outputs", [])) + 3 * nm) for m in metric_list)
    size = _chunk_size(chunk, d, workers, 2 * 16 * entries + 8 * max(1, len(metric_list)))
    if store is not None and chunk is None:
        size = _stored_chunk(os.fspath(store), d, size)
    starts = list(range(0, d, size))
    dofs = list(labels) + _load_dofs(chassis_load) + _metric_dofs(metric_list)
    reduced = space._on_model(_reduced_model(space.base_model, dofs))
    task = _SweepTask(reduced, f, powertrain_load, chassis_load, list(labels), method, metric_list, keep_t)
    layout = _Layout(x, space.names, f, labels, nm, [m.label for m in metric_list], keep_t, size)
    if store is not None:
        layout.identity = _identity(task)
    done = np.zeros(len(starts), dtype=bool)
    if store is not None:
        try:
            import dask.array  # noqa: F401
            import zarr  # noqa: F401
        except ImportError:
            raise InputError("store: a Zarr store needs zarr and dask (pip install 'ptcoupling[distributed]')") from None
        store = os.fspath(store)
        done = layout.open_store(store, overwrite)
    todo = [c for c in range(len(starts)) if not done[c]]
    results: Dict[int, Dict[str, np.ndarray]] = {}
    started = time.perf_counter()
    callback = progress if callable(progress) else None
    bar = _progress.Progress("design sweep", total=len(starts), enabled=bool(progress) and callback is None)
    bar.done = len(starts) - len(todo)

    def finished(c: int, part: Dict[str, np.ndarray]) -> None:
        if store is not None:
            layout.write(store, c, starts[c], part)
        else:
            results[c] = part
        bar.update()
        if callback is not None:
            callback(bar.done, len(starts))

    with bar:
        if client is None:
            for c in todo:
                finished(c, task.compute(x[starts[c]:starts[c] + size], starts[c]))
        else:
            _distributed(client, task, x, starts, size, todo, finished)
    computed = sum(min(size, d - starts[c]) for c in todo)
    elapsed = time.perf_counter() - started
    bar.stage(f"{computed} of {d} designs computed ({len(todo)} chunks of {size}), "
              f"{computed / elapsed if elapsed > 0 else float('inf'):.0f} designs/s, "
              f"{'in process' if client is None else f'{workers} Dask workers'}")
    seconds = time.perf_counter() - started
    summary = {"designs": d, "chunks": len(starts), "chunks_computed": len(todo), "chunk_designs": size,
               "seconds": seconds, "designs_per_second": (sum(min(size, d - starts[c]) for c in todo) / seconds
                                                          if seconds > 0 else float("inf")),
               "workers": workers, "where": "in process" if client is None else "dask"}
    if store is not None:
        ds = xr.open_zarr(store)
    else:
        ds = layout.dataset({k: np.concatenate([results[c][k] for c in range(len(starts))]) for k in
                             ("metrics",) + keep_t})
    ds.attrs.update(summary)
    return ds


def _stored_chunk(store: str, designs: int, default: int) -> int:
    """The chunk size of an existing store of a sweep (a resumed sweep keeps its chunks, whatever
    the workers now), else ``default``."""
    if not os.path.exists(store):
        return default
    try:
        import xarray as xr
        size = int(xr.open_zarr(store).attrs.get("chunk_designs", default))
    except Exception:           # not a sweep's store: open_store says so
        return default
    return size if 1 <= size <= designs else default


def _chunk_size(chunk: Any, designs: int, workers: int, per_design: int) -> int:
    if chunk is not None:
        size = integer(chunk, "chunk")
        if size < 1:
            raise InputError(f"chunk: expected an integer >= 1, got {size}")
        return min(size, designs)
    balanced = math.ceil(designs / (CHUNKS_PER_WORKER * workers))
    return max(1, min(balanced, CHUNK_BYTES // max(per_design, 1)))


def _client(client: Any) -> Tuple[Any, Any]:
    """The Dask client to use, and the cluster started for it (None when given)."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise InputError("client: a Dask cluster needs dask.distributed "
                         "(pip install 'ptcoupling[distributed]')") from None
    if isinstance(client, str) and client == "local":
        cores = max(1, os.cpu_count() or 1)
        cluster = local_cluster(workers=cores)
        return Client(cluster), cluster
    if isinstance(client, str) and "://" in client:
        # A scheduler's address: a client for this sweep, closed after it (the cluster stays).
        try:
            own = Client(client, timeout=30)
        except (OSError, TimeoutError) as err:
            raise InputError(f"client: cannot reach the scheduler at {client!r} ({err})") from None
        return own, _Closing(own)
    if isinstance(client, Client):
        return client, None
    raise InputError(f"client: expected None, 'local', a scheduler address ('tcp://host:8786') or a "
                     f"dask.distributed.Client, got {client!r}")


class _Closing:
    """What run closes after a sweep on a client it made for a scheduler address."""

    def __init__(self, client: Any) -> None:
        self.client = client

    def close(self) -> None:
        pass                      # run closes the client itself; the cluster is not ours


def local_cluster(workers: Optional[int] = None, threads: Optional[int] = None, **options: Any) -> Any:
    """A ``dask.distributed.LocalCluster`` of worker processes for sweeps: ``workers`` processes
    (default: one per core), each with one Dask thread and ``threads`` core threads (default:
    cores // workers, so that workers × threads = cores).

    Parameters
    ----------
    workers, threads : int, optional
    **options
        Passed to ``LocalCluster`` (``dashboard_address=":0"``, a free port, by default).
    """
    from dask.distributed import LocalCluster
    cores = max(1, os.cpu_count() or 1)
    n = cores if workers is None else integer(workers, "workers")
    if n < 1:
        raise InputError(f"workers: expected an integer >= 1, got {n}")
    t = max(1, cores // n) if threads is None else integer(threads, "threads")
    if t < 1:
        raise InputError(f"threads: expected an integer >= 1, got {t}")
    import dask
    env = {"RAYON_NUM_THREADS": str(t), "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1", "PTCOUPLING_QUIET": "1"}
    options.setdefault("dashboard_address", ":0")
    # Dask's nanny sets MALLOC_TRIM_THRESHOLD_ in its workers, which turns off glibc's adaptive
    # mmap threshold: the core's per-chunk arrays would then be mapped and faulted in afresh
    # every time. The workers keep the allocator's defaults, as in process; and starting the
    # cluster leaves this process's environment as it was.
    spawn = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items()
             if k != "MALLOC_TRIM_THRESHOLD_"}
    saved = dict(os.environ)
    try:
        with dask.config.set({"distributed.nanny.pre-spawn-environ": spawn}):
            return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, env=env, **options)
    finally:
        for key in set(os.environ) - set(saved):
            del os.environ[key]
        os.environ.update(saved)


def _distributed(client: Any, task: _SweepTask, x: np.ndarray, starts: List[int], size: int, todo: List[int],
                 finished: Callable[[int, Dict[str, np.ndarray]], None]) -> None:
    from dask.distributed import as_completed
    shared = client.scatter(task, broadcast=True, hash=False)
    futures = {}
    for c in todo:
        fut = client.submit(_run_chunk, shared, x[starts[c]:starts[c] + size], starts[c], pure=False)
        futures[fut] = c
    try:
        for fut in as_completed(list(futures)):
            finished(futures[fut], fut.result())
            fut.release()
    except BaseException:
        client.cancel(list(futures))
        raise
    finally:
        client.cancel([shared])


def _hash_array(h: Any, a: Any) -> None:
    arr = np.ascontiguousarray(np.asarray(a))
    h.update(repr((arr.dtype.str, arr.shape)).encode())
    h.update(arr.tobytes())


def _hash_value(h: Any, value: Any) -> None:
    """Feeds ``value`` (arrays, numbers, strings, mappings, sequences, plain objects) to the hash."""
    if isinstance(value, np.ndarray):
        _hash_array(h, value)
    elif isinstance(value, dict):
        for k in sorted(value, key=repr):
            h.update(repr(k).encode())
            _hash_value(h, value[k])
    elif isinstance(value, (list, tuple)):
        h.update(f"[{len(value)}".encode())
        for v in value:
            _hash_value(h, v)
    elif value is None or isinstance(value, (bool, int, float, complex, str, bytes)):
        h.update(repr(value).encode())
    elif hasattr(value, "__dict__"):
        h.update(type(value).__qualname__.encode())
        _hash_value(h, {k: v for k, v in vars(value).items() if not k.startswith("_")})
    else:
        h.update(repr(value).encode())


def _identity(task: "_SweepTask") -> bytes:
    """What a sweep's results depend on besides its layout: the method, loads, metrics (their
    public fields), the variables and the reduced model (powertrain, mounts, rows, modes, damping)."""
    h = hashlib.sha256()
    model = task.space.base_model
    basis = model.chassis
    _hash_value(h, [task.method, task.powertrain_load, task.chassis_load, task.metrics, task.space.variables,
                    model.powertrain, model.mounts, basis.shapes, basis.frequencies, _damping(basis), basis.dofs])
    return h.digest()


class _Layout:
    """The Dataset of a sweep: its arrays, coordinates and chunks, in memory or in a store."""

    def __init__(self, x: np.ndarray, names: List[str], f: np.ndarray, labels: List[Tuple[int, int]], nm: int,
                 metric_labels: List[str], keep: Tuple[str, ...], size: int) -> None:
        self.x, self.names, self.f, self.labels = x, names, f, labels
        self.nm, self.metric_labels, self.keep, self.size = nm, metric_labels, keep, size
        self.chunks = math.ceil(x.shape[0] / size)
        #: The rest of what the results depend on (set by run: :func:`_identity`).
        self.identity = b""

    def dims(self) -> Dict[str, Tuple[Tuple[str, ...], Tuple[int, ...]]]:
        d, nf, k, m = self.x.shape[0], self.f.size, len(self.labels), len(self.metric_labels)
        out = {"metrics": (("design", "metric"), (d, m))}
        shapes = {"powertrain": (("design", "frequency", "dof"), (d, nf, 6)),
                  "outputs": (("design", "frequency", "output"), (d, nf, k)),
                  "mount_forces": (("design", "frequency", "mount", "axis"), (d, nf, self.nm, 3))}
        out.update({name: shapes[name] for name in self.keep})
        return out

    def coords(self) -> Dict[str, Any]:
        return {"design": np.arange(self.x.shape[0]), "variable": list(self.names),
                "design_table": (("design", "variable"), self.x), "frequency": self.f,
                "output": [f"{n}:{c}" for n, c in self.labels], "metric": list(self.metric_labels),
                "dof": list(DOF_LABELS), "mount": np.arange(self.nm), "axis": list(AXIS_LABELS)}

    def dataset(self, arrays: Dict[str, np.ndarray]) -> Any:
        import xarray as xr
        data = {name: (dims, arrays[name]) for name, (dims, _) in self.dims().items()}
        ds = xr.Dataset(data, coords=self.coords())
        ds["frequency"].attrs["units"] = "Hz"
        return ds

    def _fingerprint(self) -> str:
        """A hash of everything the results depend on: the designs, frequencies, method, loads,
        outputs, metrics, chunks, the variables and the (reduced) model."""
        h = hashlib.sha256()
        for a in (self.x, self.f):
            _hash_array(h, a)
        h.update(repr((self.names, self.labels, self.nm, self.metric_labels, self.keep, self.size)).encode())
        h.update(self.identity)
        return h.hexdigest()

    def open_store(self, store: str, overwrite: bool) -> np.ndarray:
        """The store's finished chunks, after creating it (metadata only) if it is new."""
        import dask.array as da
        import xarray as xr
        if os.path.exists(store) and not overwrite:
            try:
                old = xr.open_zarr(store)
            except Exception as err:          # not a store of ours: never overwritten silently
                raise InputError(f"store: {store!r} exists and is not a sweep's Zarr store ({err}); "
                                 "pass overwrite=True or another path") from None
            if old.attrs.get("sweep") != self._fingerprint():
                raise InputError(f"store: {store!r} holds another sweep (other designs, frequencies, outputs, "
                                 "metrics or chunks); pass overwrite=True or another path")
            return np.asarray(old["computed"].values, dtype=bool)
        data = {}
        encoding = {}
        for name, (dims, shape) in self.dims().items():
            chunks = (self.size,) + shape[1:]
            dtype = np.float64 if name == "metrics" else np.complex128
            data[name] = (dims, da.zeros(shape, dtype=dtype, chunks=chunks))
            encoding[name] = {"chunks": chunks}
        # Written now (numpy), not left to the fill value: a chunk is done only once marked.
        data["computed"] = (("chunk",), np.zeros(self.chunks, dtype=bool))
        encoding["computed"] = {"chunks": (1,)}
        ds = xr.Dataset(data, coords=self.coords())
        ds["frequency"].attrs["units"] = "Hz"
        ds.attrs["sweep"] = self._fingerprint()
        ds.attrs["chunk_designs"] = self.size
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            ds.to_zarr(store, mode="w", compute=False, encoding=encoding, zarr_format=2)
        return np.zeros(self.chunks, dtype=bool)

    def write(self, store: str, c: int, start: int, part: Dict[str, np.ndarray]) -> None:
        """One chunk's arrays into its region, then its mark (a chunk is marked only once whole)."""
        import xarray as xr
        dims = self.dims()
        stop = start + part["metrics"].shape[0]
        ds = xr.Dataset({name: (dims[name][0], part[name]) for name in dims})
        ds.to_zarr(store, region={"design": slice(start, stop)})
        xr.Dataset({"computed": (("chunk",), np.array([True]))}).to_zarr(store, region={"chunk": slice(c, c + 1)})


# -- post-processing ---------------------------------------------------------------------------
def _quantity(ds: Any, quantity: str) -> np.ndarray:
    from .objectives import QUANTITIES, _quantity_factor
    if quantity not in QUANTITIES:
        raise InputError(f"quantity: expected one of {', '.join(QUANTITIES)}, got {quantity!r}")
    return _quantity_factor(quantity, np.asarray(ds["frequency"].values))


def _output_label(ds: Any, output: Any) -> str:
    labels = [str(v) for v in ds["output"].values]
    label = output if isinstance(output, str) else f"{output[0]}:{output[1]}"
    if label not in labels:
        raise InputError(f"output: {label!r} is not among the sweep's outputs ({', '.join(labels) or 'none'})")
    return label


def envelope(ds: Any, output: Any, quantity: str = "acceleration", percentiles: Sequence[float] = (5, 50, 95)) -> Any:
    """Percentiles over the designs of an output's level at each frequency.

    Parameters
    ----------
    ds : xarray.Dataset
        From :func:`run` (with ``outputs`` kept).
    output : (node, component) or "node:component"
    quantity : {"acceleration", "velocity", "displacement"}
        The level is the magnitude of this quantity (m/s², m/s, m; rad for rotations).
    percentiles : sequence of float
        In [0, 100].

    Returns
    -------
    xarray.DataArray
        Dims (percentile, frequency).
    """
    import xarray as xr
    if "outputs" not in ds:
        raise InputError("ds: the sweep kept no outputs (keep must include 'outputs')")
    label = _output_label(ds, output)
    p = real_array(percentiles, "percentiles", (None,))
    if (p < 0).any() or (p > 100).any():
        raise InputError("percentiles: expected values in [0, 100]")
    level = np.abs(np.asarray(ds["outputs"].sel(output=label).values) * _quantity(ds, quantity))
    values = np.percentile(level, p, axis=0)
    return xr.DataArray(values, dims=("percentile", "frequency"),
                        coords={"percentile": p, "frequency": ds["frequency"].values},
                        name=f"{quantity} at {label}")


def share_within(ds: Any, limit: Any, metric: Any = None, output: Any = None,
                 quantity: str = "acceleration") -> float:
    """The share of designs that meet a limit (0 to 1).

    Either a metric's value <= ``limit`` (``metric`` its label or index), or an output's level
    <= ``limit`` at every frequency (``limit`` a number or an array (F,) over the frequencies).
    """
    if (metric is None) == (output is None):
        raise InputError("metric, output: give one of them")
    if metric is not None:
        labels = [str(v) for v in ds["metric"].values]
        j = metric if isinstance(metric, (int, np.integer)) else (labels.index(metric) if metric in labels else -1)
        if not 0 <= j < len(labels):
            raise InputError(f"metric: {metric!r} is not among the sweep's metrics ({'; '.join(labels) or 'none'})")
        values = np.asarray(ds["metrics"].values)[:, j]
        return float(np.mean(values <= float(limit)))
    label = _output_label(ds, output)
    level = np.abs(np.asarray(ds["outputs"].sel(output=label).values) * _quantity(ds, quantity))
    lim = np.broadcast_to(np.asarray(limit, dtype=np.float64), level.shape[1:])
    return float(np.mean((level <= lim).all(axis=1)))


def ranking(ds: Any, metric: Any = 0) -> List[Tuple[str, float]]:
    """The variables ranked by their influence on a metric: Spearman's rank correlation
    (scipy.stats.spearmanr) of each variable with the metric over the designs, largest
    magnitude first. Meaningful for independent samples (Monte Carlo, Latin hypercube, Sobol').

    Returns
    -------
    list of (variable name, correlation in [-1, 1])
    """
    from scipy.stats import spearmanr
    labels = [str(v) for v in ds["metric"].values]
    j = metric if isinstance(metric, (int, np.integer)) else (labels.index(metric) if metric in labels else -1)
    if not 0 <= j < len(labels):
        raise InputError(f"metric: {metric!r} is not among the sweep's metrics ({'; '.join(labels) or 'none'})")
    y = np.asarray(ds["metrics"].values)[:, j]
    table = np.asarray(ds["design_table"].values)
    names = [str(v) for v in ds["variable"].values]
    out = []
    for p, name in enumerate(names):
        col = table[:, p]
        if np.ptp(col) == 0 or np.ptp(y) == 0:
            out.append((name, 0.0))
            continue
        out.append((name, float(spearmanr(col, y).statistic)))
    return sorted(out, key=lambda t: -abs(t[1]))


def mapper(client: Any) -> Callable[[Callable[[Any], Any], Any], List[Any]]:
    """A map over a Dask client's workers, for ``scipy.optimize.differential_evolution``'s
    ``workers``: ``optimize(space, objective, constraints, method="differential_evolution",
    options={"workers": mapper(client)})``.

    Called by :func:`ptcoupling.optimize` with a population, it sends the design space, the
    objective and the constraints to each worker once and the population as a few batched chunks
    (one :meth:`DesignSpace.evaluate` each, objective and constraints as its metrics); the
    evaluations are recorded in the result's history as in process. Any other function is mapped
    one task per item, results in order.

    Parameters
    ----------
    client : dask.distributed.Client
    """
    try:
        from dask.distributed import Client
    except ImportError:
        raise InputError("client: a Dask map needs dask.distributed (pip install 'ptcoupling[distributed]')") from None
    if not isinstance(client, Client):
        raise InputError(f"client: expected a dask.distributed.Client, got {client!r}")
    return _DaskMap(client)


class _DaskMap:
    def __init__(self, client: Any) -> None:
        self.client = client
        self._shared: Optional[Tuple[Any, Any]] = None

    def __call__(self, func: Callable[[Any], Any], items: Any) -> List[Any]:
        return self.client.gather(self.client.map(func, list(items), pure=False))

    def population(self, problem: Any, us: List[Any]) -> List[float]:
        """Evaluates the designs ``us`` (normalised coordinates) of an optimisation's problem on
        the workers and records them in its history."""
        space = problem.space
        if self._shared is None or self._shared[0] is not problem:
            if self._shared is not None:
                self.client.cancel([self._shared[1]])
            metrics = [problem.objective] + [c.objective for c in problem.constraints]
            reduced = space._on_model(_reduced_model(space.base_model, _metric_dofs(metrics)))
            task = _SweepTask(reduced, np.zeros(0), None, None, [], "exact", metrics, ())
            self._shared = (problem, self.client.scatter(task, broadcast=True, hash=False))
        shared = self._shared[1]
        x = space.from_unit(np.array(us))
        workers = max(1, len(self.client.scheduler_info(n_workers=-1)["workers"]))
        size = max(1, math.ceil(len(us) / workers))
        futures = [self.client.submit(_run_chunk, shared, x[a:a + size], a, pure=False) for a in range(0, len(us), size)]
        values = np.concatenate([part["metrics"] for part in self.client.gather(futures)])
        for u, row in zip(us, values):
            problem.record(np.asarray(u, dtype=np.float64), float(row[0]), row[1:])
        return [float(v) for v in values[:, 0]]


__all__ = ["AXIS_LABELS", "DISTRIBUTIONS", "DOF_LABELS", "envelope", "grid", "latin_hypercube", "local_cluster",
           "mapper", "monte_carlo", "ranking", "run", "share_within", "sobol", "tasks_received"]
