//! The batched exact solve in the mount-compliance form: the same solution as
//! [`super::batched`]'s interface system, with fewer operations and no pivot search.
//!
//! With f the forces of the mounts on the chassis (3Nm), `f_i = k_i (T_i Q − u_i)` and the
//! chassis interface motion `u = H f + u0` (`H = Φ_a Δ⁻¹ Φ_aᵀ`, `u0 = Φ_a Δ⁻¹ g` from the chassis
//! load) give
//!
//! ```text
//! A f = T Q − u0,   A = K⁻¹ + H   (K = diag(k_i), 3Nm × 3Nm, complex symmetric)
//! (−ω² M^p + Tᵀ A⁻¹ T) Q = F^p + Tᵀ A⁻¹ u0
//! ```
//!
//! (the powertrain feels −Tᵀ f). A is factorised as L D Lᵀ without pivoting, Y = L⁻¹ [T | u0],
//! so that `Tᵀ A⁻¹ T = Y_Tᵀ D⁻¹ Y_T` is a 6 × 6 product, then the 6 × 6 system is solved with
//! partial pivoting and `f = L⁻ᵀ D⁻¹ (Y_T Q − Y_u0)`. For 3 mounts that is a 9 × 9 symmetric
//! factorisation (~120 complex multiply-adds) and a 6 × 6 one, against the 15 × 15 pivoted LU
//! of the general form (~1 100 and a per-lane pivot search).
//!
//! A mode whose Δ_k is too small to invert without cancellation (near resonance) stays an
//! unknown: its q_k borders A (see `factorise`), up to `BORDER_MAX` such modes per lane;
//! with more, those lanes go to the scalar route, which costs several batched frequencies each
//! (an undamped or lightly damped basis has many frequencies next to a resonance).
//!
//! Without pivoting the factorisation must be watched: a lane whose factors grow
//! (`Σ_k |L_ik|² |d_k| > COMPLIANCE_GROWTH_LIMIT · |A_ii|`, which bounds every entry of |L||D||Lᵀ|
//! relative to the diagonal of A; for the bordered rows relative to their pivot) or a mount with
//! a zero local stiffness (no K⁻¹) sends the batch back to the general form, which pivots and
//! hands resonances to the scalar kernel.

use crate::mount::skew;
use crate::problem::{Problem, SweepInput};
use crate::solve::border::{border_modes, Border, BORDER_MAX};
use crate::solve::lane_chassis::{chassis_load, inverse_impedances, pair_sums, resonant_lanes};
use crate::solve::lane_lu::lu_solve;
use crate::solve::lane_mounts::compliances;
#[cfg(target_arch = "x86_64")]
use crate::solve::lanes::lane512;
use crate::solve::lanes::{all_at_most, all_positive_finite, lane_loop, lanes, Cv, LANES, V};
use crate::solve::workspace::LaneWorkspace;

use crate::tolerances::COMPLIANCE_GROWTH_LIMIT;

/// What [`solve_batch`] did with a batch.
pub(crate) enum Outcome {
    /// Solved: the powertrain motion is in the lane workspace's `b`, the mount forces in its
    /// `forces`, the bordered modes' q in [`Workspace::border`], for the write-back. The lanes
    /// marked resonant (a mode near resonance) hold another lane's solution and must be solved
    /// by the scalar route.
    Solved { resonant: [bool; LANES] },
    /// Declined: a mount without stiffness along an axis, or a pivot that would grow. The
    /// general form solves the batch.
    Declined,
    /// A mode near resonance in every lane, or a singular 6 × 6 system: the scalar route's case.
    Scalar,
}

/// Whether the compliance form is tried first (default). `PTCOUPLING_INTERFACE=general` turns
/// it off, to compare the two forms in a benchmark. Read once per process.
pub(crate) fn enabled() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var("PTCOUPLING_INTERFACE").as_deref() != Ok("general"))
}

/// Buffers of the compliance form, reused across the batches of a chunk.
pub(crate) struct Workspace {
    /// The bordered unknowns of the batch being solved.
    pub(crate) border: Border,
    /// K_i⁻¹ per mount (3 × 3, global axes; lower triangle).
    compliance: Vec<[[Cv; 3]; 3]>,
    /// A and then its factors, lower triangle row-major (3Nm × 3Nm): L below the diagonal.
    factors: Vec<Cv>,
    /// |A_ii|₁ before the factorisation, and |d_k|₁.
    diagonal: Vec<V>,
    pivot_size: Vec<V>,
    /// D⁻¹.
    inv_pivots: Vec<Cv>,
    /// Y = L⁻¹ [T | u0], row-major 3Nm × 7, and D⁻¹ Y.
    y: Vec<Cv>,
    scaled: Vec<Cv>,
    /// The 6 × 6 system, D⁻¹ of its factors, and the back-substitution vector.
    system: Vec<Cv>,
    system_inv_pivots: Vec<Cv>,
    v: Vec<Cv>,
    inv_scale: Vec<V>,
}

impl Workspace {
    /// The bordered unknowns of the batch just solved, if any.
    pub(crate) fn border(&self) -> Option<&Border> {
        (self.border.count > 0).then_some(&self.border)
    }
}

/// Columns of Y: the 6 of T, then u0.
const Y_COLUMNS: usize = 7;

impl Workspace {
    pub(crate) fn new(problem: &Problem, cases: usize) -> Self {
        let m = problem.n_interface();
        // Room for the bordered unknowns: A is (3Nm + BORDER_MAX)² at most.
        let size = m + BORDER_MAX;
        Workspace {
            border: Border { q: vec![Cv::ZERO; BORDER_MAX * cases], ..Border::default() },
            compliance: vec![[[Cv::ZERO; 3]; 3]; problem.n_mounts()],
            factors: vec![Cv::ZERO; size * size],
            diagonal: vec![[0.0; LANES]; size.max(6)],
            pivot_size: vec![[0.0; LANES]; size.max(6)],
            inv_pivots: vec![Cv::ZERO; size],
            y: vec![Cv::ZERO; size * Y_COLUMNS],
            scaled: vec![Cv::ZERO; size * Y_COLUMNS],
            system: vec![Cv::ZERO; 36],
            system_inv_pivots: vec![Cv::ZERO; 6],
            // Two load cases at a time (the AVX-512 mount-force kernel interleaves them).
            v: vec![Cv::ZERO; 2 * size],
            inv_scale: vec![[0.0; LANES]; 6],
        }
    }
}

