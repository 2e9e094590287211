"""Independent float64 oracles for the twin's blocks (DRP, FPN, NDR, view weights and fusion,
one NCA / GCA U-Net layer).

Each test sets every weight (and BatchNorm statistic) of a tiny module to seeded random values,
runs the module in float64 (eval mode, BN from its running statistics), and compares it with
the block's definition (docs/architecture.md sec. 4, the module docstrings) written out here as
plain numpy loops: convolutions as explicit tap sums, samplers as explicit bilinear /
trilinear taps, attention, layer norm, GELU, softplus from their formulas. No module forward
or torch op chain of the twin is reused by the oracles. `_every_param_matters` checks that the
case is not degenerate (no dead ReLU or unused tap hides a weight): every element of every
parameter gets a nonzero gradient, so a dropped term or a flipped sign changes the output.
"""

import math

import numpy as np
import pytest
import torch

from adrmvs import ops
from adrmvs.cost import ViewWeightNet, correlation, fuse
from adrmvs.drp import DRP
from adrmvs.fpn import FeatureNet
from adrmvs.nca import Level, NCAConv
from adrmvs.ndr import NDR

TOL = 1e-9


@pytest.fixture(autouse=True)
def _one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


# ---------------------------------------------------------------------------------------------
# Weights and the non-degeneracy check


