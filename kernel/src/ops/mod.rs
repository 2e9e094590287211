//! Reference operators. Tensors are dense, row-major, channel-first slices (`C x H x W`,
//! `C x D x H x W`); shapes travel as values next to the slices; outputs are caller slices.

pub mod activation;
pub mod attention;
pub mod conv2d;
pub mod conv3d;
pub mod interp;
pub mod linear;
pub mod norm;
pub mod resize;
pub mod sample;
pub mod shuffle;
pub mod softmax;

/// Operator names, as listed by `adr-mvs ops`.
pub const OPERATORS: &[&str] = &[];
