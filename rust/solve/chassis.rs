//! The chassis with its mounts grounded, `Z^c = (Λ + jωβ + Φ_aᵀ K̂^cc Φ_a − ω² I)⁻¹` (eq. 27),
//! applied without forming it when β is diagonal or through the chassis's complex modes.

use faer::linalg::solvers::{PartialPivLu, Solve};

use std::cell::RefCell;
use std::sync::Arc;

use crate::C64;
use crate::complex_modes::{
    ComplexModes, Receptance, Rows, apply_receptance, apply_receptance_to_interface, receptance_at,
};
use crate::coupling::{MountBlocks, chassis_dynamic_stiffness, interface_displacement};
use crate::error::{Error, Result};
use crate::linalg::{SmallLu, checked_lu, norm1};
use crate::problem::{ModalDamping, Problem, Route};

const ZERO: C64 = C64 { re: 0.0, im: 0.0 };

use crate::tolerances::NEAR_RESONANCE;

/// `Δ_k = ω_k² − ω² + jωβ_kk`.
#[inline(always)]
pub fn modal_impedance(omega_k: f64, beta_kk: f64, omega: f64) -> C64 {
    C64::new(omega_k * omega_k - omega * omega, omega * beta_kk)
}

/// Is mode k so close to resonance that it must be kept out of the low-rank elimination?
#[inline(always)]
pub fn near_resonance(delta: C64, mount_scale: f64, attach_weight: f64) -> bool {
    let d = norm1(delta);
    d == 0.0 || d <= NEAR_RESONANCE * mount_scale * attach_weight
}

/// The impedance `a_r (jω − λ_r)` of pole p: the analogue of a mode's `Δ_k` for the
/// near-resonance test.
#[inline(always)]
pub(crate) fn pole_impedance(modes: &ComplexModes, p: usize, omega: f64) -> C64 {
    let (cr, ci) = (-modes.lambda_re[p], omega - modes.lambda_im[p]);
    let (ar, ai) = (modes.norm_re[p], modes.norm_im[p]);
    C64::new(cr * ar - ci * ai, cr * ai + ci * ar)
}

/// Is a pole so near jω that the expansion would lose the digits the dense route keeps? The
/// near-resonance test of the modes on each pole's impedance.
#[inline(always)]
pub(crate) fn near_pole(modes: &ComplexModes, blocks: &MountBlocks, omega: f64) -> bool {
    let mut near = false;
    for p in 0..modes.n_poles() {
        near |= near_resonance(
            pole_impedance(modes, p, omega),
            blocks.scale,
            modes.attach_weight[p],
        );
    }
    near
}

/// The poles [`near_pole`] finds, into `out`.
#[inline(always)]
pub(crate) fn near_poles(
    modes: &ComplexModes,
    blocks: &MountBlocks,
    omega: f64,
    out: &mut Vec<usize>,
) {
    out.clear();
    if near_pole(modes, blocks, omega) {
        out.extend((0..modes.n_poles()).filter(|&p| {
            near_resonance(
                pole_impedance(modes, p, omega),
                blocks.scale,
                modes.attach_weight[p],
            )
        }));
    }
}

/// `H_aa = Φ_a Δ⁻¹ Φ_aᵀ` (m × m, row-major, symmetric) from the pair products.
pub fn interface_receptance(problem: &Problem, inv_delta: &[C64], out: &mut [C64]) {
    let m = problem.n_interface();
    let np = problem.pairs.count;
    let mut packed = vec![ZERO; np];
    for (k, &d) in inv_delta.iter().enumerate() {
        let col = &problem.pairs.values[k * problem.pairs.stride..k * problem.pairs.stride + np];
        for (p, &v) in col.iter().enumerate() {
            packed[p] += d * v;
        }
    }
    let mut p = 0;
    for a in 0..m {
        for b in a..m {
            out[a * m + b] = packed[p];
            out[b * m + a] = packed[p];
            p += 1;
        }
    }
}

