//! Plane sweep on a hand-made scene (textured slanted ground and a raised block seen by three
//! nadir cameras), plus the prior scaling and the post filters.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_host_sim::baseline::filter::{fill_holes, fill_pull_push, median};
use adr_mvs_host_sim::baseline::prior::scale_prior;
use adr_mvs_host_sim::baseline::sweep::{plane_depths, plane_sweep, GrayView, SweepParams};
use adr_mvs_host_sim::camera::HostCamera;

const W: usize = 96;
const H: usize = 64;
const F: f64 = 200.0;
const HEIGHT: f64 = 100.0;

/// Heightfield: ground slanted along X plus an 8 m block.
fn surface(x: f64, y: f64) -> f64 {
    if (x - 2.0).abs() < 6.0 && (y + 1.0).abs() < 5.0 {
        8.0
    } else {
        0.05 * x
    }
}

fn hash(i: i64, j: i64) -> f64 {
    let mut h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 32;
    (h % 10_000) as f64 / 10_000.0
}

/// Value noise on a 0.7 m lattice, bilinear: texture that matches well.
fn texture(x: f64, y: f64) -> f64 {
    let (u, v) = (x / 0.7, y / 0.7);
    let (i, j) = (u.floor(), v.floor());
    let (fu, fv) = (u - i, v - j);
    let (i, j) = (i as i64, j as i64);
    let a = hash(i, j) * (1.0 - fu) + hash(i + 1, j) * fu;
    let b = hash(i, j + 1) * (1.0 - fu) + hash(i + 1, j + 1) * fu;
    a * (1.0 - fv) + b * fv
}

/// Nadir camera at (cx_world, 0, HEIGHT): OpenCV x = X, y = -Y, z = -Z.
fn camera(cx_world: f64) -> HostCamera {
    let r = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
    let c = [cx_world, 0.0, HEIGHT];
    HostCamera {
        r,
        t: [-c[0], c[1], c[2]],
        f: F,
        cx: (W as f64 - 1.0) / 2.0,
        cy: (H as f64 - 1.0) / 2.0,
    }
}

/// Ray-marches pixel (u, v): returns (grey, camera depth) of the first surface hit.
fn trace(cam: &HostCamera, u: f64, v: f64) -> (f32, f32) {
    let c = cam.center();
    let dir = cam.to_world(cam.ray_camera(u, v));
    let dir = [dir[0] - c[0], dir[1] - c[1], dir[2] - c[2]]; // world direction, camera z = 1
    let mut depth = (HEIGHT - 10.0) / -dir[2];
    loop {
        let p = [
            c[0] + depth * dir[0],
            c[1] + depth * dir[1],
            c[2] + depth * dir[2],
        ];
        if p[2] <= surface(p[0], p[1]) {
            return (texture(p[0], p[1]) as f32, depth as f32);
        }
        depth += 0.01;
    }
}

fn render(cam: &HostCamera) -> (Vec<f32>, Vec<f32>) {
    let mut gray = Vec::with_capacity(W * H);
    let mut depth = Vec::with_capacity(W * H);
    for v in 0..H {
        for u in 0..W {
            let (g, d) = trace(cam, u as f64, v as f64);
            gray.push(g);
            depth.push(d);
        }
    }
    (gray, depth)
}

#[test]
fn sweep_recovers_a_textured_scene() {
    let cams = [camera(-15.0), camera(0.0), camera(15.0)];
    let renders: Vec<_> = cams.iter().map(render).collect();
    let view = |i: usize| GrayView {
        gray: &renders[i].0,
        width: W,
        height: H,
        camera: cams[i],
    };
    let params = SweepParams {
        threads: 2,
        band_rows: 16,
        ..SweepParams::default()
    };
    let out = plane_sweep(&view(1), &[view(0), view(2)], 80.0, 120.0, &params).unwrap();
    assert!(out.planes >= 32, "{}", out.planes);
    assert_eq!(out.depth.len(), W * H);
    assert!(out.depth.iter().all(|d| d.is_finite()));
    let truth = &renders[1].1;
    let mut errs: Vec<f32> = out
        .depth
        .iter()
        .zip(truth)
        .map(|(e, g)| (e - g).abs())
        .collect();
    let within = errs.iter().filter(|&&e| e < 1.0).count() as f64 / errs.len() as f64;
    errs.sort_by(f32::total_cmp);
    let median_err = errs[errs.len() / 2];
    eprintln!("within {within} median {median_err} planes {}", out.planes);
    assert!(within > 0.9, "within 1 m: {within}");
    assert!(median_err < 0.3, "median error {median_err}");
    let trusted = out.trusted.iter().filter(|&&t| t).count() as f64 / (W * H) as f64;
    assert!(trusted > 0.7, "trusted {trusted}");
}

