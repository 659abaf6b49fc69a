//! The exact solution of eq. 25 by elimination through the interface DOFs (β diagonal).
//!
//! With `Δ = diag(ω_k² − ω² + jωβ_kk)` the chassis block is `Δ + Φ_aᵀ K̂^cc Φ_a`, a rank-3Nm
//! update of a diagonal. With the interface displacements `u = Φ_a q` and the mount forces on
//! the chassis `−f`, `f = K̂^cc u − K̂^cp Q`:
//!
//! ```text
//! (K^p − ω² M^p) Q − K̂^pc u            = F^p
//! −H K̂^cp Q + (I + H K̂^cc) u − Φ_aS q_S = Φ_a Δ_R⁻¹ g          H = Φ_a Δ_R⁻¹ Φ_aᵀ
//! −φ_kᵀ K̂^cp Q + φ_kᵀ K̂^cc u + Δ_k q_k  = g_k        (k ∈ S)
//! q_k = (g_k − φ_kᵀ f) / Δ_k                          (k ∉ S)
//! ```
//! a (6 + 3Nm + |S|) dense system per frequency, O(n·(3Nm)²) work in all. S holds the modes so
//! near resonance that dividing by Δ_k would lose digits to cancellation (none in a damped
//! sweep; the one mode at an undamped natural frequency hit exactly): they stay unknowns of the
//! small system, so the answer is exact there too.
//!
//! The O(n) loops are AXPYs and dots over the modes in separate real and imaginary arrays
//! (Φ stays real), compiled for AVX-512 / AVX2 by `crate::simd::dispatch!`.

use crate::C64;
use crate::coupling::{MountBlocks, modal_load};
use crate::error::{Error, Result};
use crate::linalg::{SmallLu, all_finite};
use crate::linalg::{axpy_complex, dot_complex};
use crate::problem::{ModalDamping, Problem, SweepInput};
use crate::simd::dispatch;
use crate::solve::chassis::{modal_impedance, near_resonance};
use crate::solve::{ChunkOut, FrequencyOut};

const ZERO: C64 = C64 { re: 0.0, im: 0.0 };
/// Mount forces of one load case live on the stack up to this many mounts.
const MAX_MOUNTS_ON_STACK: usize = 16;

/// Buffers reused across the frequencies of a chunk (no allocation per frequency).
pub(crate) struct Workspace {
    blocks: MountBlocks,
    inv_re: Vec<f64>,
    inv_im: Vec<f64>,
    h_re: Vec<f64>,
    h_im: Vec<f64>,
    h: Vec<C64>,
    g: Vec<C64>,
    g_re: Vec<f64>,
    g_im: Vec<f64>,
    t_re: Vec<f64>,
    t_im: Vec<f64>,
    q_re: Vec<f64>,
    q_im: Vec<f64>,
    /// `Φ_o Δ_R⁻¹ Φ_aᵀ` (k × 3Nm, real and imaginary parts apart) for outputs without q.
    output_re: Vec<f64>,
    output_im: Vec<f64>,
    resonant: Vec<(usize, C64)>,
    lu: SmallLu,
    rhs: Vec<C64>,
    /// ρ(D) only: the chassis part of the system and one right-hand side.
    chassis_lu: SmallLu,
    column: Vec<C64>,
    /// `(I + H W)⁻¹ H K̂^cp` and so on, (3Nm + |S|) × 6 row-major.
    product: Vec<C64>,
    /// Mount forces of one solve with any load ([`solve_load`]).
    forces: Vec<C64>,
}

impl Workspace {
    pub(crate) fn new(problem: &Problem) -> Self {
        let (n, m, np) = (
            problem.n_modes(),
            problem.n_interface(),
            problem.pairs.count,
        );
        let z = |len| vec![0.0; len];
        Self {
            blocks: MountBlocks::new(problem.n_mounts()),
            inv_re: z(n),
            inv_im: z(n),
            h_re: z(np),
            h_im: z(np),
            h: vec![ZERO; m * m],
            g: vec![ZERO; n],
            g_re: z(n),
            g_im: z(n),
            t_re: z(n),
            t_im: z(n),
            q_re: z(n),
            q_im: z(n),
            output_re: z(problem.output_pairs.count),
            output_im: z(problem.output_pairs.count),
            resonant: Vec::new(),
            lu: SmallLu::default(),
            rhs: Vec::new(),
            chassis_lu: SmallLu::default(),
            column: Vec::new(),
            product: Vec::new(),
            forces: vec![ZERO; m],
        }
    }

