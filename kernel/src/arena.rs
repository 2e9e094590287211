//! The caller's arena: one `&mut [u8]`, typed aligned sub-allocations, scoped release, plans.
//!
//! The kernel never allocates. The caller hands it one byte slice (a `static` [`AlignedBytes`]
//! in firmware, a buffer on the host) and the kernel carves typed buffers out of it with
//! [`Arena::alloc`] and friends. Scratch that one layer needs and the next does not is taken
//! from a child arena ([`Arena::scope`]) and returns to the parent when the child drops.
//!
//! Sizing is done up front: an [`ArenaPlan`] lists the same buffers (count, element size,
//! alignment) in the same order and scopes, its [`ArenaPlan::bytes`] is the exact peak
//! consumption, and [`Arena::check`] compares it with what the arena really offers before any
//! work starts. `ArenaPlan`'s builders are `const fn`, so firmware can size a static:
//!
//! ```
//! use adr_mvs_kernel::arena::{Arena, ArenaPlan, AlignedBytes};
//!
//! const PLAN: ArenaPlan = {
//!     let outputs = ArenaPlan::new().with::<f32>(100); // lives for the whole run
//!     let layer = outputs.child().with::<u8>(3).with::<f32>(10); // one layer's scratch
//!     outputs.join(layer)
//! };
//! static mut _BUF: AlignedBytes<{ PLAN.bytes() }> = AlignedBytes::new();
//!
//! let mut buf = AlignedBytes::<{ PLAN.bytes() }>::new();
//! let mut arena = Arena::new(buf.as_mut_slice());
//! arena.check(&PLAN)?;
//! let out = arena.alloc::<f32>(100)?;
//! {
//!     let mut scratch = arena.scope();
//!     let _flags = scratch.alloc::<u8>(3)?;
//!     let tmp = scratch.alloc_zeroed::<f32>(10)?;
//!     out[0] = tmp.iter().sum();
//! } // the scratch is free again here
//! assert_eq!(arena.high_water(), PLAN.bytes()); // 400 + 3 + 1 padding + 40
//! # Ok::<(), adr_mvs_kernel::Error>(())
//! ```
//!
//! Invariants (all maintained by safe code; the module contains no `unsafe`):
//! 1. `rest` is exactly the bytes not yet handed out; every returned slice is a disjoint prefix
//!    split off `rest`, so no two live allocations alias.
//! 2. `used + rest.len() == capacity` for every arena in a chain of scopes, at every point
//!    (`used` counts alignment padding as consumed; a child starts at its parent's `used`).
//! 3. Alignment padding is computed from the real address of `rest`, so a buffer is aligned in
//!    memory, not merely at an aligned offset.
//! 4. The peak counter is shared along a chain of scopes with the root arena, so
//!    [`Arena::high_water`] anywhere in the chain is the deepest point any scope reached.
//!
//! Contents: [`Arena::alloc`] returns whatever bytes are in the buffer (always valid values,
//! since the element types are [`Pod`], but arbitrary: leftovers from an earlier layer or an
//! earlier run). Code that reads before it writes must use [`Arena::alloc_zeroed`] or
//! [`Arena::alloc_filled`]. Kernel operators overwrite every output element, so their results do
//! not depend on the arena's previous contents (tests rerun them on a garbage-filled arena).

use crate::error::{Error, ShapeError};
use bytemuck::Pod;

/// Alignment, in bytes, that [`ArenaPlan`] assumes for the arena's base and the largest
/// per-buffer alignment it accepts. [`AlignedBytes`] provides it for statics and stack buffers.
pub const ARENA_ALIGN: usize = 16;

/// Bytes needed to move `addr` up to a multiple of `align` (a power of two).
const fn pad_for(addr: usize, align: usize) -> usize {
    addr.wrapping_neg() & (align - 1)
}

/// Where the peak (high-water) counter lives: in the root arena, or borrowed from it.
#[derive(Debug)]
enum Peak<'a> {
    Own(usize),
    Shared(&'a mut usize),
}

impl Peak<'_> {
    fn get(&self) -> usize {
        match self {
            Peak::Own(p) => *p,
            Peak::Shared(p) => **p,
        }
    }

    fn raise(&mut self, to: usize) {
        let p = match self {
            Peak::Own(p) => p,
            Peak::Shared(p) => &mut **p,
        };
        if to > *p {
            *p = to;
        }
    }
}

