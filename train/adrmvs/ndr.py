"""Normal-guided depth refinement (paper sec. 3.3, A14), modelled on PatchmatchNet's
`Refinement` with the RGB branch replaced by the normal (N = ndr_channels):

    D_up   = bilinear x2 (align_corners=False) of D_pred^3          (H x W)
    D_s    = (D_up - d_min) / (d_max - d_min)   (D_up - d_min is what the network carries)
    N_s    = (N_m + 1) / 2                                          (full-res unit N_m)
    f_rd   = ConvBnReLU 1->N 3x3, ConvBnReLU N->N 3x3   on D_s
    f_rn   = ConvBnReLU 3->N 3x3                        on N_s
    res    = f_r([f_rd, f_rn]) : ConvBnReLU 2N->N 3x3, conv 3x3 N->1 (no bias)
    D_ref  = (D_s + res) (d_max - d_min) + d_min

The concatenation order is depth features first (channels 0..N-1), then normal features.
Zero padding.
"""

from __future__ import annotations

import torch
from torch import nn

from . import ops
from .layers import ConvBn2d, conv2d


class NDR(nn.Module):
    def __init__(self, c: int):
        super().__init__()
        self.rd0 = ConvBn2d(1, c)
        self.rd1 = ConvBn2d(c, c)
        self.rn0 = ConvBn2d(3, c)
        self.r0 = ConvBn2d(2 * c, c)
        self.r1 = conv2d(c, 1, 3, bias=False)

    def forward(self, d_up_offset, n_full, d_min, d_max, named=None):
        """`d_up_offset` is `D_up - d_min` `(B, H, W)`; returns D_ref (absolute metres)."""
        lo = d_min.view(-1, 1, 1, 1)
        span = (d_max - d_min).view(-1, 1, 1, 1)
        d_s = d_up_offset.unsqueeze(1) / span
        n_s = (n_full + 1.0) * 0.5
        f = torch.cat((self.rd1(self.rd0(d_s)), self.rn0(n_s)), dim=1)
        res = self.r1(self.r0(f))
        if named is not None:
            named["ndr.residual"] = res[:, 0]
        return ((d_s + res) * span + lo)[:, 0]
