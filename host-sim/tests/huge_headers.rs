//! Files whose headers claim absurd sizes are typed errors naming the file and the limit, and
//! nothing is allocated for them: a ~100-byte PNG claiming 60000 x 60000 (RGB) or
//! 200000 x 100000 (16-bit depth), read directly, by `eval`, by the dataset scan, by
//! `adr-mvs run` and `adr-mvs baseline --kind sweep` (the binary, whose exit must be the error
//! code, not an abort), with what each keeps.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod support;

use adr_mvs_host_sim::cli::eval::evaluate;
use adr_mvs_host_sim::dataset::{
    load_depth_png, load_image, png_size, WhuLayout, DEFAULT_MAX_PIXELS, MAX_PIXELS_ENV,
};
use adr_mvs_host_sim::synth::{write_dataset, SynthConfig};
// PNG chunks use the blob checksum's CRC (CRC-32/ISO-HDLC).
use adr_mvs_kernel::blob::crc32;
use std::path::Path;
use support::{adr_mvs, run_cli_args, run_json_summary, written_views, TempDir};

fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    let mut out = (data.len() as u32).to_be_bytes().to_vec();
    let mut body = kind.to_vec();
    body.extend_from_slice(data);
    out.extend_from_slice(&body);
    out.extend_from_slice(&crc32(&body).to_be_bytes());
    out
}

/// A valid PNG signature and IHDR claiming `width x height` (colour type `color`, bit depth
/// `depth`), a few bytes of IDAT and IEND: about 60 bytes in all.
fn lying_png(path: &Path, width: u32, height: u32, color: u8, depth: u8) {
    let mut ihdr = width.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[depth, color, 0, 0, 0]);
    let mut bytes = b"\x89PNG\r\n\x1a\n".to_vec();
    bytes.extend(chunk(b"IHDR", &ihdr));
    bytes.extend(chunk(
        b"IDAT",
        &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
    ));
    bytes.extend(chunk(b"IEND", &[]));
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).unwrap();
    }
    std::fs::write(path, bytes).unwrap();
}

fn assert_limit_error(err: impl std::fmt::Display, path: &Path) {
    let text = err.to_string();
    assert!(text.contains(&path.display().to_string()), "{text}");
    assert!(text.contains("above the limit"), "{text}");
    assert!(text.contains(MAX_PIXELS_ENV), "{text}");
}

#[test]
fn lying_headers_are_refused_before_any_allocation() {
    let dir = TempDir::new("direct");
    let rgb = dir.0.join("rgb.png");
    lying_png(&rgb, 60_000, 60_000, 2, 8);
    assert!(std::fs::metadata(&rgb).unwrap().len() < 128);
    assert_limit_error(png_size(&rgb).unwrap_err(), &rgb);
    assert_limit_error(load_image(&rgb).unwrap_err(), &rgb);
    let gt = dir.0.join("gt.png");
    lying_png(&gt, 200_000, 100_000, 0, 16);
    assert_limit_error(load_depth_png(&gt).unwrap_err(), &gt);
    // At the limit itself the header is accepted (and the truncated data is the error).
    let side = (DEFAULT_MAX_PIXELS as f64).sqrt() as u32;
    let at_limit = dir.0.join("at-limit.png");
    lying_png(&at_limit, side, side, 0, 16);
    assert_eq!(png_size(&at_limit).unwrap(), (side as usize, side as usize));
    let err = load_depth_png(&at_limit).unwrap_err().to_string();
    assert!(!err.contains("above the limit"), "{err}");
}

