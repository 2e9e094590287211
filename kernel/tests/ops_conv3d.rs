//! conv3d ((kd,1,1) kernels) against an f64 oracle, and pixel shuffle (2-D and per depth
//! slice) against an explicit index map; typed errors; no panics on garbage parameters.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
mod support;

use adr_mvs_kernel::error::{Error, ShapeError};
use adr_mvs_kernel::ops::conv2d::FusedActivation;
use adr_mvs_kernel::ops::conv3d::{conv3d, Conv3dParams};
use adr_mvs_kernel::ops::shuffle::{pixel_shuffle, PixelShuffleParams};
use adr_mvs_kernel::weights::Weights;
use common::{assert_close, Rng};
use support::{WeightSet, ALL_DTYPES};

/// Input sample at depth `z` (may be in the zero padding).
fn fetch_depth(input: &[f32], p: &Conv3dParams, c: usize, z: i64, pix: usize) -> f64 {
    if z < 0 || z >= p.depth as i64 {
        return 0.0;
    }
    let plane = p.height * p.width;
    f64::from(input[(c * p.depth + z as usize) * plane + pix])
}

fn oracle(p: &Conv3dParams, input: &[f32], w: &[f64], bias: Option<&[f32]>) -> Vec<f64> {
    let out_d = p.depth + 2 * p.pad_d - p.kernel_d + 1;
    let plane = p.height * p.width;
    let mut out = vec![0.0; p.out_channels * out_d * plane];
    for o in 0..p.out_channels {
        for z in 0..out_d {
            for pix in 0..plane {
                let mut acc = bias.map_or(0.0, |b| f64::from(b[o]));
                for c in 0..p.in_channels {
                    for kz in 0..p.kernel_d {
                        let iz = (z + kz) as i64 - p.pad_d as i64;
                        acc += w[(o * p.in_channels + c) * p.kernel_d + kz]
                            * fetch_depth(input, p, c, iz, pix);
                    }
                }
                if p.activation == FusedActivation::Relu {
                    acc = acc.max(0.0);
                }
                out[(o * out_d + z) * plane + pix] = acc;
            }
        }
    }
    out
}

#[test]
fn conv3d_matches_oracle() {
    let mut rng = Rng::new(0x3D);
    let mut cases = 0;
    for (cin, cout) in [(1, 16), (16, 8), (8, 1), (9, 5), (3, 7)] {
        for (d, h, w) in [(1, 1, 1), (3, 1, 7), (8, 5, 1), (5, 3, 3), (2, 4, 9)] {
            for base in [
                Conv3dParams::pointwise(cin, cout, d, h, w),
                Conv3dParams::depth3(cin, cout, d, h, w),
                Conv3dParams {
                    kernel_d: 3,
                    pad_d: 0,
                    ..Conv3dParams::pointwise(cin, cout, d, h, w)
                },
            ] {
                let Ok(out_d) = base.output_depth() else {
                    assert!(base.kernel_d > base.depth + 2 * base.pad_d);
                    continue;
                };
                cases += 1;
                let act = if cases % 2 == 0 {
                    FusedActivation::Relu
                } else {
                    FusedActivation::Identity
                };
                let p = base.with_activation(act);
                let input = rng.vec(cin * d * h * w, -1.0, 1.0);
                let ws = WeightSet::new(rng.vec(cout * cin * p.kernel_d, -1.0, 1.0), cout);
                let bias_v = rng.vec(cout, -0.5, 0.5);
                let bias = (cases % 3 != 0).then_some(bias_v.as_slice());
                let n = p.output_len().unwrap();
                assert_eq!(n, cout * out_d * h * w);
                for dt in ALL_DTYPES {
                    let want = oracle(&p, &input, &ws.dequantised(dt), bias);
                    let mut out = vec![f32::NAN; n];
                    conv3d(p, &input, ws.view(dt), bias, &mut out).unwrap();
                    let tol = 1e-5 * (cin * p.kernel_d) as f64;
                    assert_close(&format!("{dt:?} {p:?}"), &out, &want, tol, 1e-5);
                }
            }
        }
    }
    assert!(cases > 60, "{cases}");
}

#[test]
fn conv3d_hand_checked() {
    // One channel, D = 3, one pixel, weights [1, 2, 3] over depth with zero padding 1:
    // out[z] = 1*x[z-1] + 2*x[z] + 3*x[z+1].
    let p = Conv3dParams::depth3(1, 1, 3, 1, 1);
    let mut out = [f32::NAN; 3];
    conv3d(
        p,
        &[1.0, 10.0, 100.0],
        Weights::f32(&[1.0, 2.0, 3.0]),
        Some(&[0.5]),
        &mut out,
    )
    .unwrap();
    assert_eq!(out, [32.5, 321.5, 210.5]);
}

