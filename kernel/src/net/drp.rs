//! The depth range predictor of one stage (`train/adrmvs/drp.py`, docs/architecture.md sec. 4
//! "DRP", docs/architecture.md A1-A4, A12, A15).
//!
//! ```text
//! N_d   = depth_to_normal(D_cur, K_half), camera-facing
//! F_d   = MFE(N_d), F_m = MFE(N_m)         MFE: relu(conv3x3 3->C), dw3x3, relu(1x1), conv3x3
//! r_1   = DPM_1(Q = F_m, K = V = F_d), r_2 = DPM_2(Q = F_d, K = V = F_m)
//! DPM   : q, k, v = linear; f_dif = v - softmax_row(q k^T / sqrt C) v;
//!         y = f_dif + fc2(gelu(fc1(LN(f_dif)))); r = head(y)
//! R     = (softplus(r_1) + softplus(r_2)) (d_max - d_min) + 1e-3 interval
//! ```
//! Every function takes `(C, h, w)` slices, the map size and the caller's arena, so a tile is
//! just a smaller map with its K shifted.

use super::weights::{DpmWeights, DrpWeights, Layer, MfeWeights, DPM_MLP_RATIO};
use crate::arena::{Arena, ArenaPlan};
use crate::error::{Error, Result, ShapeError};
use crate::geometry::{depth_to_normal, Intrinsics, NormalOrientation};
use crate::math;
use crate::ops::activation::gelu_inplace;
use crate::ops::attention::{attention_scratch_len, channel_attention};
use crate::ops::check_len;
use crate::ops::conv2d::{conv2d, Conv2dParams, FusedActivation};
use crate::ops::linear::linear;
use crate::ops::norm::layer_norm;

/// Layer-norm epsilon (PyTorch's default, the twin's `LN_EPS`).
pub const LN_EPS: f32 = 1e-5;
/// The range floor as a fraction of the camera file's depth interval (A4).
pub const RANGE_FLOOR_INTERVALS: f32 = 1e-3;

/// The predefined depth range of the reference camera, as the DRP scales its output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeScale {
    /// Near bound `d_min` (metres).
    pub d_min: f32,
    /// Far bound `d_max` (metres).
    pub d_max: f32,
    /// The camera file's depth interval (metres); sets the floor `1e-3 * interval`.
    pub interval: f32,
}

impl RangeScale {
    /// Validated range: finite, `d_min < d_max`, `interval >= 0`.
    ///
    /// # Errors
    /// [`Error::DepthRange`] for a bad range; [`Error::InvalidParameter`] for a bad interval.
    pub fn new(d_min: f32, d_max: f32, interval: f32) -> Result<Self> {
        if !(d_min.is_finite() && d_max.is_finite() && d_min < d_max) {
            return Err(Error::DepthRange { d_min, d_max });
        }
        // The DRP's range floor is 1e-3 intervals: a zero interval would let R reach 0 and
        // collapse every candidate onto D_cur.
        if !(interval.is_finite() && interval > 0.0) {
            return Err(Error::InvalidParameter {
                what: "depth interval (finite, > 0)",
            });
        }
        Ok(RangeScale {
            d_min,
            d_max,
            interval,
        })
    }
}

/// `height * width`, both non-zero.
fn pixels(height: usize, width: usize) -> Result<usize> {
    if height == 0 || width == 0 {
        return Err(ShapeError::ZeroDimension { what: "map size" }.into());
    }
    height
        .checked_mul(width)
        .ok_or_else(|| ShapeError::Overflow.into())
}

/// 3x3 (or 1x1) same-size convolution with zero padding.
#[allow(clippy::too_many_arguments)]
fn conv_same(
    layer: &Layer<'_>,
    (cin, cout, groups): (usize, usize, usize),
    (h, w): (usize, usize),
    kernel: usize,
    relu: bool,
    input: &[f32],
    out: &mut [f32],
) -> Result<()> {
    let act = if relu {
        FusedActivation::Relu
    } else {
        FusedActivation::Identity
    };
    let p = Conv2dParams::new(cin, cout, h, w, kernel, 1, kernel / 2)
        .with_groups(groups)
        .with_activation(act);
    conv2d(p, input, layer.weights, layer.bias, out)
}

