//! Hooks for an activation probe (`quantize check --data`'s per-layer table): as the network
//! runs, it hands a caller-installed function each named intermediate it has just computed,
//! so a host tool can compare two runs of the same tile (a reference and a quantised model)
//! layer by layer and see where the error starts.
//!
//! Only with the `std` feature: a hook is installed once per process ([`set_hook`]) and is
//! called on the thread that runs the network, so a tool keeps its per-run state in a
//! thread-local. Without `std` every call here compiles to nothing. The values handed over are
//! the kernel's own buffers in the layout the running instruction set uses (the U-Net's
//! volumes are pixel-major on the fast paths, channel-first on the scalar reference): compare
//! two runs on the same variant, element by element.

/// One intermediate as the network computed it.
#[derive(Debug, Clone, Copy)]
pub struct Activation<'a> {
    /// Its name, in the PyTorch twin's naming where the twin has one (`features.view0`,
    /// `stage1.range`, `stage1.reg.conv3`, `depth_ref`, ...); [`TAP_NAMES`] lists them in
    /// network order.
    pub name: &'static str,
    /// Its values.
    pub values: &'a [f32],
}

/// Every name a probe can be handed, in the order one forward pass hands them over (a run
/// with fewer views or stages than the maximum skips the names it does not reach).
pub const TAP_NAMES: [&str; 8 + 3 * STAGE_TAPS + 1] = {
    let mut all = [""; 8 + 3 * STAGE_TAPS + 1];
    let mut i = 0;
    while i < 8 {
        all[i] = FEATURE_NAMES[i];
        i += 1;
    }
    let mut s = 0;
    while s < 3 {
        let mut t = 0;
        while t < STAGE_TAPS {
            all[8 + s * STAGE_TAPS + t] = STAGE_NAMES[s][t];
            t += 1;
        }
        s += 1;
    }
    all[8 + 3 * STAGE_TAPS] = DEPTH_REF;
    all
};

/// The FPN features of view `i` (view 0 the reference), `(C, h/2, w/2)` of its window.
pub(crate) const FEATURE_NAMES: [&str; 8] = [
    "features.view0",
    "features.view1",
    "features.view2",
    "features.view3",
    "features.view4",
    "features.view5",
    "features.view6",
    "features.view7",
];

/// Names per stage: range, candidates, cost, the eleven U-Net layers, depth, confidence.
pub(crate) const STAGE_TAPS: usize = 16;

macro_rules! stage_names {
    ($s:literal) => {
        [
            concat!($s, ".range"),
            concat!($s, ".candidates"),
            concat!($s, ".cost"),
            concat!($s, ".reg.conv0"),
            concat!($s, ".reg.conv1"),
            concat!($s, ".reg.conv2"),
            concat!($s, ".reg.conv3"),
            concat!($s, ".reg.conv4"),
            concat!($s, ".reg.conv5"),
            concat!($s, ".reg.conv6"),
            concat!($s, ".reg.conv7"),
            concat!($s, ".reg.conv9"),
            concat!($s, ".reg.conv11"),
            concat!($s, ".reg.prob"),
            concat!($s, ".depth"),
            concat!($s, ".confidence"),
        ]
    };
}

/// [`STAGE_TAPS`] names of each stage.
pub(crate) const STAGE_NAMES: [[&str; STAGE_TAPS]; 3] = [
    stage_names!("stage1"),
    stage_names!("stage2"),
    stage_names!("stage3"),
];

/// Index in a stage's names of its range, candidates, cost, first U-Net layer, depth and
/// confidence.
pub(crate) const RANGE: usize = 0;
pub(crate) const CANDIDATES: usize = 1;
pub(crate) const COST: usize = 2;
pub(crate) const UNET_FIRST: usize = 3;
pub(crate) const DEPTH: usize = 14;
pub(crate) const CONFIDENCE: usize = 15;

/// The refined full-resolution depth.
pub(crate) const DEPTH_REF: &str = "depth_ref";

/// Installs `hook` for the rest of the process; `false` if one was installed already (the
/// first stays). With the `std` feature.
#[cfg(feature = "std")]
pub fn set_hook(hook: fn(&Activation<'_>)) -> bool {
    HOOK.set(hook).is_ok()
}

#[cfg(feature = "std")]
static HOOK: std::sync::OnceLock<fn(&Activation<'_>)> = std::sync::OnceLock::new();

/// Hands `values` to the hook as `name` (nothing without a hook or without `std`).
#[inline(always)]
pub(crate) fn emit(name: &'static str, values: &[f32]) {
    #[cfg(feature = "std")]
    if let Some(hook) = HOOK.get() {
        hook(&Activation { name, values });
    }
    #[cfg(not(feature = "std"))]
    let _ = (name, values);
}

/// [`emit`] of a stored volume: an `f16` one is handed over widened (a copy, made only when a
/// hook is installed).
#[inline(always)]
pub(crate) fn emit_volume<S: crate::ops::volume::VolumeElement>(name: &'static str, values: &[S]) {
    #[cfg(feature = "std")]
    if let Some(hook) = HOOK.get() {
        match bytemuck::try_cast_slice::<S, f32>(values) {
            Ok(v) if S::FORMAT == crate::ops::volume::VolumeFormat::F32 => {
                hook(&Activation { name, values: v })
            }
            _ => {
                let wide: std::vec::Vec<f32> = values.iter().map(|v| v.to_f32()).collect();
                hook(&Activation {
                    name,
                    values: &wide,
                });
            }
        }
    }
    #[cfg(not(feature = "std"))]
    let _ = (name, values);
}

/// Stage `stage`'s name at `index` of [`STAGE_NAMES`] (`"?"` outside them, which the callers'
/// constant indices rule out).
#[inline(always)]
pub(crate) fn stage_name(stage: usize, index: usize) -> &'static str {
    STAGE_NAMES
        .get(stage)
        .and_then(|s| s.get(index))
        .copied()
        .unwrap_or("?")
}
