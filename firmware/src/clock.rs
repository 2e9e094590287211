//! An instruction clock from SysTick.
//!
//! Under `qemu-system-arm -icount shift=0` (what `run.sh` passes) QEMU's virtual time advances
//! exactly 1 ns per executed instruction, and the mps2-an500's SysTick counts the 25 MHz
//! processor clock in that virtual time: one tick per 40 instructions. SysTick counts down
//! from a 24-bit reload value; its exception adds one wrap to [`WRAPS`], so the clock reads
//! `wraps * 2^24 + elapsed ticks`. On a real board the same code counts core clock cycles.

use core::cell::Cell;
use core::sync::atomic::{AtomicU32, Ordering};
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::SYST;
use cortex_m_rt::exception;
use critical_section::Mutex;

/// Instructions per SysTick tick under `-icount shift=0`: 1 ns per instruction, 25 MHz clock.
pub const INSTRUCTIONS_PER_TICK: u64 = 40;
/// SysTick's reload: the 24-bit maximum, so a wrap comes every 2^24 ticks.
const RELOAD: u32 = 0x00FF_FFFF;

static WRAPS: AtomicU32 = AtomicU32::new(0);

/// Start SysTick on the processor clock with its wrap exception enabled.
pub fn start(mut syst: SYST) {
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(RELOAD);
    syst.clear_current();
    syst.enable_interrupt();
    syst.enable_counter();
}

/// The last value [`ticks`] returned, so that a wrap whose exception is still pending (the
/// counter reloaded, [`WRAPS`] not yet incremented) does not make time run backwards.
static LAST: Mutex<Cell<u64>> = Mutex::new(Cell::new(0));

/// Ticks since [`start`], read so that a wrap between the reads is not lost.
pub fn ticks() -> u64 {
    let period = u64::from(RELOAD) + 1;
    let raw = loop {
        let before = WRAPS.load(Ordering::Acquire);
        let current = SYST::get_current();
        let after = WRAPS.load(Ordering::Acquire);
        if before == after {
            let elapsed = u64::from(RELOAD - current.min(RELOAD));
            break u64::from(after) * period + elapsed;
        }
    };
    critical_section::with(|cs| {
        let last = LAST.borrow(cs);
        // A reading one period short is the pending-wrap case.
        let now = if raw < last.get() { raw + period } else { raw };
        last.set(now);
        now
    })
}

/// Instructions since [`start`] under QEMU `-icount shift=0` (40 per tick; resolution 40).
pub fn instructions() -> u64 {
    ticks() * INSTRUCTIONS_PER_TICK
}

#[exception]
fn SysTick() {
    WRAPS.fetch_add(1, Ordering::AcqRel);
}
