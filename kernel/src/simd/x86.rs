//! AVX2 + FMA variants (x86-64). The only module of the kernel with `unsafe` on this
//! architecture: entering code compiled with `#[target_feature(enable = "avx2,fma")]` from
//! code compiled without it, and the GEMM's unchecked loads and stores (its sizes checked once
//! per call). Everything else loads and stores through `bytemuck` (safe, unaligned), the
//! arithmetic through the safe `core::arch` intrinsics inside target-feature functions.
#![allow(unsafe_code)]

use super::{GemmDims, VectorTask, Vectors};
use core::arch::x86_64::{
    __m128i, __m256, __m256i, _mm256_add_epi32, _mm256_add_ps, _mm256_and_si256,
    _mm256_andnot_si256, _mm256_blendv_ps, _mm256_castps_si256, _mm256_castsi256_ps, _mm256_cmp_ps,
    _mm256_cmpeq_epi32, _mm256_cmpgt_epi32, _mm256_cvtepi32_ps, _mm256_cvtph_ps, _mm256_cvtps_ph,
    _mm256_cvttps_epi32, _mm256_div_ps, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_max_ps,
    _mm256_min_ps, _mm256_mul_ps, _mm256_permute2f128_ps, _mm256_set1_epi32, _mm256_set1_ps,
    _mm256_setzero_ps, _mm256_shuffle_ps, _mm256_slli_epi32, _mm256_sqrt_ps, _mm256_srli_epi32,
    _mm256_storeu_ps, _mm256_sub_epi32, _mm256_sub_ps, _mm256_unpackhi_ps, _mm256_unpacklo_ps,
    _mm256_xor_si256, _CMP_LT_OQ, _MM_FROUND_TO_NEAREST_INT,
};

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

#[target_feature(enable = "avx2,fma,f16c")]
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
    fn widen_f16x8(self, h: &[u16; 8]) -> [f32; 8] {
        // SAFETY: as in `gemm_checked`: the token proves AVX2, FMA and F16C. Arrays only.
        unsafe { widen_f16x8_f16c(h) }
    }

    #[inline(always)]
    fn narrow_f16x8(self, x: &[f32; 8]) -> [u16; 8] {
        // SAFETY: as in `gemm_checked`: the token proves AVX2, FMA and F16C. Arrays only.
        unsafe { narrow_f16x8_f16c(x) }
    }

    #[inline(always)]
    fn warp_products8(self, r: &[f32; 8], t: [&[f32; 8]; 4], w: [f32; 4]) -> [f32; 8] {
        // SAFETY: as in `gemm_checked`: the token proves AVX2 and FMA. Arrays only.
        unsafe { warp_products8_avx2(r, t, w) }
    }

    #[inline(always)]
    fn warp_sum8(self, t: [&[f32; 8]; 4], w: [f32; 4]) -> [f32; 8] {
        // SAFETY: as in `gemm_checked`: the token proves AVX2 and FMA. Arrays only.
        unsafe { warp_sum8_avx2(t, w) }
    }

    #[inline(always)]
    fn transpose8(self, m: &[[f32; 8]; 8]) -> [[f32; 8]; 8] {
        // SAFETY: as in `gemm_checked`: the token proves AVX2 and FMA. Arrays only.
        unsafe { transpose8_avx2(m) }
    }

    #[inline(always)]
    fn lerp8(self, a: f32, u: &[f32; 8], b: f32, v: &[f32; 8]) -> [f32; 8] {
        // SAFETY: as in `gemm_checked`: the token proves AVX2 and FMA. Arrays only.
        unsafe { lerp8_avx2(a, u, b, v) }
    }

    #[inline(always)]
    fn tanh8(self, x: [f32; 8]) -> [f32; 8] {
        // SAFETY: as in `gemm_checked`: the token proves AVX2 and FMA. Arrays only.
        bytemuck::cast(unsafe { tanh8_avx2(bytemuck::cast(x)) })
    }

    #[inline(always)]
    fn exp8(self, x: [f32; 8]) -> [f32; 8] {
        // SAFETY: as in `gemm_checked`: the token proves AVX2 and FMA. Arrays only.
        bytemuck::cast(unsafe { exp8_avx2(bytemuck::cast(x)) })
    }

    #[inline(always)]
    fn erfc8(self, x: [f32; 8]) -> [f32; 8] {
        // Portable code over arrays: vectorised because this runs inside `run_task_avx2`.
        super::erfc::erfc8(self, x)
    }

    #[inline(always)]
    fn sqrt8(self, x: [f32; 8]) -> [f32; 8] {
        // SAFETY: as in `gemm_checked`: the token proves AVX2 and FMA. Arrays only.
        unsafe { sqrt8_avx2(x) }
    }
}

