//! AVX2 + FMA variants (x86-64). The only module of the kernel with `unsafe` on this
//! architecture: entering code compiled with `#[target_feature(enable = "avx2,fma")]` from
//! code compiled without it. Loads and stores go through `bytemuck` (safe, unaligned), the
//! arithmetic through the safe `core::arch` intrinsics inside target-feature functions.
#![allow(unsafe_code)]

use super::{GemmDims, VectorTask, Vectors};
use core::arch::x86_64::{__m256, _mm256_add_ps, _mm256_fmadd_ps, _mm256_mul_ps, _mm256_set1_ps};

/// Lanes of one AVX register of `f32`.
const L: usize = 8;

/// Proof that the running CPU has AVX2 and FMA: made only inside [`run_task_avx2`], which
/// runs only after that check, and handed to the task's kernels.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Avx2Fma {
    _checked: (),
}

/// [`super::run_task`] for AVX2 + FMA: the task compiled with both features.
pub(super) fn run_task<T: VectorTask>(task: T) -> T::Output {
    // SAFETY: `super::run_task` calls this only after `Isa::Avx2Fma.checked()` succeeded,
    // which holds only when the running CPU reports AVX2 and FMA (run-time detection with
    // `std`, the compile-time target features without), so the callee runs on a CPU with
    // the features it is compiled for. It touches memory only through safe slices.
    unsafe { run_task_avx2(task) }
}

#[target_feature(enable = "avx2,fma")]
fn run_task_avx2<T: VectorTask>(task: T) -> T::Output {
    task.run(Avx2Fma { _checked: () })
}

impl Vectors for Avx2Fma {
    #[inline(always)]
    fn gemm_checked(self, a: &[f32], w: &[f32], bias: &[f32], dims: GemmDims, acc: &mut [f32]) {
        // SAFETY: `self` exists, so we are inside `run_task_avx2` on a CPU with AVX2 and FMA
        // (the token is made nowhere else and tasks do not keep it past `run`). Slices only.
        unsafe { gemm_avx2(a, w, bias, dims, acc) }
    }

    #[inline(always)]
    fn warp_products8(self, r: &[f32; 8], t: [&[f32; 8]; 4], w: [f32; 4]) -> [f32; 8] {
        // SAFETY: as in `gemm_checked`: the token proves AVX2 and FMA. Arrays only.
        unsafe { warp_products8_avx2(r, t, w) }
    }
}

/// [`Vectors::warp_products8`] in one register: multiplies and adds in the portable form's
/// order, not fused, so the lanes are its bits.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn warp_products8_avx2(r: &[f32; 8], t: [&[f32; 8]; 4], w: [f32; 4]) -> [f32; 8] {
    let v = |a: &[f32; 8]| -> __m256 { bytemuck::cast(*a) };
    let term = |k: usize| _mm256_mul_ps(_mm256_set1_ps(w[k]), v(t[k]));
    let warped = _mm256_add_ps(
        _mm256_add_ps(_mm256_add_ps(term(0), term(1)), term(2)),
        term(3),
    );
    bytemuck::cast(_mm256_mul_ps(v(r), warped))
}

/// [`super::gemm`]: tiles of 4 rows by 16 columns when the columns allow, else 8 by 8 (eight
/// accumulator registers either way, enough to keep two FMA pipes busy through their
/// latency, with registers left for the weights and the broadcast).
#[target_feature(enable = "avx2,fma")]
fn gemm_avx2(a: &[f32], w: &[f32], bias: &[f32], dims: GemmDims, acc: &mut [f32]) {
    if dims.cols.is_multiple_of(2 * L) {
        gemm_tiles::<4, 2>(a, w, bias, dims, acc);
    } else {
        gemm_tiles::<8, 1>(a, w, bias, dims, acc);
    }
}

/// Tiles of `R` rows by `NV` registers of columns; `R` divides the rows and `NV L` the
/// columns (the callers' blocks).
#[target_feature(enable = "avx2,fma")]
#[inline]
fn gemm_tiles<const R: usize, const NV: usize>(
    a: &[f32],
    w: &[f32],
    bias: &[f32],
    dims: GemmDims,
    acc: &mut [f32],
) {
    let GemmDims {
        row_stride,
        inner,
        rows,
        cols,
    } = dims;
    for n0 in (0..cols).step_by(NV * L) {
        let b: [__m256; NV] = core::array::from_fn(|v| load8(bias, n0 + v * L));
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
                let wv: [__m256; NV] = core::array::from_fn(|v| load8(wj, n0 + v * L));
                for (tr, ar) in t.iter_mut().zip(&a_rows) {
                    let s = _mm256_set1_ps(ar.get(j).copied().unwrap_or(0.0));
                    for (x, &wn) in tr.iter_mut().zip(&wv) {
                        *x = _mm256_fmadd_ps(s, wn, *x);
                    }
                }
            }
            for (r, tr) in t.iter().enumerate() {
                for (v, &x) in tr.iter().enumerate() {
                    store8(acc, (r0 + r) * cols + n0 + v * L, x);
                }
            }
        }
    }
}

/// Eight values of `v` from index `at` as a vector (zeros past the slice's end, which the
/// callers' length checks rule out).
#[inline(always)]
fn load8(v: &[f32], at: usize) -> __m256 {
    let mut lanes = [0.0f32; L];
    if let Some(src) = v.get(at..at + L) {
        lanes.copy_from_slice(src);
    }
    bytemuck::cast(lanes)
}

/// Store eight lanes at `acc[at..at + 8]` (dropped if out of range, which the callers'
/// length checks rule out).
#[inline(always)]
fn store8(acc: &mut [f32], at: usize, v: __m256) {
    let lanes: [f32; L] = bytemuck::cast(v);
    if let Some(dst) = acc.get_mut(at..at + L) {
        dst.copy_from_slice(&lanes);
    }
}

const _: () = assert!(super::GEMM_ROW_BLOCK.is_multiple_of(8) && super::GEMM_COL_BLOCK == L);
