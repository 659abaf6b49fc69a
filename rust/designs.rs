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
//! The grouping depends on the number of frequencies only (never on the thread count), so a
//! set of designs gives the same bits however it is split among processes, as long as the
//! split is the same.

use std::borrow::Cow;

use crate::C64;
use crate::error::{Error, Result, invalid};
use crate::mount::{MountGeometry, MountProperties};
use crate::problem::{Problem, SweepInput};
use crate::solve::{Cancel, Method, compliance};
use crate::sweep;

/// Design-frequency entries per grouped sweep: enough for every thread to have several chunks
/// of whole SIMD batches, few enough that the group's tiled inputs stay small.
const GROUP_ENTRIES: usize = 4096;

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
    let group = if designs.geometry.is_empty() {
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
        let solved = solve_group(&problem, designs, input, method, start, count, cancel);
        let response = match solved {
            Ok(r) => r,
            // Which design of the group failed: each alone (a rare path).
            Err(error) if count > 1 && error != Error::Cancelled => {
                let design = (start..start + count)
                    .find(|&g| solve_group(&problem, designs, input, method, g, 1, cancel).is_err())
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
                        let mut moved = mount.clone();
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
