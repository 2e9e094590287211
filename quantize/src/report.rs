//! Human-readable views of a blob: `inspect` (what it holds) and `check` (how far its
//! dequantised values are from the float export).

use crate::convert::{dtype_name, Summary};
use crate::float::FloatModel;
use adr_mvs_kernel::blob::{Architecture, Blob, ModelConfig, Tensor};
use adr_mvs_kernel::weights::DType;
use half::f16;
use std::fmt::Write as _;

/// `8x3x3x3`.
pub fn shape_text(shape: &[usize]) -> String {
    let parts: Vec<String> = shape.iter().map(usize::to_string).collect();
    parts.join("x")
}

/// One line describing a config.
pub fn config_text(c: &ModelConfig) -> String {
    let arch = match c.architecture {
        Architecture::Paper => "paper",
        Architecture::Edge => "edge",
    };
    format!(
        "architecture={arch}({}) feature_channels={} drp_channels={} unet_base_channels={} \
         candidates={:?} ndr_channels={}",
        c.architecture.code(),
        c.feature_channels,
        c.drp_channels,
        c.unet_base_channels,
        c.candidates,
        c.ndr_channels
    )
}

/// Smallest and largest int8 scale of a tensor (`None` for f32 / f16).
pub fn scale_range(t: &Tensor<'_>) -> Option<(f32, f32)> {
    let s = t.scales();
    let first = *s.first()?;
    Some(
        s.iter()
            .fold((first, first), |(lo, hi), &v| (lo.min(v), hi.max(v))),
    )
}

/// The `inspect` listing: config, one row per tensor (index, name, dtype, shape, bytes and
/// for int8 the scale range), then the per-dtype summary.
pub fn inspect(blob: &Blob<'_>) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "config: {}", config_text(&blob.config()));
    let _ = writeln!(
        out,
        "{:>4}  {:<48}  {:<5}  {:<14}  {:>10}  int8 scales (min .. max)",
        "#", "name", "dtype", "shape", "bytes"
    );
    for t in blob.tensors() {
        let bytes = t.data_bytes().len() + 4 * t.scales().len();
        let scales = scale_range(&t)
            .map(|(lo, hi)| format!("{lo:.3e} .. {hi:.3e}"))
            .unwrap_or_default();
        let _ = writeln!(
            out,
            "{:>4}  {:<48}  {:<5}  {:<14}  {:>10}  {}",
            t.index(),
            t.name(),
            dtype_name(t.dtype()),
            shape_text(t.shape()),
            bytes,
            scales
        );
    }
    let _ = write!(out, "{}", Summary::of(blob));
    out
}

/// Outcome for one tensor name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Present in both with equal shapes, and every value within its dtype's bound.
    Ok,
    /// Present with equal shapes, but some value is outside its dtype's bound.
    OutOfBound,
    /// In the export, not in the blob.
    Missing,
    /// In the blob, not in the export.
    Extra,
    /// Present in both with different shapes.
    ShapeMismatch,
}

/// The comparison of one tensor.
#[derive(Debug, Clone, PartialEq)]
pub struct TensorCheck {
    /// Tensor name.
    pub name: String,
    /// Storage dtype in the blob (if present there).
    pub dtype: Option<DType>,
    /// Shape in the export (empty if absent there).
    pub float_shape: Vec<usize>,
    /// Shape in the blob (empty if absent there).
    pub blob_shape: Vec<usize>,
    /// Largest `|dequantised - original|`.
    pub max_abs: f64,
    /// `||dequantised - original||_2 / ||original||_2` (0 when both are zero).
    pub rel_l2: f64,
    /// int8: largest `|dequantised - original| / scale` of the value's channel (at most 0.5
    /// for a correct quantiser); `None` otherwise.
    pub int8_err_over_scale: Option<f64>,
    /// Verdict.
    pub status: Status,
}

/// The `check` result: config agreement and one row per name in either file.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckReport {
    /// The blob's config equals the export's metadata config.
    pub config_matches: bool,
    /// Rows: export tensors in file order, then blob-only tensors.
    pub rows: Vec<TensorCheck>,
}

/// Slack on the int8 bound for the f32 rounding of `w / scale` before `round` (relative
/// error 2^-24 of a quotient up to 127, i.e. below 1e-5 of a scale).
const INT8_SLACK: f64 = 1e-5;

/// Half the gap between `h` and its f16 neighbour on the side of `w`: round-to-nearest puts
/// `w` within this of `h`.
fn f16_half_gap(h: f16, w: f64) -> f64 {
    let hv = h.to_f64();
    let bits = h.to_bits();
    let magnitude = bits & 0x7FFF;
    let up = w > hv;
    let neighbour = match (magnitude == 0, bits & 0x8000 == 0, up) {
        (true, _, true) => 0x0001,
        (true, _, false) => 0x8001,
        (false, true, true) | (false, false, false) => bits.wrapping_add(1),
        (false, true, false) | (false, false, true) => bits.wrapping_sub(1),
    };
    (f16::from_bits(neighbour).to_f64() - hv).abs() / 2.0
}

