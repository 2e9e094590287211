//! Instruction-set variants of the hot loops and the choice between them.
//!
//! Every fast path exists as portable Rust (built for any target, the bare-metal default) and
//! as explicit-SIMD variants isolated per instruction set (`x86` for AVX2 + FMA, `neon` for
//! aarch64). The scalar reference of each operator stays in its own module and is the oracle
//! the variants are tested against (e.g. `kernel/tests/ops_nca.rs`).
//!
//! Two pieces make a variant:
//! - [`Vectors`], the small register-blocked kernels written per instruction set (today the
//!   GEMM of the NCA layer's depth convolution, [`gemm`]);
//! - [`VectorTask`] / [`run_task`]: a whole operator written once, generically over
//!   [`Vectors`], and run inside a function compiled for the chosen instruction set
//!   (`#[target_feature]` on x86-64), so the loops around the kernels (gathers,
//!   interpolation, epilogues) are auto-vectorised for the same registers.
//!
//! Choice: [`Isa::best`] picks once per process. With the `std` feature (the host tools) it
//! asks the CPU at run time (AVX2 and FMA, else the portable path) and honours
//! [`ISA_ENV`] (`ADR_MVS_ISA=scalar|portable|avx2|neon`); without it (bare metal) it takes
//! what the target was compiled for (`-C target-feature=+avx2,+fma`, or the portable path).
//! On aarch64 NEON is part of the architecture and always taken. Callers that want a given variant (tests, benchmarks) pass an [`Isa`]; an
//! unavailable one is refused with a typed error, never run.

#[cfg(target_arch = "x86_64")]
mod erfc;
#[cfg(target_arch = "aarch64")]
mod neon;
#[cfg(target_arch = "x86_64")]
mod x86;

use crate::error::{Error, Result, ShapeError};
use core::sync::atomic::{AtomicU8, Ordering};

/// One instruction-set variant of the fast paths.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Isa {
    /// The scalar reference implementation (the oracle; always available).
    Scalar,
    /// The restructured fast path in portable Rust (always available; what LLVM
    /// auto-vectorises for the target's baseline).
    Portable,
    /// The fast path with explicit AVX2 + FMA (x86-64 CPUs that have both).
    Avx2Fma,
    /// The fast path with explicit NEON (aarch64, where NEON is always present).
    Neon,
}

impl Isa {
    /// Every variant, the reference first.
    pub const ALL: [Isa; 4] = [Isa::Scalar, Isa::Portable, Isa::Avx2Fma, Isa::Neon];

    /// The variant's name, as benchmarks and `--profile` print it.
    pub const fn name(self) -> &'static str {
        match self {
            Isa::Scalar => "scalar",
            Isa::Portable => "portable",
            Isa::Avx2Fma => "avx2+fma",
            Isa::Neon => "neon",
        }
    }

    /// Whether this machine can run the variant.
    pub fn is_available(self) -> bool {
        match self {
            Isa::Scalar | Isa::Portable => true,
            Isa::Avx2Fma => avx2_fma_available(),
            Isa::Neon => cfg!(all(target_arch = "aarch64", target_feature = "neon")),
        }
    }

    /// The variants this machine can run, the reference first.
    pub fn available() -> impl Iterator<Item = Isa> {
        Isa::ALL.into_iter().filter(|isa| isa.is_available())
    }

    /// The fastest available variant, decided once and cached.
    pub fn best() -> Isa {
        match BEST.load(Ordering::Relaxed) {
            1 => Isa::Portable,
            2 => Isa::Avx2Fma,
            3 => Isa::Scalar,
            4 => Isa::Neon,
            _ => {
                let best = match requested() {
                    Some(isa) if isa.is_available() => isa,
                    _ if Isa::Avx2Fma.is_available() => Isa::Avx2Fma,
                    _ if Isa::Neon.is_available() => Isa::Neon,
                    _ => Isa::Portable,
                };
                BEST.store(best.code(), Ordering::Relaxed);
                best
            }
        }
    }

    /// The variant called `name` ([`Isa::name`], or `avx2`).
    pub fn from_name(name: &str) -> Option<Isa> {
        match name {
            "scalar" => Some(Isa::Scalar),
            "portable" => Some(Isa::Portable),
            "avx2+fma" | "avx2" => Some(Isa::Avx2Fma),
            "neon" => Some(Isa::Neon),
            _ => None,
        }
    }

    /// `Ok(self)` if available, else `Unsupported` (so an unavailable variant is never run).
    pub(crate) fn checked(self) -> Result<Isa> {
        if self.is_available() {
            Ok(self)
        } else {
            Err(Error::Shape(ShapeError::Unsupported {
                what: "instruction set not available on this CPU",
                got: self.code() as usize,
            }))
        }
    }

    const fn code(self) -> u8 {
        match self {
            Isa::Scalar => 3,
            Isa::Portable => 1,
            Isa::Avx2Fma => 2,
            Isa::Neon => 4,
        }
    }
}

