//! A fused LSTM layer for burn's `Lstm` and `BiLstm` modules, on their own parameters (so
//! initialisation, checkpoints and weight files are unchanged).
//!
//! burn's `Lstm::forward` computes each gate with two matrix products per time step (8 small
//! products a step), each activation and product a node of the autodiff graph, and writes each
//! step's hidden state into the output with `slice_assign`, which under autodiff copies the whole
//! `[B, T, H]` output at every step: quadratic in the window. Here a layer is one autodiff node,
//! as PyTorch's own CPU LSTM is one operation:
//! - forwards in training, all steps' input products are one product per share of the batch
//!   (below), over the whole window; then each step adds one `[n, H] × [H, 4H]` product of the previous hidden states
//!   onto its gates, in place, with the weights packed once for the whole window
//!   ([`super::packed_product`]), and one vectorised pass applies the sigmoids and tanhs and
//!   updates the cell;
//! - backwards through time, one pass per step makes the gates' gradients and one packed product
//!   carries the gradient to the previous hidden state; the weights' and the input's gradients
//!   are then three products over all steps at once ([`super::product`], gemm);
//! - in evaluation (no backward pass to feed) only one step's state is kept, so a share's work
//!   stays in cache, and each step is one packed product of `[x_t, h_{t-1}]` with the stacked
//!   weights;
//! - the batch's sequences are independent, so they are split over the run's threads, each
//!   thread walking its own share of sequences through the whole window with no wait between
//!   steps, in time-major buffers of its own. The split follows the thread count, so the
//!   weights' gradients are summed in another order at another thread count: runs with different
//!   `threads` agree to float rounding, not bit for bit.
//!
//! Same arithmetic as burn's (sigmoid gates, tanh candidate and output, no clipping, no coupled
//! gates), summed in another order and with the vectorised sigmoid and tanh of
//! [`super::vector`]: results agree with burn's to float rounding, values and gradients (tested
//! in `tests/kernels.rs`). On other backends or element types burn's own `forward` runs.

use burn::backend::TensorMetadata;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Flex};
use burn::nn::activation::Activation;
use burn::nn::{BiLstm, Lstm};
use burn::tensor::{DType, Tensor};
use rayon::prelude::*;

use super::flex_buffers::{contiguous, from_values, values};
use super::packed_product::{PackedRight, multiply_packed};
use super::product::{Threads, View, ViewMut, multiply};
use super::vector::{
    self, BLOCK, MulAdd, blocks, load_block, sigmoid_with, store_block, tanh_with, with_simd,
    with_vector_units, with_vector_units_and_fma,
};
use pulp::{Simd, WithSimd};

type Tracked = Autodiff<Flex>;

/// Refuses a module this forward pass does not compute the way burn's would.
fn check_supported(module: &Lstm) {
    assert!(
        module.batch_first
            && module.clip.is_none()
            && !module.input_forget
            && module.forget_gate.is_some()
            && matches!(module.gate_activation, Activation::Sigmoid(_))
            && matches!(module.cell_activation, Activation::Tanh(_))
            && matches!(module.hidden_activation, Activation::Tanh(_)),
        "model::recurrent computes a batch-first LSTM with sigmoid gates, tanh cell and output, \
         a forget gate and no clipping; this module differs: use Lstm::forward"
    );
}

/// The gates' weights side by side, in the order input, forget, output, cell: the input
/// weights `[d_in, 4H]`, the hidden weights `[H, 4H]` and the summed biases `[4H]`.
fn stacked_weights(module: &Lstm) -> (Tensor<2>, Tensor<2>, Option<Tensor<1>>) {
    let forget = module.forget_gate.as_ref().expect("checked: a forget gate");
    let gates = [
        &module.input_gate,
        forget,
        &module.output_gate,
        &module.cell_gate,
    ];
    let input = Tensor::cat(
        gates
            .iter()
            .map(|g| g.input_transform.weight.val())
            .collect(),
        1,
    );
    let hidden = Tensor::cat(
        gates
            .iter()
            .map(|g| g.hidden_transform.weight.val())
            .collect(),
        1,
    );
    // burn gives either every transform a bias or none: a mix would be dropped here.
    assert!(
        gates
            .iter()
            .all(|g| g.input_transform.bias.is_some() == g.hidden_transform.bias.is_some()),
        "model::recurrent computes LSTMs whose gates all have biases or none"
    );
    let biases: Option<Vec<Tensor<1>>> = gates
        .iter()
        .map(|g| {
            let input = g.input_transform.bias.as_ref()?.val();
            let hidden = g.hidden_transform.bias.as_ref()?.val();
            Some(input + hidden)
        })
        .collect();
    (input, hidden, biases.map(|b| Tensor::cat(b, 0)))
}

/// `inputs` `[B, T, d_in]` (batch first) → hidden states `[B, T, H]`, from a zero state, in the
/// module's own direction (`reverse` modules run from the last step to the first; the output
/// stays in time order). As `module.forward(inputs, None).0`, faster.
pub fn lstm_forward(module: &Lstm, inputs: Tensor<3>) -> Tensor<3> {
    match fused_run(module, inputs.clone(), module.reverse) {
        Some(states) => states,
        None => module.forward(inputs, None).0,
    }
}

