//! `quantize convert / inspect / check` against safetensors exports built here with the
//! `safetensors` crate (names, shapes and metadata as `train/adrmvs/export.py` writes them).
//! Oracles are independent f64 computations: the f16 half-ulp bound from the value's binade,
//! the int8 scale `max|w| / 127` per output channel.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::blob::{Architecture, Blob, ModelConfig, NAME_LEN};
use adr_mvs_kernel::weights::DType;
use adr_mvs_quantize::aligned::AlignedBytes;
use adr_mvs_quantize::convert::{convert, storage_dtype, ConvertError};
use adr_mvs_quantize::float::{metadata_for, read_export, FloatModel, ReadError, CONFIG_KEYS};
use adr_mvs_quantize::report::{check, inspect, Status};
use adr_mvs_quantize::{write_blob, TensorSpec, WriteError};
use safetensors::tensor::TensorView;
use safetensors::Dtype;
use std::collections::HashMap;
use std::path::PathBuf;
use std::process::Command;

/// SplitMix64, seeded.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [-1, 1).
    fn signed(&mut self) -> f32 {
        ((self.next_u64() >> 40) as f32 / (1u64 << 23) as f32) - 1.0
    }
}

const EDGE: ModelConfig = ModelConfig {
    architecture: Architecture::Edge,
    feature_channels: 8,
    drp_channels: 8,
    unet_base_channels: 4,
    candidates: [48, 32, 8],
    volumes: adr_mvs_kernel::ops::volume::VolumeFormat::F32,
    ndr_channels: 4,
};

/// (name, shape) of the test export: realistic names and layouts from docs/architecture.md.
const LAYOUT: [(&str, &[usize]); 10] = [
    ("fpn.conv0.0.weight", &[8, 3, 3, 3]),
    ("fpn.conv0.0.bias", &[8]),
    ("stage1.reg.conv0.weight", &[8, 9, 3, 1, 1]),
    ("stage1.reg.conv0.bias", &[8]),
    ("stage1.reg.conv0.offset.weight", &[18, 3, 3, 3]),
    ("stage1.reg.conv0.offset.bias", &[18]),
    ("stage1.drp.dpm1.q.weight", &[8, 8]),
    ("stage1.drp.dpm1.q.bias", &[8]),
    ("stage1.drp.dpm1.norm.weight", &[8]),
    ("stage1.drp.dpm1.norm.bias", &[8]),
];

/// Seeded values with a different magnitude per output channel (1e-3 .. 1e2), one all-zero
/// channel in the first weight, and values around f16 rounding midpoints.
fn values(seed: u64, name: &str, shape: &[usize]) -> Vec<f32> {
    let mut rng = Rng(seed ^ (name.len() as u64 * 0x1234_5678));
    let n: usize = shape.iter().product();
    let per = n / shape[0];
    (0..n)
        .map(|i| {
            let ch = i / per;
            if name == "fpn.conv0.0.weight" && ch == 2 {
                return 0.0;
            }
            let magnitude = 10f32.powi((ch % 6) as i32 - 3);
            rng.signed() * magnitude
        })
        .collect()
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// A safetensors file from (name, dtype, shape, raw bytes) and metadata.
fn safetensors_file(
    tensors: &[(String, Dtype, Vec<usize>, Vec<u8>)],
    md: Option<HashMap<String, String>>,
) -> Vec<u8> {
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|(n, d, s, b)| (n.clone(), TensorView::new(*d, s.clone(), b).unwrap()))
        .collect();
    safetensors::serialize(views, md).unwrap()
}

fn float_tensors(seed: u64) -> Vec<(String, Dtype, Vec<usize>, Vec<u8>)> {
    LAYOUT
        .iter()
        .map(|(n, s)| {
            (
                n.to_string(),
                Dtype::F32,
                s.to_vec(),
                f32_bytes(&values(seed, n, s)),
            )
        })
        .collect()
}

fn export(seed: u64) -> Vec<u8> {
    safetensors_file(&float_tensors(seed), Some(metadata_for(&EDGE)))
}

fn export_with(md: HashMap<String, String>) -> Vec<u8> {
    safetensors_file(&float_tensors(1), Some(md))
}

