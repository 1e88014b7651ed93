//! The local scheduler: runs independent runs in parallel within a core budget.
//!
//! Each worker thread takes the next pending run, holds its attempt lock, executes it inside a
//! rayon pool of the run's own thread count (so two 1-thread runs use two cores, instead of one
//! run contending for both), and commits its result the moment it ends. The driver keeps no
//! state that the files do not: killing it at any point loses at most the runs in flight.

use super::executor::failed_record;
use super::{Executor, Outcome, Reporter, RunContext, RunEvent, StopFlag};
use crate::plan::{Plan, PlannedRun, RunId};
use crate::spec::RunOrder;
use crate::store::{ResultsDir, RunRecord, RunState, RunStatus, StoreError};
use std::collections::{HashMap, HashSet, VecDeque};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Instant;

#[derive(Debug, Clone)]
pub struct SweepOptions {
    /// CPU cores the sweep may use; runs in parallel = max(1, cores / threads per run).
    pub cores: usize,
    /// Raised to stop the sweep: no new run starts, and running ones checkpoint and return.
    pub stop: StopFlag,
    /// Start no new run once one has failed or diverged.
    pub fail_fast: bool,
    pub order: RunOrder,
}

impl Default for SweepOptions {
    fn default() -> Self {
        SweepOptions {
            cores: machine_cores(),
            stop: StopFlag::new(),
            fail_fast: false,
            order: RunOrder::Plan,
        }
    }
}

// How many cores a sweep may use is part of planning it (`plan` sizes the slots).
pub use crate::plan::machine_cores;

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
    /// Counts a committed result by its status.
    pub fn count(&mut self, status: RunStatus) {
        match status {
            RunStatus::Completed => self.completed += 1,
            RunStatus::Failed => self.failed += 1,
            RunStatus::Diverged => self.diverged += 1,
            RunStatus::TimedOut => self.timed_out += 1,
        }
    }

    /// The event that closes a sweep with this summary.
    pub fn finished_event(&self) -> RunEvent {
        RunEvent::SweepFinished {
            completed: self.completed,
            failed: self.failed,
            diverged: self.diverged,
            timed_out: self.timed_out,
            interrupted: self.interrupted,
            already_done: self.already_done,
        }
    }

    pub fn all_succeeded(&self) -> bool {
        self.failed == 0
            && self.diverged == 0
            && self.timed_out == 0
            && self.interrupted == 0
            && self.not_finished == 0
    }
}

/// Runs every run of `plan` that has no committed result.
///
/// (Long: the scheduler's loop: free slots, start, collect, stop and fail-fast handling share the
/// pending queue and the running set.)
pub fn run_sweep(
    plan: &Plan,
    store: &ResultsDir,
    executor: &dyn Executor,
    options: &SweepOptions,
    reporter: &mut dyn Reporter,
) -> Result<SweepSummary, StoreError> {
    let mut summary = SweepSummary::default();
    let mut pending: Vec<&PlannedRun> = Vec::new();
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
            // A run another process still holds (e.g. a task of a killed sweep finishing): it is
            // queued like the rest, and its worker waits for the holder to let go.
            RunState::Running | RunState::Pending => pending.push(run),
        }
    }
    if options.order == RunOrder::CheapestFirst {
        pending.sort_by_cached_key(|run| estimated_cost(run));
    }
    let pending: VecDeque<&PlannedRun> = trainings_first(pending).into();

    let threads_per_run = plan.threads_per_run();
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
    let queue = Mutex::new(Queue::new(pending));
    let stop = &options.stop;
    let fail_fast = options.fail_fast;
    // Fail-fast: set by the worker whose run failed or diverged; no new run starts after it.
    let halted = AtomicBool::new(false);
    let (sender, receiver) = mpsc::channel::<RunEvent>();
    std::thread::scope(|scope| {
        for _ in 0..slots {
            let sender = sender.clone();
            let (queue, halted) = (&queue, &halted);
            scope.spawn(move || {
                // No new run starts once a stop is requested.
                while stop.requested().is_none() && !halted.load(Ordering::SeqCst) {
                    let Some(run) = take_next(queue, store, stop, halted) else {
                        break;
                    };
                    let end = attempt(run, store, executor, &sender, stop);
                    queue.lock().expect("queue lock").done(run);
                    // Set here, before this worker takes another run (the driver's thread would
                    // see the event too late).
                    if fail_fast
                        && matches!(
                            end,
                            AttemptEnd::Committed(RunStatus::Failed | RunStatus::Diverged)
                        )
                    {
                        halted.store(true, Ordering::SeqCst);
                    }
                }
            });
        }
        drop(sender);
        // The driver's thread only reports; workers end when the queue is empty.
        let mut ended = 0;
        for event in receiver {
            match &event {
                RunEvent::Finished { status, .. } => summary.count(*status),
                RunEvent::Interrupted { .. } => summary.interrupted += 1,
                RunEvent::HeldElsewhere { .. } | RunEvent::CommitFailed { .. } => {
                    summary.not_finished += 1
                }
                RunEvent::AlreadyDone { .. } => summary.already_done += 1,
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
        // Runs a stop request (or fail-fast) kept from starting.
        let never_started = to_run.saturating_sub(ended);
        if halted.load(Ordering::SeqCst) && stop.requested().is_none() {
            summary.not_finished += never_started;
        } else {
            summary.interrupted += never_started;
        }
    });
    reporter.report(&summary.finished_event());
    Ok(summary)
}

/// A local sweep's queue: the runs to start, the runs in flight, and how many runs of each
/// shared training are in flight in this sweep.
struct Queue<'a> {
    pending: VecDeque<&'a PlannedRun>,
    /// The runs of this sweep that a pending run starts from (warm starts; fixed by the plan).
    parents: HashSet<&'a RunId>,
    running: HashSet<RunId>,
    in_flight: HashMap<RunId, usize>,
}

