//! `quantize check --data`: a blob against its reference on a small synthetic dataset, end to
//! end through the binary (exit codes, the table, the JSON, the gates).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_host_sim::synth::{write_dataset, SynthConfig};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn models() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models")
}

/// A 96 x 64 scene with one reference view (the middle one).
fn dataset(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("adr-qcheck-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = SynthConfig {
        scenes: 1,
        width: 96,
        height: 64,
        ..SynthConfig::test_preset()
    };
    write_dataset(&cfg, &dir, |_| {}).unwrap();
    std::fs::write(dir.join("pair.txt"), "1\n1\n2 0 2\n").unwrap();
    dir
}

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
