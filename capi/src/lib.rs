//! C API of the ADR-MVS kernel, for flight firmware written in C or C++.
//!
//! What a firmware loop needs, nothing more: the arena size for a tile configuration
//! ([`adr_tile_arena_bytes`]), blob validation ([`adr_blob_validate`]), the per-image
//! statistics ([`adr_image_stats`]), the tile grid ([`adr_tile_grid`], [`adr_tile_at`]), one
//! tile into caller buffers ([`adr_run_tile`]) and the blend band that joins the tiles
//! ([`adr_blend_init`], [`adr_blend_add`], [`adr_blend_take_rows`]); where the board has room
//! for every view's FPN features, a store filled once per frame
//! ([`adr_feature_store_len`], [`adr_fill_feature_store`]) and tiles run on it
//! ([`adr_tile_arena_bytes_on_features`], [`adr_run_tile_on_features`]). Every function returns an
//! [`AdrStatus`] (0 is success) and [`adr_status_message`] turns one into text.
//!
//! Contract at the boundary: nothing here allocates, keeps global state or panics on caller
//! input (a kernel error is a status). Pointers may be null only where a function says so;
//! every non-null pointer must point at the number of valid, aligned elements the function's
//! documentation gives, and outputs must not overlap inputs. Null pointers and misaligned
//! pointers are detected and refused with [`AdrStatus::NullPointer`] /
//! [`AdrStatus::Misaligned`]; lengths that are wrong but non-null cannot be detected and are
//! the caller's responsibility. `unsafe` appears only where a raw pointer becomes a slice
//! ([`ffi`]), each block with its invariant.
//!
//! The blob is parsed (CRC included) on every call that takes it, so no handle into it has to
//! live between calls: about 1 ms per tile for the edge blob on a desktop, a few million
//! instructions on a Cortex-M7 against the tile's 8 G (docs/firmware.md).
#![cfg_attr(not(feature = "std"), no_std)]

mod ffi;
mod status;

pub use status::{adr_status_message, AdrStatus};

use adr_mvs_kernel::arena::{Arena, ArenaPlan};
use adr_mvs_kernel::blob::{Blob, ModelConfig};
use adr_mvs_kernel::error::Error;
use adr_mvs_kernel::geometry::{Camera, DepthRange, Intrinsics};
use adr_mvs_kernel::net::blend::BlendBand;
use adr_mvs_kernel::net::feature_store::{fill_store, store_len};
use adr_mvs_kernel::net::fpn::ImageStats;
use adr_mvs_kernel::net::stages::{MonoKind, MonoRange};
use adr_mvs_kernel::net::tile::{Rect, TileGrid, TileSpec};
use adr_mvs_kernel::net::tiled::{
    run_tile, run_tile_on_features, tile_plan, tile_plan_on_features, Scene, TileLimits,
    TileOutputs,
};
use adr_mvs_kernel::net::weights::STAGES;
use adr_mvs_kernel::net::NetworkWeights;
use adr_mvs_kernel::ops::volume::VolumeFormat;
use ffi::{out_ref, slice, slice_mut, Checked};

/// Most views a scene may have (the kernel's `MAX_VIEWS`).
pub const ADR_MAX_VIEWS: u32 = 8;

/// [`AdrTileLimits::volumes`]: the U-Net keeps its volumes in f32 (the blob's own setting;
/// the value a zero-initialised struct has).
pub const ADR_VOLUMES_F32: u32 = 0;

/// [`AdrTileLimits::volumes`]: the U-Net keeps its volumes in f16, about half a stage's
/// memory, so a larger core fits the same arena (the host's default; compute stays f32).
pub const ADR_VOLUMES_F16: u32 = 1;

/// A rectangle of pixels: origin and size.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AdrRect {
    /// Left column.
    pub x0: u32,
    /// Top row.
    pub y0: u32,
    /// Width.
    pub w: u32,
    /// Height.
    pub h: u32,
}

/// What an arena is planned for: square tiles of `core` half-resolution pixels with `halo`
/// around them, sources up to `source_extra` full-resolution pixels larger than the window,
/// footprints followed `depth_margin` range spans past the depth range, and the U-Net's
/// volumes stored as `volumes` (the host default: 96, 24, 384, 0.5, [`ADR_VOLUMES_F16`]).
/// Planning and running must be given the same limits.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdrTileLimits {
    /// Tile core side (half-resolution pixels).
    pub core: u32,
    /// Halo on each side (half-resolution pixels).
    pub halo: u32,
    /// Source windows may exceed the reference window by this much (full-resolution px).
    pub source_extra: u32,
    /// Range spans past `[d_min, d_max]` the source footprints cover.
    pub depth_margin: f32,
    /// How the U-Net stores its volumes: [`ADR_VOLUMES_F32`] or [`ADR_VOLUMES_F16`] (any
    /// other value is refused with [`AdrStatus::BadArgument`]).
    pub volumes: u32,
}

