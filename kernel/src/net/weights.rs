//! Binding a parsed [`Blob`] to the network: every tensor the FPN, the view-weight net and the
//! three DRPs need, looked up by its export name (docs/architecture.md sec. 3) and checked
//! against the shapes the blob's [`ModelConfig`] implies.
//!
//! Binding allocates nothing: the result is a set of fixed-size structs of zero-copy
//! [`Weights`] views and `&[f32]` bias slices into the blob. Weights may be any blob dtype;
//! biases and layer-norm parameters must be f32 (the operators take them as `&[f32]`).

use crate::blob::{Architecture, Blob, ModelConfig, Tensor, MAX_RANK};
use crate::error::{ModelError, Result, TensorPart};
use crate::weights::{DType, Weights};

/// Stages of the cascade (fixed by the architecture).
pub const STAGES: usize = 3;
/// Channels of the view-weight net's hidden layers (`1 -> 16 -> 8 -> 1`, both configs).
pub const VIEW_WEIGHT_CHANNELS: [usize; 2] = [16, 8];
/// DPM MLP expansion: hidden width `DPM_MLP_RATIO * C_r`.
pub const DPM_MLP_RATIO: usize = 2;
/// Convolutions of the FPN's three blocks, in order: conv0.{0,1}, conv1.{0,1,2},
/// conv2.{0,1,2}.
pub const FPN_BLOCK_CONVS: usize = 8;

/// One layer's parameters: the weight tensor and, if the layer has one, its bias.
#[derive(Debug, Clone, Copy)]
pub struct Layer<'a> {
    /// Weights in the operator's layout (output-channel major).
    pub weights: Weights<'a>,
    /// Bias, one per output channel (`None` for the bias-free layers).
    pub bias: Option<&'a [f32]>,
}

/// A layer norm's affine parameters.
#[derive(Debug, Clone, Copy)]
pub struct NormParams<'a> {
    /// Scale, one per channel.
    pub gamma: &'a [f32],
    /// Shift, one per channel.
    pub beta: &'a [f32],
}

/// The FPN's half-resolution head (`fpn.*`).
#[derive(Debug, Clone, Copy)]
pub struct FpnWeights<'a> {
    /// `fpn.conv0.0`, `conv0.1`, `conv1.0..2`, `conv2.0..2` (conv + folded BN, ReLU).
    pub convs: [Layer<'a>; FPN_BLOCK_CONVS],
    /// `fpn.inner1`: 1x1 `2b -> 4b` with bias.
    pub inner1: Layer<'a>,
    /// `fpn.out2`: 3x3 `4b -> 2b`, no bias.
    pub out2: Layer<'a>,
    /// FPN base width `b = feature_channels / 2`.
    pub base: usize,
}

/// The pixel-wise view-weight net (`view_weight.conv{0,1,2}`), 1x1x1 convolutions.
#[derive(Debug, Clone, Copy)]
pub struct ViewWeightWeights<'a> {
    /// `1 -> 16` (ReLU), `16 -> 8` (ReLU), `8 -> 1` (sigmoid after).
    pub convs: [Layer<'a>; 3],
}

/// The DRP's multi-scale feature extractor (`stage{k}.drp.mfe.*`).
#[derive(Debug, Clone, Copy)]
pub struct MfeWeights<'a> {
    /// 3x3 `3 -> C` (ReLU).
    pub conv0: Layer<'a>,
    /// Depthwise 3x3, no bias.
    pub dw: Layer<'a>,
    /// 1x1 `C -> C` (ReLU).
    pub pw: Layer<'a>,
    /// 3x3 `C -> C` with bias, no activation.
    pub conv2: Layer<'a>,
}

