//! The whole network on one small image (train/adrmvs/network.py `ADRMVS.forward`): FPN of
//! every view, the mono prior, stages 1..3, NDR, into caller output slices, with every input
//! checked and the arena sized ([`forward_plan`]) before any work.

use super::cost::Source;
use super::drp::RangeScale;
use super::fpn::{fpn_features, fpn_plan, ImageStats};
use super::ndr::{ndr_plan, refine_depth};
use super::stages::{
    prior_depth_offset, prior_normals, run_stages, stages_plan, MonoRange, StageInputs,
    StageOutputs,
};
use super::weights::{NetworkWeights, STAGES};
use crate::arena::{Arena, ArenaPlan};
use crate::blob::ModelConfig;
use crate::error::{Error, Result, ShapeError};
use crate::geometry::{Camera, DepthRange, PairHomography};
use crate::ops::check_len;
use crate::ops::sample::{MapDims, MapLayout};
use crate::probe;
use crate::profile::{self, Block};

/// Most views (reference plus sources) one job may have.
pub const MAX_VIEWS: usize = 8;
/// Image height and width must be multiples of this (half resolution, then three U-Net
/// halvings).
pub const SIZE_DIVISOR: usize = 16;

/// One view's RGB image `(3, height, width)` in the loader's scale ([0, 1]).
#[derive(Debug, Clone, Copy)]
pub struct ViewImage<'a> {
    /// The pixels, channel-major.
    pub pixels: &'a [f32],
    /// Height in pixels (a multiple of [`SIZE_DIVISOR`]).
    pub height: usize,
    /// Width in pixels (a multiple of [`SIZE_DIVISOR`]).
    pub width: usize,
}

/// One inference job: a (small) reference image and its sources.
///
/// For a whole image every view has the same size. For a tile, the reference is the tile's
/// window and each source the window of its image the tile's candidates can reach, which is
/// usually larger; the cameras are cropped to match (see [`super::tiled`]).
#[derive(Debug, Clone, Copy)]
pub struct ForwardJob<'a> {
    /// Every view, the reference first (`V = images.len()`, 2..=[`MAX_VIEWS`]).
    pub images: &'a [ViewImage<'a>],
    /// Full-resolution camera of every view (of the pixels given, i.e. cropped for windows).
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

/// The exact arena bytes [`forward`] takes for `config`, `views` views, all of
/// `height x width`: [`forward_plan_windows`] with sources the reference's size.
pub const fn forward_plan(
    config: &ModelConfig,
    height: usize,
    width: usize,
    views: usize,
) -> ArenaPlan {
    forward_plan_windows(config, height, width, views, height, width)
}

/// The exact arena bytes [`forward`] takes for `config`, a `height x width` reference and
/// `views - 1` sources of at most `source_height x source_width` each: the features of every
/// view, then the deeper of the FPN (on the larger of the two sizes) and what follows it
/// (D_m, N_m at both resolutions and two stage confidences, then the stage loop or NDR).
pub const fn forward_plan_windows(
    config: &ModelConfig,
    height: usize,
    width: usize,
    views: usize,
    source_height: usize,
    source_width: usize,
) -> ArenaPlan {
    forward_plan_after(
        ArenaPlan::new(),
        config,
        height,
        width,
        views,
        (source_height, source_width),
    )
}

/// `parent` followed by [`forward`]'s scratch (see [`forward_plan_windows`]).
pub const fn forward_plan_after(
    parent: ArenaPlan,
    config: &ModelConfig,
    height: usize,
    width: usize,
    views: usize,
    (source_height, source_width): (usize, usize),
) -> ArenaPlan {
    let features = feature_buffers(
        parent.child(),
        config,
        (height, width),
        views,
        (source_height, source_width),
    );
    let child = fpn_plan(
        features,
        config.feature_channels / 2,
        max(height, source_height),
        max(width, source_width),
    );
    // After the FPN: one source map's room to turn each source pixel-major through.
    let turn = child.child().with::<f32>(
        config
            .feature_channels
            .saturating_mul(source_height / 2)
            .saturating_mul(source_width / 2),
    );
    let child = child.join(turn);
    parent.join(after_fpn_plan(child, config, height, width, views))
}

