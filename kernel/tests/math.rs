//! Accuracy of the kernel's elementary functions against f64, and of the candidates they were
//! chosen from (micromath, libm, a classic polynomial).
//!
//! `cargo test -p adr-mvs-kernel --test math -- --nocapture accuracy_table` prints the table
//! that `docs/numerics.md` quotes and asserts that every row stays under its bound in
//! [`TABLE_BOUNDS`] / [`REGRESSION_BOUNDS`] and that the kernel's choice is the most accurate
//! of its group. The other tests assert the chosen functions' bounds.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use adr_mvs_kernel::math;
use adr_mvs_kernel::ops::softmax::{self, Hypotheses};
use common::Rng;
use micromath::F32Ext;

/// Points per sweep range.
const SWEEP: usize = 1 << 20;

#[derive(Debug, Clone, Copy, Default)]
struct Stats {
    max_abs: f64,
    at_abs: f32,
    max_rel: f64,
    at_rel: f32,
    max_ulp: f64,
}

/// Spacing of f32 values at the magnitude of `w` (the ulp of `w` rounded to f32).
fn ulp_f32(w: f64) -> f64 {
    let a = (w.abs() as f32).abs();
    if a == 0.0 {
        return f64::from(f32::from_bits(1));
    }
    if !a.is_finite() {
        return f64::INFINITY;
    }
    f64::from(f32::from_bits(a.to_bits() + 1)) - f64::from(a)
}

/// Errors of `f` against the oracle `g` over the points `xs`. Relative error is taken only
/// where `|g| > 1e-30` (it is meaningless at exact zeros).
fn measure(xs: &[f32], f: impl Fn(f32) -> f32, g: impl Fn(f64) -> f64) -> Stats {
    let mut s = Stats::default();
    for &x in xs {
        let got = f64::from(f(x));
        let want = g(f64::from(x));
        let err = (got - want).abs();
        let err = if err.is_nan() { f64::INFINITY } else { err };
        if err > s.max_abs {
            s.max_abs = err;
            s.at_abs = x;
        }
        if want.abs() > 1e-30 {
            let rel = err / want.abs();
            if rel > s.max_rel {
                s.max_rel = rel;
                s.at_rel = x;
            }
        }
        s.max_ulp = s.max_ulp.max(err / ulp_f32(want));
    }
    s
}

/// `SWEEP` points uniformly spaced over `[lo, hi]`, endpoints included.
fn linear(lo: f64, hi: f64) -> Vec<f32> {
    (0..SWEEP)
        .map(|i| (lo + (hi - lo) * i as f64 / (SWEEP - 1) as f64) as f32)
        .collect()
}

/// `SWEEP` points log-uniformly spaced over `[lo, hi]` (both > 0).
fn logarithmic(lo: f64, hi: f64) -> Vec<f32> {
    let (a, b) = (lo.ln(), hi.ln());
    (0..SWEEP)
        .map(|i| (a + (b - a) * i as f64 / (SWEEP - 1) as f64).exp() as f32)
        .collect()
}

// ---- f64 oracles --------------------------------------------------------------------------

fn sigmoid64(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}
fn softplus64(x: f64) -> f64 {
    // Exact softplus (no threshold): the table then shows what PyTorch's threshold costs.
    if x > 0.0 {
        x + (-x).exp().ln_1p()
    } else {
        x.exp().ln_1p()
    }
}
fn gelu64(x: f64) -> f64 {
    // erfc form: no cancellation for negative x (libm's f64 erfc is accurate to ~1e-16).
    0.5 * x * libm::erfc(-x / std::f64::consts::SQRT_2)
}

// ---- candidates that are not the kernel's choice -------------------------------------------

fn mm_exp(x: f32) -> f32 {
    F32Ext::exp(x)
}
fn mm_ln(x: f32) -> f32 {
    F32Ext::ln(x)
}
fn mm_sqrt(x: f32) -> f32 {
    F32Ext::sqrt(x)
}
fn mm_rsqrt(x: f32) -> f32 {
    F32Ext::invsqrt(x)
}
fn mm_tanh(x: f32) -> f32 {
    1.0 - 2.0 / (mm_exp(2.0 * x) + 1.0)
}
fn mm_sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + mm_exp(-x))
}
fn mm_softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        mm_ln(1.0 + mm_exp(x))
    }
}
/// Abramowitz & Stegun 7.1.26 (|error| <= 1.5e-7 in exact arithmetic) with libm's exp.
fn as_erf(x: f32) -> f32 {
    let a = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let poly = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_8 + t * (-1.453_152 + t * 1.061_405_4))));
    let y = 1.0 - poly * math::exp(-a * a);
    y.copysign(x)
}
/// PyTorch's literal formula `0.5 x (1 + erf(x / sqrt 2))` in f32 with libm's erf.
fn gelu_erf_form(x: f32) -> f32 {
    0.5 * x * (1.0 + math::erf(x * std::f32::consts::FRAC_1_SQRT_2))
}
fn mm_gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + as_erf_mm(x * std::f32::consts::FRAC_1_SQRT_2))
}
fn as_erf_mm(x: f32) -> f32 {
    let a = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let poly = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_8 + t * (-1.453_152 + t * 1.061_405_4))));
    (1.0 - poly * mm_exp(-a * a)).copysign(x)
}

