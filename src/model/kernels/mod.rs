//! The fused operations the networks are built from, each one autodiff operation with its own
//! backward pass over burn's CPU buffers: batch norm with its residual and ReLU, layer norm with
//! the residual add and dropout before it, the batched 1-D
//! convolution (grouped too), max pooling channels-last, scaled dot-product attention, the local attention's weighted
//! neighbourhood sum and branch fusion, the attention heads' split and merge, the LSTM
//! layer, PReLU, the matrix products of tensors into buffers of their own (`matmul`: plain,
//! grouped and rank-4, and linear layers through them) and of plain buffers (strided over gemm,
//! and packed for the LSTM's steps), and the element-wise vector kernels they share (AVX-512,
//! AVX2 + FMA or the baseline, as the CPU has them or `CTIN_EXP_SIMD` forces). The architectures
//! that use them are one level up, one file each.

pub mod batch_norm;
pub mod batched_conv;
pub mod flex_buffers;
pub mod fused_attention;
pub mod layer_norm;
pub mod layout;
pub mod local_attention;
pub mod matmul;
pub mod max_pool;
pub mod packed_product;
pub mod prelu;
pub mod product;
pub mod recurrent;
pub mod vector;
