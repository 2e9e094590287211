//! 2-D convolution over dense channel-first `(C, H, W)` maps with PyTorch `Conv2d` semantics.
//!
//! - Weight layout `[out, in / groups, kh, kw]`, output-channel major, in any [`Weights`]
//!   precision (every dtype goes through [`Weights::row`] and [`Row::at`]).
//! - Output size per axis: `floor((in + 2 p - d (k - 1) - 1) / s) + 1` (see
//!   [`Conv2dParams::output_dims`]).
//! - Any kernel size >= 1 (odd or even: the formula above and the padded-coordinate sampling
//!   are the same as PyTorch's for both), any stride >= 1, any dilation >= 1, symmetric padding
//!   `p` per axis filled by [`PadMode::Zero`] or [`PadMode::Replicate`] (edge clamp, PyTorch
//!   `padding_mode="replicate"`), groups dividing both channel counts (depthwise:
//!   `groups == in == out`), optional bias and an optional fused [`FusedActivation`].
//!
//! Two entry points share one validation: [`conv2d_reference`], the plain scalar loop nest that
//! defines the result, and [`conv2d`], a row-blocked path that the compiler vectorises. They
//! agree to f32 rounding (the summation order differs), and each is deterministic.

use super::{check_len, checked_product};
use crate::error::{Error, Result, ShapeError};
use crate::simd::{run_task, Isa, VectorTask, Vectors};
use crate::weights::{Row, Weights};

/// How samples outside the input map are filled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PadMode {
    /// Zeros (PyTorch `padding_mode="zeros"`).
    Zero,
    /// The nearest edge sample (PyTorch `padding_mode="replicate"`).
    Replicate,
}

/// Activation applied to each output value as it is written (after the bias).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum FusedActivation {
    /// No activation.
    Identity,
    /// `max(x, 0)`; NaN stays NaN, as in PyTorch.
    Relu,
}

impl FusedActivation {
    /// Apply the activation to one value.
    #[inline(always)]
    pub fn apply(self, v: f32) -> f32 {
        match self {
            FusedActivation::Identity => v,
            // Written as a comparison (not `max`) so NaN propagates like `torch.relu`.
            FusedActivation::Relu => {
                if v < 0.0 {
                    0.0
                } else {
                    v
                }
            }
        }
    }
}

/// Shape and hyper-parameters of one 2-D convolution. Build with [`Conv2dParams::new`] and the
/// `with_*` methods, or fill the fields directly.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Conv2dParams {
    /// Input channels `C_in`.
    pub in_channels: usize,
    /// Output channels `C_out`.
    pub out_channels: usize,
    /// Input height `H`.
    pub in_height: usize,
    /// Input width `W`.
    pub in_width: usize,
    /// Kernel height `kh`.
    pub kernel_h: usize,
    /// Kernel width `kw`.
    pub kernel_w: usize,
    /// Vertical stride.
    pub stride_h: usize,
    /// Horizontal stride.
    pub stride_w: usize,
    /// Padding added above and below.
    pub pad_h: usize,
    /// Padding added left and right.
    pub pad_w: usize,
    /// Vertical dilation (1 = dense kernel).
    pub dilation_h: usize,
    /// Horizontal dilation (1 = dense kernel).
    pub dilation_w: usize,
    /// Channel groups; must divide both channel counts.
    pub groups: usize,
    /// How the padding is filled.
    pub pad_mode: PadMode,
    /// Activation fused into the output write.
    pub activation: FusedActivation,
}

impl Conv2dParams {
    /// A square `kernel x kernel` convolution with equal stride and padding on both axes,
    /// dilation 1, one group, zero padding, no activation.
    pub const fn new(
        in_channels: usize,
        out_channels: usize,
        in_height: usize,
        in_width: usize,
        kernel: usize,
        stride: usize,
        pad: usize,
    ) -> Self {
        Conv2dParams {
            in_channels,
            out_channels,
            in_height,
            in_width,
            kernel_h: kernel,
            kernel_w: kernel,
            stride_h: stride,
            stride_w: stride,
            pad_h: pad,
            pad_w: pad,
            dilation_h: 1,
            dilation_w: 1,
            groups: 1,
            pad_mode: PadMode::Zero,
            activation: FusedActivation::Identity,
        }
    }

    /// The same convolution with `groups` channel groups.
    pub const fn with_groups(mut self, groups: usize) -> Self {
        self.groups = groups;
        self
    }

