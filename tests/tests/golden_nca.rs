//! The kernel's NCA layer (`ops::nca`) against the PyTorch twin's golden U-Net intermediates
//! (`tests/golden/<stem>-whole.safetensors`, the only case with every `stage{k}.reg.*`).
//!
//! Each U-Net layer of each stage runs on the twin's own input for that layer (the previous
//! golden layer output, plus the golden skip for the up layers) with the level geometry the
//! twin builds (`nca.Level`: start `D_cur - R`, step `2 R / (D - 1)`, the prior normal, the
//! reference features, K at half resolution; each level below is the even-pixel subsample with
//! K halved). The layer output must agree within rel. L2 1e-4, and the offsets / omega within
//! rel. L2 1e-4 too. Per-layer figures print with `--nocapture`; a failure names the first
//! diverging layer.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::ops::nca::{
    nca, nca_geometry, nca_scratch_len, Aggregation, NcaLevel, NcaParams, NcaWeights,
};
use adr_mvs_kernel::weights::Weights;
use adr_mvs_tests::golden::{errors, golden_stems, tol, GoldenFile, StageLevel0};

const SEEDED_PREFIX: &str = "paper-seed0";
const STAGES: usize = 3;
const LAYER_REL_L2: f64 = tol::REL_L2;
const GEOMETRY_REL_L2: f64 = tol::REL_L2;

/// Even-pixel subsample `(C, h, w) -> (C, h/2, w/2)` (the twin's `subsample2`).
fn subsample2(x: &[f32], c: usize, h: usize, w: usize) -> Vec<f32> {
    let (ho, wo) = (h.div_ceil(2), w.div_ceil(2));
    let mut out = Vec::with_capacity(c * ho * wo);
    for ch in 0..c {
        for i in 0..ho {
            for j in 0..wo {
                out.push(x[(ch * h + 2 * i) * w + 2 * j]);
            }
        }
    }
    out
}

/// One U-Net level's geometry, owned.
struct Level {
    h: usize,
    w: usize,
    start: Vec<f32>,
    step: Vec<f32>,
    normal: Vec<f32>,
    feat: Vec<f32>,
    feat_channels: usize,
    k: [f32; 4],
    depth_base: f32,
}

impl Level {
    fn down(&self) -> Level {
        let (h, w) = (self.h, self.w);
        Level {
            h: h / 2,
            w: w / 2,
            start: subsample2(&self.start, 1, h, w),
            step: subsample2(&self.step, 1, h, w),
            normal: subsample2(&self.normal, 3, h, w),
            feat: subsample2(&self.feat, self.feat_channels, h, w),
            feat_channels: self.feat_channels,
            k: self.k.map(|v| v * 0.5),
            depth_base: self.depth_base,
        }
    }

    fn view(&self) -> NcaLevel<'_> {
        NcaLevel {
            start: &self.start,
            step: &self.step,
            normal: &self.normal,
            feat: &self.feat,
            fx: self.k[0],
            fy: self.k[1],
            cx: self.k[2],
            cy: self.k[3],
            depth_base: self.depth_base,
        }
    }
}

/// The U-Net: (layer, input level, stride, up, input layer, skip layer).
const LAYERS: [(&str, usize, usize, bool, &str, &str); 11] = [
    ("conv0", 0, 1, false, "cost", ""),
    ("conv1", 0, 2, false, "conv0", ""),
    ("conv2", 1, 1, false, "conv1", ""),
    ("conv3", 1, 2, false, "conv2", ""),
    ("conv4", 2, 1, false, "conv3", ""),
    ("conv5", 2, 2, false, "conv4", ""),
    ("conv6", 3, 1, false, "conv5", ""),
    ("conv7", 3, 1, true, "conv6", "conv4"),
    ("conv9", 2, 1, true, "conv7", "conv2"),
    ("conv11", 1, 1, true, "conv9", "conv0"),
    ("prob", 0, 1, false, "conv11", ""),
];

