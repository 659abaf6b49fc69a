//! Many designs of one problem in one call: each design replaces the mounts' properties (and,
//! optionally, their geometry) and is swept over the same frequencies and loads. What does not
//! depend on the mounts — the attachment, output and load rows of Φ, the modal frequencies and
//! damping, the pair products of the interface receptance — is the problem's, built once.
//!
//! Designs that change only the mounts' properties are solved together: the sweeps of a group
//! of designs are laid end to end as one sweep of G·F entries, each with its design's
//! properties, so that the frequency loop ([`crate::sweep`]) runs its SIMD batches and threads
//! across designs and frequencies alike, with no per-design start-up. Designs that move or
//! turn mounts get the problem with their geometry, one design at a time.
//!
//! With a full β the dense route would factor a (6 + n) system per design and frequency. But
//! the chassis does not change with the mounts: per frequency, the chassis receptances at the
//! mounts, outputs and loads (`Φ_a Z_c⁻¹ Φ_aᵀ`, `Φ_o Z_c⁻¹ Φ_aᵀ`, and the displacements the
//! chassis load gives there, `Z_c = Λ − ω² I + jωβ`) are formed once for every design, and
//! each design is then the (6 + 3Nm) interface system of the elimination route
//! ([`crate::solve::scalar`]) with that receptance in place of the diagonal one. The
//! receptances are the sums over the chassis's complex modes where the problem's route is
//! theirs ([`crate::solve::complex_route`]; a pole near jω sends the design to the problem's own
//! route, which keeps that pole as an unknown), else
//! they come from one n × n factorisation per frequency. Where
//! `Z_c` is ill-conditioned (near a lightly damped chassis mode; the threshold is
//! [`CHASSIS_RECEPTANCE_CONDITION`]) that frequency goes to the dense route, design by design,
//! and so does a design for which a mode is near resonance by the elimination route's own test
//! (which would keep that mode as an unknown).
//!
//! Nothing here depends on the thread count: the grouping depends on the number of frequencies
//! only and the factorisations are sequential, so the same designs in the same call give the
//! same bits on any machine's pool. (Across groupings a design can differ at round-off: the
//! batched route picks one form per SIMD batch of eight entries, and a batch may hold the
//! frequencies of two designs.)

use std::borrow::Cow;
use std::sync::Arc;

use faer::Mat;
use faer::linalg::solvers::Solve;
use rayon::prelude::*;

use crate::C64;
use crate::complex_modes::{self, ComplexModes};
use crate::coupling::{MountBlocks, modal_load};
use crate::error::{Error, Result, invalid};
use crate::linalg::{SmallLu, all_finite, lu_with_condition};
use crate::mount::{MountGeometry, MountProperties};
use crate::problem::{ModalDamping, Problem, Route, SweepInput};
use crate::solve::chassis::{modal_impedance, near_pole, near_resonance};
use crate::solve::scalar::interface_system;
use crate::solve::{Cancel, Method, compliance};
use crate::sweep;
use crate::tolerances::CHASSIS_RECEPTANCE_CONDITION;

/// Design-frequency entries per grouped sweep: enough for every thread to have several chunks
/// of whole SIMD batches, few enough that the group's tiled inputs stay small.
const GROUP_ENTRIES: usize = 4096;

/// Bytes of results a group of full-β designs holds at most (the receptance is formed once per
/// frequency and group: large groups amortise it).
const FULL_GROUP_BYTES: usize = 64 << 20;

/// The designs of a call.
#[derive(Debug, Clone, Copy)]
pub struct Designs<'a> {
    /// D × R × Nm mount properties, R = 1 (the same at every frequency) or F.
    pub properties: &'a [MountProperties],
    /// R: 1 or the number of frequencies.
    pub rows: usize,
    /// D × Nm mount geometries, or empty: every design keeps the problem's geometry.
    pub geometry: &'a [MountGeometry],
}

/// Which of a design's arrays to return (the others are computed but not kept).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Keep {
    pub powertrain: bool,
    pub outputs: bool,
    pub mount_forces: bool,
}

