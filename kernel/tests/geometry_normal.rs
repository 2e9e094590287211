//! Depth-to-normal against a naive f64 GoMVS oracle and against exact planes.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::needless_range_loop
)]

mod common;

use adr_mvs_kernel::error::{Error, ShapeError};
use adr_mvs_kernel::geometry::{depth_to_normal, Intrinsics, NormalOrientation};
use common::Rng;

/// The naive GoMVS algorithm in f64: X = d K^-1 [x, y, 1], 5x5 taps dilation 2, zero padding,
/// M = A^T A, det(M) >= 1e-5 ? M^-1 A^T 1 : A^T 1, normalised (zero vector if |n| = 0).
/// Returns the normals (pixel-major) and det(M) per pixel.
fn oracle(depth: &[f32], h: usize, w: usize, k: &Intrinsics) -> (Vec<[f64; 3]>, Vec<f64>) {
    let (fx, fy, cx, cy) = (k.fx() as f64, k.fy() as f64, k.cx() as f64, k.cy() as f64);
    let point = |r: isize, c: isize| -> [f64; 3] {
        if r < 0 || c < 0 || r >= h as isize || c >= w as isize {
            return [0.0; 3];
        }
        let d = f64::from(depth[r as usize * w + c as usize]);
        [d * (c as f64 - cx) / fx, d * (r as f64 - cy) / fy, d]
    };
    let mut normals = Vec::with_capacity(h * w);
    let mut dets = Vec::with_capacity(h * w);
    for y in 0..h as isize {
        for x in 0..w as isize {
            let mut m = [[0.0f64; 3]; 3];
            let mut s = [0.0f64; 3];
            let mut taps: Vec<(isize, isize)> = Vec::new();
            for ty in -2..=2 {
                for tx in -2..=2 {
                    let p = point(y + 2 * ty, x + 2 * tx);
                    if p != [0.0; 3] {
                        taps.push((tx, ty));
                    }
                    for i in 0..3 {
                        s[i] += p[i];
                        for j in 0..3 {
                            m[i][j] += p[i] * p[j];
                        }
                    }
                }
            }
            // Taps collinear in the image: the points span a plane through the camera centre
            // and det M = 0 exactly (the f64 value is rounding noise). Exact integer test.
            let collinear = taps.iter().all(|&(ax, ay)| {
                taps.iter().all(|&(bx, by)| {
                    let (ux, uy) = (ax - taps[0].0, ay - taps[0].1);
                    let (vx, vy) = (bx - taps[0].0, by - taps[0].1);
                    ux * vy - uy * vx == 0
                })
            });
            let det = if collinear {
                0.0
            } else {
                m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                    - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                    + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
            };
            let n = if det >= 1e-5 {
                let inv = [
                    [
                        m[1][1] * m[2][2] - m[1][2] * m[2][1],
                        m[0][2] * m[2][1] - m[0][1] * m[2][2],
                        m[0][1] * m[1][2] - m[0][2] * m[1][1],
                    ],
                    [
                        m[1][2] * m[2][0] - m[1][0] * m[2][2],
                        m[0][0] * m[2][2] - m[0][2] * m[2][0],
                        m[0][2] * m[1][0] - m[0][0] * m[1][2],
                    ],
                    [
                        m[1][0] * m[2][1] - m[1][1] * m[2][0],
                        m[0][1] * m[2][0] - m[0][0] * m[2][1],
                        m[0][0] * m[1][1] - m[0][1] * m[1][0],
                    ],
                ];
                [0, 1, 2].map(|i| (inv[i][0] * s[0] + inv[i][1] * s[1] + inv[i][2] * s[2]) / det)
            } else {
                s
            };
            let norm = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            normals.push(if norm > 0.0 {
                n.map(|v| v / norm)
            } else {
                [0.0; 3]
            });
            dets.push(det);
        }
    }
    (normals, dets)
}