    /// The same convolution with dilation `dilation` on both axes.
    pub const fn with_dilation(mut self, dilation: usize) -> Self {
        self.dilation_h = dilation;
        self.dilation_w = dilation;
        self
    }

    /// The same convolution with padding filled by `mode`.
    pub const fn with_pad_mode(mut self, mode: PadMode) -> Self {
        self.pad_mode = mode;
        self
    }

    /// The same convolution with `activation` fused into the output write.
    pub const fn with_activation(mut self, activation: FusedActivation) -> Self {
        self.activation = activation;
        self
    }

    /// Output `(height, width)`, after validating every scalar parameter.
    ///
    /// # Errors
    /// `ZeroDimension` for a zero channel count, size, kernel, stride, dilation or group count;
    /// `Unsupported { what: "groups" }` if groups do not divide both channel counts;
    /// `KernelExceedsInput` if the dilated kernel is larger than the padded input;
    /// `Overflow` if a size does not fit `usize`.
    pub fn output_dims(&self) -> Result<(usize, usize)> {
        let g = self.geometry()?;
        Ok((g.out_h, g.out_w))
    }

    /// Elements of the input map, `C_in * H * W`.
    ///
    /// # Errors
    /// As [`Conv2dParams::output_dims`].
    pub fn input_len(&self) -> Result<usize> {
        Ok(self.geometry()?.input_len)
    }

    /// Elements of the weight tensor, `C_out * C_in / groups * kh * kw`.
    ///
    /// # Errors
    /// As [`Conv2dParams::output_dims`].
    pub fn weight_len(&self) -> Result<usize> {
        Ok(self.geometry()?.weight_len)
    }

    /// Elements of the output map, `C_out * out_h * out_w`.
    ///
    /// # Errors
    /// As [`Conv2dParams::output_dims`].
    pub fn output_len(&self) -> Result<usize> {
        Ok(self.geometry()?.output_len)
    }

    /// Multiply-accumulates of one run, `output_len * C_in / groups * kh * kw`.
    ///
    /// # Errors
    /// As [`Conv2dParams::output_dims`].
    pub fn macs(&self) -> Result<usize> {
        let g = self.geometry()?;
        g.output_len
            .checked_mul(g.row_len)
            .ok_or(Error::Shape(ShapeError::Overflow))
    }

    /// Validate the scalar parameters and derive every size the loops use.
    fn geometry(&self) -> Result<Geometry> {
        let nonzero = [
            (self.in_channels, "in_channels"),
            (self.out_channels, "out_channels"),
            (self.in_height, "in_height"),
            (self.in_width, "in_width"),
            (self.kernel_h, "kernel_h"),
            (self.kernel_w, "kernel_w"),
            (self.stride_h, "stride_h"),
            (self.stride_w, "stride_w"),
            (self.dilation_h, "dilation_h"),
            (self.dilation_w, "dilation_w"),
            (self.groups, "groups"),
        ];
        for (v, what) in nonzero {
            if v == 0 {
                return Err(ShapeError::ZeroDimension { what }.into());
            }
        }
        if !self.in_channels.is_multiple_of(self.groups)
            || !self.out_channels.is_multiple_of(self.groups)
        {
            return Err(ShapeError::Unsupported {
                what: "groups",
                got: self.groups,
            }
            .into());
        }
        let out_h = axis_output(
            "height",
            self.in_height,
            self.kernel_h,
            self.stride_h,
            self.pad_h,
            self.dilation_h,
        )?;
        let out_w = axis_output(
            "width",
            self.in_width,
            self.kernel_w,
            self.stride_w,
            self.pad_w,
            self.dilation_w,
        )?;
        let in_per_group = self.in_channels / self.groups;
        let out_per_group = self.out_channels / self.groups;
        let row_len = checked_product(&[in_per_group, self.kernel_h, self.kernel_w])?;
        Ok(Geometry {
            out_h,
            out_w,
            in_per_group,
            out_per_group,
            row_len,
            input_len: checked_product(&[self.in_channels, self.in_height, self.in_width])?,
            weight_len: checked_product(&[self.out_channels, row_len])?,
            output_len: checked_product(&[self.out_channels, out_h, out_w])?,
        })
    }

