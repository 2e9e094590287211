//! `adr-mvs plan`: one tile's arena plan, region by region, for a model configuration, a
//! tile geometry and where the features come from. The rows follow the kernel's allocation
//! order (`net::tiled::run_tile`: the FPN in strips, then the rest of the network; or
//! `run_tile_on_features`: the reference features copied from the store, then the rest); the
//! total is checked against the kernel's `tile_plan` / `tile_plan_on_features`.

use crate::cli::run::TileArgs;
use crate::error::{Result, SimError};
use crate::tiling::{Features, ModelBlob};
use adr_mvs_kernel::arena::ArenaPlan;
use adr_mvs_kernel::blob::ModelConfig;
use adr_mvs_kernel::net::feature_store::{block_plan, block_side_for};
use adr_mvs_kernel::net::fpn::{fpn_window_plan, strip_input_rows};
use adr_mvs_kernel::net::ndr::ndr_plan;
use adr_mvs_kernel::net::stages::stages_plan;
use adr_mvs_kernel::net::tiled::{fpn_strip_rows, tile_plan, tile_plan_on_features, TileLimits};
use adr_mvs_kernel::net::weights::STAGES;
use std::fmt::Write;
use std::path::PathBuf;

/// A named configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ConfigName {
    /// The narrow edge configuration (8 feature channels, U-Net base 4).
    Edge,
    /// The paper's configuration (16 feature channels, U-Net base 8).
    Paper,
}

/// Arguments of `adr-mvs plan`.
#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// Model configuration (default: edge, the built-in model's).
    #[arg(long, value_enum, conflicts_with = "weights")]
    pub config: Option<ConfigName>,
    /// Take the configuration from this weight blob instead.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Tile geometry.
    #[command(flatten)]
    pub tiles: TileArgs,
    /// Views per sample (reference included).
    #[arg(long, default_value_t = 3)]
    pub views: usize,
}

/// One row of the plan: a region and its bytes (a buffer, or a phase's peak above the
/// buffers before it).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlanRow {
    /// What the region holds.
    pub region: String,
    /// Its bytes (alignment padding included).
    pub bytes: usize,
    /// Whether it is a transient phase's peak (scratch freed afterwards).
    pub peak: bool,
}

/// `plan` followed by a buffer of `count` f32s, recorded as a row.
fn add_buffer(rows: &mut Vec<PlanRow>, plan: ArenaPlan, region: String, count: usize) -> ArenaPlan {
    let next = plan.with::<f32>(count);
    rows.push(PlanRow {
        region,
        bytes: next.end() - plan.end(),
        peak: false,
    });
    next
}

/// A transient phase's row: its peak above `base`; returns the peak.
fn phase(rows: &mut Vec<PlanRow>, region: String, peak: usize, base: usize) -> usize {
    rows.push(PlanRow {
        region,
        bytes: peak.saturating_sub(base),
        peak: true,
    });
    peak
}

/// The plan of one tile for `config`, `views` views and `limits` with `features` from where
/// they say, region by region, and its total peak bytes.
pub fn plan_rows(
    config: &ModelConfig,
    limits: &TileLimits,
    views: usize,
    features: Features,
) -> (Vec<PlanRow>, usize) {
    let (wh, ww) = (limits.window_h, limits.window_w);
    let (sh, sw) = (limits.source.max_h, limits.source.max_w);
    let full = wh * ww;
    let n = (wh / 2) * (ww / 2);
    let sources = views.saturating_sub(1);
    let source_n = (sh / 2) * (sw / 2);
    let fc = config.feature_channels;
    let mut rows = Vec::new();
    let mut plan = ArenaPlan::new();
    let mut add =
        |plan: ArenaPlan, region: String, count: usize| add_buffer(&mut rows, plan, region, count);
    plan = add(plan, format!("mono depth window ({wh} x {ww})"), full);
    plan = add(
        plan,
        format!("mono normal window (3 x {wh} x {ww})"),
        3 * full,
    );
    plan = add(plan, format!("window D_ref ({wh} x {ww})"), full);
    plan = add(plan, "window confidence (half res)".into(), n);
    plan = add(
        plan,
        format!("window stage depths ({STAGES} x half res)"),
        STAGES * n,
    );
    plan = add(
        plan,
        format!("window stage ranges ({STAGES} x half res)"),
        STAGES * n,
    );
    plan = add(
        plan,
        format!("reference features ({fc} x half res)"),
        fc * n,
    );
    let mut total = 0;
    if features == Features::PerTile {
        plan = add(
            plan,
            format!(
                "source features ({sources} x {fc} x {} x {})",
                sh / 2,
                sw / 2
            ),
            sources * fc * source_n,
        );
        // The FPN runs first, in strips, over the buffers so far; then the prior's buffers
        // and the stage loop or NDR take the same space.
        let (tallest, widest) = (wh.max(sh), ww.max(sw));
        let strip = fpn_strip_rows(config, limits, views);
        let strip_in = strip_input_rows(strip, tallest);
        let fpn_peak = fpn_window_plan(plan, fc / 2, strip, tallest, widest).bytes();
        let features_end = plan.end();
        total = phase(
            &mut rows,
            format!(
                "FPN scratch peak ({strip} rows a strip: {strip_in} x {widest} px in, windows \
                 up to {tallest} x {widest})"
            ),
            fpn_peak,
            features_end,
        );
    }
    let mut add =
        |plan: ArenaPlan, region: String, count: usize| add_buffer(&mut rows, plan, region, count);
    plan = add(plan, "prior depth D_m (half res)".into(), n);
    plan = add(plan, "prior normals N_m (full res)".into(), 3 * full);
    plan = add(plan, "prior normals N_m (half res)".into(), 3 * n);
    plan = add(plan, "stage confidence A".into(), n);
    plan = add(plan, "stage confidence B".into(), n);
    let base = plan.end();
    total = total.max(base);
    let stages = stages_plan(plan, config, sources, wh / 2, ww / 2).bytes();
    let ndr = ndr_plan(plan, config.ndr_channels, wh, ww).bytes();
    total = total.max(phase(
        &mut rows,
        "stages scratch peak (DRP, cost volume, U-Net)".to_string(),
        stages,
        base,
    ));
    total = total.max(phase(&mut rows, "NDR scratch peak".to_string(), ndr, base));
    (rows, total)
}

