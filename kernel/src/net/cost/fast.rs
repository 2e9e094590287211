//! The view-weight net's fast path: the same `1 -> 16 -> 8 -> 1` per-sample net as the
//! reference in `cost.rs`, on blocks of [`LANES`] pixels held in registers.
//!
//! The reference runs each layer over a whole depth slice (`16 n` and `8 n` hidden values
//! that leave the cache at tile sizes); here one block of pixels goes through all three
//! layers and every candidate before the next block starts, with the dequantised weights
//! (161 floats) on the stack. Sums keep the reference's order (bias first, then input
//! channels ascending), so each logit is the reference's to the bit on the non-FMA
//! variants. The one change: the maximum over depth is taken on the logits and the sigmoid
//! applied once per pixel; the sigmoid is monotone, so the weight is the reference's up to
//! the rounding of the two formulas (one ulp at most).

use super::VIEW_WEIGHT_CHANNELS;
use crate::error::Result;
use crate::net::weights::ViewWeightWeights;
use crate::ops::activation::relu;
use crate::simd::{run_task, Isa, VectorTask, Vectors};

/// Pixels per block (one AVX register of `f32`).
const LANES: usize = 8;
const C0: usize = VIEW_WEIGHT_CHANNELS[0];
const C1: usize = VIEW_WEIGHT_CHANNELS[1];

/// The net's weights, dequantised.
struct Dense {
    w0: [f32; C0],
    b0: [f32; C0],
    /// `[C1][C0]`, output-channel major as in the blob.
    w1: [[f32; C0]; C1],
    b1: [f32; C1],
    w2: [f32; C1],
    b2: f32,
}

impl Dense {
    fn new(w: &ViewWeightWeights<'_>) -> Result<Self> {
        let [l0, l1, l2] = &w.convs;
        let mut d = Dense {
            w0: [0.0; C0],
            b0: [0.0; C0],
            w1: [[0.0; C0]; C1],
            b1: [0.0; C1],
            w2: [0.0; C1],
            b2: 0.0,
        };
        l0.weights.dequantize_into(0, &mut d.w0)?;
        for (o, row) in d.w1.iter_mut().enumerate() {
            l1.weights.dequantize_into(o * C0, row)?;
        }
        l2.weights.dequantize_into(0, &mut d.w2)?;
        let bias = |b: Option<&[f32]>, dst: &mut [f32]| {
            if let Some(b) = b {
                for (d, &v) in dst.iter_mut().zip(b) {
                    *d = v;
                }
            }
        };
        bias(l0.bias, &mut d.b0);
        bias(l1.bias, &mut d.b1);
        let mut b2 = [0.0f32; 1];
        bias(l2.bias, &mut b2);
        d.b2 = b2[0];
        Ok(d)
    }
}

/// [`super::view_weight`] on the fast path of `isa`: `similarity` `(depth, n)` (lengths
/// checked by the caller) into `weight` `(n)`.
pub(super) fn view_weight(
    isa: Isa,
    w: &ViewWeightWeights<'_>,
    similarity: &[f32],
    depth: usize,
    n: usize,
    weight: &mut [f32],
) -> Result<()> {
    let dense = Dense::new(w)?;
    run_task(
        isa,
        Task {
            dense: &dense,
            similarity,
            depth,
            n,
            weight,
        },
    )
}

/// One call, as a [`VectorTask`].
struct Task<'t> {
    dense: &'t Dense,
    similarity: &'t [f32],
    depth: usize,
    n: usize,
    weight: &'t mut [f32],
}

impl VectorTask for Task<'_> {
    type Output = ();

    #[inline(always)]
    fn run<V: Vectors>(self, _v: V) {
        let Task {
            dense,
            similarity,
            depth,
            n,
            weight,
        } = self;
        for (b, out) in weight.chunks_mut(LANES).enumerate() {
            let j0 = b * LANES;
            let mut best = [f32::NEG_INFINITY; LANES];
            for l in 0..depth {
                let mut x = [0.0f32; LANES];
                let at = l * n + j0;
                if let Some(src) = similarity.get(at..at + out.len()) {
                    x[..src.len()].copy_from_slice(src);
                }
                let logit = block_logit(dense, &x);
                for (m, &v) in best.iter_mut().zip(&logit) {
                    // `>` keeps NaN out unless it arrives, then NaN stays (torch.max).
                    if v > *m || v.is_nan() {
                        *m = v;
                    }
                }
            }
            for (o, &m) in out.iter_mut().zip(&best) {
                *o = crate::math::sigmoid(m);
            }
        }
    }
}

/// The logits of one block of samples: `b2 + w2 . relu(b1 + W1 relu(b0 + w0 x))`, each sum
/// from its bias in input-channel order.
#[inline(always)]
fn block_logit(d: &Dense, x: &[f32; LANES]) -> [f32; LANES] {
    let mut h1 = [[0.0f32; LANES]; C1];
    for (acc, &b) in h1.iter_mut().zip(&d.b1) {
        *acc = [b; LANES];
    }
    for i in 0..C0 {
        let (w0, b0) = (d.w0[i], d.b0[i]);
        let h0: [f32; LANES] = core::array::from_fn(|p| relu(b0 + w0 * x[p]));
        for (acc, row) in h1.iter_mut().zip(&d.w1) {
            let wi = row[i];
            for (a, &h) in acc.iter_mut().zip(&h0) {
                *a += wi * h;
            }
        }
    }
    let mut logit = [d.b2; LANES];
    for (acc, &w2) in h1.iter().zip(&d.w2) {
        for (o, &a) in logit.iter_mut().zip(acc) {
            *o += w2 * relu(a);
        }
    }
    logit
}
