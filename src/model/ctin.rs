//! CTIN (Rao et al., AAAI 2022): a contextual transformer for inertial navigation, one velocity
//! (and its uncertainty) per sample. Paper §3 and appendix; REFERENCE.md §2.
//!
//! ```text
//! [B, 6, W] ─ spatial embedding (conv k3 + BN, per-sample linear) ─┬─ spatial encoder (N bottleneck
//!           │                                                       │  blocks: local + global
//!           │                                                       │  self-attention) → memory
//!           └─ temporal embedding (BiLSTM + learned positions) ─────┴─ temporal decoder (L layers:
//!              masked self-attention, cross-attention over the memory, feed-forward; residual +
//!              layer norm) → velocity head [B, 2, W] and log-σ head [B, 2, W]
//! ```
//!
//! `attention: false` is CTIN-Conv, the ablation in which both attention modules of the encoder
//! are ordinary k-wide convolutions. Dropout is drawn from the run's own stream ([`Noise`]), so
//! burn's attention modules are built without dropout of their own (theirs would draw from the
//! process-wide generator and break reproducibility beside other runs).
//!
//! Knobs the paper leaves open, with the `paper` preset's choice: model width 64, 8 heads,
//! feed-forward width 512, BiLSTM 32 units per direction, bottleneck width 64, one encoder block
//! (the appendix's N_x = 1), four decoder layers, k = 3 with 4 groups in the local attention,
//! log-σ clamped at log(1e-3).
//!
//! Where the paper's text is clear, the defaults follow it, with the earlier reading as a knob:
//! the BiLSTM reads the IMU window (`model.ctin.temporal_input: imu`; both embeddings compute
//! representations of the IMU samples), the local attention's weights are γ = ReLU(W_γ[Q, K]),
//! unnormalised (`local_weights: relu`), and the decoder's feed-forward uses the vanilla
//! Transformer's ReLU (`feed_forward_activation: relu`). Departures that remain, each for a
//! reason:
//! - the heads put LayerNorm before their Linear layer: the paper's "linear network followed by
//!   a layer normalization" over 2 outputs would normalise the two velocity components against
//!   each other, fixing each output at ±γ + β;
//! - the encoder keeps full resolution: the paper keeps ResNet's "spatial downsampling" without
//!   saying where, and its decoder cross-attends per sample;
//! - W_γ is two 1×1 convolutions with batch norm and ReLU between (CoTNet's form, which the
//!   paper's local attention cites) where the paper writes one.
//!
//! Parameters at `paper` (window 200): 467,794 against the paper's 557,100 (−89,306, −16 %):
//! spatial embedding 5,504 (conv 6→64 k3 1,216, batch norm 128, linear 4,160); the encoder block
//! 39,628 (1×1 reduce + BN 4,288, local attention 18,444, BN 128, global Q, K, V 12,480, 1×1
//! expand + BN 4,288); BiLSTM 10,240 (6 → 2 × 32); positions 12,800 (200 × 64); four decoder
//! layers 399,104 (each: two attentions of 16,640, feed-forward 64→512→64 66,112, three layer
//! norms 384); two heads 516; the two learned loss weights 2. The paper states none of d, the
//! feed-forward width, the heads or the BiLSTM's width, and several of them could make up its count
//! (two more encoder blocks, +79,256, or a feed-forward of 685, +89,268): none is stated, so the
//! widths stay those of the published third-party estimate (REFERENCE.md §2).

use super::Network;
use super::attention::{GlobalAttention, LocalAttention};
use super::batch_norm::batch_norm_rows;
use super::batched_conv::conv1d_rows;
use super::fused_attention::multi_head_attention;
use super::kernels::matmul::linear;
use super::layer_norm::{Branch, new_layer_norm, residual_layer_norm};
use super::registry::{Architecture, knob_error};
use super::{Noise, flops, same_conv as conv};
use crate::data::windows::CHANNELS;
use crate::spec::{
    CovarianceParam, FeedForwardActivation, LocalWeights, ModelSpec, SizePreset, TemporalInput,
};
use crate::spec::{ModelKind, RangeError};
use burn::module::{Module, Param};
use burn::nn::attention::{MultiHeadAttention, MultiHeadAttentionConfig};
use burn::nn::conv::Conv1d;
use burn::nn::{
    BatchNorm, BatchNormConfig, BiLstm, BiLstmConfig, Initializer, LayerNorm, Linear, LinearConfig,
};
use burn::tensor::activation::{gelu, relu};
use burn::tensor::{Device, Tensor};

