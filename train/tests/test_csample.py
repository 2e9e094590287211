"""The compiled NCA sampler (adrmvs/csample.py) against PyTorch's grid_sample in float64:
outputs and the gradients of all four inputs, at awkward shapes, over every way the work is
split across threads, with corners and depth taps outside the volume and non-finite
coordinates; then a whole NCA layer and a training step with either sampler."""

import pytest
import torch

from adrmvs import csample, ops
from adrmvs.config import config_by_name
from adrmvs.loss import total_loss
from adrmvs.nca import Level, NCAConv
from adrmvs.network import ADRMVS
from adrmvs.synthetic import plane_sample

pytestmark = pytest.mark.skipif(not csample.available(),
                                reason=f"no compiled sampler: {csample.load_error()}")


def reference(vol, px, py, tau):
    """grid_sample (trilinear, zeros, align_corners) at the same voxel coordinates."""
    b, c, d, h, w = vol.shape
    m = px.shape[1]
    gx = ops._norm_coord(px, w).unsqueeze(1).expand(b, d, m)
    gy = ops._norm_coord(py, h).unsqueeze(1).expand(b, d, m)
    grid = torch.stack((gx, gy, ops._norm_coord(tau, d)), dim=-1).reshape(b, -1, 3)
    return ops.grid_sample_3d_threaded(vol, grid).reshape(b, c, d, m)


def inputs(b, c, d, h, w, m, seed, spread=1.5):
    """Positions scattered over the map and a little past it (corners outside), depth
    coordinates from below 0 to above d - 1, kept away from integers so the two samplers
    pick the same cell (their coordinates differ by rounding)."""
    g = torch.Generator().manual_seed(seed)
    vol = torch.randn(b, c, d, h, w, generator=g)
    px = torch.rand(b, m, generator=g) * (w - 1 + 2 * spread) - spread
    py = torch.rand(b, m, generator=g) * (h - 1 + 2 * spread) - spread
    tau = torch.rand(b, d, m, generator=g) * (d + 3) - 2
    for t in (px, py, tau):
        frac = t - t.floor()
        t += torch.where(frac < 0.02, 0.05, 0.0) - torch.where(frac > 0.98, 0.05, 0.0)
    # Exact borders, where the upper corner is outside with weight 0.
    px[:, 0], py[:, 0] = w - 1, h - 1
    px[:, 1], py[:, 1] = 0.0, 0.0
    return vol, px, py, tau


def grads(f, vol, px, py, tau, gout):
    leaves = [t.detach().clone().requires_grad_() for t in (vol, px, py, tau)]
    out = f(*leaves)
    (out * gout).sum().backward()
    return [out.detach()] + [t.grad for t in leaves]


def assert_close(got, want, what, tol=2e-5):
    scale = want.abs().max().clamp_min(1e-6)
    err = ((got.double() - want).abs().max() / scale).item()
    assert err <= tol, f"{what}: max error {err:.3g} of the largest value"


SHAPES = [  # (b, c, d, h, w, m)
    (1, 1, 8, 5, 7, 33),
    (1, 3, 5, 4, 9, 17),
    (2, 5, 7, 6, 3, 29),
    (1, 16, 3, 2, 2, 11),
    (1, 2, 48, 8, 16, 200),
]


@pytest.mark.parametrize("threads", [1, 2, 3])
@pytest.mark.parametrize("shape", SHAPES)
def test_outputs_and_gradients_match_grid_sample(shape, threads):
    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        vol, px, py, tau = inputs(*shape, seed=sum(shape))
        gout = torch.randn(shape[0], shape[1], shape[2], shape[5],
                           generator=torch.Generator().manual_seed(7))
        want = grads(reference, vol.double(), px.double(), py.double(), tau.double(),
                     gout.double())
        got = grads(csample.sample, vol, px, py, tau, gout)
    finally:
        torch.set_num_threads(old)
    for name, g, r in zip(("output", "d vol", "d px", "d py", "d tau"), got, want):
        assert g.dtype == torch.float32
        assert_close(g, r, name)


def test_non_finite_coordinates_give_zero_samples_and_gradients():
    vol, px, py, tau = inputs(1, 2, 6, 4, 5, 12, seed=3)
    px[0, 2] = float("nan")
    py[0, 3] = float("inf")
    tau[0, :, 4] = float("nan")
    tau[0, 1, 5] = float("-inf")
    tau[0, 2, 6] = 1e30  # finite, far past the volume
    gout = torch.ones(1, 2, 6, 12)
    out, gv, gx, gy, gt = grads(csample.sample, vol, px, py, tau, gout)
    assert torch.isfinite(out).all() and torch.isfinite(gv).all()
    assert (out[0, :, :, 2:5] == 0).all() and (out[0, :, 1, 5] == 0).all()
    assert (out[0, :, 2, 6] == 0).all()
    assert gx[0, 2] == 0 and gy[0, 3] == 0 and (gt[0, :, 4] == 0).all()
    # The other samples are untouched by their neighbours' bad coordinates.
    keep = [0, 1] + list(range(7, 12))
    want = reference(vol.double(), px.double(), py.double(), tau.double())
    assert_close(out[..., keep], want[..., keep], "finite samples")


