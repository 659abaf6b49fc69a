//! Small dense complex LU for the per-frequency interface systems, and helpers around faer.
//!
//! The interface system has size 6 + 3·Nm (+ the few modes near an undamped resonance): too
//! small for faer's blocked LU to pay off and variable in size, so it gets a plain LU with
//! scaled partial pivoting on a reusable buffer (no allocation per frequency).

use faer::linalg::solvers::{PartialPivLu, Solve};
use faer::{Mat, MatRef};

use crate::C64;

use crate::tolerances::{NEGLIGIBLE_PIVOT, RELATIVE_PIVOT_TOLERANCE};

/// Cheap magnitude (|re| + |im|), within √2 of the modulus: enough for pivoting.
#[inline(always)]
pub fn norm1(z: C64) -> f64 {
    z.re.abs() + z.im.abs()
}

/// Row-major square complex matrix with an in-place LU factorisation.
#[derive(Debug, Clone, Default)]
pub struct SmallLu {
    size: usize,
    a: Vec<C64>,
    pivots: Vec<usize>,
    row_scale: Vec<f64>,
    /// |a_ij| as set (row-major), and the equilibration and scratch of the condition estimate.
    magnitude: Vec<f64>,
    equilibrated_rows: Vec<f64>,
    equilibrated_cols: Vec<f64>,
    scratch: Vec<C64>,
}

/// Returned by [`SmallLu::factor`] (and the other factorisations here) when the matrix is
/// singular: a pivot vanished, or its equilibrated condition number is beyond
/// [`crate::tolerances::CONDITION_LIMIT`] (see [`crate::condition`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SingularMatrix;

impl SmallLu {
    /// Zeroes and resizes the matrix to `size × size`; fill it through [`SmallLu::set`].
    pub fn reset(&mut self, size: usize) {
        self.size = size;
        self.a.clear();
        self.a.resize(size * size, C64::new(0.0, 0.0));
        self.pivots.clear();
        self.pivots.resize(size, 0);
        self.row_scale.clear();
        self.row_scale.resize(size, 0.0);
        for v in [
            &mut self.magnitude,
            &mut self.equilibrated_rows,
            &mut self.equilibrated_cols,
        ] {
            v.clear();
        }
        self.magnitude.resize(size * size, 0.0);
        self.equilibrated_rows.resize(size, 0.0);
        self.equilibrated_cols.resize(size, 0.0);
        self.scratch.clear();
        self.scratch.resize(2 * size, C64::new(0.0, 0.0));
    }

    #[inline(always)]
    pub fn set(&mut self, row: usize, col: usize, value: C64) {
        self.a[row * self.size + col] = value;
    }

    /// An entry (of the matrix as set, or of its factors after [`SmallLu::factor`]).
    #[inline(always)]
    pub fn get(&self, row: usize, col: usize) -> C64 {
        self.a[row * self.size + col]
    }

    #[inline(always)]
    pub fn add(&mut self, row: usize, col: usize, value: C64) {
        self.a[row * self.size + col] += value;
    }

    /// Factors in place with scaled partial pivoting (rows have mixed units: N/m, N·m/rad and
    /// dimensionless interface rows, so pivots are compared relative to their row), then
    /// refuses a matrix whose estimated equilibrated condition number is beyond the limit.
    #[inline(always)]
    pub fn factor(&mut self) -> Result<(), SingularMatrix> {
        let n = self.size;
        for (m, z) in self.magnitude.iter_mut().zip(&self.a) {
            *m = norm1(*z);
        }
        let size = self.size;
        let norm = crate::condition::equilibrate(
            n,
            |i, j| self.magnitude[i * size + j],
            &mut self.equilibrated_rows,
            &mut self.equilibrated_cols,
        );
        if !norm.is_finite() {
            return Err(SingularMatrix);
        }
        self.eliminate()?;
        let mut x = std::mem::take(&mut self.scratch);
        let condition = crate::condition::estimate_condition(
            n,
            &self.equilibrated_rows,
            &self.equilibrated_cols,
            norm,
            &mut x,
            |x| x.chunks_exact_mut(n).for_each(|c| self.solve(c)),
            |x| self.solve_adjoint(x),
        );
        self.scratch = x;
        if crate::condition::is_singular(condition) {
            return Err(SingularMatrix);
        }
        Ok(())
    }