/// A bump allocator over one caller-provided byte slice.
///
/// Allocations live as long as the arena's borrow `'a`; they are released all at once when the
/// arena (or the [`scope`](Arena::scope) they came from) goes away.
#[derive(Debug)]
pub struct Arena<'a> {
    /// Bytes not yet handed out (invariant 1).
    rest: &'a mut [u8],
    /// Bytes consumed from the root buffer's start, padding included.
    used: usize,
    /// Length of the root buffer.
    capacity: usize,
    /// Deepest `used` reached anywhere in this chain of scopes (invariant 4).
    peak: Peak<'a>,
}

impl<'a> Arena<'a> {
    /// An arena over all of `buf`. Nothing is written to `buf` here.
    pub fn new(buf: &'a mut [u8]) -> Self {
        let capacity = buf.len();
        Arena {
            rest: buf,
            used: 0,
            capacity,
            peak: Peak::Own(0),
        }
    }

    /// Length of the root buffer, in bytes.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Bytes consumed so far (padding included), counted from the root buffer's start. A child
    /// scope starts at its parent's value.
    pub fn used(&self) -> usize {
        self.used
    }

    /// Bytes still free.
    pub fn remaining(&self) -> usize {
        self.rest.len()
    }

    /// The most bytes that were ever in use at once, across this arena and all its scopes.
    pub fn high_water(&self) -> usize {
        self.peak.get()
    }

    /// Bytes usable by a plan: the free bytes after skipping to the next [`ARENA_ALIGN`]
    /// boundary of the real address.
    pub fn available_for_plan(&self) -> usize {
        let pad = pad_for(self.rest.as_ptr() as usize, ARENA_ALIGN);
        self.rest.len().saturating_sub(pad)
    }

    /// Check, before any work, that every allocation `plan` describes will succeed when made
    /// from this arena's current position in the plan's order and scopes.
    ///
    /// This holds even if the current position is not [`ARENA_ALIGN`]-aligned: the padding
    /// that a misaligned start needs is taken off `have`.
    ///
    /// # Errors
    /// [`Error::ArenaTooSmall`] with `need = plan.bytes()` and `have =`
    /// [`available_for_plan`](Arena::available_for_plan).
    pub fn check(&self, plan: &ArenaPlan) -> Result<(), Error> {
        let need = plan.bytes();
        let have = self.available_for_plan();
        if need > have {
            warn!("arena too small: need {} bytes, have {}", need, have);
            return Err(Error::ArenaTooSmall { need, have });
        }
        Ok(())
    }

    /// A child arena over the free remainder. What the child allocates is returned to this
    /// arena when the child (and everything allocated from it) goes out of scope; the shared
    /// high-water mark keeps the child's peak.
    pub fn scope(&mut self) -> Arena<'_> {
        let peak = match &mut self.peak {
            Peak::Own(p) => p,
            Peak::Shared(p) => &mut **p,
        };
        Arena {
            rest: &mut *self.rest,
            used: self.used,
            capacity: self.capacity,
            peak: Peak::Shared(peak),
        }
    }

    /// `count` elements of `T`, aligned to `align_of::<T>()`, with the bytes the buffer already
    /// held (see the module docs: valid but arbitrary values).
    ///
    /// A zero-length request consumes nothing (no padding either).
    ///
    /// # Errors
    /// [`Error::ArenaTooSmall`] if the padding plus `count * size_of::<T>()` bytes do not fit
    /// (`need` is the total the arena would have needed, `have` its capacity);
    /// [`ShapeError::Overflow`] if the byte count overflows `usize`;
    /// [`Error::InvalidParameter`] for a zero-sized `T`.
    pub fn alloc<T: Pod>(&mut self, count: usize) -> Result<&'a mut [T], Error> {
        self.alloc_aligned(count, core::mem::align_of::<T>())
    }

    /// Like [`alloc`](Arena::alloc), with the start aligned to `align` bytes (a power of two;
    /// values below `align_of::<T>()` are raised to it). Use [`ARENA_ALIGN`] or less if the
    /// buffer is part of an [`ArenaPlan`].
    ///
    /// # Errors
    /// As [`alloc`](Arena::alloc), plus [`Error::InvalidParameter`] if `align` is not a power
    /// of two.
    pub fn alloc_aligned<T: Pod>(
        &mut self,
        count: usize,
        align: usize,
    ) -> Result<&'a mut [T], Error> {
        let size = core::mem::size_of::<T>();
        if size == 0 {
            return Err(Error::InvalidParameter {
                what: "arena element type has zero size",
            });
        }
        if !align.is_power_of_two() {
            return Err(Error::InvalidParameter {
                what: "arena alignment must be a power of two",
            });
        }
        if count == 0 {
            return Ok(&mut []);
        }
        let align = align.max(core::mem::align_of::<T>());
        let bytes = count.checked_mul(size).ok_or(ShapeError::Overflow)?;
        let pad = pad_for(self.rest.as_ptr() as usize, align);
        let take = pad.checked_add(bytes).ok_or(ShapeError::Overflow)?;
        if take > self.rest.len() {
            return Err(Error::ArenaTooSmall {
                need: self.used.saturating_add(take),
                have: self.capacity,
            });
        }
        // `take <= rest.len()` was checked just above, so both splits are in bounds.
        let rest = core::mem::take(&mut self.rest);
        let (head, tail) = rest.split_at_mut(take);
        let (_padding, buf) = head.split_at_mut(pad);
        // Length and alignment are right by construction; a failure here would be a bug, but it
        // is still reported as an error rather than a panic.
        let typed = match bytemuck::try_cast_slice_mut::<u8, T>(buf) {
            Ok(t) => t,
            Err(_) => {
                // Put the bytes back so the arena stays usable.
                self.rest = tail;
                return Err(Error::InvalidParameter {
                    what: "arena cast failed (internal alignment bug)",
                });
            }
        };
        self.rest = tail;
        self.used += take;
        self.peak.raise(self.used);
        Ok(typed)
    }

    /// `count` elements of `T`, all zero.
    ///
    /// # Errors
    /// As [`alloc`](Arena::alloc).
    pub fn alloc_zeroed<T: Pod>(&mut self, count: usize) -> Result<&'a mut [T], Error> {
        let buf = self.alloc::<T>(count)?;
        buf.fill(T::zeroed());
        Ok(buf)
    }

    /// `count` elements of `T`, each set to `value`.
    ///
    /// # Errors
    /// As [`alloc`](Arena::alloc).
    pub fn alloc_filled<T: Pod>(&mut self, count: usize, value: T) -> Result<&'a mut [T], Error> {
        let buf = self.alloc::<T>(count)?;
        buf.fill(value);
        Ok(buf)
    }

    /// A copy of `src` in the arena.
    ///
    /// # Errors
    /// As [`alloc`](Arena::alloc).
    pub fn alloc_copy<T: Pod>(&mut self, src: &[T]) -> Result<&'a mut [T], Error> {
        let buf = self.alloc::<T>(src.len())?;
        buf.copy_from_slice(src);
        Ok(buf)
    }
}

