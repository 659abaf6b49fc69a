//! Eq. 25 solved by one dense LU of the (6 + n) system per frequency: the general path for a
//! full modal damping matrix β.

use faer::Mat;
use nalgebra::Vector6;

use crate::coupling::{chassis_dynamic_stiffness, modal_load, powertrain_modal_coupling, MountBlocks};
use crate::error::{Error, Result};
use crate::linalg::dense_solve_in_place;
use crate::problem::{Problem, SweepInput};
use crate::solve::{check_finite, recover_outputs_and_forces, FrequencyOut};
use crate::C64;

pub fn solve_frequency(problem: &Problem, input: &SweepInput<'_>, j: usize, out: &mut FrequencyOut<'_>) -> Result<()> {
    let n = problem.n_modes();
    let omega = input.omega(j);
    let frequency_hz = input.frequencies_hz[j];
    let mut blocks = MountBlocks::new(problem.n_mounts());
    blocks.evaluate(problem, input.mount_properties_at(j, problem.n_mounts()), omega);
    let chassis = chassis_dynamic_stiffness(problem, &blocks, omega);
    let coupling = powertrain_modal_coupling(problem, &blocks);
    let pt = blocks.powertrain_dynamic_stiffness(problem, omega);
    let mut s = Mat::<C64>::zeros(6 + n, 6 + n);
    for c in 0..6 {
        for r in 0..6 {
            s[(r, c)] = pt[(r, c)];
        }
    }
    for k in 0..n {
        for r in 0..6 {
            s[(r, 6 + k)] = -coupling[(r, k)];
            s[(6 + k, r)] = -coupling[(r, k)];
        }
    }
    for c in 0..n {
        for r in 0..n {
            s[(6 + r, 6 + c)] = chassis[(r, c)];
        }
    }
    let mut rhs = Mat::<C64>::zeros(6 + n, 1);
    for (r, &f) in input.powertrain_load_at(j).iter().enumerate() {
        rhs[(r, 0)] = f;
    }
    let mut g = vec![C64::new(0.0, 0.0); n];
    modal_load(problem, input.chassis_load_at(j, problem.n_loads()), &mut g);
    for k in 0..n {
        rhs[(6 + k, 0)] = g[k];
    }
    dense_solve_in_place(s.as_ref(), &mut rhs)
        .map_err(|_| Error::Singular { what: "the coupled system (eq. 25)", frequency_hz })?;
    let x = rhs.col_as_slice(0);
    let q_p = Vector6::from_column_slice(&x[..6]);
    out.modal.copy_from_slice(&x[6..]);
    recover_outputs_and_forces(problem, &blocks, &q_p, out);
    check_finite(out, frequency_hz)
}
