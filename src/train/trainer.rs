//! The hand-written training loop: Adam, the run's loss and learning-rate schedule, early
//! stopping on the validation loss, checkpoints every N epochs and when asked to stop, resume
//! from the newest usable checkpoint, divergence and wall-time budget as results; the best
//! epoch's weights evaluated on the test splits and kept as `model.bpk`.

use super::checkpoint::{self, Checkpoint, Progress};
use super::evaluate::evaluate_sequence;
use super::losses::{Objective, Terms, effective_log_variances};
use super::schedule::LrSchedule;
use super::{EarlyStopping, StopDecision};
use crate::data::cache::DatasetCache;
use crate::data::split::{SplitRule, split_by_lists, split_by_oxiod_lists, split_by_subject};
use crate::data::summary::DatasetSummary;
use crate::data::windows::{self, Augmentation, CHANNELS, PreparedSequence, TargetKind, WindowRef};
use crate::data::{DatasetSplits, Sequence};
use crate::fsio::atomic::write_atomic;
use crate::model::{Network, Noise, NotANetwork, target_kind};
use crate::plan::PlannedRun;
use crate::sched::executor::{Outcome, failed_record};
use crate::sched::{Executor, RunContext, RunEvent};
use crate::spec::RunSpec;
use crate::store::{RunRecord, RunStatus, SequenceTrajectory, TrajectoryFile};
use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device, Tensor, TensorData};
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

    fn execute(&self, run: &PlannedRun, context: &RunContext) -> Outcome {
        let started = Instant::now();
        match train_and_evaluate(run, context, &self.cache, started) {
            Ok(outcome) => outcome,
            Err(message) => Outcome::ended(failed_record(
                run,
                self.name(),
                RunStatus::Failed,
                message,
                started.elapsed().as_secs_f64(),
            )),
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

/// Builds the network for a spec with deterministic initial weights; a baseline has none.
pub fn init_network(spec: &RunSpec, device: &Device) -> Result<Network, NotANetwork> {
    Network::init(&spec.model, spec.preprocess.window, spec.seed, device)
}

/// The dataset of a run, split and rotated into the navigation frame.
pub struct PreparedData {
    pub train: Vec<PreparedSequence>,
    pub val: Vec<PreparedSequence>,
    pub test: Vec<PreparedSequence>,
    /// What the splits held (Table 1 of the report).
    pub summary: DatasetSummary,
}

/// The run's dataset (through the cache), split into train / val / test.
pub fn split_data(spec: &RunSpec, cache: &DatasetCache) -> Result<DatasetSplits, String> {
    let (dataset, _) = cache.load(&spec.dataset).map_err(|e| e.to_string())?;
    let sequences = dataset.sequences.clone();
    // The split is a property of the dataset, not of the run: every seed of every variant is
    // tested on the same sequences.
    match SplitRule::of(&spec.dataset) {
        SplitRule::Lists { folder, partial } => {
            split_by_lists(sequences, std::path::Path::new(folder), partial)
        }
        SplitRule::OxiodLists { root } => split_by_oxiod_lists(
            sequences,
            std::path::Path::new(root),
            &dataset.seen_subjects,
            spec.dataset.seed,
        ),
        SplitRule::BySubject => {
            split_by_subject(sequences, &dataset.seen_subjects, spec.dataset.seed)
        }
    }
}

pub fn prepare_data(spec: &RunSpec, cache: &DatasetCache) -> Result<PreparedData, String> {
    prepare_splits(spec, split_data(spec, cache)?)
}

/// The splits as the network reads them (checked to hold a window each, rotated, normalised).
pub fn prepare_splits(spec: &RunSpec, splits: DatasetSplits) -> Result<PreparedData, String> {
    let summary = DatasetSummary::of_splits(spec, &splits);
    let DatasetSplits { train, val, test } = splits;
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
        summary,
    })
}