/// `inputs` `[B, T, d_in]` → `[B, T, 2H]`: the forward direction's states, then the reverse's,
/// as `module.forward(inputs, None).0`, faster.
pub fn bilstm_forward(module: &BiLstm, inputs: Tensor<3>) -> Tensor<3> {
    assert!(
        module.batch_first,
        "model::recurrent computes batch-first LSTMs"
    );
    // burn's BiLstm runs its `forward` module in that module's own direction, and its `reverse`
    // module backwards in time whatever its own flag says.
    let forward = fused_run(&module.forward, inputs.clone(), module.forward.reverse);
    let backward = fused_run(&module.reverse, inputs.clone(), true);
    match (forward, backward) {
        (Some(forward), Some(backward)) => Tensor::cat(vec![forward, backward], 2),
        _ => module.forward(inputs, None).0,
    }
}

/// One LSTM over `inputs`, forwards or backwards in time, as one fused node on burn's CPU
/// tensors (f32, with or without autodiff); `None` on anything else.
fn fused_run(module: &Lstm, inputs: Tensor<3>, reverse: bool) -> Option<Tensor<3>> {
    check_supported(module);
    let [_, steps, _] = inputs.dims();
    assert!(steps > 0, "an LSTM over an empty sequence");
    let (w_input, w_hidden, bias) = stacked_weights(module);
    let bias = bias.unwrap_or_else(|| Tensor::zeros([4 * module.d_hidden], &inputs.device()));
    let all_f32 = [
        inputs.dtype(),
        w_input.dtype(),
        w_hidden.dtype(),
        bias.dtype(),
    ]
    .iter()
    .all(|&d| d == DType::F32);
    if !all_f32 {
        return None;
    }
    if let (Ok(x), Ok(wi), Ok(wh), Ok(b)) = (
        inputs.clone().try_into_primitive::<Tracked>(),
        w_input.clone().try_into_primitive::<Tracked>(),
        w_hidden.clone().try_into_primitive::<Tracked>(),
        bias.clone().try_into_primitive::<Tracked>(),
    ) {
        return Some(Tensor::from_primitive::<Tracked>(tracked(
            x, wi, wh, b, reverse,
        )));
    }
    if let (Ok(x), Ok(wi), Ok(wh), Ok(b)) = (
        inputs.try_into_primitive::<Flex>(),
        w_input.try_into_primitive::<Flex>(),
        w_hidden.try_into_primitive::<Flex>(),
        bias.try_into_primitive::<Flex>(),
    ) {
        let geometry = Geometry::of(&x, &wh, reverse);
        let hidden = forward_only(geometry, &x, &wi, &wh, &b);
        return Some(Tensor::from_primitive::<Flex>(hidden));
    }
    None
}

/// The shape of one LSTM layer's work.
#[derive(Debug, Clone, Copy)]
struct Geometry {
    batch: usize,
    steps: usize,
    d_in: usize,
    hidden: usize,
    reverse: bool,
}

impl Geometry {
    /// From the input `[B, T, d_in]` and the hidden weights `[H, 4H]`.
    fn of(x: &FlexTensor, w_hidden: &FlexTensor, reverse: bool) -> Geometry {
        let [batch, steps, d_in] = x.shape().dims::<3>();
        let hidden = w_hidden.shape().dims::<2>()[0];
        assert!(
            hidden > 0 && d_in > 0,
            "an LSTM with no hidden units or no inputs"
        );
        Geometry {
            batch,
            steps,
            d_in,
            hidden,
            reverse,
        }
    }

    /// The time steps in the order the recurrence visits them.
    fn order(&self) -> Vec<usize> {
        let mut order: Vec<usize> = (0..self.steps).collect();
        if self.reverse {
            order.reverse();
        }
        order
    }

    /// The step whose state step `t` starts from, `None` for the first one visited.
    fn previous(&self, t: usize) -> Option<usize> {
        if self.reverse {
            Some(t + 1).filter(|&p| p < self.steps)
        } else {
            t.checked_sub(1)
        }
    }

    /// The batch split evenly over the pool's threads, as (first sequence, sequences) per share.
    /// Each share runs its sequences' whole recurrence on one thread, so the threads never wait
    /// for one another between steps (the sequences of a batch are independent).
    fn shares(&self) -> Vec<(usize, usize)> {
        let per_share = self.batch.div_ceil(rayon::current_num_threads()).max(1);
        (0..self.batch)
            .step_by(per_share)
            .map(|first| (first, per_share.min(self.batch - first)))
            .collect()
    }
}

/// One thread's share of the batch, sequences `first..first + n`, in time-major buffers: row
/// `t·n + s` is sequence `first + s` at step `t`, so each step's rows are one contiguous block
/// (the step's product reads and writes it in place, and the passes over it stream through
/// memory instead of jumping a whole window ahead per sequence).
#[derive(Debug, Clone)]
struct Share {
    first: usize,
    n: usize,
    /// `[T, n, d_in]`: the input.
    inputs: Vec<f32>,
    /// `[T, n, 4H]`: the gates after their activations: input, forget, output, cell.
    gates: Vec<f32>,
    /// `[T, n, H]`: the cell states.
    cells: Vec<f32>,
    /// `[T, n, H]`: their tanh (kept rather than computed again backwards).
    cell_tanhs: Vec<f32>,
    /// `[T, n, H]`: the hidden states.
    hidden: Vec<f32>,
}

