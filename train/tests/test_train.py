"""The trainer's wall-time budget, resume and runs root (adrmvs/train.py), as the GPU script
scripts/device-train.sh uses them, on a tiny in-memory dataset."""

import json

import torch

import adrmvs.train as train
from adrmvs.synthetic import plane_sample


class PlaneSet(torch.utils.data.Dataset):
    """Two unbatched plane samples in place of a WHU folder."""

    def __init__(self, *args, **kwargs):
        self.samples = [0, 1]

    def __len__(self):
        return len(self.samples)

    def __getitem__(self, i):
        return {k: v[0] for k, v in plane_sample(h=32, w=64, seed=i).items()}


def _events(log):
    return [json.loads(line) for line in open(log)]


def test_time_budget_stops_with_a_checkpoint_and_the_same_command_resumes(tmp_path, monkeypatch):
    monkeypatch.setattr(train, "WhuDataset", PlaneSet)
    args = ["--data", "unused", "--name", "t", "--runs-root", str(tmp_path), "--config",
            "edge", "--crop", "32", "64", "--threads", "1", "--device", "cpu",
            "--ckpt-every", "1000"]
    # No time at all: stopped before the first step, with a checkpoint at step 0.
    run = train.main(args + ["--steps", "2", "--max-minutes", "0"])
    assert run == tmp_path / "t"
    last = run / "last.pt"
    assert torch.load(last, map_location="cpu", weights_only=False)["step"] == 0
    ev = _events(run / "log.jsonl")
    assert ev[0]["event"] == "start" and ev[0]["device"] == "cpu"
    assert ev[-1]["event"] == "time budget" and ev[-1]["step"] == 0
    # The same command without the budget resumes and finishes.
    train.main(args + ["--steps", "2"])
    ev = _events(run / "log.jsonl")
    assert any(e.get("event") == "resume" and e["step"] == 0 for e in ev)
    assert ev[-1]["event"] == "done" and ev[-1]["step"] == 2
    assert torch.load(last, map_location="cpu", weights_only=False)["step"] == 2


def test_auto_device_is_the_gpu_only_where_there_is_one():
    want = "cuda" if torch.cuda.is_available() else "cpu"
    assert train.pick_device("auto").type == want
    assert train.pick_device("cpu").type == "cpu"


def test_range_shifts_start_where_asked_and_a_zero_rate_keeps_them(tmp_path, monkeypatch):
    monkeypatch.setattr(train, "WhuDataset", PlaneSet)
    args = ["--data", "unused", "--runs-root", str(tmp_path), "--config", "edge", "--crop",
            "32", "64", "--threads", "1", "--device", "cpu", "--steps", "2", "--log-every",
            "1", "--learn-range-shift", "--range-shift-init", "2.7726", "0.5", "-0.25"]
    fixed = train.main(args + ["--name", "fixed", "--range-shift-lr", "0"])
    ck = torch.load(fixed / "last.pt", map_location="cpu", weights_only=False)
    shifts = [float(ck["model"][f"stage{k}.drp.shift"]) for k in (1, 2, 3)]
    assert shifts == [float(torch.tensor(v)) for v in (2.7726, 0.5, -0.25)]
    logged = [e["range_shifts"] for e in _events(fixed / "log.jsonl") if "range_shifts" in e]
    assert logged and all(abs(a - b) < 1e-6 for a, b in zip(logged[-1], shifts))
    # With a learning rate the depth losses move them from there.
    moving = train.main(args + ["--name", "moving", "--range-shift-lr", "0.1"])
    ck = torch.load(moving / "last.pt", map_location="cpu", weights_only=False)
    moved = [float(ck["model"][f"stage{k}.drp.shift"]) for k in (1, 2, 3)]
    assert max(abs(a - b) for a, b in zip(moved, shifts)) > 1e-3


def test_range_shift_init_needs_learned_shifts(tmp_path):
    import pytest

    with pytest.raises(SystemExit, match="needs --learn-range-shift"):
        train.main(["--data", "unused", "--name", "x", "--runs-root", str(tmp_path),
                    "--range-shift-init", "1", "0", "0"])
