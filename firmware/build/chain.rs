//! Host side of the operator-chain checks: writes one weight blob per dtype with the production
//! writer (`adr_mvs_quantize::write_blob`) and computes, in f64, what the board must get from
//! each stage of the chain with the weights exactly as stored in that blob.
//!
//! The chain (shapes `C x H x W`, `C x D x H x W`):
//! 1. `conv1`: conv2d 3x3, stride 1, pad 1, 3 -> 8 channels, bias; then ReLU.
//! 2. `conv2`: conv2d 5x5, stride 2, pad 2, 8 -> 8 channels, bias (12x10 -> 6x5).
//! 3. bilinear sampling of `conv2`'s map at `(x + DX[d], y + DY[d])` for each of D hypotheses
//!    (fractional, some outside the map): a `C x D x H x W` warped volume.
//! 4. correlation cost `f2[c, n] * warped[c, d, n]` (firmware code, not a kernel operator).
//! 5. `cost`: conv3d (3,1,1), pad 1 along depth, 8 -> 1 channel, bias: logits `D x N`.
//! 6. softmax over depth; 7. regression over shared hypotheses; 8. depth-to-normal.
//!
//! The reference never calls the kernel: weights are read back from the blob bytes with a
//! minimal reader written from `docs/formats.md`, and dequantised as the kernel does (f16 ->
//! f32 exactly; int8 as the f32 product `q as f32 * scale`), then widened to f64.

use super::{depth_to_normal, SplitMix};
use adr_mvs_kernel::blob::{Architecture, ModelConfig};
use adr_mvs_kernel::weights::DType;
use adr_mvs_quantize::{write_blob, TensorSpec};
use std::fmt::Write as _;
use std::fs;
use std::path::Path;

const CH_IN: usize = 3;
const H: usize = 12;
const W: usize = 10;
const C1: usize = 8;
const C2: usize = 8;
const H2: usize = 6;
const W2: usize = 5;
const D: usize = 6;
const N: usize = H2 * W2;
/// Horizontal and vertical sampling offsets per hypothesis, in pixels: fractional, and reaching
/// past the border on both sides (x - 1.3 at x = 0 samples zero; x + 2.75 at x = 4 too).
const DX: [f32; D] = [-1.3, -0.55, 0.125, 0.45, 1.2, 2.75];
const DY: [f32; D] = [0.25, -0.4, 0.1, 0.6, -0.15, 0.33];
/// Depth hypotheses (metres), shared by every pixel.
const HYPOTHESES: [f32; D] = [420.0, 470.0, 520.0, 570.0, 620.0, 670.0];
/// Wide-angle intrinsics of the 6x5 depth map for depth-to-normal (fx, fy, cx, cy).
const NORMAL_K: [f32; 4] = [4.0, 4.0, 2.0, 2.5];
/// Byte of the f32 blob flipped in the corrupted copy (inside conv2's weights).
const CORRUPT_XOR: u8 = 0x5A;

/// The network configuration stored in every chain blob.
fn config() -> ModelConfig {
    ModelConfig {
        architecture: Architecture::Edge,
        feature_channels: C2,
        drp_channels: C2,
        unet_base_channels: C2,
        candidates: [D, 4, 2],
        ndr_channels: C2,
        volumes: adr_mvs_kernel::ops::volume::VolumeFormat::F32,
    }
}

struct Float {
    conv1_w: Vec<f32>,
    conv1_b: Vec<f32>,
    conv2_w: Vec<f32>,
    conv2_b: Vec<f32>,
    cost_w: Vec<f32>,
    cost_b: Vec<f32>,
}

/// Uniform weights with unit-variance-preserving scale `sqrt(3 / fan_in)`.
fn init(rng: &mut SplitMix, count: usize, fan_in: usize) -> Vec<f32> {
    let a = (3.0 / fan_in as f64).sqrt();
    (0..count)
        .map(|_| ((rng.next() * 2.0 - 1.0) * a) as f32)
        .collect()
}

