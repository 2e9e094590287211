//! Host side of the network-tile check: one real tile of test-preset scene 0, cut down to the
//! bytes the board can hold, and the host kernel's outputs for it with the committed blobs.
//!
//! 1. Synthesise scene 0 of `adr-mvs synth --preset test` (768 x 384, 3 views) into
//!    `OUT_DIR` and load view 1 as reference (sources 0 and 2) with host-sim's loader, as
//!    `adr-mvs run` does.
//! 2. Take the tile of the board's configuration (core 32, halo 16, overlap 8, sources up to
//!    128 px larger than the window) nearest the image centre whose sources fit.
//! 3. Crop every view to that tile's window in it (all crops one size, origins on the
//!    16-pixel lattice, principal points shifted), keeping the whole images' statistics and
//!    mono range. The tile in the cropped scene reads the same pixels at the same positions;
//!    the host runs it both ways and the build fails unless the outputs agree.
//! 4. Write the cropped inputs (images as the bytes they were decoded from, the rest f32,
//!    little-endian) and, per blob (f16 and int8), the host
//!    kernel's outputs on the cropped scene with the board's code path (the portable one),
//!    which the board must reproduce.

use adr_mvs_host_sim::dataset::Dataset;
use adr_mvs_host_sim::synth::{write_dataset, SynthConfig};
use adr_mvs_host_sim::tiling::{AlignedBytes, ModelBlob, SceneData, TileBuffers};
use adr_mvs_kernel::arena::Arena;
use adr_mvs_kernel::geometry::{Camera, Intrinsics};
use adr_mvs_kernel::net::tile::{Rect, TileGrid, TileSpec};
use adr_mvs_kernel::net::tiled::{run_tile, source_windows, tile_plan, TileLimits};
use adr_mvs_kernel::simd::ISA_ENV;
use std::fmt::Write as _;
use std::fs;
use std::path::Path;

/// The board's tile configuration (half-resolution pixels; extra in full-resolution pixels).
/// Its `tile_plan` must fit the 16 MiB PSRAM with the cropped inputs beside it.
pub const CORE: usize = 32;
pub const HALO: usize = 16;
pub const OVERLAP: usize = 8;
pub const SOURCE_EXTRA: usize = 128;
pub const DEPTH_MARGIN: f32 = 0.5;
/// The reference view of scene 0 (the middle one: sources on both sides).
const REFERENCE_VIEW: usize = 1;
/// The committed blobs the board runs, in its order.
pub const BLOBS: [(&str, &str); 3] = [
    ("f16", "edge.f16.blob"),
    ("i8", "edge.int8.blob"),
    ("mixed", "edge.mixed.blob"),
];

/// A tile's outputs flattened as the board reads them: D_ref, confidence, the stages' depths,
/// then their ranges.
fn flat(out: &TileBuffers) -> Vec<f32> {
    let mut v = out.depth_ref.clone();
    v.extend_from_slice(&out.confidence);
    out.depth.iter().for_each(|d| v.extend_from_slice(d));
    out.range.iter().for_each(|r| v.extend_from_slice(r));
    v
}

fn run(
    blob: &ModelBlob,
    data: &SceneData,
    tile: &TileSpec,
    limits: &TileLimits,
) -> (TileBuffers, usize) {
    let weights = blob.weights().expect("committed blob binds");
    let scene = data.scene();
    let plan = tile_plan(&weights.model.config, limits, scene.views);
    let mut mem = AlignedBytes::zeroed(plan.bytes());
    let mut arena = Arena::new(mem.bytes_mut());
    let mut out = TileBuffers::default();
    let mut outputs = out.outputs(&tile.output);
    run_tile(&weights, &scene, tile, limits, &mut arena, &mut outputs).expect("host tile runs");
    let high = arena.high_water();
    (out, high)
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).abs())
        .fold(0.0, |m, d| if d.is_nan() || d > m { d } else { m })
}

fn write_f32(path: &Path, values: &[f32]) {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    fs::write(path, bytes).expect("write tile data");
}

/// Copy the `(c, h, w)` plane block at `(x0, y0)` of size `(ch, cw)` out of `(c, h, w)`.
fn crop(
    src: &[f32],
    (c, h, w): (usize, usize, usize),
    (x0, y0, cw, chh): (usize, usize, usize, usize),
) -> Vec<f32> {
    let mut out = Vec::with_capacity(c * cw * chh);
    for ch in 0..c {
        for y in y0..y0 + chh {
            let row = ch * h * w + y * w + x0;
            out.extend_from_slice(&src[row..row + cw]);
        }
    }
    out
}

