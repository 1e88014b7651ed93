//! The results directory: every path under it, atomic writes, locks and the commit protocol.
//!
//! ```text
//! RESULTS/
//!   plan.json             the plan of the last `run`/`plan --write`, written before anything runs
//!   sweep.lock            held (flock) by the live `ctin-exp run`; a second one refuses
//!   events.jsonl          the sweep's progress events, appended by the driver (sched::events)
//!   slurm/                the Slurm executor's run lists, task scripts and task logs
//!   runs/<RunId>/
//!     spec.json           the resolved run spec (scratch: rewritten by every attempt)
//!     attempt.lock        held by the live attempt at this run
//!     attempts.log        the process executor's log of each attempt (scratch)
//!     heartbeat           the live attempt's pid and host, touched while it trains
//!     history.jsonl       one line per epoch (scratch)
//!     checkpoint.bin      the last checkpoint, and checkpoint.prev.bin the one before it
//!     trajectories.json   the evaluated test trajectories, written before the result
//!     model.bpk           the best epoch's weights (networks)
//!     superseded/         results retired by `run --rerun-failed`, `--force` or `--rerun-stale`
//!     result.json         the commit marker: written once, never overwritten
//!   trainings/<training id>/    one network training shared by the runs that differ only in
//!                               evaluation keys (store::trainings, train::shared)
//!     training.lock       held by the attempt that trains it; the others wait for it
//!     home                the run whose folder holds its history, checkpoints and model
//!     trained.json        written once when it has finished, before anything evaluates it
//! ```
//!
//! `result.json` is written to a temporary file, fsynced, then hard-linked into place; linking
//! fails if the name exists, so a second attempt that loses a race discards its own result and
//! no reader ever sees a partial file. The file system is the database: no state lives in memory.

pub mod record;
pub mod trainings;
pub mod weights;

// The file I/O the store is built on lives on the bottom floor (`crate::fsio`); these names
// keep the store's own paths to it.
pub use crate::fsio::{atomic, modes, sealed};

pub use record::{
    NullModelResult, RunRecord, RunStatus, SequenceResult, SequenceTrajectory, TRAJECTORY_STEP_S,
    TrainingRecord, TrajectoryFile,
};
pub use trainings::TrainingLock;
pub use weights::CommittedWeights;

use crate::plan::{Plan, RunId};
use atomic::{write_atomic, write_new_atomic};
use std::fs::{self, File};
use std::io;
use std::path::{Path, PathBuf};

/// Errors of the results store, each naming the path it concerns.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("failed to {action} {}: {source}", path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        source: io::Error,
    },
    #[error("{} is in use by another `ctin-exp run` (lock {}); wait for it to finish or stop it", root.display(), lock.display())]
    Busy { root: PathBuf, lock: PathBuf },
    #[error("failed to read {}: {message}", path.display())]
    Corrupt { path: PathBuf, message: String },
    #[error("refusing to write under {}: {message}", path.display())]
    Unsafe { path: PathBuf, message: String },
}

impl StoreError {
    /// The results directory is ctin-exp's own: a failed read or write, a corrupt file or a
    /// link planted where it writes is a broken store, not a wrong input. (A folder in use by
    /// another sweep has its own exit code, `BUSY`.)
    pub fn kind(&self) -> crate::error::ErrorKind {
        crate::error::ErrorKind::Broken
    }
}

impl From<crate::fsio::FileError> for StoreError {
    fn from(error: crate::fsio::FileError) -> Self {
        match error {
            crate::fsio::FileError::Io {
                action,
                path,
                source,
            } => StoreError::Io {
                action,
                path,
                source,
            },
        }
    }
}

pub(crate) fn io_error<'a>(
    action: &'static str,
    path: &'a Path,
) -> impl FnOnce(io::Error) -> StoreError + 'a {
    move |source| StoreError::Io {
        action,
        path: path.to_path_buf(),
        source,
    }
}