/// A pinhole camera at full resolution: intrinsics and the world-to-camera pose
/// `X_c = R X_w + t`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdrCamera {
    /// Focal length along x (pixels).
    pub fx: f32,
    /// Focal length along y (pixels).
    pub fy: f32,
    /// Principal point x (pixels).
    pub cx: f32,
    /// Principal point y (pixels).
    pub cy: f32,
    /// `R`, row-major.
    pub rotation: [f64; 9],
    /// `t`.
    pub translation: [f64; 3],
}

/// Per-channel mean and population standard deviation of one whole RGB image.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AdrImageStats {
    /// Mean of R, G, B.
    pub mean: [f32; 3],
    /// Standard deviation of R, G, B.
    pub std: [f32; 3],
}

/// One image set, borrowed: what every tile is cut from. Sizes are full resolution and
/// multiples of 16 (pad an image on the right and bottom, as `adr-mvs run` does).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct AdrScene {
    /// RGB images `(views, 3, height, width)` in [0, 1], the reference first.
    pub images: *const f32,
    /// Number of views (2 to [`ADR_MAX_VIEWS`]).
    pub views: u32,
    /// Image height.
    pub height: u32,
    /// Image width.
    pub width: u32,
    /// `views` cameras.
    pub cameras: *const AdrCamera,
    /// Depth range and interval (metres) of the reference.
    pub d_min: f32,
    /// Largest depth.
    pub d_max: f32,
    /// Depth interval.
    pub interval: f32,
    /// Relative mono depth of the reference `(height, width)`.
    pub mono_depth: *const f32,
    /// Smallest value of the whole mono map.
    pub mono_min: f32,
    /// Largest value of the whole mono map.
    pub mono_max: f32,
    /// 1 if larger mono values are nearer (disparity-like, DepthAnything), 0 if farther.
    pub mono_inverse: u32,
    /// Unit mono normals of the reference `(3, height, width)`.
    pub mono_normal: *const f32,
    /// `views` image statistics ([`adr_image_stats`] of each whole image).
    pub stats: *const AdrImageStats,
}

/// A tile grid over an image: what [`adr_tile_at`] and the blend band need.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AdrTileGrid {
    /// Image width (full resolution, a multiple of 16).
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Core side (half-resolution pixels).
    pub core: u32,
    /// Halo (half-resolution pixels).
    pub halo: u32,
    /// Blend overlap (half-resolution pixels, at most the halo; 0 cuts at the core).
    pub overlap: u32,
    /// Tiles in the grid, row-major.
    pub count: u32,
    /// Tile columns.
    pub cols: u32,
    /// Tile rows.
    pub rows: u32,
    /// Half-resolution grid width (`width / 2`).
    pub grid_w: u32,
    /// Half-resolution grid height.
    pub grid_h: u32,
    /// Rows a blend band needs for a row-by-row loop.
    pub band_rows: u32,
}

/// One tile of a grid.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AdrTile {
    /// The tile's core (half-resolution pixels).
    pub core: AdrRect,
    /// Where its outputs go: the core grown by the overlap (half-resolution pixels).
    pub output: AdrRect,
}

/// Caller buffers for one tile's outputs on its `output` rectangle (`n = output.w *
/// output.h` half-resolution pixels), or for rows taken from a blend band (`n = rows *
/// grid_w`).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct AdrOutputs {
    /// D_ref at full resolution, `4 n` floats (`2 output.h` rows of `2 output.w`).
    pub depth_ref: *mut f32,
    /// Stage-3 confidence, `n` floats.
    pub confidence: *mut f32,
    /// Depth of stage 1, 2, 3, `n` floats each.
    pub depth: [*mut f32; 3],
    /// Range of stage 1, 2, 3, `n` floats each.
    pub range: [*mut f32; 3],
}

/// A blend band's position; the band's floats stay with the caller.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AdrBlend {
    /// Half-resolution grid width.
    pub grid_w: u32,
    /// Half-resolution grid height.
    pub grid_h: u32,
    /// Rows the band holds.
    pub rows: u32,
    /// The grid row band row 0 holds.
    pub top: u32,
}

