//! Same seed -> same bytes; another seed -> other bytes.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::needless_range_loop
)]

use adr_mvs_host_sim::synth::{write_dataset, SynthConfig};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn files(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(root).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

fn config(seed: u64) -> SynthConfig {
    SynthConfig {
        scenes: 2,
        views: 3,
        seed,
        width: 96,
        height: 48,
        gsd: 0.8,
        ..SynthConfig::test_preset()
    }
}

#[test]
fn same_seed_gives_same_bytes() {
    let base = std::env::temp_dir().join(format!("adr-mvs-det-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let (a, b, c) = (base.join("a"), base.join("b"), base.join("c"));
    write_dataset(&config(5), &a, |_| {}).unwrap();
    write_dataset(&config(5), &b, |_| {}).unwrap();
    write_dataset(&config(6), &c, |_| {}).unwrap();
    let (fa, fb, fc) = (files(&a), files(&b), files(&c));
    // index, pair, and per view: image, cam, depth, mono depth, mono normal.
    assert_eq!(fa.len(), 2 + 2 * 3 * 5);
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
    for (k, v) in &fa {
        assert!(
            fb[k] == *v,
            "{} differs between two runs with the same seed",
            k.display()
        );
    }
    let differing = fa.iter().filter(|(k, v)| fc.get(*k) != Some(v)).count();
    assert!(
        differing >= 2 * 3 * 4,
        "another seed changed only {differing} files"
    );
    std::fs::remove_dir_all(&base).unwrap();
}
