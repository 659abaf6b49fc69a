"""Mount optimisation with the flexible chassis: scipy's optimisers on a DesignSpace."""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .design import DesignSpace
from .errors import InputError
from .mount import Mount
from ._validate import real_scalar
from .objectives import Constraint, Objective

METHODS = ("SLSQP", "trust-constr", "differential_evolution")
#: Designs whose values an optimisation keeps (scipy asks for each design's value, gradient and
#: constraints in turn; a differential-evolution population is evaluated as a whole first).
CACHE_DESIGNS = 4096


@dataclass
class Evaluation:
    """One evaluation of the objective and constraints during an optimisation.

    Attributes
    ----------
    x : ndarray, shape (P,)
    objective : float
    constraints : ndarray, shape (C,)
        The constraint objectives' values (not the violations).
    gradient : bool
        Whether gradients were computed at this point.
    """

    x: np.ndarray
    objective: float
    constraints: np.ndarray
    gradient: bool


@dataclass
class DesignResult:
    """The outcome of :func:`optimize`.

    Attributes
    ----------
    space : DesignSpace
        The space optimised over (``result.model`` is the optimum's coupled model).
    objective : Objective
    constraints : list of Constraint
    x : ndarray, shape (P,)
        The best design found (inside the bounds).
    x0 : ndarray, shape (P,)
        The starting design.
    mounts : list of Mount
        The mounts of ``x``.
    success : bool
        The optimiser converged and every constraint holds at ``x`` (to ``tolerance``).
    message : str
        The optimiser's message, and which constraints are violated if any.
    objective_before, objective_after : float
    constraints_before, constraints_after : ndarray, shape (C,)
        The constraint objectives' values at ``x0`` and ``x``.
    history : list of Evaluation
        Every evaluation, in order.
    evaluations : int
        Model evaluations (designs whose response was computed, gradients included).
    gradient_evaluations : int
        Gradient calls (each one adjoint pass for the response objectives).
    exact_gradient : bool
        False when an objective or constraint has a finite-difference gradient
        (:func:`ptcoupling.objectives.from_response`).
    method : str
    time : float
        Seconds.
    tolerance : float
        A constraint counts as met within this much of its bound.
    """

    space: DesignSpace
    objective: Objective
    constraints: List[Constraint]
    x: np.ndarray
    x0: np.ndarray
    mounts: List[Mount]
    success: bool
    message: str
    objective_before: float
    objective_after: float
    constraints_before: np.ndarray
    constraints_after: np.ndarray
    history: List[Evaluation] = field(repr=False)
    evaluations: int
    gradient_evaluations: int
    exact_gradient: bool
    method: str
    time: float
    #: A constraint counts as met within this much of its bound.
    tolerance: float = 1e-6

    @property
    def model(self) -> Any:
        """The coupled model of the optimum."""
        return self.space.model(self.x)

    def describe(self) -> str:
        """The variables before and after, the objective and the constraints."""
        lines = [f"{self.method}: {'success' if self.success else 'FAILED'} ({self.message})",
                 f"objective {self.objective.label}: {self.objective_before:.6g} -> {self.objective_after:.6g}"]
        for c, before, after in zip(self.constraints, self.constraints_before, self.constraints_after):
            state = "ok" if c.violation(after) <= self.tolerance else f"violated by {c.violation(after):.3g}"
            lines.append(f"constraint {c.label}: {before:.6g} -> {after:.6g} ({state})")
        lines.append(f"{self.evaluations} model evaluations, {self.gradient_evaluations} gradient calls"
                     + ("" if self.exact_gradient else " (finite-difference gradients)") + f", {self.time:.2f} s")
        lines.append("")
        lines.append(self.space.describe(self.x))
        return "\n".join(lines)

    def plot(self, ax: Any = None) -> Any:
        """The history, the objective's response before and after, and the grounded modes'
        kinetic energy before and after (three panels). Returns the figure."""
        from .plots import design_result
        return design_result(self, ax=ax)

    def __repr__(self) -> str:
        return (f"DesignResult({'success' if self.success else 'failed'}, objective {self.objective_before:.4g} -> "
                f"{self.objective_after:.4g}, {self.evaluations} evaluations)")


