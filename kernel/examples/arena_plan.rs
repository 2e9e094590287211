//! Prints the exact arena bytes of one whole-image forward pass (`net::forward_plan`) for both
//! configurations at a few image sizes, and of one tile (`net::tiled::tile_plan`) for a few
//! tile configurations: the numbers behind the tiling budget in `docs/memory.md`.
//! `cargo run --release -p adr-mvs-kernel --example arena_plan`

use adr_mvs_kernel::blob::ModelConfig;
use adr_mvs_kernel::net::forward::forward_plan;
use adr_mvs_kernel::net::tiled::{tile_plan, TileLimits};

const MIB: f64 = (1u64 << 20) as f64;

fn main() {
    let configs = [("paper", ModelConfig::PAPER), ("edge", ModelConfig::EDGE)];
    println!("Whole image, one forward pass:\n");
    println!("| config | image (W x H) | views | arena bytes | MiB |");
    println!("|---|---|---|---:|---:|");
    for (name, cfg) in configs {
        for (w, h) in [(64, 64), (128, 128), (256, 128), (768, 384)] {
            let bytes = forward_plan(&cfg, h, w, 3).bytes();
            println!(
                "| {name} | {w} x {h} | 3 | {bytes} | {:.1} |",
                bytes as f64 / MIB
            );
        }
    }
    println!("\nOne tile (any image size), 3 views, depth margin 0.5:\n");
    println!("| config | core (half-res) | halo | window (full res) | source window | arena bytes | MiB |");
    println!("|---|---:|---:|---|---|---:|---:|");
    for (name, cfg) in configs {
        for (core, halo, extra) in [
            (32, 16, 192),
            (48, 16, 192),
            (64, 16, 192),
            (64, 24, 192),
            (96, 16, 192),
        ] {
            let limits = TileLimits::square(core, halo, extra, 0.5);
            let bytes = tile_plan(&cfg, &limits, 3).bytes();
            println!(
                "| {name} | {core} | {halo} | {w} x {w} | {s} x {s} | {bytes} | {:.1} |",
                bytes as f64 / MIB,
                w = limits.window_w,
                s = limits.source.max_w,
            );
        }
    }
}
