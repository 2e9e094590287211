//! Bad input at the kernel's network API: every case returns the exact typed error (with its
//! `{ got, expected }` / `{ need, have }` fields), and none does work first (the arena's
//! high-water mark stays 0).
//!
//! `forward` runs the golden `whole` case (32x32, 3 views, seeded `paper` weights); `run_tile`
//! the same images as a [`Scene`] with one 8x8-core tile under `TileLimits::square(8, 4, 0,
//! 0.5)` (a 32x32 window). Two sanity tests show both run cleanly unedited, so each error
//! below comes from its one edit. Cameras and depth ranges are typed: `forward` and
//! `run_tile` can only be handed validated ones, so their cases test the constructors.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::arena::Arena;
use adr_mvs_kernel::blob::{write_checksum, Architecture, Blob, ModelConfig};
use adr_mvs_kernel::error::{BlobError, CameraError, Error, ModelError, ShapeError, TensorPart};
use adr_mvs_kernel::error::{Result, TileError};
use adr_mvs_kernel::geometry::{Camera, DepthRange, Intrinsics, Mat3, Mat3d};
use adr_mvs_kernel::net::forward::{forward, forward_plan, ViewImage};
use adr_mvs_kernel::net::tile::{Rect, TileSpec};
use adr_mvs_kernel::net::tiled::{run_tile, tile_plan, TileLimits, TileWindows};
use adr_mvs_kernel::net::{ModelWeights, NetworkWeights};
use adr_mvs_kernel::weights::DType;
use adr_mvs_tests::golden::{make_blob, paper_f32_blob, weight_specs, GoldenFile, Job, Outs};
use adr_mvs_tests::AlignedBuf;
use std::path::PathBuf;

const STEM: &str = "paper-seed0";
/// The `whole` case: 32x32, 3 views.
const HH: usize = 32;
const WW: usize = 32;
const VIEWS: usize = 3;
const FULL: usize = HH * WW;
const HALF: usize = FULL / 4;
/// The tile: an 8x8 core at (4, 4) of the 16x16 half-resolution grid, halo 4.
const CORE: Rect = Rect {
    x0: 4,
    y0: 4,
    w: 8,
    h: 8,
};
const CORE_N: usize = 64;

/// The `edge` configuration (kernel/examples/arena_plan.rs).
const EDGE: ModelConfig = ModelConfig {
    architecture: Architecture::Edge,
    feature_channels: 8,
    drp_channels: 8,
    unet_base_channels: 4,
    candidates: [48, 32, 8],
    ndr_channels: 4,
    volumes: adr_mvs_kernel::ops::volume::VolumeFormat::F32,
};

const IDENTITY: Mat3d = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
const K: Mat3 = [[100.0, 0.0, 16.0], [0.0, 100.0, 16.0], [0.0, 0.0, 1.0]];

/// The edge export's tensors (seeded init, `models/edge.safetensors`) under `config`.
fn edge_tensors_blob(config: &ModelConfig) -> AlignedBuf {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/edge.safetensors");
    make_blob(
        config,
        &weight_specs(path.to_str().unwrap()),
        DType::F32,
        DType::F32,
    )
}

/// Every input of the `whole` case, owned, editable.
type Inputs = Job;

fn golden_inputs() -> Inputs {
    let job = Job::from_golden(&GoldenFile::load(&format!("{STEM}-whole.safetensors")));
    assert_eq!((job.views, job.hh, job.ww), (VIEWS, HH, WW));
    job
}

/// What one call returned and the arena's high-water mark after it.
struct Outcome<T> {
    result: Result<T>,
    high_water: usize,
}

impl<T: std::fmt::Debug> Outcome<T> {
    /// The error, after checking that no arena byte was touched.
    fn err(self) -> Error {
        let err = self.result.expect_err("bad input accepted");
        println!("{err:?}: {err}");
        assert_eq!(self.high_water, 0, "work done before {err:?}");
        err
    }
}

