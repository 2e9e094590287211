//! Replays the host readers' fuzz inputs (`host-sim/tests/fuzz-regressions/<target>/`, crashes
//! once found and hand-made hostile files) and the fuzz targets' seeds (`fuzz/seeds/<target>/`)
//! through the same checks as the targets in `fuzz/`: nothing panics, what parses is
//! consistent, and each seed (a file `adr-mvs synth` wrote) still parses.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_host_sim::camera::{parse_whu_camera, whu_to_host};
use adr_mvs_host_sim::dataset::{
    decode_depth_png, decode_image, decode_normal_png, parse_index_file, parse_pair_file,
};
use adr_mvs_host_sim::pfm;
use std::path::{Path, PathBuf};

/// Every file in `dir` but READMEs.
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file() && p.extension().is_none_or(|e| e != "md"))
        .collect();
    out.sort();
    out
}

/// The regression inputs and the seeds of one target; asserts both folders hold files (an
/// empty folder would let the test pass with nothing checked).
fn inputs(regressions: &str, seeds: &str) -> (Vec<Vec<u8>>, Vec<Vec<u8>>) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let read = |dir: PathBuf| -> Vec<Vec<u8>> {
        let f = files(&dir);
        assert!(!f.is_empty(), "no inputs in {}", dir.display());
        f.iter().map(|p| std::fs::read(p).unwrap()).collect()
    };
    (
        read(root.join("tests/fuzz-regressions").join(regressions)),
        read(root.join("../fuzz/seeds").join(seeds)),
    )
}

fn camera(bytes: &[u8]) -> bool {
    let text = String::from_utf8_lossy(bytes);
    match parse_whu_camera(&text, Path::new("fuzz.txt")) {
        Ok(cam) => {
            assert!(cam.d_min < cam.d_max && cam.interval > 0.0);
            whu_to_host(&cam, Path::new("fuzz.txt")).is_ok()
        }
        Err(_) => false,
    }
}

#[test]
fn camera_inputs() {
    let (hostile, seeds) = inputs("camera", "camera");
    for b in &hostile {
        assert!(
            !camera(b),
            "a hostile camera parsed: {:?}",
            String::from_utf8_lossy(b)
        );
    }
    for b in &seeds {
        assert!(camera(b), "a seed camera failed");
    }
}

fn lists(bytes: &[u8]) -> (bool, bool) {
    let text = String::from_utf8_lossy(bytes);
    let pairs = parse_pair_file(&text, Path::new("pair.txt"));
    if let Ok(entries) = &pairs {
        for e in entries {
            assert!(!e.sources.contains(&e.reference));
        }
    }
    let index = parse_index_file(&text, Path::new("index.txt"));
    (pairs.is_ok(), index.is_ok())
}

#[test]
fn pair_and_index_inputs() {
    let (hostile, seeds) = inputs("lists", "pair");
    for b in &hostile {
        assert!(!lists(b).0, "a hostile pair list parsed");
    }
    // The seeds are one pair.txt and one index.txt: each parses as what it is.
    let parsed: Vec<(bool, bool)> = seeds.iter().map(|b| lists(b)).collect();
    assert!(parsed.iter().any(|p| p.0) && parsed.iter().all(|p| p.1));
}

fn pfm_ok(bytes: &[u8]) -> bool {
    match pfm::decode(bytes, Path::new("fuzz.pfm")) {
        Ok(map) => {
            assert_eq!(map.data.len(), map.width * map.height);
            true
        }
        Err(_) => false,
    }
}

#[test]
fn pfm_inputs() {
    let (hostile, seeds) = inputs("pfm", "pfm");
    assert!(hostile.iter().all(|b| !pfm_ok(b)));
    assert!(seeds.iter().all(|b| pfm_ok(b)));
}

/// Which of the three PNG readers accept `bytes`.
fn png_ok(bytes: &[u8]) -> [bool; 3] {
    let path = Path::new("fuzz.png");
    let image = decode_image(bytes, path).map(|i| assert_eq!(i.data.len(), 3 * i.width * i.height));
    let depth = decode_depth_png(bytes, path).map(|d| assert_eq!(d.data.len(), d.width * d.height));
    let normal =
        decode_normal_png(bytes, path).map(|n| assert_eq!(n.data.len(), n.width * n.height));
    [image.is_ok(), depth.is_ok(), normal.is_ok()]
}

#[test]
fn png_inputs() {
    let (hostile, seeds) = inputs("png", "png");
    for b in &hostile {
        assert_eq!(png_ok(b), [false; 3]);
    }
    // depth.png, image.png, normal.png (sorted): each read by its own reader only.
    let got: Vec<[bool; 3]> = seeds.iter().map(|b| png_ok(b)).collect();
    assert_eq!(
        got,
        vec![
            [false, true, false],
            [true, false, false],
            [false, false, true]
        ]
    );
}
