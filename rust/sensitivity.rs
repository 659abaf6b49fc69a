//! Exact derivatives of the coupled response with respect to mount design variables.
//!
//! With `x = (Q, q)` the solution of eq. 25, `A x = b`, and the mounts entering `A` as
//! `Σ_i G_iᵀ k_i G_i`, `G_i = [T_i | −Φ_i]` (the relative displacement `δ_i = G_i x` across
//! mount i), a variable p that changes the mounts' stiffness `k_i` (rates, damping, loss
//! factor, the turn of their axes) or their offsets from the CG (`T_i`) changes the response by
//!
//! ```text
//! A dx = −(dA) x = −Σ_i ( [dT_iᵀ f_i; 0] + G_iᵀ w_i ),   w_i = dk_i δ_i + k_i dT_i Q,
//! ```
//! with `f_i = k_i δ_i` the mount force: a load `−Σ_i (T_iᵀ w_i + dT_iᵀ f_i)` at the CG and the
//! forces `w_i` at the mounts' chassis nodes. Every variable's right-hand side lives in the
//! same 6 + 3Nm load DOFs, so one factorisation per frequency and the responses to the 6 + 3Nm
//! unit loads there (the reduced receptance) give the derivatives of every variable
//! ([`derivatives`]); the mount forces follow as `df_i = w_i + k_i (T_i dQ − du_i)`.
//!
//! A real objective `J` with `dJ = Re Σ_f gᵀ dX` over the responses X (CG motion, outputs,
//! mount forces) needs one adjoint solution per frequency instead ([`gradient`]): A is complex
//! symmetric, so `gᵀ dX = λᵀ (load of p)` with `λ = A⁻¹ c` the response to the load `c` that g
//! puts on the response DOFs, whatever the number of variables. That is one more sweep with a
//! load (the batched sweep computes it); [`gradient`] contracts it with each variable's load.
//!
//! Both run on the routes of the sweep: the interface elimination of [`crate::solve::scalar`]
//! (β diagonal, the modes near resonance kept as unknowns), the same elimination through the
//! chassis's complex modes ([`crate::solve::complex_route`], β full; the dense route at a
//! frequency it declines), or a dense factorisation of eq. 25, with the same singularity test.

use faer::Mat;
use faer::linalg::solvers::{PartialPivLu, SolveCore};
use nalgebra::{Vector3, Vector6};
use rayon::prelude::*;

use crate::C64;
use crate::coupling::{
    MountBlocks, chassis_dynamic_stiffness, modal_load, powertrain_modal_coupling,
};
use crate::error::{Error, Result, invalid};
use crate::linalg::{all_finite, checked_lu};
use crate::mount::{MountProperties, local_stiffness_derivative};
use crate::problem::{ModalDamping, Problem, Route as ProblemRoute, SweepInput};
use crate::simd::dispatch;
use crate::solve::{Cancel, complex_route, scalar};

const ZERO: C64 = C64 { re: 0.0, im: 0.0 };
/// Frequencies per parallel job.
const CHUNK: usize = 32;

/// How the design variables move the mounts: for variable p and mount i, the derivatives of its
/// local properties, of its offset from the CG (m per unit of the variable) and the angular
/// rate of its axes (`dR_i = W(spin) R_i`, rad per unit of the variable, global axes).
#[derive(Debug, Clone, Copy)]
pub struct DesignDerivatives<'a> {
    /// P, the number of variables.
    pub variables: usize,
    /// (F × P × Nm) or (P × Nm): the same at every frequency.
    pub properties: &'a [MountProperties],
    /// P × Nm.
    pub offsets: &'a [Vector3<f64>],
    /// P × Nm.
    pub spins: &'a [Vector3<f64>],
}