/// `forward` on the `whole` case with its inputs, views and outputs edited, weights from
/// `blob` (paper if `None`), in an arena of `bytes` (the unedited plan if `None`).
fn forward_with(
    blob: Option<&AlignedBuf>,
    edit: impl FnOnce(&mut Inputs),
    edit_views: impl for<'a> FnOnce(&mut Vec<ViewImage<'a>>),
    edit_outs: impl FnOnce(&mut Outs),
    bytes: Option<usize>,
) -> Outcome<()> {
    let paper = paper_f32_blob();
    let blob = Blob::parse(blob.unwrap_or(&paper).bytes()).unwrap();
    let w = NetworkWeights::bind(&blob).unwrap();
    let mut inputs = golden_inputs();
    edit(&mut inputs);
    let mut views = inputs.view_images();
    edit_views(&mut views);
    let mut outs = Outs::new(HH, WW);
    edit_outs(&mut outs);
    let plan = forward_plan(&ModelConfig::PAPER, HH, WW, VIEWS).bytes();
    let mut mem = AlignedBuf::new(&vec![0u8; bytes.unwrap_or(plan)]);
    let mut arena = Arena::new(mem.bytes_mut());
    let result = forward(&w, &inputs.job(&views), &mut arena, &mut outs.view());
    Outcome {
        result,
        high_water: arena.high_water(),
    }
}

fn forward_err(edit: impl FnOnce(&mut Inputs)) -> Error {
    forward_with(None, edit, |_| {}, |_| {}, None).err()
}

fn forward_views_err(edit_views: impl for<'a> FnOnce(&mut Vec<ViewImage<'a>>)) -> Error {
    forward_with(None, |_| {}, edit_views, |_| {}, None).err()
}

fn forward_outs_err(edit_outs: impl FnOnce(&mut Outs)) -> Error {
    forward_with(None, |_| {}, |_| {}, edit_outs, None).err()
}

fn default_tile() -> TileSpec {
    TileSpec::new(CORE, WW / 2, HH / 2, 4).unwrap()
}

fn default_limits() -> TileLimits {
    TileLimits::square(8, 4, 0, 0.5)
}

/// `run_tile` on the `whole` scene's default tile with everything editable, in an arena of
/// `bytes` (the default limits' `tile_plan` if `None`).
fn tile_with(
    edit: impl FnOnce(&mut Inputs),
    edit_tile: impl FnOnce(&mut TileSpec),
    edit_limits: impl FnOnce(&mut TileLimits),
    edit_outs: impl FnOnce(&mut Outs),
    bytes: Option<usize>,
) -> Outcome<TileWindows> {
    let paper = paper_f32_blob();
    let blob = Blob::parse(paper.bytes()).unwrap();
    let w = NetworkWeights::bind(&blob).unwrap();
    let mut inputs = golden_inputs();
    edit(&mut inputs);
    let mut tile = default_tile();
    edit_tile(&mut tile);
    let mut limits = default_limits();
    let plan = tile_plan(&ModelConfig::PAPER, &limits, VIEWS).bytes();
    edit_limits(&mut limits);
    let mut outs = Outs::for_core(&CORE);
    edit_outs(&mut outs);
    let mut mem = AlignedBuf::new(&vec![0u8; bytes.unwrap_or(plan)]);
    let mut arena = Arena::new(mem.bytes_mut());
    let result = run_tile(
        &w,
        &inputs.scene(),
        &tile,
        &limits,
        &mut arena,
        &mut outs.tile_view(),
    );
    Outcome {
        result,
        high_water: arena.high_water(),
    }
}

fn tile_err(edit: impl FnOnce(&mut Inputs)) -> Error {
    tile_with(edit, |_| {}, |_| {}, |_| {}, None).err()
}

/// `run_tile` with `edit` applied, which must succeed: the windows it read.
fn tile_ok(edit: impl FnOnce(&mut Inputs)) -> TileWindows {
    tile_with(edit, |_| {}, |_| {}, |_| {}, None)
        .result
        .unwrap()
}

fn tile_spec_err(edit_tile: impl FnOnce(&mut TileSpec)) -> Error {
    tile_with(|_| {}, edit_tile, |_| {}, |_| {}, None).err()
}

