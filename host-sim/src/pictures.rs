//! Pictures: colourised depth, error maps, normal maps and confidence maps as 8-bit RGB PNG.
//!
//! Colour map: viridis (perceptually uniform, readable in grey and by colour-blind viewers),
//! interpolated in the published 256-entry table as the `colorous` crate carries it. The fixed ranges: depth pictures map `[lo, hi]` (the
//! callers pass the view's `[d_min, d_max]`) linearly to `[0, 1]`, near = dark; error pictures map
//! `[0, scale]` metres; confidence pictures map `[0, 1]`. Invalid pixels (non-finite, or masked
//! out) are black, which viridis never produces (its darkest colour is (68, 1, 84)).
//!
//! Pictures are [`RgbImage`]s; write them with [`crate::dataset::write_image_png`].

use crate::error::{Result, SimError};

pub use crate::dataset::RgbImage;

/// The colour at column `x`, row `y` of `image`, if inside.
pub fn pixel(image: &RgbImage, x: usize, y: usize) -> Option<[u8; 3]> {
    if x >= image.width || y >= image.height {
        return None;
    }
    let i = 3 * (y * image.width + x);
    image.data.get(i..i + 3).map(|p| [p[0], p[1], p[2]])
}

/// The colour of invalid pixels.
pub const INVALID: [u8; 3] = [0, 0, 0];

/// Viridis at `t` (clamped to `[0, 1]`), as 8-bit RGB. NaN maps to [`INVALID`].
pub fn viridis(t: f64) -> [u8; 3] {
    if t.is_nan() {
        return INVALID;
    }
    let c = colorous::VIRIDIS.eval_continuous(t.clamp(0.0, 1.0));
    [c.r, c.g, c.b]
}

fn check_len(what: &str, got: usize, width: usize, height: usize, per_pixel: usize) -> Result<()> {
    let expected = width.saturating_mul(height).saturating_mul(per_pixel);
    if got == expected {
        Ok(())
    } else {
        Err(SimError::Usage(format!(
            "{what} picture: {got} values for {width}x{height} (expected {expected})"
        )))
    }
}

fn map_pixels(
    width: usize,
    height: usize,
    n: usize,
    mut colour: impl FnMut(usize) -> [u8; 3],
) -> RgbImage {
    let mut data = Vec::with_capacity(3 * n);
    for i in 0..n {
        data.extend_from_slice(&colour(i));
    }
    RgbImage {
        width,
        height,
        data,
    }
}

/// Colourised depth: `[lo, hi]` metres -> viridis `[0, 1]` (values outside are clamped);
/// non-finite and non-positive depths (0 = invalid in the WHU layout) are black.
pub fn depth_picture(
    depth: &[f32],
    width: usize,
    height: usize,
    lo: f64,
    hi: f64,
) -> Result<RgbImage> {
    check_len("depth", depth.len(), width, height, 1)?;
    let span = if hi > lo { hi - lo } else { 1.0 };
    Ok(map_pixels(width, height, depth.len(), |i| {
        let d = f64::from(depth[i]);
        if !d.is_finite() || d <= 0.0 {
            INVALID
        } else {
            viridis((d - lo) / span)
        }
    }))
}

/// Error picture: |pred - gt| on `[0, scale_m]` -> viridis; pixels where `valid(gt)` is false
/// or the error is not finite are black.
pub fn error_picture(
    pred: &[f32],
    gt: &[f32],
    width: usize,
    height: usize,
    scale_m: f64,
    valid: impl Fn(f32) -> bool,
) -> Result<RgbImage> {
    check_len("error (prediction)", pred.len(), width, height, 1)?;
    check_len("error (ground truth)", gt.len(), width, height, 1)?;
    let scale = if scale_m > 0.0 { scale_m } else { 1.0 };
    Ok(map_pixels(width, height, pred.len(), |i| {
        let err = (f64::from(pred[i]) - f64::from(gt[i])).abs();
        if !valid(gt[i]) || !err.is_finite() {
            INVALID
        } else {
            viridis(err / scale)
        }
    }))
}

/// Confidence picture: `[0, 1]` -> viridis; non-finite values are black.
pub fn confidence_picture(conf: &[f32], width: usize, height: usize) -> Result<RgbImage> {
    check_len("confidence", conf.len(), width, height, 1)?;
    Ok(map_pixels(width, height, conf.len(), |i| {
        let c = f64::from(conf[i]);
        if c.is_finite() {
            viridis(c)
        } else {
            INVALID
        }
    }))
}