fn run(depth: &[f32], h: usize, w: usize, k: &Intrinsics, o: NormalOrientation) -> Vec<[f32; 3]> {
    let mut out = vec![f32::NAN; 3 * h * w];
    depth_to_normal(depth, h, w, k, o, &mut out).unwrap();
    (0..h * w)
        .map(|i| [out[i], out[h * w + i], out[2 * h * w + i]])
        .collect()
}

/// Angle between two vectors in degrees (robust for tiny angles).
fn angle_deg(a: [f32; 3], b: [f64; 3]) -> f64 {
    let a = a.map(f64::from);
    let cross = [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ];
    let c = (cross[0] * cross[0] + cross[1] * cross[1] + cross[2] * cross[2]).sqrt();
    let d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    c.atan2(d).to_degrees()
}

/// Depth map of the camera-frame plane {X : n . X = c} (n unit, facing away: n . r > 0).
fn plane_depth(h: usize, w: usize, k: &Intrinsics, n: [f64; 3], c: f64) -> Vec<f32> {
    let (fx, fy, cx, cy) = (k.fx() as f64, k.fy() as f64, k.cx() as f64, k.cy() as f64);
    let mut d = Vec::with_capacity(h * w);
    for y in 0..h {
        for x in 0..w {
            let r = [(x as f64 - cx) / fx, (y as f64 - cy) / fy, 1.0];
            let nr = n[0] * r[0] + n[1] * r[1] + n[2] * r[2];
            assert!(nr > 0.0, "plane not in front at ({x},{y})");
            d.push((c / nr) as f32);
        }
    }
    d
}

fn unit(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    v.map(|x| x / n)
}

/// (name, unit normal) for planes of several orientations.
fn orientations() -> Vec<(&'static str, [f64; 3])> {
    let t30 = 30f64.to_radians();
    let t45 = 45f64.to_radians();
    let t60 = 60f64.to_radians();
    vec![
        ("fronto-parallel", [0.0, 0.0, 1.0]),
        ("30 deg about x", [0.0, t30.sin(), t30.cos()]),
        ("45 deg about y", [-t45.sin(), 0.0, t45.cos()]),
        (
            "60 deg oblique",
            unit([t60.sin() * 0.6, -t60.sin() * 0.8, t60.cos()]),
        ),
        ("75 deg steep", unit([0.9, 0.2, 0.27])),
    ]
}

/// Exact planes at aerial half-resolution geometry and at a small indoor-like scale: the
/// interior recovers the true normal, and every pixel (borders included) matches the oracle.
#[test]
fn planes_recover_normal() {
    let cases = [
        (
            "aerial half-res",
            Intrinsics::new(1375.0, 1375.0, 30.5, 19.0).unwrap(),
            550.0,
        ),
        (
            "aerial, off-centre tile",
            Intrinsics::new(1375.0, 1380.0, -900.0, 1200.0).unwrap(),
            550.0,
        ),
        (
            "small scale",
            Intrinsics::new(100.0, 110.0, 24.0, 17.5).unwrap(),
            5.0,
        ),
    ];
    let (h, w) = (37, 61);
    for (scene, k, dist) in cases {
        for (name, n) in orientations() {
            // Offset c chosen so the depth at the principal ray is about `dist`.
            let depth = plane_depth(h, w, &k, n, dist * n[2].max(0.2));
            let got = run(&depth, h, w, &k, NormalOrientation::AwayFromCamera);
            let (want, dets) = oracle(&depth, h, w, &k);
            let (mut interior, mut vs_oracle) = (0.0f64, 0.0f64);
            for y in 0..h {
                for x in 0..w {
                    let i = y * w + x;
                    assert!(
                        dets[i] >= 1e-4,
                        "{scene} {name}: det {} at ({x},{y})",
                        dets[i]
                    );
                    vs_oracle = vs_oracle.max(angle_deg(got[i], want[i]));
                    if (4..h - 4).contains(&y) && (4..w - 4).contains(&x) {
                        interior = interior.max(angle_deg(got[i], n));
                    }
                }
            }
            eprintln!(
                "{scene}, {name}: interior vs true {interior:.2e} deg, all pixels vs oracle {vs_oracle:.2e} deg"
            );
            assert!(interior < 0.05, "{scene} {name}: interior {interior} deg");
            assert!(
                vs_oracle < 0.05,
                "{scene} {name}: vs oracle {vs_oracle} deg"
            );
        }
    }
}