impl<'a> Queue<'a> {
    fn new(pending: VecDeque<&'a PlannedRun>) -> Self {
        let parents = pending
            .iter()
            .filter_map(|run| run.parent.as_ref().map(|p| &p.id))
            .collect();
        Queue {
            pending,
            parents,
            running: HashSet::new(),
            in_flight: HashMap::new(),
        }
    }

    /// The first pending run that can start without waiting: one whose shared training no run
    /// in flight is carrying out (or that has finished), and whose warm-start parent of this
    /// sweep has committed (or will not run in it: the run then ends at once, saying so).
    fn take_ready(&mut self, store: &ResultsDir) -> Option<&'a PlannedRun> {
        let (in_flight, running, pending) = (&self.in_flight, &self.running, &self.pending);
        // Each training in flight is looked up once per call, however many runs wait for it.
        let mut finished: HashMap<&RunId, bool> = HashMap::new();
        let mut committed: HashMap<&RunId, bool> = HashMap::new();
        // The parents still pending (none without warm starts).
        let parents = &self.parents;
        let waiting: HashSet<&RunId> = pending
            .iter()
            .map(|run| &run.id)
            .filter(|id| parents.contains(id))
            .collect();
        let ready = pending.iter().position(|run| {
            let training_ready = match &run.training {
                None => true,
                Some(training) if !in_flight.contains_key(training) => true,
                Some(training) => *finished
                    .entry(training)
                    .or_insert_with(|| store.read_training(training).ok().flatten().is_some()),
            };
            let parent_ready = match &run.parent {
                // A parent of another sweep was committed when the plan was made.
                Some(parent) if parent.results.is_none() => {
                    let will_run = running.contains(&parent.id) || waiting.contains(&parent.id);
                    !will_run
                        || *committed.entry(&parent.id).or_insert_with(|| {
                            store.read_result(&parent.id).ok().flatten().is_some()
                        })
                }
                _ => true,
            };
            training_ready && parent_ready
        })?;
        let run = self.pending.remove(ready)?;
        self.running.insert(run.id.clone());
        if let Some(training) = &run.training {
            *self.in_flight.entry(training.clone()).or_default() += 1;
        }
        Some(run)
    }

    /// `run`'s attempt has ended.
    fn done(&mut self, run: &PlannedRun) {
        self.running.remove(&run.id);
        if let Some(training) = &run.training
            && let Some(count) = self.in_flight.get_mut(training)
        {
            *count -= 1;
            if *count == 0 {
                self.in_flight.remove(training);
            }
        }
    }
}