/// [`Isa::best`]'s cache: 0 until decided, then [`Isa::code`].
static BEST: AtomicU8 = AtomicU8::new(0);

/// The environment variable that makes [`Isa::best`] take a given variant (if this CPU has
/// it), e.g. `ADR_MVS_ISA=scalar` to run the whole network on the reference loops.
pub const ISA_ENV: &str = "ADR_MVS_ISA";

#[cfg(feature = "std")]
fn requested() -> Option<Isa> {
    std::env::var(ISA_ENV).ok().and_then(|v| Isa::from_name(&v))
}

#[cfg(not(feature = "std"))]
fn requested() -> Option<Isa> {
    None
}

#[cfg(all(target_arch = "x86_64", feature = "std"))]
fn avx2_fma_available() -> bool {
    std::is_x86_feature_detected!("avx2")
        && std::is_x86_feature_detected!("fma")
        && std::is_x86_feature_detected!("f16c")
}

#[cfg(all(target_arch = "x86_64", not(feature = "std")))]
fn avx2_fma_available() -> bool {
    cfg!(all(
        target_feature = "avx2",
        target_feature = "fma",
        target_feature = "f16c"
    ))
}

#[cfg(not(target_arch = "x86_64"))]
fn avx2_fma_available() -> bool {
    false
}

/// Rows of [`gemm`] are processed in blocks of this many; callers pad the rows to a multiple.
pub(crate) const GEMM_ROW_BLOCK: usize = 8;
/// Columns of [`gemm`] come in whole chunks of this many; callers pad the columns to a
/// multiple.
pub(crate) const GEMM_COL_BLOCK: usize = 8;

/// Sizes of one [`gemm`] call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct GemmDims {
    /// Offset between the starts of consecutive rows of `a` (rows may overlap: the NCA
    /// layer's rows are windows of three gathered candidates, one candidate apart).
    pub(crate) row_stride: usize,
    /// Length `K` of each row of `a` (= rows of `w`).
    pub(crate) inner: usize,
    /// Rows `M` (a multiple of [`GEMM_ROW_BLOCK`]).
    pub(crate) rows: usize,
    /// Columns `N` (a multiple of [`GEMM_COL_BLOCK`]).
    pub(crate) cols: usize,
}

/// The register-blocked kernels of one instruction set. Implementations get lengths already
/// checked by [`gemm`] (and stay memory-safe regardless: safe slice accesses only).
pub(crate) trait Vectors: Copy {
    /// [`gemm`] after its checks.
    fn gemm_checked(self, a: &[f32], w: &[f32], bias: &[f32], dims: GemmDims, acc: &mut [f32]);

    /// Eight `f16` values (as bits) widened to `f32`, exactly.
    #[inline(always)]
    fn widen_f16x8(self, h: &[u16; 8]) -> [f32; 8] {
        h.map(|b| half::f16::from_bits(b).to_f32())
    }

