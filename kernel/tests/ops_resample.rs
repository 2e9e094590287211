//! Resize (nearest, bilinear both alignments), bilinear / trilinear sampling and 1-D depth
//! interpolation against closed-form f64 oracles, hand-checked PyTorch values, typed errors
//! and garbage sweeps.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use adr_mvs_kernel::error::{Error, ShapeError};
use adr_mvs_kernel::ops::interp::{interp_depth, interp_depth_strided, LinearTaps};
use adr_mvs_kernel::ops::resize::{resize_bilinear, resize_nearest, Alignment, ResizeParams};
use adr_mvs_kernel::ops::sample::{
    sample_bilinear, sample_bilinear_grid, sample_trilinear, sample_trilinear_grid, MapDims,
    VolumeDims,
};
use common::{assert_close, Rng};

const SIZE_PAIRS: [((usize, usize), (usize, usize)); 12] = [
    ((1, 1), (5, 3)),
    ((1, 7), (3, 1)),
    ((7, 1), (1, 1)),
    ((5, 9), (10, 18)),
    ((6, 11), (3, 5)),
    ((3, 3), (7, 2)),
    ((4, 6), (4, 6)),
    ((2, 2), (4, 4)),
    ((9, 5), (2, 13)),
    ((1, 4), (1, 9)),
    ((13, 1), (6, 1)),
    ((3, 10), (9, 1)),
];

// ---- resize -------------------------------------------------------------------------------

fn nearest_src(dst: usize, n_in: usize, n_out: usize) -> usize {
    // PyTorch: min(floor(dst * in / out), in - 1), evaluated exactly.
    (((dst * n_in) as f64 / n_out as f64).floor() as usize).min(n_in - 1)
}

/// Source coordinate (i0, i1, lambda) of PyTorch's bilinear, closed form in f64.
fn bilinear_src(dst: usize, n_in: usize, n_out: usize, align: Alignment) -> (usize, usize, f64) {
    let src = match align {
        Alignment::HalfPixel => (((dst as f64 + 0.5) * n_in as f64) / n_out as f64 - 0.5).max(0.0),
        Alignment::Corners if n_out > 1 => (dst * (n_in - 1)) as f64 / (n_out - 1) as f64,
        Alignment::Corners => 0.0,
    };
    let i0 = src.floor() as usize;
    let i1 = if i0 < n_in - 1 { i0 + 1 } else { i0 };
    (i0, i1, src - i0 as f64)
}

fn resize_oracle(p: &ResizeParams, input: &[f32], mode: Option<Alignment>) -> Vec<f64> {
    let (ih, iw, oh, ow) = (p.in_height, p.in_width, p.out_height, p.out_width);
    let at = |c: usize, y: usize, x: usize| f64::from(input[(c * ih + y) * iw + x]);
    let mut out = Vec::new();
    for c in 0..p.channels {
        for oy in 0..oh {
            for ox in 0..ow {
                out.push(match mode {
                    None => at(c, nearest_src(oy, ih, oh), nearest_src(ox, iw, ow)),
                    Some(a) => {
                        let (y0, y1, ly) = bilinear_src(oy, ih, oh, a);
                        let (x0, x1, lx) = bilinear_src(ox, iw, ow, a);
                        (1.0 - ly) * ((1.0 - lx) * at(c, y0, x0) + lx * at(c, y0, x1))
                            + ly * ((1.0 - lx) * at(c, y1, x0) + lx * at(c, y1, x1))
                    }
                });
            }
        }
    }
    out
}

#[test]
fn resize_matches_closed_form() {
    let mut rng = Rng::new(0x2E5);
    for (i, &(src, dst)) in SIZE_PAIRS.iter().enumerate() {
        let c = [3, 1, 5][i % 3];
        let p = ResizeParams::new(c, src, dst);
        let input = rng.vec(c * src.0 * src.1, -1.0, 1.0);
        let n = c * dst.0 * dst.1;
        let mut out = vec![f32::NAN; n];
        resize_nearest(p, &input, &mut out).unwrap();
        assert_close(
            &format!("nearest {p:?}"),
            &out,
            &resize_oracle(&p, &input, None),
            0.0,
            0.0,
        );
        for a in [Alignment::HalfPixel, Alignment::Corners] {
            let mut out = vec![f32::NAN; n];
            resize_bilinear(p, a, &input, &mut out).unwrap();
            let want = resize_oracle(&p, &input, Some(a));
            assert_close(&format!("bilinear {a:?} {p:?}"), &out, &want, 1e-6, 1e-6);
        }
    }
}

