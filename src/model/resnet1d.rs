//! R-ResNet: RoNIN's ResNet18-1D (Sachini/ronin `source/model_resnet1d.py`), one velocity per window.
//!
//! Input block conv(6→w, k7, s2) + BN + ReLU + maxpool(k3, s2); four groups of two basic blocks
//! (two k3 convs + BN, a 1×1 downsample where the shape changes), planes w·2^i, strides 1, 2, 2, 2;
//! output: 1×1 conv to 128 + BN, flatten, FC 512, ReLU, dropout, FC 512, ReLU, dropout, FC 2.
//! At w = 64 and window 200 this is the paper's R-ResNet.
//!
//! R-ResNet-Atts (`attention: true`) is the CTIN paper's attention ablation on this network: the
//! second convolution of every basic block becomes CTIN's local self-attention, batch norm + ReLU,
//! then its global self-attention (the pair CTIN's bottleneck uses), so the block keeps its shape.

use super::Network;
use super::attention::{GlobalAttention, LocalAttention};
use super::batch_norm::batch_norm_rows;
use super::batched_conv::conv1d_rows;
use super::kernels::matmul::linear;
use super::kernels::max_pool::max_pool_rows;
use super::registry::{Architecture, knob_error};
use super::{Noise, flops};
use crate::data::windows::CHANNELS;
use crate::spec::RangeError;
use crate::spec::{ModelKind, ModelSpec, SizePreset};
use burn::module::Module;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::pool::{MaxPool1d, MaxPool1dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Linear, LinearConfig, PaddingConfig1d};
use burn::tensor::{Device, Tensor, activation::relu};

#[derive(Debug, Clone, PartialEq)]
pub struct ResNet1dConfig {
    /// Samples per input window.
    pub window: usize,
    /// Planes of the first group (64 in RoNIN); group i has base·2^i.
    pub base_planes: usize,
    /// Basic blocks per group (RoNIN: 2, 2, 2, 2).
    pub blocks: [usize; 4],
    /// Channels of the 1×1 output transform (RoNIN: 128).
    pub transform_planes: usize,
    /// Width of the two hidden FC layers (RoNIN: 512).
    pub fc_width: usize,
    pub dropout: f64,
    /// R-ResNet-Atts: attention in place of each basic block's second convolution.
    pub attention: bool,
    /// Heads of R-ResNet-Atts' global attention.
    pub heads: usize,
    /// Channel groups of R-ResNet-Atts' local attention.
    pub groups: usize,
    /// How R-ResNet-Atts' local attention weighs neighbours (`model.r_resnet.local_weights`).
    pub local_weights: crate::spec::LocalWeights,
}

impl ResNet1dConfig {
    /// `paper`: RoNIN's widths; `cpu`: half; `tiny`: an eighth (tests).
    pub fn preset(preset: SizePreset, window: usize, dropout: Option<f64>) -> Self {
        let (base_planes, transform_planes, fc_width) = match preset {
            SizePreset::Paper => (64, 128, 512),
            SizePreset::Cpu => (32, 64, 256),
            SizePreset::Tiny => (8, 16, 64),
        };
        ResNet1dConfig {
            window,
            base_planes,
            blocks: [2, 2, 2, 2],
            transform_planes,
            fc_width,
            dropout: dropout.unwrap_or(0.5),
            attention: false,
            heads: 4,
            groups: 4,
            local_weights: crate::spec::LocalWeights::Softmax,
        }
    }

    /// The preset a run spec names, with its `model.r_resnet.*` knobs applied.
    pub fn from_spec(spec: &ModelSpec, window: usize) -> Self {
        let preset = Self::preset(spec.preset, window, spec.dropout);
        let knobs = &spec.r_resnet;
        ResNet1dConfig {
            base_planes: knobs.base_planes.unwrap_or(preset.base_planes),
            fc_width: knobs.fc_width.unwrap_or(preset.fc_width),
            heads: knobs.heads.unwrap_or(preset.heads),
            attention: spec.name == ModelKind::RResnetAtts,
            local_weights: knobs.local_weights,
            ..preset
        }
    }