/// How Z^c is applied at one frequency.
pub enum ChassisImpedance {
    /// β diagonal, no mode near resonance: `Z^c = Δ⁻¹ − Δ⁻¹ Φ_aᵀ K̂^cc (I + H K̂^cc)⁻¹ Φ_a Δ⁻¹`.
    LowRank { inv_delta: Vec<C64>, lu: SmallLu },
    /// Any β through its complex modes, no pole near jω: the same update with
    /// `Z₀⁻¹ = Σ_r u_r u_rᵀ / (a_r (jω − λ_r))` in place of `Δ⁻¹` (`d₊`, `d₋` per pole).
    ComplexModal {
        modes: Arc<ComplexModes>,
        plus: Vec<C64>,
        minus: Vec<C64>,
        /// `H = Φ_a Z₀⁻¹ Φ_aᵀ` (m × m, row-major) and the LU of `I + H K̂^cc`.
        h: Vec<C64>,
        lu: SmallLu,
        /// 2P-long scratch of the pole sums, and an n-long one for the update's term.
        coefficients: RefCell<Vec<C64>>,
        back: RefCell<Vec<C64>>,
    },
    /// Dense LU of the chassis block.
    Dense { lu: PartialPivLu<C64> },
    /// The diagonal approximation (eq. 40): `1 / (Δ_k + ŵ_k²)`.
    Diagonal { inv: Vec<C64> },
}

impl ChassisImpedance {
    /// The exact Z^c at ω by `route` (the problem's, resolved once per chunk): low-rank when β
    /// is diagonal or through the complex modes, unless a mode or pole is near resonance.
    pub fn exact(
        problem: &Problem,
        blocks: &MountBlocks,
        omega: f64,
        frequency_hz: f64,
        route: &Route,
    ) -> Result<Self> {
        let singular = Error::Singular {
            what: "the grounded chassis impedance Z^c",
            frequency_hz,
        };
        // I + H K̂^cc, factored.
        let update = |h: &[C64]| -> Result<SmallLu> {
            let m = problem.n_interface();
            let mut lu = SmallLu::default();
            lu.reset(m);
            for a in 0..m {
                for (i, k) in blocks.k.iter().enumerate() {
                    for c in 0..3 {
                        let mut s = ZERO;
                        for d in 0..3 {
                            s += h[a * m + 3 * i + d] * k[(d, c)];
                        }
                        lu.set(a, 3 * i + c, s);
                    }
                }
                lu.add(a, a, C64::new(1.0, 0.0));
            }
            lu.factor().map_err(|_| singular.clone())?;
            Ok(lu)
        };
        match (route, &problem.damping) {
            (Route::ComplexModes(modes), _) if !near_pole(modes, blocks, omega) => {
                let mut rec = Receptance::default();
                let rows = Rows::default();
                receptance_at(modes, &rows, &[], omega, &[], &mut rec);
                let lu = update(&rec.h)?;
                return Ok(Self::ComplexModal {
                    modes: Arc::clone(modes),
                    plus: rec.plus,
                    minus: rec.minus,
                    h: rec.h,
                    lu,
                    coefficients: RefCell::new(vec![ZERO; modes.n_pseudo()]),
                    back: RefCell::new(vec![ZERO; modes.n_modes()]),
                });
            }
            (Route::Elimination, ModalDamping::Diagonal(beta)) => {
                let n = problem.n_modes();
                let mut inv_delta = vec![ZERO; n];
                let mut dense = false;
                for k in 0..n {
                    let delta = modal_impedance(problem.omega_modes[k], beta[k], omega);
                    if near_resonance(delta, blocks.scale, problem.attach_weight[k]) {
                        dense = true;
                        break;
                    }
                    inv_delta[k] = delta.inv();
                }
                if !dense {
                    let m = problem.n_interface();
                    let mut h = vec![ZERO; m * m];
                    interface_receptance(problem, &inv_delta, &mut h);
                    let lu = update(&h)?;
                    return Ok(Self::LowRank { inv_delta, lu });
                }
            }
            _ => {}
        }
        let c = chassis_dynamic_stiffness(problem, blocks, omega);
        let lu = checked_lu(c.as_ref()).map_err(|_| singular)?;
        Ok(Self::Dense { lu })
    }