struct Row {
    function: &'static str,
    implementation: &'static str,
    range: &'static str,
    stats: Stats,
}

type F32Fn = fn(f32) -> f32;
type F64Fn = fn(f64) -> f64;
/// (function, range, sweep points, f64 oracle, candidates).
type Group<'a> = (
    &'static str,
    &'static str,
    &'a [f32],
    F64Fn,
    Vec<(&'static str, F32Fn)>,
);

/// Every (function, implementation, range) the table reports. The kernel's choice is the
/// `math::` one in each group.
fn table() -> Vec<Row> {
    let exp_softmax = linear(-87.0, 0.0);
    let exp_sig = linear(-20.0, 20.0);
    let ln_r = logarithmic(1e-6, 1e6);
    let sqrt_r = logarithmic(1e-8, 1e8);
    let tanh_r = linear(-10.0, 10.0);
    let erf_r = linear(-6.0, 6.0);
    let sig_r = linear(-30.0, 30.0);
    let gelu_r = linear(-10.0, 10.0);

    let groups: Vec<Group<'_>> = vec![
        (
            "exp",
            "[-87, 0]",
            &exp_softmax,
            f64::exp,
            vec![("micromath", mm_exp), ("libm expf (math::exp)", math::exp)],
        ),
        (
            "exp",
            "[-20, 20]",
            &exp_sig,
            f64::exp,
            vec![("micromath", mm_exp), ("libm expf (math::exp)", math::exp)],
        ),
        (
            "ln",
            "[1e-6, 1e6]",
            &ln_r,
            f64::ln,
            vec![("micromath", mm_ln), ("libm logf (math::ln)", math::ln)],
        ),
        (
            "sqrt",
            "[1e-8, 1e8]",
            &sqrt_r,
            f64::sqrt,
            vec![
                ("micromath", mm_sqrt),
                ("libm sqrtf (math::sqrt)", math::sqrt),
            ],
        ),
        (
            "rsqrt",
            "[1e-8, 1e8]",
            &sqrt_r,
            |x| 1.0 / x.sqrt(),
            vec![
                ("micromath invsqrt", mm_rsqrt),
                ("1 / libm sqrtf (math::rsqrt)", math::rsqrt),
            ],
        ),
        (
            "tanh",
            "[-10, 10]",
            &tanh_r,
            f64::tanh,
            vec![
                ("1 - 2/(micromath exp(2x) + 1)", mm_tanh),
                ("libm tanhf (math::tanh)", math::tanh),
            ],
        ),
        (
            "erf",
            "[-6, 6]",
            &erf_r,
            libm::erf,
            vec![
                ("A&S 7.1.26 + micromath exp", as_erf_mm),
                ("A&S 7.1.26 + libm exp", as_erf),
                ("libm erff (math::erf)", math::erf),
            ],
        ),
        (
            "sigmoid",
            "[-30, 30]",
            &sig_r,
            sigmoid64,
            vec![
                ("1/(1 + micromath exp(-x))", mm_sigmoid),
                ("two-sided, libm exp (math::sigmoid)", math::sigmoid),
            ],
        ),
        (
            "softplus",
            "[-30, 30]",
            &sig_r,
            softplus64,
            vec![
                ("micromath ln(1 + exp x), thr 20", mm_softplus),
                ("libm log1p(exp x), thr 20 (math::softplus)", math::softplus),
            ],
        ),
        (
            "gelu",
            "[-10, 10]",
            &gelu_r,
            gelu64,
            vec![
                ("0.5x(1+erf), A&S + micromath", mm_gelu),
                ("0.5x(1+erf), libm erff (PyTorch form)", gelu_erf_form),
                ("0.5x erfc(-x/sqrt2), libm (math::gelu)", math::gelu),
            ],
        ),
    ];

    let mut rows = Vec::new();
    for (function, range, xs, oracle, candidates) in groups {
        for (implementation, f) in candidates {
            rows.push(Row {
                function,
                implementation,
                range,
                stats: measure(xs, f, oracle),
            });
        }
    }
    rows
}