#[test]
fn resize_known_pytorch_values() {
    let input = [1.0f32, 2.0, 3.0, 4.0];
    let p = ResizeParams::new(1, (2, 2), (4, 4));
    let mut out = [f32::NAN; 16];
    resize_nearest(p, &input, &mut out).unwrap();
    #[rustfmt::skip]
    let want = [1.0, 1.0, 2.0, 2.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.0, 4.0, 3.0, 3.0, 4.0, 4.0];
    assert_eq!(out, want);
    // F.interpolate(x, size=(4,4), mode="bilinear", align_corners=False).
    resize_bilinear(p, Alignment::HalfPixel, &input, &mut out).unwrap();
    #[rustfmt::skip]
    let want = [1.0, 1.25, 1.75, 2.0, 1.5, 1.75, 2.25, 2.5, 2.5, 2.75, 3.25, 3.5, 3.0, 3.25, 3.75, 4.0];
    assert_close("half-pixel 2x2->4x4", &out, &want.map(f64::from), 1e-6, 0.0);
    // align_corners=True: 1 + x/3 + 2y/3.
    resize_bilinear(p, Alignment::Corners, &input, &mut out).unwrap();
    let want: Vec<f64> = (0..16)
        .map(|i| 1.0 + (i % 4) as f64 / 3.0 + 2.0 * (i / 4) as f64 / 3.0)
        .collect();
    assert_close("corners 2x2->4x4", &out, &want, 1e-6, 0.0);
    // Downsampling a 1x4 row to 1x2 (half-pixel): averages of pairs.
    let p = ResizeParams::new(1, (1, 4), (1, 2));
    let mut out = [f32::NAN; 2];
    resize_bilinear(p, Alignment::HalfPixel, &[0.0, 2.0, 4.0, 6.0], &mut out).unwrap();
    assert_eq!(out, [1.0, 5.0]);
    // Nearest 4 -> 2 picks floor(dst * 2) = 0, 2.
    resize_nearest(p, &[0.0, 2.0, 4.0, 6.0], &mut out).unwrap();
    assert_eq!(out, [0.0, 4.0]);
}

fn shape_err(r: Result<(), Error>) -> ShapeError {
    match r {
        Err(Error::Shape(e)) => e,
        other => panic!("expected a shape error, got {other:?}"),
    }
}

#[test]
fn resize_errors_and_garbage() {
    let p = ResizeParams::new(2, (3, 4), (5, 6));
    let input = vec![0.0f32; 24];
    let mut out = vec![0.0f32; 60];
    type Resize = fn(ResizeParams, &[f32], &mut [f32]) -> Result<(), Error>;
    let ops: [(&str, Resize); 3] = [
        ("nearest", resize_nearest),
        ("half", |p, i, o| {
            resize_bilinear(p, Alignment::HalfPixel, i, o)
        }),
        ("corners", |p, i, o| {
            resize_bilinear(p, Alignment::Corners, i, o)
        }),
    ];
    for (name, f) in ops {
        assert!(f(p, &input, &mut out).is_ok(), "{name}");
        let e = shape_err(f(p, &input[1..], &mut out));
        assert!(
            matches!(
                e,
                ShapeError::LengthMismatch {
                    what: "resize input",
                    got: 23,
                    expected: 24
                }
            ),
            "{name} {e:?}"
        );
        let e = shape_err(f(p, &input, &mut out[1..]));
        assert!(
            matches!(
                e,
                ShapeError::LengthMismatch {
                    what: "resize output",
                    ..
                }
            ),
            "{name} {e:?}"
        );
        for (what, q) in [
            ("channels", ResizeParams { channels: 0, ..p }),
            ("in_height", ResizeParams { in_height: 0, ..p }),
            ("in_width", ResizeParams { in_width: 0, ..p }),
            ("out_height", ResizeParams { out_height: 0, ..p }),
            ("out_width", ResizeParams { out_width: 0, ..p }),
        ] {
            assert_eq!(
                shape_err(f(q, &input, &mut out)),
                ShapeError::ZeroDimension { what },
                "{name}"
            );
        }
        let q = ResizeParams {
            out_width: usize::MAX / 4,
            ..p
        };
        assert_eq!(
            shape_err(f(q, &input, &mut out)),
            ShapeError::Overflow,
            "{name}"
        );
        let mut rng = Rng::new(8);
        for _ in 0..5000 {
            let mut pick = || match rng.below(40) {
                0 => usize::MAX,
                1 => usize::MAX / 2,
                2 => 0,
                _ => 1 + rng.below(6),
            };
            let q = ResizeParams::new(pick(), (pick(), pick()), (pick(), pick()));
            let (ni, no) = q.lens().unwrap_or((5, 5));
            let _ = f(q, &input[..ni.min(24)], &mut out[..no.min(60)]);
        }
    }
}