fn usize_of(v: u32) -> usize {
    // u32 -> usize is lossless on every target this crate builds for (32 and 64 bit).
    v as usize
}

fn u32_of(v: usize) -> Result<u32, AdrStatus> {
    u32::try_from(v).map_err(|_| AdrStatus::BadArgument)
}

fn limits_of(l: &AdrTileLimits) -> Result<TileLimits, AdrStatus> {
    let limits = TileLimits::square(
        usize_of(l.core),
        usize_of(l.halo),
        usize_of(l.source_extra),
        l.depth_margin,
    );
    limits.validate()?;
    Ok(limits)
}

fn volumes_of(l: &AdrTileLimits) -> Result<VolumeFormat, AdrStatus> {
    match l.volumes {
        ADR_VOLUMES_F32 => Ok(VolumeFormat::F32),
        ADR_VOLUMES_F16 => Ok(VolumeFormat::F16),
        _ => Err(AdrStatus::BadArgument),
    }
}

fn rect_of(r: &AdrRect) -> Rect {
    Rect {
        x0: usize_of(r.x0),
        y0: usize_of(r.y0),
        w: usize_of(r.w),
        h: usize_of(r.h),
    }
}

fn adr_rect(r: &Rect) -> Result<AdrRect, AdrStatus> {
    Ok(AdrRect {
        x0: u32_of(r.x0)?,
        y0: u32_of(r.y0)?,
        w: u32_of(r.w)?,
        h: u32_of(r.h)?,
    })
}

fn grid_of(g: &AdrTileGrid) -> Result<TileGrid, Error> {
    let core = usize_of(g.core);
    let (gw, gh) = (usize_of(g.width) / 2, usize_of(g.height) / 2);
    TileGrid::new(
        usize_of(g.width),
        usize_of(g.height),
        core.min(gw),
        core.min(gh),
        usize_of(g.halo),
    )?
    .with_overlap(usize_of(g.overlap))
}

/// Runs `f` and turns its outcome into a status: the one place results cross the boundary.
fn status(f: impl FnOnce() -> Result<(), AdrStatus>) -> AdrStatus {
    match f() {
        Ok(()) => AdrStatus::Ok,
        Err(s) => s,
    }
}

fn weights(blob: &[u8]) -> Result<NetworkWeights<'_>, AdrStatus> {
    let parsed = Blob::parse(blob).map_err(Error::from)?;
    Ok(NetworkWeights::bind(&parsed)?)
}

/// The blob's weights set up to plan and run tiles within `limits` (their volume format).
fn weights_for<'a>(
    blob: &'a [u8],
    limits: &AdrTileLimits,
) -> Result<NetworkWeights<'a>, AdrStatus> {
    let volumes = volumes_of(limits)?;
    let mut w = weights(blob)?;
    w.model.config = w.model.config.with_volumes(volumes);
    Ok(w)
}

/// Checks that `blob` (`len` bytes, 4-byte aligned) is a valid weight blob for the network:
/// header, CRC-32, configuration, every tensor and value, and that its tensors bind to the
/// network's layers.
///
/// # Safety
/// `blob` must point at `len` readable bytes (or be null, which is refused).
#[no_mangle]
pub unsafe extern "C" fn adr_blob_validate(blob: *const u8, len: usize) -> AdrStatus {
    status(|| {
        // SAFETY: the caller's contract (this function's docs) covers `blob` and `len`.
        let bytes = unsafe { slice(blob, len) }?;
        weights(bytes).map(|_| ())
    })
}

/// Writes to `out_bytes` the exact arena bytes [`adr_run_tile`] needs for tiles within
/// `limits` with `views` views and the configuration stored in `blob` (independent of the
/// image size).
///
/// # Safety
/// `blob` must point at `len` readable bytes, `limits` at one [`AdrTileLimits`] and
/// `out_bytes` at one writable `size_t`.
#[no_mangle]
pub unsafe extern "C" fn adr_tile_arena_bytes(
    blob: *const u8,
    len: usize,
    limits: *const AdrTileLimits,
    views: u32,
    out_bytes: *mut usize,
) -> AdrStatus {
    // SAFETY: the caller's contract (this function's docs) is `arena_bytes`'s.
    unsafe { arena_bytes(blob, len, limits, views, out_bytes, tile_plan) }
}

