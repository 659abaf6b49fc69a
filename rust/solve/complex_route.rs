//! The exact solution through the chassis's complex modes ([`crate::complex_modes`]): the route
//! of a full modal damping β (and of a diagonal one on request).
//!
//! At each frequency the chassis receptances on the rows that matter are sums over the poles,
//! `d_r = 1 / (a_r (jω − λ_r))`: `H = Φ_a Z₀⁻¹ Φ_aᵀ = Σ_r d_r w_r w_rᵀ` (the packed pairs, as
//! real-by-complex AXPYs over the 2n pseudo-modes), and the chassis load's displacements at the
//! mounts. The (6 + 3Nm) interface system of the elimination route
//! ([`crate::solve::scalar::interface_system`]) gives the CG motion and the mount forces `f`;
//! the complex modal coordinates are `η_r = d_r (w_rᵀ f + u_rᵀ g)`, the outputs `Σ_r Φ_o u_r η_r`
//! (O(k·2n)) and, when asked for, `q = Σ_r u_r η_r` for all the chunk's frequencies at once, one
//! real matrix product with the real columns of the modes.
//!
//! A pole near jω by the elimination route's own test ([`crate::solve::chassis::near_poles`],
//! `near_resonance` on `a_r (jω − λ_r)`) is left out of the sums and kept as an unknown of the
//! system, with its row `a_r (jω − λ_r) η_r − w_rᵀ f = u_rᵀ g` (as the diagonal route keeps its
//! modes near resonance). A frequency with more such poles than the border holds, or whose
//! system is singular, is solved by the dense route ([`dense::solve_one`]).

use std::sync::Arc;

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use nalgebra::Vector6;

use crate::C64;
use crate::complex_modes::{ComplexModes, Receptance, Rows, receptance_at};
use crate::coupling::MountBlocks;
use crate::error::{Error, Result};
use crate::linalg::{SmallLu, all_finite};
use crate::problem::{Problem, SweepInput};
use crate::simd::dispatch;
use crate::solve::border::BORDER_MAX;
use crate::solve::chassis::{near_poles, pole_impedance};
use crate::solve::scalar::interface_system;
use crate::solve::{ChunkOut, dense};

const ZERO: C64 = C64 { re: 0.0, im: 0.0 };

/// The rows and columns of the poles kept as unknowns (after the interface system of
/// `interface_system`, of size 6 + m): column `6 + m + j` holds `−w_r` in the interface rows
/// (`u = H f + u0 + Σ w_r η_r`), row `6 + m + j` is `a_r (jω − λ_r) η_r − w_rᵀ f = u_rᵀ g` with
/// the mount forces `f = K̂^cp Q − K̂^cc u`.
fn border_poles(
    modes: &ComplexModes,
    blocks: &MountBlocks,
    near: &[usize],
    omega: f64,
    lu: &mut SmallLu,
) {
    let m = 3 * blocks.k.len();
    for (j, &p) in near.iter().enumerate() {
        let (row, w) = (6 + m + j, &modes.attach[p * m..(p + 1) * m]);
        for a in 0..m {
            lu.set(6 + a, row, -w[a]);
        }
        for (i, (kpc, k)) in blocks.kpc.iter().zip(&blocks.k).enumerate() {
            let wi = [w[3 * i], w[3 * i + 1], w[3 * i + 2]];
            for col in 0..6 {
                // (K̂^cp)_{3i+d, col} = (T_iᵀ k_i)_{col, d}.
                let v = wi[0] * kpc[(col, 0)] + wi[1] * kpc[(col, 1)] + wi[2] * kpc[(col, 2)];
                lu.add(row, col, -v);
            }
            for e in 0..3 {
                let v = wi[0] * k[(0, e)] + wi[1] * k[(1, e)] + wi[2] * k[(2, e)];
                lu.add(row, 6 + 3 * i + e, v);
            }
        }
        lu.set(row, row, pole_impedance(modes, p, omega));
    }
}

