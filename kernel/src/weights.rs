//! Read-only weight views in the three storage precisions the kernel runs.
//!
//! Operators take a [`Weights`] and dequantise in their inner loops: compute is always f32.
//! The int8 form is symmetric with one f32 scale per output channel (TFLite style): the tensor
//! is laid out output-channel first, so element `i` belongs to channel `i / (len / scales)`.

use crate::error::ShapeError;
use half::f16;

/// Storage precision of a weight tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum DType {
    /// IEEE binary32.
    F32,
    /// IEEE binary16.
    F16,
    /// Symmetric int8 with per-output-channel f32 scales.
    I8,
}

impl DType {
    /// Bytes per stored element.
    pub const fn size(self) -> usize {
        match self {
            DType::F32 => 4,
            DType::F16 => 2,
            DType::I8 => 1,
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Repr<'a> {
    F32(&'a [f32]),
    F16(&'a [f16]),
    // Invariant: `scales` is non-empty and `data.len()` is a multiple of `scales.len()`.
    I8 { data: &'a [i8], scales: &'a [f32] },
}

/// A weight tensor in any supported precision, viewed as a flat output-channel-major array.
#[derive(Debug, Clone, Copy)]
pub struct Weights<'a>(Repr<'a>);

/// The weights of one output channel: a contiguous run with, for int8, one scale.
#[derive(Debug, Clone, Copy)]
pub enum Row<'a> {
    /// f32 values.
    F32(&'a [f32]),
    /// f16 values.
    F16(&'a [f16]),
    /// int8 values and the channel's scale.
    I8(&'a [i8], f32),
}

impl<'a> Weights<'a> {
    /// f32 weights.
    pub const fn f32(data: &'a [f32]) -> Self {
        Weights(Repr::F32(data))
    }

    /// f16 weights.
    pub const fn f16(data: &'a [f16]) -> Self {
        Weights(Repr::F16(data))
    }

    /// int8 weights with one scale per output channel.
    ///
    /// # Errors
    /// `ZeroDimension` if `scales` is empty; `LengthMismatch` if `data.len()` is not a multiple
    /// of `scales.len()`.
    pub fn int8(data: &'a [i8], scales: &'a [f32]) -> Result<Self, ShapeError> {
        if scales.is_empty() {
            return Err(ShapeError::ZeroDimension {
                what: "int8 scales",
            });
        }
        if !data.len().is_multiple_of(scales.len()) {
            return Err(ShapeError::LengthMismatch {
                what: "int8 weights (multiple of scale count)",
                got: data.len(),
                expected: (data.len() / scales.len() + 1) * scales.len(),
            });
        }
        Ok(Weights(Repr::I8 { data, scales }))
    }

    /// Storage precision.
    pub const fn dtype(&self) -> DType {
        match self.0 {
            Repr::F32(_) => DType::F32,
            Repr::F16(_) => DType::F16,
            Repr::I8 { .. } => DType::I8,
        }
    }

    /// Number of elements.
    pub const fn len(&self) -> usize {
        match self.0 {
            Repr::F32(d) => d.len(),
            Repr::F16(d) => d.len(),
            Repr::I8 { data, .. } => data.len(),
        }
    }

    /// True if the tensor has no elements.
    pub const fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Element `i` as f32, or `None` past the end.
    #[inline]
    pub fn get(&self, i: usize) -> Option<f32> {
        match self.0 {
            Repr::F32(d) => d.get(i).copied(),
            Repr::F16(d) => d.get(i).map(|v| v.to_f32()),
            Repr::I8 { data, scales } => {
                let per = data.len() / scales.len();
                let s = scales.get(i / per.max(1))?;
                data.get(i).map(|&q| f32::from(q) * s)
            }
        }
    }

    /// The `len` weights starting at `start`, as one [`Row`].
    ///
    /// For int8 the run must lie inside one output channel (it has one scale); `None` if it
    /// does not, or if it runs past the end.
    pub fn row(&self, start: usize, len: usize) -> Option<Row<'a>> {
        let end = start.checked_add(len)?;
        match self.0 {
            Repr::F32(d) => d.get(start..end).map(Row::F32),
            Repr::F16(d) => d.get(start..end).map(Row::F16),
            Repr::I8 { data, scales } => {
                let per = data.len() / scales.len();
                if per == 0 {
                    return if len == 0 {
                        Some(Row::I8(&[], 1.0))
                    } else {
                        None
                    };
                }
                let ch = start / per;
                if len > 0 && (end - 1) / per != ch {
                    return None;
                }
                let scale = *scales.get(ch)?;
                data.get(start..end).map(|q| Row::I8(q, scale))
            }
        }
    }

    /// Dequantise the `dst.len()` weights starting at `start` into `dst`.
    ///
    /// # Errors
    /// `LengthMismatch` if the range runs past the end of the tensor.
    pub fn dequantize_into(&self, start: usize, dst: &mut [f32]) -> Result<(), ShapeError> {
        let end = start.checked_add(dst.len()).ok_or(ShapeError::Overflow)?;
        if end > self.len() {
            return Err(ShapeError::LengthMismatch {
                what: "weight range",
                got: self.len(),
                expected: end,
            });
        }
        match self.0 {
            Repr::F32(d) => dst.copy_from_slice(&d[start..end]),
            Repr::F16(d) => {
                for (o, v) in dst.iter_mut().zip(&d[start..end]) {
                    *o = v.to_f32();
                }
            }
            Repr::I8 { data, scales } => {
                let per = data.len() / scales.len();
                for (k, o) in dst.iter_mut().enumerate() {
                    let i = start + k;
                    *o = f32::from(data[i]) * scales[i / per];
                }
            }
        }
        Ok(())
    }
}

impl Row<'_> {
    /// Number of elements in the row.
    #[inline]
    pub fn len(&self) -> usize {
        match self {
            Row::F32(d) => d.len(),
            Row::F16(d) => d.len(),
            Row::I8(d, _) => d.len(),
        }
    }

    /// True if the row is empty.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Element `j` as f32 (0.0 past the end, which callers rule out by construction).
    #[inline(always)]
    pub fn at(&self, j: usize) -> f32 {
        match self {
            Row::F32(d) => d.get(j).copied().unwrap_or(0.0),
            Row::F16(d) => d.get(j).map_or(0.0, |v| v.to_f32()),
            Row::I8(d, s) => d.get(j).map_or(0.0, |&q| f32::from(q) * s),
        }
    }

    /// Dot product of the row with `x` over `min(len, x.len())` elements, accumulated in f32.
    #[inline]
    pub fn dot(&self, x: &[f32]) -> f32 {
        match self {
            Row::F32(d) => d.iter().zip(x).map(|(a, b)| a * b).sum(),
            Row::F16(d) => d.iter().zip(x).map(|(a, b)| a.to_f32() * b).sum(),
            // Accumulate unscaled, scale once: the channel's scale is common to all terms.
            Row::I8(d, s) => d.iter().zip(x).map(|(&a, b)| f32::from(a) * b).sum::<f32>() * s,
        }
    }
}