/// [`Vectors::sqrt8`]: one `vsqrtps` (IEEE, correctly rounded).
#[target_feature(enable = "avx2,fma")]
#[inline]
fn sqrt8_avx2(x: [f32; 8]) -> [f32; 8] {
    bytemuck::cast(_mm256_sqrt_ps(bytemuck::cast(x)))
}

/// [`Vectors::lerp8`]: two products and their sum, unfused.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn lerp8_avx2(a: f32, u: &[f32; 8], b: f32, v: &[f32; 8]) -> [f32; 8] {
    let (u, v): (__m256, __m256) = (bytemuck::cast(*u), bytemuck::cast(*v));
    let s = _mm256_add_ps(
        _mm256_mul_ps(_mm256_set1_ps(a), u),
        _mm256_mul_ps(_mm256_set1_ps(b), v),
    );
    bytemuck::cast(s)
}

/// [`Vectors::widen_f16x8`]: one `vcvtph2ps`.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn widen_f16x8_f16c(h: &[u16; 8]) -> [f32; 8] {
    let h: __m128i = bytemuck::cast(*h);
    bytemuck::cast(_mm256_cvtph_ps(h))
}

/// [`Vectors::narrow_f16x8`]: clamped to +-65504 (each `min` / `max` returns its second
/// operand, the value, when that is NaN, so NaN passes through), then one `vcvtps2ph` to
/// nearest.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn narrow_f16x8_f16c(x: &[f32; 8]) -> [u16; 8] {
    let max = crate::ops::volume::F16_MAX;
    let x: __m256 = bytemuck::cast(*x);
    let x = _mm256_max_ps(_mm256_set1_ps(-max), _mm256_min_ps(_mm256_set1_ps(max), x));
    bytemuck::cast(_mm256_cvtps_ph::<_MM_FROUND_TO_NEAREST_INT>(x))
}

/// `a > b` lane by lane on bit patterns below 2^31 (float magnitudes), where the signed
/// compare is the unsigned one: the branch conditions of the `libm` ports below.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn above(a: __m256i, b: i32) -> __m256i {
    _mm256_cmpgt_epi32(a, _mm256_set1_epi32(b))
}

/// `yes` where `mask`'s lane is all ones, else `no`: a branch taken per lane.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn pick(mask: __m256i, yes: __m256, no: __m256) -> __m256 {
    _mm256_blendv_ps(no, yes, _mm256_castsi256_ps(mask))
}

