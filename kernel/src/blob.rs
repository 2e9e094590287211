//! The versioned weight blob: parsed in place and validated once (see `docs/formats.md`).
//!
//! [`Blob::parse`] checks everything a hostile or corrupted blob could get wrong (lengths,
//! magic, version, CRC-32, config ranges, table bounds, region bounds, alignment and overlap,
//! shapes against byte lengths with overflow-checked arithmetic, finite weights, finite
//! positive int8 scales, UTF-8 unique names, zero reserved fields) and returns a typed
//! [`BlobError`] for the first problem. After that, lookups cannot fail structurally: a
//! [`Tensor`] is a zero-copy view into the blob's bytes.
//!
//! The views are zero-copy, so the blob's first byte must be at least 4-byte aligned (f32
//! data sits at 16-byte aligned offsets from it). A blob baked into firmware with
//! `include_bytes!` has alignment 1; wrap it with [`include_blob!`](crate::include_blob) or
//! [`AlignedBlob`]:
//!
//! ```ignore
//! static WEIGHTS: &[u8] = adr_mvs_kernel::include_blob!("../models/edge-int8.blob");
//! let blob = adr_mvs_kernel::blob::Blob::parse(WEIGHTS)?;
//! ```
//!
//! Byte order is little-endian; the zero-copy views therefore need a little-endian target
//! (every target this kernel is built for: Cortex-M, x86-64, AArch64 in its usual mode).

use crate::error::BlobError;
use crate::ops::volume::VolumeFormat;
use crate::weights::{DType, Weights};
use half::f16;

#[cfg(target_endian = "big")]
compile_error!("the weight blob's zero-copy views need a little-endian target");

/// The four bytes every blob starts with.
pub const MAGIC: [u8; 4] = *b"ADRW";
/// The format version this kernel reads and the quantize tool writes.
pub const FORMAT_VERSION: u16 = 1;
/// Length of the fixed header (magic .. reserved), at offset 0.
pub const HEADER_LEN: usize = 32;
/// Offset of the CRC-32 field in the header; the CRC covers every other byte of the blob.
pub const CRC_OFFSET: usize = 8;
/// Offset of the declared total length (u32) in the header.
pub const TOTAL_LEN_OFFSET: usize = 12;
/// Offset of the tensor count (u32) in the header.
pub const COUNT_OFFSET: usize = 16;
/// Offset of the data-area offset (u32) in the header.
pub const DATA_OFFSET_OFFSET: usize = 20;
/// Offset of the config block.
pub const CONFIG_OFFSET: usize = HEADER_LEN;
/// Length of the config block.
pub const CONFIG_LEN: usize = 64;
/// Offset of the tensor table (the first entry).
pub const TABLE_OFFSET: usize = CONFIG_OFFSET + CONFIG_LEN;
/// Length of one tensor-table entry.
pub const ENTRY_LEN: usize = 96;
/// Length of the fixed, NUL-padded name field of an entry (the longest name, in bytes).
pub const NAME_LEN: usize = 48;
/// Highest tensor rank the format stores.
pub const MAX_RANK: usize = 5;
/// Alignment of every data and scale region, relative to the blob's start.
pub const DATA_ALIGN: usize = 16;
/// Alignment the blob's start address needs for zero-copy f32 views.
pub const BASE_ALIGN: usize = 4;
/// Largest channel count a config may declare.
pub const MAX_CHANNELS: usize = 1024;
/// Largest depth-candidate count a config may declare for a stage.
pub const MAX_CANDIDATES: usize = 256;
/// Largest int8 scale a blob may hold: `f32::MAX / 128`, so that every dequantised weight
/// `q * scale` (with `q` in `-128..=127`) is finite.
pub const MAX_SCALE: f32 = f32::MAX / 128.0;
/// Largest magnitude an f32 weight may have. Trained weights of this network stay below 10
/// (the committed model's largest is 7.8); a value near `f32::MAX` is finite but makes every
/// depth of the network non-finite, so a blob holding one is rejected at load. (An f16 weight
/// is always below it: the largest f16 is 65504.)
pub const MAX_WEIGHT: f32 = 1.0e6;

