//! Exact derivatives of ρ(D), the spectral radius of the coupling matrix, with respect to the
//! mount design variables of [`DesignDerivatives`].
//!
//! ρ(D)² is the largest modulus of the eigenvalues of the 6 × 6 product (see
//! [`crate::solve::radius`])
//!
//! ```text
//! X = AB = Z^p K̂^pc H̃ K̂^cp,   Z^p = (K^p − ω² M^p)⁻¹,   H̃ = Φ_a Z^c Φ_aᵀ,
//! ```
//! `H̃ = (I + H W)⁻¹ H` with `W = K̂^cc = blockdiag k_i` and `H = Φ_a Δ⁻¹ Φ_aᵀ` when β is
//! diagonal. A variable p changes the mounts' stiffness k_i (rates, damping, loss factor, a turn
//! of their axes: `dk_i` of [`crate::mount::MountGeometry::global_stiffness_derivative`], the
//! one mount law) and their offsets from the CG (`dT_i = [0 | −S(dr_i)]`, so `dT_i x = θ_x × dr_i`
//! for the rotation θ_x of a CG motion x), hence `K^p = Σ T_iᵀ k_i T_i`, the blocks `T_iᵀ k_i`
//! of K̂^pc (those of K̂^cp are their transposes) and W. With `dZ^p = −Z^p dK^p Z^p` and
//! `dH̃ = −H̃ dW H̃`,
//!
//! ```text
//! dX = −Z^p dK^p X + Z^p (dK̂^pc H̃ K̂^cp − K̂^pc H̃ dW H̃ K̂^cp + K̂^pc H̃ dK̂^cp).
//! ```
//! For the eigenvalue λ of X of largest modulus, if simple, with right and left eigenvectors v
//! and w (`X v = λ v`, `Xᵀ w = λ w`, unconjugated), `dλ = wᵀ dX v / wᵀ v`; ρ = sqrt|λ|
//! ([`crate::coupling::spectral_radius_of_product`]) gives `dρ = Re(conj(λ) dλ) / (2 |λ| ρ)`.
//! With `a = Z^pᵀ w`, `r = H̃ K̂^cp v`, `ℓ = H̃ᵀ K̂^cp a` (so that `ℓᵀ = aᵀ K̂^pc H̃`) and
//! `X v = λ v`,
//!
//! ```text
//! wᵀ dX v = −λ aᵀ dK^p v + aᵀ dK̂^pc r − ℓᵀ dW r + ℓᵀ dK̂^cp v
//!         = Σ_i  (T_i a)ᵀ dk_i r_i + (T_i v)ᵀ dk_i ℓ_i − ℓ_iᵀ dk_i r_i − λ (T_i a)ᵀ dk_i T_i v
//!              + (dT_i a)ᵀ k_i (r_i − λ T_i v) + (dT_i v)ᵀ k_i (ℓ_i − λ T_i a)
//! ```
//! (k_i and dk_i are symmetric): per mount, a 3 × 3 density that each variable's dk_i contracts
//! and the 3-vector `k_i (r_i − λ T_i v) × θ_a + k_i (ℓ_i − λ T_i a) × θ_v` that its move dr_i
//! dots, formed once per frequency whatever the number of variables.
//!
//! The one product `Y = H̃ K̂^cp` (3Nm × 6) that ρ itself needs gives `r = Y v`, and `ℓ = Y a`
//! when β is diagonal: H̃ is then symmetric (Δ and every k_i are), as a whole, although the
//! elimination system that gives it is not. The routes, as for ρ itself:
//!
//! - β diagonal: the interface system of [`scalar::spectral_radius_at`] gives Z^p and Y
//!   ([`scalar::coupling_product_at`]), the modes near resonance kept as unknowns (exact at an
//!   undamped resonance too);
//! - β full: `Z^c Φ_aᵀ K̂^cp` by a dense factorisation of the chassis block, as
//!   [`crate::coupling::coupling_matrices`] but with 6 right-hand sides instead of n, and ℓ from
//!   the transposed solves with the same factors (no symmetry of β assumed).
//!
//! Where the largest modulus is shared (a second eigenvalue within [`REPEATED_EIGENVALUE`] of it,
//! relatively, or ρ = 0) ρ is not differentiable: its derivatives at that frequency are NaN
//! (ρ itself is returned), and the caller reports those frequencies. A dominant eigenvalue so
//! ill-conditioned that its derivative overflows is reported the same way.

use faer::Mat;
use faer::linalg::solvers::Solve;
use nalgebra::{Matrix6, Vector3, Vector6};
use rayon::prelude::*;

