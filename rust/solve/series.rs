//! The coupling-matrix approximations at one frequency (eqs. 30-40) and ρ(D).
//!
//! D is never formed: `A x = Z^p K̂^pc (Φ_a x)` and `B y = Z^c Φ_aᵀ (K̂^cp y)` cost O(n·Nm)
//! each, with Z^c applied through [`ChassisImpedance`].

use nalgebra::{Matrix6, Vector6};

use crate::C64;
use crate::coupling::{
    MountBlocks, interface_displacement, modal_load, powertrain_impedance, project_interface,
    spectral_radius_of_product,
};
use crate::error::{Error, Result};
use crate::problem::{Problem, Route, SweepInput};
use crate::solve::chassis::ChassisImpedance;
use crate::solve::{ChunkOut, FrequencyOut, Method, check_finite, recover_outputs_and_forces};

const ZERO: C64 = C64 { re: 0.0, im: 0.0 };
use crate::tolerances::SERIES_DIVERGED;

/// Buffers reused across the frequencies of a chunk: no allocation per application of A or B.
pub struct Workspace {
    blocks: MountBlocks,
    /// The problem's route, resolved once for the chunk (it may compute the complex modes).
    route: Route,
    /// 3·Nm-long scratch: interface vectors of A and B, and those of the low-rank Z^c.
    u: Vec<C64>,
    f: Vec<C64>,
    t: Vec<C64>,
    r: Vec<C64>,
    /// n-long: blocked chassis response, B Q0, B A q0, the Neumann terms.
    q0_c: Vec<C64>,
    b_q0: Vec<C64>,
    ba_q0: Vec<C64>,
    next_c: Vec<C64>,
}

impl Workspace {
    /// Buffers for a sweep of `frequencies` frequencies (which decides the route, see
    /// [`Problem::route_for`]).
    pub fn new(problem: &Problem, frequencies: usize) -> Self {
        let (n, m) = (problem.n_modes(), problem.n_interface());
        Self {
            blocks: MountBlocks::new(problem.n_mounts()),
            route: problem.route_for(frequencies),
            u: vec![ZERO; m],
            f: vec![ZERO; m],
            t: vec![ZERO; m],
            r: vec![ZERO; m],
            q0_c: vec![ZERO; n],
            b_q0: vec![ZERO; n],
            ba_q0: vec![ZERO; n],
            next_c: vec![ZERO; n],
        }
    }
}

/// The operators A and B of D = [[0, A], [B, 0]] at one frequency, with their scratch.
struct CouplingOperators<'a> {
    problem: &'a Problem,
    blocks: &'a MountBlocks,
    zp: Matrix6<C64>,
    zc: ChassisImpedance,
    u: &'a mut [C64],
    f: &'a mut [C64],
    t: &'a mut [C64],
    r: &'a mut [C64],
}

impl CouplingOperators<'_> {
    /// `A x = Z^p K̂^pc Φ_a x` (x: n).
    fn a_times(&mut self, x: &[C64]) -> Vector6<C64> {
        interface_displacement(self.problem, x, self.u);
        self.zp * self.blocks.kpc_times(self.u)
    }

    /// `B y = Z^c Φ_aᵀ K̂^cp y` (y: 6) into `out` (n).
    fn b_times(&mut self, y: &Vector6<C64>, out: &mut [C64]) {
        self.blocks.kcp_times(y, self.f);
        project_interface(self.problem, self.f, out);
        self.apply_zc(out);
    }

    /// `x ← Z^c x`.
    fn apply_zc(&mut self, x: &mut [C64]) {
        self.zc.apply(self.problem, self.blocks, x, self.t, self.r);
    }
}

/// ‖[Q; q]‖₂, scaled by the largest entry first so that the squares neither underflow (a load
/// of 1e-170 N) nor overflow (1e170 N): the stopping test compares two such norms and must
/// mean the same at any load level.
fn norm2(q: &Vector6<C64>, modal: &[C64]) -> f64 {
    let entries = || q.iter().chain(modal.iter());
    let scale = entries().fold(0.0_f64, |m, z| m.max(z.re.abs()).max(z.im.abs()));
    if !(scale > 0.0) || !scale.is_finite() {
        // 0, or ∞/NaN: returned as is (the caller's finiteness checks see the latter).
        return if scale == 0.0 { 0.0 } else { scale + f64::NAN };
    }
    let inv = 1.0 / scale;
    scale * entries().map(|z| (z * inv).norm_sqr()).sum::<f64>().sqrt()
}

