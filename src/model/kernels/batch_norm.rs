//! Batch norm over channels-last rows, with the residual add and the ReLU that follow it in
//! R-ResNet, as one autodiff operation that runs on every thread of the run.
//!
//! burn's batch norm wants `[B, C, L]` and computes its statistics through a `swap_dims` and a
//! reshape, each a copy, then the normalisation, the add and the ReLU as separate element-wise
//! nodes; its backward pass swaps and copies again. Below 256 K elements (every R-ResNet
//! activation at the `cpu` preset, all but the input block's at `paper`) burn's CPU backend runs
//! element-wise work on one thread, so at two threads the second one idled through it (a
//! per-thread profile: only gemm used it).
//! Here the input is a convolution's product `[B·L, C]` as it comes (one row per sample, channels
//! contiguous), the statistics are per-thread partial sums over row blocks, and normalisation,
//! shortcut and ReLU are one pass; the backward pass is two more. Evaluation (the running
//! statistics, on the plain backend) is the same one pass, where burn's four element-wise
//! operations each ran on one thread.
//!
//! The parameters and running statistics stay burn's `BatchNorm`'s, updated as burn updates them:
//! batch mean and biased variance normalise, and running ← (1 − momentum)·running +
//! momentum·batch, with the biased variance as burn uses it. The tests compare values, gradients
//! and running statistics with burn's own `BatchNorm` on the same rows.

use burn::backend::TensorMetadata;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::nn::BatchNorm;
use burn::tensor::activation::relu;
use burn::tensor::{DType, Tensor, TensorData};
use rayon::prelude::*;

use super::flex_buffers::{contiguous, from_values, new_written, record, values};
use super::vector::with_vector_units;

/// Per-column sums over the rows, in parallel blocks of [`ROWS_PER_BLOCK`] rows.
fn column_sums(
    a: &[f32],
    b: &[f32],
    channels: usize,
    term: impl Fn(usize, f32, f32) -> f32 + Sync,
) -> Vec<f64> {
    super::vector::column_sums(a, b, channels, ROWS_PER_BLOCK, term)
}

type Tracked = Autodiff<Flex>;

/// Rows per parallel block: enough work per task (≥ 8 K values at 32 channels) that rayon's
/// overhead stays small, few enough partial sums that combining them costs nothing.
const ROWS_PER_BLOCK: usize = 256;

/// `act(bn(x) + shortcut)` for channels-last rows `x: [N, C]` (N = batch · length), `act` ReLU
/// when `relu_after`. In training (an autodiff device and the layer's training flag on) it normalises
/// with the batch statistics and updates the running ones; otherwise it uses the running ones.
pub fn batch_norm_rows(
    bn: &BatchNorm,
    x: Tensor<2>,
    shortcut: Option<Tensor<2>>,
    relu_after: bool,
) -> Tensor<2> {
    let training = x.device().is_autodiff() && bn.training.is_enabled();
    if !training {
        return inference(bn, x, shortcut, relu_after);
    }
    if x.dtype() == DType::F32
        && let Some(fused) = tracked(bn, &x, shortcut.as_ref(), relu_after)
    {
        return fused;
    }
    batch_norm_rows_reference(bn, x, shortcut, relu_after)
}

/// [`batch_norm_rows`] in burn's own operations (burn's `BatchNorm` on `[N, C]` normalises per
/// column, as needed here).
pub fn batch_norm_rows_reference(
    bn: &BatchNorm,
    x: Tensor<2>,
    shortcut: Option<Tensor<2>>,
    relu_after: bool,
) -> Tensor<2> {
    add_and_activate(bn.forward(x), shortcut, relu_after)
}

/// With the running statistics: one scale and shift per channel, then one parallel pass over
/// the rows on burn's CPU backend (whose element-wise operations run on one thread: four of them
/// here, a serial tail of every evaluation at two threads); burn's operations elsewhere.
fn inference(
    bn: &BatchNorm,
    x: Tensor<2>,
    shortcut: Option<Tensor<2>>,
    relu_after: bool,
) -> Tensor<2> {
    if x.dtype() == DType::F32
        && let Some(fused) = inference_fused(bn, &x, shortcut.as_ref(), relu_after)
    {
        return fused;
    }
    inference_reference(bn, x, shortcut, relu_after)
}