/// Field offsets inside a tensor-table entry.
pub mod entry {
    /// Name, `NAME_LEN` bytes, UTF-8, NUL-padded.
    pub const NAME: usize = 0;
    /// dtype code, u8: 0 = f32, 1 = f16, 2 = int8.
    pub const DTYPE: usize = 48;
    /// Rank, u8, 1..=5.
    pub const RANK: usize = 49;
    /// Reserved u16, zero.
    pub const RESERVED0: usize = 50;
    /// Shape, 5 x u32; entries past the rank are zero.
    pub const SHAPE: usize = 52;
    /// Data offset from the blob start, u32.
    pub const DATA_OFFSET: usize = 72;
    /// Data length in bytes, u32.
    pub const DATA_LEN: usize = 76;
    /// Scale offset from the blob start, u32 (int8 only, else zero).
    pub const SCALE_OFFSET: usize = 80;
    /// Number of f32 scales, u32 (int8: `shape[0]`, else zero).
    pub const SCALE_COUNT: usize = 84;
    /// Reserved, 8 bytes, zero.
    pub const RESERVED1: usize = 88;
}

// ---------------------------------------------------------------------------------------------
// CRC-32/ISO-HDLC

/// Reflected polynomial of CRC-32/ISO-HDLC (0x04C11DB7 bit-reversed).
const CRC_POLY: u32 = 0xEDB8_8320;

const fn crc_table() -> [u32; 256] {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ CRC_POLY
            } else {
                c >> 1
            };
            k += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
}

static CRC_TABLE: [u32; 256] = crc_table();

/// Streaming CRC-32/ISO-HDLC (the zlib / PNG / Ethernet CRC): reflected polynomial
/// 0x04C11DB7, initial value and final XOR 0xFFFFFFFF. `crc32(b"123456789") == 0xCBF43926`.
#[derive(Debug, Clone, Copy)]
pub struct Crc32(u32);

impl Default for Crc32 {
    fn default() -> Self {
        Self::new()
    }
}

impl Crc32 {
    /// A fresh CRC.
    pub const fn new() -> Self {
        Crc32(0xFFFF_FFFF)
    }

    /// Feed bytes.
    pub fn update(&mut self, bytes: &[u8]) {
        let mut c = self.0;
        for &b in bytes {
            // The index is masked to 0..=255, inside the 256-entry table.
            c = CRC_TABLE[((c ^ u32::from(b)) & 0xFF) as usize] ^ (c >> 8);
        }
        self.0 = c;
    }

    /// The CRC of everything fed so far.
    pub const fn finish(&self) -> u32 {
        self.0 ^ 0xFFFF_FFFF
    }
}

/// CRC-32/ISO-HDLC of `bytes`.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut c = Crc32::new();
    c.update(bytes);
    c.finish()
}

/// The checksum a blob's header must hold: the CRC-32 of every byte except the four at
/// [`CRC_OFFSET`] (bytes `0..8` followed by `12..`). Shorter input is checksummed as far as
/// it goes.
pub fn blob_checksum(blob: &[u8]) -> u32 {
    let mut c = Crc32::new();
    c.update(blob.get(..CRC_OFFSET).unwrap_or(blob));
    c.update(blob.get(CRC_OFFSET + 4..).unwrap_or(&[]));
    c.finish()
}

/// Store [`blob_checksum`] in the header (used by the writer, and by tests that edit a blob
/// and want structural validation to run past the checksum).
///
/// # Errors
/// [`BlobError::Truncated`] if `blob` is shorter than the header.
pub fn write_checksum(blob: &mut [u8]) -> Result<(), BlobError> {
    let crc = blob_checksum(blob);
    let got = blob.len();
    let field = blob
        .get_mut(CRC_OFFSET..CRC_OFFSET + 4)
        .filter(|_| got >= HEADER_LEN)
        .ok_or(BlobError::Truncated {
            got,
            expected: HEADER_LEN,
        })?;
    field.copy_from_slice(&crc.to_le_bytes());
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Little-endian field access

fn u32_at(b: &[u8], off: usize) -> Option<u32> {
    let s = b.get(off..off.checked_add(4)?)?;
    Some(u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
}

fn u16_at(b: &[u8], off: usize) -> Option<u16> {
    let s = b.get(off..off.checked_add(2)?)?;
    Some(u16::from_le_bytes([s[0], s[1]]))
}

/// `usize` from a stored u32 (lossless on the 32- and 64-bit targets the kernel supports).
fn usize_at(b: &[u8], off: usize) -> Option<usize> {
    u32_at(b, off).and_then(|v| usize::try_from(v).ok())
}

/// Error for a field read that prior length checks make impossible to fail.
const fn short(b: &[u8], expected: usize) -> BlobError {
    BlobError::Truncated {
        got: b.len(),
        expected,
    }
}

/// Zero check for a reserved byte range at `off..off + len`.
fn check_zero(b: &[u8], off: usize, len: usize) -> Result<(), BlobError> {
    let end = off + len;
    let s = b.get(off..end).ok_or(short(b, end))?;
    match s.iter().position(|&x| x != 0) {
        Some(p) => Err(BlobError::NonZeroReserved { offset: off + p }),
        None => Ok(()),
    }
}

// ---------------------------------------------------------------------------------------------
// Config

/// Which width configuration the weights are for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Architecture {
    /// The paper's widths (code 0).
    Paper,
    /// The narrower edge configuration (code 1).
    Edge,
}

impl Architecture {
    /// The code stored in the blob.
    pub const fn code(self) -> u32 {
        match self {
            Architecture::Paper => 0,
            Architecture::Edge => 1,
        }
    }

    /// The architecture for a stored code, if defined.
    pub const fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Architecture::Paper),
            1 => Some(Architecture::Edge),
            _ => None,
        }
    }
}

