//! How a cost volume is stored: `f32`, or `f16` to halve the memory of the U-Net's volumes.
//! Arithmetic stays `f32` either way; an `f16` volume is widened when it is read and rounded
//! (to nearest, ties to even) when it is written.
//!
//! Rounding to `f16` keeps about 3.3 significant digits (a relative step of 2^-11) and
//! saturates at +-65504: larger magnitudes are stored as +-65504 rather than infinity, so one
//! outlier cannot turn a whole volume into NaN. NaN stays NaN.

use half::f16;

/// The storage formats a volume can have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum VolumeFormat {
    /// 4-byte floats: the values exactly as computed.
    F32,
    /// 2-byte floats: half the memory, values rounded to 11 significant bits.
    F16,
}

impl VolumeFormat {
    /// Bytes per element.
    pub const fn bytes(self) -> usize {
        match self {
            VolumeFormat::F32 => 4,
            VolumeFormat::F16 => 2,
        }
    }

    /// The format's name as the command line spells it (`f32`, `f16`).
    pub const fn name(self) -> &'static str {
        match self {
            VolumeFormat::F32 => "f32",
            VolumeFormat::F16 => "f16",
        }
    }
}

mod sealed {
    /// Only the kernel's element types are volume elements.
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for half::f16 {}
}

/// An element of a stored volume (`f32` or `half::f16`).
pub trait VolumeElement: bytemuck::Pod + sealed::Sealed {
    /// Which format this is.
    const FORMAT: VolumeFormat;
    /// The value as computed with.
    fn to_f32(self) -> f32;
    /// `v` as stored (rounded to nearest, saturating; see the module docs).
    fn from_f32(v: f32) -> Self;
}

impl VolumeElement for f32 {
    const FORMAT: VolumeFormat = VolumeFormat::F32;

    #[inline(always)]
    fn to_f32(self) -> f32 {
        self
    }

    #[inline(always)]
    fn from_f32(v: f32) -> Self {
        v
    }
}

/// The largest finite `f16`.
pub(crate) const F16_MAX: f32 = 65504.0;

impl VolumeElement for f16 {
    const FORMAT: VolumeFormat = VolumeFormat::F16;

    #[inline(always)]
    fn to_f32(self) -> f32 {
        f16::to_f32(self)
    }

    #[inline(always)]
    fn from_f32(v: f32) -> Self {
        // `max` / `min` keep a NaN operand's other side, so NaN is tested first.
        if v.is_nan() {
            f16::NAN
        } else {
            f16::from_f32(v.clamp(-F16_MAX, F16_MAX))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f16_rounds_to_nearest_and_saturates() {
        assert_eq!(f16::from_f32(1.0 + 1.0 / 4096.0).to_f32(), 1.0); // below half a step
        assert_eq!(<f16 as VolumeElement>::from_f32(1.5).to_f32(), 1.5);
        let step = 1.0 / 1024.0;
        let v = <f16 as VolumeElement>::from_f32(1.0 + 0.75 * step).to_f32();
        assert_eq!(v, 1.0 + step);
        assert_eq!(<f16 as VolumeElement>::from_f32(1e9).to_f32(), F16_MAX);
        assert_eq!(
            <f16 as VolumeElement>::from_f32(f32::NEG_INFINITY).to_f32(),
            -F16_MAX
        );
        assert!(<f16 as VolumeElement>::from_f32(f32::NAN).to_f32().is_nan());
        assert_eq!(<f32 as VolumeElement>::from_f32(1e9), 1e9);
    }
}
