//! The NCA / GCA layer's fast path: the same arithmetic as the reference loop in `nca.rs`,
//! laid out for the vector units and written once over [`Vectors`] (run inside the chosen
//! instruction set's target-feature function by [`run_task`], so its loops are vectorised for
//! that instruction set).
//!
//! The `(3,1,1)` convolution of one output pixel is a small matrix product. With the gathered
//! column stored candidate-major, `column[(l + 1) G + k C + c]` (`G = 9 C` gathered channels
//! per candidate, neighbour `k` and input channel `c` inside, one zero candidate in front and
//! zeros behind), the three depth taps of candidate `l` are the `3 G` consecutive values from
//! `l G`: row `l` of a matrix whose rows overlap by `2 G`. The layer is then
//! `out[l][n] = bias[n] + sum_{j < 3 G} column[l G + j] W[j][n]` ([`crate::simd::gemm`]),
//! register-blocked along the candidates and the output channels, with the weights
//! re-laid out once per call as `W[t G + k C + c][n]`.
//!
//! Per output pixel:
//! 1. the nine neighbours' bilinear samples of the input volume, per neighbour `D` rows of
//!    `C` channels (candidate-major, with a zero row before and after): on a pixel-major
//!    `(h, w, D, C)` input each tap is one contiguous run; on a channel-first input (the first
//!    layer, when the caller cannot give it pixel-major) one pass over the `C D` planes samples
//!    all nine neighbours there;
//! 2. each candidate's depth taps with a float-only floor (no `floorf`, no saturating cast, so
//!    the loop vectorises), as a row into the padded samples and two weights with `omega`
//!    folded in; taps past either end read the zero rows, so the interpolation has no branches;
//! 3. the interpolation writes the column: per candidate and neighbour, `C` channels at once
//!    (a copy per channel count the network uses);
//! 4. the GEMM (a dot product per candidate for a one-channel conv), then bias, ReLU and skip
//!    per output in the output's layout (an up layer's GEMM columns are ordered
//!    sub-pixel-major, so each sub-pixel's channels are one run).
//!
//! Rounding differs from the reference by reassociation only (`omega` is multiplied into the
//! depth weights rather than into their sum; the FMA variants fuse the products; the
//! one-channel dot product sums in eight partial sums).

use super::{
    NcaVariant, NcaWeights, Neighbour, Plan, SkipAdd, VolumeLayout, DEPTH_TAPS, NEIGHBOURS,
};
use crate::error::{Result, ShapeError};
use crate::ops::volume::{VolumeElement, VolumeFormat};
use crate::simd::{
    gemm, run_task, GemmDims, Portable, VectorTask, Vectors, GEMM_COL_BLOCK, GEMM_ROW_BLOCK,
};

/// `n` rounded up to a multiple of `block` (saturating).
const fn round_up(n: usize, block: usize) -> usize {
    n.div_ceil(block).saturating_mul(block)
}

/// Scratch elements of the fast path (saturating): the GEMM weights `3 G x N` and bias `N`
/// (`N` the conv channels rounded up to [`GEMM_COL_BLOCK`]), one weight row `3 G` to
/// dequantise through, the nine neighbours' padded samples `9 (D + 2) C`, the padded column
/// `(D' + 2) G` (`D'` the candidates rounded up to [`GEMM_ROW_BLOCK`]), the accumulators
/// `D' N` and one neighbour's depth taps `3 D`.
pub(super) const fn fast_scratch_elems(
    in_channels: usize,
    conv_channels: usize,
    depth: usize,
) -> usize {
    let gathered = in_channels.saturating_mul(NEIGHBOURS);
    let inner = gathered.saturating_mul(DEPTH_TAPS);
    let cols = round_up(conv_channels, GEMM_COL_BLOCK);
    let rows = round_up(depth, GEMM_ROW_BLOCK);
    inner
        .saturating_mul(cols)
        .saturating_add(cols)
        .saturating_add(inner)
        .saturating_add(
            NEIGHBOURS
                .saturating_mul(depth.saturating_add(2))
                .saturating_mul(in_channels),
        )
        .saturating_add(rows.saturating_add(2).saturating_mul(gathered))
        .saturating_add(rows.saturating_mul(cols))
        .saturating_add(depth.saturating_mul(TAP_FIELDS))
}

