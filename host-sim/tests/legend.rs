//! Picture legends (`legend`): titles, colour bars, tick labels and the scales behind them.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_host_sim::legend::{
    draw_text, text_width, with_legend, Legend, Scale, BAR_STRIP_PX, TITLE_PX,
};
use adr_mvs_host_sim::pictures::{
    percentile_range, pixel, scaled_picture, viridis, RgbImage, INVALID,
};

fn blank(width: usize, height: usize, c: [u8; 3]) -> RgbImage {
    RgbImage {
        width,
        height,
        data: c.repeat(width * height),
    }
}

#[test]
fn scales_map_both_ways_and_clamp() {
    for s in [Scale::Linear, Scale::Log] {
        for t in [0.0, 0.25, 0.5, 1.0] {
            let v = s.value(t, 0.1, 10.0);
            assert!((s.position(v, 0.1, 10.0) - t).abs() < 1e-12, "{s:?} {t}");
        }
        assert_eq!(s.position(100.0, 0.1, 10.0), 1.0);
        assert!(s.position(f64::NAN, 0.1, 10.0).is_nan());
    }
    // A decade per third of the bar on a log scale of three decades.
    assert!((Scale::Log.position(0.1, 0.01, 10.0) - 1.0 / 3.0).abs() < 1e-12);
    assert!((Scale::Log.value(0.5, 0.01, 1.0) - 0.1).abs() < 1e-12);
}

#[test]
fn a_legend_keeps_the_picture_and_draws_title_bar_ticks_and_the_invalid_swatch() {
    let grey = [128, 128, 128];
    let pic = blank(500, 40, grey);
    let legend = Legend {
        title: "depth, test - s/1/000000".into(),
        unit: "m",
        lo: 10.0,
        hi: 60.0,
        scale: Scale::Linear,
    };
    let out = with_legend(&pic, &legend);
    assert_eq!((out.width, out.height), (500, TITLE_PX + 40 + BAR_STRIP_PX));
    for y in 0..40 {
        for x in 0..500 {
            assert_eq!(pixel(&out, x, TITLE_PX + y), Some(grey));
        }
    }
    // The title is ink on paper.
    let title_ink = (0..TITLE_PX)
        .flat_map(|y| (0..500).map(move |x| (x, y)))
        .filter(|&(x, y)| pixel(&out, x, y) == Some([0, 0, 0]))
        .count();
    assert!(title_ink > 50, "{title_ink}");
    // The bar runs viridis from its left end to its right end, then the black swatch.
    let bar_y = TITLE_PX + 40 + 8;
    assert_eq!(pixel(&out, 6, bar_y), Some(viridis(0.0)));
    let mut x = 6;
    while pixel(&out, x + 1, bar_y) != Some([255, 255, 255]) {
        x += 1;
    }
    assert_eq!(pixel(&out, x, bar_y), Some(viridis(1.0)));
    assert!((x..out.width).any(|sx| pixel(&out, sx, bar_y) == Some(INVALID)));
}

#[test]
fn a_small_picture_gets_a_legend_wide_enough_for_its_labels_and_title() {
    let pic = blank(10, 5, [1, 2, 3]);
    let legend = Legend {
        title: "a long title for a small picture".into(),
        unit: "",
        lo: 0.0,
        hi: 1.0,
        scale: Scale::Linear,
    };
    let out = with_legend(&pic, &legend);
    assert!(out.width >= text_width(&legend.title));
    assert_eq!(pixel(&out, 0, TITLE_PX), Some([1, 2, 3]));
    // Paper right of the picture.
    assert_eq!(pixel(&out, 10, TITLE_PX), Some([255, 255, 255]));
}

#[test]
fn text_is_the_bitmap_font_at_twice_its_size() {
    let mut img = blank(40, 20, [255, 255, 255]);
    draw_text(&mut img, 0, 0, "|", [0, 0, 0]);
    // font8x8's '|' is a vertical bar in columns 3 and 4 of the 8 x 8 cell: pixels 6..10.
    let ink: Vec<usize> = (0..16)
        .filter(|&x| pixel(&img, x, 4) == Some([0, 0, 0]))
        .collect();
    assert_eq!(ink, vec![6, 7, 8, 9]);
    // Past the edge is cut, not a panic; non-ASCII draws as '?'.
    draw_text(&mut img, 35, 15, "wide text", [0, 0, 0]);
    let mut q = blank(16, 16, [255, 255, 255]);
    let mut e = blank(16, 16, [255, 255, 255]);
    draw_text(&mut q, 0, 0, "?", [0, 0, 0]);
    draw_text(&mut e, 0, 0, "é", [0, 0, 0]);
    assert_eq!(q.data, e.data);
}

#[test]
fn percentile_ranges_ignore_invalid_pixels_and_log_pictures_blacken_non_positive_values() {
    let mut v: Vec<f32> = (1..=100).map(|i| i as f32).collect();
    v.extend([0.0, -1.0, f32::NAN, f32::INFINITY]);
    assert_eq!(percentile_range(&v, (1.0, 99.0)), Some((1.0, 99.0)));
    assert_eq!(percentile_range(&[5.0, 5.0], (1.0, 99.0)), None);
    assert_eq!(percentile_range(&[0.0, f32::NAN], (1.0, 99.0)), None);
    let pic = scaled_picture(&[0.01, 0.1, 1.0, 0.0], 4, 1, (0.01, 1.0), Scale::Log).unwrap();
    assert_eq!(pixel(&pic, 0, 0), Some(viridis(0.0)));
    assert_eq!(pixel(&pic, 1, 0), Some(viridis(0.5)));
    assert_eq!(pixel(&pic, 2, 0), Some(viridis(1.0)));
    assert_eq!(pixel(&pic, 3, 0), Some(INVALID));
    assert!(scaled_picture(&[1.0], 2, 1, (0.0, 1.0), Scale::Linear).is_err());
}
