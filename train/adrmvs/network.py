"""ADR-MVS as docs/architecture.md describes it: three stages at half resolution, DRP ranges,
NCA U-Net, regression read-out, NDR.

Inputs (a batch dict, B samples, V = 1 + N views, view 0 the reference):
    images      (B, V, 3, H, W) RGB in [0, 1]; H, W divisible by 16 (half res by 8)
    intrinsics  (B, V, 3, 3) full-resolution K
    extrinsics  (B, V, 4, 4) world->camera (OpenCV)
    d_min, d_max, interval (B,) the camera file's predefined range and interval
    mono_depth  (B, H, W) relative mono depth; mono_range (B, 2) its image's (r_min, r_max)
    mono_normal (B, 3, H, W) camera-facing normals (OpenCV frame), as decoded
    `mono_inverse` (argument): the mono depth is inverse-depth-like (DepthAnythingV2) or not.

Named intermediates (returned when `named=True`; every tensor batch-first):
    features            (B, V, F, h, w)   FPN half-res head of every view
    prior.depth         (B, h, w)         scaled mono depth (A5), the stage-1 D_cur
    prior.depth_offset  (B, h, w)         the same as the network carries it, minus d_min
    prior.normal        (B, 3, h, w)      unit N_m at half res (nearest, even pixels)
    prior.normal_full   (B, 3, H, W)      unit N_m at full res
    homography.rot      (B, N, 3, 3), homography.trans (B, N, 3)  at half res
    stage{k}.normal_d   (B, 3, h, w)      depth-to-normal of D_cur, camera-facing
    stage{k}.drp.f_d / .f_m (B, C_r, h, w); stage{k}.drp.dpm{1,2}.f_dif, .raw
    stage{k}.range      (B, h, w)         R_k (metres)
    stage{k}.candidates (B, D_k, h, w)
    stage{k}.similarity (B, N, D_k, h, w) per-source correlation
    view_weights        (B, N, h, w)      (stage 1, reused)
    stage{k}.cost       (B, D_k, h, w)    fused cost
    stage{k}.reg.<layer> U-Net outputs (and .offsets, .omega of NCA layers)
    stage{k}.logits, stage{k}.prob (B, D_k, h, w); stage{k}.depth, stage{k}.confidence (B, h, w)
    stage{k}.depth_offset (B, h, w)       D_pred^k minus d_min (what the next stage reads)
    ndr.depth_up (B, H, W), ndr.residual (B, H, W), depth_ref (B, H, W)

Depths inside the network are offsets from d_min (see `forward`); the named `.depth`,
`.candidates`, `prior.depth` and `ndr.depth_up` are absolute (offset + d_min in f32), the
`*_offset` tensors are the exact values the next step reads.
"""

from __future__ import annotations

import torch
from torch import nn

from . import ops
from .config import RANGE_INIT_FRACTION, ModelConfig
from .cost import ViewWeightNet, correlation, drp_candidates, fixed_candidates, fuse
from .drp import DRP
from .fpn import FeatureNet
from .nca import Level, NCARegNet
from .ndr import NDR


class Stage(nn.Module):
    def __init__(self, cfg: ModelConfig, index: int):
        super().__init__()
        if cfg.use_drp:
            self.drp = DRP(cfg.drp_channels, RANGE_INIT_FRACTION[index],
                           cfg.learned_range_shift)
        self.reg = NCARegNet(cfg.unet_base_channels, cfg.aggregation)