    /// Eight values rounded to `f16` bits as
    /// [`VolumeElement::from_f32`](crate::ops::volume::VolumeElement::from_f32) rounds them
    /// (to nearest, saturating at +-65504, NaN kept as a NaN).
    #[inline(always)]
    fn narrow_f16x8(self, x: &[f32; 8]) -> [u16; 8] {
        use crate::ops::volume::VolumeElement;
        x.map(|v| <half::f16 as VolumeElement>::from_f32(v).to_bits())
    }

    /// Square roots of eight values, each lane [`crate::math::sqrt`]'s bits: every variant's
    /// square root is IEEE's, correctly rounded, so this changes no output. (Per value,
    /// `libm`'s x86-64 `sqrtf` is a legacy-SSE instruction that stalls inside AVX code.)
    #[inline(always)]
    fn sqrt8(self, x: [f32; 8]) -> [f32; 8] {
        x.map(crate::math::sqrt)
    }

    /// `erfc x` of eight values, each lane [`crate::math::erfc`]'s bits (as
    /// [`Vectors::exp8`] for `exp`).
    #[inline(always)]
    fn erfc8(self, x: [f32; 8]) -> [f32; 8] {
        x.map(crate::math::erfc)
    }

    /// `e^x` of eight values, each lane [`crate::math::exp`]'s bits (NaN, infinities and
    /// subnormal results included), so an operator may take its exponentials eight at a time
    /// without changing any output.
    #[inline(always)]
    fn exp8(self, x: [f32; 8]) -> [f32; 8] {
        x.map(crate::math::exp)
    }

    /// `tanh x` of eight values, each lane [`crate::math::tanh`]'s bits (as
    /// [`Vectors::exp8`] for `exp`).
    #[inline(always)]
    fn tanh8(self, x: [f32; 8]) -> [f32; 8] {
        x.map(crate::math::tanh)
    }

    /// `a u + b v` lane by lane, unfused and in that order (the NCA's depth interpolation of
    /// eight channels), so every instruction set gives the same bits. Explicit because LLVM
    /// left the unrolled form scalar inside the layer's large loop.
    #[inline(always)]
    fn lerp8(self, a: f32, u: &[f32; 8], b: f32, v: &[f32; 8]) -> [f32; 8] {
        core::array::from_fn(|c| a * u[c] + b * v[c])
    }

    /// `w0 t[0][c] + w1 t[1][c] + w2 t[2][c] + w3 t[3][c]` lane by lane, in tap order and
    /// without fusing: the warped vector inside [`Vectors::warp_products8`], for callers
    /// that multiply by the reference after a [`Vectors::transpose8`].
    #[inline(always)]
    fn warp_sum8(self, t: [&[f32; 8]; 4], w: [f32; 4]) -> [f32; 8] {
        core::array::from_fn(|c| w[0] * t[0][c] + w[1] * t[1][c] + w[2] * t[2][c] + w[3] * t[3][c])
    }

    /// The 8 x 8 transpose, `out[i][j] = m[j][i]` (moves only, so no bit changes).
    #[inline(always)]
    fn transpose8(self, m: &[[f32; 8]; 8]) -> [[f32; 8]; 8] {
        core::array::from_fn(|i| core::array::from_fn(|j| m[j][i]))
    }

    /// Eight channels of the warp + correlation, `r[c]` times the four taps' weighted sum
    /// `w0 t[0][c] + w1 t[1][c] + w2 t[2][c] + w3 t[3][c]` (in tap order, without fusing), so
    /// every instruction set gives the same bits (the caller sums the lanes in order).
    #[inline(always)]
    fn warp_products8(self, r: &[f32; 8], t: [&[f32; 8]; 4], w: [f32; 4]) -> [f32; 8] {
        let warped = self.warp_sum8(t, w);
        core::array::from_fn(|c| r[c] * warped[c])
    }
}

