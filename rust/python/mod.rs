//! PyO3 bindings: thin wrappers that borrow numpy arrays, release the GIL around the kernels
//! and hand back new numpy arrays. Validation with user-facing messages happens in Python
//! (`ptcoupling/_validate.py`); the checks here only keep bad shapes from reaching faer.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::{Arc, Mutex};

use faer::Mat;
use nalgebra::{Matrix3, Matrix6, Vector3};
use numpy::ndarray::ArrayView2;
use numpy::{Complex64, PyArray1, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::exceptions::{PyKeyboardInterrupt, PyMemoryError};
use pyo3::import_exception;
use pyo3::prelude::*;

use crate::coupling::coupling_matrices;
use crate::designs::{Designs, Keep, design_responses};
use crate::mount::{MountGeometry, MountProperties};
use crate::problem::{ModalDamping, Problem, RouteRequest, SweepInput};
use crate::solve::Method;
use crate::{Error, sweep};

// The exception classes live in Python (`ptcoupling/errors.py`, one base class for all of them);
// the core raises those same classes.
import_exception!(ptcoupling.errors, InputError);
import_exception!(ptcoupling.errors, SingularSystemError);
import_exception!(ptcoupling.errors, DivergenceError);
import_exception!(ptcoupling.errors, InternalError);

fn to_py_err(e: Error) -> PyErr {
    match e {
        Error::InvalidInput(msg) => InputError::new_err(msg),
        Error::Diverged { .. } => DivergenceError::new_err(e.to_string()),
        Error::OutOfMemory { .. } => PyMemoryError::new_err(e.to_string()),
        Error::Cancelled => PyKeyboardInterrupt::new_err(e.to_string()),
        other => SingularSystemError::new_err(other.to_string()),
    }
}

fn input_err(msg: impl Into<String>) -> PyErr {
    InputError::new_err(msg.into())
}

/// Runs a kernel without the GIL; a panic becomes `InternalError`, never a crash.
fn run_detached<T: Send>(
    py: Python<'_>,
    f: impl FnOnce() -> crate::Result<T> + Send,
) -> PyResult<T> {
    let outcome = py.detach(|| catch_unwind(AssertUnwindSafe(f)));
    match outcome {
        Ok(result) => result.map_err(to_py_err),
        Err(_) => Err(InternalError::new_err(
            "the Rust core panicked; this is a bug in ptcoupling",
        )),
    }
}

/// Sweeps with less work than this ([`work_per_frequency`] times the frequencies) run as
/// [`run_detached`]; longer ones through
/// [`run_interruptible`] (whose thread costs tens of microseconds, nothing beside such a sweep).
const INTERRUPTIBLE_WORK: usize = 1 << 20;

/// A measure of one frequency's work: n for a diagonal β (the interface elimination), n³ for a
/// full one (a dense factorisation).
fn work_per_frequency(problem: &Problem) -> usize {
    let n = problem.n_modes();
    match problem.damping {
        ModalDamping::Diagonal(_) => n,
        ModalDamping::Full(_) => n.saturating_mul(n).saturating_mul(n),
    }
}

/// How often the caller's thread looks for a signal while a long sweep runs.
const SIGNAL_POLL: std::time::Duration = std::time::Duration::from_millis(50);

/// Runs a long kernel on a thread of its own while the caller's thread (Python's main thread,
/// the only one where signal handlers run) checks for signals: on Ctrl-C the kernel is asked to
/// stop between chunks ([`sweep::Cancel`]) and the `KeyboardInterrupt` is raised once it has.
fn run_interruptible<T: Send>(
    py: Python<'_>,
    work: usize,
    f: impl FnOnce(&sweep::Cancel) -> crate::Result<T> + Send,
) -> PyResult<T> {
    let cancel = sweep::Cancel::default();
    if work < INTERRUPTIBLE_WORK {
        return run_detached(py, || f(&cancel));
    }
    let done = (Mutex::new(false), std::sync::Condvar::new());
    let mut signal: Option<PyErr> = None;
    let outcome = std::thread::scope(|scope| {
        let (cancel, done) = (&cancel, &done);
        let worker = scope.spawn(move || {
            let outcome = catch_unwind(AssertUnwindSafe(|| f(cancel)));
            *done.0.lock().unwrap_or_else(|e| e.into_inner()) = true;
            done.1.notify_all();
            outcome
        });
        loop {
            let finished = py.detach(|| {
                let guard = done.0.lock().unwrap_or_else(|e| e.into_inner());
                let (guard, _) = done
                    .1
                    .wait_timeout_while(guard, SIGNAL_POLL, |finished| !*finished)
                    .unwrap_or_else(|e| e.into_inner());
                *guard
            });
            if finished {
                break;
            }
            if signal.is_none()
                && let Err(err) = py.check_signals()
            {
                cancel.set();
                signal = Some(err);
            }
        }
        worker
            .join()
            .unwrap_or_else(|_| Err(Box::new("the sweep's thread ended abnormally")))
    });
    if let Some(err) = signal {
        return Err(err);
    }
    match outcome {
        Ok(result) => result.map_err(to_py_err),
        Err(_) => Err(InternalError::new_err(
            "the Rust core panicked; this is a bug in ptcoupling",
        )),
    }
}

fn gather_rows(shapes: &ArrayView2<'_, f64>, rows: &[i64], name: &str) -> PyResult<Mat<f64>> {
    let (n_dof, n) = shapes.dim();
    for &r in rows {
        if r < 0 || r as usize >= n_dof {
            return Err(input_err(format!(
                "{name}: row {r} outside the {n_dof} rows of shapes"
            )));
        }
    }
    Ok(Mat::from_fn(rows.len(), n, |i, k| {
        shapes[[rows[i] as usize, k]]
    }))
}

fn slice<'a, T: numpy::Element>(a: &'a PyReadonlyArray1<'_, T>, name: &str) -> PyResult<&'a [T]> {
    a.as_slice()
        .map_err(|_| input_err(format!("{name}: expected a contiguous array")))
}

fn damping_from(damping: &PyReadonlyArray2<'_, f64>, n: usize) -> PyResult<ModalDamping> {
    let damping = damping.as_array();
    match damping.dim() {
        (1, len) if len == n => Ok(ModalDamping::Diagonal(damping.row(0).to_vec())),
        (r, c) if r == n && c == n => Ok(ModalDamping::Full(Mat::from_fn(n, n, |i, j| {
            damping[[i, j]]
        }))),
        _ => Err(input_err(
            "damping: expected (1, n) diagonal or (n, n) full modal damping",
        )),
    }
}

fn mounts_from(
    offsets: &PyReadonlyArray2<'_, f64>,
    axes: &PyReadonlyArray3<'_, f64>,
) -> PyResult<Vec<MountGeometry>> {
    let (offsets, axes) = (offsets.as_array(), axes.as_array());
    let nm = offsets.dim().0;
    if offsets.dim().1 != 3 || axes.dim() != (nm, 3, 3) {
        return Err(input_err(
            "mounts: expected (Nm, 3) offsets and (Nm, 3, 3) axes",
        ));
    }
    Ok((0..nm)
        .map(|i| MountGeometry {
            offset: Vector3::new(offsets[[i, 0]], offsets[[i, 1]], offsets[[i, 2]]),
            axes: Matrix3::from_fn(|r, c| axes[[i, r, c]]),
        })
        .collect())
}

/// The frequency-independent part of a coupled model (powertrain, mounts, the attachment rows
/// of Φ, modal frequencies and damping), built once per `CoupledModel`; Φ itself is borrowed
/// per call, never copied.
#[pyclass(frozen, module = "ptcoupling._native")]
struct CoupledCore {
    problem: Problem,
    /// The problem with the last call's output and load rows: a sweep loop asks for the same rows
    /// every call, and `Problem::with_rows` copies the shared data (with a full β, n² values).
    with_rows: Mutex<Option<Arc<Problem>>>,
}

impl CoupledCore {
    /// The problem with the Φ rows of the outputs and loaded DOFs of a call, gathered from
    /// `shapes` (which must still have the model's modes; see [`Self::problem_with_rows`]).
    fn problem_for(
        &self,
        shapes: &PyReadonlyArray2<'_, f64>,
        output_rows: &PyReadonlyArray1<'_, i64>,
        load_rows: &PyReadonlyArray1<'_, i64>,
    ) -> PyResult<Arc<Problem>> {
        let view = shapes.as_array();
        if view.dim().1 != self.problem.n_modes() {
            return Err(input_err(
                "shapes: the basis has changed since the model was built",
            ));
        }
        self.problem_with_rows(
            gather_rows(&view, slice(output_rows, "outputs")?, "outputs")?,
            gather_rows(&view, slice(load_rows, "chassis_load")?, "chassis_load")?,
        )
    }

    /// `problem.with_rows(..)` for these Φ rows, reused while they are the same values (compared,
    /// not just the row indices: the shapes may have been changed in place since).
    fn problem_with_rows(
        &self,
        phi_output: Mat<f64>,
        phi_load: Mat<f64>,
    ) -> PyResult<Arc<Problem>> {
        let mut cached = self
            .with_rows
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        if let Some(p) = cached.as_ref()
            && p.phi_output == phi_output
            && p.phi_load == phi_load
        {
            return Ok(Arc::clone(p));
        }
        let problem = Arc::new(
            self.problem
                .with_rows(phi_output, phi_load)
                .map_err(to_py_err)?,
        );
        *cached = Some(Arc::clone(&problem));
        Ok(problem)
    }
}

#[pymethods]
impl CoupledCore {
    #[new]
    #[pyo3(signature = (shapes, attach_rows, omega_modes, damping, mass_matrix, offsets, axes, route = "auto"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        shapes: PyReadonlyArray2<'_, f64>,
        attach_rows: PyReadonlyArray1<'_, i64>,
        omega_modes: PyReadonlyArray1<'_, f64>,
        damping: PyReadonlyArray2<'_, f64>,
        mass_matrix: PyReadonlyArray2<'_, f64>,
        offsets: PyReadonlyArray2<'_, f64>,
        axes: PyReadonlyArray3<'_, f64>,
        route: &str,
    ) -> PyResult<Self> {
        let route_request = match route {
            "auto" => RouteRequest::Auto,
            "complex_modes" => RouteRequest::ComplexModes,
            "dense" => RouteRequest::Dense,
            other => {
                return Err(input_err(format!(
                    "route: expected 'auto', 'complex_modes' or 'dense', got {other:?}"
                )));
            }
        };
        let view = shapes.as_array();
        let n = view.dim().1;
        let omega = slice(&omega_modes, "frequencies")?.to_vec();
        if omega.len() != n {
            return Err(input_err(format!(
                "frequencies: expected {n} modal frequencies, got {}",
                omega.len()
            )));
        }
        let mm = mass_matrix.as_array();
        if mm.dim() != (6, 6) {
            return Err(input_err("mass matrix: expected (6, 6)"));
        }
        let problem = Problem::new(
            Matrix6::from_fn(|r, c| mm[[r, c]]),
            mounts_from(&offsets, &axes)?,
            gather_rows(&view, slice(&attach_rows, "mounts")?, "mount nodes")?,
            Mat::zeros(0, n),
            Mat::zeros(0, n),
            omega,
            damping_from(&damping, n)?,
        )
        .map_err(to_py_err)?;
        let problem = Problem {
            route_request,
            ..problem
        };
        Ok(Self {
            problem,
            with_rows: Mutex::new(None),
        })
    }

    /// The route of the exact solution, `(name, reason)`: "elimination", "complex_modes" or
    /// "dense". Computes the complex modes if the route needs them (once per model).
    fn route(&self, py: Python<'_>) -> PyResult<(String, String)> {
        run_detached(py, || {
            let (name, reason) = self.problem.route_description();
            Ok((name.to_string(), reason))
        })
    }

    /// Frequency response for (F, 6, L) powertrain loads (L load cases); flat arrays, row-major
    /// (F, 6, L), (F, n, L), (F, k, L), (F, 3 Nm, L) (the Python layer reshapes them); with
    /// `modal = false` (exact method only) the modal array is empty.
    #[pyo3(signature = (shapes, output_rows, load_rows, frequencies, stiffness, mount_damping, loss_factor,
                        powertrain_load, chassis_load, method, order, tolerance, max_terms, modal = true))]
    #[allow(clippy::too_many_arguments)]
    fn frequency_response<'py>(
        &self,
        py: Python<'py>,
        shapes: PyReadonlyArray2<'py, f64>,
        output_rows: PyReadonlyArray1<'py, i64>,
        load_rows: PyReadonlyArray1<'py, i64>,
        frequencies: PyReadonlyArray1<'py, f64>,
        stiffness: PyReadonlyArray3<'py, f64>,
        mount_damping: PyReadonlyArray3<'py, f64>,
        loss_factor: PyReadonlyArray2<'py, f64>,
        powertrain_load: PyReadonlyArray3<'py, Complex64>,
        chassis_load: PyReadonlyArray2<'py, Complex64>,
        method: &str,
        order: Option<usize>,
        tolerance: f64,
        max_terms: usize,
        modal: bool,
    ) -> PyResult<SweepArrays<'py>> {
        let problem = self.problem_for(&shapes, &output_rows, &load_rows)?;
        let freqs = slice(&frequencies, "frequencies")?;
        let f = freqs.len();
        let props = mount_properties(
            &stiffness,
            &mount_damping,
            &loss_factor,
            f,
            problem.n_mounts(),
        )?;
        let fp_view = powertrain_load.as_array();
        let cases = fp_view.dim().2;
        // (1, 6, L): the same loads at every frequency (kept as 6 × L, not copied F times).
        if (fp_view.dim() != (f, 6, cases) && fp_view.dim() != (1, 6, cases)) || cases == 0 {
            return Err(input_err(format!(
                "powertrain_load: expected ({f}, 6, load cases) or (1, 6, load cases)"
            )));
        }
        let fp: Vec<Complex64> = fp_view.iter().copied().collect();
        let fc = complex_rows(&chassis_load, f, problem.n_loads(), "chassis_load")?;
        let method = parse_method(method, order, tolerance, max_terms)?;
        let input = SweepInput {
            frequencies_hz: freqs,
            mount_properties: &props,
            powertrain_load: &fp,
            chassis_load: &fc,
            cases,
            modal,
        };
        let work = f
            .saturating_mul(work_per_frequency(&problem))
            .saturating_mul(cases);
        let out = run_interruptible(py, work, |cancel| {
            sweep::frequency_response_cancellable(&problem, &input, method, cancel)
        })?;
        Ok((
            PyArray1::from_vec(py, out.powertrain),
            PyArray1::from_vec(py, out.modal),
            PyArray1::from_vec(py, out.outputs),
            PyArray1::from_vec(py, out.mount_forces),
            PyArray1::from_vec(py, out.converged),
            PyArray1::from_vec(py, out.terms),
        ))
    }

    /// The responses of D designs in one call: properties (D·R, Nm, 3), (D·R, Nm, 3), (D·R, Nm)
    /// with R = 1 or F, and optionally each design's mount geometry, offsets (D·Nm, 3) and axes
    /// (D·Nm, 3, 3) (both empty: the core's). Flat row-major (D, F, 6), (D, F, k), (D, F, 3 Nm),
    /// each empty unless kept.
    #[pyo3(signature = (shapes, output_rows, load_rows, frequencies, designs, stiffness, mount_damping,
                        loss_factor, offsets, axes, powertrain_load, chassis_load, method, order, tolerance,
                        max_terms, keep_powertrain, keep_outputs, keep_mount_forces))]
    fn design_responses<'py>(
        &self,
        py: Python<'py>,
        shapes: PyReadonlyArray2<'py, f64>,
        output_rows: PyReadonlyArray1<'py, i64>,
        load_rows: PyReadonlyArray1<'py, i64>,
        frequencies: PyReadonlyArray1<'py, f64>,
        designs: usize,
        stiffness: PyReadonlyArray3<'py, f64>,
        mount_damping: PyReadonlyArray3<'py, f64>,
        loss_factor: PyReadonlyArray2<'py, f64>,
        offsets: PyReadonlyArray2<'py, f64>,
        axes: PyReadonlyArray3<'py, f64>,
        powertrain_load: PyReadonlyArray2<'py, Complex64>,
        chassis_load: PyReadonlyArray2<'py, Complex64>,
        method: &str,
        order: Option<usize>,
        tolerance: f64,
        max_terms: usize,
        keep_powertrain: bool,
        keep_outputs: bool,
        keep_mount_forces: bool,
    ) -> PyResult<DesignArrays<'py>> {
        let problem = self.problem_for(&shapes, &output_rows, &load_rows)?;
        let freqs = slice(&frequencies, "frequencies")?;
        let f = freqs.len();
        let nm = problem.n_mounts();
        let rows_total = stiffness.as_array().dim().0;
        if designs == 0 || !rows_total.is_multiple_of(designs) {
            return Err(input_err(
                "designs: the property arrays must hold R sets per design",
            ));
        }
        let rows = rows_total / designs;
        let props = mount_properties(&stiffness, &mount_damping, &loss_factor, rows_total, nm)?;
        let geometry = if offsets.as_array().dim().0 == 0 {
            Vec::new()
        } else {
            mounts_from(&offsets, &axes)?
        };
        let fp_view = powertrain_load.as_array();
        if fp_view.dim() != (f, 6) && fp_view.dim() != (1, 6) {
            return Err(input_err(format!(
                "powertrain_load: expected ({f}, 6) or (1, 6)"
            )));
        }
        let fp: Vec<Complex64> = fp_view.iter().copied().collect();
        let fc = complex_rows(&chassis_load, f, problem.n_loads(), "chassis_load")?;
        let method = parse_method(method, order, tolerance, max_terms)?;
        let input = SweepInput {
            frequencies_hz: freqs,
            mount_properties: &[],
            powertrain_load: &fp,
            chassis_load: &fc,
            cases: 1,
            modal: false,
        };
        let batch = Designs {
            properties: &props,
            rows,
            geometry: &geometry,
        };
        let keep = Keep {
            powertrain: keep_powertrain,
            outputs: keep_outputs,
            mount_forces: keep_mount_forces,
        };
        let work = designs
            .saturating_mul(f)
            .saturating_mul(work_per_frequency(&problem));
        // A failure names its design; the exception keeps the class of the kernel's error.
        let failed = Mutex::new(None);
        let out = run_interruptible(py, work, |cancel| {
            design_responses(&problem, &batch, &input, method, keep, cancel).map_err(|failure| {
                *failed.lock().unwrap_or_else(|e| e.into_inner()) = Some(failure.design);
                failure.error
            })
        })
        .map_err(
            |err| match *failed.lock().unwrap_or_else(|e| e.into_inner()) {
                Some(d) if !err.is_instance_of::<PyKeyboardInterrupt>(py) => {
                    let message = format!("design {d}: {}", err.value(py));
                    let kind = err.get_type(py);
                    PyErr::from_type(kind, message)
                }
                _ => err,
            },
        )?;
        Ok((
            PyArray1::from_vec(py, out.powertrain),
            PyArray1::from_vec(py, out.outputs),
            PyArray1::from_vec(py, out.mount_forces),
        ))
    }

    /// The same core with the mounts at other offsets and axes (the attachment rows, modes and
    /// damping are shared work already done).
    fn with_mounts(
        &self,
        offsets: PyReadonlyArray2<'_, f64>,
        axes: PyReadonlyArray3<'_, f64>,
    ) -> PyResult<Self> {
        let mounts = mounts_from(&offsets, &axes)?;
        if mounts.len() != self.problem.n_mounts() {
            return Err(input_err("mounts: the number of mounts must stay the same"));
        }
        let mut problem = self.problem.clone();
        problem.mounts = mounts;
        Ok(Self {
            problem,
            with_rows: Mutex::new(None),
        })
    }

    /// Exact derivatives of the response to one load case with respect to P design variables:
    /// flat row-major (F, 6, P), (F, k, P), (F, 3 Nm, P). The variables' effect on the mounts:
    /// property derivatives (F·P or P, Nm, 3) and (F·P or P, Nm), offset and axis-rate
    /// derivatives (P, Nm, 3).
    #[pyo3(signature = (shapes, output_rows, load_rows, frequencies, stiffness, mount_damping, loss_factor,
                        powertrain_load, chassis_load, d_stiffness, d_damping, d_loss_factor, d_offsets, spins))]
    #[allow(clippy::too_many_arguments)]
    fn sensitivity<'py>(
        &self,
        py: Python<'py>,
        shapes: PyReadonlyArray2<'py, f64>,
        output_rows: PyReadonlyArray1<'py, i64>,
        load_rows: PyReadonlyArray1<'py, i64>,
        frequencies: PyReadonlyArray1<'py, f64>,
        stiffness: PyReadonlyArray3<'py, f64>,
        mount_damping: PyReadonlyArray3<'py, f64>,
        loss_factor: PyReadonlyArray2<'py, f64>,
        powertrain_load: PyReadonlyArray2<'py, Complex64>,
        chassis_load: PyReadonlyArray2<'py, Complex64>,
        d_stiffness: PyReadonlyArray3<'py, f64>,
        d_damping: PyReadonlyArray3<'py, f64>,
        d_loss_factor: PyReadonlyArray2<'py, f64>,
        d_offsets: PyReadonlyArray3<'py, f64>,
        spins: PyReadonlyArray3<'py, f64>,
    ) -> PyResult<DerivativeArrays<'py>> {
        let setup = self.design_setup(
            &shapes,
            &output_rows,
            &load_rows,
            &frequencies,
            &stiffness,
            &mount_damping,
            &loss_factor,
            &powertrain_load,
            &chassis_load,
            &d_stiffness,
            &d_damping,
            &d_loss_factor,
            &d_offsets,
            &spins,
        )?;
        let (problem, input, design) = setup.views(slice(&frequencies, "frequencies")?);
        let work = input
            .len()
            .saturating_mul(work_per_frequency(problem))
            .saturating_mul(6 + problem.n_interface());
        let out = run_interruptible(py, work, |cancel| {
            crate::sensitivity::derivatives(problem, &input, &design, cancel)
        })?;
        Ok((
            PyArray1::from_vec(py, out.powertrain),
            PyArray1::from_vec(py, out.outputs),
            PyArray1::from_vec(py, out.mount_forces),
        ))
    }

    /// The gradient (P,) of a real objective with `dJ = Re Σ_f gᵀ dX` from the forward and
    /// adjoint solutions at the mounts, (F, 6) CG motions and (F, 3 Nm) interface displacements
    /// each, and the weights on the mount forces ((F, 3 Nm), or 0 rows); the design derivatives as
    /// [`Self::sensitivity`].
    #[pyo3(signature = (frequencies, stiffness, mount_damping, loss_factor, d_stiffness, d_damping, d_loss_factor,
                        d_offsets, spins, forward_powertrain, forward_interface, adjoint_powertrain,
                        adjoint_interface, force_weights))]
    #[allow(clippy::too_many_arguments)]
    fn gradient<'py>(
        &self,
        py: Python<'py>,
        frequencies: PyReadonlyArray1<'py, f64>,
        stiffness: PyReadonlyArray3<'py, f64>,
        mount_damping: PyReadonlyArray3<'py, f64>,
        loss_factor: PyReadonlyArray2<'py, f64>,
        d_stiffness: PyReadonlyArray3<'py, f64>,
        d_damping: PyReadonlyArray3<'py, f64>,
        d_loss_factor: PyReadonlyArray2<'py, f64>,
        d_offsets: PyReadonlyArray3<'py, f64>,
        spins: PyReadonlyArray3<'py, f64>,
        forward_powertrain: PyReadonlyArray2<'py, Complex64>,
        forward_interface: PyReadonlyArray2<'py, Complex64>,
        adjoint_powertrain: PyReadonlyArray2<'py, Complex64>,
        adjoint_interface: PyReadonlyArray2<'py, Complex64>,
        force_weights: PyReadonlyArray2<'py, Complex64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let freqs = slice(&frequencies, "frequencies")?;
        let f = freqs.len();
        let (nm, m) = (self.problem.n_mounts(), self.problem.n_interface());
        let props = mount_properties(&stiffness, &mount_damping, &loss_factor, f, nm)?;
        let (d_props, d_off, d_spins, variables) = design_arrays(
            &d_stiffness,
            &d_damping,
            &d_loss_factor,
            &d_offsets,
            &spins,
            f,
            nm,
        )?;
        let fp = complex_rows(&forward_powertrain, f, 6, "forward_powertrain")?;
        let fu = complex_rows(&forward_interface, f, m, "forward_interface")?;
        let ap = complex_rows(&adjoint_powertrain, f, 6, "adjoint_powertrain")?;
        let au = complex_rows(&adjoint_interface, f, m, "adjoint_interface")?;
        let gf = if force_weights.as_array().dim().0 == 0 {
            Vec::new()
        } else {
            complex_rows(&force_weights, f, m, "force_weights")?
        };
        let input = SweepInput {
            frequencies_hz: freqs,
            mount_properties: &props,
            powertrain_load: &[],
            chassis_load: &[],
            cases: 1,
            modal: false,
        };
        let design = crate::sensitivity::DesignDerivatives {
            variables,
            properties: &d_props,
            offsets: &d_off,
            spins: &d_spins,
        };
        let solutions = crate::sensitivity::AdjointSolutions {
            forward_powertrain: &fp,
            forward_interface: &fu,
            adjoint_powertrain: &ap,
            adjoint_interface: &au,
            force_weights: &gf,
        };
        let work = f.saturating_mul(variables).saturating_mul(nm);
        let grad = run_interruptible(py, work, |cancel| {
            crate::sensitivity::gradient(&self.problem, &input, &design, &solutions, cancel)
        })?;
        Ok(PyArray1::from_vec(py, grad))
    }

    /// ρ(D) at each frequency.
    fn spectral_radius<'py>(
        &self,
        py: Python<'py>,
        frequencies: PyReadonlyArray1<'py, f64>,
        stiffness: PyReadonlyArray3<'py, f64>,
        mount_damping: PyReadonlyArray3<'py, f64>,
        loss_factor: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let freqs = slice(&frequencies, "frequencies")?;
        let f = freqs.len();
        let props = mount_properties(
            &stiffness,
            &mount_damping,
            &loss_factor,
            f,
            self.problem.n_mounts(),
        )?;
        let fp = vec![Complex64::new(0.0, 0.0); 6 * f];
        let input = SweepInput {
            frequencies_hz: freqs,
            mount_properties: &props,
            powertrain_load: &fp,
            chassis_load: &[],
            cases: 1,
            modal: true,
        };
        let work = f.saturating_mul(work_per_frequency(&self.problem));
        let rho = run_interruptible(py, work, |cancel| {
            sweep::spectral_radius_cancellable(&self.problem, &input, cancel)
        })?;
        Ok(PyArray1::from_vec(py, rho))
    }

    /// ρ(D) (F,) and its exact derivatives with respect to P design variables, flat row-major
    /// (F, P); NaN at the frequencies where ρ is not differentiable (the largest eigenvalue
    /// modulus of AB shared). The design derivatives as [`Self::sensitivity`].
    #[pyo3(signature = (frequencies, stiffness, mount_damping, loss_factor, d_stiffness, d_damping, d_loss_factor,
                        d_offsets, spins))]
    #[allow(clippy::too_many_arguments)]
    fn spectral_radius_sensitivity<'py>(
        &self,
        py: Python<'py>,
        frequencies: PyReadonlyArray1<'py, f64>,
        stiffness: PyReadonlyArray3<'py, f64>,
        mount_damping: PyReadonlyArray3<'py, f64>,
        loss_factor: PyReadonlyArray2<'py, f64>,
        d_stiffness: PyReadonlyArray3<'py, f64>,
        d_damping: PyReadonlyArray3<'py, f64>,
        d_loss_factor: PyReadonlyArray2<'py, f64>,
        d_offsets: PyReadonlyArray3<'py, f64>,
        spins: PyReadonlyArray3<'py, f64>,
    ) -> PyResult<RadiusArrays<'py>> {
        let freqs = slice(&frequencies, "frequencies")?;
        let f = freqs.len();
        let nm = self.problem.n_mounts();
        let props = mount_properties(&stiffness, &mount_damping, &loss_factor, f, nm)?;
        let (d_props, d_off, d_spins, variables) = design_arrays(
            &d_stiffness,
            &d_damping,
            &d_loss_factor,
            &d_offsets,
            &spins,
            f,
            nm,
        )?;
        // ρ needs no load: one zero load for every frequency.
        let fp = [Complex64::new(0.0, 0.0); 6];
        let input = SweepInput {
            frequencies_hz: freqs,
            mount_properties: &props,
            powertrain_load: &fp,
            chassis_load: &[],
            cases: 1,
            modal: false,
        };
        let design = crate::sensitivity::DesignDerivatives {
            variables,
            properties: &d_props,
            offsets: &d_off,
            spins: &d_spins,
        };
        let work = f
            .saturating_mul(work_per_frequency(&self.problem))
            .saturating_mul(self.problem.n_interface());
        let (rho, drho) = run_interruptible(py, work, |cancel| {
            crate::radius_sensitivity::spectral_radius_derivatives(
                &self.problem,
                &input,
                &design,
                cancel,
            )
        })?;
        Ok((PyArray1::from_vec(py, rho), PyArray1::from_vec(py, drho)))
    }

    /// Z^p (6×6), Z^c (n×n), A (6×n), B (n×6) as flat row-major arrays, and ρ(D), at one frequency.
    fn coupling_matrix<'py>(
        &self,
        py: Python<'py>,
        frequency: f64,
        stiffness: PyReadonlyArray3<'py, f64>,
        mount_damping: PyReadonlyArray3<'py, f64>,
        loss_factor: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<CouplingArrays<'py>> {
        if !frequency.is_finite() || frequency < 0.0 {
            return Err(input_err("frequency: expected a finite value >= 0 Hz"));
        }
        let props = mount_properties(
            &stiffness,
            &mount_damping,
            &loss_factor,
            1,
            self.problem.n_mounts(),
        )?;
        let cm = run_detached(py, || coupling_matrices(&self.problem, &props, frequency))?;
        let zp: Vec<Complex64> = (0..6)
            .flat_map(|i| (0..6).map(move |j| (i, j)))
            .map(|(i, j)| cm.zp[(i, j)])
            .collect();
        Ok((
            PyArray1::from_vec(py, zp),
            PyArray1::from_vec(py, row_major(&cm.zc)),
            PyArray1::from_vec(py, row_major(&cm.a)),
            PyArray1::from_vec(py, row_major(&cm.b)),
            cm.spectral_radius,
        ))
    }
}

