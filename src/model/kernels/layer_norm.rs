//! Layer norm over the last axis, with the residual add and the branch's dropout that come
//! before it in CTIN's decoder (`LN(x + dropout(branch))`), as one autodiff operation that runs
//! on every thread of the run.
//!
//! On the autodiff backend burn's `LayerNorm` is its generic decomposition: a mean, a
//! subtraction, a square, a second mean, an add, a square root, a division, a multiply and an
//! add, each its own node with its own full-size buffer, and each run on one thread below burn's
//! parallel threshold (every decoder activation at the `cpu` and `paper` presets); the residual
//! add and the dropout's multiply are two more. Here the sum, the statistics and the affine
//! output are one pass over each block of rows, and the backward pass is one more pass plus the
//! per-column sums of γ's and β's gradients, the blocks in parallel. Evaluation (the plain
//! backend) is the same forward pass without what the backward pass would read.
//!
//! Statistics as burn's (and PyTorch's) layer norm computes them: the mean and the biased
//! variance of each row, `(s − μ) / √(σ² + ε)·γ + β`. The tests compare values and gradients with
//! burn's `LayerNorm` after burn's own add and multiply.

use burn::backend::TensorMetadata;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::nn::{LayerNorm, LayerNormConfig};
use burn::tensor::{DType, Device, Tensor, TensorData};
use rayon::prelude::*;

use super::flex_buffers::{contiguous, from_values, new_written, record, values};
use super::vector::{column_sums, dot, sum, with_vector_units};

type Tracked = Autodiff<Flex>;

/// ε of every layer norm built by [`new_layer_norm`] (burn's and PyTorch's default). burn's
/// `LayerNorm` keeps its ε private, so the fused pass cannot read it from the module: the
/// networks build their layer norms here, and the pass uses the same constant.
pub const EPSILON: f64 = 1e-5;

/// Rows per parallel block: ≥ 8 K values per task at CTIN's `cpu` width (32), as batch norm's.
const ROWS_PER_BLOCK: usize = 256;

/// A layer norm over `width` features with [`EPSILON`], γ = 1 and β = 0, as burn builds it.
pub fn new_layer_norm(width: usize, device: &Device) -> LayerNorm {
    LayerNormConfig::new(width)
        .with_epsilon(EPSILON)
        .init(device)
}

/// The residual branch added to the input before the norm, with the dropout multipliers
/// (`Noise::mask`) applied to it inside the pass; `None`: no dropout.
pub struct Branch {
    pub values: Tensor<3>,
    pub mask: Option<Vec<f32>>,
}

/// `LN(x + mask ⊙ branch)` (or `LN(x)` without a branch) over the last axis of `x: [B, W, d]`,
/// for a layer norm built by [`new_layer_norm`]; one fused node on burn's CPU backend (tracked or
/// not), burn's operations elsewhere.
pub fn residual_layer_norm(
    norm: &LayerNorm,
    x: Tensor<3>,
    mut branch: Option<Branch>,
) -> Tensor<3> {
    let fusable = x.dtype() == DType::F32
        && norm.beta.is_some()
        && branch.as_ref().is_none_or(|b| b.values.dims() == x.dims());
    if fusable {
        let fused = if x.device().is_autodiff() {
            tracked(norm, &x, branch.as_mut())
        } else {
            untracked(norm, &x, branch.as_ref())
        };
        if let Some(fused) = fused {
            return fused;
        }
    }
    residual_layer_norm_reference(norm, x, branch)
}

/// [`residual_layer_norm`] in burn's operations: the mask as a tensor, burn's multiply and add,
/// then burn's `LayerNorm` (which CTIN's decoder ran before the fused pass).
pub fn residual_layer_norm_reference(
    norm: &LayerNorm,
    x: Tensor<3>,
    branch: Option<Branch>,
) -> Tensor<3> {
    let summed = match branch {
        None => x,
        Some(Branch { values, mask: None }) => x + values,
        Some(Branch {
            values,
            mask: Some(mask),
        }) => {
            let mask =
                Tensor::<3>::from_data(TensorData::new(mask, values.shape()), &values.device());
            x + values * mask
        }
    };
    norm.forward(summed)
}

