//! Events: the only interface between the scheduler and whatever displays or logs progress.

use crate::plan::RunId;
use crate::store::RunStatus;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Serialised as `{"event": "finished", ...}`: the events log and the `run-one` → driver pipe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum RunEvent {
    SweepStarted {
        total: usize,
        to_run: usize,
        already_done: usize,
        slots: usize,
    },
    /// A run with a committed result: not trained again.
    AlreadyDone {
        id: RunId,
        label: String,
        status: RunStatus,
    },
    /// Another live attempt holds this run's lock.
    HeldElsewhere {
        id: RunId,
        label: String,
    },
    Started {
        id: RunId,
        label: String,
    },
    Epoch {
        id: RunId,
        epoch: usize,
        train_loss: f64,
        val_loss: f64,
        seconds: f64,
    },
    Finished {
        id: RunId,
        label: String,
        status: RunStatus,
        summary: String,
        seconds: f64,
    },
    /// Something a user should know about a run that is not an error (a resume, a checkpoint
    /// passed over).
    Note {
        id: RunId,
        message: String,
    },
    /// Runs handed to Slurm as job array `job` (`tasks` 0: attached to a job submitted earlier).
    Submitted {
        job: String,
        name: String,
        tasks: usize,
    },
    /// Stopped on request with its state checkpointed; the next `run` resumes it.
    Interrupted {
        id: RunId,
        label: String,
    },
    /// A result that could not be committed (e.g. the disk is full): the run stays pending.
    CommitFailed {
        id: RunId,
        label: String,
        error: String,
    },
    SweepFinished {
        completed: usize,
        failed: usize,
        diverged: usize,
        timed_out: usize,
        interrupted: usize,
        already_done: usize,
    },
}

/// Receives every event, in order, on the driver's thread.
pub trait Reporter {
    fn report(&mut self, event: &RunEvent);
}

/// Several reporters in turn (the console and the events log).
pub struct Tee(pub Vec<Box<dyn Reporter>>);

impl Reporter for Tee {
    fn report(&mut self, event: &RunEvent) {
        for reporter in &mut self.0 {
            reporter.report(event);
        }
    }
}

/// The events log: one JSON line per event, with the time it was seen, appended to
/// `events.jsonl` of the results directory (for machines: dashboards, nightly scripts).
pub struct EventLog {
    path: PathBuf,
    file: Option<std::fs::File>,
}

impl EventLog {
    pub fn new(path: &Path) -> Self {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .ok();
        EventLog {
            path: path.to_path_buf(),
            file,
        }
    }
}

impl Reporter for EventLog {
    fn report(&mut self, event: &RunEvent) {
        let Some(file) = &mut self.file else { return };
        let mut line = serde_json::to_value(event).expect("events always serialise");
        let unix_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0);
        line["time_unix_s"] = serde_json::json!(unix_s);
        // A log that cannot be written must not stop the sweep; it stops logging instead.
        if writeln!(file, "{line}").is_err() {
            eprintln!("warning: stopped writing {}", self.path.display());
            self.file = None;
        }
    }
}

/// Plain progress lines on stderr (one per event that matters to a person).
pub struct ConsoleReporter {
    total: usize,
    finished: usize,
    /// Print one line per epoch (off by default: a sweep prints a line per run).
    pub verbose: bool,
}

impl ConsoleReporter {
    pub fn new(verbose: bool) -> Self {
        ConsoleReporter {
            total: 0,
            finished: 0,
            verbose,
        }
    }
}

impl Reporter for ConsoleReporter {
    fn report(&mut self, event: &RunEvent) {
        let mut err = std::io::stderr().lock();
        let _ = match event {
            RunEvent::SweepStarted {
                total,
                to_run,
                already_done,
                slots,
            } => {
                self.total = *to_run;
                writeln!(
                    err,
                    "{total} runs planned: {already_done} already done, {to_run} to run, {slots} at a time"
                )
            }
            RunEvent::AlreadyDone { id, label, status } => {
                writeln!(
                    err,
                    "  skip  {id}  {label}: already done ({})",
                    status.name()
                )
            }
            RunEvent::HeldElsewhere { id, label } => {
                writeln!(err, "  skip  {id}  {label}: another process is running it")
            }
            RunEvent::Started { id, label } => writeln!(err, "  start {id}  {label}"),
            RunEvent::Epoch {
                id,
                epoch,
                train_loss,
                val_loss,
                seconds,
            } if self.verbose => {
                writeln!(
                    err,
                    "        {id}  epoch {epoch}: train {train_loss:.4}  val {val_loss:.4}  ({seconds:.1} s)"
                )
            }
            RunEvent::Epoch { .. } => Ok(()),
            RunEvent::Finished {
                id,
                label,
                status,
                summary,
                seconds,
            } => {
                self.finished += 1;
                writeln!(
                    err,
                    "  [{}/{}] {id}  {label}: {} in {seconds:.1} s; {summary}",
                    self.finished,
                    self.total,
                    status.name()
                )
            }
            RunEvent::Note { id, message } => writeln!(err, "  note  {id}  {message}"),
            RunEvent::Submitted { job, name, tasks } if *tasks > 0 => writeln!(
                err,
                "submitted Slurm job array {job} ({name}) of {tasks} task(s)"
            ),
            RunEvent::Submitted { job, name, .. } => writeln!(
                err,
                "attached to Slurm job {job} ({name}), submitted by an earlier `run`"
            ),
            RunEvent::Interrupted { id, label } => writeln!(
                err,
                "  stop  {id}  {label}: interrupted, checkpoint written; run again to resume"
            ),
            RunEvent::CommitFailed { id, label, error } => {
                writeln!(
                    err,
                    "  error {id}  {label}: result not committed, the run stays pending: {error}"
                )
            }
            RunEvent::SweepFinished {
                completed,
                failed,
                diverged,
                timed_out,
                interrupted,
                already_done,
            } => writeln!(
                err,
                "{}: {completed} completed, {failed} failed, {diverged} diverged, {timed_out} timed out, \
                 {interrupted} interrupted, {already_done} already done",
                if *interrupted > 0 { "stopped" } else { "done" }
            ),
        };
    }
}
