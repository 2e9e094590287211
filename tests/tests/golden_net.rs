//! The kernel's network layers (`adr_mvs_kernel::net`) against the PyTorch twin's golden
//! vectors (`tests/golden/`, seeded `paper` weights turned into a kernel blob here).
//!
//! - weight binding: every tensor found and shape-checked; wrong-config, missing and
//!   non-f32-bias blobs fail with the typed error naming the tensor;
//! - the FPN head of every view vs `features`;
//! - per stage the DRP's pieces, each fed the twin's own inputs (`stage{k}.normal_d`,
//!   `prior.normal`, `stage{k}.drp.f_m/f_d`, `.raw`) vs `stage{k}.drp.*`, and the whole DRP
//!   from the twin's D_cur vs `stage{k}.range`;
//! - candidates from D_cur and `stage{k}.range`, warp + correlation, view weights (stage 1)
//!   and the fused cost vs `stage{k}.candidates`, `.similarity`, `view_weights`, `.cost`.
//!
//! Every check prints its relative L2 and max abs error (`--nocapture`); a failure names the
//! first diverging tensor.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::arena::{Arena, ArenaPlan};
use adr_mvs_kernel::blob::{Architecture, Blob, ModelConfig};
use adr_mvs_kernel::error::{Error, ModelError, TensorPart};
use adr_mvs_kernel::geometry::{Intrinsics, PairHomography};
use adr_mvs_kernel::net::cost::{
    fuse_cost, range_candidates, similarity, stage_cost, stage_cost_plan, view_weight, Candidates,
    Source, ViewWeights,
};
use adr_mvs_kernel::net::drp::{
    combine_ranges, depth_range, depth_range_plan, dpm_raw, mfe_features, RangeScale,
};
use adr_mvs_kernel::net::fpn::{feature_len, fpn_features, fpn_plan, ImageStats};
use adr_mvs_kernel::net::ModelWeights;
use adr_mvs_kernel::ops::sample::{MapDims, MapLayout};
use adr_mvs_kernel::simd::Isa;
use adr_mvs_kernel::weights::DType;
use adr_mvs_tests::golden::{
    d_cur_name, d_cur_offset_name, golden_sets, make_blob, paper_f32_blob, tol, weight_specs,
    GoldenFile, Report, CASES, SEEDED_STEM,
};
use adr_mvs_tests::AlignedBuf;

const STEM: &str = SEEDED_STEM;
const STAGES: usize = 3;
/// The budget for every compared tensor (`golden::tol`).
const REL_L2: f64 = tol::REL_L2;
/// Depth-like tensors (candidates) also within this many metres.
const DEPTH_M: f64 = tol::DEPTH_M;
/// Candidates are the same f32 formula on both sides.
const CANDIDATE_REL_L2: f64 = tol::SAME_FORMULA_REL_L2;
const ARENA_BYTES: usize = 16 << 20;

fn edge_config() -> ModelConfig {
    ModelConfig {
        architecture: Architecture::Edge,
        feature_channels: 8,
        drp_channels: 8,
        unet_base_channels: 4,
        candidates: [48, 32, 8],
        ndr_channels: 4,
        volumes: adr_mvs_kernel::ops::volume::VolumeFormat::F32,
    }
}

/// Every case of the golden set `stem`.
fn cases(stem: &str) -> Vec<GoldenFile> {
    CASES
        .iter()
        .map(|c| GoldenFile::load(&format!("{stem}-{c}.safetensors")))
        .collect()
}

