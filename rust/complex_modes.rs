//! The chassis in its complex (state-space) modes, computed once per model: the route that
//! gives a full modal damping β the low-rank elimination of a diagonal one.
//!
//! With `A = [[0, I], [−Λ, −β]]` (2n × 2n, real), `A ψ_r = λ_r ψ_r` and `ψ_r = (u_r, λ_r u_r)`,
//! the chassis's own receptance is a sum of 2n rank-one terms:
//!
//! `(Λ + sβ + s² I)⁻¹ = Σ_r u_r u_rᵀ / (a_r (s − λ_r))`, `a_r = u_rᵀ (2 λ_r I + β) u_r`,
//!
//! with unconjugated transposes and `s = jω`. Every quantity of the coupled solution only needs
//! this receptance on a few rows (mounts, outputs, loaded DOFs) and the modal coordinates
//! `q = Σ_r u_r η_r`, so a frequency costs O(n·(3Nm)²) instead of a (6 + n)³ factorisation.
//!
//! The poles of a real A come in conjugate pairs (λ, λ̄) with conjugate vectors, plus real poles
//! (overdamped motions). One pole of each pair is kept; its partner's terms are the conjugates.
//! A pair's two rank-one terms are then written with real weights, `Re(w wᵀ)` and `Im(w wᵀ)`,
//! and complex coefficients `d₊ + d₋` and `j(d₊ − d₋)`: the sums over the poles become the
//! real-by-complex AXPYs of the diagonal route, two "pseudo-modes" per kept pole (2n when every
//! pole is in a pair; a real pole's second one is zero) instead of n modes.
//!
//! The route is refused (and the model keeps the dense route) when the eigen-solution fails,
//! when a mode at 0 Hz has no damping (a defective double pole), when a pole is
//! near-defective (a critically damped pair, where `a_r → 0` and the expansion loses its
//! digits), or when the reconstruction of `Z₀⁻¹ Φ_aᵀ` at a few test frequencies disagrees with
//! a dense solve.

use faer::linalg::matmul::matmul;
use faer::linalg::solvers::{Eigen, Solve};
use faer::{Accum, Mat, MatRef, Par};

use crate::C64;
use crate::linalg::{axpy_complex, lu_with_condition};
use crate::simd::dispatch;
use crate::tolerances::{COMPLEX_MODES_DEFECT, COMPLEX_MODES_RECONSTRUCTION};

const ZERO: C64 = C64 { re: 0.0, im: 0.0 };

/// Test frequencies of the reconstruction check.
const TEST_FREQUENCIES: usize = 3;

/// The complex modes of a chassis basis (poles, normalisation, the attachment rows of the
/// displacement parts, and the real columns the modal coordinates are recovered from).
#[derive(Debug, Clone)]
pub struct ComplexModes {
    n: usize,
    m: usize,
    /// `pairs` poles with Im λ > 0 (each standing for its conjugate too), then the real poles.
    pub(crate) poles: Vec<C64>,
    pub(crate) pairs: usize,
    /// `w_r = Φ_a u_r`, pole-major (m per pole).
    pub(crate) attach: Vec<C64>,
    /// `Σ_a |w_ar|²` per pole: the near-resonance test's weight (the diagonal route's Σ φ²).
    pub(crate) attach_weight: Vec<f64>,
    /// Real weights of the packed pairs (a ≤ b) of the interface receptance, per pseudo-mode
    /// (2P rows for P kept poles, `stride` padded to whole register blocks).
    pub(crate) pair_weights: Vec<f64>,
    pub(crate) pair_stride: usize,
    /// The real columns `Re u_r`, `Im u_r` of each pole p (columns 2p, 2p + 1; the second is
    /// zero for a real pole), n × 2P.
    pub(crate) shapes: Mat<f64>,
    /// The same poles as arrays of reals for the per-frequency loops (vectorised over the
    /// poles): λ, 1/a and a, 1 for a pair and 0 for a real pole (whose partner term is absent),
    /// and `Re w`, `Im w` attachment-major (m × P).
    pub(crate) lambda_re: Vec<f64>,
    pub(crate) lambda_im: Vec<f64>,
    pub(crate) inv_norm_re: Vec<f64>,
    pub(crate) inv_norm_im: Vec<f64>,
    pub(crate) norm_re: Vec<f64>,
    pub(crate) norm_im: Vec<f64>,
    pub(crate) pair_mask: Vec<f64>,
    pub(crate) attach_x: Vec<f64>,
    pub(crate) attach_y: Vec<f64>,
    /// `ν_r = |a_r| / (2 |λ_r| ‖u_r‖²)`, smallest over the poles: 1 for an undamped mode, → 0
    /// as a pair nears critical damping (a defective double pole).
    pub smallest_normalisation: f64,
    /// Largest relative difference of `Z₀⁻¹ Φ_aᵀ` from a dense solve at the test frequencies.
    pub reconstruction_error: f64,
}

