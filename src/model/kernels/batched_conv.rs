//! A 1-D convolution computed as one matrix product over the whole batch.
//!
//! burn's CPU backend convolves one batch element at a time: each product is
//! `[out, in·k] × [in·k, length]`, and at the lengths these networks reach (R-ResNet's 50 down to
//! 7 samples) `length` is so narrow that gemm runs its narrowest kernels, forwards and in the
//! backward convolutions alike (most of an R-ResNet step, in a profile). Gathered channels-last,
//! the k taps make one `[batch·length, k·in] × [k·in, out]` product instead, tall enough for the
//! wide kernels, and autodiff's matmul backward is two more such products. The parameters stay
//! burn's own `Conv1d`'s, so weights, initialisation and checkpoints do not change.
//!
//! The gather is one autodiff operation ([`taps`]), parallel over the batch, with a scatter-add
//! as its backward pass. Built from burn's pad, slices and concatenation instead, the backward
//! pass made a zero tensor of the input's size per tap and added them up, on one thread.
//! [`conv1d_rows`] keeps activations channels-last from one convolution to the next (R-ResNet),
//! so no layout copy sits between them.

use burn::backend::TensorMetadata;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::nn::PaddingConfig1d;
use burn::nn::conv::Conv1d;
use burn::tensor::{DType, Slice, Tensor, ops::PadMode};
use rayon::prelude::*;

use super::flex_buffers::{contiguous, from_values, new_written, values};
use super::matmul::{affine_rows, grouped_matmul_rows, matmul_rows};

type Tracked = Autodiff<Flex>;

/// `conv.forward(x)` for `x: [B, in, L]` → `[B, out, L_out]`, as one product (one per group).
pub fn conv1d(conv: &Conv1d, x: Tensor<3>) -> Tensor<3> {
    // Without gradients to track (evaluation), burn's forward convolution needs no gathered
    // copy, and batching showed no inference gain within the noise for ungrouped convolutions:
    // the gain is in training. burn's grouped convolution, though, is one narrow product per
    // batch element and group, in evaluation too (a third of an R-ResNet-Atts step, profiled).
    let same = matches!(conv.padding, PaddingConfig1d::Same);
    if same || (conv.groups == 1 && !conv.weight.is_require_grad()) {
        return conv.forward(x);
    }
    let [batch, _, _] = x.dims();
    let (rows, length_out) = conv1d_rows(conv, x.swap_dims(1, 2));
    let channels_out = rows.dims()[1];
    rows.reshape([batch, length_out, channels_out])
        .swap_dims(1, 2)
}

/// The convolution of channels-last `x: [B, L, in]`: the product `[B·L_out, out]` (row b·L_out + t
/// is sample t of batch element b) and `L_out`. Convolutions with explicit padding (or none), as
/// R-ResNet's are; `Same` padding panics. A grouped convolution is one batched product over its
/// groups.
pub fn conv1d_rows(conv: &Conv1d, x: Tensor<3>) -> (Tensor<2>, usize) {
    conv1d_rows_with(conv, conv.weight.val(), x)
}

/// [`conv1d`] with `weight` `[out, in, k]` in place of the module's own (a weight computed from
/// other parameters: weight normalisation), as one product in training and in evaluation alike.
pub fn conv1d_with(conv: &Conv1d, weight: Tensor<3>, x: Tensor<3>) -> Tensor<3> {
    let [batch, _, _] = x.dims();
    let (rows, length_out) = conv1d_rows_with(conv, weight, x.swap_dims(1, 2));
    let channels_out = rows.dims()[1];
    rows.reshape([batch, length_out, channels_out])
        .swap_dims(1, 2)
}

