//! Depth candidates, plane-sweep similarity, view weights and the fused cost volume
//! (`train/adrmvs/cost.py`, docs/architecture.md sec. 1 step 5 and sec. 4 "View weights").
//!
//! ```text
//! d_l    = (D_cur - R) + l * (2 R / (D - 1))          l = 0..D-1, no clamp (A11)
//! sim_i  = mean_c( ref_c * bilinear(src_i, H_i(x, y, d_l))_c )   zeros outside, p_z < 1e-6 -> 0
//! w_i    = max_l sigmoid(conv(relu(conv(relu(conv(sim_i))))))    1x1x1, 1 -> 16 -> 8 -> 1
//! S      = sum_i w_i sim_i / (1e-5 + sum_i w_i)
//! ```
//! Volumes are depth-major `(D, h, w)`; feature maps `(C, h, w)`.

use super::weights::{ViewWeightWeights, VIEW_WEIGHT_CHANNELS};
use crate::arena::{Arena, ArenaPlan};
use crate::error::{Result, ShapeError};
use crate::geometry::PairHomography;
use crate::ops::check_len;
use crate::ops::linear::linear;
use crate::ops::sample::{dense_bilinear_taps, MapDims, MapLayout};
use crate::simd::Isa;

mod fast;
mod warp;

/// The fusion epsilon (GoMVS).
pub const FUSION_EPS: f32 = 1e-5;

/// `D * n` with `D >= 2` and `n >= 1`.
fn volume_len(depth: usize, n: usize) -> Result<usize> {
    if depth < 2 {
        return Err(ShapeError::Unsupported {
            what: "candidates per pixel (>= 2)",
            got: depth,
        }
        .into());
    }
    if n == 0 {
        return Err(ShapeError::ZeroDimension { what: "pixels" }.into());
    }
    depth
        .checked_mul(n)
        .ok_or_else(|| ShapeError::Overflow.into())
}

/// Uniform candidates around D_cur: `candidates` `(depth, n)` gets `start + l step` with
/// `start = D_cur - R`, `step = 2 R / (depth - 1)` (computed in this order, as the twin).
///
/// # Errors
/// `Unsupported` for `depth < 2`; `LengthMismatch` for a wrong slice length.
pub fn range_candidates(
    d_cur: &[f32],
    range: &[f32],
    depth: usize,
    candidates: &mut [f32],
) -> Result<()> {
    let n = d_cur.len();
    check_len("candidates", candidates.len(), volume_len(depth, n)?)?;
    check_len("range", range.len(), n)?;
    let denom = (depth - 1) as f32;
    for (l, slice) in candidates.chunks_exact_mut(n).enumerate() {
        let lf = l as f32;
        for ((o, &d), &r) in slice.iter_mut().zip(d_cur).zip(range) {
            let start = d - r;
            let step = 2.0 * r / denom;
            *o = start + lf * step;
        }
    }
    Ok(())
}

/// Per-pixel depth candidates `(depth, h, w)` as offsets from `base` (metres).
///
/// The network carries depths as offsets from d_min: in f32 a 500 m depth is only good to
/// 3e-5 m, a sizeable part of a late-stage step, while the NCA's plane-induced indices need
/// differences of depths (`ops::nca`, step 5). The warp adds `base` back per candidate.
#[derive(Debug, Clone, Copy)]
pub struct Candidates<'c> {
    /// `(depth, h, w)` offsets from `base`.
    pub offsets: &'c [f32],
    /// The depth the offsets are measured from (metres).
    pub base: f32,
}

impl<'c> Candidates<'c> {
    /// Absolute depths (`base` 0).
    pub const fn absolute(depths: &'c [f32]) -> Self {
        Self {
            offsets: depths,
            base: 0.0,
        }
    }
}

