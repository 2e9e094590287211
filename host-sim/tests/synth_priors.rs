//! The simulated priors carry Table I's error levels, and the depth-to-normal oracle is right.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::needless_range_loop
)]

use adr_mvs_host_sim::baseline::prior::scale_prior as scale_mono_depth;
use adr_mvs_host_sim::camera::HostCamera;
use adr_mvs_host_sim::dataset::DepthMap;
use adr_mvs_host_sim::synth::priors::depth_to_normal;
use adr_mvs_host_sim::synth::{synthesize_scene, SynthConfig};

/// Table I band for the scaled mono depth (m) and the mono normals (degrees), averaged over a
/// small scene set at reduced size (same ground coverage as 768x384 at 10 cm).
#[test]
fn prior_statistics_land_in_the_table_i_band() {
    let cfg = SynthConfig {
        scenes: 6,
        width: 256,
        height: 128,
        gsd: 0.3,
        ..SynthConfig::test_preset()
    };
    let (mut depth, mut normal) = (0.0, 0.0);
    for i in 0..cfg.scenes {
        let s = synthesize_scene(&cfg, i).unwrap().mean_stats();
        println!(
            "scene {i}: mono depth MAE {:.2} m, normal MAE {:.2} deg",
            s.mono_depth_mae_m, s.normal_mae_deg
        );
        assert!(
            s.mono_depth_mae_m > 1.0 && s.mono_depth_mae_m < 16.0,
            "scene {i}: {s:?}"
        );
        assert!(
            s.normal_mae_deg > 8.0 && s.normal_mae_deg < 25.0,
            "scene {i}: {s:?}"
        );
        depth += s.mono_depth_mae_m;
        normal += s.normal_mae_deg;
    }
    let (depth, normal) = (depth / cfg.scenes as f64, normal / cfg.scenes as f64);
    assert!(
        (5.0..=10.0).contains(&depth),
        "mean mono depth MAE {depth:.2} m outside 5-10 m"
    );
    assert!(
        (12.0..=20.0).contains(&normal),
        "mean normal MAE {normal:.2} deg outside 12-20"
    );
}

fn nadir_camera(f: f64, w: usize, h: usize) -> HostCamera {
    HostCamera {
        r: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
        t: [0.0, 0.0, 550.0],
        f,
        cx: (w as f64 - 1.0) / 2.0,
        cy: (h as f64 - 1.0) / 2.0,
    }
}

/// Depth of the camera-frame plane `n . X = c` along each pixel ray (closed form).
fn plane_depth(cam: &HostCamera, w: usize, h: usize, n: [f64; 3], c: f64) -> DepthMap {
    let mut data = vec![0f32; w * h];
    for v in 0..h {
        for u in 0..w {
            let r = cam.ray_camera(u as f64, v as f64);
            data[v * w + u] = (c / (n[0] * r[0] + n[1] * r[1] + n[2] * r[2])) as f32;
        }
    }
    DepthMap {
        width: w,
        height: h,
        data,
    }
}

#[test]
fn depth_to_normal_recovers_a_tilted_plane_facing_the_camera() {
    let (w, h) = (37, 23);
    let cam = nadir_camera(2750.0, w, h);
    // A 30-degree plane 550 m away, unit normal pointing away from the camera.
    let t = 30f64.to_radians();
    let n = [t.sin(), 0.0, t.cos()];
    // f32 depths carry ~3e-8 relative error: about 0.01 degree here (docs/design-notes.md N6).
    let depth = plane_depth(&cam, w, h, n, 550.0);
    let normals = depth_to_normal(&depth, &cam);
    let mut worst = 0.0f64;
    for (k, m) in normals.iter().enumerate() {
        let len = (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
        assert!((len - 1.0).abs() < 1e-9, "pixel {k}: not unit");
        // Camera-facing: the opposite of the plane's away-pointing normal.
        let c = -(m[0] * n[0] + m[1] * n[1] + m[2] * n[2]);
        worst = worst.max(c.clamp(-1.0, 1.0).acos().to_degrees());
    }
    assert!(worst < 0.5, "worst normal error {worst} deg");
}

#[test]
fn depth_to_normal_uses_the_identity_fallback_for_tiny_depths() {
    // Depths of 1e-3 make det(A^T A) far below 1e-5: n = sum of points, i.e. about the
    // centre ray, whatever the plane's tilt.
    let (w, h) = (11, 11);
    let cam = nadir_camera(50.0, w, h);
    let t = 40f64.to_radians();
    let depth = plane_depth(&cam, w, h, [t.sin(), 0.0, t.cos()], 1e-3);
    let normals = depth_to_normal(&depth, &cam);
    let m = normals[5 * w + 5];
    // Centre pixel, full window: the points' sum is close to the optical axis.
    let angle = (-m[2]).clamp(-1.0, 1.0).acos().to_degrees();
    assert!(
        angle < 12.0,
        "fallback normal {m:?} should be near -z (got {angle} deg)"
    );
    assert!(angle > 0.0);
    // The least-squares answer would be the 40-degree plane normal.
    let tilt = (m[0] * t.sin() + m[2] * t.cos()).abs().acos().to_degrees();
    assert!(
        tilt > 25.0,
        "fallback must not solve the system (tilt {tilt})"
    );
}

#[test]
fn min_max_scaling_follows_a5() {
    let r = [2.0f32, 4.0, 3.0, 6.0];
    let d = scale_mono_depth(&r, 500.0, 540.0);
    // Largest r (nearest) -> d_min, smallest -> d_max, linear in between.
    let want = [540.0, 520.0, 530.0, 500.0];
    for (g, w) in d.iter().zip(want) {
        assert!((f64::from(*g) - w).abs() < 1e-4, "{g} vs {w}");
    }
}
