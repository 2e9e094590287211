//! Camera, intrinsics and depth-range validation; pinhole projection round trips.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::needless_range_loop
)]

mod common;

use adr_mvs_kernel::error::{CameraError, Error};
use adr_mvs_kernel::geometry::{Camera, DepthRange, Intrinsics, Mat3, Mat3d};
use common::Rng;

const BAD: [f32; 3] = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY];
const BAD64: [f64; 3] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY];

/// Rotation about x, then y, then z (angles in radians), f64: R = Rz Ry Rx.
fn rotation(ax: f64, ay: f64, az: f64) -> Mat3d {
    let (sx, cx) = ax.sin_cos();
    let (sy, cy) = ay.sin_cos();
    let (sz, cz) = az.sin_cos();
    let rx = [[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]];
    let ry = [[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]];
    let rz = [[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]];
    mul(&rz, &mul(&ry, &rx))
}

fn mul(a: &Mat3d, b: &Mat3d) -> Mat3d {
    let mut o = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            o[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    o
}

fn aerial_k() -> Mat3 {
    [
        [2750.0, 0.0, 2688.0],
        [0.0, 2750.0, 2688.0],
        [0.0, 0.0, 1.0],
    ]
}

fn camera_err(r: Result<Camera, Error>) -> CameraError {
    match r {
        Err(Error::Camera(e)) => e,
        other => panic!("expected a camera error, got {other:?}"),
    }
}

#[test]
fn non_finite_intrinsics_in_every_field() {
    for bad in BAD {
        for field in 0..4 {
            let mut v = [1000.0f32, 1000.0, 500.0, 400.0];
            v[field] = bad;
            let got = Intrinsics::new(v[0], v[1], v[2], v[3]);
            assert_eq!(
                got,
                Err(Error::Camera(CameraError::NonFinite)),
                "field {field} = {bad}"
            );
        }
        for entry in 0..9 {
            let mut k = aerial_k();
            k[entry / 3][entry % 3] = bad;
            let got = Intrinsics::from_matrix(&k);
            assert_eq!(
                got,
                Err(Error::Camera(CameraError::NonFinite)),
                "K[{entry}] = {bad}"
            );
        }
    }
}

#[test]
fn non_finite_extrinsics_in_every_field() {
    let k = Intrinsics::from_matrix(&aerial_k()).unwrap();
    for bad in BAD64 {
        for entry in 0..9 {
            let mut r = rotation(0.1, -0.2, 0.3);
            r[entry / 3][entry % 3] = bad;
            let e = camera_err(Camera::new(k, r, [1.0, 2.0, 3.0]));
            assert_eq!(e, CameraError::NonFinite, "R[{entry}] = {bad}");
        }
        for entry in 0..3 {
            let mut t = [1.0, 2.0, 3.0];
            t[entry] = bad;
            let e = camera_err(Camera::new(k, rotation(0.1, -0.2, 0.3), t));
            assert_eq!(e, CameraError::NonFinite, "t[{entry}] = {bad}");
        }
    }
}

#[test]
fn singular_intrinsics() {
    for (fx, fy) in [
        (0.0, 100.0),
        (100.0, 0.0),
        (1e-4, 100.0),
        (100.0, -1e-5),
        (-0.0, -0.0),
    ] {
        assert_eq!(
            Intrinsics::new(fx, fy, 10.0, 10.0),
            Err(Error::Camera(CameraError::SingularIntrinsics)),
            "fx {fx} fy {fy}"
        );
    }
    let mut k = aerial_k();
    k[1][1] = 0.0;
    assert_eq!(
        Intrinsics::from_matrix(&k),
        Err(Error::Camera(CameraError::SingularIntrinsics))
    );
    // A negative focal length (an axis flip) is a valid camera.
    let flipped = Intrinsics::new(-2750.0, 2750.0, 10.0, 10.0).unwrap();
    assert_eq!(flipped.fx(), -2750.0);
    // NaN wins over singular: it is checked first.
    assert_eq!(
        Intrinsics::new(0.0, f32::NAN, 0.0, 0.0),
        Err(Error::Camera(CameraError::NonFinite))
    );
}

#[test]
fn intrinsic_matrix_must_be_skew_free_pinhole() {
    for (entry, value) in [
        (1, 0.5f32),
        (3, 1e-3),
        (6, 1e-3),
        (7, -2.0),
        (8, 2.0),
        (8, 0.0),
    ] {
        let mut k = aerial_k();
        k[entry / 3][entry % 3] = value;
        assert_eq!(
            Intrinsics::from_matrix(&k),
            Err(Error::Camera(CameraError::NotPinhole)),
            "K[{entry}] = {value}"
        );
    }
    let k = Intrinsics::from_matrix(&aerial_k()).unwrap();
    assert_eq!(k.matrix(), aerial_k());
    assert_eq!(
        (k.fx(), k.fy(), k.cx(), k.cy()),
        (2750.0, 2750.0, 2688.0, 2688.0)
    );
}

#[test]
fn rotation_must_be_proper_and_orthonormal() {
    let k = Intrinsics::from_matrix(&aerial_k()).unwrap();
    let t = [0.0, 0.0, 550.0];
    let r = rotation(0.3, 1.1, -2.0);
    Camera::new(k, r, t).unwrap();
    // A 1e-6 perturbation (a rotation printed with 6 decimals) is accepted.
    let mut nearly = r;
    nearly[0][1] += 1e-6;
    Camera::new(k, nearly, t).unwrap();

    let scale = r.map(|row| row.map(|v| v * 1.01));
    let reflection = mul(&r, &[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]);
    let mut sheared = r;
    sheared[2][0] += 1e-2;
    let zero = [[0.0; 3]; 3];
    let swapped_rows = [r[1], r[0], r[2]];
    for (name, bad) in [
        ("scaled", scale),
        ("reflection", reflection),
        ("sheared", sheared),
        ("zero", zero),
        ("swapped rows", swapped_rows),
    ] {
        assert_eq!(
            camera_err(Camera::new(k, bad, t)),
            CameraError::NotRotation,
            "{name}"
        );
    }
    let e = camera_err(Camera::from_matrices(&aerial_k(), reflection, t));
    assert_eq!(e, CameraError::NotRotation);
}

#[test]
fn depth_range_validation() {
    let ok = DepthRange::new(400.0, 700.0).unwrap();
    assert_eq!((ok.d_min(), ok.d_max(), ok.span()), (400.0, 700.0, 300.0));
    DepthRange::new(1e-6, 1e-5).unwrap();
    for (d_min, d_max) in [
        (0.0, 1.0),
        (-1.0, 1.0),
        (2.0, 1.0),
        (1.0, 1.0),
        (f32::NAN, 1.0),
        (1.0, f32::NAN),
        (1.0, f32::INFINITY),
        (f32::NEG_INFINITY, 1.0),
    ] {
        match DepthRange::new(d_min, d_max) {
            Err(Error::DepthRange { d_min: a, d_max: b }) => {
                assert!(a.to_bits() == d_min.to_bits() && b.to_bits() == d_max.to_bits());
            }
            other => panic!("[{d_min}, {d_max}]: expected DepthRange error, got {other:?}"),
        }
    }
}

#[test]
fn corner_aligned_half_resolution() {
    let full = Intrinsics::new(2750.0, 2740.0, 2688.5, 2601.25).unwrap();
    let half = full.scaled(0.5).unwrap();
    assert_eq!(
        (half.fx(), half.fy(), half.cx(), half.cy()),
        (1375.0, 1370.0, 1344.25, 1300.625)
    );
    // Corner-aligned: the point seen at full-res pixel (2i, 2j) is seen at half-res (i, j).
    let mut rng = Rng::new(7);
    for _ in 0..100 {
        let p = [
            rng.range(-300.0, 300.0),
            rng.range(-300.0, 300.0),
            rng.range(400.0, 700.0),
        ];
        let [u, v] = full.project(p).unwrap();
        let [uh, vh] = half.project(p).unwrap();
        assert!((uh - u / 2.0).abs() < 1e-3 && (vh - v / 2.0).abs() < 1e-3);
    }
    // A whole camera scales its intrinsics only.
    let cam = Camera::new(full, rotation(0.1, 0.2, 0.3), [1.0, 2.0, 3.0]).unwrap();
    let cam_half = cam.scaled(0.5).unwrap();
    assert_eq!(*cam_half.intrinsics(), half);
    assert_eq!(cam_half.rotation(), cam.rotation());
    assert_eq!(cam_half.translation(), cam.translation());

    for bad in [0.0, -0.5, f32::NAN, f32::INFINITY] {
        assert!(
            matches!(full.scaled(bad), Err(Error::InvalidParameter { .. })),
            "factor {bad}"
        );
    }
    let small = Intrinsics::new(1.0, 1.0, 0.0, 0.0).unwrap();
    assert_eq!(
        small.scaled(1e-4),
        Err(Error::Camera(CameraError::SingularIntrinsics))
    );
    let huge = Intrinsics::new(1e30, 1e30, 0.0, 0.0).unwrap();
    assert_eq!(
        huge.scaled(1e10),
        Err(Error::Camera(CameraError::NonFinite))
    );
}

#[test]
fn cropped_intrinsics_keep_rays() {
    let k = Intrinsics::new(1375.0, 1375.0, 1344.0, 1344.0).unwrap();
    let tile = k.cropped(256.0, 128.0).unwrap();
    for (x, y) in [(0.0f32, 0.0f32), (17.5, 3.0), (383.0, 191.0)] {
        let a = k.ray(x + 256.0, y + 128.0);
        let b = tile.ray(x, y);
        for c in 0..3 {
            assert!((a[c] - b[c]).abs() < 1e-6);
        }
    }
    let cam = Camera::new(k, rotation(0.0, 0.0, 0.0), [0.0; 3]).unwrap();
    assert_eq!(*cam.cropped(256.0, 128.0).unwrap().intrinsics(), tile);
}

#[test]
fn ray_back_project_project_round_trip_f32() {
    let k = Intrinsics::new(1375.0, 1381.5, 1344.25, 1290.75).unwrap();
    let mut rng = Rng::new(11);
    let mut worst = 0.0f64;
    for _ in 0..10_000 {
        let x = rng.range(-500.0, 3200.0);
        let y = rng.range(-500.0, 3200.0);
        let d = rng.range(0.5, 2000.0);
        let r = k.ray(x, y);
        let want = [
            (f64::from(x) - 1344.25) / 1375.0,
            (f64::from(y) - 1290.75) / 1381.5,
            1.0,
        ];
        for c in 0..3 {
            assert!((f64::from(r[c]) - want[c]).abs() < 1e-6 * (1.0 + want[c].abs()));
        }
        let p = k.back_project(x, y, d);
        assert_eq!(p[2], d);
        let [u, v] = k.project(p).unwrap();
        worst = worst.max((f64::from(u) - f64::from(x)).abs());
        worst = worst.max((f64::from(v) - f64::from(y)).abs());
    }
    eprintln!("f32 back-project/project round trip: worst {worst:.2e} px");
    assert!(worst < 2e-3, "worst {worst}");
    // Behind or on the camera plane, and NaN: no projection.
    for z in [0.0, -1.0, 1e-7, f32::NAN] {
        assert_eq!(k.project([1.0, 1.0, z]), None, "z = {z}");
    }
    assert!(k.project([1.0, 1.0, 1e-6]).is_some());
}

#[test]
fn world_round_trip_f64() {
    let k = Intrinsics::new(2750.0, 2750.0, 2688.0, 2688.0).unwrap();
    // Nadir camera at projected (UTM-like) coordinates: world z up, camera z down.
    let down = mul(
        &[[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
        &rotation(0.02, -0.03, 0.4),
    );
    let centre = [512_345.5, 4_412_876.25, 650.0];
    let t = {
        let rc: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|j| down[i][j] * centre[j]).sum())
            .collect();
        [-rc[0], -rc[1], -rc[2]]
    };
    let cam = Camera::new(k, down, t).unwrap();
    let mut rng = Rng::new(3);
    let mut worst = 0.0f64;
    for _ in 0..2000 {
        let x = rng.unit() * 5376.0;
        let y = rng.unit() * 5376.0;
        let d = 400.0 + rng.unit() * 300.0;
        let w = cam.back_project_world(x, y, d);
        let c = cam.world_to_camera(w);
        assert!((c[2] - d).abs() < 1e-6, "depth {} vs {d}", c[2]);
        let [u, v] = cam.project_world(w).unwrap();
        worst = worst.max((u - x).abs()).max((v - y).abs());
    }
    eprintln!("f64 world round trip at UTM coordinates: worst {worst:.2e} px");
    assert!(worst < 1e-6, "worst {worst}");
    // The camera centre itself and points behind it do not project.
    assert_eq!(cam.project_world(centre), None);
    assert_eq!(cam.project_world([centre[0], centre[1], 900.0]), None);
}

#[test]
fn new_error_variants_display() {
    let a = Error::Camera(CameraError::NotRotation).to_string();
    let b = Error::Camera(CameraError::NotPinhole).to_string();
    assert!(a.contains("rotation"), "{a}");
    assert!(b.contains("skew"), "{b}");
}
