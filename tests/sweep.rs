//! Sweeps that lose nothing: run processes killed and retried, the driver killed and restarted,
//! timeouts, fail-fast, reruns and ordering, all through the command line.

use crate::common::{TINY_GRID, ctin_exp, ctin_exp_command, stderr, stdout, write};
use ctin_exp::store::{ResultsDir, RunStatus};
use std::path::Path;
use std::time::{Duration, Instant};

/// Tiny R-TCN runs with epochs of fifty batches, three seeds.
pub fn chaos_grid(name: &str) -> String {
    TINY_GRID
        .replace("name: tiny", &format!("name: {name}"))
        .replace(
            "train: { epochs: 4, batch_size: 32, patience: 2 }",
            "train: { epochs: 4, batch_size: 16, patience: 4, max_windows_per_epoch: 800 }",
        )
        .replace(
            "preprocess: { train_step: 20,",
            "preprocess: { train_step: 10,",
        )
        .replace("model.name: [r_resnet, r_tcn]", "model.name: [r_tcn]")
        .replace("seeds: [1]", "seeds: [1, 2, 3]")
}

fn events(results: &Path) -> String {
    std::fs::read_to_string(results.join("events.jsonl")).unwrap_or_default()
}

/// Waits (up to 5 minutes) for `ready`, failing early if `child` ends.
fn wait_for(child: &mut std::process::Child, what: &str, mut ready: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(300);
    while !ready() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        assert!(
            child.try_wait().unwrap().is_none(),
            "the sweep ended before {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The pid a running run's heartbeat names (its `run-one` process).
pub fn run_pid(store: &ResultsDir, id: &ctin_exp::plan::RunId) -> Option<u32> {
    let text = std::fs::read_to_string(store.heartbeat_path(id)).ok()?;
    let value: serde_json::Value = serde_json::from_str(&text).ok()?;
    value["pid"].as_u64().map(|p| p as u32)
}

pub fn kill(signal: &str, pid: u32) {
    let status = std::process::Command::new("kill")
        .args([signal, &pid.to_string()])
        .status()
        .unwrap();
    assert!(status.success(), "kill {signal} {pid}");
}

/// The RunIds of a results directory's plan, in plan order.
pub fn planned_ids(store: &ResultsDir) -> Vec<ctin_exp::plan::RunId> {
    store
        .read_plan()
        .unwrap()
        .runs
        .into_iter()
        .map(|r| r.id)
        .collect()
}

/// Every file of a report folder, by name.
pub fn report_files(dir: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let path = e.unwrap().path();
            (
                path.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&path).unwrap(),
            )
        })
        .collect()
}

/// The report of `dir/results/chaos` rendered without timings into `dir/out`, file by file.
pub fn timeless_report(dir: &Path, out: &str) -> std::collections::BTreeMap<String, Vec<u8>> {
    let rendered = ctin_exp(
        dir,
        &["report", "results/chaos", "--out", out, "--without-timings"],
    );
    assert!(rendered.status.success(), "{}", stderr(&rendered));
    report_files(&dir.join(out))
}

/// The chaos grid `grid` swept by local processes, never interrupted: its timeless report.
/// The grid is named by a relative path, as the report names it and both sweeps must agree.
pub fn reference_report(grid: &str) -> std::collections::BTreeMap<String, Vec<u8>> {
    let reference = tempfile::tempdir().unwrap();
    write(reference.path(), "chaos.yaml", grid);
    let output = ctin_exp(reference.path(), &["run", "chaos.yaml", "--jobs", "2"]);
    assert!(output.status.success(), "{}", stderr(&output));
    timeless_report(reference.path(), "clean")
}

/// The same files with the same bytes, naming the first file that differs.
pub fn assert_same_report(
    clean: &std::collections::BTreeMap<String, Vec<u8>>,
    after: &std::collections::BTreeMap<String, Vec<u8>>,
) {
    assert_eq!(
        clean.keys().collect::<Vec<_>>(),
        after.keys().collect::<Vec<_>>()
    );
    for (name, bytes) in clean {
        assert!(
            bytes == &after[name],
            "{name} differs from the uninterrupted sweep's:\n{}\n---\n{}",
            String::from_utf8_lossy(bytes),
            String::from_utf8_lossy(&after[name])
        );
    }
}

