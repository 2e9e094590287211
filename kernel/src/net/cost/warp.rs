//! The warp + correlation's fast path: [`super::warp_similarity`] on a pixel-major source
//! `(hs, ws, C)`, run inside the chosen instruction set's task.
//!
//! The reference loop reads each of a tap's `C` channels from its own plane (`4 C` scattered
//! loads per candidate); here a tap's channels are one contiguous run, so the warped vector
//! is four runs of vector multiply-adds and its product with the reference pixel's channels
//! one more ([`Vectors::warp_products8`], eight channels a register). Eight reference pixels
//! at a time ([`warp_block`]) the projection and the taps are vector arithmetic too, and the
//! eight warped vectors are transposed so that the channel sum is vector adds; the pixels
//! left over (and maps too large for its float index arithmetic) go one at a time. Other
//! channel counts (none the network uses) stay on the reference loop, which reads either
//! layout.
//!
//! Sums keep the reference's order (the taps in order per channel, then the channels
//! ascending from 0), so every variant gives the reference's bits.

use super::{Candidates, Source};
use crate::error::{Result, ShapeError};
use crate::geometry::MIN_PROJECTED_DEPTH;
use crate::ops::sample::{dense_bilinear_taps, MapDims};
use crate::simd::{lanes8, run_task, Isa, VectorTask, Vectors};

/// One call's validated inputs: `reference` `(C, h, w)` of `dims`, a pixel-major `source`,
/// `(depth, h, w)` candidates. The caller ([`super::warp_similarity`]) has checked every
/// length.
pub(super) struct Warp<'a> {
    /// Reference features `(C, h, w)`.
    pub(super) reference: &'a [f32],
    /// The reference map's shape.
    pub(super) dims: MapDims,
    /// The source view (pixel-major).
    pub(super) source: &'a Source<'a>,
    /// The candidates, `(depth, h, w)` offsets from their base.
    pub(super) candidates: Candidates<'a>,
    /// Candidates per pixel.
    pub(super) depth: usize,
}

/// Whether the fast path takes `channels` (whole registers of eight, up to 32); the
/// reference loop takes any other count, in either layout.
pub(super) const fn handles(channels: usize) -> bool {
    matches!(channels, 8 | 16 | 24 | 32)
}

/// Run `job` on `isa` into `out` (`(depth, h, w)`); the caller checked [`handles`].
///
/// # Errors
/// `Unsupported` if this CPU cannot run `isa` or the channel count is not one [`handles`];
/// `Overflow` if a slice is shorter than the caller's checks promised.
pub(super) fn run(isa: Isa, job: &Warp<'_>, out: &mut [f32]) -> Result<()> {
    run_task(isa, WarpTask { job, out })?
}

/// One call as a [`VectorTask`].
struct WarpTask<'j, 'a> {
    job: &'j Warp<'a>,
    out: &'j mut [f32],
}

impl VectorTask for WarpTask<'_, '_> {
    type Output = Result<()>;

    #[inline(always)]
    fn run<V: Vectors>(self, v: V) -> Result<()> {
        let WarpTask { job, out } = self;
        match job.dims.channels {
            8 => warp_fixed::<V, 1>(v, job, out),
            16 => warp_fixed::<V, 2>(v, job, out),
            24 => warp_fixed::<V, 3>(v, job, out),
            32 => warp_fixed::<V, 4>(v, job, out),
            other => Err(ShapeError::Unsupported {
                what: "channels of the fast warp (8, 16, 24 or 32)",
                got: other,
            }
            .into()),
        }
    }
}

/// [`dense_bilinear_taps`] with every index clamped into the map (they are inside it
/// already; the clamp lets the loads' bounds checks go).
#[inline(always)]
fn taps(u: f32, v: f32, hs: usize, ws: usize) -> [(usize, f32); 4] {
    let plane = hs * ws;
    dense_bilinear_taps(u, v, hs, ws).map(|(i, w)| (i.min(plane.saturating_sub(1)), w))
}

/// Channels per [`Vectors::warp_products8`] call.
const LANES: usize = 8;

/// Group `g` of the `c` channels of source pixel `p` in pixel-major `features` (zeros for an
/// index past the map, which the taps rule out).
#[inline(always)]
fn channel_group(features: &[f32], c: usize, p: usize, g: usize) -> &[f32; LANES] {
    lanes8(features, p * c + g * LANES).unwrap_or(&[0.0; LANES])
}