/// The kept responses, row-major with the design first: D × F × 6, D × F × k, D × F × 3Nm
/// (empty when not kept).
#[derive(Debug, Clone, Default)]
pub struct DesignOutput {
    pub powertrain: Vec<C64>,
    pub outputs: Vec<C64>,
    pub mount_forces: Vec<C64>,
}

/// A design whose sweep failed, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct DesignFailure {
    pub design: usize,
    pub error: Error,
}

impl From<Error> for DesignFailure {
    fn from(error: Error) -> Self {
        Self { design: 0, error }
    }
}

impl<'a> Designs<'a> {
    /// The number of designs, after checking the arrays' lengths against the problem.
    fn count(&self, problem: &Problem, frequencies: usize) -> Result<usize> {
        let nm = problem.n_mounts();
        if self.rows != 1 && self.rows != frequencies {
            return Err(invalid(
                "mount properties: expected one set per design and mount, or per design, frequency and mount",
            ));
        }
        let per_design = self.rows * nm;
        if per_design == 0 || !self.properties.len().is_multiple_of(per_design) {
            return Err(invalid(
                "mount properties: expected (D, F, Nm) or (D, 1, Nm) sets",
            ));
        }
        let d = self.properties.len() / per_design;
        if !self.geometry.is_empty() && self.geometry.len() != d * nm {
            return Err(invalid(format!(
                "mount geometry: expected {d} × {nm} offsets and axes, got {} mounts",
                self.geometry.len()
            )));
        }
        Ok(d)
    }

    fn properties_of(&self, design: usize, nm: usize) -> &'a [MountProperties] {
        let per = self.rows * nm;
        &self.properties[design * per..(design + 1) * per]
    }

    /// The mounts' properties of `design` at frequency `j`.
    fn properties_at(&self, design: usize, j: usize, nm: usize) -> &'a [MountProperties] {
        let own = self.properties_of(design, nm);
        if self.rows == 1 {
            own
        } else {
            &own[j * nm..(j + 1) * nm]
        }
    }
}

/// The response of every design to `input`'s frequencies and loads by `method`
/// (`input.mount_properties` is not used: each design brings its own). An error names the
/// first design that failed.
pub fn design_responses(
    problem: &Problem,
    designs: &Designs<'_>,
    input: &SweepInput<'_>,
    method: Method,
    keep: Keep,
    cancel: &Cancel,
) -> std::result::Result<DesignOutput, DesignFailure> {
    let nm = problem.n_mounts();
    let f = input.len();
    let d = designs.count(problem, f)?;
    if input.cases != 1 {
        return Err(invalid("powertrain_load: designs are swept with one load case").into());
    }
    if d > 0 {
        problem.check_input(&SweepInput {
            mount_properties: designs.properties_of(0, nm),
            ..*input
        })?;
    }
    let k = problem.n_outputs();
    let m = problem.n_interface();
    let widths = [
        if keep.powertrain { 6 } else { 0 },
        if keep.outputs { k } else { 0 },
        if keep.mount_forces { m } else { 0 },
    ];
    let total = |w: usize| d.checked_mul(f).and_then(|x| x.checked_mul(w));
    let sizes: Vec<usize> = widths
        .iter()
        .map(|&w| {
            total(w).ok_or(Error::OutOfMemory {
                gib: f64::INFINITY,
                what: "any address space",
            })
        })
        .collect::<Result<_>>()?;
    sweep::check_output_size(&[&[sizes[0] + sizes[1] + sizes[2]]])?;
    let mut out = DesignOutput {
        powertrain: vec![C64::new(0.0, 0.0); sizes[0]],
        outputs: vec![C64::new(0.0, 0.0); sizes[1]],
        mount_forces: vec![C64::new(0.0, 0.0); sizes[2]],
    };
    if d == 0 || f == 0 {
        return Ok(out);
    }
    // Full β, the mounts' geometry unchanged, the exact method: through the chassis receptance.
    let receptance = designs.geometry.is_empty()
        && method == Method::Exact
        && matches!(problem.damping, ModalDamping::Full(_));
    let per_design = f * (6 + k + m) * std::mem::size_of::<C64>();
    let group = if receptance {
        (FULL_GROUP_BYTES / per_design.max(1)).clamp(1, d)
    } else if designs.geometry.is_empty() {
        (GROUP_ENTRIES / f).clamp(1, d)
    } else {
        1
    };
    let mut start = 0;
    while start < d {
        if cancel.is_set() {
            return Err(DesignFailure {
                design: start,
                error: Error::Cancelled,
            });
        }
        let count = group.min(d - start);
        let problem = if designs.geometry.is_empty() {
            Cow::Borrowed(problem)
        } else {
            let mut own = problem.clone();
            own.mounts = designs.geometry[start * nm..(start + 1) * nm].to_vec();
            Cow::Owned(own)
        };
        let solve = |first: usize, count: usize| {
            if receptance {
                solve_group_by_receptance(&problem, designs, input, first, count, cancel)
            } else {
                solve_group(&problem, designs, input, method, first, count, cancel)
            }
        };
        let response = match solve(start, count) {
            Ok(r) => r,
            // Which design of the group failed: each alone (a rare path).
            Err(error) if count > 1 && error != Error::Cancelled => {
                let design = (start..start + count)
                    .find(|&g| solve(g, 1).is_err())
                    .unwrap_or(start);
                return Err(DesignFailure { design, error });
            }
            Err(error) => {
                return Err(DesignFailure {
                    design: start,
                    error,
                });
            }
        };
        for (kept, (part, width)) in [
            (&mut out.powertrain, (&response.powertrain, widths[0])),
            (&mut out.outputs, (&response.outputs, widths[1])),
            (&mut out.mount_forces, (&response.mount_forces, widths[2])),
        ] {
            if width > 0 {
                kept[start * f * width..(start + count) * f * width].copy_from_slice(part);
            }
        }
        start += count;
    }
    Ok(out)
}

