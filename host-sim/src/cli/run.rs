//! `adr-mvs run`: the kernel's network over every reference view of a WHU-layout dataset,
//! tile by tile in one fixed arena per worker ([`crate::tiling`]).
//!
//! Outputs under `--out` (per reference view, the layout `adr-mvs baseline` writes):
//! - `Depths/<set>/<view>/<name>.pfm`: D_ref in metres, full resolution (what `eval --pred`
//!   reads); 0 marks a pixel without a positive depth (invalid, as in the GT maps), and its
//!   half-resolution confidence is 0 ([`crate::tiling::Stitched::mark_invalid`]);
//! - `Depths16/<set>/<view>/<name>.png`: the same as a 16-bit PNG of metres x 64 (the WHU GT
//!   encoding), 0 where invalid or beyond 1023.98 m;
//! - `Confidence/<set>/<view>/<name>.pfm`: stage-3 confidence, half resolution;
//! - `Tiles/<set>/<view>/<name>.txt`: the tile cores the run placed ([`crate::seams`]), so
//!   `eval` can measure the seams;
//! - `Pictures/<set>/<view>/<name>_depth.png`, `_error.png` (where GT exists),
//!   `_confidence.png`, `_range.png` (stage-3 R_k over `[0, max]`), and `_panel.png`: input |
//!   GT | depth over error | confidence | mono normals, one picture per view;
//! - with `--ply`: `Points/<set>/<view>/<name>.ply`.
//!
//! Then the eval table when the dataset has GT, the arena bytes per worker and the wall time.

use crate::cli::baseline::{
    confidence_with_legend, view_label, write_depth_pictures, DEPTH_PICTURE_PERCENTILES,
    ERROR_PICTURE_SCALE_M,
};
use crate::cli::eval::{
    core_grid_path, evaluate_lenient, json_text, prediction_path, report_table, EvalJson,
    EvalReport,
};
use crate::dataset::{write_depth_png, write_image_png, Dataset, DepthMap, Sample, ViewRecord};
use crate::error::{Result, SimError};
use crate::legend::{with_legend, Legend, Scale};
use crate::pfm;
use crate::pictures::{
    confidence_picture, depth_picture, normal_picture, panel, percentile_range, scaled_picture,
    upsample,
};

/// Pixels between a panel's cells.
pub const PANEL_GAP: usize = 8;
use crate::pointcloud::{back_project, write_ply, PlyFormat};
use crate::profile::{BlockKey, Tally};
use crate::report::{write_report, Method, RunSummary};
use crate::tiling::{
    default_threads, run_scene_in, Features, ModelBlob, RunMemory, RunReport, SceneData, Stitched,
    TileConfig, Volumes,
};
use adr_mvs_kernel::net::NetworkWeights;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Largest depth the 16-bit PNG holds (65535 / 64 m).
const DEPTH16_MAX_M: f32 = 65535.0 / 64.0;

/// Arguments of `adr-mvs run`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Writes <out>/Depths/<set>/<view>/<name>.pfm (metres, full resolution; the \
    layout `adr-mvs eval --pred` reads), <out>/Depths16 (16-bit PNG, metres x 64), \
    <out>/Confidence (half resolution), the tile cores used under <out>/Tiles (for eval's \
    seam measure), pictures under <out>/Pictures and with --ply point clouds under \
    <out>/Points. Prints the eval table when the dataset has GT depth."
)]
pub struct RunArgs {
    /// WHU-layout dataset root (Images/, Cams/, MonoDepths/, MonoNormals/; Depths/ optional).
    #[arg(long)]
    pub data: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Weight blob (default: the model built into the binary, models/edge.f32.blob).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Views per sample (reference included).
    #[arg(long, default_value_t = 3)]
    pub views: usize,
    /// Tile geometry.
    #[command(flatten)]
    pub tiles: TileArgs,
    /// Run one forward pass on the whole image instead of tiles (arena grows with the image).
    #[arg(long)]
    pub whole_image: bool,
    /// Worker threads, one arena each (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Skip the PNG pictures.
    #[arg(long)]
    pub no_pictures: bool,
    /// Stop at the first view that fails. Without it a failed view (a bad file, a kernel
    /// error, non-finite depths) is reported, the run goes on with the others, the JSON lists
    /// it under `failed_views`, and the command exits non-zero at the end.
    #[arg(long)]
    pub fail_fast: bool,
    /// Also write PLY point clouds.
    #[arg(long)]
    pub ply: bool,
    /// Also write eval's JSON report plus arena_bytes, tiles, tiles_split, wall_s, outputs_s, threads
    /// (and the profile with --profile).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Print time, GMAC and GMAC/s per network block (FPN, DRP, cost, U-Net, readout, NDR)
    /// and stage, summed over tiles and workers.
    #[arg(long)]
    pub profile: bool,
    /// Write `<out>/report.html`: settings, metrics, the error distribution and every view's
    /// panel, readable in any browser without network access.
    #[arg(long)]
    pub report: bool,
}

