//! The NCA / GCA layer's fast path: the same arithmetic as the reference loop in `nca.rs`,
//! laid out for the vector units.
//!
//! Per output pixel:
//! 1. one pass over the input volume's `C_in D` planes samples all nine neighbours there
//!    (each plane's 3x3-plus-offset neighbourhood is read while it is in cache, instead of
//!    nine passes over every plane), branch-free: the four bilinear taps of a neighbour are
//!    always in range (`taps_at` gives unused taps index 0 and weight 0);
//! 2. the depth taps of each candidate without `floorf` (an in-range `tau > -1` truncates);
//! 3. the gathered column in rows of stride `P = round_up(D, 8) + 2`, zero-padded by one
//!    candidate on both sides, so the `(3,1,1)` convolution reads whole vectors;
//! 4. the convolution in blocks of [`CONV_OC_BLOCK`] output channels by 8 or 16 candidates
//!    (`simd::conv_depth_block`, portable or AVX2 + FMA).
//!
//! Without FMA it adds in the reference's order and rounds like it (the portable variant
//! equals the reference up to the `+ 0 * v` of zero-weight taps); with FMA each product is
//! fused into its sum.

use super::{
    NcaVariant, NcaWeights, Neighbour, Plan, SkipAdd, VolumeLayout, DEPTH_TAPS, DEPTH_TAP_FIELDS,
    NEIGHBOURS,
};
use crate::error::{Result, ShapeError};
use crate::simd::{conv_depth_block, CONV_LANES, CONV_OC_BLOCK};

/// Candidates rounded up to whole vector chunks.
pub(super) const fn padded_depth(depth: usize) -> usize {
    depth.div_ceil(CONV_LANES).saturating_mul(CONV_LANES)
}

/// Scratch elements of the fast path (saturating): the weights re-laid out per block
/// `[block][t][g][OB]`, one weight row to dequantise through, nine neighbours' samples
/// `9 C_in D`, the padded column `9 C_in P`, one block's accumulators `OB x round_up(D, 8)`
/// and one neighbour's depth taps `4 D`.
pub(super) const fn fast_scratch_elems(
    in_channels: usize,
    conv_channels: usize,
    depth: usize,
) -> usize {
    let gathered = in_channels.saturating_mul(NEIGHBOURS);
    let row = gathered.saturating_mul(DEPTH_TAPS);
    let blocks = conv_channels.div_ceil(CONV_OC_BLOCK);
    let dp = padded_depth(depth);
    blocks
        .saturating_mul(CONV_OC_BLOCK)
        .saturating_mul(row)
        .saturating_add(row)
        .saturating_add(gathered.saturating_mul(depth))
        .saturating_add(gathered.saturating_mul(dp.saturating_add(2)))
        .saturating_add(CONV_OC_BLOCK.saturating_mul(dp))
        .saturating_add(depth.saturating_mul(DEPTH_TAP_FIELDS))
}

