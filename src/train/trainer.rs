//! The hand-written training loop: Adam, the run's loss and learning-rate schedule, early
//! stopping on the validation loss, checkpoints every N epochs and when asked to stop, resume
//! from the newest usable checkpoint, divergence and wall-time budget as results; the best
//! epoch's weights evaluated on the test splits and kept as `model.bpk`.
//!
//! A network's run is a [`Session`]: what stays fixed for the run (its data, devices, objective),
//! with one method per stage (an epoch's batches, the validation that ends it, the evaluation
//! that ends the run). What changes from epoch to epoch is `state::Training`.

use super::evaluate::evaluate_sequence;
use super::losses::{Objective, Terms, effective_log_variances};
use super::schedule::LrSchedule;
use super::state::{EpochStart, Training, resume};
use super::warm_start::Start;
use super::{EarlyStopping, StopDecision};
use crate::baselines::BaselineError;
use crate::data::cache::DatasetCache;
use crate::data::prepare::{PrepareError, PreparedData, evaluation_splits, prepare_splits};
use crate::data::summary::DatasetSummary;
use crate::data::windows::{self, Augmentation, CHANNELS, PreparedSequence, TargetKind, WindowRef};
use crate::fsio::atomic::write_atomic;
use crate::model::registry::Architecture;
use crate::model::{
    Network, Noise, WeightsError, load_network, network_bytes, target_kind, trainable_params,
};
use crate::plan::PlannedRun;
use crate::sched::executor::{Outcome, failed_record};
use crate::sched::{Executor, RunContext, RunEvent};
use crate::spec::{ModelKind, RunSpec};
use crate::store::{
    NullModelResult, RunRecord, RunStatus, SequenceTrajectory, StoreError, TrainingRecord,
    TrajectoryFile,
};
use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand::rngs::StdRng;
use std::time::Instant;

/// Why a run ended without a result of its own; it is committed as a failed run with this
/// message. (A diverged run or one out of time is a result, not an error.)
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Data(#[from] PrepareError),
    #[error(transparent)]
    Baseline(#[from] BaselineError),
    #[error(transparent)]
    Weights(#[from] WeightsError),
    #[error("failed to serialise the optimizer: {0}")]
    Optimizer(String),
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("{} is in neither model::registry nor baselines::registry", .0.name())]
    Unregistered(ModelKind),
    #[error("the train or validation split has no window of {0} samples")]
    NoWindow(usize),
    /// A warm start whose parent committed without weights (`train::warm_start`).
    #[error("{0}")]
    NoParentWeights(String),
}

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
        let outcome = match crate::model::registry::architecture(run.spec.model.name) {
            Some(architecture) => match &run.training {
                Some(training) => super::shared::execute(
                    run,
                    training,
                    context,
                    &self.cache,
                    architecture,
                    started,
                ),
                // A run of a plan written before trainings were shared: its own, as before.
                None => Session::new(run, context, &self.cache, architecture, started, None)
                    .and_then(Session::train_and_evaluate),
            },
            None => run_baseline(run, context, &self.cache),
        };
        match outcome {
            Ok(outcome) => outcome,
            Err(error) => Outcome::ended(failed_record(
                run,
                self.name(),
                RunStatus::Failed,
                error.to_string(),
                started.elapsed().as_secs_f64(),
            )),
        }
    }
}

/// A baseline's run: fitted to the splits, then tracking each test sequence.
fn run_baseline(
    run: &PlannedRun,
    context: &RunContext,
    cache: &DatasetCache,
) -> Result<Outcome, TrainError> {
    let spec = &run.spec;
    let splits = evaluation_splits(spec, cache)?;
    let summary = DatasetSummary::of_splits(spec, &splits);
    let baseline = crate::baselines::registry::baseline(spec.model.name)
        .ok_or(TrainError::Unregistered(spec.model.name))?;
    let outcome = crate::baselines::run(baseline, spec, &splits)?;
    write_trajectories(run, context, outcome.trajectories)?;
    let null_models = if spec.model.name.is_learned() {
        crate::baselines::null::beside(spec, &splits)
    } else {
        Vec::new()
    };
    Ok(Outcome::ended(RunRecord {
        train_seconds: outcome.fit_seconds,
        sequences: outcome.sequences,
        null_models,
        dataset: Some(summary),
        ..RunRecord::for_run(run, "local", RunStatus::Completed)
    }))
}

