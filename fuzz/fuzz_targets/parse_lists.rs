//! Fuzz the `pair.txt` and `index.txt` readers: any text gives entries or a typed error, and
//! parsed entries never list a reference among its own sources.
#![no_main]

use adr_mvs_host_sim::dataset::{parse_index_file, parse_pair_file};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(entries) = parse_pair_file(&text, Path::new("pair.txt")) {
        assert!(!entries.is_empty());
        for e in &entries {
            assert!(!e.sources.contains(&e.reference));
        }
    }
    if let Ok(sets) = parse_index_file(&text, Path::new("index.txt")) {
        assert!(!sets.is_empty());
    }
});
