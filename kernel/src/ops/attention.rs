//! The Discrepancy Perception Module's per-pixel `C x C` channel attention
//! (docs/architecture.md A1).
//!
//! Inputs are three channel-first `(C, N)` tensors `q`, `k`, `v` (`N` = pixels). For each pixel
//! `s`, with `q_s, k_s, v_s` its channel vectors:
//!
//! ```text
//! A_s[i, j]   = softmax_j( q_s[i] * k_s[j] / sqrt(C) )        (row-wise softmax, C x C)
//! shared_s[i] = sum_j A_s[i, j] * v_s[j]
//! f_dif_s[i]  = v_s[i] - shared_s[i]
//! ```
//!
//! Streaming: `A_s` is never stored. Row `i`'s logits are `a * k_s[j]` with `a = q_s[i] /
//! sqrt(C)`, so their maximum is `a * max(k_s)` for `a >= 0` and `a * min(k_s)` for `a < 0`
//! (rounding is monotone, so this is exactly the largest rounded logit). One pass over `j` then
//! accumulates `sum e_j` and `sum e_j v_j` with `e_j = exp(a k_j - max) <= 1`. The only scratch
//! is `k_s` and `v_s` gathered contiguously: [`attention_scratch_len`] `= 2 C` elements. The
//! scratch is written before it is read, so its previous contents never matter. Whole blocks
//! of eight pixels run side by side, one per vector lane, each lane doing the one-pixel
//! operations in their order (the same bits); only the pixels left over use the scratch.
//!
//! Non-finite inputs never panic; they make the affected pixel's outputs NaN or infinite as the
//! IEEE arithmetic of the formula dictates.

use super::check_len;
use crate::error::{Result, ShapeError};
use crate::math;
use crate::simd::{lanes8, run_task, Isa, VectorTask, Vectors};

/// Operator name for registries.
pub const NAME: &str = "channel_attention";

/// Scratch elements (f32) [`channel_attention`] needs for `c` channels: `2 c`
/// (saturating, so it never overflows; a saturated value can never be satisfied).
pub const fn attention_scratch_len(c: usize) -> usize {
    c.saturating_mul(2)
}

/// Per-pixel channel attention: writes `f_dif = v - A v` and, if given, `shared = A v`.
///
/// `q`, `k`, `v`, `f_dif` and `shared` are all `c x n`, channel-first. `k` and `v` may be the
/// same slice (the DPM uses K = V). `scratch` needs at least [`attention_scratch_len`]`(c)`
/// elements. `n = 0` is accepted and does nothing. Outputs are fully overwritten.
///
/// # Errors
/// `Shape(ZeroDimension)` if `c == 0`; `Shape(LengthMismatch)` if any tensor has the wrong
/// length; `Shape(ScratchTooSmall)` if `scratch` is short; `Shape(Overflow)` if `c * n`
/// overflows. On error no output is touched.
#[allow(clippy::too_many_arguments)]
pub fn channel_attention(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    c: usize,
    n: usize,
    f_dif: &mut [f32],
    shared: Option<&mut [f32]>,
    scratch: &mut [f32],
) -> Result<()> {
    channel_attention_with(Isa::best(), q, k, v, c, n, f_dif, shared, scratch)
}

/// [`channel_attention`] on a chosen instruction set: each row's exponentials are taken eight
/// at a time ([`crate::simd`]'s `exp8`, each lane `libm`'s bits) and summed in the same order,
/// so every variant gives the same bits.
///
/// # Errors
/// As [`channel_attention`]; `Unsupported` for an instruction set this CPU cannot run.
#[allow(clippy::too_many_arguments)]
pub fn channel_attention_with(
    isa: Isa,
    q: &[f32],
    k: &[f32],
    v: &[f32],
    c: usize,
    n: usize,
    f_dif: &mut [f32],
    shared: Option<&mut [f32]>,
    scratch: &mut [f32],
) -> Result<()> {
    if c == 0 {
        return Err(ShapeError::ZeroDimension {
            what: "channel_attention channels",
        }
        .into());
    }
    let total = c.checked_mul(n).ok_or(ShapeError::Overflow)?;
    check_len("channel_attention q", q.len(), total)?;
    check_len("channel_attention k", k.len(), total)?;
    check_len("channel_attention v", v.len(), total)?;
    check_len("channel_attention f_dif", f_dif.len(), total)?;
    if let Some(s) = shared.as_deref() {
        check_len("channel_attention shared", s.len(), total)?;
    }
    // q k^T and the attention times v: two C x C products per pixel.
    crate::profile::macs(&[2, c, c, n]);
    let need = attention_scratch_len(c);
    if scratch.len() < need {
        return Err(ShapeError::ScratchTooSmall {
            need,
            have: scratch.len(),
        }
        .into());
    }
    let (k_s, rest) = scratch.split_at_mut(c);
    let v_s = &mut rest[..c];
    let task = Attention {
        q,
        k,
        v,
        c,
        n,
        f_dif,
        shared,
        k_s,
        v_s,
    };
    run_task(isa, task)
}

/// [`channel_attention_with`]'s validated inputs and scratch, as a [`VectorTask`].
struct Attention<'a, 'o> {
    q: &'a [f32],
    k: &'a [f32],
    v: &'a [f32],
    c: usize,
    n: usize,
    f_dif: &'o mut [f32],
    shared: Option<&'o mut [f32]>,
    k_s: &'o mut [f32],
    v_s: &'o mut [f32],
}

