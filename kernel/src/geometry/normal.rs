//! Depth-to-normal: GoMVS's `depth2normal`, the closed form of GeoNet (docs/design-notes.md N6).
//!
//! Per pixel, the points `X = d K^-1 [x, y, 1]^T` of a 5x5 neighbourhood with dilation 2
//! (offsets -4, -2, 0, 2, 4 in each axis) are fitted with the plane `n . X = 1` by least
//! squares: `M = A^T A`; if `det M >= 1e-5`, `n = M^-1 A^T 1`, otherwise `n = A^T 1` (GoMVS's
//! identity fallback). `n` is then normalised. Taps outside the map are zero points, which add
//! nothing to `A^T A` or `A^T 1` (the zero padding of the reference), and so do pixels of depth
//! zero. The raw result faces away from the camera (`n . r > 0`).
//!
//! Numerics: the fit runs in f64 (inputs and outputs are f32) in **sheared** coordinates
//! `X' = T X` with
//! `T = [[1, 0, -a], [0, 1, -b], [0, 0, 1]]`, where `(a, b, 1)` is the ray through the
//! neighbourhood's centroid (the centre pixel's ray plus the centroid offset found in a first
//! pass over the taps). Then `x' = d ((x_j - x_c) / fx - alpha)` is computed without
//! cancellation and the lateral coordinates sum to zero, so they are nearly uncorrelated with
//! `z` even where the border or zero depths cut the window. That keeps `M' = T M T^T` well
//! conditioned at aerial scale, where the window spans about a metre laterally at hundreds of
//! metres depth: a naive f32 `A^T A` loses 0.6-1.8 degrees there, the sheared one ~0.01.
//! Even sheared, f32 moments left ~7e-5 relative error in the normals of trained-model depth
//! maps (against the twin, which also fits in f64), enough to move a sharp stage softmax by
//! 1e-4; in f64 the two agree to rounding of the f32 result. Without an f64 FPU (Cortex-M4F)
//! this is soft-float: ~600 f64 operations per pixel and stage, a few percent of a tile's
//! NCA work.
//! Mathematically nothing changes: `det T = 1`, so `det M' = det M` and the 1e-5 threshold is
//! the same test, and `n = T^T n'` (or `A^T 1` in the fallback) is the same solution.
//! `tests/geometry_normal.rs` measures the result against a naive f64 oracle.
//!
//! Rank-deficient neighbourhoods: when the usable taps are collinear in the image (a single
//! point, one row, a 1-pixel strip between zero regions) the points lie in a plane through
//! the camera centre and `det M = 0` exactly, so the exact algorithm takes the identity
//! fallback. The reference's rounded determinant can land either side of 1e-5 there; the
//! kernel follows the exact-arithmetic result by also requiring
//! `det M > 1e-4 * M00 M11 M22` before solving.

use super::camera::Intrinsics;
use crate::error::{Error, ShapeError};

/// Half-width of the neighbourhood in taps (5x5 taps).
const TAP_RADIUS: isize = 2;
/// Pixel spacing between taps (dilation).
const DILATION: isize = 2;
/// GoMVS's determinant threshold for the least-squares solve.
pub const DET_THRESHOLD: f64 = 1e-5;
/// Below this `det M / (M00 M11 M22)` (scale free, in `[0, 1]`) the neighbourhood is treated
/// as rank deficient. Any non-collinear set of taps sits orders of magnitude above it; exactly
/// collinear ones (where `det M = 0` exactly) sit at f32 rounding level, ~1e-7.
const DEGENERATE_RATIO: f64 = 1e-4;

/// Which way the unit normals point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum NormalOrientation {
    /// As GoMVS's `depth2normal` returns them for positive depths: away from the camera
    /// (`n . r > 0`; `+z` for a fronto-parallel plane). Enforced by sign, so negative depths
    /// give the same orientation.
    AwayFromCamera,
    /// Flipped to face the camera (`n . r < 0`; `-z` for a fronto-parallel plane), the
    /// Omnidata convention of the monocular normal prior (docs/architecture.md A12). The network
    /// feeds this form to the MFE.
    TowardCamera,
}