#[test]
fn chaos_kill_runs_and_the_driver_then_restart_gives_the_uninterrupted_report() {
    let clean = reference_report(&chaos_grid("chaos"));

    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "chaos.yaml", &chaos_grid("chaos"));
    let results = dir.path().join("results/chaos");
    let mut driver = ctin_exp_command(dir.path(), &["run", "chaos.yaml", "--jobs", "2"])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    wait_for(&mut driver, "the plan", || {
        results.join("plan.json").exists()
    });
    let store = ResultsDir::new(&results);
    let ids = planned_ids(&store);

    // 1. kill -9 one run's process once it has a checkpoint: the driver retries it, and the
    //    retry resumes from the checkpoint.
    let mut first = None;
    wait_for(&mut driver, "a checkpointed run", || {
        first = ids
            .iter()
            .find(|id| store.checkpoint_path(id).exists() && run_pid(&store, id).is_some())
            .cloned();
        first.is_some()
    });
    let first = first.unwrap();
    kill("-9", run_pid(&store, &first).unwrap());
    wait_for(&mut driver, "the retry", || {
        events(&results).contains("retrying from its checkpoint")
    });

    // 2. kill -9 another run's process mid-epoch and, at once, the driver.
    let mut second = None;
    wait_for(&mut driver, "a second run in its second epoch", || {
        second = ids
            .iter()
            .filter(|id| **id != first)
            .find(|id| {
                store.history_epochs(id) >= 1
                    && store.checkpoint_path(id).exists()
                    && store.read_result(id).unwrap().is_none()
            })
            .cloned();
        second.is_some()
    });
    let second = second.unwrap();
    if let Some(pid) = run_pid(&store, &second) {
        kill("-9", pid);
    }
    kill("-9", driver.id());
    driver.wait().unwrap();

    // 3. Restart: every run ends committed exactly once, and the report is the reference's.
    let output = ctin_exp(dir.path(), &["run", "chaos.yaml", "--jobs", "2"]);
    assert!(output.status.success(), "{}", stderr(&output));
    for id in &ids {
        let record = store.read_result(id).unwrap().unwrap();
        assert_eq!(record.status, RunStatus::Completed, "{id}");
        assert!(
            !store.run_dir(id).join("superseded").exists(),
            "committed once: {id}"
        );
    }
    let log = events(&results);
    assert!(
        log.lines()
            .any(|l| l.contains(&first.0) && l.contains("resumed from its checkpoint")),
        "the killed run resumed"
    );
    assert_same_report(&clean, &timeless_report(dir.path(), "after"));
}

#[test]
fn a_per_run_timeout_stops_the_run_and_rerun_failed_continues_it() {
    let dir = tempfile::tempdir().unwrap();
    let text = chaos_grid("timeout")
        .replace("seeds: [1, 2, 3]", "seeds: [1]")
        .replace(
            "epochs: 4, batch_size: 16, patience: 4,",
            "epochs: 30, batch_size: 16, patience: 30,",
        );
    let grid = write(dir.path(), "timeout.yaml", &text);
    let output = ctin_exp(
        dir.path(),
        &["run", grid.to_str().unwrap(), "--timeout", "3"],
    );
    assert_eq!(output.status.code(), Some(3), "{}", stderr(&output));
    let store = ResultsDir::new(dir.path().join("results/timeout"));
    let id = store.read_plan().unwrap().runs[0].id.clone();
    let record = store.read_result(&id).unwrap().unwrap();
    assert_eq!(record.status, RunStatus::TimedOut);
    assert!(record.message.unwrap().contains("per-run timeout of 3 s"));
    assert!(
        store.checkpoint_path(&id).exists(),
        "its checkpoint is kept"
    );

    let output = ctin_exp(
        dir.path(),
        &["run", grid.to_str().unwrap(), "--rerun-failed"],
    );
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("1 finished run(s) moved aside"),
        "{}",
        stderr(&output)
    );
    let record = store.read_result(&id).unwrap().unwrap();
    assert_eq!(record.status, RunStatus::Completed);
    assert!(store.run_dir(&id).join("superseded/result-1.json").exists());
    assert!(events(&dir.path().join("results/timeout")).contains("resumed from its checkpoint"));
}

#[test]
fn fail_fast_starts_no_run_after_a_divergence() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write(
        dir.path(),
        "ff.yaml",
        &TINY_GRID.replace("name: tiny", "name: ff"),
    );
    let output = ctin_exp_command(
        dir.path(),
        &["run", grid.to_str().unwrap(), "--jobs", "1", "--fail-fast"],
    )
    .env("CTIN_EXP_INJECT_NAN", "1:0")
    .output()
    .unwrap();
    assert_eq!(output.status.code(), Some(3), "{}", stderr(&output));
    let status = ctin_exp(dir.path(), &["status", "results/ff"]);
    let text = stdout(&status);
    assert!(
        text.contains("1 diverged") && text.contains("1 pending"),
        "{text}"
    );
}