/// A JSON file parsed, `None` if it does not exist; unparsable content is `Corrupt`.
pub(crate) fn read_json_if_present<T: serde::de::DeserializeOwned>(
    path: PathBuf,
) -> Result<Option<T>, StoreError> {
    match fs::read(&path) {
        Ok(bytes) => serde_json::from_slice(&bytes)
            .map(Some)
            .map_err(|e| StoreError::Corrupt {
                path,
                message: e.to_string(),
            }),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(StoreError::Io {
            action: "read",
            path,
            source: e,
        }),
    }
}

/// A results directory.
#[derive(Debug, Clone)]
pub struct ResultsDir {
    root: PathBuf,
}

/// Held while a sweep runs in this results directory; released on drop or by the kernel on kill.
#[derive(Debug)]
pub struct SweepLock {
    _file: File,
}

/// Held by the live attempt at one run.
#[derive(Debug)]
pub struct AttemptLock {
    _file: File,
}

/// What is known about one run from the files alone.
#[derive(Debug, Clone, PartialEq)]
pub enum RunState {
    /// No result and nobody working on it.
    Pending,
    /// An attempt holds its lock.
    Running,
    /// Committed.
    Done(RunStatus),
}

impl ResultsDir {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        ResultsDir { root: root.into() }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn plan_path(&self) -> PathBuf {
        self.root.join(crate::plan::PLAN_FILE)
    }

    pub fn run_dir(&self, id: &RunId) -> PathBuf {
        self.root.join("runs").join(&id.0)
    }

    pub fn result_path(&self, id: &RunId) -> PathBuf {
        self.run_dir(id).join("result.json")
    }

    pub fn history_path(&self, id: &RunId) -> PathBuf {
        self.run_dir(id).join("history.jsonl")
    }

    /// Creates the directory and takes the sweep lock, refusing if another sweep holds it.
    pub fn lock_sweep(&self) -> Result<SweepLock, StoreError> {
        modes::create_dir_all(&self.root)
            .map_err(io_error("create the results directory", &self.root))?;
        let path = self.root.join("sweep.lock");
        let file = modes::open_options()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(io_error("open the sweep lock", &path))?;
        match file.try_lock() {
            Ok(()) => Ok(SweepLock { _file: file }),
            Err(fs::TryLockError::WouldBlock) => Err(StoreError::Busy {
                root: self.root.clone(),
                lock: path,
            }),
            Err(fs::TryLockError::Error(e)) => Err(StoreError::Io {
                action: "lock",
                path,
                source: e,
            }),
        }
    }

    /// Writes the plan atomically.
    pub fn write_plan(&self, plan: &Plan) -> Result<(), StoreError> {
        let path = self.plan_path();
        let json = serde_json::to_vec_pretty(plan).expect("a plan always serialises");
        write_atomic(&path, &json).map_err(StoreError::from)
    }

    pub fn read_plan(&self) -> Result<Plan, StoreError> {
        let path = self.plan_path();
        let bytes = fs::read(&path).map_err(io_error("read the plan", &path))?;
        let plan: Plan = serde_json::from_slice(&bytes).map_err(|e| StoreError::Corrupt {
            path: path.clone(),
            message: e.to_string(),
        })?;
        // The grid name names the report folder, run ids the run folders: an edited plan must not
        // name a folder elsewhere.
        if !crate::spec::grid::is_safe_name(&plan.grid_name) {
            return Err(StoreError::Corrupt {
                path,
                message: format!(
                    "grid_name {:?} is not a grid name (letters, digits, '_', '-', '.')",
                    plan.grid_name
                ),
            });
        }
        if let Some((i, run)) = plan
            .runs
            .iter()
            .enumerate()
            .find(|(_, r)| !RunId::is_valid(&r.id.0))
        {
            return Err(StoreError::Corrupt {
                path,
                message: format!(
                    "runs[{i}]: id {:?} is not a RunId (16 lowercase hex digits)",
                    run.id.0
                ),
            });
        }
        Ok(plan)
    }

