//! The batched exact solve in the mount-compliance form: the same solution as the interface
//! system of [`super::general`], with fewer operations and no pivot search.
//!
//! With f the forces of the mounts on the chassis (3Nm), `f_i = k_i (T_i Q − u_i)` and the
//! chassis interface motion `u = H f + u0` (`H = Φ_a Δ⁻¹ Φ_aᵀ`, `u0 = Φ_a Δ⁻¹ g` from the chassis
//! load) give
//!
//! ```text
//! A f = T Q − u0,   A = K⁻¹ + H   (K = diag(k_i), 3Nm × 3Nm, complex symmetric)
//! (−ω² M^p + Tᵀ A⁻¹ T) Q = F^p + Tᵀ A⁻¹ u0
//! ```
//!
//! (the powertrain feels −Tᵀ f). A is factorised as L D Lᵀ without pivoting, Y = L⁻¹ [T | u0],
//! so that `Tᵀ A⁻¹ T = Y_Tᵀ D⁻¹ Y_T` is a 6 × 6 product, then the 6 × 6 system is solved (L D Lᵀ
//! where its factors stay small, the per-lane pivoted LU otherwise) and
//! `f = L⁻ᵀ D⁻¹ (Y_T Q − Y_u0)`. For 3 mounts that is a 9 × 9 symmetric
//! factorisation (~120 complex multiply-adds) and a 6 × 6 one, against the 15 × 15 pivoted LU
//! of the general form (~1 100 and a per-lane pivot search).
//!
//! A mode whose Δ_k is too small to invert without cancellation (near resonance) stays an
//! unknown: its q_k borders A (see `factorise`), up to `BORDER_MAX` such modes per lane;
//! with more, those lanes go to the scalar route, which costs several batched frequencies each
//! (an undamped or lightly damped basis has many frequencies next to a resonance).
//!
//! Without pivoting the factorisation must be watched: a lane whose factors grow
//! (`Σ_k |L_ik|² |d_k| > COMPLIANCE_GROWTH_LIMIT · |A_ii|`, which bounds every entry of |L||D||Lᵀ|
//! relative to the diagonal of A; for the bordered rows relative to their pivot) or a mount with
//! a zero local stiffness (no K⁻¹) sends the batch back to the general form, which pivots and
//! hands resonances to the scalar kernel.

use crate::mount::skew;
use crate::problem::{Problem, SweepInput};
use crate::simd::{Lanes, dispatch_lanes};
use crate::solve::border::{BORDER_MAX, Border, border_modes};
use crate::solve::lane_chassis::{chassis_load, inverse_impedances, pair_sums, resonant_lanes};
use crate::solve::lane_lu::{LuScratch, equilibrate_lanes, lanes_regular, lu_solve};
use crate::solve::lane_mounts::compliances;
use crate::solve::lanes::{ComplexLanes, Cv, LANES, Reg, V, lane_loop, lanes};
use crate::solve::workspace::LaneWorkspace;

use crate::tolerances::COMPLIANCE_GROWTH_LIMIT;

/// What [`solve_batch`] did with a batch.
pub(crate) enum Outcome {
    /// Solved: the powertrain motion is in the lane workspace's `b`, the mount forces in its
    /// `forces`, the bordered modes' q in the compliance workspace's border, for the write-back. The lanes
    /// marked resonant (a mode near resonance) hold another lane's solution and must be solved
    /// by the scalar route.
    Solved { resonant: [bool; LANES] },
    /// Declined: a mount without stiffness along an axis, or a pivot that would grow. The
    /// general form solves the batch.
    Declined,
    /// A mode near resonance in every lane, or a singular 6 × 6 system: the scalar route's case.
    Scalar,
}

/// Whether the compliance form is tried first (default). `PTCOUPLING_INTERFACE=general` turns
/// it off, to compare the two forms in a benchmark. Read once per process.
pub(crate) fn enabled() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var("PTCOUPLING_INTERFACE").as_deref() != Ok("general"))
}

/// Buffers of the compliance form, reused across the batches of a chunk.
pub(crate) struct Workspace {
    /// The bordered unknowns of the batch being solved.
    pub(crate) border: Border,
    /// K_i⁻¹ per mount (3 × 3, global axes; lower triangle).
    compliance: Vec<[[Cv; 3]; 3]>,
    /// A and then its factors, lower triangle row-major (3Nm × 3Nm): L below the diagonal.
    factors: Vec<Cv>,
    /// COMPLIANCE_GROWTH_LIMIT |A_ii|₁ before the factorisation, and |d_k|₁.
    limits: Vec<V>,
    pivot_size: Vec<V>,
    /// D⁻¹.
    inv_pivots: Vec<Cv>,
    /// Y = L⁻¹ [T | u0], row-major 3Nm × 7.
    y: Vec<Cv>,
    /// The 6 × 6 system, D⁻¹ of its factors, and the back-substitution vector.
    system: Vec<Cv>,
    system_inv_pivots: Vec<Cv>,
    v: Vec<Cv>,
    lu: LuScratch,
    /// The equilibration of P per lane and its norm, P⁻¹ for its condition, and the magnitudes
    /// of the entries of P (then of P⁻¹).
    rows: Vec<V>,
    cols: Vec<V>,
    norm: V,
    inverse: Vec<Cv>,
    magnitude: Vec<V>,
}

/// Columns of Y: the 6 of T, then u0.
const Y_COLUMNS: usize = 7;

impl Workspace {
    /// The bordered unknowns of the batch just solved, if any.
    pub(crate) fn border(&self) -> Option<&Border> {
        (self.border.count > 0).then_some(&self.border)
    }

    pub(crate) fn new(problem: &Problem, cases: usize) -> Self {
        let m = problem.n_interface();
        // Room for the bordered unknowns: A is (3Nm + BORDER_MAX)² at most.
        let size = m + BORDER_MAX;
        Workspace {
            border: Border {
                q: vec![Cv::ZERO; BORDER_MAX * cases],
                ..Border::default()
            },
            compliance: vec![[[Cv::ZERO; 3]; 3]; problem.n_mounts()],
            factors: vec![Cv::ZERO; size * size],
            limits: vec![[0.0; LANES]; size.max(6)],
            pivot_size: vec![[0.0; LANES]; size.max(6)],
            inv_pivots: vec![Cv::ZERO; size],
            y: vec![Cv::ZERO; size * Y_COLUMNS],
            system: vec![Cv::ZERO; 36],
            system_inv_pivots: vec![Cv::ZERO; 6],
            // Two load cases at a time (the mount-force kernel interleaves them).
            v: vec![Cv::ZERO; 2 * size],
            lu: LuScratch::new(6),
            rows: vec![[0.0; LANES]; 6],
            cols: vec![[0.0; LANES]; 6],
            norm: [0.0; LANES],
            inverse: vec![Cv::ZERO; 36],
            magnitude: vec![[0.0; LANES]; 36],
        }
    }
}