/// Rows of a batch-first `[B, T, width]` buffer → the time-major `[T, n, width]` of sequences
/// `first..first + n`.
fn to_time_major(
    batch_first: &[f32],
    g: Geometry,
    first: usize,
    n: usize,
    width: usize,
) -> Vec<f32> {
    let mut out = Vec::with_capacity(g.steps * n * width);
    for t in 0..g.steps {
        for s in first..first + n {
            let at = (s * g.steps + t) * width;
            out.extend_from_slice(&batch_first[at..at + width]);
        }
    }
    out
}

/// A share's time-major `[T, n, width]` rows → its sequences' rows of a batch-first buffer, given
/// as their `[n, T, width]` part.
fn to_batch_first(time_major: &[f32], g: Geometry, n: usize, width: usize, out: &mut [f32]) {
    for (s, sequence) in out.chunks_exact_mut(g.steps * width).take(n).enumerate() {
        for (t, row) in sequence.chunks_exact_mut(width).enumerate() {
            let at = (t * n + s) * width;
            row.copy_from_slice(&time_major[at..at + width]);
        }
    }
}

/// The recurrence over every sequence of the batch, the shares in parallel: what the backward
/// pass needs, and the hidden states `[B, T, H]`.
fn forward(
    g: Geometry,
    x: &FlexTensor,
    w_input: &FlexTensor,
    w_hidden: &FlexTensor,
    bias: &FlexTensor,
) -> (Vec<Share>, FlexTensor) {
    let (x, w_input, w_hidden, bias) = (values(x), values(w_input), values(w_hidden), values(bias));
    let shares: Vec<Share> = g
        .shares()
        .into_par_iter()
        .map(|(first, n)| share_forward(g, first, n, &x, &w_input, &w_hidden, &bias))
        .collect();
    let h = g.hidden;
    let mut hidden = vec![0.0f32; g.batch * g.steps * h];
    if let Some(first) = shares.first() {
        hidden
            .par_chunks_mut(first.n * g.steps * h)
            .zip(shares.par_iter())
            .for_each(|(out, share)| to_batch_first(&share.hidden, g, share.n, h, out));
    }
    (shares, from_values(hidden, [g.batch, g.steps, h]))
}

/// The hidden states `[B, T, H]` alone, when no backward pass will follow (evaluation): each
/// share keeps one step's state instead of the whole window's, so it stays in cache, and each
/// step is one packed product of `[x_t, h_{t-1}]` with the input and hidden weights stacked.
fn forward_only(
    g: Geometry,
    x: &FlexTensor,
    w_input: &FlexTensor,
    w_hidden: &FlexTensor,
    bias: &FlexTensor,
) -> FlexTensor {
    let (x, w_input, w_hidden, bias) = (values(x), values(w_input), values(w_hidden), values(bias));
    // [W_input; W_hidden]: `[d_in + H, 4H]`, both row-major with 4H columns.
    let stacked: Vec<f32> = w_input.iter().chain(w_hidden.iter()).copied().collect();
    let (steps, h) = (g.steps, g.hidden);
    let mut hidden = vec![0.0f32; g.batch * steps * h];
    let shares = g.shares();
    let per_share = shares.first().map_or(1, |&(_, n)| n);
    hidden
        .par_chunks_mut(per_share * steps * h)
        .zip(shares.into_par_iter())
        .for_each(|(out, (first, n))| {
            with_simd(StepsOnly {
                g,
                first,
                n,
                x: &x,
                stacked: &stacked,
                bias: &bias,
                out,
            })
        });
    from_values(hidden, [g.batch, steps, h])
}

/// One share's recurrence for [`forward_only`], on [`with_simd`]'s vector units; `out` is its
/// sequences' part `[n, T, H]` of the batch-first output.
struct StepsOnly<'a> {
    g: Geometry,
    first: usize,
    n: usize,
    x: &'a [f32],
    stacked: &'a [f32],
    bias: &'a [f32],
    out: &'a mut [f32],
}

impl WithSimd for StepsOnly<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        let StepsOnly {
            g,
            first,
            n,
            x,
            stacked,
            bias,
            out,
        } = self;
        let (steps, d_in, h) = (g.steps, g.d_in, g.hidden);
        let depth = d_in + h;
        let weights = PackedRight::<S>::new(View::row_major(stacked, depth, 4 * h));
        // Row s: sequence s's input at this step, then its previous hidden state (zeros first).
        let mut joined = vec![0.0f32; n * depth];
        let mut gates = vec![0.0f32; n * 4 * h];
        let mut cell = vec![0.0f32; n * h];
        let blocked = vector::copies_into_blocks();
        for t in g.order() {
            for (s, row) in joined.chunks_exact_mut(depth).enumerate() {
                let at = ((first + s) * steps + t) * d_in;
                row[..d_in].copy_from_slice(&x[at..at + d_in]);
            }
            // The bias is added in the cell pass, which reads every gate anyway: no copy of it
            // into each row first.
            multiply_packed(
                simd,
                ViewMut::row_major(&mut gates, n, 4 * h),
                View::row_major(&joined, n, depth),
                &weights,
                false,
            );
            with_vector_units_and_fma(
                #[inline(always)]
                |mul_add| {
                    for s in 0..n {
                        let row = s * h..(s + 1) * h;
                        // The new hidden state straight into the next step's left factor.
                        cell_state_forward(
                            blocked,
                            &gates[s * 4 * h..(s + 1) * 4 * h],
                            bias,
                            &mut cell[row],
                            &mut joined[s * depth + d_in..(s + 1) * depth],
                            mul_add,
                        );
                    }
                },
            );
            for s in 0..n {
                let at = (s * steps + t) * h;
                out[at..at + h].copy_from_slice(&joined[s * depth + d_in..(s + 1) * depth]);
            }
        }
    }
}