    /// Prepares a run's directory and takes its attempt lock; `None` if another attempt holds it.
    pub fn begin_attempt(&self, id: &RunId) -> Result<Option<AttemptLock>, StoreError> {
        let path = self.prepare_run_dir(id)?.join("attempt.lock");
        Ok(try_lock(&path, "open the attempt lock")?.map(|file| AttemptLock { _file: file }))
    }

    /// Creates a run's folder (and `runs/`) and returns it, refusing either if it is a symbolic
    /// link or not a folder, before anything is created through it: whatever a run writes would
    /// land outside the results directory, where someone else may have pointed it. Every writer
    /// of a run folder (the attempt, the process executor's log) starts here.
    pub fn prepare_run_dir(&self, id: &RunId) -> Result<PathBuf, StoreError> {
        let dir = self.run_dir(id);
        create_own_folders(&[&self.root.join("runs"), &dir])?;
        Ok(dir)
    }

    /// Reads a committed result, if there is one.
    pub fn read_result(&self, id: &RunId) -> Result<Option<RunRecord>, StoreError> {
        read_json_if_present(self.result_path(id))
    }

    /// Commits a result exactly once. Returns false (and writes nothing) if a result already
    /// exists: the first commit wins and is never overwritten.
    pub fn commit_result(&self, record: &RunRecord) -> Result<bool, StoreError> {
        let path = self.result_path(&record.run_id);
        let json = serde_json::to_vec_pretty(record).expect("a record always serialises");
        write_new_atomic(&path, &json).map_err(StoreError::from)
    }

    /// The state of a run from its files.
    pub fn state(&self, id: &RunId) -> Result<RunState, StoreError> {
        if let Some(record) = self.read_result(id)? {
            return Ok(RunState::Done(record.status));
        }
        let lock_path = self.run_dir(id).join("attempt.lock");
        let Ok(file) = File::open(&lock_path) else {
            return Ok(RunState::Pending);
        };
        match file.try_lock_shared() {
            Ok(()) => Ok(RunState::Pending),
            Err(fs::TryLockError::WouldBlock) => Ok(RunState::Running),
            Err(fs::TryLockError::Error(e)) => Err(StoreError::Io {
                action: "lock",
                path: lock_path,
                source: e,
            }),
        }
    }

