//! Fuzz the WHU camera reader: any text must give a camera or a typed error, never a panic;
//! a camera that parses converts to the kernel convention or is refused, also without one.
#![no_main]

use adr_mvs_host_sim::camera::{parse_whu_camera, whu_to_host};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(cam) = parse_whu_camera(&text, Path::new("fuzz.txt")) {
        assert!(cam.d_min < cam.d_max && cam.interval > 0.0);
        let _ = whu_to_host(&cam, Path::new("fuzz.txt"));
    }
});