/// Per-pole scratch of one solve, arrays of reals: X and Y, then the coefficients c1, c2.
#[derive(Default)]
struct PoleScratch {
    x_re: Vec<f64>,
    x_im: Vec<f64>,
    y_re: Vec<f64>,
    y_im: Vec<f64>,
}

/// Buffers of the route, reused across a chunk's frequencies.
pub struct Workspace {
    poles: PoleScratch,
    /// The poles near jω at the current frequency.
    near: Vec<usize>,
    blocks: MountBlocks,
    lu: SmallLu,
    rec: Receptance,
    rhs: Vec<C64>,
    forces: Vec<C64>,
    /// The pseudo-mode coefficients of q for the chunk (2n × 2·columns: real parts, then
    /// imaginary parts), and their product with the real mode columns (n × 2·columns).
    coefficients: Mat<f64>,
    product: Mat<f64>,
    solved: Vec<bool>,
    dense: Option<dense::Workspace>,
}

impl Workspace {
    pub fn new(problem: &Problem) -> Self {
        Self {
            poles: PoleScratch::default(),
            near: Vec::new(),
            blocks: MountBlocks::new(problem.n_mounts()),
            lu: SmallLu::default(),
            rec: Receptance::default(),
            rhs: Vec::new(),
            forces: vec![ZERO; problem.n_interface()],
            coefficients: Mat::zeros(0, 0),
            product: Mat::zeros(0, 0),
            solved: Vec::new(),
            dense: None,
        }
    }
}

dispatch!(
    /// Solves every frequency of `chunk` through the complex modes.
    pub fn solve_chunk(problem: &Problem, modes: &ComplexModes, rows: &Rows, input: &SweepInput<'_>, chunk: &mut ChunkOut<'_>, ws: &mut Workspace) -> Result<()> => solve_chunk_body
);