/// Normal picture: interleaved `(nx, ny, nz)` per pixel, each `(n + 1) / 2` -> one 8-bit
/// channel; pixels with a non-finite component are black.
pub fn normal_picture(normals: &[f32], width: usize, height: usize) -> Result<RgbImage> {
    check_len("normal", normals.len(), width, height, 3)?;
    Ok(map_pixels(width, height, normals.len() / 3, |i| {
        let n = &normals[3 * i..3 * i + 3];
        if n.iter().any(|v| !v.is_finite()) {
            return INVALID;
        }
        let ch = |v: f32| ((f64::from(v).clamp(-1.0, 1.0) + 1.0) * 0.5 * 255.0).round() as u8;
        [ch(n[0]), ch(n[1]), ch(n[2])]
    }))
}

/// `values` on `[lo, hi]` under `scale` -> viridis; non-finite values (and, on a log scale,
/// values at or below 0) are black. For maps whose structure a linear depth picture hides,
/// such as the stages' depth ranges (log scale).
pub fn scaled_picture(
    values: &[f32],
    width: usize,
    height: usize,
    (lo, hi): (f64, f64),
    scale: crate::legend::Scale,
) -> Result<RgbImage> {
    check_len("scaled", values.len(), width, height, 1)?;
    Ok(map_pixels(width, height, values.len(), |i| {
        let v = f64::from(values[i]);
        let bad = !v.is_finite() || (scale == crate::legend::Scale::Log && v <= 0.0);
        if bad {
            INVALID
        } else {
            viridis(scale.position(v, lo, hi))
        }
    }))
}

/// The `p_lo` and `p_hi` percentiles (nearest rank, 0..=100) of the finite, positive values
/// (a depth map's valid pixels), or `None` if there are none or they are all equal: a
/// picture's colour range that one outlier cannot flatten.
pub fn percentile_range(values: &[f32], (p_lo, p_hi): (f64, f64)) -> Option<(f64, f64)> {
    let mut v: Vec<f32> = values
        .iter()
        .copied()
        .filter(|d| d.is_finite() && *d > 0.0)
        .collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f32::total_cmp);
    let at = |p: f64| {
        let rank = ((p / 100.0) * v.len() as f64).ceil() as usize;
        f64::from(v[rank.clamp(1, v.len()) - 1])
    };
    let (lo, hi) = (at(p_lo), at(p_hi));
    (hi > lo).then_some((lo, hi))
}

/// Each pixel of `image` repeated `factor x factor` times (half-resolution maps shown at the
/// full resolution beside full-resolution ones).
pub fn upsample(image: &RgbImage, factor: usize) -> RgbImage {
    let f = factor.max(1);
    let (w, h) = (image.width * f, image.height * f);
    let mut data = Vec::with_capacity(3 * w * h);
    for y in 0..h {
        for x in 0..w {
            data.extend_from_slice(&pixel(image, x / f, y / f).unwrap_or(INVALID));
        }
    }
    RgbImage {
        width: w,
        height: h,
        data,
    }
}

/// The colour of the gaps between a [`panel`]'s pictures.
pub const GAP_COLOUR: [u8; 3] = [255, 255, 255];

/// `pictures` side by side in rows of `cols`, `gap` pixels of [`GAP_COLOUR`] between them; every
/// picture must have the first one's size (a missing one, `None`, leaves its cell white).
///
/// # Errors
/// `Usage` if the pictures differ in size or there are none.
pub fn panel(pictures: &[Option<&RgbImage>], cols: usize, gap: usize) -> Result<RgbImage> {
    let first = pictures
        .iter()
        .flatten()
        .next()
        .ok_or_else(|| SimError::Usage("panel: no pictures".into()))?;
    let (pw, ph) = (first.width, first.height);
    if let Some(p) = pictures
        .iter()
        .flatten()
        .find(|p| (p.width, p.height) != (pw, ph))
    {
        return Err(SimError::Usage(format!(
            "panel: a {}x{} picture beside {pw}x{ph} ones",
            p.width, p.height
        )));
    }
    let cols = cols.clamp(1, pictures.len());
    let rows = pictures.len().div_ceil(cols);
    let (w, h) = (cols * pw + (cols - 1) * gap, rows * ph + (rows - 1) * gap);
    let mut out = RgbImage {
        width: w,
        height: h,
        data: GAP_COLOUR.repeat(w * h),
    };
    for (i, p) in pictures.iter().enumerate() {
        let Some(p) = p else { continue };
        let (x0, y0) = ((i % cols) * (pw + gap), (i / cols) * (ph + gap));
        for y in 0..ph {
            let src = &p.data[3 * y * pw..3 * (y + 1) * pw];
            let at = 3 * ((y0 + y) * w + x0);
            out.data[at..at + 3 * pw].copy_from_slice(src);
        }
    }
    Ok(out)
}