impl<'a> DesignDerivatives<'a> {
    /// Variable p's derivatives of the properties of every mount at frequency j.
    pub(crate) fn properties_at(
        &self,
        j: usize,
        p: usize,
        n_mounts: usize,
    ) -> &'a [MountProperties] {
        let per_frequency = self.variables * n_mounts;
        let j = if self.properties.len() == per_frequency {
            0
        } else {
            j
        };
        let start = j * per_frequency + p * n_mounts;
        &self.properties[start..start + n_mounts]
    }

    /// Checks a sweep's inputs against the problem and the arrays' lengths against them.
    pub(crate) fn check_against(&self, problem: &Problem, input: &SweepInput<'_>) -> Result<()> {
        problem.check_input(input)?;
        self.check(input.len(), problem.n_mounts())
    }

    /// Checks the arrays' lengths against F frequencies and `n_mounts` mounts.
    pub(crate) fn check(&self, frequencies: usize, n_mounts: usize) -> Result<()> {
        let per_frequency = self.variables * n_mounts;
        if self.properties.len() != per_frequency
            && self.properties.len() != frequencies * per_frequency
        {
            return Err(invalid(
                "design derivatives: expected (F, P, Nm) or (P, Nm) property derivatives",
            ));
        }
        if self.offsets.len() != per_frequency || self.spins.len() != per_frequency {
            return Err(invalid(
                "design derivatives: expected (P, Nm, 3) offset and axis-rate derivatives",
            ));
        }
        Ok(())
    }
}

/// Derivatives of the complex responses, row-major with the variable last: the CG motion
/// (F × 6 × P), the outputs (F × k × P) and the mount forces on the chassis (F × 3Nm × P).
#[derive(Debug, Clone, Default)]
pub struct Derivatives {
    pub powertrain: Vec<C64>,
    pub outputs: Vec<C64>,
    pub mount_forces: Vec<C64>,
}

/// The dense route (β full): eq. 25 as one (6 + n) system.
struct Dense {
    blocks: MountBlocks,
    lu: Option<PartialPivLu<C64>>,
    rhs: Mat<C64>,
}

impl Dense {
    fn factor(&mut self, problem: &Problem, input: &SweepInput<'_>, j: usize) -> Result<()> {
        let n = problem.n_modes();
        let omega = input.omega(j);
        self.blocks.evaluate(
            problem,
            input.mount_properties_at(j, problem.n_mounts()),
            omega,
        );
        let pt = self.blocks.powertrain_dynamic_stiffness(problem, omega);
        let coupling = powertrain_modal_coupling(problem, &self.blocks);
        let chassis = chassis_dynamic_stiffness(problem, &self.blocks, omega);
        let a = Mat::<C64>::from_fn(6 + n, 6 + n, |r, c| match (r < 6, c < 6) {
            (true, true) => pt[(r, c)],
            (true, false) => -coupling[(r, c - 6)],
            (false, true) => -coupling[(c, r - 6)],
            (false, false) => chassis[(r - 6, c - 6)],
        });
        self.lu = Some(checked_lu(a.as_ref()).map_err(|_| Error::Singular {
            what: "the coupled system (eq. 25)",
            frequency_hz: input.frequencies_hz[j],
        })?);
        Ok(())
    }

    fn solve(
        &mut self,
        problem: &Problem,
        pt: &[C64],
        g: &[C64],
        q_p: &mut [C64],
        u: &mut [C64],
        y: &mut [C64],
    ) {
        let n = problem.n_modes();
        for r in 0..6 {
            self.rhs[(r, 0)] = pt[r];
        }
        for k in 0..n {
            self.rhs[(6 + k, 0)] = if g.is_empty() { ZERO } else { g[k] };
        }
        self.lu
            .as_ref()
            .expect("factored before solving")
            .solve_in_place_with_conj(faer::Conj::No, self.rhs.as_mut());
        for r in 0..6 {
            q_p[r] = self.rhs[(r, 0)];
        }
        let rows = |phi: &[f64], out: &mut [C64]| {
            for (r, o) in out.iter_mut().enumerate() {
                let row = &phi[r * n..(r + 1) * n];
                *o = row
                    .iter()
                    .enumerate()
                    .map(|(k, &v)| self.rhs[(6 + k, 0)] * v)
                    .sum();
            }
        };
        rows(&problem.phi_attach_rows, u);
        rows(&problem.phi_output_rows, y);
    }
}

