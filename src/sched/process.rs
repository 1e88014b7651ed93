//! The process executor: each run is a `ctin-exp run-one RUN_DIR` child process, which takes the
//! run's lock, trains, checkpoints and commits by itself (the same attempt the in-process path
//! makes). The driver only starts it, relays its events, and decides what its end means:
//!
//! - exit 0: its result is committed;
//! - stopped by the sweep (SIGINT/SIGTERM to the driver): the child's stdin is closed, which it
//!   takes as a stop request; it checkpoints and exits 5, and the run is interrupted;
//! - the policy's per-run timeout: stopped the same way (killed after a grace period), then
//!   committed by the driver as `timed_out`; its checkpoints stay for `--rerun-failed`;
//! - killed by a signal the sweep did not send (OOM killer, a lost node): an infrastructure
//!   failure, retried up to `retries` times, each attempt resuming from the checkpoint;
//! - any other exit: the child's own error, committed as `failed` with the end of its log.
//!
//! The child's stdin doubles as a dead-man switch: if the driver is killed, the pipe closes and
//! the child stops cleanly instead of training on as an orphan.

use super::executor::{Outcome, failed_record};
use super::{Executor, RunContext, RunEvent};
use crate::plan::PlannedRun;
use crate::store::{RunRecord, RunStatus, StoreError};
use std::ffi::OsString;
use std::io::{BufRead, BufReader};
use std::os::unix::process::ExitStatusExt;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// How long a stopped child may take to write its checkpoint before it is killed.
const STOP_GRACE: Duration = Duration::from_secs(30);
/// The exit code of a `run-one` that was stopped and checkpointed (`commands::exit::INTERRUPTED`).
const INTERRUPTED_EXIT: i32 = 5;

#[derive(Debug, Clone)]
pub struct ProcessExecutor {
    /// The `ctin-exp` binary to run (normally this one).
    pub program: PathBuf,
    /// Arguments added to every `run-one` (the dataset-cache options).
    pub extra_args: Vec<OsString>,
    /// Per-attempt wall-clock limit.
    pub timeout: Option<Duration>,
    /// Attempts after the first, for children killed by a signal the sweep did not send.
    pub retries: usize,
}

/// Why the driver closed a child's stdin.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StopReason {
    Requested,
    Timeout,
}

impl Executor for ProcessExecutor {
    fn name(&self) -> &'static str {
        "local"
    }

    fn commits_itself(&self) -> bool {
        true
    }

    fn execute(&self, run: &PlannedRun, context: &RunContext) -> Outcome {
        let mut attempt = 0;
        loop {
            attempt += 1;
            let started = Instant::now();
            let (status, stopped) = match self.run_child(run, context) {
                Ok(ended) => ended,
                Err(error) => {
                    let message = error.to_string();
                    return self.commit_failure(run, context, RunStatus::Failed, message, 0.0);
                }
            };
            let seconds = started.elapsed().as_secs_f64();
            // A stop the driver asked for (possibly seen by the child first: Ctrl-C reaches the
            // whole process group) leaves the run interrupted.
            if stopped == Some(StopReason::Requested)
                || (context.stop.requested().is_some() && status.code() == Some(INTERRUPTED_EXIT))
            {
                return Outcome::Interrupted;
            }
            if stopped == Some(StopReason::Timeout) {
                let limit = self.timeout.map(|t| t.as_secs_f64()).unwrap_or_default();
                let message = format!(
                    "stopped by the policy's per-run timeout of {limit} s; its checkpoint is kept, \
                     so `run --rerun-failed` continues it"
                );
                return self.commit_failure(run, context, RunStatus::TimedOut, message, seconds);
            }
            if status.success() {
                return match context.store.read_result(&run.id) {
                    Ok(Some(record)) => Outcome::ended(record),
                    Ok(None) => self.commit_failure(
                        run,
                        context,
                        RunStatus::Failed,
                        "run-one exited 0 but left no result".into(),
                        seconds,
                    ),
                    Err(e) => Outcome::Unfinished(e.to_string()),
                };
            }
            let infrastructure =
                status.signal().is_some() || status.code() == Some(INTERRUPTED_EXIT);
            if infrastructure && attempt <= self.retries {
                context.emit(RunEvent::Note {
                    id: run.id.clone(),
                    message: format!(
                        "attempt {attempt} ended by {}; retrying from its checkpoint",
                        describe(status)
                    ),
                });
                continue;
            }
            let log = self.log_tail(run, context);
            let message = if infrastructure {
                format!("{} in each of {attempt} attempt(s){log}", describe(status))
            } else {
                format!("run-one failed with {}{log}", describe(status))
            };
            return self.commit_failure(run, context, RunStatus::Failed, message, seconds);
        }
    }
}

