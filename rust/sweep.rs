//! The frequency loop: chunks of consecutive frequencies across rayon's threads, each chunk
//! solved sequentially (one level of parallelism only), results written in place.

use rayon::prelude::*;

use crate::C64;
use crate::complex_modes;
use crate::error::{Error, Result, invalid};
use crate::problem::{ModalDamping, Problem, Route, SweepInput};
pub use crate::solve::Cancel;
use crate::solve::{ChunkOut, Method, batched, complex_route, compliance, dense, radius, series};
use std::mem::MaybeUninit;

/// Frequencies per chunk of the interface elimination: about eight chunks per thread (load
/// balance), whole SIMD batches, and at most 128 so that a chunk's outputs stay in cache.
fn interface_chunk(frequencies: usize) -> usize {
    let lanes = crate::solve::lanes::LANES;
    frequencies
        .div_ceil(8 * rayon::current_num_threads())
        .clamp(lanes, 128)
        .next_multiple_of(lanes)
}

/// The workspaces of one rayon job of a sweep, made on its first chunk. Both are handed to the
/// thread's next job when this one ends: the interface one for the thread's lifetime (see
/// `batched::Workspace::keep_for_next_job`), the dense one, O(n²), only until the sweep ends.
#[derive(Default)]
struct JobScratch {
    batched: Option<batched::Workspace>,
    dense: Option<dense::Workspace>,
    complex: Option<complex_route::Workspace>,
}

impl Drop for JobScratch {
    fn drop(&mut self) {
        if let Some(ws) = self.batched.take() {
            ws.keep_for_next_job();
        }
        if let Some(ws) = self.dense.take() {
            DENSE_SPARE.with(|spare| *spare.borrow_mut() = Some(ws));
        }
    }
}

thread_local! {
    /// The dense workspace of this thread's last job, for its next job of the same sweep: rayon
    /// runs a sweep as several jobs per thread, and each would otherwise make its own (6 + n)²
    /// system, several per thread and call.
    /// Emptied on every thread of the pool when a full-β sweep ends ([`release_dense_spares`]).
    static DENSE_SPARE: std::cell::RefCell<Option<dense::Workspace>> = const { std::cell::RefCell::new(None) };
}

/// This thread's spare dense workspace if it fits `problem` (another sweep running at the same
/// time may have left one of other sizes).
fn dense_spare(problem: &Problem, cases: usize) -> Option<dense::Workspace> {
    DENSE_SPARE.with(|spare| spare.borrow_mut().take_if(|ws| ws.fits(problem, cases)))
}

/// Frees the spare dense workspaces of every thread of the current pool, so that no O(n²)
/// memory outlives the sweep.
fn release_dense_spares() {
    rayon::broadcast(|_| DENSE_SPARE.with(|spare| drop(spare.borrow_mut().take())));
}

/// The response over a sweep, row-major with the frequency first.
#[derive(Debug, Clone, Default)]
pub struct SweepOutput {
    /// F × 6, Q^p.
    pub powertrain: Vec<C64>,
    /// F × n, q^c.
    pub modal: Vec<C64>,
    /// F × k, Φ_o q^c.
    pub outputs: Vec<C64>,
    /// F × Nm × 3, force of each mount on the chassis (global axes).
    pub mount_forces: Vec<C64>,
    /// F, Neumann series only (empty otherwise).
    pub converged: Vec<bool>,
    pub terms: Vec<u32>,
}

pub(crate) use crate::memory::check_output_size;

/// An output of `len` values left uninitialised here: each worker zeroes its chunk
/// ([`init_chunk`]) just before the kernels write it, while the chunk is in cache. (Allocated
/// zeroed, the allocator would memset the whole output up front whenever it recycles memory, and
/// the kernels' stores would then miss the cache.) An allocation that fails is an
/// [`Error::OutOfMemory`], not an abort.
fn uninit_output(len: usize) -> Result<Vec<MaybeUninit<C64>>> {
    let mut v = Vec::new();
    if v.try_reserve_exact(len).is_err() {
        let gib = len as f64 * std::mem::size_of::<C64>() as f64 / (1u64 << 30) as f64;
        return Err(Error::OutOfMemory {
            gib,
            what: "the memory the allocator could give",
        });
    }
    // SAFETY: MaybeUninit values need no initialisation, and the capacity is at least len.
    unsafe { v.set_len(len) };
    advise_huge_pages(v.as_ptr() as usize, std::mem::size_of_val(v.as_slice()));
    Ok(v)
}