// ---- sampling -----------------------------------------------------------------------------

/// Zeros-padded linear weights along one axis: each integer tap within one sample of `c`
/// that lies inside `0..n`, with weight `1 - |c - i|`.
fn taps_1d(c: f32, n: usize) -> Vec<(usize, f64)> {
    if !c.is_finite() {
        return Vec::new();
    }
    let c = f64::from(c);
    let f = c.floor();
    [f, f + 1.0]
        .into_iter()
        .filter(|&i| i >= 0.0 && i < n as f64)
        .map(|i| (i as usize, 1.0 - (c - i).abs()))
        .collect()
}

fn bilinear_oracle(map: &[f32], d: MapDims, x: f32, y: f32) -> Vec<f64> {
    let plane = d.height * d.width;
    (0..d.channels)
        .map(|c| {
            let mut acc = 0.0;
            for (iy, wy) in taps_1d(y, d.height) {
                for (ix, wx) in taps_1d(x, d.width) {
                    acc += wy * wx * f64::from(map[c * plane + iy * d.width + ix]);
                }
            }
            acc
        })
        .collect()
}

fn trilinear_oracle(vol: &[f32], d: VolumeDims, x: f32, y: f32, t: f32) -> Vec<f64> {
    let (plane, ch) = (d.height * d.width, d.depth * d.height * d.width);
    (0..d.channels)
        .map(|c| {
            let mut acc = 0.0;
            for (iz, wz) in taps_1d(t, d.depth) {
                for (iy, wy) in taps_1d(y, d.height) {
                    for (ix, wx) in taps_1d(x, d.width) {
                        acc +=
                            wz * wy * wx * f64::from(vol[c * ch + iz * plane + iy * d.width + ix]);
                    }
                }
            }
            acc
        })
        .collect()
}

/// Coordinates along an axis of `n` samples: random fractional ones spanning the border
/// region, exact centres, exact edges, far outside and non-finite values.
fn coords(rng: &mut Rng, n: usize, count: usize) -> Vec<f32> {
    let n = n as f32;
    let special = [
        0.0,
        n - 1.0,
        -1.0,
        n,
        -0.5,
        n - 0.5,
        -0.999,
        n - 0.001,
        -99.0,
        1e30,
        -1e30,
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        0.25,
    ];
    (0..count)
        .map(|i| match i % 4 {
            0 => special[rng.below(special.len())],
            1 => rng.below(n as usize) as f32,
            _ => rng.range(-1.5, n + 0.5),
        })
        .collect()
}

