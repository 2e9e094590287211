//! Helpers shared by the `quantize --data` integration tests.
#![allow(dead_code, clippy::unwrap_used)]

use adr_mvs_host_sim::synth::{write_dataset, SynthConfig};
use std::path::PathBuf;

/// The repository's `models/`.
pub fn models() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models")
}

/// A fresh 96 x 64 synthetic scene under the temp dir with one reference view (the middle
/// one), named after `name` and the process.
pub fn dataset(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("adr-quantize-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = SynthConfig {
        scenes: 1,
        width: 96,
        height: 64,
        ..SynthConfig::test_preset()
    };
    write_dataset(&cfg, &dir, |_| {}).unwrap();
    std::fs::write(dir.join("pair.txt"), "1\n1\n2 0 2\n").unwrap();
    dir
}
