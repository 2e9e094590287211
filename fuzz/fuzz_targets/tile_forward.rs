//! Fuzz one small forward pass (`run_tile` with the committed edge model) on fuzzed scene
//! numbers: it gives outputs or a typed error, never a panic, and never writes outside the
//! arena it was given (the arena's high-water stays within the plan).
#![no_main]

mod common;

use adr_mvs_host_sim::tiling::{AlignedBytes, ModelBlob};
use adr_mvs_kernel::arena::Arena;
use adr_mvs_kernel::net::tiled::{run_tile, tile_plan, TileOutputs};
use common::Numbers;
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn model() -> &'static ModelBlob {
    static MODEL: OnceLock<ModelBlob> = OnceLock::new();
    MODEL.get_or_init(|| ModelBlob::embedded().expect("the embedded model parses"))
}

fuzz_target!(|data: &[u8]| {
    let mut n = Numbers(data);
    let Some(data) = common::scene(&mut n) else {
        return;
    };
    let Some((tile, mut limits)) = common::tile(&mut n) else {
        return;
    };
    // Windows no larger than the tiny image, so one pass stays cheap.
    limits.window_w = limits.window_w.min(common::W);
    limits.window_h = limits.window_h.min(common::H);
    limits.source.max_w = limits.source.max_w.min(common::W);
    limits.source.max_h = limits.source.max_h.min(common::H);
    let weights = model().weights().expect("the embedded model binds");
    let plan = tile_plan(&weights.model.config, &limits, data.views).bytes();
    let mut mem = AlignedBytes::zeroed(plan);
    let mut arena = Arena::new(mem.bytes_mut());
    let o = tile.output;
    let k = o.w * o.h;
    let (mut d_ref, mut conf) = (vec![0.0; 4 * k], vec![0.0; k]);
    let mut depth = vec![0.0; 3 * k];
    let mut range = vec![0.0; 3 * k];
    let (d1, rest) = depth.split_at_mut(k);
    let (d2, d3) = rest.split_at_mut(k);
    let (r1, rest) = range.split_at_mut(k);
    let (r2, r3) = rest.split_at_mut(k);
    let mut out = TileOutputs {
        depth_ref: &mut d_ref,
        confidence: &mut conf,
        depth: [d1, d2, d3],
        range: [r1, r2, r3],
    };
    let _ = run_tile(
        &weights,
        &data.scene(),
        &tile,
        &limits,
        &mut arena,
        &mut out,
    );
    assert!(arena.high_water() <= plan);
});
