//! The ADR-MVS network, layer by layer on the kernel's operators (docs/architecture.md).
//!
//! Binding a blob's tensors ([`ModelWeights`], the whole [`NetworkWeights`]), the FPN
//! half-resolution head ([`fpn`]), the per-stage depth range predictor ([`drp`]), the
//! candidates, warp + correlation, view weights and fused cost ([`cost`]), the NCA U-Net
//! ([`unet`]), the mono prior and the stage cascade ([`stages`]), the refinement ([`ndr`])
//! the whole network on one small image ([`forward`]), the tile geometry: a grid of
//! half-resolution cores with halos and, per source view, the window its candidates can
//! project into ([`tile`]), one tile of a whole scene run in a fixed arena ([`tiled`]), and
//! the FPN features of whole views computed once for all tiles ([`feature_store`]).
//! Looping over the tiles and stitching the cores is the driver's job (host-sim `run`).
//!
//! Every function takes channel-first `(C, h, w)` slices with their size, an [`Arena`] for
//! its scratch and a caller output slice; a tile is a smaller image with its K shifted.
//!
//! [`Arena`]: crate::arena::Arena

pub mod blend;
pub mod cost;
pub mod drp;
pub mod feature_store;
pub mod forward;
pub mod fpn;
pub mod ndr;
pub mod stages;
pub mod tile;
pub mod tiled;
pub mod unet;
pub mod weights;

pub use weights::{
    DpmWeights, DrpWeights, FpnWeights, Layer, MfeWeights, ModelWeights, NdrWeights,
    NetworkWeights, NormParams, UnetWeights, ViewWeightWeights,
};
