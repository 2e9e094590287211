//! Normal-guided cost aggregation (NCA, paper sec. 3.2) and its GCA ablation: one layer of
//! the GoMVS-style 3-D U-Net, gather + `(3,1,1)` convolution fused (docs/design-notes.md N4,
//! docs/architecture.md A6-A8; the PyTorch twin is `train/adrmvs/nca.py`).
//!
//! One layer at an input level of `h x w` with stride `s` (output `h / s x w / s`; output pixel
//! `(i, j)` is centred at input pixel `(s i, s j)`):
//!
//! 1. Neighbours `k = ky * 3 + kx` (row-major 3x3, centre 4), base position
//!    `(clamp(s j + kx - 1, 0, w - 1), clamp(s i + ky - 1, 0, h - 1))`.
//! 2. NCA only: offsets `o = 2 tanh(conv3x3_s(N))` (zero padding, 3 -> 18 channels, channel
//!    `2k` = x, `2k + 1` = y of neighbour `k`), position `p_k = clamp(base + o_k)` into the map.
//! 3. At `p_k` bilinearly sample the normal `n_k`, hypothesis start `s_k` and step `t_k`; the
//!    ray `r_k = ((x - cx) / fx, (y - cy) / fy, 1)` is exact at the fractional position.
//! 4. Depth ratio (A6) `rho = (n_k . r_c) / (n_k . r_k)`; `|den| < 1e-8` becomes
//!    `sign(den) 1e-8` (`sign(0) = 0`), a non-finite `rho` becomes 1.
//! 5. Centre hypothesis `d_l = s_c + l t_c`, fractional index into the neighbour's list
//!    `tau = (rho d_l - s_k) / t_k`.
//!
//!    Starts and hypotheses are offsets from the level's `depth_base` (the network passes
//!    d_min), and the index is computed as
//!    `tau = (d'_l + (rho - 1) (d'_l + base) - s'_k) / t_k` with
//!    `rho - 1 = (n_k . (r_c - r_k)) / den`, `r_c - r_k = ((x_c - p_x) / fx, (y_c - p_y) / fy, 0)`
//!    (a non-finite `rho - 1` becomes 0). Equal to the literal form in exact arithmetic; in
//!    f32 the literal `rho d_l - s_k` subtracts two ~500 m depths whose rounding (3e-5 m) is a
//!    sizeable part of a late-stage step (the twin, `train/adrmvs/nca.py`, does the same).
//! 6. Trilinear sample `(p_k, tau)` of the input volume; depth taps outside `0..D` are zero (a
//!    non-finite `tau` samples 0; with `D = 1` every `tau` reads slice 0, as the twin's
//!    `grid_sample` does).
//! 7. NCA only (A7): times `omega = (1 + cos(F_c, F_k)) / 2`, `cos = <a, b> / max(|a| |b|, 1e-6)`,
//!    `F_k` the reference features bilinearly sampled at `p_k`.
//! 8. The gathered `(9 C, D)` column (input channel `c * 9 + k`) goes through the `(3,1,1)`
//!    convolution (zero pad 1 in depth), plus bias, then ReLU where the layer has one.
//!
//! The up variant (GoUpConv3D) gathers at the coarse level with stride 1, convolves to
//! `4 C_out` channels, pixel-shuffles x2 per depth slice (channel `o * 4 + a * 2 + b` goes to
//! pixel `(2i + a, 2j + b)` of channel `o`), applies the ReLU and then adds the skip volume.
//!
//! The `9 C x D x h x w` gather is never materialised: the layer streams output pixel by output
//! pixel through a caller scratch of [`nca_scratch_len`] elements (one pixel's `9 C x D`
//! column plus one output channel's dequantised weights).
//!
//! Non-finite offsets are clamped like any other value (`max`/`min` map NaN to the lower
//! bound), so positions are always inside the map.

mod fast;

use super::volume::VolumeElement;
use super::{check_len, checked_product};
use crate::error::{Error, Result, ShapeError};
use crate::math;
use crate::simd::{Isa, Portable, Vectors};
use crate::weights::Weights;

/// Neighbours per output pixel (3x3).
pub const NEIGHBOURS: usize = 9;
/// Offset channels of the NCA offset convolution (x and y per neighbour).
pub const OFFSET_CHANNELS: usize = 2 * NEIGHBOURS;
/// Bound of the learned offsets in pixels of the layer's level (`MAX_OFFSET_PX`).
pub const MAX_OFFSET_PX: f32 = 2.0;
/// Depth-ratio denominators smaller than this in magnitude are replaced (A6).
pub const RATIO_DEN_EPS: f32 = 1e-8;
/// Lower bound of the feature-norm product in `omega`'s cosine (A7).
pub const COSINE_EPS: f32 = 1e-6;

/// Elements of the offset convolution's weight `[18, 3, 3, 3]`.
const OFFSET_WEIGHT_LEN: usize = OFFSET_CHANNELS * OFFSET_WINDOW;
/// Values in the offset conv's window: 3 normal channels x 3 x 3.
const OFFSET_WINDOW: usize = 3 * 9;
/// The 18 offset channels padded to three 8-lane vectors, so the offset conv's inner loop is
/// whole vectors (at 18 LLVM unrolled it into scalar multiply-adds).
const OFFSET_LANES: usize = 24;
/// Depth taps of the convolution after the gather.
const DEPTH_TAPS: usize = 3;

