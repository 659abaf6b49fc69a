//! The powertrain as a rigid body: mass matrix M^p (eq. 6).

use nalgebra::{Matrix3, Matrix6};

/// `M^p = diag(m I3, I_G)`, `I_G` the inertia tensor at the CG in global axes, used as given.
pub fn mass_matrix(mass: f64, inertia: &Matrix3<f64>) -> Matrix6<f64> {
    let mut m = Matrix6::zeros();
    for d in 0..3 {
        m[(d, d)] = mass;
    }
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(inertia);
    m
}
