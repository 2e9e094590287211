//! True-geometry rendering of a [`Scene`]: one ray per pixel centre marched through the
//! heightfield (max-height blocks skip empty space, bisection finds the hit), Lambert shading
//! with a sun direction, cast shadows from a shadow ray per pixel, procedural textures.
//!
//! The ray of pixel `(u, v)` is `c + t R^T K^-1 [u, v, 1]`, so the hit parameter `t` **is** the
//! camera z: the GT depth is the renderer's own hit, not a re-projection.

use super::noise::{fbm, hash2, value_noise};
use super::scene::{Material, Scene};
use crate::camera::{mat_t_vec, HostCamera, Vec3};
use crate::dataset::{DepthMap, RgbImage};

/// A rendered view: image and camera-z depth (0 where the ray left the scene).
#[derive(Debug, Clone)]
pub struct Rendered {
    /// 8-bit RGB image.
    pub image: RgbImage,
    /// Depth along the optical axis (metres), 0 = nothing hit.
    pub depth: DepthMap,
    /// Linear luminance in [0, 1] per pixel (for the prior simulation).
    pub luminance: Vec<f64>,
}

/// Renders `scene` through `cam` at `width x height`, rows split over the available threads.
/// `exposure` scales the radiance (per-view variation); `noise_seed` drives sensor noise.
pub fn render(
    scene: &Scene,
    cam: &HostCamera,
    width: usize,
    height: usize,
    exposure: f64,
    noise_seed: u64,
) -> Rendered {
    let threads = super::par::threads();
    let rows_per = height.div_ceil(threads).max(1);
    let mut rgb = vec![0u8; 3 * width * height];
    let mut depth = vec![0f32; width * height];
    let mut lum = vec![0f64; width * height];
    std::thread::scope(|s| {
        for (chunk, ((rgb_c, depth_c), lum_c)) in rgb
            .chunks_mut(3 * width * rows_per)
            .zip(depth.chunks_mut(width * rows_per))
            .zip(lum.chunks_mut(width * rows_per))
            .enumerate()
        {
            s.spawn(move || {
                let row0 = chunk * rows_per;
                for (dy, ((rgb_r, depth_r), lum_r)) in rgb_c
                    .chunks_mut(3 * width)
                    .zip(depth_c.chunks_mut(width))
                    .zip(lum_c.chunks_mut(width))
                    .enumerate()
                {
                    let v = row0 + dy;
                    for u in 0..width {
                        let (colour, z) = trace_pixel(scene, cam, u as f64, v as f64, exposure);
                        depth_r[u] = z as f32;
                        lum_r[u] = 0.2126 * colour[0] + 0.7152 * colour[1] + 0.0722 * colour[2];
                        for c in 0..3 {
                            let n = (hash2(noise_seed ^ c as u64, u as i64, v as i64) - 0.5) * 2.5;
                            let g = colour[c].clamp(0.0, 1.0).powf(1.0 / 2.2) * 255.0 + n;
                            rgb_r[3 * u + c] = g.round().clamp(0.0, 255.0) as u8;
                        }
                    }
                }
            });
        }
    });
    Rendered {
        image: RgbImage {
            width,
            height,
            data: rgb,
        },
        depth: DepthMap {
            width,
            height,
            data: depth,
        },
        luminance: lum,
    }
}

/// Linear colour and camera z (0 if nothing was hit) of pixel `(u, v)`.
fn trace_pixel(scene: &Scene, cam: &HostCamera, u: f64, v: f64, exposure: f64) -> ([f64; 3], f64) {
    let origin = cam.center();
    let dir = mat_t_vec(&cam.r, cam.ray_camera(u, v));
    if dir[2] >= -1e-9 {
        return ([0.0; 3], 0.0);
    }
    let t0 = (origin[2] - (scene.h_max + 1.0)) / -dir[2];
    let t1 = (origin[2] - (scene.h_min - 1.0)) / -dir[2];
    let Some(t) = march(scene, origin, dir, t0.max(0.0), t1) else {
        return ([0.0; 3], 0.0);
    };
    let p = [
        origin[0] + t * dir[0],
        origin[1] + t * dir[1],
        origin[2] + t * dir[2],
    ];
    (shade(scene, p, exposure), t)
}