/// Upper bounds on every row of [`table`], in its order: (function, implementation, range,
/// max abs err, max rel err, max ulp). Each is the figure measured with
/// `cargo test -p adr-mvs-kernel --test math accuracy_table -- --nocapture` (x86-64, rustc
/// 1.95) times 1.25, rounded up to two digits, so a change in any implementation (kernel or
/// candidate) or in the sweep that makes a row worse fails here. The measured figures are the
/// printed table's (e.g. libm expf on [-87, 0]: 4.75e-8 abs, 7.42e-8 rel, 0.88 ulp).
#[rustfmt::skip]
const TABLE_BOUNDS: [(&str, &str, &str, f64, f64, f64); 22] = [
    ("exp", "micromath", "[-87, 0]", 1.5e-3, 3.0e-3, 2.6e4),
    ("exp", "libm expf (math::exp)", "[-87, 0]", 6.0e-8, 9.3e-8, 1.2e0),
    ("exp", "micromath", "[-20, 20]", 2.6e5, 3.0e-3, 2.6e4),
    ("exp", "libm expf (math::exp)", "[-20, 20]", 3.3e1, 9.5e-8, 1.2e0),
    ("ln", "micromath", "[1e-6, 1e6]", 1.5e-1, 7.0e0, 1.1e8),
    ("ln", "libm logf (math::ln)", "[1e-6, 1e6]", 6.3e-7, 1.0e-7, 1.1e0),
    ("sqrt", "micromath", "[1e-8, 1e8]", 4.4e2, 7.6e-2, 9.0e5),
    ("sqrt", "libm sqrtf (math::sqrt)", "[1e-8, 1e8]", 6.2e-4, 7.5e-8, 6.3e-1),
    ("rsqrt", "micromath invsqrt", "[1e-8, 1e8]", 4.2e2, 4.3e-2, 7.1e5),
    ("rsqrt", "1 / libm sqrtf (math::rsqrt)", "[1e-8, 1e8]", 1.1e-3, 1.2e-7, 1.9e0),
    ("tanh", "1 - 2/(micromath exp(2x) + 1)", "[-10, 10]", 1.4e-3, 4.0e-3, 4.5e4),
    ("tanh", "libm tanhf (math::tanh)", "[-10, 10]", 1.0e-7, 2.0e-7, 2.6e0),
    ("erf", "A&S 7.1.26 + micromath exp", "[-6, 6]", 7.2e-4, 1.6e-2, 1.7e5),
    ("erf", "A&S 7.1.26 + libm exp", "[-6, 6]", 6.8e-7, 1.6e-2, 1.7e5),
    ("erf", "libm erff (math::erf)", "[-6, 6]", 6.3e-8, 9.0e-8, 1.1e0),
    ("sigmoid", "1/(1 + micromath exp(-x))", "[-30, 30]", 6.7e-4, 1.0e-3, 1.6e4),
    ("sigmoid", "two-sided, libm exp (math::sigmoid)", "[-30, 30]", 1.2e-7, 2.2e-7, 2.9e0),
    ("softplus", "micromath ln(1 + exp x), thr 20", "[-30, 30]", 1.1e-3, 1.3e3, 1.1e10),
    ("softplus", "libm log1p(exp x), thr 20 (math::softplus)", "[-30, 30]", 6.9e-7, 1.5e-7, 2.0e0),
    ("gelu", "0.5x(1+erf), A&S + micromath", "[-10, 10]", 4.2e-4, 1.3e0, 2.1e7),
    ("gelu", "0.5x(1+erf), libm erff (PyTorch form)", "[-10, 10]", 5.6e-7, 1.3e0, 2.1e7),
    ("gelu", "0.5x erfc(-x/sqrt2), libm (math::gelu)", "[-10, 10]", 4.8e-7, 6.5e-6, 1.1e2),
];

/// Seeded pixels of the softmax + regression table.
const REGRESSION_PIXELS: usize = 30_000;

