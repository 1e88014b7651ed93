//! The losses against hand-computed values and gradients, and which models each may train.

use crate::train::train_tiny_with;
use burn::tensor::{Device, Tensor, TensorData};
use ctin_exp::spec::Grid;
use std::path::Path;

#[test]
fn losses_match_hand_computed_values() {
    use ctin_exp::train::losses::{ivl, mse};
    let device = Device::flex();
    // One window of 3 samples: the x error is 1, 2, 3, the y error 0.
    let prediction = Tensor::<3>::from_data(
        TensorData::new(vec![1.0f32, 2.0, 3.0, 0.0, 0.0, 0.0], [1, 2, 3]),
        &device,
    );
    let target = Tensor::<3>::zeros([1, 2, 3], &device);
    let value = |t: Tensor<1>| t.into_scalar::<f32>() as f64;
    // MSE: (1 + 4 + 9) / 6.
    assert!((value(mse(prediction.clone(), target.clone())) - 14.0 / 6.0).abs() < 1e-6);
    // IVL: positions (1/3)(1, 3, 6) = 1/3, 1, 2 → Σp² = 1/9 + 1 + 4; plus Σe² = 14; both over 6.
    let expected = (1.0 / 9.0 + 5.0) / 6.0 + 14.0 / 6.0;
    assert!((value(ivl(prediction, target)) - expected).abs() < 1e-6);
}

#[test]
fn ivl_gradient_matches_the_hand_derived_one() {
    use ctin_exp::train::losses::ivl;
    // d/dv̂_k of mean(p²) + mean(e²) with p_t = (1/T) Σ_{k≤t} e_k, over N = 2T elements:
    // (2/N) (e_k + (1/T) Σ_{t≥k} p_t).
    let device = Device::flex().autodiff();
    let errors = [1.0f32, 2.0, 3.0];
    let prediction = Tensor::<3>::from_data(
        TensorData::new(vec![1.0f32, 2.0, 3.0, 0.0, 0.0, 0.0], [1, 2, 3]),
        &device,
    )
    .require_grad();
    let target = Tensor::<3>::zeros([1, 2, 3], &device);
    let gradients = ivl(prediction.clone(), target).backward();
    let grad = prediction
        .grad(&gradients)
        .unwrap()
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    let p = [1.0 / 3.0, 1.0, 2.0];
    for k in 0..3 {
        let tail: f64 = p[k..].iter().sum();
        let expected = (2.0 / 6.0) * (errors[k] as f64 + tail / 3.0);
        assert!(
            (grad[k] as f64 - expected).abs() < 1e-5,
            "d/dv{k}: {} vs {expected}",
            grad[k]
        );
    }
    assert!(grad[3..].iter().all(|g| g.abs() < 1e-9));
}

#[test]
fn ivl_trains_a_per_sample_model_and_is_refused_for_a_per_window_one() {
    let (record, history) = train_tiny_with("r_tcn", &[("base:\n", "base:\n  loss: ivl\n")]);
    assert_eq!(
        record.status,
        ctin_exp::store::RunStatus::Completed,
        "{:?}",
        record.message
    );
    // Trains: its training loss falls under IVL. (Not its validation loss: at these sizes that
    // can rise from the first epoch for a given dropout draw, and early stopping is the answer.)
    let train_loss = |epoch: &serde_json::Value| epoch["train_loss"].as_f64().unwrap();
    let (first, last) = (train_loss(&history[0]), train_loss(history.last().unwrap()));
    assert!(history.len() >= 2 && last < first, "{history:?}");
    let text = crate::common::TINY_GRID.replace("base:\n", "base:\n  loss: ivl\n");
    let error = ctin_exp::plan::expand(&Grid::parse(Path::new("tiny.yaml"), text).unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("tiny.yaml:") && error.contains("`ivl` integrates one velocity per sample"),
        "{error}"
    );
}

