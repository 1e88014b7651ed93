//! The Slurm executor against a real Slurm. These tests run when `CTIN_EXP_SLURM_TESTS=1` (as
//! `.ci/run` sets after bringing up a single-node Slurm); asked for and Slurm missing, they fail.

use crate::common::{TINY_GRID, ctin_exp, ctin_exp_command, stderr, write};
use ctin_exp::store::{ResultsDir, RunStatus};
use std::time::{Duration, Instant};

/// True if the Slurm tests are asked for (and then Slurm must answer); false skips them.
fn slurm_asked_for() -> bool {
    if std::env::var("CTIN_EXP_SLURM_TESTS").as_deref() != Ok("1") {
        eprintln!("Slurm tests skipped: set CTIN_EXP_SLURM_TESTS=1 with a running Slurm");
        return false;
    }
    let sinfo = std::process::Command::new("sinfo")
        .arg("--noheader")
        .output();
    match sinfo {
        Ok(output) if output.status.success() => true,
        Ok(output) => panic!(
            "CTIN_EXP_SLURM_TESTS=1 but sinfo fails: {}",
            String::from_utf8_lossy(&output.stderr)
        ),
        Err(e) => panic!("CTIN_EXP_SLURM_TESTS=1 but there is no sinfo: {e}"),
    }
}

/// Everything the sweep's Slurm tasks wrote (`RESULTS/slurm/*.out`).
fn task_logs(results: &std::path::Path) -> String {
    std::fs::read_dir(results.join("slurm"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "out"))
        .map(|p| std::fs::read_to_string(p).unwrap())
        .collect()
}

fn assert_all_completed(store: &ResultsDir, ids: &[ctin_exp::plan::RunId]) {
    for id in ids {
        let record = store.read_result(id).unwrap().unwrap();
        assert_eq!(record.status, RunStatus::Completed, "{id}");
    }
}

fn small_grid(name: &str) -> String {
    TINY_GRID
        .replace("name: tiny", &format!("name: {name}"))
        .replace("model.name: [r_resnet, r_tcn]", "model.name: [r_tcn, sins]")
}