/// Which aggregation the layer performs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Aggregation {
    /// Normal-guided: learned offsets and the feature-similarity weight `omega`.
    Nca,
    /// The GCA ablation: fixed 3x3 neighbours, `omega = 1` (no offset conv, no features).
    Gca,
}

/// How a layer's cost volume lies in its slice.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum VolumeLayout {
    /// `(C, D, h, w)`: one plane per channel and candidate (the twin's layout, and the cost
    /// and logits of a stage).
    ChannelFirst,
    /// `(h, w, D, C)`: each pixel's `D x C` values contiguous, channels innermost, so one
    /// bilinear tap of the gather is one run of vectors and each candidate's channels are one
    /// vector of the fast path's matrix product (the U-Net's inner volumes on the fast paths).
    PixelMajor,
}

/// Which implementation runs a layer and the layouts of its input and output (the skip of an
/// up layer has the output's layout).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct NcaVariant {
    /// The instruction-set variant ([`Isa::Scalar`] is the reference loop, channel-first
    /// only).
    pub isa: Isa,
    /// Layout of the input volume.
    pub input: VolumeLayout,
    /// Layout of the output (and skip) volume.
    pub output: VolumeLayout,
}

impl NcaVariant {
    /// `isa` on channel-first volumes in and out.
    pub const fn channel_first(isa: Isa) -> Self {
        NcaVariant {
            isa,
            input: VolumeLayout::ChannelFirst,
            output: VolumeLayout::ChannelFirst,
        }
    }
}

/// Shape and options of one NCA / GCA layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct NcaParams {
    /// Input channels `C_in` of the cost volume.
    pub in_channels: usize,
    /// Output channels `C_out` (after the pixel shuffle for an up layer).
    pub out_channels: usize,
    /// Depth `D` (unchanged by the layer).
    pub depth: usize,
    /// Height `h` of the input level.
    pub height: usize,
    /// Width `w` of the input level.
    pub width: usize,
    /// Channels `F` of the reference feature map (ignored by GCA).
    pub feat_channels: usize,
    /// Stride 1 or 2 (an up layer needs 1).
    pub stride: usize,
    /// Up layer: conv to `4 C_out`, pixel shuffle x2, ReLU, then plus the skip volume.
    pub up: bool,
    /// ReLU after the bias (every U-Net layer but the last).
    pub relu: bool,
    /// NCA or the GCA ablation.
    pub mode: Aggregation,
}

impl NcaParams {
    /// Output height and width of the gather (`h / s`, `w / s`).
    pub fn gather_dims(&self) -> (usize, usize) {
        let s = self.stride.max(1);
        (self.height / s, self.width / s)
    }

    /// Output `(C_out, D, H, W)`: the gather's grid, doubled for an up layer.
    pub fn output_dims(&self) -> (usize, usize, usize, usize) {
        let (ho, wo) = self.gather_dims();
        let r = if self.up { 2 } else { 1 };
        (self.out_channels, self.depth, ho * r, wo * r)
    }

    /// Convolution output channels: `C_out`, or `4 C_out` for an up layer.
    fn conv_channels(&self) -> Result<usize> {
        checked_product(&[self.out_channels, if self.up { 4 } else { 1 }])
    }

    /// Gathered channels `9 C_in`.
    fn gathered_channels(&self) -> Result<usize> {
        checked_product(&[self.in_channels, NEIGHBOURS])
    }

    /// Elements of the output volume.
    pub fn output_len(&self) -> Result<usize> {
        let (c, d, h, w) = self.output_dims();
        checked_product(&[c, d, h, w])
    }

    /// Elements of the input cost volume `(C_in, D, h, w)`.
    pub fn input_len(&self) -> Result<usize> {
        checked_product(&[self.in_channels, self.depth, self.height, self.width])
    }

    /// Structural checks independent of the slices.
    fn validate(&self) -> Result<()> {
        let zero = |what| Err(Error::Shape(ShapeError::ZeroDimension { what }));
        if self.in_channels == 0 {
            return zero("nca in_channels");
        }
        if self.out_channels == 0 {
            return zero("nca out_channels");
        }
        if self.depth == 0 {
            return zero("nca depth");
        }
        if self.height == 0 {
            return zero("nca height");
        }
        if self.width == 0 {
            return zero("nca width");
        }
        if self.mode == Aggregation::Nca && self.feat_channels == 0 {
            return zero("nca feat_channels");
        }
        let unsupported = |what, got| Err(Error::Shape(ShapeError::Unsupported { what, got }));
        if self.stride != 1 && self.stride != 2 {
            return unsupported("nca stride", self.stride);
        }
        if self.up && self.stride != 1 {
            return unsupported("nca up-layer stride", self.stride);
        }
        if !self.height.is_multiple_of(self.stride) {
            return unsupported("nca height not divisible by stride", self.height);
        }
        if !self.width.is_multiple_of(self.stride) {
            return unsupported("nca width not divisible by stride", self.width);
        }
        // Every size used below must be representable.
        self.input_len()?;
        self.output_len()?;
        nca_scratch_len(self)?;
        Ok(())
    }
}

