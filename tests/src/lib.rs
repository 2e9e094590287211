//! Shared helpers for the workspace integration tests in `tests/tests/`.
//!
//! - [`Rng`]: seeded SplitMix64 for reproducible inputs.
//! - [`AlignedBuf`]: a byte buffer at a chosen alignment offset (blobs need a 4-aligned base;
//!   a `Vec<u8>` guarantees only 1).
//! - [`sample_specs`] / [`sample_blob`]: a small valid blob with all three dtypes.
//! - [`walk_blob`]: read every weight of every tensor of a parsed blob and check the views.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

pub mod golden;

use adr_mvs_kernel::blob::{Blob, ModelConfig};
use adr_mvs_kernel::weights::DType;
use adr_mvs_quantize::{write_blob, TensorSpec};

// The seeded generator is the kernel tests' one, so every suite draws inputs the same way.
#[path = "../../kernel/tests/common/mod.rs"]
mod kernel_common;
pub use kernel_common::Rng;

/// Bytes placed at `start ≡ offset (mod 16)` inside an over-allocated `Vec`, so a test can pick
/// the exact alignment of the slice it hands to the kernel, with no `unsafe`.
pub struct AlignedBuf {
    storage: Vec<u8>,
    start: usize,
    len: usize,
}

impl AlignedBuf {
    /// A copy of `bytes` whose first byte's address is `offset` mod 16.
    pub fn with_offset(bytes: &[u8], offset: usize) -> Self {
        let mut storage = vec![0u8; bytes.len() + 32];
        let addr = storage.as_ptr() as usize;
        let start = (16 - addr % 16) % 16 + offset % 16;
        storage[start..start + bytes.len()].copy_from_slice(bytes);
        AlignedBuf {
            storage,
            start,
            len: bytes.len(),
        }
    }

    /// A 16-aligned copy of `bytes`.
    pub fn new(bytes: &[u8]) -> Self {
        Self::with_offset(bytes, 0)
    }

    /// The bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.storage[self.start..self.start + self.len]
    }

    /// The bytes, mutable.
    pub fn bytes_mut(&mut self) -> &mut [u8] {
        &mut self.storage[self.start..self.start + self.len]
    }
}

/// Owned tensor for [`sample_specs`].
pub struct OwnedSpec {
    /// Name.
    pub name: String,
    /// Shape.
    pub shape: Vec<usize>,
    /// f32 values.
    pub data: Vec<f32>,
    /// Storage dtype.
    pub dtype: DType,
}

impl OwnedSpec {
    /// Borrow as a writer spec.
    pub fn spec(&self) -> TensorSpec<'_> {
        TensorSpec::new(&self.name, &self.shape, &self.data, self.dtype)
    }
}

/// A handful of tensors of every dtype and awkward shapes (odd lengths, rank 1 to 5).
pub fn sample_specs(seed: u64) -> Vec<OwnedSpec> {
    let mut rng = Rng::new(seed);
    let list: [(&str, &[usize], DType); 7] = [
        ("feature.conv0.weight", &[8, 3, 3, 3], DType::F32),
        ("feature.conv0.bias", &[8], DType::F32),
        ("drp.mfe.dw.weight", &[5, 1, 3, 3], DType::F16),
        ("drp.mfe.dw.bias", &[5], DType::F16),
        ("unet.conv3d.0.weight", &[4, 9, 3, 1, 1], DType::I8),
        ("ndr.head.weight", &[1, 7], DType::I8),
        ("view.w", &[3, 1], DType::I8),
    ];
    list.iter()
        .map(|&(name, shape, dtype)| {
            let n = shape.iter().product();
            OwnedSpec {
                name: name.to_string(),
                shape: shape.to_vec(),
                data: rng.vec(n, -2.0, 2.0),
                dtype,
            }
        })
        .collect()
}

/// The written blob for [`sample_specs`] with the paper config.
pub fn sample_blob(seed: u64) -> Vec<u8> {
    let owned = sample_specs(seed);
    let specs: Vec<_> = owned.iter().map(OwnedSpec::spec).collect();
    write_blob(&ModelConfig::PAPER, &specs).expect("sample specs are valid")
}

/// Read every weight of every tensor and check that each view is consistent with the table and
/// lies inside the blob. Returns the sum of all dequantised weights (so the reads are used).
pub fn walk_blob(blob: &Blob<'_>) -> f64 {
    let bytes = blob.as_bytes();
    let lo = bytes.as_ptr() as usize;
    let hi = lo + bytes.len();
    let mut sum = 0.0f64;
    let mut n = 0;
    for t in blob.tensors() {
        n += 1;
        let shape = t.shape();
        assert!(!shape.is_empty() && shape.len() <= 5);
        let elements: usize = shape.iter().product();
        let w = t.weights();
        assert_eq!(w.len(), elements, "{}", t.name());
        assert_eq!(w.dtype(), t.dtype());
        let data = t.data_bytes();
        assert_eq!(data.len(), elements * t.dtype().size());
        let p = data.as_ptr() as usize;
        assert!(p >= lo && p + data.len() <= hi, "data outside the blob");
        assert_eq!(t.data_offset(), p - lo);
        if t.dtype() == DType::I8 {
            assert_eq!(t.scales().len(), shape[0]);
            let s = t.scales().as_ptr() as usize;
            assert!(s >= lo && s + 4 * t.scales().len() <= hi, "scales outside");
            assert!(t.scales().iter().all(|s| s.is_finite() && *s > 0.0));
        } else {
            assert!(t.scales().is_empty());
        }
        for i in 0..elements {
            let v = w.get(i).expect("in range");
            assert!(v.is_finite(), "{}[{i}] = {v}", t.name());
            sum += f64::from(v);
        }
        assert!(w.get(elements).is_none());
        assert_eq!(blob.tensor(t.name()).map(|u| u.index()), Some(t.index()));
    }
    assert_eq!(n, blob.len());
    sum
}