/// [`conv1d_rows`] with `weight` `[out, in, k]` in place of the module's own.
pub fn conv1d_rows_with(conv: &Conv1d, weight: Tensor<3>, x: Tensor<3>) -> (Tensor<2>, usize) {
    let (left, right) = match conv.padding {
        PaddingConfig1d::Explicit(left, right) => (left, right),
        PaddingConfig1d::Valid => (0, 0),
        PaddingConfig1d::Same => panic!("conv1d_rows needs explicit padding"),
    };
    let [batch, length, channels] = x.dims();
    let kernel = conv.kernel_size;
    let groups = conv.groups;
    let span = conv.dilation * (kernel - 1) + 1;
    let padded = length + left + right;
    assert!(padded >= span, "convolution input shorter than its kernel");
    let geometry = Taps {
        kernel,
        stride: conv.stride,
        dilation: conv.dilation,
        left,
        length_out: (padded - span) / conv.stride + 1,
        groups,
    };
    let pointwise = kernel == 1 && conv.stride == 1 && (left, right) == (0, 0) && groups == 1;
    let columns = if pointwise {
        // A 1×1 convolution's columns are its input's rows: no gather.
        x.reshape([batch * length, channels])
    } else {
        taps(x, geometry) // [g·B·L_out, k·in/g]: per group, tap-major rows
    };
    let rows = columns.dims()[0] / groups;

    // weight: [out, in/g, k]
    let [channels_out, group_in, _] = weight.dims();
    let y = if groups == 1 {
        // Row j·in + c of the product's right side is weight[:, c, j], matching the columns.
        let weight = taps_major(weight, 1).reshape([kernel * channels, channels_out]);
        match &conv.bias {
            // The bias added in the product's node, not by a broadcast add after it.
            Some(bias) => {
                return (
                    affine_rows(columns, weight, bias.val()),
                    geometry.length_out,
                );
            }
            None => matmul_rows(columns, weight),
        }
    } else {
        let weight = taps_major(weight, groups);
        grouped_matmul_rows(columns.reshape([groups, rows, kernel * group_in]), weight)
    };
    let y = match &conv.bias {
        Some(bias) => y + bias.val().unsqueeze_dim(0),
        None => y,
    };
    (y, geometry.length_out)
}

/// The right factors of a convolution's products: `weight` `[out, in/g, k]` → `[g, k·in/g, out/g]`,
/// group i's row j·in/g + c holding weight[i·out/g + o, c, j] in column o (the columns' order,
/// tap-major), as one parallel pass of [`reorder_taps_major`]. In training it is an autodiff node
/// whose backward pass is the inverse reorder ([`reorder_from_taps_major`]), also one parallel
/// pass. burn's permute and reshape copied the weight element by element through a strided
/// iterator, on one thread, and their backward pass copied its gradient back the same way: a
/// sixth of an R-ResNet evaluation, and a quarter of the training thread's samples in an R-ResNet
/// step at 2 threads, on a Zen 5 EPYC. burn's permute elsewhere (another backend or element type).
pub fn taps_major(weight: Tensor<3>, groups: usize) -> Tensor<3> {
    let [channels_out, group_in, kernel] = weight.dims();
    let group_out = channels_out / groups;
    let dims = [channels_out, group_in, kernel];
    let shape = [groups, kernel * group_in, group_out];
    if weight.dtype() == DType::F32 {
        if let Ok(w) = weight.clone().try_into_primitive::<Tracked>() {
            let reordered = from_values(
                reorder_taps_major(&values(w.primitive()), dims, groups),
                shape,
            );
            // Its backward pass needs no state: the gradient is reordered by `dims` alone.
            let output = TapsMajorStep { dims, groups }
                .prepare::<NoCheckpointing>([w.node()])
                .compute_bound()
                .stateless(reordered);
            return Tensor::from_primitive::<Tracked>(output);
        }
        if let Ok(w) = weight.clone().try_into_primitive::<Flex>() {
            let reordered = reorder_taps_major(&values(&w), dims, groups);
            return Tensor::from_primitive::<Flex>(from_values(reordered, shape));
        }
    }
    weight
        .reshape([groups, group_out, group_in, kernel])
        .permute([0, 3, 2, 1])
        .reshape([groups, kernel * group_in, group_out])
}

/// [`taps_major`]'s reordering of a row-major `[out, in/g, k]` buffer (`dims`), in parallel over
/// the output's (group, tap) blocks. Each block `[in/g, out/g]` is written row by row, 16
/// columns at a time, reading those 16 output channels' weights along their rows.
pub fn reorder_taps_major(weight: &[f32], dims: [usize; 3], groups: usize) -> Vec<f32> {
    let group_out = check_weight_dims(weight.len(), dims, groups);
    let [_, group_in, kernel] = dims;
    let mut reordered = vec![0.0f32; weight.len()];
    if reordered.is_empty() {
        return reordered;
    }
    const COLUMNS: usize = 16;
    reordered
        .par_chunks_mut(group_in * group_out)
        .enumerate()
        .for_each(|(block, out)| {
            let (group, tap) = (block / kernel, block % kernel);
            for first in (0..group_out).step_by(COLUMNS) {
                let columns = first..(first + COLUMNS).min(group_out);
                for (c, row) in out.chunks_exact_mut(group_out).enumerate() {
                    for o in columns.clone() {
                        row[o] = weight[((group * group_out + o) * group_in + c) * kernel + tap];
                    }
                }
            }
        });
    reordered
}