/// The layer's loop over output pixels on the fast path. The caller (`nca_layer`) has
/// validated every length and that `scratch` holds [`fast_scratch_elems`] elements.
#[allow(clippy::too_many_arguments)]
pub(super) fn run(
    plan: &Plan<'_>,
    x: &[f32],
    weights: &NcaWeights<'_>,
    skip: SkipAdd<'_>,
    out: &mut [f32],
    scratch: &mut [f32],
    variant: NcaVariant,
    (gathered, conv_channels): (usize, usize),
) -> Result<()> {
    let isa = variant.isa;
    let p = plan.p;
    let level = plan.level;
    let (h, w, d) = (p.height, p.width, p.depth);
    let plane = h * w;
    let cd = p.in_channels * d;
    let row_len = gathered * DEPTH_TAPS;
    let dp = padded_depth(d);
    let stride = dp + 2;
    let blocks = conv_channels.div_ceil(CONV_OC_BLOCK);
    let short = || ShapeError::ScratchTooSmall {
        need: fast_scratch_elems(p.in_channels, conv_channels, d),
        have: 0,
    };
    let (wts, rest) = scratch
        .split_at_mut_checked(blocks * CONV_OC_BLOCK * row_len)
        .ok_or_else(short)?;
    let (wrow, rest) = rest.split_at_mut_checked(row_len).ok_or_else(short)?;
    let (samples, rest) = rest
        .split_at_mut_checked(NEIGHBOURS * cd)
        .ok_or_else(short)?;
    let (column, rest) = rest
        .split_at_mut_checked(gathered * stride)
        .ok_or_else(short)?;
    let (acc, rest) = rest
        .split_at_mut_checked(CONV_OC_BLOCK * dp)
        .ok_or_else(short)?;
    let depth_taps = rest.get_mut(..d * DEPTH_TAP_FIELDS).ok_or_else(short)?;

    // Weights once per call as [block][t][g][o] (the blob holds [oc][g][t]); the padding
    // channels of the last block are zero.
    wts.fill(0.0);
    for oc in 0..conv_channels {
        weights.conv.dequantize_into(oc * row_len, wrow)?;
        let (blk, o) = (oc / CONV_OC_BLOCK, oc % CONV_OC_BLOCK);
        let base = blk * CONV_OC_BLOCK * row_len;
        for t in 0..DEPTH_TAPS {
            for g in 0..gathered {
                wts[base + (t * gathered + g) * CONV_OC_BLOCK + o] = wrow[g * DEPTH_TAPS + t];
            }
        }
    }
    // The padding of every column row stays zero; only `1..=D` is written per pixel.
    column.fill(0.0);

    let (ho, wo) = p.gather_dims();
    let (_, _, oh, ow) = p.output_dims();
    let out_plane = oh * ow;
    let mut off = [0.0f32; super::OFFSET_CHANNELS];
    for i in 0..ho {
        for j in 0..wo {
            let nbs = plan.neighbours(i, j, &mut off);
            let centre = (p.stride * i) * w + p.stride * j;
            let c_s = level.start.get(centre).copied().unwrap_or(0.0);
            let c_t = level.step.get(centre).copied().unwrap_or(0.0);
            match variant.input {
                VolumeLayout::ChannelFirst => sample_neighbours(&nbs, x, plane, cd, samples),
                VolumeLayout::PixelMajor => sample_neighbours_pixel_major(&nbs, x, cd, samples),
            }
            for (k, nb) in nbs.iter().enumerate() {
                depth_taps_of(nb, c_s, c_t, level.depth_base, d, depth_taps);
                let s_k = &samples[k * cd..(k + 1) * cd];
                for c in 0..p.in_channels {
                    let s_c = &s_k[c * d..(c + 1) * d];
                    let g = c * NEIGHBOURS + k;
                    let col = &mut column[g * stride + 1..g * stride + 1 + d];
                    for (o, dt) in col
                        .iter_mut()
                        .zip(depth_taps.chunks_exact(DEPTH_TAP_FIELDS))
                    {
                        // The indices are integers in 0..D stored as bits (weight 0 where a
                        // tap is unused); the clamp keeps a bad one in range.
                        let a = s_c[(dt[0].to_bits() as usize).min(d - 1)];
                        let b = s_c[(dt[2].to_bits() as usize).min(d - 1)];
                        *o = (dt[1] * a + dt[3] * b) * nb.omega;
                    }
                }
            }
            for blk in 0..blocks {
                let bias: [f32; CONV_OC_BLOCK] = core::array::from_fn(|o| {
                    let oc = blk * CONV_OC_BLOCK + o;
                    weights.bias.and_then(|b| b.get(oc).copied()).unwrap_or(0.0)
                });
                let wb = &wts[blk * CONV_OC_BLOCK * row_len..(blk + 1) * CONV_OC_BLOCK * row_len];
                conv_depth_block(isa, wb, column, (gathered, stride, dp), bias, acc)?;
                for o in 0..CONV_OC_BLOCK {
                    let oc = blk * CONV_OC_BLOCK + o;
                    if oc >= conv_channels {
                        break;
                    }
                    let (oo, y, xo) = if p.up {
                        (oc / 4, 2 * i + (oc % 4) / 2, 2 * j + oc % 2)
                    } else {
                        (oc, i, j)
                    };
                    // Channel-first: candidates a plane apart; pixel-major: contiguous.
                    let (first, step) = match variant.output {
                        VolumeLayout::ChannelFirst => (oo * d * out_plane + y * ow + xo, out_plane),
                        VolumeLayout::PixelMajor => (((y * ow + xo) * p.out_channels + oo) * d, 1),
                    };
                    for (l, &a) in acc[o * dp..o * dp + d].iter().enumerate() {
                        let v = if p.relu && a < 0.0 { 0.0 } else { a };
                        let at = first + l * step;
                        // at < C_out D H W = out_len (oo < C_out, y < H, xo < W).
                        let Some(slot) = out.get_mut(at) else {
                            return Err(ShapeError::Overflow.into());
                        };
                        *slot = v + match skip {
                            SkipAdd::No | SkipAdd::Missing | SkipAdd::Unexpected(_) => 0.0,
                            SkipAdd::From(s) => s.get(at).copied().unwrap_or(0.0),
                            SkipAdd::InPlace => *slot,
                        };
                    }
                }
            }
        }
    }
    Ok(())
}