/// The exact arena bytes for a sequence of buffers and scopes, computable at compile time.
///
/// A plan models an arena whose base is aligned to [`ARENA_ALIGN`]. [`with`](ArenaPlan::with)
/// and [`buffer`](ArenaPlan::buffer) add a buffer at the current end, padded to its alignment
/// exactly as [`Arena::alloc_aligned`] pads. A scope is planned the way it runs:
/// `parent.join(parent.child().with::<T>(n) ...)`: the child starts at the parent's end, and
/// joining keeps the parent's end but the deeper peak.
///
/// An invalid buffer (alignment not a power of two or above [`ARENA_ALIGN`]) or a size that
/// overflows `usize` poisons the plan: [`bytes`](ArenaPlan::bytes) is then `usize::MAX`, which
/// no arena satisfies, so [`Arena::check`] fails instead of anything panicking.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ArenaPlan {
    /// Offset of the next free byte, from the (aligned) base.
    end: usize,
    /// Deepest `end` reached, including joined children.
    peak: usize,
    /// Number of non-empty buffers planned (children included).
    buffers: usize,
    /// Set by an invalid buffer or an overflow.
    poisoned: bool,
}

impl Default for ArenaPlan {
    fn default() -> Self {
        Self::new()
    }
}

impl ArenaPlan {
    /// An empty plan.
    pub const fn new() -> Self {
        ArenaPlan {
            end: 0,
            peak: 0,
            buffers: 0,
            poisoned: false,
        }
    }

    /// Add `count` elements of `elem_size` bytes aligned to `align`. A zero-byte buffer adds
    /// nothing, matching [`Arena::alloc_aligned`].
    #[must_use]
    pub const fn buffer(self, count: usize, elem_size: usize, align: usize) -> Self {
        if self.poisoned {
            return self;
        }
        if !align.is_power_of_two() || align > ARENA_ALIGN {
            return self.poison();
        }
        let bytes = match count.checked_mul(elem_size) {
            Some(b) => b,
            None => return self.poison(),
        };
        if bytes == 0 {
            return self;
        }
        let start = match self.end.checked_add(pad_for(self.end, align)) {
            Some(s) => s,
            None => return self.poison(),
        };
        let end = match start.checked_add(bytes) {
            Some(e) => e,
            None => return self.poison(),
        };
        ArenaPlan {
            end,
            peak: if end > self.peak { end } else { self.peak },
            buffers: self.buffers + 1,
            poisoned: false,
        }
    }