/// [`inference`]'s pass on plain (not autodiff) f32 tensors of burn's CPU backend; `None` for
/// any other.
fn inference_fused(
    bn: &BatchNorm,
    x: &Tensor<2>,
    shortcut: Option<&Tensor<2>>,
    relu_after: bool,
) -> Option<Tensor<2>> {
    let xp = x.clone().try_into_primitive::<Flex>().ok()?;
    let shortcut = match shortcut {
        Some(s) => Some(s.clone().try_into_primitive::<Flex>().ok()?),
        None => None,
    };
    let floats = |t: Tensor<1>| t.into_data().try_into_vec::<f32>().ok();
    let mean = floats(bn.running_mean.value())?;
    let variance = floats(bn.running_var.value())?;
    let (gamma, beta) = (floats(bn.gamma.val())?, floats(bn.beta.val())?);
    let epsilon = bn.epsilon as f32;
    // As burn's tensors compute them: γ / √(σ² + ε), then β − μ·scale.
    let scale: Vec<f32> = gamma
        .iter()
        .zip(&variance)
        .map(|(g, v)| g / (v + epsilon).sqrt())
        .collect();
    let shift: Vec<f32> = beta
        .iter()
        .zip(mean.iter().zip(&scale))
        .map(|(b, (m, s))| b - m * s)
        .collect();
    let [rows, channels] = xp.shape().dims::<2>();
    let shortcut = shortcut.as_ref().map(values);
    let output = normalise(
        &values(&xp),
        channels,
        &scale,
        &shift,
        shortcut.as_deref(),
        relu_after,
    );
    Some(Tensor::from_primitive::<Flex>(from_values(
        output,
        [rows, channels],
    )))
}

/// [`inference`] in burn's operations.
fn inference_reference(
    bn: &BatchNorm,
    x: Tensor<2>,
    shortcut: Option<Tensor<2>>,
    relu_after: bool,
) -> Tensor<2> {
    let device = x.device();
    let mean = bn.running_mean.value().to_device(&device);
    let variance = bn.running_var.value().to_device(&device);
    let scale = bn.gamma.val() / (variance + bn.epsilon).sqrt();
    let shift = bn.beta.val() - mean * scale.clone();
    let y = x * scale.unsqueeze_dim(0) + shift.unsqueeze_dim(0);
    add_and_activate(y, shortcut, relu_after)
}

/// The batch norm's output `y` + the shortcut, then the ReLU, in burn's operations.
fn add_and_activate(y: Tensor<2>, shortcut: Option<Tensor<2>>, relu_after: bool) -> Tensor<2> {
    let y = match shortcut {
        Some(shortcut) => y + shortcut,
        None => y,
    };
    if relu_after { relu(y) } else { y }
}

/// The fused training pass on `Autodiff<Flex>`; `None` for tensors of another backend.
fn tracked(
    bn: &BatchNorm,
    x: &Tensor<2>,
    shortcut: Option<&Tensor<2>>,
    relu_after: bool,
) -> Option<Tensor<2>> {
    let x = x.clone().try_into_primitive::<Tracked>().ok()?;
    let gamma = bn.gamma.val().try_into_primitive::<Tracked>().ok()?;
    let beta = bn.beta.val().try_into_primitive::<Tracked>().ok()?;
    let shortcut = match shortcut {
        Some(s) => Some(s.clone().try_into_primitive::<Tracked>().ok()?),
        None => None,
    };
    let forward = forward(
        x.primitive(),
        gamma.primitive(),
        beta.primitive(),
        shortcut.as_ref().map(|s| s.primitive()),
        bn.epsilon as f32,
        relu_after,
    );
    update_running_statistics(bn, &forward.mean, &forward.variance);
    let state = || NormState {
        x: x.primitive().clone(),
        output: relu_after.then(|| forward.output.clone()),
        mean: forward.mean.clone(),
        inverse_std: forward.inverse_std.clone(),
        gamma: values(gamma.primitive()).into_owned(),
    };
    // The node's parents: the shortcut is a fourth when there is one.
    let output = match &shortcut {
        None => record(
            NormStep::<3>
                .prepare::<NoCheckpointing>([x.node(), gamma.node(), beta.node()])
                .compute_bound()
                .stateful(),
            state,
            forward.output.clone(),
        ),
        Some(s) => record(
            NormStep::<4>
                .prepare::<NoCheckpointing>([x.node(), gamma.node(), beta.node(), s.node()])
                .compute_bound()
                .stateful(),
            state,
            forward.output.clone(),
        ),
    };
    Some(Tensor::from_primitive::<Tracked>(output))
}

