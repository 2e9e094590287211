//! A bump splitter over the arena, standing in until the kernel's arena module is merged:
//! it hands out disjoint, aligned typed slices and records how many bytes a check used.

/// Disjoint typed slices carved from one byte buffer, front to back.
pub struct Scratch<'a> {
    rest: &'a mut [u8],
    capacity: usize,
}

impl<'a> Scratch<'a> {
    /// A splitter over `buf`.
    pub fn new(buf: &'a mut [u8]) -> Self {
        let capacity = buf.len();
        Scratch {
            rest: buf,
            capacity,
        }
    }

    /// `n` f32 values (contents unspecified: callers write before reading), or `None` if the
    /// arena is exhausted.
    pub fn take_f32(&mut self, n: usize) -> Option<&'a mut [f32]> {
        let buf = core::mem::take(&mut self.rest);
        let pad = buf.as_ptr().align_offset(core::mem::align_of::<f32>());
        let bytes = n.checked_mul(4)?;
        if pad.checked_add(bytes)? > buf.len() {
            self.rest = buf;
            return None;
        }
        let (_, aligned) = buf.split_at_mut(pad);
        let (head, tail) = aligned.split_at_mut(bytes);
        self.rest = tail;
        bytemuck::try_cast_slice_mut(head).ok()
    }

    /// Bytes handed out so far (alignment padding included).
    pub fn used(&self) -> usize {
        self.capacity - self.rest.len()
    }
}
