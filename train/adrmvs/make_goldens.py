"""Regenerate every golden-vector file of `tests/golden/` with one command.

    cd train
    python3 -m adrmvs.make_goldens --out ../tests/golden                 # seeded `paper`
    python3 -m adrmvs.make_goldens --out ../tests/golden \\
        --weights ../models/edge.safetensors                             # a trained export

Without `--weights` a `paper` model is initialised with `--seed` (default 0), its BatchNorm
affine parameters and running statistics are drawn from the same seed (so the export's
folding is exercised, not the identity), and it is exported to `<out>/paper-seed<seed>
.safetensors`. Given `--weights`, the file is copied into `<out>`. The weights' file stem is
the prefix of every case file.

Inputs come from the project's own renderer: `adr-mvs synth` (`--cli`, default
`cargo run --release --bin adr-mvs --`, run from the repository root) writes two one-scene
datasets into a temporary folder, and the cases (CASES) are cut from them:

| case    | source                         | crop (H x W at x0, y0)  | range                  |
|---------|--------------------------------|-------------------------|------------------------|
| whole   | synth 32 x 32, seed 99         | whole image             | the camera file's      |
| corner  | synth 128 x 64, seed 99        | 32 x 32, bottom right   | the camera file's      |
| far     | synth 32 x 32, seed 99         | whole image             | shifted up by FAR_SHIFT m, GT below d_min |
| tiles   | synth 256 x 128, seed 99       | whole image             | the camera file's      |

`whole` stores every named intermediate; `corner` and `far` leave out the U-Net's internal
layer outputs (`stage{k}.reg.conv<n>`, the bulk of the bytes) but keep everything else,
including their NCA offsets and omegas; `tiles` keeps only the inputs and the outputs (stage
depths, ranges, confidences, D_ref) of an image larger than a default tile window, for the
tiled-vs-twin checks. A `manifest.json` lists each case with its source, sizes and sha256,
one entry per weights-file stem (so the trained model's set sits beside the seeded one). Generation is deterministic: the same command
gives the same bytes (single-threaded torch; fixed seeds; sorted metadata; oneDNN held to its
AVX2 kernels, whose rounding differs from its AVX-512 ones by up to 5e-5 relative).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shlex
import shutil
import subprocess
import tempfile

# oneDNN picks its convolution kernels from the CPU (AVX-512 where present) and they round
# differently; the goldens are made with its AVX2 kernels so they regenerate to the bit on
# any x86-64 machine with AVX2 (tests/conftest.py pins the same). Read at its first use.
os.environ.setdefault("ONEDNN_MAX_CPU_ISA", "AVX2")
# The same for the NCA sampler: PyTorch's grid_sample, not the compiled one (adrmvs/csample.py),
# which rounds differently.
os.environ.setdefault("ADRMVS_NCA_SAMPLER", "torch")

import torch  # noqa: E402
from torch import nn  # noqa: E402

from .config import config_by_name
from .data import WhuDataset
from .export import export_tensors, load_export, metadata
from .golden import golden_tensors, save_sorted
from .nca import NCAGather
from .network import ADRMVS

#: Synth seed of every case's scene.
SYNTH_SEED = 99
#: Metres added to d_min and d_max in the `far` case (larger than the synth range's span,
#: so every ground-truth depth lies below d_min).
FAR_SHIFT = 30.0
#: Names left out of the `lite` cases: the U-Net's internal layer outputs.
LITE_DROP = re.compile(r"^stage\d\.reg\.conv\d+$")

#: What the `outputs` case keeps: its inputs and the network's outputs.
OUTPUTS_KEEP = re.compile(r"^(input\..*|depth_ref|stage\d\.(depth|range|confidence))$")

#: name -> synth width and height, crop (h, w) or None, range shift, and what is kept:
#: "all" intermediates, "lite" (all but the U-Net's internal layers) or "outputs" (inputs and
#: outputs only: `tiles`, larger than a default tile window, for the tiled-vs-twin checks).
CASES = {
    "whole": dict(width=32, height=32, crop=None, shift=0.0, keep="all"),
    "corner": dict(width=128, height=64, crop=(32, 32), shift=0.0, keep="lite"),
    "far": dict(width=32, height=32, crop=None, shift=FAR_SHIFT, keep="lite"),
    "tiles": dict(width=256, height=128, crop=None, shift=0.0, keep="outputs"),
}


def randomise_batchnorm(model: nn.Module, seed: int) -> None:
    """Draw every BatchNorm's gamma, beta, running mean and variance from `seed` (module
    order), so folding at export is a real scale and shift."""
    g = torch.Generator().manual_seed(seed + 1)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.modules.batchnorm._BatchNorm):
                c = m.num_features
                m.weight.copy_(0.6 + 0.8 * torch.rand(c, generator=g))
                m.bias.copy_(0.1 * torch.randn(c, generator=g))
                m.running_mean.copy_(0.1 * torch.randn(c, generator=g))
                m.running_var.copy_(0.5 + 1.5 * torch.rand(c, generator=g))


#: Standard deviation of the seeded NCA offset convolutions' weights and biases. The offset
#: conv sees unit normals (mostly close to (0, 0, 1)), so its output is about the sum of nine
#: z-weights plus the bias, N(0, 10 * 0.6^2): on the seeded cases about 7 % of all offsets sit
#: in tanh's saturation (|o| > 0.995 MAX_OFFSET_PX) and the rest spread inside the bound
#: (zero-initialised, they would all be 0).
OFFSET_STD = 0.6
#: Gain on the seeded U-Nets' last layer (`reg.prob.conv`), so the softmax over depth is peaked
#: and each stage's regression moves the depth by a sizeable part of its range (at the default
#: init the probabilities stay within a few per cent of 1 / D and the stage barely moves). At
#: 100 the seeded cases' largest probability per pixel averages 0.18-0.34 (up to 0.99) and the
#: three stages move the depth by about 70, 15 and 3 cm on average (up to 2.3 m, 47 cm and
#: 12 cm).
PROB_GAIN = 100.0


def randomise_offsets_and_logits(model: nn.Module, seed: int) -> None:
    """Give every NCA offset conv random weights (`OFFSET_STD`) and sharpen every U-Net's
    logits (`PROB_GAIN`), drawn from `seed`, so the seeded goldens exercise the offset path
    (offsets at and inside their bound, clamping at the map edge) and peaked probabilities."""
    g = torch.Generator().manual_seed(seed + 2)
    with torch.no_grad():
        for name, m in model.named_modules():
            if isinstance(m, NCAGather) and m.mode == "nca":
                m.offset.weight.copy_(OFFSET_STD * torch.randn(m.offset.weight.shape, generator=g))
                m.offset.bias.copy_(OFFSET_STD * torch.randn(m.offset.bias.shape, generator=g))
            if name.endswith("reg.prob.conv"):
                m.weight.mul_(PROB_GAIN)


def seeded_paper(seed: int) -> ADRMVS:
    torch.manual_seed(seed)
    model = ADRMVS(config_by_name("paper"))
    randomise_batchnorm(model, seed)
    randomise_offsets_and_logits(model, seed)
    return model.eval()


def render(cli: list[str], out: str, width: int, height: int, repo_root: str) -> None:
    cmd = cli + ["synth", "--out", out, "--scenes", "1", "--views", "3",
                 "--seed", str(SYNTH_SEED), "--width", str(width), "--height", str(height)]
    subprocess.run(cmd, cwd=repo_root, check=True, stdout=subprocess.DEVNULL)


def corner_crop(sample: dict, ch: int, cw: int) -> tuple[dict, int, int]:
    """Bottom-right crop of a batch-free full-image sample (K shifted, mono range kept as the
    whole image's, as `WhuDataset` does)."""
    h, w = sample["images"].shape[-2:]
    y0, x0 = h - ch, w - cw
    out = dict(sample)
    for k in ("images", "mono_normal"):
        out[k] = sample[k][..., y0:y0 + ch, x0:x0 + cw].contiguous()
    for k in ("mono_depth", "depth_gt"):
        out[k] = sample[k][y0:y0 + ch, x0:x0 + cw].contiguous()
    k = sample["intrinsics"].clone()
    k[:, 0, 2] -= x0
    k[:, 1, 2] -= y0
    out["intrinsics"] = k
    return out, y0, x0


def sample_from_golden(t: dict) -> dict:
    """The batch-free network input stored in a golden file (its `input.*` tensors)."""
    s = {k: t[f"input.{k}"] for k in ("images", "intrinsics", "extrinsics", "mono_depth",
                                       "mono_range", "mono_normal")}
    for k in ("d_min", "d_max", "interval"):
        s[k] = t[f"input.{k}"].reshape(())
    return s


def case_tensors(model, sample: dict, keep: str) -> dict:
    t = golden_tensors(model, sample)
    if keep == "lite":
        t = {k: v for k, v in t.items() if not LITE_DROP.match(k)}
    elif keep == "outputs":
        t = {k: v for k, v in t.items() if OUTPUTS_KEEP.match(k)}
    return t


def sha256(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def main(argv=None):
    ap = argparse.ArgumentParser(description="Regenerate tests/golden")
    ap.add_argument("--out", required=True, help="output folder (tests/golden)")
    ap.add_argument("--weights", help="exported safetensors; default: seeded paper init")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cli", default="cargo run --release --quiet --bin adr-mvs --",
                    help="command that runs the adr-mvs CLI (from the repository root)")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    here = os.path.dirname(os.path.abspath(__file__))
    repo_root = os.path.dirname(os.path.dirname(here))
    os.makedirs(a.out, exist_ok=True)
    if a.weights:
        # A copy beside the cases keeps each set self-contained (test_golden reruns it).
        weights = os.path.join(a.out, os.path.basename(a.weights))
        if os.path.abspath(a.weights) != os.path.abspath(weights):
            shutil.copyfile(a.weights, weights)
    else:
        weights = os.path.join(a.out, f"paper-seed{a.seed}.safetensors")
        model = seeded_paper(a.seed)
        save_sorted(dict(export_tensors(model)[0]), weights, metadata(model.cfg))
    prefix = os.path.splitext(os.path.basename(weights))[0]
    model, cfg = load_export(weights)
    md = metadata(cfg)
    md.update(mono_inverse="1", weights=os.path.basename(weights))

    manifest = {"weights": os.path.basename(weights), "weights_sha256": sha256(weights),
                "config": cfg.blob_fields(), "synth_seed": SYNTH_SEED,
                "cases": []}
    cli = shlex.split(a.cli)
    with tempfile.TemporaryDirectory() as tmp:
        rendered = {}
        for name, c in CASES.items():
            key = (c["width"], c["height"])
            if key not in rendered:
                d = os.path.join(tmp, f"synth-{key[0]}x{key[1]}")
                render(cli, d, key[0], key[1], repo_root)
                rendered[key] = d
            ds = WhuDataset(rendered[key], 3, crop=None, train=False)
            sample = ds[0]
            y0 = x0 = 0
            if c["crop"]:
                sample, y0, x0 = corner_crop(sample, *c["crop"])
            if c["shift"]:
                sample["d_min"] = sample["d_min"] + c["shift"]
                sample["d_max"] = sample["d_max"] + c["shift"]
            gt = sample.pop("depth_gt")
            t = case_tensors(model, sample, c["keep"])
            path = os.path.join(a.out, f"{prefix}-{name}.safetensors")
            cmd = {**md, "case": name, "crop_y0": str(y0), "crop_x0": str(x0)}
            save_sorted(t, path, cmd)
            h, w = sample["images"].shape[-2:]
            valid = gt[gt > 0]
            manifest["cases"].append({
                "case": name, "file": os.path.basename(path),
                "source": f"adr-mvs synth --scenes 1 --views 3 --seed {SYNTH_SEED} "
                          f"--width {c['width']} --height {c['height']}, scene 0, ref view 0",
                "crop": {"y0": y0, "x0": x0, "height": h, "width": w},
                "size": [h, w], "half_size": [h // 2, w // 2], "views": 3,
                "d_min": float(sample["d_min"]), "d_max": float(sample["d_max"]),
                "range_shift_m": c["shift"],
                "gt_depth_range": [float(valid.min()), float(valid.max())] if valid.numel()
                else None,
                "all_intermediates": c["keep"] == "all", "kept": c["keep"], "tensors": len(t),
                "bytes": os.path.getsize(path), "sha256": sha256(path)})
    # One entry per weights file, so a trained model's set sits beside the seeded one.
    path = os.path.join(a.out, "manifest.json")
    entries = {}
    if os.path.isfile(path):
        with open(path) as f:
            entries = json.load(f)
    entries[prefix] = manifest
    with open(path, "w") as f:
        json.dump(entries, f, indent=1, sort_keys=True)
        f.write("\n")
    print(json.dumps({"out": a.out, "cases": [c["file"] for c in manifest["cases"]]}))


if __name__ == "__main__":
    main()
