//! `adr-mvs baseline`: runs the scaled mono prior or the plane sweep over a WHU-layout dataset
//! and writes depth maps that `adr-mvs eval` reads.
//!
//! Outputs under `--out` (every reference view of the dataset):
//! - `Depths/<set>/<view>/<name>.pfm`: depth in metres (the layout `eval --pred` reads);
//! - `Confidence/<set>/<view>/<name>.pfm`: sweep confidence in `[0, 1]` (sweep only);
//! - `Pictures/<set>/<view>/<name>_depth.png` (viridis over the view's `[d_min, d_max]`),
//!   `_error.png` (|e - g| over `[0, 2 m]`, where GT exists), `_confidence.png` (sweep);
//! - with `--ply`: `Points/<set>/<view>/<name>.ply`, the depth back-projected to world
//!   coordinates, coloured by the image.
//!
//! When the dataset has GT depth, the metrics table of `eval` is printed at the end.

use crate::baseline::prior::scale_prior;
use crate::baseline::sweep::{plane_sweep, GrayView, SweepParams};
use crate::baseline::to_gray;
use crate::cli::eval::{evaluate, prediction_path, report_table};
use crate::dataset::{write_image_png, Dataset, DepthMap, ViewRecord};
use crate::error::{Result, SimError};
use crate::legend::{with_legend, Legend, Scale};
use crate::metrics::{in_mask, ScoreRange};
use crate::pfm;
use crate::pictures::{
    confidence_picture, depth_picture, error_picture, percentile_range, RgbImage,
};
use crate::pointcloud::{back_project, write_ply, PlyFormat};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Fixed scale of the error pictures, metres (error 0 = dark, >= 2 m = yellow).
pub const ERROR_PICTURE_SCALE_M: f64 = 2.0;

/// Which baseline to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BaselineKind {
    /// The mono depth prior scaled to the predefined range (docs/architecture.md A5).
    Prior,
    /// A classic ZNCC plane sweep over the predefined range.
    Sweep,
}

impl BaselineKind {
    /// The method's name in picture titles.
    pub const fn name(self) -> &'static str {
        match self {
            BaselineKind::Prior => "scaled mono prior",
            BaselineKind::Sweep => "plane sweep",
        }
    }
}

/// Arguments of `adr-mvs baseline`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Writes <out>/Depths/<set>/<view>/<name>.pfm per reference view (the \
    layout `adr-mvs eval --pred` reads), pictures under <out>/Pictures, sweep confidence under \
    <out>/Confidence, and with --ply point clouds under <out>/Points. If the dataset has GT \
    depth, prints the eval table."
)]
pub struct BaselineArgs {
    /// Which baseline.
    #[arg(long, value_enum)]
    pub kind: BaselineKind,
    /// WHU-layout dataset root (Images/, Cams/, MonoDepths/ for the prior, Depths/ optional).
    #[arg(long)]
    pub data: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Views per sample for the sweep (reference included).
    #[arg(long, default_value_t = 3)]
    pub views: usize,
    /// Depth planes for the sweep; 0 = automatic (about 0.5 px per plane).
    #[arg(long, default_value_t = 0)]
    pub planes: usize,
    /// ZNCC window size (odd).
    #[arg(long, default_value_t = 9)]
    pub window: usize,
    /// Sweep: pixels whose best cost 1 - ZNCC is above this are filled from neighbours.
    #[arg(long, default_value_t = SweepParams::default().max_cost)]
    pub max_cost: f32,
    /// Sweep: pixels whose confidence 1 - best/second is below this are filled.
    #[arg(long, default_value_t = SweepParams::default().min_confidence)]
    pub min_confidence: f32,
    /// Worker threads for the sweep (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Skip the PNG pictures.
    #[arg(long)]
    pub no_pictures: bool,
    /// Also write PLY point clouds.
    #[arg(long)]
    pub ply: bool,
}

