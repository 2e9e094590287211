//! no_std elementary functions with measured accuracy (see `docs/numerics.md`).
//!
//! Every function here is the implementation the kernel's operators use. The choice was made
//! by measurement against f64 over the ranges the network needs (the table in
//! `docs/numerics.md`, reproduced by `cargo test -p adr-mvs-kernel --test math -- --nocapture
//! accuracy_table`):
//!
//! - `exp`, `ln`, `log1p`, `sqrt`, `tanh`, `erfc`: `libm` (the musl / FreeBSD port). These are
//!   pure f32 algorithms (no f64 inside, so no soft-float cost on a single-precision FPU) with
//!   errors of about one ulp. `micromath`'s `exp` is off by 2.4e-3 relative, its `ln` by up to 0.12
//!   absolute and its `sqrt` by 6 per cent, which is far outside what softmax, depth regression and
//!   layer norm tolerate and larger than the golden-vector tolerances against the PyTorch twin,
//!   so micromath is not used for any of them.
//! - `sigmoid`, `softplus`, `gelu`: composed here from the above in forms that stay accurate in
//!   both tails (no `1 - (almost 1)` cancellation).
//!
//! All functions are total: NaN in gives NaN out, infinities map to their limits, nothing
//! panics.

/// Natural exponential `e^x`. Overflows to `+inf` above about 88.72, flushes to 0 below about
/// -103.97. Max error about 1 ulp.
#[inline]
pub fn exp(x: f32) -> f32 {
    libm::expf(x)
}

/// Natural logarithm. `ln(0) = -inf`, negative arguments give NaN. Max error about 1 ulp.
#[inline]
pub fn ln(x: f32) -> f32 {
    libm::logf(x)
}

/// `ln(1 + x)`, accurate for tiny `x` where `ln(1.0 + x)` loses all digits.
#[inline]
pub fn log1p(x: f32) -> f32 {
    libm::log1pf(x)
}

/// `floor(x)` for `|x| < 2^22` in float arithmetic only, so loops around it vectorise (a
/// float-to-int cast is saturating in Rust, and LLVM splits it into scalar branches; `floorf`
/// is a call): adding `1.5 2^23` rounds `x` to the nearest integer (the sum lies where floats
/// are one apart), subtracting it back is exact, and a result above `x` steps down by one.
/// Outside that range (or for NaN) the result is meaningless; callers bound `x` first.
#[inline(always)]
pub(crate) fn floor_small(x: f32) -> f32 {
    const ROUND: f32 = 12_582_912.0;
    let nearest = (x + ROUND) - ROUND;
    if nearest > x {
        nearest - 1.0
    } else {
        nearest
    }
}

/// The whole number `x` (`0 <= x < 2^23`) as a `u32`, in float arithmetic only: `x + 2^23`
/// lies where floats are the integers one apart, so its mantissa bits are `x` (a float-to-int
/// cast is saturating in Rust, and LLVM splits it into scalar branches inside vector loops).
#[inline(always)]
pub(crate) fn small_whole_bits(x: f32) -> u32 {
    const TWO_POW_23: f32 = 8_388_608.0;
    const MANTISSA: u32 = 0x007F_FFFF;
    (x + TWO_POW_23).to_bits() & MANTISSA
}

/// Square root, correctly rounded. Negative arguments give NaN.
#[inline]
pub fn sqrt(x: f32) -> f32 {
    libm::sqrtf(x)
}

/// Reciprocal square root `1 / sqrt(x)` (layer norm's scale), within about 1 ulp.
/// `rsqrt(0) = +inf`.
#[inline]
pub fn rsqrt(x: f32) -> f32 {
    1.0 / libm::sqrtf(x)
}

/// Hyperbolic tangent, within about 1 ulp; saturates to exactly ±1 for |x| > 9.
#[inline]
pub fn tanh(x: f32) -> f32 {
    libm::tanhf(x)
}

