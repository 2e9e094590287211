//! Baselines to measure the network against: the scaled mono prior and a classic plane sweep.
//!
//! Both produce a depth map per reference view that `adr-mvs eval` scores like a network
//! output. [`prior`] is what ADR-MVS starts from (Table I's "scaled mono depth"); [`sweep`] is
//! what a classic MVS pipeline gets from the same views with the predefined range only.

pub mod filter;
pub mod prior;
pub mod sweep;

use crate::dataset::RgbImage;

/// Luma in `[0, 1]` (BT.601 weights) of an RGB image, row-major.
pub fn to_gray(image: &RgbImage) -> Vec<f32> {
    image
        .data
        .chunks_exact(3)
        .map(|p| {
            (0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2])) / 255.0
        })
        .collect()
}
