//! Per-pixel C x C channel attention (the DPM, docs/architecture.md A1) against an f64 oracle
//! that builds the full attention matrix.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use adr_mvs_kernel::error::{Error, ShapeError};
use adr_mvs_kernel::ops::attention::{
    attention_scratch_len, channel_attention, channel_attention_with,
};
use adr_mvs_kernel::simd::Isa;
use common::{assert_close, Rng};

const CHANNELS: [usize; 6] = [1, 3, 5, 7, 16, 17];
const PIXELS: [usize; 3] = [1, 2, 13];

fn garbage(rng: &mut Rng, len: usize) -> Vec<f32> {
    (0..len)
        .map(|i| match i % 3 {
            0 => f32::NAN,
            1 => f32::NEG_INFINITY,
            _ => f32::from_bits(rng.next_u64() as u32),
        })
        .collect()
}

/// (shared, f_dif) in f64: A = softmax_row(q k^T / sqrt C), shared = A v, f_dif = v - shared.
fn oracle(q: &[f32], k: &[f32], v: &[f32], c: usize, n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut shared = vec![0.0; c * n];
    let mut dif = vec![0.0; c * n];
    let scale = 1.0 / (c as f64).sqrt();
    for s in 0..n {
        let at = |t: &[f32], ch: usize| f64::from(t[ch * n + s]);
        for i in 0..c {
            let logits: Vec<f64> = (0..c).map(|j| at(q, i) * at(k, j) * scale).collect();
            let m = logits.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let e: Vec<f64> = logits.iter().map(|l| (l - m).exp()).collect();
            let z: f64 = e.iter().sum();
            let sh: f64 = (0..c).map(|j| e[j] / z * at(v, j)).sum();
            shared[i * n + s] = sh;
            dif[i * n + s] = at(v, i) - sh;
        }
    }
    (shared, dif)
}

#[test]
fn matches_f64_at_awkward_sizes_with_garbage_scratch() {
    let mut rng = Rng::new(21);
    for c in CHANNELS {
        for n in PIXELS {
            let q = rng.vec(c * n, -2.0, 2.0);
            let k = rng.vec(c * n, -2.0, 2.0);
            let v = rng.vec(c * n, -2.0, 2.0);
            let (want_sh, want_dif) = oracle(&q, &k, &v, c, n);
            let extra = rng.below(3);
            let mut scratch = garbage(&mut rng, attention_scratch_len(c) + extra);
            let mut dif = garbage(&mut rng, c * n);
            let mut shared = garbage(&mut rng, c * n);
            channel_attention(&q, &k, &v, c, n, &mut dif, Some(&mut shared), &mut scratch).unwrap();
            let what = format!("c={c} n={n}");
            assert_close(&format!("shared {what}"), &shared, &want_sh, 2e-6, 1e-5);
            assert_close(&format!("f_dif {what}"), &dif, &want_dif, 2e-6, 1e-5);

            // Different garbage in scratch and outputs, no `shared`: bit-identical f_dif.
            let mut scratch2 = vec![1e30f32; attention_scratch_len(c)];
            let mut dif2 = garbage(&mut rng, c * n);
            channel_attention(&q, &k, &v, c, n, &mut dif2, None, &mut scratch2).unwrap();
            for (a, b) in dif.iter().zip(&dif2) {
                assert_eq!(
                    a.to_bits(),
                    b.to_bits(),
                    "result depends on scratch ({what})"
                );
            }
        }
    }
}

#[test]
fn key_equals_value_slice() {
    // The DPM calls it with K = V; the same slice may be passed twice.
    let mut rng = Rng::new(22);
    let (c, n) = (16, 13);
    let q = rng.vec(c * n, -1.0, 1.0);
    let kv = rng.vec(c * n, -1.0, 1.0);
    let (_, want) = oracle(&q, &kv, &kv, c, n);
    let mut dif = vec![0.0; c * n];
    let mut scratch = vec![0.0; attention_scratch_len(c)];
    channel_attention(&q, &kv, &kv, c, n, &mut dif, None, &mut scratch).unwrap();
    assert_close("f_dif K = V", &dif, &want, 2e-6, 1e-5);
}

#[test]
fn single_channel_is_v_minus_v() {
    // C = 1: A = [[1]], shared = v, f_dif = 0.
    let v = [3.5f32, -2.0, 1e6];
    let mut dif = [9.0f32; 3];
    let mut shared = [9.0f32; 3];
    let mut scratch = [f32::NAN; 2];
    channel_attention(
        &[1.0, -4.0, 1e3],
        &[2.0, 7.0, -1e3],
        &v,
        1,
        3,
        &mut dif,
        Some(&mut shared),
        &mut scratch,
    )
    .unwrap();
    assert_eq!(shared, v);
    assert_eq!(dif, [0.0; 3]);
}