/// Upper bounds on every row of the softmax + regression table, in [`depth_errors`]'s order:
/// (path, max abs prob err or `None` where P is not stored, max abs depth err in metres).
/// Measured as [`TABLE_BOUNDS`] (30,000 pixels, seed 7), times 1.25 rounded up to two digits:
/// micromath naive 5.34e-4 / 3.39e-2 m, libm naive 2.10e-6 / 1.28e-3 m, kernel two-step
/// 8.62e-8 / 8.60e-5 m, kernel fused 8.28e-5 m.
const REGRESSION_BOUNDS: [(&str, Option<f64>, f64); 4] = [
    ("micromath exp, naive f32 sums", Some(6.7e-4), 4.3e-2),
    ("libm exp, naive f32 sums", Some(2.7e-6), 1.7e-3),
    (
        "kernel: softmax_depth + depth_regression",
        Some(1.1e-7),
        1.1e-4,
    ),
    ("kernel: softmax_regression (fused)", None, 1.1e-4),
];

/// Prints the accuracy table and the softmax + regression table, and asserts both: every row
/// under its bound in [`TABLE_BOUNDS`] / [`REGRESSION_BOUNDS`], the kernel's `math::` choice
/// the most accurate of its group on all three measures, and the kernel's depth paths at least
/// 10x more accurate than the naive f32 sums with the same libm exp (measured 15x).
#[test]
fn accuracy_table() {
    let rows = table();
    println!();
    println!(
        "| function | implementation | range | max abs err (at x) | max rel err (at x) | max ulp |"
    );
    println!("|---|---|---|---|---|---|");
    for r in &rows {
        let s = r.stats;
        println!(
            "| {} | {} | {} | {:.2e} ({}) | {:.2e} ({}) | {:.1} |",
            r.function,
            r.implementation,
            r.range,
            s.max_abs,
            s.at_abs,
            s.max_rel,
            s.at_rel,
            s.max_ulp
        );
    }
    println!();
    let depth = depth_errors(REGRESSION_PIXELS, 7);
    print_regression_table(REGRESSION_PIXELS, &depth);

    assert_eq!(rows.len(), TABLE_BOUNDS.len());
    for (r, &(function, implementation, range, abs, rel, ulp)) in rows.iter().zip(&TABLE_BOUNDS) {
        assert_eq!(
            (r.function, r.implementation, r.range),
            (function, implementation, range),
            "TABLE_BOUNDS is out of step with table()"
        );
        let name = format!("{function} {implementation} {range}");
        check(&name, r.stats, abs, rel);
        assert!(
            r.stats.max_ulp <= ulp,
            "{name}: max ulp {} exceeds {ulp}",
            r.stats.max_ulp
        );
    }
    let chosen: Vec<&Row> = rows
        .iter()
        .filter(|r| r.implementation.contains("(math::"))
        .collect();
    assert_eq!(chosen.len(), 10, "one kernel choice per (function, range)");
    for k in chosen {
        let others = rows.iter().filter(|o| {
            o.function == k.function && o.range == k.range && o.implementation != k.implementation
        });
        for o in others {
            let (a, b) = (k.stats, o.stats);
            assert!(
                a.max_abs <= b.max_abs && a.max_rel <= b.max_rel && a.max_ulp <= b.max_ulp,
                "{} {}: the kernel's {} is less accurate than {} ({a:?} vs {b:?})",
                k.function,
                k.range,
                k.implementation,
                o.implementation
            );
        }
    }

    assert_eq!(depth.len(), REGRESSION_BOUNDS.len());
    for ((name, s), &(want, prob, metres)) in depth.iter().zip(&REGRESSION_BOUNDS) {
        assert_eq!(
            *name, want,
            "REGRESSION_BOUNDS is out of step with depth_errors()"
        );
        match prob {
            Some(bound) => assert!(
                s.max_prob_err <= bound,
                "{name}: prob err {} exceeds {bound}",
                s.max_prob_err
            ),
            None => assert!(s.max_prob_err.is_nan(), "{name}: P is not stored"),
        }
        assert!(
            s.max_depth_err <= metres,
            "{name}: depth err {} m exceeds {metres} m",
            s.max_depth_err
        );
    }
    let naive_libm = depth[1].1.max_depth_err;
    for (name, s) in &depth[2..] {
        assert!(
            s.max_depth_err * 10.0 <= naive_libm,
            "{name}: depth err {} m is not 10x below the naive f32 sums' {naive_libm} m",
            s.max_depth_err
        );
    }
}

// ---- softmax + regression in depth terms ---------------------------------------------------

const D: usize = 48;
const D_MIN: f64 = 450.0;
const SPAN: f64 = 100.0;

