//! The host tile driver (`adr_mvs_host_sim::tiling`) on small synthetic scenes with the
//! built-in (provisional) model:
//! - every half-res pixel is written by exactly one tile, the outputs are finite, and 1 and 2
//!   worker threads give identical results;
//! - a core and halo so large that the one tile's window is the whole image give the
//!   whole-image `forward` result (within 1e-5 m);
//! - a tight source budget forces splits and still covers everything; a budget no split can
//!   meet gives the typed `TileTooSmall` error;
//! - arenas kept from another view (`RunMemory`) give the bits of fresh ones;
//! - a missing or corrupt weight blob gives a typed error naming the file.
//!
//! Figures print with `--nocapture`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod support;

use adr_mvs_host_sim::dataset::Dataset;
use adr_mvs_host_sim::seams::seam_stats;
use adr_mvs_host_sim::synth::{write_dataset, SynthConfig};
use adr_mvs_host_sim::tiling::{
    run_scene, run_scene_in, split_core, Features, ModelBlob, RunMemory, SceneData, Stitched,
    TileConfig, Volumes, EMBEDDED_MODEL, MIN_CORE,
};
use adr_mvs_host_sim::SimError;
use adr_mvs_kernel::net::tile::Rect;
use std::path::Path;
use support::TempDir;

/// One synthetic 3-view scene of `width x height`; the middle view's scene data.
fn scene_data(dir: &Path, width: usize, height: usize) -> SceneData {
    let [_, middle] = two_views(dir, width, height);
    middle
}

/// Views 0 and 1 of one synthetic 3-view scene of `width x height`, as scene data.
fn two_views(dir: &Path, width: usize, height: usize) -> [SceneData; 2] {
    let cfg = SynthConfig {
        scenes: 1,
        width,
        height,
        ..SynthConfig::test_preset()
    };
    write_dataset(&cfg, dir, |_| {}).unwrap();
    let ds = Dataset::open(dir, 3).unwrap();
    [0, 1].map(|v| {
        let sample = ds.samples.iter().find(|s| s.reference.view == v).unwrap();
        SceneData::from_sample(sample).unwrap()
    })
}

/// Every output of `a` and `b` to the bit.
fn assert_same_bits(a: &Stitched, b: &Stitched, what: &str) {
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.depth_ref), bits(&b.depth_ref), "{what}: depth_ref");
    assert_eq!(
        bits(&a.confidence),
        bits(&b.confidence),
        "{what}: confidence"
    );
    for k in 0..3 {
        assert_eq!(
            bits(&a.depth[k]),
            bits(&b.depth[k]),
            "{what}: stage {k} depth"
        );
        assert_eq!(
            bits(&a.range[k]),
            bits(&b.range[k]),
            "{what}: stage {k} range"
        );
    }
}

fn run(data: &SceneData, cfg: &TileConfig, threads: usize) -> Stitched {
    let model = ModelBlob::embedded().unwrap();
    let w = model.weights().unwrap();
    let out = run_scene(&w, &data.scene(), cfg, threads, &|_, _| {}).unwrap();
    println!(
        "{}x{} core {} halo {} extra {} whole {}: {:?}",
        data.width, data.height, cfg.core, cfg.halo, cfg.source_extra, cfg.whole_image, out.report
    );
    out
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| f64::from((x - y).abs()))
        .fold(0.0, f64::max)
}

fn assert_covered_and_finite(out: &Stitched) {
    assert!(out.coverage.iter().all(|&c| c == 1), "coverage not all 1");
    let n = (out.width / 2) * (out.height / 2);
    assert_eq!(out.depth_ref.len(), out.width * out.height);
    assert_eq!(out.confidence.len(), n);
    let all = out
        .depth_ref
        .iter()
        .chain(&out.confidence)
        .chain(out.depth.iter().flatten())
        .chain(out.range.iter().flatten());
    assert!(all.clone().all(|v| v.is_finite()), "non-finite output");
    assert!(out.depth_ref.iter().all(|&d| d > 0.0), "non-positive depth");
}

const SMALL: TileConfig = TileConfig {
    core: 16,
    halo: 8,
    source_extra: 64,
    depth_margin: 0.5,
    overlap: 4,
    whole_image: false,
    features: Features::Shared,
    volumes: Volumes::F32,
};

#[test]
fn tiles_cover_every_pixel_once_and_threads_do_not_change_the_result() {
    let dir = TempDir::new("threads");
    let data = scene_data(&dir.0, 96, 64);
    let one = run(&data, &SMALL, 1);
    let two = run(&data, &SMALL, 2);
    assert_covered_and_finite(&one);
    assert_covered_and_finite(&two);
    // 48 x 32 half-res grid, cores of 16: 3 x 2 tiles.
    assert_eq!(one.report.tiles, 6 + 3 * one.report.tiles_split);
    assert_eq!(two.report.threads, 2);
    assert_eq!(one.report.arena_bytes, two.report.arena_bytes);
    // Tiles are independent and run the same code on the same inputs, so the stitched result
    // is bit for bit the same whatever thread ran which tile.
    assert_eq!(max_abs_diff(&one.depth_ref, &two.depth_ref), 0.0);
    assert_eq!(max_abs_diff(&one.confidence, &two.confidence), 0.0);
    for k in 0..3 {
        assert_eq!(max_abs_diff(&one.depth[k], &two.depth[k]), 0.0);
        assert_eq!(max_abs_diff(&one.range[k], &two.range[k]), 0.0);
    }
}

