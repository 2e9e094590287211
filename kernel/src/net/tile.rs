//! Tiles: a core rectangle of the half-resolution grid plus a halo.
//!
//! A [`TileGrid`] lays cores over the half-resolution grid (`W/2 x H/2` of a `W x H` image)
//! so that every half-res pixel is in exactly one core. Each [`TileSpec`] carries the padded
//! window the network runs on (core plus halo, clamped to the image, dimensions a multiple of
//! [`WINDOW_ALIGN`]), the output rectangle it reports (the core grown by the blend overlap,
//! see [`super::blend`]) and where that output sits inside the window.
//! [`source_window`] bounds, for one source view, the full-resolution source pixels a tile's
//! candidates can project into over a depth interval, against a caller budget.
//!
//! Nothing here allocates or panics; every size product is checked.

use crate::error::{Error, ShapeError, TileError};
use crate::geometry::{Camera, DepthRange, Intrinsics};

/// Padded windows are a multiple of this at half resolution (16 at full resolution: the
/// network's `SIZE_DIVISOR`, see [`forward`](super::forward)).
pub const WINDOW_ALIGN: usize = 8;

/// Extra full-resolution source pixels kept on every side of a projected footprint: bilinear
/// taps reach one pixel past the sample, and the network samples source features at half
/// resolution, where one tap is two full-resolution pixels.
pub const SOURCE_MARGIN_PX: i64 = 2;

/// An axis-aligned integer rectangle `[x0, x0 + w) x [y0, y0 + h)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Rect {
    /// Left column.
    pub x0: usize,
    /// Top row.
    pub y0: usize,
    /// Width in pixels.
    pub w: usize,
    /// Height in pixels.
    pub h: usize,
}

impl Rect {
    /// Whether `(x, y)` lies inside.
    pub const fn contains(&self, x: usize, y: usize) -> bool {
        x >= self.x0 && y >= self.y0 && x - self.x0 < self.w && y - self.y0 < self.h
    }
}

/// One tile: its core, its padded window (both in the half-resolution grid) and where the core
/// sits in the window's output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct TileSpec {
    /// The pixels this tile owns (half-res grid coordinates).
    pub core: Rect,
    /// The window the network runs on (half-res grid coordinates): the core grown by the
    /// halo, clamped to the grid, then grown to a multiple of [`WINDOW_ALIGN`].
    pub window: Rect,
    /// The pixels the tile's outputs cover (half-res grid coordinates): the core grown by the
    /// blend overlap on every side, clamped to the grid; the core itself without overlap.
    /// Neighbouring outputs overlap by twice the overlap, and [`super::blend`] weighs them.
    pub output: Rect,
    /// The output in window-local coordinates: `output.x0 - window.x0`, the output's size.
    pub crop: Rect,
}

impl TileSpec {
    /// The tile for `core` in a `grid_w x grid_h` half-res grid (both multiples of
    /// [`WINDOW_ALIGN`]) with `halo` half-res pixels on every side.
    ///
    /// The window is `[x0 - halo, x0 + w + halo)` clamped to `[0, grid_w)`; if its width is not
    /// a multiple of [`WINDOW_ALIGN`] it grows to the next multiple, first to the right up to
    /// the grid edge, then the rest to the left. This always fits because `grid_w` is itself a
    /// multiple. Rows likewise (down first, then up).
    ///
    /// # Errors
    /// `ZeroSize` for an empty core or grid; `ImageNotAligned` if the grid is not a multiple
    /// of [`WINDOW_ALIGN`] (reported in full-resolution pixels); `CoreExceedsImage` if the
    /// core leaves the grid.
    pub const fn new(core: Rect, grid_w: usize, grid_h: usize, halo: usize) -> Result<Self, Error> {
        Self::with_overlap(core, grid_w, grid_h, halo, 0)
    }