fn tile_limits_err(edit_limits: impl FnOnce(&mut TileLimits)) -> Error {
    tile_with(|_| {}, |_| {}, edit_limits, |_| {}, None).err()
}

fn tile_outs_err(edit_outs: impl FnOnce(&mut Outs)) -> Error {
    tile_with(|_| {}, |_| {}, |_| {}, edit_outs, None).err()
}

fn length(what: &'static str, got: usize, expected: usize) -> Error {
    Error::Shape(ShapeError::LengthMismatch {
        what,
        got,
        expected,
    })
}

// ---- the unedited calls succeed -------------------------------------------------------------

#[test]
fn unedited_forward_runs() {
    let out = forward_with(None, |_| {}, |_| {}, |_| {}, None);
    out.result.unwrap();
    assert!(out.high_water > 0);
}

#[test]
fn unedited_run_tile_runs() {
    let out = tile_with(|_| {}, |_| {}, |_| {}, |_| {}, None);
    let windows = out.result.unwrap();
    assert_eq!(windows.count, VIEWS - 1);
    assert_eq!(
        windows.reference,
        Rect {
            x0: 0,
            y0: 0,
            w: 32,
            h: 32
        }
    );
}

// ---- cameras (both APIs take only validated `Camera`s) ----------------------------------------

#[test]
fn nan_or_infinite_intrinsics_are_refused() {
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        for (r, c) in [(0, 0), (1, 1), (0, 2), (1, 2), (0, 1), (2, 2)] {
            let mut k = K;
            k[r][c] = bad;
            assert_eq!(
                Camera::from_matrices(&k, IDENTITY, [0.0; 3]).unwrap_err(),
                Error::Camera(CameraError::NonFinite),
                "K[{r}][{c}] = {bad}"
            );
        }
        assert_eq!(
            Intrinsics::new(100.0, 100.0, bad, 16.0).unwrap_err(),
            Error::Camera(CameraError::NonFinite)
        );
    }
}

#[test]
fn nan_or_infinite_extrinsics_are_refused() {
    let k = Intrinsics::from_matrix(&K).unwrap();
    for bad in [f64::NAN, f64::INFINITY] {
        for i in 0..9 {
            let mut r = IDENTITY;
            r[i / 3][i % 3] = bad;
            assert_eq!(
                Camera::new(k, r, [0.0; 3]).unwrap_err(),
                Error::Camera(CameraError::NonFinite),
                "R[{i}] = {bad}"
            );
        }
        for i in 0..3 {
            let mut t = [0.0; 3];
            t[i] = bad;
            assert_eq!(
                Camera::from_matrices(&K, IDENTITY, t).unwrap_err(),
                Error::Camera(CameraError::NonFinite),
                "t[{i}] = {bad}"
            );
        }
    }
}

#[test]
fn zero_or_tiny_focal_length_is_refused() {
    for (fx, fy) in [(0.0, 100.0), (100.0, 0.0), (1e-4, 100.0), (-0.0, 100.0)] {
        let mut k = K;
        k[0][0] = fx;
        k[1][1] = fy;
        assert_eq!(
            Camera::from_matrices(&k, IDENTITY, [0.0; 3]).unwrap_err(),
            Error::Camera(CameraError::SingularIntrinsics),
            "fx {fx}, fy {fy}"
        );
    }
    assert_eq!(
        Intrinsics::new(0.0, 0.0, 16.0, 16.0).unwrap_err(),
        Error::Camera(CameraError::SingularIntrinsics)
    );
}

#[test]
fn skewed_or_projective_k_is_refused() {
    let mut skew = K;
    skew[0][1] = 1.0;
    let mut bottom = K;
    bottom[2][2] = 2.0;
    for k in [skew, bottom] {
        assert_eq!(
            Camera::from_matrices(&k, IDENTITY, [0.0; 3]).unwrap_err(),
            Error::Camera(CameraError::NotPinhole)
        );
    }
}

