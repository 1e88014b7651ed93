//! Training losses on predicted velocities `[B, 2, T]` against their targets (paper §3.3).
//!
//! Normalisation (the paper leaves it open): every term is a mean over the batch, both velocity
//! components and the window's samples, so a loss does not grow with the batch or the window.

use crate::spec::LossKind;
use burn::tensor::Tensor;

/// Mean squared velocity error.
pub fn mse(prediction: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    (prediction - target).powf_scalar(2.0).mean()
}

/// IVL, the integral velocity loss: the error of the positions integrated from the predicted
/// velocities over the window, plus the velocity error itself (L_v = L_v^p + L_v^e).
///
/// Positions are integrated in units of the window's duration, p_t = (1/T) Σ_{k≤t} (v̂_k − v_k),
/// so the position term does not depend on the sample rate: a constant velocity error e gives a
/// position error growing linearly to e at the window's end. Needs one velocity per sample.
pub fn ivl(prediction: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    let [_, _, samples] = prediction.dims();
    let error = prediction - target; // [B, 2, T]
    let position = error.clone().cumsum(2) / samples as f64; // [B, 2, T]
    position.powf_scalar(2.0).mean() + error.powf_scalar(2.0).mean()
}

/// The loss a run trains with.
pub fn loss(kind: LossKind, prediction: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    match kind {
        LossKind::Mse => mse(prediction, target),
        LossKind::Ivl => ivl(prediction, target),
    }
}
