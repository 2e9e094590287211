//! `net::tiled` on the golden inputs of every golden set (seeded `paper` and trained `edge`):
//! one tile over the whole image is the whole-image `forward`; a grid of tiles whose halo
//! reaches the whole image stitches to the whole-image result core by core; at a small halo
//! each tile's window is the documented one and its outputs are `forward` run on that window
//! cut out of the images; stitched tiles stay within a measured bound of the twin's
//! whole-image depth at the default and a small halo; an arena of exactly `tile_plan` bytes
//! runs every tile; source windows are aligned, inside the image and contain the candidate
//! footprint; the FPN in row strips equals the FPN of the copied window.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::arena::{Arena, ArenaPlan};
use adr_mvs_kernel::blob::Blob;
use adr_mvs_kernel::error::{Error, ShapeError};
use adr_mvs_kernel::geometry::DepthRange;
use adr_mvs_kernel::net::forward::{forward, forward_plan_windows, ForwardJob, ViewImage};
use adr_mvs_kernel::net::fpn::{
    feature_len, fpn_features, fpn_plan, fpn_window_features, fpn_window_plan, ImageStats,
    ImageWindow,
};
use adr_mvs_kernel::net::tile::{
    source_window, Rect, TileGrid, TileSpec, WindowBudget, WINDOW_ALIGN,
};
use adr_mvs_kernel::net::tiled::{
    run_tile, source_windows, tile_plan, TileLimits, EMPTY_SOURCE, FEATURE_MARGIN_PX, SOURCE_ALIGN,
};
use adr_mvs_kernel::net::NetworkWeights;
use adr_mvs_tests::golden::{
    crop, golden_sets, max_abs, whole_forward, GoldenFile, Job, Outs, CASES, SEEDED_STEM,
    TILES_CASE, TRAINED_STEM,
};
use adr_mvs_tests::AlignedBuf;

const STEM: &str = SEEDED_STEM;