/// Stage `stage`'s four U-Net levels as the twin builds them, the depth `D` and the cost.
fn stage_levels(golden: &GoldenFile, stage: usize) -> (Vec<Level>, usize, Vec<f32>) {
    let p = format!("stage{stage}");
    let fs = golden.f32("features").1;
    let (fc, h, w) = (fs[1], fs[2], fs[3]);
    let (cost, cs) = golden.f32(&format!("{p}.cost"));
    let d = cs[0];
    let lv = StageLevel0::from_golden(golden, stage, d);
    // The rebuilt starts are the twin's candidates (offsets from d_min).
    let (cand, _) = golden.f32(&format!("{p}.candidates"));
    let absolute: Vec<f32> = lv.start.iter().map(|s| s + lv.d_min).collect();
    let (e, _) = errors(&cand[..h * w], &absolute);
    assert!(e < 1e-6, "{p}: start vs candidates[0] rel. L2 {e:e}");
    let mut levels = vec![Level {
        h,
        w,
        start: lv.start,
        step: lv.step,
        normal: lv.normal,
        feat: lv.feat,
        feat_channels: fc,
        k: lv.k,
        depth_base: lv.d_min,
    }];
    for _ in 0..3 {
        let next = levels.last().unwrap().down();
        levels.push(next);
    }
    (levels, d, cost)
}

#[test]
fn nca_layers_match_the_twin() {
    // Every set, seeded and trained, at the same tolerance. (Before the depth-offset form of
    // the plane-induced index, ops::nca step 5, the trained set needed 4e-4 here.)
    for stem in golden_stems(SEEDED_PREFIX) {
        nca_layers_match(&stem, LAYER_REL_L2);
    }
}

fn nca_layers_match(stem: &str, layer_tol: f64) {
    let golden = GoldenFile::load(&format!("{stem}-whole.safetensors"));
    let weights = GoldenFile::load(&format!("{stem}.safetensors"));
    let fc = golden.f32("features").1[1];
    let mut failures = Vec::new();
    for stage in 1..=STAGES {
        let p = format!("stage{stage}");
        let (levels, d, cost) = stage_levels(&golden, stage);
        // The value each layer hands on: the up layers' outputs include their skip.
        let mut handed: std::collections::HashMap<&str, Vec<f32>> = Default::default();
        handed.insert("cost", cost);
        for &(name, li, stride, up, input, skip_name) in &LAYERS {
            let lp = format!("{p}.reg.{name}");
            let lv = &levels[li];
            let (wt, ws) = weights.f32(&format!("{lp}.weight"));
            let bias = if name == "prob" {
                None
            } else {
                Some(weights.f32(&format!("{lp}.bias")).0)
            };
            let (ow, _) = weights.f32(&format!("{lp}.offset.weight"));
            let (ob, _) = weights.f32(&format!("{lp}.offset.bias"));
            let cin = ws[1] / 9;
            let cout = ws[0] / if up { 4 } else { 1 };
            let params = NcaParams {
                in_channels: cin,
                out_channels: cout,
                depth: d,
                height: lv.h,
                width: lv.w,
                feat_channels: fc,
                stride,
                up,
                relu: name != "prob",
                mode: Aggregation::Nca,
            };
            let nw = NcaWeights {
                conv: Weights::f32(&wt),
                bias: bias.as_deref(),
                offset: Weights::f32(&ow),
                offset_bias: &ob,
            };
            let x = &handed[input];
            assert_eq!(x.len(), params.input_len().unwrap(), "{lp} input");
            let (mut want, _) = golden.f32(&lp);
            let skip = if up {
                Some(handed[skip_name].clone())
            } else {
                None
            };
            if let Some(s) = &skip {
                for (a, b) in want.iter_mut().zip(s) {
                    *a += b;
                }
            }
            let mut out = vec![0.0f32; params.output_len().unwrap()];
            let mut scratch = vec![f32::NAN; nca_scratch_len(&params).unwrap()];
            nca(
                &params,
                x,
                &lv.view(),
                &nw,
                skip.as_deref(),
                &mut out,
                &mut scratch,
            )
            .unwrap();
            let (rel, max_abs) = errors(&out, &want);
            let (ho, wo) = params.gather_dims();
            let mut offs = vec![0.0f32; 18 * ho * wo];
            let mut omega = vec![0.0f32; 9 * ho * wo];
            nca_geometry(&params, &lv.view(), &nw, &mut offs, &mut omega).unwrap();
            let (go, _) = golden.f32(&format!("{lp}.offsets"));
            let (gw, _) = golden.f32(&format!("{lp}.omega"));
            let (orel, oabs) = errors(&offs, &go);
            let (wrel, wabs) = errors(&omega, &gw);
            println!(
                "{lp:<20} out rel.L2 {rel:.3e} max|e| {max_abs:.3e} | offsets rel.L2 {orel:.3e} \
                 max|e| {oabs:.3e} | omega rel.L2 {wrel:.3e} max|e| {wabs:.3e}"
            );
            if !(rel <= layer_tol && orel <= GEOMETRY_REL_L2 && wrel <= GEOMETRY_REL_L2) {
                failures.push(format!(
                    "{lp}: out {rel:e}, offsets {orel:e}, omega {wrel:e}"
                ));
            }
            // Hand on the twin's value (not ours), so errors do not accumulate.
            handed.insert(name, want);
        }
    }
    assert!(
        failures.is_empty(),
        "first diverging layer: {}\nall: {failures:#?}",
        failures[0]
    );
}