    /// The LU factorisation proper (see [`SmallLu::factor`]).
    #[inline(always)]
    fn eliminate(&mut self) -> Result<(), SingularMatrix> {
        let n = self.size;
        for i in 0..n {
            let row = &self.a[i * n..(i + 1) * n];
            let scale = row.iter().fold(0.0_f64, |m, &z| m.max(norm1(z)));
            if !(scale > 0.0) || !scale.is_finite() {
                return Err(SingularMatrix);
            }
            // Kept as the inverse: the pivot search multiplies instead of dividing.
            self.row_scale[i] = 1.0 / scale;
        }
        for k in 0..n {
            let mut best = k;
            let mut best_ratio = -1.0;
            for i in k..n {
                let ratio = norm1(self.a[i * n + k]) * self.row_scale[i];
                if ratio > best_ratio {
                    best_ratio = ratio;
                    best = i;
                }
            }
            if !(best_ratio > RELATIVE_PIVOT_TOLERANCE) {
                return Err(SingularMatrix);
            }
            self.pivots[k] = best;
            if best != k {
                let (head, tail) = self.a.split_at_mut(best * n);
                head[k * n..(k + 1) * n].swap_with_slice(&mut tail[..n]);
                self.row_scale.swap(k, best);
            }
            let inv_pivot = self.a[k * n + k].inv();
            let (upper, lower) = self.a.split_at_mut((k + 1) * n);
            let pivot_tail = &upper[k * n + k + 1..(k + 1) * n];
            for row in lower.chunks_exact_mut(n) {
                let factor = row[k] * inv_pivot;
                row[k] = factor;
                if factor != C64::new(0.0, 0.0) {
                    for (r, &p) in row[k + 1..].iter_mut().zip(pivot_tail) {
                        *r -= factor * p;
                    }
                }
            }
        }
        Ok(())
    }

    /// Solves `A x = b` in place after [`SmallLu::factor`].
    #[inline(always)]
    pub fn solve(&self, b: &mut [C64]) {
        let n = self.size;
        debug_assert_eq!(b.len(), n);
        for k in 0..n {
            b.swap(k, self.pivots[k]);
        }
        for i in 0..n {
            let row = &self.a[i * n..i * n + i];
            let mut s = b[i];
            for (j, &l) in row.iter().enumerate() {
                s -= l * b[j];
            }
            b[i] = s;
        }
        for i in (0..n).rev() {
            let row = &self.a[i * n..(i + 1) * n];
            let mut s = b[i];
            for j in (i + 1)..n {
                s -= row[j] * b[j];
            }
            b[i] = s / row[i];
        }
    }

    /// Solves `Aᴴ x = b` in place after [`SmallLu::factor`]: `A = Pᵀ L U`, so `Uᴴ w = b`,
    /// `Lᴴ v = w`, `x = Pᵀ v`.
    pub fn solve_adjoint(&self, b: &mut [C64]) {
        let n = self.size;
        debug_assert_eq!(b.len(), n);
        for i in 0..n {
            let mut s = b[i];
            for j in 0..i {
                s -= self.a[j * n + i].conj() * b[j];
            }
            b[i] = s / self.a[i * n + i].conj();
        }
        for i in (0..n).rev() {
            let mut s = b[i];
            for j in i + 1..n {
                s -= self.a[j * n + i].conj() * b[j];
            }
            b[i] = s;
        }
        for k in (0..n).rev() {
            b.swap(k, self.pivots[k]);
        }
    }
}

/// faer's partial-pivoting LU of A, or `Err` when a pivot of U is negligible against the
/// largest entry of A or the equilibrated condition number (estimated, see
/// [`crate::condition`]) is beyond the limit.
pub fn checked_lu(a: MatRef<'_, C64>) -> Result<PartialPivLu<C64>, SingularMatrix> {
    let (lu, condition) = lu_with_condition(a)?;
    if crate::condition::is_singular(condition) {
        return Err(SingularMatrix);
    }
    Ok(lu)
}