/// The operators at angular frequency ω, for the mount blocks already in `ws.blocks`.
fn operators<'a>(
    problem: &'a Problem,
    ws: &'a mut Workspace,
    omega: f64,
    frequency_hz: f64,
    diagonal: bool,
) -> Result<(CouplingOperators<'a>, Scratch<'a>)> {
    let Workspace {
        blocks,
        route,
        u,
        f,
        t,
        r,
        q0_c,
        b_q0,
        ba_q0,
        next_c,
    } = ws;
    let zp = powertrain_impedance(blocks, problem, omega, frequency_hz)?;
    let zc = if diagonal {
        ChassisImpedance::diagonal(problem, blocks, omega, frequency_hz)?
    } else {
        ChassisImpedance::exact(problem, blocks, omega, frequency_hz, route)?
    };
    Ok((
        CouplingOperators {
            problem,
            blocks,
            zp,
            zc,
            u,
            f,
            t,
            r,
        },
        Scratch {
            q0_c,
            b_q0,
            ba_q0,
            next_c,
        },
    ))
}

/// The n-long buffers of one frequency.
struct Scratch<'a> {
    q0_c: &'a mut [C64],
    b_q0: &'a mut [C64],
    ba_q0: &'a mut [C64],
    next_c: &'a mut [C64],
}

/// Solves every frequency of `chunk` by one of the series methods.
pub fn solve_chunk(
    problem: &Problem,
    input: &SweepInput<'_>,
    method: Method,
    chunk: &mut ChunkOut<'_>,
) -> Result<()> {
    let mut ws = Workspace::new(problem, input.len());
    for i in 0..chunk.len {
        if chunk.cancel.is_set() {
            return Err(Error::Cancelled);
        }
        solve_frequency(
            problem,
            input,
            chunk.start + i,
            method,
            &mut chunk.at(i),
            &mut ws,
        )?;
    }
    Ok(())
}

/// Solves frequency `j` of the sweep by one of the series methods.
fn solve_frequency(
    problem: &Problem,
    input: &SweepInput<'_>,
    j: usize,
    method: Method,
    out: &mut FrequencyOut<'_>,
    ws: &mut Workspace,
) -> Result<()> {
    let n = problem.n_modes();
    let omega = input.omega(j);
    let frequency_hz = input.frequencies_hz[j];
    ws.blocks.evaluate(
        problem,
        input.mount_properties_at(j, problem.n_mounts()),
        omega,
    );
    let (mut ops, sc) = operators(problem, ws, omega, frequency_hz, method == Method::Diagonal)?;

    // Blocked responses x0 = (Q0, q0) = (Z^p F^p, Z^c Φᵀ F^c).
    let fp = Vector6::from_column_slice(input.powertrain_load_at(j));
    let q0_p = ops.zp * fp;
    let q0_c = sc.q0_c;
    modal_load(problem, input.chassis_load_at(j, problem.n_loads()), q0_c);
    ops.apply_zc(q0_c);

    let mut q_p = q0_p;
    out.modal.copy_from_slice(q0_c);
    match method {
        Method::Exact => unreachable!("the exact method has its own kernels"),
        Method::SecondOrder | Method::Diagonal => {
            // Q = (I + AB) Q0 + A q0 ; q = q0 + B Q0 + BA q0  (eqs. 36-38).
            let (b_q0, ba_q0) = (sc.b_q0, sc.ba_q0);
            ops.b_times(&q0_p, b_q0);
            let a_q0 = ops.a_times(q0_c);
            q_p += a_q0 + ops.a_times(b_q0);
            ops.b_times(&a_q0, ba_q0);
            for k in 0..n {
                out.modal[k] += b_q0[k] + ba_q0[k];
            }
        }
        Method::Neumann {
            order,
            tolerance,
            max_terms,
        } => {
            let limit = order.map_or(max_terms, |k| k + 1);
            let start = norm2(&q0_p, q0_c);
            let mut term_p = q0_p;
            // The current term lives in q0_c (no longer needed as such), the next in next_c.
            let (mut term_c, mut next_c) = (q0_c, sc.next_c);
            let mut terms = 1_u32;
            let mut converged = norm2(&term_p, term_c) <= tolerance * norm2(&q_p, out.modal);
            while (terms as usize) < limit && (order.is_some() || !converged) {
                // D [Qk; qk] = [A qk; B Qk].
                let next_p = ops.a_times(term_c);
                ops.b_times(&term_p, next_c);
                term_p = next_p;
                std::mem::swap(&mut term_c, &mut next_c);
                q_p += term_p;
                for k in 0..n {
                    out.modal[k] += term_c[k];
                }
                terms += 1;
                let (increment, sum) = (norm2(&term_p, term_c), norm2(&q_p, out.modal));
                if !increment.is_finite() || !sum.is_finite() {
                    // The terms or their sum overflowed: ρ(D) ≥ 1 here, the series diverges.
                    return Err(Error::Diverged {
                        frequency_hz,
                        terms,
                    });
                }
                converged = increment <= tolerance * sum;
                if order.is_none() && increment > SERIES_DIVERGED * start.max(f64::MIN_POSITIVE) {
                    break;
                }
            }
            if let Some(c) = out.converged.as_deref_mut() {
                *c = converged;
            }
            if let Some(t) = out.terms.as_deref_mut() {
                *t = terms;
            }
        }
    }
    recover_outputs_and_forces(problem, ops.blocks, &q_p, out, ops.u);
    check_finite(out, frequency_hz)
}

