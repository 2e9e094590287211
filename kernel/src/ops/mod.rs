//! Reference operators. Tensors are dense, row-major, channel-first slices (`C x H x W`,
//! `C x D x H x W`); shapes travel as values next to the slices; outputs are caller slices.

pub mod activation;
pub mod attention;
pub mod conv2d;
pub mod conv3d;
pub mod interp;
pub mod linear;
pub mod nca;
pub mod norm;
pub mod resize;
pub mod sample;
pub mod shuffle;
pub mod softmax;
pub mod volume;

use crate::error::{Error, Result, ShapeError};

// Shape checks shared by every operator's validation.

/// Product of `factors`, or `Overflow`.
pub(crate) fn checked_product(factors: &[usize]) -> Result<usize> {
    factors
        .iter()
        .try_fold(1usize, |acc, &f| acc.checked_mul(f))
        .ok_or(Error::Shape(ShapeError::Overflow))
}

/// `LengthMismatch` unless `got == expected`.
pub(crate) fn check_len(
    what: &'static str,
    got: usize,
    expected: usize,
) -> core::result::Result<(), ShapeError> {
    if got == expected {
        Ok(())
    } else {
        Err(ShapeError::LengthMismatch {
            what,
            got,
            expected,
        })
    }
}

/// Operator names, as listed by `adr-mvs ops`, with the function that implements each.
pub const OPERATORS: &[&str] = &[
    "conv2d",           // conv2d::conv2d (fast) / conv2d::conv2d_reference
    "conv3d",           // conv3d::conv3d, kernels (1,1,1) and (3,1,1)
    "pixel_shuffle",    // shuffle::pixel_shuffle, 2-D and per depth slice
    "resize_nearest",   // resize::resize_nearest
    "resize_bilinear",  // resize::resize_bilinear, align_corners false / true
    "sample_bilinear",  // sample::sample_bilinear{,_grid}, zeros padding
    "sample_trilinear", // sample::sample_trilinear{,_grid}, zeros padding
    "interp_depth",     // interp::interp_depth{,_strided}, zero outside
    "relu",             // activation::*
    "sigmoid",
    "softplus",
    "tanh",
    "gelu",
    "layer_norm",         // norm::layer_norm
    "linear",             // linear::linear, per-pixel
    "channel_attention",  // attention::channel_attention, per-pixel C x C
    "softmax_depth",      // softmax::softmax_depth
    "depth_regression",   // softmax::depth_regression
    "confidence",         // softmax::confidence, max prob or 4-neighbour sum
    "softmax_regression", // softmax::softmax_regression, fused
    "homography",         // geometry::PairHomography
    "depth_to_normal",    // geometry::depth_to_normal
    "nca",                // nca::nca, NCA / GCA U-Net layer (gather + (3,1,1) conv fused)
];
