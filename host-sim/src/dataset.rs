//! WHU / LuoJia dataset layout: reading and writing images, cameras, depth, priors, view lists.
//!
//! The layout (docs/formats.md, "Dataset format" has the full description):
//!
//! ```text
//! <root>/index.txt                          set names, one per line (optional: else the
//!                                           sub-folders of Images/, sorted)
//! <root>/pair.txt                           view selection, WHU convention (optional: else
//!                                           every view is a reference, nearest views first)
//! <root>/Images/<set>/<view>/<name>.png     RGB8 image
//! <root>/Cams/<set>/<view>/<name>.txt       WHU camera text (camera.rs)
//! <root>/Depths/<set>/<view>/<name>.png     GT depth, 16-bit gray, metres * 64, 0 = invalid
//! <root>/MonoDepths/<set>/<view>/<name>.pfm mono depth prior, relative inverse-depth-like (ours)
//! <root>/MonoNormals/<set>/<view>/<name>.png mono normal prior, 16-bit RGB, (n+1)/2 (ours)
//! ```
//!
//! WHU-MVS names sets by area (`index.txt`) and views `0..4` (`pair.txt`); LuoJia-MVS uses
//! `{train,test}/{Images,Cams,Depths}/<strip>_<view>/<cam>/000000.png`, which is the same
//! layout with `<root>` = `train/` or `test/` and no `index.txt`/`pair.txt`.

use crate::camera::{read_whu_camera, whu_to_host, HostCamera, WhuCamera};
use crate::error::{Result, SimError};
use std::fs;
use std::io::{BufRead, BufReader, BufWriter, Cursor, Read, Seek, Write};
use std::path::{Path, PathBuf};

/// GT depth PNG scale: stored value = metres * 64 (1/64 m steps), 0 = invalid.
pub const DEPTH_PNG_SCALE: f64 = 64.0;

/// Folder names under the dataset root.
pub const IMAGES_DIR: &str = "Images";
/// Camera text folder.
pub const CAMS_DIR: &str = "Cams";
/// GT depth folder.
pub const DEPTHS_DIR: &str = "Depths";
/// Mono depth prior folder (ours).
pub const MONO_DEPTHS_DIR: &str = "MonoDepths";
/// Mono normal prior folder (ours).
pub const MONO_NORMALS_DIR: &str = "MonoNormals";

/// Builds the file paths of one dataset root (see the module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WhuLayout {
    /// The dataset root (the folder holding `Images/`, `Cams/`, ...).
    pub root: PathBuf,
}

impl WhuLayout {
    /// A layout rooted at `root`.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        WhuLayout { root: root.into() }
    }

    fn file(&self, dir: &str, set: &str, view: usize, name: &str, ext: &str) -> PathBuf {
        self.root
            .join(dir)
            .join(set)
            .join(view.to_string())
            .join(format!("{name}.{ext}"))
    }

    /// `Images/<set>/<view>/<name>.png`.
    pub fn image(&self, set: &str, view: usize, name: &str) -> PathBuf {
        self.file(IMAGES_DIR, set, view, name, "png")
    }
    /// `Cams/<set>/<view>/<name>.txt`.
    pub fn cam(&self, set: &str, view: usize, name: &str) -> PathBuf {
        self.file(CAMS_DIR, set, view, name, "txt")
    }
    /// `Depths/<set>/<view>/<name>.png`.
    pub fn depth(&self, set: &str, view: usize, name: &str) -> PathBuf {
        self.file(DEPTHS_DIR, set, view, name, "png")
    }
    /// `MonoDepths/<set>/<view>/<name>.pfm`.
    pub fn mono_depth(&self, set: &str, view: usize, name: &str) -> PathBuf {
        self.file(MONO_DEPTHS_DIR, set, view, name, "pfm")
    }
    /// `MonoNormals/<set>/<view>/<name>.png`.
    pub fn mono_normal(&self, set: &str, view: usize, name: &str) -> PathBuf {
        self.file(MONO_NORMALS_DIR, set, view, name, "png")
    }
    /// `index.txt`.
    pub fn index_file(&self) -> PathBuf {
        self.root.join("index.txt")
    }
    /// `pair.txt`.
    pub fn pair_file(&self) -> PathBuf {
        self.root.join("pair.txt")
    }
}

/// An 8-bit RGB image, row-major, interleaved `r g b`, top row first.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `3 * width * height` bytes.
    pub data: Vec<u8>,
}

/// A single-channel f32 map, row-major, top row first: GT depth in metres (0 = invalid), or
/// the mono depth prior (relative, inverse-depth-like, larger = nearer).
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `width * height` values.
    pub data: Vec<f32>,
}

/// A unit-normal map in the OpenCV camera frame (x right, y down, z forward), camera-facing
/// (`n . ray < 0`), row-major, top row first. Decoded as `n = 2 v - 1` and not re-normalised,
/// as GoMVS decodes its normal files (docs/design-notes.md N5).
#[derive(Debug, Clone, PartialEq)]
pub struct NormalMap {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `width * height` normals.
    pub data: Vec<[f32; 3]>,
}