/// The tile geometry options shared by `run` and `plan`.
#[derive(Debug, Clone, clap::Args)]
pub struct TileArgs {
    /// Tile core side, half-resolution pixels.
    #[arg(long, default_value_t = TileConfig::default().core)]
    pub tile_core: usize,
    /// Halo around the core, half-resolution pixels.
    #[arg(long, default_value_t = TileConfig::default().halo)]
    pub halo: usize,
    /// Blend overlap, half-resolution pixels, at most the halo (default: half the halo):
    /// each tile's outputs reach this far past its core and are blended with its
    /// neighbours' so no value jumps at a tile border; 0 cuts each tile at its core.
    #[arg(long)]
    pub overlap: Option<usize>,
    /// Source windows may exceed the reference window by this many full-res pixels per axis.
    #[arg(long, default_value_t = TileConfig::default().source_extra)]
    pub source_extra: usize,
    /// Footprints follow candidates this many range spans past the depth range.
    #[arg(long, default_value_t = TileConfig::default().depth_margin)]
    pub depth_margin: f32,
    /// Where tiles get their FPN features: `shared` computes every view's once per image
    /// (a store of 8 floats per half-res pixel and view beside the arenas); `per-tile` runs
    /// the FPN in each tile's arena, as the firmware does, recomputing source features.
    #[arg(long, value_enum, default_value_t = Features::Shared)]
    pub features: Features,
    /// How the U-Net stores its volumes: `f16` halves its memory (the largest part of a
    /// tile's arena) at about 1e-3 relative rounding of its activations; the arithmetic stays
    /// f32 either way.
    #[arg(long, value_enum, default_value_t = TileConfig::default().volumes)]
    pub volumes: Volumes,
}

impl TileArgs {
    /// The tile configuration (tiled mode).
    pub fn config(&self) -> TileConfig {
        TileConfig {
            core: self.tile_core,
            halo: self.halo,
            source_extra: self.source_extra,
            depth_margin: self.depth_margin,
            overlap: self.overlap.unwrap_or(self.halo / 2),
            whole_image: false,
            features: self.features,
            volumes: self.volumes,
        }
    }
}

/// Which outputs to write besides the depth maps.
#[derive(Debug, Clone, Copy)]
pub struct OutputOptions {
    /// Write the PNG pictures.
    pub pictures: bool,
    /// Write a PLY point cloud.
    pub ply: bool,
}

/// Totals over a whole run.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunTotals {
    /// Views run.
    pub views: usize,
    /// Tiles run.
    pub tiles: usize,
    /// Tiles split.
    pub tiles_split: usize,
    /// Arena bytes per worker (largest over the views).
    pub arena_bytes: usize,
    /// Worker threads.
    pub threads: usize,
    /// Wall time of the network runs, seconds.
    pub wall_s: f64,
    /// Depth pixels marked invalid (non-positive), over every view.
    pub invalid_pixels: usize,
    /// Wall time of writing the views' outputs (depth maps, pictures, point clouds), seconds.
    pub outputs_s: f64,
}

impl RunTotals {
    /// Adds one view's report.
    pub fn add(&mut self, r: &RunReport) {
        self.views += 1;
        self.tiles += r.tiles;
        self.tiles_split += r.tiles_split;
        self.arena_bytes = self.arena_bytes.max(r.arena_bytes);
        self.threads = self.threads.max(r.threads);
        self.wall_s += r.wall_s;
        self.invalid_pixels += r.invalid_pixels;
    }
}