#[test]
fn binding_finds_every_tensor_and_rejects_the_wrong_config() {
    let specs = weight_specs(&format!("{STEM}.safetensors"));
    let paper = make_blob(&ModelConfig::PAPER, &specs, DType::F32, DType::F32);
    let blob = Blob::parse(paper.bytes()).unwrap();
    let w = ModelWeights::bind(&blob).unwrap();
    assert_eq!(w.fpn.base, 8);
    assert_eq!(w.drp[2].channels, 16);
    assert!(w.fpn.out2.bias.is_none() && w.drp[0].mfe.dw.bias.is_none());
    assert_eq!(w.drp[1].dpm[1].fc1.weights.len(), 32 * 16);
    ModelWeights::bind_expecting(&blob, &ModelConfig::PAPER).unwrap();

    // The same tensors under an edge config block: the first tensor's shape names the problem.
    let edge = make_blob(&edge_config(), &specs, DType::F32, DType::F32);
    let edge_blob = Blob::parse(edge.bytes()).unwrap();
    let err = ModelWeights::bind(&edge_blob).unwrap_err();
    println!("paper tensors, edge config: {err}");
    assert_eq!(
        err,
        Error::Model(ModelError::WrongShape {
            layer: "fpn.conv0.0",
            part: TensorPart::Weight,
            got: [8, 3, 3, 3, 0],
            expected: [4, 3, 3, 3, 0],
        })
    );
    let err = ModelWeights::bind_expecting(&blob, &edge_config()).unwrap_err();
    println!("paper blob, edge build: {err}");
    assert_eq!(
        err,
        Error::Model(ModelError::ConfigMismatch {
            expected: 1,
            got: 0
        })
    );

    // A real edge-width blob (the FPN and DRP widths halved) binds under its own config and
    // is refused by a paper build.
    let halved: Vec<_> = specs
        .iter()
        .map(|(n, s, v)| {
            if n.starts_with("fpn.") || n.contains(".drp.") {
                let shape: Vec<usize> = s
                    .iter()
                    .map(|&d| if [8, 16, 32].contains(&d) { d / 2 } else { d })
                    .collect();
                let len = shape.iter().product();
                (n.clone(), shape, v[..len].to_vec())
            } else {
                (n.clone(), s.clone(), v.clone())
            }
        })
        .collect();
    let edge_real = make_blob(&edge_config(), &halved, DType::F32, DType::F32);
    let edge_real = Blob::parse(edge_real.bytes()).unwrap();
    let ew = ModelWeights::bind(&edge_real).unwrap();
    assert_eq!((ew.fpn.base, ew.drp[0].channels), (4, 8));
    assert_eq!(ew.architecture(), Architecture::Edge);
    let err = ModelWeights::bind_expecting(&edge_real, &ModelConfig::PAPER).unwrap_err();
    println!("edge blob, paper build: {err}");
    assert_eq!(
        err,
        Error::Model(ModelError::ConfigMismatch {
            expected: 0,
            got: 1
        })
    );

    // A missing tensor is named.
    let fewer: Vec<_> = specs
        .iter()
        .filter(|(n, _, _)| n != "stage2.drp.dpm2.norm.bias")
        .cloned()
        .collect();
    let buf = make_blob(&ModelConfig::PAPER, &fewer, DType::F32, DType::F32);
    let err = ModelWeights::bind(&Blob::parse(buf.bytes()).unwrap()).unwrap_err();
    println!("missing tensor: {err}");
    assert_eq!(
        err,
        Error::Model(ModelError::MissingTensor {
            layer: "stage2.drp.dpm2.norm",
            part: TensorPart::Bias,
        })
    );

    // Quantised weights bind; quantised biases do not.
    let q = make_blob(&ModelConfig::PAPER, &specs, DType::I8, DType::F32);
    let qw = ModelWeights::bind(&Blob::parse(q.bytes()).unwrap()).unwrap();
    assert_eq!(qw.fpn.convs[0].weights.dtype(), DType::I8);
    let h = make_blob(&ModelConfig::PAPER, &specs, DType::F16, DType::F16);
    let err = ModelWeights::bind(&Blob::parse(h.bytes()).unwrap()).unwrap_err();
    println!("f16 biases: {err}");
    assert_eq!(
        err,
        Error::Model(ModelError::NotF32 {
            layer: "fpn.conv0.0",
            part: TensorPart::Bias,
        })
    );
}

#[test]
fn fpn_features_match_the_twin() {
    let mut mem = AlignedBuf::new(&vec![0u8; ARENA_BYTES]);
    let mut report = Report::default();
    let sets = golden_sets();
    for (stem, _, buf) in &sets {
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = ModelWeights::bind(&blob).unwrap();
        for g in cases(stem) {
            let (images, is) = g.f32("input.images");
            let (want, fs) = g.f32("features");
            let (views, hh, ww) = (is[0], is[2], is[3]);
            let plane = 3 * hh * ww;
            let fplane = fs[1] * fs[2] * fs[3];
            assert_eq!(feature_len(&w.fpn, hh, ww), fplane);
            for v in 0..views {
                let img = &images[v * plane..(v + 1) * plane];
                let stats = ImageStats::of(img, hh, ww).unwrap();
                let mut arena = Arena::new(mem.bytes_mut());
                let mut got = vec![0.0f32; fplane];
                fpn_features(&w.fpn, img, (hh, ww), &stats, &mut arena, &mut got).unwrap();
                let plan = fpn_plan(ArenaPlan::new(), w.fpn.base, hh, ww);
                assert_eq!(arena.high_water(), plan.bytes(), "fpn_plan is exact");
                if v == 0 {
                    println!(
                        "     {} FPN scratch {} bytes (= fpn_plan)",
                        g.name(),
                        plan.bytes()
                    );
                }
                report.check(
                    format!("{} features[{v}]", g.name()),
                    &got,
                    &want[v * fplane..(v + 1) * fplane],
                    REL_L2,
                );
            }
        }
    }
    report.finish();
}