/// One sweep of designs `start..start + count` laid end to end (frequencies, properties and
/// loads repeated per design).
fn solve_group(
    problem: &Problem,
    designs: &Designs<'_>,
    input: &SweepInput<'_>,
    method: Method,
    start: usize,
    count: usize,
    cancel: &Cancel,
) -> Result<sweep::SweepOutput> {
    let nm = problem.n_mounts();
    let f = input.len();
    let frequencies: Vec<f64> = input.frequencies_hz.repeat(count);
    let mut properties = Vec::with_capacity(count * f * nm);
    for g in start..start + count {
        let own = designs.properties_of(g, nm);
        if designs.rows == 1 {
            for _ in 0..f {
                properties.extend_from_slice(own);
            }
        } else {
            properties.extend_from_slice(own);
        }
    }
    // A load without a frequency axis holds for every entry as it is.
    let powertrain_load: Cow<'_, [C64]> = if input.powertrain_load.len() == 6 {
        Cow::Borrowed(input.powertrain_load)
    } else {
        Cow::Owned(input.powertrain_load.repeat(count))
    };
    let chassis_load = input.chassis_load.repeat(count);
    let tiled = SweepInput {
        frequencies_hz: &frequencies,
        mount_properties: &properties,
        powertrain_load: &powertrain_load,
        chassis_load: &chassis_load,
        cases: 1,
        // Only the exact method can skip the modal coordinates; no design keeps them.
        modal: method != Method::Exact,
    };
    sweep::frequency_response_with(problem, &tiled, method, compliance::enabled(), cancel)
}

