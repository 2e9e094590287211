//! A classic plane sweep over the predefined depth range.
//!
//! 1. Fronto-parallel planes in the reference camera, uniform in inverse depth from `d_min`
//!    (plane 0) to `d_max`, so consecutive planes move a source pixel by about the same amount.
//! 2. For each plane and source view: the plane homography `p_s ~ d A p + b` with
//!    `A = K_s R_rel K_r^-1`, `b = K_s t_rel`; the source grey image is sampled bilinearly
//!    (clamped at its borders) at every reference pixel of a row band.
//! 3. Cost `1 - ZNCC` over a `(2r + 1)^2` window, from sliding box sums (O(1) per pixel per
//!    plane); a pixel whose centre falls outside a source ignores that source; with no source
//!    the cost is 2 (worst). Costs are averaged over the sources.
//! 4. Winner-take-all with parabolic sub-plane refinement (in plane-index space, then mapped
//!    through the inverse-depth spacing).
//! 5. Trust: best cost <= `max_cost` and confidence `1 - best / second` >= `min_confidence`,
//!    where `second` is the lowest cost more than two planes away from the best. Untrusted
//!    pixels are dropped, the rest median filtered (3x3), holes filled by pull-push
//!    interpolation, and the result median filtered again, so every pixel has a depth.
//!
//! Row bands run on `threads` worker threads; memory is one `planes x band` cost slab per
//! thread.

use super::filter;
use crate::camera::{mat_mul, mat_vec, transpose, HostCamera, Mat3, Vec3};
use crate::error::{Result, SimError};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Plane-sweep settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepParams {
    /// Number of depth planes; 0 = automatic ([`auto_plane_count`]).
    pub planes: usize,
    /// Half-size `r` of the `(2r + 1)^2` ZNCC window.
    pub radius: usize,
    /// Pixels whose best cost `1 - ZNCC` is above this are untrusted.
    pub max_cost: f32,
    /// Pixels whose confidence `1 - best / second` is below this are untrusted.
    pub min_confidence: f32,
    /// Worker threads (at least 1).
    pub threads: usize,
    /// Rows per band of work.
    pub band_rows: usize,
}

impl Default for SweepParams {
    fn default() -> Self {
        SweepParams {
            planes: 0,
            radius: 4,
            max_cost: 0.2,
            min_confidence: 0.05,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            band_rows: 32,
        }
    }
}

/// Target displacement of a source pixel between consecutive planes (pixels) for
/// [`auto_plane_count`].
pub const AUTO_PLANE_STEP_PX: f64 = 0.5;
/// Bounds of [`auto_plane_count`].
pub const AUTO_PLANES_MIN: usize = 32;
/// Upper bound of [`auto_plane_count`].
pub const AUTO_PLANES_MAX: usize = 384;

/// Most planes a sweep accepts (the cost slab is `planes x band` floats per thread).
pub const MAX_PLANES: usize = 4096;

/// Grey variance regulariser of ZNCC (grey levels in `[0, 1]`): about the variance of 8-bit
/// quantisation noise, `(1/255)^2 / 12`, so flat windows give no correlation while faint real
/// texture still counts (1e-4 lost most of the synthetic grass and roads: MAE 1.56 vs 1.21 m
/// on test-preset scenes 0-1).
const VARIANCE_EPS: f64 = 1.3e-6;

/// One view as the sweep sees it: grey levels in `[0, 1]` and the camera.
#[derive(Debug, Clone, Copy)]
pub struct GrayView<'a> {
    /// `width * height` grey levels, row-major.
    pub gray: &'a [f32],
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// The camera (OpenCV world->camera).
    pub camera: HostCamera,
}

/// What the sweep returns, all `width * height` of the reference.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepResult {
    /// Final depth (metres): filtered, holes filled; finite everywhere.
    pub depth: Vec<f32>,
    /// Refined winner-take-all depth before any filtering.
    pub raw_depth: Vec<f32>,
    /// Confidence `1 - best / second` in `[0, 1]` where trusted, 0 where filled.
    pub confidence: Vec<f32>,
    /// Whether the pixel passed the trust test (else its depth was filled).
    pub trusted: Vec<bool>,
    /// Planes swept.
    pub planes: usize,
}

/// Plane depths: uniform in inverse depth, plane 0 at `d_min`, the last at `d_max`.
pub fn plane_depths(d_min: f64, d_max: f64, planes: usize) -> Vec<f64> {
    let (near, far) = (1.0 / d_min, 1.0 / d_max);
    let last = planes.saturating_sub(1).max(1) as f64;
    (0..planes)
        .map(|k| 1.0 / (near + (far - near) * k as f64 / last))
        .collect()
}