/// The next run a worker starts, waiting (outside any attempt, so no per-run timeout is
/// charged for it) while every pending run evaluates a training another worker is carrying
/// out or starts from a parent not yet committed; `None` once the queue is empty or the sweep stops.
fn take_next<'a>(
    queue: &Mutex<Queue<'a>>,
    store: &ResultsDir,
    stop: &StopFlag,
    halted: &AtomicBool,
) -> Option<&'a PlannedRun> {
    loop {
        let mut queue = queue.lock().expect("queue lock");
        if queue.pending.is_empty() {
            return None;
        }
        if let Some(run) = queue.take_ready(store) {
            return Some(run);
        }
        drop(queue);
        if stop.requested().is_some() || halted.load(Ordering::SeqCst) {
            return None;
        }
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
}

/// The runs in order, but one run of each shared training before every other run of it (a
/// stable partition): the others evaluate what that one trains, and a worker that took one of
/// them first would wait for it (see `train::shared`).
pub fn trainings_first(runs: Vec<&PlannedRun>) -> Vec<&PlannedRun> {
    let mut seen = std::collections::HashSet::new();
    let (first, rest): (Vec<&PlannedRun>, Vec<&PlannedRun>) = runs
        .into_iter()
        .partition(|run| run.training.as_ref().is_none_or(|t| seen.insert(t)));
    first.into_iter().chain(rest).collect()
}

/// A relative cost for `cheapest_first`: FLOPs of a window × windows seen (epochs × cap).
fn estimated_cost(run: &PlannedRun) -> u64 {
    let spec = &run.spec;
    let Some(flops) = crate::model::Network::flops(&spec.model, spec.preprocess.window) else {
        return 0; // a non-learned baseline: seconds
    };
    let windows = spec.train.max_windows_per_epoch.unwrap_or(100_000) as u64;
    flops
        .saturating_mul(spec.train.epochs as u64)
        .saturating_mul(windows)
}

/// How one attempt at a run ended (also reported as an event).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AttemptEnd {
    /// A result with this status was committed by this attempt.
    Committed(RunStatus),
    /// A result was already there.
    AlreadyDone,
    /// Stopped on request, checkpointed.
    Interrupted,
    /// The result could not be committed (the event says why).
    CommitFailed,
}

/// How often a run's heartbeat file is touched while an attempt holds it.
const HEARTBEAT_PERIOD: std::time::Duration = std::time::Duration::from_secs(5);

