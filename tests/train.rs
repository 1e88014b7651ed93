//! Models, early stopping and the training loop.

use burn::tensor::{Device, Tensor, TensorData};
use ctin_exp::model::{Network, Noise};
use ctin_exp::spec::{Grid, ModelKind, ModelSpec, SizePreset};
use ctin_exp::train::trainer::{init_network, trainable_params};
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

fn forward_shape(kind: ModelKind, window: usize) -> [usize; 3] {
    let device = Device::flex();
    let spec = ModelSpec {
        name: kind,
        preset: SizePreset::Tiny,
        dropout: None,
    };
    let network = Network::init(&spec, window, 0, &device);
    let input = Tensor::<3>::from_data(
        TensorData::new(vec![0.1f32; 3 * 6 * window], [3, 6, window]),
        &device,
    );
    network.forward(input, &mut Noise::Eval).dims()
}

#[test]
fn output_shapes() {
    assert_eq!(forward_shape(ModelKind::RResnet, 200), [3, 2, 1]);
    assert_eq!(forward_shape(ModelKind::RResnet, 64), [3, 2, 1]);
    assert_eq!(forward_shape(ModelKind::RTcn, 200), [3, 2, 200]);
}

#[test]
fn resnet_output_length_matches_ronin() {
    let config = ctin_exp::model::resnet1d::ResNet1dConfig::preset(SizePreset::Paper, 200, None);
    assert_eq!(config.output_length(), 200 / 32 + 1);
    let tcn = ctin_exp::model::tcn::TcnConfig::preset(SizePreset::Paper, None);
    assert!(tcn.receptive_field() >= 200);
}

#[test]
fn initial_weights_depend_on_the_seed_only() {
    let grid = Grid::parse(
        Path::new("g.yaml"),
        "name: g\nbase: { model: { preset: tiny } }\n".into(),
    )
    .unwrap();
    let spec = grid.resolve(&[], 3).unwrap();
    let device = Device::flex().autodiff();
    let a = init_network(&spec, &device);
    let b = init_network(&spec, &device);
    let input =
        Tensor::<3>::from_data(TensorData::new(vec![0.3f32; 6 * 200], [1, 6, 200]), &device);
    let ya = a
        .forward(input.clone(), &mut Noise::Eval)
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    let yb = b
        .forward(input, &mut Noise::Eval)
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    assert_eq!(ya, yb);
    assert!(trainable_params(&a) > 1000);
}

/// Trains one tiny run in a fresh results directory and returns its record and history.
fn train_tiny(model: &str) -> (ctin_exp::store::RunRecord, Vec<serde_json::Value>) {
    use ctin_exp::sched::{Executor, RunContext};
    let text = crate::common::TINY_GRID.replace(
        "model.name: [r_resnet, r_tcn]",
        &format!("model.name: [{model}]"),
    );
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
    };
    let record = ctin_exp::train::TrainExecutor::default().execute(run, &context);
    let history = std::fs::read_to_string(store.history_path(&run.id))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (record, history)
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
