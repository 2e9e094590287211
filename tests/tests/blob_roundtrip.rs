//! Writer -> parser round trips: every value, name, shape and the config come back, within the
//! precision's documented error; and the writer rejects bad specs with typed errors.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::blob::{Architecture, Blob, ModelConfig};
use adr_mvs_kernel::error::BlobError;
use adr_mvs_kernel::weights::DType;
use adr_mvs_quantize::half::f16;
use adr_mvs_quantize::{channel_scale, quantize_int8, write_blob, TensorSpec, WriteError};
use adr_mvs_tests::{sample_blob, sample_specs, walk_blob, AlignedBuf, OwnedSpec, Rng};

/// `x` is a nearest f16 to `w`: no neighbour of `x` is strictly closer (half-ulp bound).
fn assert_nearest_f16(w: f32, x: f16) {
    let err = (f64::from(x.to_f32()) - f64::from(w)).abs();
    for nb in [x.to_bits().wrapping_add(1), x.to_bits().wrapping_sub(1)] {
        let n = f16::from_bits(nb);
        if n.is_finite() {
            let e = (f64::from(n.to_f32()) - f64::from(w)).abs();
            assert!(err <= e, "f16({w}) = {x} but neighbour {n} is closer");
        }
    }
}

fn check_round_trip(owned: &[OwnedSpec], config: &ModelConfig) {
    let specs: Vec<_> = owned.iter().map(OwnedSpec::spec).collect();
    let bytes = write_blob(config, &specs).unwrap();
    let buf = AlignedBuf::new(&bytes);
    let blob = Blob::parse(buf.bytes()).unwrap();
    assert_eq!(blob.config(), *config);
    assert_eq!(blob.len(), owned.len());
    walk_blob(&blob);
    for (i, o) in owned.iter().enumerate() {
        let t = blob.tensor(&o.name).expect("tensor by name");
        assert_eq!(t.index(), i);
        assert_eq!(t.name(), o.name);
        assert_eq!(t.shape(), &o.shape[..]);
        assert_eq!(t.dtype(), o.dtype);
        assert_eq!(t.data_offset() % 16, 0);
        let w = t.weights();
        assert_eq!(w.len(), o.data.len());
        let per = o.data.len() / o.shape[0];
        for (k, &want) in o.data.iter().enumerate() {
            let got = w.get(k).unwrap();
            match o.dtype {
                DType::F32 => assert_eq!(got.to_bits(), want.to_bits(), "{}[{k}]", o.name),
                DType::F16 => assert_nearest_f16(want, f16::from_f32(got)),
                DType::I8 => {
                    let ch = k / per;
                    let scale = t.scales()[ch];
                    // The scale is max|w| / 127 of the channel; the error is at most half a step
                    // (plus f32 rounding of w / scale and of q * scale).
                    let max = o.data[ch * per..(ch + 1) * per]
                        .iter()
                        .fold(0.0f32, |m, v| m.max(v.abs()));
                    if max > 0.0 {
                        assert!(
                            (f64::from(scale) - f64::from(max) / 127.0).abs()
                                <= 1e-6 * f64::from(scale)
                        );
                    }
                    let err = (f64::from(got) - f64::from(want)).abs();
                    assert!(
                        err <= f64::from(scale) * 0.5 * (1.0 + 1e-5),
                        "{}[{k}]: {got} vs {want}, scale {scale}",
                        o.name
                    );
                }
            }
        }
    }
    // Table order from the iterator, names in the order written.
    let names: Vec<_> = blob.tensors().map(|t| t.name()).collect();
    let want: Vec<_> = owned.iter().map(|o| o.name.as_str()).collect();
    assert_eq!(names, want);
    assert!(blob.tensor("no.such.tensor").is_none());
}

#[test]
fn sample_round_trips() {
    let cfg = ModelConfig {
        architecture: Architecture::Edge,
        feature_channels: 8,
        drp_channels: 12,
        unet_base_channels: 4,
        candidates: [32, 16, 4],
        volumes: adr_mvs_kernel::ops::volume::VolumeFormat::F32,
        ndr_channels: 6,
    };
    for seed in 0..5 {
        check_round_trip(&sample_specs(seed), &cfg);
    }
    check_round_trip(&sample_specs(9), &ModelConfig::PAPER);
}

#[test]
fn random_tensor_lists_round_trip() {
    let mut rng = Rng::new(42);
    for case in 0..40 {
        let count = rng.below(6);
        let owned: Vec<OwnedSpec> = (0..count)
            .map(|i| {
                let rank = 1 + rng.below(5);
                let shape: Vec<usize> = (0..rank).map(|_| 1 + rng.below(4)).collect();
                let n: usize = shape.iter().product();
                let mag = [1e-3f32, 1.0, 300.0][rng.below(3)];
                let mut data = rng.vec(n, -mag, mag);
                if rng.below(4) == 0 {
                    // An all-zero output channel.
                    let per = n / shape[0];
                    data[..per].iter_mut().for_each(|v| *v = 0.0);
                }
                let dtype = [DType::F32, DType::F16, DType::I8][rng.below(3)];
                // Names up to the 48-byte limit, multi-byte UTF-8 included.
                let name = match i % 3 {
                    0 => format!("case{case}.t{i}"),
                    1 => format!("{}{i}", "é".repeat(20)),
                    _ => format!("{:x<47}{i}", "long"),
                };
                OwnedSpec {
                    name,
                    shape,
                    data,
                    dtype,
                }
            })
            .collect();
        check_round_trip(&owned, &ModelConfig::PAPER);
    }
}

