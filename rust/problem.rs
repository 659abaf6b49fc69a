//! The frequency-independent inputs of a coupled powertrain–chassis problem.

use std::sync::{Arc, Mutex};

use faer::Mat;
use nalgebra::Matrix6;

use crate::C64;
use crate::complex_modes::ComplexModes;
use crate::error::{Result, invalid};
use crate::mount::{MountGeometry, MountProperties};

/// Modal damping matrix `β = Φᵀ C Φ` (rad/s).
#[derive(Debug, Clone)]
pub enum ModalDamping {
    /// `β_kk` only (proportional damping): the fast interface elimination applies.
    Diagonal(Vec<f64>),
    /// Full n × n β (e.g. discrete dampers): dense factorisation per frequency.
    Full(Mat<f64>),
}

/// Up to this many modes a sweep of any length takes the complex modes (their eigen-solution
/// costs less than a short dense sweep).
pub const COMPLEX_MODES_ALWAYS: usize = 400;

/// With more modes, a sweep of fewer frequencies (times designs or load cases) than this does
/// not compute them: the eigen-solution of the 2n × 2n state-space matrix costs about as much
/// as this many dense frequencies.
pub const COMPLEX_MODES_MIN_SWEEP: usize = 256;

/// Which route a caller asks for (the model's `route` argument); [`Problem::route`] decides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RouteRequest {
    /// Diagonal β: the interface elimination; full β: the complex modes where they pass their
    /// checks, else the dense factorisation.
    #[default]
    Auto,
    /// The complex modes for a diagonal β too (where they pass their checks).
    ComplexModes,
    /// The dense (6 + n) factorisation per frequency, for any β (the reference).
    Dense,
}

/// The route that solves the exact response and applies the grounded chassis impedance.
#[derive(Debug, Clone)]
pub enum Route {
    /// Diagonal β: elimination through the interface with the modal impedances `Δ_k`.
    Elimination,
    /// Elimination through the interface with the chassis's complex modes.
    ComplexModes(Arc<ComplexModes>),
    /// One dense factorisation per frequency.
    Dense,
}

/// Powertrain, mounts and the rows of the chassis basis the computation needs.
///
/// Only the attachment rows `Φ_a` (3 per mount, components T1..T3 of its node, mount order),
/// the output rows and the loaded rows of Φ enter the computation: an N × N matrix is never
/// formed, and Φ itself is never copied whole.
#[derive(Debug, Clone)]
pub struct Problem {
    pub mass_matrix: Matrix6<f64>,
    pub mounts: Vec<MountGeometry>,
    /// `Φ_a`, 3·Nm × n.
    pub phi_attach: Mat<f64>,
    /// Rows of Φ at the output DOFs, k × n.
    pub phi_output: Mat<f64>,
    /// Rows of Φ at the loaded chassis DOFs, L × n.
    pub phi_load: Mat<f64>,
    /// Natural angular frequencies ω_k (rad/s).
    pub omega_modes: Vec<f64>,
    pub damping: ModalDamping,
    /// Products `Φ_a[a,k]·Φ_a[b,k]` for a ≤ b: `H = Φ_a Δ⁻¹ Φ_aᵀ` (packed pairs) is then n
    /// contiguous real-by-complex AXPYs.
    pub(crate) pairs: ModeProducts,
    /// Products `Φ_o[r,k]·Φ_a[a,k]` (column r·3Nm + a), for the output receptance
    /// `Φ_o Δ⁻¹ Φ_aᵀ` of the outputs-only sweep; empty beyond [`OUTPUT_PAIRS_MAX`] outputs.
    pub(crate) output_pairs: ModeProducts,
    /// Φ_a row-major (3·Nm × n), for AXPYs over the modes.
    pub(crate) phi_attach_rows: Vec<f64>,
    /// Φ_o row-major (k × n).
    pub(crate) phi_output_rows: Vec<f64>,
    /// `Σ_a Φ_a[a,k]²`, the attachment weight of each mode (near-resonance detection).
    pub(crate) attach_weight: Vec<f64>,
    /// The route asked for (default [`RouteRequest::Auto`]).
    pub route_request: RouteRequest,
    /// The chassis's complex modes, computed on first use and shared by the problem's copies
    /// (they depend on Λ, β and Φ_a only), or why they were refused.
    pub(crate) complex_modes: Arc<Mutex<Option<CachedModes>>>,
}

/// The complex modes with the inputs they were computed from: a copy whose β, frequencies or
/// attachment rows were changed afterwards (the fields are public) computes its own.
#[derive(Debug)]
pub(crate) struct CachedModes {
    omega_modes: Vec<f64>,
    damping: ModalDamping,
    phi_attach: Mat<f64>,
    modes: std::result::Result<Arc<ComplexModes>, String>,
}