/// Zeroes a chunk of an [`uninit_output`] and hands it out initialised.
fn init_chunk(part: &mut [MaybeUninit<C64>]) -> &mut [C64] {
    // SAFETY: all-zero bytes are a valid C64 (0 + 0j), so after write_bytes every element is
    // initialised and the slice may be viewed as C64 (same size and alignment).
    unsafe {
        std::ptr::write_bytes(part.as_mut_ptr(), 0, part.len());
        std::slice::from_raw_parts_mut(part.as_mut_ptr().cast::<C64>(), part.len())
    }
}

/// # Safety
/// Every element of `v` must have been initialised (by [`init_chunk`]).
unsafe fn assume_init(v: Vec<MaybeUninit<C64>>) -> Vec<C64> {
    let mut v = std::mem::ManuallyDrop::new(v);
    // SAFETY: MaybeUninit<C64> has C64's layout; the caller guarantees initialisation.
    unsafe { Vec::from_raw_parts(v.as_mut_ptr().cast::<C64>(), v.len(), v.capacity()) }
}

/// Asks Linux for transparent huge pages on the 2 MiB-aligned interior of an output of 2 MiB or
/// more (numpy does the same for its arrays above 4 MiB): the sweep then takes one page fault
/// per 2 MiB instead of one per 4 KiB when it first writes the output.
#[cfg_attr(not(target_os = "linux"), allow(unused_variables))]
fn advise_huge_pages(address: usize, bytes: usize) {
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        if bytes < HUGE {
            return;
        }
        let start = address.next_multiple_of(HUGE);
        let end = (address + bytes) / HUGE * HUGE;
        if end > start {
            // SAFETY: the range lies inside the allocation at `address`; madvise only changes how
            // the kernel backs those pages (an error leaves them as they were).
            unsafe { libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE) };
        }
    }
}

/// Splits `v` into consecutive pieces of `per_item * len` for the given chunk lengths.
fn split_chunks<'a, T>(mut v: &'a mut [T], lengths: &[usize], per_item: usize) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(lengths.len());
    for &len in lengths {
        let (head, tail) = std::mem::take(&mut v).split_at_mut(len * per_item);
        out.push(head);
        v = tail;
    }
    out
}

fn chunk_lengths(total: usize, chunk: usize) -> Vec<usize> {
    (0..total.div_ceil(chunk))
        .map(|c| chunk.min(total - c * chunk))
        .collect()
}

/// The coupled response at every frequency of `input` by `method`.
pub fn frequency_response(
    problem: &Problem,
    input: &SweepInput<'_>,
    method: Method,
) -> Result<SweepOutput> {
    frequency_response_with(
        problem,
        input,
        method,
        compliance::enabled(),
        &Cancel::default(),
    )
}

/// As [`frequency_response`], stopping early with [`Error::Cancelled`] once `cancel` is set.
pub fn frequency_response_cancellable(
    problem: &Problem,
    input: &SweepInput<'_>,
    method: Method,
    cancel: &Cancel,
) -> Result<SweepOutput> {
    frequency_response_with(problem, input, method, compliance::enabled(), cancel)
}

