//! Reading the PyTorch twin's float export: safetensors, f32, BatchNorm folded, the config
//! block's integers in the metadata (`train/adrmvs/export.py`, `docs/architecture.md` sec. 3).
//!
//! Everything a garbled or foreign file can get wrong is a typed [`ReadError`] naming the
//! tensor or metadata key; nothing here panics on input.

use adr_mvs_kernel::blob::{Architecture, ModelConfig, MAX_RANK, NAME_LEN};
use adr_mvs_kernel::error::BlobError;
use safetensors::{Dtype, SafeTensors};
use std::collections::HashMap;
use std::fmt;

/// The `format` metadata value of the twin's float export.
pub const FLOAT_FORMAT: &str = "adrmvs-float-v1";

/// Metadata keys holding the config block's integers, in block order.
pub const CONFIG_KEYS: [&str; 8] = [
    "architecture",
    "feature_channels",
    "drp_channels",
    "unet_base_channels",
    "candidates0",
    "candidates1",
    "candidates2",
    "ndr_channels",
];

/// The twin's ablation switches and the value of the full model (the only one the kernel
/// runs); a missing switch means the full model, as in the twin's `config_from_metadata`.
pub const FULL_MODEL_SWITCHES: [(&str, &str); 3] =
    [("use_drp", "1"), ("aggregation", "nca"), ("use_ndr", "1")];

/// One float tensor of the export.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatTensor {
    /// Name, identical to the blob tensor name.
    pub name: String,
    /// Shape, output channels first.
    pub shape: Vec<usize>,
    /// Row-major values.
    pub data: Vec<f32>,
}

/// A whole export: the config from the metadata and the tensors in file (data-offset) order.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatModel {
    /// The network configuration.
    pub config: ModelConfig,
    /// The tensors, in the order their data appears in the file.
    pub tensors: Vec<FloatTensor>,
}

impl FloatModel {
    /// The tensor named `name`, if any.
    pub fn tensor(&self, name: &str) -> Option<&FloatTensor> {
        self.tensors.iter().find(|t| t.name == name)
    }
}

/// Why an export could not be read.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum ReadError {
    /// The bytes are not a valid safetensors file (truncated, garbled header, bad offsets).
    Safetensors {
        /// The safetensors crate's description.
        message: String,
    },
    /// The file has no `__metadata__` block at all.
    NoMetadata,
    /// A required metadata key is absent.
    MissingKey {
        /// The key.
        key: &'static str,
    },
    /// A metadata value is not what the key needs (not a decimal integer, out of range, an
    /// unknown architecture code).
    BadValue {
        /// The key.
        key: &'static str,
        /// The value found.
        value: String,
        /// What was expected.
        why: String,
    },
    /// The `format` key names a format other than [`FLOAT_FORMAT`].
    UnknownFormat {
        /// The value found.
        got: String,
    },
    /// An ablation switch is set to something other than the full model.
    Ablation {
        /// The switch.
        key: &'static str,
        /// The value found.
        value: String,
    },
    /// A tensor is not float32.
    DType {
        /// Tensor name.
        name: String,
        /// The dtype found (safetensors spelling).
        dtype: String,
    },
    /// A tensor's rank is 0 or above the blob's 5, or a dimension is zero.
    Shape {
        /// Tensor name.
        name: String,
        /// The shape found.
        shape: Vec<usize>,
    },
    /// A name is longer than the blob's name field.
    NameTooLong {
        /// Tensor name.
        name: String,
    },
    /// A name is empty or contains NUL (the blob pads names with NUL).
    BadName {
        /// Tensor name.
        name: String,
    },
    /// A name appears twice in the header.
    DuplicateName {
        /// Tensor name.
        name: String,
    },
    /// A value is NaN or infinite.
    NonFinite {
        /// Tensor name.
        name: String,
        /// Index of the first bad value.
        index: usize,
    },
}