/// "exit code 3" or "signal 9 (SIGKILL)".
fn describe(status: std::process::ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit code {code}"),
        (None, Some(9)) => "signal 9 (SIGKILL)".into(),
        (None, Some(15)) => "signal 15 (SIGTERM)".into(),
        (None, Some(signal)) => format!("signal {signal}"),
        (None, None) => "an unknown end".into(),
    }
}

impl ProcessExecutor {
    /// This binary, with the cache options to pass on.
    pub fn this_binary(extra_args: Vec<OsString>) -> std::io::Result<Self> {
        Ok(ProcessExecutor {
            program: std::env::current_exe()?,
            extra_args,
            timeout: None,
            retries: 2,
        })
    }

    /// Runs one child to its end; returns its exit status and why the driver stopped it, if it
    /// did.
    fn run_child(
        &self,
        run: &PlannedRun,
        context: &RunContext,
    ) -> Result<(std::process::ExitStatus, Option<StopReason>), StoreError> {
        let store = context.store;
        let run_dir = store.prepare_run_dir(&run.id)?;
        let log_path = run_dir.join("attempts.log");
        let log = crate::fsio::modes::open_options()
            .create(true)
            .append(true)
            .open(&log_path)
            .map_err(crate::store::io_error("open", &log_path))?;
        let mut child = Command::new(&self.program)
            .arg("run-one")
            .arg(&run_dir)
            .arg("--watch-stdin")
            .args(&self.extra_args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(log)
            .spawn()
            .map_err(crate::store::io_error("start", &self.program))?;
        let stdout = child.stdout.take().expect("stdout is piped");
        let events = context.events.clone();
        // The child's events (one JSON object per line): epochs and notes go on to the driver's
        // reporters; its start and end are the driver's to report.
        let relay = std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if let Ok(event) = serde_json::from_str::<RunEvent>(&line)
                    && matches!(event, RunEvent::Epoch { .. } | RunEvent::Note { .. })
                {
                    let _ = events.send(event);
                }
            }
        });
        let mut stdin = child.stdin.take();
        let started = Instant::now();
        let mut stopped: Option<(StopReason, Instant)> = None;
        let status = loop {
            match child.try_wait() {
                Ok(Some(status)) => break status,
                Ok(None) => {}
                Err(e) => return Err(crate::store::io_error("wait for", &self.program)(e)),
            }
            if stopped.is_none() {
                let reason = if context.stop.requested().is_some() {
                    Some(StopReason::Requested)
                } else if self.timeout.is_some_and(|t| started.elapsed() >= t) {
                    Some(StopReason::Timeout)
                } else {
                    None
                };
                if let Some(reason) = reason {
                    stdin = None; // closing the pipe asks the child to checkpoint and stop
                    stopped = Some((reason, Instant::now()));
                }
            }
            if let Some((_, since)) = stopped
                && since.elapsed() > STOP_GRACE
            {
                let _ = child.kill();
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        drop(stdin);
        let _ = relay.join();
        Ok((status, stopped.map(|(reason, _)| reason)))
    }

    /// Commits a result the child could not (it died, or was stopped for its timeout), under the
    /// run's lock, waiting for the lock if the child's descendants still hold it.
    fn commit_failure(
        &self,
        run: &PlannedRun,
        context: &RunContext,
        status: RunStatus,
        message: String,
        seconds: f64,
    ) -> Outcome {
        let record: RunRecord = failed_record(run, self.name(), status, message, seconds);
        let lock = loop {
            match context.store.begin_attempt(&run.id) {
                Ok(Some(lock)) => break lock,
                Ok(None) => std::thread::sleep(Duration::from_millis(200)),
                Err(e) => return Outcome::Unfinished(e.to_string()),
            }
        };
        let outcome = match context.store.commit_result(&record) {
            Ok(true) => Outcome::ended(record),
            // The child did commit after all (it finished while being stopped): that stands.
            Ok(false) => match context.store.read_result(&run.id) {
                Ok(Some(existing)) => Outcome::ended(existing),
                Ok(None) => Outcome::Unfinished("the result vanished".into()),
                Err(e) => Outcome::Unfinished(e.to_string()),
            },
            Err(e) => Outcome::Unfinished(e.to_string()),
        };
        drop(lock);
        outcome
    }

    /// The last lines of the run's `attempts.log`, for a failure message.
    fn log_tail(&self, run: &PlannedRun, context: &RunContext) -> String {
        let path = context.store.run_dir(&run.id).join("attempts.log");
        let text = std::fs::read_to_string(&path).unwrap_or_default();
        let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
        let tail = &lines[lines.len().saturating_sub(3)..];
        if tail.is_empty() {
            String::new()
        } else {
            format!("; the end of {}: {}", path.display(), tail.join(" | "))
        }
    }
}
