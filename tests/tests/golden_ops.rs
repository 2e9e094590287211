//! The kernel's operators against the PyTorch twin's golden vectors (`tests/golden/`, seeded
//! `paper` weights; `tests/golden/README.md` has the cases and the command that makes them).
//!
//! Every check feeds the kernel the twin's own input of that step (so errors do not
//! accumulate) and compares with the twin's output at f32:
//! - softmax over depth of `stage{k}.logits` vs `stage{k}.prob`, and the regression with
//!   `stage{k}.candidates` vs `stage{k}.depth` (also the fused form and the confidence);
//! - depth-to-normal of the stage's D_cur (`prior.depth`, then `stage{k-1}.depth`) with K
//!   scaled to half resolution vs `stage{k}.normal_d`;
//! - the homography precompute vs `homography.rot/trans`, and warp + correlation of the
//!   source features vs `stage{k}.similarity`.
//!
//! Each check prints its relative L2 error and max abs error (`--nocapture`); a failure names
//! the first diverging tensor.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::geometry::{depth_to_normal, Intrinsics, NormalOrientation, PairHomography};
use adr_mvs_kernel::ops::sample::{sample_bilinear, MapDims};
use adr_mvs_kernel::ops::softmax::{
    confidence, depth_regression, softmax_depth, softmax_regression, Confidence, Hypotheses,
};
use adr_mvs_tests::golden::{d_cur_name, golden_stems, tol, GoldenFile, Report};

/// The golden cases of every weights file (manifest.json).
const CASES: [&str; 3] = ["whole", "corner", "far"];
/// The seeded `paper` set, which must be present.
const SEEDED_PREFIX: &str = "paper-seed0";
const STAGES: usize = 3;

/// Tolerances (`golden::tol`, tabled in tests/golden/README.md).
const PROB_REL_L2: f64 = tol::REL_L2;
const DEPTH_MAX_ABS_M: f64 = tol::DEPTH_M;
const NORMAL_REL_L2: f64 = tol::REL_L2;
const SIMILARITY_REL_L2: f64 = tol::REL_L2;
const HOMOGRAPHY_REL_L2: f64 = tol::SAME_FORMULA_REL_L2;
const CANDIDATE_REL_L2: f64 = tol::SAME_FORMULA_REL_L2;

/// Every golden file: each case of every golden set, the seeded set first.
fn all_goldens() -> Vec<GoldenFile> {
    golden_stems(SEEDED_PREFIX)
        .iter()
        .flat_map(|stem| {
            CASES
                .iter()
                .map(move |case| GoldenFile::load(&format!("{stem}-{case}.safetensors")))
        })
        .collect()
}

/// Largest angle in degrees between corresponding normals of two `(3, N)` maps (pixels where
/// either is the zero vector are skipped).
fn max_angle_deg(got: &[f32], want: &[f32], n: usize) -> f64 {
    let mut worst = 0.0f64;
    for j in 0..n {
        let a: [f64; 3] = std::array::from_fn(|c| f64::from(got[c * n + j]));
        let b: [f64; 3] = std::array::from_fn(|c| f64::from(want[c * n + j]));
        if a == [0.0; 3] || b == [0.0; 3] {
            continue;
        }
        let cross = [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ];
        let sin = cross.iter().map(|v| v * v).sum::<f64>().sqrt();
        let cos: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        worst = worst.max(sin.atan2(cos).to_degrees());
    }
    worst
}

#[test]
fn softmax_and_regression_match_the_twin() {
    let mut report = Report::default();
    for g in all_goldens() {
        let case = g.name();
        let (h, w) = g.half_dims();
        let n = h * w;
        for k in 1..=STAGES {
            let (logits, s) = g.f32(&format!("stage{k}.logits"));
            let d = s[0];
            assert_eq!(s, [d, h, w], "{case}: stage{k}.logits shape");
            let (want_prob, _) = g.f32(&format!("stage{k}.prob"));
            let (cand, cs) = g.f32(&format!("stage{k}.candidates"));
            assert_eq!(cs, s, "{case}: stage{k}.candidates shape");
            let (want_depth, _) = g.f32(&format!("stage{k}.depth"));
            let (want_conf, _) = g.f32(&format!("stage{k}.confidence"));

            let mut prob = vec![0.0; d * n];
            softmax_depth(&logits, d, n, &mut prob).unwrap();
            report.check_abs(
                format!("{case} stage{k}.prob"),
                &prob,
                &want_prob,
                PROB_REL_L2,
                f64::INFINITY,
            );

            // The twin's own probabilities through the kernel's regression: isolates it.
            let mut depth = vec![0.0; n];
            depth_regression(&want_prob, d, n, Hypotheses::PerPixel(&cand), &mut depth).unwrap();
            report.check_abs(
                format!("{case} stage{k}.depth (regression of twin prob)"),
                &depth,
                &want_depth,
                f64::INFINITY,
                DEPTH_MAX_ABS_M,
            );

            // Uniform hypotheses as the kernel will run them: `start = D_cur - R_k`,
            // `step = 2 R_k / (D_k - 1)` (the twin's `drp_candidates`, A11).
            let (d_cur, _) = g.f32(&d_cur_name(k));
            let (range, _) = g.f32(&format!("stage{k}.range"));
            let start: Vec<f32> = d_cur.iter().zip(&range).map(|(c, r)| c - r).collect();
            let step: Vec<f32> = range.iter().map(|r| 2.0 * r / (d - 1) as f32).collect();
            let uniform: Vec<f32> = (0..d * n)
                .map(|i| start[i % n] + (i / n) as f32 * step[i % n])
                .collect();
            report.check_abs(
                format!(
                    "{case} stage{k}.candidates (from {} and R_k)",
                    d_cur_name(k)
                ),
                &uniform,
                &cand,
                CANDIDATE_REL_L2,
                DEPTH_MAX_ABS_M,
            );
            let mut fused = vec![0.0; n];
            let mut conf = vec![0.0; n];
            softmax_regression(
                &logits,
                d,
                n,
                Hypotheses::Uniform {
                    start: &start,
                    step: &step,
                },
                &mut fused,
                Some((Confidence::MaxProb, &mut conf)),
            )
            .unwrap();
            report.check_abs(
                format!("{case} stage{k}.depth (fused softmax_regression, uniform)"),
                &fused,
                &want_depth,
                f64::INFINITY,
                DEPTH_MAX_ABS_M,
            );
            report.check_abs(
                format!("{case} stage{k}.confidence (fused)"),
                &conf,
                &want_conf,
                PROB_REL_L2,
                f64::INFINITY,
            );
            let mut conf2 = vec![0.0; n];
            confidence(&prob, d, n, Confidence::MaxProb, &mut conf2).unwrap();
            report.check_abs(
                format!("{case} stage{k}.confidence"),
                &conf2,
                &want_conf,
                PROB_REL_L2,
                f64::INFINITY,
            );
        }
    }
    report.finish();
}

