//! Helpers shared by host-sim's integration tests.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::PathBuf;

/// A fresh folder under the system temp dir, named after the test binary, `tag` and the
/// process, removed when dropped.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> Self {
        let p = std::env::temp_dir().join(format!(
            "adr-{}-{tag}-{}",
            env!("CARGO_CRATE_NAME"),
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        TempDir(p)
    }
}

impl std::ops::Deref for TempDir {
    type Target = std::path::Path;

    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// What one run of the `adr-mvs` binary gave back.
pub struct Exit {
    /// The exit status (`None` if a signal ended it: an abort).
    pub code: Option<i32>,
    /// Its standard output.
    pub stdout: String,
    /// Its standard error.
    pub stderr: String,
}

/// Runs the `adr-mvs` binary with `args` and the extra environment `env`.
pub fn adr_mvs<S: AsRef<std::ffi::OsStr>>(args: &[S], env: &[(&str, &str)]) -> Exit {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_adr-mvs"))
        .args(args)
        .envs(env.iter().copied())
        .output()
        .unwrap();
    Exit {
        code: out.status.code(),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// `adr-mvs run` on `data` into `out` with small tiles, no pictures and `out/run.json`.
pub fn run_cli_args(data: &std::path::Path, out: &std::path::Path) -> Vec<std::ffi::OsString> {
    let mut args: Vec<std::ffi::OsString> = [
        "run",
        "--no-pictures",
        "--tile-core",
        "24",
        "--halo",
        "8",
        "--source-extra",
        "64",
        "--threads",
        "2",
    ]
    .iter()
    .map(Into::into)
    .collect();
    args.extend(["--data".into(), data.into(), "--out".into(), out.into()]);
    args.extend(["--json".into(), out.join("run.json").into()]);
    args
}

/// A synthetic dataset of `scenes` scenes, 3 views each, `width x height`, at `dir`.
pub fn synth_dataset(dir: &std::path::Path, scenes: usize, width: usize, height: usize) {
    let cfg = adr_mvs_host_sim::synth::SynthConfig {
        scenes,
        width,
        height,
        ..adr_mvs_host_sim::synth::SynthConfig::test_preset()
    };
    adr_mvs_host_sim::synth::write_dataset(&cfg, dir, |_| {}).unwrap();
}

/// The run's JSON at `path`: the `failed_views` names, sorted, and `images_scored` (0 when
/// the JSON has no eval keys).
pub fn run_json_summary(path: &std::path::Path) -> (Vec<String>, usize) {
    let text = std::fs::read_to_string(path).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut failed: Vec<String> = v["failed_views"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["view"].as_str().unwrap().to_string())
        .collect();
    failed.sort();
    (failed, v["images_scored"].as_u64().unwrap_or(0) as usize)
}

/// The prediction files `Depths/<set>/<view>/000000.pfm` under `out` that exist, as
/// `set/view` strings, sorted.
pub fn written_views(out: &std::path::Path) -> Vec<String> {
    let mut found = Vec::new();
    let Ok(sets) = std::fs::read_dir(out.join("Depths")) else {
        return found;
    };
    for set in sets {
        let set = set.unwrap().path();
        for view in std::fs::read_dir(&set).unwrap() {
            let view = view.unwrap().path();
            if view.join("000000.pfm").is_file() {
                found.push(format!(
                    "{}/{}",
                    set.file_name().unwrap().to_string_lossy(),
                    view.file_name().unwrap().to_string_lossy()
                ));
            }
        }
    }
    found.sort();
    found
}
