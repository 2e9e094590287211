//! The NCA / GCA layer (`ops::nca`) against a naive f64 oracle that materialises the
//! `(9 C, D, h', w')` gather exactly as the twin (`train/adrmvs/nca.py`) writes it, then runs
//! the (3,1,1) conv, the pixel shuffle, ReLU and the skip. Awkward sizes, every weight dtype,
//! both strides, the up variant, GCA, D = 1, zero normals, garbage scratch, typed errors and
//! no panics on garbage parameters.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
mod support;

use adr_mvs_kernel::error::{Error, ShapeError};
use adr_mvs_kernel::ops::nca::{
    nca, nca_geometry, nca_onto_skip, nca_onto_skip_with, nca_scratch_len, nca_with, Aggregation,
    NcaLevel, NcaParams, NcaVariant, NcaWeights, VolumeLayout,
};
use adr_mvs_kernel::ops::volume::VolumeElement;
use adr_mvs_kernel::simd::Isa;
use adr_mvs_kernel::weights::Weights;
use common::{assert_close, Rng};
use half::f16;
use support::{Dt, WeightSet, ALL_DTYPES};

/// Owned inputs of one layer.
struct Case {
    p: NcaParams,
    x: Vec<f32>,
    start: Vec<f32>,
    step: Vec<f32>,
    normal: Vec<f32>,
    feat: Vec<f32>,
    k: [f32; 4],
    /// The depth `start` is an offset from (0: absolute starts).
    depth_base: f32,
    conv: WeightSet,
    bias: Option<Vec<f32>>,
    offset: WeightSet,
    offset_bias: Vec<f32>,
    skip: Option<Vec<f32>>,
}

impl Case {
    #[allow(clippy::too_many_arguments)]
    fn new(
        rng: &mut Rng,
        cin: usize,
        cout: usize,
        d: usize,
        h: usize,
        w: usize,
        stride: usize,
        up: bool,
        mode: Aggregation,
        offset_scale: f32,
    ) -> Case {
        let fc = 5;
        let p = NcaParams {
            in_channels: cin,
            out_channels: cout,
            depth: d,
            height: h,
            width: w,
            feat_channels: fc,
            stride,
            up,
            relu: true,
            mode,
        };
        let plane = h * w;
        // Normals with a dominant z so the ratio's denominator stays far from the 1e-8 switch.
        let mut normal = vec![0.0; 3 * plane];
        for i in 0..plane {
            normal[i] = rng.range(-0.4, 0.4);
            normal[plane + i] = rng.range(-0.4, 0.4);
            normal[2 * plane + i] = -rng.range(0.7, 1.0);
        }
        let conv_ch = cout * if up { 4 } else { 1 };
        let out_len = p.output_len().unwrap();
        Case {
            p,
            x: rng.vec(cin * d * plane, -1.0, 1.0),
            // Wide per-pixel ranges so neighbours' tau runs past both ends of the list.
            start: rng.vec(plane, 8.0, 12.0),
            step: rng.vec(plane, 0.2, 0.6),
            normal,
            feat: rng.vec(fc * plane, -1.0, 1.0),
            k: [
                rng.range(3.0, 6.0),
                rng.range(3.0, 6.0),
                w as f32 / 2.0,
                h as f32 / 2.0,
            ],
            depth_base: 0.0,
            conv: WeightSet::new(rng.vec(conv_ch * cin * 9 * 3, -0.3, 0.3), conv_ch),
            bias: Some(rng.vec(conv_ch, -0.2, 0.2)),
            offset: WeightSet::new(rng.vec(18 * 27, -offset_scale, offset_scale), 18),
            offset_bias: rng.vec(18, -offset_scale, offset_scale),
            skip: up.then(|| rng.vec(out_len, -1.0, 1.0)),
        }
    }

    fn level(&self) -> NcaLevel<'_> {
        NcaLevel {
            start: &self.start,
            step: &self.step,
            normal: &self.normal,
            feat: &self.feat,
            fx: self.k[0],
            fy: self.k[1],
            cx: self.k[2],
            cy: self.k[3],
            depth_base: self.depth_base,
        }
    }

    fn weights(&self, dt: Dt) -> NcaWeights<'_> {
        NcaWeights {
            conv: self.conv.view(dt),
            bias: self.bias.as_deref(),
            offset: self.offset.view(dt),
            offset_bias: &self.offset_bias,
        }
    }

    fn run(&self, dt: Dt) -> Vec<f32> {
        let mut out = vec![f32::NAN; self.p.output_len().unwrap()];
        // Garbage scratch, one element longer than needed.
        let mut scratch = vec![f32::NAN; nca_scratch_len(&self.p).unwrap() + 1];
        nca(
            &self.p,
            &self.x,
            &self.level(),
            &self.weights(dt),
            self.skip.as_deref(),
            &mut out,
            &mut scratch,
        )
        .unwrap();
        out
    }
}

