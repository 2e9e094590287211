"""Golden vectors: for given weights and inputs, save the inputs and every named intermediate
(network.py lists them) as one safetensors file, for the Rust tests.

The forward pass runs the **BN-folded** twin built from the exported tensors (exactly what the
kernel loads), in eval mode, float32. Tensor names in the file:

    input.images        (V, 3, H, W)  f32 RGB in [0, 1]
    input.intrinsics    (V, 3, 3)     f32, full-resolution K
    input.extrinsics    (V, 4, 4)     f64, world->camera (OpenCV)
    input.d_min, input.d_max, input.interval  (1,) f32
    input.mono_depth    (H, W) f32 relative;  input.mono_range (2,) f32 (r_min, r_max)
    input.mono_normal   (3, H, W) f32
    <intermediate name> the tensors of `named` with the batch axis dropped

Metadata: the config block fields, ablation switches, `mono_inverse`, and `weights` (the
export file's name).

    python3 -m adrmvs.golden --weights W.safetensors --out G.safetensors [--data DIR --index I
                             --crop H W] [--synthetic --height H --width W]

`make_goldens.py` writes the committed set of `tests/golden/` (seeded or trained weights, three
cases) with one command.
"""

from __future__ import annotations

import argparse
import json
import struct

import torch
from safetensors.torch import save

from .data import WhuDataset
from .export import load_export, metadata
from .synthetic import plane_sample


@torch.no_grad()
def golden_tensors(model, sample: dict, mono_inverse: bool = True) -> dict:
    """`sample` is batch-free (as `WhuDataset` returns it). Returns name -> tensor."""
    batch = {k: v.unsqueeze(0) for k, v in sample.items()}
    out = model.eval()(batch, mono_inverse=mono_inverse, named=True)
    res = {}
    for k in ("images", "intrinsics", "extrinsics", "mono_depth", "mono_range", "mono_normal"):
        res[f"input.{k}"] = sample[k]
    for k in ("d_min", "d_max", "interval"):
        res[f"input.{k}"] = sample[k].reshape(1).float()
    res["input.intrinsics"] = res["input.intrinsics"].float()
    res["input.extrinsics"] = res["input.extrinsics"].double()
    for k, v in out["named"].items():
        res[k] = v[0]
    # clone: some names are views of others (stage{k}.logits of stage{k}.reg.prob)
    return {k: v.contiguous().clone() for k, v in res.items()}


def save_sorted(tensors: dict, path: str, metadata: dict) -> None:
    """`safetensors` save with the header's keys sorted, so the same tensors give the same
    bytes (the library writes the metadata map in a per-process random order)."""
    raw = save(tensors, metadata=metadata)
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    text = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)  # the format pads the header to 8 bytes with spaces
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)) + text + raw[8 + n:])


def main(argv=None):
    ap = argparse.ArgumentParser(description="Write golden vectors")
    ap.add_argument("--weights", required=True, help="exported safetensors (export.py)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--data", help="WHU-layout root; default: the in-memory synthetic plane")
    ap.add_argument("--index", type=int, default=0)
    ap.add_argument("--views", type=int, default=3)
    ap.add_argument("--crop", type=int, nargs=2, default=None, metavar=("H", "W"))
    ap.add_argument("--height", type=int, default=64)
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    model, cfg = load_export(a.weights)
    if a.data:
        ds = WhuDataset(a.data, a.views, crop=tuple(a.crop) if a.crop else None, train=False)
        sample = ds[a.index]
    else:
        s = plane_sample(1, a.views, a.height, a.width, seed=a.seed)
        sample = {k: v[0] for k, v in s.items()}
    sample.pop("depth_gt", None)
    t = golden_tensors(model, sample)
    md = metadata(cfg)
    md.update(mono_inverse="1", weights=a.weights)
    save_sorted(t, a.out, md)
    print(json.dumps({"out": a.out, "tensors": len(t)}))


if __name__ == "__main__":
    main()