/// The network configuration a blob's weights were trained for (the blob's config block).
///
/// Channel counts are in `1..=MAX_CHANNELS`, candidate counts in `2..=MAX_CANDIDATES` (the
/// regression and range spacing need at least two candidates).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ModelConfig {
    /// Width configuration.
    pub architecture: Architecture,
    /// Channels of the half-resolution feature map fed to every stage.
    pub feature_channels: usize,
    /// Depth-range-predictor channels C_r.
    pub drp_channels: usize,
    /// Base channels of the 3D U-Net (doubling per level).
    pub unet_base_channels: usize,
    /// Depth candidates per stage.
    pub candidates: [usize; 3],
    /// Channels of the normal-guided depth refinement.
    pub ndr_channels: usize,
    /// How the U-Net stores its volumes while it runs. A run-time choice, not part of the
    /// blob: a parsed blob says [`VolumeFormat::F32`]; set it on the weights' config before
    /// planning the arena ([`ModelConfig::with_volumes`]). [`VolumeFormat::F16`] halves the
    /// U-Net's memory, the largest part of a stage's, at about 1e-3 relative rounding of
    /// its activations (docs/memory.md).
    pub volumes: VolumeFormat,
}

/// Offsets of the config fields from the start of the config block (each a u32).
mod config_field {
    pub const ARCHITECTURE: usize = 0;
    pub const FEATURE_CHANNELS: usize = 4;
    pub const DRP_CHANNELS: usize = 8;
    pub const UNET_BASE_CHANNELS: usize = 12;
    pub const CANDIDATES: usize = 16;
    pub const NDR_CHANNELS: usize = 28;
    pub const RESERVED: usize = 32;
}

impl ModelConfig {
    /// The paper's configuration: 16 feature channels, C_r = 16, U-Net base 8, 48/32/8
    /// candidates, 8 refinement channels.
    pub const PAPER: ModelConfig = ModelConfig {
        architecture: Architecture::Paper,
        feature_channels: 16,
        drp_channels: 16,
        unet_base_channels: 8,
        candidates: [48, 32, 8],
        ndr_channels: 8,
        volumes: VolumeFormat::F32,
    };

    /// The edge configuration (train/adrmvs/config.py `EDGE`): half the paper's widths, the
    /// same candidate budgets.
    pub const EDGE: ModelConfig = ModelConfig {
        architecture: Architecture::Edge,
        feature_channels: 8,
        drp_channels: 8,
        unet_base_channels: 4,
        candidates: [48, 32, 8],
        ndr_channels: 4,
        volumes: VolumeFormat::F32,
    };

    /// This configuration with the U-Net's volumes stored as `volumes`.
    pub const fn with_volumes(self, volumes: VolumeFormat) -> Self {
        ModelConfig { volumes, ..self }
    }

    /// Check every field's range.
    ///
    /// # Errors
    /// [`BlobError::BadConfig`] naming the first field out of range.
    pub fn validate(&self) -> Result<(), BlobError> {
        let channels = [
            ("feature_channels", self.feature_channels),
            ("drp_channels", self.drp_channels),
            ("unet_base_channels", self.unet_base_channels),
            ("ndr_channels", self.ndr_channels),
        ];
        for (field, v) in channels {
            if !(1..=MAX_CHANNELS).contains(&v) {
                return Err(BlobError::BadConfig { field });
            }
        }
        for v in self.candidates {
            if !(2..=MAX_CANDIDATES).contains(&v) {
                return Err(BlobError::BadConfig {
                    field: "candidates",
                });
            }
        }
        Ok(())
    }

