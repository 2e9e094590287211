//! The cascade: the mono prior scaled to metres (A5), then stages 1..3 (DRP range,
//! candidates, fused cost, NCA U-Net, softmax + regression) with each stage's depth the next
//! stage's D_cur (train/adrmvs/network.py `ADRMVS.forward`).
//!
//! Every map here is at the feature (half) resolution `h x w` except the prior's inputs.

use super::cost::{range_candidates, stage_cost, stage_cost_plan, Candidates, Source, ViewWeights};
use super::drp::{depth_range, depth_range_plan, RangeScale};
use super::unet::{unet, unet_plan, UnetDims};
use super::weights::{NetworkWeights, STAGES};
use crate::arena::{Arena, ArenaPlan};
use crate::blob::ModelConfig;
use crate::error::{Error, Result, ShapeError};
use crate::geometry::Intrinsics;
use crate::ops::check_len;
use crate::ops::nca::NcaLevel;
use crate::ops::sample::MapDims;
use crate::ops::softmax::{softmax_regression, Confidence, Hypotheses};
use crate::probe;
use crate::profile::{self, Block};

/// Lower bound of the mono range's span `r_max - r_min` (the twin's `clamp_min(1e-12)`).
const MONO_SPAN_EPS: f32 = 1e-12;

/// How the relative mono depth relates to distance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum MonoKind {
    /// Larger is nearer (DepthAnythingV2 disparity-like output).
    Inverse,
    /// Larger is farther (depth-like).
    Depth,
}

/// The relative mono depth's per-image range and kind.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct MonoRange {
    /// Smallest value of the image's mono map.
    pub r_min: f32,
    /// Largest value of the image's mono map.
    pub r_max: f32,
    /// Inverse or depth-like.
    pub kind: MonoKind,
}

impl MonoRange {
    /// Check the range: both ends finite and `r_min <= r_max` (a mono map's min and max).
    ///
    /// # Errors
    /// `InvalidParameter` otherwise.
    pub fn validate(&self) -> Result<()> {
        if !(self.r_min.is_finite() && self.r_max.is_finite() && self.r_min <= self.r_max) {
            return Err(crate::error::Error::InvalidParameter {
                what: "mono range (finite, r_min <= r_max)",
            });
        }
        Ok(())
    }
}

/// D_m (A5) at half resolution as the offset the stages carry, `D_m - d_min`: the mono map
/// `mono` `(H, W)` scaled to `[0, d_max - d_min]`, `(d_max - d_min) frac` with
/// `frac = (r_max - r) / span` (inverse) or `(r - r_min) / span`,
/// `span = max(r_max - r_min, 1e-12)`, then every even pixel kept (`out` `(H / 2, W / 2)`,
/// H and W even). D_m itself is `d_min + out`.
///
/// # Errors
/// `Unsupported` for odd H or W; `LengthMismatch` for a wrong slice length;
/// `InvalidParameter` for a bad `range` ([`MonoRange::validate`]).
pub fn prior_depth_offset(
    mono: &[f32],
    (height, width): (usize, usize),
    range: &MonoRange,
    d_min: f32,
    d_max: f32,
    out: &mut [f32],
) -> Result<()> {
    check_even(height, width)?;
    range.validate()?;
    let n = height.checked_mul(width).ok_or(ShapeError::Overflow)?;
    check_len("mono depth", mono.len(), n)?;
    check_len("prior depth", out.len(), n / 4)?;
    let span = (range.r_max - range.r_min).max(MONO_SPAN_EPS);
    let (ho, wo) = (height / 2, width / 2);
    for (i, row) in out.chunks_exact_mut(wo).take(ho).enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            // (2i, 2j) is inside the (H, W) map checked above.
            let r = mono.get(2 * i * width + 2 * j).copied().unwrap_or(0.0);
            let frac = match range.kind {
                MonoKind::Inverse => (range.r_max - r) / span,
                MonoKind::Depth => (r - range.r_min) / span,
            };
            *v = (d_max - d_min) * frac;
        }
    }
    Ok(())
}