impl Case {
    /// [`Case::run`] on the variant `isa` with the volumes in `layouts` (input, output; the
    /// case's volumes are channel-first and are converted there and back), with `fill` in
    /// the scratch.
    fn run_with(
        &self,
        isa: Isa,
        layouts: (VolumeLayout, VolumeLayout),
        dt: Dt,
        fill: f32,
    ) -> Vec<f32> {
        let p = &self.p;
        let (_, _, oh, ow) = p.output_dims();
        let in_dims = (p.in_channels, p.depth, p.height, p.width);
        let out_dims = (p.out_channels, p.depth, oh, ow);
        let x = relayout(&self.x, in_dims, layouts.0, false);
        let skip = self
            .skip
            .as_ref()
            .map(|s| relayout(s, out_dims, layouts.1, false));
        let mut out = vec![f32::NAN; p.output_len().unwrap()];
        let mut scratch = vec![fill; nca_scratch_len(p).unwrap() + 3];
        let variant = NcaVariant {
            isa,
            input: layouts.0,
            output: layouts.1,
        };
        nca_with(
            variant,
            p,
            &x,
            &self.level(),
            &self.weights(dt),
            skip.as_deref(),
            &mut out,
            &mut scratch,
        )
        .unwrap();
        relayout(&out, out_dims, layouts.1, true)
    }
}

/// Index in `layout` of channel-first element `(ci, l, px)` of a `(C, D, h w)` volume.
fn layout_index(
    layout: VolumeLayout,
    (c, d, plane): (usize, usize, usize),
    ci: usize,
    l: usize,
    px: usize,
) -> usize {
    match layout {
        VolumeLayout::ChannelFirst => (ci * d + l) * plane + px,
        VolumeLayout::PixelMajor => (px * d + l) * c + ci,
    }
}

/// A channel-first `(C, D, h, w)` volume in `layout` (`back`: a volume in `layout` as
/// channel-first).
fn relayout(
    v: &[f32],
    (c, d, h, w): (usize, usize, usize, usize),
    layout: VolumeLayout,
    back: bool,
) -> Vec<f32> {
    let mut out = vec![0.0; v.len()];
    for ci in 0..c {
        for l in 0..d {
            for px in 0..h * w {
                let cf = layout_index(VolumeLayout::ChannelFirst, (c, d, h * w), ci, l, px);
                let other = layout_index(layout, (c, d, h * w), ci, l, px);
                if back {
                    out[cf] = v[other];
                } else {
                    out[other] = v[cf];
                }
            }
        }
    }
    out
}

/// Every instruction-set variant this machine runs against the scalar reference at awkward
/// sizes (channels not a multiple of the 4-channel block, candidates not a multiple of the
/// 8-lane chunk, odd maps), both strides, the up layer, GCA, every weight dtype, every pair of
/// volume layouts, scratch full of NaN or of large numbers. The portable variant adds in the reference's order; AVX2 fuses
/// multiply and add, so both are held to 1e-5 relative to the output's scale.
#[test]
fn every_variant_matches_the_scalar_reference() {
    let mut rng = Rng::new(0x51AD);
    let variants: Vec<Isa> = Isa::available().collect();
    assert!(variants.contains(&Isa::Scalar) && variants.contains(&Isa::Portable));
    // Built with the `std` feature (the kernel's tests are), detection finds the CPU's.
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        assert!(variants.contains(&Isa::Avx2Fma), "AVX2 + FMA not detected");
    }
    #[cfg(target_arch = "aarch64")]
    assert!(variants.contains(&Isa::Neon), "NEON is part of aarch64");
    let shapes = [
        // (cin, cout, d, h, w, stride, up, mode)
        (1, 4, 48, 6, 10, 1, false, Aggregation::Nca),
        (3, 5, 13, 7, 5, 1, false, Aggregation::Nca),
        (2, 3, 8, 8, 6, 2, false, Aggregation::Nca),
        (5, 1, 17, 4, 6, 1, false, Aggregation::Nca),
        (2, 3, 9, 3, 4, 1, true, Aggregation::Nca),
        (4, 2, 32, 5, 5, 1, false, Aggregation::Gca),
        (2, 2, 1, 3, 3, 1, false, Aggregation::Nca),
        (1, 1, 2, 1, 1, 1, false, Aggregation::Gca),
        // The fixed-width interpolation at the network's wider inputs.
        (8, 2, 5, 3, 4, 1, false, Aggregation::Nca),
        (16, 1, 3, 4, 6, 2, false, Aggregation::Nca),
    ];
    let cf = VolumeLayout::ChannelFirst;
    let pm = VolumeLayout::PixelMajor;
    let runs = [
        (f32::NAN, (cf, cf)),
        (1e30, (pm, pm)),
        (f32::NAN, (cf, pm)),
        (1e30, (pm, cf)),
    ];
    let mut compared = 0;
    for (cin, cout, d, h, w, stride, up, mode) in shapes {
        let c = Case::new(&mut rng, cin, cout, d, h, w, stride, up, mode, 0.8);
        for dt in ALL_DTYPES {
            let want = c.run_with(Isa::Scalar, (cf, cf), dt, f32::NAN);
            let scale = want.iter().fold(1e-3f32, |m, v| m.max(v.abs()));
            for &isa in &variants[1..] {
                for (fill, layouts) in runs {
                    let got = c.run_with(isa, layouts, dt, fill);
                    let what = format!(
                        "{} {layouts:?} {cin}->{cout} D{d} {h}x{w} s{stride} {dt:?}",
                        isa.name()
                    );
                    let worst = got
                        .iter()
                        .zip(&want)
                        .map(|(g, r)| {
                            assert!(g.is_finite(), "{what}: non-finite output");
                            (g - r).abs() / scale
                        })
                        .fold(0.0f32, f32::max);
                    assert!(
                        worst <= 1e-5,
                        "{what}: max error {worst:e} of scale {scale}"
                    );
                    compared += 1;
                }
            }
        }
    }
    assert!(compared >= shapes.len() * ALL_DTYPES.len() * runs.len());
}

