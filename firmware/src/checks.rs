//! The checks, one function each, listed in [`CHECKS`]. Each compares what the kernel computes
//! on the board with what `build.rs` computed on the host in f64 (module `cases`).
//!
//! To add a check: write `fn name(scratch: &mut Scratch<'_>, report: &mut Report)` and append
//! it to [`CHECKS`]. Take buffers from `scratch`; record results with `report`.

use crate::cases;
use crate::report::{worse, Report};
use crate::scratch::Scratch;
use adr_mvs_kernel::error::{CameraError, Error};
use adr_mvs_kernel::geometry::{
    depth_to_normal, Camera, DepthRange, Intrinsics, NormalOrientation, PairHomography,
};
use adr_mvs_kernel::weights::Weights;

/// A check: run something on the board, record one or more lines.
pub type Check = fn(&mut Scratch<'_>, &mut Report);

/// Every check, in run order.
pub const CHECKS: &[(&str, Check)] = &[
    ("camera validation", camera_validation),
    ("homography", homography),
    ("depth to normal", depth_to_normal_maps),
    ("weight dot products", weight_dots),
];

/// Source pixels may differ from the host's f64 by this much (host-measured f32 error at
/// half-resolution aerial geometry: 8e-4 px).
const HOMOGRAPHY_TOL_PX: f64 = 5e-3;
/// Normals may differ from the host's f64 by this angle.
const NORMAL_TOL_DEG: f64 = 0.05;
/// Dot products may differ from the host's f64 by this fraction of sum |w_i x_i|
/// (f32 accumulation over 37 terms).
const DOT_TOL_REL: f64 = 1e-5;

fn camera(i: usize) -> Result<Camera, Error> {
    let [fx, fy, cx, cy] = cases::CAM_K[i];
    Camera::new(
        Intrinsics::new(fx, fy, cx, cy)?,
        cases::CAM_R[i],
        cases::CAM_T[i],
    )
}

/// A validation result with the value dropped.
type Outcome = Result<(), Error>;

fn camera_validation(_: &mut Scratch<'_>, report: &mut Report) {
    let k = Intrinsics::new(1375.0, 1375.0, 192.0, 96.0);
    let reflection = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]];
    let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let skewed = [[1375.0, 3.0, 192.0], [0.0, 1375.0, 96.0], [0.0, 0.0, 1.0]];
    let cases: [(&str, Outcome, Outcome); 7] = [
        ("valid camera", camera(0).map(|_| ()), Ok(())),
        (
            "NaN fx",
            Intrinsics::new(f32::NAN, 1.0, 0.0, 0.0).map(|_| ()),
            Err(CameraError::NonFinite.into()),
        ),
        (
            "zero fy",
            Intrinsics::new(1375.0, 0.0, 0.0, 0.0).map(|_| ()),
            Err(CameraError::SingularIntrinsics.into()),
        ),
        (
            "skewed K",
            Intrinsics::from_matrix(&skewed).map(|_| ()),
            Err(CameraError::NotPinhole.into()),
        ),
        (
            "reflection R",
            k.and_then(|k| Camera::new(k, reflection, [0.0; 3]))
                .map(|_| ()),
            Err(CameraError::NotRotation.into()),
        ),
        (
            "infinite t",
            k.and_then(|k| Camera::new(k, identity, [f64::INFINITY, 0.0, 0.0]))
                .map(|_| ()),
            Err(CameraError::NonFinite.into()),
        ),
        (
            "inverted depth range",
            DepthRange::new(700.0, 400.0).map(|_| ()),
            Err(Error::DepthRange {
                d_min: 700.0,
                d_max: 400.0,
            }),
        ),
    ];
    for (name, got, want) in cases {
        report.check(
            "camera",
            got == want,
            format_args!("{name} -> {got:?} (want {want:?})"),
        );
    }
}