/// Upper bounds (degrees) on the naive f32 algorithm's worst interior error, per orientation in
/// [`orientations`]' order: the figure measured with
/// `cargo test -p adr-mvs-kernel --test geometry_normal naive_f32_for_comparison -- --nocapture`
/// (x86-64, rustc 1.95) times 1.25, rounded up to two digits. Measured: 1.80, 1.58, 1.27,
/// 0.899, 0.595 degrees.
const NAIVE_F32_MAX_DEG: [(&str, f64); 5] = [
    ("fronto-parallel", 2.3),
    ("30 deg about x", 2.0),
    ("45 deg about y", 1.6),
    ("60 deg oblique", 1.2),
    ("75 deg steep", 0.75),
];

/// The same algorithm without the shear, in f32, to show why the kernel shears: on the aerial
/// half-resolution planes of [`planes_recover_normal`] the naive f32 fit misses the true normal
/// by 0.6 to 1.8 degrees (bounded above by [`NAIVE_F32_MAX_DEG`]), beyond the kernel's 0.05
/// degree tolerance, while the kernel on the same depth maps is at least 100x closer (measured
/// 2,100x or more: the kernel at most 7.5e-4 degrees).
#[test]
fn naive_f32_for_comparison() {
    let k = Intrinsics::new(1375.0, 1375.0, 30.5, 19.0).unwrap();
    let (h, w) = (37, 61);
    let orientations = orientations();
    assert_eq!(orientations.len(), NAIVE_F32_MAX_DEG.len());
    for ((name, n), (bound_name, bound)) in orientations.into_iter().zip(NAIVE_F32_MAX_DEG) {
        assert_eq!(name, bound_name, "NAIVE_F32_MAX_DEG is out of step");
        let depth = plane_depth(h, w, &k, n, 550.0 * n[2].max(0.2));
        let kernel = run(&depth, h, w, &k, NormalOrientation::AwayFromCamera);
        // max that turns a NaN angle into a failure instead of dropping it.
        let worse = |m: f64, a: f64| if a.is_nan() { f64::INFINITY } else { m.max(a) };
        let mut kernel_worst = 0.0f64;
        let mut worst = 0.0f64;
        for y in 4..h - 4 {
            for x in 4..w - 4 {
                let mut m = [[0.0f32; 3]; 3];
                let mut s = [0.0f32; 3];
                for ty in -2..=2isize {
                    for tx in -2..=2isize {
                        let (r, c) = (
                            (y as isize + 2 * ty) as usize,
                            (x as isize + 2 * tx) as usize,
                        );
                        let d = depth[r * w + c];
                        let p = [
                            d * (c as f32 - k.cx()) / k.fx(),
                            d * (r as f32 - k.cy()) / k.fy(),
                            d,
                        ];
                        for i in 0..3 {
                            s[i] += p[i];
                            for j in 0..3 {
                                m[i][j] += p[i] * p[j];
                            }
                        }
                    }
                }
                let cof =
                    |a: usize, b: usize, c: usize, d: usize| m[a][c] * m[b][d] - m[a][d] * m[b][c];
                let inv = [
                    [cof(1, 2, 1, 2), -cof(0, 2, 1, 2), cof(0, 1, 1, 2)],
                    [-cof(1, 2, 0, 2), cof(0, 2, 0, 2), -cof(0, 1, 0, 2)],
                    [cof(1, 2, 0, 1), -cof(0, 2, 0, 1), cof(0, 1, 0, 1)],
                ];
                let v = [0, 1, 2].map(|i| inv[i][0] * s[0] + inv[i][1] * s[1] + inv[i][2] * s[2]);
                worst = worse(worst, angle_deg(v, n));
                kernel_worst = worse(kernel_worst, angle_deg(kernel[y * w + x], n));
            }
        }
        eprintln!(
            "naive f32 (no shear), aerial {name}: interior vs true {worst:.2e} deg (kernel {kernel_worst:.2e} deg)"
        );
        assert!(
            worst <= bound,
            "{name}: naive f32 error {worst} deg exceeds {bound} deg"
        );
        assert!(
            worst > 0.05,
            "{name}: naive f32 error {worst} deg is within the kernel's tolerance; is the shear still needed?"
        );
        assert!(
            kernel_worst * 100.0 <= worst,
            "{name}: kernel {kernel_worst} deg is not 100x below naive f32 {worst} deg"
        );
    }
}