/// The eight values of `values` from `at`, or `None` where they run past its end: the
/// loads of the operators that put eight pixels in one vector.
#[inline(always)]
pub(crate) fn lanes8(values: &[f32], at: usize) -> Option<&[f32; 8]> {
    values.get(at..).and_then(|s| s.first_chunk())
}

/// `acc[r N + n] = bias[n] + sum_{j < K} a[r S + j] w[j N + n]` for `r < M`, `n < N`, summed
/// in `j` order (one multiply-add per term; fused on the FMA variants). `S` is
/// [`GemmDims::row_stride`]: rows of `a` may overlap.
///
/// # Errors
/// `LengthMismatch` if a slice is shorter than the sizes need or `M`, `N` are not whole
/// blocks (checked before any work).
// Always inlined where LLVM had left it out of line in the grown NCA task (x86-64); on 32-bit
// Arm the inlined copy cost the firmware's U-Net instructions, so LLVM decides there.
#[cfg_attr(not(target_arch = "arm"), inline(always))]
pub(crate) fn gemm<V: Vectors>(
    v: V,
    a: &[f32],
    w: &[f32],
    bias: &[f32],
    dims: GemmDims,
    acc: &mut [f32],
) -> Result<()> {
    check_gemm(a, w, bias, dims, acc)?;
    v.gemm_checked(a, w, bias, dims, acc);
    Ok(())
}

/// [`gemm`]'s checks: whole row and column blocks, and every slice as long as the sizes reach
/// (`a` to the last row's end). The kernels with unchecked loads call it too.
///
/// # Errors
/// `LengthMismatch` naming the first slice or size that does not fit.
pub(crate) fn check_gemm(
    a: &[f32],
    w: &[f32],
    bias: &[f32],
    dims: GemmDims,
    acc: &[f32],
) -> Result<()> {
    let bad = |what, got, expected| {
        Err(Error::Shape(ShapeError::LengthMismatch {
            what,
            got,
            expected,
        }))
    };
    let GemmDims {
        row_stride,
        inner,
        rows,
        cols,
    } = dims;
    if !rows.is_multiple_of(GEMM_ROW_BLOCK) {
        return bad(
            "gemm rows (whole blocks)",
            rows,
            rows.next_multiple_of(GEMM_ROW_BLOCK),
        );
    }
    if !cols.is_multiple_of(GEMM_COL_BLOCK) {
        return bad(
            "gemm columns (whole blocks)",
            cols,
            cols.next_multiple_of(GEMM_COL_BLOCK),
        );
    }
    let a_need = rows
        .saturating_sub(1)
        .saturating_mul(row_stride)
        .saturating_add(inner);
    if rows > 0 && a.len() < a_need {
        return bad("gemm a", a.len(), a_need);
    }
    let w_need = inner.saturating_mul(cols);
    if w.len() < w_need {
        return bad("gemm w", w.len(), w_need);
    }
    if bias.len() < cols {
        return bad("gemm bias", bias.len(), cols);
    }
    let acc_need = rows.saturating_mul(cols);
    if acc.len() < acc_need {
        return bad("gemm acc", acc.len(), acc_need);
    }
    Ok(())
}

/// An operator written once over [`Vectors`]; [`run_task`] runs it compiled for the chosen
/// instruction set. `run` must be `#[inline(always)]` (as must every hot helper it calls) so
/// that its loops are compiled inside the instruction set's target-feature function.
pub(crate) trait VectorTask {
    /// What the operator returns.
    type Output;
    /// The operator on the kernels of `v`.
    fn run<V: Vectors>(self, v: V) -> Self::Output;
}

