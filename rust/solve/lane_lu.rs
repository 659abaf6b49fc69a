//! The per-lane LU with scaled partial pivoting of the batched kernels: the general form's
//! (6 + 3Nm) interface system, and the compliance form's 6 × 6 system where its symmetric
//! factors would grow.

use crate::solve::lanes::{all_above, all_positive_finite, lanes, Cv, LANES, V};
use crate::tolerances::RELATIVE_PIVOT_TOLERANCE;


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
