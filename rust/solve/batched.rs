//! The interface elimination of [`super::interface`] for `LANES` frequencies at once.
//!
//! Each SIMD lane holds one frequency: complex numbers are stored as separate real and
//! imaginary lane arrays, so every step — Δ⁻¹, `H = Φ_a Δ⁻¹ Φ_aᵀ`, the (6 + 3Nm) interface
//! system and its LU with per-lane partial pivoting, the recovery of q and of the outputs — is
//! a sequence of lane-wise multiply-adds that LLVM turns into AVX-512 (or AVX2) instructions.
//! In this general form a batch with a mode near resonance in any lane, or a lane whose pivot
//! vanishes, is handed to the scalar kernel, which treats those cases exactly and names the
//! frequency on error (the compliance form, tried first, keeps such modes as unknowns).

use crate::coupling::modal_load;
use crate::error::Result;
use crate::kernels::dispatch;
use crate::mount::MountProperties;
use crate::problem::{ModalDamping, ModeProducts, Problem, SweepInput};
use crate::solve::chassis::NEAR_RESONANCE;
use crate::solve::{compliance, interface, ChunkOut};
use crate::C64;

/// Frequencies per batch: one AVX-512 register of f64 (two AVX2 registers).
pub const LANES: usize = 8;
pub(crate) type V = [f64; LANES];

/// A complex number per lane.
#[derive(Clone, Copy, Default)]
#[repr(C, align(64))]
pub(crate) struct Cv {
    pub(crate) re: V,
    pub(crate) im: V,
}

pub(crate) const Z: Cv = Cv { re: [0.0; LANES], im: [0.0; LANES] };

#[inline(always)]
pub(crate) fn lanes(f: impl Fn(usize) -> f64) -> V {
    let mut v = [0.0; LANES];
    for (l, x) in v.iter_mut().enumerate() {
        *x = f(l);
    }
    v
}

impl Cv {
    #[inline(always)]
    pub(crate) fn from_fn(f: impl Fn(usize) -> C64) -> Cv {
        let mut c = Z;
        for l in 0..LANES {
            let z = f(l);
            c.re[l] = z.re;
            c.im[l] = z.im;
        }
        c
    }

    #[inline(always)]
    pub(crate) fn lane(&self, l: usize) -> C64 {
        C64::new(self.re[l], self.im[l])
    }

    #[inline(always)]
    pub(crate) fn mul(self, b: Cv) -> Cv {
        Cv {
            re: lanes(|l| self.re[l] * b.re[l] - self.im[l] * b.im[l]),
            im: lanes(|l| self.re[l] * b.im[l] + self.im[l] * b.re[l]),
        }
    }

    /// `self += a·b`
    #[inline(always)]
    pub(crate) fn fma(&mut self, a: Cv, b: Cv) {
        for l in 0..LANES {
            self.re[l] += a.re[l] * b.re[l] - a.im[l] * b.im[l];
            self.im[l] += a.re[l] * b.im[l] + a.im[l] * b.re[l];
        }
    }

    /// `self −= a·b`
    #[inline(always)]
    pub(crate) fn fms(&mut self, a: Cv, b: Cv) {
        for l in 0..LANES {
            self.re[l] -= a.re[l] * b.re[l] - a.im[l] * b.im[l];
            self.im[l] -= a.re[l] * b.im[l] + a.im[l] * b.re[l];
        }
    }

    /// `self += a·x` for a real scalar x.
    #[inline(always)]
    pub(crate) fn axpy(&mut self, a: Cv, x: f64) {
        for l in 0..LANES {
            self.re[l] += a.re[l] * x;
            self.im[l] += a.im[l] * x;
        }
    }

    /// 1/z per lane. With AVX-512 without a division (see [`lane512::inverse`]): NaN where |z|²
    /// is 0 or overflows (a division gives 0 for the latter); the callers' checks of the pivots
    /// and of the results' finiteness send such lanes to the slower paths.
    #[inline(always)]
    pub(crate) fn inv(self) -> Cv {
        #[cfg(target_arch = "x86_64")]
        if crate::kernels::avx512() {
            // SAFETY: avx512() only reports features the CPU has.
            return unsafe { lane512::inv(&self) };
        }
        let d = lanes(|l| 1.0 / (self.re[l] * self.re[l] + self.im[l] * self.im[l]));
        Cv { re: lanes(|l| self.re[l] * d[l]), im: lanes(|l| -self.im[l] * d[l]) }
    }

    #[inline(always)]
    pub(crate) fn neg(self) -> Cv {
        Cv { re: lanes(|l| -self.re[l]), im: lanes(|l| -self.im[l]) }
    }

    #[inline(always)]
    pub(crate) fn norm1(&self) -> V {
        lanes(|l| self.re[l].abs() + self.im[l].abs())
    }

    /// Lane-wise `if mask { a } else { b }`.
    #[inline(always)]
    pub(crate) fn select(mask: &[bool; LANES], a: Cv, b: Cv) -> Cv {
        Cv {
            re: lanes(|l| if mask[l] { a.re[l] } else { b.re[l] }),
            im: lanes(|l| if mask[l] { a.im[l] } else { b.im[l] }),
        }
    }
}

/// A lane complex number as two AVX-512 registers, and the complex operations the hand-written
/// kernels share (fused multiply-adds; the formulas of [`Cv::mul`], [`Cv::fma`], [`Cv::fms`]).
#[cfg(target_arch = "x86_64")]
pub(crate) mod lane512 {
    use super::Cv;
    use core::arch::x86_64::*;

    /// (Re over the 8 lanes, Im over the 8 lanes).
    pub(crate) type C = (__m512d, __m512d);

    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(crate) unsafe fn load(z: &Cv) -> C {
        (_mm512_loadu_pd(z.re.as_ptr()), _mm512_loadu_pd(z.im.as_ptr()))
    }

    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(crate) unsafe fn store(z: &mut Cv, (re, im): C) {
        _mm512_storeu_pd(z.re.as_mut_ptr(), re);
        _mm512_storeu_pd(z.im.as_mut_ptr(), im);
    }

    /// a·b
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(crate) unsafe fn mul((a_re, a_im): C, (b_re, b_im): C) -> C {
        (_mm512_fmsub_pd(a_re, b_re, _mm512_mul_pd(a_im, b_im)), _mm512_fmadd_pd(a_re, b_im, _mm512_mul_pd(a_im, b_re)))
    }

    /// x + a·b
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(crate) unsafe fn add_mul((x_re, x_im): C, (a_re, a_im): C, (b_re, b_im): C) -> C {
        (_mm512_fnmadd_pd(a_im, b_im, _mm512_fmadd_pd(a_re, b_re, x_re)), _mm512_fmadd_pd(a_im, b_re, _mm512_fmadd_pd(a_re, b_im, x_im)))
    }