/// As [`frequency_response`], choosing whether the batched exact solve tries the compliance form
/// before the general one (both give the same solution; tests compare them).
pub(crate) fn frequency_response_with(
    problem: &Problem,
    input: &SweepInput<'_>,
    method: Method,
    try_compliance: bool,
    cancel: &Cancel,
) -> Result<SweepOutput> {
    problem.check_input(input)?;
    let full_damping = matches!(problem.damping, ModalDamping::Full(_));
    if method == Method::Diagonal && full_damping {
        return Err(invalid(
            "method: 'diagonal' needs a diagonal modal damping (a full damping_matrix was given)",
        ));
    }
    if input.cases > 1 && method != Method::Exact {
        return Err(invalid(
            "method: several load cases at once need the exact method",
        ));
    }
    if !input.modal && method != Method::Exact {
        return Err(invalid(
            "modal: only the exact method can skip the modal coordinates",
        ));
    }
    let f = input.len();
    let cases = input.cases;
    let (n, k, m) = (
        problem.n_modes() * cases,
        problem.n_outputs() * cases,
        problem.n_interface() * cases,
    );
    let series_method = matches!(method, Method::Neumann { .. });
    let route = problem.route_for(f * cases);
    let interface_path = method == Method::Exact && matches!(route, Route::Elimination);
    let dense_path = method == Method::Exact && matches!(route, Route::Dense);
    let complex = match route {
        Route::ComplexModes(modes) if method == Method::Exact => {
            let rows = complex_modes::Rows::new(&problem.phi_output, &problem.phi_load, &modes);
            Some((modes, rows))
        }
        _ => None,
    };
    let modal_len = if input.modal { n } else { 0 };
    // The dense route also holds a (6 + n)² system per thread.
    let size = 6 + problem.n_modes();
    let dense_systems = if dense_path {
        rayon::current_num_threads()
    } else {
        0
    };
    check_output_size(&[
        &[f, 6, cases],
        &[f, modal_len],
        &[f, k],
        &[f, m],
        &[dense_systems, size, size],
    ])?;
    let mut powertrain = uninit_output(f * 6 * cases)?;
    let mut modal = uninit_output(f * modal_len)?;
    let mut outputs = uninit_output(f * k)?;
    let mut mount_forces = uninit_output(f * m)?;
    let mut converged = vec![false; if series_method { f } else { 0 }];
    let mut terms = vec![0; if series_method { f } else { 0 }];
    let chunk = if interface_path {
        interface_chunk(f)
    } else {
        // A workspace per chunk: a few chunks per thread for balance.
        f.div_ceil(4 * rayon::current_num_threads()).clamp(1, 64)
    };
    let lengths = chunk_lengths(f, chunk);
    let per_series = usize::from(series_method);
    // Each chunk's parts of the outputs, still uninitialised: the worker zeroes them (init_chunk).
    type Parts<'a> = (
        usize,
        usize,
        [&'a mut [MaybeUninit<C64>]; 4],
        &'a mut [bool],
        &'a mut [u32],
    );
    let chunks: Vec<Parts<'_>> = split_chunks(&mut powertrain, &lengths, 6 * cases)
        .into_iter()
        .zip(split_chunks(
            &mut modal,
            &lengths,
            if input.modal { n } else { 0 },
        ))
        .zip(split_chunks(&mut outputs, &lengths, k))
        .zip(split_chunks(&mut mount_forces, &lengths, m))
        .zip(split_chunks(&mut converged, &lengths, per_series))
        .zip(split_chunks(&mut terms, &lengths, per_series))
        .zip(&lengths)
        .scan(
            0,
            |start, ((((((powertrain, modal), outputs), forces), converged), terms), &len)| {
                let parts = (
                    *start,
                    len,
                    [powertrain, modal, outputs, forces],
                    converged,
                    terms,
                );
                *start += len;
                Some(parts)
            },
        )
        .collect();
    let outcomes: Vec<Result<()>> = chunks
        .into_par_iter()
        // One workspace per rayon job, not per chunk: a chunk is a few batches, and the workspace
        // grows with n (the dense one holds a (6 + n)² system).
        .map_init(
            JobScratch::default,
            |JobScratch {
                 batched: batched_ws,
                 dense: dense_ws,
                 complex: complex_ws,
             },
             (start, len, [powertrain, modal, outputs, forces], converged, terms)| {
                // Zeroed even when cancelled: the outputs are dropped as initialised values.
                let (powertrain, modal, outputs, forces) = (
                    init_chunk(powertrain),
                    init_chunk(modal),
                    init_chunk(outputs),
                    init_chunk(forces),
                );
                if cancel.is_set() {
                    return Err(Error::Cancelled);
                }
                let mut chunk = ChunkOut {
                    start,
                    len,
                    powertrain,
                    modal,
                    outputs,
                    forces,
                    converged,
                    terms,
                    cancel,
                };
                if interface_path {
                    return batched::solve_chunk(
                        problem,
                        input,
                        &mut chunk,
                        try_compliance,
                        batched_ws,
                    );
                }
                if let Some((modes, rows)) = &complex {
                    let ws =
                        complex_ws.get_or_insert_with(|| complex_route::Workspace::new(problem));
                    return complex_route::solve_chunk(problem, modes, rows, input, &mut chunk, ws);
                }
                if dense_path {
                    if dense_ws.is_none() {
                        *dense_ws = dense_spare(problem, input.cases);
                    }
                    return dense::solve_chunk(problem, input, &mut chunk, dense_ws);
                }
                series::solve_chunk(problem, input, method, &mut chunk)
            },
        )
        .collect();
    if dense_path {
        release_dense_spares();
    }
    // The error of the lowest frequency that failed, whatever the thread order.
    outcomes.into_iter().collect::<Result<Vec<()>>>()?;
    // SAFETY: the chunks cover every output (chunk_lengths sums to f) and every chunk was
    // zeroed by its worker before any kernel ran (rayon runs every item of the iterator).
    unsafe {
        Ok(SweepOutput {
            powertrain: assume_init(powertrain),
            modal: assume_init(modal),
            outputs: assume_init(outputs),
            mount_forces: assume_init(mount_forces),
            converged,
            terms,
        })
    }
}

