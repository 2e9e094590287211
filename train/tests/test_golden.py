"""The committed golden vectors (tests/golden) are what the current twin produces: regenerate
the seeded export and the `whole` case in memory and compare (stale goldens fail here)."""

import hashlib
import json
import os

import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file

from adrmvs.export import export_tensors, load_export
from adrmvs.make_goldens import CASES, case_tensors, sample_from_golden, seeded_paper

GOLDEN = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "golden")
WEIGHTS = os.path.join(GOLDEN, "paper-seed0.safetensors")
#: Regeneration runs the same code on the same inputs; only thread-count or library rounding
#: can differ.
REL_L2 = 1e-5

#: The sets the manifest must list: the seeded one and the committed trained model's.
REQUIRED_STEMS = ("paper-seed0", "edge")


def rel_l2(got: torch.Tensor, want: torch.Tensor) -> float:
    got, want = got.double(), want.double()
    return float(torch.linalg.vector_norm(got - want) /
                 torch.linalg.vector_norm(want).clamp_min(1e-30))


@pytest.fixture(autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def test_seeded_export_matches_committed_weights():
    got, _ = export_tensors(seeded_paper(0))
    want = load_file(WEIGHTS)
    assert sorted(got) == sorted(want)
    for k in want:
        assert torch.equal(got[k], want[k]), k


def test_batchnorm_folding_is_not_the_identity():
    # The seeded BN statistics must make the folded biases non-zero (conv+BN blocks have no
    # conv bias of their own).
    want = load_file(WEIGHTS)
    assert want["fpn.conv0.0.bias"].abs().max() > 1e-3
    assert want["stage1.reg.conv0.bias"].abs().max() > 1e-3


def _stems():
    # No fallback: a missing manifest fails collection instead of testing fewer sets.
    with open(os.path.join(GOLDEN, "manifest.json")) as f:
        return sorted(json.load(f))


def test_manifest_lists_every_required_set():
    assert set(REQUIRED_STEMS) <= set(_stems())


@pytest.mark.parametrize("stem", _stems())
def test_whole_case_regenerates(stem, monkeypatch):
    # The goldens were made with grid_sample (make_goldens pins it); the compiled sampler
    # rounds differently, by more than this check's tolerance after three stages.
    monkeypatch.setenv("ADRMVS_NCA_SAMPLER", "torch")
    with open(os.path.join(GOLDEN, "manifest.json")) as f:
        man = json.load(f)[stem]
    want = load_file(os.path.join(GOLDEN, f"{stem}-whole.safetensors"))
    model, _ = load_export(os.path.join(GOLDEN, man["weights"]))
    got = case_tensors(model, sample_from_golden(want), CASES["whole"]["keep"])
    assert sorted(got) == sorted(want)
    for k in sorted(want):
        assert got[k].shape == want[k].shape, k
        assert got[k].dtype == want[k].dtype, k
        err = rel_l2(got[k], want[k])
        assert err <= REL_L2, f"{k}: rel. L2 {err:.3g} > {REL_L2}"


@pytest.mark.parametrize("stem", _stems())
def test_manifest_matches_files(stem):
    with open(os.path.join(GOLDEN, "manifest.json")) as f:
        man = json.load(f)[stem]
    assert set(c["case"] for c in man["cases"]) == set(CASES)
    files = [(man["weights"], man["weights_sha256"])]
    files += [(c["file"], c["sha256"]) for c in man["cases"]]
    for name, digest in files:
        with open(os.path.join(GOLDEN, name), "rb") as f:
            assert hashlib.sha256(f.read()).hexdigest() == digest, f"{name} changed"
    for c in man["cases"]:
        with safe_open(os.path.join(GOLDEN, c["file"]), "pt") as f:
            assert f.metadata()["case"] == c["case"]
            assert list(f.get_slice("input.images").get_shape()) == [3, 3, *c["size"]]
    far = next(c for c in man["cases"] if c["case"] == "far")
    assert far["gt_depth_range"][1] < far["d_min"], "far case: GT must lie below d_min"


def test_seeded_set_exercises_every_path():
    """The seeded goldens are worth testing against: NCA offsets reach their bound somewhere
    and spread inside it elsewhere, probabilities are peaked, and every stage moves the depth
    by many centimetres (a stage that returned its input would fail the 1 mm depth checks)."""
    from adrmvs.config import MAX_OFFSET_PX

    for case in ("whole", "corner", "far"):
        t = load_file(os.path.join(GOLDEN, f"paper-seed0-{case}.safetensors"))
        offsets = torch.cat([v.flatten() for k, v in t.items() if k.endswith(".offsets")])
        assert offsets.abs().max() > 0.99 * MAX_OFFSET_PX, case
        inside = (offsets.abs() > 0.1) & (offsets.abs() < 0.9 * MAX_OFFSET_PX)
        assert inside.float().mean() > 0.3, f"{case}: offsets mostly at 0 or at the bound"
        for k in (1, 2, 3):
            peak = t[f"stage{k}.prob"].max(0).values
            d = t[f"stage{k}.prob"].shape[0]
            assert peak.max() > 0.8 and peak.mean() > 2.0 / d, f"{case} stage{k}: flat"
            prev = t["prior.depth"] if k == 1 else t[f"stage{k - 1}.depth"]
            moved = (t[f"stage{k}.depth"] - prev).abs()
            assert moved.mean() > 0.01 and moved.max() > 0.05, f"{case} stage{k}: {moved.mean()}"