#[test]
fn cnl_and_the_uncertainty_weighted_loss_match_hand_computed_values_and_gradients() {
    use ctin_exp::train::losses::{cnl, ivl, ivl_cnl};
    let device = Device::flex().autodiff();
    let prediction = Tensor::<3>::from_data(
        TensorData::new(vec![1.0f32, 2.0, 3.0, 0.0, 0.0, 0.0], [1, 2, 3]),
        &device,
    );
    let target = Tensor::<3>::zeros([1, 2, 3], &device);
    let value = |t: Tensor<1>| t.into_scalar::<f32>() as f64;
    // CNL is shifted by the head's floor, −ln σ_min = −ln 1e-3, so that it is never negative.
    let floor = -ctin_exp::model::ctin::MIN_LOG_SIGMA;
    // σ = 1: mean of ½e² = (0.5 + 2 + 4.5) / 6.
    let unit = Tensor::<3>::zeros([1, 2, 3], &device);
    let expected = 7.0 / 6.0 + floor;
    assert!((value(cnl(prediction.clone(), unit, target.clone())) - expected).abs() < 1e-5);
    // σ = 2: ½e²/4 + ln 2 per element.
    let two = Tensor::<3>::ones([1, 2, 3], &device) * std::f64::consts::LN_2;
    let expected = 1.75 / 6.0 + std::f64::consts::LN_2 + floor;
    assert!((value(cnl(prediction.clone(), two, target.clone())) - expected).abs() < 1e-5);

    // ½e^(−s_v) L_v + ½e^(−s_c) L_c + ½(s_v + s_c); d/ds = ½(1 − e^(−s) L).
    let s =
        Tensor::<1>::from_data(TensorData::new(vec![0.3f32, -0.2], [2]), &device).require_grad();
    let log_sigma = Tensor::<3>::zeros([1, 2, 3], &device);
    let l_v = value(ivl(prediction.clone(), target.clone()));
    let l_c = 7.0 / 6.0 + floor;
    let total = ivl_cnl(prediction, log_sigma, target, s.clone());
    // Each s is read squashed, 6·tanh(s/6).
    let (sv, sc) = (6.0 * (0.3f64 / 6.0).tanh(), 6.0 * (-0.2f64 / 6.0).tanh());
    let expected = 0.5 * (-sv).exp() * l_v + 0.5 * (-sc).exp() * l_c + 0.5 * (sv + sc);
    assert!((value(total.clone()) - expected).abs() < 1e-5);
    let gradients = total.backward();
    let grad = s
        .grad(&gradients)
        .unwrap()
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    // d/ds = ½(1 − e^(−s') L) · ds'/ds, with ds'/ds = 1 − tanh²(s/6).
    let chain = |s: f64| 1.0 - (s / 6.0).tanh().powi(2);
    let d_v = 0.5 * (1.0 - (-sv).exp() * l_v) * chain(0.3);
    let d_c = 0.5 * (1.0 - (-sc).exp() * l_c) * chain(-0.2);
    assert!((grad[0] as f64 - d_v).abs() < 1e-5, "{} vs {d_v}", grad[0]);
    assert!((grad[1] as f64 - d_c).abs() < 1e-5, "{} vs {d_c}", grad[1]);
}

#[test]
fn uncertainty_losses_train_ctin_after_a_warm_up_and_are_refused_without_the_head() {
    let (record, history) = train_tiny_with(
        "ctin",
        &[
            ("base:\n", "base:\n  loss: ivl_cnl\n"),
            (
                "train: { epochs: 4, batch_size: 32, patience: 2 }",
                "train: { epochs: 4, batch_size: 32, patience: 4, nll_warmup_epochs: 1, max_windows_per_epoch: 128 }",
            ),
            ("preprocess: { ", "preprocess: { window: 64, "),
        ],
    );
    assert_eq!(
        record.status,
        ctin_exp::store::RunStatus::Completed,
        "{:?}",
        record.message
    );
    assert_eq!(history.len(), 4);
    // The best epoch is one trained with the likelihood, never the warm-up.
    assert!(
        record.best_epoch.unwrap() >= 2,
        "best epoch {:?}",
        record.best_epoch
    );
    assert!(record.sequences.iter().all(|s| s.metrics.ate.is_finite()));

    let text = crate::common::TINY_GRID.replace("base:\n", "base:\n  loss: cnl\n");
    let error = ctin_exp::plan::expand(&Grid::parse(Path::new("tiny.yaml"), text).unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("`cnl` needs a predicted covariance") && error.contains("r_resnet"),
        "{error}"
    );
}

#[test]
fn the_nll_warm_up_changes_nothing_for_losses_without_a_likelihood() {
    // Patience 1 over up to 10 epochs: the run stops one epoch after its best.
    let schedule = (
        "train: { epochs: 4, batch_size: 32, patience: 2 }",
        "train: { epochs: 10, batch_size: 32, patience: 1 }",
    );
    let (plain, _) = train_tiny_with("r_resnet", &[schedule]);
    // A warm-up ending at the best epoch would, if it applied, restart early stopping right
    // after it: a later best epoch and a longer run.
    let best = plain.best_epoch.unwrap();
    assert!(plain.epochs > best, "the run stops after its best epoch");
    let warmed_schedule =
        format!("train: {{ epochs: 10, batch_size: 32, patience: 1, nll_warmup_epochs: {best} }}");
    let (warmed, _) = train_tiny_with("r_resnet", &[(schedule.0, &warmed_schedule)]);
    assert_eq!(
        (warmed.epochs, warmed.best_epoch, warmed.best_val_loss),
        (plain.epochs, plain.best_epoch, plain.best_val_loss)
    );
}
