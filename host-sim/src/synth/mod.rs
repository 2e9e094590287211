//! Synthetic aerial scenes: terrain, buildings, trees, roads, water; true-geometry rendering;
//! priors. Written in the WHU layout by [`write_dataset`] (docs/formats.md, "Dataset format").
//!
//! A scene is a strip of `views` near-nadir cameras at `altitude` (default 550 m) with
//! `f = altitude / gsd` pixels (5500 px for 10 cm), 60-80 % overlap between neighbours, and
//! attitude noise below 2 degrees. Everything is a pure function of (config, scene index):
//! the same seed gives the same bytes.

pub mod noise;
pub mod par;
pub mod priors;
pub mod render;
pub mod scene;

use crate::camera::{whu_to_host, HostCamera, Mat3, WhuCamera};
use crate::dataset::{
    default_pairs, depth_to_code, format_pair_file, write_bytes, write_depth_png, write_image_png,
    write_index_file, write_mono_depth, write_normal_png, DepthMap, NormalMap, RgbImage, ViewPairs,
    WhuLayout, DEPTH_PNG_SCALE,
};
use crate::error::{Result, SimError};
use noise::{mix, Rng};
pub use priors::PriorFaults;
use std::path::Path;

/// The image stem every synthetic view uses (`Images/<set>/<view>/000000.png`).
pub const IMAGE_NAME: &str = "000000";

/// Largest heightfield a scene may use (about 0.3 GB of nodes).
pub const MAX_GRID_NODES: f64 = 40e6;

/// Heightfield node spacing for a ground sampling distance: the GSD, within [0.05, 0.5] m.
pub fn grid_cell(gsd: f64) -> f64 {
    gsd.clamp(0.05, 0.5)
}

/// What to synthesise.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    /// Number of scenes (sets).
    pub scenes: usize,
    /// Views per scene, along one strip.
    pub views: usize,
    /// Master seed: scene `i` uses `mix(seed ^ mix(i))`.
    pub seed: u64,
    /// Image columns.
    pub width: usize,
    /// Image rows.
    pub height: usize,
    /// Ground sampling distance at the datum (m per pixel); `f = altitude / gsd`.
    pub gsd: f64,
    /// Flying height above the datum (m).
    pub altitude: f64,
    /// Fault magnitudes of the simulated priors.
    pub faults: PriorFaults,
}

impl SynthConfig {
    /// The seed of `--preset test`.
    pub const TEST_SEED: u64 = 7542;

    /// `--preset test`: 8 scenes, 3 views, 768x384, 10 cm GSD at 550 m, seed [`Self::TEST_SEED`].
    pub fn test_preset() -> Self {
        SynthConfig {
            scenes: 8,
            views: 3,
            seed: Self::TEST_SEED,
            width: 768,
            height: 384,
            gsd: 0.1,
            altitude: 550.0,
            faults: PriorFaults::default(),
        }
    }

    /// Checks the numbers are usable.
    pub fn validate(&self) -> Result<()> {
        if self.scenes == 0 {
            return Err(SimError::Usage("--scenes must be at least 1".into()));
        }
        if !(2..=16).contains(&self.views) {
            return Err(SimError::Usage(format!(
                "--views must be 2..=16, got {}",
                self.views
            )));
        }
        if !(16..=8192).contains(&self.width) || !(16..=8192).contains(&self.height) {
            return Err(SimError::Usage(format!(
                "image size {}x{} outside 16..=8192",
                self.width, self.height
            )));
        }
        if !(self.gsd > 0.0 && self.gsd <= 10.0) {
            return Err(SimError::Usage(format!(
                "--gsd {} outside (0, 10]",
                self.gsd
            )));
        }
        if !(self.altitude >= 50.0 && self.altitude <= 900.0) {
            return Err(SimError::Usage(format!(
                "altitude {} outside [50, 900] m (depth PNG holds up to 1023 m)",
                self.altitude
            )));
        }
        let nodes = self.grid_nodes_estimate();
        if nodes > MAX_GRID_NODES {
            return Err(SimError::Usage(format!(
                "scene footprint too large: about {nodes:.0} heightfield nodes (limit {MAX_GRID_NODES:.0}); \
                 use a smaller --gsd, size or view count"
            )));
        }
        Ok(())
    }

    /// Upper bound of the heightfield nodes one scene needs (80 % overlap is the widest strip).
    pub fn grid_nodes_estimate(&self) -> f64 {
        let foot_w = self.width as f64 * self.gsd;
        let foot_h = self.height as f64 * self.gsd;
        let margin = 2.0 * (12.0 + 0.03 * foot_w.max(foot_h));
        let cell = grid_cell(self.gsd);
        let along = foot_w * (1.0 + 0.4 * (self.views as f64 - 1.0)) + margin;
        (along / cell + 1.0) * ((foot_h + margin) / cell + 1.0)
    }

    /// The set name of scene `index`.
    pub fn set_name(index: usize) -> String {
        format!("scene{index:03}")
    }
}