    /// [`TileSpec::new`] whose outputs reach `overlap` half-res pixels past the core on every
    /// side (clamped to the grid), for blending with the neighbours' ([`super::blend`]).
    ///
    /// # Errors
    /// As [`TileSpec::new`]; `OverlapExceedsHalo` if `overlap > halo` (the output would leave
    /// the window).
    pub const fn with_overlap(
        core: Rect,
        grid_w: usize,
        grid_h: usize,
        halo: usize,
        overlap: usize,
    ) -> Result<Self, Error> {
        if overlap > halo {
            return Err(Error::Tile(TileError::OverlapExceedsHalo { overlap, halo }));
        }
        if core.w == 0 || core.h == 0 {
            return Err(Error::Tile(TileError::ZeroSize { what: "tile core" }));
        }
        if grid_w == 0 || grid_h == 0 {
            return Err(Error::Tile(TileError::ZeroSize { what: "image" }));
        }
        if !grid_w.is_multiple_of(WINDOW_ALIGN) || !grid_h.is_multiple_of(WINDOW_ALIGN) {
            return Err(Error::Tile(TileError::ImageNotAligned {
                width: grid_w.saturating_mul(2),
                height: grid_h.saturating_mul(2),
                multiple: 2 * WINDOW_ALIGN,
            }));
        }
        let x1 = core.x0.saturating_add(core.w);
        let y1 = core.y0.saturating_add(core.h);
        if x1 > grid_w || y1 > grid_h {
            return Err(Error::Tile(TileError::CoreExceedsImage {
                need_w: x1,
                need_h: y1,
                have_w: grid_w,
                have_h: grid_h,
            }));
        }
        let (wx0, ww) = padded_span(core.x0, x1, grid_w, halo);
        let (wy0, wh) = padded_span(core.y0, y1, grid_h, halo);
        let window = Rect {
            x0: wx0,
            y0: wy0,
            w: ww,
            h: wh,
        };
        // The output: the core grown by the overlap, clamped to the grid. The window holds it,
        // since it is the core grown by the halo (>= overlap), clamped, and only grown after.
        let (ox0, ow) = grown_span(core.x0, x1, grid_w, overlap);
        let (oy0, oh) = grown_span(core.y0, y1, grid_h, overlap);
        let output = Rect {
            x0: ox0,
            y0: oy0,
            w: ow,
            h: oh,
        };
        let crop = Rect {
            x0: ox0 - wx0,
            y0: oy0 - wy0,
            w: ow,
            h: oh,
        };
        Ok(TileSpec {
            core,
            window,
            output,
            crop,
        })
    }

    /// The padded window in full-resolution pixels: `[2 x0, 2 (x0 + w))`.
    pub const fn full_res_window(&self) -> Rect {
        // Saturating: the fields are public, so a hand-built spec may hold anything.
        Rect {
            x0: self.window.x0.saturating_mul(2),
            y0: self.window.y0.saturating_mul(2),
            w: self.window.w.saturating_mul(2),
            h: self.window.h.saturating_mul(2),
        }
    }

    /// The reference intrinsics for running this tile as a smaller full-resolution image
    /// (the window's top-left full-res pixel becomes `(0, 0)`; see [`Intrinsics::cropped`]).
    ///
    /// # Errors
    /// As [`Intrinsics::cropped`].
    pub fn window_intrinsics(&self, full_res: &Intrinsics) -> Result<Intrinsics, Error> {
        let w = self.full_res_window();
        full_res.cropped(w.x0 as f32, w.y0 as f32)
    }
}

/// `[lo, hi)` grown by `by` on both sides and clamped to `[0, n)`, as `(start, len)`
/// (`lo < hi <= n`).
const fn grown_span(lo: usize, hi: usize, n: usize, by: usize) -> (usize, usize) {
    let start = lo.saturating_sub(by);
    let end = min(hi.saturating_add(by), n);
    (start, end - start)
}

/// One axis of a padded window: `[lo, hi)` grown by `halo`, clamped to `[0, n)`, grown to a
/// multiple of [`WINDOW_ALIGN`]. Preconditions (checked by [`TileSpec::new`]): `lo < hi <= n`
/// and `n` a multiple of [`WINDOW_ALIGN`].
const fn padded_span(lo: usize, hi: usize, n: usize, halo: usize) -> (usize, usize) {
    let mut start = lo.saturating_sub(halo);
    let mut end = hi.saturating_add(halo);
    if end > n {
        end = n;
    }
    let rem = (end - start) % WINDOW_ALIGN;
    if rem != 0 {
        let mut grow = WINDOW_ALIGN - rem;
        let right = if n - end < grow { n - end } else { grow };
        end += right;
        grow -= right;
        // `end - start + grow <= n` since `n` is a multiple, so `start >= grow` here.
        start -= grow;
    }
    (start, end - start)
}

/// A grid of tiles covering a full-resolution `W x H` image: cores of `core_w x core_h`
/// half-res pixels in row-major order, the last column and row narrower when the grid is not a
/// multiple of the core, so every half-res pixel is in exactly one core.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct TileGrid {
    grid_w: usize,
    grid_h: usize,
    core_w: usize,
    core_h: usize,
    halo: usize,
    overlap: usize,
    cols: usize,
    rows: usize,
}