/// Writes to `out_bytes` `plan`'s bytes for the configuration in `blob`, `limits` and
/// `views`: the body of [`adr_tile_arena_bytes`] and [`adr_tile_arena_bytes_on_features`].
///
/// # Safety
/// As those functions: `blob` at `len` readable bytes, `limits` at one [`AdrTileLimits`],
/// `out_bytes` at one writable `size_t`.
unsafe fn arena_bytes(
    blob: *const u8,
    len: usize,
    limits: *const AdrTileLimits,
    views: u32,
    out_bytes: *mut usize,
    plan: fn(&ModelConfig, &TileLimits, usize) -> ArenaPlan,
) -> AdrStatus {
    status(|| {
        // SAFETY: the caller's contract covers every pointer.
        let (bytes, limits, out) =
            unsafe { (slice(blob, len)?, limits.checked()?, out_ref(out_bytes)?) };
        let w = weights_for(bytes, limits)?;
        let limits = limits_of(limits)?;
        if !(2..=ADR_MAX_VIEWS).contains(&views) {
            return Err(AdrStatus::BadArgument);
        }
        *out = plan(&w.model.config, &limits, usize_of(views)).bytes();
        Ok(())
    })
}

/// Writes the statistics of one whole `(3, height, width)` image to `out`.
///
/// # Safety
/// `image` must point at `3 * height * width` floats and `out` at one writable
/// [`AdrImageStats`].
#[no_mangle]
pub unsafe extern "C" fn adr_image_stats(
    image: *const f32,
    height: u32,
    width: u32,
    out: *mut AdrImageStats,
) -> AdrStatus {
    status(|| {
        let n = usize_of(height)
            .checked_mul(usize_of(width))
            .and_then(|p| p.checked_mul(3))
            .ok_or(AdrStatus::BadArgument)?;
        // SAFETY: the caller's contract covers `image` (n floats) and `out`.
        let (image, out) = unsafe { (slice(image, n)?, out_ref(out)?) };
        let s = ImageStats::of(image, usize_of(height), usize_of(width))?;
        *out = AdrImageStats {
            mean: s.mean,
            std: s.std,
        };
        Ok(())
    })
}

/// Fills `out` with the tile grid of a `width x height` image (multiples of 16) with square
/// cores of `core` half-resolution pixels, `halo` around them and a blend `overlap`.
///
/// # Safety
/// `out` must point at one writable [`AdrTileGrid`].
#[no_mangle]
pub unsafe extern "C" fn adr_tile_grid(
    width: u32,
    height: u32,
    core: u32,
    halo: u32,
    overlap: u32,
    out: *mut AdrTileGrid,
) -> AdrStatus {
    status(|| {
        // SAFETY: the caller's contract covers `out`.
        let out = unsafe { out_ref(out)? };
        let mut g = AdrTileGrid {
            width,
            height,
            core,
            halo,
            overlap,
            ..AdrTileGrid::default()
        };
        let grid = grid_of(&g)?;
        let (cols, rows) = grid.dims();
        let (gw, gh) = grid.grid_size();
        g.count = u32_of(grid.len())?;
        g.cols = u32_of(cols)?;
        g.rows = u32_of(rows)?;
        g.grid_w = u32_of(gw)?;
        g.grid_h = u32_of(gh)?;
        g.band_rows = u32_of(grid.band_rows())?;
        *out = g;
        Ok(())
    })
}

/// Fills `out` with tile `index` (row-major) of `grid`.
///
/// # Safety
/// `grid` must point at one [`AdrTileGrid`] made by [`adr_tile_grid`], `out` at one writable
/// [`AdrTile`].
#[no_mangle]
pub unsafe extern "C" fn adr_tile_at(
    grid: *const AdrTileGrid,
    index: u32,
    out: *mut AdrTile,
) -> AdrStatus {
    status(|| {
        // SAFETY: the caller's contract covers both pointers.
        let (grid, out) = unsafe { (grid.checked()?, out_ref(out)?) };
        let t = grid_of(grid)?.tile(usize_of(index))?;
        *out = AdrTile {
            core: adr_rect(&t.core)?,
            output: adr_rect(&t.output)?,
        };
        Ok(())
    })
}

/// The grid rows that are final once tile row `row` (0-based) has been added to a blend band:
/// what to pass to [`adr_blend_take_rows`] as `until` (0 for a bad grid).
///
/// # Safety
/// `grid` must point at one [`AdrTileGrid`] made by [`adr_tile_grid`] (or be null: 0).
#[no_mangle]
pub unsafe extern "C" fn adr_tile_rows_final_after(grid: *const AdrTileGrid, row: u32) -> u32 {
    // SAFETY: the caller's contract covers `grid`.
    let Ok(grid) = (unsafe { grid.checked() }) else {
        return 0;
    };
    grid_of(grid)
        .ok()
        .and_then(|g| u32::try_from(g.rows_final_after(usize_of(row))).ok())
        .unwrap_or(0)
}