/// Seeded logit volumes (D x n) of three kinds: peaked (a Gaussian bump of random width
/// and centre plus noise, like a trained cost volume), flat random in [-10, 10], and
/// bimodal.
fn logit_volume(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = Rng::new(seed);
    let mut x = vec![0.0f32; D * n];
    for j in 0..n {
        let kind = j % 3;
        let c1 = rng.range(0.0, (D - 1) as f32);
        let c2 = rng.range(0.0, (D - 1) as f32);
        let w = rng.range(0.5, 6.0);
        let amp = rng.range(2.0, 40.0);
        for l in 0..D {
            let t = l as f32;
            let noise = rng.range(-1.0, 1.0);
            x[l * n + j] = match kind {
                0 => amp * (-((t - c1) / w).powi(2) * 0.5).exp() + noise,
                1 => rng.range(-10.0, 10.0),
                _ => {
                    amp * (-((t - c1) / w).powi(2)).exp()
                        + 0.8 * amp * (-((t - c2) / w).powi(2)).exp()
                }
            };
        }
    }
    x
}

fn hypotheses() -> Vec<f32> {
    (0..D)
        .map(|l| (D_MIN + SPAN * l as f64 / (D - 1) as f64) as f32)
        .collect()
}

/// f64 softmax + regression of pixel `j`, from the f32 logits and f32 hypotheses.
fn oracle_depth(x: &[f32], hyp: &[f32], n: usize, j: usize) -> (Vec<f64>, f64) {
    let m = (0..D)
        .map(|l| f64::from(x[l * n + j]))
        .fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = (0..D)
        .map(|l| (f64::from(x[l * n + j]) - m).exp())
        .collect();
    let s: f64 = e.iter().sum();
    let p: Vec<f64> = e.iter().map(|v| v / s).collect();
    let depth = p.iter().zip(hyp).map(|(p, &h)| p * f64::from(h)).sum();
    (p, depth)
}

/// A naive f32 softmax + plain-sum regression with a given exp (to show what exp's error
/// costs in metres).
fn naive_f32_depth(x: &[f32], hyp: &[f32], n: usize, j: usize, exp: F32Fn) -> (Vec<f32>, f32) {
    let m = (0..D)
        .map(|l| x[l * n + j])
        .fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f32> = (0..D).map(|l| exp(x[l * n + j] - m)).collect();
    let s: f32 = e.iter().sum();
    let p: Vec<f32> = e.iter().map(|v| v / s).collect();
    let depth = p.iter().zip(hyp).map(|(p, h)| p * h).sum();
    (p, depth)
}

struct DepthStats {
    max_prob_err: f64,
    max_depth_err: f64,
}

fn depth_errors(n: usize, seed: u64) -> Vec<(&'static str, DepthStats)> {
    let x = logit_volume(n, seed);
    let hyp = hypotheses();
    let mut prob = vec![0.0f32; D * n];
    softmax::softmax_depth(&x, D, n, &mut prob).unwrap();
    let mut two_step = vec![0.0f32; n];
    softmax::depth_regression(&prob, D, n, Hypotheses::Shared(&hyp), &mut two_step).unwrap();
    let mut fused = vec![0.0f32; n];
    softmax::softmax_regression(&x, D, n, Hypotheses::Shared(&hyp), &mut fused, None).unwrap();

    let mut rows = vec![
        (
            "micromath exp, naive f32 sums",
            DepthStats {
                max_prob_err: 0.0,
                max_depth_err: 0.0,
            },
        ),
        (
            "libm exp, naive f32 sums",
            DepthStats {
                max_prob_err: 0.0,
                max_depth_err: 0.0,
            },
        ),
        (
            "kernel: softmax_depth + depth_regression",
            DepthStats {
                max_prob_err: 0.0,
                max_depth_err: 0.0,
            },
        ),
        (
            "kernel: softmax_regression (fused)",
            DepthStats {
                max_prob_err: 0.0,
                max_depth_err: 0.0,
            },
        ),
    ];
    for j in 0..n {
        let (p64, d64) = oracle_depth(&x, &hyp, n, j);
        for (k, exp) in [(0usize, mm_exp as F32Fn), (1, math::exp as F32Fn)] {
            let (p, dd) = naive_f32_depth(&x, &hyp, n, j, exp);
            let pe = p
                .iter()
                .zip(&p64)
                .map(|(&a, b)| (f64::from(a) - b).abs())
                .fold(0.0, f64::max);
            rows[k].1.max_prob_err = rows[k].1.max_prob_err.max(pe);
            rows[k].1.max_depth_err = rows[k].1.max_depth_err.max((f64::from(dd) - d64).abs());
        }
        let pe = (0..D)
            .map(|l| (f64::from(prob[l * n + j]) - p64[l]).abs())
            .fold(0.0, f64::max);
        rows[2].1.max_prob_err = rows[2].1.max_prob_err.max(pe);
        rows[2].1.max_depth_err = rows[2]
            .1
            .max_depth_err
            .max((f64::from(two_step[j]) - d64).abs());
        rows[3].1.max_prob_err = f64::NAN;
        rows[3].1.max_depth_err = rows[3]
            .1
            .max_depth_err
            .max((f64::from(fused[j]) - d64).abs());
    }
    rows
}

