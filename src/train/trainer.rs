//! The hand-written training loop: Adam, MSE, early stopping on the validation loss, the best
//! epoch's weights evaluated on the test splits.

use super::evaluate::evaluate_sequence;
use super::losses::loss;
use super::{EarlyStopping, StopDecision};
use crate::data::cache::DatasetCache;
use crate::data::split::{split_by_lists, split_by_subject};
use crate::data::windows::{self, Augmentation, CHANNELS, PreparedSequence, TargetKind, WindowRef};
use crate::data::{DatasetSplits, Sequence};
use crate::model::{Network, Noise, target_kind};
use crate::plan::PlannedRun;
use crate::sched::executor::failed_record;
use crate::sched::{Executor, RunContext, RunEvent};
use crate::spec::RunSpec;
use crate::store::{RunRecord, RunStatus, SequenceTrajectory, TrajectoryFile};
use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand::rngs::StdRng;
use std::time::Instant;

/// Trains for real, in this process. Runs share decoded datasets through `cache`.
#[derive(Debug, Default)]
pub struct TrainExecutor {
    pub cache: DatasetCache,
}

impl TrainExecutor {
    pub fn new(cache: DatasetCache) -> Self {
        TrainExecutor { cache }
    }
}

impl Executor for TrainExecutor {
    fn name(&self) -> &'static str {
        "local"
    }

    fn execute(&self, run: &PlannedRun, context: &RunContext) -> RunRecord {
        let started = Instant::now();
        match train_and_evaluate(run, context, &self.cache, started) {
            Ok(record) => record,
            Err(message) => failed_record(
                run,
                self.name(),
                RunStatus::Failed,
                message,
                started.elapsed().as_secs_f64(),
            ),
        }
    }
}

/// Counts parameters that receive gradients (batch-norm running statistics are not parameters).
/// `network` must live on an autodiff device: on a plain one nothing requires a gradient.
pub fn trainable_params(network: &Network) -> usize {
    struct Count(usize);
    impl ModuleVisitor for Count {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if param.val().is_require_grad() {
                self.0 += param.lazy_shape().num_elements();
            }
        }
    }
    let mut count = Count(0);
    network.visit(&mut count);
    count.0
}

/// Builds the network for a spec with deterministic initial weights.
pub fn init_network(spec: &RunSpec, device: &Device) -> Network {
    Network::init(&spec.model, spec.preprocess.window, spec.seed, device)
}

/// The dataset of a run, split and rotated into the navigation frame.
pub struct PreparedData {
    pub train: Vec<PreparedSequence>,
    pub val: Vec<PreparedSequence>,
    pub test: Vec<PreparedSequence>,
}

/// The run's dataset (through the cache), split into train / val / test.
pub fn split_data(spec: &RunSpec, cache: &DatasetCache) -> Result<DatasetSplits, String> {
    let (dataset, _) = cache.load(&spec.dataset).map_err(|e| e.to_string())?;
    let sequences = dataset.sequences.clone();
    // The split is a property of the dataset, not of the run: every seed of every variant is
    // tested on the same sequences.
    match &spec.dataset.split_lists {
        Some(folder) => split_by_lists(sequences, std::path::Path::new(folder)),
        None => split_by_subject(sequences, &dataset.seen_subjects, spec.dataset.seed),
    }
}

pub fn prepare_data(spec: &RunSpec, cache: &DatasetCache) -> Result<PreparedData, String> {
    let DatasetSplits { train, val, test } = split_data(spec, cache)?;
    let p = &spec.preprocess;
    // Every sequence must hold at least one window: evaluation covers a test sequence with
    // windows, and a shorter one would have no prediction at all.
    if let Some(short) = train
        .iter()
        .chain(&val)
        .chain(test.iter().map(|(_, s)| s))
        .find(|s| s.len() < p.window)
    {
        return Err(format!(
            "sequence {} has {} samples, fewer than preprocess.window ({}); drop it or use a smaller window",
            short.name,
            short.len(),
            p.window
        ));
    }
    let prepare = |s: &Sequence, source, group| {
        windows::prepare(s, source, p.device_max_error_deg, p.frame_rotation, group)
    };
    Ok(PreparedData {
        train: train
            .iter()
            .map(|s| prepare(s, p.orientation_train, None))
            .collect::<Result<_, _>>()?,
        val: val
            .iter()
            .map(|s| prepare(s, p.orientation_train, None))
            .collect::<Result<_, _>>()?,
        test: test
            .iter()
            .map(|(g, s)| prepare(s, p.orientation_test, Some(*g)))
            .collect::<Result<_, _>>()?,
    })
}

