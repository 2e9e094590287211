//! Image normalisation and the FPN's half-resolution feature head for one view
//! (`train/adrmvs/fpn.py`, docs/architecture.md sec. 4 "FPN").
//!
//! ```text
//! x     = (img - mean_c) / (std_c + 1e-8)         per channel, population std (A16)
//! c0    = relu(conv3x3 3->b), relu(conv3x3 b->b)                      H x W
//! c1    = relu(conv5x5 s2 b->2b), 2 x relu(conv3x3 2b->2b)            H/2
//! c2    = relu(conv5x5 s2 2b->4b), 2 x relu(conv3x3 4b->4b)           H/4
//! feat  = out2(nearest_up2(c2) + inner1(c1))      inner1 1x1 + bias, out2 3x3 no bias
//! ```
//! Zero padding `k / 2` everywhere. The statistics are an argument so a tile uses the whole
//! image's ([`ImageStats::of`] on the whole image, once).
//!
//! [`fpn_window_features`] runs the same head on a window of a larger image in horizontal
//! strips, each grown by [`FEATURE_MARGIN_PX`] rows where it borders another strip, so the
//! scratch is that of one strip while the features are those of the whole window.

use super::tile::Rect;
use super::weights::{FpnWeights, Layer};
use crate::arena::{Arena, ArenaPlan};
use crate::blob::MAX_CHANNELS;
use crate::error::{Result, ShapeError};
use crate::ops::check_len;
use crate::ops::conv2d::{conv2d, Conv2dParams, FusedActivation};

/// Full-resolution pixels of context that make the FPN's features equal a larger image's:
/// the receptive field reaches 22 full-resolution pixels (3x3, 3x3, 5x5/2, 2 x 3x3 at 1/2,
/// 5x5/2, 2 x 3x3 at 1/4, 3x3 at 1/2), rounded up to a multiple of 16 so that strips and
/// windows stay on the stride-4 lattice.
pub const FEATURE_MARGIN_PX: usize = 32;

/// Strips of [`fpn_window_features`] are a multiple of this many rows.
pub const STRIP_ALIGN: usize = 16;

/// Epsilon added to the standard deviation (the twin's `IMAGE_STD_EPS`).
pub const IMAGE_STD_EPS: f32 = 1e-8;

/// Per-channel mean and population standard deviation of an RGB image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageStats {
    /// Mean of each channel.
    pub mean: [f32; 3],
    /// Population standard deviation of each channel.
    pub std: [f32; 3],
}

impl ImageStats {
    /// Check the statistics: finite means, finite and non-negative standard deviations.
    ///
    /// # Errors
    /// `InvalidParameter` otherwise.
    pub fn validate(&self) -> Result<()> {
        let ok = self.mean.iter().all(|m| m.is_finite())
            && self.std.iter().all(|s| s.is_finite() && *s >= 0.0);
        if !ok {
            return Err(crate::error::Error::InvalidParameter {
                what: "image stats (finite mean, finite std >= 0)",
            });
        }
        Ok(())
    }

    /// Statistics of a `(3, height, width)` image (accumulated in f64).
    ///
    /// # Errors
    /// `ZeroDimension` for an empty image; `LengthMismatch` if `image` is not `3 h w` long.
    pub fn of(image: &[f32], height: usize, width: usize) -> Result<Self> {
        let plane = plane_len(height, width)?;
        check_len("image", image.len(), plane.saturating_mul(3))?;
        let mut stats = ImageStats {
            mean: [0.0; 3],
            std: [0.0; 3],
        };
        for (c, ch) in image.chunks_exact(plane).enumerate().take(3) {
            let n = plane as f64;
            let mean = ch.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
            let var = ch
                .iter()
                .map(|&v| {
                    let d = f64::from(v) - mean;
                    d * d
                })
                .sum::<f64>()
                / n;
            stats.mean[c] = mean as f32;
            stats.std[c] = libm::sqrt(var) as f32;
        }
        Ok(stats)
    }
}

/// The FPN's base width, `1..=MAX_CHANNELS`.
fn checked_base(w: &FpnWeights<'_>) -> Result<usize> {
    if w.base == 0 || w.base > MAX_CHANNELS {
        return Err(ShapeError::Unsupported {
            what: "FPN base channels",
            got: w.base,
        }
        .into());
    }
    Ok(w.base)
}

/// `height * width`, both non-zero.
fn plane_len(height: usize, width: usize) -> Result<usize> {
    if height == 0 || width == 0 {
        return Err(ShapeError::ZeroDimension { what: "image size" }.into());
    }
    height
        .checked_mul(width)
        .ok_or_else(|| ShapeError::Overflow.into())
}