/// Independent f16 bound: half the f16 spacing in the binade of `w` (subnormal spacing 2^-24
/// below 2^-14).
fn f16_half_ulp(w: f64) -> f64 {
    let e = if w == 0.0 {
        -14
    } else {
        (w.abs().log2().floor() as i32).max(-14)
    };
    2f64.powi(e - 10) / 2.0
}

fn blob_of(model: &FloatModel, dtype: DType) -> AlignedBytes {
    let (bytes, _) = convert(model, dtype).unwrap();
    AlignedBytes::new(&bytes)
}

#[test]
fn round_trip_every_dtype() {
    let model = read_export(&export(7)).unwrap();
    assert_eq!(model.config, EDGE);
    assert_eq!(model.tensors.len(), LAYOUT.len());
    for dtype in [DType::F32, DType::F16, DType::I8] {
        let bytes = blob_of(&model, dtype);
        let blob = Blob::parse(bytes.as_bytes()).unwrap();
        assert_eq!(blob.config(), EDGE);
        // Names one to one: same count, every export name present with its shape.
        assert_eq!(blob.len(), LAYOUT.len());
        let mut names: Vec<&str> = blob.tensors().map(|t| t.name()).collect();
        names.sort_unstable();
        let mut want: Vec<&str> = LAYOUT.iter().map(|(n, _)| *n).collect();
        want.sort_unstable();
        assert_eq!(names, want);
        for (name, shape) in LAYOUT {
            let t = blob.tensor(name).unwrap();
            assert_eq!(t.shape(), shape, "{name}");
            let expect_dtype = if shape.len() == 1 { DType::F32 } else { dtype };
            assert_eq!(t.dtype(), expect_dtype, "{name} stored as");
            let orig = &model.tensor(name).unwrap().data;
            let w = t.weights();
            match t.dtype() {
                DType::F32 => {
                    for (i, &o) in orig.iter().enumerate() {
                        assert_eq!(w.get(i).unwrap().to_bits(), o.to_bits(), "{name}[{i}]");
                    }
                }
                DType::F16 => {
                    for (i, &o) in orig.iter().enumerate() {
                        let got = f64::from(w.get(i).unwrap());
                        let o = f64::from(o);
                        assert!(
                            (got - o).abs() <= f16_half_ulp(o),
                            "{name}[{i}]: {got} vs {o}"
                        );
                    }
                }
                DType::I8 => {
                    let per = orig.len() / shape[0];
                    assert_eq!(t.scales().len(), shape[0]);
                    for (ch, run) in orig.chunks(per).enumerate() {
                        let max = run.iter().fold(0f64, |m, &v| m.max(f64::from(v).abs()));
                        let scale = if max == 0.0 { 1.0 } else { max / 127.0 };
                        let stored = f64::from(t.scales()[ch]);
                        assert!((stored - scale).abs() <= 1e-6 * scale, "{name} scale {ch}");
                        for (k, &o) in run.iter().enumerate() {
                            let q = t.data_bytes()[ch * per + k] as i8;
                            assert!((-127..=127).contains(&q));
                            let err = (f64::from(q) * stored - f64::from(o)).abs();
                            assert!(
                                err <= scale * (0.5 + 1e-5),
                                "{name}[{ch},{k}]: err {err} scale {scale}"
                            );
                        }
                    }
                }
            }
        }
        // `check` agrees with the oracle above.
        let report = check(&model, &blob);
        assert!(report.passed(), "{}", report.render());
        for r in &report.rows {
            assert_eq!(r.status, Status::Ok);
            if r.dtype == Some(DType::F32) {
                assert_eq!(r.max_abs, 0.0, "{}", r.name);
            }
            if let Some(ratio) = r.int8_err_over_scale {
                assert!(ratio <= 0.5 + 1e-5 && ratio > 0.2, "{}: {ratio}", r.name);
            }
        }
        if dtype != DType::F32 {
            let w = report
                .rows
                .iter()
                .find(|r| r.name == "fpn.conv0.0.weight")
                .unwrap();
            assert!(w.max_abs > 0.0 && w.rel_l2 > 0.0 && w.rel_l2 < 0.05);
        }
        // inspect lists every tensor.
        let listing = inspect(&blob);
        for (name, _) in LAYOUT {
            assert!(listing.contains(name), "{listing}");
        }
    }
}