/// [`Vectors::tanh8`]: the FreeBSD `tanhf` that `libm` ports (through its `expm1f`), every
/// branch taken in every lane and the lane's own picked at the end, each operation the scalar
/// one, so each lane is `libm::tanhf`'s bits (checked in this module's test). Only the
/// `expm1f` branches `tanhf` reaches are built: its argument is `2 |x|` for `0.2554 < |x| <=
/// 10` (so `k` is 1 to 29) or `-2 |x|` below that (so `k` is 0 or -1).
#[target_feature(enable = "avx2,fma")]
#[inline]
fn tanh8_avx2(x: __m256) -> __m256 {
    // `libm`'s constants, by their bit patterns.
    const LN2_HI: f32 = f32::from_bits(0x3f31_7180);
    const LN2_LO: f32 = f32::from_bits(0x3717_f7d1);
    const INV_LN2: f32 = core::f32::consts::LOG2_E;
    const Q1: f32 = -3.333_321_2e-2;
    const Q2: f32 = 1.580_717e-3;
    let int = _mm256_set1_epi32;
    let f = _mm256_set1_ps;
    let pick_i = |mask: __m256i, yes: __m256i, no: __m256i| {
        _mm256_castps_si256(pick(
            mask,
            _mm256_castsi256_ps(yes),
            _mm256_castsi256_ps(no),
        ))
    };
    let bits = _mm256_castps_si256(x);
    let sign_bit = _mm256_and_si256(bits, int(i32::MIN));
    let w = _mm256_and_si256(bits, int(0x7fff_ffff));
    let ax = _mm256_castsi256_ps(w);
    let large = above(w, 0x4120_0000); // |x| > 10 or NaN
    let upper = above(w, 0x3f0c_9f54); // |x| > log(3) / 2
    let middle = above(w, 0x3e82_c578); // |x| > log(5/3) / 2
    let normal = above(w, 0x007f_ffff); // |x| >= 2^-126

    // expm1(y), y = 2|x| above log(5/3) / 2, else -2|x|.
    let y = pick(
        middle,
        _mm256_mul_ps(f(2.0), ax),
        _mm256_mul_ps(f(-2.0), ax),
    );
    let ybits = _mm256_castps_si256(y);
    let hy = _mm256_and_si256(ybits, int(0x7fff_ffff));
    let y_neg = _mm256_cmpgt_epi32(int(0), ybits);
    let reduce = above(hy, 0x3eb1_7218);
    let near = _mm256_cmpgt_epi32(int(0x3f85_1592), hy);
    let y_tiny = _mm256_cmpgt_epi32(int(0x3300_0000), hy);
    // k = +-1 just above 0.5 ln2, round(y / ln2) beyond, 0 below.
    let k_round = _mm256_cvttps_epi32(_mm256_add_ps(
        _mm256_mul_ps(f(INV_LN2), y),
        pick(y_neg, f(-0.5), f(0.5)),
    ));
    let k_one = pick_i(y_neg, int(-1), int(1));
    let k = pick_i(reduce, pick_i(near, k_one, k_round), int(0));
    let kf = _mm256_cvtepi32_ps(k);
    // Near: hi = y -+ LN2_HI, lo = +-LN2_LO (kf = +-1 gives these exactly).
    let hi = pick(
        near,
        pick(
            y_neg,
            _mm256_add_ps(y, f(LN2_HI)),
            _mm256_sub_ps(y, f(LN2_HI)),
        ),
        _mm256_sub_ps(y, _mm256_mul_ps(kf, f(LN2_HI))),
    );
    let lo = pick(
        near,
        pick(y_neg, f(-LN2_LO), f(LN2_LO)),
        _mm256_mul_ps(kf, f(LN2_LO)),
    );
    let xr = _mm256_sub_ps(hi, lo);
    let c_red = _mm256_sub_ps(_mm256_sub_ps(hi, xr), lo);
    let xr = pick(reduce, xr, y);
    let c = pick(reduce, c_red, _mm256_setzero_ps());
    let hfx = _mm256_mul_ps(f(0.5), xr);
    let hxs = _mm256_mul_ps(xr, hfx);
    let r1 = _mm256_add_ps(
        f(1.0),
        _mm256_mul_ps(hxs, _mm256_add_ps(f(Q1), _mm256_mul_ps(hxs, f(Q2)))),
    );
    let t = _mm256_sub_ps(f(3.0), _mm256_mul_ps(r1, hfx));
    let e = _mm256_mul_ps(
        hxs,
        _mm256_div_ps(
            _mm256_sub_ps(r1, t),
            _mm256_sub_ps(f(6.0), _mm256_mul_ps(xr, t)),
        ),
    );
    let k_zero = _mm256_sub_ps(xr, _mm256_sub_ps(_mm256_mul_ps(xr, e), hxs));
    let e = _mm256_sub_ps(
        _mm256_sub_ps(_mm256_mul_ps(xr, _mm256_sub_ps(e, c)), c),
        hxs,
    );
    let k_minus = _mm256_sub_ps(_mm256_mul_ps(f(0.5), _mm256_sub_ps(xr, e)), f(0.5));
    let below_quarter = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LT_OQ>(xr, f(-0.25)));
    let k_plus = pick(
        below_quarter,
        _mm256_mul_ps(f(-2.0), _mm256_sub_ps(e, _mm256_add_ps(xr, f(0.5)))),
        _mm256_add_ps(f(1.0), _mm256_mul_ps(f(2.0), _mm256_sub_ps(xr, e))),
    );
    // k in 2..=29 here: 2^k and 2^-k are normal.
    let twopk = _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_add_epi32(k, int(0x7f))));
    let uf = _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_sub_epi32(int(0x7f), k)));
    let k_small = _mm256_mul_ps(
        _mm256_add_ps(_mm256_sub_ps(xr, e), _mm256_sub_ps(f(1.0), uf)),
        twopk,
    );
    let k_big = _mm256_mul_ps(
        _mm256_add_ps(_mm256_sub_ps(xr, _mm256_add_ps(e, uf)), f(1.0)),
        twopk,
    );
    let k_many = pick(_mm256_cmpgt_epi32(int(23), k), k_small, k_big);
    let is = |v: i32| _mm256_cmpeq_epi32(k, int(v));
    let em1 = pick(
        is(0),
        k_zero,
        pick(is(-1), k_minus, pick(is(1), k_plus, k_many)),
    );
    let em1 = pick(y_tiny, y, em1);

    // tanh from expm1, by range.
    let two = f(2.0);
    let t_upper = _mm256_sub_ps(f(1.0), _mm256_div_ps(two, _mm256_add_ps(em1, two)));
    let t_mid = _mm256_div_ps(em1, _mm256_add_ps(em1, two));
    let t_low = _mm256_div_ps(
        _mm256_castsi256_ps(_mm256_xor_si256(_mm256_castps_si256(em1), int(i32::MIN))),
        _mm256_add_ps(em1, two),
    );
    let t_large = _mm256_add_ps(f(1.0), _mm256_div_ps(_mm256_setzero_ps(), ax));
    let tt = pick(
        large,
        t_large,
        pick(upper, t_upper, pick(middle, t_mid, pick(normal, t_low, ax))),
    );
    _mm256_castsi256_ps(_mm256_xor_si256(_mm256_castps_si256(tt), sign_bit))
}