/// The inverse of [`reorder_taps_major`]: a `[g, k·in/g, out/g]` buffer (the weight's gradient
/// as the products leave it) back to the weight's `[out, in/g, k]` (`dims`), in parallel over
/// blocks of 16 output channels. A block reads its 16 adjacent values from each row of the
/// buffer and writes them down its 16 rows: reading one channel's column at a time instead
/// missed the cache on every value once a layer's buffer outgrew L2.
pub fn reorder_from_taps_major(reordered: &[f32], dims: [usize; 3], groups: usize) -> Vec<f32> {
    let group_out = check_weight_dims(reordered.len(), dims, groups);
    let [_, group_in, kernel] = dims;
    let mut weight = vec![0.0f32; reordered.len()];
    if weight.is_empty() {
        return weight;
    }
    const CHANNELS: usize = 16;
    let row = group_in * kernel; // one output channel's weights
    weight
        .par_chunks_mut(group_out * row)
        .enumerate()
        .for_each(|(group, group_weight)| {
            let block = &reordered[group * group_out * row..][..group_out * row];
            group_weight
                .par_chunks_mut(CHANNELS * row)
                .enumerate()
                .for_each(|(part, rows)| {
                    let first = part * CHANNELS;
                    let channels = rows.len() / row;
                    for tap in 0..kernel {
                        for c in 0..group_in {
                            let from = &block[(tap * group_in + c) * group_out + first..];
                            for (o, &value) in from[..channels].iter().enumerate() {
                                rows[o * row + c * kernel + tap] = value;
                            }
                        }
                    }
                });
        });
    weight
}

/// Panics unless `len` values make a weight of `dims` `[out, in/g, k]` in `groups` equal groups;
/// returns out/g.
fn check_weight_dims(len: usize, dims: [usize; 3], groups: usize) -> usize {
    let [channels_out, group_in, kernel] = dims;
    assert_eq!(len, channels_out * group_in * kernel, "weight of {dims:?}");
    assert!(
        groups > 0 && channels_out.is_multiple_of(groups),
        "{groups} groups of {channels_out}"
    );
    channels_out / groups
}

/// [`taps_major`] as an autodiff node: its backward pass reorders the gradient back.
#[derive(Debug)]
struct TapsMajorStep {
    /// The weight's `[out, in/g, k]`.
    dims: [usize; 3],
    groups: usize,
}

impl Backward<Flex, 1> for TapsMajorStep {
    type State = ();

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
        let weight_grad = reorder_from_taps_major(&values(&grad), self.dims, self.groups);
        grads.register::<Flex>(node.id, from_values(weight_grad, self.dims));
    }
}

/// Where a convolution's taps read: output sample t's tap j is input sample
/// t·stride + j·dilation − left (zero outside the input). `groups` splits the channels into
/// that many equal groups, each gathered into a block of rows of its own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Taps {
    pub kernel: usize,
    pub stride: usize,
    pub dilation: usize,
    pub left: usize,
    pub length_out: usize,
    pub groups: usize,
}

impl Taps {
    /// The input sample tap `j` of output sample `t` reads, if inside `length`.
    #[inline]
    pub(super) fn source(&self, t: usize, j: usize, length: usize) -> Option<usize> {
        (t * self.stride + j * self.dilation)
            .checked_sub(self.left)
            .filter(|&i| i < length)
    }
}

/// The convolution's columns: `x: [B, L, C]` → `[g·B·L_out, k·C/g]` for g groups, row
/// (i, b, t) holding tap j's C/g channels of group i at j·C/g. One group: `[B·L_out, k·C]`.
pub fn taps(x: Tensor<3>, geometry: Taps) -> Tensor<2> {
    if x.dtype() == DType::F32 {
        if let Ok(xp) = x.clone().try_into_primitive::<Tracked>() {
            let prepared = TapStep { geometry }
                .prepare::<NoCheckpointing>([xp.node()])
                .compute_bound()
                .stateful();
            let columns = gather(xp.primitive(), geometry);
            let output = match prepared {
                OpsKind::Tracked(prep) => prep.finish(xp.primitive().shape().dims::<3>(), columns),
                OpsKind::UnTracked(prep) => prep.finish(columns),
            };
            return Tensor::from_primitive::<Tracked>(output);
        }
        if let Ok(xp) = x.clone().try_into_primitive::<Flex>() {
            return Tensor::from_primitive::<Flex>(gather(&xp, geometry));
        }
    }
    taps_reference(x, geometry)
}