/// The owned inputs of a sensitivity call; [`DesignSetup::views`] lends them to the kernel.
struct DesignSetup {
    problem: Arc<Problem>,
    props: Vec<MountProperties>,
    powertrain_load: Vec<Complex64>,
    chassis_load: Vec<Complex64>,
    d_props: Vec<MountProperties>,
    d_offsets: Vec<Vector3<f64>>,
    spins: Vec<Vector3<f64>>,
    variables: usize,
}

impl DesignSetup {
    fn views<'a>(
        &'a self,
        frequencies: &'a [f64],
    ) -> (
        &'a Problem,
        SweepInput<'a>,
        crate::sensitivity::DesignDerivatives<'a>,
    ) {
        (
            &self.problem,
            SweepInput {
                frequencies_hz: frequencies,
                mount_properties: &self.props,
                powertrain_load: &self.powertrain_load,
                chassis_load: &self.chassis_load,
                cases: 1,
                modal: false,
            },
            crate::sensitivity::DesignDerivatives {
                variables: self.variables,
                properties: &self.d_props,
                offsets: &self.d_offsets,
                spins: &self.spins,
            },
        )
    }
}

impl CoupledCore {
    #[allow(clippy::too_many_arguments)]
    fn design_setup(
        &self,
        shapes: &PyReadonlyArray2<'_, f64>,
        output_rows: &PyReadonlyArray1<'_, i64>,
        load_rows: &PyReadonlyArray1<'_, i64>,
        frequencies: &PyReadonlyArray1<'_, f64>,
        stiffness: &PyReadonlyArray3<'_, f64>,
        mount_damping: &PyReadonlyArray3<'_, f64>,
        loss_factor: &PyReadonlyArray2<'_, f64>,
        powertrain_load: &PyReadonlyArray2<'_, Complex64>,
        chassis_load: &PyReadonlyArray2<'_, Complex64>,
        d_stiffness: &PyReadonlyArray3<'_, f64>,
        d_damping: &PyReadonlyArray3<'_, f64>,
        d_loss_factor: &PyReadonlyArray2<'_, f64>,
        d_offsets: &PyReadonlyArray3<'_, f64>,
        spins: &PyReadonlyArray3<'_, f64>,
    ) -> PyResult<DesignSetup> {
        let problem = self.problem_for(shapes, output_rows, load_rows)?;
        let f = slice(frequencies, "frequencies")?.len();
        let nm = problem.n_mounts();
        let props = mount_properties(stiffness, mount_damping, loss_factor, f, nm)?;
        let fp = powertrain_load.as_array();
        if fp.dim() != (f, 6) && fp.dim() != (1, 6) {
            return Err(input_err(format!(
                "powertrain_load: expected ({f}, 6) or (1, 6)"
            )));
        }
        let fc = complex_rows(chassis_load, f, problem.n_loads(), "chassis_load")?;
        let (d_props, d_offsets, spins, variables) = design_arrays(
            d_stiffness,
            d_damping,
            d_loss_factor,
            d_offsets,
            spins,
            f,
            nm,
        )?;
        Ok(DesignSetup {
            props,
            powertrain_load: fp.iter().copied().collect(),
            chassis_load: fc,
            d_props,
            d_offsets,
            spins,
            variables,
            problem,
        })
    }
}