#[test]
fn huge_logits_stay_finite_one_hot() {
    // Logits up to ~1e8 with gaps of >= 1e5 between keys: each row is one-hot on the key
    // that maximises q_i * k_j, with no overflow.
    let (c, n) = (5, 2);
    let mut q = vec![0.0f32; c * n];
    let mut k = vec![0.0f32; c * n];
    let mut v = vec![0.0f32; c * n];
    for s in 0..n {
        for ch in 0..c {
            q[ch * n + s] = if ch % 2 == 0 { 1e4 } else { -1e4 };
            k[ch * n + s] = (ch as f32 - 2.0) * 1e4 * (s as f32 + 1.0);
            v[ch * n + s] = ch as f32 + 10.0 * s as f32;
        }
    }
    let (want_sh, want_dif) = oracle(&q, &k, &v, c, n);
    let mut dif = vec![0.0; c * n];
    let mut shared = vec![0.0; c * n];
    let mut scratch = vec![0.0; attention_scratch_len(c)];
    channel_attention(&q, &k, &v, c, n, &mut dif, Some(&mut shared), &mut scratch).unwrap();
    assert!(shared.iter().all(|x| x.is_finite()));
    assert_close("shared huge", &shared, &want_sh, 1e-5, 0.0);
    assert_close("f_dif huge", &dif, &want_dif, 1e-5, 0.0);
    // Positive q picks the largest key (index 4), negative q the smallest (index 0).
    assert_eq!(shared[0], v[4 * n]);
    assert_eq!(shared[n], v[0]);
}

#[test]
fn errors_are_typed_and_leave_outputs() {
    let (c, n) = (3, 2);
    let x = [0.5f32; 6];
    let mut dif = [9.0f32; 6];
    let mut shared = [9.0f32; 6];
    let mut scratch = [0.0f32; 6];
    let lm = |what, got, expected| {
        Error::Shape(ShapeError::LengthMismatch {
            what,
            got,
            expected,
        })
    };
    assert_eq!(attention_scratch_len(c), 6);
    assert_eq!(
        channel_attention(&x, &x, &x, 0, n, &mut dif, None, &mut scratch).unwrap_err(),
        Error::Shape(ShapeError::ZeroDimension {
            what: "channel_attention channels"
        })
    );
    assert_eq!(
        channel_attention(&x[..5], &x, &x, c, n, &mut dif, None, &mut scratch).unwrap_err(),
        lm("channel_attention q", 5, 6)
    );
    assert_eq!(
        channel_attention(&x, &x[..4], &x, c, n, &mut dif, None, &mut scratch).unwrap_err(),
        lm("channel_attention k", 4, 6)
    );
    assert_eq!(
        channel_attention(&x, &x, &x[..1], c, n, &mut dif, None, &mut scratch).unwrap_err(),
        lm("channel_attention v", 1, 6)
    );
    assert_eq!(
        channel_attention(&x, &x, &x, c, n, &mut dif[..5], None, &mut scratch).unwrap_err(),
        lm("channel_attention f_dif", 5, 6)
    );
    assert_eq!(
        channel_attention(
            &x,
            &x,
            &x,
            c,
            n,
            &mut dif,
            Some(&mut shared[..2]),
            &mut scratch
        )
        .unwrap_err(),
        lm("channel_attention shared", 2, 6)
    );
    assert_eq!(
        channel_attention(
            &x,
            &x,
            &x,
            c,
            n,
            &mut dif,
            Some(&mut shared),
            &mut scratch[..5]
        )
        .unwrap_err(),
        Error::Shape(ShapeError::ScratchTooSmall { need: 6, have: 5 })
    );
    assert_eq!(
        channel_attention(&x, &x, &x, usize::MAX, n, &mut dif, None, &mut scratch).unwrap_err(),
        Error::Shape(ShapeError::Overflow)
    );
    assert_eq!(dif, [9.0; 6]);
    assert_eq!(shared, [9.0; 6]);
    assert_eq!(attention_scratch_len(usize::MAX), usize::MAX);
    // n = 0 is fine.
    channel_attention(&[], &[], &[], c, 0, &mut [], None, &mut scratch).unwrap();
}

#[test]
fn non_finite_inputs_do_not_panic() {
    let (c, n) = (4, 3);
    let mut rng = Rng::new(23);
    for _ in 0..200 {
        let q = garbage(&mut rng, c * n);
        let k = garbage(&mut rng, c * n);
        let v = garbage(&mut rng, c * n);
        let mut dif = vec![0.0; c * n];
        let mut scratch = vec![0.0; 8];
        channel_attention(&q, &k, &v, c, n, &mut dif, None, &mut scratch).unwrap();
    }
}