/// Moves a batch's buffers into tensors (no copy on the training hot path).
fn batch_tensors(
    batch: windows::Batch,
    kind: TargetKind,
    device: &Device,
) -> (Tensor<3>, Tensor<3>) {
    let input = Tensor::<3>::from_data(
        TensorData::new(batch.inputs, [batch.size, CHANNELS, batch.window]),
        device,
    );
    let t = match kind {
        TargetKind::Window => 1,
        TargetKind::PerSample => batch.window,
    };
    let target = Tensor::<3>::from_data(TensorData::new(batch.targets, [batch.size, 2, t]), device);
    (input, target)
}

/// The training loss of a batch (mean over batch, time and both axes).
/// Mean validation loss over fixed, unshifted, unrotated windows (comparable across epochs).
fn validation_loss(
    network: &Network,
    spec: &RunSpec,
    val: &[PreparedSequence],
    refs: &[WindowRef],
    device: &Device,
    warming_up: bool,
) -> f64 {
    let kind = network.target_kind();
    let mut sum = 0.0;
    for chunk in refs.chunks(spec.train.batch_size.max(1)) {
        let batch = windows::make_batch(val, chunk, spec.preprocess.window, kind, None);
        let (input, target) = batch_tensors(batch, kind, device);
        let prediction = network.predict(input, &mut Noise::Eval);
        let value: f32 = loss(spec.loss, prediction, target, warming_up).into_scalar();
        sum += value as f64 * chunk.len() as f64;
    }
    sum / refs.len().max(1) as f64
}

/// A generator for one purpose of one run, independent of every other stream.
fn stream(seed: u64, purpose: &str) -> StdRng {
    let hash = blake3::hash(format!("{seed}:{purpose}").as_bytes());
    StdRng::from_seed(*hash.as_bytes())
}