/// Run `adr-mvs run`.
pub fn run(args: &RunArgs) -> Result<()> {
    let model = ModelBlob::load(args.weights.as_deref())?;
    let weights = model.weights()?;
    let dataset = if args.fail_fast {
        Dataset::open(&args.data, args.views)?
    } else {
        Dataset::open_lenient(&args.data, args.views)?
    };
    let config = if args.whole_image {
        TileConfig {
            volumes: args.tiles.volumes,
            ..TileConfig::whole()
        }
    } else {
        args.tiles.config()
    };
    let threads = args.threads.unwrap_or_else(default_threads).max(1);
    crate::dataset::check_writable(&args.out)?;
    let options = OutputOptions {
        pictures: !args.no_pictures,
        ply: args.ply,
    };
    if args.profile {
        crate::profile::start();
    }
    let started = Instant::now();
    let mut totals = RunTotals::default();
    let mut has_gt = true;
    let mut done = std::collections::HashSet::new();
    let mut failed: Vec<FailedView> = Vec::new();
    for u in &dataset.unreadable {
        eprintln!(
            "{}: FAILED, going on with the other views: {}",
            u.view, u.error
        );
        failed.push(FailedView {
            view: u.view.clone(),
            error: u.error.clone(),
        });
    }
    // One set of arenas for the whole run: only the first view pays for their pages.
    let mut memory = RunMemory::default();
    for sample in &dataset.samples {
        let r = &sample.reference;
        if !done.insert((r.set.clone(), r.view, r.name.clone())) {
            continue; // the same reference in two pair entries
        }
        // Non-finite depths come back as the kernel's `NonFiniteOutput`, naming the stage.
        let view = run_view(&mut memory, &weights, sample, &config, threads).and_then(|out| {
            let writing = Instant::now();
            write_outputs(&args.out, r, &out, options)?;
            Ok((out, writing.elapsed().as_secs_f64()))
        });
        match view {
            Ok((out, outputs_s)) => {
                has_gt &= r.depth.is_some();
                totals.add(&out.report);
                totals.outputs_s += outputs_s;
                println!("{}", view_line(r, &out.report));
            }
            Err(e) if args.fail_fast => return Err(e),
            Err(e) => {
                let f = FailedView {
                    view: format!("{}/{}/{}", r.set, r.view, r.name),
                    error: e.to_string(),
                };
                eprintln!(
                    "{}: FAILED, going on with the other views: {}",
                    f.view, f.error
                );
                failed.push(f);
            }
        }
    }
    println!(
        "{} views in {:.1} s -> {}",
        totals.views,
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    // Nothing to score when every view failed.
    // A GT file that cannot be read costs that view's row, not the table and the JSON.
    let report = if has_gt && totals.views > 0 {
        let report = evaluate_lenient(&args.out, &args.data)?;
        print!("{}", report_table(&report));
        Some(report)
    } else {
        None
    };
    println!("{}", totals_line(&totals));
    let profile = args.profile.then(crate::profile::totals);
    if let Some(rows) = &profile {
        print!("{}", crate::profile::table(rows));
    }
    if args.report {
        match &report {
            Some(eval) => {
                let summary = run_summary(
                    &format!("adr-mvs run: {}", args.data.display()),
                    &model,
                    &config,
                    &totals,
                    profile.as_deref(),
                    eval,
                );
                let methods = [Method {
                    name: "network".into(),
                    root: args.out.clone(),
                    eval: eval.clone(),
                }];
                let drawing = Instant::now();
                let path = write_report(&args.out, &summary, &methods, &args.data)?;
                println!(
                    "report: {} ({:.2} s)",
                    path.display(),
                    drawing.elapsed().as_secs_f64()
                );
            }
            None => eprintln!("--report: no ground truth to score, so no report.html"),
        }
    }
    if let Some(path) = &args.json {
        let json = run_json(report.as_ref(), &totals, &failed, profile.as_deref());
        crate::dataset::write_bytes(path, json.as_bytes())?;
    }
    let unscored = report.as_ref().map_or(&[][..], |r| &r.unscored[..]);
    match (failed.first(), unscored.first()) {
        (None, None) => Ok(()),
        (Some(first), _) => Err(SimError::ViewsFailed {
            failed: failed.len(),
            total: failed.len() + totals.views,
            first: format!("{}: {}", first.view, first.error),
        }),
        (None, Some(first)) => Err(SimError::NotScored {
            count: unscored.len(),
            first: format!("{}: {}", first.view, first.error),
        }),
    }
}

/// The report's settings, timings and panels for a run of `model` with `config`.
pub fn run_summary(
    title: &str,
    model: &ModelBlob,
    config: &TileConfig,
    totals: &RunTotals,
    profile: Option<&[(BlockKey, Tally)]>,
    eval: &EvalReport,
) -> RunSummary {
    let (f32s, f16s, i8s) = model.dtype_counts();
    let tiles = config.describe();
    let settings = vec![
        (
            "weights".into(),
            format!("{} ({} bytes)", model.source.display(), model.len()),
        ),
        (
            "tensors per dtype".into(),
            format!("f32 {f32s}, f16 {f16s}, int8 {i8s}"),
        ),
        ("tiles".into(), tiles),
        (
            "arena per worker".into(),
            format!(
                "{} bytes ({:.1} MiB)",
                totals.arena_bytes,
                totals.arena_bytes as f64 / f64::from(1u32 << 20)
            ),
        ),
        ("worker threads".into(), totals.threads.to_string()),
        (
            "views / tiles (split)".into(),
            format!(
                "{} / {} ({})",
                totals.views, totals.tiles, totals.tiles_split
            ),
        ),
        (
            "pixels without a positive depth".into(),
            totals.invalid_pixels.to_string(),
        ),
    ];
    let timings = vec![
        (
            "network, all views".into(),
            format!("{:.2} s", totals.wall_s),
        ),
        (
            "network, per view".into(),
            format!("{:.2} s", totals.wall_s / totals.views.max(1) as f64),
        ),
        (
            "writing depth maps, pictures and points, all views".into(),
            format!("{:.2} s", totals.outputs_s),
        ),
    ];
    let panels = eval
        .rows
        .iter()
        .map(|r| {
            (
                r.name.clone(),
                PathBuf::from(format!("Pictures/{}_panel.png", r.name)),
            )
        })
        .collect();
    RunSummary {
        title: title.into(),
        settings,
        timings,
        profile: profile.map(crate::profile::table),
        panels,
    }
}

/// A view that failed and why (`adr-mvs run` goes on without it unless `--fail-fast`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FailedView {
    /// `set/view/name`.
    pub view: String,
    /// The error, as printed.
    pub error: String,
}

