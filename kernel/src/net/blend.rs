//! Blending the outputs of overlapping tiles, in caller-owned memory.
//!
//! A tile made with an overlap `o` ([`TileSpec::with_overlap`]) reports its outputs on its
//! core grown by `o` half-resolution pixels on every side, so neighbouring outputs share a band
//! `2 o` wide around each core border. Each output pixel gets a weight ([`blend_weight`]): per
//! axis, a linear ramp that rises from 0 at the output's outer edge to 1 at `o` pixels inside
//! the core (exactly 1/2 on the core border), times the other axis' ramp. A border with no
//! overlap (the image edge) has no ramp. On a regular grid the ramps of two neighbours sum to
//! exactly 1 across their shared band, so every pixel's weights sum to 1 and no value jumps at
//! a core border; the band divides by the weights it accumulated all the same, so an
//! irregular layout (a tile split because its footprint was too large) blends correctly too.
//!
//! [`BlendBand`] accumulates the weighted outputs over a band of rows of the half-resolution
//! grid, in memory the caller owns ([`BlendBand::elems`] floats). A firmware loop that visits
//! tiles row by row keeps [`TileGrid::band_rows`] rows: after each row of tiles it takes the
//! rows [`TileGrid::rows_final_after`] says are final ([`BlendBand::take_rows`]) and the band
//! moves down; a desktop driver can hold the whole grid as one band instead. Adding the same
//! tiles in the same order gives the same bits, whatever the band's height.
//!
//! A non-finite value in any contribution makes the blended pixel non-finite (nothing is
//! hidden); a pixel that no tile covered is NaN.

use super::tile::{Rect, TileSpec};
use super::tiled::TileOutputs;
use super::weights::STAGES;
use crate::error::{Error, Result, ShapeError, TileError};
use crate::ops::check_len;

#[cfg(doc)]
use super::tile::TileGrid;

/// Values blended per half-resolution pixel: the stage-3 confidence, the three stages' depth
/// and range, and the four full-resolution `D_ref` pixels of its 2 x 2 block.
pub const BLEND_CHANNELS: usize = 1 + 2 * STAGES + 4;

/// The blend weight of half-res grid pixel `(x, y)` in `tile`'s output (0 outside it): the
/// product of the two axes' ramps (module docs).
pub fn blend_weight(tile: &TileSpec, x: usize, y: usize) -> f32 {
    if !tile.output.contains(x, y) {
        return 0.0;
    }
    axis_weight(x, tile.output.x0, tile.output.w, tile.core.x0, tile.core.w)
        * axis_weight(y, tile.output.y0, tile.output.h, tile.core.y0, tile.core.h)
}

/// One axis of [`blend_weight`] at pixel `p` (its centre `p + 1/2`) of the output span
/// `[out_lo, out_lo + out_len)` around the core span `[core_lo, core_lo + core_len)`.
fn axis_weight(p: usize, out_lo: usize, out_len: usize, core_lo: usize, core_len: usize) -> f32 {
    let centre = p as f32 + 0.5;
    let out_hi = out_lo.saturating_add(out_len);
    let core_hi = core_lo.saturating_add(core_len);
    let below = core_lo.saturating_sub(out_lo);
    let above = out_hi.saturating_sub(core_hi);
    // A ramp over twice the overlap: 0 at the output's edge, 1/2 at the core's, 1 beyond.
    let ramp = |from_edge: f32, overlap: usize| {
        if overlap == 0 {
            1.0
        } else {
            (from_edge / (2 * overlap) as f32).clamp(0.0, 1.0)
        }
    };
    ramp(centre - out_lo as f32, below) * ramp(out_hi as f32 - centre, above)
}

/// Weighted sums of tile outputs over a band of rows of the half-resolution grid (module
/// docs), in caller memory: [`BLEND_CHANNELS`] planes of sums, then one plane of weights,
/// each `rows x grid_w`, row-major from the band's first row.
#[derive(Debug)]
pub struct BlendBand<'m> {
    memory: &'m mut [f32],
    grid_w: usize,
    grid_h: usize,
    rows: usize,
    /// The grid row that band row 0 holds.
    top: usize,
}

impl<'m> BlendBand<'m> {
    /// Floats of memory a band of `rows` rows of a `grid_w`-wide grid needs (saturating).
    pub const fn elems(grid_w: usize, rows: usize) -> usize {
        (BLEND_CHANNELS + 1)
            .saturating_mul(grid_w)
            .saturating_mul(rows)
    }

