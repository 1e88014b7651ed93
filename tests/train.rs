//! Early stopping, the plateau schedule and the training loop: every network trains and lowers
//! its validation loss, deterministically.

use ctin_exp::spec::Grid;
use ctin_exp::train::{EarlyStopping, StopDecision};
use std::path::Path;

#[test]
fn early_stopping_table() {
    use StopDecision::{Continue as C, Improved as I, Stop as S};
    // (patience, min_delta, losses, expected decisions)
    let cases: &[(usize, f64, &[f64], &[StopDecision])] = &[
        (2, 0.0, &[1.0, 0.9, 0.95, 0.96], &[I, I, C, S]),
        (2, 0.0, &[1.0, 1.1, 0.9, 1.0, 0.95], &[I, C, I, C, S]),
        (1, 0.0, &[1.0, 1.0], &[I, S]),
        (3, 0.1, &[1.0, 0.95, 0.92, 0.91], &[I, C, C, S]),
        (3, 0.1, &[1.0, 0.95, 0.92, 0.85], &[I, C, C, I]),
        (3, 0.1, &[1.0, 0.95, 0.85, 0.8], &[I, C, I, C]),
        (2, 0.0, &[f64::INFINITY], &[C]),
    ];
    for (patience, min_delta, losses, expected) in cases {
        let mut stopper = EarlyStopping::new(*patience, *min_delta);
        let decisions: Vec<StopDecision> = losses.iter().map(|&l| stopper.update(l)).collect();
        assert_eq!(
            &decisions, expected,
            "patience {patience}, min_delta {min_delta}, losses {losses:?}"
        );
    }
}

/// Trains one tiny run in a fresh results directory and returns its record and history.
fn train_tiny(model: &str) -> (ctin_exp::store::RunRecord, Vec<serde_json::Value>) {
    train_tiny_with(model, &[])
}

/// [`train_tiny`] with text replacements in the tiny grid (`(from, to)` pairs).
pub(crate) fn train_tiny_with(
    model: &str,
    edits: &[(&str, &str)],
) -> (ctin_exp::store::RunRecord, Vec<serde_json::Value>) {
    use ctin_exp::sched::{Executor, RunContext};
    let mut text = crate::common::TINY_GRID.replace(
        "model.name: [r_resnet, r_tcn]",
        &format!("model.name: [{model}]"),
    );
    for (from, to) in edits {
        assert!(text.contains(from), "the tiny grid has no {from:?}");
        text = text.replace(from, to);
    }
    let grid = Grid::parse(Path::new("tiny.yaml"), text).unwrap();
    let plan = ctin_exp::plan::expand(&grid).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let store = ctin_exp::store::ResultsDir::new(dir.path());
    let run = &plan.runs[0];
    let _lock = store.begin_attempt(&run.id).unwrap().unwrap();
    let (sender, _receiver) = std::sync::mpsc::channel();
    let context = RunContext {
        store: &store,
        events: sender,
        stop: ctin_exp::sched::StopFlag::new(),
    };
    let record = ctin_exp::train::TrainExecutor::default()
        .execute(run, &context)
        .record()
        .expect("nothing asked the run to stop");
    let history = std::fs::read_to_string(store.history_path(&run.id))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (record, history)
}

/// Every model × loss pair a grid can name, except those tested on their own elsewhere in this
/// file (r_resnet, r_tcn mse; r_tcn ivl; r_lstm mse; ctin, ctin_conv mse; ctin ivl_cnl): a short
/// training completes and lowers the validation loss.
#[test]
fn every_model_and_loss_pair_trains_and_lowers_the_validation_loss() {
    // R-ResNet-Atts, per window, learns from the tiny grid's own windows and learning rate.
    let (record, history) = train_tiny("r_resnet_atts");
    assert_learned("r_resnet_atts with mse", &record, &history);
    // R-LSTM learns slowly at lr 5e-4 in a few epochs; 5e-3 shows it learning (as with mse).
    let (record, history) = train_tiny_with(
        "r_lstm",
        &[
            ("train: { ", "train: { lr: 0.005, "),
            ("base:\n", "base:\n  loss: ivl\n"),
        ],
    );
    assert_learned("r_lstm with ivl", &record, &history);
}