/// One view of the dataset: where its files are and its camera.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewRecord {
    /// Set (area / strip) name: the folder under `Images/`.
    pub set: String,
    /// View (camera) index: the folder under the set.
    pub view: usize,
    /// File stem, e.g. `000000`.
    pub name: String,
    /// RGB image path.
    pub image: PathBuf,
    /// Camera text path.
    pub cam: PathBuf,
    /// GT depth path, if the file exists.
    pub depth: Option<PathBuf>,
    /// Mono depth prior path, if the file exists.
    pub mono_depth: Option<PathBuf>,
    /// Mono normal prior path, if the file exists.
    pub mono_normal: Option<PathBuf>,
    /// The camera as the file stores it.
    pub whu: WhuCamera,
    /// The kernel-side camera ([`whu_to_host`]).
    pub camera: HostCamera,
    /// Predefined minimum depth (metres) from the camera file.
    pub d_min: f64,
    /// Predefined maximum depth (metres) from the camera file.
    pub d_max: f64,
    /// Depth interval (metres) from the camera file.
    pub interval: f64,
    /// Image columns (from the PNG header).
    pub width: usize,
    /// Image rows (from the PNG header).
    pub height: usize,
}

/// One MVS sample: a reference view and its source views, best first.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// The view whose depth is estimated.
    pub reference: ViewRecord,
    /// The source views, in view-selection order.
    pub sources: Vec<ViewRecord>,
}

/// One entry of a view-selection list: a reference view and its source views, best first.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ViewPairs {
    /// Reference view index.
    pub reference: usize,
    /// Source view indices, best first.
    pub sources: Vec<usize>,
}

/// A dataset opened for reading: every sample with its parsed cameras.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Paths of the root.
    pub layout: WhuLayout,
    /// Samples in order: set (index order), pair entry, file name.
    pub samples: Vec<Sample>,
    /// Samples left out because a view's camera or image header could not be read (only
    /// [`Dataset::open_lenient`] leaves any; [`Dataset::open`] fails instead).
    pub unreadable: Vec<UnreadableSample>,
}

/// A sample [`Dataset::open_lenient`] left out, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnreadableSample {
    /// The reference view, `set/view/name`.
    pub view: String,
    /// The error, as printed.
    pub error: String,
}

impl Dataset {
    /// Opens the dataset at `root` with `n_views` views per sample (reference included;
    /// 1 gives reference-only samples, e.g. for mono baselines).
    ///
    /// Sets come from `index.txt` or else the sorted sub-folders of `Images/`; view selection
    /// from `pair.txt` or else [`default_pairs`] over the set's numeric view folders. A sample is
    /// made for every set, pair entry and `*.png` in the reference's image folder. Every camera
    /// is parsed and converted, every image header read. Errors name the file: missing folders
    /// or files, empty folders, garbled cameras or pair lists, too few source views.
    pub fn open(root: &Path, n_views: usize) -> Result<Dataset> {
        Self::open_with(root, n_views, false)
    }

    /// [`Dataset::open`], except that a sample one of whose views' camera or image header
    /// cannot be read is left out and listed in [`Dataset::unreadable`] instead of failing
    /// the whole dataset (what `adr-mvs run` uses, so one bad file costs one view). Errors in
    /// the dataset's structure (folders, `index.txt`, `pair.txt`) still fail it.
    pub fn open_lenient(root: &Path, n_views: usize) -> Result<Dataset> {
        Self::open_with(root, n_views, true)
    }

