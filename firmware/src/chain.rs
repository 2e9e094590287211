//! A fixed chain of the kernel's operators with weights from a blob, run out of the arena: the
//! board side of `build/chain.rs` (which documents the chain and computes the expectations).
//!
//! [`PLAN`] is the chain's exact arena use, a `const` so `main` can size the static arena
//! from it; [`run`] takes its buffers in the same order and scopes, so `Arena::check(&PLAN)`
//! up front guarantees that no allocation inside fails.

use crate::cases::{
    CHAIN_C1 as C1, CHAIN_C2 as C2, CHAIN_CH_IN as CH_IN, CHAIN_D as D, CHAIN_DX, CHAIN_DY,
    CHAIN_H as H, CHAIN_H2 as H2, CHAIN_HYPOTHESES, CHAIN_NORMAL_K, CHAIN_W as W, CHAIN_W2 as W2,
};
use adr_mvs_kernel::arena::{Arena, ArenaPlan};
use adr_mvs_kernel::blob::{Blob, Tensor};
use adr_mvs_kernel::error::Error;
use adr_mvs_kernel::geometry::{depth_to_normal, Intrinsics, NormalOrientation};
use adr_mvs_kernel::ops::activation::relu_inplace;
use adr_mvs_kernel::ops::conv2d::{conv2d, Conv2dParams};
use adr_mvs_kernel::ops::conv3d::{conv3d, Conv3dParams};
use adr_mvs_kernel::ops::sample::{sample_bilinear_grid, MapDims};
use adr_mvs_kernel::ops::softmax::{depth_regression, softmax_depth, Hypotheses};
use adr_mvs_kernel::weights::{DType, Weights};

/// Pixels of the half-size maps (the cost volume's `N`).
const N: usize = H2 * W2;

const CONV1: Conv2dParams = Conv2dParams::new(CH_IN, C1, H, W, 3, 1, 1);
const CONV2: Conv2dParams = Conv2dParams::new(C1, C2, H, W, 5, 2, 2);
const COST: Conv3dParams = Conv3dParams::depth3(C2, 1, D, H2, W2);

/// The chain's arena use, in [`run`]'s order: the input, conv2's map and the warped volume
/// live for the whole run; conv1's map and the sampling coordinates live in scopes.
pub const PLAN: ArenaPlan = {
    let outer = ArenaPlan::new()
        .with::<f32>(CH_IN * H * W)
        .with::<f32>(C2 * N);
    let features = outer.child().with::<f32>(C1 * H * W);
    let outer = outer.join(features).with::<f32>(C2 * D * N);
    let coordinates = outer.child().with::<f32>(D * N).with::<f32>(D * N);
    outer
        .join(coordinates)
        .with::<f32>(D * N) // logits
        .with::<f32>(D * N) // probabilities
        .with::<f32>(N) // depth
        .with::<f32>(3 * N) // normals
};

/// A stage of the chain whose output [`run`] hands to its probe.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// conv2d 3x3 (3 -> 8) then ReLU, `8 x 12 x 10`.
    Conv1Relu,
    /// conv2d 5x5 stride 2 (8 -> 8), `8 x 6 x 5`.
    Conv2,
    /// Bilinear samples of conv2's map at fractional offsets, `8 x D x 6 x 5`.
    Warped,
    /// conv3d (3,1,1) of the correlation cost, `D x 30`.
    Logits,
    /// Softmax over depth, `D x 30`.
    Prob,
    /// Regressed depth, `6 x 5`.
    Depth,
    /// Camera-facing normals, `3 x 6 x 5`.
    Normals,
}

impl Stage {
    /// What the stage computes, for report lines.
    pub const fn describe(self) -> &'static str {
        match self {
            Stage::Conv1Relu => "conv2d 3x3 3->8 + relu, 8x12x10",
            Stage::Conv2 => "conv2d 5x5 stride 2 8->8, 8x6x5",
            Stage::Warped => "sample_bilinear_grid at fractional offsets, 8x6x6x5",
            Stage::Logits => "conv3d (3,1,1) 8->1 of the correlation cost, 6x30",
            Stage::Prob => "softmax over depth, 6x30",
            Stage::Depth => "depth regression, 6x5",
            Stage::Normals => "depth to normal, 3x6x5",
        }
    }
}

/// The chain's tensors, looked up by name in a parsed blob.
#[derive(Debug, Clone, Copy)]
pub struct ChainWeights<'a> {
    conv1: Weights<'a>,
    conv1_bias: &'a [f32],
    conv2: Weights<'a>,
    conv2_bias: &'a [f32],
    cost: Weights<'a>,
    cost_bias: &'a [f32],
    /// Storage precision of the three weight tensors.
    pub dtype: DType,
}

/// Tensor `name` with exactly `shape`, else `InvalidParameter` naming it.
fn tensor<'a>(blob: &Blob<'a>, name: &'static str, shape: &[usize]) -> Result<Tensor<'a>, Error> {
    blob.tensor(name)
        .filter(|t| t.shape() == shape)
        .ok_or(Error::InvalidParameter { what: name })
}