/// Solves the sweep's frequencies `start .. start + count` (count ≤ LANES; the spare lanes
/// repeat the last frequency) into `ws` and `cw` for the write-back, or declines.
#[inline(always)]
pub(crate) fn solve_batch(
    problem: &Problem,
    beta: &[f64],
    input: &SweepInput<'_>,
    start: usize,
    count: usize,
    ws: &mut LaneWorkspace,
    cw: &mut Workspace,
) -> Outcome {
    let m = problem.n_interface();
    let cases = input.cases;
    let mut indices: [usize; LANES] = std::array::from_fn(|l| start + l.min(count - 1));
    let mut omega = lanes(|l| input.omega(indices[l]));
    let Some(mut scale) = compliances(problem, input, &indices, &omega, &mut cw.compliance) else {
        return Outcome::Declined;
    };
    let mut resonant = resonant_lanes(problem, beta, &omega, &scale, &mut ws.inv);
    cw.border.count = 0;
    if resonant.iter().any(|&r| r)
        && border_modes(problem, beta, &omega, &scale, &mut ws.inv, &mut cw.border)
    {
        // The modes near resonance stay unknowns of the batched system: every lane is solved.
        resonant = [false; LANES];
        #[cfg(test)]
        crate::solve::border::BORDERED.with(|b| b.set(b.get() + 1));
    } else if resonant.iter().any(|&r| r) {
        // More such modes than BORDER_MAX in a lane: lanes near a resonance take the frequency
        // of a lane that is not (the caller solves them again one by one), so that the others
        // still run batched.
        let Some(good) = (0..count).find(|&l| !resonant[l]) else {
            return Outcome::Scalar;
        };
        for l in 0..LANES {
            if resonant[l] || l >= count {
                indices[l] = indices[good];
            }
        }
        omega = lanes(|l| input.omega(indices[l]));
        let Some(again) = compliances(problem, input, &indices, &omega, &mut cw.compliance) else {
            return Outcome::Declined;
        };
        scale = again;
        if !inverse_impedances(problem, beta, &omega, &scale, &mut ws.inv) {
            return Outcome::Scalar;
        }
    }
    let index = |l: usize| indices[l];
    let w2 = lanes(|l| omega[l] * omega[l]);
    pair_sums(problem, &ws.inv, &mut ws.h);
    let with_u0 = problem.n_loads() > 0;
    if with_u0 {
        chassis_load(problem, input, &index, ws);
    }
    // The size of the system in f and the bordered modal coordinates.
    let size = m + cw.border.count;
    if !factorise(problem, &ws.h, cw) {
        return Outcome::Declined;
    }
    forward_substitute(problem, &ws.u0, &ws.g, with_u0, cw);

    // The powertrain system P = −ω² M + Y_Tᵀ D⁻¹ Y_T (symmetric, lower triangle), and the right-hand sides
    // F^p + Y_Tᵀ D⁻¹ Y_u0.
    let b = &mut ws.b;
    // A load given once for all frequencies is the same in every lane: broadcast, no gather.
    let constant_load = input.powertrain_load.len() == 6 * cases;
    for r in 0..6 {
        for c in 0..cases {
            let mut v = Cv::ZERO;
            if constant_load {
                let x = input.powertrain_load[r * cases + c];
                v = Cv {
                    re: [x.re; LANES],
                    im: [x.im; LANES],
                };
            } else {
                for l in 0..LANES {
                    let x = input.powertrain_load_at(indices[l])[r * cases + c];
                    v.re[l] = x.re;
                    v.im[l] = x.im;
                }
            }
            b[r * cases + c] = v;
        }
    }
    let system = &mut cw.system;
    powertrain_system(
        &problem.mass_matrix,
        &w2,
        &cw.y,
        &cw.inv_pivots,
        size,
        system,
    );
    if with_u0 {
        schur_load(&cw.y, &cw.inv_pivots, size, b);
    }
    // Symmetric factors without pivoting when they stay small, else the pivoted LU (near the
    // rigid-body resonances of the powertrain on its mounts). Either way each lane's condition
    // number decides whether P is singular there (a semi-definite P keeps positive pivots).
    for i in 0..6 {
        for j in 0..=i {
            let m = system[i * 6 + j].norm1();
            cw.magnitude[i * 6 + j] = m;
            cw.magnitude[j * 6 + i] = m;
        }
    }
    if !equilibrate_lanes(6, &cw.magnitude, &mut cw.rows, &mut cw.cols, &mut cw.norm) {
        return Outcome::Scalar;
    }
    if ldl_in_place(
        system,
        6,
        6,
        &mut cw.system_inv_pivots,
        &mut cw.pivot_size,
        &mut cw.limits,
    ) {
        ldl_solve6(system, &cw.system_inv_pivots, b, cases);
        let inverse = &mut cw.inverse;
        for (i, row) in inverse.chunks_exact_mut(6).enumerate() {
            row.fill(Cv::ZERO);
            row[i] = Cv {
                re: [1.0; LANES],
                im: [0.0; LANES],
            };
        }
        ldl_solve6(system, &cw.system_inv_pivots, inverse, 6);
        if !lanes_regular(6, inverse, &mut cw.magnitude, &cw.rows, &cw.cols, &cw.norm) {
            return Outcome::Scalar;
        }
    } else {
        // The factors overwrote P: formed again (rare; cheaper than a copy of every batch's).
        powertrain_system(
            &problem.mass_matrix,
            &w2,
            &cw.y,
            &cw.inv_pivots,
            size,
            system,
        );
        for r in 0..6 {
            for c in r + 1..6 {
                system[r * 6 + c] = system[c * 6 + r];
            }
        }
        let solved = if cases == 1 {
            lu_solve(system, b, 6, 1, &mut cw.lu)
        } else {
            lu_solve(system, b, 6, cases, &mut cw.lu)
        };
        if !solved {
            return Outcome::Scalar;
        }
    }

    // [f; q_S] = L⁻ᵀ D⁻¹ (Y_T Q − Y_u0), per load case: f into ws.forces, q_S into the border.
    mount_forces(
        &cw.y,
        &cw.factors,
        &cw.inv_pivots,
        size,
        m,
        with_u0,
        b,
        cases,
        &mut cw.v,
        &mut ws.forces,
        &mut cw.border.q,
    );
    Outcome::Solved { resonant }
}

