//! Activations, layer norm and the per-pixel linear layer against f64 oracles.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use adr_mvs_kernel::error::{Error, ShapeError};
use adr_mvs_kernel::ops::activation::{self, Activation};
use adr_mvs_kernel::ops::linear::linear;
use adr_mvs_kernel::ops::norm::{layer_norm, layer_norm_inplace, DEFAULT_EPS};
use adr_mvs_kernel::simd::Isa;
use adr_mvs_kernel::weights::Weights;
use common::{assert_close, Rng};
use half::f16;

const CHANNELS: [usize; 6] = [1, 3, 5, 7, 16, 17];
const PIXELS: [usize; 3] = [1, 2, 13];

fn garbage(rng: &mut Rng, len: usize) -> Vec<f32> {
    (0..len)
        .map(|i| match i % 4 {
            0 => f32::NAN,
            1 => f32::INFINITY,
            2 => rng.range(-1e30, 1e30),
            _ => f32::from_bits(rng.next_u64() as u32),
        })
        .collect()
}

// ---- activations ---------------------------------------------------------------------------

fn oracle(act: Activation, x: f64) -> f64 {
    match act {
        Activation::Relu => x.max(0.0),
        Activation::Sigmoid => 1.0 / (1.0 + (-x).exp()),
        Activation::Softplus => {
            // PyTorch: identity above the threshold 20.
            if x > 20.0 {
                x
            } else {
                x.exp().ln_1p()
            }
        }
        Activation::Tanh => x.tanh(),
        Activation::Gelu => 0.5 * x * libm::erfc(-x / std::f64::consts::SQRT_2),
    }
}

#[test]
fn activations_match_f64_at_awkward_lengths() {
    let mut rng = Rng::new(1);
    for act in Activation::ALL {
        for len in [0usize, 1, 2, 13, 1000] {
            let x = rng.vec(len, -25.0, 25.0);
            let want: Vec<f64> = x.iter().map(|&v| oracle(act, f64::from(v))).collect();
            let mut out = garbage(&mut rng, len);
            act.apply_into(&x, &mut out).unwrap();
            assert_close(act.name(), &out, &want, 1e-6, 1e-6);
            let mut inplace = x.clone();
            act.apply_inplace(&mut inplace);
            for (a, b) in inplace.iter().zip(&out) {
                assert_eq!(a.to_bits(), b.to_bits(), "{}: in-place differs", act.name());
            }
        }
    }
}

#[test]
fn activation_free_functions_are_the_enum() {
    let mut rng = Rng::new(2);
    let x = rng.vec(37, -8.0, 8.0);
    type InPlace = fn(&mut [f32]);
    let fns: [(Activation, InPlace); 5] = [
        (Activation::Relu, activation::relu_inplace),
        (Activation::Sigmoid, activation::sigmoid_inplace),
        (Activation::Softplus, activation::softplus_inplace),
        (Activation::Tanh, activation::tanh_inplace),
        (Activation::Gelu, activation::gelu_inplace),
    ];
    for (act, f) in fns {
        let mut a = x.clone();
        f(&mut a);
        let want: Vec<f64> = x.iter().map(|&v| oracle(act, f64::from(v))).collect();
        assert_close(act.name(), &a, &want, 1e-6, 1e-6);
    }
}

#[test]
fn activation_special_values() {
    let x = [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        0.0,
        -0.0,
        1e30,
        -1e30,
    ];
    let expect: [(Activation, [f32; 7]); 5] = [
        (
            Activation::Relu,
            [f32::NAN, f32::INFINITY, 0.0, 0.0, 0.0, 1e30, 0.0],
        ),
        (
            Activation::Sigmoid,
            [f32::NAN, 1.0, 0.0, 0.5, 0.5, 1.0, 0.0],
        ),
        (
            Activation::Softplus,
            [
                f32::NAN,
                f32::INFINITY,
                0.0,
                std::f32::consts::LN_2,
                std::f32::consts::LN_2,
                1e30,
                0.0,
            ],
        ),
        (Activation::Tanh, [f32::NAN, 1.0, -1.0, 0.0, 0.0, 1.0, -1.0]),
        (
            Activation::Gelu,
            [f32::NAN, f32::INFINITY, 0.0, 0.0, 0.0, 1e30, 0.0],
        ),
    ];
    for (act, want) in expect {
        for (&xi, &wi) in x.iter().zip(&want) {
            let got = act.apply(xi);
            if wi.is_nan() {
                assert!(got.is_nan(), "{}({xi}) = {got}, want NaN", act.name());
            } else {
                assert!(
                    got == wi || (got - wi).abs() <= 1e-7 * wi.abs(),
                    "{}({xi}) = {got}, want {wi}",
                    act.name()
                );
            }
        }
    }
}

