//! `adr-mvs eval` on hand-made prediction and GT trees: numbers, layout, resizing, bad input.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod support;

use adr_mvs_host_sim::camera::{format_whu_camera, WhuCamera};
use adr_mvs_host_sim::cli::eval::{
    core_grid_path, evaluate, prediction_path, report_json, run, EvalArgs,
};
use adr_mvs_host_sim::dataset::{write_bytes, write_depth_png, DepthMap, WhuLayout};
use adr_mvs_host_sim::{pfm, SimError};
use std::path::{Path, PathBuf};
use support::TempDir;

const W: usize = 8;
const H: usize = 4;

fn map(w: usize, h: usize, f: impl Fn(usize, usize) -> f32) -> DepthMap {
    DepthMap {
        width: w,
        height: h,
        data: (0..w * h).map(|i| f(i % w, i / w)).collect(),
    }
}

/// Writes GT depth + camera (range [100, 200], interval 0.25) for `set/view/000000`.
fn write_gt(root: &Path, set: &str, view: usize, depth: &DepthMap) {
    let layout = WhuLayout::new(root);
    write_depth_png(&layout.depth(set, view, "000000"), depth).unwrap();
    let mut t_wc = [[0.0; 4]; 4];
    for (i, row) in t_wc.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    t_wc[2][3] = 300.0;
    let cam = WhuCamera {
        t_wc,
        f: 100.0,
        x0: 3.5,
        y0: 1.5,
        d_min: 100.0,
        d_max: 200.0,
        interval: 0.25,
        location: vec![],
    };
    write_bytes(
        &layout.cam(set, view, "000000"),
        format_whu_camera(&cam).as_bytes(),
    )
    .unwrap();
}

fn write_pred_pfm(root: &Path, set: &str, view: usize, depth: &DepthMap) -> PathBuf {
    let path = prediction_path(root, set, view, "000000", "pfm");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    pfm::write(&path, depth).unwrap();
    path
}

/// Two scored views and one with an all-invalid GT.
fn standard_case(tag: &str) -> (TempDir, TempDir) {
    let gt = TempDir::new(&format!("{tag}-gt"));
    let pred = TempDir::new(&format!("{tag}-pred"));
    // View 0: GT 150 everywhere except column 0 (invalid 0) and column 1 (250, outside).
    let g0 = map(W, H, |x, _| match x {
        0 => 0.0,
        1 => 250.0,
        _ => 150.0,
    });
    // Prediction: +0.5 m in columns 2..5, +1 m in 5..8 -> 12 px at 0.5, 12 px at 1.0.
    let p0 = map(W, H, |x, _| if x < 5 { 150.5 } else { 151.0 });
    write_gt(&gt.0, "a", 0, &g0);
    write_pred_pfm(&pred.0, "a", 0, &p0);
    // View 1: all within 0.25 m exactly 0.125.
    let g1 = map(W, H, |_, _| 160.0);
    write_gt(&gt.0, "a", 1, &g1);
    write_pred_pfm(&pred.0, "a", 1, &map(W, H, |_, _| 160.125));
    // Set b, view 0: GT all invalid.
    write_gt(&gt.0, "b", 0, &map(W, H, |_, _| 0.0));
    write_pred_pfm(&pred.0, "b", 0, &map(W, H, |_, _| 150.0));
    (gt, pred)
}

fn close(what: &str, got: f64, want: f64) {
    assert!((got - want).abs() < 1e-6, "{what}: {got} vs {want}");
}

/// `text` parsed as JSON (the test fails with the text where it is not JSON).
fn parse_json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