/// How an epoch's batches ended.
enum EpochEnd {
    /// Every batch trained: the sum of the batch losses (weighted by windows) and the windows.
    Trained { loss_sum: f64, windows: usize },
    /// A stop was asked for before this batch: checkpoint here and return.
    Interrupted(EpochStart),
    /// The wall-time budget ran out before this batch.
    OutOfTime,
    /// The loss or a gradient became non-finite.
    Diverged(String),
}

/// What the validation after an epoch decided.
enum Verdict {
    Continue,
    Stop,
    Diverged(String),
}

/// One network's run: what stays fixed from its first epoch to its evaluation.
pub(super) struct Session<'a> {
    run: &'a PlannedRun,
    /// The run whose folder holds the training's history and checkpoints: this one, or the
    /// home of a shared training that another run began (`train::shared`).
    home: PlannedRun,
    /// Held while this session trains a shared training; let go once it is published.
    training_lock: Option<crate::store::TrainingLock>,
    context: &'a RunContext<'a>,
    spec: &'a RunSpec,
    architecture: &'static Architecture,
    data: PreparedData,
    null_models: Vec<NullModelResult>,
    /// Evaluation runs on the plain device, training on its autodiff version.
    plain: Device,
    device: Device,
    kind: TargetKind,
    val_refs: Vec<WindowRef>,
    objective: Objective,
    /// The network's trainable parameters, counted when training starts.
    params: usize,
    /// Epochs of the likelihood losses' warm-up (0 for the other losses).
    warmup: usize,
    inject_nan: Option<(usize, usize)>,
    /// When the attempt began: `started` for the run's record, `attempt_started` for its
    /// training time (added to what earlier attempts trained).
    started: Instant,
    attempt_started: Instant,
}

impl<'a> Session<'a> {
    /// `shared`: the home run and the lock of a shared training this session trains (`None`
    /// for a run of an older plan, which trains in its own folder).
    pub(super) fn new(
        run: &'a PlannedRun,
        context: &'a RunContext<'a>,
        cache: &DatasetCache,
        architecture: &'static Architecture,
        started: Instant,
        shared: Option<(crate::plan::RunId, crate::store::TrainingLock)>,
    ) -> Result<Self, TrainError> {
        let spec = &run.spec;
        let (home, training_lock) = match shared {
            Some((home, lock)) => (
                PlannedRun {
                    id: home,
                    ..run.clone()
                },
                Some(lock),
            ),
            None => (run.clone(), None),
        };
        let splits = evaluation_splits(spec, cache)?;
        let null_models = crate::baselines::null::beside(spec, &splits);
        let data = prepare_splits(spec, splits)?;
        let window = spec.preprocess.window;
        let val_refs = windows::strided_windows(&data.val, window, spec.preprocess.train_step);
        if val_refs.is_empty()
            || windows::strided_windows(&data.train, window, spec.preprocess.train_step).is_empty()
        {
            return Err(TrainError::NoWindow(window));
        }
        let plain = Device::flex();
        let device = plain.clone().autodiff();
        Ok(Session {
            run,
            home,
            training_lock,
            context,
            spec,
            architecture,
            data,
            null_models,
            plain,
            device,
            kind: target_kind(spec.model.name),
            val_refs,
            objective: Objective::for_run(spec),
            params: 0,
            // Only the likelihood losses warm up; for the others the setting changes nothing.
            warmup: if spec.loss.has_likelihood() {
                spec.train.nll_warmup_epochs
            } else {
                0
            },
            inject_nan: injected_nan_batch(),
            started,
            attempt_started: Instant::now(),
        })
    }

    /// A newly initialised network of the run (the same weights every call).
    fn template(&self) -> Network {
        let spec = self.spec;
        self.architecture
            .init(&spec.model, spec.preprocess.window, spec.seed, &self.device)
    }

    fn fresh_selection(&self) -> (EarlyStopping, LrSchedule) {
        let train = &self.spec.train;
        let stopper =
            EarlyStopping::new(train.patience, train.min_delta).with_min_epochs(train.min_epochs);
        (stopper, LrSchedule::new(train))
    }