#[test]
fn bilinear_sampling_matches_oracle() {
    let mut rng = Rng::new(0x5A);
    for (c, h, w) in [
        (1, 1, 1),
        (3, 1, 7),
        (5, 7, 1),
        (7, 5, 9),
        (2, 6, 11),
        (16, 3, 4),
    ] {
        let d = MapDims::new(c, h, w);
        let map = rng.vec(c * h * w, -1.0, 1.0);
        let n = 200;
        let (xs, ys) = (coords(&mut rng, w, n), coords(&mut rng, h, n));
        let mut grid = vec![f32::NAN; c * n];
        sample_bilinear_grid(&map, d, &xs, &ys, &mut grid).unwrap();
        for k in 0..n {
            let want = bilinear_oracle(&map, d, xs[k], ys[k]);
            let mut point = vec![f32::NAN; c];
            sample_bilinear(&map, d, xs[k], ys[k], &mut point).unwrap();
            let what = format!("{d:?} at ({}, {})", xs[k], ys[k]);
            assert_close(&what, &point, &want, 1e-6, 1e-6);
            let column: Vec<f32> = (0..c).map(|ch| grid[ch * n + k]).collect();
            assert_eq!(column, point, "grid vs point {what}");
        }
    }
}

#[test]
fn bilinear_sampling_hand_checked() {
    // 2x2 map [[1, 2], [3, 4]].
    let map = [1.0f32, 2.0, 3.0, 4.0];
    let d = MapDims::new(1, 2, 2);
    let mut v = [f32::NAN];
    for (x, y, want) in [
        (0.0, 0.0, 1.0),
        (1.0, 1.0, 4.0),
        (0.5, 0.5, 2.5),
        (0.5, 0.0, 1.5),
        (-0.5, 0.0, 0.5), // half of pixel (0,0), half of an implicit zero
        (1.5, 1.0, 2.0),  // half of pixel (1,1)
        (-1.0, 0.0, 0.0), // a full pixel outside
        (0.0, 2.0, 0.0),
        (-99.0, -99.0, 0.0),
        (f32::NAN, 0.0, 0.0),
    ] {
        sample_bilinear(&map, d, x, y, &mut v).unwrap();
        assert!(
            (v[0] - want).abs() < 1e-6,
            "({x}, {y}): got {} want {want}",
            v[0]
        );
    }
}

#[test]
fn trilinear_sampling_matches_oracle() {
    let mut rng = Rng::new(0x77);
    for (c, dd, h, w) in [
        (1, 1, 1, 1),
        (3, 5, 1, 7),
        (2, 8, 4, 1),
        (5, 3, 3, 5),
        (9, 4, 2, 3),
    ] {
        let d = VolumeDims::new(c, dd, h, w);
        let vol = rng.vec(c * dd * h * w, -1.0, 1.0);
        let n = 150;
        let (xs, ys, ts) = (
            coords(&mut rng, w, n),
            coords(&mut rng, h, n),
            coords(&mut rng, dd, n),
        );
        let mut grid = vec![f32::NAN; c * n];
        sample_trilinear_grid(&vol, d, &xs, &ys, &ts, &mut grid).unwrap();
        for k in 0..n {
            let want = trilinear_oracle(&vol, d, xs[k], ys[k], ts[k]);
            let mut point = vec![f32::NAN; c];
            sample_trilinear(&vol, d, (xs[k], ys[k], ts[k]), &mut point).unwrap();
            let what = format!("{d:?} at ({}, {}, {})", xs[k], ys[k], ts[k]);
            assert_close(&what, &point, &want, 1e-6, 1e-6);
            let column: Vec<f32> = (0..c).map(|ch| grid[ch * n + k]).collect();
            assert_eq!(column, point, "grid vs point {what}");
        }
    }
}

#[test]
fn trilinear_at_pixel_centres_is_depth_interpolation() {
    // The GCA gather's reduction (docs/design-notes.md N4 step 6): integer x, y make the
    // trilinear sample a 1-D interpolation of that pixel's depth column.
    let mut rng = Rng::new(4);
    let (dd, h, w) = (6, 3, 4);
    let vol = rng.vec(dd * h * w, -1.0, 1.0);
    let d = VolumeDims::new(1, dd, h, w);
    for _ in 0..300 {
        let (x, y, t) = (rng.below(w), rng.below(h), rng.range(-1.5, dd as f32 + 0.5));
        let mut v = [f32::NAN];
        sample_trilinear(&vol, d, (x as f32, y as f32, t), &mut v).unwrap();
        let column: Vec<f32> = (0..dd).map(|z| vol[(z * h + y) * w + x]).collect();
        let strided = interp_depth_strided(&vol, y * w + x, h * w, dd, t).unwrap();
        assert!((v[0] - interp_depth(&column, t)).abs() < 1e-6, "t = {t}");
        assert_eq!(strided, interp_depth(&column, t));
    }
}