/// [`Vectors::exp8`]: the FreeBSD `expf` that `libm` ports, every branch taken in every lane
/// and the lane's own picked at the end, each operation the scalar one (no fusing), so each
/// lane is `libm::expf`'s bits (checked over a sweep of bit patterns in this module's test).
#[target_feature(enable = "avx2,fma")]
#[inline]
fn exp8_avx2(x: __m256) -> __m256 {
    // `libm`'s constants, by their bit patterns.
    const LN2_HI: f32 = f32::from_bits(0x3f31_7200);
    const LN2_LO: f32 = f32::from_bits(0x35bf_be8e);
    const INV_LN2: f32 = core::f32::consts::LOG2_E;
    const P1: f32 = 1.666_662_5e-1;
    const P2: f32 = -2.766_733_3e-3;
    let int = _mm256_set1_epi32;
    let f = _mm256_set1_ps;
    let bits = _mm256_castps_si256(x);
    let hx = _mm256_and_si256(bits, int(0x7fff_ffff));
    let sign = _mm256_srli_epi32::<31>(bits);
    let negative = _mm256_cmpgt_epi32(sign, int(0));
    let is_nan = above(hx, 0x7f80_0000);
    // x >= 88.722839: overflow (x * 2^127); x <= -103.972084: 0.
    let overflow = _mm256_andnot_si256(negative, above(hx, 0x42b1_7217));
    let underflow = _mm256_and_si256(negative, above(hx, 0x42cf_f1b4));
    // |x| <= 2^-14: 1 + x.
    let tiny = _mm256_cmpgt_epi32(int(0x3900_0001), hx);
    // k: round(x / ln2) above 1.5 ln2, +-1 above 0.5 ln2, else 0.
    let big = above(hx, 0x3f85_1592);
    let mid = above(hx, 0x3eb1_7218);
    let half = pick(negative, f(-0.5), f(0.5));
    let k_big = _mm256_cvttps_epi32(_mm256_add_ps(_mm256_mul_ps(f(INV_LN2), x), half));
    let k_mid = _mm256_sub_epi32(int(1), _mm256_add_epi32(sign, sign));
    let k = _mm256_castps_si256(pick(
        big,
        _mm256_castsi256_ps(k_big),
        pick(mid, _mm256_castsi256_ps(k_mid), _mm256_castsi256_ps(int(0))),
    ));
    let kf = _mm256_cvtepi32_ps(k);
    // With k = 0 these give hi = x, lo = 0 and r = x exactly, the scalar branch's values.
    let hi = _mm256_sub_ps(x, _mm256_mul_ps(kf, f(LN2_HI)));
    let lo = _mm256_mul_ps(kf, f(LN2_LO));
    let r = _mm256_sub_ps(hi, lo);
    let rr = _mm256_mul_ps(r, r);
    let c = _mm256_sub_ps(
        r,
        _mm256_mul_ps(rr, _mm256_add_ps(f(P1), _mm256_mul_ps(rr, f(P2)))),
    );
    let t = _mm256_div_ps(_mm256_mul_ps(r, c), _mm256_sub_ps(f(2.0), c));
    let y = _mm256_add_ps(f(1.0), _mm256_add_ps(_mm256_sub_ps(t, lo), hi));
    // scalbn(y, k): pre-scale by 2^127 above k = 127, by 2^-102 below k = -126 (one step is
    // enough for the k a finite, non-flushed x gives), then multiply by 2^k.
    let k_high = above(k, 127);
    let k_low = _mm256_cmpgt_epi32(int(-126), k);
    let y = pick(k_high, _mm256_mul_ps(y, f(f32::from_bits(0x7f00_0000))), y);
    let k = _mm256_sub_epi32(k, _mm256_and_si256(k_high, int(127)));
    let y = pick(k_low, _mm256_mul_ps(y, f(f32::from_bits(0x0c80_0000))), y);
    let k = _mm256_add_epi32(k, _mm256_and_si256(k_low, int(102)));
    let scale = _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_add_epi32(k, int(127))));
    let scaled = _mm256_mul_ps(y, scale);
    let result = pick(tiny, _mm256_add_ps(f(1.0), x), scaled);
    let result = pick(underflow, _mm256_setzero_ps(), result);
    let result = pick(
        overflow,
        _mm256_mul_ps(x, f(f32::from_bits(0x7f00_0000))),
        result,
    );
    pick(is_nan, x, result)
}