#[test]
fn random_garbage_sizes_never_panic() {
    let mut rng = Rng::new(24);
    let buf = rng.vec(2048, -10.0, 10.0);
    let mut out = vec![0.0f32; 2048];
    let mut sh = vec![0.0f32; 2048];
    let mut scratch = vec![0.0f32; 128];
    for _ in 0..20_000 {
        let c = rng.below(40);
        let n = rng.below(40);
        // Half the time the right length, so the compute path runs too.
        let l: Vec<usize> = (0..5).map(|_| pick(&mut rng, c * n)).collect();
        let shared = if rng.below(2) == 0 {
            None
        } else {
            Some(&mut sh[..l[4]])
        };
        let ls = pick(&mut rng, 2 * c).min(128);
        let _ = channel_attention(
            &buf[..l[0]],
            &buf[..l[1]],
            &buf[..l[2]],
            c,
            n,
            &mut out[..l[3]],
            shared,
            &mut scratch[..ls],
        );
    }
}

fn pick(rng: &mut Rng, right: usize) -> usize {
    if rng.below(2) == 0 {
        right
    } else {
        rng.below(1700)
    }
}

/// `(f_dif, shared)` of `isa` on `q, k, v`, with garbage in the outputs and the scratch
/// beforehand.
fn attend(
    isa: Isa,
    (q, k, v): (&[f32], &[f32], &[f32]),
    c: usize,
    n: usize,
    rng: &mut Rng,
) -> (Vec<f32>, Vec<f32>) {
    let mut scratch = garbage(rng, attention_scratch_len(c) + 2);
    let (mut dif, mut shared) = (garbage(rng, c * n), garbage(rng, c * n));
    channel_attention_with(
        isa,
        q,
        k,
        v,
        c,
        n,
        &mut dif,
        Some(&mut shared),
        &mut scratch,
    )
    .unwrap();
    (dif, shared)
}

#[test]
fn every_variant_gives_the_reference_bits() {
    // Exponentials eight at a time: channel counts below, at and past eight, huge and
    // non-finite inputs in some pixels, garbage scratch.
    let mut rng = Rng::new(17);
    for c in [1, 3, 8, 9, 16, 17, 24] {
        let n = 11;
        let mut q = rng.vec(c * n, -3.0, 3.0);
        let k = rng.vec(c * n, -3.0, 3.0);
        let mut v = rng.vec(c * n, -3.0, 3.0);
        q[rng.below(c * n)] = 1e20;
        v[rng.below(c * n)] = f32::NAN;
        let run = |isa: Isa| attend(isa, (&q, &k, &v), c, n, &mut Rng::new(3));
        let want = run(Isa::Scalar);
        for isa in Isa::available() {
            let got = run(isa);
            let same = |a: &[f32], b: &[f32]| {
                a.iter()
                    .zip(b)
                    .all(|(x, y)| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()))
            };
            assert!(
                same(&got.0, &want.0) && same(&got.1, &want.1),
                "{} C={c}: differs from the reference",
                isa.name()
            );
        }
    }
}

#[test]
fn pixel_blocks_give_the_bits_of_one_pixel_at_a_time() {
    // Blocks of eight pixels and the per-pixel tail: every pixel of a 27-pixel call equals
    // the same pixel run alone (n = 1 never takes a block), on every variant.
    let mut rng = Rng::new(29);
    for c in [1, 5, 8, 16, 17] {
        let n = 27;
        let mut q = rng.vec(c * n, -3.0, 3.0);
        let k = rng.vec(c * n, -3.0, 3.0);
        let mut v = rng.vec(c * n, -3.0, 3.0);
        q[rng.below(c * n)] = -1e20;
        v[rng.below(c * n)] = f32::INFINITY;
        for isa in Isa::available() {
            let (dif, shared) = attend(isa, (&q, &k, &v), c, n, &mut rng);
            for s in 0..n {
                let one = |t: &[f32]| (0..c).map(|ch| t[ch * n + s]).collect::<Vec<_>>();
                let (d1, s1) = attend(isa, (&one(&q), &one(&k), &one(&v)), c, 1, &mut rng);
                let same =
                    |a: f32, b: f32| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
                for ch in 0..c {
                    assert!(
                        same(dif[ch * n + s], d1[ch]) && same(shared[ch * n + s], s1[ch]),
                        "{} C={c} pixel {s} channel {ch}",
                        isa.name()
                    );
                }
            }
        }
    }
}