    /// The mount blocks of the frequency last assembled.
    pub(crate) fn blocks(&self) -> &MountBlocks {
        &self.blocks
    }

    /// `H̃ K̂^cp` (3Nm × 6, row-major) after [`coupling_product_at`].
    pub(crate) fn interface_product(&self, n_interface: usize) -> &[C64] {
        &self.product[..6 * n_interface]
    }
}

dispatch!(
    /// Solves every frequency of `chunk` (β must be diagonal) in the workspace `ws` (made for
    /// `problem`), which the caller keeps between calls.
    pub(crate) fn solve_chunk(problem: &Problem, input: &SweepInput<'_>, chunk: &mut ChunkOut<'_>, ws: &mut Workspace) -> Result<()> => solve_chunk_body
);

#[inline(always)]
fn solve_chunk_body(
    problem: &Problem,
    input: &SweepInput<'_>,
    chunk: &mut ChunkOut<'_>,
    ws: &mut Workspace,
) -> Result<()> {
    let ModalDamping::Diagonal(beta) = &problem.damping else {
        return Err(crate::error::invalid(
            "interface elimination needs a diagonal modal damping matrix",
        ));
    };
    for i in 0..chunk.len {
        let j = chunk.start + i;
        solve_frequency(problem, beta, input, j, ws, chunk.at(i))?;
    }
    Ok(())
}

/// Fills `ws.lu` with the (6 + 3Nm + |S|) system at frequency `j` (not yet factored), with
/// Δ⁻¹ (zero for the near-resonant modes S, listed in `ws.resonant`) and H in `ws`.
#[inline(always)]
fn assemble(problem: &Problem, beta: &[f64], input: &SweepInput<'_>, j: usize, ws: &mut Workspace) {
    let n = problem.n_modes();
    let m = problem.n_interface();
    let np = problem.pairs.count;
    let omega = input.omega(j);
    ws.blocks.evaluate(
        problem,
        input.mount_properties_at(j, problem.n_mounts()),
        omega,
    );
    let b = &ws.blocks;

    // Δ⁻¹, with the near-resonant modes set aside.
    ws.resonant.clear();
    for k in 0..n {
        let delta = modal_impedance(problem.omega_modes[k], beta[k], omega);
        if near_resonance(delta, b.scale, problem.attach_weight[k]) {
            ws.resonant.push((k, delta));
            ws.inv_re[k] = 0.0;
            ws.inv_im[k] = 0.0;
        } else {
            let inv = delta.inv();
            ws.inv_re[k] = inv.re;
            ws.inv_im[k] = inv.im;
        }
    }

    // H = Φ_a Δ_R⁻¹ Φ_aᵀ through the pair products.
    ws.h_re.fill(0.0);
    ws.h_im.fill(0.0);
    for k in 0..n {
        axpy_complex(
            &problem.pairs.values[k * problem.pairs.stride..k * problem.pairs.stride + np],
            ws.inv_re[k],
            ws.inv_im[k],
            &mut ws.h_re,
            &mut ws.h_im,
        );
    }
    let mut p = 0;
    for a in 0..m {
        for bb in a..m {
            let v = C64::new(ws.h_re[p], ws.h_im[p]);
            ws.h[a * m + bb] = v;
            ws.h[bb * m + a] = v;
            p += 1;
        }
    }

    let phi_row = |a: usize| &problem.phi_attach_rows[a * n..(a + 1) * n];
    let res = &ws.resonant;
    let lu = &mut ws.lu;
    lu.reset(6 + m + res.len());
    interface_system(problem, b, &ws.h, omega, lu);
    // The interface rows' columns of the near-resonant modes: −Φ_aS.
    for a in 0..m {
        for (s_idx, &(k, _)) in res.iter().enumerate() {
            lu.set(6 + a, 6 + m + s_idx, C64::new(-phi_row(a)[k], 0.0));
        }
    }
    // Rows of the near-resonant modes: [−φ_kᵀ K̂^cp | φ_kᵀ K̂^cc | Δ_k].
    for (s_idx, &(k, delta)) in res.iter().enumerate() {
        let row = 6 + m + s_idx;
        for (mi, (kpc, km)) in b.kpc.iter().zip(&b.k).enumerate() {
            let f = [
                phi_row(3 * mi)[k],
                phi_row(3 * mi + 1)[k],
                phi_row(3 * mi + 2)[k],
            ];
            for col in 0..6 {
                let s = kpc[(col, 0)] * f[0] + kpc[(col, 1)] * f[1] + kpc[(col, 2)] * f[2];
                lu.add(row, col, -s);
            }
            for d in 0..3 {
                let s = km[(0, d)] * f[0] + km[(1, d)] * f[1] + km[(2, d)] * f[2];
                lu.add(row, 6 + 3 * mi + d, s);
            }
        }
        lu.set(row, row, delta);
    }
}

