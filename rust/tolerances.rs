//! Every numerical threshold of the core, in one place.
//!
//! How they relate. The exact solution is computed by elimination through the mount interface,
//! which divides by the modal impedances `Δ_k = ω_k² − ω² + jωβ_kk` and factorises small
//! systems without (or with only per-lane) pivoting. Each threshold guards one of those steps
//! and sends a frequency to a slower, safer route rather than return a result with lost digits:
//!
//! - [`NEAR_RESONANCE`] decides when `Δ_k` is too small against the mount terms it meets
//!   (`|Δ_k|₁ ≤ τ·‖k‖·Σφ²`): such a mode stays an unknown of the system (the bordered
//!   compliance form, or the scalar route) instead of being divided by. It is a loss-of-digits
//!   bound: at τ = 1e-3 the low-rank update loses at most about three digits to cancellation,
//!   which leaves ten or more of the sixteen.
//! - [`COMPLIANCE_GROWTH_LIMIT`] and [`DENSE_MAX_MULTIPLIER`] bound the growth of the unpivoted
//!   L D Lᵀ factorisations (the compliance form's 3Nm system and the dense full-β system).
//!   Rounding errors grow at most by these factors, so with double precision the factors keep
//!   at least twelve digits; beyond them the pivoted LU solves the batch or frequency. The dense
//!   bound is larger because its multipliers are checked entry by entry, the compliance bound
//!   against the whole row sum `Σ_k |L_ik|² |d_k|` relative to `|A_ii|`.
//! - [`CONDITION_LIMIT`] is the singularity test of every route (`condition`): a system whose
//!   condition number, rows and columns equilibrated, exceeds it is singular at that frequency.
//!   κ·ε bounds the solution's relative error, so the limit leaves about three digits. The
//!   pivot tests below remain as early exits (a zero pivot cannot be divided by); the decision
//!   is the condition number's.
//! - [`COMPLEX_MODES_DEFECT`] and [`COMPLEX_MODES_RECONSTRUCTION`] decide whether a full β
//!   is solved through the chassis's complex modes (`complex_modes`): a near-defective pole, or
//!   an expansion that does not reproduce a dense solve of the chassis receptance, keeps the
//!   dense route. Poles near jω are the same test as the modes: [`NEAR_RESONANCE`] on
//!   `a_r (jω − λ_r)`; such a pole stays an unknown of the interface system.
//! - [`RIGID_MOUNT_RATIO`] is not a test of the solve: when a system is singular, the Python
//!   layer names a mount whose stiffness exceeds the chassis's by this ratio as the cause.
//! - [`RELATIVE_PIVOT_TOLERANCE`] is the pivoted LUs' test of a pivot against the largest entry
//!   of its row (scaled partial pivoting): below it the small system (6 × 6 or 6 + 3Nm) is
//!   treated as singular at that frequency: such a pivot leaves about three correct digits,
//!   and below it none worth reporting. Physical mount sets stay far above it. The grounded
//!   powertrain impedance Z^p (`coupling::powertrain_impedance`, the dense and series routes)
//!   applies the same bound to the pivots of its 6 × 6 LU against the largest entry of
//!   K^p − ω² M^p.
//! - [`NEGLIGIBLE_PIVOT`] is the dense (n × n or 6 + n) factorisations' test of a pivot against
//!   the largest entry of the whole matrix: a coarser, unscaled test (mixed units), so it is
//!   set at a few ulps and the callers also check their results for finiteness.
//! - [`TINY_LIMIT2`] is added to the squared near-resonance limit in the vector pre-test, so that
//!   subnormal rounding can never hide a mode the exact test would flag. It is far above the
//!   subnormals and far below any physical limit.
//! - [`GIVENS_SAFE_RANGE`] keeps the batched QR iteration of ρ(D) on its one-square-root form of
//!   the Givens rotation only where `|x|²·|r|²` cannot under- or overflow.
//! - [`UNRESTRAINED_RATIO`], [`FIXED_POINT_TOLERANCE`], [`FIXED_POINT_MAX_ITERATIONS`] and
//!   [`FREE_POLE_RATIO`] are the
//!   mount-system analysis's (the Python layer's `ptcoupling.mounting`, which reads them from
//!   here): when a grounded mount system leaves a rigid-body motion free, and when a mode's
//!   frequency with a table-valued stiffness has converged.
//! - [`QR_DEFLATION`], [`QR_SWEEPS_PER_ORDER`] and [`QR_EXCEPTIONAL_SHIFT`] are the QR
//!   iteration's own (LAPACK's zlahqr): a subdiagonal entry below an ulp of its neighbours is
//!   zero, an iteration that has not converged after that many sweeps per order has failed,
//!   and a stalled one gets an exceptional shift. The scalar eigenvalues (`linalg`) and the
//!   batched ones of ρ (`solve::radius`) share them.
//! - [`SERIES_DIVERGED`]: a Neumann partial sum whose increment grew this far past the first
//!   term has diverged (and would soon overflow); the series stops and says so.
//! - [`NEUMANN_TOLERANCE`] and [`NEUMANN_MAX_TERMS`] are the default stopping rule of the
//!   Neumann series (the Python layer passes them, and a caller may give others): the
//!   increment relative to the partial sum, near the precision the exact solution reaches.

/// τ of the near-resonance test: a modal impedance with `|Δ_k|₁ ≤ τ·‖k‖·Σ_a φ_ak²` (or Δ = 0) is
/// kept out of the low-rank elimination.
pub const NEAR_RESONANCE: f64 = 1e-3;

