//! Fuzz one small forward pass (`run_tile` with the committed edge model's weights) on fuzzed
//! scene numbers: it gives outputs or a typed error, never a panic, and never writes outside
//! the arena it was given (the arena's high-water stays within the plan).
//!
//! The weights do not depend on the candidate budgets, so the model runs with smaller
//! budgets (the config block rewritten, the CRC recomputed). The fuzzer picks one per
//! input: that reaches the budget-dependent shapes (2 candidates, the U-Net's odd depths)
//! and keeps a pass cheap enough for 10^6 runs in a session.
//!
//! Build with `cargo +nightly fuzz build -O --no-trace-compares tile_forward`: compare
//! tracing in the kernel's inner loops took most of the time (docs/testing.md).
#![no_main]

mod common;

use adr_mvs_host_sim::tiling::{AlignedBytes, ModelBlob, EMBEDDED_MODEL, EMBEDDED_MODEL_NAME};
use adr_mvs_kernel::arena::Arena;
use adr_mvs_kernel::blob::{write_checksum, CONFIG_LEN, CONFIG_OFFSET};
use adr_mvs_kernel::net::tiled::{run_tile, tile_plan, TileOutputs};
use adr_mvs_kernel::net::NetworkWeights;
use common::Numbers;
use libfuzzer_sys::fuzz_target;
use std::path::Path;
use std::sync::OnceLock;

/// Candidate budgets per stage the fuzzer chooses from (the model's own 48 / 32 / 8 was
/// fuzzed for 75,852 runs at 36 per second; docs/testing.md).
const BUDGETS: [[usize; 3]; 4] = [[2, 2, 2], [3, 5, 2], [4, 3, 3], [8, 6, 4]];

/// The embedded model with stage budgets `BUDGETS[k]`.
fn model(k: usize) -> &'static ModelBlob {
    static MODELS: [OnceLock<ModelBlob>; BUDGETS.len()] =
        [const { OnceLock::new() }; BUDGETS.len()];
    MODELS[k].get_or_init(|| {
        let own = ModelBlob::embedded().expect("the embedded model parses");
        let mut config = own
            .weights()
            .expect("the embedded model binds")
            .model
            .config;
        config.candidates = BUDGETS[k];
        let mut bytes = EMBEDDED_MODEL.to_vec();
        bytes[CONFIG_OFFSET..CONFIG_OFFSET + CONFIG_LEN]
            .copy_from_slice(&config.to_bytes().expect("small budgets are valid"));
        write_checksum(&mut bytes).expect("the embedded blob has a header");
        ModelBlob::from_bytes(&bytes, Path::new(EMBEDDED_MODEL_NAME))
            .expect("the rewritten model parses")
    })
}

/// `model(k)` bound to the network once, so a run does not spend its time on name lookups.
fn weights(k: usize) -> &'static NetworkWeights<'static> {
    static WEIGHTS: [OnceLock<NetworkWeights<'static>>; BUDGETS.len()] =
        [const { OnceLock::new() }; BUDGETS.len()];
    WEIGHTS[k].get_or_init(|| model(k).weights().expect("the rewritten model binds"))
}

fuzz_target!(|data: &[u8]| {
    let mut n = Numbers(data);
    let weights = weights(usize::from(n.byte()) % BUDGETS.len());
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
    let _ = run_tile(weights, &data.scene(), &tile, &limits, &mut arena, &mut out);
    assert!(arena.high_water() <= plan);
});
