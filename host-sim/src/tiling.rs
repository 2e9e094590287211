//! The host-side tile driver: a dataset sample becomes a kernel [`Scene`], the scene is cut
//! into a [`TileGrid`], and `threads` workers run the tiles with [`run_tile`], each in ONE
//! arena allocated once at [`tile_plan`]'s exact size. A tile whose source footprint exceeds
//! the planned source window is split into smaller cores and requeued.
//!
//! Each tile reports its core grown by the blend overlap, and the outputs are blended into
//! whole-image maps with the kernel's [`BlendBand`] (one band the height of the image; the
//! firmware uses the same helper in row bands). Every half-resolution pixel is in exactly one
//! core (checked with a coverage count), and finished tiles enter the blend in a fixed order
//! (by core position, whatever order the workers finish them in), so the result does not
//! depend on the number of threads.
//!
//! Also here: loading a weight blob (from a file or the model embedded in the binary) into a
//! 16-aligned buffer, and a whole-image mode that runs [`forward`] once on the whole image
//! (the reference the tiled output is compared against).

use crate::dataset::{Sample, ViewRecord};
use crate::error::{Result, SimError};
use adr_mvs_kernel::arena::{Arena, ARENA_ALIGN};
use adr_mvs_kernel::blob::{Blob, ModelConfig};
use adr_mvs_kernel::error::{Error as KernelError, TileError};
use adr_mvs_kernel::geometry::{Camera, DepthRange, Mat3};
use adr_mvs_kernel::net::blend::BlendBand;
use adr_mvs_kernel::net::feature_store::{
    block_len, block_side_for, compute_block, feature_blocks, place_block, store_len,
};
use adr_mvs_kernel::net::forward::{
    forward, forward_plan, ForwardJob, ForwardOutputs, ViewImage, SIZE_DIVISOR,
};
use adr_mvs_kernel::net::fpn::ImageStats;
use adr_mvs_kernel::net::stages::{MonoKind, MonoRange};
use adr_mvs_kernel::net::tile::{Rect, TileGrid, TileSpec};
use adr_mvs_kernel::net::tiled::{
    run_tile, run_tile_on_features, tile_plan, tile_plan_on_features, Scene, TileLimits,
    TileOutputs,
};
use adr_mvs_kernel::net::weights::STAGES;
use adr_mvs_kernel::net::NetworkWeights;
use std::borrow::BorrowMut;
use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex, MutexGuard, PoisonError};
use std::time::Instant;

/// The committed model (`models/edge.f32.blob`), built into the binary so `adr-mvs run` and
/// `adr-mvs demo` work from any directory.
pub const EMBEDDED_MODEL: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/edge.f32.blob"
));

/// How the embedded model is named in messages.
pub const EMBEDDED_MODEL_NAME: &str = "<embedded models/edge.f32.blob>";

/// Cores are not split below this many half-resolution pixels on a side.
pub const MIN_CORE: usize = 8;

// ---------------------------------------------------------------------------------------------
// Aligned buffers and weight blobs

/// A zero-initialised byte buffer whose first byte is [`ARENA_ALIGN`]-aligned (blobs and
/// arenas need an aligned base; a `Vec<u8>` guarantees only 1). No `unsafe`: the `Vec` is
/// over-allocated and the slice starts at the first aligned byte.
#[derive(Debug, Clone)]
pub struct AlignedBytes {
    storage: Vec<u8>,
    start: usize,
    len: usize,
}

impl AlignedBytes {
    /// `len` zero bytes, or `Usage` naming `what` and the size if the machine cannot
    /// provide them (an error instead of an abort on the failed allocation).
    pub fn try_zeroed(len: usize, what: &str) -> Result<Self> {
        let storage = filled_vec(len.saturating_add(ARENA_ALIGN), 0u8, what)?;
        let addr = storage.as_ptr() as usize;
        let start = (ARENA_ALIGN - addr % ARENA_ALIGN) % ARENA_ALIGN;
        Ok(AlignedBytes {
            storage,
            start,
            len,
        })
    }

    /// This buffer resized to `len` bytes where its storage already holds them (the bytes
    /// are then whatever its last user left), else `len` fresh zero bytes
    /// ([`try_zeroed`](Self::try_zeroed)).
    ///
    /// # Errors
    /// As [`try_zeroed`](Self::try_zeroed).
    pub fn reuse_or_zeroed<'a>(
        slot: &'a mut Option<Self>,
        len: usize,
        what: &str,
    ) -> Result<&'a mut Self> {
        let fits = slot
            .as_ref()
            .is_some_and(|b| b.storage.len() >= b.start.saturating_add(len));
        if !fits {
            // The old buffer goes first, so the two never need memory at once.
            *slot = None;
        }
        let buffer = match slot {
            Some(b) => b,
            None => slot.insert(Self::try_zeroed(len, what)?),
        };
        buffer.len = len;
        Ok(buffer)
    }

    /// `len` zero bytes.
    pub fn zeroed(len: usize) -> Self {
        let storage = vec![0u8; len + ARENA_ALIGN];
        let addr = storage.as_ptr() as usize;
        let start = (ARENA_ALIGN - addr % ARENA_ALIGN) % ARENA_ALIGN;
        AlignedBytes {
            storage,
            start,
            len,
        }
    }

    /// An aligned copy of `bytes`.
    pub fn copy_of(bytes: &[u8]) -> Self {
        let mut b = Self::zeroed(bytes.len());
        b.bytes_mut().copy_from_slice(bytes);
        b
    }

    /// The bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.storage[self.start..self.start + self.len]
    }

    /// The bytes, mutable.
    pub fn bytes_mut(&mut self) -> &mut [u8] {
        &mut self.storage[self.start..self.start + self.len]
    }
}

/// The largest weight blob file read, 2^30 bytes (1 GiB; the paper configuration in f32 is
/// about 6.5 MB), unless [`MAX_BLOB_ENV`] says otherwise: the file's length is checked before
/// it is read, so a huge file is an error naming it instead of memory for all of it.
pub const DEFAULT_MAX_BLOB_BYTES: usize = 1 << 30;

/// The environment variable that sets another [`DEFAULT_MAX_BLOB_BYTES`].
pub const MAX_BLOB_ENV: &str = "ADR_MVS_MAX_BLOB_BYTES";

/// A weight blob in an aligned buffer, checked to parse and bind, with where it came from.
#[derive(Debug, Clone)]
pub struct ModelBlob {
    bytes: AlignedBytes,
    /// The file it was read from ([`EMBEDDED_MODEL_NAME`] for the built-in model).
    pub source: PathBuf,
}

