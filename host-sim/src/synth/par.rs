//! Row-parallel loops over image-shaped buffers (std::thread::scope, no dependencies).
//!
//! Each row is computed by a pure function of its index, so results do not depend on the
//! thread count.

/// Threads to use: the machine's parallelism, at most 8.
pub fn threads() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .clamp(1, 8)
}

/// Calls `f(row, row_slice)` for every `width`-long row of `out`, rows split over threads.
pub fn for_rows<T: Send>(out: &mut [T], width: usize, f: impl Fn(usize, &mut [T]) + Sync) {
    if width == 0 || out.is_empty() {
        return;
    }
    let rows = out.len() / width;
    let per = rows.div_ceil(threads()).max(1);
    let f = &f;
    std::thread::scope(|s| {
        for (chunk, block) in out.chunks_mut(per * width).enumerate() {
            s.spawn(move || {
                for (i, row) in block.chunks_mut(width).enumerate() {
                    f(chunk * per + i, row);
                }
            });
        }
    });
}
