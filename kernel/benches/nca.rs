//! The NCA layer at network shapes on every SIMD variant, against this machine's measured
//! FMA peak. Run with `cargo bench -p adr-mvs-kernel --bench nca`.
//!
//! - `fma_peak`: twelve independent chains of 8-lane fused multiply-adds (AVX2 + FMA, where
//!   the CPU has them): the most multiply-adds one core can retire per second, the roofline
//!   ceiling the layer's figures are read against (throughput in elements = MACs).
//! - `nca/<layer>/<variant>`: every U-Net layer of the edge configuration's stage 1 at the
//!   default tile window (96 x 96 half-resolution pixels, D = 48), f32 weights; throughput in
//!   MACs of the `(3,1,1)` convolution after the gather (`h' w' conv_channels 27 C_in D`), so
//!   `Melem/s` reads as MMAC/s.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::ops::nca::{
    nca_scratch_len, nca_with, Aggregation, NcaLevel, NcaParams, NcaVariant, NcaWeights,
    VolumeLayout,
};
use adr_mvs_kernel::simd::Isa;
use adr_mvs_kernel::weights::Weights;
mod common;

use common::values;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::hint::black_box;
use std::time::Duration;

/// Fused multiply-adds per call of [`fma_chains`]: iterations x chains x lanes.
#[cfg(target_arch = "x86_64")]
const FMA_ITERS: usize = 1 << 16;
#[cfg(target_arch = "x86_64")]
const FMA_CHAINS: usize = 12;

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn fma_chains(seed: f32) -> f32 {
    use std::arch::x86_64::{_mm256_fmadd_ps, _mm256_set1_ps, _mm256_storeu_ps};
    let m = _mm256_set1_ps(0.999_999);
    let a = _mm256_set1_ps(1e-7);
    let mut acc = [_mm256_set1_ps(seed); FMA_CHAINS];
    for _ in 0..FMA_ITERS {
        for x in acc.iter_mut() {
            *x = _mm256_fmadd_ps(*x, m, a);
        }
    }
    let mut lanes = [0.0f32; 8];
    let mut sum = 0.0;
    for x in acc {
        // SAFETY: `lanes` holds 8 f32, the store writes exactly 8 (unaligned store).
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), x) };
        sum += lanes.iter().sum::<f32>();
    }
    sum
}

fn fma_peak(c: &mut Criterion) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        let mut g = c.benchmark_group("fma_peak");
        g.throughput(Throughput::Elements((FMA_ITERS * FMA_CHAINS * 8) as u64));
        g.bench_function("avx2_8lane_x12", |b| {
            // SAFETY: the CPU reports AVX2 and FMA (checked above).
            b.iter(|| unsafe { fma_chains(black_box(1.0)) })
        });
        g.finish();
    }
    let _ = c;
}

/// One layer's owned inputs.
struct Layer {
    name: &'static str,
    p: NcaParams,
    x: Vec<f32>,
    start: Vec<f32>,
    step: Vec<f32>,
    normal: Vec<f32>,
    feat: Vec<f32>,
    conv: Vec<f32>,
    bias: Option<Vec<f32>>,
    offset: Vec<f32>,
    offset_bias: Vec<f32>,
    skip: Option<Vec<f32>>,
    /// The logit layer: one channel, no bias, no ReLU, channel-first output.
    last: bool,
}