    /// 1/z = z̄ / |z|², the reciprocal of |z|² from the 14-bit estimate refined by two Newton
    /// steps (relative error ≈ 2⁻⁵⁶ before rounding, within an ulp or two of the division)
    /// instead of a division, whose throughput is 16 cycles per register (Δ⁻¹ has one per mode,
    /// a batch of the compliance form ~24 more). NaN where |z|² is 0 or infinite (or 1/|z|²
    /// overflows).
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(crate) unsafe fn inverse((re, im): C) -> C {
        let r = reciprocal(_mm512_fmadd_pd(re, re, _mm512_mul_pd(im, im)));
        (_mm512_mul_pd(re, r), _mm512_mul_pd(_mm512_sub_pd(_mm512_setzero_pd(), im), r))
    }

    /// 1/d of [`inverse`]: the 14-bit estimate and two Newton steps.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(crate) unsafe fn reciprocal(d: __m512d) -> __m512d {
        let one = _mm512_set1_pd(1.0);
        let mut r = _mm512_rcp14_pd(d);
        for _ in 0..2 {
            // r ← r + r(1 − d r)
            r = _mm512_fmadd_pd(r, _mm512_fnmadd_pd(d, r, one), r);
        }
        r
    }

    /// [`inverse`] of a lane complex in memory.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(crate) unsafe fn inv(z: &Cv) -> Cv {
        let mut out = super::Z;
        store(&mut out, inverse(load(z)));
        out
    }

    /// x − a·b
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(crate) unsafe fn sub_mul((x_re, x_im): C, (a_re, a_im): C, (b_re, b_im): C) -> C {
        (_mm512_fnmadd_pd(a_re, b_re, _mm512_fmadd_pd(a_im, b_im, x_re)), _mm512_fnmadd_pd(a_re, b_im, _mm512_fnmadd_pd(a_im, b_re, x_im)))
    }
}

/// Whether every lane of `v` is > 0 and finite (NaN fails): a branch-free reduction, which
/// LLVM turns into one vector compare, where a short-circuiting `any` is a branch per lane.
#[inline(always)]
pub(crate) fn all_positive_finite(v: &V) -> bool {
    v.iter().fold(true, |ok, &x| ok & (x > 0.0) & (x < f64::INFINITY))
}

/// Whether every lane of `v` is > `floor` (NaN fails), branch-free as [`all_positive_finite`].
#[inline(always)]
pub(crate) fn all_above(v: &V, floor: f64) -> bool {
    v.iter().fold(true, |ok, &x| ok & (x > floor))
}

/// Whether `a[l] ≤ b[l]` in every lane (NaN fails), branch-free as [`all_positive_finite`].
#[inline(always)]
pub(crate) fn all_at_most(a: &V, b: &V) -> bool {
    a.iter().zip(b).fold(true, |ok, (&x, &y)| ok & (x <= y))
}

/// Called at the top of a loop over lane structs (modes, rows, columns): LLVM unrolls the loops
/// over the lanes first and would then vectorise such a loop across its iterations, with gathers
/// and scatters over 128-byte strides. An empty `black_box` keeps it from vectorising that loop,
/// so the SLP vectoriser packs the lanes instead (measured: the 6 × 6 product of the compliance
/// form 508 → 310 cycles per frequency, the Δ⁻¹ loop 450 → 357).
#[inline(always)]
pub(crate) fn lane_loop() {
    std::hint::black_box(());
}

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
    match crate::kernels::simd_level() {
        // SAFETY: simd_level() only reports features the CPU has; the slices were checked above.
        crate::kernels::SimdLevel::Avx512 => return unsafe { mode_sums_avx512(w, n, inv, h) },
        crate::kernels::SimdLevel::Avx2 => return unsafe { mode_sums_avx2(w, n, inv, h) },
        crate::kernels::SimdLevel::Baseline => {}
    }
    mode_sums_portable(w, n, inv, h);
}

