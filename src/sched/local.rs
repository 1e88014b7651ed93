//! The local scheduler: runs independent runs in parallel within a core budget.
//!
//! Each worker thread takes the next pending run, holds its attempt lock, executes it inside a
//! rayon pool of the run's own thread count (so two 1-thread runs use two cores, instead of one
//! run contending for both), and commits its result the moment it ends. The driver keeps no
//! state that the files do not: killing it at any point loses at most the runs in flight.

use super::executor::failed_record;
use super::{Executor, Outcome, Reporter, RunContext, RunEvent, StopFlag};
use crate::plan::{Plan, PlannedRun};
use crate::store::{ResultsDir, RunState, RunStatus, StoreError};
use std::collections::VecDeque;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Mutex;
use std::sync::mpsc;
use std::time::Instant;

#[derive(Debug, Clone)]
pub struct SweepOptions {
    /// CPU cores the sweep may use; runs in parallel = max(1, cores / threads per run).
    pub cores: usize,
    /// Raised to stop the sweep: no new run starts, and running ones checkpoint and return.
    pub stop: StopFlag,
}

impl Default for SweepOptions {
    fn default() -> Self {
        let cores = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1);
        SweepOptions {
            cores,
            stop: StopFlag::new(),
        }
    }
}

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SweepSummary {
    pub completed: usize,
    pub failed: usize,
    pub diverged: usize,
    /// Ended by their wall-time budget (evaluated, but not trained to the end).
    pub timed_out: usize,
    /// Stopped on request and checkpointed, or never started because of the request.
    pub interrupted: usize,
    pub already_done: usize,
    /// Runs skipped because another live process holds them, or whose commit failed.
    pub not_finished: usize,
}

impl SweepSummary {
    pub fn all_succeeded(&self) -> bool {
        self.failed == 0
            && self.diverged == 0
            && self.timed_out == 0
            && self.interrupted == 0
            && self.not_finished == 0
    }
}

/// Runs every run of `plan` that has no committed result.
pub fn run_sweep(
    plan: &Plan,
    store: &ResultsDir,
    executor: &dyn Executor,
    options: &SweepOptions,
    reporter: &mut dyn Reporter,
) -> Result<SweepSummary, StoreError> {
    let mut summary = SweepSummary::default();
    let mut pending: VecDeque<&PlannedRun> = VecDeque::new();
    let mut skipped_events = Vec::new();
    for run in &plan.runs {
        match store.state(&run.id)? {
            RunState::Done(status) => {
                summary.already_done += 1;
                skipped_events.push(RunEvent::AlreadyDone {
                    id: run.id.clone(),
                    label: run.label.clone(),
                    status,
                });
            }
            RunState::Running => {
                summary.not_finished += 1;
                skipped_events.push(RunEvent::HeldElsewhere {
                    id: run.id.clone(),
                    label: run.label.clone(),
                });
            }
            RunState::Pending => pending.push_back(run),
        }
    }

    let threads_per_run = plan.runs.iter().map(|r| r.spec.threads).max().unwrap_or(1);
    let slots = (options.cores / threads_per_run)
        .max(1)
        .min(pending.len().max(1));
    reporter.report(&RunEvent::SweepStarted {
        total: plan.runs.len(),
        to_run: pending.len(),
        already_done: summary.already_done,
        slots,
    });
    for event in &skipped_events {
        reporter.report(event);
    }

    let to_run = pending.len();
    let queue = Mutex::new(pending);
    let stop = &options.stop;
    let (sender, receiver) = mpsc::channel::<RunEvent>();
    std::thread::scope(|scope| {
        for _ in 0..slots {
            let sender = sender.clone();
            let queue = &queue;
            scope.spawn(move || {
                // No new run starts once a stop is requested.
                while stop.requested().is_none() {
                    let next = queue.lock().expect("queue lock").pop_front();
                    let Some(run) = next else { break };
                    work_on(run, store, executor, &sender, stop);
                }
            });
        }
        drop(sender);
        // The driver's thread only reports; workers end when the queue is empty.
        let mut ended = 0;
        for event in receiver {
            match &event {
                RunEvent::Finished { status, .. } => match status {
                    RunStatus::Completed => summary.completed += 1,
                    RunStatus::Failed => summary.failed += 1,
                    RunStatus::Diverged => summary.diverged += 1,
                    RunStatus::TimedOut => summary.timed_out += 1,
                },
                RunEvent::Interrupted { .. } => summary.interrupted += 1,
                RunEvent::HeldElsewhere { .. } | RunEvent::CommitFailed { .. } => {
                    summary.not_finished += 1
                }
                _ => {}
            }
            if matches!(
                event,
                RunEvent::Finished { .. }
                    | RunEvent::Interrupted { .. }
                    | RunEvent::HeldElsewhere { .. }
                    | RunEvent::CommitFailed { .. }
                    | RunEvent::AlreadyDone { .. }
            ) {
                ended += 1;
            }
            reporter.report(&event);
        }
        // Runs a stop request kept from starting count as interrupted too.
        summary.interrupted += to_run.saturating_sub(ended);
    });
    reporter.report(&RunEvent::SweepFinished {
        completed: summary.completed,
        failed: summary.failed,
        diverged: summary.diverged,
        timed_out: summary.timed_out,
        interrupted: summary.interrupted,
        already_done: summary.already_done,
    });
    Ok(summary)
}

