//! The chassis side of the batched kernels: the modal impedances' inverses Δ⁻¹ with the
//! near-resonance test, the interface receptance `H = Φ_a Δ⁻¹ Φ_aᵀ` as sums over the modes, and
//! the chassis load's interface motion `u0 = Φ_a Δ⁻¹ g`.

use crate::coupling::modal_load;
use crate::problem::{ModeProducts, Problem, SweepInput};
#[cfg(target_arch = "x86_64")]
use crate::solve::lanes::lane512;
use crate::solve::lanes::{lane_loop, lanes, Cv, LANES, V};
use crate::solve::workspace::LaneWorkspace;
#[cfg(target_arch = "x86_64")]
use crate::tolerances::TINY_LIMIT2;
use crate::tolerances::NEAR_RESONANCE;

/// `h[p] = Σ_k P[k, p] Δ_k⁻¹` for every pair p, all lanes: a real (n × pairs)ᵀ by complex
/// (n × LANES) product. LLVM vectorises this loop nest the wrong way round (gathers over k), so
/// the AVX builds get it written with intrinsics.
#[inline(always)]
pub(crate) fn pair_sums(problem: &Problem, inv: &[Cv], h: &mut [Cv]) {
    mode_sums(&problem.pairs, inv, h);
}

/// `h[p] = Σ_k w[k, p] Δ_k⁻¹` for the `w.count` columns of `w`, all lanes.
#[inline(always)]
pub(crate) fn mode_sums(w: &ModeProducts, inv: &[Cv], h: &mut [Cv]) {
    let n = w.values.len() / w.stride.max(1);
    assert!(inv.len() >= n && h.len() >= w.count && w.values.len() == n * w.stride && w.count <= w.stride);
    #[cfg(target_arch = "x86_64")]
    match crate::simd::simd_level() {
        // SAFETY: simd_level() only reports features the CPU has; the slices were checked above.
        crate::simd::SimdLevel::Avx512 => return unsafe { mode_sums_avx512(w, n, inv, h) },
        crate::simd::SimdLevel::Avx2 => return unsafe { mode_sums_avx2(w, n, inv, h) },
        crate::simd::SimdLevel::Baseline => {}
    }
    mode_sums_portable(w, n, inv, h);
}

#[inline(always)]
fn mode_sums_portable(w: &ModeProducts, n: usize, inv: &[Cv], h: &mut [Cv]) {
    h[..w.count].iter_mut().for_each(|v| *v = Cv::ZERO);
    for k in 0..n {
        let row = &w.values[k * w.stride..k * w.stride + w.count];
        for (acc, &x) in h.iter_mut().zip(row) {
            acc.axpy(inv[k], x);
        }
    }
}

/// Columns per register block of the AVX-512 sums: 2·12 accumulators and the two loaded Δ⁻¹
/// vectors fit in the 32 registers.
const BLOCK_512: usize = 12;

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn mode_sums_avx512(w: &ModeProducts, n: usize, inv: &[Cv], h: &mut [Cv]) {
    // Blocks of 12 columns, then one of the remainder: no work on the padding columns.
    let mut p0 = 0;
    while p0 < w.count {
        let width = BLOCK_512.min(w.count - p0);
        let (values, stride, out) = (w.values.as_ptr().add(p0), w.stride, &mut h[p0..p0 + width]);
        match width {
            1 => mode_sums_block_avx512::<1>(values, stride, n, inv, out),
            2 => mode_sums_block_avx512::<2>(values, stride, n, inv, out),
            3 => mode_sums_block_avx512::<3>(values, stride, n, inv, out),
            4 => mode_sums_block_avx512::<4>(values, stride, n, inv, out),
            5 => mode_sums_block_avx512::<5>(values, stride, n, inv, out),
            6 => mode_sums_block_avx512::<6>(values, stride, n, inv, out),
            7 => mode_sums_block_avx512::<7>(values, stride, n, inv, out),
            8 => mode_sums_block_avx512::<8>(values, stride, n, inv, out),
            9 => mode_sums_block_avx512::<9>(values, stride, n, inv, out),
            10 => mode_sums_block_avx512::<10>(values, stride, n, inv, out),
            11 => mode_sums_block_avx512::<11>(values, stride, n, inv, out),
            _ => mode_sums_block_avx512::<BLOCK_512>(values, stride, n, inv, out),
        }
        p0 += width;
    }
}