    /// The 64-byte config block for this config.
    ///
    /// # Errors
    /// As [`validate`](ModelConfig::validate).
    pub fn to_bytes(&self) -> Result<[u8; CONFIG_LEN], BlobError> {
        self.validate()?;
        let mut out = [0u8; CONFIG_LEN];
        // Validated values are at most MAX_CANDIDATES / MAX_CHANNELS, so they fit a u32.
        let mut put = |off: usize, v: u32| out[off..off + 4].copy_from_slice(&v.to_le_bytes());
        put(config_field::ARCHITECTURE, self.architecture.code());
        put(config_field::FEATURE_CHANNELS, self.feature_channels as u32);
        put(config_field::DRP_CHANNELS, self.drp_channels as u32);
        put(
            config_field::UNET_BASE_CHANNELS,
            self.unet_base_channels as u32,
        );
        for (k, &c) in self.candidates.iter().enumerate() {
            put(config_field::CANDIDATES + 4 * k, c as u32);
        }
        put(config_field::NDR_CHANNELS, self.ndr_channels as u32);
        Ok(out)
    }

    /// Decode and validate a config block (`block` is the config block's bytes; `base` is its
    /// offset in the blob, for error offsets).
    fn from_block(block: &[u8], base: usize) -> Result<Self, BlobError> {
        let field = |off: usize| usize_at(block, off).ok_or(short(block, CONFIG_LEN));
        let arch_code = u32_at(block, config_field::ARCHITECTURE).ok_or(short(block, 4))?;
        let architecture = Architecture::from_code(arch_code).ok_or(BlobError::BadConfig {
            field: "architecture",
        })?;
        let cfg = ModelConfig {
            architecture,
            feature_channels: field(config_field::FEATURE_CHANNELS)?,
            drp_channels: field(config_field::DRP_CHANNELS)?,
            unet_base_channels: field(config_field::UNET_BASE_CHANNELS)?,
            candidates: [
                field(config_field::CANDIDATES)?,
                field(config_field::CANDIDATES + 4)?,
                field(config_field::CANDIDATES + 8)?,
            ],
            ndr_channels: field(config_field::NDR_CHANNELS)?,
            volumes: VolumeFormat::F32,
        };
        cfg.validate()?;
        check_zero(
            block,
            config_field::RESERVED,
            CONFIG_LEN - config_field::RESERVED,
        )
        .map_err(|e| match e {
            BlobError::NonZeroReserved { offset } => BlobError::NonZeroReserved {
                offset: base + offset,
            },
            other => other,
        })?;
        Ok(cfg)
    }
}

// ---------------------------------------------------------------------------------------------
// Tensor table

/// dtype code stored in a table entry.
pub const fn dtype_code(d: DType) -> u8 {
    match d {
        DType::F32 => 0,
        DType::F16 => 1,
        DType::I8 => 2,
    }
}

const fn dtype_from_code(code: u8) -> Option<DType> {
    match code {
        0 => Some(DType::F32),
        1 => Some(DType::F16),
        2 => Some(DType::I8),
        _ => None,
    }
}

/// One table entry's fields, read but not yet validated.
#[derive(Clone, Copy)]
struct RawEntry<'a> {
    name: &'a [u8],
    dtype: u8,
    rank: u8,
    shape: [usize; MAX_RANK],
    data_offset: usize,
    data_len: usize,
    scale_offset: usize,
    scale_count: usize,
}

/// Offset of entry `i`, if it does not overflow.
fn entry_offset(i: usize) -> Option<usize> {
    i.checked_mul(ENTRY_LEN)?.checked_add(TABLE_OFFSET)
}

/// Read entry `i`'s fields; `None` if the entry is not inside `b`.
fn read_entry(b: &[u8], i: usize) -> Option<RawEntry<'_>> {
    let at = entry_offset(i)?;
    let e = b.get(at..at.checked_add(ENTRY_LEN)?)?;
    let mut shape = [0usize; MAX_RANK];
    for (k, d) in shape.iter_mut().enumerate() {
        *d = usize_at(e, entry::SHAPE + 4 * k)?;
    }
    Some(RawEntry {
        name: e.get(entry::NAME..entry::NAME + NAME_LEN)?,
        dtype: *e.get(entry::DTYPE)?,
        rank: *e.get(entry::RANK)?,
        shape,
        data_offset: usize_at(e, entry::DATA_OFFSET)?,
        data_len: usize_at(e, entry::DATA_LEN)?,
        scale_offset: usize_at(e, entry::SCALE_OFFSET)?,
        scale_count: usize_at(e, entry::SCALE_COUNT)?,
    })
}

/// The name in a NUL-padded field, if it is 1..=NAME_LEN bytes of UTF-8 followed only by NULs.
fn decode_name(field: &[u8]) -> Option<&str> {
    let len = field.iter().position(|&c| c == 0).unwrap_or(field.len());
    let (name, pad) = field.split_at(len);
    if name.is_empty() || pad.iter().any(|&c| c != 0) {
        return None;
    }
    core::str::from_utf8(name).ok()
}

/// A byte region `[start, end)` of the blob owned by a tensor.
#[derive(Clone, Copy)]
struct Region {
    start: usize,
    end: usize,
    tensor: usize,
}

