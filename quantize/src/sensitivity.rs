//! Per-layer sensitivity and mixed precision (`quantize sensitivity`, `quantize convert
//! --keep-auto`).
//!
//! A layer's sensitivity is what quantising it alone does to the depth: a blob with that
//! layer's weight tensors in the asked dtype and every other tensor in f32 runs over the
//! dataset exactly as `adr-mvs run` runs it (tiles, blending), and its D_ref is compared with
//! the all-f32 reference's, pixel by pixel (mean |delta|, the 99th percentile) and against GT
//! where there is one (the MAE change). A layer here is what the network computes in one
//! step ([`layer_group`]): one convolution with its offset convolution, one attention block,
//! the whole FPN, the view-weight net, the refinement.
//!
//! `--keep-auto BUDGET_CM` starts from the all-quantised blob and keeps the most sensitive
//! layers (by mean |delta|) in the keep dtype one at a time, measuring the mixed blob end to
//! end after each, until its mean |delta| over the views is within the budget (or nothing is
//! left to keep). The budget is on the mean per-pixel change rather than on the MAE change,
//! which errors of both signs can cancel.

use crate::convert::{convert, convert_with, dtype_name, storage_dtype, ConvertError, Precision};
use crate::data_check::{
    against_reference, mae_delta_cm, mean_delta_cm, reference_runs, ViewDelta,
};
use crate::float::FloatModel;
use adr_mvs_host_sim::dataset::Sample;
use adr_mvs_host_sim::tiling::{ModelBlob, Stitched, TileConfig};
use adr_mvs_host_sim::SimError;
use adr_mvs_kernel::weights::DType;
use serde_json::json;
use std::fmt::{self, Write as _};
use std::path::Path;

/// The layer a tensor belongs to for sensitivity and `--keep`: `fpn`, `view_weight` and
/// `ndr` whole; a DRP's `stage{k}.drp.{mfe,dpm1,dpm2}`; a U-Net layer's
/// `stage{k}.reg.{convN,prob}` (its offset convolution with it); otherwise the name up to
/// its last two components' parent (`a.b.weight` -> `a.b`).
pub fn layer_group(name: &str) -> String {
    let parts: Vec<&str> = name.split('.').collect();
    match parts.as_slice() {
        ["fpn" | "view_weight" | "ndr", ..] => parts[0].to_string(),
        [stage, "drp", block, ..] | [stage, "reg", block, ..] => {
            format!("{stage}.{}.{block}", parts[1])
        }
        [.., _last] if parts.len() > 1 => parts[..parts.len() - 1].join("."),
        _ => name.to_string(),
    }
}

/// Where a [`layer_group`] runs in the network, as a sort key: the FPN, then per stage the
/// DRP's blocks, the view weights (stage 1's cost) and the U-Net layers in run order, then
/// the refinement; anything else last.
pub fn network_order(layer: &str) -> (usize, usize, usize) {
    const UNET: [&str; 11] = [
        "conv0", "conv1", "conv2", "conv3", "conv4", "conv5", "conv6", "conv7", "conv9", "conv11",
        "prob",
    ];
    const DRP: [&str; 3] = ["mfe", "dpm1", "dpm2"];
    let parts: Vec<&str> = layer.split('.').collect();
    let stage = |s: &str| {
        s.strip_prefix("stage")
            .and_then(|k| k.parse::<usize>().ok())
            .unwrap_or(9)
    };
    let at = |names: &[&str], n: &str| names.iter().position(|&m| m == n).unwrap_or(99);
    match parts.as_slice() {
        ["fpn", ..] => (0, 0, 0),
        ["view_weight", ..] => (1, 1, 0),
        ["ndr", ..] => (8, 0, 0),
        [s, "drp", b, ..] => (stage(s), 0, at(&DRP, b)),
        [s, "reg", b, ..] => (stage(s), 2, at(&UNET, b)),
        _ => (9, 0, 0),
    }
}

/// The layers of `model` that `dtype` would change (some weight tensor not kept in f32 by
/// [`storage_dtype`]), in network order ([`network_order`]), with their tensor and value
/// counts.
pub fn quantisable_layers(model: &FloatModel, dtype: DType) -> Vec<(String, usize, usize)> {
    let mut out: Vec<(String, usize, usize)> = Vec::new();
    for t in &model.tensors {
        if storage_dtype(dtype, &t.name, &t.shape) == DType::F32 {
            continue;
        }
        let g = layer_group(&t.name);
        match out.iter_mut().find(|(n, _, _)| *n == g) {
            Some((_, tensors, values)) => {
                *tensors += 1;
                *values += t.data.len();
            }
            None => out.push((g, 1, t.data.len())),
        }
    }
    // Stable: layers the order does not know keep the export's order.
    out.sort_by_key(|(g, _, _)| network_order(g));
    out
}

