//! One training, several evaluations: runs that differ only in evaluation keys (the same
//! `PlannedRun::training` id) share one network training, whichever of them gets to it first.
//!
//! Every such run, in any executor (threads, processes, Slurm tasks), does the same:
//! 1. If the training has finished (`trainings/<id>/trained.json`), evaluate its model.
//! 2. Otherwise take the training's lock. The holder trains, in the folder of the training's
//!    home run (the first run that began it), resuming that folder's checkpoint; it publishes
//!    the training (model first, then `trained.json`), lets go of the lock and evaluates.
//! 3. Another run waiting for the lock evaluates once it is published. If the holder dies
//!    first (kill -9, a node lost, a time limit), the kernel lets go of its lock and a waiting
//!    run takes the training over from the home's last checkpoint: nothing is trained twice
//!    beyond the epochs since that checkpoint, and nothing waits on a run that is gone.
//!
//! No scheduler needs to know about trainings: the lock is the only coordination, and the one
//! cost is a worker slot held by a run waiting while another trains. (The local scheduler
//! starts one run of each training before the others of it, so with enough trainings to go
//! round no slot waits; see `sched::local::run_sweep`.)

use super::trainer::{Session, TrainError, evaluate_tests, write_trajectories};
use crate::baselines::null;
use crate::data::cache::DatasetCache;
use crate::data::prepare::{evaluation_splits, prepare_splits};
use crate::data::summary::DatasetSummary;
use crate::model::load_network;
use crate::model::registry::Architecture;
use crate::plan::{PlannedRun, RunId};
use crate::sched::executor::Outcome;
use crate::sched::{RunContext, RunEvent};
use crate::store::{RunRecord, TrainingRecord};
use burn::module::Module;
use burn::tensor::Device;
use std::time::{Duration, Instant};

/// How often a run waiting for another's training looks again.
const WAIT_PERIOD: Duration = Duration::from_millis(200);

/// One network run of a shared training: evaluate the finished training, or train it (or wait
/// for the run that does), then evaluate.
pub(super) fn execute(
    run: &PlannedRun,
    training: &RunId,
    context: &RunContext,
    cache: &DatasetCache,
    architecture: &'static Architecture,
    started: Instant,
) -> Result<Outcome, TrainError> {
    let store = context.store;
    let mut told = false;
    loop {
        if let Some(trained) = store.read_training(training)? {
            return evaluate_trained(run, &trained, context, cache, architecture);
        }
        if let Some(lock) = store.try_lock_training(training)? {
            // Published between the look and the lock: evaluate it.
            if let Some(trained) = store.read_training(training)? {
                drop(lock);
                return evaluate_trained(run, &trained, context, cache, architecture);
            }
            let home = store.claim_training_home(training, &run.id)?;
            if home != run.id {
                context.emit(RunEvent::Note {
                    id: run.id.clone(),
                    message: format!(
                        "trains the training it shares with run {home}, in that run's folder"
                    ),
                });
            }
            return Session::new(
                run,
                context,
                cache,
                architecture,
                started,
                Some((home, lock)),
            )
            .and_then(Session::train_and_evaluate);
        }
        if context.stop.requested().is_some() {
            return Ok(Outcome::Interrupted);
        }
        if !told {
            told = true;
            let by = store
                .training_home(training)
                .map(|home| format!(" (in run {home}'s folder)"))
                .unwrap_or_default();
            context.emit(RunEvent::Note {
                id: run.id.clone(),
                message: format!(
                    "waits for its training {training}{by}: another run of it is training it"
                ),
            });
        }
        std::thread::sleep(WAIT_PERIOD);
    }
}

/// A run whose training has finished: its model evaluated under this run's evaluation keys.
/// The record carries the training's epochs and selection, trains nothing (`train_seconds`
/// 0) and names the run that trained it.
fn evaluate_trained(
    run: &PlannedRun,
    trained: &TrainingRecord,
    context: &RunContext,
    cache: &DatasetCache,
    architecture: &'static Architecture,
) -> Result<Outcome, TrainError> {
    let spec = &run.spec;
    // Seconds to the run that trained (an attempt that published, then died before its commit);
    // the folder named where it is not this run's.
    let trained_here = trained.trained_by == run.id;
    let record = RunRecord {
        message: trained.message.clone(),
        epochs: trained.epochs,
        best_epoch: trained.best_epoch,
        best_val_loss: trained.best_val_loss,
        trainable_params: trained.trainable_params,
        train_seconds: if trained_here {
            trained.train_seconds
        } else {
            0.0
        },
        trained_in: (trained.trained_in != run.id).then(|| trained.trained_in.clone()),
        ..RunRecord::for_run(run, "local", trained.status)
    };
    if !trained.has_model() {
        let what = trained
            .message
            .clone()
            .unwrap_or_else(|| "it left no weights".into());
        return Ok(Outcome::ended(RunRecord {
            message: Some(format!(
                "its training (in run {}) ended {}: {what}",
                trained.trained_in,
                trained.status.name()
            )),
            ..record
        }));
    }
    let splits = evaluation_splits(spec, cache)?;
    let null_models = null::beside(spec, &splits);
    let summary = DatasetSummary::of_splits(spec, &splits);
    // Only the test splits are read from here on: the training's were prepared (and checked)
    // by the run that trained, and rotating them again would be the bulk of an evaluation.
    let tests_only = crate::data::DatasetSplits {
        train: Vec::new(),
        val: Vec::new(),
        test: splits.test,
    };
    let data = prepare_splits(spec, tests_only)?;
    let plain = Device::flex();
    let template = architecture.init(
        &spec.model,
        spec.preprocess.window,
        spec.seed,
        &plain.clone().autodiff(),
    );
    let path = context.store.model_path(&trained.trained_in);
    let bytes = std::fs::read(&path).map_err(crate::store::io_error("read the model", &path))?;
    let network = load_network(template, &bytes)?.valid();
    let (sequences, trajectories) = evaluate_tests(&network, &data.test, spec, &plain);
    write_trajectories(run, context, trajectories)?;
    Ok(Outcome::ended(RunRecord {
        sequences,
        null_models,
        dataset: Some(summary),
        ..record
    }))
}