#[test]
fn one_thread_equals_two_threads() {
    let cams = [camera(-15.0), camera(0.0)];
    let renders: Vec<_> = cams.iter().map(render).collect();
    let view = |i: usize| GrayView {
        gray: &renders[i].0,
        width: W,
        height: H,
        camera: cams[i],
    };
    let p1 = SweepParams {
        threads: 1,
        planes: 40,
        band_rows: 64,
        ..SweepParams::default()
    };
    let p2 = SweepParams {
        threads: 2,
        band_rows: 7,
        ..p1
    };
    let a = plane_sweep(&view(1), &[view(0)], 85.0, 115.0, &p1).unwrap();
    let b = plane_sweep(&view(1), &[view(0)], 85.0, 115.0, &p2).unwrap();
    assert_eq!(a.planes, 40);
    for (i, (x, y)) in a.raw_depth.iter().zip(&b.raw_depth).enumerate() {
        assert!((x - y).abs() < 1e-3, "pixel {i}: {x} vs {y}");
    }
}

#[test]
fn bad_sweep_inputs_are_errors() {
    let g = vec![0.5f32; W * H];
    let v = GrayView {
        gray: &g,
        width: W,
        height: H,
        camera: camera(0.0),
    };
    let p = SweepParams::default();
    assert!(plane_sweep(&v, &[], 80.0, 120.0, &p).is_err());
    assert!(plane_sweep(&v, &[v], 0.0, 120.0, &p).is_err());
    assert!(plane_sweep(&v, &[v], 130.0, 120.0, &p).is_err());
    let too_many = SweepParams {
        planes: 1 << 40,
        ..p
    };
    assert!(plane_sweep(&v, &[v], 80.0, 120.0, &too_many).is_err());
    let short = GrayView { gray: &g[1..], ..v };
    assert!(plane_sweep(&v, &[short], 80.0, 120.0, &p).is_err());
}

#[test]
fn planes_are_uniform_in_inverse_depth() {
    let d = plane_depths(100.0, 200.0, 5);
    let want = [
        100.0,
        1.0 / (0.01 - 0.00125),
        1.0 / 0.0075,
        1.0 / 0.00625,
        200.0,
    ];
    for (a, b) in d.iter().zip(want) {
        assert!((a - b).abs() < 1e-9, "{d:?}");
    }
}

#[test]
fn prior_scaling_follows_a5() {
    // r: larger = nearer. r_max = 4 -> d_min, r_min = 0 -> d_max.
    let r = [0.0f32, 1.0, 4.0, f32::NAN, 3.0];
    let d = scale_prior(&r, 100.0, 200.0);
    let want = [200.0f32, 175.0, 100.0, 0.0, 125.0];
    for (a, b) in d.iter().zip(want) {
        assert!((a - b).abs() < 1e-4, "{d:?}");
    }
    assert_eq!(scale_prior(&[2.0, 2.0], 100.0, 200.0), vec![150.0, 150.0]);
}

#[test]
fn median_and_hole_filling() {
    // A spike in a flat 4x3 map disappears; NaN pixels are ignored by the median.
    let mut m = vec![5.0f32; 12];
    m[5] = 100.0;
    m[6] = f32::NAN;
    let out = median(&m, 4, 3, 1);
    assert_eq!(out[5], 5.0);
    assert!(out[6].is_nan() || out[6] == 5.0);
    // Holes take the larger of the nearest valid row neighbours.
    let depth = [1.0f32, 0.0, 0.0, 4.0, 0.0, 9.0, 9.0, 9.0];
    let valid = [true, false, false, true, false, false, false, false];
    let filled = fill_holes(&depth, &valid, 4, 2, -1.0);
    assert_eq!(&filled[..4], &[1.0, 4.0, 4.0, 4.0]);
    // Row 2 has no valid pixel: filled along columns from row 1.
    assert_eq!(&filled[4..], &[1.0, 4.0, 4.0, 4.0]);
    assert_eq!(fill_holes(&depth, &[false; 8], 4, 2, -1.0), vec![-1.0; 8]);
}

#[test]
fn pull_push_fills_smoothly_and_keeps_valid_pixels() {
    // A ramp 100 + x over 16x8 with a 4x3 hole: valid pixels unchanged, the hole filled with a
    // convex blend of valid values (inside their range) close to the ramp.
    let (w, h) = (16, 8);
    let ramp: Vec<f32> = (0..w * h).map(|i| 100.0 + (i % w) as f32).collect();
    let hole = |i: usize| (6..10).contains(&(i % w)) && (2..5).contains(&(i / w));
    let valid: Vec<bool> = (0..w * h).map(|i| !hole(i)).collect();
    let mut depth = ramp.clone();
    for (d, &ok) in depth.iter_mut().zip(&valid) {
        if !ok {
            *d = f32::NAN;
        }
    }
    let filled = fill_pull_push(&depth, &valid, w, h, -1.0);
    for i in 0..w * h {
        if valid[i] {
            assert_eq!(filled[i], ramp[i]);
        } else {
            assert!((100.0..=115.0).contains(&filled[i]), "{i}: {}", filled[i]);
            assert!(
                (filled[i] - ramp[i]).abs() < 2.0,
                "{i}: {} vs {}",
                filled[i],
                ramp[i]
            );
        }
    }
    assert_eq!(
        fill_pull_push(&depth, &[false; 128], w, h, -1.0),
        vec![-1.0; 128]
    );
}
