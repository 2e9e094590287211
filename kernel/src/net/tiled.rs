//! The network over a whole image, one tile at a time, in one fixed arena.
//!
//! The caller keeps the whole images (they may sit in flash or external RAM) as a [`Scene`].
//! For one [`TileSpec`], [`run_tile`] runs the FPN on the tile's reference window and, per
//! source view, on the window its candidates can reach ([`source_windows`]), reading the
//! pixels in place strip by strip ([`fpn_strip_rows`]); then the rest of the network on those
//! features with the cameras cropped to match, and writes the tile's output rectangle (its
//! core, or the core grown by the blend overlap: [`TileSpec::output`]) into caller outputs of
//! that size. The arena depends only on the [`TileLimits`] ([`tile_plan`]), never on the
//! image size, so one static buffer serves a 768x384 and a 3536x3888 image alike.
//!
//! Tiled output is not bit-identical to a whole-image run: the U-Net, the FPN and NDR see
//! zero padding at the reference window's edge where the whole image has pixels (the halo
//! keeps that away from the core), and candidates beyond the widened depth range
//! ([`TileLimits::depth_margin`]) read zeros where the whole image might have data. How much
//! this moves the depth is measured per tile configuration in docs/memory.md.

use super::drp::RangeScale;
use super::feature_store::{check_store, copy_rect, take_rect_channel_first, view_len};
use super::forward::{
    after_fpn_plan, feature_buffers, forward_from_features, max, FeatureJob, ForwardOutputs,
    SourceFeatures, MAX_VIEWS, SIZE_DIVISOR,
};
use super::fpn::{fpn_window_features, fpn_window_plan, ImageStats, ImageWindow, STRIP_ALIGN};
use super::stages::MonoRange;
use super::tile::{source_window, Rect, TileSpec, WindowBudget};
use super::weights::{NetworkWeights, STAGES};
use crate::arena::{Arena, ArenaPlan};
use crate::blob::ModelConfig;
use crate::error::{Error, Result, ShapeError, TileError};
use crate::geometry::{Camera, DepthRange};
use crate::ops::check_len;
use crate::ops::sample::MapLayout;
use crate::profile::{self, Block};

/// Full-resolution source pixels kept around a footprint so that the FPN features inside it
/// equal the whole image's (the FPN's receptive field, rounded up).
pub use super::fpn::FEATURE_MARGIN_PX;

/// Source windows start and end on multiples of this (full-resolution pixels): the network's
/// [`SIZE_DIVISOR`], which also keeps the FPN's stride-2 levels on the whole image's lattice.
pub const SOURCE_ALIGN: usize = SIZE_DIVISOR;

/// A whole multi-view image set, borrowed: what a tile is cut from.
#[derive(Debug, Clone, Copy)]
pub struct Scene<'a> {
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
    /// Depth interval.
    pub interval: f32,
    /// Relative mono depth of the reference `(H, W)`.
    pub mono_depth: &'a [f32],
    /// Its per-image range and kind (of the whole image, so every tile scales alike).
    pub mono_range: MonoRange,
    /// Mono normals of the reference `(3, H, W)`.
    pub mono_normal: &'a [f32],
    /// Normalisation statistics of every whole image ([`ImageStats::of`]).
    pub stats: &'a [ImageStats],
}

impl Scene<'_> {
    /// Check views, sizes and every slice length.
    ///
    /// # Errors
    /// `Shape(Unsupported)` for `V` outside `2..=MAX_VIEWS` or sizes that are not positive
    /// multiples of [`SIZE_DIVISOR`]; `Shape(LengthMismatch)` for a slice of the wrong length;
    /// `InvalidParameter` for a bad interval, mono range or image statistics.
    pub fn validate(&self) -> Result<()> {
        if !(2..=MAX_VIEWS).contains(&self.views) {
            return Err(ShapeError::Unsupported {
                what: "views (2..=8)",
                got: self.views,
            }
            .into());
        }
        check_multiple("image height not a multiple of 16", self.height)?;
        check_multiple("image width not a multiple of 16", self.width)?;
        let full = self
            .height
            .checked_mul(self.width)
            .ok_or(ShapeError::Overflow)?;
        let image = full.checked_mul(3).ok_or(ShapeError::Overflow)?;
        let all = image.checked_mul(self.views).ok_or(ShapeError::Overflow)?;
        check_len("scene images", self.images.len(), all)?;
        check_len("scene cameras", self.cameras.len(), self.views)?;
        check_len("scene image stats", self.stats.len(), self.views)?;
        check_len("scene mono depth", self.mono_depth.len(), full)?;
        RangeScale::new(self.range.d_min(), self.range.d_max(), self.interval)?;
        self.mono_range.validate()?;
        for stats in self.stats {
            stats.validate()?;
        }
        check_len("scene mono normals", self.mono_normal.len(), image).map_err(Error::from)
    }
}