/// A frequency's forward solution at the mounts and the loads of every variable it gives.
struct State {
    blocks: MountBlocks,
    q_p: [C64; 6],
    u: Vec<C64>,
    forces: Vec<C64>,
    delta: Vec<C64>,
    load_pt: Vec<[C64; 6]>,
    load_mounts: Vec<C64>,
}

impl State {
    fn new(problem: &Problem, variables: usize) -> Self {
        let m = problem.n_interface();
        Self {
            blocks: MountBlocks::new(problem.n_mounts()),
            q_p: [ZERO; 6],
            u: vec![ZERO; m],
            forces: vec![ZERO; m],
            delta: vec![ZERO; m],
            load_pt: vec![[ZERO; 6]; variables],
            load_mounts: vec![ZERO; variables * m],
        }
    }

    /// The mount forces f_i = k_i δ_i and the relative displacements δ_i = T_i Q − u_i from
    /// `q_p` and `u` (the blocks evaluated at this frequency).
    fn mount_state(&mut self, problem: &Problem) {
        let q = Vector6::from_column_slice(&self.q_p);
        self.blocks.mount_forces(&q, &self.u, &mut self.forces);
        for (i, geo) in problem.mounts.iter().enumerate() {
            let t = point_motion(&geo.offset, &q);
            for d in 0..3 {
                self.delta[3 * i + d] = t[d] - self.u[3 * i + d];
            }
        }
    }
}

/// The per-thread state: the route's factorisation and the solution buffers.
struct Workspace {
    route: Route,
    state: State,
    y: Vec<C64>,
    g: Vec<C64>,
    /// The reduced receptance: responses (Q, u, y) to the 6 + 3Nm unit loads, column by column.
    receptance: Vec<C64>,
}

enum Route {
    Elimination(Vec<f64>, Box<scalar::Workspace>),
    Dense(Box<Dense>),
    /// The complex modes, with the dense route for the frequencies they decline (`dense` set).
    ComplexModes {
        poles: Box<complex_route::PoleSolver>,
        fallback: Box<Dense>,
        dense: bool,
    },
}

impl Workspace {
    fn new(problem: &Problem, variables: usize, frequencies: usize) -> Self {
        let (n, m, k) = (
            problem.n_modes(),
            problem.n_interface(),
            problem.n_outputs(),
        );
        let dense = || {
            Box::new(Dense {
                blocks: MountBlocks::new(problem.n_mounts()),
                lu: None,
                rhs: Mat::zeros(6 + n, 1),
            })
        };
        let route = match (problem.route_for(frequencies), &problem.damping) {
            (ProblemRoute::ComplexModes(modes), _) => Route::ComplexModes {
                poles: Box::new(complex_route::PoleSolver::new(problem, modes)),
                fallback: dense(),
                dense: false,
            },
            (ProblemRoute::Elimination, ModalDamping::Diagonal(beta)) => {
                Route::Elimination(beta.clone(), Box::new(scalar::Workspace::new(problem)))
            }
            _ => Route::Dense(dense()),
        };
        Self {
            route,
            state: State::new(problem, variables),
            y: vec![ZERO; k],
            g: vec![ZERO; n],
            receptance: vec![ZERO; (6 + m + k) * (6 + m)],
        }
    }
}

#[inline(always)]
fn factor(problem: &Problem, input: &SweepInput<'_>, j: usize, ws: &mut Workspace) -> Result<()> {
    ws.state.blocks.evaluate(
        problem,
        input.mount_properties_at(j, problem.n_mounts()),
        input.omega(j),
    );
    match &mut ws.route {
        Route::Elimination(beta, s) => scalar::factor_at(problem, beta, input, j, s),
        Route::Dense(d) => d.factor(problem, input, j),
        Route::ComplexModes {
            poles,
            fallback,
            dense,
        } => {
            *dense = poles.factor(problem, input, j).is_err();
            if *dense {
                fallback.factor(problem, input, j)
            } else {
                Ok(())
            }
        }
    }
}