#[test]
fn singular_scaled_or_reflected_rotation_is_refused() {
    let zero = [[0.0; 3]; 3];
    let double = [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]];
    let reflection = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]];
    let rank_one = [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
    for r in [zero, double, reflection, rank_one] {
        assert_eq!(
            Camera::from_matrices(&K, r, [0.0; 3]).unwrap_err(),
            Error::Camera(CameraError::NotRotation),
            "{r:?}"
        );
    }
}

#[test]
fn run_tile_drops_a_source_camera_looking_away() {
    // A valid camera, but the scene lies behind it: the footprint is unbounded, so the tile
    // runs without that source.
    let windows = tile_ok(|i| {
        let c = i.cameras[2];
        let flip: Mat3d = std::array::from_fn(|r| {
            std::array::from_fn(|col| if r == 0 { 1.0 } else { -1.0 } * c.rotation()[r][col])
        });
        let t = c.translation();
        i.cameras[2] = Camera::new(*c.intrinsics(), flip, [t[0], -t[1], -t[2]]).unwrap();
    });
    assert_eq!(windows.dropped_behind, 1);
    assert_eq!(windows.sources[1], None);
    assert!(windows.sources[0].is_some());
}

// ---- depth ranges and the interval ------------------------------------------------------------

#[test]
fn empty_inverted_or_non_finite_depth_ranges_are_refused() {
    for (lo, hi) in [
        (500.0, 500.0),
        (600.0, 500.0),
        (0.0, 500.0),
        (-1.0, 500.0),
        (500.0, f32::INFINITY),
        (f32::NEG_INFINITY, 500.0),
    ] {
        assert_eq!(
            DepthRange::new(lo, hi).unwrap_err(),
            Error::DepthRange {
                d_min: lo,
                d_max: hi
            }
        );
    }
    // NaN never compares equal: check the variant and which bound carries it.
    let err = DepthRange::new(f32::NAN, 500.0).unwrap_err();
    assert!(
        matches!(err, Error::DepthRange { d_min, d_max } if d_min.is_nan() && d_max == 500.0),
        "{err:?}"
    );
    let err = DepthRange::new(500.0, f32::NAN).unwrap_err();
    assert!(
        matches!(err, Error::DepthRange { d_min, d_max } if d_min == 500.0 && d_max.is_nan()),
        "{err:?}"
    );
}

const BAD_INTERVAL: Error = Error::InvalidParameter {
    what: "depth interval (finite, > 0)",
};

#[test]
fn forward_refuses_a_negative_or_non_finite_interval() {
    for bad in [-0.1, f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        assert_eq!(forward_err(|i| i.interval = bad), BAD_INTERVAL, "{bad}");
    }
}

#[test]
fn forward_refuses_a_zero_interval() {
    let err = forward_err(|i| i.interval = 0.0);
    assert!(matches!(err, Error::InvalidParameter { .. }), "{err:?}");
}

#[test]
fn run_tile_refuses_a_negative_or_non_finite_interval() {
    for bad in [-0.1, f32::NAN, f32::INFINITY] {
        let out = tile_with(|i| i.interval = bad, |_| {}, |_| {}, |_| {}, None);
        assert_eq!(out.result.unwrap_err(), BAD_INTERVAL, "{bad}");
    }
}

#[test]
fn run_tile_refuses_a_bad_interval_before_any_work() {
    assert_eq!(tile_err(|i| i.interval = -0.1), BAD_INTERVAL);
}

#[test]
fn run_tile_refuses_a_zero_interval() {
    let err = tile_err(|i| i.interval = 0.0);
    assert!(matches!(err, Error::InvalidParameter { .. }), "{err:?}");
}

#[test]
fn forward_refuses_a_nan_mono_range() {
    let err = forward_err(|i| i.mono_range.r_max = f32::NAN);
    assert!(matches!(err, Error::InvalidParameter { .. }), "{err:?}");
}