/// One attempt at one run: lock (waiting while another process holds it), execute (panics become
/// failed results), commit, remove the checkpoints. Executors that carry out the whole attempt in
/// another process ([`Executor::commits_itself`]) are only started and observed here.
///
/// (Long: the commit protocol in order (lock, execute, commit, clean up), each step with its
/// failure case beside it so the protocol reads top to bottom.)
pub fn attempt(
    run: &PlannedRun,
    store: &ResultsDir,
    executor: &dyn Executor,
    events: &mpsc::Sender<RunEvent>,
    stop: &StopFlag,
) -> AttemptEnd {
    let emit = |event| {
        let _ = events.send(event);
    };
    let fail_commit = |error: StoreError| {
        emit(RunEvent::CommitFailed {
            id: run.id.clone(),
            label: run.label.clone(),
            error: error.to_string(),
        });
        AttemptEnd::CommitFailed
    };
    let context = RunContext {
        store,
        events: events.clone(),
        stop: stop.clone(),
    };
    let started = Instant::now();
    if executor.commits_itself() {
        emit(RunEvent::Started {
            id: run.id.clone(),
            label: run.label.clone(),
        });
        return match executor.execute(run, &context) {
            Outcome::Ended(record) => {
                emit(RunEvent::Finished {
                    id: run.id.clone(),
                    label: run.label.clone(),
                    status: record.status,
                    summary: summarize(&record),
                    seconds: started.elapsed().as_secs_f64(),
                });
                AttemptEnd::Committed(record.status)
            }
            Outcome::Interrupted => {
                emit(RunEvent::Interrupted {
                    id: run.id.clone(),
                    label: run.label.clone(),
                });
                AttemptEnd::Interrupted
            }
            Outcome::Unfinished(error) => {
                emit(RunEvent::CommitFailed {
                    id: run.id.clone(),
                    label: run.label.clone(),
                    error,
                });
                AttemptEnd::CommitFailed
            }
        };
    }
    let lock = match wait_for_lock(run, store, stop, &emit) {
        Ok(Some(lock)) => lock,
        Ok(None) => {
            emit(RunEvent::Interrupted {
                id: run.id.clone(),
                label: run.label.clone(),
            });
            return AttemptEnd::Interrupted;
        }
        Err(e) => return fail_commit(e),
    };
    // Another process may have committed between planning and taking the lock.
    match store.read_result(&run.id) {
        Ok(Some(record)) => {
            emit(RunEvent::AlreadyDone {
                id: run.id.clone(),
                label: run.label.clone(),
                status: record.status,
            });
            return AttemptEnd::AlreadyDone;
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
    let record = std::thread::scope(|scope| {
        let (finished, beat) = mpsc::channel::<()>();
        scope.spawn(move || {
            // Proof of life for `status` and for whoever finds the lock on a shared filesystem;
            // the attempt's end (the sender dropped) wakes it at once.
            loop {
                let _ = store.touch_heartbeat(&run.id);
                match beat.recv_timeout(HEARTBEAT_PERIOD) {
                    Err(mpsc::RecvTimeoutError::Timeout) => continue,
                    _ => break,
                }
            }
        });
        let record = execute_guarded(run, executor, &context, started);
        drop(finished);
        record
    });
    let record = match record {
        Outcome::Ended(record) => record,
        Outcome::Interrupted => {
            emit(RunEvent::Interrupted {
                id: run.id.clone(),
                label: run.label.clone(),
            });
            return AttemptEnd::Interrupted;
        }
        // Nothing to commit, and the run stays pending (e.g. a warm start whose parent has no
        // result yet): reported like a commit that failed, with its reason.
        Outcome::Unfinished(error) => {
            emit(RunEvent::CommitFailed {
                id: run.id.clone(),
                label: run.label.clone(),
                error,
            });
            return AttemptEnd::CommitFailed;
        }
    };
    commit(run, store, &record, started, &emit, &lock)
}

/// Commits `record` (the caller holds the run's lock) and reports it.
pub(crate) fn commit(
    run: &PlannedRun,
    store: &ResultsDir,
    record: &RunRecord,
    started: Instant,
    emit: &dyn Fn(RunEvent),
    _lock: &crate::store::AttemptLock,
) -> AttemptEnd {
    match store.commit_result(record) {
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
                summary: summarize(record),
                seconds: started.elapsed().as_secs_f64(),
            });
            AttemptEnd::Committed(record.status)
        }
        // A result appeared while we worked (the lock makes this unlikely): the first one stands.
        Ok(false) => {
            emit(RunEvent::AlreadyDone {
                id: run.id.clone(),
                label: run.label.clone(),
                status: record.status,
            });
            AttemptEnd::AlreadyDone
        }
        Err(error) => {
            emit(RunEvent::CommitFailed {
                id: run.id.clone(),
                label: run.label.clone(),
                error: error.to_string(),
            });
            AttemptEnd::CommitFailed
        }
    }
}

/// The run's attempt lock; while another process holds it, waits (polling) and says so once.
/// `None` if a stop was requested while waiting.
fn wait_for_lock(
    run: &PlannedRun,
    store: &ResultsDir,
    stop: &StopFlag,
    emit: &dyn Fn(RunEvent),
) -> Result<Option<crate::store::AttemptLock>, StoreError> {
    let mut said = false;
    loop {
        if let Some(lock) = store.begin_attempt(&run.id)? {
            return Ok(Some(lock));
        }
        if stop.requested().is_some() {
            return Ok(None);
        }
        if !said {
            emit(RunEvent::Note {
                id: run.id.clone(),
                message: "another process holds this run; waiting for it to let go".into(),
            });
            said = true;
        }
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
}

/// Runs the executor in a thread pool of the run's own size; a panic becomes a failed record.
/// `None`: interrupted.
fn execute_guarded(
    run: &PlannedRun,
    executor: &dyn Executor,
    context: &RunContext,
    started: Instant,
) -> Outcome {
    let pool = match rayon::ThreadPoolBuilder::new()
        .num_threads(run.spec.threads)
        .build()
    {
        Ok(pool) => pool,
        Err(e) => {
            return Outcome::ended(failed_record(
                run,
                executor.name(),
                RunStatus::Failed,
                format!("failed to start a thread pool: {e}"),
                0.0,
            ));
        }
    };
    let outcome = catch_unwind(AssertUnwindSafe(|| {
        pool.install(|| executor.execute(run, context))
    }));
    match outcome {
        Ok(outcome) => outcome,
        Err(panic) => {
            let message = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "the run panicked".to_string());
            Outcome::ended(failed_record(
                run,
                executor.name(),
                RunStatus::Failed,
                format!("panicked: {message}"),
                started.elapsed().as_secs_f64(),
            ))
        }
    }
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