/// The layer with `f16` volumes in and out (and an `f16` skip, separate or in place) on the
/// variant `isa`: `x` and the skip are the case's values rounded to `f16`; the result is
/// widened and channel-first.
fn run_f16(c: &Case, isa: Isa, layouts: (VolumeLayout, VolumeLayout), in_place: bool) -> Vec<f32> {
    let p = &c.p;
    let (_, _, oh, ow) = p.output_dims();
    let in_dims = (p.in_channels, p.depth, p.height, p.width);
    let out_dims = (p.out_channels, p.depth, oh, ow);
    let half = |v: &[f32]| -> Vec<f16> { v.iter().map(|&a| VolumeElement::from_f32(a)).collect() };
    let x = half(&relayout(&c.x, in_dims, layouts.0, false));
    let skip = c
        .skip
        .as_ref()
        .map(|s| half(&relayout(s, out_dims, layouts.1, false)));
    let mut scratch = vec![f32::NAN; nca_scratch_len(p).unwrap() + 3];
    let variant = NcaVariant {
        isa,
        input: layouts.0,
        output: layouts.1,
    };
    let (level, weights) = (c.level(), c.weights(Dt::F32));
    let out = match (&skip, in_place) {
        (Some(s), true) => {
            let mut out = s.clone();
            nca_onto_skip_with(variant, p, &x, &level, &weights, &mut out, &mut scratch).unwrap();
            out
        }
        _ => {
            let mut out = vec![f16::NAN; p.output_len().unwrap()];
            nca_with(
                variant,
                p,
                &x,
                &level,
                &weights,
                skip.as_deref(),
                &mut out,
                &mut scratch,
            )
            .unwrap();
            out
        }
    };
    let wide: Vec<f32> = out.iter().map(|v| v.to_f32()).collect();
    relayout(&wide, out_dims, layouts.1, true)
}

/// `f16` volumes change nothing but the rounding: on every variant and pair of layouts, the
/// layer reading and writing `f16` gives, to the bit, the `f32` layer's outputs on the same
/// (rounded) input and skip, each rounded to `f16` once, with a separate skip and in place;
/// outputs past +-65504 saturate there.
#[test]
fn f16_volumes_are_the_f32_layer_rounded_once() {
    let mut rng = Rng::new(0xF16);
    let shapes = [
        // (cin, cout, d, h, w, stride, up, input scale)
        (1, 4, 48, 6, 10, 1, false, 1.0),
        (3, 5, 13, 7, 5, 1, false, 1.0),
        (2, 3, 9, 3, 4, 1, true, 1.0),
        // An up layer whose skip runs are one eight-lane chunk and a tail.
        (4, 9, 5, 4, 6, 1, true, 1.0),
        (8, 2, 5, 3, 4, 1, false, 1.0),
        (16, 1, 3, 4, 6, 2, false, 1.0),
        // Outputs far past the f16 range.
        (4, 9, 8, 4, 4, 1, false, 3e5),
    ];
    let cf = VolumeLayout::ChannelFirst;
    let pm = VolumeLayout::PixelMajor;
    let mut saturated = 0;
    for (cin, cout, d, h, w, stride, up, scale) in shapes {
        let mut c = Case::new(
            &mut rng,
            cin,
            cout,
            d,
            h,
            w,
            stride,
            up,
            Aggregation::Nca,
            0.8,
        );
        // The f32 run sees exactly the values the f16 run stores.
        let round = |v: &mut Vec<f32>| {
            for a in v.iter_mut() {
                *a = <f16 as VolumeElement>::from_f32(*a * scale).to_f32();
            }
        };
        round(&mut c.x);
        if let Some(s) = c.skip.as_mut() {
            round(s);
        }
        for isa in Isa::available() {
            let pairs: &[(VolumeLayout, VolumeLayout)] = if isa == Isa::Scalar {
                &[(cf, cf)]
            } else {
                &[(cf, cf), (pm, pm), (cf, pm), (pm, cf)]
            };
            for &layouts in pairs {
                let want = c.run_with(isa, layouts, Dt::F32, f32::NAN);
                for in_place in [false, true] {
                    let got = run_f16(&c, isa, layouts, in_place);
                    for (i, (g, r)) in got.iter().zip(&want).enumerate() {
                        let r16 = <f16 as VolumeElement>::from_f32(*r).to_f32();
                        assert_eq!(
                            g.to_bits(),
                            r16.to_bits(),
                            "{} {layouts:?} {cin}->{cout} D{d} up {up} in place {in_place} \
                             element {i}: {g} against {r} rounded to {r16}",
                            isa.name()
                        );
                        if r.abs() > 65504.0 {
                            saturated += 1;
                        }
                    }
                }
            }
        }
    }
    assert!(saturated > 0, "no output reached the saturation");
}

