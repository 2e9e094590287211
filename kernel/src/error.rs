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
    /// A blob's tensors do not form the network its config describes (`net::ModelWeights`).
    Model(ModelError),
    /// A tile layout or a tile's source footprint cannot be built (`net::tile`).
    Tile(TileError),
    /// The network produced non-finite values: its inputs (depth range, priors, cameras) or
    /// weights lie outside what it can resolve. Checked after every stage and the refinement.
    NonFiniteOutput {
        /// Which output: `"stage 1 depth"`, `"stage 2 depth"`, `"stage 3 depth"` or
        /// `"refined depth"`.
        what: &'static str,
        /// Non-finite values.
        count: usize,
        /// Values in the output.
        of: usize,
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
    /// A caller-provided scratch slice is shorter than the operator needs (query the
    /// operator's `*_scratch_len` function for the size).
    ScratchTooSmall {
        /// Elements the operator needs.
        need: usize,
        /// Elements provided.
        have: usize,
    },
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
    /// The blob's start address is not aligned enough for zero-copy f32 views.
    MisalignedBase {
        /// Alignment required (bytes).
        required: usize,
        /// The address modulo `required`.
        got: usize,
    },
    /// The slice is longer than the blob's declared length.
    TrailingBytes {
        /// Bytes given.
        got: usize,
        /// Declared blob length.
        expected: usize,
    },
    /// The CRC-32 stored in the header does not match the blob's contents.
    ChecksumMismatch {
        /// CRC computed over the blob.
        got: u32,
        /// CRC stored in the header.
        expected: u32,
    },
    /// A reserved field or reserved padding is not zero.
    NonZeroReserved {
        /// Byte offset of the offending field.
        offset: usize,
    },
    /// A model-config value is out of range.
    BadConfig {
        /// Which config field.
        field: &'static str,
    },
    /// The data-area offset in the header is not where the format puts it.
    BadDataOffset {
        /// Offset found.
        got: usize,
        /// Offset the tensor count implies.
        expected: usize,
    },
    /// A tensor name is empty, not UTF-8, or not NUL-padded.
    BadName {
        /// Tensor index in the table.
        index: usize,
    },
    /// A tensor name repeats an earlier one.
    DuplicateName {
        /// Tensor index of the repeat.
        index: usize,
        /// Index of the first tensor with that name.
        first: usize,
    },
    /// A tensor's dtype code is not one the format defines.
    BadDType {
        /// Tensor index.
        index: usize,
        /// Code found.
        got: u8,
    },
    /// A tensor's rank is 0 or above the maximum, or a used dimension is zero.
    BadShape {
        /// Tensor index.
        index: usize,
    },
    /// A tensor's element count or byte length overflows.
    SizeOverflow {
        /// Tensor index.
        index: usize,
    },
    /// A tensor's data length differs from product(shape) * dtype size.
    ShapeMismatch {
        /// Tensor index.
        index: usize,
        /// Byte length stored.
        got: usize,
        /// Byte length the shape and dtype imply.
        expected: usize,
    },
    /// A tensor's scale count is wrong: int8 needs one per output channel (`shape[0]`), other
    /// dtypes none.
    ScaleCount {
        /// Tensor index.
        index: usize,
        /// Count stored.
        got: usize,
        /// Count required.
        expected: usize,
    },
    /// A tensor's data or scale region lies (partly) outside the data area.
    TensorOutOfBounds {
        /// Tensor index.
        index: usize,
    },
    /// A tensor's data or scale offset is not a multiple of the data alignment.
    Misaligned {
        /// Tensor index.
        index: usize,
        /// The offending offset.
        offset: usize,
    },
    /// Two regions (data or scales) overlap.
    Overlap {
        /// Tensor owning the earlier-listed region.
        a: usize,
        /// Tensor owning the later-listed region (equal to `a` if a tensor's data and scales
        /// overlap).
        b: usize,
    },
    /// An int8 scale is NaN, zero, negative, or above `blob::MAX_SCALE` (`f32::MAX / 128`,
    /// beyond which `q * scale` can overflow to infinity).
    BadScale {
        /// Tensor index.
        index: usize,
    },
    /// An f32 or f16 weight is NaN or infinite.
    NonFiniteWeight {
        /// Tensor index.
        index: usize,
    },
    /// An f32 weight is finite but larger in magnitude than `blob::MAX_WEIGHT` (1e6).
    WeightTooLarge {
        /// Tensor index.
        index: usize,
        /// Position of the first such weight in the tensor's data.
        element: usize,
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
    /// The rotation is not a proper rotation: `R^T R` is not the identity or `det R` is not
    /// `+1` (a reflection), beyond the tolerance.
    NotRotation,
    /// A full intrinsic matrix is not a skew-free pinhole `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`.
    NotPinhole,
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

/// Which tensor of a layer a [`ModelError`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum TensorPart {
    /// `<layer>.weight` (a layer norm's gamma).
    Weight,
    /// `<layer>.bias` (a layer norm's beta).
    Bias,
}

impl TensorPart {
    /// The export-name suffix: `"weight"` or `"bias"`.
    pub const fn suffix(self) -> &'static str {
        match self {
            TensorPart::Weight => "weight",
            TensorPart::Bias => "bias",
        }
    }
}

