//! Per-frequency solvers of the coupled problem (`docs/architecture.md` has the map).
//!
//! - [`batched`]: the driver of the exact solution by elimination through the 3·Nm interface
//!   DOFs (β diagonal), eight frequencies at a time, one per SIMD lane: the [`compliance`] form
//!   `(K⁻¹ + H) f = T Q − u0` first (symmetric, unpivoted), the [`general`] form for the batches
//!   it declines, [`writeback`] for q, the outputs and the rows; the lane types, buffers and
//!   kernels they share are in [`lanes`], [`workspace`], [`lane_lu`], [`lane_mounts`],
//!   [`lane_chassis`] and [`border`] (the modes near resonance kept as unknowns);
//! - [`scalar`]: the same elimination one frequency at a time, keeping modes near resonance
//!   as unknowns (the batched route hands it what it cannot batch);
//! - [`complex_route`]: the same elimination with the chassis's complex modes (β full, or
//!   diagonal on request), poles near resonance kept as unknowns;
//! - [`dense`]: the exact solution of eq. 25 by dense factorisation (the reference, and the
//!   route of a full β whose complex modes are refused), through
//!   [`ldlt`]'s unpivoted `L D Lᵀ` of the complex symmetric system where it holds;
//! - [`series`]: the coupling-matrix approximations — Neumann series (eq. 33), second order
//!   (eqs. 36-38), diagonal (eq. 40) — and ρ(D) one frequency at a time, through the chassis
//!   impedance of [`chassis`];
//! - [`radius`]: ρ(D), which routes each chunk (batched for a diagonal β, else [`series`]).

pub mod batched;
pub(crate) mod border;
pub mod chassis;
pub mod complex_route;
pub mod compliance;
pub mod dense;
pub(crate) mod general;
pub(crate) mod lane_chassis;
pub(crate) mod lane_lu;
pub(crate) mod lane_mounts;
pub(crate) mod lanes;
pub mod ldlt;
pub mod radius;
pub mod scalar;
pub mod series;
pub(crate) mod workspace;
pub(crate) mod writeback;

use std::sync::atomic::{AtomicBool, Ordering};

use crate::C64;

/// A request to stop a sweep early, set by another thread (the bindings set it on Ctrl-C): the
/// workers look at it before each chunk, and the sweep returns [`crate::Error::Cancelled`].
#[derive(Default)]
pub struct Cancel(AtomicBool);

impl Cancel {
    pub fn set(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// Which solution to compute.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Method {
    /// Eq. 25 solved exactly.
    Exact,
    /// `Σ_{k=0}^{K} D^k x0`; `order = Some(K)` sums exactly K + 1 terms, `None` sums until the
    /// increment is below `tolerance` relative to the partial sum, at most `max_terms` terms.
    Neumann {
        order: Option<usize>,
        tolerance: f64,
        max_terms: usize,
    },
    /// `(I + D + D²) x0` (eqs. 36-38).
    SecondOrder,
    /// Second order with Z^c reduced to its diagonal (eq. 40); needs a diagonal β.
    Diagonal,
}

/// Where the solution at one frequency goes (slices into the sweep's output arrays). With L load
/// cases each holds L values per entry, row-major (entry, case).
pub struct FrequencyOut<'a> {
    /// Q^p (6 × L).
    pub powertrain: &'a mut [C64],
    /// q^c (n × L).
    pub modal: &'a mut [C64],
    /// Φ_o q^c (k × L).
    pub outputs: &'a mut [C64],
    /// Force of each mount on the chassis, global (3·Nm × L).
    pub forces: &'a mut [C64],
    /// Series only: did the increment fall below the tolerance, and how many terms were summed.
    pub converged: Option<&'a mut bool>,
    pub terms: Option<&'a mut u32>,
}

use nalgebra::Vector6;

use crate::coupling::{MountBlocks, interface_displacement};
use crate::problem::Problem;

/// Outputs Φ_o q and mount forces `k_i (T_i Q − Φ_a,i q)` from a solution (Q, q).
/// `interface` is 3·Nm-long scratch.
pub(crate) fn recover_outputs_and_forces(
    problem: &Problem,
    blocks: &MountBlocks,
    q_p: &Vector6<C64>,
    out: &mut FrequencyOut<'_>,
    interface: &mut [C64],
) {
    let phi = &problem.phi_output;
    for (r, o) in out.outputs.iter_mut().enumerate() {
        let mut s = C64::new(0.0, 0.0);
        for (k, &qk) in out.modal.iter().enumerate() {
            s += qk * phi[(r, k)];
        }
        *o = s;
    }
    interface_displacement(problem, out.modal, interface);
    blocks.mount_forces(q_p, interface, out.forces);
    out.powertrain.copy_from_slice(q_p.as_slice());
}

