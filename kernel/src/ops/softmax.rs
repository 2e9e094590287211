//! Softmax over depth, depth regression and confidence for a `(D, N)` volume (`N` = pixels,
//! depth-major: hypothesis `l` of pixel `j` is element `l * N + j`).
//!
//! - [`softmax_depth`]: `P(l) = exp(x_l - m) / sum_l' exp(x_l' - m)` per pixel with
//!   `m = max_l x_l`, so every exponent is `<= 0` and nothing overflows for any finite logits
//!   (1e4 apart, or all equal, are fine).
//! - [`depth_regression`]: `D_pred = sum_l d_l P(l)` (ADR-MVS's read-out,
//!   docs/architecture.md A13), with hypotheses given per pixel, shared, or uniform per pixel
//!   ([`Hypotheses`]).
//! - [`confidence`]: the maximum probability (GoMVS) or CasMVSNet's 4-neighbour sum
//!   ([`Confidence::Sum4`], exact indices documented there).
//! - [`softmax_regression`]: softmax + regression (+ confidence) fused, without storing `P`.
//!
//! Non-finite logits (behaviour identical to PyTorch's `softmax` for the same input, and it
//! never panics): a `-inf` logit gets probability exactly 0 when the pixel has at least one
//! finite logit; a pixel with any NaN or `+inf` logit, or with all logits `-inf`, gets NaN
//! probabilities (and so NaN depth and confidence). Other pixels are not affected.
//!
//! Accuracy: `exp` is libm's (about 1 ulp); each probability is within a few ulp relative of
//! the exact softmax of the f32 logits. Regression sums use compensated (Neumaier) f32
//! summation, so the regressed depth's rounding is about one ulp of the depth instead of
//! growing with `D` and with the depth's magnitude; see `docs/numerics.md` for measured
//! depth errors (48 hypotheses over 100 m: well below 1e-3 m).

use super::check_len;
use crate::error::{Result, ShapeError};
use crate::math;
use crate::simd::{lanes8, run_task, Isa, VectorTask, Vectors};

/// Operator name of [`softmax_depth`] for registries.
pub const SOFTMAX_NAME: &str = "softmax_depth";
/// Operator name of [`depth_regression`] for registries.
pub const REGRESSION_NAME: &str = "depth_regression";
/// Operator name of [`confidence`] for registries.
pub const CONFIDENCE_NAME: &str = "confidence";
/// Operator name of [`softmax_regression`] for registries.
pub const FUSED_NAME: &str = "softmax_regression";

/// The depth hypotheses `d_l` of a `(D, N)` volume.
#[derive(Debug, Clone, Copy)]
pub enum Hypotheses<'a> {
    /// Per-pixel hypotheses, `D x N` depth-major (`d_l` of pixel `j` at `l * N + j`).
    PerPixel(&'a [f32]),
    /// One list of `D` hypotheses shared by every pixel.
    Shared(&'a [f32]),
    /// Per-pixel uniform hypotheses `d_l = start[j] + l * step[j]`, both of length `N`
    /// (ADR-MVS's `[D_cur - R, D_cur + R]` sampling without materialising it).
    Uniform {
        /// First hypothesis of each pixel.
        start: &'a [f32],
        /// Spacing of each pixel's hypotheses.
        step: &'a [f32],
    },
}

impl Hypotheses<'_> {
    fn check(&self, d: usize, n: usize, total: usize) -> Result<(), ShapeError> {
        match self {
            Hypotheses::PerPixel(h) => check_len("hypotheses (D x N)", h.len(), total),
            Hypotheses::Shared(h) => check_len("hypotheses (D)", h.len(), d),
            Hypotheses::Uniform { start, step } => {
                check_len("hypothesis start (N)", start.len(), n)?;
                check_len("hypothesis step (N)", step.len(), n)
            }
        }
    }

    /// `d_l` of pixel `j`; callers have run `check`, and pass `l < d`, `j < n`.
    #[inline(always)]
    fn at(&self, l: usize, j: usize, n: usize) -> f32 {
        match self {
            Hypotheses::PerPixel(h) => h[l * n + j],
            Hypotheses::Shared(h) => h[l],
            Hypotheses::Uniform { start, step } => start[j] + l as f32 * step[j],
        }
    }
}