/// One line per view: its name, tiles and time.
pub fn view_line(r: &ViewRecord, rep: &RunReport) -> String {
    let invalid = if rep.invalid_pixels > 0 {
        format!(
            ", {} px without a positive depth (written as 0, invalid)",
            rep.invalid_pixels
        )
    } else {
        String::new()
    };
    format!(
        "{}/{}/{}: {} tiles ({} split), {:.2} s{invalid}",
        r.set, r.view, r.name, rep.tiles, rep.tiles_split, rep.wall_s
    )
}

/// The closing line: arena per worker, threads, network wall time.
pub fn totals_line(t: &RunTotals) -> String {
    format!(
        "arena {} bytes ({:.1} MiB) per worker, {} threads, {} tiles ({} split), network {:.2} s, \
         writing outputs {:.2} s",
        t.arena_bytes,
        t.arena_bytes as f64 / f64::from(1u32 << 20),
        t.threads,
        t.tiles,
        t.tiles_split,
        t.wall_s,
        t.outputs_s
    )
}

/// Loads `sample` and runs the network over it with a progress bar on stderr, in the arenas
/// of `memory` (kept for the next view).
pub fn run_view(
    memory: &mut RunMemory,
    weights: &NetworkWeights<'_>,
    sample: &Sample,
    config: &TileConfig,
    threads: usize,
) -> Result<Stitched> {
    let r = &sample.reference;
    let data = SceneData::from_sample(sample)?;
    let label = format!("{}/{}/{}", r.set, r.view, r.name);
    let bar = ViewProgress::new(label);
    let out = run_scene_in(memory, weights, &data.scene(), config, threads, &|d, t| {
        bar.update(d, t)
    });
    bar.finish();
    // The scene was padded to multiples of 16 where the image is not: back to its own size;
    // then non-positive depths are marked invalid (depth 0, confidence 0).
    out.map(|s| {
        let mut s = s.cropped(r.width, r.height);
        s.mark_invalid();
        s
    })
}

/// Progress of one view's tiles on stderr: on a terminal an indicatif bar (tiles done, time
/// taken and left), redrawn in place and cleared when the view ends. Where stderr is not a
/// terminal (a log file, CI) it draws nothing: the view's line on stdout ([`view_line`]) is
/// the plain record, so logs hold no carriage returns.
pub struct ViewProgress {
    bar: Option<indicatif::ProgressBar>,
}