fn check_multiple(what: &'static str, v: usize) -> Result<()> {
    if v == 0 || !v.is_multiple_of(SIZE_DIVISOR) {
        return Err(ShapeError::Unsupported { what, got: v }.into());
    }
    Ok(())
}

/// What an arena is planned for: the largest reference window and source window a tile may
/// use, and how far past the scene's depth range candidates are followed into the sources.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct TileLimits {
    /// Largest reference window width (full-resolution pixels, a multiple of 16).
    pub window_w: usize,
    /// Largest reference window height (full-resolution pixels, a multiple of 16).
    pub window_h: usize,
    /// Largest source window (full-resolution pixels, multiples of 16).
    pub source: WindowBudget,
    /// The footprint covers depths `[d_min - m s, d_max + m s]` with `s = d_max - d_min`
    /// (the lower end kept at or above `d_min / 2`): the DRP's candidates are not clamped to
    /// the range (A11), so they can reach past it.
    pub depth_margin: f32,
}

impl TileLimits {
    /// Limits for tiles of `core` half-resolution pixels square with `halo` on each side
    /// (window `2 (core + 2 halo)` rounded up to 16) and sources `extra` full-resolution
    /// pixels larger than the window on each axis (rounded up to 16).
    pub const fn square(core: usize, halo: usize, extra: usize, depth_margin: f32) -> Self {
        let window = round_up(
            core.saturating_add(halo.saturating_mul(2))
                .saturating_mul(2),
            SIZE_DIVISOR,
        );
        let source = round_up(window.saturating_add(extra), SOURCE_ALIGN);
        TileLimits {
            window_w: window,
            window_h: window,
            source: WindowBudget {
                max_w: source,
                max_h: source,
            },
            depth_margin,
        }
    }

    /// Check the limits themselves.
    ///
    /// # Errors
    /// `Shape(Unsupported)` for sizes that are not positive multiples of 16;
    /// `InvalidParameter` for a negative or non-finite depth margin.
    pub fn validate(&self) -> Result<()> {
        check_multiple("tile window width not a multiple of 16", self.window_w)?;
        check_multiple("tile window height not a multiple of 16", self.window_h)?;
        check_multiple(
            "source window width not a multiple of 16",
            self.source.max_w,
        )?;
        check_multiple(
            "source window height not a multiple of 16",
            self.source.max_h,
        )?;
        if !(self.depth_margin.is_finite() && self.depth_margin >= 0.0) {
            return Err(Error::InvalidParameter {
                what: "tile depth margin (finite, >= 0)",
            });
        }
        Ok(())
    }
}

const fn round_up(v: usize, m: usize) -> usize {
    match v.checked_add(m - 1) {
        Some(s) => s / m * m,
        None => usize::MAX / m * m,
    }
}

/// The exact arena bytes [`run_tile`] takes for `config`, `views` views and tiles within
/// `limits`: the window's outputs, the copied mono windows and every view's features, then
/// the deeper of the FPN (in strips of [`fpn_strip_rows`]) and the rest of the network on the
/// largest windows. Independent of the image size.
pub const fn tile_plan(config: &ModelConfig, limits: &TileLimits, views: usize) -> ArenaPlan {
    window_plan(
        config,
        (limits.window_h, limits.window_w),
        views,
        (limits.source.max_h, limits.source.max_w),
        fpn_strip_rows(config, limits, views),
    )
}