#[test]
fn depth_range_predictor_matches_the_twin() {
    let mut mem = AlignedBuf::new(&vec![0u8; ARENA_BYTES]);
    let mut report = Report::default();
    let sets = golden_sets();
    for (stem, _, buf) in &sets {
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = ModelWeights::bind(&blob).unwrap();
        for g in cases(stem) {
            let case = g.name().to_string();
            let (prior_normal, ps) = g.f32("prior.normal");
            let (h, wd) = (ps[1], ps[2]);
            let n = h * wd;
            let k_half = *g.half_camera(0).intrinsics();
            let scale = RangeScale::new(
                g.scalar("input.d_min"),
                g.scalar("input.d_max"),
                g.scalar("input.interval"),
            )
            .unwrap();
            for k in 1..=STAGES {
                let drp = &w.drp[k - 1];
                let c = drp.channels;
                let p = format!("stage{k}.drp");
                let mut arena = Arena::new(mem.bytes_mut());

                let mut f_d = vec![0.0; c * n];
                let twin_nd = g.v(&format!("stage{k}.normal_d"));
                mfe_features(&drp.mfe, c, &twin_nd, (h, wd), &mut arena, &mut f_d).unwrap();
                report.check(
                    format!("{case} {p}.f_d"),
                    &f_d,
                    &g.v(&format!("{p}.f_d")),
                    REL_L2,
                );
                let mut f_m = vec![0.0; c * n];
                mfe_features(&drp.mfe, c, &prior_normal, (h, wd), &mut arena, &mut f_m).unwrap();
                report.check(
                    format!("{case} {p}.f_m"),
                    &f_m,
                    &g.v(&format!("{p}.f_m")),
                    REL_L2,
                );

                let (twin_fd, twin_fm) = (g.v(&format!("{p}.f_d")), g.v(&format!("{p}.f_m")));
                let mut raws = Vec::new();
                for (i, (q, kv)) in [(&twin_fm, &twin_fd), (&twin_fd, &twin_fm)]
                    .into_iter()
                    .enumerate()
                {
                    let name = format!("{p}.dpm{}", i + 1);
                    let mut f_dif = vec![0.0; c * n];
                    let mut raw = vec![0.0; n];
                    dpm_raw(
                        &drp.dpm[i],
                        c,
                        q,
                        kv,
                        n,
                        &mut arena,
                        Some(&mut f_dif),
                        &mut raw,
                    )
                    .unwrap();
                    report.check(
                        format!("{case} {name}.f_dif"),
                        &f_dif,
                        &g.v(&format!("{name}.f_dif")),
                        REL_L2,
                    );
                    report.check(
                        format!("{case} {name}.raw"),
                        &raw,
                        &g.v(&format!("{name}.raw")),
                        REL_L2,
                    );
                    raws.push(g.v(&format!("{name}.raw")));
                }
                let want_range = g.v(&format!("stage{k}.range"));
                let mut range = vec![0.0; n];
                combine_ranges(&raws[0], &raws[1], &scale, &mut range).unwrap();
                report.check(
                    format!("{case} stage{k}.range (from twin raws)"),
                    &range,
                    &want_range,
                    REL_L2,
                );

                let d_cur = g.v(&d_cur_name(k));
                let mut arena = Arena::new(mem.bytes_mut());
                depth_range(
                    drp,
                    &d_cur,
                    &prior_normal,
                    (h, wd),
                    &k_half,
                    &scale,
                    &mut arena,
                    &mut range,
                )
                .unwrap();
                report.check(
                    format!("{case} stage{k}.range (whole DRP from {})", d_cur_name(k)),
                    &range,
                    &want_range,
                    REL_L2,
                );
                let plan = depth_range_plan(ArenaPlan::new(), drp.channels, n);
                assert_eq!(
                    arena.high_water(),
                    plan.bytes(),
                    "depth_range_plan is exact"
                );
                if k == 1 {
                    println!(
                        "     {case} DRP scratch {} bytes (= depth_range_plan)",
                        plan.bytes()
                    );
                }
            }
        }
    }
    report.finish();
}

