//! Simulated monocular priors with the paper's faults, and the f64 depth-to-normal oracle.
//!
//! - Mono depth: a **relative, inverse-depth-like** map `r = a / D_f + b` (larger = nearer, as
//!   DepthAnythingV2 outputs it; `a > 0`, `b` unknown), where `D_f` is the GT depth smoothed
//!   across edges, plus a low-frequency warp, plus brightness-driven (bright = nearer) and
//!   texture-driven spurious variation. Only an affine map of `1/D_f` is recoverable.
//! - Mono normal: the GT normal ([`depth_to_normal`]) smoothed across edges, rotated by a
//!   low-frequency tilt field plus fine angular noise; independent of image texture, so it stays
//!   stable in low-texture areas.
//!
//! Statistics as Table I: [`crate::baseline::prior::scale_prior`] (docs/architecture.md A5)
//! then [`mono_depth_mae`], and [`normal_mae_deg`] against [`depth_to_normal`] of the GT depth.

use super::noise::{fbm, hash2, Rng};
use crate::camera::HostCamera;
use crate::dataset::{DepthMap, NormalMap};

/// Fault magnitudes of the simulated priors (tuned so the statistics land in Table I's range;
/// see docs/formats.md, "Dataset format"). Pixel sizes are for a 768-wide image and scale with the width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PriorFaults {
    /// Gaussian sigma (px) of the depth smoothing across edges.
    pub depth_blur_px: f64,
    /// Amplitude (m) of the low-frequency depth warp.
    pub warp_m: f64,
    /// Depth change (m) per unit of linear luminance above the image mean (bright = nearer).
    pub brightness_m: f64,
    /// Depth change (m) per standard deviation of local texture energy (textured = nearer).
    pub texture_m: f64,
    /// Gaussian sigma (px) of the normal smoothing across edges.
    pub normal_blur_px: f64,
    /// Amplitude (degrees) of the low-frequency normal tilt field.
    pub tilt_deg: f64,
    /// Sigma (degrees) of the fine per-pixel angular noise.
    pub jitter_deg: f64,
}

impl Default for PriorFaults {
    fn default() -> Self {
        PriorFaults {
            depth_blur_px: 6.0,
            warp_m: 36.0,
            brightness_m: 65.0,
            texture_m: 3.0,
            normal_blur_px: 3.0,
            tilt_deg: 38.0,
            jitter_deg: 5.0,
        }
    }
}

/// GoMVS `depth2normal` in f64 (docs/design-notes.md N6), oriented to face the camera (A12).
///
/// Per pixel: back-project the 5x5 taps with dilation 2 (`X = d K^-1 [u, v, 1]`, zero outside
/// the image and where depth is 0), least-squares plane `A n = 1` via `M = A^T A`: if
/// `det M >= 1e-5` solve `M n = A^T 1`, else `n = A^T 1` (identity fallback); normalise; flip so
/// that `n . X_centre < 0`. Pixels with depth 0 get `[0, 0, 0]`.
pub fn depth_to_normal(depth: &DepthMap, cam: &HostCamera) -> Vec<[f64; 3]> {
    let (w, h) = (depth.width, depth.height);
    let point = |u: i64, v: i64| -> [f64; 3] {
        if u < 0 || v < 0 || u >= w as i64 || v >= h as i64 {
            return [0.0; 3];
        }
        let d = f64::from(depth.data[v as usize * w + u as usize]);
        if d.is_nan() || d <= 0.0 {
            return [0.0; 3];
        }
        let r = cam.ray_camera(u as f64, v as f64);
        [r[0] * d, r[1] * d, d]
    };
    let mut out = vec![[0.0; 3]; w * h];
    super::par::for_rows(&mut out, w, |row, out_row| {
        let v = row as i64;
        for (ui, slot) in out_row.iter_mut().enumerate() {
            let u = ui as i64;
            let centre = point(u, v);
            if centre[2] <= 0.0 {
                continue;
            }
            let mut m = [[0.0f64; 3]; 3];
            let mut b = [0.0f64; 3];
            for dv in -2..=2i64 {
                for du in -2..=2i64 {
                    let p = point(u + 2 * du, v + 2 * dv);
                    for i in 0..3 {
                        b[i] += p[i];
                        for j in 0..3 {
                            m[i][j] += p[i] * p[j];
                        }
                    }
                }
            }
            let det = crate::camera::det3(&m);
            let mut n = if det >= 1e-5 { solve3(&m, b, det) } else { b };
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if len.is_nan() || len <= 0.0 {
                continue;
            }
            n = [n[0] / len, n[1] / len, n[2] / len];
            if n[0] * centre[0] + n[1] * centre[1] + n[2] * centre[2] > 0.0 {
                n = [-n[0], -n[1], -n[2]];
            }
            *slot = n;
        }
    });
    out
}