/// Prior statistics of one view (Table I's measures).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PriorStats {
    /// Mono depth MAE (m) after min-max scaling to [d_min, d_max] (docs/architecture.md A5).
    pub mono_depth_mae_m: f64,
    /// Mean angular error (degrees) of the mono normal against the GT-depth normal.
    pub normal_mae_deg: f64,
}

/// One synthesised view, as written to disk.
#[derive(Debug, Clone)]
pub struct SynthView {
    /// The camera as written (WHU convention).
    pub whu: WhuCamera,
    /// The kernel-side camera (from [`whu_to_host`]).
    pub camera: HostCamera,
    /// The image.
    pub image: RgbImage,
    /// GT depth (camera z, metres), already quantised to 1/64 m as the PNG stores it.
    pub depth: DepthMap,
    /// Mono depth prior (relative, inverse-depth-like).
    pub mono_depth: DepthMap,
    /// Mono normal prior (OpenCV camera frame, camera-facing), quantised as stored.
    pub mono_normal: NormalMap,
    /// The prior statistics of this view.
    pub stats: PriorStats,
}

/// One synthesised scene.
#[derive(Debug, Clone)]
pub struct SynthScene {
    /// Set name (`scene000`, ...).
    pub name: String,
    /// The views along the strip, west to east.
    pub views: Vec<SynthView>,
    /// Overlap between neighbouring views (fraction of the image width) that was planned.
    pub overlap: f64,
}

impl SynthScene {
    /// Mean prior statistics over the views.
    pub fn mean_stats(&self) -> PriorStats {
        let n = self.views.len().max(1) as f64;
        PriorStats {
            mono_depth_mae_m: self
                .views
                .iter()
                .map(|v| v.stats.mono_depth_mae_m)
                .sum::<f64>()
                / n,
            normal_mae_deg: self
                .views
                .iter()
                .map(|v| v.stats.normal_mae_deg)
                .sum::<f64>()
                / n,
        }
    }
}

/// `Rz(yaw) Ry(pitch) Rx(roll)`.
fn attitude(roll: f64, pitch: f64, yaw: f64) -> Mat3 {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
}

/// Synthesises scene `index` of `cfg`: geometry, cameras, renders, priors and statistics.
pub fn synthesize_scene(cfg: &SynthConfig, index: usize) -> Result<SynthScene> {
    cfg.validate()?;
    let seed = mix(cfg.seed ^ mix(index as u64 + 1));
    let mut rng = Rng::new(seed);
    let (w, h) = (cfg.width as f64, cfg.height as f64);
    let f = cfg.altitude / cfg.gsd;
    let foot_w = w * cfg.gsd;
    let foot_h = h * cfg.gsd;
    let overlap = rng.range(0.6, 0.8);
    let base = (1.0 - overlap) * foot_w;
    let mid = (cfg.views as f64 - 1.0) * 0.5;

    // Camera poses first (they fix the area to generate).
    let clamp2 = |v: f64| v.clamp(-2f64.to_radians(), 2f64.to_radians());
    let mut poses = Vec::with_capacity(cfg.views);
    for i in 0..cfg.views {
        let roll = clamp2(rng.normal() * 0.6f64.to_radians());
        let pitch = clamp2(rng.normal() * 0.6f64.to_radians());
        let yaw = clamp2(rng.normal() * 0.8f64.to_radians());
        let r_wc = attitude(roll, pitch, yaw);
        // The optical axis (-Z of the WHU camera) hits the planned ground point.
        let axis = [-r_wc[0][2], -r_wc[1][2], -r_wc[2][2]];
        let target = [(i as f64 - mid) * base, rng.normal() * 0.02 * foot_h, 0.0];
        let alt = cfg.altitude + rng.range(-10.0, 10.0);
        let s = alt / -axis[2];
        let c = [
            target[0] - s * axis[0],
            target[1] - s * axis[1],
            target[2] - s * axis[2],
        ];
        poses.push((r_wc, c));
    }
    let margin = 12.0 + 0.03 * foot_w.max(foot_h);
    let bounds = scene::SceneBounds {
        x_min: -mid * base - foot_w * 0.5 - margin,
        x_max: mid * base + foot_w * 0.5 + margin,
        y_min: -foot_h * 0.5 - margin,
        y_max: foot_h * 0.5 + margin,
        cell: grid_cell(cfg.gsd),
    };
    let world = scene::generate(&bounds, rng.next_u64());

    let mut views = Vec::with_capacity(cfg.views);
    for (vi, (r_wc, c)) in poses.iter().enumerate() {
        let mut whu = WhuCamera {
            t_wc: [
                [r_wc[0][0], r_wc[0][1], r_wc[0][2], c[0]],
                [r_wc[1][0], r_wc[1][1], r_wc[1][2], c[1]],
                [r_wc[2][0], r_wc[2][1], r_wc[2][2], c[2]],
                [0.0, 0.0, 0.0, 1.0],
            ],
            f,
            x0: (w - 1.0) * 0.5,
            y0: (h - 1.0) * 0.5,
            d_min: 0.0,
            d_max: 1.0,
            interval: 0.1,
            location: vec![
                (index * cfg.views + vi).to_string(),
                "0".into(),
                "0".into(),
                "0".into(),
                "0".into(),
                cfg.width.to_string(),
                cfg.height.to_string(),
            ],
        };
        let label = Path::new("<synthetic camera>");
        let camera = whu_to_host(&whu, label)?;
        let exposure = rng.range(0.92, 1.08);
        let rendered = render::render(
            &world,
            &camera,
            cfg.width,
            cfg.height,
            exposure,
            rng.next_u64(),
        );
        // Quantise depth exactly as the PNG stores it.
        let mut depth = rendered.depth;
        for d in &mut depth.data {
            *d = (f64::from(depth_to_code(*d)) / DEPTH_PNG_SCALE) as f32;
        }
        let (d_min, d_max) = predefined_range(&depth).ok_or_else(|| {
            SimError::format(label, format!("view {vi} of scene {index} sees nothing"))
        })?;
        whu.d_min = d_min;
        whu.d_max = d_max;
        let gt_normals = priors::depth_to_normal(&depth, &camera);
        let mono_depth =
            priors::simulate_mono_depth(&depth, &rendered.luminance, &cfg.faults, rng.next_u64());
        let mono_normal = priors::simulate_mono_normal(
            &gt_normals,
            cfg.width,
            cfg.height,
            &cfg.faults,
            rng.next_u64(),
        );
        let scaled = crate::baseline::prior::scale_prior(&mono_depth.data, d_min, d_max);
        let stats = PriorStats {
            mono_depth_mae_m: priors::mono_depth_mae(&scaled, &depth),
            normal_mae_deg: priors::normal_mae_deg(&mono_normal, &gt_normals),
        };
        views.push(SynthView {
            whu,
            camera,
            image: rendered.image,
            depth,
            mono_depth,
            mono_normal,
            stats,
        });
    }
    Ok(SynthScene {
        name: SynthConfig::set_name(index),
        views,
        overlap,
    })
}