#[test]
fn candidates_similarity_view_weights_and_cost_match_the_twin() {
    let mut mem = AlignedBuf::new(&vec![0u8; ARENA_BYTES]);
    let mut report = Report::default();
    let sets = golden_sets();
    for (stem, _, buf) in &sets {
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = ModelWeights::bind(&blob).unwrap();
        for g in cases(stem) {
            let case = g.name().to_string();
            let (feats, fs) = g.f32("features");
            let (views, ch, h, wd) = (fs[0], fs[1], fs[2], fs[3]);
            let (n, plane) = (h * wd, ch * h * wd);
            let sources = views - 1;
            let reference = g.half_camera(0);
            let homs: Vec<PairHomography> = (1..views)
                .map(|i| PairHomography::new(&reference, &g.half_camera(i)).unwrap())
                .collect();
            let dims = MapDims::new(ch, h, wd);
            let twin_weights = g.v("view_weights");
            let mut scratch = vec![0.0f32; ch];
            for k in 1..=STAGES {
                let (want_cand, cs) = g.f32(&format!("stage{k}.candidates"));
                let d = cs[0];
                // Offsets from d_min as the network builds them; the golden holds offset + d_min.
                let d_min = g.scalar("input.d_min");
                let mut cand = vec![0.0; d * n];
                range_candidates(
                    &g.v(&d_cur_offset_name(k)),
                    &g.v(&format!("stage{k}.range")),
                    d,
                    &mut cand,
                )
                .unwrap();
                let absolute: Vec<f32> = cand.iter().map(|c| c + d_min).collect();
                report.check_abs(
                    format!("{case} stage{k}.candidates"),
                    &absolute,
                    &want_cand,
                    CANDIDATE_REL_L2,
                    DEPTH_M,
                );

                let want_sim = g.v(&format!("stage{k}.similarity"));
                let mut sims = vec![0.0f32; sources * d * n];
                for (i, (hom, out)) in homs.iter().zip(sims.chunks_exact_mut(d * n)).enumerate() {
                    let src = &feats[(i + 1) * plane..(i + 2) * plane];
                    similarity(
                        &feats[..plane],
                        dims,
                        src,
                        dims,
                        hom,
                        Candidates::absolute(&want_cand),
                        d,
                        &mut scratch,
                        out,
                    )
                    .unwrap();
                }
                report.check(
                    format!("{case} stage{k}.similarity"),
                    &sims,
                    &want_sim,
                    REL_L2,
                );

                if k == 1 {
                    let mut weights = vec![0.0f32; sources * n];
                    for (s, out) in want_sim
                        .chunks_exact(d * n)
                        .zip(weights.chunks_exact_mut(n))
                    {
                        let mut arena = Arena::new(mem.bytes_mut());
                        view_weight(&w.view_weight, s, d, n, &mut arena, out).unwrap();
                    }
                    report.check(
                        format!("{case} view_weights"),
                        &weights,
                        &twin_weights,
                        REL_L2,
                    );
                }

                let mut cost = vec![0.0f32; d * n];
                fuse_cost(&want_sim, &twin_weights, sources, d, n, &mut cost).unwrap();
                report.check(
                    format!("{case} stage{k}.cost"),
                    &cost,
                    &g.v(&format!("stage{k}.cost")),
                    REL_L2,
                );
            }
        }
    }
    report.finish();
}

