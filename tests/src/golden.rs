//! Reading the PyTorch twin's golden vectors (`tests/golden/`, see its README) for the
//! kernel-against-twin suites: files, tensors, cameras, the seeded weights as a kernel blob,
//! and the error figures every comparison reports.

use crate::AlignedBuf;
use adr_mvs_kernel::blob::ModelConfig;
use adr_mvs_kernel::geometry::{Camera, DepthRange, Mat3, Mat3d, Vec3d};
use adr_mvs_kernel::net::forward::{ForwardJob, ForwardOutputs, ViewImage};
use adr_mvs_kernel::net::fpn::ImageStats;
use adr_mvs_kernel::net::stages::{MonoKind, MonoRange};
use adr_mvs_kernel::net::tile::{Rect, TileSpec};
use adr_mvs_kernel::net::tiled::{Scene, TileOutputs};
use adr_mvs_kernel::ops::nca::NcaLevel;
use adr_mvs_kernel::weights::DType;
use adr_mvs_quantize::{write_blob, TensorSpec};
use safetensors::{Dtype, SafeTensors};
use std::path::PathBuf;

/// The golden folder, `tests/golden/`.
pub fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("golden")
}

/// One golden safetensors file, in memory.
pub struct GoldenFile {
    what: String,
    bytes: Vec<u8>,
}

/// One weight tensor as (name, shape, values).
pub type Spec = (String, Vec<usize>, Vec<f32>);

impl GoldenFile {
    /// Load `tests/golden/<file>`.
    pub fn load(file: &str) -> Self {
        let path = golden_dir().join(file);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        GoldenFile {
            what: file.to_string(),
            bytes,
        }
    }

    /// The file's name inside `tests/golden/`.
    pub fn name(&self) -> &str {
        &self.what
    }

    /// The parsed file.
    pub fn tensors(&self) -> SafeTensors<'_> {
        SafeTensors::deserialize(&self.bytes).expect("golden file parses")
    }

    /// An f32 tensor's values and shape.
    pub fn f32(&self, name: &str) -> (Vec<f32>, Vec<usize>) {
        let st = self.tensors();
        let t = st
            .tensor(name)
            .unwrap_or_else(|e| panic!("{}: {name}: {e}", self.what));
        assert_eq!(t.dtype(), Dtype::F32, "{}: {name} dtype", self.what);
        let v = t
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        (v, t.shape().to_vec())
    }

    /// An f32 tensor's values.
    pub fn v(&self, name: &str) -> Vec<f32> {
        self.f32(name).0
    }

    /// The first value of an f32 tensor.
    pub fn scalar(&self, name: &str) -> f32 {
        self.v(name)[0]
    }

    /// An f64 tensor's values.
    pub fn f64(&self, name: &str) -> Vec<f64> {
        let st = self.tensors();
        let t = st
            .tensor(name)
            .unwrap_or_else(|e| panic!("{}: {name}: {e}", self.what));
        assert_eq!(t.dtype(), Dtype::F64, "{}: {name} dtype", self.what);
        t.data()
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
            .collect()
    }

    /// The model configuration in a weights file's metadata (`python -m adrmvs.export`
    /// writes `architecture`, `feature_channels`, ... as strings).
    pub fn model_config(&self) -> ModelConfig {
        let (_, md) = SafeTensors::read_metadata(&self.bytes).expect("golden file parses");
        let md = md.metadata().clone().unwrap_or_default();
        let field = |k: &str| -> usize {
            md.get(k)
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| panic!("{}: metadata {k}", self.what))
        };
        let config = ModelConfig {
            architecture: match field("architecture") {
                0 => adr_mvs_kernel::blob::Architecture::Paper,
                _ => adr_mvs_kernel::blob::Architecture::Edge,
            },
            feature_channels: field("feature_channels"),
            drp_channels: field("drp_channels"),
            unet_base_channels: field("unet_base_channels"),
            candidates: [
                field("candidates0"),
                field("candidates1"),
                field("candidates2"),
            ],
            ndr_channels: field("ndr_channels"),
            volumes: adr_mvs_kernel::ops::volume::VolumeFormat::F32,
        };
        config.validate().expect("metadata config is valid");
        config
    }

    /// Half-resolution `(h, w)` from the features `(V, F, h, w)`.
    pub fn half_dims(&self) -> (usize, usize) {
        let (_, s) = self.f32("features");
        (s[2], s[3])
    }

    /// View `view`'s camera at half resolution (K scaled corner-aligned by 0.5, as the twin).
    pub fn half_camera(&self, view: usize) -> Camera {
        let k = self.v("input.intrinsics");
        let t = self.f64("input.extrinsics");
        let k: Mat3 = std::array::from_fn(|r| std::array::from_fn(|c| k[view * 9 + r * 3 + c]));
        let t = &t[view * 16..view * 16 + 16];
        let rot: Mat3d = std::array::from_fn(|r| std::array::from_fn(|c| t[r * 4 + c]));
        let trans: Vec3d = std::array::from_fn(|r| t[r * 4 + 3]);
        Camera::from_matrices(&k, rot, trans)
            .and_then(|c| c.scaled(0.5))
            .unwrap()
    }
}