impl ComplexModes {
    /// The complex modes of `Λ = diag(ω_k²)` and β (n × n), with the attachment rows Φ_a
    /// (m × n); `Err` says why the route is refused.
    pub fn new(
        omega_modes: &[f64],
        beta: MatRef<'_, f64>,
        phi_attach: MatRef<'_, f64>,
    ) -> Result<Self, String> {
        let n = omega_modes.len();
        let m = phi_attach.nrows();
        if n == 0 {
            return Err("the basis has no modes".into());
        }
        // A mode at 0 Hz without damping is a double pole at 0 with one eigenvector (a Jordan
        // block): the expansion does not exist. The eigen-solver may split it into ±δ, which
        // the normalisation test would pass, so it is refused here by its definition.
        if let Some(k) =
            (0..n).find(|&k| omega_modes[k] == 0.0 && (0..n).all(|j| beta[(k, j)] == 0.0))
        {
            return Err(format!(
                "mode {k} is an undamped rigid-body mode (a defective double pole at 0)"
            ));
        }
        // The state-space matrix, its eigenvectors and the displacement parts: about
        // (2n)² reals and complex numbers, and n × 2n complex numbers twice.
        crate::memory::check_output_size(&[&[2 * n, 2 * n, 2], &[n, 2 * n, 2]])
            .map_err(|e| format!("the eigen-solution of the state-space matrix: {e}"))?;
        // The state (S u, u̇) with S = diag(ω_k) (1 for a mode at 0 Hz) balances A:
        // [[0, S], [−Λ S⁻¹, −β]] has entries of one scale, where [[0, I], [−Λ, −β]] mixes 1
        // and ω², and its eigenvectors lose digits to that.
        let scale: Vec<f64> = omega_modes
            .iter()
            .map(|&w| if w > 0.0 { w } else { 1.0 })
            .collect();
        let a = Mat::<f64>::from_fn(2 * n, 2 * n, |r, c| {
            if r < n {
                if c == n + r { scale[r] } else { 0.0 }
            } else {
                let k = r - n;
                if c == k {
                    -omega_modes[k] * omega_modes[k] / scale[k]
                } else if c >= n {
                    -beta[(k, c - n)]
                } else {
                    0.0
                }
            }
        });
        let evd = Eigen::new_from_real(a.as_ref())
            .map_err(|_| "the eigen-solution of the state-space matrix did not converge")?;
        let (s, v) = (evd.S(), evd.U());
        let mut upper = Vec::new();
        let mut real = Vec::new();
        let mut lower = 0;
        for r in 0..2 * n {
            let lambda = s[r];
            if !(lambda.re.is_finite() && lambda.im.is_finite()) {
                return Err("the eigen-solution gave a non-finite pole".into());
            }
            if lambda.im > 0.0 {
                upper.push(r);
            } else if lambda.im < 0.0 {
                lower += 1;
            } else {
                real.push(r);
            }
        }
        if upper.len() != lower {
            return Err("the poles do not come in conjugate pairs".into());
        }
        let pairs = upper.len();
        let order: Vec<usize> = upper.into_iter().chain(real).collect();
        let count = order.len();
        let mut poles = Vec::with_capacity(count);
        let mut inv_norm = Vec::with_capacity(count);
        let mut norms = Vec::with_capacity(count);
        let mut u = Mat::<C64>::zeros(n, count);
        for (p, &r) in order.iter().enumerate() {
            // The displacement part, scaled to a unit norm (ψ's scale is arbitrary).
            for i in 0..n {
                u[(i, p)] = v[(i, r)] / scale[i];
            }
            let norm = (0..n).map(|i| u[(i, p)].norm_sqr()).sum::<f64>().sqrt();
            if !(norm > 0.0) || !norm.is_finite() {
                return Err(format!(
                    "a defective pole at {:.6e} {:+.6e}j rad/s (its eigenvector has no \
                     displacement part: a critically damped pair)",
                    s[r].re, s[r].im
                ));
            }
            for i in 0..n {
                u[(i, p)] /= norm;
            }
        }
        // a = uᵀ (2λ I + β) u = 2λ uᵀu + uᵀ(βu), βu by two real products (β is real).
        let (u_re, u_im) = (
            Mat::<f64>::from_fn(n, count, |i, p| u[(i, p)].re),
            Mat::<f64>::from_fn(n, count, |i, p| u[(i, p)].im),
        );
        let (mut bu_re, mut bu_im) = (Mat::<f64>::zeros(n, count), Mat::<f64>::zeros(n, count));
        for (dst, src) in [(&mut bu_re, &u_re), (&mut bu_im, &u_im)] {
            matmul(
                dst.as_mut(),
                Accum::Replace,
                beta,
                src.as_ref(),
                1.0,
                Par::Seq,
            );
        }
        let mut smallest = f64::INFINITY;
        for (p, &r) in order.iter().enumerate() {
            let lambda = s[r];
            let mut a_r = ZERO;
            for i in 0..n {
                let bu = C64::new(bu_re[(i, p)], bu_im[(i, p)]) + u[(i, p)] * (2.0 * lambda);
                a_r += u[(i, p)] * bu;
            }
            let nu = a_r.norm() / (2.0 * lambda.norm());
            smallest = smallest.min(if nu.is_nan() { 0.0 } else { nu });
            if !(nu >= COMPLEX_MODES_DEFECT) {
                return Err(format!(
                    "a near-defective pole at {:.6e} {:+.6e}j rad/s (a critically damped pair, or \
                     an undamped rigid-body mode): normalisation {nu:.1e} below {COMPLEX_MODES_DEFECT:.0e}",
                    lambda.re, lambda.im
                ));
            }
            poles.push(lambda);
            inv_norm.push(a_r.inv());
            norms.push(a_r);
        }
        // w_r = Φ_a u_r.
        let mut attach = vec![ZERO; count * m];
        for p in 0..count {
            for a in 0..m {
                attach[p * m + a] = (0..n).map(|k| u[(k, p)] * phi_attach[(a, k)]).sum();
            }
        }
        let attach_weight = (0..count)
            .map(|p| {
                attach[p * m..(p + 1) * m]
                    .iter()
                    .map(|w| w.norm_sqr())
                    .sum()
            })
            .collect();
        let pair_count = m * (m + 1) / 2;
        let pair_stride = pair_count.div_ceil(8) * 8;
        let rows = 2 * count;
        let mut pair_weights = vec![0.0; rows * pair_stride];
        let mut shapes = Mat::<f64>::zeros(n, rows);
        for p in 0..count {
            let w = &attach[p * m..(p + 1) * m];
            let (first, second) = pseudo_rows(p, pairs);
            let mut q = 0;
            for a in 0..m {
                for b in a..m {
                    let ww = w[a] * w[b];
                    pair_weights[first * pair_stride + q] = ww.re;
                    if let Some(second) = second {
                        pair_weights[second * pair_stride + q] = ww.im;
                    }
                    q += 1;
                }
            }
            for i in 0..n {
                shapes[(i, first)] = u[(i, p)].re;
                if let Some(second) = second {
                    shapes[(i, second)] = u[(i, p)].im;
                }
            }
        }
        let attach_x = (0..m * count)
            .map(|i| attach[(i % count) * m + i / count].re)
            .collect();
        let attach_y = (0..m * count)
            .map(|i| attach[(i % count) * m + i / count].im)
            .collect();
        let part = |v: &[C64], f: fn(&C64) -> f64| v.iter().map(f).collect::<Vec<f64>>();
        let mut modes = Self {
            n,
            m,
            lambda_re: part(&poles, |z| z.re),
            lambda_im: part(&poles, |z| z.im),
            inv_norm_re: part(&inv_norm, |z| z.re),
            inv_norm_im: part(&inv_norm, |z| z.im),
            norm_re: part(&norms, |z| z.re),
            norm_im: part(&norms, |z| z.im),
            pair_mask: (0..count)
                .map(|p| if p < pairs { 1.0 } else { 0.0 })
                .collect(),
            attach_x,
            attach_y,
            poles,
            pairs,
            attach,
            attach_weight,
            pair_weights,
            pair_stride,
            shapes,
            smallest_normalisation: smallest,
            reconstruction_error: 0.0,
        };
        modes.reconstruction_error = modes.reconstruction(omega_modes, beta, phi_attach, &u)?;
        if !(modes.reconstruction_error <= COMPLEX_MODES_RECONSTRUCTION) {
            return Err(format!(
                "the complex modes reproduce the chassis receptance to {:.1e} only (limit {:.0e})",
                modes.reconstruction_error, COMPLEX_MODES_RECONSTRUCTION
            ));
        }
        Ok(modes)
    }

