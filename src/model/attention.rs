//! CTIN's two attention modules, shared by CTIN's spatial encoder and R-ResNet-Atts: the
//! CoTNet-style local self-attention and the global multi-head self-attention.
//!
//! Each has two forwards on the same parameters: `forward_rows`, channels-last `[B, W, c]`
//! → `[B, W, c]`, which the networks run (each 1×1 convolution is one product over the batch's
//! samples, each batch norm one fused node, and no layout copy sits between them), and
//! `forward`, channels-first `[B, c, W]` → `[B, c, W]` as CoTNet's and RoNIN's code read,
//! composed of burn's layers and the batched convolution: the reference the tests hold
//! `forward_rows` to.

use super::batch_norm::batch_norm_rows;
use super::batched_conv::{conv1d, conv1d_rows};
use super::fused_attention::attention;
use super::kernels::layout::swap_middle;
use super::kernels::local_attention::{mix_branches, neighbourhood_sum};
use super::same_conv as conv;
use crate::spec::LocalWeights;
use burn::module::Module;
use burn::nn::conv::Conv1d;
use burn::nn::{BatchNorm, BatchNormConfig, Linear, LinearConfig};
use burn::tensor::activation::{relu, softmax};
use burn::tensor::{Device, Tensor};

/// Local self-attention in the style of CoTNet, in one dimension: a grouped k-wide convolution
/// gives the static context C1; attention weights over each sample's k neighbours come from the
/// concatenation [C1, X] through two 1×1 convolutions (one set per channel group), then either
/// the paper's γ = ReLU(W_γ[Q, K]) (`LocalWeights::Relu`, unnormalised) or a softmax over the
/// neighbours (`LocalWeights::Softmax`); the dynamic context C2 is the weighted sum of the
/// neighbours' values; C1 and C2 are fused by a softmax over the two, from their pooled sum
/// (CoTNet's attention fusion). W_γ is two 1×1 convolutions with batch norm and ReLU between,
/// as in CoTNet, where the paper writes one: the paper does not say how W_γ's output is grouped,
/// and CoTNet's two-layer form is the one its local attention cites.
#[derive(Module, Debug)]
pub struct LocalAttention {
    key: Conv1d,
    key_bn: BatchNorm,
    value: Conv1d,
    value_bn: BatchNorm,
    weight1: Conv1d,
    weight_bn: BatchNorm,
    weight2: Conv1d,
    fuse1: Linear,
    fuse2: Linear,
    kernel: usize,
    groups: usize,
    /// `true`: softmax over the neighbours; `false`: the paper's ReLU. (A module field must be
    /// a module or a plain value.)
    softmax_weights: bool,
}

impl LocalAttention {
    /// `groups` must divide `channels` (checked at plan time, see `model::check_knobs`).
    pub fn new(
        channels: usize,
        kernel: usize,
        groups: usize,
        weights: LocalWeights,
        device: &Device,
    ) -> Self {
        assert!(
            channels.is_multiple_of(groups),
            "{groups} groups do not divide {channels} channels"
        );
        let hidden = (channels / 2).max(1);
        LocalAttention {
            key: conv(channels, channels, kernel, groups, device),
            key_bn: BatchNormConfig::new(channels).init(device),
            value: conv(channels, channels, 1, 1, device),
            value_bn: BatchNormConfig::new(channels).init(device),
            weight1: conv(2 * channels, hidden, 1, 1, device),
            weight_bn: BatchNormConfig::new(hidden).init(device),
            weight2: conv(hidden, kernel * groups, 1, 1, device),
            fuse1: LinearConfig::new(channels, hidden).init(device),
            fuse2: LinearConfig::new(hidden, 2 * channels).init(device),
            kernel,
            groups,
            softmax_weights: weights == LocalWeights::Softmax,
        }
    }