#[test]
fn a_non_finite_depth_is_an_error_naming_the_first_stage() {
    // Every f32 weight at 1e5 (below the blob's bound) overflows inside the network: the
    // kernel refuses to hand back a map with non-finite values, naming the first stage.
    let paper = paper_f32_blob();
    let mut bytes = paper.bytes().to_vec();
    {
        let blob = Blob::parse(paper.bytes()).unwrap();
        let base = paper.bytes().as_ptr() as usize;
        for t in blob.tensors().filter(|t| t.dtype() == DType::F32) {
            let d = t.data_bytes();
            let at = d.as_ptr() as usize - base;
            for c in bytes[at..at + d.len()].chunks_exact_mut(4) {
                c.copy_from_slice(&1.0e5f32.to_le_bytes());
            }
        }
    }
    write_checksum(&mut bytes).unwrap();
    let buf = AlignedBuf::new(&bytes);
    // Found after the work (unlike the input checks), so not through `Outcome::err`.
    let err = forward_with(Some(&buf), |_| {}, |_| {}, |_| {}, None)
        .result
        .unwrap_err();
    match err {
        Error::NonFiniteOutput { what, count, of } => {
            assert_eq!(what, "stage 1 depth");
            assert!(count > 0 && count <= of, "{count} of {of}");
        }
        other => panic!("expected NonFiniteOutput, got {other:?}"),
    }
    assert!(err.to_string().contains("stage 1 depth"), "{err}");
}

#[test]
fn forward_refuses_nan_or_negative_image_stats() {
    let err = forward_err(|i| i.stats[1].mean[0] = f32::NAN);
    assert!(matches!(err, Error::InvalidParameter { .. }), "{err:?}");
    let err = forward_err(|i| i.stats[0].std[2] = -1e-8);
    assert!(matches!(err, Error::InvalidParameter { .. }), "{err:?}");
}

// ---- forward: slice lengths and sizes ---------------------------------------------------------

#[test]
fn forward_refuses_each_wrong_view_image_length() {
    for v in 0..VIEWS {
        let err = forward_views_err(|views| views[v].pixels = &views[v].pixels[1..]);
        assert_eq!(err, length("image", 3 * FULL - 1, 3 * FULL), "view {v}");
    }
}

#[test]
fn forward_refuses_a_view_size_not_a_multiple_of_16() {
    let err = forward_views_err(|views| views[2].width = 24);
    assert_eq!(
        err,
        Error::Shape(ShapeError::Unsupported {
            what: "image width not a multiple of 16",
            got: 24
        })
    );
    let err = forward_views_err(|views| views[0].height = 0);
    assert_eq!(
        err,
        Error::Shape(ShapeError::Unsupported {
            what: "image height not a multiple of 16",
            got: 0
        })
    );
}

#[test]
fn forward_refuses_one_or_nine_views() {
    let err = forward_views_err(|views| views.truncate(1));
    assert_eq!(
        err,
        Error::Shape(ShapeError::Unsupported {
            what: "views (2..=8)",
            got: 1
        })
    );
    let err = forward_views_err(|views| {
        let first = views[0];
        views.resize(9, first);
    });
    assert_eq!(
        err,
        Error::Shape(ShapeError::Unsupported {
            what: "views (2..=8)",
            got: 9
        })
    );
}

#[test]
fn forward_refuses_wrong_camera_and_stats_counts() {
    assert_eq!(
        forward_err(|i| i.cameras.truncate(2)),
        length("cameras", 2, 3)
    );
    assert_eq!(
        forward_err(|i| {
            let c = i.cameras[0];
            i.cameras.push(c);
        }),
        length("cameras", 4, 3)
    );
    assert_eq!(
        forward_err(|i| i.stats.truncate(1)),
        length("image stats", 1, 3)
    );
}

#[test]
fn forward_refuses_wrong_mono_lengths() {
    assert_eq!(
        forward_err(|i| i.mono.push(0.0)),
        length("mono depth", FULL + 1, FULL)
    );
    assert_eq!(
        forward_err(|i| i.normal.truncate(3 * FULL - 3)),
        length("mono normals", 3 * FULL - 3, 3 * FULL)
    );
}