/// `plan` followed by the FPN features of a `height x width` reference and `views - 1`
/// sources of at most `source_height x source_width`.
pub(crate) const fn feature_buffers(
    plan: ArenaPlan,
    config: &ModelConfig,
    (height, width): (usize, usize),
    views: usize,
    (source_height, source_width): (usize, usize),
) -> ArenaPlan {
    let n = (height / 2).saturating_mul(width / 2);
    let source_n = (source_height / 2).saturating_mul(source_width / 2);
    let fc = config.feature_channels;
    plan.with::<f32>(fc.saturating_mul(n)).with::<f32>(
        views
            .saturating_sub(1)
            .saturating_mul(fc)
            .saturating_mul(source_n),
    )
}

/// `parent` followed by [`forward_from_features`]'s scratch: D_m, N_m at both resolutions and
/// two stage confidences, then the deeper of the stage loop and NDR.
pub(crate) const fn after_fpn_plan(
    parent: ArenaPlan,
    config: &ModelConfig,
    height: usize,
    width: usize,
    views: usize,
) -> ArenaPlan {
    let full = height.saturating_mul(width);
    let (h, w) = (height / 2, width / 2);
    let n = h.saturating_mul(w);
    let child = parent
        .child()
        .with::<f32>(n)
        .with::<f32>(full.saturating_mul(3))
        .with::<f32>(n.saturating_mul(3))
        .with::<f32>(n)
        .with::<f32>(n);
    let child = stages_plan(child, config, views.saturating_sub(1), h, w);
    parent.join(ndr_plan(child, config.ndr_channels, height, width))
}

/// The larger of two sizes (usable in `const fn`s).
pub(crate) const fn max(a: usize, b: usize) -> usize {
    if a > b {
        a
    } else {
        b
    }
}

/// Check a view's size: positive multiples of [`SIZE_DIVISOR`].
fn check_view_size(image: &ViewImage<'_>) -> Result<()> {
    if image.height == 0 || !image.height.is_multiple_of(SIZE_DIVISOR) {
        return Err(ShapeError::Unsupported {
            what: "image height not a multiple of 16",
            got: image.height,
        }
        .into());
    }
    if image.width == 0 || !image.width.is_multiple_of(SIZE_DIVISOR) {
        return Err(ShapeError::Unsupported {
            what: "image width not a multiple of 16",
            got: image.width,
        }
        .into());
    }
    let len = image
        .height
        .checked_mul(image.width)
        .and_then(|p| p.checked_mul(3))
        .ok_or(ShapeError::Overflow)?;
    check_len("image", image.pixels.len(), len).map_err(Error::from)
}

/// Check the output slices against a `hh x ww` reference.
fn check_outputs(out: &ForwardOutputs<'_>, full: usize, n: usize) -> Result<()> {
    check_len("depth_ref", out.depth_ref.len(), full)?;
    check_len("confidence", out.confidence.len(), n)?;
    for k in 0..STAGES {
        check_len("stage depth", out.depth[k].len(), n)?;
        check_len("stage range", out.range[k].len(), n)?;
    }
    Ok(())
}