    /// Multiply-adds × 2 of one window's forward pass (see [`flops`] for what is counted).
    pub fn flops(&self) -> u64 {
        let out = |len: usize, stride: usize| (len - 1) / stride + 1; // k3 or k1, "same" padding
        let mut length = out(self.window, 2); // input conv, k7 s2 p3
        let mut total = flops::conv1d(CHANNELS, self.base_planes, 7, 1, length);
        length = out(length, 2); // max pool
        let mut in_planes = self.base_planes;
        for (i, &count) in self.blocks.iter().enumerate() {
            let planes = self.base_planes << i;
            for b in 0..count {
                let stride = if i > 0 && b == 0 { 2 } else { 1 };
                length = out(length, stride);
                total += flops::conv1d(in_planes, planes, 3, 1, length);
                total += if self.attention {
                    attention_flops(planes, self.groups, length)
                } else {
                    flops::conv1d(planes, planes, 3, 1, length)
                };
                if stride != 1 || in_planes != planes {
                    total += flops::conv1d(in_planes, planes, 1, 1, length);
                }
                in_planes = planes;
            }
        }
        total += flops::conv1d(in_planes, self.transform_planes, 1, 1, length);
        total += flops::linear(self.transform_planes * length, self.fc_width, 1);
        total += flops::linear(self.fc_width, self.fc_width, 1);
        total + flops::linear(self.fc_width, 2, 1)
    }

    /// Sequence length after the input block and the strided groups (7 for a window of 200).
    pub fn output_length(&self) -> usize {
        let conv = |len: usize, kernel: usize, stride: usize, pad: usize| {
            (len + 2 * pad - kernel) / stride + 1
        };
        let mut len = conv(self.window, 7, 2, 3); // input conv
        len = conv(len, 3, 2, 1); // max pool
        for stride in [1, 2, 2, 2] {
            len = conv(len, 3, stride, 1);
        }
        len
    }

    pub fn init(&self, device: &Device) -> ResNet1d {
        let mut groups = Vec::new();
        let mut in_planes = self.base_planes;
        for (i, &count) in self.blocks.iter().enumerate() {
            let planes = self.base_planes << i;
            let stride = if i == 0 { 1 } else { 2 };
            for b in 0..count {
                let s = if b == 0 { stride } else { 1 };
                groups.push(BasicBlock::new(in_planes, planes, s, self, device));
                in_planes = planes;
            }
        }
        let flat = self.transform_planes * self.output_length();
        ResNet1d {
            input_conv: conv(CHANNELS, self.base_planes, 7, 2, 3, device),
            input_bn: BatchNormConfig::new(self.base_planes).init(device),
            pool: MaxPool1dConfig::new(3)
                .with_stride(2)
                .with_padding(PaddingConfig1d::Explicit(1, 1))
                .init(),
            blocks: groups,
            transform: conv(in_planes, self.transform_planes, 1, 1, 0, device),
            transform_bn: BatchNormConfig::new(self.transform_planes).init(device),
            fc1: LinearConfig::new(flat, self.fc_width).init(device),
            fc2: LinearConfig::new(self.fc_width, self.fc_width).init(device),
            fc3: LinearConfig::new(self.fc_width, 2).init(device),
            dropout: self.dropout,
        }
    }
}

/// A convolution without bias (every one here is followed by batch norm).
fn conv(
    channels_in: usize,
    channels_out: usize,
    kernel: usize,
    stride: usize,
    pad: usize,
    device: &Device,
) -> Conv1d {
    Conv1dConfig::new(channels_in, channels_out, kernel)
        .with_stride(stride)
        .with_padding(PaddingConfig1d::Explicit(pad, pad))
        .with_bias(false)
        .init(device)
}

/// FLOPs of R-ResNet-Atts' attention pair at `c` channels over `length` samples (k = 3).
fn attention_flops(c: usize, groups: usize, length: usize) -> u64 {
    let hidden = (c / 2).max(1);
    flops::conv1d(c, c, 3, groups, length)
        + flops::conv1d(c, c, 1, 1, length)
        + flops::conv1d(2 * c, hidden, 1, 1, length)
        + flops::conv1d(hidden, 3 * groups, 1, 1, length)
        + 2 * (3 * c * length) as u64
        + flops::linear(c, hidden, 1)
        + flops::linear(hidden, 2 * c, 1)
        + 3 * flops::conv1d(c, c, 1, 1, length)
        + flops::attention(length, length, c)
}

