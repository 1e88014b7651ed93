//! The training engine under faults: killed and stopped runs resume to the same result,
//! corrupt checkpoints fall back, NaNs diverge, budgets time out, schedules follow their rule.

use crate::common::{TINY_GRID, ctin_exp, ctin_exp_command, stderr, write};
use ctin_exp::plan::RunId;
use ctin_exp::store::{ResultsDir, RunRecord, RunStatus};
use ctin_exp::train::checkpoint::{self, Checkpoint, Progress};
use ctin_exp::train::schedule::LrSchedule;
use ctin_exp::train::{EarlyStopping, StopDecision};
use std::path::Path;
use std::time::{Duration, Instant};

/// One run of `model` with epochs long enough (fifty batches) to be interrupted in the middle
/// of one, and a plateau schedule whose state the checkpoints must carry.
fn resumable_grid(name: &str, model: &str) -> String {
    TINY_GRID
        .replace("name: tiny", &format!("name: {name}"))
        .replace(
            "train: { epochs: 4, batch_size: 32, patience: 2 }",
            "train: { epochs: 5, batch_size: 16, patience: 5, lr_schedule: plateau, lr_patience: 1, max_windows_per_epoch: 800 }",
        )
        .replace("preprocess: { train_step: 20,", "preprocess: { train_step: 10,")
        .replace("model.name: [r_resnet, r_tcn]", &format!("model.name: [{model}]"))
}

/// The single committed result of a results directory.
fn only_result(results: &Path) -> RunRecord {
    let store = ResultsDir::new(results);
    let plan = store.read_plan().unwrap();
    assert_eq!(plan.runs.len(), 1);
    store
        .read_result(&plan.runs[0].id)
        .unwrap()
        .expect("a committed result")
}

fn history_lines(results: &Path) -> usize {
    let store = ResultsDir::new(results);
    store.history_epochs(&store.read_plan().unwrap().runs[0].id)
}