class _Problem:
    """The objective and constraints in the space's normalised coordinates u ∈ [0, 1]^P, with a
    cache per design (scipy asks for the value, the gradient and each constraint in turn)."""

    def __init__(self, space: DesignSpace, objective: Objective, constraints: List[Constraint]) -> None:
        self.space, self.objective, self.constraints = space, objective, constraints
        self.history: List[Evaluation] = []
        self.evaluations = 0
        self.gradients = 0
        self._cache: Dict[bytes, Dict[str, Any]] = {}

    def _at(self, u: np.ndarray, gradient: bool) -> Dict[str, Any]:
        x = self.space.from_unit(u)
        key = np.asarray(u, dtype=np.float64).tobytes()
        entry = self._cache.get(key)
        if entry is not None and (entry["gradient"] or not gradient):
            return entry
        scale = self.space.unit_jacobian(x)
        value, grad = self.objective.evaluate(self.space, x, gradient)
        values, grads = [], []
        for c in self.constraints:
            v, g = c.objective.evaluate(self.space, x, gradient)
            values.append(v)
            grads.append(None if g is None else g * scale)
        if len(self._cache) > CACHE_DESIGNS:
            self._cache.clear()
        return self._enter(key, x, value, None if grad is None else grad * scale, np.array(values), grads, gradient)

    def record(self, u: np.ndarray, value: float, constraints: np.ndarray) -> None:
        """Enters an evaluation made elsewhere (a Dask worker) as :meth:`_at` would have."""
        key = np.asarray(u, dtype=np.float64).tobytes()
        if key not in self._cache:
            self._enter(key, self.space.from_unit(u), value, None, np.asarray(constraints, dtype=np.float64),
                        [None] * len(self.constraints), False)

    def _enter(self, key: bytes, x: np.ndarray, value: float, grad: Any, constraints: np.ndarray,
               constraint_grads: List[Any], gradient: bool) -> Dict[str, Any]:
        """One evaluation into the cache, the counts and the history."""
        self.evaluations += 1
        self.gradients += int(gradient)
        entry = {"x": x, "value": value, "grad": grad, "constraints": constraints,
                 "constraint_grads": constraint_grads, "gradient": gradient}
        self._cache[key] = entry
        self.history.append(Evaluation(x, value, constraints, gradient))
        return entry

    def batched(self, population: Callable[["_Problem", List[np.ndarray]], Any]) -> Tuple[Any, List[Any]]:
        """The objective and constraints for scipy's ``vectorized=True`` (arrays (P, S) of
        designs in columns): the designs not yet evaluated go to ``population(self, us)``, which
        records them (:meth:`record`), in one batch."""
        def values(u_columns: np.ndarray) -> List[Dict[str, Any]]:
            us = [np.ascontiguousarray(u, dtype=np.float64) for u in np.asarray(u_columns).reshape(len(self.space), -1).T]
            if len(self._cache) + len(us) > CACHE_DESIGNS:
                self._cache.clear()          # between populations, never inside one
            missing = [u for u in us if u.tobytes() not in self._cache]
            if missing:
                population(self, missing)
            return [self._cache[u.tobytes()] for u in us]

        def fun(u_columns: np.ndarray) -> np.ndarray:
            return np.array([e["value"] for e in values(u_columns)])

        def constraint(i: int) -> Callable[[np.ndarray], np.ndarray]:
            return lambda u_columns: np.array([[e["constraints"][i] for e in values(u_columns)]])

        return fun, [constraint(i) for i in range(len(self.constraints))]

    def fun(self, u: np.ndarray) -> float:
        return self._at(u, False)["value"]

    def jac(self, u: np.ndarray) -> np.ndarray:
        return self._at(u, True)["grad"]

    def constraint(self, i: int, sign: float, bound: float) -> Callable[[np.ndarray], float]:
        return lambda u: sign * (self._at(u, False)["constraints"][i] - bound)

    def constraint_jac(self, i: int, sign: float) -> Callable[[np.ndarray], np.ndarray]:
        return lambda u: sign * self._at(u, True)["constraint_grads"][i]


