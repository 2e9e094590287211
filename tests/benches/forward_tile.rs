//! Speed of the whole network on one tile, both configurations, seeded weights.
//!
//! - `forward/<config>/128x128x3`: [`forward`] on a 128x128 full-resolution reference and two
//!   sources of the same size (a tile run as a small image), in an arena of exactly
//!   [`forward_plan`] bytes.
//! - `run_tile/<config>/core48`: [`run_tile`] on one tile of a synthetic 384x256 (W x H),
//!   3-view scene under `TileLimits::square(48, 16, 192, 0.5)` (160x160 reference window;
//!   kept from the first measurements so figures stay comparable, the host's default tiles
//!   have a 24-pixel halo), in an arena of exactly [`tile_plan`] bytes.
//!
//! Weights are the twin's seeded initialisations exported with BatchNorm folded
//! (`tests/golden/paper-seed0.safetensors`, `models/edge.safetensors`), turned into f32 blobs.
//! Inputs are `train/adrmvs/synthetic.py`'s `plane_sample` rebuilt here: nadir cameras over a
//! tilted plane, seeded random pixels. The kernel is single-threaded.
//!
//! `cargo bench -p adr-mvs-tests --bench forward_tile`
//!
//! Comparison mode (for `scripts/bench-vs-twin.sh`): with `FORWARD_TILE_BLOB` (an f32 blob)
//! and `FORWARD_TILE_INPUTS` (a safetensors file with `train/adrmvs/golden.py`'s `input.*`
//! tensors) set, it runs `forward` on those inputs `FORWARD_TILE_REPEAT` times (default 3)
//! after one warm-up, writes D_ref as raw little-endian f32 to `FORWARD_TILE_DEPTH_OUT` (if
//! set) and prints one JSON line with the seconds per tile.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::arena::Arena;
use adr_mvs_kernel::blob::{Architecture, Blob, ModelConfig};
use adr_mvs_kernel::geometry::{Camera, DepthRange, Mat3, Mat3d, Vec3d};
use adr_mvs_kernel::net::forward::{forward, forward_plan};
use adr_mvs_kernel::net::fpn::ImageStats;
use adr_mvs_kernel::net::stages::{MonoKind, MonoRange};
use adr_mvs_kernel::net::tile::{Rect, TileSpec};
use adr_mvs_kernel::net::tiled::{run_tile, source_windows, tile_plan, TileLimits};
use adr_mvs_kernel::net::NetworkWeights;
use adr_mvs_kernel::weights::DType;
use adr_mvs_tests::golden::{make_blob, weight_specs, GoldenFile, Job, Outs};
use adr_mvs_tests::{AlignedBuf, Rng};
use criterion::{criterion_group, Criterion};
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The `edge` configuration (kernel/examples/arena_plan.rs, train/adrmvs/config.py).
const EDGE: ModelConfig = ModelConfig {
    architecture: Architecture::Edge,
    feature_channels: 8,
    drp_channels: 8,
    unet_base_channels: 4,
    candidates: [48, 32, 8],
    volumes: adr_mvs_kernel::ops::volume::VolumeFormat::F32,
    ndr_channels: 4,
};

/// (name, config, weights file) of both configurations.
fn configs() -> [(&'static str, ModelConfig, PathBuf); 2] {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    [
        (
            "paper",
            ModelConfig::PAPER,
            root.join("golden/paper-seed0.safetensors"),
        ),
        ("edge", EDGE, root.join("../models/edge.safetensors")),
    ]
}

/// An f32 blob of the export at `path` (absolute, so `weight_specs` ignores its folder).
fn blob_of(config: &ModelConfig, path: &Path) -> AlignedBuf {
    let specs = weight_specs(path.to_str().unwrap());
    make_blob(config, &specs, DType::F32, DType::F32)
}