/// The first 6 + 3Nm rows and columns of the elimination system into `lu` (already reset, at
/// least that size) for the interface receptance `h` (3Nm × 3Nm, row-major):
/// `[K^p − ω² M^p, −K̂^pc; −H K̂^cp, I + H K̂^cc]`. The chassis receptance route of full-β
/// designs (`crate::designs`) solves this system as it is.
#[inline(always)]
pub(crate) fn interface_system(
    problem: &Problem,
    b: &MountBlocks,
    h: &[C64],
    omega: f64,
    lu: &mut SmallLu,
) {
    let m = problem.n_interface();
    // Powertrain rows: [K^p − ω² M^p | −K̂^pc].
    let pt = b.powertrain_dynamic_stiffness(problem, omega);
    for r in 0..6 {
        for col in 0..6 {
            lu.set(r, col, pt[(r, col)]);
        }
        for (mi, kpc) in b.kpc.iter().enumerate() {
            for d in 0..3 {
                lu.set(r, 6 + 3 * mi + d, -kpc[(r, d)]);
            }
        }
    }
    // Interface rows: [−H K̂^cp | I + H K̂^cc].
    for a in 0..m {
        let row = 6 + a;
        let hrow = &h[a * m..(a + 1) * m];
        for (mi, (kpc, km)) in b.kpc.iter().zip(&b.k).enumerate() {
            let hb = [hrow[3 * mi], hrow[3 * mi + 1], hrow[3 * mi + 2]];
            for col in 0..6 {
                // (K̂^cp)_{3mi+d, col} = (T_iᵀ k_i)_{col, d}
                let s = hb[0] * kpc[(col, 0)] + hb[1] * kpc[(col, 1)] + hb[2] * kpc[(col, 2)];
                lu.add(row, col, -s);
            }
            for d in 0..3 {
                let s = hb[0] * km[(0, d)] + hb[1] * km[(1, d)] + hb[2] * km[(2, d)];
                lu.add(row, 6 + 3 * mi + d, s);
            }
        }
        lu.add(row, 6 + a, C64::new(1.0, 0.0));
    }
}