#[test]
fn runs_start_cheapest_first_and_force_reruns_one_run_keeping_the_old_result() {
    let dir = tempfile::tempdir().unwrap();
    let text = TINY_GRID.replace("name: tiny", "name: order").replace(
        "model.name: [r_resnet, r_tcn]",
        "model.name: [ctin, r_resnet, sins]",
    );
    let grid = write(dir.path(), "order.yaml", &text);
    let grid = grid.to_str().unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec!["run", grid, "--executor", "mock", "--jobs", "1"];
        args.extend_from_slice(extra);
        let output = ctin_exp(dir.path(), &args);
        assert!(output.status.success(), "{}", stderr(&output));
        output
    };
    run(&["--order", "cheapest-first"]);
    let results = dir.path().join("results/order");
    let started: Vec<String> = events(&results)
        .lines()
        .filter(|l| l.contains("\"event\":\"started\""))
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["label"].as_str().unwrap().to_string()
        })
        .collect();
    assert_eq!(
        started,
        [
            "model.name=sins seed=1",
            "model.name=r_resnet seed=1",
            "model.name=ctin seed=1"
        ]
    );

    let second = run(&["--force", "r_resnet"]);
    assert!(
        stderr(&second).contains("1 finished run(s) moved aside"),
        "{}",
        stderr(&second)
    );
    let store = ResultsDir::new(&results);
    let plan = store.read_plan().unwrap();
    let resnet = plan
        .runs
        .iter()
        .find(|r| r.label.contains("r_resnet"))
        .unwrap();
    assert!(
        store
            .run_dir(&resnet.id)
            .join("superseded/result-1.json")
            .exists()
    );
    assert!(store.read_result(&resnet.id).unwrap().is_some());
    let unknown = ctin_exp(
        dir.path(),
        &["run", grid, "--executor", "mock", "--force", "nope"],
    );
    assert_eq!(unknown.status.code(), Some(2));
    assert!(
        stderr(&unknown).contains("matches no run"),
        "{}",
        stderr(&unknown)
    );
}

#[test]
fn run_one_is_idempotent_and_refuses_what_is_not_a_run_folder() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write(
        dir.path(),
        "one.yaml",
        &TINY_GRID.replace("name: tiny", "name: one"),
    );
    let output = ctin_exp(
        dir.path(),
        &["run", grid.to_str().unwrap(), "--executor", "mock"],
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let store = ResultsDir::new(dir.path().join("results/one"));
    let id = store.read_plan().unwrap().runs[0].id.clone();
    let before = std::fs::read(store.result_path(&id)).unwrap();
    // A second execution of a finished run (as Slurm may do) changes nothing.
    let again = ctin_exp(
        dir.path(),
        &["run-one", store.run_dir(&id).to_str().unwrap()],
    );
    assert!(again.status.success(), "{}", stderr(&again));
    assert!(
        stdout(&again).contains("\"event\":\"already_done\""),
        "{}",
        stdout(&again)
    );
    assert_eq!(std::fs::read(store.result_path(&id)).unwrap(), before);
    for bad in [
        "results/one",
        "results/one/runs/zzzz",
        "nowhere/runs/0123456789abcdef",
    ] {
        let output = ctin_exp(dir.path(), &["run-one", bad]);
        assert_eq!(output.status.code(), Some(2), "{bad}: {}", stderr(&output));
        let named = bad.split('/').next().unwrap();
        assert!(stderr(&output).contains(named), "{}", stderr(&output));
    }
}

#[test]
fn a_second_grid_pointed_at_a_sweeps_results_folder_is_refused_and_the_first_is_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let into_shared = |grid: &Path| {
        let grid = grid.to_str().unwrap();
        ctin_exp(
            dir.path(),
            &["run", grid, "--executor", "mock", "--results", "shared"],
        )
    };
    let first = write(dir.path(), "first.yaml", "name: first\n");
    let run = into_shared(&first);
    assert!(run.status.success(), "{}", stderr(&run));
    let plan_before = std::fs::read(dir.path().join("shared/plan.json")).unwrap();
    let refused = into_shared(&write(dir.path(), "second.yaml", "name: second\n"));
    assert_eq!(refused.status.code(), Some(2), "{}", stderr(&refused));
    assert!(
        stderr(&refused).contains("holds the sweep of grid `first`")
            && stderr(&refused).contains("--results"),
        "{}",
        stderr(&refused)
    );
    assert_eq!(
        std::fs::read(dir.path().join("shared/plan.json")).unwrap(),
        plan_before
    );
    // The same grid again (edited or not) goes on in its folder.
    let again = into_shared(&first);
    assert!(again.status.success(), "{}", stderr(&again));
}