#[test]
fn depth_to_normal_matches_the_twin() {
    let mut report = Report::default();
    for g in all_goldens() {
        let case = g.name();
        let (h, w) = g.half_dims();
        let k_half: Intrinsics = *g.half_camera(0).intrinsics();
        for k in 1..=STAGES {
            // The DRP's input, the stage's D_cur.
            let cur = d_cur_name(k);
            let (d_cur, s) = g.f32(&cur);
            assert_eq!(s, [h, w], "{case}: {cur} shape");
            let (want, _) = g.f32(&format!("stage{k}.normal_d"));
            let mut got = vec![0.0; 3 * h * w];
            depth_to_normal(
                &d_cur,
                h,
                w,
                &k_half,
                NormalOrientation::TowardCamera,
                &mut got,
            )
            .unwrap();
            println!(
                "     {case} stage{k}.normal_d: max angle {:.4} deg",
                max_angle_deg(&got, &want, h * w)
            );
            report.check_abs(
                format!("{case} stage{k}.normal_d (from {cur})"),
                &got,
                &want,
                NORMAL_REL_L2,
                f64::INFINITY,
            );
        }
    }
    report.finish();
}

#[test]
fn warp_and_correlation_match_the_twin() {
    let mut report = Report::default();
    for g in all_goldens() {
        let case = g.name();
        let (h, w) = g.half_dims();
        let n = h * w;
        let (feats, fs) = g.f32("features");
        let (views, ch) = (fs[0], fs[1]);
        let plane = ch * n;
        let reference = g.half_camera(0);
        let (want_rot, _) = g.f32("homography.rot");
        let (want_trans, _) = g.f32("homography.trans");
        let homs: Vec<PairHomography> = (1..views)
            .map(|i| PairHomography::new(&reference, &g.half_camera(i)).unwrap())
            .collect();
        let rot: Vec<f32> = homs.iter().flat_map(|p| p.rot().concat()).collect();
        let trans: Vec<f32> = homs.iter().flat_map(|p| p.trans().to_vec()).collect();
        report.check_abs(
            format!("{case} homography.rot"),
            &rot,
            &want_rot,
            HOMOGRAPHY_REL_L2,
            f64::INFINITY,
        );
        report.check_abs(
            format!("{case} homography.trans"),
            &trans,
            &want_trans,
            HOMOGRAPHY_REL_L2,
            f64::INFINITY,
        );

        let ref_feat = &feats[..plane];
        let dims = MapDims::new(ch, h, w);
        let mut warped = vec![0.0f32; ch];
        for k in 1..=STAGES {
            let (cand, cs) = g.f32(&format!("stage{k}.candidates"));
            let d = cs[0];
            let (want, _) = g.f32(&format!("stage{k}.similarity"));
            let mut got = vec![0.0f32; (views - 1) * d * n];
            for (i, hom) in homs.iter().enumerate() {
                let src = &feats[(i + 1) * plane..(i + 2) * plane];
                for y in 0..h {
                    for x in 0..w {
                        let rotated = hom.rotate_pixel(x as f32, y as f32);
                        let j = y * w + x;
                        for l in 0..d {
                            let sim = match hom.map_rotated(rotated, cand[l * n + j]) {
                                Some([u, v]) => {
                                    sample_bilinear(src, dims, u, v, &mut warped).unwrap();
                                    let dot: f32 =
                                        (0..ch).map(|c| ref_feat[c * n + j] * warped[c]).sum();
                                    dot / ch as f32
                                }
                                None => 0.0,
                            };
                            got[(i * d + l) * n + j] = sim;
                        }
                    }
                }
            }
            report.check_abs(
                format!("{case} stage{k}.similarity"),
                &got,
                &want,
                SIMILARITY_REL_L2,
                f64::INFINITY,
            );
        }
    }
    report.finish();
}
