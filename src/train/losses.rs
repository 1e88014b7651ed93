//! Training losses on predicted velocities `[B, 2, T]` against their targets (paper §3.3), and
//! the validation terms a run logs and selects its best epoch on.
//!
//! Normalisation (the paper leaves it open): every term is a mean over the batch, both velocity
//! components and the window's samples, so a loss does not grow with the batch or the window.
//! The uncertainty losses take the predicted log σ per component (a diagonal covariance).
//!
//! **Bounded below.** The paper's IVL+CNL, ½e^(−s_v)·L_v + ½e^(−s_c)·L_c + ½(s_v + s_c), has no
//! minimum when L_c can be negative: CNL's ln σ term makes it negative whenever the errors are
//! small (the normal case at walking speeds), and then ∂/∂s_c = ½(1 − e^(−s_c)·L_c) > 0 for every
//! s_c, so Adam lowers s_c at every step, the weight on CNL grows without bound and the objective
//! falls for ever whatever the accuracy. Two changes make every term bounded below while keeping
//! the paper's idea (task weights learned as observation noise, Kendall et al. 2018):
//! - [`cnl`] is the Gaussian NLL shifted by its floor, ½r²/σ² + (ln σ − ln σ_min) ≥ 0, where
//!   σ_min is the uncertainty head's clamp ([`MIN_LOG_SIGMA`]). The shift is a constant, so
//!   CNL's own gradients and minimiser are unchanged; only its value is never negative. (Inside
//!   IVL+CNL it does move the learned balance: the CNL weight settles at 1 / (NLL + ln(1/σ_min)),
//!   not 1 / NLL, so it depends on the head's floor.)
//! - the learned log-variances s are squashed into ([`LOG_WEIGHT_MIN`], [`LOG_WEIGHT_MAX`]) by
//!   6·tanh(s/6) where the objective reads them, so no task weight reaches e^6 ≈ 403 nor
//!   e^(−6); unlike a clamp, the squash keeps a gradient everywhere, so a weight that
//!   overshoots is never stuck outside.
//!
//! With both, ½e^(−s)·L + ½s ≥ ½·LOG_WEIGHT_MIN for each task, so the objective is at least
//! [`IVL_CNL_LOWER_BOUND`]; with L ≥ 0 the optimal s is ln L, finite while L > 0.
//!
//! **Selection does not move with the weights.** Early stopping, the learning-rate plateau and
//! the best epoch read `train.select_on` ([`SelectOn`]), by default the validation velocity MSE,
//! which no learned weight can lower.

use crate::model::ctin::MIN_LOG_SIGMA;
use crate::spec::{LossKind, RunSpec, SelectOn};
use burn::tensor::Tensor;

/// Lower bound of the learned log-variances s = log δ² of `ivl_cnl` as the objective reads them
/// (task weight below e^6).
pub const LOG_WEIGHT_MIN: f64 = -6.0;
/// Upper bound of the learned log-variances (task weight above e^(−6)).
pub const LOG_WEIGHT_MAX: f64 = 6.0;

/// The learned log-variances as the objective reads them: 6·tanh(s/6), in (−6, 6), ≈ s near 0.
pub fn squashed_log_variances(log_variances: Tensor<1>) -> Tensor<1> {
    (log_variances / LOG_WEIGHT_MAX).tanh() * LOG_WEIGHT_MAX
}
/// The least value `ivl_cnl` can take: each of its two tasks is at least ½·[`LOG_WEIGHT_MIN`].
pub const IVL_CNL_LOWER_BOUND: f64 = LOG_WEIGHT_MIN;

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

/// CNL, the covariance negative log-likelihood with a diagonal Σ = diag(σ²), shifted by its
/// floor so that it is never negative: mean of ½ (v̂ − v)² / σ² + (ln σ − ln σ_min), with
/// σ_min = e^[`MIN_LOG_SIGMA`] the head's clamp. (The Gaussian's ½ ln 2π and the shift are
/// constants: the gradients are the NLL's own.)
pub fn cnl(prediction: Tensor<3>, log_sigma: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    let squared = (prediction - target).powf_scalar(2.0);
    let precision = (log_sigma.clone() * -2.0).exp();
    (squared * precision * 0.5 + (log_sigma - MIN_LOG_SIGMA)).mean()
}

/// IVL + CNL with learned uncertainty weights (Kendall et al. 2018), with s = log δ² for
/// stability: ½ e^(−s_v) L_v + ½ e^(−s_c) L_c + ½ (s_v + s_c), each s squashed into
/// ([`LOG_WEIGHT_MIN`], [`LOG_WEIGHT_MAX`]) ([`squashed_log_variances`]). `log_variances` is
/// [s_v, s_c]. Bounded below by [`IVL_CNL_LOWER_BOUND`] (see the module's doc).
pub fn ivl_cnl(
    prediction: Tensor<3>,
    log_sigma: Tensor<3>,
    target: Tensor<3>,
    log_variances: Tensor<1>,
) -> Tensor<1> {
    let s = squashed_log_variances(log_variances);
    let s_v = s.clone().narrow(0, 0, 1);
    let s_c = s.narrow(0, 1, 1);
    let l_v = ivl(prediction.clone(), target.clone());
    let l_c = cnl(prediction, log_sigma, target);
    (s_v.clone() * -1.0).exp() * l_v * 0.5
        + (s_c.clone() * -1.0).exp() * l_c * 0.5
        + (s_v + s_c) * 0.5
}

