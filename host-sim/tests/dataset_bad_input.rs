//! Bad input gives a `SimError` naming the file (and line) and the problem; nothing panics.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::needless_range_loop
)]

use adr_mvs_host_sim::dataset::{
    load_mono_depth, load_normal_png, write_mono_depth, write_normal_png, Dataset,
};
use adr_mvs_host_sim::synth::{write_dataset, SynthConfig};
use adr_mvs_host_sim::tiling::{parallax_warnings, SceneData};
use adr_mvs_host_sim::SimError;
use std::path::{Path, PathBuf};
use support::TempDir;

mod support;

/// A fresh, valid 1-scene 2-view dataset in its own folder, removed when dropped.
fn dataset(tag: &str) -> TempDir {
    let dir = TempDir::new(tag);
    let cfg = SynthConfig {
        scenes: 1,
        views: 2,
        seed: 3,
        width: 32,
        height: 16,
        gsd: 2.4,
        ..SynthConfig::test_preset()
    };
    write_dataset(&cfg, &dir, |_| {}).unwrap();
    assert!(Dataset::open(&dir, 2).is_ok());
    dir
}

fn cam(dir: &Path, view: usize) -> PathBuf {
    dir.join(format!("Cams/scene000/{view}/000000.txt"))
}

fn write_png(path: &Path, w: u32, h: u32, color: png::ColorType, depth: png::BitDepth) {
    let bytes_per = match (color, depth) {
        (png::ColorType::Rgb, png::BitDepth::Eight) => 3,
        (png::ColorType::Rgb, png::BitDepth::Sixteen) => 6,
        (png::ColorType::Grayscale, png::BitDepth::Eight) => 1,
        (png::ColorType::Grayscale, png::BitDepth::Sixteen) => 2,
        _ => unreachable!(),
    };
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut enc = png::Encoder::new(file, w, h);
    enc.set_color(color);
    enc.set_depth(depth);
    let mut wr = enc.write_header().unwrap();
    wr.write_image_data(&vec![100u8; (w * h) as usize * bytes_per])
        .unwrap();
}

/// Opens `dir`, expects an error whose message names `file` and contains every `needle`.
fn expect_error(dir: &Path, file: &str, needles: &[&str]) -> SimError {
    let err = Dataset::open(dir, 2).expect_err("bad input must be rejected");
    let msg = err.to_string();
    assert!(msg.contains(file), "error {msg:?} does not name {file:?}");
    for n in needles {
        assert!(msg.contains(n), "error {msg:?} does not say {n:?}");
    }
    err
}

fn edit_cam(dir: &Path, f: impl Fn(&str) -> String) {
    let p = cam(dir, 1);
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, f(&text)).unwrap();
}

#[test]
fn missing_camera_file() {
    let d = dataset("nocam");
    std::fs::remove_file(cam(&d, 1)).unwrap();
    let e = expect_error(&d, "Cams/scene000/1/000000.txt", &["missing"]);
    assert!(matches!(e, SimError::Missing { .. }));
}

#[test]
fn camera_with_too_few_words() {
    let d = dataset("short");
    edit_cam(&d, |t| t.lines().take(7).collect::<Vec<_>>().join("\n"));
    let e = expect_error(
        &d,
        "1/000000.txt",
        &["numeric words", "expected at least 22"],
    );
    assert!(matches!(e, SimError::Parse { line: 7, .. }), "{e:?}");
}

#[test]
fn camera_with_a_non_numeric_word_names_its_line() {
    let d = dataset("nonnum");
    edit_cam(&d, |t| {
        let mut lines: Vec<String> = t.lines().map(str::to_string).collect();
        lines[6] = "55oo 15.5 7.5".into();
        lines.join("\n")
    });
    let e = expect_error(&d, "1/000000.txt", &["\"55oo\" is not a number"]);
    assert!(matches!(e, SimError::Parse { line: 7, .. }), "{e:?}");
}

#[test]
fn camera_with_nan() {
    let d = dataset("nan");
    edit_cam(&d, |t| {
        let mut lines: Vec<String> = t.lines().map(str::to_string).collect();
        lines[2] = "NaN 1 0 0".into();
        lines.join("\n")
    });
    let e = expect_error(&d, "1/000000.txt", &["not a finite number"]);
    assert!(matches!(e, SimError::Parse { line: 3, .. }), "{e:?}");
}

