//! Float export -> kernel blob: the storage-dtype policy, the conversion, and its summary.

use crate::aligned::AlignedBytes;
use crate::float::FloatModel;
use crate::{write_blob, TensorSpec, WriteError};
use adr_mvs_kernel::blob::Blob;
use adr_mvs_kernel::error::BlobError;
use adr_mvs_kernel::weights::DType;
use std::fmt;

/// The dtype a tensor is stored in when `requested` is asked for.
///
/// Tensors of rank 1 (biases, layer-norm gamma / beta, any other vector) and any tensor whose
/// name ends in `.bias` stay f32 whatever is requested: they are a tiny share of the bytes,
/// they are added after the accumulation so their error is not averaged away, the kernel's
/// operators take biases as plain `&[f32]`, and int8 needs a leading output-channel axis with
/// more than one value per channel to be meaningful. Every other tensor (rank 2..=5, output
/// channels first) gets `requested`.
pub fn storage_dtype(requested: DType, name: &str, shape: &[usize]) -> DType {
    if shape.len() < 2 || name.ends_with(".bias") {
        DType::F32
    } else {
        requested
    }
}

/// Totals for one storage dtype.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DTypeTotals {
    /// Tensors stored in this dtype.
    pub tensors: usize,
    /// Their values.
    pub values: usize,
    /// Their stored bytes: data plus, for int8, the f32 scales (padding not included).
    pub bytes: usize,
}

/// What a blob holds, per storage dtype.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Summary {
    /// Totals for f32, f16 and int8, in that order.
    pub per_dtype: [(DType, DTypeTotals); 3],
    /// Total blob size in bytes (header, table, padding and CRC included).
    pub total_bytes: usize,
}

impl Summary {
    /// Count a parsed blob.
    pub fn of(blob: &Blob<'_>) -> Summary {
        let mut per_dtype = [
            (DType::F32, DTypeTotals::default()),
            (DType::F16, DTypeTotals::default()),
            (DType::I8, DTypeTotals::default()),
        ];
        for t in blob.tensors() {
            if let Some((_, tot)) = per_dtype.iter_mut().find(|(d, _)| *d == t.dtype()) {
                tot.tensors += 1;
                tot.values += t.elements();
                tot.bytes += t.data_bytes().len() + 4 * t.scales().len();
            }
        }
        Summary {
            per_dtype,
            total_bytes: blob.as_bytes().len(),
        }
    }

    /// Number of tensors.
    pub fn tensors(&self) -> usize {
        self.per_dtype.iter().map(|(_, t)| t.tensors).sum()
    }
}

/// Lower-case dtype name as the CLI spells it.
pub fn dtype_name(d: DType) -> &'static str {
    match d {
        DType::F32 => "f32",
        DType::F16 => "f16",
        DType::I8 => "int8",
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{} tensors", self.tensors())?;
        for (d, t) in &self.per_dtype {
            if t.tensors > 0 {
                writeln!(
                    f,
                    "  {:<5} {:>4} tensors {:>10} values {:>11} bytes",
                    dtype_name(*d),
                    t.tensors,
                    t.values,
                    t.bytes
                )?;
            }
        }
        write!(f, "total {} bytes", self.total_bytes)
    }
}

/// Why a conversion failed.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum ConvertError {
    /// The writer rejected a tensor or the config.
    Write(WriteError),
    /// The written blob did not parse with the kernel (a writer bug; never expected).
    SelfCheck(BlobError),
}

impl fmt::Display for ConvertError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConvertError::Write(e) => write!(f, "{e}"),
            ConvertError::SelfCheck(e) => write!(f, "written blob fails the kernel's parse: {e}"),
        }
    }
}

impl std::error::Error for ConvertError {}

impl From<WriteError> for ConvertError {
    fn from(e: WriteError) -> Self {
        ConvertError::Write(e)
    }
}

/// Which dtype each tensor is asked for: one for the whole model, and another for the layers
/// kept out of it (`quantize convert --keep`, `--keep-auto`). [`storage_dtype`] still keeps
/// biases and vectors in f32.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Precision {
    /// The dtype asked for every weight tensor not kept.
    pub default: DType,
    /// Kept layers: a tensor is kept if its name equals an entry or starts with the entry and
    /// a dot (`stage1.reg.conv2` keeps `stage1.reg.conv2.weight` and
    /// `stage1.reg.conv2.offset.weight`; `fpn` keeps the whole FPN).
    pub keep: Vec<String>,
    /// The dtype of the kept tensors.
    pub keep_dtype: DType,
}

impl Precision {
    /// Every weight tensor in `dtype`.
    pub fn uniform(dtype: DType) -> Self {
        Precision {
            default: dtype,
            keep: Vec::new(),
            keep_dtype: dtype,
        }
    }

    /// Whether tensor `name` is kept.
    pub fn keeps(&self, name: &str) -> bool {
        self.keep.iter().any(|k| {
            name.strip_prefix(k.as_str())
                .is_some_and(|rest| rest.is_empty() || rest.starts_with('.'))
        })
    }

    /// The dtype asked for tensor `name` (before [`storage_dtype`]'s f32 rule).
    pub fn requested(&self, name: &str) -> DType {
        if self.keeps(name) {
            self.keep_dtype
        } else {
            self.default
        }
    }
}

/// Convert an export: every tensor under its own name, in file order, weights in `dtype`
/// (see [`storage_dtype`]). The result is parsed back with the kernel's `Blob::parse` before
/// it is returned.
///
/// # Errors
/// [`ConvertError::Write`] for anything the writer rejects (f16 overflow, an int8 scale
/// overflow, ...); [`ConvertError::SelfCheck`] if the kernel does not accept the result.
pub fn convert(model: &FloatModel, dtype: DType) -> Result<(Vec<u8>, Summary), ConvertError> {
    convert_with(model, &Precision::uniform(dtype))
}

/// [`convert`] with a dtype per tensor from `precision` (a mixed-precision blob: the format
/// records each tensor's dtype).
///
/// # Errors
/// As [`convert`].
pub fn convert_with(
    model: &FloatModel,
    precision: &Precision,
) -> Result<(Vec<u8>, Summary), ConvertError> {
    let specs: Vec<TensorSpec<'_>> = model
        .tensors
        .iter()
        .map(|t| {
            TensorSpec::new(
                &t.name,
                &t.shape,
                &t.data,
                storage_dtype(precision.requested(&t.name), &t.name, &t.shape),
            )
        })
        .collect();
    let bytes = write_blob(&model.config, &specs)?;
    let aligned = AlignedBytes::new(&bytes);
    let blob = Blob::parse(aligned.as_bytes()).map_err(ConvertError::SelfCheck)?;
    let summary = Summary::of(&blob);
    Ok((bytes, summary))
}
