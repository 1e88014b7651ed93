//! The executor trait: how one run is carried out, whatever carries it out.

use super::RunEvent;
use super::stop::StopFlag;
use crate::plan::PlannedRun;
use crate::store::{ResultsDir, RunRecord, RunStatus};
use std::sync::mpsc::Sender;

/// What an executor may use while it works on one run.
pub struct RunContext<'a> {
    pub store: &'a ResultsDir,
    pub events: Sender<RunEvent>,
    /// Raised when the sweep is asked to stop: a run checkpoints and returns
    /// [`Outcome::Interrupted`] at its next safe point.
    pub stop: StopFlag,
}

/// How an attempt at a run ended.
#[derive(Debug)]
pub enum Outcome {
    /// With a result to commit (whatever its status). Boxed: a record is large and an
    /// interruption carries nothing.
    Ended(Box<RunRecord>),
    /// Stopped on request before it ended, its state checkpointed: nothing to commit, and the
    /// next attempt resumes.
    Interrupted,
    /// Ended, but its result could not be committed (why): the run stays pending.
    Unfinished(String),
}

impl RunContext<'_> {
    /// Sends an event; a closed channel means the driver is gone, and the run carries on.
    pub fn emit(&self, event: RunEvent) {
        let _ = self.events.send(event);
    }
}

impl Outcome {
    pub fn ended(record: RunRecord) -> Outcome {
        Outcome::Ended(Box::new(record))
    }

    /// The record to commit; `None` if the run was interrupted.
    pub fn record(self) -> Option<RunRecord> {
        match self {
            Outcome::Ended(record) => Some(*record),
            Outcome::Interrupted | Outcome::Unfinished(_) => None,
        }
    }
}

/// Carries out one run and returns its record. Failures of the run itself (errors, divergence)
/// are records with a status, not errors: a failed run is a result.
pub trait Executor: Sync {
    /// Recorded in every result (`local`, `mock`, ...).
    fn name(&self) -> &'static str;
    fn execute(&self, run: &PlannedRun, context: &RunContext) -> Outcome;
    /// True if the run is carried out in another process that takes the lock and commits the
    /// result itself (subprocess, Slurm): the record `execute` returns is already committed.
    fn commits_itself(&self) -> bool {
        false
    }
}

/// A record for a run that ended without metrics.
pub fn failed_record(
    run: &PlannedRun,
    executor: &str,
    status: RunStatus,
    message: String,
    seconds: f64,
) -> RunRecord {
    RunRecord {
        message: Some(message),
        train_seconds: seconds,
        ..RunRecord::for_run(run, executor, status)
    }
}
