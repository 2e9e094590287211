#!/usr/bin/env python3
"""Tiled against whole-image runs of the same model on the same data: the figures of
docs/memory.md "Tiling".

    scripts/tiling-study.py --data DIR --out DIR [--weights FILE] [--threads 2]
        [--config CORE:HALO:EXTRA[:OVERLAP][:FEATURES][:VOLUMES] ...] [--reuse-whole]
        [--whole-volumes f32|f16]

Runs `adr-mvs run --whole-image` once, then `adr-mvs run` per tile configuration (core,
halo and blend overlap in half-resolution pixels, extra source pixels at full resolution;
the overlap defaults to the CLI's, half the halo; FEATURES is `shared` or `per-tile`, the
CLI's --features; VOLUMES is `f32` or `f16`, the CLI's --volumes; either left out takes the
CLI's default; the whole-image run stores its volumes as --whole-volumes says, f32 by default,
so it is the exact reference), and prints one
markdown table: arena bytes per worker, tiles, splits, wall time and its ratio to the
whole-image run at the same thread count, reference-window pixels computed per image pixel
(the stage work overhead), MAE of each run, the MAE difference to the whole-image run and the
mean / max absolute depth difference over all pixels, and the seam measure (depth steps
across the tile borders over the steps elsewhere) of each run, with the whole-image run
scored on the first tiled run's grid as the ratio of a map without seams. Every run has
`--profile`, so the table also gives the multiply-accumulates done, in total and in the FPN,
as multiples of the whole-image run's.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def read_pfm(path: str) -> np.ndarray:
    with open(path, "rb") as f:
        assert f.readline().strip() == b"Pf", path
        w, h = (int(v) for v in f.readline().split())
        scale = float(f.readline())
        data = np.frombuffer(f.read(w * h * 4), dtype="<f4" if scale < 0 else ">f4")
    return np.flipud(data.reshape(h, w))


def depth_maps(root: str) -> dict[str, np.ndarray]:
    out = {}
    base = os.path.join(root, "Depths")
    for dirpath, _, files in os.walk(base):
        for f in files:
            if f.endswith(".pfm"):
                p = os.path.join(dirpath, f)
                out[os.path.relpath(p, base)] = read_pfm(p)
    return out


def run(cli: str, args: list[str]) -> dict:
    cmd = [cli, "run", *args]
    print("+", " ".join(cmd), file=sys.stderr, flush=True)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    with open(args[args.index("--json") + 1]) as f:
        return json.load(f)


def gmac(rep: dict, block: str | None = None) -> float:
    """GMAC of the run's profile, all blocks or one."""
    return sum(r["gmac"] for r in rep.get("profile", []) if block is None or r["block"] == block)


