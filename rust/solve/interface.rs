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
//! a (6 + 3Nm + |S|) dense system per frequency. S holds the modes so near resonance that
//! dividing by Δ_k would lose digits to cancellation (none, in a damped sweep; at an undamped
//! natural frequency hit exactly, the one mode): they stay unknowns of the small system.
//!
//! The O(n) work of a chunk of frequencies is three real products with the frequencies as
//! columns (real and imaginary parts side by side), so it runs at GEMM speed in faer:
//! `H = P · Re/Im(Δ⁻¹)` with P the pair products of Φ_a, `Φ_aᵀ · Re/Im(f)`, `Φ_o · Re/Im(q)`.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};

use crate::coupling::{modal_load, MountBlocks};
use crate::error::{Error, Result};
use crate::linalg::{all_finite, SmallLu};
use crate::problem::{ModalDamping, Problem, SweepInput};
use crate::solve::chassis::{modal_impedance, near_resonance};
use crate::solve::ChunkOut;
use crate::C64;

const ZERO: C64 = C64 { re: 0.0, im: 0.0 };

/// Solves every frequency of `chunk` (β must be diagonal).
pub fn solve_chunk(problem: &Problem, input: &SweepInput<'_>, chunk: &mut ChunkOut<'_>) -> Result<()> {
    let ModalDamping::Diagonal(beta) = &problem.damping else {
        return Err(crate::error::invalid("interface elimination needs a diagonal modal damping matrix"));
    };
    let n = problem.n_modes();
    let m = problem.n_interface();
    let n_out = problem.n_outputs();
    let n_loads = problem.n_loads();
    let nm = problem.n_mounts();
    let c = chunk.len;
    let phi = &problem.phi_attach;

    // Mount blocks and Δ⁻¹ (real parts in columns 0..c, imaginary parts in c..2c).
    let mut blocks: Vec<MountBlocks> = (0..c).map(|_| MountBlocks::new(nm)).collect();
    let mut inv_delta = Mat::<f64>::zeros(n, 2 * c);
    let mut resonant: Vec<Vec<(usize, C64)>> = vec![Vec::new(); c];
    for i in 0..c {
        let j = chunk.start + i;
        let omega = input.omega(j);
        blocks[i].evaluate(problem, input.mount_properties_at(j, nm), omega);
        for k in 0..n {
            let delta = modal_impedance(problem.omega_modes[k], beta[k], omega);
            if near_resonance(delta, blocks[i].scale, problem.attach_weight[k]) {
                resonant[i].push((k, delta));
            } else {
                let inv = delta.inv();
                inv_delta[(k, i)] = inv.re;
                inv_delta[(k, c + i)] = inv.im;
            }
        }
    }
    let mut h_packed = Mat::<f64>::zeros(problem.pair_products.nrows(), 2 * c);
    matmul(h_packed.as_mut(), Accum::Replace, problem.pair_products.as_ref(), inv_delta.as_ref(), 1.0, Par::Seq);

    let mut g = vec![ZERO; if n_loads > 0 { n * c } else { 0 }];
    if n_loads > 0 {
        for i in 0..c {
            modal_load(problem, input.chassis_load_at(chunk.start + i, n_loads), &mut g[i * n..(i + 1) * n]);
        }
    }

    let mut forces_split = Mat::<f64>::zeros(m, 2 * c);
    let mut lu = SmallLu::default();
    let mut h = vec![ZERO; m * m];
    let mut rhs = Vec::new();
    let mut resonant_q: Vec<Vec<C64>> = vec![Vec::new(); c];
    for i in 0..c {
        let j = chunk.start + i;
        let frequency_hz = input.frequencies_hz[j];
        let omega = input.omega(j);
        let b = &blocks[i];
        let mut p = 0;
        for a in 0..m {
            for bb in a..m {
                let v = C64::new(h_packed[(p, i)], h_packed[(p, c + i)]);
                h[a * m + bb] = v;
                h[bb * m + a] = v;
                p += 1;
            }
        }
        let res = &resonant[i];
        let size = 6 + m + res.len();
        lu.reset(size);
        // Powertrain rows: [K^p − ω² M^p | −K̂^pc | 0].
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
        // Interface rows: [−H K̂^cp | I + H K̂^cc | −Φ_aS].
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
            for (s_idx, &(k, _)) in res.iter().enumerate() {
                lu.set(row, 6 + m + s_idx, C64::new(-phi[(a, k)], 0.0));
            }
        }
        // Rows of the near-resonant modes: [−φ_kᵀ K̂^cp | φ_kᵀ K̂^cc | Δ_k].
        for (s_idx, &(k, delta)) in res.iter().enumerate() {
            let row = 6 + m + s_idx;
            for (mi, (kpc, km)) in b.kpc.iter().zip(&b.k).enumerate() {
                let f = [phi[(3 * mi, k)], phi[(3 * mi + 1, k)], phi[(3 * mi + 2, k)]];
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
        rhs.clear();
        rhs.extend_from_slice(input.powertrain_load_at(j));
        rhs.resize(size, ZERO);
        if n_loads > 0 {
            let gi = &g[i * n..(i + 1) * n];
            // u0 = Φ_a Δ_R⁻¹ g (the resonant modes enter through their own rows).
            for k in 0..n {
                let y = C64::new(inv_delta[(k, i)], inv_delta[(k, c + i)]) * gi[k];
                if y != ZERO {
                    for a in 0..m {
                        rhs[6 + a] += y * phi[(a, k)];
                    }
                }
            }
            for (s_idx, &(k, _)) in res.iter().enumerate() {
                rhs[6 + m + s_idx] = gi[k];
            }
        }
        lu.factor().map_err(|_| Error::Singular { what: "the coupled system (eq. 25)", frequency_hz })?;
        lu.solve(&mut rhs);

        let q_p = nalgebra::Vector6::from_column_slice(&rhs[..6]);
        let u = &rhs[6..6 + m];
        let out = chunk.at(i);
        out.powertrain.copy_from_slice(&rhs[..6]);
        // Force on the chassis K̂^cp Q − K̂^cc u = −f.
        b.mount_forces(&q_p, u, out.forces);
        for a in 0..m {
            forces_split[(a, i)] = -out.forces[a].re;
            forces_split[(a, c + i)] = -out.forces[a].im;
        }
        resonant_q[i] = rhs[6 + m..].to_vec();
    }

    // q_k = Δ_k⁻¹ (g_k − φ_kᵀ f) for all frequencies of the chunk.
    let mut back = Mat::<f64>::zeros(n, 2 * c);
    matmul(back.as_mut(), Accum::Replace, phi.as_ref().transpose(), forces_split.as_ref(), 1.0, Par::Seq);
    let mut q_split = Mat::<f64>::zeros(if n_out > 0 { n } else { 0 }, 2 * c);
    for i in 0..c {
        let out = chunk.at(i);
        for k in 0..n {
            let load = if n_loads > 0 { g[i * n + k] } else { ZERO };
            let num = load - C64::new(back[(k, i)], back[(k, c + i)]);
            out.modal[k] = C64::new(inv_delta[(k, i)], inv_delta[(k, c + i)]) * num;
        }
        for (&(k, _), &v) in resonant[i].iter().zip(&resonant_q[i]) {
            out.modal[k] = v;
        }
        if n_out > 0 {
            for k in 0..n {
                q_split[(k, i)] = out.modal[k].re;
                q_split[(k, c + i)] = out.modal[k].im;
            }
        }
    }
    if n_out > 0 {
        let mut y = Mat::<f64>::zeros(n_out, 2 * c);
        matmul(y.as_mut(), Accum::Replace, problem.phi_output.as_ref(), q_split.as_ref(), 1.0, Par::Seq);
        for i in 0..c {
            let out = chunk.at(i);
            for r in 0..n_out {
                out.outputs[r] = C64::new(y[(r, i)], y[(r, c + i)]);
            }
        }
    }
    for i in 0..c {
        let frequency_hz = input.frequencies_hz[chunk.start + i];
        let out = chunk.at(i);
        if !(all_finite(out.powertrain) && all_finite(out.modal) && all_finite(out.outputs) && all_finite(out.forces)) {
            return Err(Error::NonFinite { what: "the coupled response", frequency_hz });
        }
    }
    Ok(())
}
