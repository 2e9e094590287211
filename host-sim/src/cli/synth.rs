//! `adr-mvs synth`: write synthetic aerial scenes in the WHU layout and print prior statistics.

use crate::error::{Result, SimError};
use crate::synth::{write_dataset, SynthConfig};
use std::path::PathBuf;

/// Arguments of `adr-mvs synth`.
#[derive(Debug, clap::Args)]
pub struct SynthArgs {
    /// Output folder (created; existing files are overwritten).
    #[arg(long)]
    pub out: PathBuf,
    /// `test`: 8 scenes, 3 views, 768x384, seed 7542. Other flags override its values.
    #[arg(long)]
    pub preset: Option<String>,
    /// Number of scenes.
    #[arg(long)]
    pub scenes: Option<usize>,
    /// Views per scene (along one strip).
    #[arg(long)]
    pub views: Option<usize>,
    /// Master seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Image width (px).
    #[arg(long)]
    pub width: Option<usize>,
    /// Image height (px).
    #[arg(long)]
    pub height: Option<usize>,
    /// Ground sampling distance (m/px) at 550 m; the focal length is 550 / gsd.
    #[arg(long)]
    pub gsd: Option<f64>,
}

/// Run `adr-mvs synth`.
pub fn run(args: &SynthArgs) -> Result<()> {
    let mut cfg = match args.preset.as_deref() {
        None | Some("test") => SynthConfig::test_preset(),
        Some(other) => {
            return Err(SimError::Usage(format!(
                "unknown --preset {other:?} (known: test)"
            )))
        }
    };
    if let Some(v) = args.scenes {
        cfg.scenes = v;
    }
    if let Some(v) = args.views {
        cfg.views = v;
    }
    if let Some(v) = args.seed {
        cfg.seed = v;
    }
    if let Some(v) = args.width {
        cfg.width = v;
    }
    if let Some(v) = args.height {
        cfg.height = v;
    }
    if let Some(v) = args.gsd {
        cfg.gsd = v;
    }
    cfg.validate()?;
    println!(
        "synth: {} scenes x {} views, {}x{}, gsd {} m, f {:.1} px, seed {} -> {}",
        cfg.scenes,
        cfg.views,
        cfg.width,
        cfg.height,
        cfg.gsd,
        cfg.altitude / cfg.gsd,
        cfg.seed,
        args.out.display()
    );
    println!(
        "{:<10} {:>8} {:>18} {:>16} {:>22}",
        "scene", "overlap", "depth range (m)", "mono MAE (m)", "normal MAE (deg)"
    );
    let stats = write_dataset(&cfg, &args.out, |scene| {
        let s = scene.mean_stats();
        let v0 = &scene.views[0].whu;
        println!(
            "{:<10} {:>7.0}% {:>8.1}-{:<9.1} {:>16.2} {:>22.2}",
            scene.name,
            scene.overlap * 100.0,
            v0.d_min,
            v0.d_max,
            s.mono_depth_mae_m,
            s.normal_mae_deg
        );
    })?;
    let n = stats.len().max(1) as f64;
    let depth = stats.iter().map(|s| s.1.mono_depth_mae_m).sum::<f64>() / n;
    let normal = stats.iter().map(|s| s.1.normal_mae_deg).sum::<f64>() / n;
    println!(
        "{:<10} {:>8} {:>18} {:>16.2} {:>22.2}",
        "mean", "", "", depth, normal
    );
    Ok(())
}
