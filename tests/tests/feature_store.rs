//! `net::feature_store` and `net::tiled::run_tile_on_features` on the golden inputs of every
//! golden set: blocks of any side, in any order, in garbage-filled arenas of their plan fill a
//! store equal to the whole-image FPN; one tile over the whole image on the store is the
//! whole-image `forward`; tiles whose halo covers the image stitch to it core by core; at the
//! default tiles the stitched depth stays within the per-tile path's measured bound of the
//! twin; the tile arena's high-water mark is its plan; bad stores, blocks, views and short
//! arenas are typed errors.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::arena::{Arena, ArenaPlan};
use adr_mvs_kernel::blob::Blob;
use adr_mvs_kernel::error::{Error, ShapeError};
use adr_mvs_kernel::net::feature_store::{
    block_len, block_plan, block_side_for, compute_block, feature_blocks, fill_plan, fill_side_for,
    fill_store, place_block, store_len, view_len,
};
use adr_mvs_kernel::net::fpn::{fpn_features, fpn_plan};
use adr_mvs_kernel::net::tile::{Rect, TileGrid, TileSpec};
use adr_mvs_kernel::net::tiled::{run_tile_on_features, tile_plan_on_features, TileLimits};
use adr_mvs_kernel::net::NetworkWeights;
use adr_mvs_kernel::ops::volume::VolumeFormat;
use adr_mvs_tests::golden::{
    crop, golden_sets, max_abs, whole_forward, GoldenFile, Job, Outs, CASES, TILES_CASE,
};
use adr_mvs_tests::AlignedBuf;

/// The store of `job` filled with blocks of `side`, in row-major order or its reverse, each
/// in a fresh arena of exactly its plan filled with 0xFF (NaN bit patterns).
fn store_with(w: &NetworkWeights<'_>, job: &Job, side: usize, reverse: bool) -> Vec<f32> {
    let config = &w.model.config;
    let sc = job.scene();
    let mut store = vec![f32::NAN; store_len(config, job.views, job.hh, job.ww)];
    let mut blocks: Vec<(usize, Rect)> = (0..job.views)
        .flat_map(|v| feature_blocks(job.ww, job.hh, side).map(move |b| (v, b)))
        .collect();
    if reverse {
        blocks.reverse();
    }
    let plan = block_plan(config, side).bytes();
    for (view, block) in blocks {
        let mut mem = AlignedBuf::new(&vec![0xFF; plan]);
        let mut arena = Arena::new(mem.bytes_mut());
        let mut feats = vec![f32::NAN; block_len(config, block.h, block.w)];
        compute_block(w, &sc, view, &block, &mut arena, &mut feats).unwrap();
        assert!(
            arena.high_water() <= plan,
            "block {block:?} within its plan"
        );
        place_block(
            config,
            &mut store,
            (job.views, job.hh, job.ww),
            view,
            &block,
            &feats,
        )
        .unwrap();
    }
    store
}

/// The whole-image FPN of every view, one after the other, each turned pixel-major
/// `(H / 2, W / 2, F)` as the store documents its layout.
fn whole_features(w: &NetworkWeights<'_>, job: &Job) -> Vec<f32> {
    let config = &w.model.config;
    let one = view_len(config, job.hh, job.ww);
    let fc = config.feature_channels;
    let half = one / fc;
    let plane = 3 * job.hh * job.ww;
    let mut all = vec![0.0; one * job.views];
    let mut channel_first = vec![0.0; one];
    let bytes = fpn_plan(ArenaPlan::new(), w.model.fpn.base, job.hh, job.ww).bytes();
    let mut mem = AlignedBuf::new(&vec![0u8; bytes]);
    for v in 0..job.views {
        fpn_features(
            &w.model.fpn,
            &job.images[v * plane..(v + 1) * plane],
            (job.hh, job.ww),
            &job.stats[v],
            &mut Arena::new(mem.bytes_mut()),
            &mut channel_first,
        )
        .unwrap();
        let view = &mut all[v * one..(v + 1) * one];
        for c in 0..fc {
            for p in 0..half {
                view[p * fc + c] = channel_first[c * half + p];
            }
        }
    }
    all
}