impl ModelBlob {
    /// Reads and checks the blob file `path`.
    ///
    /// # Errors
    /// `Missing` if nothing is at `path`, `Format` if it is not a regular file (a folder, a
    /// device such as `/dev/zero`, a pipe) or is larger than [`DEFAULT_MAX_BLOB_BYTES`] (or
    /// [`MAX_BLOB_ENV`]; checked before anything is read), `Io` if it cannot be read,
    /// `Weights` (naming the file) if it does not parse or bind to the network.
    pub fn read(path: &Path) -> Result<Self> {
        if !path.is_file() {
            if path.exists() {
                return Err(SimError::format(
                    path,
                    "the weight blob must be a regular file (this is a folder, device or pipe)",
                ));
            }
            return Err(SimError::missing(path, "the weight blob file"));
        }
        let limit = crate::dataset::limit_from_env(MAX_BLOB_ENV, DEFAULT_MAX_BLOB_BYTES);
        let bytes = crate::dataset::read_bounded(path, limit, MAX_BLOB_ENV, "a weight blob")?;
        // One aligned copy, reserved fallibly (the read buffer is dropped right after).
        let mut aligned = AlignedBytes::try_zeroed(bytes.len(), "the weight blob")?;
        aligned.bytes_mut().copy_from_slice(&bytes);
        drop(bytes);
        let blob = ModelBlob {
            bytes: aligned,
            source: path.to_path_buf(),
        };
        blob.weights()?;
        Ok(blob)
    }

    /// The model built into the binary ([`EMBEDDED_MODEL`]).
    ///
    /// # Errors
    /// `Weights` if the embedded blob does not bind (a build with a broken model file).
    pub fn embedded() -> Result<Self> {
        Self::from_bytes(EMBEDDED_MODEL, Path::new(EMBEDDED_MODEL_NAME))
    }

    /// [`read`](Self::read) for `Some(path)`, else [`embedded`](Self::embedded).
    ///
    /// # Errors
    /// As those.
    pub fn load(path: Option<&Path>) -> Result<Self> {
        match path {
            Some(p) => Self::read(p),
            None => Self::embedded(),
        }
    }

    /// An aligned copy of `bytes`, checked; `source` names it in errors.
    ///
    /// # Errors
    /// `Weights` if the bytes do not parse or bind.
    pub fn from_bytes(bytes: &[u8], source: &Path) -> Result<Self> {
        let blob = ModelBlob {
            bytes: AlignedBytes::copy_of(bytes),
            source: source.to_path_buf(),
        };
        blob.weights()?;
        Ok(blob)
    }

    /// The network's weights, borrowed from the blob.
    ///
    /// # Errors
    /// `Weights` naming [`source`](Self::source) if the blob does not parse or bind.
    pub fn weights(&self) -> Result<NetworkWeights<'_>> {
        let wrap = |e: KernelError| SimError::Weights {
            path: self.source.clone(),
            source: Box::new(e),
        };
        let blob = Blob::parse(self.bytes.bytes()).map_err(|e| wrap(e.into()))?;
        NetworkWeights::bind(&blob).map_err(wrap)
    }

    /// The configuration the blob was trained for.
    ///
    /// # Errors
    /// As [`weights`](Self::weights).
    pub fn config(&self) -> Result<ModelConfig> {
        Ok(self.weights()?.model.config)
    }

    /// Tensors per storage dtype, `(f32, f16, int8)`, for reports (zeros if the blob does
    /// not parse, which [`ModelBlob::from_bytes`] rules out).
    pub fn dtype_counts(&self) -> (usize, usize, usize) {
        use adr_mvs_kernel::weights::DType;
        let mut n = (0, 0, 0);
        if let Ok(blob) = Blob::parse(self.bytes.bytes()) {
            for t in blob.tensors() {
                match t.dtype() {
                    DType::F32 => n.0 += 1,
                    DType::F16 => n.1 += 1,
                    DType::I8 => n.2 += 1,
                }
            }
        }
        n
    }

    /// Size of the blob in bytes.
    pub fn len(&self) -> usize {
        self.bytes.bytes().len()
    }

    /// Whether the blob is empty (never, for a checked blob).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

// ---------------------------------------------------------------------------------------------
// Scenes

/// The owned buffers a kernel [`Scene`] borrows: every view of one sample, as the twin's
/// loader prepares them (images in `[0, 1]`, the mono range of the whole mono map).
#[derive(Debug, Clone)]
pub struct SceneData {
    /// RGB images `(V, 3, H, W)`, the reference first.
    pub images: Vec<f32>,
    /// Number of views.
    pub views: usize,
    /// Image height.
    pub height: usize,
    /// Image width.
    pub width: usize,
    /// Every view's camera, in the kernel's convention.
    pub cameras: Vec<Camera>,
    /// The reference camera file's depth range.
    pub range: DepthRange,
    /// The reference camera file's depth interval.
    pub interval: f32,
    /// The reference's mono depth `(H, W)`.
    pub mono_depth: Vec<f32>,
    /// Min and max of the whole mono map (inverse-depth-like).
    pub mono_range: MonoRange,
    /// The reference's mono normals `(3, H, W)`, unit length (or zero where the file had a
    /// zero vector).
    pub mono_normal: Vec<f32>,
    /// Mono normals that were not unit length in the file and were normalised (a warning is
    /// printed when there are any).
    pub normals_normalised: usize,
    /// Normalisation statistics of every whole image.
    pub stats: Vec<ImageStats>,
}

