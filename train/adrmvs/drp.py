"""Depth Range Predictor (paper sec. 3.1; docs/architecture.md A1-A4, A15), one per stage.

    MFE f_m (shared by N_d and N_m within a stage; C = drp_channels):
        conv0: ConvBnReLU 3->C, 3x3
        dw   : depthwise 3x3 (C groups, no bias)       } depthwise separable
        pw   : ConvBnReLU C->C, 1x1                    }
        conv2: conv 3x3 C->C with bias, no activation
    DPM (twice, dpm1: Q = F_m, K = V = F_d; dpm2: Q = F_d, K = V = F_m):
        q, k, v = per-pixel linear C->C (with bias) of Q, K, V           (A2)
        f_dif   = v - softmax_row(q k^T / sqrt C) v, per pixel (C x C)   (A1)
        y       = f_dif + fc2(GELU(fc1(LN(f_dif))))   fc1: C->2C, fc2: 2C->C   (A3)
        r_i     = head(y)                              head: C->1
    R = (softplus(r_1) + softplus(r_2)) * (d_max - d_min) + floor,
        floor = 1e-3 * interval                                           (A4)

The heads' biases are initialised so that the stage starts at a range of
RANGE_INIT_FRACTION[k] * (d_max - d_min) (0.5, 0.1, 0.025).

Our option, not the paper's (`ModelConfig.learned_range_shift`): one learned scalar `s` per
stage added to both heads' outputs, R = (softplus(r_1 + s) + softplus(r_2 + s)) span + floor.
The range loss sees R without `s` (`forward(..., with_raw=True)` returns both), so only the
depth losses move `s`: the heads keep learning the typical error of D_cur, and `s` widens (or
narrows) the range as far as the matching gains by it. It is the post-hoc calibration's bias
shift (calibrate.py) learned during training; the export adds it to both heads' biases, so
the kernel and the blob are unchanged.
"""

from __future__ import annotations

import math

import torch
from torch import nn
import torch.nn.functional as F

from . import ops
from .config import DPM_MLP_RATIO, LN_EPS, RANGE_FLOOR_INTERVALS
from .layers import ConvBn2d, conv2d


def per_pixel(linear: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """Apply a channel-last module to a `(B, C, H, W)` map per pixel."""
    return linear(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


class MFE(nn.Module):
    def __init__(self, c: int):
        super().__init__()
        self.conv0 = ConvBn2d(3, c, 3)
        self.dw = conv2d(c, c, 3, bias=False, groups=c)
        self.pw = ConvBn2d(c, c, 1)
        self.conv2 = conv2d(c, c, 3, bias=True)

    def forward(self, n):
        return self.conv2(self.pw(self.dw(self.conv0(n))))


class DPM(nn.Module):
    def __init__(self, c: int, init_fraction: float):
        super().__init__()
        self.q = nn.Linear(c, c)
        self.k = nn.Linear(c, c)
        self.v = nn.Linear(c, c)
        self.norm = nn.LayerNorm(c, eps=LN_EPS)
        self.fc1 = nn.Linear(c, DPM_MLP_RATIO * c)
        self.fc2 = nn.Linear(DPM_MLP_RATIO * c, c)
        self.head = nn.Linear(c, 1)
        with torch.no_grad():
            self.head.weight.mul_(0.1)
            half = init_fraction / 2.0
            self.head.bias.fill_(math.log(math.expm1(half)))

    def forward(self, query, key_value, named=None, prefix=""):
        q = per_pixel(self.q, query)
        k = per_pixel(self.k, key_value)
        v = per_pixel(self.v, key_value)
        f_dif, _ = ops.channel_attention(q, k, v)
        y = f_dif + per_pixel(lambda t: self.fc2(F.gelu(self.fc1(self.norm(t)))), f_dif)
        r = per_pixel(self.head, y)[:, 0]
        if named is not None:
            named[prefix + ".f_dif"] = f_dif
            named[prefix + ".raw"] = r
        return r


class DRP(nn.Module):
    def __init__(self, c: int, init_fraction: float, learned_shift: bool = False):
        super().__init__()
        self.mfe = MFE(c)
        self.dpm1 = DPM(c, init_fraction)
        self.dpm2 = DPM(c, init_fraction)
        if learned_shift:
            self.shift = nn.Parameter(torch.zeros(()))
        else:
            self.register_parameter("shift", None)

    def forward(self, n_d, n_m, d_min, d_max, interval, named=None, prefix="drp",
                with_raw=False):
        """`n_d`, `n_m` `(B, 3, h, w)`; `d_min`, `d_max`, `interval` `(B,)`. Returns R `(B, h, w)`;
        with `with_raw`, `(R, R without the learned shift)` (the same tensor twice without one)."""
        f_d = self.mfe(n_d)
        f_m = self.mfe(n_m)
        r1 = self.dpm1(f_m, f_d, named, prefix + ".dpm1")
        r2 = self.dpm2(f_d, f_m, named, prefix + ".dpm2")
        span = (d_max - d_min).view(-1, 1, 1)
        floor = (RANGE_FLOOR_INTERVALS * interval).view(-1, 1, 1)
        raw = (F.softplus(r1) + F.softplus(r2)) * span + floor
        if self.shift is None:
            r = raw
        else:
            r = (F.softplus(r1 + self.shift) + F.softplus(r2 + self.shift)) * span + floor
        if named is not None:
            named[prefix + ".f_d"] = f_d
            named[prefix + ".f_m"] = f_m
        return (r, raw) if with_raw else r