/// Geometry of the layer's input level (all `h x w` maps, channel-first).
#[derive(Debug, Clone, Copy)]
pub struct NcaLevel<'a> {
    /// Per-pixel hypothesis start `(h, w)`.
    pub start: &'a [f32],
    /// Per-pixel hypothesis spacing `(h, w)` (positive in the network).
    pub step: &'a [f32],
    /// Unit normal map `(3, h, w)`.
    pub normal: &'a [f32],
    /// Reference features `(F, h, w)` for `omega` (ignored by GCA; may be empty then).
    pub feat: &'a [f32],
    /// Focal length x of this level (pixels).
    pub fx: f32,
    /// Focal length y of this level (pixels).
    pub fy: f32,
    /// Principal point x of this level (pixels, corner-aligned).
    pub cx: f32,
    /// Principal point y of this level (pixels, corner-aligned).
    pub cy: f32,
    /// The depth `start` is measured from (metres; the network passes d_min, 0 makes
    /// `start` absolute). Only `(rho - 1) (d'_l + depth_base)` uses it.
    pub depth_base: f32,
}

/// Parameters of one layer, in the export's layouts.
#[derive(Debug, Clone, Copy)]
pub struct NcaWeights<'a> {
    /// `(3,1,1)` conv `[C_out (x4 for up), 9 C_in, 3, 1, 1]`, input channel `c * 9 + k`.
    pub conv: Weights<'a>,
    /// Folded-BN bias `[C_out (x4 for up)]`, or `None` (the probability layer).
    pub bias: Option<&'a [f32]>,
    /// Offset conv `[18, 3, 3, 3]` (NCA only; ignored by GCA).
    pub offset: Weights<'a>,
    /// Offset conv bias `[18]` (NCA only; ignored by GCA).
    pub offset_bias: &'a [f32],
}

/// Scratch elements [`nca`] needs: one output pixel's gathered `9 C_in x D` column plus one
/// output channel's `9 C_in x 3` dequantised weights.
///
/// # Errors
/// `Overflow` if the size does not fit `usize`.
pub fn nca_scratch_len(params: &NcaParams) -> Result<usize> {
    let conv_channels = params.conv_channels()?;
    let need = nca_scratch_elems(params.in_channels, conv_channels, params.depth);
    // The const formula saturates; a saturated value means the sizes overflow.
    if need == usize::MAX {
        return Err(Error::Shape(ShapeError::Overflow));
    }
    Ok(need)
}

/// [`nca_scratch_len`] as a saturating `const fn` of the layer's input channels, conv
/// channels (`C_out`, or `4 C_out` for the up layers) and depth: the larger of the scalar
/// reference's and the fast path's needs, so one plan serves whichever variant
/// [`Isa::best`] picks at run time.
pub const fn nca_scratch_elems(in_channels: usize, conv_channels: usize, depth: usize) -> usize {
    let reference = reference_scratch_elems(in_channels, conv_channels, depth);
    let fast = fast::fast_scratch_elems(in_channels, conv_channels, depth);
    if reference > fast {
        reference
    } else {
        fast
    }
}

/// The scalar reference's scratch: the gathered column `9 C_in D`, the layer's weights
/// re-laid out per depth tap `3 x conv x 9 C_in`, one weight row `9 C_in x 3` to dequantise
/// through, one neighbour's samples `C_in x D`, its depth taps `4 D` and one output row `D`.
const fn reference_scratch_elems(in_channels: usize, conv_channels: usize, depth: usize) -> usize {
    let gathered = in_channels.saturating_mul(NEIGHBOURS);
    let row = gathered.saturating_mul(DEPTH_TAPS);
    gathered
        .saturating_mul(depth)
        .saturating_add(conv_channels.saturating_mul(row))
        .saturating_add(row)
        .saturating_add(in_channels.saturating_mul(depth))
        .saturating_add(depth.saturating_mul(DEPTH_TAP_FIELDS + 1))
}

/// Floats per candidate in the depth-tap table: two `(index, weight)` pairs.
const DEPTH_TAP_FIELDS: usize = 4;

/// Per-neighbour sampling state of one output pixel.
#[derive(Clone, Copy)]
struct Neighbour {
    /// Bilinear taps `(plane offset, weight)`; unused entries have weight 0.
    taps: [(usize, f32); 4],
    /// Depth ratio minus one, `rho - 1`.
    rho_minus_one: f32,
    /// Sampled hypothesis start and step.
    start: f32,
    step: f32,
    /// Feature-similarity weight (1 for GCA).
    omega: f32,
}

/// Bilinear taps at an in-range position `(x, y)` of an `h x w` plane (`h, w >= 1`), always
/// four: a tap past the last row / column (weight exactly 0 there, since the position is at
/// most `w - 1` / `h - 1`) is clamped onto the last one, so every index is inside the plane
/// and the sums need no branches.
#[inline(always)]
fn taps_at(x: f32, y: f32, height: usize, width: usize) -> [(usize, f32); 4] {
    // x, y are clamped to [0, w-1] x [0, h-1] by the callers: truncation is floor, exact and
    // in range (a NaN would cast to 0, and the clamps already map NaN to 0).
    let (ix, iy) = (x as usize, y as usize);
    let (fx, fy) = (x - ix as f32, y - iy as f32);
    let (ix, iy) = (ix.min(width - 1), iy.min(height - 1));
    let (ix1, iy1) = ((ix + 1).min(width - 1), (iy + 1).min(height - 1));
    [
        (iy * width + ix, (1.0 - fy) * (1.0 - fx)),
        (iy * width + ix1, (1.0 - fy) * fx),
        (iy1 * width + ix, fy * (1.0 - fx)),
        (iy1 * width + ix1, fy * fx),
    ]
}

