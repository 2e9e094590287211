//! Replays every input under `tests/fuzz-regressions/` (crashes the fuzzer once found, kept so
//! they stay fixed) through the same checks as the `parse_blob` fuzz target: parse, and parse
//! again with the CRC recomputed; a blob that parses must be walkable. Only "no panic" and
//! view consistency are asserted. Also keeps the fuzz seed (`fuzz/seeds/valid.blob`) current.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::blob::{write_checksum, Blob};
use adr_mvs_tests::{sample_blob, walk_blob, AlignedBuf};
use std::path::Path;

fn replay(bytes: &[u8]) {
    let mut buf = AlignedBuf::new(bytes);
    if let Ok(blob) = Blob::parse(buf.bytes()) {
        walk_blob(&blob);
    }
    if write_checksum(buf.bytes_mut()).is_ok() {
        if let Ok(blob) = Blob::parse(buf.bytes()) {
            walk_blob(&blob);
        }
    }
}

#[test]
fn replay_fuzz_regressions() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz-regressions");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_file() && path.extension().is_none_or(|e| e != "md") {
            replay(&std::fs::read(&path).unwrap());
            n += 1;
        }
    }
    eprintln!("replayed {n} fuzz regression inputs");
    // The folder holds at least one committed input: zero means the files were lost or the
    // filter above skips them, and the test would pass with nothing checked.
    assert!(
        n > 0,
        "no fuzz regression inputs found in {} (only README.md?)",
        dir.display()
    );
}

/// The committed fuzz seed is the sample blob, byte for byte, and parses. Set
/// `ADR_MVS_WRITE_SEED=1` to regenerate it after a format change.
#[test]
fn fuzz_seed_is_current() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/seeds/valid.blob");
    let want = sample_blob(1);
    if std::env::var_os("ADR_MVS_WRITE_SEED").is_some() {
        std::fs::write(&path, &want).unwrap();
    }
    let got = std::fs::read(&path).expect("fuzz/seeds/valid.blob (ADR_MVS_WRITE_SEED=1)");
    assert_eq!(
        got, want,
        "fuzz seed is stale: rerun with ADR_MVS_WRITE_SEED=1"
    );
    let buf = AlignedBuf::new(&got);
    walk_blob(&Blob::parse(buf.bytes()).unwrap());
}

/// `include_blob!` gives a 16-aligned `&'static [u8]` that parses in place.
#[test]
fn include_blob_is_aligned_and_parses() {
    static SEED: &[u8] = adr_mvs_kernel::include_blob!("../../fuzz/seeds/valid.blob");
    assert_eq!(SEED.as_ptr() as usize % 16, 0);
    let blob = Blob::parse(SEED).unwrap();
    assert_eq!(blob.len(), 7);
    walk_blob(&blob);
}