def _constraints(constraints: Any) -> List[Constraint]:
    items = [constraints] if isinstance(constraints, Constraint) else list(constraints or ())
    for i, c in enumerate(items):
        if not isinstance(c, Constraint):
            raise InputError(f"constraints[{i}]: expected a constraint (an objective compared with a bound, "
                             f"e.g. band_level(...) <= 0.5), got {type(c).__name__}")
    return items


def _workers(workers: Any) -> Any:
    if workers is None or workers == 1:
        return 1, None
    if callable(workers):
        return workers, None
    if isinstance(workers, int) and not isinstance(workers, bool) and workers > 1:
        # Threads: the core releases the GIL while it solves (the model holds a native core that
        # does not travel to other processes).
        pool = ThreadPoolExecutor(workers)
        return pool.map, pool
    raise InputError(f"options['workers']: expected an int >= 1 or a map-like callable, got {workers!r}")


def optimize(space: DesignSpace, objective: Objective, constraints: Sequence[Constraint] = (), x0: Any = None,
             method: str = "SLSQP", options: Optional[Dict[str, Any]] = None, tolerance: float = 1e-6) -> DesignResult:
    """Minimises ``objective`` over ``space`` subject to ``constraints``, with scipy.optimize.

    The optimiser works in normalised coordinates (each variable mapped to [0, 1] between its
    bounds, in its logarithm for ``scale="log"``), so rates in N/m and offsets in m are equally
    scaled; the variable bounds are the box [0, 1]^P.

    Parameters
    ----------
    space : DesignSpace
    objective : Objective
        See :mod:`ptcoupling.objectives`.
    constraints : sequence of Constraint
        Objectives compared with bounds, e.g. ``mode_energy("roll") >= 80``.
    x0 : array_like, shape (P,), optional
        The starting design (default ``space.x0``).
    method : {"SLSQP", "trust-constr", "differential_evolution"}
        Gradient-based (exact gradients from the core) or scipy's global search, whose
        ``options["workers"]`` may be an int (threads) or a map-like callable (such as a
        map that runs in this process: the model holds the native core, which does not travel to
        other processes); it polishes its best design with SLSQP (``options["polish"]``, default
        True) and keeps the better of the two, feasible first.
    options : dict, optional
        Passed to the scipy function (``maxiter``, ``ftol``, ``seed``, ``popsize``, ...).
    tolerance : float
        A constraint counts as satisfied within this much of its bound (absolute), for
        ``success``.

    Returns
    -------
    DesignResult

    Raises
    ------
    InputError
        Bad arguments, x0 outside the bounds, an objective that is not finite at some design.
    """
    from scipy import optimize as so

    if not isinstance(space, DesignSpace):
        raise InputError(f"space: expected a ptcoupling.DesignSpace, got {type(space).__name__}")
    if not isinstance(objective, Objective):
        raise InputError(f"objective: expected a ptcoupling objective, got {type(objective).__name__}")
    if not isinstance(method, str) or method not in METHODS:
        raise InputError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    cons = _constraints(constraints)
    if options is not None and not isinstance(options, dict):
        raise InputError(f"options: expected a dict of the scipy function's options, got {type(options).__name__}")
    opts = dict(options or {})
    tolerance = real_scalar(tolerance, "tolerance", nonnegative=True)
    start = space.check(space.x0 if x0 is None else x0, "x0")
    problem = _Problem(space, objective, cons)
    u0 = space.to_unit(start)
    t0 = time.perf_counter()
    before = problem._at(u0, False)
    p = len(space)
    pool = None
    if method == "differential_evolution":
        workers, pool = _workers(opts.pop("workers", 1))
        polish = bool(opts.pop("polish", True))
        opts.setdefault("updating", "deferred" if workers != 1 else "immediate")
        population = getattr(workers, "population", None)
        if population is not None:
            # A Dask map (ptcoupling.sweep.mapper): whole populations, batched per worker.
            fun, constraint_funs = problem.batched(population)
            opts.update(vectorized=True, updating="deferred")
            workers = 1
        else:
            fun, constraint_funs = problem.fun, [problem.constraint(i, 1.0, 0.0) for i in range(len(cons))]
        nonlinear = [so.NonlinearConstraint(constraint_funs[i], -np.inf if c.lower is None else c.lower,
                                            np.inf if c.upper is None else c.upper) for i, c in enumerate(cons)]
        try:
            res = so.differential_evolution(fun, [(0.0, 1.0)] * p, x0=u0, constraints=nonlinear,
                                            workers=workers, polish=False, **opts)
        finally:
            if pool is not None:
                pool.shutdown()
        u_best, message, ok = res.x, str(res.message), bool(res.success)
        if polish:
            polished = _gradient_method(so, problem, u_best, cons, "SLSQP", {})
            # The better of the two: feasible first, then the lower objective.
            def rank(u: np.ndarray) -> Any:
                entry = problem._at(np.asarray(u, dtype=np.float64), False)
                violation = sum(c.violation(v) for c, v in zip(cons, entry["constraints"]))
                return (violation > tolerance, entry["value"])
            if rank(polished.x) <= rank(u_best):
                u_best = polished.x
            message += f"; polished by SLSQP: {polished.message}"
    else:
        res = _gradient_method(so, problem, u0, cons, method, opts)
        u_best, message, ok = res.x, str(res.message), bool(res.success)
    x = space.from_unit(np.clip(u_best, 0.0, 1.0))
    after = problem._at(space.to_unit(x), False)
    violated = [c.label for c, v in zip(cons, after["constraints"]) if c.violation(v) > tolerance]
    if violated:
        message += "; violated: " + ", ".join(violated)
    success = ok and not violated and math.isfinite(after["value"])
    exact = objective.exact and all(c.objective.exact for c in cons)
    return DesignResult(space=space, objective=objective, constraints=cons, x=x, x0=start, mounts=space.mounts(x),
                        success=success, message=message, objective_before=before["value"],
                        objective_after=after["value"], constraints_before=before["constraints"],
                        constraints_after=after["constraints"], history=problem.history,
                        evaluations=problem.evaluations, gradient_evaluations=problem.gradients,
                        exact_gradient=exact, method=method, time=time.perf_counter() - t0, tolerance=tolerance)