#[inline(always)]
fn solve(
    problem: &Problem,
    route: &mut Route,
    pt: &[C64],
    g: &[C64],
    q_p: &mut [C64],
    u: &mut [C64],
    y: &mut [C64],
) {
    match route {
        Route::Elimination(_, s) => scalar::solve_load(problem, s, pt, g, q_p, u, y),
        Route::Dense(d) => d.solve(problem, pt, g, q_p, u, y),
        Route::ComplexModes {
            poles,
            fallback,
            dense,
        } => {
            if *dense {
                fallback.solve(problem, pt, g, q_p, u, y)
            } else {
                poles.solve(pt, g, q_p, u, y)
            }
        }
    }
}

/// The forward solution at frequency j (already factored): Q, u, y, the relative displacements
/// δ_i = T_i Q − u_i and the mount forces f_i = k_i δ_i.
#[inline(always)]
fn forward(problem: &Problem, input: &SweepInput<'_>, j: usize, ws: &mut Workspace) {
    let n_loads = problem.n_loads();
    let loaded = n_loads > 0;
    if loaded {
        modal_load(problem, input.chassis_load_at(j, n_loads), &mut ws.g);
    }
    let load = input.powertrain_load_at(j);
    let g: &[C64] = if loaded { &ws.g } else { &[] };
    solve(
        problem,
        &mut ws.route,
        &load[..6],
        g,
        &mut ws.state.q_p,
        &mut ws.state.u,
        &mut ws.y,
    );
    ws.state.mount_state(problem);
}

/// `T_i Q = u + θ × r` for the CG motion Q = (u, θ) and the offset r.
#[inline(always)]
fn point_motion(offset: &Vector3<f64>, q: &Vector6<C64>) -> [C64; 3] {
    let r = offset;
    [
        q[0] + q[4] * r.z - q[5] * r.y,
        q[1] + q[5] * r.x - q[3] * r.z,
        q[2] + q[3] * r.y - q[4] * r.x,
    ]
}

/// `a × b` for a real a and a complex b.
#[inline(always)]
fn cross(a: &Vector3<f64>, b: &[C64; 3]) -> [C64; 3] {
    [
        b[2] * a.y - b[1] * a.z,
        b[0] * a.z - b[2] * a.x,
        b[1] * a.x - b[0] * a.y,
    ]
}

/// The loads of every variable at frequency j from the forward solution: the load at the CG,
/// `−Σ_i (T_iᵀ w_i + dT_iᵀ f_i)`, into `load_pt[p]`, and the forces `w_i` at the mounts' nodes
/// into `load_mounts[p·3Nm..]`.
#[inline(always)]
fn variable_loads(
    problem: &Problem,
    input: &SweepInput<'_>,
    design: &DesignDerivatives<'_>,
    j: usize,
    ws: &mut State,
) {
    let nm = problem.n_mounts();
    let m = 3 * nm;
    let omega = input.omega(j);
    let props = input.mount_properties_at(j, nm);
    let theta = Vector3::new(ws.q_p[3], ws.q_p[4], ws.q_p[5]);
    for p in 0..design.variables {
        let d_props = design.properties_at(j, p, nm);
        let mut load = [ZERO; 6];
        for (i, geo) in problem.mounts.iter().enumerate() {
            let dr = &design.offsets[p * nm + i];
            let spin = &design.spins[p * nm + i];
            let dp = &d_props[i];
            let moves = dr.iter().any(|&v| v != 0.0);
            let changes = spin.iter().any(|&v| v != 0.0)
                || dp.stiffness.iter().chain(&dp.damping).any(|&v| v != 0.0)
                || dp.loss_factor != 0.0;
            let w = &mut ws.load_mounts[p * m + 3 * i..p * m + 3 * i + 3];
            w.fill(ZERO);
            if !moves && !changes {
                continue;
            }
            if changes {
                let dk = geo.global_stiffness_derivative(&props[i], dp, spin, omega);
                for r in 0..3 {
                    for c in 0..3 {
                        w[r] += dk[r][c] * ws.delta[3 * i + c];
                    }
                }
            }
            let f = [ws.forces[3 * i], ws.forces[3 * i + 1], ws.forces[3 * i + 2]];
            if moves {
                // dT_i Q = θ × dr, through k_i; the moment arm of the mount force moves too.
                let motion = [
                    theta.y * dr.z - theta.z * dr.y,
                    theta.z * dr.x - theta.x * dr.z,
                    theta.x * dr.y - theta.y * dr.x,
                ];
                let k = &ws.blocks.k[i];
                for r in 0..3 {
                    for c in 0..3 {
                        w[r] += k[(r, c)] * motion[c];
                    }
                }
                let arm = cross(dr, &f);
                for d in 0..3 {
                    load[3 + d] -= arm[d];
                }
            }
            let wv = [w[0], w[1], w[2]];
            let moment = cross(&geo.offset, &wv);
            for d in 0..3 {
                load[d] -= wv[d];
                load[3 + d] -= moment[d];
            }
        }
        ws.load_pt[p] = load;
    }
}