/// Binding a parsed blob to the network (`net::ModelWeights::bind`) failed. Every case names
/// the tensor as `<layer>.<part>` (the export name, docs/architecture.md sec. 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ModelError {
    /// A tensor the network needs is not in the blob.
    MissingTensor {
        /// Layer name (export path without the suffix).
        layer: &'static str,
        /// Weight or bias.
        part: TensorPart,
    },
    /// A tensor's shape differs from the one the config implies. Shapes are padded with
    /// zeros past their rank.
    WrongShape {
        /// Layer name.
        layer: &'static str,
        /// Weight or bias.
        part: TensorPart,
        /// Shape stored in the blob.
        got: [usize; 5],
        /// Shape the config implies.
        expected: [usize; 5],
    },
    /// A bias or layer-norm parameter is not stored as f32 (the kernel reads them as `&[f32]`).
    NotF32 {
        /// Layer name.
        layer: &'static str,
        /// Weight or bias.
        part: TensorPart,
    },
    /// The blob was exported for a different configuration than the caller requires (for
    /// example an `edge` blob given to a `paper` build).
    ConfigMismatch {
        /// Architecture id the caller requires.
        expected: u32,
        /// Architecture id in the blob's config block.
        got: u32,
    },
    /// A config width the network's structure cannot use (the FPN needs an even
    /// `feature_channels`, its head having `2 b` channels for base `b`).
    UnsupportedConfig {
        /// Which config field.
        field: &'static str,
        /// Its value.
        got: usize,
    },
}

impl From<ModelError> for Error {
    fn from(e: ModelError) -> Self {
        Error::Model(e)
    }
}

/// Writes the used (non-zero-padded) prefix of a shape as `[a, b, c]`.
fn write_shape(f: &mut fmt::Formatter<'_>, shape: &[usize; 5]) -> fmt::Result {
    let rank = shape.iter().rposition(|&d| d != 0).map_or(0, |i| i + 1);
    write!(f, "{:?}", &shape[..rank])
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ModelError::MissingTensor { layer, part } => {
                write!(f, "tensor {layer}.{} is missing", part.suffix())
            }
            ModelError::WrongShape {
                layer,
                part,
                got,
                expected,
            } => {
                write!(f, "tensor {layer}.{} has shape ", part.suffix())?;
                write_shape(f, got)?;
                write!(f, ", the config needs ")?;
                write_shape(f, expected)
            }
            ModelError::NotF32 { layer, part } => {
                write!(f, "tensor {layer}.{} must be stored as f32", part.suffix())
            }
            ModelError::ConfigMismatch { expected, got } => write!(
                f,
                "blob is for architecture {got}, this build needs architecture {expected}"
            ),
            ModelError::UnsupportedConfig { field, got } => {
                write!(
                    f,
                    "config field {field} = {got} is not supported by the network"
                )
            }
        }
    }
}

impl core::error::Error for ModelError {}