/// `(img - mean) / (std + 1e-8)` per channel into `out` (both `(3, plane)`).
fn normalize(image: &[f32], stats: &ImageStats, plane: usize, out: &mut [f32]) {
    for (c, (src, dst)) in image
        .chunks_exact(plane)
        .zip(out.chunks_exact_mut(plane))
        .enumerate()
        .take(3)
    {
        let (mean, den) = (stats.mean[c], stats.std[c] + IMAGE_STD_EPS);
        for (d, &s) in dst.iter_mut().zip(src) {
            *d = (s - mean) / den;
        }
    }
}

/// Elements of the feature map [`fpn_features`] writes: `F * (H/2) * (W/2)`.
pub fn feature_len(w: &FpnWeights<'_>, height: usize, width: usize) -> usize {
    w.base
        .saturating_mul(2)
        .saturating_mul(height / 2)
        .saturating_mul(width / 2)
}

/// `parent` followed by [`fpn_features`]'s scratch for FPN base `base` on a
/// `height x width` image: the exact bytes it takes from an arena in that state
/// ([`ArenaPlan::bytes`] of the result is the peak).
pub const fn fpn_plan(parent: ArenaPlan, base: usize, height: usize, width: usize) -> ArenaPlan {
    let plane = height.saturating_mul(width);
    let half = (height / 2).saturating_mul(width / 2);
    let quarter = (height / 4).saturating_mul(width / 4);
    let b = base;
    let (b2, b4) = (b.saturating_mul(2), b.saturating_mul(4));
    let outer = parent.child().with::<f32>(b2.saturating_mul(half));
    let first = outer
        .child()
        .with::<f32>(plane.saturating_mul(3))
        .with::<f32>(b.saturating_mul(plane))
        .with::<f32>(b.saturating_mul(plane))
        .with::<f32>(b2.saturating_mul(half))
        .with::<f32>(b2.saturating_mul(half));
    let outer = outer.join(first).with::<f32>(b4.saturating_mul(half));
    let second = outer
        .child()
        .with::<f32>(b4.saturating_mul(quarter))
        .with::<f32>(b4.saturating_mul(quarter));
    parent.join(outer.join(second))
}

/// One zero-padded `k x k` convolution, stride `s`, optional ReLU, `(cin, h, w)` -> `out`.
#[allow(clippy::too_many_arguments)]
fn conv(
    layer: &Layer<'_>,
    (cin, cout): (usize, usize),
    (h, w): (usize, usize),
    kernel: usize,
    stride: usize,
    relu: bool,
    input: &[f32],
    out: &mut [f32],
) -> Result<()> {
    let act = if relu {
        FusedActivation::Relu
    } else {
        FusedActivation::Identity
    };
    let p = Conv2dParams::new(cin, cout, h, w, kernel, stride, kernel / 2).with_activation(act);
    conv2d(p, input, layer.weights, layer.bias, out)
}