/// faer's partial-pivoting LU of A and the estimated equilibrated condition number of A, or
/// `Err` when a pivot of U is negligible against the largest entry of A.
pub fn lu_with_condition(a: MatRef<'_, C64>) -> Result<(PartialPivLu<C64>, f64), SingularMatrix> {
    let scale = max_norm1(a);
    if !(scale > 0.0) || !scale.is_finite() {
        return Err(SingularMatrix);
    }
    let n = a.nrows();
    let (mut row, mut col) = (vec![0.0; n], vec![0.0; n]);
    let norm = crate::condition::equilibrate(n, |i, j| norm1(a[(i, j)]), &mut row, &mut col);
    let lu = a.partial_piv_lu();
    let u = lu.U();
    if !norm.is_finite() || (0..u.nrows()).any(|i| !(norm1(u[(i, i)]) > NEGLIGIBLE_PIVOT * scale)) {
        return Err(SingularMatrix);
    }
    let mut x = vec![C64::new(0.0, 0.0); 2 * n];
    let condition = crate::condition::estimate_condition(
        n,
        &row,
        &col,
        norm,
        &mut x,
        |x| lu.solve_in_place(columns_mut(x, n)),
        |x| lu.solve_adjoint_in_place(columns_mut(x, n)),
    );
    Ok((lu, condition))
}

/// Consecutive n-long vectors as the columns of a faer matrix.
pub fn columns_mut(x: &mut [C64], n: usize) -> faer::MatMut<'_, C64> {
    let columns = x.len() / n;
    faer::MatMut::from_column_major_slice_mut(x, n, columns)
}

/// Solves `A X = B` in place (see [`checked_lu`]).
pub fn dense_solve_in_place(a: MatRef<'_, C64>, rhs: &mut Mat<C64>) -> Result<(), SingularMatrix> {
    checked_lu(a)?.solve_in_place(rhs.as_mut());
    Ok(())
}

pub fn max_norm1(a: MatRef<'_, C64>) -> f64 {
    let mut m = 0.0_f64;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            m = m.max(norm1(a[(i, j)]));
        }
    }
    m
}

pub fn all_finite(values: &[C64]) -> bool {
    values.iter().all(|z| z.re.is_finite() && z.im.is_finite())
}

/// Principal square root without trigonometry (num-complex's goes through polar form).
#[inline(always)]
fn csqrt(z: C64) -> C64 {
    let r = z.norm_sqr().sqrt();
    if r == 0.0 {
        return C64::new(0.0, 0.0);
    }
    let t = (0.5 * (z.re.abs() + r)).sqrt();
    if z.re >= 0.0 {
        C64::new(t, 0.5 * z.im / t)
    } else {
        C64::new(0.5 * z.im.abs() / t, t.copysign(z.im))
    }
}