/// Laying out tiles or computing a tile's source windows failed (`net::tile`). Sizes are in
/// the pixels the variant names (half-resolution grid for cores, full resolution for source
/// windows).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum TileError {
    /// A tile or image size is zero.
    ZeroSize {
        /// Which size.
        what: &'static str,
    },
    /// The image is not a multiple of the network's size divisor, so no aligned window can
    /// cover its edge (full-resolution pixels).
    ImageNotAligned {
        /// Image width given.
        width: usize,
        /// Image height given.
        height: usize,
        /// Required multiple.
        multiple: usize,
    },
    /// A core rectangle does not fit in the half-resolution grid.
    CoreExceedsImage {
        /// Core right edge (exclusive) or width needed.
        need_w: usize,
        /// Core bottom edge (exclusive) or height needed.
        need_h: usize,
        /// Half-resolution grid width.
        have_w: usize,
        /// Half-resolution grid height.
        have_h: usize,
    },
    /// A tile index past the end of the grid.
    IndexOutOfRange {
        /// Index asked for.
        index: usize,
        /// Number of tiles.
        count: usize,
    },
    /// Some candidate point of the tile is not in front of the source camera, so its
    /// footprint in the source image is unbounded.
    BehindSource,
    /// The tile's source window (clamped to the source image) exceeds the caller's budget;
    /// the driver should split the tile.
    FootprintTooLarge {
        /// Window width needed (full-resolution source pixels).
        need_w: usize,
        /// Window height needed.
        need_h: usize,
        /// Largest width allowed.
        max_w: usize,
        /// Largest height allowed.
        max_h: usize,
    },
    /// A tile spec whose output does not hold its core, whose crop is not the output's size,
    /// leaves the window, or does not sit where the output is (or whose window is not a
    /// multiple of the alignment).
    InconsistentSpec,
    /// A blend overlap larger than the halo: the tile's outputs would reach past its window.
    OverlapExceedsHalo {
        /// Overlap asked for (half-resolution pixels).
        overlap: usize,
        /// The halo, the largest overlap allowed.
        halo: usize,
    },
    /// A tile's outputs fall outside the rows a blend band holds (half-resolution rows,
    /// half-open).
    OutsideBand {
        /// First row the tile writes.
        need_start: usize,
        /// One past the last row it writes.
        need_end: usize,
        /// First row the band holds.
        band_start: usize,
        /// One past the last row the band holds (or may take).
        band_end: usize,
    },
    /// A tile's reference window exceeds the window the arena was planned for.
    WindowTooLarge {
        /// Window width of the tile (full-resolution pixels).
        need_w: usize,
        /// Window height of the tile.
        need_h: usize,
        /// Planned width.
        max_w: usize,
        /// Planned height.
        max_h: usize,
    },
}

impl From<TileError> for Error {
    fn from(e: TileError) -> Self {
        Error::Tile(e)
    }
}

impl fmt::Display for TileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TileError::ZeroSize { what } => write!(f, "{what} must be at least 1"),
            TileError::ImageNotAligned {
                width,
                height,
                multiple,
            } => write!(
                f,
                "image {width}x{height} is not a multiple of {multiple} in both dimensions"
            ),
            TileError::CoreExceedsImage {
                need_w,
                need_h,
                have_w,
                have_h,
            } => write!(
                f,
                "tile core needs {need_w}x{need_h} but the half-resolution grid is {have_w}x{have_h}"
            ),
            TileError::IndexOutOfRange { index, count } => {
                write!(f, "tile index {index} out of range (grid has {count} tiles)")
            }
            TileError::BehindSource => {
                write!(f, "a tile candidate lies behind the source camera (unbounded footprint)")
            }
            TileError::FootprintTooLarge {
                need_w,
                need_h,
                max_w,
                max_h,
            } => write!(
                f,
                "source window {need_w}x{need_h} exceeds the budget {max_w}x{max_h}; split the tile"
            ),
            TileError::InconsistentSpec => write!(
                f,
                "tile spec is inconsistent: its output must hold the core, its crop must be the output's size, inside the window, at the output"
            ),
            TileError::OverlapExceedsHalo { overlap, halo } => write!(
                f,
                "blend overlap {overlap} exceeds the halo {halo}: a tile's outputs must lie in its window"
            ),
            TileError::OutsideBand {
                need_start,
                need_end,
                band_start,
                band_end,
            } => write!(
                f,
                "rows {need_start}..{need_end} are outside the blend band's rows {band_start}..{band_end}"
            ),
            TileError::WindowTooLarge {
                need_w,
                need_h,
                max_w,
                max_h,
            } => write!(
                f,
                "tile window {need_w}x{need_h} exceeds the planned window {max_w}x{max_h}"
            ),
        }
    }
}