#[test]
fn activation_length_mismatch_is_typed_and_leaves_output() {
    let mut out = [7.0f32; 4];
    let err = Activation::Gelu
        .apply_into(&[1.0, 2.0, 3.0], &mut out)
        .unwrap_err();
    assert_eq!(
        err,
        Error::Shape(ShapeError::LengthMismatch {
            what: "activation output",
            got: 4,
            expected: 3
        })
    );
    assert_eq!(out, [7.0; 4]);
}

#[test]
fn activation_names() {
    let names: Vec<&str> = Activation::ALL.iter().map(|a| a.name()).collect();
    assert_eq!(names, ["relu", "sigmoid", "softplus", "tanh", "gelu"]);
}

// ---- layer norm ----------------------------------------------------------------------------

fn layer_norm_oracle(x: &[f32], c: usize, n: usize, g: &[f32], b: &[f32], eps: f64) -> Vec<f64> {
    let mut y = vec![0.0; c * n];
    for j in 0..n {
        let v: Vec<f64> = (0..c).map(|ch| f64::from(x[ch * n + j])).collect();
        let mean = v.iter().sum::<f64>() / c as f64;
        let var = v.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / c as f64;
        for ch in 0..c {
            y[ch * n + j] =
                (v[ch] - mean) / (var + eps).sqrt() * f64::from(g[ch]) + f64::from(b[ch]);
        }
    }
    y
}

#[test]
fn layer_norm_matches_f64_at_awkward_sizes() {
    let mut rng = Rng::new(3);
    for c in CHANNELS {
        for n in PIXELS {
            let mut x = rng.vec(c * n, -3.0, 3.0);
            // A per-pixel offset, so the mean is not ~0.
            for j in 0..n {
                let off = rng.range(-5.0, 5.0);
                for ch in 0..c {
                    x[ch * n + j] += off;
                }
            }
            let g = rng.vec(c, 0.5, 2.0);
            let b = rng.vec(c, -1.0, 1.0);
            let want = layer_norm_oracle(&x, c, n, &g, &b, f64::from(DEFAULT_EPS));
            let mut out = garbage(&mut rng, c * n);
            layer_norm(&x, c, n, &g, &b, DEFAULT_EPS, &mut out).unwrap();
            assert_close(&format!("layer_norm c={c} n={n}"), &out, &want, 2e-5, 1e-5);
            let mut inplace = x.clone();
            layer_norm_inplace(&mut inplace, c, n, &g, &b, DEFAULT_EPS).unwrap();
            for (a, o) in inplace.iter().zip(&out) {
                assert_eq!(
                    a.to_bits(),
                    o.to_bits(),
                    "layer_norm in-place differs (c={c} n={n})"
                );
            }
        }
    }
}

#[test]
fn layer_norm_large_mean_is_stable() {
    // Mean 1e3, spread 1: the one-pass E[x^2] - E[x]^2 formula would lose the variance
    // (x^2 ~ 1e6 has an ulp of 0.06). The two-pass result stays close to f64.
    let mut rng = Rng::new(4);
    let (c, n) = (16, 13);
    let x: Vec<f32> = (0..c * n).map(|_| 1000.0 + rng.range(-1.0, 1.0)).collect();
    let g = vec![1.0; c];
    let b = vec![0.0; c];
    let want = layer_norm_oracle(&x, c, n, &g, &b, 1e-5);
    let mut out = vec![0.0; c * n];
    layer_norm(&x, c, n, &g, &b, 1e-5, &mut out).unwrap();
    assert_close("layer_norm mean 1e3", &out, &want, 5e-4, 0.0);
}

#[test]
fn layer_norm_single_channel_gives_beta() {
    // C = 1: x - mean = 0 exactly, so y = beta.
    let x = [3.0f32, -7.5, 1e20];
    let mut out = [0.0f32; 3];
    layer_norm(&x, 1, 3, &[2.0], &[0.25], DEFAULT_EPS, &mut out).unwrap();
    assert_eq!(out, [0.25; 3]);
}