/// Weighted sum of the four taps in `plane`, in tap order (taps index inside the plane by
/// construction; a short plane reads as zeros).
#[inline(always)]
fn sample(plane: &[f32], taps: &[(usize, f32); 4]) -> f32 {
    let at = |n: usize| plane.get(taps[n].0).copied().unwrap_or(0.0);
    taps[0].1 * at(0) + taps[1].1 * at(1) + taps[2].1 * at(2) + taps[3].1 * at(3)
}

/// [`sample`] of a stored volume's plane, widened to `f32` tap by tap.
#[inline(always)]
fn sample_volume<S: VolumeElement>(plane: &[S], taps: &[(usize, f32); 4]) -> f32 {
    let at = |n: usize| plane.get(taps[n].0).map_or(0.0, |v| v.to_f32());
    taps[0].1 * at(0) + taps[1].1 * at(1) + taps[2].1 * at(2) + taps[3].1 * at(3)
}

/// `rho - 1 = (num - den) / den` from `num - den`, with the twin's tiny-denominator handling
/// (A6); a non-finite result is 0 (`rho = 1`).
#[inline(always)]
fn safe_ratio_minus_one(num_minus_den: f32, den: f32) -> f32 {
    let den = if den.abs() < RATIO_DEN_EPS {
        if den > 0.0 {
            RATIO_DEN_EPS
        } else if den < 0.0 {
            -RATIO_DEN_EPS
        } else {
            0.0
        }
    } else {
        den
    };
    let rm1 = num_minus_den / den;
    if rm1.is_finite() {
        rm1
    } else {
        0.0
    }
}

/// Validated slices and sizes shared by [`nca`] and [`nca_geometry`].
struct Plan<'a> {
    p: NcaParams,
    level: NcaLevel<'a>,
    /// The offset conv's weights dequantised once per call and transposed to
    /// `[window tap][offset channel]`, so each window value meets all 18 channels in one
    /// vector pass (zeros for GCA; padding channels 18..24 zero).
    offset_t: [f32; OFFSET_WINDOW * OFFSET_LANES],
    /// The offset conv's bias, padded as `offset_t` (zeros for GCA).
    offset_bias: [[f32; 8]; OFFSET_LANES / 8],
}

impl<'a> Plan<'a> {
    fn new(p: &NcaParams, level: &NcaLevel<'a>, w: &NcaWeights<'a>) -> Result<Self> {
        p.validate()?;
        let plane = checked_product(&[p.height, p.width])?;
        check_len("nca start", level.start.len(), plane)?;
        check_len("nca step", level.step.len(), plane)?;
        check_len(
            "nca normal",
            level.normal.len(),
            checked_product(&[3, plane])?,
        )?;
        if p.mode == Aggregation::Nca {
            check_len(
                "nca feat",
                level.feat.len(),
                checked_product(&[p.feat_channels, plane])?,
            )?;
            check_len("nca offset weight", w.offset.len(), OFFSET_WEIGHT_LEN)?;
            check_len("nca offset bias", w.offset_bias.len(), OFFSET_CHANNELS)?;
        }
        let mut offset = [0.0f32; OFFSET_WEIGHT_LEN];
        if p.mode == Aggregation::Nca {
            w.offset.dequantize_into(0, &mut offset)?;
        }
        let mut offset_t = [0.0f32; OFFSET_WINDOW * OFFSET_LANES];
        for (o, row) in offset.chunks_exact(OFFSET_WINDOW).enumerate() {
            for (t, &v) in row.iter().enumerate() {
                offset_t[t * OFFSET_LANES + o] = v;
            }
        }
        let mut offset_bias = [[0.0f32; 8]; OFFSET_LANES / 8];
        if p.mode == Aggregation::Nca {
            for (k, &b) in w.offset_bias.iter().enumerate().take(OFFSET_CHANNELS) {
                offset_bias[k / 8][k % 8] = b;
            }
        }
        Ok(Plan {
            p: *p,
            level: *level,
            offset_t,
            offset_bias,
        })
    }