fn tensors() -> (Vec<f32>, Float) {
    let mut rng = SplitMix(0xADE5);
    let input = (0..CH_IN * H * W).map(|_| rng.next() as f32).collect();
    let bias = |rng: &mut SplitMix, n: usize| -> Vec<f32> {
        (0..n).map(|_| ((rng.next() - 0.5) * 0.2) as f32).collect()
    };
    let conv1_w = init(&mut rng, C1 * CH_IN * 9, CH_IN * 9);
    let conv1_b = bias(&mut rng, C1);
    let conv2_w = init(&mut rng, C2 * C1 * 25, C1 * 25);
    let conv2_b = bias(&mut rng, C2);
    // Twice the unit scale so the logits spread over a few units (a peaked, not flat, softmax).
    let cost_w = init(&mut rng, C2 * 3, C2 * 3)
        .into_iter()
        .map(|v| v * 2.0)
        .collect();
    let cost_b = bias(&mut rng, 1);
    (
        input,
        Float {
            conv1_w,
            conv1_b,
            conv2_w,
            conv2_b,
            cost_w,
            cost_b,
        },
    )
}

// ---------------------------------------------------------------- minimal blob reader

fn u32_at(b: &[u8], off: usize) -> usize {
    u32::from_le_bytes([b[off], b[off + 1], b[off + 2], b[off + 3]]) as usize
}

/// The values of tensor `index` as the kernel computes with them, widened to f64.
fn stored(blob: &[u8], index: usize) -> Vec<f64> {
    let e = 96 + 96 * index;
    let (dtype, off, len) = (blob[e + 48], u32_at(blob, e + 72), u32_at(blob, e + 76));
    let data = &blob[off..off + len];
    match dtype {
        0 => data
            .chunks_exact(4)
            .map(|c| f64::from(f32::from_le_bytes([c[0], c[1], c[2], c[3]])))
            .collect(),
        1 => data
            .chunks_exact(2)
            .map(|c| f64::from(half::f16::from_bits(u16::from_le_bytes([c[0], c[1]])).to_f32()))
            .collect(),
        2 => {
            let (s_off, s_count) = (u32_at(blob, e + 80), u32_at(blob, e + 84));
            let scales: Vec<f32> = (0..s_count)
                .map(|i| f32::from_bits(u32_at(blob, s_off + 4 * i) as u32))
                .collect();
            let per = len / s_count;
            // As `Row::at`: the f32 product, then widened.
            data.iter()
                .enumerate()
                .map(|(i, &q)| f64::from(f32::from(q as i8) * scales[i / per]))
                .collect()
        }
        other => panic!("unknown dtype code {other}"),
    }
}

