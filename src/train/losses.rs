//! Training losses on predicted velocities `[B, 2, T]` against their targets (paper §3.3).
//!
//! Normalisation (the paper leaves it open): every term is a mean over the batch, both velocity
//! components and the window's samples, so a loss does not grow with the batch or the window.
//! The uncertainty losses take the predicted log σ per component (a diagonal covariance).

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

/// CNL, the covariance negative log-likelihood with a diagonal Σ = diag(σ²) (constant dropped):
/// mean of ½ (v̂ − v)² / σ² + ln σ.
pub fn cnl(prediction: Tensor<3>, log_sigma: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    let squared = (prediction - target).powf_scalar(2.0);
    let precision = (log_sigma.clone() * -2.0).exp();
    (squared * precision * 0.5 + log_sigma).mean()
}

/// IVL + CNL with learned uncertainty weights (Kendall et al. 2018), with s = log δ² for
/// stability: ½ e^(−s_v) L_v + ½ e^(−s_c) L_c + ½ (s_v + s_c). `log_variances` is [s_v, s_c].
pub fn ivl_cnl(
    prediction: Tensor<3>,
    log_sigma: Tensor<3>,
    target: Tensor<3>,
    log_variances: Tensor<1>,
) -> Tensor<1> {
    let s_v = log_variances.clone().narrow(0, 0, 1);
    let s_c = log_variances.narrow(0, 1, 1);
    let l_v = ivl(prediction.clone(), target.clone());
    let l_c = cnl(prediction, log_sigma, target);
    (s_v.clone() * -1.0).exp() * l_v * 0.5
        + (s_c.clone() * -1.0).exp() * l_c * 0.5
        + (s_v + s_c) * 0.5
}

/// What a network gave for a batch: velocities, and where it has the heads, log σ and the
/// learned loss weights.
pub struct Prediction {
    pub velocity: Tensor<3>,
    pub log_sigma: Option<Tensor<3>>,
    pub log_variances: Option<Tensor<1>>,
}

/// The loss a run trains with. `warming_up`: the uncertainty losses train the mean alone (CNL
/// as MSE, IVL+CNL as IVL) during `train.nll_warmup_epochs`, as TLIO does.
pub fn loss(
    kind: LossKind,
    prediction: Prediction,
    target: Tensor<3>,
    warming_up: bool,
) -> Tensor<1> {
    let uncertainty = || {
        prediction
            .log_sigma
            .clone()
            .expect("plan-time validation pairs uncertainty losses with models that have the head")
    };
    match (kind, warming_up) {
        (LossKind::Mse, _) | (LossKind::Cnl, true) => mse(prediction.velocity, target),
        (LossKind::Ivl, _) | (LossKind::IvlCnl, true) => ivl(prediction.velocity, target),
        (LossKind::Cnl, false) => cnl(prediction.velocity.clone(), uncertainty(), target),
        (LossKind::IvlCnl, false) => ivl_cnl(
            prediction.velocity.clone(),
            uncertainty(),
            target,
            prediction
                .log_variances
                .clone()
                .expect("models with the uncertainty head carry the loss weights"),
        ),
    }
}
