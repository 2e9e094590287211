//! Bare-metal binary that links the kernel without std, alloc or a global allocator.
#![no_std]
#![no_main]

use adr_mvs_kernel::weights::Weights;
use core::hint::black_box;

#[panic_handler]
fn on_panic(_info: &core::panic::PanicInfo<'_>) -> ! {
    loop {}
}

/// Entry point for the linker; never run, only linked, so every kernel path named here must
/// resolve without an allocator.
#[unsafe(no_mangle)]
pub extern "C" fn _start() -> ! {
    let w = [1.0f32, 2.0, 3.0];
    let v = Weights::f32(black_box(&w)).get(black_box(1));
    black_box(v);
    loop {}
}