    /// The 18 offsets (pixels, already `2 tanh`) of output pixel `(i, j)`: the 3 x 3 x 3
    /// normal window (zero padding 1) gathered once, then each channel's dot product summed
    /// in `(c, ky, kx)` order from its bias (padding taps add `w x 0`); the channels run side
    /// by side, so the loop vectorises across them without changing any sum.
    #[inline(always)]
    fn offsets<V: Vectors>(&self, v: V, i: usize, j: usize) -> [f32; OFFSET_CHANNELS] {
        let (h, w, s) = (self.p.height, self.p.width, self.p.stride);
        let plane = h * w;
        let mut window = [0.0f32; OFFSET_WINDOW];
        for c in 0..3 {
            for ky in 0..3 {
                // Zero padding 1: input row s i + ky - 1.
                let Some(y) = (s * i + ky).checked_sub(1).filter(|&y| y < h) else {
                    continue;
                };
                for kx in 0..3 {
                    let Some(x) = (s * j + kx).checked_sub(1).filter(|&x| x < w) else {
                        continue;
                    };
                    let v = self.level.normal.get(c * plane + y * w + x).copied();
                    window[c * 9 + ky * 3 + kx] = v.unwrap_or(0.0);
                }
            }
        }
        // Three 8-lane accumulators in locals: one array of 24 stayed on the stack and its
        // multiply-adds scalar.
        let mut acc = self.offset_bias;
        let (rows, _) = self.offset_t.as_chunks::<OFFSET_LANES>();
        for (wt, &v) in rows.iter().zip(&window) {
            let (w8, _) = wt.as_chunks::<8>();
            for (a, wv) in acc.iter_mut().zip(w8) {
                for (x, &y) in a.iter_mut().zip(wv) {
                    *x += y * v;
                }
            }
        }
        // The tanh eight at a time (each lane `math::tanh`'s bits on every instruction set).
        // Constant indices and no iterator adapters or array helpers: LLVM left `zip` and
        // `map` here out of line once the caller grew, a call and a `vzeroupper` per pixel.
        let t = [v.tanh8(acc[0]), v.tanh8(acc[1]), v.tanh8(acc[2])];
        let mut out = [0.0f32; OFFSET_CHANNELS];
        let mut k = 0;
        while k < OFFSET_CHANNELS {
            out[k] = MAX_OFFSET_PX * t[k / 8][k % 8];
            k += 1;
        }
        out
    }

    /// The nine neighbours of output pixel `(i, j)`; `offsets` also receives the raw
    /// offsets (zeros for GCA). Inlined so it compiles inside the fast path's instruction-set
    /// task.
    #[inline(always)]
    fn neighbours<V: Vectors>(
        &self,
        v: V,
        i: usize,
        j: usize,
        offsets: &mut [f32; OFFSET_CHANNELS],
    ) -> [Neighbour; NEIGHBOURS] {
        let (h, w, s) = (self.p.height, self.p.width, self.p.stride);
        let plane = h * w;
        let lv = &self.level;
        let nca = self.p.mode == Aggregation::Nca;
        *offsets = if nca {
            self.offsets(v, i, j)
        } else {
            [0.0; OFFSET_CHANNELS]
        };
        let (xc, yc) = ((s * j) as f32, (s * i) as f32);
        let (wm1, hm1) = ((w - 1) as f32, (h - 1) as f32);
        // Centre features (stride grid pixel, in range: s i < h, s j < w).
        let centre = (s * i) * w + s * j;
        let mut result = [Neighbour {
            taps: [(0, 0.0); 4],
            rho_minus_one: 0.0,
            start: 0.0,
            step: 0.0,
            omega: 1.0,
        }; NEIGHBOURS];
        // The centre's feature norm is the same for all nine neighbours: once per pixel (the
        // same sum in the same order as it was per neighbour).
        let centre_norm = if nca {
            let mut cc = 0.0f32;
            for f in lv.feat.chunks_exact(plane).take(self.p.feat_channels) {
                let a = f.get(centre).copied().unwrap_or(0.0);
                cc += a * a;
            }
            math::sqrt(cc)
        } else {
            0.0
        };
        for (k, nb) in result.iter_mut().enumerate() {
            let bx = ((s * j + k % 3) as f32 - 1.0).max(0.0).min(wm1);
            let by = ((s * i + k / 3) as f32 - 1.0).max(0.0).min(hm1);
            let px = (bx + offsets[2 * k]).max(0.0).min(wm1);
            let py = (by + offsets[2 * k + 1]).max(0.0).min(hm1);
            let taps = taps_at(px, py, h, w);
            let nrm = |c: usize| {
                sample(
                    lv.normal.get(c * plane..(c + 1) * plane).unwrap_or(&[]),
                    &taps,
                )
            };
            let (n0, n1, n2) = (nrm(0), nrm(1), nrm(2));
            let (rxk, ryk) = ((px - lv.cx) / lv.fx, (py - lv.cy) / lv.fy);
            let den = n0 * rxk + n1 * ryk + n2;
            // n . (r_c - r_k): the rays' difference directly, not the difference of two dot
            // products near 1, so rho - 1 keeps its f32 precision (step 5).
            let num_minus_den = n0 * ((xc - px) / lv.fx) + n1 * ((yc - py) / lv.fy);
            let mut omega = 1.0;
            if nca {
                let (mut dot, mut kk) = (0.0f32, 0.0f32);
                for f in lv.feat.chunks_exact(plane).take(self.p.feat_channels) {
                    let a = f.get(centre).copied().unwrap_or(0.0);
                    let b = sample(f, &taps);
                    dot += a * b;
                    kk += b * b;
                }
                let norm = centre_norm * math::sqrt(kk);
                omega = 0.5 * (1.0 + dot / norm.max(COSINE_EPS));
            }
            *nb = Neighbour {
                taps,
                rho_minus_one: safe_ratio_minus_one(num_minus_den, den),
                start: sample(lv.start, &taps),
                step: sample(lv.step, &taps),
                omega,
            };
        }
        result
    }
}