def _gradient_method(so: Any, problem: _Problem, u0: np.ndarray, cons: List[Constraint], method: str,
                     opts: Dict[str, Any]) -> Any:
    p = u0.size
    if method == "SLSQP":
        scipy_cons = []
        for i, c in enumerate(cons):
            # SLSQP's inequalities are g(u) >= 0.
            if c.lower is not None:
                scipy_cons.append({"type": "ineq", "fun": problem.constraint(i, 1.0, c.lower),
                                   "jac": problem.constraint_jac(i, 1.0)})
            if c.upper is not None:
                scipy_cons.append({"type": "ineq", "fun": problem.constraint(i, -1.0, c.upper),
                                   "jac": problem.constraint_jac(i, -1.0)})
        return so.minimize(problem.fun, u0, jac=problem.jac, method="SLSQP", bounds=[(0.0, 1.0)] * p,
                           constraints=scipy_cons, options=opts)
    nonlinear = [so.NonlinearConstraint(problem.constraint(i, 1.0, 0.0), -np.inf if c.lower is None else c.lower,
                                        np.inf if c.upper is None else c.upper,
                                        jac=lambda u, i=i: problem.constraint_jac(i, 1.0)(u)[None, :])
                 for i, c in enumerate(cons)]
    return so.minimize(problem.fun, u0, jac=problem.jac, method="trust-constr",
                       bounds=so.Bounds(np.zeros(p), np.ones(p)), constraints=nonlinear, options=opts)


__all__ = ["DesignResult", "Evaluation", "METHODS", "optimize"]