/// running ← (1 − momentum)·running + momentum·batch, in burn's operations as burn does it.
fn update_running_statistics(bn: &BatchNorm, mean: &[f32], variance: &[f32]) {
    let device = bn.gamma.val().device();
    let as_tensor = |statistic: &[f32]| {
        Tensor::<1>::from_data(
            TensorData::new(statistic.to_vec(), [statistic.len()]),
            &device,
        )
    };
    let momentum = bn.momentum;
    let blend = |running: Tensor<1>, batch: &[f32]| {
        running.to_device(&device).mul_scalar(1.0 - momentum) + as_tensor(batch) * momentum
    };
    let running_mean = blend(bn.running_mean.value_sync(), mean);
    let running_var = blend(bn.running_var.value_sync(), variance);
    bn.running_mean.update(running_mean.detach());
    bn.running_var.update(running_var.detach());
}

/// `act(x·scale + shift + shortcut)` per channel over the rows `xs: [N, C]`, in parallel blocks of
/// rows: the training pass's (with the batch statistics) and evaluation's (with the running
/// ones). `x·scale + shift` is two roundings, as burn's multiply then add.
fn normalise(
    xs: &[f32],
    channels: usize,
    scale: &[f32],
    shift: &[f32],
    shortcut: Option<&[f32]>,
    relu: bool,
) -> Vec<f32> {
    let rows = xs.len() / channels.max(1);
    let block = ROWS_PER_BLOCK * channels;
    // Each row is computed in a scratch row (in the cache) and appended, so the output is
    // written once, never zeroed first.
    new_written(rows * channels, block, |i, out| {
        let x = &xs[i * block..(i * block + block).min(xs.len())];
        let added = shortcut.map(|s| &s[i * block..i * block + x.len()]);
        let mut scratch = vec![0.0f32; channels];
        // A slice, not the Vec: through the Vec every element reloads its pointer, and the
        // loops below stay scalar.
        let row: &mut [f32] = &mut scratch;
        with_vector_units(
            #[inline(always)]
            || {
                for (r, x) in x.chunks_exact(channels).enumerate() {
                    for ((v, x), (scale, shift)) in
                        row.iter_mut().zip(x).zip(scale.iter().zip(shift))
                    {
                        *v = x * scale + shift;
                    }
                    if let Some(added) = added {
                        let added = &added[r * channels..(r + 1) * channels];
                        for (v, a) in row.iter_mut().zip(added) {
                            *v += a;
                        }
                    }
                    if relu {
                        // Not `max(0.0)`, which turns NaN into 0: a NaN must reach the
                        // loss, as through burn's ReLU, so that the run is seen to diverge.
                        for v in row.iter_mut() {
                            *v = if *v < 0.0 { 0.0 } else { *v };
                        }
                    }
                    out.extend(row);
                }
            },
        )
    })
}

/// What the forward pass computed: the output and the batch statistics.
struct Forward {
    output: FlexTensor,
    mean: Vec<f32>,
    variance: Vec<f32>,
    inverse_std: Vec<f32>,
}

/// The training pass: the batch statistics, then normalisation, shortcut and ReLU in one pass
/// over each block of rows.
fn forward(
    x: &FlexTensor,
    gamma: &FlexTensor,
    beta: &FlexTensor,
    shortcut: Option<&FlexTensor>,
    epsilon: f32,
    relu: bool,
) -> Forward {
    let [rows, channels] = x.shape().dims::<2>();
    let xs = values(x);
    let mean = column_sums(&xs, &xs, channels, |_, x, _| x)
        .into_iter()
        .map(|s| (s / rows as f64) as f32)
        .collect::<Vec<_>>();
    // A slice inside the vectorised loop, not the `Vec` (see `backward`).
    let centre: &[f32] = &mean[..channels];
    let variance = column_sums(&xs, &xs, channels, |c, x, _| {
        let d = x - centre[c];
        d * d
    })
    .into_iter()
    .map(|s| (s / rows as f64) as f32)
    .collect::<Vec<_>>();
    let inverse_std: Vec<f32> = variance
        .iter()
        .map(|v| 1.0 / (v + epsilon).sqrt())
        .collect();
    let gamma = values(gamma);
    let beta = values(beta);
    let scale: Vec<f32> = gamma.iter().zip(&inverse_std).map(|(g, s)| g * s).collect();
    let shift: Vec<f32> = (0..channels)
        .map(|c| beta[c] - mean[c] * scale[c])
        .collect();
    let shortcut = shortcut.map(values);
    let output = normalise(&xs, channels, &scale, &shift, shortcut.as_deref(), relu);
    Forward {
        output: from_values(output, [rows, channels]),
        mean,
        variance,
        inverse_std,
    }
}

#[derive(Debug)]
struct NormStep<const N: usize>;

/// What the backward pass reads.
#[derive(Debug, Clone)]
struct NormState {
    x: FlexTensor,
    /// The output, whose sign is the ReLU's mask; `None` without a ReLU.
    output: Option<FlexTensor>,
    mean: Vec<f32>,
    inverse_std: Vec<f32>,
    gamma: Vec<f32>,
}