/// Compare one float tensor with its blob twin of equal shape.
fn compare(original: &[f32], t: &Tensor<'_>) -> (f64, f64, Option<f64>, bool) {
    let w = t.weights();
    let (mut max_abs, mut err2, mut ref2) = (0.0f64, 0.0f64, 0.0f64);
    let mut worst_over_scale = 0.0f64;
    let mut within = true;
    let data = t.data_bytes();
    let scales = t.scales();
    let per_channel = original.len() / scales.len().max(1);
    for (i, &o) in original.iter().enumerate() {
        let of = f64::from(o);
        let (d, ok) = match t.dtype() {
            DType::F32 => {
                let d = w.get(i).unwrap_or(f32::NAN);
                (f64::from(d), d.to_bits() == o.to_bits())
            }
            DType::F16 => {
                let h = data
                    .get(2 * i..2 * i + 2)
                    .map_or(f16::NAN, |b| f16::from_le_bytes([b[0], b[1]]));
                let d = h.to_f64();
                (d, (d - of).abs() <= f16_half_gap(h, of))
            }
            DType::I8 => {
                let q = data.get(i).map_or(0, |&b| b as i8);
                let s = f64::from(scales.get(i / per_channel.max(1)).copied().unwrap_or(0.0));
                let d = f64::from(q) * s;
                let ratio = (d - of).abs() / s;
                worst_over_scale = worst_over_scale.max(ratio);
                (d, ratio <= 0.5 + INT8_SLACK)
            }
        };
        within &= ok;
        let e = (d - of).abs();
        max_abs = max_abs.max(e);
        err2 += e * e;
        ref2 += of * of;
    }
    let rel_l2 = if err2 == 0.0 {
        0.0
    } else {
        (err2 / ref2).sqrt()
    };
    let int8 = (t.dtype() == DType::I8).then_some(worst_over_scale);
    (max_abs, rel_l2, int8, within)
}

/// Compare every tensor of `model` with `blob`.
pub fn check(model: &FloatModel, blob: &Blob<'_>) -> CheckReport {
    let mut rows = Vec::new();
    for f in &model.tensors {
        let mut row = TensorCheck {
            name: f.name.clone(),
            dtype: None,
            float_shape: f.shape.clone(),
            blob_shape: vec![],
            max_abs: 0.0,
            rel_l2: 0.0,
            int8_err_over_scale: None,
            status: Status::Missing,
        };
        if let Some(t) = blob.tensor(&f.name) {
            row.dtype = Some(t.dtype());
            row.blob_shape = t.shape().to_vec();
            row.status = if row.blob_shape != f.shape {
                Status::ShapeMismatch
            } else {
                let (max_abs, rel_l2, int8, within) = compare(&f.data, &t);
                row.max_abs = max_abs;
                row.rel_l2 = rel_l2;
                row.int8_err_over_scale = int8;
                if within {
                    Status::Ok
                } else {
                    Status::OutOfBound
                }
            };
        }
        rows.push(row);
    }
    for t in blob.tensors() {
        if model.tensor(t.name()).is_none() {
            rows.push(TensorCheck {
                name: t.name().to_string(),
                dtype: Some(t.dtype()),
                float_shape: vec![],
                blob_shape: t.shape().to_vec(),
                max_abs: 0.0,
                rel_l2: 0.0,
                int8_err_over_scale: None,
                status: Status::Extra,
            });
        }
    }
    CheckReport {
        config_matches: blob.config() == model.config,
        rows,
    }
}

impl CheckReport {
    /// True if the configs agree and every row is [`Status::Ok`].
    pub fn passed(&self) -> bool {
        self.config_matches && self.rows.iter().all(|r| r.status == Status::Ok)
    }

    /// Rows that are not [`Status::Ok`].
    pub fn failures(&self) -> usize {
        self.rows.iter().filter(|r| r.status != Status::Ok).count()
    }

    /// The table `check` prints.
    pub fn render(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "config: {}",
            if self.config_matches {
                "matches"
            } else {
                "MISMATCH"
            }
        );
        let _ = writeln!(
            out,
            "{:<48}  {:<5}  {:<14}  {:>10}  {:>10}  {:>9}  status",
            "name", "dtype", "shape", "max_abs", "rel_l2", "err/scale"
        );
        for r in &self.rows {
            let status = match r.status {
                Status::Ok => "ok".to_string(),
                Status::OutOfBound => "OUT OF BOUND".to_string(),
                Status::Missing => "MISSING in blob".to_string(),
                Status::Extra => "EXTRA (not in export)".to_string(),
                Status::ShapeMismatch => format!(
                    "SHAPE export {} blob {}",
                    shape_text(&r.float_shape),
                    shape_text(&r.blob_shape)
                ),
            };
            let shape = if r.blob_shape.is_empty() {
                &r.float_shape
            } else {
                &r.blob_shape
            };
            let _ = writeln!(
                out,
                "{:<48}  {:<5}  {:<14}  {:>10.3e}  {:>10.3e}  {:>9}  {}",
                r.name,
                r.dtype.map_or("-", dtype_name),
                shape_text(shape),
                r.max_abs,
                r.rel_l2,
                r.int8_err_over_scale
                    .map_or_else(|| "-".to_string(), |v| format!("{v:.4}")),
                status
            );
        }
        let _ = write!(
            out,
            "{} tensors, {} not ok{}",
            self.rows.len(),
            self.failures(),
            if self.config_matches {
                ""
            } else {
                ", config differs"
            }
        );
        out
    }
}