    pub fn n_modes(&self) -> usize {
        self.n
    }

    /// The number of kept poles (each pair counted once).
    pub fn n_poles(&self) -> usize {
        self.poles.len()
    }

    /// `2P`, the real columns of the recovery of q (2n unless some poles are real).
    pub fn n_pseudo(&self) -> usize {
        self.shapes.ncols()
    }

    /// `(u_pᵀ x, ū_pᵀ x)` for a complex n-vector x, from pole p's real columns Re u, Im u.
    #[inline(always)]
    pub(crate) fn project(&self, p: usize, x: &[C64]) -> (C64, C64) {
        let dot = |c: usize| -> C64 {
            let column = self
                .shapes
                .col(c)
                .try_as_col_major()
                .expect("faer matrices are column-major");
            column.as_slice().iter().zip(x).map(|(a, b)| b * a).sum()
        };
        let (re, im) = (dot(2 * p), dot(2 * p + 1));
        let j_im = C64::new(-im.im, im.re);
        (re + j_im, re - j_im)
    }

    /// The largest relative difference of `Z₀⁻¹ Φ_aᵀ = Σ_r u_r d_r w_rᵀ` from a dense solve, at
    /// test frequencies between the natural frequencies (away from every pole).
    fn reconstruction(
        &self,
        omega_modes: &[f64],
        beta: MatRef<'_, f64>,
        phi_attach: MatRef<'_, f64>,
        u: &Mat<C64>,
    ) -> Result<f64, String> {
        let (n, m) = (self.n, self.m);
        // Test frequencies midway (geometrically) between distinct natural frequencies, away
        // from every resonance (repeated frequencies give no midpoint), with half the lowest
        // and twice the highest: a few of them, spread over the band; at least one must be
        // solvable densely.
        let mut distinct: Vec<f64> = omega_modes.iter().copied().filter(|&w| w > 0.0).collect();
        distinct.sort_by(f64::total_cmp);
        distinct.dedup_by(|a, b| (*a - *b).abs() <= 1e-6 * b.abs());
        let mut candidates: Vec<f64> = distinct.windows(2).map(|w| (w[0] * w[1]).sqrt()).collect();
        let (lowest, highest) = (
            distinct.first().copied().unwrap_or(1.0),
            distinct.last().copied().unwrap_or(1.0),
        );
        candidates.insert(0, 0.5 * lowest);
        candidates.push(2.0 * highest);
        let picks: Vec<f64> = (0..TEST_FREQUENCIES)
            .map(|t| candidates[(t + 1) * candidates.len() / (TEST_FREQUENCIES + 1)])
            .chain(candidates.iter().copied())
            .collect();
        let mut worst: f64 = 0.0;
        let mut tested = 0;
        for omega in picks {
            if tested == TEST_FREQUENCIES {
                break;
            }
            let z = Mat::<C64>::from_fn(n, n, |r, c| {
                let mut v = C64::new(0.0, omega * beta[(r, c)]);
                if r == c {
                    v.re += omega_modes[r] * omega_modes[r] - omega * omega;
                }
                v
            });
            let Ok((lu, _)) = lu_with_condition(z.as_ref()) else {
                continue;
            };
            tested += 1;
            let mut dense = Mat::<C64>::from_fn(n, m.max(1), |r, c| {
                C64::new(if c < m { phi_attach[(c, r)] } else { 0.0 }, 0.0)
            });
            lu.solve_in_place(dense.as_mut());
            // The coefficients d₊, d₋ of the routes themselves (receptance_at), so that the
            // check tests what the sweeps use.
            let mut rec = Receptance::default();
            receptance_at(self, &Rows::default(), &[], omega, &[], &mut rec);
            let mut scale: f64 = 0.0;
            let mut diff: f64 = 0.0;
            for k in 0..n {
                for a in 0..m {
                    let mut s = ZERO;
                    for p in 0..self.n_poles() {
                        let term = u[(k, p)] * self.attach[p * m + a];
                        s += term * rec.plus[p] + term.conj() * rec.minus[p];
                    }
                    scale = scale.max(dense[(k, a)].norm());
                    diff = diff.max((s - dense[(k, a)]).norm());
                }
            }
            if scale > 0.0 {
                worst = worst.max(diff / scale);
            }
            if !worst.is_finite() {
                return Err("the reconstruction of the chassis receptance is not finite".into());
            }
        }
        if tested == 0 {
            return Err(
                "the chassis receptance could not be solved densely at any test frequency".into(),
            );
        }
        Ok(worst)
    }
}