#[test]
fn slurm_runs_a_sweep_as_a_job_array_and_never_lets_a_shell_read_a_path() {
    if !slurm_asked_for() {
        return;
    }
    let root = tempfile::tempdir().unwrap();
    // A folder name, a cache folder and a grid value that a careless script would execute.
    let dir = root
        .path()
        .join("it's $(touch pwned) `touch pwned2`; touch pwned3");
    std::fs::create_dir_all(&dir).unwrap();
    // Absolute markers: wherever a shell ran it, the file would show up here.
    let root_text = root.path().display().to_string();
    let comment = format!(
        "--comment=$(touch {root_text}/pwned4); `touch {root_text}/pwned5` && touch {root_text}/pwned6 | x"
    );
    write(
        &dir,
        "g.yaml",
        &format!(
            "{}policy:\n  sbatch_args: ['{comment}']\n",
            small_grid("sl")
        ),
    );
    let cache = dir.join("cache $(touch pwned7);");
    let output = ctin_exp(
        &dir,
        &[
            "run",
            "g.yaml",
            "--executor",
            "slurm",
            "--cache-dir",
            cache.to_str().unwrap(),
        ],
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let message = stderr(&output);
    let job = message
        .split("submitted Slurm job array ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .unwrap_or_else(|| panic!("no job submitted: {message}"));
    // The grid value reached Slurm as one argument, unchanged.
    let shown = std::process::Command::new("scontrol")
        .args(["show", "job", job])
        .output()
        .unwrap();
    let shown = String::from_utf8_lossy(&shown.stdout);
    let literal = comment.trim_start_matches("--comment=");
    assert!(shown.contains(&format!("Comment={literal}")), "{shown}");
    assert!(cache.is_dir(), "the tasks used the cache folder as named");
    let store = ResultsDir::new(dir.join("results/sl"));
    for run in store.read_plan().unwrap().runs {
        assert_eq!(
            store.read_result(&run.id).unwrap().unwrap().status,
            RunStatus::Completed
        );
    }
    for n in ["", "2", "3", "4", "5", "6", "7"] {
        let file = format!("pwned{n}");
        for folder in [dir.as_path(), root.path(), std::path::Path::new("/tmp")] {
            assert!(
                !folder.join(&file).exists(),
                "{} ran",
                folder.join(&file).display()
            );
        }
    }
    // Nothing left to do: nothing submitted.
    let again = ctin_exp(&dir, &["run", "g.yaml", "--executor", "slurm"]);
    assert!(again.status.success(), "{}", stderr(&again));
    assert!(!stderr(&again).contains("submitted"), "{}", stderr(&again));
    assert!(!dir.join("results/sl/slurm/runs-2.txt").exists());
}

#[test]
fn slurm_chaos_a_killed_driver_reattaches_and_a_killed_task_resumes_on_resubmission() {
    if !slurm_asked_for() {
        return;
    }
    let grid = crate::sweep::chaos_grid("chaos");
    // The reference: the same sweep with local processes, never interrupted.
    let clean = crate::sweep::reference_report(&grid);

    let dir = tempfile::tempdir().unwrap();
    let (mut driver, store, ids, victim) =
        chaos_sweep_with_a_run_in_flight(dir.path(), &grid, std::process::Stdio::null());
    let results = store.root().to_path_buf();
    // Kill -9 one task's run-one once it has a checkpoint, and the driver with it.
    crate::sweep::kill("-9", crate::sweep::run_pid(&store, &victim).unwrap());
    crate::sweep::kill("-9", driver.id());
    driver.wait().unwrap();

    // Restart until done: the first restart attaches to the job still running; the killed
    // task's run has no result then, and the next run resubmits it, resuming its checkpoint.
    let mut attached = false;
    for attempt in 1..=3 {
        let output = ctin_exp(dir.path(), &["run", "chaos.yaml", "--executor", "slurm"]);
        attached |= stderr(&output).contains("attached to Slurm job");
        if output.status.success() {
            break;
        }
        assert!(attempt < 3, "{}", stderr(&output));
    }
    assert!(
        attached,
        "a restarted driver attaches to the job it had submitted"
    );
    assert_all_completed(&store, &ids);
    let logs = task_logs(&results);
    assert!(
        logs.contains("resumed from its checkpoint"),
        "the killed run resumed"
    );
    crate::sweep::assert_same_report(&clean, &crate::sweep::timeless_report(dir.path(), "after"));
}

#[test]
fn slurm_detach_returns_at_once_and_a_stopped_driver_cancels_its_job() {
    if !slurm_asked_for() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    write(
        dir.path(),
        "detach.yaml",
        &crate::sweep::chaos_grid("detach").replace(
            "epochs: 4, batch_size: 16, patience: 4,",
            "epochs: 8, batch_size: 16, patience: 8,",
        ),
    );
    let results = dir.path().join("results/detach");
    let name = ctin_exp::sched::slurm::job_name(&results);
    let queued = || {
        let output = std::process::Command::new("squeue")
            .args(["--noheader", "--name", &name, "--format", "%A"])
            .output()
            .unwrap();
        !String::from_utf8_lossy(&output.stdout).trim().is_empty()
    };
    // --detach: submitted, and the command is back before any run could have finished.
    let output = ctin_exp(
        dir.path(),
        &["run", "detach.yaml", "--executor", "slurm", "--detach"],
    );
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(stderr(&output).contains("submitted Slurm job array"));
    assert!(
        queued(),
        "the job is in the queue after the driver returned"
    );

    // A driver that attaches, then is stopped by SIGTERM: it cancels the job; the tasks write
    // their checkpoints; the driver exits with the documented code.
    let driver = ctin_exp_command(dir.path(), &["run", "detach.yaml", "--executor", "slurm"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let store = ResultsDir::new(&results);
    let ids = crate::sweep::planned_ids(&store);
    let deadline = Instant::now() + Duration::from_secs(300);
    while !ids.iter().any(|id| store.checkpoint_path(id).exists()) {
        assert!(Instant::now() < deadline, "no run reached a checkpoint");
        std::thread::sleep(Duration::from_millis(20));
    }
    crate::sweep::kill("-15", driver.id());
    let output = driver.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&output.stderr);
    assert!(text.contains("attached to Slurm job"), "{text}");
    assert_eq!(output.status.code(), Some(5), "{text}");
    assert!(!queued(), "the stopped driver cancelled its job");
    let unfinished = ids
        .iter()
        .filter(|id| store.read_result(id).unwrap().is_none())
        .count();
    assert!(unfinished > 0, "the runs stopped before they finished");

    // The next run resubmits what is left; the stopped runs resume from their checkpoints.
    let output = ctin_exp(dir.path(), &["run", "detach.yaml", "--executor", "slurm"]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert_all_completed(&store, &ids);
    let logs = task_logs(&results);
    assert!(logs.contains("resumed from its checkpoint"));
}

/// The folder `.ci/slurm-up.sh` keeps Slurm's state, logs and pid files in.
fn slurm_dir() -> std::path::PathBuf {
    std::env::var_os("SLURM_DIR").map_or_else(|| "/tmp/ci-slurm".into(), Into::into)
}

/// Kills -9 Slurm's controller, waits `down`, and starts it again as `.ci/slurm-up.sh` does
/// (it daemonises and recovers the queue from its state folder).
fn restart_controller_after(down: Duration) {
    let pid_file = slurm_dir().join("run/slurmctld.pid");
    let pid: u32 = std::fs::read_to_string(&pid_file)
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    crate::sweep::kill("-9", pid);
    std::thread::sleep(down);
    let started = std::process::Command::new("slurmctld").status().unwrap();
    assert!(started.success(), "slurmctld did not start again");
}

/// Starts the chaos sweep `grid` on Slurm in `dir` (the driver's stderr to `stderr`) and waits
/// for a run in flight that has written a checkpoint: the driver, the store, the planned ids
/// and that run.
fn chaos_sweep_with_a_run_in_flight(
    dir: &std::path::Path,
    grid: &str,
    stderr: std::process::Stdio,
) -> (
    std::process::Child,
    ResultsDir,
    Vec<ctin_exp::plan::RunId>,
    ctin_exp::plan::RunId,
) {
    write(dir, "chaos.yaml", grid);
    let results = dir.join("results/chaos");
    let driver = ctin_exp_command(dir, &["run", "chaos.yaml", "--executor", "slurm"])
        .stderr(stderr)
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(300);
    while !results.join("plan.json").exists() {
        assert!(Instant::now() < deadline);
        std::thread::sleep(Duration::from_millis(20));
    }
    let store = ResultsDir::new(&results);
    let ids = crate::sweep::planned_ids(&store);
    let in_flight = loop {
        assert!(Instant::now() < deadline, "no run reached a checkpoint");
        if let Some(id) = ids.iter().find(|id| {
            store.checkpoint_path(id).exists() && crate::sweep::run_pid(&store, id).is_some()
        }) {
            break id.clone();
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    (driver, store, ids, in_flight)
}

/// One trial: the chaos sweep (whose uninterrupted report is `clean`) with its controller
/// killed -9 while a run is in flight and started again after `down`; the driver rides the
/// outage out. Returns the driver's stderr.
fn controller_outage_trial(
    clean: &std::collections::BTreeMap<String, Vec<u8>>,
    down: Duration,
) -> String {
    let grid = crate::sweep::chaos_grid("chaos");
    let dir = tempfile::tempdir().unwrap();
    let (driver, store, ids, _) =
        chaos_sweep_with_a_run_in_flight(dir.path(), &grid, std::process::Stdio::piped());
    // A moment for the controller to save the state of its launches: killed within a second
    // of a launch, a restarted slurmctld launches the task again, slurmd refuses the duplicate
    // and the node drains (ROBUSTNESS.md).
    std::thread::sleep(Duration::from_secs(2));
    restart_controller_after(down);
    let output = driver.wait_with_output().unwrap();
    let told = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(output.status.success(), "{told}");
    assert_all_completed(&store, &ids);
    assert!(!told.contains("could not be committed"), "{told}");
    crate::sweep::assert_same_report(clean, &crate::sweep::timeless_report(dir.path(), "after"));
    told
}

#[test]
fn slurm_a_controller_killed_mid_sweep_and_started_again_loses_nothing() {
    if !slurm_asked_for() {
        return;
    }
    let clean = crate::sweep::reference_report(&crate::sweep::chaos_grid("chaos"));
    // Longer than squeue waits for a controller (about 9 s): the driver sees the outage.
    let told = controller_outage_trial(&clean, Duration::from_secs(15));
    assert!(
        told.contains("waiting up to"),
        "the driver saw the outage: {told}"
    );
}

/// The long run behind ROBUSTNESS.md's figure: `CTIN_EXP_SLURM_TRIALS=N` trials of the
/// controller's outage, of 2 to 20 s (squeue gives up after about 9).
#[test]
fn slurm_controller_outage_trials() {
    let Some(trials) = std::env::var("CTIN_EXP_SLURM_TRIALS")
        .ok()
        .and_then(|n| n.parse::<u64>().ok())
    else {
        return;
    };
    assert!(
        slurm_asked_for(),
        "CTIN_EXP_SLURM_TRIALS needs CTIN_EXP_SLURM_TESTS=1"
    );
    let clean = crate::sweep::reference_report(&crate::sweep::chaos_grid("chaos"));
    for trial in 0..trials {
        let down = Duration::from_secs(2 + 2 * (trial % 10));
        let started = Instant::now();
        let told = controller_outage_trial(&clean, down);
        eprintln!(
            "trial {trial}: controller down {} s, sweep {:.0} s, outage seen by the driver: {}; \
             every run committed once, report identical",
            down.as_secs(),
            started.elapsed().as_secs_f64(),
            told.contains("waiting up to")
        );
    }
}
