//! WHU camera text: parse, format, and the one conversion to the OpenCV camera.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::needless_range_loop
)]

use adr_mvs_host_sim::camera::{format_whu_camera, parse_whu_camera, whu_to_host};
use std::path::Path;

const NADIR: &str = "extrinsic\n1 0 0 10\n0 1 0 20\n0 0 1 550\n0 0 0 1\n\n5500 383.5 191.5\n\n480 560 0.1\n\n7 0 0 0 0 768 384\n";

#[test]
fn nadir_camera_converts_to_opencv_looking_down() {
    let p = Path::new("nadir.txt");
    let whu = parse_whu_camera(NADIR, p).unwrap();
    assert_eq!(whu.location, ["7", "0", "0", "0", "0", "768", "384"]);
    assert_eq!((whu.d_min, whu.d_max, whu.interval), (480.0, 560.0, 0.1));
    let cam = whu_to_host(&whu, p).unwrap();
    // WHU identity (X right, Y up, looking down -Z) == OpenCV diag(1, -1, -1).
    let want_r = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
    assert_eq!(cam.r, want_r);
    let c = cam.center();
    assert!(
        (c[0] - 10.0).abs() < 1e-12 && (c[1] - 20.0).abs() < 1e-12 && (c[2] - 550.0).abs() < 1e-12
    );
    // A ground point 50 m east and 10 m north of the nadir point: right of and above centre.
    let (u, v, z) = cam.project([60.0, 30.0, 0.0]).unwrap();
    assert!((z - 550.0).abs() < 1e-9);
    assert!((u - (383.5 + 5500.0 * 50.0 / 550.0)).abs() < 1e-9);
    assert!((v - (191.5 - 5500.0 * 10.0 / 550.0)).abs() < 1e-9);
    let back = cam.backproject(u, v, z);
    assert!((back[0] - 60.0).abs() < 1e-9 && (back[1] - 30.0).abs() < 1e-9 && back[2].abs() < 1e-9);
}

#[test]
fn tilted_camera_round_trips_through_text() {
    // A rotation of 1.5 degrees about an oblique axis.
    let (a, k) = (1.5f64.to_radians(), [0.6f64, 0.8, 0.0]);
    let (s, c) = a.sin_cos();
    let r = [
        [
            c + k[0] * k[0] * (1.0 - c),
            k[0] * k[1] * (1.0 - c),
            k[1] * s,
        ],
        [
            k[1] * k[0] * (1.0 - c),
            c + k[1] * k[1] * (1.0 - c),
            -k[0] * s,
        ],
        [-k[1] * s, k[0] * s, c],
    ];
    let text = format!(
        "extrinsic\n{} {} {} 1.5\n{} {} {} -2.5\n{} {} {} 548\n0 0 0 1\n5500 383.5 191.5\n500 560 0.1\n",
        r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2]
    );
    let p = Path::new("tilt.txt");
    let whu = parse_whu_camera(&text, p).unwrap();
    assert!(whu.location.is_empty());
    let again = parse_whu_camera(&format_whu_camera(&whu), p).unwrap();
    let (c1, c2) = (
        whu_to_host(&whu, p).unwrap(),
        whu_to_host(&again, p).unwrap(),
    );
    for i in 0..3 {
        for j in 0..3 {
            assert!((c1.r[i][j] - c2.r[i][j]).abs() < 1e-9);
        }
        assert!((c1.t[i] - c2.t[i]).abs() < 1e-5);
    }
    // Independent check of the conversion: the OpenCV optical axis (row 2 of R) is the WHU
    // camera's -Z axis in the world, i.e. minus the third column of R_wc.
    for i in 0..3 {
        assert!((c1.r[2][i] + r[i][2]).abs() < 1e-12);
        assert!((c1.r[0][i] - r[i][0]).abs() < 1e-12);
        assert!((c1.r[1][i] + r[i][1]).abs() < 1e-12);
    }
    let centre = c1.center();
    assert!(
        (centre[0] - 1.5).abs() < 1e-9
            && (centre[1] + 2.5).abs() < 1e-9
            && (centre[2] - 548.0).abs() < 1e-9
    );
}