/// Output rows per FPN strip for tiles within `limits`: the most (a multiple of
/// [`STRIP_ALIGN`], at least one) for which a strip's scratch stays within the peak of the
/// network after the FPN, so streaming the FPN in strips costs no arena bytes; the whole
/// window when that fits.
pub const fn fpn_strip_rows(config: &ModelConfig, limits: &TileLimits, views: usize) -> usize {
    let (wh, ww) = (limits.window_h, limits.window_w);
    let (sh, sw) = (limits.source.max_h, limits.source.max_w);
    let buffers = window_buffers(config, (wh, ww), views, (sh, sw));
    let rest = after_fpn_plan(buffers, config, wh, ww, views).bytes();
    let (tallest, widest) = (max(wh, sh), max(ww, sw));
    let base = config.feature_channels / 2;
    let mut rows = round_up(tallest, STRIP_ALIGN);
    while rows > STRIP_ALIGN {
        if fpn_window_plan(buffers, base, rows, tallest, widest).bytes() <= rest {
            break;
        }
        rows -= STRIP_ALIGN;
    }
    rows
}

/// The window's outputs and the copied mono windows, which both tile paths keep for the
/// whole tile.
const fn output_buffers((wh, ww): (usize, usize)) -> ArenaPlan {
    let full = wh.saturating_mul(ww);
    let n = (wh / 2).saturating_mul(ww / 2);
    ArenaPlan::new()
        .child()
        .with::<f32>(full)
        .with::<f32>(full.saturating_mul(3))
        .with::<f32>(full)
        .with::<f32>(n)
        .with::<f32>(n.saturating_mul(STAGES))
        .with::<f32>(n.saturating_mul(STAGES))
}

/// The buffers [`run_tile`] keeps for the whole tile: the copied mono windows, the window's
/// outputs and every view's features.
const fn window_buffers(
    config: &ModelConfig,
    (wh, ww): (usize, usize),
    views: usize,
    (sh, sw): (usize, usize),
) -> ArenaPlan {
    feature_buffers(output_buffers((wh, ww)), config, (wh, ww), views, (sh, sw))
}

/// The exact arena bytes [`run_tile_on_features`] takes for `config`, `views` views and tiles
/// within `limits`: the window's outputs, the copied mono windows and the reference window's
/// features (copied from the store), then the network after the FPN. No source features and
/// no FPN scratch: the store holds them. Independent of the image size; `limits.source` does
/// not enter (sources are read from the store wherever the candidates land).
pub const fn tile_plan_on_features(
    config: &ModelConfig,
    limits: &TileLimits,
    views: usize,
) -> ArenaPlan {
    on_features_plan(config, (limits.window_h, limits.window_w), views)
}

/// [`tile_plan_on_features`] for one window size.
const fn on_features_plan(
    config: &ModelConfig,
    (wh, ww): (usize, usize),
    views: usize,
) -> ArenaPlan {
    let n = (wh / 2).saturating_mul(ww / 2);
    let buffers = output_buffers((wh, ww)).with::<f32>(config.feature_channels.saturating_mul(n));
    ArenaPlan::new().join(after_fpn_plan(buffers, config, wh, ww, views))
}

/// [`tile_plan`] for one tile's actual window sizes and strip rows.
const fn window_plan(
    config: &ModelConfig,
    (wh, ww): (usize, usize),
    views: usize,
    (sh, sw): (usize, usize),
    strip_rows: usize,
) -> ArenaPlan {
    let buffers = window_buffers(config, (wh, ww), views, (sh, sw));
    let fpn = fpn_window_plan(
        buffers,
        config.feature_channels / 2,
        strip_rows,
        max(wh, sh),
        max(ww, sw),
    );
    ArenaPlan::new().join(after_fpn_plan(fpn, config, wh, ww, views))
}

/// Where one tile reads: its reference window and each source's window (full-resolution
/// pixels of the respective image).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct TileWindows {
    /// The reference window ([`TileSpec::full_res_window`]).
    pub reference: Rect,
    /// Source `i` (view `i + 1`): the aligned window of its image, or `None` when the tile's
    /// footprint misses that image (the source then contributes zeros, as it would for the
    /// whole image).
    pub sources: [Option<Rect>; MAX_VIEWS - 1],
    /// Number of sources, `V - 1`.
    pub count: usize,
    /// Sources left out of this tile (`None` in [`TileWindows::sources`]) because some of its
    /// candidates lie behind that source's camera, where the footprint is unbounded. They
    /// contribute zeros to this tile, as a source the footprint misses does; a whole-image
    /// run zeros only the candidates behind the camera, so such tiles can differ from it.
    pub dropped_behind: usize,
}