/// Every tensor of the weights file `file`, sorted by name.
pub fn weight_specs(file: &str) -> Vec<Spec> {
    let st = GoldenFile::load(file);
    let mut names: Vec<String> = st
        .tensors()
        .names()
        .into_iter()
        .map(str::to_string)
        .collect();
    names.sort();
    names
        .into_iter()
        .map(|n| {
            let (v, s) = st.f32(&n);
            (n, s, v)
        })
        .collect()
}

/// A kernel blob of `specs` under `config`: layer weights in `weight_dtype`, biases and
/// layer-norm parameters in `bias_dtype`.
pub fn make_blob(
    config: &ModelConfig,
    specs: &[Spec],
    weight_dtype: DType,
    bias_dtype: DType,
) -> AlignedBuf {
    let tensors: Vec<TensorSpec<'_>> = specs
        .iter()
        .map(|(n, s, v)| {
            let dtype = if n.ends_with(".bias") || n.contains(".norm.") {
                bias_dtype
            } else {
                weight_dtype
            };
            TensorSpec::new(n, s, v, dtype)
        })
        .collect();
    AlignedBuf::new(&write_blob(config, &tensors).unwrap())
}

/// (relative L2 error, max abs error) of `got` against `want`; infinite if either holds a
/// non-finite value.
pub fn errors(got: &[f32], want: &[f32]) -> (f64, f64) {
    assert_eq!(got.len(), want.len());
    let (mut num, mut den, mut max_abs) = (0.0f64, 0.0f64, 0.0f64);
    for (&g, &w) in got.iter().zip(want) {
        if !(g.is_finite() && w.is_finite()) {
            return (f64::INFINITY, f64::INFINITY);
        }
        let e = f64::from(g) - f64::from(w);
        num += e * e;
        den += f64::from(w) * f64::from(w);
        max_abs = max_abs.max(e.abs());
    }
    ((num / den.max(1e-300)).sqrt(), max_abs)
}

/// The tolerances of every kernel-against-twin comparison, stated once here
/// (`tests/golden/README.md` tables them with the figures behind them).
pub mod tol {
    /// Relative L2 error of every compared tensor (features, ranges, costs, logits, ...).
    pub const REL_L2: f64 = 1e-4;
    /// Max abs error, in metres, of every depth-like tensor (prior depth, stage depths and
    /// candidates, D_ref) besides [`REL_L2`]: relative L2 on ~578 m depths alone would
    /// allow 5.8 cm RMS.
    pub const DEPTH_M: f64 = 1e-3;
    /// Relative L2 of a stage's confidence (a sum of four probabilities around the argmax):
    /// with peaked probabilities it moves more than the logits it comes from (seeded set:
    /// up to 2.1e-4).
    pub const CONFIDENCE_REL_L2: f64 = 5e-4;
    /// Max abs error of a stage's confidence, a probability (seeded set: up to 6.4e-4).
    pub const CONFIDENCE_ABS: f64 = 2e-3;
    /// Relative L2 where both sides evaluate the same f32 formula (candidates, homographies).
    pub const SAME_FORMULA_REL_L2: f64 = 1e-6;
}

/// The golden name of stage `k`'s current depth (the prior for stage 1).
pub fn d_cur_name(k: usize) -> String {
    if k == 1 {
        "prior.depth".to_string()
    } else {
        format!("stage{}.depth", k - 1)
    }
}

