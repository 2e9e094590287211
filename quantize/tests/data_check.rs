//! `quantize check --data`: a blob against its reference on a small synthetic dataset, end to
//! end through the binary (exit codes, the table, the JSON, the gates).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{dataset, models};
use std::path::Path;
use std::process::{Command, Output};

fn check(reference: &Path, blob: &Path, data: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_quantize"))
        .arg("check")
        .arg("--in")
        .arg(reference)
        .arg("--blob")
        .arg(blob)
        .arg("--data")
        .arg(data)
        .args([
            "--tile-core",
            "24",
            "--halo",
            "8",
            "--source-extra",
            "64",
            "--threads",
            "2",
        ])
        .args(extra)
        .output()
        .unwrap()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn int8_against_the_export_reports_deltas_and_gt_scores_and_the_gates_bite() {
    let data = dataset("int8");
    let out = data.join("check.json");
    let export = models().join("edge.safetensors");
    let int8 = models().join("edge.int8.blob");
    let run = check(&export, &int8, &data, &["--json", out.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    // The weight table, then the end-to-end table.
    assert!(stdout.contains("tensors, 0 not ok"), "{stdout}");
    assert!(stdout.contains("end to end over 1 view(s)"), "{stdout}");
    let j = json(&out);
    let v = &j["views"][0];
    assert_eq!(v["view"], "scene000/1/000000");
    assert_eq!(
        v["pixels"].as_u64().unwrap() + v["validity_changed"].as_u64().unwrap(),
        96 * 64
    );
    let d = &v["depth_delta_m"];
    let (p50, p90, p99, max) = (
        d["p50"].as_f64().unwrap(),
        d["p90"].as_f64().unwrap(),
        d["p99"].as_f64().unwrap(),
        d["max"].as_f64().unwrap(),
    );
    // int8 moves the depth, but by centimetres, not metres; percentiles are ordered.
    assert!(p50 > 0.0 && p50 <= p90 && p90 <= p99 && p99 <= max, "{d}");
    assert!(p99 < 2.0, "{d}");
    let gt = &v["gt"];
    let (a, b) = (
        gt["reference"]["mae_m"].as_f64().unwrap(),
        gt["quantised"]["mae_m"].as_f64().unwrap(),
    );
    let delta = j["mae_delta_cm"].as_f64().unwrap();
    assert!(((b - a) * 100.0 - delta).abs() < 1e-9, "{j}");

    // A gate below what was measured fails with exit 3 and says which.
    let tight = check(&export, &int8, &data, &["--max-p99-delta-cm", "0.001"]);
    assert_eq!(tight.status.code(), Some(3));
    let err = String::from_utf8_lossy(&tight.stderr);
    assert!(
        err.contains("p99 |depth delta|") && err.contains("exceeds 0.001 cm"),
        "{err}"
    );
    let loose = check(
        &export,
        &int8,
        &data,
        &["--max-p99-delta-cm", "1000", "--max-mae-delta-cm", "1000"],
    );
    assert!(
        loose.status.success(),
        "{}",
        String::from_utf8_lossy(&loose.stderr)
    );
    let _ = std::fs::remove_dir_all(&data);
}

#[test]
fn a_blob_against_itself_changes_nothing_and_a_reference_blob_needs_data() {
    let data = dataset("self");
    let out = data.join("check.json");
    let f32_blob = models().join("edge.f32.blob");
    let run = check(
        &f32_blob,
        &f32_blob,
        &data,
        &[
            "--json",
            out.to_str().unwrap(),
            "--max-p99-delta-cm",
            "0",
            "--max-mae-delta-cm",
            "0",
        ],
    );
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let j = json(&out);
    let v = &j["views"][0];
    assert_eq!(v["depth_delta_m"]["max"].as_f64().unwrap(), 0.0);
    assert_eq!(v["confidence_delta"]["p99"].as_f64().unwrap(), 0.0);
    assert_eq!(j["mae_delta_cm"].as_f64().unwrap(), 0.0);
    // Every intermediate is the same bits: no error anywhere, no step to point at.
    let layers = j["layers"]["layers"].as_array().unwrap();
    // Three views' features, 16 names per stage, D_ref.
    assert_eq!(layers.len(), 3 + 3 * 16 + 1, "{}", j["layers"]);
    for l in layers {
        assert!(l["elems"].as_u64().unwrap() > 0, "{l}");
        assert_eq!(l["mean_rel_l2"].as_f64(), Some(0.0), "{l}");
        assert_eq!(l["max_abs"].as_f64(), Some(0.0), "{l}");
        assert!(l["snr_db"].is_null(), "{l}");
    }
    assert!(j["layers"]["largest_step"].is_null(), "{}", j["layers"]);

    // Without --data a reference blob has nothing to compare weights with.
    let no_data = Command::new(env!("CARGO_BIN_EXE_quantize"))
        .args(["check", "--reference"])
        .arg(&f32_blob)
        .arg("--blob")
        .arg(&f32_blob)
        .output()
        .unwrap();
    assert_eq!(no_data.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&no_data.stderr).contains("needs --data"));

    // A dataset that is not there is named.
    let missing = check(&f32_blob, &f32_blob, &data.join("nope"), &[]);
    assert_eq!(missing.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("nope"));
    let _ = std::fs::remove_dir_all(&data);
}

#[test]
fn a_damaged_layer_is_the_one_the_per_layer_table_points_at_and_the_gate_fails() {
    use adr_mvs_kernel::weights::DType;
    use adr_mvs_quantize::convert::convert;
    use adr_mvs_quantize::float::read_export;

    let data = dataset("damaged");
    let out = data.join("check.json");
    let export = models().join("edge.safetensors");
    // An int8 blob whose stage-1 conv2 weights are twice what they should be, as a
    // quantisation scale off by 2x gives.
    let mut model = read_export(&std::fs::read(&export).unwrap()).unwrap();
    let damaged = "stage1.reg.conv2.weight";
    let t = model
        .tensors
        .iter_mut()
        .find(|t| t.name == damaged)
        .unwrap();
    for v in &mut t.data {
        *v *= 2.0;
    }
    let (bytes, _) = convert(&model, DType::I8).unwrap();
    let blob = data.join("damaged.int8.blob");
    std::fs::write(&blob, bytes).unwrap();

    let run = check(
        &export,
        &blob,
        &data,
        &["--json", out.to_str().unwrap(), "--max-p99-delta-cm", "50"],
    );
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert_eq!(run.status.code(), Some(3), "{stdout}");
    // The weight table flags the tensor, the data gate the depth (on this small scene the
    // damage happens to lower the MAE, so the per-pixel gate is the one that bites).
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("1 tensor(s) not ok") && err.contains("p99 |depth delta|"),
        "{err}\n{stdout}"
    );
    let j = json(&out);
    assert_eq!(
        j["layers"]["largest_step"], "stage1.reg.conv2",
        "{}",
        j["layers"]
    );
    let layers = j["layers"]["layers"].as_array().unwrap();
    let at = layers
        .iter()
        .position(|l| l["name"] == "stage1.reg.conv2")
        .unwrap();
    let rel = |i: usize| layers[i]["mean_rel_l2"].as_f64().unwrap();
    // Before it only int8 rounding (about 1 %); at it the doubled layer.
    assert!(rel(at - 1) < 0.05, "{}", layers[at - 1]);
    assert!(rel(at) > 0.3, "{}", layers[at]);
    assert!(stdout.contains("stage1.reg.conv2") && stdout.contains("<- largest step"));
    let _ = std::fs::remove_dir_all(&data);
}