/// Bilinear sample of one `h x w` plane at `(x, y)`, zeros outside (grid_sample, aligned).
fn bilinear(plane: &[f32], h: usize, w: usize, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let mut acc = 0.0;
    for (yy, wy) in [(y0, 1.0 - (y - y0)), (y0 + 1.0, y - y0)] {
        for (xx, wx) in [(x0, 1.0 - (x - x0)), (x0 + 1.0, x - x0)] {
            if xx >= 0.0 && yy >= 0.0 && (xx as usize) < w && (yy as usize) < h {
                acc += wy * wx * f64::from(plane[yy as usize * w + xx as usize]);
            }
        }
    }
    acc
}

/// The oracle's `(output, offsets (18, h', w'), omega (9, h', w'))`.
fn oracle(c: &Case, conv_w: &[f64], off_w: &[f64]) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let p = &c.p;
    let (cin, d, h, w, s) = (p.in_channels, p.depth, p.height, p.width, p.stride);
    let plane = h * w;
    let (ho, wo) = (h / s, w / s);
    let gp = ho * wo;
    let nca = p.mode == Aggregation::Nca;
    let [fx, fy, cx, cy] = c.k.map(f64::from);
    let mut gather = vec![0.0f64; cin * 9 * d * gp];
    let mut offsets = vec![0.0f64; 18 * gp];
    let mut omegas = vec![1.0f64; 9 * gp];
    for i in 0..ho {
        for j in 0..wo {
            let (yc, xc) = ((s * i) as f64, (s * j) as f64);
            for k in 0..9 {
                let bx = (xc + (k % 3) as f64 - 1.0).clamp(0.0, (w - 1) as f64);
                let by = (yc + (k / 3) as f64 - 1.0).clamp(0.0, (h - 1) as f64);
                let (mut px, mut py) = (bx, by);
                if nca {
                    let mut raw = [0.0f64; 2];
                    for (axis, r) in raw.iter_mut().enumerate() {
                        let ch = 2 * k + axis;
                        let mut acc = f64::from(c.offset_bias[ch]);
                        for ci in 0..3 {
                            for ky in 0..3 {
                                for kx in 0..3 {
                                    let yy = (s * i + ky) as i64 - 1;
                                    let xx = (s * j + kx) as i64 - 1;
                                    if yy < 0 || xx < 0 || yy >= h as i64 || xx >= w as i64 {
                                        continue;
                                    }
                                    acc += off_w[ch * 27 + ci * 9 + ky * 3 + kx]
                                        * f64::from(
                                            c.normal[ci * plane + yy as usize * w + xx as usize],
                                        );
                                }
                            }
                        }
                        *r = 2.0 * acc.tanh();
                        offsets[ch * gp + i * wo + j] = *r;
                    }
                    px = (bx + raw[0]).clamp(0.0, (w - 1) as f64);
                    py = (by + raw[1]).clamp(0.0, (h - 1) as f64);
                }
                let smp = |m: &[f32], ch: usize| bilinear(&m[ch * plane..], h, w, px, py);
                let n = [smp(&c.normal, 0), smp(&c.normal, 1), smp(&c.normal, 2)];
                let base = f64::from(c.depth_base);
                let (s_k, t_k) = (base + smp(&c.start, 0), smp(&c.step, 0));
                let num = n[0] * (xc - cx) / fx + n[1] * (yc - cy) / fy + n[2];
                let mut den = n[0] * (px - cx) / fx + n[1] * (py - cy) / fy + n[2];
                if den.abs() < 1e-8 {
                    den = den.signum() * 1e-8 * f64::from(u8::from(den != 0.0));
                }
                let rho = if (num / den).is_finite() {
                    num / den
                } else {
                    1.0
                };
                let mut omega = 1.0;
                if nca {
                    let (mut dot, mut aa, mut bb) = (0.0, 0.0, 0.0);
                    for f in 0..p.feat_channels {
                        let a = f64::from(c.feat[f * plane + s * i * w + s * j]);
                        let b = smp(&c.feat, f);
                        dot += a * b;
                        aa += a * a;
                        bb += b * b;
                    }
                    omega = 0.5 * (1.0 + dot / (aa.sqrt() * bb.sqrt()).max(1e-6));
                    omegas[k * gp + i * wo + j] = omega;
                }
                let s_c = base + f64::from(c.start[s * i * w + s * j]);
                let t_c = f64::from(c.step[s * i * w + s * j]);
                for l in 0..d {
                    let tau = if d == 1 {
                        0.0
                    } else {
                        (rho * (s_c + l as f64 * t_c) - s_k) / t_k
                    };
                    let t0 = tau.floor();
                    for ch in 0..cin {
                        let mut v = 0.0;
                        for (tt, wt) in [(t0, 1.0 - (tau - t0)), (t0 + 1.0, tau - t0)] {
                            if tt >= 0.0 && (tt as usize) < d {
                                let sl = &c.x[(ch * d + tt as usize) * plane..];
                                v += wt * bilinear(sl, h, w, px, py);
                            }
                        }
                        gather[((ch * 9 + k) * d + l) * gp + i * wo + j] = v * omega;
                    }
                }
            }
        }
    }
    // (3,1,1) conv, bias, (shuffle), ReLU, (+ skip).
    let conv_ch = p.out_channels * if p.up { 4 } else { 1 };
    let r = if p.up { 2 } else { 1 };
    let (oh, ow) = (ho * r, wo * r);
    let mut out = vec![0.0f64; p.out_channels * d * oh * ow];
    for oc in 0..conv_ch {
        for l in 0..d {
            for pix in 0..gp {
                let mut acc = c.bias.as_ref().map_or(0.0, |b| f64::from(b[oc]));
                for ic in 0..9 * cin {
                    for t in 0..3 {
                        let z = l as i64 + t as i64 - 1;
                        if z >= 0 && (z as usize) < d {
                            acc += conv_w[(oc * 9 * cin + ic) * 3 + t]
                                * gather[(ic * d + z as usize) * gp + pix];
                        }
                    }
                }
                if p.relu {
                    acc = acc.max(0.0);
                }
                let (i, j) = (pix / wo, pix % wo);
                let (o, y, x) = if p.up {
                    (oc / 4, 2 * i + (oc % 4) / 2, 2 * j + oc % 2)
                } else {
                    (oc, i, j)
                };
                let at = (o * d + l) * oh * ow + y * ow + x;
                out[at] = acc + c.skip.as_ref().map_or(0.0, |sk| f64::from(sk[at]));
            }
        }
    }
    (out, offsets, omegas)
}