fn homography(_: &mut Scratch<'_>, report: &mut Report) {
    let Ok(reference) = camera(0) else {
        report.check(
            "homography",
            false,
            format_args!("reference camera rejected"),
        );
        return;
    };
    for s in 1..cases::CAM_K.len() {
        let pair = camera(s).and_then(|src| PairHomography::new(&reference, &src));
        let Ok(pair) = pair else {
            report.check("homography", false, format_args!("pair 0->{s}: {pair:?}"));
            return;
        };
        let (mut points, mut behind, mut mismatched, mut worst) = (0, 0, 0, 0.0f64);
        for &(_, x, y, d, want) in cases::HOMOGRAPHY_CASES.iter().filter(|c| c.0 == s) {
            points += 1;
            match (pair.map(x, y, d), want) {
                (Some([u, v]), Some([wu, wv])) => {
                    worst = worse(worst, (f64::from(u) - wu).abs());
                    worst = worse(worst, (f64::from(v) - wv).abs());
                }
                (None, None) => behind += 1,
                _ => mismatched += 1,
            }
        }
        let name = "homography";
        if mismatched > 0 {
            report.check(
                name,
                false,
                format_args!("0->{s}: {mismatched} validity mismatches"),
            );
        } else {
            report.within(
                name,
                worst,
                HOMOGRAPHY_TOL_PX,
                "px",
                format_args!("0->{s}: {points} points ({behind} behind the source)"),
            );
        }
    }
}

fn depth_to_normal_maps(scratch: &mut Scratch<'_>, report: &mut Report) {
    let (h, w) = (cases::NORMAL_H, cases::NORMAL_W);
    let (Some(depth), Some(normals)) = (scratch.take_f32(h * w), scratch.take_f32(3 * h * w))
    else {
        report.check("normal", false, format_args!("arena too small"));
        return;
    };
    for (name, [fx, fy, cx, cy], map, want, fallbacks) in cases::NORMAL_CASES.iter() {
        depth.copy_from_slice(map);
        let run = Intrinsics::new(*fx, *fy, *cx, *cy).and_then(|k| {
            depth_to_normal(depth, h, w, &k, NormalOrientation::TowardCamera, normals)
        });
        if let Err(e) = run {
            report.check("normal", false, format_args!("{name}: {e:?}"));
            continue;
        }
        let (mut worst_deg, mut zeros, mut bad_zeros) = (0.0f64, 0, 0);
        for (i, want) in want.iter().enumerate() {
            let got = [normals[i], normals[h * w + i], normals[2 * h * w + i]].map(f64::from);
            if *want == [0.0; 3] {
                zeros += 1;
                if got != [0.0; 3] {
                    bad_zeros += 1;
                }
                continue;
            }
            worst_deg = worse(worst_deg, angle_deg(got, *want));
        }
        if bad_zeros > 0 {
            report.check(
                "normal",
                false,
                format_args!("{name}: {bad_zeros} of {zeros} undefined normals not zero"),
            );
        } else {
            report.within(
                "normal",
                worst_deg,
                NORMAL_TOL_DEG,
                "deg",
                format_args!(
                    "{name} {h}x{w}: {} defined ({fallbacks} on the identity fallback), {zeros} undefined",
                    h * w - zeros
                ),
            );
        }
    }
}

/// Angle between two vectors in degrees, `atan2(|a x b|, a . b)`: accurate for tiny angles,
/// and insensitive to the f32 normal's length being 1 only to ~6e-8.
fn angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
    let c = [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ];
    let sin = libm::sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
    let cos = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    libm::atan2(sin, cos).to_degrees()
}

fn weight_dots(_: &mut Scratch<'_>, report: &mut Report) {
    let (rows, cols) = (cases::W_ROWS, cases::W_COLS);
    let int8 = Weights::int8(&cases::W_I8, &cases::W_I8_SCALES);
    let sets = [
        ("f32", Ok(Weights::f32(&cases::W_F32)), &cases::DOT_F32),
        ("f16", Ok(Weights::f16(&cases::W_F16)), &cases::DOT_F16),
        ("int8", int8, &cases::DOT_I8),
    ];
    for (name, weights, want) in sets {
        let Ok(weights) = weights else {
            report.check("dot", false, format_args!("{name}: {weights:?}"));
            continue;
        };
        let mut worst = 0.0f64;
        for (r, &(dot, scale)) in want.iter().enumerate().take(rows) {
            let err = match weights.row(r * cols, cols) {
                Some(row) => (f64::from(row.dot(&cases::W_X)) - dot).abs() / scale.max(1e-30),
                None => f64::NAN,
            };
            worst = worse(worst, err);
        }
        report.within(
            "dot",
            worst,
            DOT_TOL_REL,
            "of sum|wx|",
            format_args!("{name} weights, {rows} rows x {cols}"),
        );
    }
}