/// [`Vectors::warp_products8`] in one register: multiplies and adds in the portable form's
/// order, not fused, so the lanes are its bits.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn warp_products8_avx2(r: &[f32; 8], t: [&[f32; 8]; 4], w: [f32; 4]) -> [f32; 8] {
    let (r, warped): (__m256, __m256) = (bytemuck::cast(*r), bytemuck::cast(warp_sum8_avx2(t, w)));
    bytemuck::cast(_mm256_mul_ps(r, warped))
}

/// [`Vectors::warp_sum8`]: the four weighted taps summed in order, not fused.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn warp_sum8_avx2(t: [&[f32; 8]; 4], w: [f32; 4]) -> [f32; 8] {
    let term = |k: usize| {
        let tk: __m256 = bytemuck::cast(*t[k]);
        _mm256_mul_ps(_mm256_set1_ps(w[k]), tk)
    };
    let sum = _mm256_add_ps(
        _mm256_add_ps(_mm256_add_ps(term(0), term(1)), term(2)),
        term(3),
    );
    bytemuck::cast(sum)
}

/// [`Vectors::transpose8`] in three rounds of shuffles: pairs of rows interleaved, then
/// pairs of pairs, then the 128-bit halves exchanged.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn transpose8_avx2(m: &[[f32; 8]; 8]) -> [[f32; 8]; 8] {
    let r: [__m256; 8] = core::array::from_fn(|i| bytemuck::cast(m[i]));
    let (t0, t1) = (
        _mm256_unpacklo_ps(r[0], r[1]),
        _mm256_unpackhi_ps(r[0], r[1]),
    );
    let (t2, t3) = (
        _mm256_unpacklo_ps(r[2], r[3]),
        _mm256_unpackhi_ps(r[2], r[3]),
    );
    let (t4, t5) = (
        _mm256_unpacklo_ps(r[4], r[5]),
        _mm256_unpackhi_ps(r[4], r[5]),
    );
    let (t6, t7) = (
        _mm256_unpacklo_ps(r[6], r[7]),
        _mm256_unpackhi_ps(r[6], r[7]),
    );
    let s0 = _mm256_shuffle_ps::<0x44>(t0, t2);
    let s1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
    let s2 = _mm256_shuffle_ps::<0x44>(t1, t3);
    let s3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
    let s4 = _mm256_shuffle_ps::<0x44>(t4, t6);
    let s5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
    let s6 = _mm256_shuffle_ps::<0x44>(t5, t7);
    let s7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
    let out = [
        _mm256_permute2f128_ps::<0x20>(s0, s4),
        _mm256_permute2f128_ps::<0x20>(s1, s5),
        _mm256_permute2f128_ps::<0x20>(s2, s6),
        _mm256_permute2f128_ps::<0x20>(s3, s7),
        _mm256_permute2f128_ps::<0x31>(s0, s4),
        _mm256_permute2f128_ps::<0x31>(s1, s5),
        _mm256_permute2f128_ps::<0x31>(s2, s6),
        _mm256_permute2f128_ps::<0x31>(s3, s7),
    ];
    out.map(bytemuck::cast)
}

