//! Analytic FLOP counts for the efficiency table (the paper's Table 3).
//!
//! Convention: FLOPs = 2 × the multiply-adds of the convolutions, linear layers, LSTM gate
//! products and attention products of one window's forward pass at batch 1. Biases, batch and
//! layer norms, activations, softmax and pooling are element-wise and left out (they are a few
//! per cent of the total here), as fvcore and ptflops do for matrix-product layers. The paper
//! does not say how it counted, so its figures are shown beside ours, not compared with them.

/// A 1-D convolution producing `length_out` samples of `cout` channels.
pub fn conv1d(cin: usize, cout: usize, kernel: usize, groups: usize, length_out: usize) -> u64 {
    2 * (cin / groups * kernel * cout * length_out) as u64
}

/// A linear layer applied to `rows` vectors.
pub fn linear(input: usize, output: usize, rows: usize) -> u64 {
    2 * (input * output * rows) as u64
}

/// One LSTM direction over `steps` samples: four gates, each an input and a recurrent product.
pub fn lstm(input: usize, hidden: usize, steps: usize) -> u64 {
    2 * (4 * hidden * (input + hidden) * steps) as u64
}

/// Scaled dot-product attention of `queries` over `keys` at total width `width` (all heads):
/// the score matrix and the weighted sum of the values.
pub fn attention(queries: usize, keys: usize, width: usize) -> u64 {
    2 * 2 * (queries * keys * width) as u64
}
