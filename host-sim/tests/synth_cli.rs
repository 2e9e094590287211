//! `adr-mvs synth` end to end: files, statistics table, usage errors.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::process::Command;

#[test]
fn synth_cli_writes_a_dataset_and_prints_statistics() {
    let dir = std::env::temp_dir().join(format!("adr-mvs-synth-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_adr-mvs"))
        .args(["synth", "--preset", "test", "--scenes", "2", "--views", "2"])
        .args([
            "--width", "64", "--height", "32", "--gsd", "1.2", "--seed", "4", "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("mono MAE (m)") && stdout.contains("normal MAE (deg)"),
        "{stdout}"
    );
    assert!(stdout.contains("scene000") && stdout.contains("scene001") && stdout.contains("mean"));
    for f in [
        "index.txt",
        "pair.txt",
        "Images/scene001/1/000000.png",
        "Cams/scene001/1/000000.txt",
        "Depths/scene001/1/000000.png",
        "MonoDepths/scene001/1/000000.pfm",
        "MonoNormals/scene001/1/000000.png",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    assert_eq!(
        std::fs::read_to_string(dir.join("index.txt")).unwrap(),
        "scene000\nscene001\n"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn synth_cli_rejects_bad_arguments() {
    let dir = std::env::temp_dir().join(format!("adr-mvs-synth-bad-{}", std::process::id()));
    for (args, needle) in [
        (vec!["--preset", "huge"], "unknown --preset"),
        (vec!["--views", "1"], "--views"),
        (vec!["--scenes", "0"], "--scenes"),
        (vec!["--width", "8"], "outside 16..=8192"),
        (
            vec!["--gsd", "5", "--width", "4000", "--height", "4000"],
            "too large",
        ),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_adr-mvs"))
            .arg("synth")
            .args(&args)
            .arg("--out")
            .arg(&dir)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} accepted");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
    assert!(!dir.exists(), "a rejected run must not write files");
}