/// The same D_cur as the network carries it, minus d_min (the offset its candidates and NCA
/// levels are built from; the absolute tensor is that plus d_min, rounded).
pub fn d_cur_offset_name(k: usize) -> String {
    format!("{}_offset", d_cur_name(k))
}

/// The twin's level-0 U-Net geometry of stage `k` (1-based) with `d` candidates, rebuilt from a
/// golden file as the network builds it: start `D'_cur - R` (an offset from d_min), step
/// `2 R / (D - 1)` in f32, the half-resolution prior normal, the reference view's features and
/// K at half resolution.
pub struct StageLevel0 {
    /// Hypothesis start `(h, w)`, offsets from `d_min`.
    pub start: Vec<f32>,
    /// Hypothesis step `(h, w)`.
    pub step: Vec<f32>,
    /// Unit prior normals `(3, h, w)`.
    pub normal: Vec<f32>,
    /// Reference features `(F, h, w)`.
    pub feat: Vec<f32>,
    /// `fx, fy, cx, cy` at half resolution.
    pub k: [f32; 4],
    /// The depth the starts are offsets from.
    pub d_min: f32,
}

impl StageLevel0 {
    /// Reads stage `k`'s level 0 (`d` candidates) from `golden`.
    pub fn from_golden(golden: &GoldenFile, k: usize, d: usize) -> Self {
        let (feats, fs) = golden.f32("features");
        let plane = fs[1] * fs[2] * fs[3];
        let kk = golden.v("input.intrinsics");
        let d_cur = golden.v(&d_cur_offset_name(k));
        let range = golden.v(&format!("stage{k}.range"));
        Self {
            start: d_cur.iter().zip(&range).map(|(a, r)| a - r).collect(),
            step: range.iter().map(|r| 2.0 * r / (d - 1) as f32).collect(),
            normal: golden.v("prior.normal"),
            feat: feats[..plane].to_vec(),
            k: [kk[0] * 0.5, kk[4] * 0.5, kk[2] * 0.5, kk[5] * 0.5],
            d_min: golden.scalar("input.d_min"),
        }
    }

    /// As the NCA layer's level.
    pub fn view(&self) -> NcaLevel<'_> {
        NcaLevel {
            start: &self.start,
            step: &self.step,
            normal: &self.normal,
            feat: &self.feat,
            fx: self.k[0],
            fy: self.k[1],
            cx: self.k[2],
            cy: self.k[3],
            depth_base: self.d_min,
        }
    }
}

/// The seeded `paper` weights of the golden sets (`paper-seed0.safetensors`) as an f32 blob.
pub fn paper_f32_blob() -> AlignedBuf {
    make_blob(
        &ModelConfig::PAPER,
        &weight_specs("paper-seed0.safetensors"),
        DType::F32,
        DType::F32,
    )
}

/// Owned inputs of one golden case for `forward`.
pub struct Job {
    /// RGB images `(V, 3, H, W)`.
    pub images: Vec<f32>,
    /// Number of views `V`.
    pub views: usize,
    /// Image height `H`.
    pub hh: usize,
    /// Image width `W`.
    pub ww: usize,
    /// Full-resolution cameras.
    pub cameras: Vec<Camera>,
    /// The depth range.
    pub range: DepthRange,
    /// The depth interval.
    pub interval: f32,
    /// Mono depth `(H, W)`.
    pub mono: Vec<f32>,
    /// Its range and kind.
    pub mono_range: MonoRange,
    /// Mono normals `(3, H, W)`.
    pub normal: Vec<f32>,
    /// Whole-image statistics per view.
    pub stats: Vec<ImageStats>,
}

impl Job {
    /// One tile whose core is the case's whole half-resolution grid, with no halo.
    pub fn whole_grid_tile(&self) -> TileSpec {
        let (gw, gh) = (self.ww / 2, self.hh / 2);
        let core = Rect {
            x0: 0,
            y0: 0,
            w: gw,
            h: gh,
        };
        TileSpec::new(core, gw, gh, 0).unwrap()
    }

