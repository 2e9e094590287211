"""Export: BatchNorm folded, float32 safetensors whose names map one to one onto the kernel
blob's tensor names.

Naming scheme: the PyTorch module path of each *layer* (not of its BatchNorm), then
`.weight` / `.bias`. A conv+BN block exports as one conv with a bias. NCA layers drop the
internal `.gather` / `.conv` level: `stage1.reg.conv0.weight` is the (3,1,1) conv,
`stage1.reg.conv0.offset.weight` / `.bias` the offset conv. Layouts:

| op                        | weight layout                       | bias     |
|---------------------------|-------------------------------------|----------|
| conv2d (also depthwise)   | [out, in / groups, kh, kw]          | [out]    |
| conv3d (kd,1,1) / 1x1x1   | [out, in, kd, 1, 1]                 | [out]    |
| NCA conv (gather + conv)  | [out (x4 for up layers), 9 in, 3, 1, 1], input channel c*9 + k; an up layer's output channel o*4 + a*2 + b goes to pixel (2i+a, 2j+b) of channel o | [out (x4)] |
| NCA offset conv           | [18, 3, 3, 3]; channel 2k = x offset, 2k+1 = y offset of neighbour k | [18] |
| per-pixel linear          | [out, in]                           | [out]    |
| layer norm                | gamma [C] as `.weight`              | beta [C] |

Folding (eval-mode BN, eps 1e-5): `s = gamma / sqrt(var + eps)`, `W' = W s` per output
channel, `b' = beta - mean s` (plus `b s` if the conv had a bias). For an up layer the BN
channel o scales conv channels 4o..4o+3 (the pixel-shuffle groups).

The safetensors metadata holds the config block's integers (`ModelConfig.blob_fields`), the
ablation switches and `format = adrmvs-float-v1`.
"""

from __future__ import annotations

import argparse
import copy
import json
from collections import OrderedDict

import torch
from torch import nn
from safetensors.torch import save_file, load_file

from .config import ModelConfig, config_by_name
from .drp import DRP
from .layers import ConvBn2d, ConvBn3d
from .nca import NCAConv
from .network import ADRMVS

FORMAT = "adrmvs-float-v1"
#: The blob's fixed name field (kernel/src/blob.rs NAME_LEN).
MAX_NAME_LEN = 48


def _blocks(model: nn.Module):
    """(export prefix, kind, module, state_dict prefix) for every exported layer."""
    handled = set()
    for path, m in model.named_modules():
        if any(path == h or path.startswith(h + ".") for h in handled):
            continue
        if isinstance(m, (ConvBn2d, ConvBn3d)):
            handled.add(path)
            yield path, "convbn", m, path
        elif isinstance(m, NCAConv):
            handled.add(path)
            yield path, "nca", m, path
            if hasattr(m.gather, "offset"):
                yield path + ".offset", "plain", m.gather.offset, path + ".gather.offset"
        elif isinstance(m, (nn.Conv2d, nn.Conv3d, nn.Linear, nn.LayerNorm)):
            handled.add(path)
            yield path, "plain", m, path


def _fold(conv: nn.Module, bn: nn.Module | None, group: int = 1):
    w = conv.weight.detach().double()
    b = conv.bias.detach().double() if conv.bias is not None else None
    if bn is None or isinstance(bn, nn.Identity):
        return w, b
    s = bn.weight.detach().double() / torch.sqrt(bn.running_var.double() + bn.eps)
    shift = bn.bias.detach().double() - bn.running_mean.double() * s
    s = s.repeat_interleave(group)
    shift = shift.repeat_interleave(group)
    w = w * s.view(-1, *([1] * (w.dim() - 1)))
    b = shift if b is None else b * s + shift
    return w, b


def _range_shifts(model: ADRMVS) -> dict:
    """Export name of each range head -> (its stage's learned shift, its state_dict key), for
    the models trained with `learned_range_shift` (drp.py)."""
    heads = {}
    for path, m in model.named_modules():
        if isinstance(m, DRP) and m.shift is not None:
            for dpm in ("dpm1", "dpm2"):
                heads[f"{path}.{dpm}.head"] = (m.shift.detach().double(), f"{path}.shift")
    return heads