/// The FPN half-resolution head of one view.
///
/// `image` is `(3, height, width)` RGB (any scale; the twin's loader gives [0, 1]); `stats`
/// the normalisation statistics (the whole image's for a tile); `out` receives
/// `(F, height / 2, width / 2)` with `F = 2 * base` ([`feature_len`]). Scratch comes from
/// `arena` and is released on return ([`fpn_plan`] gives its exact size).
///
/// # Errors
/// `Unsupported` unless `height` and `width` are positive multiples of 4 (the two stride-2
/// levels), or for a `base` outside `1..=MAX_CHANNELS`; `LengthMismatch` for a wrong `image` or `out` length; `ArenaTooSmall` if the
/// scratch does not fit; the operators' errors otherwise.
pub fn fpn_features(
    w: &FpnWeights<'_>,
    image: &[f32],
    (height, width): (usize, usize),
    stats: &ImageStats,
    arena: &mut Arena<'_>,
    out: &mut [f32],
) -> Result<()> {
    for (what, v) in [("image height", height), ("image width", width)] {
        if v == 0 || !v.is_multiple_of(4) {
            return Err(ShapeError::Unsupported { what, got: v }.into());
        }
    }
    let plane = plane_len(height, width)?;
    check_len("image", image.len(), plane.saturating_mul(3))?;
    check_len("features", out.len(), feature_len(w, height, width))?;
    let b = checked_base(w)?;
    let full = (height, width);
    let half = (height / 2, width / 2);
    let quarter = (height / 4, width / 4);
    // b <= MAX_CHANNELS / 2 (bound by the config), so only the plane factors can overflow;
    // saturated counts fail in the arena with an error.
    let half_plane = half.0 * half.1;
    let quarter_plane = quarter.0 * quarter.1;
    let m = |ch: usize, px: usize| ch.saturating_mul(px);
    let [c00, c01, c10, c11, c12, c20, c21, c22] = &w.convs;

    let mut scope = arena.scope();
    // c1 (2b at half resolution) feeds both conv2 and inner1, so it outlives the first block.
    let c1 = scope.alloc::<f32>(m(2 * b, half_plane))?;
    {
        let mut s = scope.scope();
        let x = s.alloc::<f32>(m(3, plane))?;
        normalize(image, stats, plane, x);
        let a = s.alloc::<f32>(m(b, plane))?;
        let a2 = s.alloc::<f32>(m(b, plane))?;
        conv(c00, (3, b), full, 3, 1, true, x, a)?;
        conv(c01, (b, b), full, 3, 1, true, a, a2)?;
        let h1 = s.alloc::<f32>(m(2 * b, half_plane))?;
        let h2 = s.alloc::<f32>(m(2 * b, half_plane))?;
        conv(c10, (b, 2 * b), full, 5, 2, true, a2, h1)?;
        conv(c11, (2 * b, 2 * b), half, 3, 1, true, h1, h2)?;
        conv(c12, (2 * b, 2 * b), half, 3, 1, true, h2, c1)?;
    }
    let merged = scope.alloc::<f32>(m(4 * b, half_plane))?;
    {
        let mut s = scope.scope();
        let q1 = s.alloc::<f32>(m(4 * b, quarter_plane))?;
        let q2 = s.alloc::<f32>(m(4 * b, quarter_plane))?;
        conv(c20, (2 * b, 4 * b), half, 5, 2, true, c1, q1)?;
        conv(c21, (4 * b, 4 * b), quarter, 3, 1, true, q1, q2)?;
        conv(c22, (4 * b, 4 * b), quarter, 3, 1, true, q2, q1)?;
        conv(&w.inner1, (2 * b, 4 * b), half, 1, 1, false, c1, merged)?;
        add_nearest_up2(q1, quarter, merged);
    }
    conv(&w.out2, (4 * b, 2 * b), half, 3, 1, false, merged, out)
}

/// `fine += nearest_up2(coarse)` per channel; `fine` is `(C, 2h, 2w)` for `coarse` `(C, h, w)`.
fn add_nearest_up2(coarse: &[f32], (h, w): (usize, usize), fine: &mut [f32]) {
    let (fw, plane, fine_plane) = (2 * w, h * w, 4 * h * w);
    for (src, dst) in coarse
        .chunks_exact(plane)
        .zip(fine.chunks_exact_mut(fine_plane))
    {
        for (y, row) in dst.chunks_exact_mut(fw).enumerate() {
            // y / 2 < h: the source row lies in this channel's plane.
            let src_row = &src[(y / 2) * w..(y / 2 + 1) * w];
            for (x, v) in row.iter_mut().enumerate() {
                *v += src_row[x / 2];
            }
        }
    }
}

/// A window of a whole RGB image `(3, height, width)`, borrowed in place.
#[derive(Debug, Clone, Copy)]
pub struct ImageWindow<'a> {
    /// The whole image, channel-major.
    pub image: &'a [f32],
    /// Height of the whole image.
    pub height: usize,
    /// Width of the whole image.
    pub width: usize,
    /// The window, full-resolution pixels of the image (sides multiples of [`STRIP_ALIGN`]).
    pub rect: Rect,
}

/// Input rows of the tallest strip [`fpn_window_features`] runs for `strip_rows` output rows
/// in a window `window_h` rows tall (the strips it walks, margins clamped to the window).
pub const fn strip_input_rows(strip_rows: usize, window_h: usize) -> usize {
    if strip_rows == 0 {
        return 0;
    }
    let (mut top, mut most) = (0, 0);
    while top < window_h {
        let bottom = min(top.saturating_add(strip_rows), window_h);
        let lo = top.saturating_sub(FEATURE_MARGIN_PX);
        let hi = min(bottom.saturating_add(FEATURE_MARGIN_PX), window_h);
        if hi - lo > most {
            most = hi - lo;
        }
        top = bottom;
    }
    most
}

const fn min(a: usize, b: usize) -> usize {
    if a < b {
        a
    } else {
        b
    }
}