/// [`super::gemm`] in register tiles of twelve accumulators: 6 rows by 16 columns when the
/// columns allow, else 12 rows by 8 (so per inner step 12 FMAs meet 8 or 13 loads and
/// broadcasts, and two FMA pipes stay busy through their latency), with 4 x 16 or 8 x 8
/// tiles for the rows a 12- or 24-row band leaves (the rows are a multiple of 8).
///
/// The loads are unchecked: the sizes are checked here once per call, so the inner loop is
/// the FMAs, their loads and one counter (with checked loads it was half bookkeeping).
#[target_feature(enable = "avx2,fma")]
fn gemm_avx2(a: &[f32], w: &[f32], bias: &[f32], dims: GemmDims, acc: &mut [f32]) {
    let GemmDims { rows, cols, .. } = dims;
    // What the unchecked tiles rely on (`super::gemm` checked the same; checked again so
    // this function is sound on its own).
    if super::check_gemm(a, w, bias, dims, acc).is_err() {
        return;
    }
    if cols.is_multiple_of(2 * L) {
        let wide = rows - rows % 12;
        bands::<6, 2>(a, w, bias, dims, acc, 0..wide);
        bands::<4, 2>(a, w, bias, dims, acc, wide..rows);
    } else {
        let wide = rows - rows % 24;
        bands::<12, 1>(a, w, bias, dims, acc, 0..wide);
        bands::<8, 1>(a, w, bias, dims, acc, wide..rows);
    }
}