/// One share forwards. All steps' input products are one `[T·n, d_in] × [d_in, 4H]` product
/// first (the input does not depend on the recurrence). Then, step by step, one `[n, H] × [H, 4H]`
/// product adds the previous hidden states onto the step's gates, in place, and one pass per
/// sequence applies the activations and updates the cell and hidden states.
fn share_forward(
    g: Geometry,
    first: usize,
    n: usize,
    x: &[f32],
    w_input: &[f32],
    w_hidden: &[f32],
    bias: &[f32],
) -> Share {
    let Geometry {
        steps,
        d_in,
        hidden: h,
        ..
    } = g;
    let rows = steps * n;
    let inputs = to_time_major(x, g, first, n, d_in);
    let mut gates: Vec<f32> = Vec::with_capacity(rows * 4 * h);
    for _ in 0..rows {
        gates.extend_from_slice(bias);
    }
    multiply(
        ViewMut::row_major(&mut gates, rows, 4 * h),
        View::row_major(&inputs, rows, d_in),
        View::row_major(w_input, d_in, 4 * h),
        true,
        Threads::One,
    );
    let mut cells = vec![0.0f32; rows * h];
    let mut cell_tanhs = vec![0.0f32; rows * h];
    let mut hidden = vec![0.0f32; rows * h];
    with_simd(ForwardSteps {
        g,
        n,
        w_hidden,
        gates: &mut gates,
        cells: &mut cells,
        cell_tanhs: &mut cell_tanhs,
        hidden: &mut hidden,
    });
    Share {
        first,
        n,
        inputs,
        gates,
        cells,
        cell_tanhs,
        hidden,
    }
}

/// A share's recurrence forwards, on [`with_simd`]'s vector units: its time-major buffers, the
/// gates already holding the input products and the bias.
struct ForwardSteps<'a> {
    g: Geometry,
    n: usize,
    w_hidden: &'a [f32],
    gates: &'a mut [f32],
    cells: &'a mut [f32],
    cell_tanhs: &'a mut [f32],
    hidden: &'a mut [f32],
}

impl WithSimd for ForwardSteps<'_> {
    type Output = ();

    /// Step by step: the recurrent product (weights packed once for the whole window), then the
    /// activations and the state updates, sequence by sequence.
    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        let ForwardSteps {
            g,
            n,
            w_hidden,
            gates,
            cells,
            cell_tanhs,
            hidden,
        } = self;
        let h = g.hidden;
        let w_hidden = PackedRight::<S>::new(View::row_major(w_hidden, h, 4 * h));
        let mut cell = vec![0.0f32; n * h];
        let blocked = vector::copies_into_blocks();
        for t in g.order() {
            let step_gates = &mut gates[t * n * 4 * h..(t + 1) * n * 4 * h];
            if let Some(p) = g.previous(t) {
                // gates[t] += hidden[p] · W_hidden
                multiply_packed(
                    simd,
                    ViewMut::row_major(step_gates, n, 4 * h),
                    View::row_major(&hidden[p * n * h..(p + 1) * n * h], n, h),
                    &w_hidden,
                    true,
                );
            }
            let step = t * n * h..(t + 1) * n * h;
            let (cells, cell_tanhs) = (&mut cells[step.clone()], &mut cell_tanhs[step.clone()]);
            let hidden = &mut hidden[step];
            // A loop the compiler vectorises itself, which it does through `with_vector_units`
            // (inline here, the packed product's generic code kept it scalar).
            with_vector_units_and_fma(
                #[inline(always)]
                |mul_add| {
                    for s in 0..n {
                        let row = s * h..(s + 1) * h;
                        cell_forward(
                            blocked,
                            &mut step_gates[s * 4 * h..(s + 1) * 4 * h],
                            &mut cell[row.clone()],
                            &mut cells[row.clone()],
                            &mut cell_tanhs[row.clone()],
                            &mut hidden[row],
                            mul_add,
                        );
                    }
                },
            );
        }
    }
}

/// A share's recurrence backwards, on [`with_simd`]'s vector units: it fills `d_gates`
/// `[T, n, 4H]` from the gradient of the share's hidden states (time-major `d_out`).
struct BackwardSteps<'a> {
    g: Geometry,
    share: &'a Share,
    d_out: &'a [f32],
    w_hidden: &'a [f32],
    d_gates: &'a mut [f32],
}