#[test]
fn layer_norm_errors_are_typed() {
    let x = [0.0f32; 6];
    let mut out = [9.0f32; 6];
    let g = [1.0f32; 3];
    let b = [0.0f32; 3];
    let lm = |what, got, expected| {
        Error::Shape(ShapeError::LengthMismatch {
            what,
            got,
            expected,
        })
    };
    assert_eq!(
        layer_norm(&x, 0, 2, &[], &[], 1e-5, &mut out).unwrap_err(),
        Error::Shape(ShapeError::ZeroDimension {
            what: "layer_norm channels"
        })
    );
    assert_eq!(
        layer_norm(&x[..5], 3, 2, &g, &b, 1e-5, &mut out).unwrap_err(),
        lm("layer_norm input", 5, 6)
    );
    assert_eq!(
        layer_norm(&x, 3, 2, &g[..2], &b, 1e-5, &mut out).unwrap_err(),
        lm("layer_norm gamma", 2, 3)
    );
    assert_eq!(
        layer_norm(&x, 3, 2, &g, &b[..1], 1e-5, &mut out).unwrap_err(),
        lm("layer_norm beta", 1, 3)
    );
    assert_eq!(
        layer_norm(&x, 3, 2, &g, &b, 1e-5, &mut out[..4]).unwrap_err(),
        lm("layer_norm output", 4, 6)
    );
    for eps in [-1e-5, f32::NAN, f32::INFINITY] {
        assert!(matches!(
            layer_norm(&x, 3, 2, &g, &b, eps, &mut out).unwrap_err(),
            Error::InvalidParameter { .. }
        ));
    }
    assert_eq!(
        layer_norm(&x, usize::MAX, 2, &g, &b, 1e-5, &mut out).unwrap_err(),
        Error::Shape(ShapeError::Overflow)
    );
    assert_eq!(out, [9.0; 6], "output must be untouched on error");
    let mut y = x;
    assert!(layer_norm_inplace(&mut y, 3, 2, &g, &b[..2], 1e-5).is_err());
}

// ---- linear ----------------------------------------------------------------------------------

/// The three precisions of one `[c_out, c_in]` weight matrix, and the exact f64 value of
/// each stored weight (the oracle uses the dequantised values, so only the op's arithmetic is
/// under test).
struct WeightSet {
    f32s: Vec<f32>,
    f16s: Vec<f16>,
    i8s: Vec<i8>,
    scales: Vec<f32>,
}

impl WeightSet {
    fn new(rng: &mut Rng, c_out: usize, c_in: usize) -> Self {
        let f32s = rng.vec(c_out * c_in, -1.0, 1.0);
        let f16s = f32s.iter().map(|&v| f16::from_f32(v)).collect();
        let mut i8s = Vec::new();
        let mut scales = Vec::new();
        for o in 0..c_out {
            let row = &f32s[o * c_in..(o + 1) * c_in];
            let amax = row.iter().fold(0.0f32, |a, v| a.max(v.abs())).max(1e-6);
            let s = amax / 127.0;
            scales.push(s);
            i8s.extend(
                row.iter()
                    .map(|v| (v / s).round().clamp(-127.0, 127.0) as i8),
            );
        }
        WeightSet {
            f32s,
            f16s,
            i8s,
            scales,
        }
    }

