//! FPN features of whole views, computed once per image, so tiles need not recompute them.
//!
//! [`super::tiled::run_tile`] runs the FPN on each tile's reference window and on every source
//! window the tile's candidates reach, so neighbouring tiles recompute the same source features
//! over and over (about 4x a whole-image FPN with the default tiles). With a store, the caller
//! keeps one pixel-major `(H / 2, W / 2, F)` map per view (`F` feature channels, `H x W` the
//! image: [`store_len`] floats in all, two thirds of the f32 RGB images themselves; pixel-major
//! so the warp reads a bilinear tap's channels as one run), fills it once
//! block by block ([`feature_blocks`], [`compute_block`], [`place_block`]) and then runs every
//! tile on it with [`super::tiled::run_tile_on_features`], whose arena holds no source features
//! and no FPN scratch ([`super::tiled::tile_plan_on_features`]). [`fill_store`] is that loop in
//! one arena (a firmware's, before its tiles); a host with several workers runs the blocks in
//! parallel.
//!
//! A block's features are those of the whole image exactly: the FPN runs on the block grown by
//! [`FEATURE_MARGIN_PX`] on every side (clamped to the image), which covers its receptive
//! field, and only the block's own features are kept. Blocks are independent (any order, any
//! worker) and their scratch is fixed by the block side ([`block_plan`]), which
//! [`block_side_for`] picks to fit an arena the caller already has (the tile arena, say).

use super::forward::SIZE_DIVISOR;
use super::fpn::{fpn_window_features, fpn_window_plan, ImageWindow, FEATURE_MARGIN_PX};
use super::tile::Rect;
use super::tiled::Scene;
use super::weights::NetworkWeights;
use crate::arena::{Arena, ArenaPlan};
use crate::blob::ModelConfig;
use crate::error::{Result, ShapeError};
use crate::ops::check_len;
use crate::profile::{self, Block};

/// Block sides are multiples of this (full-resolution pixels): the network's size divisor,
/// which keeps every block on the whole image's half-resolution lattice.
pub const BLOCK_ALIGN: usize = SIZE_DIVISOR;

/// Floats of one view's map `(height / 2, width / 2, F)`.
pub const fn view_len(config: &ModelConfig, height: usize, width: usize) -> usize {
    config
        .feature_channels
        .saturating_mul(height / 2)
        .saturating_mul(width / 2)
}

/// Floats of a store for `views` views of `height x width`: the views' maps one after the
/// other, the reference first.
pub const fn store_len(config: &ModelConfig, views: usize, height: usize, width: usize) -> usize {
    view_len(config, height, width).saturating_mul(views)
}

/// Floats [`compute_block`] writes for a block of `h x w` full-resolution pixels.
pub const fn block_len(config: &ModelConfig, h: usize, w: usize) -> usize {
    view_len(config, h, w)
}

/// The exact arena bytes [`compute_block`] takes for blocks of at most `side x side`
/// full-resolution pixels: the grown window's features, then the FPN on the window in one
/// strip (its pixels copied, then the FPN's own scratch).
pub const fn block_plan(config: &ModelConfig, side: usize) -> ArenaPlan {
    block_plan_after(ArenaPlan::new(), config, side)
}

/// `parent` followed by [`block_plan`]'s scratch.
const fn block_plan_after(parent: ArenaPlan, config: &ModelConfig, side: usize) -> ArenaPlan {
    let grown = side.saturating_add(2 * FEATURE_MARGIN_PX);
    let features = parent.child().with::<f32>(view_len(config, grown, grown));
    parent.join(fpn_window_plan(
        features,
        config.feature_channels / 2,
        grown,
        grown,
        grown,
    ))
}

/// The exact arena bytes [`fill_store`] takes for blocks of at most `side x side`: one
/// block's features, then [`block_plan`].
pub const fn fill_plan(config: &ModelConfig, side: usize) -> ArenaPlan {
    let block = ArenaPlan::new().with::<f32>(block_len(config, side, side));
    ArenaPlan::new().join(block_plan_after(block, config, side))
}

