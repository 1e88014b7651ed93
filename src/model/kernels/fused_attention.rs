//! Scaled dot-product attention as one autodiff operation, with its own backward pass.
//!
//! Under autodiff, burn builds attention from its parts: the `[B, h, W_q, W_k]` scores are
//! scaled, masked, shifted by their row maximum, exponentiated, summed and divided, each a graph
//! node with its own full-size temporary, and the backward pass walks all of them again (CTIN's
//! decoder has eight such attentions over 200 × 200 scores per window, its encoder one more).
//! Here the scores are made by one product, turned into probabilities in one pass per row that
//! stays in cache, and the backward pass is the four products of the chain rule plus one more
//! pass per row for the softmax (dS = P ⊙ (dP − rowsum(dP ⊙ P))). The probabilities are kept for
//! the backward pass, as burn keeps its intermediate results.
//!
//! It runs on burn's CPU backend (`Flex`) with f32 tensors, with or without autodiff; anything
//! else takes [`attention_reference`], the same mathematics in burn's own operations. The tests
//! compare it with burn's own `MultiHeadAttention` and with the fallback, values and gradients.

use burn::backend::TensorMetadata;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Flex};
use burn::nn::Linear;
use burn::nn::attention::MultiHeadAttention;
use burn::tensor::activation::softmax;
use burn::tensor::{Bool, DType, Tensor, TensorData};
use rayon::prelude::*;

use super::flex_buffers::contiguous;
use super::layout::swap_middle;
use super::matmul::{linear, matmul4};
use super::vector::{
    MulAdd, dot, exp_non_positive_with, max, sum, with_vector_units, with_vector_units_and_fma,
};

type Tracked = Autodiff<Flex>;

/// softmax(q·kᵀ / √d) · v per batch element and head: `q: [B, h, W_q, d]`, `k: [B, h, W_k, d]`,
/// `v: [B, h, W_k, d_v]` → `[B, h, W_q, d_v]`. `causal`: query i attends to keys 0..=i only
/// (then `W_q = W_k`).
pub fn attention(q: Tensor<4>, k: Tensor<4>, v: Tensor<4>, causal: bool) -> Tensor<4> {
    let [_, _, queries, width] = q.dims();
    let keys = k.dims()[2];
    assert!(
        !causal || queries == keys,
        "causal attention needs as many keys ({keys}) as queries ({queries})"
    );
    let scale = 1.0 / (width as f32).sqrt();
    let all_f32 = [&q, &k, &v].iter().all(|t| t.dtype() == DType::F32);
    if all_f32 {
        if let (Ok(qp), Ok(kp), Ok(vp)) = (
            q.clone().try_into_primitive::<Tracked>(),
            k.clone().try_into_primitive::<Tracked>(),
            v.clone().try_into_primitive::<Tracked>(),
        ) {
            return Tensor::from_primitive::<Tracked>(tracked(qp, kp, vp, scale, causal));
        }
        if let (Ok(qp), Ok(kp), Ok(vp)) = (
            q.clone().try_into_primitive::<Flex>(),
            k.clone().try_into_primitive::<Flex>(),
            v.clone().try_into_primitive::<Flex>(),
        ) {
            return Tensor::from_primitive::<Flex>(forward(qp, kp, vp, scale, causal).0);
        }
    }
    attention_reference(q, k, v, causal)
}

/// [`attention`] in burn's own operations (mask filled with −∞ before the softmax).
pub fn attention_reference(q: Tensor<4>, k: Tensor<4>, v: Tensor<4>, causal: bool) -> Tensor<4> {
    let [batch, heads, queries, width] = q.dims();
    let keys = k.dims()[2];
    let q_device = q.device();
    let scores = q.matmul(k.swap_dims(2, 3)) / (width as f64).sqrt();
    let scores = if causal {
        // Key j > query i is in the future.
        let future: Vec<bool> = (0..queries)
            .flat_map(|i| (0..keys).map(move |j| j > i))
            .collect();
        let future =
            Tensor::<2, Bool>::from_data(TensorData::new(future, [queries, keys]), &q_device);
        scores.mask_fill(
            future
                .reshape([1, 1, queries, keys])
                .expand([batch, heads, queries, keys]),
            f32::NEG_INFINITY,
        )
    } else {
        scores
    };
    softmax(scores, 3).matmul(v)
}

