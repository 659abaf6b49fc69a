//! Eq. 25 solved by one dense factorisation of the (6 + n) system per frequency: the general
//! path for a full modal damping matrix β.
//!
//! The system is complex symmetric, so it is factored as `L D Lᵀ` without pivoting
//! ([`ldlt`], half the work of an LU), with faer's partial-pivoting LU for the frequencies where
//! that declines (a negligible pivot or growth). Each rayon job keeps one [`Workspace`] for all
//! its chunks of frequencies: the system, the right-hand sides, the permutation and faer's
//! scratch memory are allocated once and reused, and both factorisations run sequentially (the
//! frequencies are already spread over the threads: one level of parallelism). Several load
//! cases share the factorisation.

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::lu::partial_pivoting::{factor, solve};
use faer::{Mat, Par};
use nalgebra::Vector6;

use crate::C64;
use crate::condition;
use crate::coupling::{MountBlocks, interface_displacement, modal_load};
use crate::error::{Error, Result};
use crate::linalg::axpy_complex;
use crate::linalg::{all_finite, columns_mut, norm1};
use crate::problem::{ModalDamping, Problem, SweepInput};
use crate::simd::dispatch;
use crate::solve::{ChunkOut, FrequencyOut, ldlt};

const ZERO: C64 = C64 { re: 0.0, im: 0.0 };

/// Buffers of the dense path, reused across the frequencies of a chunk.
pub struct Workspace {
    blocks: MountBlocks,
    /// The (6 + n) × (6 + n) matrix of eq. 25, factored in place.
    system: Mat<C64>,
    /// (6 + n) × cases right-hand sides, then solutions.
    rhs: Mat<C64>,
    /// `K̂^cc Φ_a`, 3Nm × n, row-major, real and imaginary parts apart.
    kcc_re: Vec<f64>,
    kcc_im: Vec<f64>,
    g: Vec<C64>,
    interface: Vec<C64>,
    forces: Vec<C64>,
    perm: Vec<usize>,
    perm_inv: Vec<usize>,
    scratch: MemBuffer,
    /// The equilibration of the system and a vector for the condition estimate.
    rows: Vec<f64>,
    cols: Vec<f64>,
    sums: Vec<f64>,
    x: Vec<C64>,
}