#[test]
fn dtype_policy_keeps_vectors_and_biases_f32() {
    assert_eq!(storage_dtype(DType::I8, "a.weight", &[8]), DType::F32);
    assert_eq!(storage_dtype(DType::I8, "a.bias", &[8, 2]), DType::F32);
    assert_eq!(storage_dtype(DType::F16, "a.weight", &[8, 2]), DType::F16);
    assert_eq!(
        storage_dtype(DType::I8, "a.weight", &[8, 9, 3, 1, 1]),
        DType::I8
    );
}

#[test]
fn summary_counts_bytes_per_dtype() {
    let model = read_export(&export(3)).unwrap();
    let (bytes, summary) = convert(&model, DType::I8).unwrap();
    assert_eq!(summary.total_bytes, bytes.len());
    assert_eq!(summary.tensors(), LAYOUT.len());
    let weights: Vec<_> = LAYOUT.iter().filter(|(_, s)| s.len() > 1).collect();
    let i8 = summary.per_dtype[2].1;
    assert_eq!(i8.tensors, weights.len());
    let values: usize = weights
        .iter()
        .map(|(_, s)| s.iter().product::<usize>())
        .sum();
    let channels: usize = weights.iter().map(|(_, s)| s[0]).sum();
    assert_eq!(i8.values, values);
    assert_eq!(i8.bytes, values + 4 * channels);
    let f32 = summary.per_dtype[0].1;
    assert_eq!(f32.tensors, LAYOUT.len() - weights.len());
    assert_eq!(f32.bytes, 4 * f32.values);
    assert_eq!(summary.per_dtype[1].1.tensors, 0);
}

#[test]
fn check_reports_missing_extra_reshaped_and_out_of_bound() {
    let model = read_export(&export(5)).unwrap();
    let bytes = blob_of(&model, DType::F16);
    let blob = Blob::parse(bytes.as_bytes()).unwrap();

    let mut other = model.clone();
    other.tensors.retain(|t| t.name != "fpn.conv0.0.bias");
    other.tensors.push(adr_mvs_quantize::float::FloatTensor {
        name: "ndr.r1.weight".into(),
        shape: vec![1, 4, 3, 3],
        data: vec![0.5; 36],
    });
    let q = other
        .tensors
        .iter_mut()
        .find(|t| t.name == "stage1.drp.dpm1.q.weight")
        .unwrap();
    q.shape = vec![4, 16];
    other.config.ndr_channels = 8;
    let report = check(&other, &blob);
    assert!(!report.passed());
    assert!(!report.config_matches);
    let status = |n: &str| report.rows.iter().find(|r| r.name == n).unwrap().status;
    assert_eq!(status("fpn.conv0.0.bias"), Status::Extra);
    assert_eq!(status("ndr.r1.weight"), Status::Missing);
    assert_eq!(status("stage1.drp.dpm1.q.weight"), Status::ShapeMismatch);
    assert_eq!(status("fpn.conv0.0.weight"), Status::Ok);
    assert_eq!(report.failures(), 3);

    // A blob whose f32 values differ from the export by a little: out of the f32 bound.
    let specs: Vec<(String, Vec<usize>, Vec<f32>)> = model
        .tensors
        .iter()
        .map(|t| {
            let mut d = t.data.clone();
            if t.name == "fpn.conv0.0.bias" {
                d[3] += 1e-3;
            }
            (t.name.clone(), t.shape.clone(), d)
        })
        .collect();
    let specs: Vec<TensorSpec<'_>> = specs
        .iter()
        .map(|(n, s, d)| TensorSpec::new(n, s, d, DType::F32))
        .collect();
    let tampered = AlignedBytes::new(&write_blob(&EDGE, &specs).unwrap());
    let report = check(&model, &Blob::parse(tampered.as_bytes()).unwrap());
    let row = report
        .rows
        .iter()
        .find(|r| r.name == "fpn.conv0.0.bias")
        .unwrap();
    assert_eq!(row.status, Status::OutOfBound);
    assert!((row.max_abs - 1e-3).abs() < 1e-5, "{}", row.max_abs);
    assert_eq!(report.failures(), 1);
}

fn read_err(bytes: &[u8]) -> ReadError {
    read_export(bytes).unwrap_err()
}