/// The block side [`fill_store`] takes in an arena of `budget` bytes for a `width x height`
/// image: the largest multiple of [`BLOCK_ALIGN`], at most the image's larger side, whose
/// [`fill_plan`] fits; 0 when none does.
pub const fn fill_side_for(
    config: &ModelConfig,
    budget: usize,
    width: usize,
    height: usize,
) -> usize {
    let limit = if width > height { width } else { height };
    let mut side = limit / BLOCK_ALIGN * BLOCK_ALIGN;
    while side >= BLOCK_ALIGN {
        if fill_plan(config, side).bytes() <= budget {
            return side;
        }
        side -= BLOCK_ALIGN;
    }
    0
}

/// Fill `store` ([`store_len`] floats) with every view's features of `scene`, block after
/// block in the one `arena` (any content; the blocks are as large as it allows,
/// [`fill_side_for`]): the single-threaded loop a firmware runs once per frame before its
/// tiles. Returns the block side used.
///
/// # Errors
/// The [`Scene::validate`] errors; `LengthMismatch` for a store of the wrong length;
/// `ArenaTooSmall` (before any work) when not even a [`BLOCK_ALIGN`] block fits; the FPN's
/// errors otherwise.
pub fn fill_store(
    weights: &NetworkWeights<'_>,
    scene: &Scene<'_>,
    arena: &mut Arena<'_>,
    store: &mut [f32],
) -> Result<usize> {
    scene.validate()?;
    let config = &weights.model.config;
    let (views, hh, ww) = (scene.views, scene.height, scene.width);
    check_store(config, store, (views, hh, ww))?;
    let side = fill_side_for(config, arena.available_for_plan(), ww, hh);
    if side == 0 {
        return Err(crate::error::Error::ArenaTooSmall {
            need: fill_plan(config, BLOCK_ALIGN).bytes(),
            have: arena.available_for_plan(),
        });
    }
    for view in 0..views {
        for block in feature_blocks(ww, hh, side) {
            let mut s = arena.scope();
            let features = s.alloc::<f32>(block_len(config, block.h, block.w))?;
            compute_block(weights, scene, view, &block, &mut s.scope(), features)?;
            place_block(config, store, (views, hh, ww), view, &block, features)?;
        }
    }
    Ok(side)
}

/// The largest block side (a multiple of [`BLOCK_ALIGN`], at most `limit`) whose
/// [`block_plan`] fits in `budget` bytes; 0 when not even [`BLOCK_ALIGN`] fits. Pass the
/// image's larger side as `limit` (a larger block only costs scratch).
pub const fn block_side_for(config: &ModelConfig, budget: usize, limit: usize) -> usize {
    let mut side = limit / BLOCK_ALIGN * BLOCK_ALIGN;
    while side >= BLOCK_ALIGN {
        if block_plan(config, side).bytes() <= budget {
            return side;
        }
        side -= BLOCK_ALIGN;
    }
    0
}

/// The blocks of a `width x height` image for blocks of `side` (row by row, the last in each
/// row and column cut to the image). Empty for a zero side or an empty image.
pub fn feature_blocks(width: usize, height: usize, side: usize) -> impl Iterator<Item = Rect> {
    let step = if side == 0 || width == 0 || height == 0 {
        0
    } else {
        side
    };
    let rows = height.checked_div(step).map_or(0, |r| r + 1);
    let cols = width.checked_div(step).map_or(0, |c| c + 1);
    (0..rows).flat_map(move |by| {
        (0..cols).filter_map(move |bx| {
            let (x0, y0) = (bx * step, by * step);
            (x0 < width && y0 < height).then(|| Rect {
                x0,
                y0,
                w: step.min(width - x0),
                h: step.min(height - y0),
            })
        })
    })
}

/// Check that `store` holds [`store_len`] floats for `views` views of `height x width`.
pub(crate) fn check_store(
    config: &ModelConfig,
    store: &[f32],
    (views, height, width): (usize, usize, usize),
) -> Result<()> {
    check_len(
        "feature store",
        store.len(),
        store_len(config, views, height, width),
    )
    .map_err(Into::into)
}