impl TileGrid {
    /// The grid for a full-resolution `image_w x image_h` image (multiples of 16).
    ///
    /// # Errors
    /// `ZeroSize` for a zero image or core; `ImageNotAligned` if the image is not a multiple of
    /// `2 * WINDOW_ALIGN`; `CoreExceedsImage` if the core is larger than the half-res grid.
    pub const fn new(
        image_w: usize,
        image_h: usize,
        core_w: usize,
        core_h: usize,
        halo: usize,
    ) -> Result<Self, Error> {
        if image_w == 0 || image_h == 0 {
            return Err(Error::Tile(TileError::ZeroSize { what: "image" }));
        }
        if core_w == 0 || core_h == 0 {
            return Err(Error::Tile(TileError::ZeroSize { what: "tile core" }));
        }
        if !image_w.is_multiple_of(2 * WINDOW_ALIGN) || !image_h.is_multiple_of(2 * WINDOW_ALIGN) {
            return Err(Error::Tile(TileError::ImageNotAligned {
                width: image_w,
                height: image_h,
                multiple: 2 * WINDOW_ALIGN,
            }));
        }
        let grid_w = image_w / 2;
        let grid_h = image_h / 2;
        if core_w > grid_w || core_h > grid_h {
            return Err(Error::Tile(TileError::CoreExceedsImage {
                need_w: core_w,
                need_h: core_h,
                have_w: grid_w,
                have_h: grid_h,
            }));
        }
        Ok(TileGrid {
            grid_w,
            grid_h,
            core_w,
            core_h,
            halo,
            overlap: 0,
            cols: grid_w.div_ceil(core_w),
            rows: grid_h.div_ceil(core_h),
        })
    }

    /// This grid with tiles whose outputs reach `overlap` half-res pixels past their cores
    /// ([`TileSpec::with_overlap`]), for blending.
    ///
    /// # Errors
    /// `OverlapExceedsHalo` if `overlap` is larger than the grid's halo.
    pub const fn with_overlap(self, overlap: usize) -> Result<Self, Error> {
        if overlap > self.halo {
            return Err(Error::Tile(TileError::OverlapExceedsHalo {
                overlap,
                halo: self.halo,
            }));
        }
        Ok(TileGrid { overlap, ..self })
    }

    /// The blend overlap (0 unless set by [`TileGrid::with_overlap`]).
    pub const fn overlap(&self) -> usize {
        self.overlap
    }

    /// Rows a [`super::blend::BlendBand`] needs when tiles are visited row by row and its
    /// finished rows are taken after each row of tiles ([`TileGrid::rows_final_after`]): one
    /// core height plus the overlap above and below, at most the grid's height.
    pub const fn band_rows(&self) -> usize {
        min(
            self.core_h.saturating_add(self.overlap.saturating_mul(2)),
            self.grid_h,
        )
    }

    /// After every tile of tile row `row` has been blended (and all rows above it), the
    /// half-res rows before this one are final: no later tile writes them. The last row
    /// finishes the grid.
    pub const fn rows_final_after(&self, row: usize) -> usize {
        if row.saturating_add(1) >= self.rows {
            return self.grid_h;
        }
        // The next row's outputs start `overlap` above its cores.
        let next_top = (row + 1) * self.core_h;
        next_top.saturating_sub(self.overlap)
    }

    /// Number of tiles, `cols * rows` (saturating; a real image is far below `usize::MAX`).
    pub const fn len(&self) -> usize {
        self.cols.saturating_mul(self.rows)
    }

    /// Always false: a valid grid has at least one tile.
    pub const fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Tiles per row and per column: `(cols, rows)`.
    pub const fn dims(&self) -> (usize, usize) {
        (self.cols, self.rows)
    }

    /// The half-resolution grid size `(W/2, H/2)`.
    pub const fn grid_size(&self) -> (usize, usize) {
        (self.grid_w, self.grid_h)
    }

    /// Tile `index` (row-major).
    ///
    /// # Errors
    /// `IndexOutOfRange` past [`TileGrid::len`].
    pub const fn tile(&self, index: usize) -> Result<TileSpec, Error> {
        if index >= self.len() {
            return Err(Error::Tile(TileError::IndexOutOfRange {
                index,
                count: self.len(),
            }));
        }
        let col = index % self.cols;
        let row = index / self.cols;
        let x0 = col * self.core_w;
        let y0 = row * self.core_h;
        let w = min(self.core_w, self.grid_w - x0);
        let h = min(self.core_h, self.grid_h - y0);
        TileSpec::with_overlap(
            Rect { x0, y0, w, h },
            self.grid_w,
            self.grid_h,
            self.halo,
            self.overlap,
        )
    }

    /// All tiles in row-major order.
    pub fn iter(&self) -> impl Iterator<Item = TileSpec> + '_ {
        (0..self.len()).filter_map(|i| self.tile(i).ok())
    }
}

const fn min(a: usize, b: usize) -> usize {
    if a < b {
        a
    } else {
        b
    }
}

/// Bound on a source window's size, full-resolution source pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct WindowBudget {
    /// Largest width.
    pub max_w: usize,
    /// Largest height.
    pub max_h: usize,
}

