//! `adr-mvs run` end to end on a tiny synthetic dataset with the built-in model (the files it
//! writes, the JSON's keys, the 16-bit PNG against the PFM, eval of the written depths), its
//! typed errors for a missing dataset and a missing or corrupt weight blob, and the binary's
//! `plan` and error exit.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod support;

use adr_mvs_host_sim::cli::eval::{core_grid_path, evaluate, prediction_path};
use adr_mvs_host_sim::cli::plan::plan_rows;
use adr_mvs_host_sim::cli::run::{run, RunArgs, TileArgs};
use adr_mvs_host_sim::dataset::{load_depth_png, load_image, Dataset};
use adr_mvs_host_sim::legend::{BAR_STRIP_PX, TITLE_PX};
use adr_mvs_host_sim::seams::CoreGrid;
use adr_mvs_host_sim::synth::{write_dataset, SynthConfig};
use adr_mvs_host_sim::tiling::{Features, SceneData, TileConfig, Volumes};
use adr_mvs_host_sim::{pfm, SimError};
use adr_mvs_kernel::blob::ModelConfig;
use adr_mvs_kernel::net::fpn::ImageStats;
use adr_mvs_kernel::net::tiled::{tile_plan, tile_plan_on_features};
use std::path::{Path, PathBuf};
use std::process::Command;
use support::TempDir;

const W: usize = 96;
const H: usize = 64;

fn tiny_dataset(dir: &Path) {
    let cfg = SynthConfig {
        scenes: 1,
        width: W,
        height: H,
        ..SynthConfig::test_preset()
    };
    write_dataset(&cfg, dir, |_| {}).unwrap();
}

fn args(data: &Path, out: &Path) -> RunArgs {
    RunArgs {
        data: data.to_path_buf(),
        out: out.to_path_buf(),
        weights: None,
        views: 3,
        tiles: TileArgs {
            tile_core: 24,
            halo: 8,
            overlap: None,
            source_extra: 64,
            depth_margin: 0.5,
            features: Features::Shared,
            volumes: Volumes::F32,
        },
        whole_image: false,
        threads: Some(2),
        no_pictures: false,
        fail_fast: false,
        ply: true,
        json: Some(out.join("run.json")),
        profile: false,
        report: false,
    }
}