    fn views(&self) -> [(Weights<'_>, Vec<f64>); 3] {
        let c_in = self.i8s.len() / self.scales.len();
        [
            (
                Weights::f32(&self.f32s),
                self.f32s.iter().map(|&v| f64::from(v)).collect(),
            ),
            (
                Weights::f16(&self.f16s),
                self.f16s.iter().map(|v| f64::from(v.to_f32())).collect(),
            ),
            (
                Weights::int8(&self.i8s, &self.scales).unwrap(),
                self.i8s
                    .iter()
                    .enumerate()
                    .map(|(i, &q)| f64::from(q) * f64::from(self.scales[i / c_in]))
                    .collect(),
            ),
        ]
    }
}

fn linear_oracle(
    x: &[f32],
    c_in: usize,
    n: usize,
    w: &[f64],
    bias: Option<&[f32]>,
    c_out: usize,
) -> Vec<f64> {
    let mut y = vec![0.0; c_out * n];
    for o in 0..c_out {
        for j in 0..n {
            let mut s = bias.map_or(0.0, |b| f64::from(b[o]));
            for i in 0..c_in {
                s += w[o * c_in + i] * f64::from(x[i * n + j]);
            }
            y[o * n + j] = s;
        }
    }
    y
}

#[test]
fn linear_matches_f64_for_every_dtype_and_awkward_size() {
    let mut rng = Rng::new(5);
    for c_in in CHANNELS {
        for c_out in CHANNELS {
            for n in PIXELS {
                let x = rng.vec(c_in * n, -2.0, 2.0);
                let ws = WeightSet::new(&mut rng, c_out, c_in);
                let bias = rng.vec(c_out, -1.0, 1.0);
                for (w, w64) in ws.views() {
                    for b in [None, Some(bias.as_slice())] {
                        let want = linear_oracle(&x, c_in, n, &w64, b, c_out);
                        let mut out = garbage(&mut rng, c_out * n);
                        linear(&x, c_in, n, w, b, c_out, &mut out).unwrap();
                        assert_close(
                            &format!(
                                "linear {:?} c_in={c_in} c_out={c_out} n={n} bias={}",
                                w.dtype(),
                                b.is_some()
                            ),
                            &out,
                            &want,
                            1e-5,
                            1e-5,
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn linear_errors_are_typed_and_leave_output() {
    let x = [1.0f32; 8]; // c_in 4, n 2
    let w = [0.5f32; 12]; // c_out 3
    let mut out = [9.0f32; 6];
    let lm = |what, got, expected| {
        Error::Shape(ShapeError::LengthMismatch {
            what,
            got,
            expected,
        })
    };
    let wf = Weights::f32(&w);
    assert_eq!(
        linear(&x, 0, 2, wf, None, 3, &mut out).unwrap_err(),
        Error::Shape(ShapeError::ZeroDimension {
            what: "linear c_in"
        })
    );
    assert_eq!(
        linear(&x, 4, 2, wf, None, 0, &mut out).unwrap_err(),
        Error::Shape(ShapeError::ZeroDimension {
            what: "linear c_out"
        })
    );
    assert_eq!(
        linear(&x[..7], 4, 2, wf, None, 3, &mut out).unwrap_err(),
        lm("linear input", 7, 8)
    );
    assert_eq!(
        linear(&x, 4, 2, wf, None, 3, &mut out[..5]).unwrap_err(),
        lm("linear output", 5, 6)
    );
    assert_eq!(
        linear(&x, 4, 2, Weights::f32(&w[..11]), None, 3, &mut out).unwrap_err(),
        lm("linear weights", 11, 12)
    );
    assert_eq!(
        linear(&x, 4, 2, wf, Some(&[0.0; 2]), 3, &mut out).unwrap_err(),
        lm("linear bias", 2, 3)
    );
    assert_eq!(
        linear(&x, usize::MAX, 2, wf, None, 3, &mut out).unwrap_err(),
        Error::Shape(ShapeError::Overflow)
    );
    // int8 scale groups that do not line up with the 3 output rows of 4.
    let q = [1i8; 12];
    for scales in [&[0.1f32; 2][..], &[0.1f32; 6][..]] {
        let wq = Weights::int8(&q, scales).unwrap();
        assert!(matches!(
            linear(&x, 4, 2, wq, None, 3, &mut out).unwrap_err(),
            Error::Shape(ShapeError::Unsupported { .. })
        ));
    }
    assert_eq!(out, [9.0; 6], "output must be untouched on error");
    // n = 0 is an empty tile: fine.
    linear(&[], 4, 0, wf, None, 3, &mut []).unwrap();
}

#[test]
fn random_garbage_sizes_never_panic() {
    let mut rng = Rng::new(6);
    let buf = rng.vec(4096, -1e3, 1e3);
    let mut out = vec![0.0f32; 4096];
    let q: Vec<i8> = (0..4096).map(|_| rng.next_u64() as i8).collect();
    for _ in 0..20_000 {
        let c = rng.below(40);
        let n = rng.below(40);
        let c2 = rng.below(40);
        // Half the time the right length, so the compute paths run too.
        let la = pick(&mut rng, c * n);
        let out_right = if rng.below(2) == 0 { c * n } else { c2 * n };
        let lb = pick(&mut rng, out_right);
        let lw = pick(&mut rng, c * c2);
        let lg = pick(&mut rng, c).min(45);
        let _ = layer_norm(
            &buf[..la],
            c,
            n,
            &buf[..lg],
            &buf[..rng.below(45)],
            rng.range(-1.0, 1.0),
            &mut out[..lb],
        );
        let w = match rng.below(3) {
            0 => Weights::f32(&buf[..lw]),
            1 => Weights::int8(&q[..lw], &buf[..rng.below(40).max(1)]).unwrap_or(Weights::f32(&[])),
            _ => Weights::f32(&buf[..c * c2]),
        };
        let bias = if rng.below(2) == 0 {
            None
        } else {
            Some(&buf[..pick(&mut rng, c2).min(45)])
        };
        let _ = linear(&buf[..la], c, n, w, bias, c2, &mut out[..lb]);
        let _ = Activation::ALL[rng.below(5)].apply_into(&buf[..la], &mut out[..lb]);
    }
}

fn pick(rng: &mut Rng, right: usize) -> usize {
    if rng.below(2) == 0 {
        right
    } else {
        rng.below(1700)
    }
}

#[test]
fn linear_over_several_pixel_chunks_matches_f64() {
    // Past the operator's 256-pixel chunks: a full chunk, a second one and a short tail.
    let mut rng = Rng::new(55);
    let (c_in, c_out, n) = (5, 3, 601);
    let x = rng.vec(c_in * n, -2.0, 2.0);
    let ws = WeightSet::new(&mut rng, c_out, c_in);
    let bias = rng.vec(c_out, -1.0, 1.0);
    for (w, w64) in ws.views() {
        let want = linear_oracle(&x, c_in, n, &w64, Some(&bias), c_out);
        let mut out = garbage(&mut rng, c_out * n);
        linear(&x, c_in, n, w, Some(&bias), c_out, &mut out).unwrap();
        assert_close(
            &format!("linear {:?} n={n}", w.dtype()),
            &out,
            &want,
            1e-5,
            1e-5,
        );
    }
}

#[test]
fn layer_norm_in_pixel_blocks_gives_the_bits_of_one_pixel_at_a_time() {
    // `layer_norm` takes eight pixels per vector and the rest one at a time;
    // `layer_norm_inplace` always goes one pixel at a time: the same bits either way.
    let mut rng = Rng::new(56);
    for c in [1, 3, 8, 17] {
        let n = 37;
        let mut x = rng.vec(c * n, -3.0, 3.0);
        x[rng.below(c * n)] = f32::NAN;
        x[rng.below(c * n)] = 1e30;
        let g = rng.vec(c, 0.5, 1.5);
        let b = rng.vec(c, -0.5, 0.5);
        let mut out = garbage(&mut rng, c * n);
        layer_norm(&x, c, n, &g, &b, DEFAULT_EPS, &mut out).unwrap();
        let mut one = x.clone();
        layer_norm_inplace(&mut one, c, n, &g, &b, DEFAULT_EPS).unwrap();
        for (i, (a, e)) in out.iter().zip(&one).enumerate() {
            assert!(
                a.to_bits() == e.to_bits() || (a.is_nan() && e.is_nan()),
                "c={c} element {i}: {a} against {e}"
            );
        }
    }
}

#[test]
fn gelu_on_every_variant_is_the_scalar_gelu_to_the_bit() {
    // The fast variants take erfc eight values at a time through each `erfcf` range computed
    // on every lane: every 4099th bit pattern (both signs, NaN and infinities), each range's
    // threshold and its neighbours, and a tail of 5 past the eight-value blocks.
    let mut x: Vec<f32> = (0..=u32::MAX / 4099)
        .map(|i| f32::from_bits(i * 4099))
        .collect();
    for t in [
        0x2380_0000u32,
        0x3e80_0000,
        0x3f58_0000,
        0x3fa0_0000,
        0x4036_db6d,
        0x41e0_0000,
    ] {
        // erfc's argument is -x / sqrt 2: these x put it on each threshold.
        let at = f32::from_bits(t) * core::f32::consts::SQRT_2;
        for d in -2i32..=2 {
            let b = at.to_bits().wrapping_add_signed(d);
            x.extend([f32::from_bits(b), -f32::from_bits(b)]);
        }
    }
    x.extend([f32::INFINITY, f32::NEG_INFINITY, f32::NAN, 0.0, -0.0]);
    while x.len() % 8 != 5 {
        x.push(1.5);
    }
    let want: Vec<f32> = x.iter().map(|&v| adr_mvs_kernel::math::gelu(v)).collect();
    for isa in Isa::available() {
        let mut got = x.clone();
        activation::gelu_inplace_with(isa, &mut got).unwrap();
        let bad = got
            .iter()
            .zip(&want)
            .position(|(g, w)| !(g.to_bits() == w.to_bits() || (g.is_nan() && w.is_nan())));
        assert!(
            bad.is_none(),
            "{}: gelu({:e}) = {:e}, scalar {:e}",
            isa.name(),
            x[bad.unwrap_or(0)],
            got[bad.unwrap_or(0)],
            want[bad.unwrap_or(0)]
        );
    }
}