/// Check that `block` is a positive, aligned rectangle inside a `width x height` image.
fn check_block(block: &Rect, width: usize, height: usize) -> Result<()> {
    let aligned = [block.x0, block.y0, block.w, block.h]
        .iter()
        .all(|v| v.is_multiple_of(BLOCK_ALIGN));
    let inside = block.x0.checked_add(block.w).is_some_and(|e| e <= width)
        && block.y0.checked_add(block.h).is_some_and(|e| e <= height);
    if block.w == 0 || block.h == 0 || !aligned || !inside {
        return Err(ShapeError::Unsupported {
            what: "feature block (aligned to 16, inside the image)",
            got: block.x0.max(block.y0).max(block.w).max(block.h),
        }
        .into());
    }
    Ok(())
}

/// The FPN features of `block` (full-resolution pixels of view `view` of `scene`) into `out`
/// (`(F, block.h / 2, block.w / 2)`, [`block_len`]): the whole image's features there,
/// exactly. Scratch from `arena`: at most [`block_plan`] for the block's larger side.
///
/// # Errors
/// The [`Scene::validate`] errors; `Unsupported` for a view outside the scene or a block that
/// is not aligned to [`BLOCK_ALIGN`] or leaves the image; `LengthMismatch` for a wrong `out`;
/// `ArenaTooSmall` before any work; the FPN's errors otherwise.
pub fn compute_block(
    weights: &NetworkWeights<'_>,
    scene: &Scene<'_>,
    view: usize,
    block: &Rect,
    arena: &mut Arena<'_>,
    out: &mut [f32],
) -> Result<()> {
    scene.validate()?;
    if view >= scene.views {
        return Err(ShapeError::Unsupported {
            what: "feature store view",
            got: view,
        }
        .into());
    }
    let (hh, ww) = (scene.height, scene.width);
    check_block(block, ww, hh)?;
    let config = &weights.model.config;
    check_len(
        "feature block",
        out.len(),
        block_len(config, block.h, block.w),
    )?;
    // The block grown by the FPN's receptive field, clamped to the image (both aligned).
    let x0 = block.x0.saturating_sub(FEATURE_MARGIN_PX);
    let y0 = block.y0.saturating_sub(FEATURE_MARGIN_PX);
    let x1 = (block.x0 + block.w + FEATURE_MARGIN_PX).min(ww);
    let y1 = (block.y0 + block.h + FEATURE_MARGIN_PX).min(hh);
    let grown = Rect {
        x0,
        y0,
        w: x1 - x0,
        h: y1 - y0,
    };
    arena.check(&block_plan(config, block.w.max(block.h)))?;
    let image_len = hh.saturating_mul(ww).saturating_mul(3);
    let start = view.saturating_mul(image_len);
    let image = scene
        .images
        .get(start..start.saturating_add(image_len))
        .ok_or(ShapeError::Overflow)?;
    let stats = scene.stats.get(view).ok_or(ShapeError::Overflow)?;
    let _span = profile::span(Block::Fpn, None);
    let mut s = arena.scope();
    let feats = s.alloc::<f32>(view_len(config, grown.h, grown.w))?;
    let window = ImageWindow {
        image,
        height: hh,
        width: ww,
        rect: grown,
    };
    // One strip: the block was sized so that the whole grown window fits.
    fpn_window_features(&weights.model.fpn, &window, stats, grown.h, &mut s, feats)?;
    let inner = Rect {
        x0: (block.x0 - grown.x0) / 2,
        y0: (block.y0 - grown.y0) / 2,
        w: block.w / 2,
        h: block.h / 2,
    };
    copy_rect(
        feats,
        (grown.w / 2, grown.h / 2),
        &inner,
        out,
        (inner.w, inner.h),
        (0, 0),
        config.feature_channels,
    )
}

