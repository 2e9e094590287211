//! `adr-mvs eval`: scores predicted depth maps against a WHU-layout ground truth.
//!
//! Layout of `--pred`: it mirrors the GT's `Depths/` tree, one file per GT depth map,
//! `<pred>/Depths/<set>/<view>/<name>.pfm` (PFM, metres, as [`crate::pfm`] writes it) or, if no
//! PFM is there, `<pred>/Depths/<set>/<view>/<name>.png` (16-bit grey, metres * 64, the GT
//! format). `adr-mvs baseline` writes exactly this. `--gt` is a WHU-layout dataset root: every
//! `Depths/<set>/<view>/<name>.png` is scored, with `Cams/<set>/<view>/<name>.txt` giving that
//! view's `d_min`, `d_max` and interval. Metrics: [`crate::metrics`].

use crate::camera::read_whu_camera;
use crate::dataset::{load_depth_png, DepthMap, WhuLayout, DEPTHS_DIR};
use crate::error::{Result, SimError};
use crate::metrics::{
    image_metrics, mean_metrics, resize_bilinear, ImageMetrics, MeanMetrics, ScoreRange,
};
use crate::pfm;
use crate::seams::{seam_stats, CoreGrid, SeamStats};
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

/// Arguments of `adr-mvs eval`.
#[derive(Debug, clap::Args)]
#[command(after_help = "Layout: --pred mirrors the GT's Depths tree: \
    <pred>/Depths/<set>/<view>/<name>.pfm (PFM, metres) or .png (16-bit, metres*64). \
    Every GT depth <gt>/Depths/<set>/<view>/<name>.png is scored; its camera file \
    <gt>/Cams/<set>/<view>/<name>.txt gives d_min, d_max and the interval. A prediction of \
    another size (same aspect ratio) is resized bilinearly to the GT size. \
    Mask: GT finite and within [d_min, d_max] (Ada-MVS). MAE over masked pixels with \
    error < 100 intervals; fractions of masked pixels with error < 0.6 m and < 3 intervals; \
    per image, then the mean over images.")]
pub struct EvalArgs {
    /// Prediction root (holding Depths/<set>/<view>/<name>.pfm or .png).
    #[arg(long)]
    pub pred: PathBuf,
    /// Ground-truth WHU-layout dataset root (holding Depths/ and Cams/).
    #[arg(long)]
    pub gt: PathBuf,
    /// Also write the metrics as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Also write the per-image metrics as CSV to this file.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Score only the GT views that have a prediction (default: a missing one is an error).
    #[arg(long)]
    pub skip_missing: bool,
}

/// Run `adr-mvs eval`.
pub fn run(args: &EvalArgs) -> Result<()> {
    let report = evaluate(&args.pred, &args.gt, args.skip_missing)?;
    print!("{}", report_table(&report));
    if let Some(path) = &args.json {
        fs::write(path, report_json(&report)).map_err(|e| SimError::io(path, e))?;
    }
    if let Some(path) = &args.csv {
        fs::write(path, report_csv(&report)).map_err(|e| SimError::io(path, e))?;
    }
    Ok(())
}

/// One scored image.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalRow {
    /// `<set>/<view>/<name>`.
    pub name: String,
    /// Its metrics.
    pub metrics: ImageMetrics,
    /// Its seam measure, when the prediction has a tile grid beside it.
    pub seams: Option<SeamStats>,
}

/// The result of [`evaluate`].
#[derive(Debug, Clone, PartialEq)]
pub struct EvalReport {
    /// Per image, in set / view / name order.
    pub rows: Vec<EvalRow>,
    /// Mean over images.
    pub mean: MeanMetrics,
    /// GT views without a prediction (only with `skip_missing`).
    pub skipped: Vec<String>,
    /// GT views that have a prediction but could not be scored, with the error (only
    /// [`evaluate_lenient`]; [`evaluate`] fails instead).
    pub unscored: Vec<Unscored>,
    /// The seam measure pooled over the images that have a tile grid (`None` if none has).
    pub seams: Option<SeamStats>,
}

/// A GT view [`evaluate_lenient`] could not score, and why.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Unscored {
    /// `<set>/<view>/<name>`.
    pub view: String,
    /// The error, as printed.
    pub error: String,
}

