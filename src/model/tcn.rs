//! R-TCN: RoNIN's temporal convolution network (Sachini/ronin `source/tcn.py`), one velocity per
//! sample.
//!
//! A stack of temporal blocks with dilation 2^i; each block is two causal k-wide convolutions
//! (left padding (k−1)·d, so sample t only sees samples ≤ t), a PReLU (one learned slope, as
//! RoNIN's) and dropout after each, and a residual connection (1×1 conv where the width changes)
//! followed by a third PReLU; then a per-sample linear layer to 2 (RoNIN's 1×1 output
//! convolution).
//! As in RoNIN, the two causal convolutions of each block are weight-normalised
//! ([`WeightNormConv1d`]; `model.r_tcn.weight_norm: false` makes them plain convolutions).

use super::Network;
use super::batched_conv::conv1d_rows;
use super::kernels::matmul::linear;
use super::kernels::prelu::prelu;
use super::registry::Architecture;
use super::weight_norm::WeightNormConv1d;
use super::{Noise, flops};
use crate::data::windows::CHANNELS;
use crate::spec::ModelKind;
use crate::spec::{ModelSpec, SizePreset};
use burn::module::Module;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{Linear, LinearConfig, PRelu, PReluConfig, PaddingConfig1d};
use burn::tensor::{Device, Tensor};

#[derive(Debug, Clone, PartialEq)]
pub struct TcnConfig {
    /// Output channels of each temporal block (RoNIN: 32, 64, 128, 256, 72, 36).
    pub channels: Vec<usize>,
    pub kernel_size: usize,
    pub dropout: f64,
    /// The causal convolutions are weight-normalised (RoNIN's TCN).
    pub weight_norm: bool,
}

impl TcnConfig {
    /// `paper`: the width of the paper's Table 3 (2.03 M parameters): RoNIN's six widths
    /// (32, 64, 128, 256, 72, 36, which give 540,488) scaled by 1.94, the factor that brings the
    /// count to Table 3's (the paper does not give the widths; 2,028,356 parameters); `cpu`:
    /// narrower; `tiny`: tests. The receptive field 1 + 2(k−1)(2^levels − 1) covers a 200-sample
    /// window at `paper` and `cpu`.
    pub fn preset(preset: SizePreset, dropout: Option<f64>) -> Self {
        let channels = match preset {
            SizePreset::Paper => vec![62, 124, 248, 497, 140, 70],
            SizePreset::Cpu => vec![16, 32, 64, 64, 32, 16],
            SizePreset::Tiny => vec![8, 16, 16, 16, 8],
        };
        TcnConfig {
            channels,
            kernel_size: 3,
            dropout: dropout.unwrap_or(0.2),
            weight_norm: true,
        }
    }

    /// The preset a run spec names, with its `model.r_tcn.*` knobs applied.
    pub fn from_spec(spec: &ModelSpec) -> Self {
        let preset = Self::preset(spec.preset, spec.dropout);
        TcnConfig {
            channels: spec.r_tcn.channels.clone().unwrap_or(preset.channels),
            kernel_size: spec.r_tcn.kernel.unwrap_or(preset.kernel_size),
            weight_norm: spec.r_tcn.weight_norm,
            ..preset
        }
    }

    /// Multiply-adds × 2 of one window's forward pass (see [`flops`] for what is counted).
    pub fn flops(&self, window: usize) -> u64 {
        let mut total = 0;
        let mut in_channels = CHANNELS;
        for &out in &self.channels {
            total += flops::conv1d(in_channels, out, self.kernel_size, 1, window);
            total += flops::conv1d(out, out, self.kernel_size, 1, window);
            if in_channels != out {
                total += flops::conv1d(in_channels, out, 1, 1, window);
            }
            in_channels = out;
        }
        total + flops::linear(in_channels, 2, window)
    }

    /// Samples of input that one output sample depends on.
    pub fn receptive_field(&self) -> usize {
        1 + 2 * (self.kernel_size - 1) * ((1 << self.channels.len()) - 1)
    }

    pub fn init(&self, device: &Device) -> Tcn {
        let mut blocks = Vec::new();
        let mut in_channels = CHANNELS;
        for (i, &out) in self.channels.iter().enumerate() {
            blocks.push(TemporalBlock::new(
                in_channels,
                out,
                self.kernel_size,
                1 << i,
                self.weight_norm,
                device,
            ));
            in_channels = out;
        }
        Tcn {
            blocks,
            head: LinearConfig::new(in_channels, 2).init(device),
            dropout: self.dropout,
        }
    }
}