/// `system = −ω² M + Y_Tᵀ D⁻¹ Y_T` (lower triangle of the 6 × 6 powertrain system).
#[inline(always)]
fn powertrain_system(
    mass: &nalgebra::Matrix6<f64>,
    w2: &V,
    y: &[Cv],
    inv_pivots: &[Cv],
    m: usize,
    system: &mut [Cv],
) {
    assert!(y.len() >= m * Y_COLUMNS && inv_pivots.len() >= m && system.len() >= 36);
    for r in 0..6 {
        for c in 0..=r {
            let mrc = mass[(r, c)];
            system[r * 6 + c] = Cv {
                re: lanes(|l| -w2[l] * mrc),
                im: [0.0; LANES],
            };
        }
    }
    schur_product(y, inv_pivots, m, system);
}

dispatch_lanes!(
    /// `system += Y_Tᵀ D⁻¹ Y_T`, lower triangle (callers check the lengths).
    fn schur_product(y: &[Cv], inv_pivots: &[Cv], m: usize, system: &mut [Cv]) -> () => schur_product_with
);

#[inline(always)]
fn schur_product_with<S: Lanes>(s: S, y: &[Cv], inv_pivots: &[Cv], m: usize, system: &mut [Cv]) {
    schur_row::<S, 0>(s, y, inv_pivots, m, system);
    schur_row::<S, 1>(s, y, inv_pivots, m, system);
    schur_row::<S, 2>(s, y, inv_pivots, m, system);
    schur_row::<S, 3>(s, y, inv_pivots, m, system);
    schur_row::<S, 4>(s, y, inv_pivots, m, system);
    schur_row::<S, 5>(s, y, inv_pivots, m, system);
}

/// Row R of [`schur_product`]: the R + 1 sums of the row in registers over k, with fused
/// multiply-adds, and D⁻¹ Y's entry formed in registers too.
#[inline(always)]
fn schur_row<S: Lanes, const R: usize>(
    s: S,
    y: &[Cv],
    inv_pivots: &[Cv],
    m: usize,
    system: &mut [Cv],
) {
    let mut acc = [s.czero(); 6];
    for c in 0..=R {
        acc[c] = s.cload(&system[R * 6 + c]);
    }
    for k in 0..m {
        let scaled = s.cmul(s.cload(&y[k * Y_COLUMNS + R]), s.cload(&inv_pivots[k]));
        for c in 0..=R {
            acc[c] = s.cadd_mul(acc[c], scaled, s.cload(&y[k * Y_COLUMNS + c]));
        }
    }
    for c in 0..=R {
        s.cstore(&mut system[R * 6 + c], acc[c]);
    }
}

/// `b[..6] += Y_Tᵀ D⁻¹ Y_u0`, the chassis load's share of the powertrain right-hand side (one
/// load case; D⁻¹ = `inv_pivots`).
#[inline(always)]
fn schur_load(y: &[Cv], inv_pivots: &[Cv], m: usize, b: &mut [Cv]) {
    assert!(y.len() >= m * Y_COLUMNS && inv_pivots.len() >= m && b.len() >= 6);
    for k in 0..m {
        let scaled = y[k * Y_COLUMNS + 6].mul(inv_pivots[k]);
        for r in 0..6 {
            lane_loop();
            b[r].fma(y[k * Y_COLUMNS + r], scaled);
        }
    }
}

/// A = K⁻¹ + H (H from its packed pairs), bordered by the modes near resonance S of
/// `ws.border`:
///
/// ```text
/// [[K⁻¹ + H_R, Φ_aS], [Φ_aSᵀ, −Δ_S]] [f; q_S] = [T Q − u0_R; −g_S]
/// ```
///
/// (H_R and u0_R without S; the rows of S are `Δ_k q_k = g_k + φ_kᵀ f`), factorised in place
/// as L D Lᵀ; `false` if a pivot vanishes or the factors grow beyond [`COMPLIANCE_GROWTH_LIMIT`] in some
/// lane. The pivots of S are about −φ_kᵀ A_R⁻¹ φ_k, which a small Δ_k does not cancel: no
/// division by Δ_k anywhere.
#[inline(always)]
fn factorise(problem: &Problem, h: &[Cv], ws: &mut Workspace) -> bool {
    let m = problem.n_interface();
    let size = m + ws.border.count;
    let a = &mut ws.factors;
    // Packed pairs of H: (lo, hi) with lo ≤ hi at lo·m − lo(lo+1)/2 + hi.
    let mut p = 0;
    for lo in 0..m {
        for hi in lo..m {
            a[hi * size + lo] = h[p];
            p += 1;
        }
    }
    let n = problem.n_modes();
    for j in 0..ws.border.count {
        let row = (m + j) * size;
        for c in 0..m {
            let phi = &problem.phi_attach_rows[c * n..(c + 1) * n];
            a[row + c] = Cv {
                re: ws.border.per_lane(j, |k, _| phi[k]),
                im: [0.0; LANES],
            };
        }
        for c in m..m + j {
            a[row + c] = Cv::ZERO;
        }
        a[row + m + j] = ws.border.delta[j].neg();
    }
    for (i, block) in ws.compliance.iter().enumerate() {
        for r in 0..3 {
            for c in 0..=r {
                let cell = &mut a[(3 * i + r) * size + 3 * i + c];
                for l in 0..LANES {
                    cell.re[l] += block[r][c].re[l];
                    cell.im[l] += block[r][c].im[l];
                }
            }
        }
    }
    ldl_in_place(
        a,
        size,
        m,
        &mut ws.inv_pivots,
        &mut ws.pivot_size,
        &mut ws.limits,
    )
}

dispatch_lanes!(
    /// The lower triangle of the complex symmetric `a` (row-major m × m, every lane) factorised in
    /// place as L D Lᵀ without pivoting (L below the diagonal, D⁻¹ into `inv_pivots`); `false` if a
    /// pivot vanishes or the factors grow beyond [`COMPLIANCE_GROWTH_LIMIT`] in some lane: relative to the
    /// diagonal of a in the rows before `plain`, relative to the row's own pivot from there on (the
    /// bordered rows of [`factorise`], whose diagonal −Δ is small by construction: there the test
    /// is that forming the pivot cancelled no digits). `pivot_size` and `limits` are m-long
    /// scratch.
    fn ldl_in_place(a: &mut [Cv], m: usize, plain: usize, inv_pivots: &mut [Cv], pivot_size: &mut [V], limits: &mut [V]) -> bool => ldl_in_place_with
);