    fn open_with(root: &Path, n_views: usize, lenient: bool) -> Result<Dataset> {
        if n_views == 0 {
            return Err(SimError::Usage(
                "a sample needs at least 1 view (the reference)".into(),
            ));
        }
        let layout = WhuLayout::new(root);
        let images_dir = root.join(IMAGES_DIR);
        if !is_dir_followed(&images_dir)? {
            let hint = if root.join("test").is_dir() || root.join("train").is_dir() {
                " (for LuoJia-MVS point at its train/ or test/ folder)"
            } else {
                ""
            };
            return Err(SimError::missing(
                &images_dir,
                format!("the Images folder of a WHU-layout dataset{hint}"),
            ));
        }
        let sets = if layout.index_file().is_file() {
            read_index_file(&layout.index_file())?
        } else {
            sorted_subdirs(&images_dir)?
        };
        if sets.is_empty() {
            return Err(SimError::missing(&images_dir, "at least one set folder"));
        }
        let pair_file = layout.pair_file();
        let global_pairs = if pair_file.is_file() {
            Some(read_pair_file(&pair_file)?)
        } else {
            None
        };
        let mut samples = Vec::new();
        let mut unreadable = Vec::new();
        for set in &sets {
            let set_dir = images_dir.join(set);
            let pairs = match &global_pairs {
                Some(p) => p.clone(),
                None => {
                    let views: Vec<usize> = sorted_subdirs(&set_dir)?
                        .iter()
                        .filter_map(|s| s.parse().ok())
                        .collect();
                    if views.is_empty() {
                        return Err(SimError::missing(&set_dir, "numeric view folders"));
                    }
                    default_pairs(&views)
                }
            };
            for entry in &pairs {
                if entry.sources.len() + 1 < n_views {
                    return Err(SimError::format(
                        if global_pairs.is_some() {
                            &pair_file
                        } else {
                            &set_dir
                        },
                        format!(
                            "reference view {} has {} source views, {n_views}-view samples need {}",
                            entry.reference,
                            entry.sources.len(),
                            n_views - 1
                        ),
                    ));
                }
                let ref_dir = set_dir.join(entry.reference.to_string());
                let names = png_stems(&ref_dir)?;
                for name in &names {
                    let sample = load_view_record(&layout, set, entry.reference, name).and_then(
                        |reference| {
                            let sources = entry.sources[..n_views - 1]
                                .iter()
                                .map(|&v| load_view_record(&layout, set, v, name))
                                .collect::<Result<Vec<_>>>()?;
                            Ok(Sample { reference, sources })
                        },
                    );
                    match sample {
                        Ok(s) => samples.push(s),
                        Err(e) if lenient => unreadable.push(UnreadableSample {
                            view: format!("{set}/{}/{name}", entry.reference),
                            error: e.to_string(),
                        }),
                        Err(e) => return Err(e),
                    }
                }
            }
        }
        Ok(Dataset {
            layout,
            samples,
            unreadable,
        })
    }
}

/// Every view a reference, the others as sources ordered by index distance (then lower index).
/// For views along a strip this is nearest-neighbour-first, WHU's convention.
pub fn default_pairs(views: &[usize]) -> Vec<ViewPairs> {
    views
        .iter()
        .map(|&r| {
            let mut sources: Vec<usize> = views.iter().copied().filter(|&v| v != r).collect();
            sources.sort_by_key(|&v| (v.abs_diff(r), v));
            ViewPairs {
                reference: r,
                sources,
            }
        })
        .collect()
}

/// Reads one view's camera and image header and finds its optional files.
pub fn load_view_record(
    layout: &WhuLayout,
    set: &str,
    view: usize,
    name: &str,
) -> Result<ViewRecord> {
    let image = layout.image(set, view, name);
    let cam = layout.cam(set, view, name);
    if !exists_followed(&image)? {
        return Err(SimError::missing(&image, "the view's image"));
    }
    if !exists_followed(&cam)? {
        return Err(SimError::missing(&cam, "the view's camera file"));
    }
    let whu = read_whu_camera(&cam)?;
    let camera = whu_to_host(&whu, &cam)?;
    let (width, height) = png_size(&image)?;
    // Optional files: absent is fine, a link that cannot be followed is an error.
    let existing =
        |p: PathBuf| -> Result<Option<PathBuf>> { Ok(exists_followed(&p)?.then_some(p)) };
    Ok(ViewRecord {
        set: set.to_string(),
        view,
        name: name.to_string(),
        depth: existing(layout.depth(set, view, name))?,
        mono_depth: existing(layout.mono_depth(set, view, name))?,
        mono_normal: existing(layout.mono_normal(set, view, name))?,
        image,
        cam,
        d_min: whu.d_min,
        d_max: whu.d_max,
        interval: whu.interval,
        whu,
        camera,
        width,
        height,
    })
}

impl ViewRecord {
    /// Loads the RGB image ([`load_image`]).
    pub fn load_image(&self) -> Result<RgbImage> {
        let img = load_image(&self.image)?;
        self.check_size(&self.image, img.width, img.height)?;
        Ok(img)
    }

    /// Loads the GT depth in metres ([`load_depth_png`]); it must match the image size.
    pub fn load_depth(&self) -> Result<DepthMap> {
        let path = self.depth.as_ref().ok_or_else(|| {
            SimError::missing(
                self.layout().depth(&self.set, self.view, &self.name),
                "the view's GT depth",
            )
        })?;
        let d = load_depth_png(path)?;
        self.check_size(path, d.width, d.height)?;
        Ok(d)
    }

    /// Loads the mono depth prior ([`load_mono_depth`]); it must match the image size.
    pub fn load_mono_depth(&self) -> Result<DepthMap> {
        let path = self.mono_depth.as_ref().ok_or_else(|| {
            SimError::missing(
                self.layout().mono_depth(&self.set, self.view, &self.name),
                "the view's mono depth prior",
            )
        })?;
        let d = load_mono_depth(path)?;
        self.check_size(path, d.width, d.height)?;
        Ok(d)
    }

    /// Loads the mono normal prior ([`load_normal_png`]); it must match the image size.
    pub fn load_mono_normal(&self) -> Result<NormalMap> {
        let path = self.mono_normal.as_ref().ok_or_else(|| {
            SimError::missing(
                self.layout().mono_normal(&self.set, self.view, &self.name),
                "the view's mono normal prior",
            )
        })?;
        let n = load_normal_png(path)?;
        self.check_size(path, n.width, n.height)?;
        Ok(n)
    }