/// Why a sensitivity run or `--keep-auto` failed.
#[derive(Debug)]
#[non_exhaustive]
pub enum SensitivityError {
    /// A blob could not be written.
    Convert(ConvertError),
    /// A view could not be loaded or run.
    Run(SimError),
}

impl fmt::Display for SensitivityError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SensitivityError::Convert(e) => write!(f, "convert: {e}"),
            SensitivityError::Run(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for SensitivityError {}

impl From<ConvertError> for SensitivityError {
    fn from(e: ConvertError) -> Self {
        SensitivityError::Convert(e)
    }
}

impl From<SimError> for SensitivityError {
    fn from(e: SimError) -> Self {
        SensitivityError::Run(e)
    }
}

/// What one blob did to the depth, over the views.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EndToEnd {
    /// Mean over views of the mean |delta D_ref| per pixel, cm.
    pub mean_delta_cm: f64,
    /// Mean MAE change against GT, cm (NaN without GT).
    pub mae_delta_cm: f64,
    /// The largest per-view 99th percentile of |delta D_ref|, cm.
    pub worst_p99_cm: f64,
}

impl EndToEnd {
    fn of(views: &[ViewDelta]) -> Self {
        EndToEnd {
            mean_delta_cm: mean_delta_cm(views),
            mae_delta_cm: mae_delta_cm(views),
            worst_p99_cm: views
                .iter()
                .map(|v| v.depth_delta_m[2] * 100.0)
                .fold(0.0, f64::max),
        }
    }

    fn json(&self) -> serde_json::Value {
        let finite = |v: f64| v.is_finite().then_some(v);
        json!({
            "mean_abs_delta_cm": finite(self.mean_delta_cm),
            "mae_delta_cm": finite(self.mae_delta_cm),
            "worst_p99_delta_cm": finite(self.worst_p99_cm),
        })
    }
}

/// One layer quantised alone.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerSensitivity {
    /// The layer ([`layer_group`]).
    pub layer: String,
    /// Its weight tensors that change dtype.
    pub tensors: usize,
    /// Their values.
    pub values: usize,
    /// What quantising it alone did.
    pub effect: EndToEnd,
}

/// The sensitivity table.
#[derive(Debug, Clone, PartialEq)]
pub struct Sensitivity {
    /// The dtype each layer was quantised to.
    pub dtype: DType,
    /// Views compared.
    pub views: usize,
    /// Per layer, in network order.
    pub layers: Vec<LayerSensitivity>,
}

impl Sensitivity {
    /// Layer indices, most sensitive (largest mean |delta|) first; ties keep network order.
    pub fn ranking(&self) -> Vec<usize> {
        let mut order: Vec<usize> = (0..self.layers.len()).collect();
        order.sort_by(|&a, &b| {
            let (x, y) = (
                self.layers[a].effect.mean_delta_cm,
                self.layers[b].effect.mean_delta_cm,
            );
            y.total_cmp(&x).then(a.cmp(&b))
        });
        order
    }

    /// The table, in network order, with each layer's rank.
    pub fn render(&self) -> String {
        let mut rank = vec![0; self.layers.len()];
        for (r, &i) in self.ranking().iter().enumerate() {
            rank[i] = r + 1;
        }
        let mut out = String::new();
        let _ = writeln!(
            out,
            "each layer alone in {} (every other tensor f32), over {} view(s):",
            dtype_name(self.dtype),
            self.views
        );
        let _ = writeln!(
            out,
            "{:<22} {:>5} {:>8} {:>10} {:>12} {:>11} {:>11}",
            "layer", "rank", "tensors", "values", "mean |d| cm", "p99 cm", "MAE d cm"
        );
        for (l, r) in self.layers.iter().zip(&rank) {
            let _ = writeln!(
                out,
                "{:<22} {:>5} {:>8} {:>10} {:>12.4} {:>11.3} {:>+11.4}",
                l.layer,
                r,
                l.tensors,
                l.values,
                l.effect.mean_delta_cm,
                l.effect.worst_p99_cm,
                l.effect.mae_delta_cm
            );
        }
        out
    }

    /// The same as JSON.
    pub fn to_json(&self) -> serde_json::Value {
        let rank = self.ranking();
        json!({
            "dtype": dtype_name(self.dtype),
            "views": self.views,
            "layers": self.layers.iter().map(|l| json!({
                "layer": l.layer,
                "tensors": l.tensors,
                "values": l.values,
                "alone": l.effect.json(),
            })).collect::<Vec<_>>(),
            "most_sensitive_first": rank.iter().map(|&i| &self.layers[i].layer).collect::<Vec<_>>(),
        })
    }
}