/// N_m: the mono normals `normal` `(3, H, W)` made unit length (a zero vector stays zero)
/// into `full` `(3, H, W)`, and their even-pixel subsample into `half` `(3, H/2, W/2)`.
///
/// # Errors
/// `Unsupported` for odd H or W; `LengthMismatch` for a wrong slice length.
pub fn prior_normals(
    normal: &[f32],
    (height, width): (usize, usize),
    full: &mut [f32],
    half: &mut [f32],
) -> Result<()> {
    check_even(height, width)?;
    let n = height.checked_mul(width).ok_or(ShapeError::Overflow)?;
    let n3 = n.checked_mul(3).ok_or(ShapeError::Overflow)?;
    check_len("mono normals", normal.len(), n3)?;
    check_len("prior normals", full.len(), n3)?;
    check_len("prior normals (half)", half.len(), n3 / 4)?;
    let (x, rest) = normal.split_at(n);
    let (y, z) = rest.split_at(n);
    let (fx, rest) = full.split_at_mut(n);
    let (fy, fz) = rest.split_at_mut(n);
    for (((&a, &b), &c), ((ox, oy), oz)) in x
        .iter()
        .zip(y)
        .zip(z)
        .zip(fx.iter_mut().zip(fy.iter_mut()).zip(fz.iter_mut()))
    {
        let norm = crate::math::sqrt(a * a + b * b + c * c);
        let (ua, ub, uc) = if norm > 0.0 {
            let d = norm.max(1e-30);
            (a / d, b / d, c / d)
        } else {
            (0.0, 0.0, 0.0)
        };
        (*ox, *oy, *oz) = (ua, ub, uc);
    }
    let (ho, wo) = (height / 2, width / 2);
    for (ch, plane) in half.chunks_exact_mut(ho * wo).take(3).enumerate() {
        for (i, row) in plane.chunks_exact_mut(wo).enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                // Inside the (3, H, W) map checked above.
                *v = full
                    .get((ch * height + 2 * i) * width + 2 * j)
                    .copied()
                    .unwrap_or(0.0);
            }
        }
    }
    Ok(())
}

/// H and W non-zero and even.
fn check_even(height: usize, width: usize) -> Result<()> {
    if height == 0 || width == 0 {
        return Err(ShapeError::ZeroDimension { what: "prior size" }.into());
    }
    if !height.is_multiple_of(2) {
        return Err(ShapeError::Unsupported {
            what: "prior height not even",
            got: height,
        }
        .into());
    }
    if !width.is_multiple_of(2) {
        return Err(ShapeError::Unsupported {
            what: "prior width not even",
            got: width,
        }
        .into());
    }
    Ok(())
}

/// What every stage reads: the half-resolution reference features and sources, the
/// reference K of that map, the depth-range scale and the half-resolution unit prior
/// normals.
#[derive(Debug, Clone, Copy)]
pub struct StageInputs<'s> {
    /// Reference features `(F, h, w)`.
    pub reference: &'s [f32],
    /// Source views (features and homographies at `h x w`).
    pub sources: &'s [Source<'s>],
    /// `F`, `h`, `w`.
    pub dims: MapDims,
    /// Reference intrinsics of the `h x w` map.
    pub k_half: &'s Intrinsics,
    /// `[d_min, d_max]` and the interval.
    pub scale: &'s RangeScale,
    /// N_m at `h x w` `(3, h, w)`.
    pub prior_normal: &'s [f32],
}