/// `out[c] = Σ_k values[k·stride + c] Δ_k⁻¹` for c < W, the accumulators in registers.
/// Callers guarantee W ≤ out.len() and n rows of `stride` values from `values`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn mode_sums_block_avx512<const W: usize>(values: *const f64, stride: usize, n: usize, inv: &[Cv], out: &mut [Cv]) {
    use core::arch::x86_64::*;
    let mut acc_re = [_mm512_setzero_pd(); W];
    let mut acc_im = [_mm512_setzero_pd(); W];
    for (k, d) in inv[..n].iter().enumerate() {
        let d_re = _mm512_loadu_pd(d.re.as_ptr());
        let d_im = _mm512_loadu_pd(d.im.as_ptr());
        let row = values.add(k * stride);
        for c in 0..W {
            let x = _mm512_set1_pd(*row.add(c));
            acc_re[c] = _mm512_fmadd_pd(d_re, x, acc_re[c]);
            acc_im[c] = _mm512_fmadd_pd(d_im, x, acc_im[c]);
        }
    }
    for c in 0..W {
        _mm512_storeu_pd(out[c].re.as_mut_ptr(), acc_re[c]);
        _mm512_storeu_pd(out[c].im.as_mut_ptr(), acc_im[c]);
    }
}

/// As [`mode_sums_avx512`] with 4-wide registers: two per lane set, blocks of 2 columns so that
/// the 8 accumulators and the loaded Δ⁻¹ fit in the 16 AVX2 registers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn mode_sums_avx2(w: &ModeProducts, n: usize, inv: &[Cv], h: &mut [Cv]) {
    use core::arch::x86_64::*;
    let (count, stride) = (w.count, w.stride);
    let pp = w.values.as_ptr();
    for p0 in (0..count).step_by(2) {
        let width = 2.min(count - p0);
        let mut acc = [_mm256_setzero_pd(); 8]; // [column][re lo, re hi, im lo, im hi]
        for k in 0..n {
            let d = [
                _mm256_loadu_pd(inv[k].re.as_ptr()),
                _mm256_loadu_pd(inv[k].re.as_ptr().add(4)),
                _mm256_loadu_pd(inv[k].im.as_ptr()),
                _mm256_loadu_pd(inv[k].im.as_ptr().add(4)),
            ];
            // Column p0 + 1 exists in the padded row even when width is 1 (count < stride).
            let row = pp.add(k * stride + p0);
            for c in 0..2 {
                let x = _mm256_set1_pd(*row.add(c));
                for q in 0..4 {
                    acc[4 * c + q] = _mm256_fmadd_pd(d[q], x, acc[4 * c + q]);
                }
            }
        }
        for c in 0..width {
            _mm256_storeu_pd(h[p0 + c].re.as_mut_ptr(), acc[4 * c]);
            _mm256_storeu_pd(h[p0 + c].re.as_mut_ptr().add(4), acc[4 * c + 1]);
            _mm256_storeu_pd(h[p0 + c].im.as_mut_ptr(), acc[4 * c + 2]);
            _mm256_storeu_pd(h[p0 + c].im.as_mut_ptr().add(4), acc[4 * c + 3]);
        }
    }
}

/// `inv[k] = Δ_k⁻¹` per mode and lane; `false` if a mode is near resonance in any lane (the
/// batch then goes to the scalar path). The test of `chassis::near_resonance`, lane-wise:
/// |Δ|₁ ≤ τ·‖k‖·Σφ², or Δ = 0.
#[inline(always)]
pub(crate) fn inverse_impedances(problem: &Problem, beta: &[f64], omega: &V, scale: &V, inv: &mut [Cv]) -> bool {
    !resonant_lanes(problem, beta, omega, scale, inv).iter().any(|&r| r)
}