#[test]
fn camera_without_extrinsic_keyword() {
    let d = dataset("kw");
    edit_cam(&d, |t| t.replacen("extrinsic", "intrinsic", 1));
    let e = expect_error(&d, "1/000000.txt", &["\"extrinsic\""]);
    assert!(matches!(e, SimError::Parse { line: 1, .. }), "{e:?}");
}

#[test]
fn camera_with_singular_rotation() {
    let d = dataset("singular");
    edit_cam(&d, |t| {
        let mut lines: Vec<String> = t.lines().map(str::to_string).collect();
        // Row 2 equal to row 1: rank 2, not a rotation.
        let row1: Vec<String> = lines[1].split_whitespace().map(str::to_string).collect();
        let row2: Vec<String> = lines[2].split_whitespace().map(str::to_string).collect();
        lines[2] = format!("{} {} {} {}", row1[0], row1[1], row1[2], row2[3]);
        lines.join("\n")
    });
    let e = expect_error(&d, "1/000000.txt", &["not a rotation"]);
    assert!(matches!(e, SimError::Format { .. }), "{e:?}");
}

#[test]
fn camera_with_a_matrix_row_deleted_names_the_matrix() {
    // Every later number shifts by four; without the block check the location record's
    // zeros were read as an empty depth range.
    let d = dataset("row");
    edit_cam(&d, |t| {
        let mut lines: Vec<String> = t.lines().map(str::to_string).collect();
        lines.remove(3);
        lines.join("\n")
    });
    let e = expect_error(
        &d,
        "1/000000.txt",
        &["4 x 4 matrix", "12 numbers", "expected 16"],
    );
    assert!(matches!(e, SimError::Parse { line: 1, .. }), "{e:?}");
}

#[test]
fn camera_with_an_intrinsic_missing_names_the_intrinsics() {
    let d = dataset("intr");
    edit_cam(&d, |t| {
        let mut lines: Vec<String> = t.lines().map(str::to_string).collect();
        lines[6] = "55 15.5".into();
        lines.join("\n")
    });
    let e = expect_error(
        &d,
        "1/000000.txt",
        &["intrinsics", "2 numbers", "expected 3"],
    );
    assert!(matches!(e, SimError::Parse { line: 7, .. }), "{e:?}");
}

#[test]
fn camera_without_blank_lines_still_reads() {
    // The block check applies only to the blank-line layout; the same numbers on consecutive
    // lines are read word by word as before.
    let d = dataset("noblank");
    edit_cam(&d, |t| {
        t.lines()
            .filter(|l| !l.trim().is_empty())
            .collect::<Vec<_>>()
            .join("\n")
    });
    assert!(Dataset::open(&d, 2).is_ok());
}

#[test]
fn camera_with_empty_depth_range() {
    let d = dataset("range");
    edit_cam(&d, |t| {
        let mut lines: Vec<String> = t.lines().map(str::to_string).collect();
        lines[8] = "560 500 0.1".into();
        lines.join("\n")
    });
    let e = expect_error(&d, "1/000000.txt", &["depth range", "empty"]);
    assert!(matches!(e, SimError::Parse { line: 9, .. }), "{e:?}");
}

#[test]
fn image_with_wrong_bit_depth_or_colour_type() {
    let d = dataset("img16");
    let p = d.join("Images/scene000/0/000000.png");
    write_png(&p, 32, 16, png::ColorType::Rgb, png::BitDepth::Sixteen);
    let ds = Dataset::open(&d, 2).unwrap();
    let e = ds.samples[0]
        .reference
        .load_image()
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("Images/scene000/0/000000.png") && e.contains("Sixteen"),
        "{e}"
    );
    write_png(&p, 32, 16, png::ColorType::Grayscale, png::BitDepth::Eight);
    let e = ds.samples[0]
        .reference
        .load_image()
        .unwrap_err()
        .to_string();
    assert!(e.contains("Grayscale"), "{e}");
}