impl TileWindows {
    /// The largest source window height and width (0 if none).
    pub fn largest_source(&self) -> (usize, usize) {
        let mut hw = (0, 0);
        for r in self.sources.iter().take(self.count).flatten() {
            hw = (hw.0.max(r.h), hw.1.max(r.w));
        }
        hw
    }
}

/// The window a source without any footprint gets: a small corner that no candidate reaches
/// (`run_tile` runs the network with it, so the source contributes nothing but exists).
pub const EMPTY_SOURCE: Rect = Rect {
    x0: 0,
    y0: 0,
    w: SOURCE_ALIGN,
    h: SOURCE_ALIGN,
};

/// Depths the source footprints cover: the scene's range widened by `margin` spans.
fn footprint_depths(range: &DepthRange, margin: f32) -> Result<DepthRange> {
    let (lo, hi) = (range.d_min(), range.d_max());
    let span = hi - lo;
    let wide_lo = (lo - margin * span).max(0.5 * lo);
    DepthRange::new(wide_lo, hi + margin * span)
}

/// Grow `raw` by [`FEATURE_MARGIN_PX`] and snap it outwards to [`SOURCE_ALIGN`] within a
/// `w x h` image (both multiples of the alignment).
fn aligned_source_window(raw: &Rect, w: usize, h: usize) -> Rect {
    let snap = |start: usize, len: usize, n: usize| {
        let lo = start.saturating_sub(FEATURE_MARGIN_PX) / SOURCE_ALIGN * SOURCE_ALIGN;
        let end = start
            .saturating_add(len)
            .saturating_add(FEATURE_MARGIN_PX)
            .min(n);
        let hi = round_up(end, SOURCE_ALIGN).min(n);
        (lo, hi - lo)
    };
    let (x0, ww) = snap(raw.x0, raw.w, w);
    let (y0, hh) = snap(raw.y0, raw.h, h);
    Rect {
        x0,
        y0,
        w: ww,
        h: hh,
    }
}

/// A [`TileSpec`]'s fields are public, so one built by hand may disagree with itself: the
/// output must hold the core, and the crop must be the output's size, lie inside the window
/// and sit where the output is.
fn check_spec(tile: &TileSpec) -> Result<()> {
    let (c, o, w, k) = (&tile.core, &tile.output, &tile.window, &tile.crop);
    let end = |start: usize, len: usize| start.checked_add(len);
    let holds_core = o.x0 <= c.x0
        && o.y0 <= c.y0
        && end(c.x0, c.w).is_some_and(|e| end(o.x0, o.w).is_some_and(|oe| e <= oe))
        && end(c.y0, c.h).is_some_and(|e| end(o.y0, o.h).is_some_and(|oe| e <= oe));
    let consistent = holds_core
        && k.w == o.w
        && k.h == o.h
        && k.x0.checked_add(k.w).is_some_and(|e| e <= w.w)
        && k.y0.checked_add(k.h).is_some_and(|e| e <= w.h)
        && w.x0.checked_add(k.x0) == Some(o.x0)
        && w.y0.checked_add(k.y0) == Some(o.y0)
        && w.w.is_multiple_of(super::tile::WINDOW_ALIGN)
        && w.h.is_multiple_of(super::tile::WINDOW_ALIGN);
    if !consistent {
        return Err(TileError::InconsistentSpec.into());
    }
    Ok(())
}

/// The full-resolution reference window of `tile`, after checking the scene, the limits, the
/// spec and that the window lies in the image and within the planned size.
fn reference_window(scene: &Scene<'_>, tile: &TileSpec, limits: &TileLimits) -> Result<Rect> {
    scene.validate()?;
    limits.validate()?;
    check_spec(tile)?;
    let (gw, gh) = (scene.width / 2, scene.height / 2);
    let x1 = tile.window.x0.saturating_add(tile.window.w);
    let y1 = tile.window.y0.saturating_add(tile.window.h);
    if x1 > gw || y1 > gh || tile.window.w == 0 || tile.window.h == 0 {
        return Err(TileError::CoreExceedsImage {
            need_w: x1,
            need_h: y1,
            have_w: gw,
            have_h: gh,
        }
        .into());
    }
    let reference = tile.full_res_window();
    if reference.w > limits.window_w || reference.h > limits.window_h {
        return Err(TileError::WindowTooLarge {
            need_w: reference.w,
            need_h: reference.h,
            max_w: limits.window_w,
            max_h: limits.window_h,
        }
        .into());
    }
    Ok(reference)
}