    /// The inputs of a golden case.
    pub fn from_golden(g: &GoldenFile) -> Self {
        let (images, is) = g.f32("input.images");
        let (views, hh, ww) = (is[0], is[2], is[3]);
        let stats = images
            .chunks_exact(3 * hh * ww)
            .map(|img| ImageStats::of(img, hh, ww).unwrap())
            .collect();
        let k = g.v("input.intrinsics");
        let t = g.f64("input.extrinsics");
        let cameras = (0..views)
            .map(|view| {
                let k: Mat3 =
                    std::array::from_fn(|r| std::array::from_fn(|c| k[view * 9 + r * 3 + c]));
                let t = &t[view * 16..view * 16 + 16];
                let rot: Mat3d = std::array::from_fn(|r| std::array::from_fn(|c| t[r * 4 + c]));
                let trans: Vec3d = std::array::from_fn(|r| t[r * 4 + 3]);
                Camera::from_matrices(&k, rot, trans).unwrap()
            })
            .collect();
        let mr = g.v("input.mono_range");
        Job {
            images,
            views,
            hh,
            ww,
            cameras,
            range: DepthRange::new(g.scalar("input.d_min"), g.scalar("input.d_max")).unwrap(),
            interval: g.scalar("input.interval"),
            mono: g.v("input.mono_depth"),
            mono_range: MonoRange {
                r_min: mr[0],
                r_max: mr[1],
                kind: MonoKind::Inverse,
            },
            normal: g.v("input.mono_normal"),
            stats,
        }
    }

    /// Every view as a [`ViewImage`].
    pub fn view_images(&self) -> Vec<ViewImage<'_>> {
        // `views` views of `3 hh ww` each; an edited job may leave the last one short.
        let len = 3 * self.hh * self.ww;
        (0..self.views)
            .map(|v| ViewImage {
                pixels: &self.images
                    [(v * len).min(self.images.len())..((v + 1) * len).min(self.images.len())],
                height: self.hh,
                width: self.ww,
            })
            .collect()
    }

    /// The job over `images` (from [`Job::view_images`]).
    pub fn job<'a>(&'a self, images: &'a [ViewImage<'a>]) -> ForwardJob<'a> {
        ForwardJob {
            images,
            cameras: &self.cameras,
            range: self.range,
            interval: self.interval,
            mono_depth: &self.mono,
            mono_range: self.mono_range,
            mono_normal: &self.normal,
            stats: &self.stats,
        }
    }

    /// The whole job as a tiled [`Scene`].
    pub fn scene(&self) -> Scene<'_> {
        Scene {
            images: &self.images,
            views: self.views,
            height: self.hh,
            width: self.ww,
            cameras: &self.cameras,
            range: self.range,
            interval: self.interval,
            mono_depth: &self.mono,
            mono_range: self.mono_range,
            mono_normal: &self.normal,
            stats: &self.stats,
        }
    }
}

/// Owned outputs of `forward` (or of `run_tile`, sized to the tile's output rectangle).
pub struct Outs {
    /// D_ref `(H, W)`.
    pub d_ref: Vec<f32>,
    /// Stage-3 confidence `(H/2, W/2)`.
    pub conf: Vec<f32>,
    /// Stage depths.
    pub depth: Vec<Vec<f32>>,
    /// Stage ranges.
    pub range: Vec<Vec<f32>>,
}

impl Outs {
    /// NaN-filled outputs for an `hh x ww` image.
    pub fn new(hh: usize, ww: usize) -> Self {
        let n = hh * ww / 4;
        Outs {
            d_ref: vec![f32::NAN; hh * ww],
            conf: vec![f32::NAN; n],
            depth: vec![vec![f32::NAN; n]; 3],
            range: vec![vec![f32::NAN; n]; 3],
        }
    }

    /// NaN-filled outputs of one tile with this core (half-resolution pixels).
    pub fn for_core(core: &Rect) -> Self {
        Self::new(2 * core.h, 2 * core.w)
    }

    /// The outputs as [`ForwardOutputs`].
    pub fn view(&mut self) -> ForwardOutputs<'_> {
        let (depth_ref, confidence, depth, range) = self.parts();
        ForwardOutputs {
            depth_ref,
            confidence,
            depth,
            range,
        }
    }

    /// The outputs as [`TileOutputs`].
    pub fn tile_view(&mut self) -> TileOutputs<'_> {
        let (depth_ref, confidence, depth, range) = self.parts();
        TileOutputs {
            depth_ref,
            confidence,
            depth,
            range,
        }
    }

    #[allow(clippy::type_complexity)]
    fn parts(&mut self) -> (&mut [f32], &mut [f32], [&mut [f32]; 3], [&mut [f32]; 3]) {
        let [d1, d2, d3] = &mut self.depth[..] else {
            unreachable!()
        };
        let [r1, r2, r3] = &mut self.range[..] else {
            unreachable!()
        };
        (&mut self.d_ref, &mut self.conf, [d1, d2, d3], [r1, r2, r3])
    }
}