#[cfg(test)]
thread_local! {
    /// Dense workspaces made on this thread (tests count them).
    pub(crate) static MADE: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

impl Workspace {
    pub fn new(problem: &Problem, cases: usize) -> Self {
        #[cfg(test)]
        MADE.with(|made| made.set(made.get() + 1));
        let (n, m) = (problem.n_modes(), problem.n_interface());
        let size = 6 + n;
        let req = StackReq::any_of(&[
            factor::lu_in_place_scratch::<usize, C64>(size, size, Par::Seq, Default::default()),
            // Two columns at least: the condition estimate solves two vectors at once.
            solve::solve_in_place_scratch::<usize, C64>(size, cases.max(2), Par::Seq),
        ]);
        Self {
            blocks: MountBlocks::new(problem.n_mounts()),
            system: Mat::zeros(size, size),
            rhs: Mat::zeros(size, cases),
            kcc_re: vec![0.0; m * n],
            kcc_im: vec![0.0; m * n],
            g: vec![ZERO; n],
            interface: vec![ZERO; m],
            forces: vec![ZERO; m],
            perm: vec![0; size],
            perm_inv: vec![0; size],
            scratch: MemBuffer::new(req),
            rows: vec![0.0; size],
            cols: vec![0.0; size],
            sums: vec![0.0; size],
            x: vec![ZERO; 2 * size],
        }
    }

    /// Whether this workspace has the sizes `problem` and `cases` need (its buffers are scratch,
    /// filled again at every frequency, so any problem of the same sizes may use it).
    pub fn fits(&self, problem: &Problem, cases: usize) -> bool {
        self.system.nrows() == 6 + problem.n_modes()
            && self.rhs.ncols() == cases
            && self.kcc_re.len() == problem.n_interface() * problem.n_modes()
    }
}

dispatch!(
    /// Solves every frequency of `chunk` by the dense factorisation, in the workspace `ws` (made
    /// on first use; the sweep keeps one per thread until it ends: it holds the (6 + n)² system).
    pub fn solve_chunk(problem: &Problem, input: &SweepInput<'_>, chunk: &mut ChunkOut<'_>, ws: &mut Option<Workspace>) -> Result<()> => solve_chunk_body
);

dispatch!(
    /// One frequency by the dense route, in the workspace `ws` (made on first use): the other
    /// routes' fallback at a frequency they cannot solve to full precision.
    pub(crate) fn solve_one(problem: &Problem, input: &SweepInput<'_>, j: usize, ws: &mut Option<Workspace>, out: &mut FrequencyOut<'_>) -> Result<()> => solve_one_body
);

#[inline(always)]
fn solve_one_body(
    problem: &Problem,
    input: &SweepInput<'_>,
    j: usize,
    ws: &mut Option<Workspace>,
    out: &mut FrequencyOut<'_>,
) -> Result<()> {
    let ws = ws.get_or_insert_with(|| Workspace::new(problem, input.cases));
    solve_frequency(problem, input, j, ws, out)
}

#[inline(always)]
fn solve_chunk_body(
    problem: &Problem,
    input: &SweepInput<'_>,
    chunk: &mut ChunkOut<'_>,
    ws: &mut Option<Workspace>,
) -> Result<()> {
    let ws = ws.get_or_insert_with(|| Workspace::new(problem, input.cases));
    for i in 0..chunk.len {
        // A (6 + n)³ factorisation per frequency: a long chunk for a large basis.
        if chunk.cancel.is_set() {
            return Err(crate::Error::Cancelled);
        }
        solve_frequency(problem, input, chunk.start + i, ws, &mut chunk.at(i))?;
    }
    Ok(())
}

/// Fills `ws.system` with the matrix of eq. 25 at angular frequency ω:
/// `[[K^p − ω² M^p, −K̂^pc Φ_a], [−Φ_aᵀ K̂^cp, Λ + jωβ + Φ_aᵀ K̂^cc Φ_a − ω² I]]`.
/// The chassis block, the O(n²·3Nm) part, is built a column at a time from real-by-complex
/// products (Φ_a stays real), vectorised by the caller's target features.
#[inline(always)]
fn assemble(problem: &Problem, omega: f64, ws: &mut Workspace, lower_only: bool) {
    let (n, m) = (problem.n_modes(), problem.n_interface());
    let phi = &problem.phi_attach_rows;
    let b = &ws.blocks;
    let s = &mut ws.system;
    let pt = b.powertrain_dynamic_stiffness(problem, omega);
    for c in 0..6 {
        for r in 0..6 {
            s[(r, c)] = pt[(r, c)];
        }
    }
    // −K̂^pc Φ_a (6 × n) and its transpose (every k_i is symmetric).
    for k in 0..n {
        for r in 0..6 {
            let mut v = ZERO;
            for (i, kpc) in b.kpc.iter().enumerate() {
                for d in 0..3 {
                    v += kpc[(r, d)] * phi[(3 * i + d) * n + k];
                }
            }
            s[(r, 6 + k)] = -v;
            s[(6 + k, r)] = -v;
        }
    }
    // X = K̂^cc Φ_a (3Nm × n, row-major).
    for (i, km) in b.k.iter().enumerate() {
        for d in 0..3 {
            let a = 3 * i + d;
            let (x_re, x_im) = (
                &mut ws.kcc_re[a * n..(a + 1) * n],
                &mut ws.kcc_im[a * n..(a + 1) * n],
            );
            x_re.fill(0.0);
            x_im.fill(0.0);
            for e in 0..3 {
                let kde = km[(d, e)];
                axpy_complex(
                    &phi[(3 * i + e) * n..(3 * i + e + 1) * n],
                    kde.re,
                    kde.im,
                    x_re,
                    x_im,
                );
            }
        }
    }
    // Column j of the chassis block: jω β[:, j] + Σ_a X[a, j] Φ_a[a, :]ᵀ + (ω_j² − ω²) e_j, eight
    // rows at a time with the 3Nm sums in registers, written once.
    const B: usize = 8;
    for j in 0..n {
        let beta_col: Option<&[f64]> = match &problem.damping {
            ModalDamping::Full(beta) => Some(
                beta.col(j)
                    .try_as_col_major()
                    .expect("faer matrices are column-major")
                    .as_slice(),
            ),
            ModalDamping::Diagonal(_) => None,
        };
        let col = &mut s
            .col_mut(6 + j)
            .try_as_col_major_mut()
            .expect("faer matrices are column-major")
            .as_slice_mut()[6..];
        // Full blocks with a constant width (accumulators stay in registers), then the tail. For
        // L D Lᵀ only the lower triangle is read: the blocks from the one holding the diagonal.
        let full = n / B * B;
        let first = if lower_only { (j / B * B).min(full) } else { 0 };
        for i0 in (first..full).step_by(B) {
            let mut re = [0.0; B];
            let mut im = [0.0; B];
            if let Some(bc) = beta_col {
                let bc = &bc[i0..i0 + B];
                for l in 0..B {
                    im[l] = omega * bc[l];
                }
            }
            for a in 0..m {
                let (xr, xi) = (ws.kcc_re[a * n + j], ws.kcc_im[a * n + j]);
                let row = &phi[a * n + i0..a * n + i0 + B];
                for l in 0..B {
                    re[l] += xr * row[l];
                    im[l] += xi * row[l];
                }
            }
            for l in 0..B {
                col[i0 + l] = C64::new(re[l], im[l]);
            }
        }
        for i in full..n {
            let mut v = C64::new(0.0, beta_col.map_or(0.0, |bc| omega * bc[i]));
            for a in 0..m {
                v += C64::new(ws.kcc_re[a * n + j], ws.kcc_im[a * n + j]) * phi[a * n + i];
            }
            col[i] = v;
        }
        let wk = problem.omega_modes[j];
        let diagonal_damping = match &problem.damping {
            ModalDamping::Diagonal(beta) => omega * beta[j],
            ModalDamping::Full(_) => 0.0,
        };
        col[j] += C64::new(wk * wk - omega * omega, diagonal_damping);
    }
}

/// The largest |re| + |im| of a symmetric matrix and whether it holds a NaN, in one vectorisable
/// pass over its lower triangle (the only part `assemble(.., lower_only)` writes).
#[inline(always)]
fn max_norm1_and_nan(a: faer::MatRef<'_, C64>) -> (f64, bool) {
    let mut acc = [0.0_f64; 8];
    let mut nan = false;
    for c in 0..a.ncols() {
        let col = &a
            .col(c)
            .try_as_col_major()
            .expect("faer matrices are column-major")
            .as_slice()[c..];
        for chunk in col.chunks(8) {
            for (l, z) in chunk.iter().enumerate() {
                let v = z.re.abs() + z.im.abs();
                nan |= v.is_nan();
                acc[l] = if v > acc[l] { v } else { acc[l] };
            }
        }
    }
    (acc.iter().fold(0.0, |m, &v| if v > m { v } else { m }), nan)
}

#[inline(always)]
fn solve_frequency(
    problem: &Problem,
    input: &SweepInput<'_>,
    j: usize,
    ws: &mut Workspace,
    out: &mut FrequencyOut<'_>,
) -> Result<()> {
    let (n, m, cases) = (problem.n_modes(), problem.n_interface(), input.cases);
    let omega = input.omega(j);
    let frequency_hz = input.frequencies_hz[j];
    let singular = Error::Singular {
        what: "the coupled system (eq. 25)",
        frequency_hz,
    };
    ws.blocks.evaluate(
        problem,
        input.mount_properties_at(j, problem.n_mounts()),
        omega,
    );
    assemble(problem, omega, ws, true);
    let load = input.powertrain_load_at(j);
    for c in 0..cases {
        for r in 0..6 {
            ws.rhs[(r, c)] = load[r * cases + c];
        }
    }
    if problem.n_loads() > 0 {
        // check_input allows a chassis load with one load case only.
        modal_load(
            problem,
            input.chassis_load_at(j, problem.n_loads()),
            &mut ws.g,
        );
        for k in 0..n {
            ws.rhs[(6 + k, 0)] = ws.g[k];
        }
    } else {
        for c in 0..cases {
            for k in 0..n {
                ws.rhs[(6 + k, c)] = ZERO;
            }
        }
    }
    // A pivot of U negligible against the largest entry of the matrix marks it singular (as
    // `linalg::checked_lu`; mixed units make this coarse, so the results are checked too).
    let (scale, nan) = max_norm1_and_nan(ws.system.as_ref());
    if nan || !(scale > 0.0) || !scale.is_finite() {
        return Err(singular);
    }
    // The system is complex symmetric: L D Lᵀ first (half the work of LU), the pivoted LU when it
    // declines (growth) or a pivot is negligible against the largest entry.
    let negligible = |system: &Mat<C64>| {
        (0..6 + n).any(|i| !(norm1(system[(i, i)]) > crate::tolerances::NEGLIGIBLE_PIVOT * scale))
    };
    // The singularity test proper: the estimated equilibrated condition number (symmetric
    // equilibration, from the lower triangle). The system is complex symmetric, so
    // A⁻ᴴ x = conj(A⁻¹ conj(x)) and solves with A are enough.
    let size = 6 + n;
    let norm = {
        let s = ws.system.as_ref();
        let lower = |j: usize| {
            &s.col(j)
                .try_as_col_major()
                .expect("faer matrices are column-major")
                .as_slice()[j..]
        };
        condition::equilibrate_symmetric(size, lower, &mut ws.rows, &mut ws.cols, &mut ws.sums)
    };
    if !norm.is_finite() {
        return Err(singular);
    }
    let mut x = std::mem::take(&mut ws.x);
    let conjugate = |x: &mut [C64]| x.iter_mut().for_each(|v| *v = v.conj());
    let condition = if ldlt::factor_in_place(ws.system.as_mut()) && !negligible(&ws.system) {
        ldlt::solve_in_place(ws.system.as_ref(), ws.rhs.as_mut());
        let f = ws.system.as_ref();
        let solve = |x: &mut [C64]| ldlt::solve_vectors_in_place(f, x);
        condition::estimate_condition(
            size,
            &ws.rows,
            &ws.cols,
            norm,
            &mut x,
            solve,
            |x: &mut [C64]| {
                conjugate(x);
                solve(x);
                conjugate(x);
            },
        )
    } else {
        assemble(problem, omega, ws, false);
        let stack = MemStack::new(&mut ws.scratch);
        let (_, perm) = factor::lu_in_place(
            ws.system.as_mut(),
            &mut ws.perm,
            &mut ws.perm_inv,
            Par::Seq,
            stack,
            Default::default(),
        );
        if negligible(&ws.system) {
            ws.x = x;
            return Err(singular);
        }
        let f = ws.system.as_ref();
        solve::solve_in_place(f, f, perm, ws.rhs.as_mut(), Par::Seq, &mut *stack);
        let solve = |x: &mut [C64]| {
            solve::solve_in_place(f, f, perm, columns_mut(x, size), Par::Seq, &mut *stack)
        };
        let solve = std::cell::RefCell::new(solve);
        condition::estimate_condition(
            size,
            &ws.rows,
            &ws.cols,
            norm,
            &mut x,
            |x| (solve.borrow_mut())(x),
            |x: &mut [C64]| {
                conjugate(x);
                (solve.borrow_mut())(x);
                conjugate(x);
            },
        )
    };
    ws.x = x;
    if condition::is_singular(condition) {
        return Err(singular);
    }

    for c in 0..cases {
        let x = ws
            .rhs
            .col(c)
            .try_as_col_major()
            .expect("faer matrices are column-major")
            .as_slice();
        let q_p = Vector6::from_column_slice(&x[..6]);
        let modal = &x[6..];
        for r in 0..6 {
            out.powertrain[r * cases + c] = x[r];
        }
        if !out.modal.is_empty() {
            for (k, &v) in modal.iter().enumerate() {
                out.modal[k * cases + c] = v;
            }
        }
        for r in 0..problem.n_outputs() {
            let phi = &problem.phi_output_rows[r * n..(r + 1) * n];
            out.outputs[r * cases + c] = modal.iter().zip(phi).map(|(&q, &p)| q * p).sum();
        }
        interface_displacement(problem, modal, &mut ws.interface);
        ws.blocks.mount_forces(&q_p, &ws.interface, &mut ws.forces);
        for a in 0..m {
            out.forces[a * cases + c] = ws.forces[a];
        }
    }
    if all_finite(out.powertrain)
        && all_finite(out.modal)
        && all_finite(out.outputs)
        && all_finite(out.forces)
    {
        Ok(())
    } else {
        Err(Error::NonFinite {
            what: "the coupled response",
            frequency_hz,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problem::SweepInput;
    use crate::solve::Method;
    use crate::solve::test_support::random_problem;
    use crate::sweep::frequency_response;

    /// Where L D Lᵀ declines, the pivoted LU solves the same system: an undamped model (no modal,
    /// viscous or hysteretic damping, so no positive definite imaginary part) at the frequency
    /// where the first pivot K^p_00 − ω² M^p_00 vanishes, against the interface elimination.
    #[test]
    fn pivoted_lu_takes_over_where_ldlt_declines() {
        let (problem, mut props) = random_problem(3, 12, 3, false, 0.0);
        for p in &mut props {
            p.damping = [0.0; 3];
            p.loss_factor = 0.0;
        }
        let mut blocks = MountBlocks::new(problem.n_mounts());
        blocks.evaluate(&problem, &props, 0.0);
        let omega = (blocks.kp[(0, 0)].re / problem.mass_matrix[(0, 0)]).sqrt();
        let freqs = [omega / (2.0 * std::f64::consts::PI), 7.3];
        let fp: Vec<C64> = [10.0, 0.0, 5.0, 220.0, 3.0, 1.0]
            .map(|v| C64::new(v, 0.0))
            .to_vec();
        let fc = [C64::new(100.0, 0.0); 2];
        let input = SweepInput {
            frequencies_hz: &freqs,
            mount_properties: &props,
            powertrain_load: &fp,
            chassis_load: &fc,
            cases: 1,
            modal: true,
        };

        let ModalDamping::Diagonal(beta) = &problem.damping else {
            unreachable!()
        };
        let full = Problem {
            damping: ModalDamping::Full(faer::Mat::from_fn(12, 12, |i, j| {
                if i == j { beta[i] } else { 0.0 }
            })),
            // The dense route, the reference.
            route_request: crate::problem::RouteRequest::Dense,
            ..problem.clone()
        };
        // The first frequency's system is one L D Lᵀ declines, the second one it factors.
        let mut ws = Workspace::new(&full, 1);
        for (f, declined) in [(freqs[0], true), (freqs[1], false)] {
            let w = 2.0 * std::f64::consts::PI * f;
            ws.blocks.evaluate(&full, &props, w);
            assemble(&full, w, &mut ws, true);
            assert_eq!(
                !ldlt::factor_in_place(ws.system.as_mut()),
                declined,
                "at {f} Hz"
            );
        }
        let dense = frequency_response(&full, &input, Method::Exact).unwrap();
        let interface = frequency_response(&problem, &input, Method::Exact).unwrap();
        for (name, a, b) in [
            ("modal", &dense.modal, &interface.modal),
            ("powertrain", &dense.powertrain, &interface.powertrain),
        ] {
            let num: f64 = a
                .iter()
                .zip(b.iter())
                .map(|(x, y)| (x - y).norm_sqr())
                .sum();
            let den: f64 = b.iter().map(|y| y.norm_sqr()).sum();
            assert!(
                (num / den).sqrt() < 1e-11,
                "{name}: {:e}",
                (num / den).sqrt()
            );
        }
    }
}