#[test]
fn blocks_of_any_side_and_order_fill_the_store_with_the_whole_image_features() {
    for (stem, _, buf) in golden_sets() {
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = NetworkWeights::bind(&blob).unwrap();
        let g = GoldenFile::load(&format!("{stem}-{TILES_CASE}.safetensors"));
        let job = Job::from_golden(&g);
        let want = whole_features(&w, &job);
        // One block of 16 (margins everywhere), sides that do not divide the image, one block
        // of the whole image and one larger than it; forwards and backwards.
        let whole = job.ww.max(job.hh);
        for side in [16, 48, 80, whole, whole + 16] {
            for reverse in [false, true] {
                let got = store_with(&w, &job, side, reverse);
                // The same operations on the same pixels: equal up to rounding (0 in practice).
                let d = max_abs(&got, &want);
                println!("{stem}: blocks of {side} (reverse {reverse}): max |store - whole| {d:e}");
                assert!(d <= 1e-6, "{stem} side {side}: features differ by {d}");
            }
        }
    }
}

/// The firmware's loop: `fill_store` in one garbage-filled arena takes the largest block its
/// plan allows, stays within that plan and fills the store with the whole-image features.
#[test]
fn fill_store_in_one_arena_gives_the_whole_image_features() {
    for (stem, config, buf) in golden_sets() {
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = NetworkWeights::bind(&blob).unwrap();
        let g = GoldenFile::load(&format!("{stem}-{TILES_CASE}.safetensors"));
        let job = Job::from_golden(&g);
        let want = whole_features(&w, &job);
        for side in [32, 96] {
            let bytes = fill_plan(&config, side).bytes();
            assert_eq!(fill_side_for(&config, bytes, job.ww, job.hh), side);
            let mut mem = AlignedBuf::new(&vec![0xFF; bytes]);
            let mut arena = Arena::new(mem.bytes_mut());
            let mut store = vec![f32::NAN; store_len(&config, job.views, job.hh, job.ww)];
            let used = fill_store(&w, &job.scene(), &mut arena, &mut store).unwrap();
            assert_eq!(used, side);
            // Exact where some block's grown window lies inside the image (the 128-row image
            // clamps every 96-px block's), never above.
            assert!(arena.high_water() <= bytes);
            if side + 64 <= job.hh {
                assert_eq!(
                    arena.high_water(),
                    bytes,
                    "{stem} side {side}: the plan is exact"
                );
            }
            let d = max_abs(&store, &want);
            assert!(d <= 1e-6, "{stem} side {side}: features differ by {d}");
        }
        let small = fill_plan(&config, 16).bytes() - 1;
        let mut mem = AlignedBuf::new(&vec![0u8; small]);
        let mut store = vec![0.0; store_len(&config, job.views, job.hh, job.ww)];
        let e = fill_store(
            &w,
            &job.scene(),
            &mut Arena::new(mem.bytes_mut()),
            &mut store,
        )
        .unwrap_err();
        assert!(matches!(e, Error::ArenaTooSmall { .. }), "{e:?}");
    }
}

/// One tile whose core is the whole half-resolution grid, run on `store` in 0xFF-filled
/// memory of exactly its plan: the plan's bytes and the outputs. Where the window is the
/// planned square, the arena high-water must equal the plan; it never exceeds it.
fn one_tile_over_the_image(w: &NetworkWeights<'_>, job: &Job, store: &[f32]) -> (usize, Outs) {
    let (gw, gh) = (job.ww / 2, job.hh / 2);
    let tile = job.whole_grid_tile();
    let limits = TileLimits::square(gw.max(gh), 0, 0, 0.5);
    let plan = tile_plan_on_features(&w.model.config, &limits, job.views);
    let mut mem = AlignedBuf::new(&vec![0xFF; plan.bytes()]);
    let mut arena = Arena::new(mem.bytes_mut());
    let mut out = Outs::for_core(&tile.core);
    run_tile_on_features(
        w,
        &job.scene(),
        store,
        &tile,
        &limits,
        &mut arena,
        &mut out.tile_view(),
    )
    .unwrap();
    if (tile.window.w, tile.window.h) == (gw.max(gh), gw.max(gh)) {
        assert_eq!(arena.high_water(), plan.bytes(), "the plan is exact");
    }
    assert!(arena.high_water() <= plan.bytes());
    (plan.bytes(), out)
}