/// Which per-pixel confidence to compute from the probability volume.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Confidence {
    /// `max_l P(l)` (GoMVS's `photometric_confidence`).
    MaxProb,
    /// CasMVSNet's confidence: with the regressed fractional index `t = sum_l l P(l)` and
    /// `idx = floor(t)` clamped to `[0, D-1]`, the sum of `P(l)` over
    /// `l in [idx - 1, idx + 2]` intersected with `[0, D - 1]`. This is exactly
    /// `4 * avg_pool3d(pad(P, (1, 2) in D), (4, 1, 1))` gathered at `idx` (the padding is
    /// zeros, so out-of-volume indices contribute nothing).
    Sum4,
}

/// Softmax over depth of `logits` (`d x n`) into `prob` (same shape). `n = 0` does nothing.
///
/// # Errors
/// `Shape(ZeroDimension)` if `d == 0`; `Shape(LengthMismatch)` if a slice has the wrong
/// length; `Shape(Overflow)` if `d * n` overflows. On error `prob` is untouched.
pub fn softmax_depth(logits: &[f32], d: usize, n: usize, prob: &mut [f32]) -> Result<()> {
    let total = volume_len(d, n)?;
    check_len("softmax logits", logits.len(), total)?;
    check_len("softmax prob", prob.len(), total)?;
    for j in 0..n {
        let m = pixel_max(logits, d, n, j);
        // Compensated: a plain f32 sum of 48 terms is off by up to ~3e-6 relative, which
        // scales every probability and so the regressed depth (1.5 mm at 500 m).
        let mut sum = Neumaier::default();
        for l in 0..d {
            let e = math::exp(logits[l * n + j] - m);
            prob[l * n + j] = e;
            sum.add(e);
        }
        // sum >= 1 for finite logits (the maximum contributes exp(0) = 1).
        let inv = 1.0 / sum.value();
        for l in 0..d {
            prob[l * n + j] *= inv;
        }
    }
    Ok(())
}

/// Softmax over depth of `x` (`d x n`) in place. Same maths and errors as [`softmax_depth`].
///
/// # Errors
/// As [`softmax_depth`]; on error `x` is untouched.
pub fn softmax_depth_inplace(x: &mut [f32], d: usize, n: usize) -> Result<()> {
    let total = volume_len(d, n)?;
    check_len("softmax volume", x.len(), total)?;
    for j in 0..n {
        let m = pixel_max(x, d, n, j);
        let mut sum = Neumaier::default();
        for l in 0..d {
            let e = math::exp(x[l * n + j] - m);
            x[l * n + j] = e;
            sum.add(e);
        }
        let inv = 1.0 / sum.value();
        for l in 0..d {
            x[l * n + j] *= inv;
        }
    }
    Ok(())
}

/// Depth regression `depth[j] = sum_l d_l(j) * prob[l * n + j]` for a probability volume
/// `prob` (`d x n`). `prob` is used as given (it is not renormalised).
///
/// # Errors
/// `Shape(ZeroDimension)` if `d == 0`; `Shape(LengthMismatch)` if `prob`, `depth` (length
/// `n`) or the hypotheses have the wrong length; `Shape(Overflow)` if `d * n` overflows. On
/// error `depth` is untouched.
pub fn depth_regression(
    prob: &[f32],
    d: usize,
    n: usize,
    hypotheses: Hypotheses<'_>,
    depth: &mut [f32],
) -> Result<()> {
    let total = volume_len(d, n)?;
    check_len("regression prob", prob.len(), total)?;
    check_len("regression depth", depth.len(), n)?;
    hypotheses.check(d, n, total)?;
    for (j, out) in depth.iter_mut().enumerate() {
        let mut acc = Neumaier::default();
        for l in 0..d {
            acc.add(prob[l * n + j] * hypotheses.at(l, j, n));
        }
        *out = acc.value();
    }
    Ok(())
}

