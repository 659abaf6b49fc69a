//! Small dense complex LU for the per-frequency interface systems, and helpers around faer.
//!
//! The interface system has size 6 + 3·Nm (+ the few modes near an undamped resonance): too
//! small for faer's blocked LU to pay off and variable in size, so it gets a plain LU with
//! scaled partial pivoting on a reusable buffer (no allocation per frequency).

use faer::linalg::solvers::{PartialPivLu, Solve};
use faer::{Mat, MatRef};

use crate::C64;

/// A pivot this small relative to its row's largest original entry marks the matrix singular:
/// beyond it the solution would carry no correct digit worth reporting.
const RELATIVE_PIVOT_TOLERANCE: f64 = 1e-13;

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
}

/// Returned by [`SmallLu::factor`] when a pivot vanishes.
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
    }

    #[inline(always)]
    pub fn set(&mut self, row: usize, col: usize, value: C64) {
        self.a[row * self.size + col] = value;
    }

    #[inline(always)]
    pub fn add(&mut self, row: usize, col: usize, value: C64) {
        self.a[row * self.size + col] += value;
    }

    /// Factors in place with scaled partial pivoting (rows have mixed units: N/m, N·m/rad and
    /// dimensionless interface rows, so pivots are compared relative to their row).
    #[inline(always)]
    pub fn factor(&mut self) -> Result<(), SingularMatrix> {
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
}

/// faer's partial-pivoting LU of A, or `Err` when a pivot of U is negligible against the
/// largest entry of A (mixed units make this a coarse test, so the callers also check their
/// results for finiteness).
pub fn checked_lu(a: MatRef<'_, C64>) -> Result<PartialPivLu<C64>, SingularMatrix> {
    let scale = max_norm1(a);
    if !(scale > 0.0) || !scale.is_finite() {
        return Err(SingularMatrix);
    }
    let lu = a.partial_piv_lu();
    let u = lu.U();
    if (0..u.nrows()).any(|i| !(norm1(u[(i, i)]) > 1e-15 * scale)) {
        return Err(SingularMatrix);
    }
    Ok(lu)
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

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(state: &mut u64) -> f64 {
        *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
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
        let mut b: Vec<C64> = (0..n).map(|i| (0..n).map(|j| a[i * n + j] * x[j]).sum()).collect();
        lu.factor().unwrap();
        lu.solve(&mut b);
        let err: f64 = b.iter().zip(&x).map(|(p, q)| (p - q).norm()).fold(0.0, f64::max);
        assert!(err < 1e-12 * n as f64, "error {err}");
    }

    #[test]
    fn small_lu_reports_singular() {
        let mut lu = SmallLu::default();
        lu.reset(3);
        for (i, j, v) in [(0, 0, 1.0), (0, 1, 2.0), (1, 0, 2.0), (1, 1, 4.0), (2, 2, 1.0)] {
            lu.set(i, j, C64::new(v, 0.0));
        }
        assert_eq!(lu.factor(), Err(SingularMatrix));
    }
}