/// One discrepancy perception module (`stage{k}.drp.dpm{1,2}.*`).
#[derive(Debug, Clone, Copy)]
pub struct DpmWeights<'a> {
    /// Query projection `C -> C`.
    pub q: Layer<'a>,
    /// Key projection `C -> C`.
    pub k: Layer<'a>,
    /// Value projection `C -> C`.
    pub v: Layer<'a>,
    /// Layer norm before the MLP.
    pub norm: NormParams<'a>,
    /// MLP `C -> 2C` (GELU after).
    pub fc1: Layer<'a>,
    /// MLP `2C -> C` (residual added after).
    pub fc2: Layer<'a>,
    /// Head `C -> 1`.
    pub head: Layer<'a>,
}

/// One stage's depth range predictor.
#[derive(Debug, Clone, Copy)]
pub struct DrpWeights<'a> {
    /// The MFE, shared by N_d and N_m.
    pub mfe: MfeWeights<'a>,
    /// `dpm1` (Q = F_m, K = V = F_d) and `dpm2` (Q = F_d, K = V = F_m).
    pub dpm: [DpmWeights<'a>; 2],
    /// `C_r`.
    pub channels: usize,
}

/// Every tensor of the network up to the fused cost volume, bound to a blob.
#[derive(Debug, Clone, Copy)]
pub struct ModelWeights<'a> {
    /// The blob's configuration the shapes were checked against.
    pub config: ModelConfig,
    /// FPN head.
    pub fpn: FpnWeights<'a>,
    /// View-weight net (stage 1).
    pub view_weight: ViewWeightWeights<'a>,
    /// DRP of stage 1, 2, 3.
    pub drp: [DrpWeights<'a>; STAGES],
}

/// Export names of the layers, without `.weight` / `.bias`.
const FPN_CONVS: [&str; FPN_BLOCK_CONVS] = [
    "fpn.conv0.0",
    "fpn.conv0.1",
    "fpn.conv1.0",
    "fpn.conv1.1",
    "fpn.conv1.2",
    "fpn.conv2.0",
    "fpn.conv2.1",
    "fpn.conv2.2",
];
const VIEW_WEIGHT: [&str; 3] = [
    "view_weight.conv0",
    "view_weight.conv1",
    "view_weight.conv2",
];