#[test]
fn arenas_kept_from_another_view_give_the_bits_of_fresh_ones() {
    let dir = TempDir::new("reuse");
    let [first, second] = two_views(&dir.0, 96, 64);
    let small_dir = TempDir::new("reuse-small");
    let smaller = scene_data(&small_dir.0, 64, 32);
    let model = ModelBlob::embedded().unwrap();
    let w = model.weights().unwrap();
    let whole = TileConfig {
        whole_image: true,
        ..SMALL
    };
    let per_tile_f16 = TileConfig {
        features: Features::PerTile,
        volumes: Volumes::F16,
        ..SMALL
    };
    for (cfg, name) in [
        (SMALL, "tiled"),
        (per_tile_f16, "per-tile, f16"),
        (whole, "whole image"),
    ] {
        let mut memory = RunMemory::default();
        let fresh = run_scene(&w, &second.scene(), &cfg, 2, &|_, _| {}).unwrap();
        // The first view leaves its volumes in the arenas; the second runs on top of them.
        run_scene_in(&mut memory, &w, &first.scene(), &cfg, 2, &|_, _| {}).unwrap();
        let held = memory.bytes();
        assert!(held > 0, "{name}: no arena kept");
        let reused = run_scene_in(&mut memory, &w, &second.scene(), &cfg, 2, &|_, _| {}).unwrap();
        assert_eq!(memory.bytes(), held, "{name}: same-size view reallocated");
        assert_same_bits(&fresh, &reused, name);
        // A smaller image fits in what is held and still gives a fresh run's bits.
        let small_fresh = run_scene(&w, &smaller.scene(), &cfg, 2, &|_, _| {}).unwrap();
        let small_reused =
            run_scene_in(&mut memory, &w, &smaller.scene(), &cfg, 2, &|_, _| {}).unwrap();
        assert_same_bits(&small_fresh, &small_reused, name);
    }
}

#[test]
fn blending_lowers_the_depth_steps_at_tile_borders() {
    let dir = TempDir::new("blend");
    let data = scene_data(&dir.0, 128, 96);
    let cut = TileConfig {
        overlap: 0,
        ..SMALL
    };
    let hard = run(&data, &cut, 2);
    let blended = run(&data, &SMALL, 2);
    assert_covered_and_finite(&blended);
    // Same cores either way; only the outputs past them differ.
    assert_eq!(
        hard.core_grid().cores.len(),
        blended.core_grid().cores.len()
    );
    let step = |s: &Stitched| {
        seam_stats(
            &s.depth_ref,
            s.width,
            s.height,
            &s.core_grid(),
            Path::new("<test>"),
        )
        .unwrap()
    };
    let (h, b) = (step(&hard), step(&blended));
    println!(
        "border / interior step: hard cut {:.4} / {:.4} m ({:.3}), blended {:.4} / {:.4} m ({:.3})",
        h.border_step_m(),
        h.interior_step_m(),
        h.ratio(),
        b.border_step_m(),
        b.interior_step_m(),
        b.ratio()
    );
    assert!(
        b.ratio() < h.ratio(),
        "blended seam ratio {} not below the hard cut's {}",
        b.ratio(),
        h.ratio()
    );
    // Inside a core, away from every overlap, the blend leaves each tile's value as it was.
    let gw = hard.width / 2;
    let (x, y) = (SMALL.core + SMALL.core / 2, SMALL.core / 2);
    assert_eq!(hard.depth[2][y * gw + x], blended.depth[2][y * gw + x]);
}

#[test]
fn one_tile_covering_the_image_equals_the_whole_image_forward() {
    let dir = TempDir::new("whole");
    let data = scene_data(&dir.0, 96, 64);
    // Either volume format, the same in both runs.
    for volumes in [Volumes::F32, Volumes::F16] {
        let whole = run(
            &data,
            &TileConfig {
                volumes,
                ..TileConfig::whole()
            },
            1,
        );
        assert_covered_and_finite(&whole);
        // Core = the whole 48 x 32 grid; sources may be the whole image.
        let big = TileConfig {
            core: 48,
            halo: 16,
            source_extra: 1024,
            depth_margin: 4.0,
            overlap: 8,
            whole_image: false,
            features: Features::Shared,
            volumes,
        };
        let tiled = run(&data, &big, 2);
        assert_covered_and_finite(&tiled);
        assert_eq!(tiled.report.tiles, 1);
        let d = max_abs_diff(&tiled.depth_ref, &whole.depth_ref);
        println!("{volumes:?}: one tile vs whole image: max |d D_ref| = {d:.3e} m");
        assert!(d <= 1e-5, "{volumes:?}: D_ref differs by {d} m");
        for k in 0..3 {
            let d = max_abs_diff(&tiled.depth[k], &whole.depth[k]);
            assert!(
                d <= 1e-5,
                "{volumes:?}: stage {} depth differs by {d} m",
                k + 1
            );
        }
        assert!(max_abs_diff(&tiled.confidence, &whole.confidence) <= 1e-5);
    }
}