/// As [`inverse_impedances`], returning which lanes have a mode near resonance.
#[inline(always)]
pub(crate) fn resonant_lanes(problem: &Problem, beta: &[f64], omega: &V, scale: &V, inv: &mut [Cv]) -> [bool; LANES] {
    let tau_scale = lanes(|l| NEAR_RESONANCE * scale[l]);
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx512() {
        // SAFETY: simd_level() only reports features the CPU has; lengths are checked inside.
        return unsafe { resonant_lanes_avx512(problem, beta, omega, &tau_scale, inv) };
    }
    resonant_lanes_portable(problem, beta, omega, &tau_scale, inv)
}

/// [`resonant_lanes`] without the vector kernel (`tau_scale` = τ‖k‖ per lane).
#[inline(always)]
fn resonant_lanes_portable(problem: &Problem, beta: &[f64], omega: &V, tau_scale: &V, inv: &mut [Cv]) -> [bool; LANES] {
    let w2 = lanes(|l| omega[l] * omega[l]);
    let mut resonant = [false; LANES];
    for k in 0..problem.n_modes() {
        lane_loop();
        let (wk2, bk, weight) = (problem.omega_modes[k] * problem.omega_modes[k], beta[k], problem.attach_weight[k]);
        let delta = Cv { re: lanes(|l| wk2 - w2[l]), im: lanes(|l| omega[l] * bk) };
        let size1 = delta.norm1();
        for l in 0..LANES {
            resonant[l] |= size1[l] <= tau_scale[l] * weight || size1[l] == 0.0;
        }
        inv[k] = delta.inv();
    }
    resonant
}

/// [`resonant_lanes`] with AVX-512: Δ⁻¹ = Δ̄/|Δ|² with 1/|Δ|² by [`lane512::reciprocal`],
/// without a division (the divisions were most of this loop). A lane with Δ = 0 gets a NaN
/// here, but it is marked resonant and solved elsewhere.
///
/// The loop tests only |Δ|₂² ≤ 2 (τ w_k)², which holds wherever the test of
/// [`resonant_lanes`], |Δ|₁ ≤ τ w_k, does (|Δ|₂ ≤ |Δ|₁; the factor 2 covers rounding) and
/// reuses the |Δ|² of the reciprocal: five fewer operations per mode on the two ports that
/// execute 512-bit arithmetic, which bound this loop. Only where it holds somewhere, rarely,
/// does a second pass apply the exact test. [`TINY_LIMIT2`] is added to the squared limit, so
/// that subnormal rounding cannot hide a mode the exact test would find.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn resonant_lanes_avx512(problem: &Problem, beta: &[f64], omega: &V, tau_scale: &V, inv: &mut [Cv]) -> [bool; LANES] {
    use core::arch::x86_64::*;
    let n = problem.n_modes();
    assert!(beta.len() >= n && inv.len() >= n && problem.attach_weight.len() >= n);
    let w = _mm512_loadu_pd(omega.as_ptr());
    let w2 = _mm512_mul_pd(w, w);
    let minus_w = _mm512_sub_pd(_mm512_setzero_pd(), w);
    let tau = _mm512_loadu_pd(tau_scale.as_ptr());
    let tau_sqrt2 = _mm512_mul_pd(_mm512_set1_pd(std::f64::consts::SQRT_2), tau);
    let tiny = _mm512_set1_pd(TINY_LIMIT2);
    let mut maybe: __mmask8 = 0;
    for (k, out) in inv[..n].iter_mut().enumerate() {
        // ω_k² rounded as the scalar test rounds it (no fused multiply-subtract): near a
        // resonance Δ is a difference of close values, and both tests must see the same one.
        let wk = _mm512_set1_pd(problem.omega_modes[k]);
        let re = _mm512_sub_pd(_mm512_mul_pd(wk, wk), w2);
        // −Im Δ: the imaginary part of Δ̄, so that no negation is needed below.
        let minus_im = _mm512_mul_pd(minus_w, _mm512_set1_pd(beta[k]));
        let size2 = _mm512_fmadd_pd(re, re, _mm512_mul_pd(minus_im, minus_im));
        let limit = _mm512_mul_pd(tau_sqrt2, _mm512_set1_pd(problem.attach_weight[k]));
        let limit2 = _mm512_fmadd_pd(limit, limit, tiny);
        maybe |= _mm512_cmp_pd_mask::<_CMP_LE_OQ>(size2, limit2);
        let r = lane512::reciprocal(size2);
        lane512::store(out, (_mm512_mul_pd(re, r), _mm512_mul_pd(minus_im, r)));
    }
    if maybe == 0 {
        return [false; LANES];
    }
    // |Δ|₁ ≤ τ·‖k‖·Σφ², or Δ = 0 (as chassis::near_resonance).
    let zero = _mm512_setzero_pd();
    let mut resonant: __mmask8 = 0;
    for k in 0..n {
        let wk = problem.omega_modes[k];
        let re = _mm512_sub_pd(_mm512_set1_pd(wk * wk), w2);
        let im = _mm512_mul_pd(w, _mm512_set1_pd(beta[k]));
        let size1 = _mm512_add_pd(_mm512_abs_pd(re), _mm512_abs_pd(im));
        let limit = _mm512_mul_pd(tau, _mm512_set1_pd(problem.attach_weight[k]));
        resonant |= _mm512_cmp_pd_mask::<_CMP_LE_OQ>(size1, limit) | _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(size1, zero);
    }
    std::array::from_fn(|l| resonant & (1 << l) != 0)
}