    /// Add `count` elements of `T` at `T`'s natural alignment, matching [`Arena::alloc`].
    #[must_use]
    pub const fn with<T: Pod>(self, count: usize) -> Self {
        self.buffer(count, core::mem::size_of::<T>(), core::mem::align_of::<T>())
    }

    /// Add `count` elements of `T` aligned to `align`, matching [`Arena::alloc_aligned`].
    #[must_use]
    pub const fn with_aligned<T: Pod>(self, count: usize, align: usize) -> Self {
        let natural = core::mem::align_of::<T>();
        let align = if align > natural { align } else { natural };
        self.buffer(count, core::mem::size_of::<T>(), align)
    }

    /// A plan for a child scope: starts where this plan ends. Build it, then
    /// [`join`](ArenaPlan::join) it back.
    #[must_use]
    pub const fn child(&self) -> Self {
        ArenaPlan {
            end: self.end,
            peak: self.end,
            buffers: 0,
            poisoned: self.poisoned,
        }
    }

    /// This plan after the child scope `child` (made with [`child`](ArenaPlan::child)) has
    /// run and released its buffers: same end, peak at least the child's.
    #[must_use]
    pub const fn join(self, child: ArenaPlan) -> Self {
        if self.poisoned || child.poisoned {
            return self.poison();
        }
        ArenaPlan {
            end: self.end,
            peak: if child.peak > self.peak {
                child.peak
            } else {
                self.peak
            },
            buffers: self.buffers + child.buffers,
            poisoned: false,
        }
    }

    /// Peak bytes the planned sequence needs from an [`ARENA_ALIGN`]-aligned base, padding
    /// included; `usize::MAX` if the plan is poisoned.
    pub const fn bytes(&self) -> usize {
        if self.poisoned {
            usize::MAX
        } else {
            self.peak
        }
    }

    /// Bytes in use at the plan's current point (after the last buffer, outside any child).
    pub const fn end(&self) -> usize {
        if self.poisoned {
            usize::MAX
        } else {
            self.end
        }
    }

    /// Number of non-empty buffers planned, children included.
    pub const fn buffers(&self) -> usize {
        self.buffers
    }

    /// True if an invalid buffer or an overflow poisoned the plan.
    pub const fn is_poisoned(&self) -> bool {
        self.poisoned
    }

    const fn poison(self) -> Self {
        ArenaPlan {
            poisoned: true,
            ..self
        }
    }
}

/// `N` bytes aligned to [`ARENA_ALIGN`], for arenas in a `static` or on the stack.
///
/// ```
/// use adr_mvs_kernel::arena::{AlignedBytes, Arena};
/// static mut _ARENA: AlignedBytes<4096> = AlignedBytes::new();
/// let mut buf = AlignedBytes::<256>::new();
/// let arena = Arena::new(buf.as_mut_slice());
/// assert_eq!(arena.available_for_plan(), 256);
/// ```
#[repr(C, align(16))]
#[derive(Debug, Clone)]
pub struct AlignedBytes<const N: usize>(pub [u8; N]);

// The attribute above must agree with the constant the plans assume.
const _: () = assert!(core::mem::align_of::<AlignedBytes<1>>() == ARENA_ALIGN);

impl<const N: usize> AlignedBytes<N> {
    /// `N` zero bytes.
    pub const fn new() -> Self {
        AlignedBytes([0; N])
    }

    /// The bytes, for [`Arena::new`].
    pub fn as_mut_slice(&mut self) -> &mut [u8] {
        &mut self.0
    }

    /// The bytes, read-only.
    pub fn as_slice(&self) -> &[u8] {
        &self.0
    }
}

impl<const N: usize> Default for AlignedBytes<N> {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn pad_for_rounds_up_to_power_of_two() {
        assert_eq!(pad_for(0, 16), 0);
        assert_eq!(pad_for(1, 16), 15);
        assert_eq!(pad_for(17, 4), 3);
        assert_eq!(pad_for(usize::MAX, 2), 1);
    }

    #[test]
    fn scope_returns_bytes_and_keeps_peak() {
        let mut buf = AlignedBytes::<64>::new();
        let mut arena = Arena::new(buf.as_mut_slice());
        let _a = arena.alloc::<u8>(8).unwrap();
        {
            let mut s = arena.scope();
            let _b = s.alloc::<u32>(4).unwrap();
            assert_eq!(s.used(), 24);
        }
        assert_eq!(arena.used(), 8);
        assert_eq!(arena.high_water(), 24);
    }
}