/// Warp + correlation of one source view: `similarity` `(depth, h, w)` gets, at each
/// reference pixel and candidate, the channel mean of `reference * warped source`.
///
/// `reference` is the `(c, h, w)` map of `dims`, `source` the `(c, hs, ws)` map of
/// `source_dims` (same channels; a tile's source window may be larger than the reference
/// window), `hom` the pair's homography between these two maps, `candidates`
/// `(depth, h, w)` (each warped at `base + offset`). `scratch` holds `c` floats (one warped
/// feature vector). This is the reference loop; [`warp_similarity`] takes a source in
/// either layout and the fast path.
///
/// # Errors
/// `ZeroDimension` / `Unsupported` for empty sizes or `depth < 2`; `LengthMismatch` for a
/// wrong slice length or differing channel counts.
#[allow(clippy::too_many_arguments)]
pub fn similarity(
    reference: &[f32],
    dims: MapDims,
    source: &[f32],
    source_dims: MapDims,
    hom: &PairHomography,
    candidates: Candidates<'_>,
    depth: usize,
    scratch: &mut [f32],
    similarity: &mut [f32],
) -> Result<()> {
    let src = Source {
        features: source,
        height: source_dims.height,
        width: source_dims.width,
        homography: hom,
        layout: MapLayout::ChannelFirst,
    };
    check_len("source channels", source_dims.channels, dims.channels)?;
    warp_similarity(
        Isa::Scalar,
        reference,
        dims,
        &src,
        candidates,
        depth,
        scratch,
        similarity,
    )
}

/// [`similarity`] of a [`Source`] in either layout on `isa`: [`Isa::Scalar`] (and any
/// channel-first source) runs the reference loop, whose sums are the same in both layouts;
/// the other variants run the fast path on a pixel-major source of 8, 16, 24 or 32 channels
/// (`warp.rs`), whose sums are in the same order too, so every variant gives the same bits.
///
/// # Errors
/// As [`similarity`]; `Unsupported` for an instruction set this CPU cannot run.
#[allow(clippy::too_many_arguments)]
pub fn warp_similarity(
    isa: Isa,
    reference: &[f32],
    dims: MapDims,
    source: &Source<'_>,
    candidates: Candidates<'_>,
    depth: usize,
    scratch: &mut [f32],
    similarity: &mut [f32],
) -> Result<()> {
    let map_len = dims.element_count()?;
    let (c, h, w) = (dims.channels, dims.height, dims.width);
    let n = h * w;
    let vol = volume_len(depth, n)?;
    check_len("reference features", reference.len(), map_len)?;
    let source_dims = MapDims::new(c, source.height, source.width);
    check_len(
        "source features",
        source.features.len(),
        source_dims.element_count()?,
    )?;
    check_len("candidates", candidates.offsets.len(), vol)?;
    check_len("similarity", similarity.len(), vol)?;
    // Bilinear warp (4 taps) plus the correlation, per channel and candidate.
    crate::profile::macs(&[vol, c, 5]);
    let have = scratch.len();
    // The reference pixel's channels, gathered once per pixel for its D candidates.
    let ref_px = scratch
        .get_mut(..c)
        .ok_or(ShapeError::ScratchTooSmall { need: c, have })?;
    let isa = isa.checked()?;
    if isa != Isa::Scalar && source.layout == MapLayout::PixelMajor && warp::handles(c) {
        let job = warp::Warp {
            reference,
            dims,
            source,
            candidates,
            depth,
        };
        return warp::run(isa, &job, similarity);
    }
    let Candidates {
        offsets: candidates,
        base,
    } = candidates;
    let (hs, ws) = (source.height, source.width);
    let plane = hs * ws;
    let (features, layout, hom) = (source.features, source.layout, source.homography);
    let inv_c = 1.0 / c as f32;
    for y in 0..h {
        for x in 0..w {
            let rotated = hom.rotate_pixel(x as f32, y as f32);
            let j = y * w + x;
            for (ch, r) in ref_px.iter_mut().enumerate() {
                *r = reference.get(ch * n + j).copied().unwrap_or(0.0);
            }
            for l in 0..depth {
                // j < n and l < depth: inside the validated (depth, n) volumes.
                let idx = l * n + j;
                similarity[idx] = match hom.map_rotated(rotated, candidates[idx] + base) {
                    Some([u, v]) => {
                        // The warped source channel is the four taps' sum in tap order, as
                        // `sample_bilinear` gives it, fused with the correlation.
                        let t = dense_bilinear_taps(u, v, hs, ws);
                        let mut dot = 0.0f32;
                        for (ch, &r) in ref_px.iter().enumerate() {
                            // Tap indices are inside the plane by construction.
                            let at = |k: usize| {
                                let i = layout.index(ch, t[k].0.min(plane - 1), c, plane);
                                features.get(i).copied().unwrap_or(0.0)
                            };
                            let warped =
                                t[0].1 * at(0) + t[1].1 * at(1) + t[2].1 * at(2) + t[3].1 * at(3);
                            dot += r * warped;
                        }
                        dot * inv_c
                    }
                    None => 0.0,
                };
            }
        }
    }
    Ok(())
}