    /// The one validation both entry points run: parameters, then every slice length, then
    /// that each output channel's weights form one [`Row`].
    fn validate(
        &self,
        input: &[f32],
        weights: &Weights<'_>,
        bias: Option<&[f32]>,
        out: &[f32],
    ) -> Result<Geometry> {
        let g = self.geometry()?;
        check_len("conv2d input", input.len(), g.input_len)?;
        check_len("conv2d weights", weights.len(), g.weight_len)?;
        if let Some(b) = bias {
            check_len("conv2d bias", b.len(), self.out_channels)?;
        }
        check_len("conv2d output", out.len(), g.output_len)?;
        for o in 0..self.out_channels {
            // In range: o * row_len < weight_len, which did not overflow.
            if weights.row(o * g.row_len, g.row_len).is_none() {
                return Err(NOT_ONE_ROW.into());
            }
        }
        Ok(g)
    }
}

/// Returned when int8 scale groups do not line up with output channels (the weight tensor has
/// the right length but a channel's run would straddle two scales).
const NOT_ONE_ROW: ShapeError = ShapeError::Unsupported {
    what: "int8 weight scales per output channel",
    got: 0,
};

/// Sizes derived once by [`Conv2dParams::geometry`].
#[derive(Debug, Clone, Copy)]
struct Geometry {
    out_h: usize,
    out_w: usize,
    in_per_group: usize,
    out_per_group: usize,
    /// Weights per output channel: `in_per_group * kh * kw`.
    row_len: usize,
    input_len: usize,
    weight_len: usize,
    output_len: usize,
}

/// Output samples along one axis: `floor((size + 2 pad - span) / stride) + 1`, where
/// `span = dilation (kernel - 1) + 1`. Callers have ruled out zero kernel and stride.
fn axis_output(
    what: &'static str,
    size: usize,
    kernel: usize,
    stride: usize,
    pad: usize,
    dilation: usize,
) -> Result<usize> {
    let padded = pad
        .checked_mul(2)
        .and_then(|p2| p2.checked_add(size))
        .ok_or(ShapeError::Overflow)?;
    let span = dilation
        .checked_mul(kernel - 1)
        .and_then(|s| s.checked_add(1))
        .ok_or(ShapeError::Overflow)?;
    if span > padded {
        return Err(ShapeError::KernelExceedsInput {
            what,
            span,
            input: padded,
        }
        .into());
    }
    Ok((padded - span) / stride + 1)
}

/// Map a coordinate in the padded frame to an input index: `None` for a zero-padded sample.
/// `size >= 1` (validated).
#[inline(always)]
fn source_index(padded: usize, pad: usize, size: usize, mode: PadMode) -> Option<usize> {
    match mode {
        PadMode::Zero => padded.checked_sub(pad).filter(|&i| i < size),
        PadMode::Replicate => Some(padded.saturating_sub(pad).min(size - 1)),
    }
}

/// Scalar reference convolution: one output value at a time, every tap through
/// [`Row::at`]. This defines the operator; [`conv2d`] is checked against it.
///
/// `input` is `(C_in, H, W)`, `weights` `[C_out, C_in / groups, kh, kw]`, `bias` `C_out`
/// values, `out` `(C_out, out_h, out_w)` and fully overwritten.
///
/// # Errors
/// Everything [`Conv2dParams::output_dims`] reports, plus `LengthMismatch` for any slice (or
/// weight tensor) of the wrong length and `Unsupported` if int8 scales do not split the weights
/// into whole output channels. Nothing is written on error.
pub fn conv2d_reference(
    p: Conv2dParams,
    input: &[f32],
    weights: Weights<'_>,
    bias: Option<&[f32]>,
    out: &mut [f32],
) -> Result<()> {
    let g = p.validate(input, &weights, bias, out)?;
    let (h, w) = (p.in_height, p.in_width);
    let plane = h * w;
    for o in 0..p.out_channels {
        let Some(row) = weights.row(o * g.row_len, g.row_len) else {
            return Err(NOT_ONE_ROW.into()); // ruled out by `validate`
        };
        let first_in = (o / g.out_per_group) * g.in_per_group;
        let b = bias.map_or(0.0, |b| b[o]);
        for oy in 0..g.out_h {
            for ox in 0..g.out_w {
                let mut acc = 0.0f32;
                for cl in 0..g.in_per_group {
                    let base = (first_in + cl) * plane;
                    for ky in 0..p.kernel_h {
                        let py = oy * p.stride_h + ky * p.dilation_h;
                        let Some(iy) = source_index(py, p.pad_h, h, p.pad_mode) else {
                            continue;
                        };
                        for kx in 0..p.kernel_w {
                            let px = ox * p.stride_w + kx * p.dilation_w;
                            let Some(ix) = source_index(px, p.pad_w, w, p.pad_mode) else {
                                continue;
                            };
                            let tap = row.at((cl * p.kernel_h + ky) * p.kernel_w + kx);
                            // iy < H, ix < W, first_in + cl < C_in: inside the validated input.
                            acc += tap * input[base + iy * w + ix];
                        }
                    }
                }
                out[(o * g.out_h + oy) * g.out_w + ox] = p.activation.apply(acc + b);
            }
        }
    }
    Ok(())
}