class ADRMVS(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        # False while only the range heads are trained: the candidates then see R detached,
        # so no graph is kept through the matcher (weights and outputs are unchanged).
        self.range_grad_to_matcher = True
        self.fpn = FeatureNet(cfg.feature_channels)
        self.view_weight = ViewWeightNet()
        self.stage1 = Stage(cfg, 0)
        self.stage2 = Stage(cfg, 1)
        self.stage3 = Stage(cfg, 2)
        if cfg.use_ndr:
            self.ndr = NDR(cfg.ndr_channels)

    def stages(self):
        return (self.stage1, self.stage2, self.stage3)

    def forward(self, batch: dict, mono_inverse: bool = True, named: bool = False):
        cfg = self.cfg
        imgs = batch["images"]
        b, v, _, hh, ww = imgs.shape
        if hh % 16 or ww % 16:
            raise ValueError(f"image {ww}x{hh}: H and W must be divisible by 16")
        nm: dict | None = {} if named else None
        d_min, d_max = batch["d_min"].float(), batch["d_max"].float()
        interval = batch["interval"].float()

        feats = self.fpn(ops.normalize_image(imgs.reshape(b * v, 3, hh, ww)))
        feats = feats.reshape(b, v, *feats.shape[1:])
        ref = feats[:, 0]
        k_half = ops.scale_intrinsics(batch["intrinsics"].float(), 0.5)
        ext = batch["extrinsics"]
        homs = [ops.pair_homography(k_half[:, 0], ext[:, 0], k_half[:, i], ext[:, i])
                for i in range(1, v)]

        r = batch["mono_depth"].float()
        rng = batch["mono_range"].float()
        # Depths inside the network are offsets from d_min (`base`): f32 holds a 500 m depth
        # only to 3e-5 m, a sizeable part of a late-stage step; offsets of tens of metres keep
        # the NCA's plane-induced indices accurate (nca.py, step 5). Outputs are absolute.
        base = d_min.view(-1, 1, 1)
        d_cur = ops.subsample2(ops.scale_mono_depth(
            r, rng[:, 0].view(-1, 1, 1), rng[:, 1].view(-1, 1, 1), base, d_max.view(-1, 1, 1),
            inverse=mono_inverse, offset=True))
        n_full = ops.unit_normals(batch["mono_normal"].float())
        n_half = ops.subsample2(n_full)
        if nm is not None:
            nm["features"] = feats
            nm["prior.depth"] = d_cur + base
            nm["prior.depth_offset"] = d_cur
            nm["prior.normal"] = n_half
            nm["prior.normal_full"] = n_full
            nm["homography.rot"] = torch.stack([h[0] for h in homs], 1)
            nm["homography.trans"] = torch.stack([h[1] for h in homs], 1)

        ranges, range_targets, depths, confs, probs, hyps = [], [], [], [], [], []
        d_curs = []
        weights = None
        for k, stage in enumerate(self.stages()):
            p = f"stage{k + 1}"
            n_cand = cfg.candidates[k]
            d_curs.append(d_cur + base)
            if cfg.use_drp:
                n_d = ops.depth_to_normal(d_cur + base, k_half[:, 0], toward_camera=True)
                rk, rk_loss = stage.drp(n_d, n_half, d_min, d_max, interval, nm, p + ".drp",
                                        with_raw=True)
                start, step = drp_candidates(
                    d_cur, rk if self.range_grad_to_matcher else rk.detach(), n_cand)
                if nm is not None:
                    nm[p + ".normal_d"] = n_d
            else:
                start, step = fixed_candidates(k, d_cur, n_cand, d_min, d_max)
                rk = step * (n_cand - 1) / 2.0
                rk_loss = rk
            hyp = ops.uniform_hypotheses(start, step, n_cand)  # offsets
            hyp_abs = hyp + base.unsqueeze(1)
            sims = [correlation(ref, ops.warp_features(feats[:, i], rot, trans, hyp_abs))
                    for i, (rot, trans) in enumerate(homs, start=1)]
            if weights is None:
                weights = [self.view_weight(s) for s in sims]
            cost = fuse(sims, weights)
            lv0 = Level(start, step, n_half, ref, k_half[:, 0], d_min)
            logits = stage.reg(cost, lv0, nm, p + ".reg")
            prob = ops.softmax_depth(logits)
            depth = ops.depth_regression(prob, hyp)  # offset
            depth_abs = depth + base
            conf = ops.confidence_max(prob)
            if nm is not None:
                nm[p + ".range"] = rk
                nm[p + ".candidates"] = hyp_abs
                nm[p + ".similarity"] = torch.stack(sims, 1)
                nm[p + ".cost"] = cost
                nm[p + ".logits"] = logits
                nm[p + ".prob"] = prob
                nm[p + ".depth"] = depth_abs
                nm[p + ".depth_offset"] = depth
                nm[p + ".confidence"] = conf
                if k == 0:
                    nm["view_weights"] = torch.stack(weights, 1)
            ranges.append(rk)
            range_targets.append(rk_loss)
            depths.append(depth_abs)
            confs.append(conf)
            probs.append(prob)
            hyps.append(hyp_abs)
            d_cur = depth.detach()

        d_up = ops.upsample_bilinear2(depth.unsqueeze(1))[:, 0]  # offset, D_pred^3
        if cfg.use_ndr:
            d_ref = self.ndr(d_up, n_full, d_min, d_max, nm)
        else:
            d_ref = d_up + base
        if nm is not None:
            nm["ndr.depth_up"] = d_up + base
            nm["depth_ref"] = d_ref
        return {
            "depth_ref": d_ref,
            "confidence": confs[-1],
            "ranges": ranges,
            # What the range loss compares with R_gt: R without the learned shift (drp.py).
            "ranges_for_loss": range_targets,
            "depths": depths,
            "d_cur": d_curs,
            "probs": probs,
            "hypotheses": hyps,
            "named": nm,
        }