/// Per-pixel confidence of a probability volume `prob` (`d x n`) into `out` (length `n`).
///
/// # Errors
/// `Shape(ZeroDimension)` if `d == 0`; `Shape(LengthMismatch)` if `prob` or `out` has the
/// wrong length; `Shape(Overflow)` if `d * n` overflows. On error `out` is untouched.
pub fn confidence(
    prob: &[f32],
    d: usize,
    n: usize,
    kind: Confidence,
    out: &mut [f32],
) -> Result<()> {
    let total = volume_len(d, n)?;
    check_len("confidence prob", prob.len(), total)?;
    check_len("confidence out", out.len(), n)?;
    for (j, o) in out.iter_mut().enumerate() {
        *o = match kind {
            Confidence::MaxProb => {
                let mut m = f32::NEG_INFINITY;
                for l in 0..d {
                    m = nan_max(m, prob[l * n + j]);
                }
                m
            }
            Confidence::Sum4 => {
                let mut t = Neumaier::default();
                for l in 0..d {
                    t.add(l as f32 * prob[l * n + j]);
                }
                let (lo, hi) = sum4_window(t.value(), d);
                let mut s = 0.0f32;
                for l in lo..=hi {
                    s += prob[l * n + j];
                }
                s
            }
        };
    }
    Ok(())
}

/// Fused softmax over depth and depth regression (and optionally confidence) from `logits`
/// (`d x n`), without storing the probability volume.
///
/// Per pixel, with `e_l = exp(x_l - max)`: `depth = sum_l e_l d_l / sum_l e_l`, `MaxProb =
/// 1 / sum_l e_l` (the maximum has `e = 1` exactly), `Sum4` as in [`Confidence::Sum4`] with
/// `P(l) = e_l / sum e`. Equal to [`softmax_depth`] then [`depth_regression`] /
/// [`confidence`] up to rounding (a few ulp; tested).
///
/// # Errors
/// `Shape(ZeroDimension)` if `d == 0`; `Shape(LengthMismatch)` if `logits`, `depth`, the
/// confidence output (length `n`) or the hypotheses have the wrong length;
/// `Shape(Overflow)` if `d * n` overflows. On error no output is touched.
pub fn softmax_regression(
    logits: &[f32],
    d: usize,
    n: usize,
    hypotheses: Hypotheses<'_>,
    depth: &mut [f32],
    confidence: Option<(Confidence, &mut [f32])>,
) -> Result<()> {
    softmax_regression_with(Isa::best(), logits, d, n, hypotheses, depth, confidence)
}

/// [`softmax_regression`] on a chosen instruction set: the exponentials are taken eight
/// candidates at a time ([`crate::simd`]'s `exp8`, each lane `libm`'s bits) and everything
/// else is the same scalar code, so every variant gives the same bits.
///
/// # Errors
/// As [`softmax_regression`]; `Unsupported` for an instruction set this CPU cannot run.
pub fn softmax_regression_with(
    isa: Isa,
    logits: &[f32],
    d: usize,
    n: usize,
    hypotheses: Hypotheses<'_>,
    depth: &mut [f32],
    confidence: Option<(Confidence, &mut [f32])>,
) -> Result<()> {
    let total = volume_len(d, n)?;
    check_len("softmax_regression logits", logits.len(), total)?;
    check_len("softmax_regression depth", depth.len(), n)?;
    if let Some((_, c)) = confidence.as_ref() {
        check_len("softmax_regression confidence", c.len(), n)?;
    }
    hypotheses.check(d, n, total)?;
    let task = Readout {
        logits,
        d,
        n,
        hypotheses,
        depth,
        confidence,
    };
    run_task(isa, task)
}

