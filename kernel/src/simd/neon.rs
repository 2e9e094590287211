//! NEON variants (aarch64, where NEON is part of the base architecture, so no run-time check
//! is needed). Loads and stores go through `bytemuck` (safe, unaligned), the arithmetic
//! through the safe `core::arch` intrinsics inside `#[target_feature(enable = "neon")]`
//! functions; the `unsafe` blocks are the calls into them.
#![allow(unsafe_code)]

use super::{GemmDims, VectorTask, Vectors};
use core::arch::aarch64::{float32x4_t, vaddq_f32, vdupq_n_f32, vfmaq_f32, vmulq_f32};

/// Lanes of one NEON register of `f32`.
const Q: usize = 4;

/// The NEON kernels (NEON is always present on aarch64).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Neon {
    _checked: (),
}

/// [`super::run_task`] for NEON.
pub(super) fn run_task<T: VectorTask>(task: T) -> T::Output {
    // SAFETY: NEON is mandatory in the aarch64 base architecture that every aarch64 target
    // (and `Isa::Neon.is_available()`, which checks `target_feature = "neon"`) assumes, so
    // the CPU running this has the feature the callee is compiled for. Slices only.
    unsafe { run_task_neon(task) }
}

#[target_feature(enable = "neon")]
fn run_task_neon<T: VectorTask>(task: T) -> T::Output {
    task.run(Neon { _checked: () })
}

impl Vectors for Neon {
    #[inline(always)]
    fn gemm_checked(self, a: &[f32], w: &[f32], bias: &[f32], dims: GemmDims, acc: &mut [f32]) {
        // SAFETY: as in `run_task`: every aarch64 CPU has NEON. Slices only.
        unsafe { gemm_neon(a, w, bias, dims, acc) }
    }

    #[inline(always)]
    fn warp_products8(self, r: &[f32; 8], t: [&[f32; 8]; 4], w: [f32; 4]) -> [f32; 8] {
        // SAFETY: as in `run_task`: every aarch64 CPU has NEON. Arrays only.
        unsafe { warp_products8_neon(r, t, w) }
    }

    #[inline(always)]
    fn warp_sum8(self, t: [&[f32; 8]; 4], w: [f32; 4]) -> [f32; 8] {
        // SAFETY: as in `run_task`: every aarch64 CPU has NEON. Arrays only.
        unsafe { warp_sum8_neon(t, w) }
    }
}

/// [`Vectors::warp_sum8`] in two registers: multiplies and adds in the portable form's
/// order, not fused, so the lanes are its bits.
#[target_feature(enable = "neon")]
#[inline]
fn warp_sum8_neon(t: [&[f32; 8]; 4], w: [f32; 4]) -> [f32; 8] {
    let mut out = [0.0f32; 8];
    for half in 0..2 {
        let at = half * Q;
        let term = |k: usize| vmulq_f32(vdupq_n_f32(w[k]), load4(t[k], at));
        let warped = vaddq_f32(vaddq_f32(vaddq_f32(term(0), term(1)), term(2)), term(3));
        store4(&mut out, at, warped);
    }
    out
}

/// [`Vectors::warp_products8`]: [`warp_sum8_neon`] times `r`, lane by lane.
#[target_feature(enable = "neon")]
#[inline]
fn warp_products8_neon(r: &[f32; 8], t: [&[f32; 8]; 4], w: [f32; 4]) -> [f32; 8] {
    let warped = warp_sum8_neon(t, w);
    let mut out = [0.0f32; 8];
    for half in 0..2 {
        let at = half * Q;
        store4(&mut out, at, vmulq_f32(load4(r, at), load4(&warped, at)));
    }
    out
}

/// [`super::gemm`] in tiles of 8 rows by 8 columns (16 of the 32 vector registers hold
/// accumulators).
#[target_feature(enable = "neon")]
fn gemm_neon(a: &[f32], w: &[f32], bias: &[f32], dims: GemmDims, acc: &mut [f32]) {
    const R: usize = 8;
    const NV: usize = 2;
    let GemmDims {
        row_stride,
        inner,
        rows,
        cols,
    } = dims;
    for n0 in (0..cols).step_by(NV * Q) {
        let b: [float32x4_t; NV] = core::array::from_fn(|v| load4(bias, n0 + v * Q));
        for r0 in (0..rows).step_by(R) {
            let mut a_rows = [&[][..]; R];
            for (r, dst) in a_rows.iter_mut().enumerate() {
                let at = (r0 + r) * row_stride;
                let Some(row) = a.get(at..at + inner) else {
                    return;
                };
                *dst = row;
            }
            let mut t = [b; R];
            for (j, wj) in w.chunks_exact(cols).take(inner).enumerate() {
                let wv: [float32x4_t; NV] = core::array::from_fn(|v| load4(wj, n0 + v * Q));
                for (tr, ar) in t.iter_mut().zip(&a_rows) {
                    let s = vdupq_n_f32(ar.get(j).copied().unwrap_or(0.0));
                    for (x, &wn) in tr.iter_mut().zip(&wv) {
                        *x = vfmaq_f32(*x, s, wn);
                    }
                }
            }
            for (r, tr) in t.iter().enumerate() {
                for (v, &x) in tr.iter().enumerate() {
                    store4(acc, (r0 + r) * cols + n0 + v * Q, x);
                }
            }
        }
    }
}

/// Four values of `v` from `at` (zeros past the end, which the callers' checks rule out).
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

const _: () = assert!(super::GEMM_ROW_BLOCK.is_multiple_of(8) && super::GEMM_COL_BLOCK == 2 * Q);