    /// The diagonal approximation of eq. 40 (β must be diagonal).
    pub fn diagonal(
        problem: &Problem,
        blocks: &MountBlocks,
        omega: f64,
        frequency_hz: f64,
    ) -> Result<Self> {
        let ModalDamping::Diagonal(beta) = &problem.damping else {
            return Err(crate::error::invalid(
                "method 'diagonal' needs a diagonal modal damping matrix",
            ));
        };
        let phi = &problem.phi_attach;
        let mut inv = Vec::with_capacity(problem.n_modes());
        for k in 0..problem.n_modes() {
            // ŵ_k² = Σ_i φ_ikᵀ k_i φ_ik, the diagonal of Φ_aᵀ K̂^cc Φ_a.
            let mut w2 = ZERO;
            for (i, km) in blocks.k.iter().enumerate() {
                for r in 0..3 {
                    for c in 0..3 {
                        w2 += km[(r, c)] * (phi[(3 * i + r, k)] * phi[(3 * i + c, k)]);
                    }
                }
            }
            let d = modal_impedance(problem.omega_modes[k], beta[k], omega) + w2;
            if d == ZERO {
                return Err(Error::Singular {
                    what: "the diagonal chassis impedance (eq. 40)",
                    frequency_hz,
                });
            }
            inv.push(d.inv());
        }
        Ok(Self::Diagonal { inv })
    }

    /// `out ← Φ_a Z^c Φ_aᵀ v` (3·Nm) without going through the modes, where Z^c is held as the
    /// complex modes' low-rank update: `(I + H K̂^cc)⁻¹ H v` (push-through of the update).
    /// `false` for the other forms.
    pub fn interface_apply(&self, v: &[C64], out: &mut [C64]) -> bool {
        let Self::ComplexModal { h, lu, .. } = self else {
            return false;
        };
        let m = v.len();
        for (a, o) in out.iter_mut().enumerate() {
            *o = h[a * m..(a + 1) * m]
                .iter()
                .zip(v)
                .map(|(x, y)| x * y)
                .sum();
        }
        lu.solve(out);
        true
    }

    /// `x ← Z^c x` (n); `blocks` are the mount blocks Z^c was built with; `t` and `r` are
    /// 3·Nm-long scratch.
    pub fn apply(
        &self,
        problem: &Problem,
        blocks: &MountBlocks,
        x: &mut [C64],
        t: &mut [C64],
        r: &mut [C64],
    ) {
        match self {
            Self::Diagonal { inv } => x.iter_mut().zip(inv).for_each(|(v, d)| *v *= d),
            Self::Dense { lu } => {
                let n = x.len();
                lu.solve_in_place(faer::MatMut::from_column_major_slice_mut(x, n, 1));
            }
            Self::ComplexModal {
                modes,
                plus,
                minus,
                lu,
                coefficients,
                back,
                ..
            } => {
                let coefficients = &mut coefficients.borrow_mut()[..];
                apply_receptance(modes, plus, minus, x, coefficients);
                interface_displacement(problem, x, t);
                lu.solve(t);
                blocks.kcc_times(t, r);
                let back = &mut back.borrow_mut()[..];
                apply_receptance_to_interface(modes, plus, minus, r, back, coefficients);
                x.iter_mut().zip(back.iter()).for_each(|(v, b)| *v -= b);
            }
            Self::LowRank { inv_delta, lu } => {
                x.iter_mut().zip(inv_delta).for_each(|(v, d)| *v *= d);
                interface_displacement(problem, x, t);
                lu.solve(t);
                blocks.kcc_times(t, r);
                // x −= Δ⁻¹ Φ_aᵀ r, one mode at a time (no n-long temporary).
                let phi = &problem.phi_attach_rows;
                let n = x.len();
                for (k, (v, d)) in x.iter_mut().zip(inv_delta).enumerate() {
                    let back: C64 = r
                        .iter()
                        .enumerate()
                        .map(|(a, &ra)| ra * phi[a * n + k])
                        .sum();
                    *v -= back * d;
                }
            }
        }
    }
}