/// Run `task` on `isa`'s kernels (scalar and portable both take the portable kernels; the
/// scalar reference loops live with each operator).
///
/// # Errors
/// `Unsupported` if this CPU cannot run `isa`.
pub(crate) fn run_task<T: VectorTask>(isa: Isa, task: T) -> Result<T::Output> {
    match isa.checked()? {
        Isa::Scalar | Isa::Portable => Ok(task.run(Portable)),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma => Ok(x86::run_task(task)),
        #[cfg(target_arch = "aarch64")]
        Isa::Neon => Ok(neon::run_task(task)),
        // `checked` refuses an instruction set of another architecture.
        #[allow(unreachable_patterns)]
        other => Err(Error::Shape(ShapeError::Unsupported {
            what: "instruction set not available on this CPU",
            got: other.code() as usize,
        })),
    }
}

/// The portable kernels: fixed-size accumulator tiles LLVM keeps in the target's registers
/// (SSE2 on baseline x86-64, the FPU's registers on a Cortex-M7).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Portable;

/// Rows per tile of the portable GEMM: 4 x 8 accumulators where the target has 16 vector
/// registers (SSE2 on x86-64, aarch64); 2 x 8 on 32-bit Arm, whose FPU has 32
/// single-precision registers in all, so the tile, a row of `w` and the `a` values fit
/// (5 % fewer instructions per network tile on a Cortex-M7, docs/firmware.md). The tile
/// shape does not change any output's summation order.
#[cfg(not(target_arch = "arm"))]
const PORTABLE_ROWS: usize = 4;
#[cfg(target_arch = "arm")]
const PORTABLE_ROWS: usize = 2;

impl Vectors for Portable {
    #[inline(always)]
    fn gemm_checked(self, a: &[f32], w: &[f32], bias: &[f32], dims: GemmDims, acc: &mut [f32]) {
        gemm_tiles_portable(a, w, bias, dims, acc);
    }
}

/// The portable GEMM in tiles of [`PORTABLE_ROWS`] rows by [`GEMM_COL_BLOCK`] columns.
#[inline(always)]
fn gemm_tiles_portable(a: &[f32], w: &[f32], bias: &[f32], dims: GemmDims, acc: &mut [f32]) {
    const R: usize = PORTABLE_ROWS;
    const C: usize = GEMM_COL_BLOCK;
    let GemmDims {
        row_stride,
        inner,
        rows,
        cols,
    } = dims;
    for n0 in (0..cols).step_by(C) {
        let Some(b) = bias.get(n0..n0 + C).and_then(|b| b.first_chunk::<C>()) else {
            return;
        };
        for r0 in (0..rows).step_by(R) {
            let row = |r: usize| {
                let at = (r0 + r) * row_stride;
                a.get(at..at + inner).unwrap_or(&[])
            };
            let a_rows: [&[f32]; R] = core::array::from_fn(row);
            if a_rows.iter().any(|r| r.len() != inner) {
                return;
            }
            let mut t = [*b; R];
            for (j, wj) in w.chunks_exact(cols).take(inner).enumerate() {
                let Some(wv) = wj.get(n0..n0 + C).and_then(|s| s.first_chunk::<C>()) else {
                    return;
                };
                for (tr, ar) in t.iter_mut().zip(&a_rows) {
                    let s = ar.get(j).copied().unwrap_or(0.0);
                    for (x, &wn) in tr.iter_mut().zip(wv) {
                        *x += s * wn;
                    }
                }
            }
            for (r, tr) in t.iter().enumerate() {
                let at = (r0 + r) * cols + n0;
                if let Some(dst) = acc.get_mut(at..at + C) {
                    dst.copy_from_slice(tr);
                }
            }
        }
    }
}

const _: () = assert!(GEMM_ROW_BLOCK.is_multiple_of(PORTABLE_ROWS));