/// Solves the sweep's frequencies `start .. start + count` (count ≤ LANES; the spare lanes
/// repeat the last frequency) into `ws` and `cw` for the write-back, or declines.
#[inline(always)]
pub(crate) fn solve_batch(problem: &Problem, beta: &[f64], input: &SweepInput<'_>, start: usize, count: usize, ws: &mut LaneWorkspace, cw: &mut Workspace) -> Outcome {
    let m = problem.n_interface();
    let cases = input.cases;
    let mut indices: [usize; LANES] = std::array::from_fn(|l| start + l.min(count - 1));
    let mut omega = lanes(|l| input.omega(indices[l]));
    let Some(mut scale) = compliances(problem, input, &indices, &omega, &mut cw.compliance) else {
        return Outcome::Declined;
    };
    let mut resonant = resonant_lanes(problem, beta, &omega, &scale, &mut ws.inv);
    cw.border.count = 0;
    if resonant.iter().any(|&r| r) && border_modes(problem, beta, &omega, &scale, &mut ws.inv, &mut cw.border) {
        // The modes near resonance stay unknowns of the batched system: every lane is solved.
        resonant = [false; LANES];
        #[cfg(test)]
        crate::solve::border::BORDERED.with(|b| b.set(b.get() + 1));
    } else if resonant.iter().any(|&r| r) {
        // More such modes than BORDER_MAX in a lane: lanes near a resonance take the frequency
        // of a lane that is not (the caller solves them again one by one), so that the others
        // still run batched.
        let Some(good) = (0..count).find(|&l| !resonant[l]) else {
            return Outcome::Scalar;
        };
        for l in 0..LANES {
            if resonant[l] || l >= count {
                indices[l] = indices[good];
            }
        }
        omega = lanes(|l| input.omega(indices[l]));
        let Some(again) = compliances(problem, input, &indices, &omega, &mut cw.compliance) else {
            return Outcome::Declined;
        };
        scale = again;
        if !inverse_impedances(problem, beta, &omega, &scale, &mut ws.inv) {
            return Outcome::Scalar;
        }
    }
    let index = |l: usize| indices[l];
    let w2 = lanes(|l| omega[l] * omega[l]);
    pair_sums(problem, &ws.inv, &mut ws.h);
    let with_u0 = problem.n_loads() > 0;
    if with_u0 {
        chassis_load(problem, input, &index, ws);
    }
    // The size of the system in f and the bordered modal coordinates.
    let size = m + cw.border.count;
    if !factorise(problem, &ws.h, cw) {
        return Outcome::Declined;
    }
    forward_substitute(problem, &ws.u0, &ws.g, with_u0, cw);

    // The powertrain system P = −ω² M + Y_Tᵀ D⁻¹ Y_T (symmetric, lower triangle), and the right-hand sides
    // F^p + Y_Tᵀ D⁻¹ Y_u0.
    let b = &mut ws.b;
    // A load given once for all frequencies is the same in every lane: broadcast, no gather.
    let constant_load = input.powertrain_load.len() == 6 * cases;
    for r in 0..6 {
        for c in 0..cases {
            let mut v = Cv::ZERO;
            if constant_load {
                let x = input.powertrain_load[r * cases + c];
                v = Cv { re: [x.re; LANES], im: [x.im; LANES] };
            } else {
                for l in 0..LANES {
                    let x = input.powertrain_load_at(indices[l])[r * cases + c];
                    v.re[l] = x.re;
                    v.im[l] = x.im;
                }
            }
            b[r * cases + c] = v;
        }
    }
    let system = &mut cw.system;
    powertrain_system(&problem.mass_matrix, &w2, &cw.y, &cw.inv_pivots, size, &mut cw.scaled, system);
    if with_u0 {
        schur_load(&cw.y, &cw.inv_pivots, size, b);
    }
    // Symmetric factors without pivoting when they stay small, else the pivoted LU (near the
    // rigid-body resonances of the powertrain on its mounts).
    if ldl_in_place(system, 6, 6, &mut cw.system_inv_pivots, &mut cw.pivot_size, &mut cw.diagonal) {
        if crate::simd::avx512() {
            #[cfg(target_arch = "x86_64")]
            {
                assert!(system.len() >= 36 && cw.system_inv_pivots.len() >= 6 && b.len() >= 6 * cases);
                for c in (0..cases).step_by(2) {
                    // SAFETY: simd_level() only reports features the CPU has; lengths checked above.
                    unsafe {
                        if c + 1 < cases {
                            ldl_solve6_avx512::<2>(system, &cw.system_inv_pivots, b, cases, c);
                        } else {
                            ldl_solve6_avx512::<1>(system, &cw.system_inv_pivots, b, cases, c);
                        }
                    }
                }
            }
        } else {
            ldl_solve(system, 6, &cw.system_inv_pivots, &mut b[..6 * cases], cases);
        }
    } else {
        // The factors overwrote P: formed again (rare; cheaper than a copy of every batch's).
        powertrain_system(&problem.mass_matrix, &w2, &cw.y, &cw.inv_pivots, size, &mut cw.scaled, system);
        for r in 0..6 {
            for c in r + 1..6 {
                system[r * 6 + c] = system[c * 6 + r];
            }
        }
        let solved = if cases == 1 { lu_solve(system, b, 6, 1, &mut cw.inv_scale) } else { lu_solve(system, b, 6, cases, &mut cw.inv_scale) };
        if !solved {
            return Outcome::Scalar;
        }
    }

    // [f; q_S] = L⁻ᵀ D⁻¹ (Y_T Q − Y_u0), per load case: f into ws.forces, q_S into the border.
    let border_q = &mut cw.border.q;
    if crate::simd::avx512() {
        #[cfg(target_arch = "x86_64")]
        {
            assert!(cw.y.len() >= size * Y_COLUMNS && cw.factors.len() >= size * size && cw.inv_pivots.len() >= size && cw.v.len() >= 2 * size);
            assert!(b.len() >= 6 * cases && ws.forces.len() >= m * cases && border_q.len() >= (size - m) * cases);
            for c in (0..cases).step_by(2) {
                // SAFETY: simd_level() only reports features the CPU has; lengths checked above.
                unsafe {
                    if c + 1 < cases {
                        mount_forces_avx512::<2>(&cw.y, &cw.factors, &cw.inv_pivots, size, m, with_u0, b, cases, c, &mut cw.v, &mut ws.forces, border_q);
                    } else {
                        mount_forces_avx512::<1>(&cw.y, &cw.factors, &cw.inv_pivots, size, m, with_u0, b, cases, c, &mut cw.v, &mut ws.forces, border_q);
                    }
                }
            }
        }
    } else {
        for c in 0..cases {
            for k in 0..size {
                let row = &cw.y[k * Y_COLUMNS..(k + 1) * Y_COLUMNS];
                let mut s = if with_u0 { row[6].neg() } else { Cv::ZERO };
                for r in 0..6 {
                    lane_loop();
                    s.fma(row[r], b[r * cases + c]);
                }
                cw.v[k] = s.mul(cw.inv_pivots[k]);
            }
            for k in (0..size).rev() {
                let mut s = cw.v[k];
                for i in k + 1..size {
                    lane_loop();
                    s.fms(cw.factors[i * size + k], cw.v[i]);
                }
                cw.v[k] = s;
                if k < m {
                    ws.forces[k * cases + c] = s;
                } else {
                    border_q[(k - m) * cases + c] = s;
                }
            }
        }
    }
    Outcome::Solved { resonant }
}