/// The chassis receptances at one frequency (full β), shared by every design: `H = Φ_a Z_c⁻¹
/// Φ_aᵀ` (3Nm × 3Nm), `R = Φ_o Z_c⁻¹ Φ_aᵀ` (k × 3Nm), and the displacements the chassis load
/// gives on its own at the mounts (`u0 = Φ_a Z_c⁻¹ g`) and the outputs (`o0 = Φ_o Z_c⁻¹ g`),
/// `g = Φ_lᵀ F^c`. None when `Z_c` is too ill-conditioned for the receptance to keep the
/// digits the dense route would. `modal` holds each mode's own impedance `ω_k² − ω² + jωβ_kk`
/// for the near-resonance test of each design.
/// With the chassis's complex modes, `poles` holds them instead, for the same test on
/// `a_r (jω − λ_r)`.
struct Receptance {
    h: Vec<C64>,
    r: Vec<C64>,
    u0: Vec<C64>,
    o0: Vec<C64>,
    modal: Vec<C64>,
    poles: Option<Arc<ComplexModes>>,
}

/// The receptances of [`Receptance`] from the complex modes: sums over the poles, no
/// factorisation (the same route as the sweep's, [`crate::solve::complex_route`]).
fn receptance_from_modes(
    problem: &Problem,
    modes: &Arc<ComplexModes>,
    rows: &complex_modes::Rows,
    input: &SweepInput<'_>,
    j: usize,
) -> Option<Receptance> {
    let (m, k, l) = (
        problem.n_interface(),
        problem.n_outputs(),
        problem.n_loads(),
    );
    let omega = input.omega(j);
    let mut rec = complex_modes::Receptance::default();
    let amplitudes = if l > 0 {
        input.chassis_load_at(j, l)
    } else {
        &[]
    };
    complex_modes::receptance_at(modes, rows, amplitudes, omega, &[], &mut rec);
    let zero = C64::new(0.0, 0.0);
    let mut r = vec![zero; k * m];
    let mut o0 = vec![zero; k];
    for p in 0..modes.n_poles() {
        let pair = p < modes.pairs;
        let (dp, dm) = (rec.plus[p], rec.minus[p]);
        let w = &modes.attach[p * m..(p + 1) * m];
        for o in 0..k {
            let wo = rows.output[p * k + o];
            let (ap, am) = (wo * dp, wo.conj() * dm);
            for a in 0..m {
                r[o * m + a] += ap * w[a];
                if pair {
                    r[o * m + a] += am * w[a].conj();
                }
            }
            if l > 0 {
                o0[o] += ap * rec.load_plus[p];
                if pair {
                    o0[o] += am * rec.load_minus[p];
                }
            }
        }
    }
    let out = Receptance {
        h: rec.h,
        r,
        u0: rec.u0,
        o0,
        modal: Vec::new(),
        poles: Some(Arc::clone(modes)),
    };
    [&out.h, &out.r, &out.u0, &out.o0]
        .iter()
        .all(|v| all_finite(v))
        .then_some(out)
}

fn receptance_at(
    problem: &Problem,
    beta: &Mat<f64>,
    input: &SweepInput<'_>,
    j: usize,
) -> Option<Receptance> {
    let n = problem.n_modes();
    let (m, k, l) = (
        problem.n_interface(),
        problem.n_outputs(),
        problem.n_loads(),
    );
    let omega = input.omega(j);
    let zc = Mat::<C64>::from_fn(n, n, |r, c| {
        let mut z = C64::new(0.0, omega * beta[(r, c)]);
        if r == c {
            let wk = problem.omega_modes[r];
            z += C64::new(wk * wk - omega * omega, 0.0);
        }
        z
    });
    // Z_c⁻¹ [Φ_aᵀ | g].
    let mut x = Mat::<C64>::from_fn(n, m + 1, |r, c| {
        if c < m {
            C64::new(problem.phi_attach[(c, r)], 0.0)
        } else {
            C64::new(0.0, 0.0)
        }
    });
    if l > 0 {
        let mut g = vec![C64::new(0.0, 0.0); n];
        modal_load(problem, input.chassis_load_at(j, l), &mut g);
        for (r, v) in g.into_iter().enumerate() {
            x[(r, m)] = v;
        }
    }
    // faer is built without its rayon feature (Cargo.toml): the factorisation is sequential,
    // so the receptance does not depend on the thread count.
    let (lu, condition) = lu_with_condition(zc.as_ref()).ok()?;
    if !(condition <= CHASSIS_RECEPTANCE_CONDITION) {
        return None;
    }
    lu.solve_in_place(x.as_mut());
    let project = |phi: &Mat<f64>, row: usize, col: usize| {
        (0..n).fold(C64::new(0.0, 0.0), |s, q| s + x[(q, col)] * phi[(row, q)])
    };
    let h = (0..m * m)
        .map(|p| project(&problem.phi_attach, p / m, p % m))
        .collect();
    let r = (0..k * m)
        .map(|p| project(&problem.phi_output, p / m, p % m))
        .collect();
    let u0 = (0..m).map(|a| project(&problem.phi_attach, a, m)).collect();
    let o0 = (0..k).map(|o| project(&problem.phi_output, o, m)).collect();
    let modal = (0..n)
        .map(|q| modal_impedance(problem.omega_modes[q], beta[(q, q)], omega))
        .collect();
    let out = Receptance {
        h,
        r,
        u0,
        o0,
        modal,
        poles: None,
    };
    [&out.h, &out.r, &out.u0, &out.o0]
        .iter()
        .all(|v| all_finite(v))
        .then_some(out)
}