#[test]
fn forward_refuses_each_wrong_output_length() {
    assert_eq!(
        forward_outs_err(|o| o.d_ref.truncate(HALF)),
        length("depth_ref", HALF, FULL)
    );
    assert_eq!(
        forward_outs_err(|o| o.conf.push(0.0)),
        length("confidence", HALF + 1, HALF)
    );
    for k in 0..3 {
        assert_eq!(
            forward_outs_err(|o| {
                o.depth[k].pop();
            }),
            length("stage depth", HALF - 1, HALF),
            "stage {k}"
        );
        assert_eq!(
            forward_outs_err(|o| o.range[k].clear()),
            length("stage range", 0, HALF),
            "stage {k}"
        );
    }
}

#[test]
fn forward_reports_an_arena_one_byte_short_before_any_work() {
    let need = forward_plan(&ModelConfig::PAPER, HH, WW, VIEWS).bytes();
    let err = forward_with(None, |_| {}, |_| {}, |_| {}, Some(need - 1)).err();
    assert_eq!(
        err,
        Error::ArenaTooSmall {
            need,
            have: need - 1
        }
    );
}

// ---- blobs ------------------------------------------------------------------------------------

#[test]
fn an_edge_blob_is_refused_where_paper_is_expected() {
    let buf = edge_tensors_blob(&EDGE);
    let blob = Blob::parse(buf.bytes()).unwrap();
    assert_eq!(
        ModelWeights::bind_expecting(&blob, &ModelConfig::PAPER).unwrap_err(),
        Error::Model(ModelError::ConfigMismatch {
            expected: Architecture::Paper.code(),
            got: Architecture::Edge.code(),
        })
    );
    assert_eq!(
        NetworkWeights::bind_expecting(&blob, &ModelConfig::PAPER).unwrap_err(),
        Error::Model(ModelError::ConfigMismatch {
            expected: Architecture::Paper.code(),
            got: Architecture::Edge.code(),
        })
    );
    // It binds as what it is.
    assert_eq!(
        NetworkWeights::bind_expecting(&blob, &EDGE)
            .unwrap()
            .model
            .config,
        EDGE
    );
    assert_eq!(
        NetworkWeights::bind(&blob).unwrap().model.config,
        EDGE,
        "an edge blob binds as edge"
    );
}

#[test]
fn paper_weights_in_an_arena_planned_for_edge_are_refused_before_any_work() {
    // The caller sized the arena for `edge` but bound a `paper` blob: forward plans from
    // the weights' own config and finds the arena short.
    let have = forward_plan(&EDGE, HH, WW, VIEWS).bytes();
    let need = forward_plan(&ModelConfig::PAPER, HH, WW, VIEWS).bytes();
    assert!(have < need);
    let err = forward_with(None, |_| {}, |_| {}, |_| {}, Some(have)).err();
    assert_eq!(err, Error::ArenaTooSmall { need, have });
}

#[test]
fn a_config_block_that_disagrees_with_its_tensors_is_refused() {
    // The edge export's tensors under the paper config block.
    let buf = edge_tensors_blob(&ModelConfig::PAPER);
    let blob = Blob::parse(buf.bytes()).unwrap();
    assert_eq!(
        NetworkWeights::bind(&blob).unwrap_err(),
        Error::Model(ModelError::WrongShape {
            layer: "fpn.conv0.0",
            part: TensorPart::Weight,
            got: [4, 3, 3, 3, 0],
            expected: [8, 3, 3, 3, 0],
        })
    );
    // And the paper tensors under the edge block.
    let paper = weight_specs(&format!("{STEM}.safetensors"));
    let buf = make_blob(&EDGE, &paper, DType::F32, DType::F32);
    let blob = Blob::parse(buf.bytes()).unwrap();
    assert_eq!(
        NetworkWeights::bind(&blob).unwrap_err(),
        Error::Model(ModelError::WrongShape {
            layer: "fpn.conv0.0",
            part: TensorPart::Weight,
            got: [8, 3, 3, 3, 0],
            expected: [4, 3, 3, 3, 0],
        })
    );
}