def export_tensors(model: ADRMVS):
    """Returns (tensors: name -> float32 tensor, sources: name -> state_dict keys used). A
    learned range shift is added to both of its stage's head biases (drp.py), so the export
    has the layout of a model without one."""
    tensors: "OrderedDict[str, torch.Tensor]" = OrderedDict()
    sources: dict[str, list[str]] = {}
    shifts = _range_shifts(model)
    for name, kind, m, sd in _blocks(model):
        if kind == "convbn":
            w, b = _fold(m.conv, m.bn)
            used = [f"{sd}.conv.weight"]
            if not isinstance(m.bn, nn.Identity):
                used += [f"{sd}.bn.{k}" for k in ("weight", "bias", "running_mean", "running_var")]
            if m.conv.bias is not None:
                used.append(f"{sd}.conv.bias")
        elif kind == "nca":
            w, b = _fold(m.conv, m.bn, 4 if m.up else 1)
            used = [f"{sd}.conv.weight"]
            if m.conv.bias is not None:
                used.append(f"{sd}.conv.bias")
            if m.bn is not None:
                used += [f"{sd}.bn.{k}" for k in ("weight", "bias", "running_mean", "running_var")]
        else:
            w = m.weight.detach().double()
            b = m.bias.detach().double() if m.bias is not None else None
            used = [f"{sd}.weight"] + ([f"{sd}.bias"] if m.bias is not None else [])
            if name in shifts and b is not None:
                shift, key = shifts[name]
                b = b + shift
                if name.endswith(".dpm1.head"):
                    used.append(key)
        for suffix, t in (("weight", w), ("bias", b)):
            if t is None:
                continue
            key = f"{name}.{suffix}"
            if len(key.encode()) > MAX_NAME_LEN:
                raise ValueError(f"export name {key!r} longer than {MAX_NAME_LEN} bytes")
            tensors[key] = t.float().contiguous()
        sources[name] = used
    return tensors, sources


def strip_bn(model: ADRMVS) -> ADRMVS:
    """A copy of `model` with every BatchNorm removed and its conv given a bias, so that
    loading exported (folded) tensors by name reproduces the eval-mode network."""
    model = copy.deepcopy(model)
    for _, kind, m, _ in list(_blocks(model)):
        if kind == "convbn" or (kind == "nca" and m.bn is not None):
            old = m.conv
            new = type(old)(old.in_channels, old.out_channels, old.kernel_size, old.stride,
                            old.padding, groups=old.groups, bias=True,
                            padding_mode=old.padding_mode)
            m.conv = new
            if kind == "convbn":
                m.bn = nn.Identity()
            else:
                m.bn = None
    return model


def load_folded(cfg: ModelConfig, tensors: dict) -> ADRMVS:
    """Build the BN-free twin from exported tensors (strict: every name used exactly once)."""
    model = strip_bn(ADRMVS(cfg))
    want = set()
    for name, kind, m, _ in _blocks(model):
        target = m.conv if kind in ("convbn", "nca") else m
        for suffix in ("weight", "bias"):
            p = getattr(target, suffix, None)
            if p is None:
                continue
            key = f"{name}.{suffix}"
            want.add(key)
            if key not in tensors:
                raise KeyError(f"missing tensor {key}")
            with torch.no_grad():
                p.copy_(tensors[key].view_as(p))
    extra = set(tensors) - want
    if extra:
        raise KeyError(f"unexpected tensors {sorted(extra)[:5]}")
    return model.eval()


def metadata(cfg: ModelConfig) -> dict[str, str]:
    md = {k: str(v) for k, v in cfg.blob_fields().items()}
    md.update(format=FORMAT, use_drp=str(int(cfg.use_drp)), aggregation=cfg.aggregation,
              use_ndr=str(int(cfg.use_ndr)))
    return md


def config_from_metadata(md: dict[str, str]) -> ModelConfig:
    return ModelConfig(int(md["architecture"]), int(md["feature_channels"]),
                       int(md["drp_channels"]), int(md["unet_base_channels"]),
                       (int(md["candidates0"]), int(md["candidates1"]), int(md["candidates2"])),
                       int(md["ndr_channels"]), use_drp=md.get("use_drp", "1") == "1",
                       aggregation=md.get("aggregation", "nca"),
                       use_ndr=md.get("use_ndr", "1") == "1")


def save_export(model: ADRMVS, path: str) -> dict:
    tensors, _ = export_tensors(model)
    save_file(dict(tensors), path, metadata=metadata(model.cfg))
    return tensors


def load_export(path: str):
    from safetensors import safe_open

    with safe_open(path, "pt") as f:
        md = f.metadata()
    cfg = config_from_metadata(md)
    return load_folded(cfg, load_file(path)), cfg


def load_checkpoint_model(path: str) -> ADRMVS:
    ck = torch.load(path, map_location="cpu", weights_only=False)
    cfg = ModelConfig(**ck["config"]) if isinstance(ck["config"], dict) else ck["config"]
    if isinstance(cfg.candidates, list):
        cfg = cfg.with_(candidates=tuple(cfg.candidates))
    model = ADRMVS(cfg)
    model.load_state_dict(ck["model"])
    return model.eval()


def main(argv=None):
    ap = argparse.ArgumentParser(description="Export a checkpoint (or a seeded init) to safetensors")
    ap.add_argument("--checkpoint", help="train/runs/<name>/ckpt_XXXX.pt; without it a seeded init")
    ap.add_argument("--config", default="edge")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    if a.checkpoint:
        model = load_checkpoint_model(a.checkpoint)
    else:
        torch.manual_seed(a.seed)
        model = ADRMVS(config_by_name(a.config)).eval()
    t = save_export(model, a.out)
    n = sum(v.numel() for v in t.values())
    print(json.dumps({"out": a.out, "tensors": len(t), "values": n, **metadata(model.cfg)}))


if __name__ == "__main__":
    main()