/// The smallest σ the uncertainty head can express (TLIO's clamp).
pub const MIN_LOG_SIGMA: f64 = -6.907_755_278_982_137; // ln(1e-3)

#[derive(Debug, Clone, PartialEq)]
pub struct CtinConfig {
    /// Width of the embeddings, encoder output and decoder (d_model).
    pub width: usize,
    /// Width inside the encoder's bottleneck blocks.
    pub bottleneck: usize,
    pub encoder_blocks: usize,
    pub decoder_layers: usize,
    pub heads: usize,
    pub feed_forward: usize,
    /// Kernel of the local attention's static context (and of CTIN-Conv's convolutions).
    pub kernel: usize,
    /// Channel groups of the local attention.
    pub groups: usize,
    /// Samples per window (the learned positional encoding has one row per sample).
    pub window: usize,
    /// `false`: CTIN-Conv.
    pub attention: bool,
    /// Dropout after each encoder block (the paper: 0.5).
    pub encoder_dropout: f64,
    /// Dropout on every residual branch of the decoder (the paper: 0.05).
    pub decoder_dropout: f64,
    pub covariance: CovarianceParam,
    pub temporal_input: TemporalInput,
    pub local_weights: LocalWeights,
    pub feed_forward_activation: FeedForwardActivation,
}

impl CtinConfig {
    /// `paper`: the widths above; `cpu`: width 32, 4 heads, 2 decoder layers; `tiny`: tests.
    /// `dropout` overrides the encoder's (the decoder keeps its 0.05).
    pub fn preset(
        preset: SizePreset,
        window: usize,
        attention: bool,
        dropout: Option<f64>,
    ) -> Self {
        let (width, heads, feed_forward, decoder_layers) = match preset {
            SizePreset::Paper => (64, 8, 512, 4),
            SizePreset::Cpu => (32, 4, 128, 2),
            SizePreset::Tiny => (16, 2, 32, 1),
        };
        CtinConfig {
            width,
            bottleneck: width,
            encoder_blocks: 1,
            decoder_layers,
            heads,
            feed_forward,
            kernel: 3,
            groups: 4,
            window,
            attention,
            encoder_dropout: dropout.unwrap_or(0.5),
            decoder_dropout: 0.05,
            covariance: CovarianceParam::LogSigma,
            temporal_input: TemporalInput::Imu,
            local_weights: LocalWeights::Relu,
            feed_forward_activation: FeedForwardActivation::Relu,
        }
    }

    /// The preset a run spec names, with its `model.ctin.*` knobs applied.
    pub fn from_spec(spec: &ModelSpec, window: usize) -> Self {
        let attention = spec.name == crate::spec::ModelKind::Ctin;
        let preset = Self::preset(spec.preset, window, attention, spec.dropout);
        let knobs = &spec.ctin;
        let width = knobs.width.unwrap_or(preset.width);
        CtinConfig {
            width,
            // The bottleneck follows the width unless set on its own.
            bottleneck: knobs.bottleneck.unwrap_or(width),
            encoder_blocks: knobs.encoder_blocks.unwrap_or(preset.encoder_blocks),
            decoder_layers: knobs.decoder_layers.unwrap_or(preset.decoder_layers),
            heads: knobs.heads.unwrap_or(preset.heads),
            feed_forward: knobs.feed_forward.unwrap_or(preset.feed_forward),
            kernel: knobs.kernel.unwrap_or(preset.kernel),
            groups: knobs.groups.unwrap_or(preset.groups),
            decoder_dropout: knobs.decoder_dropout.unwrap_or(preset.decoder_dropout),
            covariance: knobs.covariance,
            temporal_input: knobs.temporal_input,
            local_weights: knobs.local_weights,
            feed_forward_activation: knobs.feed_forward_activation,
            ..preset
        }
    }