/// [`softmax_regression_with`]'s validated inputs, as a [`VectorTask`].
struct Readout<'a, 'o> {
    logits: &'a [f32],
    d: usize,
    n: usize,
    hypotheses: Hypotheses<'a>,
    depth: &'o mut [f32],
    confidence: Option<(Confidence, &'o mut [f32])>,
}

/// Candidates per `exp8` call.
const EXP_LANES: usize = 8;

impl VectorTask for Readout<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn run<V: Vectors>(self, v: V) {
        let Readout {
            logits,
            d,
            n,
            hypotheses,
            depth,
            mut confidence,
        } = self;
        // Eight pixels at a time, one per lane, then the pixels left one at a time. `Sum4`
        // needs each pixel's index sum and a second pass: it is read out one pixel at a time.
        let kind = confidence.as_ref().map_or(Confidence::MaxProb, |(k, _)| *k);
        let blocks = match kind {
            Confidence::MaxProb => n / PIXEL_LANES,
            Confidence::Sum4 => 0,
        };
        for b in 0..blocks {
            let j0 = b * PIXEL_LANES;
            let (depths, probs) = readout_block(v, logits, d, n, &hypotheses, j0);
            for (q, (&depth_q, &inv)) in depths.iter().zip(&probs).enumerate() {
                depth[j0 + q] = depth_q;
                if let Some((_, conf)) = confidence.as_mut() {
                    conf[j0 + q] = inv;
                }
            }
        }
        for j in blocks * PIXEL_LANES..n {
            let (depth_j, conf_j) = readout_pixel(v, logits, d, n, &hypotheses, j, kind);
            depth[j] = depth_j;
            if let Some((_, conf)) = confidence.as_mut() {
                conf[j] = conf_j;
            }
        }
    }
}

/// Pixels per [`readout_block`].
const PIXEL_LANES: usize = 8;

/// Depth and `MaxProb` confidence of pixel `j`, or its `Sum4` confidence for `kind` Sum4.
/// Every index is `l * n + j` with `l < d`, `j < n`: inside the validated volume.
#[inline(always)]
fn readout_pixel<V: Vectors>(
    v: V,
    logits: &[f32],
    d: usize,
    n: usize,
    hypotheses: &Hypotheses<'_>,
    j: usize,
    kind: Confidence,
) -> (f32, f32) {
    let m = pixel_max(logits, d, n, j);
    let mut sum = Neumaier::default();
    let mut num = Neumaier::default();
    let mut idx = Neumaier::default();
    for l0 in (0..d).step_by(EXP_LANES) {
        let lanes = EXP_LANES.min(d - l0);
        let mut x = [0.0f32; EXP_LANES];
        for (i, slot) in x.iter_mut().enumerate().take(lanes) {
            *slot = logits[(l0 + i) * n + j] - m;
        }
        let e8 = v.exp8(x);
        for (i, &e) in e8.iter().enumerate().take(lanes) {
            let l = l0 + i;
            sum.add(e);
            num.add(e * hypotheses.at(l, j, n));
            idx.add(l as f32 * e);
        }
    }
    let sum = sum.value();
    let inv = 1.0 / sum;
    let conf = match kind {
        Confidence::MaxProb => inv,
        Confidence::Sum4 => {
            let (lo, hi) = sum4_window(idx.value() / sum, d);
            let mut s = 0.0f32;
            for l in lo..=hi {
                s += math::exp(logits[l * n + j] - m) * inv;
            }
            s
        }
    };
    (num.value() / sum, conf)
}

/// [`readout_pixel`]'s depth and `MaxProb` confidence of pixels `j0..j0 + 8`, one per lane:
/// each lane does that pixel's operations in its order (the maximum, then per candidate the
/// exponential and the compensated sums), so the bits are those of one pixel at a time, but
/// each candidate is one contiguous run of the `D x N` volume and the sums are vector
/// operations. Needs `j0 + 8 <= n`.
#[inline(always)]
fn readout_block<V: Vectors>(
    v: V,
    logits: &[f32],
    d: usize,
    n: usize,
    hypotheses: &Hypotheses<'_>,
    j0: usize,
) -> ([f32; PIXEL_LANES], [f32; PIXEL_LANES]) {
    // Runs inside the validated `d n` volume; a miss (which cannot happen) reads NaN.
    let lanes = |v: &[f32], l: usize| lanes8(v, l * n + j0).copied().unwrap_or([f32::NAN; 8]);
    let run = |l: usize| lanes(logits, l);
    let mut m = [f32::NEG_INFINITY; PIXEL_LANES];
    for l in 0..d {
        let x = run(l);
        for (a, &b) in m.iter_mut().zip(&x) {
            *a = nan_max(*a, b);
        }
    }
    let mut sum = Neumaier8::default();
    let mut num = Neumaier8::default();
    for l in 0..d {
        let x = run(l);
        let e = v.exp8(core::array::from_fn(|q| x[q] - m[q]));
        let hyp: [f32; PIXEL_LANES] = match hypotheses {
            Hypotheses::PerPixel(h) => lanes(h, l),
            _ => core::array::from_fn(|q| hypotheses.at(l, j0 + q, n)),
        };
        sum.add(&e);
        num.add(&core::array::from_fn(|q| e[q] * hyp[q]));
    }
    let (sum, num) = (sum.value(), num.value());
    (
        core::array::from_fn(|q| num[q] / sum[q]),
        core::array::from_fn(|q| 1.0 / sum[q]),
    )
}