/// Eigenvalues of a small complex matrix (row-major, fixed size, on the stack): Householder
/// reduction to upper Hessenberg form, then the single-shift complex QR iteration of LAPACK's
/// `zlahqr` (Wilkinson shift, exceptional shifts after 10 and 20 stalled steps, deflation when a
/// subdiagonal is negligible against its diagonal neighbours), eigenvalues only: rotations touch
/// the active block alone. `None` if the iteration does not converge (or meets NaN).
///
/// Scale the matrix to unit magnitude first (as [`crate::coupling::spectral_radius_of_product`]
/// does): this keeps the squares of the rotations away from overflow and underflow.
pub fn small_eigenvalues<const N: usize>(mut h: [[C64; N]; N]) -> Option<[C64; N]> {
    let zero = C64::new(0.0, 0.0);
    // Householder: zero column k below the subdiagonal, H ← P H P with P = I − 2 v vᴴ / vᴴv.
    for k in 0..N.saturating_sub(2) {
        let mut alpha2 = 0.0;
        for r in k + 1..N {
            alpha2 += h[r][k].norm_sqr();
        }
        let tail: f64 = (k + 2..N).map(|r| h[r][k].norm_sqr()).sum();
        if tail == 0.0 {
            continue;
        }
        let alpha = alpha2.sqrt();
        let x0 = h[k + 1][k];
        let phase = if x0 == zero {
            C64::new(1.0, 0.0)
        } else {
            x0 / x0.norm_sqr().sqrt()
        };
        let mut v = [zero; N];
        for r in k + 1..N {
            v[r] = h[r][k];
        }
        v[k + 1] += phase * alpha;
        let vv: f64 = (k + 1..N).map(|r| v[r].norm_sqr()).sum();
        let tau = 2.0 / vv;
        // Left: rows k+1.., columns k.. : h −= τ v (vᴴ h).
        for c in k..N {
            let mut s = zero;
            for r in k + 1..N {
                s += v[r].conj() * h[r][c];
            }
            s *= tau;
            for r in k + 1..N {
                h[r][c] -= v[r] * s;
            }
        }
        // Right: all rows, columns k+1.. : h −= τ (h v) vᴴ.
        for row in h.iter_mut() {
            let mut s = zero;
            for c in k + 1..N {
                s += row[c] * v[c];
            }
            s *= tau;
            for c in k + 1..N {
                row[c] -= s * v[c].conj();
            }
        }
        for r in k + 2..N {
            h[r][k] = zero;
        }
    }
    let mut eig = [zero; N];
    if N == 0 {
        return Some(eig);
    }
    let ulp = crate::tolerances::QR_DEFLATION;
    let mut hi = N - 1;
    let mut its = 0;
    while hi > 0 {
        // Find the active block lo..=hi: the last negligible subdiagonal at or below hi.
        let mut lo = hi;
        while lo > 0 {
            let sub = norm1(h[lo][lo - 1]);
            if sub.is_nan() {
                return None;
            }
            let mut s = norm1(h[lo - 1][lo - 1]) + norm1(h[lo][lo]);
            if s == 0.0 {
                s = (0..N)
                    .flat_map(|r| (0..N).map(move |c| (r, c)))
                    .map(|(r, c)| norm1(h[r][c]))
                    .fold(0.0, f64::max);
            }
            if sub <= ulp * s {
                h[lo][lo - 1] = zero;
                break;
            }
            lo -= 1;
        }
        if lo == hi {
            eig[hi] = h[hi][hi];
            hi -= 1;
            its = 0;
            continue;
        }
        if lo + 1 == hi {
            // A 2×2 block: its eigenvalues in closed form, the larger from the stable root and
            // the smaller from the determinant.
            let (a, b, c, d) = (h[lo][lo], h[lo][hi], h[hi][lo], h[hi][hi]);
            let mean = 0.5 * (a + d);
            let x = 0.5 * (a - d);
            let root = csqrt(x * x + b * c);
            let big = if (mean + root).norm_sqr() >= (mean - root).norm_sqr() {
                mean + root
            } else {
                mean - root
            };
            let small = if big == zero {
                zero
            } else {
                (a * d - b * c) / big
            };
            eig[lo] = big;
            eig[hi] = small;
            if hi < 2 {
                break;
            }
            hi -= 2;
            its = 0;
            continue;
        }
        its += 1;
        if its > crate::tolerances::QR_SWEEPS_PER_ORDER * N.max(10) {
            return None;
        }
        let shift = if its % 10 == 0 {
            // Exceptional shift.
            h[hi][hi] + crate::tolerances::QR_EXCEPTIONAL_SHIFT * h[hi][hi - 1].re.abs()
        } else {
            // The eigenvalue of the trailing 2×2 nearer h[hi][hi] (zlahqr's formula).
            let t = h[hi][hi];
            let u = csqrt(h[hi - 1][hi]) * csqrt(h[hi][hi - 1]);
            let s = norm1(u);
            if s == 0.0 {
                t
            } else {
                let x = 0.5 * (h[hi - 1][hi - 1] - t);
                let sx = norm1(x);
                let s = s.max(sx);
                let mut y = s * csqrt((x / s) * (x / s) + (u / s) * (u / s));
                if sx > 0.0 {
                    let xs = x / sx;
                    if xs.re * y.re + xs.im * y.im < 0.0 {
                        y = -y;
                    }
                }
                t - u * (u / (x + y))
            }
        };
        // One implicit QR step on lo..=hi: chase the bulge with Givens rotations.
        for k in lo..hi {
            let (x, y) = if k == lo {
                (h[lo][lo] - shift, h[lo + 1][lo])
            } else {
                (h[k][k - 1], h[k + 1][k - 1])
            };
            // Entries are O(1) after the caller's scaling: plain squares do not overflow.
            let (x2, y2) = (x.norm_sqr(), y.norm_sqr());
            if x2 + y2 == 0.0 {
                continue;
            }
            let (xn, rho) = (x2.sqrt(), (x2 + y2).sqrt());
            let (c, s) = if xn == 0.0 {
                (0.0, C64::new(1.0, 0.0))
            } else {
                (xn / rho, (x / xn) * y.conj() / rho)
            };
            if k > lo {
                h[k][k - 1] = c * x + s * y;
                h[k + 1][k - 1] = zero;
            }
            for j in k..=hi {
                let (u, v) = (h[k][j], h[k + 1][j]);
                h[k][j] = c * u + s * v;
                h[k + 1][j] = c * v - s.conj() * u;
            }
            for i in lo..=(k + 2).min(hi) {
                let (u, v) = (h[i][k], h[i][k + 1]);
                h[i][k] = c * u + s.conj() * v;
                h[i][k + 1] = c * v - s * u;
            }
        }
    }
    if hi == 0 {
        eig[0] = h[0][0];
    }
    if eig.iter().all(|z| z.re.is_finite() && z.im.is_finite()) {
        Some(eig)
    } else {
        None
    }
}

