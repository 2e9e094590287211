//! The hostile inputs of the resilience issue through the `adr-mvs` binary: for each, the exit
//! code, the message (file, line or field, what was expected) and what was kept. Faults in
//! one view cost only the samples that use it (the others are written and scored, the JSON
//! lists the failed ones, exit 1); faults in the dataset's structure, the weights or the
//! output folder stop the run before any view is computed (exit 1, nothing written).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod support;

use adr_mvs_host_sim::dataset::{
    load_mono_depth, load_normal_png, write_mono_depth, write_normal_png,
};
use adr_mvs_host_sim::pfm;
use adr_mvs_host_sim::tiling::EMBEDDED_MODEL;
use adr_mvs_kernel::blob::{entry, write_checksum, ENTRY_LEN, TABLE_OFFSET};
use std::path::Path;
use support::{adr_mvs, run_cli_args, run_json_summary, synth_dataset, written_views, TempDir};

const W: usize = 64;
const H: usize = 32;

/// Replaces line `line` (0-based) of a view's camera file.
fn edit_cam_line(data: &Path, set: &str, view: usize, line: usize, text: &str) {
    let p = data.join(format!("Cams/{set}/{view}/000000.txt"));
    let old = std::fs::read_to_string(&p).unwrap();
    let mut lines: Vec<String> = old.lines().map(str::to_string).collect();
    lines[line] = text.into();
    std::fs::write(&p, lines.join("\n")).unwrap();
}

fn edit_prior(data: &Path, set: &str, view: usize, f: impl Fn(&mut Vec<f32>)) {
    let p = data.join(format!("MonoDepths/{set}/{view}/000000.pfm"));
    let mut m = load_mono_depth(&p).unwrap();
    f(&mut m.data);
    write_mono_depth(&p, &m).unwrap();
}

/// The stderr line of a failed view.
fn failed_line<'a>(stderr: &'a str, view: &str) -> &'a str {
    stderr
        .lines()
        .find(|l| l.starts_with(&format!("{view}: FAILED")))
        .unwrap_or_else(|| panic!("no FAILED line for {view}: {stderr}"))
}

#[test]
fn per_view_faults_cost_only_their_views_and_the_json_lists_them() {
    let dir = TempDir::new("perview");
    let data = dir.0.join("data");
    synth_dataset(&data, 3, W, H);
    // scene001: each reference view with its own fault, found when that view runs.
    edit_cam_line(&data, "scene001", 0, 8, "500 1e30 0.1"); // d_max = 1e30
    edit_prior(&data, "scene001", 1, |v| v[7] = 3e38); // an absurd mono depth
    edit_prior(&data, "scene001", 2, |v| {
        // 2 % of the pixels +inf.
        for i in (0..v.len()).step_by(50) {
            v[i] = f32::INFINITY;
        }
    });
    // scene002: view 0's camera is a symlink loop; every scene-002 sample uses view 0.
    let cam = data.join("Cams/scene002/0/000000.txt");
    std::fs::remove_file(&cam).unwrap();
    let other = cam.with_extension("loop");
    std::os::unix::fs::symlink(&other, &cam).unwrap();
    std::os::unix::fs::symlink(&cam, &other).unwrap();

    let out = dir.0.join("out");
    let r = adr_mvs(&run_cli_args(&data, &out), &[]);
    println!("{}\n{}", r.stdout, r.stderr);
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    assert!(r.stderr.contains("6 of 9 views failed"), "{}", r.stderr);
    let l = failed_line(&r.stderr, "scene001/0/000000");
    assert!(
        l.contains("Cams/scene001/0/000000.txt") && l.contains("1e7"),
        "{l}"
    );
    let l = failed_line(&r.stderr, "scene001/1/000000");
    assert!(
        l.contains("MonoDepths/scene001/1/000000.pfm") && l.contains("spans"),
        "{l}"
    );
    let l = failed_line(&r.stderr, "scene001/2/000000");
    assert!(
        l.contains("MonoDepths/scene001/2/000000.pfm") && l.contains("non-finite pixels"),
        "{l}"
    );
    for v in 0..3 {
        let l = failed_line(&r.stderr, &format!("scene002/{v}/000000"));
        assert!(l.contains("Cams/scene002/0/000000.txt"), "{l}");
        assert!(!l.contains("missing"), "a loop is not a missing file: {l}");
    }
    // Kept: scene000 written and scored, the six failures listed.
    assert_eq!(
        written_views(&out),
        ["scene000/0", "scene000/1", "scene000/2"]
    );
    let (failed, scored) = run_json_summary(&out.join("run.json"));
    let want: Vec<String> = ["scene001", "scene002"]
        .iter()
        .flat_map(|s| (0..3).map(move |v| format!("{s}/{v}/000000")))
        .collect();
    assert_eq!(failed, want);
    assert_eq!(scored, 3);
    assert!(r.stdout.contains("mean"), "the eval table: {}", r.stdout);
}

/// Asserts a refused run: exit 1, the message holds every needle, no view was computed.
fn assert_refused(r: &support::Exit, out: &Path, needles: &[&str]) {
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    for n in needles {
        assert!(r.stderr.contains(n), "{n:?} not in {}", r.stderr);
    }
    assert!(!r.stderr.contains("panicked"), "{}", r.stderr);
    assert!(written_views(out).is_empty(), "{:?}", written_views(out));
    assert!(!r.stdout.contains("000000: "), "a view ran: {}", r.stdout);
    assert!(!out.join("run.json").exists());
}