/// One design at one frequency through the chassis receptance: the (6 + 3Nm) system of the
/// elimination route, `[K^p − ω² M^p, −K̂^pc; −H K̂^cp, I + H K̂^cc] [Q; u] = [F^p; u0]`, then the
/// mount forces on the chassis `k_i (T_i Q − u_i)` and the outputs `o0 + R (forces)`.
fn design_by_receptance(
    problem: &Problem,
    rec: &Receptance,
    props: &[MountProperties],
    load: &[C64],
    omega: f64,
    frequency_hz: f64,
    ws: &mut (MountBlocks, SmallLu, Vec<C64>),
    out: (&mut [C64], &mut [C64], &mut [C64]),
) -> Result<()> {
    let (m, k) = (problem.n_interface(), problem.n_outputs());
    let (blocks, lu, rhs) = ws;
    blocks.evaluate(problem, props, omega);
    // A mode so near resonance (the elimination route's test, against this design's mounts)
    // that Z_c⁻¹ would lose the digits the dense route keeps.
    let resonant = match &rec.poles {
        Some(modes) => near_pole(modes, blocks, omega),
        None => rec
            .modal
            .iter()
            .zip(&problem.attach_weight)
            .any(|(&delta, &weight)| near_resonance(delta, blocks.scale, weight)),
    };
    if resonant {
        return Err(Error::Singular {
            what: "the chassis receptance (a mode near resonance)",
            frequency_hz,
        });
    }
    lu.reset(6 + m);
    interface_system(problem, blocks, &rec.h, omega, lu);
    lu.factor().map_err(|_| Error::Singular {
        what: "the coupled system (eq. 25)",
        frequency_hz,
    })?;
    rhs.clear();
    rhs.extend_from_slice(&load[..6]);
    rhs.extend_from_slice(&rec.u0);
    lu.solve(rhs);
    let (powertrain, outputs, forces) = out;
    powertrain.copy_from_slice(&rhs[..6]);
    let q = nalgebra::Vector6::from_column_slice(&rhs[..6]);
    blocks.mount_forces(&q, &rhs[6..6 + m], forces);
    for o in 0..k {
        let row = &rec.r[o * m..(o + 1) * m];
        outputs[o] = rec.o0[o]
            + row
                .iter()
                .zip(forces.iter())
                .map(|(a, b)| a * b)
                .sum::<C64>();
    }
    if all_finite(powertrain) && all_finite(outputs) && all_finite(forces) {
        Ok(())
    } else {
        Err(Error::NonFinite {
            what: "the coupled response",
            frequency_hz,
        })
    }
}

/// One frequency's results for a group of designs: CG motion, outputs, mount forces.
type FrequencyParts = (Vec<C64>, Vec<C64>, Vec<C64>);