fn same_damping(a: &ModalDamping, b: &ModalDamping) -> bool {
    match (a, b) {
        (ModalDamping::Diagonal(x), ModalDamping::Diagonal(y)) => x == y,
        (ModalDamping::Full(x), ModalDamping::Full(y)) => x == y,
        _ => false,
    }
}

/// Real weights per mode and column, mode-major (n × `stride`): the sums `Σ_k w[k, p] Δ_k⁻¹`
/// over the modes are then contiguous real-by-complex AXPYs.
#[derive(Debug, Clone, Default)]
pub(crate) struct ModeProducts {
    pub(crate) values: Vec<f64>,
    /// Columns in use.
    pub(crate) count: usize,
    /// Row length: `count` padded with zeros to a multiple of 8 (whole register blocks).
    pub(crate) stride: usize,
}

impl ModeProducts {
    /// `n` rows of `count` columns, column p of row k being `weight(k, p)`.
    fn new(n: usize, count: usize, weight: impl Fn(usize, usize) -> f64) -> Self {
        let stride = count.div_ceil(8) * 8;
        let mut values = vec![0.0; n * stride];
        for k in 0..n {
            for p in 0..count {
                values[k * stride + p] = weight(k, p);
            }
        }
        Self {
            values,
            count,
            stride,
        }
    }
}

/// Up to this many output DOFs the outputs-only sweep forms the output receptance from
/// precomputed products (k·3Nm more pair sums); beyond it, Φ_o q costs less.
pub(crate) const OUTPUT_PAIRS_MAX: usize = 8;

/// The output-receptance products of `phi_output` (k × n) and `phi_attach` (3Nm × n).
fn output_pairs(phi_output: &Mat<f64>, phi_attach: &Mat<f64>) -> ModeProducts {
    let (k, m) = (phi_output.nrows(), phi_attach.nrows());
    if k > OUTPUT_PAIRS_MAX {
        return ModeProducts::default();
    }
    ModeProducts::new(phi_attach.ncols(), k * m, |mode, p| {
        phi_output[(p / m, mode)] * phi_attach[(p % m, mode)]
    })
}

/// The frequency-dependent inputs of a sweep (row-major, frequency first).
#[derive(Debug, Clone, Copy)]
pub struct SweepInput<'a> {
    pub frequencies_hz: &'a [f64],
    /// F × Nm mount properties, or Nm (frequency-independent).
    pub mount_properties: &'a [MountProperties],
    /// F × 6 × cases load at the CG (N, N·m): `cases` load cases solved together (the exact
    /// method shares each frequency's factorisation between them). A 6 × cases load (no
    /// frequency axis) is the same at every frequency.
    pub powertrain_load: &'a [C64],
    /// F × L amplitudes at the loaded chassis DOFs (N, N·m).
    pub chassis_load: &'a [C64],
    /// Number of load cases (≥ 1); a chassis load is allowed with one case only.
    pub cases: usize,
    /// Return the modal coordinates q^c (the exact method may skip them: outputs only).
    pub modal: bool,
}

impl Problem {
    pub fn new(
        mass_matrix: Matrix6<f64>,
        mounts: Vec<MountGeometry>,
        phi_attach: Mat<f64>,
        phi_output: Mat<f64>,
        phi_load: Mat<f64>,
        omega_modes: Vec<f64>,
        damping: ModalDamping,
    ) -> Result<Self> {
        let n = omega_modes.len();
        let m = 3 * mounts.len();
        if mounts.is_empty() {
            return Err(invalid("mounts: at least one mount is needed"));
        }
        if phi_attach.nrows() != m || phi_attach.ncols() != n {
            return Err(invalid(format!(
                "attachment rows: expected {m} × {n}, got {} × {}",
                phi_attach.nrows(),
                phi_attach.ncols()
            )));
        }
        if phi_output.ncols() != n || phi_load.ncols() != n {
            return Err(invalid(
                "output and load rows must have one column per mode",
            ));
        }
        match &damping {
            ModalDamping::Diagonal(b) if b.len() != n => {
                return Err(invalid(format!(
                    "damping: expected {n} modal values, got {}",
                    b.len()
                )));
            }
            ModalDamping::Full(b) if b.nrows() != n || b.ncols() != n => {
                return Err(invalid(format!("damping_matrix: expected {n} × {n}")));
            }
            _ => {}
        }
        // Pair p ↔ (a, b), a ≤ b, in the order a = 0, b = 0..m; a = 1, b = 1..m; ...
        let pair_index: Vec<(usize, usize)> =
            (0..m).flat_map(|a| (a..m).map(move |b| (a, b))).collect();
        let pairs = ModeProducts::new(n, pair_index.len(), |k, p| {
            phi_attach[(pair_index[p].0, k)] * phi_attach[(pair_index[p].1, k)]
        });
        let attach_weight = (0..n)
            .map(|k| {
                (0..m)
                    .map(|a| phi_attach[(a, k)] * phi_attach[(a, k)])
                    .sum()
            })
            .collect();
        let output_pairs = output_pairs(&phi_output, &phi_attach);
        let row_major = |a: &Mat<f64>| {
            (0..a.nrows())
                .flat_map(|r| (0..a.ncols()).map(move |c| (r, c)))
                .map(|(r, c)| a[(r, c)])
                .collect()
        };
        let phi_attach_rows = row_major(&phi_attach);
        let phi_output_rows = row_major(&phi_output);
        Ok(Self {
            mass_matrix,
            mounts,
            phi_attach,
            phi_output,
            phi_load,
            omega_modes,
            damping,
            pairs,
            output_pairs,
            phi_attach_rows,
            phi_output_rows,
            attach_weight,
            route_request: RouteRequest::Auto,
            complex_modes: Arc::new(Mutex::new(None)),
        })
    }