/// Fill `normals` (`3 x height x width`, channel-first: all x, then all y, then all z) with
/// the unit normal of the depth map `depth` (`height x width`, row-major) seen by a camera
/// with `intrinsics` at the same resolution.
///
/// For a tile, pass the intrinsics of the tile window ([`Intrinsics::cropped`]) so the rays are
/// the whole image's; the 4-pixel zero padding then applies at the tile border, so a tile
/// needs a halo of at least 4 pixels to match the whole-image result in its core.
///
/// A pixel whose neighbourhood has no usable point (all depths zero, or any NaN/infinite depth
/// in it) gets the zero vector `(0, 0, 0)`, as a `normalize` with an epsilon would give; the
/// output never holds NaN.
///
/// # Errors
/// `Shape(ZeroDimension)` if `height` or `width` is 0; `Shape(Overflow)` if `3 * height *
/// width` overflows; `Shape(LengthMismatch)` if `depth` or `normals` has the wrong length.
pub fn depth_to_normal(
    depth: &[f32],
    height: usize,
    width: usize,
    intrinsics: &Intrinsics,
    orientation: NormalOrientation,
    normals: &mut [f32],
) -> Result<(), Error> {
    if height == 0 {
        return Err(ShapeError::ZeroDimension { what: "height" }.into());
    }
    if width == 0 {
        return Err(ShapeError::ZeroDimension { what: "width" }.into());
    }
    let plane = height.checked_mul(width).ok_or(ShapeError::Overflow)?;
    let out_len = plane.checked_mul(3).ok_or(ShapeError::Overflow)?;
    if depth.len() != plane {
        return Err(ShapeError::LengthMismatch {
            what: "depth",
            got: depth.len(),
            expected: plane,
        }
        .into());
    }
    if normals.len() != out_len {
        return Err(ShapeError::LengthMismatch {
            what: "normals",
            got: normals.len(),
            expected: out_len,
        }
        .into());
    }
    // plane * 3 fits in usize, so height and width fit in isize (both < isize::MAX).
    let (nx, rest) = normals.split_at_mut(plane);
    let (ny, nz) = rest.split_at_mut(plane);
    let cam = Camera64::new(intrinsics);
    let flip = orientation == NormalOrientation::TowardCamera;

    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            let Some(n) = pixel_normal(depth, height, width, x, y, &cam) else {
                nx[i] = 0.0;
                ny[i] = 0.0;
                nz[i] = 0.0;
                continue;
            };
            // Orient by the centre ray r = (a, b, 1): away means n . r > 0.
            let (a, b) = cam.ray(x, y);
            let away = n[0] * a + n[1] * b + n[2] > 0.0;
            let sign = if away == flip { -1.0 } else { 1.0 };
            nx[i] = (sign * n[0]) as f32;
            ny[i] = (sign * n[1]) as f32;
            nz[i] = (sign * n[2]) as f32;
        }
    }
    Ok(())
}

/// Taps per axis of the neighbourhood.
const TAPS: usize = (2 * TAP_RADIUS + 1) as usize;

/// The intrinsics in f64, for the fit.
struct Camera64 {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    /// `dx / fx` for each tap's pixel offset `dx` (the same quotients the fit would divide out
    /// per tap and pixel, computed once).
    tap_x: [f64; TAPS],
    /// `dy / fy` likewise.
    tap_y: [f64; TAPS],
}

impl Camera64 {
    fn new(k: &Intrinsics) -> Self {
        let (fx, fy) = (f64::from(k.fx()), f64::from(k.fy()));
        let offset = |t: usize| ((t as isize - TAP_RADIUS) * DILATION) as f64;
        Self {
            fx,
            fy,
            cx: f64::from(k.cx()),
            cy: f64::from(k.cy()),
            tap_x: core::array::from_fn(|t| offset(t) / fx),
            tap_y: core::array::from_fn(|t| offset(t) / fy),
        }
    }

    /// The lateral components `(a, b)` of the ray `(a, b, 1)` through pixel `(x, y)`.
    fn ray(&self, x: usize, y: usize) -> (f64, f64) {
        (
            (x as f64 - self.cx) / self.fx,
            (y as f64 - self.cy) / self.fy,
        )
    }
}