/// With f16 U-Net volumes the tile's arena high-water is still exactly the (smaller) plan,
/// over garbage-filled memory, and the depths stay within the rounding of the volumes of the
/// f32 run's.
#[test]
fn f16_volumes_keep_the_tile_plan_exact_and_the_depths() {
    for (stem, _, buf) in golden_sets() {
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w32 = NetworkWeights::bind(&blob).unwrap();
        let mut w16 = NetworkWeights::bind(&blob).unwrap();
        w16.model.config = w16.model.config.with_volumes(VolumeFormat::F16);
        for case in CASES {
            let g = GoldenFile::load(&format!("{stem}-{case}.safetensors"));
            let job = Job::from_golden(&g);
            let store = store_with(&w32, &job, 48, false);
            let runs = [&w32, &w16].map(|w| one_tile_over_the_image(w, &job, &store));
            let (b32, b16) = (runs[0].0, runs[1].0);
            assert!(b16 < b32, "{stem} {case}: f16 plan {b16} B, f32 {b32} B");
            let d = max_abs(&runs[1].1.d_ref, &runs[0].1.d_ref);
            println!(
                "{stem} {case}: D_ref max |f16 - f32| = {d:e} m, arena {b16} B against {b32} B"
            );
            assert!(d > 0.0 && d < 0.05, "{stem} {case}: D_ref differs by {d} m");
        }
    }
}

#[test]
fn one_tile_on_the_store_over_the_whole_image_is_the_whole_forward() {
    for (stem, _, buf) in golden_sets() {
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = NetworkWeights::bind(&blob).unwrap();
        for case in CASES {
            let g = GoldenFile::load(&format!("{stem}-{case}.safetensors"));
            let job = Job::from_golden(&g);
            let whole = whole_forward(&w, &job);

            let store = store_with(&w, &job, 48, false);
            let (_, out) = one_tile_over_the_image(&w, &job, &store);
            let d = max_abs(&out.d_ref, &whole.d_ref);
            println!("{stem} {case}: D_ref max |tile on store - whole| = {d:e} m");
            assert!(d <= 1e-5, "{stem} {case}: D_ref differs by {d} m");
            assert!(max_abs(&out.conf, &whole.conf) <= 1e-6);
            for k in 0..3 {
                assert!(max_abs(&out.depth[k], &whole.depth[k]) <= 1e-5);
                assert!(max_abs(&out.range[k], &whole.range[k]) <= 1e-5);
            }
        }
    }
}

#[test]
fn tiles_on_the_store_whose_halo_covers_the_image_stitch_to_the_whole_result() {
    for (stem, _, buf) in golden_sets() {
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = NetworkWeights::bind(&blob).unwrap();
        let g = GoldenFile::load(&format!("{stem}-whole.safetensors"));
        let job = Job::from_golden(&g);
        let whole = whole_forward(&w, &job);
        let store = store_with(&w, &job, 32, true);
        let (gw, gh) = (job.ww / 2, job.hh / 2);
        let grid = TileGrid::new(job.ww, job.hh, 5, 3, gw).unwrap();
        let limits = TileLimits::square(gw.max(gh), 0, 0, 0.5);
        let plan = tile_plan_on_features(&w.model.config, &limits, job.views);
        let mut mem = AlignedBuf::new(&vec![0xFF; plan.bytes()]);
        let mut covered = vec![0u32; gw * gh];
        // Tiles in reverse order: the store is read-only, so order cannot matter.
        let tiles: Vec<TileSpec> = grid.iter().collect();
        for tile in tiles.iter().rev() {
            let mut arena = Arena::new(mem.bytes_mut());
            let mut out = Outs::for_core(&tile.core);
            run_tile_on_features(
                &w,
                &job.scene(),
                &store,
                tile,
                &limits,
                &mut arena,
                &mut out.tile_view(),
            )
            .unwrap();
            let c = &tile.core;
            for y in c.y0..c.y0 + c.h {
                for x in c.x0..c.x0 + c.w {
                    covered[y * gw + x] += 1;
                }
            }
            let d = max_abs(&out.d_ref, &crop(&whole.d_ref, job.ww, c, 2));
            assert!(d <= 1e-5, "{stem} tile {c:?}: D_ref differs by {d} m");
            assert!(max_abs(&out.conf, &crop(&whole.conf, gw, c, 1)) <= 1e-6);
            for k in 0..3 {
                assert!(max_abs(&out.depth[k], &crop(&whole.depth[k], gw, c, 1)) <= 1e-5);
                assert!(max_abs(&out.range[k], &crop(&whole.range[k], gw, c, 1)) <= 1e-5);
            }
        }
        assert!(covered.iter().all(|&n| n == 1), "every pixel in one core");
    }
}

