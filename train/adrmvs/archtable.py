"""Layer table for docs/architecture.md: every layer's exported name, op, shapes, parameters
(after BatchNorm folding) and multiply-accumulates, computed analytically for an H x W input
with V views (default 768 x 384, 3 views).

    python3 -m adrmvs.archtable [--height 384 --width 768 --views 3] > table.md

MAC conventions: conv = output elements x (in / groups) x kernel taps; per-pixel linear =
pixels x in x out; channel attention = 2 C^2 per pixel (logits and A v); bilinear sample = 4
taps per value, trilinear = 8; correlation = F per (source, depth, pixel); softmax and
regression = D per pixel each (counted as 2 D). Layers that run once per view are marked
"x V" and their MACs include all V views (parameters counted once).
"""

from __future__ import annotations

import argparse

from .config import EDGE, PAPER, VIEW_WEIGHT_CHANNELS, ModelConfig
from .export import export_tensors
from .network import ADRMVS


def _fmt_shape(s):
    return "x".join(str(v) for v in s)


def rows(cfg: ModelConfig, hh: int, ww: int, v: int):
    params = {}
    tensors, _ = export_tensors(ADRMVS(cfg))
    for k, t in tensors.items():
        base = k.rsplit(".", 1)[0]
        params[base] = params.get(base, 0) + t.numel()
    out = []

    def add(name, op, ins, outs, macs, mult=1):
        out.append((name, op, _fmt_shape(ins), _fmt_shape(outs), params.get(name, 0), macs * mult))

    def conv2(name, cin, cout, k, hin, win, s=1, groups=1, mult=1, tag=""):
        ho, wo = hin // s, win // s
        op = f"conv2d {k}x{k}" + (f" s{s}" if s > 1 else "") + (" dw" if groups > 1 else "") + tag
        add(name, op, (cin, hin, win), (cout, ho, wo), cout * ho * wo * (cin // groups) * k * k, mult)

    f = cfg.feature_channels
    b = f // 2
    h, w = hh // 2, ww // 2
    n_src = v - 1
    tv = f" (x{v} views)"
    conv2("fpn.conv0.0", 3, b, 3, hh, ww, mult=v, tag=tv)
    conv2("fpn.conv0.1", b, b, 3, hh, ww, mult=v, tag=tv)
    conv2("fpn.conv1.0", b, 2 * b, 5, hh, ww, 2, mult=v, tag=tv)
    conv2("fpn.conv1.1", 2 * b, 2 * b, 3, h, w, mult=v, tag=tv)
    conv2("fpn.conv1.2", 2 * b, 2 * b, 3, h, w, mult=v, tag=tv)
    conv2("fpn.conv2.0", 2 * b, 4 * b, 5, h, w, 2, mult=v, tag=tv)
    conv2("fpn.conv2.1", 4 * b, 4 * b, 3, h // 2, w // 2, mult=v, tag=tv)
    conv2("fpn.conv2.2", 4 * b, 4 * b, 3, h // 2, w // 2, mult=v, tag=tv)
    conv2("fpn.inner1", 2 * b, 4 * b, 1, h, w, mult=v, tag=" + nearest-up2(conv2)" + tv)
    conv2("fpn.out2", 4 * b, 2 * b, 3, h, w, mult=v, tag=tv)
    c = cfg.drp_channels
    ub = cfg.unet_base_channels
    for k in range(3):
        p = f"stage{k + 1}"
        d = cfg.candidates[k]
        if cfg.use_drp:
            add(f"{p}.depth_to_normal", "depth-to-normal 5x5 d2 (f64 LS)", (1, h, w), (3, h, w),
                25 * 9 * h * w)
            conv2(f"{p}.drp.mfe.conv0", 3, c, 3, h, w, mult=2, tag=" (N_d and N_m)")
            conv2(f"{p}.drp.mfe.dw", c, c, 3, h, w, groups=c, mult=2, tag=" (N_d and N_m)")
            conv2(f"{p}.drp.mfe.pw", c, c, 1, h, w, mult=2, tag=" (N_d and N_m)")
            conv2(f"{p}.drp.mfe.conv2", c, c, 3, h, w, mult=2, tag=" (N_d and N_m)")
            for dpm in ("dpm1", "dpm2"):
                q = f"{p}.drp.{dpm}"
                for nm in ("q", "k", "v"):
                    add(f"{q}.{nm}", "linear", (c, h, w), (c, h, w), c * c * h * w)
                add(f"{q}.attention", "channel attention CxC", (c, h, w), (c, h, w), 2 * c * c * h * w)
                add(f"{q}.norm", "layer norm", (c, h, w), (c, h, w), 2 * c * h * w)
                add(f"{q}.fc1", "linear + GELU", (c, h, w), (2 * c, h, w), 2 * c * c * h * w)
                add(f"{q}.fc2", "linear + residual", (2 * c, h, w), (c, h, w), 2 * c * c * h * w)
                add(f"{q}.head", "linear + softplus", (c, h, w), (1, h, w), c * h * w)
        add(f"{p}.warp", f"homography + bilinear (x{n_src} src)", (f, h, w), (f, d, h, w),
            4 * f * d * h * w, n_src)
        add(f"{p}.correlation", f"channel mean (x{n_src} src)", (f, d, h, w), (1, d, h, w),
            f * d * h * w, n_src)
        if k == 0:
            c0, c1 = VIEW_WEIGHT_CHANNELS
            vol = d * h * w
            add("view_weight.conv0", f"conv3d 1x1x1 (x{n_src} src)", (1, d, h, w), (c0, d, h, w),
                c0 * vol, n_src)
            add("view_weight.conv1", f"conv3d 1x1x1 (x{n_src} src)", (c0, d, h, w), (c1, d, h, w),
                c0 * c1 * vol, n_src)
            add("view_weight.conv2", f"conv3d 1x1x1 + sigmoid + max_D (x{n_src} src)",
                (c1, d, h, w), (1, h, w), c1 * vol, n_src)
        add(f"{p}.fusion", "weighted view mean", (n_src, d, h, w), (1, d, h, w), 2 * n_src * d * h * w)
        lv = [(h, w), (h // 2, w // 2), (h // 4, w // 4), (h // 8, w // 8)]
        spec = [("conv0", 1, ub, 0, 1, False), ("conv1", ub, 2 * ub, 0, 2, False),
                ("conv2", 2 * ub, 2 * ub, 1, 1, False), ("conv3", 2 * ub, 4 * ub, 1, 2, False),
                ("conv4", 4 * ub, 4 * ub, 2, 1, False), ("conv5", 4 * ub, 8 * ub, 2, 2, False),
                ("conv6", 8 * ub, 8 * ub, 3, 1, False), ("conv7", 8 * ub, 4 * ub, 3, 1, True),
                ("conv9", 4 * ub, 2 * ub, 2, 1, True), ("conv11", 2 * ub, ub, 1, 1, True),
                ("prob", ub, 1, 0, 1, False)]
        for name, cin, cout, li, s, up in spec:
            q = f"{p}.reg.{name}"
            hi, wi = lv[li]
            ho, wo = hi // s, wi // s
            if cfg.aggregation == "nca":
                conv2(f"{q}.offset", 3, 18, 3, hi, wi, s, tag=" + tanh (offsets)")
            gmacs = 8 * cin * 9 * d * ho * wo + (2 * f * 9 * ho * wo if cfg.aggregation == "nca" else 0)
            add(f"{q}.gather", ("NCA" if cfg.aggregation == "nca" else "GCA") + " gather"
                + (f" s{s}" if s > 1 else ""), (cin, d, hi, wi), (9 * cin, d, ho, wo), gmacs)
            co = cout * (4 if up else 1)
            tag = " + shuffle x2" if up else ""
            tag += "" if name == "prob" else " + ReLU"
            if up:
                tag += " + skip"
            add(q, "conv3d (3,1,1)" + tag, (9 * cin, d, ho, wo),
                (cout, d, ho * (2 if up else 1), wo * (2 if up else 1)), co * d * ho * wo * 9 * cin * 3)
        add(f"{p}.readout", "softmax + regression + max prob", (d, h, w), (1, h, w), 2 * d * h * w)
    add("ndr.upsample", "bilinear x2", (1, h, w), (1, hh, ww), 4 * hh * ww)
    if cfg.use_ndr:
        n = cfg.ndr_channels
        conv2("ndr.rd0", 1, n, 3, hh, ww)
        conv2("ndr.rd1", n, n, 3, hh, ww)
        conv2("ndr.rn0", 3, n, 3, hh, ww)
        conv2("ndr.r0", 2 * n, n, 3, hh, ww, tag=" on [f_rd, f_rn]")
        conv2("ndr.r1", n, 1, 3, hh, ww, tag=" + residual, rescale")
    return out


def table(cfg: ModelConfig, hh=384, ww=768, v=3) -> str:
    rs = rows(cfg, hh, ww, v)
    name = {0: "paper", 1: "edge"}[cfg.architecture]
    lines = [f"### `{name}` ({ww}x{hh}, {v} views)", "",
             "| layer (export name) | op | in | out | params | MACs |",
             "|---|---|---|---|---:|---:|"]
    for r in rs:
        lines.append(f"| `{r[0]}` | {r[1]} | {r[2]} | {r[3]} | {r[4]:,} | {r[5]:,} |")
    tp = sum(t.numel() for t in export_tensors(ADRMVS(cfg))[0].values())
    tm = sum(r[5] for r in rs)
    lines += ["", f"Total: **{tp:,} parameters** (folded), **{tm / 1e9:.2f} GMAC** per reference view.", ""]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--height", type=int, default=384)
    ap.add_argument("--width", type=int, default=768)
    ap.add_argument("--views", type=int, default=3)
    a = ap.parse_args(argv)
    for cfg in (PAPER, EDGE):
        print(table(cfg, a.height, a.width, a.views))


if __name__ == "__main__":
    main()