/// The full-resolution source pixels the tile's candidates can touch in one source view.
///
/// Candidates are the full-resolution reference pixels of the tile's padded window
/// (`[2 x0, 2 (x0 + w) - 1]`, continuous, so every half-res sample and everything between is
/// covered) at every reference-camera depth `z` in `depths` (pass the predefined range widened
/// by the largest range the DRP can output). The result is the bounding box of all their
/// projections into `source`, grown by [`SOURCE_MARGIN_PX`] and clamped to the
/// `source_w x source_h` image, or `None` when it misses the image.
///
/// Why the 8 corners (4 window corners at the 2 extreme depths) suffice, exactly: with inverse
/// depth `s = 1/z`, the source homogeneous pixel of reference pixel `(u, v)` is
/// `z (M [u, v, 1] + s K_s t')` with `M = K_s R K_r^-1` and `t'` the relative translation, so
/// `(u, v, s) -> M [u, v, 1] + s K_s t'` is one projective map from the box
/// `window x [1/z_hi, 1/z_lo]` to the plane. Its denominator is affine in `(u, v, s)`, so if it
/// is positive at the 8 vertices it is positive on the whole box, and then the map sends the
/// box (the convex hull of its vertices) onto the convex hull of the 8 vertex images. Their
/// bounding box is therefore the exact bounding box of all projections (the test checks this
/// against a dense brute force).
///
/// # Errors
/// `Tile(BehindSource)` if any vertex is not in front of the source camera (the footprint is
/// then unbounded); `Tile(FootprintTooLarge)` if the clamped window exceeds `budget`;
/// `Tile(ZeroSize)` for a zero source image or an empty (hand-built) tile window.
pub fn source_window(
    tile: &TileSpec,
    reference: &Camera,
    source: &Camera,
    source_w: usize,
    source_h: usize,
    depths: DepthRange,
    budget: WindowBudget,
) -> Result<Option<Rect>, Error> {
    if source_w == 0 || source_h == 0 {
        return Err(TileError::ZeroSize {
            what: "source image",
        }
        .into());
    }
    let win = tile.full_res_window();
    if win.w == 0 || win.h == 0 {
        return Err(TileError::ZeroSize {
            what: "tile window",
        }
        .into());
    }
    // w, h >= 1 here, so the last pixel is `x0 + w - 1` (saturating for hand-built specs).
    let us = [win.x0 as f64, win.x0.saturating_add(win.w - 1) as f64];
    let vs = [win.y0 as f64, win.y0.saturating_add(win.h - 1) as f64];
    let zs = [f64::from(depths.d_min()), f64::from(depths.d_max())];
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for &z in &zs {
        for &v in &vs {
            for &u in &us {
                let world = reference.back_project_world(u, v, z);
                let p = source.project_world(world).ok_or(TileError::BehindSource)?;
                if !(p[0].is_finite() && p[1].is_finite()) {
                    return Err(TileError::BehindSource.into());
                }
                for k in 0..2 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
        }
    }
    let Some((x0, x1)) = clamp_span(lo[0], hi[0], source_w) else {
        return Ok(None);
    };
    let Some((y0, y1)) = clamp_span(lo[1], hi[1], source_h) else {
        return Ok(None);
    };
    let (need_w, need_h) = (x1 - x0, y1 - y0);
    if need_w > budget.max_w || need_h > budget.max_h {
        return Err(TileError::FootprintTooLarge {
            need_w,
            need_h,
            max_w: budget.max_w,
            max_h: budget.max_h,
        }
        .into());
    }
    Ok(Some(Rect {
        x0,
        y0,
        w: need_w,
        h: need_h,
    }))
}

/// `[floor(lo) - margin, ceil(hi) + margin]` as a half-open integer span clamped to `[0, n)`,
/// or `None` if empty. Works in f64 and clamps before converting, so huge values are safe.
fn clamp_span(lo: f64, hi: f64, n: usize) -> Option<(usize, usize)> {
    let margin = SOURCE_MARGIN_PX as f64;
    let n_f = n as f64;
    let start = (libm::floor(lo) - margin).clamp(0.0, n_f);
    let end = (libm::ceil(hi) + margin + 1.0).clamp(0.0, n_f);
    if end <= start {
        return None;
    }
    // Both are integers in [0, n] after the clamp.
    Some((start as usize, end as usize))
}

/// The crop of the source image a [`source_window`] selects, as intrinsics for running it as
/// a smaller image (see [`Intrinsics::cropped`]).
///
/// # Errors
/// As [`Intrinsics::cropped`].
pub fn source_intrinsics(source: &Intrinsics, window: &Rect) -> Result<Intrinsics, Error> {
    source.cropped(window.x0 as f32, window.y0 as f32)
}

/// Pixels in a window, `w * h`.
///
/// # Errors
/// `Shape(Overflow)` if the product overflows.
pub fn window_pixels(rect: &Rect) -> Result<usize, Error> {
    rect.w
        .checked_mul(rect.h)
        .ok_or(Error::Shape(ShapeError::Overflow))
}