/// The kernel's own chain from the inputs to each stage's cost: FPN features of every view,
/// homographies, the DRP (from the twin's D_cur, so each stage's cost is checked apart
/// from the kernel's own earlier stages), candidates, warp + correlation, stage-1 view
/// weights (reused), fusion.
#[test]
fn chained_stage_costs_match_the_twin() {
    let mut mem = AlignedBuf::new(&vec![0u8; ARENA_BYTES]);
    let mut report = Report::default();
    let sets = golden_sets();
    for (stem, _, buf) in &sets {
        let blob = Blob::parse(buf.bytes()).unwrap();
        let w = ModelWeights::bind(&blob).unwrap();
        for g in cases(stem) {
            let case = g.name().to_string();
            let (images, is) = g.f32("input.images");
            let (views, hh, ww) = (is[0], is[2], is[3]);
            let (h, wd) = (hh / 2, ww / 2);
            let n = h * wd;
            let fplane = feature_len(&w.fpn, hh, ww);
            let ch = fplane / n;
            let mut feats = vec![0.0f32; views * fplane];
            for (v, out) in feats.chunks_exact_mut(fplane).enumerate() {
                let img = &images[v * 3 * hh * ww..(v + 1) * 3 * hh * ww];
                let stats = ImageStats::of(img, hh, ww).unwrap();
                fpn_features(
                    &w.fpn,
                    img,
                    (hh, ww),
                    &stats,
                    &mut Arena::new(mem.bytes_mut()),
                    out,
                )
                .unwrap();
            }
            let reference = g.half_camera(0);
            let homs: Vec<PairHomography> = (1..views)
                .map(|i| PairHomography::new(&reference, &g.half_camera(i)).unwrap())
                .collect();
            let sources: Vec<Source<'_>> = homs
                .iter()
                .enumerate()
                .map(|(i, hom)| Source {
                    features: &feats[(i + 1) * fplane..(i + 2) * fplane],
                    height: h,
                    width: wd,
                    homography: hom,
                    layout: MapLayout::ChannelFirst,
                })
                .collect();
            let scale = RangeScale::new(
                g.scalar("input.d_min"),
                g.scalar("input.d_max"),
                g.scalar("input.interval"),
            )
            .unwrap();
            let prior_normal = g.v("prior.normal");
            let mut weights = vec![0.0f32; (views - 1) * n];
            for k in 1..=STAGES {
                let d = w.config.candidates[k - 1];
                let d_cur = g.v(&d_cur_name(k));
                let d_cur_offset = g.v(&d_cur_offset_name(k));
                let mut range = vec![0.0; n];
                let mut arena = Arena::new(mem.bytes_mut());
                depth_range(
                    &w.drp[k - 1],
                    &d_cur,
                    &prior_normal,
                    (h, wd),
                    reference.intrinsics(),
                    &scale,
                    &mut arena,
                    &mut range,
                )
                .unwrap();
                let mut cand = vec![0.0; d * n];
                range_candidates(&d_cur_offset, &range, d, &mut cand).unwrap();
                let d_min = scale.d_min;
                let absolute: Vec<f32> = cand.iter().map(|c| c + d_min).collect();
                report.check_abs(
                    format!("{case} stage{k}.candidates (chained)"),
                    &absolute,
                    &g.v(&format!("stage{k}.candidates")),
                    REL_L2,
                    DEPTH_M,
                );
                let mut cost = vec![0.0; d * n];
                let vw = if k == 1 {
                    ViewWeights::Compute(&mut weights)
                } else {
                    ViewWeights::Reuse(&weights)
                };
                stage_cost(
                    &w.view_weight,
                    &feats[..fplane],
                    &sources,
                    MapDims::new(ch, h, wd),
                    Candidates {
                        offsets: &cand,
                        base: d_min,
                    },
                    d,
                    vw,
                    &mut arena,
                    &mut cost,
                )
                .unwrap();
                if k == 1 {
                    report.check(
                        format!("{case} view_weights (chained)"),
                        &weights,
                        &g.v("view_weights"),
                        REL_L2,
                    );
                }
                report.check(
                    format!("{case} stage{k}.cost (chained)"),
                    &cost,
                    &g.v(&format!("stage{k}.cost")),
                    REL_L2,
                );
                let cost_plan = stage_cost_plan(ArenaPlan::new(), views - 1, ch, d, n, k == 1);
                let drp_plan = depth_range_plan(ArenaPlan::new(), w.drp[k - 1].channels, n);
                // Exact on the reference loops; the fast view-weight path works in registers
                // and leaves its part of the plan unused.
                let planned = cost_plan.bytes().max(drp_plan.bytes());
                if Isa::best() == Isa::Scalar {
                    assert_eq!(
                        arena.high_water(),
                        planned,
                        "stage_cost_plan / depth_range_plan are exact"
                    );
                } else {
                    assert!(
                        arena.high_water() <= planned,
                        "stage_cost_plan / depth_range_plan bound the scratch"
                    );
                }
                println!(
                    "     {case} stage{k} cost scratch {} bytes (= stage_cost_plan)",
                    cost_plan.bytes()
                );
            }
        }
    }
    report.finish();
}

