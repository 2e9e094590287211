//! Benchmark metrics (MAE, < 0.6 m, < 3-interval) exactly as the aerial MVS papers compute them.
//!
//! Definitions (docs/design-notes.md N9, the Ada-MVS variant of the mask):
//! - mask M: GT finite and inside `[d_min, d_max]` of the view's camera file (so 0 = invalid);
//! - MAE: mean of |e - g| over the pixels of M with |e - g| < 100 Δ (others are dropped from
//!   numerator and denominator);
//! - `< 0.6 m`: fraction of M with |e - g| < 0.6;
//! - `< 3-interval`: fraction of M with |e - g| / Δ < 3;
//! - per image, then the arithmetic mean over images.
//!
//! A prediction that is not finite at a masked pixel counts as a miss: it is dropped from the
//! MAE and counts against both fractions (the comparisons are false, as in PyTorch).
//!
//! Everything here is pure: slices in, numbers out, no files.

use std::fmt;

/// MAE keeps the pixels whose error is below this many depth intervals.
pub const MAE_MAX_INTERVALS: f64 = 100.0;
/// Absolute threshold of the `< 0.6 m` metric, metres.
pub const ABS_THRESHOLD_M: f64 = 0.6;
/// Threshold of the `< 3-interval` metric, in depth intervals.
pub const INTERVAL_THRESHOLD: f64 = 3.0;

/// The per-view scoring range, read from that view's camera file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoreRange {
    /// Smallest valid GT depth, metres (inclusive).
    pub d_min: f64,
    /// Largest valid GT depth, metres (inclusive).
    pub d_max: f64,
    /// Depth interval Δ, metres (> 0).
    pub interval: f64,
}

/// Metrics of one image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageMetrics {
    /// Mean absolute error over masked pixels with error < 100 Δ, metres; NaN when no pixel
    /// qualifies.
    pub mae_m: f64,
    /// Fraction of masked pixels with error < 0.6 m; NaN when the mask is empty.
    pub within_0_6m: f64,
    /// Fraction of masked pixels with error < 3 Δ; NaN when the mask is empty.
    pub within_3_interval: f64,
    /// Number of pixels in the mask M.
    pub valid_pixels: usize,
    /// Number of mask pixels that entered the MAE (error < 100 Δ).
    pub mae_pixels: usize,
}

/// Mean of per-image metrics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanMetrics {
    /// Mean of the images' MAE over the images whose MAE is defined; NaN if none.
    pub mae_m: f64,
    /// Mean of the images' `< 0.6 m` fraction over the images with a non-empty mask.
    pub within_0_6m: f64,
    /// Mean of the images' `< 3-interval` fraction over the images with a non-empty mask.
    pub within_3_interval: f64,
    /// Images given.
    pub images: usize,
    /// Images with a non-empty mask (the ones that entered the fraction means).
    pub scored_images: usize,
    /// Images whose MAE is defined (the ones that entered the MAE mean): fewer than
    /// `scored_images` when a prediction has no masked pixel within 100 intervals (all NaN,
    /// say), which reports show.
    pub mae_images: usize,
}

/// Two buffers that should describe the same pixels differ in length.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LengthMismatch {
    /// Length of the first buffer (prediction, or source).
    pub got: usize,
    /// Length it should have.
    pub expected: usize,
}

impl fmt::Display for LengthMismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "has {} values, expected {}", self.got, self.expected)
    }
}

impl std::error::Error for LengthMismatch {}

/// Is `g` a GT depth inside the mask of `range`?
#[inline]
pub fn in_mask(g: f32, range: &ScoreRange) -> bool {
    let g = f64::from(g);
    g.is_finite() && g >= range.d_min && g <= range.d_max
}

