//! A 1-D convolution computed as one matrix product over the whole batch.
//!
//! burn's CPU backend convolves one batch element at a time: each product is
//! `[out, in·k] × [in·k, length]`, and at the lengths these networks reach (R-ResNet's 50 down to
//! 7 samples) `length` is so narrow that gemm runs its narrowest kernels, forwards and in the
//! backward convolutions alike (most of an R-ResNet step, in a profile). Gathered channels-last,
//! the k taps make one `[batch·length, k·in] × [k·in, out]` product instead, tall enough for the
//! wide kernels, and autodiff's matmul backward is two more such products. The parameters stay
//! burn's own `Conv1d`'s, so weights, initialisation and checkpoints do not change.

use burn::nn::PaddingConfig1d;
use burn::nn::conv::Conv1d;
use burn::tensor::{Slice, Tensor, ops::PadMode};

/// `conv.forward(x)` for `x: [B, in, L]` → `[B, out, L_out]`, as one product.
pub fn conv1d(conv: &Conv1d, x: Tensor<3>) -> Tensor<3> {
    // Our networks pad explicitly; `Same` (burn's own rule) goes to burn, as grouped
    // convolutions do (their products are per group and small either way).
    let (left, right) = match conv.padding {
        PaddingConfig1d::Explicit(left, right) => (left, right),
        PaddingConfig1d::Valid => (0, 0),
        PaddingConfig1d::Same => return conv.forward(x),
    };
    // Without gradients to track (evaluation), burn's forward convolution needs no gathered
    // copy, and batching showed no inference gain within the noise: the gain is in training.
    let weight = conv.weight.val(); // [out, in, k]
    if conv.groups != 1 || !weight.is_require_grad() {
        return conv.forward(x);
    }
    let [batch, channels, length] = x.dims();
    let kernel = conv.kernel_size;
    let span = conv.dilation * (kernel - 1) + 1;
    let padded = length + left + right;
    assert!(padded >= span, "convolution input shorter than its kernel");
    let length_out = (padded - span) / conv.stride + 1;

    let x = x.swap_dims(1, 2); // [B, L, in]
    let x = if left + right > 0 {
        x.pad([(left, right), (0, 0)], PadMode::Constant(0.0))
    } else {
        x
    };
    // Tap j of output sample t reads input sample t·stride + j·dilation.
    let tap = |j: usize| {
        let start = j * conv.dilation;
        let end = start + conv.stride * (length_out - 1) + 1;
        let along_time = Slice::new(start as isize, Some(end as isize), conv.stride as isize);
        x.clone().slice([Slice::full(), along_time, Slice::full()]) // [B, L_out, in]
    };
    let columns = if kernel == 1 {
        tap(0)
    } else {
        Tensor::cat((0..kernel).map(tap).collect(), 2) // [B, L_out, k·in], tap-major
    };
    let columns = columns.reshape([batch * length_out, kernel * channels]);

    let channels_out = weight.dims()[0];
    // Row j·in + c of the product's right side is weight[:, c, j], matching the columns.
    let weight = weight
        .permute([2, 1, 0])
        .reshape([kernel * channels, channels_out]);
    let mut y = columns.matmul(weight); // [B·L_out, out]
    if let Some(bias) = &conv.bias {
        y = y + bias.val().unsqueeze_dim(0);
    }
    y.reshape([batch, length_out, channels_out]).swap_dims(1, 2)
}