/// Tiles of `R` rows by `NV` registers of columns over the rows `band` (its length a
/// multiple of `R`) and every column. Only [`gemm_avx2`] calls it, after its size checks.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn bands<const R: usize, const NV: usize>(
    a: &[f32],
    w: &[f32],
    bias: &[f32],
    dims: GemmDims,
    acc: &mut [f32],
    band: core::ops::Range<usize>,
) {
    let GemmDims {
        row_stride,
        inner,
        cols,
        ..
    } = dims;
    let (a, w, bias, out) = (a.as_ptr(), w.as_ptr(), bias.as_ptr(), acc.as_mut_ptr());
    // In bounds, for every load and store below: `gemm_avx2` checked `cols` a multiple of
    // `L` (and of `NV L` when `NV = 2`), `bias.len() >= cols`, `w.len() >= inner cols`,
    // `acc.len() >= rows cols` and `a.len() >= (rows - 1) row_stride + inner`, and `band`
    // ends at most at `rows`. So with `n0 + NV L <= cols`, `r0 + R <= rows` and `j < inner`,
    // bias and `w` row `j` are read at `n0 .. n0 + NV L`, inside `cols`; `a` at
    // `(r0 + r) row_stride + j < (rows - 1) row_stride + inner`; and `acc` is written at
    // `(r0 + r) cols + n0 .. + NV L <= rows cols`. Pointers are offset with `wrapping_add`
    // (safe) and only dereferenced at those places.
    for n0 in (0..cols).step_by(NV * L) {
        let b: [__m256; NV] = core::array::from_fn(|v| {
            // SAFETY: bias[n0 + v L .. + L] is inside `cols` (above); unaligned load.
            unsafe { _mm256_loadu_ps(bias.wrapping_add(n0 + v * L)) }
        });
        for r0 in band.clone().step_by(R) {
            let mut t = [b; R];
            let a_block = a.wrapping_add(r0 * row_stride);
            for j in 0..inner {
                let w_row = w.wrapping_add(j * cols + n0);
                let wv: [__m256; NV] = core::array::from_fn(|v| {
                    // SAFETY: w[j cols + n0 + v L .. + L] is inside row `j` (above).
                    unsafe { _mm256_loadu_ps(w_row.wrapping_add(v * L)) }
                });
                for (r, tr) in t.iter_mut().enumerate() {
                    // SAFETY: a[(r0 + r) row_stride + j] is inside `a` (above).
                    let x = unsafe { *a_block.wrapping_add(r * row_stride + j) };
                    let s = _mm256_set1_ps(x);
                    for (x, &wn) in tr.iter_mut().zip(&wv) {
                        *x = _mm256_fmadd_ps(s, wn, *x);
                    }
                }
            }
            for (r, tr) in t.iter().enumerate() {
                for (v, &x) in tr.iter().enumerate() {
                    let at = (r0 + r) * cols + n0 + v * L;
                    // SAFETY: acc[at .. at + L] is inside `rows cols` (above); unaligned.
                    unsafe { _mm256_storeu_ps(out.wrapping_add(at), x) };
                }
            }
        }
    }
}