/// [`ldl_in_place`] with the lanes of `s`: the pivot tests as lane masks, without a branch per
/// column (`false` at the end if one failed), and the growth test in registers. `limits` holds
/// COMPLIANCE_GROWTH_LIMIT |A_ii|, read before the factors overwrite the diagonal.
#[inline(always)]
fn ldl_in_place_with<S: Lanes>(
    s: S,
    a: &mut [Cv],
    m: usize,
    plain: usize,
    inv_pivots: &mut [Cv],
    pivot_size: &mut [V],
    limits: &mut [V],
) -> bool {
    assert!(
        a.len() >= m * m
            && inv_pivots.len() >= m
            && pivot_size.len() >= m
            && limits.len() >= plain.min(m)
    );
    let (zero, infinity, growth) = (
        s.splat(0.0),
        s.splat(f64::INFINITY),
        s.splat(COMPLIANCE_GROWTH_LIMIT),
    );
    for (i, limit) in limits.iter_mut().enumerate().take(plain.min(m)) {
        s.store(limit, s.mul(growth, s.cnorm1(s.cload(&a[i * m + i]))));
    }
    let mut valid = 0xff_u8;
    // Each step hands back the next pivot's inverse; the first one is formed here.
    let mut inv_d = Cv::ZERO;
    if m > 0 {
        s.cstore(&mut inv_d, s.cinverse(s.cload(&a[0])));
    }
    for k in 0..m {
        let size = s.cnorm1(s.cload(&a[k * m + k]));
        valid &= s.lt(zero, size) & s.lt(size, infinity);
        s.store(&mut pivot_size[k], size);
        inv_pivots[k] = inv_d;
        if let Some(next) = ldl_step(s, a, m, k, inv_d) {
            inv_d = next;
        }
    }
    // Σ_k |L_ik|² |d_k| (k ≤ i, L_ii = 1) against the limit: it bounds row i of |L||D||Lᵀ|.
    for i in 0..m {
        let own = s.load(&pivot_size[i]);
        let mut sum = own;
        for k in 0..i {
            let x = s.cnorm1(s.cload(&a[i * m + k]));
            sum = s.add(sum, s.mul(s.mul(x, x), s.load(&pivot_size[k])));
        }
        let limit = if i < plain {
            s.load(&limits[i])
        } else {
            s.mul(growth, own)
        };
        valid &= s.le(sum, limit);
    }
    valid == 0xff
}

/// Step k of [`ldl_in_place`]: column k scaled into L and the trailing lower triangle updated;
/// returns the inverse of the next pivot (`None` after the last column). `a.len() ≥ m²`.
///
/// Row k + 1's diagonal, the next pivot, is updated first and inverted at once, so that the
/// reciprocal's latency overlaps the other rows' updates instead of delaying the next step;
/// its L entry is stored last, since the rows below still read the unscaled value. The other
/// rows run from the bottom up, so that the unscaled column entries `a[j][k]` (j ≤ i) that row
/// i's update needs are still in place when it runs.
#[inline(always)]
fn ldl_step<S: Lanes>(s: S, a: &mut [Cv], m: usize, k: usize, inv_d: Cv) -> Option<Cv> {
    if k + 1 >= m {
        return None;
    }
    let d = s.cload(&inv_d);
    let next = k + 1;
    let w_next = s.cload(&a[next * m + k]);
    let l_next = s.cmul(w_next, d);
    let pivot = s.csub_mul(s.cload(&a[next * m + next]), l_next, w_next);
    s.cstore(&mut a[next * m + next], pivot);
    let mut next_inv = Cv::ZERO;
    s.cstore(&mut next_inv, s.cinverse(pivot));
    for i in (k + 2..m).rev() {
        // Row i (j ≤ i) and the rows above it (j < i) are disjoint parts of a.
        let (upper, row_i) = a.split_at_mut(i * m);
        let w = s.cload(&row_i[k]);
        let l = s.cmul(w, d);
        for j in k + 1..i {
            let cell = s.csub_mul(s.cload(&row_i[j]), l, s.cload(&upper[j * m + k]));
            s.cstore(&mut row_i[j], cell);
        }
        let diagonal = s.csub_mul(s.cload(&row_i[i]), l, w);
        s.cstore(&mut row_i[i], diagonal);
        s.cstore(&mut row_i[k], l);
    }
    s.cstore(&mut a[next * m + k], l_next);
    Some(next_inv)
}

/// Y = L⁻¹ [T | u0] (T_i = [I | −S_i], S_i θ = r_i × θ; u0 only if `with_u0`), with the rows
/// of the bordered modes S: T zero there, u0 their modal load g_k (`g`, every mode).
#[inline(always)]
fn forward_substitute(problem: &Problem, u0: &[Cv], g: &[Cv], with_u0: bool, ws: &mut Workspace) {
    let m = problem.n_interface();
    let size = m + ws.border.count;
    let y = &mut ws.y;
    y.iter_mut().for_each(|v| *v = Cv::ZERO);
    if with_u0 {
        for j in 0..ws.border.count {
            y[(m + j) * Y_COLUMNS + 6] = Cv {
                re: ws.border.per_lane(j, |k, l| g[k].re[l]),
                im: ws.border.per_lane(j, |k, l| g[k].im[l]),
            };
        }
    }
    for (i, geo) in problem.mounts.iter().enumerate() {
        // Row d of T_i = [I | −S_i].
        let s = skew(&geo.offset);
        for d in 0..3 {
            let row = &mut y[(3 * i + d) * Y_COLUMNS..(3 * i + d + 1) * Y_COLUMNS];
            row[d].re = [1.0; LANES];
            for c in 0..3 {
                row[3 + c].re = [-s[d][c]; LANES];
            }
            if with_u0 {
                row[6] = u0[3 * i + d];
            }
        }
    }
    forward_substitution(&ws.factors, size, with_u0, y);
}