/// `system = −ω² M + Y_Tᵀ D⁻¹ Y_T` (lower triangle of the 6 × 6 powertrain system); `scaled`
/// (m × Y_COLUMNS) is scratch for D⁻¹ Y (the AVX-512 kernel forms it in registers instead).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn powertrain_system(mass: &nalgebra::Matrix6<f64>, w2: &V, y: &[Cv], inv_pivots: &[Cv], m: usize, scaled: &mut [Cv], system: &mut [Cv]) {
    assert!(y.len() >= m * Y_COLUMNS && inv_pivots.len() >= m && scaled.len() >= m * Y_COLUMNS && system.len() >= 36);
    for r in 0..6 {
        for c in 0..=r {
            let mrc = mass[(r, c)];
            system[r * 6 + c] = Cv { re: lanes(|l| -w2[l] * mrc), im: [0.0; LANES] };
        }
    }
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx512() {
        // SAFETY: simd_level() only reports features the CPU has; lengths were checked above.
        unsafe {
            schur_row_avx512::<0>(y, inv_pivots, m, system);
            schur_row_avx512::<1>(y, inv_pivots, m, system);
            schur_row_avx512::<2>(y, inv_pivots, m, system);
            schur_row_avx512::<3>(y, inv_pivots, m, system);
            schur_row_avx512::<4>(y, inv_pivots, m, system);
            schur_row_avx512::<5>(y, inv_pivots, m, system);
        }
        return;
    }
    for k in 0..m {
        for c in 0..Y_COLUMNS {
            lane_loop();
            scaled[k * Y_COLUMNS + c] = y[k * Y_COLUMNS + c].mul(inv_pivots[k]);
        }
    }
    for k in 0..m {
        let (row, scaled) = (&y[k * Y_COLUMNS..(k + 1) * Y_COLUMNS], &scaled[k * Y_COLUMNS..(k + 1) * Y_COLUMNS]);
        for r in 0..6 {
            for c in 0..=r {
                lane_loop();
                system[r * 6 + c].fma(scaled[r], row[c]);
            }
        }
    }
}

/// `b[..6] += Y_Tᵀ D⁻¹ Y_u0`, the chassis load's share of the powertrain right-hand side (one
/// load case; D⁻¹ = `inv_pivots`).
#[inline(always)]
fn schur_load(y: &[Cv], inv_pivots: &[Cv], m: usize, b: &mut [Cv]) {
    assert!(y.len() >= m * Y_COLUMNS && inv_pivots.len() >= m && b.len() >= 6);
    for k in 0..m {
        let scaled = y[k * Y_COLUMNS + 6].mul(inv_pivots[k]);
        for r in 0..6 {
            lane_loop();
            b[r].fma(y[k * Y_COLUMNS + r], scaled);
        }
    }
}

/// Row R of [`powertrain_system`] with AVX-512: the R + 1 sums of the row in registers over k,
/// with fused multiply-adds (the lane code, which Rust never fuses, kept them in memory), and
/// D⁻¹ Y's entry formed in registers too (a pass through memory before).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn schur_row_avx512<const R: usize>(y: &[Cv], inv_pivots: &[Cv], m: usize, system: &mut [Cv]) {
    use lane512::{add_mul, load, mul, store, C};
    let zero = core::arch::x86_64::_mm512_setzero_pd();
    let mut acc: [C; 6] = [(zero, zero); 6];
    for c in 0..=R {
        acc[c] = load(&system[R * 6 + c]);
    }
    for k in 0..m {
        let s = mul(load(&y[k * Y_COLUMNS + R]), load(&inv_pivots[k]));
        for c in 0..=R {
            acc[c] = add_mul(acc[c], s, load(&y[k * Y_COLUMNS + c]));
        }
    }
    for c in 0..=R {
        store(&mut system[R * 6 + c], acc[c]);
    }
}

