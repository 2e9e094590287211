//! Prints the exact arena bytes of one whole-image forward pass (`net::forward_plan`) for both
//! configurations at a few image sizes: the numbers behind the tiling budget in
//! `docs/memory.md`. `cargo run --release -p adr-mvs-kernel --example arena_plan`

use adr_mvs_kernel::blob::{Architecture, ModelConfig};
use adr_mvs_kernel::net::forward::forward_plan;

fn main() {
    let edge = ModelConfig {
        architecture: Architecture::Edge,
        feature_channels: 8,
        drp_channels: 8,
        unet_base_channels: 4,
        candidates: [48, 32, 8],
        ndr_channels: 4,
    };
    println!("| config | image (W x H) | views | arena bytes | MiB |");
    println!("|---|---|---|---:|---:|");
    for (name, cfg) in [("paper", ModelConfig::PAPER), ("edge", edge)] {
        for (w, h) in [(64, 64), (128, 128), (256, 128), (768, 384)] {
            let bytes = forward_plan(&cfg, h, w, 3).bytes();
            println!(
                "| {name} | {w} x {h} | 3 | {bytes} | {:.1} |",
                bytes as f64 / (1u64 << 20) as f64
            );
        }
    }
}
