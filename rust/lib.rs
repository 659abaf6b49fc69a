//! Numerical core of `ptcoupling`: the coupling-matrix method for a rigid powertrain on
//! elastic mounts coupled to a flexible chassis known through its modal basis.
//!
//! Equation numbers refer to the source paper (cited in full in the README);
//! `docs/architecture.md` maps the modules and routes. The kernels know nothing of Python: the PyO3
//! bindings live in `python` behind the `python` cargo feature, so `cargo test` runs natively.
//!
//! Data flow: [`problem::Problem`] holds the frequency-independent inputs (powertrain, mounts,
//! the attachment/output/load rows of the modal basis, modal frequencies and damping);
//! [`sweep`] runs the frequency loop in parallel chunks and calls one of the [`solve`] kernels.

// `!(x > tol)` is meant: it is true for NaN too. Index loops mirror the equations' subscripts.
#![deny(unsafe_op_in_unsafe_fn)]
// The crate documents itself for its maintainers (`cargo doc --document-private-items`): module
// pages link to the private kernels they describe.
#![allow(rustdoc::private_intra_doc_links)]
#![allow(
    clippy::neg_cmp_op_on_partial_ord,
    clippy::needless_range_loop,
    clippy::too_many_arguments
)]

pub mod complex_modes;
pub mod condition;
pub mod coupling;
pub mod designs;
pub mod error;
pub mod linalg;
pub(crate) mod memory;
pub mod mount;
pub mod powertrain;
pub mod problem;
pub mod radius_sensitivity;
pub mod real;
pub mod sensitivity;
pub mod simd;
pub mod solve;
pub mod sweep;
pub mod tolerances;

#[cfg(feature = "python")]
mod python;

pub use error::{Error, Result};

/// Complex double, the same type as faer's `c64` and nalgebra's `Complex<f64>`.
pub type C64 = num_complex::Complex<f64>;