    /// `[B, c, W]` → `[B, c, W]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, c, w] = x.dims();
        let (k, g) = (self.kernel, self.groups);
        let static_context = relu(self.key_bn.forward(conv1d(&self.key, x.clone()))); // C1 [B, c, W]
        let value = self.value_bn.forward(conv1d(&self.value, x.clone())); // [B, c, W]
        let weights = relu(self.weight_bn.forward(conv1d(
            &self.weight1,
            Tensor::cat(vec![static_context.clone(), x], 1),
        )));
        let weights = conv1d(&self.weight2, weights).reshape([b, g, k, w]); // [B, g, k, W]
        let weights = if self.softmax_weights {
            softmax(weights, 2)
        } else {
            relu(weights)
        };
        // The values of each sample's k neighbours (zero beyond the window's ends).
        let pad = Tensor::<3>::zeros([b, c, k / 2], &value.device());
        let padded = Tensor::cat(vec![pad.clone(), value, pad], 2); // [B, c, W + k − 1]
        let mut dynamic_context = Tensor::<4>::zeros([b, g, c / g, w], &padded.device());
        for i in 0..k {
            let neighbour = padded
                .clone()
                .slice([0..b, 0..c, i..i + w])
                .reshape([b, g, c / g, w]);
            let weight = weights.clone().slice([0..b, 0..g, i..i + 1, 0..w]); // [B, g, 1, W]
            dynamic_context = dynamic_context + neighbour * weight;
        }
        let dynamic_context = dynamic_context.reshape([b, c, w]); // C2
        // Fusion: one weight per branch and channel, from the pooled sum of both.
        let pooled = (static_context.clone() + dynamic_context.clone())
            .mean_dim(2)
            .reshape([b, c]);
        let branch = self
            .fuse2
            .forward(relu(self.fuse1.forward(pooled)))
            .reshape([b, 2, c, 1]);
        let branch = softmax(branch, 1);
        let a1 = branch
            .clone()
            .slice([0..b, 0..1, 0..c, 0..1])
            .reshape([b, c, 1]);
        let a2 = branch.slice([0..b, 1..2, 0..c, 0..1]).reshape([b, c, 1]);
        static_context * a1 + dynamic_context * a2
    }

    /// [`LocalAttention::forward`] channels-last: `[B, W, c]` → `[B, W, c]`, the same
    /// arithmetic in another memory order.
    pub fn forward_rows(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, w, c] = x.dims();
        let (k, g) = (self.kernel, self.groups);
        let samples = b * w;
        let (key, _) = conv1d_rows(&self.key, x.clone());
        let static_context = batch_norm_rows(&self.key_bn, key, None, true); // C1 [B·W, c]
        let (value, _) = conv1d_rows(&self.value, x.clone());
        let value = batch_norm_rows(&self.value_bn, value, None, false); // [B·W, c]
        let joint = Tensor::cat(vec![static_context.clone(), x.reshape([samples, c])], 1); // [B·W, 2c]
        let (hidden, _) = conv1d_rows(&self.weight1, joint.reshape([b, w, 2 * c]));
        let hidden = batch_norm_rows(&self.weight_bn, hidden, None, true);
        let hidden_width = hidden.dims()[1];
        let (weights, _) = conv1d_rows(&self.weight2, hidden.reshape([b, w, hidden_width]));
        let weights = weights.reshape([b, w, g, k]); // neighbour i of group g at [.., g, i]
        let weights = if self.softmax_weights {
            softmax(weights, 3)
        } else {
            relu(weights)
        };
        // The values of each sample's k neighbours (zero beyond the window's ends), weighted.
        let dynamic_context = neighbourhood_sum(value.reshape([b, w, c]), weights); // C2
        let static_context = static_context.reshape([b, w, c]);
        // Fusion: one weight per branch and channel, from the pooled sum of both.
        let pooled = (static_context.clone() + dynamic_context.clone())
            .mean_dim(1)
            .reshape([b, c]);
        let branch = self
            .fuse2
            .forward(relu(self.fuse1.forward(pooled)))
            .reshape([b, 2, c]);
        mix_branches(static_context, dynamic_context, softmax(branch, 1))
    }
}

/// Global multi-head self-attention over the window's samples, Q, K and V from three separate
/// 1×1 convolutions, scaled dot-product softmax.
#[derive(Module, Debug)]
pub struct GlobalAttention {
    query: Conv1d,
    key: Conv1d,
    value: Conv1d,
    heads: usize,
}

impl GlobalAttention {
    /// `heads` must divide `channels` (checked at plan time, see `model::check_knobs`).
    pub fn new(channels: usize, heads: usize, device: &Device) -> Self {
        assert!(
            channels.is_multiple_of(heads),
            "{heads} heads do not divide {channels} channels"
        );
        GlobalAttention {
            query: conv(channels, channels, 1, 1, device),
            key: conv(channels, channels, 1, 1, device),
            value: conv(channels, channels, 1, 1, device),
            heads,
        }
    }

    /// `[B, c, W]` → `[B, c, W]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, c, w] = x.dims();
        let h = self.heads;
        let split = |t: Tensor<3>| t.reshape([b, h, c / h, w]).swap_dims(2, 3); // [B, h, W, c/h]
        let q = split(conv1d(&self.query, x.clone()));
        let k = split(conv1d(&self.key, x.clone()));
        let v = split(conv1d(&self.value, x));
        let context = attention(q, k, v, false); // [B, h, W, c/h]
        context.swap_dims(2, 3).reshape([b, c, w])
    }

    /// [`GlobalAttention::forward`] channels-last: `[B, W, c]` → `[B, W, c]`.
    pub fn forward_rows(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, w, c] = x.dims();
        let h = self.heads;
        let split = |conv: &Conv1d| {
            let (rows, _) = conv1d_rows(conv, x.clone()); // [B·W, c]
            swap_middle(rows.reshape([b, w, h, c / h])) // [B, h, W, c/h]
        };
        let context = attention(
            split(&self.query),
            split(&self.key),
            split(&self.value),
            false,
        );
        swap_middle(context).reshape([b, w, c])
    }
}
