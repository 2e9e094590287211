//! Throughput of the kernel's elementary functions against the micromath candidates, and of
//! the softmax / attention operators built on them.
//!
//! `cargo bench -p adr-mvs-kernel --bench math`. Host numbers only indicate relative cost;
//! see `docs/numerics.md`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use adr_mvs_kernel::math;
use adr_mvs_kernel::ops::activation;
use adr_mvs_kernel::ops::attention::{attention_scratch_len, channel_attention};
use adr_mvs_kernel::ops::softmax::{
    depth_regression, softmax_depth, softmax_regression, Hypotheses,
};
use adr_mvs_kernel::simd::Isa;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use micromath::F32Ext;
use std::hint::black_box;

const LEN: usize = 4096;

fn inputs(lo: f32, hi: f32) -> Vec<f32> {
    (0..LEN)
        .map(|i| lo + (hi - lo) * i as f32 / LEN as f32)
        .collect()
}

fn elementary(c: &mut Criterion) {
    let mut g = c.benchmark_group("elementary");
    g.throughput(Throughput::Elements(LEN as u64));
    let neg = inputs(-87.0, 0.0);
    let sym = inputs(-20.0, 20.0);
    let mut out = vec![0.0f32; LEN];
    type Case<'a> = (&'static str, &'a [f32], fn(f32) -> f32);
    let cases: [Case<'_>; 8] = [
        ("exp/libm", &neg, math::exp),
        ("exp/micromath", &neg, F32Ext::exp),
        ("sigmoid/kernel", &sym, math::sigmoid),
        ("sigmoid/micromath", &sym, |x| 1.0 / (1.0 + F32Ext::exp(-x))),
        ("softplus/kernel", &sym, math::softplus),
        ("tanh/libm", &sym, math::tanh),
        ("gelu/kernel", &sym, math::gelu),
        ("rsqrt/kernel", &neg, |x| math::rsqrt(-x + 1.0)),
    ];
    for (name, xs, f) in cases {
        g.bench_function(name, |b| {
            b.iter(|| {
                for (o, &x) in out.iter_mut().zip(black_box(xs)) {
                    *o = f(x);
                }
                black_box(&out);
            })
        });
    }
    // The slice form on every variant (the DPM's MLP takes it): erfc eight at a time on the
    // vector ones; each iteration copies the inputs in first.
    for isa in Isa::available() {
        g.bench_function(format!("gelu_inplace/{}", isa.name()), |b| {
            b.iter(|| {
                out.copy_from_slice(black_box(&sym));
                activation::gelu_inplace_with(isa, &mut out).unwrap();
                black_box(&out);
            })
        });
    }
    g.finish();
}

fn depth_readout(c: &mut Criterion) {
    let (d, n) = (48, 1024);
    let x: Vec<f32> = (0..d * n)
        .map(|i| ((i * 7919) % 97) as f32 * 0.3 - 10.0)
        .collect();
    let hyp: Vec<f32> = (0..d).map(|l| 450.0 + l as f32 * 100.0 / 47.0).collect();
    let mut p = vec![0.0f32; d * n];
    let mut depth = vec![0.0f32; n];
    let mut g = c.benchmark_group("depth_readout_48x1024");
    g.throughput(Throughput::Elements((d * n) as u64));
    g.bench_function("softmax_then_regression", |b| {
        b.iter(|| {
            softmax_depth(black_box(&x), d, n, &mut p).unwrap();
            depth_regression(&p, d, n, Hypotheses::Shared(&hyp), &mut depth).unwrap();
            black_box(&depth);
        })
    });
    g.bench_function("fused", |b| {
        b.iter(|| {
            softmax_regression(
                black_box(&x),
                d,
                n,
                Hypotheses::Shared(&hyp),
                &mut depth,
                None,
            )
            .unwrap();
            black_box(&depth);
        })
    });
    g.finish();
}

fn attention(c: &mut Criterion) {
    let (ch, n) = (16, 1024);
    let q: Vec<f32> = (0..ch * n)
        .map(|i| ((i * 31) % 17) as f32 * 0.1 - 0.8)
        .collect();
    let k: Vec<f32> = (0..ch * n)
        .map(|i| ((i * 13) % 23) as f32 * 0.1 - 1.1)
        .collect();
    let mut dif = vec![0.0f32; ch * n];
    let mut scratch = vec![0.0f32; attention_scratch_len(ch)];
    let mut g = c.benchmark_group("channel_attention_16x1024");
    g.throughput(Throughput::Elements((ch * ch * n) as u64));
    g.bench_function("stream", |b| {
        b.iter(|| {
            channel_attention(black_box(&q), &k, &k, ch, n, &mut dif, None, &mut scratch).unwrap();
            black_box(&dif);
        })
    });
    g.finish();
}

criterion_group!(benches, elementary, depth_readout, attention);
criterion_main!(benches);