impl ViewProgress {
    /// Progress for `label`; a bar only when stderr is a terminal.
    pub fn new(label: String) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let style = indicatif::ProgressStyle::with_template(
                "{msg} [{bar:30}] {pos}/{len} tiles, {elapsed} so far, {eta} left",
            )
            .map(|s| s.progress_chars("#>."))
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
            // Not drawn until the first update gives the tile count.
            indicatif::ProgressBar::new(0)
                .with_style(style)
                .with_message(label)
        });
        ViewProgress { bar }
    }

    /// `done` of `total` tiles are finished (called from any worker).
    pub fn update(&self, done: usize, total: usize) {
        if let Some(bar) = &self.bar {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        }
    }

    /// Ends the view: clears the bar.
    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

fn output_path(out: &Path, dir: &str, view: &ViewRecord, suffix: &str) -> PathBuf {
    out.join(dir)
        .join(&view.set)
        .join(view.view.to_string())
        .join(format!("{}{suffix}", view.name))
}

fn write_pfm(path: &Path, map: &DepthMap) -> Result<()> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| SimError::io(parent, e))?;
    }
    pfm::write(path, map)
}

/// The mono prior as the network scales it (A5, `prior_depth_offset`) at full resolution:
/// `d_min + (d_max - d_min) (r_max - r) / (r_max - r_min)` for the inverse-depth prior, with
/// the map's own extremes as `SceneData::from_sample` takes them.
fn scaled_prior(view: &ViewRecord) -> Result<Option<Vec<f32>>> {
    if view.mono_depth.is_none() {
        return Ok(None);
    }
    let mono = view.load_mono_depth()?;
    let (lo, hi) = mono
        .data
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let span = (hi - lo).max(1e-12);
    let (d_min, d_max) = (view.d_min as f32, view.d_max as f32);
    Ok(Some(
        mono.data
            .iter()
            .map(|&r| d_min + (d_max - d_min) * (hi - r) / span)
            .collect(),
    ))
}

/// `Pictures/<set>/<view>/<name>_panel.png`: the view at a glance, two rows of four at full
/// resolution: input image | ground truth | scaled mono prior | network depth (all three on
/// the view's depth scale), then error (where GT exists) | confidence | the mono normal
/// prior, under a title and the depth scale's colour bar. A cell without its input (no GT,
/// no prior) stays white.
fn write_panel(
    out: &Path,
    view: &ViewRecord,
    depth: &crate::cli::baseline::DepthPictures,
    confidence_half: &crate::pictures::RgbImage,
) -> Result<()> {
    let image = view.load_image()?;
    let prior = match scaled_prior(view)? {
        Some(p) if p.len() == image.width * image.height => Some(depth_picture(
            &p,
            image.width,
            image.height,
            depth.scale.0,
            depth.scale.1,
        )?),
        _ => None,
    };
    let normals = match &view.mono_normal {
        Some(_) => {
            let n = view.load_mono_normal()?;
            let flat: Vec<f32> = n.data.iter().flatten().copied().collect();
            Some(normal_picture(&flat, n.width, n.height)?)
        }
        None => None,
    };
    let confidence = upsample(confidence_half, 2);
    let cells = [
        Some(&image),
        depth.gt.as_ref(),
        prior.as_ref(),
        Some(&depth.depth),
        depth.error.as_ref(),
        (confidence.width == image.width && confidence.height == image.height)
            .then_some(&confidence),
        normals.as_ref(),
        None,
    ];
    let pic = panel(&cells, 4, PANEL_GAP)?;
    let legend = Legend {
        title: format!(
            "{}: image | GT | prior | network / error 0-{ERROR_PICTURE_SCALE_M} m | confidence | normals",
            view_label(view)
        ),
        unit: "m",
        lo: depth.scale.0,
        hi: depth.scale.1,
        scale: Scale::Linear,
    };
    write_image_png(
        &output_path(out, "Pictures", view, "_panel.png"),
        &with_legend(&pic, &legend),
    )
}

