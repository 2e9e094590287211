//! `erfc` of eight values without branches: `libm`'s `erfcf` (the FreeBSD / musl
//! algorithm) with every one of its argument ranges computed on every lane and the right
//! one selected per lane. Each range does `erfcf`'s own operations in its order (separate
//! multiplies and adds, no fused ones; its two exponentials through [`Vectors::exp8`],
//! which is `libm`'s `expf` to the bit), so every lane is `erfcf`'s bits. Written over
//! arrays so it vectorises inside an instruction set's task; the lanes of the ranges a value
//! does not fall in compute garbage (infinities, NaN) that is never selected.

// The coefficients are `erfcf`'s own decimal literals, digit for digit, so they round to
// the same `f32` values.
#![allow(clippy::excessive_precision)]

use super::Vectors;

const ERX: f32 = 8.4506291151e-01;
const PP: [f32; 5] = [
    1.2837916613e-01,
    -3.2504209876e-01,
    -2.8481749818e-02,
    -5.7702702470e-03,
    -2.3763017452e-05,
];
const QQ: [f32; 5] = [
    3.9791721106e-01,
    6.5022252500e-02,
    5.0813062117e-03,
    1.3249473704e-04,
    -3.9602282413e-06,
];
const PA: [f32; 7] = [
    -2.3621185683e-03,
    4.1485610604e-01,
    -3.7220788002e-01,
    3.1834661961e-01,
    -1.1089469492e-01,
    3.5478305072e-02,
    -2.1663755178e-03,
];
const QA: [f32; 6] = [
    1.0642088205e-01,
    5.4039794207e-01,
    7.1828655899e-02,
    1.2617121637e-01,
    1.3637083583e-02,
    1.1984500103e-02,
];
const RA: [f32; 8] = [
    -9.8649440333e-03,
    -6.9385856390e-01,
    -1.0558626175e+01,
    -6.2375331879e+01,
    -1.6239666748e+02,
    -1.8460508728e+02,
    -8.1287437439e+01,
    -9.8143291473e+00,
];
const SA: [f32; 8] = [
    1.9651271820e+01,
    1.3765776062e+02,
    4.3456588745e+02,
    6.4538726807e+02,
    4.2900814819e+02,
    1.0863500214e+02,
    6.5702495575e+00,
    -6.0424413532e-02,
];
const RB: [f32; 7] = [
    -9.8649431020e-03,
    -7.9928326607e-01,
    -1.7757955551e+01,
    -1.6063638306e+02,
    -6.3756646729e+02,
    -1.0250950928e+03,
    -4.8351919556e+02,
];
const SB: [f32; 7] = [
    3.0338060379e+01,
    3.2579251099e+02,
    1.5367296143e+03,
    3.1998581543e+03,
    2.5530502930e+03,
    4.7452853394e+02,
    -2.2440952301e+01,
];

/// `c[0] + s (c[1] + s (c[2] + ...))`, innermost first, as `erfcf` writes its polynomials
/// (its denominators are `1 + s` times one of these).
#[inline(always)]
fn horner<const N: usize>(c: &[f32; N], s: f32) -> f32 {
    let mut acc = c[N - 1];
    for &k in c[..N - 1].iter().rev() {
        acc = k + s * acc;
    }
    acc
}

/// `erfc` of each lane, `libm::erfcf`'s bits (module docs).
#[inline(always)]
pub(super) fn erfc8<V: Vectors>(v: V, x: [f32; 8]) -> [f32; 8] {
    let bits: [u32; 8] = x.map(f32::to_bits);
    let ix: [u32; 8] = bits.map(|b| b & 0x7fff_ffff);
    let ax: [f32; 8] = ix.map(f32::from_bits);
    // |x| in [1.25, 28): erfc2's tail, exp(-z^2 - 0.5625) exp((z - x)(z + x) + R / S) / x with
    // z the value with its low 13 mantissa bits cleared.
    let mut e1 = [0.0f32; 8];
    let mut e2 = [0.0f32; 8];
    let mut tail_rs = [0.0f32; 8];
    for l in 0..8 {
        let a = ax[l];
        let s = 1.0 / (a * a);
        let (r, big_s) = if ix[l] < 0x4036_db6d {
            (horner(&RA, s), 1.0 + s * horner(&SA, s))
        } else {
            (horner(&RB, s), 1.0 + s * horner(&SB, s))
        };
        tail_rs[l] = r / big_s;
        let z = f32::from_bits(ix[l] & 0xffff_e000);
        e1[l] = -z * z - 0.5625;
        e2[l] = (z - a) * (z + a) + tail_rs[l];
    }
    let (x1, x2) = (v.exp8(e1), v.exp8(e2));
    let mut out = [0.0f32; 8];
    for l in 0..8 {
        let (xv, a, i) = (x[l], ax[l], ix[l]);
        let negative = bits[l] >> 31 != 0;
        let reflect = |e: f32| if negative { 2.0 - e } else { e };
        out[l] = if i >= 0x7f80_0000 {
            // erfc(NaN) = NaN, erfc(+inf) = 0, erfc(-inf) = 2.
            2.0 * f32::from(u8::from(negative)) + 1.0 / xv
        } else if i < 0x2380_0000 {
            1.0 - xv
        } else if i < 0x3f58_0000 {
            let z = xv * xv;
            let r = horner(&PP, z);
            let s = 1.0 + z * horner(&QQ, z);
            let y = r / s;
            if negative || i < 0x3e80_0000 {
                1.0 - (xv + xv * y)
            } else {
                0.5 - (xv - 0.5 + xv * y)
            }
        } else if i < 0x3fa0_0000 {
            let s = a - 1.0;
            let p = horner(&PA, s);
            let q = 1.0 + s * horner(&QA, s);
            reflect(1.0 - ERX - p / q)
        } else if i < 0x41e0_0000 {
            reflect(x1[l] * x2[l] / a)
        } else {
            let tiny = f32::from_bits(0x0380_0000);
            if negative {
                2.0 - tiny
            } else {
                tiny * tiny
            }
        };
    }
    out
}
