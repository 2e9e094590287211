//! Binding a parsed [`Blob`] to the network: every tensor the FPN, the view-weight net and the
//! three DRPs need, looked up by its export name (docs/architecture.md sec. 3) and checked
//! against the shapes the blob's [`ModelConfig`] implies.
//!
//! Binding allocates nothing: the result is a set of fixed-size structs of zero-copy
//! [`Weights`] views and `&[f32]` bias slices into the blob. Weights may be any blob dtype;
//! biases and layer-norm parameters must be f32 (the operators take them as `&[f32]`).

use crate::blob::{Architecture, Blob, ModelConfig, Tensor, MAX_RANK};
use crate::error::{ModelError, Result, TensorPart};
use crate::ops::nca::{NcaWeights, NEIGHBOURS, OFFSET_CHANNELS};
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

/// Layers of the NCA U-Net, in run order: conv0..conv6, conv7, conv9, conv11 (the up
/// layers), prob.
pub const UNET_LAYERS: usize = 11;

/// One U-Net layer's shape in units of the base width `B`: (input channels, output
/// channels, stride, up, has bias and ReLU). `0` input/output multipliers mean one channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnetLayerShape {
    /// Input channels as a multiple of `B` (`0`: the single-channel cost volume).
    pub in_mult: usize,
    /// Output channels as a multiple of `B` (`0`: the single logit channel).
    pub out_mult: usize,
    /// Stride 1 or 2.
    pub stride: usize,
    /// Up layer (conv to 4x the output channels, pixel shuffle, skip added).
    pub up: bool,
    /// Folded-BN bias plus ReLU (every layer but `prob`).
    pub bn_relu: bool,
}

impl UnetLayerShape {
    /// Input channels for base `b`.
    pub const fn in_channels(&self, b: usize) -> usize {
        if self.in_mult == 0 {
            1
        } else {
            self.in_mult.saturating_mul(b)
        }
    }

    /// Output channels (after the shuffle) for base `b`.
    pub const fn out_channels(&self, b: usize) -> usize {
        if self.out_mult == 0 {
            1
        } else {
            self.out_mult.saturating_mul(b)
        }
    }

    /// Channels of the `(3,1,1)` convolution: 4x the output channels for an up layer.
    pub const fn conv_channels(&self, b: usize) -> usize {
        let c = self.out_channels(b);
        if self.up {
            c.saturating_mul(4)
        } else {
            c
        }
    }
}

const fn unet_layer(
    in_mult: usize,
    out_mult: usize,
    stride: usize,
    up: bool,
    bn_relu: bool,
) -> UnetLayerShape {
    UnetLayerShape {
        in_mult,
        out_mult,
        stride,
        up,
        bn_relu,
    }
}

/// The U-Net's layers (train/adrmvs/nca.py `NCARegNet`): widths B, 2B, 4B, 8B, depth never
/// downsampled.
pub const UNET_SHAPES: [UnetLayerShape; UNET_LAYERS] = [
    unet_layer(0, 1, 1, false, true),
    unet_layer(1, 2, 2, false, true),
    unet_layer(2, 2, 1, false, true),
    unet_layer(2, 4, 2, false, true),
    unet_layer(4, 4, 1, false, true),
    unet_layer(4, 8, 2, false, true),
    unet_layer(8, 8, 1, false, true),
    unet_layer(8, 4, 1, true, true),
    unet_layer(4, 2, 1, true, true),
    unet_layer(2, 1, 1, true, true),
    unet_layer(1, 0, 1, false, false),
];

/// One stage's NCA U-Net (`stage{k}.reg.*`).
#[derive(Debug, Clone, Copy)]
pub struct UnetWeights<'a> {
    /// Per layer in [`UNET_SHAPES`] order: conv `[C, 9 C_in, 3, 1, 1]`, its bias (not for
    /// `prob`), the offset conv `[18, 3, 3, 3]` and its bias `[18]`.
    pub layers: [NcaWeights<'a>; UNET_LAYERS],
    /// Base width `B`.
    pub base: usize,
    /// The stage these weights belong to (0..3), naming the layers' activations for a probe
    /// ([`crate::probe`]).
    pub stage: usize,
}

/// The normal-guided depth refinement (`ndr.*`, train/adrmvs/ndr.py).
#[derive(Debug, Clone, Copy)]
pub struct NdrWeights<'a> {
    /// Depth branch: 3x3 `1 -> C` (ReLU).
    pub rd0: Layer<'a>,
    /// Depth branch: 3x3 `C -> C` (ReLU).
    pub rd1: Layer<'a>,
    /// Normal branch: 3x3 `3 -> C` (ReLU).
    pub rn0: Layer<'a>,
    /// Fusion: 3x3 `2C -> C` (ReLU).
    pub r0: Layer<'a>,
    /// Residual head: 3x3 `C -> 1`, no bias.
    pub r1: Layer<'a>,
    /// `C` (the config's `ndr_channels`).
    pub channels: usize,
}

/// Every tensor of the whole network: [`ModelWeights`] plus the three U-Nets and NDR.
#[derive(Debug, Clone, Copy)]
pub struct NetworkWeights<'a> {
    /// FPN, view weights, DRPs.
    pub model: ModelWeights<'a>,
    /// U-Net of stage 1, 2, 3.
    pub reg: [UnetWeights<'a>; STAGES],
    /// The refinement.
    pub ndr: NdrWeights<'a>,
}