#[inline(always)]
fn solve_chunk_body(
    problem: &Problem,
    modes: &ComplexModes,
    rows: &Rows,
    input: &SweepInput<'_>,
    chunk: &mut ChunkOut<'_>,
    ws: &mut Workspace,
) -> Result<()> {
    let (n, m, k) = (
        problem.n_modes(),
        problem.n_interface(),
        problem.n_outputs(),
    );
    let (cases, l) = (input.cases, problem.n_loads());
    let poles = modes.n_poles();
    let columns = if input.modal { chunk.len * cases } else { 0 };
    let pseudo = modes.n_pseudo();
    if input.modal {
        ws.coefficients.resize_with(pseudo, 2 * columns, |_, _| 0.0);
        ws.coefficients.fill(0.0);
    }
    ws.solved.clear();
    ws.solved.resize(chunk.len, false);
    for i in 0..chunk.len {
        if chunk.cancel.is_set() {
            return Err(Error::Cancelled);
        }
        let j = chunk.start + i;
        let omega = input.omega(j);
        let frequency_hz = input.frequencies_hz[j];
        ws.blocks.evaluate(
            problem,
            input.mount_properties_at(j, problem.n_mounts()),
            omega,
        );
        let mut out = chunk.at(i);
        // Poles near jω stay unknowns of the system (their a_r (jω − λ_r) η_r rows), as the
        // diagonal route keeps its modes near resonance; more than a few: the dense route.
        near_poles(modes, &ws.blocks, omega, &mut ws.near);
        if ws.near.len() > BORDER_MAX {
            dense::solve_one(problem, input, j, &mut ws.dense, &mut out)?;
            continue;
        }
        let amplitudes = if l > 0 {
            input.chassis_load_at(j, l)
        } else {
            &[]
        };
        receptance_at(modes, rows, amplitudes, omega, &ws.near, &mut ws.rec);
        let size = 6 + m + ws.near.len();
        ws.lu.reset(size);
        interface_system(problem, &ws.blocks, &ws.rec.h, omega, &mut ws.lu);
        border_poles(modes, &ws.blocks, &ws.near, omega, &mut ws.lu);
        if ws.lu.factor().is_err() {
            // Singular or ill-conditioned here: the dense route decides (and says so).
            dense::solve_one(problem, input, j, &mut ws.dense, &mut out)?;
            continue;
        }
        let load = input.powertrain_load_at(j);
        let rec = &ws.rec;
        for c in 0..cases {
            ws.rhs.clear();
            ws.rhs.extend((0..6).map(|r| load[r * cases + c]));
            ws.rhs.extend_from_slice(&rec.u0);
            // The near poles' rows: their share of the chassis load, u_rᵀ g.
            ws.rhs.extend(
                ws.near
                    .iter()
                    .map(|&p| if l > 0 { rec.load_plus[p] } else { ZERO }),
            );
            ws.lu.solve(&mut ws.rhs);
            let q_p = Vector6::from_column_slice(&ws.rhs[..6]);
            ws.blocks
                .mount_forces(&q_p, &ws.rhs[6..6 + m], &mut ws.forces);
            for r in 0..6 {
                out.powertrain[r * cases + c] = ws.rhs[r];
            }
            for a in 0..m {
                out.forces[a * cases + c] = ws.forces[a];
            }
            let mut outputs = [ZERO; 16];
            let many = k > outputs.len();
            let mut spill = if many { vec![ZERO; k] } else { Vec::new() };
            let acc: &mut [C64] = if many { &mut spill } else { &mut outputs[..k] };
            let column = i * cases + c;
            // w = x + jy: wᵀf = X + jY and w̄ᵀf = X − jY with X = xᵀf, Y = yᵀf, over the
            // poles at once (attachment-major arrays).
            let sc = &mut ws.poles;
            for v in [&mut sc.x_re, &mut sc.x_im, &mut sc.y_re, &mut sc.y_im] {
                v.clear();
                v.resize(poles, 0.0);
            }
            for (a, fa) in ws.forces.iter().enumerate() {
                let (xa, ya) = (
                    &modes.attach_x[a * poles..(a + 1) * poles],
                    &modes.attach_y[a * poles..(a + 1) * poles],
                );
                let (xr, xi) = (&mut sc.x_re[..poles], &mut sc.x_im[..poles]);
                let (yr, yi) = (&mut sc.y_re[..poles], &mut sc.y_im[..poles]);
                for p in 0..poles {
                    xr[p] += xa[p] * fa.re;
                    xi[p] += xa[p] * fa.im;
                    yr[p] += ya[p] * fa.re;
                    yi[p] += ya[p] * fa.im;
                }
            }
            if l > 0 {
                for p in 0..poles {
                    // The chassis load's terms u_rᵀ g enter X ± jY as their mean and half-difference.
                    let (lp, lm) = (rec.load_plus[p], rec.load_minus[p]);
                    let (mean, half) = ((lp + lm) * 0.5, (lp - lm) * 0.5);
                    sc.x_re[p] += mean.re;
                    sc.x_im[p] += mean.im;
                    // half = jY' → Y' = −j·half.
                    sc.y_re[p] += half.im;
                    sc.y_im[p] -= half.re;
                }
            }
            // η₊ = d₊ (X + jY), η₋ = d₋ (X − jY); c1 = η₊ + η₋, c2 = j (η₊ − η₋) (in x, y).
            {
                let (pr, pi) = (&rec.plus_re[..poles], &rec.plus_im[..poles]);
                let (mr, mi) = (&rec.minus_re[..poles], &rec.minus_im[..poles]);
                let (xr, xi) = (&mut sc.x_re[..poles], &mut sc.x_im[..poles]);
                let (yr, yi) = (&mut sc.y_re[..poles], &mut sc.y_im[..poles]);
                for p in 0..poles {
                    let (tr, ti) = (xr[p] - yi[p], xi[p] + yr[p]);
                    let (br, bi) = (xr[p] + yi[p], xi[p] - yr[p]);
                    let (er, ei) = (pr[p] * tr - pi[p] * ti, pr[p] * ti + pi[p] * tr);
                    let (gr, gi) = (mr[p] * br - mi[p] * bi, mr[p] * bi + mi[p] * br);
                    xr[p] = er + gr;
                    xi[p] = ei + gi;
                    yr[p] = -(ei - gi);
                    yi[p] = er - gr;
                }
            }
            // The near poles' η₊ from the system (their d₊ was left out: η₊ = 0 so far).
            for (j, &p) in ws.near.iter().enumerate() {
                let eta = ws.rhs[6 + m + j];
                sc.x_re[p] += eta.re;
                sc.x_im[p] += eta.im;
                sc.y_re[p] -= eta.im;
                sc.y_im[p] += eta.re;
            }
            // Σ Φ_o u η over a pair = Re(Φ_o u) c1 + Im(Φ_o u) c2, real by complex.
            for (o, v) in acc.iter_mut().enumerate() {
                let (wr, wi) = (
                    &rows.output_re[o * poles..(o + 1) * poles],
                    &rows.output_im[o * poles..(o + 1) * poles],
                );
                let (mut sr, mut si) = (0.0, 0.0);
                for p in 0..poles {
                    sr += sc.x_re[p] * wr[p] + sc.y_re[p] * wi[p];
                    si += sc.x_im[p] * wr[p] + sc.y_im[p] * wi[p];
                }
                *v = C64::new(sr, si);
            }
            if input.modal {
                let (re, im) = ws.coefficients.as_mut().split_at_col_mut(columns);
                let (mut re, mut im) = (re.col_mut(column), im.col_mut(column));
                for p in 0..poles {
                    re[2 * p] = sc.x_re[p];
                    re[2 * p + 1] = sc.y_re[p];
                    im[2 * p] = sc.x_im[p];
                    im[2 * p + 1] = sc.y_im[p];
                }
            }
            for (o, v) in acc.iter().enumerate() {
                out.outputs[o * cases + c] = *v;
            }
        }
        if !(all_finite(out.powertrain) && all_finite(out.outputs) && all_finite(out.forces)) {
            return Err(Error::NonFinite {
                what: "the coupled response",
                frequency_hz,
            });
        }
        ws.solved[i] = true;
    }
    if !input.modal || !ws.solved.iter().any(|&s| s) {
        return Ok(());
    }
    // q = Σ_r u_r η_r for every frequency and case of the chunk: one real product, n × 2n by
    // 2n × 2·columns (faer is sequential here: the chunks are the parallelism).
    ws.product.resize_with(n, 2 * columns, |_, _| 0.0);
    matmul(
        ws.product.as_mut(),
        Accum::Replace,
        modes.shapes.as_ref(),
        ws.coefficients.as_ref(),
        1.0,
        Par::Seq,
    );
    for i in 0..chunk.len {
        if !ws.solved[i] {
            continue;
        }
        let out = chunk.at(i);
        for c in 0..cases {
            let column = i * cases + c;
            for q in 0..n {
                out.modal[q * cases + c] =
                    C64::new(ws.product[(q, column)], ws.product[(q, columns + column)]);
            }
        }
        if !all_finite(out.modal) {
            return Err(Error::NonFinite {
                what: "the coupled response",
                frequency_hz: input.frequencies_hz[chunk.start + i],
            });
        }
    }
    Ok(())
}