/// One attempt at one run: lock, execute (panics become failed results), commit.
fn work_on(
    run: &PlannedRun,
    store: &ResultsDir,
    executor: &dyn Executor,
    events: &mpsc::Sender<RunEvent>,
    stop: &StopFlag,
) {
    let emit = |event| {
        let _ = events.send(event);
    };
    let fail_commit = |error: StoreError| {
        emit(RunEvent::CommitFailed {
            id: run.id.clone(),
            label: run.label.clone(),
            error: error.to_string(),
        })
    };
    let lock = match store.begin_attempt(&run.id) {
        Ok(Some(lock)) => lock,
        Ok(None) => {
            return emit(RunEvent::HeldElsewhere {
                id: run.id.clone(),
                label: run.label.clone(),
            });
        }
        Err(e) => return fail_commit(e),
    };
    // Another process may have committed between planning and taking the lock.
    match store.read_result(&run.id) {
        Ok(Some(record)) => {
            return emit(RunEvent::AlreadyDone {
                id: run.id.clone(),
                label: run.label.clone(),
                status: record.status,
            });
        }
        Ok(None) => {}
        Err(e) => return fail_commit(e),
    }
    // The history is the executor's: a resumed run keeps the epochs its checkpoint holds.
    if let Err(e) = store.write_spec(&run.id, &run.spec) {
        return fail_commit(e);
    }
    emit(RunEvent::Started {
        id: run.id.clone(),
        label: run.label.clone(),
    });
    let started = Instant::now();
    let context = RunContext {
        store,
        events: events.clone(),
        stop: stop.clone(),
    };
    let record = match rayon::ThreadPoolBuilder::new()
        .num_threads(run.spec.threads)
        .build()
    {
        Ok(pool) => {
            let outcome = catch_unwind(AssertUnwindSafe(|| {
                pool.install(|| executor.execute(run, &context))
            }));
            outcome
                .map(|o| match o {
                    Outcome::Ended(record) => Some(*record),
                    Outcome::Interrupted => None,
                })
                .unwrap_or_else(|panic| {
                    let message = panic
                        .downcast_ref::<String>()
                        .cloned()
                        .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                        .unwrap_or_else(|| "the run panicked".to_string());
                    let seconds = started.elapsed().as_secs_f64();
                    Some(failed_record(
                        run,
                        executor.name(),
                        RunStatus::Failed,
                        format!("panicked: {message}"),
                        seconds,
                    ))
                })
        }
        Err(e) => Some(failed_record(
            run,
            executor.name(),
            RunStatus::Failed,
            format!("failed to start a thread pool: {e}"),
            0.0,
        )),
    };
    let Some(record) = record else {
        return emit(RunEvent::Interrupted {
            id: run.id.clone(),
            label: run.label.clone(),
        });
    };
    match store.commit_result(&record) {
        Ok(true) => {
            // The result is durable; the checkpoints it came from are of no further use.
            if let Err(e) = store.remove_checkpoints(&run.id) {
                emit(RunEvent::Note {
                    id: run.id.clone(),
                    message: format!("could not remove its checkpoints: {e}"),
                });
            }
            emit(RunEvent::Finished {
                id: run.id.clone(),
                label: run.label.clone(),
                status: record.status,
                summary: summarize(&record),
                seconds: started.elapsed().as_secs_f64(),
            })
        }
        // A result appeared while we worked (the lock makes this unlikely): the first one stands.
        Ok(false) => emit(RunEvent::AlreadyDone {
            id: run.id.clone(),
            label: run.label.clone(),
            status: record.status,
        }),
        Err(e) => fail_commit(e),
    }
    drop(lock);
}

/// One line for the console: mean ATE per test group, or the failure message.
fn summarize(record: &crate::store::RunRecord) -> String {
    if let Some(message) = &record.message {
        return message.clone();
    }
    let mut parts = Vec::new();
    for group in [crate::data::TestGroup::Seen, crate::data::TestGroup::Unseen] {
        let ates: Vec<f64> = record
            .sequences
            .iter()
            .filter(|s| s.group == group)
            .map(|s| s.metrics.ate)
            .collect();
        if !ates.is_empty() {
            parts.push(format!(
                "ATE {} {:.2} m",
                group.name(),
                ates.iter().sum::<f64>() / ates.len() as f64
            ));
        }
    }
    if let Some(epoch) = record.best_epoch {
        parts.push(format!("best epoch {epoch}/{}", record.epochs));
    }
    parts.join(", ")
}
