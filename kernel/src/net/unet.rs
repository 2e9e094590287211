//! One stage's cost regularisation: the NCA U-Net (train/adrmvs/nca.py `NCARegNet`) from the
//! fused cost `(D, h, w)` to the raw logits `(D, h, w)`.
//!
//! The level pyramid is the twin's `Level.down`: level `l + 1` is the even-pixel subsample of
//! level `l`'s hypothesis start and step, normals and reference features, with K halved. The
//! eleven layers run at levels 0, 0, 1, 1, 2, 2, 3 (down path), 3, 2, 1 (up layers, skip added
//! after their ReLU: conv4, conv2, conv0) and 0 (`prob`, no BN, no ReLU).
//!
//! Memory: the three pyramid levels below the input, the three skip volumes (conv0, conv2,
//! conv4 outputs), one working volume of level 1's size for the down path's other outputs
//! (conv1, conv3, and conv5 / conv6 side by side), and one layer's NCA scratch; exactly
//! [`unet_plan`]. The up layers add onto their skip volume in place
//! ([`nca_onto_skip`]) and the last layer writes the logits over the cost it no longer needs,
//! so the up path and the output take no memory of their own (in the edge configuration's
//! stage 1 this is 5 of the 15 volume-sized buffers the straightforward layout takes).

use super::weights::{UnetLayerShape, UnetWeights, UNET_LAYERS, UNET_SHAPES};
use crate::arena::{Arena, ArenaPlan};
use crate::error::{Error, Result, ShapeError};
use crate::ops::check_len;
use crate::ops::nca::{
    nca_onto_skip_with, nca_scratch_elems, nca_scratch_len, nca_with, Aggregation, NcaLevel,
    NcaParams, NcaVariant, NcaWeights, VolumeLayout,
};
use crate::ops::volume::{VolumeElement, VolumeFormat};
use crate::probe;
use crate::simd::Isa;
use half::f16;

/// Levels of the pyramid (the input level and three below it).
pub const UNET_LEVELS: usize = 4;
/// Height and width must be multiples of this (three halvings).
pub const UNET_DIVISOR: usize = 1 << (UNET_LEVELS - 1);
/// Input level of each layer, in [`UNET_SHAPES`] order.
const LAYER_LEVEL: [usize; UNET_LAYERS] = [0, 0, 1, 1, 2, 2, 3, 3, 2, 1, 0];

/// The sizes of one U-Net run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct UnetDims {
    /// Base width `B` (widths B, 2B, 4B, 8B).
    pub base: usize,
    /// Depth candidates `D`.
    pub depth: usize,
    /// Height of the input level (a multiple of [`UNET_DIVISOR`]).
    pub height: usize,
    /// Width of the input level (a multiple of [`UNET_DIVISOR`]).
    pub width: usize,
    /// Channels `F` of the reference features.
    pub feat_channels: usize,
    /// How the volumes between the layers are stored (the cost in and the logits out are
    /// `f32` either way).
    pub volumes: VolumeFormat,
}

/// Pixels of level `l`.
const fn level_pixels(d: &UnetDims, l: usize) -> usize {
    (d.height >> l).saturating_mul(d.width >> l)
}

/// `parent` followed by [`unet`]'s scratch for `dims`.
pub const fn unet_plan(parent: ArenaPlan, dims: &UnetDims) -> ArenaPlan {
    let mut child = parent.child();
    let mut l = 1;
    while l < UNET_LEVELS {
        let n = level_pixels(dims, l);
        child = child
            .with::<f32>(n)
            .with::<f32>(n)
            .with::<f32>(n.saturating_mul(3))
            .with::<f32>(n.saturating_mul(dims.feat_channels));
        l += 1;
    }
    // Skips c0, c2, c4, then one working volume of level 1's size.
    let mut l = 0;
    while l < 3 {
        child = with_volume(child, dims.volumes, volume(dims, l));
        l += 1;
    }
    child = with_volume(child, dims.volumes, volume(dims, 1));
    child = child.with::<f32>(scratch_len(dims));
    parent.join(child)
}

/// `plan` followed by a volume of `n` elements stored as `format`.
const fn with_volume(plan: ArenaPlan, format: VolumeFormat, n: usize) -> ArenaPlan {
    match format {
        VolumeFormat::F32 => plan.with::<f32>(n),
        VolumeFormat::F16 => plan.with::<f16>(n),
    }
}

/// Elements of the level-`l` volume `(2^l B, D, h_l, w_l)` (conv0, conv2, conv4 outputs).
const fn volume(d: &UnetDims, l: usize) -> usize {
    (d.base << l)
        .saturating_mul(d.depth)
        .saturating_mul(level_pixels(d, l))
}