fn mean_abs(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).abs())
        .sum::<f64>()
        / a.len() as f64
}

/// Tiles of core 48, halo 24 (the host default until 2026-12-20) on the `tiles` case (a 128 x 64 half-resolution
/// grid, wider than a window), stitched from tiles on the store: the stage-3 depth stays
/// within the per-tile path's measured bounds of the twin (`tiled_golden.rs`
/// `seam_bound`; the store's features are the whole image's, so only the U-Net's and NDR's
/// context differs).
#[test]
fn default_tiles_on_the_store_stay_within_the_per_tile_bound_of_the_twin() {
    for (stem, config, buf) in golden_sets() {
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = NetworkWeights::bind(&blob).unwrap();
        let g = GoldenFile::load(&format!("{stem}-{TILES_CASE}.safetensors"));
        let job = Job::from_golden(&g);
        let (gw, gh) = (job.ww / 2, job.hh / 2);
        let store = store_with(&w, &job, 64, false);
        let limits = TileLimits::square(48, 24, 384, 0.5);
        let plan = tile_plan_on_features(&config, &limits, job.views);
        let mut mem = AlignedBuf::new(&vec![0xFF; plan.bytes()]);
        let grid = TileGrid::new(job.ww, job.hh, 48, 48, 24).unwrap();
        let mut depth = vec![f32::NAN; gw * gh];
        for tile in grid.iter() {
            assert!(tile.window.w < gw, "no window is the whole image");
            let mut out = Outs::for_core(&tile.core);
            run_tile_on_features(
                &w,
                &job.scene(),
                &store,
                &tile,
                &limits,
                &mut Arena::new(mem.bytes_mut()),
                &mut out.tile_view(),
            )
            .unwrap();
            let c = tile.core;
            for y in 0..c.h {
                let row = (c.y0 + y) * gw + c.x0;
                depth[row..row + c.w].copy_from_slice(&out.depth[2][y * c.w..][..c.w]);
            }
        }
        let mean = mean_abs(&depth, &g.v("stage3.depth"));
        println!(
            "{stem}: default tiles on the store, stage3.depth mean |tiled - twin| {mean:.4e} m"
        );
        // The per-tile path's bounds at these tiles (tiled_golden.rs seam_bound, mean).
        let bound = if stem.contains("paper") { 0.067 } else { 0.17 };
        assert!(mean <= bound, "{stem}: {mean} m past {bound} m");
    }
}