#[test]
fn sampling_errors_and_garbage() {
    let d = MapDims::new(2, 3, 4);
    let map = vec![1.0f32; 24];
    let mut out = vec![0.0f32; 10];
    let xs = [0.5f32; 5];
    assert!(sample_bilinear(&map, d, 0.0, 0.0, &mut out[..2]).is_ok());
    assert!(sample_bilinear_grid(&map, d, &xs, &xs, &mut out).is_ok());
    assert!(
        sample_bilinear_grid(&map, d, &[], &[], &mut []).is_ok(),
        "no points is fine"
    );
    let e = shape_err(sample_bilinear(&map[1..], d, 0.0, 0.0, &mut out[..2]));
    assert!(
        matches!(
            e,
            ShapeError::LengthMismatch {
                what: "sample map",
                ..
            }
        ),
        "{e:?}"
    );
    let e = shape_err(sample_bilinear(&map, d, 0.0, 0.0, &mut out[..3]));
    assert!(
        matches!(
            e,
            ShapeError::LengthMismatch {
                what: "sample output",
                ..
            }
        ),
        "{e:?}"
    );
    let e = shape_err(sample_bilinear_grid(&map, d, &xs, &xs[1..], &mut out));
    assert!(
        matches!(
            e,
            ShapeError::LengthMismatch {
                what: "sample coordinates",
                ..
            }
        ),
        "{e:?}"
    );
    let e = shape_err(sample_bilinear_grid(&map, d, &xs, &xs, &mut out[1..]));
    assert!(
        matches!(
            e,
            ShapeError::LengthMismatch {
                what: "sample output",
                ..
            }
        ),
        "{e:?}"
    );
    for (what, q) in [
        ("channels", MapDims { channels: 0, ..d }),
        ("height", MapDims { height: 0, ..d }),
        ("width", MapDims { width: 0, ..d }),
    ] {
        assert_eq!(
            shape_err(sample_bilinear(&map, q, 0.0, 0.0, &mut out)),
            ShapeError::ZeroDimension { what }
        );
    }
    let q = MapDims::new(usize::MAX, 2, 1);
    assert_eq!(
        shape_err(sample_bilinear(&map, q, 0.0, 0.0, &mut out)),
        ShapeError::Overflow
    );

    let v = VolumeDims::new(1, 2, 3, 4);
    let ts = [0.5f32; 5];
    assert!(sample_trilinear_grid(&map, v, &xs, &xs, &ts, &mut out[..5]).is_ok());
    let e = shape_err(sample_trilinear_grid(
        &map,
        v,
        &xs,
        &xs,
        &ts[1..],
        &mut out[..5],
    ));
    assert!(
        matches!(
            e,
            ShapeError::LengthMismatch {
                what: "sample coordinates",
                ..
            }
        ),
        "{e:?}"
    );
    let e = shape_err(sample_trilinear(
        &map,
        VolumeDims { depth: 0, ..v },
        (0.0, 0.0, 0.0),
        &mut out[..1],
    ));
    assert_eq!(e, ShapeError::ZeroDimension { what: "depth" });
    let e = shape_err(sample_trilinear(
        &map,
        VolumeDims { depth: 3, ..v },
        (0.0, 0.0, 0.0),
        &mut out[..1],
    ));
    assert!(
        matches!(
            e,
            ShapeError::LengthMismatch {
                what: "sample volume",
                ..
            }
        ),
        "{e:?}"
    );

    let mut rng = Rng::new(0x6A);
    let pool = vec![1.0f32; 512];
    let mut buf = vec![0.0f32; 512];
    for _ in 0..5000 {
        let mut pick = || match rng.below(40) {
            0 => usize::MAX,
            1 => usize::MAX / 2,
            2 => 0,
            _ => 1 + rng.below(5),
        };
        let v = VolumeDims::new(pick(), pick(), pick(), pick());
        let n = rng.below(6);
        let c: Vec<f32> = (0..n)
            .map(|_| f32::from_bits(rng.next_u64() as u32))
            .collect();
        let len = v.element_count().unwrap_or(9).min(512);
        let _ = sample_trilinear_grid(
            &pool[..len],
            v,
            &c,
            &c,
            &c,
            &mut buf[..v.channels.saturating_mul(n).min(512)],
        );
        let m = MapDims::new(v.channels, v.height, v.width);
        let len = m.element_count().unwrap_or(9).min(512);
        let x = c.first().copied().unwrap_or(0.5);
        let _ = sample_bilinear(&pool[..len], m, x, -x, &mut buf[..v.channels.min(512)]);
    }
}

