//! Cameras, projection, homographies and depth-to-normal.
//!
//! Conventions (OpenCV, as GoMVS and the aerial loaders use after their axis flip):
//! - camera frame x right, y down, z forward; a point is in front of the camera when z > 0;
//! - extrinsics map world to camera, `X_c = R X_w + t`;
//! - pixel `(x, y)` is the centre of column `x`, row `y` (integer indices, no half-pixel offset),
//!   so the ray through it is `((x - cx) / fx, (y - cy) / fy, 1)`;
//! - matrices are row-major `[[row0], [row1], [row2]]`.
//!
//! Module map:
//! - [`camera`]: validated [`Intrinsics`], [`Camera`] and [`DepthRange`].
//! - [`homography`]: the per-(reference, source) plane-sweep map [`PairHomography`].
//! - [`normal`]: the GoMVS / GeoNet least-squares [`depth_to_normal`].

pub mod camera;
pub mod homography;
mod linalg;
pub mod normal;

pub use camera::{Camera, DepthRange, Intrinsics};
pub use homography::PairHomography;
pub use normal::{depth_to_normal, NormalOrientation};

/// A 3-vector in f32.
pub type Vec3 = [f32; 3];
/// A row-major 3x3 matrix in f32.
pub type Mat3 = [[f32; 3]; 3];
/// A 3-vector in f64 (extrinsics, precomputation).
pub type Vec3d = [f64; 3];
/// A row-major 3x3 matrix in f64 (extrinsics, precomputation).
pub type Mat3d = [[f64; 3]; 3];

/// Smallest camera-frame depth (the homogeneous `p2`) that still counts as in front of the
/// camera. Below it a projection is invalid, exactly as GoMVS's `homo_warping` masks it.
pub const MIN_PROJECTED_DEPTH: f32 = 1e-6;