/// A = K⁻¹ + H (H from its packed pairs), bordered by the modes near resonance S of
/// `ws.border`:
///
/// ```text
/// [[K⁻¹ + H_R, Φ_aS], [Φ_aSᵀ, −Δ_S]] [f; q_S] = [T Q − u0_R; −g_S]
/// ```
///
/// (H_R and u0_R without S; the rows of S are `Δ_k q_k = g_k + φ_kᵀ f`), factorised in place
/// as L D Lᵀ; `false` if a pivot vanishes or the factors grow beyond [`COMPLIANCE_GROWTH_LIMIT`] in some
/// lane. The pivots of S are about −φ_kᵀ A_R⁻¹ φ_k, which a small Δ_k does not cancel: no
/// division by Δ_k anywhere.
#[inline(always)]
fn factorise(problem: &Problem, h: &[Cv], ws: &mut Workspace) -> bool {
    let m = problem.n_interface();
    let size = m + ws.border.count;
    let a = &mut ws.factors;
    // Packed pairs of H: (lo, hi) with lo ≤ hi at lo·m − lo(lo+1)/2 + hi.
    let mut p = 0;
    for lo in 0..m {
        for hi in lo..m {
            a[hi * size + lo] = h[p];
            p += 1;
        }
    }
    let n = problem.n_modes();
    for j in 0..ws.border.count {
        let row = (m + j) * size;
        for c in 0..m {
            let phi = &problem.phi_attach_rows[c * n..(c + 1) * n];
            a[row + c] = Cv { re: ws.border.per_lane(j, |k, _| phi[k]), im: [0.0; LANES] };
        }
        for c in m..m + j {
            a[row + c] = Cv::ZERO;
        }
        a[row + m + j] = ws.border.delta[j].neg();
    }
    for (i, block) in ws.compliance.iter().enumerate() {
        for r in 0..3 {
            for c in 0..=r {
                let cell = &mut a[(3 * i + r) * size + 3 * i + c];
                for l in 0..LANES {
                    cell.re[l] += block[r][c].re[l];
                    cell.im[l] += block[r][c].im[l];
                }
            }
        }
    }
    ldl_in_place(a, size, m, &mut ws.inv_pivots, &mut ws.pivot_size, &mut ws.diagonal)
}

/// The lower triangle of the complex symmetric `a` (row-major m × m, every lane) factorised in
/// place as L D Lᵀ without pivoting (L below the diagonal, D⁻¹ into `inv_pivots`); `false` if a
/// pivot vanishes or the factors grow beyond [`COMPLIANCE_GROWTH_LIMIT`] in some lane: relative to the
/// diagonal of a in the rows before `plain`, relative to the row's own pivot from there on (the
/// bordered rows of [`factorise`], whose diagonal −Δ is small by construction: there the test
/// is that forming the pivot cancelled no digits). `pivot_size` and `diagonal` are m-long
/// scratch.
#[inline(always)]
fn ldl_in_place(a: &mut [Cv], m: usize, plain: usize, inv_pivots: &mut [Cv], pivot_size: &mut [V], diagonal: &mut [V]) -> bool {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx512() {
        // SAFETY: simd_level() only reports features the CPU has; lengths are checked inside.
        return unsafe { ldl_in_place_avx512(a, m, plain, inv_pivots, pivot_size, diagonal) };
    }
    ldl_in_place_portable(a, m, plain, inv_pivots, pivot_size, diagonal)
}

/// [`ldl_in_place`] without the vector kernels.
#[inline(always)]
fn ldl_in_place_portable(a: &mut [Cv], m: usize, plain: usize, inv_pivots: &mut [Cv], pivot_size: &mut [V], diagonal: &mut [V]) -> bool {
    for i in 0..m {
        diagonal[i] = a[i * m + i].norm1();
    }
    for k in 0..m {
        let d = a[k * m + k];
        let size = d.norm1();
        if !all_positive_finite(&size) {
            return false;
        }
        pivot_size[k] = size;
        let inv_d = d.inv();
        inv_pivots[k] = inv_d;
        // Rows from the bottom up, so that the unscaled column entries a[j][k] (j ≤ i) that row
        // i's update needs are still in place when it runs.
        for i in (k + 1..m).rev() {
            let w = a[i * m + k];
            let l_ik = w.mul(inv_d);
            let (upper, row_i) = a.split_at_mut(i * m);
            for j in k + 1..i {
                lane_loop();
                row_i[j].fms(l_ik, upper[j * m + k]);
            }
            row_i[i].fms(l_ik, w);
            row_i[k] = l_ik;
        }
    }
    // Σ_k |L_ik|² |d_k| (k ≤ i, L_ii = 1) against |A_ii|: it bounds row i of |L||D||Lᵀ|.
    for i in 0..m {
        let mut s = pivot_size[i];
        for k in 0..i {
            let x = a[i * m + k].norm1();
            for l in 0..LANES {
                s[l] += x[l] * x[l] * pivot_size[k][l];
            }
        }
        let reference = if i < plain { &diagonal[i] } else { &pivot_size[i] };
        let limit = lanes(|l| COMPLIANCE_GROWTH_LIMIT * reference[l]);
        if !all_at_most(&s, &limit) {
            return false;
        }
    }
    true
}

/// [`ldl_in_place`] with AVX-512: the pivot tests as lane masks, without a branch per column
/// (`false` at the end if one failed), and the growth test in registers. `pivot_size` and
/// `limits` are m-long scratch (the latter for COMPLIANCE_GROWTH_LIMIT |A_ii|, read before the factors
/// overwrite the diagonal).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn ldl_in_place_avx512(a: &mut [Cv], m: usize, plain: usize, inv_pivots: &mut [Cv], pivot_size: &mut [V], limits: &mut [V]) -> bool {
    use core::arch::x86_64::*;
    use lane512::{inverse, load};
    assert!(a.len() >= m * m && inv_pivots.len() >= m && pivot_size.len() >= m && limits.len() >= plain.min(m));
    let norm1 = |(re, im): lane512::C| _mm512_add_pd(_mm512_abs_pd(re), _mm512_abs_pd(im));
    let (zero, infinity, growth) = (_mm512_setzero_pd(), _mm512_set1_pd(f64::INFINITY), _mm512_set1_pd(COMPLIANCE_GROWTH_LIMIT));
    for (i, limit) in limits.iter_mut().enumerate().take(plain.min(m)) {
        lane512::store_lanes(limit, _mm512_mul_pd(growth, norm1(load(&a[i * m + i]))));
    }
    let mut valid: __mmask8 = 0xff;
    // Each step hands back the next pivot's inverse; the first one is formed here.
    let mut inv_d = Cv::ZERO;
    if m > 0 {
        lane512::store(&mut inv_d, inverse(load(&a[0])));
    }
    for k in 0..m {
        let size = norm1(load(&a[k * m + k]));
        valid &= _mm512_cmp_pd_mask::<_CMP_GT_OQ>(size, zero) & _mm512_cmp_pd_mask::<_CMP_LT_OQ>(size, infinity);
        lane512::store_lanes(&mut pivot_size[k], size);
        inv_pivots[k] = inv_d;
        if let Some(next) = ldl_step_avx512(a, m, k, inv_d) {
            inv_d = next;
        }
    }
    // Σ_k |L_ik|² |d_k| (k ≤ i, L_ii = 1) against COMPLIANCE_GROWTH_LIMIT |A_ii| (|d_i| in the bordered rows).
    for i in 0..m {
        let own = lane512::load_lanes(&pivot_size[i]);
        let mut s = own;
        for k in 0..i {
            let x = norm1(load(&a[i * m + k]));
            s = _mm512_add_pd(s, _mm512_mul_pd(_mm512_mul_pd(x, x), lane512::load_lanes(&pivot_size[k])));
        }
        let limit = if i < plain { lane512::load_lanes(&limits[i]) } else { _mm512_mul_pd(growth, own) };
        valid &= _mm512_cmp_pd_mask::<_CMP_LE_OQ>(s, limit);
    }
    valid == 0xff
}