/// An f32 bias of `len` values (biases are f32 in every blob).
fn bias<'a>(blob: &Blob<'a>, name: &'static str, len: usize) -> Result<&'a [f32], Error> {
    let t = tensor(blob, name, &[len])?;
    if t.dtype() != DType::F32 {
        return Err(Error::InvalidParameter { what: name });
    }
    // Data offsets are 16-aligned from a 16-aligned blob, so the cast succeeds after `parse`.
    bytemuck::try_cast_slice(t.data_bytes()).map_err(|_| Error::InvalidParameter { what: name })
}

impl<'a> ChainWeights<'a> {
    /// Bind the chain's six tensors; `InvalidParameter { what: <tensor name> }` if one is
    /// missing, has another shape, or (for the weights) the three dtypes differ.
    pub fn from_blob(blob: &Blob<'a>) -> Result<Self, Error> {
        let conv1 = tensor(blob, "conv1.weight", &[C1, CH_IN, 3, 3])?;
        let conv2 = tensor(blob, "conv2.weight", &[C2, C1, 5, 5])?;
        let cost = tensor(blob, "cost.weight", &[1, C2, 3, 1, 1])?;
        if conv2.dtype() != conv1.dtype() || cost.dtype() != conv1.dtype() {
            return Err(Error::InvalidParameter {
                what: "chain weights of mixed dtypes",
            });
        }
        Ok(ChainWeights {
            conv1: conv1.weights(),
            conv1_bias: bias(blob, "conv1.bias", C1)?,
            conv2: conv2.weights(),
            conv2_bias: bias(blob, "conv2.bias", C2)?,
            cost: cost.weights(),
            cost_bias: bias(blob, "cost.bias", 1)?,
            dtype: conv1.dtype(),
        })
    }
}

/// Run the chain on `input` (`3 x 12 x 10`), handing each stage's output to `probe`.
///
/// # Errors
/// `ArenaTooSmall` from the first allocation that does not fit (none if `arena.check(&PLAN)`
/// passed), or any operator's error.
pub fn run(
    arena: &mut Arena<'_>,
    weights: &ChainWeights<'_>,
    input: &[f32],
    mut probe: impl FnMut(Stage, &[f32]),
) -> Result<(), Error> {
    let x = arena.alloc_copy(input)?;
    let f2 = arena.alloc::<f32>(C2 * N)?;
    {
        let mut scope = arena.scope();
        let f1 = scope.alloc::<f32>(C1 * H * W)?;
        conv2d(CONV1, x, weights.conv1, Some(weights.conv1_bias), f1)?;
        relu_inplace(f1);
        probe(Stage::Conv1Relu, f1);
        conv2d(CONV2, f1, weights.conv2, Some(weights.conv2_bias), f2)?;
        probe(Stage::Conv2, f2);
    }

    // Warped volume (C, D, H, W): the grid's points are ordered (d, y, x), so the sampler's
    // (C, points) output is already the volume's layout.
    let volume = arena.alloc::<f32>(C2 * D * N)?;
    {
        let mut scope = arena.scope();
        let xs = scope.alloc::<f32>(D * N)?;
        let ys = scope.alloc::<f32>(D * N)?;
        for d in 0..D {
            for y in 0..H2 {
                for x in 0..W2 {
                    // d < D, y < H2, x < W2: inside the D * N buffers.
                    xs[d * N + y * W2 + x] = x as f32 + CHAIN_DX[d];
                    ys[d * N + y * W2 + x] = y as f32 + CHAIN_DY[d];
                }
            }
        }
        sample_bilinear_grid(f2, MapDims::new(C2, H2, W2), xs, ys, volume)?;
    }
    probe(Stage::Warped, volume);

    // Correlation with the unwarped features, in place.
    for (channel, features) in volume.chunks_exact_mut(D * N).zip(f2.chunks_exact(N)) {
        for slice in channel.chunks_exact_mut(N) {
            for (v, f) in slice.iter_mut().zip(features) {
                *v *= f;
            }
        }
    }

    let logits = arena.alloc::<f32>(D * N)?;
    conv3d(COST, volume, weights.cost, Some(weights.cost_bias), logits)?;
    probe(Stage::Logits, logits);
    let prob = arena.alloc::<f32>(D * N)?;
    softmax_depth(logits, D, N, prob)?;
    probe(Stage::Prob, prob);
    let depth = arena.alloc::<f32>(N)?;
    depth_regression(prob, D, N, Hypotheses::Shared(&CHAIN_HYPOTHESES), depth)?;
    probe(Stage::Depth, depth);
    let normals = arena.alloc::<f32>(3 * N)?;
    let [fx, fy, cx, cy] = CHAIN_NORMAL_K;
    let k = Intrinsics::new(fx, fy, cx, cy)?;
    depth_to_normal(depth, H2, W2, &k, NormalOrientation::TowardCamera, normals)?;
    probe(Stage::Normals, normals);
    Ok(())
}
