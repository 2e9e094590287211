//! Blending overlapping tile outputs (`net::blend`): the weights are a partition of unity on
//! a regular grid, a blended field has no steps at core borders, a rolling band of the
//! firmware's height gives the bits of a whole-grid band in garbage-filled memory, any tile
//! order gives the same values, and every misuse is a typed error.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use adr_mvs_kernel::error::{Error, ShapeError, TileError};
use adr_mvs_kernel::net::blend::{blend_weight, BlendBand, BLEND_CHANNELS};
use adr_mvs_kernel::net::tile::{Rect, TileGrid, TileSpec};
use adr_mvs_kernel::net::tiled::TileOutputs;
use common::Rng;

/// Owned outputs for a half-res rectangle `w x h` (D_ref at full resolution).
#[derive(Clone)]
struct Owned {
    depth_ref: Vec<f32>,
    confidence: Vec<f32>,
    depth: [Vec<f32>; 3],
    range: [Vec<f32>; 3],
}

impl Owned {
    fn filled(w: usize, h: usize, v: f32) -> Self {
        let n = w * h;
        Owned {
            depth_ref: vec![v; 4 * n],
            confidence: vec![v; n],
            depth: std::array::from_fn(|_| vec![v; n]),
            range: std::array::from_fn(|_| vec![v; n]),
        }
    }

    /// Copies `rows` (whole grid rows, as `take_rows` writes them) into these whole-grid
    /// maps from half-res pixel `at` on.
    fn put_rows(&mut self, rows: &Owned, at: usize) {
        let n = rows.confidence.len();
        self.confidence[at..at + n].copy_from_slice(&rows.confidence);
        for k in 0..3 {
            self.depth[k][at..at + n].copy_from_slice(&rows.depth[k]);
            self.range[k][at..at + n].copy_from_slice(&rows.range[k]);
        }
        self.depth_ref[4 * at..4 * (at + n)].copy_from_slice(&rows.depth_ref);
    }

    fn outputs(&mut self) -> TileOutputs<'_> {
        let [d1, d2, d3] = &mut self.depth;
        let [r1, r2, r3] = &mut self.range;
        TileOutputs {
            depth_ref: &mut self.depth_ref,
            confidence: &mut self.confidence,
            depth: [d1, d2, d3],
            range: [r1, r2, r3],
        }
    }

    /// All values, channel by channel.
    fn all(&self) -> Vec<f32> {
        let mut v = self.confidence.clone();
        for k in 0..3 {
            v.extend(&self.depth[k]);
        }
        for k in 0..3 {
            v.extend(&self.range[k]);
        }
        v.extend(&self.depth_ref);
        v
    }
}

/// Outputs of `tile` from a field: channel `c`'s value at half-res `(x, y)` is `f(c, x, y)`
/// (D_ref's four sub-pixels read channels 7-10 at their half-res pixel).
fn from_field(tile: &TileSpec, f: &dyn Fn(usize, usize, usize) -> f32) -> Owned {
    let o = tile.output;
    let mut out = Owned::filled(o.w, o.h, 0.0);
    for y in 0..o.h {
        for x in 0..o.w {
            let (gx, gy) = (o.x0 + x, o.y0 + y);
            let at = y * o.w + x;
            out.confidence[at] = f(0, gx, gy);
            for k in 0..3 {
                out.depth[k][at] = f(1 + k, gx, gy);
                out.range[k][at] = f(4 + k, gx, gy);
            }
            for (s, (a, b)) in [(0, 0), (0, 1), (1, 0), (1, 1)].into_iter().enumerate() {
                out.depth_ref[(2 * y + a) * 2 * o.w + 2 * x + b] = f(7 + s, gx, gy);
            }
        }
    }
    out
}