    /// The chassis's complex modes (computed on the first call), or why they are refused.
    pub fn complex_modes(&self) -> std::result::Result<Arc<ComplexModes>, String> {
        let mut cache = self
            .complex_modes
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        if let Some(c) = cache.as_ref()
            && self.computed_by(c)
        {
            return c.modes.clone();
        }
        let n = self.n_modes();
        let beta = match &self.damping {
            ModalDamping::Full(beta) => beta.clone(),
            ModalDamping::Diagonal(b) => Mat::from_fn(n, n, |i, j| if i == j { b[i] } else { 0.0 }),
        };
        let modes = ComplexModes::new(&self.omega_modes, beta.as_ref(), self.phi_attach.as_ref())
            .map(Arc::new);
        *cache = Some(CachedModes {
            omega_modes: self.omega_modes.clone(),
            damping: self.damping.clone(),
            phi_attach: self.phi_attach.clone(),
            modes: modes.clone(),
        });
        modes
    }

    /// The route of a sweep of `frequencies` frequencies (times designs or load cases): as
    /// [`Problem::route`], except that a short sweep with a large basis takes the dense route
    /// rather than wait for the complex modes, whose eigen-solution would cost more than the
    /// whole sweep by the dense route. The choice depends on the sweep's size only, not on
    /// whether the modes happen to be computed already, so that the same sweep gives the same
    /// bits whatever ran before it (in this process or on another).
    pub fn route_for(&self, frequencies: usize) -> Route {
        let full = matches!(self.damping, ModalDamping::Full(_));
        let needs_modes = match self.route_request {
            RouteRequest::Dense => false,
            RouteRequest::Auto => full,
            RouteRequest::ComplexModes => true,
        };
        if needs_modes
            && self.n_modes() > COMPLEX_MODES_ALWAYS
            && frequencies < COMPLEX_MODES_MIN_SWEEP
        {
            return if full {
                Route::Dense
            } else {
                Route::Elimination
            };
        }
        self.route()
    }

    /// Were these cached modes computed from this problem's β, Λ and Φ_a?
    fn computed_by(&self, c: &CachedModes) -> bool {
        c.omega_modes == self.omega_modes
            && same_damping(&c.damping, &self.damping)
            && c.phi_attach == self.phi_attach
    }

    /// The route of the exact solution and of Z^c, by β and the request: a full β is solved
    /// through its complex modes unless they are refused (then densely).
    pub fn route(&self) -> Route {
        let full = matches!(self.damping, ModalDamping::Full(_));
        match self.route_request {
            RouteRequest::Dense => Route::Dense,
            RouteRequest::Auto if !full => Route::Elimination,
            request => match self.complex_modes() {
                Ok(modes) if self.n_modes() > 0 => Route::ComplexModes(modes),
                _ if !full && request == RouteRequest::ComplexModes => Route::Elimination,
                _ => Route::Dense,
            },
        }
    }