#[test]
fn bad_stores_blocks_views_and_short_arenas_are_typed_errors() {
    let (stem, _, buf) = golden_sets().into_iter().next().unwrap();
    let blob = Blob::parse(buf.bytes()).unwrap();
    let w = NetworkWeights::bind(&blob).unwrap();
    let config = &w.model.config;
    let g = GoldenFile::load(&format!("{stem}-whole.safetensors"));
    let job = Job::from_golden(&g);
    let sc = job.scene();
    let block = Rect {
        x0: 0,
        y0: 0,
        w: 16,
        h: 16,
    };
    let plan = block_plan(config, 16).bytes();
    let mut mem = AlignedBuf::new(&vec![0u8; plan]);
    let mut feats = vec![0.0; block_len(config, 16, 16)];
    let unsupported = |e: Error| matches!(e, Error::Shape(ShapeError::Unsupported { .. }));
    let mismatch = |e: Error| matches!(e, Error::Shape(ShapeError::LengthMismatch { .. }));
    // A view past the scene, an unaligned block, one leaving the image.
    let mut run = |view: usize, b: Rect, out: &mut [f32]| {
        compute_block(&w, &sc, view, &b, &mut Arena::new(mem.bytes_mut()), out)
    };
    assert!(unsupported(run(job.views, block, &mut feats).unwrap_err()));
    assert!(unsupported(
        run(0, Rect { x0: 8, ..block }, &mut feats).unwrap_err()
    ));
    assert!(unsupported(
        run(
            0,
            Rect {
                x0: job.ww,
                ..block
            },
            &mut feats
        )
        .unwrap_err()
    ));
    assert!(mismatch(run(0, block, &mut feats[1..]).unwrap_err()));
    // An arena one byte short of the plan: refused before any work.
    let mut short = AlignedBuf::new(&vec![0u8; plan - 1]);
    let e = compute_block(
        &w,
        &sc,
        0,
        &block,
        &mut Arena::new(short.bytes_mut()),
        &mut feats,
    )
    .unwrap_err();
    assert!(matches!(e, Error::ArenaTooSmall { .. }), "{e:?}");
    // place_block: a store of the wrong size, a block of the wrong size.
    let dims = (job.views, job.hh, job.ww);
    let mut store = vec![0.0; store_len(config, job.views, job.hh, job.ww)];
    assert!(mismatch(
        place_block(config, &mut store[1..], dims, 0, &block, &feats).unwrap_err()
    ));
    assert!(mismatch(
        place_block(config, &mut store, dims, 0, &block, &feats[1..]).unwrap_err()
    ));
    assert!(unsupported(
        place_block(config, &mut store, dims, job.views, &block, &feats).unwrap_err()
    ));
    // run_tile_on_features: a store of the wrong length, an arena one byte short.
    let (gw, gh) = (job.ww / 2, job.hh / 2);
    let tile = job.whole_grid_tile();
    let limits = TileLimits::square(gw.max(gh), 0, 0, 0.5);
    let plan = tile_plan_on_features(config, &limits, job.views).bytes();
    let mut mem = AlignedBuf::new(&vec![0u8; plan]);
    let mut out = Outs::for_core(&tile.core);
    let e = run_tile_on_features(
        &w,
        &sc,
        &store[1..],
        &tile,
        &limits,
        &mut Arena::new(mem.bytes_mut()),
        &mut out.tile_view(),
    )
    .unwrap_err();
    assert!(mismatch(e));
    let mut short = AlignedBuf::new(&vec![0u8; plan - 1]);
    let e = run_tile_on_features(
        &w,
        &sc,
        &store,
        &tile,
        &limits,
        &mut Arena::new(short.bytes_mut()),
        &mut out.tile_view(),
    )
    .unwrap_err();
    assert!(matches!(e, Error::ArenaTooSmall { .. }), "{e:?}");
    // The block side for an arena: the largest whose plan fits, 0 when none does.
    let side = block_side_for(config, plan, 4096);
    assert!(side >= 16 && block_plan(config, side).bytes() <= plan);
    assert!(block_plan(config, side + 16).bytes() > plan);
    assert_eq!(block_side_for(config, 0, 4096), 0);
    // Blocks cover the image once.
    let mut covered = vec![0u8; job.ww * job.hh];
    for b in feature_blocks(job.ww, job.hh, 48) {
        for y in b.y0..b.y0 + b.h {
            for x in b.x0..b.x0 + b.w {
                covered[y * job.ww + x] += 1;
            }
        }
    }
    assert!(covered.iter().all(|&c| c == 1));
    assert_eq!(feature_blocks(job.ww, job.hh, 0).count(), 0);
}