dispatch_lanes!(
    /// `y ← L⁻¹ y` for the first 6 columns of Y (7 with a chassis load: its u0 column is
    /// otherwise zero and unread), L the unit lower factor in `l` (m × m).
    fn forward_substitution(l: &[Cv], m: usize, with_u0: bool, y: &mut [Cv]) -> () => forward_substitution_with
);

#[inline(always)]
fn forward_substitution_with<S: Lanes>(s: S, l: &[Cv], m: usize, with_u0: bool, y: &mut [Cv]) {
    assert!(l.len() >= m * m && y.len() >= m * Y_COLUMNS);
    if with_u0 {
        forward_substitution_columns::<S, Y_COLUMNS>(s, l, m, y);
    } else {
        forward_substitution_columns::<S, 6>(s, l, m, y);
    }
}

/// Row by row ("left-looking": `y_i = y_i − Σ_{k<i} L_ik y_k`), the first `COLUMNS` columns of
/// row i in registers.
#[inline(always)]
fn forward_substitution_columns<S: Lanes, const COLUMNS: usize>(
    s: S,
    l: &[Cv],
    m: usize,
    y: &mut [Cv],
) {
    for i in 1..m {
        // Explicit loops, not array::from_fn: its closures may be left out of line, without the
        // target features, in builds with several codegen units.
        let mut acc = [s.czero(); COLUMNS];
        for (c, acc_c) in acc.iter_mut().enumerate() {
            *acc_c = s.cload(&y[i * Y_COLUMNS + c]);
        }
        for k in 0..i {
            let l_ik = s.cload(&l[i * m + k]);
            for (c, acc_c) in acc.iter_mut().enumerate() {
                *acc_c = s.csub_mul(*acc_c, l_ik, s.cload(&y[k * Y_COLUMNS + c]));
            }
        }
        for (c, &acc_c) in acc.iter().enumerate() {
            s.cstore(&mut y[i * Y_COLUMNS + c], acc_c);
        }
    }
}

dispatch_lanes!(
    /// Every load case of `f = L⁻ᵀ D⁻¹ (Y_T Q − Y_u0)` (Q the columns of `b`, 6 × cases): rows
    /// below `m_forces` into `forces` (3Nm × cases), the bordered rows after them into `border`
    /// (slots × cases); `v` is 2m-long scratch (m the size of the system).
        fn mount_forces(y: &[Cv], l: &[Cv], inv_pivots: &[Cv], m: usize, m_forces: usize, with_u0: bool, b: &[Cv], cases: usize, v: &mut [Cv], forces: &mut [Cv], border: &mut [Cv]) -> () => mount_forces_with
);

#[inline(always)]
fn mount_forces_with<S: Lanes>(
    s: S,
    y: &[Cv],
    l: &[Cv],
    inv_pivots: &[Cv],
    m: usize,
    m_forces: usize,
    with_u0: bool,
    b: &[Cv],
    cases: usize,
    v: &mut [Cv],
    forces: &mut [Cv],
    border: &mut [Cv],
) {
    assert!(
        y.len() >= m * Y_COLUMNS && l.len() >= m * m && inv_pivots.len() >= m && v.len() >= 2 * m
    );
    assert!(
        b.len() >= 6 * cases
            && forces.len() >= m_forces * cases
            && border.len() >= (m - m_forces) * cases
    );
    for c in (0..cases).step_by(2) {
        if c + 1 < cases {
            mount_forces_cases::<S, 2>(
                s, y, l, inv_pivots, m, m_forces, with_u0, b, cases, c, v, forces, border,
            );
        } else {
            mount_forces_cases::<S, 1>(
                s, y, l, inv_pivots, m, m_forces, with_u0, b, cases, c, v, forces, border,
            );
        }
    }
}

/// Load cases `c0 .. c0 + NC` of [`mount_forces`], interleaved so that their independent chains
/// hide each other's FMA latency (the substitution is a chain per case).
#[inline(always)]
fn mount_forces_cases<S: Lanes, const NC: usize>(
    s: S,
    y: &[Cv],
    l: &[Cv],
    inv_pivots: &[Cv],
    m: usize,
    m_forces: usize,
    with_u0: bool,
    b: &[Cv],
    cases: usize,
    c0: usize,
    v: &mut [Cv],
    forces: &mut [Cv],
    border: &mut [Cv],
) {
    let q = load_columns::<S, NC>(s, b, cases, c0);
    for k in 0..m {
        let row = &y[k * Y_COLUMNS..(k + 1) * Y_COLUMNS];
        let start = if with_u0 {
            s.cneg(s.cload(&row[6]))
        } else {
            s.czero()
        };
        let mut sum = [start; NC];
        for r in 0..6 {
            let y_kr = s.cload(&row[r]);
            for j in 0..NC {
                sum[j] = s.cadd_mul(sum[j], y_kr, q[j][r]);
            }
        }
        let inv = s.cload(&inv_pivots[k]);
        for j in 0..NC {
            s.cstore(&mut v[k * NC + j], s.cmul(sum[j], inv));
        }
    }
    for k in (0..m).rev() {
        let mut sum = [s.czero(); NC];
        for (j, sum_j) in sum.iter_mut().enumerate() {
            *sum_j = s.cload(&v[k * NC + j]);
        }
        for i in k + 1..m {
            let l_ik = s.cload(&l[i * m + k]);
            for j in 0..NC {
                sum[j] = s.csub_mul(sum[j], l_ik, s.cload(&v[i * NC + j]));
            }
        }
        for j in 0..NC {
            s.cstore(&mut v[k * NC + j], sum[j]);
            if k < m_forces {
                s.cstore(&mut forces[k * cases + c0 + j], sum[j]);
            } else {
                s.cstore(&mut border[(k - m_forces) * cases + c0 + j], sum[j]);
            }
        }
    }
}

dispatch_lanes!(
    /// Solves `L D Lᵀ x = b` in place for the 6 × 6 system (factors of [`ldl_in_place`] in `a`,
    /// D⁻¹ in `inv_pivots`), every column of `b` (6 × cases).
    fn ldl_solve6(a: &[Cv], inv_pivots: &[Cv], b: &mut [Cv], cases: usize) -> () => ldl_solve6_with
);

#[inline(always)]
fn ldl_solve6_with<S: Lanes>(s: S, a: &[Cv], inv_pivots: &[Cv], b: &mut [Cv], cases: usize) {
    assert!(a.len() >= 36 && inv_pivots.len() >= 6 && b.len() >= 6 * cases);
    for c in (0..cases).step_by(2) {
        if c + 1 < cases {
            ldl_solve6_columns::<S, 2>(s, a, inv_pivots, b, cases, c);
        } else {
            ldl_solve6_columns::<S, 1>(s, a, inv_pivots, b, cases, c);
        }
    }
}