/// Error function.
#[inline]
pub fn erf(x: f32) -> f32 {
    libm::erff(x)
}

/// Complementary error function `1 - erf(x)`, accurate relative to its (tiny) value for large
/// positive `x`.
#[inline]
pub fn erfc(x: f32) -> f32 {
    libm::erfcf(x)
}

/// Logistic sigmoid `1 / (1 + e^-x)`.
///
/// Evaluated as `1 / (1 + e^-x)` for `x >= 0` and `e^x / (1 + e^x)` for `x < 0`, so the
/// exponential never overflows and the result is accurate relative to its value in both tails
/// (e.g. `sigmoid(-30) = 9.36e-14` to full precision). `sigmoid(±inf) = 1 / 0`.
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + exp(-x))
    } else {
        // Also reached by NaN (comparisons are false): exp(NaN) = NaN propagates.
        let e = exp(x);
        e / (1.0 + e)
    }
}

/// PyTorch's threshold for [`softplus`] (beta = 1): above it the result is `x` itself.
pub const SOFTPLUS_THRESHOLD: f32 = 20.0;

/// Softplus `ln(1 + e^x)` with PyTorch's defaults (beta 1, threshold 20): returns `x` when
/// `x > 20` (where `ln(1 + e^x) - x < 2.1e-9`, below f32 resolution of `x`), else
/// `log1p(exp(x))`, which is accurate relative to its value for very negative `x`.
#[inline]
pub fn softplus(x: f32) -> f32 {
    if x > SOFTPLUS_THRESHOLD {
        x
    } else {
        log1p(exp(x))
    }
}

/// Exact (erf-form) GELU, PyTorch's default `approximate='none'`: `x * Phi(x)` with `Phi` the
/// standard normal CDF.
///
/// Computed as `0.5 * x * erfc(-x / sqrt(2))`, which equals PyTorch's
/// `0.5 * x * (1 + erf(x / sqrt(2)))` but keeps relative accuracy for negative `x` (where
/// `1 + erf` cancels). Both are within 5e-7 absolute of the exact value on [-10, 10]
/// (`docs/numerics.md`). `gelu(-inf) = -0`,
/// `gelu(+inf) = +inf`.
#[inline]
pub fn gelu(x: f32) -> f32 {
    gelu_from_erfc(x, erfc(gelu_erfc_arg(x)))
}

/// The argument [`gelu`] takes the `erfc` of, `-x / sqrt 2`.
#[inline(always)]
pub(crate) fn gelu_erfc_arg(x: f32) -> f32 {
    -x * core::f32::consts::FRAC_1_SQRT_2
}

/// [`gelu`] of `x` given `e = erfc(gelu_erfc_arg(x))` (so a caller may take the `erfc` of
/// several values at once).
#[inline(always)]
pub(crate) fn gelu_from_erfc(x: f32, e: f32) -> f32 {
    if x == f32::NEG_INFINITY {
        // The limit; the formula would give -inf * 0 = NaN.
        -0.0
    } else {
        0.5 * x * e
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn special_values() {
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(f32::NEG_INFINITY), 0.0);
        assert!(exp(f32::NAN).is_nan());
        assert_eq!(sigmoid(f32::INFINITY), 1.0);
        assert_eq!(sigmoid(f32::NEG_INFINITY), 0.0);
        assert!(sigmoid(f32::NAN).is_nan());
        assert_eq!(softplus(f32::INFINITY), f32::INFINITY);
        assert_eq!(softplus(f32::NEG_INFINITY), 0.0);
        assert!(softplus(f32::NAN).is_nan());
        assert_eq!(softplus(25.0), 25.0);
        assert_eq!(gelu(0.0), 0.0);
        assert_eq!(gelu(f32::NEG_INFINITY).abs(), 0.0);
        assert_eq!(tanh(20.0), 1.0);
        assert_eq!(rsqrt(4.0), 0.5);
    }
}