/// `y_re += a_re·x, y_im += a_im·x`: a complex scalar times a real vector.
#[inline(always)]
pub fn axpy_complex(x: &[f64], a_re: f64, a_im: f64, y_re: &mut [f64], y_im: &mut [f64]) {
    let n = x.len();
    let (y_re, y_im) = (&mut y_re[..n], &mut y_im[..n]);
    for i in 0..n {
        y_re[i] += a_re * x[i];
        y_im[i] += a_im * x[i];
    }
}

/// `(Σ x_i re_i, Σ x_i im_i)`: a real vector dotted with a complex one held as two slices.
#[inline(always)]
pub fn dot_complex(x: &[f64], re: &[f64], im: &[f64]) -> (f64, f64) {
    const W: usize = 8;
    let n = x.len();
    let (re, im) = (&re[..n], &im[..n]);
    let mut acc_re = [0.0; W];
    let mut acc_im = [0.0; W];
    let full = n / W * W;
    for c in (0..full).step_by(W) {
        for l in 0..W {
            acc_re[l] += x[c + l] * re[c + l];
            acc_im[l] += x[c + l] * im[c + l];
        }
    }
    let (mut s_re, mut s_im) = (0.0, 0.0);
    for i in full..n {
        s_re += x[i] * re[i];
        s_im += x[i] * im[i];
    }
    (
        s_re + acc_re.iter().sum::<f64>(),
        s_im + acc_im.iter().sum::<f64>(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
    }

    #[test]
    fn small_lu_solves_a_random_system() {
        let n = 13;
        let mut seed = 7;
        let mut lu = SmallLu::default();
        lu.reset(n);
        let mut a = vec![C64::new(0.0, 0.0); n * n];
        for i in 0..n {
            for j in 0..n {
                let v = C64::new(lcg(&mut seed), lcg(&mut seed)) * if i < 4 { 1e6 } else { 1.0 };
                a[i * n + j] = v;
                lu.set(i, j, v);
            }
        }
        let x: Vec<C64> = (0..n).map(|i| C64::new(i as f64, 1.0 - i as f64)).collect();
        let mut b: Vec<C64> = (0..n)
            .map(|i| (0..n).map(|j| a[i * n + j] * x[j]).sum())
            .collect();
        lu.factor().unwrap();
        lu.solve(&mut b);
        let err: f64 = b
            .iter()
            .zip(&x)
            .map(|(p, q)| (p - q).norm())
            .fold(0.0, f64::max);
        assert!(err < 1e-12 * n as f64, "error {err}");
    }

    #[test]
    fn small_lu_reports_singular() {
        let mut lu = SmallLu::default();
        lu.reset(3);
        for (i, j, v) in [
            (0, 0, 1.0),
            (0, 1, 2.0),
            (1, 0, 2.0),
            (1, 1, 4.0),
            (2, 2, 1.0),
        ] {
            lu.set(i, j, C64::new(v, 0.0));
        }
        assert_eq!(lu.factor(), Err(SingularMatrix));
    }
    /// Eigenvalues known by construction: A = S diag(λ) S⁻¹ with random S; a Jordan-like
    /// defective block; a triangular matrix; and agreement with nalgebra's Schur on random ones.
    #[test]
    fn small_eigenvalues_match_known_spectra() {
        use nalgebra::Matrix6;
        let mut seed = 11;
        for trial in 0..200 {
            let lambda: Vec<C64> = (0..6_i32)
                .map(|i| C64::new(lcg(&mut seed), lcg(&mut seed)) * 10f64.powi(-i * (trial % 3)))
                .collect();
            let s = Matrix6::from_fn(|_, _| C64::new(lcg(&mut seed), lcg(&mut seed)));
            let a = s
                * Matrix6::from_diagonal(&nalgebra::Vector6::from_column_slice(&lambda))
                * s.try_inverse().unwrap();
            let rows: [[C64; 6]; 6] = std::array::from_fn(|r| std::array::from_fn(|c| a[(r, c)]));
            let mut got = small_eigenvalues(rows).expect("converges").to_vec();
            let cond = s.norm() * s.try_inverse().unwrap().norm();
            for want in &lambda {
                let (i, err) = got
                    .iter()
                    .enumerate()
                    .map(|(i, z)| (i, (z - want).norm()))
                    .min_by(|x, y| x.1.total_cmp(&y.1))
                    .unwrap();
                let scale = a.iter().map(|z| z.norm()).fold(0.0, f64::max);
                assert!(
                    err <= 1e-13 * cond * scale,
                    "trial {trial}: eigenvalue {want} off by {err:e} (cond {cond:e})"
                );
                got.remove(i);
            }
        }
        // Triangular: the diagonal exactly.
        let mut t = [[C64::new(0.0, 0.0); 5]; 5];
        for r in 0..5 {
            for c in r..5 {
                t[r][c] = C64::new(r as f64 + 1.0, c as f64 - 2.0);
            }
        }
        let e = small_eigenvalues(t).unwrap();
        for r in 0..5 {
            assert!(e.iter().any(|z| (z - t[r][r]).norm() < 1e-14 * 8.0));
        }
        // A 3×3 Jordan block with eigenvalue 1 + 2j: eigenvalues within eps^(1/3).
        let j = C64::new(1.0, 2.0);
        let one = C64::new(1.0, 0.0);
        let z = C64::new(0.0, 0.0);
        let e = small_eigenvalues([[j, one, z], [z, j, one], [z, z, j]]).unwrap();
        assert!(e.iter().all(|v| (v - j).norm() < 1e-5));
        for z in [
            C64::new(4.0, 0.0),
            C64::new(-4.0, 0.0),
            C64::new(0.0, 2.0),
            C64::new(0.0, -2.0),
            C64::new(-3.0, 1e-300),
            C64::new(1.0, -7.0),
        ] {
            let r = csqrt(z);
            assert!(
                (r * r - z).norm() <= 4.0 * f64::EPSILON * z.norm() && r.re >= 0.0,
                "sqrt {z}: {r}"
            );
            assert!(
                (r - z.sqrt()).norm() <= 4.0 * f64::EPSILON * r.norm(),
                "sqrt {z}: {r} vs {}",
                z.sqrt()
            );
        }
        // Zero and 1×1.
        assert_eq!(small_eigenvalues([[z; 4]; 4]).unwrap(), [z; 4]);
        assert_eq!(small_eigenvalues([[j]]).unwrap(), [j]);
        // Random: the spectral radius agrees with nalgebra's Schur.
        for _ in 0..200 {
            let a = Matrix6::from_fn(|_, _| C64::new(lcg(&mut seed), lcg(&mut seed)));
            let rows: [[C64; 6]; 6] = std::array::from_fn(|r| std::array::from_fn(|c| a[(r, c)]));
            let mine = small_eigenvalues(rows)
                .unwrap()
                .iter()
                .map(|z| z.norm())
                .fold(0.0, f64::max);
            let theirs = nalgebra::linalg::Schur::new(a)
                .eigenvalues()
                .unwrap()
                .iter()
                .map(|z| z.norm())
                .fold(0.0, f64::max);
            assert!(
                (mine - theirs).abs() <= 1e-13 * theirs,
                "{mine} vs {theirs}"
            );
        }
    }

    #[test]
    fn dot_and_axpy_match_plain_loops() {
        let x: Vec<f64> = (0..37).map(|i| (i as f64 * 0.37).sin()).collect();
        let re: Vec<f64> = (0..37).map(|i| (i as f64 * 0.11).cos()).collect();
        let im: Vec<f64> = (0..37).map(|i| i as f64 * 0.01).collect();
        let (a, b) = dot_complex(&x, &re, &im);
        let ea: f64 = x.iter().zip(&re).map(|(p, q)| p * q).sum();
        let eb: f64 = x.iter().zip(&im).map(|(p, q)| p * q).sum();
        assert!((a - ea).abs() < 1e-13 && (b - eb).abs() < 1e-13);
        let (mut yr, mut yi) = (re.clone(), im.clone());
        axpy_complex(&x, 2.0, -3.0, &mut yr, &mut yi);
        for i in 0..37 {
            assert!((yr[i] - (re[i] + 2.0 * x[i])).abs() < 1e-15);
            assert!((yi[i] - (im[i] - 3.0 * x[i])).abs() < 1e-15);
        }
    }
}
