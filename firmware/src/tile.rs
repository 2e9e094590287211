//! The network on the board: one whole tile of the committed `edge` model (its f16, int8 and
//! mixed int8 / f16 blobs, parsed in place in flash) on a real tile of test-preset scene 0 that `build.rs` cut out,
//! compared with the host kernel's outputs for the same tile and blob, and timed per network
//! block in instructions (QEMU `-icount`, see [`crate::clock`]).

use crate::cases::{self, TileCase};
use crate::clock;
use crate::report::{worse, Report};
use adr_mvs_kernel::arena::{Arena, ArenaPlan, ARENA_ALIGN};
use adr_mvs_kernel::blob::{Blob, ModelConfig};
use adr_mvs_kernel::geometry::{Camera, DepthRange, Intrinsics};
use adr_mvs_kernel::include_blob;
use adr_mvs_kernel::net::fpn::ImageStats;
use adr_mvs_kernel::net::stages::{MonoKind, MonoRange};
use adr_mvs_kernel::net::tile::{Rect, TileSpec};
use adr_mvs_kernel::net::tiled::{run_tile, tile_plan, Scene, TileLimits, TileOutputs};
use adr_mvs_kernel::net::weights::STAGES;
use adr_mvs_kernel::net::NetworkWeights;
use adr_mvs_kernel::profile::{self, Block, Event};
use core::cell::RefCell;
use cortex_m_semihosting::hprintln;
use critical_section::Mutex;

/// The board's tile configuration (`build.rs`: core 32, halo 16, sources up to 128 px larger
/// than the window, depth margin 0.5).
pub const LIMITS: TileLimits = {
    let (core, halo, extra, margin) = cases::TILE_LIMITS;
    TileLimits::square(core, halo, extra, margin)
};

/// Half-resolution pixels of the tile's output rectangle (core + blend overlap).
const OUT_N: usize = cases::TILE_OUTPUT.0 * cases::TILE_OUTPUT.1;
/// The outputs, flattened as `build.rs` writes its expectation: D_ref (4 per output pixel),
/// confidence, the stages' depths, their ranges.
const OUT_LEN: usize = OUT_N * (4 + 1 + 2 * STAGES);

/// Arena bytes `run_tile` may take for tiles within [`LIMITS`] with the edge widths, exactly.
pub const TILE_PLAN: ArenaPlan = tile_plan(&ModelConfig::EDGE, &LIMITS, cases::TILE_VIEWS);

/// What one tile check allocates before the tile: the images as f32 (flash holds their
/// bytes) and the outputs.
const INPUTS_PLAN: ArenaPlan = ArenaPlan::new()
    .with::<f32>(cases::TILE_IMAGE_LEN)
    .with::<f32>(OUT_LEN);

/// Arena bytes of one tile check: its buffers, then the tile's plan from the next aligned
/// byte.
pub const PLAN_BYTES: usize = INPUTS_PLAN.bytes().next_multiple_of(ARENA_ALIGN) + TILE_PLAN.bytes();

/// Outputs may differ from the host's by this much: both run the kernel's portable path, the
/// same IEEE-754 single-precision operations in the same order (Rust never reassociates or
/// contracts float arithmetic, and `libm` is the same code on both), so the only allowance is
/// for a compiler lowering an operation differently on the two targets.
const DEPTH_TOL_M: f64 = 1e-4;
/// Confidence is a probability.
const CONFIDENCE_TOL: f64 = 1e-5;

/// The committed blobs in [`cases::TILE_CASES`] order, in flash.
fn blob(index: usize) -> &'static [u8] {
    match index {
        0 => include_blob!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../models/edge.f16.blob"
        )),
        1 => include_blob!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../models/edge.int8.blob"
        )),
        _ => include_blob!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../models/edge.mixed.blob"
        )),
    }
}

/// What `build.rs` wrote for the tile.
#[derive(Clone, Copy)]
enum Data {
    /// The images, as the bytes they were decoded from.
    Images,
    /// The mono depth, f32.
    MonoDepth,
    /// The mono normals, f32.
    MonoNormal,
    /// The host's outputs for the blob of [`cases::TILE_CASES`] index `0` (f16), `1` (int8)
    /// or `2` (mixed int8 / f16, `quantize convert --keep-auto`), f32.
    Expected(usize),
}