/// The design derivatives as the kernels take them: property derivatives ((F·P or P), Nm),
/// offset and axis-rate derivatives (P, Nm, 3), and P.
#[allow(clippy::type_complexity)]
fn design_arrays(
    d_stiffness: &PyReadonlyArray3<'_, f64>,
    d_damping: &PyReadonlyArray3<'_, f64>,
    d_loss_factor: &PyReadonlyArray2<'_, f64>,
    d_offsets: &PyReadonlyArray3<'_, f64>,
    spins: &PyReadonlyArray3<'_, f64>,
    f: usize,
    nm: usize,
) -> PyResult<(
    Vec<MountProperties>,
    Vec<Vector3<f64>>,
    Vec<Vector3<f64>>,
    usize,
)> {
    let geometry = |a: &PyReadonlyArray3<'_, f64>, name: &str| -> PyResult<Vec<Vector3<f64>>> {
        let v = a.as_array();
        if v.dim().1 != nm || v.dim().2 != 3 {
            return Err(input_err(format!("{name}: expected (P, {nm}, 3)")));
        }
        Ok(v.outer_iter()
            .flat_map(|p| {
                p.outer_iter()
                    .map(|r| Vector3::new(r[0], r[1], r[2]))
                    .collect::<Vec<_>>()
            })
            .collect())
    };
    let variables = d_offsets.as_array().dim().0;
    let rows = d_stiffness.as_array().dim().0;
    if rows != variables && rows != f * variables {
        return Err(input_err(format!(
            "d_stiffness: expected ({variables} or {f}·{variables}, {nm}, 3)"
        )));
    }
    Ok((
        mount_properties(d_stiffness, d_damping, d_loss_factor, rows, nm)?,
        geometry(d_offsets, "d_offsets")?,
        geometry(spins, "spins")?,
        variables,
    ))
}

