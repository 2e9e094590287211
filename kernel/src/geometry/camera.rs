//! Validated pinhole cameras and depth ranges.
//!
//! Intrinsics are f32: every per-pixel operation (rays, back-projection, depth-to-normal) runs
//! in f32, and pixel-scale values keep ~1e-4 px of precision in f32. Extrinsics are f64: aerial
//! world coordinates can be large (projected coordinates of 1e5..1e6 m), where an f32 translation
//! alone would be off by centimetres, i.e. a tenth of a pixel at aerial scale. They are only
//! used in once-per-pair precomputation ([`PairHomography`](super::PairHomography)) and in the
//! f64 world-point helpers, so f64 costs nothing per pixel, even on an FPU without doubles.

use super::linalg::{det, inverse, mat_mul, mat_vec, transpose};
use super::{Mat3, Mat3d, Vec3, Vec3d, MIN_PROJECTED_DEPTH};
use crate::error::{CameraError, Error};

/// Smallest accepted focal length magnitude, in pixels. Real cameras have hundreds to thousands;
/// anything this small makes `K` numerically singular.
pub const MIN_FOCAL_PX: f32 = 1e-3;

/// Largest accepted deviation of a rotation from orthonormality: every entry of `R^T R - I`
/// and `det(R) - 1` must be within this. Rotations printed with 6 decimals sit near 1e-6.
pub const ROTATION_TOLERANCE: f64 = 1e-4;

/// Tolerance for the structural zeros and the unit corner of a full 3x3 `K` (relative to
/// `|fx|` for the skew entry, absolute for the others).
pub const INTRINSICS_MATRIX_TOLERANCE: f32 = 1e-6;

/// Pinhole intrinsics without skew: `K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`.
///
/// Invariant (checked by every constructor): all four values are finite and
/// `|fx|, |fy| >= MIN_FOCAL_PX`. Negative focal lengths are accepted (some loaders flip an axis
/// that way); the rest of the module does not assume a sign.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Intrinsics {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
}

impl Intrinsics {
    /// Intrinsics from focal lengths and principal point, in pixels.
    ///
    /// # Errors
    /// `Camera(NonFinite)` if any value is NaN or infinite; `Camera(SingularIntrinsics)` if
    /// `|fx|` or `|fy|` is below [`MIN_FOCAL_PX`].
    pub fn new(fx: f32, fy: f32, cx: f32, cy: f32) -> Result<Self, Error> {
        if !(fx.is_finite() && fy.is_finite() && cx.is_finite() && cy.is_finite()) {
            return Err(CameraError::NonFinite.into());
        }
        if fx.abs() < MIN_FOCAL_PX || fy.abs() < MIN_FOCAL_PX {
            return Err(CameraError::SingularIntrinsics.into());
        }
        Ok(Intrinsics { fx, fy, cx, cy })
    }

    /// Intrinsics from a full row-major 3x3 `K`.
    ///
    /// Skew is not supported (GoMVS and the aerial formats have none, and the ray formula
    /// `((x - cx) / fx, (y - cy) / fy, 1)` assumes none). `K` must be
    /// `[[fx, s, cx], [0, fy, cy], [0, 0, 1]]` with `|s| <= 1e-6 |fx|` and the other structural
    /// entries within [`INTRINSICS_MATRIX_TOLERANCE`] of 0 and 1.
    ///
    /// # Errors
    /// `Camera(NonFinite)` for a NaN or infinite entry (checked first, all nine);
    /// `Camera(SingularIntrinsics)` for a tiny focal length; `Camera(NotPinhole)` for skew or a
    /// bottom row other than `(0, 0, 1)`.
    pub fn from_matrix(k: &Mat3) -> Result<Self, Error> {
        if k.iter().flatten().any(|v| !v.is_finite()) {
            return Err(CameraError::NonFinite.into());
        }
        let intrinsics = Intrinsics::new(k[0][0], k[1][1], k[0][2], k[1][2])?;
        let tol = INTRINSICS_MATRIX_TOLERANCE;
        let structural_ok = k[0][1].abs() <= tol * k[0][0].abs()
            && k[1][0].abs() <= tol
            && k[2][0].abs() <= tol
            && k[2][1].abs() <= tol
            && (k[2][2] - 1.0).abs() <= tol;
        if !structural_ok {
            return Err(CameraError::NotPinhole.into());
        }
        Ok(intrinsics)
    }

    /// Focal length along x, pixels.
    pub const fn fx(&self) -> f32 {
        self.fx
    }

    /// Focal length along y, pixels.
    pub const fn fy(&self) -> f32 {
        self.fy
    }

    /// Principal point x, pixels.
    pub const fn cx(&self) -> f32 {
        self.cx
    }

    /// Principal point y, pixels.
    pub const fn cy(&self) -> f32 {
        self.cy
    }