/// Writes one view's outputs under `out` (see the module docs for the layout).
pub fn write_outputs(
    out: &Path,
    view: &ViewRecord,
    result: &Stitched,
    options: OutputOptions,
) -> Result<()> {
    let (w, h) = (result.width, result.height);
    let (hw, hh) = (w / 2, h / 2);
    let depth = DepthMap {
        width: w,
        height: h,
        data: result.depth_ref.clone(),
    };
    write_pfm(
        &prediction_path(out, &view.set, view.view, &view.name, "pfm"),
        &depth,
    )?;
    let depth16 = DepthMap {
        width: w,
        height: h,
        data: depth
            .data
            .iter()
            .map(|&d| {
                if d > 0.0 && d <= DEPTH16_MAX_M {
                    d
                } else {
                    0.0
                }
            })
            .collect(),
    };
    write_depth_png(&output_path(out, "Depths16", view, ".png"), &depth16)?;
    let confidence = DepthMap {
        width: hw,
        height: hh,
        data: result.confidence.clone(),
    };
    write_pfm(&output_path(out, "Confidence", view, ".pfm"), &confidence)?;
    let grid_path = core_grid_path(out, &view.set, view.view, &view.name);
    crate::dataset::write_bytes(&grid_path, result.core_grid().to_text().as_bytes())?;
    if options.pictures {
        let depth_pics = write_depth_pictures(out, view, &depth, "network")?;
        let pic = confidence_picture(&confidence.data, hw, hh)?;
        write_image_png(
            &output_path(out, "Pictures", view, "_confidence.png"),
            &confidence_with_legend(&pic, view, "network, stage 3"),
        )?;
        write_panel(out, view, &depth_pics, &pic)?;
        // The stage-3 range spans decades (a few cm on flat ground, metres at edges): log
        // scale between its 1 and 99 % values.
        let r3 = &result.range[2];
        let (lo, hi) = percentile_range(r3, DEPTH_PICTURE_PERCENTILES).unwrap_or((0.01, 1.0));
        let pic = scaled_picture(r3, hw, hh, (lo, hi), Scale::Log)?;
        let legend = Legend {
            title: format!("depth range R, stage 3 - {}", view_label(view)),
            unit: "m",
            lo,
            hi,
            scale: Scale::Log,
        };
        write_image_png(
            &output_path(out, "Pictures", view, "_range.png"),
            &with_legend(&pic, &legend),
        )?;
    }
    if options.ply {
        let image = view.load_image()?;
        let points = back_project(&depth, &view.camera, Some(&image), |d| d > 0.0)?;
        let path = output_path(out, "Points", view, ".ply");
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| SimError::io(parent, e))?;
        }
        write_ply(&path, &points, PlyFormat::BinaryLittleEndian)?;
    }
    Ok(())
}

/// A view that failed, as the run's JSON lists it.
#[derive(Debug, serde::Serialize)]
struct FailedJson<'a> {
    view: &'a str,
    error: &'a str,
}

/// The run's JSON: the eval keys (when GT was scored), then the run's own.
#[derive(Debug, serde::Serialize)]
struct RunJson<'a> {
    #[serde(flatten)]
    eval: Option<EvalJson<'a>>,
    arena_bytes: usize,
    tiles: usize,
    tiles_split: usize,
    wall_s: f64,
    outputs_s: f64,
    threads: usize,
    invalid_pixels: usize,
    failed_views: Vec<FailedJson<'a>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    profile: Option<Vec<crate::profile::ProfileJson>>,
}

/// `report`'s JSON ([`report_json`]; no eval keys without GT) with the run's keys added: the
/// totals, `failed_views` (`[{"view": "set/view/name", "error": "..."}]`) and, where a profile
/// was collected, `profile` ([`crate::profile::ProfileJson`] rows).
pub fn run_json(
    report: Option<&EvalReport>,
    t: &RunTotals,
    failed: &[FailedView],
    profile: Option<&[(BlockKey, Tally)]>,
) -> String {
    json_text(&RunJson {
        eval: report.map(EvalJson::new),
        arena_bytes: t.arena_bytes,
        tiles: t.tiles,
        tiles_split: t.tiles_split,
        wall_s: t.wall_s,
        outputs_s: t.outputs_s,
        threads: t.threads,
        invalid_pixels: t.invalid_pixels,
        failed_views: failed
            .iter()
            .map(|f| FailedJson {
                view: &f.view,
                error: &f.error,
            })
            .collect(),
        profile: profile.map(crate::profile::rows_json),
    })
}