#[cfg(all(test, feature = "std"))]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::{gemm, run_task, GemmDims, Isa, VectorTask, Vectors, GEMM_COL_BLOCK};

    /// One [`gemm`] call as a task, so it runs on the chosen instruction set's kernels.
    struct GemmTask<'a> {
        a: &'a [f32],
        w: &'a [f32],
        bias: &'a [f32],
        dims: GemmDims,
        acc: &'a mut [f32],
    }

    impl VectorTask for GemmTask<'_> {
        type Output = crate::error::Result<()>;
        fn run<V: Vectors>(self, v: V) -> Self::Output {
            gemm(v, self.a, self.w, self.bias, self.dims, self.acc)
        }
    }

    /// The definition, one term at a time in `j` order, fused or not.
    fn naive(a: &[f32], w: &[f32], bias: &[f32], d: GemmDims, fused: bool) -> Vec<f32> {
        let mut out = vec![0.0; d.rows * d.cols];
        for r in 0..d.rows {
            for n in 0..d.cols {
                let mut s = bias[n];
                for j in 0..d.inner {
                    let (x, y) = (a[r * d.row_stride + j], w[j * d.cols + n]);
                    s = if fused { x.mul_add(y, s) } else { s + x * y };
                }
                out[r * d.cols + n] = s;
            }
        }
        out
    }

    /// Every variant against the definition to the bit, at row counts that leave every kind
    /// of band tail (8 to 56), column counts of one and several registers, inner lengths
    /// 1 to 37, overlapping rows, and garbage in the accumulator rows past `rows`.
    #[test]
    fn every_variant_is_the_definition_at_awkward_sizes() {
        let value = |i: usize| ((i * 7919) % 2003) as f32 / 1000.0 - 1.0;
        for isa in Isa::ALL.into_iter().filter(|i| i.is_available()) {
            for rows in (8..=56).step_by(8) {
                for cols in [8, 16, 24, 32, 64] {
                    for (inner, row_stride) in [(1, 1), (5, 2), (27, 9), (36, 12), (37, 37)] {
                        let dims = GemmDims {
                            row_stride,
                            inner,
                            rows,
                            cols,
                        };
                        let a: Vec<f32> = (0..(rows - 1) * row_stride + inner).map(value).collect();
                        let w: Vec<f32> = (0..inner * cols).map(|i| value(i + 11)).collect();
                        let bias: Vec<f32> = (0..cols).map(|i| value(i + 5)).collect();
                        let mut acc = vec![f32::NAN; rows * cols + GEMM_COL_BLOCK];
                        let task = GemmTask {
                            a: &a,
                            w: &w,
                            bias: &bias,
                            dims,
                            acc: &mut acc,
                        };
                        run_task(isa, task).unwrap().unwrap();
                        let fused = matches!(isa, Isa::Avx2Fma | Isa::Neon);
                        let want = naive(&a, &w, &bias, dims, fused);
                        let what = format!("{isa:?} rows {rows} cols {cols} inner {inner}");
                        for (k, (g, e)) in acc.iter().zip(&want).enumerate() {
                            assert_eq!(g.to_bits(), e.to_bits(), "{what} at {k}: {g} vs {e}");
                        }
                        assert!(acc[rows * cols..].iter().all(|x| x.is_nan()), "{what}");
                    }
                }
            }
        }
    }

    /// Short slices and part blocks are refused before any work, on every variant.
    #[test]
    fn short_slices_are_refused() {
        let dims = GemmDims {
            row_stride: 2,
            inner: 4,
            rows: 8,
            cols: 8,
        };
        let (a, w, bias) = (vec![1.0; 18], vec![1.0; 32], vec![0.0; 8]);
        for isa in Isa::ALL.into_iter().filter(|i| i.is_available()) {
            let mut acc = vec![7.0; 64];
            let short_a = GemmTask {
                a: &a[..17],
                w: &w,
                bias: &bias,
                dims,
                acc: &mut acc,
            };
            assert!(run_task(isa, short_a).unwrap().is_err());
            let part_rows = GemmTask {
                a: &a,
                w: &w,
                bias: &bias,
                dims: GemmDims { rows: 6, ..dims },
                acc: &mut acc,
            };
            assert!(run_task(isa, part_rows).unwrap().is_err());
            assert!(acc.iter().all(|&x| x == 7.0));
        }
    }
}