fn shape_err(r: Result<(), Error>) -> ShapeError {
    match r {
        Err(Error::Shape(e)) => e,
        other => panic!("expected a shape error, got {other:?}"),
    }
}

#[test]
fn conv3d_typed_errors() {
    let p = Conv3dParams::depth3(2, 3, 4, 2, 5);
    let input = vec![0.0f32; 80];
    let wts = vec![0.0f32; 18];
    let mut out = vec![0.0f32; 120];
    let run = |p: Conv3dParams, i: &[f32], w: &[f32], b: Option<&[f32]>, o: &mut [f32]| {
        conv3d(p, i, Weights::f32(w), b, o)
    };
    assert!(run(p, &input, &wts, Some(&[0.0; 3]), &mut out).is_ok());
    assert!(matches!(
        shape_err(run(p, &input[1..], &wts, None, &mut out)),
        ShapeError::LengthMismatch {
            what: "conv3d input",
            ..
        }
    ));
    assert!(matches!(
        shape_err(run(p, &input, &wts[1..], None, &mut out)),
        ShapeError::LengthMismatch {
            what: "conv3d weights",
            ..
        }
    ));
    assert!(matches!(
        shape_err(run(p, &input, &wts, Some(&[0.0; 4]), &mut out)),
        ShapeError::LengthMismatch {
            what: "conv3d bias",
            ..
        }
    ));
    assert!(matches!(
        shape_err(run(p, &input, &wts, None, &mut out[1..])),
        ShapeError::LengthMismatch {
            what: "conv3d output",
            ..
        }
    ));
    for (what, q) in [
        (
            "in_channels",
            Conv3dParams {
                in_channels: 0,
                ..p
            },
        ),
        (
            "out_channels",
            Conv3dParams {
                out_channels: 0,
                ..p
            },
        ),
        ("depth", Conv3dParams { depth: 0, ..p }),
        ("height", Conv3dParams { height: 0, ..p }),
        ("width", Conv3dParams { width: 0, ..p }),
        ("kernel_d", Conv3dParams { kernel_d: 0, ..p }),
    ] {
        assert_eq!(
            shape_err(run(q, &input, &wts, None, &mut out)),
            ShapeError::ZeroDimension { what }
        );
    }
    let q = Conv3dParams {
        kernel_d: 3,
        pad_d: 0,
        depth: 2,
        ..p
    };
    assert_eq!(
        shape_err(run(q, &input, &wts, None, &mut out)),
        ShapeError::KernelExceedsInput {
            what: "depth",
            span: 3,
            input: 2
        }
    );
    let q = Conv3dParams {
        height: usize::MAX,
        ..p
    };
    assert_eq!(
        shape_err(run(q, &input, &wts, None, &mut out)),
        ShapeError::Overflow
    );
    let q8 = [1i8; 18];
    let w8 = Weights::int8(&q8, &[0.5; 6]).unwrap(); // 6 weights per channel, 3 per scale
    assert!(matches!(
        shape_err(conv3d(p, &input, w8, None, &mut out)),
        ShapeError::Unsupported { .. }
    ));
}

#[test]
fn conv3d_garbage_never_panics() {
    let mut rng = Rng::new(0x3D3D);
    let pool = vec![1.0f32; 2048];
    let mut out = vec![0.0f32; 2048];
    let mut ok = 0;
    for _ in 0..10_000 {
        let mut pick = |small: usize| match rng.below(60) {
            0 => usize::MAX,
            1 => usize::MAX / 3,
            2 => 0,
            _ => 1 + rng.below(small),
        };
        let p = Conv3dParams {
            in_channels: pick(5),
            out_channels: pick(5),
            depth: pick(6),
            height: pick(4),
            width: pick(4),
            kernel_d: pick(4),
            pad_d: pick(3).saturating_sub(1),
            activation: FusedActivation::Relu,
        };
        let ni = p
            .in_channels
            .saturating_mul(p.depth)
            .saturating_mul(p.height.saturating_mul(p.width))
            .min(2048);
        let nw = p
            .out_channels
            .saturating_mul(p.in_channels)
            .saturating_mul(p.kernel_d)
            .min(2048);
        let no = p.output_len().unwrap_or(7).min(2048);
        let nb = p.out_channels.min(2048);
        if conv3d(
            p,
            &pool[..ni],
            Weights::f32(&pool[..nw]),
            Some(&pool[..nb]),
            &mut out[..no],
        )
        .is_ok()
        {
            ok += 1;
        }
    }
    assert!(ok > 500, "{ok}");
}