/// The output and loaded rows of the complex modes for one call: `Φ_o u_r` and `Φ_l u_r`,
/// pole-major.
#[derive(Default)]
pub struct Rows {
    pub(crate) output: Vec<C64>,
    pub(crate) load: Vec<C64>,
    /// `Re`, `Im` of the output rows, output-major (k × P).
    pub(crate) output_re: Vec<f64>,
    pub(crate) output_im: Vec<f64>,
}

impl Rows {
    /// The rows of `phi_output` and `phi_load` (k × n, L × n).
    pub fn new(phi_output: &Mat<f64>, phi_load: &Mat<f64>, modes: &ComplexModes) -> Self {
        let project = |phi: &Mat<f64>| {
            let rows = phi.nrows();
            let mut out = vec![ZERO; modes.n_poles() * rows];
            for p in 0..modes.n_poles() {
                let (first, second) = pseudo_rows(p, modes.pairs);
                for o in 0..rows {
                    let (mut re, mut im) = (0.0, 0.0);
                    for k in 0..modes.n_modes() {
                        re += phi[(o, k)] * modes.shapes[(k, first)];
                        if let Some(second) = second {
                            im += phi[(o, k)] * modes.shapes[(k, second)];
                        }
                    }
                    out[p * rows + o] = C64::new(re, im);
                }
            }
            out
        };
        let output = project(phi_output);
        let (k, poles) = (phi_output.nrows(), modes.n_poles());
        Self {
            output_re: (0..k * poles)
                .map(|i| output[(i % poles) * k + i / poles].re)
                .collect(),
            output_im: (0..k * poles)
                .map(|i| output[(i % poles) * k + i / poles].im)
                .collect(),
            output,
            load: project(phi_load),
        }
    }
}

