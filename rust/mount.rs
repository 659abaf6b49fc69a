//! Mounts: complex stiffness k(1 + jη) + jωc along local axes, rotation to global axes, and
//! the kinematic matrix T_i (eq. 9).

use nalgebra::{Matrix3, SMatrix, Vector3};

use crate::C64;

/// Frequency-independent geometry of one mount.
#[derive(Debug, Clone, Copy)]
pub struct MountGeometry {
    /// Mount point minus the powertrain centre of gravity, global axes (m).
    pub offset: Vector3<f64>,
    /// Columns are the local u, v, w axes in global coordinates (orthonormal).
    pub axes: Matrix3<f64>,
}

/// Local properties of one mount at one frequency.
#[derive(Debug, Clone, Copy, Default)]
pub struct MountProperties {
    /// Stiffness along u, v, w (N/m).
    pub stiffness: [f64; 3],
    /// Viscous damping along u, v, w (N s/m).
    pub damping: [f64; 3],
    /// Hysteretic loss factor η (dimensionless).
    pub loss_factor: f64,
}

impl MountGeometry {
    /// Global complex stiffness `k_i = R diag(k(1 + jη) + jωc) Rᵀ` (eq. 2, with P = Rᵀ).
    pub fn complex_stiffness(&self, props: &MountProperties, omega: f64) -> Matrix3<C64> {
        let mut k = Matrix3::<C64>::zeros();
        for d in 0..3 {
            let local = C64::new(props.stiffness[d], props.stiffness[d] * props.loss_factor + omega * props.damping[d]);
            let axis = self.axes.column(d);
            for r in 0..3 {
                for c in 0..3 {
                    k[(r, c)] += local * (axis[r] * axis[c]);
                }
            }
        }
        k
    }

    /// `T_i` (3×6, eq. 9): translation of the mount point from the CG motion (u, v, w, θx, θy, θz).
    pub fn kinematics(&self) -> SMatrix<f64, 3, 6> {
        let (x, y, z) = (self.offset.x, self.offset.y, self.offset.z);
        SMatrix::<f64, 3, 6>::from_row_slice(&[
            1.0, 0.0, 0.0, 0.0, z, -y, //
            0.0, 1.0, 0.0, -z, 0.0, x, //
            0.0, 0.0, 1.0, y, -x, 0.0,
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotated_stiffness_is_r_k_rt() {
        let c = 0.6_f64;
        let s = 0.8_f64;
        // Rotation about z by atan2(0.8, 0.6).
        let axes = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        let geo = MountGeometry { offset: Vector3::zeros(), axes };
        let props = MountProperties { stiffness: [1.0, 2.0, 3.0], damping: [0.5, 0.0, 0.0], loss_factor: 0.1 };
        let omega = 2.0;
        let k = geo.complex_stiffness(&props, omega);
        let local = Matrix3::from_diagonal(&Vector3::new(
            C64::new(1.0, 0.1 + 1.0),
            C64::new(2.0, 0.2),
            C64::new(3.0, 0.3),
        ));
        let r = axes.map(|v| C64::new(v, 0.0));
        let expected = r * local * r.transpose();
        assert!((k - expected).norm() < 1e-14);
    }

    #[test]
    fn kinematics_gives_rigid_body_point_motion() {
        let geo = MountGeometry { offset: Vector3::new(1.0, 2.0, 3.0), axes: Matrix3::identity() };
        let t = geo.kinematics();
        // Rotation θ about x moves point r by θ × r = (0, -z θ, y θ).
        let q = nalgebra::Vector6::new(0.0, 0.0, 0.0, 1e-3, 0.0, 0.0);
        let d = t * q;
        assert!((d - Vector3::new(0.0, -3e-3, 2e-3)).norm() < 1e-15);
    }
}
