"""Training loss (paper sec. 3.4, A17) and the benchmark metrics (docs/design-notes.md N9).

Per stage k at half resolution, with D_cur^k (scaled mono depth for k = 1, D_pred^{k-1}
after), R^k the predicted range and D_gt the GT subsampled to half resolution (even pixels,
the corner-aligned grid):

    R_gt   = |D_gt - D_cur|
    inside = D_cur - R < D_gt < D_cur + R
    L_r    = mean_M[ (1 - inside) (|D_gt - D_cur| - R)^2 + |R - R_gt| ]
             (|D_gt - D_cur| - R is the distance from D_gt to the nearer range bound)
    L_d    = mean_M smooth_L1(D_pred^k - D_gt)          (beta 1 m)
    L_ref  = mean_M smooth_L1(D_ref - D_gt)              (full resolution)
    L      = sum_k (L_r^k + L_d^k) + L_ref

All in metres. M: GT valid (> 0) and within [d_min, d_max]. With the "w/o DRP" ablation the
ranges are fixed and L_r is left out.

Our option, not the paper's: `range_quantile` q^k replaces |R - R_gt| by the pinball loss
2 (q max(R_gt - R, 0) + (1 - q) max(R - R_gt, 0)), which is |R - R_gt| at q = 0.5 (the
default) and makes R^k the q-quantile of the error instead of its median, so that the
range holds the ground truth at about a fraction q of the pixels (train/runs/README.md).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from . import ops


def valid_mask(gt, d_min, d_max):
    lo = d_min.view(-1, 1, 1)
    hi = d_max.view(-1, 1, 1)
    return (gt > 0) & (gt >= lo) & (gt <= hi) & torch.isfinite(gt)


def _masked_mean(x, m):
    m = m.to(x.dtype)
    return (x * m).sum() / m.sum().clamp_min(1.0)


def range_loss(r, d_cur, gt, mask, quantile=0.5):
    """L_r of one stage; `quantile` 0.5 is the paper's |R - R_gt| (module docs)."""
    if not 0.0 < quantile < 1.0:
        raise ValueError(f"range quantile must be in (0, 1), got {quantile}")
    err = (gt - d_cur).abs()
    inside = err < r
    outside_pen = torch.where(inside, torch.zeros_like(err), (err - r) ** 2)
    pinball = 2.0 * (quantile * (err - r).clamp_min(0.0) + (1.0 - quantile) * (r - err).clamp_min(0.0))
    return _masked_mean(outside_pen + pinball, mask)


def depth_loss(pred, gt, mask):
    return _masked_mean(F.smooth_l1_loss(pred, gt, reduction="none", beta=1.0), mask)


def total_loss(out: dict, batch: dict, use_drp: bool = True, ranges_only: bool = False,
               range_quantiles=(0.5, 0.5, 0.5)):
    """Returns (total, dict of the terms as floats). `ranges_only`: the total is sum_k L_r^k
    (fine-tuning the range heads); the depth terms are still reported. `range_quantiles`: q^k
    of each stage's range loss (module docs)."""
    gt = batch["depth_gt"].float()
    d_min, d_max = batch["d_min"].float(), batch["d_max"].float()
    gt_half = ops.subsample2(gt)
    m_half = valid_mask(gt_half, d_min, d_max)
    m_full = valid_mask(gt, d_min, d_max)
    terms = {}
    total = 0.0
    for k in range(3):
        ld = depth_loss(out["depths"][k], gt_half, m_half)
        terms[f"l_d{k + 1}"] = ld
        if not ranges_only:
            total = total + ld
        if use_drp:
            lr = range_loss(out["ranges_for_loss"][k], out["d_cur"][k], gt_half, m_half,
                            range_quantiles[k])
            terms[f"l_r{k + 1}"] = lr
            total = total + lr
    lref = depth_loss(out["depth_ref"], gt, m_full)
    terms["l_ref"] = lref
    if not ranges_only:
        total = total + lref
    return total, {k: float(v.detach()) for k, v in terms.items()}


def image_metrics(est, gt, d_min, d_max, interval):
    """docs/design-notes.md N9 for one image (2-D tensors, same size; `est` already at GT size):
    MAE over M with |e - g| < 100 interval (m), and the fractions of M with |e - g| < 0.6 m and
    |e - g| < 3 interval. M: g > 0 and d_min <= g <= d_max. Returns a dict (NaN if M empty)."""
    m = (gt > 0) & (gt >= d_min) & (gt <= d_max)
    n = int(m.sum())
    if n == 0:
        nan = float("nan")
        return {"mae": nan, "lt_0.6m": nan, "lt_3int": nan, "pixels": 0}
    err = (est - gt).abs()[m]
    keep = err < 100.0 * interval
    mae = float(err[keep].mean()) if bool(keep.any()) else float("nan")
    return {
        "mae": mae,
        "lt_0.6m": float((err < 0.6).double().mean()),
        "lt_3int": float((err < 3.0 * interval).double().mean()),
        "pixels": n,
    }


def mean_metrics(per_image: list[dict]) -> dict:
    """Arithmetic mean over images (docs/design-notes.md N9 aggregation)."""
    keys = ("mae", "lt_0.6m", "lt_3int")
    out = {}
    for k in keys:
        vals = [m[k] for m in per_image if m[k] == m[k]]
        out[k] = sum(vals) / len(vals) if vals else float("nan")
    out["images"] = len(per_image)
    return out