/// Blends `tiles` (outputs from `outputs`) over a `gw x gh` grid in one whole-grid band, in
/// the order given, into memory pre-filled with `garbage`.
fn blend_whole(
    tiles: &[TileSpec],
    outputs: &dyn Fn(&TileSpec) -> Owned,
    (gw, gh): (usize, usize),
    garbage: f32,
) -> Owned {
    let mut memory = vec![garbage; BlendBand::elems(gw, gh) + 5];
    let mut band = BlendBand::new(&mut memory, gw, gh, gh).unwrap();
    for t in tiles {
        let mut o = outputs(t);
        band.add(t, &o.outputs()).unwrap();
    }
    let mut out = Owned::filled(gw, gh, -1.0);
    band.take_rows(gh, &mut out.outputs()).unwrap();
    out
}

fn grids() -> Vec<(TileGrid, usize)> {
    // (image w, h full-res; core w, h; halo; overlap)
    let cases = [
        (192usize, 128usize, 24usize, 16usize, 12usize, 6usize),
        (160, 96, 16, 16, 8, 8),
        (144, 80, 20, 12, 5, 3),
        (96, 64, 48, 32, 4, 0),
        (64, 48, 7, 5, 3, 2),
    ];
    cases
        .iter()
        .map(|&(w, h, cw, ch, halo, overlap)| {
            let g = TileGrid::new(w, h, cw, ch, halo)
                .unwrap()
                .with_overlap(overlap)
                .unwrap();
            (g, overlap)
        })
        .collect()
}

#[test]
fn weights_sum_to_one_and_hold_each_core() {
    for (grid, overlap) in grids() {
        let (gw, gh) = grid.grid_size();
        let tiles: Vec<TileSpec> = grid.iter().collect();
        for y in 0..gh {
            for x in 0..gw {
                let sum: f32 = tiles.iter().map(|t| blend_weight(t, x, y)).sum();
                assert!((sum - 1.0).abs() < 1e-5, "({x}, {y}) sum {sum}");
            }
        }
        for t in &tiles {
            let (c, o) = (t.core, t.output);
            // The output is the core grown by the overlap, clamped to the grid.
            assert_eq!(o.x0, c.x0.saturating_sub(overlap));
            assert_eq!(o.x0 + o.w, (c.x0 + c.w + overlap).min(gw));
            assert_eq!(o.y0, c.y0.saturating_sub(overlap));
            assert_eq!(o.y0 + o.h, (c.y0 + c.h + overlap).min(gh));
            assert!(t.window.x0 + t.crop.x0 == o.x0 && t.window.y0 + t.crop.y0 == o.y0);
            assert_eq!((t.crop.w, t.crop.h), (o.w, o.h));
            for y in c.y0..c.y0 + c.h {
                for x in c.x0..c.x0 + c.w {
                    assert!(blend_weight(t, x, y) >= 0.25, "core pixel weight");
                }
            }
            // Zero outside the output.
            if o.x0 > 0 {
                assert_eq!(blend_weight(t, o.x0 - 1, c.y0), 0.0);
            }
        }
    }
}

#[test]
fn blends_a_constant_to_itself_and_leaves_no_steps() {
    for (grid, overlap) in grids() {
        let dims = grid.grid_size();
        let tiles: Vec<TileSpec> = grid.iter().collect();
        let out = blend_whole(&tiles, &|t| from_field(t, &|_, _, _| 2.5), dims, f32::NAN);
        assert!(out.all().iter().all(|v| (v - 2.5).abs() < 1e-5));
        // Each tile reports its own constant (its index): the blend must change by at most
        // the largest difference between neighbouring tiles over the ramp's 2 o pixels.
        let index = |t: &TileSpec| {
            tiles
                .iter()
                .position(|u| u.core == t.core)
                .map_or(f32::NAN, |i| i as f32)
        };
        let out = blend_whole(&tiles, &|t| from_field(t, &|_, _, _| index(t)), dims, 7.0);
        let (gw, gh) = dims;
        let (cols, _) = grid.dims();
        let max_jump = cols as f32; // tile indices differ by at most `cols` between neighbours
        let bound = if overlap == 0 {
            max_jump
        } else {
            max_jump / (2 * overlap) as f32 + 1e-4
        };
        for y in 0..gh {
            for x in 1..gw {
                let d = (out.confidence[y * gw + x] - out.confidence[y * gw + x - 1]).abs();
                assert!(d <= bound, "step {d} at ({x}, {y}), bound {bound}");
            }
        }
        for y in 1..gh {
            for x in 0..gw {
                let d = (out.depth[2][y * gw + x] - out.depth[2][(y - 1) * gw + x]).abs();
                assert!(d <= bound, "step {d} at ({x}, {y}), bound {bound}");
            }
        }
    }
}

