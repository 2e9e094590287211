"""Range calibration: shift the bias of every stage's two DPM range heads so the predicted
ranges are wider (or narrower), chosen on the validation set.

    python3 -m adrmvs.calibrate --checkpoint runs/edge-s/last.pt \
        --val-data ../data/synth-val --out runs/edge-s/calibrated.pt [--samples 6]

Why: the range loss's |R - R_gt| term pulls R towards the typical error of D_cur, so a
trained DRP covers the ground truth at only about half of the pixels (measured on the test
preset with the step-600 `edge` model: 45-67 % inside [D_cur - R, D_cur + R] at stage 1),
and a pixel whose truth is outside cannot be recovered by later stages. Scaling R at
inference by 2-3 lowered the error of those images by a third.

How: R = (softplus(r_1) + softplus(r_2)) (d_max - d_min) + floor, and the trained heads sit
where softplus is nearly exponential (R / span ~ 0.1), so adding `beta` to both heads' biases
scales R by about `e^beta` (a few percent less where R is large). That is a plain weight
edit: the network, the export and the kernel are unchanged, and the goldens of the
calibrated model test it like any other. The shift is chosen per stage, stage 1 first, by
the mean absolute error of D_ref over `--samples` validation views spread over the set;
every evaluation is appended to `<out>.jsonl`, and a rerun reuses them (restartable).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import torch

from .data import WhuDataset
from .export import load_checkpoint_model
from .train import validate

#: Range multipliers tried per stage (stage 1 first).
DEFAULT_GRID = ((1.0, 1.5, 2.0, 3.0, 4.0, 6.0), (1.0, 1.5, 2.0, 3.0), (1.0, 1.5, 2.0, 3.0))


def parse_grid(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split(","))


def spread_indices(n: int, k: int) -> list[int]:
    """`k` indices spread evenly over `0..n` (all of them if `k >= n`)."""
    if k >= n:
        return list(range(n))
    return [int(i * n / k) for i in range(k)]


def set_shifts(model, base_biases, shifts) -> None:
    """Both DPM heads of stage k get their trained bias plus `shifts[k]`."""
    with torch.no_grad():
        for stage, base, beta in zip(model.stages(), base_biases, shifts):
            for dpm, b0 in zip((stage.drp.dpm1, stage.drp.dpm2), base):
                dpm.head.bias.copy_(b0 + beta)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description="Calibrate the DRP range heads on validation data")
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--val-data", required=True)
    ap.add_argument("--out", required=True, help="calibrated checkpoint (.pt)")
    ap.add_argument("--samples", type=int, default=6)
    ap.add_argument("--views", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    for k, g in enumerate(DEFAULT_GRID, start=1):
        ap.add_argument(f"--grid{k}", type=parse_grid, default=g,
                        help=f"stage-{k} range multipliers, comma-separated (default "
                             f"{','.join(str(v) for v in g)})")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    model = load_checkpoint_model(args.checkpoint).eval()
    if not model.cfg.use_drp:
        raise SystemExit("the model has no DRP to calibrate")
    base = [tuple(d.head.bias.detach().clone() for d in (s.drp.dpm1, s.drp.dpm2))
            for s in model.stages()]
    ds = WhuDataset(args.val_data, args.views, crop=None, train=False)
    indices = spread_indices(len(ds), args.samples)
    log_path = args.out + ".jsonl"
    seen = {}
    if os.path.isfile(log_path):
        for line in open(log_path):
            rec = json.loads(line)
            if rec.get("indices") == indices:
                seen[tuple(rec["gains"])] = rec["metrics"]
    gains = [1.0, 1.0, 1.0]
    t0 = time.time()
    for k, grid in enumerate((args.grid1, args.grid2, args.grid3)):
        best = None
        for g in grid:
            trial = gains[:k] + [g] + gains[k + 1:]
            key = tuple(trial)
            if key not in seen:
                set_shifts(model, base, [math.log(x) for x in trial])
                seen[key] = validate(model, ds, indices=indices)["model"]
                with open(log_path, "a") as f:
                    f.write(json.dumps({"gains": trial, "indices": indices,
                                        "metrics": seen[key],
                                        "elapsed_s": round(time.time() - t0, 1)}) + "\n")
            m = seen[key]
            print(f"stage {k + 1} gain {g}: MAE {m['mae']:.3f} m, <0.6 m {m['lt_0.6m']:.3f}",
                  flush=True)
            if best is None or m["mae"] < best[1]["mae"]:
                best = (g, m)
        gains[k] = best[0]
    set_shifts(model, base, [math.log(x) for x in gains])
    ck = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    ck["model"] = model.state_dict()
    ck["calibration"] = {"range_gains": gains, "bias_shifts": [math.log(x) for x in gains],
                         "val_data": args.val_data, "indices": indices,
                         "metrics": seen[tuple(gains)], "from": args.checkpoint}
    tmp = args.out + ".tmp"
    torch.save(ck, tmp)
    os.replace(tmp, args.out)
    print(json.dumps({"out": args.out, **ck["calibration"],
                      "uncalibrated": seen.get((1.0, 1.0, 1.0))}))


if __name__ == "__main__":
    main()