/// The windows `tile` reads in `scene` under `limits`, without running anything (a driver
/// uses this to split tiles whose footprint is too large before it runs them). A source some
/// of whose candidates lie behind its camera is left out of the tile and counted
/// ([`TileWindows::dropped_behind`]) rather than failing it.
///
/// # Errors
/// The [`Scene::validate`] and [`TileLimits::validate`] errors; `Tile(InconsistentSpec)` for
/// a hand-built spec whose output or crop disagrees with its core and window; `Tile(CoreExceedsImage)` if
/// the tile's window leaves the image's half-resolution grid; `Tile(WindowTooLarge)` if it
/// exceeds the planned window; `Tile(FootprintTooLarge)` if a source
/// window (after the feature margin and alignment) exceeds `limits.source`; camera and range
/// errors from widening the depth range.
pub fn source_windows(
    scene: &Scene<'_>,
    tile: &TileSpec,
    limits: &TileLimits,
) -> Result<TileWindows> {
    let reference = reference_window(scene, tile, limits)?;
    let depths = footprint_depths(&scene.range, limits.depth_margin)?;
    let unlimited = WindowBudget {
        max_w: usize::MAX,
        max_h: usize::MAX,
    };
    let mut windows = TileWindows {
        reference,
        sources: [None; MAX_VIEWS - 1],
        count: scene.views - 1,
        dropped_behind: 0,
    };
    let (ref_cam, src_cams) = scene
        .cameras
        .split_first()
        .ok_or(ShapeError::ZeroDimension { what: "cameras" })?;
    for (slot, cam) in windows.sources.iter_mut().zip(src_cams) {
        let raw = match source_window(
            tile,
            ref_cam,
            cam,
            scene.width,
            scene.height,
            depths,
            unlimited,
        ) {
            // An unbounded footprint: the tile goes on without this source.
            Err(Error::Tile(TileError::BehindSource)) => {
                windows.dropped_behind += 1;
                None
            }
            other => other?,
        };
        *slot = match raw {
            None => None,
            Some(r) => {
                let a = aligned_source_window(&r, scene.width, scene.height);
                if a.w > limits.source.max_w || a.h > limits.source.max_h {
                    return Err(TileError::FootprintTooLarge {
                        need_w: a.w,
                        need_h: a.h,
                        max_w: limits.source.max_w,
                        max_h: limits.source.max_h,
                    }
                    .into());
                }
                Some(a)
            }
        };
    }
    Ok(windows)
}

