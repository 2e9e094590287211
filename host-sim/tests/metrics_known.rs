//! Benchmark metrics on hand-made maps with answers worked out by hand.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_host_sim::metrics::{
    image_metrics, mean_metrics, resize_bilinear, ImageMetrics, LengthMismatch, ScoreRange,
};

fn close(what: &str, got: f64, want: f64, tol: f64) {
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got}, want {want} (tol {tol})"
    );
}

/// Interval 0.25 m is exact in binary, so 3 intervals (0.75) and 100 intervals (25) are too.
const RANGE: ScoreRange = ScoreRange {
    d_min: 100.0,
    d_max: 200.0,
    interval: 0.25,
};

#[test]
fn mask_thresholds_and_misses() {
    // (gt, pred) pairs; comments give the error and what it counts for.
    let pairs: [(f32, f32); 13] = [
        (0.0, 5.0),        // GT invalid
        (250.0, 250.0),    // above d_max
        (99.5, 99.5),      // below d_min
        (100.0, 100.0),    // d_min inclusive, err 0
        (200.0, 200.5),    // d_max inclusive, err 0.5
        (128.0, 128.75),   // err 0.75 = 3 intervals exactly: not < 3-interval
        (128.0, 128.599),  // err 0.599: both fractions
        (128.0, 128.601),  // err 0.601: only < 3-interval
        (128.0, 153.0),    // err 25 = 100 intervals exactly: dropped from MAE
        (128.0, 152.9),    // err 24.9: in MAE
        (150.0, f32::NAN), // non-finite prediction: a miss, not in MAE
        (f32::NAN, 1.0),   // GT NaN: invalid
        (150.0, f32::INFINITY),
    ];
    let gt: Vec<f32> = pairs.iter().map(|p| p.0).collect();
    let pred: Vec<f32> = pairs.iter().map(|p| p.1).collect();
    let m = image_metrics(&pred, &gt, &RANGE).unwrap();
    assert_eq!(m.valid_pixels, 9);
    assert_eq!(m.mae_pixels, 6);
    close(
        "mae",
        m.mae_m,
        (0.0 + 0.5 + 0.75 + 0.599 + 0.601 + 24.9) / 6.0,
        1e-4,
    );
    close("< 0.6 m", m.within_0_6m, 3.0 / 9.0, 1e-12);
    close("< 3 interval", m.within_3_interval, 4.0 / 9.0, 1e-12);
}

#[test]
fn all_invalid_image_is_undefined_and_left_out_of_the_mean() {
    let gt = [0.0f32, 0.0, 300.0, f32::NAN];
    let pred = [150.0f32; 4];
    let empty = image_metrics(&pred, &gt, &RANGE).unwrap();
    assert_eq!(empty.valid_pixels, 0);
    assert!(empty.mae_m.is_nan() && empty.within_0_6m.is_nan() && empty.within_3_interval.is_nan());

    let good = image_metrics(&[150.1], &[150.0], &RANGE).unwrap();
    let mean = mean_metrics(&[empty, good]);
    assert_eq!((mean.images, mean.scored_images), (2, 1));
    close("mean mae", mean.mae_m, 0.1, 1e-5);
    close("mean < 0.6", mean.within_0_6m, 1.0, 0.0);
}

#[test]
fn mean_is_per_image_not_pooled() {
    // Image A: one pixel, error 0.1. Image B: three pixels, errors 1, 1, 1.
    let a = image_metrics(&[150.1], &[150.0], &RANGE).unwrap();
    let b = image_metrics(&[151.0, 161.0, 171.0], &[150.0, 160.0, 170.0], &RANGE).unwrap();
    let mean = mean_metrics(&[a, b]);
    close("mae", mean.mae_m, (0.1 + 1.0) / 2.0, 1e-5); // pooled would be 0.775
    close("< 0.6", mean.within_0_6m, (1.0 + 0.0) / 2.0, 1e-12);
    close("< 3 int", mean.within_3_interval, (1.0 + 0.0) / 2.0, 1e-12);
}

