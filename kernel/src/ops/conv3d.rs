//! 3-D convolution over dense `(C, D, H, W)` volumes with a `(kd, 1, 1)` kernel: mixes channels
//! and depth taps, never neighbouring pixels. This covers GoMVS's pixel-wise view-weight net
//! (`1x1x1`) and the `(3,1,1)` convolution after each GCA/NCA gather (docs/design-notes.md
//! N3, N4).
//!
//! PyTorch `Conv3d` semantics with stride 1 and padding `(pad_d, 0, 0)` (zeros): weight layout
//! `[out, in, kd, 1, 1]`, output depth `D + 2 pad_d - kd + 1`, output `(C_out, D_out, H, W)`.
//! Any `kd >= 1` is accepted.

use super::conv2d::FusedActivation;
use super::{check_len, checked_product};
use crate::error::{Result, ShapeError};
use crate::weights::Weights;

/// Shape of one `(kd, 1, 1)` 3-D convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Conv3dParams {
    /// Input channels.
    pub in_channels: usize,
    /// Output channels.
    pub out_channels: usize,
    /// Input depth `D`.
    pub depth: usize,
    /// Height `H` (unchanged by the op).
    pub height: usize,
    /// Width `W` (unchanged by the op).
    pub width: usize,
    /// Kernel extent along depth (1 or 3 in the network).
    pub kernel_d: usize,
    /// Zero padding before and after along depth.
    pub pad_d: usize,
    /// Activation fused into the output write.
    pub activation: FusedActivation,
}

impl Conv3dParams {
    /// A `1x1x1` convolution (pure channel mixing).
    pub const fn pointwise(
        in_channels: usize,
        out_channels: usize,
        depth: usize,
        height: usize,
        width: usize,
    ) -> Self {
        Conv3dParams {
            in_channels,
            out_channels,
            depth,
            height,
            width,
            kernel_d: 1,
            pad_d: 0,
            activation: FusedActivation::Identity,
        }
    }

    /// A `(3,1,1)` convolution with zero padding 1 along depth (depth preserved).
    pub const fn depth3(
        in_channels: usize,
        out_channels: usize,
        depth: usize,
        height: usize,
        width: usize,
    ) -> Self {
        Conv3dParams {
            kernel_d: 3,
            pad_d: 1,
            ..Self::pointwise(in_channels, out_channels, depth, height, width)
        }
    }

    /// The same convolution with `activation` fused into the output write.
    pub const fn with_activation(mut self, activation: FusedActivation) -> Self {
        self.activation = activation;
        self
    }

    /// Output depth `D + 2 pad_d - kd + 1`, after validating every parameter.
    ///
    /// # Errors
    /// `ZeroDimension` for a zero channel count, size or kernel; `KernelExceedsInput` if
    /// `kd > D + 2 pad_d`; `Overflow` if a size does not fit `usize`.
    pub fn output_depth(&self) -> Result<usize> {
        Ok(self.geometry()?.out_d)
    }

    /// Elements of the output volume, `C_out * D_out * H * W`.
    ///
    /// # Errors
    /// As [`Conv3dParams::output_depth`].
    pub fn output_len(&self) -> Result<usize> {
        Ok(self.geometry()?.output_len)
    }

    fn geometry(&self) -> Result<Geometry> {
        let nonzero = [
            (self.in_channels, "in_channels"),
            (self.out_channels, "out_channels"),
            (self.depth, "depth"),
            (self.height, "height"),
            (self.width, "width"),
            (self.kernel_d, "kernel_d"),
        ];
        for (v, what) in nonzero {
            if v == 0 {
                return Err(ShapeError::ZeroDimension { what }.into());
            }
        }
        let padded = self
            .pad_d
            .checked_mul(2)
            .and_then(|p| p.checked_add(self.depth))
            .ok_or(ShapeError::Overflow)?;
        if self.kernel_d > padded {
            return Err(ShapeError::KernelExceedsInput {
                what: "depth",
                span: self.kernel_d,
                input: padded,
            }
            .into());
        }
        let out_d = padded - self.kernel_d + 1;
        let plane = checked_product(&[self.height, self.width])?;
        let row_len = checked_product(&[self.in_channels, self.kernel_d])?;
        Ok(Geometry {
            out_d,
            plane,
            row_len,
            input_len: checked_product(&[self.in_channels, self.depth, plane])?,
            weight_len: checked_product(&[self.out_channels, row_len])?,
            output_len: checked_product(&[self.out_channels, out_d, plane])?,
        })
    }
}

#[derive(Debug, Clone, Copy)]
struct Geometry {
    out_d: usize,
    plane: usize,
    row_len: usize,
    input_len: usize,
    weight_len: usize,
    output_len: usize,
}

/// `(kd, 1, 1)` convolution. `input` is `(C_in, D, H, W)`, `weights` `[C_out, C_in, kd, 1, 1]`,
/// `bias` `C_out` values, `out` `(C_out, D_out, H, W)` and fully overwritten.
///
/// Each output depth slice is seeded with the bias and accumulates whole `H x W` input slices
/// scaled by one weight (a contiguous run the compiler vectorises); depth taps that fall in the
/// zero padding are skipped.
///
/// # Errors
/// Everything [`Conv3dParams::output_depth`] reports, `LengthMismatch` for a slice or weight
/// tensor of the wrong length, `Unsupported` if int8 scales do not split the weights into whole
/// output channels. Nothing is written on error.
pub fn conv3d(
    p: Conv3dParams,
    input: &[f32],
    weights: Weights<'_>,
    bias: Option<&[f32]>,
    out: &mut [f32],
) -> Result<()> {
    let g = p.geometry()?;
    check_len("conv3d input", input.len(), g.input_len)?;
    check_len("conv3d weights", weights.len(), g.weight_len)?;
    if let Some(b) = bias {
        check_len("conv3d bias", b.len(), p.out_channels)?;
    }
    check_len("conv3d output", out.len(), g.output_len)?;
    let not_one_row = ShapeError::Unsupported {
        what: "int8 weight scales per output channel",
        got: 0,
    };
    for o in 0..p.out_channels {
        if weights.row(o * g.row_len, g.row_len).is_none() {
            return Err(not_one_row.into());
        }
    }

    let in_volume = p.depth * g.plane;
    for (o, out_vol) in out.chunks_exact_mut(g.out_d * g.plane).enumerate() {
        let Some(row) = weights.row(o * g.row_len, g.row_len) else {
            return Err(not_one_row.into()); // ruled out above
        };
        let b = bias.map_or(0.0, |b| b[o]);
        for (z, out_slice) in out_vol.chunks_exact_mut(g.plane).enumerate() {
            out_slice.fill(b);
            for ci in 0..p.in_channels {
                for kz in 0..p.kernel_d {
                    // Source depth z + kz - pad_d, skipped when it falls in the padding.
                    let Some(iz) = (z + kz).checked_sub(p.pad_d).filter(|&iz| iz < p.depth) else {
                        continue;
                    };
                    let tap = row.at(ci * p.kernel_d + kz);
                    let start = ci * in_volume + iz * g.plane;
                    // ci < C_in, iz < D: inside the validated input.
                    let src = &input[start..start + g.plane];
                    for (d, &x) in out_slice.iter_mut().zip(src) {
                        *d += tap * x;
                    }
                }
            }
            for v in out_slice.iter_mut() {
                *v = p.activation.apply(*v);
            }
        }
    }
    Ok(())
}
