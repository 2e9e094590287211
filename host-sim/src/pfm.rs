//! PFM depth files as the REDNet family writes them.
//!
//! Layout: the ASCII header `Pf` (one channel; `PF`, three channels, is rejected: depth and
//! confidence maps have one), whitespace, `width height`, whitespace, the scale (negative =
//! little-endian samples, positive = big-endian), exactly one whitespace byte, then
//! `width * height` f32 samples with the **bottom row first**. [`decode`] flips the rows so
//! the map is top row first; [`encode`] writes `Pf\n{w} {h}\n-1\n` and little-endian samples.
//! Every sample is stored bit for bit, NaN and infinities included. Maps are
//! [`DepthMap`]s (the dataset module's single-channel f32 map, top row first).

use crate::error::{Result, SimError};
use std::io::Read;
use std::path::Path;

pub use crate::dataset::DepthMap;

/// Does `map.data` hold exactly `width * height` samples?
pub fn is_consistent(map: &DepthMap) -> bool {
    map.width.checked_mul(map.height) == Some(map.data.len())
}

/// Encodes a map as a little-endian PFM (`Pf`, scale -1), bottom row first.
pub fn encode(map: &DepthMap) -> Result<Vec<u8>> {
    if !is_consistent(map) {
        return Err(SimError::Usage(format!(
            "PFM encode: {}x{} map holds {} samples",
            map.width,
            map.height,
            map.data.len()
        )));
    }
    let header = format!("Pf\n{} {}\n-1\n", map.width, map.height);
    let mut out = Vec::with_capacity(header.len() + map.data.len() * 4);
    out.extend_from_slice(header.as_bytes());
    if map.width > 0 {
        for row in map.data.chunks_exact(map.width).rev() {
            for v in row {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    Ok(out)
}

/// A PFM header: the size, the byte order and where the samples start.
struct Header {
    width: usize,
    height: usize,
    little: bool,
    data_start: usize,
}

/// The most bytes a PFM header may take: four words of at most 32 bytes each and the
/// whitespace around them (REDNet's files use 3 newlines and a space).
pub const MAX_HEADER_BYTES: usize = 4096;

/// Decodes PFM bytes; `path` names the source in errors. The size is checked against the
/// pixel limit ([`crate::dataset::max_pixels`]) and the byte count before the map is
/// allocated.
pub fn decode(bytes: &[u8], path: &Path) -> Result<DepthMap> {
    let Header {
        width,
        height,
        little,
        data_start: pos,
    } = parse_header(bytes, path)?;
    let samples = width * height; // checked by `parse_header`
    let payload = &bytes[pos..];
    if Some(payload.len()) != samples.checked_mul(4) {
        return Err(SimError::format(
            path,
            format!(
                "PFM {width}x{height} needs {} data bytes, file has {}",
                samples.saturating_mul(4),
                payload.len()
            ),
        ));
    }
    // Within the pixel limit, but the machine may still not have it: an error, not an abort.
    let mut data = Vec::new();
    data.try_reserve_exact(samples).map_err(|_| {
        SimError::format(
            path,
            format!("cannot allocate {samples} samples for the PFM"),
        )
    })?;
    data.resize(samples, 0.0f32);
    // `samples > 0` bounds `width * 4` by the checked `samples * 4` above.
    if samples > 0 {
        for (dst_row, src_row) in data
            .chunks_exact_mut(width)
            .rev()
            .zip(payload.chunks_exact(width * 4))
        {
            for (d, s) in dst_row.iter_mut().zip(src_row.chunks_exact(4)) {
                let b = [s[0], s[1], s[2], s[3]];
                *d = if little {
                    f32::from_le_bytes(b)
                } else {
                    f32::from_be_bytes(b)
                };
            }
        }
    }
    Ok(DepthMap {
        width,
        height,
        data,
    })
}

/// Parses the header at the start of `bytes` (see the module docs): the magic, the size
/// (within the pixel limit), the scale's sign, and where the samples start.
fn parse_header(bytes: &[u8], path: &Path) -> Result<Header> {
    let mut pos = 0usize;
    let mut token = |what: &str| -> Result<String> {
        while bytes.get(pos).is_some_and(u8::is_ascii_whitespace) {
            pos += 1;
        }
        let start = pos;
        while bytes.get(pos).is_some_and(|b| !b.is_ascii_whitespace()) {
            pos += 1;
            if pos - start > 32 {
                return Err(SimError::format(
                    path,
                    format!("PFM header: {what} is too long"),
                ));
            }
        }
        if start == pos {
            return Err(SimError::format(
                path,
                format!("PFM header: file ends before the {what}"),
            ));
        }
        Ok(String::from_utf8_lossy(&bytes[start..pos]).into_owned())
    };
    let magic = token("magic")?;
    match magic.as_str() {
        "Pf" => {}
        "PF" => {
            return Err(SimError::format(
                path,
                "PFM header `PF` is a 3-channel (colour) map; expected `Pf` (1 channel)",
            ))
        }
        other => {
            return Err(SimError::format(
                path,
                format!("not a PFM file: header starts with `{other}`, expected `Pf`"),
            ))
        }
    }
    let width = parse_dim(&token("width")?, "width", path)?;
    let height = parse_dim(&token("height")?, "height", path)?;
    let scale_text = token("scale")?;
    let scale: f64 = scale_text.parse().map_err(|_| {
        SimError::format(
            path,
            format!("PFM header: scale `{scale_text}` is not a number"),
        )
    })?;
    if scale == 0.0 || !scale.is_finite() {
        return Err(SimError::format(
            path,
            format!("PFM header: scale {scale_text} must be non-zero and finite"),
        ));
    }
    let little = scale < 0.0;
    // Exactly one whitespace byte separates the header from the samples.
    if !bytes.get(pos).is_some_and(u8::is_ascii_whitespace) {
        return Err(SimError::format(
            path,
            "PFM header: file ends after the scale",
        ));
    }
    pos += 1;
    if pos > MAX_HEADER_BYTES {
        return Err(SimError::format(
            path,
            format!("PFM header is longer than {MAX_HEADER_BYTES} bytes"),
        ));
    }
    width
        .checked_mul(height)
        .ok_or_else(|| SimError::format(path, format!("PFM size {width}x{height} overflows")))?;
    crate::dataset::check_pixels(path, width, height)?;
    Ok(Header {
        width,
        height,
        little,
        data_start: pos,
    })
}

/// Bytes a PFM with this header has in all.
fn file_len(h: &Header) -> usize {
    h.data_start
        .saturating_add(h.width.saturating_mul(h.height).saturating_mul(4))
}

fn parse_dim(text: &str, what: &str, path: &Path) -> Result<usize> {
    text.parse::<usize>().map_err(|_| {
        SimError::format(
            path,
            format!("PFM header: {what} `{text}` is not a whole number"),
        )
    })
}

/// Reads a PFM file: the header first (at most [`MAX_HEADER_BYTES`]), then exactly the bytes
/// it says the file has, so a file longer than its header claims (or an endless one such as
/// `/dev/zero`) is an error after reading at most one byte more, and a header above the
/// pixel limit is one before the samples are read.
pub fn read(path: impl AsRef<Path>) -> Result<DepthMap> {
    let path = path.as_ref();
    let io = |e| SimError::io(path, e);
    let mut file = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::with_capacity(MAX_HEADER_BYTES);
    (&mut file)
        .take(MAX_HEADER_BYTES as u64)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    let header = parse_header(&bytes, path)?;
    let want = file_len(&header);
    let too_long = || {
        SimError::format(
            path,
            format!(
                "PFM {}x{} needs {} data bytes, file has more",
                header.width,
                header.height,
                want - header.data_start
            ),
        )
    };
    let meta = file.metadata().map_err(io)?;
    if meta.is_file() && meta.len() > want as u64 {
        return Err(too_long());
    }
    bytes
        .try_reserve_exact((want + 1).saturating_sub(bytes.len()))
        .map_err(|_| {
            SimError::format(
                path,
                format!("cannot allocate {want} bytes to read the PFM"),
            )
        })?;
    let rest = (want + 1).saturating_sub(bytes.len()) as u64;
    file.take(rest).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() > want {
        return Err(too_long());
    }
    decode(&bytes, path)
}

/// Writes a map as a little-endian PFM file.
pub fn write(path: impl AsRef<Path>, map: &DepthMap) -> Result<()> {
    let path = path.as_ref();
    let bytes = encode(map)?;
    std::fs::write(path, bytes).map_err(|e| SimError::io(path, e))
}
