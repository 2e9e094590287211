//! PLY point clouds from a depth map and its camera.
//!
//! Each valid pixel `(u, v)` (pixel centres at integer coordinates, as [`HostCamera`] defines)
//! with depth `z` becomes the world point `R^T (z K^-1 [u, v, 1] - t)`. Coordinates are written
//! as `double`: real aerial datasets use projected world coordinates of 10^5 - 10^6 m, where
//! `float` would round to centimetres or worse. Colours are 8-bit RGB (`uchar red green blue`).

use crate::camera::HostCamera;
use crate::dataset::{DepthMap, RgbImage};
use crate::error::{Result, SimError};
use crate::pfm::is_consistent;
use std::io::{BufWriter, Write};
use std::path::Path;

/// One coloured world point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// World coordinates, metres.
    pub xyz: [f64; 3],
    /// Colour.
    pub rgb: [u8; 3],
}

/// How the PLY body is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyFormat {
    /// `binary_little_endian 1.0`: 27 bytes per point.
    BinaryLittleEndian,
    /// `ascii 1.0`: one text line per point.
    Ascii,
}

/// Back-projects every pixel of `depth` for which `valid(depth)` holds into world coordinates.
/// Colours come from `colours` (same size as the depth map) or are grey (128) without one.
pub fn back_project(
    depth: &DepthMap,
    camera: &HostCamera,
    colours: Option<&RgbImage>,
    valid: impl Fn(f32) -> bool,
) -> Result<Vec<Point>> {
    if !is_consistent(depth) {
        return Err(SimError::Usage(format!(
            "point cloud: {}x{} depth map holds {} samples",
            depth.width,
            depth.height,
            depth.data.len()
        )));
    }
    if let Some(c) = colours {
        if (c.width, c.height) != (depth.width, depth.height)
            || c.data.len() != 3 * depth.data.len()
        {
            return Err(SimError::Usage(format!(
                "point cloud: colour image {}x{} does not match depth {}x{}",
                c.width, c.height, depth.width, depth.height
            )));
        }
    }
    let mut points = Vec::new();
    for (i, &z) in depth.data.iter().enumerate() {
        if !z.is_finite() || !valid(z) {
            continue;
        }
        let (u, v) = (i % depth.width, i / depth.width);
        let xyz = camera.backproject(u as f64, v as f64, f64::from(z));
        let rgb = match colours {
            Some(c) => [c.data[3 * i], c.data[3 * i + 1], c.data[3 * i + 2]],
            None => [128; 3],
        };
        points.push(Point { xyz, rgb });
    }
    Ok(points)
}

/// The PLY header for `count` points.
pub fn ply_header(count: usize, format: PlyFormat) -> String {
    let fmt = match format {
        PlyFormat::BinaryLittleEndian => "binary_little_endian",
        PlyFormat::Ascii => "ascii",
    };
    format!(
        "ply\nformat {fmt} 1.0\ncomment adr-mvs point cloud, world coordinates in metres\n\
         element vertex {count}\nproperty double x\nproperty double y\nproperty double z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
}

/// Writes the points to `out` as PLY.
pub fn write_ply_to(
    out: &mut impl Write,
    points: &[Point],
    format: PlyFormat,
) -> std::io::Result<()> {
    out.write_all(ply_header(points.len(), format).as_bytes())?;
    for p in points {
        match format {
            PlyFormat::BinaryLittleEndian => {
                for c in p.xyz {
                    out.write_all(&c.to_le_bytes())?;
                }
                out.write_all(&p.rgb)?;
            }
            PlyFormat::Ascii => writeln!(
                out,
                "{} {} {} {} {} {}",
                p.xyz[0], p.xyz[1], p.xyz[2], p.rgb[0], p.rgb[1], p.rgb[2]
            )?,
        }
    }
    out.flush()
}

/// Writes the points to a PLY file.
pub fn write_ply(path: impl AsRef<Path>, points: &[Point], format: PlyFormat) -> Result<()> {
    let path = path.as_ref();
    let file = std::fs::File::create(path).map_err(|e| SimError::io(path, e))?;
    write_ply_to(&mut BufWriter::new(file), points, format).map_err(|e| SimError::io(path, e))
}