/// Offsets and omega of every NCA layer in every golden case (`corner` and `far` hold them
/// even where they leave out the layer outputs), computed from the level geometry alone.
#[test]
fn nca_geometry_matches_the_twin_in_every_case() {
    for stem in golden_stems(SEEDED_PREFIX) {
        nca_geometry_matches(&stem);
    }
}

fn nca_geometry_matches(stem: &str) {
    let weights = GoldenFile::load(&format!("{stem}.safetensors"));
    for case in ["whole", "corner", "far"] {
        let golden = GoldenFile::load(&format!("{stem}-{case}.safetensors"));
        let fc = golden.f32("features").1[1];
        let mut worst = (0.0f64, 0.0f64);
        for stage in 1..=STAGES {
            let (levels, d, _) = stage_levels(&golden, stage);
            for &(name, li, stride, up, _, _) in &LAYERS {
                let lp = format!("stage{stage}.reg.{name}");
                let lv = &levels[li];
                let (ow, _) = weights.f32(&format!("{lp}.offset.weight"));
                let (ob, _) = weights.f32(&format!("{lp}.offset.bias"));
                let params = NcaParams {
                    in_channels: 1,
                    out_channels: 1,
                    depth: d,
                    height: lv.h,
                    width: lv.w,
                    feat_channels: fc,
                    stride,
                    up,
                    relu: true,
                    mode: Aggregation::Nca,
                };
                let nw = NcaWeights {
                    conv: Weights::f32(&[]),
                    bias: None,
                    offset: Weights::f32(&ow),
                    offset_bias: &ob,
                };
                let (ho, wo) = params.gather_dims();
                let mut offs = vec![0.0f32; 18 * ho * wo];
                let mut omega = vec![0.0f32; 9 * ho * wo];
                nca_geometry(&params, &lv.view(), &nw, &mut offs, &mut omega).unwrap();
                let (orel, _) = errors(&offs, &golden.f32(&format!("{lp}.offsets")).0);
                let (wrel, _) = errors(&omega, &golden.f32(&format!("{lp}.omega")).0);
                assert!(
                    orel <= GEOMETRY_REL_L2 && wrel <= GEOMETRY_REL_L2,
                    "{case} {lp}: offsets rel. L2 {orel:e}, omega rel. L2 {wrel:e}"
                );
                worst = (worst.0.max(orel), worst.1.max(wrel));
            }
        }
        println!(
            "{stem} {case}: worst offsets rel.L2 {:.3e}, worst omega rel.L2 {:.3e}",
            worst.0, worst.1
        );
    }
}