    /// A band of `rows` rows over a `grid_w x grid_h` half-resolution grid, starting at row
    /// 0, in the first [`BlendBand::elems`] floats of `memory` (cleared here, so whatever the
    /// memory held does not matter).
    ///
    /// # Errors
    /// `Tile(ZeroSize)` for a zero grid or band; `Shape(Unsupported)` for a band taller than
    /// the grid; `Shape(ScratchTooSmall)` if `memory` is shorter than needed.
    pub fn new(memory: &'m mut [f32], grid_w: usize, grid_h: usize, rows: usize) -> Result<Self> {
        let band = Self::resume(memory, grid_w, grid_h, rows, 0)?;
        band.memory.fill(0.0);
        Ok(band)
    }

    /// The band that [`BlendBand::new`] (or an earlier `resume`) made with these parameters in
    /// `memory`, after [`take_rows`](BlendBand::take_rows) moved its first row to `top`:
    /// picks the band up again without clearing it. For callers that cannot keep the borrow
    /// between tiles (the C API keeps `top` in a plain struct and the memory with the
    /// caller); memory that is not such a band gives wrong values, never unsafety.
    ///
    /// # Errors
    /// As [`BlendBand::new`]; `Tile(OutsideBand)` if `top` is past the grid's last row.
    pub fn resume(
        memory: &'m mut [f32],
        grid_w: usize,
        grid_h: usize,
        rows: usize,
        top: usize,
    ) -> Result<Self> {
        if grid_w == 0 || grid_h == 0 {
            return Err(TileError::ZeroSize { what: "blend grid" }.into());
        }
        if rows == 0 {
            return Err(TileError::ZeroSize { what: "blend band" }.into());
        }
        if rows > grid_h {
            return Err(ShapeError::Unsupported {
                what: "blend band taller than the grid",
                got: rows,
            }
            .into());
        }
        if top >= grid_h {
            return Err(TileError::OutsideBand {
                need_start: top,
                need_end: top,
                band_start: 0,
                band_end: grid_h,
            }
            .into());
        }
        let need = Self::elems(grid_w, rows);
        let have = memory.len();
        let memory = memory
            .get_mut(..need)
            .ok_or(ShapeError::ScratchTooSmall { need, have })?;
        Ok(BlendBand {
            memory,
            grid_w,
            grid_h,
            rows,
            top,
        })
    }

    /// The first grid row the band holds (every row above it has been taken).
    pub const fn top(&self) -> usize {
        self.top
    }

    /// One past the last grid row the band holds.
    pub const fn end(&self) -> usize {
        let end = self.top.saturating_add(self.rows);
        if end < self.grid_h {
            end
        } else {
            self.grid_h
        }
    }

    /// Adds `out`, `tile`'s outputs ([`run_tile`](super::tiled::run_tile) on it), with its
    /// [`blend_weight`]s.
    ///
    /// # Errors
    /// `Tile(OutsideBand)` if the tile's output rows are not all in the band (nothing is
    /// added); `Tile(CoreExceedsImage)` if its output leaves the grid's width;
    /// `Shape(LengthMismatch)` for outputs that are not the output rectangle's size.
    pub fn add(&mut self, tile: &TileSpec, out: &TileOutputs<'_>) -> Result<()> {
        let o = tile.output;
        let (x1, y1) = (o.x0.saturating_add(o.w), o.y0.saturating_add(o.h));
        if o.y0 < self.top || y1 > self.end() {
            return Err(TileError::OutsideBand {
                need_start: o.y0,
                need_end: y1,
                band_start: self.top,
                band_end: self.end(),
            }
            .into());
        }
        if x1 > self.grid_w {
            return Err(TileError::CoreExceedsImage {
                need_w: x1,
                need_h: y1,
                have_w: self.grid_w,
                have_h: self.grid_h,
            }
            .into());
        }
        check_outputs(out, &o, "blend tile")?;
        let plane = self.plane();
        let (sums, weights) = self
            .memory
            .split_at_mut_checked(BLEND_CHANNELS * plane)
            .ok_or(ShapeError::Overflow)?;
        let gw = self.grid_w;
        for ty in 0..o.h {
            let y = o.y0 + ty;
            let band_row = (y - self.top) * gw;
            for tx in 0..o.w {
                let x = o.x0 + tx;
                let w = blend_weight(tile, x, y);
                let at = band_row + x;
                let mut values = [0.0f32; BLEND_CHANNELS];
                tile_values(out, o.w, tx, ty, &mut values);
                for (c, v) in values.iter().enumerate() {
                    if let Some(slot) = sums.get_mut(c * plane + at) {
                        *slot += w * v;
                    }
                }
                if let Some(slot) = weights.get_mut(at) {
                    *slot += w;
                }
            }
        }
        Ok(())
    }

