//! The loaders return exactly what `synth` wrote (images, depth, priors, pair list).
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::needless_range_loop
)]

use adr_mvs_host_sim::dataset::{read_pair_file, Dataset, WhuLayout};
use adr_mvs_host_sim::synth::{synthesize_scene, write_scene, SynthConfig};

#[test]
fn loaders_return_what_synth_wrote() {
    let cfg = SynthConfig {
        scenes: 1,
        views: 3,
        seed: 11,
        width: 72,
        height: 40,
        gsd: 1.0,
        ..SynthConfig::test_preset()
    };
    let dir = std::env::temp_dir().join(format!("adr-mvs-roundtrip-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    adr_mvs_host_sim::synth::write_dataset(&cfg, &dir, |_| {}).unwrap();
    let scene = synthesize_scene(&cfg, 0).unwrap();
    let pairs = read_pair_file(&WhuLayout::new(&dir).pair_file()).unwrap();
    assert_eq!(pairs.len(), 3);
    assert_eq!(pairs[1].sources, [0, 2]);
    assert_eq!(pairs[0].sources, [1, 2]);
    let ds = Dataset::open(&dir, 3).unwrap();
    assert_eq!(ds.samples.len(), 3);
    for s in &ds.samples {
        let r = &s.reference;
        let want = &scene.views[r.view];
        assert_eq!(r.load_image().unwrap(), want.image);
        assert_eq!(r.load_depth().unwrap(), want.depth);
        assert_eq!(r.load_mono_depth().unwrap(), want.mono_depth);
        let n = r.load_mono_normal().unwrap();
        for (a, b) in n.data.iter().zip(&want.mono_normal.data) {
            for c in 0..3 {
                assert!((a[c] - b[c]).abs() < 1e-6, "{a:?} vs {b:?}");
            }
        }
        assert_eq!(
            (r.d_min, r.d_max, r.interval),
            (want.whu.d_min, want.whu.d_max, 0.1)
        );
        // Every valid depth lies near the predefined range, and most inside it.
        let d = &want.depth.data;
        let inside = d
            .iter()
            .filter(|&&v| f64::from(v) >= r.d_min && f64::from(v) <= r.d_max)
            .count();
        assert!(inside as f64 > 0.97 * d.len() as f64);
    }
    // Writing the same scene again gives the same camera text.
    let again = dir.join("again");
    write_scene(&WhuLayout::new(&again), &scene).unwrap();
    let a = std::fs::read(dir.join("Cams/scene000/2/000000.txt")).unwrap();
    let b = std::fs::read(again.join("Cams/scene000/2/000000.txt")).unwrap();
    assert_eq!(a, b);
    std::fs::remove_dir_all(&dir).unwrap();
}