#[inline(always)]
fn solve_frequency(
    problem: &Problem,
    beta: &[f64],
    input: &SweepInput<'_>,
    j: usize,
    ws: &mut Workspace,
    out: FrequencyOut<'_>,
) -> Result<()> {
    let n = problem.n_modes();
    let m = problem.n_interface();
    let n_loads = problem.n_loads();
    let frequency_hz = input.frequencies_hz[j];
    assemble(problem, beta, input, j, ws);
    let phi_row = |a: usize| &problem.phi_attach_rows[a * n..(a + 1) * n];
    let size = 6 + m + ws.resonant.len();
    let cases = input.cases;
    ws.lu.factor().map_err(|_| Error::Singular {
        what: "the coupled system (eq. 25)",
        frequency_hz,
    })?;
    if n_loads > 0 {
        // check_input allows a chassis load with one load case only.
        modal_load(problem, input.chassis_load_at(j, n_loads), &mut ws.g);
        for k in 0..n {
            let (gr, gi) = (ws.g[k].re, ws.g[k].im);
            ws.g_re[k] = gr;
            ws.g_im[k] = gi;
        }
    } else {
        ws.g_re.fill(0.0);
        ws.g_im.fill(0.0);
    }
    let load = input.powertrain_load_at(j);
    let mut forces = [ZERO; 3 * MAX_MOUNTS_ON_STACK];
    let mut forces_heap = Vec::new();
    let forces: &mut [C64] = if m <= forces.len() {
        &mut forces[..m]
    } else {
        forces_heap.resize(m, ZERO);
        &mut forces_heap
    };
    // Outputs without q (modal coordinates not returned, few outputs): from the receptance
    // Φ_o Δ_R⁻¹ Φ_aᵀ, formed once for all the cases (k·3Nm·n), instead of q per case
    // ((3Nm + 1 + k)·n each), plus the near-resonant modes' own terms.
    let k_out = problem.n_outputs();
    let pairs = &problem.output_pairs;
    let by_receptance = out.modal.is_empty()
        && k_out > 0
        && pairs.count == k_out * m
        && k_out * m < cases * (m + 1 + k_out);
    if by_receptance {
        ws.output_re.fill(0.0);
        ws.output_im.fill(0.0);
        for k in 0..n {
            let products = &pairs.values[k * pairs.stride..k * pairs.stride + pairs.count];
            axpy_complex(
                products,
                ws.inv_re[k],
                ws.inv_im[k],
                &mut ws.output_re,
                &mut ws.output_im,
            );
        }
    }
    // One factorisation, one solve per load case.
    for c in 0..cases {
        let rhs = &mut ws.rhs;
        rhs.clear();
        rhs.extend((0..6).map(|r| load[r * cases + c]));
        rhs.resize(size, ZERO);
        if n_loads > 0 {
            for k in 0..n {
                // t = Δ_R⁻¹ g
                ws.t_re[k] = ws.inv_re[k] * ws.g_re[k] - ws.inv_im[k] * ws.g_im[k];
                ws.t_im[k] = ws.inv_re[k] * ws.g_im[k] + ws.inv_im[k] * ws.g_re[k];
            }
            for a in 0..m {
                let (re, im) = dot_complex(phi_row(a), &ws.t_re, &ws.t_im);
                rhs[6 + a] = C64::new(re, im);
            }
            for (s_idx, &(k, _)) in ws.resonant.iter().enumerate() {
                rhs[6 + m + s_idx] = ws.g[k];
            }
        }
        ws.lu.solve(rhs);

        let q_p = nalgebra::Vector6::from_column_slice(&rhs[..6]);
        for r in 0..6 {
            out.powertrain[r * cases + c] = rhs[r];
        }
        // Force on the chassis −f = K̂^cp Q − K̂^cc u.
        ws.blocks.mount_forces(&q_p, &rhs[6..6 + m], forces);
        for (a, f) in forces.iter().enumerate() {
            out.forces[a * cases + c] = *f;
        }

        if by_receptance {
            // x_o = Φ_o Δ_R⁻¹ g + (Φ_o Δ_R⁻¹ Φ_aᵀ)(−f) + Φ_oS q_S (t = Δ_R⁻¹ g from above).
            for r in 0..k_out {
                let phi = &problem.phi_output_rows[r * n..(r + 1) * n];
                let mut v = if n_loads > 0 {
                    let (re, im) = dot_complex(phi, &ws.t_re, &ws.t_im);
                    C64::new(re, im)
                } else {
                    ZERO
                };
                for (a, &f) in forces.iter().enumerate() {
                    v += C64::new(ws.output_re[r * m + a], ws.output_im[r * m + a]) * f;
                }
                for (s_idx, &(k, _)) in ws.resonant.iter().enumerate() {
                    v += ws.rhs[6 + m + s_idx] * phi[k];
                }
                out.outputs[r * cases + c] = v;
            }
            continue;
        }
        // q_k = Δ_k⁻¹ (g_k − φ_kᵀ f) = Δ_k⁻¹ (g_k + Φ_aᵀ(−f))_k.
        ws.t_re.copy_from_slice(&ws.g_re);
        ws.t_im.copy_from_slice(&ws.g_im);
        for a in 0..m {
            axpy_complex(
                phi_row(a),
                forces[a].re,
                forces[a].im,
                &mut ws.t_re,
                &mut ws.t_im,
            );
        }
        for k in 0..n {
            let (ir, ii, nr, ni) = (ws.inv_re[k], ws.inv_im[k], ws.t_re[k], ws.t_im[k]);
            ws.q_re[k] = ir * nr - ii * ni;
            ws.q_im[k] = ir * ni + ii * nr;
        }
        for (s_idx, &(k, _)) in ws.resonant.iter().enumerate() {
            let v = ws.rhs[6 + m + s_idx];
            ws.q_re[k] = v.re;
            ws.q_im[k] = v.im;
        }
        if !out.modal.is_empty() {
            for k in 0..n {
                out.modal[k * cases + c] = C64::new(ws.q_re[k], ws.q_im[k]);
            }
        }
        for r in 0..problem.n_outputs() {
            let (re, im) = dot_complex(
                &problem.phi_output_rows[r * n..(r + 1) * n],
                &ws.q_re,
                &ws.q_im,
            );
            out.outputs[r * cases + c] = C64::new(re, im);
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

/// Assembles and factors the elimination system at frequency `j` for solves with any loads
/// ([`solve_load`]). β must be diagonal.
pub(crate) fn factor_at(
    problem: &Problem,
    beta: &[f64],
    input: &SweepInput<'_>,
    j: usize,
    ws: &mut Workspace,
) -> Result<()> {
    assemble(problem, beta, input, j, ws);
    ws.lu.factor().map_err(|_| Error::Singular {
        what: "the coupled system (eq. 25)",
        frequency_hz: input.frequencies_hz[j],
    })
}

/// After [`factor_at`]: the response to a load `pt` at the CG (6) and a modal load `g` (n, or
/// empty for none): the CG motion Q into `q_p` (6), the interface displacements `Φ_a q` into `u`
/// (3Nm) and the outputs `Φ_o q` into `y` (k). The near-resonant modes are unknowns of the
/// system, as in the sweep.
pub(crate) fn solve_load(
    problem: &Problem,
    ws: &mut Workspace,
    pt: &[C64],
    g: &[C64],
    q_p: &mut [C64],
    u: &mut [C64],
    y: &mut [C64],
) {
    let n = problem.n_modes();
    let m = problem.n_interface();
    let phi_row = |a: usize| &problem.phi_attach_rows[a * n..(a + 1) * n];
    let size = 6 + m + ws.resonant.len();
    let loaded = !g.is_empty();
    if loaded {
        for k in 0..n {
            let (ir, ii) = (ws.inv_re[k], ws.inv_im[k]);
            ws.g_re[k] = g[k].re;
            ws.g_im[k] = g[k].im;
            ws.t_re[k] = ir * g[k].re - ii * g[k].im;
            ws.t_im[k] = ir * g[k].im + ii * g[k].re;
        }
    } else {
        ws.g_re.fill(0.0);
        ws.g_im.fill(0.0);
    }
    let rhs = &mut ws.rhs;
    rhs.clear();
    rhs.extend_from_slice(&pt[..6]);
    rhs.resize(size, ZERO);
    if loaded {
        for a in 0..m {
            let (re, im) = dot_complex(phi_row(a), &ws.t_re, &ws.t_im);
            rhs[6 + a] = C64::new(re, im);
        }
        for (s_idx, &(k, _)) in ws.resonant.iter().enumerate() {
            rhs[6 + m + s_idx] = g[k];
        }
    }
    ws.lu.solve(rhs);
    q_p.copy_from_slice(&rhs[..6]);
    u.copy_from_slice(&rhs[6..6 + m]);
    if y.is_empty() {
        return;
    }
    let q6 = nalgebra::Vector6::from_column_slice(&rhs[..6]);
    ws.blocks.mount_forces(&q6, &rhs[6..6 + m], &mut ws.forces);
    // q_k = Δ_k⁻¹ (g_k + Φ_aᵀ(forces on the chassis))_k, the near-resonant ones from the system.
    ws.t_re.copy_from_slice(&ws.g_re);
    ws.t_im.copy_from_slice(&ws.g_im);
    for a in 0..m {
        let f = ws.forces[a];
        axpy_complex(phi_row(a), f.re, f.im, &mut ws.t_re, &mut ws.t_im);
    }
    for k in 0..n {
        let (ir, ii, nr, ni) = (ws.inv_re[k], ws.inv_im[k], ws.t_re[k], ws.t_im[k]);
        ws.q_re[k] = ir * nr - ii * ni;
        ws.q_im[k] = ir * ni + ii * nr;
    }
    for (s_idx, &(k, _)) in ws.resonant.iter().enumerate() {
        let v = ws.rhs[6 + m + s_idx];
        ws.q_re[k] = v.re;
        ws.q_im[k] = v.im;
    }
    for (r, out) in y.iter_mut().enumerate() {
        let (re, im) = dot_complex(
            &problem.phi_output_rows[r * n..(r + 1) * n],
            &ws.q_re,
            &ws.q_im,
        );
        *out = C64::new(re, im);
    }
}

/// ρ(D) at frequency `j` from the blocks of the interface system `[[P, −K̂^pc, 0], [−R, L]]`
/// (see [`crate::solve::radius`]): `AB = Z^p K̂^pc Y` with `L Y = R`, where L is the chassis part
/// `[[I + H W, −Φ_aS], [Φ_aSᵀ W, Δ_S]]` and the near-resonant modes S stay unknowns, as in the
/// exact solve: no dense Z^c, and exact near resonance. β must be diagonal.
pub(crate) fn spectral_radius_at(
    problem: &Problem,
    beta: &[f64],
    input: &SweepInput<'_>,
    j: usize,
    ws: &mut Workspace,
) -> Result<f64> {
    let m = problem.n_interface();
    let frequency_hz = input.frequencies_hz[j];
    let zp = coupling_product_at(problem, beta, input, j, ws)?;
    let lu = &ws.lu;
    // K̂^pc Y: the upper-right block is −K̂^pc on the interface columns, 0 on S.
    let mut x = nalgebra::Matrix6::<C64>::zeros();
    for r in 0..6 {
        for c in 0..6 {
            let mut s = ZERO;
            for a in 0..m {
                s -= lu.get(r, 6 + a) * ws.product[a * 6 + c];
            }
            x[(r, c)] = s;
        }
    }
    let rho = crate::coupling::spectral_radius_of_product(&(zp * x), frequency_hz)?;
    if rho.is_finite() {
        Ok(rho)
    } else {
        Err(Error::NonFinite {
            what: "the spectral radius",
            frequency_hz,
        })
    }
}

/// The pieces of ρ(D) at frequency `j` ([`spectral_radius_at`], and the derivatives of
/// `crate::radius_sensitivity`): returns Z^p and leaves `Y = L⁻¹ R` in `ws.product`
/// ((3Nm + |S|) × 6, row-major), whose first 3Nm rows are `H̃ K̂^cp = Φ_a Z^c Φ_aᵀ K̂^cp`
/// (the near-resonant modes S kept as unknowns: exact there too), and the mount blocks in
/// `ws.blocks` ([`Workspace::blocks`]). β must be diagonal.
pub(crate) fn coupling_product_at(
    problem: &Problem,
    beta: &[f64],
    input: &SweepInput<'_>,
    j: usize,
    ws: &mut Workspace,
) -> Result<nalgebra::Matrix6<C64>> {
    let m = problem.n_interface();
    let frequency_hz = input.frequencies_hz[j];
    assemble(problem, beta, input, j, ws);
    let zp =
        crate::coupling::powertrain_impedance(&ws.blocks, problem, input.omega(j), frequency_hz)?;
    let ls = m + ws.resonant.len();
    let (lu, chassis) = (&ws.lu, &mut ws.chassis_lu);
    chassis.reset(ls);
    for r in 0..ls {
        for c in 0..ls {
            chassis.set(r, c, lu.get(6 + r, 6 + c));
        }
    }
    chassis.factor().map_err(|_| Error::Singular {
        what: "the grounded chassis impedance Z^c",
        frequency_hz,
    })?;
    ws.product.clear();
    ws.product.resize(ls * 6, ZERO);
    for c in 0..6 {
        ws.column.clear();
        ws.column.extend((0..ls).map(|r| -lu.get(6 + r, c)));
        chassis.solve(&mut ws.column);
        for r in 0..ls {
            ws.product[r * 6 + c] = ws.column[r];
        }
    }
    Ok(zp)
}
