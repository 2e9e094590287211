//! Mixed precision: `quantize convert --keep / --keep-auto` and `quantize sensitivity`, on a
//! small synthetic dataset through the binary, and the layer grouping they share.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use adr_mvs_kernel::blob::Blob;
use adr_mvs_kernel::weights::DType;
use adr_mvs_quantize::aligned::AlignedBytes;
use adr_mvs_quantize::convert::{convert, Precision};
use adr_mvs_quantize::float::read_export;
use adr_mvs_quantize::sensitivity::{layer_group, network_order, quantisable_layers};
use common::dataset;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn export() -> PathBuf {
    common::models().join("edge.safetensors")
}

const TILES: [&str; 8] = [
    "--tile-core",
    "24",
    "--halo",
    "8",
    "--source-extra",
    "64",
    "--threads",
    "2",
];

fn quantize(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_quantize"))
        .args(args)
        .output()
        .unwrap()
}

fn dtypes(path: &Path) -> Vec<(String, DType)> {
    let bytes = AlignedBytes::new(&std::fs::read(path).unwrap());
    let blob = Blob::parse(bytes.as_bytes()).unwrap();
    blob.tensors()
        .map(|t| (t.name().to_string(), t.dtype()))
        .collect()
}

fn text(o: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn layers_group_a_convolution_with_its_offsets_and_run_in_network_order() {
    assert_eq!(layer_group("stage1.reg.conv2.weight"), "stage1.reg.conv2");
    assert_eq!(
        layer_group("stage1.reg.conv2.offset.weight"),
        "stage1.reg.conv2"
    );
    assert_eq!(layer_group("stage3.drp.dpm1.fc1.weight"), "stage3.drp.dpm1");
    assert_eq!(layer_group("fpn.conv1.2.weight"), "fpn");
    assert_eq!(layer_group("ndr.rd0.weight"), "ndr");
    assert_eq!(layer_group("other.thing.weight"), "other.thing");
    assert!(network_order("fpn") < network_order("stage1.drp.mfe"));
    assert!(network_order("stage1.drp.dpm2") < network_order("view_weight"));
    assert!(network_order("view_weight") < network_order("stage1.reg.conv0"));
    assert!(network_order("stage1.reg.conv9") < network_order("stage1.reg.conv11"));
    assert!(network_order("stage1.reg.prob") < network_order("stage2.drp.mfe"));
    assert!(network_order("stage3.reg.prob") < network_order("ndr"));

    let model = read_export(&std::fs::read(export()).unwrap()).unwrap();
    let layers = quantisable_layers(&model, DType::I8);
    // FPN, 3 x (3 DRP blocks + 11 U-Net layers), view weights, NDR.
    assert_eq!(layers.len(), 1 + 3 * 14 + 1 + 1);
    assert_eq!(layers[0].0, "fpn");
    assert_eq!(layers.last().unwrap().0, "ndr");
    // Every weight tensor int8 would touch is in exactly one layer.
    let touched = model
        .tensors
        .iter()
        .filter(|t| t.shape.len() >= 2 && !t.name.ends_with(".bias"))
        .count();
    assert_eq!(layers.iter().map(|l| l.1).sum::<usize>(), touched);

    let p = Precision {
        default: DType::I8,
        keep: vec!["stage1.reg.conv2".into()],
        keep_dtype: DType::F16,
    };
    assert!(p.keeps("stage1.reg.conv2.weight"));
    assert!(p.keeps("stage1.reg.conv2"));
    assert!(!p.keeps("stage1.reg.conv22.weight"));
    assert_eq!(p.requested("stage1.reg.conv3.weight"), DType::I8);
}

#[test]
fn keep_stores_the_named_layer_in_the_keep_dtype_and_refuses_an_unknown_one() {
    let dir = std::env::temp_dir().join(format!("adr-qkeep-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("mixed.blob");
    let e = export();
    let run = quantize(&[
        "convert",
        "--in",
        e.to_str().unwrap(),
        "--dtype",
        "int8",
        "--keep",
        "stage1.reg.conv2",
        "--keep",
        "ndr",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    assert!(text(&run).contains("kept in f16: stage1.reg.conv2, ndr"));
    let model = read_export(&std::fs::read(&e).unwrap()).unwrap();
    let stored = dtypes(&out);
    assert_eq!(stored.len(), model.tensors.len());
    for t in &model.tensors {
        let vector = t.shape.len() < 2 || t.name.ends_with(".bias");
        let kept = t.name.starts_with("stage1.reg.conv2.") || t.name.starts_with("ndr.");
        let want = match (vector, kept) {
            (true, _) => DType::F32,
            (false, true) => DType::F16,
            (false, false) => DType::I8,
        };
        let got = stored.iter().find(|(n, _)| *n == t.name).unwrap().1;
        assert_eq!(got, want, "{}", t.name);
    }

    let bad = quantize(&[
        "convert",
        "--in",
        e.to_str().unwrap(),
        "--dtype",
        "int8",
        "--keep",
        "stage1.reg.conv",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(
        text(&bad).contains("--keep stage1.reg.conv: no tensor"),
        "{}",
        text(&bad)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sensitivity_ranks_every_layer_and_keep_auto_meets_its_budget() {
    let data = dataset("auto");
    let e = export();
    let json = data.join("sens.json");
    let mut args = vec![
        "sensitivity",
        "--in",
        e.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ];
    args.extend(TILES);
    let run = quantize(&args);
    assert!(run.status.success(), "{}", text(&run));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let layers = j["layers"].as_array().unwrap();
    assert_eq!(layers.len(), 45);
    assert_eq!(layers[0]["layer"], "fpn");
    for l in layers {
        assert!(
            l["alone"]["mean_abs_delta_cm"].as_f64().unwrap() >= 0.0,
            "{l}"
        );
    }
    let ranked = j["most_sensitive_first"].as_array().unwrap();
    assert_eq!(ranked.len(), 45);
    let mean = |name: &serde_json::Value| {
        layers.iter().find(|l| &l["layer"] == name).unwrap()["alone"]["mean_abs_delta_cm"]
            .as_f64()
            .unwrap()
    };
    for w in ranked.windows(2) {
        assert!(mean(&w[0]) >= mean(&w[1]));
    }

    // A budget the pure int8 blob already meets keeps nothing: the blob is the int8 one.
    let out = data.join("loose.blob");
    let mut loose = vec![
        "convert",
        "--in",
        e.to_str().unwrap(),
        "--dtype",
        "int8",
        "--keep-auto",
        "1000",
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    loose.extend(TILES);
    let run = quantize(&loose);
    assert!(run.status.success(), "{}", text(&run));
    let model = read_export(&std::fs::read(&e).unwrap()).unwrap();
    assert_eq!(
        std::fs::read(&out).unwrap(),
        convert(&model, DType::I8).unwrap().0
    );

    // A budget of zero with f32 kept layers is met only once every layer is kept, and the
    // blob is then the f32 one, bit for bit.
    let out = data.join("exact.blob");
    let steps = data.join("steps.json");
    let mut exact = vec![
        "convert",
        "--in",
        e.to_str().unwrap(),
        "--dtype",
        "int8",
        "--keep-auto",
        "0",
        "--keep-dtype",
        "f32",
        "--data",
        data.to_str().unwrap(),
        "--json",
        steps.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    exact.extend(TILES);
    let run = quantize(&exact);
    assert!(run.status.success(), "{}", text(&run));
    assert_eq!(
        std::fs::read(&out).unwrap(),
        convert(&model, DType::F32).unwrap().0
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&steps).unwrap()).unwrap();
    let steps = s["steps"].as_array().unwrap();
    let last = steps.last().unwrap();
    assert_eq!(last["mean_abs_delta_cm"].as_f64().unwrap(), 0.0, "{last}");
    // Each step keeps one more layer, most sensitive first.
    for (i, st) in steps.iter().enumerate() {
        assert_eq!(st["keep"].as_array().unwrap().len(), i);
    }
    let _ = std::fs::remove_dir_all(&data);
}
