//! `tests/golden/manifest.json` against the files beside it: every set the golden tests need
//! is listed, every listed file is present with the recorded sha256, every case file on disk
//! belongs to a listed set, and the trained set's weights are the committed model's. A golden
//! file edited by hand, or regenerated without its manifest, fails here before any numeric
//! test runs on it.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_tests::golden::{
    golden_dir, manifest, sha256_hex, ALL_CASES, REQUIRED_STEMS, TRAINED_STEM,
};

#[test]
fn every_listed_file_is_present_with_its_recorded_sha256() {
    let sets = manifest();
    let mut checked = 0;
    for set in &sets {
        for f in &set.files {
            let path = golden_dir().join(&f.file);
            let bytes = std::fs::read(&path)
                .unwrap_or_else(|e| panic!("{} ({} of {}): {e}", path.display(), f.case, set.stem));
            assert_eq!(
                sha256_hex(&bytes),
                f.sha256,
                "{}: sha256 differs from manifest.json (regenerate with make_goldens)",
                f.file
            );
            checked += 1;
        }
    }
    // Each set: its weights and one file per case.
    assert!(
        checked >= REQUIRED_STEMS.len() * (1 + ALL_CASES.len()),
        "{checked} files checked"
    );
}

#[test]
fn every_required_set_is_listed_with_every_case() {
    let sets = manifest();
    for stem in REQUIRED_STEMS {
        let set = sets
            .iter()
            .find(|s| s.stem == stem)
            .unwrap_or_else(|| panic!("manifest.json lists no set {stem}"));
        assert_eq!(set.files[0].file, format!("{stem}.safetensors"));
        for case in ALL_CASES {
            let f = set
                .files
                .iter()
                .find(|f| f.case == case)
                .unwrap_or_else(|| panic!("set {stem}: no case {case}"));
            assert_eq!(f.file, format!("{stem}-{case}.safetensors"));
        }
    }
}

#[test]
fn every_golden_file_on_disk_belongs_to_a_listed_set() {
    let sets = manifest();
    let listed: Vec<&str> = sets
        .iter()
        .flat_map(|s| s.files.iter().map(|f| f.file.as_str()))
        .collect();
    let mut found = 0;
    for entry in std::fs::read_dir(golden_dir()).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        if name.ends_with(".safetensors") {
            assert!(
                listed.contains(&name.as_str()),
                "{name} is not in manifest.json"
            );
            found += 1;
        }
    }
    assert_eq!(found, listed.len(), "files on disk against files listed");
}

#[test]
fn the_trained_set_holds_the_committed_model() {
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("models")
        .join(format!("{TRAINED_STEM}.safetensors"));
    let committed = sha256_hex(&std::fs::read(&model).unwrap());
    let sets = manifest();
    let set = sets.iter().find(|s| s.stem == TRAINED_STEM).unwrap();
    assert_eq!(
        set.files[0].sha256, committed,
        "tests/golden/{TRAINED_STEM}.safetensors is not models/{TRAINED_STEM}.safetensors: \
         rerun make_goldens --weights ../models/{TRAINED_STEM}.safetensors"
    );
}
