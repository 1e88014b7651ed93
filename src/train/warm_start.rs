//! The weights a warm-started run begins from: its parent's best (`train.init_from`, resolved
//! by `plan::warm_start`), read when its training starts.

use super::trainer::TrainError;
use crate::plan::PlannedRun;
use crate::sched::{RunContext, RunEvent};
use crate::store::CommittedWeights;
use std::time::Duration;

/// How often a run whose parent is training elsewhere looks again.
const WAIT_PERIOD: Duration = Duration::from_secs(1);

/// Where a run's training starts.
pub(super) enum Start {
    /// From the network's initialisation (no `init_from`).
    Initialisation,
    /// From these weights (burnpack bytes): its parent's best epoch.
    Parent(Vec<u8>),
    /// Not yet: the parent has no result and nobody is working on it (why). The run stays
    /// pending, to be started again once its parent has committed. (The local schedulers
    /// never start such a run; a Slurm task whose parent's task ended without a result does.)
    NotYet(String),
    /// A stop was asked for while waiting for the parent.
    Interrupted,
}

/// The parent's weights, waiting while another attempt holds the parent (a Slurm task of the
/// parent's array still running, a second `run` beside this one). A parent that committed
/// without weights (failed, diverged) is this run's failure: there is nothing to start from.
pub(super) fn starting_weights(
    run: &PlannedRun,
    context: &RunContext,
) -> Result<Start, TrainError> {
    let Some(parent) = &run.parent else {
        return Ok(Start::Initialisation);
    };
    // A parent of this plan is in this sweep's folder; one of another sweep in its own.
    let store = match &parent.results {
        Some(folder) => crate::store::ResultsDir::new(folder),
        None => context.store.clone(),
    };
    let what = format!("its parent run `{}` ({})", parent.label, parent.id);
    let mut told = false;
    loop {
        match store.committed_weights(&parent.id)? {
            CommittedWeights::Ready { model } => {
                let bytes = std::fs::read(&model)
                    .map_err(crate::store::io_error("read the parent's model", &model))?;
                context.emit(RunEvent::Note {
                    id: run.id.clone(),
                    message: format!("starts from the best weights of {what}"),
                });
                return Ok(Start::Parent(bytes));
            }
            CommittedWeights::NoWeights(why) => {
                return Err(TrainError::NoParentWeights(format!(
                    "{what} left no weights to start from: {why}"
                )));
            }
            CommittedWeights::NoResult { running: false } => {
                return Ok(Start::NotYet(format!(
                    "not started: {what} has no result yet; run the sweep again once it has one"
                )));
            }
            CommittedWeights::NoResult { running: true } => {
                if context.stop.requested().is_some() {
                    return Ok(Start::Interrupted);
                }
                if !told {
                    told = true;
                    context.emit(RunEvent::Note {
                        id: run.id.clone(),
                        message: format!("waits for {what}, which another attempt is training"),
                    });
                }
                std::thread::sleep(WAIT_PERIOD);
            }
        }
    }
}