/// [`Warp`] for `8 G` channels (`G` groups of eight), each group one
/// [`Vectors::warp_products8`] call.
#[inline(always)]
fn warp_fixed<V: Vectors, const G: usize>(v: V, job: &Warp<'_>, out: &mut [f32]) -> Result<()> {
    let Warp {
        reference,
        dims,
        source,
        candidates,
        depth,
    } = *job;
    let (h, w) = (dims.height, dims.width);
    let n = h * w;
    let c = G * LANES;
    let (hs, ws) = (source.height, source.width);
    let (features, hom) = (source.features, source.homography);
    let inv_c = 1.0 / c as f32;
    let group = |p: usize, g: usize| channel_group(features, c, p, g);
    // Blocks of eight pixels where the block path's index arithmetic is exact, then the
    // pixels left over one at a time.
    let blocks = if hs <= BLOCK_AXIS_LIMIT
        && ws <= BLOCK_AXIS_LIMIT
        && hs.saturating_mul(ws) <= BLOCK_PLANE_LIMIT
    {
        n / PIXELS
    } else {
        0
    };
    for b in 0..blocks {
        warp_block::<V, G>(v, job, b * PIXELS, out)?;
    }
    for j in blocks * PIXELS..n {
        let (y, x) = (j / w, j % w);
        let rotated = hom.rotate_pixel(x as f32, y as f32);
        let mut r = [[0.0f32; LANES]; G];
        for (ch, slot) in r.iter_mut().flatten().enumerate() {
            *slot = reference.get(ch * n + j).copied().unwrap_or(0.0);
        }
        for l in 0..depth {
            let idx = l * n + j;
            let (Some(&offset), Some(slot)) = (candidates.offsets.get(idx), out.get_mut(idx))
            else {
                return Err(ShapeError::Overflow.into());
            };
            *slot = match hom.map_rotated(rotated, offset + candidates.base) {
                Some([u, v_]) => {
                    let t = taps(u, v_, hs, ws);
                    let wts = [t[0].1, t[1].1, t[2].1, t[3].1];
                    // The reference's running sum from 0, channels ascending.
                    let mut dot = 0.0f32;
                    for (g, rg) in r.iter().enumerate() {
                        let runs = [
                            group(t[0].0, g),
                            group(t[1].0, g),
                            group(t[2].0, g),
                            group(t[3].0, g),
                        ];
                        for p in v.warp_products8(rg, runs, wts) {
                            dot += p;
                        }
                    }
                    dot * inv_c
                }
                None => 0.0,
            };
        }
    }
    Ok(())
}

/// Pixels per [`warp_block`]: one per lane.
const PIXELS: usize = 8;
/// Largest map side the block path takes: its floor is [`crate::math::floor_small`], as
/// [`dense_bilinear_taps`]' is up to this size.
const BLOCK_AXIS_LIMIT: usize = 1 << 22;
/// Largest map (pixels) the block path takes: tap indices are computed as floats and read
/// back through their mantissa bits, which is exact below `2^23`.
const BLOCK_PLANE_LIMIT: usize = 1 << 23;

/// One axis of a bilinear sample at `t` over `n` samples (`nf = n as f32`), as
/// [`crate::ops::interp::LinearTaps::new`] computes it: the lower sample's position as a
/// float, the two weights (zero for a sample outside `0..n`) and whether each exists.
#[inline(always)]
fn axis(t: f32, nf: f32) -> (f32, [f32; 2], [bool; 2]) {
    // NaN fails both comparisons.
    let valid = t > -1.0 && t < nf;
    let t = if valid { t } else { 0.0 };
    let f = crate::math::floor_small(t);
    let w = t - f;
    let ok = [valid && f >= 0.0, valid && f + 1.0 < nf];
    (f, [1.0 - w, w], ok)
}

