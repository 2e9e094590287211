//! conv2d: scalar reference vs the fast path on the network's layer kinds (FPN-shaped, at a
//! small tile). Run with `cargo bench -p adr-mvs-kernel --bench conv`.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::ops::conv2d::{
    conv2d, conv2d_reference, Conv2dParams, FusedActivation, PadMode,
};
use adr_mvs_kernel::weights::Weights;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use half::f16;
use std::hint::black_box;
use std::time::Duration;

/// Deterministic pseudo-random values in [-1, 1).
fn values(n: usize, seed: u32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s >> 8) as f32 / (1u32 << 23) as f32 - 1.0
        })
        .collect()
}

type ConvFn =
    fn(Conv2dParams, &[f32], Weights<'_>, Option<&[f32]>, &mut [f32]) -> adr_mvs_kernel::Result<()>;

fn cases() -> Vec<(&'static str, Conv2dParams)> {
    vec![
        (
            "3x3s1_8to8_64x96",
            Conv2dParams::new(8, 8, 64, 96, 3, 1, 1).with_activation(FusedActivation::Relu),
        ),
        (
            "5x5s2_8to16_64x96",
            Conv2dParams::new(8, 16, 64, 96, 5, 2, 2),
        ),
        (
            "3x3s1_16to16_32x48",
            Conv2dParams::new(16, 16, 32, 48, 3, 1, 1),
        ),
        (
            "dw3x3_16_32x48_repl",
            Conv2dParams::new(16, 16, 32, 48, 3, 1, 1)
                .with_groups(16)
                .with_pad_mode(PadMode::Replicate),
        ),
        (
            "1x1_32to32_16x24",
            Conv2dParams::new(32, 32, 16, 24, 1, 1, 0),
        ),
    ]
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("conv2d");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    for (name, p) in cases() {
        let input = values(p.input_len().unwrap(), 1);
        let w32 = values(p.weight_len().unwrap(), 2);
        let w16: Vec<f16> = w32.iter().map(|&v| f16::from_f32(v)).collect();
        let bias = values(p.out_channels, 3);
        let mut out = vec![0.0f32; p.output_len().unwrap()];
        group.throughput(Throughput::Elements(p.macs().unwrap() as u64));
        let variants: [(&str, ConvFn); 2] = [("reference", conv2d_reference), ("fast", conv2d)];
        for (variant, f) in variants {
            for (dt, w) in [("f32", Weights::f32(&w32)), ("f16", Weights::f16(&w16))] {
                group.bench_with_input(
                    BenchmarkId::new(format!("{variant}/{dt}"), name),
                    &p,
                    |b, &p| {
                        b.iter(|| {
                            f(p, black_box(&input), w, Some(&bias), black_box(&mut out)).unwrap()
                        });
                    },
                );
            }
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