#[test]
fn every_missing_metadata_key_is_named() {
    for key in CONFIG_KEYS.iter().chain(&["format"]) {
        let mut md = metadata_for(&EDGE);
        md.remove(*key);
        assert_eq!(
            read_err(&export_with(md)),
            ReadError::MissingKey { key },
            "{key}"
        );
    }
    // The ablation switches are optional (the full model by default).
    let mut md = metadata_for(&EDGE);
    md.remove("use_drp");
    md.remove("aggregation");
    assert!(read_export(&export_with(md)).is_ok());
    assert_eq!(
        read_err(&safetensors_file(&float_tensors(1), None)),
        ReadError::NoMetadata
    );
}

#[test]
fn garbled_and_out_of_range_metadata_values_are_named() {
    let cases: [(&str, &str); 8] = [
        ("feature_channels", "eight"),
        ("drp_channels", "-1"),
        ("candidates1", "99999999999"),
        ("ndr_channels", "4.0"),
        ("architecture", "7"),
        ("candidates2", "1"),
        ("unet_base_channels", "0"),
        ("feature_channels", "2000"),
    ];
    for (key, value) in cases {
        let mut md = metadata_for(&EDGE);
        md.insert(key.into(), value.into());
        match read_err(&export_with(md)) {
            ReadError::BadValue {
                key: k, value: v, ..
            } => {
                assert_eq!((k, v.as_str()), (key, value));
            }
            other => panic!("{key}={value}: {other:?}"),
        }
    }
    let mut md = metadata_for(&EDGE);
    md.insert("format".into(), "adrmvs-float-v2".into());
    let e = read_err(&export_with(md));
    assert_eq!(
        e,
        ReadError::UnknownFormat {
            got: "adrmvs-float-v2".into()
        }
    );
    assert!(e.to_string().contains("adrmvs-float-v1"));
    let mut md = metadata_for(&EDGE);
    md.insert("aggregation".into(), "gca".into());
    assert_eq!(
        read_err(&export_with(md)),
        ReadError::Ablation {
            key: "aggregation",
            value: "gca".into()
        }
    );
}

#[test]
fn non_f32_tensors_are_rejected_by_name() {
    for (dtype, size) in [(Dtype::F64, 8), (Dtype::F16, 2), (Dtype::I32, 4)] {
        let mut t = float_tensors(1);
        t.push((
            "fpn.inner1.bias".into(),
            dtype,
            vec![16],
            vec![0u8; 16 * size],
        ));
        let e = read_err(&safetensors_file(&t, Some(metadata_for(&EDGE))));
        match &e {
            ReadError::DType { name, .. } => assert_eq!(name, "fpn.inner1.bias"),
            other => panic!("{dtype:?}: {other:?}"),
        }
        assert!(e.to_string().contains("fpn.inner1.bias"), "{e}");
    }
}

#[test]
fn truncated_and_garbled_files_fail_without_panicking() {
    let good = export(2);
    for len in (0..good.len()).step_by(7).chain([good.len() - 1]) {
        assert!(
            matches!(read_err(&good[..len]), ReadError::Safetensors { .. }),
            "prefix {len}"
        );
    }
    // Flip bytes across the header and length prefix; every outcome must be an Ok or an Err.
    let header_len = usize::try_from(u64::from_le_bytes(good[..8].try_into().unwrap())).unwrap();
    let mut rng = Rng(99);
    for _ in 0..400 {
        let mut bad = good.clone();
        let at = (rng.next_u64() as usize) % (8 + header_len);
        bad[at] = rng.next_u64() as u8;
        let _ = read_export(&bad);
    }
    assert!(read_export(b"").is_err());
    assert!(read_export(&[0xFF; 64]).is_err());
}

#[test]
fn names_longer_than_the_blob_field_are_rejected() {
    let exact = "x".repeat(NAME_LEN);
    let long = "y".repeat(NAME_LEN + 1);
    let mut t = float_tensors(1);
    t.push((exact.clone(), Dtype::F32, vec![2], f32_bytes(&[1.0, 2.0])));
    let model = read_export(&safetensors_file(&t, Some(metadata_for(&EDGE)))).unwrap();
    assert!(convert(&model, DType::I8).is_ok());
    t.push((long.clone(), Dtype::F32, vec![2], f32_bytes(&[1.0, 2.0])));
    let e = read_err(&safetensors_file(&t, Some(metadata_for(&EDGE))));
    assert_eq!(e, ReadError::NameTooLong { name: long });
    assert!(e.to_string().contains("48"), "{e}");
    let nul = vec![("a\0b".to_string(), Dtype::F32, vec![1], f32_bytes(&[1.0]))];
    assert!(matches!(
        read_err(&safetensors_file(&nul, Some(metadata_for(&EDGE)))),
        ReadError::BadName { .. }
    ));
}