#[test]
fn image_with_only_huge_errors_has_no_mae_but_scores_zero_fractions() {
    let m = image_metrics(&[190.0, 100.0], &[120.0, 180.0], &RANGE).unwrap();
    assert_eq!((m.valid_pixels, m.mae_pixels), (2, 0));
    assert!(m.mae_m.is_nan());
    assert_eq!((m.within_0_6m, m.within_3_interval), (0.0, 0.0));
    let other = ImageMetrics {
        mae_m: 2.0,
        within_0_6m: 0.5,
        within_3_interval: 1.0,
        valid_pixels: 4,
        mae_pixels: 4,
    };
    let mean = mean_metrics(&[m, other]);
    close("mae", mean.mae_m, 2.0, 0.0);
    close("< 0.6", mean.within_0_6m, 0.25, 1e-12);
}

#[test]
fn length_mismatch_is_an_error() {
    let err = image_metrics(&[1.0, 2.0], &[1.0, 2.0, 3.0], &RANGE).unwrap_err();
    assert_eq!(
        err,
        LengthMismatch {
            got: 2,
            expected: 3
        }
    );
    assert!(resize_bilinear(&[1.0; 5], 2, 3, 4, 6).is_err());
    assert!(resize_bilinear(&[], 0, 3, 4, 6).is_err());
    // Empty outputs are fine, whatever the source.
    assert_eq!(resize_bilinear(&[], 0, 3, 4, 0).unwrap(), Vec::<f32>::new());
    assert_eq!(
        resize_bilinear(&[1.0; 6], 2, 3, 0, 5).unwrap(),
        Vec::<f32>::new()
    );
}

/// Oracle for the half-pixel-centre resize of a linear ramp: the ramp at the clamped source
/// coordinate.
fn ramp(x: f64, y: f64) -> f64 {
    120.0 + 1.5 * x - 0.75 * y
}

fn src_coord(dst: usize, scale: f64, n: usize) -> f64 {
    ((dst as f64 + 0.5) * scale - 0.5).clamp(0.0, (n - 1) as f64)
}

#[test]
fn half_size_prediction_is_bilinearly_upsampled() {
    let (sw, sh, dw, dh) = (5usize, 3usize, 10usize, 6usize);
    let src: Vec<f32> = (0..sh)
        .flat_map(|y| (0..sw).map(move |x| ramp(x as f64, y as f64) as f32))
        .collect();
    let up = resize_bilinear(&src, sw, sh, dw, dh).unwrap();
    assert_eq!(up.len(), dw * dh);
    for y in 0..dh {
        for x in 0..dw {
            let want = ramp(src_coord(x, 0.5, sw), src_coord(y, 0.5, sh));
            close(&format!("({x},{y})"), f64::from(up[y * dw + x]), want, 1e-4);
        }
    }
    // Scored against a GT equal to the upsampled ramp plus 0.5 m: every pixel at 0.5 m.
    let gt: Vec<f32> = up.iter().map(|v| v + 0.5).collect();
    let m = image_metrics(&up, &gt, &RANGE).unwrap();
    assert_eq!(m.valid_pixels, dw * dh);
    close("mae", m.mae_m, 0.5, 1e-4);
    close("< 0.6", m.within_0_6m, 1.0, 0.0);
    close("< 3 int", m.within_3_interval, 1.0, 0.0);
}

#[test]
fn downsampling_and_nan_neighbours() {
    // 4x2 -> 2x1: each output averages a 2x2 block (source coordinates 0.5 and 2.5).
    let src = [1.0f32, 3.0, 5.0, 7.0, 11.0, 13.0, 15.0, 17.0];
    let out = resize_bilinear(&src, 4, 2, 2, 1).unwrap();
    close("left", f64::from(out[0]), 7.0, 1e-6);
    close("right", f64::from(out[1]), 11.0, 1e-6);
    // A NaN source pixel poisons only the outputs whose taps touch it.
    let src = [1.0f32, 2.0, f32::NAN, 4.0];
    let out = resize_bilinear(&src, 4, 1, 8, 1).unwrap();
    assert!(out[0].is_finite() && out[1].is_finite() && out[2].is_finite());
    // Source coordinates 1.25 .. 2.75 (outputs 3..=6) have a tap on column 2.
    assert!(out[3..7].iter().all(|v| v.is_nan()), "{out:?}");
    assert!(out[7].is_finite());
}