/// The chassis receptances at one frequency: `d₊`, `d₋` per pole, H (m × m, row-major) and the
/// chassis load's displacements at the mounts with its pole terms `u_rᵀ g` (`c₊`, `c₋`).
#[derive(Default)]
pub(crate) struct Receptance {
    pub(crate) plus: Vec<C64>,
    pub(crate) minus: Vec<C64>,
    /// `d₊`, `d₋` as arrays of reals (`d₋ = 0` for a real pole).
    pub(crate) plus_re: Vec<f64>,
    pub(crate) plus_im: Vec<f64>,
    pub(crate) minus_re: Vec<f64>,
    pub(crate) minus_im: Vec<f64>,
    pub(crate) h: Vec<C64>,
    pub(crate) u0: Vec<C64>,
    pub(crate) load_plus: Vec<C64>,
    pub(crate) load_minus: Vec<C64>,
    acc_re: Vec<f64>,
    acc_im: Vec<f64>,
}

dispatch!(
    /// Fills `rec` at ω for the chassis load `amplitudes` (L values, or empty), leaving out the
    /// `d₊` terms of the poles in `near` (kept as unknowns by the caller).
    pub(crate) fn receptance_at(modes: &ComplexModes, rows: &Rows, amplitudes: &[C64], omega: f64, near: &[usize], rec: &mut Receptance) -> () => receptance_body
);

