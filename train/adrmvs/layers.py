"""Building blocks whose parameters map one to one onto exported tensors.

A `ConvBn2d` / `ConvBn3d` is a bias-free convolution followed by BatchNorm (and optionally
ReLU). At export the BatchNorm is folded into the convolution (`export.py`), giving one
`<name>.weight` and one `<name>.bias`. Plain convolutions (`nn.Conv2d`, `nn.Conv3d`),
per-pixel linears (`nn.Linear`) and layer norms export their own parameters.
"""

from __future__ import annotations

import torch
from torch import nn
import torch.nn.functional as F


def conv3d_k11(conv: nn.Conv3d, x: torch.Tensor) -> torch.Tensor:
    """A `(kd, 1, 1)` Conv3d (stride 1, zero pad along D) computed as a conv2d over
    `(D, H*W)` with kernel `(kd, 1)`: the same sums, but CPU PyTorch runs conv2d on its fast
    path while a Conv3d falls back to a slow one."""
    b, c, d, h, w = x.shape
    y = F.conv2d(x.reshape(b, c, d, h * w), conv.weight.squeeze(-1), conv.bias,
                 padding=(conv.padding[0], 0))
    return y.reshape(b, -1, y.shape[2], h, w)


class ConvBn2d(nn.Module):
    """conv2d (no bias) -> BatchNorm2d -> ReLU (optional)."""

    def __init__(self, cin, cout, k=3, stride=1, groups=1, relu=True, pad_mode="zeros"):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride, k // 2, groups=groups, bias=False,
                              padding_mode=pad_mode)
        self.bn = nn.BatchNorm2d(cout, momentum=0.1, eps=1e-5)
        self.relu = relu

    def forward(self, x):
        y = self.bn(self.conv(x))
        return torch.relu(y) if self.relu else y


class ConvBn3d(nn.Module):
    """conv3d with kernel (kd, 1, 1), zero pad along D only, no bias -> BatchNorm3d -> ReLU."""

    def __init__(self, cin, cout, kd=3, relu=True):
        super().__init__()
        self.conv = nn.Conv3d(cin, cout, (kd, 1, 1), 1, (kd // 2, 0, 0), bias=False)
        self.bn = nn.BatchNorm3d(cout, momentum=0.1, eps=1e-5)
        self.relu = relu

    def forward(self, x):
        y = self.bn(conv3d_k11(self.conv, x))
        return torch.relu(y) if self.relu else y


def conv2d(cin, cout, k=3, stride=1, bias=True, groups=1):
    """Plain conv2d with 'same' zero padding k // 2."""
    return nn.Conv2d(cin, cout, k, stride, k // 2, groups=groups, bias=bias)
