//! Per-pixel linear layer (a 1x1 convolution): `(C_in, N) -> (C_out, N)`, channel-first.
//!
//! `y[o * N + j] = bias[o] + sum_i W[o, i] * x[i * N + j]` with `W` stored `[C_out, C_in]`
//! (output-channel major, as PyTorch's `Linear.weight` and a 1x1 `Conv2d.weight`). Weights
//! are any [`Weights`] precision: each output channel is one [`crate::weights::Row`] and its
//! elements are dequantised with `Row::at` (for int8: `q * scale` of that output channel).
//!
//! Loop order: per chunk of 256 pixels and per output channel, the output run starts at the
//! bias and gets `w * x_run` added for each input channel, so the inner loop is a contiguous
//! `axpy` and the chunk's outputs stay in L1. Accumulation is f32 in input-channel order, so
//! the chunking changes no bit.

use super::check_len;
use crate::error::{Result, ShapeError};
use crate::simd::{run_task, Isa, VectorTask, Vectors};
use crate::weights::Weights;

/// Operator name for registries.
pub const NAME: &str = "linear";

/// Apply the per-pixel linear layer to `input` (`c_in x n`) into `output` (`c_out x n`).
///
/// `weights` holds `c_out * c_in` elements laid out `[c_out, c_in]`; `bias`, if given, has
/// `c_out` elements. `n = 0` is accepted and does nothing. `output` is fully overwritten (its
/// previous contents never matter).
///
/// # Errors
/// `Shape(ZeroDimension)` if `c_in` or `c_out` is 0; `Shape(LengthMismatch)` if `input`,
/// `output`, `weights` or `bias` has the wrong length; `Shape(Unsupported)` if int8 weights
/// have scale groups that do not line up with output-channel rows; `Shape(Overflow)` if a size
/// overflows. On error `output` is untouched.
pub fn linear(
    input: &[f32],
    c_in: usize,
    n: usize,
    weights: Weights<'_>,
    bias: Option<&[f32]>,
    c_out: usize,
    output: &mut [f32],
) -> Result<()> {
    if c_in == 0 {
        return Err(ShapeError::ZeroDimension {
            what: "linear c_in",
        }
        .into());
    }
    if c_out == 0 {
        return Err(ShapeError::ZeroDimension {
            what: "linear c_out",
        }
        .into());
    }
    let in_len = c_in.checked_mul(n).ok_or(ShapeError::Overflow)?;
    let out_len = c_out.checked_mul(n).ok_or(ShapeError::Overflow)?;
    let w_len = c_out.checked_mul(c_in).ok_or(ShapeError::Overflow)?;
    check_len("linear input", input.len(), in_len)?;
    check_len("linear output", output.len(), out_len)?;
    crate::profile::macs(&[c_in, c_out, n]);
    check_len("linear weights", weights.len(), w_len)?;
    if let Some(b) = bias {
        check_len("linear bias", b.len(), c_out)?;
    }
    // Check every row before writing anything, so an error leaves `output` untouched.
    for o in 0..c_out {
        if weights.row(o * c_in, c_in).is_none() {
            return Err(ShapeError::Unsupported {
                what: "linear weights: int8 scale groups must match output channels",
                got: o,
            }
            .into());
        }
    }

    let task = Linear {
        input,
        c_in,
        n,
        weights,
        bias,
        c_out,
        output,
    };
    run_task(Isa::best(), task)
}

/// Pixels per chunk: the chunk's `C_out` output runs stay in L1 while every input channel is
/// added to them (over whole rows of `N` pixels each `axpy` streamed the output row through
/// the caches once per input channel).
const PIXEL_CHUNK: usize = 256;

/// [`linear`]'s validated operands, as a [`VectorTask`] so its `axpy`s are built for the
/// chosen instruction set's vectors.
struct Linear<'a, 'o> {
    input: &'a [f32],
    c_in: usize,
    n: usize,
    weights: Weights<'a>,
    bias: Option<&'a [f32]>,
    c_out: usize,
    output: &'o mut [f32],
}

impl VectorTask for Linear<'_, '_> {
    type Output = ();

    /// Per chunk of pixels, each output starts at its bias and gets `w * x` added for each
    /// input channel in order: per output the sum of the whole-row loop, so the bits do not
    /// depend on the chunking or the vectors.
    #[inline(always)]
    fn run<V: Vectors>(self, _v: V) {
        let Linear {
            input,
            c_in,
            n,
            weights,
            bias,
            c_out,
            output,
        } = self;
        let mut p0 = 0;
        while p0 < n {
            let len = PIXEL_CHUNK.min(n - p0);
            for o in 0..c_out {
                let b = bias.and_then(|b| b.get(o).copied()).unwrap_or(0.0);
                // Lengths and rows were validated by `linear`; a miss is skipped, not read.
                let (Some(out), Some(row)) = (
                    output.get_mut(o * n + p0..o * n + p0 + len),
                    weights.row(o * c_in, c_in),
                ) else {
                    continue;
                };
                out.fill(b);
                for i in 0..c_in {
                    let w = row.at(i);
                    let Some(x) = input.get(i * n + p0..i * n + p0 + len) else {
                        continue;
                    };
                    for (y, &x) in out.iter_mut().zip(x) {
                        *y += w * x;
                    }
                }
            }
            p0 += len;
        }
    }
}