/// Designs `start..start + count` with a full β through the chassis receptance, in parallel
/// over frequencies; a frequency where the receptance is refused goes to the dense route.
fn solve_group_by_receptance(
    problem: &Problem,
    designs: &Designs<'_>,
    input: &SweepInput<'_>,
    start: usize,
    count: usize,
    cancel: &Cancel,
) -> Result<sweep::SweepOutput> {
    let ModalDamping::Full(beta) = &problem.damping else {
        return Err(invalid(
            "the chassis receptance route needs a full modal damping matrix",
        ));
    };
    let nm = problem.n_mounts();
    let f = input.len();
    let (m, k) = (problem.n_interface(), problem.n_outputs());
    let zero = C64::new(0.0, 0.0);
    let complex = match problem.route_for(count * f) {
        Route::ComplexModes(modes) => {
            let rows = complex_modes::Rows::new(&problem.phi_output, &problem.phi_load, &modes);
            Some((modes, rows))
        }
        _ => None,
    };
    // Per frequency, every design: (count × 6), (count × k), (count × m).
    let per_frequency: Vec<Result<FrequencyParts>> = (0..f)
        .into_par_iter()
        .map_init(
            || (MountBlocks::new(nm), SmallLu::default(), Vec::new()),
            |ws, j| {
                if cancel.is_set() {
                    return Err(Error::Cancelled);
                }
                let mut pt = vec![zero; count * 6];
                let mut out = vec![zero; count * k];
                let mut forces = vec![zero; count * m];
                let frequency_hz = input.frequencies_hz[j];
                let load = input.powertrain_load_at(j);
                let rec = match &complex {
                    Some((modes, rows)) => receptance_from_modes(problem, modes, rows, input, j),
                    None => receptance_at(problem, beta, input, j),
                };
                for g in 0..count {
                    let parts = (
                        &mut pt[g * 6..(g + 1) * 6],
                        &mut out[g * k..(g + 1) * k],
                        &mut forces[g * m..(g + 1) * m],
                    );
                    if let Some(rec) = &rec {
                        let props = designs.properties_at(start + g, j, nm);
                        let solved = design_by_receptance(
                            problem,
                            rec,
                            props,
                            load,
                            input.omega(j),
                            frequency_hz,
                            ws,
                            (&mut *parts.0, &mut *parts.1, &mut *parts.2),
                        );
                        if solved.is_ok() {
                            continue;
                        }
                    }
                    // The dense route: this frequency's chassis block, or this design's system,
                    // is too ill-conditioned for the receptance.
                    let one = single_frequency(problem, designs, input, start + g, j, cancel)?;
                    parts.0.copy_from_slice(&one.powertrain);
                    parts.1.copy_from_slice(&one.outputs);
                    parts.2.copy_from_slice(&one.mount_forces);
                }
                Ok((pt, out, forces))
            },
        )
        .collect();
    let mut result = sweep::SweepOutput {
        powertrain: vec![zero; count * f * 6],
        outputs: vec![zero; count * f * k],
        mount_forces: vec![zero; count * f * m],
        ..Default::default()
    };
    for (j, solved) in per_frequency.into_iter().enumerate() {
        let (pt, out, forces) = solved?;
        for g in 0..count {
            let at = g * f + j;
            result.powertrain[at * 6..(at + 1) * 6].copy_from_slice(&pt[g * 6..(g + 1) * 6]);
            result.outputs[at * k..(at + 1) * k].copy_from_slice(&out[g * k..(g + 1) * k]);
            result.mount_forces[at * m..(at + 1) * m].copy_from_slice(&forces[g * m..(g + 1) * m]);
        }
    }
    Ok(result)
}