/// The responses (Q, u, y) to the 6 unit loads at the CG and the 3Nm unit forces at the mounts'
/// chassis nodes, column-major in `ws.receptance` ((6 + 3Nm + k) rows).
#[inline(always)]
fn reduced_receptance(problem: &Problem, ws: &mut Workspace) {
    let (n, m, k) = (
        problem.n_modes(),
        problem.n_interface(),
        problem.n_outputs(),
    );
    let rows = 6 + m + k;
    let mut pt = [ZERO; 6];
    let mut q_p = [ZERO; 6];
    for col in 0..6 + m {
        pt.fill(ZERO);
        let modal: &[C64] = if col < 6 {
            pt[col] = C64::new(1.0, 0.0);
            &[]
        } else {
            // A unit force at interface DOF a: the modal load Φ_a[a, :] (in the workspace's buffer).
            let a = col - 6;
            for (g, &v) in
                ws.g.iter_mut()
                    .zip(&problem.phi_attach_rows[a * n..(a + 1) * n])
            {
                *g = C64::new(v, 0.0);
            }
            &ws.g
        };
        let out = &mut ws.receptance[col * rows..(col + 1) * rows];
        let (head, y) = out.split_at_mut(6 + m);
        let (_, u) = head.split_at_mut(6);
        solve(problem, &mut ws.route, &pt, modal, &mut q_p, u, y);
        out[..6].copy_from_slice(&q_p);
    }
}

dispatch!(
    /// Derivatives of frequencies `start..start + len` into the chunk's slices of the outputs.
    fn derivatives_chunk(problem: &Problem, input: &SweepInput<'_>, design: &DesignDerivatives<'_>, start: usize, out: (&mut [C64], &mut [C64], &mut [C64]), cancel: &Cancel) -> Result<()> => derivatives_chunk_body
);