#[test]
fn depth_with_wrong_bit_depth() {
    let d = dataset("depth8");
    write_png(
        &d.join("Depths/scene000/0/000000.png"),
        32,
        16,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
    );
    let ds = Dataset::open(&d, 2).unwrap();
    let e = ds.samples[0]
        .reference
        .load_depth()
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("Depths/scene000/0/000000.png") && e.contains("Eight"),
        "{e}"
    );
}

#[test]
fn normal_with_wrong_colour_type() {
    let d = dataset("normal8");
    write_png(
        &d.join("MonoNormals/scene000/1/000000.png"),
        32,
        16,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
    );
    let ds = Dataset::open(&d, 2).unwrap();
    let view1 = ds.samples.iter().find(|s| s.reference.view == 1).unwrap();
    let e = view1.reference.load_mono_normal().unwrap_err().to_string();
    assert!(
        e.contains("MonoNormals/scene000/1/000000.png") && e.contains("Eight"),
        "{e}"
    );
}

#[test]
fn size_mismatches_between_image_depth_and_priors() {
    let d = dataset("size");
    write_png(
        &d.join("Depths/scene000/0/000000.png"),
        31,
        16,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
    );
    write_png(
        &d.join("MonoNormals/scene000/0/000000.png"),
        32,
        15,
        png::ColorType::Rgb,
        png::BitDepth::Sixteen,
    );
    std::fs::write(
        d.join("MonoDepths/scene000/0/000000.pfm"),
        [b"Pf\n16 8\n-1\n".as_slice(), &[0u8; 16 * 8 * 4]].concat(),
    )
    .unwrap();
    let ds = Dataset::open(&d, 2).unwrap();
    let r = &ds.samples[0].reference;
    let e = r.load_depth().unwrap_err().to_string();
    assert!(
        e.contains("Depths/scene000/0/000000.png")
            && e.contains("31x16 does not match the image 32x16"),
        "{e}"
    );
    let e = r.load_mono_normal().unwrap_err().to_string();
    assert!(e.contains("32x15"), "{e}");
    let e = r.load_mono_depth().unwrap_err().to_string();
    assert!(e.contains("MonoDepths") && e.contains("16x8"), "{e}");
}

#[test]
fn truncated_or_garbled_pfm() {
    let d = dataset("pfm");
    let p = d.join("MonoDepths/scene000/0/000000.pfm");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() - 5]).unwrap();
    let e = load_mono_depth(&p).unwrap_err().to_string();
    assert!(e.contains("000000.pfm") && e.contains("data bytes"), "{e}");
    std::fs::write(&p, b"PF\n2 2\n-1\n").unwrap();
    let e = load_mono_depth(&p).unwrap_err().to_string();
    assert!(e.contains("expected `Pf` (1 channel)"), "{e}");
    std::fs::write(&p, b"Pf\n").unwrap();
    assert!(load_mono_depth(&p).is_err());
}

#[test]
fn not_a_png_at_all() {
    let d = dataset("notpng");
    std::fs::write(d.join("Images/scene000/1/000000.png"), b"hello").unwrap();
    expect_error(&d, "Images/scene000/1/000000.png", &["not a readable PNG"]);
}

#[test]
fn empty_and_missing_folders() {
    let d = dataset("empty");
    // Image folder of a view with no PNG in it.
    std::fs::remove_file(d.join("Images/scene000/0/000000.png")).unwrap();
    expect_error(&d, "Images/scene000/0", &["at least one .png"]);
    // No Images folder at all.
    std::fs::remove_dir_all(d.join("Images")).unwrap();
    let e = expect_error(&d, "Images", &["missing"]);
    assert!(matches!(e, SimError::Missing { .. }));
    // An empty root.
    let empty = d.join("nothing");
    std::fs::create_dir_all(empty.join("Images")).unwrap();
    let err = Dataset::open(&empty, 2).unwrap_err().to_string();
    assert!(
        err.contains("nothing/Images") && err.contains("at least one set"),
        "{err}"
    );
}