impl SceneData {
    /// Loads the reference and its sources of `sample`.
    ///
    /// Images whose sides are not multiples of 16 (the network's [`SIZE_DIVISOR`]) are padded
    /// on the right and at the bottom to the next multiple by repeating the last column and
    /// row (images, mono depth and normals alike; the principal point does not move), so
    /// [`SceneData::width`] and [`SceneData::height`] are the padded size; the statistics and
    /// the mono range are the unpadded images'. Crop the outputs back with
    /// [`Stitched::cropped`] to the reference's own size.
    ///
    /// # Errors
    /// The dataset loaders' errors (missing priors included); `Format` naming the file for an
    /// empty reference, a source whose size differs from the reference, a camera or range the
    /// kernel rejects, or a mono depth with a non-finite pixel or a span too wide for f32
    /// (its inverse-depth normalisation would overflow).
    pub fn from_sample(sample: &Sample) -> Result<Self> {
        let r = &sample.reference;
        let (w, h) = (r.width, r.height);
        if w == 0 || h == 0 {
            return Err(SimError::format(&r.image, format!("image is {w}x{h}")));
        }
        let (pw, ph) = (
            w.next_multiple_of(SIZE_DIVISOR),
            h.next_multiple_of(SIZE_DIVISOR),
        );
        let plane = w * h;
        let padded_plane = pw * ph;
        let views: Vec<&ViewRecord> = std::iter::once(r).chain(&sample.sources).collect();
        let mut images: Vec<f32> =
            reserved_vec(views.len() * 3 * padded_plane, "the scene's images")?;
        let mut planar: Vec<f32> = reserved_vec(3 * plane, "an image's planes")?;
        let mut cameras = Vec::with_capacity(views.len());
        let mut stats = Vec::with_capacity(views.len());
        for v in &views {
            if (v.width, v.height) != (w, h) {
                return Err(SimError::format(
                    &v.image,
                    format!(
                        "source size {}x{} differs from the reference {w}x{h} ({})",
                        v.width,
                        v.height,
                        r.image.display()
                    ),
                ));
            }
            let img = v.load_image()?;
            planar.clear();
            for c in 0..3 {
                planar.extend(
                    img.data
                        .iter()
                        .skip(c)
                        .step_by(3)
                        .map(|&p| f32::from(p) / 255.0),
                );
            }
            stats.push(
                ImageStats::of(&planar, h, w)
                    .map_err(|e| SimError::format(&v.image, e.to_string()))?,
            );
            for c in 0..3 {
                pad_plane(
                    &planar[c * plane..(c + 1) * plane],
                    (w, h),
                    (pw, ph),
                    &mut images,
                );
            }
            cameras.push(kernel_camera(v)?);
        }
        if r.d_max > MAX_DEPTH_M {
            return Err(SimError::format(
                &r.cam,
                format!(
                    "depth range [{}, {:e}] m reaches beyond {MAX_DEPTH_M:e} m, which no aerial \
                     view has; the camera file's range is wrong",
                    r.d_min, r.d_max
                ),
            ));
        }
        let range = DepthRange::new(r.d_min as f32, r.d_max as f32)
            .map_err(|e| SimError::format(&r.cam, e.to_string()))?;
        for warning in parallax_warnings(sample) {
            eprintln!("{}: {warning}", r.cam.display());
        }
        let mono = r.load_mono_depth()?;
        let mono_path = || r.mono_depth.clone().unwrap_or_default();
        // A non-finite prior pixel would spread through the network's convolutions into a
        // whole neighbourhood of non-finite depths: refuse it, saying where.
        let bad = mono.data.iter().filter(|v| !v.is_finite()).count();
        if let Some(first) = mono.data.iter().position(|v| !v.is_finite()) {
            return Err(SimError::format(
                mono_path(),
                format!(
                    "mono depth has {bad} non-finite pixels of {} (the first at column {}, row \
                     {}); the prior must be finite everywhere",
                    mono.data.len(),
                    first % w,
                    first / w
                ),
            ));
        }
        let (lo, hi) = mono
            .data
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        if !(lo.is_finite() && hi.is_finite()) {
            return Err(SimError::format(mono_path(), "mono depth has no pixels"));
        }
        if !(hi - lo).is_finite() || hi.abs() > MAX_MONO_MAGNITUDE || lo.abs() > MAX_MONO_MAGNITUDE
        {
            return Err(SimError::format(
                mono_path(),
                format!(
                    "mono depth spans [{lo:e}, {hi:e}]: values beyond {MAX_MONO_MAGNITUDE:e} \
                     overflow its normalisation"
                ),
            ));
        }
        let normals = r.load_mono_normal()?;
        let (unit, normals_normalised) = unit_normals(&normals.data);
        if normals_normalised > 0 {
            eprintln!(
                "{}: {normals_normalised} of {} normals were not unit length; normalised",
                r.mono_normal.clone().unwrap_or_default().display(),
                unit.len()
            );
        }
        let mut mono_normal = reserved_vec(3 * padded_plane, "the mono normals")?;
        let mut channel = reserved_vec(plane, "a mono normal channel")?;
        for c in 0..3 {
            channel.clear();
            channel.extend(unit.iter().map(|n| n[c]));
            pad_plane(&channel, (w, h), (pw, ph), &mut mono_normal);
        }
        let mut mono_depth = reserved_vec(padded_plane, "the mono depth")?;
        pad_plane(&mono.data, (w, h), (pw, ph), &mut mono_depth);
        Ok(SceneData {
            images,
            views: views.len(),
            height: ph,
            width: pw,
            cameras,
            range,
            interval: r.interval as f32,
            mono_depth,
            mono_range: MonoRange {
                r_min: lo,
                r_max: hi,
                kind: MonoKind::Inverse,
            },
            mono_normal,
            normals_normalised,
            stats,
        })
    }

    /// The kernel's view of these buffers.
    pub fn scene(&self) -> Scene<'_> {
        Scene {
            images: &self.images,
            views: self.views,
            height: self.height,
            width: self.width,
            cameras: &self.cameras,
            range: self.range,
            interval: self.interval,
            mono_depth: &self.mono_depth,
            mono_range: self.mono_range,
            mono_normal: &self.mono_normal,
            stats: &self.stats,
        }
    }
}

/// Appends the `(w, h)` plane `src` to `out` as a `(pw, ph)` plane (`pw >= w`, `ph >= h`),
/// repeating its last column and last row into the padding.
fn pad_plane(src: &[f32], (w, h): (usize, usize), (pw, ph): (usize, usize), out: &mut Vec<f32>) {
    for row in src
        .chunks_exact(w)
        .chain(src.chunks_exact(w).skip(h - 1).cycle().take(ph - h))
    {
        out.extend_from_slice(row);
        let last = row[w - 1];
        out.extend(std::iter::repeat_n(last, pw - w));
    }
}

/// A view's camera in the kernel's form (the host camera is already OpenCV world->camera).
/// The largest `d_max` a camera file may give (metres): beyond any aerial or orbital view.
pub const MAX_DEPTH_M: f64 = 1e7;

/// Parallax below this (pixels) across the whole depth range cannot be resolved.
const MIN_RESOLVABLE_PARALLAX_PX: f64 = 0.5;

/// Warnings for a depth range that does not fit the cameras, from the reference's centre
/// pixel followed along its ray over the range and projected into each source: if even the
/// source it moves most in moves under half a pixel from `d_min` to `d_max`, depth cannot be
/// resolved; if at no depth of the range it lands inside any source image, the views cannot
/// overlap. (Projecting, not `f B / d`: aerial views are tilted towards a common area, so a
/// centre-to-centre baseline alone says nothing about where the point lands.)
pub fn parallax_warnings(sample: &Sample) -> Vec<String> {
    let r = &sample.reference;
    let cam = &r.camera;
    let (u, v) = (r.width as f64 / 2.0, r.height as f64 / 2.0);
    // The world point at depth `d` on the reference's centre ray.
    let point = |d: f64| -> [f64; 3] {
        let p = [(u - cam.cx) / cam.f * d, (v - cam.cy) / cam.f * d, d];
        let q = [p[0] - cam.t[0], p[1] - cam.t[1], p[2] - cam.t[2]];
        // R^T q: world = R^T (p_cam - t).
        [0, 1, 2].map(|i| cam.r[0][i] * q[0] + cam.r[1][i] * q[1] + cam.r[2][i] * q[2])
    };
    let project = |src: &crate::camera::HostCamera, x: [f64; 3]| -> Option<[f64; 2]> {
        let p = [0, 1, 2]
            .map(|i| src.r[i][0] * x[0] + src.r[i][1] * x[1] + src.r[i][2] * x[2] + src.t[i]);
        (p[2] > 0.0).then(|| [src.f * p[0] / p[2] + src.cx, src.f * p[1] / p[2] + src.cy])
    };
    if sample.sources.is_empty() || !(r.d_min > 0.0 && r.d_max >= r.d_min) {
        return Vec::new();
    }
    let depths = [r.d_min, 0.5 * (r.d_min + r.d_max), r.d_max];
    let mut most = 0.0f64;
    let mut lands_inside = false;
    for s in &sample.sources {
        let hits: Vec<Option<[f64; 2]>> = depths
            .iter()
            .map(|&d| project(&s.camera, point(d)))
            .collect();
        if let (Some(a), Some(b)) = (hits[0], hits[2]) {
            most = most.max(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt());
        }
        lands_inside |= hits.iter().flatten().any(|p| {
            (0.0..s.width as f64).contains(&p[0]) && (0.0..s.height as f64).contains(&p[1])
        });
    }
    let mut out = Vec::new();
    if most < MIN_RESOLVABLE_PARALLAX_PX {
        out.push(format!(
            "the depth range [{}, {}] m moves the image centre's point by at most {most:.3} px \
             in any source: depth cannot be resolved; check the range and the cameras",
            r.d_min, r.d_max
        ));
    }
    if !lands_inside {
        out.push(format!(
            "the image centre's point at depths [{}, {}] m lands in no source image: the views \
             cannot overlap; check the range and the cameras",
            r.d_min, r.d_max
        ));
    }
    out
}

