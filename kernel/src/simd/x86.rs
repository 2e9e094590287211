//! AVX2 + FMA variants (x86-64). The only module of the kernel with `unsafe`: calling a
//! `#[target_feature]` function from code compiled without the feature. Loads and stores go
//! through `bytemuck` (safe, unaligned), the arithmetic through the safe `core::arch`
//! intrinsics.
#![allow(unsafe_code)]

use super::{CONV_LANES, CONV_OC_BLOCK};
use core::arch::x86_64::{__m256, _mm256_fmadd_ps, _mm256_set1_ps};

/// [`super::conv_depth_block`] with AVX2 + FMA; the caller has checked the lengths and that
/// the CPU has both features (`Isa::Avx2Fma.checked()`).
pub(super) fn conv_depth_block(
    w: &[f32],
    column: &[f32],
    dims: (usize, usize, usize),
    bias: [f32; CONV_OC_BLOCK],
    acc: &mut [f32],
) {
    // SAFETY: `super::conv_depth_block` reaches this only through `Isa::Avx2Fma.checked()`,
    // which succeeds only when the running CPU reports AVX2 and FMA (run-time detection with
    // `std`, the compile-time target features without), so the target-feature function runs
    // on a CPU that has the features it was compiled for. It touches memory only through
    // slices (no raw pointers).
    unsafe { conv_depth_block_avx2(w, column, dims, bias, acc) }
}

/// Eight candidates of `v` from index `at` as a vector (zeros past the slice's end, which the
/// caller's length checks rule out).
#[inline(always)]
fn load8(v: &[f32], at: usize) -> __m256 {
    let mut lanes = [0.0f32; CONV_LANES];
    if let Some(src) = v.get(at..at + CONV_LANES) {
        lanes.copy_from_slice(src);
    }
    bytemuck::cast(lanes)
}

#[target_feature(enable = "avx2,fma")]
fn conv_depth_block_avx2(
    w: &[f32],
    column: &[f32],
    (g_count, stride, dp): (usize, usize, usize),
    bias: [f32; CONV_OC_BLOCK],
    acc: &mut [f32],
) {
    let b = [
        _mm256_set1_ps(bias[0]),
        _mm256_set1_ps(bias[1]),
        _mm256_set1_ps(bias[2]),
        _mm256_set1_ps(bias[3]),
    ];
    let mut l0 = 0;
    // Two chunks of eight candidates per pass when there are (8 accumulators, 2 loads and
    // 4 broadcasts per 8 FMAs), then one.
    while l0 + 2 * CONV_LANES <= dp {
        let mut a0 = b;
        let mut a1 = b;
        for t in 0..3 {
            for g in 0..g_count {
                let base = g * stride + l0 + t;
                let v0 = load8(column, base);
                let v1 = load8(column, base + CONV_LANES);
                let at = (t * g_count + g) * CONV_OC_BLOCK;
                for o in 0..CONV_OC_BLOCK {
                    let wo = _mm256_set1_ps(w.get(at + o).copied().unwrap_or(0.0));
                    a0[o] = _mm256_fmadd_ps(wo, v0, a0[o]);
                    a1[o] = _mm256_fmadd_ps(wo, v1, a1[o]);
                }
            }
        }
        for o in 0..CONV_OC_BLOCK {
            store8(acc, o * dp + l0, a0[o]);
            store8(acc, o * dp + l0 + CONV_LANES, a1[o]);
        }
        l0 += 2 * CONV_LANES;
    }
    while l0 < dp {
        let mut a0 = b;
        for t in 0..3 {
            for g in 0..g_count {
                let v0 = load8(column, g * stride + l0 + t);
                let at = (t * g_count + g) * CONV_OC_BLOCK;
                for (o, a) in a0.iter_mut().enumerate() {
                    let wo = _mm256_set1_ps(w.get(at + o).copied().unwrap_or(0.0));
                    *a = _mm256_fmadd_ps(wo, v0, *a);
                }
            }
        }
        for (o, a) in a0.iter().enumerate() {
            store8(acc, o * dp + l0, *a);
        }
        l0 += CONV_LANES;
    }
}

/// Store eight lanes at `acc[at..at + 8]` (dropped if out of range, which the caller's length
/// checks rule out).
#[inline(always)]
fn store8(acc: &mut [f32], at: usize, v: __m256) {
    let lanes: [f32; CONV_LANES] = bytemuck::cast(v);
    if let Some(dst) = acc.get_mut(at..at + CONV_LANES) {
        dst.copy_from_slice(&lanes);
    }
}
const _: () = assert!(
    CONV_OC_BLOCK == 4,
    "conv_depth_block_avx2 spells out four bias lanes"
);