#[test]
fn per_image_and_mean_metrics() {
    let (gt, pred) = standard_case("std");
    let rep = evaluate(&pred.0, &gt.0, false).unwrap();
    let names: Vec<&str> = rep.rows.iter().map(|r| r.name.as_str()).collect();
    assert_eq!(names, ["a/0/000000", "a/1/000000", "b/0/000000"]);
    let m0 = rep.rows[0].metrics;
    assert_eq!(m0.valid_pixels, 24);
    close("mae 0", m0.mae_m, 0.75);
    close("0.6 0", m0.within_0_6m, 0.5);
    close("3i 0", m0.within_3_interval, 0.5); // 3 intervals = 0.75 m
    let m1 = rep.rows[1].metrics;
    close("mae 1", m1.mae_m, 0.125);
    close("0.6 1", m1.within_0_6m, 1.0);
    assert_eq!(rep.rows[2].metrics.valid_pixels, 0);
    assert_eq!((rep.mean.images, rep.mean.scored_images), (3, 2));
    close("mean mae", rep.mean.mae_m, (0.75 + 0.125) / 2.0);
    close("mean 0.6", rep.mean.within_0_6m, 0.75);
    close("mean 3i", rep.mean.within_3_interval, 0.75);

    let json = parse_json(&report_json(&rep));
    assert_eq!(json["mae_m"], 0.4375, "{json}");
    assert_eq!(json["within_0_6m"], 0.75, "{json}");
    assert_eq!(json["within_3_interval"], 0.75, "{json}");
    assert_eq!(
        json["images"][2],
        serde_json::json!({"name": "b/0/000000", "mae_m": null, "within_0_6m": null,
            "within_3_interval": null, "valid_pixels": 0, "seam_ratio": null}),
        "undefined metrics are null"
    );
    // Top-level keys in the documented order (the table's), read off the text itself.
    let text = report_json(&rep);
    let at = |key: &str| text.find(&format!("\n  \"{key}\": ")).unwrap_or(usize::MAX);
    let order = [
        "mae_m",
        "within_0_6m",
        "within_3_interval",
        "images_scored",
        "images_with_mae",
        "seam_ratio",
        "seam_border_step_m",
        "seam_interior_step_m",
        "images",
        "skipped",
    ];
    assert!(order.windows(2).all(|k| at(k[0]) < at(k[1])), "{text}");
    assert_eq!(json.as_object().map(|o| o.len()), Some(order.len()));
    // No tile grids beside the predictions: no seam measure.
    assert!(rep.seams.is_none() && rep.rows.iter().all(|r| r.seams.is_none()));
    assert!(json["seam_ratio"].is_null(), "{json}");
}

#[test]
fn seams_are_measured_where_a_tile_grid_sits_beside_the_prediction() {
    let (gt, pred) = standard_case("seams");
    // View a/0's prediction steps by 0.5 m at x = 5: a grid with a core border there shows
    // it as a seam; one with the border elsewhere does not.
    let grid = |x: usize| format!("# grid\nsize {W} {H}\n0 0 {x} {H}\n{x} 0 {} {H}\n", W - x);
    let path = core_grid_path(&pred.0, "a", 0, "000000");
    write_bytes(&path, grid(5).as_bytes()).unwrap();
    let rep = evaluate(&pred.0, &gt.0, false).unwrap();
    let at_step = rep.rows[0].seams.unwrap();
    assert_eq!(at_step.border_pairs, H as u64);
    assert!((at_step.border_step_m() - 0.5).abs() < 1e-9);
    assert_eq!(at_step.interior_sum_m, 0.0);
    assert!(at_step.ratio().is_nan(), "flat interior: ratio undefined");
    assert!(rep.rows[1].seams.is_none());
    assert_eq!(rep.seams, Some(at_step));
    let json = parse_json(&report_json(&rep));
    assert_eq!(json["seam_border_step_m"], 0.5, "{json}");

    write_bytes(&path, grid(3).as_bytes()).unwrap();
    let elsewhere = evaluate(&pred.0, &gt.0, false).unwrap().rows[0]
        .seams
        .unwrap();
    assert_eq!(elsewhere.border_step_m(), 0.0);
    assert!(elsewhere.interior_step_m() > 0.0);
    assert_eq!(elsewhere.ratio(), 0.0);

    // A grid for another size or a malformed one is an error naming the grid file.
    for bad in [
        format!("size {} {H}\n0 0 1 1\n", W + 1),
        "size 1\n".to_string(),
    ] {
        write_bytes(&path, bad.as_bytes()).unwrap();
        let err = evaluate(&pred.0, &gt.0, false).unwrap_err();
        assert!(err.to_string().contains("Tiles"), "{err}");
    }
}