use crate::C64;
use crate::coupling::{
    MountBlocks, chassis_dynamic_stiffness, powertrain_impedance, powertrain_modal_coupling,
    spectral_radius_of_product,
};
use crate::error::{Error, Result};
use crate::linalg::{checked_lu, small_eigenvalues};
use crate::problem::{ModalDamping, Problem, SweepInput};
use crate::sensitivity::DesignDerivatives;
use crate::simd::dispatch;
use crate::solve::{Cancel, scalar};
use crate::tolerances::{EIGENVECTOR_RESIDUAL, REPEATED_EIGENVALUE};

const ZERO: C64 = C64 { re: 0.0, im: 0.0 };
/// Frequencies per parallel job.
const CHUNK: usize = 32;

/// The dense route (β full): the chassis block factored at each frequency.
struct Dense {
    blocks: MountBlocks,
    /// `Φ_aᵀ K̂^cp` (n × 6), then `Z^c` and `Z^cᵀ` times it.
    right: Mat<C64>,
    left: Mat<C64>,
}

impl Dense {
    /// Z^p, and `H̃ K̂^cp` into `y` and `H̃ᵀ K̂^cp` into `y_left` (3Nm × 6, row-major), at
    /// frequency j.
    fn coupling_at(
        &mut self,
        problem: &Problem,
        input: &SweepInput<'_>,
        j: usize,
        y: &mut [C64],
        y_left: &mut [C64],
    ) -> Result<Matrix6<C64>> {
        let (n, m) = (problem.n_modes(), problem.n_interface());
        let omega = input.omega(j);
        let frequency_hz = input.frequencies_hz[j];
        self.blocks.evaluate(
            problem,
            input.mount_properties_at(j, problem.n_mounts()),
            omega,
        );
        let zp = powertrain_impedance(&self.blocks, problem, omega, frequency_hz)?;
        if n == 0 {
            // No chassis modes: the mounts are grounded, H̃ = 0.
            y.fill(ZERO);
            y_left.fill(ZERO);
            return Ok(zp);
        }
        let chassis = chassis_dynamic_stiffness(problem, &self.blocks, omega);
        let lu = checked_lu(chassis.as_ref()).map_err(|_| Error::Singular {
            what: "the grounded chassis impedance Z^c",
            frequency_hz,
        })?;
        // Φ_aᵀ K̂^cp = (K̂^pc Φ_a)ᵀ, every k_i being symmetric.
        let kpc_phi = powertrain_modal_coupling(problem, &self.blocks);
        for k in 0..n {
            for c in 0..6 {
                self.right[(k, c)] = kpc_phi[(c, k)];
                self.left[(k, c)] = kpc_phi[(c, k)];
            }
        }
        lu.solve_in_place(self.right.as_mut());
        lu.solve_transpose_in_place(self.left.as_mut());
        let phi = &problem.phi_attach_rows;
        for a in 0..m {
            let row = &phi[a * n..(a + 1) * n];
            for c in 0..6 {
                let (mut s, mut t) = (ZERO, ZERO);
                for (k, &p) in row.iter().enumerate() {
                    s += self.right[(k, c)] * p;
                    t += self.left[(k, c)] * p;
                }
                y[a * 6 + c] = s;
                y_left[a * 6 + c] = t;
            }
        }
        Ok(zp)
    }
}

enum Route<'a> {
    /// β diagonal: the interface elimination.
    Elimination(&'a [f64], Box<scalar::Workspace>),
    Dense(Box<Dense>),
}

impl Route<'_> {
    /// The mount blocks of the frequency last evaluated.
    fn blocks(&self) -> &MountBlocks {
        match self {
            Route::Elimination(_, s) => s.blocks(),
            Route::Dense(d) => &d.blocks,
        }
    }
}

/// The per-job state: the route's buffers, the products Y and the per-mount densities.
struct Workspace<'a> {
    route: Route<'a>,
    /// `H̃ K̂^cp` and, on the dense route, `H̃ᵀ K̂^cp` (3Nm × 6, row-major).
    y: Vec<C64>,
    y_left: Vec<C64>,
    /// `r = H̃ K̂^cp v` and `ℓ = H̃ᵀ K̂^cp a` (3Nm).
    r: Vec<C64>,
    l: Vec<C64>,
    /// Per mount: the coefficients of dk_i (3 × 3) and the vector a move dr_i dots.
    stiffness_density: Vec<[[C64; 3]; 3]>,
    move_density: Vec<[C64; 3]>,
}