/// Values per candidate in the depth-tap table: the sample row, its weight and the next
/// row's weight.
const TAP_FIELDS: usize = 3;

/// The layer's loop over output pixels on the fast path. The caller (`nca_layer`) has
/// validated every length and that `scratch` holds [`fast_scratch_elems`] elements.
#[allow(clippy::too_many_arguments)]
pub(super) fn run<I: VolumeElement, O: VolumeElement>(
    plan: &Plan<'_>,
    x: &[I],
    weights: &NcaWeights<'_>,
    skip: SkipAdd<'_, O>,
    out: &mut [O],
    scratch: &mut [f32],
    variant: NcaVariant,
    (gathered, conv_channels): (usize, usize),
) -> Result<()> {
    let task = FastLayer {
        plan,
        x,
        weights,
        skip,
        out,
        scratch,
        variant,
        gathered,
        conv_channels,
    };
    run_task(variant.isa, task)?
}

/// One call of the layer, as a [`VectorTask`].
struct FastLayer<'l, 'a, I, O> {
    plan: &'l Plan<'a>,
    x: &'l [I],
    weights: &'l NcaWeights<'a>,
    skip: SkipAdd<'l, O>,
    out: &'l mut [O],
    scratch: &'l mut [f32],
    variant: NcaVariant,
    gathered: usize,
    conv_channels: usize,
}

impl<I: VolumeElement, O: VolumeElement> VectorTask for FastLayer<'_, '_, I, O> {
    type Output = Result<()>;

    #[inline(always)]
    fn run<V: Vectors>(self, v: V) -> Result<()> {
        layer(v, self)
    }
}