/// Refuses a solution with inf or NaN in it (overflow, or a singularity the pivots missed).
pub(crate) fn check_finite(out: &FrequencyOut<'_>, frequency_hz: f64) -> crate::Result<()> {
    use crate::linalg::all_finite;
    if all_finite(out.powertrain)
        && all_finite(out.modal)
        && all_finite(out.outputs)
        && all_finite(out.forces)
    {
        Ok(())
    } else {
        Err(crate::Error::NonFinite {
            what: "the coupled response",
            frequency_hz,
        })
    }
}

/// The output slices of a run of consecutive frequencies.
pub struct ChunkOut<'a> {
    /// Index of the chunk's first frequency in the sweep.
    pub start: usize,
    pub len: usize,
    pub powertrain: &'a mut [C64],
    pub modal: &'a mut [C64],
    pub outputs: &'a mut [C64],
    pub forces: &'a mut [C64],
    /// Empty unless the method is a Neumann series.
    pub converged: &'a mut [bool],
    pub terms: &'a mut [u32],
    /// Set when the caller wants the sweep to stop.
    pub cancel: &'a Cancel,
}

impl ChunkOut<'_> {
    /// The slices of the chunk's `i`-th frequency.
    pub fn at(&mut self, i: usize) -> FrequencyOut<'_> {
        // Per frequency: 6, n, k and 3·Nm values per load case.
        let p = self.powertrain.len() / self.len;
        let n = self.modal.len() / self.len;
        let k = self.outputs.len() / self.len;
        let m = self.forces.len() / self.len;
        FrequencyOut {
            powertrain: &mut self.powertrain[p * i..p * (i + 1)],
            modal: &mut self.modal[n * i..n * (i + 1)],
            outputs: &mut self.outputs[k * i..k * (i + 1)],
            forces: &mut self.forces[m * i..m * (i + 1)],
            converged: self.converged.get_mut(i),
            terms: self.terms.get_mut(i),
        }
    }
}

#[cfg(test)]
pub(crate) mod test_support {
    //! A seeded random problem for the kernels' unit tests.
    use faer::Mat;
    use nalgebra::{Matrix3, Vector3};

    use crate::mount::{MountGeometry, MountProperties};
    use crate::powertrain::mass_matrix;
    use crate::problem::{ModalDamping, Problem};

    pub struct Lcg(pub u64);
    impl Lcg {
        pub fn uniform(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64) / ((1u64 << 53) as f64)
        }
        pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.uniform()
        }
    }

    /// n modes, `n_mounts` mounts with rotated axes, diagonal or full damping.
    pub fn random_problem(
        seed: u64,
        n: usize,
        n_mounts: usize,
        full_damping: bool,
        zeta: f64,
    ) -> (Problem, Vec<MountProperties>) {
        let mut rng = Lcg(seed);
        let m = 3 * n_mounts;
        let phi_attach = Mat::from_fn(m, n, |_, _| rng.range(-0.05, 0.05));
        let phi_output = Mat::from_fn(2, n, |_, _| rng.range(-0.05, 0.05));
        let phi_load = Mat::from_fn(1, n, |_, _| rng.range(-0.05, 0.05));
        let omega_modes: Vec<f64> = (0..n)
            .map(|k| 2.0 * std::f64::consts::PI * (3.0 + 50.0 * k as f64 / n as f64))
            .collect();
        let damping = if full_damping {
            let l = Mat::from_fn(n, n, |_, _| rng.range(0.0, 1.0));
            ModalDamping::Full(Mat::from_fn(n, n, |i, j| {
                (0..n).map(|k| l[(i, k)] * l[(j, k)]).sum::<f64>() / n as f64
            }))
        } else {
            ModalDamping::Diagonal(omega_modes.iter().map(|w| 2.0 * zeta * w).collect())
        };
        let (a, b) = (0.6_f64, 0.8_f64);
        let mounts = (0..n_mounts)
            .map(|_| MountGeometry {
                offset: Vector3::new(
                    rng.range(-0.5, 0.5),
                    rng.range(-0.5, 0.5),
                    rng.range(-0.3, 0.3),
                ),
                axes: Matrix3::new(a, -b, 0.0, b, a, 0.0, 0.0, 0.0, 1.0),
            })
            .collect();
        let props = (0..n_mounts)
            .map(|_| MountProperties {
                stiffness: [
                    rng.range(2e5, 1e6),
                    rng.range(2e5, 1e6),
                    rng.range(2e5, 1e6),
                ],
                damping: [
                    rng.range(1e2, 1e3),
                    rng.range(1e2, 1e3),
                    rng.range(1e2, 1e3),
                ],
                loss_factor: 0.05,
            })
            .collect();
        let inertia = Matrix3::new(20.0, 1.0, 0.0, 1.0, 30.0, 2.0, 0.0, 2.0, 40.0);
        let problem = Problem::new(
            mass_matrix(300.0, &inertia),
            mounts,
            phi_attach,
            phi_output,
            phi_load,
            omega_modes,
            damping,
        )
        .unwrap();
        (problem, props)
    }
}
