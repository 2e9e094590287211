//! Status codes: every kernel error mapped onto a stable number, and its text.

use adr_mvs_kernel::error::{BlobError, Error, TileError};
use core::ffi::c_char;

/// What a call returned. Stable numbers: new codes are added, existing ones never change.
#[repr(i32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AdrStatus {
    /// Success.
    Ok = 0,
    /// A required pointer was null.
    NullPointer = 1,
    /// A pointer was not aligned for its element type.
    Misaligned = 2,
    /// An argument out of range (views, sizes that overflow, a tile that is not the grid's).
    BadArgument = 3,
    /// The arena is smaller than the tile's plan (see `adr_tile_arena_bytes`).
    ArenaTooSmall = 10,
    /// A tensor, image or buffer of the wrong size, or a size the network does not support
    /// (e.g. not a multiple of 16).
    Shape = 11,
    /// The blob is shorter than its header says.
    BlobTruncated = 20,
    /// The bytes are not a weight blob.
    BlobBadMagic = 21,
    /// A blob format version this library does not read.
    BlobUnsupportedVersion = 22,
    /// The blob's CRC-32 does not match its bytes (corrupted or partly written).
    BlobChecksum = 23,
    /// The blob's base address is not 4-byte aligned.
    BlobMisaligned = 24,
    /// Another defect of the blob: configuration, tensor table, values.
    BlobInvalid = 25,
    /// The blob's tensors do not match the network (missing tensor, wrong shape, other
    /// configuration).
    Model = 26,
    /// A camera that is not finite, not a rotation or has a degenerate focal length.
    Camera = 30,
    /// An empty, inverted or non-finite depth range.
    DepthRange = 31,
    /// A bad scalar: interval, statistics, mono range, tile limits.
    InvalidParameter = 32,
    /// A tile's sources need a larger source window than planned: plan larger sources or
    /// split the tile.
    TileFootprintTooLarge = 40,
    /// Another tile error: the tile leaves the image, wrong sizes, outside the blend band.
    Tile = 41,
    /// A stage's depth came out non-finite: the tile's outputs are not to be used.
    NonFiniteOutput = 50,
    /// A kernel error this version of the API does not name yet.
    Other = 99,
}

impl From<Error> for AdrStatus {
    fn from(e: Error) -> Self {
        match e {
            Error::ArenaTooSmall { .. } => AdrStatus::ArenaTooSmall,
            Error::Shape(_) => AdrStatus::Shape,
            Error::Blob(b) => match b {
                BlobError::Truncated { .. } => AdrStatus::BlobTruncated,
                BlobError::BadMagic { .. } => AdrStatus::BlobBadMagic,
                BlobError::UnsupportedVersion { .. } => AdrStatus::BlobUnsupportedVersion,
                BlobError::ChecksumMismatch { .. } => AdrStatus::BlobChecksum,
                BlobError::MisalignedBase { .. } => AdrStatus::BlobMisaligned,
                _ => AdrStatus::BlobInvalid,
            },
            Error::Model(_) => AdrStatus::Model,
            Error::Camera(_) => AdrStatus::Camera,
            Error::DepthRange { .. } => AdrStatus::DepthRange,
            Error::InvalidParameter { .. } => AdrStatus::InvalidParameter,
            Error::Tile(TileError::FootprintTooLarge { .. }) => AdrStatus::TileFootprintTooLarge,
            Error::Tile(_) => AdrStatus::Tile,
            Error::NonFiniteOutput { .. } => AdrStatus::NonFiniteOutput,
            _ => AdrStatus::Other,
        }
    }
}

impl AdrStatus {
    /// Every status, for tests and tables.
    pub const ALL: [AdrStatus; 20] = [
        AdrStatus::Ok,
        AdrStatus::NullPointer,
        AdrStatus::Misaligned,
        AdrStatus::BadArgument,
        AdrStatus::ArenaTooSmall,
        AdrStatus::Shape,
        AdrStatus::BlobTruncated,
        AdrStatus::BlobBadMagic,
        AdrStatus::BlobUnsupportedVersion,
        AdrStatus::BlobChecksum,
        AdrStatus::BlobMisaligned,
        AdrStatus::BlobInvalid,
        AdrStatus::Model,
        AdrStatus::Camera,
        AdrStatus::DepthRange,
        AdrStatus::InvalidParameter,
        AdrStatus::TileFootprintTooLarge,
        AdrStatus::Tile,
        AdrStatus::NonFiniteOutput,
        AdrStatus::Other,
    ];

    /// The status's text, NUL-terminated.
    pub const fn message(self) -> &'static [u8] {
        match self {
            AdrStatus::Ok => b"ok\0",
            AdrStatus::NullPointer => b"a required pointer is null\0",
            AdrStatus::Misaligned => b"a pointer is not aligned for its element type\0",
            AdrStatus::BadArgument => b"an argument is out of range\0",
            AdrStatus::ArenaTooSmall => {
                b"the arena is smaller than the tile's plan (adr_tile_arena_bytes)\0"
            }
            AdrStatus::Shape => b"a buffer or image of the wrong size, or an unsupported size\0",
            AdrStatus::BlobTruncated => b"weight blob truncated\0",
            AdrStatus::BlobBadMagic => b"not a weight blob (bad magic)\0",
            AdrStatus::BlobUnsupportedVersion => b"unsupported weight blob version\0",
            AdrStatus::BlobChecksum => b"weight blob checksum mismatch (corrupted)\0",
            AdrStatus::BlobMisaligned => b"weight blob base address not 4-byte aligned\0",
            AdrStatus::BlobInvalid => b"invalid weight blob (config, tensor table or values)\0",
            AdrStatus::Model => b"the blob's tensors do not match the network\0",
            AdrStatus::Camera => b"invalid camera\0",
            AdrStatus::DepthRange => b"invalid depth range\0",
            AdrStatus::InvalidParameter => b"invalid parameter\0",
            AdrStatus::TileFootprintTooLarge => {
                b"tile footprint exceeds the planned source window (plan larger sources or split the tile)\0"
            }
            AdrStatus::Tile => b"tile error\0",
            AdrStatus::NonFiniteOutput => b"the network's output is not finite\0",
            AdrStatus::Other => b"kernel error\0",
        }
    }
}

/// Text for a status code returned by this library (NUL-terminated, static; never null).
/// An unknown code gives "unknown status".
#[no_mangle]
pub extern "C" fn adr_status_message(status: i32) -> *const c_char {
    let text: &'static [u8] = AdrStatus::ALL
        .iter()
        .find(|s| **s as i32 == status)
        .map_or(b"unknown status\0", |s| s.message());
    text.as_ptr().cast()
}
