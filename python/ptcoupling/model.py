"""The coupled powertrain-chassis model and its frequency sweeps."""

from __future__ import annotations

import copy
import warnings
from typing import Any, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from . import _native
from .errors import InputError, SingularSystemError
from ._validate import chassis_loads, complex_array, dof_label, frequencies as _frequencies, integer, is_sequence, simd_request
from ._validate import powertrain_load as powertrain_load_array
from .basis import ModalBasis
from .mount import Mount, mount_list
from .powertrain import Powertrain
from .response import CouplingMatrix, Response
from .mounting import CoupledModes, coupled_modes as _coupled_modes
from .table import Table

METHODS = ("exact", "neumann", "second_order", "diagonal")
#: The ``route`` argument of :class:`CoupledModel`.
ROUTES = ("auto", "complex_modes", "dense")
#: Default stopping rule of the Neumann series: increment below this, relative to the sum (the
#: core's ``tolerances`` module, where every threshold lives).
NEUMANN_TOLERANCE: float = _native.NEUMANN_TOLERANCE
#: At most this many terms of the Neumann series.
NEUMANN_MAX_TERMS: int = _native.NEUMANN_MAX_TERMS
#: A system whose condition number, rows and columns equilibrated, exceeds this is singular at
#: that frequency (every route's test, see ``docs/architecture.md``).
CONDITION_LIMIT: float = _native.CONDITION_LIMIT


class ConvergenceWarning(UserWarning):
    """The Neumann series did not converge within ``NEUMANN_MAX_TERMS`` terms at some frequencies.

    Where ρ(D) >= 1 it diverges; where ρ(D) is below 1 but close to it, it converges too slowly
    for the term limit (the error falls like ρ(D)^K). ``response.spectral_radius`` tells which.
    """