/// Step k of [`ldl_in_place`] with AVX-512 (fused multiply-adds): column k scaled into L and
/// the trailing lower triangle updated; returns the inverse of the next pivot (`None` after
/// the last column). `a.len() ≥ m²`.
///
/// Row k + 1's diagonal, the next pivot, is updated first and inverted at once, so that the
/// reciprocal's latency overlaps the other rows' updates instead of delaying the next step;
/// its L entry is stored last, since the rows below still read the unscaled value. The other
/// rows run from the bottom up, as in [`ldl_in_place`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn ldl_step_avx512(a: &mut [Cv], m: usize, k: usize, inv_d: Cv) -> Option<Cv> {
    use lane512::{inverse, load, mul, store, sub_mul};
    if k + 1 >= m {
        return None;
    }
    let d = load(&inv_d);
    let next = k + 1;
    let w_next = load(&a[next * m + k]);
    let l_next = mul(w_next, d);
    let pivot = sub_mul(load(&a[next * m + next]), l_next, w_next);
    store(&mut a[next * m + next], pivot);
    let mut next_inv = Cv::ZERO;
    store(&mut next_inv, inverse(pivot));
    for i in (k + 2..m).rev() {
        // Row i (j ≤ i) and the rows above it (j < i) are disjoint parts of a.
        let (upper, row_i) = a.split_at_mut(i * m);
        let w = load(&row_i[k]);
        let l = mul(w, d);
        for j in k + 1..i {
            let cell = sub_mul(load(&row_i[j]), l, load(&upper[j * m + k]));
            store(&mut row_i[j], cell);
        }
        let diagonal = sub_mul(load(&row_i[i]), l, w);
        store(&mut row_i[i], diagonal);
        store(&mut row_i[k], l);
    }
    store(&mut a[next * m + k], l_next);
    Some(next_inv)
}

/// Solves `L D Lᵀ x = b` in place for `nrhs` right-hand sides (`b` row-major m × nrhs), from
/// the factors of [`ldl_in_place`].
#[inline(always)]
fn ldl_solve(a: &[Cv], m: usize, inv_pivots: &[Cv], b: &mut [Cv], nrhs: usize) {
    for k in 0..m {
        let (done, rest) = b.split_at_mut((k + 1) * nrhs);
        let bk = &done[k * nrhs..];
        for (i, bi) in (k + 1..m).zip(rest.chunks_exact_mut(nrhs)) {
            lane_loop();
            let l_ik = a[i * m + k];
            for (x, &y) in bi.iter_mut().zip(bk) {
                x.fms(l_ik, y);
            }
        }
    }
    for k in 0..m {
        for x in &mut b[k * nrhs..(k + 1) * nrhs] {
            *x = x.mul(inv_pivots[k]);
        }
    }
    for k in (0..m).rev() {
        let (head, tail) = b.split_at_mut((k + 1) * nrhs);
        let bk = &mut head[k * nrhs..];
        for (i, bi) in (k + 1..m).zip(tail.chunks_exact(nrhs)) {
            lane_loop();
            let l_ik = a[i * m + k];
            for (x, &y) in bk.iter_mut().zip(bi) {
                x.fms(l_ik, y);
            }
        }
    }
}

/// Y = L⁻¹ [T | u0] (T_i = [I | −S_i], S_i θ = r_i × θ; u0 only if `with_u0`), with the rows
/// of the bordered modes S: T zero there, u0 their modal load g_k (`g`, every mode).
#[inline(always)]
fn forward_substitute(problem: &Problem, u0: &[Cv], g: &[Cv], with_u0: bool, ws: &mut Workspace) {
    let m = problem.n_interface();
    let size = m + ws.border.count;
    let y = &mut ws.y;
    y.iter_mut().for_each(|v| *v = Cv::ZERO);
    if with_u0 {
        for j in 0..ws.border.count {
            y[(m + j) * Y_COLUMNS + 6] = Cv { re: ws.border.per_lane(j, |k, l| g[k].re[l]), im: ws.border.per_lane(j, |k, l| g[k].im[l]) };
        }
    }
    for (i, geo) in problem.mounts.iter().enumerate() {
        // Row d of T_i = [I | −S_i].
        let s = skew(&geo.offset);
        for d in 0..3 {
            let row = &mut y[(3 * i + d) * Y_COLUMNS..(3 * i + d + 1) * Y_COLUMNS];
            row[d].re = [1.0; LANES];
            for c in 0..3 {
                row[3 + c].re = [-s[d][c]; LANES];
            }
            if with_u0 {
                row[6] = u0[3 * i + d];
            }
        }
    }
    let columns = if with_u0 { Y_COLUMNS } else { 6 };
    let l = &ws.factors;
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx512() {
        assert!(l.len() >= size * size && y.len() >= size * Y_COLUMNS);
        // SAFETY: simd_level() only reports features the CPU has; lengths checked above.
        unsafe {
            if with_u0 {
                forward_substitute_avx512::<Y_COLUMNS>(l, size, y);
            } else {
                forward_substitute_avx512::<6>(l, size, y);
            }
        }
        return;
    }
    for k in 0..size {
        let (done, rest) = y.split_at_mut((k + 1) * Y_COLUMNS);
        let yk = &done[k * Y_COLUMNS..(k + 1) * Y_COLUMNS];
        for (i, yi) in (k + 1..size).zip(rest.chunks_exact_mut(Y_COLUMNS)) {
            let l_ik = l[i * size + k];
            for c in 0..columns {
                lane_loop();
                yi[c].fms(l_ik, yk[c]);
            }
        }
    }
}