/// `parent` followed by [`mfe_features`]'s scratch (`c` channels, `n` pixels).
pub const fn mfe_plan(parent: ArenaPlan, c: usize, n: usize) -> ArenaPlan {
    let cn = c.saturating_mul(n);
    parent.join(parent.child().with::<f32>(cn).with::<f32>(cn))
}

/// `parent` followed by [`dpm_raw`]'s scratch (`c` channels, `n` pixels).
pub const fn dpm_plan(parent: ArenaPlan, c: usize, n: usize) -> ArenaPlan {
    let cn = c.saturating_mul(n);
    let child = parent
        .child()
        .with::<f32>(cn)
        .with::<f32>(cn)
        .with::<f32>(cn)
        .with::<f32>(cn)
        .with::<f32>(cn.saturating_mul(DPM_MLP_RATIO))
        .with::<f32>(attention_scratch_len(c));
    parent.join(child)
}

/// `parent` followed by [`depth_range`]'s scratch (`c` channels, `n` pixels): the exact
/// bytes it takes from an arena in that state.
pub const fn depth_range_plan(parent: ArenaPlan, c: usize, n: usize) -> ArenaPlan {
    let cn = c.saturating_mul(n);
    let outer = parent.child().with::<f32>(cn).with::<f32>(cn);
    let normals = mfe_plan(outer.child().with::<f32>(n.saturating_mul(3)), c, n);
    let outer = mfe_plan(outer.join(normals), c, n)
        .with::<f32>(n)
        .with::<f32>(n);
    parent.join(dpm_plan(dpm_plan(outer, c, n), c, n))
}

/// The MFE on a `(3, h, w)` normal map into `out` `(c, h, w)`; `c` is the DRP width.
///
/// # Errors
/// `LengthMismatch` for a wrong slice length, `ArenaTooSmall` if the scratch ([`mfe_plan`])
/// does not fit, the convolution's errors otherwise.
pub fn mfe_features(
    w: &MfeWeights<'_>,
    c: usize,
    normals: &[f32],
    (height, width): (usize, usize),
    arena: &mut Arena<'_>,
    out: &mut [f32],
) -> Result<()> {
    let n = pixels(height, width)?;
    let cn = c.checked_mul(n).ok_or(ShapeError::Overflow)?;
    check_len("mfe normals", normals.len(), n.saturating_mul(3))?;
    check_len("mfe output", out.len(), cn)?;
    let size = (height, width);
    let mut s = arena.scope();
    let a = s.alloc::<f32>(cn)?;
    let b = s.alloc::<f32>(cn)?;
    conv_same(&w.conv0, (3, c, 1), size, 3, true, normals, a)?;
    conv_same(&w.dw, (c, c, c), size, 3, false, a, b)?;
    conv_same(&w.pw, (c, c, 1), size, 1, true, b, a)?;
    conv_same(&w.conv2, (c, c, 1), size, 3, false, a, out)
}

/// One DPM: the raw head output `raw` `(n)` from `query` and `key_value` `(c, n)`; if given,
/// `f_dif` `(c, n)` receives the attention discrepancy.
///
/// # Errors
/// `LengthMismatch` for a wrong slice length, `ArenaTooSmall` if the scratch ([`dpm_plan`])
/// does not fit, the operators' errors otherwise.
#[allow(clippy::too_many_arguments)]
pub fn dpm_raw(
    w: &DpmWeights<'_>,
    c: usize,
    query: &[f32],
    key_value: &[f32],
    n: usize,
    arena: &mut Arena<'_>,
    f_dif_out: Option<&mut [f32]>,
    raw: &mut [f32],
) -> Result<()> {
    let cn = c.checked_mul(n).ok_or(ShapeError::Overflow)?;
    check_len("dpm query", query.len(), cn)?;
    check_len("dpm key/value", key_value.len(), cn)?;
    check_len("dpm raw", raw.len(), n)?;
    if let Some(f) = &f_dif_out {
        check_len("dpm f_dif", f.len(), cn)?;
    }
    let hidden = c.saturating_mul(DPM_MLP_RATIO);
    let mut s = arena.scope();
    let q = s.alloc::<f32>(cn)?;
    let k = s.alloc::<f32>(cn)?;
    let v = s.alloc::<f32>(cn)?;
    let f_dif = s.alloc::<f32>(cn)?;
    let h = s.alloc::<f32>(hidden.saturating_mul(n))?;
    let scratch = s.alloc::<f32>(attention_scratch_len(c))?;
    linear(query, c, n, w.q.weights, w.q.bias, c, q)?;
    linear(key_value, c, n, w.k.weights, w.k.bias, c, k)?;
    linear(key_value, c, n, w.v.weights, w.v.bias, c, v)?;
    channel_attention(q, k, v, c, n, f_dif, None, scratch)?;
    // q is free now: the normalised f_dif; k: the MLP output.
    layer_norm(f_dif, c, n, w.norm.gamma, w.norm.beta, LN_EPS, q)?;
    linear(q, c, n, w.fc1.weights, w.fc1.bias, hidden, h)?;
    gelu_inplace(h);
    linear(h, hidden, n, w.fc2.weights, w.fc2.bias, c, k)?;
    for (y, &d) in k.iter_mut().zip(f_dif.iter()) {
        *y += d;
    }
    linear(k, c, n, w.head.weights, w.head.bias, 1, raw)?;
    if let Some(f) = f_dif_out {
        f.copy_from_slice(f_dif);
    }
    Ok(())
}

