//! Fault injection: a full disk (a size-limited tmpfs) during a checkpoint and during the result
//! commit, a read-only results directory, and SIGTERM / SIGKILL at random points of a sweep.
//! Afterwards every finished run is intact and counted once, and the rest resume.
//!
//! The tmpfs tests need root (to mount); `.ci/run` sets `CTIN_EXP_FAULT_TESTS=1`, and then a
//! failed mount fails the test instead of skipping it. `CTIN_EXP_FAULT_TRIALS` (default 2) sets
//! the number of random kill trials; `CTIN_EXP_FAULT_SEED` replays one sequence of them.

use crate::common::{TINY_GRID, ctin_exp, ctin_exp_command, stderr, write};
use crate::sweep::{planned_ids, run_pid};
use ctin_exp::plan::RunId;
use ctin_exp::store::{ResultsDir, RunRecord, RunState, RunStatus};
use ctin_exp::train::checkpoint::Checkpoint;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// A tmpfs of a given size, unmounted on drop.
struct Tmpfs {
    dir: tempfile::TempDir,
}

impl Tmpfs {
    /// `None` (the test skips) where mounting is not possible and the tests were not asked for.
    fn mount(size: &str) -> Option<Tmpfs> {
        let dir = tempfile::tempdir().unwrap();
        let mounted = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir.path())
            .output();
        match mounted {
            Ok(output) if output.status.success() => Some(Tmpfs { dir }),
            other => {
                let why = match other {
                    Ok(output) => String::from_utf8_lossy(&output.stderr).into_owned(),
                    Err(e) => e.to_string(),
                };
                assert!(
                    std::env::var("CTIN_EXP_FAULT_TESTS").as_deref() != Ok("1"),
                    "CTIN_EXP_FAULT_TESTS=1 but a tmpfs cannot be mounted (needs root): {why}"
                );
                eprintln!("skipped: cannot mount a tmpfs ({why}); CI runs this as root");
                None
            }
        }
    }

    fn path(&self) -> &Path {
        self.dir.path()
    }

    fn remount(&self, options: &str) {
        let status = Command::new("mount")
            .args(["-o", &format!("remount,{options}")])
            .arg(self.path())
            .status()
            .unwrap();
        assert!(status.success(), "remount {options}");
    }

    /// Fills the filesystem to the last byte; returns the filler file (delete it to free space).
    fn fill(&self) -> PathBuf {
        use std::io::Write;
        let filler = self.path().join("filler");
        let mut file = std::fs::File::create(&filler).unwrap();
        let block = vec![0u8; 4096];
        while file.write_all(&block).is_ok() {}
        while file.write_all(&[0]).is_ok() {}
        filler
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(self.path()).status();
    }
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> std::collections::BTreeMap<PathBuf, Vec<u8>> {
    let mut files = std::collections::BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(folder) = stack.pop() {
        for entry in std::fs::read_dir(&folder).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                files.insert(path.clone(), std::fs::read(&path).unwrap());
            }
        }
    }
    files
}

fn temp_files(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .map(|e| e.unwrap().path())
                .filter(|p| p.to_string_lossy().contains(".tmp."))
                .collect()
        })
        .unwrap_or_default()
}

fn sample_record(id: &RunId) -> RunRecord {
    let grid = ctin_exp::spec::Grid::parse(Path::new("t.yaml"), TINY_GRID.into()).unwrap();
    let plan = ctin_exp::plan::expand(&grid).unwrap();
    let mut run = plan.runs[0].clone();
    run.id = id.clone();
    RunRecord::for_run(&run, "test", RunStatus::Completed)
}

