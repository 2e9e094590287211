//! Cameras parsed from a written synthetic dataset are consistent with its GT depth: a point
//! rendered in one view projects, in every view, to a pixel whose GT depth is its camera z.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::needless_range_loop
)]

use adr_mvs_host_sim::dataset::Dataset;
use adr_mvs_host_sim::synth::{synthesize_scene, write_dataset, SynthConfig};

fn small_config() -> SynthConfig {
    SynthConfig {
        scenes: 2,
        views: 3,
        seed: 99,
        width: 160,
        height: 80,
        gsd: 0.48,
        ..SynthConfig::test_preset()
    }
}

fn temp_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("adr-mvs-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn parsed_cameras_match_the_renderer() {
    let cfg = small_config();
    let dir = temp_dir("proj-cams");
    write_dataset(&cfg, &dir, |_| {}).unwrap();
    let ds = Dataset::open(&dir, 3).unwrap();
    assert_eq!(ds.samples.len(), cfg.scenes * cfg.views);
    let scene = synthesize_scene(&cfg, 1).unwrap();
    for s in ds.samples.iter().filter(|s| s.reference.set == scene.name) {
        let got = &s.reference.camera;
        let want = &scene.views[s.reference.view].camera;
        // Files store 9 decimals of R and 6 of t: far below a pixel at 550 m.
        for i in 0..3 {
            for j in 0..3 {
                assert!((got.r[i][j] - want.r[i][j]).abs() < 1e-8, "R[{i}][{j}]");
            }
            assert!((got.t[i] - want.t[i]).abs() < 1e-4, "t[{i}]");
        }
        assert!((got.f - want.f).abs() < 1e-6);
        assert_eq!(
            (s.reference.width, s.reference.height),
            (cfg.width, cfg.height)
        );
        // Nadir-ish: the optical axis points down in the world (OpenCV z = -world Z).
        assert!(
            got.r[2][2] < -0.99,
            "camera must look down, r[2] = {:?}",
            got.r[2]
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn rendered_points_reproject_to_their_depth_in_every_view() {
    let cfg = small_config();
    let dir = temp_dir("proj-depth");
    write_dataset(&cfg, &dir, |_| {}).unwrap();
    let ds = Dataset::open(&dir, 3).unwrap();
    let (mut checked, mut bad, mut occluded) = (0usize, 0usize, 0usize);
    for s in &ds.samples {
        let views: Vec<_> = std::iter::once(&s.reference).chain(&s.sources).collect();
        let depths: Vec<_> = views.iter().map(|v| v.load_depth().unwrap()).collect();
        let (w, h) = (s.reference.width, s.reference.height);
        let ref_depth = &depths[0];
        for v in (2..h - 2).step_by(3) {
            for u in (2..w - 2).step_by(3) {
                let d = f64::from(ref_depth.data[v * w + u]);
                assert!(d > 0.0, "every pixel of a synthetic view hits the scene");
                let x = s.reference.camera.backproject(u as f64, v as f64, d);
                for (view, depth) in views.iter().zip(&depths) {
                    let (pu, pv, z) = view.camera.project(x).unwrap();
                    let (iu, iv) = (pu.round(), pv.round());
                    if iu < 1.0 || iv < 1.0 || iu > (w - 2) as f64 || iv > (h - 2) as f64 {
                        continue;
                    }
                    let (iu, iv) = (iu as usize, iv as usize);
                    let at = |a: usize, b: usize| f64::from(depth.data[b * w + a]);
                    let g = at(iu, iv);
                    // Tolerance: depth quantisation (1/64 m twice) plus half a pixel of the
                    // local depth variation (sub-pixel rounding of the projection).
                    let mut local = 0.0f64;
                    for (a, b) in [
                        (0, 1),
                        (2, 1),
                        (1, 0),
                        (1, 2),
                        (0, 0),
                        (2, 0),
                        (0, 2),
                        (2, 2),
                    ] {
                        local = local.max((at(iu + a - 1, iv + b - 1) - g).abs());
                    }
                    let tol = 2.0 / 64.0 + 0.5 * local + 1e-3;
                    if g < z - tol {
                        occluded += 1; // something nearer covers the point in this view
                        continue;
                    }
                    checked += 1;
                    if (g - z).abs() > tol {
                        bad += 1;
                        if bad <= 5 {
                            println!(
                                "view {} px ({pu:.2}, {pv:.2}): z {z:.3}, GT {g:.3}, tol {tol:.3}",
                                view.view
                            );
                        }
                    }
                    if std::ptr::eq(*view, &s.reference) {
                        assert!((pu - u as f64).abs() < 1e-6 && (pv - v as f64).abs() < 1e-6);
                        assert!((z - d).abs() < 1e-6, "self-projection depth {z} vs {d}");
                    }
                }
            }
        }
    }
    assert!(checked > 5000, "too few points checked: {checked}");
    // Points "behind" a surface would mean inconsistent cameras; allow a handful at silhouettes.
    assert!(
        (bad as f64) < 0.01 * checked as f64,
        "{bad} of {checked} reprojected points disagree with GT depth ({occluded} occluded)"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