/// Convolution, fast path: same contract and result (to f32 rounding) as
/// [`conv2d_reference`].
///
/// Three strategies, picked from the shape (all exercised by the same tests):
/// - 1x1, stride 1, no padding: a per-pixel channel mix over contiguous plane blocks.
/// - horizontal stride 1 or 2 with at least [`TILE`] interior columns and at most
///   [`MAX_TILED_TAPS`] weights per output channel: the channel's weights are dequantised once
///   into a stack buffer, and [`TILE`] adjacent outputs accumulate in registers over every tap
///   (the compiler vectorises the fixed-size tile); only the few border columns, whose taps
///   reach into the padding, are computed one by one.
/// - otherwise, row by row: the output row is seeded with the bias, then for every
///   (input channel, ky, kx) tap the matching input row is scaled and added in one contiguous
///   (or stride-2 paired) run over the columns whose sample lies inside the image; only the
///   border columns take the padding rule.
///
/// # Errors
/// As [`conv2d_reference`].
pub fn conv2d(
    p: Conv2dParams,
    input: &[f32],
    weights: Weights<'_>,
    bias: Option<&[f32]>,
    out: &mut [f32],
) -> Result<()> {
    let g = p.validate(input, &weights, bias, out)?;
    crate::profile::macs(&[g.out_h, g.out_w, p.out_channels, g.row_len]);
    let task = FastConv {
        p,
        g,
        input,
        weights,
        bias,
        out,
    };
    run_task(Isa::best(), task)?
}

/// One validated call of [`conv2d`], as a [`VectorTask`]: the strategies compile inside the
/// chosen instruction set's target-feature function, so their fixed-size tiles and row runs
/// are vectorised for its registers (AVX2 on a host that has it, the baseline otherwise).
struct FastConv<'c> {
    p: Conv2dParams,
    g: Geometry,
    input: &'c [f32],
    weights: Weights<'c>,
    bias: Option<&'c [f32]>,
    out: &'c mut [f32],
}

impl VectorTask for FastConv<'_> {
    type Output = Result<()>;

    #[inline(always)]
    fn run<V: Vectors>(self, _v: V) -> Result<()> {
        let FastConv {
            p,
            g,
            input,
            weights,
            bias,
            out,
        } = self;
        conv2d_validated(p, &g, input, weights, bias, out)
    }
}

