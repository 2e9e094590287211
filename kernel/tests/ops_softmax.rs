//! Softmax over depth, depth regression, confidence and the fused path against f64 oracles.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use adr_mvs_kernel::error::{Error, ShapeError};
use adr_mvs_kernel::ops::softmax::{
    confidence, depth_regression, softmax_depth, softmax_depth_inplace, softmax_regression,
    softmax_regression_with, Confidence, Hypotheses,
};
use adr_mvs_kernel::simd::Isa;
use common::{assert_close, Rng};

const DEPTHS: [usize; 9] = [1, 2, 3, 5, 7, 16, 17, 32, 48];
const PIXELS: [usize; 3] = [1, 2, 13];

fn garbage(rng: &mut Rng, len: usize) -> Vec<f32> {
    (0..len)
        .map(|i| match i % 3 {
            0 => f32::NAN,
            1 => f32::INFINITY,
            _ => f32::from_bits(rng.next_u64() as u32),
        })
        .collect()
}

/// f64 softmax over depth of a (d, n) volume.
fn softmax64(x: &[f32], d: usize, n: usize) -> Vec<f64> {
    let mut p = vec![0.0; d * n];
    for j in 0..n {
        let m = (0..d)
            .map(|l| f64::from(x[l * n + j]))
            .fold(f64::NEG_INFINITY, f64::max);
        let z: f64 = (0..d).map(|l| (f64::from(x[l * n + j]) - m).exp()).sum();
        for l in 0..d {
            p[l * n + j] = (f64::from(x[l * n + j]) - m).exp() / z;
        }
    }
    p
}

fn regression64(p: &[f64], hyp: &[f64], d: usize, n: usize) -> Vec<f64> {
    (0..n)
        .map(|j| (0..d).map(|l| p[l * n + j] * hyp[l * n + j]).sum())
        .collect()
}

/// CasMVSNet's confidence, literally: pad P with one zero before and two after along D,
/// 4-wide window sums, gathered at clamp(trunc(sum_l l P(l)), 0, D - 1). Also returns the
/// fractional index, so callers can skip pixels that sit on an integer boundary.
fn sum4_64(p: &[f64], d: usize, n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut conf = vec![0.0; n];
    let mut frac = vec![0.0; n];
    for j in 0..n {
        let mut padded = vec![0.0; d + 3];
        for l in 0..d {
            padded[l + 1] = p[l * n + j];
        }
        let sum4: Vec<f64> = (0..d).map(|i| padded[i..i + 4].iter().sum()).collect();
        let t: f64 = (0..d).map(|l| l as f64 * p[l * n + j]).sum();
        let idx = (t.trunc() as i64).clamp(0, d as i64 - 1) as usize;
        conf[j] = sum4[idx];
        frac[j] = t;
    }
    (conf, frac)
}

