"""Normal-guided cost aggregation (paper sec. 3.2) inside GoMVS's 3D U-Net
(docs/design-notes.md N4; docs/architecture.md A6-A8).

One NCA layer at an input level of size h x w with stride s (output h' = h // s, w' = w // s;
output pixel (i, j) is centred at input pixel (s i, s j)):

1. Neighbours k = ky * 3 + kx (row-major 3x3, centre k = 4): base position
   `(clamp(s j + kx - 1, 0, w-1), clamp(s i + ky - 1, 0, h-1))` (GCA's replicate padding).
2. NCA only: offsets `o = MAX_OFFSET_PX * tanh(offset(N_m))` with `offset` a 3x3 conv, stride s,
   zero padding, 3 -> 18 channels, zero-initialised (so training starts as GCA); channel
   `2k` is neighbour k's x offset, `2k + 1` its y offset (pixels of this level). The position
   `p_k = base + o_k` is clamped to the map `[0, w-1] x [0, h-1]`, so every sample below is
   in range (bounded receptive field, no zero-padding artefacts).
3. At p_k, bilinearly sample: the normal n_k, the hypothesis start s_k and step t_k; the ray
   r_k is exact at the fractional position (bilinear interpolation of the affine ray).
4. Ratio (A6, neighbour's normal): `rho = (n_k . r_c) / (n_k . r_k)`; a denominator with
   `|den| < 1e-8` becomes `sign(den) 1e-8` (sign(0) = 0); NaN or infinite rho becomes 1.
5. For each centre hypothesis `d_l = s_c + l t_c`: `q = rho d_l`, fractional index into the
   neighbour's own list `tau = (q - s_k) / t_k`.

   Computed in a form that keeps f32 accurate. Depths here are offsets from the image's
   `d_base` (= d_min, see network.py), hypotheses `d'_l = d_l - d_base`, and

       rho - 1 = (n_k . (r_c - r_k)) / den,   r_c - r_k = ((x_c - p_x) / fx, (y_c - p_y) / fy, 0)
       q'      = d'_l + (rho - 1) (d'_l + d_base)
       tau     = (q' - s'_k) / t_k

   (a NaN or infinite `rho - 1` becomes 0). The literal `rho d_l - s_k` subtracts two
   absolute depths of ~500 m whose f32 rounding (3e-5 m) is a sizeable part of a step of a
   few centimetres; measured on the trained goldens it put 2.5e-4 relative error into the
   first U-Net layer against a float64 run, and 1e-3 into later stages.
6. Cost sample: trilinear (x, y, tau) of the input volume, zeros padding (in x and y the
   position is in range; along depth taps outside 0..D-1 are zero).
7. NCA only (A7): the sample is multiplied by `omega = (1 + cos(F_c, F_k)) / 2`, where F is
   the reference feature map at this level, F_k bilinearly sampled at p_k and
   `cos = <a, b> / max(|a| |b|, 1e-6)`.
8. Layout `(B, C * 9, D, h', w')` with input channel `c * 9 + k`, then a (3,1,1) conv3d over
   depth (zero pad 1 in D, no bias).

GCA mode (the ablation) is steps 1, 3-6 and 8 with zero offsets and omega = 1.

Geometry pyramid: level l + 1 is the nearest x0.5 (even pixels) of level l for the hypothesis
start/step, the normal and the reference features; K is halved (fx, fy, cx, cy).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from . import csample, ops
from .config import MAX_OFFSET_PX, NCA_K
from .layers import conv2d, conv3d_k11

K2 = NCA_K * NCA_K


@dataclass
class Level:
    """Geometry of one U-Net level."""

    start: torch.Tensor  # (B, h, w)
    step: torch.Tensor  # (B, h, w)
    normal: torch.Tensor  # (B, 3, h, w)
    feat: torch.Tensor  # (B, F, h, w) reference features
    k: torch.Tensor  # (B, 3, 3)
    d_base: torch.Tensor  # (B,) the depth `start` is measured from (d_min)

    def down(self) -> "Level":
        return Level(ops.subsample2(self.start), ops.subsample2(self.step),
                     ops.subsample2(self.normal), ops.subsample2(self.feat),
                     ops.scale_intrinsics(self.k, 0.5), self.d_base)


def _ray(px, py, k):
    b = k.shape[0]
    shape = (b,) + (1,) * (px.dim() - 1)
    fx, fy = k[:, 0, 0].view(shape), k[:, 1, 1].view(shape)
    cx, cy = k[:, 0, 2].view(shape), k[:, 1, 2].view(shape)
    return (px - cx) / fx, (py - cy) / fy


def _safe_ratio_minus_one(num_minus_den, den):
    """`rho - 1` for `rho = num / den` with the step-4 guards: a tiny denominator becomes
    `sign(den) 1e-8`, a NaN or infinite result 0 (rho = 1)."""
    small = den.abs() < ops.RATIO_DEN_EPS
    den = torch.where(small, torch.sign(den) * ops.RATIO_DEN_EPS, den)
    rm1 = num_minus_den / den
    return torch.where(torch.isfinite(rm1), rm1, torch.zeros_like(rm1))


class NCAGather(nn.Module):
    """The gather of one NCA / GCA layer: `(B, C, D, h, w)` -> `(B, 9 C, D, h', w')`."""

    def __init__(self, stride: int, mode: str):
        super().__init__()
        self.stride = stride
        self.mode = mode
        if mode == "nca":
            self.offset = conv2d(3, 2 * K2, 3, stride, bias=True)
            nn.init.zeros_(self.offset.weight)
            nn.init.zeros_(self.offset.bias)

    def forward(self, x, lv: Level, named=None, prefix=""):
        b, c, d, h, w = x.shape
        s = self.stride
        ho, wo = h // s, w // s
        dev = x.device
        yc = (torch.arange(ho, device=dev, dtype=x.dtype) * s).view(1, 1, ho, 1)
        xc = (torch.arange(wo, device=dev, dtype=x.dtype) * s).view(1, 1, 1, wo)
        kk = torch.arange(K2, device=dev)
        ky = (kk // NCA_K - NCA_K // 2).float().view(1, K2, 1, 1)
        kx = (kk % NCA_K - NCA_K // 2).float().view(1, K2, 1, 1)
        bx = (xc + kx).clamp(0, w - 1).expand(b, K2, ho, wo)
        by = (yc + ky).clamp(0, h - 1).expand(b, K2, ho, wo)
        if self.mode == "nca":
            off = MAX_OFFSET_PX * torch.tanh(self.offset(lv.normal))  # (B, 18, h', w')
            off = off.view(b, K2, 2, ho, wo)
            px = (bx + off[:, :, 0]).clamp(0, w - 1)
            py = (by + off[:, :, 1]).clamp(0, h - 1)
            if named is not None:
                named[prefix + ".offsets"] = off.reshape(b, 2 * K2, ho, wo)
        else:
            px, py = bx, by
        n_k = ops.bilinear_sample(lv.normal, px, py)  # (B, 3, 9, h', w')
        s_k = ops.bilinear_sample(lv.start.unsqueeze(1), px, py)[:, 0]  # (B, 9, h', w')
        t_k = ops.bilinear_sample(lv.step.unsqueeze(1), px, py)[:, 0]
        rxk, ryk = _ray(px, py, lv.k)
        fx = lv.k[:, 0, 0].view(b, 1, 1, 1)
        fy = lv.k[:, 1, 1].view(b, 1, 1, 1)
        den = n_k[:, 0] * rxk + n_k[:, 1] * ryk + n_k[:, 2]
        num_minus_den = n_k[:, 0] * ((xc - px) / fx) + n_k[:, 1] * ((yc - py) / fy)
        rm1 = _safe_ratio_minus_one(num_minus_den, den)  # rho - 1, (B, 9, h', w')
        s_c = lv.start[:, ::s, ::s][:, :ho, :wo]
        t_c = lv.step[:, ::s, ::s][:, :ho, :wo]
        hyp_c = ops.uniform_hypotheses(s_c, t_c, d).unsqueeze(2)  # (B, D, 1, h', w'), offsets
        base = lv.d_base.view(b, 1, 1, 1, 1)
        q = hyp_c + rm1.unsqueeze(1) * (hyp_c + base)  # (B, D, 9, h', w')
        tau = (q - s_k.unsqueeze(1)) / t_k.unsqueeze(1)
        # Trilinear sample (x, y, tau) with zeros padding (ops.trilinear_sample): x, y are
        # finite and in range, tau is finite (steps are > 0). On the CPU the compiled sampler
        # (csample) computes each neighbour's spatial cell once for all channels and
        # candidates; elsewhere grid_sample gets the grid built directly.
        if csample.usable_for(x):
            g = csample.sample(x, px.reshape(b, -1), py.reshape(b, -1), tau.reshape(b, d, -1))
        else:
            gx = ops._norm_coord(px, w).unsqueeze(1).expand(b, d, K2, ho, wo)
            gy = ops._norm_coord(py, h).unsqueeze(1).expand(b, d, K2, ho, wo)
            gt = ops._norm_coord(tau, d)
            grid = torch.stack((gx, gy, gt), dim=-1).reshape(b, -1, 3)
            g = ops.grid_sample_3d_threaded(x, grid)
        g = g.reshape(b, c, d, K2, ho, wo)
        if self.mode == "nca":
            f_c = lv.feat[:, :, ::s, ::s][:, :, :ho, :wo].unsqueeze(2)  # (B, F, 1, h', w')
            f_k = ops.bilinear_sample(lv.feat, px, py)  # (B, F, 9, h', w')
            dot = (f_c * f_k).sum(1)
            nrm = torch.sqrt((f_c * f_c).sum(1)) * torch.sqrt((f_k * f_k).sum(1))
            omega = 0.5 * (1.0 + dot / nrm.clamp_min(1e-6))  # (B, 9, h', w')
            g = g * omega.unsqueeze(1).unsqueeze(1)
            if named is not None:
                named[prefix + ".omega"] = omega
        return g.permute(0, 1, 3, 2, 4, 5).reshape(b, c * K2, d, ho, wo)


class NCAConv(nn.Module):
    """Gather + (3,1,1) conv3d (+ BN + ReLU). With `up`, the conv gives 4 out channels per
    output channel, then a per-depth pixel shuffle x2, then BN + ReLU (GoUpConv3D)."""

    def __init__(self, cin, cout, stride, mode, up=False, bn=True):
        super().__init__()
        self.gather = NCAGather(stride, mode)
        self.up = up
        self.conv = nn.Conv3d(cin * K2, cout * (4 if up else 1), (3, 1, 1), 1, (1, 0, 0),
                              bias=False)
        self.bn = nn.BatchNorm3d(cout, momentum=0.1, eps=1e-5) if bn else None
        self.relu = bn  # BN layers are followed by ReLU; folding removes the BN, not the ReLU

    def forward(self, x, lv, named=None, prefix=""):
        y = conv3d_k11(self.conv, self.gather(x, lv, named, prefix))
        if self.up:
            y = ops.pixel_shuffle_3d(y, 2)
        if self.bn is not None:
            y = self.bn(y)
        return torch.relu(y) if self.relu else y


class NCARegNet(nn.Module):
    """GoMVS U-Net with every conv an NCA (or GCA) layer: widths B, 2B, 4B, 8B; D never
    downsampled; skip adds after the up-layer's ReLU; raw logits out `(B, D, h, w)`.
    Input h, w must be divisible by 8."""

    def __init__(self, base: int, mode: str):
        super().__init__()
        b1, b2, b3, b4 = base, 2 * base, 4 * base, 8 * base
        self.conv0 = NCAConv(1, b1, 1, mode)
        self.conv1 = NCAConv(b1, b2, 2, mode)
        self.conv2 = NCAConv(b2, b2, 1, mode)
        self.conv3 = NCAConv(b2, b3, 2, mode)
        self.conv4 = NCAConv(b3, b3, 1, mode)
        self.conv5 = NCAConv(b3, b4, 2, mode)
        self.conv6 = NCAConv(b4, b4, 1, mode)
        self.conv7 = NCAConv(b4, b3, 1, mode, up=True)
        self.conv9 = NCAConv(b3, b2, 1, mode, up=True)
        self.conv11 = NCAConv(b2, b1, 1, mode, up=True)
        self.prob = NCAConv(b1, 1, 1, mode, bn=False)

    def forward(self, cost, l0: Level, named=None, prefix="reg"):
        l1 = l0.down()
        l2 = l1.down()
        l3 = l2.down()

        def run(name, layer, x, lv):
            y = layer(x, lv, named, f"{prefix}.{name}")
            if named is not None:
                named[f"{prefix}.{name}"] = y
            return y

        c0 = run("conv0", self.conv0, cost.unsqueeze(1), l0)
        c2 = run("conv2", self.conv2, run("conv1", self.conv1, c0, l0), l1)
        c4 = run("conv4", self.conv4, run("conv3", self.conv3, c2, l1), l2)
        x = run("conv6", self.conv6, run("conv5", self.conv5, c4, l2), l3)
        x = c4 + run("conv7", self.conv7, x, l3)
        x = c2 + run("conv9", self.conv9, x, l2)
        x = c0 + run("conv11", self.conv11, x, l1)
        return run("prob", self.prob, x, l0)[:, 0]
