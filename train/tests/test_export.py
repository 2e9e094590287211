"""BN-folding export: round trip, names cover every parameter exactly once, file round trip."""

import torch
from safetensors import safe_open

from adrmvs.config import EDGE, PAPER
from adrmvs.export import (MAX_NAME_LEN, config_from_metadata, export_tensors, load_export,
                           load_folded, save_export)
from adrmvs.network import ADRMVS
from adrmvs.synthetic import plane_sample


def randomise_bn(model, seed=1):
    g = torch.Generator().manual_seed(seed)
    for m in model.modules():
        if isinstance(m, (torch.nn.BatchNorm2d, torch.nn.BatchNorm3d)):
            n = m.num_features
            m.running_mean.copy_(0.2 * torch.randn(n, generator=g))
            m.running_var.copy_(0.5 + torch.rand(n, generator=g))
            m.weight.data.copy_(0.5 + torch.rand(n, generator=g))
            m.bias.data.copy_(0.2 * torch.randn(n, generator=g))
        if hasattr(m, "offset") and isinstance(m.offset, torch.nn.Conv2d):
            m.offset.weight.data.copy_(0.3 * torch.randn(m.offset.weight.shape, generator=g))


def test_folded_model_matches_eval_model(tmp_path):
    torch.manual_seed(0)
    model = ADRMVS(EDGE)
    randomise_bn(model)
    model.eval()
    s = plane_sample(1, 3, 32, 64, seed=2)
    path = str(tmp_path / "w.safetensors")
    save_export(model, path)
    folded, cfg = load_export(path)
    assert cfg == EDGE
    with torch.no_grad():
        a = model(s, named=True)["named"]
        b = folded(s, named=True)["named"]
    outputs = {"depth_ref", "stage1.depth", "stage2.depth", "stage3.depth", "stage1.range",
               "stage2.range", "stage3.range", "stage3.confidence"}
    for k in a:
        den = a[k].double().norm().clamp_min(1e-12)
        rel = float((a[k].double() - b[k].double()).norm() / den)
        # outputs within 1e-5; deep U-Net intermediates (tiny values, f32 rounding of the
        # folded vs unfolded arithmetic) within the golden-vector tolerance 1e-4
        assert rel < (1e-5 if k in outputs else 1e-4), (k, rel)
    assert float((a["depth_ref"] - b["depth_ref"]).abs().max()) < 1e-3  # metres


def test_names_cover_every_parameter_exactly_once():
    for cfg in (PAPER, EDGE):
        model = ADRMVS(cfg)
        tensors, sources = export_tensors(model)
        used = [k for v in sources.values() for k in v]
        assert len(used) == len(set(used))
        want = {k for k in model.state_dict() if not k.endswith("num_batches_tracked")}
        assert set(used) == want
        assert all(len(k.encode()) <= MAX_NAME_LEN for k in tensors)
        assert all(t.dtype == torch.float32 and t.is_contiguous() for t in tensors.values())
        # strict loader: a missing or extra tensor is an error
        load_folded(cfg, tensors)
        extra = dict(tensors)
        extra["bogus.weight"] = torch.zeros(1)
        try:
            load_folded(cfg, extra)
            raise AssertionError("extra tensor accepted")
        except KeyError:
            pass


def test_layouts_and_metadata(tmp_path):
    model = ADRMVS(PAPER)
    t, _ = export_tensors(model)
    assert t["fpn.conv1.0.weight"].shape == (16, 8, 5, 5)
    assert t["stage1.drp.mfe.dw.weight"].shape == (16, 1, 3, 3)
    assert t["stage1.drp.dpm1.fc1.weight"].shape == (32, 16)
    assert t["stage1.reg.conv0.weight"].shape == (8, 9, 3, 1, 1)
    assert t["stage1.reg.conv7.weight"].shape == (32 * 4, 64 * 9, 3, 1, 1)
    assert t["stage1.reg.prob.weight"].shape == (1, 8 * 9, 3, 1, 1)
    assert "stage1.reg.prob.bias" not in t
    assert t["stage1.reg.conv0.offset.weight"].shape == (18, 3, 3, 3)
    assert t["view_weight.conv0.weight"].shape == (16, 1, 1, 1, 1)
    assert t["ndr.r0.weight"].shape == (8, 16, 3, 3)
    path = str(tmp_path / "p.safetensors")
    save_export(model, path)
    with safe_open(path, "pt") as f:
        md = f.metadata()
    assert md["architecture"] == "0" and md["candidates0"] == "48"
    assert config_from_metadata(md) == PAPER


def test_golden_file_has_inputs_and_named_intermediates(tmp_path):
    from safetensors.torch import load_file

    from adrmvs import golden

    torch.manual_seed(0)
    w = str(tmp_path / "w.safetensors")
    save_export(ADRMVS(EDGE).eval(), w)
    out = str(tmp_path / "g.safetensors")
    golden.main(["--weights", w, "--out", out, "--height", "32", "--width", "64"])
    g = load_file(out)
    for k in ("input.images", "input.extrinsics", "input.mono_range", "features",
              "stage1.range", "stage1.candidates", "stage2.reg.conv7", "stage3.prob",
              "view_weights", "depth_ref"):
        assert k in g, k
    assert g["input.extrinsics"].dtype == torch.float64
    assert g["input.images"].shape == (3, 3, 32, 64)
    assert g["depth_ref"].shape == (32, 64)
    # golden depth is reproducible from the file's own inputs with the exported weights
    model, _ = load_export(w)
    sample = {k[len("input."):]: v for k, v in g.items() if k.startswith("input.")}
    for k in ("d_min", "d_max", "interval"):
        sample[k] = sample[k][0]
    again = golden.golden_tensors(model, sample)
    assert torch.equal(again["depth_ref"], g["depth_ref"])


def test_a_learned_range_shift_is_folded_into_the_range_heads(tmp_path):
    torch.manual_seed(3)
    cfg = EDGE.with_(learned_range_shift=True)
    model = ADRMVS(cfg)
    randomise_bn(model)
    with torch.no_grad():
        for st, s in zip(model.stages(), (1.5, -0.4, 0.8)):
            st.drp.shift.fill_(s)
    model.eval()
    tensors, sources = export_tensors(model)
    used = [k for v in sources.values() for k in v]
    assert len(used) == len(set(used))
    want = {k for k in model.state_dict() if not k.endswith("num_batches_tracked")}
    assert set(used) == want  # the shifts included
    path = str(tmp_path / "w.safetensors")
    save_export(model, path)
    folded, got_cfg = load_export(path)
    assert got_cfg == EDGE  # a plain model: the kernel needs nothing new
    s = plane_sample(1, 3, 32, 64, seed=4)
    with torch.no_grad():
        a = model(s, named=True)["named"]
        b = folded(s, named=True)["named"]
        # Without the shift the ranges differ, so the test can fail.
        plain = ADRMVS(EDGE)
        plain.load_state_dict({k: v for k, v in model.state_dict().items()
                               if not k.endswith(".shift")})
        c = plain.eval()(s, named=True)["named"]
    for k in ("stage1.range", "stage2.range", "stage3.range", "depth_ref"):
        rel = float((a[k] - b[k]).norm() / a[k].norm())
        assert rel < 1e-5, (k, rel)
    assert float((a["stage1.range"] - c["stage1.range"]).norm() / a["stage1.range"].norm()) > 0.1
