//! Bilinear sampling of `(C, H, W)` maps and trilinear sampling of `(C, D, H, W)` volumes at
//! fractional coordinates, PyTorch `grid_sample` with `align_corners=True` and
//! `padding_mode="zeros"` (docs/design-notes.md N2, docs/architecture.md A8).
//!
//! Coordinate convention: coordinates are in **pixels**, not normalised. `x` is the column,
//! `y` the row, `t` the depth slice; integer values are sample centres, `0..W-1`, `0..H-1`,
//! `0..D-1`. The normalised grid value PyTorch takes is `x_n = x / ((W - 1) / 2) - 1` (same for
//! `y`, `t`). Each tap outside the map contributes 0, so a point within one pixel outside the
//! border blends with zero and a point farther out samples 0. A NaN or infinite coordinate
//! samples 0 (see [`super::interp`], whose 1-D rule is applied per axis). A point whose
//! coordinate is exactly an integer needs no neighbour along that axis, so a 1-pixel axis is
//! fine (where PyTorch's normalisation would divide by zero).

use super::interp::LinearTaps;
use super::{check_len, checked_product};
use crate::error::{Result, ShapeError};

/// Shape of a `(C, H, W)` map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct MapDims {
    /// Channels `C`.
    pub channels: usize,
    /// Height `H`.
    pub height: usize,
    /// Width `W`.
    pub width: usize,
}

/// How a feature map's values lie in its slice.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum MapLayout {
    /// `(C, H, W)`: one plane per channel (the twin's layout, and what the FPN writes).
    ChannelFirst,
    /// `(H, W, C)`: each pixel's channels contiguous, so one bilinear tap of every channel is
    /// one run of vectors (the feature store's layout, read by the warp + correlation).
    PixelMajor,
}

impl MapLayout {
    /// Index of channel `c` at pixel `p` in a map of `channels` channels and `plane` pixels.
    #[inline(always)]
    pub const fn index(self, c: usize, p: usize, channels: usize, plane: usize) -> usize {
        match self {
            MapLayout::ChannelFirst => c * plane + p,
            MapLayout::PixelMajor => p * channels + c,
        }
    }
}

/// Shape of a `(C, D, H, W)` volume.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct VolumeDims {
    /// Channels `C`.
    pub channels: usize,
    /// Depth `D`.
    pub depth: usize,
    /// Height `H`.
    pub height: usize,
    /// Width `W`.
    pub width: usize,
}

impl MapDims {
    /// A `(channels, height, width)` map.
    pub const fn new(channels: usize, height: usize, width: usize) -> Self {
        MapDims {
            channels,
            height,
            width,
        }
    }

    /// Elements `C H W`, after checking no dimension is zero.
    ///
    /// # Errors
    /// `ZeroDimension` for a zero dimension, `Overflow` if the size does not fit `usize`.
    pub fn element_count(&self) -> Result<usize> {
        nonzero(&[
            (self.channels, "channels"),
            (self.height, "height"),
            (self.width, "width"),
        ])?;
        checked_product(&[self.channels, self.height, self.width])
    }
}

impl VolumeDims {
    /// A `(channels, depth, height, width)` volume.
    pub const fn new(channels: usize, depth: usize, height: usize, width: usize) -> Self {
        VolumeDims {
            channels,
            depth,
            height,
            width,
        }
    }

    /// Elements `C D H W`, after checking no dimension is zero.
    ///
    /// # Errors
    /// `ZeroDimension` for a zero dimension, `Overflow` if the size does not fit `usize`.
    pub fn element_count(&self) -> Result<usize> {
        nonzero(&[
            (self.channels, "channels"),
            (self.depth, "depth"),
            (self.height, "height"),
            (self.width, "width"),
        ])?;
        checked_product(&[self.channels, self.depth, self.height, self.width])
    }
}

