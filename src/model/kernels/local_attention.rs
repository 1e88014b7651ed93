//! The local attention's (R-ResNet-Atts, `model::attention::LocalAttention`) element-wise
//! operations, each one autodiff operation: the dynamic context ([`neighbourhood_sum`]), and
//! the fusion of the static and dynamic contexts by their per-channel branch weights
//! ([`mix_branches`]).
//!
//! The dynamic context: each sample's output is the sum of its `k` neighbours' values (zero
//! beyond the window's ends), each group of channels weighted by that sample's own weight for
//! that neighbour. Built from burn's operations it was a zero pad, a concatenation, and per
//! neighbour a slice, a broadcast product and an add: `3k + 2` full-size temporaries and graph
//! nodes, whose backward passes (slice writes, tiled copies, broadcast reductions) ran below
//! burn's parallel threshold, on one thread: an eighth of an R-ResNet-Atts training step at 2
//! threads, in a profile on a Zen 5 EPYC. The fusion `C1·a1 + C2·a2`, its weights broadcast over
//! the window, was two broadcast products and an add, a twentieth of that step. Here each
//! forward pass and each backward pass is one pass, parallel over the batch's windows.
//!
//! Same arithmetic as burn's, the neighbours summed in the same order, and a neighbour beyond
//! the window's ends is a row of zeros (so a NaN or infinite weight makes its output NaN, as it
//! does there); the gradients are summed in another order and agree to float rounding (tested
//! in `tests/kernels.rs`). Other backends and element types take burn's operations
//! ([`neighbourhood_sum_reference`], [`mix_branches_reference`]).

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::tensor::{DType, Tensor};
use rayon::prelude::*;

// `values` is the operation's input's name here, so the buffer reader goes by another.
use super::flex_buffers::{from_values, record, values as values_of};

type Tracked = Autodiff<Flex>;

/// The shape of one neighbourhood sum: `values` `[B, W, c]`, `weights` `[B, W, g, k]`, sample
/// t's neighbour i being sample t + i − k/2.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Shape {
    batch: usize,
    width: usize,
    channels: usize,
    groups: usize,
    kernel: usize,
}

impl Shape {
    /// The sample neighbour `i` of sample `t` is, if inside the window.
    fn neighbour(&self, t: usize, i: usize) -> Option<usize> {
        (t + i)
            .checked_sub(self.kernel / 2)
            .filter(|&s| s < self.width)
    }

    fn group_channels(&self) -> usize {
        self.channels / self.groups
    }
}

/// `out[b, t, g·c/g + j] = Σ_i weights[b, t, g, i] · values[b, t + i − k/2, g·c/g + j]` for
/// `values: [B, W, c]` and `weights: [B, W, g, k]` → `[B, W, c]`, a neighbour beyond the window
/// a row of zeros.
pub fn neighbourhood_sum(values: Tensor<3>, weights: Tensor<4>) -> Tensor<3> {
    let [batch, width, channels] = values.dims();
    let [weight_batch, weight_width, groups, kernel] = weights.dims();
    assert!(
        (weight_batch, weight_width) == (batch, width)
            && groups > 0
            && channels.is_multiple_of(groups),
        "neighbourhood_sum: values [{batch}, {width}, {channels}], weights [{weight_batch}, \
         {weight_width}, {groups}, {kernel}]"
    );
    let shape = Shape {
        batch,
        width,
        channels,
        groups,
        kernel,
    };
    if values.dtype() == DType::F32 && weights.dtype() == DType::F32 {
        if let (Ok(v), Ok(w)) = (
            values.clone().try_into_primitive::<Tracked>(),
            weights.clone().try_into_primitive::<Tracked>(),
        ) {
            let (vp, wp) = (v.primitive().clone(), w.primitive().clone());
            let output = from_values(
                forward(&values_of(&vp), &values_of(&wp), shape),
                [batch, width, channels],
            );
            let prepared = NeighbourhoodStep { shape }
                .prepare::<NoCheckpointing>([v.node(), w.node()])
                .compute_bound()
                .stateful();
            let output = record(prepared, || (vp, wp), output);
            return Tensor::from_primitive::<Tracked>(output);
        }
        if let (Ok(v), Ok(w)) = (
            values.clone().try_into_primitive::<Flex>(),
            weights.clone().try_into_primitive::<Flex>(),
        ) {
            let output = forward(&values_of(&v), &values_of(&w), shape);
            return Tensor::from_primitive::<Flex>(from_values(output, [batch, width, channels]));
        }
    }
    neighbourhood_sum_reference(values, weights)
}