/// The CTIN half of [`every_model_and_loss_pair_trains_and_lowers_the_validation_loss`], a test
/// of its own so the two halves train side by side.
#[test]
fn every_ctin_and_loss_pair_trains_and_lowers_the_validation_loss() {
    // CTIN: short windows and few of them (a recurrent and attentive model is slow on 2 cores),
    // over 8 epochs: CTIN-Conv's validation loss, noisy at these widths, falls from the sixth.
    let fast = (
        "train: { epochs: 4, batch_size: 32, patience: 2 }",
        "train: { epochs: 8, batch_size: 32, patience: 8, lr: 0.001, max_windows_per_epoch: 384 }",
    );
    let short = ("preprocess: { ", "preprocess: { window: 64, ");
    for (model, loss) in [
        ("ctin", "ivl"),
        ("ctin", "cnl"),
        ("ctin_conv", "ivl"),
        ("ctin_conv", "cnl"),
        ("ctin_conv", "ivl_cnl"),
    ] {
        let loss_line = format!("base:\n  loss: {loss}\n");
        let (record, history) =
            train_tiny_with(model, &[fast, short, ("base:\n", loss_line.as_str())]);
        assert_eq!(record.spec.loss.name(), loss);
        assert_learned(&format!("{model} with {loss}"), &record, &history);
        // A loss that trains the covariance head has its σ judged on every test sequence.
        for sequence in &record.sequences {
            match (&sequence.calibration, loss.contains("cnl")) {
                (Some(c), true) => {
                    assert!(c.samples > 0 && c.nees.is_finite() && c.log_likelihood.is_finite());
                    for axis in c.within_sigma {
                        assert!(axis[0] <= axis[1] && axis[1] <= axis[2], "{c:?}");
                    }
                }
                (None, false) => {}
                (other, _) => panic!("{model} with {loss}: calibration {other:?}"),
            }
        }
    }
}

#[test]
fn r_lstm_trains_and_lowers_the_validation_loss() {
    // A recurrent net learns slowly at lr 5e-4 in a few epochs; 5e-3 shows it learning.
    let (record, history) = train_tiny_with("r_lstm", &[("train: { ", "train: { lr: 0.005, ")]);
    assert_learned("r_lstm", &record, &history);
}

/// The run completed and the validation value of its objective fell below its first epoch's
/// (the objective is what a short run learns first; `val_loss`, the selection criterion, is the
/// velocity MSE, which a likelihood loss may trade for its variance early on).
fn assert_learned(model: &str, record: &ctin_exp::store::RunRecord, history: &[serde_json::Value]) {
    assert_eq!(
        record.status,
        ctin_exp::store::RunStatus::Completed,
        "{model}: {:?}",
        record.message
    );
    let first = history[0]["val_objective"].as_f64().unwrap();
    let best = history
        .iter()
        .map(|h| h["val_objective"].as_f64().unwrap())
        .fold(f64::INFINITY, f64::min);
    let losses: Vec<(f64, f64)> = history
        .iter()
        .map(|h| {
            (
                h["train_loss"].as_f64().unwrap(),
                h["val_objective"].as_f64().unwrap(),
            )
        })
        .collect();
    assert!(
        best < first,
        "{model}: best {best} vs first {first}: {losses:?}"
    );
}

#[test]
fn ctin_and_ctin_conv_train_and_lower_the_validation_loss() {
    for model in ["ctin", "ctin_conv"] {
        // Short windows and few of them: a recurrent and attentive model is slow on 2 cores.
        let (record, history) = train_tiny_with(
            model,
            &[
                (
                    "train: { epochs: 4, batch_size: 32, patience: 2 }",
                    "train: { epochs: 8, batch_size: 32, patience: 8, lr: 0.001, max_windows_per_epoch: 384 }",
                ),
                ("preprocess: { ", "preprocess: { window: 64, "),
            ],
        );
        assert_learned(model, &record, &history);
    }
}

#[test]
fn training_lowers_the_validation_loss_and_is_deterministic() {
    for model in ["r_resnet", "r_tcn"] {
        let (a, history) = train_tiny(model);
        assert_eq!(
            a.status,
            ctin_exp::store::RunStatus::Completed,
            "{model}: {:?}",
            a.message
        );
        assert_eq!(history.len(), a.epochs);
        let first = history[0]["val_loss"].as_f64().unwrap();
        let best = a.best_val_loss.unwrap();
        assert!(best < first, "{model}: best {best} vs first {first}");
        let (b, _) = train_tiny(model);
        let ates_a: Vec<f64> = a.sequences.iter().map(|s| s.metrics.ate).collect();
        let ates_b: Vec<f64> = b.sequences.iter().map(|s| s.metrics.ate).collect();
        assert_eq!(
            ates_a, ates_b,
            "{model}: the same seed gives the same metrics"
        );
        assert_eq!(a.best_val_loss, b.best_val_loss);
        assert!(ates_a.iter().all(|x| x.is_finite() && *x > 0.0));
    }
}

/// The plateau schedule counts an epoch as better only if its loss falls below the best by the
/// threshold relative to |best|, for a negative loss too (an objective can be below zero).
#[test]
fn the_plateau_schedule_compares_negative_losses_the_right_way() {
    use ctin_exp::train::schedule::LrSchedule;
    let text =
        "name: g\nbase:\n  train: { lr_schedule: plateau, lr_patience: 1, lr_factor: 0.5 }\n";
    let spec = Grid::parse(Path::new("g.yaml"), text.into())
        .unwrap()
        .resolve(&[], 0)
        .unwrap();
    let mut schedule = LrSchedule::new(&spec.train);
    let lr = schedule.lr(1);
    // −2.0, then slightly worse twice: the learning rate halves after the patience runs out.
    for loss in [-2.0, -1.99995, -1.99995] {
        schedule.after_epoch(loss);
    }
    assert_eq!(
        schedule.lr(4),
        lr * 0.5,
        "a worse negative loss is no improvement"
    );
}