fn check(c: &Case, what: &str) {
    for dt in ALL_DTYPES {
        let conv_w = c.conv.dequantised(dt);
        let off_w = c.offset.dequantised(dt);
        let (want, want_off, want_omega) = oracle(c, &conv_w, &off_w);
        let got = c.run(dt);
        assert_close(&format!("{what} {dt:?} output"), &got, &want, 2e-4, 2e-4);
        if let Some(skip) = &c.skip {
            // The in-place form: the output buffer holds the skip on entry.
            let mut onto = skip.clone();
            let mut scratch = vec![f32::NAN; nca_scratch_len(&c.p).unwrap()];
            nca_onto_skip(
                &c.p,
                &c.x,
                &c.level(),
                &c.weights(dt),
                &mut onto,
                &mut scratch,
            )
            .unwrap();
            assert_close(
                &format!("{what} {dt:?} onto skip"),
                &onto,
                &want,
                2e-4,
                2e-4,
            );
        }
        if c.p.mode == Aggregation::Nca {
            let (ho, wo) = c.p.gather_dims();
            let mut off = vec![f32::NAN; 18 * ho * wo];
            let mut omega = vec![f32::NAN; 9 * ho * wo];
            nca_geometry(&c.p, &c.level(), &c.weights(dt), &mut off, &mut omega).unwrap();
            assert_close(
                &format!("{what} {dt:?} offsets"),
                &off,
                &want_off,
                1e-5,
                1e-5,
            );
            assert_close(
                &format!("{what} {dt:?} omega"),
                &omega,
                &want_omega,
                1e-5,
                1e-5,
            );
        }
    }
}