#[test]
fn duplicate_names_in_the_header_are_rejected() {
    let md = r#"{"__metadata__":{"format":"adrmvs-float-v1","architecture":"1","feature_channels":"8","drp_channels":"8","unet_base_channels":"4","candidates0":"48","candidates1":"32","candidates2":"8","ndr_channels":"4"},"a.bias":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"a.bias":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}}"#;
    let mut file = (md.len() as u64).to_le_bytes().to_vec();
    file.extend_from_slice(md.as_bytes());
    file.extend_from_slice(&f32_bytes(&[1.0, 2.0]));
    assert_eq!(
        read_err(&file),
        ReadError::DuplicateName {
            name: "a.bias".into()
        }
    );
}

#[test]
fn bad_shapes_and_values_are_rejected() {
    let scalar = vec![("s".to_string(), Dtype::F32, vec![], f32_bytes(&[1.0]))];
    assert!(matches!(
        read_err(&safetensors_file(&scalar, Some(metadata_for(&EDGE)))),
        ReadError::Shape { .. }
    ));
    let empty = vec![("z".to_string(), Dtype::F32, vec![4, 0], vec![])];
    assert!(matches!(
        read_err(&safetensors_file(&empty, Some(metadata_for(&EDGE)))),
        ReadError::Shape { .. }
    ));
    let six = vec![("r".to_string(), Dtype::F32, vec![1; 6], f32_bytes(&[1.0]))];
    assert!(matches!(
        read_err(&safetensors_file(&six, Some(metadata_for(&EDGE)))),
        ReadError::Shape { .. }
    ));
    let nan = vec![(
        "n.weight".to_string(),
        Dtype::F32,
        vec![2, 2],
        f32_bytes(&[1.0, 2.0, f32::NAN, 0.0]),
    )];
    assert_eq!(
        read_err(&safetensors_file(&nan, Some(metadata_for(&EDGE)))),
        ReadError::NonFinite {
            name: "n.weight".into(),
            index: 2
        }
    );
    // Too large for f16: converts as f32 and int8, fails as f16 naming the tensor.
    let big = vec![(
        "b.weight".to_string(),
        Dtype::F32,
        vec![2, 2],
        f32_bytes(&[1.0, 7.0e4, 3.0, 0.0]),
    )];
    let model = read_export(&safetensors_file(&big, Some(metadata_for(&EDGE)))).unwrap();
    assert!(convert(&model, DType::F32).is_ok());
    assert!(convert(&model, DType::I8).is_ok());
    assert_eq!(
        convert(&model, DType::F16).unwrap_err(),
        ConvertError::Write(WriteError::F16Overflow {
            name: "b.weight".into(),
            index: 1
        })
    );
}

// ---------------------------------------------------------------------------------------------
// The binary

fn tmp(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("qconv-{}-{name}", std::process::id()))
}