/// ρ(D) at every frequency of `input` (loads are not used), in parallel chunks; the routes are
/// those of [`radius`].
pub fn spectral_radius(problem: &Problem, input: &SweepInput<'_>) -> Result<Vec<f64>> {
    spectral_radius_cancellable(problem, input, &Cancel::default())
}

/// As [`spectral_radius`], stopping early with [`Error::Cancelled`] once `cancel` is set.
pub fn spectral_radius_cancellable(
    problem: &Problem,
    input: &SweepInput<'_>,
    cancel: &Cancel,
) -> Result<Vec<f64>> {
    problem.check_input(input)?;
    let f = input.len();
    let mut rho = vec![0.0; f];
    let full_damping = matches!(problem.damping, ModalDamping::Full(_));
    let chunk = if full_damping {
        f.div_ceil(4 * rayon::current_num_threads()).clamp(1, 64)
    } else {
        interface_chunk(f.max(1))
    };
    let outcomes: Vec<Result<()>> = rho
        .par_chunks_mut(chunk.max(1))
        .enumerate()
        .map(|(c, out)| {
            if cancel.is_set() {
                Err(Error::Cancelled)
            } else {
                radius::spectral_radius_chunk(problem, input, c * chunk, out, cancel)
            }
        })
        .collect();
    // The error of the lowest frequency that failed.
    outcomes.into_iter().collect::<Result<Vec<()>>>()?;
    Ok(rho)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problem::ModalDamping;
    use crate::solve::test_support::random_problem;

    fn sweep_input<'a>(
        freqs: &'a [f64],
        props: &'a [crate::mount::MountProperties],
        fp: &'a [C64],
        fc: &'a [C64],
    ) -> SweepInput<'a> {
        SweepInput {
            frequencies_hz: freqs,
            mount_properties: props,
            powertrain_load: fp,
            chassis_load: fc,
            cases: 1,
            modal: true,
        }
    }

    fn rel_err(a: &[C64], b: &[C64]) -> f64 {
        let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).norm_sqr()).sum();
        let den: f64 = b.iter().map(|y| y.norm_sqr()).sum();
        (num / den).sqrt()
    }

    /// A chassis basis without modes holds the mounts fixed: every form of the exact sweep gives
    /// the grounded powertrain's response `(K^p − ω² M^p)⁻¹ F^p` (the dense Z^p of
    /// `coupling::powertrain_impedance`), with one mount and with five (pair sums of 6 and 120
    /// columns, more than one register block of any lane implementation).
    #[test]
    fn a_basis_without_modes_gives_the_grounded_powertrain() {
        use crate::coupling::{MountBlocks, powertrain_impedance};
        for mounts in [1, 5] {
            let (problem, props) = random_problem(41, 0, mounts, false, 0.02);
            let freqs: Vec<f64> = (0..13).map(|i| 0.7 + 3.1 * i as f64).collect();
            let load = [
                C64::new(10.0, 1.0),
                C64::new(-3.0, 0.0),
                C64::new(5.0, 2.0),
                C64::new(220.0, 0.0),
                C64::new(3.0, -1.0),
                C64::new(1.0, 0.0),
            ];
            let fp: Vec<C64> = freqs.iter().flat_map(|_| load).collect();
            let fc = vec![C64::new(0.0, 0.0); freqs.len()];
            for try_compliance in [true, false] {
                let out = frequency_response_with(
                    &problem,
                    &sweep_input(&freqs, &props, &fp, &fc),
                    Method::Exact,
                    try_compliance,
                    &Cancel::default(),
                )
                .unwrap();
                let mut blocks = MountBlocks::new(mounts);
                for (j, &f) in freqs.iter().enumerate() {
                    let omega = 2.0 * std::f64::consts::PI * f;
                    blocks.evaluate(&problem, &props, omega);
                    let zp = powertrain_impedance(&blocks, &problem, omega, f).unwrap();
                    let want = zp * nalgebra::Vector6::from_column_slice(&load);
                    assert!(
                        rel_err(&out.powertrain[6 * j..6 * j + 6], want.as_slice()) < 1e-12,
                        "{mounts} mounts, {f} Hz"
                    );
                }
            }
        }
    }

    /// Mount properties given once per mount and a powertrain load given once (both
    /// frequency-independent) give the same sweep as the same values repeated at every frequency.
    #[test]
    fn constant_mount_properties_broadcast() {
        let (problem, props1) = random_problem(13, 20, 3, false, 0.02);
        let freqs: Vec<f64> = (0..29).map(|i| 0.5 + 1.9 * i as f64).collect();
        let f = freqs.len();
        let props: Vec<_> = (0..f).flat_map(|_| props1.iter().copied()).collect();
        let fp: Vec<C64> = (0..f)
            .flat_map(|_| [10.0, 0.0, 5.0, 220.0, 3.0, 1.0].map(|v| C64::new(v, 0.0)))
            .collect();
        let fc = vec![C64::new(100.0, 0.0); f];
        for method in [
            Method::Exact,
            Method::Neumann {
                order: Some(3),
                tolerance: 0.0,
                max_terms: 10,
            },
        ] {
            let repeated =
                frequency_response(&problem, &sweep_input(&freqs, &props, &fp, &fc), method)
                    .unwrap();
            let once =
                frequency_response(&problem, &sweep_input(&freqs, &props1, &fp, &fc), method)
                    .unwrap();
            assert_eq!(repeated.modal, once.modal);
            assert_eq!(repeated.mount_forces, once.mount_forces);
            // The powertrain load given once (6 values) too.
            let load_once = frequency_response(
                &problem,
                &sweep_input(&freqs, &props1, &fp[..6], &fc),
                method,
            )
            .unwrap();
            assert_eq!(repeated.modal, load_once.modal);
            assert_eq!(repeated.powertrain, load_once.powertrain);
        }
        let rho_repeated =
            spectral_radius(&problem, &sweep_input(&freqs, &props, &fp, &fc)).unwrap();
        let rho_once = spectral_radius(&problem, &sweep_input(&freqs, &props1, &fp, &fc)).unwrap();
        assert_eq!(rho_repeated, rho_once);
        // Neither F nor 1 sets per mount: refused.
        assert!(
            frequency_response(
                &problem,
                &sweep_input(&freqs, &props[..6], &fp, &fc),
                Method::Exact
            )
            .is_err()
        );
    }

    /// A thread's workspace, kept from one sweep for the next of the same sizes, carries nothing
    /// of the earlier problem: two problems of the same sizes (different shapes, frequencies,
    /// damping, mounts) solved in turn on one thread each equal the dense factorisation of eq. 25,
    /// through a resonance (the bordered form's kept buffers too), and only other sizes make a
    /// new workspace.
    #[test]
    fn kept_workspace_serves_the_next_problem_of_the_same_sizes() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let cases: Vec<_> = [(31, 0.02), (32, 1e-4)]
            .into_iter()
            .map(|(seed, zeta)| {
                let (problem, props) = random_problem(seed, 16, 3, false, zeta);
                let mut freqs: Vec<f64> = (0..45).map(|i| 0.5 + 1.7 * i as f64).collect();
                freqs.insert(9, problem.omega_modes[5] / (2.0 * std::f64::consts::PI));
                let ModalDamping::Diagonal(beta) = &problem.damping else {
                    unreachable!()
                };
                let full = Problem {
                    damping: ModalDamping::Full(faer::Mat::from_fn(16, 16, |i, j| {
                        if i == j { beta[i] } else { 0.0 }
                    })),
                    // The dense route, the reference.
                    route_request: crate::problem::RouteRequest::Dense,
                    ..problem.clone()
                };
                (problem, full, props, freqs)
            })
            .collect();
        let fp: Vec<C64> = [10.0, 0.0, 5.0, 220.0, 3.0, 1.0]
            .map(|v| C64::new(v, 0.0))
            .to_vec();
        let made = || pool.install(|| batched::MADE.with(|m| m.get()));
        let mut made_after_first = None;
        for round in 0..2 {
            for (problem, full, props, freqs) in &cases {
                let fc = vec![C64::new(100.0, 0.0); freqs.len()];
                let input = sweep_input(freqs, props, &fp, &fc);
                let fast = pool
                    .install(|| frequency_response(problem, &input, Method::Exact))
                    .unwrap();
                made_after_first.get_or_insert_with(made);
                let dense = frequency_response(full, &input, Method::Exact).unwrap();
                for (name, a, b) in [
                    ("modal", &fast.modal, &dense.modal),
                    ("outputs", &fast.outputs, &dense.outputs),
                    ("forces", &fast.mount_forces, &dense.mount_forces),
                ] {
                    let e = rel_err(a, b);
                    assert!(
                        e < 1e-11,
                        "round {round}: {name} differs from the dense solution by {e:e}"
                    );
                }
            }
        }
        assert_eq!(
            made(),
            made_after_first.unwrap(),
            "a sweep of the same sizes made a new workspace"
        );
        // Another number of load cases does not fit the kept workspace.
        let (problem, _, props, freqs) = &cases[0];
        let fp2 = vec![C64::new(1.0, 0.0); 12];
        let input = SweepInput {
            cases: 2,
            chassis_load: &[],
            ..sweep_input(freqs, props, &fp2, &[])
        };
        let unloaded = problem
            .with_rows(problem.phi_output.clone(), faer::Mat::zeros(0, 16))
            .unwrap();
        pool.install(|| frequency_response(&unloaded, &input, Method::Exact))
            .unwrap();
        assert!(made() > made_after_first.unwrap());
        // A workspace above the size kept (20 000 modes, 6 cases) is made for every sweep.
        let (big, props) = random_problem(33, 20_000, 3, false, 0.02);
        let big = big
            .with_rows(big.phi_output.clone(), faer::Mat::zeros(0, 20_000))
            .unwrap();
        let fp6 = vec![C64::new(1.0, 0.0); 36];
        let freqs = [10.0, 20.0];
        let input = SweepInput {
            cases: 6,
            chassis_load: &[],
            ..sweep_input(&freqs, &props, &fp6, &[])
        };
        pool.install(|| frequency_response(&big, &input, Method::Exact))
            .unwrap();
        let before = made();
        pool.install(|| frequency_response(&big, &input, Method::Exact))
            .unwrap();
        assert!(
            made() > before,
            "a workspace above KEPT_WORKSPACE_BYTES was kept"
        );
    }

    /// A full-β sweep makes one dense workspace per thread however many rayon jobs it runs (four
    /// chunks here), the next sweep of other sizes makes its own, none outlives a sweep, and the
    /// solutions still equal the interface elimination's.
    #[test]
    fn dense_workspace_serves_the_jobs_of_one_sweep_only() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let made = || pool.install(|| dense::MADE.with(|m| m.get()));
        let left = || {
            pool.install(|| {
                rayon::broadcast(|_| DENSE_SPARE.with(|spare| spare.borrow().is_some()))
            })
        };
        let fp: Vec<C64> = [10.0, 0.0, 5.0, 220.0, 3.0, 1.0]
            .map(|v| C64::new(v, 0.0))
            .to_vec();
        for (seed, n) in [(41, 12), (42, 12), (43, 17)] {
            let (problem, props) = random_problem(seed, n, 2, false, 0.01);
            let ModalDamping::Diagonal(beta) = &problem.damping else {
                unreachable!()
            };
            let full = Problem {
                damping: ModalDamping::Full(faer::Mat::from_fn(n, n, |i, j| {
                    if i == j { beta[i] } else { 0.0 }
                })),
                // The dense route, the reference.
                route_request: crate::problem::RouteRequest::Dense,
                ..problem.clone()
            };
            let freqs: Vec<f64> = (0..24).map(|i| 0.5 + 2.3 * i as f64).collect();
            let fc = vec![C64::new(100.0, 0.0); freqs.len()];
            let input = sweep_input(&freqs, &props, &fp, &fc);
            let before = made();
            let dense = pool
                .install(|| frequency_response(&full, &input, Method::Exact))
                .unwrap();
            assert_eq!(
                made() - before,
                1,
                "n {n}: dense workspaces made by one sweep on one thread"
            );
            assert!(
                left().iter().all(|&kept| !kept),
                "a dense workspace outlived the sweep"
            );
            let fast = frequency_response(&problem, &input, Method::Exact).unwrap();
            for (name, a, b) in [
                ("modal", &dense.modal, &fast.modal),
                ("outputs", &dense.outputs, &fast.outputs),
                ("forces", &dense.mount_forces, &fast.mount_forces),
            ] {
                let e = rel_err(a, b);
                assert!(
                    e < 1e-11,
                    "n {n}: {name} differs from the interface elimination by {e:e}"
                );
            }
        }
        // A spare of other sizes is not handed out.
        let (small, _) = random_problem(44, 12, 2, false, 0.01);
        let (other, _) = random_problem(45, 13, 2, false, 0.01);
        DENSE_SPARE.with(|spare| *spare.borrow_mut() = Some(dense::Workspace::new(&small, 1)));
        assert!(dense_spare(&other, 1).is_none() && dense_spare(&small, 2).is_none());
        assert!(dense_spare(&small, 1).is_some());
    }

    /// The interface elimination equals the dense factorisation of eq. 25, near resonance too.
    #[test]
    fn interface_elimination_matches_dense_solution() {
        for zeta in [0.02, 1e-4, 0.0] {
            let (problem, props1) = random_problem(11, 12, 3, false, zeta);
            let mut freqs: Vec<f64> = (0..40).map(|i| 0.5 + 2.0 * i as f64).collect();
            freqs.push(problem.omega_modes[4] / (2.0 * std::f64::consts::PI));
            freqs.push(problem.omega_modes[7] / (2.0 * std::f64::consts::PI) * (1.0 + 1e-9));
            let f = freqs.len();
            let props: Vec<_> = (0..f).flat_map(|_| props1.iter().copied()).collect();
            let fp: Vec<C64> = (0..f)
                .flat_map(|_| [10.0, 0.0, 5.0, 220.0, 3.0, 1.0].map(|v| C64::new(v, 0.0)))
                .collect();
            let fc = vec![C64::new(100.0, 0.0); f];
            let input = sweep_input(&freqs, &props, &fp, &fc);
            let fast = frequency_response(&problem, &input, Method::Exact).unwrap();
            let ModalDamping::Diagonal(beta) = &problem.damping else {
                unreachable!()
            };
            let full = Problem {
                damping: ModalDamping::Full(faer::Mat::from_fn(12, 12, |i, j| {
                    if i == j { beta[i] } else { 0.0 }
                })),
                // The dense route, the reference.
                route_request: crate::problem::RouteRequest::Dense,
                ..problem.clone()
            };
            let dense = frequency_response(&full, &input, Method::Exact).unwrap();
            // Outputs only: the receptance routes, batched and (next to the resonances) scalar.
            let outputs_only = frequency_response(
                &problem,
                &SweepInput {
                    modal: false,
                    ..input
                },
                Method::Exact,
            )
            .unwrap();
            for (name, a, b) in [
                ("powertrain", &fast.powertrain, &dense.powertrain),
                ("modal", &fast.modal, &dense.modal),
                ("outputs", &fast.outputs, &dense.outputs),
                ("forces", &fast.mount_forces, &dense.mount_forces),
                (
                    "outputs, modal = false",
                    &outputs_only.outputs,
                    &dense.outputs,
                ),
                (
                    "forces, modal = false",
                    &outputs_only.mount_forces,
                    &dense.mount_forces,
                ),
            ] {
                let e = rel_err(a, b);
                assert!(e < 1e-11, "zeta {zeta}: {name} differs by {e:e}");
            }
            // One output with the chassis load: the scalar kernel's receptance route with Φ_o Δ⁻¹ g.
            let one_output = problem
                .with_rows(
                    problem.phi_output.subrows(0, 1).to_owned(),
                    problem.phi_load.clone(),
                )
                .unwrap();
            let full_one = Problem {
                damping: full.damping.clone(),
                ..one_output.clone()
            };
            let dense1 = frequency_response(&full_one, &input, Method::Exact).unwrap();
            let r = frequency_response(
                &one_output,
                &SweepInput {
                    modal: false,
                    ..input
                },
                Method::Exact,
            )
            .unwrap();
            let e = rel_err(&r.outputs, &dense1.outputs);
            assert!(
                e < 1e-11,
                "zeta {zeta}, one output, modal = false: outputs differ by {e:e}"
            );
            // Six load cases without a chassis load, with and without q, against the dense path.
            let unloaded = problem
                .with_rows(problem.phi_output.clone(), faer::Mat::zeros(0, 12))
                .unwrap();
            let full_unloaded = Problem {
                damping: full.damping.clone(),
                ..unloaded.clone()
            };
            let fp6: Vec<C64> = (0..f * 36)
                .map(|i| C64::new((i % 7) as f64 - 3.0, (i % 5) as f64))
                .collect();
            let six = SweepInput {
                frequencies_hz: &freqs,
                mount_properties: &props,
                powertrain_load: &fp6,
                chassis_load: &[],
                cases: 6,
                modal: true,
            };
            let dense6 = frequency_response(&full_unloaded, &six, Method::Exact).unwrap();
            for modal in [true, false] {
                let r = frequency_response(&unloaded, &SweepInput { modal, ..six }, Method::Exact)
                    .unwrap();
                for (name, a, b) in [
                    ("powertrain", &r.powertrain, &dense6.powertrain),
                    ("outputs", &r.outputs, &dense6.outputs),
                    ("forces", &r.mount_forces, &dense6.mount_forces),
                ] {
                    let e = rel_err(a, b);
                    assert!(
                        e < 1e-11,
                        "zeta {zeta}, 6 cases, modal {modal}: {name} differs by {e:e}"
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod timing {
    use super::*;
    use crate::solve::test_support::random_problem;

    /// Not a test of speed (none is asserted): `cargo test --release timing -- --ignored --nocapture`
    /// prints the per-frequency cost of the interface elimination for profiling.
    #[test]
    #[ignore]
    fn interface_elimination_cost() {
        let (with_load, props1) = random_problem(5, 105, 3, false, 0.02);
        // As in benches/sweep.py: one output, no chassis load.
        let problem = with_load
            .with_rows(
                with_load.phi_output.subrows(0, 1).to_owned(),
                faer::Mat::zeros(0, 105),
            )
            .unwrap();
        let f = 20000;
        let freqs: Vec<f64> = (0..f).map(|i| 0.5 + 60.0 * i as f64 / f as f64).collect();
        // Frequency-independent mount properties, given once (as the Python layer passes them).
        let props = props1.clone();
        let fp: Vec<C64> = (0..f)
            .flat_map(|_| [0.0, 0.0, 0.0, 220.0, 0.0, 0.0].map(|v| C64::new(v, 0.0)))
            .collect();
        let input = SweepInput {
            frequencies_hz: &freqs,
            mount_properties: &props,
            powertrain_load: &fp,
            chassis_load: &[],
            cases: 1,
            modal: true,
        };
        let threads = rayon::current_num_threads();
        // Best of 10: the machine is shared.
        let best = |run: &dyn Fn() -> f64| (0..10).map(|_| run()).fold(f64::INFINITY, f64::min);
        let time = |run: &dyn Fn()| {
            let t = std::time::Instant::now();
            run();
            t.elapsed().as_secs_f64() / f as f64 * 1e6
        };
        let rho = best(&|| {
            time(&|| {
                drop(std::hint::black_box(
                    spectral_radius(&problem, &input).unwrap(),
                ))
            })
        });
        println!("rho: {rho:.3} us per frequency ({threads} threads)");
        for modal in [true, false] {
            let input = SweepInput { modal, ..input };
            let us = best(&|| {
                time(&|| {
                    drop(std::hint::black_box(
                        frequency_response(&problem, &input, Method::Exact).unwrap(),
                    ))
                })
            });
            println!(
                "exact, modal {modal}: {us:.3} us per frequency ({threads} threads), {:.0} frequencies/s",
                1e6 / us
            );
        }
    }
}
