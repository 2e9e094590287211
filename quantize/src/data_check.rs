//! `quantize check --data`: a quantised blob against its reference on a dataset, end to end.
//!
//! Both models run over the same reference views exactly as `adr-mvs run` runs them (host-sim's
//! loader, tiles in one fixed arena per worker, blending, invalid marking), one view at a
//! time; per view the quantised model's depth (D_ref) and confidence are compared with the
//! reference's pixel by pixel (percentiles of |delta|) and, where the dataset has ground
//! truth, both are scored as `adr-mvs eval` scores them (MAE, < 0.6 m, < 3 intervals).

use crate::layer_check::{compare_view_layers, LayerCheck};
use adr_mvs_host_sim::cli::run::run_view;
use adr_mvs_host_sim::dataset::{Dataset, Sample};
use adr_mvs_host_sim::metrics::{image_metrics, ImageMetrics, ScoreRange};
use adr_mvs_host_sim::tiling::{ModelBlob, RunMemory, Stitched, TileConfig};
use adr_mvs_host_sim::SimError;
use adr_mvs_kernel::net::NetworkWeights;
use serde_json::json;
use std::fmt::Write as _;

/// Percentiles of `|delta|` reported per view.
pub const PERCENTILES: [f64; 3] = [50.0, 90.0, 99.0];

/// One view's comparison.
#[derive(Debug, Clone)]
pub struct ViewDelta {
    /// `set/view/name`.
    pub view: String,
    /// Pixels compared (finite and valid in both depth maps).
    pub pixels: usize,
    /// Pixels valid in one map and invalid (0 or not finite) in the other.
    pub validity_changed: usize,
    /// |quantised - reference| D_ref percentiles ([`PERCENTILES`]), metres.
    pub depth_delta_m: [f64; 3],
    /// Largest |quantised - reference| D_ref, metres.
    pub depth_delta_max_m: f64,
    /// Mean |quantised - reference| D_ref, metres.
    pub depth_delta_mean_m: f64,
    /// |quantised - reference| confidence percentiles.
    pub confidence_delta: [f64; 3],
    /// Scores against GT (reference, quantised) where the view has GT.
    pub gt: Option<(ImageMetrics, ImageMetrics)>,
}

/// The whole comparison.
#[derive(Debug, Clone)]
pub struct DataCheck {
    /// Per view, in dataset order.
    pub views: Vec<ViewDelta>,
    /// The per-layer activation comparison over the same views (`None` when skipped).
    pub layers: Option<LayerCheck>,
}

/// The `p`-th percentile (nearest rank) of `v`, sorted here; NaN for an empty slice.
fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

fn percentiles(mut v: Vec<f64>) -> [f64; 3] {
    v.sort_by(f64::total_cmp);
    PERCENTILES.map(|p| percentile(&v, p))
}

fn valid(d: f32) -> bool {
    d.is_finite() && d > 0.0
}

/// Compares one view's two runs.
pub fn compare_view(
    sample: &Sample,
    reference: &Stitched,
    quantised: &Stitched,
) -> Result<ViewDelta, SimError> {
    let r = &sample.reference;
    let view = format!("{}/{}/{}", r.set, r.view, r.name);
    if reference.depth_ref.len() != quantised.depth_ref.len() {
        return Err(SimError::Usage(format!(
            "{view}: the two runs wrote maps of different sizes"
        )));
    }
    let mut deltas = Vec::with_capacity(reference.depth_ref.len());
    let mut validity_changed = 0;
    for (&a, &b) in reference.depth_ref.iter().zip(&quantised.depth_ref) {
        match (valid(a), valid(b)) {
            (true, true) => deltas.push((f64::from(b) - f64::from(a)).abs()),
            (false, false) => {}
            _ => validity_changed += 1,
        }
    }
    let pixels = deltas.len();
    let depth_delta_max_m = deltas.iter().copied().fold(0.0, f64::max);
    let depth_delta_mean_m = if pixels == 0 {
        f64::NAN
    } else {
        deltas.iter().sum::<f64>() / pixels as f64
    };
    let conf: Vec<f64> = reference
        .confidence
        .iter()
        .zip(&quantised.confidence)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(&a, &b)| (f64::from(b) - f64::from(a)).abs())
        .collect();
    let gt = match &r.depth {
        None => None,
        Some(_) => {
            let gt = r.load_depth()?;
            let range = ScoreRange {
                d_min: r.d_min,
                d_max: r.d_max,
                interval: r.interval,
            };
            let score = |pred: &[f32]| {
                image_metrics(pred, &gt.data, &range)
                    .map_err(|e| SimError::Usage(format!("{view}: GT {e}")))
            };
            Some((score(&reference.depth_ref)?, score(&quantised.depth_ref)?))
        }
    };
    Ok(ViewDelta {
        view,
        pixels,
        validity_changed,
        depth_delta_m: percentiles(deltas),
        depth_delta_max_m,
        depth_delta_mean_m,
        confidence_delta: percentiles(conf),
        gt,
    })
}

