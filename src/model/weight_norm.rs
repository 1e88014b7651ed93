//! Weight normalisation (Salimans & Kingma 2016) of a 1-D convolution, as RoNIN's TCN wraps
//! its convolutions (PyTorch's `weight_norm`, dimension 0): the weight is w = g · v / ‖v‖ per
//! output channel, with the direction v and the length g learned separately. As in PyTorch,
//! g starts at ‖v‖, so the initial weight is burn's initialisation of v.

use super::batched_conv::{conv1d_rows_with, conv1d_with};
use burn::module::{Module, Param};
use burn::nn::conv::Conv1d;
use burn::tensor::Tensor;

#[derive(Module, Debug)]
pub struct WeightNormConv1d {
    /// Holds the direction v as its weight `[out, in, k]`, the bias and the geometry.
    conv: Conv1d,
    /// The length g of each output channel's weight `[out]`.
    gain: Param<Tensor<1>>,
}

impl WeightNormConv1d {
    pub fn new(conv: Conv1d) -> Self {
        // Computed from v's values, not through its graph: g is a parameter of its own.
        let gain = direction_norm(conv.weight.val().detach()).detach();
        WeightNormConv1d {
            conv,
            gain: Param::from_tensor(gain),
        }
    }

    /// The effective weight g · v / ‖v‖ `[out, in, k]`.
    pub fn weight(&self) -> Tensor<3> {
        let v = self.conv.weight.val();
        let [out, _, _] = v.dims();
        let scale = (self.gain.val() / direction_norm(v.clone())).reshape([out, 1, 1]);
        v * scale
    }

    /// `[B, in, L]` → `[B, out, L_out]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        conv1d_with(&self.conv, self.weight(), x)
    }

    /// Channels-last `[B, L, in]` → `[B, L_out, out]`, as one product over the batch.
    pub fn forward_channels_last(&self, x: Tensor<3>) -> Tensor<3> {
        let [batch, _, _] = x.dims();
        let (rows, length_out) = conv1d_rows_with(&self.conv, self.weight(), x);
        let channels_out = rows.dims()[1];
        rows.reshape([batch, length_out, channels_out])
    }
}

/// ‖v_o‖ over each output channel's inputs and taps: `[out, in, k]` → `[out]`.
fn direction_norm(v: Tensor<3>) -> Tensor<1> {
    let [out, _, _] = v.dims();
    v.powf_scalar(2.0)
        .sum_dim(2)
        .sum_dim(1)
        .reshape([out])
        .sqrt()
}
