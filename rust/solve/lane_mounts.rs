//! The mount side of the batched kernels: the mount blocks k_i, T_iᵀ k_i and K^p of every lane
//! (the general form and ρ), and the compliances K_i⁻¹ (the compliance form), from the one
//! mount law of [`crate::mount`].

use crate::mount::{self, add_mount_blocks, add_rotated, MountProperties};
use crate::problem::{Problem, SweepInput};
#[cfg(target_arch = "x86_64")]
use crate::solve::lanes::lane512;
use crate::solve::lanes::{all_positive_finite, lanes, Cv, LANES, V};

/// The mount blocks of a batch, lane vectors: per mount k_i (3×3) and T_iᵀ k_i (6×3); K^p.
pub(crate) struct LaneMounts {
    pub(crate) kk: Vec<[[Cv; 3]; 3]>,
    pub(crate) kpc: Vec<[[Cv; 3]; 6]>,
    pub(crate) kp: [[Cv; 6]; 6],
}

impl LaneMounts {
    pub(crate) fn new(n_mounts: usize) -> Self {
        Self { kk: vec![[[Cv::ZERO; 3]; 3]; n_mounts], kpc: vec![[[Cv::ZERO; 3]; 6]; n_mounts], kp: [[Cv::ZERO; 6]; 6] }
    }
}

/// The mount blocks of eqs. 8, 10, 17 for every lane, into `ws` (k_i, T_iᵀ k_i, K^p)
/// (`T_i = [I | −S_i]` with `S_i θ = r_i × θ`, so `T_iᵀ k = [k; S k]` and
/// `K^p = Σ [[k, −k S], [S k, −S k S]]`); returns the largest ‖k_i‖ per lane.
#[inline(always)]
pub(crate) fn mount_blocks(problem: &Problem, input: &SweepInput<'_>, index: &impl Fn(usize) -> usize, omega: &V, ws: &mut LaneMounts) -> V {
    let nm = problem.n_mounts();
    let mut scale: V = [0.0; LANES];
    ws.kp = [[Cv::ZERO; 6]; 6];
    for (i, geo) in problem.mounts.iter().enumerate() {
        let props: [_; LANES] = std::array::from_fn(|l| input.mount_properties_at(index(l), nm)[i]);
        let mut k = [[Cv::ZERO; 3]; 3];
        for d in 0..3 {
            let local = local_stiffness(&props, omega, d);
            add_rotated::<Cv, false>(&geo.axes, d, local, &mut k);
        }
        add_mount_blocks(&geo.offset, &k, &mut ws.kpc[i], &mut ws.kp);
        let mut norm2: V = [0.0; LANES];
        for row in &k {
            for z in row {
                for l in 0..LANES {
                    norm2[l] += z.re[l] * z.re[l] + z.im[l] * z.im[l];
                }
            }
        }
        for l in 0..LANES {
            scale[l] = scale[l].max(norm2[l].sqrt());
        }
        ws.kk[i] = k;
    }
    scale
}

/// The complex stiffness `k(1 + jη) + jωc` of one mount along its local axis d, every lane.
#[inline(always)]
pub(crate) fn local_stiffness(props: &[MountProperties; LANES], omega: &V, d: usize) -> Cv {
    let (re, im) = mount::local_stiffness(lanes(|l| props[l].stiffness[d]), lanes(|l| props[l].damping[d]), lanes(|l| props[l].loss_factor), *omega);
    Cv { re, im }
}

