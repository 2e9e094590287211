//! Pictures: the colour map, known pixels, and PNG files that decode back.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_host_sim::dataset::{load_image, write_image_png};
use adr_mvs_host_sim::pictures::{
    confidence_picture, depth_picture, error_picture, normal_picture, pixel, viridis, INVALID,
};

fn near(what: &str, got: [u8; 3], want: [u8; 3], tol: i32) {
    for c in 0..3 {
        assert!(
            (i32::from(got[c]) - i32::from(want[c])).abs() <= tol,
            "{what}: got {got:?}, want {want:?}"
        );
    }
}

#[test]
fn viridis_matches_the_published_table() {
    // matplotlib's viridis at 0, 0.25, 0.5, 0.75, 1 (#440154, #3b528b, #21918c, #5ec962, #fde725).
    near("0", viridis(0.0), [68, 1, 84], 5);
    near("0.25", viridis(0.25), [59, 82, 139], 5);
    near("0.5", viridis(0.5), [33, 145, 140], 5);
    near("0.75", viridis(0.75), [94, 201, 98], 5);
    near("1", viridis(1.0), [253, 231, 37], 5);
    assert_eq!(viridis(-3.0), viridis(0.0));
    assert_eq!(viridis(7.0), viridis(1.0));
    assert_eq!(viridis(f64::NAN), INVALID);
    // Lightness grows monotonically (a proxy: the channel sum, sampled).
    let sum = |t: f64| viridis(t).iter().map(|&c| u32::from(c)).sum::<u32>();
    for i in 0..20 {
        assert!(
            sum(i as f64 / 20.0) <= sum((i + 1) as f64 / 20.0) + 3,
            "{i}"
        );
    }
}

#[test]
fn depth_picture_known_pixels_and_png_round_trip() {
    let (w, h) = (5, 3);
    let mut depth = vec![150.0f32; w * h];
    depth[0] = 100.0; // d_min
    depth[1] = 200.0; // d_max
    depth[2] = 0.0; // invalid
    depth[3] = f32::NAN; // invalid
    depth[4] = 500.0; // clamped to d_max
    let pic = depth_picture(&depth, w, h, 100.0, 200.0).unwrap();
    assert_eq!(pixel(&pic, 0, 0), Some(viridis(0.0)));
    assert_eq!(pixel(&pic, 1, 0), Some(viridis(1.0)));
    assert_eq!(pixel(&pic, 2, 0), Some(INVALID));
    assert_eq!(pixel(&pic, 3, 0), Some(INVALID));
    assert_eq!(pixel(&pic, 4, 0), Some(viridis(1.0)));
    assert_eq!(pixel(&pic, 2, 2), Some(viridis(0.5)));
    assert_eq!(pixel(&pic, 5, 0), None);

    let dir = std::env::temp_dir().join(format!("adr-pic-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("depth.png");
    write_image_png(&path, &pic).unwrap();
    let back = load_image(&path).unwrap();
    assert_eq!(back, pic);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn error_normal_and_confidence_pictures() {
    let gt = [100.0f32, 100.0, 0.0, 100.0];
    let pred = [100.0f32, 101.0, 100.0, f32::NAN];
    let pic = error_picture(&pred, &gt, 2, 2, 2.0, |g| g > 0.0).unwrap();
    assert_eq!(pixel(&pic, 0, 0), Some(viridis(0.0)));
    assert_eq!(pixel(&pic, 1, 0), Some(viridis(0.5)));
    assert_eq!(pixel(&pic, 0, 1), Some(INVALID));
    assert_eq!(pixel(&pic, 1, 1), Some(INVALID));

    let normals = [0.0f32, 0.0, 1.0, -1.0, 1.0, 0.0, f32::NAN, 0.0, 0.0];
    let pic = normal_picture(&normals, 3, 1).unwrap();
    assert_eq!(pixel(&pic, 0, 0), Some([128, 128, 255]));
    assert_eq!(pixel(&pic, 1, 0), Some([0, 255, 128]));
    assert_eq!(pixel(&pic, 2, 0), Some(INVALID));

    let pic = confidence_picture(&[0.0, 1.0, f32::INFINITY], 3, 1).unwrap();
    assert_eq!(pixel(&pic, 0, 0), Some(viridis(0.0)));
    assert_eq!(pixel(&pic, 1, 0), Some(viridis(1.0)));
    assert_eq!(pixel(&pic, 2, 0), Some(INVALID));
}

#[test]
fn wrong_lengths_are_errors() {
    assert!(depth_picture(&[1.0; 5], 2, 3, 0.0, 1.0).is_err());
    assert!(normal_picture(&[0.0; 6], 3, 1).is_err());
    assert!(error_picture(&[1.0; 4], &[1.0; 3], 2, 2, 1.0, |_| true).is_err());
    assert!(load_image(std::path::Path::new("/nonexistent/x.png")).is_err());
}
