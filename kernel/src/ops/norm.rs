//! Layer norm over channels, per pixel, on a channel-first `(C, N)` tensor (`N` = pixels).
//!
//! For pixel `j` with channel values `x_c = x[c * N + j]`, as PyTorch's `LayerNorm(C)` applied
//! to the pixel's channel vector:
//!
//! ```text
//! mean = sum_c x_c / C
//! var  = sum_c (x_c - mean)^2 / C          (biased, as PyTorch)
//! y_c  = (x_c - mean) / sqrt(var + eps) * gamma_c + beta_c
//! ```
//!
//! Numerics: two passes in f32 (mean first, then the centred sum of squares), which avoids the
//! `E[x^2] - E[x]^2` cancellation when the mean is large compared with the spread; for the
//! channel counts of this network (C <= 64) the sums' rounding is far below the f32 resolution
//! of the outputs. The scale is `math::rsqrt` (libm `sqrtf`, correctly rounded, then one
//! division).
//!
//! Edge cases: with `eps = 0` a constant pixel has `var = 0` and gives NaN (0 * inf), as
//! PyTorch does; NaN or infinite inputs make that pixel's outputs NaN. Nothing panics.

use crate::error::{Error, Result, ShapeError};
use crate::math;
use crate::simd::{lanes8, run_task, Isa, VectorTask, Vectors};

/// Operator name for registries.
pub const NAME: &str = "layer_norm";

/// PyTorch's default `eps` for `LayerNorm`.
pub const DEFAULT_EPS: f32 = 1e-5;

/// Validate the shared arguments and return `C * N`.
fn check(len: usize, c: usize, n: usize, gamma: &[f32], beta: &[f32], eps: f32) -> Result<usize> {
    if c == 0 {
        return Err(ShapeError::ZeroDimension {
            what: "layer_norm channels",
        }
        .into());
    }
    let total = c.checked_mul(n).ok_or(ShapeError::Overflow)?;
    if len != total {
        return Err(ShapeError::LengthMismatch {
            what: "layer_norm input",
            got: len,
            expected: total,
        }
        .into());
    }
    if gamma.len() != c {
        return Err(ShapeError::LengthMismatch {
            what: "layer_norm gamma",
            got: gamma.len(),
            expected: c,
        }
        .into());
    }
    if beta.len() != c {
        return Err(ShapeError::LengthMismatch {
            what: "layer_norm beta",
            got: beta.len(),
            expected: c,
        }
        .into());
    }
    if !(eps.is_finite() && eps >= 0.0) {
        return Err(Error::InvalidParameter {
            what: "layer_norm eps (must be finite and >= 0)",
        });
    }
    Ok(total)
}

/// Mean and `1 / sqrt(var + eps)` of pixel `j`'s channel values `x[c * n + j]`.
///
/// Callers guarantee `x.len() == c * n`, `c >= 1`, `j < n`, so every index is in bounds.
#[inline]
fn pixel_stats(x: &[f32], c: usize, n: usize, j: usize, eps: f32) -> (f32, f32) {
    let inv_c = 1.0 / c as f32;
    let mut sum = 0.0f32;
    for ch in 0..c {
        sum += x[ch * n + j];
    }
    let mean = sum * inv_c;
    let mut sq = 0.0f32;
    for ch in 0..c {
        let d = x[ch * n + j] - mean;
        sq += d * d;
    }
    (mean, math::rsqrt(sq * inv_c + eps))
}

/// Layer norm of `input` (`C x N`, channel-first) into `output` (same shape).
///
/// `gamma` and `beta` have length `C` (pass ones and zeros for no affine transform); `eps` is
/// added to the variance ([`DEFAULT_EPS`] is PyTorch's default). `N = 0` is accepted and does
/// nothing.
///
/// # Errors
/// `Shape(ZeroDimension)` if `c == 0`; `Shape(LengthMismatch)` if `input`, `output`, `gamma`
/// or `beta` has the wrong length; `Shape(Overflow)` if `c * n` overflows;
/// `InvalidParameter` if `eps` is negative or not finite. On error `output` is untouched.
pub fn layer_norm(
    input: &[f32],
    c: usize,
    n: usize,
    gamma: &[f32],
    beta: &[f32],
    eps: f32,
    output: &mut [f32],
) -> Result<()> {
    let total = check(input.len(), c, n, gamma, beta, eps)?;
    if output.len() != total {
        return Err(ShapeError::LengthMismatch {
            what: "layer_norm output",
            got: output.len(),
            expected: total,
        }
        .into());
    }
    let task = LayerNorm {
        input,
        c,
        n,
        gamma,
        beta,
        eps,
        output,
    };
    run_task(Isa::best(), task)
}

