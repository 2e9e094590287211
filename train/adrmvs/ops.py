"""Primitive operations with the exact semantics of the Rust kernel (`kernel/src/ops`,
`kernel/src/geometry`).

Every function here is small and pure. Layouts are PyTorch's: batch first, channel first,
`(B, C, H, W)` maps and `(B, C, D, H, W)` volumes. Pixel coordinates are in pixels of the map
they index, integer values at pixel centres (`0..W-1`), as in the kernel's samplers; the
conversion to `grid_sample`'s normalised coordinates (`align_corners=True`) is done here, once.

Conventions (OpenCV, docs/design-notes.md N2, N7): camera frame x right, y down, z forward;
extrinsics world->camera `X_c = R X_w + t` as 4x4 `T`; the ray of pixel (x, y) is
`((x - cx) / fx, (y - cy) / fy, 1)`.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from .config import IMAGE_STD_EPS

#: Smallest projected depth p_z that still counts as in front of the source camera.
MIN_PROJECTED_DEPTH = 1e-6
#: GoMVS depth-to-normal determinant threshold.
NORMAL_DET_THRESHOLD = 1e-5
#: Kernel's scale-free degeneracy rule: det M'' > ratio * M''00 M''11 M''22 (sheared moments).
NORMAL_DEGENERATE_RATIO = 1e-4
#: Depth-to-normal taps: 5x5 offsets -4, -2, 0, 2, 4 (dilation 2).
NORMAL_TAPS = (-4, -2, 0, 2, 4)
#: GCA / NCA ratio denominator guard.
RATIO_DEN_EPS = 1e-8


# ---------------------------------------------------------------------------------------------
# Images and priors


def normalize_image(img: torch.Tensor) -> torch.Tensor:
    """Per-image, per-channel standardisation (A16): `(x - mean) / (std + 1e-8)`, population
    std (numpy's `np.std`, as REDNet's `center_image`). `img` is `(B, 3, H, W)` in any scale
    (the loader gives RGB in [0, 1])."""
    mean = img.mean(dim=(2, 3), keepdim=True)
    std = img.std(dim=(2, 3), keepdim=True, unbiased=False)
    return (img - mean) / (std + IMAGE_STD_EPS)


def scale_mono_depth(r, r_min, r_max, d_min, d_max, inverse: bool = True,
                     offset: bool = False):
    """A5: scale the relative mono depth `r` to `[d_min, d_max]` with the image's `r_min`,
    `r_max` (tensors broadcastable to `r`). `inverse=True` (DepthAnythingV2, larger = nearer):
    `d_min + (d_max - d_min) (r_max - r) / (r_max - r_min)`; depth-like: `(r - r_min)`.
    `offset=True` leaves out the `d_min +` (the depth offset the network carries)."""
    span = torch.as_tensor(r_max - r_min, dtype=r.dtype).clamp_min(1e-12)
    frac = (r_max - r) / span if inverse else (r - r_min) / span
    off = (d_max - d_min) * frac
    return off if offset else d_min + off


def unit_normals(n: torch.Tensor) -> torch.Tensor:
    """`n / |n|` over the channel axis of `(B, 3, H, W)`; a zero vector stays zero."""
    norm = torch.sqrt((n * n).sum(dim=1, keepdim=True))
    return torch.where(norm > 0, n / norm.clamp_min(1e-30), torch.zeros_like(n))


def subsample2(x: torch.Tensor) -> torch.Tensor:
    """Nearest x0.5 (kernel `resize` nearest: src = 2 dst): keeps every even pixel. This is the
    corner-aligned half resolution (half pixel i sits on full pixel 2i)."""
    return x[..., ::2, ::2]


def scale_intrinsics(k: torch.Tensor, factor: float) -> torch.Tensor:
    """Corner-aligned K scaling: fx, fy, cx, cy all times `factor` (docs/design-notes.md N1)."""
    k = k.clone()
    k[..., :2, :] = k[..., :2, :] * factor
    return k


def upsample_bilinear2(x: torch.Tensor) -> torch.Tensor:
    """Bilinear x2 with `align_corners=False` (kernel `resize` bilinear, HalfPixel)."""
    return F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)


def upsample_nearest2(x: torch.Tensor) -> torch.Tensor:
    """Nearest x2 (kernel `resize` nearest: src = floor(dst / 2))."""
    return F.interpolate(x, scale_factor=2, mode="nearest")


# ---------------------------------------------------------------------------------------------
# Sampling


def _norm_coord(c: torch.Tensor, size: int) -> torch.Tensor:
    # align_corners=True: pixel 0 -> -1, pixel size-1 -> +1. Size-1 axes: every coordinate 0.
    if size <= 1:
        return torch.zeros_like(c)
    return c / ((size - 1) / 2.0) - 1.0


def bilinear_sample(x: torch.Tensor, px: torch.Tensor, py: torch.Tensor) -> torch.Tensor:
    """Bilinear sampling of `x` `(B, C, H, W)` at pixel coordinates `px`, `py` `(B, *S)` with
    zeros padding (kernel `sample::bilinear`). Returns `(B, C, *S)`. Non-finite coordinates
    sample 0."""
    b, c, h, w = x.shape
    shape = px.shape[1:]
    bad = ~(torch.isfinite(px) & torch.isfinite(py))
    px = torch.where(bad, torch.full_like(px, -1e4), px)
    py = torch.where(bad, torch.full_like(py, -1e4), py)
    grid = torch.stack((_norm_coord(px, w), _norm_coord(py, h)), dim=-1).reshape(b, 1, -1, 2)
    out = F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    return out.reshape(b, c, *shape)


def trilinear_sample(
    vol: torch.Tensor, px: torch.Tensor, py: torch.Tensor, pt: torch.Tensor
) -> torch.Tensor:
    """Trilinear sampling of `vol` `(B, C, D, H, W)` at `(x, y, t)` in voxel coordinates
    `(B, *S)`, zeros padding (kernel `sample::trilinear`). Returns `(B, C, *S)`."""
    b, c, d, h, w = vol.shape
    shape = px.shape[1:]
    bad = ~(torch.isfinite(px) & torch.isfinite(py) & torch.isfinite(pt))
    fill = torch.full_like(px, -1e4)
    px, py, pt = (torch.where(bad, fill, v) for v in (px, py, pt))
    grid = torch.stack((_norm_coord(px, w), _norm_coord(py, h), _norm_coord(pt, d)), dim=-1)
    return grid_sample_3d_threaded(vol, grid.reshape(b, -1, 3)).reshape(b, c, *shape)


def grid_sample_3d_threaded(vol: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """`grid_sample` (trilinear, zeros padding, `align_corners=True`) of `vol` `(B, C, D, H, W)`
    at the normalised points `grid` `(B, N, 3)`; returns `(B, C, N)`, the same values.

    PyTorch's CPU 3-D sampler parallelises over the batch only, so with one sample per step
    it ran on one thread and took about 70 % of a training step. The points are split into
    one chunk per thread, each a batch item over the same volume (expanded: a view for one
    sample); a point count the threads do not divide runs as one chunk."""
    b, c = vol.shape[:2]
    n = grid.shape[1]
    # The split serves the CPU sampler only; a GPU's runs over every point at once.
    threads = torch.get_num_threads() if vol.device.type == "cpu" else 1
    parts = max(1, min(threads, n))
    if n % parts:
        parts = 1
    v = vol.unsqueeze(1).expand(b, parts, *vol.shape[1:]).reshape(b * parts, *vol.shape[1:])
    out = F.grid_sample(v, grid.reshape(b * parts, 1, 1, n // parts, 3), mode="bilinear",
                        padding_mode="zeros", align_corners=True)
    return out.reshape(b, parts, c, n // parts).transpose(1, 2).reshape(b, c, n)


def interp_linear(v: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """1-D linear interpolation of `v` `(n,)` at fractional positions `t` with zero outside
    (kernel `interp`): taps outside `0..n` contribute 0; non-finite `t` gives 0."""
    n = v.shape[0]
    t = torch.where(torch.isfinite(t), t, torch.full_like(t, -10.0 - n))
    i0 = torch.floor(t)
    w = t - i0
    i0 = i0.long()
    out = torch.zeros_like(t, dtype=v.dtype)
    for off, wt in ((0, 1.0 - w), (1, w)):
        idx = i0 + off
        ok = (idx >= 0) & (idx < n)
        out = out + torch.where(ok, wt * v[idx.clamp(0, n - 1)], torch.zeros_like(out))
    return out


# ---------------------------------------------------------------------------------------------
# Homography


def pair_homography(k_ref, t_ref, k_src, t_src):
    """GoMVS `homo_warping` precompute (docs/design-notes.md N2), in float64, returned as float32:
    `Rot = K_s R_s R_r^-1 K_r^-1` `(B, 3, 3)`, `Trans = K_s (t_s - R_s R_r^-1 t_r)` `(B, 3)`."""
    k_ref, t_ref, k_src, t_src = (m.double() for m in (k_ref, t_ref, k_src, t_src))
    r_r, tr = t_ref[:, :3, :3], t_ref[:, :3, 3]
    r_s, ts = t_src[:, :3, :3], t_src[:, :3, 3]
    rel = r_s @ torch.linalg.inv(r_r)
    rot = k_src @ rel @ torch.linalg.inv(k_ref)
    trans = (k_src @ (ts - (rel @ tr.unsqueeze(-1)).squeeze(-1)).unsqueeze(-1)).squeeze(-1)
    return rot.float(), trans.float()


def homography_map(rot, trans, depth):
    """Source pixel coordinates of every reference pixel at every hypothesis.

    `depth` is `(B, D, H, W)`; returns `u, v` `(B, D, H, W)` with NaN where the point is
    behind the source camera (`p_z < 1e-6`, NaN included) or not finite: those sample 0."""
    b, d, h, w = depth.shape
    dev = depth.device
    ys, xs = torch.meshgrid(
        torch.arange(h, dtype=torch.float32, device=dev),
        torch.arange(w, dtype=torch.float32, device=dev),
        indexing="ij",
    )
    pix = torch.stack((xs, ys, torch.ones_like(xs)), dim=0).reshape(3, -1)  # (3, HW)
    rotated = rot @ pix  # (B, 3, HW)
    p = rotated.unsqueeze(1) * depth.reshape(b, d, 1, h * w) + trans.reshape(b, 1, 3, 1)
    pz = p[:, :, 2]
    valid = pz >= MIN_PROJECTED_DEPTH  # False for NaN too
    u = p[:, :, 0] / pz
    v = p[:, :, 1] / pz
    valid = valid & torch.isfinite(u) & torch.isfinite(v)
    nan = torch.full_like(u, float("nan"))
    u = torch.where(valid, u, nan).reshape(b, d, h, w)
    v = torch.where(valid, v, nan).reshape(b, d, h, w)
    return u, v


def warp_features(src_feat, rot, trans, depth):
    """Homography warp of `src_feat` `(B, C, H, W)` to the reference at hypotheses `depth`
    `(B, D, H, W)`: bilinear, zeros padding. Returns `(B, C, D, H, W)`."""
    u, v = homography_map(rot, trans, depth)
    return bilinear_sample(src_feat, u, v)


# ---------------------------------------------------------------------------------------------
# Depth to normal


@torch.no_grad()
def depth_to_normal(depth: torch.Tensor, k: torch.Tensor, toward_camera: bool = True):
    """GoMVS / GeoNet least-squares depth-to-normal (docs/design-notes.md N6), computed in float64
    with the kernel's formulation (`kernel/src/geometry/normal.rs`): centroid-sheared moments,
    `det >= 1e-5` and the scale-free rule `det > 1e-4 M''00 M''11 M''22` to solve, else the
    identity fallback `n = A^T 1`; unit length; oriented by the centre ray (toward the camera,
    `n . r < 0`, the Omnidata convention, A12, unless `toward_camera=False`).

    `depth` `(B, H, W)`, `k` `(B, 3, 3)` at the depth map's resolution. Taps outside the map
    and zero depths add nothing. A pixel with no usable point, or with a non-finite depth in
    its window, gets `(0, 0, 0)`. Returns float32 `(B, 3, H, W)`; no gradient."""
    d = depth.double()
    b, h, w = d.shape
    fx = k[:, 0, 0].double().view(b, 1, 1)
    fy = k[:, 1, 1].double().view(b, 1, 1)
    cx = k[:, 0, 2].double().view(b, 1, 1)
    cy = k[:, 1, 2].double().view(b, 1, 1)
    pad = 4
    finite = torch.isfinite(d)
    dz = torch.where(finite, d, torch.zeros_like(d))
    dp = F.pad(dz, (pad, pad, pad, pad))
    badp = F.pad((~finite).double(), (pad, pad, pad, pad))
    taps = []
    any_bad = torch.zeros_like(d)
    for oy in NORMAL_TAPS:
        for ox in NORMAL_TAPS:
            dd = dp[:, pad + oy : pad + oy + h, pad + ox : pad + ox + w]
            any_bad = any_bad + badp[:, pad + oy : pad + oy + h, pad + ox : pad + ox + w]
            taps.append((ox, oy, dd))
    ys, xs = torch.meshgrid(
        torch.arange(h, dtype=torch.float64, device=d.device),
        torch.arange(w, dtype=torch.float64, device=d.device),
        indexing="ij",
    )
    a = (xs - cx) / fx  # centre ray
    bb = (ys - cy) / fy
    sx = sum(dd * (ox / fx) for ox, _, dd in taps)
    sy = sum(dd * (oy / fy) for _, oy, dd in taps)
    sz = sum(dd for _, _, dd in taps)
    fallback = torch.stack((sx + a * sz, sy + bb * sz, sz), dim=1)
    ok_sz = (sz != 0) & torch.isfinite(sz)
    alpha = torch.where(ok_sz, sx / torch.where(ok_sz, sz, torch.ones_like(sz)), 0 * sz)
    beta = torch.where(ok_sz, sy / torch.where(ok_sz, sz, torch.ones_like(sz)), 0 * sz)
    mxx = mxy = mxz = myy = myz = mzz = tx = ty = 0
    for ox, oy, dd in taps:
        px = dd * (ox / fx - alpha)
        py = dd * (oy / fy - beta)
        mxx = mxx + px * px
        mxy = mxy + px * py
        mxz = mxz + px * dd
        myy = myy + py * py
        myz = myz + py * dd
        mzz = mzz + dd * dd
        tx = tx + px
        ty = ty + py
    c00 = myy * mzz - myz * myz
    c01 = mxz * myz - mxy * mzz
    c02 = mxy * myz - mxz * myy
    c11 = mxx * mzz - mxz * mxz
    c12 = mxy * mxz - mxx * myz
    c22 = mxx * myy - mxy * mxy
    det = mxx * c00 + mxy * c01 + mxz * c02
    solve = (det >= NORMAL_DET_THRESHOLD) & (det > NORMAL_DEGENERATE_RATIO * (mxx * myy * mzz))
    safe = torch.where(solve, det, torch.ones_like(det))
    qx = (c00 * tx + c01 * ty + c02 * sz) / safe
    qy = (c01 * tx + c11 * ty + c12 * sz) / safe
    qz = (c02 * tx + c12 * ty + c22 * sz) / safe
    solved = torch.stack((qx, qy, qz - (a + alpha) * qx - (bb + beta) * qy), dim=1)
    n = torch.where(solve.unsqueeze(1), solved, fallback)
    norm2 = (n * n).sum(dim=1, keepdim=True)
    good = torch.isfinite(norm2) & (norm2 > 0) & (any_bad == 0).unsqueeze(1)
    unit = n / torch.sqrt(torch.where(good, norm2, torch.ones_like(norm2)))
    good = good & torch.isfinite(unit).all(dim=1, keepdim=True)
    away = (unit[:, 0] * a + unit[:, 1] * bb + unit[:, 2]) > 0
    sign = torch.where(away == toward_camera, -1.0, 1.0).to(unit.dtype).unsqueeze(1)
    out = torch.where(good, sign * unit, torch.zeros_like(unit))
    return out.float()


def pixel_rays(h: int, w: int, k: torch.Tensor, device=None):
    """Rays `((x - cx) / fx, (y - cy) / fy, 1)` of integer pixels, `(B, 3, H, W)`."""
    b = k.shape[0]
    ys, xs = torch.meshgrid(
        torch.arange(h, dtype=torch.float32, device=device),
        torch.arange(w, dtype=torch.float32, device=device),
        indexing="ij",
    )
    fx, fy = k[:, 0, 0].view(b, 1, 1), k[:, 1, 1].view(b, 1, 1)
    cx, cy = k[:, 0, 2].view(b, 1, 1), k[:, 1, 2].view(b, 1, 1)
    return torch.stack(((xs - cx) / fx, (ys - cy) / fy, torch.ones(b, h, w, device=device)), 1)


# ---------------------------------------------------------------------------------------------
# Attention, depth read-out


def channel_attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor):
    """Per-pixel C x C channel attention (A1, kernel `attention`): for each pixel,
    `A = softmax_row(q k^T / sqrt(C))`, `shared = A v`, `f_dif = v - shared`. Inputs
    `(B, C, H, W)`; returns `(f_dif, shared)`."""
    c = q.shape[1]
    logits = q.unsqueeze(2) * k.unsqueeze(1) / math.sqrt(c)  # (B, C_i, C_j, H, W)
    att = torch.softmax(logits, dim=2)
    shared = (att * v.unsqueeze(1)).sum(dim=2)
    return v - shared, shared


def softmax_depth(logits: torch.Tensor) -> torch.Tensor:
    """Softmax over the depth axis of `(B, D, H, W)`."""
    return torch.softmax(logits, dim=1)


def depth_regression(prob: torch.Tensor, hyp: torch.Tensor) -> torch.Tensor:
    """`sum_l d_l P(l)` (A13); `(B, D, H, W)` -> `(B, H, W)`."""
    return (prob * hyp).sum(dim=1)


def confidence_max(prob: torch.Tensor) -> torch.Tensor:
    """Maximum probability over depth (GoMVS), `(B, H, W)`."""
    return prob.max(dim=1).values


def confidence_sum4(prob: torch.Tensor) -> torch.Tensor:
    """CasMVSNet confidence: with `t = sum_l l P(l)`, `idx = clamp(floor(t), 0, D-1)`, the sum
    of P over `[idx-1, idx+2]` within `[0, D-1]` (kernel `Confidence::Sum4`)."""
    d = prob.shape[1]
    lidx = torch.arange(d, dtype=prob.dtype, device=prob.device).view(1, d, 1, 1)
    t = (prob * lidx).sum(dim=1, keepdim=True)
    idx = torch.floor(t).clamp(0, d - 1)
    mask = (lidx >= idx - 1) & (lidx <= idx + 2)
    return (prob * mask).sum(dim=1)


def uniform_hypotheses(start: torch.Tensor, step: torch.Tensor, d: int) -> torch.Tensor:
    """`start + l * step`, `l = 0..d-1`: `(B, H, W)` x2 -> `(B, D, H, W)`."""
    l = torch.arange(d, dtype=start.dtype, device=start.device).view(1, d, 1, 1)
    return start.unsqueeze(1) + l * step.unsqueeze(1)


def pixel_shuffle_3d(x: torch.Tensor, r: int = 2) -> torch.Tensor:
    """Per-depth-slice pixel shuffle `(B, C r^2, D, H, W) -> (B, C, D, H r, W r)`: channel
    `o r^2 + a r + b` goes to pixel `(r i + a, r j + b)` (kernel `shuffle`)."""
    b, c4, d, h, w = x.shape
    c = c4 // (r * r)
    y = x.permute(0, 2, 1, 3, 4).reshape(b * d, c4, h, w)
    y = F.pixel_shuffle(y, r)
    return y.reshape(b, d, c, h * r, w * r).permute(0, 2, 1, 3, 4)
