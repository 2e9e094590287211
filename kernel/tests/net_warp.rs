//! The warp + correlation on every SIMD variant (`net::cost::warp_similarity` with a
//! pixel-major source) against the reference loop (`net::cost::similarity`, channel-first,
//! itself checked against the twin by `tests/golden_net.rs`): channel counts the fast path
//! takes and ones it leaves to the reference loop, awkward map sizes, a source larger than the reference, candidates that
//! land outside the source or behind its camera, NaN features, garbage scratch. Both layouts
//! sum in the same order, so every variant must give the reference's bits.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use adr_mvs_kernel::error::{Error, ShapeError};
use adr_mvs_kernel::geometry::{Camera, Intrinsics, Mat3d, PairHomography};
use adr_mvs_kernel::net::cost::{similarity, warp_similarity, Candidates, Source};
use adr_mvs_kernel::ops::sample::{MapDims, MapLayout};
use adr_mvs_kernel::simd::Isa;
use common::Rng;

/// A rotation about x then y (radians).
fn rotation(ax: f64, ay: f64) -> Mat3d {
    let (sx, cx) = ax.sin_cos();
    let (sy, cy) = ay.sin_cos();
    [
        [cy, sy * sx, sy * cx],
        [0.0, cx, -sx],
        [-sy, cy * sx, cy * cx],
    ]
}

/// `(C, n)` as `(n, C)`.
fn pixel_major(map: &[f32], channels: usize) -> Vec<f32> {
    let n = map.len() / channels;
    let mut out = vec![0.0; map.len()];
    for c in 0..channels {
        for p in 0..n {
            out[p * channels + c] = map[c * n + p];
        }
    }
    out
}

/// One case: `c` channels, an `h x w` reference, an `hs x ws` source, `depth` candidates.
struct Case {
    c: usize,
    dims: (usize, usize),
    source: (usize, usize),
    depth: usize,
}

/// Runs the case; returns how many similarities were 0 (candidates outside the source or
/// behind its camera) and how many there were.
fn run_case(case: &Case, seed: u64) -> (usize, usize) {
    let Case {
        c,
        dims: (h, w),
        source: (hs, ws),
        depth,
    } = *case;
    let mut rng = Rng::new(seed);
    let n = h * w;
    let mut reference = rng.vec(c * n, -1.0, 1.0);
    let mut source = rng.vec(c * hs * ws, -1.0, 1.0);
    // A NaN in each map: it must travel the same way through every variant.
    reference[rng.below(c * n)] = f32::NAN;
    source[rng.below(c * hs * ws)] = f32::NAN;
    let k = Intrinsics::new(w as f32, w as f32, w as f32 / 2.0, h as f32 / 2.0).unwrap();
    let ks = Intrinsics::new(w as f32, w as f32, ws as f32 / 2.0, hs as f32 / 2.0).unwrap();
    let ref_cam = Camera::new(k, rotation(0.0, 0.0), [0.0, 0.0, 0.0]).unwrap();
    // A source camera 2 m aside, turned towards the scene: candidates near 0 m lie behind
    // it, far ones land outside its map.
    let src_cam = Camera::new(ks, rotation(0.05, -0.3), [2.0, 0.3, 0.4]).unwrap();
    let hom = PairHomography::new(&ref_cam, &src_cam).unwrap();
    let base = 3.0;
    let offsets: Vec<f32> = (0..depth * n).map(|_| rng.range(-3.5, 20.0)).collect();
    let candidates = Candidates {
        offsets: &offsets,
        base,
    };
    let dims = MapDims::new(c, h, w);

    let mut want = vec![0.0f32; depth * n];
    let mut scratch = vec![0.0f32; c];
    similarity(
        &reference,
        dims,
        &source,
        MapDims::new(c, hs, ws),
        &hom,
        candidates,
        depth,
        &mut scratch,
        &mut want,
    )
    .unwrap();
    let zeros = want.iter().filter(|v| **v == 0.0).count();

    let turned = pixel_major(&source, c);
    let src = Source {
        features: &turned,
        height: hs,
        width: ws,
        homography: &hom,
        layout: MapLayout::PixelMajor,
    };
    for isa in Isa::available() {
        for fill in [f32::NAN, 1e30] {
            let mut got = vec![-7.0f32; depth * n];
            let mut scratch = vec![fill; c + 3];
            warp_similarity(
                isa,
                &reference,
                dims,
                &src,
                candidates,
                depth,
                &mut scratch,
                &mut got,
            )
            .unwrap();
            for (i, (&g, &r)) in got.iter().zip(&want).enumerate() {
                assert!(
                    g.to_bits() == r.to_bits() || (g.is_nan() && r.is_nan()),
                    "{} C={c} {h}x{w} from {hs}x{ws} D={depth} at {i}: {g} vs {r}",
                    isa.name()
                );
            }
        }
    }
    (zeros, want.len())
}