/// Scores one prediction against its GT of the same size (row-major, metres).
pub fn image_metrics(
    pred: &[f32],
    gt: &[f32],
    range: &ScoreRange,
) -> Result<ImageMetrics, LengthMismatch> {
    if pred.len() != gt.len() {
        return Err(LengthMismatch {
            got: pred.len(),
            expected: gt.len(),
        });
    }
    let mae_limit = MAE_MAX_INTERVALS * range.interval;
    let mut valid = 0usize;
    let mut mae_n = 0usize;
    let mut abs_sum = 0.0f64;
    let mut near_abs = 0usize;
    let mut near_interval = 0usize;
    for (&e, &g) in pred.iter().zip(gt) {
        if !in_mask(g, range) {
            continue;
        }
        valid += 1;
        let err = (f64::from(e) - f64::from(g)).abs();
        // NaN errors fail every comparison below: dropped from MAE, counted as misses.
        if err < mae_limit {
            mae_n += 1;
            abs_sum += err;
        }
        if err < ABS_THRESHOLD_M {
            near_abs += 1;
        }
        if err / range.interval < INTERVAL_THRESHOLD {
            near_interval += 1;
        }
    }
    let ratio = |n: usize, d: usize| {
        if d == 0 {
            f64::NAN
        } else {
            n as f64 / d as f64
        }
    };
    Ok(ImageMetrics {
        mae_m: if mae_n == 0 {
            f64::NAN
        } else {
            abs_sum / mae_n as f64
        },
        within_0_6m: ratio(near_abs, valid),
        within_3_interval: ratio(near_interval, valid),
        valid_pixels: valid,
        mae_pixels: mae_n,
    })
}

/// Arithmetic mean over images. Images with an empty mask are left out (their metrics are
/// undefined); an image whose masked pixels all have errors >= 100 Δ counts in the fractions
/// but has no MAE to average.
pub fn mean_metrics(images: &[ImageMetrics]) -> MeanMetrics {
    let mean = |get: fn(&ImageMetrics) -> f64| {
        let (sum, n) = images
            .iter()
            .map(get)
            .filter(|v| v.is_finite())
            .fold((0.0f64, 0usize), |(s, n), v| (s + v, n + 1));
        if n == 0 {
            f64::NAN
        } else {
            sum / n as f64
        }
    };
    MeanMetrics {
        mae_m: mean(|m| m.mae_m),
        within_0_6m: mean(|m| m.within_0_6m),
        within_3_interval: mean(|m| m.within_3_interval),
        images: images.len(),
        scored_images: images.iter().filter(|m| m.valid_pixels > 0).count(),
        mae_images: images.iter().filter(|m| m.mae_m.is_finite()).count(),
    }
}

/// Bilinear resize of a row-major `src_w x src_h` map to `dst_w x dst_h`, with half-pixel
/// centres and clamped borders (PyTorch `interpolate(mode="bilinear", align_corners=False)`,
/// the resize the REDNet family applies to predictions before scoring).
///
/// Non-finite source values propagate into the output pixels that touch them.
pub fn resize_bilinear(
    src: &[f32],
    src_w: usize,
    src_h: usize,
    dst_w: usize,
    dst_h: usize,
) -> Result<Vec<f32>, LengthMismatch> {
    let expected = src_w.saturating_mul(src_h);
    if src.len() != expected {
        return Err(LengthMismatch {
            got: src.len(),
            expected,
        });
    }
    if dst_w == 0 || dst_h == 0 {
        return Ok(Vec::new());
    }
    if expected == 0 {
        // Nothing to sample from for a non-empty output.
        return Err(LengthMismatch {
            got: 0,
            expected: 1,
        });
    }
    if src_w == dst_w && src_h == dst_h {
        return Ok(src.to_vec());
    }
    // Per output column: the two source columns and the weight of the right one.
    let taps = |dst: usize, srcn: usize| -> Vec<(usize, usize, f64)> {
        let scale = srcn as f64 / dst as f64;
        (0..dst)
            .map(|i| {
                let x = ((i as f64 + 0.5) * scale - 0.5).max(0.0);
                let x0 = (x.floor() as usize).min(srcn - 1);
                let x1 = (x0 + 1).min(srcn - 1);
                let w = if x1 == x0 { 0.0 } else { x - x0 as f64 };
                (x0, x1, w)
            })
            .collect()
    };
    let cols = taps(dst_w, src_w);
    let rows = taps(dst_h, src_h);
    let mut out = Vec::with_capacity(dst_w * dst_h);
    for &(y0, y1, wy) in &rows {
        let r0 = &src[y0 * src_w..(y0 + 1) * src_w];
        let r1 = &src[y1 * src_w..(y1 + 1) * src_w];
        for &(x0, x1, wx) in &cols {
            let top = lerp(f64::from(r0[x0]), f64::from(r0[x1]), wx);
            let bottom = lerp(f64::from(r1[x0]), f64::from(r1[x1]), wx);
            out.push(lerp(top, bottom, wy) as f32);
        }
    }
    Ok(out)
}

/// `a + (b - a) w`, written so a zero weight never touches `b` (keeps NaN from leaking).
#[inline]
fn lerp(a: f64, b: f64, w: f64) -> f64 {
    if w == 0.0 {
        a
    } else {
        a * (1.0 - w) + b * w
    }
}