fn max64(p: &[f64], d: usize, n: usize) -> Vec<f64> {
    (0..n)
        .map(|j| {
            (0..d)
                .map(|l| p[l * n + j])
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .collect()
}

/// Random logits: smooth peaks plus noise, with a scale that varies per pixel.
fn logits(rng: &mut Rng, d: usize, n: usize) -> Vec<f32> {
    let mut x = vec![0.0; d * n];
    for j in 0..n {
        let c = rng.range(0.0, d as f32);
        let w = rng.range(0.5, 5.0);
        let amp = rng.range(0.0, 30.0);
        for l in 0..d {
            x[l * n + j] = amp * (-((l as f32 - c) / w).powi(2)).exp() + rng.range(-2.0, 2.0);
        }
    }
    x
}

#[test]
fn softmax_matches_f64_at_awkward_sizes() {
    let mut rng = Rng::new(31);
    for d in DEPTHS {
        for n in PIXELS {
            let x = logits(&mut rng, d, n);
            let want = softmax64(&x, d, n);
            let mut p = garbage(&mut rng, d * n);
            softmax_depth(&x, d, n, &mut p).unwrap();
            assert_close(&format!("softmax d={d} n={n}"), &p, &want, 1e-7, 1e-6);
            let mut inplace = x.clone();
            softmax_depth_inplace(&mut inplace, d, n).unwrap();
            for (a, b) in inplace.iter().zip(&p) {
                assert_eq!(a.to_bits(), b.to_bits(), "in-place differs (d={d} n={n})");
            }
        }
    }
}

#[test]
fn softmax_extreme_finite_logits() {
    let n = 4;
    let d = 5;
    // Pixel 0: logits 1e4 apart -> exactly one-hot. Pixel 1: all equal -> 1/D.
    // Pixel 2: +-3e38 (differences overflow to -inf -> 0). Pixel 3: all hugely negative.
    let cols: [[f32; 5]; 4] = [
        [0.0, 1e4, 2e4, 3e4, -1e4],
        [7.0; 5],
        [3e38, -3e38, 3e38, -3e38, 0.0],
        [-1e30, -1e30, -1e30 + 1e24, -1e30, -1e30],
    ];
    let mut x = vec![0.0f32; d * n];
    for (j, col) in cols.iter().enumerate() {
        for l in 0..d {
            x[l * n + j] = col[l];
        }
    }
    let mut p = vec![0.0; d * n];
    softmax_depth(&x, d, n, &mut p).unwrap();
    let at = |l: usize, j: usize| p[l * n + j];
    assert_eq!(
        [at(0, 0), at(1, 0), at(2, 0), at(3, 0), at(4, 0)],
        [0.0, 0.0, 0.0, 1.0, 0.0]
    );
    for l in 0..d {
        assert!((at(l, 1) - 0.2).abs() < 1e-7);
    }
    assert_eq!(
        [at(0, 2), at(1, 2), at(2, 2), at(3, 2), at(4, 2)],
        [0.5, 0.0, 0.5, 0.0, 0.0]
    );
    assert_eq!(
        [at(0, 3), at(1, 3), at(2, 3), at(3, 3), at(4, 3)],
        [0.0, 0.0, 1.0, 0.0, 0.0]
    );
}

#[test]
fn softmax_non_finite_logits_documented_behaviour() {
    let d = 4;
    let cols: [[f32; 4]; 6] = [
        [f32::NEG_INFINITY, 1.0, f32::NEG_INFINITY, 1.0], // -inf -> exactly 0
        [f32::NAN, 1.0, 2.0, 3.0],                        // NaN -> pixel NaN
        [f32::INFINITY, 1.0, 2.0, 3.0],                   // +inf -> pixel NaN
        [f32::NEG_INFINITY; 4],                           // all -inf -> pixel NaN
        [1.0, 2.0, f32::NAN, f32::INFINITY],              // both -> NaN
        [0.0, 0.0, 0.0, 0.0],                             // neighbour stays clean
    ];
    let n = cols.len();
    let mut x = vec![0.0f32; d * n];
    for (j, col) in cols.iter().enumerate() {
        for l in 0..d {
            x[l * n + j] = col[l];
        }
    }
    let mut p = vec![0.0; d * n];
    softmax_depth(&x, d, n, &mut p).unwrap();
    let col = |j: usize| (0..d).map(|l| p[l * n + j]).collect::<Vec<_>>();
    assert_eq!(col(0), [0.0, 0.5, 0.0, 0.5]);
    for j in 1..5 {
        assert!(col(j).iter().all(|v| v.is_nan()), "pixel {j}: {:?}", col(j));
    }
    assert_eq!(col(5), [0.25; 4]);

    // Fused path: same pixels give NaN depth/confidence, finite ones do not.
    let hyp = [1.0f32, 2.0, 3.0, 4.0];
    let mut depth = vec![0.0; n];
    let mut conf = vec![0.0; n];
    softmax_regression(
        &x,
        d,
        n,
        Hypotheses::Shared(&hyp),
        &mut depth,
        Some((Confidence::Sum4, &mut conf)),
    )
    .unwrap();
    assert!((depth[0] - 3.0).abs() < 1e-6 && (depth[5] - 2.5).abs() < 1e-6);
    assert!(depth[1..5].iter().all(|v| v.is_nan()));
    assert!(conf[1..5].iter().all(|v| v.is_nan()));
}

/// Per-pixel hypotheses: uniform over [centre - R, centre + R] with 2R = span.
fn per_pixel_hypotheses(
    rng: &mut Rng,
    d: usize,
    n: usize,
    span: f32,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut start = vec![0.0; n];
    let mut step = vec![0.0; n];
    let mut hyp = vec![0.0; d * n];
    for j in 0..n {
        let centre = rng.range(50.0, 2000.0);
        start[j] = centre - span / 2.0;
        step[j] = if d > 1 { span / (d - 1) as f32 } else { 0.0 };
        for l in 0..d {
            hyp[l * n + j] = start[j] + l as f32 * step[j];
        }
    }
    (hyp, start, step)
}

#[test]
fn regression_matches_f64_for_each_hypothesis_kind() {
    let mut rng = Rng::new(32);
    for d in DEPTHS {
        for n in PIXELS {
            // Arbitrary non-negative weights: regression uses P as given.
            let p: Vec<f32> = rng.vec(d * n, 0.0, 1.0);
            let p64: Vec<f64> = p.iter().map(|&v| f64::from(v)).collect();
            let (hyp, start, step) = per_pixel_hypotheses(&mut rng, d, n, 100.0);
            let shared: Vec<f32> = (0..d).map(|l| 400.0 + 3.0 * l as f32).collect();
            let shared_full: Vec<f64> = (0..d * n).map(|i| f64::from(shared[i / n])).collect();
            let uniform_full: Vec<f64> = (0..d * n)
                .map(|i| f64::from(start[i % n] + (i / n) as f32 * step[i % n]))
                .collect();
            let hyp64: Vec<f64> = hyp.iter().map(|&v| f64::from(v)).collect();
            for (name, h, h64) in [
                ("per-pixel", Hypotheses::PerPixel(&hyp), &hyp64),
                ("shared", Hypotheses::Shared(&shared), &shared_full),
                (
                    "uniform",
                    Hypotheses::Uniform {
                        start: &start,
                        step: &step,
                    },
                    &uniform_full,
                ),
            ] {
                let want = regression64(&p64, h64, d, n);
                let mut depth = garbage(&mut rng, n);
                depth_regression(&p, d, n, h, &mut depth).unwrap();
                // Compensated sums: about one ulp of the result.
                assert_close(
                    &format!("regression {name} d={d} n={n}"),
                    &depth,
                    &want,
                    1e-5,
                    2.5e-7,
                );
            }
        }
    }
}

#[test]
fn regression_48_over_100m_within_a_millimetre_of_f64() {
    // The brief's target: 48 candidates spanning 100 m, regressed depth within 1e-3 m of the
    // f64 softmax + regression of the same f32 logits; both the two-step and the fused path.
    let mut rng = Rng::new(33);
    let (d, n) = (48, 4000);
    let x = logits(&mut rng, d, n);
    let (hyp, start, step) = per_pixel_hypotheses(&mut rng, d, n, 100.0);
    let hyp64: Vec<f64> = hyp.iter().map(|&v| f64::from(v)).collect();
    let want = regression64(&softmax64(&x, d, n), &hyp64, d, n);

    let mut p = vec![0.0; d * n];
    softmax_depth(&x, d, n, &mut p).unwrap();
    let mut two_step = vec![0.0; n];
    depth_regression(&p, d, n, Hypotheses::PerPixel(&hyp), &mut two_step).unwrap();
    assert_close("two-step depth", &two_step, &want, 1e-3, 0.0);

    for h in [
        Hypotheses::PerPixel(&hyp),
        Hypotheses::Uniform {
            start: &start,
            step: &step,
        },
    ] {
        let mut fused = vec![0.0; n];
        softmax_regression(&x, d, n, h, &mut fused, None).unwrap();
        assert_close("fused depth", &fused, &want, 1e-3, 0.0);
    }
}

#[test]
fn confidence_matches_casmvsnet_and_gomvs_definitions() {
    let mut rng = Rng::new(34);
    for d in DEPTHS {
        for n in PIXELS {
            let x = logits(&mut rng, d, n);
            let mut p = vec![0.0; d * n];
            softmax_depth(&x, d, n, &mut p).unwrap();
            let p64: Vec<f64> = p.iter().map(|&v| f64::from(v)).collect();

            let mut max_c = garbage(&mut rng, n);
            confidence(&p, d, n, Confidence::MaxProb, &mut max_c).unwrap();
            assert_close(
                &format!("max prob d={d} n={n}"),
                &max_c,
                &max64(&p64, d, n),
                0.0,
                0.0,
            );

            let (want, frac) = sum4_64(&p64, d, n);
            let mut s4 = garbage(&mut rng, n);
            confidence(&p, d, n, Confidence::Sum4, &mut s4).unwrap();
            for j in 0..n {
                // A fractional index within rounding of an integer may floor either way.
                if (frac[j] - frac[j].round()).abs() < 1e-4 {
                    continue;
                }
                assert!(
                    (f64::from(s4[j]) - want[j]).abs() <= 1e-6,
                    "sum4 d={d} n={n} j={j}: {} vs {}",
                    s4[j],
                    want[j]
                );
            }
        }
    }
}

#[test]
fn sum4_window_at_the_volume_edges() {
    // D = 6, one pixel: the window is [idx - 1, idx + 2] clipped to [0, 5].
    let d = 6;
    let cases: [([f32; 6], f32); 3] = [
        ([0.7, 0.1, 0.1, 0.05, 0.05, 0.0], 0.9), // t = 0.5 -> idx 0 -> P0 + P1 + P2
        ([0.05, 0.0, 0.05, 0.1, 0.0, 0.8], 0.9), // t = 4.4 -> idx 4 -> P3 + P4 + P5
        ([0.1, 0.0, 0.4, 0.4, 0.0, 0.1], 0.8),   // t = 2.5 -> idx 2 -> P1..=P4
    ];
    for (p, want) in cases {
        let mut out = [0.0f32];
        confidence(&p, d, 1, Confidence::Sum4, &mut out).unwrap();
        assert!(
            (out[0] - want).abs() < 1e-6,
            "{p:?}: {} want {want}",
            out[0]
        );
    }
    // D = 1: the window is the single hypothesis.
    let mut out = [0.0f32];
    confidence(&[1.0], 1, 1, Confidence::Sum4, &mut out).unwrap();
    assert_eq!(out, [1.0]);
}

#[test]
fn fused_equals_two_step() {
    let mut rng = Rng::new(35);
    for d in DEPTHS {
        for n in PIXELS {
            let x = logits(&mut rng, d, n);
            let (hyp, _, _) = per_pixel_hypotheses(&mut rng, d, n, 100.0);
            let mut p = vec![0.0; d * n];
            softmax_depth(&x, d, n, &mut p).unwrap();
            let mut depth = vec![0.0; n];
            depth_regression(&p, d, n, Hypotheses::PerPixel(&hyp), &mut depth).unwrap();
            let depth64: Vec<f64> = depth.iter().map(|&v| f64::from(v)).collect();
            for kind in [Confidence::MaxProb, Confidence::Sum4] {
                let mut conf = vec![0.0; n];
                confidence(&p, d, n, kind, &mut conf).unwrap();
                let conf64: Vec<f64> = conf.iter().map(|&v| f64::from(v)).collect();
                let mut fd = garbage(&mut rng, n);
                let mut fc = garbage(&mut rng, n);
                softmax_regression(
                    &x,
                    d,
                    n,
                    Hypotheses::PerPixel(&hyp),
                    &mut fd,
                    Some((kind, &mut fc)),
                )
                .unwrap();
                // Both paths are within a few ulp of f64; depths reach 2050 m (ulp 1.2e-4).
                assert_close(
                    &format!("fused depth d={d} n={n}"),
                    &fd,
                    &depth64,
                    1e-4,
                    2.5e-7,
                );
                assert_close(
                    &format!("fused {kind:?} d={d} n={n}"),
                    &fc,
                    &conf64,
                    1e-6,
                    0.0,
                );
            }
        }
    }
}

#[test]
fn errors_are_typed_and_leave_outputs() {
    let (d, n) = (3, 2);
    let x = [0.0f32; 6];
    let lm = |what, got, expected| {
        Error::Shape(ShapeError::LengthMismatch {
            what,
            got,
            expected,
        })
    };
    let mut p = [9.0f32; 6];
    let mut depth = [9.0f32; 2];
    let mut conf = [9.0f32; 2];
    let hyp = [1.0f32; 6];
    let shared = [1.0f32; 3];
    let zero = Error::Shape(ShapeError::ZeroDimension {
        what: "depth hypotheses D",
    });

    assert_eq!(softmax_depth(&x, 0, n, &mut p).unwrap_err(), zero);
    assert_eq!(
        softmax_depth(&x[..5], d, n, &mut p).unwrap_err(),
        lm("softmax logits", 5, 6)
    );
    assert_eq!(
        softmax_depth(&x, d, n, &mut p[..4]).unwrap_err(),
        lm("softmax prob", 4, 6)
    );
    assert_eq!(
        softmax_depth(&x, usize::MAX, n, &mut p).unwrap_err(),
        Error::Shape(ShapeError::Overflow)
    );
    let mut y = [0.0f32; 5];
    assert_eq!(
        softmax_depth_inplace(&mut y, d, n).unwrap_err(),
        lm("softmax volume", 5, 6)
    );

    let pp = Hypotheses::PerPixel(&hyp);
    assert_eq!(
        depth_regression(&x, 0, n, pp, &mut depth).unwrap_err(),
        zero
    );
    assert_eq!(
        depth_regression(&x[..1], d, n, pp, &mut depth).unwrap_err(),
        lm("regression prob", 1, 6)
    );
    assert_eq!(
        depth_regression(&x, d, n, pp, &mut depth[..1]).unwrap_err(),
        lm("regression depth", 1, 2)
    );
    assert_eq!(
        depth_regression(&x, d, n, Hypotheses::PerPixel(&hyp[..5]), &mut depth).unwrap_err(),
        lm("hypotheses (D x N)", 5, 6)
    );
    assert_eq!(
        depth_regression(&x, d, n, Hypotheses::Shared(&shared[..2]), &mut depth).unwrap_err(),
        lm("hypotheses (D)", 2, 3)
    );
    assert_eq!(
        depth_regression(
            &x,
            d,
            n,
            Hypotheses::Uniform {
                start: &[0.0],
                step: &[1.0, 1.0]
            },
            &mut depth
        )
        .unwrap_err(),
        lm("hypothesis start (N)", 1, 2)
    );
    assert_eq!(
        depth_regression(
            &x,
            d,
            n,
            Hypotheses::Uniform {
                start: &[0.0; 2],
                step: &[1.0; 3]
            },
            &mut depth
        )
        .unwrap_err(),
        lm("hypothesis step (N)", 3, 2)
    );

    assert_eq!(
        confidence(&x, 0, n, Confidence::MaxProb, &mut conf).unwrap_err(),
        zero
    );
    assert_eq!(
        confidence(&x[..2], d, n, Confidence::Sum4, &mut conf).unwrap_err(),
        lm("confidence prob", 2, 6)
    );
    assert_eq!(
        confidence(&x, d, n, Confidence::Sum4, &mut conf[..1]).unwrap_err(),
        lm("confidence out", 1, 2)
    );

    let sh = Hypotheses::Shared(&shared);
    assert_eq!(
        softmax_regression(&x, 0, n, sh, &mut depth, None).unwrap_err(),
        zero
    );
    assert_eq!(
        softmax_regression(&x[..3], d, n, sh, &mut depth, None).unwrap_err(),
        lm("softmax_regression logits", 3, 6)
    );
    assert_eq!(
        softmax_regression(&x, d, n, sh, &mut depth[..1], None).unwrap_err(),
        lm("softmax_regression depth", 1, 2)
    );
    assert_eq!(
        softmax_regression(
            &x,
            d,
            n,
            sh,
            &mut depth,
            Some((Confidence::MaxProb, &mut conf[..1]))
        )
        .unwrap_err(),
        lm("softmax_regression confidence", 1, 2)
    );
    assert_eq!(
        softmax_regression(
            &x,
            d,
            n,
            Hypotheses::Shared(&shared[..1]),
            &mut depth,
            Some((Confidence::MaxProb, &mut conf))
        )
        .unwrap_err(),
        lm("hypotheses (D)", 1, 3)
    );
    assert_eq!(p, [9.0; 6]);
    assert_eq!(depth, [9.0; 2]);
    assert_eq!(conf, [9.0; 2]);

    // n = 0 is an empty tile.
    softmax_depth(&[], d, 0, &mut []).unwrap();
    softmax_regression(&[], d, 0, Hypotheses::Shared(&shared), &mut [], None).unwrap();
}

#[test]
fn garbage_logits_and_sizes_never_panic() {
    let mut rng = Rng::new(36);
    let junk = garbage(&mut rng, 4096);
    let mut out = vec![0.0f32; 4096];
    let mut out2 = vec![0.0f32; 4096];
    let mut out3 = vec![0.0f32; 4096];
    for _ in 0..20_000 {
        let d = rng.below(50);
        let n = rng.below(50);
        let l1 = pick(&mut rng, d * n);
        let l2 = pick(&mut rng, d * n);
        let l3 = pick(&mut rng, n);
        let l4 = pick(&mut rng, n);
        let h_right = if rng.below(2) == 0 { d } else { d * n };
        let lh = pick(&mut rng, h_right);
        let h = match rng.below(3) {
            0 => Hypotheses::PerPixel(&junk[..lh]),
            1 => Hypotheses::Shared(&junk[..lh]),
            _ => Hypotheses::Uniform {
                start: &junk[..l3],
                step: &junk[..l4],
            },
        };
        let kind = if rng.below(2) == 0 {
            Confidence::MaxProb
        } else {
            Confidence::Sum4
        };
        let _ = softmax_depth(&junk[..l1], d, n, &mut out[..l2]);
        let _ = softmax_depth_inplace(&mut out[..l1], d, n);
        let _ = depth_regression(&junk[..l1], d, n, h, &mut out2[..l3]);
        let _ = confidence(&junk[..l1], d, n, kind, &mut out2[..l4]);
        let _ = softmax_regression(
            &junk[..l1],
            d,
            n,
            h,
            &mut out2[..l3],
            Some((kind, &mut out3[..l4])),
        );
    }
}

fn pick(rng: &mut Rng, right: usize) -> usize {
    if rng.below(2) == 0 {
        right
    } else {
        rng.below(2600)
    }
}

/// Bits equal, or both NaN.
fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()))
}

