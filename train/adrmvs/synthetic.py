"""A tiny in-memory synthetic sample (a textured tilted plane seen by nadir cameras) for tests
and shape checks; no files. Real data comes from `adr-mvs synth` via `data.py`."""

from __future__ import annotations

import math

import torch


def plane_sample(b=1, views=3, h=32, w=64, seed=0, altitude=550.0, f_full=None):
    g = torch.Generator().manual_seed(seed)
    f_full = f_full if f_full is not None else float(w) * 1.5
    k = torch.tensor([[f_full, 0.0, (w - 1) / 2.0], [0.0, f_full, (h - 1) / 2.0], [0, 0, 1.0]])
    ks, exts = [], []
    base = 0.25 * altitude * w / f_full
    for i in range(views):
        e = torch.eye(4)
        # nadir camera: world z up, camera looks down: R maps world (x, y, z) -> (x, -y, -z)
        e[:3, :3] = torch.tensor([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
        c = torch.tensor([i * base, 0.0, altitude])
        e[:3, 3] = -(e[:3, :3] @ c)
        ks.append(k)
        exts.append(e)
    intr = torch.stack(ks).unsqueeze(0).repeat(b, 1, 1, 1)
    ext = torch.stack(exts).unsqueeze(0).repeat(b, 1, 1, 1)
    # depth of a tilted plane z_world = 0.05 x_world for the reference camera
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32),
                            torch.arange(w, dtype=torch.float32), indexing="ij")
    rx = (xs - k[0, 2]) / f_full
    depth = altitude / (1.0 + 0.05 * rx)
    imgs = torch.rand(b, views, 3, h, w, generator=g)
    mono = 1.0 / depth + 1e-5 * torch.randn(b, h, w, generator=g)
    mono_range = torch.stack([mono.amin(dim=(1, 2)), mono.amax(dim=(1, 2))], 1)
    nrm = torch.tensor([0.05, 0.0, -1.0]) / math.sqrt(1 + 0.05 ** 2)
    normal = nrm.view(1, 3, 1, 1).repeat(b, 1, h, w)
    return {
        "images": imgs,
        "intrinsics": intr,
        "extrinsics": ext,
        "d_min": torch.full((b,), altitude - 40.0),
        "d_max": torch.full((b,), altitude + 40.0),
        "interval": torch.full((b,), 0.1),
        "mono_depth": mono,
        "mono_range": mono_range,
        "mono_normal": normal,
        "depth_gt": depth.unsqueeze(0).repeat(b, 1, 1),
    }
