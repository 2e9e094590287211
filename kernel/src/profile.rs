//! Hooks for a profiler (`adr-mvs run --profile`, the firmware's per-block instruction
//! counts): the network tells a caller-installed function when each block starts and ends and
//! how many multiply-accumulates its operators do, so the caller can time the blocks with its
//! own clock.
//!
//! With the `std` feature a hook is installed once per process ([`set_hook`]). On bare metal
//! the `profile` feature provides the same [`set_hook`], kept behind a `critical-section`
//! mutex (the board crate supplies the implementation, e.g. cortex-m's single-core one);
//! without either feature every call here compiles to nothing. The kernel never reads a
//! clock itself.

/// The network blocks a profile is split into.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Block {
    /// The feature pyramid of every view (once per image or tile, before the stages).
    Fpn,
    /// A stage's depth range predictor.
    Drp,
    /// A stage's candidates, warping, correlation, view weights and fused cost.
    Cost,
    /// A stage's NCA U-Net.
    Unet,
    /// A stage's softmax, depth regression and confidence.
    Readout,
    /// The normal-guided depth refinement at full resolution.
    Ndr,
}

impl Block {
    /// Every block in network order.
    pub const ALL: [Block; 6] = [
        Block::Fpn,
        Block::Drp,
        Block::Cost,
        Block::Unet,
        Block::Readout,
        Block::Ndr,
    ];

    /// The block's name in profile tables.
    pub const fn name(self) -> &'static str {
        match self {
            Block::Fpn => "FPN",
            Block::Drp => "DRP",
            Block::Cost => "cost",
            Block::Unet => "U-Net",
            Block::Readout => "readout",
            Block::Ndr => "NDR",
        }
    }
}

/// What a hook is told.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// `block` starts; `stage` is 0, 1 or 2 for the per-stage blocks, `None` otherwise.
    Enter {
        /// The block.
        block: Block,
        /// Its stage, for DRP, cost, U-Net and readout.
        stage: Option<u8>,
    },
    /// The innermost block entered and not yet left ends.
    Exit,
    /// The operator just run did this many multiply-accumulates (convolutions, linear layers,
    /// attention, correlation, the NCA layers' depth convolution) inside the current block.
    Macs(u64),
}

/// Installs `hook` for the rest of the process; `false` if one was installed already (the
/// first stays). With the `std` or the `profile` feature.
#[cfg(feature = "std")]
pub fn set_hook(hook: fn(Event)) -> bool {
    HOOK.set(hook).is_ok()
}

#[cfg(feature = "std")]
static HOOK: std::sync::OnceLock<fn(Event)> = std::sync::OnceLock::new();

#[cfg(feature = "std")]
#[inline(always)]
fn hook() -> Option<fn(Event)> {
    HOOK.get().copied()
}

/// Installs `hook` for the rest of the program; `false` if one was installed already (the
/// first stays). With the `std` or the `profile` feature.
#[cfg(all(feature = "profile", not(feature = "std")))]
pub fn set_hook(hook: fn(Event)) -> bool {
    critical_section::with(|cs| {
        let slot = BARE_HOOK.borrow(cs);
        if slot.get().is_some() {
            return false;
        }
        slot.set(Some(hook));
        true
    })
}

// A `Cell` behind a critical section: bare-metal targets such as thumbv7em have no
// `OnceLock`, and a function pointer cannot live in an atomic without unsafe code.
#[cfg(all(feature = "profile", not(feature = "std")))]
static BARE_HOOK: critical_section::Mutex<core::cell::Cell<Option<Hook>>> =
    critical_section::Mutex::new(core::cell::Cell::new(None));

/// What [`set_hook`] installs.
#[cfg(all(feature = "profile", not(feature = "std")))]
type Hook = fn(Event);

#[cfg(all(feature = "profile", not(feature = "std")))]
#[inline(always)]
fn hook() -> Option<fn(Event)> {
    // The hook runs after the critical section ends, so it may read timers whose wrap
    // interrupts must be able to fire.
    critical_section::with(|cs| BARE_HOOK.borrow(cs).get())
}

#[cfg(not(any(feature = "std", feature = "profile")))]
#[inline(always)]
fn hook() -> Option<fn(Event)> {
    None
}

#[inline(always)]
fn emit(event: Event) {
    if let Some(hook) = hook() {
        hook(event);
    }
}

/// A block in progress; its end is reported when it is dropped (also on an early `?`).
pub(crate) struct Span(());

impl Drop for Span {
    fn drop(&mut self) {
        emit(Event::Exit);
    }
}

/// Reports `block` (of `stage`) as started until the returned guard drops.
#[inline(always)]
pub(crate) fn span(block: Block, stage: Option<usize>) -> Span {
    emit(Event::Enter {
        block,
        stage: stage.and_then(|s| u8::try_from(s).ok()),
    });
    Span(())
}

/// Reports `macs` multiply-accumulates of the operator just run (saturating products of its
/// sizes; only meaningful as a profile figure).
#[inline(always)]
pub(crate) fn macs(factors: &[usize]) {
    if let Some(hook) = hook() {
        let n = factors
            .iter()
            .fold(1u64, |a, &f| a.saturating_mul(f as u64));
        hook(Event::Macs(n));
    }
}
