"""Primitive ops against hand-made cases and naive float64 loops."""

import math

import numpy as np
import pytest
import torch

from adrmvs import ops
from adrmvs.nca import Level, NCAGather


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return torch.tensor([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=torch.float64)


def test_homography_maps_a_known_world_point():
    k_r = torch.tensor([[100.0, 0, 31.5], [0, 110.0, 15.5], [0, 0, 1]])
    k_s = torch.tensor([[90.0, 0, 30.0], [0, 95.0, 17.0], [0, 0, 1]])
    t_r = torch.eye(4, dtype=torch.float64)
    t_r[:3, :3] = rot_x(0.05)
    t_r[:3, 3] = torch.tensor([1.0, -2.0, 3.0])
    t_s = torch.eye(4, dtype=torch.float64)
    t_s[:3, :3] = rot_x(-0.03)
    t_s[:3, 3] = torch.tensor([-4.0, 0.5, 2.0])
    x, y, d = 12.0, 7.0, 57.0
    # oracle: back-project the reference pixel at depth d, go to world, project into source
    xc = d * np.linalg.inv(k_r.double().numpy()) @ np.array([x, y, 1.0])
    xw = np.linalg.inv(t_r.numpy()) @ np.append(xc, 1.0)
    ps = k_s.double().numpy() @ (t_s.numpy() @ xw)[:3]
    want = ps[:2] / ps[2]
    rot, trans = ops.pair_homography(k_r[None], t_r[None], k_s[None], t_s[None])
    depth = torch.full((1, 1, 16, 32), d)
    u, v = ops.homography_map(rot, trans, depth)
    assert abs(float(u[0, 0, 7, 12]) - want[0]) < 1e-3
    assert abs(float(v[0, 0, 7, 12]) - want[1]) < 1e-3


def test_homography_behind_camera_samples_zero():
    k = torch.tensor([[50.0, 0, 8], [0, 50.0, 8], [0, 0, 1]])[None]
    t = torch.eye(4, dtype=torch.float64)[None]
    rot, trans = ops.pair_homography(k, t, k, t)
    depth = torch.tensor([2.0, -1.0, 0.0]).view(1, 3, 1, 1).expand(1, 3, 17, 17).contiguous()
    u, v = ops.homography_map(rot, trans, depth)
    assert torch.isfinite(u[0, 0]).all() and torch.isnan(u[0, 1]).all() and torch.isnan(u[0, 2]).all()
    feat = torch.rand(1, 2, 17, 17) + 1.0
    w = ops.warp_features(feat, rot, trans, depth)
    assert torch.allclose(w[:, :, 0], feat, atol=1e-5)  # identity pair at a valid depth
    assert (w[:, :, 1:] == 0).all()


def test_interp_linear_zero_outside():
    v = torch.tensor([1.0, 2.0, 4.0])
    t = torch.tensor([0.0, 0.5, 1.25, 2.0, -0.5, 2.5, -1.0, 3.0, -7.0, float("nan"), float("inf")])
    got = ops.interp_linear(v, t)
    want = torch.tensor([1.0, 1.5, 2.5, 4.0, 0.5, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert torch.allclose(got, want)


def test_bilinear_and_trilinear_sampling_match_manual_taps():
    g = torch.Generator().manual_seed(1)
    x = torch.rand(1, 2, 4, 5, generator=g)
    px = torch.tensor([[0.0, 1.25, 4.0, -0.5, 4.5, 2.5, 6.0]])
    py = torch.tensor([[0.0, 2.5, 3.0, 1.0, 0.0, -0.25, 1.0]])
    got = ops.bilinear_sample(x, px, py)[0]
    for i in range(px.shape[1]):
        want = torch.zeros(2)
        x0, y0 = math.floor(px[0, i]), math.floor(py[0, i])
        fx, fy = float(px[0, i]) - x0, float(py[0, i]) - y0
        for dy, wy in ((0, 1 - fy), (1, fy)):
            for dx, wx in ((0, 1 - fx), (1, fx)):
                yy, xx = y0 + dy, x0 + dx
                if 0 <= yy < 4 and 0 <= xx < 5:
                    want += wy * wx * x[0, :, yy, xx]
        assert torch.allclose(got[:, i], want, atol=1e-6), i
    # trilinear at integer (x, y) is the 1-D depth interpolation with zero outside
    vol = torch.rand(1, 1, 6, 3, 4, generator=g)
    t = torch.tensor([[-0.5, 0.0, 2.3, 5.0, 5.6, 9.0]])
    got = ops.trilinear_sample(vol, torch.full_like(t, 2.0), torch.full_like(t, 1.0), t)[0, 0]
    assert torch.allclose(got, ops.interp_linear(vol[0, 0, :, 1, 2], t[0]), atol=1e-6)


@pytest.mark.parametrize("threads,b,n", [(1, 1, 12), (2, 1, 12), (3, 2, 12), (4, 1, 10)])
def test_threaded_3d_grid_sample_equals_grid_sample(threads, b, n):
    """Values and every gradient of the chunked sampler equal plain grid_sample, for thread
    counts that divide the point count and one that does not (the unchunked fallback)."""
    g = torch.Generator().manual_seed(3)
    vol = torch.randn(b, 2, 5, 4, 6, generator=g, dtype=torch.float64, requires_grad=True)
    grid = (torch.rand(b, n, 3, generator=g, dtype=torch.float64) * 2.4 - 1.2).requires_grad_()
    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        got = ops.grid_sample_3d_threaded(vol, grid)
    finally:
        torch.set_num_threads(old)
    want = torch.nn.functional.grid_sample(vol, grid.view(b, 1, 1, n, 3), mode="bilinear",
                                           padding_mode="zeros", align_corners=True)
    want = want.view(b, 2, n)
    assert torch.allclose(got, want, atol=1e-12)
    up = torch.randn(b, 2, n, generator=g, dtype=torch.float64)
    g_got = torch.autograd.grad((got * up).sum(), (vol, grid))
    g_want = torch.autograd.grad((want * up).sum(), (vol, grid))
    for a, e in zip(g_got, g_want):
        assert torch.allclose(a, e, atol=1e-12)


def plane_depth(h, w, k, n, c):
    """Depth of the plane n . X = c seen through K (n camera-frame)."""
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float64),
                            torch.arange(w, dtype=torch.float64), indexing="ij")
    rx = (xs - k[0, 2]) / k[0, 0]
    ry = (ys - k[1, 2]) / k[1, 1]
    return c / (n[0] * rx + n[1] * ry + n[2])


def test_depth_to_normal_of_a_plane():
    k = torch.tensor([[80.0, 0, 12.0], [0, 70.0, 9.0], [0, 0, 1]], dtype=torch.float64)
    n = torch.tensor([0.3, -0.2, 1.0], dtype=torch.float64)
    n = n / n.norm()
    d = plane_depth(19, 23, k, n, 40.0)
    got = ops.depth_to_normal(d[None].float(), k[None].float(), toward_camera=True)[0]
    want = -n.float()  # facing the camera (n . ray < 0)
    err = (got - want.view(3, 1, 1)).abs().max()
    assert err < 1e-4
    away = ops.depth_to_normal(d[None].float(), k[None].float(), toward_camera=False)[0]
    assert torch.allclose(away, -got)


def naive_normal(depth, k, x, y):
    """GoMVS depth2normal, literal f64 loop (M = A^T A, identity fallback)."""
    h, w = depth.shape
    pts = []
    for oy in (-4, -2, 0, 2, 4):
        for ox in (-4, -2, 0, 2, 4):
            yy, xx = y + oy, x + ox
            if 0 <= yy < h and 0 <= xx < w:
                dd = float(depth[yy, xx])
                pts.append([dd * (xx - k[0, 2]) / k[0, 0], dd * (yy - k[1, 2]) / k[1, 1], dd])
    a = np.array(pts)
    m = a.T @ a
    rhs = a.T @ np.ones(len(pts))
    n = np.linalg.solve(m, rhs) if np.linalg.det(m) >= 1e-5 else rhs
    n = n / np.linalg.norm(n)
    ray = np.array([(x - k[0, 2]) / k[0, 0], (y - k[1, 2]) / k[1, 1], 1.0])
    return -n if n @ ray > 0 else n


def test_depth_to_normal_matches_naive_gomvs_loop_and_degenerate_cases():
    rng = np.random.default_rng(3)
    k = np.array([[60.0, 0, 7.0], [0, 65.0, 6.0], [0, 0, 1]])
    depth = 30.0 + rng.uniform(-1, 1, (13, 15))
    got = ops.depth_to_normal(torch.tensor(depth)[None], torch.tensor(k)[None])[0].double()
    for y in range(13):
        for x in range(15):
            want = naive_normal(depth, k, x, y)
            assert np.abs(got[:, y, x].numpy() - want).max() < 1e-5, (x, y)
    # no usable neighbour: zero normal; a single valid pixel is degenerate (fallback = ray)
    z = torch.zeros(1, 9, 9)
    assert (ops.depth_to_normal(z, torch.tensor(k)[None].float()) == 0).all()
    z[0, 4, 4] = 10.0
    one = ops.depth_to_normal(z, torch.tensor(k)[None].float())[0]
    ray = torch.tensor([(4 - 7.0) / 60, (4 - 6.0) / 65, 1.0])
    assert torch.allclose(one[:, 4, 4], -ray / ray.norm(), atol=1e-6)
    assert (one[:, 0, 1] == 0).all()  # (1, 0): (4, 4) is 3 columns away, not a tap
    ray44 = ray  # (0, 0) sees only the point of (4, 4) (offset +4, +4): fallback n = that point
    assert torch.allclose(one[:, 0, 0], -ray44 / ray44.norm(), atol=1e-6)
    z[0, 4, 4] = float("nan")
    assert (ops.depth_to_normal(z, torch.tensor(k)[None].float()) == 0).all()


def test_channel_attention_matches_naive_loop():
    g = torch.Generator().manual_seed(5)
    q, k, v = (torch.randn(2, 5, 3, 4, generator=g, dtype=torch.float64) for _ in range(3))
    f_dif, shared = ops.channel_attention(q, k, v)
    for b in range(2):
        for y in range(3):
            for x in range(4):
                qs, ks, vs = q[b, :, y, x], k[b, :, y, x], v[b, :, y, x]
                for i in range(5):
                    logits = [qs[i] * ks[j] / math.sqrt(5) for j in range(5)]
                    m = max(logits)
                    e = [math.exp(l - m) for l in logits]
                    sh = sum(e[j] * vs[j] for j in range(5)) / sum(e)
                    assert abs(float(shared[b, i, y, x]) - sh) < 1e-12
                    assert abs(float(f_dif[b, i, y, x]) - (vs[i] - sh)) < 1e-12


def test_pixel_shuffle_3d_index_map_and_confidence_sum4():
    x = torch.arange(2 * 4 * 3 * 2 * 2, dtype=torch.float32).view(1, 8, 3, 2, 2)
    y = ops.pixel_shuffle_3d(x, 2)
    for o in range(2):
        for a in range(2):
            for b in range(2):
                for dd in range(3):
                    for i in range(2):
                        for j in range(2):
                            assert y[0, o, dd, 2 * i + a, 2 * j + b] == x[0, o * 4 + a * 2 + b, dd, i, j]
    p = torch.softmax(torch.randn(1, 7, 2, 3, generator=torch.Generator().manual_seed(2)), 1)
    got = ops.confidence_sum4(p)
    for i in range(2):
        for j in range(3):
            t = sum(l * float(p[0, l, i, j]) for l in range(7))
            idx = min(max(math.floor(t), 0), 6)
            want = sum(float(p[0, l, i, j]) for l in range(max(idx - 1, 0), min(idx + 2, 6) + 1))
            assert abs(float(got[0, i, j]) - want) < 1e-6


def test_gca_gather_matches_naive_loop():
    """NCA with zero offsets and GCA: replicate-clamped 3x3, neighbour-normal ratio, 1-D
    interpolation along the neighbour's own hypotheses (docs/design-notes.md N4). Aerial
    magnitudes: hypotheses ~510 m above a 500 m base, steps of 20-30 cm; the float64 loop uses
    the literal `rho d - s_k`, the layer its offset form (nca.py step 5). The focal length
    keeps the plane-induced shifts within a few steps, so most samples are inside the list."""
    g = torch.Generator().manual_seed(7)
    b, c, d, h, w = 1, 2, 5, 6, 8
    base = 500.0
    x = torch.rand(b, c, d, h, w, generator=g)
    start = 10 + 0.1 * torch.rand(b, h, w, generator=g)  # offsets from `base`
    step = 0.2 + 0.1 * torch.rand(b, h, w, generator=g)
    normal = ops.unit_normals(torch.randn(b, 3, h, w, generator=g) * 0.2
                              + torch.tensor([0, 0, -1.0]).view(1, 3, 1, 1))
    k = torch.tensor([[[200.0, 0, 3.5], [0, 220.0, 2.5], [0, 0, 1]]])
    feat = torch.rand(b, 4, h, w, generator=g)
    lv = Level(start, step, normal, feat, k, torch.tensor([base]))
    inside = total = 0
    for stride in (1, 2):
        gca = NCAGather(stride, "gca")(x, lv)
        nca = NCAGather(stride, "nca")
        with torch.no_grad():
            out_nca = nca(x, lv)
        ho, wo = h // stride, w // stride
        for i in range(ho):
            for j in range(wo):
                yc, xc = stride * i, stride * j
                rc = torch.tensor([(xc - 3.5) / 200, (yc - 2.5) / 220, 1.0], dtype=torch.float64)
                fc = feat[0, :, yc, xc]
                for kk in range(9):
                    yy = min(max(yc + kk // 3 - 1, 0), h - 1)
                    xx = min(max(xc + kk % 3 - 1, 0), w - 1)
                    nk = normal[0, :, yy, xx]
                    rk = torch.tensor([(xx - 3.5) / 200, (yy - 2.5) / 220, 1.0],
                                      dtype=torch.float64)
                    rho = float(nk.double() @ rc) / float(nk.double() @ rk)
                    fk = feat[0, :, yy, xx]
                    omega = 0.5 * (1 + float(fc @ fk) / float(fc.norm() * fk.norm()))
                    for l in range(d):
                        q = rho * (base + float(start[0, yc, xc]) + l * float(step[0, yc, xc]))
                        t = (q - base - float(start[0, yy, xx])) / float(step[0, yy, xx])
                        inside += 0 <= t <= d - 1
                        total += 1
                        for ch in range(c):
                            want = float(ops.interp_linear(x[0, ch, :, yy, xx], torch.tensor([t]))[0])
                            assert abs(float(gca[0, ch * 9 + kk, l, i, j]) - want) < 2e-5
                            assert abs(float(out_nca[0, ch * 9 + kk, l, i, j]) - omega * want) < 2e-5
    assert inside > total // 2, (inside, total)


def test_image_normalisation_and_mono_scaling():
    img = torch.tensor([[0.0, 1.0], [2.0, 5.0]]).view(1, 1, 2, 2).repeat(1, 3, 1, 1)
    img[:, 1] *= 10
    out = ops.normalize_image(img)
    for c in range(3):
        x = img[0, c].flatten().double()
        want = (x - x.mean()) / (x.std(unbiased=False) + 1e-8)
        assert torch.allclose(out[0, c].flatten().double(), want, atol=1e-6)
    r = torch.tensor([0.5, 1.0, 2.0])  # inverse-like: the largest r is the nearest
    d = ops.scale_mono_depth(r, 0.5, 2.0, 100.0, 200.0, inverse=True)
    assert torch.allclose(d, torch.tensor([200.0, 200.0 - 100.0 / 3.0, 100.0]))
    d = ops.scale_mono_depth(r, 0.5, 2.0, 100.0, 200.0, inverse=False)
    assert torch.allclose(d, torch.tensor([100.0, 100.0 + 100.0 / 3.0, 200.0]))
    n = torch.tensor([[3.0, 0.0], [0.0, 0.0], [4.0, 0.0]]).view(1, 3, 1, 2)
    u = ops.unit_normals(n)
    assert torch.allclose(u[0, :, 0, 0], torch.tensor([0.6, 0.0, 0.8])) and (u[0, :, 0, 1] == 0).all()
