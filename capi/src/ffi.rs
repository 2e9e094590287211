//! Raw pointers from C into Rust references: the only `unsafe` of the crate besides the
//! `extern "C"` functions' own contracts. Null and misaligned pointers are refused with a
//! status; the length behind a pointer is the caller's promise.

use crate::AdrStatus;
use core::mem::{align_of, size_of};

/// Refuses null and misaligned pointers and byte lengths beyond `isize::MAX`.
fn check<T>(ptr: *const T, len: usize) -> Result<(), AdrStatus> {
    if ptr.is_null() {
        return Err(AdrStatus::NullPointer);
    }
    if !(ptr as usize).is_multiple_of(align_of::<T>()) {
        return Err(AdrStatus::Misaligned);
    }
    match len.checked_mul(size_of::<T>()) {
        Some(bytes) if bytes <= isize::MAX as usize => Ok(()),
        _ => Err(AdrStatus::BadArgument),
    }
}

/// `len` elements at `ptr` as a shared slice (for `len == 0` an empty slice, at `ptr` when
/// that is a valid address, so a zero-length blob reads as truncated, not misaligned).
///
/// # Safety
/// Unless `len == 0`, `ptr` must point at `len` initialised `T`s that nothing writes while
/// the slice lives.
pub(crate) unsafe fn slice<'a, T>(ptr: *const T, len: usize) -> Result<&'a [T], AdrStatus> {
    if len == 0 && check(ptr, 0).is_err() {
        return Ok(&[]);
    }
    check(ptr, len)?;
    // SAFETY: non-null and aligned (checked above), `len * size_of::<T>() <= isize::MAX`
    // (checked above), and `len` initialised elements that are not written meanwhile: this
    // function's contract.
    Ok(unsafe { core::slice::from_raw_parts(ptr, len) })
}

/// `len` elements at `ptr` as a mutable slice (empty for `len == 0`).
///
/// # Safety
/// Unless `len == 0`, `ptr` must point at `len` initialised, writable `T`s that nothing else
/// reads or writes while the slice lives.
pub(crate) unsafe fn slice_mut<'a, T>(ptr: *mut T, len: usize) -> Result<&'a mut [T], AdrStatus> {
    if len == 0 {
        return Ok(&mut []);
    }
    check(ptr.cast_const(), len)?;
    // SAFETY: non-null, aligned and not too long (checked above); exclusive access to `len`
    // initialised elements: this function's contract.
    Ok(unsafe { core::slice::from_raw_parts_mut(ptr, len) })
}

/// One writable `T` at `ptr`.
///
/// # Safety
/// `ptr` must point at one initialised, writable `T` that nothing else accesses meanwhile.
pub(crate) unsafe fn out_ref<'a, T>(ptr: *mut T) -> Result<&'a mut T, AdrStatus> {
    check(ptr.cast_const(), 1)?;
    // SAFETY: non-null and aligned (checked above); exclusive and initialised: the contract.
    Ok(unsafe { &mut *ptr })
}

/// One readable `T` behind a C pointer.
pub(crate) trait Checked<T> {
    /// The value at the pointer.
    ///
    /// # Safety
    /// The pointer must point at one initialised `T` that nothing writes meanwhile.
    unsafe fn checked<'a>(self) -> Result<&'a T, AdrStatus>;
}

impl<T> Checked<T> for *const T {
    unsafe fn checked<'a>(self) -> Result<&'a T, AdrStatus> {
        check(self, 1)?;
        // SAFETY: non-null and aligned (checked above); initialised and not written
        // meanwhile: the contract.
        Ok(unsafe { &*self })
    }
}