/// The parameters as slices: γ, β.
fn parameters(norm: &LayerNorm) -> Option<(Vec<f32>, Vec<f32>)> {
    let floats = |t: Tensor<1>| t.into_data().try_into_vec::<f32>().ok();
    Some((
        floats(norm.gamma.val())?,
        floats(norm.beta.as_ref()?.val())?,
    ))
}

/// The evaluation pass, on plain f32 tensors of burn's CPU backend; `None` for any other.
fn untracked(norm: &LayerNorm, x: &Tensor<3>, branch: Option<&Branch>) -> Option<Tensor<3>> {
    let xp = x.clone().try_into_primitive::<Flex>().ok()?;
    let branch_values = match branch {
        Some(b) => Some(b.values.clone().try_into_primitive::<Flex>().ok()?),
        None => None,
    };
    let (gamma, beta) = parameters(norm)?;
    let dims = xp.shape().dims::<3>();
    let xs = values(&xp);
    let added = branch_values.as_ref().map(values);
    let summand = added.as_deref().map(|values| Summand {
        values,
        mask: branch.and_then(|b| b.mask.as_deref()),
    });
    let output = normalise_without_state(&xs, summand, &gamma, &beta);
    Some(Tensor::from_primitive::<Flex>(from_values(output, dims)))
}

/// The branch as the passes read it.
#[derive(Clone, Copy)]
struct Summand<'a> {
    values: &'a [f32],
    mask: Option<&'a [f32]>,
}

/// One row: `s = x + mask ⊙ branch` into `normalised`, then x̂ = (s − μ)·σ⁻¹ in place and
/// `output = x̂·γ + β`; returns σ⁻¹ = 1 / √(σ² + ε). Rows of any width; inlined into each
/// vector copy of its caller.
#[inline(always)]
fn normalise_row(
    x: &[f32],
    summand: Option<(&[f32], Option<&[f32]>)>,
    gamma: &[f32],
    beta: &[f32],
    normalised: &mut [f32],
    output: &mut [f32],
) -> f32 {
    let width = x.len();
    match summand {
        None => normalised.copy_from_slice(x),
        Some((added, None)) => {
            for ((s, x), a) in normalised.iter_mut().zip(x).zip(added) {
                *s = x + a;
            }
        }
        Some((added, Some(mask))) => {
            for (((s, x), a), m) in normalised.iter_mut().zip(x).zip(added).zip(mask) {
                // Multiplied, not selected: a NaN in a dropped element still reaches the
                // output, as through burn's multiply.
                *s = x + a * m;
            }
        }
    }
    let mean = sum(normalised) / width as f32;
    for s in normalised.iter_mut() {
        *s -= mean;
    }
    let variance = dot(normalised, normalised) / width as f32;
    let inverse_std = 1.0 / (variance + EPSILON as f32).sqrt();
    for ((s, y), (g, b)) in normalised
        .iter_mut()
        .zip(output.iter_mut())
        .zip(gamma.iter().zip(beta))
    {
        *s *= inverse_std;
        *y = *s * g + b;
    }
    inverse_std
}

/// The rows of the block starting at value `start`, `len` values long, of the branch.
fn block_of<'a>(summand: Option<Summand<'a>>, start: usize, len: usize) -> Option<Summand<'a>> {
    summand.map(|s| Summand {
        values: &s.values[start..start + len],
        mask: s.mask.map(|m| &m[start..start + len]),
    })
}

/// Each row of `xs` (`gamma.len()` wide) `+ summand`, normalised: the output alone, written
/// once (evaluation).
fn normalise_without_state(
    xs: &[f32],
    summand: Option<Summand<'_>>,
    gamma: &[f32],
    beta: &[f32],
) -> Vec<f32> {
    let width = gamma.len();
    let block = ROWS_PER_BLOCK * width;
    new_written(xs.len(), block, |i, out| {
        let x = &xs[i * block..(i * block + block).min(xs.len())];
        let summand = block_of(summand, i * block, x.len());
        let mut scratch = vec![0.0f32; 2 * width];
        let (normalised, row) = scratch.split_at_mut(width);
        with_vector_units(
            #[inline(always)]
            || {
                for (r, x) in x.chunks_exact(width).enumerate() {
                    let span = r * width..(r + 1) * width;
                    let added =
                        summand.map(|s| (&s.values[span.clone()], s.mask.map(|m| &m[span])));
                    normalise_row(x, added, gamma, beta, normalised, row);
                    out.extend(row);
                }
            },
        )
    })
}