#[test]
fn no_overlap_copies_each_core() {
    let grid = TileGrid::new(96, 64, 20, 12, 4).unwrap();
    let dims = grid.grid_size();
    let tiles: Vec<TileSpec> = grid.iter().collect();
    let field = |c: usize, x: usize, y: usize| (c * 1000 + y * 97 + x) as f32 * 0.01;
    let out = blend_whole(&tiles, &|t| from_field(t, &field), dims, 1e30);
    let (gw, gh) = dims;
    for y in 0..gh {
        for x in 0..gw {
            assert_eq!(out.confidence[y * gw + x], field(0, x, y));
            assert_eq!(out.range[1][y * gw + x], field(5, x, y));
            assert_eq!(out.depth_ref[(2 * y + 1) * 2 * gw + 2 * x], field(9, x, y));
        }
    }
}

/// A field that differs from tile to tile, as real tiles' halos do.
fn tile_field(t: &TileSpec) -> Owned {
    let seed = (t.core.x0 * 31 + t.core.y0 * 7) as f32;
    from_field(t, &move |c, x, y| {
        ((x as f32 * 0.37 + y as f32 * 0.11 + c as f32) + seed).sin() * 10.0 + 20.0
    })
}

#[test]
fn rolling_band_matches_whole_band_bit_for_bit() {
    for (grid, _) in grids() {
        let (gw, gh) = grid.grid_size();
        let (cols, rows) = grid.dims();
        let tiles: Vec<TileSpec> = grid.iter().collect();
        let whole = blend_whole(&tiles, &tile_field, (gw, gh), f32::NAN);
        // The firmware's loop: a band of `band_rows`, garbage in its memory, rows taken after
        // every row of tiles.
        let band_rows = grid.band_rows();
        let mut memory = vec![f32::NAN; BlendBand::elems(gw, band_rows)];
        memory.iter_mut().enumerate().for_each(|(i, v)| {
            if i % 3 == 0 {
                *v = 1e30;
            }
        });
        let mut band = BlendBand::new(&mut memory, gw, gh, band_rows).unwrap();
        let mut rolled = Owned::filled(gw, gh, -1.0);
        for r in 0..rows {
            for c in 0..cols {
                let t = tiles[r * cols + c];
                let mut o = tile_field(&t);
                band.add(&t, &o.outputs()).unwrap();
            }
            let (top, until) = (band.top(), grid.rows_final_after(r));
            let mut chunk = Owned::filled(gw, until - top, -1.0);
            band.take_rows(until, &mut chunk.outputs()).unwrap();
            rolled.put_rows(&chunk, top * gw);
        }
        assert_eq!(band.top(), gh);
        // The same additions in the same order: the same bits.
        let (a, b) = (whole.all(), rolled.all());
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
        assert!(a.iter().all(|v| v.is_finite()));
    }
}

#[test]
fn any_tile_order_gives_the_same_values() {
    let mut rng = Rng::new(11);
    for (grid, _) in grids() {
        let dims = grid.grid_size();
        let tiles: Vec<TileSpec> = grid.iter().collect();
        let reference = blend_whole(&tiles, &tile_field, dims, 0.0).all();
        for _ in 0..3 {
            let mut shuffled = tiles.clone();
            for i in (1..shuffled.len()).rev() {
                let j = rng.below(i + 1);
                shuffled.swap(i, j);
            }
            let got = blend_whole(&shuffled, &tile_field, dims, f32::NAN).all();
            for (a, b) in reference.iter().zip(&got) {
                assert!((a - b).abs() <= 1e-5 * a.abs().max(1.0), "{a} vs {b}");
            }
        }
    }
}

