"""Wall time of training steps (forward, backward, Adam) of a fresh model on real crops.

    python3 -m adrmvs.step_time --data ../data/synth-train [--crop 128 256] [--threads 2]

Prints the mean forward and backward seconds over `--steps` steps after `--warmup` steps (the
first steps allocate). The figures of train/runs/README.md for the threaded NCA sampler come
from this with the defaults.
"""

from __future__ import annotations

import argparse
import time

import torch

from .config import config_by_name
from .data import WhuDataset
from .loss import total_loss
from .network import ADRMVS


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description="Time training steps")
    ap.add_argument("--data", required=True, help="WHU-layout training root")
    ap.add_argument("--config", default="edge", choices=["edge", "paper"])
    ap.add_argument("--crop", type=int, nargs=2, default=[128, 256], metavar=("H", "W"))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--steps", type=int, default=4)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = ADRMVS(config_by_name(args.config)).train()
    ds = WhuDataset(args.data, 3, crop=tuple(args.crop), train=True, seed=0)
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    fwd, bwd = [], []
    for i in range(args.warmup + args.steps):
        batch = {k: v.unsqueeze(0) for k, v in ds[i % len(ds)].items()}
        t0 = time.perf_counter()
        out = model(batch)
        t1 = time.perf_counter()
        loss, _ = total_loss(out, batch, use_drp=model.cfg.use_drp)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        t2 = time.perf_counter()
        if i >= args.warmup:
            fwd.append(t1 - t0)
            bwd.append(t2 - t1)
    n = len(fwd)
    print(f"{n} steps, crop {args.crop[0]}x{args.crop[1]}, {args.threads} threads: "
          f"forward {sum(fwd) / n:.2f} s, backward + Adam {sum(bwd) / n:.2f} s, "
          f"step {(sum(fwd) + sum(bwd)) / n:.2f} s")


if __name__ == "__main__":
    main()