/// The run's Adam (PyTorch's betas; epsilon and weight decay from the spec).
pub fn adam(spec: &RunSpec) -> ModuleOptimizer {
    AdamConfig::new()
        .with_beta_1(0.9)
        .with_beta_2(0.999)
        .with_epsilon(spec.train.adam_epsilon as f32)
        .with_weight_decay(Some(WeightDecayConfig::new(spec.train.weight_decay as f32)))
        .init()
}

/// Moves a batch's buffers into tensors (no copy on the training hot path).
pub fn batch_tensors(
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

/// Every term averaged over the validation windows: fixed, unshifted, unrotated windows
/// (comparable across epochs).
fn validation_terms(
    network: &Network,
    spec: &RunSpec,
    objective: &Objective,
    val: &[PreparedSequence],
    refs: &[WindowRef],
    device: &Device,
    warming_up: bool,
) -> Terms {
    let kind = network.target_kind();
    let mut sum = Terms::default();
    for chunk in refs.chunks(spec.train.batch_size.max(1)) {
        let batch = windows::make_batch(val, chunk, spec.preprocess.window, kind, None);
        let (input, target) = batch_tensors(batch, kind, device);
        let prediction = network.predict(input, &mut Noise::Eval);
        objective
            .terms(prediction, target, warming_up)
            .accumulate(&mut sum, chunk.len() as f64);
    }
    sum.divided(refs.len().max(1) as f64)
}

/// One epoch's line of `history.jsonl`: `val_loss` is the selection criterion
/// (`train.select_on`), beside every term and the learned loss weights where the run has them.
fn history_line(
    epoch: usize,
    train_loss: f64,
    val: &Terms,
    selection: f64,
    log_variances: Option<[f64; 2]>,
    lr: f64,
    timing: (f64, f64, usize),
) -> serde_json::Value {
    let (seconds, elapsed_s, windows) = timing;
    let mut line = serde_json::json!({
        "epoch": epoch, "train_loss": train_loss, "val_loss": selection,
        "val_objective": val.objective, "val_velocity_mse": val.velocity_mse, "lr": lr,
        "seconds": seconds, "elapsed_s": elapsed_s,
        "windows_per_s": windows as f64 / seconds,
    });
    let fields = line.as_object_mut().expect("a JSON object");
    if let Some(ivl) = val.ivl {
        fields.insert("val_ivl".into(), ivl.into());
    }
    if let Some(cnl) = val.cnl {
        fields.insert("val_cnl".into(), cnl.into());
    }
    if let Some([s_v, s_c]) = log_variances {
        fields.insert("s_v".into(), s_v.into());
        fields.insert("s_c".into(), s_c.into());
    }
    line
}

/// A generator for one purpose of one run, independent of every other stream. Streams are per
/// epoch and per batch, so a run resumed at any batch draws exactly what it would have drawn.
fn stream(seed: u64, purpose: &str) -> StdRng {
    let hash = blake3::hash(format!("{seed}:{purpose}").as_bytes());
    StdRng::from_seed(*hash.as_bytes())
}

/// Fault injection for tests: `CTIN_EXP_INJECT_NAN=EPOCH:BATCH` (1-based epoch, 0-based batch)
/// turns that training batch's inputs into NaN, as corrupt data would.
const INJECT_NAN_VARIABLE: &str = "CTIN_EXP_INJECT_NAN";

fn injected_nan_batch() -> Option<(usize, usize)> {
    let value = std::env::var(INJECT_NAN_VARIABLE).ok()?;
    let (epoch, batch) = value.split_once(':')?;
    Some((epoch.trim().parse().ok()?, batch.trim().parse().ok()?))
}

/// True if every gradient is finite (one reduction over all of them).
fn gradients_are_finite(gradients: &GradientsParams, network: &Network) -> bool {
    struct SumSquares<'a> {
        gradients: &'a GradientsParams,
        sums: Vec<Tensor<1>>,
    }
    impl ModuleVisitor for SumSquares<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if let Some(gradient) = self.gradients.get::<D>(param.id) {
                self.sums.push(gradient.powi_scalar(2).sum());
            }
        }
    }
    let mut visitor = SumSquares {
        gradients,
        sums: Vec::new(),
    };
    network.visit(&mut visitor);
    if visitor.sums.is_empty() {
        return true;
    }
    let total: f32 = Tensor::cat(visitor.sums, 0).sum().into_scalar();
    total.is_finite()
}