impl<'a> Workspace<'a> {
    fn new(problem: &'a Problem) -> Self {
        let (n, m, nm) = (problem.n_modes(), problem.n_interface(), problem.n_mounts());
        let route = match &problem.damping {
            ModalDamping::Diagonal(beta) => {
                Route::Elimination(beta, Box::new(scalar::Workspace::new(problem)))
            }
            ModalDamping::Full(_) => Route::Dense(Box::new(Dense {
                blocks: MountBlocks::new(nm),
                right: Mat::zeros(n, 6),
                left: Mat::zeros(n, 6),
            })),
        };
        Self {
            route,
            y: vec![ZERO; 6 * m],
            y_left: vec![ZERO; 6 * m],
            r: vec![ZERO; m],
            l: vec![ZERO; m],
            stiffness_density: vec![[[ZERO; 3]; 3]; nm],
            move_density: vec![[ZERO; 3]; nm],
        }
    }

    /// Z^p at frequency j, with `H̃ K̂^cp` (and on the dense route `H̃ᵀ K̂^cp`) in `self.y`
    /// (`self.y_left`) and the mount blocks in the route's workspace.
    fn coupling_at(
        &mut self,
        problem: &Problem,
        input: &SweepInput<'_>,
        j: usize,
    ) -> Result<Matrix6<C64>> {
        match &mut self.route {
            Route::Elimination(beta, s) => {
                let zp = scalar::coupling_product_at(problem, beta, input, j, s)?;
                self.y
                    .copy_from_slice(s.interface_product(problem.n_interface()));
                Ok(zp)
            }
            Route::Dense(d) => d.coupling_at(problem, input, j, &mut self.y, &mut self.y_left),
        }
    }
}

/// `T_i x = u + θ × r` for a CG motion x = (u, θ) and the offset r.
#[inline(always)]
fn point_motion(offset: &Vector3<f64>, x: &Vector6<C64>) -> [C64; 3] {
    let r = offset;
    [
        x[0] + x[4] * r.z - x[5] * r.y,
        x[1] + x[5] * r.x - x[3] * r.z,
        x[2] + x[3] * r.y - x[4] * r.x,
    ]
}