#[test]
fn toward_camera_is_the_flip() {
    let k = Intrinsics::new(1375.0, 1375.0, 30.5, 19.0).unwrap();
    let (h, w) = (23, 29);
    for (name, n) in orientations() {
        let depth = plane_depth(h, w, &k, n, 550.0 * n[2].max(0.2));
        let away = run(&depth, h, w, &k, NormalOrientation::AwayFromCamera);
        let toward = run(&depth, h, w, &k, NormalOrientation::TowardCamera);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                assert_eq!(toward[i], away[i].map(|v| -v), "{name} ({x},{y})");
                let r = k.ray(x as f32, y as f32);
                let facing: f32 = (0..3).map(|c| toward[i][c] * r[c]).sum();
                assert!(facing < 0.0, "{name} ({x},{y}): n . r = {facing}");
                let len: f32 = toward[i].iter().map(|v| v * v).sum::<f32>().sqrt();
                assert!((len - 1.0).abs() < 1e-5);
            }
        }
    }
    // Fronto-parallel plane facing the camera: (0, 0, -1).
    let depth = vec![550.0f32; h * w];
    let toward = run(&depth, h, w, &k, NormalOrientation::TowardCamera);
    let centre = toward[11 * w + 14];
    assert!(angle_deg(centre, [0.0, 0.0, -1.0]) < 0.05, "{centre:?}");
}

#[test]
fn tiny_maps() {
    let k = Intrinsics::new(1375.0, 1375.0, 0.3, -0.7).unwrap();
    // 1 pixel: one point, rank-one M, identity fallback: the unit ray.
    let got = run(&[550.0], 1, 1, &k, NormalOrientation::AwayFromCamera);
    let r = k.ray(0.0, 0.0).map(f64::from);
    assert!(angle_deg(got[0], unit(r)) < 1e-4, "{:?}", got[0]);
    let got = run(&[0.0], 1, 1, &k, NormalOrientation::TowardCamera);
    assert_eq!(got[0], [0.0; 3]);

    // 3x3 and 5x4 with and without a tilt: compare with the oracle wherever det is not at
    // the threshold (within rounding the two branches may legitimately differ).
    let mut rng = Rng::new(17);
    for (h, w) in [(3, 3), (5, 4), (2, 7), (1, 9)] {
        for (name, n) in orientations() {
            let mut depth = plane_depth(h, w, &k, n, 550.0 * n[2].max(0.2));
            for d in depth.iter_mut() {
                *d *= 1.0 + rng.range(-1e-3, 1e-3);
            }
            let got = run(&depth, h, w, &k, NormalOrientation::AwayFromCamera);
            let (want, dets) = oracle(&depth, h, w, &k);
            for i in 0..h * w {
                if (dets[i] / 1e-5).ln().abs() < 0.1 {
                    continue;
                }
                let e = angle_deg(got[i], want[i]);
                assert!(
                    e < 0.05,
                    "{h}x{w} {name} pixel {i}: {e} deg (det {})",
                    dets[i]
                );
            }
        }
    }
}

