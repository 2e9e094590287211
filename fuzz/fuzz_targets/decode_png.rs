//! Fuzz the PNG readers (image, GT depth, mono normal) on bytes in memory: a decoded map has
//! exactly `width x height` pixels, anything else is a typed error; headers claiming more
//! than the pixel limit are refused before any allocation (the limit is lowered here so the
//! fuzzer does not spend its time decoding legal but huge images).
#![no_main]

use adr_mvs_host_sim::dataset::{decode_depth_png, decode_image, decode_normal_png};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    static LIMIT: std::sync::Once = std::sync::Once::new();
    LIMIT.call_once(|| std::env::set_var("ADR_MVS_MAX_PIXELS", "1048576"));
    let path = Path::new("fuzz.png");
    if let Ok(img) = decode_image(data, path) {
        assert_eq!(img.data.len(), 3 * img.width * img.height);
    }
    if let Ok(d) = decode_depth_png(data, path) {
        assert_eq!(d.data.len(), d.width * d.height);
    }
    if let Ok(n) = decode_normal_png(data, path) {
        assert_eq!(n.data.len(), n.width * n.height);
    }
});