#[inline(always)]
fn cross(a: [C64; 3], b: [C64; 3]) -> [C64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// A null vector (unit norm) of the nearly singular `b` (X − λI at a computed eigenvalue λ of
/// X, entries O(1)) by inverse iteration as LAPACK's `zlaein` does it: an LU with partial
/// pivoting whose negligible pivots are replaced by a tiny one, a first solve with U alone from
/// the vector of ones (a start that the row operations cannot make orthogonal to the answer),
/// then two full solves, normalised after each.
fn null_vector(b: &Matrix6<C64>) -> Vector6<C64> {
    let mut a: [[C64; 6]; 6] = std::array::from_fn(|r| std::array::from_fn(|c| b[(r, c)]));
    let size = b.iter().fold(0.0_f64, |m, z| m.max(z.norm()));
    let tiny = f64::EPSILON * if size > 0.0 { size } else { 1.0 };
    let mut pivots = [0usize; 6];
    for k in 0..6 {
        let mut p = k;
        for i in k + 1..6 {
            if a[i][k].norm() > a[p][k].norm() {
                p = i;
            }
        }
        a.swap(k, p);
        pivots[k] = p;
        if a[k][k].norm() < tiny {
            a[k][k] = C64::new(tiny, 0.0);
        }
        let inv = a[k][k].inv();
        for i in k + 1..6 {
            let f = a[i][k] * inv;
            a[i][k] = f;
            for c in k + 1..6 {
                let u = a[k][c];
                a[i][c] -= f * u;
            }
        }
    }
    let upper = |x: &mut [C64; 6]| {
        for i in (0..6).rev() {
            let mut s = x[i];
            for c in i + 1..6 {
                s -= a[i][c] * x[c];
            }
            x[i] = s / a[i][i];
        }
    };
    let lower = |x: &mut [C64; 6]| {
        for k in 0..6 {
            x.swap(k, pivots[k]);
        }
        for i in 0..6 {
            for c in 0..i {
                let v = x[c];
                x[i] -= a[i][c] * v;
            }
        }
    };
    let normalise = |x: &mut [C64; 6]| {
        let norm = x.iter().map(|z| z.norm_sqr()).sum::<f64>().sqrt();
        x.iter_mut().for_each(|z| *z /= norm);
    };
    let mut x = [C64::new(1.0, 0.0); 6];
    upper(&mut x);
    normalise(&mut x);
    for _ in 0..2 {
        lower(&mut x);
        upper(&mut x);
        normalise(&mut x);
    }
    Vector6::from_column_slice(&x)
}

/// An eigenvalue λ of X with its right and left eigenvectors (`X v = λ v`, `Xᵀ w = λ w`, unit
/// norm, unconjugated).
struct Eigenpair {
    value: C64,
    right: Vector6<C64>,
    left: Vector6<C64>,
}

/// The eigenvalue of `x` of largest modulus and its eigenvectors, or None where that modulus is
/// shared (see [`REPEATED_EIGENVALUE`]) or zero: ρ is not differentiable there.
fn dominant_eigenpair(x: &Matrix6<C64>, frequency_hz: f64) -> Result<Option<Eigenpair>> {
    let scale = x.iter().fold(0.0_f64, |m, z| m.max(z.norm()));
    if !(scale > 0.0) {
        return Ok(None);
    }
    // Scaled to a unit largest entry, as for ρ itself.
    let xs = x.map(|z| z / scale);
    let rows: [[C64; 6]; 6] = std::array::from_fn(|r| std::array::from_fn(|c| xs[(r, c)]));
    let mut eig = small_eigenvalues(rows).ok_or(Error::NonFinite {
        what: "the eigenvalues of AB",
        frequency_hz,
    })?;
    eig.sort_by(|p, q| q.norm().total_cmp(&p.norm()));
    let lambda = eig[0];
    if eig[1].norm() >= (1.0 - REPEATED_EIGENVALUE) * lambda.norm() {
        return Ok(None);
    }
    let shift = Matrix6::<C64>::identity() * lambda;
    let v = null_vector(&(xs - shift));
    let xt = xs.transpose();
    let w = null_vector(&(xt - shift));
    let residual = |m: &Matrix6<C64>, e: &Vector6<C64>| {
        (m * e - e * lambda)
            .iter()
            .fold(0.0_f64, |acc, z| acc.max(z.norm()))
    };
    if !(residual(&xs, &v) <= EIGENVECTOR_RESIDUAL && residual(&xt, &w) <= EIGENVECTOR_RESIDUAL) {
        return Err(Error::NonFinite {
            what: "the dominant eigenvectors of AB",
            frequency_hz,
        });
    }
    Ok(Some(Eigenpair {
        value: lambda * scale,
        right: v,
        left: w,
    }))
}

/// ρ at frequency j, and dρ/dp of every variable into `drho` (NaN where ρ is not
/// differentiable).
#[inline(always)]
fn frequency(
    problem: &Problem,
    input: &SweepInput<'_>,
    design: &DesignDerivatives<'_>,
    j: usize,
    ws: &mut Workspace<'_>,
    drho: &mut [f64],
) -> Result<f64> {
    let frequency_hz = input.frequencies_hz[j];
    let (m, nm) = (problem.n_interface(), problem.n_mounts());
    let zp = ws.coupling_at(problem, input, j)?;
    // X = Z^p K̂^pc Y.
    let mut kpc_y = Matrix6::<C64>::zeros();
    for (i, kpc) in ws.route.blocks().kpc.iter().enumerate() {
        for d in 0..3 {
            let row = &ws.y[(3 * i + d) * 6..(3 * i + d + 1) * 6];
            for r in 0..6 {
                let k = kpc[(r, d)];
                for c in 0..6 {
                    kpc_y[(r, c)] += k * row[c];
                }
            }
        }
    }
    let x = zp * kpc_y;
    let rho = spectral_radius_of_product(&x, frequency_hz)?;
    if !rho.is_finite() {
        return Err(Error::NonFinite {
            what: "the spectral radius",
            frequency_hz,
        });
    }
    if drho.is_empty() {
        return Ok(rho);
    }
    let Some(Eigenpair {
        value: lambda,
        right: v,
        left: w,
    }) = dominant_eigenpair(&x, frequency_hz)?
    else {
        drho.fill(f64::NAN);
        return Ok(rho);
    };
    // a = Z^pᵀ w, r = Y v, ℓ = H̃ᵀ K̂^cp a.
    let a = zp.transpose() * w;
    // The product that gives ℓ: Y itself when H̃ is symmetric (β diagonal).
    let y_left: &[C64] = match &ws.route {
        Route::Elimination(..) => &ws.y,
        Route::Dense(_) => &ws.y_left,
    };
    for row in 0..m {
        let (y, yl) = (
            &ws.y[row * 6..(row + 1) * 6],
            &y_left[row * 6..(row + 1) * 6],
        );
        let (mut r, mut l) = (ZERO, ZERO);
        for c in 0..6 {
            r += y[c] * v[c];
            l += yl[c] * a[c];
        }
        ws.r[row] = r;
        ws.l[row] = l;
    }
    let (theta_a, theta_v) = ([a[3], a[4], a[5]], [v[3], v[4], v[5]]);
    let blocks = ws.route.blocks();
    for (i, geo) in problem.mounts.iter().enumerate() {
        let ta = point_motion(&geo.offset, &a);
        let tv = point_motion(&geo.offset, &v);
        let r = [ws.r[3 * i], ws.r[3 * i + 1], ws.r[3 * i + 2]];
        let l = [ws.l[3 * i], ws.l[3 * i + 1], ws.l[3 * i + 2]];
        let g = &mut ws.stiffness_density[i];
        for p in 0..3 {
            for q in 0..3 {
                g[p][q] = ta[p] * r[q] + tv[p] * l[q] - l[p] * r[q] - lambda * ta[p] * tv[q];
            }
        }
        let k = &blocks.k[i];
        let kv = |x: [C64; 3]| {
            let out = k * Vector3::new(x[0], x[1], x[2]);
            [out[0], out[1], out[2]]
        };
        let ga = kv(std::array::from_fn(|d| r[d] - lambda * tv[d]));
        let gv = kv(std::array::from_fn(|d| l[d] - lambda * ta[d]));
        let (p, q) = (cross(ga, theta_a), cross(gv, theta_v));
        ws.move_density[i] = std::array::from_fn(|d| p[d] + q[d]);
    }
    // dρ = Re(conj(λ) dλ) / (2 |λ| ρ), ρ = sqrt|λ|, dλ = (Σ_i …) / wᵀ v.
    let modulus = lambda.norm();
    let factor = lambda.conj() / (w.dot(&v) * (2.0 * modulus * modulus.sqrt()));
    let omega = input.omega(j);
    let props = input.mount_properties_at(j, nm);
    for (p, out) in drho.iter_mut().enumerate() {
        let d_props = design.properties_at(j, p, nm);
        let mut s = ZERO;
        for (i, geo) in problem.mounts.iter().enumerate() {
            let dp = &d_props[i];
            let spin = &design.spins[p * nm + i];
            let dr = &design.offsets[p * nm + i];
            if spin.iter().any(|&v| v != 0.0)
                || dp.stiffness.iter().chain(&dp.damping).any(|&v| v != 0.0)
                || dp.loss_factor != 0.0
            {
                let dk = geo.global_stiffness_derivative(&props[i], dp, spin, omega);
                let g = &ws.stiffness_density[i];
                for r in 0..3 {
                    for c in 0..3 {
                        s += dk[r][c] * g[r][c];
                    }
                }
            }
            let mv = &ws.move_density[i];
            for d in 0..3 {
                if dr[d] != 0.0 {
                    s += mv[d] * dr[d];
                }
            }
        }
        *out = (factor * s).re;
    }
    if drho.iter().any(|d| !d.is_finite()) {
        // An eigenvalue so ill-conditioned that its derivative overflows: not differentiable.
        drho.fill(f64::NAN);
    }
    Ok(rho)
}

dispatch!(
    /// ρ and its derivatives at frequencies `start..start + rho.len()` into the chunk's slices.
    fn radius_chunk(problem: &Problem, input: &SweepInput<'_>, design: &DesignDerivatives<'_>, start: usize, rho: &mut [f64], drho: &mut [f64], cancel: &Cancel) -> Result<()> => radius_chunk_body
);

#[inline(always)]
fn radius_chunk_body(
    problem: &Problem,
    input: &SweepInput<'_>,
    design: &DesignDerivatives<'_>,
    start: usize,
    rho: &mut [f64],
    drho: &mut [f64],
    cancel: &Cancel,
) -> Result<()> {
    if cancel.is_set() {
        return Err(Error::Cancelled);
    }
    let pv = design.variables;
    let mut ws = Workspace::new(problem);
    for (i, out) in rho.iter_mut().enumerate() {
        *out = frequency(
            problem,
            input,
            design,
            start + i,
            &mut ws,
            &mut drho[i * pv..(i + 1) * pv],
        )?;
    }
    Ok(())
}

/// ρ(D) (F) and its exact derivatives with respect to every design variable (F × P, row-major,
/// the variable last) at every frequency of `input` (its loads are not used), for a diagonal or
/// a full β. A frequency where ρ is not differentiable (the largest eigenvalue modulus of AB
/// shared within [`REPEATED_EIGENVALUE`], or ρ = 0) has NaN derivatives; the caller reports it.
pub fn spectral_radius_derivatives(
    problem: &Problem,
    input: &SweepInput<'_>,
    design: &DesignDerivatives<'_>,
    cancel: &Cancel,
) -> Result<(Vec<f64>, Vec<f64>)> {
    design.check_against(problem, input)?;
    let (f, pv) = (input.len(), design.variables);
    let mut rho = vec![0.0; f];
    let mut drho = vec![0.0; f * pv];
    // Each job's slices of the two outputs, in frequency order.
    let mut jobs = Vec::new();
    let (mut r, mut d) = (&mut rho[..], &mut drho[..]);
    for start in (0..f).step_by(CHUNK) {
        let len = CHUNK.min(f - start);
        let (a, rest_r) = r.split_at_mut(len);
        let (b, rest_d) = d.split_at_mut(len * pv);
        jobs.push((start, a, b));
        (r, d) = (rest_r, rest_d);
    }
    let outcomes: Vec<Result<()>> = jobs
        .into_par_iter()
        .map(|(start, rho, drho)| radius_chunk(problem, input, design, start, rho, drho, cancel))
        .collect();
    // The error of the lowest frequency that failed, whatever the thread order.
    outcomes.into_iter().collect::<Result<Vec<()>>>()?;
    Ok((rho, drho))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mount::{MountGeometry, MountProperties};
    use crate::solve::test_support::random_problem;
    use nalgebra::{Matrix3, Rotation3};

    /// A direction in design space: the derivatives of every mount's properties, offset and
    /// axis turn per unit of the variable.
    #[derive(Clone)]
    struct Direction {
        properties: Vec<MountProperties>,
        offsets: Vec<Vector3<f64>>,
        spins: Vec<Vector3<f64>>,
    }

    impl Direction {
        fn zero(nm: usize) -> Self {
            Self {
                properties: vec![MountProperties::default(); nm],
                offsets: vec![Vector3::zeros(); nm],
                spins: vec![Vector3::zeros(); nm],
            }
        }
    }

    /// One variable per kind (a rate along one local axis, all three rates, damping, a loss
    /// factor, a move, a turn) and a linked one that drives several mounts and kinds at once.
    fn directions(props: &[MountProperties]) -> Vec<Direction> {
        let nm = props.len();
        let mut out = Vec::new();
        let mut d = Direction::zero(nm);
        d.properties[0].stiffness[0] = props[0].stiffness[0];
        out.push(d);
        let mut d = Direction::zero(nm);
        d.properties[1 % nm].stiffness = props[1 % nm].stiffness;
        out.push(d);
        let mut d = Direction::zero(nm);
        d.properties[nm - 1].damping[2] = props[nm - 1].damping[2];
        out.push(d);
        let mut d = Direction::zero(nm);
        d.properties[0].loss_factor = props[0].loss_factor;
        out.push(d);
        for axis in 0..3 {
            let mut d = Direction::zero(nm);
            d.offsets[(axis + 1) % nm][axis] = 1.0;
            out.push(d);
            let mut d = Direction::zero(nm);
            d.spins[axis % nm][axis] = 1.0;
            out.push(d);
        }
        let mut d = Direction::zero(nm);
        for i in 0..nm {
            d.properties[i].stiffness[2] = 0.5 * props[i].stiffness[2];
            d.properties[i].loss_factor = props[i].loss_factor;
            d.offsets[i] = Vector3::new(0.3, -0.2, 0.5);
            d.spins[i] = Vector3::new(-0.4, 0.1, 0.7);
        }
        out.push(d);
        out
    }

    /// The problem with its mounts moved and turned by `t` along `direction`.
    fn moved_problem(problem: &Problem, direction: &Direction, t: f64) -> Problem {
        let mut p = problem.clone();
        for (i, geo) in p.mounts.iter_mut().enumerate() {
            *geo = MountGeometry {
                offset: geo.offset + direction.offsets[i] * t,
                axes: Rotation3::new(direction.spins[i] * t).matrix() * geo.axes,
            };
        }
        p
    }

    /// The properties (F × Nm or Nm) moved by `t` along variable p of `design`.
    fn moved_properties(
        props: &[MountProperties],
        design: &DesignDerivatives<'_>,
        p: usize,
        nm: usize,
        t: f64,
    ) -> Vec<MountProperties> {
        props
            .iter()
            .enumerate()
            .map(|(k, q)| {
                let d = &design.properties_at(k / nm, p, nm)[k % nm];
                MountProperties {
                    stiffness: std::array::from_fn(|a| q.stiffness[a] + t * d.stiffness[a]),
                    damping: std::array::from_fn(|a| q.damping[a] + t * d.damping[a]),
                    loss_factor: q.loss_factor + t * d.loss_factor,
                }
            })
            .collect()
    }

    fn input<'a>(
        freqs: &'a [f64],
        props: &'a [MountProperties],
        load: &'a [C64],
    ) -> SweepInput<'a> {
        SweepInput {
            frequencies_hz: freqs,
            mount_properties: props,
            powertrain_load: load,
            chassis_load: &[],
            cases: 1,
            modal: false,
        }
    }

    /// The exact dρ/dp of every variable kind equals central differences of the ρ sweep
    /// (`sweep::spectral_radius`, its own routes) within 1e-6, for a diagonal β (damped, and
    /// undamped with frequencies at natural frequencies: modes kept as unknowns), a full β, and
    /// properties that vary with frequency (with per-frequency derivatives, as tables give);
    /// ρ itself equals the sweep's.
    #[test]
    fn radius_derivatives_match_central_differences_of_the_sweep() {
        let load = [ZERO; 6];
        for (seed, n, nm, full, zeta, per_frequency) in [
            (3, 14, 3, false, 0.02, false),
            (7, 12, 3, false, 0.0, false),
            (11, 10, 2, true, 0.0, false),
            (13, 16, 4, false, 0.01, true),
            (17, 9, 3, true, 0.0, true),
        ] {
            let (loaded, props1) = random_problem(seed, n, nm, full, zeta);
            // ρ needs no loads.
            let problem = loaded
                .with_rows(loaded.phi_output.clone(), faer::Mat::zeros(0, n))
                .unwrap();
            let mut freqs: Vec<f64> = (0..23).map(|i| 0.7 + 2.6 * i as f64).collect();
            if zeta == 0.0 && !full {
                for k in [2, 5] {
                    freqs.push(problem.omega_modes[k] / (2.0 * std::f64::consts::PI));
                }
            }
            let f = freqs.len();
            // Properties that vary with frequency, as a table's do: rates and loss factors scaled
            // per frequency, and their derivatives with them (F × P × Nm).
            let rows = if per_frequency { f } else { 1 };
            let stiffness_scale = |j: usize| 1.0 + 0.01 * j as f64;
            let loss_scale = |j: usize| 1.0 + 0.02 * j as f64;
            let at = |q: &MountProperties, j: usize| MountProperties {
                stiffness: q.stiffness.map(|k| k * stiffness_scale(j)),
                damping: q.damping,
                loss_factor: q.loss_factor * loss_scale(j),
            };
            let props: Vec<MountProperties> = (0..rows)
                .flat_map(|j| props1.iter().map(move |q| at(q, j)))
                .collect();
            let dirs = directions(&props1);
            let pv = dirs.len();
            let d_props: Vec<MountProperties> = (0..rows)
                .flat_map(|j| {
                    dirs.iter()
                        .flat_map(move |d| d.properties.iter().map(move |q| at(q, j)))
                })
                .collect();
            let d_off: Vec<Vector3<f64>> = dirs.iter().flat_map(|d| d.offsets.clone()).collect();
            let d_spin: Vec<Vector3<f64>> = dirs.iter().flat_map(|d| d.spins.clone()).collect();
            let design = DesignDerivatives {
                variables: pv,
                properties: &d_props,
                offsets: &d_off,
                spins: &d_spin,
            };
            let (rho, drho) = spectral_radius_derivatives(
                &problem,
                &input(&freqs, &props, &load),
                &design,
                &Cancel::default(),
            )
            .unwrap();
            let swept =
                crate::sweep::spectral_radius(&problem, &input(&freqs, &props, &load)).unwrap();
            for j in 0..f {
                assert!(
                    (rho[j] - swept[j]).abs() <= 1e-10 * swept[j],
                    "seed {seed}, {} Hz: rho {} vs the sweep's {}",
                    freqs[j],
                    rho[j],
                    swept[j]
                );
            }
            assert!(
                drho.iter().all(|v| v.is_finite()),
                "seed {seed}: a derivative is not finite"
            );
            for (p, dir) in dirs.iter().enumerate() {
                // Fourth-order central differences with a step of 1e-5 (of a property's value,
                // m, rad): ρ bends sharply near the coupled rigid-body resonances, where a
                // second-order difference would need a step small enough for the sweep's
                // round-off to show.
                let h = 1e-5;
                let sweep_at = |t: f64| {
                    let moved_props = moved_properties(&props, &design, p, nm, t);
                    crate::sweep::spectral_radius(
                        &moved_problem(&problem, dir, t),
                        &input(&freqs, &moved_props, &load),
                    )
                    .unwrap()
                };
                let steps = [
                    sweep_at(2.0 * h),
                    sweep_at(h),
                    sweep_at(-h),
                    sweep_at(-2.0 * h),
                ];
                let fd: Vec<f64> = (0..f)
                    .map(|j| {
                        (8.0 * (steps[1][j] - steps[2][j]) - (steps[0][j] - steps[3][j]))
                            / (12.0 * h)
                    })
                    .collect();
                let exact: Vec<f64> = (0..f).map(|j| drho[j * pv + p]).collect();
                let err = exact
                    .iter()
                    .zip(&fd)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                let scale = fd.iter().map(|v| v.abs()).fold(0.0, f64::max);
                assert!(
                    scale > 0.0 && err <= 1e-6 * scale,
                    "seed {seed}, variable {p}: derivatives differ by {err:e} (largest {scale:e})"
                );
            }
        }
    }

    /// ρ at a frequency where its largest eigenvalue modulus is shared is not differentiable:
    /// NaN derivatives there, ρ still returned. Three mounts at the corners of a triangle
    /// centred on the CG, isotropic rates, all on one chassis node whose receptance is isotropic
    /// (three modes of one frequency, unit shapes there): X = α diag(I, 0), a triple eigenvalue.
    #[test]
    fn a_shared_largest_modulus_gives_nan_derivatives() {
        let (n, nm) = (3, 3);
        let phi_attach = faer::Mat::from_fn(3 * nm, n, |a, k| if a % 3 == k { 0.05 } else { 0.0 });
        let r = 0.4;
        let s3 = 3f64.sqrt() / 2.0;
        let corners = [
            Vector3::new(r, 0.0, 0.0),
            Vector3::new(-0.5 * r, s3 * r, 0.0),
            Vector3::new(-0.5 * r, -s3 * r, 0.0),
        ];
        let mounts = corners
            .iter()
            .map(|&offset| MountGeometry {
                offset,
                axes: Matrix3::identity(),
            })
            .collect();
        let omega = vec![2.0 * std::f64::consts::PI * 20.0; n];
        let problem = Problem::new(
            crate::powertrain::mass_matrix(
                300.0,
                &Matrix3::new(20.0, 0.0, 0.0, 0.0, 30.0, 0.0, 0.0, 0.0, 40.0),
            ),
            mounts,
            phi_attach,
            faer::Mat::zeros(0, n),
            faer::Mat::zeros(0, n),
            omega.clone(),
            ModalDamping::Diagonal(omega.iter().map(|w| 0.04 * w).collect()),
        )
        .unwrap();
        let props = vec![
            MountProperties {
                stiffness: [4e5; 3],
                damping: [200.0; 3],
                loss_factor: 0.1,
            };
            nm
        ];
        let freqs = [5.0, 17.0, 33.0];
        let mut dirs = Direction::zero(nm);
        dirs.properties[0].stiffness[0] = 4e5;
        let design = DesignDerivatives {
            variables: 1,
            properties: &dirs.properties,
            offsets: &dirs.offsets,
            spins: &dirs.spins,
        };
        let load = [ZERO; 6];
        let (rho, drho) = spectral_radius_derivatives(
            &problem,
            &input(&freqs, &props, &load),
            &design,
            &Cancel::default(),
        )
        .unwrap();
        assert!(rho.iter().all(|v| v.is_finite() && *v > 0.0));
        assert!(drho.iter().all(|v| v.is_nan()), "{drho:?}");
    }

    /// The eigen-triple of a random matrix: residuals at round-off and the first-order change
    /// of the eigenvalue under a perturbation; a matrix with ±λ dominant has none.
    #[test]
    fn dominant_eigenpair_of_random_and_shared_spectra() {
        let mut rng = crate::solve::test_support::Lcg(9);
        for _ in 0..50 {
            let x = Matrix6::from_fn(|_, _| C64::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)));
            let e = Matrix6::from_fn(|_, _| C64::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)));
            let Eigenpair {
                value: lambda,
                right: v,
                left: w,
            } = dominant_eigenpair(&x, 1.0).unwrap().unwrap();
            assert!((x * v - v * lambda).norm() < 1e-12 * x.norm());
            assert!((x.transpose() * w - w * lambda).norm() < 1e-12 * x.norm());
            let d = (w.transpose() * e * v)[(0, 0)] / w.dot(&v);
            let h = 1e-6;
            let at = |t: f64| {
                dominant_eigenpair(&(x + e * C64::new(t, 0.0)), 1.0)
                    .unwrap()
                    .unwrap()
                    .value
            };
            let fd = (at(h) - at(-h)) / (2.0 * h);
            assert!((fd - d).norm() <= 1e-6 * d.norm().max(1.0), "{fd} vs {d}");
        }
        let mut x = Matrix6::<C64>::zeros();
        for (k, z) in [2.0, -2.0, 1.0, 0.5, 0.1, 0.0].into_iter().enumerate() {
            x[(k, k)] = C64::new(z, 0.0);
        }
        x[(0, 3)] = C64::new(0.3, 0.1);
        assert!(dominant_eigenpair(&x, 1.0).unwrap().is_none());
        assert!(
            dominant_eigenpair(&Matrix6::zeros(), 1.0)
                .unwrap()
                .is_none()
        );
    }
}