/// Run `adr-mvs baseline`.
pub fn run(args: &BaselineArgs) -> Result<()> {
    if args.window.is_multiple_of(2) {
        return Err(SimError::Usage(format!(
            "--window must be odd, got {}",
            args.window
        )));
    }
    let views = match args.kind {
        BaselineKind::Prior => 1,
        BaselineKind::Sweep => args.views,
    };
    let dataset = Dataset::open(&args.data, views)?;
    crate::dataset::check_writable(&args.out)?;
    let mut params = SweepParams {
        planes: args.planes,
        radius: args.window / 2,
        max_cost: args.max_cost,
        min_confidence: args.min_confidence,
        ..SweepParams::default()
    };
    if let Some(t) = args.threads {
        params.threads = t.max(1);
    }
    let started = Instant::now();
    let mut has_gt = true;
    let mut done = std::collections::HashSet::new();
    for sample in &dataset.samples {
        let r = &sample.reference;
        if !done.insert((r.set.clone(), r.view, r.name.clone())) {
            continue; // the same reference in two pair entries
        }
        let t0 = Instant::now();
        let (depth, confidence, note) = match args.kind {
            BaselineKind::Prior => (prior_depth(r)?, None, String::new()),
            BaselineKind::Sweep => {
                let (d, c, planes) = sweep_depth(r, &sample.sources, &params)?;
                (d, Some(c), format!(", {planes} planes"))
            }
        };
        write_outputs(args, r, &depth, confidence.as_ref())?;
        has_gt &= r.depth.is_some();
        println!(
            "{}/{}/{}: {:.2} s{note}",
            r.set,
            r.view,
            r.name,
            t0.elapsed().as_secs_f64()
        );
    }
    println!(
        "{} views in {:.1} s -> {}",
        done.len(),
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    if has_gt {
        let report = evaluate(&args.out, &args.data, true)?;
        print!("{}", report_table(&report));
    }
    Ok(())
}

/// The scaled mono prior of a view.
pub fn prior_depth(view: &ViewRecord) -> Result<DepthMap> {
    let prior = view.load_mono_depth()?;
    Ok(DepthMap {
        width: prior.width,
        height: prior.height,
        data: scale_prior(&prior.data, view.d_min, view.d_max),
    })
}

/// The plane-sweep depth and confidence of a reference view against its sources.
pub fn sweep_depth(
    reference: &ViewRecord,
    sources: &[ViewRecord],
    params: &SweepParams,
) -> Result<(DepthMap, DepthMap, usize)> {
    if reference.d_min <= 0.0 {
        return Err(SimError::format(
            &reference.cam,
            format!(
                "the plane sweep needs d_min > 0, the camera says {}",
                reference.d_min
            ),
        ));
    }
    let ref_gray = to_gray(&reference.load_image()?);
    let src_gray = sources
        .iter()
        .map(|s| s.load_image().map(|img| to_gray(&img)))
        .collect::<Result<Vec<_>>>()?;
    let ref_view = gray_view(reference, &ref_gray);
    let src_views: Vec<GrayView<'_>> = sources
        .iter()
        .zip(&src_gray)
        .map(|(rec, g)| gray_view(rec, g))
        .collect();
    let out = plane_sweep(
        &ref_view,
        &src_views,
        reference.d_min,
        reference.d_max,
        params,
    )?;
    let map = |data: Vec<f32>| DepthMap {
        width: reference.width,
        height: reference.height,
        data,
    };
    Ok((map(out.depth), map(out.confidence), out.planes))
}

fn gray_view<'a>(rec: &ViewRecord, gray: &'a [f32]) -> GrayView<'a> {
    GrayView {
        gray,
        width: rec.width,
        height: rec.height,
        camera: rec.camera,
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

/// What [`write_depth_pictures`] drew.
pub struct DepthPictures {
    /// The depth on [`DepthPictures::scale`], without its legend.
    pub depth: RgbImage,
    /// The GT depth on the same scale, where the view has GT.
    pub gt: Option<RgbImage>,
    /// |e - g| over the benchmark mask on `[0, ERROR_PICTURE_SCALE_M]`, where the view has GT.
    pub error: Option<RgbImage>,
    /// The depth scale, metres: the 1-99 % range of the GT's valid pixels where there is GT
    /// (so every method's pictures of a view share it), else of the depth itself, else the
    /// view's `[d_min, d_max]`.
    pub scale: (f64, f64),
}

/// Percentiles of a view's depth pictures' colour range.
pub const DEPTH_PICTURE_PERCENTILES: (f64, f64) = (1.0, 99.0);

/// `set/view/name` of a view, for picture titles.
pub fn view_label(view: &ViewRecord) -> String {
    format!("{}/{}/{}", view.set, view.view, view.name)
}

/// `Pictures/<set>/<view>/<name>_depth.png` of `depth` (titled with `method`) on the view's
/// depth scale ([`DepthPictures::scale`]) and, where the view has GT depth, `_error.png`
/// (|e - g| over the benchmark mask, on the fixed scale every view and method shares), each
/// with a title and a colour bar ([`crate::legend`]); returns the pictures without legends
/// (and the GT on the same scale) for panels.
pub fn write_depth_pictures(
    out: &Path,
    view: &ViewRecord,
    depth: &DepthMap,
    method: &str,
) -> Result<DepthPictures> {
    let (w, h) = (depth.width, depth.height);
    let gt = match view.depth {
        Some(_) => Some(view.load_depth()?),
        None => None,
    };
    let scale = gt
        .as_ref()
        .and_then(|g| percentile_range(&g.data, DEPTH_PICTURE_PERCENTILES))
        .or_else(|| percentile_range(&depth.data, DEPTH_PICTURE_PERCENTILES))
        .unwrap_or((view.d_min, view.d_max));
    let label = view_label(view);
    let pic = depth_picture(&depth.data, w, h, scale.0, scale.1)?;
    let legend = Legend {
        title: format!("depth, {method} - {label}"),
        unit: "m",
        lo: scale.0,
        hi: scale.1,
        scale: Scale::Linear,
    };
    write_image_png(
        &output_path(out, "Pictures", view, "_depth.png"),
        &with_legend(&pic, &legend),
    )?;
    let mut pictures = DepthPictures {
        depth: pic,
        gt: None,
        error: None,
        scale,
    };
    if let Some(gt) = gt {
        let range = ScoreRange {
            d_min: view.d_min,
            d_max: view.d_max,
            interval: view.interval,
        };
        let pic = error_picture(&depth.data, &gt.data, w, h, ERROR_PICTURE_SCALE_M, |g| {
            in_mask(g, &range)
        })?;
        let legend = Legend {
            title: format!("|error|, {method} - {label}"),
            unit: "m",
            lo: 0.0,
            hi: ERROR_PICTURE_SCALE_M,
            scale: Scale::Linear,
        };
        write_image_png(
            &output_path(out, "Pictures", view, "_error.png"),
            &with_legend(&pic, &legend),
        )?;
        pictures.error = Some(pic);
        pictures.gt = Some(depth_picture(&gt.data, w, h, scale.0, scale.1)?);
    }
    Ok(pictures)
}

/// [`confidence_picture`] with its title and colour bar.
pub fn confidence_with_legend(pic: &RgbImage, view: &ViewRecord, method: &str) -> RgbImage {
    with_legend(
        pic,
        &Legend {
            title: format!("confidence, {method} - {}", view_label(view)),
            unit: "",
            lo: 0.0,
            hi: 1.0,
            scale: Scale::Linear,
        },
    )
}

fn write_outputs(
    args: &BaselineArgs,
    view: &ViewRecord,
    depth: &DepthMap,
    confidence: Option<&DepthMap>,
) -> Result<()> {
    let out = &args.out;
    write_pfm(
        &prediction_path(out, &view.set, view.view, &view.name, "pfm"),
        depth,
    )?;
    if let Some(c) = confidence {
        write_pfm(&output_path(out, "Confidence", view, ".pfm"), c)?;
    }
    let (w, h) = (depth.width, depth.height);
    if !args.no_pictures {
        let _ = write_depth_pictures(out, view, depth, args.kind.name())?;
        if let Some(c) = confidence {
            let pic = confidence_picture(&c.data, w, h)?;
            write_image_png(
                &output_path(out, "Pictures", view, "_confidence.png"),
                &confidence_with_legend(&pic, view, args.kind.name()),
            )?;
        }
    }
    if args.ply {
        let image = view.load_image()?;
        let points = back_project(depth, &view.camera, Some(&image), |d| d > 0.0)?;
        let path = output_path(out, "Points", view, ".ply");
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| SimError::io(parent, e))?;
        }
        write_ply(&path, &points, PlyFormat::BinaryLittleEndian)?;
    }
    Ok(())
}
