//! Reading the PyTorch twin's golden vectors (`tests/golden/`, see its README) for the
//! kernel-against-twin suites: files, tensors, cameras, the seeded weights as a kernel blob,
//! and the error figures every comparison reports.

use crate::AlignedBuf;
use adr_mvs_kernel::blob::ModelConfig;
use adr_mvs_kernel::geometry::{Camera, Mat3, Mat3d, Vec3d};
use adr_mvs_kernel::weights::DType;
use adr_mvs_quantize::{write_blob, TensorSpec};
use safetensors::{Dtype, SafeTensors};
use std::path::PathBuf;

/// The golden folder, `tests/golden/`.
pub fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("golden")
}

/// One golden safetensors file, in memory.
pub struct GoldenFile {
    what: String,
    bytes: Vec<u8>,
}

/// One weight tensor as (name, shape, values).
pub type Spec = (String, Vec<usize>, Vec<f32>);

impl GoldenFile {
    /// Load `tests/golden/<file>`.
    pub fn load(file: &str) -> Self {
        let path = golden_dir().join(file);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        GoldenFile {
            what: file.to_string(),
            bytes,
        }
    }

    /// The file's name inside `tests/golden/`.
    pub fn name(&self) -> &str {
        &self.what
    }

    /// The parsed file.
    pub fn tensors(&self) -> SafeTensors<'_> {
        SafeTensors::deserialize(&self.bytes).expect("golden file parses")
    }

    /// An f32 tensor's values and shape.
    pub fn f32(&self, name: &str) -> (Vec<f32>, Vec<usize>) {
        let st = self.tensors();
        let t = st
            .tensor(name)
            .unwrap_or_else(|e| panic!("{}: {name}: {e}", self.what));
        assert_eq!(t.dtype(), Dtype::F32, "{}: {name} dtype", self.what);
        let v = t
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        (v, t.shape().to_vec())
    }

    /// An f32 tensor's values.
    pub fn v(&self, name: &str) -> Vec<f32> {
        self.f32(name).0
    }

    /// The first value of an f32 tensor.
    pub fn scalar(&self, name: &str) -> f32 {
        self.v(name)[0]
    }

    /// An f64 tensor's values.
    pub fn f64(&self, name: &str) -> Vec<f64> {
        let st = self.tensors();
        let t = st
            .tensor(name)
            .unwrap_or_else(|e| panic!("{}: {name}: {e}", self.what));
        assert_eq!(t.dtype(), Dtype::F64, "{}: {name} dtype", self.what);
        t.data()
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
            .collect()
    }

    /// View `view`'s camera at half resolution (K scaled corner-aligned by 0.5, as the twin).
    pub fn half_camera(&self, view: usize) -> Camera {
        let k = self.v("input.intrinsics");
        let t = self.f64("input.extrinsics");
        let k: Mat3 = std::array::from_fn(|r| std::array::from_fn(|c| k[view * 9 + r * 3 + c]));
        let t = &t[view * 16..view * 16 + 16];
        let rot: Mat3d = std::array::from_fn(|r| std::array::from_fn(|c| t[r * 4 + c]));
        let trans: Vec3d = std::array::from_fn(|r| t[r * 4 + 3]);
        Camera::from_matrices(&k, rot, trans)
            .and_then(|c| c.scaled(0.5))
            .unwrap()
    }
}

/// Every tensor of the weights file `file`, sorted by name.
pub fn weight_specs(file: &str) -> Vec<Spec> {
    let st = GoldenFile::load(file);
    let mut names: Vec<String> = st
        .tensors()
        .names()
        .into_iter()
        .map(str::to_string)
        .collect();
    names.sort();
    names
        .into_iter()
        .map(|n| {
            let (v, s) = st.f32(&n);
            (n, s, v)
        })
        .collect()
}

/// A kernel blob of `specs` under `config`: layer weights in `weight_dtype`, biases and
/// layer-norm parameters in `bias_dtype`.
pub fn make_blob(
    config: &ModelConfig,
    specs: &[Spec],
    weight_dtype: DType,
    bias_dtype: DType,
) -> AlignedBuf {
    let tensors: Vec<TensorSpec<'_>> = specs
        .iter()
        .map(|(n, s, v)| {
            let dtype = if n.ends_with(".bias") || n.contains(".norm.") {
                bias_dtype
            } else {
                weight_dtype
            };
            TensorSpec::new(n, s, v, dtype)
        })
        .collect();
    AlignedBuf::new(&write_blob(config, &tensors).unwrap())
}

/// (relative L2 error, max abs error) of `got` against `want`; infinite if either holds a
/// non-finite value.
pub fn errors(got: &[f32], want: &[f32]) -> (f64, f64) {
    assert_eq!(got.len(), want.len());
    let (mut num, mut den, mut max_abs) = (0.0f64, 0.0f64, 0.0f64);
    for (&g, &w) in got.iter().zip(want) {
        if !(g.is_finite() && w.is_finite()) {
            return (f64::INFINITY, f64::INFINITY);
        }
        let e = f64::from(g) - f64::from(w);
        num += e * e;
        den += f64::from(w) * f64::from(w);
        max_abs = max_abs.max(e.abs());
    }
    ((num / den.max(1e-300)).sqrt(), max_abs)
}

/// The golden name of stage `k`'s current depth (the prior for stage 1).
pub fn d_cur_name(k: usize) -> String {
    if k == 1 {
        "prior.depth".to_string()
    } else {
        format!("stage{}.depth", k - 1)
    }
}