    /// Appends one line to a run's history (scratch; the committed result holds the summary).
    pub fn append_history(&self, id: &RunId, line: &serde_json::Value) -> Result<(), StoreError> {
        use std::io::Write;
        let path = self.history_path(id);
        let mut file = modes::open_options()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io_error("open the history", &path))?;
        let mut text = serde_json::to_string(line).expect("JSON always serialises");
        text.push('\n');
        file.write_all(text.as_bytes())
            .map_err(io_error("append to", &path))
    }

    /// Starts a fresh history for a new attempt (an attempt that did not commit left scratch).
    pub fn reset_history(&self, id: &RunId) -> Result<(), StoreError> {
        remove_if_present(&self.history_path(id))
    }

    /// Epochs in a run's history so far (0 without one, or if it cannot be read): the lines
    /// [`read_history`](Self::read_history) returns, so `status` never counts a torn line.
    pub fn history_epochs(&self, id: &RunId) -> usize {
        self.read_history(id).map(|h| h.len()).unwrap_or(0)
    }

    /// A run's history, one JSON object per epoch (empty without one). A line that does not
    /// parse (a torn last line of a killed attempt) ends the history there.
    pub fn read_history(&self, id: &RunId) -> Result<Vec<serde_json::Value>, StoreError> {
        let path = self.history_path(id);
        let text = match fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(io_error("read the history", &path)(e)),
        };
        Ok(history_lines(&text)
            .into_iter()
            .map(|(_, value)| value)
            .collect())
    }

    /// Keeps the history's first `epochs` lines (the epochs a resumed checkpoint holds) and drops
    /// the rest, which an interrupted attempt trained past its last checkpoint.
    pub fn truncate_history(&self, id: &RunId, epochs: usize) -> Result<(), StoreError> {
        let path = self.history_path(id);
        let text = match fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) if e.kind() == io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(io_error("read the history", &path)(e)),
        };
        // Only lines that parse: a torn line kept here would swallow the next append.
        let kept: String = history_lines(&text)
            .into_iter()
            .take(epochs)
            .map(|(line, _)| format!("{line}\n"))
            .collect();
        atomic::write_atomic(&path, kept.as_bytes()).map_err(StoreError::from)
    }

    /// Proof of life of a run's current attempt: its process id and host, rewritten every few
    /// seconds (its modification time is the heartbeat).
    pub fn heartbeat_path(&self, id: &RunId) -> PathBuf {
        self.run_dir(id).join("heartbeat")
    }

    pub fn touch_heartbeat(&self, id: &RunId) -> Result<(), StoreError> {
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
        let text = format!(
            "{{\"pid\": {}, \"host\": {:?}}}\n",
            std::process::id(),
            host.trim()
        );
        atomic::write_atomic_unsynced(&self.heartbeat_path(id), text.as_bytes())
            .map_err(StoreError::from)
    }

    /// Seconds since the heartbeat of a run was last written, if it has one.
    pub fn heartbeat_age_s(&self, id: &RunId) -> Option<f64> {
        let modified = fs::metadata(self.heartbeat_path(id))
            .ok()?
            .modified()
            .ok()?;
        Some(modified.elapsed().map(|d| d.as_secs_f64()).unwrap_or(0.0))
    }

    /// Moves a committed result aside (`superseded/result-N.json`, never overwritten) so the run
    /// is pending again (`run --rerun-failed` / `--force`). Returns false if there was none.
    pub fn retire_result(&self, id: &RunId) -> Result<bool, StoreError> {
        retire_file(
            &self.result_path(id),
            &self.run_dir(id).join("superseded"),
            "result",
        )
    }

    /// The latest training checkpoint of a run.
    pub fn checkpoint_path(&self, id: &RunId) -> PathBuf {
        self.run_dir(id).join("checkpoint.bin")
    }

    /// The checkpoint before the latest, kept in case the latest is unreadable.
    pub fn previous_checkpoint_path(&self, id: &RunId) -> PathBuf {
        self.run_dir(id).join("checkpoint.prev.bin")
    }

    /// Writes a new latest checkpoint; the old latest becomes the previous one. The latest path
    /// is never missing once written (the old one is linked to the previous name, then the new
    /// one renamed over it), and a crash at any point leaves a complete checkpoint in place.
    pub fn write_checkpoint(&self, id: &RunId, bytes: &[u8]) -> Result<(), StoreError> {
        let (latest, previous) = (self.checkpoint_path(id), self.previous_checkpoint_path(id));
        if latest.exists() {
            let link = previous.with_extension("bin.link");
            remove_if_present(&link)?;
            fs::hard_link(&latest, &link)
                .map_err(io_error("keep the previous checkpoint", &link))?;
            fs::rename(&link, &previous)
                .map_err(io_error("keep the previous checkpoint", &previous))?;
        }
        atomic::write_atomic(&latest, bytes).map_err(StoreError::from)
    }

    /// Removes a run's checkpoints once its result is committed (they are of no further use,
    /// and a paper-size model's are tens of megabytes).
    pub fn remove_checkpoints(&self, id: &RunId) -> Result<(), StoreError> {
        remove_if_present(&self.checkpoint_path(id))?;
        remove_if_present(&self.previous_checkpoint_path(id))
    }

    /// The trained weights a completed run evaluated (burnpack), kept beside its result.
    pub fn model_path(&self, id: &RunId) -> PathBuf {
        self.run_dir(id).join("model.bpk")
    }

    pub fn trajectories_path(&self, id: &RunId) -> PathBuf {
        self.run_dir(id).join("trajectories.json")
    }

    /// Writes a run's evaluated trajectories (atomically; before its result is committed).
    pub fn write_trajectories(&self, id: &RunId, file: &TrajectoryFile) -> Result<(), StoreError> {
        let bytes = serde_json::to_vec(file).expect("trajectories always serialise");
        write_atomic(&self.trajectories_path(id), &bytes).map_err(StoreError::from)
    }

    /// A run's trajectories, or `None` if it has none (mock, failed or older runs).
    pub fn read_trajectories(&self, id: &RunId) -> Result<Option<TrajectoryFile>, StoreError> {
        read_json_if_present(self.trajectories_path(id))
    }

    pub fn write_spec(&self, id: &RunId, spec: &crate::spec::RunSpec) -> Result<(), StoreError> {
        let path = self.run_dir(id).join("spec.json");
        atomic::write_atomic_unsynced(
            &path,
            &serde_json::to_vec_pretty(spec).expect("a spec always serialises"),
        )
        .map_err(StoreError::from)
    }
}