/// RoNIN's global position loss (Sachini/ronin `GlobalPosLoss`), with which RoNIN trains R-LSTM
/// (`full`) and R-TCN (`part`): positions are the cumulative sums of the velocities from the
/// window's second sample on, in RoNIN's units (velocity × samples, no time step), and the loss
/// is their mean squared error. `history: None` compares the positions over the whole window
/// (`full`); `Some(h)` compares the displacements over every h samples (`part`: RoNIN passes
/// the TCN's receptive field, so that only outputs whose inputs lie inside the window count).
pub fn global_pos(prediction: Tensor<3>, target: Tensor<3>, history: Option<usize>) -> Tensor<1> {
    let [_, _, samples] = prediction.dims();
    let error = (prediction - target).narrow(2, 1, samples - 1);
    let position = error.cumsum(2); // [B, 2, T − 1]
    let compared = match history {
        None => position,
        Some(h) => {
            let n = samples - 1 - h;
            position.clone().narrow(2, h, n) - position.narrow(2, 0, n)
        }
    };
    compared.powf_scalar(2.0).mean()
}

// Resolved by the model that has (or lacks) the receptive field; the objective reads it here.
pub use crate::model::checks::global_pos_history;
// What a network gives for a batch is the network's type (`model`); the losses read it.
pub use crate::model::Prediction;

/// The objective a run trains with: the loss, and what it needs resolved from the spec.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Objective {
    pub kind: LossKind,
    /// `global_pos`'s comparison span (see [`global_pos`]).
    pub global_pos_history: Option<usize>,
    pub select_on: SelectOn,
}

/// A batch's (or a split's) value of every term a run logs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Terms {
    /// The training objective itself.
    pub objective: f64,
    /// Mean squared velocity error (what `select_on: velocity_mse` reads).
    pub velocity_mse: f64,
    /// IVL, for the per-sample models.
    pub ivl: Option<f64>,
    /// CNL (shifted, ≥ 0), for the models with an uncertainty head.
    pub cnl: Option<f64>,
}

impl Terms {
    /// `self` × `weight` added to `sum` (for averages over batches of different sizes).
    pub fn accumulate(&self, sum: &mut Terms, weight: f64) {
        sum.objective += self.objective * weight;
        sum.velocity_mse += self.velocity_mse * weight;
        let add = |total: &mut Option<f64>, value: Option<f64>| {
            if let Some(v) = value {
                *total = Some(total.unwrap_or(0.0) + v * weight);
            }
        };
        add(&mut sum.ivl, self.ivl);
        add(&mut sum.cnl, self.cnl);
    }

    /// Every term divided by `total` (the end of an average).
    pub fn divided(self, total: f64) -> Terms {
        let total = total.max(f64::MIN_POSITIVE);
        Terms {
            objective: self.objective / total,
            velocity_mse: self.velocity_mse / total,
            ivl: self.ivl.map(|v| v / total),
            cnl: self.cnl.map(|v| v / total),
        }
    }
}

fn scalar(tensor: Tensor<1>) -> f64 {
    tensor.into_scalar::<f32>() as f64
}

impl Objective {
    pub fn for_run(spec: &RunSpec) -> Objective {
        Objective {
            kind: spec.loss,
            global_pos_history: global_pos_history(spec),
            select_on: spec.train.select_on,
        }
    }

    /// The loss of a batch. `warming_up`: the uncertainty losses train the mean alone (CNL as
    /// MSE, IVL+CNL as IVL) during `train.nll_warmup_epochs`, as TLIO does.
    pub fn loss(&self, prediction: Prediction, target: Tensor<3>, warming_up: bool) -> Tensor<1> {
        let uncertainty = || {
            prediction.log_sigma.clone().expect(
                "plan-time validation pairs uncertainty losses with models that have the head",
            )
        };
        match (self.kind, warming_up) {
            (LossKind::Mse, _) | (LossKind::Cnl, true) => mse(prediction.velocity, target),
            (LossKind::Ivl, _) | (LossKind::IvlCnl, true) => ivl(prediction.velocity, target),
            (LossKind::GlobalPos, _) => {
                global_pos(prediction.velocity, target, self.global_pos_history)
            }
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

    /// Every logged term of a batch (no gradients needed: validation).
    pub fn terms(&self, prediction: Prediction, target: Tensor<3>, warming_up: bool) -> Terms {
        let per_sample = target.dims()[2] > 1;
        let velocity_mse = scalar(mse(prediction.velocity.clone(), target.clone()));
        let ivl_value =
            per_sample.then(|| scalar(ivl(prediction.velocity.clone(), target.clone())));
        let cnl_value = prediction
            .log_sigma
            .clone()
            .map(|log_sigma| scalar(cnl(prediction.velocity.clone(), log_sigma, target.clone())));
        let objective = scalar(self.loss(prediction, target, warming_up));
        Terms {
            objective,
            velocity_mse,
            ivl: ivl_value,
            cnl: cnl_value,
        }
    }

    /// The value early stopping, the plateau schedule and the best epoch read.
    pub fn selection(&self, terms: &Terms) -> f64 {
        match self.select_on {
            SelectOn::Objective => terms.objective,
            SelectOn::VelocityMse => terms.velocity_mse,
            // Plan-time validation refuses `ivl` for per-window models.
            SelectOn::Ivl => terms.ivl.unwrap_or(terms.velocity_mse),
        }
    }
}

/// The learned loss weights [s_v, s_c] in effect (squashed as [`ivl_cnl`] reads them), where the
/// network has them.
pub fn effective_log_variances(log_variances: Tensor<1>) -> [f64; 2] {
    let values = squashed_log_variances(log_variances)
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap_or_default();
    [
        values.first().copied().unwrap_or(0.0) as f64,
        values.get(1).copied().unwrap_or(0.0) as f64,
    ]
}