impl WithSimd for BackwardSteps<'_> {
    type Output = ();

    /// Step by step, last visited first: the gates' gradients sequence by sequence, then the
    /// product (W_hiddenᵀ packed once) that carries the gradient to the previous hidden states.
    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        let BackwardSteps {
            g,
            share,
            d_out,
            w_hidden,
            d_gates,
        } = self;
        let (n, h) = (share.n, g.hidden);
        let w_hidden_t = PackedRight::<S>::new(View::row_major(w_hidden, h, 4 * h).transposed());
        let mut d_cell = vec![0.0f32; n * h];
        let mut d_recurrent = vec![0.0f32; n * h];
        let zero_state = vec![0.0f32; n * h];
        let blocked = vector::copies_into_blocks();
        for t in g.order().into_iter().rev() {
            let p = g.previous(t);
            let step = t * n * h..(t + 1) * n * h;
            let step_d_gates = &mut d_gates[t * n * 4 * h..(t + 1) * n * 4 * h];
            let step_gates = &share.gates[t * n * 4 * h..(t + 1) * n * 4 * h];
            let (cell_tanhs, d_out) = (&share.cell_tanhs[step.clone()], &d_out[step]);
            let previous_cells = p.map_or(&zero_state[..], |p| {
                &share.cells[p * n * h..(p + 1) * n * h]
            });
            with_vector_units(
                #[inline(always)]
                || {
                    for s in 0..n {
                        let row = s * h..(s + 1) * h;
                        cell_backward(
                            blocked,
                            &step_gates[s * 4 * h..(s + 1) * 4 * h],
                            &cell_tanhs[row.clone()],
                            &previous_cells[row.clone()],
                            &d_out[row.clone()],
                            &d_recurrent[row.clone()],
                            &mut d_cell[row],
                            &mut step_d_gates[s * 4 * h..(s + 1) * 4 * h],
                        );
                    }
                },
            );
            if p.is_some() {
                // d_recurrent = d_gates[t] · W_hiddenᵀ
                multiply_packed(
                    simd,
                    ViewMut::row_major(&mut d_recurrent, n, h),
                    View::row_major(step_d_gates, n, 4 * h),
                    &w_hidden_t,
                    false,
                );
            }
        }
    }
}

/// One unit of the cell forwards, from its four pre-activation gates and the previous cell
/// state: the activated gates (kept for the backward pass), the new cell state, its tanh and the
/// hidden state.
/// `mul_add`: the exponentials' polynomials fused where the copy has FMA.
#[inline(always)]
fn unit_forward(i: f32, f: f32, o: f32, g: f32, previous_c: f32, mul_add: MulAdd) -> [f32; 7] {
    let (sigmoid, tanh) = (|x| sigmoid_with(x, mul_add), |x| tanh_with(x, mul_add));
    let (i, f, o, g) = (sigmoid(i), sigmoid(f), sigmoid(o), tanh(g));
    let c = f * previous_c + i * g;
    let tanh_c = tanh(c);
    [i, f, o, g, c, tanh_c, o * tanh_c]
}

/// One unit of the cell backwards: from the activated gates, the cell state's tanh, the previous
/// cell state, the gradient reaching the hidden state and the running gradient of the cell
/// state, the gradients of the four pre-activation gates and of the previous cell state.
#[inline(always)]
fn unit_backward(gates: [f32; 4], tanh_c: f32, previous_c: f32, dh: f32, d_c: f32) -> [f32; 5] {
    let [i, f, o, g] = gates;
    // h = o·tanh(c); c = f·c_prev + i·g
    let dc = d_c + dh * o * (1.0 - tanh_c * tanh_c);
    [
        dc * g * i * (1.0 - i),
        dc * previous_c * f * (1.0 - f),
        dh * tanh_c * o * (1.0 - o),
        dc * i * (1.0 - g * g),
        dc * f,
    ]
}

/// One step of one sequence: the pre-activation `gates` `[4H]` become the activated gates (kept
/// for the backward pass), the running `cell` state is updated, and the new cell state, its tanh
/// and the hidden state are written out. Over the slices where they vectorise (AVX2), block by
/// block through the stack where they do not (AVX-512: [`vector::copies_into_blocks`]).
#[inline(always)]
fn cell_forward(
    blocked: bool,
    gates: &mut [f32],
    cell: &mut [f32],
    cell_out: &mut [f32],
    cell_tanh_out: &mut [f32],
    hidden_out: &mut [f32],
    mul_add: MulAdd,
) {
    let h = cell.len();
    let (input, rest) = gates.split_at_mut(h);
    let (forget, rest) = rest.split_at_mut(h);
    let (output, candidate) = rest.split_at_mut(h);
    if !blocked {
        // Slices cut to one length, so the compiler drops the bounds checks.
        let (candidate, cell_out) = (&mut candidate[..h], &mut cell_out[..h]);
        let (cell_tanh_out, hidden_out) = (&mut cell_tanh_out[..h], &mut hidden_out[..h]);
        for j in 0..h {
            let [i, f, o, g, c, tanh_c, hidden] = unit_forward(
                input[j],
                forget[j],
                output[j],
                candidate[j],
                cell[j],
                mul_add,
            );
            (input[j], forget[j], output[j], candidate[j]) = (i, f, o, g);
            (cell[j], cell_out[j], cell_tanh_out[j], hidden_out[j]) = (c, c, tanh_c, hidden);
        }
        return;
    }
    for span in blocks(h) {
        // Each block loaded on its own: `[slices].map(load_block)` is a call to `array::map`,
        // not inlined into the vector units' copy, and copies the blocks through `memcpy`.
        let mut i = load_block(&input[span.clone()]);
        let mut f = load_block(&forget[span.clone()]);
        let mut o = load_block(&output[span.clone()]);
        let mut g = load_block(&candidate[span.clone()]);
        let mut c = load_block(&cell[span.clone()]);
        let (mut tanh_c, mut hidden) = ([0.0; BLOCK], [0.0; BLOCK]);
        for k in 0..BLOCK {
            [i[k], f[k], o[k], g[k], c[k], tanh_c[k], hidden[k]] =
                unit_forward(i[k], f[k], o[k], g[k], c[k], mul_add);
        }
        store_block(&mut input[span.clone()], &i);
        store_block(&mut forget[span.clone()], &f);
        store_block(&mut output[span.clone()], &o);
        store_block(&mut candidate[span.clone()], &g);
        store_block(&mut cell[span.clone()], &c);
        store_block(&mut cell_out[span.clone()], &c);
        store_block(&mut cell_tanh_out[span.clone()], &tanh_c);
        store_block(&mut hidden_out[span], &hidden);
    }
}

