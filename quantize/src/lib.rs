//! Weight tooling: writes kernel blobs from float tensors (f32 / f16 / int8).
//!
//! [`write_blob`] produces exactly the format of `docs/formats.md` (the kernel's
//! [`Blob::parse`](adr_mvs_kernel::blob::Blob::parse) reads it back); [`to_f16`] and
//! [`quantize_int8`] are the precision conversions it applies, exposed for accuracy checks.
//!
//! Rounding: f32 -> f16 is IEEE round-to-nearest-even (the `half` crate). f32 -> int8 is
//! symmetric per output channel, `scale = max|w| / 127`, `q = clamp(round(w / scale), -127,
//! 127)` with **round half away from zero** (`f32::round`, as TFLite's reference quantiser),
//! so the dequantised error is at most `scale / 2` per weight.
//!
//! The `quantize` binary drives it: [`float::read_export`] reads the PyTorch twin's
//! safetensors export, [`convert::convert`] writes the blob (with the dtype policy of
//! [`convert::storage_dtype`]), [`report::inspect`] lists a blob and [`report::check`] compares
//! it with the export (`docs/formats.md`, "quantize convert").

pub mod aligned;
pub mod convert;
pub mod data_check;
pub mod float;
pub mod layer_check;
pub mod report;
pub mod sensitivity;

use adr_mvs_kernel::blob::{
    self, dtype_code, entry, ModelConfig, DATA_ALIGN, DATA_OFFSET_OFFSET, ENTRY_LEN,
    FORMAT_VERSION, MAGIC, MAX_RANK, NAME_LEN, TABLE_OFFSET,
};
use adr_mvs_kernel::error::BlobError;
use adr_mvs_kernel::weights::DType;
use half::f16;
use std::fmt;

pub use half;

/// One tensor to write: float data, its shape (output channels first) and the storage dtype.
#[derive(Debug, Clone, Copy)]
pub struct TensorSpec<'a> {
    /// Name, 1..=48 bytes of UTF-8 without NUL, unique in the blob.
    pub name: &'a str,
    /// Shape, 1..=5 dimensions, each at least 1.
    pub shape: &'a [usize],
    /// Values in row-major order, `product(shape)` of them, all finite.
    pub data: &'a [f32],
    /// Storage precision in the blob.
    pub dtype: DType,
}

impl<'a> TensorSpec<'a> {
    /// A spec from its parts.
    pub fn new(name: &'a str, shape: &'a [usize], data: &'a [f32], dtype: DType) -> Self {
        TensorSpec {
            name,
            shape,
            data,
            dtype,
        }
    }
}

/// Why a blob could not be written. Tensor-specific cases name the tensor.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum WriteError {
    /// The config is out of range (the kernel's check).
    Config(BlobError),
    /// A name is empty, longer than 48 bytes, or contains NUL.
    BadName {
        /// The name.
        name: String,
    },
    /// A name appears twice.
    DuplicateName {
        /// The name.
        name: String,
    },
    /// Rank not in 1..=5, or a zero dimension.
    BadShape {
        /// Tensor name.
        name: String,
        /// The shape given.
        shape: Vec<usize>,
    },
    /// `data.len()` differs from the product of the shape.
    LengthMismatch {
        /// Tensor name.
        name: String,
        /// Values given.
        got: usize,
        /// Values the shape needs.
        expected: usize,
    },
    /// An input value is NaN or infinite.
    NonFinite {
        /// Tensor name.
        name: String,
        /// Index of the first bad value.
        index: usize,
    },
    /// A value is too large for f16 (it would become infinite).
    F16Overflow {
        /// Tensor name.
        name: String,
        /// Index of the first such value.
        index: usize,
    },
    /// An int8 channel's scale would exceed the kernel's `MAX_SCALE` (`f32::MAX / 128`):
    /// its largest magnitude is within 1 % of `f32::MAX`.
    ScaleOverflow {
        /// Tensor name.
        name: String,
        /// Output channel.
        channel: usize,
    },
    /// The blob would exceed the format's 4 GiB limit (u32 offsets and dimensions).
    TooLarge,
}

impl fmt::Display for WriteError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WriteError::Config(e) => write!(f, "config: {e}"),
            WriteError::BadName { name } => write!(
                f,
                "tensor name {name:?}: must be 1..={NAME_LEN} bytes without NUL"
            ),
            WriteError::DuplicateName { name } => write!(f, "tensor name {name:?} repeats"),
            WriteError::BadShape { name, shape } => write!(
                f,
                "tensor {name:?}: shape {shape:?} needs 1..={MAX_RANK} dimensions, each >= 1"
            ),
            WriteError::LengthMismatch {
                name,
                got,
                expected,
            } => write!(f, "tensor {name:?}: {got} values, shape needs {expected}"),
            WriteError::NonFinite { name, index } => {
                write!(f, "tensor {name:?}: value {index} is NaN or infinite")
            }
            WriteError::F16Overflow { name, index } => {
                write!(f, "tensor {name:?}: value {index} overflows f16")
            }
            WriteError::ScaleOverflow { name, channel } => {
                write!(
                    f,
                    "tensor {name:?}: channel {channel} too large for an int8 scale"
                )
            }
            WriteError::TooLarge => write!(f, "blob would exceed 4 GiB"),
        }
    }
}