/// Columns `c0 .. c0 + NC` of the 6 × cases `b`, in registers. Explicit loops, not
/// array::from_fn: its closures may be left out of line, without the target features, in builds
/// with several codegen units.
#[inline(always)]
fn load_columns<S: Lanes, const NC: usize>(
    s: S,
    b: &[Cv],
    cases: usize,
    c0: usize,
) -> [[Reg<S>; 6]; NC] {
    let mut x = [[s.czero(); 6]; NC];
    for (j, xj) in x.iter_mut().enumerate() {
        for (r, xr) in xj.iter_mut().enumerate() {
            *xr = s.cload(&b[r * cases + c0 + j]);
        }
    }
    x
}

/// Columns `c0 .. c0 + NC` of [`ldl_solve6`], in registers and interleaved.
#[inline(always)]
fn ldl_solve6_columns<S: Lanes, const NC: usize>(
    s: S,
    a: &[Cv],
    inv_pivots: &[Cv],
    b: &mut [Cv],
    cases: usize,
    c0: usize,
) {
    let mut x = load_columns::<S, NC>(s, b, cases, c0);
    for k in 0..6 {
        for i in k + 1..6 {
            let a_ik = s.cload(&a[i * 6 + k]);
            for xj in x.iter_mut() {
                xj[i] = s.csub_mul(xj[i], a_ik, xj[k]);
            }
        }
    }
    for k in 0..6 {
        let inv = s.cload(&inv_pivots[k]);
        for xj in x.iter_mut() {
            xj[k] = s.cmul(xj[k], inv);
        }
    }
    for k in (0..6).rev() {
        for i in k + 1..6 {
            let a_ik = s.cload(&a[i * 6 + k]);
            for xj in x.iter_mut() {
                xj[k] = s.csub_mul(xj[k], a_ik, xj[i]);
            }
        }
    }
    for (j, xj) in x.iter().enumerate() {
        for (r, &xr) in xj.iter().enumerate() {
            s.cstore(&mut b[r * cases + c0 + j], xr);
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::C64;
    use crate::mount::MountProperties;
    use crate::problem::SweepInput;
    use crate::solve::Method;
    use crate::solve::lanes::{Cv, LANES, V, lanes};
    use crate::solve::test_support::random_problem;
    use crate::sweep::{SweepOutput, frequency_response_with};
    use crate::tolerances::COMPLIANCE_GROWTH_LIMIT;

    /// The L D Lᵀ of [`super::ldl_in_place`] written out lane by lane, with a branch per column:
    /// the reference of the tests.
    fn ldl_reference(
        a: &mut [Cv],
        m: usize,
        plain: usize,
        inv_pivots: &mut [Cv],
        pivot_size: &mut [V],
        diagonal: &mut [V],
    ) -> bool {
        for i in 0..m {
            diagonal[i] = a[i * m + i].norm1();
        }
        for k in 0..m {
            let d = a[k * m + k];
            let size = d.norm1();
            if !crate::solve::lanes::all_positive_finite(&size) {
                return false;
            }
            pivot_size[k] = size;
            let inv_d = d.inv();
            inv_pivots[k] = inv_d;
            // Rows from the bottom up, so that the unscaled column entries a[j][k] (j ≤ i) that row
            // i's update needs are still in place when it runs.
            for i in (k + 1..m).rev() {
                let w = a[i * m + k];
                let l_ik = w.mul(inv_d);
                let (upper, row_i) = a.split_at_mut(i * m);
                for j in k + 1..i {
                    crate::solve::lanes::lane_loop();
                    row_i[j].fms(l_ik, upper[j * m + k]);
                }
                row_i[i].fms(l_ik, w);
                row_i[k] = l_ik;
            }
        }
        // Σ_k |L_ik|² |d_k| (k ≤ i, L_ii = 1) against |A_ii|: it bounds row i of |L||D||Lᵀ|.
        for i in 0..m {
            let mut s = pivot_size[i];
            for k in 0..i {
                let x = a[i * m + k].norm1();
                for l in 0..LANES {
                    s[l] += x[l] * x[l] * pivot_size[k][l];
                }
            }
            let reference = if i < plain {
                &diagonal[i]
            } else {
                &pivot_size[i]
            };
            let limit = lanes(|l| COMPLIANCE_GROWTH_LIMIT * reference[l]);
            if !lanes_at_most(&s, &limit) {
                return false;
            }
        }
        true
    }

    /// Whether `a[l] ≤ b[l]` in every lane (NaN fails).
    fn lanes_at_most(a: &V, b: &V) -> bool {
        a.iter().zip(b).all(|(x, y)| x <= y)
    }

    /// The L D Lᵀ of every lane implementation the CPU has (masks instead of a branch per
    /// column, the growth test in registers) gives the reference's factors and declines the
    /// same lanes: random damped complex symmetric
    /// matrices (with and without bordered rows, whose growth is judged against their own
    /// pivot), one lane with a vanishing pivot, one whose factors grow past the limit. The
    /// factors are also checked against A itself (L D Lᵀ = A).
    #[test]
    fn vector_ldl_matches_the_reference_factors_and_declines_the_same_lanes() {
        use super::ldl_in_place_with;
        use crate::simd::for_each_lanes;
        use crate::solve::test_support::Lcg;
        let mut rng = Lcg(5);
        for (m, plain) in [(6, 6), (9, 9), (13, 9), (36, 36)] {
            for case in 0..4 {
                // Diagonally weighted, imaginary part positive definite-ish: no growth, except as
                // broken on purpose below.
                let mut a = vec![Cv::ZERO; m * m];
                for i in 0..m {
                    for j in 0..=i {
                        let (re, im): (V, V) = (
                            std::array::from_fn(|_| rng.range(-1.0, 1.0)),
                            std::array::from_fn(|_| rng.range(-0.3, 0.3)),
                        );
                        a[i * m + j] = Cv { re, im };
                    }
                    let d = &mut a[i * m + i];
                    for l in 0..LANES {
                        d.re[l] += if i < plain { 2.0 * m as f64 } else { -0.5 };
                        d.im[l] += 1.0;
                    }
                }
                let broken = match case {
                    1 => {
                        // Lane 3: the first pivot is zero.
                        a[0].re[3] = 0.0;
                        a[0].im[3] = 0.0;
                        Some(3)
                    }
                    2 => {
                        // Lane 5: a tiny first pivot, so that L's first column is huge.
                        a[0].re[5] = 1e-9;
                        a[0].im[5] = 0.0;
                        Some(5)
                    }
                    _ => None,
                };
                let a0 = a.clone();
                let scratch = || {
                    (
                        vec![Cv::ZERO; m],
                        vec![[0.0; LANES]; m],
                        vec![[0.0; LANES]; m],
                    )
                };
                let mut plain_a = a.clone();
                let (mut inv_p, mut size_p, mut diag_p) = scratch();
                let ok_plain =
                    ldl_reference(&mut plain_a, m, plain, &mut inv_p, &mut size_p, &mut diag_p);
                for_each_lanes!("compliance L D Lᵀ", |lanes_impl| {
                    let mut fast = a.clone();
                    let (mut inv_f, mut size_f, mut diag_f) = scratch();
                    let ok_fast = ldl_in_place_with(
                        lanes_impl,
                        &mut fast,
                        m,
                        plain,
                        &mut inv_f,
                        &mut size_f,
                        &mut diag_f,
                    );
                    assert_eq!(ok_fast, ok_plain, "m {m}, case {case}");
                    assert_eq!(
                        ok_fast,
                        broken.is_none(),
                        "m {m}, case {case}: the broken lane must be declined"
                    );
                    // Factors to compare only where the lanes were accepted.
                    if ok_fast {
                        for l in 0..LANES {
                            let at = |x: &Cv| C64::new(x.re[l], x.im[l]);
                            let lower = |f: &[Cv], i: usize, k: usize| {
                                if i == k {
                                    C64::new(1.0, 0.0)
                                } else {
                                    at(&f[i * m + k])
                                }
                            };
                            for i in 0..m {
                                for j in 0..=i {
                                    let (fi, pi) = (at(&fast[i * m + j]), at(&plain_a[i * m + j]));
                                    assert!(
                                        (fi - pi).norm() <= 1e-13 * (1.0 + pi.norm()),
                                        "m {m}, lane {l}: factor ({i}, {j}) {fi} against {pi}"
                                    );
                                    // (L D Lᵀ)_ij from the vector factors against the original A.
                                    let s: C64 = (0..=j)
                                        .map(|k| {
                                            lower(&fast, i, k) * lower(&fast, j, k) / at(&inv_f[k])
                                        })
                                        .sum();
                                    let want = at(&a0[i * m + j]);
                                    assert!(
                                        (s - want).norm() <= 1e-12 * (1.0 + want.norm()),
                                        "m {m}, lane {l}: (L D Lᵀ)({i}, {j}) {s} against {want}"
                                    );
                                }
                            }
                        }
                    }
                });
            }
        }
    }

    fn max_rel(a: &[C64], b: &[C64]) -> f64 {
        assert_eq!(a.len(), b.len());
        if b.is_empty() {
            return 0.0;
        }
        let scale = b.iter().map(|z| z.norm()).fold(0.0, f64::max);
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).norm())
            .fold(0.0, f64::max)
            / scale
    }

    fn both(
        problem: &crate::problem::Problem,
        input: &SweepInput<'_>,
    ) -> (SweepOutput, SweepOutput) {
        let fast =
            frequency_response_with(problem, input, Method::Exact, true, &Default::default())
                .unwrap();
        let general =
            frequency_response_with(problem, input, Method::Exact, false, &Default::default())
                .unwrap();
        (fast, general)
    }

    fn assert_same(fast: &SweepOutput, general: &SweepOutput, what: &str) {
        for (name, a, b) in [
            ("powertrain", &fast.powertrain, &general.powertrain),
            ("modal", &fast.modal, &general.modal),
            ("outputs", &fast.outputs, &general.outputs),
            ("forces", &fast.mount_forces, &general.mount_forces),
        ] {
            let e = max_rel(a, b);
            assert!(
                e < 1e-11,
                "{what}: {name} differs from the general form by {e:e}"
            );
        }
    }

    /// The compliance form gives the general (pivoted 6 + 3Nm) form's solution: with a chassis
    /// load, with several load cases, at and next to resonances, for 1 to 5 mounts.
    #[test]
    fn compliance_form_matches_general_form() {
        for (seed, mounts, zeta) in [(3, 1, 0.02), (4, 3, 0.02), (5, 3, 1e-4), (6, 5, 0.05)] {
            let (problem, props1) = random_problem(seed, 40, mounts, false, zeta);
            let mut freqs: Vec<f64> = (0..61).map(|i| 0.5 + 1.3 * i as f64).collect();
            freqs.push(problem.omega_modes[7] / (2.0 * std::f64::consts::PI));
            freqs.push(problem.omega_modes[20] / (2.0 * std::f64::consts::PI) * (1.0 + 1e-10));
            let f = freqs.len();
            let props: Vec<MountProperties> = (0..f).flat_map(|_| props1.iter().copied()).collect();
            let fp: Vec<C64> = (0..f)
                .flat_map(|_| [10.0, -3.0, 5.0, 220.0, 3.0, 1.0].map(|v| C64::new(v, 0.5 * v)))
                .collect();
            let fc: Vec<C64> = (0..f).map(|j| C64::new(100.0, j as f64)).collect();
            let input = SweepInput {
                frequencies_hz: &freqs,
                mount_properties: &props,
                powertrain_load: &fp,
                chassis_load: &fc,
                cases: 1,
                modal: true,
            };
            let (fast, general) = both(&problem, &input);
            assert_same(
                &fast,
                &general,
                &format!("{mounts} mounts, zeta {zeta}, chassis load"),
            );
            // A different sequence of operations ran (results agree to rounding, not bitwise).
            assert!(
                fast.modal.iter().zip(&general.modal).any(|(a, b)| a != b),
                "the compliance form did not run"
            );

            // Three powertrain load cases, no chassis load, with and without the modal coordinates.
            let unloaded = problem
                .with_rows(problem.phi_output.clone(), faer::Mat::zeros(0, 40))
                .unwrap();
            let fp3: Vec<C64> = (0..f * 18)
                .map(|i| C64::new((i % 7) as f64 - 3.0, (i % 5) as f64))
                .collect();
            for modal in [true, false] {
                let input = SweepInput {
                    frequencies_hz: &freqs,
                    mount_properties: &props,
                    powertrain_load: &fp3,
                    chassis_load: &[],
                    cases: 3,
                    modal,
                };
                let (fast, general) = both(&unloaded, &input);
                assert_same(
                    &fast,
                    &general,
                    &format!("{mounts} mounts, 3 cases, modal {modal}"),
                );
            }
        }
    }

    /// Modes near resonance kept as unknowns of the batched system (the bordered L D Lᵀ): the
    /// dense factorisation of eq. 25 gives the same response, undamped and lightly damped, on a
    /// fine grid, at exact resonances (Δ = 0) and next to them, with a chassis load, with three
    /// load cases, with and without q; and the bordered batches did run. Five modes of equal
    /// frequency (more than BORDER_MAX near resonance at once) take the scalar kernel, also
    /// exact.
    #[test]
    fn near_resonant_modes_solved_in_the_batch_match_the_dense_solution() {
        use crate::problem::{ModalDamping, Problem};
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let bordered = || pool.install(|| crate::solve::border::BORDERED.with(|b| b.get()));
        for (zeta, repeated) in [(0.0, false), (1e-4, false), (2e-3, false), (0.0, true)] {
            let (mut problem, props) = random_problem(41, 40, 3, false, zeta);
            if repeated {
                let w = problem.omega_modes[10];
                problem.omega_modes[10..15].iter_mut().for_each(|x| *x = w);
            }
            let hz = |k: usize| problem.omega_modes[k] / (2.0 * std::f64::consts::PI);
            let mut freqs: Vec<f64> = (0..1100).map(|i| 2.0 + 0.05 * i as f64).collect();
            for k in [0, 3, 10, 17, 39] {
                freqs.extend([hz(k), hz(k) * (1.0 + 1e-9), hz(k) * (1.0 - 1e-7)]);
            }
            let f = freqs.len();
            let ModalDamping::Diagonal(beta) = &problem.damping else {
                unreachable!()
            };
            let full = Problem {
                damping: ModalDamping::Full(faer::Mat::from_fn(40, 40, |i, j| {
                    if i == j { beta[i] } else { 0.0 }
                })),
                // The dense route, the reference.
                route_request: crate::problem::RouteRequest::Dense,
                ..problem.clone()
            };
            let fp: Vec<C64> = [10.0, -3.0, 5.0, 220.0, 3.0, 1.0]
                .map(|v| C64::new(v, 0.5 * v))
                .to_vec();
            let fc: Vec<C64> = (0..f).map(|j| C64::new(100.0, j as f64 * 0.1)).collect();
            let fp3: Vec<C64> = (0..18)
                .map(|i| C64::new((i % 7) as f64 - 3.0, (i % 5) as f64))
                .collect();
            let unloaded = problem
                .with_rows(problem.phi_output.clone(), faer::Mat::zeros(0, 40))
                .unwrap();
            let full_unloaded = full
                .with_rows(full.phi_output.clone(), faer::Mat::zeros(0, 40))
                .unwrap();
            let before = bordered();
            for modal in [true, false] {
                let loaded = SweepInput {
                    frequencies_hz: &freqs,
                    mount_properties: &props,
                    powertrain_load: &fp,
                    chassis_load: &fc,
                    cases: 1,
                    modal,
                };
                let three = SweepInput {
                    powertrain_load: &fp3,
                    chassis_load: &[],
                    cases: 3,
                    ..loaded
                };
                for (what, fast_problem, dense_problem, input) in [
                    ("chassis load", &problem, &full, loaded),
                    ("3 cases", &unloaded, &full_unloaded, three),
                ] {
                    let fast = pool
                        .install(|| {
                            frequency_response_with(
                                fast_problem,
                                &input,
                                Method::Exact,
                                true,
                                &Default::default(),
                            )
                        })
                        .unwrap();
                    let dense = frequency_response_with(
                        dense_problem,
                        &SweepInput {
                            modal: true,
                            ..input
                        },
                        Method::Exact,
                        true,
                        &Default::default(),
                    )
                    .unwrap();
                    let dense_modal = if modal {
                        dense.modal.clone()
                    } else {
                        Vec::new()
                    };
                    let dense = SweepOutput {
                        modal: dense_modal,
                        ..dense
                    };
                    let label =
                        format!("zeta {zeta}, repeated modes {repeated}, {what}, modal {modal}");
                    assert_same(&fast, &dense, &label);
                    // Frequency by frequency too: a resonance is a few rows of the sweep.
                    for (name, a, b, width) in [
                        ("modal", &fast.modal, &dense.modal, 40 * input.cases),
                        (
                            "forces",
                            &fast.mount_forces,
                            &dense.mount_forces,
                            9 * input.cases,
                        ),
                        (
                            "powertrain",
                            &fast.powertrain,
                            &dense.powertrain,
                            6 * input.cases,
                        ),
                    ] {
                        for (j, (x, y)) in a.chunks(width).zip(b.chunks(width)).enumerate() {
                            let e = max_rel(x, y);
                            assert!(
                                e < 1e-10,
                                "{label}: {name} at {} Hz differs by {e:e}",
                                freqs[j]
                            );
                        }
                    }
                }
            }
            assert!(
                bordered() > before,
                "zeta {zeta}: no batch was solved with bordered unknowns"
            );
        }
    }

    /// A mount with no stiffness along one axis has no compliance matrix: the batch goes to the
    /// general form, with the same result as forcing it there.
    #[test]
    fn mount_without_stiffness_along_an_axis_uses_the_general_form() {
        let (problem, mut props1) = random_problem(8, 30, 3, false, 0.02);
        props1[1].stiffness[2] = 0.0;
        props1[1].damping[2] = 0.0;
        let freqs: Vec<f64> = (0..37).map(|i| 1.0 + 1.7 * i as f64).collect();
        let f = freqs.len();
        let props: Vec<MountProperties> = (0..f).flat_map(|_| props1.iter().copied()).collect();
        let fp: Vec<C64> = (0..f)
            .flat_map(|_| [0.0, 0.0, 100.0, 220.0, 0.0, 0.0].map(|v| C64::new(v, 0.0)))
            .collect();
        let fc = vec![C64::new(0.0, 0.0); f];
        let input = SweepInput {
            frequencies_hz: &freqs,
            mount_properties: &props,
            powertrain_load: &fp,
            chassis_load: &fc,
            cases: 1,
            modal: true,
        };
        let (fast, general) = both(&problem, &input);
        assert_eq!(fast.modal, general.modal);
        assert_eq!(fast.mount_forces, general.mount_forces);
    }
}