#[test]
fn garbled_pair_file_and_too_few_sources() {
    let d = dataset("pair");
    std::fs::write(d.join("pair.txt"), "2\n0\n1 1\n1\nx 0\n").unwrap();
    let e = expect_error(&d, "pair.txt", &["\"x\""]);
    assert!(matches!(e, SimError::Parse { line: 5, .. }), "{e:?}");
    std::fs::write(d.join("pair.txt"), "2\n0\n1 1\n").unwrap();
    let e = expect_error(&d, "pair.txt", &["ends before"]);
    assert!(matches!(e, SimError::Parse { .. }));
    std::fs::write(d.join("pair.txt"), "1\n0\n0\n").unwrap();
    expect_error(&d, "pair.txt", &["has 0 source views"]);
}

#[test]
fn missing_optional_files_are_reported_on_load() {
    let d = dataset("optional");
    std::fs::remove_file(d.join("Depths/scene000/0/000000.png")).unwrap();
    std::fs::remove_file(d.join("MonoDepths/scene000/0/000000.pfm")).unwrap();
    let ds = Dataset::open(&d, 2).unwrap();
    let r = &ds.samples[0].reference;
    assert!(r.depth.is_none() && r.mono_depth.is_none() && r.mono_normal.is_some());
    let e = r.load_depth().unwrap_err();
    assert!(matches!(e, SimError::Missing { .. }));
    assert!(
        e.to_string().contains(&format!(
            "{}",
            d.join("Depths/scene000/0/000000.png").display()
        )),
        "{e}"
    );
    let e = r.load_mono_depth().unwrap_err().to_string();
    assert!(e.contains("MonoDepths/scene000/0/000000.pfm"), "{e}");
}

#[test]
fn a_reference_among_its_own_sources_names_the_pair_file_line() {
    let d = dataset("selfsrc");
    std::fs::write(d.join("pair.txt"), "2\n0\n1 1\n1\n2 0 1\n").unwrap();
    let e = expect_error(&d, "pair.txt", &["view 1 is listed among its own sources"]);
    assert!(matches!(e, SimError::Parse { line: 5, .. }), "{e:?}");
}

/// The scene of `d`'s first sample, or its error.
fn scene_of(d: &Path) -> Result<SceneData, SimError> {
    let ds = Dataset::open(d, 2).unwrap();
    SceneData::from_sample(&ds.samples[0])
}

fn edit_prior(d: &Path, f: impl Fn(&mut Vec<f32>)) {
    let p = d.join("MonoDepths/scene000/0/000000.pfm");
    let mut m = load_mono_depth(&p).unwrap();
    f(&mut m.data);
    write_mono_depth(&p, &m).unwrap();
}

#[test]
fn a_non_finite_prior_pixel_is_refused_with_its_count_and_place() {
    let d = dataset("priorinf");
    assert!(scene_of(&d).is_ok());
    edit_prior(&d, |v| {
        v[32 + 5] = f32::INFINITY;
        v[40] = f32::NAN;
    });
    let e = scene_of(&d).unwrap_err().to_string();
    assert!(e.contains("MonoDepths/scene000/0/000000.pfm"), "{e}");
    assert!(e.contains("2 non-finite pixels of 512"), "{e}");
    assert!(e.contains("column 5, row 1"), "{e}");
}

#[test]
fn an_absurd_prior_value_is_refused() {
    let d = dataset("prior3e38");
    edit_prior(&d, |v| v[7] = 3e38);
    let e = scene_of(&d).unwrap_err().to_string();
    assert!(e.contains("000000.pfm") && e.contains("spans"), "{e}");
}

#[test]
fn non_unit_normals_are_normalised_and_counted() {
    let d = dataset("normals");
    let p = d.join("MonoNormals/scene000/0/000000.png");
    let mut n = load_normal_png(&p).unwrap();
    for px in n.data.iter_mut().take(10) {
        *px = [1.0, 1.0, 1.0];
    }
    write_normal_png(&p, &n).unwrap();
    let scene = scene_of(&d).unwrap();
    assert_eq!(scene.normals_normalised, 10);
    let plane = scene.width * scene.height;
    for i in 0..plane {
        let len = (0..3)
            .map(|c| scene.mono_normal[c * plane + i].powi(2))
            .sum::<f32>()
            .sqrt();
        assert!((len - 1.0).abs() < 2e-2, "pixel {i}: |n| = {len}");
    }
    let s = 1.0 / 3f32.sqrt();
    assert!((scene.mono_normal[0] - s).abs() < 1e-4);
}