/// The offsets `(18, h', w')` and `omega` `(9, h', w')` an NCA layer uses (the twin's
/// `.offsets` / `.omega` intermediates), for checks and visualisation.
///
/// # Errors
/// As [`nca`] for the params, level and offset weights; `Unsupported` for GCA (which has
/// neither); `LengthMismatch` for the outputs.
pub fn nca_geometry(
    params: &NcaParams,
    level: &NcaLevel<'_>,
    weights: &NcaWeights<'_>,
    offsets_out: &mut [f32],
    omega_out: &mut [f32],
) -> Result<()> {
    if params.mode != Aggregation::Nca {
        return Err(Error::Shape(ShapeError::Unsupported {
            what: "nca geometry of a GCA layer",
            got: 0,
        }));
    }
    let plan = Plan::new(params, level, weights)?;
    let (ho, wo) = params.gather_dims();
    let plane = ho * wo;
    check_len(
        "nca offsets output",
        offsets_out.len(),
        checked_product(&[OFFSET_CHANNELS, plane])?,
    )?;
    check_len(
        "nca omega output",
        omega_out.len(),
        checked_product(&[NEIGHBOURS, plane])?,
    )?;
    let mut off = [0.0f32; OFFSET_CHANNELS];
    for i in 0..ho {
        for j in 0..wo {
            let nbs = plan.neighbours(Portable, i, j, &mut off);
            let at = i * wo + j;
            // ch * plane + at < 18 * plane, k * plane + at < 9 * plane: checked lengths.
            for (ch, &o) in off.iter().enumerate() {
                offsets_out[ch * plane + at] = o;
            }
            for (k, nb) in nbs.iter().enumerate() {
                omega_out[k * plane + at] = nb.omega;
            }
        }
    }
    Ok(())
}

/// One NCA / GCA layer: `x` `(C_in, D, h, w)` -> `out` `(C_out, D, h', w')` (module docs),
/// streamed per output pixel through `scratch` (at least [`nca_scratch_len`] elements, any
/// contents). `skip` (`out`'s shape) is required by, and only by, an up layer. The volumes
/// are stored as `f32` or `f16` ([`VolumeElement`]; input and output independently); the
/// arithmetic is `f32` either way.
///
/// # Errors
/// `ZeroDimension` / `Unsupported` for invalid params (stride not 1 or 2, an up layer with
/// stride 2, `h` or `w` not divisible by the stride), `LengthMismatch` for any slice of the
/// wrong length (or a skip given to / missing from the wrong layer kind),
/// `ScratchTooSmall`, `Overflow`.
pub fn nca<I: VolumeElement, O: VolumeElement>(
    params: &NcaParams,
    x: &[I],
    level: &NcaLevel<'_>,
    weights: &NcaWeights<'_>,
    skip: Option<&[O]>,
    out: &mut [O],
    scratch: &mut [f32],
) -> Result<()> {
    let variant = NcaVariant::channel_first(Isa::best());
    nca_with(variant, params, x, level, weights, skip, out, scratch)
}

/// [`nca`] on a chosen implementation and volume layouts (the U-Net, tests and benchmarks;
/// [`nca`] takes [`Isa::best`] on channel-first volumes). `Isa::Scalar` is the reference
/// loop.
///
/// # Errors
/// As [`nca`]; `Unsupported` for an instruction set this CPU cannot run, or a pixel-major
/// volume asked of the scalar reference.
#[allow(clippy::too_many_arguments)]
pub fn nca_with<I: VolumeElement, O: VolumeElement>(
    variant: NcaVariant,
    params: &NcaParams,
    x: &[I],
    level: &NcaLevel<'_>,
    weights: &NcaWeights<'_>,
    skip: Option<&[O]>,
    out: &mut [O],
    scratch: &mut [f32],
) -> Result<()> {
    let skip = match (params.up, skip) {
        (true, Some(s)) => SkipAdd::From(s),
        (true, None) => SkipAdd::Missing,
        (false, Some(s)) => SkipAdd::Unexpected(s.len()),
        (false, None) => SkipAdd::No,
    };
    nca_layer(variant, params, x, level, weights, skip, out, scratch)
}

/// An up layer whose `out` already holds the skip volume: the ReLU'd up convolution is added
/// onto it in place, giving the values [`nca`] gives with that volume as `skip`. The U-Net's
/// up path uses this so the sum needs no buffer of its own (each output element is read and
/// written exactly once, so nothing is overwritten before it is used).
///
/// # Errors
/// As [`nca`]; `LengthMismatch` (skip) for a layer that is not an up layer.
pub fn nca_onto_skip<I: VolumeElement, O: VolumeElement>(
    params: &NcaParams,
    x: &[I],
    level: &NcaLevel<'_>,
    weights: &NcaWeights<'_>,
    out_and_skip: &mut [O],
    scratch: &mut [f32],
) -> Result<()> {
    let variant = NcaVariant::channel_first(Isa::best());
    nca_onto_skip_with(variant, params, x, level, weights, out_and_skip, scratch)
}

