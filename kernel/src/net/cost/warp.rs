//! The warp + correlation's fast path: [`super::warp_similarity`] on a pixel-major source
//! `(hs, ws, C)`, run inside the chosen instruction set's task.
//!
//! The reference loop reads each of a tap's `C` channels from its own plane (`4 C` scattered
//! loads per candidate); here a tap's channels are one contiguous run, so the warped vector
//! is four runs of vector multiply-adds and its product with the reference pixel's channels
//! one more ([`Vectors::warp_products8`], eight channels a register). Other channel counts
//! (none the network uses) stay on the reference loop, which reads either layout.
//!
//! Sums keep the reference's order (the taps in order per channel, then the channels
//! ascending from 0), so every variant gives the reference's bits.

use super::{Candidates, Source};
use crate::error::{Result, ShapeError};
use crate::ops::sample::{dense_bilinear_taps, MapDims};
use crate::simd::{run_task, Isa, VectorTask, Vectors};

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
    let zeros = [0.0f32; LANES];
    // Group `g` of a tap's channels (zeros for an index past the map, which the clamp
    // rules out).
    let group = |p: usize, g: usize| -> &[f32; LANES] {
        features
            .get(p * c + g * LANES..)
            .and_then(|s| s.first_chunk::<LANES>())
            .unwrap_or(&zeros)
    };
    for y in 0..h {
        for x in 0..w {
            let rotated = hom.rotate_pixel(x as f32, y as f32);
            let j = y * w + x;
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
    }
    Ok(())
}