/// Load cases `c0 .. c0 + NC` of `f = L⁻ᵀ D⁻¹ (Y_T Q − Y_u0)` with AVX-512 (Q = those columns of
/// `b`, 6 × cases): fused multiply-adds, the cases interleaved so that their independent chains
/// hide each other's FMA latency (the substitution is a chain per case); rows below `m_forces`
/// into those columns of `forces` (3Nm × cases), the bordered rows after them into `border`
/// (slots × cases); `v` is NC·m-long scratch (m the size of the system). Callers check the
/// lengths.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
#[allow(clippy::too_many_arguments)]
fn mount_forces_avx512<const NC: usize>(y: &[Cv], l: &[Cv], inv_pivots: &[Cv], m: usize, m_forces: usize, with_u0: bool, b: &[Cv], cases: usize, c0: usize, v: &mut [Cv], forces: &mut [Cv], border: &mut [Cv]) {
    use core::arch::x86_64::{_mm512_setzero_pd, _mm512_sub_pd};
    use lane512::{add_mul, load, mul, store, sub_mul};
    let q: [[lane512::C; 6]; NC] = std::array::from_fn(|j| std::array::from_fn(|r| load(&b[r * cases + c0 + j])));
    let zero = _mm512_setzero_pd();
    for k in 0..m {
        let row = &y[k * Y_COLUMNS..(k + 1) * Y_COLUMNS];
        let start = if with_u0 {
            let (u_re, u_im) = load(&row[6]);
            (_mm512_sub_pd(zero, u_re), _mm512_sub_pd(zero, u_im))
        } else {
            (zero, zero)
        };
        let mut s = [start; NC];
        for r in 0..6 {
            let y_kr = load(&row[r]);
            for j in 0..NC {
                s[j] = add_mul(s[j], y_kr, q[j][r]);
            }
        }
        let inv = load(&inv_pivots[k]);
        for j in 0..NC {
            store(&mut v[k * NC + j], mul(s[j], inv));
        }
    }
    for k in (0..m).rev() {
        let mut s: [lane512::C; NC] = std::array::from_fn(|j| load(&v[k * NC + j]));
        for i in k + 1..m {
            let l_ik = load(&l[i * m + k]);
            for j in 0..NC {
                s[j] = sub_mul(s[j], l_ik, load(&v[i * NC + j]));
            }
        }
        for j in 0..NC {
            store(&mut v[k * NC + j], s[j]);
            if k < m_forces {
                store(&mut forces[k * cases + c0 + j], s[j]);
            } else {
                store(&mut border[(k - m_forces) * cases + c0 + j], s[j]);
            }
        }
    }
}

/// [`ldl_solve`] of the 6 × 6 system for columns `c0 .. c0 + NC` of `b` (6 × cases) with
/// AVX-512: the columns in registers, interleaved, fused multiply-adds. Callers check the lengths.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn ldl_solve6_avx512<const NC: usize>(a: &[Cv], inv_pivots: &[Cv], b: &mut [Cv], cases: usize, c0: usize) {
    use lane512::{load, mul, store, sub_mul};
    let mut x: [[lane512::C; 6]; NC] = std::array::from_fn(|j| std::array::from_fn(|r| load(&b[r * cases + c0 + j])));
    for k in 0..6 {
        for i in k + 1..6 {
            let a_ik = load(&a[i * 6 + k]);
            for xj in x.iter_mut() {
                xj[i] = sub_mul(xj[i], a_ik, xj[k]);
            }
        }
    }
    for k in 0..6 {
        let inv = load(&inv_pivots[k]);
        for xj in x.iter_mut() {
            xj[k] = mul(xj[k], inv);
        }
    }
    for k in (0..6).rev() {
        for i in k + 1..6 {
            let a_ik = load(&a[i * 6 + k]);
            for xj in x.iter_mut() {
                xj[k] = sub_mul(xj[k], a_ik, xj[i]);
            }
        }
    }
    for (j, xj) in x.iter().enumerate() {
        for (r, &xr) in xj.iter().enumerate() {
            store(&mut b[r * cases + c0 + j], xr);
        }
    }
}

