//! `adr-mvs run --profile` on a tiny synthetic dataset: every block of the network appears
//! once per view and stage, each took time, and the U-Net's multiply-accumulates equal the
//! count written out here from the layer shapes. Its own test binary: the profile hook and
//! totals are process-wide, so no other run may share the process.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_host_sim::cli::run::{run, RunArgs, TileArgs};
use adr_mvs_host_sim::profile::totals;
use adr_mvs_host_sim::synth::{write_dataset, SynthConfig};
use adr_mvs_host_sim::tiling::{Features, Volumes};
use adr_mvs_kernel::blob::ModelConfig;
use adr_mvs_kernel::profile::Block;

const W: usize = 96;
const H: usize = 64;

/// MACs of one stage's U-Net depth convolutions (`h' w' conv_channels 27 C_in D` per layer)
/// at half resolution `h x w`: the eleven layers (in, out, stride, up, level) of the twin's
/// `NCARegNet` with base width `b`.
fn unet_macs(b: usize, d: usize, h: usize, w: usize) -> u64 {
    let layers = [
        (1, b, 1, false, 0),
        (b, 2 * b, 2, false, 0),
        (2 * b, 2 * b, 1, false, 1),
        (2 * b, 4 * b, 2, false, 1),
        (4 * b, 4 * b, 1, false, 2),
        (4 * b, 8 * b, 2, false, 2),
        (8 * b, 8 * b, 1, false, 3),
        (8 * b, 4 * b, 1, true, 3),
        (4 * b, 2 * b, 1, true, 2),
        (2 * b, b, 1, true, 1),
        (b, 1, 1, false, 0),
    ];
    layers
        .iter()
        .map(|&(cin, cout, s, up, l)| {
            let (hl, wl) = (h >> l, w >> l);
            let conv = if up { 4 * cout } else { cout };
            ((hl / s) * (wl / s) * conv * 27 * cin * d) as u64
        })
        .sum()
}

#[test]
fn the_profile_covers_every_block_and_counts_the_unet_macs() {
    let dir = std::env::temp_dir().join(format!("adr-profile-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (data, out) = (dir.join("data"), dir.join("out"));
    let cfg = SynthConfig {
        scenes: 1,
        width: W,
        height: H,
        ..SynthConfig::test_preset()
    };
    write_dataset(&cfg, &data, |_| {}).unwrap();
    let args = RunArgs {
        data: data.clone(),
        out: out.clone(),
        weights: None,
        views: 3,
        tiles: TileArgs {
            tile_core: 24,
            halo: 8,
            overlap: None,
            source_extra: 64,
            depth_margin: 0.5,
            features: Features::Shared,
            volumes: Volumes::F32,
        },
        whole_image: true,
        threads: Some(2),
        no_pictures: true,
        fail_fast: false,
        ply: false,
        json: Some(out.join("run.json")),
        profile: true,
        report: false,
    };
    run(&args).unwrap();
    let rows = totals();
    let edge = ModelConfig::EDGE;
    // FPN and NDR once per view, DRP / cost / U-Net / readout once per view and stage.
    assert_eq!(rows.len(), 2 + 4 * 3, "{rows:?}");
    for ((block, stage), t) in &rows {
        assert_eq!(
            t.calls, 3,
            "{block:?} {stage:?}: one per view (whole image)"
        );
        assert!(t.time.as_nanos() > 0, "{block:?} {stage:?} took no time");
        let counted = *block != Block::Readout;
        assert_eq!(t.macs > 0, counted, "{block:?} {stage:?}: {} MACs", t.macs);
        if *block == Block::Unet {
            let k = usize::from(stage.unwrap());
            let want = 3 * unet_macs(edge.unet_base_channels, edge.candidates[k], H / 2, W / 2);
            assert_eq!(t.macs, want, "stage {} U-Net MACs", k + 1);
        }
    }
    let json = std::fs::read_to_string(out.join("run.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&json).unwrap();
    let profile = json["profile"].as_array().unwrap();
    assert_eq!(profile.len(), rows.len(), "one JSON row per table row");
    assert_eq!(profile[0]["block"], "FPN");
    assert!(profile[0]["stage"].is_null());
    assert!(profile
        .iter()
        .any(|r| r["block"] == "U-Net" && r["stage"] == 3));
    for (r, (_, t)) in profile.iter().zip(&rows) {
        assert_eq!(r["calls"], t.calls);
        let gmac = r["gmac"].as_f64().unwrap();
        assert!((gmac - t.macs as f64 / 1e9).abs() <= 1e-9 * gmac.max(1.0));
    }
    let _ = std::fs::remove_dir_all(&dir);
}
