//! The ADR-MVS network, layer by layer on the kernel's operators (docs/architecture.md).
//!
//! Done so far: binding a blob's tensors ([`ModelWeights`]), the FPN half-resolution head
//! ([`fpn`]), the per-stage depth range predictor ([`drp`]) and the candidates, warp +
//! correlation, view weights and fused cost ([`cost`]). The NCA U-Net, the read-out chaining
//! of stages, NDR, tiling and the memory plan come later.
//!
//! Every function takes channel-first `(C, h, w)` slices with their size, an [`Arena`] for
//! its scratch and a caller output slice; a tile is a smaller image with its K shifted.
//!
//! [`Arena`]: crate::arena::Arena

pub mod cost;
pub mod drp;
pub mod fpn;
pub mod ndr;
pub mod stages;
pub mod unet;
pub mod weights;

pub use weights::{
    DpmWeights, DrpWeights, FpnWeights, Layer, MfeWeights, ModelWeights, NdrWeights,
    NetworkWeights, NormParams, UnetWeights, ViewWeightWeights,
};