/// [`cell_forward`] in evaluation, where nothing is kept for a backward pass: from the
/// pre-activation `gates` `[4H]` (without their `bias` `[4H]`, added here), the running `cell`
/// state is updated and the hidden state written to `hidden_out`; the activated gates, the cell
/// state's copy and its tanh are not stored (in an R-LSTM evaluation those stores and the
/// copies around them took a fifth of the time, profiled on a Zen 5 EPYC).
#[inline(always)]
fn cell_state_forward(
    blocked: bool,
    gates: &[f32],
    bias: &[f32],
    cell: &mut [f32],
    hidden_out: &mut [f32],
    mul_add: MulAdd,
) {
    let h = cell.len();
    let gate = |q: usize| (&gates[q * h..(q + 1) * h], &bias[q * h..(q + 1) * h]);
    let [
        (input, b_input),
        (forget, b_forget),
        (output, b_output),
        (candidate, b_candidate),
    ] = [0, 1, 2, 3].map(gate);
    if !blocked {
        let hidden_out = &mut hidden_out[..h];
        for j in 0..h {
            let [.., c, _, hidden] = unit_forward(
                input[j] + b_input[j],
                forget[j] + b_forget[j],
                output[j] + b_output[j],
                candidate[j] + b_candidate[j],
                cell[j],
                mul_add,
            );
            (cell[j], hidden_out[j]) = (c, hidden);
        }
        return;
    }
    for span in blocks(h) {
        // Each block loaded on its own, as in `cell_forward`.
        let (mut i, mut f) = (
            load_block(&input[span.clone()]),
            load_block(&forget[span.clone()]),
        );
        let (mut o, mut g) = (
            load_block(&output[span.clone()]),
            load_block(&candidate[span.clone()]),
        );
        let (b_i, b_f) = (
            load_block(&b_input[span.clone()]),
            load_block(&b_forget[span.clone()]),
        );
        let (b_o, b_g) = (
            load_block(&b_output[span.clone()]),
            load_block(&b_candidate[span.clone()]),
        );
        let mut c = load_block(&cell[span.clone()]);
        let mut hidden = [0.0; BLOCK];
        for k in 0..BLOCK {
            (i[k], f[k], o[k], g[k]) = (i[k] + b_i[k], f[k] + b_f[k], o[k] + b_o[k], g[k] + b_g[k]);
            let [.., c_new, _, h_new] = unit_forward(i[k], f[k], o[k], g[k], c[k], mul_add);
            (c[k], hidden[k]) = (c_new, h_new);
        }
        store_block(&mut cell[span.clone()], &c);
        store_block(&mut hidden_out[span], &hidden);
    }
}