/// The modal chassis load g of every lane into `ws.g`, and `u0 = Φ_a Δ⁻¹ g` into `ws.u0`
/// (`ws.inv` holds Δ⁻¹).
#[inline(always)]
pub(crate) fn chassis_load(problem: &Problem, input: &SweepInput<'_>, index: &impl Fn(usize) -> usize, ws: &mut LaneWorkspace) {
    let (n, m, n_loads) = (problem.n_modes(), problem.n_interface(), problem.n_loads());
    for l in 0..LANES {
        modal_load(problem, input.chassis_load_at(index(l), n_loads), &mut ws.load);
        for k in 0..n {
            ws.g[k].re[l] = ws.load[k].re;
            ws.g[k].im[l] = ws.load[k].im;
        }
    }
    ws.u0.iter_mut().for_each(|v| *v = Cv::ZERO);
    for k in 0..n {
        let y = ws.inv[k].mul(ws.g[k]);
        for row_a in 0..m {
            lane_loop();
            ws.u0[row_a].axpy(y, problem.phi_attach_rows[row_a * n + k]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problem::ModalDamping;
    use crate::solve::test_support::{random_problem, Lcg};
    use crate::C64;

    /// The vector kernel's near-resonance test flags exactly the lanes the scalar test does, and
    /// its Δ⁻¹ agrees, around the threshold (|Δ|₁ from 0 to twice the limit, exact resonances,
    /// with and without damping) and with frequencies scaled down to the subnormal range, where
    /// its first pass on |Δ|² must not miss what |Δ|₁ finds.
    #[test]
    fn vector_near_resonance_test_flags_what_the_scalar_one_does() {
        let mut rng = Lcg(11);
        let (mut flagged, mut compared) = (0, 0);
        for zeta in [0.0, 1e-3] {
            let (base, _) = random_problem(7, 40, 3, false, zeta);
            for s in [1.0, 1e-40, 1e-100, 1e-150, 1e-156, 1e-160] {
                let mut problem = base.clone();
                problem.omega_modes.iter_mut().for_each(|w| *w *= s);
                let ModalDamping::Diagonal(beta) = &base.damping else { unreachable!() };
                let beta: Vec<f64> = beta.iter().map(|b| b * s).collect();
                for trial in 0..400 {
                    let scale: V = std::array::from_fn(|_| rng.range(1e5, 1e7));
                    let omega: V = std::array::from_fn(|l| {
                        let k = (rng.uniform() * 40.0) as usize;
                        let wk = problem.omega_modes[k];
                        if trial % 7 == 0 {
                            return wk;
                        }
                        // ω_k² − ω² = x·τ‖k‖w_k·s², so |Δ|₁ ≈ |x| times mode k's limit (scaled with s²).
                        let limit = NEAR_RESONANCE * scale[l] * problem.attach_weight[k] * s * s;
                        (wk * wk - rng.range(-2.0, 2.0) * limit).max(0.0).sqrt()
                    });
                    let scale = lanes(|l| scale[l] * s * s);
                    let (mut fast, mut plain) = (vec![Cv::ZERO; 40], vec![Cv::ZERO; 40]);
                    let got = resonant_lanes(&problem, &beta, &omega, &scale, &mut fast);
                    let want = resonant_lanes_portable(&problem, &beta, &omega, &lanes(|l| NEAR_RESONANCE * scale[l]), &mut plain);
                    assert_eq!(got, want, "zeta {zeta}, s {s:e}, omega {omega:?}");
                    flagged += want.iter().filter(|&&r| r).count();
                    for (a, b) in fast.iter().zip(&plain) {
                        for l in (0..LANES).filter(|&l| !want[l]) {
                            let (x, y) = (C64::new(a.re[l], a.im[l]), C64::new(b.re[l], b.im[l]));
                            if y.norm().is_finite() && y.norm() < 1e300 {
                                assert!((x - y).norm() <= 1e-14 * y.norm(), "zeta {zeta}, s {s:e}: Δ⁻¹ {x} against {y}");
                                compared += 1;
                            }
                        }
                    }
                }
            }
        }
        // Both outcomes occurred often, and Δ⁻¹ was compared in most lanes.
        assert!(flagged > 1000 && compared > 100_000, "flagged {flagged}, compared {compared}");
    }

    /// The AVX-512 and AVX2 sums over the modes equal the portable loop (on CPUs that have
    /// them), for every block width and remainder.
    #[test]
    fn mode_sum_kernels_agree() {
        let n = 37;
        let mut rng = Lcg(9);
        let inv: Vec<Cv> = (0..n).map(|_| Cv { re: std::array::from_fn(|_| rng.range(-1.0, 1.0)), im: std::array::from_fn(|_| rng.range(-1.0, 1.0)) }).collect();
        for count in 1..=30_usize {
            let stride = count.div_ceil(8) * 8;
            let values: Vec<f64> = (0..n * stride).map(|i| if i % stride < count { rng.range(-2.0, 2.0) } else { 0.0 }).collect();
            let w = ModeProducts { values, count, stride };
            let mut expected = vec![Cv::ZERO; count];
            // The sums written out, independently of the kernels.
            for (p, e) in expected.iter_mut().enumerate() {
                for l in 0..LANES {
                    e.re[l] = (0..n).map(|k| w.values[k * stride + p] * inv[k].re[l]).sum();
                    e.im[l] = (0..n).map(|k| w.values[k * stride + p] * inv[k].im[l]).sum();
                }
            }
            let check = |got: &[Cv], what: &str| {
                for p in 0..count {
                    for l in 0..LANES {
                        assert!((got[p].re[l] - expected[p].re[l]).abs() < 1e-12, "{what}, {count} columns: column {p}");
                        assert!((got[p].im[l] - expected[p].im[l]).abs() < 1e-12, "{what}, {count} columns: column {p}");
                    }
                }
            };
            let mut got = vec![Cv::ZERO; count];
            mode_sums_portable(&w, n, &inv, &mut got);
            check(&got, "portable");
            #[cfg(target_arch = "x86_64")]
            {
                if std::is_x86_feature_detected!("avx512f") {
                    let mut got = vec![Cv::ZERO; count];
                    unsafe { mode_sums_avx512(&w, n, &inv, &mut got) };
                    check(&got, "avx512");
                }
                if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                    let mut got = vec![Cv::ZERO; count];
                    unsafe { mode_sums_avx2(&w, n, &inv, &mut got) };
                    check(&got, "avx2");
                }
            }
        }
    }
}