/// The largest NCA scratch over the layers ([`nca_scratch_elems`]).
const fn scratch_len(d: &UnetDims) -> usize {
    let mut most = 0;
    let mut i = 0;
    while i < UNET_LAYERS {
        let shape = &UNET_SHAPES[i];
        let conv = shape
            .out_channels(d.base)
            .saturating_mul(if shape.up { 4 } else { 1 });
        let need = nca_scratch_elems(shape.in_channels(d.base), conv, d.depth);
        if need > most {
            most = need;
        }
        i += 1;
    }
    most
}

/// One level's geometry in arena buffers.
struct LevelBufs<'a> {
    start: &'a mut [f32],
    step: &'a mut [f32],
    normal: &'a mut [f32],
    feat: &'a mut [f32],
    k: [f32; 4],
}

/// Even-pixel subsample of `channels` planes `h x w` into `out` `(channels, h/2, w/2)`.
fn subsample2(x: &[f32], channels: usize, h: usize, w: usize, out: &mut [f32]) {
    let (ho, wo) = (h / 2, w / 2);
    // `x` has `channels * h * w` and `out` `channels * ho * wo` elements (allocated so).
    for (c, plane) in out.chunks_exact_mut(ho * wo).take(channels).enumerate() {
        for (i, row) in plane.chunks_exact_mut(wo).enumerate() {
            let src = (c * h + 2 * i) * w;
            for (j, v) in row.iter_mut().enumerate() {
                *v = x.get(src + 2 * j).copied().unwrap_or(0.0);
            }
        }
    }
}

/// The NCA parameters of layer `i` for `dims`.
fn layer_params(dims: &UnetDims, shape: &UnetLayerShape, level: usize) -> NcaParams {
    NcaParams {
        in_channels: shape.in_channels(dims.base),
        out_channels: shape.out_channels(dims.base),
        depth: dims.depth,
        height: dims.height >> level,
        width: dims.width >> level,
        feat_channels: dims.feat_channels,
        stride: shape.stride,
        up: shape.up,
        relu: shape.bn_relu,
        mode: Aggregation::Nca,
    }
}