/// A scene's slices and its converted cameras and statistics, owned here so the kernel's
/// [`Scene`] can borrow them.
struct SceneParts<'a> {
    images: &'a [f32],
    mono_depth: &'a [f32],
    mono_normal: &'a [f32],
    cameras: [Camera; ADR_MAX_VIEWS as usize],
    stats: [ImageStats; ADR_MAX_VIEWS as usize],
    views: usize,
    height: usize,
    width: usize,
    range: DepthRange,
    interval: f32,
    mono_range: MonoRange,
}

fn camera_of(c: &AdrCamera) -> Result<Camera, Error> {
    let r = &c.rotation;
    let rotation = [[r[0], r[1], r[2]], [r[3], r[4], r[5]], [r[6], r[7], r[8]]];
    Camera::new(
        Intrinsics::new(c.fx, c.fy, c.cx, c.cy)?,
        rotation,
        c.translation,
    )
}

impl<'a> SceneParts<'a> {
    /// Converts `scene`, checking its pointers.
    ///
    /// # Safety
    /// As [`adr_run_tile`]: every pointer of `scene` points at the elements its field docs
    /// give for its sizes.
    unsafe fn of(scene: &'a AdrScene) -> Result<Self, AdrStatus> {
        let views = usize_of(scene.views);
        if !(2..=usize_of(ADR_MAX_VIEWS)).contains(&views) {
            return Err(AdrStatus::BadArgument);
        }
        let (h, w) = (usize_of(scene.height), usize_of(scene.width));
        let plane = h.checked_mul(w).ok_or(AdrStatus::BadArgument)?;
        let image = plane.checked_mul(3).ok_or(AdrStatus::BadArgument)?;
        let all = image.checked_mul(views).ok_or(AdrStatus::BadArgument)?;
        // SAFETY: this function's contract gives each pointer the lengths computed here from
        // the scene's sizes, as the `AdrScene` docs state them.
        let (images, adr_cams, mono_depth, mono_normal, adr_stats) = unsafe {
            (
                slice(scene.images, all)?,
                slice(scene.cameras, views)?,
                slice(scene.mono_depth, plane)?,
                slice(scene.mono_normal, image)?,
                slice(scene.stats, views)?,
            )
        };
        let first = adr_cams.first().ok_or(AdrStatus::BadArgument)?;
        let mut cameras = [camera_of(first)?; ADR_MAX_VIEWS as usize];
        for (slot, c) in cameras.iter_mut().zip(adr_cams) {
            *slot = camera_of(c)?;
        }
        let mut stats = [ImageStats {
            mean: [0.0; 3],
            std: [0.0; 3],
        }; ADR_MAX_VIEWS as usize];
        for (slot, s) in stats.iter_mut().zip(adr_stats) {
            *slot = ImageStats {
                mean: s.mean,
                std: s.std,
            };
        }
        Ok(SceneParts {
            images,
            mono_depth,
            mono_normal,
            cameras,
            stats,
            views,
            height: h,
            width: w,
            range: DepthRange::new(scene.d_min, scene.d_max)?,
            interval: scene.interval,
            mono_range: MonoRange {
                r_min: scene.mono_min,
                r_max: scene.mono_max,
                kind: if scene.mono_inverse != 0 {
                    MonoKind::Inverse
                } else {
                    MonoKind::Depth
                },
            },
        })
    }

    fn scene(&self) -> Scene<'_> {
        Scene {
            images: self.images,
            views: self.views,
            height: self.height,
            width: self.width,
            cameras: &self.cameras[..self.views],
            range: self.range,
            interval: self.interval,
            mono_depth: self.mono_depth,
            mono_range: self.mono_range,
            mono_normal: self.mono_normal,
            stats: &self.stats[..self.views],
        }
    }
}

/// The kernel's output slices for `n` half-resolution pixels.
///
/// # Safety
/// Every pointer of `out` points at the floats the [`AdrOutputs`] docs give for `n`, writable,
/// not overlapping each other or any input.
unsafe fn outputs_of<'a>(out: &AdrOutputs, n: usize) -> Result<TileOutputs<'a>, AdrStatus> {
    let n4 = n.checked_mul(4).ok_or(AdrStatus::BadArgument)?;
    // SAFETY: this function's contract.
    unsafe {
        Ok(TileOutputs {
            depth_ref: slice_mut(out.depth_ref, n4)?,
            confidence: slice_mut(out.confidence, n)?,
            depth: [
                slice_mut(out.depth[0], n)?,
                slice_mut(out.depth[1], n)?,
                slice_mut(out.depth[2], n)?,
            ],
            range: [
                slice_mut(out.range[0], n)?,
                slice_mut(out.range[1], n)?,
                slice_mut(out.range[2], n)?,
            ],
        })
    }
}