#[inline(always)]
fn receptance_body(
    modes: &ComplexModes,
    rows: &Rows,
    amplitudes: &[C64],
    omega: f64,
    near: &[usize],
    rec: &mut Receptance,
) {
    let (poles, m) = (modes.n_poles(), modes.attach.len() / modes.n_poles().max(1));
    let stride = modes.pair_stride;
    for v in [
        &mut rec.plus_re,
        &mut rec.plus_im,
        &mut rec.minus_re,
        &mut rec.minus_im,
    ] {
        v.resize(poles, 0.0);
    }
    rec.acc_re.clear();
    rec.acc_re.resize(stride, 0.0);
    rec.acc_im.clear();
    rec.acc_im.resize(stride, 0.0);
    // d₊ = (1/a) / (jω − λ), d₋ = conj(1/a) / (jω − λ̄), over the poles at once.
    {
        let (lr, li) = (&modes.lambda_re[..poles], &modes.lambda_im[..poles]);
        let (ar, ai) = (&modes.inv_norm_re[..poles], &modes.inv_norm_im[..poles]);
        let mask = &modes.pair_mask[..poles];
        let (pr, pi) = (&mut rec.plus_re[..poles], &mut rec.plus_im[..poles]);
        let (mr, mi) = (&mut rec.minus_re[..poles], &mut rec.minus_im[..poles]);
        for p in 0..poles {
            let cr = -lr[p];
            let ci = omega - li[p];
            let inv = 1.0 / (cr * cr + ci * ci);
            let (qr, qi) = (cr * inv, -ci * inv);
            pr[p] = ar[p] * qr - ai[p] * qi;
            pi[p] = ar[p] * qi + ai[p] * qr;
            let ci2 = omega + li[p];
            // 0 for a real pole, also one at λ = 0 hit at ω = 0 (the max keeps 0/0 away).
            let inv2 = mask[p] / (cr * cr + ci2 * ci2).max(f64::MIN_POSITIVE);
            let (q2r, q2i) = (cr * inv2, -ci2 * inv2);
            mr[p] = ar[p] * q2r + ai[p] * q2i;
            mi[p] = ar[p] * q2i - ai[p] * q2r;
        }
    }
    for &p in near {
        rec.plus_re[p] = 0.0;
        rec.plus_im[p] = 0.0;
    }
    rec.plus.clear();
    rec.minus.clear();
    for p in 0..poles {
        let plus = C64::new(rec.plus_re[p], rec.plus_im[p]);
        let minus = C64::new(rec.minus_re[p], rec.minus_im[p]);
        rec.plus.push(plus);
        rec.minus.push(minus);
        let (c1, c2) = pseudo_coefficients(plus, minus, true);
        let w = &modes.pair_weights[2 * p * stride..(2 * p + 1) * stride];
        axpy_complex(w, c1.re, c1.im, &mut rec.acc_re, &mut rec.acc_im);
        let w = &modes.pair_weights[(2 * p + 1) * stride..(2 * p + 2) * stride];
        axpy_complex(w, c2.re, c2.im, &mut rec.acc_re, &mut rec.acc_im);
    }
    rec.h.resize(m * m, ZERO);
    let mut q = 0;
    for a in 0..m {
        for b in a..m {
            let v = C64::new(rec.acc_re[q], rec.acc_im[q]);
            rec.h[a * m + b] = v;
            rec.h[b * m + a] = v;
            q += 1;
        }
    }
    rec.u0.clear();
    rec.u0.resize(m, ZERO);
    rec.load_plus.clear();
    rec.load_minus.clear();
    let l = amplitudes.len();
    if l == 0 {
        return;
    }
    for p in 0..poles {
        let wl = &rows.load[p * l..(p + 1) * l];
        let (mut cp, mut cm) = (ZERO, ZERO);
        for (w, &f) in wl.iter().zip(amplitudes) {
            cp += w * f;
            cm += w.conj() * f;
        }
        rec.load_plus.push(cp);
        rec.load_minus.push(cm);
        let (ep, em) = (rec.plus[p] * cp, rec.minus[p] * cm);
        let w = &modes.attach[p * m..(p + 1) * m];
        for (u, wa) in rec.u0.iter_mut().zip(w) {
            *u += wa * ep;
            if p < modes.pairs {
                *u += wa.conj() * em;
            }
        }
    }
}