macro_rules! unet_names {
    ($s:literal) => {
        [
            concat!($s, ".reg.conv0"),
            concat!($s, ".reg.conv1"),
            concat!($s, ".reg.conv2"),
            concat!($s, ".reg.conv3"),
            concat!($s, ".reg.conv4"),
            concat!($s, ".reg.conv5"),
            concat!($s, ".reg.conv6"),
            concat!($s, ".reg.conv7"),
            concat!($s, ".reg.conv9"),
            concat!($s, ".reg.conv11"),
            concat!($s, ".reg.prob"),
        ]
    };
}

macro_rules! unet_offset_names {
    ($s:literal) => {
        [
            concat!($s, ".reg.conv0.offset"),
            concat!($s, ".reg.conv1.offset"),
            concat!($s, ".reg.conv2.offset"),
            concat!($s, ".reg.conv3.offset"),
            concat!($s, ".reg.conv4.offset"),
            concat!($s, ".reg.conv5.offset"),
            concat!($s, ".reg.conv6.offset"),
            concat!($s, ".reg.conv7.offset"),
            concat!($s, ".reg.conv9.offset"),
            concat!($s, ".reg.conv11.offset"),
            concat!($s, ".reg.prob.offset"),
        ]
    };
}

const UNET_NAMES: [[&str; UNET_LAYERS]; STAGES] = [
    unet_names!("stage1"),
    unet_names!("stage2"),
    unet_names!("stage3"),
];
const UNET_OFFSET_NAMES: [[&str; UNET_LAYERS]; STAGES] = [
    unet_offset_names!("stage1"),
    unet_offset_names!("stage2"),
    unet_offset_names!("stage3"),
];

/// Taps of the offset convolution's kernel (3x3 over the 3 normal channels).
const OFFSET_KERNEL: [usize; 3] = [3, 3, 3];

impl<'a> Binder<'_, 'a> {
    /// Stage `stage`'s U-Net (index 0..3), base `b`.
    fn unet(&self, stage: usize, b: usize) -> Result<UnetWeights<'a>> {
        let (names, offsets) = match (UNET_NAMES.get(stage), UNET_OFFSET_NAMES.get(stage)) {
            (Some(n), Some(o)) => (n, o),
            _ => {
                return Err(ModelError::UnsupportedConfig {
                    field: "stage",
                    got: stage,
                }
                .into())
            }
        };
        let empty = NcaWeights {
            conv: Weights::f32(&[]),
            bias: None,
            offset: Weights::f32(&[]),
            offset_bias: &[],
        };
        let mut layers = [empty; UNET_LAYERS];
        for (((slot, shape), &name), &oname) in
            layers.iter_mut().zip(&UNET_SHAPES).zip(names).zip(offsets)
        {
            let conv = shape.conv_channels(b);
            let gathered = shape.in_channels(b).saturating_mul(NEIGHBOURS);
            let main = self.layer(name, &[conv, gathered, 3, 1, 1], shape.bn_relu)?;
            let [k0, k1, k2] = OFFSET_KERNEL;
            let off = self.layer(oname, &[OFFSET_CHANNELS, k0, k1, k2], true)?;
            *slot = NcaWeights {
                conv: main.weights,
                bias: main.bias,
                offset: off.weights,
                offset_bias: off.bias.unwrap_or(&[]),
            };
        }
        Ok(UnetWeights {
            layers,
            base: b,
            stage,
        })
    }

    /// The refinement, `c` channels.
    fn ndr(&self, c: usize) -> Result<NdrWeights<'a>> {
        Ok(NdrWeights {
            rd0: self.layer("ndr.rd0", &[c, 1, 3, 3], true)?,
            rd1: self.layer("ndr.rd1", &[c, c, 3, 3], true)?,
            rn0: self.layer("ndr.rn0", &[c, 3, 3, 3], true)?,
            r0: self.layer("ndr.r0", &[c, c.saturating_mul(2), 3, 3], true)?,
            r1: self.layer("ndr.r1", &[1, c, 3, 3], false)?,
            channels: c,
        })
    }
}

impl<'a> NetworkWeights<'a> {
    /// Bind every tensor of the network, checking shapes against `blob.config()`: first as
    /// [`ModelWeights::bind`], then `stage{1,2,3}.reg.*` (conv + offset conv per layer, in
    /// [`UNET_SHAPES`] order) and `ndr.*`.
    ///
    /// # Errors
    /// As [`ModelWeights::bind`], then [`ModelError::MissingTensor`],
    /// [`ModelError::WrongShape`] or [`ModelError::NotF32`] naming the first U-Net or NDR
    /// tensor that does not fit.
    pub fn bind(blob: &Blob<'a>) -> Result<Self> {
        let model = ModelWeights::bind(blob)?;
        let bind = Binder { blob };
        let b = model.config.unet_base_channels;
        let reg = [bind.unet(0, b)?, bind.unet(1, b)?, bind.unet(2, b)?];
        let ndr = bind.ndr(model.config.ndr_channels)?;
        Ok(NetworkWeights { model, reg, ndr })
    }

    /// [`NetworkWeights::bind`] for a caller that needs one configuration (e.g. firmware whose
    /// arena was planned for it).
    ///
    /// # Errors
    /// [`ModelError::ConfigMismatch`] if `blob.config()` is not `expected`; then as
    /// [`NetworkWeights::bind`].
    pub fn bind_expecting(blob: &Blob<'a>, expected: &ModelConfig) -> Result<Self> {
        ModelWeights::bind_expecting(blob, expected)?;
        Self::bind(blob)
    }
}