/// Starts `ctin-exp run grid` in `dir`, waits until the run has trained `epochs` epochs, sends
/// `signal`, and returns the process's exit status.
fn interrupt_after(
    dir: &Path,
    grid: &Path,
    epochs: usize,
    signal: i32,
) -> std::process::ExitStatus {
    let mut child = ctin_exp_command(dir, &["run", grid.to_str().unwrap()])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let results = dir.join("results").join(grid.file_stem().unwrap());
    let deadline = Instant::now() + Duration::from_secs(300);
    while !(results.join("plan.json").exists() && history_lines(&results) >= epochs) {
        assert!(
            Instant::now() < deadline,
            "the run never reached epoch {epochs}"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before epoch {epochs}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // Into the next epoch, not at its boundary.
    std::thread::sleep(Duration::from_millis(150));
    let pid = child.id() as i32;
    // SAFETY-free: `kill` from the standard tool, so no libc binding is needed.
    let status = std::process::Command::new("kill")
        .args([format!("-{signal}"), pid.to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    child.wait().unwrap()
}

#[test]
fn killed_and_stopped_runs_resume_to_the_uninterrupted_result() {
    resumes_to_the_uninterrupted_result("r_tcn");
}

#[test]
fn a_network_with_running_statistics_resumes_to_the_uninterrupted_result() {
    // R-ResNet's batch norms carry running statistics beside the weights: a resumed run must
    // continue from its own, not the best epoch's (burn loads records in place into state a
    // module shares with its clones).
    resumes_to_the_uninterrupted_result("r_resnet");
}

/// SIGKILL, then SIGTERM, then a finishing attempt of one run of `model`: the same epochs,
/// history and metrics as the same run uninterrupted.
fn resumes_to_the_uninterrupted_result(model: &str) {
    // The reference: the same run, never interrupted.
    let reference_dir = tempfile::tempdir().unwrap();
    let grid = write(
        reference_dir.path(),
        "resume.yaml",
        &resumable_grid("resume", model),
    );
    let output = ctin_exp(reference_dir.path(), &["run", grid.to_str().unwrap()]);
    assert!(output.status.success(), "{}", stderr(&output));
    let reference = only_result(&reference_dir.path().join("results/resume"));
    assert_eq!(reference.status, RunStatus::Completed);
    let reference_history = std::fs::read_to_string(reference_dir.path().join(format!(
        "results/resume/runs/{}/history.jsonl",
        reference.run_id
    )))
    .unwrap();

    // SIGKILL after epoch 2 (its checkpoint written), then SIGTERM after epoch 3 of the resumed
    // attempt, then an attempt that finishes.
    let dir = tempfile::tempdir().unwrap();
    let grid = write(dir.path(), "resume.yaml", &resumable_grid("resume", model));
    let killed = interrupt_after(dir.path(), &grid, 2, 9);
    assert!(!killed.success());
    let results = dir.path().join("results/resume");
    let store = ResultsDir::new(&results);
    let id = store.read_plan().unwrap().runs[0].id.clone();
    // The killed driver's run process sees its stdin close, checkpoints and stops: wait for it
    // to let go of the run.
    let deadline = Instant::now() + Duration::from_secs(120);
    while store.state(&id).unwrap() == ctin_exp::store::RunState::Running {
        assert!(Instant::now() < deadline, "the orphaned run never stopped");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        store.read_result(&id).unwrap().is_none(),
        "nothing committed by the killed run"
    );
    assert!(store.checkpoint_path(&id).exists());

    let stopped = interrupt_after(dir.path(), &grid, 3, 15);
    assert_eq!(
        stopped.code(),
        Some(5),
        "SIGTERM exits with the documented code"
    );
    assert!(store.read_result(&id).unwrap().is_none());
    let bytes = std::fs::read(store.checkpoint_path(&id)).unwrap();
    let progress = Checkpoint::decode(&bytes, &id).unwrap().progress;
    eprintln!(
        "stopped after epoch {}, batch {}",
        progress.epochs_done, progress.batches_done
    );
    assert!(progress.epochs_done >= 3);

    let output = ctin_exp(dir.path(), &["run", grid.to_str().unwrap()]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("resumed from its checkpoint"),
        "{}",
        stderr(&output)
    );
    let resumed = only_result(&results);
    assert_eq!(resumed.status, RunStatus::Completed);
    assert_eq!(
        (resumed.epochs, resumed.best_epoch, resumed.best_val_loss),
        (
            reference.epochs,
            reference.best_epoch,
            reference.best_val_loss
        )
    );
    let metrics = |r: &RunRecord| r.sequences.iter().map(|s| s.metrics).collect::<Vec<_>>();
    assert_eq!(
        metrics(&resumed),
        metrics(&reference),
        "the same final metrics"
    );
    // The same history too, epoch by epoch (the epochs after a checkpoint trained once).
    let history = std::fs::read_to_string(store.history_path(&id)).unwrap();
    let losses = |text: &str| -> Vec<(f64, f64, f64)> {
        text.lines()
            .map(|l| {
                let v: serde_json::Value = serde_json::from_str(l).unwrap();
                (
                    v["train_loss"].as_f64().unwrap(),
                    v["val_loss"].as_f64().unwrap(),
                    v["lr"].as_f64().unwrap(),
                )
            })
            .collect()
    };
    assert_eq!(losses(&history), losses(&reference_history));
    // Committed: the checkpoints are gone, the evaluated weights kept.
    assert!(!store.checkpoint_path(&id).exists() && !store.previous_checkpoint_path(&id).exists());
    assert!(store.model_path(&id).exists());
}

/// A checkpoint as the trainer writes it, with recognisable contents.
fn sample_checkpoint(run: &str, epochs_done: usize) -> Checkpoint {
    let grid = ctin_exp::spec::Grid::parse(Path::new("g.yaml"), "name: g\n".into()).unwrap();
    let spec = grid.resolve(&[], 0).unwrap();
    Checkpoint {
        progress: Progress {
            run_id: run.into(),
            epochs_done,
            batches_done: 7,
            partial_loss_sum: 1.5,
            partial_windows: 70,
            stopper: EarlyStopping::new(3, 0.0),
            schedule: LrSchedule::new(&spec.train),
            best_epoch: Some(epochs_done),
            best_val_loss: Some(0.25),
            train_seconds: 12.0,
            sections: [0; 3],
        },
        weights: vec![1; 100],
        optimizer: vec![2; 50],
        best_weights: vec![3; 100],
    }
}

#[test]
fn a_corrupt_checkpoint_falls_back_to_the_previous_one() {
    let dir = tempfile::tempdir().unwrap();
    let store = ResultsDir::new(dir.path());
    let id = RunId("00000000000000aa".into());
    checkpoint::save(&store, &sample_checkpoint(&id.0, 2)).unwrap();
    checkpoint::save(&store, &sample_checkpoint(&id.0, 3)).unwrap();
    let (latest, notes) = checkpoint::load_latest(&store, &id, Ok);
    assert_eq!(latest.unwrap().progress.epochs_done, 3);
    assert!(notes.is_empty());
    // Round trip: what was written is what is read.
    let (read, _) = checkpoint::load_latest(&store, &id, Ok);
    let mut expected = sample_checkpoint(&id.0, 3);
    expected.progress.sections = [100, 50, 100];
    assert_eq!(read.unwrap(), expected);

    // One flipped byte in the latest: the previous one is used, and the note says why.
    let path = store.checkpoint_path(&id);
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[40] ^= 0xff;
    std::fs::write(&path, &bytes).unwrap();
    let (fallback, notes) = checkpoint::load_latest(&store, &id, Ok);
    assert_eq!(fallback.unwrap().progress.epochs_done, 2);
    assert!(notes[0].contains("checksum mismatch"), "{notes:?}");
    // A truncated one, likewise; and a checkpoint of another run is refused.
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    assert_eq!(
        checkpoint::load_latest(&store, &id, Ok)
            .0
            .unwrap()
            .progress
            .epochs_done,
        2
    );
    let other = sample_checkpoint("00000000000000bb", 5).encode();
    let error = Checkpoint::decode(&other, &id).unwrap_err().to_string();
    assert!(error.contains("belongs to run 00000000000000bb"), "{error}");
    // The caller's own check (weights that do not fit) passes a checkpoint over too.
    let (none, notes) = checkpoint::load_latest(&store, &id, |_| {
        Err::<(), _>(checkpoint::CheckpointError::Weights(
            ctin_exp::model::WeightsError::Mismatch("a missing layer".into()),
        ))
    });
    assert!(none.is_none() && notes.len() == 2, "{notes:?}");
}

#[test]
fn a_nan_in_the_data_diverges_the_run_and_the_sweep_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write(
        dir.path(),
        "nan.yaml",
        &TINY_GRID.replace("name: tiny", "name: nan"),
    );
    // Batch 1 of epoch 2 of every run is poisoned; r_resnet's and r_tcn's both diverge there,
    // and the sweep still runs both to a result.
    let output = ctin_exp_command(dir.path(), &["run", grid.to_str().unwrap()])
        .env("CTIN_EXP_INJECT_NAN", "2:1")
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(3), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("2 diverged"),
        "{}",
        stderr(&output)
    );
    let store = ResultsDir::new(dir.path().join("results/nan"));
    for run in store.read_plan().unwrap().runs {
        let record = store.read_result(&run.id).unwrap().unwrap();
        assert_eq!(record.status, RunStatus::Diverged);
        assert_eq!(record.epochs, 2);
        let message = record.message.unwrap();
        assert!(
            message.contains("at epoch 2, batch 2") && message.contains("NaN"),
            "{message}"
        );
    }
    // Diverged is a result: a rerun does not retry it.
    let rerun = ctin_exp(dir.path(), &["run", grid.to_str().unwrap()]);
    assert!(
        stderr(&rerun).contains("2 already done, 0 to run"),
        "{}",
        stderr(&rerun)
    );
}

#[test]
fn a_wall_time_budget_ends_the_run_as_timed_out_with_its_best_epoch_evaluated() {
    let dir = tempfile::tempdir().unwrap();
    // Patience as long as the epochs: the budget, not early stopping, must end the run however
    // fast the machine trains (at patience 5 a Zen 5 EPYC stopped early, at epoch 7, in 3.8 s).
    let text = resumable_grid("budget", "r_tcn")
        .replace(
            "train: { epochs: 5,",
            "train: { max_wall_s: 4.0, epochs: 1000,",
        )
        .replace(", patience: 5,", ", patience: 1000,");
    assert!(text.contains("patience: 1000,"), "{text}");
    let grid = write(dir.path(), "budget.yaml", &text);
    let output = ctin_exp(dir.path(), &["run", grid.to_str().unwrap()]);
    assert_eq!(output.status.code(), Some(3), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("1 timed out"),
        "{}",
        stderr(&output)
    );
    let record = only_result(&dir.path().join("results/budget"));
    assert_eq!(record.status, RunStatus::TimedOut);
    assert!(
        record
            .message
            .as_deref()
            .unwrap()
            .contains("wall-time budget of 4 s")
    );
    assert!(record.epochs < 1000);
    let html = std::fs::read_to_string(dir.path().join("reports/budget/index.html")).unwrap();
    assert!(html.contains("ran out of their wall-time budget"));
    // Training stops at the first batch past the budget (evaluation comes after it).
    assert!(record.train_seconds < 4.0 + 3.0, "{}", record.train_seconds);
    if record.best_epoch.is_some() {
        assert!(!record.sequences.is_empty());
        assert!(record.sequences.iter().all(|s| s.metrics.ate.is_finite()));
    } else {
        // Only a machine too loaded to finish one epoch in 4 s gets here.
        assert!(record.message.unwrap().contains("no epoch finished"));
    }
}

#[test]
fn early_stopping_waits_out_its_warm_up() {
    use StopDecision::{Continue as C, Improved as I, Stop as S};
    // (patience, min_epochs, losses, expected decisions)
    let cases: &[(usize, usize, &[f64], &[StopDecision])] = &[
        (1, 0, &[1.0, 1.1, 1.2], &[I, S, S]),
        (1, 3, &[1.0, 1.1, 1.2], &[I, C, S]),
        (1, 4, &[1.0, 1.1, 0.9, 1.0], &[I, C, I, S]),
        (2, 5, &[1.0, 1.1, 1.2, 1.3, 1.4, 1.5], &[I, C, C, C, S, S]),
    ];
    for (patience, min_epochs, losses, expected) in cases {
        let mut stopper = EarlyStopping::new(*patience, 0.0).with_min_epochs(*min_epochs);
        let decisions: Vec<StopDecision> = losses.iter().map(|&l| stopper.update(l)).collect();
        assert_eq!(
            &decisions, expected,
            "patience {patience}, warm-up {min_epochs}, {losses:?}"
        );
    }
}

#[test]
fn learning_rate_schedules_follow_their_rules() {
    let spec = |extra: &str| {
        let text = format!("name: g\nbase: {{ train: {{ lr: 0.01, epochs: 10, {extra} }} }}\n");
        ctin_exp::spec::Grid::parse(Path::new("g.yaml"), text)
            .unwrap()
            .resolve(&[], 0)
            .unwrap()
            .train
    };
    let constant = LrSchedule::new(&spec("lr_schedule: constant"));
    assert_eq!((constant.lr(1), constant.lr(10)), (0.01, 0.01));
    let cosine = LrSchedule::new(&spec("lr_schedule: cosine, lr_min: 0.001"));
    assert!((cosine.lr(1) - 0.01).abs() < 1e-12);
    assert!(
        (cosine.lr(6) - 0.0055).abs() < 1e-12,
        "halfway: {}",
        cosine.lr(6)
    );
    assert!(cosine.lr(10) > 0.001 && cosine.lr(10) < cosine.lr(9));
    // Plateau: more than `lr_patience` epochs without a relative improvement of 1e-4 → × factor.
    let mut plateau = LrSchedule::new(&spec(
        "lr_schedule: plateau, lr_patience: 2, lr_factor: 0.5",
    ));
    let mut rates = Vec::new();
    for loss in [1.0, 0.9, 0.89999, 0.9, 0.95, 0.8, 0.8, 0.8, 0.8] {
        rates.push(plateau.lr(1));
        plateau.after_epoch(loss);
    }
    rates.push(plateau.lr(1));
    assert_eq!(
        rates,
        [
            0.01, 0.01, 0.01, 0.01, 0.01, 0.005, 0.005, 0.005, 0.005, 0.0025
        ]
    );
    let error = ctin_exp::spec::Grid::parse(
        Path::new("g.yaml"),
        "name: g\nbase: { train: { lr_factor: 1.5 } }\n".into(),
    )
    .and_then(|g| ctin_exp::plan::expand(&g))
    .unwrap_err()
    .to_string();
    assert!(
        error.contains("train.lr_factor") && error.contains("(0, 1)"),
        "{error}"
    );
}