impl fmt::Display for ReadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReadError::Safetensors { message } => {
                write!(f, "not a valid safetensors file: {message}")
            }
            ReadError::NoMetadata => write!(
                f,
                "safetensors file has no __metadata__ (expected the twin's export, format={FLOAT_FORMAT})"
            ),
            ReadError::MissingKey { key } => write!(f, "metadata key {key:?} is missing"),
            ReadError::BadValue { key, value, why } => {
                write!(f, "metadata key {key:?} = {value:?}: {why}")
            }
            ReadError::UnknownFormat { got } => write!(
                f,
                "metadata format = {got:?}: this tool reads {FLOAT_FORMAT:?} only"
            ),
            ReadError::Ablation { key, value } => write!(
                f,
                "metadata {key} = {value:?}: an ablation export; the kernel runs only the full model"
            ),
            ReadError::DType { name, dtype } => {
                write!(f, "tensor {name:?} is {dtype}; the export must be F32")
            }
            ReadError::Shape { name, shape } => write!(
                f,
                "tensor {name:?}: shape {shape:?} needs 1..={MAX_RANK} dimensions, each >= 1"
            ),
            ReadError::NameTooLong { name } => write!(
                f,
                "tensor name {name:?} is {} bytes; the blob allows at most {NAME_LEN}",
                name.len()
            ),
            ReadError::BadName { name } => {
                write!(f, "tensor name {name:?} is empty or contains NUL")
            }
            ReadError::DuplicateName { name } => {
                write!(f, "tensor name {name:?} appears twice in the header")
            }
            ReadError::NonFinite { name, index } => {
                write!(f, "tensor {name:?}: value {index} is NaN or infinite")
            }
        }
    }
}

impl std::error::Error for ReadError {}

/// The config from the export's metadata.
///
/// # Errors
/// [`ReadError::UnknownFormat`] / [`ReadError::MissingKey`] for `format`, then the first
/// missing or garbled config key, an out-of-range value (the kernel's own range check), and a
/// non-default ablation switch.
pub fn config_from_metadata(md: &HashMap<String, String>) -> Result<ModelConfig, ReadError> {
    let format = md
        .get("format")
        .ok_or(ReadError::MissingKey { key: "format" })?;
    if format != FLOAT_FORMAT {
        return Err(ReadError::UnknownFormat {
            got: format.clone(),
        });
    }
    let mut values = [0usize; CONFIG_KEYS.len()];
    for (slot, key) in values.iter_mut().zip(CONFIG_KEYS) {
        let raw = md.get(key).ok_or(ReadError::MissingKey { key })?;
        *slot = raw
            .parse::<u32>()
            .ok()
            .map(|v| v as usize)
            .ok_or_else(|| ReadError::BadValue {
                key,
                value: raw.clone(),
                why: "not a decimal u32".into(),
            })?;
    }
    let bad = |key: &'static str, why: String| ReadError::BadValue {
        key,
        value: md.get(key).cloned().unwrap_or_default(),
        why,
    };
    let [arch, feature, drp, unet, c0, c1, c2, ndr] = values;
    let architecture = u32::try_from(arch)
        .ok()
        .and_then(Architecture::from_code)
        .ok_or_else(|| bad("architecture", "0 (paper) or 1 (edge)".into()))?;
    let config = ModelConfig {
        architecture,
        feature_channels: feature,
        drp_channels: drp,
        unet_base_channels: unet,
        candidates: [c0, c1, c2],
        ndr_channels: ndr,
        volumes: adr_mvs_kernel::ops::volume::VolumeFormat::F32,
    };
    if let Err(e) = config.validate() {
        let key = match e {
            BlobError::BadConfig {
                field: "candidates",
            } => {
                // Name the first candidate key out of range.
                CONFIG_KEYS[4..7]
                    .iter()
                    .zip(config.candidates)
                    .find(|&(_, c)| !(2..=adr_mvs_kernel::blob::MAX_CANDIDATES).contains(&c))
                    .map_or("candidates0", |(k, _)| k)
            }
            BlobError::BadConfig { field } => CONFIG_KEYS
                .iter()
                .copied()
                .find(|k| *k == field)
                .unwrap_or("architecture"),
            _ => "architecture",
        };
        return Err(bad(key, format!("out of the blob's range ({e})")));
    }
    for (key, full) in FULL_MODEL_SWITCHES {
        if let Some(v) = md.get(key).filter(|v| v.as_str() != full) {
            return Err(ReadError::Ablation {
                key,
                value: v.clone(),
            });
        }
    }
    Ok(config)
}