    /// Multiply-adds × 2 of one window's forward pass (see [`flops`] for what is counted).
    pub fn flops(&self) -> u64 {
        let (w, d, c, k) = (self.window, self.width, self.bottleneck, self.kernel);
        let embedding = flops::conv1d(CHANNELS, d, 3, 1, w) + flops::linear(d, d, w);
        let mixers = if self.attention {
            let hidden = (c / 2).max(1);
            let local = flops::conv1d(c, c, k, self.groups, w) // static context
                + flops::conv1d(c, c, 1, 1, w) // values
                + flops::conv1d(2 * c, hidden, 1, 1, w)
                + flops::conv1d(hidden, k * self.groups, 1, 1, w) // attention weights
                + 2 * (k * c * w) as u64 // dynamic context: k weighted neighbours
                + flops::linear(c, hidden, 1)
                + flops::linear(hidden, 2 * c, 1); // fusion
            let global = 3 * flops::conv1d(c, c, 1, 1, w) + flops::attention(w, w, c);
            local + global
        } else {
            2 * flops::conv1d(c, c, k, 1, w)
        };
        let block = flops::conv1d(d, c, 1, 1, w) + mixers + flops::conv1d(c, d, 1, 1, w);
        let temporal = 2 * flops::lstm(self.temporal_input_width(), d / 2, w); // both directions
        // Queries and output projected per sample; keys and values per key.
        let mha = |keys: usize| {
            2 * flops::linear(d, d, w)
                + 2 * flops::linear(d, d, keys)
                + flops::attention(w, keys, d)
        };
        let layer = 2 * mha(w) + flops::linear(d, self.feed_forward, w) * 2;
        let heads = 2 * flops::linear(d, 2, w);
        embedding
            + self.encoder_blocks as u64 * block
            + temporal
            + self.decoder_layers as u64 * layer
            + heads
    }

    /// Channels the BiLSTM reads: the IMU's, or the spatial embedding's.
    fn temporal_input_width(&self) -> usize {
        match self.temporal_input {
            TemporalInput::Imu => CHANNELS,
            TemporalInput::Embedding => self.width,
        }
    }

    pub fn init(&self, device: &Device) -> Ctin {
        let d = self.width;
        let attention = |width: usize| {
            MultiHeadAttentionConfig::new(width, self.heads)
                .with_dropout(0.0)
                .init(device)
        };
        Ctin {
            embed_conv: conv(CHANNELS, d, 3, 1, device),
            embed_bn: BatchNormConfig::new(d).init(device),
            embed_linear: LinearConfig::new(d, d).init(device),
            encoder: (0..self.encoder_blocks)
                .map(|_| Bottleneck::new(self, device))
                .collect(),
            temporal: BiLstmConfig::new(self.temporal_input_width(), d / 2, true).init(device),
            positions: Initializer::Normal {
                mean: 0.0,
                std: 0.02,
            }
            .init([self.window, d], device),
            decoder: (0..self.decoder_layers)
                .map(|_| DecoderLayer {
                    self_attention: attention(d),
                    cross_attention: attention(d),
                    feed_forward_in: LinearConfig::new(d, self.feed_forward).init(device),
                    feed_forward_out: LinearConfig::new(self.feed_forward, d).init(device),
                    norm1: new_layer_norm(d, device),
                    norm2: new_layer_norm(d, device),
                    norm3: new_layer_norm(d, device),
                    gelu: self.feed_forward_activation == FeedForwardActivation::Gelu,
                })
                .collect(),
            velocity_norm: new_layer_norm(d, device),
            velocity: LinearConfig::new(d, 2).init(device),
            sigma_norm: new_layer_norm(d, device),
            sigma: LinearConfig::new(d, 2).init(device),
            loss_log_variances: Initializer::Zeros.init([2], device),
            encoder_dropout: self.encoder_dropout,
            decoder_dropout: self.decoder_dropout,
            // Held as a number: a module field must be a module or a plain value.
            log_variance_head: self.covariance == CovarianceParam::LogVariance,
            temporal_reads_imu: self.temporal_input == TemporalInput::Imu,
        }
    }
}

/// The encoder's spatial mixing: attention (CTIN) or a plain convolution (CTIN-Conv).
// Two of these exist per encoder block, so the variants' size difference costs nothing; boxing
// would need a `Module` impl for `Box`.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum Mixer {
    Local(LocalAttention),
    Global(GlobalAttention),
    Conv(Conv1d),
}

impl Mixer {
    /// Channels-last `[B, W, c]` → `[B, W, c]`
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        match self {
            Mixer::Local(m) => m.forward_rows(x),
            Mixer::Global(m) => m.forward_rows(x),
            Mixer::Conv(m) => {
                let [b, w, _] = x.dims();
                let (rows, _) = conv1d_rows(m, x);
                let c = rows.dims()[1];
                rows.reshape([b, w, c])
            }
        }
    }
}

/// ResNet-style bottleneck: 1×1 conv → BN+ReLU → local mixing → BN+ReLU → global mixing →
/// 1×1 conv → BN → add the input → ReLU.
#[derive(Module, Debug)]
pub struct Bottleneck {
    reduce: Conv1d,
    bn1: BatchNorm,
    local: Mixer,
    bn2: BatchNorm,
    global: Mixer,
    expand: Conv1d,
    bn3: BatchNorm,
}

