"""Loss terms and metrics on hand-made cases."""

import math

import torch

from adrmvs.loss import (depth_loss, image_metrics, mean_metrics, range_loss, total_loss,
                         valid_mask)
from adrmvs.ops import subsample2


def test_range_loss_hand_case():
    d_cur = torch.tensor([[[100.0, 100.0, 100.0]]])
    gt = torch.tensor([[[103.0, 100.5, 90.0]]])
    r = torch.tensor([[[2.0, 1.0, 4.0]]])
    mask = torch.ones_like(gt, dtype=torch.bool)
    # px0: err 3, outside by 1 -> 1^2 + |2 - 3| = 2; px1: inside -> |1 - 0.5| = 0.5;
    # px2: err 10, outside by 6 -> 36 + 6 = 42
    assert abs(float(range_loss(r, d_cur, gt, mask)) - (2 + 0.5 + 42) / 3) < 1e-5
    mask[0, 0, 2] = False
    assert abs(float(range_loss(r, d_cur, gt, mask)) - (2 + 0.5) / 2) < 1e-5


def test_range_loss_quantile_weights_under_and_over_coverage():
    d_cur = torch.tensor([[[100.0, 100.0]]])
    gt = torch.tensor([[[101.0, 100.5]]])
    r = torch.tensor([[[1.5, 0.25]]])
    mask = torch.ones_like(gt, dtype=torch.bool)
    # q = 0.5 is the paper's |R - R_gt|: px0 inside, |1.5 - 1| = 0.5; px1 outside by 0.25
    # -> 0.0625 + 0.25.
    paper = (0.5 + 0.0625 + 0.25) / 2
    assert abs(float(range_loss(r, d_cur, gt, mask)) - paper) < 1e-6
    assert abs(float(range_loss(r, d_cur, gt, mask, 0.5)) - paper) < 1e-6
    # q = 0.9: over-coverage costs 2 (1 - q) = 0.2 per metre, under-coverage 2 q = 1.8.
    want = (0.2 * 0.5 + 0.0625 + 1.8 * 0.25) / 2
    assert abs(float(range_loss(r, d_cur, gt, mask, 0.9)) - want) < 1e-6
    # Its minimiser over a constant R is the q-quantile of the errors (no outside term when R
    # covers them all, so compare R at the quantile with R just around it).
    errs = torch.linspace(0.0, 1.0, 101).view(1, 1, -1)
    m = torch.ones_like(errs, dtype=torch.bool)
    zero = torch.zeros_like(errs)
    loss_at = lambda v: float(range_loss(torch.full_like(errs, v), zero, errs, m, 0.9))
    assert loss_at(0.9) < loss_at(0.8) and loss_at(0.9) < loss_at(1.0)
    for q in (0.0, 1.0):
        try:
            range_loss(r, d_cur, gt, mask, q)
        except ValueError:
            continue
        raise AssertionError(f"quantile {q} accepted")


def test_depth_loss_is_masked_smooth_l1():
    pred = torch.tensor([[[0.0, 0.5, 3.0, 100.0]]])
    gt = torch.zeros_like(pred)
    mask = torch.tensor([[[True, True, True, False]]])
    assert abs(float(depth_loss(pred, gt, mask)) - (0 + 0.125 + 2.5) / 3) < 1e-6


def test_valid_mask_uses_range_and_zero():
    gt = torch.tensor([[[0.0, 9.0, 10.0, 15.0, 20.0, 21.0, float("nan")]]])
    m = valid_mask(gt, torch.tensor([10.0]), torch.tensor([20.0]))
    assert m.tolist() == [[[False, False, True, True, True, False, False]]]


def test_metrics_hand_case():
    gt = torch.tensor([[500.0, 500.0, 500.0, 500.0], [500.0, 0.0, 700.0, 500.0]])
    est = gt + torch.tensor([[0.1, -0.25, 0.5, 20.0], [0.7, 3.0, 0.0, -0.05]])
    m = image_metrics(est, gt, 450.0, 600.0, 0.1)
    # mask drops the 0 and the 700 pixel: errors 0.1 0.25 0.5 20 0.7 0.05; MAE drops 20 (>= 10 m)
    assert m["pixels"] == 6
    assert abs(m["mae"] - (0.1 + 0.25 + 0.5 + 0.7 + 0.05) / 5) < 1e-4
    assert abs(m["lt_0.6m"] - 4 / 6) < 1e-9
    assert abs(m["lt_3int"] - 3 / 6) < 1e-9  # < 0.3 m: 0.1, 0.25, 0.05
    avg = mean_metrics([m, {"mae": 1.0, "lt_0.6m": 0.0, "lt_3int": 0.0, "pixels": 3}])
    assert abs(avg["mae"] - (m["mae"] + 1.0) / 2) < 1e-9 and avg["images"] == 2
    empty = image_metrics(est, torch.zeros_like(gt), 450.0, 600.0, 0.1)
    assert math.isnan(empty["mae"])


def test_only_the_depth_losses_train_a_learned_range_shift():
    from adrmvs.config import EDGE
    from adrmvs.network import ADRMVS
    from adrmvs.synthetic import plane_sample

    torch.manual_seed(5)
    model = ADRMVS(EDGE.with_(learned_range_shift=True))
    batch = plane_sample(1, 3, 32, 64, seed=6)
    out = model(batch)
    # The range loss compares R without the shift (at shift 0 the two are equal).
    for r, raw in zip(out["ranges"], out["ranges_for_loss"]):
        assert torch.allclose(r, raw)
    _, terms = total_loss(out, batch)
    shifts = [st.drp.shift for st in model.stages()]
    range_terms = sum(range_loss(out["ranges_for_loss"][k], out["d_cur"][k],
                                 subsample2(batch["depth_gt"].float()),
                                 valid_mask(subsample2(batch["depth_gt"].float()),
                                            batch["d_min"].float(), batch["d_max"].float()))
                      for k in range(3))
    g_range = torch.autograd.grad(range_terms, shifts, retain_graph=True, allow_unused=True)
    assert all(g is None or float(g.abs()) == 0.0 for g in g_range)
    total, _ = total_loss(out, batch)
    g_total = torch.autograd.grad(total, shifts, allow_unused=True)
    assert any(g is not None and float(g.abs()) > 0.0 for g in g_total)