#[test]
fn a_truncated_blob_is_refused() {
    let buf = paper_f32_blob();
    let bytes = buf.bytes();
    let len = bytes.len();
    let short = AlignedBuf::new(&bytes[..len - 1]);
    assert_eq!(
        Blob::parse(short.bytes()).unwrap_err(),
        BlobError::Truncated {
            got: len - 1,
            expected: len
        }
    );
    let half = AlignedBuf::new(&bytes[..len / 2]);
    assert_eq!(
        Blob::parse(half.bytes()).unwrap_err(),
        BlobError::Truncated {
            got: len / 2,
            expected: len
        }
    );
    let header = AlignedBuf::new(&bytes[..10]);
    let err = Blob::parse(header.bytes()).unwrap_err();
    assert!(
        matches!(err, BlobError::Truncated { got: 10, expected } if expected > 10),
        "{err:?}"
    );
    let empty = AlignedBuf::new(&[]);
    let err = Blob::parse(empty.bytes()).unwrap_err();
    assert!(
        matches!(err, BlobError::Truncated { got: 0, .. }),
        "{err:?}"
    );
}

// ---- run_tile: the scene --------------------------------------------------------------------

#[test]
fn run_tile_refuses_each_wrong_scene_length() {
    assert_eq!(
        tile_err(|i| {
            i.images.pop();
        }),
        length("scene images", 3 * 3 * FULL - 1, 3 * 3 * FULL)
    );
    assert_eq!(
        tile_err(|i| i.cameras.truncate(2)),
        length("scene cameras", 2, 3)
    );
    assert_eq!(
        tile_err(|i| {
            let s = i.stats[0];
            i.stats.push(s);
        }),
        length("scene image stats", 4, 3)
    );
    assert_eq!(
        tile_err(|i| i.mono.truncate(FULL - WW)),
        length("scene mono depth", FULL - WW, FULL)
    );
    assert_eq!(
        tile_err(|i| i.normal.push(0.0)),
        length("scene mono normals", 3 * FULL + 1, 3 * FULL)
    );
}

#[test]
fn run_tile_refuses_one_or_nine_views() {
    for views in [1, 9] {
        assert_eq!(
            tile_err(|i| i.views = views),
            Error::Shape(ShapeError::Unsupported {
                what: "views (2..=8)",
                got: views
            })
        );
    }
}

// ---- run_tile: tile, limits, outputs, arena ---------------------------------------------------

#[test]
fn run_tile_refuses_each_wrong_output_length() {
    assert_eq!(
        tile_outs_err(|o| o.d_ref.truncate(CORE_N)),
        length("tile depth_ref", CORE_N, 4 * CORE_N)
    );
    // The window's size, not the core's.
    assert_eq!(
        tile_outs_err(|o| o.conf.resize(256, 0.0)),
        length("tile confidence", 256, CORE_N)
    );
    for k in 0..3 {
        assert_eq!(
            tile_outs_err(|o| o.depth[k].push(0.0)),
            length("tile stage depth", CORE_N + 1, CORE_N),
            "stage {k}"
        );
        assert_eq!(
            tile_outs_err(|o| {
                o.range[k].pop();
            }),
            length("tile stage range", CORE_N - 1, CORE_N),
            "stage {k}"
        );
    }
}

#[test]
fn run_tile_refuses_a_window_larger_than_the_limits() {
    // Limits for a 16x16 window; the tile's window is 32x32.
    let err = tile_limits_err(|l| {
        l.window_w = 16;
        l.window_h = 16;
    });
    assert_eq!(
        err,
        Error::Tile(TileError::WindowTooLarge {
            need_w: 32,
            need_h: 32,
            max_w: 16,
            max_h: 16
        })
    );
}

#[test]
fn run_tile_refuses_a_source_footprint_beyond_the_limits() {
    let err = tile_limits_err(|l| {
        l.source.max_w = 16;
        l.source.max_h = 16;
    });
    assert!(
        matches!(
            err,
            Error::Tile(TileError::FootprintTooLarge {
                max_w: 16,
                max_h: 16,
                need_w,
                need_h,
            }) if need_w > 16 || need_h > 16
        ),
        "{err:?}"
    );
}