/// Collects every comparison's figures (printed as they come, see `--nocapture`) and fails
/// naming the first tensor over its tolerance: the first layer that diverges.
#[derive(Default)]
pub struct Report {
    first_failure: Option<String>,
    failures: usize,
}

impl Report {
    /// Check `got` against `want` within relative L2 `rel_tol`.
    pub fn check(&mut self, what: impl std::fmt::Display, got: &[f32], want: &[f32], rel_tol: f64) {
        self.check_abs(what, got, want, rel_tol, f64::INFINITY);
    }

    /// Check within relative L2 `rel_tol` and max abs error `abs_tol` (either may be infinite).
    pub fn check_abs(
        &mut self,
        what: impl std::fmt::Display,
        got: &[f32],
        want: &[f32],
        rel_tol: f64,
        abs_tol: f64,
    ) {
        let (rel, abs) = errors(got, want);
        let ok = rel <= rel_tol && abs <= abs_tol;
        let line = format!(
            "{} {what}: rel. L2 {rel:.3e} (tol {rel_tol:.0e}), max abs {abs:.3e} (tol {abs_tol:.0e})",
            if ok { "ok  " } else { "FAIL" }
        );
        println!("{line}");
        if !ok {
            self.failures += 1;
            if self.first_failure.is_none() {
                self.first_failure = Some(line);
            }
        }
    }

    /// Panic naming the first diverging tensor (and how many failed) if any check failed.
    pub fn finish(self) {
        if let Some(f) = self.first_failure {
            panic!("{} checks failed; first diverging: {f}", self.failures);
        }
    }
}

/// The golden sets every golden test must find: the seeded `paper` set and the committed
/// trained model's (`models/edge.safetensors`).
pub const REQUIRED_STEMS: [&str; 2] = [SEEDED_STEM, TRAINED_STEM];
/// The seeded `paper` set (`make_goldens` without `--weights`).
pub const SEEDED_STEM: &str = "paper-seed0";
/// The committed trained model's set.
pub const TRAINED_STEM: &str = "edge";
/// The cases of every set that hold the network's intermediates (`make_goldens.CASES`).
pub const CASES: [&str; 3] = ["whole", "corner", "far"];
/// The case of every set that holds only inputs and outputs, of an image larger than a
/// default tile window (for the tiled-vs-twin checks).
pub const TILES_CASE: &str = "tiles";
/// Every case of every set.
pub const ALL_CASES: [&str; 4] = ["whole", "corner", "far", TILES_CASE];

/// One file of a golden set as `manifest.json` records it.
#[derive(Debug, Clone)]
pub struct ManifestFile {
    /// The case (`whole`, `corner`, `far`) or `weights`.
    pub case: String,
    /// The file's name inside `tests/golden/`.
    pub file: String,
    /// Its recorded sha256, lower-case hex.
    pub sha256: String,
}

/// One golden set of `manifest.json`: its stem (the weights file's), weights and cases.
#[derive(Debug, Clone)]
pub struct ManifestSet {
    /// The stem: weights `<stem>.safetensors`, cases `<stem>-<case>.safetensors`.
    pub stem: String,
    /// The weights file, then every case file.
    pub files: Vec<ManifestFile>,
}