/// [`conv2d`] after `validate`: the strategy for the shape.
#[inline(always)]
fn conv2d_validated(
    p: Conv2dParams,
    g: &Geometry,
    input: &[f32],
    weights: Weights<'_>,
    bias: Option<&[f32]>,
    out: &mut [f32],
) -> Result<()> {
    let unit = |k: usize, s: usize, pad: usize| k == 1 && s == 1 && pad == 0;
    if unit(p.kernel_h, p.stride_h, p.pad_h) && unit(p.kernel_w, p.stride_w, p.pad_w) {
        return pointwise(&p, g, input, &weights, bias, out);
    }
    if (p.stride_w == 1 || p.stride_w == 2) && g.row_len <= MAX_TILED_TAPS {
        let cols = interior_columns(&p, g.out_w);
        if cols.1 - cols.0 >= TILE {
            return if p.stride_w == 1 {
                tiled::<1>(&p, g, cols, input, &weights, bias, out)
            } else {
                tiled::<2>(&p, g, cols, input, &weights, bias, out)
            };
        }
    }
    let (h, w) = (p.in_height, p.in_width);
    let plane = h * w;
    let out_plane = g.out_h * g.out_w;
    for (o, out_map) in out.chunks_exact_mut(out_plane).enumerate() {
        let Some(row) = weights.row(o * g.row_len, g.row_len) else {
            return Err(NOT_ONE_ROW.into()); // ruled out by `validate`
        };
        let first_in = (o / g.out_per_group) * g.in_per_group;
        let b = bias.map_or(0.0, |b| b[o]);
        for (oy, out_row) in out_map.chunks_exact_mut(g.out_w).enumerate() {
            out_row.fill(b);
            for cl in 0..g.in_per_group {
                let base = (first_in + cl) * plane;
                for ky in 0..p.kernel_h {
                    let py = oy * p.stride_h + ky * p.dilation_h;
                    let Some(iy) = source_index(py, p.pad_h, h, p.pad_mode) else {
                        continue;
                    };
                    // The row lies inside the validated input: iy < H, channel < C_in.
                    let in_row = &input[base + iy * w..base + (iy + 1) * w];
                    let taps = (cl * p.kernel_h + ky) * p.kernel_w;
                    for kx in 0..p.kernel_w {
                        add_scaled_row(&p, row, taps + kx, kx, in_row, out_row);
                    }
                }
            }
            for v in out_row.iter_mut() {
                *v = p.activation.apply(*v);
            }
        }
    }
    Ok(())
}

/// Adjacent outputs the tiled strategy of [`conv2d`] accumulates in registers.
pub const TILE: usize = 16;

/// Most weights per output channel (`C_in / groups * kh * kw`) the tiled strategy of
/// [`conv2d`] dequantises onto the stack (2.25 KiB); larger layers take the row strategy.
pub const MAX_TILED_TAPS: usize = 576;

/// The output columns `[lo, hi)` whose every kernel column samples inside the image
/// (`pad <= ox s` and `ox s + (kw - 1) d - pad < W`).
#[inline(always)]
fn interior_columns(p: &Conv2dParams, out_w: usize) -> (usize, usize) {
    let s = p.stride_w;
    let span = (p.kernel_w - 1) * p.dilation_w; // <= W + 2 pad: validated
    let lo = p.pad_w.div_ceil(s).min(out_w);
    let hi = (p.in_width + p.pad_w)
        .saturating_sub(span)
        .div_ceil(s)
        .min(out_w)
        .max(lo);
    (lo, hi)
}

/// Most output channels [`tiled`] runs at once: each keeps [`TILE`] accumulators live. On
/// 32-bit Arm (the Cortex-M7's 32 single-precision registers) one channel's 16 already fill
/// half of them, and blocks of four spilled to the stack: the firmware's network tile took
/// 25 % more instructions (docs/firmware.md).
#[cfg(not(target_arch = "arm"))]
const MAX_CHANNEL_BLOCK: usize = 4;
#[cfg(target_arch = "arm")]
const MAX_CHANNEL_BLOCK: usize = 1;

/// The tiled strategy of [`conv2d`] for horizontal stride `S` (`p.stride_w == S`,
/// `cols.1 - cols.0 >= TILE`, `row_len <= MAX_TILED_TAPS`): output channels in blocks of
/// four or two where their group and the tap buffer allow, so each input run loaded for a
/// tap feeds that many accumulator tiles (one channel at a time, the loop was bound by its
/// loads and by one add chain per tile).
#[inline(always)]
fn tiled<const S: usize>(
    p: &Conv2dParams,
    g: &Geometry,
    cols: (usize, usize),
    input: &[f32],
    weights: &Weights<'_>,
    bias: Option<&[f32]>,
    out: &mut [f32],
) -> Result<()> {
    // A block never straddles two groups (it divides the outputs per group), and its
    // weights fit the stack buffer.
    let fits = |n: usize| {
        n <= MAX_CHANNEL_BLOCK
            && g.out_per_group.is_multiple_of(n)
            && n * g.row_len <= MAX_TILED_TAPS
    };
    let block = if fits(4) {
        4
    } else if fits(2) {
        2
    } else {
        1
    };
    let out_plane = g.out_h * g.out_w;
    let wb = (weights, bias);
    for (k, maps) in out.chunks_exact_mut(block * out_plane).enumerate() {
        let o0 = k * block;
        match block {
            4 => tiled_block::<S, 4>(p, g, cols, input, wb, (o0, maps))?,
            2 => tiled_block::<S, 2>(p, g, cols, input, wb, (o0, maps))?,
            _ => tiled_block::<S, 1>(p, g, cols, input, wb, (o0, maps))?,
        }
    }
    Ok(())
}