/// Pixels `j0..j0 + 8` of [`warp_fixed`], one per lane, every candidate at once for the
/// eight: the candidates' offsets and the outputs are contiguous runs, the projection and the
/// taps are computed in vector arithmetic, and the warped vectors of the eight pixels are
/// transposed ([`Vectors::transpose8`]) so that the sum over the channels is eight vector
/// adds rather than a chain of scalar ones per candidate. Each lane does the per-pixel
/// loop's operations on the same values in the same order (the taps of
/// [`dense_bilinear_taps`], the warped vector of [`Vectors::warp_products8`], the channels
/// summed ascending from 0), so the bits are the same. The caller has checked the slices,
/// that `j0 + 8 <= h w` and the map limits above.
#[inline(always)]
fn warp_block<V: Vectors, const G: usize>(
    v: V,
    job: &Warp<'_>,
    j0: usize,
    out: &mut [f32],
) -> Result<()> {
    type Lanes = [f32; PIXELS];
    let Warp {
        reference,
        dims,
        source,
        candidates,
        depth,
    } = *job;
    let (w, n) = (dims.width, dims.height * dims.width);
    let c = G * LANES;
    let (wsf, hsf) = (source.width as f32, source.height as f32);
    let (features, hom) = (source.features, source.homography);
    let (rot, trans) = (hom.rot(), hom.trans());
    let inv_c = 1.0 / c as f32;
    let group = |p: usize, g: usize| channel_group(features, c, p, g);
    // `rotate_pixel`'s operations per lane.
    let xs: Lanes = core::array::from_fn(|k| ((j0 + k) % w) as f32);
    let ys: Lanes = core::array::from_fn(|k| ((j0 + k) / w) as f32);
    let rotated: [Lanes; 3] = core::array::from_fn(|r| {
        core::array::from_fn(|k| rot[r][0] * xs[k] + rot[r][1] * ys[k] + rot[r][2])
    });
    // The reference's channels of the eight pixels, channel-major (each one run).
    let mut r = [[[0.0f32; PIXELS]; LANES]; G];
    for (ch, row) in r.iter_mut().flatten().enumerate() {
        if let Some(run) = lanes8(reference, ch * n + j0) {
            *row = *run;
        }
    }
    for l in 0..depth {
        let at = l * n + j0;
        let (Some(offsets), Some(dst)) = (
            lanes8(candidates.offsets, at),
            out.get_mut(at..)
                .and_then(|s| s.first_chunk_mut::<PIXELS>()),
        ) else {
            return Err(ShapeError::Overflow.into());
        };
        let mut ok = [false; PIXELS];
        let mut index = [[0usize; PIXELS]; 4];
        let mut weight = [[0.0f32; PIXELS]; 4];
        for k in 0..PIXELS {
            // `map_rotated`: behind the camera (NaN included) or not finite is no sample.
            let d = offsets[k] + candidates.base;
            let p2 = rotated[2][k] * d + trans[2];
            let u = (rotated[0][k] * d + trans[0]) / p2;
            let v_ = (rotated[1][k] * d + trans[1]) / p2;
            ok[k] = p2 >= MIN_PROJECTED_DEPTH && u.is_finite() && v_.is_finite();
            let (fx, wx, okx) = axis(u, wsf);
            let (fy, wy, oky) = axis(v_, hsf);
            for (a, (&wya, &oya)) in wy.iter().zip(&oky).enumerate() {
                for (b, (&wxb, &oxb)) in wx.iter().zip(&okx).enumerate() {
                    let t = a * 2 + b;
                    let exists = oya && oxb;
                    // (fy + a) ws + fx + b is a whole number below 2^23, so exact.
                    let at = (fy + a as f32) * wsf + (fx + b as f32);
                    let at = if exists { at } else { 0.0 };
                    index[t][k] = crate::math::small_whole_bits(at) as usize;
                    weight[t][k] = if exists { wya * wxb } else { 0.0 };
                }
            }
        }
        let mut dot = [0.0f32; PIXELS];
        for (g, rg) in r.iter().enumerate() {
            let warped: [[f32; LANES]; PIXELS] = core::array::from_fn(|k| {
                let runs = [
                    group(index[0][k], g),
                    group(index[1][k], g),
                    group(index[2][k], g),
                    group(index[3][k], g),
                ];
                v.warp_sum8(
                    runs,
                    [weight[0][k], weight[1][k], weight[2][k], weight[3][k]],
                )
            });
            let by_channel = v.transpose8(&warped);
            for (rc, wc) in rg.iter().zip(&by_channel) {
                for k in 0..PIXELS {
                    dot[k] += rc[k] * wc[k];
                }
            }
        }
        for k in 0..PIXELS {
            dst[k] = if ok[k] { dot[k] * inv_c } else { 0.0 };
        }
    }
    Ok(())
}