/// A GT view found under `Depths/`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GtView {
    /// Set folder.
    pub set: String,
    /// View folder (a number).
    pub view: usize,
    /// File stem.
    pub name: String,
}

impl GtView {
    /// `<set>/<view>/<name>`.
    pub fn label(&self) -> String {
        format!("{}/{}/{}", self.set, self.view, self.name)
    }
}

/// Every `Depths/<set>/<view>/<name>.png` under `root`, sorted (sets by name, views by number,
/// names by text). Errors if `Depths/` is missing or holds no depth file.
pub fn gt_views(root: &Path) -> Result<Vec<GtView>> {
    let depths = root.join(DEPTHS_DIR);
    if !depths.is_dir() {
        return Err(SimError::missing(
            &depths,
            "the GT Depths folder of a WHU-layout dataset",
        ));
    }
    let mut out = Vec::new();
    for set in sorted_entries(&depths, true)? {
        let set_dir = depths.join(&set);
        let mut views: Vec<usize> = sorted_entries(&set_dir, true)?
            .iter()
            .filter_map(|v| v.parse().ok())
            .collect();
        views.sort_unstable();
        for view in views {
            let view_dir = set_dir.join(view.to_string());
            for file in sorted_entries(&view_dir, false)? {
                if let Some(name) = file.strip_suffix(".png") {
                    out.push(GtView {
                        set: set.clone(),
                        view,
                        name: name.to_string(),
                    });
                }
            }
        }
    }
    if out.is_empty() {
        return Err(SimError::missing(
            &depths,
            "GT depth files Depths/<set>/<view>/<name>.png",
        ));
    }
    Ok(out)
}

fn sorted_entries(dir: &Path, dirs: bool) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for entry in fs::read_dir(dir).map_err(|e| SimError::io(dir, e))? {
        let entry = entry.map_err(|e| SimError::io(dir, e))?;
        if entry.path().is_dir() == dirs {
            out.push(entry.file_name().to_string_lossy().into_owned());
        }
    }
    out.sort();
    Ok(out)
}

/// `<root>/Depths/<set>/<view>/<name>.<ext>`: where predictions live (the GT tree mirrored).
pub fn prediction_path(root: &Path, set: &str, view: usize, name: &str, ext: &str) -> PathBuf {
    root.join(DEPTHS_DIR)
        .join(set)
        .join(view.to_string())
        .join(format!("{name}.{ext}"))
}

/// `<root>/Tiles/<set>/<view>/<name>.txt`: the tile cores a run placed for a view
/// ([`crate::seams::CoreGrid`]).
pub fn core_grid_path(root: &Path, set: &str, view: usize, name: &str) -> PathBuf {
    root.join(TILES_DIR)
        .join(set)
        .join(view.to_string())
        .join(format!("{name}.txt"))
}

/// Folder of the tile grids under a prediction root.
pub const TILES_DIR: &str = "Tiles";

/// The prediction file of a view: the `.pfm`, else the `.png`, else `None`.
pub fn find_prediction(root: &Path, set: &str, view: usize, name: &str) -> Option<PathBuf> {
    ["pfm", "png"]
        .iter()
        .map(|ext| prediction_path(root, set, view, name, ext))
        .find(|p| p.is_file())
}

/// Loads a prediction: PFM (metres) or 16-bit PNG (metres * 64), by extension.
pub fn load_prediction(path: &Path) -> Result<DepthMap> {
    match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("pfm") => pfm::read(path),
        Some(e) if e.eq_ignore_ascii_case("png") => load_depth_png(path),
        _ => Err(SimError::format(
            path,
            "prediction must be a .pfm or a 16-bit .png depth map",
        )),
    }
}

