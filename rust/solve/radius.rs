//! ρ(D), the spectral radius of the coupling matrix: where each route lives and which runs.
//!
//! Every route forms the 6 × 6 product AB and takes `ρ(D) = sqrt(ρ(AB))`
//! ([`crate::coupling::spectral_radius_of_product`], the one implementation of that formula; the
//! nonzero eigenvalues of D are ±sqrt(λ(AB)) since D² = diag(AB, BA)). [`spectral_radius_chunk`]
//! routes each chunk of frequencies:
//!
//! - β diagonal: the batched route below, eight frequencies at a time through the interface
//!   receptance H (this module);
//! - β diagonal, a lane with more modes near resonance than the bordered form holds, or a batch
//!   with a negligible pivot: the scalar route, one frequency at a time through the same
//!   interface system with those modes as unknowns (`scalar::spectral_radius_at`);
//! - β full: the series route, one frequency at a time with Z^c applied through the chassis's
//!   complex modes, or by a dense factorisation where they are refused or a pole is near jω
//!   (`series::spectral_radius_chunk`);
//! - for inspection at one frequency, `coupling::coupling_matrices` forms Z^p, Z^c, A and B
//!   densely (the reference of the tests).
//!
//! The batched route, for `LANES` frequencies at once (β diagonal), forms neither Z^c, A nor B.
//!
//! With `H = Φ_a Δ⁻¹ Φ_aᵀ` and `W = K̂^cc`, Woodbury gives `Φ_a Z^c Φ_aᵀ = (I + H W)⁻¹ H`, so
//!
//! ```text
//! AB = Z^p K̂^pc Φ_a Z^c Φ_aᵀ K̂^cp = (K^p − ω² M^p)⁻¹ K̂^pc (I + H W)⁻¹ (H K̂^cp)
//! ```
//! needs only the 3Nm × 3Nm receptance H (the pair sums of the exact kernel), one 3Nm × 3Nm
//! solve with 6 right-hand sides and one 6 × 6 solve with 6, lane-wise in SIMD registers; then
//! the eigenvalues of each lane's 6 × 6 AB on the stack ([`crate::linalg::small_eigenvalues`]).
//! The blocks are those of the exact kernel's interface system
//! `[[K^p − ω² M^p, −K̂^pc], [−H K̂^cp, I + H K̂^cc]]`, assembled by the same code.
//!
//! Modes near resonance in a lane (where Δ⁻¹ would lose digits), up to
//! `BORDER_MAX` per lane, stay unknowns of the 3Nm solve,
//! as in the scalar route: with H_R the receptance of the other modes and Φ_S their shapes,
//!
//! ```text
//! [ I + H_R K̂^cc   −Φ_S ] [ Y ]   [ H_R K̂^cp  ]
//! [ Φ_Sᵀ K̂^cc      Δ_S  ] [ s ] = [ Φ_Sᵀ K̂^cp ]
//! ```
//! (s = Δ_S⁻¹ Φ_Sᵀ (K̂^cp − K̂^cc Y), never formed). A lane with more such modes, or a batch with
//! a negligible pivot, goes to the scalar route of `scalar::spectral_radius_at`, which keeps
//! them as unknowns too (exact there as well) or names the frequency.

use nalgebra::Matrix6;

use crate::coupling::spectral_radius_of_product;
use crate::error::{Error, Result};
use crate::problem::{ModalDamping, Problem, SweepInput};
use crate::simd::dispatch;
use crate::solve::border::{BORDER_MAX, Border, border_modes};
use crate::solve::general::assemble_system;
use crate::solve::lane_chassis::{pair_sums, resonant_lanes};
use crate::solve::lane_lu::{LuScratch, lu_solve};
use crate::solve::lane_mounts::{LaneMounts, mount_blocks};
use crate::solve::lanes::{Cv, LANES, V, lanes};
use crate::solve::scalar;
use crate::tolerances::{
    GIVENS_SAFE_RANGE, QR_DEFLATION, QR_EXCEPTIONAL_SHIFT, QR_SWEEPS_PER_ORDER,
};