#[test]
fn split_tiles_blend_with_their_neighbours() {
    // One tile of a regular grid replaced by its four quarters (as the host driver splits a
    // tile whose footprint is too large): the weights no longer sum to 1 there, and the
    // band's division still returns a constant field unchanged.
    let (gw, gh) = (96usize, 64usize);
    let grid = TileGrid::new(2 * gw, 2 * gh, 32, 32, 8)
        .unwrap()
        .with_overlap(6)
        .unwrap();
    let mut tiles: Vec<TileSpec> = grid.iter().collect();
    let big = tiles.remove(1);
    for (dx, dy) in [(0, 0), (16, 0), (0, 16), (16, 16)] {
        let core = Rect {
            x0: big.core.x0 + dx,
            y0: big.core.y0 + dy,
            w: 16,
            h: 16,
        };
        tiles.push(TileSpec::with_overlap(core, gw, gh, 8, 6).unwrap());
    }
    let out = blend_whole(&tiles, &|t| from_field(t, &|_, _, _| -3.0), (gw, gh), 5.0);
    assert!(out.all().iter().all(|v| (v + 3.0).abs() < 1e-5));
}

#[test]
fn non_finite_contributions_show_and_uncovered_pixels_are_nan() {
    let grid = TileGrid::new(64, 32, 8, 8, 4)
        .unwrap()
        .with_overlap(2)
        .unwrap();
    let (gw, gh) = grid.grid_size();
    let tiles: Vec<TileSpec> = grid.iter().collect();
    // Tile 0 reports NaN: its output (and only its output) is non-finite.
    let out = blend_whole(
        &tiles,
        &|t| {
            from_field(t, &|_, _, _| {
                if t.core.x0 == 0 && t.core.y0 == 0 {
                    f32::NAN
                } else {
                    1.0
                }
            })
        },
        (gw, gh),
        0.0,
    );
    let o = tiles[0].output;
    for y in 0..gh {
        for x in 0..gw {
            let v = out.confidence[y * gw + x];
            assert_eq!(o.contains(x, y), v.is_nan(), "({x}, {y}) = {v}");
        }
    }
    // Tiles never added leave NaN.
    let some = &tiles[..2];
    let out = blend_whole(some, &tile_field, (gw, gh), 0.0);
    assert!(out.confidence[(gh - 1) * gw + gw - 1].is_nan());
    assert!(out.confidence[0].is_finite());
}

