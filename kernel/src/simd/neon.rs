//! NEON variants (aarch64, where NEON is part of the base architecture, so no run-time check
//! is needed). Loads and stores go through `bytemuck` (safe, unaligned), the arithmetic
//! through the safe `core::arch` intrinsics inside a `#[target_feature(enable = "neon")]`
//! function; the one `unsafe` is the call into it.
#![allow(unsafe_code)]

use super::{CONV_LANES, CONV_OC_BLOCK};
use core::arch::aarch64::{float32x4_t, vdupq_n_f32, vfmaq_f32};

/// Four lanes per NEON register, two registers per [`CONV_LANES`] chunk.
const Q: usize = 4;

/// [`super::conv_depth_block`] with NEON fused multiply-adds; the caller has checked the
/// lengths.
pub(super) fn conv_depth_block(
    w: &[f32],
    column: &[f32],
    dims: (usize, usize, usize),
    bias: [f32; CONV_OC_BLOCK],
    acc: &mut [f32],
) {
    // SAFETY: NEON is mandatory in the aarch64 base architecture that every aarch64 target
    // (and `Isa::Neon.is_available()`, which checks `target_feature = "neon"`) assumes, so
    // the CPU running this has the feature the callee is compiled for. The callee touches
    // memory only through slices.
    unsafe { conv_depth_block_neon(w, column, dims, bias, acc) }
}

#[target_feature(enable = "neon")]
fn conv_depth_block_neon(
    w: &[f32],
    column: &[f32],
    (g_count, stride, dp): (usize, usize, usize),
    bias: [f32; CONV_OC_BLOCK],
    acc: &mut [f32],
) {
    let b = [
        vdupq_n_f32(bias[0]),
        vdupq_n_f32(bias[1]),
        vdupq_n_f32(bias[2]),
        vdupq_n_f32(bias[3]),
    ];
    for l0 in (0..dp).step_by(CONV_LANES) {
        // Eight accumulators: four output channels by two registers of four candidates.
        let mut lo = b;
        let mut hi = b;
        for t in 0..3 {
            for g in 0..g_count {
                let base = g * stride + l0 + t;
                let v0 = load4(column, base);
                let v1 = load4(column, base + Q);
                let at = (t * g_count + g) * CONV_OC_BLOCK;
                for o in 0..CONV_OC_BLOCK {
                    let wo = vdupq_n_f32(w.get(at + o).copied().unwrap_or(0.0));
                    lo[o] = vfmaq_f32(lo[o], wo, v0);
                    hi[o] = vfmaq_f32(hi[o], wo, v1);
                }
            }
        }
        for o in 0..CONV_OC_BLOCK {
            store4(acc, o * dp + l0, lo[o]);
            store4(acc, o * dp + l0 + Q, hi[o]);
        }
    }
}

/// Four values of `v` from `at` (zeros past the end, which the caller's checks rule out).
#[inline(always)]
fn load4(v: &[f32], at: usize) -> float32x4_t {
    let mut lanes = [0.0f32; Q];
    if let Some(src) = v.get(at..at + Q) {
        lanes.copy_from_slice(src);
    }
    bytemuck::cast(lanes)
}

/// Store four lanes at `acc[at..at + 4]` (dropped if out of range).
#[inline(always)]
fn store4(acc: &mut [f32], at: usize, v: float32x4_t) {
    let lanes: [f32; Q] = bytemuck::cast(v);
    if let Some(dst) = acc.get_mut(at..at + Q) {
        dst.copy_from_slice(&lanes);
    }
}

const _: () = assert!(
    CONV_OC_BLOCK == 4,
    "conv_depth_block_neon spells out four bias lanes"
);
const _: () = assert!(CONV_LANES == 2 * Q, "two NEON registers per chunk");