/// The inclusive index window `[idx - 1, idx + 2] ∩ [0, d - 1]` of [`Confidence::Sum4`] for
/// the fractional index `t`. NaN or negative `t` gives `idx = 0` (the float-to-int cast
/// saturates), so the window is always inside the volume.
#[inline]
fn sum4_window(t: f32, d: usize) -> (usize, usize) {
    // `as usize` truncates toward zero (= floor for t >= 0), saturates, and maps NaN to 0,
    // matching PyTorch's `.long()` followed by `clamp(0, D - 1)`.
    let idx = (t as usize).min(d - 1);
    (idx.saturating_sub(1), (idx + 2).min(d - 1))
}

/// Maximum of pixel `j`'s logits, propagating NaN (so a NaN pixel stays NaN).
#[inline]
fn pixel_max(x: &[f32], d: usize, n: usize, j: usize) -> f32 {
    let mut m = f32::NEG_INFINITY;
    for l in 0..d {
        m = nan_max(m, x[l * n + j]);
    }
    m
}

/// `max(a, b)` that returns NaN if either is NaN (f32::max ignores NaN).
#[inline(always)]
fn nan_max(a: f32, b: f32) -> f32 {
    // Once `a` is NaN both tests are false and NaN sticks.
    if b > a || b.is_nan() {
        b
    } else {
        a
    }
}

/// Compensated (Neumaier / improved Kahan) f32 summation: the running error of each addition
/// is recovered exactly and added back at the end.
#[derive(Default, Clone, Copy)]
struct Neumaier {
    sum: f32,
    comp: f32,
}

impl Neumaier {
    #[inline(always)]
    fn add(&mut self, x: f32) {
        let t = self.sum + x;
        if self.sum.abs() >= x.abs() {
            self.comp += (self.sum - t) + x;
        } else {
            self.comp += (x - t) + self.sum;
        }
        self.sum = t;
    }

    #[inline(always)]
    fn value(&self) -> f32 {
        self.sum + self.comp
    }
}

/// Eight [`Neumaier`] sums side by side, lane by lane the same operations (the branch as a
/// select: both sides are computed, which has no effect on the bits).
#[derive(Default, Clone, Copy)]
struct Neumaier8 {
    sum: [f32; PIXEL_LANES],
    comp: [f32; PIXEL_LANES],
}

impl Neumaier8 {
    #[inline(always)]
    fn add(&mut self, x: &[f32; PIXEL_LANES]) {
        for ((s, c), &x) in self.sum.iter_mut().zip(&mut self.comp).zip(x) {
            let t = *s + x;
            let big = (*s - t) + x;
            let small = (x - t) + *s;
            *c += if s.abs() >= x.abs() { big } else { small };
            *s = t;
        }
    }

    #[inline(always)]
    fn value(&self) -> [f32; PIXEL_LANES] {
        core::array::from_fn(|q| self.sum[q] + self.comp[q])
    }
}

fn volume_len(d: usize, n: usize) -> Result<usize, ShapeError> {
    if d == 0 {
        return Err(ShapeError::ZeroDimension {
            what: "depth hypotheses D",
        });
    }
    d.checked_mul(n).ok_or(ShapeError::Overflow)
}