/// `ρ(D)` at frequencies `start .. start + out.len()` from the 6×6 product
/// `AB = Z^p K̂^pc (Φ_a Z^c Φ_aᵀ) K̂^cp`, Z^c applied as [`ChassisImpedance`] (the route for a
/// full β; [`super::radius`] routes).
pub fn spectral_radius_chunk(
    problem: &Problem,
    input: &SweepInput<'_>,
    start: usize,
    out: &mut [f64],
    cancel: &crate::solve::Cancel,
) -> Result<()> {
    let mut ws = Workspace::new(problem, input.len());
    for (i, rho) in out.iter_mut().enumerate() {
        if cancel.is_set() {
            return Err(Error::Cancelled);
        }
        *rho = spectral_radius(problem, input, start + i, &mut ws)?;
    }
    Ok(())
}

fn spectral_radius(
    problem: &Problem,
    input: &SweepInput<'_>,
    j: usize,
    ws: &mut Workspace,
) -> Result<f64> {
    let omega = input.omega(j);
    let frequency_hz = input.frequencies_hz[j];
    ws.blocks.evaluate(
        problem,
        input.mount_properties_at(j, problem.n_mounts()),
        omega,
    );
    let (mut ops, sc) = operators(problem, ws, omega, frequency_hz, false)?;
    // Columns of AB: A (B e_c) for the six unit vectors; through the complex modes
    // `Z^p K̂^pc (Φ_a Z^c Φ_aᵀ) K̂^cp e_c`, the middle factor on the 3·Nm interface only.
    let mut ab = Matrix6::<C64>::zeros();
    let b_col = sc.b_q0;
    for c in 0..6 {
        let mut e = Vector6::<C64>::zeros();
        e[c] = C64::new(1.0, 0.0);
        ops.blocks.kcp_times(&e, ops.f);
        if ops.zc.interface_apply(ops.f, ops.u) {
            let column = ops.zp * ops.blocks.kpc_times(ops.u);
            ab.set_column(c, &column);
            continue;
        }
        ops.b_times(&e, b_col);
        ab.set_column(c, &ops.a_times(b_col));
    }
    let rho = spectral_radius_of_product(&ab, frequency_hz)?;
    if rho.is_finite() {
        Ok(rho)
    } else {
        Err(Error::NonFinite {
            what: "the spectral radius",
            frequency_hz,
        })
    }
}