#[test]
fn cli_writes_json_and_csv() {
    let (gt, pred) = standard_case("cli");
    let json = pred.0.join("m.json");
    let csv = pred.0.join("m.csv");
    run(&EvalArgs {
        pred: pred.0.clone(),
        gt: gt.0.clone(),
        json: Some(json.clone()),
        csv: Some(csv.clone()),
        skip_missing: false,
    })
    .unwrap();
    let j = parse_json(&std::fs::read_to_string(&json).unwrap());
    assert_eq!(j["images"].as_array().map(Vec::len), Some(3), "{j}");
    assert_eq!(j["images"][0]["valid_pixels"], 24, "{j}");
    let c = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = c.lines().collect();
    assert_eq!(
        lines[0],
        "name,valid_pixels,mae_m,within_0_6m,within_3_interval"
    );
    assert_eq!(lines[1], "a/0/000000,24,0.75,0.5,0.5");
    assert_eq!(lines[3], "b/0/000000,0,,,");
    assert_eq!(lines[4], "mean,,0.4375,0.75,0.75");
}

#[test]
fn half_size_png_prediction_is_upsampled() {
    let gt = TempDir::new("half-gt");
    let pred = TempDir::new("half-pred");
    // GT: a ramp along x at the GT size; prediction: the same ramp sampled at half size.
    // Bilinear upsampling with half-pixel centres reproduces the ramp except in the two
    // border columns, where it clamps (error 0.5 * slope there).
    let slope = 2.0f32;
    let g = map(W, H, |x, _| 150.0 + slope * x as f32);
    write_gt(&gt.0, "s", 0, &g);
    let p = map(W / 2, H / 2, |x, _| 150.0 + slope * (2.0 * x as f32 + 0.5));
    let path = prediction_path(&pred.0, "s", 0, "000000", "png");
    write_depth_png(&path, &p).unwrap();
    let rep = evaluate(&pred.0, &gt.0, false).unwrap();
    let m = rep.rows[0].metrics;
    assert_eq!(m.valid_pixels, W * H);
    // Border columns (2 of 8) have error 0.5 * slope = 1.0 m; the rest 0.
    close("mae", m.mae_m, 2.0 / 8.0);
    close("0.6", m.within_0_6m, 6.0 / 8.0);
}

fn expect_err(pred: &Path, gt: &Path) -> SimError {
    match evaluate(pred, gt, false) {
        Err(e) => e,
        Ok(r) => panic!("expected an error, got {r:?}"),
    }
}

#[test]
fn missing_prediction_names_the_file_unless_skipped() {
    let (gt, pred) = standard_case("miss");
    let gone = prediction_path(&pred.0, "a", 1, "000000", "pfm");
    std::fs::remove_file(&gone).unwrap();
    let e = expect_err(&pred.0, &gt.0);
    assert!(matches!(e, SimError::Missing { .. }), "{e}");
    assert!(e.to_string().contains(&gone.display().to_string()), "{e}");
    let rep = evaluate(&pred.0, &gt.0, true).unwrap();
    assert_eq!(rep.rows.len(), 2);
    assert_eq!(rep.skipped, ["a/1/000000"]);
}

#[test]
fn size_mismatch_and_bad_pfm_are_format_errors() {
    let (gt, pred) = standard_case("size");
    let path = write_pred_pfm(&pred.0, "a", 1, &map(W, H + 1, |_, _| 160.0));
    let e = expect_err(&pred.0, &gt.0);
    let s = e.to_string();
    assert!(matches!(e, SimError::Format { .. }), "{s}");
    assert!(
        s.contains(&path.display().to_string()) && s.contains("size mismatch"),
        "{s}"
    );

    std::fs::write(&path, b"P7\n8 4\n-1\n").unwrap();
    let e = expect_err(&pred.0, &gt.0);
    let s = e.to_string();
    assert!(
        s.contains(&path.display().to_string()) && s.contains("not a PFM"),
        "{s}"
    );
}

