//! Per-pixel linear layer (a 1x1 convolution): `(C_in, N) -> (C_out, N)`, channel-first.
//!
//! `y[o * N + j] = bias[o] + sum_i W[o, i] * x[i * N + j]` with `W` stored `[C_out, C_in]`
//! (output-channel major, as PyTorch's `Linear.weight` and a 1x1 `Conv2d.weight`). Weights
//! are any [`Weights`] precision: each output channel is one [`crate::weights::Row`] and its
//! elements are dequantised with `Row::at` (for int8: `q * scale` of that output channel).
//!
//! Loop order: per output channel, the output row starts at the bias and gets `w * x_row`
//! added for each input channel, so the inner loop is a contiguous `axpy` over the `N` pixels
//! and every weight is dequantised once per call. Accumulation is f32 in input-channel order.

use super::check_len;
use crate::error::{Result, ShapeError};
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

    for (o, out_row) in output.chunks_exact_mut(n.max(1)).take(c_out).enumerate() {
        let b = bias.map_or(0.0, |b| b[o]);
        out_row.fill(b);
        // Rows were validated above; `None` cannot happen here, and skipping is harmless.
        let Some(row) = weights.row(o * c_in, c_in) else {
            continue;
        };
        for (i, x_row) in input.chunks_exact(n.max(1)).take(c_in).enumerate() {
            let w = row.at(i);
            for (y, &x) in out_row.iter_mut().zip(x_row) {
                *y += w * x;
            }
        }
    }
    Ok(())
}