/// Every set of `tests/golden/manifest.json`, sorted by stem. Panics naming the field on a
/// malformed manifest.
pub fn manifest() -> Vec<ManifestSet> {
    let path = golden_dir().join("manifest.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let json: serde_json::Value =
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let sets = json
        .as_object()
        .expect("manifest.json: an object keyed by stem");
    let text_of = |v: &serde_json::Value, what: &str, stem: &str| -> String {
        v.get(what)
            .and_then(serde_json::Value::as_str)
            .unwrap_or_else(|| panic!("manifest.json: {stem}: no string {what}"))
            .to_string()
    };
    let mut out: Vec<ManifestSet> = sets
        .iter()
        .map(|(stem, set)| {
            let mut files = vec![ManifestFile {
                case: "weights".to_string(),
                file: text_of(set, "weights", stem),
                sha256: text_of(set, "weights_sha256", stem),
            }];
            let cases = set
                .get("cases")
                .and_then(serde_json::Value::as_array)
                .unwrap_or_else(|| panic!("manifest.json: {stem}: no cases"));
            files.extend(cases.iter().map(|c| ManifestFile {
                case: text_of(c, "case", stem),
                file: text_of(c, "file", stem),
                sha256: text_of(c, "sha256", stem),
            }));
            ManifestSet {
                stem: stem.clone(),
                files,
            }
        })
        .collect();
    out.sort_by(|a, b| a.stem.cmp(&b.stem));
    out
}

/// The sha256 of `bytes` as lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The stems of every golden set the manifest lists, `first` first. Panics if a required set
/// ([`REQUIRED_STEMS`]) is missing from the manifest or any listed file is missing from
/// `tests/golden` (the hashes are checked by `tests/golden_manifest.rs`), so a golden test
/// never passes on fewer sets than were committed.
pub fn golden_stems(first: &str) -> Vec<String> {
    let sets = manifest();
    for required in REQUIRED_STEMS {
        assert!(
            sets.iter().any(|s| s.stem == required),
            "the golden set {required} is missing from tests/golden/manifest.json"
        );
    }
    for set in &sets {
        for f in &set.files {
            let path = golden_dir().join(&f.file);
            assert!(
                path.is_file(),
                "{}: {} of set {} is missing",
                path.display(),
                f.case,
                set.stem
            );
        }
    }
    let mut stems: Vec<String> = sets.into_iter().map(|s| s.stem).collect();
    stems.sort_by_key(|s| (s != first, s.clone()));
    assert_eq!(
        stems.first().map(String::as_str),
        Some(first),
        "the golden set {first} is missing"
    );
    stems
}

/// Every golden set (`golden_stems`, the seeded `paper-seed0` first) with the blob of its
/// weights at f32 and its configuration.
pub fn golden_sets() -> Vec<(String, ModelConfig, AlignedBuf)> {
    golden_stems("paper-seed0")
        .into_iter()
        .map(|stem| {
            let file = format!("{stem}.safetensors");
            let config = GoldenFile::load(&file).model_config();
            let blob = make_blob(&config, &weight_specs(&file), DType::F32, DType::F32);
            (stem, config, blob)
        })
        .collect()
}

/// The whole-image [`forward`](adr_mvs_kernel::net::forward::forward) of `job` with `w`, in an
/// arena of exactly its plan.
///
/// # Panics
/// On a kernel error (a test helper).
pub fn whole_forward(w: &adr_mvs_kernel::net::NetworkWeights<'_>, job: &Job) -> Outs {
    use adr_mvs_kernel::arena::Arena;
    use adr_mvs_kernel::net::forward::{forward, forward_plan};
    let plan = forward_plan(&w.model.config, job.hh, job.ww, job.views);
    let mut mem = AlignedBuf::new(&vec![0u8; plan.bytes()]);
    let mut arena = Arena::new(mem.bytes_mut());
    let mut outs = Outs::new(job.hh, job.ww);
    #[allow(clippy::unwrap_used)]
    forward(
        w,
        &job.job(&job.view_images()),
        &mut arena,
        &mut outs.view(),
    )
    .unwrap();
    outs
}

/// The largest |a - b| of two equally long slices of finite values.
///
/// # Panics
/// On different lengths or a non-finite value (a test helper).
#[allow(clippy::panic)]
pub fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            assert!(x.is_finite() && y.is_finite(), "non-finite output");
            (x - y).abs()
        })
        .fold(0.0, f32::max)
}

/// `src` `(h, w)` cropped to `rect` (half-res units times `scale`), row-major.
pub fn crop(src: &[f32], w: usize, rect: &Rect, scale: usize) -> Vec<f32> {
    let mut out = Vec::new();
    for y in rect.y0 * scale..(rect.y0 + rect.h) * scale {
        let row = y * w;
        out.extend_from_slice(&src[row + rect.x0 * scale..row + (rect.x0 + rect.w) * scale]);
    }
    out
}