#[inline(always)]
fn mode_sums_portable(w: &ModeProducts, n: usize, inv: &[Cv], h: &mut [Cv]) {
    h[..w.count].iter_mut().for_each(|v| *v = Z);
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

/// Same threshold as the scalar LU: below it the lane goes to the scalar path.
const RELATIVE_PIVOT_TOLERANCE: f64 = 1e-13;

/// Solves the lane systems `A X = B` in place (`a` row-major `size × size`, `b` row-major
/// `size × nrhs`), partial pivoting per lane scaled by the row magnitude. `false` if any lane
/// has a negligible pivot.
#[inline(always)]
pub(crate) fn lu_solve(a: &mut [Cv], b: &mut [Cv], size: usize, nrhs: usize, inv_scale: &mut [V]) -> bool {
    for i in 0..size {
        let mut s: V = [0.0; LANES];
        for j in 0..size {
            let m = a[i * size + j].norm1();
            for l in 0..LANES {
                // Not f64::max: its NaN handling defeats vectorisation; NaN is caught below.
                s[l] = if m[l] > s[l] { m[l] } else { s[l] };
            }
        }
        if !all_positive_finite(&s) || a[i * size..(i + 1) * size].iter().any(|z| z.norm1().iter().any(|v| v.is_nan())) {
            return false;
        }
        inv_scale[i] = lanes(|l| 1.0 / s[l]);
    }
    for k in 0..size {
        let mut best = lanes(|l| a[k * size + k].norm1()[l] * inv_scale[k][l]);
        let mut best_row = [k; LANES];
        for i in k + 1..size {
            let r = a[i * size + k].norm1();
            for l in 0..LANES {
                let ratio = r[l] * inv_scale[i][l];
                if ratio > best[l] {
                    best[l] = ratio;
                    best_row[l] = i;
                }
            }
        }
        if !all_above(&best, RELATIVE_PIVOT_TOLERANCE) {
            return false;
        }
        // Per-lane row swaps, only for the rows some lane picked.
        for i in k + 1..size {
            let mask = best_row.map(|r| r == i);
            if !mask.iter().any(|&m| m) {
                continue;
            }
            for j in k..size {
                let (x, y) = (a[k * size + j], a[i * size + j]);
                a[k * size + j] = Cv::select(&mask, y, x);
                a[i * size + j] = Cv::select(&mask, x, y);
            }
            for r in 0..nrhs {
                let (x, y) = (b[k * nrhs + r], b[i * nrhs + r]);
                b[k * nrhs + r] = Cv::select(&mask, y, x);
                b[i * nrhs + r] = Cv::select(&mask, x, y);
            }
            let (x, y) = (inv_scale[k], inv_scale[i]);
            inv_scale[k] = lanes(|l| if mask[l] { y[l] } else { x[l] });
            inv_scale[i] = lanes(|l| if mask[l] { x[l] } else { y[l] });
        }
        let inv_pivot = a[k * size + k].inv();
        let (upper, lower) = a.split_at_mut((k + 1) * size);
        let pivot_tail = &upper[k * size + k + 1..(k + 1) * size];
        let (b_upper, b_lower) = b.split_at_mut((k + 1) * nrhs);
        let bk = &b_upper[k * nrhs..(k + 1) * nrhs];
        for (row, bi) in lower.chunks_exact_mut(size).zip(b_lower.chunks_exact_mut(nrhs)) {
            let f = row[k].mul(inv_pivot);
            for (cell, &akj) in row[k + 1..].iter_mut().zip(pivot_tail) {
                cell.fms(f, akj);
            }
            for (x, &y) in bi.iter_mut().zip(bk) {
                x.fms(f, y);
            }
        }
    }
    for i in (0..size).rev() {
        let inv_diag = a[i * size + i].inv();
        for r in 0..nrhs {
            let mut s = b[i * nrhs + r];
            for j in i + 1..size {
                s.fms(a[i * size + j], b[j * nrhs + r]);
            }
            b[i * nrhs + r] = s.mul(inv_diag);
        }
    }
    true
}

/// The mount blocks of a batch, lane vectors: per mount k_i (3×3) and T_iᵀ k_i (6×3); K^p.
pub(crate) struct LaneMounts {
    pub(crate) kk: Vec<[[Cv; 3]; 3]>,
    pub(crate) kpc: Vec<[[Cv; 3]; 6]>,
    pub(crate) kp: [[Cv; 6]; 6],
}

impl LaneMounts {
    pub(crate) fn new(n_mounts: usize) -> Self {
        Self { kk: vec![[[Z; 3]; 3]; n_mounts], kpc: vec![[[Z; 3]; 6]; n_mounts], kp: [[Z; 6]; 6] }
    }
}

/// Buffers reused across the batches of a chunk (this path's and [`compliance`]'s).
pub(crate) struct Workspace {
    pub(crate) mounts: LaneMounts,
    pub(crate) inv: Vec<Cv>,
    pub(crate) h: Vec<Cv>,
    pub(crate) g: Vec<Cv>,
    /// `u0 = Φ_a Δ⁻¹ g`, the interface motion the chassis load alone would give (3Nm).
    pub(crate) u0: Vec<Cv>,
    pub(crate) t: Vec<Cv>,
    pub(crate) a: Vec<Cv>,
    pub(crate) b: Vec<Cv>,
    pub(crate) inv_scale: Vec<V>,
    pub(crate) load: Vec<C64>,
    pub(crate) forces: Vec<Cv>,
    pub(crate) outputs: Vec<Cv>,
    /// `Φ_o Δ⁻¹ Φ_aᵀ` (k × 3Nm), when the modal coordinates are not returned and k is small.
    pub(crate) output_receptance: Vec<Cv>,
    pub(crate) compliance: compliance::Workspace,
    /// The scalar kernel's buffers, for the frequencies next to a resonance (made on first use).
    pub(crate) scalar: Option<interface::Workspace>,
    /// The sizes it was made for ([`Workspace::sizes`]).
    sizes: [usize; 7],
}

/// The largest workspace a thread keeps after a sweep (about 40 000 modes with one load case,
/// 16 000 with six): a kept one is held for the thread's lifetime, so a basis of very many
/// modes gives its memory back instead.
const KEPT_WORKSPACE_BYTES: usize = 16 << 20;

thread_local! {
    /// The workspace of this thread's last sweep job, for its next job of the same sizes: rayon
    /// runs a sweep as several jobs per thread, each made its own workspace, and making them cost
    /// 7-8 % of a 2000-frequency sweep at n = 105 (~100 KB each). Kept for the thread's
    /// lifetime: one workspace per thread of rayon's pool (~2.5 MB at n = 2000 with 6 cases, at
    /// most [`KEPT_WORKSPACE_BYTES`]).
    static SPARE: std::cell::RefCell<Option<Workspace>> = const { std::cell::RefCell::new(None) };
}

#[cfg(test)]
thread_local! {
    /// Workspaces made on this thread (tests check the reuse).
    pub(crate) static MADE: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

impl Workspace {
    /// Buffers for `problem` with `cases` load cases (zeroed once; every batch overwrites what
    /// it reads).
    pub(crate) fn new(problem: &Problem, cases: usize) -> Self {
        let (n, m, np) = (problem.n_modes(), problem.n_interface(), problem.pairs.count);
        let size = 6 + m;
        #[cfg(test)]
        MADE.with(|made| made.set(made.get() + 1));
        Workspace {
            sizes: Self::sizes(problem, cases),
            mounts: LaneMounts::new(problem.n_mounts()),
            inv: vec![Z; n],
            h: vec![Z; np],
            g: vec![Z; n],
            u0: vec![Z; m],
            t: vec![Z; n * cases],
            a: vec![Z; size * size],
            b: vec![Z; size * cases],
            inv_scale: vec![[0.0; LANES]; size],
            load: vec![C64::default(); n],
            forces: vec![Z; m * cases],
            outputs: vec![Z; problem.n_outputs() * cases],
            output_receptance: vec![Z; problem.output_pairs.count],
            compliance: compliance::Workspace::new(problem, cases),
            scalar: None,
        }
    }

    /// The bytes of the buffers that grow with the problem (the mode-length ones dominate).
    fn bytes(&self) -> usize {
        let lanes = [&self.inv, &self.h, &self.g, &self.u0, &self.t, &self.a, &self.b, &self.forces, &self.outputs, &self.output_receptance];
        lanes.iter().map(|v| v.len()).sum::<usize>() * std::mem::size_of::<Cv>() + self.load.len() * std::mem::size_of::<C64>()
    }

    /// Everything the buffer lengths (this one's, the compliance form's and the scalar kernel's)
    /// depend on. Nothing else of the problem is kept: every batch overwrites what it reads.
    fn sizes(problem: &Problem, cases: usize) -> [usize; 7] {
        [problem.n_modes(), problem.n_mounts(), problem.pairs.count, problem.n_outputs(), problem.output_pairs.count, problem.n_loads(), cases]
    }

    /// This thread's kept workspace if it fits `problem` and `cases`, else a new one.
    pub(crate) fn reuse_or_new(problem: &Problem, cases: usize) -> Self {
        let sizes = Self::sizes(problem, cases);
        // try_borrow_mut: a workspace in use higher up this thread's stack is simply not shared.
        let spare = SPARE.with(|spare| spare.try_borrow_mut().ok().and_then(|mut s| s.take_if(|ws| ws.sizes == sizes)));
        spare.unwrap_or_else(|| Self::new(problem, cases))
    }

    /// Keeps this workspace for this thread's next job ([`Workspace::reuse_or_new`]), unless it
    /// is larger than [`KEPT_WORKSPACE_BYTES`].
    pub(crate) fn keep_for_next_job(self) {
        if self.bytes() > KEPT_WORKSPACE_BYTES {
            return;
        }
        // During thread teardown the slot may be gone: the workspace is then dropped.
        let _ = SPARE.try_with(|spare| {
            if let Ok(mut slot) = spare.try_borrow_mut() {
                *slot = Some(self);
            }
        });
    }
}

dispatch!(pub(crate) fn solve_chunk(problem: &Problem, input: &SweepInput<'_>, chunk: &mut ChunkOut<'_>, try_compliance: bool, ws: &mut Option<Workspace>) -> Result<()> => solve_chunk_body);

/// Solves a chunk of frequencies; `ws` is the workspace of the calling thread, made on its
/// first chunk and reused for the next (the sweep's threads each solve several chunks).
#[inline(always)]
fn solve_chunk_body(problem: &Problem, input: &SweepInput<'_>, chunk: &mut ChunkOut<'_>, try_compliance: bool, ws: &mut Option<Workspace>) -> Result<()> {
    let ModalDamping::Diagonal(beta) = &problem.damping else {
        return Err(crate::error::invalid("interface elimination needs a diagonal modal damping matrix"));
    };
    let ws = ws.get_or_insert_with(|| Workspace::reuse_or_new(problem, input.cases));
    let mut first = 0;
    while first < chunk.len {
        let count = LANES.min(chunk.len - first);
        // The compliance form first; the general form for what it declines (a mount without
        // stiffness, a pivot that would grow); the scalar kernel for resonances and the rest.
        let outcome = if try_compliance { compliance::solve_batch(problem, beta, input, chunk, first, count, ws) } else { compliance::Batch::General };
        match outcome {
            compliance::Batch::Solved { resonant } => {
                // The lanes near a resonance were solved as copies of another lane; the scalar
                // kernel overwrites them with their own solution.
                for l in (0..count).filter(|&l| resonant[l]) {
                    solve_scalar(problem, input, chunk, first + l, 1, &mut ws.scalar)?;
                }
            }
            compliance::Batch::General => {
                if !solve_batch(problem, beta, input, chunk, first, count, ws) {
                    solve_scalar(problem, input, chunk, first, count, &mut ws.scalar)?;
                }
            }
            compliance::Batch::Scalar => solve_scalar(problem, input, chunk, first, count, &mut ws.scalar)?,
        }
        first += count;
    }
    Ok(())
}

/// Frequencies `first .. first + count` of the chunk by the scalar kernel, which treats modes
/// near resonance and vanishing pivots exactly, and names the frequency on error; `scalar` is
/// its workspace, kept for the next such frequency.
fn solve_scalar(problem: &Problem, input: &SweepInput<'_>, chunk: &mut ChunkOut<'_>, first: usize, count: usize, scalar: &mut Option<interface::Workspace>) -> Result<()> {
    let cases = input.cases;
    let q = if chunk.modal.is_empty() { 0 } else { problem.n_modes() * cases };
    let (p, k, f) = (6 * cases, problem.n_outputs() * cases, problem.n_interface() * cases);
    let mut sub = ChunkOut {
        start: chunk.start + first,
        len: count,
        powertrain: &mut chunk.powertrain[p * first..p * (first + count)],
        modal: &mut chunk.modal[q * first..q * (first + count)],
        outputs: &mut chunk.outputs[k * first..k * (first + count)],
        forces: &mut chunk.forces[f * first..f * (first + count)],
        converged: &mut [],
        terms: &mut [],
    };
    interface::solve_chunk(problem, input, &mut sub, scalar.get_or_insert_with(|| interface::Workspace::new(problem)))
}

/// The mount blocks of eqs. 8, 10, 17 for every lane, into `ws` (k_i, T_iᵀ k_i, K^p)
/// (`T_i = [I | −S_i]` with `S_i θ = r_i × θ`, so `T_iᵀ k = [k; S k]` and
/// `K^p = Σ [[k, −k S], [S k, −S k S]]`); returns the largest ‖k_i‖ per lane.
#[inline(always)]
pub(crate) fn mount_blocks(problem: &Problem, input: &SweepInput<'_>, index: &impl Fn(usize) -> usize, omega: &V, ws: &mut LaneMounts) -> V {
    let nm = problem.n_mounts();
    let mut scale: V = [0.0; LANES];
    ws.kp = [[Z; 6]; 6];
    for (i, geo) in problem.mounts.iter().enumerate() {
        let props: [_; LANES] = std::array::from_fn(|l| input.mount_properties_at(index(l), nm)[i]);
        let mut k = [[Z; 3]; 3];
        for d in 0..3 {
            // k(1 + jη) + jωc along local axis d, times a_d a_dᵀ.
            let local = local_stiffness(&props, omega, d);
            let axis = geo.axes.column(d);
            for r in 0..3 {
                for c in 0..3 {
                    k[r][c].axpy(local, axis[r] * axis[c]);
                }
            }
        }
        let o = geo.offset;
        let skew = [[0.0, -o.z, o.y], [o.z, 0.0, -o.x], [-o.y, o.x, 0.0]];
        // S k and k S.
        let mut sk = [[Z; 3]; 3];
        let mut ks = [[Z; 3]; 3];
        for r in 0..3 {
            for c in 0..3 {
                for e in 0..3 {
                    if skew[r][e] != 0.0 {
                        sk[r][c].axpy(k[e][c], skew[r][e]);
                    }
                    if skew[e][c] != 0.0 {
                        ks[r][c].axpy(k[r][e], skew[e][c]);
                    }
                }
            }
        }
        for r in 0..3 {
            for c in 0..3 {
                ws.kpc[i][r][c] = k[r][c];
                ws.kpc[i][3 + r][c] = sk[r][c];
                ws.kp[r][c].axpy(k[r][c], 1.0);
                ws.kp[r][3 + c].axpy(ks[r][c], -1.0);
                ws.kp[3 + r][c].axpy(sk[r][c], 1.0);
                for e in 0..3 {
                    if skew[e][c] != 0.0 {
                        ws.kp[3 + r][3 + c].axpy(sk[r][e], -skew[e][c]);
                    }
                }
            }
        }
        let mut norm2: V = [0.0; LANES];
        for row in &k {
            for z in row {
                for l in 0..LANES {
                    norm2[l] += z.re[l] * z.re[l] + z.im[l] * z.im[l];
                }
            }
        }
        for l in 0..LANES {
            scale[l] = scale[l].max(norm2[l].sqrt());
        }
        ws.kk[i] = k;
    }
    scale
}

/// The complex stiffness `k(1 + jη) + jωc` of one mount along its local axis d, every lane.
#[inline(always)]
pub(crate) fn local_stiffness(props: &[MountProperties; LANES], omega: &V, d: usize) -> Cv {
    Cv {
        re: lanes(|l| props[l].stiffness[d]),
        im: lanes(|l| props[l].stiffness[d] * props[l].loss_factor + omega[l] * props[l].damping[d]),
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
    if crate::kernels::avx512() {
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

/// Added to the squared limits of the first pass of [`resonant_lanes_avx512`]: far above the
/// subnormals (so that its factor 2 covers the rounding), far below any physical limit.
#[cfg(target_arch = "x86_64")]
const TINY_LIMIT2: f64 = 1e-250;

/// The (6 + 3Nm) interface system of every lane into `a` (row-major):
/// `[[K^p − ω² M^p, −K̂^pc], [−H K̂^cp, I + H K̂^cc]]`, H from its packed pairs.
#[inline(always)]
pub(crate) fn assemble_system(problem: &Problem, w2: &V, h: &[Cv], mounts: &LaneMounts, a: &mut [Cv]) {
    // Mount blocks as lane vectors.
    let (m, nm) = (problem.n_interface(), problem.n_mounts());
    let size = 6 + m;
    let mass = &problem.mass_matrix;
    // Every cell of the system is assigned below (no zeroing pass).
    for r in 0..6 {
        for c in 0..6 {
            let mut v = mounts.kp[r][c];
            let mrc = mass[(r, c)];
            if mrc != 0.0 {
                for l in 0..LANES {
                    v.re[l] -= w2[l] * mrc;
                }
            }
            a[r * size + c] = v;
        }
    }
    let (kk, kpc) = (&mounts.kk, &mounts.kpc);
    for i in 0..nm {
        for r in 0..6 {
            for d in 0..3 {
                a[r * size + 6 + 3 * i + d] = kpc[i][r][d].neg();
            }
        }
    }
    // Interface rows: [−H K̂^cp | I + H K̂^cc]; H symmetric from the packed pairs.
    let pair = |x: usize, y: usize| {
        let (lo, hi) = if x <= y { (x, y) } else { (y, x) };
        lo * m - lo * (lo + 1) / 2 + hi
    };
    // With hw_i = (H K̂^cc)[a, block i], the row of −H K̂^cp is Σ_i −hw_i T_i = [−Σ hw_i | Σ hw_i S_i].
    for row_a in 0..m {
        let row = 6 + row_a;
        let mut translation = [Z; 3];
        let mut rotation = [Z; 3];
        for (i, geo) in problem.mounts.iter().enumerate() {
            let hb = [h[pair(row_a, 3 * i)], h[pair(row_a, 3 * i + 1)], h[pair(row_a, 3 * i + 2)]];
            let mut hw = [Z; 3];
            for d in 0..3 {
                for e in 0..3 {
                    hw[d].fma(hb[e], kk[i][e][d]);
                }
                a[row * size + 6 + 3 * i + d] = hw[d];
            }
            let o = geo.offset;
            for d in 0..3 {
                translation[d].axpy(hw[d], -1.0);
            }
            // hw S with S θ = o × θ.
            rotation[0].axpy(hw[1], o.z);
            rotation[0].axpy(hw[2], -o.y);
            rotation[1].axpy(hw[0], -o.z);
            rotation[1].axpy(hw[2], o.x);
            rotation[2].axpy(hw[0], o.y);
            rotation[2].axpy(hw[1], -o.x);
        }
        for c in 0..3 {
            a[row * size + c] = translation[c];
            a[row * size + 3 + c] = rotation[c];
        }
        for l in 0..LANES {
            a[row * size + 6 + row_a].re[l] += 1.0;
        }
    }
}

/// The modal chassis load g of every lane into `ws.g`, and `u0 = Φ_a Δ⁻¹ g` into `ws.u0`
/// (`ws.inv` holds Δ⁻¹).
#[inline(always)]
pub(crate) fn chassis_load(problem: &Problem, input: &SweepInput<'_>, index: &impl Fn(usize) -> usize, ws: &mut Workspace) {
    let (n, m, n_loads) = (problem.n_modes(), problem.n_interface(), problem.n_loads());
    for l in 0..LANES {
        modal_load(problem, input.chassis_load_at(index(l), n_loads), &mut ws.load);
        for k in 0..n {
            ws.g[k].re[l] = ws.load[k].re;
            ws.g[k].im[l] = ws.load[k].im;
        }
    }
    ws.u0.iter_mut().for_each(|v| *v = Z);
    for k in 0..n {
        let y = ws.inv[k].mul(ws.g[k]);
        for row_a in 0..m {
            lane_loop();
            ws.u0[row_a].axpy(y, problem.phi_attach_rows[row_a * n + k]);
        }
    }
}

/// Solves frequencies `first .. first + count` of the chunk (count ≤ LANES; the spare lanes
/// repeat the last frequency). `false` when the batch needs the scalar path, which then
/// overwrites whatever rows of the batch this wrote.
#[inline(always)]
fn solve_batch(problem: &Problem, beta: &[f64], input: &SweepInput<'_>, chunk: &mut ChunkOut<'_>, first: usize, count: usize, ws: &mut Workspace) -> bool {
    let m = problem.n_interface();
    let (n_loads, nm) = (problem.n_loads(), problem.n_mounts());
    let size = 6 + m;
    let cases = input.cases;
    let indices: [usize; LANES] = std::array::from_fn(|l| chunk.start + first + l.min(count - 1));
    let index = |l: usize| indices[l];
    let omega = lanes(|l| input.omega(indices[l]));
    let scale = mount_blocks(problem, input, &index, &omega, &mut ws.mounts);

    let w2 = lanes(|l| omega[l] * omega[l]);
    if !inverse_impedances(problem, beta, &omega, &scale, &mut ws.inv) {
        return false;
    }

    // H = Φ_a Δ⁻¹ Φ_aᵀ (packed pairs): the O(n (3Nm)²) heart of the method.
    pair_sums(problem, &ws.inv, &mut ws.h);
    if n_loads > 0 {
        // check_input allows a chassis load with one load case only.
        chassis_load(problem, input, &index, ws);
    }

    assemble_system(problem, &w2, &ws.h, &ws.mounts, &mut ws.a);
    let (kk, kpc) = (&ws.mounts.kk, &ws.mounts.kpc);
    let a = &mut ws.a;

    // Right-hand sides [F^p; Φ_a Δ⁻¹ g] (6 + 3Nm) × cases, and the modal load g (one case).
    let b = &mut ws.b;
    for r in 0..6 {
        for c in 0..cases {
            b[r * cases + c] = Cv::from_fn(|l| input.powertrain_load_at(index(l))[r * cases + c]);
        }
    }
    b[6 * cases..size * cases].iter_mut().for_each(|v| *v = Z);
    if n_loads > 0 {
        b[6..size].copy_from_slice(&ws.u0);
    }
    // One load case is the common case: a constant right-hand-side count lets the solve unroll.
    let solved = if cases == 1 { lu_solve(a, b, size, 1, &mut ws.inv_scale) } else { lu_solve(a, b, size, cases, &mut ws.inv_scale) };
    if !solved {
        return false;
    }

    // Forces on the chassis −f = K̂^cp Q − K̂^cc u, per mount, load case and lane.
    let forces = &mut ws.forces;
    for i in 0..nm {
        for d in 0..3 {
            for c in 0..cases {
                let mut f = Z;
                for r in 0..6 {
                    f.fma(kpc[i][r][d], b[r * cases + c]);
                }
                for e in 0..3 {
                    f.fms(kk[i][d][e], b[(6 + 3 * i + e) * cases + c]);
                }
                forces[(3 * i + d) * cases + c] = f;
            }
        }
    }
    finish_batch(problem, chunk, first, count, cases, ws, None)
}

/// From the powertrain motion (`ws.b`, 6 × cases) and the mount forces on the chassis
/// (`ws.forces`, 3Nm × cases) of a batch: the modal coordinates and outputs, the finiteness
/// check, and the write-back of every lane. With `border`, the modes near resonance it lists
/// were solved for with the system (their Δ⁻¹ is zero in `ws.inv`): their q comes from it.
/// `false` if a lane is not finite; only the modal rows may have been written then, and the
/// caller's fallback solves the batch again over them.
#[inline(always)]
pub(crate) fn finish_batch(problem: &Problem, chunk: &mut ChunkOut<'_>, first: usize, count: usize, cases: usize, ws: &mut Workspace, border: Option<&compliance::Border>) -> bool {
    let (n, m, n_loads) = (problem.n_modes(), problem.n_interface(), problem.n_loads());
    let b = &ws.b;
    let forces = &ws.forces;
    let outputs = &mut ws.outputs;
    let k_out = problem.n_outputs();
    let with_modal = !chunk.modal.is_empty();
    // Outputs only: Φ_o q = (Φ_o Δ⁻¹ Φ_aᵀ)(−f), the k × 3Nm receptance formed once for all the
    // load cases by the pair-sum kernel (k·3Nm sums over the modes, FMAs in registers), when that
    // costs less than q itself (3Nm·n AXPYs per case through memory, then k·n).
    let receptance_route = !with_modal && n_loads == 0 && problem.output_pairs.count == k_out * m && k_out * m <= 2 * cases * (m + k_out);
    // With AVX-512, one case's q is written to the output as it is formed (see the kernel).
    let fused_modal = with_modal && cases == 1 && crate::kernels::avx512();
    let mut modal_check: V = [0.0; LANES];
    if receptance_route {
        let receptance = &mut ws.output_receptance;
        mode_sums(&problem.output_pairs, &ws.inv, receptance);
        for r in 0..k_out {
            for c in 0..cases {
                let mut y = Z;
                for row_a in 0..m {
                    lane_loop();
                    y.fma(receptance[r * m + row_a], forces[row_a * cases + c]);
                }
                outputs[r * cases + c] = y;
            }
        }
        if let Some(border) = border {
            add_border_outputs(problem, border, cases, outputs);
        }
    } else if fused_modal {
        #[cfg(target_arch = "x86_64")]
        {
            let rows = &mut chunk.modal[first * n..(first + count) * n];
            // SAFETY: fused_modal only when simd_level() reports AVX-512; bounds are checked inside.
            modal_check = unsafe { recover_modal_avx512(problem, forces, (n_loads > 0).then_some(&ws.g[..]), &ws.inv, outputs, rows, count) };
            if let Some(border) = border {
                // One load case: q of the bordered modes into their rows (the kernel wrote 0).
                for (modes, q) in border.modes[..border.count].iter().zip(&border.q) {
                    for l in 0..count {
                        if modes[l] != usize::MAX {
                            rows[l * n + modes[l]] = q.lane(l);
                            modal_check[l] += q.re[l] + q.im[l];
                        }
                    }
                }
                add_border_outputs(problem, border, cases, outputs);
            }
        }
    } else {
        // q = Δ⁻¹ (g + Φ_aᵀ(−f)), then the outputs Φ_o q.
        for k in 0..n {
            for c in 0..cases {
                let mut t = if n_loads > 0 { ws.g[k] } else { Z };
                for row_a in 0..m {
                    lane_loop();
                    t.axpy(forces[row_a * cases + c], problem.phi_attach_rows[row_a * n + k]);
                }
                ws.t[k * cases + c] = ws.inv[k].mul(t);
            }
        }
        if let Some(border) = border {
            for (j, modes) in border.modes[..border.count].iter().enumerate() {
                for c in 0..cases {
                    let q = &border.q[j * cases + c];
                    for l in 0..LANES {
                        if modes[l] != usize::MAX {
                            ws.t[modes[l] * cases + c].re[l] = q.re[l];
                            ws.t[modes[l] * cases + c].im[l] = q.im[l];
                        }
                    }
                }
            }
        }
        let q = &ws.t;
        for r in 0..k_out {
            let phi = &problem.phi_output_rows[r * n..(r + 1) * n];
            for c in 0..cases {
                let mut y = Z;
                for k in 0..n {
                    lane_loop();
                    y.axpy(q[k * cases + c], phi[k]);
                }
                outputs[r * cases + c] = y;
            }
        }
    }
    let q: &[Cv] = if with_modal && !fused_modal { &ws.t } else { &[] };
    // Overflow or NaN anywhere in a lane shows in the lane's sum of everything it returns.
    let mut total = Z;
    total.re = modal_check;
    let border_q: &[Cv] = border.map_or(&[], |border| &border.q[..border.count * cases]);
    for v in b[..6 * cases].iter().chain(q.iter()).chain(outputs.iter()).chain(forces.iter()).chain(border_q) {
        for l in 0..LANES {
            total.re[l] += v.re[l] + v.im[l];
        }
    }
    if total.re[..count].iter().any(|v| !v.is_finite()) {
        // The fused kernel may have written q already: the caller solves the batch again.
        return false;
    }
    scatter_lanes(&b[..6 * cases], chunk.powertrain, first, count);
    if !q.is_empty() {
        scatter_lanes(q, chunk.modal, first, count);
    }
    scatter_lanes(outputs, chunk.outputs, first, count);
    scatter_lanes(forces, chunk.forces, first, count);
    true
}

/// `outputs[r, c] += Φ_o[r, k] q_k` for the bordered modes k of every lane (their share of the
/// outputs, which the sums over Δ⁻¹ leave out).
#[inline(always)]
fn add_border_outputs(problem: &Problem, border: &compliance::Border, cases: usize, outputs: &mut [Cv]) {
    let n = problem.n_modes();
    for j in 0..border.count {
        for r in 0..problem.n_outputs() {
            let phi = &problem.phi_output_rows[r * n..(r + 1) * n];
            let weight = Cv { re: border.per_lane(j, |k, _| phi[k]), im: [0.0; LANES] };
            for c in 0..cases {
                outputs[r * cases + c].fma(weight, border.q[j * cases + c]);
            }
        }
    }
}

/// Lane l of every value of `src` into the row of frequency `first + l` of `dst` (row-major,
/// `src.len()` values per frequency): a transpose of 8 lanes × `src.len()` complex values. With
/// AVX-512 four values at a time go through an 8 × 8 register transpose and leave as one 64-byte
/// store per lane (the scalar version, two 8-byte stores per value and lane, took about a
/// quarter of the exact sweep at n = 105).
#[inline(always)]
fn scatter_lanes(src: &[Cv], dst: &mut [C64], first: usize, count: usize) {
    let width = src.len();
    let rows = &mut dst[first * width..(first + count) * width];
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if crate::kernels::avx512() {
        // SAFETY: simd_level() only reports features the CPU has; bounds are checked inside.
        done = unsafe { scatter_lanes_avx512(src, rows, count) };
    }
    for l in 0..count {
        let row = &mut rows[l * width..(l + 1) * width];
        for (d, v) in row[done..].iter_mut().zip(&src[done..]) {
            *d = C64::new(v.re[l], v.im[l]);
        }
    }
}

/// The whole blocks of four values of [`scatter_lanes`]; returns how many values it wrote.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn scatter_lanes_avx512(src: &[Cv], rows: &mut [C64], count: usize) -> usize {
    use core::arch::x86_64::*;
    let width = src.len();
    assert!(count <= LANES && rows.len() >= count * width);
    let blocks = width / 4;
    for blk in 0..blocks {
        let v = &src[4 * blk..4 * blk + 4];
        // r[2j] = Re of value j over the 8 lanes, r[2j+1] = Im.
        let r: [__m512d; 8] = std::array::from_fn(|x| {
            let lanes = if x % 2 == 0 { &v[x / 2].re } else { &v[x / 2].im };
            _mm512_loadu_pd(lanes.as_ptr())
        });
        store_transposed4(r, rows, width, 4 * blk, count);
    }
    4 * blocks
}

/// One load case's modal coordinates `q = Δ⁻¹ (g + Φ_aᵀ v)` (v = `forces`, the 3Nm values of
/// [`finish_batch`]; g the modal chassis load, if any), written straight into rows
/// `0 .. count` of `rows` (n values per row, row l = lane l), and the outputs `Φ_o q` into
/// `outputs` (k values): eight modes at a time with the sums in registers, so q never goes
/// through the workspace. Returns Σ (Re q + Im q) per lane, for the finiteness check.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn recover_modal_avx512(problem: &Problem, forces: &[Cv], g: Option<&[Cv]>, inv: &[Cv], outputs: &mut [Cv], rows: &mut [C64], count: usize) -> V {
    use core::arch::x86_64::*;
    let (n, m, k_out) = (problem.n_modes(), problem.n_interface(), problem.n_outputs());
    assert!(forces.len() >= m && inv.len() >= n && outputs.len() >= k_out && count <= LANES && rows.len() >= count * n);
    assert!(g.is_none_or(|g| g.len() >= n) && problem.phi_attach_rows.len() >= m * n && problem.phi_output_rows.len() >= k_out * n);
    outputs[..k_out].iter_mut().for_each(|y| *y = Z);
    let mut check = _mm512_setzero_pd();
    let mut k0 = 0;
    while k0 < n {
        let width = 8.min(n - k0);
        check = _mm512_add_pd(check, match width {
            8 => modal_block_avx512::<8>(problem, forces, g, inv, outputs, rows, count, k0),
            7 => modal_block_avx512::<7>(problem, forces, g, inv, outputs, rows, count, k0),
            6 => modal_block_avx512::<6>(problem, forces, g, inv, outputs, rows, count, k0),
            5 => modal_block_avx512::<5>(problem, forces, g, inv, outputs, rows, count, k0),
            4 => modal_block_avx512::<4>(problem, forces, g, inv, outputs, rows, count, k0),
            3 => modal_block_avx512::<3>(problem, forces, g, inv, outputs, rows, count, k0),
            2 => modal_block_avx512::<2>(problem, forces, g, inv, outputs, rows, count, k0),
            _ => modal_block_avx512::<1>(problem, forces, g, inv, outputs, rows, count, k0),
        });
        k0 += width;
    }
    let mut sum = [0.0; LANES];
    _mm512_storeu_pd(sum.as_mut_ptr(), check);
    sum
}

/// Modes `k0 .. k0 + W` of [`recover_modal_avx512`] (bounds checked there).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
#[allow(clippy::too_many_arguments)]
unsafe fn modal_block_avx512<const W: usize>(problem: &Problem, forces: &[Cv], g: Option<&[Cv]>, inv: &[Cv], outputs: &mut [Cv], rows: &mut [C64], count: usize, k0: usize) -> core::arch::x86_64::__m512d {
    use core::arch::x86_64::*;
    let (n, m) = (problem.n_modes(), problem.n_interface());
    use lane512::load;
    let (mut t_re, mut t_im) = ([_mm512_setzero_pd(); W], [_mm512_setzero_pd(); W]);
    if let Some(g) = g {
        for c in 0..W {
            (t_re[c], t_im[c]) = load(&g[k0 + c]);
        }
    }
    // t += v_a Φ_a[a, k] over the interface DOFs, a row of Φ_a at a time.
    let phi_attach = problem.phi_attach_rows.as_ptr();
    for (a, v) in forces[..m].iter().enumerate() {
        let (v_re, v_im) = load(v);
        let row = phi_attach.add(a * n + k0);
        for c in 0..W {
            let x = _mm512_set1_pd(*row.add(c));
            t_re[c] = _mm512_fmadd_pd(v_re, x, t_re[c]);
            t_im[c] = _mm512_fmadd_pd(v_im, x, t_im[c]);
        }
    }
    // q = Δ⁻¹ t.
    let mut q = [_mm512_setzero_pd(); 16];
    let mut check = _mm512_setzero_pd();
    for c in 0..W {
        let (re, im) = lane512::mul(load(&inv[k0 + c]), (t_re[c], t_im[c]));
        check = _mm512_add_pd(check, _mm512_add_pd(re, im));
        (q[2 * c], q[2 * c + 1]) = (re, im);
    }
    // Φ_o q.
    let phi_output = problem.phi_output_rows.as_ptr();
    for (r, y) in outputs.iter_mut().enumerate().take(problem.n_outputs()) {
        let (mut y_re, mut y_im) = load(y);
        let row = phi_output.add(r * n + k0);
        for c in 0..W {
            let x = _mm512_set1_pd(*row.add(c));
            y_re = _mm512_fmadd_pd(q[2 * c], x, y_re);
            y_im = _mm512_fmadd_pd(q[2 * c + 1], x, y_im);
        }
        _mm512_storeu_pd(y.re.as_mut_ptr(), y_re);
        _mm512_storeu_pd(y.im.as_mut_ptr(), y_im);
    }
    // Write-back: groups of four modes through the register transpose, the rest lane by lane.
    let mut c = 0;
    while c + 4 <= W {
        store_transposed4(std::array::from_fn(|x| q[2 * c + x]), rows, n, k0 + c, count);
        c += 4;
    }
    while c < W {
        let (mut re, mut im) = ([0.0; LANES], [0.0; LANES]);
        _mm512_storeu_pd(re.as_mut_ptr(), q[2 * c]);
        _mm512_storeu_pd(im.as_mut_ptr(), q[2 * c + 1]);
        for l in 0..count {
            rows[l * n + k0 + c] = C64::new(re[l], im[l]);
        }
        c += 1;
    }
    check
}

/// Four complex values of 8 lanes, `r = [re0, im0, re1, im1, re2, im2, re3, im3]`, into
/// columns `col .. col + 4` of rows `0 .. count` (row l = lane l, `width` values per row): an
/// 8 × 8 register transpose and one 64-byte store per row.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn store_transposed4(r: [core::arch::x86_64::__m512d; 8], rows: &mut [C64], width: usize, col: usize, count: usize) {
    use core::arch::x86_64::*;
    assert!(count <= LANES && col + 4 <= width && rows.len() >= count * width);
    // Stage 2 and 3 index vectors of _mm512_permutex2var_pd (0-7: first operand, 8-15: second).
    let pick_even = _mm512_setr_epi64(0, 1, 8, 9, 4, 5, 12, 13);
    let pick_odd = _mm512_setr_epi64(2, 3, 10, 11, 6, 7, 14, 15);
    let low_halves = _mm512_setr_epi64(0, 1, 2, 3, 8, 9, 10, 11);
    let high_halves = _mm512_setr_epi64(4, 5, 6, 7, 12, 13, 14, 15);
    let t: [__m512d; 8] = std::array::from_fn(|x| {
        let (a, b) = (r[2 * (x / 2)], r[2 * (x / 2) + 1]);
        if x % 2 == 0 { _mm512_unpacklo_pd(a, b) } else { _mm512_unpackhi_pd(a, b) }
    });
    // t[0] = a0 b0 a2 b2 a4 b4 a6 b6, t[1] = a1 b1 a3 b3 ..., t[2], t[3] from (c, d), ...
    let u = [
        _mm512_permutex2var_pd(t[0], pick_even, t[2]), // a0 b0 c0 d0 a4 b4 c4 d4
        _mm512_permutex2var_pd(t[1], pick_even, t[3]), // lanes 1, 5
        _mm512_permutex2var_pd(t[0], pick_odd, t[2]),  // lanes 2, 6
        _mm512_permutex2var_pd(t[1], pick_odd, t[3]),  // lanes 3, 7
        _mm512_permutex2var_pd(t[4], pick_even, t[6]), // e0 f0 g0 h0 e4 f4 g4 h4
        _mm512_permutex2var_pd(t[5], pick_even, t[7]),
        _mm512_permutex2var_pd(t[4], pick_odd, t[6]),
        _mm512_permutex2var_pd(t[5], pick_odd, t[7]),
    ];
    for l in 0..count {
        let (j, hi) = (l % 4, l >= 4);
        let out = _mm512_permutex2var_pd(u[j], if hi { high_halves } else { low_halves }, u[4 + j]);
        _mm512_storeu_pd(rows.as_mut_ptr().add(l * width + col).cast::<f64>(), out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::test_support::{random_problem, Lcg};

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
                    let (mut fast, mut plain) = (vec![Z; 40], vec![Z; 40]);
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

    /// The lane write-back puts lane l of value i at row l, column i, for every width and count.
    #[test]
    fn scatter_lanes_transposes() {
        for width in 0..14 {
            let src: Vec<Cv> = (0..width).map(|i| Cv { re: lanes(|l| (100 * i + l) as f64), im: lanes(|l| -((100 * i + l) as f64)) }).collect();
            for count in 1..=LANES {
                for first in [0, 3] {
                    let mut dst = vec![C64::new(f64::NAN, 0.0); (first + LANES) * width];
                    scatter_lanes(&src, &mut dst, first, count);
                    for l in 0..LANES {
                        for i in 0..width {
                            let got = dst[(first + l) * width + i];
                            if l < count {
                                assert_eq!(got, C64::new((100 * i + l) as f64, -((100 * i + l) as f64)), "width {width} count {count} lane {l} value {i}");
                            } else {
                                assert!(got.re.is_nan(), "lane {l} beyond count {count} written");
                            }
                        }
                    }
                }
            }
        }
    }

    /// The fused AVX-512 recovery of q and the outputs equals the sums written out, for mode
    /// counts that are not whole blocks, partial batches, with and without a chassis load.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn fused_modal_recovery_matches_plain_sums() {
        if !std::is_x86_feature_detected!("avx512f") {
            return;
        }
        let mut rng = Lcg(21);
        let mut random_cv = || Cv { re: std::array::from_fn(|_| rng.range(-1.0, 1.0)), im: std::array::from_fn(|_| rng.range(-1.0, 1.0)) };
        for (n, mounts, outputs) in [(1, 1, 1), (7, 2, 0), (21, 3, 2), (105, 3, 1)] {
            let (problem, _) = random_problem(n as u64, n, mounts, false, 0.02);
            let problem = problem.with_rows(problem.phi_output.subrows(0, outputs).to_owned(), faer::Mat::zeros(0, n)).unwrap();
            let m = problem.n_interface();
            let forces: Vec<Cv> = (0..m).map(|_| random_cv()).collect();
            let inv: Vec<Cv> = (0..n).map(|_| random_cv()).collect();
            let g: Vec<Cv> = (0..n).map(|_| random_cv()).collect();
            for (count, with_g) in [(8, false), (3, true), (1, false)] {
                let mut rows = vec![C64::new(f64::NAN, 0.0); count * n + 5];
                let mut y = vec![random_cv(); outputs];
                let check = unsafe { recover_modal_avx512(&problem, &forces, with_g.then_some(&g[..]), &inv, &mut y, &mut rows, count) };
                for l in 0..count {
                    let mut expected_y = vec![C64::new(0.0, 0.0); outputs];
                    let mut expected_check = 0.0;
                    for k in 0..n {
                        let mut t = if with_g { g[k].lane(l) } else { C64::new(0.0, 0.0) };
                        for a in 0..m {
                            t += forces[a].lane(l) * problem.phi_attach[(a, k)];
                        }
                        let q = inv[k].lane(l) * t;
                        assert!((rows[l * n + k] - q).norm() <= 1e-13 * (1.0 + q.norm()), "n {n}, lane {l}, mode {k}");
                        expected_check += q.re + q.im;
                        for (r, e) in expected_y.iter_mut().enumerate() {
                            *e += q * problem.phi_output[(r, k)];
                        }
                    }
                    for (r, e) in expected_y.iter().enumerate() {
                        assert!((y[r].lane(l) - e).norm() <= 1e-13 * (1.0 + e.norm()), "n {n}, output {r}, lane {l}");
                    }
                    assert!((check[l] - expected_check).abs() <= 1e-12 * (1.0 + expected_check.abs()));
                }
                // Nothing beyond the batch's rows.
                assert!(rows[count * n..].iter().all(|z| z.re.is_nan()));
            }
            // A non-finite q shows in what the caller checks (the sum of q, the outputs): an
            // infinite Δ⁻¹ in lane 0 of the last mode, whose output weights are zero (0 · ∞ = NaN),
            // and a NaN in lane 1 of mode 0.
            let mut phi_output = problem.phi_output.clone();
            for r in 0..outputs {
                phi_output[(r, n - 1)] = 0.0;
            }
            let problem = problem.with_rows(phi_output, faer::Mat::zeros(0, n)).unwrap();
            let mut bad = inv.clone();
            bad[n - 1].re[0] = f64::INFINITY;
            bad[0].im[1] = f64::NAN;
            let mut rows = vec![C64::new(0.0, 0.0); LANES * n];
            let mut y = vec![Z; outputs];
            let check = unsafe { recover_modal_avx512(&problem, &forces, None, &bad, &mut y, &mut rows, LANES) };
            for l in 0..LANES {
                let flagged = !check[l].is_finite() || y.iter().any(|y| !(y.re[l] + y.im[l]).is_finite());
                assert_eq!(flagged, l < 2, "n {n}, outputs {outputs}, lane {l}");
            }
        }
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
            let mut expected = vec![Z; count];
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
            let mut got = vec![Z; count];
            mode_sums_portable(&w, n, &inv, &mut got);
            check(&got, "portable");
            #[cfg(target_arch = "x86_64")]
            {
                if std::is_x86_feature_detected!("avx512f") {
                    let mut got = vec![Z; count];
                    unsafe { mode_sums_avx512(&w, n, &inv, &mut got) };
                    check(&got, "avx512");
                }
                if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                    let mut got = vec![Z; count];
                    unsafe { mode_sums_avx2(&w, n, &inv, &mut got) };
                    check(&got, "avx2");
                }
            }
        }
    }
}