/// [`taps`] in burn's operations: pad, one strided slice per tap, concatenation, and the groups
/// moved outermost.
pub fn taps_reference(x: Tensor<3>, geometry: Taps) -> Tensor<2> {
    let [batch, length, channels] = x.dims();
    let Taps {
        kernel,
        stride,
        dilation,
        left,
        length_out,
        groups,
    } = geometry;
    // Enough on the right for the last tap of the last sample.
    let right =
        ((length_out - 1) * stride + (kernel - 1) * dilation + 1).saturating_sub(left + length);
    let x = x.pad([(left, right), (0, 0)], PadMode::Constant(0.0));
    let tap = |j: usize| {
        let start = j * dilation;
        let end = start + stride * (length_out - 1) + 1;
        let along_time = Slice::new(start as isize, Some(end as isize), stride as isize);
        x.clone().slice([Slice::full(), along_time, Slice::full()]) // [B, L_out, C]
    };
    let columns = Tensor::cat((0..kernel).map(tap).collect(), 2); // [B, L_out, k·C]
    let group_channels = channels / groups;
    columns
        .reshape([batch * length_out, kernel, groups, group_channels])
        .permute([2, 0, 1, 3])
        .reshape([groups * batch * length_out, kernel * group_channels])
}

/// The forward gather, parallel over groups and batch elements.
fn gather(x: &FlexTensor, geometry: Taps) -> FlexTensor {
    let [batch, length, channels] = x.shape().dims::<3>();
    let x = contiguous(x.clone());
    let xs: &[f32] = x.as_slice().expect("`contiguous` made it one run");
    let group_channels = channels / geometry.groups;
    let row = geometry.kernel * group_channels;
    let rows = geometry.groups * batch * geometry.length_out;
    // Chunk g·B + b: group g's rows of batch element b, every value written once (a padding
    // tap's as zeros), so the buffer is never zeroed first.
    let columns = new_written(rows * row, geometry.length_out * row, |chunk, out| {
        let (group, element) = (chunk / batch, chunk % batch);
        let x = &xs[element * length * channels..][..length * channels];
        let first = group * group_channels;
        for t in 0..geometry.length_out {
            for j in 0..geometry.kernel {
                match geometry.source(t, j, length) {
                    Some(i) => out.extend(&x[i * channels + first..][..group_channels]),
                    None => out.zeros(group_channels),
                }
            }
        }
    });
    from_values(columns, [rows, row])
}

#[derive(Debug)]
struct TapStep {
    geometry: Taps,
}

impl Backward<Flex, 1> for TapStep {
    /// The input's shape `[B, L, C]`.
    type State = [usize; 3];

    /// The scatter-add: each input sample collects the gradient of every tap that read it.
    fn backward(
        self,
        ops: Ops<Self::State, 1>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let grad_columns = grads.consume::<Flex>(&ops.node);
        let [Some(node)] = ops.parents else {
            return;
        };
        let [batch, length, channels] = ops.state;
        let geometry = self.geometry;
        let grad_columns = contiguous(grad_columns);
        let dcols: &[f32] = grad_columns
            .as_slice()
            .expect("`contiguous` made it one run");
        let group_channels = channels / geometry.groups;
        let row = geometry.kernel * group_channels;
        let chunk = geometry.length_out * row; // one group's rows of one batch element
        let mut dx = vec![0.0f32; batch * length * channels];
        if !dx.is_empty() {
            dx.par_chunks_mut(length * channels)
                .enumerate()
                .for_each(|(element, dx)| {
                    for group in 0..geometry.groups {
                        let dcols = &dcols[(group * batch + element) * chunk..][..chunk];
                        let first = group * group_channels;
                        for (t, dcols) in dcols.chunks_exact(row).enumerate() {
                            for (j, d) in dcols.chunks_exact(group_channels).enumerate() {
                                if let Some(i) = geometry.source(t, j, length) {
                                    let target = &mut dx[i * channels + first..][..group_channels];
                                    for (x, d) in target.iter_mut().zip(d) {
                                        *x += d;
                                    }
                                }
                            }
                        }
                    }
                });
        }
        let dx = from_values(dx, [batch, length, channels]);
        grads.register::<Flex>(node.id, dx);
    }
}
