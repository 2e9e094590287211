//! Pixel shuffle (PyTorch `pixel_shuffle`): `(C r², [D,] H, W) -> (C, [D,] H r, W r)`.
//!
//! Input channel `o r² + a r + b` at pixel `(i, j)` goes to output channel `o` at pixel
//! `(r i + a, r j + b)`: `a` is the row sub-offset, `b` the column sub-offset. The 3-D form
//! applies the same map to every depth slice of a `(C r², D, H, W)` volume, as GoMVS's
//! up-convolution does (docs/design-notes.md N4); the 2-D form is the same call with
//! `depth = 1` (the memory layouts coincide).

use super::{check_len, checked_product};
use crate::error::{Result, ShapeError};

/// Shape of one pixel shuffle, described by its output channel count and input sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PixelShuffleParams {
    /// Output channels `C` (the input has `C r²`).
    pub out_channels: usize,
    /// Depth slices `D` (1 for a plain `(C r², H, W)` map).
    pub depth: usize,
    /// Input height `H`.
    pub in_height: usize,
    /// Input width `W`.
    pub in_width: usize,
    /// Upscale factor `r`.
    pub factor: usize,
}

impl PixelShuffleParams {
    /// A 2-D shuffle of a `(C r², H, W)` map.
    pub const fn planar(
        out_channels: usize,
        in_height: usize,
        in_width: usize,
        factor: usize,
    ) -> Self {
        PixelShuffleParams {
            out_channels,
            depth: 1,
            in_height,
            in_width,
            factor,
        }
    }

    /// A 3-D shuffle of a `(C r², D, H, W)` volume, slice by slice.
    pub const fn volume(
        out_channels: usize,
        depth: usize,
        in_height: usize,
        in_width: usize,
        factor: usize,
    ) -> Self {
        PixelShuffleParams {
            out_channels,
            depth,
            in_height,
            in_width,
            factor,
        }
    }

    /// Elements in (and out; the shuffle only moves them): `C r² D H W`.
    ///
    /// # Errors
    /// `ZeroDimension` for any zero field, `Overflow` if the size does not fit `usize`.
    pub fn element_count(&self) -> Result<usize> {
        let nonzero = [
            (self.out_channels, "out_channels"),
            (self.depth, "depth"),
            (self.in_height, "in_height"),
            (self.in_width, "in_width"),
            (self.factor, "factor"),
        ];
        for (v, what) in nonzero {
            if v == 0 {
                return Err(ShapeError::ZeroDimension { what }.into());
            }
        }
        checked_product(&[
            self.out_channels,
            self.factor,
            self.factor,
            self.depth,
            self.in_height,
            self.in_width,
        ])
    }
}

/// Pixel shuffle of `input` (`(C r², D, H, W)`) into `out` (`(C, D, H r, W r)`), every element
/// written exactly once.
///
/// # Errors
/// As [`PixelShuffleParams::element_count`], plus `LengthMismatch` if either slice has another length.
pub fn pixel_shuffle(p: PixelShuffleParams, input: &[f32], out: &mut [f32]) -> Result<()> {
    let n = p.element_count()?;
    check_len("pixel_shuffle input", input.len(), n)?;
    check_len("pixel_shuffle output", out.len(), n)?;
    let r = p.factor;
    let (h, w) = (p.in_height, p.in_width);
    let in_plane = h * w;
    let out_w = w * r;
    let out_plane = in_plane * r * r;
    for o in 0..p.out_channels {
        for a in 0..r {
            for b in 0..r {
                let c_in = (o * r + a) * r + b;
                for z in 0..p.depth {
                    let src_base = (c_in * p.depth + z) * in_plane;
                    let dst_base = (o * p.depth + z) * out_plane;
                    for i in 0..h {
                        // All indices are below the validated product C r² D H W.
                        let src = &input[src_base + i * w..src_base + (i + 1) * w];
                        let dst_row = dst_base + (r * i + a) * out_w;
                        let dst = &mut out[dst_row..dst_row + out_w];
                        for (d, &x) in dst.iter_mut().skip(b).step_by(r).zip(src) {
                            *d = x;
                        }
                    }
                }
            }
        }
    }
    Ok(())
}