impl std::error::Error for WriteError {}

impl From<BlobError> for WriteError {
    fn from(e: BlobError) -> Self {
        WriteError::Config(e)
    }
}

/// f32 -> f16, round to nearest even. Values beyond f16's range become infinite (the writer
/// rejects those, see [`WriteError::F16Overflow`]).
pub fn to_f16(values: &[f32]) -> Vec<f16> {
    values.iter().map(|&v| f16::from_f32(v)).collect()
}

/// The int8 scale for one output channel: `max|w| / 127`; 1.0 for an all-zero channel, and the
/// smallest positive f32 if the division underflows to zero (so the scale is always finite and
/// positive, as the kernel requires).
pub fn channel_scale(channel: &[f32]) -> f32 {
    let max = channel.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    if max == 0.0 {
        return 1.0;
    }
    let s = max / 127.0;
    if s > 0.0 {
        s
    } else {
        f32::from_bits(1)
    }
}

/// Symmetric int8 quantisation per output channel.
///
/// `values` is output-channel major with `channels` equal runs. Returns the quantised values
/// and one scale per channel; `q = clamp(round_half_away(w / scale), -127, 127)`. Non-finite
/// inputs are not checked here ([`write_blob`] rejects them first).
///
/// # Errors
/// [`WriteError::LengthMismatch`] (with an empty name) if `channels` is zero or does not divide
/// `values.len()`.
pub fn quantize_int8(values: &[f32], channels: usize) -> Result<(Vec<i8>, Vec<f32>), WriteError> {
    if channels == 0 || !values.len().is_multiple_of(channels) {
        return Err(WriteError::LengthMismatch {
            name: String::new(),
            got: values.len(),
            expected: channels.max(1) * (values.len() / channels.max(1) + 1),
        });
    }
    let per = values.len() / channels;
    let mut q = Vec::with_capacity(values.len());
    let mut scales = Vec::with_capacity(channels);
    for ch in 0..channels {
        let run = &values[ch * per..(ch + 1) * per];
        let s = channel_scale(run);
        scales.push(s);
        q.extend(
            run.iter()
                .map(|&w| (w / s).round().clamp(-127.0, 127.0) as i8),
        );
    }
    Ok((q, scales))
}

/// Validate one spec's name, shape and values.
fn check_spec(t: &TensorSpec<'_>) -> Result<(), WriteError> {
    let name = t.name.to_string();
    if t.name.is_empty() || t.name.len() > NAME_LEN || t.name.contains('\0') {
        return Err(WriteError::BadName { name });
    }
    if t.shape.is_empty() || t.shape.len() > MAX_RANK || t.shape.contains(&0) {
        return Err(WriteError::BadShape {
            name,
            shape: t.shape.to_vec(),
        });
    }
    if t.shape.iter().any(|&d| u32::try_from(d).is_err()) {
        return Err(WriteError::TooLarge);
    }
    let expected = t
        .shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or(WriteError::TooLarge)?;
    if t.data.len() != expected {
        return Err(WriteError::LengthMismatch {
            name,
            got: t.data.len(),
            expected,
        });
    }
    if let Some(index) = t.data.iter().position(|v| !v.is_finite()) {
        return Err(WriteError::NonFinite { name, index });
    }
    Ok(())
}

/// Stored form of one tensor: data bytes and, for int8, scale bytes.
fn encode(t: &TensorSpec<'_>) -> Result<(Vec<u8>, Vec<u8>), WriteError> {
    Ok(match t.dtype {
        DType::F32 => (
            t.data.iter().flat_map(|v| v.to_le_bytes()).collect(),
            vec![],
        ),
        DType::F16 => {
            let h = to_f16(t.data);
            if let Some(index) = h.iter().position(|v| !v.is_finite()) {
                return Err(WriteError::F16Overflow {
                    name: t.name.to_string(),
                    index,
                });
            }
            (h.iter().flat_map(|v| v.to_le_bytes()).collect(), vec![])
        }
        DType::I8 => {
            let (q, s) = quantize_int8(t.data, t.shape[0])?;
            if let Some(channel) = s.iter().position(|&v| v > blob::MAX_SCALE) {
                return Err(WriteError::ScaleOverflow {
                    name: t.name.to_string(),
                    channel,
                });
            }
            (
                q.iter().map(|&v| v as u8).collect(),
                s.iter().flat_map(|v| v.to_le_bytes()).collect(),
            )
        }
    })
}