/// What the training pass computed: the output, and x̂ and σ⁻¹ per row for the backward pass.
struct Forward {
    output: Vec<f32>,
    normalised: Vec<f32>,
    inverse_std: Vec<f32>,
}

/// The training pass: every block of rows in parallel, x̂ and σ⁻¹ kept.
fn normalise_with_state(
    xs: &[f32],
    summand: Option<Summand<'_>>,
    gamma: &[f32],
    beta: &[f32],
) -> Forward {
    let width = gamma.len();
    let rows = xs.len() / width;
    let block = ROWS_PER_BLOCK * width;
    let mut output = vec![0.0f32; xs.len()];
    let mut normalised = vec![0.0f32; xs.len()];
    let mut inverse_std = vec![0.0f32; rows];
    output
        .par_chunks_mut(block)
        .zip(normalised.par_chunks_mut(block))
        .zip(inverse_std.par_chunks_mut(ROWS_PER_BLOCK))
        .enumerate()
        .for_each(|(i, ((output, normalised), inverse_std))| {
            let x = &xs[i * block..i * block + output.len()];
            let summand = block_of(summand, i * block, x.len());
            with_vector_units(
                #[inline(always)]
                || {
                    for (r, ((x, (normalised, output)), inverse_std)) in x
                        .chunks_exact(width)
                        .zip(
                            normalised
                                .chunks_exact_mut(width)
                                .zip(output.chunks_exact_mut(width)),
                        )
                        .zip(inverse_std.iter_mut())
                        .enumerate()
                    {
                        let span = r * width..(r + 1) * width;
                        let added =
                            summand.map(|s| (&s.values[span.clone()], s.mask.map(|m| &m[span])));
                        *inverse_std = normalise_row(x, added, gamma, beta, normalised, output);
                    }
                },
            )
        });
    Forward {
        output,
        normalised,
        inverse_std,
    }
}

/// The fused training pass on `Autodiff<Flex>`; `None` for tensors of another backend.
/// The branch's mask is moved into the node's state (the backward pass reads it) once nothing
/// can fail.
fn tracked(norm: &LayerNorm, x: &Tensor<3>, branch: Option<&mut Branch>) -> Option<Tensor<3>> {
    let x = x.clone().try_into_primitive::<Tracked>().ok()?;
    let gamma = norm.gamma.val().try_into_primitive::<Tracked>().ok()?;
    let beta = norm
        .beta
        .as_ref()?
        .val()
        .try_into_primitive::<Tracked>()
        .ok()?;
    let (branch_values, mask) = match branch {
        Some(b) => (
            Some(b.values.clone().try_into_primitive::<Tracked>().ok()?),
            b.mask.take(),
        ),
        None => (None, None),
    };
    let dims = x.primitive().shape().dims::<3>();
    let xs = values(x.primitive());
    let added = branch_values.as_ref().map(|b| values(b.primitive()));
    let summand = added.as_deref().map(|values| Summand {
        values,
        mask: mask.as_deref(),
    });
    let (gamma_values, beta_values) = (values(gamma.primitive()), values(beta.primitive()));
    let forward = normalise_with_state(&xs, summand, &gamma_values, &beta_values);
    let output = from_values(forward.output, dims);
    let state = || NormState {
        normalised: forward.normalised,
        inverse_std: forward.inverse_std,
        gamma: gamma_values.into_owned(),
        mask,
    };
    let output = match &branch_values {
        None => record(
            NormStep::<3>
                .prepare::<NoCheckpointing>([x.node(), gamma.node(), beta.node()])
                .compute_bound()
                .stateful(),
            state,
            output,
        ),
        Some(b) => record(
            NormStep::<4>
                .prepare::<NoCheckpointing>([x.node(), gamma.node(), beta.node(), b.node()])
                .compute_bound()
                .stateful(),
            state,
            output,
        ),
    };
    Some(Tensor::from_primitive::<Tracked>(output))
}

#[derive(Debug)]
struct NormStep<const N: usize>;

/// What the backward pass reads.
#[derive(Debug, Clone)]
struct NormState {
    /// x̂, row by row.
    normalised: Vec<f32>,
    /// σ⁻¹ of each row.
    inverse_std: Vec<f32>,
    gamma: Vec<f32>,
    /// The branch's dropout multipliers, where it had them.
    mask: Option<Vec<f32>>,
}