#[test]
fn a_symlink_loop_is_named_as_such_not_missing() {
    let d = dataset("loop");
    let c = cam(&d, 1);
    std::fs::remove_file(&c).unwrap();
    let other = c.with_extension("loop");
    std::os::unix::fs::symlink(&other, &c).unwrap();
    std::os::unix::fs::symlink(&c, &other).unwrap();
    let e = Dataset::open(&d, 2).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, SimError::Io { .. }), "{e:?}");
    assert!(msg.contains("1/000000.txt"), "{msg}");
    assert!(!msg.contains("missing"), "{msg}");
    // A dangling link to an optional prior is an error too, not a prior that is not there.
    let d = dataset("dangling");
    let prior = d.join("MonoDepths/scene000/0/000000.pfm");
    std::fs::remove_file(&prior).unwrap();
    std::os::unix::fs::symlink(d.join("nowhere.pfm"), &prior).unwrap();
    let e = Dataset::open(&d, 2).unwrap_err();
    assert!(
        e.to_string().contains("MonoDepths/scene000/0/000000.pfm"),
        "{e}"
    );
}

#[test]
fn a_folder_name_that_is_not_utf8_is_named() {
    use std::os::unix::ffi::OsStrExt;
    let d = dataset("utf8");
    let bad = std::ffi::OsStr::from_bytes(b"scene\xff");
    std::fs::rename(d.join("Images/scene000"), d.join("Images").join(bad)).unwrap();
    std::fs::remove_file(d.join("index.txt")).ok();
    let e = Dataset::open(&d, 2).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, SimError::Format { .. }), "{e:?}");
    assert!(msg.contains("not valid UTF-8"), "{msg}");
}

/// Sets view 0's camera range line to `line`.
fn set_range(d: &Path, line: &str) {
    let p = cam(d, 0);
    let text = std::fs::read_to_string(&p).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    lines[8] = line.into();
    std::fs::write(&p, lines.join("\n")).unwrap();
}

#[test]
fn an_absurd_depth_range_is_refused_and_one_the_cameras_cannot_resolve_is_warned() {
    let d = dataset("range1e30");
    let ds = Dataset::open(&d, 2).unwrap();
    assert!(parallax_warnings(&ds.samples[0]).is_empty());
    set_range(&d, "500 1e30 0.1");
    let e = scene_of(&d).unwrap_err().to_string();
    assert!(
        e.contains("Cams/scene000/0/000000.txt") && e.contains("1e7"),
        "{e}"
    );
    // Far beyond any parallax the baselines give.
    set_range(&d, "900000 950000 0.1");
    let ds = Dataset::open(&d, 2).unwrap();
    let w = parallax_warnings(&ds.samples[0]);
    assert_eq!(w.len(), 1, "{w:?}");
    assert!(w[0].contains("cannot be resolved"), "{w:?}");
    // So near that every source is shifted past the image.
    set_range(&d, "0.01 0.02 0.001");
    let ds = Dataset::open(&d, 2).unwrap();
    let w = parallax_warnings(&ds.samples[0]);
    assert!(w.iter().any(|m| m.contains("cannot overlap")), "{w:?}");

    // A small synthetic view whose sources fly a few metres higher or lower: height
    // differences along the optical axis make no parallax, so nothing is warned (the 3D
    // distance between the centres once gave "at least 184 px ... cannot overlap" here).
    let small = d.with_file_name(format!(
        "{}-small",
        d.file_name().unwrap().to_string_lossy()
    ));
    let cfg = SynthConfig {
        scenes: 1,
        width: 64,
        height: 32,
        seed: 5,
        ..SynthConfig::test_preset()
    };
    write_dataset(&cfg, &small, |_| {}).unwrap();
    let ds = Dataset::open(&small, 3).unwrap();
    for sample in &ds.samples {
        let w = parallax_warnings(sample);
        assert!(w.is_empty(), "{w:?}");
    }
    let _ = std::fs::remove_dir_all(&small);
}