/// Buffers reused across the batches of a chunk.
struct Workspace {
    mounts: LaneMounts,
    inv: Vec<Cv>,
    h: Vec<Cv>,
    /// The (6 + 3Nm)² interface system.
    system: Vec<Cv>,
    /// `I + H W` (3Nm × 3Nm) and `H K̂^cp` (3Nm × 6), then `(I + H W)⁻¹ H K̂^cp`; with bordered
    /// modes, the (3Nm + S)² system of the module doc and its 6 right-hand sides.
    interface: Vec<Cv>,
    rhs: Vec<Cv>,
    /// The modes near resonance of the batch, kept as unknowns, and a slot's shapes Φ_a[·, k]
    /// per lane (3Nm).
    border: Border,
    border_shape: Vec<V>,
    /// `K^p − ω² M^p` and `K̂^pc (…)`, then AB (6 × 6 each).
    powertrain: Vec<Cv>,
    product: Vec<Cv>,
    lu: LuScratch,
}

#[cfg(test)]
thread_local! {
    /// Frequencies this thread's batched ρ left to the scalar route (tests check the count).
    static SCALAR_LANES: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// ρ(D) at frequencies `start .. start + out.len()` of the sweep into `out`, by the route the
/// module doc gives.
pub fn spectral_radius_chunk(
    problem: &Problem,
    input: &SweepInput<'_>,
    start: usize,
    out: &mut [f64],
    cancel: &crate::solve::Cancel,
) -> Result<()> {
    match &problem.damping {
        ModalDamping::Diagonal(beta) => batched_chunk(problem, beta, input, start, out),
        ModalDamping::Full(_) => {
            crate::solve::series::spectral_radius_chunk(problem, input, start, out, cancel)
        }
    }
}

dispatch!(fn batched_chunk(problem: &Problem, beta: &[f64], input: &SweepInput<'_>, start: usize, out: &mut [f64]) -> Result<()> => chunk_body);

/// The batched route at frequencies `start .. start + out.len()` into `out`.
#[inline(always)]
fn chunk_body(
    problem: &Problem,
    beta: &[f64],
    input: &SweepInput<'_>,
    start: usize,
    out: &mut [f64],
) -> Result<()> {
    let (n, m) = (problem.n_modes(), problem.n_interface());
    let size = 6 + m;
    let mut ws = Workspace {
        mounts: LaneMounts::new(problem.n_mounts()),
        inv: vec![Cv::ZERO; n],
        h: vec![Cv::ZERO; problem.pairs.stride],
        system: vec![Cv::ZERO; size * size],
        interface: vec![Cv::ZERO; (m + BORDER_MAX) * (m + BORDER_MAX)],
        rhs: vec![Cv::ZERO; (m + BORDER_MAX) * 6],
        border: Border::default(),
        border_shape: vec![[0.0; LANES]; m],
        powertrain: vec![Cv::ZERO; 36],
        product: vec![Cv::ZERO; 36],
        lu: LuScratch::new(size.max(m + BORDER_MAX)),
    };
    // The scalar route's buffers, made on first need.
    let mut scalar: Option<scalar::Workspace> = None;
    let mut first = 0;
    while first < out.len() {
        let count = LANES.min(out.len() - first);
        let batch = &mut out[first..first + count];
        // The lanes the batch could not take (all of them, or those with a mode near resonance)
        // go to the scalar route one by one.
        let scalar_lanes = radius_batch(problem, beta, input, start + first, batch, &mut ws)?
            .unwrap_or([true; LANES]);
        for (l, rho) in batch.iter_mut().enumerate() {
            if scalar_lanes[l] {
                #[cfg(test)]
                SCALAR_LANES.with(|c| c.set(c.get() + 1));
                let sws = scalar.get_or_insert_with(|| scalar::Workspace::new(problem));
                *rho = scalar::spectral_radius_at(problem, beta, input, start + first + l, sws)?;
            }
        }
        first += count;
    }
    Ok(())
}

/// ρ(D) at frequencies `first .. first + out.len()` (≤ LANES; spare lanes repeat the last).
/// `Ok(None)`, with nothing written, when the batch needs the scalar route; `Ok(Some(mask))`
/// when every lane but those of `mask` (a mode near resonance there) is written: those lanes
/// ran with another lane's frequency and are left to the scalar route.
#[inline(always)]
fn radius_batch(
    problem: &Problem,
    beta: &[f64],
    input: &SweepInput<'_>,
    first: usize,
    out: &mut [f64],
    ws: &mut Workspace,
) -> Result<Option<[bool; LANES]>> {
    let count = out.len();
    let m = problem.n_interface();
    let size = 6 + m;
    let mut indices: [usize; LANES] = std::array::from_fn(|l| first + l.min(count - 1));
    let mut omega = lanes(|l| input.omega(indices[l]));
    let mut mount_scale = mount_blocks(problem, input, &|l| indices[l], &omega, &mut ws.mounts);
    let mut resonant = resonant_lanes(problem, beta, &omega, &mount_scale, &mut ws.inv);
    // Spare lanes repeat the last frequency: they never need the scalar route themselves.
    for r in resonant.iter_mut().skip(count) {
        *r = false;
    }
    let any_resonant = resonant.iter().any(|&r| r);
    ws.border.count = 0;
    if any_resonant
        && border_modes(
            problem,
            beta,
            &omega,
            &mount_scale,
            &mut ws.inv,
            &mut ws.border,
        )
    {
        // Every lane runs, the modes near resonance as unknowns (their Δ⁻¹ is now 0 in ws.inv).
        resonant = [false; LANES];
        #[cfg(test)]
        crate::solve::border::BORDERED.with(|b| b.set(b.get() + 1));
    } else if any_resonant {
        // Resonant lanes borrow a clean lane's frequency, the batch runs, the scalar route
        // takes them afterwards.
        let Some(clean) = (0..count).find(|&l| !resonant[l]) else {
            return Ok(None);
        };
        for l in 0..LANES {
            if resonant[l] || l >= count {
                indices[l] = indices[clean];
            }
        }
        omega = lanes(|l| input.omega(indices[l]));
        mount_scale = mount_blocks(problem, input, &|l| indices[l], &omega, &mut ws.mounts);
        if resonant_lanes(problem, beta, &omega, &mount_scale, &mut ws.inv)
            .iter()
            .any(|&r| r)
        {
            return Ok(None);
        }
    }
    pair_sums(problem, &ws.inv, &mut ws.h);
    let w2 = lanes(|l| omega[l] * omega[l]);
    assemble_system(problem, &w2, &ws.h, &ws.mounts, &mut ws.system);
    let s = &ws.system;
    // (I + H W) Y = H K̂^cp: the lower blocks of the system (the lower-left one is −H K̂^cp),
    // bordered by the modes near resonance.
    let bordered = ws.border.count;
    let mm = m + bordered;
    for r in 0..m {
        for c in 0..m {
            ws.interface[r * mm + c] = s[(6 + r) * size + 6 + c];
        }
        for c in 0..6 {
            ws.rhs[r * 6 + c] = s[(6 + r) * size + c].neg();
        }
    }
    if bordered > 0 {
        border_rows(
            problem,
            &ws.mounts,
            &ws.border,
            &mut ws.border_shape,
            &mut ws.interface,
            &mut ws.rhs,
        );
    }
    if !lu_solve(&mut ws.interface, &mut ws.rhs, mm, 6, &mut ws.lu) {
        return Ok(None);
    }
    // (K^p − ω² M^p) AB = K̂^pc Y, the upper blocks (the upper-right one is −K̂^pc).
    for r in 0..6 {
        for c in 0..6 {
            ws.powertrain[r * 6 + c] = s[r * size + c];
            let mut x = Cv::ZERO;
            for j in 0..m {
                x.fms(s[r * size + 6 + j], ws.rhs[j * 6 + c]);
            }
            ws.product[r * 6 + c] = x;
        }
    }
    if !lu_solve(&mut ws.powertrain, &mut ws.product, 6, 6, &mut ws.lu) {
        return Ok(None);
    }
    // ρ(AB) per lane, AB scaled to a unit largest entry (keeps the QR iteration's squares away
    // from overflow and underflow); a non-finite AB or a stalled iteration takes the scalar route.
    let mut amax: V = [0.0; LANES];
    let mut finite = true;
    for z in &ws.product {
        let m2 = norm_sqr(*z);
        for l in 0..LANES {
            finite &= m2[l].is_finite();
            amax[l] = if m2[l] > amax[l] { m2[l] } else { amax[l] };
        }
    }
    if !finite {
        return Ok(None);
    }
    let amax = lanes(|l| amax[l].sqrt());
    let inv_amax = lanes(|l| if amax[l] > 0.0 { 1.0 / amax[l] } else { 0.0 });
    let mut ab: [[Cv; 6]; 6] =
        std::array::from_fn(|r| std::array::from_fn(|c| scale(ws.product[r * 6 + c], inv_amax)));
    match lane_spectral_radius(&mut ab) {
        Some(rho_ab) => {
            for (l, rho) in out.iter_mut().enumerate() {
                if !resonant[l] {
                    *rho = (rho_ab[l] * amax[l]).sqrt();
                }
            }
        }
        None => {
            for (l, rho) in out.iter_mut().enumerate() {
                if resonant[l] {
                    continue;
                }
                let ab = Matrix6::from_fn(|r, c| ws.product[r * 6 + c].lane(l));
                match spectral_radius_of_product(&ab, input.frequencies_hz[indices[l]]) {
                    Ok(v) if v.is_finite() => *rho = v,
                    Ok(_) | Err(Error::NonFinite { .. }) => return Ok(None),
                    Err(e) => return Err(e),
                }
            }
        }
    }
    Ok(Some(resonant))
}

/// The border of the 3Nm solve (module doc), in `interface` ((3Nm + S)², row-major, the 3Nm × 3Nm
/// block already there) and `rhs` (rows 3Nm.., 6 columns): the columns −Φ_S, and the rows
/// [Φ_Sᵀ K̂^cc | Δ_S] with right-hand sides Φ_Sᵀ K̂^cp. A slot without a mode in some lane has
/// zero shapes and Δ = −1 there: a decoupled unknown that solves to 0. `shape` is 3Nm scratch.
fn border_rows(
    problem: &Problem,
    mounts: &LaneMounts,
    border: &Border,
    shape: &mut [V],
    interface: &mut [Cv],
    rhs: &mut [Cv],
) {
    let (n, m, count) = (problem.n_modes(), problem.n_interface(), border.count);
    let mm = m + count;
    for j in 0..count {
        for (a, phi) in shape.iter_mut().enumerate() {
            *phi = border.per_lane(j, |k, _| problem.phi_attach_rows[a * n + k]);
        }
        for (a, phi) in shape.iter().enumerate() {
            interface[a * mm + m + j] = Cv {
                re: lanes(|l| -phi[l]),
                im: [0.0; LANES],
            };
        }
        let row = m + j;
        // K̂^cc is block diagonal (k_i per mount); (K̂^cp)[3i + d, c] = (T_iᵀ k_i)[c, d].
        for (i, k) in mounts.kk.iter().enumerate() {
            for d in 0..3 {
                let mut v = Cv::ZERO;
                for e in 0..3 {
                    v.fma(
                        Cv {
                            re: shape[3 * i + e],
                            im: [0.0; LANES],
                        },
                        k[e][d],
                    );
                }
                interface[row * mm + 3 * i + d] = v;
            }
        }
        for c in 0..6 {
            let mut v = Cv::ZERO;
            for (i, kpc) in mounts.kpc.iter().enumerate() {
                for d in 0..3 {
                    v.fma(
                        Cv {
                            re: shape[3 * i + d],
                            im: [0.0; LANES],
                        },
                        kpc[c][d],
                    );
                }
            }
            rhs[row * 6 + c] = v;
        }
        for c in 0..count {
            interface[row * mm + m + c] = if c == j { border.delta[j] } else { Cv::ZERO };
        }
    }
}

#[inline(always)]
fn add(a: Cv, b: Cv) -> Cv {
    Cv {
        re: lanes(|l| a.re[l] + b.re[l]),
        im: lanes(|l| a.im[l] + b.im[l]),
    }
}

#[inline(always)]
fn sub(a: Cv, b: Cv) -> Cv {
    Cv {
        re: lanes(|l| a.re[l] - b.re[l]),
        im: lanes(|l| a.im[l] - b.im[l]),
    }
}

#[inline(always)]
fn scale(a: Cv, x: V) -> Cv {
    Cv {
        re: lanes(|l| a.re[l] * x[l]),
        im: lanes(|l| a.im[l] * x[l]),
    }
}

#[inline(always)]
fn conj(a: Cv) -> Cv {
    Cv {
        re: a.re,
        im: lanes(|l| -a.im[l]),
    }
}

#[inline(always)]
fn norm_sqr(a: Cv) -> V {
    lanes(|l| a.re[l] * a.re[l] + a.im[l] * a.im[l])
}

#[inline(always)]
fn select_v(mask: &[bool; LANES], a: V, b: V) -> V {
    lanes(|l| if mask[l] { a[l] } else { b[l] })
}

/// Principal square root, lane-wise, without trigonometry.
#[inline(always)]
fn csqrt(z: Cv) -> Cv {
    let r = lanes(|l| (z.re[l] * z.re[l] + z.im[l] * z.im[l]).sqrt());
    let t = lanes(|l| (0.5 * (z.re[l].abs() + r[l])).sqrt());
    // One division for both parts (t > 0 whenever r > 0).
    let half_inv = lanes(|l| 0.5 / t[l]);
    Cv {
        re: lanes(|l| {
            if r[l] == 0.0 {
                0.0
            } else if z.re[l] >= 0.0 {
                t[l]
            } else {
                z.im[l].abs() * half_inv[l]
            }
        }),
        im: lanes(|l| {
            if r[l] == 0.0 {
                0.0
            } else if z.re[l] >= 0.0 {
                z.im[l] * half_inv[l]
            } else {
                t[l].copysign(z.im[l])
            }
        }),
    }
}

/// Is the subdiagonal `h[k][k−1]` negligible against its diagonal neighbours (per lane)?
#[inline(always)]
fn negligible<const N: usize>(h: &[[Cv; N]; N], k: usize) -> [bool; LANES] {
    let (sub, a, b) = (
        h[k][k - 1].norm1(),
        h[k - 1][k - 1].norm1(),
        h[k][k].norm1(),
    );
    // The matrices are scaled to a unit largest entry: 1 stands in for a zero neighbourhood.
    std::array::from_fn(|l| {
        let s = a[l] + b[l];
        sub[l] <= QR_DEFLATION * if s == 0.0 { 1.0 } else { s }
    })
}

/// `max |λ|` of each lane's N × N matrix (row-major, scaled to a unit largest entry): the
/// algorithm of [`crate::linalg::small_eigenvalues`] (Householder to Hessenberg, single-shift
/// complex QR with zlahqr's shifts) run on all lanes at once. The active block ends at a row
/// common to all lanes, which deflates when every lane's subdiagonal there is negligible (a
/// converged lane keeps iterating harmlessly); a lane whose subdiagonal is negligible higher up
/// restarts the bulge chase there with the shift, as a split into two blocks would. `None` if
/// the iteration stalls or meets NaN.
#[inline(always)]
fn lane_spectral_radius<const N: usize>(h: &mut [[Cv; N]; N]) -> Option<V> {
    assert!(N >= 2);
    for k in 0..N - 2 {
        let mut alpha2: V = [0.0; LANES];
        for r in k + 1..N {
            let m = norm_sqr(h[r][k]);
            alpha2 = lanes(|l| alpha2[l] + m[l]);
        }
        let alpha = lanes(|l| alpha2[l].sqrt());
        let x0 = h[k + 1][k];
        let x0n = lanes(|l| (x0.re[l] * x0.re[l] + x0.im[l] * x0.im[l]).sqrt());
        let phase = Cv {
            re: lanes(|l| if x0n[l] > 0.0 { x0.re[l] / x0n[l] } else { 1.0 }),
            im: lanes(|l| if x0n[l] > 0.0 { x0.im[l] / x0n[l] } else { 0.0 }),
        };
        let mut v = [Cv::ZERO; N];
        for r in k + 1..N {
            v[r] = h[r][k];
        }
        v[k + 1] = add(v[k + 1], scale(phase, alpha));
        let mut vv: V = [0.0; LANES];
        for r in k + 1..N {
            let m = norm_sqr(v[r]);
            vv = lanes(|l| vv[l] + m[l]);
        }
        let tau = lanes(|l| if vv[l] > 0.0 { 2.0 / vv[l] } else { 0.0 });
        for c in k..N {
            let mut s = Cv::ZERO;
            for r in k + 1..N {
                s.fma(conj(v[r]), h[r][c]);
            }
            let s = scale(s, tau);
            for r in k + 1..N {
                h[r][c].fms(v[r], s);
            }
        }
        for row in h.iter_mut() {
            let mut s = Cv::ZERO;
            for c in k + 1..N {
                s.fma(row[c], v[c]);
            }
            let s = scale(s, tau);
            for c in k + 1..N {
                row[c].fms(s, conj(v[c]));
            }
        }
        for r in k + 2..N {
            h[r][k] = Cv::ZERO;
        }
    }
    let mut rho2: V = [0.0; LANES];
    let mut hi = N - 1;
    let mut its = 0;
    while hi > 1 {
        if negligible(h, hi).iter().all(|&d| d) {
            let m = norm_sqr(h[hi][hi]);
            rho2 = lanes(|l| if m[l] > rho2[l] { m[l] } else { rho2[l] });
            hi -= 1;
            its = 0;
            continue;
        }
        its += 1;
        if its > QR_SWEEPS_PER_ORDER * N.max(10) || h[hi][hi - 1].norm1().iter().any(|v| v.is_nan())
        {
            return None;
        }
        let t = h[hi][hi];
        let shift = if its % 10 == 0 {
            Cv {
                re: lanes(|l| t.re[l] + QR_EXCEPTIONAL_SHIFT * h[hi][hi - 1].re[l].abs()),
                im: t.im,
            }
        } else {
            // The eigenvalue of the trailing 2×2 nearer h[hi][hi] (zlahqr's formula).
            let u = csqrt(h[hi - 1][hi]).mul(csqrt(h[hi][hi - 1]));
            let su = u.norm1();
            let x = scale(sub(h[hi - 1][hi - 1], t), [0.5; LANES]);
            let sx = x.norm1();
            let s = lanes(|l| if su[l] > sx[l] { su[l] } else { sx[l] });
            let inv_s = lanes(|l| if s[l] > 0.0 { 1.0 / s[l] } else { 0.0 });
            let (xs, us) = (scale(x, inv_s), scale(u, inv_s));
            let mut y = scale(csqrt(add(xs.mul(xs), us.mul(us))), s);
            let flip: [bool; LANES] =
                std::array::from_fn(|l| sx[l] > 0.0 && x.re[l] * y.re[l] + x.im[l] * y.im[l] < 0.0);
            y = Cv::select(&flip, y.neg(), y);
            let wilkinson = sub(t, u.mul(u.mul(add(x, y).inv())));
            let trivial = su.map(|v| v == 0.0);
            Cv::select(&trivial, t, wilkinson)
        };
        for k in 0..hi {
            let restart: [bool; LANES] = if k == 0 {
                [true; LANES]
            } else {
                negligible(h, k)
            };
            let (x, y) = if k == 0 {
                (sub(h[0][0], shift), h[1][0])
            } else {
                (
                    Cv::select(&restart, sub(h[k][k], shift), h[k][k - 1]),
                    Cv::select(&restart, h[k + 1][k], h[k + 1][k - 1]),
                )
            };
            let (x2, y2) = (norm_sqr(x), norm_sqr(y));
            let r2 = lanes(|l| x2[l] + y2[l]);
            // c real, s complex with [c s; −s̄ c] [x; y] = [r; 0]; the identity when x = y = 0.
            // With t = 1/(|x| |r|): c = |x|² t, s = x ȳ t, one square root and one division
            // (the sqrt and four divisions of c = |x|/|r|, x/|x|, 1/|r| dominated the sweep).
            // Tiny or huge |x|² (where |x|² |r|² would leave the range) take the long form.
            let (c, s) = if x2.iter().all(|&v| v > GIVENS_SAFE_RANGE)
                && r2.iter().all(|&v| v < 1.0 / GIVENS_SAFE_RANGE)
            {
                let t = lanes(|l| 1.0 / (x2[l] * r2[l]).sqrt());
                (lanes(|l| x2[l] * t[l]), scale(x.mul(conj(y)), t))
            } else {
                let xn = lanes(|l| x2[l].sqrt());
                let rn = lanes(|l| r2[l].sqrt());
                let c = lanes(|l| if r2[l] == 0.0 { 1.0 } else { xn[l] / rn[l] });
                let phase = Cv {
                    re: lanes(|l| if xn[l] > 0.0 { x.re[l] / xn[l] } else { 1.0 }),
                    im: lanes(|l| if xn[l] > 0.0 { x.im[l] / xn[l] } else { 0.0 }),
                };
                let sn = phase.mul(conj(y));
                let inv_rn = lanes(|l| if r2[l] == 0.0 { 0.0 } else { 1.0 / rn[l] });
                (c, scale(sn, inv_rn))
            };
            if k > 0 {
                let new_sub = add(scale(x, c), s.mul(y));
                h[k][k - 1] = Cv::select(&restart, Cv::ZERO, new_sub);
                h[k + 1][k - 1] = Cv::ZERO;
            }
            let sc = conj(s);
            for j in k..=hi {
                let (u, v) = (h[k][j], h[k + 1][j]);
                let mut top = scale(u, c);
                top.fma(s, v);
                let mut bottom = scale(v, c);
                bottom.fms(sc, u);
                h[k][j] = top;
                h[k + 1][j] = bottom;
            }
            for i in 0..=(k + 2).min(hi) {
                let (u, v) = (h[i][k], h[i][k + 1]);
                let mut left = scale(u, c);
                left.fma(sc, v);
                let mut right = scale(v, c);
                right.fms(s, u);
                h[i][k] = left;
                h[i][k + 1] = right;
            }
        }
    }
    // The leading 2×2 in closed form: λ = mean ± sqrt(x² + bc); |λ|² of both.
    let (a, b, c, d) = (h[0][0], h[0][1], h[1][0], h[1][1]);
    let mean = scale(add(a, d), [0.5; LANES]);
    let x = scale(sub(a, d), [0.5; LANES]);
    let root = csqrt(add(x.mul(x), b.mul(c)));
    let (p, m) = (norm_sqr(add(mean, root)), norm_sqr(sub(mean, root)));
    let big = select_v(&std::array::from_fn(|l| p[l] >= m[l]), p, m);
    let rho2 = lanes(|l| if big[l] > rho2[l] { big[l] } else { rho2[l] });
    if rho2.iter().all(|v| v.is_finite()) {
        Some(lanes(|l| rho2[l].sqrt()))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coupling::coupling_matrices;
    use crate::solve::test_support::random_problem;

    /// The batched ρ equals the dense route (Z^c by LU, A and B formed, AB's eigenvalues), near
    /// resonance too (those batches take the scalar route), for 1, 3 and 5 mounts.
    #[test]
    fn batched_radius_matches_dense_coupling_matrices() {
        for (mounts, zeta) in [(1, 0.02), (3, 0.02), (3, 1e-4), (5, 0.0)] {
            let (problem, props1) = random_problem(17, 23, mounts, false, zeta);
            let mut freqs: Vec<f64> = (0..37).map(|i| 0.5 + 1.6 * i as f64).collect();
            freqs.push(problem.omega_modes[4] / (2.0 * std::f64::consts::PI));
            let f = freqs.len();
            let props: Vec<_> = (0..f).flat_map(|_| props1.iter().copied()).collect();
            let fp = vec![crate::C64::default(); 6 * f];
            let input = SweepInput {
                frequencies_hz: &freqs,
                mount_properties: &props,
                powertrain_load: &fp,
                chassis_load: &[],
                cases: 1,
                modal: true,
            };
            let mut got = vec![0.0; f];
            spectral_radius_chunk(&problem, &input, 0, &mut got, &Default::default()).unwrap();
            let ModalDamping::Diagonal(beta) = &problem.damping else {
                unreachable!()
            };
            let mut ws = scalar::Workspace::new(&problem);
            for (j, &fr) in freqs.iter().enumerate() {
                let want = coupling_matrices(&problem, &props1, fr)
                    .unwrap()
                    .spectral_radius;
                assert!(
                    (got[j] - want).abs() <= 1e-10 * want,
                    "{mounts} mounts, zeta {zeta}, {fr} Hz: {} vs {want}",
                    got[j]
                );
                // The scalar route (taken by batches near resonance) agrees at every frequency.
                let scalar =
                    scalar::spectral_radius_at(&problem, beta, &input, j, &mut ws).unwrap();
                assert!(
                    (scalar - want).abs() <= 1e-10 * want,
                    "scalar route, {mounts} mounts, {fr} Hz: {scalar} vs {want}"
                );
            }
        }
    }
    /// Modes near resonance stay unknowns of the batched solve: on fine grids around modes of an
    /// undamped and a lightly damped chassis (exact resonances, 1e-9 and 1e-7 away) the batched
    /// ρ equals the dense route's frequency by frequency and no frequency goes to the scalar
    /// route; five modes at one frequency (more than the border takes) do, and agree too.
    #[test]
    fn near_resonant_modes_bordered_in_the_batched_radius_match_the_dense_route() {
        for (mounts, zeta, clustered) in [
            (3, 0.0, false),
            (3, 1e-4, false),
            (5, 2e-3, false),
            (3, 0.0, true),
        ] {
            let (mut problem, props1) = random_problem(29, 31, mounts, false, zeta);
            if clustered {
                let w = problem.omega_modes[10];
                problem.omega_modes[10..15].iter_mut().for_each(|x| *x = w);
            }
            let mut freqs = Vec::new();
            for k in [3, 10, 20, 30] {
                let fk = problem.omega_modes[k] / (2.0 * std::f64::consts::PI);
                for rel in [-1e-3, -1e-5, -1e-7, -1e-9, 0.0, 1e-9, 1e-7, 1e-5, 1e-3] {
                    freqs.push(fk * (1.0 + rel));
                }
            }
            let f = freqs.len();
            let props: Vec<_> = (0..f).flat_map(|_| props1.iter().copied()).collect();
            let fp = vec![crate::C64::default(); 6 * f];
            let input = SweepInput {
                frequencies_hz: &freqs,
                mount_properties: &props,
                powertrain_load: &fp,
                chassis_load: &[],
                cases: 1,
                modal: true,
            };
            let mut got = vec![0.0; f];
            let bordered = crate::solve::border::BORDERED.with(|b| b.get());
            let scalar = SCALAR_LANES.with(|c| c.get());
            spectral_radius_chunk(&problem, &input, 0, &mut got, &Default::default()).unwrap();
            let bordered = crate::solve::border::BORDERED.with(|b| b.get()) - bordered;
            let scalar = SCALAR_LANES.with(|c| c.get()) - scalar;
            for (j, &fr) in freqs.iter().enumerate() {
                let want = coupling_matrices(&problem, &props1, fr)
                    .unwrap()
                    .spectral_radius;
                assert!(
                    (got[j] - want).abs() <= 1e-10 * want,
                    "{mounts} mounts, zeta {zeta}, {fr} Hz: {} vs {want}",
                    got[j]
                );
            }
            assert!(bordered > 0, "zeta {zeta}: no bordered batch ran");
            if clustered {
                assert!(
                    scalar > 0,
                    "five modes at one frequency: expected the scalar route"
                );
            } else {
                assert_eq!(
                    scalar, 0,
                    "zeta {zeta}: frequencies left to the scalar route"
                );
            }
        }
    }

    /// The lane-parallel QR gives the spectral radius of the scalar one on every lane, for random
    /// matrices and for lanes whose Hessenberg form splits (block diagonal, triangular, zero).
    #[test]
    fn lane_spectral_radius_matches_scalar_eigenvalues() {
        let mut rng = crate::solve::test_support::Lcg(5);
        for trial in 0..100 {
            let mut mats: Vec<[[crate::C64; 6]; 6]> = (0..LANES)
                .map(|_| {
                    std::array::from_fn(|_| {
                        std::array::from_fn(|_| {
                            crate::C64::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0))
                        })
                    })
                })
                .collect();
            // Structured lanes: 3+3 block diagonal, upper triangular, diagonal, zero.
            for r in 0..6 {
                for c in 0..6 {
                    if (r < 3) != (c < 3) {
                        mats[1][r][c] = crate::C64::default();
                    }
                    if r > c {
                        mats[2][r][c] = crate::C64::default();
                    }
                    if r != c {
                        mats[3][r][c] = crate::C64::default();
                    }
                    mats[4][r][c] = crate::C64::default();
                }
            }
            if trial % 2 == 1 {
                mats[5] = mats[5].map(|row| row.map(|z| z * 1e-6));
                mats[5][0][0] = crate::C64::new(1.0, 0.0);
            }
            let mut h: [[Cv; 6]; 6] =
                std::array::from_fn(|r| std::array::from_fn(|c| Cv::from_fn(|l| mats[l][r][c])));
            let got = lane_spectral_radius(&mut h).expect("converges");
            for l in 0..LANES {
                let want = crate::linalg::small_eigenvalues(mats[l])
                    .unwrap()
                    .iter()
                    .map(|z| z.norm())
                    .fold(0.0, f64::max);
                assert!(
                    (got[l] - want).abs() <= 1e-13 * want.max(1e-300),
                    "trial {trial} lane {l}: {} vs {want}",
                    got[l]
                );
            }
        }
    }
}