/// [`tiled`] for the `B` output channels from `o0` (one group's), whose maps are `maps`.
/// Each output's sum runs in the same order as one channel at a time, so the values do not
/// depend on `B`.
#[inline(always)]
fn tiled_block<const S: usize, const B: usize>(
    p: &Conv2dParams,
    g: &Geometry,
    (lo, hi): (usize, usize),
    input: &[f32],
    (weights, bias): (&Weights<'_>, Option<&[f32]>),
    (o0, maps): (usize, &mut [f32]),
) -> Result<()> {
    let (h, w) = (p.in_height, p.in_width);
    let (kh, kw, dil) = (p.kernel_h, p.kernel_w, p.dilation_w);
    let plane = h * w;
    let out_plane = g.out_h * g.out_w;
    let n = g.row_len;
    let mut buf = [0.0f32; MAX_TILED_TAPS];
    // B n <= MAX_TILED_TAPS: checked by `tiled`. Channel q's taps are `taps[q n..]`.
    let taps = buf.get_mut(..B * n).ok_or(NOT_ONE_ROW)?;
    let mut b = [0.0f32; B];
    for (q, (t, bq)) in taps.chunks_exact_mut(n).zip(b.iter_mut()).enumerate() {
        let Some(row) = weights.row((o0 + q) * n, n) else {
            return Err(NOT_ONE_ROW.into()); // ruled out by `validate`
        };
        for (j, t) in t.iter_mut().enumerate() {
            *t = row.at(j);
        }
        *bq = bias.map_or(0.0, |b| b[o0 + q]);
    }
    let taps = &*taps;
    let first_in = (o0 / g.out_per_group) * g.in_per_group;
    for oy in 0..g.out_h {
        // Interior tiles; the last one is shifted left to end at `hi` (it recomputes a few
        // columns with the same arithmetic, so the values are unchanged).
        let mut next = lo;
        while next < hi {
            let start = next.min(hi - TILE);
            let mut acc: [[f32; TILE]; B] = core::array::from_fn(|q| [b[q]; TILE]);
            for cl in 0..g.in_per_group {
                let base = (first_in + cl) * plane;
                for ky in 0..kh {
                    let py = oy * p.stride_h + ky * p.dilation_h;
                    let Some(iy) = source_index(py, p.pad_h, h, p.pad_mode) else {
                        continue;
                    };
                    let in_row = &input[base + iy * w..base + (iy + 1) * w];
                    let at = (cl * kh + ky) * kw;
                    for kx in 0..kw {
                        // start S >= lo S >= pad and (start + TILE - 1) S + kx d - pad < W
                        // by the choice of [lo, hi): the run is inside the row.
                        let a = start * S + kx * dil - p.pad_w;
                        let Some(src) = in_row.get(a..a + (TILE - 1) * S + 1) else {
                            continue;
                        };
                        // Constant trip counts and slice lengths: no bounds checks remain,
                        // and the loops vectorise (with de-interleaving loads for S = 2).
                        for (q, acc) in acc.iter_mut().enumerate() {
                            let t = taps[q * n + at + kx];
                            for (j, acc) in acc.iter_mut().enumerate() {
                                *acc += t * src[j * S];
                            }
                        }
                    }
                }
            }
            for (q, acc) in acc.iter().enumerate() {
                let row = q * out_plane + oy * g.out_w;
                for (d, &a) in maps[row + start..row + start + TILE].iter_mut().zip(acc) {
                    *d = p.activation.apply(a);
                }
            }
            next = start + TILE;
        }
        // Border columns, one by one with the padding rule.
        for q in 0..B {
            let taps = &taps[q * n..(q + 1) * n];
            for ox in (0..lo).chain(hi..g.out_w) {
                let mut acc = b[q];
                for cl in 0..g.in_per_group {
                    let base = (first_in + cl) * plane;
                    for ky in 0..kh {
                        let py = oy * p.stride_h + ky * p.dilation_h;
                        let Some(iy) = source_index(py, p.pad_h, h, p.pad_mode) else {
                            continue;
                        };
                        for kx in 0..kw {
                            let px = ox * S + kx * dil;
                            let Some(ix) = source_index(px, p.pad_w, w, p.pad_mode) else {
                                continue;
                            };
                            acc += taps[(cl * kh + ky) * kw + kx] * input[base + iy * w + ix];
                        }
                    }
                }
                maps[q * out_plane + oy * g.out_w + ox] = p.activation.apply(acc);
            }
        }
    }
    Ok(())
}

/// Output elements a pointwise convolution accumulates at a time (one L1-resident block).
const POINTWISE_BLOCK: usize = 1024;

/// A 1x1, stride-1, unpadded convolution is a per-pixel channel mix: accumulate whole
/// contiguous blocks of each input plane, so rows of any width run at full vector speed.
#[inline(always)]
fn pointwise(
    p: &Conv2dParams,
    g: &Geometry,
    input: &[f32],
    weights: &Weights<'_>,
    bias: Option<&[f32]>,
    out: &mut [f32],
) -> Result<()> {
    // Output size equals input size here (k = 1, s = 1, p = 0).
    let plane = p.in_height * p.in_width;
    for (o, out_map) in out.chunks_exact_mut(plane).enumerate() {
        let Some(row) = weights.row(o * g.row_len, g.row_len) else {
            return Err(NOT_ONE_ROW.into()); // ruled out by `validate`
        };
        let first_in = (o / g.out_per_group) * g.in_per_group;
        let b = bias.map_or(0.0, |b| b[o]);
        for (k, block) in out_map.chunks_mut(POINTWISE_BLOCK).enumerate() {
            let start = k * POINTWISE_BLOCK;
            block.fill(b);
            for cl in 0..g.in_per_group {
                let tap = row.at(cl);
                // Channel first_in + cl < C_in; start + block.len() <= plane.
                let base = (first_in + cl) * plane + start;
                let src = &input[base..base + block.len()];
                for (d, &x) in block.iter_mut().zip(src) {
                    *d += tap * x;
                }
            }
            for v in block.iter_mut() {
                *v = p.activation.apply(*v);
            }
        }
    }
    Ok(())
}

/// `out_row[ox] += tap * in_row[source(ox)]` for one kernel column `kx` over a whole output
/// row: a contiguous (or stride-`s`) run where the source column lies inside the image, and the
/// padding rule at the borders.
#[inline(always)]
fn add_scaled_row(
    p: &Conv2dParams,
    row: Row<'_>,
    tap_index: usize,
    kx: usize,
    in_row: &[f32],
    out_row: &mut [f32],
) {
    let tap = row.at(tap_index);
    let w = in_row.len();
    let out_w = out_row.len();
    let s = p.stride_w;
    let offset = kx * p.dilation_w; // padded column of output 0
                                    // Output columns whose padded column offset + ox*s lies in [pad, pad + w): [lo, hi).
    let lo = p.pad_w.saturating_sub(offset).div_ceil(s).min(out_w);
    let hi = (p.pad_w + w)
        .saturating_sub(offset)
        .div_ceil(s)
        .clamp(lo, out_w);
    if hi > lo {
        // First source column: lo*s + offset - pad >= 0 by the choice of lo.
        let start = lo * s + offset - p.pad_w;
        let dst = &mut out_row[lo..hi];
        if s == 1 {
            for (d, &x) in dst.iter_mut().zip(&in_row[start..]) {
                *d += tap * x;
            }
        } else if s == 2 {
            // Pairs keep the loop in a shape the vectoriser handles (interleaved loads); the
            // last sample may lack a partner and is added on its own.
            let pairs = dst.len().min((w - start) / 2);
            let (paired, rest) = dst.split_at_mut(pairs);
            for (d, pair) in paired.iter_mut().zip(in_row[start..].chunks_exact(2)) {
                *d += tap * pair[0];
            }
            for (i, d) in rest.iter_mut().enumerate() {
                // Column start + 2 (pairs + i) < w: it is an in-image column of this run.
                *d += tap * in_row[start + 2 * (pairs + i)];
            }
        } else {
            for (d, &x) in dst.iter_mut().zip(in_row[start..].iter().step_by(s)) {
                *d += tap * x;
            }
        }
    }
    if p.pad_mode == PadMode::Replicate {
        let edge_lo = in_row[0];
        let edge_hi = in_row[w - 1];
        for d in &mut out_row[..lo] {
            *d += tap * edge_lo;
        }
        for d in &mut out_row[hi..] {
            *d += tap * edge_hi;
        }
    }
}
