//! `quantize check --data`'s per-layer table: the quantised model's activations against the
//! reference's, tile by tile, in network order.
//!
//! Each tile of each reference view runs twice in the same arena, as `adr-mvs run` runs it
//! (same tile grid, plan and splitting): first with the reference weights, keeping a copy of
//! every intermediate the kernel's probe hands over ([`adr_mvs_kernel::probe`]), then with
//! the quantised weights, comparing each intermediate with the kept copy as it arrives. Both
//! runs are on the same instruction set, so the two buffers have the same layout. Per
//! intermediate and tile: relative L2 error `|q - r| / |r|`, max `|q - r|` and the
//! signal-to-noise ratio `10 log10(|r|^2 / |q - r|^2)`; over tiles: the mean and the worst,
//! and the SNR of the pooled sums. Reading down the table, the first row whose error jumps is
//! the layer that hurts; later rows inherit its error.

use adr_mvs_host_sim::dataset::Sample;
use adr_mvs_host_sim::tiling::{
    feature_store, split_tile, AlignedBytes, Features, SceneData, TileBuffers, TileConfig,
};
use adr_mvs_host_sim::SimError;
use adr_mvs_kernel::arena::Arena;
use adr_mvs_kernel::error::{Error as KernelError, TileError};
use adr_mvs_kernel::net::tile::{TileGrid, TileSpec};
use adr_mvs_kernel::net::tiled::{
    run_tile, run_tile_on_features, tile_plan, tile_plan_on_features, Scene, TileLimits,
    TileOutputs,
};
use adr_mvs_kernel::net::NetworkWeights;
use adr_mvs_kernel::probe::{self, Activation};
use serde_json::json;
use std::cell::RefCell;
use std::fmt::Write as _;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, PoisonError};

/// One intermediate of one tile: the sums its statistics come from.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TileTap {
    /// Elements compared (finite in both runs).
    pub elems: usize,
    /// Elements finite in one run and not in the other, or a length that differs.
    pub non_finite: usize,
    /// `sum r^2`.
    pub signal: f64,
    /// `sum (q - r)^2`.
    pub noise: f64,
    /// `max |q - r|`.
    pub max_abs: f64,
}

impl TileTap {
    /// Compares `quantised` with `reference` element by element.
    pub fn compare(reference: &[f32], quantised: &[f32]) -> Self {
        let mut t = TileTap {
            non_finite: reference.len().abs_diff(quantised.len()),
            ..TileTap::default()
        };
        for (&r, &q) in reference.iter().zip(quantised) {
            match (r.is_finite(), q.is_finite()) {
                (true, true) => {
                    let (r, q) = (f64::from(r), f64::from(q));
                    let d = q - r;
                    t.elems += 1;
                    t.signal += r * r;
                    t.noise += d * d;
                    t.max_abs = t.max_abs.max(d.abs());
                }
                (false, false) => {}
                _ => t.non_finite += 1,
            }
        }
        t
    }

    /// `|q - r| / |r|` (0 when both are 0, infinite for noise on a zero signal).
    pub fn rel_l2(&self) -> f64 {
        rel_l2(self.signal, self.noise)
    }
}

fn rel_l2(signal: f64, noise: f64) -> f64 {
    if noise == 0.0 {
        0.0
    } else if signal == 0.0 {
        f64::INFINITY
    } else {
        (noise / signal).sqrt()
    }
}

/// SNR in dB; `+inf` for no noise.
fn snr_db(signal: f64, noise: f64) -> f64 {
    if noise == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (signal / noise).log10()
    }
}

/// One intermediate over every tile compared.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerStats {
    /// The kernel's name for it ([`probe::TAP_NAMES`]).
    pub name: &'static str,
    /// Tiles it was compared on.
    pub tiles: usize,
    /// Elements compared, all tiles.
    pub elems: usize,
    /// Elements finite in one run only, all tiles.
    pub non_finite: usize,
    /// Mean over tiles of the relative L2 error.
    pub mean_rel_l2: f64,
    /// The worst tile's relative L2 error.
    pub worst_rel_l2: f64,
    /// The largest `|q - r|` of any tile.
    pub max_abs: f64,
    /// SNR (dB) of the sums over all tiles.
    pub snr_db: f64,
    /// The worst tile's SNR (dB).
    pub worst_snr_db: f64,
}

/// The per-layer comparison of a check run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LayerCheck {
    /// Tiles compared (split tiles count their parts).
    pub tiles: usize,
    /// Per intermediate, in network order.
    pub layers: Vec<LayerStats>,
}

