//! The Slurm executor: a sweep's pending runs become one job array whose task i executes
//! `ctin-exp run-one RUN_DIR_i`; results come back through the shared filesystem, committed by
//! the tasks themselves with the same protocol as local runs (lock, checkpoint, commit once).
//!
//! - The job is named after the results directory (`ctin-exp-<hash of its absolute path>`), so
//!   a restarted driver finds its own tasks with `squeue` and attaches instead of submitting
//!   twice; a task that runs twice (requeue) finds the run committed or locked and does nothing.
//! - The task script contains only paths, each single-quoted; no grid value reaches a shell, and
//!   sbatch's own options are passed as separate arguments, never through a shell.
//! - A stop request (SIGINT/SIGTERM to the driver) `scancel`s the job: Slurm sends SIGTERM to
//!   each task, which checkpoints and exits; the next `run` resubmits what is left.
//! - `--detach` submits and returns; `run` or `status` later shows the progress.
//! - Tasks outlive their time limit and their node: Slurm warns a task before its `--time` runs
//!   out (`--signal=B:USR1@N`), and the task checkpoints and requeues itself
//!   ([`requeue_this_task`]); a task whose node fails is requeued by Slurm (`--requeue`). Either
//!   way its next start resumes from the checkpoint, and its log is appended to, not replaced.

use super::{Reporter, RunEvent, StopFlag, SweepSummary};
use crate::plan::{Plan, PlannedRun};
use crate::store::{ResultsDir, StoreError};
use std::collections::BTreeSet;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// How the driver reaches Slurm and the binary its tasks run.
#[derive(Debug, Clone)]
pub struct SlurmOptions {
    /// The `ctin-exp` binary the tasks execute (on a cluster, a path every node sees).
    pub program: PathBuf,
    /// Arguments added to every `run-one` (the dataset-cache options).
    pub extra_args: Vec<OsString>,
    /// Tasks at once (`--array=…%N`).
    pub slots: usize,
    /// Extra `sbatch` arguments from the policy (e.g. `--partition=gpu`), each passed as is.
    pub sbatch_args: Vec<String>,
    /// Seconds before a time limit at which a task is warned (`policy.slurm_warning_s`).
    pub warning_s: u64,
    /// Resubmissions of runs whose tasks left the queue without a result and without being
    /// cancelled by this driver (`policy.retries`): a node that failed while Slurm could not
    /// requeue the task, a task killed outside the sweep.
    pub retries: usize,
    /// Submit and return without waiting.
    pub detach: bool,
    pub stop: StopFlag,
}

#[derive(Debug, thiserror::Error)]
pub enum SlurmError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("`{command}` failed: {message}")]
    Command { command: String, message: String },
}

impl SlurmError {
    /// Slurm that cannot be reached or refuses a job is the cluster's failure, not the grid's.
    pub fn kind(&self) -> crate::error::ErrorKind {
        match self {
            SlurmError::Store(e) => e.kind(),
            SlurmError::Command { .. } => crate::error::ErrorKind::Broken,
        }
    }
}

impl From<crate::fsio::FileError> for SlurmError {
    fn from(error: crate::fsio::FileError) -> Self {
        SlurmError::Store(error.into())
    }
}

/// A POSIX shell word that stands for `text` exactly: single quotes, with each `'` written as
/// `'\''`. Nothing inside single quotes is interpreted.
pub fn shell_quote(text: &str) -> String {
    format!("'{}'", text.replace('\'', r"'\''"))
}

/// The job name of a results directory: the same on every restart, different per directory.
pub fn job_name(results: &Path) -> String {
    let absolute = std::path::absolute(results).unwrap_or_else(|_| results.to_path_buf());
    let hash = blake3::hash(absolute.as_os_str().as_encoded_bytes());
    format!("ctin-exp-{}", &hash.to_hex()[..12])
}

/// Runs a Slurm command; its stdout on success, an error with its stderr otherwise.
fn slurm(program: &str, args: &[&str]) -> Result<String, SlurmError> {
    let command = format!("{program} {}", args.join(" "));
    let output = Command::new(program)
        .args(args)
        .output()
        .map_err(|e| SlurmError::Command {
            command: command.clone(),
            message: format!("{e} (is Slurm installed, and SLURM_CONF set?)"),
        })?;
    if !output.status.success() {
        return Err(SlurmError::Command {
            command,
            message: String::from_utf8_lossy(&output.stderr).trim().to_string(),
        });
    }
    Ok(String::from_utf8_lossy(&output.stdout).into_owned())
}