/// An empty `Vec` with room for `len` values, or `Usage` naming `what` and the bytes if the
/// machine cannot provide them (an error instead of an abort on the failed allocation).
fn reserved_vec<T>(len: usize, what: &str) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(len).map_err(|_| {
        let bytes = len.saturating_mul(std::mem::size_of::<T>());
        SimError::Usage(format!(
            "cannot allocate {bytes} bytes ({:.1} MiB) for {what}",
            bytes as f64 / MIB
        ))
    })?;
    Ok(v)
}

/// `len` copies of `value` ([`reserved_vec`]'s errors).
fn filled_vec<T: Clone>(len: usize, value: T, what: &str) -> Result<Vec<T>> {
    let mut v = reserved_vec(len, what)?;
    v.resize(len, value);
    Ok(v)
}

/// The largest mono depth value accepted: beyond it the inverse-depth normalisation of the
/// prior (differences and ratios of the map's values) leaves the range of f32.
pub const MAX_MONO_MAGNITUDE: f32 = 1e18;

/// How far from 1 a decoded normal's length may be before it counts as not unit length: the
/// 16-bit PNG code moves a unit normal's length by about 1e-4.
const NORMAL_LENGTH_TOLERANCE: f32 = 1e-2;

/// `normals` scaled to unit length where they are not (zero vectors stay zero), and how
/// many were scaled.
fn unit_normals(normals: &[[f32; 3]]) -> (Vec<[f32; 3]>, usize) {
    let mut count = 0;
    let unit = normals
        .iter()
        .map(|n| {
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if len > 0.0 && (len - 1.0).abs() > NORMAL_LENGTH_TOLERANCE {
                count += 1;
                [n[0] / len, n[1] / len, n[2] / len]
            } else {
                *n
            }
        })
        .collect();
    (unit, count)
}

fn kernel_camera(v: &ViewRecord) -> Result<Camera> {
    let c = &v.camera;
    let k: Mat3 = [
        [c.f as f32, 0.0, c.cx as f32],
        [0.0, c.f as f32, c.cy as f32],
        [0.0, 0.0, 1.0],
    ];
    Camera::from_matrices(&k, c.r, c.t).map_err(|e| SimError::format(&v.cam, e.to_string()))
}

// ---------------------------------------------------------------------------------------------
// The driver

/// How a scene is cut into tiles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TileConfig {
    /// Core side, half-resolution pixels.
    pub core: usize,
    /// Halo on each side of the core, half-resolution pixels.
    pub halo: usize,
    /// Source windows may be this many full-resolution pixels larger than the reference
    /// window on each axis.
    pub source_extra: usize,
    /// Footprints follow candidates this many depth-range spans past the range.
    pub depth_margin: f32,
    /// Blend overlap, half-resolution pixels (at most the halo): each tile's outputs reach
    /// this far past its core and are blended with the neighbours' across the borders; 0 cuts
    /// each tile at its core.
    pub overlap: usize,
    /// Run [`forward`] once on the whole image instead (the other fields are ignored).
    pub whole_image: bool,
    /// Where the tiles' FPN features come from.
    pub features: Features,
    /// How the U-Net stores its volumes (the whole-image mode too).
    pub volumes: Volumes,
}

/// How the U-Net stores its volumes (`--volumes`; the kernel's `ModelConfig::volumes`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Volumes {
    /// 4 bytes per value, the values exactly as computed.
    F32,
    /// 2 bytes per value: half the U-Net's memory, each layer's output rounded to 11
    /// significant bits (the arithmetic stays f32).
    F16,
}

impl Volumes {
    /// The kernel's format.
    pub fn format(self) -> adr_mvs_kernel::ops::volume::VolumeFormat {
        match self {
            Volumes::F32 => adr_mvs_kernel::ops::volume::VolumeFormat::F32,
            Volumes::F16 => adr_mvs_kernel::ops::volume::VolumeFormat::F16,
        }
    }
}

/// Where a tiled run gets its FPN features.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Features {
    /// Every view's features computed once per image, block by block in the workers' arenas,
    /// into a store beside them (`F x H/2 x W/2` floats per view, two thirds of the images'
    /// own size) that every tile reads (kernel `run_tile_on_features`).
    #[default]
    Shared,
    /// Each tile runs the FPN on its reference window and every source window (kernel
    /// `run_tile`): nothing beside the arena, the firmware's path; source features are
    /// recomputed by neighbouring tiles and a tile whose footprint outgrows the planned source
    /// window is split.
    PerTile,
}

impl Default for TileConfig {
    /// Core 96, halo 24, blend overlap 12, shared features, f16 U-Net volumes, sources 384 px
    /// larger (per-tile features only), depth margin 0.5: 29.9 MiB per worker for the edge
    /// configuration with 3 views (`adr-mvs plan`). The f16 volumes halve the U-Net's memory,
    /// which pays for the larger core in the 32 MiB budget; on the whole test preset
    /// (docs/memory.md "f16 volumes and the core-96 default") the MAE is within 0.2 cm of a
    /// whole-image run, the mean per-pixel difference to it is 19 cm (32 cm at core 64) and
    /// the work 1.7x a whole-image pass (2.4x at core 64). The 24-pixel halo keeps the U-Net's
    /// context (16 pixels cost 1.4 cm at core 64). With per-tile
    /// features the source allowance covers the parallax of the test preset and of the large
    /// 3536x3888 synthetic scene (a 74 m baseline: about 270 px over the widened range); the
    /// driver splits any tile that still does not fit.
    fn default() -> Self {
        TileConfig {
            core: 96,
            halo: 24,
            source_extra: 384,
            depth_margin: 0.5,
            overlap: 12,
            whole_image: false,
            features: Features::Shared,
            volumes: Volumes::F16,
        }
    }
}

impl TileConfig {
    /// The whole-image mode: one [`forward`] over the whole image.
    pub fn whole() -> Self {
        TileConfig {
            whole_image: true,
            ..TileConfig::default()
        }
    }

    /// The configuration in words, as the run's messages and report give it.
    pub fn describe(&self) -> String {
        if self.whole_image {
            return "whole image (one tile per view)".to_string();
        }
        let features = match self.features {
            Features::Shared => "FPN features once per image (shared)".to_string(),
            Features::PerTile => format!(
                "FPN per tile, sources up to {} px beyond the window",
                self.source_extra
            ),
        };
        format!(
            "core {}, halo {}, blend overlap {} (half-res px); {features}",
            self.core, self.halo, self.overlap
        )
    }