/// Where [`run_tile`] writes: the tile's output rectangle ([`TileSpec::output`]: the core,
/// grown by the blend overlap when there is one).
#[derive(Debug)]
pub struct TileOutputs<'o> {
    /// D_ref of the output, full resolution `(2 output.h, 2 output.w)`.
    pub depth_ref: &'o mut [f32],
    /// Stage-3 confidence of the output `(output.h, output.w)`.
    pub confidence: &'o mut [f32],
    /// D_pred of stage 1, 2, 3 on the output, each `(output.h, output.w)`.
    pub depth: [&'o mut [f32]; STAGES],
    /// R_k of stage 1, 2, 3 on the output, each `(output.h, output.w)`.
    pub range: [&'o mut [f32]; STAGES],
}

/// Copy the `rect` window of every channel of a `(c, h, w)` image into `out`
/// `(c, rect.h, rect.w)`. All bounds were checked by the caller; `get` keeps it panic-free.
fn copy_window(
    image: &[f32],
    (c, w): (usize, usize),
    h: usize,
    rect: &Rect,
    out: &mut [f32],
) -> Result<()> {
    copy_rect(image, (w, h), rect, out, (rect.w, rect.h), (0, 0), c)
}

/// Run one tile of `scene` into `out` with scratch from `arena` (at least [`tile_plan`] for
/// `limits`; exactly what this tile's windows need is checked before any work).
///
/// Returns the windows it read.
///
/// # Errors
/// The [`source_windows`] errors; `LengthMismatch` for outputs that are not the output
/// rectangle's size;
/// `ArenaTooSmall` before any work; the network's errors otherwise.
pub fn run_tile(
    weights: &NetworkWeights<'_>,
    scene: &Scene<'_>,
    tile: &TileSpec,
    limits: &TileLimits,
    arena: &mut Arena<'_>,
    out: &mut TileOutputs<'_>,
) -> Result<TileWindows> {
    let windows = source_windows(scene, tile, limits)?;
    check_tile_outputs(tile, out)?;
    let count = windows.count;
    let mut src_rects = [EMPTY_SOURCE; MAX_VIEWS - 1];
    for (slot, r) in src_rects.iter_mut().zip(&windows.sources).take(count) {
        *slot = r.unwrap_or(EMPTY_SOURCE);
    }
    let (mut sh, mut sw) = (0, 0);
    for r in src_rects.iter().take(count) {
        sh = sh.max(r.h);
        sw = sw.max(r.w);
    }
    let win = windows.reference;
    let config = &weights.model.config;
    let strip_rows = fpn_strip_rows(config, limits, scene.views);
    arena.check(&window_plan(
        config,
        (win.h, win.w),
        scene.views,
        (sh, sw),
        strip_rows,
    ))?;

    let (hh, ww) = (scene.height, scene.width);
    let image_len = hh.saturating_mul(ww).saturating_mul(3);
    let full = win.h.saturating_mul(win.w);
    let n = full / 4;
    let fc = config.feature_channels;
    let mut s = arena.scope();
    let mut maps = window_maps(scene, &win, &mut s)?;

    // Features of every view's window, the FPN streamed in strips straight from the images.
    let fpn = &weights.model.fpn;
    let view_image = |i: usize, rect: Rect| -> Result<ImageWindow<'_>> {
        Ok(ImageWindow {
            image: scene
                .images
                .get(i * image_len..(i + 1) * image_len)
                .ok_or(ShapeError::Overflow)?,
            height: hh,
            width: ww,
            rect,
        })
    };
    let stats = |i: usize| scene.stats.get(i).ok_or(ShapeError::Overflow);
    let ref_feats = s.alloc::<f32>(fc.saturating_mul(n))?;
    let fpn_span = profile::span(Block::Fpn, None);
    fpn_window_features(
        fpn,
        &view_image(0, win)?,
        stats(0)?,
        strip_rows,
        &mut s,
        ref_feats,
    )?;
    let mut src_lens = [0usize; MAX_VIEWS - 1];
    let mut src_total = 0usize;
    for (len, r) in src_lens.iter_mut().zip(&src_rects).take(count) {
        *len = fc.saturating_mul(r.w / 2).saturating_mul(r.h / 2);
        src_total = src_total.saturating_add(*len);
    }
    let src_feats = s.alloc::<f32>(src_total)?;
    {
        let mut rest: &mut [f32] = src_feats;
        for (i, (r, &len)) in src_rects.iter().zip(&src_lens).take(count).enumerate() {
            let (dst, tail) = core::mem::take(&mut rest).split_at_mut(len);
            rest = tail;
            fpn_window_features(
                fpn,
                &view_image(i + 1, *r)?,
                stats(i + 1)?,
                strip_rows,
                &mut s,
                dst,
            )?;
        }
    }

    drop(fpn_span);
    let mut cameras = [scene.cameras[0]; MAX_VIEWS];
    cameras[0] = scene.cameras[0].cropped(win.x0 as f32, win.y0 as f32)?;
    for ((slot, cam), r) in cameras[1..]
        .iter_mut()
        .zip(&scene.cameras[1..])
        .zip(&src_rects)
    {
        *slot = cam.cropped(r.x0 as f32, r.y0 as f32)?;
    }
    let mut sources = [SourceFeatures::EMPTY; MAX_VIEWS - 1];
    {
        let mut rest: &[f32] = src_feats;
        for ((slot, r), &len) in sources
            .iter_mut()
            .zip(&src_rects)
            .zip(&src_lens)
            .take(count)
        {
            let (f, tail) = rest.split_at(len);
            rest = tail;
            *slot = SourceFeatures {
                features: f,
                layout: MapLayout::ChannelFirst,
                height: r.h,
                width: r.w,
            };
        }
    }
    run_window(
        weights,
        scene,
        &win,
        (ref_feats, &sources[..count]),
        &cameras[..scene.views],
        &mut maps,
        &mut s,
    )?;
    write_tile_outputs(tile, &win, &maps, out)?;
    Ok(windows)
}