fn sample_checkpoint(id: &RunId, epochs_done: usize, weights: usize) -> Checkpoint {
    let grid = ctin_exp::spec::Grid::parse(Path::new("t.yaml"), TINY_GRID.into()).unwrap();
    let plan = ctin_exp::plan::expand(&grid).unwrap();
    Checkpoint {
        progress: ctin_exp::train::checkpoint::Progress {
            run_id: id.0.clone(),
            epochs_done,
            batches_done: 0,
            partial_loss_sum: 0.0,
            partial_windows: 0,
            stopper: ctin_exp::train::EarlyStopping::new(2, 0.0),
            schedule: ctin_exp::train::schedule::LrSchedule::new(&plan.runs[0].spec.train),
            best_epoch: None,
            best_val_loss: None,
            train_seconds: 0.0,
            sections: [0; 3],
        },
        weights: vec![epochs_done as u8; weights],
        optimizer: vec![1; 16],
        best_weights: Vec::new(),
    }
}

#[test]
fn a_full_disk_fails_the_checkpoint_and_the_commit_cleanly_and_both_succeed_once_freed() {
    let Some(fs) = Tmpfs::mount("512k") else {
        return;
    };
    let store = ResultsDir::new(fs.path().join("results"));
    let id = RunId("0123456789abcdef".into());
    assert!(store.begin_attempt(&id).unwrap().is_some());
    let first = sample_checkpoint(&id, 1, 64 * 1024);
    store.write_checkpoint(&id, &first.encode()).unwrap();

    let filler = fs.fill();
    let second = sample_checkpoint(&id, 2, 64 * 1024);
    let error = store.write_checkpoint(&id, &second.encode()).unwrap_err();
    let message = error.to_string();
    assert!(message.contains("No space left on device"), "{message}");
    assert!(
        message.contains("checkpoint"),
        "the error names the file: {message}"
    );
    // The last good checkpoint is still whole and is the one resume reads.
    let (restored, notes) =
        ctin_exp::train::checkpoint::load_latest(&store, &id, |c| Ok(c.progress.epochs_done));
    assert_eq!(restored, Some(1), "{notes:?}");
    assert_eq!(temp_files(&store.run_dir(&id)), Vec::<PathBuf>::new());

    // The result commit on the full disk: an error, no result, nothing half-written.
    let record = sample_record(&id);
    let error = store.commit_result(&record).unwrap_err().to_string();
    assert!(
        error.contains("No space left on device") && error.contains("result.json"),
        "{error}"
    );
    assert!(!store.result_path(&id).exists());
    assert_ne!(
        store.state(&id).unwrap(),
        RunState::Done(RunStatus::Completed)
    );
    assert_eq!(temp_files(&store.run_dir(&id)), Vec::<PathBuf>::new());

    // Space again: both succeed, and the result counts once.
    std::fs::remove_file(filler).unwrap();
    store.write_checkpoint(&id, &second.encode()).unwrap();
    assert!(store.commit_result(&record).unwrap());
    assert!(
        !store.commit_result(&record).unwrap(),
        "a second commit writes nothing"
    );
    assert_eq!(store.read_result(&id).unwrap(), Some(record));
}

/// A tiny sweep whose runs take long enough to be caught in the middle.
fn slow_grid(name: &str) -> String {
    TINY_GRID
        .replace("name: tiny", &format!("name: {name}"))
        .replace("epochs: 4", "epochs: 6")
        .replace("patience: 2", "patience: 6")
}

/// Each planned run has exactly one committed, completed result and a history of exactly its
/// epochs, in order; no temporary file is left behind.
fn assert_every_run_finished_once(store: &ResultsDir) -> Vec<RunRecord> {
    let mut records = Vec::new();
    for id in planned_ids(store) {
        let record = store
            .read_result(&id)
            .unwrap()
            .unwrap_or_else(|| panic!("{id} has no result"));
        assert_eq!(
            record.status,
            RunStatus::Completed,
            "{id}: {:?}",
            record.message
        );
        let epochs: Vec<u64> = store
            .read_history(&id)
            .unwrap()
            .iter()
            .map(|line| line["epoch"].as_u64().unwrap())
            .collect();
        let expected: Vec<u64> = (1..=record.epochs as u64).collect();
        assert_eq!(epochs, expected, "{id}: each epoch once, in order");
        assert_eq!(
            temp_files(&store.run_dir(&id)),
            Vec::<PathBuf>::new(),
            "{id}"
        );
        // Resumed, not failed and run again: no result was ever moved aside.
        assert!(
            !store.run_dir(&id).join("superseded").exists(),
            "{id} was rerun"
        );
        records.push(record);
    }
    records
}