/// burn's `MultiHeadAttention` (its parameters, so checkpoints are unchanged) through
/// [`attention`]: `query: [B, W_q, d]`, `context: [B, W_k, d]` → `[B, W_q, d]`. `causal` is the
/// decoder's self-attention mask (burn's `generate_autoregressive_mask`). The module must be
/// built without dropout, as CTIN's are (its dropout is drawn from the run's own stream), and
/// with burn's plain softmax: this computes neither, so it refuses a module that asks for them.
pub fn multi_head_attention(
    mha: &MultiHeadAttention,
    query: Tensor<3>,
    context: Tensor<3>,
    causal: bool,
) -> Tensor<3> {
    assert!(
        mha.dropout.prob == 0.0 && !mha.quiet_softmax,
        "multi_head_attention computes no attention dropout and no quiet softmax"
    );
    let [batch, queries, d_model] = query.dims();
    let keys = context.dims()[1];
    let (heads, width) = (mha.n_heads, mha.d_k);
    // The heads split and merged by `swap_middle`'s parallel copies (see `kernels::layout`).
    let project = |x: Tensor<3>, module: &Linear, length: usize| {
        swap_middle(linear(module, x).reshape([batch, length, heads, width])) // [B, h, W, d_k]
    };
    let q = project(query, &mha.query, queries);
    let k = project(context.clone(), &mha.key, keys);
    let v = project(context, &mha.value, keys);
    let attended = swap_middle(attention(q, k, v, causal)).reshape([batch, queries, d_model]);
    linear(&mha.output, attended)
}

/// The forward pass on the backend's tensors: the output and the probabilities `[B, h, W_q,
/// W_k]` the backward pass needs.
fn forward(
    q: FlexTensor,
    k: FlexTensor,
    v: FlexTensor,
    scale: f32,
    causal: bool,
) -> (FlexTensor, FlexTensor) {
    let scores = matmul4(&q, &Flex::float_swap_dims(k, 2, 3));
    let probabilities = map_rows(
        scores,
        #[inline(always)]
        |i, row, mul_add| softmax_row(row, i, scale, causal, mul_add),
    );
    let output = matmul4(&probabilities, &v);
    (output, probabilities)
}

/// The attention as one node of burn's autodiff graph, its parents q, k and v.
fn tracked(
    q: FloatTensor<Tracked>,
    k: FloatTensor<Tracked>,
    v: FloatTensor<Tracked>,
    scale: f32,
    causal: bool,
) -> FloatTensor<Tracked> {
    let prepared = AttentionStep
        .prepare::<NoCheckpointing>([q.node(), k.node(), v.node()])
        .compute_bound()
        .stateful();
    let (qp, kp, vp) = (
        q.primitive().clone(),
        k.primitive().clone(),
        v.primitive().clone(),
    );
    match prepared {
        OpsKind::Tracked(prep) => {
            let (output, probabilities) =
                forward(qp.clone(), kp.clone(), vp.clone(), scale, causal);
            let state = AttentionState {
                q: qp,
                k: kp,
                v: vp,
                probabilities,
                scale,
            };
            prep.finish(state, output)
        }
        OpsKind::UnTracked(prep) => prep.finish(forward(qp, kp, vp, scale, causal).0),
    }
}

#[derive(Debug)]
struct AttentionStep;

/// What the backward pass reads: the inputs and the probabilities (masked entries are 0, so the
/// mask needs no keeping).
#[derive(Debug, Clone)]
struct AttentionState {
    q: FlexTensor,
    k: FlexTensor,
    v: FlexTensor,
    probabilities: FlexTensor,
    scale: f32,
}