impl LayerCheck {
    /// Folds tiles' comparisons (each in network order) into per-layer statistics, in the
    /// order the first tile names them.
    pub fn from_tiles(tiles: &[Vec<(&'static str, TileTap)>]) -> Self {
        let mut layers: Vec<(LayerStats, f64, f64)> = Vec::new();
        for tile in tiles {
            for &(name, t) in tile {
                let at = match layers.iter().position(|(l, _, _)| l.name == name) {
                    Some(i) => i,
                    None => {
                        layers.push((
                            LayerStats {
                                name,
                                tiles: 0,
                                elems: 0,
                                non_finite: 0,
                                mean_rel_l2: 0.0,
                                worst_rel_l2: 0.0,
                                max_abs: 0.0,
                                snr_db: f64::INFINITY,
                                worst_snr_db: f64::INFINITY,
                            },
                            0.0,
                            0.0,
                        ));
                        layers.len() - 1
                    }
                };
                let (l, signal, noise) = &mut layers[at];
                l.tiles += 1;
                l.elems += t.elems;
                l.non_finite += t.non_finite;
                // A running sum; divided by the tile count below.
                l.mean_rel_l2 += t.rel_l2();
                l.worst_rel_l2 = l.worst_rel_l2.max(t.rel_l2());
                l.max_abs = l.max_abs.max(t.max_abs);
                l.worst_snr_db = l.worst_snr_db.min(snr_db(t.signal, t.noise));
                *signal += t.signal;
                *noise += t.noise;
            }
        }
        LayerCheck {
            tiles: tiles.len(),
            layers: layers
                .into_iter()
                .map(|(mut l, signal, noise)| {
                    l.mean_rel_l2 /= l.tiles.max(1) as f64;
                    l.snr_db = snr_db(signal, noise);
                    l
                })
                .collect(),
        }
    }

    /// The row where the mean relative error grows most over the row before (the first row
    /// counts from 0): where a reader should look first. `None` if no error grows.
    pub fn largest_step(&self) -> Option<usize> {
        let mut best: Option<(usize, f64)> = None;
        let mut prev = 0.0;
        for (i, l) in self.layers.iter().enumerate() {
            let step = l.mean_rel_l2 - prev;
            if step > 0.0 && best.is_none_or(|(_, s)| step > s) {
                best = Some((i, step));
            }
            prev = l.mean_rel_l2;
        }
        best.map(|(i, _)| i)
    }

    /// The table, one row per intermediate in network order.
    pub fn render(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "{:<22} {:>11} {:>11} {:>11} {:>11} {:>9} {:>9} {:>7}",
            "intermediate",
            "elems/tile",
            "rel L2",
            "worst",
            "max |d|",
            "SNR dB",
            "worst dB",
            "nonfin"
        );
        let step = self.largest_step();
        let db = |v: f64| {
            if v.is_infinite() && v > 0.0 {
                "exact".to_string()
            } else {
                format!("{v:.1}")
            }
        };
        for (i, l) in self.layers.iter().enumerate() {
            let _ = writeln!(
                out,
                "{:<22} {:>11} {:>11.3e} {:>11.3e} {:>11.3e} {:>9} {:>9} {:>7}{}",
                l.name,
                l.elems / l.tiles.max(1),
                l.mean_rel_l2,
                l.worst_rel_l2,
                l.max_abs,
                db(l.snr_db),
                db(l.worst_snr_db),
                l.non_finite,
                if step == Some(i) {
                    "  <- largest step"
                } else {
                    ""
                }
            );
        }
        out
    }

    /// The same as JSON (an infinite SNR, no error at all, is `null`).
    pub fn to_json(&self) -> serde_json::Value {
        let finite = |v: f64| v.is_finite().then_some(v);
        let layers: Vec<serde_json::Value> = self
            .layers
            .iter()
            .map(|l| {
                json!({
                    "name": l.name,
                    "tiles": l.tiles,
                    "elems": l.elems,
                    "non_finite": l.non_finite,
                    "mean_rel_l2": finite(l.mean_rel_l2),
                    "worst_rel_l2": finite(l.worst_rel_l2),
                    "max_abs": finite(l.max_abs),
                    "snr_db": finite(l.snr_db),
                    "worst_snr_db": finite(l.worst_snr_db),
                })
            })
            .collect();
        json!({
            "tiles": self.tiles,
            "largest_step": self.largest_step().map(|i| self.layers[i].name),
            "layers": layers,
        })
    }
}

/// What the probe does on this thread.
enum ProbeState {
    /// Nothing (the hook ignores activations).
    Off,
    /// Keeping copies of the reference run's activations.
    Record(Vec<(&'static str, Vec<f32>)>),
    /// Comparing the quantised run's activations with the kept copies.
    Compare {
        reference: Vec<(&'static str, Vec<f32>)>,
        out: Vec<(&'static str, TileTap)>,
    },
}

thread_local! {
    static PROBE: RefCell<ProbeState> = const { RefCell::new(ProbeState::Off) };
}

/// The process's probe hook: routes each activation to this thread's state.
fn on_activation(a: &Activation<'_>) {
    PROBE.with(|p| match &mut *p.borrow_mut() {
        ProbeState::Off => {}
        ProbeState::Record(kept) => kept.push((a.name, a.values.to_vec())),
        ProbeState::Compare { reference, out } => {
            let t = match reference.iter().find(|(n, _)| *n == a.name) {
                Some((_, r)) => TileTap::compare(r, a.values),
                // Named by one run only: every element counts as differing.
                None => TileTap {
                    non_finite: a.values.len(),
                    ..TileTap::default()
                },
            };
            out.push((a.name, t));
        }
    });
}

/// Installs the hook (once per process; the kernel keeps the first hook installed, and this
/// module's is the only one the quantize tool installs).
fn install() {
    let _ = probe::set_hook(on_activation);
}

/// Each model's feature store when the run shares features (`None`: every tile runs its own
/// FPN).
type Stores<'s> = Option<(&'s [f32], &'s [f32])>;

/// One tile on one model, by the path the run driver takes: on that model's store, or with
/// the tile's own FPN (`Ok(false)`: its footprint does not fit, split it).
fn run_one(
    model: &NetworkWeights<'_>,
    store: Option<&[f32]>,
    scene: &Scene<'_>,
    tile: &TileSpec,
    limits: &TileLimits,
    arena: &mut [u8],
    outputs: &mut TileOutputs<'_>,
) -> Result<bool, SimError> {
    let mut arena = Arena::new(arena);
    let ran = match store {
        Some(store) => run_tile_on_features(model, scene, store, tile, limits, &mut arena, outputs),
        None => run_tile(model, scene, tile, limits, &mut arena, outputs).map(|_| ()),
    };
    match ran {
        Ok(()) => Ok(true),
        Err(KernelError::Tile(TileError::FootprintTooLarge { .. })) => Ok(false),
        Err(e) => Err(e.into()),
    }
}

/// One tile run on both models, splitting it as the run driver does when its sources do not
/// fit; appends each (part's) comparison to `out`.
#[allow(clippy::too_many_arguments)]
fn compare_tile(
    models: (&NetworkWeights<'_>, &NetworkWeights<'_>),
    stores: Stores<'_>,
    scene: &Scene<'_>,
    tile: &TileSpec,
    limits: &TileLimits,
    tiles: &TileConfig,
    grid: (usize, usize),
    arena: &mut [u8],
    out: &mut Vec<Vec<(&'static str, TileTap)>>,
) -> Result<(), SimError> {
    let mut buffers = TileBuffers::default();
    PROBE.with(|p| *p.borrow_mut() = ProbeState::Record(Vec::new()));
    let first = {
        let mut outputs = buffers.outputs(&tile.output);
        run_one(
            models.0,
            stores.map(|s| s.0),
            scene,
            tile,
            limits,
            arena,
            &mut outputs,
        )
    };
    match first {
        Ok(true) => {}
        Ok(false) => {
            PROBE.with(|p| *p.borrow_mut() = ProbeState::Off);
            let parts = split_tile(tile, grid.0, grid.1, tiles).ok_or_else(|| {
                SimError::Usage(format!(
                    "tile at half-res ({}, {}) cannot be split further",
                    tile.core.x0, tile.core.y0
                ))
            })??;
            for part in parts {
                compare_tile(
                    models, stores, scene, &part, limits, tiles, grid, arena, out,
                )?;
            }
            return Ok(());
        }
        Err(e) => {
            PROBE.with(|p| *p.borrow_mut() = ProbeState::Off);
            return Err(e);
        }
    }
    PROBE.with(|p| {
        let mut p = p.borrow_mut();
        let reference = match std::mem::replace(&mut *p, ProbeState::Off) {
            ProbeState::Record(kept) => kept,
            _ => Vec::new(),
        };
        *p = ProbeState::Compare {
            reference,
            out: Vec::new(),
        };
    });
    let second = {
        let mut outputs = buffers.outputs(&tile.output);
        run_one(
            models.1,
            stores.map(|s| s.1),
            scene,
            tile,
            limits,
            arena,
            &mut outputs,
        )
    };
    let taps = PROBE.with(
        |p| match std::mem::replace(&mut *p.borrow_mut(), ProbeState::Off) {
            ProbeState::Compare { out, .. } => out,
            _ => Vec::new(),
        },
    );
    if !second? {
        return Err(SimError::Usage(format!(
            "tile at half-res ({}, {}) fits the reference model's sources but not the checked \
             model's",
            tile.core.x0, tile.core.y0
        )));
    }
    out.push(taps);
    Ok(())
}

/// One tile's comparisons (a split tile has one per part), or why it failed.
type TileResult = Result<Vec<Vec<(&'static str, TileTap)>>, SimError>;

/// At most `limit` of `n` indices, evenly spread (all of them for `None`).
fn spread(n: usize, limit: Option<usize>) -> Vec<usize> {
    match limit {
        Some(k) if k < n => (0..k).map(|i| i * n / k).collect(),
        _ => (0..n).collect(),
    }
}

/// Compares the two models tile by tile over one reference view with `threads` workers;
/// `max_tiles` limits the tiles per view (evenly spread over the grid). The comparisons come
/// back in grid order whatever the thread count.
///
/// # Errors
/// The view's loading errors; the kernel's errors for a tile, named.
pub fn compare_view_layers(
    models: (&NetworkWeights<'_>, &NetworkWeights<'_>),
    sample: &Sample,
    tiles: &TileConfig,
    max_tiles: Option<usize>,
    threads: usize,
) -> TileResult {
    install();
    let data = SceneData::from_sample(sample)?;
    let scene = data.scene();
    scene.validate()?;
    let (w, h) = (scene.width, scene.height);
    let (gw, gh) = (w / 2, h / 2);
    let limits = tiles.limits_for(w, h);
    limits.validate()?;
    let shared = tiles.features == Features::Shared;
    let bytes = if shared {
        tile_plan_on_features(&models.0.model.config, &limits, scene.views).bytes()
    } else {
        tile_plan(&models.0.model.config, &limits, scene.views).bytes()
    };
    let grid = TileGrid::new(w, h, tiles.core.min(gw), tiles.core.min(gh), tiles.halo)?
        .with_overlap(tiles.overlap)?;
    let all: Vec<TileSpec> = grid.iter().collect();
    let chosen: Vec<TileSpec> = spread(all.len(), max_tiles)
        .into_iter()
        .filter_map(|i| all.get(i).copied())
        .collect();
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<TileResult>>> =
        Mutex::new((0..chosen.len()).map(|_| None).collect());
    // One arena per worker at the plan's exact size, as the run driver allocates them.
    let workers = threads.clamp(1, chosen.len().max(1));
    let mut arenas = (0..workers)
        .map(|_| AlignedBytes::try_zeroed(bytes, "a check worker's arena"))
        .collect::<Result<Vec<_>, _>>()?;
    // Each model's own features, computed once for the view, as the run driver does.
    let owned = if shared {
        Some((
            feature_store(models.0, &scene, &mut arenas)?,
            feature_store(models.1, &scene, &mut arenas)?,
        ))
    } else {
        None
    };
    let stores: Stores<'_> = owned.as_ref().map(|(a, b)| (a.as_slice(), b.as_slice()));
    std::thread::scope(|s| {
        for mem in &mut arenas {
            let (next, results, chosen, scene, limits) =
                (&next, &results, &chosen, &scene, &limits);
            s.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(tile) = chosen.get(i) else {
                    break;
                };
                let mut out = Vec::new();
                let r = compare_tile(
                    models,
                    stores,
                    scene,
                    tile,
                    limits,
                    tiles,
                    (gw, gh),
                    mem.bytes_mut(),
                    &mut out,
                )
                .map(|()| out);
                let mut all = results.lock().unwrap_or_else(PoisonError::into_inner);
                if let Some(slot) = all.get_mut(i) {
                    *slot = Some(r);
                }
            });
        }
    });
    let results = results.into_inner().unwrap_or_else(PoisonError::into_inner);
    let mut out = Vec::new();
    for r in results {
        match r {
            Some(Ok(parts)) => out.extend(parts),
            Some(Err(e)) => return Err(e),
            None => return Err(SimError::Usage("a tile was never compared".into())),
        }
    }
    Ok(out)
}