/// Run `adr-mvs plan`.
pub fn run(args: &PlanArgs) -> Result<()> {
    let (name, config) = match (&args.weights, args.config) {
        (Some(path), _) => (path.display().to_string(), ModelBlob::read(path)?.config()?),
        (None, Some(ConfigName::Paper)) => ("paper".to_string(), ModelConfig::PAPER),
        (None, _) => ("edge".to_string(), ModelConfig::EDGE),
    };
    if !(2..=8).contains(&args.views) {
        return Err(SimError::Usage(format!(
            "--views must be 2..=8, got {}",
            args.views
        )));
    }
    let tiles = args.tiles.config();
    let config = config.with_volumes(args.tiles.volumes.format());
    let limits = tiles.limits();
    limits.validate()?;
    print!(
        "{}",
        plan_table(&name, &config, &limits, args.views, tiles.features)?
    );
    Ok(())
}

/// The table `adr-mvs plan` prints.
///
/// # Errors
/// `Format` if the region sum disagrees with the kernel's plan (the breakdown is out of date
/// with the kernel).
pub fn plan_table(
    name: &str,
    config: &ModelConfig,
    limits: &TileLimits,
    views: usize,
    features: Features,
) -> Result<String> {
    let (rows, total) = plan_rows(config, limits, views, features);
    let kernel = match features {
        Features::Shared => tile_plan_on_features(config, limits, views).bytes(),
        Features::PerTile => tile_plan(config, limits, views).bytes(),
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        "tile arena plan: config {name}, {views} views, window {}x{} px, sources up to {}x{} px, \
         depth margin {}",
        limits.window_w,
        limits.window_h,
        limits.source.max_w,
        limits.source.max_h,
        limits.depth_margin
    );
    let labels: Vec<String> = rows
        .iter()
        .map(|r| {
            if r.peak {
                format!("{} (transient)", r.region)
            } else {
                r.region.clone()
            }
        })
        .collect();
    let width = labels.iter().map(String::len).max().unwrap_or(6).max(12);
    let _ = writeln!(s, "{:<width$}  {:>12}  {:>8}", "region", "bytes", "MiB");
    let mib = |b: usize| b as f64 / f64::from(1u32 << 20);
    for (label, r) in labels.iter().zip(&rows) {
        let _ = writeln!(s, "{label:<width$}  {:>12}  {:>8.2}", r.bytes, mib(r.bytes));
    }
    let _ = writeln!(
        s,
        "{:<width$}  {total:>12}  {:>8.2}",
        "total (peak)",
        mib(total)
    );
    if total != kernel {
        return Err(SimError::format(
            "<plan>",
            format!("region breakdown gives {total} bytes but tile_plan says {kernel}"),
        ));
    }
    let _ = writeln!(s, "(equals the kernel's plan: {kernel} bytes)");
    if features == Features::Shared {
        // The store and the blocks that fill it: sizes per image, beside the arena.
        let side = block_side_for(config, kernel, 8192);
        let _ = writeln!(
            s,
            "feature store beside the arena: {fc} floats per half-res pixel and view ({} bytes \
             per full-res pixel and view; {:.1} MiB for {views} views of 768 x 384), filled \
             once per image in FPN blocks of up to {side} x {side} px ({} bytes of this arena)",
            config.feature_channels,
            (config.feature_channels * views * 384 * 768) as f64 / f64::from(1u32 << 20),
            block_plan(config, side).bytes(),
            fc = config.feature_channels,
        );
    }
    Ok(s)
}
