//! Fuzz `Blob::parse`: any input must give `Ok` or a typed `Err`, never a panic, and a blob
//! that parses must have every tensor view in bounds and readable.
//!
//! Each input is tried twice: as given (so the CRC check is exercised), and with its CRC field
//! recomputed (so mutations reach the structural validation behind the checksum).
#![no_main]

use adr_mvs_kernel::blob::{write_checksum, Blob};
use libfuzzer_sys::fuzz_target;

/// Parse `bytes` and, if that succeeds, read every weight through every view.
fn parse_and_walk(bytes: &[u8]) {
    let Ok(blob) = Blob::parse(bytes) else {
        return;
    };
    let lo = bytes.as_ptr() as usize;
    let hi = lo + bytes.len();
    let mut seen = 0;
    for t in blob.tensors() {
        seen += 1;
        let n: usize = t.shape().iter().product();
        let w = t.weights();
        assert_eq!(w.len(), n);
        let d = t.data_bytes();
        let p = d.as_ptr() as usize;
        assert!(p >= lo && p + d.len() <= hi);
        let mut acc = 0.0f32;
        for i in 0..n {
            let v = w.get(i).expect("in range");
            assert!(v.is_finite());
            acc += v;
        }
        std::hint::black_box(acc);
        assert_eq!(blob.tensor(t.name()).map(|u| u.index()), Some(t.index()));
    }
    assert_eq!(seen, blob.len());
}

fuzz_target!(|data: &[u8]| {
    // A 16-aligned copy: libFuzzer's buffer alignment is not something to rely on.
    let mut storage = vec![0u128; data.len().div_ceil(16)];
    let aligned = &mut bytemuck::cast_slice_mut::<u128, u8>(&mut storage)[..data.len()];
    aligned.copy_from_slice(data);
    parse_and_walk(aligned);
    if write_checksum(aligned).is_ok() {
        parse_and_walk(aligned);
    }
});