/// Brings a prediction to the GT size: unchanged if equal, else bilinearly resized, provided
/// the aspect ratios agree within one pixel (a scaled prediction, not a different image).
pub fn prediction_at_gt_size(
    pred: &DepthMap,
    gt_width: usize,
    gt_height: usize,
    path: &Path,
) -> Result<Vec<f32>> {
    if pred.width == 0 || pred.height == 0 || pred.data.len() != pred.width * pred.height {
        return Err(SimError::format(
            path,
            format!("prediction has size {}x{}", pred.width, pred.height),
        ));
    }
    if (pred.width, pred.height) != (gt_width, gt_height) {
        // Width the prediction would have at the GT's aspect ratio.
        let expected_w = pred.height as f64 * gt_width as f64 / gt_height as f64;
        if (pred.width as f64 - expected_w).abs() > 1.0 {
            return Err(SimError::format(
                path,
                format!(
                    "size mismatch: prediction {}x{} is not a scaled {gt_width}x{gt_height} GT \
                     (aspect ratios differ)",
                    pred.width, pred.height
                ),
            ));
        }
    }
    resize_bilinear(&pred.data, pred.width, pred.height, gt_width, gt_height)
        .map_err(|e| SimError::format(path, format!("prediction {e}")))
}

/// Scores every GT view of `gt_root` against its prediction under `pred_root`. A GT view
/// without a prediction is an error, or with `skip_missing` listed in
/// [`EvalReport::skipped`]; any other failure (a GT, camera, prediction or tile grid that
/// cannot be read or does not fit) is an error naming the file.
pub fn evaluate(pred_root: &Path, gt_root: &Path, skip_missing: bool) -> Result<EvalReport> {
    evaluate_with(pred_root, gt_root, skip_missing, false)
}

/// [`evaluate`] with `skip_missing`, except that a view whose files cannot be read or scored
/// is listed in [`EvalReport::unscored`] with its error and the others are still scored:
/// what `adr-mvs run` uses, so one bad GT file does not cost the table and the JSON of the
/// whole run. Errors only where `Depths/` cannot be listed or nothing at all was found.
pub fn evaluate_lenient(pred_root: &Path, gt_root: &Path) -> Result<EvalReport> {
    evaluate_with(pred_root, gt_root, true, true)
}

fn evaluate_with(
    pred_root: &Path,
    gt_root: &Path,
    skip_missing: bool,
    lenient: bool,
) -> Result<EvalReport> {
    if !pred_root.join(DEPTHS_DIR).is_dir() {
        return Err(SimError::missing(
            pred_root.join(DEPTHS_DIR),
            "the prediction Depths folder (<pred>/Depths/<set>/<view>/<name>.pfm)",
        ));
    }
    let layout = WhuLayout::new(gt_root);
    let mut rows = Vec::new();
    let mut skipped = Vec::new();
    let mut unscored = Vec::new();
    for v in gt_views(gt_root)? {
        let Some(pred_path) = find_prediction(pred_root, &v.set, v.view, &v.name) else {
            if skip_missing {
                skipped.push(v.label());
                continue;
            }
            return Err(SimError::missing(
                prediction_path(pred_root, &v.set, v.view, &v.name, "pfm"),
                format!("the prediction for {} (.pfm or 16-bit .png)", v.label()),
            ));
        };
        match score_view(pred_root, &layout, &v, &pred_path) {
            Ok(row) => rows.push(row),
            Err(e) if lenient => unscored.push(Unscored {
                view: v.label(),
                error: e.to_string(),
            }),
            Err(e) => return Err(e),
        }
    }
    if rows.is_empty() && unscored.is_empty() {
        return Err(SimError::missing(
            pred_root.join(DEPTHS_DIR),
            "a prediction for at least one GT view",
        ));
    }
    let per_image: Vec<ImageMetrics> = rows.iter().map(|r| r.metrics).collect();
    let seams = rows
        .iter()
        .filter_map(|r| r.seams)
        .reduce(SeamStats::pooled);
    Ok(EvalReport {
        mean: mean_metrics(&per_image),
        rows,
        skipped,
        unscored,
        seams,
    })
}

