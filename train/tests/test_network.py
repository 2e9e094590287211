"""Shapes for both configurations, determinism, ablation switches, gradients."""

import pytest
import torch

from adrmvs.config import EDGE, PAPER, config_by_name
from adrmvs.network import ADRMVS
from adrmvs.synthetic import plane_sample


def run(cfg, seed=0, sample_seed=0, named=True):
    torch.manual_seed(seed)
    model = ADRMVS(cfg).eval()
    with torch.no_grad():
        return model(plane_sample(1, 3, 32, 64, seed=sample_seed), named=named)


@pytest.mark.parametrize("cfg", [PAPER, EDGE], ids=["paper", "edge"])
def test_shapes(cfg):
    out = run(cfg)
    nm = out["named"]
    f, h, w = cfg.feature_channels, 16, 32
    assert out["depth_ref"].shape == (1, 32, 64)
    assert out["confidence"].shape == (1, h, w)
    assert nm["features"].shape == (1, 3, f, h, w)
    for k, d in enumerate(cfg.candidates, start=1):
        assert nm[f"stage{k}.range"].shape == (1, h, w)
        assert nm[f"stage{k}.candidates"].shape == (1, d, h, w)
        assert nm[f"stage{k}.drp.f_d"].shape == (1, cfg.drp_channels, h, w)
        assert nm[f"stage{k}.similarity"].shape == (1, 2, d, h, w)
        assert nm[f"stage{k}.cost"].shape == (1, d, h, w)
        assert nm[f"stage{k}.reg.conv0"].shape == (1, cfg.unet_base_channels, d, h, w)
        assert nm[f"stage{k}.reg.conv5"].shape == (1, 8 * cfg.unet_base_channels, d, h // 8, w // 8)
        assert nm[f"stage{k}.reg.conv0.offsets"].shape == (1, 18, h, w)
        assert nm[f"stage{k}.prob"].shape == (1, d, h, w)
        assert torch.allclose(nm[f"stage{k}.prob"].sum(1), torch.ones(1, h, w), atol=1e-5)
        assert (nm[f"stage{k}.range"] > 0).all()
        assert nm[f"stage{k}.depth"].shape == (1, h, w)
    assert nm["view_weights"].shape == (1, 2, h, w)
    for v in nm.values():
        assert torch.isfinite(v).all()
    # candidates span [D_cur - R, D_cur + R] uniformly
    c1 = nm["stage1.candidates"]
    assert torch.allclose(c1[:, 0], nm["prior.depth"] - nm["stage1.range"], atol=1e-3)
    assert torch.allclose(c1[:, -1], nm["prior.depth"] + nm["stage1.range"], atol=1e-3)


def test_determinism_same_seed_same_output():
    a = run(EDGE, seed=3)
    b = run(EDGE, seed=3)
    c = run(EDGE, seed=4)
    assert torch.equal(a["depth_ref"], b["depth_ref"])
    for k in a["named"]:
        assert torch.equal(a["named"][k], b["named"][k]), k
    assert not torch.equal(a["named"]["features"], c["named"]["features"])


@pytest.mark.parametrize("abl", [dict(use_drp=False), dict(aggregation="gca"), dict(use_ndr=False)],
                         ids=["no_drp", "gca", "no_ndr"])
def test_ablations(abl):
    cfg = config_by_name("edge", **abl)
    out = run(cfg)
    nm = out["named"]
    assert out["depth_ref"].shape == (1, 32, 64)
    if not cfg.use_drp:
        c = nm["stage1.candidates"][0, :, 0, 0]
        assert abs(float(c[0]) - 510.0) < 1e-3 and abs(float(c[-1]) - 590.0) < 1e-3
        assert not any(k.startswith("stage1.drp") for k in nm)
        s2 = nm["stage2.candidates"]
        step = (80.0 / 192) * 2.0 * 32 / 31  # (D/2) r delta on each side, D samples
        assert torch.allclose(s2[:, 1] - s2[:, 0], torch.full_like(s2[:, 0], step), atol=1e-3)
    if cfg.aggregation == "gca":
        assert "stage1.reg.conv0.offsets" not in nm and "stage1.reg.conv0.omega" not in nm
    if not cfg.use_ndr:
        assert torch.equal(nm["depth_ref"], nm["ndr.depth_up"])


def test_gradients_reach_drp_offsets_and_features():
    from adrmvs.loss import total_loss

    torch.manual_seed(0)
    model = ADRMVS(EDGE).train()
    s = plane_sample(1, 3, 32, 64)
    loss, terms = total_loss(model(s), s)
    loss.backward()
    assert torch.isfinite(loss)
    assert model.stage1.drp.dpm1.head.weight.grad.abs().sum() > 0
    assert model.stage1.reg.conv0.gather.offset.weight.grad.abs().sum() > 0
    assert model.fpn.conv0[0].conv.weight.grad.abs().sum() > 0
    assert model.ndr.r1.weight.grad.abs().sum() > 0