pub fn tile_cases(src: &mut String, out: &Path, models: &Path) {
    // The board runs the portable path; make the host kernel take the same one.
    std::env::set_var(ISA_ENV, "portable");

    let root = out.join("test-scene0");
    let mut cfg = SynthConfig::test_preset();
    cfg.scenes = 1;
    write_dataset(&cfg, &root, |_| {}).expect("synthesise test-preset scene 0");
    let dataset = Dataset::open(&root, cfg.views).expect("open the synthetic scene");
    let sample = dataset
        .samples
        .iter()
        .find(|s| s.reference.view == REFERENCE_VIEW)
        .expect("scene 0 has a sample with view 1 as reference");
    let full = SceneData::from_sample(sample).expect("load scene 0");
    let (w, h) = (full.width, full.height);
    let limits = TileLimits::square(CORE, HALO, SOURCE_EXTRA, DEPTH_MARGIN);
    let grid = TileGrid::new(w, h, CORE, CORE, HALO)
        .and_then(|g| g.with_overlap(OVERLAP))
        .expect("tile grid");

    // The tile nearest the centre whose every source window fits the budget.
    let (cx, cy) = (w / 4, h / 4);
    let mut tiles: Vec<TileSpec> = grid.iter().collect();
    tiles.sort_by_key(|t| {
        let (tx, ty) = (t.core.x0 + t.core.w / 2, t.core.y0 + t.core.h / 2);
        tx.abs_diff(cx).pow(2) + ty.abs_diff(cy).pow(2)
    });
    let (tile, windows) = tiles
        .iter()
        .find_map(|t| {
            let win = source_windows(&full.scene(), t, &limits).ok()?;
            let all = win.sources.iter().take(win.count).all(Option::is_some);
            (all && win.dropped_behind == 0).then_some((*t, win))
        })
        .expect("a tile near the centre fits the source budget");

    // One crop size for every view (the largest window), each crop at its view's window.
    let mut rects = vec![windows.reference];
    rects.extend(
        windows
            .sources
            .iter()
            .take(windows.count)
            .flatten()
            .copied(),
    );
    let cw = rects.iter().map(|r| r.w).max().unwrap_or(0);
    let chh = rects.iter().map(|r| r.h).max().unwrap_or(0);
    let origins: Vec<(usize, usize)> = rects
        .iter()
        .map(|r| (r.x0.min(w - cw), r.y0.min(h - chh)))
        .collect();

    let plane = w * h;
    let mut images = Vec::new();
    let mut cameras = Vec::new();
    for (v, &(x0, y0)) in origins.iter().enumerate() {
        let image = &full.images[v * 3 * plane..(v + 1) * 3 * plane];
        images.extend(crop(image, (3, h, w), (x0, y0, cw, chh)));
        let cam = &full.cameras[v];
        let k = cam.intrinsics();
        let shifted = Intrinsics::new(k.fx(), k.fy(), k.cx() - x0 as f32, k.cy() - y0 as f32)
            .expect("shifted intrinsics");
        cameras.push(Camera::new(shifted, *cam.rotation(), *cam.translation()).expect("camera"));
    }
    let (rx, ry) = origins[0];
    let cropped = SceneData {
        images,
        views: full.views,
        height: chh,
        width: cw,
        cameras,
        range: full.range,
        interval: full.interval,
        mono_depth: crop(&full.mono_depth, (1, h, w), (rx, ry, cw, chh)),
        mono_range: full.mono_range,
        mono_normal: crop(&full.mono_normal, (3, h, w), (rx, ry, cw, chh)),
        normals_normalised: 0,
        stats: full.stats.clone(),
    };
    let core = Rect {
        x0: tile.core.x0 - rx / 2,
        y0: tile.core.y0 - ry / 2,
        ..tile.core
    };
    let crop_tile =
        TileSpec::with_overlap(core, cw / 2, chh / 2, HALO, OVERLAP).expect("crop tile");
    let crop_windows = source_windows(&cropped.scene(), &crop_tile, &limits).expect("crop windows");
    for (i, (a, b)) in rects
        .iter()
        .zip(
            std::iter::once(&crop_windows.reference).chain(
                crop_windows
                    .sources
                    .iter()
                    .take(crop_windows.count)
                    .flatten(),
            ),
        )
        .enumerate()
    {
        let (x0, y0) = origins[i];
        assert!(
            b.x0 + x0 == a.x0 && b.y0 + y0 == a.y0 && a.w == b.w && a.h == b.h,
            "view {i}: the cropped scene's window {b:?} is not the full scene's {a:?} shifted"
        );
    }

    writeln!(
        src,
        "pub const TILE_SCENE: &str = \"test preset scene 0 (768 x 384), reference view {REFERENCE_VIEW}, \
         tile core {}x{} at half-res ({}, {}), windows {}\";",
        tile.core.w,
        tile.core.h,
        tile.core.x0,
        tile.core.y0,
        rects
            .iter()
            .map(|r| format!("{}x{}@({},{})", r.w, r.h, r.x0, r.y0))
            .collect::<Vec<_>>()
            .join(" "),
    )
    .unwrap();
    let mut expected = Vec::new();
    for (dtype, file) in BLOBS {
        let blob = ModelBlob::read(&models.join(file)).expect("read committed blob");
        let (whole, _) = run(&blob, &full, &tile, &limits);
        let (cut, high) = run(&blob, &cropped, &crop_tile, &limits);
        let (a, b) = (flat(&whole), flat(&cut));
        let diff = max_abs_diff(&a, &b);
        assert!(
            diff <= 1e-4,
            "{dtype}: the cropped tile differs from the full scene's by {diff} (want <= 1e-4)"
        );
        write_f32(&out.join(format!("tile_expect_{dtype}.bin")), &b);
        expected.push((dtype, diff, high));
    }
    // The loader's images are `u8 / 255` in f32: store the bytes (a quarter of the flash) and
    // let the board divide as the loader does, after checking that this gives the same bits.
    let bytes: Vec<u8> = cropped
        .images
        .iter()
        .map(|&v| (v * 255.0).round().clamp(0.0, 255.0) as u8)
        .collect();
    assert!(
        bytes
            .iter()
            .zip(&cropped.images)
            .all(|(&b, &v)| (f32::from(b) / 255.0).to_bits() == v.to_bits()),
        "the scene's images are not u8 / 255"
    );
    fs::write(out.join("tile_images.u8"), &bytes).expect("write tile images");
    write_f32(&out.join("tile_mono_depth.bin"), &cropped.mono_depth);
    write_f32(&out.join("tile_mono_normal.bin"), &cropped.mono_normal);

    let _ = writeln!(src, "pub const TILE_W: usize = {cw};");
    let _ = writeln!(src, "pub const TILE_H: usize = {chh};");
    let _ = writeln!(src, "pub const TILE_VIEWS: usize = {};", cropped.views);
    let _ = writeln!(src, "pub const TILE_IMAGE_LEN: usize = {};", bytes.len());
    let _ = writeln!(
        src,
        "pub const TILE_LIMITS: (usize, usize, usize, f32) = ({CORE}, {HALO}, {SOURCE_EXTRA}, {DEPTH_MARGIN:?});"
    );
    let _ = writeln!(src, "pub const TILE_OVERLAP: usize = {OVERLAP};");
    let _ = writeln!(
        src,
        "pub const TILE_CORE: (usize, usize, usize, usize) = ({}, {}, {}, {});",
        core.x0, core.y0, core.w, core.h
    );
    let _ = writeln!(
        src,
        "pub const TILE_OUTPUT: (usize, usize) = ({}, {});",
        crop_tile.output.w, crop_tile.output.h
    );
    let _ = writeln!(
        src,
        "pub const TILE_RANGE: (f32, f32, f32) = ({:?}, {:?}, {:?});",
        cropped.range.d_min(),
        cropped.range.d_max(),
        cropped.interval
    );
    let _ = writeln!(
        src,
        "pub const TILE_MONO_RANGE: (f32, f32) = ({:?}, {:?});",
        cropped.mono_range.r_min, cropped.mono_range.r_max
    );
    let _ = writeln!(
        src,
        "pub const TILE_CAMERAS: [TileCamera; {}] = [",
        cropped.views
    );
    for cam in &cropped.cameras {
        let k = cam.intrinsics();
        let _ = writeln!(
            src,
            "    TileCamera {{ k: [{:?}, {:?}, {:?}, {:?}], r: {:?}, t: {:?} }},",
            k.fx(),
            k.fy(),
            k.cx(),
            k.cy(),
            cam.rotation(),
            cam.translation()
        );
    }
    let _ = writeln!(src, "];");
    let _ = writeln!(
        src,
        "pub const TILE_STATS: [([f32; 3], [f32; 3]); {}] = [",
        cropped.views
    );
    for s in &cropped.stats {
        let _ = writeln!(src, "    ({:?}, {:?}),", s.mean, s.std);
    }
    let _ = writeln!(src, "];");
    let _ = writeln!(
        src,
        "pub const TILE_CASES: [TileCase; {}] = [",
        expected.len()
    );
    for (dtype, diff, high) in &expected {
        let _ = writeln!(
            src,
            "    TileCase {{ dtype: {dtype:?}, crop_vs_full: {diff:?}, host_high_water: {high} }},"
        );
    }
    let _ = writeln!(src, "];");
}