/// Top-level keys of the JSON header in file order, duplicates kept; `None` if the header
/// cannot be read this way (the safetensors parser then reports why).
fn header_keys(bytes: &[u8]) -> Option<Vec<String>> {
    struct Keys(Vec<String>);
    struct KeysVisitor;
    impl<'de> serde::de::Visitor<'de> for KeysVisitor {
        type Value = Keys;
        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("a JSON object")
        }
        fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<Keys, A::Error> {
            let mut keys = Vec::new();
            while let Some(k) = map.next_key::<String>()? {
                map.next_value::<serde::de::IgnoredAny>()?;
                keys.push(k);
            }
            Ok(Keys(keys))
        }
    }
    impl<'de> serde::Deserialize<'de> for Keys {
        fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Keys, D::Error> {
            d.deserialize_map(KeysVisitor)
        }
    }
    let len_bytes: [u8; 8] = bytes.get(..8)?.try_into().ok()?;
    let n = usize::try_from(u64::from_le_bytes(len_bytes)).ok()?;
    let header = bytes.get(8..8usize.checked_add(n)?)?;
    serde_json::from_slice::<Keys>(header).ok().map(|k| k.0)
}

/// Check a tensor name against the blob's name rules.
pub fn check_name(name: &str) -> Result<(), ReadError> {
    if name.is_empty() || name.contains('\0') {
        return Err(ReadError::BadName { name: name.into() });
    }
    if name.len() > NAME_LEN {
        return Err(ReadError::NameTooLong { name: name.into() });
    }
    Ok(())
}

/// Parse a safetensors export from its bytes.
///
/// # Errors
/// Duplicate names (checked on the raw header), then any safetensors parse error, then the
/// metadata ([`config_from_metadata`]), then per tensor in file order: name, dtype, shape,
/// finite values.
pub fn read_export(bytes: &[u8]) -> Result<FloatModel, ReadError> {
    if let Some(keys) = header_keys(bytes) {
        for (i, k) in keys.iter().enumerate() {
            if keys[..i].contains(k) {
                return Err(ReadError::DuplicateName { name: k.clone() });
            }
        }
    }
    let safe = |e: safetensors::SafeTensorError| ReadError::Safetensors {
        message: e.to_string(),
    };
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(safe)?;
    let md = header.metadata().as_ref().ok_or(ReadError::NoMetadata)?;
    let config = config_from_metadata(md)?;
    let st = SafeTensors::deserialize(bytes).map_err(safe)?;

    let mut tensors = Vec::with_capacity(st.len());
    for name in header.offset_keys() {
        check_name(&name)?;
        let view = st.tensor(&name).map_err(safe)?;
        if view.dtype() != Dtype::F32 {
            return Err(ReadError::DType {
                name,
                dtype: format!("{:?}", view.dtype()),
            });
        }
        let shape = view.shape().to_vec();
        if shape.is_empty() || shape.len() > MAX_RANK || shape.contains(&0) {
            return Err(ReadError::Shape { name, shape });
        }
        let data: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        if let Some(index) = data.iter().position(|v| !v.is_finite()) {
            return Err(ReadError::NonFinite { name, index });
        }
        tensors.push(FloatTensor { name, shape, data });
    }
    Ok(FloatModel { config, tensors })
}

/// Metadata the twin writes for `config` (full model), for tests and tools that build
/// exports in Rust.
pub fn metadata_for(config: &ModelConfig) -> HashMap<String, String> {
    let values = [
        config.architecture.code() as usize,
        config.feature_channels,
        config.drp_channels,
        config.unet_base_channels,
        config.candidates[0],
        config.candidates[1],
        config.candidates[2],
        config.ndr_channels,
    ];
    let mut md: HashMap<String, String> = CONFIG_KEYS
        .iter()
        .zip(values)
        .map(|(k, v)| ((*k).to_string(), v.to_string()))
        .collect();
    md.insert("format".into(), FLOAT_FORMAT.into());
    for (k, v) in FULL_MODEL_SWITCHES {
        md.insert(k.into(), v.into());
    }
    md
}