/// `K`, `R`, `t` to a camera (the golden files' layouts: row-major 3x3, 4x4 world->camera).
fn camera(k: &[f32], ext: &[f64]) -> Camera {
    let k: Mat3 = std::array::from_fn(|r| std::array::from_fn(|c| k[r * 3 + c]));
    let rot: Mat3d = std::array::from_fn(|r| std::array::from_fn(|c| ext[r * 4 + c]));
    let trans: Vec3d = std::array::from_fn(|r| ext[r * 4 + 3]);
    Camera::from_matrices(&k, rot, trans).unwrap()
}

fn stats_of(images: &[f32], height: usize, width: usize) -> Vec<ImageStats> {
    images
        .chunks_exact(3 * height * width)
        .map(|img| ImageStats::of(img, height, width).unwrap())
        .collect()
}

/// `plane_sample(1, views, height, width, seed)` of train/adrmvs/synthetic.py (same geometry;
/// the pixels come from this crate's generator, not torch's).
fn plane_inputs(views: usize, height: usize, width: usize, seed: u64) -> Job {
    let altitude = 550.0f32;
    let f = width as f32 * 1.5;
    let (cx, cy) = ((width as f32 - 1.0) / 2.0, (height as f32 - 1.0) / 2.0);
    let k = [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0];
    let base = 0.25 * f64::from(altitude) * width as f64 / f64::from(f);
    let cameras = (0..views)
        .map(|i| {
            // Nadir: R maps world (x, y, z) to (x, -y, -z); centre (i base, 0, altitude).
            let c = [i as f64 * base, 0.0, f64::from(altitude)];
            let ext = [
                1.0, 0.0, 0.0, -c[0], 0.0, -1.0, 0.0, c[1], 0.0, 0.0, -1.0, c[2], 0.0, 0.0, 0.0,
                1.0,
            ];
            camera(&k, &ext)
        })
        .collect();
    let mut rng = Rng::new(seed);
    let images = rng.vec(views * 3 * height * width, 0.0, 1.0);
    let mut mono = Vec::with_capacity(height * width);
    for _y in 0..height {
        for x in 0..width {
            let rx = (x as f32 - cx) / f;
            let depth = altitude / (1.0 + 0.05 * rx);
            mono.push(1.0 / depth + 1e-5 * rng.range(-1.0, 1.0));
        }
    }
    let r_min = mono.iter().copied().fold(f32::INFINITY, f32::min);
    let r_max = mono.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let s = (1.0f32 + 0.05 * 0.05).sqrt();
    let mut normal = Vec::with_capacity(3 * height * width);
    for v in [0.05 / s, 0.0, -1.0 / s] {
        normal.extend(std::iter::repeat_n(v, height * width));
    }
    let stats = stats_of(&images, height, width);
    Job {
        images,
        views,
        hh: height,
        ww: width,
        cameras,
        range: DepthRange::new(altitude - 40.0, altitude + 40.0).unwrap(),
        interval: 0.1,
        mono,
        mono_range: MonoRange {
            r_min,
            r_max,
            kind: MonoKind::Inverse,
        },
        normal,
        stats,
    }
}

/// One `forward` on `inputs`, in an arena of exactly the plan.
fn run_forward(w: &NetworkWeights<'_>, inputs: &Job, mem: &mut [u8], outs: &mut Outs) {
    let images = inputs.view_images();
    let mut arena = Arena::new(mem);
    forward(w, &inputs.job(&images), &mut arena, &mut outs.view()).unwrap();
}

fn bench_forward(c: &mut Criterion) {
    let mut group = c.benchmark_group("forward");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(5));
    let (hh, ww, views) = (128, 128, 3);
    let inputs = plane_inputs(views, hh, ww, 7);
    for (name, config, path) in configs() {
        let buf = blob_of(&config, &path);
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = NetworkWeights::bind(&blob).unwrap();
        let plan = forward_plan(&config, hh, ww, views).bytes();
        let mut mem = AlignedBuf::new(&vec![0u8; plan]);
        let mut outs = Outs::new(hh, ww);
        group.bench_function(format!("{name}/{ww}x{hh}x{views}"), |b| {
            b.iter(|| {
                run_forward(&w, &inputs, mem.bytes_mut(), &mut outs);
                black_box(outs.d_ref[0])
            })
        });
    }
    group.finish();
}