    /// The tile limits this configuration plans for (any image size).
    pub fn limits(&self) -> TileLimits {
        TileLimits::square(self.core, self.halo, self.source_extra, self.depth_margin)
    }

    /// [`limits`](Self::limits) clamped to a `width x height` image: no window can exceed the
    /// image, so a small image needs no larger arena than itself.
    pub fn limits_for(&self, width: usize, height: usize) -> TileLimits {
        let mut l = self.limits();
        l.window_w = l.window_w.min(width);
        l.window_h = l.window_h.min(height);
        l.source.max_w = l.source.max_w.min(width);
        l.source.max_h = l.source.max_h.min(height);
        l
    }
}

/// What a run did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunReport {
    /// Tiles run to completion (1 in whole-image mode).
    pub tiles: usize,
    /// Tiles split because their source footprint was too large.
    pub tiles_split: usize,
    /// Arena bytes per worker (the plan's exact size).
    pub arena_bytes: usize,
    /// Worker threads used.
    pub threads: usize,
    /// Wall time of the run, seconds.
    pub wall_s: f64,
    /// Full-resolution pixels whose depth came out non-positive and were marked invalid
    /// ([`Stitched::mark_invalid`]).
    pub invalid_pixels: usize,
}

/// Whole-image outputs stitched from the tiles' cores.
#[derive(Debug, Clone)]
pub struct Stitched {
    /// Image width (full resolution).
    pub width: usize,
    /// Image height (full resolution).
    pub height: usize,
    /// D_ref `(H, W)`, metres.
    pub depth_ref: Vec<f32>,
    /// Stage-3 confidence `(H/2, W/2)`.
    pub confidence: Vec<f32>,
    /// D_pred of stage 1, 2, 3, each `(H/2, W/2)`.
    pub depth: [Vec<f32>; STAGES],
    /// R_k of stage 1, 2, 3, each `(H/2, W/2)`.
    pub range: [Vec<f32>; STAGES],
    /// How many tile cores hold each half-resolution pixel (all 1 after a successful run;
    /// with a blend overlap, neighbouring outputs also reach past their cores).
    pub coverage: Vec<u8>,
    /// The cores placed, half-resolution pixels, in the order they finished.
    pub cores: Vec<Rect>,
    /// What the run did.
    pub report: RunReport,
}

impl Stitched {
    /// The cores as a full-resolution tile grid (what `adr-mvs eval` scores seams against).
    pub fn core_grid(&self) -> crate::seams::CoreGrid {
        crate::seams::CoreGrid {
            width: self.width,
            height: self.height,
            cores: self
                .cores
                .iter()
                .map(|c| [2 * c.x0, 2 * c.y0, 2 * c.w, 2 * c.h])
                .collect(),
        }
    }

    /// These maps cut to the top-left `width x height` (full resolution; the half-resolution
    /// maps to `width / 2 x height / 2`): the outputs of a scene [`SceneData::from_sample`]
    /// padded, back at the image's own size. Sizes at or above the current ones change
    /// nothing.
    pub fn cropped(mut self, width: usize, height: usize) -> Stitched {
        let (w, h) = (width.min(self.width), height.min(self.height));
        if (w, h) == (self.width, self.height) {
            return self;
        }
        fn cut<T: Copy>(map: &mut Vec<T>, from_w: usize, (w, h): (usize, usize)) {
            let kept: Vec<T> = map
                .chunks_exact(from_w.max(1))
                .take(h)
                .flat_map(|row| &row[..w])
                .copied()
                .collect();
            *map = kept;
        }
        let half_from = self.width / 2;
        let half = (w / 2, h / 2);
        cut(&mut self.depth_ref, self.width, (w, h));
        cut(&mut self.confidence, half_from, half);
        for m in self.depth.iter_mut().chain(self.range.iter_mut()) {
            cut(m, half_from, half);
        }
        cut(&mut self.coverage, half_from, half);
        // Cores reaching into the padding end at the image's edge.
        self.cores = self
            .cores
            .iter()
            .filter(|c| c.x0 < half.0 && c.y0 < half.1)
            .map(|c| Rect {
                w: c.w.min(half.0 - c.x0),
                h: c.h.min(half.1 - c.y0),
                ..*c
            })
            .collect();
        self.width = w;
        self.height = h;
        self
    }

    /// Marks the pixels whose D_ref is not positive (the network's candidates are not clamped,
    /// so where it cannot resolve a pixel it can regress through zero) as invalid: depth 0,
    /// the value GT depth maps use for "no depth", and confidence 0 on the half-resolution
    /// pixel that holds them. Counts them in [`RunReport::invalid_pixels`].
    pub fn mark_invalid(&mut self) {
        let (w, hw) = (self.width, self.width / 2);
        let mut count = 0;
        for (i, d) in self.depth_ref.iter_mut().enumerate() {
            if *d > 0.0 {
                continue;
            }
            *d = 0.0;
            count += 1;
            let (x, y) = (i % w.max(1), i / w.max(1));
            if let Some(c) = self.confidence.get_mut((y / 2) * hw + x / 2) {
                if x / 2 < hw {
                    *c = 0.0;
                }
            }
        }
        self.report.invalid_pixels = count;
    }

    /// Maps of a `width x height` image, all NaN, or `Usage` if the machine cannot hold them.
    fn empty(width: usize, height: usize) -> Result<Self> {
        let n = (width / 2) * (height / 2);
        let map = |len: usize| filled_vec(len, f32::NAN, "the stitched depth maps");
        Ok(Stitched {
            width,
            height,
            depth_ref: map(width * height)?,
            confidence: map(n)?,
            depth: [map(n)?, map(n)?, map(n)?],
            range: [map(n)?, map(n)?, map(n)?],
            coverage: filled_vec(n, 0, "the coverage count")?,
            cores: Vec::new(),
            report: RunReport {
                tiles: 0,
                tiles_split: 0,
                arena_bytes: 0,
                threads: 1,
                wall_s: 0.0,
                invalid_pixels: 0,
            },
        })
    }

    /// Records one tile's core and counts its coverage.
    fn note_core(&mut self, core: &Rect) {
        self.cores.push(*core);
        let gw = self.width / 2;
        for y in 0..core.h {
            let dst = (core.y0 + y) * gw + core.x0;
            for c in &mut self.coverage[dst..dst + core.w] {
                *c = c.saturating_add(1);
            }
        }
    }

    /// The whole-image maps as one [`TileOutputs`] (the shape the blend band writes).
    fn outputs(&mut self) -> TileOutputs<'_> {
        let [d1, d2, d3] = &mut self.depth;
        let [r1, r2, r3] = &mut self.range;
        TileOutputs {
            depth_ref: &mut self.depth_ref,
            confidence: &mut self.confidence,
            depth: [d1, d2, d3],
            range: [r1, r2, r3],
        }
    }
}

/// Where finished tiles wait to enter the blend in core order: every tile not yet blended,
/// keyed by its core's `(y0, x0)` (cores are disjoint, so keys are unique), with its outputs
/// once it has run. A tile enters the blend when every tile before it has.
struct Stitcher<'m> {
    band: BlendBand<'m>,
    waiting: BTreeMap<(usize, usize), Option<(TileSpec, TileBuffers)>>,
    out: Stitched,
}