/// One design at one frequency by the problem's own route (for a full β the complex modes,
/// with the poles near jω as unknowns, or the dense route).
fn single_frequency(
    problem: &Problem,
    designs: &Designs<'_>,
    input: &SweepInput<'_>,
    design: usize,
    j: usize,
    cancel: &Cancel,
) -> Result<sweep::SweepOutput> {
    let nm = problem.n_mounts();
    let props = designs.properties_at(design, j, nm);
    let load = input.powertrain_load_at(j);
    let n_loads = problem.n_loads();
    let one = SweepInput {
        frequencies_hz: &input.frequencies_hz[j..j + 1],
        mount_properties: props,
        powertrain_load: load,
        chassis_load: &input.chassis_load[j * n_loads..(j + 1) * n_loads],
        cases: 1,
        modal: false,
    };
    sweep::frequency_response_with(problem, &one, Method::Exact, compliance::enabled(), cancel)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::test_support::random_problem;

    fn props_of(base: &[MountProperties], scale: f64) -> Vec<MountProperties> {
        base.iter()
            .map(|p| MountProperties {
                stiffness: p.stiffness.map(|k| k * scale),
                damping: p.damping.map(|c| c * (2.0 - scale)),
                loss_factor: p.loss_factor * scale,
            })
            .collect()
    }

    /// Every design of a call equals its own sweep, for designs grouped end to end (diagonal
    /// β: the batched route; full β: the dense one), for per-frequency properties and for
    /// designs with their own geometry.
    #[test]
    fn each_design_equals_its_own_sweep() {
        for full in [false, true] {
            let (problem, base) = random_problem(7, 12, 3, full, 0.03);
            let freqs: Vec<f64> = (0..37).map(|i| 1.0 + 1.7 * i as f64).collect();
            let f = freqs.len();
            let nm = problem.n_mounts();
            let scales = [0.6, 1.0, 1.3, 0.9, 1.7];
            let load: Vec<C64> = (0..6).map(|i| C64::new(1.0 + i as f64, 0.5)).collect();
            let chassis: Vec<C64> = (0..f).map(|j| C64::new(0.1 * j as f64, -1.0)).collect();
            for rows in [1, f] {
                let mut properties = Vec::new();
                for &s in &scales {
                    let p = props_of(&base, s);
                    for _ in 0..rows {
                        properties.extend_from_slice(&p);
                    }
                }
                let mut geometry = Vec::new();
                for (g, _) in scales.iter().enumerate() {
                    for mount in &problem.mounts {
                        let mut moved = *mount;
                        moved.offset.x += 0.01 * g as f64;
                        geometry.push(moved);
                    }
                }
                for geometry in [&[][..], &geometry[..]] {
                    let designs = Designs {
                        properties: &properties,
                        rows,
                        geometry,
                    };
                    let input = SweepInput {
                        frequencies_hz: &freqs,
                        mount_properties: &[],
                        powertrain_load: &load,
                        chassis_load: &chassis,
                        cases: 1,
                        modal: false,
                    };
                    let keep = Keep {
                        powertrain: true,
                        outputs: true,
                        mount_forces: true,
                    };
                    let out = design_responses(
                        &problem,
                        &designs,
                        &input,
                        Method::Exact,
                        keep,
                        &Cancel::default(),
                    )
                    .unwrap();
                    for (g, &s) in scales.iter().enumerate() {
                        let mut own = problem.clone();
                        if !geometry.is_empty() {
                            own.mounts = geometry[g * nm..(g + 1) * nm].to_vec();
                        }
                        let props = props_of(&base, s);
                        let single = sweep::frequency_response(
                            &own,
                            &SweepInput {
                                mount_properties: &props,
                                ..input
                            },
                            Method::Exact,
                        )
                        .unwrap();
                        let (k, m) = (problem.n_outputs(), problem.n_interface());
                        for (got, want, w) in [
                            (&out.powertrain, &single.powertrain, 6),
                            (&out.outputs, &single.outputs, k),
                            (&out.mount_forces, &single.mount_forces, m),
                        ] {
                            let got = &got[g * f * w..(g + 1) * f * w];
                            let scale = want.iter().map(|v| v.norm()).fold(0.0, f64::max);
                            for (a, b) in got.iter().zip(want) {
                                assert!((a - b).norm() <= 1e-11 * scale, "{a} vs {b}");
                            }
                        }
                    }
                }
            }
        }
    }

    /// A full β with an undamped mode, swept through its natural frequency exactly: there the
    /// chassis block is singular, the receptance is refused and the designs take the dense
    /// route; everywhere the results equal each design's own dense sweep.
    #[test]
    fn an_undamped_mode_at_resonance_takes_the_dense_route() {
        let (mut problem, base) = random_problem(11, 10, 3, true, 0.03);
        let ModalDamping::Full(beta) = &mut problem.damping else {
            unreachable!()
        };
        for i in 0..10 {
            beta[(4, i)] = 0.0;
            beta[(i, 4)] = 0.0;
        }
        let f4 = problem.omega_modes[4] / (2.0 * std::f64::consts::PI);
        // At, near (where the receptance would lose digits) and far from the resonance.
        let freqs = [
            0.5 * f4,
            f4,
            1.3 * f4,
            f4 * (1.0 + 1e-10),
            f4 * (1.0 - 1e-12),
        ];
        let inputs = SweepInput {
            frequencies_hz: &freqs,
            mount_properties: &[],
            powertrain_load: &[C64::new(3.0, 0.0); 6],
            chassis_load: &[C64::new(1.0, 0.0); 5],
            cases: 1,
            modal: false,
        };
        assert!(receptance_at(&problem, &Mat::zeros(10, 10), &inputs, 1).is_none());
        let ModalDamping::Full(b) = &problem.damping else {
            unreachable!()
        };
        assert!(receptance_at(&problem, b, &inputs, 1).is_none());
        assert!(receptance_at(&problem, b, &inputs, 0).is_some());
        let mut properties = props_of(&base, 0.8);
        properties.extend(props_of(&base, 1.4));
        let designs = Designs {
            properties: &properties,
            rows: 1,
            geometry: &[],
        };
        let keep = Keep {
            powertrain: true,
            outputs: true,
            mount_forces: true,
        };
        let out = design_responses(
            &problem,
            &designs,
            &inputs,
            Method::Exact,
            keep,
            &Cancel::default(),
        )
        .unwrap();
        for (g, s) in [0.8, 1.4].into_iter().enumerate() {
            let props = props_of(&base, s);
            let single = sweep::frequency_response(
                &problem,
                &SweepInput {
                    mount_properties: &props,
                    ..inputs
                },
                Method::Exact,
            )
            .unwrap();
            let w = problem.n_outputs();
            let got = &out.outputs[g * 5 * w..(g + 1) * 5 * w];
            for (a, b) in got.iter().zip(&single.outputs) {
                assert!((a - b).norm() <= 1e-11 * b.norm(), "{a} vs {b}");
            }
            let got = &out.mount_forces[g * 5 * 9..(g + 1) * 5 * 9];
            let scale = single
                .mount_forces
                .iter()
                .map(|v| v.norm())
                .fold(0.0, f64::max);
            for (a, b) in got.iter().zip(&single.mount_forces) {
                assert!((a - b).norm() <= 1e-11 * scale, "{a} vs {b}");
            }
        }
    }

    /// Arrays of the wrong length and several load cases are refused, not indexed.
    #[test]
    fn bad_lengths_are_refused() {
        let (problem, base) = random_problem(3, 4, 2, false, 0.02);
        let freqs = [1.0, 2.0, 3.0];
        let load = [C64::new(1.0, 0.0); 6];
        let input = SweepInput {
            frequencies_hz: &freqs,
            mount_properties: &[],
            powertrain_load: &load,
            chassis_load: &[],
            cases: 1,
            modal: false,
        };
        let keep = Keep {
            powertrain: true,
            outputs: false,
            mount_forces: false,
        };
        let short = Designs {
            properties: &base[..1],
            rows: 1,
            geometry: &[],
        };
        let two_rows = Designs {
            properties: &base,
            rows: 2,
            geometry: &[],
        };
        let bad_geometry = Designs {
            properties: &base,
            rows: 1,
            geometry: &problem.mounts[..1],
        };
        for designs in [short, two_rows, bad_geometry] {
            let err = design_responses(
                &problem,
                &designs,
                &input,
                Method::Exact,
                keep,
                &Cancel::default(),
            )
            .unwrap_err();
            assert!(matches!(err.error, Error::InvalidInput(_)), "{err:?}");
        }
    }
}