#[inline(always)]
fn derivatives_chunk_body(
    problem: &Problem,
    input: &SweepInput<'_>,
    design: &DesignDerivatives<'_>,
    start: usize,
    out: (&mut [C64], &mut [C64], &mut [C64]),
    cancel: &Cancel,
) -> Result<()> {
    if cancel.is_set() {
        return Err(Error::Cancelled);
    }
    let (pt_out, y_out, f_out) = out;
    let (m, k, pv) = (problem.n_interface(), problem.n_outputs(), design.variables);
    let len = pt_out.len() / (6 * pv).max(1);
    let rows = 6 + m + k;
    let mut ws = Workspace::new(problem, pv, input.len());
    let mut dx = vec![ZERO; rows];
    for i in 0..len {
        let j = start + i;
        factor(problem, input, j, &mut ws)?;
        forward(problem, input, j, &mut ws);
        variable_loads(problem, input, design, j, &mut ws.state);
        reduced_receptance(problem, &mut ws);
        for p in 0..pv {
            dx.fill(ZERO);
            let load = &ws.state.load_pt[p];
            let w = &ws.state.load_mounts[p * m..(p + 1) * m];
            for col in 0..6 + m {
                let a = if col < 6 { load[col] } else { w[col - 6] };
                if a == ZERO {
                    continue;
                }
                let column = &ws.receptance[col * rows..(col + 1) * rows];
                for (d, &v) in dx.iter_mut().zip(column) {
                    *d += v * a;
                }
            }
            for r in 0..6 {
                pt_out[(i * 6 + r) * pv + p] = dx[r];
            }
            for r in 0..k {
                y_out[(i * k + r) * pv + p] = dx[6 + m + r];
            }
            let dq = Vector6::from_column_slice(&dx[..6]);
            for (mi, geo) in problem.mounts.iter().enumerate() {
                let t = point_motion(&geo.offset, &dq);
                let kk = &ws.state.blocks.k[mi];
                for r in 0..3 {
                    let mut v = w[3 * mi + r];
                    for c in 0..3 {
                        v += kk[(r, c)] * (t[c] - dx[6 + 3 * mi + c]);
                    }
                    f_out[(i * m + 3 * mi + r) * pv + p] = v;
                }
            }
        }
        let range = |a: &[C64], w: usize| all_finite(&a[i * w * pv..(i + 1) * w * pv]);
        if !(range(pt_out, 6) && range(y_out, k) && range(f_out, m)) {
            return Err(Error::NonFinite {
                what: "the response derivatives",
                frequency_hz: input.frequencies_hz[j],
            });
        }
    }
    Ok(())
}

fn check(problem: &Problem, input: &SweepInput<'_>, design: &DesignDerivatives<'_>) -> Result<()> {
    if input.cases != 1 {
        return Err(invalid("sensitivities: one load case at a time"));
    }
    design.check_against(problem, input)
}

/// The derivatives of the exact response (CG motion, outputs, mount forces) with respect to
/// every design variable, at every frequency of `input` (one load case).
pub fn derivatives(
    problem: &Problem,
    input: &SweepInput<'_>,
    design: &DesignDerivatives<'_>,
    cancel: &Cancel,
) -> Result<Derivatives> {
    check(problem, input, design)?;
    let (f, m, k, pv) = (
        input.len(),
        problem.n_interface(),
        problem.n_outputs(),
        design.variables,
    );
    let mut out = Derivatives {
        powertrain: vec![ZERO; f * 6 * pv],
        outputs: vec![ZERO; f * k * pv],
        mount_forces: vec![ZERO; f * m * pv],
    };
    if pv == 0 || f == 0 {
        return Ok(out);
    }
    // Each job's slices of the three outputs, split in frequency order.
    let mut jobs = Vec::new();
    let (mut pt, mut y, mut forces) = (
        &mut out.powertrain[..],
        &mut out.outputs[..],
        &mut out.mount_forces[..],
    );
    for start in (0..f).step_by(CHUNK) {
        let len = CHUNK.min(f - start);
        let (a, rest_pt) = pt.split_at_mut(len * 6 * pv);
        let (b, rest_y) = y.split_at_mut(len * k * pv);
        let (c, rest_f) = forces.split_at_mut(len * m * pv);
        jobs.push((start, a, b, c));
        (pt, y, forces) = (rest_pt, rest_y, rest_f);
    }
    jobs.into_par_iter()
        .try_for_each(|(start, pt, y, forces)| {
            derivatives_chunk(problem, input, design, start, (pt, y, forces), cancel)
        })?;
    Ok(out)
}

/// The forward and adjoint solutions of a sweep at the mounts, per frequency: the CG motion
/// (F × 6) and the interface displacements `Φ_a q` (F × 3Nm) of each, and the objective's
/// weights on the mount forces (F × 3Nm, or empty).
#[derive(Debug, Clone, Copy)]
pub struct AdjointSolutions<'a> {
    pub forward_powertrain: &'a [C64],
    pub forward_interface: &'a [C64],
    pub adjoint_powertrain: &'a [C64],
    pub adjoint_interface: &'a [C64],
    pub force_weights: &'a [C64],
}