/// A causal convolution, weight-normalised or plain.
#[derive(Module, Debug)]
pub enum CausalConv {
    Normed(WeightNormConv1d),
    Plain(Conv1d),
}

impl CausalConv {
    /// Channels-last `[B, L, in]` → `[B, L, out]` (causal padding keeps the length).
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        match self {
            CausalConv::Normed(conv) => conv.forward_channels_last(x),
            CausalConv::Plain(conv) => channels_last(conv, x),
        }
    }
}

/// `conv` on channels-last `x: [B, L, in]` → `[B, L_out, out]`, as one product over the batch.
fn channels_last(conv: &Conv1d, x: Tensor<3>) -> Tensor<3> {
    let [batch, _, _] = x.dims();
    let (rows, length_out) = conv1d_rows(conv, x);
    let channels_out = rows.dims()[1];
    rows.reshape([batch, length_out, channels_out])
}

#[derive(Module, Debug)]
pub struct TemporalBlock {
    conv1: CausalConv,
    act1: PRelu,
    conv2: CausalConv,
    act2: PRelu,
    residual: Option<Conv1d>,
    act_out: PRelu,
}

impl TemporalBlock {
    fn new(
        channels_in: usize,
        channels_out: usize,
        kernel: usize,
        dilation: usize,
        weight_norm: bool,
        device: &Device,
    ) -> Self {
        let pad = (kernel - 1) * dilation;
        let causal = |cin: usize| {
            let conv = Conv1dConfig::new(cin, channels_out, kernel)
                .with_dilation(dilation)
                .with_padding(PaddingConfig1d::Explicit(pad, 0))
                .init(device);
            if weight_norm {
                CausalConv::Normed(WeightNormConv1d::new(conv))
            } else {
                CausalConv::Plain(conv)
            }
        };
        let prelu = || PReluConfig::new().init(device);
        TemporalBlock {
            conv1: causal(channels_in),
            act1: prelu(),
            conv2: causal(channels_out),
            act2: prelu(),
            residual: (channels_in != channels_out)
                .then(|| Conv1dConfig::new(channels_in, channels_out, 1).init(device)),
            act_out: prelu(),
        }
    }

    /// Channels-last `[B, W, in]` → `[B, W, out]`, causal.
    fn forward(&self, x: Tensor<3>, noise: &mut Noise, dropout: f64) -> Tensor<3> {
        let out = noise.dropout(prelu(&self.act1, self.conv1.forward(x.clone())), dropout);
        let out = noise.dropout(prelu(&self.act2, self.conv2.forward(out)), dropout);
        let shortcut = match &self.residual {
            Some(conv) => channels_last(conv, x),
            None => x,
        };
        prelu(&self.act_out, out + shortcut)
    }
}

#[derive(Module, Debug)]
pub struct Tcn {
    blocks: Vec<TemporalBlock>,
    head: Linear,
    dropout: f64,
}

impl Tcn {
    /// `[B, 6, W]` → `[B, 2, W]`. Channels-last inside: each convolution is one product over
    /// the batch whose rows are samples (`batched_conv::conv1d_rows`), so activations go from one
    /// to the next with no layout copy between them (channels-first, each convolution swapped
    /// its input and its output, two copies of every activation).
    pub fn forward(&self, x: Tensor<3>, noise: &mut Noise) -> Tensor<3> {
        let mut x = x.swap_dims(1, 2); // [B, W, 6]
        for block in &self.blocks {
            x = block.forward(x, noise, self.dropout); // [B, W, c_i]
        }
        // RoNIN drops out before its output layer too.
        let x = noise.dropout(x, self.dropout);
        linear(&self.head, x).swap_dims(1, 2) // [B, 2, W]
    }
}

/// R-TCN (see `model::registry`).
pub const ARCHITECTURE: Architecture = Architecture {
    kinds: &[ModelKind::RTcn],
    build: |spec, _window, device| Network::Tcn(TcnConfig::from_spec(spec).init(device)),
    flops: |spec, window| TcnConfig::from_spec(spec).flops(window),
    // Its knobs do not constrain one another; each knob's range is the schema's
    // (`spec::schema`).
    check_knobs: |_, _| Ok(()),
};
