//! The whole network on one small image (train/adrmvs/network.py `ADRMVS.forward`): FPN of
//! every view, the mono prior, stages 1..3, NDR, into caller output slices, with every input
//! checked and the arena sized ([`forward_plan`]) before any work.

use super::cost::Source;
use super::drp::RangeScale;
use super::fpn::{fpn_features, fpn_plan, ImageStats};
use super::ndr::{ndr_plan, refine_depth};
use super::stages::{
    prior_depth, prior_normals, run_stages, stages_plan, MonoRange, StageInputs, StageOutputs,
};
use super::weights::{NetworkWeights, STAGES};
use crate::arena::{Arena, ArenaPlan};
use crate::blob::ModelConfig;
use crate::error::{Result, ShapeError};
use crate::geometry::{Camera, DepthRange, PairHomography};
use crate::ops::check_len;
use crate::ops::sample::MapDims;

/// Most views (reference plus sources) one job may have.
pub const MAX_VIEWS: usize = 8;
/// Image height and width must be multiples of this (half resolution, then three U-Net
/// halvings).
pub const SIZE_DIVISOR: usize = 16;

/// One inference job: a whole (small) image and its sources.
#[derive(Debug, Clone, Copy)]
pub struct ForwardJob<'a> {
    /// RGB images `(V, 3, H, W)`, the reference first, in the loader's scale ([0, 1]).
    pub images: &'a [f32],
    /// Number of views `V` (2..=[`MAX_VIEWS`]).
    pub views: usize,
    /// Image height `H` (a multiple of [`SIZE_DIVISOR`]).
    pub height: usize,
    /// Image width `W` (a multiple of [`SIZE_DIVISOR`]).
    pub width: usize,
    /// Full-resolution camera of every view.
    pub cameras: &'a [Camera],
    /// The scene's depth bounds.
    pub range: DepthRange,
    /// Depth interval (the DRP's range floor is `1e-3` of it).
    pub interval: f32,
    /// Relative mono depth of the reference `(H, W)`.
    pub mono_depth: &'a [f32],
    /// Its per-image range and kind.
    pub mono_range: MonoRange,
    /// Mono normals of the reference `(3, H, W)` (normalised here).
    pub mono_normal: &'a [f32],
    /// Normalisation statistics of every view (the whole image's for a tile).
    pub stats: &'a [ImageStats],
}