fn mount_properties(
    stiffness: &PyReadonlyArray3<'_, f64>,
    damping: &PyReadonlyArray3<'_, f64>,
    loss_factor: &PyReadonlyArray2<'_, f64>,
    n_freq: usize,
    n_mounts: usize,
) -> PyResult<Vec<MountProperties>> {
    let (k, c, eta) = (
        stiffness.as_array(),
        damping.as_array(),
        loss_factor.as_array(),
    );
    // A leading axis of 1: the same properties at every frequency (kept once, not F times).
    let rows = k.dim().0;
    if (rows != n_freq && rows != 1)
        || k.dim() != (rows, n_mounts, 3)
        || c.dim() != (rows, n_mounts, 3)
        || eta.dim() != (rows, n_mounts)
    {
        return Err(input_err(
            "mount properties: expected (F, Nm, 3) or (1, Nm, 3) stiffness and damping and (F, Nm) or (1, Nm) loss factors",
        ));
    }
    let mut props = Vec::with_capacity(rows * n_mounts);
    for f in 0..rows {
        for i in 0..n_mounts {
            props.push(MountProperties {
                stiffness: [k[[f, i, 0]], k[[f, i, 1]], k[[f, i, 2]]],
                damping: [c[[f, i, 0]], c[[f, i, 1]], c[[f, i, 2]]],
                loss_factor: eta[[f, i]],
            });
        }
    }
    Ok(props)
}