#[derive(Module, Debug)]
pub struct BasicBlock {
    conv1: Conv1d,
    bn1: BatchNorm,
    second: SecondStage,
    bn2: BatchNorm,
    downsample: Option<Downsample>,
}

/// A basic block's second spatial stage: RoNIN's k3 convolution, or R-ResNet-Atts' attention.
// One per block, so the variants' size difference costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum SecondStage {
    Conv(Conv1d),
    Attention(AttentionPair),
}

/// CTIN's local self-attention → BN + ReLU → global self-attention.
#[derive(Module, Debug)]
pub struct AttentionPair {
    local: LocalAttention,
    bn: BatchNorm,
    global: GlobalAttention,
}

impl SecondStage {
    /// Channels-last `[B, L, planes]` → rows `[B·L, planes]`.
    fn forward(&self, x: Tensor<3>) -> Tensor<2> {
        let [batch, length, planes] = x.dims();
        match self {
            SecondStage::Conv(conv) => conv1d_rows(conv, x).0,
            SecondStage::Attention(pair) => {
                let x = pair.local.forward_rows(x).reshape([batch * length, planes]);
                let x = batch_norm_rows(&pair.bn, x, None, true);
                let x = pair.global.forward_rows(x.reshape([batch, length, planes]));
                x.reshape([batch * length, planes])
            }
        }
    }
}

/// 1×1 convolution + batch norm on the shortcut when a block changes shape.
#[derive(Module, Debug)]
pub struct Downsample {
    conv: Conv1d,
    bn: BatchNorm,
}

impl BasicBlock {
    fn new(
        in_planes: usize,
        planes: usize,
        stride: usize,
        config: &ResNet1dConfig,
        device: &Device,
    ) -> Self {
        let downsample = (stride != 1 || in_planes != planes).then(|| Downsample {
            conv: conv(in_planes, planes, 1, stride, 0, device),
            bn: BatchNormConfig::new(planes).init(device),
        });
        BasicBlock {
            conv1: conv(in_planes, planes, 3, stride, 1, device),
            bn1: BatchNormConfig::new(planes).init(device),
            second: if config.attention {
                SecondStage::Attention(AttentionPair {
                    local: LocalAttention::new(
                        planes,
                        3,
                        config.groups,
                        config.local_weights,
                        device,
                    ),
                    bn: BatchNormConfig::new(planes).init(device),
                    global: GlobalAttention::new(planes, config.heads, device),
                })
            } else {
                SecondStage::Conv(conv(planes, planes, 3, 1, 1, device))
            },
            bn2: BatchNormConfig::new(planes).init(device),
            downsample,
        }
    }

    /// Channels-last `[B, L, in]` → `[B, L / stride, planes]`.
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [batch, length, channels] = x.dims();
        let identity = match &self.downsample {
            Some(shortcut) => {
                let (y, _) = conv1d_rows(&shortcut.conv, x.clone());
                batch_norm_rows(&shortcut.bn, y, None, false)
            }
            None => x.clone().reshape([batch * length, channels]),
        };
        let (out, length) = conv1d_rows(&self.conv1, x);
        let out = batch_norm_rows(&self.bn1, out, None, true); // [B·L', planes]
        let planes = out.dims()[1];
        let out = self.second.forward(out.reshape([batch, length, planes]));
        let out = batch_norm_rows(&self.bn2, out, Some(identity), true);
        out.reshape([batch, length, planes])
    }

    /// [`BasicBlock::forward`] with burn's own layers, channels first: `[B, in, L]` →
    /// `[B, planes, L / stride]`.
    fn forward_reference(&self, x: Tensor<3>) -> Tensor<3> {
        let identity = match &self.downsample {
            Some(shortcut) => shortcut.bn.forward(shortcut.conv.forward(x.clone())),
            None => x.clone(),
        };
        let out = relu(self.bn1.forward(self.conv1.forward(x)));
        let out = match &self.second {
            SecondStage::Conv(conv) => conv.forward(out),
            SecondStage::Attention(pair) => {
                let out = relu(pair.bn.forward(pair.local.forward(out)));
                pair.global.forward(out)
            }
        };
        relu(self.bn2.forward(out) + identity)
    }
}