/// One GT view scored against the prediction at `pred_path`.
fn score_view(
    pred_root: &Path,
    layout: &WhuLayout,
    v: &GtView,
    pred_path: &Path,
) -> Result<EvalRow> {
    let cam_path = layout.cam(&v.set, v.view, &v.name);
    if !cam_path.is_file() {
        return Err(SimError::missing(&cam_path, "the GT view's camera file"));
    }
    let cam = read_whu_camera(&cam_path)?;
    let gt_path = layout.depth(&v.set, v.view, &v.name);
    let gt = load_depth_png(&gt_path)?;
    let pred = load_prediction(pred_path)?;
    // Seams on the prediction as written (the grid's resolution), before any resize.
    let grid_path = core_grid_path(pred_root, &v.set, v.view, &v.name);
    let seams = if grid_path.is_file() {
        let grid = CoreGrid::read(&grid_path)?;
        Some(seam_stats(
            &pred.data,
            pred.width,
            pred.height,
            &grid,
            &grid_path,
        )?)
    } else {
        None
    };
    let pred = prediction_at_gt_size(&pred, gt.width, gt.height, pred_path)?;
    let range = ScoreRange {
        d_min: cam.d_min,
        d_max: cam.d_max,
        interval: cam.interval,
    };
    let metrics = image_metrics(&pred, &gt.data, &range)
        .map_err(|e| SimError::format(pred_path, format!("prediction {e}")))?;
    Ok(EvalRow {
        name: v.label(),
        metrics,
        seams,
    })
}

fn cell(v: f64, scale: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{:.*}", digits, v * scale)
    } else {
        "-".to_string()
    }
}

/// The on-screen table: one row per image, then the mean.
pub fn report_table(report: &EvalReport) -> String {
    let width = report
        .rows
        .iter()
        .map(|r| r.name.len())
        .max()
        .unwrap_or(0)
        .max(5);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<width$}  {:>9}  {:>9}  {:>9}  {:>13}",
        "image", "valid px", "MAE (m)", "<0.6m %", "<3-interval %"
    );
    let mut line = |name: &str, valid: String, m_mae: f64, m06: f64, m3: f64| {
        let _ = writeln!(
            s,
            "{name:<width$}  {valid:>9}  {:>9}  {:>9}  {:>13}",
            cell(m_mae, 1.0, 4),
            cell(m06, 100.0, 2),
            cell(m3, 100.0, 2)
        );
    };
    for r in &report.rows {
        let m = &r.metrics;
        line(
            &r.name,
            m.valid_pixels.to_string(),
            m.mae_m,
            m.within_0_6m,
            m.within_3_interval,
        );
    }
    let m = &report.mean;
    line(
        "mean",
        format!("{}/{}", m.scored_images, m.images),
        m.mae_m,
        m.within_0_6m,
        m.within_3_interval,
    );
    if m.mae_images < m.scored_images {
        let _ = writeln!(
            s,
            "MAE mean over {} of {} scored images: {} had no masked pixel within 100 intervals \
             (an all-invalid prediction), so their MAE is undefined",
            m.mae_images,
            m.scored_images,
            m.scored_images - m.mae_images
        );
    }
    if let Some(seams) = &report.seams {
        let _ = writeln!(
            s,
            "seams: mean depth step across tile borders {} m, elsewhere {} m, ratio {} \
             (1 = no visible seams)",
            cell(seams.border_step_m(), 1.0, 4),
            cell(seams.interior_step_m(), 1.0, 4),
            cell(seams.ratio(), 1.0, 3)
        );
    }
    if !report.skipped.is_empty() {
        let _ = writeln!(
            s,
            "skipped {} GT views without a prediction",
            report.skipped.len()
        );
    }
    for u in &report.unscored {
        let _ = writeln!(s, "not scored: {}: {}", u.view, u.error);
    }
    s
}

/// `v` where it is defined, `None` (JSON `null`) where it is not.
fn defined(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// One image's row of [`EvalJson`].
#[derive(Debug, serde::Serialize)]
pub struct ImageJson<'a> {
    /// `set/view/name` of the GT view.
    pub name: &'a str,
    /// Mean absolute error, metres.
    pub mae_m: Option<f64>,
    /// Share of masked pixels within 0.6 m.
    pub within_0_6m: Option<f64>,
    /// Share of masked pixels within 3 depth intervals.
    pub within_3_interval: Option<f64>,
    /// Masked (scored) pixels.
    pub valid_pixels: usize,
    /// This image's seam ratio (`null` without a tile grid).
    pub seam_ratio: Option<f64>,
}