#[test]
fn nca_stride1_matches_oracle() {
    let mut rng = Rng::new(0x4ca1);
    let c = Case::new(&mut rng, 3, 5, 7, 5, 7, 1, false, Aggregation::Nca, 1.5);
    check(&c, "nca s1 3->5 D7 5x7");
}

#[test]
fn nca_stride2_matches_oracle() {
    let mut rng = Rng::new(0x4ca2);
    let c = Case::new(&mut rng, 2, 3, 6, 6, 10, 2, false, Aggregation::Nca, 1.5);
    check(&c, "nca s2 2->3 D6 6x10");
}

#[test]
fn nca_up_layer_matches_oracle() {
    let mut rng = Rng::new(0x4ca3);
    let c = Case::new(&mut rng, 4, 2, 5, 3, 5, 1, true, Aggregation::Nca, 1.5);
    check(&c, "nca up 4->2 D5 3x5");
}

/// Aerial magnitudes: hypotheses ~530 m as offsets from a 520 m base with 2-6 cm steps. The
/// oracle works with the absolute depths in f64; the layer's offset form of `tau` keeps it
/// within the usual tolerance (the literal `rho d - s_k` in f32 loses ~1e-3 of a step here).
#[test]
fn offsets_from_a_depth_base_match_the_absolute_oracle() {
    let mut rng = Rng::new(0x4ca9);
    for (stride, up) in [(1, false), (2, false), (1, true)] {
        let mut c = Case::new(&mut rng, 2, 3, 7, 6, 8, stride, up, Aggregation::Nca, 1.5);
        let plane = 6 * 8;
        c.depth_base = 520.0;
        c.step = rng.vec(plane, 0.02, 0.06);
        c.k[0] = 800.0;
        c.k[1] = 800.0;
        // No bias and a zero skip, so every non-zero output comes from gathered costs.
        c.bias = None;
        if let Some(skip) = c.skip.as_mut() {
            skip.fill(0.0);
        }
        check(&c, &format!("nca base 520 m s{stride} up {up}"));
        // Not a trivial case: many neighbours' indices land inside the list (ReLU zeroes
        // about half of the rest).
        let (want, _, _) = oracle(
            &c,
            &c.conv.dequantised(Dt::F32),
            &c.offset.dequantised(Dt::F32),
        );
        let live = want.iter().filter(|v| v.abs() > 1e-6).count();
        assert!(live * 4 > want.len(), "{live} of {}", want.len());
    }
}

#[test]
fn gca_matches_oracle_and_ignores_offsets_and_features() {
    let mut rng = Rng::new(0x4ca4);
    let mut c = Case::new(&mut rng, 3, 4, 5, 4, 6, 2, false, Aggregation::Gca, 1.5);
    check(&c, "gca s2 3->4 D5 4x6");
    let before = c.run(Dt::F32);
    // GCA needs neither offset weights nor features: empty slices are fine.
    c.offset = WeightSet::new(vec![], 1);
    c.offset_bias.clear();
    c.feat.clear();
    c.p.feat_channels = 0;
    assert_eq!(c.run(Dt::F32), before);
    let mut up = Case::new(&mut rng, 2, 3, 4, 3, 3, 1, true, Aggregation::Gca, 1.0);
    up.bias = None;
    up.p.relu = false;
    check(&up, "gca up 2->3 D4 3x3 no bias no relu");
}

#[test]
fn depth_one_and_single_pixel_maps() {
    let mut rng = Rng::new(0x4ca5);
    check(
        &Case::new(&mut rng, 2, 3, 1, 4, 3, 1, false, Aggregation::Nca, 1.0),
        "D1",
    );
    check(
        &Case::new(&mut rng, 1, 2, 3, 1, 1, 1, false, Aggregation::Nca, 1.0),
        "1x1",
    );
    check(
        &Case::new(&mut rng, 1, 2, 3, 1, 1, 1, true, Aggregation::Nca, 1.0),
        "1x1 up",
    );
}

#[test]
fn zero_normals_give_unit_ratio() {
    let mut rng = Rng::new(0x4ca6);
    let mut c = Case::new(&mut rng, 2, 2, 5, 4, 4, 1, false, Aggregation::Nca, 1.0);
    c.normal.iter_mut().for_each(|v| *v = 0.0);
    check(&c, "zero normals");
    // With rho = 1 and one shared hypothesis list, tau = l: the centre neighbour with zero
    // offsets reads the input itself (GCA, identity conv on neighbour 4, depth tap 1).
    let mut g = Case::new(&mut rng, 1, 1, 4, 3, 3, 1, false, Aggregation::Gca, 1.0);
    g.normal.iter_mut().for_each(|v| *v = 0.0);
    g.start.iter_mut().for_each(|v| *v = 10.0);
    g.step.iter_mut().for_each(|v| *v = 0.5);
    let mut w = vec![0.0; 27];
    w[4 * 3 + 1] = 1.0;
    g.conv = WeightSet::new(w, 1);
    g.bias = None;
    g.p.relu = false;
    let got = g.run(Dt::F32);
    let want: Vec<f64> = g.x.iter().map(|&v| f64::from(v)).collect();
    assert_close(
        "identity through the centre neighbour",
        &got,
        &want,
        1e-6,
        1e-6,
    );
}