/// Put `block`'s features (what [`compute_block`] wrote) into view `view`'s map of `store`
/// ([`store_len`] floats for `views` views of `height x width`).
///
/// # Errors
/// `Unsupported` for a view outside the store or a block that is not aligned or leaves the
/// image; `LengthMismatch` for a store or block of the wrong length.
pub fn place_block(
    config: &ModelConfig,
    store: &mut [f32],
    (views, height, width): (usize, usize, usize),
    view: usize,
    block: &Rect,
    features: &[f32],
) -> Result<()> {
    check_store(config, store, (views, height, width))?;
    if view >= views {
        return Err(ShapeError::Unsupported {
            what: "feature store view",
            got: view,
        }
        .into());
    }
    check_block(block, width, height)?;
    check_len(
        "feature block",
        features.len(),
        block_len(config, block.h, block.w),
    )?;
    let one = view_len(config, height, width);
    let map = store
        .get_mut(view * one..(view + 1) * one)
        .ok_or(ShapeError::Overflow)?;
    let (bw, bh) = (block.w / 2, block.h / 2);
    let channels = config.feature_channels;
    let (sp, dw) = (bw.saturating_mul(bh), width / 2);
    let (dx, dy) = (block.x0 / 2, block.y0 / 2);
    // Channel-first block -> pixel-major store: each store row of the block is one run of
    // `bw C` values, filled channel by channel.
    for y in 0..bh {
        let to = ((dy + y) * dw + dx) * channels;
        let row = map
            .get_mut(to..to + bw * channels)
            .ok_or(ShapeError::Overflow)?;
        for c in 0..channels {
            let from = c * sp + y * bw;
            let src = features.get(from..from + bw).ok_or(ShapeError::Overflow)?;
            for (px, &v) in row.chunks_exact_mut(channels).zip(src) {
                if let Some(slot) = px.get_mut(c) {
                    *slot = v;
                }
            }
        }
    }
    Ok(())
}

/// Copy `rect` of a pixel-major `(sh, sw, channels)` map `src` into the channel-first
/// `(channels, rect.h, rect.w)` map `dst` (the reference window's features out of the store).
/// Every index goes through `get`, so a bad size is an error, not a panic.
pub(crate) fn take_rect_channel_first(
    src: &[f32],
    (sw, sh): (usize, usize),
    rect: &Rect,
    dst: &mut [f32],
    channels: usize,
) -> Result<()> {
    if rect.x0.saturating_add(rect.w) > sw || rect.y0.saturating_add(rect.h) > sh {
        return Err(ShapeError::Overflow.into());
    }
    let dp = rect.w.saturating_mul(rect.h);
    for y in 0..rect.h {
        let from = ((rect.y0 + y) * sw + rect.x0) * channels;
        let row = src
            .get(from..from + rect.w * channels)
            .ok_or(ShapeError::Overflow)?;
        for c in 0..channels {
            let to = c * dp + y * rect.w;
            let out = dst.get_mut(to..to + rect.w).ok_or(ShapeError::Overflow)?;
            for (o, px) in out.iter_mut().zip(row.chunks_exact(channels)) {
                *o = px.get(c).copied().unwrap_or(0.0);
            }
        }
    }
    Ok(())
}

/// Copy `rect` of every channel of `src` (`(channels, sh, sw)`) to `dst` (`(channels, dh,
/// dw)`) at `(dx, dy)`. Every index goes through `get`, so a bad size is an error, not a panic.
pub(crate) fn copy_rect(
    src: &[f32],
    (sw, sh): (usize, usize),
    rect: &Rect,
    dst: &mut [f32],
    (dw, dh): (usize, usize),
    (dx, dy): (usize, usize),
    channels: usize,
) -> Result<()> {
    let (sp, dp) = (sw.saturating_mul(sh), dw.saturating_mul(dh));
    for c in 0..channels {
        for y in 0..rect.h {
            let from = c * sp + (rect.y0 + y) * sw + rect.x0;
            let to = c * dp + (dy + y) * dw + dx;
            let row = src.get(from..from + rect.w).ok_or(ShapeError::Overflow)?;
            dst.get_mut(to..to + rect.w)
                .ok_or(ShapeError::Overflow)?
                .copy_from_slice(row);
        }
    }
    Ok(())
}
