"""Candidates, warping, correlation, view weights and fusion (docs/design-notes.md N2, N3).

- candidates: per-pixel uniform `start + l * step`, `l = 0..D-1`.
    full model : start = D_cur - R, step = 2 R / (D - 1)   (A11: no clamp)
    "w/o DRP"  : stage 1 start = d_min, step = (d_max - d_min) / (D - 1);
                 stage k > 1 start = D_cur - (D/2) r_k delta, step = D r_k delta / (D - 1),
                 delta = (d_max - d_min) / 192, r = 4, 2, 1 (CasMVSNet / GoMVS).
  Depths are offsets from d_min here (network.py), so the "w/o DRP" stage-1 start is 0.
- similarity of source i: channel mean of ref_feat * warped_src_i (one-group correlation).
- view weights (stage 1 only, reused in stages 2-3, A10): 1x1x1 convs 1->16->8->1
  (ConvBnReLU, ConvBnReLU, conv with bias), sigmoid, max over depth.
- fusion: S = sum_i w_i sim_i / (1e-5 + sum_i w_i).
"""

from __future__ import annotations

import torch
from torch import nn

from . import ops
from .config import FIXED_RANGE_BASE_DEPTHS, FIXED_RANGE_RATIOS, FUSION_EPS, VIEW_WEIGHT_CHANNELS
from .layers import ConvBn3d, conv3d_k11


def drp_candidates(d_cur, r, d: int):
    """`(start, step)` `(B, h, w)` of `[D_cur - R, D_cur + R]` with `d` samples."""
    return d_cur - r, 2.0 * r / (d - 1)


def fixed_candidates(stage: int, d_cur, d: int, d_min, d_max):
    """'w/o DRP' `(start, step)`, offsets from d_min like `d_cur`; `stage` is 0-based."""
    span = (d_max - d_min).view(-1, 1, 1)
    if stage == 0:
        return torch.zeros_like(d_cur), torch.zeros_like(d_cur) + span / (d - 1)
    delta = span / FIXED_RANGE_BASE_DEPTHS
    half = (d / 2.0) * FIXED_RANGE_RATIOS[stage] * delta
    return d_cur - half, torch.zeros_like(d_cur) + 2.0 * half / (d - 1)


def correlation(ref_feat, warped):
    """Channel mean of the product: `(B, C, h, w)` x `(B, C, D, h, w)` -> `(B, D, h, w)`."""
    return (warped * ref_feat.unsqueeze(2)).mean(dim=1)


class ViewWeightNet(nn.Module):
    """GoMVS PixelwiseNet on one similarity volume `(B, D, h, w)` -> weight `(B, h, w)`."""

    def __init__(self):
        super().__init__()
        c0, c1 = VIEW_WEIGHT_CHANNELS
        self.conv0 = ConvBn3d(1, c0, kd=1)
        self.conv1 = ConvBn3d(c0, c1, kd=1)
        self.conv2 = nn.Conv3d(c1, 1, (1, 1, 1), bias=True)

    def forward(self, sim):
        x = conv3d_k11(self.conv2, self.conv1(self.conv0(sim.unsqueeze(1))))
        return torch.sigmoid(x[:, 0]).max(dim=1).values


def fuse(sims, weights):
    """`sims` list of `(B, D, h, w)`, `weights` list of `(B, h, w)` -> `(B, D, h, w)`."""
    num = sum(w.unsqueeze(1) * s for s, w in zip(sims, weights))
    den = FUSION_EPS + sum(w.unsqueeze(1) for w in weights)
    return num / den