/// One step of one sequence backwards. The gradient reaching this step's hidden state is what
/// the output passes (`reaching`) plus what the next step visited passes back (`carried`); with
/// the running gradient `d_cell` of the cell state (updated to the previous step's), it makes
/// the gradient of the pre-activation gates, written to `d_gates` `[4H]`. `previous_cell` is the
/// previous step's cell state (zeros at the first step visited). Over the slices or block by
/// block, as [`cell_forward`].
#[allow(clippy::too_many_arguments)] // the step's seven buffers, and how to loop over them
#[inline(always)]
fn cell_backward(
    blocked: bool,
    gates: &[f32],
    cell_tanh: &[f32],
    previous_cell: &[f32],
    reaching: &[f32],
    carried: &[f32],
    d_cell: &mut [f32],
    d_gates: &mut [f32],
) {
    let h = d_cell.len();
    let (input, rest) = gates.split_at(h);
    let (forget, rest) = rest.split_at(h);
    let (output, candidate) = rest.split_at(h);
    let (d_input, rest) = d_gates.split_at_mut(h);
    let (d_forget, rest) = rest.split_at_mut(h);
    let (d_output, d_candidate) = rest.split_at_mut(h);
    if !blocked {
        let (candidate, d_candidate) = (&candidate[..h], &mut d_candidate[..h]);
        let (cell_tanh, previous_cell) = (&cell_tanh[..h], &previous_cell[..h]);
        let (reaching, carried) = (&reaching[..h], &carried[..h]);
        for j in 0..h {
            let gates = [input[j], forget[j], output[j], candidate[j]];
            let dh = reaching[j] + carried[j];
            let [d_i, d_f, d_o, d_g, d_c] =
                unit_backward(gates, cell_tanh[j], previous_cell[j], dh, d_cell[j]);
            (d_input[j], d_forget[j], d_output[j], d_candidate[j]) = (d_i, d_f, d_o, d_g);
            d_cell[j] = d_c;
        }
        return;
    }
    for span in blocks(h) {
        let (i, f) = (
            load_block(&input[span.clone()]),
            load_block(&forget[span.clone()]),
        );
        let (o, g) = (
            load_block(&output[span.clone()]),
            load_block(&candidate[span.clone()]),
        );
        let tanh_c = load_block(&cell_tanh[span.clone()]);
        let previous_c = load_block(&previous_cell[span.clone()]);
        let reaching = load_block(&reaching[span.clone()]);
        let carried = load_block(&carried[span.clone()]);
        let mut d_c = load_block(&d_cell[span.clone()]);
        let [mut d_i, mut d_f, mut d_o, mut d_g] = [[0.0; BLOCK]; 4];
        for k in 0..BLOCK {
            let gates = [i[k], f[k], o[k], g[k]];
            let dh = reaching[k] + carried[k];
            [d_i[k], d_f[k], d_o[k], d_g[k], d_c[k]] =
                unit_backward(gates, tanh_c[k], previous_c[k], dh, d_c[k]);
        }
        store_block(&mut d_input[span.clone()], &d_i);
        store_block(&mut d_forget[span.clone()], &d_f);
        store_block(&mut d_output[span.clone()], &d_o);
        store_block(&mut d_candidate[span.clone()], &d_g);
        store_block(&mut d_cell[span], &d_c);
    }
}

/// Which of the layer's four inputs need a gradient.
#[derive(Debug, Clone, Copy)]
struct Wanted {
    input: bool,
    w_input: bool,
    w_hidden: bool,
    bias: bool,
}

/// One share's part of the layer's gradients: its sequences' input gradient (time-major
/// `[T, n, d_in]`), and its terms of the weights' and the bias's sums.
struct ShareGradients {
    input: Option<Vec<f32>>,
    w_input: Option<Vec<f32>>,
    w_hidden: Option<Vec<f32>>,
    bias: Option<Vec<f32>>,
}

/// One share backwards through time: step by step (last visited first), one pass per sequence
/// makes the gates' gradients and one `[n, 4H] × [4H, H]` product carries the gradient to the
/// previous hidden states. Then the input's and the weights' gradients are one product each over
/// all the share's steps, and the bias's a column sum.
fn share_backward(
    g: Geometry,
    share: &Share,
    d_out: &[f32],
    w_input: &[f32],
    w_hidden: &[f32],
    wanted: Wanted,
) -> ShareGradients {
    let Geometry {
        steps, hidden: h, ..
    } = g;
    let n = share.n;
    let rows = steps * n;
    let d_out = to_time_major(d_out, g, share.first, n, h);
    let mut d_gates = vec![0.0f32; rows * 4 * h];
    with_simd(BackwardSteps {
        g,
        share,
        d_out: &d_out,
        w_hidden,
        d_gates: &mut d_gates,
    });
    products_over_steps(g, share, &d_gates, w_input, wanted)
}

/// A share's input, weight and bias gradients from its gates' gradients `[T, n, 4H]`: one
/// product each over all its steps (the weights are the same at every step), and a column sum.
fn products_over_steps(
    g: Geometry,
    share: &Share,
    d_gates: &[f32],
    w_input: &[f32],
    wanted: Wanted,
) -> ShareGradients {
    let Geometry {
        steps,
        d_in,
        hidden: h,
        ..
    } = g;
    let n = share.n;
    let rows = steps * n;
    let input = wanted.input.then(|| {
        // d_inputs = d_gates · W_inputᵀ
        let mut d_inputs = vec![0.0f32; rows * d_in];
        multiply(
            ViewMut::row_major(&mut d_inputs, rows, d_in),
            View::row_major(d_gates, rows, 4 * h),
            View::row_major(w_input, d_in, 4 * h).transposed(),
            false,
            Threads::One,
        );
        d_inputs
    });
    let w_input = wanted.w_input.then(|| {
        // d_W_input = inputsᵀ · d_gates
        let mut d_w = vec![0.0f32; d_in * 4 * h];
        multiply(
            ViewMut::row_major(&mut d_w, d_in, 4 * h),
            View::row_major(&share.inputs, rows, d_in).transposed(),
            View::row_major(d_gates, rows, 4 * h),
            false,
            Threads::One,
        );
        d_w
    });
    let w_hidden = wanted.w_hidden.then(|| {
        // d_W_hidden = Σ_t hidden[previous(t)]ᵀ · d_gates[t]: time-major, the steps with a
        // previous one are one block, and their previous steps' hidden states another.
        let with_previous = (steps - 1) * n;
        let (hidden_from, gates_from) = if g.reverse { (n, 0) } else { (0, n) };
        let mut d_w = vec![0.0f32; h * 4 * h];
        multiply(
            ViewMut::row_major(&mut d_w, h, 4 * h),
            View::row_major(&share.hidden[hidden_from * h..], with_previous, h).transposed(),
            View::row_major(&d_gates[gates_from * 4 * h..], with_previous, 4 * h),
            false,
            Threads::One,
        );
        d_w
    });
    let bias = wanted.bias.then(|| {
        let mut d_bias = vec![0.0f32; 4 * h];
        for row in d_gates.chunks_exact(4 * h) {
            d_bias.iter_mut().zip(row).for_each(|(b, &d)| *b += d);
        }
        d_bias
    });
    ShareGradients {
        input,
        w_input,
        w_hidden,
        bias,
    }
}

