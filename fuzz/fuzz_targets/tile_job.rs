//! Fuzz the tile job's validation and footprint geometry (`Scene::validate`,
//! `source_windows`) with fuzzed camera, range, mono-range, tile and limit numbers: any of
//! them gives windows inside the images and within the limits, or a typed error.
#![no_main]

mod common;

use adr_mvs_kernel::net::tiled::source_windows;
use common::{Numbers, H, W};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut n = Numbers(data);
    let Some(data) = common::scene(&mut n) else {
        return;
    };
    let Some((tile, limits)) = common::tile(&mut n) else {
        return;
    };
    let scene = data.scene();
    let _ = scene.validate();
    if let Ok(w) = source_windows(&scene, &tile, &limits) {
        assert_eq!(w.reference, tile.full_res_window());
        assert_eq!(w.count, data.views - 1);
        for r in w.sources.iter().take(w.count).flatten() {
            assert!(r.x0 + r.w <= W && r.y0 + r.h <= H, "{r:?}");
            assert!(
                r.w <= limits.source.max_w && r.h <= limits.source.max_h,
                "{r:?}"
            );
        }
    }
});