/// [`neighbourhood_sum`] from burn's own operations: the values padded with zeros, and per
/// neighbour a slice times its weight, added up.
pub fn neighbourhood_sum_reference(values: Tensor<3>, weights: Tensor<4>) -> Tensor<3> {
    let [b, w, c] = values.dims();
    let [_, _, g, k] = weights.dims();
    let pad = Tensor::<3>::zeros([b, k / 2, c], &values.device());
    let right = Tensor::<3>::zeros([b, k - 1 - k / 2, c], &values.device());
    let padded = Tensor::cat(vec![pad, values, right], 1);
    let mut sum = Tensor::<4>::zeros([b, w, g, c / g], &padded.device());
    for i in 0..k {
        let neighbour = padded
            .clone()
            .slice([0..b, i..i + w, 0..c])
            .reshape([b, w, g, c / g]);
        let weight = weights.clone().slice([0..b, 0..w, 0..g, i..i + 1]); // [B, W, g, 1]
        sum = sum + neighbour * weight;
    }
    sum.reshape([b, w, c])
}

/// The forward pass over row-major buffers, parallel over the batch's windows.
fn forward(values: &[f32], weights: &[f32], shape: Shape) -> Vec<f32> {
    let Shape {
        width,
        channels,
        groups,
        kernel,
        ..
    } = shape;
    let group_channels = shape.group_channels();
    let zeros = vec![0.0f32; group_channels];
    let mut out = vec![0.0f32; shape.batch * width * channels];
    if out.is_empty() {
        return out;
    }
    out.par_chunks_mut(width * channels)
        .zip(values.par_chunks(width * channels))
        .zip(weights.par_chunks(width * groups * kernel))
        .for_each(|((out, values), weights)| {
            for (t, out) in out.chunks_exact_mut(channels).enumerate() {
                let weights = &weights[t * groups * kernel..][..groups * kernel];
                for (g, out) in out.chunks_exact_mut(group_channels).enumerate() {
                    for i in 0..kernel {
                        let weight = weights[g * kernel + i];
                        let neighbour = match shape.neighbour(t, i) {
                            Some(s) => &values[s * channels + g * group_channels..],
                            None => &zeros[..],
                        };
                        for (o, &v) in out.iter_mut().zip(&neighbour[..group_channels]) {
                            *o += v * weight;
                        }
                    }
                }
            }
        });
    out
}

#[derive(Debug)]
struct NeighbourhoodStep {
    shape: Shape,
}

impl Backward<Flex, 2> for NeighbourhoodStep {
    /// The values and the weights.
    type State = (FlexTensor, FlexTensor);