/// The plane count that moves a source pixel by about [`AUTO_PLANE_STEP_PX`] per plane: the
/// largest displacement between `d_min` and `d_max` over the reference's corners and centre
/// and every source, divided by the step, clamped to
/// [`AUTO_PLANES_MIN`]..=[`AUTO_PLANES_MAX`].
pub fn auto_plane_count(
    reference: &GrayView<'_>,
    sources: &[GrayView<'_>],
    d_min: f64,
    d_max: f64,
) -> usize {
    let (w, h) = (
        (reference.width.max(1) - 1) as f64,
        (reference.height.max(1) - 1) as f64,
    );
    let probes = [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h), (0.5 * w, 0.5 * h)];
    let mut span = 0.0f64;
    for src in sources {
        for &(u, v) in &probes {
            let near = src
                .camera
                .project(reference.camera.backproject(u, v, d_min));
            let far = src
                .camera
                .project(reference.camera.backproject(u, v, d_max));
            if let (Some(a), Some(b)) = (near, far) {
                span = span.max((a.0 - b.0).hypot(a.1 - b.1));
            }
        }
    }
    let n = (span / AUTO_PLANE_STEP_PX).ceil();
    if n.is_finite() {
        (n as usize + 1).clamp(AUTO_PLANES_MIN, AUTO_PLANES_MAX)
    } else {
        AUTO_PLANES_MAX
    }
}

/// Plane homography of a source: source pixel `~ d A [u, v, 1] + b` for reference pixel
/// `(u, v)` on the plane at reference depth `d`.
#[derive(Debug, Clone, Copy)]
struct Homography {
    a: Mat3,
    b: Vec3,
}

fn homography(reference: &HostCamera, source: &HostCamera) -> Homography {
    let r_rel = mat_mul(&source.r, &transpose(&reference.r));
    let rt = mat_vec(&r_rel, reference.t);
    let t_rel = [
        source.t[0] - rt[0],
        source.t[1] - rt[1],
        source.t[2] - rt[2],
    ];
    let k_inv = [
        [1.0 / reference.f, 0.0, -reference.cx / reference.f],
        [0.0, 1.0 / reference.f, -reference.cy / reference.f],
        [0.0, 0.0, 1.0],
    ];
    let k_s = source.k();
    Homography {
        a: mat_mul(&k_s, &mat_mul(&r_rel, &k_inv)),
        b: mat_vec(&k_s, t_rel),
    }
}

/// Everything the band workers share.
struct Context<'a> {
    reference: &'a GrayView<'a>,
    sources: Vec<(GrayView<'a>, Homography)>,
    depths: Vec<f64>,
    radius: usize,
}

/// Per-worker buffers, reused across bands.
struct Scratch {
    warped: Vec<f32>,
    inside: Vec<bool>,
    cols: Vec<f64>,
    mean_r: Vec<f32>,
    inv_sd_r: Vec<f32>,
    acc: Vec<f32>,
    count: Vec<u16>,
    volume: Vec<f32>,
}

/// One band's results.
struct BandOut {
    y0: usize,
    depth: Vec<f32>,
    cost: Vec<f32>,
    confidence: Vec<f32>,
}