/// `data`'s bytes in flash (16-aligned; little-endian f32 except the images).
fn bytes(data: Data) -> &'static [u8] {
    match data {
        Data::Images => include_blob!(concat!(env!("OUT_DIR"), "/tile_images.u8")),
        Data::MonoDepth => include_blob!(concat!(env!("OUT_DIR"), "/tile_mono_depth.bin")),
        Data::MonoNormal => include_blob!(concat!(env!("OUT_DIR"), "/tile_mono_normal.bin")),
        Data::Expected(0) => include_blob!(concat!(env!("OUT_DIR"), "/tile_expect_f16.bin")),
        Data::Expected(1) => include_blob!(concat!(env!("OUT_DIR"), "/tile_expect_i8.bin")),
        Data::Expected(_) => include_blob!(concat!(env!("OUT_DIR"), "/tile_expect_mixed.bin")),
    }
}

fn floats(data: Data) -> &'static [f32] {
    // 16-aligned by include_blob! and written as whole f32s: the cast only fails if build.rs
    // wrote a partial value, and then the empty slice fails the length checks below.
    bytemuck::try_cast_slice(bytes(data)).unwrap_or(&[])
}

/// Instructions and multiply-accumulates per block and stage, summed over the tile.
#[derive(Clone, Copy)]
struct Profile {
    /// `[block][stage]` (stage 0 for the blocks without one).
    instructions: [[u64; STAGES]; 6],
    macs: [[u64; STAGES]; 6],
    /// The blocks entered and not yet left: block index, stage, start time.
    open: [(usize, usize, u64); 4],
    depth: usize,
}

impl Profile {
    const fn new() -> Self {
        Profile {
            instructions: [[0; STAGES]; 6],
            macs: [[0; STAGES]; 6],
            open: [(0, 0, 0); 4],
            depth: 0,
        }
    }
}

static PROFILE: Mutex<RefCell<Profile>> = Mutex::new(RefCell::new(Profile::new()));

fn block_index(block: Block) -> usize {
    Block::ALL.iter().position(|b| *b == block).unwrap_or(0)
}

/// The kernel's profile hook: block boundaries read the instruction clock.
fn on_event(event: Event) {
    let now = clock::instructions();
    critical_section::with(|cs| {
        let mut p = PROFILE.borrow(cs).borrow_mut();
        match event {
            Event::Enter { block, stage } => {
                let d = p.depth;
                if let Some(slot) = p.open.get_mut(d) {
                    *slot = (
                        block_index(block),
                        usize::from(stage.unwrap_or(0)).min(STAGES - 1),
                        now,
                    );
                }
                p.depth += 1;
            }
            Event::Exit => {
                p.depth = p.depth.saturating_sub(1);
                let d = p.depth;
                if let Some(&(b, s, start)) = p.open.get(d) {
                    p.instructions[b][s] += now.saturating_sub(start);
                }
            }
            Event::Macs(n) => {
                if let Some(&(b, s, _)) = p.depth.checked_sub(1).and_then(|d| p.open.get(d)) {
                    p.macs[b][s] += n;
                }
            }
        }
    });
}

/// Install the profile hook (once; later calls keep it).
pub fn install_profiler() {
    let _ = profile::set_hook(on_event);
}

fn camera(c: &cases::TileCamera) -> Result<Camera, adr_mvs_kernel::Error> {
    Camera::new(Intrinsics::new(c.k[0], c.k[1], c.k[2], c.k[3])?, c.r, c.t)
}

fn scene_cameras() -> Result<[Camera; cases::TILE_VIEWS], adr_mvs_kernel::Error> {
    let mut cams = [camera(&cases::TILE_CAMERAS[0])?; cases::TILE_VIEWS];
    for (slot, c) in cams.iter_mut().zip(&cases::TILE_CAMERAS) {
        *slot = camera(c)?;
    }
    Ok(cams)
}