/// Names of one stage's DRP layers: mfe conv0, dw, pw, conv2, then per DPM q, k, v, norm,
/// fc1, fc2, head.
struct DrpNames {
    mfe: [&'static str; 4],
    dpm: [[&'static str; 7]; 2],
}

macro_rules! drp_names {
    ($s:literal) => {
        DrpNames {
            mfe: [
                concat!($s, ".drp.mfe.conv0"),
                concat!($s, ".drp.mfe.dw"),
                concat!($s, ".drp.mfe.pw"),
                concat!($s, ".drp.mfe.conv2"),
            ],
            dpm: [
                [
                    concat!($s, ".drp.dpm1.q"),
                    concat!($s, ".drp.dpm1.k"),
                    concat!($s, ".drp.dpm1.v"),
                    concat!($s, ".drp.dpm1.norm"),
                    concat!($s, ".drp.dpm1.fc1"),
                    concat!($s, ".drp.dpm1.fc2"),
                    concat!($s, ".drp.dpm1.head"),
                ],
                [
                    concat!($s, ".drp.dpm2.q"),
                    concat!($s, ".drp.dpm2.k"),
                    concat!($s, ".drp.dpm2.v"),
                    concat!($s, ".drp.dpm2.norm"),
                    concat!($s, ".drp.dpm2.fc1"),
                    concat!($s, ".drp.dpm2.fc2"),
                    concat!($s, ".drp.dpm2.head"),
                ],
            ],
        }
    };
}

const DRP_NAMES: [DrpNames; STAGES] = [
    drp_names!("stage1"),
    drp_names!("stage2"),
    drp_names!("stage3"),
];

/// Longest export name (the blob's name field).
const NAME_CAP: usize = crate::blob::NAME_LEN;

/// Looks tensors up in one blob.
struct Binder<'b, 'a> {
    blob: &'b Blob<'a>,
}

impl<'a> Binder<'_, 'a> {
    /// The tensor `<layer>.<part>`, with its shape checked against `expected`.
    fn tensor(
        &self,
        layer: &'static str,
        part: TensorPart,
        expected: &[usize],
    ) -> Result<Tensor<'a>> {
        let mut buf = [0u8; NAME_CAP];
        let name = join_name(&mut buf, layer, part.suffix())
            .ok_or(ModelError::MissingTensor { layer, part })?;
        let t = self
            .blob
            .tensor(name)
            .ok_or(ModelError::MissingTensor { layer, part })?;
        if t.shape() != expected {
            return Err(ModelError::WrongShape {
                layer,
                part,
                got: padded(t.shape()),
                expected: padded(expected),
            }
            .into());
        }
        Ok(t)
    }

    /// An f32 parameter vector `<layer>.<part>` of `len` elements.
    fn vector(&self, layer: &'static str, part: TensorPart, len: usize) -> Result<&'a [f32]> {
        let t = self.tensor(layer, part, &[len])?;
        if t.dtype() != DType::F32 {
            return Err(ModelError::NotF32 { layer, part }.into());
        }
        // An f32 tensor's bytes were validated (length, alignment) by `Blob::parse`.
        bytemuck::try_cast_slice(t.data_bytes())
            .map_err(|_| ModelError::NotF32 { layer, part }.into())
    }

    /// Weight of shape `shape` plus, if `bias`, a bias of `shape[0]` elements.
    fn layer(&self, layer: &'static str, shape: &[usize], bias: bool) -> Result<Layer<'a>> {
        let weights = self.tensor(layer, TensorPart::Weight, shape)?.weights();
        let bias = if bias {
            let out = shape.first().copied().unwrap_or(0);
            Some(self.vector(layer, TensorPart::Bias, out)?)
        } else {
            None
        };
        Ok(Layer { weights, bias })
    }
}

impl<'a> Binder<'_, 'a> {
    /// One stage's DRP, `c` channels.
    fn drp(&self, names: &DrpNames, c: usize) -> Result<DrpWeights<'a>> {
        let [conv0, dw, pw, conv2] = names.mfe;
        let [n1, n2] = &names.dpm;
        Ok(DrpWeights {
            mfe: MfeWeights {
                conv0: self.layer(conv0, &[c, 3, 3, 3], true)?,
                dw: self.layer(dw, &[c, 1, 3, 3], false)?,
                pw: self.layer(pw, &[c, c, 1, 1], true)?,
                conv2: self.layer(conv2, &[c, c, 3, 3], true)?,
            },
            dpm: [self.dpm(n1, c)?, self.dpm(n2, c)?],
            channels: c,
        })
    }

    /// One DPM (`names`: q, k, v, norm, fc1, fc2, head), `c` channels.
    fn dpm(&self, names: &[&'static str; 7], c: usize) -> Result<DpmWeights<'a>> {
        let [q, k, v, norm, fc1, fc2, head] = *names;
        let hidden = DPM_MLP_RATIO * c;
        Ok(DpmWeights {
            q: self.layer(q, &[c, c], true)?,
            k: self.layer(k, &[c, c], true)?,
            v: self.layer(v, &[c, c], true)?,
            norm: NormParams {
                gamma: self.vector(norm, TensorPart::Weight, c)?,
                beta: self.vector(norm, TensorPart::Bias, c)?,
            },
            fc1: self.layer(fc1, &[hidden, c], true)?,
            fc2: self.layer(fc2, &[c, hidden], true)?,
            head: self.layer(head, &[1, c], true)?,
        })
    }
}

/// `layer + "." + suffix` in `buf`, or `None` if it does not fit a blob name.
fn join_name<'b>(buf: &'b mut [u8; NAME_CAP], layer: &str, suffix: &str) -> Option<&'b str> {
    let (l, s) = (layer.as_bytes(), suffix.as_bytes());
    let len = l.len() + 1 + s.len();
    if len > NAME_CAP {
        return None;
    }
    buf[..l.len()].copy_from_slice(l);
    buf[l.len()] = b'.';
    buf[l.len() + 1..len].copy_from_slice(s);
    core::str::from_utf8(&buf[..len]).ok()
}

/// `shape` zero-padded to the blob's maximum rank (longer shapes are cut; the blob never has
/// them).
fn padded(shape: &[usize]) -> [usize; MAX_RANK] {
    let mut out = [0; MAX_RANK];
    for (o, &d) in out.iter_mut().zip(shape) {
        *o = d;
    }
    out
}

impl<'a> ModelWeights<'a> {
    /// Bind every tensor up to the cost volume, checking shapes against `blob.config()`.
    ///
    /// # Errors
    /// [`ModelError::UnsupportedConfig`] for an odd `feature_channels`;
    /// [`ModelError::MissingTensor`], [`ModelError::WrongShape`] (got and expected shape) or
    /// [`ModelError::NotF32`] naming the first tensor that does not fit, in the order FPN,
    /// view weights, DRP 1..3.
    pub fn bind(blob: &Blob<'a>) -> Result<Self> {
        let config = blob.config();
        let f = config.feature_channels;
        if !f.is_multiple_of(2) {
            return Err(ModelError::UnsupportedConfig {
                field: "feature_channels",
                got: f,
            }
            .into());
        }
        let b = f / 2;
        let bind = Binder { blob };

        // (in, out, kernel) of each FPN block conv.
        let shapes = [
            (3, b, 3),
            (b, b, 3),
            (b, 2 * b, 5),
            (2 * b, 2 * b, 3),
            (2 * b, 2 * b, 3),
            (2 * b, 4 * b, 5),
            (4 * b, 4 * b, 3),
            (4 * b, 4 * b, 3),
        ];
        let mut convs = [Layer {
            weights: Weights::f32(&[]),
            bias: None,
        }; FPN_BLOCK_CONVS];
        for ((slot, name), (cin, cout, k)) in convs.iter_mut().zip(FPN_CONVS).zip(shapes) {
            *slot = bind.layer(name, &[cout, cin, k, k], true)?;
        }
        let fpn = FpnWeights {
            convs,
            inner1: bind.layer("fpn.inner1", &[4 * b, 2 * b, 1, 1], true)?,
            out2: bind.layer("fpn.out2", &[2 * b, 4 * b, 3, 3], false)?,
            base: b,
        };

        let [v0, v1] = VIEW_WEIGHT_CHANNELS;
        let view_weight = ViewWeightWeights {
            convs: [
                bind.layer(VIEW_WEIGHT[0], &[v0, 1, 1, 1, 1], true)?,
                bind.layer(VIEW_WEIGHT[1], &[v1, v0, 1, 1, 1], true)?,
                bind.layer(VIEW_WEIGHT[2], &[1, v1, 1, 1, 1], true)?,
            ],
        };

        let c = config.drp_channels;
        let [s1, s2, s3] = &DRP_NAMES;
        let drp = [bind.drp(s1, c)?, bind.drp(s2, c)?, bind.drp(s3, c)?];
        Ok(ModelWeights {
            config,
            fpn,
            view_weight,
            drp,
        })
    }

    /// [`bind`](ModelWeights::bind), first requiring the blob's config to equal `expected`
    /// (the configuration the caller's memory plan was sized for).
    ///
    /// # Errors
    /// [`ModelError::ConfigMismatch`] with both architecture ids if the configs differ in any
    /// field; then as [`bind`](ModelWeights::bind).
    pub fn bind_expecting(blob: &Blob<'a>, expected: &ModelConfig) -> Result<Self> {
        let got = blob.config();
        if got != *expected {
            return Err(ModelError::ConfigMismatch {
                expected: expected.architecture.code(),
                got: got.architecture.code(),
            }
            .into());
        }
        Self::bind(blob)
    }

    /// The configuration's architecture id.
    pub fn architecture(&self) -> Architecture {
        self.config.architecture
    }
}
