//! The warp + correlation of one source view at a whole-image stage-1 shape (a 384 x 192
//! half-resolution map, 8 channels, 48 candidates, as for a 768 x 384 view of the edge
//! model): the reference loop on a channel-first source against every variant on a
//! pixel-major one (the feature store's layout). Run with
//! `cargo bench -p adr-mvs-kernel --bench warp`; throughput in candidates.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::geometry::{Camera, Intrinsics, PairHomography};
use adr_mvs_kernel::net::cost::{warp_similarity, Candidates, Source};
use adr_mvs_kernel::ops::sample::{MapDims, MapLayout};
use adr_mvs_kernel::simd::Isa;
mod common;

use common::values;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::hint::black_box;
use std::time::Duration;

fn warp(c: &mut Criterion) {
    let (ch, h, w, d) = (8usize, 192usize, 384usize, 48usize);
    let n = h * w;
    let reference = values(ch * n, 1, -0.5, 0.5);
    let channel_first = values(ch * n, 2, -0.5, 0.5);
    let mut pixel_major = vec![0.0; ch * n];
    for c in 0..ch {
        for p in 0..n {
            pixel_major[p * ch + c] = channel_first[c * n + p];
        }
    }
    let k = Intrinsics::new(400.0, 400.0, 192.0, 96.0).unwrap();
    let level = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let ref_cam = Camera::new(k, level, [0.0, 0.0, 0.0]).unwrap();
    // A source 5 m aside: candidates 80-120 m away land inside its map, a few outside.
    let src_cam = Camera::new(k, level, [5.0, 1.0, 0.0]).unwrap();
    let hom = PairHomography::new(&ref_cam, &src_cam).unwrap();
    let offsets = values(d * n, 3, 80.0, 120.0);
    let candidates = Candidates {
        offsets: &offsets,
        base: 0.0,
    };
    let dims = MapDims::new(ch, h, w);
    let mut out = vec![0.0; d * n];
    let mut scratch = vec![0.0; ch];
    let mut g = c.benchmark_group("warp");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(4));
    g.throughput(Throughput::Elements((d * n) as u64));
    let runs = [(MapLayout::ChannelFirst, Isa::Scalar)]
        .into_iter()
        .chain(Isa::available().map(|isa| (MapLayout::PixelMajor, isa)));
    for (layout, isa) in runs {
        let features = match layout {
            MapLayout::ChannelFirst => &channel_first,
            MapLayout::PixelMajor => &pixel_major,
        };
        let src = Source {
            features,
            height: h,
            width: w,
            homography: &hom,
            layout,
        };
        let name = format!("{layout:?}").to_lowercase();
        g.bench_function(BenchmarkId::new(name, isa.name()), |b| {
            b.iter(|| {
                warp_similarity(
                    isa,
                    black_box(&reference),
                    dims,
                    &src,
                    candidates,
                    d,
                    &mut scratch,
                    &mut out,
                )
                .unwrap()
            })
        });
    }
    g.finish();
}

criterion_group!(benches, warp);
criterion_main!(benches);