impl Bottleneck {
    fn new(config: &CtinConfig, device: &Device) -> Self {
        let (d, c) = (config.width, config.bottleneck);
        let (local, global) = if config.attention {
            (
                Mixer::Local(LocalAttention::new(
                    c,
                    config.kernel,
                    config.groups,
                    config.local_weights,
                    device,
                )),
                Mixer::Global(GlobalAttention::new(c, config.heads, device)),
            )
        } else {
            (
                Mixer::Conv(conv(c, c, config.kernel, 1, device)),
                Mixer::Conv(conv(c, c, config.kernel, 1, device)),
            )
        };
        Bottleneck {
            reduce: conv(d, c, 1, 1, device),
            bn1: BatchNormConfig::new(c).init(device),
            local,
            bn2: BatchNormConfig::new(c).init(device),
            global,
            expand: conv(c, d, 1, 1, device),
            bn3: BatchNormConfig::new(d).init(device),
        }
    }

    /// Channels-last `[B, W, d]` → `[B, W, d]`: each batch norm (with the residual add and the
    /// ReLU after it) one fused node over the samples' rows.
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, w, d] = x.dims();
        let (reduced, _) = conv1d_rows(&self.reduce, x.clone());
        let out = batch_norm_rows(&self.bn1, reduced, None, true); // [B·W, c]
        let c = out.dims()[1];
        let out = self.local.forward(out.reshape([b, w, c]));
        let out = batch_norm_rows(&self.bn2, out.reshape([b * w, c]), None, true);
        let out = self.global.forward(out.reshape([b, w, c]));
        let (expanded, _) = conv1d_rows(&self.expand, out);
        let out = batch_norm_rows(&self.bn3, expanded, Some(x.reshape([b * w, d])), true);
        out.reshape([b, w, d])
    }
}

/// One decoder layer: masked self-attention, cross-attention over the encoder's output, and a
/// position-wise feed-forward network, each with a residual connection and layer norm (the
/// branch's dropout, the add and the norm one fused node: `kernels::layer_norm`).
#[derive(Module, Debug)]
pub struct DecoderLayer {
    self_attention: MultiHeadAttention,
    cross_attention: MultiHeadAttention,
    feed_forward_in: Linear,
    feed_forward_out: Linear,
    norm1: LayerNorm,
    norm2: LayerNorm,
    norm3: LayerNorm,
    /// The feed-forward's activation is GELU (else ReLU).
    gelu: bool,
}

impl DecoderLayer {
    /// `x`, `memory`: `[B, W, d]` → `[B, W, d]`
    fn forward(&self, x: Tensor<3>, memory: Tensor<3>, noise: &mut Noise, p: f64) -> Tensor<3> {
        // Masked (causal) self-attention: sample i attends to samples 0..=i.
        let attended = multi_head_attention(&self.self_attention, x.clone(), x.clone(), true);
        let x = residual_layer_norm(&self.norm1, x, Some(dropped(attended, noise, p)));
        let crossed = multi_head_attention(&self.cross_attention, x.clone(), memory, false);
        let x = residual_layer_norm(&self.norm2, x, Some(dropped(crossed, noise, p)));
        let hidden = linear(&self.feed_forward_in, x.clone());
        let hidden = if self.gelu {
            gelu(hidden)
        } else {
            relu(hidden)
        };
        let fed = linear(&self.feed_forward_out, hidden);
        residual_layer_norm(&self.norm3, x, Some(dropped(fed, noise, p)))
    }
}

/// A residual branch with its dropout, applied inside the layer norm's pass that follows: the
/// mask is drawn here, where `noise.dropout(branch, p)` drew it, so the draws are unchanged.
fn dropped(branch: Tensor<3>, noise: &mut Noise, p: f64) -> Branch {
    let mask = noise.mask(branch.shape().num_elements(), p);
    Branch {
        values: branch,
        mask,
    }
}

#[derive(Module, Debug)]
pub struct Ctin {
    embed_conv: Conv1d,
    embed_bn: BatchNorm,
    embed_linear: Linear,
    encoder: Vec<Bottleneck>,
    temporal: BiLstm,
    positions: Param<Tensor<2>>,
    decoder: Vec<DecoderLayer>,
    velocity_norm: LayerNorm,
    velocity: Linear,
    sigma_norm: LayerNorm,
    sigma: Linear,
    /// [s_v, s_c] = log δ² of the IVL and CNL terms of `ivl_cnl`, learned with the weights
    /// (unused by the other losses, where they receive no gradient).
    loss_log_variances: Param<Tensor<1>>,
    encoder_dropout: f64,
    decoder_dropout: f64,
    /// The uncertainty head outputs log σ² (else log σ).
    log_variance_head: bool,
    /// The BiLSTM reads the IMU window (else the spatial embedding).
    temporal_reads_imu: bool,
}

