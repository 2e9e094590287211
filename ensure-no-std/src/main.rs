//! Bare-metal binary that links the kernel without std, alloc or a global allocator.
//!
//! Never run, only linked: every kernel path named here must resolve with no allocator, so the
//! binary covers the entry points a firmware uses (arena, blob parser, a convolution, the depth
//! read-out, depth-to-normal).
#![no_std]
#![no_main]

use adr_mvs_kernel::arena::{AlignedBytes, Arena};
use adr_mvs_kernel::blob::Blob;
use adr_mvs_kernel::geometry::{depth_to_normal, Intrinsics, NormalOrientation};
use adr_mvs_kernel::ops::conv2d::{conv2d, Conv2dParams};
use adr_mvs_kernel::ops::softmax::{softmax_regression, Hypotheses};
use adr_mvs_kernel::Result;
use core::hint::black_box;

#[panic_handler]
fn on_panic(_info: &core::panic::PanicInfo<'_>) -> ! {
    loop {}
}

static mut ARENA: AlignedBytes<4096> = AlignedBytes::new();

fn workload(arena_bytes: &mut [u8], blob: &[u8]) -> Result<f32> {
    let mut arena = Arena::new(arena_bytes);
    let blob = Blob::parse(blob)?;
    let Some(t) = blob.tensors().next() else {
        return Ok(0.0);
    };
    let p = Conv2dParams::new(1, 1, 4, 4, 3, 1, 1);
    let input = arena.alloc_filled::<f32>(16, 1.0)?;
    let out = arena.alloc::<f32>(16)?;
    conv2d(p, input, t.weights(), None, out)?;
    let depth = arena.alloc::<f32>(4)?;
    let start = arena.alloc_filled::<f32>(4, 1.0)?;
    let step = arena.alloc_filled::<f32>(4, 0.5)?;
    let hyp = Hypotheses::Uniform { start, step };
    softmax_regression(out, 4, 4, hyp, depth, None)?;
    let normals = arena.alloc::<f32>(12)?;
    let k = Intrinsics::new(2.0, 2.0, 1.0, 1.0)?;
    depth_to_normal(depth, 2, 2, &k, NormalOrientation::TowardCamera, normals)?;
    Ok(normals[0])
}

/// Entry point for the linker.
#[unsafe(no_mangle)]
pub extern "C" fn _start() -> ! {
    // SAFETY: `_start` runs once, before anything else could reference `ARENA`.
    let arena = unsafe { &mut *core::ptr::addr_of_mut!(ARENA) };
    let blob: &[u8] = black_box(&[]);
    let _ = black_box(workload(arena.as_mut_slice(), blob));
    loop {}
}
