"""Range calibration (adrmvs/calibrate.py): a head-bias shift scales the predicted ranges."""

import math

import torch

from adrmvs.calibrate import set_shifts, spread_indices
from adrmvs.config import config_by_name
from adrmvs.network import ADRMVS


def test_spread_indices_cover_the_set():
    assert spread_indices(24, 6) == [0, 4, 8, 12, 16, 20]
    assert spread_indices(3, 6) == [0, 1, 2]


def test_bias_shift_scales_the_range_by_about_its_exponential():
    torch.manual_seed(0)
    model = ADRMVS(config_by_name("edge")).eval()
    base = [tuple(d.head.bias.detach().clone() for d in (s.drp.dpm1, s.drp.dpm2))
            for s in model.stages()]
    g = torch.Generator().manual_seed(1)
    n_d = torch.nn.functional.normalize(torch.randn(1, 3, 16, 16, generator=g), dim=1)
    n_m = torch.nn.functional.normalize(torch.randn(1, 3, 16, 16, generator=g), dim=1)
    d_min, d_max, itv = torch.tensor([500.0]), torch.tensor([540.0]), torch.tensor([0.1])
    floor = 1e-3 * 0.1

    def ranges():
        with torch.no_grad():
            return [s.drp(n_d, n_m, d_min, d_max, itv) - floor for s in model.stages()]

    r1 = ranges()
    set_shifts(model, base, [math.log(2.0), 0.0, math.log(3.0)])
    r2 = ranges()
    # softplus(x + ln a) = ln(1 + a e^x): a times softplus(x) where softplus is small, a little
    # less where it is not (R / span ~ 0.1 here).
    ratio = [(b / a) for a, b in zip(r1, r2)]
    assert 1.7 < float(ratio[0].min()) and float(ratio[0].max()) <= 2.0
    assert torch.allclose(ratio[1], torch.ones_like(ratio[1]))
    assert 2.4 < float(ratio[2].min()) and float(ratio[2].max()) <= 3.0
    # Shifts are relative to the trained biases, not cumulative.
    set_shifts(model, base, [0.0, 0.0, 0.0])
    assert all(torch.equal(a, b) for a, b in zip(r1, ranges()))