#[test]
fn a_disk_that_fills_during_a_sweep_loses_nothing_and_the_sweep_resumes_once_freed() {
    let Some(fs) = Tmpfs::mount("64m") else {
        return;
    };
    let dir = fs.path();
    write(dir, "g.yaml", &slow_grid("full"));
    let mut child = ctin_exp_command(dir, &["run", "g.yaml"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let store = ResultsDir::new(dir.join("results/full"));
    let deadline = Instant::now() + Duration::from_secs(300);
    while !(store.plan_path().exists()
        && planned_ids(&store)
            .iter()
            .any(|id| store.checkpoint_path(id).exists()))
    {
        assert!(Instant::now() < deadline, "no checkpoint was written");
        assert!(child.try_wait().unwrap().is_none(), "the sweep ended early");
        std::thread::sleep(Duration::from_millis(20));
    }
    let filler = fs.fill();
    let output = child.wait_with_output().unwrap();
    let message = stderr(&output);
    assert_eq!(
        output.status.code(),
        Some(3),
        "runs without a result exit 3: {message}"
    );
    assert!(message.contains("No space left on device"), "{message}");
    assert!(
        message.contains("result not committed, the run stays pending"),
        "{message}"
    );
    assert!(
        message.contains("warning: failed to render the report"),
        "{message}"
    );

    std::fs::remove_file(filler).unwrap();
    let output = ctin_exp(dir, &["run", "g.yaml"]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert_every_run_finished_once(&store);
}

#[test]
fn a_read_only_results_directory_is_refused_by_run_and_still_reported() {
    let Some(fs) = Tmpfs::mount("16m") else {
        return;
    };
    let dir = fs.path();
    write(dir, "g.yaml", TINY_GRID);
    let done = ctin_exp(dir, &["run", "g.yaml", "--executor", "mock"]);
    assert!(done.status.success(), "{}", stderr(&done));
    let before = snapshot(&dir.join("results/tiny"));
    fs.remount("ro");
    let elsewhere = tempfile::tempdir().unwrap();
    let grid = elsewhere.path().join("g.yaml");
    std::fs::copy(dir.join("g.yaml"), &grid).unwrap();
    let results = dir.join("results/tiny");
    let run = ctin_exp(
        elsewhere.path(),
        &[
            "run",
            "g.yaml",
            "--executor",
            "mock",
            "--results",
            results.to_str().unwrap(),
        ],
    );
    let message = stderr(&run);
    assert_eq!(run.status.code(), Some(1), "{message}");
    assert!(message.contains("Read-only file system"), "{message}");
    assert!(
        message.contains(&results.display().to_string()),
        "names the folder: {message}"
    );
    for args in [
        vec!["status", results.to_str().unwrap()],
        vec!["report", results.to_str().unwrap(), "--out", "r"],
    ] {
        let output = ctin_exp(elsewhere.path(), &args);
        assert!(output.status.success(), "{args:?}: {}", stderr(&output));
    }
    assert!(elsewhere.path().join("r/index.html").is_file());
    fs.remount("rw");
    assert!(snapshot(&results) == before, "nothing changed");
}

fn trials() -> usize {
    std::env::var("CTIN_EXP_FAULT_TRIALS")
        .map(|t| t.parse().expect("CTIN_EXP_FAULT_TRIALS is a count"))
        .unwrap_or(2)
}

/// Metrics of each run, by run id, to compare an interrupted sweep with an uninterrupted one.
fn outcomes(records: &[RunRecord]) -> Vec<(RunId, usize, Vec<String>)> {
    let mut rows: Vec<_> = records
        .iter()
        .map(|r| {
            let metrics = r
                .sequences
                .iter()
                .map(|s| format!("{:?}", s.metrics))
                .collect();
            (r.run_id.clone(), r.epochs, metrics)
        })
        .collect();
    rows.sort();
    rows
}

#[test]
fn sigterm_and_sigkill_at_random_points_never_lose_or_double_count_a_run() {
    let seed = std::env::var("CTIN_EXP_FAULT_SEED")
        .map(|s| s.parse().expect("CTIN_EXP_FAULT_SEED is an integer"))
        .unwrap_or_else(|_| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_secs()
        });
    eprintln!("kill trials: seed {seed} (CTIN_EXP_FAULT_SEED replays them)");
    let mut rng = StdRng::seed_from_u64(seed);

    let reference_dir = tempfile::tempdir().unwrap();
    write(reference_dir.path(), "g.yaml", &slow_grid("chaos"));
    let reference = ctin_exp(reference_dir.path(), &["run", "g.yaml", "--jobs", "2"]);
    assert!(reference.status.success(), "{}", stderr(&reference));
    let reference = assert_every_run_finished_once(&ResultsDir::new(
        reference_dir.path().join("results/chaos"),
    ));

    let mut log = Vec::new();
    let mut signals = 0;
    for trial in 0..trials() {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "g.yaml", &slow_grid("chaos"));
        let store = ResultsDir::new(dir.path().join("results/chaos"));
        for interruption in 0..rng.random_range(1..=3) {
            let finished = store.plan_path().exists()
                && planned_ids(&store)
                    .iter()
                    .all(|id| store.read_result(id).unwrap().is_some());
            if finished {
                break; // nothing left to interrupt
            }
            let mut driver = ctin_exp_command(dir.path(), &["run", "g.yaml", "--jobs", "2"])
                .stderr(std::process::Stdio::null())
                .spawn()
                .unwrap();
            let wait = Duration::from_millis(rng.random_range(100..2500));
            let signal = if rng.random_bool(0.5) {
                "-KILL"
            } else {
                "-TERM"
            };
            let at_driver = rng.random_bool(0.5);
            std::thread::sleep(wait);
            // The driver, or a run in flight (the driver when none is yet).
            let run = (!at_driver && store.plan_path().exists())
                .then(|| {
                    planned_ids(&store)
                        .into_iter()
                        .filter(|id| store.state(id).unwrap() == RunState::Running)
                        .filter_map(|id| run_pid(&store, &id).map(|pid| (id, pid)))
                        .collect::<Vec<_>>()
                })
                .filter(|running| !running.is_empty())
                .map(|running| running[rng.random_range(0..running.len())].clone());
            let (pid, whom) = match &run {
                Some((id, pid)) => (*pid, format!("run {id}")),
                None => (driver.id(), "the driver".to_string()),
            };
            let hit = driver.try_wait().unwrap().is_none()
                && Command::new("kill")
                    .args([signal, &pid.to_string()])
                    .status()
                    .is_ok_and(|s| s.success());
            let _ = driver.wait();
            signals += usize::from(hit);
            log.push(format!(
                "trial {trial}.{interruption}: {signal} to {whom} after {} ms{}",
                wait.as_millis(),
                if hit { "" } else { " (missed: it had ended)" }
            ));
            // A killed driver's runs notice their closed stdin, checkpoint and stop.
            let deadline = Instant::now() + Duration::from_secs(120);
            while planned_ids(&store)
                .iter()
                .any(|id| store.state(id).unwrap() == RunState::Running)
            {
                assert!(Instant::now() < deadline, "an orphaned run never stopped");
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        let finish = ctin_exp(dir.path(), &["run", "g.yaml", "--jobs", "2"]);
        assert!(finish.status.success(), "{log:?}: {}", stderr(&finish));
        let records = assert_every_run_finished_once(&store);
        assert_eq!(outcomes(&records), outcomes(&reference), "{log:?}");
    }
    eprintln!(
        "{} kill trials passed, {signals} signals delivered:\n{}",
        trials(),
        log.join("\n")
    );
}