/// Worst `|got - want|` of the two slices (NaN on a length mismatch or a NaN).
fn worst_abs(got: &[f32], want: &[f32]) -> f64 {
    if got.len() != want.len() {
        return f64::NAN;
    }
    got.iter().zip(want).fold(0.0, |worst, (&g, &w)| {
        worse(worst, (f64::from(g) - f64::from(w)).abs())
    })
}

/// Run the tile with blob `index` ([`cases::TILE_CASES`]) and compare with the host.
pub fn network_tile(arena: &mut Arena<'_>, report: &mut Report, index: usize) {
    let Some(case) = cases::TILE_CASES.get(index) else {
        report.check("tile case", false, format_args!("no case {index}"));
        return;
    };
    hprintln!("   {}", cases::TILE_SCENE);
    let bytes = blob(index);
    let weights = match Blob::parse(bytes)
        .map_err(adr_mvs_kernel::Error::from)
        .and_then(|b| NetworkWeights::bind_expecting(&b, &ModelConfig::EDGE))
    {
        Ok(w) => w,
        Err(e) => {
            report.check("blob", false, format_args!("{} blob: {e}", case.dtype));
            return;
        }
    };
    report.check(
        "blob",
        true,
        format_args!(
            "committed edge {} blob, {} bytes, parsed and bound in place in flash",
            case.dtype,
            bytes.len()
        ),
    );
    match run_case(arena, index, &weights) {
        Ok(m) => report_measured(report, case, &m),
        Err(e) => report.check("tile", false, format_args!("{} blob: {e}", case.dtype)),
    }
}

/// What one tile run measured.
struct Measured {
    instructions: u64,
    /// The arena's high-water mark, and its part from where `run_tile` started.
    high_water: usize,
    tile_high_water: usize,
    profile: Profile,
    worst_depth_ref: f64,
    worst_depth: f64,
    worst_range: f64,
    worst_confidence: f64,
}

/// The comparison lines, the arena line and the per-block instruction table.
fn report_measured(report: &mut Report, case: &TileCase, m: &Measured) {
    report.within(
        "D_ref",
        m.worst_depth_ref,
        DEPTH_TOL_M,
        "m",
        format_args!(
            "{} blob, {} px, against the host kernel",
            case.dtype,
            4 * OUT_N
        ),
    );
    report.within(
        "stage depths",
        m.worst_depth,
        DEPTH_TOL_M,
        "m",
        format_args!("{} blob, 3 x {} px", case.dtype, OUT_N),
    );
    report.within(
        "stage ranges",
        m.worst_range,
        DEPTH_TOL_M,
        "m",
        format_args!("{} blob, 3 x {} px", case.dtype, OUT_N),
    );
    report.within(
        "confidence",
        m.worst_confidence,
        CONFIDENCE_TOL,
        "",
        format_args!("{} blob, {} px", case.dtype, OUT_N),
    );
    // The tile's part of the high-water mark starts where the inputs end, up to one
    // alignment's padding before the host's (which starts on an aligned arena).
    report.check(
        "arena",
        m.tile_high_water.abs_diff(case.host_high_water) < ARENA_ALIGN
            && m.tile_high_water <= TILE_PLAN.bytes() + ARENA_ALIGN
            && m.high_water <= PLAN_BYTES,
        format_args!(
            "run_tile high-water {} bytes (host {}, tile_plan {}); with inputs and outputs {} of {}",
            m.tile_high_water,
            case.host_high_water,
            TILE_PLAN.bytes(),
            m.high_water,
            PLAN_BYTES
        ),
    );
    hprintln!(
        "   instructions for the tile: {} (QEMU -icount; crop vs full scene on the host: {:.1e} m)",
        m.instructions,
        case.crop_vs_full
    );
    hprintln!("   block    stage  instructions  share   MACs        instr/MAC");
    for (b, block) in Block::ALL.iter().enumerate() {
        for s in 0..STAGES {
            let n = m.profile.instructions[b][s];
            if n == 0 {
                continue;
            }
            let macs = m.profile.macs[b][s];
            let share = n as f64 * 100.0 / m.instructions.max(1) as f64;
            let per = if macs > 0 {
                n as f64 / macs as f64
            } else {
                0.0
            };
            hprintln!(
                "   {:8} {:5}  {:12}  {:5.1} %  {:10}  {:6.2}",
                block.name(),
                s + 1,
                n,
                share,
                macs,
                per
            );
        }
    }
}