fn u32_of(v: usize) -> Result<u32, WriteError> {
    u32::try_from(v).map_err(|_| WriteError::TooLarge)
}

fn put_u32(buf: &mut [u8], off: usize, v: u32) {
    buf[off..off + 4].copy_from_slice(&v.to_le_bytes());
}

/// Pad `out` with zeros to a multiple of [`DATA_ALIGN`].
fn align(out: &mut Vec<u8>) {
    out.resize(out.len().next_multiple_of(DATA_ALIGN), 0);
}

/// Write a blob: header, config, tensor table in the order given, then each tensor's data
/// (and, for int8, its scales right after) at 16-byte aligned offsets, zero padding between,
/// and the CRC-32 last.
///
/// # Errors
/// The first problem found, in the order: config, then each tensor's name, shape, length and
/// values, duplicate names, f16 overflow, and the 4 GiB limit.
pub fn write_blob(config: &ModelConfig, tensors: &[TensorSpec<'_>]) -> Result<Vec<u8>, WriteError> {
    let config_block = config.to_bytes()?;
    for (i, t) in tensors.iter().enumerate() {
        check_spec(t)?;
        if tensors[..i].iter().any(|u| u.name == t.name) {
            return Err(WriteError::DuplicateName {
                name: t.name.to_string(),
            });
        }
    }
    let data_start = tensors
        .len()
        .checked_mul(ENTRY_LEN)
        .and_then(|t| t.checked_add(TABLE_OFFSET))
        .ok_or(WriteError::TooLarge)?
        .next_multiple_of(DATA_ALIGN);
    let mut out = vec![0u8; data_start];
    out[0..4].copy_from_slice(&MAGIC);
    out[4..6].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
    put_u32(&mut out, blob::COUNT_OFFSET, u32_of(tensors.len())?);
    put_u32(&mut out, DATA_OFFSET_OFFSET, u32_of(data_start)?);
    out[blob::CONFIG_OFFSET..TABLE_OFFSET].copy_from_slice(&config_block);

    for (i, t) in tensors.iter().enumerate() {
        let (data, scales) = encode(t)?;
        let data_offset = out.len();
        out.extend_from_slice(&data);
        let scale_offset = if scales.is_empty() {
            0
        } else {
            align(&mut out);
            let at = out.len();
            out.extend_from_slice(&scales);
            at
        };
        align(&mut out);

        let e = TABLE_OFFSET + i * ENTRY_LEN;
        out[e + entry::NAME..e + entry::NAME + t.name.len()].copy_from_slice(t.name.as_bytes());
        out[e + entry::DTYPE] = dtype_code(t.dtype);
        // check_spec bounds the rank to 1..=MAX_RANK.
        out[e + entry::RANK] = t.shape.len() as u8;
        for (k, &d) in t.shape.iter().enumerate() {
            put_u32(&mut out, e + entry::SHAPE + 4 * k, u32_of(d)?);
        }
        put_u32(&mut out, e + entry::DATA_OFFSET, u32_of(data_offset)?);
        put_u32(&mut out, e + entry::DATA_LEN, u32_of(data.len())?);
        put_u32(&mut out, e + entry::SCALE_OFFSET, u32_of(scale_offset)?);
        put_u32(&mut out, e + entry::SCALE_COUNT, u32_of(scales.len() / 4)?);
    }
    let total = u32_of(out.len())?;
    put_u32(&mut out, blob::TOTAL_LEN_OFFSET, total);
    blob::write_checksum(&mut out)?;
    Ok(out)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn int8_rounds_half_away_from_zero() {
        // max = 127 -> scale 1: 0.5 -> 1, -0.5 -> -1, 2.5 -> 3.
        let (q, s) = quantize_int8(&[127.0, 0.5, -0.5, 2.5, -2.5, 0.49], 1).unwrap();
        assert_eq!(s, vec![1.0]);
        assert_eq!(q, vec![127, 1, -1, 3, -3, 0]);
    }

    #[test]
    fn zero_channel_gets_unit_scale() {
        let (q, s) = quantize_int8(&[0.0, 0.0, 1.0, -2.0], 2).unwrap();
        assert_eq!(s[0], 1.0);
        assert_eq!(&q[..2], &[0, 0]);
        assert_eq!(q[3], -127);
    }

    #[test]
    fn tiny_channel_scale_stays_positive() {
        let s = channel_scale(&[f32::from_bits(3)]);
        assert!(s > 0.0 && s.is_finite());
    }
}