const _: () = assert!(super::GEMM_ROW_BLOCK.is_multiple_of(8) && super::GEMM_COL_BLOCK == L);

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::{exp8_avx2, sqrt8_avx2, tanh8_avx2};
    use core::arch::x86_64::__m256;

    /// `tanh8_avx2` is `libm::tanhf` to the bit over every 97th bit pattern and the range
    /// thresholds of both `tanhf` and the `expm1f` it calls.
    #[test]
    fn tanh8_is_libm_tanhf_to_the_bit() {
        if !(std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")) {
            return;
        }
        let edges = [
            0x4120_0000u32,
            0x3f0c_9f54,
            0x3e82_c578,
            0x0080_0000,
            // |x| where 2|x| crosses expm1f's thresholds (0.5 ln2, 1.5 ln2, 2^-25, k = 23).
            0x3e31_7218,
            0x3f05_1592,
            0x3280_0000,
            0x40ff_0000,
            0x7f80_0000,
        ];
        check(edges, tanh8_avx2, libm::tanhf, "tanh");
    }

    /// Every 97th bit pattern, and three patterns around each edge with both signs, through
    /// `fast` eight at a time against `scalar`, to the bit.
    fn check<const N: usize>(
        edges: [u32; N],
        fast: unsafe fn(__m256) -> __m256,
        scalar: fn(f32) -> f32,
        name: &str,
    ) {
        let mut values: Vec<u32> = (0..=u32::MAX / 97).map(|i| i * 97).collect();
        for e in edges {
            for d in 0..3u32 {
                for v in [e - 1 + d, (e - 1 + d) | 0x8000_0000] {
                    values.push(v);
                }
            }
        }
        let mut bad = 0usize;
        for chunk in values.chunks(8) {
            let mut lanes = [0.0f32; 8];
            for (l, &b) in lanes.iter_mut().zip(chunk) {
                *l = f32::from_bits(b);
            }
            // SAFETY: the callers checked that the CPU has AVX2 and FMA.
            let got: [f32; 8] = bytemuck::cast(unsafe { fast(bytemuck::cast(lanes)) });
            for (&x, &g) in lanes.iter().zip(&got).take(chunk.len()) {
                let want = scalar(x);
                let same = g.to_bits() == want.to_bits() || (g.is_nan() && want.is_nan());
                if !same {
                    if bad < 5 {
                        eprintln!("{name}({x:e} = {:#x}) = {g:e}, libm {want:e}", x.to_bits());
                    }
                    bad += 1;
                }
            }
        }
        assert_eq!(
            bad,
            0,
            "{name}: {bad} of {} values differ from libm",
            values.len()
        );
    }

    /// `exp8_avx2` is `libm::expf` to the bit over a sweep of every 97th bit pattern (both
    /// signs, NaN, infinities, the overflow, underflow and tiny thresholds and subnormal
    /// results), plus the thresholds themselves and their neighbours.
    #[test]
    fn exp8_is_libm_expf_to_the_bit() {
        if !(std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")) {
            return;
        }
        let edges = [
            0x42b1_7218u32,
            0x42ae_ac50,
            0x42cf_f1b5,
            0x3900_0000,
            0x3eb1_7218,
            0x3f85_1592,
            0x7f80_0000,
        ];
        check(edges, exp8_avx2, libm::expf, "exp");
    }

    /// `erfc8` inside the AVX2 task is `libm::erfcf` to the bit over the sweep, with every
    /// range threshold of `erfcf` (and its neighbours, both signs) among the edges.
    #[test]
    fn erfc8_is_libm_erfcf_to_the_bit() {
        if !(std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")) {
            return;
        }
        /// `erfc8` on the AVX2 kernels, in `check`'s form.
        #[target_feature(enable = "avx2,fma")]
        unsafe fn lanes(x: __m256) -> __m256 {
            let v = super::Avx2Fma { _checked: () };
            bytemuck::cast(super::super::erfc::erfc8(v, bytemuck::cast(x)))
        }
        let edges = [
            0x2380_0000u32,
            0x3e80_0000,
            0x3f58_0000,
            0x3fa0_0000,
            0x4036_db6d,
            0x41e0_0000,
            0x7f80_0000,
        ];
        check(edges, lanes, libm::erfcf, "erfc");
    }

    /// `sqrt8_avx2` is `libm::sqrtf` to the bit (both are IEEE's square root), over the same
    /// sweep: negatives (NaN), zeros of both signs, subnormals and infinity included.
    #[test]
    fn sqrt8_is_libm_sqrtf_to_the_bit() {
        if !(std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")) {
            return;
        }
        /// `sqrt8_avx2` in `check`'s form.
        #[target_feature(enable = "avx2,fma")]
        unsafe fn lanes(x: __m256) -> __m256 {
            bytemuck::cast(sqrt8_avx2(bytemuck::cast(x)))
        }
        let edges = [
            0x0000_0001u32,
            0x0080_0000,
            0x3f80_0000,
            0x7f7f_ffff,
            0x7f80_0000,
        ];
        check(edges, lanes, libm::sqrtf, "sqrt");
    }
}
