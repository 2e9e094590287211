//! The view-weight net's fast path (`net::cost::view_weight_with` on every SIMD variant)
//! against its reference loops (`Isa::Scalar`, itself checked against the twin by
//! `tests/golden_net.rs`): awkward pixel counts (blocks of eight with a tail), every weight
//! dtype, NaN samples, and a garbage-filled arena the fast path must not depend on.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
mod support;

use adr_mvs_kernel::arena::Arena;
use adr_mvs_kernel::error::{Error, ShapeError};
use adr_mvs_kernel::net::cost::view_weight_with;
use adr_mvs_kernel::net::weights::{Layer, ViewWeightWeights, VIEW_WEIGHT_CHANNELS};
use adr_mvs_kernel::simd::Isa;
use common::Rng;
use support::{WeightSet, ALL_DTYPES};

/// The net's three layers as weight sets (f32 / f16 / int8) and biases.
struct Net {
    w: [WeightSet; 3],
    b: [Vec<f32>; 3],
}

impl Net {
    fn new(rng: &mut Rng) -> Net {
        let [c0, c1] = VIEW_WEIGHT_CHANNELS;
        Net {
            w: [
                WeightSet::new(rng.vec(c0, -1.5, 1.5), c0),
                WeightSet::new(rng.vec(c1 * c0, -0.6, 0.6), c1),
                WeightSet::new(rng.vec(c1, -1.0, 1.0), 1),
            ],
            b: [
                rng.vec(c0, -0.3, 0.3),
                rng.vec(c1, -0.3, 0.3),
                rng.vec(1, -0.3, 0.3),
            ],
        }
    }
}

/// The weights of every variant at `(depth, n)` on one similarity volume, against the
/// reference; the arena is filled with `fill` first.
fn run_all(net: &Net, sim: &[f32], depth: usize, n: usize, fill: u8) {
    for dt in ALL_DTYPES {
        let layer = |i: usize| Layer {
            weights: net.w[i].view(dt),
            bias: Some(&net.b[i][..]),
        };
        let w = ViewWeightWeights {
            convs: [layer(0), layer(1), layer(2)],
        };
        let mut buf = vec![fill; 128 * n + 256];
        let mut want = vec![0.0f32; n];
        view_weight_with(
            Isa::Scalar,
            &w,
            sim,
            depth,
            n,
            &mut Arena::new(&mut buf),
            &mut want,
        )
        .unwrap();
        for isa in Isa::available().filter(|&i| i != Isa::Scalar) {
            buf.fill(fill);
            let mut got = vec![f32::NAN; n];
            view_weight_with(isa, &w, sim, depth, n, &mut Arena::new(&mut buf), &mut got).unwrap();
            for (j, (&g, &r)) in got.iter().zip(&want).enumerate() {
                let what = format!("{} {dt:?} D={depth} n={n} pixel {j}", isa.name());
                if r.is_nan() {
                    assert!(g.is_nan(), "{what}: {g} where the reference is NaN");
                } else {
                    // One ulp of the sigmoid, plus the FMA variants' fused products.
                    assert!(
                        (g - r).abs() <= 1e-5 * r.abs().max(1e-3),
                        "{what}: {g} vs {r}"
                    );
                }
            }
        }
    }
}

#[test]
fn every_variant_matches_the_reference_at_awkward_sizes() {
    let mut rng = Rng::new(41);
    let net = Net::new(&mut rng);
    for (depth, n) in [(2, 1), (3, 7), (5, 8), (8, 13), (32, 37), (48, 100)] {
        let sim = rng.vec(depth * n, -1.0, 1.0);
        run_all(&net, &sim, depth, n, 0xA5);
    }
}

#[test]
fn nan_samples_propagate_on_every_variant() {
    let mut rng = Rng::new(42);
    let net = Net::new(&mut rng);
    let (depth, n) = (6, 19);
    let mut sim = rng.vec(depth * n, -1.0, 1.0);
    // Pixel 3 has one NaN candidate, pixel 17 (in the tail block) all NaN.
    sim[2 * n + 3] = f32::NAN;
    for l in 0..depth {
        sim[l * n + 17] = f32::NAN;
    }
    run_all(&net, &sim, depth, n, 0xFF);
}

#[test]
fn bad_lengths_are_typed_errors_on_every_variant() {
    let mut rng = Rng::new(43);
    let net = Net::new(&mut rng);
    let layer = |i: usize| Layer {
        weights: net.w[i].view(support::Dt::F32),
        bias: Some(&net.b[i][..]),
    };
    let w = ViewWeightWeights {
        convs: [layer(0), layer(1), layer(2)],
    };
    let sim = vec![0.5f32; 4 * 10];
    let mut buf = vec![0u8; 4096];
    for isa in Isa::available() {
        let mut short = vec![0.0f32; 9];
        let err = view_weight_with(isa, &w, &sim, 4, 10, &mut Arena::new(&mut buf), &mut short);
        assert!(
            matches!(err, Err(Error::Shape(ShapeError::LengthMismatch { .. }))),
            "{err:?}"
        );
    }
}