/// One frequency factored through the complex modes, then solved for any number of loads at
/// the CG and modal loads (the sensitivities' reduced receptance): the interface system with
/// the poles near jω as unknowns, as in the sweep.
pub(crate) struct PoleSolver {
    modes: Arc<ComplexModes>,
    rows: Rows,
    blocks: MountBlocks,
    lu: SmallLu,
    rec: Receptance,
    near: Vec<usize>,
    rhs: Vec<C64>,
    forces: Vec<C64>,
    load_plus: Vec<C64>,
    load_minus: Vec<C64>,
}

impl PoleSolver {
    pub(crate) fn new(problem: &Problem, modes: Arc<ComplexModes>) -> Self {
        let rows = Rows::new(
            &problem.phi_output,
            &Mat::zeros(0, problem.n_modes()),
            &modes,
        );
        Self {
            modes,
            rows,
            blocks: MountBlocks::new(problem.n_mounts()),
            lu: SmallLu::default(),
            rec: Receptance::default(),
            near: Vec::new(),
            rhs: Vec::new(),
            forces: vec![ZERO; problem.n_interface()],
            load_plus: Vec::new(),
            load_minus: Vec::new(),
        }
    }

    /// Factors frequency j; `Err` when more poles are near jω than the border holds or the
    /// system is singular (the caller then takes the dense route).
    pub(crate) fn factor(
        &mut self,
        problem: &Problem,
        input: &SweepInput<'_>,
        j: usize,
    ) -> Result<()> {
        let omega = input.omega(j);
        let singular = Error::Singular {
            what: "the coupled system (eq. 25)",
            frequency_hz: input.frequencies_hz[j],
        };
        self.blocks.evaluate(
            problem,
            input.mount_properties_at(j, problem.n_mounts()),
            omega,
        );
        near_poles(&self.modes, &self.blocks, omega, &mut self.near);
        if self.near.len() > BORDER_MAX {
            return Err(singular);
        }
        receptance_at(
            &self.modes,
            &self.rows,
            &[],
            omega,
            &self.near,
            &mut self.rec,
        );
        let m = problem.n_interface();
        self.lu.reset(6 + m + self.near.len());
        interface_system(problem, &self.blocks, &self.rec.h, omega, &mut self.lu);
        border_poles(&self.modes, &self.blocks, &self.near, omega, &mut self.lu);
        self.lu.factor().map_err(|_| singular)
    }