def window_overhead(width: int, height: int, core: int, halo: int) -> float:
    """Reference-window pixels run per image pixel: sum over tiles of the padded window
    (core + halo each side, clamped, rounded up to 8 at half resolution) over the image."""
    gw, gh = width // 2, height // 2

    def spans(n: int):
        total = 0
        for x0 in range(0, n, core):
            x1 = min(x0 + core, n)
            lo, hi = max(0, x0 - halo), min(n, x1 + halo)
            w = -(-(hi - lo) // 8) * 8
            total += min(w, n)
        return total

    return spans(gw) * spans(gh) / (gw * gh)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--weights")
    ap.add_argument("--threads", type=int, default=1,
                    help="worker threads of every run (1: the timings compare like for like)")
    ap.add_argument("--cli", default=os.path.join(ROOT, "target", "release", "adr-mvs"))
    ap.add_argument("--config", nargs="+", default=["32:16:192", "48:16:192", "48:8:192",
                                                     "64:24:192"])
    ap.add_argument("--size", default="768x384", help="image WxH (for the window overhead)")
    ap.add_argument("--whole-volumes", choices=["f32", "f16"], default="f32",
                    help="how the whole-image reference run stores the U-Net's volumes")
    ap.add_argument("--reuse-whole", action="store_true",
                    help="take the whole-image run already in OUT/whole (same data and weights)")
    a = ap.parse_args()
    common = ["--data", a.data, "--threads", str(a.threads), "--no-pictures", "--profile"]
    if a.weights:
        common += ["--weights", a.weights]
    width, height = (int(v) for v in a.size.split("x"))
    whole_dir = os.path.join(a.out, "whole")
    whole_json = os.path.join(a.out, "whole.json")
    if a.reuse_whole and os.path.exists(whole_json):
        with open(whole_json) as f:
            whole = json.load(f)
    else:
        whole = run(a.cli, common + ["--out", whole_dir, "--whole-image", "--volumes",
                                     a.whole_volumes, "--json", whole_json])
    ref = depth_maps(whole_dir)
    rows = [("whole image", whole, None, 1.0, 0.0, 0.0)]
    for c in a.config:
        fields = c.split(":")
        words = [f for f in fields if not f.isdigit()]
        features = next((w for w in words if w in ("shared", "per-tile")), None)
        volumes = next((w for w in words if w in ("f32", "f16")), None)
        if len(words) != (features is not None) + (volumes is not None):
            raise SystemExit(f"--config {c}: unknown word in {words}")
        parts = [int(v) for v in fields if v.isdigit()]
        core, halo, extra = parts[:3]
        overlap = parts[3] if len(parts) > 3 else halo // 2
        tag = f"{core}-{halo}-{extra}-{overlap}-{features or 'default'}-{volumes or 'default'}"
        d = os.path.join(a.out, f"tile-{tag}")
        flags = ["--out", d, "--tile-core", str(core), "--halo", str(halo),
                 "--source-extra", str(extra), "--overlap", str(overlap)]
        if features:
            flags += ["--features", features]
        if volumes:
            flags += ["--volumes", volumes]
        rep = run(a.cli, common + flags + ["--json", os.path.join(a.out, f"tile-{tag}.json")])
        if len(rows) == 1:
            # The whole-image map scored on this grid: the seam ratio of a map without seams.
            shutil.rmtree(os.path.join(whole_dir, "Tiles"), ignore_errors=True)
            shutil.copytree(os.path.join(d, "Tiles"), os.path.join(whole_dir, "Tiles"))
            ev = os.path.join(a.out, "whole-on-grid.json")
            cmd = [a.cli, "eval", "--pred", whole_dir, "--gt", a.data, "--json", ev]
            print("+", " ".join(cmd), file=sys.stderr, flush=True)
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            with open(ev) as f:
                whole["seam_ratio"] = json.load(f).get("seam_ratio")
        got = depth_maps(d)
        diffs = [np.abs(got[k].astype(np.float64) - ref[k]) for k in ref]
        mean = float(np.mean([x.mean() for x in diffs]))
        mx = float(max(x.max() for x in diffs))
        rows.append((f"core {core}, halo {halo}, overlap {overlap}, sources +{extra}, "
                     f"{features or 'default'} features, {volumes or 'default'} volumes", rep,
                     (core, halo),
                     window_overhead(width, height, core, halo), mean, mx))
    print(f"\n{len(ref)} images, {a.threads} threads\n")
    print("| run | arena bytes | MiB | tiles | splits | wall s | x whole | window px / px "
          "| MACs / whole | FPN MACs / whole "
          "| MAE (m) | MAE - whole (cm) | mean abs diff (cm) | max abs diff (m) | seam ratio |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    ratio = lambda num, den: f"{num / den:.2f}" if den > 0 else "-"  # noqa: E731
    for name, rep, _, over, mean, mx in rows:
        seam = rep.get("seam_ratio")
        seam = "-" if seam is None else f"{seam:.3f}"
        print(f"| {name} | {rep['arena_bytes']} | {rep['arena_bytes'] / 2**20:.1f} "
              f"| {rep['tiles']} | {rep['tiles_split']} | {rep['wall_s']:.1f} "
              f"| {rep['wall_s'] / whole['wall_s']:.2f} | {over:.2f} "
              f"| {ratio(gmac(rep), gmac(whole))} | {ratio(gmac(rep, 'FPN'), gmac(whole, 'FPN'))} "
              f"| {rep['mae_m']:.4f} "
              f"| {100 * (rep['mae_m'] - whole['mae_m']):+.3f} | {100 * mean:.3f} | {mx:.3f} "
              f"| {seam} |")


if __name__ == "__main__":
    main()