/// Pixel shuffle by its definition: input channel o r² + a r + b, pixel (i, j) of slice z goes
/// to output channel o, slice z, pixel (r i + a, r j + b).
fn shuffle_oracle(p: &PixelShuffleParams, input: &[f32]) -> Vec<f64> {
    let (r, d, h, w) = (p.factor, p.depth, p.in_height, p.in_width);
    let mut out = vec![f64::NAN; input.len()];
    for o in 0..p.out_channels {
        for a in 0..r {
            for b in 0..r {
                let c = o * r * r + a * r + b;
                for z in 0..d {
                    for i in 0..h {
                        for j in 0..w {
                            let src = ((c * d + z) * h + i) * w + j;
                            let dst = ((o * d + z) * h * r + r * i + a) * w * r + r * j + b;
                            out[dst] = f64::from(input[src]);
                        }
                    }
                }
            }
        }
    }
    out
}

#[test]
fn pixel_shuffle_matches_index_map() {
    for (c, d, h, w, r) in [
        (1, 1, 1, 1, 2),
        (3, 1, 3, 5, 2),
        (2, 4, 1, 7, 2),
        (5, 3, 2, 1, 3),
        (1, 2, 3, 3, 1),
        (8, 6, 4, 5, 2),
    ] {
        let p = PixelShuffleParams::volume(c, d, h, w, r);
        let n = p.element_count().unwrap();
        // An index ramp: every value distinct, so any misplacement shows.
        let input: Vec<f32> = (0..n).map(|i| i as f32).collect();
        let mut out = vec![f32::NAN; n];
        pixel_shuffle(p, &input, &mut out).unwrap();
        assert_close(
            &format!("{p:?}"),
            &out,
            &shuffle_oracle(&p, &input),
            0.0,
            0.0,
        );
    }
}

#[test]
fn pixel_shuffle_hand_checked() {
    // (4, 1, 1) -> (1, 2, 2): channels a*2 + b land at (a, b).
    let p = PixelShuffleParams::planar(1, 1, 1, 2);
    let mut out = [f32::NAN; 4];
    pixel_shuffle(p, &[0.0, 1.0, 2.0, 3.0], &mut out).unwrap();
    assert_eq!(out, [0.0, 1.0, 2.0, 3.0]);
    // (4, 1, 2) -> (1, 2, 4): row 0 = c0 j0, c1 j0, c0 j1, c1 j1.
    let p = PixelShuffleParams::planar(1, 1, 2, 2);
    let input = [0.0, 1.0, 10.0, 11.0, 20.0, 21.0, 30.0, 31.0];
    let mut out = [f32::NAN; 8];
    pixel_shuffle(p, &input, &mut out).unwrap();
    assert_eq!(out, [0.0, 10.0, 1.0, 11.0, 20.0, 30.0, 21.0, 31.0]);
}

#[test]
fn pixel_shuffle_errors_and_garbage() {
    let p = PixelShuffleParams::volume(2, 3, 2, 2, 2);
    let buf = vec![0.0f32; 96];
    let mut out = vec![0.0f32; 96];
    assert!(pixel_shuffle(p, &buf, &mut out).is_ok());
    assert!(matches!(
        shape_err(pixel_shuffle(p, &buf[1..], &mut out)),
        ShapeError::LengthMismatch {
            what: "pixel_shuffle input",
            ..
        }
    ));
    assert!(matches!(
        shape_err(pixel_shuffle(p, &buf, &mut out[1..])),
        ShapeError::LengthMismatch {
            what: "pixel_shuffle output",
            ..
        }
    ));
    for (what, q) in [
        (
            "out_channels",
            PixelShuffleParams {
                out_channels: 0,
                ..p
            },
        ),
        ("depth", PixelShuffleParams { depth: 0, ..p }),
        ("in_height", PixelShuffleParams { in_height: 0, ..p }),
        ("in_width", PixelShuffleParams { in_width: 0, ..p }),
        ("factor", PixelShuffleParams { factor: 0, ..p }),
    ] {
        assert_eq!(
            shape_err(pixel_shuffle(q, &buf, &mut out)),
            ShapeError::ZeroDimension { what }
        );
    }
    let q = PixelShuffleParams {
        factor: 1 << 33,
        ..p
    };
    assert_eq!(
        shape_err(pixel_shuffle(q, &buf, &mut out)),
        ShapeError::Overflow
    );
    let mut rng = Rng::new(1);
    for _ in 0..5000 {
        let mut pick = || match rng.below(40) {
            0 => usize::MAX,
            1 => 0,
            _ => 1 + rng.below(4),
        };
        let q = PixelShuffleParams {
            out_channels: pick(),
            depth: pick(),
            in_height: pick(),
            in_width: pick(),
            factor: pick(),
        };
        let n = q.element_count().unwrap_or(3).min(96);
        let _ = pixel_shuffle(q, &buf[..n], &mut out[..n]);
    }
}