impl Stitcher<'_> {
    fn key(tile: &TileSpec) -> (usize, usize) {
        (tile.core.y0, tile.core.x0)
    }

    /// `tile` has run into `buffers`: blend it and every tile it was holding back.
    fn finished(&mut self, tile: TileSpec, buffers: TileBuffers) -> Result<()> {
        self.waiting.insert(Self::key(&tile), Some((tile, buffers)));
        while let Some(mut entry) = self.waiting.first_entry() {
            let Some((tile, mut buffers)) = entry.get_mut().take() else {
                break;
            };
            entry.remove();
            self.band.add(&tile, &buffers.outputs(&tile.output))?;
            self.out.note_core(&tile.core);
        }
        Ok(())
    }

    /// `tile` was split into `parts`: they take its place in the order.
    fn split(&mut self, tile: &TileSpec, parts: &[TileSpec]) {
        self.waiting.remove(&Self::key(tile));
        for p in parts {
            self.waiting.insert(Self::key(p), None);
        }
    }
}

/// One tile's output buffers, grown to its output rectangle by [`TileBuffers::outputs`].
#[derive(Debug, Default)]
pub struct TileBuffers {
    /// D_ref, `4 n` for `n` output pixels.
    pub depth_ref: Vec<f32>,
    /// Stage-3 confidence, `n`.
    pub confidence: Vec<f32>,
    /// Stage depths, `n` each.
    pub depth: [Vec<f32>; STAGES],
    /// Stage ranges, `n` each.
    pub range: [Vec<f32>; STAGES],
}

impl TileBuffers {
    /// The buffers sized for `rect` (half-resolution pixels), as [`run_tile`] writes them.
    pub fn outputs(&mut self, rect: &Rect) -> TileOutputs<'_> {
        let n = rect.w * rect.h;
        self.depth_ref.resize(4 * n, 0.0);
        self.confidence.resize(n, 0.0);
        for v in self.depth.iter_mut().chain(self.range.iter_mut()) {
            v.resize(n, 0.0);
        }
        let [d1, d2, d3] = &mut self.depth;
        let [r1, r2, r3] = &mut self.range;
        TileOutputs {
            depth_ref: &mut self.depth_ref[..4 * n],
            confidence: &mut self.confidence[..n],
            depth: [&mut d1[..n], &mut d2[..n], &mut d3[..n]],
            range: [&mut r1[..n], &mut r2[..n], &mut r3[..n]],
        }
    }
}

/// The shared work queue: pending tiles, tiles in flight, and whether a worker failed.
struct Queue {
    pending: VecDeque<TileSpec>,
    in_flight: usize,
    failed: bool,
}

struct WorkQueue {
    state: Mutex<Queue>,
    wake: Condvar,
}

impl WorkQueue {
    fn lock(&self) -> MutexGuard<'_, Queue> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The next tile, waiting while others are in flight (they may requeue splits); `None`
    /// when all work is done or a worker failed.
    fn next(&self) -> Option<TileSpec> {
        let mut q = self.lock();
        loop {
            if q.failed {
                return None;
            }
            if let Some(t) = q.pending.pop_front() {
                q.in_flight += 1;
                return Some(t);
            }
            if q.in_flight == 0 {
                return None;
            }
            q = self.wake.wait(q).unwrap_or_else(PoisonError::into_inner);
        }
    }

    fn finish(&self, requeue: Vec<TileSpec>) {
        let mut q = self.lock();
        q.pending.extend(requeue);
        q.in_flight = q.in_flight.saturating_sub(1);
        self.wake.notify_all();
    }

    fn fail(&self) {
        self.lock().failed = true;
        self.wake.notify_all();
    }
}

/// The halves of `core` along whichever axes are at least `2 MIN_CORE` long (4 parts when
/// both are, 2 along the long axis when one is), or `None` when neither is.
pub fn split_core(core: &Rect) -> Option<Vec<Rect>> {
    let split = |start: usize, len: usize| -> Vec<(usize, usize)> {
        if len >= 2 * MIN_CORE {
            let a = len / 2;
            vec![(start, a), (start + a, len - a)]
        } else {
            vec![(start, len)]
        }
    };
    let (xs, ys) = (split(core.x0, core.w), split(core.y0, core.h));
    let (xs, ys) = if xs.len() == 2 && ys.len() == 2 {
        (xs, ys)
    } else if xs.len() == 2 && core.w >= core.h {
        (xs, vec![(core.y0, core.h)])
    } else if ys.len() == 2 {
        (vec![(core.x0, core.w)], ys)
    } else if xs.len() == 2 {
        (xs, vec![(core.y0, core.h)])
    } else {
        return None;
    };
    Some(
        ys.iter()
            .flat_map(|&(y0, h)| xs.iter().map(move |&(x0, w)| Rect { x0, y0, w, h }))
            .collect(),
    )
}