    /// Training wall time, this attempt's and the earlier ones'.
    fn train_seconds(&self, state: &Training) -> f64 {
        state.earlier_seconds + self.attempt_started.elapsed().as_secs_f64()
    }

    /// Trains epoch by epoch from the newest usable checkpoint, then evaluates the best epoch.
    pub(super) fn train_and_evaluate(mut self) -> Result<Outcome, TrainError> {
        let spec = self.spec;
        let (stopper, schedule) = self.fresh_selection();
        // A warm start begins from its parent's best weights (a resumed run from its checkpoint
        // all the same: the checkpoint holds every weight).
        let network = match super::warm_start::starting_weights(self.run, self.context)? {
            Start::Initialisation => self.template(),
            Start::Parent(bytes) => load_network(self.template(), &bytes)?,
            Start::NotYet(why) => return Ok(Outcome::Unfinished(why)),
            Start::Interrupted => return Ok(Outcome::Interrupted),
        };
        // Counted on the newly built network (a resumed one has the same parameters).
        self.params = trainable_params(&network);
        let fresh = Training {
            network,
            optimizer: adam(spec),
            stopper,
            schedule,
            best: None,
            epochs_done: 0,
            earlier_seconds: 0.0,
        };
        let (mut state, mut start) = resume(&self.home, self.context, fresh, || self.template())?;
        // This attempt's training time starts here, after the set-up and the resume.
        self.attempt_started = Instant::now();
        let mut timed_out = false;
        for epoch in (state.epochs_done + 1)..=spec.train.epochs {
            let epoch_started = Instant::now();
            if epoch == self.warmup + 1 && epoch > 1 && start.batch == 0 {
                // The likelihood switches on. Early stopping, the plateau schedule and the best
                // epoch start afresh: the warm-up's weights have an untrained uncertainty head,
                // so the evaluated model is always one trained with the whole objective (and
                // with `select_on: objective` the criterion changes meaning here too).
                (state.stopper, state.schedule) = self.fresh_selection();
                state.best = None;
            }
            let lr = state.schedule.lr(epoch);
            let end;
            (state, end) = self.train_epoch(state, epoch, lr, &start);
            let (loss_sum, windows) = match end {
                EpochEnd::Trained { loss_sum, windows } => (loss_sum, windows),
                EpochEnd::Interrupted(at) => {
                    state.checkpoint(&self.home, self.context, &at, self.train_seconds(&state))?;
                    return Ok(Outcome::Interrupted);
                }
                EpochEnd::OutOfTime => {
                    timed_out = true;
                    break;
                }
                EpochEnd::Diverged(message) => {
                    return self.diverged(epoch, message);
                }
            };
            start = EpochStart::default();
            state.epochs_done = epoch;
            let timing = (epoch_started, windows);
            match self.validate(
                &mut state,
                epoch,
                lr,
                loss_sum / windows.max(1) as f64,
                timing,
            )? {
                Verdict::Continue => {}
                Verdict::Stop => break,
                Verdict::Diverged(message) => {
                    return self.diverged(epoch, message);
                }
            }
            let every = spec.train.checkpoint_every;
            if every > 0 && epoch % every == 0 && epoch < spec.train.epochs {
                state.checkpoint(&self.home, self.context, &start, self.train_seconds(&state))?;
            }
        }
        self.evaluate(state, timed_out)
    }