/// How many tiles per view the per-layer comparison runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LayerTiles {
    /// None: the per-layer table is skipped.
    Skip,
    /// Every tile of every view.
    All,
    /// At most this many per view, spread evenly over the grid.
    AtMost(usize),
}

/// Runs `reference` and `quantised` over at most `max_views` samples of `dataset` with
/// `tiles` and `threads`, comparing each view as it finishes, then (unless `layer_tiles`
/// skips it) compares their activations tile by tile ([`crate::layer_check`]).
///
/// # Errors
/// The first view that fails to load or run, named.
pub fn run_check(
    reference: &ModelBlob,
    quantised: &ModelBlob,
    dataset: &Dataset,
    max_views: Option<usize>,
    tiles: &TileConfig,
    threads: usize,
    layer_tiles: LayerTiles,
) -> Result<DataCheck, SimError> {
    let ref_w = reference.weights()?;
    let q_w = quantised.weights()?;
    if reference.config()? != quantised.config()? {
        return Err(SimError::Usage(format!(
            "{} and {} are different network configurations",
            reference.source.display(),
            quantised.source.display()
        )));
    }
    let samples = || dataset.samples.iter().take(max_views.unwrap_or(usize::MAX));
    let mut views = Vec::new();
    let mut memory = RunMemory::default();
    for sample in samples() {
        let a = run_view(&mut memory, &ref_w, sample, tiles, threads)?;
        views.extend(against_reference(
            &q_w,
            std::slice::from_ref(sample),
            std::slice::from_ref(&a),
            tiles,
            threads,
        )?);
    }
    let limit = match layer_tiles {
        LayerTiles::Skip => {
            return Ok(DataCheck {
                views,
                layers: None,
            })
        }
        LayerTiles::All => None,
        LayerTiles::AtMost(n) => Some(n),
    };
    let mut per_tile = Vec::new();
    for sample in samples() {
        let r = &sample.reference;
        eprintln!("{}/{}/{}: per-layer comparison", r.set, r.view, r.name);
        per_tile.extend(compare_view_layers(
            (&ref_w, &q_w),
            sample,
            tiles,
            limit,
            threads,
        )?);
    }
    Ok(DataCheck {
        views,
        layers: Some(LayerCheck::from_tiles(&per_tile)),
    })
}

/// The reference model's runs of `samples`, for comparing several quantised models with
/// [`against_reference`] without rerunning it.
///
/// # Errors
/// The first view that fails to load or run, named.
pub fn reference_runs(
    reference: &NetworkWeights<'_>,
    samples: &[Sample],
    tiles: &TileConfig,
    threads: usize,
) -> Result<Vec<Stitched>, SimError> {
    let mut memory = RunMemory::default();
    samples
        .iter()
        .map(|s| run_view(&mut memory, reference, s, tiles, threads))
        .collect()
}

/// `quantised` run over `samples` and compared view by view with the reference's `runs` (in
/// the same order).
///
/// # Errors
/// As [`reference_runs`]; `Usage` if the counts differ.
pub fn against_reference(
    quantised: &NetworkWeights<'_>,
    samples: &[Sample],
    runs: &[Stitched],
    tiles: &TileConfig,
    threads: usize,
) -> Result<Vec<ViewDelta>, SimError> {
    if samples.len() != runs.len() {
        return Err(SimError::Usage(format!(
            "{} reference runs for {} views",
            runs.len(),
            samples.len()
        )));
    }
    let mut memory = RunMemory::default();
    samples
        .iter()
        .zip(runs)
        .map(|(s, a)| {
            let b = run_view(&mut memory, quantised, s, tiles, threads)?;
            compare_view(s, a, &b)
        })
        .collect()
}

/// [`DataCheck::mean_delta_cm`] of `views`.
pub fn mean_delta_cm(views: &[ViewDelta]) -> f64 {
    mean_of(views, |v| Some(v.depth_delta_mean_m * 100.0))
}

/// [`DataCheck::mae_delta_cm`] of `views`.
pub fn mae_delta_cm(views: &[ViewDelta]) -> f64 {
    mean_of(views, |v| {
        v.gt.as_ref().map(|(a, b)| (b.mae_m - a.mae_m) * 100.0)
    })
}