/// A blob's bytes as a network the run driver can use.
fn model_blob(bytes: &[u8], what: &str) -> Result<ModelBlob, SimError> {
    ModelBlob::from_bytes(bytes, Path::new(what))
}

/// The reference (all f32) runs of `samples`, for [`sensitivity`] and [`keep_auto`].
///
/// # Errors
/// A conversion or a view that fails.
pub fn f32_reference(
    model: &FloatModel,
    samples: &[Sample],
    tiles: &TileConfig,
    threads: usize,
) -> Result<Vec<Stitched>, SensitivityError> {
    let (bytes, _) = convert(model, DType::F32)?;
    let blob = model_blob(&bytes, "<f32 reference>")?;
    Ok(reference_runs(&blob.weights()?, samples, tiles, threads)?)
}

/// `precision`'s blob run over `samples` against the reference `runs`.
///
/// # Errors
/// A conversion or a view that fails.
pub fn measure(
    model: &FloatModel,
    precision: &Precision,
    samples: &[Sample],
    runs: &[Stitched],
    tiles: &TileConfig,
    threads: usize,
) -> Result<(EndToEnd, usize), SensitivityError> {
    let (bytes, _) = convert_with(model, precision)?;
    let blob = model_blob(&bytes, "<mixed blob>")?;
    let views = against_reference(&blob.weights()?, samples, runs, tiles, threads)?;
    Ok((EndToEnd::of(&views), bytes.len()))
}

/// Every layer of `model` quantised to `dtype` alone, measured over `samples` against the
/// reference `runs` ([`f32_reference`]); `progress` is told each layer before it runs.
///
/// # Errors
/// A conversion or a view that fails.
pub fn sensitivity(
    model: &FloatModel,
    dtype: DType,
    samples: &[Sample],
    runs: &[Stitched],
    tiles: &TileConfig,
    threads: usize,
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<Sensitivity, SensitivityError> {
    let layers = quantisable_layers(model, dtype);
    let mut out = Vec::with_capacity(layers.len());
    for (i, (layer, tensors, values)) in layers.iter().enumerate() {
        progress(i + 1, layers.len(), layer);
        let alone = Precision {
            default: DType::F32,
            keep: vec![layer.clone()],
            keep_dtype: dtype,
        };
        let (effect, _) = measure(model, &alone, samples, runs, tiles, threads)?;
        out.push(LayerSensitivity {
            layer: layer.clone(),
            tensors: *tensors,
            values: *values,
            effect,
        });
    }
    Ok(Sensitivity {
        dtype,
        views: samples.len(),
        layers: out,
    })
}

/// One step of [`keep_auto`]: the layers kept so far and what the mixed blob did.
#[derive(Debug, Clone, PartialEq)]
pub struct KeepStep {
    /// Layers kept in the keep dtype.
    pub keep: Vec<String>,
    /// The mixed blob's effect.
    pub effect: EndToEnd,
    /// The mixed blob's size in bytes.
    pub bytes: usize,
}

/// Keeps the most sensitive layers of `table` in `keep_dtype` (the rest in its dtype) one at
/// a time until the mixed blob's mean |delta| is at most `budget_cm`; every step measured.
/// The last step is the choice (it may still be over the budget if every layer is kept).
///
/// # Errors
/// A conversion or a view that fails.
#[allow(clippy::too_many_arguments)]
pub fn keep_auto(
    model: &FloatModel,
    table: &Sensitivity,
    keep_dtype: DType,
    budget_cm: f64,
    samples: &[Sample],
    runs: &[Stitched],
    tiles: &TileConfig,
    threads: usize,
    progress: &mut dyn FnMut(&KeepStep),
) -> Result<Vec<KeepStep>, SensitivityError> {
    let mut precision = Precision {
        default: table.dtype,
        keep: Vec::new(),
        keep_dtype,
    };
    let mut ranking = table.ranking().into_iter();
    let mut steps = Vec::new();
    loop {
        let (effect, bytes) = measure(model, &precision, samples, runs, tiles, threads)?;
        let step = KeepStep {
            keep: precision.keep.clone(),
            effect,
            bytes,
        };
        progress(&step);
        let within = effect.mean_delta_cm <= budget_cm;
        steps.push(step);
        if within {
            break;
        }
        match ranking.next() {
            Some(i) => precision.keep.push(table.layers[i].layer.clone()),
            None => break,
        }
    }
    Ok(steps)
}