/// First `t` in `[t0, t1]` where the ray `o + t d` is at or below the heightfield, or `None`.
/// Leaving the grid ends the search with `None`.
fn march(scene: &Scene, o: Vec3, d: Vec3, t0: f64, t1: f64) -> Option<f64> {
    let dxy = (d[0] * d[0] + d[1] * d[1]).sqrt();
    // Half a cell horizontally, at most 2 m vertically, per fine step.
    let fine = (0.5 * scene.cell / dxy.max(1e-12)).min(2.0 / d[2].abs().max(1e-12));
    let at = |t: f64| [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]];
    let gap = |p: Vec3| p[2] - scene.height_at(p[0], p[1]);
    let mut t = t0;
    let mut t_above = t0;
    while t <= t1 {
        let p = at(t);
        if !scene.contains(p[0], p[1]) {
            // Left the scene: nothing hit (primary ray) or nothing in the way (shadow ray).
            return None;
        }
        let (bmax, [xl, xh, yl, yh]) = scene.block_at(p[0], p[1]);
        if p[2] > bmax + 1e-3 {
            // Above everything in this block: jump to the block exit or to the block max level.
            let exit = |lo: f64, hi: f64, oc: f64, dc: f64| {
                if dc > 0.0 {
                    (hi - oc) / dc
                } else if dc < 0.0 {
                    (lo - oc) / dc
                } else {
                    f64::INFINITY
                }
            };
            let mut t_next = exit(xl, xh, o[0], d[0]).min(exit(yl, yh, o[1], d[1]));
            if d[2] < 0.0 {
                t_next = t_next.min((bmax - o[2]) / d[2]);
            }
            t_above = t;
            t = t_next.max(t + 1e-6) + 1e-6;
            continue;
        }
        if gap(p) <= 0.0 {
            // Bisect between the last point above and this one.
            let (mut lo, mut hi) = (t_above, t);
            for _ in 0..40 {
                let mid = 0.5 * (lo + hi);
                if gap(at(mid)) > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
                if hi - lo < 1e-7 {
                    break;
                }
            }
            return Some(0.5 * (lo + hi));
        }
        t_above = t;
        t += fine;
    }
    // The last step may overshoot t1 (the bottom of the scene).
    let p = at(t1);
    if scene.contains(p[0], p[1]) && gap(p) <= 0.0 {
        let (mut lo, mut hi) = (t_above, t1);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if gap(at(mid)) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        return Some(0.5 * (lo + hi));
    }
    None
}

/// Is world point `p` (on the surface with normal `n`) in the shadow of the heightfield?
fn in_shadow(scene: &Scene, p: Vec3, n: Vec3) -> bool {
    let s = scene.sun;
    let lift = 0.6 * scene.cell + 0.05;
    let o = [
        p[0] + n[0] * lift + s[0] * lift,
        p[1] + n[1] * lift + s[1] * lift,
        p[2] + n[2] * lift + s[2] * lift,
    ];
    let t1 = (scene.h_max + 1.0 - o[2]) / s[2];
    t1 > 0.0 && march(scene, o, s, 0.0, t1).is_some()
}

/// Linear radiance at surface point `p`.
fn shade(scene: &Scene, p: Vec3, exposure: f64) -> [f64; 3] {
    let n = scene.normal_at(p[0], p[1]);
    let albedo = albedo(scene, p, n);
    let lambert = (n[0] * scene.sun[0] + n[1] * scene.sun[1] + n[2] * scene.sun[2]).max(0.0);
    let lit = if lambert > 0.0 && !in_shadow(scene, p, n) {
        lambert
    } else {
        0.0
    };
    // Sky light (bluish) from above, weaker on facades.
    let sky = 0.28 * (0.5 + 0.5 * n[2]);
    let sky_tint = [0.9, 0.97, 1.12];
    let mut out = [0.0; 3];
    for c in 0..3 {
        out[c] = exposure * albedo[c] * (1.05 * lit + sky * sky_tint[c]);
    }
    out
}