/// Run one tile of `scene` on FPN features computed once per view (`store`:
/// [`super::feature_store::store_len`] floats, every view's pixel-major `(H / 2, W / 2, F)` map, the
/// reference first) into `out`, with scratch from `arena` (at least
/// [`tile_plan_on_features`] for `limits`; exactly what this tile's window needs is checked
/// before any work).
///
/// The reference window's features are copied out of the store; sources are read in place,
/// whole, so no footprint limits a tile (`limits.source` is not used and
/// `FootprintTooLarge` cannot happen) and a candidate behind a source camera is zeroed
/// alone, as in a whole-image run, rather than dropping the source from the tile. The
/// features are the whole image's, so the tile differs from a whole-image run only through
/// the U-Net's and NDR's view of the window (zero padding at its edge).
///
/// # Errors
/// `Tile(InconsistentSpec)`, `Tile(CoreExceedsImage)`, `Tile(WindowTooLarge)` and the
/// [`Scene::validate`] errors as [`source_windows`]; `LengthMismatch` for a store that is not
/// the scene's size or outputs that are not the output rectangle's size; `ArenaTooSmall`
/// before any work; the network's errors otherwise.
pub fn run_tile_on_features(
    weights: &NetworkWeights<'_>,
    scene: &Scene<'_>,
    store: &[f32],
    tile: &TileSpec,
    limits: &TileLimits,
    arena: &mut Arena<'_>,
    out: &mut TileOutputs<'_>,
) -> Result<()> {
    let win = reference_window(scene, tile, limits)?;
    check_tile_outputs(tile, out)?;
    let config = &weights.model.config;
    let (hh, ww, views) = (scene.height, scene.width, scene.views);
    check_store(config, store, (views, hh, ww))?;
    arena.check(&on_features_plan(config, (win.h, win.w), views))?;

    let one = view_len(config, hh, ww);
    let fc = config.feature_channels;
    let mut s = arena.scope();
    let mut maps = window_maps(scene, &win, &mut s)?;
    let ref_feats = s.alloc::<f32>(fc.saturating_mul(win.h / 2).saturating_mul(win.w / 2))?;
    let half_win = Rect {
        x0: win.x0 / 2,
        y0: win.y0 / 2,
        w: win.w / 2,
        h: win.h / 2,
    };
    let reference = store.get(..one).ok_or(ShapeError::Overflow)?;
    take_rect_channel_first(reference, (ww / 2, hh / 2), &half_win, ref_feats, fc)?;
    let mut sources = [SourceFeatures::EMPTY; MAX_VIEWS - 1];
    for (i, slot) in sources.iter_mut().enumerate().take(views - 1) {
        let start = (i + 1) * one;
        *slot = SourceFeatures {
            features: store.get(start..start + one).ok_or(ShapeError::Overflow)?,
            layout: MapLayout::PixelMajor,
            height: hh,
            width: ww,
        };
    }
    // Sources keep their whole-image cameras (the store is whole views); the reference is
    // cropped to the window.
    let mut cameras = [scene.cameras[0]; MAX_VIEWS];
    for (slot, cam) in cameras.iter_mut().zip(scene.cameras) {
        *slot = *cam;
    }
    cameras[0] = scene.cameras[0].cropped(win.x0 as f32, win.y0 as f32)?;
    run_window(
        weights,
        scene,
        &win,
        (ref_feats, &sources[..views - 1]),
        &cameras[..views],
        &mut maps,
        &mut s,
    )?;
    write_tile_outputs(tile, &win, &maps, out)
}

/// Check `out` against the tile's output rectangle.
fn check_tile_outputs(tile: &TileSpec, out: &TileOutputs<'_>) -> Result<()> {
    let core_n = tile
        .output
        .w
        .checked_mul(tile.output.h)
        .ok_or(ShapeError::Overflow)?;
    check_len(
        "tile depth_ref",
        out.depth_ref.len(),
        core_n.checked_mul(4).ok_or(ShapeError::Overflow)?,
    )?;
    check_len("tile confidence", out.confidence.len(), core_n)?;
    for k in 0..STAGES {
        check_len("tile stage depth", out.depth[k].len(), core_n)?;
        check_len("tile stage range", out.range[k].len(), core_n)?;
    }
    Ok(())
}