impl Region {
    fn overlaps(&self, other: &Region) -> bool {
        self.start < other.end && other.start < self.end
    }
}

/// Check that `[offset, offset + len)` is inside the data area and aligned.
fn check_region(
    index: usize,
    offset: usize,
    len: usize,
    data_start: usize,
    total: usize,
) -> Result<Region, BlobError> {
    if !offset.is_multiple_of(DATA_ALIGN) {
        return Err(BlobError::Misaligned { index, offset });
    }
    let end = offset
        .checked_add(len)
        .ok_or(BlobError::TensorOutOfBounds { index })?;
    if offset < data_start || end > total {
        return Err(BlobError::TensorOutOfBounds { index });
    }
    Ok(Region {
        start: offset,
        end,
        tensor: index,
    })
}

/// Validate entry `i` completely; returns its regions (data, then scales if int8).
fn validate_entry(
    b: &[u8],
    index: usize,
    data_start: usize,
) -> Result<(Region, Option<Region>), BlobError> {
    let at = entry_offset(index).ok_or(short(b, usize::MAX))?;
    let e = read_entry(b, index).ok_or(short(b, at.saturating_add(ENTRY_LEN)))?;
    decode_name(e.name).ok_or(BlobError::BadName { index })?;
    let dtype = dtype_from_code(e.dtype).ok_or(BlobError::BadDType {
        index,
        got: e.dtype,
    })?;
    let rank = usize::from(e.rank);
    if !(1..=MAX_RANK).contains(&rank) {
        return Err(BlobError::BadShape { index });
    }
    check_zero(b, at + entry::RESERVED0, 2)?;
    check_zero(b, at + entry::RESERVED1, ENTRY_LEN - entry::RESERVED1)?;
    // Dimensions past the rank are reserved; used ones must be at least 1.
    let (used, unused) = e.shape.split_at(rank);
    if let Some(k) = unused.iter().position(|&d| d != 0) {
        return Err(BlobError::NonZeroReserved {
            offset: at + entry::SHAPE + 4 * (rank + k),
        });
    }
    if used.contains(&0) {
        return Err(BlobError::BadShape { index });
    }
    let elements = used
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or(BlobError::SizeOverflow { index })?;
    let expected = elements
        .checked_mul(dtype.size())
        .ok_or(BlobError::SizeOverflow { index })?;
    if e.data_len != expected {
        return Err(BlobError::ShapeMismatch {
            index,
            got: e.data_len,
            expected,
        });
    }
    let total = b.len();
    let data = check_region(index, e.data_offset, e.data_len, data_start, total)?;
    let scales = if dtype == DType::I8 {
        let channels = used[0]; // rank >= 1 was checked above
        if e.scale_count != channels {
            return Err(BlobError::ScaleCount {
                index,
                got: e.scale_count,
                expected: channels,
            });
        }
        let len = channels
            .checked_mul(4)
            .ok_or(BlobError::SizeOverflow { index })?;
        Some(check_region(index, e.scale_offset, len, data_start, total)?)
    } else {
        if e.scale_count != 0 {
            return Err(BlobError::ScaleCount {
                index,
                got: e.scale_count,
                expected: 0,
            });
        }
        if e.scale_offset != 0 {
            return Err(BlobError::NonZeroReserved {
                offset: at + entry::SCALE_OFFSET,
            });
        }
        None
    };
    Ok((data, scales))
}