/// The job ids of this results directory's jobs still queued or running.
fn live_jobs(name: &str) -> Result<Vec<String>, SlurmError> {
    let text = slurm("squeue", &["--noheader", "--name", name, "--format", "%A"])?;
    let ids: BTreeSet<String> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(str::to_string)
        .collect();
    Ok(ids.into_iter().collect())
}

/// How long the driver waits for a controller that does not answer before it gives up (the
/// job goes on; `run` again attaches to it). Slurm's own `SlurmctldTimeout` defaults to 120 s.
const CONTROLLER_GRACE: Duration = Duration::from_secs(600);

/// The controller's outage the driver is riding out, if any.
#[derive(Default)]
struct Outage {
    since: Option<Instant>,
}

impl Outage {
    /// `Some(answer)` when the controller answered; `None` while it is down (reported once);
    /// the error once it has been down longer than [`CONTROLLER_GRACE`].
    fn ride<T>(
        &mut self,
        answer: Result<T, SlurmError>,
        reporter: &mut dyn Reporter,
    ) -> Result<Option<T>, SlurmError> {
        match answer {
            Ok(value) => {
                if let Some(since) = self.since.take() {
                    reporter.report(&RunEvent::SlurmController {
                        answering: true,
                        message: format!(
                            "the controller answers again after {:.0} s",
                            since.elapsed().as_secs_f64()
                        ),
                    });
                }
                Ok(Some(value))
            }
            Err(SlurmError::Command { command, message }) => {
                let since = *self.since.get_or_insert_with(|| {
                    reporter.report(&RunEvent::SlurmController {
                        answering: false,
                        message: format!(
                            "`{command}` failed ({}); waiting up to {} s for the controller",
                            message.trim(),
                            CONTROLLER_GRACE.as_secs()
                        ),
                    });
                    Instant::now()
                });
                if since.elapsed() > CONTROLLER_GRACE {
                    return Err(SlurmError::Command { command, message });
                }
                Ok(None)
            }
            Err(other) => Err(other),
        }
    }
}

/// Writes the task script and the list of run folders, and submits the array; returns the job id.
/// `after`: the job (the array of their parents) these tasks wait for (`--dependency=afterany`:
/// a parent that failed is a result its children report; one that left no result makes them
/// end without one, for the driver to resubmit).
fn submit(
    store: &ResultsDir,
    runs: &[&PlannedRun],
    threads: usize,
    name: &str,
    after: Option<&str>,
    options: &SlurmOptions,
) -> Result<String, SlurmError> {
    let folder = store.root().join("slurm");
    crate::fsio::modes::create_dir_all(&folder)
        .map_err(crate::store::io_error("create the Slurm folder", &folder))?;
    let folder = std::path::absolute(&folder).unwrap_or(folder);
    // One list per submission, never rewritten: a requeued task reads the list it was given.
    let mut k = 1;
    while folder.join(format!("runs-{k}.txt")).exists() {
        k += 1;
    }
    let list = folder.join(format!("runs-{k}.txt"));
    let dirs: Vec<String> = runs
        .iter()
        .map(|r| {
            let dir = store.run_dir(&r.id);
            std::path::absolute(&dir)
                .unwrap_or(dir)
                .display()
                .to_string()
        })
        .collect();
    crate::fsio::atomic::write_atomic(&list, format!("{}\n", dirs.join("\n")).as_bytes())?;
    let extra: Vec<String> = options
        .extra_args
        .iter()
        .map(|a| shell_quote(&a.to_string_lossy()))
        .collect();
    let script = format!(
        "#!/bin/sh\n\
         # Written by ctin-exp: array task i carries out the run on line i + 1 of the list.\n\
         set -eu\n\
         run_dir=$(sed -n \"$((SLURM_ARRAY_TASK_ID + 1))p\" {list})\n\
         exec {program} run-one \"$run_dir\" --slurm-requeue {extra}\n",
        list = shell_quote(&list.display().to_string()),
        program = shell_quote(&options.program.display().to_string()),
        extra = extra.join(" "),
    );
    let script_path = folder.join(format!("task-{k}.sh"));
    crate::fsio::atomic::write_atomic(&script_path, script.as_bytes())?;
    let array = format!("--array=0-{}%{}", runs.len() - 1, options.slots.max(1));
    let output = format!("--output={}/%A_%a.out", folder.display());
    let cpus = format!("--cpus-per-task={threads}");
    let job = format!("--job-name={name}");
    // B: the batch shell alone, which `exec` made the run-one process.
    let warning = format!("--signal=B:USR1@{}", options.warning_s);
    let dependency = after.map(|job| format!("--dependency=afterany:{job}"));
    let script_arg = script_path.display().to_string();
    let mut args: Vec<&str> = vec![
        "--parsable",
        &array,
        &job,
        &cpus,
        &output,
        // A requeued task's log goes on where the last start's ended (Slurm truncates it).
        "--open-mode=append",
        "--requeue",
        &warning,
    ];
    args.extend(dependency.as_deref());
    args.extend(options.sbatch_args.iter().map(String::as_str));
    args.push(&script_arg);
    let id = slurm("sbatch", &args)?;
    // `--parsable` prints `jobid` or `jobid;cluster`.
    Ok(id.trim().split(';').next().unwrap_or_default().to_string())
}