#[test]
fn f16_is_round_to_nearest_even() {
    // 1 + 2^-11 is exactly halfway between 1 and 1 + 2^-10: ties go to the even mantissa (1).
    let tie = 1.0f32 + 2f32.powi(-11);
    assert_eq!(adr_mvs_quantize::to_f16(&[tie])[0], f16::from_f32(1.0));
    let tie_up = 1.0f32 + 3.0 * 2f32.powi(-11);
    assert_eq!(
        adr_mvs_quantize::to_f16(&[tie_up])[0].to_f32(),
        1.0 + 2.0 * 2f32.powi(-10)
    );
}

#[test]
fn int8_quantiser_matches_closed_form() {
    let mut rng = Rng::new(7);
    let data = rng.vec(5 * 13, -3.0, 3.0);
    let (q, s) = quantize_int8(&data, 5).unwrap();
    for ch in 0..5 {
        let run = &data[ch * 13..(ch + 1) * 13];
        assert_eq!(s[ch], channel_scale(run));
        for (k, &w) in run.iter().enumerate() {
            // Oracle in f64: round half away from zero, clamp.
            let want = (f64::from(w) / f64::from(s[ch]))
                .round()
                .clamp(-127.0, 127.0);
            let got = f64::from(q[ch * 13 + k]);
            assert!((got - want).abs() <= 1.0, "{got} vs {want}");
        }
        // The largest magnitude maps to +-127.
        assert!(q[ch * 13..(ch + 1) * 13]
            .iter()
            .any(|v| v.unsigned_abs() == 127));
    }
    assert!(quantize_int8(&data, 0).is_err());
    assert!(quantize_int8(&data, 4).is_err());
}

#[test]
fn empty_blob_round_trips() {
    let bytes = write_blob(&ModelConfig::PAPER, &[]).unwrap();
    assert_eq!(bytes.len(), 96);
    let buf = AlignedBuf::new(&bytes);
    let blob = Blob::parse(buf.bytes()).unwrap();
    assert!(blob.is_empty());
    assert_eq!(blob.tensors().count(), 0);
}

#[test]
fn writer_rejects_bad_specs() {
    let d4 = [1.0f32; 4];
    let cfg = ModelConfig::PAPER;
    let one = |t: TensorSpec<'_>| write_blob(&cfg, &[t]).unwrap_err();
    let long = "x".repeat(49);
    assert!(matches!(
        one(TensorSpec::new("", &[4], &d4, DType::F32)),
        WriteError::BadName { .. }
    ));
    assert!(matches!(
        one(TensorSpec::new(&long, &[4], &d4, DType::F32)),
        WriteError::BadName { .. }
    ));
    assert!(matches!(
        one(TensorSpec::new("a\0b", &[4], &d4, DType::F32)),
        WriteError::BadName { .. }
    ));
    assert!(matches!(
        one(TensorSpec::new("a", &[], &d4, DType::F32)),
        WriteError::BadShape { .. }
    ));
    assert!(matches!(
        one(TensorSpec::new("a", &[1, 1, 1, 1, 1, 4], &d4, DType::F32)),
        WriteError::BadShape { .. }
    ));
    assert!(matches!(
        one(TensorSpec::new("a", &[4, 0], &d4, DType::F32)),
        WriteError::BadShape { .. }
    ));
    assert_eq!(
        one(TensorSpec::new("a", &[5], &d4, DType::I8)),
        WriteError::LengthMismatch {
            name: "a".into(),
            got: 4,
            expected: 5
        }
    );
    assert!(matches!(
        one(TensorSpec::new("a", &[1 << 33], &d4, DType::F32)),
        WriteError::TooLarge
    ));
    let nan = [1.0, f32::NAN, 0.0, 0.0];
    assert_eq!(
        one(TensorSpec::new("a", &[4], &nan, DType::I8)),
        WriteError::NonFinite {
            name: "a".into(),
            index: 1
        }
    );
    let big = [0.0, 0.0, 1e6, 0.0];
    assert_eq!(
        one(TensorSpec::new("a", &[4], &big, DType::F16)),
        WriteError::F16Overflow {
            name: "a".into(),
            index: 2
        }
    );
    let huge = [0.0, f32::MAX, 0.0, 1.0];
    assert_eq!(
        one(TensorSpec::new("a", &[2, 2], &huge, DType::I8)),
        WriteError::ScaleOverflow {
            name: "a".into(),
            channel: 0
        }
    );
    // The same values are fine as f32 (and near-max channels just under the limit as int8).
    assert!(write_blob(&cfg, &[TensorSpec::new("a", &[2, 2], &huge, DType::F32)]).is_ok());
    let near = [f32::MAX / 2.0, 1.0];
    assert!(write_blob(&cfg, &[TensorSpec::new("a", &[1, 2], &near, DType::I8)]).is_ok());
    let t = TensorSpec::new("dup", &[4], &d4, DType::F32);
    assert_eq!(
        write_blob(&cfg, &[t, t]).unwrap_err(),
        WriteError::DuplicateName { name: "dup".into() }
    );
    let mut bad = cfg;
    bad.candidates[1] = 1;
    assert_eq!(
        write_blob(&bad, &[]).unwrap_err(),
        WriteError::Config(BlobError::BadConfig {
            field: "candidates"
        })
    );
    bad = cfg;
    bad.drp_channels = 0;
    assert_eq!(
        write_blob(&bad, &[]).unwrap_err(),
        WriteError::Config(BlobError::BadConfig {
            field: "drp_channels"
        })
    );
}

#[test]
fn sample_blob_is_deterministic() {
    assert_eq!(sample_blob(3), sample_blob(3));
    assert_ne!(sample_blob(3), sample_blob(4));
}