/// Check the values of entry `index`, whose structure `validate_entry` accepted: f32 / f16
/// weights finite, int8 scales in `(0, MAX_SCALE]`.
fn check_values(b: &[u8], index: usize) -> Result<(), BlobError> {
    let e = read_entry(b, index).ok_or(short(b, TABLE_OFFSET))?;
    // Regions were bounds-checked by `validate_entry`; `get` keeps this total anyway.
    let region = |off: usize, len: usize| {
        off.checked_add(len)
            .and_then(|end| b.get(off..end))
            .ok_or(BlobError::TensorOutOfBounds { index })
    };
    let data = region(e.data_offset, e.data_len)?;
    let finite = match dtype_from_code(e.dtype) {
        // One pass: the first value that is not finite, or finite but too large, decides.
        Some(DType::F32) => {
            let first_bad = data
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .enumerate()
                .find(|(_, v)| !v.is_finite() || v.abs() > MAX_WEIGHT);
            match first_bad {
                None => true,
                Some((_, v)) if !v.is_finite() => false,
                Some((element, _)) => return Err(BlobError::WeightTooLarge { index, element }),
            }
        }
        // Exponent all ones = infinity or NaN.
        Some(DType::F16) => data
            .chunks_exact(2)
            .all(|c| u16::from_le_bytes([c[0], c[1]]) & 0x7C00 != 0x7C00),
        Some(DType::I8) => {
            let scales = region(e.scale_offset, e.scale_count.saturating_mul(4))?;
            let good = scales.chunks_exact(4).all(|c| {
                let s = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
                s > 0.0 && s <= MAX_SCALE // false for NaN; rules out infinity
            });
            if !good {
                return Err(BlobError::BadScale { index });
            }
            true
        }
        None => {
            return Err(BlobError::BadDType {
                index,
                got: e.dtype,
            })
        }
    };
    if !finite {
        return Err(BlobError::NonFiniteWeight { index });
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Blob and tensor views

/// A validated weight blob, borrowing its bytes.
#[derive(Debug, Clone, Copy)]
pub struct Blob<'a> {
    bytes: &'a [u8],
    config: ModelConfig,
    count: usize,
}

/// One tensor of a [`Blob`]: name, dtype, shape and a zero-copy weight view.
#[derive(Debug, Clone, Copy)]
pub struct Tensor<'a> {
    index: usize,
    name: &'a str,
    dtype: DType,
    rank: usize,
    shape: [usize; MAX_RANK],
    data_offset: usize,
    data: &'a [u8],
    scales: &'a [f32],
    weights: Weights<'a>,
}

/// Iterator over a blob's tensors in table order.
#[derive(Debug, Clone)]
pub struct Tensors<'a> {
    blob: Blob<'a>,
    next: usize,
}

/// The declared total length of a blob (header bytes 12..16), for callers whose buffer is
/// longer than the blob (a padded flash partition): pass `&bytes[..declared_len(bytes)?]` to
/// [`Blob::parse`].
///
/// # Errors
/// [`BlobError::Truncated`] if the header is incomplete, [`BlobError::BadMagic`] if it is not
/// a blob header.
pub fn declared_len(bytes: &[u8]) -> Result<usize, BlobError> {
    let magic = bytes.get(..4).ok_or(short(bytes, HEADER_LEN))?;
    if magic != MAGIC {
        return Err(BlobError::BadMagic {
            got: [magic[0], magic[1], magic[2], magic[3]],
        });
    }
    usize_at(bytes, TOTAL_LEN_OFFSET).ok_or(short(bytes, HEADER_LEN))
}