/// The network's weights as burnpack bytes (what checkpoints and `model.bpk` hold).
///
/// Through `valid()`: burn's running statistics (batch norm's mean and variance) keep their
/// latest update apart until something synchronises them, and a record reads the synchronised
/// value. A checkpoint written right after a training batch (a run stopped mid-epoch) would
/// otherwise lose that batch's update, and the resumed run would evaluate with other running
/// statistics than the uninterrupted one. `valid()` synchronises them (in place: the training
/// network shares them, and its next update synchronises them the same way).
pub fn network_bytes(network: &Network) -> Result<Vec<u8>, String> {
    let bytes = network
        .valid()
        .into_record()
        .into_bytes()
        .map_err(|e| format!("failed to serialise the weights: {e}"))?;
    Ok(bytes.to_vec())
}

/// `template` with the weights of `bytes` (burnpack), or why they do not fit it; never a panic
/// on corrupt bytes (the checkpoint fuzz target holds it to that).
///
/// It consumes the template: burn applies a record to the running statistics (batch norm's) in
/// place, and a module shares those with its clones, so loading into a clone of a network still
/// in use would change that network's statistics too. (Loading a checkpoint's best weights into
/// a clone of the template its training weights were loaded into gave the resumed run the best
/// epoch's running statistics.) Build one template per load.
pub fn load_network(template: Network, bytes: &[u8]) -> Result<Network, String> {
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes.to_vec()))
        .map_err(|e| format!("weights: {e}"))?;
    template
        .try_load_record(record)
        .map_err(|e| format!("weights do not fit the network: {e}"))
}

/// What a run carries from epoch to epoch, and what its checkpoints hold.
struct Training {
    network: Network,
    optimizer: ModuleOptimizer,
    stopper: EarlyStopping,
    schedule: LrSchedule,
    /// The best epoch's weights (on the plain device), its epoch and validation loss.
    best: Option<(Network, usize, f64)>,
    epochs_done: usize,
    /// Training wall time of earlier attempts (s).
    earlier_seconds: f64,
}

/// Where in an epoch a resumed run starts.
struct EpochStart {
    batch: usize,
    loss_sum: f64,
    windows: usize,
}

impl Training {
    fn checkpoint(
        &self,
        run: &PlannedRun,
        context: &RunContext,
        at: &EpochStart,
        train_seconds: f64,
    ) -> Result<(), String> {
        let best_weights = match &self.best {
            Some((network, ..)) => network_bytes(network)?,
            None => Vec::new(),
        };
        let optimizer = self
            .optimizer
            .into_bytes()
            .map_err(|e| format!("failed to serialise the optimizer: {e}"))?
            .to_vec();
        let checkpoint = Checkpoint {
            progress: Progress {
                run_id: run.id.0.clone(),
                epochs_done: self.epochs_done,
                batches_done: at.batch,
                partial_loss_sum: at.loss_sum,
                partial_windows: at.windows,
                stopper: self.stopper.clone(),
                schedule: self.schedule.clone(),
                best_epoch: self.best.as_ref().map(|b| b.1),
                best_val_loss: self.best.as_ref().map(|b| b.2),
                train_seconds,
                sections: [0; 3],
            },
            weights: network_bytes(&self.network)?,
            optimizer,
            best_weights,
        };
        checkpoint::save(context.store, &checkpoint).map_err(|e| e.to_string())
    }
}