fn spec_of(grid: &AdrTileGrid, tile: &AdrTile) -> Result<TileSpec, AdrStatus> {
    let spec = TileSpec::with_overlap(
        rect_of(&tile.core),
        usize_of(grid.grid_w),
        usize_of(grid.grid_h),
        usize_of(grid.halo),
        usize_of(grid.overlap),
    )?;
    if spec.output != rect_of(&tile.output) {
        return Err(AdrStatus::BadArgument);
    }
    Ok(spec)
}

/// Runs one tile of `scene` with the weights in `blob`, using `arena` (`arena_len` bytes, at
/// least [`adr_tile_arena_bytes`] for `limits`; any content) as its only scratch, and writes
/// the tile's outputs on `tile.output` into `out`.
///
/// # Safety
/// `blob` must point at `blob_len` bytes; `scene` at one [`AdrScene`] whose pointers hold the
/// elements its docs give; `grid` and `tile` at values from [`adr_tile_grid`] and
/// [`adr_tile_at`]; `limits` at one [`AdrTileLimits`]; `arena` at `arena_len` writable bytes;
/// `out` at one [`AdrOutputs`] whose pointers hold `n = tile.output.w * tile.output.h`
/// floats each (`4 n` for `depth_ref`). Outputs and arena must not overlap each other or the
/// inputs.
#[no_mangle]
pub unsafe extern "C" fn adr_run_tile(
    blob: *const u8,
    blob_len: usize,
    scene: *const AdrScene,
    grid: *const AdrTileGrid,
    tile: *const AdrTile,
    limits: *const AdrTileLimits,
    arena: *mut u8,
    arena_len: usize,
    out: *const AdrOutputs,
) -> AdrStatus {
    status(|| {
        // SAFETY: the caller's contract (this function's docs) covers every pointer.
        let (bytes, scene, grid, tile, limits, arena, out) = unsafe {
            (
                slice(blob, blob_len)?,
                scene.checked()?,
                grid.checked()?,
                tile.checked()?,
                limits.checked()?,
                slice_mut(arena, arena_len)?,
                out.checked()?,
            )
        };
        let weights = weights_for(bytes, limits)?;
        // SAFETY: as above, for the scene's own pointers.
        let parts = unsafe { SceneParts::of(scene)? };
        let spec = spec_of(grid, tile)?;
        let limits = limits_of(limits)?;
        let n = spec
            .output
            .w
            .checked_mul(spec.output.h)
            .ok_or(AdrStatus::BadArgument)?;
        // SAFETY: as above, for the output pointers.
        let mut outputs = unsafe { outputs_of(out, n)? };
        let mut arena = Arena::new(arena);
        run_tile(
            &weights,
            &parts.scene(),
            &spec,
            &limits,
            &mut arena,
            &mut outputs,
        )?;
        Ok(())
    })
}

/// Writes to `out_bytes` the exact arena bytes [`adr_run_tile_on_features`] needs for tiles
/// within `limits` with `views` views and the configuration stored in `blob` (independent of
/// the image size; below [`adr_tile_arena_bytes`]: no source features, no FPN scratch).
///
/// # Safety
/// `blob` must point at `len` readable bytes, `limits` at one [`AdrTileLimits`] and
/// `out_bytes` at one writable `size_t`.
#[no_mangle]
pub unsafe extern "C" fn adr_tile_arena_bytes_on_features(
    blob: *const u8,
    len: usize,
    limits: *const AdrTileLimits,
    views: u32,
    out_bytes: *mut usize,
) -> AdrStatus {
    // SAFETY: the caller's contract (this function's docs) is `arena_bytes`'s.
    unsafe { arena_bytes(blob, len, limits, views, out_bytes, tile_plan_on_features) }
}