#[test]
fn typed_errors() {
    let mut rng = Rng::new(0x4ca7);
    let c = Case::new(&mut rng, 2, 3, 4, 4, 6, 2, false, Aggregation::Nca, 1.0);
    let need = nca_scratch_len(&c.p).unwrap();
    // The larger of the two paths. Reference: column 9 C D, weights per tap 3 x C_out x 9 C,
    // one row 9 C x 3, samples C D, depth taps 4 D and one output row D. Fast: the GEMM's
    // weights 9 C x 3 by round_up(C_out, 8) and its bias, one row, nine neighbours' padded
    // samples 9 (D + 2) C, the padded column (round_up(D, 8) + 2) 9 C, the accumulators
    // round_up(D, 8) x round_up(C_out, 8), depth taps 3 D.
    let reference = 2 * 9 * 4 + 3 * (2 * 9 * 3) + 2 * 9 * 3 + 2 * 4 + 4 * 4 + 4;
    let fast = (2 * 9 * 3) * 8 + 8 + 2 * 9 * 3 + 9 * 6 * 2 + 10 * (2 * 9) + 8 * 8 + 3 * 4;
    assert_eq!(need, reference.max(fast));
    let lv = c.level();
    let wts = c.weights(Dt::F32);
    let mut out = vec![0.0; c.p.output_len().unwrap()];
    let mut scratch = vec![0.0; need];
    let skip_wrong = out.clone();
    // Scratch one short.
    assert_eq!(
        nca(
            &c.p,
            &c.x,
            &lv,
            &wts,
            None,
            &mut out,
            &mut scratch[..need - 1]
        ),
        Err(Error::Shape(ShapeError::ScratchTooSmall {
            need,
            have: need - 1
        }))
    );
    let bad = |f: &dyn Fn(&mut NcaParams)| {
        let mut p = c.p;
        f(&mut p);
        p
    };
    for (p, what) in [
        (bad(&|p| p.stride = 3), "nca stride"),
        (bad(&|p| p.height = 5), "nca height not divisible by stride"),
        (bad(&|p| p.width = 7), "nca width not divisible by stride"),
    ] {
        assert!(
            matches!(
                nca(&p, &c.x, &lv, &wts, None, &mut out, &mut scratch),
                Err(Error::Shape(ShapeError::Unsupported { what: w, .. })) if w == what
            ),
            "{what}"
        );
    }
    let up2 = bad(&|p| p.up = true);
    assert!(matches!(
        nca(&up2, &c.x, &lv, &wts, None, &mut out, &mut scratch),
        Err(Error::Shape(ShapeError::Unsupported {
            what: "nca up-layer stride",
            ..
        }))
    ));
    for (p, what) in [
        (bad(&|p| p.depth = 0), "nca depth"),
        (bad(&|p| p.in_channels = 0), "nca in_channels"),
        (bad(&|p| p.feat_channels = 0), "nca feat_channels"),
    ] {
        assert_eq!(
            nca(&p, &c.x, &lv, &wts, None, &mut out, &mut scratch),
            Err(Error::Shape(ShapeError::ZeroDimension { what }))
        );
    }
    let mismatch = |r: adr_mvs_kernel::error::Result<()>, what: &str| {
        assert!(
            matches!(r, Err(Error::Shape(ShapeError::LengthMismatch { what: w, .. })) if w == what),
            "{what}: {r:?}"
        );
    };
    mismatch(
        nca(&c.p, &c.x[1..], &lv, &wts, None, &mut out, &mut scratch),
        "nca input",
    );
    mismatch(
        nca(&c.p, &c.x, &lv, &wts, None, &mut out[1..], &mut scratch),
        "nca output",
    );
    mismatch(
        nca(
            &c.p,
            &c.x,
            &lv,
            &wts,
            Some(&skip_wrong),
            &mut out,
            &mut scratch,
        ),
        "nca skip",
    );
    let short = NcaLevel {
        step: &c.step[1..],
        ..lv
    };
    mismatch(
        nca(&c.p, &c.x, &short, &wts, None, &mut out, &mut scratch),
        "nca step",
    );
    let short = NcaLevel {
        feat: &c.feat[1..],
        ..lv
    };
    mismatch(
        nca(&c.p, &c.x, &short, &wts, None, &mut out, &mut scratch),
        "nca feat",
    );
    let short = NcaLevel {
        normal: &c.normal[3..],
        ..lv
    };
    mismatch(
        nca(&c.p, &c.x, &short, &wts, None, &mut out, &mut scratch),
        "nca normal",
    );
    let conv = &c.conv.f32s[1..];
    let w2 = NcaWeights {
        conv: Weights::f32(conv),
        ..wts
    };
    mismatch(
        nca(&c.p, &c.x, &lv, &w2, None, &mut out, &mut scratch),
        "nca conv weight",
    );
    let w2 = NcaWeights {
        bias: Some(&[0.0; 2]),
        ..wts
    };
    mismatch(
        nca(&c.p, &c.x, &lv, &w2, None, &mut out, &mut scratch),
        "nca bias",
    );
    let w2 = NcaWeights {
        offset_bias: &[0.0; 17],
        ..wts
    };
    mismatch(
        nca(&c.p, &c.x, &lv, &w2, None, &mut out, &mut scratch),
        "nca offset bias",
    );
    let w2 = NcaWeights {
        offset: Weights::f32(&[0.0; 10]),
        ..wts
    };
    mismatch(
        nca(&c.p, &c.x, &lv, &w2, None, &mut out, &mut scratch),
        "nca offset weight",
    );
    // An up layer without its skip.
    let mut rng = Rng::new(1);
    let u = Case::new(&mut rng, 1, 1, 2, 2, 2, 1, true, Aggregation::Nca, 1.0);
    let mut uo = vec![0.0; u.p.output_len().unwrap()];
    let mut us = vec![0.0; nca_scratch_len(&u.p).unwrap()];
    mismatch(
        nca(
            &u.p,
            &u.x,
            &u.level(),
            &u.weights(Dt::F32),
            None,
            &mut uo,
            &mut us,
        ),
        "nca skip",
    );
    // Adding onto a skip in place: only an up layer, and the buffer is the output's size.
    mismatch(
        nca_onto_skip(&c.p, &c.x, &lv, &wts, &mut out, &mut scratch),
        "nca skip",
    );
    mismatch(
        nca_onto_skip(
            &u.p,
            &u.x,
            &u.level(),
            &u.weights(Dt::F32),
            &mut uo[1..],
            &mut us,
        ),
        "nca output",
    );
    // Geometry: GCA has none; output lengths are checked.
    let g = NcaParams {
        mode: Aggregation::Gca,
        ..c.p
    };
    assert!(matches!(
        nca_geometry(&g, &lv, &wts, &mut [], &mut []),
        Err(Error::Shape(ShapeError::Unsupported { .. }))
    ));
    mismatch(
        nca_geometry(&c.p, &lv, &wts, &mut [], &mut []),
        "nca offsets output",
    );
    // Overflowing sizes are an error, not a panic.
    let huge = NcaParams {
        in_channels: usize::MAX / 2,
        ..c.p
    };
    assert_eq!(
        nca_scratch_len(&huge),
        Err(Error::Shape(ShapeError::Overflow))
    );
}