/// A tile window's maps in the arena: the mono windows (copied in) and the outputs.
struct WindowMaps<'a> {
    mono: &'a mut [f32],
    normal: &'a mut [f32],
    d_ref: &'a mut [f32],
    conf: &'a mut [f32],
    depth: &'a mut [f32],
    range: &'a mut [f32],
}

/// Allocate the window's maps from `s` (in [`output_buffers`]' order) and copy the mono
/// windows in.
fn window_maps<'a>(scene: &Scene<'_>, win: &Rect, s: &mut Arena<'a>) -> Result<WindowMaps<'a>> {
    let (hh, ww) = (scene.height, scene.width);
    let full = win.h.saturating_mul(win.w);
    let n = full / 4;
    let mono = s.alloc::<f32>(full)?;
    copy_window(scene.mono_depth, (1, ww), hh, win, mono)?;
    let normal = s.alloc::<f32>(full.saturating_mul(3))?;
    copy_window(scene.mono_normal, (3, ww), hh, win, normal)?;
    Ok(WindowMaps {
        mono,
        normal,
        d_ref: s.alloc::<f32>(full)?,
        conf: s.alloc::<f32>(n)?,
        depth: s.alloc::<f32>(n.saturating_mul(STAGES))?,
        range: s.alloc::<f32>(n.saturating_mul(STAGES))?,
    })
}

/// The network after the FPN on the `win` window: `reference` (its features) and every
/// source's, `cameras` matching them, outputs into `maps`.
fn run_window(
    weights: &NetworkWeights<'_>,
    scene: &Scene<'_>,
    win: &Rect,
    (reference, sources): (&[f32], &[SourceFeatures<'_>]),
    cameras: &[Camera],
    maps: &mut WindowMaps<'_>,
    s: &mut Arena<'_>,
) -> Result<()> {
    let n = maps.conf.len();
    let job = FeatureJob {
        reference,
        height: win.h,
        width: win.w,
        sources,
        cameras,
        range: scene.range,
        interval: scene.interval,
        mono_depth: maps.mono,
        mono_range: scene.mono_range,
        mono_normal: maps.normal,
    };
    let mut fo = ForwardOutputs {
        depth_ref: &mut *maps.d_ref,
        confidence: &mut *maps.conf,
        depth: split_stages(maps.depth, n)?,
        range: split_stages(maps.range, n)?,
    };
    forward_from_features(weights, &job, s, &mut fo)
}

/// `m` (`STAGES` maps of `n` one after the other) as one slice per stage.
fn split_stages(m: &mut [f32], n: usize) -> Result<[&mut [f32]; STAGES]> {
    let (a, rest) = m.split_at_mut_checked(n).ok_or(ShapeError::Overflow)?;
    let (b, c) = rest.split_at_mut_checked(n).ok_or(ShapeError::Overflow)?;
    Ok([a, b, c])
}

/// Copy the output rectangle's crop of the window's maps into `out`.
fn write_tile_outputs(
    tile: &TileSpec,
    win: &Rect,
    maps: &WindowMaps<'_>,
    out: &mut TileOutputs<'_>,
) -> Result<()> {
    let crop = tile.crop;
    let full_crop = Rect {
        x0: crop.x0 * 2,
        y0: crop.y0 * 2,
        w: crop.w * 2,
        h: crop.h * 2,
    };
    copy_window(maps.d_ref, (1, win.w), win.h, &full_crop, out.depth_ref)?;
    let half = (win.w / 2, win.h / 2);
    let n = half.0.saturating_mul(half.1);
    copy_window(maps.conf, (1, half.0), half.1, &crop, out.confidence)?;
    for k in 0..STAGES {
        let (a, b) = (k * n, (k + 1) * n);
        let d = maps.depth.get(a..b).ok_or(ShapeError::Overflow)?;
        copy_window(d, (1, half.0), half.1, &crop, out.depth[k])?;
        let r = maps.range.get(a..b).ok_or(ShapeError::Overflow)?;
        copy_window(r, (1, half.0), half.1, &crop, out.range[k])?;
    }
    Ok(())
}
