//! PLY point clouds: header, point count, and a synthetic plane landing where it should.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_host_sim::camera::HostCamera;
use adr_mvs_host_sim::dataset::{DepthMap, RgbImage};
use adr_mvs_host_sim::pointcloud::{back_project, ply_header, write_ply, write_ply_to, PlyFormat};

type M3 = [[f64; 3]; 3];

fn mul(a: &M3, b: &M3) -> M3 {
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

fn mt_v(m: &M3, v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|j| (0..3).map(|i| m[i][j] * v[i]).sum())
}

/// A camera 550 m above the plane Z = 0, tilted 10 degrees about its x axis, looking down.
fn tilted_camera() -> (HostCamera, [f64; 3]) {
    let a = 10f64.to_radians();
    let rx = [
        [1.0, 0.0, 0.0],
        [0.0, a.cos(), -a.sin()],
        [0.0, a.sin(), a.cos()],
    ];
    let nadir = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
    let r = mul(&rx, &nadir);
    let c = [30.0, -40.0, 550.0];
    let t = [0, 1, 2].map(|i| -(0..3).map(|k| r[i][k] * c[k]).sum::<f64>());
    (
        HostCamera {
            r,
            t,
            f: 400.0,
            cx: 5.5,
            cy: 3.0,
        },
        c,
    )
}

/// Depth of the plane Z = 0 at pixel (u, v), by ray-plane intersection (independent of the
/// code under test).
fn plane_depth(cam: &HostCamera, c: [f64; 3], u: f64, v: f64) -> f64 {
    let ray_c = [(u - cam.cx) / cam.f, (v - cam.cy) / cam.f, 1.0];
    let ray_w = mt_v(&cam.r, ray_c);
    -c[2] / ray_w[2]
}

#[test]
fn plane_points_land_on_the_plane() {
    let (cam, c) = tilted_camera();
    let (w, h) = (12, 7);
    let mut depth = DepthMap {
        width: w,
        height: h,
        data: vec![0.0; w * h],
    };
    for v in 0..h {
        for u in 0..w {
            depth.data[v * w + u] = plane_depth(&cam, c, u as f64, v as f64) as f32;
        }
    }
    depth.data[5] = 0.0; // invalid
    depth.data[6] = f32::NAN; // invalid
    let colours = RgbImage {
        width: w,
        height: h,
        data: (0..w * h * 3).map(|i| (i % 251) as u8).collect(),
    };
    let pts = back_project(&depth, &cam, Some(&colours), |z| z > 0.0).unwrap();
    assert_eq!(pts.len(), w * h - 2);
    for p in &pts {
        // f32 depth of ~560 m rounds at ~3e-5 m; the plane height follows within 1e-3.
        assert!(p.xyz[2].abs() < 1e-3, "{:?}", p.xyz);
    }
    // The principal-point pixel (u = 5.5 is not a pixel; take (5, 3)) lands on the ray.
    let u = 5usize;
    let vv = 3usize;
    let z = plane_depth(&cam, c, u as f64, vv as f64);
    let ray_w = mt_v(&cam.r, [(u as f64 - cam.cx) / cam.f, 0.0, 1.0]);
    let want = [0, 1, 2].map(|i| c[i] + z * ray_w[i]);
    let idx = vv * w + u - 2; // two invalid pixels precede it in row 0
    for i in 0..3 {
        assert!(
            (pts[idx].xyz[i] - want[i]).abs() < 1e-3,
            "{:?} vs {want:?}",
            pts[idx].xyz
        );
    }
    let ci = 3 * (vv * w + u);
    assert_eq!(
        pts[idx].rgb,
        [colours.data[ci], colours.data[ci + 1], colours.data[ci + 2]]
    );
}

#[test]
fn binary_and_ascii_files_have_the_right_header_and_count() {
    let (cam, c) = tilted_camera();
    let mut depth = DepthMap {
        width: 4,
        height: 3,
        data: vec![0.0; 4 * 3],
    };
    for (i, d) in depth.data.iter_mut().enumerate().take(9) {
        *d = plane_depth(&cam, c, (i % 4) as f64, (i / 4) as f64) as f32;
    }
    let pts = back_project(&depth, &cam, None, |z| z > 0.0).unwrap();
    assert_eq!(pts.len(), 9);
    assert!(pts.iter().all(|p| p.rgb == [128; 3]));

    let mut bin = Vec::new();
    write_ply_to(&mut bin, &pts, PlyFormat::BinaryLittleEndian).unwrap();
    let header = ply_header(9, PlyFormat::BinaryLittleEndian);
    assert!(header.starts_with("ply\nformat binary_little_endian 1.0\n"));
    assert!(header.contains("element vertex 9\n") && header.ends_with("end_header\n"));
    assert_eq!(bin.len(), header.len() + 9 * 27);
    let x0 = f64::from_le_bytes(bin[header.len()..header.len() + 8].try_into().unwrap());
    assert_eq!(x0, pts[0].xyz[0]);

    let dir = std::env::temp_dir().join(format!("adr-ply-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("a.ply");
    write_ply(&path, &pts, PlyFormat::Ascii).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let (head, body) = text.split_once("end_header\n").unwrap();
    assert!(head.contains("format ascii 1.0\n") && head.contains("element vertex 9\n"));
    let lines: Vec<&str> = body.lines().collect();
    assert_eq!(lines.len(), 9);
    let first: Vec<f64> = lines[0].split(' ').map(|s| s.parse().unwrap()).collect();
    assert_eq!(first.len(), 6);
    assert!((first[0] - pts[0].xyz[0]).abs() < 1e-9 && first[3] == 128.0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn mismatched_colours_are_an_error() {
    let (cam, _) = tilted_camera();
    let depth = DepthMap {
        width: 4,
        height: 3,
        data: vec![500.0; 4 * 3],
    };
    let colours = RgbImage {
        width: 3,
        height: 3,
        data: vec![0; 27],
    };
    assert!(back_project(&depth, &cam, Some(&colours), |_| true).is_err());
}