fn nonzero(dims: &[(usize, &'static str)]) -> Result<()> {
    match dims.iter().find(|(v, _)| *v == 0) {
        Some(&(_, what)) => Err(ShapeError::ZeroDimension { what }.into()),
        None => Ok(()),
    }
}

/// Validation shared by the grid samplers: the map, `coords` coordinate slices of one length
/// `N`, and an output of `C * N`. Returns `N`.
fn check_grid(
    map_len: usize,
    expected_map: usize,
    channels: usize,
    coords: &[&[f32]],
    out_len: usize,
) -> Result<usize> {
    check_len("sample map", map_len, expected_map)?;
    let n = coords.first().map_or(0, |c| c.len());
    for c in coords {
        check_len("sample coordinates", c.len(), n)?;
    }
    check_len("sample output", out_len, checked_product(&[channels, n])?)?;
    Ok(n)
}

/// The four `(offset in the plane, weight)` taps of one bilinear sample; out-of-image taps are
/// left out. `width * height` is the validated plane size.
#[inline]
fn bilinear_taps(x: f32, y: f32, height: usize, width: usize) -> ([(usize, f32); 4], usize) {
    let mut taps = [(0, 0.0); 4];
    let mut n = 0;
    let (tx, ty) = (LinearTaps::new(x, width), LinearTaps::new(y, height));
    for &(iy, wy) in ty.taps.iter().flatten() {
        for &(ix, wx) in tx.taps.iter().flatten() {
            // At most 2 x 2 taps, so n < 4. iy < H, ix < W.
            taps[n] = (iy * width + ix, wy * wx);
            n += 1;
        }
    }
    (taps, n)
}

/// [`bilinear_taps`] as all four taps in `(row, column)` order, a tap outside the map
/// given index 0 and weight 0, so a caller sums the four products without branches (a
/// zero-weight tap adds an exact 0 to the sum of finite values, so the result rounds as the
/// sum over the taps that exist).
#[inline(always)]
pub(crate) fn dense_bilinear_taps(
    x: f32,
    y: f32,
    height: usize,
    width: usize,
) -> [(usize, f32); 4] {
    let mut taps = [(0, 0.0); 4];
    let (tx, ty) = (LinearTaps::new(x, width), LinearTaps::new(y, height));
    for (a, yt) in ty.taps.iter().enumerate() {
        for (b, xt) in tx.taps.iter().enumerate() {
            if let (Some((iy, wy)), Some((ix, wx))) = (yt, xt) {
                // a, b < 2; iy < H, ix < W.
                taps[a * 2 + b] = (iy * width + ix, wy * wx);
            }
        }
    }
    taps
}

/// Weighted sum of `taps` in every channel plane of `data`, channel `c` into `out[c * step]`.
#[inline]
fn gather(
    data: &[f32],
    plane: usize,
    taps: &[(usize, f32)],
    out: &mut [f32],
    offset: usize,
    step: usize,
) {
    for (c, src) in data.chunks_exact(plane).enumerate() {
        let mut acc = 0.0;
        for &(i, w) in taps {
            // i < plane by construction of the taps.
            acc += w * src[i];
        }
        // c < C and offset < step (or step == 1, offset == 0): inside the validated output.
        out[c * step + offset] = acc;
    }
}

/// Bilinear sample of every channel of `map` at pixel coordinates `(x, y)` into `out`
/// (`C` values), zeros outside (module docs).
///
/// # Errors
/// `ZeroDimension` / `Overflow` from [`MapDims::element_count`]; `LengthMismatch` for `map` or `out`.
pub fn sample_bilinear(map: &[f32], dims: MapDims, x: f32, y: f32, out: &mut [f32]) -> Result<()> {
    check_len("sample map", map.len(), dims.element_count()?)?;
    check_len("sample output", out.len(), dims.channels)?;
    let (taps, n) = bilinear_taps(x, y, dims.height, dims.width);
    gather(map, dims.height * dims.width, &taps[..n], out, 0, 1);
    Ok(())
}

/// Bilinear sample of every channel of `map` at the `N` points `(xs[n], ys[n])` into `out`,
/// laid out `(C, N)`: channel `c` of point `n` at `out[c * N + n]`.
///
/// # Errors
/// `ZeroDimension` / `Overflow` from [`MapDims::element_count`]; `LengthMismatch` for `map`, for
/// coordinate slices of unequal length, or for `out`.
pub fn sample_bilinear_grid(
    map: &[f32],
    dims: MapDims,
    xs: &[f32],
    ys: &[f32],
    out: &mut [f32],
) -> Result<()> {
    let n = check_grid(
        map.len(),
        dims.element_count()?,
        dims.channels,
        &[xs, ys],
        out.len(),
    )?;
    let plane = dims.height * dims.width;
    for (k, (&x, &y)) in xs.iter().zip(ys).enumerate() {
        let (taps, count) = bilinear_taps(x, y, dims.height, dims.width);
        gather(map, plane, &taps[..count], out, k, n);
    }
    Ok(())
}

/// The up-to-eight `(offset in the volume, weight)` taps of one trilinear sample.
#[inline]
fn trilinear_taps(x: f32, y: f32, t: f32, dims: &VolumeDims) -> ([(usize, f32); 8], usize) {
    let mut taps = [(0, 0.0); 8];
    let mut n = 0;
    let plane = dims.height * dims.width;
    let tz = LinearTaps::new(t, dims.depth);
    if tz.is_empty() {
        return (taps, 0);
    }
    let (xy, count) = bilinear_taps(x, y, dims.height, dims.width);
    for &(iz, wz) in tz.taps.iter().flatten() {
        for &(i, w) in &xy[..count] {
            // At most 2 x 4 taps; iz < D, i < H W.
            taps[n] = (iz * plane + i, wz * w);
            n += 1;
        }
    }
    (taps, n)
}

/// Trilinear sample of every channel of `volume` at `(x, y, t)` (column, row, depth slice, in
/// samples) into `out` (`C` values), zeros outside (module docs).
///
/// # Errors
/// `ZeroDimension` / `Overflow` from [`VolumeDims::element_count`]; `LengthMismatch` for `volume` or
/// `out`.
pub fn sample_trilinear(
    volume: &[f32],
    dims: VolumeDims,
    (x, y, t): (f32, f32, f32),
    out: &mut [f32],
) -> Result<()> {
    check_len("sample volume", volume.len(), dims.element_count()?)?;
    check_len("sample output", out.len(), dims.channels)?;
    let (taps, n) = trilinear_taps(x, y, t, &dims);
    gather(
        volume,
        dims.depth * dims.height * dims.width,
        &taps[..n],
        out,
        0,
        1,
    );
    Ok(())
}

/// Trilinear sample of every channel of `volume` at the `N` points `(xs[n], ys[n], ts[n])`
/// into `out`, laid out `(C, N)`.
///
/// # Errors
/// `ZeroDimension` / `Overflow` from [`VolumeDims::element_count`]; `LengthMismatch` for `volume`, for
/// coordinate slices of unequal length, or for `out`.
pub fn sample_trilinear_grid(
    volume: &[f32],
    dims: VolumeDims,
    xs: &[f32],
    ys: &[f32],
    ts: &[f32],
    out: &mut [f32],
) -> Result<()> {
    let n = check_grid(
        volume.len(),
        dims.element_count()?,
        dims.channels,
        &[xs, ys, ts],
        out.len(),
    )?;
    let channel = dims.depth * dims.height * dims.width;
    for (k, ((&x, &y), &t)) in xs.iter().zip(ys).zip(ts).enumerate() {
        let (taps, count) = trilinear_taps(x, y, t, &dims);
        gather(volume, channel, &taps[..count], out, k, n);
    }
    Ok(())
}