class CoupledModel:
    """A rigid powertrain on elastic mounts coupled to a flexible chassis known by its modes.

    Its sweeps solve the coupled system (eq. 25 of the paper) exactly or by the approximations
    of the coupling-matrix method.

    Parameters
    ----------
    powertrain : Powertrain
    mounts : sequence of Mount
        At least one; each with the ``node`` of the chassis it holds (that node must carry
        translations T1, T2, T3 in the basis). Two mounts may hold the same node.
    chassis : ModalBasis
    route : {"auto", "complex_modes", "dense"}, optional
        How the exact response (and Z^c for the approximations and ρ(D)) is solved. ``"auto"``
        (default): a diagonal β by elimination through the mounts with the modal impedances; a
        full β through the chassis's complex modes, computed once on first use, where they pass
        their checks (else densely; with several hundred modes, a sweep of few frequencies is
        solved densely rather than wait for them). ``"complex_modes"`` uses them for a diagonal
        β too; ``"dense"`` factors the (6 + n) system at every frequency (the reference; batched
        designs with a full β then factor the chassis block once per frequency). Every route
        gives the same response to round-off; :attr:`route` says which one long sweeps take and
        why.

    Examples
    --------
    A 2-mode chassis on a 1 t powertrain with three mounts:

    >>> import numpy as np, ptcoupling as ptc
    >>> rng = np.random.default_rng(0)
    >>> basis = ptc.ModalBasis(0.03 * rng.standard_normal((18, 2)), [12.0, 30.0], damping=0.02)
    >>> pt = ptc.Powertrain(1000.0, [0, 0, 0], np.diag([40.0, 60.0, 70.0]))
    >>> mounts = [ptc.Mount(p, 1e6, 1e3, node=i + 1) for i, p in enumerate(
    ...     [[0.5, 0.3, 0.0], [-0.5, 0.3, 0.0], [0.0, -0.4, 0.0]])]
    >>> model = ptc.CoupledModel(pt, mounts, basis)
    >>> r = model.frequency_response(np.linspace(1, 50, 5), powertrain_load=[0, 0, 0, 220, 0, 0],
    ...                              outputs=[(2, 3)])
    >>> r.outputs.shape, r.mount_forces.shape
    ((5, 1), (5, 3, 3))
    """

    def __init__(self, powertrain: Powertrain, mounts: Sequence[Mount], chassis: ModalBasis,
                 route: str = "auto") -> None:
        simd_request()
        if not isinstance(route, str) or route not in ROUTES:
            raise InputError(f"route: expected one of {', '.join(map(repr, ROUTES))}, got {route!r}")
        if not isinstance(powertrain, Powertrain):
            raise InputError(f"powertrain: expected a ptcoupling.Powertrain, got {type(powertrain).__name__}")
        if not isinstance(chassis, ModalBasis):
            raise InputError(f"chassis: expected a ptcoupling.ModalBasis, got {type(chassis).__name__}")
        mounts = mount_list(mounts)
        rows = [chassis.row(m.node, c, f"mounts[{i}].node") for i, m in enumerate(mounts) for c in (1, 2, 3)]
        self.powertrain = powertrain
        self.mounts = mounts
        self.chassis = chassis
        self._attach_rows = np.asarray(rows, dtype=np.int64)
        self._offsets = np.ascontiguousarray([m.position - powertrain.cg for m in mounts], dtype=np.float64)
        self._axes = np.ascontiguousarray([m.axes for m in mounts], dtype=np.float64)
        # The model snapshots its inputs here: the per-call work is only what depends on the call.
        self._core = _native.CoupledCore(chassis.shapes, self._attach_rows, np.ascontiguousarray(chassis.omega),
                                         chassis._native_damping(), powertrain.mass_matrix, self._offsets,
                                         self._axes, route)
        self._route_request = route
        self._constant_mounts = not any(isinstance(p, Table) for m in mounts
                                        for p in (m.stiffness, m.damping, m.loss_factor))

    @property
    def route(self) -> str:
        """The route of the exact solution: ``"elimination"`` (diagonal β, modal impedances),
        ``"complex_modes"`` (the chassis's complex modes: full β, or diagonal on request) or
        ``"dense"`` (one (6 + n) factorisation per frequency). Asking computes the complex modes
        when the route needs them (once per model; see :attr:`route_reason`)."""
        return self._core.route()[0]

    @property
    def route_reason(self) -> str:
        """Why :attr:`route` was taken: for the complex modes their number, smallest
        normalisation and reconstruction error; for the dense route with a full β the reason
        the complex modes were refused (a near-defective pole, a failed check)."""
        return self._core.route()[1]

    # -- helpers -----------------------------------------------------------------------------
    def _with_mounts(self, mounts: Sequence[Mount]) -> "CoupledModel":
        """This model with other mounts on the same chassis nodes (a design of
        :class:`ptcoupling.DesignSpace`): the core is reused as it is when the mounts' positions
        and axes are unchanged, else rebuilt for the new geometry only (the attachment rows of Φ,
        the modes and the damping are shared). ``mounts`` are trusted: made from this model's."""
        new = copy.copy(self)
        new.mounts = list(mounts)
        offsets = np.ascontiguousarray([m.position - self.powertrain.cg for m in new.mounts], dtype=np.float64)
        axes = np.ascontiguousarray([m.axes for m in new.mounts], dtype=np.float64)
        if not (np.array_equal(offsets, self._offsets) and np.array_equal(axes, self._axes)):
            new._core = self._core.with_mounts(offsets, axes)
        new._offsets, new._axes = offsets, axes
        new._constant_mounts = not any(isinstance(p, Table) for m in new.mounts
                                       for p in (m.stiffness, m.damping, m.loss_factor))
        return new

    def _mount_arrays(self, f: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Stiffness, damping (F, Nm, 3) and loss factor (F, Nm) of every mount at ``f``; a
        leading axis of 1 when they do not depend on frequency (the core broadcasts them)."""
        if self._constant_mounts:
            k = np.array([[m.stiffness for m in self.mounts]], dtype=np.float64)
            c = np.array([[m.damping for m in self.mounts]], dtype=np.float64)
            eta = np.array([[m.loss_factor for m in self.mounts]], dtype=np.float64)
            return k, c, eta
        props = [m.local_properties(f) for m in self.mounts]
        stiffness = np.ascontiguousarray(np.stack([p[0] for p in props], axis=1), dtype=np.float64)
        damping = np.ascontiguousarray(np.stack([p[1] for p in props], axis=1), dtype=np.float64)
        loss = np.ascontiguousarray(np.stack([p[2] for p in props], axis=1), dtype=np.float64)
        return stiffness, damping, loss

    def _solve(self, f: np.ndarray, stiffness: np.ndarray, damping: np.ndarray, loss: np.ndarray,
               kernel: Any, *args: Any, **kwargs: Any) -> Any:
        """``kernel(*args, **kwargs)``; a SingularSystemError that a mount far stiffer than the
        chassis explains becomes an InputError naming that mount."""
        try:
            return kernel(*args, **kwargs)
        except SingularSystemError as err:
            explanation = self._rigid_mount(f, stiffness, damping, loss)
            if explanation is None:
                raise
            raise InputError(f"{explanation} ({err})") from None

    def _rigid_mount(self, f: np.ndarray, stiffness: np.ndarray, damping: np.ndarray,
                     loss: np.ndarray) -> Optional[str]:
        """The stiffest mount, if its dynamic stiffness is more than ``RIGID_MOUNT_RATIO`` times
        the chassis's static stiffness at its node (from the elastic modes: 1 / Σ φ²/ω_k²):
        double precision cannot hold both in one system; the mount is a rigid link in effect."""
        elastic = self.chassis.omega > 0
        if not elastic.any():
            return None
        phi = self.chassis.shapes[self._attach_rows][:, elastic]
        with np.errstate(divide="ignore"):
            chassis = 1.0 / ((phi / self.chassis.omega[elastic]) ** 2).sum(axis=1)
        chassis = chassis.reshape(len(self.mounts), 3).max(axis=1)            # N/m, per mount
        omega = 2 * np.pi * np.broadcast_to(f[:, None, None], (f.size,) + stiffness.shape[1:])
        if stiffness.shape[0] == 1:
            omega = omega.max(axis=0, keepdims=True)        # the damping term is largest there
        with np.errstate(over="ignore", invalid="ignore"):
            dynamic = np.abs(stiffness * (1 + 1j * loss[..., None]) + 1j * omega * damping)
        dynamic = np.nan_to_num(dynamic, nan=np.inf).max(axis=(0, 2))       # N/m, per mount
        ratio = dynamic / chassis
        i = int(np.argmax(ratio))
        if not ratio[i] > _native.RIGID_MOUNT_RATIO:
            return None
        m = self.mounts[i]
        name = f"mounts[{i}]" + (f" ({m.name!r})" if m.name else "")
        return (f"{name}: its dynamic stiffness reaches {dynamic[i]:.3g} N/m, {ratio[i]:.1e} times the chassis's "
                f"static stiffness at node {m.node} ({chassis[i]:.3g} N/m): double precision cannot solve both "
                f"in one system. A mount that stiff is a rigid link: give it at most "
                f"{_native.RIGID_MOUNT_RATIO:.0e} times the chassis's stiffness")

    def _powertrain_load(self, value: Any, f: int) -> np.ndarray:
        # A constant load goes to the core as one row (it broadcasts it), not F copies.
        return powertrain_load_array(value, f, constant_rows=1)

    def _chassis_load(self, value: Any, f: int) -> Tuple[np.ndarray, np.ndarray]:
        loads = chassis_loads(value, f)
        if not loads:
            return np.zeros(0, dtype=np.int64), np.zeros((f, 0), dtype=complex)
        rows = [self.chassis.row(node, comp, f"chassis_load key {key!r}") for key, node, comp, _ in loads]
        return np.asarray(rows, dtype=np.int64), np.ascontiguousarray(np.stack([a for *_, a in loads], axis=1))

    def _output_rows(self, outputs: Any) -> Tuple[np.ndarray, List[Tuple[int, int]]]:
        if outputs is None:
            outputs = ()
        if not is_sequence(outputs):
            raise InputError("outputs: expected a sequence of (node, component) pairs")
        labels = [dof_label(o, f"outputs[{i}]") for i, o in enumerate(outputs)]
        # The labels are checked once (chassis.rows would check them again).
        rows = [self.chassis.row(node, comp, f"outputs[{i}]") for i, (node, comp) in enumerate(labels)]
        return np.asarray(rows, dtype=np.int64), labels

    # -- public API --------------------------------------------------------------------------
    def frequency_response(self, frequencies: Any, powertrain_load: Any = None,
                           chassis_load: Optional[Mapping[Tuple[int, int], Any]] = None,
                           outputs: Sequence[Tuple[int, int]] = (), method: str = "exact",
                           order: Optional[int] = None, modal: bool = True) -> Response:
        """The coupled response over a sweep.

        Parameters
        ----------
        frequencies : array_like, shape (F,)
            Hz, >= 0.
        powertrain_load : array_like, shape (6,) or (F, 6), complex, optional
            ``(Fx, Fy, Fz, Mx, My, Mz)`` at the CG in global axes (N, N m).
        chassis_load : mapping, optional
            ``{(node, component): amplitude}``, amplitude a scalar or shape (F,), complex
            (N for components 1-3, N m for 4-6), global axes.
        outputs : sequence of (node, component)
            Chassis DOFs whose displacement, velocity and acceleration are returned.
        method : {"exact", "neumann", "second_order", "diagonal"}
            ``"exact"``: eq. 25, by interface elimination when β is diagonal (O(n (3Nm)²) per
            frequency), by dense factorisation when β is full. ``"neumann"``: ``Σ_{k=0}^{K} D^k x0``
            (eq. 33). ``"second_order"``: ``(I + D + D²) x0`` (eqs. 36-38). ``"diagonal"``: the
            second order with Z^c reduced to its diagonal (eq. 40; needs a diagonal β).
        order : int, optional
            ``"neumann"`` only: the highest power K of D (order 2 is ``"second_order"``). By
            default the series runs until the increment is below 1e-12 of the sum, at most 200
            terms, and a :class:`ConvergenceWarning` names the frequencies where it did not.
        modal : bool, default True
            Return the modal coordinates q^c (F × n). With False (``method="exact"`` only),
            ``modal`` is None and, for up to 8 outputs without a chassis load, the outputs come
            from the k × 3Nm receptance ``Φ_o Δ⁻¹ Φ_aᵀ`` (else from q, not returned): no F × n
            array is written, which is much of the cost of a sweep with few outputs.

        Returns
        -------
        Response

        Raises
        ------
        InputError
            Bad arguments (the message names the argument).
        SingularSystemError
            The system is singular at some frequency (the message names it): its condition
            number, rows and columns equilibrated, is beyond :data:`ptcoupling.model.CONDITION_LIMIT`.
        DivergenceError
            ``"neumann"``: the series' terms overflowed at some frequency (ρ(D) ≥ 1 there).
        """
        f = _frequencies(frequencies)
        if not isinstance(method, str) or method not in METHODS:
            raise InputError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
        if order is not None:
            if method != "neumann":
                raise InputError(f"order: only used by method='neumann', not {method!r}")
            order = integer(order, "order")
            if order < 0:
                raise InputError(f"order: expected an integer >= 0, got {order}")
        if not isinstance(modal, (bool, np.bool_)):
            raise InputError(f"modal: expected True or False, got {modal!r}")
        if not modal and method != "exact":
            raise InputError(f"modal: only method='exact' can skip the modal coordinates, not {method!r}")
        if method == "diagonal" and not self.chassis.is_diagonal_damping:
            raise InputError("method: 'diagonal' (eq. 40) needs a diagonal modal damping; the basis has a full damping_matrix")
        fp = self._powertrain_load(powertrain_load, f.size)
        load_rows, load_amps = self._chassis_load(chassis_load, f.size)
        out_rows, labels = self._output_rows(outputs)
        stiffness, damping, loss = self._mount_arrays(f)
        pt, q, out, forces, converged, terms = self._solve(f, stiffness, damping, loss, self._core.frequency_response,
            self.chassis.shapes, out_rows, load_rows, f, stiffness, damping, loss, fp[:, :, None], load_amps, method,
            order, NEUMANN_TOLERANCE, NEUMANN_MAX_TERMS, modal=bool(modal))
        nf, n = f.size, self.chassis.n_modes
        series = method == "neumann"
        if series and order is None and not converged.all():
            bad = f[~converged]
            warnings.warn(ConvergenceWarning(
                f"the Neumann series did not converge within {NEUMANN_MAX_TERMS} terms at {bad.size} of {nf} "
                f"frequencies ({bad.min():g}-{bad.max():g} Hz): it diverges where rho(D) >= 1 and converges too "
                f"slowly for that where rho(D) is close to 1; response.spectral_radius tells which"), stacklevel=2)
        return Response(
            frequencies=f, powertrain=pt.reshape(nf, 6), modal=q.reshape(nf, n) if modal else None,
            outputs=out.reshape(nf, len(labels)), output_labels=labels,
            mount_forces=forces.reshape(nf, len(self.mounts), 3), mount_axes=self._axes, method=method,
            converged=converged if series else None, terms=terms.astype(np.int64) if series else None,
            spectral_radius=lambda: self.spectral_radius(f))

    def load_cases(self, frequencies: Any, powertrain_loads: Any,
                   outputs: Sequence[Tuple[int, int]] = (), modal: bool = True) -> Response:
        """The exact response (eq. 25) to several powertrain load cases in one sweep.

        Each frequency's factorisation is shared by all the load cases, so L cases cost little
        more than one. With ``powertrain_loads=np.eye(6)`` (the six unit loads at the CG),
        ``outputs[f]`` is the k × 6 transfer matrix from the CG loads to the output DOFs.

        Parameters
        ----------
        frequencies : array_like, shape (F,)
            Hz, >= 0.
        powertrain_loads : array_like, shape (6, L) or (F, 6, L), complex
            Column l is load case l: ``(Fx, Fy, Fz, Mx, My, Mz)`` at the CG in global axes
            (N, N m); (6, L) applies the same cases at every frequency.
        outputs : sequence of (node, component)
            Chassis DOFs whose response is returned.
        modal : bool, default True
            Return the modal coordinates. With False, ``modal`` is None and no F × n × L array
            is written; for up to 8 outputs (β diagonal) the outputs come from the k × 3Nm
            receptance ``Φ_o Δ⁻¹ Φ_aᵀ`` formed once per frequency for all the cases, so each
            further case costs O(k·Nm) instead of O(n·Nm) (beyond that, from q, when cheaper).

        Returns
        -------
        Response
            With a trailing load-case axis: ``powertrain`` (F, 6, L), ``modal`` (F, n, L) (or
            None), ``outputs`` (F, k, L), ``mount_forces`` (F, Nm, 3, L); ``method`` is ``"exact"``.

        Raises
        ------
        InputError
            Bad arguments (the message names the argument).
        SingularSystemError
            The system is singular at some frequency (the message names it).

        Notes
        -----
        Load cases at the chassis are not supported here: call :meth:`frequency_response` once
        per chassis load.

        Examples
        --------
        >>> import numpy as np, ptcoupling as ptc
        >>> rng = np.random.default_rng(0)
        >>> basis = ptc.ModalBasis(0.03 * rng.standard_normal((18, 2)), [12.0, 30.0], damping=0.02)
        >>> pt = ptc.Powertrain(1000.0, [0, 0, 0], np.diag([40.0, 60.0, 70.0]))
        >>> mounts = [ptc.Mount(p, 1e6, 1e3, node=i + 1) for i, p in enumerate(
        ...     [[0.5, 0.3, 0.0], [-0.5, 0.3, 0.0], [0.0, -0.4, 0.0]])]
        >>> model = ptc.CoupledModel(pt, mounts, basis)
        >>> f = np.linspace(1, 50, 4)
        >>> r = model.load_cases(f, np.eye(6), outputs=[(2, 3), (3, 1)])
        >>> r.outputs.shape  # per frequency: 2 output DOFs x 6 unit loads at the CG
        (4, 2, 6)
        >>> one = model.frequency_response(f, powertrain_load=[0, 0, 0, 1, 0, 0], outputs=[(2, 3), (3, 1)])
        >>> bool(np.allclose(r.outputs[:, :, 3], one.outputs, rtol=1e-12, atol=0))
        True
        >>> model.load_cases(f, np.eye(6), outputs=[(2, 3)], modal=False).modal is None
        True
        """
        f = _frequencies(frequencies)
        loads = complex_array(powertrain_loads, "powertrain_loads", unit="N and N m")
        constant = loads.ndim == 2 and loads.shape[0] == 6
        if constant:
            # The same loads at every frequency: the core takes them once as (1, 6, L), no
            # (F, 6, L) copy.
            loads = loads[None]
        if loads.ndim != 3 or loads.shape[:2] != (1 if constant else f.size, 6):
            raise InputError(f"powertrain_loads: expected shape (6, L) or ({f.size}, 6, L) (one column per load "
                             f"case: Fx, Fy, Fz, Mx, My, Mz at the CG), got {np.shape(powertrain_loads)}")
        cases = loads.shape[2]
        if cases == 0:
            raise InputError("powertrain_loads: at least one load case (column) is needed")
        if not isinstance(modal, (bool, np.bool_)):
            raise InputError(f"modal: expected True or False, got {modal!r}")
        out_rows, labels = self._output_rows(outputs)
        stiffness, damping, loss = self._mount_arrays(f)
        pt, q, out, forces, _, _ = self._solve(f, stiffness, damping, loss, self._core.frequency_response,
            self.chassis.shapes, out_rows, np.zeros(0, dtype=np.int64), f, stiffness, damping, loss,
            loads, np.zeros((f.size, 0), dtype=complex), "exact", None, NEUMANN_TOLERANCE,
            NEUMANN_MAX_TERMS, bool(modal))
        nf, n = f.size, self.chassis.n_modes
        return Response(
            frequencies=f, powertrain=pt.reshape(nf, 6, cases), modal=q.reshape(nf, n, cases) if modal else None,
            outputs=out.reshape(nf, len(labels), cases), output_labels=labels,
            mount_forces=forces.reshape(nf, len(self.mounts), 3, cases), mount_axes=self._axes, method="exact",
            converged=None, terms=None, spectral_radius=lambda: self.spectral_radius(f))

    def spectral_radius(self, frequencies: Any) -> np.ndarray:
        """``ρ(D)`` at each frequency (Hz), shape (F,), from the 6×6 product AB.

        ρ < 1 is weak coupling: the Neumann series converges there.
        """
        f = _frequencies(frequencies)
        stiffness, damping, loss = self._mount_arrays(f)
        return self._solve(f, stiffness, damping, loss, self._core.spectral_radius, f, stiffness, damping, loss)

    def coupling_matrix(self, frequency: float) -> CouplingMatrix:
        """Z^p, Z^c, A, B, D and ρ(D) at one frequency (Hz), dense (Z^c is n × n)."""
        f = _frequencies(frequency, "frequency")
        if f.size != 1:
            raise InputError(f"frequency: expected one frequency in Hz, got {f.size}")
        stiffness, damping, loss = self._mount_arrays(f)
        zp, zc, a, b, rho = self._solve(f, stiffness, damping, loss, self._core.coupling_matrix, float(f[0]), stiffness, damping, loss)
        n = self.chassis.n_modes
        return CouplingMatrix(float(f[0]), zp.reshape(6, 6), zc.reshape(n, n), a.reshape(6, n),
                              b.reshape(n, 6), float(rho))

    def coupled_modes(self, count: Optional[int] = None, max_frequency: Optional[float] = None,
                      damped: bool = False) -> CoupledModes:
        """Modes of the powertrain on its mounts coupled to the flexible chassis (eq. 25).

        Undamped: ``K x = ω² M x`` with ``M = diag(M^p, I)`` and
        ``K = [[K^p, −K^pc Φ_a], [−Φ_aᵀ K^cp, Λ + Φ_aᵀ K^cc Φ_a]]`` built from the mounts'
        storage stiffness ``Re k_i``; a dense symmetric eigen-solution of order 6 + n (the
        N-DOF chassis is never formed). Damped: the poles of the first-order form of
        ``M ẍ + C ẋ + K x = 0`` with the chassis's β and the mounts' ``Im k_i(ω) / ω``
        (viscous damping plus loss factor), each found next to its undamped mode.

        A table-valued stiffness (and, damped, a loss factor or damping table or any loss
        factor) is read at each mode's own frequency by fixed-point iteration: a few
        eigen-solutions per mode (``iterations`` says how many).

        Parameters
        ----------
        count : int, optional
            The lowest ``count`` modes (default: all 6 + n).
        max_frequency : float, optional
            Hz: only the modes at or below it.
        damped : bool, default False

        Returns
        -------
        CoupledModes
            ``frequencies``, ``shapes.powertrain`` (6, m), ``shapes.modal`` (n, m),
            ``powertrain_energy`` (m,) and ``grounded_match`` (each grounded rigid-body mode's
            best match by mass-weighted MAC on the powertrain DOF, and its frequency shift).

        Raises
        ------
        InputError
            Bad arguments, no mode below ``max_frequency``, tables without a consistent
            frequency, or mounts that cannot hold the powertrain on a grounded chassis (the
            grounded modes are matched).
        """
        return _coupled_modes(self.powertrain, self.mounts, self.chassis, self._attach_rows,
                             count=count, max_frequency=max_frequency, damped=damped)

    def run_up(self, excitation: Any, rpm: Any = None, orders: Any = None, outputs: Sequence[Any] = (),
               method: str = "exact", quantity: str = "acceleration") -> Any:
        """The coupled response to engine orders over a run-up.

        Parameters
        ----------
        excitation : Engine or OrderLoads
            An :class:`~ptcoupling.Engine` (its loads are synthesised at ``rpm`` × ``orders``, at
            this model's CG) or measured or computed :class:`~ptcoupling.OrderLoads` (which carry
            their speeds and orders).
        rpm : array_like, shape (R,), optional
            Engine speeds (rpm), with an Engine.
        orders : array_like, shape (O,), optional
            Orders (> 0, steps of 0.5 for a four-stroke), with an Engine.
        outputs : sequence of (node, component)
        method : str, default "exact"
            Any method of :meth:`frequency_response`; the R × O frequencies ``order × rpm / 60``
            go through one sweep (mount tables read at each of them).
        quantity : {"acceleration", "velocity", "displacement"}
            The default quantity of the result's order cuts, overall level and CSV.

        Returns
        -------
        RunUp
            ``powertrain`` (R, O, 6), ``outputs`` (R, O, k), ``mount_forces`` (R, O, Nm, 3),
            ``order_cut``, ``overall``.
        """
        from .engine import run_up
        return run_up(self, excitation, rpm=rpm, orders=orders, outputs=outputs, method=method, quantity=quantity)

    def __repr__(self) -> str:
        return f"CoupledModel({self.powertrain!r}, {len(self.mounts)} mounts, {self.chassis!r})"