/// Runs the plane sweep for `reference` against `sources` over `[d_min, d_max]`.
pub fn plane_sweep(
    reference: &GrayView<'_>,
    sources: &[GrayView<'_>],
    d_min: f64,
    d_max: f64,
    params: &SweepParams,
) -> Result<SweepResult> {
    let views = std::iter::once(reference).chain(sources);
    for (i, v) in views.enumerate() {
        if v.width == 0 || v.height == 0 || v.gray.len() != v.width * v.height {
            return Err(SimError::Usage(format!(
                "plane sweep: view {i} has {} grey values for {}x{}",
                v.gray.len(),
                v.width,
                v.height
            )));
        }
    }
    if sources.is_empty() {
        return Err(SimError::Usage(
            "plane sweep needs at least one source view".into(),
        ));
    }
    if !(d_min > 0.0 && d_max > d_min && d_max.is_finite()) {
        return Err(SimError::Usage(format!(
            "plane sweep needs 0 < d_min < d_max, got [{d_min}, {d_max}]"
        )));
    }
    if params.planes > MAX_PLANES {
        return Err(SimError::Usage(format!(
            "plane sweep: {} planes requested, at most {MAX_PLANES}",
            params.planes
        )));
    }
    let planes = if params.planes == 0 {
        auto_plane_count(reference, sources, d_min, d_max)
    } else {
        params.planes.max(3)
    };
    let ctx = Context {
        reference,
        sources: sources
            .iter()
            .map(|s| (*s, homography(&reference.camera, &s.camera)))
            .collect(),
        depths: plane_depths(d_min, d_max, planes),
        radius: params.radius,
    };
    let (width, height) = (reference.width, reference.height);
    let band_rows = params.band_rows.max(1);
    let bands = height.div_ceil(band_rows);
    let next = AtomicUsize::new(0);
    let threads = params.threads.clamp(1, bands.max(1));
    let mut outs: Vec<BandOut> = Vec::with_capacity(bands);
    std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut scratch = Scratch::new(width, band_rows, params.radius, planes);
                    let mut done = Vec::new();
                    loop {
                        let b = next.fetch_add(1, Ordering::Relaxed);
                        if b >= bands {
                            break;
                        }
                        let y0 = b * band_rows;
                        let y1 = (y0 + band_rows).min(height);
                        done.push(sweep_band(&ctx, y0, y1, &mut scratch));
                    }
                    done
                })
            })
            .collect();
        for w in workers {
            match w.join() {
                Ok(v) => outs.extend(v),
                Err(_) => return Err(SimError::Usage("plane sweep worker panicked".into())),
            }
        }
        Ok(())
    })?;

    let n = width * height;
    let mut raw_depth = vec![0.0f32; n];
    let mut cost = vec![2.0f32; n];
    let mut confidence = vec![0.0f32; n];
    for b in outs {
        let start = b.y0 * width;
        raw_depth[start..start + b.depth.len()].copy_from_slice(&b.depth);
        cost[start..start + b.cost.len()].copy_from_slice(&b.cost);
        confidence[start..start + b.confidence.len()].copy_from_slice(&b.confidence);
    }
    let trusted: Vec<bool> = (0..n)
        .map(|i| {
            raw_depth[i].is_finite()
                && cost[i] <= params.max_cost
                && confidence[i] >= params.min_confidence
        })
        .collect();
    let masked: Vec<f32> = raw_depth
        .iter()
        .zip(&trusted)
        .map(|(&d, &t)| if t { d } else { f32::NAN })
        .collect();
    let smoothed = filter::median(&masked, width, height, 1);
    let valid: Vec<bool> = smoothed.iter().map(|v| v.is_finite()).collect();
    let fallback = (0.5 * (d_min + d_max)) as f32;
    let filled = filter::fill_pull_push(&smoothed, &valid, width, height, fallback);
    let depth = filter::median(&filled, width, height, 1);
    for (c, &t) in confidence.iter_mut().zip(&trusted) {
        if !t {
            *c = 0.0;
        }
    }
    Ok(SweepResult {
        depth,
        raw_depth,
        confidence,
        trusted,
        planes,
    })
}

impl Scratch {
    fn new(width: usize, band_rows: usize, radius: usize, planes: usize) -> Self {
        let ext = (band_rows + 2 * radius) * width;
        let band = band_rows * width;
        Scratch {
            warped: vec![0.0; ext],
            inside: vec![false; band],
            cols: vec![0.0; 3 * width],
            mean_r: vec![0.0; band],
            inv_sd_r: vec![0.0; band],
            acc: vec![0.0; band],
            count: vec![0; band],
            volume: vec![0.0; planes * band],
        }
    }
}

