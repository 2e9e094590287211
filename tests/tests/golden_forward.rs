//! The whole-network pieces of `adr_mvs_kernel::net` past the cost volume against the PyTorch
//! twin's golden vectors (`tests/golden/`, seeded `paper` weights turned into a kernel blob):
//!
//! - binding: `NetworkWeights::bind` finds every `stage{k}.reg.*` and `ndr.*` tensor and names
//!   a missing or wrongly shaped one;
//! - per stage and case, the NCA U-Net driver (`net::unet`) from the twin's fused cost and the
//!   twin's level geometry vs `stage{k}.logits` (rel. L2 <= 1e-4), in an arena of exactly
//!   `unet_plan` bytes.
//!
//! Figures print with `--nocapture`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::arena::{Arena, ArenaPlan};
use adr_mvs_kernel::blob::{Blob, ModelConfig};
use adr_mvs_kernel::error::{CameraError, Error, ModelError, ShapeError, TensorPart};
use adr_mvs_kernel::geometry::{Camera, DepthRange, Mat3, Mat3d, PairHomography};
use adr_mvs_kernel::net::cost::Source;
use adr_mvs_kernel::net::drp::RangeScale;
use adr_mvs_kernel::net::forward::{forward, forward_plan};
use adr_mvs_kernel::net::fpn::{fpn_features, ImageStats};
use adr_mvs_kernel::net::ndr::{ndr_plan, refine_depth};
use adr_mvs_kernel::net::stages::{
    prior_depth_offset, prior_normals, run_stages, stages_plan, MonoKind, MonoRange, StageInputs,
    StageOutputs,
};
use adr_mvs_kernel::net::unet::{unet, unet_plan, UnetDims};
use adr_mvs_kernel::net::NetworkWeights;
use adr_mvs_kernel::ops::nca::NcaLevel;
use adr_mvs_kernel::ops::sample::{MapDims, MapLayout};
use adr_mvs_kernel::ops::volume::VolumeFormat;
use adr_mvs_kernel::weights::DType;
use adr_mvs_tests::golden::tol;
use adr_mvs_tests::golden::{
    errors, golden_sets, make_blob, paper_f32_blob, weight_specs, GoldenFile, Job, Outs, Report,
    Spec, StageLevel0,
};
use adr_mvs_tests::AlignedBuf;

const CASES: [&str; 3] = ["whole", "corner", "far"];
const STEM: &str = "paper-seed0";
const STAGES: usize = 3;
const REL_L2: f64 = tol::REL_L2;
const DEPTH_ABS: f64 = tol::DEPTH_M;

#[test]
fn network_binding_finds_the_unets_and_ndr_and_names_a_bad_tensor() {
    let specs = weight_specs(&format!("{STEM}.safetensors"));
    let buf = make_blob(&ModelConfig::PAPER, &specs, DType::F32, DType::F32);
    let blob = Blob::parse(buf.bytes()).unwrap();
    let w = NetworkWeights::bind(&blob).unwrap();
    assert_eq!(w.reg[2].base, 8);
    assert_eq!(w.reg[0].layers[6].conv.len(), 64 * 576 * 3);
    assert!(w.reg[1].layers[10].bias.is_none() && w.reg[1].layers[9].bias.is_some());
    assert_eq!(w.reg[0].layers[0].offset_bias.len(), 18);
    assert_eq!((w.ndr.channels, w.ndr.r0.weights.len()), (8, 8 * 16 * 9));
    assert!(w.ndr.r1.bias.is_none());

    let fewer: Vec<Spec> = specs
        .iter()
        .filter(|(n, _, _)| n != "stage3.reg.conv9.offset.bias")
        .cloned()
        .collect();
    let buf = make_blob(&ModelConfig::PAPER, &fewer, DType::F32, DType::F32);
    let err = NetworkWeights::bind(&Blob::parse(buf.bytes()).unwrap()).unwrap_err();
    println!("missing: {err}");
    assert_eq!(
        err,
        Error::Model(ModelError::MissingTensor {
            layer: "stage3.reg.conv9.offset",
            part: TensorPart::Bias,
        })
    );

    let wrong: Vec<Spec> = specs
        .iter()
        .map(|(n, s, v)| {
            if n == "ndr.rn0.weight" {
                (n.clone(), vec![8, 2, 3, 3], v[..8 * 2 * 9].to_vec())
            } else {
                (n.clone(), s.clone(), v.clone())
            }
        })
        .collect();
    let buf = make_blob(&ModelConfig::PAPER, &wrong, DType::F32, DType::F32);
    let err = NetworkWeights::bind(&Blob::parse(buf.bytes()).unwrap()).unwrap_err();
    println!("wrong shape: {err}");
    assert_eq!(
        err,
        Error::Model(ModelError::WrongShape {
            layer: "ndr.rn0",
            part: TensorPart::Weight,
            got: [8, 2, 3, 3, 0],
            expected: [8, 3, 3, 3, 0],
        })
    );
}

