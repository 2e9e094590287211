//! The checks, one function each, listed in [`CHECKS`]. Each compares what the kernel computes
//! on the board with what `build.rs` computed on the host in f64 (module `cases`).
//!
//! To add a check: write `fn name(arena: &mut Arena<'_>, report: &mut Report)`, give it a
//! `const` [`ArenaPlan`] if it takes buffers (and add the plan to `main`'s arena sizing), and
//! append it to [`CHECKS`]. Record results with `report`.

use crate::cases::{self, ChainCase};
use crate::chain::{self, ChainWeights, Stage};
use crate::report::{worse, Report};
use adr_mvs_kernel::arena::{Arena, ArenaPlan, ARENA_ALIGN};
use adr_mvs_kernel::blob::{Architecture, Blob, ModelConfig};
use adr_mvs_kernel::error::{BlobError, CameraError, Error};
use adr_mvs_kernel::geometry::{
    depth_to_normal, Camera, DepthRange, Intrinsics, NormalOrientation, PairHomography,
};
use adr_mvs_kernel::include_blob;
use adr_mvs_kernel::weights::{DType, Weights};

/// A check: run something on the board (buffers from `arena`), record one or more lines.
pub type Check = fn(&mut Arena<'_>, &mut Report);

/// Every check, in run order.
pub const CHECKS: &[(&str, Check)] = &[
    ("camera validation", camera_validation),
    ("homography", homography),
    ("depth to normal", depth_to_normal_maps),
    ("weight dot products", weight_dots),
    ("operator chain, f32 blob", |a, r| chain_check(a, r, 0)),
    ("operator chain, f16 blob", |a, r| chain_check(a, r, 1)),
    ("operator chain, int8 blob", |a, r| chain_check(a, r, 2)),
    ("arena sizing", arena_sizing),
    ("network tile, edge f16 blob", |a, r| {
        crate::tile::network_tile(a, r, 0)
    }),
    ("network tile, edge int8 blob", |a, r| {
        crate::tile::network_tile(a, r, 1)
    }),
    ("network tile, edge mixed int8 / f16 blob", |a, r| {
        crate::tile::network_tile(a, r, 2)
    }),
];

/// Arena use of [`depth_to_normal_maps`]: one depth map and its normals.
pub const NORMAL_PLAN: ArenaPlan = ArenaPlan::new()
    .with::<f32>(cases::NORMAL_H * cases::NORMAL_W)
    .with::<f32>(3 * cases::NORMAL_H * cases::NORMAL_W);

/// Arena use of the corrupted-blob check: a RAM copy of the largest blob, 16-aligned.
pub const BLOB_COPY_PLAN: ArenaPlan =
    ArenaPlan::new().with_aligned::<u8>(cases::CHAIN_MAX_BLOB_LEN, ARENA_ALIGN);

/// Source pixels may differ from the host's f64 by this much (host-measured f32 error at
/// half-resolution aerial geometry: 8e-4 px).
const HOMOGRAPHY_TOL_PX: f64 = 5e-3;
/// Normals may differ from the host's f64 by this angle.
const NORMAL_TOL_DEG: f64 = 0.05;
/// Dot products may differ from the host's f64 by this fraction of sum |w_i x_i|
/// (f32 accumulation over 37 terms).
const DOT_TOL_REL: f64 = 1e-5;
/// Chain tensors (conv, sampling, conv3d, softmax) may differ from the host's f64 by this
/// fraction of the stage's largest |value| (f32 rounding carried through the chain).
const CHAIN_TOL_REL: f64 = 1e-5;
/// Stages of the chain that hand their output to the comparison.
const CHAIN_STAGES: usize = 7;
/// Regressed depths may differ from the host's f64 by this fraction of the depth.
const DEPTH_TOL_REL: f64 = 1e-6;
/// Normals of the regressed depth map may differ from the host's f64 by this angle.
const CHAIN_NORMAL_TOL_DEG: f64 = 2e-4;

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

fn camera_validation(_: &mut Arena<'_>, report: &mut Report) {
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

fn homography(_: &mut Arena<'_>, report: &mut Report) {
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

fn depth_to_normal_maps(arena: &mut Arena<'_>, report: &mut Report) {
    let (h, w) = (cases::NORMAL_H, cases::NORMAL_W);
    let buffers = arena
        .check(&NORMAL_PLAN)
        .and_then(|()| Ok((arena.alloc::<f32>(h * w)?, arena.alloc::<f32>(3 * h * w)?)));
    let (depth, normals) = match buffers {
        Ok(b) => b,
        Err(e) => {
            report.check("normal", false, format_args!("{e:?}"));
            return;
        }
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

fn weight_dots(_: &mut Arena<'_>, report: &mut Report) {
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

/// The chain's blobs, embedded 16-aligned in flash, in the order f32, f16, int8.
fn chain_blob(index: usize) -> &'static [u8] {
    match index {
        0 => include_blob!(concat!(env!("OUT_DIR"), "/chain_f32.blob")),
        1 => include_blob!(concat!(env!("OUT_DIR"), "/chain_f16.blob")),
        _ => include_blob!(concat!(env!("OUT_DIR"), "/chain_i8.blob")),
    }
}

/// The configuration `build.rs` stored in the chain blobs.
fn chain_config() -> ModelConfig {
    let (edge, feature_channels, drp_channels, unet_base_channels, candidates, ndr_channels) =
        cases::CHAIN_CONFIG;
    ModelConfig {
        architecture: if edge {
            Architecture::Edge
        } else {
            Architecture::Paper
        },
        feature_channels,
        drp_channels,
        unet_base_channels,
        candidates,
        ndr_channels,
        volumes: adr_mvs_kernel::ops::volume::VolumeFormat::F32,
    }
}

/// Worst `|got - want|` over the largest `|want|` (NaN on a length mismatch).
fn worst_rel_to_max(got: &[f32], want: &[f64]) -> f64 {
    if got.len() != want.len() {
        return f64::NAN;
    }
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-30);
    got.iter().zip(want).fold(0.0, |worst, (&g, &w)| {
        worse(worst, (f64::from(g) - w).abs() / scale)
    })
}

/// Compare one stage's output with the host's expectation and record a line.
fn chain_stage(report: &mut Report, case: &ChainCase, stage: Stage, got: &[f32]) {
    let (worst, tol, unit) = match stage {
        Stage::Depth => {
            let worst = if got.len() == case.depth.len() {
                got.iter().zip(case.depth).fold(0.0, |worst, (&g, &w)| {
                    worse(worst, (f64::from(g) - w).abs() / w.abs())
                })
            } else {
                f64::NAN
            };
            (worst, DEPTH_TOL_REL, "of depth")
        }
        Stage::Normals => {
            let n = case.normals.len();
            let worst = if got.len() == 3 * n {
                // i < n and got.len() == 3 n: the three channel planes are in bounds.
                case.normals
                    .iter()
                    .enumerate()
                    .fold(0.0, |worst, (i, want)| {
                        let g = [got[i], got[n + i], got[2 * n + i]].map(f64::from);
                        worse(worst, angle_deg(g, *want))
                    })
            } else {
                f64::NAN
            };
            (worst, CHAIN_NORMAL_TOL_DEG, "deg")
        }
        Stage::Conv1Relu => (worst_rel_to_max(got, case.conv1), CHAIN_TOL_REL, "of max"),
        Stage::Conv2 => (worst_rel_to_max(got, case.conv2), CHAIN_TOL_REL, "of max"),
        Stage::Warped => (worst_rel_to_max(got, case.warped), CHAIN_TOL_REL, "of max"),
        Stage::Logits => (worst_rel_to_max(got, case.logits), CHAIN_TOL_REL, "of max"),
        Stage::Prob => (worst_rel_to_max(got, case.prob), CHAIN_TOL_REL, "of max"),
    };
    report.within(
        "chain",
        worst,
        tol,
        unit,
        format_args!("{} {}", case.dtype, stage.describe()),
    );
}

/// One dtype's blob: parse it on the board, run the chain with its weights and compare every
/// stage; then check that a RAM copy with one flipped byte is rejected with the exact CRCs.
fn chain_check(arena: &mut Arena<'_>, report: &mut Report, index: usize) {
    let case = &cases::CHAIN_CASES[index];
    let bytes = chain_blob(index);
    let want_dtype = [DType::F32, DType::F16, DType::I8][index];
    let parsed = Blob::parse(bytes)
        .map_err(Error::from)
        .and_then(|b| Ok((b, ChainWeights::from_blob(&b)?)));
    let (blob, weights) = match parsed {
        Ok(p) => p,
        Err(e) => {
            report.check("blob", false, format_args!("{}: {e:?}", case.dtype));
            return;
        }
    };
    report.check(
        "blob",
        bytes.len() == case.blob_len
            && blob.len() == 6
            && blob.config() == chain_config()
            && weights.dtype == want_dtype
            && (bytes.as_ptr() as usize).is_multiple_of(16),
        format_args!(
            "{}: parsed in place, {} bytes at {:#010x}, {} tensors, weights {:?}, config {:?}",
            case.dtype,
            bytes.len(),
            bytes.as_ptr() as usize,
            blob.len(),
            weights.dtype,
            blob.config().candidates
        ),
    );

    // The run gets an arena of exactly the plan's size: it must succeed in it, its peak must
    // equal the host's count, and every stage must have reached its comparison.
    {
        let mut stages = 0;
        let mut scope = arena.scope();
        let result = scope
            .alloc_aligned::<u8>(chain::PLAN.bytes(), ARENA_ALIGN)
            .and_then(|buf| {
                let mut run_arena = Arena::new(buf);
                run_arena.check(&chain::PLAN)?;
                chain::run(
                    &mut run_arena,
                    &weights,
                    &cases::CHAIN_INPUT,
                    |stage, got| {
                        stages += 1;
                        chain_stage(report, case, stage, got);
                    },
                )?;
                Ok(run_arena.high_water())
            });
        report.check(
            "chain",
            result == Ok(cases::CHAIN_ARENA_NEED) && stages == CHAIN_STAGES,
            format_args!(
                "{} run in an arena of exactly the plan's {} bytes: peak {result:?} (host count {}), {stages} of {CHAIN_STAGES} stages compared",
                case.dtype,
                chain::PLAN.bytes(),
                cases::CHAIN_ARENA_NEED
            ),
        );
    }

    let mut scope = arena.scope();
    let copy = scope
        .check(&BLOB_COPY_PLAN)
        .and_then(|()| scope.alloc_aligned::<u8>(bytes.len(), ARENA_ALIGN));
    let got = match copy {
        Ok(copy) => {
            copy.copy_from_slice(bytes);
            if let Some(b) = copy.get_mut(case.corrupt_at) {
                *b ^= case.corrupt_xor;
            }
            Blob::parse(copy).map(|_| ())
        }
        Err(e) => {
            report.check("blob", false, format_args!("copy: {e:?}"));
            return;
        }
    };
    let want = Err(BlobError::ChecksumMismatch {
        got: case.crc_corrupt,
        expected: case.crc_stored,
    });
    report.check(
        "blob",
        got == want,
        format_args!(
            "{}: byte {} ^ {:#04x} in a RAM copy -> {got:?} (want {want:?})",
            case.dtype, case.corrupt_at, case.corrupt_xor
        ),
    );
}

/// The chain's const plan against the host's independent count, and an arena one byte short:
/// `Arena::check` and the run itself must both report `ArenaTooSmall` with the exact bytes.
fn arena_sizing(arena: &mut Arena<'_>, report: &mut Report) {
    let need = cases::CHAIN_ARENA_NEED;
    report.check(
        "arena",
        chain::PLAN.bytes() == need,
        format_args!(
            "chain plan {} bytes in {} buffers (host count {need})",
            chain::PLAN.bytes(),
            chain::PLAN.buffers()
        ),
    );
    let buf = match arena.alloc_aligned::<u8>(need - 1, ARENA_ALIGN) {
        Ok(b) => b,
        Err(e) => {
            report.check("arena", false, format_args!("{e:?}"));
            return;
        }
    };
    let mut short = Arena::new(buf);
    let want = Err(Error::ArenaTooSmall {
        need,
        have: need - 1,
    });
    let got = short.check(&chain::PLAN);
    report.check(
        "arena",
        got == want,
        format_args!("check, one byte short -> {got:?} (want {want:?})"),
    );
    let weights = Blob::parse(chain_blob(0))
        .map_err(Error::from)
        .and_then(|b| ChainWeights::from_blob(&b));
    let got = weights.and_then(|w| chain::run(&mut short, &w, &cases::CHAIN_INPUT, |_, _| {}));
    report.check(
        "arena",
        got == want,
        format_args!("run, one byte short -> {got:?} (want {want:?})"),
    );
}
