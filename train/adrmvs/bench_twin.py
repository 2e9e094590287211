"""Speed of the PyTorch twin on one tile, for the side-by-side with the kernel
(`scripts/bench-vs-twin.sh`, `tests/benches/forward_tile.rs`).

Three subcommands, all from `train/` with `PYTHONPATH=.`:

    python3 -m adrmvs.bench_twin inputs --out IN.safetensors [--height 128 --width 128
                                        --views 3 --seed 0]
        the tile's inputs (`synthetic.plane_sample`) under golden.py's `input.*` names, the
        file both sides read;
    python3 -m adrmvs.bench_twin time --weights W.safetensors --inputs IN.safetensors
                                      [--threads 1 --repeat 3 --depth-out D.f32]
        the BN-folded twin built from the export (the tensors the kernel's blob is made of),
        eval mode, `torch.no_grad`, `torch.set_num_threads(T)`; one warm-up, then `repeat`
        timed calls; one JSON line with seconds per tile and MACs/s. D_ref of the last call
        goes to `--depth-out` as raw little-endian f32;
    python3 -m adrmvs.bench_twin table --kernel K.json --twin T1.json [T2.json ...]
                                       --kernel-depth KD.f32 --twin-depth TD.f32
        the comparison table (Markdown) and the max abs depth difference.

MACs are `archtable.rows` summed for the tile's size and view count (the same layer-by-layer
count as docs/architecture.md's table, evaluated at the tile size, not scaled per pixel).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from .archtable import rows
from .export import load_export
from .synthetic import plane_sample

INPUT_KEYS = ("images", "intrinsics", "extrinsics", "d_min", "d_max", "interval",
              "mono_depth", "mono_range", "mono_normal")


def macs(cfg, height: int, width: int, views: int) -> int:
    """Multiply-accumulates of one forward pass (archtable's per-layer count)."""
    return int(sum(r[5] for r in rows(cfg, height, width, views)))


def write_inputs(path: str, height: int, width: int, views: int, seed: int) -> None:
    s = plane_sample(1, views, height, width, seed=seed)
    t = {}
    for k in INPUT_KEYS:
        v = s[k][0]
        if k in ("d_min", "d_max", "interval"):
            v = v.reshape(1).float()
        elif k == "extrinsics":
            v = v.double()
        else:
            v = v.float()
        t[f"input.{k}"] = v.contiguous()
    save_file(t, path)


def read_batch(path: str) -> dict:
    t = load_file(path)
    return {k: t[f"input.{k}"].unsqueeze(0) for k in INPUT_KEYS}


@torch.no_grad()
def time_twin(weights: str, inputs: str, threads: int, repeat: int, depth_out: str | None):
    torch.set_num_threads(threads)
    model, cfg = load_export(weights)
    model = model.eval()
    batch = read_batch(inputs)
    _, v, _, hh, ww = batch["images"].shape
    out = model(batch)  # warm-up
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = model(batch)
        times.append(time.perf_counter() - t0)
    times.sort()
    if depth_out:
        out["depth_ref"][0].contiguous().numpy().astype("<f4").tofile(depth_out)
    m = macs(cfg, hh, ww, v)
    return {
        "side": "twin", "threads": threads, "height": hh, "width": ww, "views": v,
        "repeat": repeat, "macs": m, "s_min": times[0], "s_median": times[len(times) // 2],
        "macs_per_s_median": m / times[len(times) // 2],
    }


def table(kernel: dict, twins: list[dict], kernel_depth: str, twin_depth: str, config: str,
          model_macs: int) -> str:
    kd = np.fromfile(kernel_depth, dtype="<f4")
    td = np.fromfile(twin_depth, dtype="<f4")
    if kd.shape != td.shape:
        raise SystemExit(f"depth sizes differ: kernel {kd.shape}, twin {td.shape}")
    diff = float(np.max(np.abs(kd.astype(np.float64) - td.astype(np.float64))))
    tile = f"{kernel['width']}x{kernel['height']}x{kernel['views']}"
    ks = kernel["s_median"]
    lines = [
        "| config | tile | kernel s/tile | twin threads | twin s/tile | twin / kernel | "
        "kernel GMAC/s | twin GMAC/s |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for t in twins:
        ts = t["s_median"]
        lines.append(
            f"| {config} | {tile} | {ks:.3f} | {t['threads']} | {ts:.3f} | {ts / ks:.2f} | "
            f"{model_macs / ks / 1e9:.2f} | {model_macs / ts / 1e9:.2f} |")
    lines.append("")
    lines.append(f"MACs per tile (archtable): {model_macs / 1e9:.3f} G; medians of "
                 f"{kernel['repeat']} timed runs after one warm-up.")
    lines.append(f"D_ref max abs diff kernel vs twin: {diff:.3e} m over {kd.size} pixels "
                 f"(depth range {float(td.min()):.2f}..{float(td.max()):.2f} m)")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("inputs")
    p.add_argument("--out", required=True)
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=128)
    p.add_argument("--views", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p = sub.add_parser("time")
    p.add_argument("--weights", required=True)
    p.add_argument("--inputs", required=True)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--depth-out")
    p = sub.add_parser("table")
    p.add_argument("--weights", required=True, help="the export (for the config's MACs)")
    p.add_argument("--kernel", required=True)
    p.add_argument("--twin", required=True, nargs="+")
    p.add_argument("--kernel-depth", required=True)
    p.add_argument("--twin-depth", required=True)
    p.add_argument("--config", required=True)
    a = ap.parse_args(argv)
    if a.cmd == "inputs":
        write_inputs(a.out, a.height, a.width, a.views, a.seed)
        print(json.dumps({"out": a.out, "height": a.height, "width": a.width, "views": a.views}))
    elif a.cmd == "time":
        print(json.dumps(time_twin(a.weights, a.inputs, a.threads, a.repeat, a.depth_out)))
    else:
        def load(path):
            with open(path) as f:
                return json.loads(f.read().strip().splitlines()[-1])
        kernel = load(a.kernel)
        twins = [load(t) for t in a.twin]
        _, cfg = load_export(a.weights)
        m = macs(cfg, kernel["height"], kernel["width"], kernel["views"])
        print(table(kernel, twins, a.kernel_depth, a.twin_depth, a.config, m))


if __name__ == "__main__":
    main()