/// Solves `m x = b` by Cramer's rule given `det = det(m) != 0`.
fn solve3(m: &[[f64; 3]; 3], b: [f64; 3], det: f64) -> [f64; 3] {
    let mut x = [0.0; 3];
    for (k, xk) in x.iter_mut().enumerate() {
        let mut mk = *m;
        for i in 0..3 {
            mk[i][k] = b[i];
        }
        *xk = crate::camera::det3(&mk) / det;
    }
    x
}

/// Mean |D_m - GT| (m) over pixels with GT depth > 0.
pub fn mono_depth_mae(scaled: &[f32], gt: &DepthMap) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (s, &g) in scaled.iter().zip(&gt.data) {
        if g > 0.0 {
            sum += (f64::from(*s) - f64::from(g)).abs();
            n += 1;
        }
    }
    sum / n.max(1) as f64
}

/// Mean angle (degrees) between `prior` and `gt` normals over pixels where `gt` is non-zero.
pub fn normal_mae_deg(prior: &NormalMap, gt: &[[f64; 3]]) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (p, g) in prior.data.iter().zip(gt) {
        let gl = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        let p = [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])];
        let pl = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        if gl > 0.0 && pl > 0.0 {
            let c = (p[0] * g[0] + p[1] * g[1] + p[2] * g[2]) / (gl * pl);
            sum += c.clamp(-1.0, 1.0).acos().to_degrees();
            n += 1;
        }
    }
    sum / n.max(1) as f64
}

/// Separable Gaussian blur with clamped edges, weighted by `weight` (normalised convolution:
/// pixels of weight 0 do not contribute).
fn blur(data: &[f64], weight: &[f64], w: usize, h: usize, sigma: f64) -> Vec<f64> {
    if sigma <= 0.0 {
        return data.to_vec();
    }
    let radius = (3.0 * sigma).ceil() as i64;
    let taps: Vec<f64> = (-radius..=radius)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let pass = |src: &[f64], wsrc: &[f64], horizontal: bool| -> (Vec<f64>, Vec<f64>) {
        // (value, weight) per output pixel, rows in parallel.
        let mut both = vec![(0.0f64, 0.0f64); w * h];
        super::par::for_rows(&mut both, w, |y, row| {
            for (x, out) in row.iter_mut().enumerate() {
                let (mut acc, mut wacc) = (0.0, 0.0);
                for (t, tap) in taps.iter().enumerate() {
                    let o = t as i64 - radius;
                    let (sx, sy) = if horizontal {
                        ((x as i64 + o).clamp(0, w as i64 - 1) as usize, y)
                    } else {
                        (x, (y as i64 + o).clamp(0, h as i64 - 1) as usize)
                    };
                    let k = sy * w + sx;
                    acc += tap * wsrc[k] * src[k];
                    wacc += tap * wsrc[k];
                }
                *out = (if wacc > 0.0 { acc / wacc } else { 0.0 }, wacc);
            }
        });
        both.into_iter().unzip()
    };
    let (tmp, wtmp) = pass(data, weight, true);
    let wtmp: Vec<f64> = wtmp
        .iter()
        .map(|&v| if v > 0.0 { 1.0 } else { 0.0 })
        .collect();
    pass(&tmp, &wtmp, false).0
}

/// Simulates the mono depth prior for one view (see the module docs). `luminance` is the
/// rendered linear luminance, `seed` drives the warp and the affine ambiguity.
pub fn simulate_mono_depth(
    depth: &DepthMap,
    luminance: &[f64],
    faults: &PriorFaults,
    seed: u64,
) -> DepthMap {
    let (w, h) = (depth.width, depth.height);
    let px = w as f64 / 768.0;
    let valid: Vec<f64> = depth
        .data
        .iter()
        .map(|&d| if d > 0.0 { 1.0 } else { 0.0 })
        .collect();
    let d: Vec<f64> = depth.data.iter().map(|&v| f64::from(v)).collect();
    let smooth = blur(&d, &valid, w, h, faults.depth_blur_px * px);
    let ones = vec![1.0; w * h];
    let lum = blur(luminance, &ones, w, h, 1.0 * px);
    let mean_lum = lum.iter().sum::<f64>() / (w * h).max(1) as f64;
    // Texture energy: gradient magnitude of the luminance, averaged over a few pixels.
    let mut grad = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            let l = |xx: usize, yy: usize| luminance[yy * w + xx];
            let gx = l((x + 1).min(w - 1), y) - l(x.saturating_sub(1), y);
            let gy = l(x, (y + 1).min(h - 1)) - l(x, y.saturating_sub(1));
            grad[y * w + x] = (gx * gx + gy * gy).sqrt();
        }
    }
    let tex = blur(&grad, &ones, w, h, 3.0 * px);
    let mean_tex = tex.iter().sum::<f64>() / (w * h).max(1) as f64;
    let sd_tex = (tex.iter().map(|t| (t - mean_tex).powi(2)).sum::<f64>() / (w * h).max(1) as f64)
        .sqrt()
        .max(1e-9);
    let mut rng = Rng::new(seed);
    let warp_seed = rng.next_u64();
    let a = rng.range(500.0, 5000.0);
    let b = rng.range(0.0, 3.0);
    let scale = w.max(h) as f64;
    let mut out = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let k = y * w + x;
            let warp = faults.warp_m
                * fbm(
                    warp_seed,
                    x as f64 / (0.7 * scale),
                    y as f64 / (0.7 * scale),
                    2,
                );
            let bright = -faults.brightness_m * (lum[k] - mean_lum);
            let texture = -faults.texture_m * (tex[k] - mean_tex) / sd_tex;
            let df = (smooth[k] + warp + bright + texture).max(1.0);
            out[k] = (a / df + b) as f32;
        }
    }
    DepthMap {
        width: w,
        height: h,
        data: out,
    }
}

