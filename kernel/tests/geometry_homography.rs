//! The plane-sweep homography against an independent f64 world-space oracle, at aerial
//! geometry (f = 2750 px full / 1375 px half, depth ~550 m, baselines 100-200 m).
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::needless_range_loop
)]

mod common;

use adr_mvs_kernel::error::{CameraError, Error};
use adr_mvs_kernel::geometry::{Camera, Intrinsics, Mat3d, PairHomography, Vec3d};
use common::Rng;

fn mul(a: &Mat3d, b: &Mat3d) -> Mat3d {
    let mut o = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            o[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    o
}

fn apply(a: &Mat3d, v: &Vec3d) -> Vec3d {
    [0, 1, 2].map(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
}

fn transpose(a: &Mat3d) -> Mat3d {
    [0, 1, 2].map(|i| [a[0][i], a[1][i], a[2][i]])
}

/// R = Rz Ry Rx, radians.
fn rotation(ax: f64, ay: f64, az: f64) -> Mat3d {
    let (sx, cx) = ax.sin_cos();
    let (sy, cy) = ay.sin_cos();
    let (sz, cz) = az.sin_cos();
    let rx = [[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]];
    let ry = [[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]];
    let rz = [[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]];
    mul(&rz, &mul(&ry, &rx))
}

/// A world->camera pose for a camera centred at `centre` whose rotation is `r`.
fn pose(r: Mat3d, centre: Vec3d) -> (Mat3d, Vec3d) {
    let rc = apply(&r, &centre);
    (r, [-rc[0], -rc[1], -rc[2]])
}

/// Nadir-looking rotation (camera z = -world z) with a small tilt.
fn nadir(ax: f64, ay: f64, az: f64) -> Mat3d {
    mul(
        &rotation(ax, ay, az),
        &[[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
    )
}

/// Independent oracle: back-project with the reference camera to world, project with the
/// source camera, all f64. Returns the source pixel and p2 (None when p2 < 1e-6).
fn oracle(r: &View, s: &View, x: f64, y: f64, d: f64) -> (Option<[f64; 2]>, f64) {
    let (k_r, r_r, t_r) = (&r.k, &r.r, &r.t);
    let (k_s, r_s, t_s) = (&s.k, &s.r, &s.t);
    let (fx, fy, cx, cy) = (
        k_r.fx() as f64,
        k_r.fy() as f64,
        k_r.cx() as f64,
        k_r.cy() as f64,
    );
    let xc = [d * (x - cx) / fx, d * (y - cy) / fy, d];
    let rel = [xc[0] - t_r[0], xc[1] - t_r[1], xc[2] - t_r[2]];
    let world = apply(&transpose(r_r), &rel);
    let c = apply(r_s, &world);
    let c = [c[0] + t_s[0], c[1] + t_s[1], c[2] + t_s[2]];
    let (fx, fy, cx, cy) = (
        k_s.fx() as f64,
        k_s.fy() as f64,
        k_s.cx() as f64,
        k_s.cy() as f64,
    );
    let p = [fx * c[0] + cx * c[2], fy * c[1] + cy * c[2], c[2]];
    if p[2] < 1e-6 {
        (None, p[2])
    } else {
        (Some([p[0] / p[2], p[1] / p[2]]), p[2])
    }
}

struct View {
    k: Intrinsics,
    r: Mat3d,
    t: Vec3d,
}

impl View {
    fn camera(&self) -> Camera {
        Camera::new(self.k, self.r, self.t).unwrap()
    }
}

/// Reference plus three sources at 100-200 m baselines, ~550 m above the ground (z = 0),
/// optionally offset to projected (UTM-like) world coordinates.
fn aerial_views(scale: f32, offset: Vec3d) -> Vec<View> {
    let k = Intrinsics::new(2750.0, 2750.0, 2688.0, 2688.0)
        .unwrap()
        .scaled(scale)
        .unwrap();
    let place = |r: Mat3d, c: Vec3d| {
        let (r, t) = pose(r, [c[0] + offset[0], c[1] + offset[1], c[2] + offset[2]]);
        View { k, r, t }
    };
    vec![
        place(nadir(0.01, -0.02, 0.03), [0.0, 0.0, 550.0]),
        place(nadir(-0.03, 0.02, 0.05), [150.0, 10.0, 556.0]),
        place(nadir(0.04, 0.05, -0.02), [-20.0, -120.0, 548.0]),
        place(nadir(-0.02, -0.04, 0.1), [-130.0, 140.0, 561.0]),
    ]
}

/// Max pixel error of the f32 map against the oracle over awkward and random pixels.
fn worst_error(views: &[View], width: f64, seed: u64) -> f64 {
    let reference = &views[0];
    let mut rng = Rng::new(seed);
    let mut pixels: Vec<(f64, f64)> = vec![
        (0.0, 0.0),
        (width - 1.0, 0.0),
        (0.0, width - 1.0),
        (width - 1.0, width - 1.0),
        (0.5, width - 1.5),
        (width / 2.0, width / 2.0),
        (-37.25, 12.0),
        (width + 51.5, -8.75),
    ];
    pixels.extend((0..500).map(|_| (rng.unit() * width, rng.unit() * width)));
    let mut worst = 0.0f64;
    for src in &views[1..] {
        let h = PairHomography::new(&reference.camera(), &src.camera()).unwrap();
        for &(x, y) in &pixels {
            for d in [420.0f32, 549.5, 551.25, 680.0] {
                let (want, _) = oracle(
                    reference,
                    src,
                    f64::from(x as f32),
                    f64::from(y as f32),
                    f64::from(d),
                );
                let want = want.unwrap();
                let got = h.map(x as f32, y as f32, d).unwrap();
                let err = (f64::from(got[0]) - want[0])
                    .abs()
                    .max((f64::from(got[1]) - want[1]).abs());
                worst = worst.max(err);
            }
        }
    }
    worst
}

#[test]
fn aerial_map_matches_f64_oracle() {
    let cases = [
        ("full res (f 2750)", 1.0f32, 5376.0, [0.0, 0.0, 0.0]),
        ("half res (f 1375)", 0.5, 2688.0, [0.0, 0.0, 0.0]),
        (
            "full res, UTM coords",
            1.0,
            5376.0,
            [512_345.5, 4_412_876.25, 30.0],
        ),
        (
            "half res, UTM coords",
            0.5,
            2688.0,
            [512_345.5, 4_412_876.25, 30.0],
        ),
    ];
    for (name, scale, width, offset) in cases {
        let views = aerial_views(scale, offset);
        let worst = worst_error(&views, width, 5);
        eprintln!("homography f32 apply vs f64 oracle, {name}: worst {worst:.2e} px");
        assert!(worst < 5e-3, "{name}: worst {worst} px");
    }
}

/// What an all-f32 pipeline (f32 extrinsics, f32 precompute) would give: the reason the
/// precompute is f64. Reported, and bounded loosely so a regression in the f64 path shows.
#[test]
fn all_f32_precompute_for_comparison() {
    for (name, offset) in [
        ("local", [0.0, 0.0, 0.0]),
        ("UTM", [512_345.5, 4_412_876.25, 30.0]),
    ] {
        let views = aerial_views(1.0, offset);
        let (r0, s0) = (&views[0], &views[1]);
        let f32m = |m: &Mat3d| m.map(|row| row.map(|v| v as f32));
        let f32v = |v: &Vec3d| v.map(|x| x as f32);
        let (rr, tr, rs, ts) = (f32m(&r0.r), f32v(&r0.t), f32m(&s0.r), f32v(&s0.t));
        // rel = R_s R_r^T, Trans = K_s (t_s - rel t_r), Rot = K_s rel K_r^-1, all f32.
        let mut rel = [[0.0f32; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                rel[i][j] = (0..3).map(|k| rs[i][k] * rr[j][k]).sum();
            }
        }
        let base: [f32; 3] =
            [0, 1, 2].map(|i| ts[i] - (rel[i][0] * tr[0] + rel[i][1] * tr[1] + rel[i][2] * tr[2]));
        let (f, c) = (2750.0f32, 2688.0f32);
        let mut worst = 0.0f64;
        let mut rng = Rng::new(9);
        for _ in 0..500 {
            let (x, y, d) = (
                rng.range(0.0, 5376.0),
                rng.range(0.0, 5376.0),
                rng.range(420.0, 680.0),
            );
            let ray = [(x - c) / f * d, (y - c) / f * d, d];
            let q: [f32; 3] = [0, 1, 2]
                .map(|i| rel[i][0] * ray[0] + rel[i][1] * ray[1] + rel[i][2] * ray[2] + base[i]);
            let (u, v) = (f * q[0] / q[2] + c, f * q[1] / q[2] + c);
            let (want, _) = oracle(r0, s0, f64::from(x), f64::from(y), f64::from(d));
            let want = want.unwrap();
            worst = worst
                .max((f64::from(u) - want[0]).abs())
                .max((f64::from(v) - want[1]).abs());
        }
        eprintln!("all-f32 precompute and f32 extrinsics, {name} coords: worst {worst:.2e} px");
        assert!(worst < 10.0);
    }
}

#[test]
fn precompute_matches_closed_form() {
    let views = aerial_views(0.5, [100.0, -50.0, 0.0]);
    let (r, s) = (&views[0], &views[2]);
    let h = PairHomography::new(&r.camera(), &s.camera()).unwrap();
    let ks = [
        [s.k.fx() as f64, 0.0, s.k.cx() as f64],
        [0.0, s.k.fy() as f64, s.k.cy() as f64],
        [0.0, 0.0, 1.0],
    ];
    let kr_inv = [
        [
            1.0 / r.k.fx() as f64,
            0.0,
            -(r.k.cx() as f64) / r.k.fx() as f64,
        ],
        [
            0.0,
            1.0 / r.k.fy() as f64,
            -(r.k.cy() as f64) / r.k.fy() as f64,
        ],
        [0.0, 0.0, 1.0],
    ];
    let rel = mul(&s.r, &transpose(&r.r));
    let rot = mul(&mul(&ks, &rel), &kr_inv);
    let moved = apply(&rel, &r.t);
    let trans = apply(
        &ks,
        &[s.t[0] - moved[0], s.t[1] - moved[1], s.t[2] - moved[2]],
    );
    for i in 0..3 {
        for j in 0..3 {
            let got = f64::from(h.rot()[i][j]);
            assert!(
                (got - rot[i][j]).abs() <= 1e-6 * rot[i][j].abs() + 1e-9,
                "Rot[{i}][{j}]"
            );
        }
        let got = f64::from(h.trans()[i]);
        assert!(
            (got - trans[i]).abs() <= 1e-6 * trans[i].abs() + 1e-6,
            "Trans[{i}]"
        );
    }
    // rotate_pixel + map_rotated is map.
    for (x, y, d) in [
        (3.5f32, 7.25f32, 550.0f32),
        (2687.0, 0.0, 433.0),
        (-5.0, 3000.0, 612.5),
    ] {
        let a = h.map(x, y, d);
        let b = h.map_rotated(h.rotate_pixel(x, y), d);
        assert_eq!(a, b);
    }
}

#[test]
fn identity_pair_and_threshold() {
    let k = Intrinsics::new(1375.0, 1375.0, 1344.0, 1344.0).unwrap();
    let cam = Camera::new(k, nadir(0.1, 0.2, 0.3), [5.0, -3.0, 700.0]).unwrap();
    let h = PairHomography::new(&cam, &cam).unwrap();
    for (x, y) in [(0.0f32, 0.0f32), (1343.5, 17.0), (2687.0, 2687.0)] {
        for d in [1.0f32, 550.0, 1e4] {
            let [u, v] = h.map(x, y, d).unwrap();
            assert!(
                (u - x).abs() < 1e-3 && (v - y).abs() < 1e-3,
                "({x},{y})@{d} -> ({u},{v})"
            );
        }
    }
    // p2 = d for the identity pair: the 1e-6 threshold is inclusive, NaN and <= 0 are invalid.
    assert!(h.map(10.0, 10.0, 1e-6).is_some());
    for d in [9e-7f32, 0.0, -0.0, -550.0, f32::NAN] {
        assert_eq!(h.map(10.0, 10.0, d), None, "d = {d}");
    }
}

/// Sources turned sideways or backwards: part of the reference frustum lies behind them.
#[test]
fn behind_camera_cases_agree_with_oracle() {
    let k = Intrinsics::new(1375.0, 1375.0, 1344.0, 1344.0).unwrap();
    let (r_r, t_r) = pose(nadir(0.0, 0.0, 0.0), [0.0, 0.0, 550.0]);
    let reference = View { k, r: r_r, t: t_r };
    let sources = [
        // Horizontal view (90 deg from nadir), 100 m to the side: half the frustum is behind.
        pose(
            mul(
                &rotation(std::f64::consts::FRAC_PI_2, 0.0, 0.0),
                &nadir(0.0, 0.0, 0.0),
            ),
            [0.0, 100.0, 300.0],
        ),
        // Looking straight up from below the ground: everything behind.
        pose(rotation(0.0, 0.0, 0.2), [10.0, 20.0, -50.0]),
        // 80 deg tilt.
        pose(
            mul(&rotation(0.0, 1.4, 0.0), &nadir(0.0, 0.0, 0.0)),
            [-150.0, 0.0, 500.0],
        ),
    ];
    let mut rng = Rng::new(21);
    let (mut valid, mut invalid, mut skipped) = (0usize, 0usize, 0usize);
    for (r_s, t_s) in sources {
        let src = View { k, r: r_s, t: t_s };
        let h = PairHomography::new(&reference.camera(), &src.camera()).unwrap();
        for _ in 0..4000 {
            let x = rng.range(-100.0, 2800.0);
            let y = rng.range(-100.0, 2800.0);
            let d = rng.range(1.0, 1200.0);
            let (want, p2) = oracle(&reference, &src, f64::from(x), f64::from(y), f64::from(d));
            // Within rounding of the threshold the two may legitimately differ.
            if (p2 - 1e-6).abs() < 1e-3 {
                skipped += 1;
                continue;
            }
            let got = h.map(x, y, d);
            match (got, want) {
                (None, None) => invalid += 1,
                (Some([u, v]), Some([wu, wv])) => {
                    valid += 1;
                    // Near the horizon pixels are huge; compare relatively there.
                    let tol = |w: f64| 2e-3 + 1e-5 * w.abs() + 2e-4 * w.abs() / p2.max(1e-3);
                    assert!(
                        (f64::from(u) - wu).abs() <= tol(wu)
                            && (f64::from(v) - wv).abs() <= tol(wv),
                        "({x},{y})@{d}: got ({u},{v}) want ({wu},{wv}) p2 {p2}"
                    );
                }
                (g, w) => panic!("({x},{y})@{d}: validity differs: got {g:?} want {w:?} (p2 {p2})"),
            }
        }
    }
    eprintln!(
        "behind-camera agreement: {valid} valid, {invalid} invalid, {skipped} near threshold"
    );
    assert!(valid > 1000 && invalid > 1000 && skipped < 10);
}

#[test]
fn absurd_pose_is_a_typed_error() {
    let k = Intrinsics::new(1375.0, 1375.0, 1344.0, 1344.0).unwrap();
    let a = Camera::new(k, nadir(0.0, 0.0, 0.0), [0.0, 0.0, 550.0]).unwrap();
    let b = Camera::new(k, nadir(0.0, 0.0, 0.0), [1e300, 0.0, 550.0]).unwrap();
    assert_eq!(
        PairHomography::new(&a, &b),
        Err(Error::Camera(CameraError::NonFinite))
    );
}

/// Corner-aligned scaling commutes with the map: full-res pixel (2i, 2j) lands at 2 (u, v)
/// where half-res pixel (i, j) lands at (u, v).
#[test]
fn half_resolution_map_is_the_full_map_halved() {
    let full = aerial_views(1.0, [0.0; 3]);
    let half = aerial_views(0.5, [0.0; 3]);
    let hf = PairHomography::new(&full[0].camera(), &full[1].camera()).unwrap();
    let hh = PairHomography::new(&half[0].camera(), &half[1].camera()).unwrap();
    let mut rng = Rng::new(13);
    for _ in 0..500 {
        let (i, j) = (rng.below(2688) as f32, rng.below(2688) as f32);
        let d = rng.range(420.0, 680.0);
        let [uf, vf] = hf.map(2.0 * i, 2.0 * j, d).unwrap();
        let [uh, vh] = hh.map(i, j, d).unwrap();
        assert!(
            (uf / 2.0 - uh).abs() < 2e-3 && (vf / 2.0 - vh).abs() < 2e-3,
            "({i},{j})@{d}: full/2 ({}, {}) half ({uh}, {vh})",
            uf / 2.0,
            vf / 2.0
        );
    }
}