/// K_i⁻¹ = Σ_d a_d a_dᵀ / k_d per mount (k_d = k(1 + jη) + jωc along local axis d) into `out`;
/// the largest ‖k_i‖ per lane (as [`mount_blocks`] gives it), or `None` if a
/// local stiffness is zero or not finite in some lane.
#[inline(always)]
pub(crate) fn compliances(problem: &Problem, input: &SweepInput<'_>, indices: &[usize; LANES], omega: &V, out: &mut [[[Cv; 3]; 3]]) -> Option<V> {
    let nm = problem.n_mounts();
    // Properties given once for all frequencies: every lane has the same, so only the ωc term
    // varies across the lanes (no gather of eight copies).
    let constant = input.mount_properties.len() == nm;
    #[cfg(target_arch = "x86_64")]
    if constant && crate::simd::avx512() {
        // SAFETY: simd_level() only reports features the CPU has; lengths are checked inside.
        return unsafe { constant_compliances_avx512(problem, &input.mount_properties[..nm], omega, out) };
    }
    let mut scale: V = [0.0; LANES];
    for (i, geo) in problem.mounts.iter().enumerate() {
        // The eight-lane gather only when the properties vary (its 56-byte struct copies
        // stalled store forwarding when made for constant properties too).
        let varying: Option<[_; LANES]> = (!constant).then(|| std::array::from_fn(|l| input.mount_properties_at(indices[l], nm)[i]));
        let mut kinv = [[Cv::ZERO; 3]; 3];
        let mut norm2: V = [0.0; LANES];
        for d in 0..3 {
            let local = match &varying {
                None => {
                    let p = &input.mount_properties[i];
                    let (re, im) = mount::local_stiffness([p.stiffness[d]; LANES], [p.damping[d]; LANES], [p.loss_factor; LANES], *omega);
                    Cv { re, im }
                }
                Some(props) => local_stiffness(props, omega, d),
            };
            let size2 = lanes(|l| local.re[l] * local.re[l] + local.im[l] * local.im[l]);
            if !all_positive_finite(&size2) {
                return None;
            }
            // The axes are orthonormal: ‖k_i‖_F² = Σ_d |k_d|².
            for l in 0..LANES {
                norm2[l] += size2[l];
            }
            // The lower triangle only: factorise reads no more of the symmetric K_i⁻¹.
            add_rotated::<Cv, true>(&geo.axes, d, local.inv(), &mut kinv);
        }
        for l in 0..LANES {
            scale[l] = scale[l].max(norm2[l].sqrt());
        }
        out[i] = kinv;
    }
    Some(scale)
}

/// [`compliances`] for properties given once for all frequencies, with AVX-512: every value in
/// registers, where the lane arrays of the portable code go through memory. The same operations in the same
/// order as the portable code (no fused multiply-adds), so that properties given once and given
/// per frequency give the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn constant_compliances_avx512(problem: &Problem, props: &[crate::mount::MountProperties], omega: &V, out: &mut [[[Cv; 3]; 3]]) -> Option<V> {
    use core::arch::x86_64::*;
    use lane512::{inverse, store};
    let nm = problem.n_mounts();
    assert!(props.len() >= nm && out.len() >= nm);
    let (zero, infinity) = (_mm512_setzero_pd(), _mm512_set1_pd(f64::INFINITY));
    let mut scale = zero;
    let mut valid: __mmask8 = 0xff;
    for (i, geo) in problem.mounts.iter().enumerate() {
        let p = &props[i];
        let mut kinv = [(zero, zero); 6];
        let mut norm2 = zero;
        for d in 0..3 {
            let (re, im) = mount::local_stiffness([p.stiffness[d]; LANES], [p.damping[d]; LANES], [p.loss_factor; LANES], *omega);
            let (re, im) = (lane512::load_lanes(&re), lane512::load_lanes(&im));
            let size2 = _mm512_add_pd(_mm512_mul_pd(re, re), _mm512_mul_pd(im, im));
            valid &= _mm512_cmp_pd_mask::<_CMP_GT_OQ>(size2, zero) & _mm512_cmp_pd_mask::<_CMP_LT_OQ>(size2, infinity);
            norm2 = _mm512_add_pd(norm2, size2);
            let (inv_re, inv_im) = inverse((re, im));
            let axis = geo.axes.column(d);
            // The lower triangle, row by row, as the portable code stores it.
            let mut cell = 0;
            for r in 0..3 {
                for c in 0..=r {
                    let x = _mm512_set1_pd(axis[r] * axis[c]);
                    kinv[cell] = (_mm512_add_pd(kinv[cell].0, _mm512_mul_pd(inv_re, x)), _mm512_add_pd(kinv[cell].1, _mm512_mul_pd(inv_im, x)));
                    cell += 1;
                }
            }
        }
        scale = _mm512_max_pd(scale, _mm512_sqrt_pd(norm2));
        let mut cell = 0;
        for r in 0..3 {
            for c in 0..=r {
                store(&mut out[i][r][c], kinv[cell]);
                cell += 1;
            }
        }
    }
    if valid != 0xff {
        return None;
    }
    let mut lanes_scale = [0.0; LANES];
    lane512::store_lanes(&mut lanes_scale, scale);
    Some(lanes_scale)
}
