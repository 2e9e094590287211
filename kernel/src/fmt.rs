//! Logging shim: the only place that names `defmt`.
//!
//! With the `defmt` feature the macros forward to defmt; without it they type-check their
//! arguments and compile to nothing, so the kernel never needs a formatter or a heap.
#![allow(unused_macros)]

#[cfg(feature = "defmt")]
macro_rules! trace { ($($t:tt)*) => { ::defmt::trace!($($t)*) }; }
#[cfg(feature = "defmt")]
macro_rules! debug { ($($t:tt)*) => { ::defmt::debug!($($t)*) }; }
#[cfg(feature = "defmt")]
macro_rules! warn { ($($t:tt)*) => { ::defmt::warn!($($t)*) }; }

#[cfg(not(feature = "defmt"))]
macro_rules! trace { ($($t:tt)*) => {{ let _ = || { let _ = ($($t)*); }; }}; }
#[cfg(not(feature = "defmt"))]
macro_rules! debug { ($($t:tt)*) => {{ let _ = || { let _ = ($($t)*); }; }}; }
#[cfg(not(feature = "defmt"))]
macro_rules! warn { ($($t:tt)*) => {{ let _ = || { let _ = ($($t)*); }; }}; }