/// Writes to `out_len` the floats of a feature store for `views` views of `height x width`
/// pixels with the configuration stored in `blob` (every view's `height/2 x width/2 x F`
/// features, pixel-major, the reference first).
///
/// # Safety
/// `blob` must point at `len` readable bytes and `out_len` at one writable `size_t`.
#[no_mangle]
pub unsafe extern "C" fn adr_feature_store_len(
    blob: *const u8,
    len: usize,
    views: u32,
    height: u32,
    width: u32,
    out_len: *mut usize,
) -> AdrStatus {
    status(|| {
        // SAFETY: the caller's contract covers every pointer.
        let (bytes, out) = unsafe { (slice(blob, len)?, out_ref(out_len)?) };
        let w = weights(bytes)?;
        if !(2..=ADR_MAX_VIEWS).contains(&views) {
            return Err(AdrStatus::BadArgument);
        }
        *out = store_len(
            &w.model.config,
            usize_of(views),
            usize_of(height),
            usize_of(width),
        );
        Ok(())
    })
}

/// Fills `store` (`store_len` floats, [`adr_feature_store_len`] for the scene) with every
/// view's FPN features of `scene`, block after block in `arena` (`arena_len` bytes, any
/// content; the tile arena will do): once per frame, before [`adr_run_tile_on_features`].
///
/// # Safety
/// `blob` must point at `blob_len` bytes; `scene` at one [`AdrScene`] whose pointers hold the
/// elements its docs give; `arena` at `arena_len` writable bytes; `store` at `store_len`
/// writable floats. Store and arena must not overlap each other or the inputs.
#[no_mangle]
pub unsafe extern "C" fn adr_fill_feature_store(
    blob: *const u8,
    blob_len: usize,
    scene: *const AdrScene,
    arena: *mut u8,
    arena_len: usize,
    store: *mut f32,
    store_len: usize,
) -> AdrStatus {
    status(|| {
        // SAFETY: the caller's contract (this function's docs) covers every pointer.
        let (bytes, scene, arena, store) = unsafe {
            (
                slice(blob, blob_len)?,
                scene.checked()?,
                slice_mut(arena, arena_len)?,
                slice_mut(store, store_len)?,
            )
        };
        let weights = weights(bytes)?;
        // SAFETY: as above, for the scene's own pointers.
        let parts = unsafe { SceneParts::of(scene)? };
        fill_store(&weights, &parts.scene(), &mut Arena::new(arena), store)?;
        Ok(())
    })
}

/// Runs one tile of `scene` on the features in `store` (filled by [`adr_fill_feature_store`]
/// for this scene and blob), using `arena` (`arena_len` bytes, at least
/// [`adr_tile_arena_bytes_on_features`] for `limits`; any content) as its only scratch, and
/// writes the tile's outputs on `tile.output` into `out`. No footprint limits such a tile.
///
/// # Safety
/// As [`adr_run_tile`], and `store` must point at `store_len` readable floats.
#[no_mangle]
pub unsafe extern "C" fn adr_run_tile_on_features(
    blob: *const u8,
    blob_len: usize,
    scene: *const AdrScene,
    store: *const f32,
    store_len: usize,
    grid: *const AdrTileGrid,
    tile: *const AdrTile,
    limits: *const AdrTileLimits,
    arena: *mut u8,
    arena_len: usize,
    out: *const AdrOutputs,
) -> AdrStatus {
    status(|| {
        // SAFETY: the caller's contract (this function's docs) covers every pointer.
        let (bytes, scene, store, grid, tile, limits, arena, out) = unsafe {
            (
                slice(blob, blob_len)?,
                scene.checked()?,
                slice(store, store_len)?,
                grid.checked()?,
                tile.checked()?,
                limits.checked()?,
                slice_mut(arena, arena_len)?,
                out.checked()?,
            )
        };
        let weights = weights_for(bytes, limits)?;
        // SAFETY: as above, for the scene's own pointers.
        let parts = unsafe { SceneParts::of(scene)? };
        let spec = spec_of(grid, tile)?;
        let limits = limits_of(limits)?;
        let n = spec
            .output
            .w
            .checked_mul(spec.output.h)
            .ok_or(AdrStatus::BadArgument)?;
        // SAFETY: as above, for the output pointers.
        let mut outputs = unsafe { outputs_of(out, n)? };
        run_tile_on_features(
            &weights,
            &parts.scene(),
            store,
            &spec,
            &limits,
            &mut Arena::new(arena),
            &mut outputs,
        )?;
        Ok(())
    })
}

/// Floats of memory a blend band of `rows` rows over a `grid_w`-wide half-resolution grid
/// needs (`grid.band_rows` rows for a row-by-row loop).
#[no_mangle]
pub extern "C" fn adr_blend_elems(grid_w: u32, rows: u32) -> usize {
    BlendBand::elems(usize_of(grid_w), usize_of(rows))
}