/// The gradient contributions of frequencies `start..start + len`. Per frequency and mount, the
/// variables' loads enter only through the adjoint weight `μ_i = λ_u,i + g_f,i − T_i λ_Q` of the
/// mount: `Σ_i μ_iᵀ w_i − (dT_i λ_Q)ᵀ f_i` with `w_i = dk_i δ_i + k_i dT_i Q` becomes, per local
/// axis d, `ℓ_d (μ_i·a_d)(a_d·δ_i)` for the local law's derivative ℓ_d, `spin · (f × μ − δ × k μ)`
/// for a turn of the axes and `dr · (k μ × θ − f × θ_λ)` for a move: a few products per variable
/// and mount, formed once per frequency whatever the number of variables.
fn gradient_chunk(
    problem: &Problem,
    input: &SweepInput<'_>,
    design: &DesignDerivatives<'_>,
    solutions: &AdjointSolutions<'_>,
    active: &[(usize, usize)],
    start: usize,
    len: usize,
    cancel: &Cancel,
) -> Result<Vec<f64>> {
    if cancel.is_set() {
        return Err(Error::Cancelled);
    }
    let (nm, m, pv) = (problem.n_mounts(), problem.n_interface(), design.variables);
    let mut grad = vec![0.0; pv];
    // Per mount: the axis products (μ·a_d)(a_d·δ), the turn and the move densities.
    let mut axis_products = vec![[ZERO; 3]; nm];
    let mut turn = vec![[ZERO; 3]; nm];
    let mut shift = vec![[ZERO; 3]; nm];
    let cross = |a: [C64; 3], b: [C64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    for j in start..start + len {
        let omega = input.omega(j);
        let props = input.mount_properties_at(j, nm);
        let q = Vector6::from_column_slice(&solutions.forward_powertrain[6 * j..6 * j + 6]);
        let u = &solutions.forward_interface[m * j..m * (j + 1)];
        let lam = Vector6::from_column_slice(&solutions.adjoint_powertrain[6 * j..6 * j + 6]);
        let lam_u = &solutions.adjoint_interface[m * j..m * (j + 1)];
        let theta = [q[3], q[4], q[5]];
        let theta_lam = [lam[3], lam[4], lam[5]];
        for (i, geo) in problem.mounts.iter().enumerate() {
            let k = geo.complex_stiffness(&props[i], omega);
            let (tq, tl) = (
                point_motion(&geo.offset, &q),
                point_motion(&geo.offset, &lam),
            );
            let mut mu = [ZERO; 3];
            let mut delta = [ZERO; 3];
            for d in 0..3 {
                let g = if solutions.force_weights.is_empty() {
                    ZERO
                } else {
                    solutions.force_weights[m * j + 3 * i + d]
                };
                mu[d] = lam_u[3 * i + d] + g - tl[d];
                delta[d] = tq[d] - u[3 * i + d];
            }
            let kd = k * Vector3::new(delta[0], delta[1], delta[2]);
            let km = k * Vector3::new(mu[0], mu[1], mu[2]);
            let (f, km) = ([kd[0], kd[1], kd[2]], [km[0], km[1], km[2]]);
            for d in 0..3 {
                let a = geo.axes.column(d);
                let (ma, ad) = (
                    mu[0] * a[0] + mu[1] * a[1] + mu[2] * a[2],
                    delta[0] * a[0] + delta[1] * a[1] + delta[2] * a[2],
                );
                axis_products[i][d] = ma * ad;
            }
            turn[i] = crate::mount::MountGeometry::turn_density(&f, &km, &mu, &delta);
            let a = cross(km, theta);
            let b = cross(f, theta_lam);
            shift[i] = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        }
        for &(p, i) in active {
            let dp = &design.properties_at(j, p, nm)[i];
            let pr = &props[i];
            let mut s = ZERO;
            for d in 0..3 {
                let (re, im) = local_stiffness_derivative(
                    pr.stiffness[d],
                    pr.loss_factor,
                    dp.stiffness[d],
                    dp.damping[d],
                    dp.loss_factor,
                    omega,
                );
                if re != 0.0 || im != 0.0 {
                    s += C64::new(re, im) * axis_products[i][d];
                }
            }
            let spin = &design.spins[p * nm + i];
            let dr = &design.offsets[p * nm + i];
            for d in 0..3 {
                s += turn[i][d] * spin[d] + shift[i][d] * dr[d];
            }
            grad[p] += s.re;
        }
    }
    Ok(grad)
}

/// The gradient `dJ/dp` (P) of a real objective with `dJ = Re Σ_f gᵀ dX` over the CG motion,
/// the outputs and the mount forces, from two solutions the sweeps computed at every frequency:
/// the forward one and the adjoint one, `λ = A⁻¹ c` for the load c that g puts on those DOFs
/// (A is complex symmetric, so `gᵀ dX = λᵀ (load of p)`): `Re Σ_f (λ_Qᵀ L_p + (λ_u + g_f)ᵀ w_p)`
/// with the loads of [`variable_loads`] (and g_f the weights on the forces, which depend on p
/// through k_i too). No factorisation here, whatever the number of variables.
pub fn gradient(
    problem: &Problem,
    input: &SweepInput<'_>,
    design: &DesignDerivatives<'_>,
    solutions: &AdjointSolutions<'_>,
    cancel: &Cancel,
) -> Result<Vec<f64>> {
    let f = input.len();
    let (nm, m) = (problem.n_mounts(), problem.n_interface());
    if input.mount_properties.len() != f * nm && input.mount_properties.len() != nm {
        return Err(invalid(
            "mount properties: expected one set per frequency and mount, or one per mount",
        ));
    }
    design.check(f, nm)?;
    let sizes = [
        (solutions.forward_powertrain.len(), 6, "forward CG motion"),
        (
            solutions.forward_interface.len(),
            m,
            "forward interface displacements",
        ),
        (solutions.adjoint_powertrain.len(), 6, "adjoint CG motion"),
        (
            solutions.adjoint_interface.len(),
            m,
            "adjoint interface displacements",
        ),
    ];
    for (len, width, what) in
        sizes
            .into_iter()
            .chain((!solutions.force_weights.is_empty()).then_some((
                solutions.force_weights.len(),
                m,
                "force weights",
            )))
    {
        if len != f * width {
            return Err(invalid(format!("{what}: expected ({f}, {width}) values")));
        }
    }
    // The (variable, mount) pairs a variable moves: the others contribute nothing.
    let rows = design.properties.len() / (design.variables * nm).max(1);
    let active: Vec<(usize, usize)> = (0..design.variables)
        .flat_map(|p| (0..nm).map(move |i| (p, i)))
        .filter(|&(p, i)| {
            let moves = |v: &Vector3<f64>| v.iter().any(|&x| x != 0.0);
            moves(&design.offsets[p * nm + i])
                || moves(&design.spins[p * nm + i])
                || (0..rows).any(|r| {
                    let d = &design.properties[(r * design.variables + p) * nm + i];
                    d.loss_factor != 0.0 || d.stiffness.iter().chain(&d.damping).any(|&x| x != 0.0)
                })
        })
        .collect();
    let starts: Vec<usize> = (0..f).step_by(CHUNK * 4).collect();
    let parts: Vec<Vec<f64>> = starts
        .par_iter()
        .map(|&s| {
            gradient_chunk(
                problem,
                input,
                design,
                solutions,
                &active,
                s,
                (CHUNK * 4).min(f - s),
                cancel,
            )
        })
        .collect::<Result<_>>()?;
    // Summed in frequency order: the result does not depend on the thread count.
    let mut grad = vec![0.0; design.variables];
    for part in parts {
        for (g, v) in grad.iter_mut().zip(part) {
            *g += v;
        }
    }
    if grad.iter().all(|v| v.is_finite()) {
        Ok(grad)
    } else {
        Err(Error::NonFinite {
            what: "the objective gradient",
            frequency_hz: f64::NAN,
        })
    }
}