impl core::error::Error for TileError {}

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
            Error::Model(e) => write!(f, "model error: {e}"),
            Error::Tile(e) => write!(f, "tile error: {e}"),
            Error::NonFiniteOutput { what, count, of } => write!(
                f,
                "{what}: {count} of {of} values are not finite (the depth range, priors, \
                 cameras or weights are outside what the network resolves)"
            ),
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
            ShapeError::ScratchTooSmall { need, have } => {
                write!(f, "scratch too small: need {need} elements, have {have}")
            }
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
            BlobError::MisalignedBase { required, got } => write!(
                f,
                "blob start address is {got} mod {required}, must be {required}-byte aligned"
            ),
            BlobError::TrailingBytes { got, expected } => {
                write!(f, "{got} bytes given, blob declares {expected}")
            }
            BlobError::ChecksumMismatch { got, expected } => {
                write!(
                    f,
                    "CRC-32 {got:#010x} does not match stored {expected:#010x}"
                )
            }
            BlobError::NonZeroReserved { offset } => {
                write!(f, "reserved field at byte {offset} is not zero")
            }
            BlobError::BadConfig { field } => write!(f, "config field {field} out of range"),
            BlobError::BadDataOffset { got, expected } => {
                write!(f, "data area at byte {got}, format puts it at {expected}")
            }
            BlobError::BadName { index } => {
                write!(f, "tensor {index}: name empty, not UTF-8 or not NUL-padded")
            }
            BlobError::DuplicateName { index, first } => {
                write!(f, "tensor {index}: name repeats tensor {first}")
            }
            BlobError::BadDType { index, got } => {
                write!(f, "tensor {index}: unknown dtype code {got}")
            }
            BlobError::BadShape { index } => {
                write!(f, "tensor {index}: rank not in 1..=5 or a zero dimension")
            }
            BlobError::SizeOverflow { index } => write!(f, "tensor {index}: size overflows"),
            BlobError::ShapeMismatch {
                index,
                got,
                expected,
            } => write!(
                f,
                "tensor {index}: {got} data bytes, shape and dtype need {expected}"
            ),
            BlobError::ScaleCount {
                index,
                got,
                expected,
            } => write!(f, "tensor {index}: {got} scales, expected {expected}"),
            BlobError::TensorOutOfBounds { index } => {
                write!(f, "tensor {index}: data or scales outside the data area")
            }
            BlobError::Misaligned { index, offset } => {
                write!(f, "tensor {index}: offset {offset} is not 16-byte aligned")
            }
            BlobError::Overlap { a, b } => write!(f, "regions of tensors {a} and {b} overlap"),
            BlobError::BadScale { index } => {
                write!(f, "tensor {index}: a scale is not in (0, f32::MAX / 128]")
            }
            BlobError::NonFiniteWeight { index } => {
                write!(f, "tensor {index}: a weight is NaN or infinite")
            }
            BlobError::WeightTooLarge { index, element } => write!(
                f,
                "tensor {index}: weight {element} is larger in magnitude than {:e} (no trained \
                 weight of this network is near it)",
                crate::blob::MAX_WEIGHT
            ),
        }
    }
}

impl fmt::Display for CameraError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CameraError::NonFinite => write!(f, "camera has a NaN or infinite entry"),
            CameraError::SingularIntrinsics => write!(f, "camera intrinsics are singular"),
            CameraError::NotRotation => {
                write!(f, "camera rotation is not orthonormal with determinant +1")
            }
            CameraError::NotPinhole => write!(
                f,
                "intrinsic matrix is not [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (skew unsupported)"
            ),
        }
    }
}

impl core::error::Error for Error {}
impl core::error::Error for ShapeError {}
impl core::error::Error for BlobError {}
impl core::error::Error for CameraError {}