fn band<'m>(memory: &'m mut [f32], state: &AdrBlend) -> Result<BlendBand<'m>, Error> {
    BlendBand::resume(
        memory,
        usize_of(state.grid_w),
        usize_of(state.grid_h),
        usize_of(state.rows),
        usize_of(state.top),
    )
}

/// Starts a blend band of `grid.band_rows` rows over `grid` in `memory` (`len` floats, at
/// least [`adr_blend_elems`]; any content, it is cleared) and writes its position to `state`.
///
/// # Safety
/// `memory` must point at `len` writable floats, `grid` at one [`AdrTileGrid`] from
/// [`adr_tile_grid`], `state` at one writable [`AdrBlend`].
#[no_mangle]
pub unsafe extern "C" fn adr_blend_init(
    memory: *mut f32,
    len: usize,
    grid: *const AdrTileGrid,
    state: *mut AdrBlend,
) -> AdrStatus {
    status(|| {
        // SAFETY: the caller's contract covers every pointer.
        let (memory, grid, state) =
            unsafe { (slice_mut(memory, len)?, grid.checked()?, out_ref(state)?) };
        let b = BlendBand::new(
            memory,
            usize_of(grid.grid_w),
            usize_of(grid.grid_h),
            usize_of(grid.band_rows),
        )?;
        *state = AdrBlend {
            grid_w: grid.grid_w,
            grid_h: grid.grid_h,
            rows: grid.band_rows,
            top: u32_of(b.top())?,
        };
        Ok(())
    })
}

/// Adds `tile`'s outputs `out` (as [`adr_run_tile`] wrote them) to the band.
///
/// # Safety
/// `memory`/`len` and `state` as given to [`adr_blend_init`]; `grid` and `tile` from
/// [`adr_tile_grid`] / [`adr_tile_at`]; `out` at one [`AdrOutputs`] for the tile's output
/// rectangle.
#[no_mangle]
pub unsafe extern "C" fn adr_blend_add(
    memory: *mut f32,
    len: usize,
    state: *const AdrBlend,
    grid: *const AdrTileGrid,
    tile: *const AdrTile,
    out: *const AdrOutputs,
) -> AdrStatus {
    status(|| {
        // SAFETY: the caller's contract covers every pointer.
        let (memory, state, grid, tile, out) = unsafe {
            (
                slice_mut(memory, len)?,
                state.checked()?,
                grid.checked()?,
                tile.checked()?,
                out.checked()?,
            )
        };
        let spec = spec_of(grid, tile)?;
        let n = spec
            .output
            .w
            .checked_mul(spec.output.h)
            .ok_or(AdrStatus::BadArgument)?;
        // SAFETY: as above, for the output pointers (read here).
        let outputs = unsafe { outputs_of(out, n)? };
        band(memory, state)?.add(&spec, &outputs)?;
        Ok(())
    })
}

/// Writes the blended rows from `state.top` up to `until` (from
/// [`adr_tile_rows_final_after`]) into `out` (`n = (until - top) * grid_w` pixels; NaN where
/// no tile wrote) and moves the band down so it starts at `until`.
///
/// # Safety
/// `memory`/`len` and `state` as given to [`adr_blend_init`] (`state` writable); `out` at one
/// [`AdrOutputs`] for `n` pixels.
#[no_mangle]
pub unsafe extern "C" fn adr_blend_take_rows(
    memory: *mut f32,
    len: usize,
    state: *mut AdrBlend,
    until: u32,
    out: *const AdrOutputs,
) -> AdrStatus {
    status(|| {
        // SAFETY: the caller's contract covers every pointer.
        let (memory, state, out) =
            unsafe { (slice_mut(memory, len)?, out_ref(state)?, out.checked()?) };
        let rows = until.checked_sub(state.top).ok_or(AdrStatus::BadArgument)?;
        let n = usize_of(rows)
            .checked_mul(usize_of(state.grid_w))
            .ok_or(AdrStatus::BadArgument)?;
        // SAFETY: as above, for the output pointers.
        let mut outputs = unsafe { outputs_of(out, n)? };
        let mut b = band(memory, state)?;
        b.take_rows(usize_of(until), &mut outputs)?;
        state.top = u32_of(b.top())?;
        Ok(())
    })
}

/// Bare metal: a panic cannot come from caller input (every error is a status), so this is
/// only reached on a bug in the library; it parks the core for the board's watchdog.
#[cfg(all(not(feature = "std"), not(test)))]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    loop {
        core::hint::spin_loop();
    }
}

// The channel count the outputs struct spells out must be the kernel's.
const _: () = assert!(STAGES == 3);