#[test]
fn eval_and_run_name_the_lying_file_and_exit_with_an_error() {
    let dir = TempDir::new("cli");
    let data = dir.0.join("data");
    let cfg = SynthConfig {
        scenes: 1,
        width: 64,
        height: 32,
        ..SynthConfig::test_preset()
    };
    write_dataset(&cfg, &data, |_| {}).unwrap();
    let layout = WhuLayout::new(&data);

    // eval: a GT depth map that claims 200000 x 100000.
    let gt = layout.depth("scene000", 1, "000000");
    let good_gt = std::fs::read(&gt).unwrap();
    lying_png(&gt, 200_000, 100_000, 0, 16);
    let pred = dir.0.join("pred");
    for view in 0..3 {
        let p = pred.join(format!("Depths/scene000/{view}/000000.pfm"));
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        adr_mvs_host_sim::pfm::write(
            &p,
            &adr_mvs_host_sim::dataset::DepthMap {
                width: 64,
                height: 32,
                data: vec![550.0; 64 * 32],
            },
        )
        .unwrap();
    }
    let err = evaluate(&pred, &data, true).unwrap_err();
    assert_limit_error(err, &gt);
    // The binary: exit 1, the file and the limit named, no table and no JSON.
    let json = dir.0.join("eval.json");
    let mut args: Vec<std::ffi::OsString> = vec!["eval".into(), "--pred".into()];
    args.extend([pred.into(), "--gt".into(), data.clone().into()]);
    args.extend(["--json".into(), json.clone().into()]);
    let r = adr_mvs(&args, &[]);
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    assert_limit_error(&r.stderr, &gt);
    assert!(!r.stdout.contains("mean"), "{}", r.stdout);
    assert!(!json.exists());

    // run with that GT: every view is written; the view with the lying GT is left out of the
    // eval table and listed as not scored, the others are scored; exit 1.
    let out = dir.0.join("out-gt");
    let r = adr_mvs(&run_cli_args(&data, &out), &[]);
    println!("{}\n{}", r.stdout, r.stderr);
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    assert!(
        r.stderr.contains("1 written views could not be scored"),
        "{}",
        r.stderr
    );
    assert!(
        r.stdout.contains("not scored: scene000/1/000000: ")
            && r.stdout.contains("above the limit"),
        "{}",
        r.stdout
    );
    assert_eq!(
        written_views(&out),
        ["scene000/0", "scene000/1", "scene000/2"]
    );
    let text = std::fs::read_to_string(out.join("run.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["images_scored"], 2, "{text}");
    assert_eq!(v["unscored"][0]["view"], "scene000/1/000000", "{text}");
    assert!(v["failed_views"].as_array().unwrap().is_empty(), "{text}");
    std::fs::write(&gt, good_gt).unwrap();

    // run (the binary): a reference image in the second of two scenes claims 60000 x 60000;
    // the first scene is written and scored.
    let data2 = dir.0.join("data2");
    write_dataset(
        &SynthConfig {
            scenes: 2,
            ..cfg.clone()
        },
        &data2,
        |_| {},
    )
    .unwrap();
    let image = data2.join("Images/scene001/1/000000.png");
    lying_png(&image, 60_000, 60_000, 2, 8);
    let out = dir.0.join("out");
    let r = adr_mvs(&run_cli_args(&data2, &out), &[]);
    // A clean error exit, not SIGABRT (no code on Unix, 134 through a shell).
    assert_eq!(r.code, Some(1), "{:?}: {}", r.code, r.stderr);
    assert!(r.stderr.contains("3 of 6 views failed"), "{}", r.stderr);
    assert_limit_error(&r.stderr, &image);
    assert_eq!(
        written_views(&out),
        ["scene000/0", "scene000/1", "scene000/2"]
    );
    let (failed, scored) = run_json_summary(&out.join("run.json"));
    assert_eq!(
        failed,
        [
            "scene001/0/000000",
            "scene001/1/000000",
            "scene001/2/000000"
        ]
    );
    assert_eq!(scored, 3);

    // baseline --kind sweep: an image claiming 100000 x 100000 is refused when the dataset
    // opens, before any view is swept; nothing is written.
    lying_png(&image, 100_000, 100_000, 2, 8);
    let out = dir.0.join("out-sweep");
    let mut args: Vec<std::ffi::OsString> = ["baseline", "--kind", "sweep", "--no-pictures"]
        .iter()
        .map(Into::into)
        .collect();
    args.extend([
        "--data".into(),
        data2.into(),
        "--out".into(),
        out.clone().into(),
    ]);
    let r = adr_mvs(&args, &[]);
    assert_eq!(r.code, Some(1), "{:?}: {}", r.code, r.stderr);
    assert_limit_error(&r.stderr, &image);
    assert!(r.stderr.contains("100000x100000"), "{}", r.stderr);
    assert!(written_views(&out).is_empty());
}