def _randomize(module: torch.nn.Module, seed: int, scale: float = 0.4,
               calibrate=None) -> torch.nn.Module:
    """Seeded random weights everywhere; BN gets gamma in [0.5, 1.5], beta in [0.1, 0.6],
    running mean ~ N(0, 0.1^2), running var in [0.5, 1.5]. With `calibrate` (a function
    running the module on the test input) the BN running statistics are instead those of the
    test input (one train-mode pass, cumulative average), so that on these tiny maps every
    ReLU channel is active at most pixels and no weight is hidden behind a dead unit. The
    statistics are plain numbers to the oracle either way. Returns the float64 eval module."""
    g = torch.Generator().manual_seed(seed)
    module = module.double().eval()
    bns = [m for m in module.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    bn_params = {id(p) for m in bns for p in (m.weight, m.bias)}
    with torch.no_grad():
        for p in module.parameters():
            if id(p) not in bn_params:
                p.copy_(torch.randn(p.shape, generator=g, dtype=torch.float64) * scale)
        for m in bns:
            n = m.num_features
            m.weight.copy_(0.5 + torch.rand(n, generator=g, dtype=torch.float64))
            m.bias.copy_(0.1 + 0.5 * torch.rand(n, generator=g, dtype=torch.float64))
            m.running_mean.copy_(0.1 * torch.randn(n, generator=g, dtype=torch.float64))
            m.running_var.copy_(0.5 + torch.rand(n, generator=g, dtype=torch.float64))
        if calibrate is not None:
            for m in bns:
                m.reset_running_stats()
                m.momentum = None
            module.train()
            calibrate(module)
            module.eval()
            for m in bns:
                m.momentum = 0.1
    return module


def _every_param_matters(module, run):
    """Every element of every parameter has a nonzero gradient of a random projection of
    `run()`: the test case exercises all weights."""
    out = run()
    outs = out if isinstance(out, (tuple, list)) else (out,)
    g = torch.Generator().manual_seed(99)
    loss = sum((o * torch.randn(o.shape, generator=g, dtype=o.dtype)).sum() for o in outs)
    names, params = zip(*module.named_parameters())
    grads = torch.autograd.grad(loss, params, allow_unused=True)
    for name, gr in zip(names, grads):
        assert gr is not None, f"{name} unused"
        assert (gr != 0).all(), f"{name}: {int((gr == 0).sum())} elements without effect"


def _np(t):
    return t.detach().double().numpy().copy()


def _close(got, want, tol=TOL):
    got = _np(got) if isinstance(got, torch.Tensor) else np.asarray(got)
    assert got.shape == want.shape, (got.shape, want.shape)
    err = np.abs(got - want).max()
    assert err < tol * max(1.0, np.abs(want).max()), err


# ---------------------------------------------------------------------------------------------
# Reference primitives (numpy float64, from the definitions)


def conv2d_ref(x, w, b=None, stride=1, groups=1):
    """Zero-padded (k // 2) 2-D convolution of `x` (C, H, W) with `w` (O, C / groups, k, k):
    out[o, i, j] = b[o] + sum_{c, ky, kx} w[o, c, ky, kx] x[g(o) C/groups + c, s i + ky - p,
    s j + kx - p]."""
    cin, h, wd = x.shape
    o, cg, k, _ = w.shape
    p = k // 2
    ho = (h + 2 * p - k) // stride + 1
    wo = (wd + 2 * p - k) // stride + 1
    og = o // groups
    out = np.zeros((o, ho, wo))
    for oc in range(o):
        grp = oc // og
        for i in range(ho):
            for j in range(wo):
                acc = 0.0 if b is None else b[oc]
                for ic in range(cg):
                    c = grp * cg + ic
                    for ky in range(k):
                        yy = stride * i + ky - p
                        if not 0 <= yy < h:
                            continue
                        for kx in range(k):
                            xx = stride * j + kx - p
                            if 0 <= xx < wd:
                                acc += w[oc, ic, ky, kx] * x[c, yy, xx]
                out[oc, i, j] = acc
    return out


def bn_ref(x, bn):
    """Eval BatchNorm over axis 0 of `x` (C, ...)."""
    shape = (-1,) + (1,) * (x.ndim - 1)
    m, v = _np(bn.running_mean).reshape(shape), _np(bn.running_var).reshape(shape)
    g, b = _np(bn.weight).reshape(shape), _np(bn.bias).reshape(shape)
    return (x - m) / np.sqrt(v + bn.eps) * g + b


def relu(x):
    return np.maximum(x, 0.0)


def convbn_ref(x, block, relu_on=True):
    """A layers.ConvBn2d: conv (no bias) -> BN -> ReLU."""
    c = block.conv
    y = bn_ref(conv2d_ref(x, _np(c.weight), None, c.stride[0], c.groups), block.bn)
    return relu(y) if relu_on else y


def conv_ref(x, conv):
    """A plain nn.Conv2d (zero padding k // 2)."""
    b = None if conv.bias is None else _np(conv.bias)
    return conv2d_ref(x, _np(conv.weight), b, conv.stride[0], conv.groups)


def gelu(x):
    return 0.5 * x * (1.0 + np.vectorize(math.erf)(x / math.sqrt(2.0)))


def softplus(x):
    return np.log1p(np.exp(x))


def sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def linear_ref(v, lin):
    return _np(lin.weight) @ v + _np(lin.bias)


def bilinear_ref(img, x, y):
    """Bilinear tap sum of `img` (C, H, W) at pixel (x, y), zero outside."""
    c, h, w = img.shape
    x0, y0 = math.floor(x), math.floor(y)
    fx, fy = x - x0, y - y0
    out = np.zeros(c)
    for dy, wy in ((0, 1 - fy), (1, fy)):
        for dx, wx in ((0, 1 - fx), (1, fx)):
            yy, xx = y0 + dy, x0 + dx
            if 0 <= yy < h and 0 <= xx < w:
                out += wy * wx * img[:, yy, xx]
    return out


def trilinear_ref(vol, x, y, t):
    """Trilinear tap sum of `vol` (C, D, H, W) at (x, y, depth t), zero outside."""
    c, d, h, w = vol.shape
    x0, y0, t0 = math.floor(x), math.floor(y), math.floor(t)
    fx, fy, ft = x - x0, y - y0, t - t0
    out = np.zeros(c)
    for dt, wt in ((0, 1 - ft), (1, ft)):
        for dy, wy in ((0, 1 - fy), (1, fy)):
            for dx, wx in ((0, 1 - fx), (1, fx)):
                tt, yy, xx = t0 + dt, y0 + dy, x0 + dx
                if 0 <= tt < d and 0 <= yy < h and 0 <= xx < w:
                    out += wt * wy * wx * vol[:, tt, yy, xx]
    return out


# ---------------------------------------------------------------------------------------------
# 1. DRP


def drp_ref(drp, n_d, n_m, d_min, d_max, interval):
    """MFE, the two DPMs and the range combination, per image and per pixel."""
    mfe = drp.mfe

    def f_mfe(n):
        x = convbn_ref(n, mfe.conv0)
        x = conv_ref(x, mfe.dw)  # depthwise, no bias
        x = convbn_ref(x, mfe.pw)
        return conv_ref(x, mfe.conv2)

    def f_dpm(dpm, qmap, kvmap):
        c, h, w = qmap.shape
        fdif = np.zeros((c, h, w))
        raw = np.zeros((h, w))
        for y in range(h):
            for x in range(w):
                q = linear_ref(qmap[:, y, x], dpm.q)
                k = linear_ref(kvmap[:, y, x], dpm.k)
                v = linear_ref(kvmap[:, y, x], dpm.v)
                f = np.zeros(c)
                for i in range(c):
                    logits = np.array([q[i] * k[j] / math.sqrt(c) for j in range(c)])
                    e = np.exp(logits - logits.max())
                    f[i] = v[i] - (e / e.sum()) @ v
                mu = f.mean()
                var = ((f - mu) ** 2).mean()
                ln = (f - mu) / math.sqrt(var + dpm.norm.eps) * _np(dpm.norm.weight) \
                    + _np(dpm.norm.bias)
                yv = f + linear_ref(gelu(linear_ref(ln, dpm.fc1)), dpm.fc2)
                fdif[:, y, x] = f
                raw[y, x] = linear_ref(yv, dpm.head)[0]
        return fdif, raw

    res = {k: [] for k in ("f_d", "f_m", "dif1", "raw1", "dif2", "raw2", "range")}
    for b in range(n_d.shape[0]):
        f_d, f_m = f_mfe(n_d[b]), f_mfe(n_m[b])
        dif1, r1 = f_dpm(drp.dpm1, f_m, f_d)  # Q = F_m, K = V = F_d
        dif2, r2 = f_dpm(drp.dpm2, f_d, f_m)  # Q = F_d, K = V = F_m
        rng = (softplus(r1) + softplus(r2)) * (d_max[b] - d_min[b]) + 1e-3 * interval[b]
        for key, val in zip(res, (f_d, f_m, dif1, r1, dif2, r2, rng)):
            res[key].append(val)
    return {k: np.stack(v) for k, v in res.items()}


def test_drp_matches_float64_definition():
    """DRP (A1-A4, A15): MFE (ConvBnReLU, depthwise 3x3, ConvBnReLU 1x1, conv 3x3 + bias) on
    N_d and N_m, DPM1 (Q = F_m, K = V = F_d) and DPM2 (roles swapped) with per-pixel q/k/v,
    C x C softmax attention f_dif = v - A v, LN, GELU MLP residual and head, then
    R = (softplus(r1) + softplus(r2)) (d_max - d_min) + 1e-3 interval, per batch item. Also
    the named intermediates the kernel's goldens use (f_d, f_m, f_dif, raw)."""
    c, h, w = 3, 3, 4
    drp = _randomize(DRP(c, 0.1), seed=11, scale=0.5)
    g = torch.Generator().manual_seed(12)
    n_d = torch.randn(2, 3, h, w, generator=g, dtype=torch.float64)
    n_m = torch.randn(2, 3, h, w, generator=g, dtype=torch.float64)
    d_min = torch.tensor([500.0, 3.0], dtype=torch.float64)
    d_max = torch.tensor([580.0, 10.0], dtype=torch.float64)
    interval = torch.tensor([0.4, 0.05], dtype=torch.float64)
    nm = {}
    with torch.no_grad():
        got = drp(n_d, n_m, d_min, d_max, interval, nm, "drp")
    want = drp_ref(drp, _np(n_d), _np(n_m), _np(d_min), _np(d_max), _np(interval))
    _close(got, want["range"])
    _close(nm["drp.f_d"], want["f_d"])
    _close(nm["drp.f_m"], want["f_m"])
    _close(nm["drp.dpm1.f_dif"], want["dif1"])
    _close(nm["drp.dpm2.f_dif"], want["dif2"])
    _close(nm["drp.dpm1.raw"], want["raw1"])
    _close(nm["drp.dpm2.raw"], want["raw2"])
    _every_param_matters(drp, lambda: drp(n_d, n_m, d_min, d_max, interval))


@pytest.mark.parametrize("fraction", [0.5, 0.1, 0.025])
def test_drp_head_init_gives_the_stage_start_range(fraction):
    """With the heads' weights zeroed, a freshly built DPM head outputs its initial bias only,
    so R = init_fraction (d_max - d_min) + 1e-3 interval (A4, RANGE_INIT_FRACTION); the bias
    is set while the module is float32, hence the float32 tolerance."""
    torch.manual_seed(0)
    drp = DRP(2, fraction).double().eval()
    with torch.no_grad():
        drp.dpm1.head.weight.zero_()
        drp.dpm2.head.weight.zero_()
        n = torch.randn(1, 3, 2, 3, dtype=torch.float64)
        got = drp(n, -n, torch.tensor([100.0], dtype=torch.float64),
                  torch.tensor([180.0], dtype=torch.float64),
                  torch.tensor([0.5], dtype=torch.float64))
    _close(got, np.full((1, 2, 3), fraction * 80.0 + 5e-4), tol=1e-6)


# ---------------------------------------------------------------------------------------------
# 2. FPN


def test_fpn_with_image_normalisation_matches_float64_definition():
    """FPN half-res head (A9) on a normalised image (A16, (x - mean) / (std + 1e-8), population
    std per image and channel), b = 2, 16 x 16 input: conv0 2 x ConvBnReLU k3; conv1 ConvBnReLU
    k5 s2 + 2 x k3; conv2 likewise; merge = nearest_up2(conv2) + inner1(conv1) (1x1, bias);
    out2 3x3 without bias. The image path is the one network.py runs."""
    g = torch.Generator().manual_seed(22)
    img = torch.rand(2, 3, 16, 16, generator=g, dtype=torch.float64)
    img[1] = img[1] * 0.3 + 0.5  # a different per-image statistic
    fpn = _randomize(FeatureNet(4), seed=23, scale=0.4,
                     calibrate=lambda m: m(ops.normalize_image(img)))
    with torch.no_grad():
        got = fpn(ops.normalize_image(img))
    want = []
    for b in range(2):
        x = _np(img[b])
        for ch in range(3):
            mean = sum(x[ch].flat) / x[ch].size
            std = math.sqrt(sum((v - mean) ** 2 for v in x[ch].flat) / x[ch].size)
            x[ch] = (x[ch] - mean) / (std + 1e-8)
        c0 = x
        for blk in fpn.conv0:
            c0 = convbn_ref(c0, blk)
        c1 = c0
        for blk in fpn.conv1:
            c1 = convbn_ref(c1, blk)
        c2 = c1
        for blk in fpn.conv2:
            c2 = convbn_ref(c2, blk)
        inner = conv_ref(c1, fpn.inner1)
        merged = np.zeros_like(inner)
        for i in range(merged.shape[1]):
            for j in range(merged.shape[2]):
                merged[:, i, j] = c2[:, i // 2, j // 2] + inner[:, i, j]
        want.append(conv_ref(merged, fpn.out2))
    want = np.stack(want)
    assert want.shape == (2, 4, 8, 8)
    _close(got, want)
    _every_param_matters(fpn, lambda: fpn(ops.normalize_image(img)))


# ---------------------------------------------------------------------------------------------
# 3. NDR


def test_ndr_with_bilinear_upsampling_matches_float64_definition():
    """NDR (A14): D_up = bilinear x2 (align_corners=False: src = (dst + 0.5) / 2 - 0.5,
    clamped at the border) of the stage-3 depth offset; D_s = D_up / (d_max - d_min);
    N_s = (N + 1) / 2; rd0, rd1 on D_s, rn0 on N_s, concat [rd, rn], r0, r1 (no bias);
    D_ref = (D_s + res) (d_max - d_min) + d_min, per batch item; also the named residual."""
    c = 2
    ndr = _randomize(NDR(c), seed=31, scale=0.5)
    g = torch.Generator().manual_seed(32)
    d_min = torch.tensor([500.0, 2.0], dtype=torch.float64)
    d_max = torch.tensor([580.0, 9.0], dtype=torch.float64)
    span = _np(d_max - d_min)
    hh, ww = 2, 3
    d_half = torch.rand(2, hh, ww, generator=g, dtype=torch.float64) * (d_max - d_min).view(2, 1, 1)
    normal = ops.unit_normals(torch.randn(2, 3, 2 * hh, 2 * ww, generator=g, dtype=torch.float64))
    nm = {}
    with torch.no_grad():
        d_up = ops.upsample_bilinear2(d_half.unsqueeze(1))[:, 0]
        got = ndr(d_up, normal, d_min, d_max, nm)

    def src(i, n):
        s = max((i + 0.5) / 2.0 - 0.5, 0.0)
        i0 = min(math.floor(s), n - 1)
        return i0, min(i0 + 1, n - 1), s - i0

    want_up, want, want_res = [], [], []
    for b in range(2):
        dh = _np(d_half[b])
        up = np.zeros((2 * hh, 2 * ww))
        for y in range(2 * hh):
            y0, y1, fy = src(y, hh)
            for x in range(2 * ww):
                x0, x1, fx = src(x, ww)
                up[y, x] = ((1 - fy) * ((1 - fx) * dh[y0, x0] + fx * dh[y0, x1])
                            + fy * ((1 - fx) * dh[y1, x0] + fx * dh[y1, x1]))
        d_s = up[None] / span[b]
        n_s = (_np(normal[b]) + 1.0) / 2.0
        f = np.concatenate((convbn_ref(convbn_ref(d_s, ndr.rd0), ndr.rd1),
                            convbn_ref(n_s, ndr.rn0)))
        res = conv_ref(convbn_ref(f, ndr.r0), ndr.r1)[0]
        want_up.append(up)
        want_res.append(res)
        want.append((d_s[0] + res) * span[b] + float(d_min[b]))
    _close(d_up, np.stack(want_up))
    _close(nm["ndr.residual"], np.stack(want_res))
    _close(got, np.stack(want))
    _every_param_matters(ndr, lambda: ndr(d_up, normal, d_min, d_max))


# ---------------------------------------------------------------------------------------------
# 4. View weights and fusion


def test_view_weight_net_matches_float64_definition():
    """View weight of one similarity volume (A10, GoMVS PixelwiseNet): per voxel 1x1x1
    ConvBnReLU 1->16, ConvBnReLU 16->8, conv 8->1 with bias, sigmoid, then max over depth.
    The same voxels laid out as a one-deep volume give the per-voxel sigmoid itself (no max),
    which checks every voxel's value, not only the maxima."""
    g = torch.Generator().manual_seed(42)
    b, d, h, w = 2, 5, 4, 4
    sim = torch.randn(b, d, h, w, generator=g, dtype=torch.float64)
    net = _randomize(ViewWeightNet(), seed=43, scale=0.6, calibrate=lambda m: m(sim))
    with torch.no_grad():
        got = net(sim)
        got_vox = net(sim.reshape(b, 1, d * h, w))
    w0 = _np(net.conv0.conv.weight).reshape(16)
    w1 = _np(net.conv1.conv.weight).reshape(8, 16)
    w2 = _np(net.conv2.weight).reshape(8)
    b2 = _np(net.conv2.bias)[0]
    vox = np.zeros((b, d, h, w))
    for bb in range(b):
        for l in range(d):
            for y in range(h):
                for x in range(w):
                    s = float(sim[bb, l, y, x])
                    a0 = relu(bn_ref(w0 * s, net.conv0.bn))
                    a1 = relu(bn_ref(w1 @ a0, net.conv1.bn))
                    vox[bb, l, y, x] = sigmoid(w2 @ a1 + b2)
    want = np.zeros((b, h, w))
    for bb in range(b):
        for y in range(h):
            for x in range(w):
                want[bb, y, x] = max(vox[bb, l, y, x] for l in range(d))
    _close(got, want)
    _close(got_vox, vox.reshape(b, d * h, w))
    _every_param_matters(net, lambda: net(sim.reshape(b, 1, d * h, w)))


def test_correlation_and_weighted_fusion_match_definition():
    """Similarity of source i = channel mean of ref x warped_i; fused cost
    S = sum_i w_i sim_i / (1e-5 + sum_i w_i). One pixel has weights of order 1e-5, where the
    epsilon changes the result by half, so leaving it out or moving it fails the test."""
    g = torch.Generator().manual_seed(51)
    b, c, d, h, w = 1, 3, 4, 2, 3
    ref = torch.randn(b, c, h, w, generator=g, dtype=torch.float64)
    warped = [torch.randn(b, c, d, h, w, generator=g, dtype=torch.float64) for _ in range(3)]
    weights = [torch.rand(b, h, w, generator=g, dtype=torch.float64) for _ in range(3)]
    for wt, tiny in zip(weights, (2e-6, 5e-6, 3e-6)):
        wt[0, 1, 2] = tiny
    sims = [correlation(ref, wp) for wp in warped]
    got = fuse(sims, weights)
    want_sims = np.zeros((3, b, d, h, w))
    for i, wp in enumerate(warped):
        for l in range(d):
            for y in range(h):
                for x in range(w):
                    want_sims[i, 0, l, y, x] = sum(float(ref[0, ch, y, x] * wp[0, ch, l, y, x])
                                                   for ch in range(c)) / c
    for i in range(3):
        _close(sims[i], want_sims[i])
    want = np.zeros((b, d, h, w))
    for l in range(d):
        for y in range(h):
            for x in range(w):
                ws = [float(wt[0, y, x]) for wt in weights]
                want[0, l, y, x] = sum(wi * want_sims[i, 0, l, y, x] for i, wi in enumerate(ws)) \
                    / (1e-5 + sum(ws))
    _close(got, want)


# ---------------------------------------------------------------------------------------------
# 5. One NCA / GCA U-Net layer


def nca_layer_ref(layer, x, lv):
    """An NCAConv from its definition (nca.py docstring steps 1-8, literal absolute depths).
    Returns a dict: `out`, `offsets` and `omega` (NCA), and for the test's coverage checks
    `clamped` (offset positions clamped to the map) and `inside` (fraction of tau in
    [0, D-1])."""
    gather = layer.gather
    s, nca = gather.stride, gather.mode == "nca"
    bsz, cin, d, h, w = x.shape
    ho, wo = h // s, w // s
    wc = _np(layer.conv.weight)[..., 0, 0]  # (O', 9 C, 3)
    outs, offs, omegas = [], [], []
    clamped, inside, total = 0, 0, 0
    for b in range(bsz):
        vol = _np(x[b])
        normal, feat = _np(lv.normal[b]), _np(lv.feat[b])
        start, step = _np(lv.start[b])[None], _np(lv.step[b])[None]
        base = float(lv.d_base[b])
        fx, fy = float(lv.k[b, 0, 0]), float(lv.k[b, 1, 1])
        cx, cy = float(lv.k[b, 0, 2]), float(lv.k[b, 1, 2])
        if nca:
            off = 2.0 * np.tanh(conv_ref(normal, gather.offset))  # (18, ho, wo)
            offs.append(off)
        om = np.ones((9, ho, wo))
        gat = np.zeros((cin, 9, d, ho, wo))
        for i in range(ho):
            for j in range(wo):
                yc, xc = s * i, s * j
                rc = np.array([(xc - cx) / fx, (yc - cy) / fy, 1.0])
                fc = feat[:, yc, xc]
                for k in range(9):
                    px = min(max(xc + k % 3 - 1, 0), w - 1)
                    py = min(max(yc + k // 3 - 1, 0), h - 1)
                    if nca:
                        qx, qy = px + off[2 * k, i, j], py + off[2 * k + 1, i, j]
                        px = min(max(qx, 0.0), w - 1.0)
                        py = min(max(qy, 0.0), h - 1.0)
                        clamped += (px, py) != (qx, qy)
                    nk = bilinear_ref(normal, px, py)
                    sk = base + bilinear_ref(start, px, py)[0]
                    tk = bilinear_ref(step, px, py)[0]
                    rk = np.array([(px - cx) / fx, (py - cy) / fy, 1.0])
                    rho = float(nk @ rc) / float(nk @ rk)
                    if nca:
                        fk = bilinear_ref(feat, px, py)
                        nrm = math.sqrt(fc @ fc) * math.sqrt(fk @ fk)
                        om[k, i, j] = 0.5 * (1.0 + float(fc @ fk) / max(nrm, 1e-6))
                    for l in range(d):
                        d_l = base + start[0, yc, xc] + l * step[0, yc, xc]
                        tau = (rho * d_l - sk) / tk
                        inside += 0 <= tau <= d - 1
                        total += 1
                        gat[:, k, l, i, j] = om[k, i, j] * trilinear_ref(vol, px, py, tau)
        y = np.zeros((wc.shape[0], d, ho, wo))
        for o in range(wc.shape[0]):
            for ch in range(cin):
                for k in range(9):
                    for t in range(3):
                        for l in range(d):
                            if 0 <= l + t - 1 < d:
                                y[o, l] += wc[o, ch * 9 + k, t] * gat[ch, k, l + t - 1]
        if layer.up:
            co = y.shape[0] // 4
            z = np.zeros((co, d, 2 * ho, 2 * wo))
            for o in range(co):
                for a in range(2):
                    for bb in range(2):
                        z[o, :, a::2, bb::2] = y[o * 4 + a * 2 + bb]
            y = z
        if layer.bn is not None:
            y = relu(bn_ref(y, layer.bn))
        outs.append(y)
        omegas.append(om)
    return {"out": np.stack(outs), "offsets": np.stack(offs) if nca else None,
            "omega": np.stack(omegas) if nca else None, "clamped": clamped,
            "inside": inside / total}


def _level(seed, b, h, w, dtype):
    """Geometry with a strong perspective (focal ~ map size) so rho differs from 1 by a few
    steps, tilted unit normals, distinct per-item K and d_base."""
    g = torch.Generator().manual_seed(seed)
    f64 = torch.float64
    start = 0.5 + 0.3 * torch.rand(b, h, w, generator=g, dtype=f64)  # offsets from d_base
    step = 0.15 + 0.1 * torch.rand(b, h, w, generator=g, dtype=f64)
    normal = ops.unit_normals(0.3 * torch.randn(b, 3, h, w, generator=g, dtype=f64)
                              + torch.tensor([0.0, 0.0, -1.0], dtype=f64).view(1, 3, 1, 1))
    feat = torch.randn(b, 3, h, w, generator=g, dtype=f64)
    k = torch.tensor([[6.0, 0, 1.5, 0, 7.0, 2.0, 0, 0, 1], [8.0, 0, 2.0, 0, 5.0, 1.0, 0, 0, 1]],
                     dtype=f64).view(2, 3, 3)[:b]
    d_base = torch.tensor([4.0, 7.5], dtype=f64)[:b]
    return Level(*(t.to(dtype) for t in (start, step, normal, feat, k, d_base)))


@pytest.mark.parametrize("mode,stride,up,bn", [
    ("gca", 1, False, True),
    ("gca", 2, False, True),
    ("nca", 1, False, True),
    ("nca", 2, False, True),
    ("nca", 1, True, True),
    ("nca", 1, False, False),
], ids=["gca", "gca_s2", "nca", "nca_s2", "nca_up", "nca_prob"])
def test_nca_layer_matches_float64_definition(mode, stride, up, bn):
    """A whole NCAConv layer (gather + (3,1,1) conv3d, + pixel shuffle for up layers, + BN +
    ReLU unless `prob`) against the literal definition: replicate-clamped 3x3 neighbours,
    NCA offsets 2 tanh(conv3x3_s(N)) from a NONZERO offset conv, positions clamped to the map,
    bilinear normal / start / step at p_k, exact ray, rho = (n_k . r_c) / (n_k . r_k) on
    absolute depths, tau = (rho d_l - s_k) / t_k, trilinear cost sample with zeros outside in
    depth, omega = (1 + cos(F_c, F_k)) / 2, channel c * 9 + k; also the named offsets and
    omega. Both modes run in float64 (the layer's offset-form arithmetic equals the literal
    one there; the gather builds its sample positions in the input's dtype)."""
    dtype, tol = torch.float64, TOL
    b, cin, cout, d, h, w = 2, 2, 2, 4, 6, 6
    layer = _randomize(NCAConv(cin, cout, stride, mode, up=up, bn=bn), seed=61 + stride,
                       scale=0.5).to(dtype)
    if mode == "nca":  # offsets of about +-1 px (2 px at most), not saturated everywhere
        with torch.no_grad():
            layer.gather.offset.weight.mul_(0.2)
    lv = _level(62, b, h, w, dtype)
    g = torch.Generator().manual_seed(63)
    x = torch.randn(b, cin, d, h, w, generator=g, dtype=torch.float64).to(dtype)
    nm = {}
    with torch.no_grad():
        got = layer(x, lv, nm, "L")
    want = nca_layer_ref(layer, x, lv)
    _close(got, want["out"], tol)
    assert want["inside"] > 0.4, want["inside"]  # many samples fall inside the depth list
    if mode == "nca":
        _close(nm["L.offsets"], want["offsets"])
        _close(nm["L.omega"], want["omega"])
        # not GCA in disguise: offsets of up to ~2 px, some positions clamped, omega != 1
        off = np.abs(want["offsets"])
        assert off.max() > 1.0 and np.median(off) > 0.2, (off.max(), np.median(off))
        assert want["clamped"] > 0
        assert np.median(np.abs(want["omega"] - 1.0)) > 0.1
    _every_param_matters(layer, lambda: layer(x, lv))