/// Wrong sizes and lengths come back as typed errors (never a panic), before any work.
#[test]
fn bad_inputs_are_typed_errors() {
    let buf = paper_f32_blob();
    let blob = Blob::parse(buf.bytes()).unwrap();
    let w = ModelWeights::bind(&blob).unwrap();
    let mut mem = AlignedBuf::new(&vec![0u8; 1 << 20]);
    let img = vec![0.5f32; 3 * 12 * 20];
    let stats = ImageStats::of(&img, 12, 20).unwrap();
    assert_eq!(stats.mean, [0.5; 3]);
    assert_eq!(stats.std, [0.0; 3]);
    // An awkward size (12 x 20, multiple of 4 only) runs; a constant image normalises to 0.
    let mut out = vec![0.0; feature_len(&w.fpn, 12, 20)];
    fpn_features(
        &w.fpn,
        &img,
        (12, 20),
        &stats,
        &mut Arena::new(mem.bytes_mut()),
        &mut out,
    )
    .unwrap();
    assert!(out.iter().all(|v| v.is_finite()));
    let err = fpn_features(
        &w.fpn,
        &img,
        (10, 24),
        &stats,
        &mut Arena::new(mem.bytes_mut()),
        &mut out,
    );
    assert!(matches!(err, Err(Error::Shape(_))), "{err:?}");
    let err = fpn_features(
        &w.fpn,
        &img[1..],
        (12, 20),
        &stats,
        &mut Arena::new(mem.bytes_mut()),
        &mut out,
    );
    assert!(matches!(err, Err(Error::Shape(_))), "{err:?}");
    // Too small an arena.
    let mut tiny = vec![0u8; 1024];
    let err = fpn_features(
        &w.fpn,
        &img,
        (12, 20),
        &stats,
        &mut Arena::new(&mut tiny),
        &mut out,
    );
    assert!(matches!(err, Err(Error::ArenaTooSmall { .. })), "{err:?}");
    // DRP: wrong normal length, bad range.
    let k = Intrinsics::new(100.0, 100.0, 5.0, 3.0).unwrap();
    let mut range = vec![0.0; 6 * 10];
    let err = depth_range(
        &w.drp[0],
        &[500.0; 60],
        &[0.0; 179],
        (6, 10),
        &k,
        &RangeScale::new(1.0, 2.0, 0.1).unwrap(),
        &mut Arena::new(mem.bytes_mut()),
        &mut range,
    );
    assert!(matches!(err, Err(Error::Shape(_))), "{err:?}");
    assert!(matches!(
        RangeScale::new(2.0, 1.0, 0.1),
        Err(Error::DepthRange { .. })
    ));
    // Cost: one candidate, mismatched stacks.
    assert!(range_candidates(&[1.0; 4], &[0.1; 4], 1, &mut [0.0; 4]).is_err());
    assert!(fuse_cost(&[0.0; 16], &[1.0; 4], 2, 2, 4, &mut [0.0; 8]).is_err());
    assert!(fuse_cost(&[0.0; 16], &[1.0; 8], 0, 2, 4, &mut [0.0; 8]).is_err());
}

/// Naive f64 conv2d (zero padding `k / 2`, one group) with optional bias and ReLU.
#[allow(clippy::too_many_arguments)]
fn conv_f64(
    x: &[f64],
    (cin, h, w): (usize, usize, usize),
    weight: &[f32],
    bias: Option<&[f32]>,
    cout: usize,
    k: usize,
    stride: usize,
    relu: bool,
) -> (Vec<f64>, usize, usize) {
    let pad = (k / 2) as isize;
    let (oh, ow) = (
        (h + 2 * (k / 2) - k) / stride + 1,
        (w + 2 * (k / 2) - k) / stride + 1,
    );
    let mut out = vec![0.0; cout * oh * ow];
    for o in 0..cout {
        for oy in 0..oh {
            for ox in 0..ow {
                let mut acc = bias.map_or(0.0, |b| f64::from(b[o]));
                for c in 0..cin {
                    for ky in 0..k {
                        for kx in 0..k {
                            let iy = (oy * stride + ky) as isize - pad;
                            let ix = (ox * stride + kx) as isize - pad;
                            if iy < 0 || ix < 0 || iy >= h as isize || ix >= w as isize {
                                continue;
                            }
                            let wv = weight[((o * cin + c) * k + ky) * k + kx];
                            acc += f64::from(wv) * x[(c * h + iy as usize) * w + ix as usize];
                        }
                    }
                }
                out[(o * oh + oy) * ow + ox] = if relu { acc.max(0.0) } else { acc };
            }
        }
    }
    (out, oh, ow)
}