    /// Writes the blended rows `top..until` (the whole grid width) into `out`, each value its
    /// weighted sum over its weight (NaN where no tile wrote), then moves the band down so its
    /// first row is `until`, cleared where it reaches new rows. `out` is sized as
    /// [`TileOutputs`] for a `(until - top) x grid_w` rectangle.
    ///
    /// # Errors
    /// `Tile(OutsideBand)` unless `top < until <= end()` (nothing is written);
    /// `Shape(LengthMismatch)` for outputs of the wrong size.
    pub fn take_rows(&mut self, until: usize, out: &mut TileOutputs<'_>) -> Result<()> {
        if until <= self.top || until > self.end() {
            return Err(TileError::OutsideBand {
                need_start: self.top,
                need_end: until,
                band_start: self.top,
                band_end: self.end(),
            }
            .into());
        }
        let n_rows = until - self.top;
        let rect = Rect {
            x0: 0,
            y0: self.top,
            w: self.grid_w,
            h: n_rows,
        };
        check_outputs(out, &rect, "blended rows")?;
        let plane = self.plane();
        let gw = self.grid_w;
        {
            let (sums, weights) = self
                .memory
                .split_at_mut_checked(BLEND_CHANNELS * plane)
                .ok_or(ShapeError::Overflow)?;
            for y in 0..n_rows {
                for x in 0..gw {
                    let at = y * gw + x;
                    let w = weights.get(at).copied().unwrap_or(0.0);
                    let mut values = [f32::NAN; BLEND_CHANNELS];
                    if w > 0.0 {
                        for (c, v) in values.iter_mut().enumerate() {
                            *v = sums.get(c * plane + at).copied().unwrap_or(f32::NAN) / w;
                        }
                    }
                    write_values(out, gw, x, y, &values);
                }
            }
        }
        // Move the rows still open to the front of every plane; clear what follows.
        let keep = (self.rows - n_rows) * gw;
        for p in self.memory.chunks_exact_mut(plane) {
            p.copy_within(n_rows * gw.., 0);
            if let Some(tail) = p.get_mut(keep..) {
                tail.fill(0.0);
            }
        }
        self.top = until;
        Ok(())
    }

    /// Floats per plane, `rows x grid_w` (fits: `new` took that many times the planes).
    fn plane(&self) -> usize {
        self.rows * self.grid_w
    }
}

/// Checks `out` is sized for the half-res rectangle `rect` (`D_ref` at full resolution).
fn check_outputs(out: &TileOutputs<'_>, rect: &Rect, what: &'static str) -> Result<()> {
    let n = rect.w.checked_mul(rect.h).ok_or(ShapeError::Overflow)?;
    let full = n.checked_mul(4).ok_or(ShapeError::Overflow)?;
    let mismatch = |got: usize, expected: usize| -> Result<()> {
        check_len(what, got, expected).map_err(Error::from)
    };
    mismatch(out.depth_ref.len(), full)?;
    mismatch(out.confidence.len(), n)?;
    for k in 0..STAGES {
        mismatch(out.depth[k].len(), n)?;
        mismatch(out.range[k].len(), n)?;
    }
    Ok(())
}

/// The [`BLEND_CHANNELS`] values of pixel `(x, y)` of outputs `w` pixels wide (sizes checked
/// by the caller; a short slice reads as NaN).
fn tile_values(out: &TileOutputs<'_>, w: usize, x: usize, y: usize, values: &mut [f32]) {
    let at = y * w + x;
    let read = |s: &[f32], i: usize| s.get(i).copied().unwrap_or(f32::NAN);
    let mut slots = values.iter_mut();
    let mut put = |v: f32| {
        if let Some(slot) = slots.next() {
            *slot = v;
        }
    };
    put(read(out.confidence, at));
    for k in 0..STAGES {
        put(read(out.depth[k], at));
    }
    for k in 0..STAGES {
        put(read(out.range[k], at));
    }
    for (a, b) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
        put(read(out.depth_ref, (2 * y + a) * 2 * w + 2 * x + b));
    }
}

/// [`tile_values`]'s inverse: writes pixel `(x, y)`'s values into outputs `w` pixels wide.
fn write_values(out: &mut TileOutputs<'_>, w: usize, x: usize, y: usize, values: &[f32]) {
    let at = y * w + x;
    let mut vals = values.iter().copied();
    let mut write = |s: &mut [f32], i: usize| {
        let v = vals.next().unwrap_or(f32::NAN);
        if let Some(slot) = s.get_mut(i) {
            *slot = v;
        }
    };
    write(out.confidence, at);
    for k in 0..STAGES {
        write(out.depth[k], at);
    }
    for k in 0..STAGES {
        write(out.range[k], at);
    }
    for (a, b) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
        write(out.depth_ref, (2 * y + a) * 2 * w + 2 * x + b);
    }
}