/// The predefined range as SfM would report it: the 1st and 99th percentiles of the valid
/// depths, widened by 5 % of their span plus 2 m, rounded outwards to 0.1 m. Depths beyond the
/// percentiles (tall roofs, deep water) can fall outside it, as on WHU.
pub fn predefined_range(depth: &DepthMap) -> Option<(f64, f64)> {
    let mut v: Vec<f32> = depth.data.iter().copied().filter(|&d| d > 0.0).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f32::total_cmp);
    let pick = |q: f64| f64::from(v[((v.len() - 1) as f64 * q).round() as usize]);
    let (lo, hi) = (pick(0.01), pick(0.99));
    let margin = 0.05 * (hi - lo) + 2.0;
    Some((
        ((lo - margin) * 10.0).floor() / 10.0,
        ((hi + margin) * 10.0).ceil() / 10.0,
    ))
}

/// Writes one scene's files under `layout` (the pair and index files are written by
/// [`write_dataset`]).
pub fn write_scene(layout: &WhuLayout, scene: &SynthScene) -> Result<()> {
    for (vi, v) in scene.views.iter().enumerate() {
        let set = scene.name.as_str();
        write_image_png(&layout.image(set, vi, IMAGE_NAME), &v.image)?;
        write_bytes(
            &layout.cam(set, vi, IMAGE_NAME),
            crate::camera::format_whu_camera(&v.whu).as_bytes(),
        )?;
        write_depth_png(&layout.depth(set, vi, IMAGE_NAME), &v.depth)?;
        write_mono_depth(&layout.mono_depth(set, vi, IMAGE_NAME), &v.mono_depth)?;
        write_normal_png(&layout.mono_normal(set, vi, IMAGE_NAME), &v.mono_normal)?;
    }
    Ok(())
}

/// The view selection written to `pair.txt`: every view a reference, neighbours first.
pub fn pairs(views: usize) -> Vec<ViewPairs> {
    default_pairs(&(0..views).collect::<Vec<_>>())
}

/// Synthesises and writes every scene of `cfg` under `out`, calling `on_scene` after each
/// one is written. Returns each scene's name and mean prior statistics.
pub fn write_dataset(
    cfg: &SynthConfig,
    out: &Path,
    mut on_scene: impl FnMut(&SynthScene),
) -> Result<Vec<(String, PriorStats)>> {
    cfg.validate()?;
    let layout = WhuLayout::new(out);
    let names: Vec<String> = (0..cfg.scenes).map(SynthConfig::set_name).collect();
    write_index_file(&layout.index_file(), &names)?;
    write_bytes(
        &layout.pair_file(),
        format_pair_file(&pairs(cfg.views)).as_bytes(),
    )?;
    let mut stats = Vec::with_capacity(cfg.scenes);
    for i in 0..cfg.scenes {
        let scene = synthesize_scene(cfg, i)?;
        write_scene(&layout, &scene)?;
        on_scene(&scene);
        stats.push((scene.name.clone(), scene.mean_stats()));
    }
    Ok(stats)
}