#[test]
fn misuse_is_a_typed_error() {
    let grid = TileGrid::new(64, 64, 8, 8, 4)
        .unwrap()
        .with_overlap(4)
        .unwrap();
    let (gw, gh) = grid.grid_size();
    assert!(matches!(
        TileGrid::new(64, 64, 8, 8, 4).unwrap().with_overlap(5),
        Err(Error::Tile(TileError::OverlapExceedsHalo {
            overlap: 5,
            halo: 4
        }))
    ));
    let core = Rect {
        x0: 8,
        y0: 8,
        w: 8,
        h: 8,
    };
    assert!(matches!(
        TileSpec::with_overlap(core, gw, gh, 2, 3),
        Err(Error::Tile(TileError::OverlapExceedsHalo { .. }))
    ));
    let mut small = vec![0.0; BlendBand::elems(gw, 4) - 1];
    assert!(matches!(
        BlendBand::new(&mut small, gw, gh, 4),
        Err(Error::Shape(ShapeError::ScratchTooSmall { .. }))
    ));
    let mut memory = vec![0.0; BlendBand::elems(gw, grid.band_rows())];
    assert!(matches!(
        BlendBand::new(&mut memory, gw, gh, 0),
        Err(Error::Tile(TileError::ZeroSize { .. }))
    ));
    assert!(matches!(
        BlendBand::new(&mut memory, gw, gh, gh + 1),
        Err(Error::Shape(ShapeError::Unsupported { .. }))
    ));
    let mut band = BlendBand::new(&mut memory, gw, gh, grid.band_rows()).unwrap();
    assert_eq!(grid.band_rows(), 16);
    // A tile of the third row lies below a band that starts at row 0.
    let low = grid.tile(2 * 4).unwrap();
    let mut o = tile_field(&low);
    assert!(matches!(
        band.add(&low, &o.outputs()),
        Err(Error::Tile(TileError::OutsideBand {
            band_start: 0,
            band_end: 16,
            ..
        }))
    ));
    // Outputs of the wrong size.
    let first = grid.tile(0).unwrap();
    let mut wrong = Owned::filled(first.core.w, first.core.h, 1.0);
    assert!(matches!(
        band.add(&first, &wrong.outputs()),
        Err(Error::Shape(ShapeError::LengthMismatch { .. }))
    ));
    // Taking rows: none, past the band, or into outputs of the wrong size.
    let mut rows = Owned::filled(gw, 4, 0.0);
    assert!(matches!(
        band.take_rows(0, &mut rows.outputs()),
        Err(Error::Tile(TileError::OutsideBand { .. }))
    ));
    assert!(matches!(
        band.take_rows(17, &mut rows.outputs()),
        Err(Error::Tile(TileError::OutsideBand { .. }))
    ));
    assert!(matches!(
        band.take_rows(5, &mut rows.outputs()),
        Err(Error::Shape(ShapeError::LengthMismatch { .. }))
    ));
    band.take_rows(4, &mut rows.outputs()).unwrap();
    assert_eq!(band.top(), 4);
    // Now the first tile's output (rows 0..12) starts above the band.
    let mut o = tile_field(&first);
    assert!(matches!(
        band.add(&first, &o.outputs()),
        Err(Error::Tile(TileError::OutsideBand { band_start: 4, .. }))
    ));
    assert_eq!(rows.all().len(), BLEND_CHANNELS * gw * 4);
}

#[test]
fn a_band_resumed_after_every_call_matches_one_kept_alive() {
    for (grid, _) in grids() {
        let (gw, gh) = grid.grid_size();
        let (cols, rows) = grid.dims();
        let tiles: Vec<TileSpec> = grid.iter().collect();
        let whole = blend_whole(&tiles, &tile_field, (gw, gh), f32::NAN);
        let band_rows = grid.band_rows();
        let mut memory = vec![f32::NAN; BlendBand::elems(gw, band_rows)];
        let mut top = BlendBand::new(&mut memory, gw, gh, band_rows)
            .unwrap()
            .top();
        let mut rolled = Owned::filled(gw, gh, -1.0);
        for r in 0..rows {
            for c in 0..cols {
                let t = tiles[r * cols + c];
                let mut o = tile_field(&t);
                // A fresh borrow for every call, as the C API makes one.
                let mut band = BlendBand::resume(&mut memory, gw, gh, band_rows, top).unwrap();
                band.add(&t, &o.outputs()).unwrap();
            }
            let until = grid.rows_final_after(r);
            let mut chunk = Owned::filled(gw, until - top, -1.0);
            let mut band = BlendBand::resume(&mut memory, gw, gh, band_rows, top).unwrap();
            band.take_rows(until, &mut chunk.outputs()).unwrap();
            rolled.put_rows(&chunk, top * gw);
            top = band.top();
        }
        assert_eq!(top, gh);
        let (a, b) = (whole.all(), rolled.all());
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    }
    // Misuse: past the grid, a zero band, too little memory.
    let mut memory = vec![0.0; BlendBand::elems(8, 4)];
    assert!(matches!(
        BlendBand::resume(&mut memory, 8, 8, 4, 8),
        Err(Error::Tile(TileError::OutsideBand { .. }))
    ));
    assert!(BlendBand::resume(&mut memory, 8, 8, 0, 0).is_err());
    assert!(BlendBand::resume(&mut memory, 9, 8, 4, 0).is_err());
}