fn bench_run_tile(c: &mut Criterion) {
    let mut group = c.benchmark_group("run_tile");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(5));
    let (hh, ww, views) = (256, 384, 3);
    let inputs = plane_inputs(views, hh, ww, 11);
    let limits = TileLimits::square(48, 16, 192, 0.5);
    // Right of centre: the sources (baseline along +x) see the whole footprint unclipped.
    let core = Rect {
        x0: 128,
        y0: 40,
        w: 48,
        h: 48,
    };
    let tile = TileSpec::new(core, ww / 2, hh / 2, 16).unwrap();
    // Every source must see the tile, or the bench would time an empty 16x16 source.
    let windows = source_windows(&inputs.scene(), &tile, &limits).unwrap();
    eprintln!("run_tile windows: {windows:?}");
    assert!(windows.sources[..views - 1].iter().all(Option::is_some));
    for (name, config, path) in configs() {
        let buf = blob_of(&config, &path);
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = NetworkWeights::bind(&blob).unwrap();
        let plan = tile_plan(&config, &limits, views).bytes();
        let mut mem = AlignedBuf::new(&vec![0u8; plan]);
        let mut outs = Outs::for_core(&core);
        group.bench_function(format!("{name}/core48"), |b| {
            b.iter(|| {
                let mut arena = Arena::new(mem.bytes_mut());
                let scene = inputs.scene();
                run_tile(
                    &w,
                    &scene,
                    &tile,
                    &limits,
                    &mut arena,
                    &mut outs.tile_view(),
                )
                .unwrap();
                black_box(outs.d_ref[0])
            })
        });
    }
    group.finish();
}

/// Comparison mode: time `forward` on the script's inputs with the script's blob.
fn compare(blob_path: &str, inputs_path: &str) {
    let repeat: usize = std::env::var("FORWARD_TILE_REPEAT")
        .ok()
        .map_or(3, |s| s.parse().expect("FORWARD_TILE_REPEAT: a count"));
    let bytes = std::fs::read(blob_path).unwrap_or_else(|e| panic!("{blob_path}: {e}"));
    let buf = AlignedBuf::new(&bytes);
    let blob = Blob::parse(buf.bytes()).unwrap();
    let w = NetworkWeights::bind(&blob).unwrap();
    // An absolute path replaces the golden folder in `GoldenFile::load`'s join.
    let inputs = Job::from_golden(&GoldenFile::load(inputs_path));
    let (hh, ww) = (inputs.hh, inputs.ww);
    let plan = forward_plan(&w.model.config, hh, ww, inputs.views).bytes();
    let mut mem = AlignedBuf::new(&vec![0u8; plan]);
    let mut outs = Outs::new(hh, ww);
    run_forward(&w, &inputs, mem.bytes_mut(), &mut outs);
    let mut times = Vec::with_capacity(repeat);
    for _ in 0..repeat {
        let t = Instant::now();
        run_forward(&w, &inputs, mem.bytes_mut(), &mut outs);
        times.push(t.elapsed().as_secs_f64());
        black_box(outs.d_ref[0]);
    }
    times.sort_by(f64::total_cmp);
    if let Ok(out) = std::env::var("FORWARD_TILE_DEPTH_OUT") {
        let raw: Vec<u8> = outs.d_ref.iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(&out, raw).unwrap_or_else(|e| panic!("{out}: {e}"));
    }
    println!(
        "{{\"side\": \"kernel\", \"height\": {hh}, \"width\": {ww}, \"views\": {}, \"repeat\": {repeat}, \"arena_bytes\": {plan}, \"s_min\": {:.6}, \"s_median\": {:.6}}}",
        inputs.views,
        times[0],
        times[times.len() / 2],
    );
}

criterion_group!(benches, bench_forward, bench_run_tile);

fn main() {
    if let (Ok(blob), Ok(inputs)) = (
        std::env::var("FORWARD_TILE_BLOB"),
        std::env::var("FORWARD_TILE_INPUTS"),
    ) {
        compare(&blob, &inputs);
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