/// The lines of a history up to the first that does not parse as JSON, with their values.
fn history_lines(text: &str) -> Vec<(&str, serde_json::Value)> {
    text.lines()
        .filter(|line| !line.trim().is_empty())
        .map_while(|line| serde_json::from_str(line).ok().map(|value| (line, value)))
        .collect()
}

/// Creates each folder (in order, parents first) that is not there, refusing one that is a
/// symbolic link or not a folder before anything is created through it: whatever is written
/// there would land outside the results directory, where someone else may have pointed it.
pub(crate) fn create_own_folders(folders: &[&Path]) -> Result<(), StoreError> {
    for path in folders {
        match fs::symlink_metadata(path) {
            Ok(meta) if meta.is_dir() => {}
            Ok(_) => {
                return Err(StoreError::Unsafe {
                    path: path.to_path_buf(),
                    message: "is a symbolic link (or not a folder); expected a folder inside the \
                              results directory"
                        .into(),
                });
            }
            Err(e) if e.kind() == io::ErrorKind::NotFound => {
                modes::create_dir(path).map_err(io_error("create", path))?;
            }
            Err(e) => return Err(io_error("inspect", path)(e)),
        }
    }
    Ok(())
}

/// Opens (creating) a lock file and takes its lock: the file, or `None` while another holds
/// it. `what` names the file in errors ("open the attempt lock").
pub(crate) fn try_lock(path: &Path, what: &'static str) -> Result<Option<File>, StoreError> {
    let file = modes::open_options()
        .create(true)
        .truncate(false)
        .write(true)
        .open(path)
        .map_err(io_error(what, path))?;
    match file.try_lock() {
        Ok(()) => Ok(Some(file)),
        Err(fs::TryLockError::WouldBlock) => Ok(None),
        Err(fs::TryLockError::Error(e)) => Err(StoreError::Io {
            action: "lock",
            path: path.to_path_buf(),
            source: e,
        }),
    }
}

/// Moves a committed file aside into `folder` as `<stem>-N.json` (the first free N; a hard
/// link never overwrites, even against a racer). Returns false if there was no file.
pub(crate) fn retire_file(file: &Path, folder: &Path, stem: &str) -> Result<bool, StoreError> {
    if !file.exists() {
        return Ok(false);
    }
    modes::create_dir_all(folder).map_err(io_error("create", folder))?;
    for n in 1.. {
        let target = folder.join(format!("{stem}-{n}.json"));
        match fs::hard_link(file, &target) {
            Ok(()) => break,
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(io_error("keep the superseded file", &target)(e)),
        }
    }
    fs::remove_file(file).map_err(io_error("retire", file))?;
    Ok(true)
}

/// Removes a file; a file that is not there is not an error.
pub(crate) fn remove_if_present(path: &Path) -> Result<(), StoreError> {
    match fs::remove_file(path) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(StoreError::Io {
            action: "remove",
            path: path.to_path_buf(),
            source: e,
        }),
    }
}