/// `runs` in generations: first those whose warm-start parent is not among them, then their
/// children, and so on (each generation one array, dependent on the one before).
fn generations<'a>(runs: &[&'a PlannedRun]) -> Vec<Vec<&'a PlannedRun>> {
    let mut left: Vec<&PlannedRun> = runs.to_vec();
    let mut generations = Vec::new();
    while !left.is_empty() {
        let waits = |run: &PlannedRun, among: &[&PlannedRun]| {
            run.parent.as_ref().is_some_and(|parent| {
                parent.results.is_none() && among.iter().any(|other| other.id == parent.id)
            })
        };
        let (ready, rest): (Vec<&PlannedRun>, Vec<&PlannedRun>) =
            left.iter().partition(|run| !waits(run, &left));
        // Plans refuse cycles; should one slip through, its runs still go (in one array).
        if ready.is_empty() {
            generations.push(rest);
            break;
        }
        generations.push(ready);
        left = rest;
    }
    generations
}

/// Hands the plan's pending runs to Slurm and (unless detached) follows them to their end.
///
/// (Long: submit, then follow the array to its end: the follow loop reads the queue, the commits
/// and the stop flag together, and its steps share the pending set.)
pub fn run_sweep(
    plan: &Plan,
    store: &ResultsDir,
    options: &SlurmOptions,
    reporter: &mut dyn Reporter,
) -> Result<SweepSummary, SlurmError> {
    let mut summary = SweepSummary::default();
    let mut pending: Vec<&PlannedRun> = Vec::new();
    for run in &plan.runs {
        match store.read_result(&run.id)? {
            Some(record) => {
                summary.already_done += 1;
                reporter.report(&RunEvent::AlreadyDone {
                    id: run.id.clone(),
                    label: run.label.clone(),
                    status: record.status,
                });
            }
            None => pending.push(run),
        }
    }
    // Array tasks start in index order: one run of each shared training first.
    let pending = super::local::trainings_first(pending);
    let threads = plan.threads_per_run();
    reporter.report(&RunEvent::SweepStarted {
        total: plan.runs.len(),
        to_run: pending.len(),
        already_done: summary.already_done,
        slots: options.slots,
    });
    let name = job_name(store.root());
    let mut jobs = live_jobs(&name)?;
    // Submits `runs` as more arrays of this sweep's job name, one per generation of warm
    // starts (each dependent on the one before), and says so.
    let submit_array = |runs: &[&PlannedRun],
                        jobs: &mut Vec<String>,
                        reporter: &mut dyn Reporter|
     -> Result<(), SlurmError> {
        let mut after: Option<String> = None;
        for generation in generations(runs) {
            let id = submit(
                store,
                &generation,
                threads,
                &name,
                after.as_deref(),
                options,
            )?;
            reporter.report(&RunEvent::Submitted {
                job: id.clone(),
                name: name.clone(),
                tasks: generation.len(),
                after: after.clone(),
            });
            jobs.push(id.clone());
            after = Some(id);
        }
        Ok(())
    };
    if !pending.is_empty() {
        if jobs.is_empty() {
            submit_array(&pending, &mut jobs, reporter)?;
        } else {
            // A driver of this sweep submitted them before it was stopped or killed.
            reporter.report(&RunEvent::Submitted {
                job: jobs.join(","),
                name: name.clone(),
                tasks: 0,
                after: None,
            });
        }
    }
    if options.detach || pending.is_empty() {
        summary.not_finished = if options.detach { pending.len() } else { 0 };
        return Ok(summary);
    }
    let mut cancelled_at: Option<Instant> = None;
    let mut resubmitted = 0;
    let mut outage = Outage::default();
    let mut waiting: Vec<&PlannedRun> = pending;
    loop {
        waiting.retain(|run| match store.read_result(&run.id) {
            Ok(Some(record)) => {
                summary.count(record.status);
                reporter.report(&RunEvent::Finished {
                    id: run.id.clone(),
                    label: run.label.clone(),
                    status: record.status,
                    summary: record.message.clone().unwrap_or_default(),
                    seconds: record.train_seconds,
                });
                false
            }
            _ => true,
        });
        if waiting.is_empty() {
            break;
        }
        // A controller that does not answer (killed, restarting) is waited for: the tasks it
        // started go on and commit through the shared folder meanwhile.
        let Some(live) = outage.ride(live_jobs(&name), reporter)? else {
            std::thread::sleep(Duration::from_millis(500));
            continue;
        };
        if options.stop.requested().is_some() && cancelled_at.is_none() {
            for job in &jobs {
                slurm("scancel", &[job.as_str()])?;
            }
            cancelled_at = Some(Instant::now());
        }
        // Nothing of ours is queued or running any more: what is still waiting will not come.
        if live.is_empty() {
            // One last look: a task may have committed just before it left the queue.
            std::thread::sleep(Duration::from_millis(200));
            let left: Vec<&PlannedRun> = waiting
                .iter()
                .copied()
                .filter(|r| matches!(store.read_result(&r.id), Ok(None)))
                .collect();
            if left.len() < waiting.len() {
                continue;
            }
            // Slurm could not requeue them (e.g. a node back after its tasks' credentials
            // expired refuses the requeued start): the checkpoints are there, so retry.
            if cancelled_at.is_none() && resubmitted < options.retries {
                resubmitted += 1;
                for run in &left {
                    reporter.report(&RunEvent::Note {
                        id: run.id.clone(),
                        message: format!(
                            "its Slurm task ended without a result; resubmitted (retry \
                             {resubmitted} of {})",
                            options.retries
                        ),
                    });
                }
                submit_array(&left, &mut jobs, reporter)?;
                continue;
            }
            for run in left {
                if cancelled_at.is_some() {
                    summary.interrupted += 1;
                    reporter.report(&RunEvent::Interrupted {
                        id: run.id.clone(),
                        label: run.label.clone(),
                    });
                } else {
                    summary.not_finished += 1;
                    reporter.report(&RunEvent::CommitFailed {
                        id: run.id.clone(),
                        label: run.label.clone(),
                        error: format!(
                            "its Slurm task ended without a result (see {}/slurm/*.out); \
                             run again to resubmit it",
                            store.root().display()
                        ),
                    });
                }
            }
            break;
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    reporter.report(&summary.finished_event());
    Ok(summary)
}

/// Inside a Slurm array task: puts `task` ([`this_array_task`]) back in the queue (`scontrol
/// requeue ARRAYJOB_TASK`), as its time limit's warning asks; Slurm then stops this start and launches
/// the task again once the job's credential has expired (`AuthInfo=cred_expire`, 120 s by
/// default). The task is named as `<array job>_<task>`: one task's own `SLURM_JOB_ID` is the
/// array's id, and requeueing that would requeue every task of the array.
pub fn requeue(task: &str) -> Result<(), SlurmError> {
    slurm("scontrol", &["requeue", task]).map(|_| ())
}

/// This process's Slurm array task, `<array job>_<task>` (see [`requeue`]).
pub fn this_array_task() -> Result<String, SlurmError> {
    let var = |name: &str| {
        std::env::var(name).map_err(|_| SlurmError::Command {
            command: "scontrol requeue".into(),
            message: format!("{name} is not set: not inside a Slurm array task"),
        })
    };
    Ok(format!(
        "{}_{}",
        var("SLURM_ARRAY_JOB_ID")?,
        var("SLURM_ARRAY_TASK_ID")?
    ))
}