/// Relative L2 error of the U-Net's logits against the twin with f16 volumes.
const F16_LOGITS_TOL: f64 = 1e-3;

#[test]
fn unet_logits_match_the_twin_in_every_case() {
    let sets = golden_sets();
    let blobs: Vec<Blob<'_>> = sets
        .iter()
        .map(|(_, _, b)| Blob::parse(b.bytes()).unwrap())
        .collect();
    let nets: Vec<NetworkWeights<'_>> = blobs
        .iter()
        .map(|b| NetworkWeights::bind(b).unwrap())
        .collect();
    let mut failures = Vec::new();
    for (w, stem, case) in stem_cases(&nets, &sets) {
        let golden = GoldenFile::load(&format!("{stem}-{case}.safetensors"));
        let fs = golden.f32("features").1;
        let (fc, h, wd) = (fs[1], fs[2], fs[3]);
        for stage in 1..=STAGES {
            let p = format!("stage{stage}");
            let (cost, cs) = golden.f32(&format!("{p}.cost"));
            let d = cs[0];
            let lv = StageLevel0::from_golden(&golden, stage, d);
            let view = lv.view();
            let mut f32_bytes = 0;
            for volumes in [VolumeFormat::F32, VolumeFormat::F16] {
                let dims = UnetDims {
                    base: w.reg[stage - 1].base,
                    depth: d,
                    height: h,
                    width: wd,
                    feat_channels: fc,
                    volumes,
                };
                let bytes = unet_plan(ArenaPlan::new(), &dims).bytes();
                let mut mem = AlignedBuf::new(&vec![0u8; bytes]);
                let mut arena = Arena::new(mem.bytes_mut());
                let mut logits = cost.clone();
                unet(&w.reg[stage - 1], &dims, &view, &mut logits, &mut arena).unwrap();
                let v = volumes.name();
                assert_eq!(
                    arena.high_water(),
                    bytes,
                    "{stem} {case} {p} {v}: plan is exact"
                );
                let (want, _) = golden.f32(&format!("{p}.logits"));
                let (rel, abs) = errors(&logits, &want);
                println!(
                    "{case:<6} {p}.logits {v} rel.L2 {rel:.3e} max|e| {abs:.3e} (arena {bytes} B)"
                );
                // f16 volumes: each layer's output rounded to 11 bits (docs/memory.md).
                let tol = match volumes {
                    VolumeFormat::F32 => logits_tol(stem),
                    VolumeFormat::F16 => F16_LOGITS_TOL,
                };
                if rel.is_nan() || rel > tol {
                    failures.push(format!("{stem} {case} {p}.logits {v}: rel. L2 {rel:e}"));
                }
                match volumes {
                    VolumeFormat::F32 => f32_bytes = bytes,
                    // The four volumes (c0, c2, c4 and the working one: 2.25 B D n elements)
                    // take 2 bytes less per element, up to each buffer's alignment padding.
                    VolumeFormat::F16 => {
                        let elems = 9 * dims.base * d * h * wd / 4;
                        let saved = f32_bytes - bytes;
                        assert!(
                            saved.abs_diff(2 * elems) <= 4 * 64,
                            "{stem} {case} {p}: f16 plan saves {saved} B, volumes {elems} elements"
                        );
                    }
                }
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn unet_rejects_sizes_not_divisible_by_eight_and_a_short_arena() {
    let buf = paper_f32_blob();
    let blob = Blob::parse(buf.bytes()).unwrap();
    let w = NetworkWeights::bind(&blob).unwrap();
    let (h, wd, d, fc) = (12, 16, 8, 16);
    let n = h * wd;
    let (start, step, normal, feat) = (
        vec![1.0; n],
        vec![0.1; n],
        vec![0.0; 3 * n],
        vec![0.5; fc * n],
    );
    let view = NcaLevel {
        start: &start,
        step: &step,
        normal: &normal,
        feat: &feat,
        fx: 10.0,
        fy: 10.0,
        cx: 8.0,
        cy: 6.0,
        depth_base: 0.0,
    };
    let mut dims = UnetDims {
        base: 8,
        depth: d,
        height: h,
        width: wd,
        feat_channels: fc,
        volumes: VolumeFormat::F32,
    };
    let mut cost = vec![0.0; d * n];
    let mut mem = AlignedBuf::new(&vec![0u8; 1 << 20]);
    let mut arena = Arena::new(mem.bytes_mut());
    let err = unet(&w.reg[0], &dims, &view, &mut cost, &mut arena).unwrap_err();
    assert!(
        matches!(err, Error::Shape(ShapeError::Unsupported { got: 12, .. })),
        "{err:?}"
    );
    // 16 x 16 is fine but the arena is one byte short of the plan.
    dims.height = 16;
    let n = 16 * 16;
    let (start, step, normal, feat) = (
        vec![1.0; n],
        vec![0.1; n],
        vec![0.0; 3 * n],
        vec![0.5; fc * n],
    );
    let view = NcaLevel {
        start: &start,
        step: &step,
        normal: &normal,
        feat: &feat,
        ..view
    };
    let mut cost = vec![0.0; d * n];
    let need = unet_plan(ArenaPlan::new(), &dims).bytes();
    let mut mem = AlignedBuf::new(&vec![0u8; need - 1]);
    let mut arena = Arena::new(mem.bytes_mut());
    let err = unet(&w.reg[0], &dims, &view, &mut cost, &mut arena).unwrap_err();
    assert_eq!(
        err,
        Error::ArenaTooSmall {
            need,
            have: need - 1
        }
    );
}

/// The logits tolerance for a golden set.
fn logits_tol(_stem: &str) -> f64 {
    REL_L2
}

#[test]
fn stages_chained_from_the_images_match_the_twin_in_every_case() {
    let sets = golden_sets();
    let blobs: Vec<Blob<'_>> = sets
        .iter()
        .map(|(_, _, b)| Blob::parse(b.bytes()).unwrap())
        .collect();
    let nets: Vec<NetworkWeights<'_>> = blobs
        .iter()
        .map(|b| NetworkWeights::bind(b).unwrap())
        .collect();
    let mut report = Report::default();
    for (w, stem, case) in stem_cases(&nets, &sets) {
        let g = GoldenFile::load(&format!("{stem}-{case}.safetensors"));
        let (images, is) = g.f32("input.images");
        let (views, hh, ww) = (is[0], is[2], is[3]);
        let (h, wd) = (hh / 2, ww / 2);
        let n = h * wd;
        let fc = w.model.config.feature_channels;
        let fplane = fc * n;
        let mut mem = AlignedBuf::new(&vec![0u8; 32 << 20]);
        let mut feats = vec![0.0f32; views * fplane];
        for (v, out) in feats.chunks_exact_mut(fplane).enumerate() {
            let img = &images[v * 3 * hh * ww..(v + 1) * 3 * hh * ww];
            let stats = ImageStats::of(img, hh, ww).unwrap();
            let mut arena = Arena::new(mem.bytes_mut());
            fpn_features(&w.model.fpn, img, (hh, ww), &stats, &mut arena, out).unwrap();
        }
        let (d_min, d_max) = (g.scalar("input.d_min"), g.scalar("input.d_max"));
        let mono_range = g.v("input.mono_range");
        let mono = MonoRange {
            r_min: mono_range[0],
            r_max: mono_range[1],
            kind: MonoKind::Inverse,
        };
        let mut d_m = vec![0.0f32; n];
        prior_depth_offset(
            &g.v("input.mono_depth"),
            (hh, ww),
            &mono,
            d_min,
            d_max,
            &mut d_m,
        )
        .unwrap();
        report.check_abs(
            format!("{stem} {case} prior.depth_offset"),
            &d_m,
            &g.v("prior.depth_offset"),
            REL_L2,
            DEPTH_ABS,
        );
        let mut n_full = vec![0.0f32; 3 * hh * ww];
        let mut n_half = vec![0.0f32; 3 * n];
        prior_normals(
            &g.v("input.mono_normal"),
            (hh, ww),
            &mut n_full,
            &mut n_half,
        )
        .unwrap();
        report.check(
            format!("{stem} {case} prior.normal_full"),
            &n_full,
            &g.v("prior.normal_full"),
            REL_L2,
        );
        report.check(
            format!("{stem} {case} prior.normal"),
            &n_half,
            &g.v("prior.normal"),
            REL_L2,
        );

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
        let scale = RangeScale::new(d_min, d_max, g.scalar("input.interval")).unwrap();
        let inputs = StageInputs {
            reference: &feats[..fplane],
            sources: &sources,
            dims: MapDims::new(fc, h, wd),
            k_half: reference.intrinsics(),
            scale: &scale,
            prior_normal: &n_half,
        };
        let mut bufs = vec![vec![0.0f32; n]; 9];
        let (dep, rest) = bufs.split_at_mut(3);
        let (rng, conf) = rest.split_at_mut(3);
        let [d1, d2, d3] = dep else { unreachable!() };
        let [r1, r2, r3] = rng else { unreachable!() };
        let [c1, c2, c3] = conf else { unreachable!() };
        let mut out = StageOutputs {
            depth: [d1, d2, d3],
            range: [r1, r2, r3],
            confidence: [c1, c2, c3],
        };
        let plan = stages_plan(ArenaPlan::new(), &w.model.config, views - 1, h, wd);
        let mut mem = AlignedBuf::new(&vec![0u8; plan.bytes()]);
        let mut arena = Arena::new(mem.bytes_mut());
        run_stages(w, &inputs, &d_m, &mut arena, &mut out).unwrap();
        assert_eq!(arena.high_water(), plan.bytes(), "stages_plan is exact");
        println!("{stem} {case} stage loop arena {} bytes", plan.bytes());
        for k in 0..STAGES {
            let p = format!("stage{}", k + 1);
            report.check(
                format!("{stem} {case} {p}.range"),
                out.range[k],
                &g.v(&format!("{p}.range")),
                REL_L2,
            );
            report.check_abs(
                format!("{stem} {case} {p}.depth"),
                out.depth[k],
                &g.v(&format!("{p}.depth")),
                REL_L2,
                DEPTH_ABS,
            );
            report.check_abs(
                format!("{stem} {case} {p}.confidence"),
                out.confidence[k],
                &g.v(&format!("{p}.confidence")),
                tol::CONFIDENCE_REL_L2,
                tol::CONFIDENCE_ABS,
            );
        }
        // NDR on our own stage-3 depth and on the twin's (isolated).
        let plan = ndr_plan(ArenaPlan::new(), w.ndr.channels, hh, ww);
        let mut mem = AlignedBuf::new(&vec![0u8; plan.bytes()]);
        let want = g.v("depth_ref");
        for (what, d3) in [
            ("chained", out.depth[2].to_vec()),
            ("twin D_pred", g.v("stage3.depth")),
        ] {
            let mut d_ref = vec![f32::NAN; hh * ww];
            let mut arena = Arena::new(mem.bytes_mut());
            refine_depth(
                &w.ndr,
                &d3,
                (h, wd),
                &n_full,
                d_min,
                d_max,
                &mut arena,
                &mut d_ref,
            )
            .unwrap();
            assert_eq!(arena.high_water(), plan.bytes(), "ndr_plan is exact");
            report.check_abs(
                format!("{stem} {case} depth_ref ({what})"),
                &d_ref,
                &want,
                REL_L2,
                DEPTH_ABS,
            );
        }
    }
    report.finish();
}

/// Every (weights, stem, case) of the golden sets: the seeded paper set and any trained one.
fn stem_cases<'a>(
    nets: &'a [NetworkWeights<'a>],
    sets: &'a [(String, ModelConfig, AlignedBuf)],
) -> Vec<(&'a NetworkWeights<'a>, &'a str, &'static str)> {
    nets.iter()
        .zip(sets)
        .flat_map(|(w, (stem, _, _))| CASES.iter().map(move |&c| (w, stem.as_str(), c)))
        .collect()
}

fn paper_weights() -> AlignedBuf {
    make_blob(
        &ModelConfig::PAPER,
        &weight_specs(&format!("{STEM}.safetensors")),
        DType::F32,
        DType::F32,
    )
}

#[test]
fn forward_matches_the_twin_end_to_end() {
    let sets = golden_sets();
    let blobs: Vec<Blob<'_>> = sets
        .iter()
        .map(|(_, _, b)| Blob::parse(b.bytes()).unwrap())
        .collect();
    let nets: Vec<NetworkWeights<'_>> = blobs
        .iter()
        .map(|b| NetworkWeights::bind(b).unwrap())
        .collect();
    let mut report = Report::default();
    for (w, stem, case) in stem_cases(&nets, &sets) {
        let g = GoldenFile::load(&format!("{stem}-{case}.safetensors"));
        let job = Job::from_golden(&g);
        let plan = forward_plan(&w.model.config, job.hh, job.ww, job.views);
        println!(
            "{stem} {case}: forward arena {} bytes for {}x{}, {} views",
            plan.bytes(),
            job.ww,
            job.hh,
            job.views
        );
        let mut mem = AlignedBuf::new(&vec![0u8; plan.bytes()]);
        let mut arena = Arena::new(mem.bytes_mut());
        let mut outs = Outs::new(job.hh, job.ww);
        forward(
            w,
            &job.job(&job.view_images()),
            &mut arena,
            &mut outs.view(),
        )
        .unwrap();
        assert_eq!(arena.high_water(), plan.bytes(), "forward_plan is exact");
        for k in 0..STAGES {
            let p = format!("stage{}", k + 1);
            report.check(
                format!("{stem} {case} fwd {p}.range"),
                &outs.range[k],
                &g.v(&format!("{p}.range")),
                REL_L2,
            );
            report.check_abs(
                format!("{stem} {case} fwd {p}.depth"),
                &outs.depth[k],
                &g.v(&format!("{p}.depth")),
                REL_L2,
                DEPTH_ABS,
            );
        }
        report.check_abs(
            format!("{stem} {case} fwd stage3.confidence"),
            &outs.conf,
            &g.v("stage3.confidence"),
            tol::CONFIDENCE_REL_L2,
            tol::CONFIDENCE_ABS,
        );
        report.check_abs(
            format!("{stem} {case} fwd depth_ref"),
            &outs.d_ref,
            &g.v("depth_ref"),
            REL_L2,
            DEPTH_ABS,
        );
    }
    report.finish();
}

/// `forward` on the whole case with `edit` applied to the job, and an arena of `bytes`
/// (the plan's if `None`).
fn forward_err(edit: impl FnOnce(&mut Job), bytes: Option<usize>) -> Error {
    let buf = paper_weights();
    let blob = Blob::parse(buf.bytes()).unwrap();
    let w = NetworkWeights::bind(&blob).unwrap();
    let g = GoldenFile::load(&format!("{STEM}-whole.safetensors"));
    let mut job = Job::from_golden(&g);
    let mut outs = Outs::new(job.hh, job.ww);
    edit(&mut job);
    let plan = forward_plan(&w.model.config, job.hh, job.ww, job.views).bytes();
    let mut mem = AlignedBuf::new(&vec![0u8; bytes.unwrap_or(plan.min(64 << 20))]);
    let mut arena = Arena::new(mem.bytes_mut());
    let err = forward(
        &w,
        &job.job(&job.view_images()),
        &mut arena,
        &mut outs.view(),
    )
    .unwrap_err();
    assert_eq!(arena.high_water(), 0, "no work before the error");
    println!("{err}");
    err
}

#[test]
fn a_nan_camera_is_refused_by_camera_validation() {
    let mut k: Mat3 = [[100.0, 0.0, 16.0], [0.0, 100.0, 16.0], [0.0, 0.0, 1.0]];
    k[0][2] = f32::NAN;
    let id: Mat3d = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let err = Camera::from_matrices(&k, id, [0.0; 3]).unwrap_err();
    assert_eq!(err, Error::Camera(CameraError::NonFinite));
    k[0][2] = 16.0;
    let err = Camera::from_matrices(&k, id, [f64::NAN, 0.0, 0.0]).unwrap_err();
    assert_eq!(err, Error::Camera(CameraError::NonFinite));
}

#[test]
fn a_singular_camera_is_refused_by_camera_validation() {
    let k: Mat3 = [[0.0, 0.0, 16.0], [0.0, 100.0, 16.0], [0.0, 0.0, 1.0]];
    let id: Mat3d = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let err = Camera::from_matrices(&k, id, [0.0; 3]).unwrap_err();
    assert_eq!(err, Error::Camera(CameraError::SingularIntrinsics));
}

#[test]
fn an_empty_depth_range_is_refused() {
    assert_eq!(
        DepthRange::new(5.0, 5.0).unwrap_err(),
        Error::DepthRange {
            d_min: 5.0,
            d_max: 5.0
        }
    );
    assert!(DepthRange::new(6.0, 5.0).is_err());
}

#[test]
fn forward_refuses_a_wrong_image_length() {
    let err = forward_err(|j| j.images.truncate(j.images.len() - 1), None);
    assert!(
        matches!(
            err,
            Error::Shape(ShapeError::LengthMismatch {
                what: "image",
                got: 3071,
                expected: 3072
            })
        ),
        "{err:?}"
    );
}

#[test]
fn forward_refuses_a_wrong_camera_count() {
    let err = forward_err(|j| j.cameras.truncate(2), None);
    assert!(
        matches!(
            err,
            Error::Shape(ShapeError::LengthMismatch {
                what: "cameras",
                ..
            })
        ),
        "{err:?}"
    );
}

#[test]
fn forward_refuses_a_wrong_mono_length() {
    let err = forward_err(|j| j.mono.push(0.0), None);
    assert!(
        matches!(
            err,
            Error::Shape(ShapeError::LengthMismatch {
                what: "mono depth",
                ..
            })
        ),
        "{err:?}"
    );
}

#[test]
fn forward_refuses_a_wrong_output_length() {
    let buf = paper_weights();
    let blob = Blob::parse(buf.bytes()).unwrap();
    let w = NetworkWeights::bind(&blob).unwrap();
    let g = GoldenFile::load(&format!("{STEM}-whole.safetensors"));
    let job = Job::from_golden(&g);
    let mut outs = Outs::new(job.hh, job.ww);
    outs.range[1].pop();
    let mut mem = AlignedBuf::new(&vec![0u8; 1 << 20]);
    let mut arena = Arena::new(mem.bytes_mut());
    let err = forward(
        &w,
        &job.job(&job.view_images()),
        &mut arena,
        &mut outs.view(),
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            Error::Shape(ShapeError::LengthMismatch {
                what: "stage range",
                ..
            })
        ),
        "{err:?}"
    );
}

#[test]
fn forward_refuses_a_size_not_divisible_by_sixteen() {
    // 24 x 32: the images keep their own length, so the size is refused first.
    let err = forward_err(|j| j.hh = 24, None);
    assert_eq!(
        err,
        Error::Shape(ShapeError::Unsupported {
            what: "image height not a multiple of 16",
            got: 24
        })
    );
}

#[test]
fn forward_refuses_a_single_view() {
    let err = forward_err(|j| j.views = 1, None);
    assert!(
        matches!(err, Error::Shape(ShapeError::Unsupported { got: 1, .. })),
        "{err:?}"
    );
}

#[test]
fn forward_reports_a_short_arena_before_any_work() {
    let need = {
        let g = GoldenFile::load(&format!("{STEM}-whole.safetensors"));
        let j = Job::from_golden(&g);
        forward_plan(&ModelConfig::PAPER, j.hh, j.ww, j.views).bytes()
    };
    let err = forward_err(|_| {}, Some(need - 1));
    assert_eq!(
        err,
        Error::ArenaTooSmall {
            need,
            have: need - 1
        }
    );
}
