//! `adr-mvs baseline` end to end on a tiny hand-made WHU-layout dataset (a textured slanted
//! plane under three nadir cameras), then `eval` on its outputs; and bad input.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod support;

use adr_mvs_host_sim::camera::{format_whu_camera, WhuCamera};
use adr_mvs_host_sim::cli::baseline::{run, BaselineArgs, BaselineKind};
use adr_mvs_host_sim::cli::eval::evaluate;
use adr_mvs_host_sim::dataset::{
    load_image, write_bytes, write_depth_png, write_image_png, write_mono_depth, DepthMap,
    RgbImage, WhuLayout,
};
use adr_mvs_host_sim::{pfm, SimError};
use std::path::Path;
use support::TempDir;

const W: usize = 64;
const H: usize = 48;
const F: f64 = 200.0;
const ALT: f64 = 100.0;
const SLOPE: f64 = 0.2;

fn hash(i: i64, j: i64) -> f64 {
    let mut h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 32;
    (h % 10_000) as f64 / 10_000.0
}

fn texture(x: f64, y: f64) -> f64 {
    let (u, v) = (x / 0.7, y / 0.7);
    let (i, j) = (u.floor(), v.floor());
    let (fu, fv) = (u - i, v - j);
    let (i, j) = (i as i64, j as i64);
    let a = hash(i, j) * (1.0 - fu) + hash(i + 1, j) * fu;
    let b = hash(i, j + 1) * (1.0 - fu) + hash(i + 1, j + 1) * fu;
    a * (1.0 - fv) + b * fv
}

/// Writes view `view` (camera at X = cx_world) of set `s`: image, camera, GT, prior.
fn write_view(root: &Path, view: usize, cx_world: f64) {
    let layout = WhuLayout::new(root);
    let (px, py) = ((W as f64 - 1.0) / 2.0, (H as f64 - 1.0) / 2.0);
    let mut image = Vec::with_capacity(3 * W * H);
    let mut depth = Vec::with_capacity(W * H);
    for v in 0..H {
        for u in 0..W {
            // Nadir ray: X = cx + d a, Y = -d b, Z = ALT - d; plane Z = SLOPE X.
            let (a, b) = ((u as f64 - px) / F, (v as f64 - py) / F);
            let d = (ALT - SLOPE * cx_world) / (1.0 + SLOPE * a);
            let g = (texture(cx_world + d * a, -d * b) * 255.0).round() as u8;
            image.extend_from_slice(&[g, g, g]);
            depth.push(d as f32);
        }
    }
    write_image_png(
        &layout.image("s", view, "000000"),
        &RgbImage {
            width: W,
            height: H,
            data: image,
        },
    )
    .unwrap();
    let gt = DepthMap {
        width: W,
        height: H,
        data: depth,
    };
    write_depth_png(&layout.depth("s", view, "000000"), &gt).unwrap();
    // Prior: inverse depth (larger = nearer), affinely scrambled.
    let prior = DepthMap {
        width: W,
        height: H,
        data: gt.data.iter().map(|d| 3.0 + 500.0 / d).collect(),
    };
    write_mono_depth(&layout.mono_depth("s", view, "000000"), &prior).unwrap();
    let cam = WhuCamera {
        t_wc: [
            [1.0, 0.0, 0.0, cx_world],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, ALT],
            [0.0, 0.0, 0.0, 1.0],
        ],
        f: F,
        x0: px,
        y0: py,
        d_min: 80.0,
        d_max: 120.0,
        interval: 0.1,
        location: vec![],
    };
    write_bytes(
        &layout.cam("s", view, "000000"),
        format_whu_camera(&cam).as_bytes(),
    )
    .unwrap();
}

fn dataset(tag: &str) -> TempDir {
    let d = TempDir::new(tag);
    for (i, x) in [-12.0, 0.0, 12.0].into_iter().enumerate() {
        write_view(&d.0, i, x);
    }
    d
}