    /// One epoch's training batches from `start` (a resumed run starts mid-epoch). The state
    /// goes through by value: each optimiser step consumes the network it updates.
    fn train_epoch(
        &self,
        mut state: Training,
        epoch: usize,
        lr: f64,
        start: &EpochStart,
    ) -> (Training, EpochEnd) {
        let spec = self.spec;
        let window = spec.preprocess.window;
        let warming_up = epoch <= self.warmup;
        let refs = windows::epoch_windows(
            &self.data.train,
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
            if self.context.stop.requested().is_some() {
                let at = EpochStart {
                    batch: index,
                    loss_sum: sum,
                    windows: seen,
                };
                return (state, EpochEnd::Interrupted(at));
            }
            if spec
                .train
                .max_wall_s
                .is_some_and(|budget| self.train_seconds(&state) >= budget)
            {
                return (state, EpochEnd::OutOfTime);
            }
            if chunk.len() < 2 && seen > 0 {
                continue; // batch norm cannot normalise a batch of one
            }
            let mut augment_rng = stream(spec.seed, &format!("augment {epoch} {index}"));
            let augment: Vec<Augmentation> = chunk
                .iter()
                .map(|_| Augmentation::draw(&spec.preprocess, &mut augment_rng))
                .collect();
            let mut batch =
                windows::make_batch(&self.data.train, chunk, window, self.kind, Some(&augment));
            if self.inject_nan == Some((epoch, index)) {
                batch.inputs.iter_mut().for_each(|x| *x = f32::NAN);
            }
            let (input, target) = batch_tensors(batch, self.kind, &self.device);
            let mut noise_rng = stream(spec.seed, &format!("dropout {epoch} {index}"));
            let prediction = state
                .network
                .predict(input, &mut Noise::Train(&mut noise_rng));
            let batch_loss = self.objective.loss(prediction, target, warming_up);
            let value: f32 = batch_loss.clone().into_scalar();
            if !value.is_finite() {
                let message = format!(
                    "training loss became {value} at epoch {epoch}, batch {}",
                    index + 1
                );
                return (state, EpochEnd::Diverged(message));
            }
            let gradients = GradientsParams::from_grads(batch_loss.backward(), &state.network);
            if !gradients_are_finite(&gradients, &state.network) {
                let message = format!(
                    "a gradient became non-finite at epoch {epoch}, batch {} (loss {value})",
                    index + 1
                );
                return (state, EpochEnd::Diverged(message));
            }
            state.network = state.optimizer.step(lr, state.network, gradients);
            sum += value as f64 * chunk.len() as f64;
            seen += chunk.len();
        }
        let end = EpochEnd::Trained {
            loss_sum: sum,
            windows: seen,
        };
        (state, end)
    }