impl<'a> Blob<'a> {
    /// Validate `bytes` as a whole blob (its length must equal the declared length) and view
    /// it in place. The checks and their order are listed in `docs/formats.md`.
    ///
    /// # Errors
    /// The first [`BlobError`] found; see the variants.
    pub fn parse(bytes: &'a [u8]) -> Result<Blob<'a>, BlobError> {
        let parsed = Self::validate(bytes);
        match &parsed {
            Ok(blob) => debug!("weight blob: {} bytes, {} tensors", bytes.len(), blob.len()),
            Err(e) => warn!("weight blob rejected: {}", e),
        }
        parsed
    }

    fn validate(bytes: &'a [u8]) -> Result<Blob<'a>, BlobError> {
        let addr_mod = bytes.as_ptr() as usize % BASE_ALIGN;
        if addr_mod != 0 {
            return Err(BlobError::MisalignedBase {
                required: BASE_ALIGN,
                got: addr_mod,
            });
        }
        let got = bytes.len();
        if got < TABLE_OFFSET {
            return Err(BlobError::Truncated {
                got,
                expected: TABLE_OFFSET,
            });
        }
        // `got >= TABLE_OFFSET` covers every header and config read below.
        let magic = [bytes[0], bytes[1], bytes[2], bytes[3]];
        if magic != MAGIC {
            return Err(BlobError::BadMagic { got: magic });
        }
        let version = u16_at(bytes, 4).ok_or(short(bytes, HEADER_LEN))?;
        if version != FORMAT_VERSION {
            return Err(BlobError::UnsupportedVersion {
                got: version,
                expected: FORMAT_VERSION,
            });
        }
        let total = usize_at(bytes, TOTAL_LEN_OFFSET).ok_or(short(bytes, HEADER_LEN))?;
        if got < total {
            return Err(BlobError::Truncated {
                got,
                expected: total,
            });
        }
        if got > total {
            return Err(BlobError::TrailingBytes {
                got,
                expected: total,
            });
        }
        let stored = u32_at(bytes, CRC_OFFSET).ok_or(short(bytes, HEADER_LEN))?;
        let computed = blob_checksum(bytes);
        if computed != stored {
            return Err(BlobError::ChecksumMismatch {
                got: computed,
                expected: stored,
            });
        }
        check_zero(bytes, 6, 2)?; // flags
        check_zero(bytes, 24, HEADER_LEN - 24)?;
        let block = bytes
            .get(CONFIG_OFFSET..TABLE_OFFSET)
            .ok_or(short(bytes, TABLE_OFFSET))?;
        let config = ModelConfig::from_block(block, CONFIG_OFFSET)?;

        let count = usize_at(bytes, COUNT_OFFSET).ok_or(short(bytes, HEADER_LEN))?;
        let table_end = count
            .checked_mul(ENTRY_LEN)
            .and_then(|t| t.checked_add(TABLE_OFFSET))
            .filter(|&end| end <= total)
            .ok_or(BlobError::Truncated {
                got,
                expected: count.saturating_mul(ENTRY_LEN).saturating_add(TABLE_OFFSET),
            })?;
        // ENTRY_LEN and TABLE_OFFSET are multiples of DATA_ALIGN, so this is already aligned;
        // the rounding keeps the rule right if either changes.
        let data_start = table_end.next_multiple_of(DATA_ALIGN);
        let stored_data = usize_at(bytes, DATA_OFFSET_OFFSET).ok_or(short(bytes, HEADER_LEN))?;
        if stored_data != data_start {
            return Err(BlobError::BadDataOffset {
                got: stored_data,
                expected: data_start,
            });
        }

        for i in 0..count {
            let (data, scales) = validate_entry(bytes, i, data_start)?;
            // Names are unique: compare with every earlier (already validated) name.
            let name = read_entry(bytes, i).map(|e| e.name);
            for j in 0..i {
                if read_entry(bytes, j).map(|e| e.name) == name {
                    return Err(BlobError::DuplicateName { index: i, first: j });
                }
            }
            // No region may overlap any earlier tensor's regions, nor its own data / scales.
            if let Some(s) = scales {
                if data.overlaps(&s) {
                    return Err(BlobError::Overlap { a: i, b: i });
                }
            }
            for j in 0..i {
                let earlier = regions_of(bytes, j);
                for r in earlier.iter().flatten() {
                    if r.overlaps(&data) || scales.is_some_and(|s| r.overlaps(&s)) {
                        return Err(BlobError::Overlap { a: r.tensor, b: i });
                    }
                }
            }
        }
        // Values last, so a region pointing at the wrong bytes is reported as the structural
        // problem it is (overlap, bounds), not as whatever those bytes decode to.
        for i in 0..count {
            check_values(bytes, i)?;
        }
        Ok(Blob {
            bytes,
            config,
            count,
        })
    }

    /// The network configuration.
    pub fn config(&self) -> ModelConfig {
        self.config
    }

    /// Number of tensors.
    pub fn len(&self) -> usize {
        self.count
    }

    /// True if the blob holds no tensors.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The blob's bytes.
    pub fn as_bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// The tensor named `name`, if any.
    pub fn tensor(&self, name: &str) -> Option<Tensor<'a>> {
        self.tensors().find(|t| t.name == name)
    }

    /// The tensor at table position `index`, if `index < len()`.
    pub fn tensor_at(&self, index: usize) -> Option<Tensor<'a>> {
        if index >= self.count {
            return None;
        }
        let e = read_entry(self.bytes, index)?;
        let name = decode_name(e.name)?;
        let dtype = dtype_from_code(e.dtype)?;
        let data = self
            .bytes
            .get(e.data_offset..e.data_offset.checked_add(e.data_len)?)?;
        // The casts below cannot fail after `parse`: lengths are whole elements and offsets are
        // 16-aligned from a 4-aligned base. `?` keeps them panic-free regardless.
        let (scales, weights): (&'a [f32], Weights<'a>) = match dtype {
            DType::F32 => (&[], Weights::f32(bytemuck::try_cast_slice(data).ok()?)),
            DType::F16 => (
                &[],
                Weights::f16(bytemuck::try_cast_slice::<u8, f16>(data).ok()?),
            ),
            DType::I8 => {
                let raw = self.bytes.get(
                    e.scale_offset..e.scale_offset.checked_add(e.scale_count.checked_mul(4)?)?,
                )?;
                let scales: &'a [f32] = bytemuck::try_cast_slice(raw).ok()?;
                let q: &'a [i8] = bytemuck::try_cast_slice(data).ok()?;
                (scales, Weights::int8(q, scales).ok()?)
            }
        };
        Some(Tensor {
            index,
            name,
            dtype,
            rank: usize::from(e.rank),
            shape: e.shape,
            data_offset: e.data_offset,
            data,
            scales,
            weights,
        })
    }

    /// All tensors, in table order.
    pub fn tensors(&self) -> Tensors<'a> {
        Tensors {
            blob: *self,
            next: 0,
        }
    }
}

