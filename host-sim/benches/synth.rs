//! Synthesising one 768x384 3-view scene (geometry, three renders, priors, statistics).
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use adr_mvs_host_sim::synth::{synthesize_scene, SynthConfig};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn bench_synth(c: &mut Criterion) {
    let cfg = SynthConfig {
        scenes: 1,
        ..SynthConfig::test_preset()
    };
    let mut group = c.benchmark_group("synth");
    group.sample_size(10);
    group.bench_function("scene_768x384_3views", |b| {
        b.iter(|| synthesize_scene(black_box(&cfg), 0).unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench_synth);
criterion_main!(benches);