    /// The route's name and why it was taken.
    pub fn route_description(&self) -> (&'static str, String) {
        let full = matches!(self.damping, ModalDamping::Full(_));
        match self.route() {
            Route::Elimination if self.route_request == RouteRequest::ComplexModes => (
                "elimination",
                format!(
                    "diagonal damping; the complex modes were asked for but refused: {}",
                    self.complex_modes().err().unwrap_or_default()
                ),
            ),
            Route::Elimination => (
                "elimination",
                "diagonal damping: the modal impedances".into(),
            ),
            Route::ComplexModes(modes) => (
                "complex_modes",
                format!(
                    "{} damping through {} complex modes (smallest normalisation {:.2}, \
                     reconstruction error {:.1e})",
                    if full { "full" } else { "diagonal" },
                    2 * modes.n_modes(),
                    modes.smallest_normalisation,
                    modes.reconstruction_error
                ),
            ),
            Route::Dense if self.route_request == RouteRequest::Dense => {
                ("dense", "the dense route was asked for".into())
            }
            Route::Dense => (
                "dense",
                match self.complex_modes() {
                    Err(reason) => format!("the complex modes are refused: {reason}"),
                    Ok(_) => "the basis has no modes".into(),
                },
            ),
        }
    }

    /// The same problem with other output and load rows (the rest is shared work already done).
    pub fn with_rows(&self, phi_output: Mat<f64>, phi_load: Mat<f64>) -> Result<Self> {
        let n = self.n_modes();
        if phi_output.ncols() != n || phi_load.ncols() != n {
            return Err(invalid(
                "output and load rows must have one column per mode",
            ));
        }
        let phi_output_rows = (0..phi_output.nrows())
            .flat_map(|r| (0..n).map(move |c| (r, c)))
            .map(|(r, c)| phi_output[(r, c)])
            .collect();
        let output_pairs = output_pairs(&phi_output, &self.phi_attach);
        Ok(Self {
            phi_output,
            phi_load,
            phi_output_rows,
            output_pairs,
            ..self.clone()
        })
    }

    pub fn n_modes(&self) -> usize {
        self.omega_modes.len()
    }

    pub fn n_mounts(&self) -> usize {
        self.mounts.len()
    }

    /// 3·Nm, the number of interface DOFs.
    pub fn n_interface(&self) -> usize {
        3 * self.mounts.len()
    }

    pub fn n_outputs(&self) -> usize {
        self.phi_output.nrows()
    }

    pub fn n_loads(&self) -> usize {
        self.phi_load.nrows()
    }

    /// Checks a sweep's array lengths against the problem (the kernels index without checks).
    pub fn check_input(&self, input: &SweepInput<'_>) -> Result<()> {
        let f = input.frequencies_hz.len();
        if input.mount_properties.len() != f * self.n_mounts()
            && input.mount_properties.len() != self.n_mounts()
        {
            return Err(invalid(
                "mount properties: expected one set per frequency and mount, or one per mount",
            ));
        }
        if input.cases == 0 {
            return Err(invalid("powertrain_load: at least one load case is needed"));
        }
        let per_frequency = 6 * input.cases;
        if input.powertrain_load.len() != f * per_frequency
            && input.powertrain_load.len() != per_frequency
        {
            return Err(invalid(
                "powertrain_load: expected (F, 6, load cases) or (6, load cases)",
            ));
        }
        if input.cases > 1 && self.n_loads() > 0 {
            return Err(invalid(
                "chassis_load: not supported with several load cases",
            ));
        }
        if input.chassis_load.len() != f * self.n_loads() {
            return Err(invalid(
                "chassis_load: expected one amplitude per frequency and loaded DOF",
            ));
        }
        if input
            .frequencies_hz
            .iter()
            .any(|v| !v.is_finite() || *v < 0.0)
        {
            return Err(invalid("frequencies: expected finite values >= 0 Hz"));
        }
        Ok(())
    }
}

impl<'a> SweepInput<'a> {
    pub fn len(&self) -> usize {
        self.frequencies_hz.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frequencies_hz.is_empty()
    }

    pub fn omega(&self, j: usize) -> f64 {
        2.0 * std::f64::consts::PI * self.frequencies_hz[j]
    }

    /// The properties of every mount at frequency j (one set per mount: the same at every j).
    pub fn mount_properties_at(&self, j: usize, n_mounts: usize) -> &'a [MountProperties] {
        let j = if self.mount_properties.len() == n_mounts {
            0
        } else {
            j
        };
        &self.mount_properties[j * n_mounts..(j + 1) * n_mounts]
    }

    /// The load at frequency j, 6 × cases row-major.
    pub fn powertrain_load_at(&self, j: usize) -> &'a [C64] {
        let width = 6 * self.cases;
        // A load without a frequency axis holds for every frequency.
        let j = if self.powertrain_load.len() == width {
            0
        } else {
            j
        };
        &self.powertrain_load[j * width..(j + 1) * width]
    }

    pub fn chassis_load_at(&self, j: usize, n_loads: usize) -> &'a [C64] {
        &self.chassis_load[j * n_loads..(j + 1) * n_loads]
    }
}
