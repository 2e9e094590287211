//! `adr-mvs demo` (the README's first command): no arguments, no downloads. Synthesises one
//! small scene (3 views, 768x384, the test preset's seed) into `<out>/data`, runs the built-in
//! model over the middle view (view 1, the one both other views overlap) tile by tile, writes
//! the outputs as `adr-mvs run` does (pictures and a PLY included) and prints the metrics of
//! the model and, for context, of the scaled mono prior on the same view, plus the arena size.

use crate::cli::baseline::prior_depth;
use crate::cli::eval::{evaluate, prediction_path, report_table};
use crate::cli::run::{
    run_json, run_summary, run_view, totals_line, view_line, write_outputs, OutputOptions,
    RunTotals,
};
use crate::dataset::Dataset;
use crate::error::{Result, SimError};
use crate::pfm;
use crate::report::{write_report, Method};
use crate::synth::{write_dataset, SynthConfig};
use crate::tiling::{default_threads, ModelBlob, RunMemory, TileConfig};
use std::path::PathBuf;
use std::time::Instant;

/// The view the demo runs the model on: the middle of the three-view strip.
pub const DEMO_VIEW: usize = 1;

/// Arguments of `adr-mvs demo`.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Output folder (the synthetic dataset goes to <out>/data).
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Also write eval's JSON report plus arena_bytes, tiles, tiles_split, wall_s, outputs_s, threads.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// The demo's scene: the test preset reduced to one scene.
pub fn demo_config() -> SynthConfig {
    SynthConfig {
        scenes: 1,
        ..SynthConfig::test_preset()
    }
}

/// Run `adr-mvs demo`.
pub fn run(args: &DemoArgs) -> Result<()> {
    let started = Instant::now();
    let model = ModelBlob::embedded()?;
    let weights = model.weights()?;
    let data = args.out.join("data");
    let cfg = demo_config();
    println!(
        "synthesising 1 scene, {} views, {}x{}, seed {} -> {}",
        cfg.views,
        cfg.width,
        cfg.height,
        cfg.seed,
        data.display()
    );
    write_dataset(&cfg, &data, |_| {})?;
    let dataset = Dataset::open(&data, cfg.views)?;
    let sample = dataset
        .samples
        .iter()
        .find(|s| s.reference.view == DEMO_VIEW)
        .ok_or_else(|| {
            SimError::missing(&data, format!("a sample with reference view {DEMO_VIEW}"))
        })?;
    let r = &sample.reference;
    let threads = args.threads.unwrap_or_else(default_threads).max(1);
    let config = TileConfig::default();
    println!(
        "running {} on {}/{}/{} (tiles: {})",
        model.source.display(),
        r.set,
        r.view,
        r.name,
        config.describe()
    );
    crate::profile::start();
    let out = run_view(
        &mut RunMemory::default(),
        &weights,
        sample,
        &config,
        threads,
    )?;
    let writing = Instant::now();
    write_outputs(
        &args.out,
        r,
        &out,
        OutputOptions {
            pictures: true,
            ply: true,
        },
    )?;
    let mut totals = RunTotals::default();
    totals.add(&out.report);
    totals.outputs_s = writing.elapsed().as_secs_f64();
    println!("{}", view_line(r, &out.report));

    let report = evaluate(&args.out, &data, true)?;
    println!("\nADR-MVS ({}):", model.source.display());
    print!("{}", report_table(&report));

    let prior_root = args.out.join("prior");
    let prior = prior_depth(r)?;
    let path = prediction_path(&prior_root, &r.set, r.view, &r.name, "pfm");
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| SimError::io(parent, e))?;
    }
    pfm::write(&path, &prior)?;
    let prior_report = evaluate(&prior_root, &data, true)?;
    println!("\nscaled mono prior (context):");
    print!("{}", report_table(&prior_report));

    println!("\n{}", totals_line(&totals));
    println!(
        "demo done in {:.1} s -> {}",
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    let profile = crate::profile::totals();
    print!("\n{}", crate::profile::table(&profile));
    let summary = run_summary(
        "adr-mvs demo: one synthetic test-preset view",
        &model,
        &config,
        &totals,
        Some(&profile),
        &report,
    );
    let methods = [
        Method {
            name: "network".into(),
            root: args.out.clone(),
            eval: report.clone(),
        },
        Method {
            name: "scaled mono prior".into(),
            root: prior_root.clone(),
            eval: prior_report.clone(),
        },
    ];
    let drawing = Instant::now();
    let page = write_report(&args.out, &summary, &methods, &data)?;
    println!(
        "report: {} ({:.2} s)",
        page.display(),
        drawing.elapsed().as_secs_f64()
    );
    if let Some(path) = &args.json {
        let json = run_json(Some(&report), &totals, &[], Some(&profile));
        crate::dataset::write_bytes(path, json.as_bytes())?;
    }
    Ok(())
}