#[derive(Module, Debug)]
pub struct ResNet1d {
    input_conv: Conv1d,
    input_bn: BatchNorm,
    pool: MaxPool1d,
    blocks: Vec<BasicBlock>,
    transform: Conv1d,
    transform_bn: BatchNorm,
    fc1: Linear,
    fc2: Linear,
    fc3: Linear,
    dropout: f64,
}

impl ResNet1d {
    /// `[B, 6, W]` → `[B, 2]`. Activations stay channels-last (`[B, L, C]`, or `[B·L, C]` rows
    /// as the products give them) from the input convolution to the output transform, so no
    /// layout copy sits between a convolution and the next (see [`conv1d_rows`]).
    pub fn forward(&self, x: Tensor<3>, noise: &mut Noise) -> Tensor<2> {
        let batch = x.dims()[0];
        let (x, length) = conv1d_rows(&self.input_conv, x.swap_dims(1, 2));
        let x = batch_norm_rows(&self.input_bn, x, None, true); // [B·W/2, w]
        let planes = x.dims()[1];
        let mut x = max_pool_rows(&self.pool, x.reshape([batch, length, planes])); // [B, W/4, w]
        for block in &self.blocks {
            x = block.forward(x); // … [B, W/32 + 1, 8w]
        }
        let (x, length) = conv1d_rows(&self.transform, x);
        let x = batch_norm_rows(&self.transform_bn, x, None, false); // [B·7, 128]
        let channels = x.dims()[1];
        // Flattened channel-major, as RoNIN's `[B, 128, 7]` is (fc1's weights expect that order).
        let x = x
            .reshape([batch, length, channels])
            .swap_dims(1, 2)
            .reshape([batch, channels * length]); // [B, 896]
        let x = noise.dropout(relu(linear(&self.fc1, x)), self.dropout); // [B, 512]
        let x = noise.dropout(relu(linear(&self.fc2, x)), self.dropout); // [B, 512]
        linear(&self.fc3, x) // [B, 2]
    }

    /// [`ResNet1d::forward`] as burn's own layers compute it, channels first (`Conv1d::forward`,
    /// `BatchNorm::forward`, `relu`), as RoNIN's code reads; the tests compare the two, outputs,
    /// gradients and running statistics.
    pub fn forward_reference(&self, x: Tensor<3>, noise: &mut Noise) -> Tensor<2> {
        let x = relu(self.input_bn.forward(self.input_conv.forward(x))); // [B, w, W/2]
        let mut x = self.pool.forward(x); // [B, w, W/4]
        for block in &self.blocks {
            x = block.forward_reference(x);
        }
        let x = self.transform_bn.forward(self.transform.forward(x)); // [B, 128, 7]
        let [batch, channels, length] = x.dims();
        let x = x.reshape([batch, channels * length]);
        let x = noise.dropout(relu(self.fc1.forward(x)), self.dropout);
        let x = noise.dropout(relu(self.fc2.forward(x)), self.dropout);
        self.fc3.forward(x)
    }
}

/// R-ResNet and R-ResNet-Atts (see `model::registry`).
pub const ARCHITECTURE: Architecture = Architecture {
    kinds: &[ModelKind::RResnet, ModelKind::RResnetAtts],
    build: |spec, window, device| {
        Network::ResNet(ResNet1dConfig::from_spec(spec, window).init(device))
    },
    flops: |spec, window| ResNet1dConfig::from_spec(spec, window).flops(),
    check_knobs,
};

/// R-ResNet's knobs on the widths they resolve to.
fn check_knobs(spec: &ModelSpec, window: usize) -> Result<(), RangeError> {
    let c = ResNet1dConfig::from_spec(spec, window);
    // Each knob's own range is the schema's (`spec::schema`); here, how they fit together.
    if c.attention && !c.base_planes.is_multiple_of(c.heads.max(c.groups)) {
        return Err(knob_error(
            "r_resnet.base_planes",
            format!(
                "R-ResNet-Atts needs planes divisible by its {} heads and {} groups, got {}",
                c.heads, c.groups, c.base_planes
            ),
        ));
    }
    Ok(())
}