#[test]
fn garbage_parameters_never_panic() {
    let mut rng = Rng::new(0x4ca8);
    let data = rng.vec(4096, -3.0, 3.0);
    let mut out = vec![0.0; 4096];
    let mut scratch = vec![0.0; 4096];
    for _ in 0..3000 {
        let p = NcaParams {
            in_channels: rng.below(4),
            out_channels: rng.below(4),
            depth: rng.below(5),
            height: rng.below(6),
            width: rng.below(6),
            feat_channels: rng.below(3),
            stride: rng.below(4),
            up: rng.below(2) == 1,
            relu: rng.below(2) == 1,
            mode: if rng.below(2) == 1 {
                Aggregation::Nca
            } else {
                Aggregation::Gca
            },
        };
        let mut len = || rng.below(600);
        let (lx, ls, lt, ln, lf, lo, lc, lb, lob, lk, lout, lsc) = (
            len(),
            len(),
            len(),
            len(),
            len(),
            len(),
            len(),
            len(),
            len(),
            len(),
            len(),
            len(),
        );
        let lv = NcaLevel {
            start: &data[..ls],
            step: &data[..lt],
            normal: &data[..ln],
            feat: &data[..lf],
            fx: 0.0,
            fy: 1.0,
            cx: f32::NAN,
            cy: 2.0,
            depth_base: f32::INFINITY,
        };
        let w = NcaWeights {
            conv: Weights::f32(&data[..lc]),
            bias: (lb % 2 == 0).then(|| &data[..lb]),
            offset: Weights::f32(&data[..lo]),
            offset_bias: &data[..lob],
        };
        let skip = (lk % 2 == 0).then(|| &data[..lk]);
        let _ = nca(
            &p,
            &data[..lx],
            &lv,
            &w,
            skip,
            &mut out[..lout],
            &mut scratch[..lsc],
        );
        let _ = nca_geometry(&p, &lv, &w, &mut out[..lout], &mut scratch[..lsc]);
    }
}