    /// The layout this record's image belongs to (`Images/<set>/<view>/<name>.png` four levels
    /// below the root).
    fn layout(&self) -> WhuLayout {
        WhuLayout::new(self.image.ancestors().nth(4).unwrap_or(Path::new("")))
    }

    fn check_size(&self, path: &Path, width: usize, height: usize) -> Result<()> {
        if (width, height) != (self.width, self.height) {
            return Err(SimError::format(
                path,
                format!(
                    "size {width}x{height} does not match the image {}x{} ({})",
                    self.width,
                    self.height,
                    self.image.display()
                ),
            ));
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Bounded reads

/// The largest text file read (a camera, `index.txt`, `pair.txt`, a tile grid), 2^24 bytes
/// (16 MiB; a camera is about 300 bytes, a pair list of 10^5 views about 6 MB) unless
/// [`MAX_TEXT_BYTES_ENV`] says otherwise. Files are read through this bound, so a huge file
/// or an endless one (`/dev/zero`, a pipe) is an error, not memory until the process aborts.
pub const DEFAULT_MAX_TEXT_BYTES: usize = 1 << 24;

/// The environment variable that sets another [`DEFAULT_MAX_TEXT_BYTES`].
pub const MAX_TEXT_BYTES_ENV: &str = "ADR_MVS_MAX_TEXT_BYTES";

/// Reads at most `limit` bytes of `path` (`what` it holds, for the message): `Format` naming
/// the file, `what`, the limit and `env` (the variable that raises it) if there is more, `Io`
/// if it cannot be read. A regular file's length is checked before anything is read; other
/// files (devices, pipes) are read up to one byte past the limit. The buffer is reserved
/// fallibly, so a size the machine cannot provide is an error too.
pub fn read_bounded(path: &Path, limit: usize, env: &str, what: &str) -> Result<Vec<u8>> {
    let too_big = |size: String| {
        SimError::format(
            path,
            format!(
                "{what} of {size} bytes is above the limit of {limit} bytes (set {env} to raise it)"
            ),
        )
    };
    let file = fs::File::open(path).map_err(|e| SimError::io(path, e))?;
    let meta = file.metadata().map_err(|e| SimError::io(path, e))?;
    let mut hint = limit;
    if meta.is_file() {
        let len = usize::try_from(meta.len()).unwrap_or(usize::MAX);
        if len > limit {
            return Err(too_big(len.to_string()));
        }
        hint = len;
    }
    let mut buf = Vec::new();
    buf.try_reserve_exact(hint.saturating_add(1)).map_err(|_| {
        SimError::format(path, format!("cannot allocate {hint} bytes to read {what}"))
    })?;
    let cap = u64::try_from(limit).unwrap_or(u64::MAX).saturating_add(1);
    file.take(cap)
        .read_to_end(&mut buf)
        .map_err(|e| SimError::io(path, e))?;
    if buf.len() > limit {
        return Err(too_big(format!("more than {limit}")));
    }
    Ok(buf)
}

/// A text file through [`read_bounded`] with [`DEFAULT_MAX_TEXT_BYTES`] (or
/// [`MAX_TEXT_BYTES_ENV`]); `Format` if it is not UTF-8.
pub fn read_text(path: &Path, what: &str) -> Result<String> {
    let limit = limit_from_env(MAX_TEXT_BYTES_ENV, DEFAULT_MAX_TEXT_BYTES);
    let bytes = read_bounded(path, limit, MAX_TEXT_BYTES_ENV, what)?;
    String::from_utf8(bytes)
        .map_err(|e| SimError::format(path, format!("{what} must be UTF-8 text: {e}")))
}

// ---------------------------------------------------------------------------------------------
// Text files

/// Reads `index.txt`: whitespace-separated set names ([`parse_index_file`]).
pub fn read_index_file(path: &Path) -> Result<Vec<String>> {
    let text = read_text(path, "an index file")?;
    parse_index_file(&text, path)
}

/// Parses the text of `index.txt` (`path` names it in errors).
pub fn parse_index_file(text: &str, path: &Path) -> Result<Vec<String>> {
    let sets: Vec<String> = text.split_whitespace().map(str::to_string).collect();
    if sets.is_empty() {
        return Err(SimError::parse(path, 0, "index file names no set"));
    }
    Ok(sets)
}

/// Writes `index.txt`, one set name per line.
pub fn write_index_file(path: &Path, sets: &[String]) -> Result<()> {
    let mut text = sets.join("\n");
    text.push('\n');
    write_bytes(path, text.as_bytes())
}

/// Parses a WHU `pair.txt`: the number of entries `N`, then per entry the reference view, the
/// number of sources `k` and `k` source views (best first). Whitespace-separated; errors carry
/// the line of the offending word. A reference listed among its own sources is an error: the
/// network would match the image with itself and find every depth equally good.
pub fn parse_pair_file(text: &str, path: &Path) -> Result<Vec<ViewPairs>> {
    let mut words = text
        .lines()
        .enumerate()
        .flat_map(|(i, line)| line.split_whitespace().map(move |w| (i + 1, w)));
    let mut last_line = 0;
    let mut next_at = |what: &str| -> Result<(usize, usize)> {
        let (line, w) = words.next().ok_or_else(|| {
            SimError::parse(path, last_line, format!("pair file ends before {what}"))
        })?;
        last_line = line;
        let v = w.parse::<usize>().map_err(|_| {
            SimError::parse(
                path,
                line,
                format!("{what}: {w:?} is not a view index/count"),
            )
        })?;
        Ok((line, v))
    };
    let (_, n) = next_at("the number of entries")?;
    if n == 0 {
        return Err(SimError::parse(path, 1, "pair file has 0 entries"));
    }
    let mut entries = Vec::with_capacity(n.min(1024));
    for _ in 0..n {
        let (_, reference) = next_at("a reference view")?;
        let (_, k) = next_at("a source count")?;
        let mut sources = Vec::with_capacity(k.min(64));
        for _ in 0..k {
            let (line, v) = next_at("a source view")?;
            if v == reference {
                return Err(SimError::parse(
                    path,
                    line,
                    format!("view {reference} is listed among its own sources"),
                ));
            }
            sources.push(v);
        }
        entries.push(ViewPairs { reference, sources });
    }
    Ok(entries)
}

/// Reads a WHU `pair.txt` ([`parse_pair_file`]).
pub fn read_pair_file(path: &Path) -> Result<Vec<ViewPairs>> {
    let text = read_text(path, "a pair file")?;
    parse_pair_file(&text, path)
}

/// Formats a WHU `pair.txt` ([`parse_pair_file`] reads it back).
pub fn format_pair_file(entries: &[ViewPairs]) -> String {
    let mut s = format!("{}\n", entries.len());
    for e in entries {
        s.push_str(&format!("{}\n{}", e.reference, e.sources.len()));
        for v in &e.sources {
            s.push_str(&format!(" {v}"));
        }
        s.push('\n');
    }
    s
}

// ---------------------------------------------------------------------------------------------
// PNG

/// The most pixels an image or map file may claim (`2^26`, 8192 x 8192) unless
/// [`MAX_PIXELS_ENV`] says otherwise: a header is checked against it before any buffer is
/// allocated, so a small file claiming a huge size is an error, not an abort.
pub const DEFAULT_MAX_PIXELS: usize = 1 << 26;

/// The environment variable that raises (or lowers) [`DEFAULT_MAX_PIXELS`], e.g.
/// `ADR_MVS_MAX_PIXELS=200000000`.
pub const MAX_PIXELS_ENV: &str = "ADR_MVS_MAX_PIXELS";

/// The pixel limit in force ([`DEFAULT_MAX_PIXELS`], or [`MAX_PIXELS_ENV`] when it holds a
/// positive number).
pub fn max_pixels() -> usize {
    limit_from_env(MAX_PIXELS_ENV, DEFAULT_MAX_PIXELS)
}

/// A size limit: the positive number in environment variable `var`, else `default`.
pub fn limit_from_env(var: &str, default: usize) -> usize {
    std::env::var(var)
        .ok()
        .and_then(|v| v.trim().parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or(default)
}

/// `Format` naming `path` if a `width x height` header is above [`max_pixels`].
pub(crate) fn check_pixels(path: &Path, width: usize, height: usize) -> Result<()> {
    let limit = max_pixels();
    match width.checked_mul(height) {
        Some(n) if n <= limit => Ok(()),
        n => Err(SimError::format(
            path,
            format!(
                "header claims {width}x{height} = {} pixels, above the limit of {limit} \
                 (set {MAX_PIXELS_ENV} to raise it)",
                n.map_or_else(|| "too many".to_string(), |n| n.to_string())
            ),
        )),
    }
}

fn open_png(path: &Path) -> Result<png::Reader<BufReader<fs::File>>> {
    let file = fs::File::open(path).map_err(|e| SimError::io(path, e))?;
    png_reader(BufReader::new(file), path)
}

/// What the `png` decoder may allocate for itself besides the pixels and one row: the
/// ancillary chunks it keeps (`eXIf`, `PLTE`, ...), 2^24 bytes (16 MiB). Text and ICC chunks,
/// which nothing here uses, are skipped unread. The decoded pixels go to a buffer sized from
/// the header once [`max_pixels`] has passed it, so this does not depend on the image size.
pub const PNG_CHUNK_BYTES: usize = 1 << 24;

/// Bytes of the decoder's row buffer for a row `width` pixels wide, at its widest pixel
/// (RGBA, 16 bits a sample: 8 bytes) plus the filter byte.
fn png_row_bytes(width: usize) -> usize {
    width.saturating_mul(8).saturating_add(1)
}

/// `png`'s error as ours, naming `path`; the decoder's limit named as such (the `png`
/// message, "limits are exceeded", says neither which nor how much).
fn png_error(path: &Path, stage: &str, e: png::DecodingError) -> SimError {
    match e {
        png::DecodingError::LimitsExceeded => SimError::format(
            path,
            format!(
                "{stage}: an ancillary chunk needs more than the decoder's budget of \
                 {PNG_CHUNK_BYTES} bytes for chunks"
            ),
        ),
        e => SimError::format(path, format!("{stage}: {e}")),
    }
}

/// A PNG decoder on `source` (named `path` in errors), its header checked against
/// [`max_pixels`] before anything is allocated, and the decoder's own buffers limited to
/// [`PNG_CHUNK_BYTES`] plus one row of this image (`png`'s default, 64 MiB for both, refused
/// a legal image wider than 8 Mi pixels and let a text chunk take 64 MiB).
fn png_reader<R: BufRead + Seek>(source: R, path: &Path) -> Result<png::Reader<R>> {
    let mut decoder = png::Decoder::new_with_limits(
        source,
        png::Limits {
            bytes: PNG_CHUNK_BYTES,
        },
    );
    decoder.set_ignore_text_chunk(true);
    decoder.set_ignore_iccp_chunk(true);
    let info = decoder
        .read_header_info()
        .map_err(|e| png_error(path, "not a readable PNG", e))?;
    let width = info.width as usize;
    check_pixels(path, width, info.height as usize)?;
    decoder.set_limits(png::Limits {
        bytes: PNG_CHUNK_BYTES.saturating_add(png_row_bytes(width)),
    });
    decoder
        .read_info()
        .map_err(|e| png_error(path, "not a readable PNG", e))
}

/// The `(width, height)` of a PNG file, from its header (checked against [`max_pixels`]).
pub fn png_size(path: &Path) -> Result<(usize, usize)> {
    let reader = open_png(path)?;
    let info = reader.info();
    Ok((info.width as usize, info.height as usize))
}

/// A decoded PNG: width, height, colour type and the pixel bytes.
type PngPixels = (usize, usize, png::ColorType, Vec<u8>);

/// Decodes the PNG file at `path` and checks its colour type and bit depth.
fn read_png(
    path: &Path,
    want: &[(png::ColorType, png::BitDepth)],
    what: &str,
) -> Result<PngPixels> {
    decode_png(open_png(path)?, path, want, what)
}

/// [`read_png`] on a PNG in memory (named `path` in errors).
fn read_png_bytes(
    bytes: &[u8],
    path: &Path,
    want: &[(png::ColorType, png::BitDepth)],
    what: &str,
) -> Result<PngPixels> {
    decode_png(png_reader(Cursor::new(bytes), path)?, path, want, what)
}

fn decode_png<R: BufRead + Seek>(
    mut reader: png::Reader<R>,
    path: &Path,
    want: &[(png::ColorType, png::BitDepth)],
    what: &str,
) -> Result<PngPixels> {
    let info = reader.info();
    let (w, h, ct, bd) = (
        info.width as usize,
        info.height as usize,
        info.color_type,
        info.bit_depth,
    );
    if !want.contains(&(ct, bd)) {
        return Err(SimError::format(
            path,
            format!("{what} must be {want:?}, found {ct:?} {bd:?}"),
        ));
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| SimError::format(path, "PNG too large"))?;
    // Within the pixel limit, but the machine may still not have it: an error, not an abort.
    let mut buf = Vec::new();
    buf.try_reserve_exact(size).map_err(|_| {
        SimError::format(
            path,
            format!("cannot allocate {size} bytes to decode the PNG"),
        )
    })?;
    buf.resize(size, 0);
    let out = reader
        .next_frame(&mut buf)
        .map_err(|e| png_error(path, "corrupt PNG data", e))?;
    buf.truncate(out.buffer_size());
    if w == 0 || h == 0 {
        return Err(SimError::format(path, "PNG has zero size"));
    }
    Ok((w, h, ct, buf))
}

/// The PNG types an image may have.
const IMAGE_PNG: [(png::ColorType, png::BitDepth); 2] = [
    (png::ColorType::Rgb, png::BitDepth::Eight),
    (png::ColorType::Rgba, png::BitDepth::Eight),
];
/// The PNG type of a GT depth map.
const DEPTH_PNG: [(png::ColorType, png::BitDepth); 1] =
    [(png::ColorType::Grayscale, png::BitDepth::Sixteen)];
/// The PNG type of a mono normal map.
const NORMAL_PNG: [(png::ColorType, png::BitDepth); 1] =
    [(png::ColorType::Rgb, png::BitDepth::Sixteen)];

/// Loads an 8-bit RGB (or RGBA, alpha dropped) PNG.
pub fn load_image(path: &Path) -> Result<RgbImage> {
    image_from(read_png(path, &IMAGE_PNG, "an image")?)
}

/// [`load_image`] on a PNG in memory (`path` names it in errors).
pub fn decode_image(bytes: &[u8], path: &Path) -> Result<RgbImage> {
    image_from(read_png_bytes(bytes, path, &IMAGE_PNG, "an image")?)
}

fn image_from((width, height, ct, buf): PngPixels) -> Result<RgbImage> {
    let data = if ct == png::ColorType::Rgba {
        buf.chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect()
    } else {
        buf
    };
    Ok(RgbImage {
        width,
        height,
        data,
    })
}

/// Loads a GT depth PNG: 16-bit gray, metres = value / 64, 0 stays 0 (invalid).
pub fn load_depth_png(path: &Path) -> Result<DepthMap> {
    depth_from(read_png(path, &DEPTH_PNG, "a depth PNG")?)
}

/// [`load_depth_png`] on a PNG in memory (`path` names it in errors).
pub fn decode_depth_png(bytes: &[u8], path: &Path) -> Result<DepthMap> {
    depth_from(read_png_bytes(bytes, path, &DEPTH_PNG, "a depth PNG")?)
}

fn depth_from((width, height, _, buf): PngPixels) -> Result<DepthMap> {
    let data = buf
        .chunks_exact(2)
        .map(|b| (f64::from(u16::from_be_bytes([b[0], b[1]])) / DEPTH_PNG_SCALE) as f32)
        .collect();
    Ok(DepthMap {
        width,
        height,
        data,
    })
}

/// Loads a mono normal PNG: 16-bit RGB storing `(n + 1) / 2`; decoded `n = 2 v - 1`.
pub fn load_normal_png(path: &Path) -> Result<NormalMap> {
    normal_from(read_png(path, &NORMAL_PNG, "a normal PNG")?)
}

/// [`load_normal_png`] on a PNG in memory (`path` names it in errors).
pub fn decode_normal_png(bytes: &[u8], path: &Path) -> Result<NormalMap> {
    normal_from(read_png_bytes(bytes, path, &NORMAL_PNG, "a normal PNG")?)
}

fn normal_from((width, height, _, buf): PngPixels) -> Result<NormalMap> {
    let data = buf
        .chunks_exact(6)
        .map(|b| {
            let c = |i: usize| {
                let v = f32::from(u16::from_be_bytes([b[2 * i], b[2 * i + 1]])) / 65535.0;
                2.0 * v - 1.0
            };
            [c(0), c(1), c(2)]
        })
        .collect();
    Ok(NormalMap {
        width,
        height,
        data,
    })
}

fn write_png(
    path: &Path,
    width: usize,
    height: usize,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<()> {
    let (w, h) = match (u32::try_from(width), u32::try_from(height)) {
        (Ok(w), Ok(h)) if w > 0 && h > 0 => (w, h),
        _ => {
            return Err(SimError::format(
                path,
                format!("cannot write a {width}x{height} PNG"),
            ))
        }
    };
    if let Some(parent) = path.parent() {
        fs::create_dir_all(parent).map_err(|e| SimError::io(parent, e))?;
    }
    let file = fs::File::create(path).map_err(|e| SimError::io(path, e))?;
    let mut enc = png::Encoder::new(BufWriter::new(file), w, h);
    enc.set_color(color);
    enc.set_depth(depth);
    enc.set_compression(png::Compression::Fast);
    let png_err = |e: png::EncodingError| SimError::format(path, format!("PNG encoding: {e}"));
    let mut writer = enc.write_header().map_err(png_err)?;
    writer.write_image_data(data).map_err(png_err)?;
    writer.finish().map_err(png_err)
}

/// Writes an 8-bit RGB PNG.
pub fn write_image_png(path: &Path, img: &RgbImage) -> Result<()> {
    if img.data.len() != 3 * img.width * img.height {
        return Err(SimError::format(path, "image data does not match its size"));
    }
    write_png(
        path,
        img.width,
        img.height,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &img.data,
    )
}

/// Quantises metres to the depth PNG code: `round(d * 64)`, 0 for invalid (non-finite or
/// `<= 0`), saturated at 65535 (1023.98 m).
pub fn depth_to_code(d: f32) -> u16 {
    if !(d.is_finite() && d > 0.0) {
        return 0;
    }
    (f64::from(d) * DEPTH_PNG_SCALE).round().clamp(1.0, 65535.0) as u16
}

/// Writes a GT depth PNG (16-bit gray, [`depth_to_code`]).
pub fn write_depth_png(path: &Path, depth: &DepthMap) -> Result<()> {
    if depth.data.len() != depth.width * depth.height {
        return Err(SimError::format(path, "depth data does not match its size"));
    }
    let bytes: Vec<u8> = depth
        .data
        .iter()
        .flat_map(|&d| depth_to_code(d).to_be_bytes())
        .collect();
    write_png(
        path,
        depth.width,
        depth.height,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &bytes,
    )
}

/// Writes a normal PNG (16-bit RGB storing `(n + 1) / 2`, clamped to [0, 1]).
pub fn write_normal_png(path: &Path, normals: &NormalMap) -> Result<()> {
    if normals.data.len() != normals.width * normals.height {
        return Err(SimError::format(
            path,
            "normal data does not match its size",
        ));
    }
    let bytes: Vec<u8> = normals
        .data
        .iter()
        .flat_map(|n| {
            n.map(|c| {
                let v = ((f64::from(c) + 1.0) * 0.5).clamp(0.0, 1.0);
                ((v * 65535.0).round() as u16).to_be_bytes()
            })
        })
        .flatten()
        .collect();
    write_png(
        path,
        normals.width,
        normals.height,
        png::ColorType::Rgb,
        png::BitDepth::Sixteen,
        &bytes,
    )
}

// ---------------------------------------------------------------------------------------------
// PFM (mono depth prior), through the one PFM codec in `crate::pfm`.

/// Loads a one-channel PFM (`Pf`, either endianness), top row first.
pub fn load_mono_depth(path: &Path) -> Result<DepthMap> {
    crate::pfm::read(path)
}

/// Writes a one-channel little-endian PFM, creating parent folders.
pub fn write_mono_depth(path: &Path, map: &DepthMap) -> Result<()> {
    let bytes = crate::pfm::encode(map).map_err(|e| SimError::format(path, e.to_string()))?;
    write_bytes(path, &bytes)
}

// ---------------------------------------------------------------------------------------------
// Folders

/// Creates `out` and writes (then removes) a probe file in it, so an output folder that
/// cannot be written is reported before any view is computed.
///
/// # Errors
/// `Io` naming the folder or the probe.
pub fn check_writable(out: &Path) -> Result<()> {
    fs::create_dir_all(out).map_err(|e| SimError::io(out, e))?;
    let probe = out.join(".adr-mvs-write-check");
    fs::write(&probe, b"").map_err(|e| SimError::io(&probe, e))?;
    fs::remove_file(&probe).map_err(|e| SimError::io(&probe, e))
}

/// Writes `bytes` to `path`, creating parent folders.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(parent) = path.parent() {
        fs::create_dir_all(parent).map_err(|e| SimError::io(parent, e))?;
    }
    let mut f = fs::File::create(path).map_err(|e| SimError::io(path, e))?;
    f.write_all(bytes).map_err(|e| SimError::io(path, e))
}

fn sorted_subdirs(dir: &Path) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for entry in fs::read_dir(dir).map_err(|e| SimError::io(dir, e))? {
        let entry = entry.map_err(|e| SimError::io(dir, e))?;
        let path = entry.path();
        if is_dir_followed(&path)? {
            out.push(utf8_name(path.file_name().unwrap_or_default(), &path)?.to_string());
        }
    }
    out.sort_by_key(|a| natural_key(a));
    Ok(out)
}

/// Sorts numeric names numerically ("2" before "10"), others after them by text.
fn natural_key(s: &str) -> (u8, u64, String) {
    match s.parse::<u64>() {
        Ok(v) => (0, v, String::new()),
        Err(_) => (1, 0, s.to_string()),
    }
}

/// What `path` is, following links; `None` if nothing is there. A link that cannot be
/// followed (a loop, a missing target) is an error naming it, not a file or folder that
/// silently is not there.
fn metadata_followed(path: &Path) -> Result<Option<fs::Metadata>> {
    match fs::metadata(path) {
        Ok(m) => Ok(Some(m)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound && !path.is_symlink() => Ok(None),
        Err(e) => Err(SimError::io(path, e)),
    }
}

/// Whether `path` exists (a folder counts, and is refused where it is read as a file).
fn exists_followed(path: &Path) -> Result<bool> {
    Ok(metadata_followed(path)?.is_some())
}

/// Whether `path` is a folder.
fn is_dir_followed(path: &Path) -> Result<bool> {
    Ok(metadata_followed(path)?.is_some_and(|m| m.is_dir()))
}

/// `name` (a component of `path`) as text: the layout's names are joined into other paths,
/// so a name that is not UTF-8 would later look for a different (missing) file.
fn utf8_name<'n>(name: &'n std::ffi::OsStr, path: &Path) -> Result<&'n str> {
    name.to_str().ok_or_else(|| {
        SimError::format(
            path,
            format!(
                "the name {} is not valid UTF-8; rename it",
                name.to_string_lossy()
            ),
        )
    })
}

fn png_stems(dir: &Path) -> Result<Vec<String>> {
    if !is_dir_followed(dir)? {
        return Err(SimError::missing(dir, "the reference view's image folder"));
    }
    let mut out = Vec::new();
    for entry in fs::read_dir(dir).map_err(|e| SimError::io(dir, e))? {
        let entry = entry.map_err(|e| SimError::io(dir, e))?;
        let p = entry.path();
        if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")) {
            out.push(utf8_name(p.file_stem().unwrap_or_default(), &p)?.to_string());
        }
    }
    if out.is_empty() {
        return Err(SimError::missing(dir, "at least one .png image"));
    }
    out.sort();
    Ok(out)
}