fn quantize(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_quantize"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn cli_convert_inspect_check() {
    let input = tmp("model.safetensors");
    std::fs::write(&input, export(11)).unwrap();
    let input_s = input.to_str().unwrap();
    for dtype in ["f32", "f16", "int8"] {
        let out = tmp(&format!("model-{dtype}.blob"));
        let out_s = out.to_str().unwrap();
        let (code, stdout, stderr) =
            quantize(&["convert", "--in", input_s, "--dtype", dtype, "--out", out_s]);
        assert_eq!(code, 0, "{stderr}");
        assert!(stdout.contains("10 tensors"), "{stdout}");
        let size = std::fs::metadata(&out).unwrap().len();
        assert!(stdout.contains(&format!("total {size} bytes")), "{stdout}");

        let (code, stdout, stderr) = quantize(&["inspect", "--blob", out_s]);
        assert_eq!(code, 0, "{stderr}");
        assert!(stdout.contains("architecture=edge(1)"), "{stdout}");
        assert!(stdout.contains("stage1.reg.conv0.weight"), "{stdout}");
        assert!(stdout.contains("8x9x3x1x1"), "{stdout}");

        let (code, stdout, stderr) = quantize(&["check", "--in", input_s, "--blob", out_s]);
        assert_eq!(code, 0, "{stdout}{stderr}");
        assert!(stdout.contains("0 not ok"), "{stdout}");
    }

    // check against a different export: names differ -> exit 3.
    let other = tmp("other.safetensors");
    let mut t = float_tensors(11);
    t.pop();
    std::fs::write(&other, safetensors_file(&t, Some(metadata_for(&EDGE)))).unwrap();
    let blob = tmp("model-int8.blob");
    let (code, stdout, stderr) = quantize(&[
        "check",
        "--in",
        other.to_str().unwrap(),
        "--blob",
        blob.to_str().unwrap(),
    ]);
    assert_eq!(code, 3, "{stdout}{stderr}");
    assert!(stdout.contains("EXTRA"), "{stdout}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
}

#[test]
fn an_endless_or_oversized_model_file_is_an_error_not_memory() {
    // /dev/zero never ends: read through the bound, it is refused after 1 GiB + 1 byte, or at
    // once with a lower bound.
    let out = Command::new(env!("CARGO_BIN_EXE_quantize"))
        .args(["inspect", "--blob", "/dev/zero"])
        .env("ADR_MVS_MAX_BLOB_BYTES", "4096")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("/dev/zero")
            && stderr.contains("4096")
            && stderr.contains("ADR_MVS_MAX_BLOB_BYTES"),
        "{stderr}"
    );
    // A regular file over the bound is refused on its length, before it is read.
    let big = tmp("big.safetensors");
    std::fs::write(&big, vec![0u8; 8192]).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_quantize"))
        .args([
            "convert",
            "--in",
            big.to_str().unwrap(),
            "--dtype",
            "f16",
            "--out",
        ])
        .arg(tmp("big.blob"))
        .env("ADR_MVS_MAX_BLOB_BYTES", "4096")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("8192") && stderr.contains("above the limit"),
        "{stderr}"
    );
    assert!(!tmp("big.blob").exists(), "nothing written");
}