/// Run the whole network on `job` into `out`, scratch from `arena` (exactly
/// [`forward_plan_windows`] for the job's sizes; [`forward_plan`] when all views match).
///
/// # Errors
/// `Unsupported` for `V` outside `2..=MAX_VIEWS` or sizes that are not positive multiples of
/// [`SIZE_DIVISOR`]; `LengthMismatch` for any input or output slice of the wrong length
/// (images, cameras, stats, mono maps, outputs); `InvalidParameter` for a bad interval,
/// mono range or image statistics;
/// `ArenaTooSmall` (before any work); camera errors from scaling the cameras or their
/// homographies; the layers' errors otherwise.
pub fn forward(
    weights: &NetworkWeights<'_>,
    job: &ForwardJob<'_>,
    arena: &mut Arena<'_>,
    out: &mut ForwardOutputs<'_>,
) -> Result<()> {
    let config = &weights.model.config;
    let v = job.images.len();
    if !(2..=MAX_VIEWS).contains(&v) {
        return Err(ShapeError::Unsupported {
            what: "views (2..=8)",
            got: v,
        }
        .into());
    }
    let (mut max_sh, mut max_sw) = (0, 0);
    for (i, image) in job.images.iter().enumerate() {
        check_view_size(image)?;
        if i > 0 {
            max_sh = max(max_sh, image.height);
            max_sw = max(max_sw, image.width);
        }
    }
    let (hh, ww) = (job.images[0].height, job.images[0].width);
    let full = hh.checked_mul(ww).ok_or(ShapeError::Overflow)?;
    let n = full / 4;
    check_len("image stats", job.stats.len(), v)?;
    for stats in job.stats {
        stats.validate()?;
    }
    let fc = config.feature_channels;
    if fc == 0 {
        return Err(ShapeError::ZeroDimension {
            what: "feature channels",
        }
        .into());
    }
    let mut sources = [SourceFeatures::EMPTY; MAX_VIEWS - 1];
    let mut source_lens = [0usize; MAX_VIEWS - 1];
    let mut source_total = 0usize;
    for ((slot, len), image) in sources
        .iter_mut()
        .zip(&mut source_lens)
        .zip(&job.images[1..])
    {
        *len = fc
            .checked_mul(image.height / 2)
            .and_then(|p| p.checked_mul(image.width / 2))
            .ok_or(ShapeError::Overflow)?;
        source_total = source_total.checked_add(*len).ok_or(ShapeError::Overflow)?;
        *slot = SourceFeatures {
            features: &[],
            layout: MapLayout::ChannelFirst,
            height: image.height,
            width: image.width,
        };
    }
    with_features(job, &[], &sources[..v - 1]).check_inputs()?;
    check_outputs(out, full, n)?;
    arena.check(&forward_plan_windows(config, hh, ww, v, max_sh, max_sw))?;

    let mut s = arena.scope();
    let ref_feats = s.alloc::<f32>(fc.checked_mul(n).ok_or(ShapeError::Overflow)?)?;
    let src_feats = s.alloc::<f32>(source_total)?;
    let (ref_image, src_images) = (&job.images[0], &job.images[1..]);
    let fpn_span = profile::span(Block::Fpn, None);
    fpn_features(
        &weights.model.fpn,
        ref_image.pixels,
        (hh, ww),
        &job.stats[0],
        &mut s,
        ref_feats,
    )?;
    let mut rest: &mut [f32] = src_feats;
    for ((image, stats), &len) in src_images.iter().zip(&job.stats[1..]).zip(&source_lens) {
        let (f, tail) = core::mem::take(&mut rest).split_at_mut(len);
        rest = tail;
        fpn_features(
            &weights.model.fpn,
            image.pixels,
            (image.height, image.width),
            stats,
            &mut s,
            f,
        )?;
    }
    drop(fpn_span);
    // Sources pixel-major, the layout the fast warp reads (as the feature store holds them).
    {
        let mut t = s.scope();
        let max_len = source_lens.iter().copied().max().unwrap_or(0);
        let turn = t.alloc::<f32>(max_len)?;
        let mut rest: &mut [f32] = src_feats;
        for &len in source_lens.iter().take(v - 1) {
            let (f, tail) = core::mem::take(&mut rest).split_at_mut(len);
            rest = tail;
            let tmp = turn.get_mut(..len).ok_or(ShapeError::Overflow)?;
            to_pixel_major(f, fc, tmp)?;
            f.copy_from_slice(tmp);
        }
    }
    let mut rest: &[f32] = src_feats;
    for (slot, &len) in sources.iter_mut().zip(&source_lens).take(v - 1) {
        let (f, tail) = rest.split_at(len);
        rest = tail;
        slot.features = f;
        slot.layout = MapLayout::PixelMajor;
    }
    let featured = with_features(job, ref_feats, &sources[..v - 1]);
    forward_from_features(weights, &featured, &mut s, out)
}