#[test]
fn empty_or_missing_folders_are_named() {
    let (gt, pred) = standard_case("empty");
    let nowhere = pred.0.join("nothing-here");
    let e = expect_err(&nowhere, &gt.0);
    assert!(matches!(e, SimError::Missing { .. }) && e.to_string().contains("nothing-here"));
    let e = expect_err(&pred.0, &nowhere);
    assert!(matches!(e, SimError::Missing { .. }) && e.to_string().contains("Depths"));
    // A GT Depths folder with no depth file.
    let empty_gt = TempDir::new("empty-gt2");
    std::fs::create_dir_all(empty_gt.0.join("Depths/a/0")).unwrap();
    let e = expect_err(&pred.0, &empty_gt.0);
    assert!(matches!(e, SimError::Missing { .. }), "{e}");
    // An empty prediction tree: the first GT view's prediction is missing.
    let empty_pred = TempDir::new("empty-pred2");
    std::fs::create_dir_all(empty_pred.0.join("Depths")).unwrap();
    let e = expect_err(&empty_pred.0, &gt.0);
    assert!(e.to_string().contains("a/0/000000"), "{e}");
    // With skipping, nothing is left to score.
    assert!(evaluate(&empty_pred.0, &gt.0, true).is_err());
    // A GT view without its camera file.
    std::fs::remove_file(WhuLayout::new(&gt.0).cam("a", 1, "000000")).unwrap();
    let e = expect_err(&pred.0, &gt.0);
    assert!(
        matches!(e, SimError::Missing { .. }) && e.to_string().contains("Cams"),
        "{e}"
    );
}

#[test]
fn an_all_nan_prediction_is_scored_but_said_to_be_out_of_the_mae_mean() {
    let (gt, pred) = standard_case("all-nan");
    // View a/1 (GT 160 m everywhere, in the mask) predicted as NaN throughout.
    write_pred_pfm(&pred.0, "a", 1, &map(W, H, |_, _| f32::NAN));
    let rep = evaluate(&pred.0, &gt.0, false).unwrap();
    let m = rep.mean;
    assert_eq!((m.images, m.scored_images, m.mae_images), (3, 2, 1));
    assert!(rep.rows[1].metrics.mae_m.is_nan());
    assert_eq!(rep.rows[1].metrics.within_0_6m, 0.0);
    close("mean mae", m.mae_m, 0.75);
    let table = adr_mvs_host_sim::cli::eval::report_table(&rep);
    assert!(
        table.contains("MAE mean over 1 of 2 scored images"),
        "{table}"
    );
    let json = parse_json(&report_json(&rep));
    assert_eq!(json["images_with_mae"], 1, "{json}");
    // The binary: exit 0, the same line, and the JSON with all three rows.
    let json_path = pred.0.join("eval.json");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_adr-mvs"))
        .arg("eval")
        .arg("--pred")
        .arg(&pred.0)
        .arg("--gt")
        .arg(&gt.0)
        .arg("--json")
        .arg(&json_path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    assert!(
        stdout.contains("MAE mean over 1 of 2 scored images"),
        "{stdout}"
    );
    assert!(stdout.contains("2/3"), "{stdout}");
    let json = parse_json(&std::fs::read_to_string(&json_path).unwrap());
    assert_eq!(json["images"].as_array().unwrap().len(), 3, "{json}");
    assert_eq!(json["images_scored"], 2, "{json}");
    // Without such an image the table has no such line.
    let (gt, pred) = standard_case("all-nan-none");
    let table =
        adr_mvs_host_sim::cli::eval::report_table(&evaluate(&pred.0, &gt.0, false).unwrap());
    assert!(!table.contains("MAE mean over"), "{table}");
}