/// Sweeps the rows `[y0, y1)` of the reference.
fn sweep_band(ctx: &Context<'_>, y0: usize, y1: usize, s: &mut Scratch) -> BandOut {
    let reference = ctx.reference;
    let (width, height, radius) = (reference.width, reference.height, ctx.radius);
    // Extended band: the window's rows above and below, inside the image.
    let e0 = y0.saturating_sub(radius);
    let e1 = (y1 + radius).min(height);
    let (ext_h, band_h) = (e1 - e0, y1 - y0);
    let band_px = band_h * width;
    let ref_ext = &reference.gray[e0 * width..e1 * width];
    let (out_lo, out_hi) = (y0 - e0, y1 - e0);
    let ny = |y: usize| ((y + radius).min(height - 1) - y.saturating_sub(radius) + 1) as f64;
    let nx = |x: usize| ((x + radius).min(width - 1) - x.saturating_sub(radius) + 1) as f64;

    // Reference window statistics.
    {
        let (mean_r, inv_sd_r) = (&mut s.mean_r, &mut s.inv_sd_r);
        box_sums(
            ref_ext,
            ref_ext,
            width,
            ext_h,
            out_lo,
            out_hi,
            radius,
            &mut s.cols,
            |row, x, sw, sww, _| {
                let n = ny(y0 + row) * nx(x);
                let mean = sw / n;
                let var = (sww / n - mean * mean).max(0.0);
                let i = row * width + x;
                mean_r[i] = mean as f32;
                inv_sd_r[i] = (1.0 / (var + VARIANCE_EPS).sqrt()) as f32;
            },
        );
    }

    let planes = ctx.depths.len();
    for (k, &d) in ctx.depths.iter().enumerate() {
        s.acc[..band_px].fill(0.0);
        s.count[..band_px].fill(0);
        for (src, hom) in &ctx.sources {
            warp_rows(
                src,
                hom,
                d,
                width,
                e0,
                e1,
                y0,
                y1,
                &mut s.warped,
                &mut s.inside,
            );
            let (acc, count, inside) = (&mut s.acc, &mut s.count, &s.inside);
            let (mean_r, inv_sd_r) = (&s.mean_r, &s.inv_sd_r);
            box_sums(
                &s.warped[..ext_h * width],
                ref_ext,
                width,
                ext_h,
                out_lo,
                out_hi,
                radius,
                &mut s.cols,
                |row, x, sw, sww, srw| {
                    let i = row * width + x;
                    if !inside[i] {
                        return;
                    }
                    let n = ny(y0 + row) * nx(x);
                    let mw = sw / n;
                    let var_w = (sww / n - mw * mw).max(0.0);
                    let mr = f64::from(mean_r[i]);
                    let cov = srw / n - mr * mw;
                    let zncc = cov * f64::from(inv_sd_r[i]) / (var_w + VARIANCE_EPS).sqrt();
                    acc[i] += (1.0 - zncc) as f32;
                    count[i] += 1;
                },
            );
        }
        let slab = &mut s.volume[k * band_px..(k + 1) * band_px];
        for ((v, &a), &c) in slab
            .iter_mut()
            .zip(&s.acc[..band_px])
            .zip(&s.count[..band_px])
        {
            *v = if c == 0 { 2.0 } else { a / f32::from(c) };
        }
    }

    // Winner-take-all, parabolic refinement, confidence.
    let mut depth = vec![0.0f32; band_px];
    let mut cost = vec![2.0f32; band_px];
    let mut confidence = vec![0.0f32; band_px];
    let (near, far) = (1.0 / ctx.depths[0], 1.0 / ctx.depths[planes - 1]);
    let last = (planes - 1) as f64;
    for i in 0..band_px {
        let at = |k: usize| s.volume[k * band_px + i];
        let mut best = 0usize;
        for k in 1..planes {
            if at(k) < at(best) {
                best = k;
            }
        }
        let c0 = at(best);
        let mut second = f32::INFINITY;
        for k in 0..planes {
            if k.abs_diff(best) > 2 {
                second = second.min(at(k));
            }
        }
        let mut offset = 0.0f64;
        if best > 0 && best + 1 < planes {
            let (cm, cp) = (f64::from(at(best - 1)), f64::from(at(best + 1)));
            let curv = cm - 2.0 * f64::from(c0) + cp;
            if curv > 0.0 {
                offset = (0.5 * (cm - cp) / curv).clamp(-0.5, 0.5);
            }
        }
        let t = (best as f64 + offset) / last;
        depth[i] = (1.0 / (near + (far - near) * t)) as f32;
        cost[i] = c0;
        confidence[i] = if second.is_finite() && second > 0.0 {
            (1.0 - c0 / second).clamp(0.0, 1.0)
        } else {
            0.0
        };
    }
    BandOut {
        y0,
        depth,
        cost,
        confidence,
    }
}

