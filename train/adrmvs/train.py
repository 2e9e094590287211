"""Trainer: Adam (0.9, 0.999), lr 1e-3 halved at 50 % and 67 % of the steps (the paper's
epochs 6 and 8 of 12), resumable checkpoints under train/runs/<name>/, validation metrics as
docs/design-notes.md N9, a JSON-lines log in train/runs/<name>/log.jsonl.

    python3 -m adrmvs.train --data DIR --name NAME [--config edge] [--steps N] ...

Resuming: run the same command again; it continues from train/runs/<name>/last.pt (model,
optimiser, scheduler, step, RNG states).

Fine-tuning the range heads only (`--init CKPT --only drp`): the model starts from another
run's checkpoint with a fresh optimiser; every module but the three DRPs is frozen and kept in
eval mode (BatchNorm statistics unchanged), the candidates see R detached, and the loss is the
range terms alone, sum_k L_r^k. The DRP is a few small 2-D layers at half resolution, so a step
costs about one forward pass of the network.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import random
import time
from pathlib import Path

import numpy as np
import torch

from .config import config_by_name
from .data import WhuDataset
from .loss import image_metrics, mean_metrics, total_loss, valid_mask
from .network import ADRMVS
from . import ops

RUNS = Path(__file__).resolve().parent.parent / "runs"


def _log(path: Path, rec: dict) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(rec) + "\n")


def _to(batch, dev):
    return {k: v.to(dev) for k, v in batch.items()}


def pick_device(name: str) -> torch.device:
    """`auto`: the GPU where PyTorch sees one, else the CPU; otherwise the named device."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


@torch.no_grad()
def validate(model, ds, max_samples=None, indices=None):
    """Mean metrics of D_ref and of the scaled mono prior (the baseline) over `ds` (its first
    `max_samples`, or the samples `indices`), the model on whatever device it is on."""
    model.eval()
    dev = next(model.parameters()).device
    per, per_mono, cover = [], [], []
    if indices is None:
        indices = range(len(ds) if max_samples is None else min(len(ds), max_samples))
    for i in indices:
        s = ds[i]
        batch = _to({k: v.unsqueeze(0) for k, v in s.items()}, dev)
        out = model(batch)
        gt = s["depth_gt"]
        d_min, d_max, itv = float(s["d_min"]), float(s["d_max"]), float(s["interval"])
        per.append(image_metrics(out["depth_ref"][0].cpu(), gt, d_min, d_max, itv))
        cover.append(range_coverage(out, gt, d_min, d_max))
        mono = ops.scale_mono_depth(s["mono_depth"], s["mono_range"][0], s["mono_range"][1],
                                    d_min, d_max)
        per_mono.append(image_metrics(mono, gt, d_min, d_max, itv))
    model_metrics = mean_metrics(per)
    # Images without valid pixels (NaN) are left out, as in mean_metrics.
    model_metrics["coverage"] = [
        sum(c[k] for c in cover if c[k] == c[k]) / max(1, sum(c[k] == c[k] for c in cover))
        for k in range(3)]
    return {"model": model_metrics, "mono_prior": mean_metrics(per_mono)}


def range_coverage(out, gt, d_min, d_max):
    """Per stage, the share of valid half-resolution pixels whose ground truth lies inside
    the stage's range, |D_gt - D_cur| < R (NaN without valid pixels)."""
    gt_half = ops.subsample2(gt.unsqueeze(0))[0]
    m = valid_mask(gt_half.unsqueeze(0), torch.tensor([d_min]), torch.tensor([d_max]))[0]
    n = int(m.sum())
    shares = []
    for d_cur, r in zip(out["d_cur"], out["ranges"]):
        inside = (gt_half - d_cur[0].cpu()).abs() < r[0].cpu()
        shares.append(float(inside[m].double().mean()) if n else float("nan"))
    return shares


def set_train_mode(model, only):
    """Train mode for what is trained; with `only == "drp"` every other module stays in eval
    mode so its BatchNorm statistics do not move."""
    if only == "drp":
        model.eval()
        for st in model.stages():
            st.drp.train()
    else:
        model.train()


def save_ckpt(path: Path, model, opt, sched, step, args):
    tmp = path.with_suffix(".tmp")
    torch.save({
        "model": model.state_dict(),
        "optimizer": opt.state_dict(),
        "scheduler": sched.state_dict(),
        "step": step,
        "config": dataclasses.asdict(model.cfg),
        "args": vars(args),
        "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
                "python": random.getstate()},
    }, tmp)
    os.replace(tmp, path)