    /// dvalues[b, s, ch] = Σ_i weights[b, t, g, i] · dy[b, t, ch] over the samples t whose
    /// neighbour i is s; dweights[b, t, g, i] = Σ_j dy[b, t, g·c/g + j] · (neighbour i's
    /// value, zero beyond the window). Both per window, in parallel.
    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<Flex>(&ops.node);
        let [values_node, weights_node] = ops.parents;
        let (v, w) = ops.state;
        let (dy, values, weights) = (values_of(&grad), values_of(&v), values_of(&w));
        let shape = self.shape;
        let Shape {
            batch,
            width,
            channels,
            groups,
            kernel,
        } = shape;
        let group_channels = shape.group_channels();
        let zeros = vec![0.0f32; group_channels];
        let mut dvalues = vec![0.0f32; batch * width * channels];
        let mut dweights = vec![0.0f32; batch * width * groups * kernel];
        if !dvalues.is_empty() && !dweights.is_empty() {
            dvalues
                .par_chunks_mut(width * channels)
                .zip(dweights.par_chunks_mut(width * groups * kernel))
                .zip(dy.par_chunks(width * channels))
                .zip(values.par_chunks(width * channels))
                .zip(weights.par_chunks(width * groups * kernel))
                .for_each(|((((dvalues, dweights), dy), values), weights)| {
                    for (t, dy) in dy.chunks_exact(channels).enumerate() {
                        for (g, dy) in dy.chunks_exact(group_channels).enumerate() {
                            let first = g * group_channels;
                            for i in 0..kernel {
                                let at = (t * groups + g) * kernel + i;
                                let weight = weights[at];
                                let neighbour = shape.neighbour(t, i);
                                let value = match neighbour {
                                    Some(s) => &values[s * channels + first..][..group_channels],
                                    None => &zeros[..],
                                };
                                dweights[at] = dy.iter().zip(value).map(|(d, v)| d * v).sum();
                                if let Some(s) = neighbour {
                                    let dvalue =
                                        &mut dvalues[s * channels + first..][..group_channels];
                                    for (dv, &d) in dvalue.iter_mut().zip(dy) {
                                        *dv += d * weight;
                                    }
                                }
                            }
                        }
                    }
                });
        }
        if let Some(node) = values_node {
            let dvalues = from_values(dvalues, [batch, width, channels]);
            grads.register::<Flex>(node.id, dvalues);
        }
        if let Some(node) = weights_node {
            let dweights = from_values(dweights, [batch, width, groups, kernel]);
            grads.register::<Flex>(node.id, dweights);
        }
    }
}

/// `static_context · a1 + dynamic_context · a2` for the contexts `[B, W, c]` and `branches`
/// `[B, 2, c]` (a1 = branches[:, 0], a2 = branches[:, 1], each broadcast over the window).
pub fn mix_branches(
    static_context: Tensor<3>,
    dynamic_context: Tensor<3>,
    branches: Tensor<3>,
) -> Tensor<3> {
    let [batch, width, channels] = static_context.dims();
    assert!(
        dynamic_context.dims() == [batch, width, channels]
            && branches.dims() == [batch, 2, channels],
        "mix_branches: contexts {:?} and {:?}, branches {:?}",
        static_context.dims(),
        dynamic_context.dims(),
        branches.dims()
    );
    let dims = [batch, width, channels];
    let floats = [&static_context, &dynamic_context, &branches];
    if floats.iter().all(|t| t.dtype() == DType::F32) {
        if let (Ok(s), Ok(d), Ok(a)) = (
            static_context.clone().try_into_primitive::<Tracked>(),
            dynamic_context.clone().try_into_primitive::<Tracked>(),
            branches.clone().try_into_primitive::<Tracked>(),
        ) {
            let (sp, dp, ap) = (
                s.primitive().clone(),
                d.primitive().clone(),
                a.primitive().clone(),
            );
            let output = mix_forward(&values_of(&sp), &values_of(&dp), &values_of(&ap), dims);
            let prepared = MixStep { dims }
                .prepare::<NoCheckpointing>([s.node(), d.node(), a.node()])
                .compute_bound()
                .stateful();
            let output = record(prepared, || (sp, dp, ap), from_values(output, dims));
            return Tensor::from_primitive::<Tracked>(output);
        }
        if let (Ok(s), Ok(d), Ok(a)) = (
            static_context.clone().try_into_primitive::<Flex>(),
            dynamic_context.clone().try_into_primitive::<Flex>(),
            branches.clone().try_into_primitive::<Flex>(),
        ) {
            let output = mix_forward(&values_of(&s), &values_of(&d), &values_of(&a), dims);
            return Tensor::from_primitive::<Flex>(from_values(output, dims));
        }
    }
    mix_branches_reference(static_context, dynamic_context, branches)
}