/// `parent` followed by [`fpn_window_features`]'s scratch for FPN base `base` on windows of
/// up to `height x width`, `strip_rows` output rows per strip: one strip's pixels and
/// features, then the FPN on the strip.
pub const fn fpn_window_plan(
    parent: ArenaPlan,
    base: usize,
    strip_rows: usize,
    height: usize,
    width: usize,
) -> ArenaPlan {
    let rows = strip_input_rows(strip_rows, height);
    let child = parent
        .child()
        .with::<f32>(rows.saturating_mul(width).saturating_mul(3))
        .with::<f32>(
            base.saturating_mul(2)
                .saturating_mul(rows / 2)
                .saturating_mul(width / 2),
        );
    parent.join(fpn_plan(child, base, rows, width))
}

/// The FPN features `(F, rect.h / 2, rect.w / 2)` of `window` (what [`fpn_features`] gives on
/// a copy of the window), computed `strip_rows` output rows at a time: each strip is copied
/// with [`FEATURE_MARGIN_PX`] more rows on each side that has a neighbouring strip, run, and
/// its inner rows kept. Scratch from `arena`: exactly [`fpn_window_plan`] for the window.
///
/// # Errors
/// `Unsupported` for window sides or `strip_rows` that are not positive multiples of
/// [`STRIP_ALIGN`], or a `base` outside `1..=MAX_CHANNELS`; `LengthMismatch` for a wrong
/// image or `out` length; `Overflow` for a window that leaves the image; `ArenaTooSmall`
/// before any work; the operators' errors otherwise.
pub fn fpn_window_features(
    w: &FpnWeights<'_>,
    window: &ImageWindow<'_>,
    stats: &ImageStats,
    strip_rows: usize,
    arena: &mut Arena<'_>,
    out: &mut [f32],
) -> Result<()> {
    let r = window.rect;
    for (what, v) in [
        ("window height", r.h),
        ("window width", r.w),
        ("FPN strip rows", strip_rows),
    ] {
        if v == 0 || !v.is_multiple_of(STRIP_ALIGN) {
            return Err(ShapeError::Unsupported { what, got: v }.into());
        }
    }
    let plane = plane_len(window.height, window.width)?;
    check_len("image", window.image.len(), plane.saturating_mul(3))?;
    let inside = r.x0.checked_add(r.w).is_some_and(|e| e <= window.width)
        && r.y0.checked_add(r.h).is_some_and(|e| e <= window.height);
    if !inside {
        return Err(ShapeError::Overflow.into());
    }
    check_len("features", out.len(), feature_len(w, r.h, r.w))?;
    let b = checked_base(w)?;
    arena.check(&fpn_window_plan(ArenaPlan::new(), b, strip_rows, r.h, r.w))?;
    let f = 2 * b;
    let half_w = r.w / 2;
    let out_plane = (r.h / 2) * half_w;
    let mut top = 0;
    while top < r.h {
        let bottom = (top + strip_rows).min(r.h);
        let lo = top.saturating_sub(FEATURE_MARGIN_PX);
        let hi = (bottom + FEATURE_MARGIN_PX).min(r.h);
        let rows = hi - lo;
        let mut s = arena.scope();
        let strip = s.alloc::<f32>(3 * rows * r.w)?;
        let mut dst = strip.chunks_exact_mut(r.w);
        for c in 0..3 {
            for y in r.y0 + lo..r.y0 + hi {
                let start = c * plane + y * window.width + r.x0;
                let src = window
                    .image
                    .get(start..start + r.w)
                    .ok_or(ShapeError::Overflow)?;
                dst.next().ok_or(ShapeError::Overflow)?.copy_from_slice(src);
            }
        }
        let feats = s.alloc::<f32>(f * (rows / 2) * half_w)?;
        fpn_features(w, strip, (rows, r.w), stats, &mut s, feats)?;
        // Keep the strip's own rows (half resolution), channel by channel.
        let (keep_from, keep_rows) = ((top - lo) / 2, (bottom - top) / 2);
        let strip_plane = (rows / 2) * half_w;
        for c in 0..f {
            let from = c * strip_plane + keep_from * half_w;
            let to = c * out_plane + (top / 2) * half_w;
            let n = keep_rows * half_w;
            let src = feats.get(from..from + n).ok_or(ShapeError::Overflow)?;
            out.get_mut(to..to + n)
                .ok_or(ShapeError::Overflow)?
                .copy_from_slice(src);
        }
        top = bottom;
    }
    Ok(())
}
