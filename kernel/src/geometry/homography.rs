//! The plane-sweep homography of GoMVS's `homo_warping` (docs/design-notes.md N2).
//!
//! For a (reference, source) pair, `Rot = K_s R_s R_r^-1 K_r^-1` and
//! `Trans = K_s (t_s - R_s R_r^-1 t_r)` are computed once; a reference pixel `(x, y)` at depth
//! `d` then lands at `p = Rot [x, y, 1]^T d + Trans`, `(u, v) = (p0 / p2, p1 / p2)`, invalid
//! when `p2 < 1e-6`. This is ADR-MVS's `H = d K_i T_i T_0^-1 K_0^-1` (paper eq. 2).
//!
//! Precision: the precompute runs in f64 (extrinsics are f64, see [`camera`](super::camera))
//! and is stored in f32; the per-pixel map runs in f32. `tests/geometry_homography.rs`
//! measures the f32 map against an f64 world-space oracle at aerial geometry.

use super::camera::Camera;
use super::linalg::{mat_mul, mat_vec};
use super::{Mat3, Vec3, MIN_PROJECTED_DEPTH};
use crate::error::{CameraError, Error};

/// The precomputed homography of one (reference, source) camera pair.
///
/// Invariant: every entry of `rot` and `trans` is finite.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PairHomography {
    rot: Mat3,
    trans: Vec3,
}

impl PairHomography {
    /// Precompute `Rot` and `Trans` for mapping `reference` pixels into `source`.
    ///
    /// Both cameras must be at the resolution of the pixels that will be mapped (scale them
    /// with [`Camera::scaled`] first).
    ///
    /// # Errors
    /// `Camera(NonFinite)` if an entry overflows f32 (only possible for absurd poses).
    pub fn new(reference: &Camera, source: &Camera) -> Result<Self, Error> {
        let k_s = source.intrinsics().matrix_f64();
        let k_r_inv = reference.intrinsics().inverse_f64();
        // R_s R_r^-1: the relative rotation from the reference to the source camera frame.
        let rel = mat_mul(source.rotation(), reference.rotation_inverse());
        let rot = mat_mul(&mat_mul(&k_s, &rel), &k_r_inv);
        let moved = mat_vec(&rel, reference.translation());
        let t_s = source.translation();
        let baseline = [t_s[0] - moved[0], t_s[1] - moved[1], t_s[2] - moved[2]];
        let trans = mat_vec(&k_s, &baseline);

        let mut rot32 = [[0.0f32; 3]; 3];
        for (dst, src) in rot32.iter_mut().flatten().zip(rot.iter().flatten()) {
            *dst = *src as f32;
        }
        let trans32 = [trans[0] as f32, trans[1] as f32, trans[2] as f32];
        if rot32
            .iter()
            .flatten()
            .chain(&trans32)
            .any(|v| !v.is_finite())
        {
            return Err(CameraError::NonFinite.into());
        }
        Ok(PairHomography {
            rot: rot32,
            trans: trans32,
        })
    }

    /// `Rot = K_s R_s R_r^-1 K_r^-1`.
    pub const fn rot(&self) -> &Mat3 {
        &self.rot
    }

    /// `Trans = K_s (t_s - R_s R_r^-1 t_r)`.
    pub const fn trans(&self) -> &Vec3 {
        &self.trans
    }

    /// `Rot [x, y, 1]^T`: the depth-independent part of the map for one reference pixel.
    /// Compute it once per pixel and reuse it for every depth hypothesis with
    /// [`PairHomography::map_rotated`].
    #[inline]
    pub fn rotate_pixel(&self, x: f32, y: f32) -> Vec3 {
        let r = &self.rot;
        [
            r[0][0] * x + r[0][1] * y + r[0][2],
            r[1][0] * x + r[1][1] * y + r[1][2],
            r[2][0] * x + r[2][1] * y + r[2][2],
        ]
    }

    /// The source pixel for a rotated reference pixel (from [`PairHomography::rotate_pixel`])
    /// at `depth`, or `None` when it is behind the source camera (`p2 < MIN_PROJECTED_DEPTH`,
    /// NaN included) or the result is not finite.
    #[inline]
    pub fn map_rotated(&self, rotated: Vec3, depth: f32) -> Option<[f32; 2]> {
        let p2 = rotated[2] * depth + self.trans[2];
        if p2.is_nan() || p2 < MIN_PROJECTED_DEPTH {
            return None;
        }
        let u = (rotated[0] * depth + self.trans[0]) / p2;
        let v = (rotated[1] * depth + self.trans[1]) / p2;
        if u.is_finite() && v.is_finite() {
            Some([u, v])
        } else {
            None
        }
    }

    /// The source pixel `(u, v)` of reference pixel `(x, y)` at reference depth `depth`, or
    /// `None` when the point is behind the source camera (see [`PairHomography::map_rotated`]).
    #[inline]
    pub fn map(&self, x: f32, y: f32, depth: f32) -> Option<[f32; 2]> {
        self.map_rotated(self.rotate_pixel(x, y), depth)
    }
}