/// `R = (softplus(r_1) + softplus(r_2)) (d_max - d_min) + 1e-3 interval` per pixel.
///
/// # Errors
/// `LengthMismatch` unless `raw1`, `raw2` and `out` have the same length.
pub fn combine_ranges(
    raw1: &[f32],
    raw2: &[f32],
    scale: &RangeScale,
    out: &mut [f32],
) -> Result<()> {
    check_len("range raw2", raw2.len(), raw1.len())?;
    check_len("range output", out.len(), raw1.len())?;
    let span = scale.d_max - scale.d_min;
    let floor = RANGE_FLOOR_INTERVALS * scale.interval;
    for ((o, &a), &b) in out.iter_mut().zip(raw1).zip(raw2) {
        *o = (math::softplus(a) + math::softplus(b)) * span + floor;
    }
    Ok(())
}

/// The whole DRP of one stage: R_k `(h, w)` (metres) from D_cur `(h, w)` and the unit prior
/// normals N_m `(3, h, w)`, with `k_half` the intrinsics of this (half-resolution) map.
/// Scratch: [`depth_range_plan`].
///
/// # Errors
/// `LengthMismatch` for a wrong slice length, `ArenaTooSmall` if the scratch does not fit,
/// the operators' errors otherwise.
#[allow(clippy::too_many_arguments)]
pub fn depth_range(
    w: &DrpWeights<'_>,
    d_cur: &[f32],
    prior_normals: &[f32],
    (height, width): (usize, usize),
    k_half: &Intrinsics,
    scale: &RangeScale,
    arena: &mut Arena<'_>,
    range: &mut [f32],
) -> Result<()> {
    let n = pixels(height, width)?;
    let c = w.channels;
    check_len("drp depth", d_cur.len(), n)?;
    check_len(
        "drp prior normals",
        prior_normals.len(),
        n.saturating_mul(3),
    )?;
    let cn = c.checked_mul(n).ok_or(ShapeError::Overflow)?;
    check_len("drp range", range.len(), n)?;
    let size = (height, width);
    let mut s = arena.scope();
    let f_d = s.alloc::<f32>(cn)?;
    let f_m = s.alloc::<f32>(cn)?;
    {
        let mut t = s.scope();
        let n_d = t.alloc::<f32>(n.saturating_mul(3))?;
        depth_to_normal(
            d_cur,
            height,
            width,
            k_half,
            NormalOrientation::TowardCamera,
            n_d,
        )?;
        mfe_features(&w.mfe, c, n_d, size, &mut t, f_d)?;
    }
    mfe_features(&w.mfe, c, prior_normals, size, &mut s, f_m)?;
    let raw1 = s.alloc::<f32>(n)?;
    let raw2 = s.alloc::<f32>(n)?;
    let [dpm1, dpm2] = &w.dpm;
    dpm_raw(dpm1, c, f_m, f_d, n, &mut s, None, raw1)?;
    dpm_raw(dpm2, c, f_d, f_m, n, &mut s, None, raw2)?;
    combine_ranges(raw1, raw2, scale, range)
}