/// Logits per `exp8` call.
const EXP_LANES: usize = 8;

impl VectorTask for Attention<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn run<V: Vectors>(self, vx: V) {
        let Attention {
            q,
            k,
            v,
            c,
            n,
            f_dif,
            mut shared,
            k_s,
            v_s,
        } = self;
        let scale = math::rsqrt(c as f32);
        let blocks = n / EXP_LANES;
        for b in 0..blocks {
            pixel_block(
                vx,
                (q, k, v),
                (c, n, scale),
                b * EXP_LANES,
                f_dif,
                shared.as_deref_mut(),
            );
        }
        // All indices below are `ch * n + s` with `ch < c`, `s < n`: in bounds of the
        // validated `c * n` slices.
        for s in blocks * EXP_LANES..n {
            let mut k_max = f32::NEG_INFINITY;
            let mut k_min = f32::INFINITY;
            for ch in 0..c {
                let kv = k[ch * n + s];
                k_s[ch] = kv;
                v_s[ch] = v[ch * n + s];
                // NaN in k makes every logit of the pixel NaN anyway, so skipping it here is
                // fine.
                k_max = if kv > k_max { kv } else { k_max };
                k_min = if kv < k_min { kv } else { k_min };
            }
            for i in 0..c {
                let a = q[i * n + s] * scale;
                let m = if a >= 0.0 { a * k_max } else { a * k_min };
                let mut sum = 0.0f32;
                let mut acc = 0.0f32;
                for (kc, vc) in k_s.chunks(EXP_LANES).zip(v_s.chunks(EXP_LANES)) {
                    let mut x = [0.0f32; EXP_LANES];
                    for (slot, &kj) in x.iter_mut().zip(kc) {
                        *slot = a * kj - m;
                    }
                    for (&e, &vj) in vx.exp8(x).iter().zip(vc) {
                        sum += e;
                        acc += e * vj;
                    }
                }
                // sum >= 1 (the maximal logit contributes exp(0) = 1) unless inputs are
                // non-finite.
                let sh = acc / sum;
                f_dif[i * n + s] = v_s[i] - sh;
                if let Some(out) = shared.as_deref_mut() {
                    out[i * n + s] = sh;
                }
            }
        }
    }
}

/// Eight pixels `s0..s0 + 8` at once, one pixel per lane: each lane does the per-pixel loop's
/// operations in its order (the extremes of `k`, then per row the logits, exponentials and
/// the two sums over `j` in order), so the bits are those of one pixel at a time, while the
/// sums are vector adds rather than a chain of scalar ones per row. The caller has checked
/// that `q`, `k`, `v` and the outputs hold `c n` values and that `s0 + 8 <= n`.
#[inline(always)]
fn pixel_block<V: Vectors>(
    vx: V,
    (q, k, v): (&[f32], &[f32], &[f32]),
    (c, n, scale): (usize, usize, f32),
    s0: usize,
    f_dif: &mut [f32],
    mut shared: Option<&mut [f32]>,
) {
    type Lanes = [f32; EXP_LANES];
    let lanes = |t: &[f32], ch: usize| -> Lanes {
        lanes8(t, ch * n + s0)
            .copied()
            .unwrap_or([f32::NAN; EXP_LANES])
    };
    let mut k_max = [f32::NEG_INFINITY; EXP_LANES];
    let mut k_min = [f32::INFINITY; EXP_LANES];
    for ch in 0..c {
        let kv = lanes(k, ch);
        for ((hi, lo), &x) in k_max.iter_mut().zip(&mut k_min).zip(&kv) {
            *hi = if x > *hi { x } else { *hi };
            *lo = if x < *lo { x } else { *lo };
        }
    }
    for i in 0..c {
        let qi = lanes(q, i);
        let mut a = [0.0f32; EXP_LANES];
        let mut m = [0.0f32; EXP_LANES];
        for l in 0..EXP_LANES {
            a[l] = qi[l] * scale;
            m[l] = if a[l] >= 0.0 {
                a[l] * k_max[l]
            } else {
                a[l] * k_min[l]
            };
        }
        let mut sum = [0.0f32; EXP_LANES];
        let mut acc = [0.0f32; EXP_LANES];
        for j in 0..c {
            let (kj, vj) = (lanes(k, j), lanes(v, j));
            let mut x = [0.0f32; EXP_LANES];
            for l in 0..EXP_LANES {
                x[l] = a[l] * kj[l] - m[l];
            }
            let e = vx.exp8(x);
            for l in 0..EXP_LANES {
                sum[l] += e[l];
                acc[l] += e[l] * vj[l];
            }
        }
        let vi = lanes(v, i);
        let at = i * n + s0;
        if let Some(dst) = f_dif.get_mut(at..at + EXP_LANES) {
            for (l, o) in dst.iter_mut().enumerate() {
                *o = vi[l] - acc[l] / sum[l];
            }
        }
        if let Some(dst) = shared
            .as_deref_mut()
            .and_then(|o| o.get_mut(at..at + EXP_LANES))
        {
            for (l, o) in dst.iter_mut().enumerate() {
                *o = acc[l] / sum[l];
            }
        }
    }
}
