//! 1-D max pooling of channels-last activations (`[B, L, C]`) as one autodiff node.
//!
//! burn pools channels-first, through its 2-D and then 3-D pooling with an index tensor, one
//! batch element after another: a tenth of an R-ResNet step in a profile, plus the two layout
//! copies around it (R-ResNet's activations are channels-last). Here one pass per batch element
//! (in parallel) takes each output's maximum over its taps and keeps where it came from, and the
//! backward pass adds each output's gradient onto that input sample.
//!
//! As burn's and PyTorch's: padding never wins (it is −∞), the first of equal maxima is taken,
//! and a NaN among the taps is the output (and takes the gradient).

use burn::backend::TensorMetadata;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::nn::PaddingConfig1d;
use burn::nn::pool::MaxPool1d;
use burn::tensor::{DType, Tensor};
use rayon::prelude::*;

use super::batched_conv::Taps;
use super::flex_buffers::{contiguous, from_values};

type Tracked = Autodiff<Flex>;

/// `pool.forward(x)` for channels-last `x: [B, L, C]` → `[B, L_out, C]`. Explicit (or no)
/// padding, floor mode, on burn's CPU backend with f32 tensors; anything else takes burn's
/// pooling channels-first.
pub fn max_pool_rows(pool: &MaxPool1d, x: Tensor<3>) -> Tensor<3> {
    let padding = match pool.padding {
        PaddingConfig1d::Explicit(left, right) => Some((left, right)),
        PaddingConfig1d::Valid => Some((0, 0)),
        PaddingConfig1d::Same => None,
    };
    let [_, length, _] = x.dims();
    let span = pool.dilation * (pool.kernel_size - 1) + 1;
    let geometry = padding
        .filter(|&(left, right)| !pool.ceil_mode && length + left + right >= span)
        .map(|(left, right)| Taps {
            kernel: pool.kernel_size,
            stride: pool.stride,
            dilation: pool.dilation,
            left,
            length_out: (length + left + right - span) / pool.stride + 1,
            groups: 1,
        });
    if let (Some(geometry), DType::F32) = (geometry, x.dtype()) {
        if let Ok(xp) = x.clone().try_into_primitive::<Tracked>() {
            let prepared = PoolStep { geometry }
                .prepare::<NoCheckpointing>([xp.node()])
                .compute_bound()
                .stateful();
            let (output, sources) = forward(xp.primitive(), geometry);
            let output = match prepared {
                OpsKind::Tracked(prep) => {
                    let shape = xp.primitive().shape().dims::<3>();
                    prep.finish((shape, sources), output)
                }
                OpsKind::UnTracked(prep) => prep.finish(output),
            };
            return Tensor::from_primitive::<Tracked>(output);
        }
        if let Ok(xp) = x.clone().try_into_primitive::<Flex>() {
            return Tensor::from_primitive::<Flex>(forward(&xp, geometry).0);
        }
    }
    pool.forward(x.swap_dims(1, 2)).swap_dims(1, 2)
}

/// The pooled values `[B, L_out, C]` and, for each, the input sample it came from (`u32::MAX`
/// where every tap is padding, which no output of a valid pooling is).
fn forward(x: &FlexTensor, geometry: Taps) -> (FlexTensor, Vec<u32>) {
    let [batch, length, channels] = x.shape().dims::<3>();
    let x = contiguous(x.clone());
    let xs: &[f32] = x.as_slice().expect("`contiguous` made it one run");
    let out_len = geometry.length_out * channels;
    let mut output = vec![f32::NEG_INFINITY; batch * out_len];
    let mut sources = vec![u32::MAX; batch * out_len];
    if !output.is_empty() {
        output
            .par_chunks_mut(out_len)
            .zip(sources.par_chunks_mut(out_len))
            .zip(xs.par_chunks(length * channels))
            .for_each(|((out, from), x)| {
                for t in 0..geometry.length_out {
                    let row = t * channels..(t + 1) * channels;
                    let (out, from) = (&mut out[row.clone()], &mut from[row]);
                    for j in 0..geometry.kernel {
                        let Some(i) = geometry.source(t, j, length) else {
                            continue;
                        };
                        let tap = &x[i * channels..(i + 1) * channels];
                        for ((best, from), &v) in out.iter_mut().zip(from.iter_mut()).zip(tap) {
                            // The first maximum wins; a NaN wins and stays.
                            if !best.is_nan() && (v > *best || v.is_nan() || *from == u32::MAX) {
                                *best = v;
                                *from = i as u32;
                            }
                        }
                    }
                }
            });
    }
    (
        from_values(output, [batch, geometry.length_out, channels]),
        sources,
    )
}

#[derive(Debug)]
struct PoolStep {
    geometry: Taps,
}

impl Backward<Flex, 1> for PoolStep {
    /// The input's shape `[B, L, C]` and each output's source sample.
    type State = ([usize; 3], Vec<u32>);

    fn backward(
        self,
        ops: Ops<Self::State, 1>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<Flex>(&ops.node);
        let [Some(node)] = ops.parents else {
            return;
        };
        let ([batch, length, channels], sources) = ops.state;
        let grad = contiguous(grad);
        let dy: &[f32] = grad.as_slice().expect("`contiguous` made it one run");
        let out_len = self.geometry.length_out * channels;
        let mut dx = vec![0.0f32; batch * length * channels];
        if !dx.is_empty() {
            dx.par_chunks_mut(length * channels)
                .zip(dy.par_chunks(out_len))
                .zip(sources.par_chunks(out_len))
                .for_each(|((dx, dy), from)| {
                    for (k, (&d, &i)) in dy.iter().zip(from).enumerate() {
                        if i != u32::MAX {
                            dx[i as usize * channels + k % channels] += d;
                        }
                    }
                });
        }
        grads.register::<Flex>(node.id, from_values(dx, [batch, length, channels]));
    }
}
