//! Mounts: the one mount law of the package. The complex stiffness `k(1 + jη) + jωc` along the
//! local axes, its rotation to global axes, and the kinematic matrix `T_i = [I | −S_i]` of eq. 9
//! with the blocks it gives (`T_iᵀ k_i`, `T_iᵀ k_i T_i`).
//!
//! Each is written once, generic over the number type: [`Real`] (`crate::real`) for `f64` and
//! lane arrays `[f64; N]`, [`Complex`] here for [`C64`] and in `solve::lanes` for the lane
//! complex type, so the scalar and the batched kernels share this code.

use nalgebra::{Matrix3, SMatrix, Vector3};

use crate::C64;
pub use crate::real::Real;

/// The complex arithmetic the rotation and the `T_i` blocks are written in.
pub trait Complex: Copy {
    const ZERO: Self;
    /// `self += a·x` for a real x.
    fn add_scaled(&mut self, a: Self, x: f64);
}

impl Complex for C64 {
    const ZERO: Self = C64 { re: 0.0, im: 0.0 };
    #[inline(always)]
    fn add_scaled(&mut self, a: Self, x: f64) {
        self.re += a.re * x;
        self.im += a.im * x;
    }
}

/// The local complex stiffness along one axis, `k(1 + jη) + jωc`, as (Re, Im): k in N/m, c in
/// N s/m, η dimensionless, ω in rad/s.
#[inline(always)]
pub fn local_stiffness<R: Real>(stiffness: R, damping: R, loss_factor: R, omega: R) -> (R, R) {
    (
        stiffness,
        stiffness.mul(loss_factor).add(omega.mul(damping)),
    )
}

/// The derivative of [`local_stiffness`] along one axis for derivatives (`dk`, `dc`, `dη`) of
/// its inputs: `(dk, dk η + k dη + ω dc)` (the product rule on `k η`).
#[inline(always)]
pub fn local_stiffness_derivative(
    stiffness: f64,
    loss_factor: f64,
    d_stiffness: f64,
    d_damping: f64,
    d_loss_factor: f64,
    omega: f64,
) -> (f64, f64) {
    (
        d_stiffness,
        d_stiffness * loss_factor + stiffness * d_loss_factor + omega * d_damping,
    )
}

/// `out += local · a aᵀ` for the local axis `a` (a column of `axes`): the rotation to global axes
/// of one local term, `R diag(·) Rᵀ` summed over the three axes. With `LOWER_ONLY` only the lower
/// triangle (c ≤ r) is formed (the matrix is symmetric).
#[inline(always)]
pub fn add_rotated<C: Complex, const LOWER_ONLY: bool>(
    axes: &Matrix3<f64>,
    axis: usize,
    local: C,
    out: &mut [[C; 3]; 3],
) {
    let weights = rotation_weights_lower(axes, axis);
    let mut cell = 0;
    for r in 0..3 {
        for c in 0..=r {
            out[r][c].add_scaled(local, weights[cell]);
            if !LOWER_ONLY && c < r {
                out[c][r].add_scaled(local, weights[cell]);
            }
            cell += 1;
        }
    }
}

/// The weights `a_r a_c` of the lower triangle (c ≤ r, row by row) of `a aᵀ` for the local axis
/// `a` (a column of `axes`): the products of [`add_rotated`], also for kernels that keep the six
/// cells in registers.
#[inline(always)]
pub fn rotation_weights_lower(axes: &Matrix3<f64>, axis: usize) -> [f64; 6] {
    let a = axes.column(axis);
    [
        a[0] * a[0],
        a[1] * a[0],
        a[1] * a[1],
        a[2] * a[0],
        a[2] * a[1],
        a[2] * a[2],
    ]
}

/// `S_i` with `S_i θ = r_i × θ` for the offset r_i of a mount from the CG: `T_i = [I | −S_i]`.
#[inline(always)]
pub fn skew(offset: &Vector3<f64>) -> [[f64; 3]; 3] {
    let o = offset;
    [[0.0, -o.z, o.y], [o.z, 0.0, -o.x], [-o.y, o.x, 0.0]]
}

/// The blocks of one mount from its global stiffness k (eqs. 8, 10, 17): `T_iᵀ k = [k; S k]`
/// into `kpc` (6 × 3), and `T_iᵀ k T_i = [[k, −k S], [S k, −S k S]]` added to `kp` (6 × 6).
#[inline(always)]
pub fn add_mount_blocks<C: Complex>(
    offset: &Vector3<f64>,
    k: &[[C; 3]; 3],
    kpc: &mut [[C; 3]; 6],
    kp: &mut [[C; 6]; 6],
) {
    let s = skew(offset);
    let mut sk = [[C::ZERO; 3]; 3];
    let mut ks = [[C::ZERO; 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            for e in 0..3 {
                if s[r][e] != 0.0 {
                    sk[r][c].add_scaled(k[e][c], s[r][e]);
                }
                if s[e][c] != 0.0 {
                    ks[r][c].add_scaled(k[r][e], s[e][c]);
                }
            }
        }
    }
    for r in 0..3 {
        for c in 0..3 {
            kpc[r][c] = k[r][c];
            kpc[3 + r][c] = sk[r][c];
            kp[r][c].add_scaled(k[r][c], 1.0);
            kp[r][3 + c].add_scaled(ks[r][c], -1.0);
            kp[3 + r][c].add_scaled(sk[r][c], 1.0);
            for e in 0..3 {
                if s[e][c] != 0.0 {
                    kp[3 + r][3 + c].add_scaled(sk[r][e], -s[e][c]);
                }
            }
        }
    }
}