def build_parser():
    ap = argparse.ArgumentParser(description="Train the ADR-MVS twin")
    ap.add_argument("--data", required=True, help="WHU-layout training root")
    ap.add_argument("--val-data", help="WHU-layout validation root (default: none)")
    ap.add_argument("--name", required=True, help="run folder under the runs root")
    ap.add_argument("--runs-root", default=str(RUNS),
                    help="where run folders live (default: train/runs/)")
    ap.add_argument("--device", default="cpu",
                    help="cpu, cuda, cuda:N or auto (the GPU if PyTorch sees one)")
    ap.add_argument("--max-minutes", type=float, default=None,
                    help="stop (with a checkpoint) once this much wall time has passed; the "
                         "same command resumes")
    ap.add_argument("--config", default="edge", choices=["edge", "paper"])
    ap.add_argument("--no-drp", action="store_true", help="ablation: fixed predefined ranges")
    ap.add_argument("--gca", action="store_true", help="ablation: GoMVS GCA instead of NCA")
    ap.add_argument("--no-ndr", action="store_true", help="ablation: bilinear upsampling only")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--views", type=int, default=3)
    ap.add_argument("--crop", type=int, nargs=2, default=[128, 256], metavar=("H", "W"))
    ap.add_argument("--val-crop", type=int, nargs=2, default=None, metavar=("H", "W"))
    ap.add_argument("--ckpt-every", type=int, default=100)
    ap.add_argument("--val-every", type=int, default=500)
    ap.add_argument("--val-samples", type=int, default=None)
    ap.add_argument("--log-every", type=int, default=10)
    ap.add_argument("--max-samples", type=int, default=None,
                    help="use only the first N training samples (overfitting checks)")
    ap.add_argument("--fixed-crop", action="store_true",
                    help="centred instead of random training crops (overfitting checks)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--init", help="start from this checkpoint's weights (fresh optimiser)")
    ap.add_argument("--only", choices=["drp"],
                    help="train only these modules (drp: the range heads, loss sum_k L_r^k)")
    ap.add_argument("--grad-clip", type=float, default=10.0)
    ap.add_argument("--learn-range-shift", action="store_true",
                    help="learn a per-stage shift of the range heads from the depth losses "
                         "only (drp.py), instead of calibrating the ranges after training")
    ap.add_argument("--range-shift-lr", type=float, default=1e-2,
                    help="learning rate of the learned range shifts (with --learn-range-shift)")
    ap.add_argument("--range-shift-init", type=float, nargs=3, default=None,
                    metavar=("S1", "S2", "S3"),
                    help="start values of the learned range shifts (with --learn-range-shift; "
                         "default 0). ln(g) starts a stage at a calibration gain g, e.g. "
                         "2.7726 for 16; --range-shift-lr 0 then keeps it fixed")
    ap.add_argument("--range-quantile", type=float, nargs=3, default=[0.5, 0.5, 0.5],
                    metavar=("Q1", "Q2", "Q3"),
                    help="per-stage quantile of the range loss (0.5: the paper's |R - R_gt|; "
                         "higher: ranges that hold the ground truth more often)")
    return ap


