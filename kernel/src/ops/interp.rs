//! 1-D linear interpolation with zeros outside, exactly PyTorch `grid_sample`'s rule along one
//! axis with `align_corners=True` and `padding_mode="zeros"`.
//!
//! Samples sit at integer positions `0..n`. For a fractional position `t`: `i0 = floor(t)`,
//! `w = t - i0`, and the value is `(1 - w) v[i0] + w v[i0 + 1]`, where each tap outside
//! `0..n` is skipped (contributes 0). So `t` in `(-1, 0)` or `(n - 1, n)` blends with an
//! implicit zero, and `t <= -1` or `t >= n` gives 0. NaN or infinite `t` gives 0 (PyTorch's
//! behaviour there is unspecified; 0 is what an out-of-range sample gives).
//!
//! GoMVS's GCA gather reduces to this along depth (docs/design-notes.md N4 step 6); the bilinear
//! and trilinear samplers in [`super::sample`] apply it per axis.

use crate::error::{Result, ShapeError};

/// The in-range taps of one 1-D linear interpolation: up to two `(index, weight)` pairs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearTaps {
    /// `(i0, 1 - w)` and `(i0 + 1, w)`, each `None` when outside `0..n`.
    pub taps: [Option<(usize, f32)>; 2],
}

/// Sample counts up to this take [`crate::math::floor_small`] (exact for `|t| < 2^22`).
const FLOAT_FLOOR_LIMIT: usize = 1 << 22;

impl LinearTaps {
    /// No tap: the position is out of range (or not finite), the value is 0.
    pub const NONE: LinearTaps = LinearTaps { taps: [None, None] };

    /// Taps for position `t` over `n` samples.
    #[inline]
    pub fn new(t: f32, n: usize) -> Self {
        // Also rejects NaN. `n as f32` may round up for n > 2^24; the integer checks below
        // still keep every index below n.
        if !(t > -1.0 && t < n as f32) {
            return Self::NONE;
        }
        // The float-only floor is exact below 2^22 and inlines into vectorised callers (the
        // warp's fast path); `floorf` is a call. Both give the same value.
        let f = if n <= FLOAT_FLOOR_LIMIT {
            crate::math::floor_small(t)
        } else {
            libm::floorf(t)
        };
        let w = t - f;
        // f is in [-1, n]: the cast is exact and cannot saturate.
        let i0 = f as isize;
        let lo = usize::try_from(i0)
            .ok()
            .filter(|&i| i < n)
            .map(|i| (i, 1.0 - w));
        let hi = usize::try_from(i0 + 1)
            .ok()
            .filter(|&i| i < n)
            .map(|i| (i, w));
        LinearTaps { taps: [lo, hi] }
    }

    /// True if no tap is in range (the interpolated value is 0 for any data).
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.taps[0].is_none() && self.taps[1].is_none()
    }

    /// Interpolate `values[base + i * stride]`; taps that would fall past the end of `values`
    /// contribute 0 (callers size `values` so that they do not).
    #[inline]
    pub fn apply_strided(&self, values: &[f32], base: usize, stride: usize) -> f32 {
        let mut acc = 0.0;
        for &(i, w) in self.taps.iter().flatten() {
            let at = i.checked_mul(stride).and_then(|o| o.checked_add(base));
            if let Some(&v) = at.and_then(|a| values.get(a)) {
                acc += w * v;
            }
        }
        acc
    }

    /// Interpolate a contiguous column `values[0..n]`.
    #[inline]
    pub fn apply(&self, values: &[f32]) -> f32 {
        self.apply_strided(values, 0, 1)
    }
}

/// Linear interpolation of the contiguous column `column` (`n = column.len()` samples) at
/// fractional index `t`, zeros outside (module docs). An empty column gives 0.
#[inline]
pub fn interp_depth(column: &[f32], t: f32) -> f32 {
    LinearTaps::new(t, column.len()).apply(column)
}

/// Linear interpolation of the strided column `data[base + k * stride]`, `k < depth` (e.g. one
/// pixel's depth column in a `(D, H, W)` volume: `stride = H * W`), at fractional index `t`.
///
/// # Errors
/// `ZeroDimension` for zero `depth` or `stride`; `LengthMismatch` if the last element
/// `base + (depth - 1) * stride` is not inside `data`; `Overflow` if it does not fit `usize`.
pub fn interp_depth_strided(
    data: &[f32],
    base: usize,
    stride: usize,
    depth: usize,
    t: f32,
) -> Result<f32> {
    if depth == 0 {
        return Err(ShapeError::ZeroDimension { what: "depth" }.into());
    }
    if stride == 0 {
        return Err(ShapeError::ZeroDimension { what: "stride" }.into());
    }
    let last = (depth - 1)
        .checked_mul(stride)
        .and_then(|o| o.checked_add(base))
        .ok_or(ShapeError::Overflow)?;
    if last >= data.len() {
        return Err(ShapeError::LengthMismatch {
            what: "interp_depth column",
            got: data.len(),
            expected: last + 1,
        }
        .into());
    }
    Ok(LinearTaps::new(t, depth).apply_strided(data, base, stride))
}