/// `x S_i` for a row x (3): the rotational part of `x T_i = [x | −x S_i]`, negated.
#[inline(always)]
pub fn row_times_skew<C: Complex>(offset: &Vector3<f64>, x: &[C; 3]) -> [C; 3] {
    let s = skew(offset);
    let mut out = [C::ZERO; 3];
    for c in 0..3 {
        for e in 0..3 {
            if s[e][c] != 0.0 {
                out[c].add_scaled(x[e], s[e][c]);
            }
        }
    }
    out
}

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
    /// Global complex stiffness `k_i = R diag(k(1 + jη) + jωc) Rᵀ` (eq. 2, with P = Rᵀ), N/m.
    pub fn complex_stiffness(&self, props: &MountProperties, omega: f64) -> Matrix3<C64> {
        let k = self.global_stiffness(props, omega);
        Matrix3::from_fn(|r, c| k[r][c])
    }

    /// [`MountGeometry::complex_stiffness`] as rows.
    #[inline(always)]
    pub fn global_stiffness(&self, props: &MountProperties, omega: f64) -> [[C64; 3]; 3] {
        let mut k = [[C64::new(0.0, 0.0); 3]; 3];
        for d in 0..3 {
            let (re, im) = local_stiffness(
                props.stiffness[d],
                props.damping[d],
                props.loss_factor,
                omega,
            );
            add_rotated::<C64, false>(&self.axes, d, C64::new(re, im), &mut k);
        }
        k
    }

    /// The derivative of [`MountGeometry::global_stiffness`] with respect to one design
    /// variable: `R diag(d local) Rᵀ` for the derivatives `d` of the local properties, plus
    /// `W k − k W` when the local axes turn as `dR = W R` (`W` the skew matrix of `spin`, rad per
    /// unit of the variable, global axes).
    pub fn global_stiffness_derivative(
        &self,
        props: &MountProperties,
        d_props: &MountProperties,
        spin: &Vector3<f64>,
        omega: f64,
    ) -> [[C64; 3]; 3] {
        let mut dk = [[C64::new(0.0, 0.0); 3]; 3];
        for d in 0..3 {
            let (re, im) = local_stiffness_derivative(
                props.stiffness[d],
                props.loss_factor,
                d_props.stiffness[d],
                d_props.damping[d],
                d_props.loss_factor,
                omega,
            );
            if re != 0.0 || im != 0.0 {
                add_rotated::<C64, false>(&self.axes, d, C64::new(re, im), &mut dk);
            }
        }
        if spin.iter().any(|&v| v != 0.0) {
            let k = self.global_stiffness(props, omega);
            let w = skew(spin);
            for r in 0..3 {
                for c in 0..3 {
                    for e in 0..3 {
                        dk[r][c] += k[e][c] * w[r][e] - k[r][e] * w[e][c];
                    }
                }
            }
        }
        dk
    }

    /// `μᵀ dk δ` for the turn `dR = W(spin) R` of the axes, contracted without forming dk:
    /// with `dk = W k − k W` (see [`MountGeometry::global_stiffness_derivative`]),
    /// `μᵀ W (k δ) − (k μ)ᵀ W δ = spin · (f × μ − δ × k μ)` for `f = k δ` (k symmetric;
    /// unconjugated products). Returns the vector `f × μ − δ × k μ` that the spin multiplies.
    pub fn turn_density(
        f: &[C64; 3],
        k_mu: &[C64; 3],
        mu: &[C64; 3],
        delta: &[C64; 3],
    ) -> [C64; 3] {
        let cross = |a: &[C64; 3], b: &[C64; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let (f_mu, d_km) = (cross(f, mu), cross(delta, k_mu));
        [f_mu[0] - d_km[0], f_mu[1] - d_km[1], f_mu[2] - d_km[2]]
    }

    /// `T_i` (3×6, eq. 9): translation of the mount point from the CG motion (u, v, w, θx, θy, θz).
    pub fn kinematics(&self) -> SMatrix<f64, 3, 6> {
        let s = skew(&self.offset);
        SMatrix::<f64, 3, 6>::from_fn(|r, c| {
            if c < 3 {
                f64::from(u8::from(r == c))
            } else {
                -s[r][c - 3]
            }
        })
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
        let geo = MountGeometry {
            offset: Vector3::zeros(),
            axes,
        };
        let props = MountProperties {
            stiffness: [1.0, 2.0, 3.0],
            damping: [0.5, 0.0, 0.0],
            loss_factor: 0.1,
        };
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
        let geo = MountGeometry {
            offset: Vector3::new(1.0, 2.0, 3.0),
            axes: Matrix3::identity(),
        };
        let t = geo.kinematics();
        // Rotation θ about x moves point r by θ × r = (0, -z θ, y θ).
        let q = nalgebra::Vector6::new(0.0, 0.0, 0.0, 1e-3, 0.0, 0.0);
        let d = t * q;
        assert!((d - Vector3::new(0.0, -3e-3, 2e-3)).norm() < 1e-15);
    }
}