/// `src` `(channels, n)` as `dst` `(n, channels)` (both `channels n` long).
fn to_pixel_major(src: &[f32], channels: usize, dst: &mut [f32]) -> Result<()> {
    check_len("pixel-major map", dst.len(), src.len())?;
    if channels == 0 || !src.len().is_multiple_of(channels) {
        return Err(ShapeError::ZeroDimension {
            what: "feature channels",
        }
        .into());
    }
    let n = src.len() / channels;
    for (c, plane) in src.chunks_exact(n.max(1)).enumerate() {
        for (p, &v) in plane.iter().enumerate() {
            if let Some(slot) = dst.get_mut(p * channels + c) {
                *slot = v;
            }
        }
    }
    Ok(())
}

/// `job` with these features for its pixels.
fn with_features<'a>(
    job: &ForwardJob<'a>,
    reference: &'a [f32],
    sources: &'a [SourceFeatures<'a>],
) -> FeatureJob<'a> {
    let (height, width) = job.images.first().map_or((0, 0), |i| (i.height, i.width));
    FeatureJob {
        reference,
        height,
        width,
        sources,
        cameras: job.cameras,
        range: job.range,
        interval: job.interval,
        mono_depth: job.mono_depth,
        mono_range: job.mono_range,
        mono_normal: job.mono_normal,
    }
}

/// One source view's FPN features, `F x height / 2 x width / 2` in `layout`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SourceFeatures<'a> {
    /// The features.
    pub features: &'a [f32],
    /// How they lie (the fast warp reads pixel-major ones; the reference either).
    pub layout: MapLayout,
    /// Full-resolution height of the view (or window) they were computed on.
    pub height: usize,
    /// Full-resolution width.
    pub width: usize,
}

impl SourceFeatures<'_> {
    /// A placeholder for unused slots.
    pub const EMPTY: SourceFeatures<'static> = SourceFeatures {
        features: &[],
        layout: MapLayout::ChannelFirst,
        height: 0,
        width: 0,
    };
}

/// The network's inputs once the FPN has run: [`ForwardJob`] with features for pixels.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FeatureJob<'a> {
    /// Reference features `(F, height / 2, width / 2)`.
    pub reference: &'a [f32],
    /// Full-resolution reference height (a multiple of [`SIZE_DIVISOR`]).
    pub height: usize,
    /// Full-resolution reference width (a multiple of [`SIZE_DIVISOR`]).
    pub width: usize,
    /// Every source's features, `V - 1` of them.
    pub sources: &'a [SourceFeatures<'a>],
    /// Full-resolution camera of every view, the reference first.
    pub cameras: &'a [Camera],
    /// The scene's depth bounds.
    pub range: DepthRange,
    /// Depth interval.
    pub interval: f32,
    /// Relative mono depth of the reference `(H, W)`.
    pub mono_depth: &'a [f32],
    /// Its per-image range and kind.
    pub mono_range: MonoRange,
    /// Mono normals of the reference `(3, H, W)`.
    pub mono_normal: &'a [f32],
}

impl FeatureJob<'_> {
    /// Check everything but the feature slices: views, cameras, mono maps, range.
    fn check_inputs(&self) -> Result<()> {
        let v = self.sources.len().saturating_add(1);
        if !(2..=MAX_VIEWS).contains(&v) {
            return Err(ShapeError::Unsupported {
                what: "views (2..=8)",
                got: v,
            }
            .into());
        }
        let full = self
            .height
            .checked_mul(self.width)
            .ok_or(ShapeError::Overflow)?;
        check_len("cameras", self.cameras.len(), v)?;
        check_len("mono depth", self.mono_depth.len(), full)?;
        check_len(
            "mono normals",
            self.mono_normal.len(),
            full.checked_mul(3).ok_or(ShapeError::Overflow)?,
        )?;
        RangeScale::new(self.range.d_min(), self.range.d_max(), self.interval)?;
        self.mono_range.validate()
    }
}

