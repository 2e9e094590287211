//! ADR-MVS edge inference kernel.
//!
//! `#![no_std]`, no `alloc`: every byte the kernel touches comes from slices the caller passes
//! in, chiefly one arena (see [`arena`]) whose size is known before the first run. Weights come
//! from a validated, in-place parsed blob (see [`blob`]) in f32, f16 or int8.
//!
//! Module map:
//! - [`arena`]: the caller's byte arena, typed aligned sub-allocation, memory plans.
//! - [`weights`]: precision-agnostic weight views.
//! - [`blob`]: the versioned weight-blob format, parsed and validated once.
//! - [`ops`]: reference operators the network is built from.
//! - [`geometry`]: cameras, projection, homographies, depth-to-normal.
//! - [`math`]: no_std elementary functions with measured accuracy.
//! - [`simd`]: instruction-set variants of the hot loops and the choice between them.
//! - [`profile`]: block and MAC hooks for a profiler (on bare metal with the `profile` feature).
//! - [`probe`]: named intermediates handed to a host tool (with `std`).
//! - [`error`]: the error types.
#![cfg_attr(not(test), no_std)]
#![deny(missing_docs)]
// `unsafe` lives in `simd::x86` and `simd::neon` alone (entering target-feature code).
#![deny(unsafe_code)]

#[cfg(feature = "std")]
extern crate std;

// Declared first so its macros are in scope in every module below.
#[macro_use]
mod fmt;

pub mod arena;
pub mod blob;
pub mod error;
pub mod geometry;
pub mod math;
pub mod net;
pub mod ops;
pub mod probe;
pub mod profile;
pub mod simd;
pub mod weights;

pub use error::{Error, Result};

/// Version of this kernel crate.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// Names of the operators the kernel implements, for tools that list them.
pub const OPERATORS: &[&str] = ops::OPERATORS;