/// [`mix_branches`] from burn's broadcast products and add.
pub fn mix_branches_reference(
    static_context: Tensor<3>,
    dynamic_context: Tensor<3>,
    branches: Tensor<3>,
) -> Tensor<3> {
    let [b, _, c] = branches.dims();
    let a1 = branches.clone().slice([0..b, 0..1, 0..c]); // [B, 1, c]
    let a2 = branches.slice([0..b, 1..2, 0..c]);
    static_context * a1 + dynamic_context * a2
}

/// The fusion's forward pass over row-major buffers (`dims` the contexts'), parallel over the
/// batch's windows.
fn mix_forward(
    static_context: &[f32],
    dynamic_context: &[f32],
    branches: &[f32],
    dims: [usize; 3],
) -> Vec<f32> {
    let [batch, width, channels] = dims;
    let mut out = vec![0.0f32; batch * width * channels];
    if out.is_empty() {
        return out;
    }
    out.par_chunks_mut(width * channels)
        .zip(static_context.par_chunks(width * channels))
        .zip(dynamic_context.par_chunks(width * channels))
        .zip(branches.par_chunks(2 * channels))
        .for_each(|(((out, s), d), a)| {
            let (a1, a2) = a.split_at(channels);
            for ((out, s), d) in out
                .chunks_exact_mut(channels)
                .zip(s.chunks_exact(channels))
                .zip(d.chunks_exact(channels))
            {
                for i in 0..channels {
                    out[i] = s[i] * a1[i] + d[i] * a2[i];
                }
            }
        });
    out
}

#[derive(Debug)]
struct MixStep {
    /// The contexts' `[B, W, c]`.
    dims: [usize; 3],
}

impl Backward<Flex, 3> for MixStep {
    /// The static and dynamic contexts and the branch weights.
    type State = (FlexTensor, FlexTensor, FlexTensor);

    /// dC1 = dy·a1, dC2 = dy·a2, da1 = Σ_t dy·C1, da2 = Σ_t dy·C2, per window in parallel.
    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<Flex>(&ops.node);
        let [static_node, dynamic_node, branches_node] = ops.parents;
        let (s, d, a) = ops.state;
        let (dy, s, d, a) = (
            values_of(&grad),
            values_of(&s),
            values_of(&d),
            values_of(&a),
        );
        let [batch, width, channels] = self.dims;
        let window = width * channels;
        let mut dstatic = vec![0.0f32; batch * window];
        let mut ddynamic = vec![0.0f32; batch * window];
        let mut dbranches = vec![0.0f32; batch * 2 * channels];
        if !dstatic.is_empty() {
            dstatic
                .par_chunks_mut(window)
                .zip(ddynamic.par_chunks_mut(window))
                .zip(dbranches.par_chunks_mut(2 * channels))
                .zip(dy.par_chunks(window))
                .zip(s.par_chunks(window))
                .zip(d.par_chunks(window))
                .zip(a.par_chunks(2 * channels))
                .for_each(|((((((ds, dd), da), dy), s), d), a)| {
                    let (a1, a2) = a.split_at(channels);
                    let (da1, da2) = da.split_at_mut(channels);
                    for t in 0..width {
                        let row = t * channels..(t + 1) * channels;
                        let (dy, s, d) = (&dy[row.clone()], &s[row.clone()], &d[row.clone()]);
                        let (ds, dd) = (&mut ds[row.clone()], &mut dd[row]);
                        for i in 0..channels {
                            ds[i] = dy[i] * a1[i];
                            dd[i] = dy[i] * a2[i];
                            da1[i] += dy[i] * s[i];
                            da2[i] += dy[i] * d[i];
                        }
                    }
                });
        }
        if let Some(node) = static_node {
            grads.register::<Flex>(node.id, from_values(dstatic, self.dims));
        }
        if let Some(node) = dynamic_node {
            grads.register::<Flex>(node.id, from_values(ddynamic, self.dims));
        }
        if let Some(node) = branches_node {
            grads.register::<Flex>(node.id, from_values(dbranches, [batch, 2, channels]));
        }
    }
}