#[test]
fn fused_readout_gives_the_same_bits_on_every_variant() {
    // The variants take their exponentials eight at a time: depths that are not a multiple
    // of eight, a row of -inf, NaN and huge logits, both confidences, all hypothesis kinds.
    let mut rng = Rng::new(41);
    for &d in &DEPTHS {
        for &n in &PIXELS {
            let mut x = logits(&mut rng, d, n);
            if d > 2 {
                x[rng.below(d * n)] = f32::NEG_INFINITY;
                x[rng.below(d * n)] = -1e30;
            }
            if n > 1 {
                x[n - 1] = f32::NAN;
            }
            let per_pixel = rng.vec(d * n, 1.0, 90.0);
            let shared = rng.vec(d, 1.0, 90.0);
            let (start, step) = (rng.vec(n, 1.0, 9.0), rng.vec(n, 0.1, 2.0));
            let kinds = [
                Hypotheses::PerPixel(&per_pixel),
                Hypotheses::Shared(&shared),
                Hypotheses::Uniform {
                    start: &start,
                    step: &step,
                },
            ];
            for hyp in kinds {
                for conf in [Confidence::MaxProb, Confidence::Sum4] {
                    let run = |isa: Isa| {
                        let (mut depth, mut c) = (vec![0.0; n], vec![0.0; n]);
                        softmax_regression_with(
                            isa,
                            &x,
                            d,
                            n,
                            hyp,
                            &mut depth,
                            Some((conf, &mut c)),
                        )
                        .unwrap();
                        (depth, c)
                    };
                    let want = run(Isa::Scalar);
                    for isa in Isa::available() {
                        let got = run(isa);
                        assert!(
                            same_bits(&got.0, &want.0) && same_bits(&got.1, &want.1),
                            "{} D={d} n={n} {conf:?}: differs from the reference",
                            isa.name()
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn readout_in_pixel_blocks_gives_the_bits_of_one_pixel_at_a_time() {
    // The readout takes eight pixels at a time (one per lane) and the rest one at a time:
    // 27 pixels (three blocks and a tail of 3) against each pixel read out alone, with NaN,
    // -inf and huge logits inside the blocks, on every variant and hypothesis kind.
    let mut rng = Rng::new(43);
    let n = 27;
    for &d in &DEPTHS {
        let mut x = logits(&mut rng, d, n);
        x[rng.below(8)] = f32::NAN;
        x[rng.below(d * n)] = f32::NEG_INFINITY;
        x[rng.below(d * n)] = 1e30;
        x[rng.below(d * n)] = -1e30;
        let per_pixel = rng.vec(d * n, 1.0, 90.0);
        let shared = rng.vec(d, 1.0, 90.0);
        let (start, step) = (rng.vec(n, 1.0, 9.0), rng.vec(n, 0.1, 2.0));
        let column = |v: &[f32], j: usize| (0..d).map(|l| v[l * n + j]).collect::<Vec<_>>();
        for isa in Isa::available() {
            for kind in 0..3 {
                let hyp = |j: Option<usize>| -> (Vec<f32>, Vec<f32>) {
                    match (kind, j) {
                        (0, Some(j)) => (column(&per_pixel, j), vec![]),
                        (0, None) => (per_pixel.clone(), vec![]),
                        (1, _) => (shared.clone(), vec![]),
                        (_, Some(j)) => (vec![start[j]], vec![step[j]]),
                        (_, None) => (start.clone(), step.clone()),
                    }
                };
                let read = |x: &[f32], (a, b): &(Vec<f32>, Vec<f32>), n: usize| {
                    let h = match kind {
                        0 => Hypotheses::PerPixel(a),
                        1 => Hypotheses::Shared(a),
                        _ => Hypotheses::Uniform { start: a, step: b },
                    };
                    let (mut depth, mut c) = (vec![0.0; n], vec![0.0; n]);
                    softmax_regression_with(
                        isa,
                        x,
                        d,
                        n,
                        h,
                        &mut depth,
                        Some((Confidence::MaxProb, &mut c)),
                    )
                    .unwrap();
                    (depth, c)
                };
                let all = read(&x, &hyp(None), n);
                for j in 0..n {
                    let alone = read(&column(&x, j), &hyp(Some(j)), 1);
                    assert!(
                        same_bits(&all.0[j..=j], &alone.0) && same_bits(&all.1[j..=j], &alone.1),
                        "{} D={d} kind {kind} pixel {j}: {:?} {:?} alone, {} {} in the block",
                        isa.name(),
                        alone.0,
                        alone.1,
                        all.0[j],
                        all.1[j]
                    );
                }
            }
        }
    }
}
