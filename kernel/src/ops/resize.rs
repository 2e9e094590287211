//! Per-channel resizing of `(C, H, W)` maps to `(C, H', W')`, PyTorch `F.interpolate`
//! semantics for modes `nearest` and `bilinear` (sizes given, no `scale_factor`).
//!
//! Source coordinates are computed exactly in integers (a quotient and a remainder), so index
//! selection never suffers rounding; PyTorch evaluates the same formulas in f32, which can only
//! differ where its rounding crosses an integer (never for the 2x / 0.5x ratios the network
//! uses), and then only in the interpolation weight's last bits.
//!
//! - nearest: `src = floor(dst * in / out)`.
//! - bilinear, [`Alignment::HalfPixel`] (`align_corners=False`): `src = (dst + 0.5) in / out
//!   - 0.5`, negative values clamped to 0; taps `floor(src)` and `min(floor(src) + 1, in - 1)`.
//! - bilinear, [`Alignment::Corners`] (`align_corners=True`): `src = dst (in - 1) / (out - 1)`,
//!   and `src = 0` when `out == 1`.

use super::{check_len, checked_product};
use crate::error::{Result, ShapeError};

/// Shape of one resize.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ResizeParams {
    /// Channels `C`, each resized independently.
    pub channels: usize,
    /// Input height.
    pub in_height: usize,
    /// Input width.
    pub in_width: usize,
    /// Output height.
    pub out_height: usize,
    /// Output width.
    pub out_width: usize,
}

/// Where bilinear resizing puts sample positions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Alignment {
    /// Pixel centres at half-integers (`align_corners=False`, PyTorch's default).
    HalfPixel,
    /// The corner pixels of input and output coincide (`align_corners=True`).
    Corners,
}

impl ResizeParams {
    /// Resize `(channels, in_h, in_w)` to `(channels, out_h, out_w)`.
    pub const fn new(
        channels: usize,
        (in_height, in_width): (usize, usize),
        (out_height, out_width): (usize, usize),
    ) -> Self {
        ResizeParams {
            channels,
            in_height,
            in_width,
            out_height,
            out_width,
        }
    }

    /// Validate and return `(input_len, output_len)`.
    ///
    /// # Errors
    /// `ZeroDimension` for any zero field; `Overflow` if a size, or the products
    /// `2 * out * in` the exact coordinate arithmetic needs, do not fit `usize`.
    pub fn lens(&self) -> Result<(usize, usize)> {
        let nonzero = [
            (self.channels, "channels"),
            (self.in_height, "in_height"),
            (self.in_width, "in_width"),
            (self.out_height, "out_height"),
            (self.out_width, "out_width"),
        ];
        for (v, what) in nonzero {
            if v == 0 {
                return Err(ShapeError::ZeroDimension { what }.into());
            }
        }
        // Bounds for the integer coordinate arithmetic in `taps` / `nearest_index`.
        checked_product(&[2, self.out_height, self.in_height])?;
        checked_product(&[2, self.out_width, self.in_width])?;
        Ok((
            checked_product(&[self.channels, self.in_height, self.in_width])?,
            checked_product(&[self.channels, self.out_height, self.out_width])?,
        ))
    }

    fn validate(&self, input: &[f32], out: &[f32]) -> Result<()> {
        let (n_in, n_out) = self.lens()?;
        check_len("resize input", input.len(), n_in)?;
        Ok(check_len("resize output", out.len(), n_out)?)
    }
}

/// `floor(dst * size_in / size_out)`; `dst < size_out`, so the result is `< size_in`.
/// `size_out * size_in` fits `usize` (validated).
#[inline(always)]
fn nearest_index(dst: usize, size_in: usize, size_out: usize) -> usize {
    dst * size_in / size_out
}

/// The two taps and the weight of the second for output index `dst` along one axis.
/// `2 * size_out * size_in` fits `usize` and both sizes are >= 1 (validated).
#[inline(always)]
fn linear_taps(
    dst: usize,
    size_in: usize,
    size_out: usize,
    align: Alignment,
) -> (usize, usize, f32) {
    let (i0, rem, den) = match align {
        Alignment::HalfPixel => {
            // src = ((2 dst + 1) in - out) / (2 out), clamped at 0.
            let num = (2 * dst + 1) * size_in;
            match num.checked_sub(size_out) {
                Some(n) => {
                    let den = 2 * size_out;
                    (n / den, n % den, den)
                }
                None => (0, 0, 1),
            }
        }
        Alignment::Corners => {
            if size_out == 1 {
                (0, 0, 1)
            } else {
                let num = dst * (size_in - 1);
                let den = size_out - 1;
                (num / den, num % den, den)
            }
        }
    };
    // i0 <= in - 1 holds for both formulas; the second tap clamps at the edge.
    let i1 = (i0 + 1).min(size_in - 1);
    (i0, i1, rem as f32 / den as f32)
}

/// Nearest-neighbour resize (PyTorch `mode="nearest"`). `out` is fully overwritten.
///
/// # Errors
/// As [`ResizeParams::lens`], plus `LengthMismatch` for a slice of the wrong length.
pub fn resize_nearest(p: ResizeParams, input: &[f32], out: &mut [f32]) -> Result<()> {
    p.validate(input, out)?;
    let in_plane = p.in_height * p.in_width;
    let out_plane = p.out_height * p.out_width;
    for (src, dst) in input
        .chunks_exact(in_plane)
        .zip(out.chunks_exact_mut(out_plane))
    {
        for (oy, dst_row) in dst.chunks_exact_mut(p.out_width).enumerate() {
            let iy = nearest_index(oy, p.in_height, p.out_height);
            // iy < in_height: the row lies inside this channel's plane.
            let src_row = &src[iy * p.in_width..(iy + 1) * p.in_width];
            for (ox, d) in dst_row.iter_mut().enumerate() {
                *d = src_row[nearest_index(ox, p.in_width, p.out_width)];
            }
        }
    }
    Ok(())
}

/// Bilinear resize (PyTorch `mode="bilinear"`, `align_corners` per `align`). `out` is fully
/// overwritten.
///
/// # Errors
/// As [`ResizeParams::lens`], plus `LengthMismatch` for a slice of the wrong length.
pub fn resize_bilinear(
    p: ResizeParams,
    align: Alignment,
    input: &[f32],
    out: &mut [f32],
) -> Result<()> {
    p.validate(input, out)?;
    let w = p.in_width;
    let in_plane = p.in_height * w;
    let out_plane = p.out_height * p.out_width;
    for (src, dst) in input
        .chunks_exact(in_plane)
        .zip(out.chunks_exact_mut(out_plane))
    {
        for (oy, dst_row) in dst.chunks_exact_mut(p.out_width).enumerate() {
            let (y0, y1, ly) = linear_taps(oy, p.in_height, p.out_height, align);
            // y0, y1 < in_height: both rows lie inside this channel's plane.
            let row0 = &src[y0 * w..(y0 + 1) * w];
            let row1 = &src[y1 * w..(y1 + 1) * w];
            for (ox, d) in dst_row.iter_mut().enumerate() {
                let (x0, x1, lx) = linear_taps(ox, w, p.out_width, align);
                let top = (1.0 - lx) * row0[x0] + lx * row0[x1];
                let bottom = (1.0 - lx) * row1[x0] + lx * row1[x1];
                *d = (1.0 - ly) * top + ly * bottom;
            }
        }
    }
    Ok(())
}