fn complex_rows(
    a: &PyReadonlyArray2<'_, Complex64>,
    rows: usize,
    cols: usize,
    name: &str,
) -> PyResult<Vec<Complex64>> {
    let v = a.as_array();
    if v.dim() != (rows, cols) {
        return Err(input_err(format!("{name}: expected ({rows}, {cols})")));
    }
    Ok(v.iter().copied().collect())
}

fn parse_method(
    method: &str,
    order: Option<usize>,
    tolerance: f64,
    max_terms: usize,
) -> PyResult<Method> {
    Ok(match method {
        "exact" => Method::Exact,
        "neumann" => Method::Neumann {
            order,
            tolerance,
            max_terms,
        },
        "second_order" => Method::SecondOrder,
        "diagonal" => Method::Diagonal,
        other => return Err(input_err(format!("method: unknown method {other:?}"))),
    })
}

/// The CG-motion, output and mount-force derivatives of `CoupledCore.sensitivity`.
type DerivativeArrays<'py> = (
    Bound<'py, PyArray1<Complex64>>,
    Bound<'py, PyArray1<Complex64>>,
    Bound<'py, PyArray1<Complex64>>,
);
type DesignArrays<'py> = (
    Bound<'py, PyArray1<Complex64>>,
    Bound<'py, PyArray1<Complex64>>,
    Bound<'py, PyArray1<Complex64>>,
);
type SweepArrays<'py> = (
    Bound<'py, PyArray1<Complex64>>,
    Bound<'py, PyArray1<Complex64>>,
    Bound<'py, PyArray1<Complex64>>,
    Bound<'py, PyArray1<Complex64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<u32>>,
);