impl Backward<Flex, 3> for AttentionStep {
    type State = AttentionState;

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let grad_output = grads.consume::<Flex>(&ops.node); // dO [B, h, W_q, d_v]
        let [q_node, k_node, v_node] = ops.parents;
        let AttentionState {
            q,
            k,
            v,
            probabilities,
            scale,
        } = ops.state;
        if let Some(node) = v_node {
            // dV = Pᵀ · dO
            let grad_v = matmul4(
                &Flex::float_swap_dims(probabilities.clone(), 2, 3),
                &grad_output,
            );
            grads.register::<Flex>(node.id, grad_v);
        }
        if q_node.is_none() && k_node.is_none() {
            return;
        }
        // dP = dO · Vᵀ, then through the softmax and the scale: dS = P ⊙ (dP − rowsum(dP ⊙ P)) · s.
        let grad_probabilities = matmul4(&grad_output, &Flex::float_swap_dims(v, 2, 3));
        let grad_scores = softmax_backward(grad_probabilities, &probabilities, scale);
        if let Some(node) = q_node {
            // dQ = dS · K
            grads.register::<Flex>(node.id, matmul4(&grad_scores, &k));
        }
        if let Some(node) = k_node {
            // dK = dSᵀ · Q
            let grad_k = matmul4(&Flex::float_swap_dims(grad_scores, 2, 3), &q);
            grads.register::<Flex>(node.id, grad_k);
        }
    }
}

/// Rows (of the scores and their gradients) per parallel task and per dispatch to the vector
/// units: one row of 200 keys per task spent a tenth of the softmax's time in the dispatch and
/// the task's bookkeeping.
const ROWS_PER_TASK: usize = 16;

/// Applies `row_op(query index, row, mul_add)` to every row (last dimension) of a rank-4
/// tensor, blocks of rows in parallel on the run's thread pool.
fn map_rows(tensor: FlexTensor, row_op: impl Fn(usize, &mut [f32], MulAdd) + Sync) -> FlexTensor {
    let mut tensor = contiguous(tensor);
    let [_, _, queries, keys] = tensor.shape().dims::<4>();
    if keys > 0 {
        tensor
            .storage_mut::<f32>()
            .par_chunks_mut(keys * ROWS_PER_TASK)
            .enumerate()
            .for_each(|(block, values)| {
                with_vector_units_and_fma(
                    #[inline(always)]
                    |mul_add| {
                        for (r, row) in values.chunks_exact_mut(keys).enumerate() {
                            row_op((block * ROWS_PER_TASK + r) % queries, row, mul_add);
                        }
                    },
                )
            });
    }
    tensor
}

/// Scores of query `i` → its attention probabilities, in place: scaled, keys after `i` zeroed
/// when causal, softmax over the rest (shifted by their maximum, so every exponent is ≤ 0).
#[inline(always)]
fn softmax_row(row: &mut [f32], i: usize, scale: f32, causal: bool, mul_add: MulAdd) {
    let visible = if causal { i + 1 } else { row.len() };
    let (seen, future) = row.split_at_mut(visible.min(row.len()));
    // The scale is positive, so the maximum of the scaled scores is the scaled maximum.
    let max = max(seen) * scale;
    // Three loops without a loop-carried dependency or a call, so each vectorises. Fused, the
    // maximum's own exponent is its product's rounding error (|·| < 10⁻⁷ of it) rather than 0,
    // which the exponential takes as it would 0.
    seen.iter_mut()
        .for_each(|x| *x = exp_non_positive_with(mul_add.apply(*x, scale, -max), mul_add));
    let inverse = 1.0 / sum(seen);
    seen.iter_mut().for_each(|x| *x *= inverse);
    future.fill(0.0);
}

/// The softmax's and the scale's backward pass, in the buffer of `grad_probabilities`:
/// dS = P ⊙ (dP − rowsum(dP ⊙ P)) · scale.
fn softmax_backward(
    grad_probabilities: FlexTensor,
    probabilities: &FlexTensor,
    scale: f32,
) -> FlexTensor {
    let p: &[f32] = probabilities
        .as_slice()
        .expect("the probabilities are contiguous: `forward` made them");
    let mut grad = contiguous(grad_probabilities);
    let keys = grad.shape().dims::<4>()[3];
    if keys > 0 {
        let block = keys * ROWS_PER_TASK;
        grad.storage_mut::<f32>()
            .par_chunks_mut(block)
            .zip(p.par_chunks(block))
            .for_each(|(dp, p)| {
                with_vector_units(
                    #[inline(always)]
                    || {
                        for (dp, p) in dp.chunks_exact_mut(keys).zip(p.chunks_exact(keys)) {
                            let dot = dot(dp, p);
                            for (d, &p) in dp.iter_mut().zip(p) {
                                *d = p * (*d - dot) * scale;
                            }
                        }
                    },
                )
            });
    }
    grad
}