/// The number under top-level `key` of a JSON text.
fn json_number(text: &str, key: &str) -> f64 {
    let value: serde_json::Value =
        serde_json::from_str(text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"));
    value[key]
        .as_f64()
        .unwrap_or_else(|| panic!("no number {key} in {text}"))
}

#[test]
fn run_writes_depths_pictures_points_and_a_json_with_the_arena() {
    let dir = TempDir::new("e2e");
    let (data, out) = (dir.0.join("data"), dir.0.join("out"));
    tiny_dataset(&data);
    let a = args(&data, &out);
    run(&a).unwrap();

    let set = "scene000";
    for view in 0..3 {
        let pfm_path = prediction_path(&out, set, view, "000000", "pfm");
        let depth = pfm::read(&pfm_path).unwrap();
        assert_eq!((depth.width, depth.height), (W, H));
        assert!(depth.data.iter().all(|d| d.is_finite() && *d > 0.0));
        let png = load_depth_png(&out.join(format!("Depths16/{set}/{view}/000000.png"))).unwrap();
        assert_eq!((png.width, png.height), (W, H));
        for (p, d) in png.data.iter().zip(&depth.data) {
            // metres x 64, rounded: within half a code.
            assert!((p - d).abs() <= 0.5 / 64.0 + 1e-4, "png {p} vs pfm {d}");
        }
        let conf = pfm::read(out.join(format!("Confidence/{set}/{view}/000000.pfm"))).unwrap();
        assert_eq!((conf.width, conf.height), (W / 2, H / 2));
        assert!(conf.data.iter().all(|c| (0.0..=1.0 + 1e-6).contains(c)));
        // Every picture under its title and above its colour bar; the half-resolution ones
        // (confidence, range) at half size.
        let (title, bar) = (TITLE_PX, BAR_STRIP_PX);
        for (pic, h) in [
            ("depth", H),
            ("error", H),
            ("confidence", H / 2),
            ("range", H / 2),
        ] {
            let p = out.join(format!("Pictures/{set}/{view}/000000_{pic}.png"));
            let img = load_image(&p).unwrap();
            assert_eq!(img.height, title + h + bar, "{}", p.display());
        }
        // The panel: 4 x 2 full-resolution cells with 8-pixel gaps under its title; its first
        // cell is the input image, its fourth the depth picture.
        let panel =
            load_image(&out.join(format!("Pictures/{set}/{view}/000000_panel.png"))).unwrap();
        assert_eq!(panel.height, title + 2 * H + 8 + bar);
        assert!(panel.width >= 4 * W + 24);
        let image = load_image(&data.join(format!("Images/{set}/{view}/000000.png"))).unwrap();
        let depth_pic =
            load_image(&out.join(format!("Pictures/{set}/{view}/000000_depth.png"))).unwrap();
        for y in [0, H / 2, H - 1] {
            let row =
                |img: &adr_mvs_host_sim::pictures::RgbImage, x0: usize, y0: usize, w: usize| {
                    let at = (y0 + y) * img.width + x0;
                    img.data[3 * at..3 * (at + w)].to_vec()
                };
            assert_eq!(row(&panel, 0, title, W), row(&image, 0, 0, W));
            assert_eq!(
                row(&panel, 3 * (W + 8), title, W),
                row(&depth_pic, 0, title, W)
            );
        }
        let ply = std::fs::read(out.join(format!("Points/{set}/{view}/000000.ply"))).unwrap();
        assert!(ply.starts_with(b"ply\n"));
    }

    let json = std::fs::read_to_string(out.join("run.json")).unwrap();
    println!("{json}");
    let limits = TileConfig {
        core: 24,
        halo: 8,
        source_extra: 64,
        depth_margin: 0.5,
        overlap: 4,
        whole_image: false,
        features: Features::Shared,
        volumes: Volumes::F32,
    }
    .limits_for(W, H);
    let planned = tile_plan_on_features(&ModelConfig::EDGE, &limits, 3).bytes();
    assert_eq!(json_number(&json, "arena_bytes") as usize, planned);
    assert_eq!(json_number(&json, "threads"), 2.0);
    // 48 x 32 half-res grid, cores of 24: 2 x 2 tiles per view (plus 3 per split).
    let (tiles, split) = (
        json_number(&json, "tiles"),
        json_number(&json, "tiles_split"),
    );
    assert_eq!(tiles, 12.0 + 3.0 * split);
    assert!(json_number(&json, "wall_s") > 0.0);
    let report = evaluate(&out, &data, false).unwrap();
    assert_eq!(report.rows.len(), 3);
    let mae = json_number(&json, "mae_m");
    assert!((mae - report.mean.mae_m).abs() <= 1e-9 * mae.abs().max(1.0));
    // Each view's tile grid: cores covering the image exactly once, scored for seams.
    for view in 0..3 {
        let grid = CoreGrid::read(&core_grid_path(&out, set, view, "000000")).unwrap();
        assert_eq!((grid.width, grid.height), (W, H));
        let area: usize = grid.cores.iter().map(|c| c[2] * c[3]).sum();
        assert_eq!(area, W * H);
        assert!(grid.cores.len() >= 4);
    }
    let seams = report.seams.expect("tile grids were written");
    assert!(seams.border_pairs > 0 && seams.interior_pairs > 0);
    assert!(seams.ratio().is_finite());
    assert!((json_number(&json, "seam_ratio") - seams.ratio()).abs() <= 1e-9);
}

#[test]
fn run_names_a_missing_dataset_and_a_missing_or_corrupt_weight_file() {
    let dir = TempDir::new("errors");
    let out = dir.0.join("out");
    let nowhere = dir.0.join("no-such-dataset");
    let err = run(&args(&nowhere, &out)).unwrap_err();
    println!("{err}");
    assert!(err.to_string().contains("no-such-dataset"), "{err}");

    let data = dir.0.join("data");
    std::fs::create_dir_all(&data).unwrap();
    let mut a = args(&data, &out);
    a.weights = Some(dir.0.join("missing.blob"));
    let err = run(&a).unwrap_err();
    assert!(matches!(err, SimError::Missing { .. }), "{err:?}");
    assert!(err.to_string().contains("missing.blob"), "{err}");

    let bad = dir.0.join("corrupt.blob");
    let mut bytes = adr_mvs_host_sim::tiling::EMBEDDED_MODEL.to_vec();
    bytes[200] ^= 0xFF; // inside the tensor table: the CRC no longer matches
    std::fs::write(&bad, bytes).unwrap();
    a.weights = Some(bad);
    let err = run(&a).unwrap_err();
    println!("{err}");
    assert!(matches!(err, SimError::Weights { .. }), "{err:?}");
    assert!(err.to_string().contains("corrupt.blob"), "{err}");

    // Something that exists but is not a file (a folder here; `/dev/zero` likewise) is named
    // as such, not reported missing, and never read.
    let folder = dir.0.join("a-folder.blob");
    std::fs::create_dir_all(&folder).unwrap();
    a.weights = Some(folder);
    let err = run(&a).unwrap_err();
    assert!(matches!(err, SimError::Format { .. }), "{err:?}");
    assert!(err.to_string().contains("regular file"), "{err}");
    #[cfg(unix)]
    {
        a.weights = Some(PathBuf::from("/dev/zero"));
        let err = run(&a).unwrap_err();
        assert!(err.to_string().contains("/dev/zero"), "{err}");
        assert!(err.to_string().contains("regular file"), "{err}");
    }
}

#[test]
fn the_binary_prints_the_plan_and_fails_cleanly_on_bad_input() {
    let exe = env!("CARGO_BIN_EXE_adr-mvs");
    let out = Command::new(exe).args(["plan"]).output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    print!("{text}");
    let default = TileConfig::default();
    let limits = default.limits();
    let edge = ModelConfig::EDGE.with_volumes(default.volumes.format());
    let want = tile_plan_on_features(&edge, &limits, 3).bytes();
    assert!(
        text.contains(&format!("equals the kernel's plan: {want} bytes")),
        "{text}"
    );
    let (rows, total) = plan_rows(&ModelConfig::PAPER, &limits, 3, Features::PerTile);
    assert_eq!(total, tile_plan(&ModelConfig::PAPER, &limits, 3).bytes());
    assert!(rows.iter().all(|r| r.bytes > 0));
    let (rows, total) = plan_rows(&ModelConfig::PAPER, &limits, 3, Features::Shared);
    assert_eq!(
        total,
        tile_plan_on_features(&ModelConfig::PAPER, &limits, 3).bytes()
    );
    assert!(rows.iter().all(|r| r.bytes > 0));
    assert!(!rows.iter().any(|r| r.region.contains("source features")));

    let dir = TempDir::new("bin");
    let missing = dir.0.join("absent");
    let out = Command::new(exe)
        .args(["run", "--data"])
        .arg(&missing)
        .arg("--out")
        .arg(dir.0.join("o"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("absent") && !err.contains("panicked"), "{err}");
}

#[test]
fn whole_image_refuses_an_arena_above_the_limit_and_names_it() {
    let dir = TempDir::new("arena-limit");
    let (data, out) = (dir.0.join("data"), dir.0.join("out"));
    tiny_dataset(&data);
    let exe = env!("CARGO_BIN_EXE_adr-mvs");
    let run = |limit: &str| {
        Command::new(exe)
            .env("ADR_MVS_MAX_ARENA_BYTES", limit)
            .args([
                "run",
                "--whole-image",
                "--no-pictures",
                "--threads",
                "1",
                "--data",
            ])
            .arg(&data)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    let refused = run("1000000");
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success(), "{stderr}");
    assert_eq!(refused.status.code(), Some(1), "{:?}", refused.status);
    assert!(stderr.contains("--whole-image needs a"), "{stderr}");
    assert!(stderr.contains(&format!("{W}x{H}")), "{stderr}");
    assert!(stderr.contains("ADR_MVS_MAX_ARENA_BYTES"), "{stderr}");
    assert!(stderr.contains("without --whole-image"), "{stderr}");
    assert!(!prediction_path(&out, "scene000", 0, "000000", "pfm").exists());
    // Under the default limit the same run goes through.
    let ok = run("4294967296");
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(prediction_path(&out, "scene000", 0, "000000", "pfm").exists());
}

#[test]
fn an_output_folder_that_cannot_be_written_is_reported_before_any_view_runs() {
    let dir = TempDir::new("unwritable");
    let data = dir.0.join("data");
    tiny_dataset(&data);
    // A folder below a regular file cannot be created (even by root).
    let blocker = dir.0.join("a-file");
    std::fs::write(&blocker, b"x").unwrap();
    let out = blocker.join("out");
    // The first view's mono depth is garbage, which the run meets only when it loads that
    // view: the folder error coming first shows that nothing was loaded or computed before.
    std::fs::write(data.join("MonoDepths/scene000/0/000000.pfm"), b"not a PFM").unwrap();
    let err = run(&args(&data, &out)).unwrap_err();
    assert!(matches!(err, SimError::Io { .. }), "{err:?}");
    assert!(err.to_string().contains("a-file"), "{err}");
    // The binary: exit 1, the folder named, no view line.
    let r = support::adr_mvs(&support::run_cli_args(&data, &out), &[]);
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    assert!(r.stderr.contains("a-file"), "{}", r.stderr);
    assert!(!r.stdout.contains("000000: "), "{}", r.stdout);
    // With a writable folder the same dataset fails on the mono depth, naming it.
    let err = run(&args(&data, &dir.0.join("out"))).unwrap_err();
    assert!(err.to_string().contains("MonoDepths"), "{err}");
}

#[test]
fn an_image_size_that_is_not_a_multiple_of_16_is_padded_and_cropped_back() {
    let dir = TempDir::new("size16");
    let data = dir.0.join("data");
    let cfg = SynthConfig {
        scenes: 1,
        width: 72,
        height: 50,
        ..SynthConfig::test_preset()
    };
    write_dataset(&cfg, &data, |_| {}).unwrap();

    // The scene the kernel sees: padded to 80 x 64 by repeating the last column and row,
    // with the statistics of the unpadded image.
    let ds = Dataset::open(&data, 3).unwrap();
    let scene = SceneData::from_sample(&ds.samples[0]).unwrap();
    assert_eq!((scene.width, scene.height), (80, 64));
    let (pw, ph) = (80, 64);
    let image = load_image(&ds.samples[0].reference.image).unwrap();
    let red = |x: usize, y: usize| f32::from(image.data[3 * (y * 72 + x)]) / 255.0;
    for y in 0..ph {
        for x in 0..pw {
            let want = red(x.min(71), y.min(49));
            assert_eq!(scene.images[y * pw + x], want, "pixel ({x}, {y})");
        }
    }
    let mut planes = vec![0.0f32; 3 * 72 * 50];
    for (i, px) in image.data.chunks_exact(3).enumerate() {
        for c in 0..3 {
            planes[c * 72 * 50 + i] = f32::from(px[c]) / 255.0;
        }
    }
    assert_eq!(scene.stats[0], ImageStats::of(&planes, 50, 72).unwrap());
    let mono_row_49 = &scene.mono_depth[49 * pw..50 * pw];
    assert_eq!(&scene.mono_depth[63 * pw..64 * pw], mono_row_49);

    // The outputs come back at the image's own size, finite, and eval scores them.
    let out = dir.0.join("out");
    run(&args(&data, &out)).unwrap();
    let r = &ds.samples[0].reference;
    let depth = pfm::read(prediction_path(&out, &r.set, r.view, &r.name, "pfm")).unwrap();
    assert_eq!((depth.width, depth.height), (72, 50));
    assert!(depth.data.iter().all(|v| v.is_finite()));
    let conf = pfm::read(
        out.join("Confidence")
            .join(&r.set)
            .join(r.view.to_string())
            .join(format!("{}.pfm", r.name)),
    )
    .unwrap();
    assert_eq!((conf.width, conf.height), (36, 25));
    let eval = evaluate(&out, &data, false).unwrap();
    assert!(eval.mean.mae_m.is_finite(), "{:?}", eval.mean);

    // The size real image sets come in (540 x 360): the scene is 544 x 368.
    let data = dir.0.join("data540");
    let cfg = SynthConfig {
        scenes: 1,
        width: 540,
        height: 360,
        ..SynthConfig::test_preset()
    };
    write_dataset(&cfg, &data, |_| {}).unwrap();
    // One reference (the middle view) keeps the run short.
    std::fs::write(data.join("pair.txt"), "1\n1\n2 0 2\n").unwrap();
    let ds = Dataset::open(&data, 3).unwrap();
    let scene = SceneData::from_sample(&ds.samples[0]).unwrap();
    assert_eq!((scene.width, scene.height), (544, 368));
    assert_eq!(scene.mono_depth.len(), 544 * 368);
    assert_eq!(scene.mono_normal.len(), 3 * 544 * 368);
    let out = dir.0.join("out540");
    let mut a = args(&data, &out);
    a.tiles = TileArgs {
        tile_core: 48,
        halo: 24,
        overlap: None,
        source_extra: 384,
        depth_margin: 0.5,
        features: Features::Shared,
        volumes: Volumes::F32,
    };
    a.ply = false;
    a.no_pictures = true;
    // Through the binary: exit 0 and the view's line.
    let mut cli: Vec<std::ffi::OsString> = [
        "run",
        "--no-pictures",
        "--tile-core",
        "48",
        "--halo",
        "24",
        "--source-extra",
        "384",
        "--threads",
        "2",
    ]
    .iter()
    .map(Into::into)
    .collect();
    cli.extend(["--data".into(), a.data.into(), "--out".into(), a.out.into()]);
    let bin = support::adr_mvs(&cli, &[]);
    assert_eq!(bin.code, Some(0), "{}", bin.stderr);
    assert!(bin.stdout.contains("scene000/1/000000: "), "{}", bin.stdout);
    let r = &ds.samples[0].reference;
    let depth = pfm::read(prediction_path(&out, &r.set, r.view, &r.name, "pfm")).unwrap();
    assert_eq!((depth.width, depth.height), (540, 360));
    assert!(depth.data.iter().all(|v| v.is_finite() && *v >= 0.0));
    let eval = evaluate(&out, &data, true).unwrap();
    assert_eq!(eval.rows.len(), 1);
    assert!(eval.mean.mae_m.is_finite(), "{:?}", eval.mean);
}

#[test]
fn a_failed_view_is_reported_and_the_run_goes_on_unless_fail_fast() {
    let dir = TempDir::new("failview");
    let data = dir.0.join("data");
    tiny_dataset(&data);
    // View 1's prior (read only when view 1 is the reference) cut short: a bad file found
    // only when that view runs.
    let prior = data.join("MonoDepths/scene000/1/000000.pfm");
    let bytes = std::fs::read(&prior).unwrap();
    std::fs::write(&prior, &bytes[..bytes.len() / 2]).unwrap();

    let out = dir.0.join("out");
    let mut a = args(&data, &out);
    a.no_pictures = true;
    a.ply = false;
    let err = run(&a).unwrap_err();
    let msg = err.to_string();
    println!("{msg}");
    assert!(
        matches!(
            err,
            SimError::ViewsFailed {
                failed: 1,
                total: 3,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(
        msg.contains("scene000/1/000000") && msg.contains("000000.pfm"),
        "{msg}"
    );
    // The other two views were written and scored; the JSON names the failed one.
    for v in [0, 2] {
        assert!(out
            .join(format!("Depths/scene000/{v}/000000.pfm"))
            .is_file());
    }
    assert!(!out.join("Depths/scene000/1/000000.pfm").exists());
    let json = std::fs::read_to_string(out.join("run.json")).unwrap();
    let parsed: serde_json::Value = serde_json::from_str(&json).unwrap();
    let failed = parsed["failed_views"].as_array().unwrap();
    assert_eq!(failed.len(), 1, "{json}");
    assert_eq!(failed[0]["view"], "scene000/1/000000", "{json}");
    assert!(failed[0]["error"].as_str().is_some_and(|e| !e.is_empty()));
    assert_eq!(json_number(&json, "images_scored") as usize, 2, "{json}");

    // --fail-fast: the view's own error, and nothing after it.
    let out = dir.0.join("out-fast");
    let mut a = args(&data, &out);
    a.no_pictures = true;
    a.ply = false;
    a.fail_fast = true;
    let err = run(&a).unwrap_err();
    assert!(!matches!(err, SimError::ViewsFailed { .. }), "{err:?}");
    assert!(err.to_string().contains("000000.pfm"), "{err}");
    assert!(!out.join("Depths/scene000/2/000000.pfm").exists());
    assert!(!out.join("run.json").exists());
}

#[test]
fn the_binary_exits_non_zero_when_a_view_failed() {
    let dir = TempDir::new("failexit");
    let data = dir.0.join("data");
    tiny_dataset(&data);
    let prior = data.join("MonoDepths/scene000/2/000000.pfm");
    std::fs::write(&prior, b"Pf\n").unwrap();
    let out = dir.0.join("out");
    let status = Command::new(env!("CARGO_BIN_EXE_adr-mvs"))
        .args([
            "run",
            "--no-pictures",
            "--tile-core",
            "24",
            "--halo",
            "8",
            "--data",
        ])
        .arg(&data)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&status.stderr);
    assert_eq!(status.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("1 of 3 views failed"), "{stderr}");
    assert!(stderr.contains("scene000/2/000000: FAILED"), "{stderr}");
    assert!(out.join("Depths/scene000/0/000000.pfm").is_file());
}

/// Every file under `root` (relative path -> bytes), the run's JSON left out (it holds the
/// wall time).
fn files_under(root: &Path) -> std::collections::BTreeMap<PathBuf, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_none_or(|e| e != "json") {
                let rel = path.strip_prefix(root).unwrap().to_path_buf();
                out.insert(rel, std::fs::read(&path).unwrap());
            }
        }
    }
    out
}

#[test]
fn reruns_and_thread_counts_write_byte_identical_files() {
    let dir = TempDir::new("determinism");
    let data = dir.0.join("data");
    tiny_dataset(&data);
    let mut runs = Vec::new();
    for (tag, threads) in [("a", 1), ("b", 2), ("c", 2), ("d", 3)] {
        let out = dir.0.join(tag);
        let mut a = args(&data, &out);
        a.threads = Some(threads);
        a.json = None;
        run(&a).unwrap();
        runs.push((threads, files_under(&out)));
    }
    let (_, first) = &runs[0];
    // Depths, 16-bit depths, confidence, pictures, points and the tile grids, per view.
    assert!(
        first.len() >= 3 * 6,
        "{:?}",
        first.keys().collect::<Vec<_>>()
    );
    for (threads, files) in &runs[1..] {
        assert_eq!(
            files.keys().collect::<Vec<_>>(),
            first.keys().collect::<Vec<_>>()
        );
        for (path, bytes) in files {
            assert!(
                *bytes == first[path],
                "{} differs between 1 and {threads} threads",
                path.display()
            );
        }
    }
}

#[test]
fn a_camera_fault_in_the_last_scene_costs_only_the_views_that_use_it() {
    let dir = TempDir::new("lastcam");
    let data = dir.0.join("data");
    let cfg = SynthConfig {
        scenes: 2,
        width: W,
        height: H,
        ..SynthConfig::test_preset()
    };
    write_dataset(&cfg, &data, |_| {}).unwrap();
    // Scene 1's view 0 camera loses a matrix row: every scene-1 sample uses that view.
    let cam = data.join("Cams/scene001/0/000000.txt");
    let text = std::fs::read_to_string(&cam).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines.remove(2);
    std::fs::write(&cam, lines.join("\n")).unwrap();

    let out = dir.0.join("out");
    let mut a = args(&data, &out);
    a.no_pictures = true;
    a.ply = false;
    let err = run(&a).unwrap_err();
    assert!(
        matches!(
            err,
            SimError::ViewsFailed {
                failed: 3,
                total: 6,
                ..
            }
        ),
        "{err:?}"
    );
    // The camera's own fault, not the shifted numbers read as an empty depth range.
    assert!(
        err.to_string().contains("Cams/scene001/0/000000.txt:1:")
            && err.to_string().contains("4 x 4 matrix"),
        "{err}"
    );
    assert!(!err.to_string().contains("depth range"), "{err}");
    for v in 0..3 {
        assert!(out
            .join(format!("Depths/scene000/{v}/000000.pfm"))
            .is_file());
    }
    let json = std::fs::read_to_string(out.join("run.json")).unwrap();
    for v in 0..3 {
        assert!(
            json.contains(&format!("\"view\": \"scene001/{v}/000000\"")),
            "{json}"
        );
    }
    assert_eq!(json_number(&json, "images_scored") as usize, 3, "{json}");
    // The binary exits 1.
    let r = support::adr_mvs(&support::run_cli_args(&data, &dir.0.join("out-bin")), &[]);
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    assert!(r.stderr.contains("3 of 6 views failed"), "{}", r.stderr);

    // --fail-fast: the dataset does not open, and nothing is written.
    let out = dir.0.join("out-fast");
    let mut a = args(&data, &out);
    a.fail_fast = true;
    let err = run(&a).unwrap_err();
    assert!(matches!(err, SimError::Parse { .. }), "{err:?}");
    assert!(!out.join("Depths").exists());
}

/// `--volumes f16`: a smaller arena (the plan follows the format) and depths within a few
/// millimetres of the f32 run's on average.
#[test]
fn f16_volumes_take_less_arena_and_keep_the_depths() {
    let dir = TempDir::new("f16");
    let data = dir.0.join("data");
    tiny_dataset(&data);
    let mut arena = [0.0; 2];
    let mut depths: Vec<Vec<f32>> = Vec::new();
    for (i, volumes) in [Volumes::F32, Volumes::F16].into_iter().enumerate() {
        let out = dir.0.join(format!("out{i}"));
        let mut a = args(&data, &out);
        a.tiles.volumes = volumes;
        a.no_pictures = true;
        a.ply = false;
        run(&a).unwrap();
        let json = std::fs::read_to_string(out.join("run.json")).unwrap();
        arena[i] = json_number(&json, "arena_bytes");
        let mut all = Vec::new();
        for view in 0..3 {
            let p = prediction_path(&out, "scene000", view, "000000", "pfm");
            all.extend(pfm::read(&p).unwrap().data);
        }
        depths.push(all);
    }
    assert!(
        arena[1] < 0.8 * arena[0],
        "arena f16 {} against f32 {}",
        arena[1],
        arena[0]
    );
    let n = depths[0].len() as f64;
    let mean: f64 = depths[0]
        .iter()
        .zip(&depths[1])
        .map(|(a, b)| f64::from((a - b).abs()))
        .sum::<f64>()
        / n;
    assert!(mean > 0.0, "f16 volumes changed nothing: not run?");
    assert!(mean < 0.01, "mean |f16 - f32| {mean} m");
}