impl Layer {
    fn new(
        name: &'static str,
        cin: usize,
        cout: usize,
        side: usize,
        stride: usize,
        up: bool,
    ) -> Self {
        let d = 48;
        let p = NcaParams {
            in_channels: cin,
            out_channels: cout,
            depth: d,
            height: side,
            width: side,
            feat_channels: 8,
            stride,
            up,
            relu: cout > 1,
            mode: Aggregation::Nca,
        };
        let n = side * side;
        let conv_ch = cout * if up { 4 } else { 1 };
        let mut normal = values(3 * n, 3, -0.3, 0.3);
        for z in &mut normal[2 * n..] {
            *z = -0.95;
        }
        Layer {
            name,
            p,
            x: values(cin * d * n, 1, -1.0, 1.0),
            start: values(n, 2, -0.6, -0.4),
            step: values(n, 4, 0.02, 0.03),
            normal,
            feat: values(8 * n, 5, -1.0, 1.0),
            conv: values(conv_ch * cin * 27, 6, -0.2, 0.2),
            bias: (cout > 1).then(|| values(conv_ch, 7, -0.1, 0.1)),
            offset: values(18 * 27, 8, -0.5, 0.5),
            offset_bias: values(18, 9, -0.5, 0.5),
            skip: up.then(|| values(p.output_len().unwrap(), 10, -1.0, 1.0)),
            last: cout == 1,
        }
    }

    /// MACs of the depth convolution after the gather.
    fn macs(&self) -> u64 {
        let (ho, wo) = self.p.gather_dims();
        let conv_ch = self.p.out_channels * if self.p.up { 4 } else { 1 };
        (ho * wo * conv_ch * 27 * self.p.in_channels * self.p.depth) as u64
    }
}

fn nca_layers(c: &mut Criterion) {
    // Every layer of the edge configuration's stage-1 U-Net (B = 4) at a 96 x 96
    // half-resolution window, named `l<index>_<in>to<out>_<input side>`; levels 0-3 are
    // 96, 48, 24, 12 pixels square. The last writes channel-first logits, as in `net::unet` (whose fast path transposes the
    // cost volume to pixel-major first).
    let layers = [
        Layer::new("l00_1to4_96", 1, 4, 96, 1, false),
        Layer::new("l01_4to8_96_s2", 4, 8, 96, 2, false),
        Layer::new("l02_8to8_48", 8, 8, 48, 1, false),
        Layer::new("l03_8to16_48_s2", 8, 16, 48, 2, false),
        Layer::new("l04_16to16_24", 16, 16, 24, 1, false),
        Layer::new("l05_16to32_24_s2", 16, 32, 24, 2, false),
        Layer::new("l06_32to32_12", 32, 32, 12, 1, false),
        Layer::new("l07_up_32to16_12", 32, 16, 12, 1, true),
        Layer::new("l08_up_16to8_24", 16, 8, 24, 1, true),
        Layer::new("l09_up_8to4_48", 8, 4, 48, 1, true),
        Layer::new("l10_prob_4to1_96", 4, 1, 96, 1, false),
    ];
    let mut g = c.benchmark_group("nca");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(3));
    for layer in &layers {
        g.throughput(Throughput::Elements(layer.macs()));
        let level = NcaLevel {
            start: &layer.start,
            step: &layer.step,
            normal: &layer.normal,
            feat: &layer.feat,
            fx: 40.0,
            fy: 40.0,
            cx: 24.0,
            cy: 24.0,
            depth_base: 570.0,
        };
        let w = NcaWeights {
            conv: Weights::f32(&layer.conv),
            bias: layer.bias.as_deref(),
            offset: Weights::f32(&layer.offset),
            offset_bias: &layer.offset_bias,
        };
        let mut out = vec![0.0; layer.p.output_len().unwrap()];
        let mut scratch = vec![0.0; nca_scratch_len(&layer.p).unwrap()];
        for isa in Isa::available() {
            let inner = if isa == Isa::Scalar {
                VolumeLayout::ChannelFirst
            } else {
                VolumeLayout::PixelMajor
            };
            let variant = NcaVariant {
                isa,
                input: inner,
                output: if layer.last {
                    VolumeLayout::ChannelFirst
                } else {
                    inner
                },
            };
            g.bench_function(BenchmarkId::new(layer.name, isa.name()), |b| {
                b.iter(|| {
                    nca_with(
                        variant,
                        &layer.p,
                        black_box(&layer.x),
                        &level,
                        &w,
                        layer.skip.as_deref(),
                        &mut out,
                        &mut scratch,
                    )
                    .unwrap()
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, fma_peak, nca_layers);
criterion_main!(benches);