impl Ctin {
    /// The learned loss weights [s_v, s_c] of `ivl_cnl`.
    pub fn loss_log_variances(&self) -> Tensor<1> {
        self.loss_log_variances.val()
    }

    /// `[B, 6, W]` → velocity `[B, 2, W]` and log σ `[B, 2, W]` (clamped at [`MIN_LOG_SIGMA`]).
    pub fn forward_with_uncertainty(
        &self,
        x: Tensor<3>,
        noise: &mut Noise,
    ) -> (Tensor<3>, Tensor<3>) {
        let [b, _, w] = x.dims();
        // Channels-last from here on: the encoder's rows are the window's samples.
        let imu = x.swap_dims(1, 2); // [B, W, 6]
        let (embedded, _) = conv1d_rows(&self.embed_conv, imu.clone());
        let embedded = batch_norm_rows(&self.embed_bn, embedded, None, false); // [B·W, d]
        let d = embedded.dims()[1];
        let embedded = linear(&self.embed_linear, embedded).reshape([b, w, d]); // [B, W, d]
        let mut memory = embedded.clone();
        for block in &self.encoder {
            memory = noise.dropout(block.forward(memory), self.encoder_dropout);
        }
        // [B, W, 6 or d]
        let temporal_input = if self.temporal_reads_imu {
            imu
        } else {
            embedded
        };
        let temporal = super::recurrent::bilstm_forward(&self.temporal, temporal_input); // [B, W, d]
        let [_, d] = self.positions.dims();
        let positions = self.positions.val().reshape([1, w, d]);
        let mut x = temporal + positions;
        for layer in &self.decoder {
            x = layer.forward(x, memory.clone(), noise, self.decoder_dropout);
        }
        let velocity_features = residual_layer_norm(&self.velocity_norm, x.clone(), None);
        let velocity = linear(&self.velocity, velocity_features).swap_dims(1, 2);
        let raw = linear(&self.sigma, residual_layer_norm(&self.sigma_norm, x, None));
        let log_sigma = if self.log_variance_head {
            raw.clamp_min(2.0 * MIN_LOG_SIGMA) * 0.5
        } else {
            raw.clamp_min(MIN_LOG_SIGMA)
        }
        .swap_dims(1, 2);
        (velocity, log_sigma)
    }

    /// `[B, 6, W]` → `[B, 2, W]`
    pub fn forward(&self, x: Tensor<3>, noise: &mut Noise) -> Tensor<3> {
        self.forward_with_uncertainty(x, noise).0
    }
}

/// CTIN and CTIN-Conv (see `model::registry`).
pub const ARCHITECTURE: Architecture = Architecture {
    kinds: &[ModelKind::Ctin, ModelKind::CtinConv],
    build: |spec, window, device| Network::Ctin(CtinConfig::from_spec(spec, window).init(device)),
    flops: |spec, window| CtinConfig::from_spec(spec, window).flops(),
    check_knobs,
};

/// CTIN's knobs on the widths they resolve to.
fn check_knobs(spec: &ModelSpec, window: usize) -> Result<(), RangeError> {
    let c = CtinConfig::from_spec(spec, window);
    // Each knob's own range is the schema's (`spec::schema`); here, how they fit together.
    if !c.width.is_multiple_of(c.heads) || !c.bottleneck.is_multiple_of(c.heads) {
        return Err(knob_error(
            "ctin.heads",
            format!(
                "{} heads must divide the width ({}) and the bottleneck ({})",
                c.heads, c.width, c.bottleneck
            ),
        ));
    }
    if !c.width.is_multiple_of(2) {
        return Err(knob_error(
            "ctin.width",
            format!(
                "{} is odd: the BiLSTM gives half the width to each direction",
                c.width
            ),
        ));
    }
    if c.attention && !c.bottleneck.is_multiple_of(c.groups) {
        return Err(knob_error(
            "ctin.groups",
            format!(
                "{} groups must divide the bottleneck ({})",
                c.groups, c.bottleneck
            ),
        ));
    }
    if c.kernel.is_multiple_of(2) {
        return Err(knob_error(
            "ctin.kernel",
            format!("{} is even: expected an odd kernel", c.kernel),
        ));
    }
    if !(0.0..1.0).contains(&c.decoder_dropout) {
        return Err(knob_error(
            "ctin.decoder_dropout",
            format!("{} is not a probability below 1", c.decoder_dropout),
        ));
    }
    Ok(())
}