/// [`nca_onto_skip`] on a chosen implementation and volume layouts (as [`nca_with`]).
///
/// # Errors
/// As [`nca_onto_skip`] and [`nca_with`].
pub fn nca_onto_skip_with<I: VolumeElement, O: VolumeElement>(
    variant: NcaVariant,
    params: &NcaParams,
    x: &[I],
    level: &NcaLevel<'_>,
    weights: &NcaWeights<'_>,
    out_and_skip: &mut [O],
    scratch: &mut [f32],
) -> Result<()> {
    nca_layer(
        variant,
        params,
        x,
        level,
        weights,
        SkipAdd::InPlace,
        out_and_skip,
        scratch,
    )
}

/// What an up layer adds after its ReLU, as the caller asked for it.
#[derive(Clone, Copy)]
enum SkipAdd<'s, O> {
    /// Nothing (every layer but the up layers).
    No,
    /// This volume (`out`'s shape).
    From(&'s [O]),
    /// What `out` holds on entry.
    InPlace,
    /// An up layer given no skip (an error).
    Missing,
    /// A skip of this length given to a layer that is not an up layer (an error).
    Unexpected(usize),
}

/// [`nca`] and [`nca_onto_skip`].
#[allow(clippy::too_many_arguments)]
fn nca_layer<I: VolumeElement, O: VolumeElement>(
    variant: NcaVariant,
    params: &NcaParams,
    x: &[I],
    level: &NcaLevel<'_>,
    weights: &NcaWeights<'_>,
    skip: SkipAdd<'_, O>,
    out: &mut [O],
    scratch: &mut [f32],
) -> Result<()> {
    let plan = Plan::new(params, level, weights)?;
    let p = *params;
    check_len("nca input", x.len(), p.input_len()?)?;
    let out_len = p.output_len()?;
    check_len("nca output", out.len(), out_len)?;
    match skip {
        SkipAdd::From(s) => check_len("nca skip", s.len(), out_len)?,
        SkipAdd::Missing => check_len("nca skip", 0, out_len)?,
        SkipAdd::Unexpected(len) => check_len("nca skip", len, 0)?,
        SkipAdd::InPlace if !p.up => check_len("nca skip", out_len, 0)?,
        SkipAdd::No | SkipAdd::InPlace => {}
    }
    let gathered = p.gathered_channels()?;
    let conv_channels = p.conv_channels()?;
    let row_len = gathered * DEPTH_TAPS;
    check_len(
        "nca conv weight",
        weights.conv.len(),
        checked_product(&[conv_channels, row_len])?,
    )?;
    if let Some(b) = weights.bias {
        check_len("nca bias", b.len(), conv_channels)?;
    }
    let need = nca_scratch_len(&p)?;
    if scratch.len() < need {
        return Err(Error::Shape(ShapeError::ScratchTooSmall {
            need,
            have: scratch.len(),
        }));
    }
    let isa = variant.isa.checked()?;
    let (ho, wo) = p.gather_dims();
    crate::profile::macs(&[ho, wo, conv_channels, row_len, p.depth]);
    if isa != Isa::Scalar {
        return fast::run(
            &plan,
            x,
            weights,
            skip,
            out,
            scratch,
            variant,
            (gathered, conv_channels),
        );
    }
    if variant != NcaVariant::channel_first(Isa::Scalar) {
        return Err(Error::Shape(ShapeError::Unsupported {
            what: "pixel-major volumes on the scalar reference",
            got: 0,
        }));
    }
    let (column, rest) = scratch.split_at_mut(gathered * p.depth);
    let (taps, rest) = rest.split_at_mut(conv_channels * row_len);
    let (wrow, rest) = rest.split_at_mut(row_len);
    let (samples, rest) = rest.split_at_mut(p.in_channels * p.depth);
    let (depth_taps, rest) = rest.split_at_mut(p.depth * DEPTH_TAP_FIELDS);
    let acc_row = &mut rest[..p.depth];
    // Weights once per call, re-laid out [t][oc][ic] (the blob holds [oc][ic][t]).
    for oc in 0..conv_channels {
        weights.conv.dequantize_into(oc * row_len, wrow)?;
        for t in 0..DEPTH_TAPS {
            let dst = &mut taps[(t * conv_channels + oc) * gathered..][..gathered];
            for (ic, d) in dst.iter_mut().enumerate() {
                *d = wrow[ic * DEPTH_TAPS + t];
            }
        }
    }

    let (h, w, d) = (p.height, p.width, p.depth);
    let plane = h * w;
    if plane == 0 {
        // Plan::new refuses zero sizes already; `chunks_exact` below needs this.
        return Err(Error::Shape(ShapeError::ZeroDimension {
            what: "nca plane",
        }));
    }
    let (ho, wo) = p.gather_dims();
    let (_, _, oh, ow) = p.output_dims();
    let out_plane = oh * ow;
    let mut off = [0.0f32; OFFSET_CHANNELS];
    for i in 0..ho {
        for j in 0..wo {
            let nbs = plan.neighbours(Portable, i, j, &mut off);
            let c_s = level
                .start
                .get((p.stride * i) * w + p.stride * j)
                .copied()
                .unwrap_or(0.0);
            let c_t = level
                .step
                .get((p.stride * i) * w + p.stride * j)
                .copied()
                .unwrap_or(0.0);
            // Gather, depth-contiguous: column[(c * 9 + k) * D + l]. Per neighbour the spatial
            // taps are fixed: sample every (c, depth) plane there once, then interpolate along
            // depth per candidate l.
            for (k, nb) in nbs.iter().enumerate() {
                // x is exactly C_in D planes (validated), one sample per plane.
                for (v, sl) in samples.iter_mut().zip(x.chunks_exact(plane)) {
                    *v = sample_volume(sl, &nb.taps);
                }
                for (l, dt) in depth_taps.chunks_exact_mut(DEPTH_TAP_FIELDS).enumerate() {
                    let hyp = c_s + l as f32 * c_t;
                    let tau = if d == 1 {
                        0.0
                    } else {
                        (hyp + nb.rho_minus_one * (hyp + level.depth_base) - nb.start) / nb.step
                    };
                    // Depth taps (index, weight) inside 0..D; weight 0 for non-finite or far tau.
                    dt.copy_from_slice(&[0.0; DEPTH_TAP_FIELDS]);
                    if tau.is_finite() && tau > -1.0 && tau < d as f32 {
                        let t0 = libm::floorf(tau);
                        let ft = tau - t0;
                        if t0 >= 0.0 {
                            dt[0] = t0;
                            dt[1] = 1.0 - ft;
                        }
                        if t0 + 1.0 < d as f32 {
                            dt[2] = t0 + 1.0;
                            dt[3] = ft;
                        }
                    }
                }
                for c in 0..p.in_channels {
                    let s_c = &samples[c * d..(c + 1) * d];
                    let g = c * NEIGHBOURS + k;
                    let col = &mut column[g * d..(g + 1) * d];
                    for (o, dt) in col
                        .iter_mut()
                        .zip(depth_taps.chunks_exact(DEPTH_TAP_FIELDS))
                    {
                        let mut acc = 0.0f32;
                        // The indices are integers in 0..D (set above) wherever the weight is
                        // not 0; `get` keeps a bad one harmless.
                        if dt[1] != 0.0 {
                            acc += dt[1] * s_c.get(dt[0] as usize).copied().unwrap_or(0.0);
                        }
                        if dt[3] != 0.0 {
                            acc += dt[3] * s_c.get(dt[2] as usize).copied().unwrap_or(0.0);
                        }
                        *o = acc * nb.omega;
                    }
                }
            }
            // (3,1,1) conv over the column, one conv channel at a time, vectorised along the
            // candidates: acc[l] += w[t][oc][g] * column[g][l + t - 1] (zero padded in depth),
            // summed in (t, g) order.
            for oc in 0..conv_channels {
                let bias = weights.bias.and_then(|b| b.get(oc).copied()).unwrap_or(0.0);
                let (o, y, xo) = if p.up {
                    (oc / 4, 2 * i + (oc % 4) / 2, 2 * j + oc % 2)
                } else {
                    (oc, i, j)
                };
                acc_row.fill(bias);
                for t in 0..DEPTH_TAPS {
                    let wt = &taps[(t * conv_channels + oc) * gathered..][..gathered];
                    // Output l reads input l + t - 1: l in [1 - t, D + 1 - t) within 0..D.
                    let (dst_lo, src_lo) = if t == 0 { (1, 0) } else { (0, t - 1) };
                    let len = d.saturating_sub(dst_lo.max(src_lo));
                    let dst = &mut acc_row[dst_lo..dst_lo + len];
                    let rows = |g: usize| &column[g * d + src_lo..g * d + src_lo + len];
                    // Four gathered channels per pass over the row (fewer loads and stores
                    // of the accumulators); the chained adds keep the sequential order.
                    let quads = wt.len() / 4;
                    for q in 0..quads {
                        let g = 4 * q;
                        let (w0, w1, w2, w3) = (wt[g], wt[g + 1], wt[g + 2], wt[g + 3]);
                        let (r0, r1, r2, r3) = (rows(g), rows(g + 1), rows(g + 2), rows(g + 3));
                        for ((((a, &v0), &v1), &v2), &v3) in
                            dst.iter_mut().zip(r0).zip(r1).zip(r2).zip(r3)
                        {
                            *a = (((*a + w0 * v0) + w1 * v1) + w2 * v2) + w3 * v3;
                        }
                    }
                    for (g, &w) in wt.iter().enumerate().skip(4 * quads) {
                        for (a, &v) in dst.iter_mut().zip(rows(g)) {
                            *a += w * v;
                        }
                    }
                }
                for (l, &a) in acc_row.iter().enumerate() {
                    let mut acc = a;
                    if p.relu && acc < 0.0 {
                        acc = 0.0;
                    }
                    let at = (o * d + l) * out_plane + y * ow + xo;
                    // at < C_out D H W = out_len (o < C_out, y < H, xo < W).
                    let Some(slot) = out.get_mut(at) else {
                        return Err(ShapeError::Overflow.into());
                    };
                    let skipped = match skip {
                        SkipAdd::No | SkipAdd::Missing | SkipAdd::Unexpected(_) => 0.0,
                        SkipAdd::From(s) => s.get(at).map_or(0.0, |v| v.to_f32()),
                        SkipAdd::InPlace => slot.to_f32(),
                    };
                    *slot = O::from_f32(acc + skipped);
                }
            }
        }
    }
    Ok(())
}