def main(argv=None):
    args = build_parser().parse_args(argv)
    torch.set_num_threads(args.threads)
    dev = pick_device(args.device)
    run = Path(args.runs_root) / args.name
    run.mkdir(parents=True, exist_ok=True)
    log = run / "log.jsonl"
    if args.learn_range_shift and args.no_drp:
        raise SystemExit("--learn-range-shift needs a model with DRP")
    if args.range_shift_init is not None and not args.learn_range_shift:
        raise SystemExit("--range-shift-init needs --learn-range-shift")
    cfg = config_by_name(args.config, use_drp=not args.no_drp,
                         aggregation="gca" if args.gca else "nca", use_ndr=not args.no_ndr,
                         learned_range_shift=args.learn_range_shift)
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    random.seed(args.seed)
    model = ADRMVS(cfg)
    if args.init:
        model.load_state_dict(torch.load(args.init, map_location="cpu",
                                         weights_only=False)["model"])
    if args.range_shift_init is not None:
        # A fresh start only: a resumed run takes its shifts from last.pt below.
        with torch.no_grad():
            for st, s0 in zip(model.stages(), args.range_shift_init):
                st.drp.shift.fill_(s0)
    model.to(dev)
    params = list(model.parameters())
    if args.only == "drp":
        if not cfg.use_drp:
            raise SystemExit("--only drp needs a model with DRP")
        model.range_grad_to_matcher = False
        params = [p for st in model.stages() for p in st.drp.parameters()]
        drp_ids = {id(p) for p in params}
        for p in model.parameters():
            p.requires_grad_(id(p) in drp_ids)
    # The range shifts move the ranges by a factor e^s: their own, larger step, so they can
    # travel the factors of 10 or so the calibration found within a short run.
    shift_ids = {id(st.drp.shift) for st in model.stages()
                 if cfg.use_drp and st.drp.shift is not None}
    groups = [{"params": [p for p in params if id(p) not in shift_ids]}]
    if shift_ids:
        groups.append({"params": [p for p in params if id(p) in shift_ids],
                       "lr": args.range_shift_lr})
    opt = torch.optim.Adam(groups, lr=args.lr, betas=(0.9, 0.999))
    milestones = [int(args.steps * 0.5), int(args.steps * 8 / 12)]
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones, gamma=0.5)
    step = 0
    last = run / "last.pt"
    if last.exists():
        ck = torch.load(last, map_location="cpu", weights_only=False)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        step = ck["step"]
        torch.set_rng_state(ck["rng"]["torch"])
        np.random.set_state(ck["rng"]["numpy"])
        random.setstate(ck["rng"]["python"])
        _log(log, {"event": "resume", "step": step, "device": str(dev)})
    else:
        _log(log, {"event": "start", "config": dataclasses.asdict(cfg), "args": vars(args),
                   "device": str(dev)})
    ds = WhuDataset(args.data, args.views, crop=tuple(args.crop), train=not args.fixed_crop,
                    seed=args.seed + step)
    if args.max_samples:
        ds.samples = ds.samples[: args.max_samples]
    val = (WhuDataset(args.val_data, args.views,
                      crop=tuple(args.val_crop) if args.val_crop else None, train=False)
           if args.val_data else None)
    gen = torch.Generator().manual_seed(args.seed + step)
    loader = torch.utils.data.DataLoader(ds, batch_size=args.batch, shuffle=True,
                                         generator=gen, num_workers=0, drop_last=True)
    set_train_mode(model, args.only)
    t0 = time.time()
    deadline = None if args.max_minutes is None else t0 + 60.0 * args.max_minutes
    stopped = False
    while step < args.steps and not stopped:
        for batch in loader:
            if step >= args.steps:
                break
            if deadline is not None and time.time() >= deadline:
                # Out of wall time: keep the progress; the same command resumes from here.
                save_ckpt(last, model, opt, sched, step, args)
                _log(log, {"event": "time budget", "step": step, "elapsed_s": time.time() - t0})
                stopped = True
                break
            batch = _to(batch, dev)
            out = model(batch)
            loss, terms = total_loss(out, batch, use_drp=cfg.use_drp, ranges_only=args.only == "drp",
                                     range_quantiles=args.range_quantile)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            gn = torch.nn.utils.clip_grad_norm_(params, args.grad_clip)
            opt.step()
            sched.step()
            step += 1
            if step % args.log_every == 0 or step == 1:
                rec = {"step": step, "loss": float(loss.detach()), **terms, "grad_norm": float(gn),
                       "lr": opt.param_groups[0]["lr"], "elapsed_s": time.time() - t0}
                if shift_ids:
                    rec["range_shifts"] = [float(st.drp.shift.detach()) for st in model.stages()]
                _log(log, rec)
            if step % args.ckpt_every == 0 or step == args.steps:
                save_ckpt(last, model, opt, sched, step, args)
                save_ckpt(run / f"ckpt_{step:06d}.pt", model, opt, sched, step, args)
            if val is not None and (step % args.val_every == 0 or step == args.steps):
                _log(log, {"step": step, "val": validate(model, val, args.val_samples)})
                set_train_mode(model, args.only)
    if not stopped:
        _log(log, {"event": "done", "step": step, "elapsed_s": time.time() - t0})
    return run


if __name__ == "__main__":
    main()