/// The substitution of [`forward_substitute`] with AVX-512, row by row ("left-looking":
/// `y_i = y_i − Σ_{k<i} L_ik y_k`, the first `COLUMNS` columns of row i in registers, fused
/// multiply-adds): 6 without a chassis load, whose u0 column is then zero and unread (a
/// seventh of the work). Callers check the lengths.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn forward_substitute_avx512<const COLUMNS: usize>(l: &[Cv], m: usize, y: &mut [Cv]) {
    use lane512::{load, store, sub_mul};
    for i in 1..m {
        let mut acc: [lane512::C; COLUMNS] = std::array::from_fn(|c| load(&y[i * Y_COLUMNS + c]));
        for k in 0..i {
            let l_ik = load(&l[i * m + k]);
            for (c, acc_c) in acc.iter_mut().enumerate() {
                *acc_c = sub_mul(*acc_c, l_ik, load(&y[k * Y_COLUMNS + c]));
            }
        }
        for (c, &acc_c) in acc.iter().enumerate() {
            store(&mut y[i * Y_COLUMNS + c], acc_c);
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::mount::MountProperties;
    use crate::problem::SweepInput;
    use crate::solve::test_support::random_problem;
    use crate::solve::Method;
    use crate::sweep::{frequency_response_with, SweepOutput};
    use crate::C64;

    /// The AVX-512 L D Lᵀ (masks instead of a branch per column, the growth test in registers)
    /// gives the portable factors and declines the same lanes: random damped complex symmetric
    /// matrices (with and without bordered rows, whose growth is judged against their own
    /// pivot), one lane with a vanishing pivot, one whose factors grow past the limit. The
    /// factors are also checked against A itself (L D Lᵀ = A).
    #[test]
    fn vector_ldl_matches_the_portable_factors_and_declines_the_same_lanes() {
        use super::{ldl_in_place, ldl_in_place_portable, Cv, LANES, V};
        use crate::solve::test_support::Lcg;
        let mut rng = Lcg(5);
        for (m, plain) in [(6, 6), (9, 9), (13, 9), (36, 36)] {
            for case in 0..4 {
                // Diagonally weighted, imaginary part positive definite-ish: no growth, except as
                // broken on purpose below.
                let mut a = vec![Cv::ZERO; m * m];
                for i in 0..m {
                    for j in 0..=i {
                        let (re, im): (V, V) = (std::array::from_fn(|_| rng.range(-1.0, 1.0)), std::array::from_fn(|_| rng.range(-0.3, 0.3)));
                        a[i * m + j] = Cv { re, im };
                    }
                    let d = &mut a[i * m + i];
                    for l in 0..LANES {
                        d.re[l] += if i < plain { 2.0 * m as f64 } else { -0.5 };
                        d.im[l] += 1.0;
                    }
                }
                let broken = match case {
                    1 => {
                        // Lane 3: the first pivot is zero.
                        a[0].re[3] = 0.0;
                        a[0].im[3] = 0.0;
                        Some(3)
                    }
                    2 => {
                        // Lane 5: a tiny first pivot, so that L's first column is huge.
                        a[0].re[5] = 1e-9;
                        a[0].im[5] = 0.0;
                        Some(5)
                    }
                    _ => None,
                };
                let a0 = a.clone();
                let (mut fast, mut plain_a) = (a.clone(), a.clone());
                let scratch = || (vec![Cv::ZERO; m], vec![[0.0; LANES]; m], vec![[0.0; LANES]; m]);
                let (mut inv_f, mut size_f, mut diag_f) = scratch();
                let (mut inv_p, mut size_p, mut diag_p) = scratch();
                let ok_fast = ldl_in_place(&mut fast, m, plain, &mut inv_f, &mut size_f, &mut diag_f);
                let ok_plain = ldl_in_place_portable(&mut plain_a, m, plain, &mut inv_p, &mut size_p, &mut diag_p);
                assert_eq!(ok_fast, ok_plain, "m {m}, case {case}");
                assert_eq!(ok_fast, broken.is_none(), "m {m}, case {case}: the broken lane must be declined");
                if !ok_fast {
                    continue;
                }
                for l in 0..LANES {
                    let at = |x: &Cv| C64::new(x.re[l], x.im[l]);
                    let lower = |f: &[Cv], i: usize, k: usize| if i == k { C64::new(1.0, 0.0) } else { at(&f[i * m + k]) };
                    for i in 0..m {
                        for j in 0..=i {
                            let (fi, pi) = (at(&fast[i * m + j]), at(&plain_a[i * m + j]));
                            assert!((fi - pi).norm() <= 1e-13 * (1.0 + pi.norm()), "m {m}, lane {l}: factor ({i}, {j}) {fi} against {pi}");
                            // (L D Lᵀ)_ij from the AVX-512 factors against the original A.
                            let s: C64 = (0..=j).map(|k| lower(&fast, i, k) * lower(&fast, j, k) / at(&inv_f[k])).sum();
                            let want = at(&a0[i * m + j]);
                            assert!((s - want).norm() <= 1e-12 * (1.0 + want.norm()), "m {m}, lane {l}: (L D Lᵀ)({i}, {j}) {s} against {want}");
                        }
                    }
                }
            }
        }
    }

    fn max_rel(a: &[C64], b: &[C64]) -> f64 {
        assert_eq!(a.len(), b.len());
        if b.is_empty() {
            return 0.0;
        }
        let scale = b.iter().map(|z| z.norm()).fold(0.0, f64::max);
        a.iter().zip(b).map(|(x, y)| (x - y).norm()).fold(0.0, f64::max) / scale
    }

    fn both(problem: &crate::problem::Problem, input: &SweepInput<'_>) -> (SweepOutput, SweepOutput) {
        let fast = frequency_response_with(problem, input, Method::Exact, true).unwrap();
        let general = frequency_response_with(problem, input, Method::Exact, false).unwrap();
        (fast, general)
    }

    fn assert_same(fast: &SweepOutput, general: &SweepOutput, what: &str) {
        for (name, a, b) in [
            ("powertrain", &fast.powertrain, &general.powertrain),
            ("modal", &fast.modal, &general.modal),
            ("outputs", &fast.outputs, &general.outputs),
            ("forces", &fast.mount_forces, &general.mount_forces),
        ] {
            let e = max_rel(a, b);
            assert!(e < 1e-11, "{what}: {name} differs from the general form by {e:e}");
        }
    }

    /// The compliance form gives the general (pivoted 6 + 3Nm) form's solution: with a chassis
    /// load, with several load cases, at and next to resonances, for 1 to 5 mounts.
    #[test]
    fn compliance_form_matches_general_form() {
        for (seed, mounts, zeta) in [(3, 1, 0.02), (4, 3, 0.02), (5, 3, 1e-4), (6, 5, 0.05)] {
            let (problem, props1) = random_problem(seed, 40, mounts, false, zeta);
            let mut freqs: Vec<f64> = (0..61).map(|i| 0.5 + 1.3 * i as f64).collect();
            freqs.push(problem.omega_modes[7] / (2.0 * std::f64::consts::PI));
            freqs.push(problem.omega_modes[20] / (2.0 * std::f64::consts::PI) * (1.0 + 1e-10));
            let f = freqs.len();
            let props: Vec<MountProperties> = (0..f).flat_map(|_| props1.iter().copied()).collect();
            let fp: Vec<C64> = (0..f).flat_map(|_| [10.0, -3.0, 5.0, 220.0, 3.0, 1.0].map(|v| C64::new(v, 0.5 * v))).collect();
            let fc: Vec<C64> = (0..f).map(|j| C64::new(100.0, j as f64)).collect();
            let input = SweepInput { frequencies_hz: &freqs, mount_properties: &props, powertrain_load: &fp, chassis_load: &fc, cases: 1, modal: true };
            let (fast, general) = both(&problem, &input);
            assert_same(&fast, &general, &format!("{mounts} mounts, zeta {zeta}, chassis load"));
            // A different sequence of operations ran (results agree to rounding, not bitwise).
            assert!(fast.modal.iter().zip(&general.modal).any(|(a, b)| a != b), "the compliance form did not run");

            // Three powertrain load cases, no chassis load, with and without the modal coordinates.
            let unloaded = problem.with_rows(problem.phi_output.clone(), faer::Mat::zeros(0, 40)).unwrap();
            let fp3: Vec<C64> = (0..f * 18).map(|i| C64::new((i % 7) as f64 - 3.0, (i % 5) as f64)).collect();
            for modal in [true, false] {
                let input = SweepInput { frequencies_hz: &freqs, mount_properties: &props, powertrain_load: &fp3, chassis_load: &[], cases: 3, modal };
                let (fast, general) = both(&unloaded, &input);
                assert_same(&fast, &general, &format!("{mounts} mounts, 3 cases, modal {modal}"));
            }
        }
    }

    /// Modes near resonance kept as unknowns of the batched system (the bordered L D Lᵀ): the
    /// dense factorisation of eq. 25 gives the same response, undamped and lightly damped, on a
    /// fine grid, at exact resonances (Δ = 0) and next to them, with a chassis load, with three
    /// load cases, with and without q; and the bordered batches did run. Five modes of equal
    /// frequency (more than BORDER_MAX near resonance at once) take the scalar kernel, also
    /// exact.
    #[test]
    fn near_resonant_modes_solved_in_the_batch_match_the_dense_solution() {
        use crate::problem::{ModalDamping, Problem};
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let bordered = || pool.install(|| crate::solve::border::BORDERED.with(|b| b.get()));
        for (zeta, repeated) in [(0.0, false), (1e-4, false), (2e-3, false), (0.0, true)] {
            let (mut problem, props) = random_problem(41, 40, 3, false, zeta);
            if repeated {
                let w = problem.omega_modes[10];
                problem.omega_modes[10..15].iter_mut().for_each(|x| *x = w);
            }
            let hz = |k: usize| problem.omega_modes[k] / (2.0 * std::f64::consts::PI);
            let mut freqs: Vec<f64> = (0..1100).map(|i| 2.0 + 0.05 * i as f64).collect();
            for k in [0, 3, 10, 17, 39] {
                freqs.extend([hz(k), hz(k) * (1.0 + 1e-9), hz(k) * (1.0 - 1e-7)]);
            }
            let f = freqs.len();
            let ModalDamping::Diagonal(beta) = &problem.damping else { unreachable!() };
            let full = Problem { damping: ModalDamping::Full(faer::Mat::from_fn(40, 40, |i, j| if i == j { beta[i] } else { 0.0 })), ..problem.clone() };
            let fp: Vec<C64> = [10.0, -3.0, 5.0, 220.0, 3.0, 1.0].map(|v| C64::new(v, 0.5 * v)).to_vec();
            let fc: Vec<C64> = (0..f).map(|j| C64::new(100.0, j as f64 * 0.1)).collect();
            let fp3: Vec<C64> = (0..18).map(|i| C64::new((i % 7) as f64 - 3.0, (i % 5) as f64)).collect();
            let unloaded = problem.with_rows(problem.phi_output.clone(), faer::Mat::zeros(0, 40)).unwrap();
            let full_unloaded = full.with_rows(full.phi_output.clone(), faer::Mat::zeros(0, 40)).unwrap();
            let before = bordered();
            for modal in [true, false] {
                let loaded = SweepInput { frequencies_hz: &freqs, mount_properties: &props, powertrain_load: &fp, chassis_load: &fc, cases: 1, modal };
                let three = SweepInput { powertrain_load: &fp3, chassis_load: &[], cases: 3, ..loaded };
                for (what, fast_problem, dense_problem, input) in [("chassis load", &problem, &full, loaded), ("3 cases", &unloaded, &full_unloaded, three)] {
                    let fast = pool.install(|| frequency_response_with(fast_problem, &input, Method::Exact, true)).unwrap();
                    let dense = frequency_response_with(dense_problem, &SweepInput { modal: true, ..input }, Method::Exact, true).unwrap();
                    let dense_modal = if modal { dense.modal.clone() } else { Vec::new() };
                    let dense = SweepOutput { modal: dense_modal, ..dense };
                    let label = format!("zeta {zeta}, repeated modes {repeated}, {what}, modal {modal}");
                    assert_same(&fast, &dense, &label);
                    // Frequency by frequency too: a resonance is a few rows of the sweep.
                    for (name, a, b, width) in [("modal", &fast.modal, &dense.modal, 40 * input.cases), ("forces", &fast.mount_forces, &dense.mount_forces, 9 * input.cases), ("powertrain", &fast.powertrain, &dense.powertrain, 6 * input.cases)] {
                        for (j, (x, y)) in a.chunks(width).zip(b.chunks(width)).enumerate() {
                            let e = max_rel(x, y);
                            assert!(e < 1e-10, "{label}: {name} at {} Hz differs by {e:e}", freqs[j]);
                        }
                    }
                }
            }
            assert!(bordered() > before, "zeta {zeta}: no batch was solved with bordered unknowns");
        }
    }

    /// A mount with no stiffness along one axis has no compliance matrix: the batch goes to the
    /// general form, with the same result as forcing it there.
    #[test]
    fn mount_without_stiffness_along_an_axis_uses_the_general_form() {
        let (problem, mut props1) = random_problem(8, 30, 3, false, 0.02);
        props1[1].stiffness[2] = 0.0;
        props1[1].damping[2] = 0.0;
        let freqs: Vec<f64> = (0..37).map(|i| 1.0 + 1.7 * i as f64).collect();
        let f = freqs.len();
        let props: Vec<MountProperties> = (0..f).flat_map(|_| props1.iter().copied()).collect();
        let fp: Vec<C64> = (0..f).flat_map(|_| [0.0, 0.0, 100.0, 220.0, 0.0, 0.0].map(|v| C64::new(v, 0.0))).collect();
        let fc = vec![C64::new(0.0, 0.0); f];
        let input = SweepInput { frequencies_hz: &freqs, mount_properties: &props, powertrain_load: &fp, chassis_load: &fc, cases: 1, modal: true };
        let (fast, general) = both(&problem, &input);
        assert_eq!(fast.modal, general.modal);
        assert_eq!(fast.mount_forces, general.mount_forces);
    }
}