fn mix3(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn scale3(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// Procedural albedo at `p` with surface normal `n`.
fn albedo(scene: &Scene, p: Vec3, n: Vec3) -> [f64; 3] {
    let k = scene.nearest(p[0], p[1]);
    let seed = scene.seed;
    let (x, y, z) = (p[0], p[1], p[2]);
    let obj = scene.object[k];
    let obj_rand = |salt: i64| hash2(seed ^ 0x000B_1EC7, i64::from(obj), salt);
    let mat = Material::from_code(scene.material[k]);
    if n[2] < 0.45 && mat != Material::Tree {
        // Facade: plaster colour per building with a window grid.
        let owner = facade_owner(scene, x, y);
        let base = [0.55, 0.52, 0.46];
        let tint = hash2(seed ^ 0xFACA, i64::from(owner), 0);
        let wall = mix3(base, [0.70, 0.66, 0.60], tint);
        let along = if n[0].abs() > n[1].abs() { y } else { x };
        let win = along.rem_euclid(3.0) < 1.6 && z.rem_euclid(3.2) > 1.2;
        return if win { scale3(wall, 0.35) } else { wall };
    }
    let fine = fbm(seed ^ 0x51, x / 0.7, y / 0.7, 3);
    let coarse = fbm(seed ^ 0x52, x / 9.0, y / 9.0, 3);
    match mat {
        Material::Grass => {
            let c = mix3([0.16, 0.24, 0.09], [0.27, 0.31, 0.14], 0.5 + 0.5 * coarse);
            scale3(c, 1.0 + 0.18 * fine)
        }
        Material::Field => {
            // Crop rows in a per-parcel direction, with parcel tint.
            let ang = obj_rand(1) * std::f64::consts::PI;
            let row = (x * ang.cos() + y * ang.sin()).rem_euclid(1.1) / 1.1;
            let stripes = 0.92 + 0.08 * (row * std::f64::consts::TAU).sin();
            let crop = mix3([0.30, 0.34, 0.15], [0.45, 0.38, 0.22], obj_rand(2));
            scale3(crop, stripes * (1.0 + 0.08 * fine + 0.08 * coarse))
        }
        Material::Soil => scale3([0.40, 0.32, 0.23], 1.0 + 0.12 * fine + 0.1 * coarse),
        Material::Road => match obj {
            1 => [0.75, 0.75, 0.72],
            2 => [0.50, 0.49, 0.47],
            _ => scale3([0.17, 0.17, 0.18], 1.0 + 0.10 * fine + 0.05 * coarse),
        },
        Material::Plaza => {
            let lines = (x.rem_euclid(2.6) < 0.12 || y.rem_euclid(5.0) < 0.12) && obj_rand(3) < 0.5;
            if lines {
                [0.70, 0.70, 0.68]
            } else {
                scale3([0.48, 0.47, 0.44], 1.0 + 0.03 * fine)
            }
        }
        Material::Water => {
            let ripple = value_noise(seed ^ 0x77, x / 3.0, y / 1.5);
            scale3([0.045, 0.075, 0.095], 1.0 + 0.06 * ripple)
        }
        Material::RoofFlat => {
            let base = mix3([0.50, 0.50, 0.49], [0.74, 0.72, 0.68], obj_rand(4));
            let dark = obj_rand(5) < 0.25;
            let c = if dark { scale3(base, 0.55) } else { base };
            scale3(c, 1.0 + 0.04 * fine + 0.03 * coarse)
        }
        Material::RoofPitched => {
            let red = obj_rand(6) < 0.65;
            let c = if red {
                mix3([0.48, 0.18, 0.11], [0.62, 0.30, 0.18], obj_rand(7))
            } else {
                mix3([0.20, 0.21, 0.24], [0.33, 0.33, 0.36], obj_rand(7))
            };
            // Tile rows run along the ridge: stripes in the slope direction.
            let slope = n[0] * x + n[1] * y;
            let rows = 0.88 + 0.12 * ((slope / 0.35) * std::f64::consts::TAU).sin();
            scale3(c, rows * (1.0 + 0.06 * fine))
        }
        Material::Car => {
            const PAINT: [[f64; 3]; 6] = [
                [0.80, 0.80, 0.80],
                [0.05, 0.05, 0.06],
                [0.55, 0.06, 0.05],
                [0.08, 0.15, 0.40],
                [0.45, 0.46, 0.48],
                [0.70, 0.62, 0.45],
            ];
            PAINT[(obj_rand(9) * PAINT.len() as f64) as usize % PAINT.len()]
        }
        Material::Tree => {
            let leaf = fbm(seed ^ 0x7EE, x / 0.45, y / 0.45, 3);
            let c = mix3([0.07, 0.14, 0.05], [0.16, 0.26, 0.09], obj_rand(8));
            scale3(c, 1.0 + 0.35 * leaf)
        }
    }
}

/// The object owning the highest node around `(x, y)`: the building whose facade this is.
fn facade_owner(scene: &Scene, x: f64, y: f64) -> u16 {
    let i = ((x - scene.x0) / scene.cell).floor() as i64;
    let j = ((y - scene.y0) / scene.cell).floor() as i64;
    let mut best = (f32::MIN, 0u16);
    for (a, b) in [
        (0, 0),
        (1, 0),
        (0, 1),
        (1, 1),
        (-1, 0),
        (0, -1),
        (2, 0),
        (0, 2),
    ] {
        let k = scene.node(i + a, j + b);
        if scene.height[k] > best.0 {
            best = (scene.height[k], scene.object[k]);
        }
    }
    best.1
}