/// `x ← Z₀⁻¹ x = Σ_r u_r d_r (u_rᵀ x)` for an n-vector x, with `d₊`, `d₋` of one frequency;
/// `coefficients` is 2n-long scratch.
pub(crate) fn apply_receptance(
    modes: &ComplexModes,
    plus: &[C64],
    minus: &[C64],
    x: &mut [C64],
    coefficients: &mut [C64],
) {
    let n = modes.n_modes();
    for p in 0..modes.n_poles() {
        let (ux, ubar_x) = modes.project(p, x);
        let (c1, c2) = pseudo_coefficients(plus[p] * ux, minus[p] * ubar_x, true);
        coefficients[2 * p] = c1;
        coefficients[2 * p + 1] = c2;
    }
    combine(modes, coefficients, &mut x[..n]);
}

/// `x ← Z₀⁻¹ Φ_aᵀ r = Σ_r u_r d_r (w_rᵀ r)` for an interface vector r (3·Nm).
pub(crate) fn apply_receptance_to_interface(
    modes: &ComplexModes,
    plus: &[C64],
    minus: &[C64],
    r: &[C64],
    x: &mut [C64],
    coefficients: &mut [C64],
) {
    let m = r.len();
    for p in 0..modes.n_poles() {
        let w = &modes.attach[p * m..(p + 1) * m];
        let (mut wr, mut wbar_r) = (ZERO, ZERO);
        for (wa, ra) in w.iter().zip(r) {
            wr += wa * ra;
            wbar_r += wa.conj() * ra;
        }
        let (first, second) = pseudo_rows(p, modes.pairs);
        let (c1, c2) = pseudo_coefficients(plus[p] * wr, minus[p] * wbar_r, second.is_some());
        coefficients[first] = c1;
        if let Some(second) = second {
            coefficients[second] = c2;
        }
    }
    combine(modes, coefficients, x);
}

/// `x = Σ_t G[:, t] c_t` (G the modes' real columns, c complex).
fn combine(modes: &ComplexModes, coefficients: &[C64], x: &mut [C64]) {
    x.iter_mut().for_each(|v| *v = ZERO);
    for (t, c) in coefficients.iter().enumerate() {
        let column = modes
            .shapes
            .col(t)
            .try_as_col_major()
            .expect("faer matrices are column-major");
        for (v, g) in x.iter_mut().zip(column.as_slice()) {
            *v += c * g;
        }
    }
}

/// The pseudo-mode rows of pole p: its `(Re, Im)` rows (the second holds zeros for a real pole).
#[inline(always)]
pub(crate) fn pseudo_rows(p: usize, _pairs: usize) -> (usize, Option<usize>) {
    (2 * p, Some(2 * p + 1))
}