/// The layer on the kernels of `v` (module docs).
#[inline(always)]
fn layer<V: Vectors, I: VolumeElement, O: VolumeElement>(
    v: V,
    task: FastLayer<'_, '_, I, O>,
) -> Result<()> {
    let FastLayer {
        plan,
        x,
        weights,
        skip,
        out,
        scratch,
        variant,
        gathered,
        conv_channels,
    } = task;
    let p = plan.p;
    let level = plan.level;
    let (h, w, d) = (p.height, p.width, p.depth);
    let c_in = p.in_channels;
    let plane = h * w;
    let inner = gathered * DEPTH_TAPS;
    let cols = round_up(conv_channels, GEMM_COL_BLOCK);
    let rows = round_up(d, GEMM_ROW_BLOCK);
    let sample_len = (d + 2) * c_in;
    let short = || ShapeError::ScratchTooSmall {
        need: fast_scratch_elems(c_in, conv_channels, d),
        have: 0,
    };
    let mut rest = scratch;
    let mut take = |n: usize| -> Result<&mut [f32]> {
        let (head, tail) = core::mem::take(&mut rest)
            .split_at_mut_checked(n)
            .ok_or_else(short)?;
        rest = tail;
        Ok(head)
    };
    let wts = take(inner * cols)?;
    let bias = take(cols)?;
    let wrow = take(inner)?;
    let samples = take(NEIGHBOURS * sample_len)?;
    let column = take((rows + 2) * gathered)?;
    let acc = take(rows * cols)?;
    let taps = take(d * TAP_FIELDS)?;

    // GEMM weights once per call: row t G + k C + c (the blob's input channel c * 9 + k,
    // tap t), column n; an up layer's conv channel o * 4 + q goes to column q C_out + o so
    // each sub-pixel q's channels are one run. Padding columns stay zero.
    wts.fill(0.0);
    bias.fill(0.0);
    for oc in 0..conv_channels {
        weights.conv.dequantize_into(oc * inner, wrow)?;
        let n = if p.up {
            (oc % 4) * p.out_channels + oc / 4
        } else {
            oc
        };
        for (g_ref, taps3) in wrow.chunks_exact(DEPTH_TAPS).enumerate() {
            let (c, k) = (g_ref / NEIGHBOURS, g_ref % NEIGHBOURS);
            for (t, &wt) in taps3.iter().enumerate() {
                if let Some(slot) = wts.get_mut((t * gathered + k * c_in + c) * cols + n) {
                    *slot = wt;
                }
            }
        }
        if let Some(slot) = bias.get_mut(n) {
            *slot = weights.bias.and_then(|b| b.get(oc).copied()).unwrap_or(0.0);
        }
    }
    // A one-channel conv (the logit layer) is a dot product per candidate: its weights as
    // one contiguous row, so it skips the GEMM's seven padding columns.
    let single = conv_channels == 1;
    if single {
        for (j, slot) in wrow.iter_mut().enumerate() {
            *slot = wts.get(j * cols).copied().unwrap_or(0.0);
        }
    }
    // The padding rows of the samples and the column stay zero; only the candidates'
    // rows are written per pixel.
    samples.fill(0.0);
    column.fill(0.0);
    let dims = GemmDims {
        row_stride: gathered,
        inner,
        rows,
        cols,
    };
    let (tap_rows, tap_weights) = taps.split_at_mut(d);
    let (tap_lo, tap_hi) = tap_weights.split_at_mut(d);

    let (ho, wo) = p.gather_dims();
    let (_, _, oh, ow) = p.output_dims();
    let out_plane = oh * ow;
    let sub_pixels = if p.up { 4 } else { 1 };
    let out_channels = p.out_channels;
    let mut off = [0.0f32; super::OFFSET_CHANNELS];
    for i in 0..ho {
        for j in 0..wo {
            let nbs = plan.neighbours(v, i, j, &mut off);
            let centre = (p.stride * i) * w + p.stride * j;
            let c_s = level.start.get(centre).copied().unwrap_or(0.0);
            let c_t = level.step.get(centre).copied().unwrap_or(0.0);
            match variant.input {
                VolumeLayout::ChannelFirst => {
                    sample_channel_first(&nbs, x, plane, (c_in, d), samples)
                }
                VolumeLayout::PixelMajor => sample_pixel_major(v, &nbs, x, (c_in, d), samples),
            }
            for (k, (nb, s_k)) in nbs.iter().zip(samples.chunks_exact(sample_len)).enumerate() {
                depth_taps(nb, (c_s, c_t, level.depth_base), tap_rows, tap_lo, tap_hi);
                interpolate(v, s_k, (tap_rows, tap_lo, tap_hi), (c_in, d), k, column);
            }
            if single {
                let b = bias.first().copied().unwrap_or(0.0);
                dot_rows(column, wrow, b, dims, d, acc);
            } else {
                gemm(v, column, wts, bias, dims, acc)?;
            }
            for (l, row) in acc.chunks_exact(cols).take(d).enumerate() {
                for q in 0..sub_pixels {
                    let (y, xo) = if p.up {
                        (2 * i + q / 2, 2 * j + q % 2)
                    } else {
                        (i, j)
                    };
                    let vals = row
                        .get(q * out_channels..(q + 1) * out_channels)
                        .ok_or(ShapeError::Overflow)?;
                    let emit = |slot: &mut O, at: usize, a: f32| {
                        let v = if p.relu && a < 0.0 { 0.0 } else { a };
                        let skipped = match skip {
                            SkipAdd::No | SkipAdd::Missing | SkipAdd::Unexpected(_) => 0.0,
                            SkipAdd::From(s) => s.get(at).map_or(0.0, |v| v.to_f32()),
                            SkipAdd::InPlace => slot.to_f32(),
                        };
                        *slot = O::from_f32(v + skipped);
                    };
                    match variant.output {
                        VolumeLayout::PixelMajor => {
                            // One run of C_out channels at ((y, x), l).
                            let at = ((y * ow + xo) * d + l) * out_channels;
                            let dst = out
                                .get_mut(at..at + out_channels)
                                .ok_or(ShapeError::Overflow)?;
                            emit_stored(v, dst, vals, skip, at, p.relu)?;
                        }
                        VolumeLayout::ChannelFirst => {
                            for (o, &a) in vals.iter().enumerate() {
                                let at = (o * d + l) * out_plane + y * ow + xo;
                                // at < C_out D H W = out_len (o < C_out, y < H, xo < W).
                                let slot = out.get_mut(at).ok_or(ShapeError::Overflow)?;
                                emit(slot, at, a);
                            }
                        }
                    }
                }
            }
        }
    }
    Ok(())
}