fn print_regression_table(n: usize, rows: &[(&'static str, DepthStats)]) {
    println!(
        "Softmax + regression, D = {D} hypotheses uniform over [{D_MIN}, {}] m, {n} seeded pixels \
         (peaked, flat, bimodal logits):",
        D_MIN + SPAN
    );
    println!();
    println!("| path | max abs prob err | max abs depth err (m) |");
    println!("|---|---|---|");
    for (name, s) in rows {
        let pe = if s.max_prob_err.is_nan() {
            "(P not stored)".to_string()
        } else {
            format!("{:.2e}", s.max_prob_err)
        };
        println!("| {name} | {pe} | {:.2e} |", s.max_depth_err);
    }
}

// ---- bounds the chosen functions must meet -----------------------------------------------

fn check(name: &str, s: Stats, max_abs: f64, max_rel: f64) {
    assert!(
        s.max_abs <= max_abs,
        "{name}: max abs err {:e} at {} exceeds {max_abs:e}",
        s.max_abs,
        s.at_abs
    );
    assert!(
        s.max_rel <= max_rel,
        "{name}: max rel err {:e} at {} exceeds {max_rel:e}",
        s.max_rel,
        s.at_rel
    );
}

#[test]
fn exp_bounds() {
    check(
        "exp softmax range",
        measure(&linear(-87.0, 0.0), math::exp, f64::exp),
        1.2e-7,
        1.2e-7,
    );
    check(
        "exp [-20, 20]",
        measure(&linear(-20.0, 20.0), math::exp, f64::exp),
        1e-7 * 4.9e8,
        1.2e-7,
    );
}

#[test]
fn ln_sqrt_rsqrt_bounds() {
    let xs = logarithmic(1e-6, 1e6);
    check("ln", measure(&xs, math::ln, f64::ln), 1e-6, 1.2e-7);
    let xs = logarithmic(1e-8, 1e8);
    check(
        "sqrt",
        measure(&xs, math::sqrt, f64::sqrt),
        1e4 * 6.0e-8,
        6.0e-8,
    );
    check(
        "rsqrt",
        measure(&xs, math::rsqrt, |x| 1.0 / x.sqrt()),
        1e4 * 1.2e-7,
        1.2e-7,
    );
}

#[test]
fn tanh_erf_bounds() {
    check(
        "tanh",
        measure(&linear(-10.0, 10.0), math::tanh, f64::tanh),
        1.2e-7,
        1.8e-7,
    );
    check(
        "erf",
        measure(&linear(-6.0, 6.0), math::erf, libm::erf),
        1.2e-7,
        1.8e-7,
    );
}

#[test]
fn sigmoid_softplus_gelu_bounds() {
    let xs = linear(-30.0, 30.0);
    check(
        "sigmoid",
        measure(&xs, math::sigmoid, sigmoid64),
        1.2e-7,
        3.0e-7,
    );
    check(
        "softplus",
        measure(&xs, math::softplus, softplus64),
        3.0e-6,
        3.0e-7,
    );
    check(
        "gelu",
        measure(&linear(-10.0, 10.0), math::gelu, gelu64),
        1e-6,
        1e-5,
    );
}

#[test]
fn regression_depth_within_a_millimetre() {
    for (name, s) in depth_errors(6_000, 11).into_iter().skip(2) {
        // The brief's target is 1e-3 m; the kernel measures ~9e-5 m, so hold it to 2.5e-4 m.
        assert!(
            s.max_depth_err <= 2.5e-4,
            "{name}: depth err {} m > 2.5e-4 m",
            s.max_depth_err
        );
        if !s.max_prob_err.is_nan() {
            assert!(
                s.max_prob_err <= 3e-7,
                "{name}: prob err {}",
                s.max_prob_err
            );
        }
    }
}