/// Raw logits `(D, h, w)` of stage `weights` from the fused cost `(D, h, w)` and the input
/// level's geometry `level0` (start, step, normal, reference features at `h x w`, K of that
/// resolution). `cost_logits` holds the cost on entry and the logits on return. Scratch from
/// `arena`: exactly [`unet_plan`].
///
/// # Errors
/// `ZeroDimension` for a zero size; `Unsupported` if `h` or `w` is not a multiple of
/// [`UNET_DIVISOR`] or `dims.base` differs from the weights'; `LengthMismatch` for a wrong
/// slice length; `ArenaTooSmall`; the NCA layer's errors otherwise.
pub fn unet(
    weights: &UnetWeights<'_>,
    dims: &UnetDims,
    level0: &NcaLevel<'_>,
    cost_logits: &mut [f32],
    arena: &mut Arena<'_>,
) -> Result<()> {
    let zero = |what| Err(ShapeError::ZeroDimension { what }.into());
    if dims.base == 0 {
        return zero("unet base");
    }
    if dims.depth == 0 {
        return zero("unet depth");
    }
    if dims.height == 0 || dims.width == 0 {
        return zero("unet size");
    }
    if dims.feat_channels == 0 {
        return zero("unet feature channels");
    }
    if dims.base != weights.base {
        return Err(ShapeError::Unsupported {
            what: "unet base differs from the weights'",
            got: dims.base,
        }
        .into());
    }
    if !dims.height.is_multiple_of(UNET_DIVISOR) || !dims.width.is_multiple_of(UNET_DIVISOR) {
        return Err(ShapeError::Unsupported {
            what: "unet size not a multiple of 8",
            got: if dims.height.is_multiple_of(UNET_DIVISOR) {
                dims.width
            } else {
                dims.height
            },
        }
        .into());
    }
    let n0 = dims
        .height
        .checked_mul(dims.width)
        .ok_or(ShapeError::Overflow)?;
    let fn0 = n0
        .checked_mul(dims.feat_channels)
        .ok_or(ShapeError::Overflow)?;
    check_len("unet start", level0.start.len(), n0)?;
    check_len("unet step", level0.step.len(), n0)?;
    check_len("unet normal", level0.normal.len(), n0.saturating_mul(3))?;
    check_len("unet features", level0.feat.len(), fn0)?;
    let vol = n0.checked_mul(dims.depth).ok_or(ShapeError::Overflow)?;
    check_len("unet cost", cost_logits.len(), vol)?;
    arena.check(&unet_plan(ArenaPlan::new(), dims))?;
    // Every layer's sizes must be representable (the plan saturates, the layers check).
    for (shape, &l) in UNET_SHAPES.iter().zip(&LAYER_LEVEL) {
        nca_scratch_len(&layer_params(dims, shape, l))?;
    }

    let mut s = arena.scope();
    let mut below: [Option<LevelBufs<'_>>; UNET_LEVELS - 1] = [None, None, None];
    for l in 1..UNET_LEVELS {
        let n = level_pixels(dims, l);
        let (ph, pw) = (dims.height >> (l - 1), dims.width >> (l - 1));
        let lv = LevelBufs {
            start: s.alloc::<f32>(n)?,
            step: s.alloc::<f32>(n)?,
            normal: s.alloc::<f32>(n.saturating_mul(3))?,
            feat: s.alloc::<f32>(dims.feat_channels * n)?,
            k: [0.0; 4],
        };
        let (prev, k): (NcaLevel<'_>, [f32; 4]) = match l
            .checked_sub(2)
            .and_then(|i| below.get(i))
            .and_then(Option::as_ref)
        {
            Some(p) => (view(p, level0.depth_base), p.k),
            None => (*level0, [level0.fx, level0.fy, level0.cx, level0.cy]),
        };
        subsample2(prev.start, 1, ph, pw, lv.start);
        subsample2(prev.step, 1, ph, pw, lv.step);
        subsample2(prev.normal, 3, ph, pw, lv.normal);
        subsample2(prev.feat, dims.feat_channels, ph, pw, lv.feat);
        if let Some(slot) = below.get_mut(l - 1) {
            *slot = Some(LevelBufs {
                k: k.map(|v| v * 0.5),
                ..lv
            });
        }
    }
    let [Some(l1), Some(l2), Some(l3)] = &below else {
        return Err(ShapeError::ZeroDimension { what: "unet level" }.into());
    };
    let base = level0.depth_base;
    let levels = [*level0, view(l1, base), view(l2, base), view(l3, base)];

    let volumes = Volumes {
        weights,
        dims,
        levels: &levels,
        isa: Isa::best(),
    };
    match dims.volumes {
        VolumeFormat::F32 => volumes.run::<f32>(cost_logits, &mut s),
        VolumeFormat::F16 => volumes.run::<f16>(cost_logits, &mut s),
    }
}

/// The eleven layers over volumes stored as one element type.
struct Volumes<'v, 'w> {
    weights: &'v UnetWeights<'w>,
    dims: &'v UnetDims,
    levels: &'v [NcaLevel<'v>; UNET_LEVELS],
    isa: Isa,
}

impl Volumes<'_, '_> {
    /// Layer `i`'s parameters, its level and weights.
    fn layer(&self, i: usize) -> Result<(NcaParams, &NcaLevel<'_>, &NcaWeights<'_>)> {
        let (Some(shape), Some(&l), Some(w)) = (
            UNET_SHAPES.get(i),
            LAYER_LEVEL.get(i),
            self.weights.layers.get(i),
        ) else {
            return Err(Error::from(ShapeError::ZeroDimension {
                what: "unet layer",
            }));
        };
        let p = layer_params(self.dims, shape, l);
        let level = self.levels.get(l).ok_or(ShapeError::Overflow)?;
        Ok((p, level, w))
    }

    /// Layer `i` reading `input`: the logits go out channel-first; on the fast paths the
    /// volumes between the layers are pixel-major (each pixel's `D x C` values contiguous for
    /// the gather). The input is the previous output's layout, or for conv0 the cost's.
    fn variant(&self, i: usize, input: VolumeLayout) -> NcaVariant {
        NcaVariant {
            isa: self.isa,
            input,
            output: if i + 1 == UNET_LAYERS {
                VolumeLayout::ChannelFirst
            } else {
                self.inner()
            },
        }
    }

    /// The layout of the volumes between the layers.
    fn inner(&self) -> VolumeLayout {
        if self.isa == Isa::Scalar {
            VolumeLayout::ChannelFirst
        } else {
            VolumeLayout::PixelMajor
        }
    }

    /// Layer `i` from `x` (laid out as `input`) into `out`, each cut to the layer's length.
    fn run_layer<I: VolumeElement, O: VolumeElement>(
        &self,
        i: usize,
        input: VolumeLayout,
        x: &[I],
        out: &mut [O],
        sc: &mut [f32],
    ) -> Result<()> {
        let (p, level, w) = self.layer(i)?;
        let (out_len, sc_len) = (p.output_len()?, nca_scratch_len(&p)?);
        let out = out.get_mut(..out_len).ok_or(ShapeError::Overflow)?;
        let sc = sc.get_mut(..sc_len).ok_or(ShapeError::Overflow)?;
        let x = x.get(..p.input_len()?).ok_or(ShapeError::Overflow)?;
        nca_with(self.variant(i, input), &p, x, level, w, None, out, sc)?;
        probe::emit_volume(
            probe::stage_name(self.weights.stage, probe::UNET_FIRST + i),
            out,
        );
        Ok(())
    }

    /// Up layer `i` from `x` added onto its skip volume in place.
    fn run_up<S: VolumeElement>(
        &self,
        i: usize,
        x: &[S],
        skip: &mut [S],
        sc: &mut [f32],
    ) -> Result<()> {
        let (p, level, w) = self.layer(i)?;
        let (out_len, sc_len) = (p.output_len()?, nca_scratch_len(&p)?);
        let skip = skip.get_mut(..out_len).ok_or(ShapeError::Overflow)?;
        let sc = sc.get_mut(..sc_len).ok_or(ShapeError::Overflow)?;
        let x = x.get(..p.input_len()?).ok_or(ShapeError::Overflow)?;
        let variant = self.variant(i, self.inner());
        nca_onto_skip_with(variant, &p, x, level, w, skip, sc)?;
        probe::emit_volume(
            probe::stage_name(self.weights.stage, probe::UNET_FIRST + i),
            skip,
        );
        Ok(())
    }

    /// The whole U-Net with its volumes stored as `S`.
    fn run<S: VolumeElement>(&self, cost_logits: &mut [f32], s: &mut Arena<'_>) -> Result<()> {
        let dims = self.dims;
        let c0 = s.alloc::<S>(volume(dims, 0))?;
        let c2 = s.alloc::<S>(volume(dims, 1))?;
        let c4 = s.alloc::<S>(volume(dims, 2))?;
        let work = s.alloc::<S>(volume(dims, 1))?;
        let scratch = s.alloc::<f32>(scratch_len(dims))?;
        let n0 = level_pixels(dims, 0);
        // On the fast paths the cost volume is transposed to pixel-major `(h, w, D)` into the
        // working volume (free until conv1 writes it; `B D n / 2 >= D n` for `B >= 2`), so
        // conv0's gather reads each tap's `D` values as one run instead of one value per
        // plane.
        let cost_len = dims.depth.checked_mul(n0).ok_or(ShapeError::Overflow)?;
        if self.inner() == VolumeLayout::PixelMajor && work.len() >= cost_len {
            let cost = cost_logits.get(..cost_len).ok_or(ShapeError::Overflow)?;
            transpose_to_pixel_major(cost, dims.depth, n0, work);
            self.run_layer(0, VolumeLayout::PixelMajor, work, c0, scratch)?;
        } else {
            self.run_layer(0, VolumeLayout::ChannelFirst, cost_logits, c0, scratch)?;
        }
        let inner = self.inner();
        self.run_layer(1, inner, c0, work, scratch)?;
        self.run_layer(2, inner, work, c2, scratch)?;
        self.run_layer(3, inner, c2, work, scratch)?;
        self.run_layer(4, inner, work, c4, scratch)?;
        // conv5 (level 3) and conv6 take the two halves of the first level-2-sized part of
        // the working volume (level 3 has half of level 2's elements).
        let (deep_a, deep_b) = work.split_at_mut(volume(dims, 3));
        self.run_layer(5, inner, c4, deep_a, scratch)?;
        self.run_layer(6, inner, deep_a, deep_b, scratch)?;
        self.run_up(7, deep_b, c4, scratch)?;
        self.run_up(8, c4, c2, scratch)?;
        self.run_up(9, c2, c0, scratch)?;
        self.run_layer(10, inner, c0, cost_logits, scratch)
    }
}

/// `out[p D + l] = planes[l n + p]`: `depth` planes of `n` values to pixel-major, stored as
/// `S` (`out` holds at least `depth n`; a shorter one is left as it is, which the caller
/// rules out).
fn transpose_to_pixel_major<S: VolumeElement>(
    planes: &[f32],
    depth: usize,
    n: usize,
    out: &mut [S],
) {
    let Some(out) = out.get_mut(..depth.saturating_mul(n)) else {
        return;
    };
    for (l, plane) in planes.chunks_exact(n).take(depth).enumerate() {
        for (dst, &v) in out.iter_mut().skip(l).step_by(depth).zip(plane) {
            *dst = S::from_f32(v);
        }
    }
}

/// A level's buffers as the NCA layer's view; every level's starts are offsets from the same
/// `depth_base` as level 0's.
fn view<'b>(l: &'b LevelBufs<'_>, depth_base: f32) -> NcaLevel<'b> {
    NcaLevel {
        start: l.start,
        step: l.step,
        normal: l.normal,
        feat: l.feat,
        fx: l.k[0],
        fy: l.k[1],
        cx: l.k[2],
        cy: l.k[3],
        depth_base,
    }
}