/// The gradients of one pass: input, γ, β, and the gradient before the batch norm's output
/// was added to the shortcut (the shortcut's own gradient).
struct Gradient {
    x: FlexTensor,
    gamma: FlexTensor,
    beta: FlexTensor,
    summed: FlexTensor,
}

/// dz = dy ⊙ [y > 0] (or dy), dβ = Σ dz, dγ = Σ dz·x̂, dx = γ·σ⁻¹·(dz − mean(dz) − x̂·mean(dz·x̂)),
/// x̂ = (x − μ)·σ⁻¹, sums and means over rows.
fn backward(state: &NormState, grad_output: FlexTensor) -> Gradient {
    let [rows, channels] = state.x.shape().dims::<2>();
    let mut dz = contiguous(grad_output);
    if let Some(output) = &state.output {
        let y = values(output);
        dz.storage_mut::<f32>()
            .par_chunks_mut(ROWS_PER_BLOCK * channels)
            .zip(y.par_chunks(ROWS_PER_BLOCK * channels))
            .for_each(|(dz, y)| {
                with_vector_units(
                    #[inline(always)]
                    || {
                        for (d, &y) in dz.iter_mut().zip(y) {
                            *d = if y <= 0.0 { 0.0 } else { *d }; // as burn's: NaN passes
                        }
                    },
                )
            });
    }
    let dz_tensor = dz;
    let dz = dz_tensor
        .as_slice::<f32>()
        .expect("`contiguous` made it one run");
    let xs = values(&state.x);
    // Slices, not `&Vec`s, inside the vectorised loops: through a `&Vec` each iteration reloads
    // the buffer's address (a store might have changed it), and the loop stays scalar (the AVX-512
    // copy of this pass did, on an Ice Lake Xeon).
    let (mean, inverse_std) = (&state.mean[..channels], &state.inverse_std[..channels]);
    let beta_grad = column_sums(dz, dz, channels, |_, d, _| d);
    // Centred before the product, so that a large mean cancels nothing.
    let dz_centred_x = column_sums(dz, &xs, channels, |c, d, x| d * (x - mean[c]));
    let gamma_grad: Vec<f64> = (0..channels)
        .map(|c| dz_centred_x[c] * inverse_std[c] as f64)
        .collect();
    let n = rows as f64;
    let mean_dz: Vec<f32> = beta_grad.iter().map(|s| (s / n) as f32).collect();
    let mean_dz_xhat: Vec<f32> = gamma_grad.iter().map(|s| (s / n) as f32).collect();
    let scale: Vec<f32> = state
        .gamma
        .iter()
        .zip(inverse_std)
        .map(|(g, s)| g * s)
        .collect();
    let (scale, mean_dz, mean_dz_xhat) = (
        &scale[..channels],
        &mean_dz[..channels],
        &mean_dz_xhat[..channels],
    );
    let mut dx = vec![0.0f32; rows * channels];
    let block = ROWS_PER_BLOCK * channels;
    dx.par_chunks_mut(block)
        .zip(dz.par_chunks(block))
        .zip(xs.par_chunks(block))
        .for_each(|((dx, dz), x)| {
            with_vector_units(
                #[inline(always)]
                || {
                    for ((dx, dz), x) in dx
                        .chunks_exact_mut(channels)
                        .zip(dz.chunks_exact(channels))
                        .zip(x.chunks_exact(channels))
                    {
                        let (dx, dz, x) = (&mut dx[..channels], &dz[..channels], &x[..channels]);
                        for c in 0..channels {
                            let x_hat = (x[c] - mean[c]) * inverse_std[c];
                            dx[c] = scale[c] * (dz[c] - mean_dz[c] - x_hat * mean_dz_xhat[c]);
                        }
                    }
                },
            )
        });
    let per_channel =
        |sums: &[f64]| from_values(sums.iter().map(|&s| s as f32).collect(), [channels]);
    Gradient {
        x: from_values(dx, [rows, channels]),
        gamma: per_channel(&gamma_grad),
        beta: per_channel(&beta_grad),
        summed: dz_tensor,
    }
}

/// One impl for both arities: the parents are x, γ and β, then the shortcut when there is one
/// (N = 4); zipping with the parents drops the shortcut's gradient when N = 3.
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
        let gradients = [gradient.x, gradient.gamma, gradient.beta, gradient.summed];
        for (parent, gradient) in ops.parents.into_iter().zip(gradients) {
            if let Some(node) = parent {
                grads.register::<Flex>(node.id, gradient);
            }
        }
    }
}