/// Runs the network over `scene` as `config` says, with `threads` workers (at least 1),
/// calling `progress(done, total)` after each tile (`total` grows when tiles split).
///
/// # Errors
/// `Usage` for a core below [`MIN_CORE`]; `Kernel` for a scene, tile configuration or network
/// error; `TileTooSmall` when a core of
/// [`MIN_CORE`] pixels still exceeds the source budget; `Format` if the coverage check fails
/// (a driver bug).
pub fn run_scene(
    weights: &NetworkWeights<'_>,
    scene: &Scene<'_>,
    config: &TileConfig,
    threads: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Stitched> {
    run_scene_in(
        &mut RunMemory::default(),
        weights,
        scene,
        config,
        threads,
        progress,
    )
}

/// The arenas a run keeps from one view to the next, so only its first view allocates them
/// and touches their pages (at 768 x 384 the whole-image arena is about 100 MiB, filled with
/// zeros on allocation): later views of the same size reuse them as their last tile left
/// them. The kernel's results do not depend on what an arena holds beforehand (its tests run
/// it on garbage-filled arenas), so a reused arena gives the bits of a fresh one.
#[derive(Debug, Default)]
pub struct RunMemory {
    /// The `--whole-image` arena.
    whole: Option<AlignedBytes>,
    /// One arena per tile worker.
    workers: Vec<Option<AlignedBytes>>,
}

impl RunMemory {
    /// The bytes held now (0 before the first view).
    pub fn bytes(&self) -> usize {
        let held = |b: &Option<AlignedBytes>| b.as_ref().map_or(0, |b| b.storage.len());
        held(&self.whole) + self.workers.iter().map(held).sum::<usize>()
    }

    /// `count` worker arenas of `len` bytes each, reusing the ones held.
    fn workers(&mut self, count: usize, len: usize) -> Result<Vec<&mut AlignedBytes>> {
        if self.workers.len() < count {
            self.workers.resize_with(count, || None);
        }
        self.workers
            .iter_mut()
            .take(count)
            .map(|slot| AlignedBytes::reuse_or_zeroed(slot, len, "a worker's arena"))
            .collect()
    }
}

/// [`run_scene`] with the arenas of `memory`, which keeps them for the next call (a run over
/// many views passes the same one to each).
///
/// # Errors
/// As [`run_scene`].
pub fn run_scene_in(
    memory: &mut RunMemory,
    weights: &NetworkWeights<'_>,
    scene: &Scene<'_>,
    config: &TileConfig,
    threads: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Stitched> {
    let started = Instant::now();
    scene.validate()?;
    // The volume format is part of the configuration the plans are made for.
    let mut weights = *weights;
    weights.model.config = weights.model.config.with_volumes(config.volumes.format());
    let weights = &weights;
    let mut out = if config.whole_image {
        run_whole(memory, weights, scene, progress)?
    } else {
        run_tiled(memory, weights, scene, config, threads.max(1), progress)?
    };
    if let Some(bad) = out.coverage.iter().position(|&c| c != 1) {
        let gw = scene.width / 2;
        return Err(SimError::format(
            "<tile driver>",
            format!(
                "half-res pixel ({}, {}) written {} times, not once",
                bad % gw,
                bad / gw,
                out.coverage[bad]
            ),
        ));
    }
    out.report.wall_s = started.elapsed().as_secs_f64();
    Ok(out)
}

/// Bytes in a MiB.
const MIB: f64 = 1024.0 * 1024.0;

/// The largest arena `--whole-image` allocates (4 GiB) unless [`MAX_ARENA_ENV`] says
/// otherwise: the whole-image arena grows with the image (163 MiB at 768 x 384, about 39 GB at
/// 8192 x 8192), the tiled one does not.
pub const DEFAULT_MAX_ARENA_BYTES: usize = 4 << 30;

/// The environment variable that sets another [`DEFAULT_MAX_ARENA_BYTES`].
pub const MAX_ARENA_ENV: &str = "ADR_MVS_MAX_ARENA_BYTES";

/// The whole-image arena limit in force.
pub fn max_arena_bytes() -> usize {
    crate::dataset::limit_from_env(MAX_ARENA_ENV, DEFAULT_MAX_ARENA_BYTES)
}

/// One [`forward`] on the whole image, in an arena of exactly [`forward_plan`]'s size.
///
/// # Errors
/// `Usage` if that arena is above [`max_arena_bytes`] (naming the size and pointing at
/// tiling) or cannot be allocated; the kernel's errors.
fn run_whole(
    memory: &mut RunMemory,
    weights: &NetworkWeights<'_>,
    scene: &Scene<'_>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Stitched> {
    let (h, w, v) = (scene.height, scene.width, scene.views);
    let plan = forward_plan(&weights.model.config, h, w, v);
    let limit = max_arena_bytes();
    if plan.bytes() > limit {
        return Err(SimError::Usage(format!(
            "--whole-image needs a {:.1} MiB arena for a {w}x{h} image with {v} views, above \
             the limit of {:.1} MiB ({MAX_ARENA_ENV}); without --whole-image the image is \
             tiled in a fixed arena of a few tens of MiB whatever its size",
            plan.bytes() as f64 / MIB,
            limit as f64 / MIB
        )));
    }
    let mem =
        AlignedBytes::reuse_or_zeroed(&mut memory.whole, plan.bytes(), "the whole-image arena")?;
    let mut arena = Arena::new(mem.bytes_mut());
    let len = 3 * h * w;
    let images: Vec<ViewImage<'_>> = scene
        .images
        .chunks_exact(len)
        .map(|pixels| ViewImage {
            pixels,
            height: h,
            width: w,
        })
        .collect();
    let job = ForwardJob {
        images: &images,
        cameras: scene.cameras,
        range: scene.range,
        interval: scene.interval,
        mono_depth: scene.mono_depth,
        mono_range: scene.mono_range,
        mono_normal: scene.mono_normal,
        stats: scene.stats,
    };
    let mut out = Stitched::empty(w, h)?;
    {
        let [d1, d2, d3] = &mut out.depth;
        let [r1, r2, r3] = &mut out.range;
        let mut fo = ForwardOutputs {
            depth_ref: &mut out.depth_ref,
            confidence: &mut out.confidence,
            depth: [d1, d2, d3],
            range: [r1, r2, r3],
        };
        forward(weights, &job, &mut arena, &mut fo)?;
    }
    out.coverage.fill(1);
    out.report = RunReport {
        tiles: 1,
        tiles_split: 0,
        arena_bytes: plan.bytes(),
        threads: 1,
        wall_s: 0.0,
        invalid_pixels: 0,
    };
    progress(1, 1);
    Ok(out)
}

fn run_tiled(
    memory: &mut RunMemory,
    weights: &NetworkWeights<'_>,
    scene: &Scene<'_>,
    config: &TileConfig,
    threads: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Stitched> {
    if config.core < MIN_CORE {
        return Err(SimError::Usage(format!(
            "tile core {} is below the minimum {MIN_CORE} half-res pixels",
            config.core
        )));
    }
    let (w, h) = (scene.width, scene.height);
    let (gw, gh) = (w / 2, h / 2);
    let limits = config.limits_for(w, h);
    limits.validate()?;
    let shared = config.features == Features::Shared;
    let plan = if shared {
        tile_plan_on_features(&weights.model.config, &limits, scene.views)
    } else {
        tile_plan(&weights.model.config, &limits, scene.views)
    };
    let arena_bytes = plan.bytes();
    // Every worker's one arena, at the plan's exact size, reused for the feature blocks and
    // then for every tile.
    let mut arenas = memory.workers(threads, arena_bytes)?;
    let store = if shared {
        feature_store(weights, scene, &mut arenas)?
    } else {
        Vec::new()
    };
    let core = config.core;
    let grid = TileGrid::new(w, h, core.min(gw), core.min(gh), config.halo)?
        .with_overlap(config.overlap)?;
    let tiles: VecDeque<TileSpec> = grid.iter().collect();
    // One blend band over the whole grid: tiles finish in any order and splits change the
    // layout, so no row is final before the end.
    let mut band_memory = filled_vec(BlendBand::elems(gw, gh), 0.0, "the blend buffer")?;
    let stitcher = Mutex::new(Stitcher {
        band: BlendBand::new(&mut band_memory, gw, gh, gh)?,
        waiting: tiles.iter().map(|t| (Stitcher::key(t), None)).collect(),
        out: Stitched::empty(w, h)?,
    });
    let queue = WorkQueue {
        state: Mutex::new(Queue {
            pending: tiles,
            in_flight: 0,
            failed: false,
        }),
        wake: Condvar::new(),
    };
    let total = AtomicUsize::new(grid.len());
    let done = AtomicUsize::new(0);
    let splits = AtomicUsize::new(0);
    let first_error: Mutex<Option<SimError>> = Mutex::new(None);
    let fail = |e: SimError| {
        let mut slot = first_error.lock().unwrap_or_else(PoisonError::into_inner);
        slot.get_or_insert(e);
        queue.fail();
    };

    std::thread::scope(|s| {
        for mem in arenas.iter_mut() {
            let (store, queue, stitcher, fail) = (&store, &queue, &stitcher, &fail);
            let (done, total, splits) = (&done, &total, &splits);
            s.spawn(move || {
                while let Some(tile) = queue.next() {
                    let mut arena = Arena::new(mem.bytes_mut());
                    let mut buffers = TileBuffers::default();
                    let mut outputs = buffers.outputs(&tile.output);
                    let ran = if shared {
                        run_tile_on_features(
                            weights,
                            scene,
                            store,
                            &tile,
                            &limits,
                            &mut arena,
                            &mut outputs,
                        )
                    } else {
                        run_tile(weights, scene, &tile, &limits, &mut arena, &mut outputs)
                            .map(|_| ())
                    };
                    match ran {
                        Ok(()) => {
                            let blended = stitcher
                                .lock()
                                .unwrap_or_else(PoisonError::into_inner)
                                .finished(tile, buffers);
                            if let Err(e) = blended {
                                fail(e);
                            }
                            queue.finish(Vec::new());
                            let d = done.fetch_add(1, Ordering::SeqCst) + 1;
                            progress(d, total.load(Ordering::SeqCst));
                        }
                        Err(e @ KernelError::Tile(TileError::FootprintTooLarge { .. })) => {
                            match split_tile(&tile, gw, gh, config) {
                                Some(Ok(parts)) => {
                                    splits.fetch_add(1, Ordering::SeqCst);
                                    total.fetch_add(parts.len() - 1, Ordering::SeqCst);
                                    // Registered before they are queued, so none can finish
                                    // unregistered.
                                    stitcher
                                        .lock()
                                        .unwrap_or_else(PoisonError::into_inner)
                                        .split(&tile, &parts);
                                    queue.finish(parts);
                                }
                                Some(Err(e)) => {
                                    fail(e.into());
                                    queue.finish(Vec::new());
                                }
                                None => {
                                    let c = tile.core;
                                    fail(SimError::TileTooSmall {
                                        core: (c.x0, c.y0, c.w, c.h),
                                        source: Box::new(e),
                                    });
                                    queue.finish(Vec::new());
                                }
                            }
                        }
                        Err(e) => {
                            fail(e.into());
                            queue.finish(Vec::new());
                        }
                    }
                }
            });
        }
    });

    if let Some(e) = first_error
        .into_inner()
        .unwrap_or_else(PoisonError::into_inner)
    {
        return Err(e);
    }
    let Stitcher {
        mut band,
        waiting,
        mut out,
    } = stitcher
        .into_inner()
        .unwrap_or_else(PoisonError::into_inner);
    if !waiting.is_empty() {
        return Err(SimError::format(
            "<tile driver>",
            format!("{} tiles never entered the blend", waiting.len()),
        ));
    }
    band.take_rows(gh, &mut out.outputs())?;
    out.report = RunReport {
        tiles: done.load(Ordering::SeqCst),
        tiles_split: splits.load(Ordering::SeqCst),
        arena_bytes,
        threads,
        wall_s: 0.0,
        invalid_pixels: 0,
    };
    Ok(out)
}

/// Every view's FPN features of `scene` (kernel `feature_store` layout, [`store_len`]
/// floats), computed block by block by one worker per arena in `arenas` (each block's side
/// the largest whose scratch fits the arena), each block placed as it finishes.
///
/// # Errors
/// `Usage` if the arenas are too small for even the smallest block or the store cannot be
/// allocated; the kernel's errors.
pub fn feature_store<A: BorrowMut<AlignedBytes> + Send>(
    weights: &NetworkWeights<'_>,
    scene: &Scene<'_>,
    arenas: &mut [A],
) -> Result<Vec<f32>> {
    let config = &weights.model.config;
    let (w, h, views) = (scene.width, scene.height, scene.views);
    let budget = arenas
        .iter()
        .map(|a| a.borrow().bytes().len())
        .min()
        .unwrap_or(0);
    let side = block_side_for(config, budget, w.max(h));
    if side == 0 {
        return Err(SimError::Usage(format!(
            "an arena of {budget} bytes holds no FPN feature block"
        )));
    }
    let blocks: Vec<(usize, Rect)> = (0..views)
        .flat_map(|v| feature_blocks(w, h, side).map(move |b| (v, b)))
        .collect();
    let store = Mutex::new(filled_vec(
        store_len(config, views, h, w),
        0.0,
        "the feature store",
    )?);
    let next = AtomicUsize::new(0);
    let first_error: Mutex<Option<KernelError>> = Mutex::new(None);
    std::thread::scope(|s| {
        for mem in arenas.iter_mut() {
            let (blocks, next, store, first_error) = (&blocks, &next, &store, &first_error);
            s.spawn(move || {
                let mut features = Vec::new();
                while let Some((view, block)) = blocks.get(next.fetch_add(1, Ordering::SeqCst)) {
                    features.resize(block_len(config, block.h, block.w), 0.0);
                    let mut arena = Arena::new(mem.borrow_mut().bytes_mut());
                    let placed =
                        compute_block(weights, scene, *view, block, &mut arena, &mut features)
                            .and_then(|()| {
                                let mut store =
                                    store.lock().unwrap_or_else(PoisonError::into_inner);
                                place_block(
                                    config,
                                    &mut store,
                                    (views, h, w),
                                    *view,
                                    block,
                                    &features,
                                )
                            });
                    if let Err(e) = placed {
                        first_error
                            .lock()
                            .unwrap_or_else(PoisonError::into_inner)
                            .get_or_insert(e);
                        next.store(blocks.len(), Ordering::SeqCst);
                        return;
                    }
                }
            });
        }
    });
    if let Some(e) = first_error
        .into_inner()
        .unwrap_or_else(PoisonError::into_inner)
    {
        return Err(e.into());
    }
    Ok(store.into_inner().unwrap_or_else(PoisonError::into_inner))
}

/// The tiles of `tile`'s core split ([`split_core`]) with `config`'s halo and overlap, or
/// `None` when it cannot be split (the run driver's, and `quantize check`'s per-layer pass's,
/// answer to `FootprintTooLarge`).
pub fn split_tile(
    tile: &TileSpec,
    gw: usize,
    gh: usize,
    config: &TileConfig,
) -> Option<std::result::Result<Vec<TileSpec>, KernelError>> {
    let parts = split_core(&tile.core)?;
    Some(
        parts
            .into_iter()
            .map(|core| TileSpec::with_overlap(core, gw, gh, config.halo, config.overlap))
            .collect(),
    )
}

/// The default worker count: every available core.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::Stitched;

    #[test]
    fn non_positive_depths_become_invalid_with_zero_confidence() {
        let mut s = Stitched::empty(4, 4).unwrap();
        s.depth_ref = vec![
            5.0, -1.0, 5.0, 5.0, //
            5.0, 5.0, 5.0, 0.0, //
            5.0, 5.0, 5.0, 5.0, //
            5.0, 5.0, 5.0, 5.0,
        ];
        s.confidence = vec![0.9; 4];
        s.mark_invalid();
        assert_eq!(s.report.invalid_pixels, 2);
        assert_eq!(s.depth_ref[1], 0.0);
        assert_eq!(s.depth_ref[7], 0.0);
        assert!(s.depth_ref.iter().all(|&d| d >= 0.0));
        // (1, 0) is in half-res pixel (0, 0); (3, 1) in (1, 0); the bottom row is untouched.
        assert_eq!(s.confidence, vec![0.0, 0.0, 0.9, 0.9]);
    }
}