/// [`emit_run`] into a stored run: an `f32` run as it is, an `f16` run through eight-lane
/// conversions ([`emit_run_f16`]).
#[inline(always)]
fn emit_stored<V: Vectors, O: VolumeElement>(
    v: V,
    dst: &mut [O],
    vals: &[f32],
    skip: SkipAdd<'_, O>,
    at: usize,
    relu: bool,
) -> Result<()> {
    // The casts are to the element's own bits (same size and alignment), so they succeed.
    let cast = |_| ShapeError::Overflow;
    match O::FORMAT {
        VolumeFormat::F32 => {
            let dst: &mut [f32] = bytemuck::try_cast_slice_mut(dst).map_err(cast)?;
            emit_run(dst, vals, recast(skip)?, at, relu);
        }
        VolumeFormat::F16 => {
            let dst: &mut [u16] = bytemuck::try_cast_slice_mut(dst).map_err(cast)?;
            emit_run_f16(v, dst, vals, recast(skip)?, at, relu);
        }
    }
    Ok(())
}

/// `skip` with its volume seen as elements of type `B` (the same bits).
fn recast<A: bytemuck::Pod, B: bytemuck::Pod>(skip: SkipAdd<'_, A>) -> Result<SkipAdd<'_, B>> {
    Ok(match skip {
        SkipAdd::From(s) => {
            SkipAdd::From(bytemuck::try_cast_slice(s).map_err(|_| ShapeError::Overflow)?)
        }
        SkipAdd::InPlace => SkipAdd::InPlace,
        SkipAdd::No => SkipAdd::No,
        SkipAdd::Missing => SkipAdd::Missing,
        SkipAdd::Unexpected(n) => SkipAdd::Unexpected(n),
    })
}

/// [`emit_run`] into an `f16` run (as bits): the same sum in `f32`, the skip widened first,
/// each value rounded once as it is stored, eight at a time. A skip too short for the run
/// (the caller checked it is not) adds zeros.
#[inline(always)]
fn emit_run_f16<V: Vectors>(
    v: V,
    dst: &mut [u16],
    vals: &[f32],
    skip: SkipAdd<'_, u16>,
    at: usize,
    relu: bool,
) {
    let act = |a: f32| if relu && a < 0.0 { 0.0 } else { a };
    let widen1 = |b: u16| half::f16::from_bits(b).to_f32();
    let n = dst.len().min(vals.len());
    let (Some(dst), Some(vals)) = (dst.get_mut(..n), vals.get(..n)) else {
        return;
    };
    let from = match skip {
        SkipAdd::From(s) => s.get(at..at + n),
        _ => None,
    };
    let in_place = matches!(skip, SkipAdd::InPlace);
    let (d8, d_tail) = dst.as_chunks_mut::<8>();
    let (v8, v_tail) = vals.as_chunks::<8>();
    for (q, (d, a)) in d8.iter_mut().zip(v8).enumerate() {
        let b = match from.and_then(|f| f.get(8 * q..).and_then(|r| r.first_chunk::<8>())) {
            Some(bits) => v.widen_f16x8(bits),
            None if in_place => v.widen_f16x8(d),
            None => [0.0; 8],
        };
        let sum: [f32; 8] = core::array::from_fn(|c| act(a[c]) + b[c]);
        *d = v.narrow_f16x8(&sum);
    }
    let done = 8 * d8.len();
    for (k, (d, &a)) in d_tail.iter_mut().zip(v_tail).enumerate() {
        let b = match (from, in_place) {
            (Some(f), _) => f.get(done + k).map_or(0.0, |&x| widen1(x)),
            (None, true) => widen1(*d),
            (None, false) => 0.0,
        };
        *d = <half::f16 as VolumeElement>::from_f32(act(a) + b).to_bits();
    }
}

/// One run of output channels in a pixel-major output, `dst = act(vals) + skip` with the
/// skip's run at `at`: the cases are told apart once per run rather than per channel, so
/// each loop is a plain vector loop. A skip shorter than the output (the caller checked it
/// is not) adds zeros, as the per-element form does.
#[inline(always)]
fn emit_run(dst: &mut [f32], vals: &[f32], skip: SkipAdd<'_, f32>, at: usize, relu: bool) {
    let act = |a: f32| if relu && a < 0.0 { 0.0 } else { a };
    match skip {
        SkipAdd::From(s) => match s.get(at..at + dst.len()) {
            Some(run) => {
                for ((o, &a), &b) in dst.iter_mut().zip(vals).zip(run) {
                    *o = act(a) + b;
                }
            }
            None => {
                for (n, (o, &a)) in dst.iter_mut().zip(vals).enumerate() {
                    *o = act(a) + s.get(at + n).copied().unwrap_or(0.0);
                }
            }
        },
        SkipAdd::InPlace => {
            for (o, &a) in dst.iter_mut().zip(vals) {
                *o += act(a);
            }
        }
        SkipAdd::No | SkipAdd::Missing | SkipAdd::Unexpected(_) => {
            for (o, &a) in dst.iter_mut().zip(vals) {
                *o = act(a);
            }
        }
    }
}

/// The one-column GEMM: `acc[l N] = bias + a_l . w` for the first `d` rows `a_l` (overlapping
/// as [`gemm`]'s), each dot product in eight partial sums and a tail sum (the one
/// reassociation against the GEMM's running sum) so it vectorises.
#[inline(always)]
fn dot_rows(column: &[f32], w: &[f32], bias: f32, dims: GemmDims, d: usize, acc: &mut [f32]) {
    const P: usize = 8;
    let GemmDims {
        row_stride,
        inner,
        cols,
        ..
    } = dims;
    let Some(w) = w.get(..inner) else {
        return;
    };
    for l in 0..d {
        let (Some(a), Some(slot)) = (
            column.get(l * row_stride..l * row_stride + inner),
            acc.get_mut(l * cols),
        ) else {
            return;
        };
        let mut part = [0.0f32; P];
        let (a_blocks, a_tail) = a.as_chunks::<P>();
        let (w_blocks, w_tail) = w.as_chunks::<P>();
        for (ab, wb) in a_blocks.iter().zip(w_blocks) {
            for ((p, &x), &y) in part.iter_mut().zip(ab).zip(wb) {
                *p += x * y;
            }
        }
        // The tail in its own scalar sum: a masked add into `part` would go through the stack.
        let mut tail = 0.0f32;
        for (&x, &y) in a_tail.iter().zip(w_tail) {
            tail += x * y;
        }
        *slot = bias + (part.iter().sum::<f32>() + tail);
    }
}

/// Every neighbour's bilinear sample of every plane `v = c D + l` of a channel-first
/// `(C, D, h, w)` input, in one pass over the planes, into neighbour `k`'s padded rows:
/// `samples[k (D + 2) C + (l + 1) C + c]`. The taps index inside the plane (unused ones are
/// index 0, weight 0), so the four products are summed without branches, in tap order.
#[inline(always)]
fn sample_channel_first<I: VolumeElement>(
    nbs: &[Neighbour; NEIGHBOURS],
    x: &[I],
    plane: usize,
    (c_in, d): (usize, usize),
    samples: &mut [f32],
) {
    let sample_len = (d + 2) * c_in;
    for (v, sl) in x.chunks_exact(plane).take(c_in * d).enumerate() {
        let (c, l) = (v / d, v % d);
        let at = (l + 1) * c_in + c;
        for (k, nb) in nbs.iter().enumerate() {
            let t = &nb.taps;
            // In range by construction; the clamp lets the bounds check go.
            let tap = |n: usize| sl[t[n].0.min(plane - 1)].to_f32();
            let s = t[0].1 * tap(0) + t[1].1 * tap(1) + t[2].1 * tap(2) + t[3].1 * tap(3);
            if let Some(slot) = samples.get_mut(k * sample_len + at) {
                *slot = s;
            }
        }
    }
}

/// [`sample_channel_first`] from a pixel-major `(h, w, D, C)` input: each tap's `D C` values
/// are one contiguous run, so a neighbour's samples are four runs of vector multiply-adds
/// (in tap order, as the channel-first form). An `f16` input is widened eight values at a
/// time on the way.
#[inline(always)]
fn sample_pixel_major<V: Vectors, I: VolumeElement>(
    v: V,
    nbs: &[Neighbour; NEIGHBOURS],
    x: &[I],
    (c_in, d): (usize, usize),
    samples: &mut [f32],
) {
    let cd = c_in * d;
    for (nb, padded) in nbs.iter().zip(samples.chunks_exact_mut((d + 2) * c_in)) {
        let Some(dst) = padded.get_mut(c_in..c_in + cd) else {
            continue;
        };
        let t = &nb.taps;
        let run = |n: usize| x.get(t[n].0 * cd..(t[n].0 + 1) * cd).unwrap_or(&[]);
        let (r0, r1, r2, r3) = (run(0), run(1), run(2), run(3));
        let w = [t[0].1, t[1].1, t[2].1, t[3].1];
        if r0.len() != cd || r1.len() != cd || r2.len() != cd || r3.len() != cd {
            // Taps index inside the map by construction; zeros keep a bad one harmless.
            dst.fill(0.0);
            continue;
        }
        let runs = [r0, r1, r2, r3];
        match I::FORMAT {
            VolumeFormat::F32 => match runs.map(|r| bytemuck::try_cast_slice::<I, f32>(r)) {
                [Ok(a), Ok(b), Ok(c), Ok(e)] => weigh_taps(dst, [a, b, c, e], w),
                _ => dst.fill(0.0),
            },
            VolumeFormat::F16 => match runs.map(|r| bytemuck::try_cast_slice::<I, u16>(r)) {
                [Ok(a), Ok(b), Ok(c), Ok(e)] => weigh_taps_f16(v, dst, [a, b, c, e], w),
                _ => dst.fill(0.0),
            },
        }
    }
}

/// `dst = w0 r0 + w1 r1 + w2 r2 + w3 r3`, element by element, in that order.
#[inline(always)]
fn weigh_taps(dst: &mut [f32], [r0, r1, r2, r3]: [&[f32]; 4], [w0, w1, w2, w3]: [f32; 4]) {
    for ((((o, &a), &b), &c), &e) in dst.iter_mut().zip(r0).zip(r1).zip(r2).zip(r3) {
        *o = w0 * a + w1 * b + w2 * c + w3 * e;
    }
}

/// [`weigh_taps`] of `f16` runs (as bits), each widened eight values at a time.
#[inline(always)]
fn weigh_taps_f16<V: Vectors>(v: V, dst: &mut [f32], r: [&[u16]; 4], w: [f32; 4]) {
    let (d8, d_tail) = dst.as_chunks_mut::<8>();
    let chunks = r.map(|run| run.as_chunks::<8>().0);
    for (q, o) in d8.iter_mut().enumerate() {
        let lanes = |n: usize| chunks[n].get(q).map_or([0.0; 8], |c| v.widen_f16x8(c));
        let (a, b, c, e) = (lanes(0), lanes(1), lanes(2), lanes(3));
        *o = core::array::from_fn(|k| w[0] * a[k] + w[1] * b[k] + w[2] * c[k] + w[3] * e[k]);
    }
    let done = 8 * d8.len();
    let one = |n: usize, k: usize| {
        r[n].get(done + k)
            .map_or(0.0, |&b| half::f16::from_bits(b).to_f32())
    };
    for (k, o) in d_tail.iter_mut().enumerate() {
        *o = w[0] * one(0, k) + w[1] * one(1, k) + w[2] * one(2, k) + w[3] * one(3, k);
    }
}

/// Neighbour `nb`'s depth taps for every centre candidate `l` (the reference's steps 5-6):
/// the padded sample row `rows[l]` (as `u32` bits in an `f32` slot; row `r` holds candidate `r - 1`)
/// and the weights of that row and the next, `omega` folded in.
///
/// The reference's `tau_l = (d'_l + (rho - 1) (d'_l + base) - s_k) / t_k` with
/// `d'_l = s_c + l t_c` is linear in `l`: `tau_l = alpha + l beta` (distributed, so the
/// large `(rho - 1) base` term still meets only the small offsets), a multiply-add per
/// candidate instead of a division. `floor(tau)` of an in-range `tau` comes from the
/// round-to-integer trick ([`crate::math::floor_small`]) in float arithmetic only, so the loop vectorises
/// (a float-to-int cast is saturating in Rust, and LLVM splits it into scalar branches); an
/// out-of-range or non-finite `tau` gets row 0 and weights 0.
#[inline(always)]
fn depth_taps(
    nb: &Neighbour,
    (c_s, c_t, base): (f32, f32, f32),
    rows: &mut [f32],
    lo: &mut [f32],
    hi: &mut [f32],
) {
    let d = rows.len();
    let df = d as f32;
    let inv_step = 1.0 / nb.step;
    let rm1 = nb.rho_minus_one;
    let (alpha, beta) = if d == 1 {
        (0.0, 0.0)
    } else {
        (
            (c_s + rm1 * (c_s + base) - nb.start) * inv_step,
            (c_t + rm1 * c_t) * inv_step,
        )
    };
    // An `i32` counter: its conversion to `f32` is one vector instruction, while a `usize`
    // one is converted lane by lane (AVX2 has no unsigned 64-bit conversion). D < 2^31.
    for (l, ((row, wl), wh)) in (0i32..).zip(rows.iter_mut().zip(lo).zip(hi)) {
        let tau = alpha + l as f32 * beta;
        // NaN fails both comparisons.
        let valid = tau > -1.0 && tau < df;
        let tau = if valid { tau } else { 0.0 };
        // tau is in (-1, D): its floor is in -1..D, the row one above; `tau - floor` is the
        // reference's fraction (`tau - trunc`, or `tau + 1` below 0) to the bit.
        let fl = crate::math::floor_small(tau);
        let ft = tau - fl;
        let omega = if valid { nb.omega } else { 0.0 };
        // The row as integer bits: `r + 2^23` holds `r` in its mantissa (r <= D < 2^23), a
        // float add and a mask instead of a saturating cast, so this stays vectorised.
        *row = f32::from_bits(crate::math::small_whole_bits(fl + 1.0));
        *wl = (1.0 - ft) * omega;
        *wh = ft * omega;
    }
}

/// Neighbour `k`'s part of the column: for each candidate `l`, its `C` channels
/// `column[(l + 1) G + k C + c] = lo[l] s[r][c] + hi[l] s[r + 1][c]` with `r = rows[l]`.
/// The network's channel counts get a copy with `C` fixed, so the per-candidate loop has
/// no loop over channels to set up (at `C = 1` that setup was most of the layer's time).
#[inline(always)]
fn interpolate<V: Vectors>(
    v: V,
    s_k: &[f32],
    taps: (&[f32], &[f32], &[f32]),
    (c_in, d): (usize, usize),
    k: usize,
    column: &mut [f32],
) {
    match c_in {
        1 => interpolate_narrow::<1>(s_k, taps, d, k, column),
        2 => interpolate_narrow::<2>(s_k, taps, d, k, column),
        4 => interpolate_narrow::<4>(s_k, taps, d, k, column),
        8 => interpolate_fixed::<V, 8>(v, s_k, taps, d, k, column),
        16 => interpolate_fixed::<V, 16>(v, s_k, taps, d, k, column),
        32 => interpolate_fixed::<V, 32>(v, s_k, taps, d, k, column),
        _ => interpolate_any(s_k, taps, (c_in, d), k, column),
    }
}

/// [`interpolate_fixed`] for up to four channels (no wider than the baseline's vectors) in
/// a function of its own, so its few pointers stay in registers: inlined into the layer's
/// large loop body they were reloaded from the stack for every candidate, and LLVM left the
/// four-channel lerp as four scalar ones.
#[inline(never)]
fn interpolate_narrow<const C: usize>(
    s_k: &[f32],
    taps: (&[f32], &[f32], &[f32]),
    d: usize,
    k: usize,
    column: &mut [f32],
) {
    // Fewer than eight channels never take `lerp8`, so the portable kernels serve.
    interpolate_fixed::<Portable, C>(Portable, s_k, taps, d, k, column);
}

/// [`interpolate`] for `C` channels known at compile time: the padded samples and this
/// neighbour's place in a column row are checked once, so each candidate costs one bounds
/// check and `2 C` multiply-adds. A multiple of eight channels goes eight at a time through
/// [`Vectors::lerp8`] (the same products and sums): as plain slices, LLVM left that lerp
/// scalar inside the layer's large loop.
#[inline(always)]
fn interpolate_fixed<V: Vectors, const C: usize>(
    v: V,
    s_k: &[f32],
    (rows, lo, hi): (&[f32], &[f32], &[f32]),
    d: usize,
    k: usize,
    column: &mut [f32],
) {
    let gathered = C * NEIGHBOURS;
    let at = k * C;
    let (Some(s_k), Some(col)) = (s_k.get(..(d + 2) * C), column.get_mut(gathered..)) else {
        return;
    };
    if at + C > gathered {
        return;
    }
    for (((dst_row, &row), &a), &b) in col.chunks_exact_mut(gathered).zip(rows).zip(lo).zip(hi) {
        // Rows are 0..=D by construction (row D + 1 is the zero row after them), so the two
        // rows from `r` end inside the `(D + 2) C` samples.
        let r = (row.to_bits() as usize).min(d) * C;
        let (Some(x), Some(dst)) = (s_k.get(r..r + 2 * C), dst_row.get_mut(at..at + C)) else {
            continue;
        };
        let (x0, x1) = x.split_at(C);
        if C.is_multiple_of(8) {
            let ((u8s, _), (w8s, _)) = (x0.as_chunks::<8>(), x1.as_chunks::<8>());
            let (dst8s, _) = dst.as_chunks_mut::<8>();
            for ((o, u), w) in dst8s.iter_mut().zip(u8s).zip(w8s) {
                *o = v.lerp8(a, u, b, w);
            }
        } else {
            for ((o, &u), &w) in dst.iter_mut().zip(x0).zip(x1) {
                *o = a * u + b * w;
            }
        }
    }
}

/// [`interpolate`] for any channel count.
#[inline(always)]
fn interpolate_any(
    s_k: &[f32],
    (rows, lo, hi): (&[f32], &[f32], &[f32]),
    (c_in, d): (usize, usize),
    k: usize,
    column: &mut [f32],
) {
    let gathered = c_in * NEIGHBOURS;
    for (l, ((&row, &a), &b)) in rows.iter().zip(lo).zip(hi).enumerate() {
        // Rows are 0..=D by construction (row D + 1 is the zero row after them).
        let r = (row.to_bits() as usize).min(d);
        let Some(src) = s_k.get(r * c_in..(r + 2) * c_in) else {
            continue;
        };
        let (x0, x1) = src.split_at(c_in);
        let at = (l + 1) * gathered + k * c_in;
        let Some(dst) = column.get_mut(at..at + c_in) else {
            continue;
        };
        for ((o, &u), &v) in dst.iter_mut().zip(x0).zip(x1) {
            *o = a * u + b * v;
        }
    }
}