#[test]
fn one_tile_over_the_whole_image_is_the_whole_forward() {
    for (stem, _, buf) in golden_sets() {
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = NetworkWeights::bind(&blob).unwrap();
        for case in CASES {
            let g = GoldenFile::load(&format!("{stem}-{case}.safetensors"));
            let job = Job::from_golden(&g);
            let whole = whole_forward(&w, &job);
            let tile = job.whole_grid_tile();
            let limits = TileLimits {
                window_w: job.ww,
                window_h: job.hh,
                source: WindowBudget {
                    max_w: job.ww,
                    max_h: job.hh,
                },
                depth_margin: 0.5,
            };
            let plan = tile_plan(&w.model.config, &limits, job.views);
            let mut mem = AlignedBuf::new(&vec![0u8; plan.bytes()]);
            let mut arena = Arena::new(mem.bytes_mut());
            let mut out = Outs::for_core(&tile.core);
            let windows = run_tile(
                &w,
                &job.scene(),
                &tile,
                &limits,
                &mut arena,
                &mut out.tile_view(),
            )
            .unwrap();
            assert!(arena.high_water() <= plan.bytes());
            let d = max_abs(&out.d_ref, &whole.d_ref);
            println!("{stem} {case}: windows {windows:?}, D_ref max |tile - whole| = {d:e} m");
            // The same windows and the same operations: equal up to rounding (it is 0 here).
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
fn tiles_whose_halo_covers_the_image_stitch_to_the_whole_result() {
    for (stem, _, buf) in golden_sets() {
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = NetworkWeights::bind(&blob).unwrap();
        let g = GoldenFile::load(&format!("{stem}-whole.safetensors"));
        let job = Job::from_golden(&g);
        let whole = whole_forward(&w, &job);
        let (gw, gh) = (job.ww / 2, job.hh / 2);
        // Cores of 5 x 3 half-res pixels (ragged at the edges); a halo of the whole grid makes
        // every window the whole image, so each core must be the whole result's crop.
        let grid = TileGrid::new(job.ww, job.hh, 5, 3, gw).unwrap();
        let limits = image_limits(&job);
        let plan = tile_plan(&w.model.config, &limits, job.views);
        let mut mem = AlignedBuf::new(&vec![0u8; plan.bytes()]);
        let mut covered = vec![0u32; gw * gh];
        let sc = job.scene();
        for tile in grid.iter() {
            let mut arena = Arena::new(mem.bytes_mut());
            let mut out = Outs::for_core(&tile.core);
            run_tile(&w, &sc, &tile, &limits, &mut arena, &mut out.tile_view()).unwrap();
            let c = &tile.core;
            for y in c.y0..c.y0 + c.h {
                for x in c.x0..c.x0 + c.w {
                    covered[y * gw + x] += 1;
                }
            }
            let d = max_abs(&out.d_ref, &crop(&whole.d_ref, job.ww, c, 2));
            assert!(d <= 1e-5, "tile {c:?}: D_ref differs by {d} m");
            assert!(max_abs(&out.conf, &crop(&whole.conf, gw, c, 1)) <= 1e-6);
            for k in 0..3 {
                assert!(max_abs(&out.depth[k], &crop(&whole.depth[k], gw, c, 1)) <= 1e-5);
            }
        }
        assert!(covered.iter().all(|&n| n == 1), "every pixel in one core");
        assert_eq!(grid.len(), 4 * 6);
    }
}

#[test]
fn source_windows_are_aligned_inside_and_contain_the_footprint() {
    let g = GoldenFile::load(&format!("{STEM}-corner.safetensors"));
    let job = Job::from_golden(&g);
    let sc = job.scene();
    let limits = TileLimits::square(8, 0, 4096, 0.5);
    let (lo, hi) = (job.range.d_min(), job.range.d_max());
    let span = hi - lo;
    let wide = DepthRange::new((lo - 0.5 * span).max(0.5 * lo), hi + 0.5 * span).unwrap();
    let unlimited = WindowBudget {
        max_w: usize::MAX,
        max_h: usize::MAX,
    };
    let grid = TileGrid::new(job.ww, job.hh, 8, 8, 0).unwrap();
    let mut some = 0;
    for tile in grid.iter() {
        let windows = source_windows(&sc, &tile, &limits).unwrap();
        assert_eq!(windows.count, job.views - 1);
        assert_eq!(windows.reference, tile.full_res_window());
        for (i, win) in windows.sources.iter().take(windows.count).enumerate() {
            let raw = source_window(
                &tile,
                &job.cameras[0],
                &job.cameras[i + 1],
                job.ww,
                job.hh,
                wide,
                unlimited,
            )
            .unwrap();
            let (Some(win), Some(raw)) = (win, raw) else {
                assert!(win.is_none() && raw.is_none(), "footprint and window agree");
                continue;
            };
            some += 1;
            for v in [win.x0, win.y0, win.w, win.h] {
                assert_eq!(v % SOURCE_ALIGN, 0, "{win:?} aligned");
            }
            assert!(win.x0 + win.w <= job.ww && win.y0 + win.h <= job.hh);
            // The footprint plus the feature margin (clamped to the image) is inside.
            let m = FEATURE_MARGIN_PX;
            assert!(win.x0 <= raw.x0.saturating_sub(m));
            assert!(win.y0 <= raw.y0.saturating_sub(m));
            assert!(win.x0 + win.w >= (raw.x0 + raw.w + m).min(job.ww));
            assert!(win.y0 + win.h >= (raw.y0 + raw.h + m).min(job.hh));
        }
    }
    assert!(some > 0, "some tile sees some source");
}

/// An image of smooth structure plus noise, `(3, h, w)` in [0, 1].
fn test_image(h: usize, w: usize, seed: u32) -> Vec<f32> {
    let mut state = seed;
    let mut noise = || {
        state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        (state >> 8) as f32 / (1u32 << 24) as f32
    };
    let mut img = vec![0.0; 3 * h * w];
    for c in 0..3 {
        for y in 0..h {
            for x in 0..w {
                let wave =
                    ((x as f32 * 0.11 + c as f32).sin() * (y as f32 * 0.07).cos() + 1.0) / 2.0;
                img[(c * h + y) * w + x] = 0.7 * wave + 0.3 * noise();
            }
        }
    }
    img
}

#[test]
fn the_fpn_in_strips_equals_the_fpn_of_the_copied_window() {
    for (_, _, buf) in golden_sets() {
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = NetworkWeights::bind(&blob).unwrap();
        let fpn = &w.model.fpn;
        let (hh, ww) = (208, 176);
        let image = test_image(hh, ww, 7);
        let stats = ImageStats::of(&image, hh, ww).unwrap();
        // A window away from every image edge, and one on the image's bottom-right corner.
        for rect in [
            Rect {
                x0: 16,
                y0: 32,
                w: 128,
                h: 144,
            },
            Rect {
                x0: 48,
                y0: 112,
                w: 128,
                h: 96,
            },
        ] {
            let mut copy = vec![0.0; 3 * rect.w * rect.h];
            for c in 0..3 {
                for y in 0..rect.h {
                    let src = (c * hh + rect.y0 + y) * ww + rect.x0;
                    let dst = (c * rect.h + y) * rect.w;
                    copy[dst..dst + rect.w].copy_from_slice(&image[src..src + rect.w]);
                }
            }
            let want_len = feature_len(fpn, rect.h, rect.w);
            let mut want = vec![f32::NAN; want_len];
            let bytes = fpn_plan(ArenaPlan::new(), fpn.base, rect.h, rect.w).bytes();
            let mut mem = AlignedBuf::new(&vec![0u8; bytes]);
            fpn_features(
                fpn,
                &copy,
                (rect.h, rect.w),
                &stats,
                &mut Arena::new(mem.bytes_mut()),
                &mut want,
            )
            .unwrap();
            let window = ImageWindow {
                image: &image,
                height: hh,
                width: ww,
                rect,
            };
            // One row strip of 16 (margins on both sides), strips that do not divide the window,
            // one strip of the whole window and one taller than it.
            for strip in [16, 32, 48, 80, rect.h, 4096] {
                let plan =
                    fpn_window_plan(ArenaPlan::new(), fpn.base, strip, rect.h, rect.w).bytes();
                // Garbage (NaN bit patterns) in the arena.
                let mut mem = AlignedBuf::new(&vec![0xFF; plan]);
                let mut arena = Arena::new(mem.bytes_mut());
                let mut got = vec![f32::NAN; want_len];
                fpn_window_features(fpn, &window, &stats, strip, &mut arena, &mut got).unwrap();
                assert_eq!(
                    arena.high_water(),
                    plan,
                    "{rect:?} strip {strip}: plan is exact"
                );
                // The same operations on the same pixels: equal up to rounding (0 in practice).
                let d = max_abs(&got, &want);
                assert!(d <= 1e-6, "{rect:?} strip {strip}: features differ by {d}");
            }
        }
    }
}

#[test]
fn the_fpn_in_strips_rejects_bad_strips_windows_and_short_arenas() {
    for (_, _, buf) in golden_sets() {
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = NetworkWeights::bind(&blob).unwrap();
        let fpn = &w.model.fpn;
        let (hh, ww) = (64, 64);
        let image = test_image(hh, ww, 3);
        let stats = ImageStats::of(&image, hh, ww).unwrap();
        let rect = Rect {
            x0: 16,
            y0: 16,
            w: 32,
            h: 48,
        };
        let window = |rect| ImageWindow {
            image: &image,
            height: hh,
            width: ww,
            rect,
        };
        let mut out = vec![0.0; feature_len(fpn, rect.h, rect.w)];
        let mut mem = AlignedBuf::new(&vec![0u8; 1 << 22]);
        let mut run = |win: &ImageWindow<'_>, strip: usize, out: &mut [f32], bytes: usize| {
            let mut arena = Arena::new(&mut mem.bytes_mut()[..bytes]);
            fpn_window_features(fpn, win, &stats, strip, &mut arena, out)
        };
        let all = 1 << 22;
        for strip in [0, 24] {
            assert!(matches!(
                run(&window(rect), strip, &mut out, all),
                Err(Error::Shape(ShapeError::Unsupported {
                    what: "FPN strip rows",
                    ..
                }))
            ));
        }
        let outside = Rect { x0: 48, ..rect };
        assert_eq!(
            run(&window(outside), 16, &mut out, all),
            Err(Error::Shape(ShapeError::Overflow))
        );
        let ragged = Rect { w: 40, ..rect };
        assert!(matches!(
            run(&window(ragged), 16, &mut out, all),
            Err(Error::Shape(ShapeError::Unsupported { .. }))
        ));
        assert!(matches!(
            run(&window(rect), 16, &mut out[1..], all),
            Err(Error::Shape(ShapeError::LengthMismatch {
                what: "features",
                ..
            }))
        ));
        let short = ImageWindow {
            image: &image[1..],
            ..window(rect)
        };
        assert!(matches!(
            run(&short, 16, &mut out, all),
            Err(Error::Shape(ShapeError::LengthMismatch {
                what: "image",
                ..
            }))
        ));
        let need = fpn_window_plan(ArenaPlan::new(), fpn.base, 16, rect.h, rect.w).bytes();
        assert_eq!(
            run(&window(rect), 16, &mut out, need - 1),
            Err(Error::ArenaTooSmall {
                need,
                have: need - 1
            })
        );
    }
}

/// Halo of the exact-window checks (half-resolution pixels): with 4-pixel cores every window
/// of the 16 x 16 golden grids is 8 x 8 (one `WINDOW_ALIGN`), so tiles see only part of the
/// image and neighbouring windows overlap.
const SMALL_HALO: usize = 2;
/// Core of the exact-window checks: 16 tiles on a golden grid.
const SMALL_CORE: usize = 4;
/// The host's default halo (`adr-mvs run --halo`, `TileConfig::default`).
const DEFAULT_HALO: usize = 24;

/// The window rule `TileSpec::new` documents, written out once more for the test: the core's
/// span `[lo, hi)` grown by `halo` on both sides and clamped to `[0, n)`, then grown to a
/// multiple of `WINDOW_ALIGN`, first towards `n`, the rest towards 0. Returns `(start, len)`.
fn documented_span(lo: usize, hi: usize, n: usize, halo: usize) -> (usize, usize) {
    let start = lo.saturating_sub(halo);
    let end = (hi + halo).min(n);
    let short = (WINDOW_ALIGN - (end - start) % WINDOW_ALIGN) % WINDOW_ALIGN;
    let right = short.min(n - end);
    (
        start - (short - right),
        end + right - (start - (short - right)),
    )
}

/// The `(planes, rect.h, rect.w)` window `rect` of a `(planes, hh, ww)` array.
fn cut(src: &[f32], planes: usize, (hh, ww): (usize, usize), rect: &Rect) -> Vec<f32> {
    assert_eq!(src.len(), planes * hh * ww);
    let mut out = Vec::with_capacity(planes * rect.w * rect.h);
    for p in 0..planes {
        for y in rect.y0..rect.y0 + rect.h {
            let row = (p * hh + y) * ww;
            out.extend_from_slice(&src[row + rect.x0..row + rect.x0 + rect.w]);
        }
    }
    out
}

/// Limits that let any window of a `job`-sized image and whole-image sources through.
fn image_limits(job: &Job) -> TileLimits {
    TileLimits {
        window_w: job.ww,
        window_h: job.hh,
        source: WindowBudget {
            max_w: job.ww,
            max_h: job.hh,
        },
        depth_margin: 0.5,
    }
}

/// `forward` on the windows `run_tile` reported, cut out of the job's images (reference,
/// mono depth and normals at the reference window, each source at its window, cameras
/// cropped alike, whole-image statistics), cropped to the tile's core.
fn forward_on_windows(
    w: &NetworkWeights<'_>,
    job: &Job,
    tile: &TileSpec,
    reference: &Rect,
    sources: &[Rect],
) -> Outs {
    let dims = (job.hh, job.ww);
    let plane = 3 * job.hh * job.ww;
    let rects: Vec<&Rect> = std::iter::once(reference).chain(sources).collect();
    let pixels: Vec<Vec<f32>> = rects
        .iter()
        .enumerate()
        .map(|(v, r)| cut(&job.images[v * plane..(v + 1) * plane], 3, dims, r))
        .collect();
    let images: Vec<ViewImage<'_>> = pixels
        .iter()
        .zip(&rects)
        .map(|(p, r)| ViewImage {
            pixels: p,
            height: r.h,
            width: r.w,
        })
        .collect();
    let cameras: Vec<_> = job
        .cameras
        .iter()
        .zip(&rects)
        .map(|(c, r)| c.cropped(r.x0 as f32, r.y0 as f32).unwrap())
        .collect();
    let mono = cut(&job.mono, 1, dims, reference);
    let normal = cut(&job.normal, 3, dims, reference);
    let fj = ForwardJob {
        images: &images,
        cameras: &cameras,
        range: job.range,
        interval: job.interval,
        mono_depth: &mono,
        mono_range: job.mono_range,
        mono_normal: &normal,
        stats: &job.stats,
    };
    let sh = sources.iter().map(|r| r.h).max().unwrap();
    let sw = sources.iter().map(|r| r.w).max().unwrap();
    let plan = forward_plan_windows(&w.model.config, reference.h, reference.w, job.views, sh, sw);
    let mut mem = AlignedBuf::new(&vec![0u8; plan.bytes()]);
    let mut outs = Outs::new(reference.h, reference.w);
    forward(w, &fj, &mut Arena::new(mem.bytes_mut()), &mut outs.view()).unwrap();
    let (hw, c) = (reference.w / 2, &tile.crop);
    Outs {
        d_ref: crop(&outs.d_ref, reference.w, c, 2),
        conf: crop(&outs.conf, hw, c, 1),
        depth: outs.depth.iter().map(|d| crop(d, hw, c, 1)).collect(),
        range: outs.range.iter().map(|r| crop(r, hw, c, 1)).collect(),
    }
}

/// At a small halo each tile runs on the window the tiling rule gives (checked against the
/// rule written out here) and its outputs equal `forward` on that window cut out of the
/// images: a halo or window bug (a window one pixel short, shifted, or cut from the wrong
/// place) fails here. Mutation check (docs/testing.md): `padded_span` with `halo - 1` fails
/// this test.
#[test]
fn each_tile_is_the_forward_of_its_own_window_at_a_small_halo() {
    let mut tiles = 0;
    for (stem, config, buf) in golden_sets() {
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = NetworkWeights::bind(&blob).unwrap();
        for case in ["whole", "corner"] {
            let g = GoldenFile::load(&format!("{stem}-{case}.safetensors"));
            let job = Job::from_golden(&g);
            let (gw, gh) = (job.ww / 2, job.hh / 2);
            let grid = TileGrid::new(job.ww, job.hh, SMALL_CORE, SMALL_CORE, SMALL_HALO).unwrap();
            let limits = image_limits(&job);
            let plan = tile_plan(&config, &limits, job.views);
            let mut mem = AlignedBuf::new(&vec![0u8; plan.bytes()]);
            let sc = job.scene();
            for tile in grid.iter() {
                let c = tile.core;
                let (x0, ww) = documented_span(c.x0, c.x0 + c.w, gw, SMALL_HALO);
                let (y0, wh) = documented_span(c.y0, c.y0 + c.h, gh, SMALL_HALO);
                let want = Rect {
                    x0,
                    y0,
                    w: ww,
                    h: wh,
                };
                assert_eq!(tile.window, want, "{stem} {case}: window of core {c:?}");
                assert!(
                    want.w < gw || want.h < gh,
                    "the window is part of the image"
                );
                let mut out = Outs::for_core(&c);
                let windows = run_tile(
                    &w,
                    &sc,
                    &tile,
                    &limits,
                    &mut Arena::new(mem.bytes_mut()),
                    &mut out.tile_view(),
                )
                .unwrap();
                assert_eq!(windows.reference, tile.full_res_window());
                let sources: Vec<Rect> = windows.sources[..windows.count]
                    .iter()
                    .map(|r| r.unwrap_or(EMPTY_SOURCE))
                    .collect();
                let want = forward_on_windows(&w, &job, &tile, &windows.reference, &sources);
                // The same operations on the same pixels: equal up to rounding.
                let d = max_abs(&out.d_ref, &want.d_ref);
                assert!(d <= 1e-5, "{stem} {case} {c:?}: D_ref differs by {d} m");
                assert!(max_abs(&out.conf, &want.conf) <= 1e-6);
                for k in 0..3 {
                    let d = max_abs(&out.depth[k], &want.depth[k]);
                    assert!(d <= 1e-5, "{stem} {case} {c:?}: stage {} by {d} m", k + 1);
                    assert!(max_abs(&out.range[k], &want.range[k]) <= 1e-5);
                }
                tiles += 1;
            }
        }
    }
    assert_eq!(tiles, 2 * 2 * 16, "two sets, two cases, 16 tiles each");
}

/// Max and mean |a - b|.
fn max_mean_abs(a: &[f32], b: &[f32]) -> (f64, f64) {
    assert_eq!(a.len(), b.len());
    let mut max = 0.0f64;
    let mut sum = 0.0f64;
    for (x, y) in a.iter().zip(b) {
        assert!(x.is_finite() && y.is_finite(), "non-finite output");
        let e = (f64::from(*x) - f64::from(*y)).abs();
        max = max.max(e);
        sum += e;
    }
    (max, sum / a.len() as f64)
}

/// The small halo of the seam checks: a third of the default.
const SMALL_TILE_HALO: usize = 8;
/// The host's default tile core until 2026-12-20 (`TileConfig::default` is 64 since; the
/// bounds below were measured at 48).
const DEFAULT_CORE: usize = 48;

/// Measured bounds (metres: max, mean over the image) of stitched tiles against the twin's
/// whole-image stage-3 depth and D_ref on the `tiles` case, per golden set and tile
/// configuration (core, halo); measured with `cargo test -p adr-mvs-tests --test
/// tiled_golden stitched -- --nocapture` and rounded up by about a quarter (the measured
/// figures are beside each).
fn seam_bound(stem: &str, core: usize, halo: usize) -> (f64, f64) {
    match (stem, core, halo) {
        // Measured: max 2.015 m, mean 5.29 cm.
        (SEEDED_STEM, DEFAULT_CORE, DEFAULT_HALO) => (2.6, 0.067),
        // Measured: max 5.496 m, mean 26.3 cm.
        (SEEDED_STEM, DEFAULT_CORE, SMALL_TILE_HALO) => (6.9, 0.33),
        // Measured: max 5.297 m, mean 13.6 cm.
        (TRAINED_STEM, DEFAULT_CORE, DEFAULT_HALO) => (6.7, 0.17),
        // Measured: max 35.78 m, mean 68.7 cm.
        (TRAINED_STEM, DEFAULT_CORE, SMALL_TILE_HALO) => (45.0, 0.86),
        _ => panic!("no measured bound for {stem} core {core} halo {halo}"),
    }
}

/// Stitched tiles against the twin's whole-image outputs on the `tiles` case (256 x 128, a
/// 128 x 64 half-resolution grid, wider than a default window): at the default core and halo
/// and at smaller halos the stitched depth stays within the measured bound, so a window bug
/// that loses context or misplaces a core fails here.
#[test]
fn stitched_tiles_match_the_twin_within_the_measured_seam_bound() {
    for (stem, config, buf) in golden_sets() {
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = NetworkWeights::bind(&blob).unwrap();
        let g = GoldenFile::load(&format!("{stem}-{TILES_CASE}.safetensors"));
        let job = Job::from_golden(&g);
        let (gw, gh) = (job.ww / 2, job.hh / 2);
        let sc = job.scene();
        for (core, halo) in [
            (DEFAULT_CORE, DEFAULT_HALO),
            (DEFAULT_CORE, SMALL_TILE_HALO),
        ] {
            let limits = TileLimits::square(core, halo, 384, 0.5);
            let plan = tile_plan(&config, &limits, job.views);
            let mut mem = AlignedBuf::new(&vec![0u8; plan.bytes()]);
            let grid = TileGrid::new(job.ww, job.hh, core, core, halo).unwrap();
            let mut depth = vec![f32::NAN; gw * gh];
            let mut d_ref = vec![f32::NAN; job.ww * job.hh];
            for tile in grid.iter() {
                assert!(tile.window.w < gw, "no window is the whole image");
                let mut out = Outs::for_core(&tile.core);
                run_tile(
                    &w,
                    &sc,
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
                for y in 0..2 * c.h {
                    let row = (2 * c.y0 + y) * job.ww + 2 * c.x0;
                    d_ref[row..row + 2 * c.w].copy_from_slice(&out.d_ref[y * 2 * c.w..][..2 * c.w]);
                }
            }
            let (dmax, dmean) = max_mean_abs(&depth, &g.v("stage3.depth"));
            let (rmax, rmean) = max_mean_abs(&d_ref, &g.v("depth_ref"));
            println!(
                "{stem} core {core} halo {halo} ({} tiles): stage3.depth max {dmax:.4e} mean \
                 {dmean:.4e} m, depth_ref max {rmax:.4e} mean {rmean:.4e} m",
                grid.len()
            );
            let (max_bound, mean_bound) = seam_bound(&stem, core, halo);
            assert!(
                dmax.max(rmax) <= max_bound && dmean.max(rmean) <= mean_bound,
                "{stem} core {core} halo {halo}: tiled vs twin past ({max_bound}, {mean_bound}) m"
            );
        }
    }
}