/// The network after the FPN: the mono prior, stages 1..3 and NDR into `out`, scratch from
/// `arena` (exactly [`after_fpn_plan`]). [`forward`] runs this after the FPN of whole views;
/// [`super::tiled::run_tile`] after the FPN of a tile's windows, strip by strip.
///
/// # Errors
/// As [`forward`], for the feature slices too.
pub(crate) fn forward_from_features(
    weights: &NetworkWeights<'_>,
    job: &FeatureJob<'_>,
    arena: &mut Arena<'_>,
    out: &mut ForwardOutputs<'_>,
) -> Result<()> {
    let config = &weights.model.config;
    job.check_inputs()?;
    let v = job.sources.len() + 1;
    probe::emit(probe::FEATURE_NAMES[0], job.reference);
    for (src, name) in job.sources.iter().zip(&probe::FEATURE_NAMES[1..]) {
        probe::emit(name, src.features);
    }
    let (hh, ww) = (job.height, job.width);
    for what in [hh, ww] {
        if what == 0 || !what.is_multiple_of(SIZE_DIVISOR) {
            return Err(ShapeError::Unsupported {
                what: "image size not a multiple of 16",
                got: what,
            }
            .into());
        }
    }
    let full = hh.checked_mul(ww).ok_or(ShapeError::Overflow)?;
    let (h, w) = (hh / 2, ww / 2);
    let n = full / 4;
    let fc = config.feature_channels;
    check_len(
        "reference features",
        job.reference.len(),
        fc.checked_mul(n).ok_or(ShapeError::Overflow)?,
    )?;
    for src in job.sources {
        let len = fc
            .checked_mul(src.height / 2)
            .and_then(|p| p.checked_mul(src.width / 2))
            .ok_or(ShapeError::Overflow)?;
        check_len("source features", src.features.len(), len)?;
    }
    check_outputs(out, full, n)?;
    let (d_min, d_max) = (job.range.d_min(), job.range.d_max());
    let scale = RangeScale::new(d_min, d_max, job.interval)?;
    arena.check(&after_fpn_plan(ArenaPlan::new(), config, hh, ww, v))?;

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

    let mut s = arena.scope();
    let d_m = s.alloc::<f32>(n)?;
    let n_full = s.alloc::<f32>(full.saturating_mul(3))?;
    let n_half = s.alloc::<f32>(n.saturating_mul(3))?;
    let conf1 = s.alloc::<f32>(n)?;
    let conf2 = s.alloc::<f32>(n)?;
    prior_depth_offset(job.mono_depth, (hh, ww), &job.mono_range, d_min, d_max, d_m)?;
    prior_normals(job.mono_normal, (hh, ww), n_full, n_half)?;

    let placeholder = Source {
        features: &[],
        height: 0,
        width: 0,
        homography: &identity,
        layout: MapLayout::ChannelFirst,
    };
    let mut sources = [placeholder; MAX_VIEWS];
    for ((slot, hom), src) in sources.iter_mut().zip(&homs).zip(job.sources) {
        *slot = Source {
            features: src.features,
            height: src.height / 2,
            width: src.width / 2,
            homography: hom,
            layout: src.layout,
        };
    }
    let sources = sources.get(..v - 1).ok_or(ShapeError::Overflow)?;
    let inputs = StageInputs {
        reference: job.reference,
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
    let _p = profile::span(Block::Ndr, None);
    refine_depth(
        &weights.ndr,
        stage_out.depth[2],
        (h, w),
        n_full,
        d_min,
        d_max,
        &mut s,
        depth_ref,
    )?;
    probe::emit(probe::DEPTH_REF, depth_ref);
    super::stages::check_finite("refined depth", depth_ref)
}