/// Zero-depth regions: they add nothing (like zero padding); all-zero neighbourhoods give the
/// zero vector; no NaN anywhere.
#[test]
fn zero_regions() {
    let k = Intrinsics::new(1375.0, 1375.0, 40.0, 25.0).unwrap();
    let (h, w) = (50, 80);
    let n = orientations()[3].1;
    let mut depth = plane_depth(h, w, &k, n, 550.0 * n[2]);
    // A 12x12 hole, a zero column and a zero bottom stripe.
    for y in 10..22 {
        for x in 30..42 {
            depth[y * w + x] = 0.0;
        }
    }
    for y in 0..h {
        depth[y * w + 5] = 0.0;
    }
    for v in depth[(h - 3) * w..].iter_mut() {
        *v = 0.0;
    }
    let got = run(&depth, h, w, &k, NormalOrientation::TowardCamera);
    let (want, dets) = oracle(&depth, h, w, &k);
    let (mut zeros, mut fitted) = (0, 0);
    let mut worst = 0.0f64;
    for i in 0..h * w {
        assert!(got[i].iter().all(|v| v.is_finite()), "NaN at {i}");
        if want[i] == [0.0; 3] {
            assert_eq!(got[i], [0.0; 3], "pixel {i}");
            zeros += 1;
            continue;
        }
        if (dets[i] / 1e-5).ln().abs() < 0.1 {
            continue; // at the threshold either branch is right
        }
        // The oracle faces away; the kernel output here faces the camera.
        let e = angle_deg(got[i].map(|v| -v), want[i]);
        assert!(e < 0.05, "pixel {i}: {e} deg vs oracle (det {})", dets[i]);
        worst = worst.max(e);
        // Where the fit is well posed it is still the true plane: zero points do not bias it.
        if dets[i] > 1.0 {
            fitted += 1;
            assert!(angle_deg(got[i].map(|v| -v), n) < 0.05, "pixel {i}");
        }
    }
    eprintln!(
        "zero regions: {zeros} zero-vector pixels, {fitted} plane fits, worst vs oracle {worst:.2e} deg"
    );
    assert!(fitted > h * w / 2);
    // Interior of the 12x12 hole: pixels more than 4 px from its edge see only zeros... the
    // hole is 12 wide, so pixels 31..=40 with dilation-2 taps may still reach the border; the
    // centre pixel (16, 36) reaches x 32..40, y 12..20: all zero.
    assert_eq!(got[16 * w + 36], [0.0; 3]);
    assert!(zeros >= 1);
    // All-zero map.
    let got = run(&[0.0; 12], 3, 4, &k, NormalOrientation::AwayFromCamera);
    assert!(got.iter().all(|v| *v == [0.0; 3]));
}

#[test]
fn non_finite_depths_never_give_nan() {
    let k = Intrinsics::new(1375.0, 1375.0, 10.0, 10.0).unwrap();
    let (h, w) = (21, 21);
    let mut depth = vec![550.0f32; h * w];
    depth[10 * w + 10] = f32::NAN;
    depth[2 * w + 3] = f32::INFINITY;
    depth[18 * w + 18] = -f32::INFINITY;
    let got = run(&depth, h, w, &k, NormalOrientation::TowardCamera);
    assert!(got.iter().flatten().all(|v| v.is_finite()));
    // A pixel that sees the NaN gets the zero vector; one that does not, the plane normal.
    assert_eq!(got[10 * w + 12], [0.0; 3]);
    assert!(angle_deg(got[6 * w + 15], [0.0, 0.0, -1.0]) < 0.05);
}

/// Noisy depth: f32 kernel vs f64 oracle (the fit is ill-conditioned, so rounding shows more).
#[test]
fn noisy_depth_vs_oracle() {
    let k = Intrinsics::new(1375.0, 1375.0, 96.0, 48.0).unwrap();
    let (h, w) = (48, 96);
    let mut rng = Rng::new(99);
    for rel_noise in [1e-4f32, 1e-3, 1e-2] {
        let n = orientations()[1].1;
        let mut depth = plane_depth(h, w, &k, n, 550.0 * n[2]);
        for d in depth.iter_mut() {
            *d *= 1.0 + rng.range(-rel_noise, rel_noise);
        }
        let got = run(&depth, h, w, &k, NormalOrientation::AwayFromCamera);
        let (want, _) = oracle(&depth, h, w, &k);
        let mut errs: Vec<f64> = (0..h * w).map(|i| angle_deg(got[i], want[i])).collect();
        errs.sort_by(f64::total_cmp);
        let (p50, max) = (errs[errs.len() / 2], errs[errs.len() - 1]);
        eprintln!("noise {rel_noise:e}: kernel vs oracle median {p50:.2e} deg, max {max:.2e} deg");
        assert!(max < 0.1, "noise {rel_noise}: max {max} deg");
    }
}