/// The largest growth of the compliance form's unpivoted L D Lᵀ factors of A = K⁻¹ + H,
/// `Σ_k |L_ik|² |d_k| ≤ limit·|A_ii|`: beyond it the general (pivoted) form solves the batch.
pub const COMPLIANCE_GROWTH_LIMIT: f64 = 1e3;

/// The largest multiplier |l_ij| (in |re| + |im|) the dense unpivoted L D Lᵀ accepts: beyond it
/// faer's pivoted LU solves the frequency.
pub const DENSE_MAX_MULTIPLIER: f64 = 1e4;

/// The largest condition number (rows and columns equilibrated) of a system still solved.
pub const CONDITION_LIMIT: f64 = 1e13;

/// The largest equilibrated condition number of the chassis block `Λ − ω² I + jωβ` at which a
/// batch of designs with a full β is solved through the chassis receptance `Φ_a Z_c⁻¹ Φ_aᵀ`
/// (formed once per frequency for every design); beyond it, near an undamped or lightly damped
/// chassis mode, each design takes the dense route, whose error does not grow with this number.
pub const CHASSIS_RECEPTANCE_CONDITION: f64 = 1e6;

/// The smallest normalisation `ν_r = |a_r| / (2 |λ_r| ‖u_r‖²)` of a complex mode (1 for an
/// undamped mode, 0 for a defective double pole) at which the complex-mode route is used: the
/// two terms of a nearly defective pair cancel, and the expansion's error grows as ε/ν², so
/// this keeps about ten digits. Only pairs within about 1e-6 of critical damping, or undamped
/// rigid-body modes, fall below it; the model then keeps the dense route.
pub const COMPLEX_MODES_DEFECT: f64 = 1e-3;

/// The largest relative difference, at the check's test frequencies, between the complex-mode
/// expansion of `Z₀⁻¹ Φ_aᵀ` and a dense solve at which the complex-mode route is used (a
/// well-conditioned eigen-solution leaves round-off, orders of magnitude below it).
pub const COMPLEX_MODES_RECONSTRUCTION: f64 = 1e-9;

/// A mount whose dynamic stiffness exceeds the chassis's static stiffness at its node by more
/// than this is named when a system is singular (the Python layer's explanation): the coupled
/// system's condition number grows with that ratio, so past it such a mount is the likely cause.
pub const RIGID_MOUNT_RATIO: f64 = 1e9;

/// A pivot this small relative to its row's largest original entry marks a small system
/// (6 × 6 or the 6 + 3Nm interface system) singular at that frequency.
pub const RELATIVE_PIVOT_TOLERANCE: f64 = 1e-13;

/// A pivot this small relative to the largest entry of the whole matrix marks a dense system
/// singular (unscaled test; the callers also check their results for finiteness).
pub const NEGLIGIBLE_PIVOT: f64 = 1e-15;

/// Added to the squared limit of the vector near-resonance pre-test.
pub const TINY_LIMIT2: f64 = 1e-250;

/// `|x|²` above this and `|x|² + |y|²` below its inverse: the Givens rotation's short form is safe.
pub const GIVENS_SAFE_RANGE: f64 = 1e-140;

/// A subdiagonal entry this small relative to its two diagonal neighbours deflates the QR
/// iteration (one ulp).
pub const QR_DEFLATION: f64 = f64::EPSILON;

/// Sweeps per order (times at least 10) after which the QR iteration has failed to converge.
pub const QR_SWEEPS_PER_ORDER: usize = 30;

/// The exceptional shift of a stalled QR iteration, in units of the last subdiagonal entry.
pub const QR_EXCEPTIONAL_SHIFT: f64 = 0.75;

/// A Neumann increment this many times the first term's size means the series diverged.
pub const SERIES_DIVERGED: f64 = 1e100;

/// Default stopping rule of the Neumann series: the increment below this, relative to the sum.
pub const NEUMANN_TOLERANCE: f64 = 1e-12;

/// Default bound on the number of terms of the Neumann series.
pub const NEUMANN_MAX_TERMS: usize = 200;

/// The mount-system analysis (Python layer): a grounded mount system whose smallest eigenvalue
/// ω² is below this fraction of its largest leaves a rigid-body motion unrestrained (a frequency
/// ratio of 1e-6); also the test of a singular translational stiffness `Σ k_i`.
pub const UNRESTRAINED_RATIO: f64 = 1e-12;

/// The mount-system analysis: a mode's frequency with a table-valued stiffness is converged when
/// the fixed-point iteration `f = f_r(K(f))` changes it by less than this, relatively.
pub const FIXED_POINT_TOLERANCE: f64 = 1e-10;

/// The mount-system analysis: the most iterations of that fixed point.
pub const FIXED_POINT_MAX_ITERATIONS: usize = 200;

/// The mount-system analysis: a coupled pole (or undamped frequency) this small against the
/// largest is the 0 of a free rigid-body motion, split by round-off (about the square root of
/// the precision, as a double eigenvalue is).
pub const FREE_POLE_RATIO: f64 = 1e-8;

/// Two eigenvalues of the coupling product AB whose moduli differ by at most this fraction of
/// the larger share the spectral radius: ρ(D) is a maximum of two moduli there, not
/// differentiable (`radius_sensitivity`).
pub const REPEATED_EIGENVALUE: f64 = 1e-9;

/// Largest residual `max|X v − λ v|` (X scaled to a unit largest entry, v of unit norm) of an
/// eigenvector from inverse iteration: a simple eigenvalue leaves round-off only, so more is a
/// failed iteration, an error rather than a wrong derivative (`radius_sensitivity`).
pub const EIGENVECTOR_RESIDUAL: f64 = 1e-10;