/// Per-stage outputs, each `(h, w)`.
#[derive(Debug)]
pub struct StageOutputs<'o> {
    /// D_pred of stage 1, 2, 3.
    pub depth: [&'o mut [f32]; STAGES],
    /// R_k of stage 1, 2, 3.
    pub range: [&'o mut [f32]; STAGES],
    /// Max-probability confidence of stage 1, 2, 3.
    pub confidence: [&'o mut [f32]; STAGES],
}

/// `parent` followed by [`run_stages`]'s scratch for `config`, `sources` source views and a
/// `h x w` feature map: the shared view weights, then per stage its candidates, cost (the
/// U-Net turns it into the logits in place), start and step plus the deepest of the DRP,
/// cost and U-Net scratch.
pub const fn stages_plan(
    parent: ArenaPlan,
    config: &ModelConfig,
    sources: usize,
    height: usize,
    width: usize,
) -> ArenaPlan {
    let n = height.saturating_mul(width);
    let outer = parent.child().with::<f32>(sources.saturating_mul(n));
    let mut joined = outer;
    let mut k = 0;
    while k < STAGES {
        let d = config.candidates[k];
        let dn = d.saturating_mul(n);
        let mut stage = outer
            .child()
            .with::<f32>(dn)
            .with::<f32>(dn)
            .with::<f32>(n)
            .with::<f32>(n);
        stage = depth_range_plan(stage, config.drp_channels, n);
        stage = stage_cost_plan(stage, sources, config.feature_channels, d, n, k == 0);
        let dims = UnetDims {
            base: config.unet_base_channels,
            depth: d,
            height,
            width,
            feat_channels: config.feature_channels,
            volumes: config.volumes,
        };
        stage = unet_plan(stage, &dims);
        joined = joined.join(stage);
        k += 1;
    }
    parent.join(joined)
}

/// How [`Error::NonFiniteOutput`] names each stage's depth.
const STAGE_DEPTH: [&str; STAGES] = ["stage 1 depth", "stage 2 depth", "stage 3 depth"];

/// `Error::NonFiniteOutput` naming `what` if any value of `values` is not finite: a NaN
/// would otherwise flow into the next stage's candidates and come out as a plausible-looking
/// map of garbage.
pub(crate) fn check_finite(what: &'static str, values: &[f32]) -> Result<()> {
    let count = values.iter().filter(|v| !v.is_finite()).count();
    if count == 0 {
        return Ok(());
    }
    Err(Error::NonFiniteOutput {
        what,
        count,
        of: values.len(),
    })
}

/// Stages 1..3 from the prior offset `prior_offset` `(h, w)` (D_m - d_min, as
/// [`prior_depth_offset`] writes it): each stage's range, depth (absolute metres) and
/// confidence into `out`, its depth the next stage's D_cur. Scratch: exactly [`stages_plan`].
///
/// Inside, depths are offsets from d_min (see [`Candidates`]); `out.depth` holds the offsets
/// while the stages run and gets d_min added once all three are done.
///
/// # Errors
/// `ZeroDimension` without sources; `LengthMismatch` for a wrong slice length;
/// `ArenaTooSmall` (checked before any work); `NonFiniteOutput` naming the stage whose depth
/// is not finite everywhere; the layers' errors otherwise.
pub fn run_stages(
    weights: &NetworkWeights<'_>,
    inputs: &StageInputs<'_>,
    prior_offset: &[f32],
    arena: &mut Arena<'_>,
    out: &mut StageOutputs<'_>,
) -> Result<()> {
    let config = &weights.model.config;
    let (h, w) = (inputs.dims.height, inputs.dims.width);
    let n = h.checked_mul(w).ok_or(ShapeError::Overflow)?;
    if inputs.sources.is_empty() {
        return Err(ShapeError::ZeroDimension { what: "sources" }.into());
    }
    if inputs.dims.channels != config.feature_channels {
        return Err(ShapeError::LengthMismatch {
            what: "stage feature channels",
            got: inputs.dims.channels,
            expected: config.feature_channels,
        }
        .into());
    }
    let fl = n
        .checked_mul(inputs.dims.channels)
        .ok_or(ShapeError::Overflow)?;
    check_len("stage reference features", inputs.reference.len(), fl)?;
    check_len("stage prior depth", prior_offset.len(), n)?;
    check_len(
        "stage prior normals",
        inputs.prior_normal.len(),
        n.saturating_mul(3),
    )?;
    for k in 0..STAGES {
        check_len("stage depth", out.depth[k].len(), n)?;
        check_len("stage range", out.range[k].len(), n)?;
        check_len("stage confidence", out.confidence[k].len(), n)?;
    }
    let plan = stages_plan(ArenaPlan::new(), config, inputs.sources.len(), h, w);
    arena.check(&plan)?;
    let base = inputs.scale.d_min;

    let mut outer = arena.scope();
    let view_weights = outer.alloc::<f32>(
        inputs
            .sources
            .len()
            .checked_mul(n)
            .ok_or(ShapeError::Overflow)?,
    )?;
    let StageOutputs {
        depth,
        range,
        confidence,
    } = out;
    for k in 0..STAGES {
        let d = config.candidates[k];
        let dn = d.checked_mul(n).ok_or(ShapeError::Overflow)?;
        let (done, rest) = depth.split_at_mut(k);
        let d_cur: &[f32] = match done.last() {
            Some(prev) => prev,
            None => prior_offset,
        };
        let (Some(depth_k), Some(range_k), Some(conf_k)) =
            (rest.first_mut(), range.get_mut(k), confidence.get_mut(k))
        else {
            return Err(Error::Shape(ShapeError::Overflow));
        };
        let mut s = outer.scope();
        let cand = s.alloc::<f32>(dn)?;
        // The fused cost, then (the U-Net writes over it) the logits.
        let cost = s.alloc::<f32>(dn)?;
        let start = s.alloc::<f32>(n)?;
        let step = s.alloc::<f32>(n)?;
        let drp = weights.model.drp.get(k).ok_or(ShapeError::Overflow)?;
        // The DRP's depth-to-normal needs absolute depths; `start` holds them until it is
        // filled below.
        for (a, &c) in start.iter_mut().zip(d_cur) {
            *a = c + base;
        }
        {
            let _p = profile::span(Block::Drp, Some(k));
            depth_range(
                drp,
                &*start,
                inputs.prior_normal,
                (h, w),
                inputs.k_half,
                inputs.scale,
                &mut s,
                range_k,
            )?;
        }
        probe::emit(probe::stage_name(k, probe::RANGE), range_k);
        let cost_span = profile::span(Block::Cost, Some(k));
        range_candidates(d_cur, range_k, d, cand)?;
        probe::emit(probe::stage_name(k, probe::CANDIDATES), cand);
        let spacing = (d - 1) as f32;
        for (((a, t), &c), &r) in start
            .iter_mut()
            .zip(step.iter_mut())
            .zip(d_cur)
            .zip(&**range_k)
        {
            *a = c - r;
            *t = 2.0 * r / spacing;
        }
        let vw = if k == 0 {
            ViewWeights::Compute(&mut *view_weights)
        } else {
            ViewWeights::Reuse(&*view_weights)
        };
        stage_cost(
            &weights.model.view_weight,
            inputs.reference,
            inputs.sources,
            inputs.dims,
            Candidates {
                offsets: cand,
                base,
            },
            d,
            vw,
            &mut s,
            cost,
        )?;
        drop(cost_span);
        probe::emit(probe::stage_name(k, probe::COST), cost);
        let level0 = NcaLevel {
            start,
            step,
            normal: inputs.prior_normal,
            feat: inputs.reference,
            fx: inputs.k_half.fx(),
            fy: inputs.k_half.fy(),
            cx: inputs.k_half.cx(),
            cy: inputs.k_half.cy(),
            depth_base: base,
        };
        let dims = UnetDims {
            base: config.unet_base_channels,
            depth: d,
            height: h,
            width: w,
            feat_channels: config.feature_channels,
            volumes: config.volumes,
        };
        let reg = weights.reg.get(k).ok_or(ShapeError::Overflow)?;
        {
            let _p = profile::span(Block::Unet, Some(k));
            unet(reg, &dims, &level0, cost, &mut s)?;
        }
        let _p = profile::span(Block::Readout, Some(k));
        softmax_regression(
            cost,
            d,
            n,
            Hypotheses::PerPixel(cand),
            depth_k,
            Some((Confidence::MaxProb, conf_k)),
        )?;
        // The stage's depth as an offset from d_min (the base is added after the loop).
        probe::emit(probe::stage_name(k, probe::DEPTH), depth_k);
        probe::emit(probe::stage_name(k, probe::CONFIDENCE), conf_k);
        check_finite(
            STAGE_DEPTH.get(k).copied().unwrap_or("stage depth"),
            depth_k,
        )?;
    }
    for d in depth.iter_mut() {
        for v in d.iter_mut() {
            *v += base;
        }
    }
    Ok(())
}