#[test]
fn every_variant_gives_the_reference_bits_on_a_pixel_major_source() {
    let cases = [
        // The fast path's counts: 8 (the edge model), 16, 32.
        Case {
            c: 8,
            dims: (6, 10),
            source: (6, 10),
            depth: 3,
        },
        Case {
            c: 4,
            dims: (5, 7),
            source: (9, 11),
            depth: 4,
        },
        Case {
            c: 16,
            dims: (3, 13),
            source: (5, 17),
            depth: 5,
        },
        Case {
            c: 32,
            dims: (4, 4),
            source: (4, 4),
            depth: 2,
        },
        // Eight-pixel blocks across rows with a tail of 7, three channel groups.
        Case {
            c: 24,
            dims: (5, 19),
            source: (7, 23),
            depth: 9,
        },
        // Counts that stay on the reference loop (in the pixel-major layout): 1, 3, 4, 20.
        Case {
            c: 1,
            dims: (7, 3),
            source: (8, 8),
            depth: 6,
        },
        Case {
            c: 3,
            dims: (2, 9),
            source: (3, 11),
            depth: 2,
        },
        Case {
            c: 20,
            dims: (5, 5),
            source: (7, 6),
            depth: 3,
        },
    ];
    let (mut zeros, mut all) = (0, 0);
    for (i, case) in cases.iter().enumerate() {
        let (z, n) = run_case(case, 100 + i as u64);
        zeros += z;
        all += n;
    }
    // The cases reach both inside and outside the source (else the zero paths go untested).
    assert!(
        zeros > all / 20 && zeros < all - all / 20,
        "{zeros} of {all} zero"
    );
}

#[test]
fn the_reference_gives_the_same_bits_in_both_layouts() {
    // Channel-first through `warp_similarity` on the reference and on every variant (which
    // falls back to the reference loop for a channel-first source).
    let mut rng = Rng::new(7);
    let (c, h, w, depth) = (8, 4, 6, 3);
    let n = h * w;
    let reference = rng.vec(c * n, -1.0, 1.0);
    let source = rng.vec(c * n, -1.0, 1.0);
    let k = Intrinsics::new(6.0, 6.0, 3.0, 2.0).unwrap();
    let cam = Camera::new(k, rotation(0.0, 0.0), [0.0, 0.0, 0.0]).unwrap();
    let other = Camera::new(k, rotation(0.0, 0.1), [0.5, 0.0, 0.0]).unwrap();
    let hom = PairHomography::new(&cam, &other).unwrap();
    let offsets = rng.vec(depth * n, 1.0, 9.0);
    let candidates = Candidates::absolute(&offsets);
    let dims = MapDims::new(c, h, w);
    let mut want = vec![0.0; depth * n];
    let mut scratch = vec![0.0; c];
    similarity(
        &reference,
        dims,
        &source,
        dims,
        &hom,
        candidates,
        depth,
        &mut scratch,
        &mut want,
    )
    .unwrap();
    let turned = pixel_major(&source, c);
    for (features, layout) in [
        (&source, MapLayout::ChannelFirst),
        (&turned, MapLayout::PixelMajor),
    ] {
        let src = Source {
            features,
            height: h,
            width: w,
            homography: &hom,
            layout,
        };
        let mut got = vec![0.0; depth * n];
        warp_similarity(
            Isa::Scalar,
            &reference,
            dims,
            &src,
            candidates,
            depth,
            &mut scratch,
            &mut got,
        )
        .unwrap();
        let same = got
            .iter()
            .zip(&want)
            .all(|(g, r)| g.to_bits() == r.to_bits());
        assert!(
            same,
            "{layout:?}: the reference loop differs between layouts"
        );
    }
}

#[test]
fn short_slices_and_scratch_are_errors_not_panics() {
    let k = Intrinsics::new(4.0, 4.0, 2.0, 2.0).unwrap();
    let cam = Camera::new(k, rotation(0.0, 0.0), [0.0, 0.0, 0.0]).unwrap();
    let hom = PairHomography::new(&cam, &cam).unwrap();
    let (c, h, w, depth) = (8, 4, 4, 2);
    let reference = vec![0.5; c * h * w];
    let source = vec![0.5; c * h * w];
    let offsets = vec![2.0; depth * h * w];
    let dims = MapDims::new(c, h, w);
    for isa in Isa::available() {
        let src = Source {
            features: &source[1..],
            height: h,
            width: w,
            homography: &hom,
            layout: MapLayout::PixelMajor,
        };
        let mut out = vec![0.0; depth * h * w];
        let e = warp_similarity(
            isa,
            &reference,
            dims,
            &src,
            Candidates::absolute(&offsets),
            depth,
            &mut [0.0; 8],
            &mut out,
        );
        assert!(
            matches!(e, Err(Error::Shape(ShapeError::LengthMismatch { .. }))),
            "{}: {e:?}",
            isa.name()
        );
        let src = Source {
            features: &source,
            ..src
        };
        let e = warp_similarity(
            isa,
            &reference,
            dims,
            &src,
            Candidates::absolute(&offsets),
            depth,
            &mut [0.0; 7],
            &mut out,
        );
        assert!(
            matches!(e, Err(Error::Shape(ShapeError::ScratchTooSmall { .. }))),
            "{}: {e:?}",
            isa.name()
        );
    }
}
