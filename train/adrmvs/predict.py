"""Run the twin over a WHU-layout dataset and write depth maps where `adr-mvs eval` reads them.

    python3 -m adrmvs.predict --data DIR --weights models/edge.safetensors --out DIR
    python3 -m adrmvs.predict --data DIR --checkpoint runs/edge-s/calibrated.pt --out DIR

Every reference view of the dataset (the samples `WhuDataset` lists: each view with its
nearest sources) is run whole (no crop, no tiles) and written as
`<out>/Depths/<set>/<view>/<name>.pfm` (D_ref, metres, bottom row first as PFM wants), the
layout `adr-mvs eval --pred <out> --data DIR` scores. This is the twin side of the
kernel-against-twin accuracy comparison in docs/accuracy.md.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import torch

from .data import WhuDataset
from .export import load_checkpoint_model, load_export


def write_pfm(path: str, depth: np.ndarray) -> None:
    """One-channel little-endian PFM, bottom row first."""
    os.makedirs(os.path.dirname(path), exist_ok=True)
    h, w = depth.shape
    with open(path, "wb") as f:
        f.write(b"Pf\n%d %d\n-1.0\n" % (w, h))
        f.write(np.flipud(depth.astype("<f4")).tobytes())


def load_model(weights: str | None, checkpoint: str | None):
    if checkpoint:
        return load_checkpoint_model(checkpoint).eval()
    if not weights:
        raise SystemExit("give --weights or --checkpoint")
    model, _ = load_export(weights)
    return model.eval()


@torch.no_grad()
def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description="Twin predictions in the eval layout")
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--weights", help="exported safetensors (python -m adrmvs.export)")
    ap.add_argument("--checkpoint", help="a training checkpoint instead of an export")
    ap.add_argument("--views", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--limit", type=int, default=None, help="first N reference views only")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    model = load_model(args.weights, args.checkpoint)
    ds = WhuDataset(args.data, args.views, crop=None, train=False)
    n = len(ds) if args.limit is None else min(len(ds), args.limit)
    t0 = time.time()
    for i in range(n):
        s, views, name = ds.samples[i]
        batch = {k: v.unsqueeze(0) for k, v in ds[i].items()}
        t = time.time()
        d_ref = model(batch)["depth_ref"][0].numpy()
        write_pfm(os.path.join(args.out, "Depths", s, str(views[0]), f"{name}.pfm"), d_ref)
        print(f"{s}/{views[0]}/{name}: {time.time() - t:.1f} s", flush=True)
    print(json.dumps({"images": n, "wall_s": round(time.time() - t0, 1),
                      "threads": args.threads, "out": args.out}))


if __name__ == "__main__":
    main()