/// The regions of an already validated entry `j` (data, and scales for int8).
fn regions_of(b: &[u8], j: usize) -> [Option<Region>; 2] {
    let Some(e) = read_entry(b, j) else {
        return [None, None];
    };
    let data = Region {
        start: e.data_offset,
        end: e.data_offset.saturating_add(e.data_len),
        tensor: j,
    };
    let scales = (e.dtype == dtype_code(DType::I8)).then_some(Region {
        start: e.scale_offset,
        end: e
            .scale_offset
            .saturating_add(e.scale_count.saturating_mul(4)),
        tensor: j,
    });
    [Some(data), scales]
}

impl<'a> Tensor<'a> {
    /// Position in the tensor table.
    pub fn index(&self) -> usize {
        self.index
    }

    /// Name (UTF-8, 1..=NAME_LEN bytes).
    pub fn name(&self) -> &'a str {
        self.name
    }

    /// Storage precision.
    pub fn dtype(&self) -> DType {
        self.dtype
    }

    /// Shape, outermost (output channels) first; 1..=MAX_RANK dimensions, each at least 1.
    pub fn shape(&self) -> &[usize] {
        // rank is in 1..=MAX_RANK after validation; `get` keeps this total anyway.
        self.shape.get(..self.rank).unwrap_or(&[])
    }

    /// Number of elements (product of the shape).
    pub fn elements(&self) -> usize {
        self.weights.len()
    }

    /// The weights as a precision-agnostic view.
    pub fn weights(&self) -> Weights<'a> {
        self.weights
    }

    /// The stored data bytes (little-endian elements).
    pub fn data_bytes(&self) -> &'a [u8] {
        self.data
    }

    /// Byte offset of the data from the blob's start.
    pub fn data_offset(&self) -> usize {
        self.data_offset
    }

    /// The per-output-channel scales of an int8 tensor; empty for f32 and f16.
    pub fn scales(&self) -> &'a [f32] {
        self.scales
    }
}

impl<'a> Iterator for Tensors<'a> {
    type Item = Tensor<'a>;

    fn next(&mut self) -> Option<Tensor<'a>> {
        while self.next < self.blob.count {
            let i = self.next;
            self.next += 1;
            if let Some(t) = self.blob.tensor_at(i) {
                return Some(t);
            }
        }
        None
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = self.blob.count.saturating_sub(self.next);
        (left, Some(left))
    }
}

impl ExactSizeIterator for Tensors<'_> {}

// ---------------------------------------------------------------------------------------------
// Aligning embedded blobs

/// Wrapper that aligns its contents to 16 bytes, for blobs embedded in the binary.
///
/// ```
/// use adr_mvs_kernel::blob::AlignedBlob;
/// static RAW: &AlignedBlob<[u8]> = &AlignedBlob(*b"ADRW....");
/// assert_eq!(RAW.0.as_ptr() as usize % 16, 0);
/// ```
#[repr(C, align(16))]
#[derive(Debug)]
pub struct AlignedBlob<B: ?Sized>(pub B);

/// `include_bytes!` with the bytes aligned to 16, as a `&'static [u8]` ready for
/// [`Blob::parse`](crate::blob::Blob::parse).
///
/// ```ignore
/// static WEIGHTS: &[u8] = adr_mvs_kernel::include_blob!("../models/edge.blob");
/// ```
#[macro_export]
macro_rules! include_blob {
    ($path:expr) => {{
        static ALIGNED: &$crate::blob::AlignedBlob<[u8]> =
            &$crate::blob::AlignedBlob(*include_bytes!($path));
        &ALIGNED.0
    }};
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn crc_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
        let mut c = Crc32::new();
        c.update(b"1234");
        c.update(b"56789");
        assert_eq!(c.finish(), 0xCBF4_3926);
    }

    #[test]
    fn name_rules() {
        let mut f = [0u8; NAME_LEN];
        assert_eq!(decode_name(&f), None);
        f[..3].copy_from_slice(b"abc");
        assert_eq!(decode_name(&f), Some("abc"));
        f[5] = b'x';
        assert_eq!(decode_name(&f), None);
        let full = [b'a'; NAME_LEN];
        assert_eq!(decode_name(&full).map(str::len), Some(NAME_LEN));
        let mut bad = [0u8; NAME_LEN];
        bad[0] = 0xFF;
        assert_eq!(decode_name(&bad), None);
    }

    #[test]
    fn paper_config_round_trips() {
        let block = ModelConfig::PAPER.to_bytes().unwrap();
        assert_eq!(
            ModelConfig::from_block(&block, CONFIG_OFFSET).unwrap(),
            ModelConfig::PAPER
        );
    }
}