/// Mean of `f` over the views where it is finite (NaN if none).
fn mean_of(views: &[ViewDelta], f: impl Fn(&ViewDelta) -> Option<f64>) -> f64 {
    let v: Vec<f64> = views
        .iter()
        .filter_map(f)
        .filter(|x| x.is_finite())
        .collect();
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

impl DataCheck {
    /// Mean over views of the MAE change (quantised - reference) against GT, centimetres.
    pub fn mae_delta_cm(&self) -> f64 {
        mae_delta_cm(&self.views)
    }

    /// The mean over views of the mean |depth delta| per pixel, centimetres: the change no
    /// cancellation between pixels hides.
    pub fn mean_delta_cm(&self) -> f64 {
        mean_delta_cm(&self.views)
    }

    /// The largest per-view 99th percentile of |depth delta|, centimetres.
    pub fn worst_p99_cm(&self) -> f64 {
        self.views
            .iter()
            .map(|v| v.depth_delta_m[2] * 100.0)
            .fold(0.0, f64::max)
    }

    /// The table: one row per view and the means.
    pub fn render(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "{:<22} {:>9} {:>8} {:>8} {:>8} {:>9} {:>9} {:>10} {:>10} {:>9}",
            "view",
            "pixels",
            "p50 cm",
            "p90 cm",
            "p99 cm",
            "max cm",
            "conf p99",
            "MAE ref m",
            "MAE q m",
            "<0.6m d"
        );
        for v in &self.views {
            let (mae_a, mae_b, near) = match &v.gt {
                Some((a, b)) => (
                    format!("{:.4}", a.mae_m),
                    format!("{:.4}", b.mae_m),
                    format!("{:+.4}", b.within_0_6m - a.within_0_6m),
                ),
                None => ("-".into(), "-".into(), "-".into()),
            };
            let _ = writeln!(
                out,
                "{:<22} {:>9} {:>8.3} {:>8.3} {:>8.3} {:>9.3} {:>9.5} {:>10} {:>10} {:>9}",
                v.view,
                v.pixels,
                v.depth_delta_m[0] * 100.0,
                v.depth_delta_m[1] * 100.0,
                v.depth_delta_m[2] * 100.0,
                v.depth_delta_max_m * 100.0,
                v.confidence_delta[2],
                mae_a,
                mae_b,
                near
            );
        }
        let _ = writeln!(
            out,
            "mean MAE change {:+.3} cm (quantised - reference); mean |delta| {:.3} cm; worst \
             p99 |delta| {:.3} cm; {} pixel(s) valid in one run only",
            self.mae_delta_cm(),
            self.mean_delta_cm(),
            self.worst_p99_cm(),
            self.views.iter().map(|v| v.validity_changed).sum::<usize>()
        );
        if let Some(layers) = &self.layers {
            let _ = writeln!(
                out,
                "\nper intermediate, quantised against reference over {} tile(s), network order:",
                layers.tiles
            );
            out.push_str(&layers.render());
        }
        out
    }

    /// The same as JSON.
    pub fn to_json(&self) -> serde_json::Value {
        let views: Vec<serde_json::Value> = self
            .views
            .iter()
            .map(|v| {
                let gt = v.gt.as_ref().map(|(a, b)| {
                    json!({
                        "reference": {"mae_m": a.mae_m, "within_0_6m": a.within_0_6m, "within_3_intervals": a.within_3_interval},
                        "quantised": {"mae_m": b.mae_m, "within_0_6m": b.within_0_6m, "within_3_intervals": b.within_3_interval},
                    })
                });
                json!({
                    "view": v.view,
                    "pixels": v.pixels,
                    "validity_changed": v.validity_changed,
                    "depth_delta_m": {"p50": v.depth_delta_m[0], "p90": v.depth_delta_m[1], "p99": v.depth_delta_m[2], "max": v.depth_delta_max_m, "mean": v.depth_delta_mean_m},
                    "confidence_delta": {"p50": v.confidence_delta[0], "p90": v.confidence_delta[1], "p99": v.confidence_delta[2]},
                    "gt": gt,
                })
            })
            .collect();
        json!({
            "views": views,
            "mae_delta_cm": self.mae_delta_cm(),
            "worst_p99_delta_cm": self.worst_p99_cm(),
            "mean_abs_delta_cm": self.mean_delta_cm(),
            "layers": self.layers.as_ref().map(LayerCheck::to_json),
        })
    }
}