/// Where [`forward`] writes.
#[derive(Debug)]
pub struct ForwardOutputs<'o> {
    /// D_ref `(H, W)`.
    pub depth_ref: &'o mut [f32],
    /// Stage-3 max-probability confidence `(H / 2, W / 2)`.
    pub confidence: &'o mut [f32],
    /// D_pred of stage 1, 2, 3, each `(H / 2, W / 2)`.
    pub depth: [&'o mut [f32]; STAGES],
    /// R_k of stage 1, 2, 3, each `(H / 2, W / 2)`.
    pub range: [&'o mut [f32]; STAGES],
}

/// The exact arena bytes [`forward`] takes for `config`, `views` views of `height x width`:
/// the features of every view, D_m, N_m at both resolutions and two stage confidences, then
/// the deepest of the FPN, the stage loop and NDR.
pub const fn forward_plan(
    config: &ModelConfig,
    height: usize,
    width: usize,
    views: usize,
) -> ArenaPlan {
    let full = height.saturating_mul(width);
    let (h, w) = (height / 2, width / 2);
    let n = h.saturating_mul(w);
    let root = ArenaPlan::new();
    let mut child = root
        .child()
        .with::<f32>(
            views
                .saturating_mul(config.feature_channels)
                .saturating_mul(n),
        )
        .with::<f32>(n)
        .with::<f32>(full.saturating_mul(3))
        .with::<f32>(n.saturating_mul(3))
        .with::<f32>(n)
        .with::<f32>(n);
    child = fpn_plan(child, config.feature_channels / 2, height, width);
    child = stages_plan(child, config, views.saturating_sub(1), h, w);
    child = ndr_plan(child, config.ndr_channels, height, width);
    root.join(child)
}

/// Run the whole network on `job` into `out`, scratch from `arena` (exactly
/// [`forward_plan`]).
///
/// # Errors
/// `Unsupported` for `V` outside `2..=MAX_VIEWS` or `H`, `W` not positive multiples of
/// [`SIZE_DIVISOR`]; `LengthMismatch` for any input or output slice of the wrong length
/// (images, cameras, stats, mono maps, outputs); `InvalidParameter` for a bad interval;
/// `ArenaTooSmall` (before any work); camera errors from scaling the cameras or their
/// homographies; the layers' errors otherwise.
pub fn forward(
    weights: &NetworkWeights<'_>,
    job: &ForwardJob<'_>,
    arena: &mut Arena<'_>,
    out: &mut ForwardOutputs<'_>,
) -> Result<()> {
    let config = &weights.model.config;
    let v = job.views;
    if !(2..=MAX_VIEWS).contains(&v) {
        return Err(ShapeError::Unsupported {
            what: "views (2..=8)",
            got: v,
        }
        .into());
    }
    for (what, s) in [("image height", job.height), ("image width", job.width)] {
        if s == 0 || !s.is_multiple_of(SIZE_DIVISOR) {
            return Err(ShapeError::Unsupported {
                what: if what == "image height" {
                    "image height not a multiple of 16"
                } else {
                    "image width not a multiple of 16"
                },
                got: s,
            }
            .into());
        }
    }
    let (hh, ww) = (job.height, job.width);
    let full = hh.checked_mul(ww).ok_or(ShapeError::Overflow)?;
    let (h, w) = (hh / 2, ww / 2);
    let n = full / 4;
    let image_len = full.checked_mul(3).ok_or(ShapeError::Overflow)?;
    check_len(
        "images",
        job.images.len(),
        image_len.checked_mul(v).ok_or(ShapeError::Overflow)?,
    )?;
    check_len("cameras", job.cameras.len(), v)?;
    check_len("image stats", job.stats.len(), v)?;
    check_len("mono depth", job.mono_depth.len(), full)?;
    check_len("mono normals", job.mono_normal.len(), image_len)?;
    check_len("depth_ref", out.depth_ref.len(), full)?;
    check_len("confidence", out.confidence.len(), n)?;
    for k in 0..STAGES {
        check_len("stage depth", out.depth[k].len(), n)?;
        check_len("stage range", out.range[k].len(), n)?;
    }
    let (d_min, d_max) = (job.range.d_min(), job.range.d_max());
    let scale = RangeScale::new(d_min, d_max, job.interval)?;
    arena.check(&forward_plan(config, hh, ww, v))?;

    // Half-resolution cameras and the reference -> source homographies.
    let (reference, sources_cams) = job
        .cameras
        .split_first()
        .ok_or(ShapeError::ZeroDimension { what: "cameras" })?;
    let reference = reference.scaled(0.5)?;
    let identity = PairHomography::new(&reference, &reference)?;
    let mut homs = [identity; MAX_VIEWS];
    for (slot, cam) in homs.iter_mut().zip(sources_cams) {
        *slot = PairHomography::new(&reference, &cam.scaled(0.5)?)?;
    }

    let fc = config.feature_channels;
    if fc == 0 {
        return Err(ShapeError::ZeroDimension {
            what: "feature channels",
        }
        .into());
    }
    let fplane = fc.checked_mul(n).ok_or(ShapeError::Overflow)?;
    let mut s = arena.scope();
    let feats = s.alloc::<f32>(fplane.checked_mul(v).ok_or(ShapeError::Overflow)?)?;
    let d_m = s.alloc::<f32>(n)?;
    let n_full = s.alloc::<f32>(image_len)?;
    let n_half = s.alloc::<f32>(n.saturating_mul(3))?;
    let conf1 = s.alloc::<f32>(n)?;
    let conf2 = s.alloc::<f32>(n)?;
    for ((img, stats), f) in job
        .images
        .chunks_exact(image_len)
        .zip(job.stats)
        .zip(feats.chunks_exact_mut(fplane))
    {
        fpn_features(&weights.model.fpn, img, (hh, ww), stats, &mut s, f)?;
    }
    prior_depth(job.mono_depth, (hh, ww), &job.mono_range, d_min, d_max, d_m)?;
    prior_normals(job.mono_normal, (hh, ww), n_full, n_half)?;

    let (ref_feats, src_feats) = feats.split_at(fplane);
    let placeholder = Source {
        features: &[],
        homography: &identity,
    };
    let mut sources = [placeholder; MAX_VIEWS];
    for ((slot, hom), f) in sources
        .iter_mut()
        .zip(&homs)
        .zip(src_feats.chunks_exact(fplane))
    {
        *slot = Source {
            features: f,
            homography: hom,
        };
    }
    let sources = sources.get(..v - 1).ok_or(ShapeError::Overflow)?;
    let inputs = StageInputs {
        reference: ref_feats,
        sources,
        dims: MapDims::new(fc, h, w),
        k_half: reference.intrinsics(),
        scale: &scale,
        prior_normal: n_half,
    };
    let ForwardOutputs {
        depth_ref,
        confidence,
        depth,
        range,
    } = out;
    let [d1, d2, d3] = depth;
    let [r1, r2, r3] = range;
    let mut stage_out = StageOutputs {
        depth: [&mut **d1, &mut **d2, &mut **d3],
        range: [&mut **r1, &mut **r2, &mut **r3],
        confidence: [conf1, conf2, &mut **confidence],
    };
    run_stages(weights, &inputs, d_m, &mut s, &mut stage_out)?;
    refine_depth(
        &weights.ndr,
        stage_out.depth[2],
        (h, w),
        n_full,
        d_min,
        d_max,
        &mut s,
        depth_ref,
    )
}