#[test]
fn a_core_outside_the_image_is_refused() {
    // By the tile constructor ...
    let core = Rect {
        x0: 12,
        y0: 0,
        w: 8,
        h: 8,
    };
    assert_eq!(
        TileSpec::new(core, WW / 2, HH / 2, 4).unwrap_err(),
        Error::Tile(TileError::CoreExceedsImage {
            need_w: 20,
            need_h: 8,
            have_w: 16,
            have_h: 16
        })
    );
    // ... by run_tile for a hand-built spec that disagrees with itself ...
    assert_eq!(
        tile_spec_err(|t| t.window.x0 = 8),
        Error::Tile(TileError::InconsistentSpec)
    );
    // ... and for a consistent hand-built spec whose window leaves the grid.
    let err = tile_spec_err(|t| {
        t.window.x0 = 8;
        t.core.x0 = 8 + t.crop.x0;
        t.output.x0 = t.core.x0;
    });
    assert_eq!(
        err,
        Error::Tile(TileError::CoreExceedsImage {
            need_w: 24,
            need_h: 16,
            have_w: 16,
            have_h: 16
        })
    );
    // An empty window cannot hold the crop.
    let err = tile_spec_err(|t| t.window.w = 0);
    assert_eq!(err, Error::Tile(TileError::InconsistentSpec));
}

#[test]
fn run_tile_refuses_a_crop_outside_the_window() {
    let err = tile_spec_err(|t| t.crop.x0 = 12);
    assert_eq!(err, Error::Tile(TileError::InconsistentSpec));
}

#[test]
fn run_tile_refuses_an_output_that_does_not_hold_the_core() {
    // An output shifted off its core, with the crop following it (otherwise consistent).
    let err = tile_spec_err(|t| {
        t.output.x0 += 1;
        t.crop.x0 += 1;
    });
    assert_eq!(err, Error::Tile(TileError::InconsistentSpec));
    // An output narrower than its core, crop likewise.
    let err = tile_spec_err(|t| {
        t.output.w -= 1;
        t.crop.w -= 1;
    });
    assert_eq!(err, Error::Tile(TileError::InconsistentSpec));
}

#[test]
fn run_tile_refuses_limits_not_multiples_of_16() {
    let unsupported = |what, got| Error::Shape(ShapeError::Unsupported { what, got });
    assert_eq!(
        tile_limits_err(|l| l.window_w = 24),
        unsupported("tile window width not a multiple of 16", 24)
    );
    assert_eq!(
        tile_limits_err(|l| l.window_h = 0),
        unsupported("tile window height not a multiple of 16", 0)
    );
    assert_eq!(
        tile_limits_err(|l| l.source.max_w = 40),
        unsupported("source window width not a multiple of 16", 40)
    );
    assert_eq!(
        tile_limits_err(|l| l.source.max_h = 33),
        unsupported("source window height not a multiple of 16", 33)
    );
}

#[test]
fn run_tile_refuses_a_negative_or_non_finite_depth_margin() {
    for bad in [-0.1, -f32::MIN_POSITIVE, f32::NAN, f32::INFINITY] {
        assert_eq!(
            tile_limits_err(|l| l.depth_margin = bad),
            Error::InvalidParameter {
                what: "tile depth margin (finite, >= 0)"
            },
            "{bad}"
        );
    }
}

#[test]
fn run_tile_reports_an_arena_one_byte_short_before_any_work() {
    // The tile's own need (its windows can be smaller than the limits): ask with no arena.
    let need = match tile_with(|_| {}, |_| {}, |_| {}, |_| {}, Some(0)).err() {
        Error::ArenaTooSmall { need, have: 0 } => need,
        other => panic!("{other:?}"),
    };
    assert!(need <= tile_plan(&ModelConfig::PAPER, &default_limits(), VIEWS).bytes());
    let err = tile_with(|_| {}, |_| {}, |_| {}, |_| {}, Some(need - 1)).err();
    assert_eq!(
        err,
        Error::ArenaTooSmall {
            need,
            have: need - 1
        }
    );
    // And exactly `need` is enough.
    tile_with(|_| {}, |_| {}, |_| {}, |_| {}, Some(need))
        .result
        .unwrap();
}
