//! The kernel's errors: one top-level [`Error`] with a sub-enum per layer.
//!
//! Every variant carries the context a caller needs to act on it (`{ got, expected }`,
//! `{ need, have }`), and nothing here allocates. All enums are `#[non_exhaustive]` so later
//! layers can add cases without breaking callers.

use core::fmt;

/// Convenient alias used throughout the kernel.
pub type Result<T, E = Error> = core::result::Result<T, E>;

/// Any error the kernel can return.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum Error {
    /// The caller's arena cannot hold what the plan needs. Checked before any work starts.
    ArenaTooSmall {
        /// Bytes the plan needs (including alignment padding).
        need: usize,
        /// Bytes the caller provided.
        have: usize,
    },
    /// A slice or tensor argument does not have the shape an operator requires.
    Shape(ShapeError),
    /// A weight blob failed validation.
    Blob(BlobError),
    /// A camera failed validation.
    Camera(CameraError),
    /// A depth range is empty, inverted or not finite.
    DepthRange {
        /// Near bound given.
        d_min: f32,
        /// Far bound given.
        d_max: f32,
    },
    /// A scalar parameter is outside the values the operator accepts.
    InvalidParameter {
        /// Which parameter.
        what: &'static str,
    },
}

/// Shape and length problems in operator arguments.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ShapeError {
    /// A slice has the wrong number of elements for the dimensions given with it.
    LengthMismatch {
        /// Which argument.
        what: &'static str,
        /// Elements provided.
        got: usize,
        /// Elements the dimensions require.
        expected: usize,
    },
    /// A dimension is zero where the operator needs at least one element.
    ZeroDimension {
        /// Which dimension.
        what: &'static str,
    },
    /// A dimension combination the operator does not support (e.g. channels not divisible
    /// by groups, an unsupported kernel size).
    Unsupported {
        /// Which dimension or parameter.
        what: &'static str,
        /// The offending value.
        got: usize,
    },
    /// A size computation would overflow `usize`.
    Overflow,
    /// A (dilated) kernel spans more samples than the (padded) input along one axis, so the
    /// operator would have no output.
    KernelExceedsInput {
        /// Which axis.
        what: &'static str,
        /// Samples the dilated kernel spans: `dilation * (kernel - 1) + 1`.
        span: usize,
        /// Samples available along the axis, padding included.
        input: usize,
    },
}

/// Weight-blob validation failures. `offset` fields are byte offsets into the blob.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum BlobError {
    /// The blob is shorter than a structure it must contain.
    Truncated {
        /// Bytes available.
        got: usize,
        /// Bytes required.
        expected: usize,
    },
    /// The first bytes are not the blob magic.
    BadMagic {
        /// The bytes found.
        got: [u8; 4],
    },
    /// The format version is not one this kernel reads.
    UnsupportedVersion {
        /// Version found.
        got: u16,
        /// Version this kernel reads.
        expected: u16,
    },
}

/// Camera validation failures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum CameraError {
    /// An intrinsic or extrinsic entry is NaN or infinite.
    NonFinite,
    /// The intrinsics cannot be inverted (zero or tiny focal length).
    SingularIntrinsics,
}

impl From<ShapeError> for Error {
    fn from(e: ShapeError) -> Self {
        Error::Shape(e)
    }
}

impl From<BlobError> for Error {
    fn from(e: BlobError) -> Self {
        Error::Blob(e)
    }
}

impl From<CameraError> for Error {
    fn from(e: CameraError) -> Self {
        Error::Camera(e)
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::ArenaTooSmall { need, have } => {
                write!(f, "arena too small: need {need} bytes, have {have}")
            }
            Error::Shape(e) => write!(f, "shape error: {e}"),
            Error::Blob(e) => write!(f, "weight blob error: {e}"),
            Error::Camera(e) => write!(f, "camera error: {e}"),
            Error::DepthRange { d_min, d_max } => {
                write!(
                    f,
                    "invalid depth range [{d_min}, {d_max}]: need finite 0 < d_min < d_max"
                )
            }
            Error::InvalidParameter { what } => write!(f, "invalid parameter: {what}"),
        }
    }
}

impl fmt::Display for ShapeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ShapeError::LengthMismatch {
                what,
                got,
                expected,
            } => {
                write!(f, "{what}: got {got} elements, expected {expected}")
            }
            ShapeError::ZeroDimension { what } => write!(f, "{what} must be at least 1"),
            ShapeError::Unsupported { what, got } => write!(f, "{what} = {got} is not supported"),
            ShapeError::Overflow => write!(f, "size computation overflows usize"),
            ShapeError::KernelExceedsInput { what, span, input } => write!(
                f,
                "{what}: kernel spans {span} samples but the padded input has only {input}"
            ),
        }
    }
}

impl fmt::Display for BlobError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BlobError::Truncated { got, expected } => {
                write!(f, "truncated: {got} bytes, need at least {expected}")
            }
            BlobError::BadMagic { got } => write!(f, "bad magic {got:02x?}"),
            BlobError::UnsupportedVersion { got, expected } => {
                write!(f, "format version {got}, this kernel reads {expected}")
            }
        }
    }
}

impl fmt::Display for CameraError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CameraError::NonFinite => write!(f, "camera has a NaN or infinite entry"),
            CameraError::SingularIntrinsics => write!(f, "camera intrinsics are singular"),
        }
    }
}

impl core::error::Error for Error {}
impl core::error::Error for ShapeError {}
impl core::error::Error for BlobError {}
impl core::error::Error for CameraError {}