/// `parent` followed by [`view_weight`]'s scratch for `n` pixels.
pub const fn view_weight_plan(parent: ArenaPlan, n: usize) -> ArenaPlan {
    let child = parent
        .child()
        .with::<f32>(n.saturating_mul(VIEW_WEIGHT_CHANNELS[0]))
        .with::<f32>(n.saturating_mul(VIEW_WEIGHT_CHANNELS[1]))
        .with::<f32>(n);
    parent.join(child)
}

/// `parent` followed by [`stage_cost`]'s scratch: `sources` source views of `channels`
/// channels, `depth` candidates, `n` pixels, with the view weights computed or reused.
pub const fn stage_cost_plan(
    parent: ArenaPlan,
    sources: usize,
    channels: usize,
    depth: usize,
    n: usize,
    compute_weights: bool,
) -> ArenaPlan {
    let child = parent
        .child()
        .with::<f32>(sources.saturating_mul(depth).saturating_mul(n))
        .with::<f32>(channels);
    let child = if compute_weights {
        view_weight_plan(child, n)
    } else {
        child
    };
    parent.join(child)
}

/// The view weight `(n)` of one source's similarity volume `(depth, n)`: the 1x1x1 net
/// `1 -> 16 -> 8 -> 1` (ReLU, ReLU, sigmoid) per sample, then the maximum over depth.
/// Scratch: `(16 + 8 + 1) n` floats from `arena` for the reference loops
/// ([`Isa::best`] = scalar); the fast path (any other variant) works in registers on blocks
/// of pixels and needs none.
///
/// # Errors
/// `Unsupported` for `depth < 2`; `LengthMismatch` for a wrong slice length; `ArenaTooSmall`.
pub fn view_weight(
    w: &ViewWeightWeights<'_>,
    similarity: &[f32],
    depth: usize,
    n: usize,
    arena: &mut Arena<'_>,
    weight: &mut [f32],
) -> Result<()> {
    view_weight_with(Isa::best(), w, similarity, depth, n, arena, weight)
}

/// [`view_weight`] on a given instruction-set variant (`Isa::Scalar`: the reference loops).
///
/// # Errors
/// As [`view_weight`]; `Unsupported` if this CPU cannot run `isa`.
pub fn view_weight_with(
    isa: Isa,
    w: &ViewWeightWeights<'_>,
    similarity: &[f32],
    depth: usize,
    n: usize,
    arena: &mut Arena<'_>,
    weight: &mut [f32],
) -> Result<()> {
    check_len("similarity", similarity.len(), volume_len(depth, n)?)?;
    check_len("view weight", weight.len(), n)?;
    let [c0, c1] = VIEW_WEIGHT_CHANNELS;
    if isa != Isa::Scalar {
        // The same MACs as the reference's three `linear` calls per slice.
        crate::profile::macs(&[depth, n, c0 + c0 * c1 + c1]);
        return fast::view_weight(isa, w, similarity, depth, n, weight);
    }
    let [l0, l1, l2] = &w.convs;
    let mut s = arena.scope();
    let h0 = s.alloc::<f32>(n.saturating_mul(c0))?;
    let h1 = s.alloc::<f32>(n.saturating_mul(c1))?;
    let o = s.alloc::<f32>(n)?;
    weight.fill(f32::NEG_INFINITY);
    for slice in similarity.chunks_exact(n) {
        linear(slice, 1, n, l0.weights, l0.bias, c0, h0)?;
        relu(h0);
        linear(h0, c0, n, l1.weights, l1.bias, c1, h1)?;
        relu(h1);
        linear(h1, c1, n, l2.weights, l2.bias, 1, o)?;
        for (wt, &v) in weight.iter_mut().zip(o.iter()) {
            let sig = crate::math::sigmoid(v);
            // `>` keeps NaN out unless every sample is NaN, as torch.max propagates NaN.
            if sig > *wt || sig.is_nan() {
                *wt = sig;
            }
        }
    }
    Ok(())
}

fn relu(x: &mut [f32]) {
    for v in x {
        if *v < 0.0 {
            *v = 0.0;
        }
    }
}