#[test]
fn structural_faults_stop_the_run_before_any_view_is_computed() {
    let dir = TempDir::new("structural");
    let data = dir.0.join("data");
    synth_dataset(&data, 1, W, H);
    let out = dir.0.join("out");

    // A reference listed as its own source: the pair file's line.
    let pair = data.join("pair.txt");
    let good_pair = std::fs::read(&pair).unwrap();
    std::fs::write(&pair, "2\n0\n2 1 2\n1\n2 0 1\n").unwrap();
    let r = adr_mvs(&run_cli_args(&data, &out), &[]);
    assert_refused(
        &r,
        &out,
        &["pair.txt:5", "view 1 is listed among its own sources"],
    );
    std::fs::write(&pair, good_pair).unwrap();

    // --weights /dev/zero: named as not a regular file (never read, never "missing").
    let mut args = run_cli_args(&data, &out);
    args.extend(["--weights".into(), "/dev/zero".into()]);
    let r = adr_mvs(&args, &[]);
    assert_refused(&r, &out, &["/dev/zero", "regular file"]);
    assert!(!r.stderr.contains("missing"), "{}", r.stderr);

    // A weight of 3e38 in a blob whose CRC is valid: the tensor and element are named.
    let mut blob = EMBEDDED_MODEL.to_vec();
    let data_at = TABLE_OFFSET + entry::DATA_OFFSET;
    let at = u32::from_le_bytes(blob[data_at..data_at + 4].try_into().unwrap()) as usize;
    assert!(TABLE_OFFSET + ENTRY_LEN < at);
    blob[at..at + 4].copy_from_slice(&3e38f32.to_le_bytes());
    write_checksum(&mut blob).unwrap();
    let bad = dir.0.join("huge-weight.blob");
    std::fs::write(&bad, blob).unwrap();
    let mut args = run_cli_args(&data, &out);
    args.extend(["--weights".into(), bad.clone().into()]);
    let r = adr_mvs(&args, &[]);
    println!("{}", r.stderr);
    assert_refused(
        &r,
        &out,
        &[
            "huge-weight.blob",
            "not a usable weight blob",
            "tensor 0: weight 0 is larger",
        ],
    );

    // An unwritable --out (a folder below a regular file), before any view is loaded.
    let blocker = dir.0.join("a-file");
    std::fs::write(&blocker, b"x").unwrap();
    let r = adr_mvs(&run_cli_args(&data, &blocker.join("out")), &[]);
    assert_refused(&r, &blocker.join("out"), &["a-file"]);

    // A set folder whose name is not UTF-8 (no index.txt: the folders are the sets).
    use std::os::unix::ffi::OsStrExt;
    std::fs::remove_file(data.join("index.txt")).unwrap();
    let bad_name = std::ffi::OsStr::from_bytes(b"scene\xff");
    std::fs::rename(
        data.join("Images/scene000"),
        data.join("Images").join(bad_name),
    )
    .unwrap();
    let r = adr_mvs(&run_cli_args(&data, &out), &[]);
    assert_refused(&r, &out, &["not valid UTF-8", "scene"]);
    assert!(!r.stderr.contains("missing"), "{}", r.stderr);
}

#[test]
fn non_unit_normals_are_normalised_with_a_count_and_the_run_succeeds() {
    let dir = TempDir::new("normals");
    let data = dir.0.join("data");
    synth_dataset(&data, 1, W, H);
    let p = data.join("MonoNormals/scene000/1/000000.png");
    let mut n = load_normal_png(&p).unwrap();
    for px in n.data.iter_mut().take(100) {
        *px = [1.0, 1.0, 1.0];
    }
    write_normal_png(&p, &n).unwrap();
    let out = dir.0.join("out");
    let r = adr_mvs(&run_cli_args(&data, &out), &[]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert!(
        r.stderr.contains(&format!(
            "MonoNormals/scene000/1/000000.png: 100 of {} normals were not unit length; \
             normalised",
            W * H
        )),
        "{}",
        r.stderr
    );
    assert_eq!(
        written_views(&out),
        ["scene000/0", "scene000/1", "scene000/2"]
    );
    let (failed, scored) = run_json_summary(&out.join("run.json"));
    assert!(failed.is_empty());
    assert_eq!(scored, 3);
}

#[test]
fn a_source_camera_looking_away_is_dropped_and_the_view_is_written() {
    let dir = TempDir::new("behind");
    let data = dir.0.join("data");
    synth_dataset(&data, 1, W, H);
    // View 2 turned to look up (R_wc = diag(1, -1, -1), det +1): the scene view 0 sees lies
    // behind it. Only view 0 is a reference.
    let p = data.join("Cams/scene000/2/000000.txt");
    let text = std::fs::read_to_string(&p).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for (row, sign) in [(1, 1.0), (2, -1.0), (3, -1.0)] {
        let w: Vec<f64> = lines[row]
            .split_whitespace()
            .map(|x| x.parse().unwrap())
            .collect();
        let r: Vec<f64> = (0..3)
            .map(|c| if c == row - 1 { sign } else { 0.0 })
            .collect();
        lines[row] = format!("{} {} {} {}", r[0], r[1], r[2], w[3]);
    }
    std::fs::write(&p, lines.join("\n")).unwrap();
    std::fs::write(data.join("pair.txt"), "1\n0\n2 1 2\n").unwrap();
    let out = dir.0.join("out");
    let r = adr_mvs(&run_cli_args(&data, &out), &[]);
    println!("{}\n{}", r.stdout, r.stderr);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert!(!r.stderr.contains("FAILED"), "{}", r.stderr);
    assert!(r.stdout.contains("scene000/0/000000: "), "{}", r.stdout);
    assert_eq!(written_views(&out), ["scene000/0"]);
    let depth = pfm::read(out.join("Depths/scene000/0/000000.pfm")).unwrap();
    assert!(depth.data.iter().all(|d| d.is_finite() && *d >= 0.0));
    assert!(depth.data.iter().filter(|d| **d > 0.0).count() > W * H / 2);
}