/// Pixels per block of [`LayerNorm`]: one per lane of a vector of eight.
const LANES: usize = 8;

/// [`layer_norm`]'s validated operands, as a [`VectorTask`].
struct LayerNorm<'a, 'o> {
    input: &'a [f32],
    c: usize,
    n: usize,
    gamma: &'a [f32],
    beta: &'a [f32],
    eps: f32,
    output: &'o mut [f32],
}

impl VectorTask for LayerNorm<'_, '_> {
    type Output = ();

    /// Blocks of eight pixels, one per lane, each lane doing [`pixel_stats`]' operations in
    /// its order (so the bits are those of one pixel at a time), then the pixels left over
    /// one at a time.
    #[inline(always)]
    fn run<V: Vectors>(self, v: V) {
        let LayerNorm {
            input,
            c,
            n,
            gamma,
            beta,
            eps,
            output,
        } = self;
        let inv_c = 1.0 / c as f32;
        let blocks = n / LANES;
        // Every index is `ch * n + j` with `ch < c`, `j < n`: inside the validated `c n`
        // slices; a miss (which cannot happen) reads NaN and writes nothing.
        let lanes = |ch: usize, j0: usize| -> [f32; LANES] {
            lanes8(input, ch * n + j0)
                .copied()
                .unwrap_or([f32::NAN; LANES])
        };
        for b in 0..blocks {
            let j0 = b * LANES;
            let mut sum = [0.0f32; LANES];
            for ch in 0..c {
                let x = lanes(ch, j0);
                for l in 0..LANES {
                    sum[l] += x[l];
                }
            }
            let mean = sum.map(|s| s * inv_c);
            let mut sq = [0.0f32; LANES];
            for ch in 0..c {
                let x = lanes(ch, j0);
                for l in 0..LANES {
                    let d = x[l] - mean[l];
                    sq[l] += d * d;
                }
            }
            // `math::rsqrt`'s `1 / sqrt`, the square roots eight at a time (the same bits).
            let root = v.sqrt8(sq.map(|q| q * inv_c + eps));
            let inv_std = root.map(|r| 1.0 / r);
            for ch in 0..c {
                let x = lanes(ch, j0);
                let (g, bt) = (
                    gamma.get(ch).copied().unwrap_or(0.0),
                    beta.get(ch).copied().unwrap_or(0.0),
                );
                let at = ch * n + j0;
                if let Some(dst) = output.get_mut(at..at + LANES) {
                    for (l, o) in dst.iter_mut().enumerate() {
                        *o = (x[l] - mean[l]) * inv_std[l] * g + bt;
                    }
                }
            }
        }
        for j in blocks * LANES..n {
            let (mean, inv_std) = pixel_stats(input, c, n, j, eps);
            for ch in 0..c {
                let i = ch * n + j;
                output[i] = (input[i] - mean) * inv_std * gamma[ch] + beta[ch];
            }
        }
    }
}

/// Layer norm of `x` (`C x N`, channel-first) in place. Same maths and errors as
/// [`layer_norm`]; on error `x` is untouched.
///
/// # Errors
/// As [`layer_norm`].
pub fn layer_norm_inplace(
    x: &mut [f32],
    c: usize,
    n: usize,
    gamma: &[f32],
    beta: &[f32],
    eps: f32,
) -> Result<()> {
    check(x.len(), c, n, gamma, beta, eps)?;
    for j in 0..n {
        // Both statistics are computed before the pixel's values are overwritten.
        let (mean, inv_std) = pixel_stats(x, c, n, j, eps);
        for ch in 0..c {
            let i = ch * n + j;
            x[i] = (x[i] - mean) * inv_std * gamma[ch] + beta[ch];
        }
    }
    Ok(())
}
