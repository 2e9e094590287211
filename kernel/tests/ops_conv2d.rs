//! conv2d against an independent f64 oracle: awkward sizes, every padding mode, stride,
//! groups, dilation, bias, fused ReLU and weight precision, for both the scalar reference and
//! the fast path; typed errors; no panics on garbage parameters.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
mod support;

use adr_mvs_kernel::error::{Error, ShapeError};
use adr_mvs_kernel::ops::conv2d::{
    conv2d, conv2d_reference, Conv2dParams, FusedActivation, PadMode,
};
use adr_mvs_kernel::weights::Weights;
use common::{assert_close, Rng};
use support::{Dt, WeightSet, ALL_DTYPES};

type ConvFn =
    fn(Conv2dParams, &[f32], Weights<'_>, Option<&[f32]>, &mut [f32]) -> Result<(), Error>;

const VARIANTS: [(&str, ConvFn); 2] = [("reference", conv2d_reference), ("fast", conv2d)];

/// Sample of the padded input at padded-frame coordinates `(py, px)` (the oracle's own
/// padding rule, written independently of the kernel's).
fn fetch(input: &[f32], p: &Conv2dParams, c: usize, py: i64, px: i64) -> f64 {
    let (h, w) = (p.in_height as i64, p.in_width as i64);
    let (mut y, mut x) = (py - p.pad_h as i64, px - p.pad_w as i64);
    match p.pad_mode {
        PadMode::Zero => {
            if y < 0 || y >= h || x < 0 || x >= w {
                return 0.0;
            }
        }
        PadMode::Replicate => {
            y = y.clamp(0, h - 1);
            x = x.clamp(0, w - 1);
        }
    }
    f64::from(input[(c * p.in_height + y as usize) * p.in_width + x as usize])
}

/// Naive f64 convolution. Returns (outputs, per-output sum of |w * x| for tolerances).
fn oracle(
    p: &Conv2dParams,
    input: &[f32],
    w: &[f64],
    bias: Option<&[f32]>,
) -> (Vec<f64>, Vec<f64>) {
    let oh = (p.in_height + 2 * p.pad_h - p.dilation_h * (p.kernel_h - 1) - 1) / p.stride_h + 1;
    let ow = (p.in_width + 2 * p.pad_w - p.dilation_w * (p.kernel_w - 1) - 1) / p.stride_w + 1;
    let cin_g = p.in_channels / p.groups;
    let cout_g = p.out_channels / p.groups;
    let mut out = vec![0.0; p.out_channels * oh * ow];
    let mut mag = vec![0.0; out.len()];
    for o in 0..p.out_channels {
        let grp = o / cout_g;
        for oy in 0..oh {
            for ox in 0..ow {
                let mut acc = bias.map_or(0.0, |b| f64::from(b[o]));
                let mut m = acc.abs();
                for cl in 0..cin_g {
                    let c = grp * cin_g + cl;
                    for ky in 0..p.kernel_h {
                        for kx in 0..p.kernel_w {
                            let py = (oy * p.stride_h + ky * p.dilation_h) as i64;
                            let px = (ox * p.stride_w + kx * p.dilation_w) as i64;
                            let wv = w[((o * cin_g + cl) * p.kernel_h + ky) * p.kernel_w + kx];
                            let xv = fetch(input, p, c, py, px);
                            acc += wv * xv;
                            m += (wv * xv).abs();
                        }
                    }
                }
                if p.activation == FusedActivation::Relu {
                    acc = acc.max(0.0);
                }
                out[(o * oh + oy) * ow + ox] = acc;
                mag[(o * oh + oy) * ow + ox] = m;
            }
        }
    }
    (out, mag)
}

/// Run every variant and dtype on `p` with seeded data and compare with the oracle.
fn check_case(p: Conv2dParams, with_bias: bool, rng: &mut Rng) {
    let (oh, ow) = p.output_dims().unwrap();
    let input = rng.vec(p.input_len().unwrap(), -1.0, 1.0);
    let weights = WeightSet::new(rng.vec(p.weight_len().unwrap(), -1.0, 1.0), p.out_channels);
    let bias = rng.vec(p.out_channels, -0.5, 0.5);
    let bias = with_bias.then_some(bias.as_slice());
    assert_eq!(p.output_len().unwrap(), p.out_channels * oh * ow);
    for dt in ALL_DTYPES {
        let (want, mag) = oracle(&p, &input, &weights.dequantised(dt), bias);
        let max_mag = mag.iter().fold(1e-30f64, |a, &b| a.max(b));
        for (name, f) in VARIANTS {
            let mut out = vec![f32::NAN; want.len()];
            f(p, &input, weights.view(dt), bias, &mut out).unwrap();
            let what = format!("{name} {dt:?} {p:?} bias={with_bias}");
            assert_close(&what, &out, &want, 1e-5 * max_mag, 1e-5);
        }
    }
}

#[test]
fn matches_oracle_across_awkward_shapes() {
    let mut rng = Rng::new(0xC0117);
    let sizes = [(1, 1), (1, 7), (7, 1), (5, 9), (6, 11), (2, 3)];
    // (in, out, groups): plain with odd channel counts, two groups, depthwise.
    let channel_sets = [(3, 5, 1), (6, 4, 2), (5, 5, 5), (1, 7, 1)];
    let mut n = 0usize;
    let mut rejected = 0usize;
    for k in [1, 3, 5] {
        for s in [1, 2] {
            for mode in [PadMode::Zero, PadMode::Replicate] {
                for (cin, cout, g) in channel_sets {
                    for (h, w) in sizes {
                        n += 1;
                        let pad = [k / 2, 0, k, 1][n % 4];
                        let dil = if n % 5 == 4 { 2 } else { 1 };
                        let act = if n.is_multiple_of(3) {
                            FusedActivation::Relu
                        } else {
                            FusedActivation::Identity
                        };
                        let p = Conv2dParams::new(cin, cout, h, w, k, s, pad)
                            .with_groups(g)
                            .with_dilation(dil)
                            .with_pad_mode(mode)
                            .with_activation(act);
                        match p.output_dims() {
                            Ok(_) => check_case(p, n.is_multiple_of(2), &mut rng),
                            Err(e) => {
                                // Only a kernel larger than the padded input may be refused.
                                assert!(
                                    matches!(
                                        e,
                                        Error::Shape(ShapeError::KernelExceedsInput { .. })
                                    ),
                                    "{p:?}: {e:?}"
                                );
                                rejected += 1;
                            }
                        }
                    }
                }
            }
        }
    }
    assert!(
        rejected > 0 && rejected < n / 4,
        "rejected {rejected} of {n}"
    );
}

#[test]
fn rectangular_kernels_and_asymmetric_params() {
    let mut rng = Rng::new(7);
    let mut p = Conv2dParams::new(4, 3, 7, 10, 3, 1, 1).with_groups(1);
    p.kernel_w = 5;
    p.pad_w = 2;
    p.stride_w = 2;
    p.dilation_h = 2;
    p.pad_h = 2;
    check_case(p, true, &mut rng);
    p.pad_mode = PadMode::Replicate;
    check_case(p, false, &mut rng);
    // Even kernel (PyTorch semantics hold for any size).
    let p = Conv2dParams::new(2, 3, 6, 5, 2, 1, 1);
    check_case(p, true, &mut rng);
    let p = Conv2dParams::new(2, 2, 9, 9, 4, 2, 3).with_pad_mode(PadMode::Replicate);
    check_case(p, false, &mut rng);
}

#[test]
fn network_shaped_layers() {
    // The FPN's layer kinds at a small odd size: 3->8 3/1/1, 8->16 5/2/2, depthwise 3x3, 1x1.
    let mut rng = Rng::new(11);
    check_case(
        Conv2dParams::new(3, 8, 13, 17, 3, 1, 1).with_activation(FusedActivation::Relu),
        false,
        &mut rng,
    );
    check_case(Conv2dParams::new(8, 16, 13, 17, 5, 2, 2), false, &mut rng);
    check_case(
        Conv2dParams::new(16, 16, 7, 9, 3, 1, 1).with_groups(16),
        true,
        &mut rng,
    );
    check_case(Conv2dParams::new(16, 32, 7, 9, 1, 1, 0), true, &mut rng);
    // 1x1 over a plane larger than the fast path's block (1517 pixels), grouped and not.
    check_case(Conv2dParams::new(5, 3, 37, 41, 1, 1, 0), true, &mut rng);
    check_case(
        Conv2dParams::new(6, 4, 37, 41, 1, 1, 0)
            .with_groups(2)
            .with_activation(FusedActivation::Relu),
        false,
        &mut rng,
    );
    // Wide stride-2 rows (the paired loads) at odd and even widths.
    check_case(Conv2dParams::new(3, 2, 9, 101, 5, 2, 2), true, &mut rng);
    check_case(
        Conv2dParams::new(3, 2, 9, 100, 3, 2, 1).with_pad_mode(PadMode::Replicate),
        true,
        &mut rng,
    );
}

#[test]
fn tiled_strategy_shapes() {
    // Horizontal stride 1 with at least 16 interior columns takes the fast path's tiled
    // strategy: cover exact-fit, shifted last tile, borders, dilation, both paddings, groups,
    // vertical stride 2, and a layer too wide for the stack tap buffer (the row fallback).
    let mut rng = Rng::new(0x7113);
    let mut cases = vec![
        Conv2dParams::new(3, 5, 4, 18, 3, 1, 1),
        Conv2dParams::new(3, 5, 5, 19, 3, 1, 1).with_pad_mode(PadMode::Replicate),
        Conv2dParams::new(2, 3, 3, 18, 3, 1, 0),
        Conv2dParams::new(4, 2, 6, 33, 5, 1, 2),
        Conv2dParams::new(5, 5, 7, 40, 5, 1, 2)
            .with_groups(5)
            .with_pad_mode(PadMode::Replicate),
        Conv2dParams::new(6, 4, 3, 37, 3, 1, 2)
            .with_dilation(2)
            .with_groups(2),
        Conv2dParams::new(3, 2, 4, 20, 1, 1, 1).with_activation(FusedActivation::Relu),
        Conv2dParams::new(70, 2, 3, 40, 3, 1, 1),
        Conv2dParams::new(64, 1, 2, 17, 3, 1, 1),
    ];
    // Horizontal stride 2 (the de-interleaving tile): odd/even widths, borders, dilation.
    cases.extend([
        Conv2dParams::new(3, 2, 5, 35, 3, 2, 1),
        Conv2dParams::new(3, 2, 5, 36, 3, 2, 1).with_pad_mode(PadMode::Replicate),
        Conv2dParams::new(2, 3, 6, 38, 5, 2, 2),
        Conv2dParams::new(2, 3, 6, 41, 5, 2, 2).with_pad_mode(PadMode::Replicate),
        Conv2dParams::new(4, 4, 3, 45, 3, 2, 2)
            .with_dilation(2)
            .with_groups(4),
        Conv2dParams::new(3, 5, 4, 33, 1, 2, 0),
        Conv2dParams::new(2, 2, 4, 40, 3, 2, 0).with_activation(FusedActivation::Relu),
    ]);
    // Output channels in blocks: of four (two blocks; per group; stride 2), of two (six
    // outputs; four taps' rows too long for a block of four) and single (too long for two).
    cases.extend([
        Conv2dParams::new(3, 8, 4, 21, 3, 1, 1),
        Conv2dParams::new(4, 8, 5, 19, 3, 1, 1).with_groups(2),
        Conv2dParams::new(3, 8, 5, 35, 3, 2, 1).with_activation(FusedActivation::Relu),
        Conv2dParams::new(3, 6, 4, 18, 3, 1, 1).with_pad_mode(PadMode::Replicate),
        Conv2dParams::new(20, 8, 3, 18, 3, 1, 1),
        Conv2dParams::new(40, 4, 3, 18, 3, 1, 1),
    ]);
    let mut strided = Conv2dParams::new(3, 4, 9, 35, 3, 1, 1);
    strided.stride_h = 2;
    cases.push(strided);
    let mut wide = Conv2dParams::new(2, 3, 5, 24, 3, 1, 1).with_pad_mode(PadMode::Replicate);
    wide.pad_w = 4;
    wide.kernel_w = 7;
    cases.push(wide);
    for (i, p) in cases.into_iter().enumerate() {
        check_case(p, i.is_multiple_of(2), &mut rng);
    }
}

#[test]
fn identity_kernel_reproduces_input() {
    let mut rng = Rng::new(3);
    let (c, h, w) = (3, 5, 7);
    let input = rng.vec(c * h * w, -2.0, 2.0);
    // Depthwise 3x3 with only the centre tap set: the output is the input, exactly.
    let mut wts = vec![0.0f32; c * 9];
    for ch in 0..c {
        wts[ch * 9 + 4] = 1.0;
    }
    for mode in [PadMode::Zero, PadMode::Replicate] {
        let p = Conv2dParams::new(c, c, h, w, 3, 1, 1)
            .with_groups(c)
            .with_pad_mode(mode);
        for (name, f) in VARIANTS {
            let mut out = vec![f32::NAN; c * h * w];
            f(p, &input, Weights::f32(&wts), None, &mut out).unwrap();
            assert_eq!(out, input, "{name} {mode:?}");
        }
    }
}

#[test]
fn box_filter_hand_checked() {
    let input = [1.0f32; 9];
    let wts = [1.0f32; 9];
    let zero = [4.0, 6.0, 4.0, 6.0, 9.0, 6.0, 4.0, 6.0, 4.0];
    for (name, f) in VARIANTS {
        let p = Conv2dParams::new(1, 1, 3, 3, 3, 1, 1);
        let mut out = [f32::NAN; 9];
        f(p, &input, Weights::f32(&wts), None, &mut out).unwrap();
        assert_eq!(out, zero, "{name} zero padding");
        let p = p.with_pad_mode(PadMode::Replicate);
        f(p, &input, Weights::f32(&wts), Some(&[0.5]), &mut out).unwrap();
        assert_eq!(out, [9.5; 9], "{name} replicate padding + bias");
        // Stride 2 on 3x3 with pad 1: the four corners of the zero-padded result.
        let p = Conv2dParams::new(1, 1, 3, 3, 3, 2, 1);
        let mut out = [f32::NAN; 4];
        f(p, &input, Weights::f32(&wts), None, &mut out).unwrap();
        assert_eq!(out, [4.0; 4], "{name} stride 2");
        // Fused ReLU clips negatives.
        let p = Conv2dParams::new(1, 1, 3, 3, 3, 1, 1).with_activation(FusedActivation::Relu);
        let mut out = [f32::NAN; 9];
        f(p, &input, Weights::f32(&wts), Some(&[-5.0]), &mut out).unwrap();
        assert_eq!(
            out,
            [0.0, 1.0, 0.0, 1.0, 4.0, 1.0, 0.0, 1.0, 0.0],
            "{name} relu"
        );
    }
}

#[test]
fn int8_error_within_quantisation_bound() {
    let mut rng = Rng::new(99);
    let p = Conv2dParams::new(5, 7, 9, 11, 3, 1, 1).with_pad_mode(PadMode::Replicate);
    let input = rng.vec(p.input_len().unwrap(), -1.0, 1.0);
    let ws = WeightSet::new(rng.vec(p.weight_len().unwrap(), -0.3, 0.3), p.out_channels);
    let n = p.output_len().unwrap();
    let (mut q, mut f) = (vec![f32::NAN; n], vec![f32::NAN; n]);
    conv2d(p, &input, ws.view(Dt::I8), None, &mut q).unwrap();
    conv2d(p, &input, ws.view(Dt::F32), None, &mut f).unwrap();
    // Rounding moves each weight by at most scale/2, so each output by at most
    // scale/2 * sum |x| over its taps (every tap is in-image with replicate padding, and
    // |x| < 1): bound = scale/2 * 45.
    let plane = n / p.out_channels;
    let mut worst_ratio = 0.0f64;
    for o in 0..p.out_channels {
        let bound = f64::from(ws.scales[o]) / 2.0 * 45.0 + 1e-5;
        for i in 0..plane {
            let d = (f64::from(q[o * plane + i]) - f64::from(f[o * plane + i])).abs();
            assert!(
                d <= bound,
                "channel {o} pixel {i}: |int8 - f32| = {d} > {bound}"
            );
            worst_ratio = worst_ratio.max(d / bound);
        }
    }
    // The quantisation must actually be visible (not silently using float weights).
    assert!(
        worst_ratio > 0.01,
        "int8 result suspiciously equal to f32 ({worst_ratio})"
    );
}

#[test]
fn deterministic() {
    let mut rng = Rng::new(5);
    let p = Conv2dParams::new(6, 4, 11, 13, 3, 2, 1).with_groups(2);
    let input = rng.vec(p.input_len().unwrap(), -1.0, 1.0);
    let wts = rng.vec(p.weight_len().unwrap(), -1.0, 1.0);
    let n = p.output_len().unwrap();
    let (mut a, mut b) = (vec![0.0; n], vec![f32::NAN; n]);
    conv2d(p, &input, Weights::f32(&wts), None, &mut a).unwrap();
    conv2d(p, &input, Weights::f32(&wts), None, &mut b).unwrap();
    assert_eq!(
        a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        b.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
}

fn shape_err(r: Result<(), Error>) -> ShapeError {
    match r {
        Err(Error::Shape(e)) => e,
        other => panic!("expected a shape error, got {other:?}"),
    }
}

#[test]
fn typed_errors() {
    let p = Conv2dParams::new(2, 3, 4, 5, 3, 1, 1);
    let input = vec![0.0f32; 40];
    let wts = vec![0.0f32; 54];
    let bias = [0.0f32; 3];
    let mut out = vec![7.0f32; 60];
    for (name, f) in VARIANTS {
        let run = |p: Conv2dParams, i: &[f32], w: &[f32], b: Option<&[f32]>, o: &mut [f32]| {
            f(p, i, Weights::f32(w), b, o)
        };
        assert!(
            run(p, &input, &wts, Some(&bias), &mut out).is_ok(),
            "{name}"
        );
        let e = shape_err(run(p, &input[..39], &wts, None, &mut out));
        assert!(
            matches!(
                e,
                ShapeError::LengthMismatch {
                    what: "conv2d input",
                    got: 39,
                    expected: 40
                }
            ),
            "{name} {e:?}"
        );
        let e = shape_err(run(p, &input, &wts[..53], None, &mut out));
        assert!(
            matches!(
                e,
                ShapeError::LengthMismatch {
                    what: "conv2d weights",
                    ..
                }
            ),
            "{name} {e:?}"
        );
        let e = shape_err(run(p, &input, &wts, Some(&bias[..2]), &mut out));
        assert!(
            matches!(
                e,
                ShapeError::LengthMismatch {
                    what: "conv2d bias",
                    ..
                }
            ),
            "{name} {e:?}"
        );
        let mut short = vec![7.0f32; 59];
        let e = shape_err(run(p, &input, &wts, None, &mut short));
        assert!(
            matches!(
                e,
                ShapeError::LengthMismatch {
                    what: "conv2d output",
                    ..
                }
            ),
            "{name} {e:?}"
        );
        assert!(short.iter().all(|&v| v == 7.0), "nothing written on error");
        for (field, q) in [
            (
                "in_channels",
                Conv2dParams {
                    in_channels: 0,
                    ..p
                },
            ),
            (
                "out_channels",
                Conv2dParams {
                    out_channels: 0,
                    ..p
                },
            ),
            ("in_height", Conv2dParams { in_height: 0, ..p }),
            ("in_width", Conv2dParams { in_width: 0, ..p }),
            ("kernel_h", Conv2dParams { kernel_h: 0, ..p }),
            ("stride_w", Conv2dParams { stride_w: 0, ..p }),
            ("dilation_h", Conv2dParams { dilation_h: 0, ..p }),
            ("groups", Conv2dParams { groups: 0, ..p }),
        ] {
            let e = shape_err(run(q, &input, &wts, None, &mut out));
            assert_eq!(e, ShapeError::ZeroDimension { what: field }, "{name}");
        }
        let e = shape_err(run(p.with_groups(2), &input, &wts[..27], None, &mut out));
        assert_eq!(
            e,
            ShapeError::Unsupported {
                what: "groups",
                got: 2
            },
            "{name}"
        );
        // 5x5 kernel, no padding, on a 4x5 map: too tall.
        let q = Conv2dParams::new(2, 3, 4, 5, 5, 1, 0);
        let e = shape_err(run(q, &input, &vec![0.0; 150], None, &mut out));
        assert_eq!(
            e,
            ShapeError::KernelExceedsInput {
                what: "height",
                span: 5,
                input: 4
            },
            "{name}"
        );
        // Dilation makes a 3-tap kernel span 7 > 5 + 0.
        let q = Conv2dParams::new(2, 3, 9, 5, 3, 1, 0).with_dilation(3);
        let e = shape_err(run(q, &vec![0.0; 90], &wts, None, &mut out));
        assert_eq!(
            e,
            ShapeError::KernelExceedsInput {
                what: "width",
                span: 7,
                input: 5
            },
            "{name}"
        );
        let q = Conv2dParams::new(usize::MAX, 1, usize::MAX, 2, 1, 1, 0);
        assert_eq!(
            shape_err(run(q, &input, &wts, None, &mut out)),
            ShapeError::Overflow,
            "{name}"
        );
        let q = Conv2dParams::new(1, 1, 4, 4, 3, 1, usize::MAX / 2 + 1);
        assert_eq!(
            shape_err(run(q, &input, &wts, None, &mut out)),
            ShapeError::Overflow,
            "{name}"
        );
        // int8 scales that straddle output channels (4 scales over 3 channels of 18).
        let q8 = vec![1i8; 54];
        let scales = [0.1f32; 4];
        let w8 = Weights::int8(&q8[..52], &scales).unwrap();
        let e = shape_err(f(p, &input, w8, None, &mut out));
        assert!(
            matches!(
                e,
                ShapeError::LengthMismatch {
                    what: "conv2d weights",
                    ..
                }
            ),
            "{name} {e:?}"
        );
        for scales in [&[0.1f32][..], &[0.1; 3]] {
            // One scale per tensor or per output channel: accepted.
            let w8 = Weights::int8(&q8, scales).unwrap();
            assert!(
                f(p, &input, w8, None, &mut out).is_ok(),
                "{name} {} scales",
                scales.len()
            );
        }
        for scales in [&[0.1f32; 6][..], &[0.1; 9]] {
            // A channel's 18 weights would straddle 2 or 3 scales.
            let w8 = Weights::int8(&q8, scales).unwrap();
            let e = shape_err(f(p, &input, w8, None, &mut out));
            assert!(matches!(e, ShapeError::Unsupported { .. }), "{name} {e:?}");
        }
    }
}

#[test]
fn garbage_parameters_never_panic() {
    let mut rng = Rng::new(0xBAD);
    let pool = vec![0.25f32; 4096];
    let mut out = vec![0.0f32; 4096];
    let pick = |rng: &mut Rng, small: usize| -> usize {
        match rng.below(100) {
            0 => usize::MAX,
            1 => usize::MAX / 2 + rng.below(3),
            2 => 1 << 32,
            3..=5 => 0,
            _ => 1 + rng.below(small),
        }
    };
    let mut ok = 0;
    for _ in 0..20_000 {
        let p = Conv2dParams {
            in_channels: pick(&mut rng, 6),
            out_channels: pick(&mut rng, 6),
            in_height: pick(&mut rng, 9),
            in_width: pick(&mut rng, 24),
            kernel_h: pick(&mut rng, 6),
            kernel_w: pick(&mut rng, 6),
            stride_h: pick(&mut rng, 3),
            stride_w: pick(&mut rng, 3),
            pad_h: pick(&mut rng, 4),
            pad_w: pick(&mut rng, 4),
            dilation_h: pick(&mut rng, 3),
            dilation_w: pick(&mut rng, 3),
            groups: pick(&mut rng, 3),
            pad_mode: if rng.below(2) == 0 {
                PadMode::Zero
            } else {
                PadMode::Replicate
            },
            activation: FusedActivation::Relu,
        };
        // Mostly exact lengths (so the compute runs), sometimes garbage.
        let exact = |r: Result<usize, Error>, rng: &mut Rng| match (r, rng.below(4)) {
            (Ok(n), 0) => n.saturating_add(1).min(4096),
            (Ok(n), _) => n.min(4096),
            (Err(_), _) => rng.below(64),
        };
        let (ni, nw, no) = (
            exact(p.input_len(), &mut rng),
            exact(p.weight_len(), &mut rng),
            exact(p.output_len(), &mut rng),
        );
        let nb = if rng.below(2) == 0 {
            p.out_channels.min(4096)
        } else {
            rng.below(8)
        };
        let bias = (rng.below(2) == 0).then(|| &pool[..nb]);
        for (_, f) in VARIANTS {
            if f(
                p,
                &pool[..ni],
                Weights::f32(&pool[..nw]),
                bias,
                &mut out[..no],
            )
            .is_ok()
            {
                ok += 1;
            }
        }
    }
    assert!(
        ok > 1000,
        "the sweep should also exercise successful runs ({ok})"
    );
}