def test_zero_padding_along_depth():
    """A depth coordinate in (-1, 0) blends zero with the first plane, one in (d-1, d) the
    last plane with zero; farther out the sample is zero."""
    vol = torch.ones(1, 1, 4, 2, 2)
    px = torch.tensor([[0.0, 0.0, 0.0, 0.0]])
    py = px.clone()
    tau = torch.tensor([[-0.25, 3.5, -1.5, 4.2]]).expand(1, 4, 4).contiguous()
    out = csample.sample(vol, px, py, tau)[0, 0, 0]
    assert torch.allclose(out, torch.tensor([0.75, 0.5, 0.0, 0.0]))


def level(b, h, w, feat, seed):
    g = torch.Generator().manual_seed(seed)
    n = torch.randn(b, 3, h, w, generator=g)
    n[:, 2] = n[:, 2].abs() + 1.0
    return Level(start=torch.rand(b, h, w, generator=g) * 0.5,
                 step=0.02 + 0.01 * torch.rand(b, h, w, generator=g),
                 normal=n / n.norm(dim=1, keepdim=True),
                 feat=torch.randn(b, feat, h, w, generator=g),
                 k=torch.tensor([[[30.0, 0, 7.5], [0, 30.0, 5.5], [0, 0, 1]]]).expand(b, 3, 3),
                 d_base=torch.full((b,), 500.0))


@pytest.mark.parametrize("mode,stride,up", [("nca", 1, False), ("nca", 2, False),
                                            ("gca", 1, False), ("nca", 1, True)])
def test_nca_layer_is_the_same_with_either_sampler(monkeypatch, mode, stride, up):
    """A whole layer (offsets, ratios, omega, conv) forward and backward, compiled sampler
    against grid_sample, with the offsets trained away from zero."""
    torch.manual_seed(0)
    layer = NCAConv(3, 4, stride, mode, up=up).double().float()
    if mode == "nca":
        with torch.no_grad():
            layer.gather.offset.weight.normal_(0.0, 0.3)
    lv = level(1, 12, 16, 5, seed=1)
    x0 = torch.randn(1, 3, 8, 12, 16)

    def run():
        x = x0.clone().requires_grad_()
        layer.zero_grad()
        y = layer(x, lv)
        (y * torch.linspace(-1, 1, y.numel()).view_as(y)).sum().backward()
        return [y.detach(), x.grad] + [p.grad.clone() for p in layer.parameters()
                                       if p.grad is not None]

    got = run()
    monkeypatch.setenv("ADRMVS_NCA_SAMPLER", "torch")
    assert not csample.available()
    want = run()
    assert len(got) == len(want)
    for i, (g, w) in enumerate(zip(got, want)):
        assert_close(g, w.double(), f"tensor {i}", tol=1e-4)


def test_a_training_step_is_the_same_with_either_sampler(monkeypatch):
    """The loss and every parameter's gradient of one edge training step on a plane scene,
    compiled sampler against grid_sample. The offset convolutions get random weights: with
    the zero init every neighbour sits on a pixel, where the two samplers take the derivative
    from different sides (module docstring of adrmvs/csample.py)."""

    def step():
        torch.manual_seed(0)
        model = ADRMVS(config_by_name("edge")).train()
        with torch.no_grad():
            for name, p in model.named_parameters():
                if ".gather.offset." in name:
                    p.normal_(0.0, 0.3)
        batch = plane_sample(h=32, w=64, seed=1)
        loss, _ = total_loss(model(batch), batch, use_drp=model.cfg.use_drp)
        loss.backward()
        return loss.detach(), {n: p.grad for n, p in model.named_parameters()
                               if p.grad is not None}

    loss, got = step()
    monkeypatch.setenv("ADRMVS_NCA_SAMPLER", "torch")
    loss_ref, want = step()
    assert sorted(got) == sorted(want)
    assert abs(loss.item() - loss_ref.item()) <= 1e-4 * abs(loss_ref.item())
    for name in want:
        w = want[name].double()
        err = ((got[name].double() - w).norm() / w.norm().clamp_min(1e-12)).item()
        assert err <= 1e-3, f"{name}: rel. L2 {err:.3g}"