/// The FPN on a non-square, awkward 12 x 20 seeded image against a naive f64 oracle built
/// from the raw safetensors weights (independent of the blob binding).
#[test]
fn fpn_on_an_awkward_size_matches_an_f64_oracle() {
    let specs = weight_specs(&format!("{STEM}.safetensors"));
    let get = |name: &str| -> &[f32] {
        &specs
            .iter()
            .find(|(n, _, _)| n == name)
            .unwrap_or_else(|| panic!("{name}"))
            .2
    };
    let buf = make_blob(&ModelConfig::PAPER, &specs, DType::F32, DType::F32);
    let blob = Blob::parse(buf.bytes()).unwrap();
    let w = ModelWeights::bind(&blob).unwrap();
    let (hh, ww) = (12, 20);
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let img: Vec<f32> = (0..3 * hh * ww)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        })
        .collect();
    let stats = ImageStats::of(&img, hh, ww).unwrap();
    let mut mem = AlignedBuf::new(&vec![0u8; 1 << 20]);
    let mut got = vec![0.0; feature_len(&w.fpn, hh, ww)];
    fpn_features(
        &w.fpn,
        &img,
        (hh, ww),
        &stats,
        &mut Arena::new(mem.bytes_mut()),
        &mut got,
    )
    .unwrap();

    // Oracle: f64 statistics and convolutions.
    let plane = hh * ww;
    let mut x = vec![0.0f64; 3 * plane];
    for c in 0..3 {
        let ch: Vec<f64> = img[c * plane..(c + 1) * plane]
            .iter()
            .map(|&v| f64::from(v))
            .collect();
        let mean = ch.iter().sum::<f64>() / plane as f64;
        let std = (ch.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / plane as f64).sqrt();
        for (i, v) in ch.iter().enumerate() {
            x[c * plane + i] = (v - mean) / (std + 1e-8);
        }
    }
    let b = 8;
    let layer = |x: &[f64], dims, name: &str, cout, k, s, relu, bias: bool| {
        let bias = bias.then(|| get(&format!("{name}.bias")));
        conv_f64(
            x,
            dims,
            get(&format!("{name}.weight")),
            bias,
            cout,
            k,
            s,
            relu,
        )
    };
    let (a, h0, w0) = layer(&x, (3, hh, ww), "fpn.conv0.0", b, 3, 1, true, true);
    let (a, ..) = layer(&a, (b, h0, w0), "fpn.conv0.1", b, 3, 1, true, true);
    let (a, h1, w1) = layer(&a, (b, h0, w0), "fpn.conv1.0", 2 * b, 5, 2, true, true);
    let (a, ..) = layer(&a, (2 * b, h1, w1), "fpn.conv1.1", 2 * b, 3, 1, true, true);
    let (c1, ..) = layer(&a, (2 * b, h1, w1), "fpn.conv1.2", 2 * b, 3, 1, true, true);
    let (a, h2, w2) = layer(&c1, (2 * b, h1, w1), "fpn.conv2.0", 4 * b, 5, 2, true, true);
    let (a, ..) = layer(&a, (4 * b, h2, w2), "fpn.conv2.1", 4 * b, 3, 1, true, true);
    let (c2, ..) = layer(&a, (4 * b, h2, w2), "fpn.conv2.2", 4 * b, 3, 1, true, true);
    let (mut merged, ..) = layer(&c1, (2 * b, h1, w1), "fpn.inner1", 4 * b, 1, 1, false, true);
    for c in 0..4 * b {
        for y in 0..h1 {
            for xx in 0..w1 {
                merged[(c * h1 + y) * w1 + xx] += c2[(c * h2 + y / 2) * w2 + xx / 2];
            }
        }
    }
    let (want, ..) = layer(
        &merged,
        (4 * b, h1, w1),
        "fpn.out2",
        2 * b,
        3,
        1,
        false,
        false,
    );
    let want: Vec<f32> = want.iter().map(|&v| v as f32).collect();
    let mut report = Report::default();
    report.check("12x20 FPN vs f64 oracle".to_string(), &got, &want, 1e-5);
    report.finish();
}