/// Samples `src` through the plane homography at depth `d` for the reference rows `[e0, e1)`
/// into `warped` (row-major, `width` columns), and marks in `inside` which pixels of the
/// central rows `[y0, y1)` land inside the source.
#[allow(clippy::too_many_arguments)]
fn warp_rows(
    src: &GrayView<'_>,
    hom: &Homography,
    d: f64,
    width: usize,
    e0: usize,
    e1: usize,
    y0: usize,
    y1: usize,
    warped: &mut [f32],
    inside: &mut [bool],
) {
    let (sw, sh) = (src.width, src.height);
    let (max_u, max_v) = ((sw - 1) as f64, (sh - 1) as f64);
    let a = &hom.a;
    let step = [d * a[0][0], d * a[1][0], d * a[2][0]];
    for y in e0..e1 {
        let yf = y as f64;
        let mut q = [
            d * (a[0][1] * yf + a[0][2]) + hom.b[0],
            d * (a[1][1] * yf + a[1][2]) + hom.b[1],
            d * (a[2][1] * yf + a[2][2]) + hom.b[2],
        ];
        let row = &mut warped[(y - e0) * width..(y - e0 + 1) * width];
        let central = y >= y0 && y < y1;
        for (x, out) in row.iter_mut().enumerate() {
            let ok_depth = q[2] > 1e-9;
            let (u, v) = if ok_depth {
                (q[0] / q[2], q[1] / q[2])
            } else {
                (-1.0, -1.0)
            };
            if central {
                inside[(y - y0) * width + x] =
                    ok_depth && u >= 0.0 && v >= 0.0 && u <= max_u && v <= max_v;
            }
            // Clamped bilinear sample (also for pixels outside: they only feed windows).
            let (uc, vc) = (u.clamp(0.0, max_u), v.clamp(0.0, max_v));
            let (x0, y0s) = (uc as usize, vc as usize);
            let (x1, y1s) = ((x0 + 1).min(sw - 1), (y0s + 1).min(sh - 1));
            let (fx, fy) = ((uc - x0 as f64) as f32, (vc - y0s as f64) as f32);
            let g = src.gray;
            let top = g[y0s * sw + x0] + (g[y0s * sw + x1] - g[y0s * sw + x0]) * fx;
            let bottom = g[y1s * sw + x0] + (g[y1s * sw + x1] - g[y1s * sw + x0]) * fx;
            *out = top + (bottom - top) * fy;
            q[0] += step[0];
            q[1] += step[1];
            q[2] += step[2];
        }
    }
}

/// Sliding `(2 radius + 1)^2` box sums of `w`, `w^2` and `w r` over the rows `[out_lo,
/// out_hi)` of two `width x ext_h` buffers (windows clipped at the buffer's edges), calling
/// `emit(row - out_lo, x, sum_w, sum_ww, sum_wr)` per pixel. `cols` holds `3 width` running
/// column sums.
#[allow(clippy::too_many_arguments)]
fn box_sums(
    w: &[f32],
    r: &[f32],
    width: usize,
    ext_h: usize,
    out_lo: usize,
    out_hi: usize,
    radius: usize,
    cols: &mut [f64],
    mut emit: impl FnMut(usize, usize, f64, f64, f64),
) {
    let window = |y: usize| (y.saturating_sub(radius), (y + radius).min(ext_h - 1));
    let add_row = |cols: &mut [f64], y: usize, sign: f64| {
        let (wr, rr) = (
            &w[y * width..(y + 1) * width],
            &r[y * width..(y + 1) * width],
        );
        for ((c, &a), &b) in cols.chunks_exact_mut(3).zip(wr).zip(rr) {
            let (a, b) = (f64::from(a), f64::from(b));
            c[0] += sign * a;
            c[1] += sign * a * a;
            c[2] += sign * a * b;
        }
    };
    cols[..3 * width].fill(0.0);
    let (lo, hi) = window(out_lo);
    for y in lo..=hi {
        add_row(cols, y, 1.0);
    }
    for y in out_lo..out_hi {
        if y > out_lo {
            let (plo, phi) = window(y - 1);
            let (lo, hi) = window(y);
            if lo > plo {
                add_row(cols, plo, -1.0);
            }
            if hi > phi {
                add_row(cols, hi, 1.0);
            }
        }
        let mut sum = [0.0f64; 3];
        for c in cols[..3 * (radius.min(width - 1) + 1)].chunks_exact(3) {
            sum[0] += c[0];
            sum[1] += c[1];
            sum[2] += c[2];
        }
        for x in 0..width {
            if x > 0 {
                if x + radius < width {
                    let c = &cols[3 * (x + radius)..3 * (x + radius) + 3];
                    sum[0] += c[0];
                    sum[1] += c[1];
                    sum[2] += c[2];
                }
                if x > radius {
                    let c = &cols[3 * (x - radius - 1)..3 * (x - radius)];
                    sum[0] -= c[0];
                    sum[1] -= c[1];
                    sum[2] -= c[2];
                }
            }
            emit(y - out_lo, x, sum[0], sum[1], sum[2]);
        }
    }
}
