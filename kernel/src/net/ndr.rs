//! Normal-guided depth refinement (paper sec. 3.3, A14; train/adrmvs/ndr.py): the final
//! half-resolution depth to a full-resolution D_ref.
//!
//! `D_up` = bilinear x2 (half-pixel) of D_pred, `D_s = (D_up - d_min) / (d_max - d_min)`,
//! `N_s = (N_m + 1) / 2`; depth branch `rd1(rd0(D_s))`, normal branch `rn0(N_s)` (3x3
//! conv + folded BN + ReLU each, zero padding), concatenated depth first, then
//! `res = r1(r0(.))` (`r1` without bias or ReLU) and `D_ref = (D_s + res) span + d_min`.

use super::weights::{Layer, NdrWeights};
use crate::arena::{Arena, ArenaPlan};
use crate::error::{Error, Result, ShapeError};
use crate::ops::check_len;
use crate::ops::conv2d::{conv2d, Conv2dParams, FusedActivation};
use crate::ops::resize::{resize_bilinear, Alignment, ResizeParams};

/// `parent` followed by [`refine_depth`]'s scratch for `c` channels and a full-resolution
/// `height x width` output: `D_s`, `N_s` (reused for the residual), one branch layer and the
/// `2c` concatenation.
pub const fn ndr_plan(parent: ArenaPlan, c: usize, height: usize, width: usize) -> ArenaPlan {
    let n = height.saturating_mul(width);
    let cn = c.saturating_mul(n);
    let child = parent
        .child()
        .with::<f32>(n)
        .with::<f32>(n.saturating_mul(3))
        .with::<f32>(cn)
        .with::<f32>(cn.saturating_mul(2));
    parent.join(child)
}

/// A 3x3, stride 1, pad 1 convolution of `layer` on `(cin, h, w)`.
fn conv3(
    layer: &Layer<'_>,
    cin: usize,
    cout: usize,
    (h, w): (usize, usize),
    relu: bool,
    input: &[f32],
    out: &mut [f32],
) -> Result<()> {
    let act = if relu {
        FusedActivation::Relu
    } else {
        FusedActivation::Identity
    };
    let p = Conv2dParams::new(cin, cout, h, w, 3, 1, 1).with_activation(act);
    conv2d(p, input, layer.weights, layer.bias, out)
}

/// D_ref `(2h, 2w)` from the last stage's D_pred `(h, w)` and the full-resolution unit prior
/// normals `normals` `(3, 2h, 2w)`, in `[d_min, d_max]` units of the twin. Scratch: exactly
/// [`ndr_plan`] for `(channels, 2h, 2w)`.
///
/// # Errors
/// `DepthRange` unless `d_min < d_max` (both finite); `ZeroDimension` for an empty map;
/// `LengthMismatch` for a wrong slice length; `ArenaTooSmall`; the operators' errors.
#[allow(clippy::too_many_arguments)]
pub fn refine_depth(
    w: &NdrWeights<'_>,
    d_pred: &[f32],
    (height, width): (usize, usize),
    normals: &[f32],
    d_min: f32,
    d_max: f32,
    arena: &mut Arena<'_>,
    d_ref: &mut [f32],
) -> Result<()> {
    if !(d_min.is_finite() && d_max.is_finite() && d_min < d_max) {
        return Err(Error::DepthRange { d_min, d_max });
    }
    if height == 0 || width == 0 || w.channels == 0 {
        return Err(ShapeError::ZeroDimension { what: "ndr size" }.into());
    }
    let (hh, ww) = (
        height.checked_mul(2).ok_or(ShapeError::Overflow)?,
        width.checked_mul(2).ok_or(ShapeError::Overflow)?,
    );
    let n = hh.checked_mul(ww).ok_or(ShapeError::Overflow)?;
    check_len("ndr depth", d_pred.len(), n / 4)?;
    check_len("ndr normals", normals.len(), n.saturating_mul(3))?;
    check_len("ndr output", d_ref.len(), n)?;
    let c = w.channels;
    arena.check(&ndr_plan(ArenaPlan::new(), c, hh, ww))?;
    let cn = c.checked_mul(n).ok_or(ShapeError::Overflow)?;

    let mut s = arena.scope();
    let d_s = s.alloc::<f32>(n)?;
    let n_s = s.alloc::<f32>(n.saturating_mul(3))?;
    let tmp = s.alloc::<f32>(cn)?;
    let cat = s.alloc::<f32>(cn.saturating_mul(2))?;
    resize_bilinear(
        ResizeParams::new(1, (height, width), (hh, ww)),
        Alignment::HalfPixel,
        d_pred,
        d_s,
    )?;
    let span = d_max - d_min;
    for v in d_s.iter_mut() {
        *v = (*v - d_min) / span;
    }
    for (o, &v) in n_s.iter_mut().zip(normals) {
        *o = (v + 1.0) * 0.5;
    }
    let (f_d, f_n) = cat.split_at_mut(cn);
    conv3(&w.rd0, 1, c, (hh, ww), true, d_s, tmp)?;
    conv3(&w.rd1, c, c, (hh, ww), true, tmp, f_d)?;
    conv3(&w.rn0, 3, c, (hh, ww), true, n_s, f_n)?;
    conv3(&w.r0, c.saturating_mul(2), c, (hh, ww), true, cat, tmp)?;
    let res = n_s.get_mut(..n).ok_or(ShapeError::Overflow)?;
    conv3(&w.r1, c, 1, (hh, ww), false, tmp, res)?;
    for ((o, &d), &r) in d_ref.iter_mut().zip(&*d_s).zip(&*res) {
        *o = (d + r) * span + d_min;
    }
    Ok(())
}
