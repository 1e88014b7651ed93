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
    /// Slurm's controller stopped answering (`answering: false`, with the error) or answers
    /// again: the driver waits for it, and the tasks go on committing meanwhile.
    SlurmController {
        answering: bool,
        message: String,
    },
    /// Runs handed to Slurm as job array `job` (`tasks` 0: attached to a job submitted earlier).
    Submitted {
        job: String,
        name: String,
        tasks: usize,
        /// The job this array waits for (the array of its runs' warm-start parents).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        after: Option<String>,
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
        let file = crate::fsio::modes::open_options()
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

/// Progress on stderr: one line per event that matters to a person and, when stderr is a
/// terminal, a live bar below them (runs done of those to run, elapsed, ETA, and each running
/// run's epoch and validation loss).
pub struct ConsoleReporter {
    total: usize,
    finished: usize,
    failed: usize,
    /// Print one line per epoch (off by default: a sweep prints a line per run).
    pub verbose: bool,
    started: Option<std::time::Instant>,
    /// Running runs: label, and (epoch, validation loss) once one is known.
    running: std::collections::BTreeMap<RunId, (String, Option<(usize, f64)>)>,
    bar: Option<indicatif::ProgressBar>,
}

impl ConsoleReporter {
    pub fn new(verbose: bool) -> Self {
        ConsoleReporter {
            total: 0,
            finished: 0,
            failed: 0,
            verbose,
            started: None,
            running: Default::default(),
            bar: None,
        }
    }

    /// The bar's message: failures so far and what each running run is at.
    fn status_message(&self) -> String {
        let runs: Vec<String> = self
            .running
            .values()
            .map(|(label, progress)| match progress {
                Some((epoch, val)) => format!("{label} ep {epoch} val {val:.4}"),
                None => format!("{label} starting"),
            })
            .collect();
        format!("{} failed | {}", self.failed, runs.join("; "))
    }

    /// "ETA ~3 min" from the mean time per finished run, in plain (non-terminal) mode.
    fn eta(&self) -> String {
        let (Some(started), true) = (self.started, self.finished > 0) else {
            return String::new();
        };
        let left = self.total.saturating_sub(self.finished);
        if left == 0 {
            return String::new();
        }
        let per_run = started.elapsed().as_secs_f64() / self.finished as f64;
        format!("; ETA ~{:.0} min", per_run * left as f64 / 60.0)
    }
}

impl Reporter for ConsoleReporter {
    /// (Long: one arm per event kind, each the line the console prints for it.)
    fn report(&mut self, event: &RunEvent) {
        use std::fmt::Write as _;
        let mut err = String::new();
        match event {
            RunEvent::SweepStarted { to_run, .. } => {
                self.started = Some(std::time::Instant::now());
                use std::io::IsTerminal;
                if std::io::stderr().is_terminal() && *to_run > 0 {
                    let bar = indicatif::ProgressBar::new(*to_run as u64);
                    bar.set_style(
                        indicatif::ProgressStyle::with_template(
                            "{bar:30} {pos}/{len} runs, {elapsed} elapsed, ETA {eta}  {wide_msg}",
                        )
                        .expect("a valid template"),
                    );
                    self.bar = Some(bar);
                }
            }
            RunEvent::Started { id, label } => {
                self.running.insert(id.clone(), (label.clone(), None));
            }
            RunEvent::Epoch {
                id,
                epoch,
                val_loss,
                ..
            } => {
                if let Some(entry) = self.running.get_mut(id) {
                    entry.1 = Some((*epoch, *val_loss));
                }
            }
            RunEvent::Finished { id, status, .. } => {
                self.running.remove(id);
                if *status != RunStatus::Completed {
                    self.failed += 1;
                }
            }
            RunEvent::Interrupted { id, .. } | RunEvent::CommitFailed { id, .. } => {
                self.running.remove(id);
            }
            _ => {}
        }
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
                let eta = if self.bar.is_none() {
                    self.eta()
                } else {
                    String::new()
                };
                writeln!(
                    err,
                    "  [{}/{}] {id}  {label}: {} in {seconds:.1} s; {summary}{eta}",
                    self.finished,
                    self.total,
                    status.name()
                )
            }
            RunEvent::Note { id, message } => writeln!(err, "  note  {id}  {message}"),
            RunEvent::SlurmController { message, .. } => writeln!(err, "  slurm  {message}"),
            RunEvent::Submitted {
                job,
                name,
                tasks,
                after,
            } if *tasks > 0 => writeln!(
                err,
                "submitted Slurm job array {job} ({name}) of {tasks} task(s){}",
                after
                    .as_ref()
                    .map(|job| format!(", to start after job {job} (their warm starts' parents)"))
                    .unwrap_or_default()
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
        let line = err.trim_end();
        match &self.bar {
            Some(bar) => {
                if !line.is_empty() {
                    bar.println(line);
                }
                if matches!(
                    event,
                    RunEvent::Finished { .. }
                        | RunEvent::Interrupted { .. }
                        | RunEvent::CommitFailed { .. }
                ) {
                    bar.inc(1);
                }
                if matches!(event, RunEvent::SweepFinished { .. }) {
                    bar.finish_and_clear();
                } else {
                    bar.set_message(self.status_message());
                }
            }
            None if !line.is_empty() => {
                let _ = writeln!(std::io::stderr().lock(), "{line}");
            }
            None => {}
        }
    }
}
