//! Fuzz the PFM decoder: any bytes give a map whose data is exactly `width x height` or a
//! typed error, never a panic or an allocation the header alone asked for.
#![no_main]

use adr_mvs_host_sim::pfm;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(map) = pfm::decode(data, Path::new("fuzz.pfm")) {
        assert_eq!(map.data.len(), map.width * map.height);
    }
});