    /// After [`PoleSolver::factor`]: the response to a load `pt` at the CG (6) and a modal load
    /// `g` (n, or empty): the CG motion into `q_p`, the interface displacements into `u`, the
    /// outputs into `y`.
    pub(crate) fn solve(
        &mut self,
        pt: &[C64],
        g: &[C64],
        q_p: &mut [C64],
        u: &mut [C64],
        y: &mut [C64],
    ) {
        let modes = &self.modes;
        let (poles, m, k) = (modes.n_poles(), u.len(), y.len());
        // u_rᵀ g and ū_rᵀ g from the real columns Re u_r, Im u_r.
        self.load_plus.clear();
        self.load_minus.clear();
        for p in 0..poles {
            let (plus, minus) = if g.is_empty() {
                (ZERO, ZERO)
            } else {
                modes.project(p, g)
            };
            self.load_plus.push(plus);
            self.load_minus.push(minus);
        }
        let rec = &self.rec;
        self.rhs.clear();
        self.rhs.extend_from_slice(&pt[..6]);
        self.rhs.resize(6 + m, ZERO);
        for p in 0..poles {
            let (ep, em) = (
                rec.plus[p] * self.load_plus[p],
                rec.minus[p] * self.load_minus[p],
            );
            let w = &modes.attach[p * m..(p + 1) * m];
            for (r, wa) in self.rhs[6..6 + m].iter_mut().zip(w) {
                *r += wa * ep + wa.conj() * em;
            }
        }
        self.rhs
            .extend(self.near.iter().map(|&p| self.load_plus[p]));
        self.lu.solve(&mut self.rhs);
        q_p.copy_from_slice(&self.rhs[..6]);
        u.copy_from_slice(&self.rhs[6..6 + m]);
        let q = Vector6::from_column_slice(&self.rhs[..6]);
        self.blocks.mount_forces(&q, u, &mut self.forces);
        y.iter_mut().for_each(|v| *v = ZERO);
        for p in 0..poles {
            let w = &modes.attach[p * m..(p + 1) * m];
            let (mut fp, mut fm) = (ZERO, ZERO);
            for (wa, fa) in w.iter().zip(&self.forces) {
                fp += wa * fa;
                fm += wa.conj() * fa;
            }
            let eta_p = match self.near.iter().position(|&r| r == p) {
                Some(j) => self.rhs[6 + m + j],
                None => rec.plus[p] * (fp + self.load_plus[p]),
            };
            let eta_m = rec.minus[p] * (fm + self.load_minus[p]);
            let wo = &self.rows.output[p * k..(p + 1) * k];
            for (o, w) in y.iter_mut().zip(wo) {
                *o += w * eta_p + w.conj() * eta_m;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problem::{ModalDamping, Route, RouteRequest};
    use crate::solve::Method;
    use crate::solve::test_support::random_problem;
    use crate::sweep::frequency_response;

    fn rel_err(a: &[C64], b: &[C64]) -> f64 {
        let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).norm_sqr()).sum();
        let den: f64 = b.iter().map(|y| y.norm_sqr()).sum();
        (num / den.max(1e-300)).sqrt()
    }

    fn dense_of(problem: &Problem) -> Problem {
        let mut p = problem.clone();
        p.route_request = RouteRequest::Dense;
        p
    }

    /// Every output of the complex-mode route equals the dense factorisation: full β, an
    /// undamped mode of it hit exactly, a chassis load, several load cases, outputs only.
    #[test]
    fn complex_route_matches_the_dense_route() {
        for undamped in [false, true] {
            let (mut problem, props1) = random_problem(21, 14, 3, true, 0.0);
            if undamped {
                // Mode 5 without damping: a pole exactly on the axis.
                let ModalDamping::Full(beta) = &mut problem.damping else {
                    unreachable!()
                };
                for i in 0..14 {
                    beta[(5, i)] = 0.0;
                    beta[(i, 5)] = 0.0;
                }
            }
            assert!(matches!(problem.route(), Route::ComplexModes(_)));
            let mut freqs: Vec<f64> = (0..50).map(|i| 0.3 + 1.3 * i as f64).collect();
            freqs.push(problem.omega_modes[5] / (2.0 * std::f64::consts::PI));
            freqs.push(problem.omega_modes[9] / (2.0 * std::f64::consts::PI) * (1.0 + 1e-7));
            let f = freqs.len();
            let props: Vec<_> = (0..f).flat_map(|_| props1.iter().copied()).collect();
            let fp: Vec<C64> = (0..f)
                .flat_map(|_| [10.0, 0.0, 5.0, 220.0, 3.0, 1.0].map(|v| C64::new(v, 0.0)))
                .collect();
            let fc = vec![C64::new(100.0, 20.0); f];
            let input = SweepInput {
                frequencies_hz: &freqs,
                mount_properties: &props,
                powertrain_load: &fp,
                chassis_load: &fc,
                cases: 1,
                modal: true,
            };
            // On one thread, to count the dense workspaces: the poles near jω are unknowns of
            // the small system, not a dense solve.
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()
                .unwrap();
            let made = || pool.install(|| dense::MADE.with(|m| m.get()));
            let before = made();
            let fast = pool
                .install(|| frequency_response(&problem, &input, Method::Exact))
                .unwrap();
            assert_eq!(made(), before, "undamped {undamped}: a dense fallback ran");
            let dense = frequency_response(&dense_of(&problem), &input, Method::Exact).unwrap();
            let outputs_only = frequency_response(
                &problem,
                &SweepInput {
                    modal: false,
                    ..input
                },
                Method::Exact,
            )
            .unwrap();
            for (name, a, b) in [
                ("powertrain", &fast.powertrain, &dense.powertrain),
                ("modal", &fast.modal, &dense.modal),
                ("outputs", &fast.outputs, &dense.outputs),
                ("forces", &fast.mount_forces, &dense.mount_forces),
                ("outputs only", &outputs_only.outputs, &dense.outputs),
            ] {
                let e = rel_err(a, b);
                assert!(e < 1e-11, "undamped {undamped}: {name} differs by {e:e}");
            }
        }
        // Three load cases at once, no chassis load.
        let (problem, props) = random_problem(22, 10, 2, true, 0.0);
        let freqs: Vec<f64> = (0..30).map(|i| 1.0 + 2.0 * i as f64).collect();
        let fp: Vec<C64> = (0..18)
            .map(|i| C64::new(i as f64 - 4.0, 0.5 * i as f64))
            .collect();
        let input = SweepInput {
            frequencies_hz: &freqs,
            mount_properties: &props,
            powertrain_load: &fp,
            chassis_load: &[],
            cases: 3,
            modal: true,
        };
        let problem = problem
            .with_rows(problem.phi_output.clone(), faer::Mat::zeros(0, 10))
            .unwrap();
        let fast = frequency_response(&problem, &input, Method::Exact).unwrap();
        let dense = frequency_response(&dense_of(&problem), &input, Method::Exact).unwrap();
        for (a, b) in [
            (&fast.powertrain, &dense.powertrain),
            (&fast.modal, &dense.modal),
            (&fast.outputs, &dense.outputs),
            (&fast.mount_forces, &dense.mount_forces),
        ] {
            assert!(rel_err(a, b) < 1e-11);
        }
    }

    /// A diagonal β through its complex modes, on request, equals the modal elimination.
    #[test]
    fn a_diagonal_damping_on_request_equals_the_elimination() {
        let (problem, props) = random_problem(23, 16, 3, false, 0.03);
        let mut complex = problem.clone();
        complex.route_request = RouteRequest::ComplexModes;
        assert!(matches!(complex.route(), Route::ComplexModes(_)));
        assert!(matches!(problem.route(), Route::Elimination));
        let freqs: Vec<f64> = (0..40).map(|i| 0.5 + 1.5 * i as f64).collect();
        let fp = [1.0, 2.0, 3.0, 40.0, 5.0, 6.0].map(|v| C64::new(v, 0.0));
        let fc: Vec<C64> = Vec::new();
        let problem = problem
            .with_rows(problem.phi_output.clone(), faer::Mat::zeros(0, 16))
            .unwrap();
        let mut complex = problem.clone();
        complex.route_request = RouteRequest::ComplexModes;
        let input = SweepInput {
            frequencies_hz: &freqs,
            mount_properties: &props,
            powertrain_load: &fp,
            chassis_load: &fc,
            cases: 1,
            modal: true,
        };
        let a = frequency_response(&complex, &input, Method::Exact).unwrap();
        let b = frequency_response(&problem, &input, Method::Exact).unwrap();
        assert!(rel_err(&a.modal, &b.modal) < 1e-11);
        assert!(rel_err(&a.outputs, &b.outputs) < 1e-11);
    }

    /// The approximations and ρ(D) apply Z^c through the complex modes: equal to the dense LU.
    #[test]
    fn series_and_radius_match_the_dense_route() {
        let (problem, props) = random_problem(24, 12, 3, true, 0.0);
        let problem = problem
            .with_rows(problem.phi_output.clone(), faer::Mat::zeros(0, 12))
            .unwrap();
        let freqs: Vec<f64> = (0..30).map(|i| 0.5 + 2.1 * i as f64).collect();
        let fp = [1.0, 2.0, 3.0, 40.0, 5.0, 6.0].map(|v| C64::new(v, 0.0));
        let input = SweepInput {
            frequencies_hz: &freqs,
            mount_properties: &props,
            powertrain_load: &fp,
            chassis_load: &[],
            cases: 1,
            modal: true,
        };
        let dense = dense_of(&problem);
        for method in [
            Method::SecondOrder,
            Method::Neumann {
                order: Some(3),
                tolerance: 0.0,
                max_terms: 10,
            },
        ] {
            let a = frequency_response(&problem, &input, method).unwrap();
            let b = frequency_response(&dense, &input, method).unwrap();
            assert!(rel_err(&a.modal, &b.modal) < 1e-11, "{method:?}");
            assert!(rel_err(&a.powertrain, &b.powertrain) < 1e-11, "{method:?}");
        }
        let a = crate::sweep::spectral_radius(&problem, &input).unwrap();
        let b = crate::sweep::spectral_radius(&dense, &input).unwrap();
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() <= 1e-11 * y.max(1e-300), "{x} {y}");
        }
    }
}