/// The fused cost `S = sum_i w_i sim_i / (1e-5 + sum_i w_i)` `(depth, n)` from the stacked
/// per-source similarity volumes `(sources, depth, n)` and weights `(sources, n)`.
///
/// # Errors
/// `ZeroDimension` for no sources; `LengthMismatch` if a length disagrees.
pub fn fuse_cost(
    similarities: &[f32],
    weights: &[f32],
    sources: usize,
    depth: usize,
    n: usize,
    cost: &mut [f32],
) -> Result<()> {
    let vol = volume_len(depth, n)?;
    if sources == 0 {
        return Err(ShapeError::ZeroDimension { what: "sources" }.into());
    }
    let all = vol.checked_mul(sources).ok_or(ShapeError::Overflow)?;
    check_len("similarities", similarities.len(), all)?;
    check_len("view weights", weights.len(), sources * n)?;
    check_len("cost", cost.len(), vol)?;
    for (idx, out) in cost.iter_mut().enumerate() {
        let j = idx % n;
        let (mut num, mut den) = (0.0f32, 0.0f32);
        for i in 0..sources {
            // i < sources, idx < vol, j < n: inside the validated stacks.
            let w = weights[i * n + j];
            num += w * similarities[i * vol + idx];
            den += w;
        }
        *out = num / (FUSION_EPS + den);
    }
    Ok(())
}

/// One source view of a stage: its feature map and its homography to the reference.
#[derive(Debug, Clone, Copy)]
pub struct Source<'s> {
    /// `C x height x width` features in `layout` (the reference's `C`; any size).
    pub features: &'s [f32],
    /// Feature map height.
    pub height: usize,
    /// Feature map width.
    pub width: usize,
    /// Reference map -> this map homography.
    pub homography: &'s PairHomography,
    /// How `features` lie: channel-first (the FPN's output) or pixel-major (the feature
    /// store, which the fast warp reads a tap's channels from as one run).
    pub layout: MapLayout,
}

/// Where a stage's view weights come from (they are computed in stage 1 and reused, A10).
#[derive(Debug)]
pub enum ViewWeights<'w> {
    /// Compute them from this stage's similarities into `(sources, n)`.
    Compute(&'w mut [f32]),
    /// Reuse earlier ones, `(sources, n)`.
    Reuse(&'w [f32]),
}

/// A stage's fused cost volume `cost` `(depth, h, w)`: warp + correlation of every source at
/// `candidates` `(depth, h, w)`, the view weights ([`ViewWeights`]), then [`fuse_cost`].
/// Scratch from `arena`: exactly [`stage_cost_plan`].
///
/// # Errors
/// `ZeroDimension` for no sources; `LengthMismatch` for a wrong slice length;
/// `ArenaTooSmall`; the operators' errors otherwise.
#[allow(clippy::too_many_arguments)]
pub fn stage_cost(
    view_net: &ViewWeightWeights<'_>,
    reference: &[f32],
    sources: &[Source<'_>],
    dims: MapDims,
    candidates: Candidates<'_>,
    depth: usize,
    weights: ViewWeights<'_>,
    arena: &mut Arena<'_>,
    cost: &mut [f32],
) -> Result<()> {
    let n = dims
        .height
        .checked_mul(dims.width)
        .ok_or(ShapeError::Overflow)?;
    let vol = volume_len(depth, n)?;
    if sources.is_empty() {
        return Err(ShapeError::ZeroDimension { what: "sources" }.into());
    }
    let wlen = sources.len().checked_mul(n).ok_or(ShapeError::Overflow)?;
    match &weights {
        ViewWeights::Compute(w) => check_len("view weights", w.len(), wlen)?,
        ViewWeights::Reuse(w) => check_len("view weights", w.len(), wlen)?,
    }
    check_len("cost", cost.len(), vol)?;
    let mut s = arena.scope();
    let sims = s.alloc::<f32>(vol.checked_mul(sources.len()).ok_or(ShapeError::Overflow)?)?;
    let scratch = s.alloc::<f32>(dims.channels)?;
    for (src, out) in sources.iter().zip(sims.chunks_exact_mut(vol)) {
        warp_similarity(
            Isa::best(),
            reference,
            dims,
            src,
            candidates,
            depth,
            scratch,
            out,
        )?;
    }
    let weights: &[f32] = match weights {
        ViewWeights::Compute(w) => {
            for (sim, out) in sims.chunks_exact(vol).zip(w.chunks_exact_mut(n)) {
                view_weight(view_net, sim, depth, n, &mut s, out)?;
            }
            w
        }
        ViewWeights::Reuse(w) => w,
    };
    fuse_cost(sims, weights, sources.len(), depth, n, cost)
}