/// The gradients: of the sum `s` (the input's, the residual's), of γ, of β, and of the branch.
struct Gradient {
    summed: FlexTensor,
    gamma: FlexTensor,
    beta: FlexTensor,
    branch: FlexTensor,
}

/// dβ = Σ dy, dγ = Σ dy·x̂ (over rows); per row, with g = dy·γ,
/// ds = σ⁻¹·(g − mean(g) − x̂·mean(g·x̂)); dx = ds, d(branch) = ds ⊙ mask.
fn backward(state: &NormState, grad_output: FlexTensor) -> Gradient {
    let dims = grad_output.shape().dims::<3>();
    let dy_tensor = contiguous(grad_output);
    let dy = dy_tensor
        .as_slice::<f32>()
        .expect("`contiguous` made it one run");
    let width = state.gamma.len();
    let normalised = &state.normalised[..];
    let beta_grad = column_sums(dy, dy, width, ROWS_PER_BLOCK, |_, d, _| d);
    let gamma_grad = column_sums(dy, normalised, width, ROWS_PER_BLOCK, |_, d, x| d * x);
    let gamma = &state.gamma[..width];
    let block = ROWS_PER_BLOCK * width;
    let summed = new_written(dy.len(), block, |i, out| {
        let dy = &dy[i * block..(i * block + block).min(dy.len())];
        let normalised = &normalised[i * block..i * block + dy.len()];
        let inverse_std = &state.inverse_std[i * ROWS_PER_BLOCK..];
        let mut scratch = vec![0.0f32; width];
        let row: &mut [f32] = &mut scratch;
        with_vector_units(
            #[inline(always)]
            || {
                for ((dy, x_hat), &inverse_std) in dy
                    .chunks_exact(width)
                    .zip(normalised.chunks_exact(width))
                    .zip(inverse_std)
                {
                    for ((g, dy), gamma) in row.iter_mut().zip(dy).zip(gamma) {
                        *g = dy * gamma;
                    }
                    let mean_g = sum(row) / width as f32;
                    let mean_g_x_hat = dot(row, x_hat) / width as f32;
                    for (g, x_hat) in row.iter_mut().zip(x_hat) {
                        *g = inverse_std * (*g - mean_g - x_hat * mean_g_x_hat);
                    }
                    out.extend(row);
                }
            },
        )
    });
    let branch = state.mask.as_ref().map(|mask| masked(&summed, mask, block));
    let per_feature = |sums: &[f64]| from_values(sums.iter().map(|&s| s as f32).collect(), [width]);
    let summed = from_values(summed, dims);
    Gradient {
        branch: match branch {
            Some(branch) => from_values(branch, dims),
            None => summed.clone(),
        },
        summed,
        gamma: per_feature(&gamma_grad),
        beta: per_feature(&beta_grad),
    }
}

/// `values ⊙ mask`, in parallel chunks of `chunk` values: the branch's gradient.
fn masked(values: &[f32], mask: &[f32], chunk: usize) -> Vec<f32> {
    new_written(values.len(), chunk, |i, out| {
        let span = i * chunk..(i * chunk + chunk).min(values.len());
        let mut scratch = vec![0.0f32; span.len()];
        let product: &mut [f32] = &mut scratch;
        with_vector_units(
            #[inline(always)]
            || {
                for ((p, v), m) in product
                    .iter_mut()
                    .zip(&values[span.clone()])
                    .zip(&mask[span.clone()])
                {
                    *p = v * m;
                }
            },
        );
        out.extend(product);
    })
}

/// One impl for both arities: the parents are x, γ and β, then the branch when there is one
/// (N = 4); zipping with the parents drops the branch's gradient when N = 3.
impl<const N: usize> Backward<Flex, N> for NormStep<N> {
    type State = NormState;

    fn backward(
        self,
        ops: Ops<Self::State, N>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let grad_output = grads.consume::<Flex>(&ops.node);
        let gradient = backward(&ops.state, grad_output);
        let gradients = [
            gradient.summed,
            gradient.gamma,
            gradient.beta,
            gradient.branch,
        ];
        for (parent, gradient) in ops.parents.into_iter().zip(gradients) {
            if let Some(node) = parent {
                grads.register::<Flex>(node.id, gradient);
            }
        }
    }
}
