"""GoMVS / CasMVSNet FPN feature extractor, only its half-resolution head (A9).

With base b = feature_channels / 2 (paper: b = 8, 16 output channels):

    conv0 = [ConvBnReLU 3->b k3, ConvBnReLU b->b k3]              full res
    conv1 = [ConvBnReLU b->2b k5 s2, 2 x ConvBnReLU 2b->2b k3]     1/2
    conv2 = [ConvBnReLU 2b->4b k5 s2, 2 x ConvBnReLU 4b->4b k3]    1/4
    merge = nearest_up2(conv2) + inner1(conv1)      inner1: conv1x1 2b->4b with bias
    feat  = out2(merge)                              out2: conv3x3 4b->2b, no bias

GoMVS's quarter- and full-resolution heads (out1, inner2, out3) are not built: ADR-MVS runs
all stages at half resolution on this head. Zero padding everywhere (as GoMVS). Input H, W
must be divisible by 4.
"""

from __future__ import annotations

from torch import nn

from . import ops
from .layers import ConvBn2d, conv2d


class FeatureNet(nn.Module):
    def __init__(self, feature_channels: int):
        super().__init__()
        b = feature_channels // 2
        self.conv0 = nn.Sequential(ConvBn2d(3, b), ConvBn2d(b, b))
        self.conv1 = nn.Sequential(ConvBn2d(b, 2 * b, 5, 2), ConvBn2d(2 * b, 2 * b),
                                   ConvBn2d(2 * b, 2 * b))
        self.conv2 = nn.Sequential(ConvBn2d(2 * b, 4 * b, 5, 2), ConvBn2d(4 * b, 4 * b),
                                   ConvBn2d(4 * b, 4 * b))
        self.inner1 = conv2d(2 * b, 4 * b, 1, bias=True)
        self.out2 = conv2d(4 * b, 2 * b, 3, bias=False)

    def forward(self, img):
        c0 = self.conv0(img)
        c1 = self.conv1(c0)
        c2 = self.conv2(c1)
        merged = ops.upsample_nearest2(c2) + self.inner1(c1)
        return self.out2(merged)
