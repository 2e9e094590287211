//! The activation probe (`adr_mvs_kernel::probe`): one forward pass hands over every named
//! intermediate once, in network order, and the values handed over are the ones the network
//! went on with (the outputs it returns are among them).
//!
//! Its own test binary: the hook is process-wide and installed once.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::arena::Arena;
use adr_mvs_kernel::blob::Blob;
use adr_mvs_kernel::net::forward::{forward, forward_plan};
use adr_mvs_kernel::net::NetworkWeights;
use adr_mvs_kernel::probe::{self, Activation, TAP_NAMES};
use adr_mvs_tests::golden::{golden_sets, GoldenFile, Job, Outs};
use adr_mvs_tests::AlignedBuf;
use std::sync::Mutex;

/// Every activation handed over, copied.
static SEEN: Mutex<Vec<(&'static str, Vec<f32>)>> = Mutex::new(Vec::new());

fn keep(a: &Activation<'_>) {
    SEEN.lock().unwrap().push((a.name, a.values.to_vec()));
}

#[test]
fn a_forward_pass_hands_over_every_named_intermediate_once_in_network_order() {
    assert!(probe::set_hook(keep));
    // A second hook is refused; the first stays.
    assert!(!probe::set_hook(|_| panic!("the second hook ran")));

    let sets = golden_sets();
    let (stem, _, blob) = &sets[0];
    let blob = Blob::parse(blob.bytes()).unwrap();
    let w = NetworkWeights::bind(&blob).unwrap();
    let g = GoldenFile::load(&format!("{stem}-whole.safetensors"));
    let job = Job::from_golden(&g);
    let plan = forward_plan(&w.model.config, job.hh, job.ww, job.views);
    let mut mem = AlignedBuf::new(&vec![0u8; plan.bytes()]);
    let mut outs = Outs::new(job.hh, job.ww);
    forward(
        &w,
        &job.job(&job.view_images()),
        &mut Arena::new(mem.bytes_mut()),
        &mut outs.view(),
    )
    .unwrap();

    let seen = SEEN.lock().unwrap();
    let names: Vec<&str> = seen.iter().map(|(n, _)| *n).collect();
    // The views this job has, then every stage's names, then D_ref.
    let want: Vec<&str> = TAP_NAMES
        .iter()
        .copied()
        .filter(|n| match n.strip_prefix("features.view") {
            Some(i) => i.parse::<usize>().unwrap() < job.views,
            None => true,
        })
        .collect();
    assert_eq!(names, want);

    let get = |name: &str| &seen.iter().find(|(n, _)| *n == name).unwrap().1;
    let n = job.hh * job.ww / 4;
    assert_eq!(get("depth_ref"), &outs.d_ref);
    assert_eq!(get("stage3.confidence"), &outs.conf);
    let d_min = g.scalar("input.d_min");
    for k in 0..3 {
        let p = format!("stage{}", k + 1);
        assert_eq!(get(&format!("{p}.range")), &outs.range[k]);
        // Stage depths are handed over as offsets from d_min.
        let depth = get(&format!("{p}.depth"));
        assert_eq!(depth.len(), n);
        for (a, b) in depth.iter().zip(&outs.depth[k]) {
            assert!(
                (a + d_min - b).abs() <= 1e-4 * b.abs().max(1.0),
                "{p}: {a} {b}"
            );
        }
        let d = w.model.config.candidates[k];
        assert_eq!(get(&format!("{p}.candidates")).len(), d * n);
        assert_eq!(get(&format!("{p}.cost")).len(), d * n);
        assert_eq!(get(&format!("{p}.reg.prob")).len(), d * n);
        // conv0 widens the one-channel cost to B channels at full level size.
        let b = w.model.config.unet_base_channels;
        assert_eq!(get(&format!("{p}.reg.conv0")).len(), b * d * n);
    }
    let c = w.model.config.feature_channels;
    assert!(get("features.view0").len() >= c * n);
    // Nothing handed over is empty or outside the network.
    for (name, v) in seen.iter() {
        assert!(!v.is_empty(), "{name}");
        assert!(v.iter().all(|x| x.is_finite()), "{name}");
    }
}