// ---- 1-D depth interpolation ---------------------------------------------------------------

fn interp_oracle(v: &[f32], t: f32) -> f64 {
    if !t.is_finite() {
        return 0.0;
    }
    let t = f64::from(t);
    let i0 = t.floor();
    let w = t - i0;
    let at = |i: f64| {
        if i >= 0.0 && i < v.len() as f64 {
            f64::from(v[i as usize])
        } else {
            0.0
        }
    };
    (1.0 - w) * at(i0) + w * at(i0 + 1.0)
}

#[test]
fn interp_depth_matches_formula() {
    let mut rng = Rng::new(0x1D);
    for dd in [1, 2, 3, 8, 32, 48] {
        let v = rng.vec(dd, -2.0, 2.0);
        let mut ts = coords(&mut rng, dd, 400);
        ts.extend([
            -1.0,
            -0.5,
            -1e-7,
            dd as f32 - 1.0,
            dd as f32 - 0.5,
            dd as f32,
            f32::MAX,
            f32::MIN,
        ]);
        for t in ts {
            let got = interp_depth(&v, t);
            let want = interp_oracle(&v, t);
            assert!(
                (f64::from(got) - want).abs() <= 1e-6 * (1.0 + want.abs()),
                "D={dd} t={t}: got {got} want {want}"
            );
        }
    }
}

#[test]
fn interp_depth_hand_checked() {
    let v = [10.0f32, 20.0, 40.0];
    for (t, want) in [
        (0.0, 10.0),
        (2.0, 40.0),
        (0.5, 15.0),
        (1.25, 25.0),
        (-0.5, 5.0), // blends with an implicit zero before the first sample
        (2.5, 20.0), // and after the last
        (-1.0, 0.0),
        (3.0, 0.0),
        (7.0, 0.0),
        (f32::NAN, 0.0),
        (f32::INFINITY, 0.0),
        (f32::NEG_INFINITY, 0.0),
    ] {
        assert_eq!(interp_depth(&v, t), want, "t = {t}");
    }
    assert_eq!(interp_depth(&[], 0.0), 0.0);
    assert_eq!(LinearTaps::new(0.25, 1).taps, [Some((0, 0.75)), None]);
    assert!(LinearTaps::new(1.0, 1).is_empty());
}

#[test]
fn interp_depth_strided_errors() {
    let data = [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0];
    // Column 1 of a (3, 2) layout: 2, 4, 6.
    assert_eq!(interp_depth_strided(&data, 1, 2, 3, 1.5).unwrap(), 5.0);
    let e = |r: Result<f32, Error>| match r {
        Err(Error::Shape(e)) => e,
        other => panic!("{other:?}"),
    };
    assert_eq!(
        e(interp_depth_strided(&data, 0, 2, 0, 0.0)),
        ShapeError::ZeroDimension { what: "depth" }
    );
    assert_eq!(
        e(interp_depth_strided(&data, 0, 0, 3, 0.0)),
        ShapeError::ZeroDimension { what: "stride" }
    );
    assert!(matches!(
        e(interp_depth_strided(&data, 2, 2, 3, 0.0)),
        ShapeError::LengthMismatch {
            got: 6,
            expected: 7,
            ..
        }
    ));
    assert_eq!(
        e(interp_depth_strided(&data, 1, usize::MAX, 3, 0.0)),
        ShapeError::Overflow
    );
}