type CouplingArrays<'py> = (
    Bound<'py, PyArray1<Complex64>>,
    Bound<'py, PyArray1<Complex64>>,
    Bound<'py, PyArray1<Complex64>>,
    Bound<'py, PyArray1<Complex64>>,
    f64,
);

/// ρ(D) (F,) and its derivatives (F · P,) of `CoupledCore.spectral_radius_sensitivity`.
type RadiusArrays<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

fn row_major(m: &Mat<Complex64>) -> Vec<Complex64> {
    (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| (i, j)))
        .map(|(i, j)| m[(i, j)])
        .collect()
}

/// Global complex stiffness `R diag(k(1 + jη) + jωc) Rᵀ` of mounts at given frequencies: the
/// core's one mount law, for the Python layer. `stiffness`, `damping` (F, Nm, 3) or (1, Nm, 3),
/// `loss_factor` (F, Nm) or (1, Nm), `axes` (Nm, 3, 3) with the local axes as columns,
/// `frequencies` (F,) in Hz; returns (F, Nm, 3, 3) flattened, row-major.
#[pyfunction]
fn mount_stiffness<'py>(
    py: Python<'py>,
    stiffness: PyReadonlyArray3<'py, f64>,
    damping: PyReadonlyArray3<'py, f64>,
    loss_factor: PyReadonlyArray2<'py, f64>,
    axes: PyReadonlyArray3<'py, f64>,
    frequencies: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<Complex64>>> {
    let f = slice(&frequencies, "frequencies")?;
    let axes = axes.as_array();
    let nm = axes.dim().0;
    if axes.dim() != (nm, 3, 3) {
        return Err(input_err("axes: expected (Nm, 3, 3)"));
    }
    let geometry: Vec<MountGeometry> = (0..nm)
        .map(|i| MountGeometry {
            offset: Vector3::zeros(),
            axes: Matrix3::from_fn(|r, c| axes[[i, r, c]]),
        })
        .collect();
    let props = mount_properties(&stiffness, &damping, &loss_factor, f.len(), nm)?;
    let per_frequency = props.len() > nm;
    let mut out = Vec::with_capacity(f.len() * nm * 9);
    for (j, &hz) in f.iter().enumerate() {
        let omega = 2.0 * std::f64::consts::PI * hz;
        for (i, geo) in geometry.iter().enumerate() {
            let p = &props[if per_frequency { j * nm + i } else { i }];
            out.extend(geo.global_stiffness(p, omega).iter().flatten());
        }
    }
    Ok(numpy::IntoPyArray::into_pyarray(out, py))
}