    /// The validation that ends an epoch: its terms, the epoch's line of `history.jsonl` and its
    /// event, the schedule's and early stopping's update, and the best weights if it improved.
    /// `timing`: when the epoch began and how many windows it trained on.
    fn validate(
        &self,
        state: &mut Training,
        epoch: usize,
        lr: f64,
        train_loss: f64,
        timing: (Instant, usize),
    ) -> Result<Verdict, TrainError> {
        let spec = self.spec;
        let (epoch_started, windows) = timing;
        let evaluation_network = state.network.valid();
        let val_terms = validation_terms(
            &evaluation_network,
            spec,
            &self.objective,
            &self.data.val,
            &self.val_refs,
            &self.plain,
            epoch <= self.warmup,
        );
        let val_loss = self.objective.selection(&val_terms);
        if !val_loss.is_finite() || !val_terms.objective.is_finite() {
            return Ok(Verdict::Diverged(format!(
                "validation loss became {} ({} {val_loss}) at epoch {epoch}",
                val_terms.objective,
                spec.train.select_on.name()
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
            (seconds, self.train_seconds(state), windows),
        );
        self.context.store.append_history(&self.home.id, &line)?;
        self.context.emit(RunEvent::Epoch {
            id: self.run.id.clone(),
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
        Ok(match decision {
            StopDecision::Stop => Verdict::Stop,
            _ => Verdict::Continue,
        })
    }

    /// The run's result: the best epoch's weights kept as the home run's `model.bpk` (and a
    /// shared training published, so the runs waiting for it evaluate it), then evaluated on
    /// every test sequence, their trajectories written before the record is committed.
    fn evaluate(mut self, state: Training, timed_out: bool) -> Result<Outcome, TrainError> {
        let spec = self.spec;
        let run = self.run;
        let train_seconds = self.train_seconds(&state);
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
        let trained = TrainingRecord {
            training: run.training.clone().unwrap_or_else(|| run.id.clone()),
            trained_in: self.home.id.clone(),
            trained_by: run.id.clone(),
            status,
            message: message.clone(),
            epochs: state.epochs_done,
            best_epoch: state.best.as_ref().map(|b| b.1),
            best_val_loss: state.best.as_ref().map(|b| b.2),
            trainable_params: Some(self.params),
            train_seconds,
            code_version: crate::CODE_VERSION.to_string(),
            code_fingerprint: Some(crate::CODE_FINGERPRINT.to_string()),
        };
        let Some((evaluation, best_epoch, best_val_loss)) = state.best else {
            // Only a budget that ran out before the first epoch ended leaves nothing to evaluate.
            self.publish(&trained)?;
            return Ok(Outcome::ended(RunRecord {
                message: Some(format!(
                    "{}; no epoch finished, so nothing was evaluated",
                    message.unwrap_or_default()
                )),
                epochs: state.epochs_done,
                trainable_params: Some(self.params),
                train_seconds,
                dataset: Some(self.data.summary),
                ..RunRecord::for_run(run, "local", status)
            }));
        };
        let weights = network_bytes(&evaluation)?;
        write_atomic(&self.context.store.model_path(&self.home.id), &weights)
            .map_err(StoreError::from)?;
        self.publish(&trained)?;
        let (sequences, trajectories) =
            evaluate_tests(&evaluation, &self.data.test, spec, &self.plain);
        write_trajectories(run, self.context, trajectories)?;
        Ok(Outcome::ended(RunRecord {
            message,
            epochs: state.epochs_done,
            best_epoch: Some(best_epoch),
            best_val_loss: Some(best_val_loss),
            trainable_params: Some(self.params),
            train_seconds,
            sequences,
            null_models: self.null_models,
            dataset: Some(self.data.summary),
            trained_in: (self.home.id != run.id).then(|| self.home.id.clone()),
            ..RunRecord::for_run(run, "local", status)
        }))
    }

    /// A shared training's end, recorded once and its lock let go: the runs waiting for it
    /// evaluate it (or, diverged, report it) from here on. Nothing for an unshared run.
    fn publish(&mut self, trained: &TrainingRecord) -> Result<(), StoreError> {
        let Some(lock) = self.training_lock.take() else {
            return Ok(());
        };
        self.context.store.commit_training(trained)?;
        // The training is over: its checkpoints are of no further use to any run of it (and
        // must not be resumed by a retraining after `--force`).
        self.context.store.remove_checkpoints(&self.home.id)?;
        drop(lock);
        Ok(())
    }

    /// The record of a run that diverged at `epoch`: a result, with what became non-finite
    /// (and, for a shared training, its end: the runs of it all report the divergence).
    fn diverged(mut self, epoch: usize, message: String) -> Result<Outcome, TrainError> {
        let mut record = failed_record(
            self.run,
            "local",
            RunStatus::Diverged,
            message,
            self.started.elapsed().as_secs_f64(),
        );
        record.epochs = epoch;
        record.trainable_params = Some(self.params);
        if let Some(training) = &self.run.training {
            self.publish(&TrainingRecord {
                training: training.clone(),
                trained_in: self.home.id.clone(),
                trained_by: self.run.id.clone(),
                status: RunStatus::Diverged,
                message: record.message.clone(),
                epochs: epoch,
                best_epoch: None,
                best_val_loss: None,
                trainable_params: Some(self.params),
                train_seconds: record.train_seconds,
                code_version: crate::CODE_VERSION.to_string(),
                code_fingerprint: Some(crate::CODE_FINGERPRINT.to_string()),
            })?;
        }
        Ok(Outcome::ended(record))
    }
}

/// A trained network on every test sequence of a run: per-sequence results and trajectories.
pub(super) fn evaluate_tests(
    network: &Network,
    tests: &[PreparedSequence],
    spec: &RunSpec,
    device: &Device,
) -> (Vec<crate::store::SequenceResult>, Vec<SequenceTrajectory>) {
    let metrics = spec.eval.metrics();
    tests
        .iter()
        .map(|s| {
            evaluate_sequence(
                network,
                s,
                spec.preprocess.window,
                spec.preprocess.eval_step,
                &metrics,
                spec.loss.has_likelihood(),
                device,
            )
        })
        .unzip()
}

/// Stores a run's evaluated trajectories before its result is committed.
pub(super) fn write_trajectories(
    run: &PlannedRun,
    context: &RunContext,
    sequences: Vec<SequenceTrajectory>,
) -> Result<(), StoreError> {
    context
        .store
        .write_trajectories(&run.id, &TrajectoryFile { sequences })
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