/// CRC-32/ISO-HDLC, bitwise, over `blob` without its CRC field (bytes 8..12).
fn blob_crc(blob: &[u8]) -> u32 {
    let mut crc = 0xFFFF_FFFFu32;
    for &byte in blob[..8].iter().chain(&blob[12..]) {
        crc ^= u32::from(byte);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

// ---------------------------------------------------------------- f64 operators

/// PyTorch Conv2d, zero padding, square kernel, `x` is `cin x h x w`.
#[allow(clippy::too_many_arguments)]
fn conv2d(
    x: &[f64],
    (cin, h, w): (usize, usize, usize),
    wt: &[f64],
    b: &[f64],
    cout: usize,
    k: usize,
    stride: usize,
    pad: usize,
) -> (Vec<f64>, usize, usize) {
    let oh = (h + 2 * pad - k) / stride + 1;
    let ow = (w + 2 * pad - k) / stride + 1;
    let mut out = vec![0.0; cout * oh * ow];
    for o in 0..cout {
        for oy in 0..oh {
            for ox in 0..ow {
                let mut acc = b[o];
                for c in 0..cin {
                    for ky in 0..k {
                        for kx in 0..k {
                            let iy = (oy * stride + ky) as isize - pad as isize;
                            let ix = (ox * stride + kx) as isize - pad as isize;
                            if iy < 0 || ix < 0 || iy >= h as isize || ix >= w as isize {
                                continue;
                            }
                            acc += wt[((o * cin + c) * k + ky) * k + kx]
                                * x[(c * h + iy as usize) * w + ix as usize];
                        }
                    }
                }
                out[(o * oh + oy) * ow + ox] = acc;
            }
        }
    }
    (out, oh, ow)
}

/// grid_sample, align_corners=True, zeros padding, pixel coordinates, one channel plane.
fn bilinear(plane: &[f64], h: usize, w: usize, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let mut acc = 0.0;
    for (iy, wy) in [(y0, 1.0 - fy), (y0 + 1.0, fy)] {
        for (ix, wx) in [(x0, 1.0 - fx), (x0 + 1.0, fx)] {
            if iy >= 0.0 && ix >= 0.0 && iy < h as f64 && ix < w as f64 {
                acc += wy * wx * plane[iy as usize * w + ix as usize];
            }
        }
    }
    acc
}

struct Expected {
    conv1: Vec<f64>,
    conv2: Vec<f64>,
    warped: Vec<f64>,
    logits: Vec<f64>,
    prob: Vec<f64>,
    depth: Vec<f64>,
    normals: Vec<[f64; 3]>,
}

fn reference(input: &[f32], blob: &[u8]) -> Expected {
    let x: Vec<f64> = input.iter().map(|&v| f64::from(v)).collect();
    let t: Vec<Vec<f64>> = (0..6).map(|i| stored(blob, i)).collect();
    let (mut conv1, _, _) = conv2d(&x, (CH_IN, H, W), &t[0], &t[1], C1, 3, 1, 1);
    for v in &mut conv1 {
        *v = v.max(0.0);
    }
    let (conv2, oh, ow) = conv2d(&conv1, (C1, H, W), &t[2], &t[3], C2, 5, 2, 2);
    assert_eq!((oh, ow), (H2, W2));
    let mut warped = vec![0.0; C2 * D * N];
    for c in 0..C2 {
        for d in 0..D {
            for y in 0..H2 {
                for xx in 0..W2 {
                    // The board computes the coordinate in f32; use that same value.
                    let sx = f64::from(xx as f32 + DX[d]);
                    let sy = f64::from(y as f32 + DY[d]);
                    warped[(c * D + d) * N + y * W2 + xx] =
                        bilinear(&conv2[c * N..(c + 1) * N], H2, W2, sx, sy);
                }
            }
        }
    }
    let mut logits = vec![0.0; D * N];
    for d in 0..D {
        for n in 0..N {
            let mut acc = t[5][0];
            for c in 0..C2 {
                for k in 0..3 {
                    let dd = d as isize + k as isize - 1;
                    if dd < 0 || dd >= D as isize {
                        continue;
                    }
                    let cost = conv2[c * N + n] * warped[(c * D + dd as usize) * N + n];
                    acc += t[4][c * 3 + k] * cost;
                }
            }
            logits[d * N + n] = acc;
        }
    }
    let mut prob = vec![0.0; D * N];
    let mut depth = vec![0.0; N];
    for n in 0..N {
        let m = (0..D).map(|d| logits[d * N + n]).fold(f64::MIN, f64::max);
        let sum: f64 = (0..D).map(|d| (logits[d * N + n] - m).exp()).sum();
        for d in 0..D {
            prob[d * N + n] = (logits[d * N + n] - m).exp() / sum;
            depth[n] += prob[d * N + n] * f64::from(HYPOTHESES[d]);
        }
    }
    let (normals, fallbacks) = depth_to_normal(&depth, H2, W2, NORMAL_K);
    assert_eq!(
        fallbacks, 0,
        "chain depth map should be well posed everywhere"
    );
    Expected {
        conv1,
        conv2,
        warped,
        logits,
        prob,
        depth,
        normals,
    }
}

// ---------------------------------------------------------------- output

fn dtype_name(d: DType) -> &'static str {
    match d {
        DType::F32 => "f32",
        DType::F16 => "f16",
        DType::I8 => "i8",
    }
}

/// Write the three blobs into `out_dir` and the chain's constants and expectations to `src`.
pub fn chain_cases(src: &mut String, out_dir: &Path) {
    let (input, f) = tensors();
    writeln!(
        src,
        "pub const CHAIN_CH_IN: usize = {CH_IN};\npub const CHAIN_H: usize = {H};\n\
         pub const CHAIN_W: usize = {W};\npub const CHAIN_C1: usize = {C1};\n\
         pub const CHAIN_C2: usize = {C2};\npub const CHAIN_H2: usize = {H2};\n\
         pub const CHAIN_W2: usize = {W2};\npub const CHAIN_D: usize = {D};"
    )
    .ok();
    writeln!(
        src,
        "pub static CHAIN_INPUT: [f32; {}] = {:?};",
        input.len(),
        input
    )
    .ok();
    writeln!(src, "pub const CHAIN_DX: [f32; {D}] = {DX:?};").ok();
    writeln!(src, "pub const CHAIN_DY: [f32; {D}] = {DY:?};").ok();
    writeln!(
        src,
        "pub static CHAIN_HYPOTHESES: [f32; {D}] = {HYPOTHESES:?};"
    )
    .ok();
    writeln!(src, "pub const CHAIN_NORMAL_K: [f32; 4] = {NORMAL_K:?};").ok();
    let c = config();
    writeln!(
        src,
        "/// Config stored in every chain blob: (edge?, feature, drp, unet, candidates, ndr).\n\
         pub const CHAIN_CONFIG: (bool, usize, usize, usize, [usize; 3], usize) = \
         ({}, {}, {}, {}, {:?}, {});",
        c.architecture == Architecture::Edge,
        c.feature_channels,
        c.drp_channels,
        c.unet_base_channels,
        c.candidates,
        c.ndr_channels
    )
    .ok();
    // Arena bytes the chain needs, counted here independently of the kernel's ArenaPlan: all
    // buffers are f32 (no padding); conv1's map and the coordinates live in scopes that end
    // before the buffers after them are taken, and the last buffer is the deepest point.
    let persistent = CH_IN * H * W + C2 * N + C2 * D * N;
    let peak = [
        persistent - C2 * D * N + C1 * H * W,
        persistent + 2 * D * N,
        persistent + D * N + D * N + N + 3 * N,
    ]
    .into_iter()
    .max()
    .unwrap_or(0);
    writeln!(src, "/// Peak arena bytes of one chain run (host count).\npub const CHAIN_ARENA_NEED: usize = {};", 4 * peak).ok();

    let mut entries = Vec::new();
    let mut max_len = 0;
    for dtype in [DType::F32, DType::F16, DType::I8] {
        let specs = [
            TensorSpec::new("conv1.weight", &[C1, CH_IN, 3, 3], &f.conv1_w, dtype),
            TensorSpec::new("conv1.bias", &[C1], &f.conv1_b, DType::F32),
            TensorSpec::new("conv2.weight", &[C2, C1, 5, 5], &f.conv2_w, dtype),
            TensorSpec::new("conv2.bias", &[C2], &f.conv2_b, DType::F32),
            TensorSpec::new("cost.weight", &[1, C2, 3, 1, 1], &f.cost_w, dtype),
            TensorSpec::new("cost.bias", &[1], &f.cost_b, DType::F32),
        ];
        let blob = write_blob(&c, &specs).expect("write chain blob");
        let name = dtype_name(dtype);
        fs::write(out_dir.join(format!("chain_{name}.blob")), &blob).expect("write blob");
        max_len = max_len.max(blob.len());

        // The reader must see what was written: exact for f32, within the precision's
        // rounding for f16 (2^-11 relative) and int8 (half a scale step).
        for (i, orig) in [&f.conv1_w, &f.conv2_w, &f.cost_w].into_iter().enumerate() {
            let got = stored(&blob, 2 * i);
            let scale = orig.iter().fold(0.0f32, |m, v| m.max(v.abs())) as f64;
            for (g, &o) in got.iter().zip(orig.iter()) {
                let o = f64::from(o);
                let tol = match dtype {
                    DType::F32 => 0.0,
                    DType::F16 => o.abs() * 2f64.powi(-11) + 1e-7,
                    DType::I8 => scale / 127.0 * 0.5 * 1.0001,
                };
                assert!((g - o).abs() <= tol, "stored weight differs from written");
            }
        }

        let e = reference(&input, &blob);
        // Flip one byte in conv2's weights: the parser must report the CRC it computes over
        // the corrupted bytes and the one stored in the header.
        let corrupt_at = u32_at(&blob, 96 + 96 * 2 + 72) + 7;
        let mut bad = blob.clone();
        bad[corrupt_at] ^= CORRUPT_XOR;
        let stored_crc = u32_at(&blob, 8) as u32;
        assert_eq!(stored_crc, blob_crc(&blob), "writer's CRC");
        let normals: Vec<[f64; 3]> = e.normals;
        entries.push(format!(
            "ChainCase {{ dtype: \"{name}\", blob_len: {}, corrupt_at: {corrupt_at}, \
             corrupt_xor: {CORRUPT_XOR}, crc_stored: {stored_crc:#010x}, crc_corrupt: {:#010x}, \
             conv1: &{:?}, conv2: &{:?}, warped: &{:?}, logits: &{:?}, prob: &{:?}, \
             depth: &{:?}, normals: &{:?} }}",
            blob.len(),
            blob_crc(&bad),
            e.conv1,
            e.conv2,
            e.warped,
            e.logits,
            e.prob,
            e.depth,
            normals
        ));
    }
    writeln!(
        src,
        "/// Length of the largest chain blob.\npub const CHAIN_MAX_BLOB_LEN: usize = {max_len};"
    )
    .ok();
    writeln!(
        src,
        "/// Host expectations per dtype, in the order f32, f16, int8.\n\
         pub static CHAIN_CASES: [ChainCase; 3] = [{}];",
        entries.join(", ")
    )
    .ok();
}