fn train_and_evaluate(
    run: &PlannedRun,
    context: &RunContext,
    cache: &DatasetCache,
    started: Instant,
) -> Result<RunRecord, String> {
    let spec = &run.spec;
    if !spec.model.name.is_network() {
        let splits = split_data(spec, cache)?;
        let outcome = crate::baselines::run(spec, &splits)?;
        write_trajectories(run, context, outcome.trajectories)?;
        return Ok(RunRecord {
            train_seconds: outcome.fit_seconds,
            sequences: outcome.sequences,
            ..RunRecord::for_run(run, "local", RunStatus::Completed)
        });
    }
    let data = prepare_data(spec, cache)?;
    let window = spec.preprocess.window;
    let plain = Device::flex();
    let device = plain.clone().autodiff();
    let kind = target_kind(spec.model.name);

    let mut network = init_network(spec, &device);
    let params = trainable_params(&network);
    let mut optimizer = AdamConfig::new()
        .with_beta_1(0.9)
        .with_beta_2(0.999)
        .with_epsilon(spec.train.adam_epsilon as f32)
        .with_weight_decay(Some(WeightDecayConfig::new(spec.train.weight_decay as f32)))
        .init();
    let mut order_rng = stream(spec.seed, "data order");
    let mut noise_rng = stream(spec.seed, "dropout");
    let val_refs = windows::strided_windows(&data.val, window, spec.preprocess.train_step);
    if val_refs.is_empty()
        || windows::strided_windows(&data.train, window, spec.preprocess.train_step).is_empty()
    {
        return Err(format!(
            "the train or validation split has no window of {window} samples"
        ));
    }

    let mut stopper = EarlyStopping::new(spec.train.patience, spec.train.min_delta);
    let mut best: Option<(Network, usize, f64)> = None;
    let mut epochs = 0;
    for epoch in 1..=spec.train.epochs {
        let epoch_started = Instant::now();
        // Only the likelihood losses warm up; for the others the setting changes nothing.
        let warmup = if spec.loss.has_likelihood() {
            spec.train.nll_warmup_epochs
        } else {
            0
        };
        let warming_up = epoch <= warmup;
        if epoch == warmup + 1 && epoch > 1 {
            // The likelihood switches on: its losses are not comparable with the warm-up's.
            stopper = EarlyStopping::new(spec.train.patience, spec.train.min_delta);
            best = None;
        }
        let refs = windows::epoch_windows(
            &data.train,
            &spec.preprocess,
            spec.train.max_windows_per_epoch,
            &mut order_rng,
        );
        let mut sum = 0.0;
        let mut seen = 0usize;
        for (index, chunk) in refs.chunks(spec.train.batch_size).enumerate() {
            if chunk.len() < 2 && seen > 0 {
                continue; // batch norm cannot normalise a batch of one
            }
            let augment: Vec<Augmentation> = chunk
                .iter()
                .map(|_| Augmentation::draw(&spec.preprocess, &mut order_rng))
                .collect();
            let batch = windows::make_batch(&data.train, chunk, window, kind, Some(&augment));
            let (input, target) = batch_tensors(batch, kind, &device);
            let prediction = network.predict(input, &mut Noise::Train(&mut noise_rng));
            let batch_loss = loss(spec.loss, prediction, target, warming_up);
            let value: f32 = batch_loss.clone().into_scalar();
            if !value.is_finite() {
                return Ok(diverged(
                    run,
                    params,
                    epoch,
                    started,
                    format!(
                        "training loss became {value} at epoch {epoch}, batch {}",
                        index + 1
                    ),
                ));
            }
            let gradients = GradientsParams::from_grads(batch_loss.backward(), &network);
            network = optimizer.step(spec.train.lr, network, gradients);
            sum += value as f64 * chunk.len() as f64;
            seen += chunk.len();
        }
        epochs = epoch;
        let train_loss = sum / seen.max(1) as f64;
        let val_loss = validation_loss(
            &network.valid(),
            spec,
            &data.val,
            &val_refs,
            &plain,
            warming_up,
        );
        if !val_loss.is_finite() {
            return Ok(diverged(
                run,
                params,
                epoch,
                started,
                format!("validation loss became {val_loss} at epoch {epoch}"),
            ));
        }
        let seconds = epoch_started.elapsed().as_secs_f64();
        let line = serde_json::json!({
            "epoch": epoch, "train_loss": train_loss, "val_loss": val_loss, "lr": spec.train.lr,
            "seconds": seconds, "windows_per_s": seen as f64 / seconds,
        });
        context
            .store
            .append_history(&run.id, &line)
            .map_err(|e| e.to_string())?;
        context.emit(RunEvent::Epoch {
            id: run.id.clone(),
            epoch,
            train_loss,
            val_loss,
            seconds,
        });
        match stopper.update(val_loss) {
            // `valid()` copies: a plain clone would share batch-norm running statistics with the
            // network that keeps training, so the "best" weights would drift.
            StopDecision::Improved => best = Some((network.valid(), epoch, val_loss)),
            StopDecision::Continue => {}
            StopDecision::Stop => break,
        }
    }
    let train_seconds = started.elapsed().as_secs_f64();
    let (evaluation, best_epoch, best_val_loss) =
        best.expect("the first epoch always improves on +inf");
    let metrics = spec.eval.metrics();
    let (sequences, trajectories): (Vec<_>, Vec<_>) = data
        .test
        .iter()
        .map(|s| {
            evaluate_sequence(
                &evaluation,
                s,
                window,
                spec.preprocess.eval_step,
                &metrics,
                &plain,
            )
        })
        .unzip();
    write_trajectories(run, context, trajectories)?;
    Ok(RunRecord {
        epochs,
        best_epoch: Some(best_epoch),
        best_val_loss: Some(best_val_loss),
        trainable_params: Some(params),
        train_seconds,
        sequences,
        ..RunRecord::for_run(run, "local", RunStatus::Completed)
    })
}

/// Stores a run's evaluated trajectories before its result is committed.
fn write_trajectories(
    run: &PlannedRun,
    context: &RunContext,
    sequences: Vec<SequenceTrajectory>,
) -> Result<(), String> {
    context
        .store
        .write_trajectories(&run.id, &TrajectoryFile { sequences })
        .map_err(|e| e.to_string())
}

fn diverged(
    run: &PlannedRun,
    params: usize,
    epoch: usize,
    started: Instant,
    message: String,
) -> RunRecord {
    let mut record = failed_record(
        run,
        "local",
        RunStatus::Diverged,
        message,
        started.elapsed().as_secs_f64(),
    );
    record.epochs = epoch;
    record.trainable_params = Some(params);
    record
}