/// A tile with a 4-pixel halo and cropped intrinsics matches the whole map in its core.
#[test]
fn tile_with_halo_matches_whole_map() {
    let k = Intrinsics::new(1375.0, 1375.0, 64.0, 40.0).unwrap();
    let (h, w) = (80, 128);
    let mut rng = Rng::new(5);
    let n = orientations()[3].1;
    let mut depth = plane_depth(h, w, &k, n, 550.0 * n[2]);
    for d in depth.iter_mut() {
        *d *= 1.0 + rng.range(-1e-3, 1e-3);
    }
    let mut whole = vec![0.0f32; 3 * h * w];
    depth_to_normal(
        &depth,
        h,
        w,
        &k,
        NormalOrientation::TowardCamera,
        &mut whole,
    )
    .unwrap();
    // Core (x 40..72, y 20..44) plus a 4-px halo.
    let (x0, y0, tw, th) = (36, 16, 40, 32);
    let tile: Vec<f32> = (0..th)
        .flat_map(|y| depth[(y0 + y) * w + x0..(y0 + y) * w + x0 + tw].to_vec())
        .collect();
    let kt = k.cropped(x0 as f32, y0 as f32).unwrap();
    let mut out = vec![0.0f32; 3 * th * tw];
    depth_to_normal(
        &tile,
        th,
        tw,
        &kt,
        NormalOrientation::TowardCamera,
        &mut out,
    )
    .unwrap();
    let mut worst = 0.0f32;
    for y in 4..th - 4 {
        for x in 4..tw - 4 {
            for c in 0..3 {
                let a = out[c * th * tw + y * tw + x];
                let b = whole[c * h * w + (y0 + y) * w + x0 + x];
                worst = worst.max((a - b).abs());
            }
        }
    }
    eprintln!("tile core vs whole map: worst component difference {worst:.2e}");
    assert!(worst < 1e-4, "worst {worst}");
}

#[test]
fn shape_errors() {
    let k = Intrinsics::new(100.0, 100.0, 1.0, 1.0).unwrap();
    let o = NormalOrientation::AwayFromCamera;
    let depth = vec![1.0f32; 12];
    let mut out = vec![0.0f32; 36];
    assert_eq!(depth_to_normal(&depth, 3, 4, &k, o, &mut out), Ok(()));
    assert_eq!(
        depth_to_normal(&depth, 0, 4, &k, o, &mut []),
        Err(Error::Shape(ShapeError::ZeroDimension { what: "height" }))
    );
    assert_eq!(
        depth_to_normal(&depth, 3, 0, &k, o, &mut []),
        Err(Error::Shape(ShapeError::ZeroDimension { what: "width" }))
    );
    assert_eq!(
        depth_to_normal(&depth[..11], 3, 4, &k, o, &mut out),
        Err(Error::Shape(ShapeError::LengthMismatch {
            what: "depth",
            got: 11,
            expected: 12
        }))
    );
    assert_eq!(
        depth_to_normal(&depth, 3, 4, &k, o, &mut out[..35]),
        Err(Error::Shape(ShapeError::LengthMismatch {
            what: "normals",
            got: 35,
            expected: 36
        }))
    );
    assert_eq!(
        depth_to_normal(&depth, usize::MAX, 2, &k, o, &mut out),
        Err(Error::Shape(ShapeError::Overflow))
    );
    assert_eq!(
        depth_to_normal(&depth, usize::MAX / 2, 1, &k, o, &mut out),
        Err(Error::Shape(ShapeError::Overflow))
    );
}