/// The JSON form of an [`EvalReport`], keys in the order they are written.
#[derive(Debug, serde::Serialize)]
pub struct EvalJson<'a> {
    /// Mean over images of the per-image MAE, metres.
    pub mae_m: Option<f64>,
    /// Mean over images of the share within 0.6 m.
    pub within_0_6m: Option<f64>,
    /// Mean over images of the share within 3 intervals.
    pub within_3_interval: Option<f64>,
    /// Images scored.
    pub images_scored: usize,
    /// Images in the MAE mean (those with a defined MAE).
    pub images_with_mae: usize,
    /// Pooled seam ratio (border step / interior step).
    pub seam_ratio: Option<f64>,
    /// Pooled mean |depth step| across tile borders, metres.
    pub seam_border_step_m: Option<f64>,
    /// Pooled mean |depth step| between interior neighbours, metres.
    pub seam_interior_step_m: Option<f64>,
    /// Per-image rows.
    pub images: Vec<ImageJson<'a>>,
    /// GT views without a prediction.
    pub skipped: &'a [String],
    /// GT views with a prediction that could not be scored (left out when there are none).
    #[serde(skip_serializing_if = "<[_]>::is_empty")]
    pub unscored: &'a [Unscored],
}

impl<'a> EvalJson<'a> {
    /// The JSON form of `report`.
    pub fn new(report: &'a EvalReport) -> Self {
        let m = &report.mean;
        let seam = report.seams.unwrap_or_default();
        EvalJson {
            mae_m: defined(m.mae_m),
            within_0_6m: defined(m.within_0_6m),
            within_3_interval: defined(m.within_3_interval),
            images_scored: m.scored_images,
            images_with_mae: m.mae_images,
            seam_ratio: defined(seam.ratio()),
            seam_border_step_m: defined(seam.border_step_m()),
            seam_interior_step_m: defined(seam.interior_step_m()),
            images: report
                .rows
                .iter()
                .map(|r| ImageJson {
                    name: &r.name,
                    mae_m: defined(r.metrics.mae_m),
                    within_0_6m: defined(r.metrics.within_0_6m),
                    within_3_interval: defined(r.metrics.within_3_interval),
                    valid_pixels: r.metrics.valid_pixels,
                    seam_ratio: defined(r.seams.unwrap_or_default().ratio()),
                })
                .collect(),
            skipped: &report.skipped,
            unscored: &report.unscored,
        }
    }
}

/// `value` as pretty-printed JSON with a final newline.
pub(crate) fn json_text(value: &impl serde::Serialize) -> String {
    // Serialising plain structs of numbers, strings and options cannot fail.
    let mut text = serde_json::to_string_pretty(value).unwrap_or_default();
    text.push('\n');
    text
}

/// The report as JSON ([`EvalJson`]): `mae_m`, `within_0_6m`, `within_3_interval` (fractions;
/// `null` when undefined), `images_scored`, `images_with_mae` (those in the MAE mean), the
/// pooled seam measure `seam_ratio`, `seam_border_step_m`, `seam_interior_step_m` (`null`
/// without tile grids), `images` (rows with `name`, the three metrics, `valid_pixels` and the
/// image's `seam_ratio`) and `skipped`.
pub fn report_json(report: &EvalReport) -> String {
    json_text(&EvalJson::new(report))
}

/// Per-image CSV (`name,valid_pixels,mae_m,within_0_6m,within_3_interval`, empty cells where
/// undefined) with a final `mean` row.
pub fn report_csv(report: &EvalReport) -> String {
    let num = |v: f64| {
        if v.is_finite() {
            format!("{v}")
        } else {
            String::new()
        }
    };
    let mut s = String::from("name,valid_pixels,mae_m,within_0_6m,within_3_interval\n");
    for r in &report.rows {
        let m = &r.metrics;
        let name = if r.name.contains([',', '"']) {
            format!("\"{}\"", r.name.replace('"', "\"\""))
        } else {
            r.name.clone()
        };
        let _ = writeln!(
            s,
            "{name},{},{},{},{}",
            m.valid_pixels,
            num(m.mae_m),
            num(m.within_0_6m),
            num(m.within_3_interval)
        );
    }
    let m = &report.mean;
    let _ = writeln!(
        s,
        "mean,,{},{},{}",
        num(m.mae_m),
        num(m.within_0_6m),
        num(m.within_3_interval)
    );
    s
}