/// Simulates the mono normal prior for one view from the GT normals (see the module docs).
/// Values are quantised as the 16-bit normal PNG stores them, so the map equals its file.
pub fn simulate_mono_normal(
    gt: &[[f64; 3]],
    w: usize,
    h: usize,
    faults: &PriorFaults,
    seed: u64,
) -> NormalMap {
    let px = w as f64 / 768.0;
    let valid: Vec<f64> = gt
        .iter()
        .map(|n| if n[2] != 0.0 || n[0] != 0.0 { 1.0 } else { 0.0 })
        .collect();
    let comp: Vec<Vec<f64>> = (0..3)
        .map(|c| {
            let ch: Vec<f64> = gt.iter().map(|n| n[c]).collect();
            blur(&ch, &valid, w, h, faults.normal_blur_px * px)
        })
        .collect();
    let mut rng = Rng::new(seed);
    let (s1, s2, s3) = (rng.next_u64(), rng.next_u64(), rng.next_u64());
    let scale = 0.3 * w.max(h) as f64;
    let tilt = faults.tilt_deg.to_radians();
    let jitter = faults.jitter_deg.to_radians();
    let mut data = vec![[0f32; 3]; w * h];
    for y in 0..h {
        for x in 0..w {
            let k = y * w + x;
            let mut n = [comp[0][k], comp[1][k], comp[2][k]];
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if len.is_nan() || len <= 1e-9 {
                // No geometry: a fronto-parallel guess, as a network would still output one.
                n = [0.0, 0.0, -1.0];
            } else {
                n = [n[0] / len, n[1] / len, n[2] / len];
            }
            // Two tangent directions of n.
            let helper = if n[0].abs() < 0.9 {
                [1.0, 0.0, 0.0]
            } else {
                [0.0, 1.0, 0.0]
            };
            let e1 = normalize(cross(n, helper));
            let e2 = cross(n, e1);
            let (fx, fy) = (x as f64 / scale, y as f64 / scale);
            let gauss = |salt: u64| {
                // Cheap approximately normal noise from three uniforms.
                (hash2(s3 ^ salt, x as i64, y as i64)
                    + hash2(s3 ^ (salt + 1), x as i64, y as i64)
                    + hash2(s3 ^ (salt + 2), x as i64, y as i64)
                    - 1.5)
                    * 2.0
            };
            let a1 = tilt * fbm(s1, fx, fy, 3) + jitter * gauss(10);
            let a2 = tilt * fbm(s2, fx, fy, 3) + jitter * gauss(20);
            let mut m = normalize([
                n[0] + a1.tan() * e1[0] + a2.tan() * e2[0],
                n[1] + a1.tan() * e1[1] + a2.tan() * e2[1],
                n[2] + a1.tan() * e1[2] + a2.tan() * e2[2],
            ]);
            if m[2] > 0.0 {
                // Keep it camera-facing, as Omnidata's outputs are.
                m[2] = -m[2];
            }
            data[k] = m.map(|c| {
                let q = (((c + 1.0) * 0.5).clamp(0.0, 1.0) * 65535.0).round() / 65535.0;
                (2.0 * q - 1.0) as f32
            });
        }
    }
    NormalMap {
        width: w,
        height: h,
        data,
    }
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(a: [f64; 3]) -> [f64; 3] {
    let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt().max(1e-300);
    [a[0] / l, a[1] / l, a[2] / l]
}