#[test]
fn cli_errors_are_one_line_with_non_zero_exit() {
    let missing = tmp("does-not-exist.safetensors");
    let out = tmp("never.blob");
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("truncated.safetensors", export(1)[..100].to_vec()),
        ("garbage.safetensors", vec![0xAB; 300]),
        ("noformat.safetensors", {
            let mut md = metadata_for(&EDGE);
            md.remove("format");
            export_with(md)
        }),
    ];
    let mut paths = vec![(missing.clone(), "does-not-exist")];
    for (name, bytes) in &cases {
        let p = tmp(name);
        std::fs::write(&p, bytes).unwrap();
        paths.push((p, name));
    }
    for (p, what) in &paths {
        let (code, stdout, stderr) = quantize(&[
            "convert",
            "--in",
            p.to_str().unwrap(),
            "--dtype",
            "int8",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(code, 1, "{what}: {stdout}{stderr}");
        assert_eq!(stderr.lines().count(), 1, "{what}: {stderr}");
        assert!(stderr.starts_with("error: "), "{what}: {stderr}");
        assert!(!stderr.contains("panicked"), "{what}: {stderr}");
    }
    assert!(!out.exists());
    let (_, _, stderr) = quantize(&[
        "convert",
        "--in",
        paths[3].0.to_str().unwrap(),
        "--dtype",
        "f16",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(stderr.contains("\"format\""), "{stderr}");

    // inspect of a non-blob.
    let (code, _, stderr) = quantize(&["inspect", "--blob", paths[2].0.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    // unknown dtype: a clap usage error.
    let (code, _, _) = quantize(&["convert", "--in", "a", "--dtype", "bf16", "--out", "b"]);
    assert_eq!(code, 2);
}

/// The weight exports committed on the branch, relative to the workspace root: the trained
/// edge model and the seeded paper model the golden vectors come from. Each must be found by
/// the scan below (so neither can vanish or lose its metadata unnoticed).
const COMMITTED_EXPORTS: [&str; 2] = [
    "models/edge.safetensors",
    "tests/golden/paper-seed0.safetensors",
];

/// Every real export (models/*.safetensors and tests/golden/*.safetensors that are weight
/// exports, plus any named by `ADR_MVS_EXPORT`, colon-separated paths) converts to every dtype,
/// keeps every tensor and passes `check`. The committed exports must be among them, so the
/// count checked is never zero.
#[test]
fn committed_exports_convert_to_every_dtype_and_pass_check() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut files: Vec<PathBuf> = std::env::var("ADR_MVS_EXPORT")
        .map(|v| {
            v.split(':')
                .filter(|s| !s.is_empty())
                .map(PathBuf::from)
                .collect()
        })
        .unwrap_or_default();
    for dir in ["models", "tests/golden"] {
        let entries = std::fs::read_dir(root.join(dir))
            .unwrap_or_else(|e| panic!("{dir}: {e} (the committed exports live there)"));
        let mut found: Vec<PathBuf> = entries
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
            .filter(|p| is_float_export(p))
            .collect();
        found.sort();
        files.extend(found);
    }
    for want in COMMITTED_EXPORTS {
        let want = root.join(want);
        assert!(
            files.contains(&want),
            "{} is not among the weight exports found: {files:?}",
            want.display()
        );
    }
    let mut checked = 0;
    for p in &files {
        let model = read_export(&std::fs::read(p).unwrap())
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(!model.tensors.is_empty(), "{}: no tensors", p.display());
        for dtype in [DType::F32, DType::F16, DType::I8] {
            let bytes = blob_of(&model, dtype);
            let blob = Blob::parse(bytes.as_bytes()).unwrap();
            assert_eq!(blob.len(), model.tensors.len());
            let report = check(&model, &blob);
            assert!(report.passed(), "{}: {}", p.display(), report.render());
            assert_eq!(report.rows.len(), model.tensors.len(), "{}", p.display());
        }
        checked += 1;
    }
    eprintln!("checked {checked} real exports: {files:?}");
    assert!(
        checked >= COMMITTED_EXPORTS.len(),
        "checked {checked} exports, want at least {}",
        COMMITTED_EXPORTS.len()
    );
}

/// True if the file is the twin's weight export: its metadata says so and it holds no
/// `input.*` tensors (golden-vector files of inputs and intermediates carry the same
/// metadata and sit in the same folder).
fn is_float_export(path: &std::path::Path) -> bool {
    let Ok(bytes) = std::fs::read(path) else {
        return false;
    };
    let Ok((_, meta)) = safetensors::SafeTensors::read_metadata(&bytes) else {
        return false;
    };
    let marked = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get("format"))
        .is_some_and(|f| f == "adrmvs-float-v1");
    marked && !meta.tensors().keys().any(|k| k.starts_with("input."))
}

/// A blob written from slightly different values than the export: `check` must flag an f16
/// value 0.75 f16-ulp off and an int8 value 1.5 scales off, and accept exact ones.
#[test]
fn check_bounds_for_f16_and_int8_are_tight() {
    let ulp = 2f32.powi(-10);
    let w = vec![1.0 + 0.75 * ulp, 0.5, -0.25, 2.0];
    let model = FloatModel {
        config: EDGE,
        tensors: vec![adr_mvs_quantize::float::FloatTensor {
            name: "t.weight".into(),
            shape: vec![2, 2],
            data: w.clone(),
        }],
    };
    let verdict = |stored: &[f32], dtype: DType| {
        let specs = [TensorSpec::new("t.weight", &[2, 2], stored, dtype)];
        let bytes = AlignedBytes::new(&write_blob(&EDGE, &specs).unwrap());
        check(&model, &Blob::parse(bytes.as_bytes()).unwrap()).rows[0].status
    };
    assert_eq!(verdict(&w, DType::F16), Status::Ok);
    // 1.0 is representable and 0.75 ulp from w[0]: the nearest f16 is 1 + ulp.
    assert_eq!(
        verdict(&[1.0, 0.5, -0.25, 2.0], DType::F16),
        Status::OutOfBound
    );
    assert_eq!(verdict(&w, DType::I8), Status::Ok);
    // Channel 1 scale = 2 / 127; -0.25 + 1.5 scale lands 1.5 scales from the original.
    let off = -0.25 + 1.5 * 2.0 / 127.0;
    assert_eq!(
        verdict(&[w[0], w[1], off, 2.0], DType::I8),
        Status::OutOfBound
    );
}
