//! A faster forward pass for burn's `Lstm` and `BiLstm` modules, on their own parameters (so
//! initialisation, checkpoints and weight files are unchanged).
//!
//! burn's `Lstm::forward` computes each gate with two matrix products per time step (8 small
//! products a step) and writes each step's hidden state into the output with `slice_assign`,
//! which under autodiff copies the whole `[B, T, H]` output at every step, forwards and
//! backwards: quadratic in the window. Here each step is one `[B, d_in + H] × [d_in + H, 4H]`
//! product for all four gates, the three sigmoid gates are one activation, the steps' inputs
//! are sliced in blocks (see [`crate::model::lstm`]), and the hidden states are stacked once at the end.
//! Same arithmetic (sigmoid gates, tanh candidate and output, no clipping, no coupled gates),
//! summed in another order: results agree with burn's to float rounding (tested in
//! `tests/kernels.rs`).

use burn::nn::activation::Activation;
use burn::nn::{BiLstm, Lstm};
use burn::tensor::Tensor;
use burn::tensor::activation::{sigmoid, tanh};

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
    run(module, inputs, module.reverse)
}

/// `inputs` `[B, T, d_in]` → `[B, T, 2H]`: the forward direction's states, then the reverse's,
/// as `module.forward(inputs, None).0`, faster.
pub fn bilstm_forward(module: &BiLstm, inputs: Tensor<3>) -> Tensor<3> {
    assert!(
        module.batch_first,
        "model::recurrent computes batch-first LSTMs"
    );
    // burn's BiLstm runs its `reverse` module backwards in time whatever its own flag says.
    let forward = run(&module.forward, inputs.clone(), false);
    let backward = run(&module.reverse, inputs, true);
    Tensor::cat(vec![forward, backward], 2)
}

/// One LSTM over `inputs`, forwards or backwards in time.
///
/// Under autodiff, taking a slice costs its whole source in the backward pass (the gradient is
/// a zero tensor of the source's shape with the slice's gradient written in). Slicing each step
/// straight from the `[B, T, d_in]` input would cost T times the input; slicing blocks of √T
/// steps first, then steps from the block, costs about 2√T times.
fn run(module: &Lstm, inputs: Tensor<3>, reverse: bool) -> Tensor<3> {
    check_supported(module);
    let [b, t, d_in] = inputs.dims();
    assert!(t > 0, "an LSTM over an empty sequence");
    let h = module.d_hidden;
    let (w_input, w_hidden, bias) = stacked_weights(module);
    // [x_t, h_{t-1}] × [W_input; W_hidden]: one product a step for all four gates.
    let w_both = Tensor::cat(vec![w_input.clone(), w_hidden], 0); // [d_in + H, 4H]
    let bias = bias.map(|bias| bias.reshape([1, 4 * h]));
    let block = ((t as f64).sqrt().ceil() as usize).max(1);
    let mut starts: Vec<usize> = (0..t).step_by(block).collect();
    if reverse {
        starts.reverse();
    }
    let mut states: Vec<Tensor<2>> = Vec::with_capacity(t);
    let mut cell: Option<Tensor<2>> = None;
    let mut hidden: Option<Tensor<2>> = None;
    for start in starts {
        let end = (start + block).min(t);
        let steps = inputs.clone().slice([0..b, start..end, 0..d_in]); // [B, ≤√T, d_in]
        let mut offsets: Vec<usize> = (0..end - start).collect();
        if reverse {
            offsets.reverse();
        }
        for offset in offsets {
            let x = steps
                .clone()
                .slice([0..b, offset..offset + 1, 0..d_in])
                .reshape([b, d_in]);
            let mut gates = match &hidden {
                None => x.matmul(w_input.clone()),
                Some(previous) => Tensor::cat(vec![x, previous.clone()], 1).matmul(w_both.clone()),
            };
            if let Some(bias) = &bias {
                gates = gates + bias.clone();
            }
            let sigmoids = sigmoid(gates.clone().slice([0..b, 0..3 * h]));
            let input_gate = sigmoid_part(&sigmoids, b, 0, h);
            let forget_gate = sigmoid_part(&sigmoids, b, 1, h);
            let output_gate = sigmoid_part(&sigmoids, b, 2, h);
            let candidate = tanh(gates.slice([0..b, 3 * h..4 * h]));
            let next_cell = match cell {
                // A zero state: the forget gate multiplies zeros.
                None => input_gate * candidate,
                Some(c) => forget_gate * c + input_gate * candidate,
            };
            let next_hidden = output_gate * tanh(next_cell.clone());
            states.push(next_hidden.clone());
            cell = Some(next_cell);
            hidden = Some(next_hidden);
        }
    }
    if reverse {
        states.reverse();
    }
    Tensor::stack(states, 1)
}

/// Gate `k` (0 input, 1 forget, 2 output) of the stacked sigmoids `[B, 3H]`.
fn sigmoid_part(sigmoids: &Tensor<2>, b: usize, k: usize, h: usize) -> Tensor<2> {
    sigmoids.clone().slice([0..b, k * h..(k + 1) * h])
}