/// Restores a run's newest usable checkpoint into `fresh` (a newly initialised run), or returns
/// `fresh` as it is. `template` builds a network like `fresh`'s for each set of weights a
/// checkpoint holds (see [`load_network`]). Notes on unusable checkpoints go to the run's events.
fn resume(
    run: &PlannedRun,
    context: &RunContext,
    fresh: Training,
    template: impl Fn() -> Network,
) -> Result<(Training, EpochStart), String> {
    let (restored, notes) = checkpoint::load_latest(context.store, &run.id, |c| {
        let network = load_network(template(), &c.weights)?;
        let optimizer = fresh
            .optimizer
            .clone()
            .from_bytes(Bytes::from_bytes_vec(c.optimizer.clone()))
            .map_err(|e| format!("optimizer: {e}"))?;
        let best = match (c.progress.best_epoch, c.progress.best_val_loss) {
            (Some(epoch), Some(loss)) if !c.best_weights.is_empty() => Some((
                load_network(template(), &c.best_weights)?.valid(),
                epoch,
                loss,
            )),
            _ => None,
        };
        Ok((c.progress, network, optimizer, best))
    });
    for note in notes {
        context.emit(RunEvent::Note {
            id: run.id.clone(),
            message: format!("checkpoint {note}"),
        });
    }
    let Some((progress, network, optimizer, best)) = restored else {
        context
            .store
            .reset_history(&run.id)
            .map_err(|e| e.to_string())?;
        let start = EpochStart {
            batch: 0,
            loss_sum: 0.0,
            windows: 0,
        };
        return Ok((fresh, start));
    };
    // The history holds what the checkpoint holds; epochs trained after it are trained again.
    context
        .store
        .truncate_history(&run.id, progress.epochs_done)
        .map_err(|e| e.to_string())?;
    context.emit(RunEvent::Note {
        id: run.id.clone(),
        message: format!(
            "resumed from its checkpoint after epoch {}, batch {}",
            progress.epochs_done, progress.batches_done
        ),
    });
    let start = EpochStart {
        batch: progress.batches_done,
        loss_sum: progress.partial_loss_sum,
        windows: progress.partial_windows,
    };
    Ok((
        Training {
            network,
            optimizer,
            stopper: progress.stopper,
            schedule: progress.schedule,
            best,
            epochs_done: progress.epochs_done,
            earlier_seconds: progress.train_seconds,
        },
        start,
    ))
}

