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