/// The unit normal at `(x, y)` (away from the camera, before any flip), or `None` when it is
/// undefined (no usable point, or non-finite arithmetic).
#[inline]
fn pixel_normal(
    depth: &[f32],
    height: usize,
    width: usize,
    x: usize,
    y: usize,
    cam: &Camera64,
) -> Option<[f64; 3]> {
    // Pass 1: A^T 1 in the frame sheared by the centre ray, s' = T_c A^T 1.
    let (mut sx, mut sy, mut sz) = (0.0f64, 0.0, 0.0);
    for_each_point(depth, height, width, x, y, |ix, iy, d| {
        sx += d * cam.tap_x[ix];
        sy += d * cam.tap_y[iy];
        sz += d;
    });
    let (a, b) = cam.ray(x, y);
    // The fallback solution n = A^T 1 = T_c^-1 s'.
    let fallback = [sx + a * sz, sy + b * sz, sz];

    // Pass 2: moments in the frame sheared further by the centroid's ray offset (alpha,
    // beta), so the lateral coordinates sum to zero and decorrelate from z even where the
    // window is cut by the border or by zero depths.
    let (alpha, beta) = if sz != 0.0 && sz.is_finite() {
        (sx / sz, sy / sz)
    } else {
        (0.0, 0.0)
    };
    let (mut mxx, mut mxy, mut mxz, mut myy, mut myz, mut mzz) = (0.0f64, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut tx, mut ty) = (0.0f64, 0.0);
    for_each_point(depth, height, width, x, y, |ix, iy, d| {
        let px = d * (cam.tap_x[ix] - alpha);
        let py = d * (cam.tap_y[iy] - beta);
        mxx += px * px;
        mxy += px * py;
        mxz += px * d;
        myy += py * py;
        myz += py * d;
        mzz += d * d;
        tx += px;
        ty += py;
    });
    // Cofactors of the symmetric M''.
    let c00 = myy * mzz - myz * myz;
    let c01 = mxz * myz - mxy * mzz;
    let c02 = mxy * myz - mxz * myy;
    let c11 = mxx * mzz - mxz * mxz;
    let c12 = mxy * mxz - mxx * myz;
    let c22 = mxx * myy - mxy * mxy;
    let det = mxx * c00 + mxy * c01 + mxz * c02;

    // det <= mxx * myy * mzz for any Gram matrix (Hadamard); a ratio near rounding level
    // means the points are collinear in the image (e.g. a 1-pixel strip between zero regions),
    // where det M is exactly 0 and GoMVS's threshold test is decided by rounding noise.
    let well_posed = det > DEGENERATE_RATIO * (mxx * myy * mzz);
    let n = if det >= DET_THRESHOLD && well_posed {
        // n'' = M''^-1 s'' (adjugate / det; 1/det keeps magnitudes near 1/depth).
        let inv_det = 1.0 / det;
        let px = (c00 * tx + c01 * ty + c02 * sz) * inv_det;
        let py = (c01 * tx + c11 * ty + c12 * sz) * inv_det;
        let pz = (c02 * tx + c12 * ty + c22 * sz) * inv_det;
        // n = T^T n'' with T the total shear by the ray (a + alpha, b + beta).
        [px, py, pz - (a + alpha) * px - (b + beta) * py]
    } else {
        fallback
    };
    let norm2 = n[0] * n[0] + n[1] * n[1] + n[2] * n[2];
    if !(norm2.is_finite() && norm2 > 0.0) {
        return None;
    }
    let inv = 1.0 / libm::sqrt(norm2);
    let unit = [n[0] * inv, n[1] * inv, n[2] * inv];
    if unit.iter().all(|v| v.is_finite()) {
        Some(unit)
    } else {
        None
    }
}

/// Call `f(tx, ty, depth)` for every in-bounds, nonzero-depth tap of the 5x5 dilation-2
/// neighbourhood of `(x, y)`, with the tap's indices (`0..TAPS` per axis, the pixel offset
/// `(t - TAP_RADIUS) DILATION`) and its depth in f64. Zero depths are skipped because zero
/// points add nothing to any sum (exactly like the reference's zero padding).
#[inline(always)]
fn for_each_point(
    depth: &[f32],
    height: usize,
    width: usize,
    x: usize,
    y: usize,
    mut f: impl FnMut(usize, usize, f64),
) {
    for ty in 0..TAPS {
        let row = y as isize + (ty as isize - TAP_RADIUS) * DILATION;
        if row < 0 || row >= height as isize {
            continue;
        }
        for tx in 0..TAPS {
            let col = x as isize + (tx as isize - TAP_RADIUS) * DILATION;
            if col < 0 || col >= width as isize {
                continue;
            }
            // In bounds: 0 <= row < height, 0 <= col < width, depth.len() == height * width.
            let d = depth[row as usize * width + col as usize];
            if d != 0.0 {
                f(tx, ty, f64::from(d));
            }
        }
    }
}