fn train_and_evaluate(
    run: &PlannedRun,
    context: &RunContext,
    cache: &DatasetCache,
    started: Instant,
) -> Result<Outcome, String> {
    let spec = &run.spec;
    let Some(architecture) = crate::model::registry::architecture(spec.model.name) else {
        let splits = split_data(spec, cache)?;
        let summary = DatasetSummary::of_splits(spec, &splits);
        let baseline = crate::baselines::registry::baseline(spec.model.name).ok_or_else(|| {
            format!(
                "{} is in neither model::registry nor baselines::registry",
                spec.model.name.name()
            )
        })?;
        let outcome = crate::baselines::run(baseline, spec, &splits)?;
        write_trajectories(run, context, outcome.trajectories)?;
        let null_models = if spec.model.name.is_learned() {
            crate::baselines::null::beside(spec, &splits)
        } else {
            Vec::new()
        };
        return Ok(Outcome::ended(RunRecord {
            train_seconds: outcome.fit_seconds,
            sequences: outcome.sequences,
            null_models,
            dataset: Some(summary),
            ..RunRecord::for_run(run, "local", RunStatus::Completed)
        }));
    };
    let splits = split_data(spec, cache)?;
    let null_models = crate::baselines::null::beside(spec, &splits);
    let data = prepare_splits(spec, splits)?;
    let window = spec.preprocess.window;
    let plain = Device::flex();
    let device = plain.clone().autodiff();
    let kind = target_kind(spec.model.name);
    let val_refs = windows::strided_windows(&data.val, window, spec.preprocess.train_step);
    if val_refs.is_empty()
        || windows::strided_windows(&data.train, window, spec.preprocess.train_step).is_empty()
    {
        return Err(format!(
            "the train or validation split has no window of {window} samples"
        ));
    }

    let template = || architecture.init(&spec.model, window, spec.seed, &device);
    let network = template();
    let params = trainable_params(&network);
    let fresh = Training {
        network,
        optimizer: adam(spec),
        stopper: EarlyStopping::new(spec.train.patience, spec.train.min_delta)
            .with_min_epochs(spec.train.min_epochs),
        schedule: LrSchedule::new(&spec.train),
        best: None,
        epochs_done: 0,
        earlier_seconds: 0.0,
    };
    let (mut state, mut start) = resume(run, context, fresh, template)?;
    let attempt_started = Instant::now();
    let train_seconds =
        |state: &Training| state.earlier_seconds + attempt_started.elapsed().as_secs_f64();
    // Only the likelihood losses warm up; for the others the setting changes nothing.
    let warmup = if spec.loss.has_likelihood() {
        spec.train.nll_warmup_epochs
    } else {
        0
    };
    let objective = Objective::for_run(spec);
    let inject_nan = injected_nan_batch();
    let mut timed_out = false;
    'epochs: for epoch in (state.epochs_done + 1)..=spec.train.epochs {
        let epoch_started = Instant::now();
        let warming_up = epoch <= warmup;
        if epoch == warmup + 1 && epoch > 1 && start.batch == 0 {
            // The likelihood switches on. Early stopping, the plateau schedule and the best
            // epoch start afresh: the warm-up's weights have an untrained uncertainty head, so
            // the evaluated model is always one trained with the whole objective (and with
            // `select_on: objective` the criterion changes meaning here too).
            state.stopper = EarlyStopping::new(spec.train.patience, spec.train.min_delta)
                .with_min_epochs(spec.train.min_epochs);
            state.schedule = LrSchedule::new(&spec.train);
            state.best = None;
        }
        let lr = state.schedule.lr(epoch);
        let refs = windows::epoch_windows(
            &data.train,
            &spec.preprocess,
            spec.train.max_windows_per_epoch,
            &mut stream(spec.seed, &format!("order {epoch}")),
        );
        let (mut sum, mut seen) = (start.loss_sum, start.windows);
        for (index, chunk) in refs
            .chunks(spec.train.batch_size)
            .enumerate()
            .skip(start.batch)
        {
            if context.stop.requested().is_some() {
                let at = EpochStart {
                    batch: index,
                    loss_sum: sum,
                    windows: seen,
                };
                state.checkpoint(run, context, &at, train_seconds(&state))?;
                return Ok(Outcome::Interrupted);
            }
            if spec
                .train
                .max_wall_s
                .is_some_and(|budget| train_seconds(&state) >= budget)
            {
                timed_out = true;
                break 'epochs;
            }
            if chunk.len() < 2 && seen > 0 {
                continue; // batch norm cannot normalise a batch of one
            }
            let mut augment_rng = stream(spec.seed, &format!("augment {epoch} {index}"));
            let augment: Vec<Augmentation> = chunk
                .iter()
                .map(|_| Augmentation::draw(&spec.preprocess, &mut augment_rng))
                .collect();
            let mut batch = windows::make_batch(&data.train, chunk, window, kind, Some(&augment));
            if inject_nan == Some((epoch, index)) {
                batch.inputs.iter_mut().for_each(|x| *x = f32::NAN);
            }
            let (input, target) = batch_tensors(batch, kind, &device);
            let mut noise_rng = stream(spec.seed, &format!("dropout {epoch} {index}"));
            let prediction = state
                .network
                .predict(input, &mut Noise::Train(&mut noise_rng));
            let batch_loss = objective.loss(prediction, target, warming_up);
            let value: f32 = batch_loss.clone().into_scalar();
            if !value.is_finite() {
                let message = format!(
                    "training loss became {value} at epoch {epoch}, batch {}",
                    index + 1
                );
                return Ok(Outcome::ended(diverged(
                    run, params, epoch, started, message,
                )));
            }
            let gradients = GradientsParams::from_grads(batch_loss.backward(), &state.network);
            if !gradients_are_finite(&gradients, &state.network) {
                let message = format!(
                    "a gradient became non-finite at epoch {epoch}, batch {} (loss {value})",
                    index + 1
                );
                return Ok(Outcome::ended(diverged(
                    run, params, epoch, started, message,
                )));
            }
            state.network = state.optimizer.step(lr, state.network, gradients);
            sum += value as f64 * chunk.len() as f64;
            seen += chunk.len();
        }
        start = EpochStart {
            batch: 0,
            loss_sum: 0.0,
            windows: 0,
        };
        state.epochs_done = epoch;
        let train_loss = sum / seen.max(1) as f64;
        let evaluation_network = state.network.valid();
        let val_terms = validation_terms(
            &evaluation_network,
            spec,
            &objective,
            &data.val,
            &val_refs,
            &plain,
            warming_up,
        );
        let val_loss = objective.selection(&val_terms);
        if !val_loss.is_finite() || !val_terms.objective.is_finite() {
            let message = format!(
                "validation loss became {} ({} {val_loss}) at epoch {epoch}",
                val_terms.objective,
                spec.train.select_on.name()
            );
            return Ok(Outcome::ended(diverged(
                run, params, epoch, started, message,
            )));
        }
        let seconds = epoch_started.elapsed().as_secs_f64();
        let log_variances = match spec.loss {
            crate::spec::LossKind::IvlCnl => evaluation_network
                .loss_log_variances()
                .map(effective_log_variances),
            _ => None,
        };
        let line = history_line(
            epoch,
            train_loss,
            &val_terms,
            val_loss,
            log_variances,
            lr,
            (seconds, train_seconds(&state), seen),
        );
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
        state.schedule.after_epoch(val_loss);
        let decision = state.stopper.update(val_loss);
        if decision == StopDecision::Improved {
            // `valid()` copies: a plain clone would share batch-norm running statistics with
            // the network that keeps training, so the "best" weights would drift.
            state.best = Some((state.network.valid(), epoch, val_loss));
        }
        if decision == StopDecision::Stop {
            break;
        }
        let every = spec.train.checkpoint_every;
        if every > 0 && epoch % every == 0 && epoch < spec.train.epochs {
            state.checkpoint(run, context, &start, train_seconds(&state))?;
        }
    }
    let train_seconds = train_seconds(&state);
    let (status, message) = match (timed_out, spec.train.max_wall_s) {
        (true, Some(budget)) => (
            RunStatus::TimedOut,
            Some(format!(
                "the wall-time budget of {budget} s ran out after {} epoch(s)",
                state.epochs_done
            )),
        ),
        _ => (RunStatus::Completed, None),
    };
    let Some((evaluation, best_epoch, best_val_loss)) = state.best else {
        // Only a budget that ran out before the first epoch ended leaves nothing to evaluate.
        return Ok(Outcome::ended(RunRecord {
            message: Some(format!(
                "{}; no epoch finished, so nothing was evaluated",
                message.unwrap_or_default()
            )),
            epochs: state.epochs_done,
            trainable_params: Some(params),
            train_seconds,
            dataset: Some(data.summary.clone()),
            ..RunRecord::for_run(run, "local", status)
        }));
    };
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
    let weights = network_bytes(&evaluation)?;
    write_atomic(&context.store.model_path(&run.id), &weights).map_err(|e| e.to_string())?;
    Ok(Outcome::ended(RunRecord {
        message,
        epochs: state.epochs_done,
        best_epoch: Some(best_epoch),
        best_val_loss: Some(best_val_loss),
        trainable_params: Some(params),
        train_seconds,
        sequences,
        null_models,
        dataset: Some(data.summary.clone()),
        ..RunRecord::for_run(run, "local", status)
    }))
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
