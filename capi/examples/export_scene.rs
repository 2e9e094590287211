//! Writes one view of a WHU-layout dataset as the raw files the C example reads
//! (`examples/c/tile_loop.c`): `scene.txt` (sizes, depth range, cameras) and the reference's
//! images, mono depth and mono normals as little-endian f32, loaded exactly as `adr-mvs run`
//! loads them (host-sim's `SceneData::from_sample`).
//!
//! Usage: `cargo run -p adr-mvs-capi --example export_scene -- DATA_DIR SAMPLE_INDEX OUT_DIR`
#![allow(clippy::print_stderr)]

use adr_mvs_host_sim::dataset::Dataset;
use adr_mvs_host_sim::tiling::SceneData;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

fn write_f32(path: &std::path::Path, values: &[f32]) -> std::io::Result<()> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(path, bytes)
}

fn export(data: &std::path::Path, index: usize, out: &std::path::Path) -> Result<(), String> {
    let ds = Dataset::open(data, 3).map_err(|e| e.to_string())?;
    let sample = ds.samples.get(index).ok_or_else(|| {
        format!(
            "the dataset has {} samples, not {}",
            ds.samples.len(),
            index + 1
        )
    })?;
    let scene = SceneData::from_sample(sample).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(out).map_err(|e| e.to_string())?;
    // `{:?}` prints the shortest text that reads back to the same bits (strtof / strtod).
    let mut text = String::new();
    let _ = writeln!(text, "{} {} {}", scene.views, scene.height, scene.width);
    let _ = writeln!(
        text,
        "{:?} {:?} {:?}",
        scene.range.d_min(),
        scene.range.d_max(),
        scene.interval
    );
    for cam in &scene.cameras {
        let k = cam.intrinsics();
        let _ = write!(text, "{:?} {:?} {:?} {:?}", k.fx(), k.fy(), k.cx(), k.cy());
        for v in cam.rotation().iter().flatten().chain(cam.translation()) {
            let _ = write!(text, " {v:?}");
        }
        text.push('\n');
    }
    let file = |name: &str| out.join(name);
    std::fs::write(file("scene.txt"), text).map_err(|e| e.to_string())?;
    write_f32(&file("images.f32"), &scene.images).map_err(|e| e.to_string())?;
    write_f32(&file("mono_depth.f32"), &scene.mono_depth).map_err(|e| e.to_string())?;
    write_f32(&file("mono_normal.f32"), &scene.mono_normal).map_err(|e| e.to_string())?;
    let r = &sample.reference;
    eprintln!(
        "exported {}/{}/{} ({} views, {}x{}) to {}",
        r.set,
        r.view,
        r.name,
        scene.views,
        scene.width,
        scene.height,
        out.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [data, index, out] = args.as_slice() else {
        eprintln!("usage: export_scene DATA_DIR SAMPLE_INDEX OUT_DIR");
        return ExitCode::from(2);
    };
    let Ok(index) = index.parse::<usize>() else {
        eprintln!("export_scene: SAMPLE_INDEX must be a number, got {index:?}");
        return ExitCode::from(2);
    };
    match export(&PathBuf::from(data), index, &PathBuf::from(out)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("export_scene: {e}");
            ExitCode::FAILURE
        }
    }
}