fn run_case(
    arena: &mut Arena<'_>,
    index: usize,
    weights: &NetworkWeights<'_>,
) -> Result<Measured, adr_mvs_kernel::Error> {
    let cameras = scene_cameras()?;
    let (d_min, d_max, interval) = cases::TILE_RANGE;
    let stats = cases::TILE_STATS.map(|(mean, std)| ImageStats { mean, std });
    let mut s = arena.scope();
    // The loader's conversion, so the board's images are the host's bits.
    let image_bytes = bytes(Data::Images);
    let images = s.alloc::<f32>(image_bytes.len())?;
    for (dst, &b) in images.iter_mut().zip(image_bytes) {
        *dst = f32::from(b) / 255.0;
    }
    let scene = Scene {
        images,
        views: cases::TILE_VIEWS,
        height: cases::TILE_H,
        width: cases::TILE_W,
        cameras: &cameras,
        range: DepthRange::new(d_min, d_max)?,
        interval,
        mono_depth: floats(Data::MonoDepth),
        mono_range: MonoRange {
            r_min: cases::TILE_MONO_RANGE.0,
            r_max: cases::TILE_MONO_RANGE.1,
            kind: MonoKind::Inverse,
        },
        mono_normal: floats(Data::MonoNormal),
        stats: &stats,
    };
    let (x0, y0, w, h) = cases::TILE_CORE;
    let tile = TileSpec::with_overlap(
        Rect { x0, y0, w, h },
        cases::TILE_W / 2,
        cases::TILE_H / 2,
        cases::TILE_LIMITS.1,
        cases::TILE_OVERLAP,
    )?;
    let out = s.alloc::<f32>(OUT_LEN)?;
    let (depth_ref, rest) = out.split_at_mut(4 * OUT_N);
    let (confidence, rest) = rest.split_at_mut(OUT_N);
    let (d0, rest) = rest.split_at_mut(OUT_N);
    let (d1, rest) = rest.split_at_mut(OUT_N);
    let (d2, rest) = rest.split_at_mut(OUT_N);
    let (r0, rest) = rest.split_at_mut(OUT_N);
    let (r1, r2) = rest.split_at_mut(OUT_N);
    let mut outputs = TileOutputs {
        depth_ref,
        confidence,
        depth: [d0, d1, d2],
        range: [r0, r1, r2],
    };
    critical_section::with(|cs| *PROFILE.borrow(cs).borrow_mut() = Profile::new());
    let before = s.used();
    let start = clock::instructions();
    run_tile(weights, &scene, &tile, &LIMITS, &mut s, &mut outputs)?;
    let instructions = clock::instructions().saturating_sub(start);
    let profile = critical_section::with(|cs| *PROFILE.borrow(cs).borrow());

    let want = floats(Data::Expected(index));
    let part = |i: usize, len: usize| want.get(i..i + len).unwrap_or(&[]);
    let worst_depth_ref = worst_abs(outputs.depth_ref, part(0, 4 * OUT_N));
    let worst_confidence = worst_abs(outputs.confidence, part(4 * OUT_N, OUT_N));
    let mut worst_depth = 0.0;
    let mut worst_range = 0.0;
    for k in 0..STAGES {
        worst_depth = worse(
            worst_depth,
            worst_abs(outputs.depth[k], part((5 + k) * OUT_N, OUT_N)),
        );
        worst_range = worse(
            worst_range,
            worst_abs(outputs.range[k], part((5 + STAGES + k) * OUT_N, OUT_N)),
        );
    }
    Ok(Measured {
        instructions,
        high_water: s.high_water(),
        tile_high_water: s.high_water().saturating_sub(before),
        profile,
        worst_depth_ref,
        worst_depth,
        worst_range,
        worst_confidence,
    })
}