/// `T_i` (eq. 9) of mounts at `offsets` (Nm, 3) = mount point minus the powertrain's CG (m):
/// the core's one kinematic matrix, for the Python layer (the mount-system analysis). Returns
/// (Nm, 3, 6) flattened, row-major.
#[pyfunction]
fn mount_kinematics<'py>(
    py: Python<'py>,
    offsets: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let offsets = offsets.as_array();
    let nm = offsets.dim().0;
    if offsets.dim() != (nm, 3) {
        return Err(input_err("offsets: expected (Nm, 3)"));
    }
    let mut out = Vec::with_capacity(nm * 18);
    for i in 0..nm {
        let geo = MountGeometry {
            offset: Vector3::new(offsets[[i, 0]], offsets[[i, 1]], offsets[[i, 2]]),
            axes: Matrix3::identity(),
        };
        let t = geo.kinematics();
        for r in 0..3 {
            out.extend((0..6).map(|c| t[(r, c)]));
        }
    }
    Ok(numpy::IntoPyArray::into_pyarray(out, py))
}

/// The instruction set the vector kernels run with ("avx512", "avx2+fma", "baseline"); the
/// environment variable PTCOUPLING_SIMD can lower it.
#[pyfunction]
fn simd_level() -> &'static str {
    crate::simd::simd_level_name()
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<CoupledCore>()?;
    m.add_function(wrap_pyfunction!(simd_level, m)?)?;
    m.add_function(wrap_pyfunction!(mount_stiffness, m)?)?;
    m.add_function(wrap_pyfunction!(mount_kinematics, m)?)?;
    m.add("NEUMANN_TOLERANCE", crate::tolerances::NEUMANN_TOLERANCE)?;
    m.add("CONDITION_LIMIT", crate::tolerances::CONDITION_LIMIT)?;
    m.add("RIGID_MOUNT_RATIO", crate::tolerances::RIGID_MOUNT_RATIO)?;
    m.add("NEUMANN_MAX_TERMS", crate::tolerances::NEUMANN_MAX_TERMS)?;
    m.add("UNRESTRAINED_RATIO", crate::tolerances::UNRESTRAINED_RATIO)?;
    m.add("FREE_POLE_RATIO", crate::tolerances::FREE_POLE_RATIO)?;
    m.add(
        "FIXED_POINT_TOLERANCE",
        crate::tolerances::FIXED_POINT_TOLERANCE,
    )?;
    m.add(
        "FIXED_POINT_MAX_ITERATIONS",
        crate::tolerances::FIXED_POINT_MAX_ITERATIONS,
    )?;
    Ok(())
}