    /// `K` as a row-major 3x3 matrix.
    pub const fn matrix(&self) -> Mat3 {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// `K` in f64.
    pub(crate) fn matrix_f64(&self) -> Mat3d {
        let (fx, fy, cx, cy) = (
            f64::from(self.fx),
            f64::from(self.fy),
            f64::from(self.cx),
            f64::from(self.cy),
        );
        [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
    }

    /// `K^-1` in f64, in closed form (exact up to rounding; `fx`, `fy` are nonzero).
    pub(crate) fn inverse_f64(&self) -> Mat3d {
        let (fx, fy, cx, cy) = (
            f64::from(self.fx),
            f64::from(self.fy),
            f64::from(self.cx),
            f64::from(self.cy),
        );
        [
            [1.0 / fx, 0.0, -cx / fx],
            [0.0, 1.0 / fy, -cy / fy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// Intrinsics for an image resampled by `factor` with the **corner-aligned** convention
    /// (docs/design-notes.md N1): pixel `i` of the scaled image sits on pixel `i / factor` of
    /// the original, so all four values scale by `factor` with no half-pixel shift. `0.5` gives
    /// the half-resolution camera the stride-2 network stages use.
    ///
    /// # Errors
    /// `InvalidParameter` if `factor` is not finite and positive; `Camera(SingularIntrinsics)` if
    /// the scaled focal length falls below [`MIN_FOCAL_PX`]; `Camera(NonFinite)` on overflow.
    pub fn scaled(&self, factor: f32) -> Result<Self, Error> {
        if !(factor.is_finite() && factor > 0.0) {
            return Err(Error::InvalidParameter {
                what: "intrinsics scale factor (finite, > 0)",
            });
        }
        Intrinsics::new(
            self.fx * factor,
            self.fy * factor,
            self.cx * factor,
            self.cy * factor,
        )
    }

    /// Intrinsics of the window of this image whose top-left pixel is `(x0, y0)`: the
    /// principal point moves by `-(x0, y0)`, so a tile's local pixel indices give the same rays
    /// as the whole image's.
    ///
    /// # Errors
    /// `Camera(NonFinite)` if the shifted principal point overflows.
    pub fn cropped(&self, x0: f32, y0: f32) -> Result<Self, Error> {
        Intrinsics::new(self.fx, self.fy, self.cx - x0, self.cy - y0)
    }

    /// The camera-frame ray through pixel `(x, y)`, with unit z: `((x - cx)/fx, (y - cy)/fy, 1)`.
    #[inline]
    pub fn ray(&self, x: f32, y: f32) -> Vec3 {
        [(x - self.cx) / self.fx, (y - self.cy) / self.fy, 1.0]
    }

    /// The camera-frame point at `depth` (its z) along the ray through `(x, y)`:
    /// `depth * K^-1 [x, y, 1]^T`.
    #[inline]
    pub fn back_project(&self, x: f32, y: f32, depth: f32) -> Vec3 {
        let r = self.ray(x, y);
        [r[0] * depth, r[1] * depth, depth]
    }

    /// The pixel `(u, v)` of a camera-frame point, or `None` when it is not in front of the
    /// camera (`z < MIN_PROJECTED_DEPTH`, NaN included).
    #[inline]
    pub fn project(&self, point: Vec3) -> Option<[f32; 2]> {
        let z = point[2];
        if z.is_nan() || z < MIN_PROJECTED_DEPTH {
            return None;
        }
        Some([
            self.fx * point[0] / z + self.cx,
            self.fy * point[1] / z + self.cy,
        ])
    }
}

/// A validated pinhole camera: intrinsics plus the world->camera pose `X_c = R X_w + t`.
///
/// Invariant (checked by [`Camera::new`]): every entry is finite, the intrinsics satisfy
/// [`Intrinsics`]'s invariant, and `R` is a proper rotation within [`ROTATION_TOLERANCE`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Camera {
    intrinsics: Intrinsics,
    rotation: Mat3d,
    translation: Vec3d,
    // R^-1 (the exact inverse, not R^T), as GoMVS inverts the full 4x4 extrinsic.
    rotation_inverse: Mat3d,
}

impl Camera {
    /// A camera from intrinsics and a world->camera rotation and translation.
    ///
    /// # Errors
    /// `Camera(NonFinite)` if any entry of `rotation` or `translation` is NaN or infinite;
    /// `Camera(NotRotation)` if `R^T R` differs from `I` or `det R` from `+1` by more than
    /// [`ROTATION_TOLERANCE`] (reflections included).
    pub fn new(intrinsics: Intrinsics, rotation: Mat3d, translation: Vec3d) -> Result<Self, Error> {
        if rotation
            .iter()
            .flatten()
            .chain(&translation)
            .any(|v| !v.is_finite())
        {
            return Err(CameraError::NonFinite.into());
        }
        let gram = mat_mul(&transpose(&rotation), &rotation);
        let orthonormal = gram.iter().enumerate().all(|(i, row)| {
            row.iter().enumerate().all(|(j, &g)| {
                let want = if i == j { 1.0 } else { 0.0 };
                (g - want).abs() <= ROTATION_TOLERANCE
            })
        });
        if !orthonormal || (det(&rotation) - 1.0).abs() > ROTATION_TOLERANCE {
            return Err(CameraError::NotRotation.into());
        }
        // Cannot fail: det(R) is within 1e-4 of 1 here. Kept as an error, not a panic.
        let rotation_inverse = inverse(&rotation).ok_or(CameraError::NotRotation)?;
        Ok(Camera {
            intrinsics,
            rotation,
            translation,
            rotation_inverse,
        })
    }

    /// A camera from a full 3x3 `K` (see [`Intrinsics::from_matrix`]) and the pose.
    ///
    /// # Errors
    /// As [`Intrinsics::from_matrix`] and [`Camera::new`].
    pub fn from_matrices(k: &Mat3, rotation: Mat3d, translation: Vec3d) -> Result<Self, Error> {
        Camera::new(Intrinsics::from_matrix(k)?, rotation, translation)
    }

    /// The intrinsics.
    pub const fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// The world->camera rotation `R`.
    pub const fn rotation(&self) -> &Mat3d {
        &self.rotation
    }

    /// The world->camera translation `t`.
    pub const fn translation(&self) -> &Vec3d {
        &self.translation
    }

    /// `R^-1` (exact inverse; equal to `R^T` up to the rotation tolerance).
    pub const fn rotation_inverse(&self) -> &Mat3d {
        &self.rotation_inverse
    }

    /// The same pose with intrinsics scaled by `factor` (corner-aligned, see
    /// [`Intrinsics::scaled`]).
    ///
    /// # Errors
    /// As [`Intrinsics::scaled`].
    pub fn scaled(&self, factor: f32) -> Result<Self, Error> {
        Ok(Camera {
            intrinsics: self.intrinsics.scaled(factor)?,
            ..*self
        })
    }

    /// The same pose with intrinsics of the window starting at pixel `(x0, y0)` (see
    /// [`Intrinsics::cropped`]).
    ///
    /// # Errors
    /// As [`Intrinsics::cropped`].
    pub fn cropped(&self, x0: f32, y0: f32) -> Result<Self, Error> {
        Ok(Camera {
            intrinsics: self.intrinsics.cropped(x0, y0)?,
            ..*self
        })
    }

    /// World point to camera frame, f64: `R X + t`.
    pub fn world_to_camera(&self, world: Vec3d) -> Vec3d {
        let p = mat_vec(&self.rotation, &world);
        [
            p[0] + self.translation[0],
            p[1] + self.translation[1],
            p[2] + self.translation[2],
        ]
    }

    /// Camera frame point to world, f64: `R^-1 (X_c - t)`.
    pub fn camera_to_world(&self, camera: Vec3d) -> Vec3d {
        let d = [
            camera[0] - self.translation[0],
            camera[1] - self.translation[1],
            camera[2] - self.translation[2],
        ];
        mat_vec(&self.rotation_inverse, &d)
    }

    /// The pixel of a world point, f64, or `None` when the point is not in front of the
    /// camera (camera-frame z below [`MIN_PROJECTED_DEPTH`], NaN included).
    pub fn project_world(&self, world: Vec3d) -> Option<[f64; 2]> {
        let p = mat_vec(&self.intrinsics.matrix_f64(), &self.world_to_camera(world));
        if p[2].is_nan() || p[2] < f64::from(MIN_PROJECTED_DEPTH) {
            return None;
        }
        Some([p[0] / p[2], p[1] / p[2]])
    }

    /// The world point seen at pixel `(x, y)` at camera-frame depth `depth`, f64.
    pub fn back_project_world(&self, x: f64, y: f64, depth: f64) -> Vec3d {
        let r = mat_vec(&self.intrinsics.inverse_f64(), &[x, y, 1.0]);
        self.camera_to_world([r[0] * depth, r[1] * depth, r[2] * depth])
    }
}

/// A validated depth range: finite, `0 < d_min < d_max`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct DepthRange {
    d_min: f32,
    d_max: f32,
}

impl DepthRange {
    /// A depth range from its near and far bounds (metres, or the dataset's unit).
    ///
    /// # Errors
    /// `DepthRange { d_min, d_max }` unless both are finite and `0 < d_min < d_max`.
    pub fn new(d_min: f32, d_max: f32) -> Result<Self, Error> {
        let ok = d_min.is_finite() && d_max.is_finite() && d_min > 0.0 && d_min < d_max;
        if !ok {
            return Err(Error::DepthRange { d_min, d_max });
        }
        Ok(DepthRange { d_min, d_max })
    }

    /// Near bound.
    pub const fn d_min(&self) -> f32 {
        self.d_min
    }

    /// Far bound.
    pub const fn d_max(&self) -> f32 {
        self.d_max
    }

    /// `d_max - d_min`, positive.
    pub fn span(&self) -> f32 {
        self.d_max - self.d_min
    }
}