/// `samples[k C_in D + v]`: neighbour `k`'s bilinear sample of plane `v` of `x`, for every
/// plane in one pass. The taps of every neighbour index inside the plane (unused ones are
/// index 0, weight 0), so the four products are summed without branches, in tap order.
fn sample_neighbours(
    nbs: &[Neighbour; NEIGHBOURS],
    x: &[f32],
    plane: usize,
    cd: usize,
    samples: &mut [f32],
) {
    for (v, sl) in x.chunks_exact(plane).take(cd).enumerate() {
        for (k, nb) in nbs.iter().enumerate() {
            let t = &nb.taps;
            // In range by construction; the clamp lets the bounds check go.
            let at = |n: usize| sl[t[n].0.min(plane - 1)];
            let s = t[0].1 * at(0) + t[1].1 * at(1) + t[2].1 * at(2) + t[3].1 * at(3);
            if let Some(slot) = samples.get_mut(k * cd + v) {
                *slot = s;
            }
        }
    }
}

/// [`sample_neighbours`] from a pixel-major `(h, w, C, D)` volume: each tap's `C D` values
/// are contiguous, so a neighbour's samples are four runs of vector multiply-adds (in tap
/// order, as the channel-first form).
fn sample_neighbours_pixel_major(
    nbs: &[Neighbour; NEIGHBOURS],
    x: &[f32],
    cd: usize,
    samples: &mut [f32],
) {
    for (nb, dst) in nbs.iter().zip(samples.chunks_exact_mut(cd)) {
        let t = &nb.taps;
        let run = |n: usize| x.get(t[n].0 * cd..(t[n].0 + 1) * cd).unwrap_or(&[]);
        let (r0, r1, r2, r3) = (run(0), run(1), run(2), run(3));
        let (w0, w1, w2, w3) = (t[0].1, t[1].1, t[2].1, t[3].1);
        if r0.len() != cd || r1.len() != cd || r2.len() != cd || r3.len() != cd {
            // Taps index inside the map by construction; zeros keep a bad one harmless.
            dst.fill(0.0);
            continue;
        }
        for ((((o, &a), &b), &c), &e) in dst.iter_mut().zip(r0).zip(r1).zip(r2).zip(r3) {
            *o = w0 * a + w1 * b + w2 * c + w3 * e;
        }
    }
}

/// Neighbour `nb`'s depth taps `(index, weight, index, weight)` for every centre candidate
/// `l` (the reference's step 5-6, with the floor of an in-range `tau` taken by truncation).
fn depth_taps_of(nb: &Neighbour, c_s: f32, c_t: f32, base: f32, d: usize, taps: &mut [f32]) {
    let df = d as f32;
    for (l, dt) in taps.chunks_exact_mut(DEPTH_TAP_FIELDS).enumerate() {
        let hyp = c_s + l as f32 * c_t;
        let tau = if d == 1 {
            0.0
        } else {
            (hyp + nb.rho_minus_one * (hyp + base) - nb.start) / nb.step
        };
        // Indices as the bits of a u32 (read back with `to_bits`, no float conversion in the
        // gather); an unused tap is index 0, weight 0.
        dt.copy_from_slice(&[0.0; DEPTH_TAP_FIELDS]);
        if tau.is_finite() && tau > -1.0 && tau < df {
            // floor(tau) for tau in (-1, D): truncation, one less below 0.
            let below = tau < 0.0;
            let t0 = if below { 0 } else { tau as u32 };
            let ft = if below { tau + 1.0 } else { tau - t0 as f32 };
            if !below {
                dt[0] = f32::from_bits(t0);
                dt[1] = 1.0 - ft;
            }
            let next = if below { 0 } else { t0 + 1 };
            if (next as usize) < d {
                dt[2] = f32::from_bits(next);
                dt[3] = ft;
            }
        }
    }
}
