//! The per-layer statistics of `quantize check --data` (`layer_check`): the sums, the fold over
//! tiles and the pointer at the largest step, on hand-made values.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_quantize::layer_check::{LayerCheck, TileTap};

#[test]
fn a_tile_comparison_sums_finite_pairs_and_counts_the_rest() {
    let r = [1.0, -2.0, 2.0, f32::NAN, f32::INFINITY, 0.5];
    let q = [1.0, -2.5, 2.0, f32::NAN, 3.0, 0.5];
    let t = TileTap::compare(&r, &q);
    // NaN in both is skipped; finite in one run only counts as non-finite.
    assert_eq!(t.elems, 4);
    assert_eq!(t.non_finite, 1);
    assert!((t.signal - (1.0 + 4.0 + 4.0 + 0.25)).abs() < 1e-12);
    assert!((t.noise - 0.25).abs() < 1e-12);
    assert!((t.max_abs - 0.5).abs() < 1e-12);
    assert!((t.rel_l2() - (0.25f64 / 9.25).sqrt()).abs() < 1e-12);
    // A length that differs counts its extra elements.
    assert_eq!(TileTap::compare(&[1.0, 2.0], &[1.0]).non_finite, 1);
    // Equal buffers: no error; noise on a zero signal: infinite error.
    assert_eq!(TileTap::compare(&r, &r).rel_l2(), 0.0);
    assert!(TileTap::compare(&[0.0], &[1.0]).rel_l2().is_infinite());
}

#[test]
fn tiles_fold_into_means_worsts_and_pooled_snr_in_first_seen_order() {
    let tap = |signal: f64, noise: f64, max_abs: f64| TileTap {
        elems: 10,
        non_finite: 0,
        signal,
        noise,
        max_abs,
    };
    let tiles = vec![
        vec![("a", tap(100.0, 1.0, 0.1)), ("b", tap(100.0, 4.0, 0.3))],
        vec![("a", tap(100.0, 0.0, 0.0)), ("b", tap(100.0, 64.0, 0.9))],
    ];
    let c = LayerCheck::from_tiles(&tiles);
    assert_eq!(c.tiles, 2);
    let names: Vec<&str> = c.layers.iter().map(|l| l.name).collect();
    assert_eq!(names, ["a", "b"]);
    let (a, b) = (&c.layers[0], &c.layers[1]);
    assert_eq!((a.tiles, a.elems), (2, 20));
    // rel L2 per tile: a 0.1 and 0; b 0.2 and 0.8.
    assert!((a.mean_rel_l2 - 0.05).abs() < 1e-12);
    assert!((a.worst_rel_l2 - 0.1).abs() < 1e-12);
    assert!((b.mean_rel_l2 - 0.5).abs() < 1e-12);
    assert!((b.worst_rel_l2 - 0.8).abs() < 1e-12);
    assert!((b.max_abs - 0.9).abs() < 1e-12);
    // SNR of the pooled sums: 10 log10(200 / 68); the worst tile's 10 log10(100 / 64).
    assert!((b.snr_db - 10.0 * (200.0f64 / 68.0).log10()).abs() < 1e-9);
    assert!((b.worst_snr_db - 10.0 * (100.0f64 / 64.0).log10()).abs() < 1e-9);
    // The error grows most at b.
    assert_eq!(c.largest_step(), Some(1));
    let text = c.render();
    assert!(
        text.lines().nth(2).unwrap().ends_with("<- largest step"),
        "{text}"
    );
    let j = c.to_json();
    assert_eq!(j["largest_step"], "b");
    assert_eq!(j["layers"][0]["name"], "a");

    // No error anywhere: no step, and the SNR is "exact" (null in JSON).
    let exact = LayerCheck::from_tiles(&[vec![("a", tap(1.0, 0.0, 0.0))]]);
    assert_eq!(exact.largest_step(), None);
    assert!(exact.render().contains("exact"));
    assert!(exact.to_json()["layers"][0]["snr_db"].is_null());
}