fn args(kind: BaselineKind, data: &Path, out: &Path) -> BaselineArgs {
    BaselineArgs {
        kind,
        data: data.to_path_buf(),
        out: out.to_path_buf(),
        views: 3,
        planes: 0,
        window: 7,
        max_cost: 0.5,
        min_confidence: 0.05,
        threads: Some(2),
        no_pictures: false,
        ply: true,
    }
}

#[test]
fn prior_and_sweep_write_what_eval_reads() {
    let data = dataset("run");
    let out_prior = TempDir::new("run-prior");
    let out_sweep = TempDir::new("run-sweep");
    run(&args(BaselineKind::Prior, &data.0, &out_prior.0)).unwrap();
    run(&args(BaselineKind::Sweep, &data.0, &out_sweep.0)).unwrap();

    let prior = evaluate(&out_prior.0, &data.0, false).unwrap();
    let sweep = evaluate(&out_sweep.0, &data.0, false).unwrap();
    assert_eq!(prior.rows.len(), 3);
    assert_eq!(sweep.rows.len(), 3);
    // The scaled prior spreads the scene's depth range over [80, 120]: metres off.
    assert!(prior.mean.mae_m > 2.0, "prior {:?}", prior.mean);
    // The sweep sees a textured plane: the centre view (sources on both sides) to a decimetre
    // or two; the end views see the far source over a quarter of the image only and fill the
    // rest from neighbours.
    let centre = sweep.rows[1].metrics;
    assert!(centre.mae_m < 0.2, "sweep centre {centre:?}");
    assert!(centre.within_0_6m > 0.95, "sweep centre {centre:?}");
    assert!(sweep.mean.mae_m < 1.0, "sweep {:?}", sweep.mean);
    assert!(
        sweep.mean.mae_m * 4.0 < prior.mean.mae_m,
        "sweep {:?}",
        sweep.mean
    );

    let d = pfm::read(out_sweep.0.join("Depths/s/1/000000.pfm")).unwrap();
    assert_eq!((d.width, d.height), (W, H));
    let c = pfm::read(out_sweep.0.join("Confidence/s/1/000000.pfm")).unwrap();
    assert!(c.data.iter().all(|v| (0.0..=1.0).contains(v)));
    for pic in ["_depth", "_error", "_confidence"] {
        let img = load_image(&out_sweep.0.join(format!("Pictures/s/1/000000{pic}.png"))).unwrap();
        // The picture under its title, above its colour bar.
        let (title, bar) = (
            adr_mvs_host_sim::legend::TITLE_PX,
            adr_mvs_host_sim::legend::BAR_STRIP_PX,
        );
        assert_eq!(img.height, title + H + bar, "{pic}");
        assert!(img.width >= W, "{pic}");
    }
    let ply = std::fs::read(out_sweep.0.join("Points/s/1/000000.ply")).unwrap();
    let text = String::from_utf8_lossy(&ply[..300.min(ply.len())]).into_owned();
    assert!(
        text.contains(&format!("element vertex {}\n", W * H)),
        "{text}"
    );
}

#[test]
fn bad_input_is_a_named_error() {
    let empty = TempDir::new("bad-empty");
    let out = TempDir::new("bad-out");
    let e = run(&args(BaselineKind::Prior, &empty.0, &out.0)).unwrap_err();
    assert!(
        matches!(e, SimError::Missing { .. }) && e.to_string().contains("Images"),
        "{e}"
    );

    let data = dataset("bad");
    let mut a = args(BaselineKind::Sweep, &data.0, &out.0);
    a.window = 6;
    assert!(matches!(run(&a).unwrap_err(), SimError::Usage(_)));

    let prior = WhuLayout::new(&data.0).mono_depth("s", 2, "000000");
    std::fs::remove_file(&prior).unwrap();
    let e = run(&args(BaselineKind::Prior, &data.0, &out.0)).unwrap_err();
    assert!(e.to_string().contains("MonoDepths"), "{e}");

    let image = WhuLayout::new(&data.0).image("s", 1, "000000");
    std::fs::write(&image, b"not a png").unwrap();
    let e = run(&args(BaselineKind::Sweep, &data.0, &out.0)).unwrap_err();
    assert!(e.to_string().contains(&image.display().to_string()), "{e}");
}