/// A pole's value `v₊` and its partner's `v₋` as the coefficients of its pseudo-modes:
/// `(v₊ + v₋, j (v₊ − v₋))` for a pair, `v₊` for a real pole.
#[inline(always)]
pub(crate) fn pseudo_coefficients(plus: C64, minus: C64, pair: bool) -> (C64, C64) {
    if pair {
        let d = plus - minus;
        (plus + minus, C64::new(-d.im, d.re))
    } else {
        (plus, ZERO)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::test_support::Lcg;

    fn random_beta(rng: &mut Lcg, n: usize, scale: f64) -> Mat<f64> {
        let l = Mat::from_fn(n, n, |_, _| rng.range(0.0, 1.0));
        Mat::from_fn(n, n, |i, j| {
            scale * (0..n).map(|k| l[(i, k)] * l[(j, k)]).sum::<f64>() / n as f64
        })
    }

    #[test]
    fn the_expansion_reproduces_the_chassis_receptance() {
        let mut rng = Lcg(3);
        let n = 12;
        let omega: Vec<f64> = (0..n).map(|k| 20.0 + 30.0 * k as f64).collect();
        let beta = random_beta(&mut rng, n, 8.0);
        let phi = Mat::from_fn(6, n, |_, _| rng.range(-1.0, 1.0));
        let modes = ComplexModes::new(&omega, beta.as_ref(), phi.as_ref()).unwrap();
        assert_eq!(modes.n_pseudo(), 2 * n);
        assert!(
            modes.reconstruction_error < 1e-13,
            "{}",
            modes.reconstruction_error
        );
        assert!(modes.smallest_normalisation > 0.5);
    }

    #[test]
    fn a_critically_damped_mode_is_refused() {
        // One mode at ζ = 1 exactly (β = 2ω), decoupled from the others: a defective double pole.
        let n = 3;
        let omega = vec![10.0, 40.0, 90.0];
        let beta = Mat::from_fn(n, n, |i, j| {
            if i == j {
                if i == 1 { 80.0 } else { 0.5 }
            } else {
                0.0
            }
        });
        let phi = Mat::from_fn(3, n, |a, k| 0.1 * (a + k + 1) as f64);
        let err = ComplexModes::new(&omega, beta.as_ref(), phi.as_ref()).unwrap_err();
        assert!(err.contains("defective"), "{err}");
        // Within 1e-9 of critical: two distinct poles, but too close for the expansion.
        let mut near = beta.clone();
        near[(1, 1)] = 80.0 * (1.0 - 1e-9);
        let err = ComplexModes::new(&omega, near.as_ref(), phi.as_ref()).unwrap_err();
        assert!(err.contains("defective"), "{err}");
    }

    #[test]
    fn overdamped_modes_give_real_poles() {
        let n = 2;
        let omega = vec![10.0, 30.0];
        // Mode 0 at ζ = 2 (two real poles), mode 1 lightly damped.
        let beta = Mat::from_fn(n, n, |i, j| match (i, j) {
            (0, 0) => 40.0,
            (1, 1) => 0.6,
            _ => 0.0,
        });
        let phi = Mat::from_fn(3, n, |a, k| 0.2 * (a + 2 * k + 1) as f64);
        let modes = ComplexModes::new(&omega, beta.as_ref(), phi.as_ref()).unwrap();
        assert_eq!(modes.pairs, 1);
        assert_eq!(modes.n_poles(), 3);
        let mut real: Vec<f64> = modes.poles[1..].iter().map(|p| p.re).collect();
        real.sort_by(f64::total_cmp);
        // λ = −ζω ± ω√(ζ² − 1).
        let root = 10.0 * 3f64.sqrt();
        assert!((real[0] - (-20.0 - root)).abs() < 1e-10);
        assert!((real[1] - (-20.0 + root)).abs() < 1e-10);
        assert!(modes.reconstruction_error < 1e-12);
    }
}