#[test]
fn a_tight_source_budget_splits_tiles_and_still_covers_everything() {
    let dir = TempDir::new("split");
    let data = scene_data(&dir.0, 256, 64);
    // Window 64 px, sources at most 112 px wide: a 32-core tile's footprint (64 px + 2 x 32
    // px feature margin + parallax) does not fit, its 16-core quarters do.
    let tight = TileConfig {
        core: 32,
        halo: 0,
        source_extra: 48,
        depth_margin: 0.0,
        overlap: 0,
        whole_image: false,
        // Only tiles that run the FPN on their own source windows have a footprint to split.
        features: Features::PerTile,
        volumes: Volumes::F32,
    };
    let out = run(&data, &tight, 2);
    assert!(out.report.tiles_split > 0, "{:?}", out.report);
    assert_covered_and_finite(&out);
    assert_eq!(out.report.tiles, 4 + 3 * out.report.tiles_split);
}

#[test]
fn a_budget_no_split_can_meet_is_a_typed_error() {
    let dir = TempDir::new("toosmall");
    let data = scene_data(&dir.0, 128, 64);
    // Sources no larger than the 32 px window: the 2 x 32 px feature margin alone exceeds it.
    let hopeless = TileConfig {
        core: 16,
        halo: 0,
        source_extra: 0,
        depth_margin: 0.0,
        overlap: 0,
        whole_image: false,
        // Only tiles that run the FPN on their own source windows have a footprint to split.
        features: Features::PerTile,
        volumes: Volumes::F32,
    };
    let model = ModelBlob::embedded().unwrap();
    let w = model.weights().unwrap();
    let err = run_scene(&w, &data.scene(), &hopeless, 2, &|_, _| {}).unwrap_err();
    println!("{err}");
    match err {
        SimError::TileTooSmall { core, .. } => {
            assert!(core.2 < 2 * MIN_CORE && core.3 < 2 * MIN_CORE)
        }
        other => panic!("expected TileTooSmall, got {other:?}"),
    }
}

#[test]
fn split_core_halves_long_axes_and_stops_at_the_minimum() {
    let four = split_core(&Rect {
        x0: 10,
        y0: 4,
        w: 33,
        h: 16,
    })
    .unwrap();
    assert_eq!(four.len(), 4);
    let area: usize = four.iter().map(|r| r.w * r.h).sum();
    assert_eq!(area, 33 * 16);
    assert_eq!(
        (four[0].x0, four[0].w, four[1].x0, four[1].w),
        (10, 16, 26, 17)
    );
    let two = split_core(&Rect {
        x0: 0,
        y0: 0,
        w: 40,
        h: 9,
    })
    .unwrap();
    assert_eq!(
        two,
        vec![
            Rect {
                x0: 0,
                y0: 0,
                w: 20,
                h: 9
            },
            Rect {
                x0: 20,
                y0: 0,
                w: 20,
                h: 9
            }
        ]
    );
    let tall = split_core(&Rect {
        x0: 0,
        y0: 8,
        w: 12,
        h: 30,
    })
    .unwrap();
    assert_eq!(tall.len(), 2);
    assert_eq!((tall[1].y0, tall[1].h), (23, 15));
    assert!(split_core(&Rect {
        x0: 0,
        y0: 0,
        w: 15,
        h: 15
    })
    .is_none());
}

#[test]
fn missing_and_corrupt_weight_files_are_typed_errors_naming_the_file() {
    let dir = TempDir::new("weights");
    let missing = dir.0.join("nope.blob");
    let err = ModelBlob::read(&missing).unwrap_err();
    assert!(
        matches!(err, SimError::Missing { ref path, .. } if path == &missing),
        "{err:?}"
    );
    assert!(err.to_string().contains("nope.blob"));

    let garbage = dir.0.join("garbage.blob");
    std::fs::write(&garbage, b"this is not a weight blob at all, just text").unwrap();
    let err = ModelBlob::read(&garbage).unwrap_err();
    println!("{err}");
    assert!(
        matches!(err, SimError::Weights { ref path, .. } if path == &garbage),
        "{err:?}"
    );
    assert!(err.to_string().contains("garbage.blob"));

    // A real blob cut short: the header's total length no longer matches.
    let cut = dir.0.join("cut.blob");
    std::fs::write(&cut, &EMBEDDED_MODEL[..EMBEDDED_MODEL.len() / 2]).unwrap();
    let err = ModelBlob::read(&cut).unwrap_err();
    println!("{err}");
    assert!(
        matches!(err, SimError::Weights { ref path, .. } if path == &cut),
        "{err:?}"
    );

    // The intact blob read from a file binds.
    let good = dir.0.join("good.blob");
    std::fs::write(&good, EMBEDDED_MODEL).unwrap();
    assert_eq!(ModelBlob::read(&good).unwrap().len(), EMBEDDED_MODEL.len());
}