/// Σ of the shares' terms, element by element (`None` when not wanted).
fn sum_of(terms: impl Iterator<Item = Option<Vec<f32>>>) -> Option<Vec<f32>> {
    terms.reduce(|total, term| {
        let (mut total, term) = (total?, term?);
        total.iter_mut().zip(&term).for_each(|(a, b)| *a += b);
        Some(total)
    })?
}

/// The layer as one node of burn's autodiff graph, its parents the input, the two stacked
/// weights and the summed bias.
fn tracked(
    x: FloatTensor<Tracked>,
    w_input: FloatTensor<Tracked>,
    w_hidden: FloatTensor<Tracked>,
    bias: FloatTensor<Tracked>,
    reverse: bool,
) -> FloatTensor<Tracked> {
    let prepared = LstmStep
        .prepare::<NoCheckpointing>([x.node(), w_input.node(), w_hidden.node(), bias.node()])
        .compute_bound()
        .stateful();
    let (xp, wi, wh, b) = (
        x.primitive().clone(),
        w_input.primitive().clone(),
        w_hidden.primitive().clone(),
        bias.primitive().clone(),
    );
    let geometry = Geometry::of(&xp, &wh, reverse);
    match prepared {
        OpsKind::Tracked(prep) => {
            let (shares, hidden) = forward(geometry, &xp, &wi, &wh, &b);
            let state = LstmState {
                geometry,
                w_input: wi,
                w_hidden: wh,
                shares,
            };
            prep.finish(state, hidden)
        }
        OpsKind::UnTracked(prep) => prep.finish(forward_only(geometry, &xp, &wi, &wh, &b)),
    }
}

#[derive(Debug)]
struct LstmStep;

/// What the backward pass reads: the weights and each share's buffers.
#[derive(Debug, Clone)]
struct LstmState {
    geometry: Geometry,
    w_input: FlexTensor,
    w_hidden: FlexTensor,
    shares: Vec<Share>,
}

impl Backward<Flex, 4> for LstmStep {
    type State = LstmState;

    fn backward(
        self,
        ops: Ops<Self::State, 4>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let d_hidden = contiguous(grads.consume::<Flex>(&ops.node));
        let d_hidden: &[f32] = d_hidden.as_slice().expect("`contiguous` made it one run");
        let LstmState {
            geometry: g,
            w_input,
            w_hidden,
            shares,
        } = ops.state;
        let [x_node, w_input_node, w_hidden_node, bias_node] = ops.parents;
        let wanted = Wanted {
            input: x_node.is_some(),
            w_input: w_input_node.is_some(),
            w_hidden: w_hidden_node.is_some(),
            bias: bias_node.is_some(),
        };
        let (w_input, w_hidden) = (values(&w_input), values(&w_hidden));
        let parts: Vec<ShareGradients> = shares
            .par_iter()
            .map(|share| share_backward(g, share, d_hidden, &w_input, &w_hidden, wanted))
            .collect();
        let h = g.hidden;
        if let Some(node) = x_node {
            let mut d_x = vec![0.0f32; g.batch * g.steps * g.d_in];
            let per_share = shares.first().map_or(1, |share| share.n);
            d_x.par_chunks_mut(per_share * g.steps * g.d_in)
                .zip(shares.par_iter().zip(&parts))
                .for_each(|(out, (share, part))| {
                    let d_inputs = part.input.as_ref().expect("wanted");
                    to_batch_first(d_inputs, g, share.n, g.d_in, out)
                });
            let shape = [g.batch, g.steps, g.d_in];
            grads.register::<Flex>(node.id, from_values(d_x, shape));
        }
        let mut parts = parts;
        // An empty batch has no shares, and its weights a zero gradient.
        let mut total = |pick: fn(&mut ShareGradients) -> Option<Vec<f32>>, wanted: bool, len| {
            sum_of(parts.iter_mut().map(pick)).or_else(|| wanted.then(|| vec![0.0f32; len]))
        };
        let sums = (
            total(|p| p.w_input.take(), wanted.w_input, g.d_in * 4 * h),
            total(|p| p.w_hidden.take(), wanted.w_hidden, h * 4 * h),
            total(|p| p.bias.take(), wanted.bias, 4 * h),
        );
        if let (Some(node), Some(d_w)) = (w_input_node, sums.0) {
            grads.register::<Flex>(node.id, from_values(d_w, [g.d_in, 4 * h]));
        }
        if let (Some(node), Some(d_w)) = (w_hidden_node, sums.1) {
            grads.register::<Flex>(node.id, from_values(d_w, [h, 4 * h]));
        }
        if let (Some(node), Some(d_b)) = (bias_node, sums.2) {
            grads.register::<Flex>(node.id, from_values(d_b, [4 * h]));
        }
    }
}
