//! The Slurm executor against a real Slurm. These tests run when `CTIN_EXP_SLURM_TESTS=1` (as
//! `.ci/run` sets after bringing up a single-node Slurm); asked for and Slurm missing, they fail.

use crate::common::{TINY_GRID, ctin_exp, ctin_exp_command, stderr, write};
use ctin_exp::store::{ResultsDir, RunStatus};
use std::time::{Duration, Instant};

/// The Slurm tests one at a time: some kill Slurm's daemons, which would requeue or stall the
/// tasks of any other Slurm test running beside them.
static SLURM: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Slurm to this test alone if the Slurm tests are asked for (and then Slurm must answer);
/// `None` skips them.
pub(crate) fn slurm_asked_for() -> Option<std::sync::MutexGuard<'static, ()>> {
    if std::env::var("CTIN_EXP_SLURM_TESTS").as_deref() != Ok("1") {
        eprintln!("Slurm tests skipped: set CTIN_EXP_SLURM_TESTS=1 with a running Slurm");
        return None;
    }
    // A test that failed holding it leaves nothing behind that the next one minds.
    let guard = SLURM
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let sinfo = std::process::Command::new("sinfo")
        .arg("--noheader")
        .output();
    match sinfo {
        Ok(output) if output.status.success() => Some(guard),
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

/// Every run completed, committed once (no result moved aside), each epoch once in its history.
fn assert_all_completed(store: &ResultsDir, ids: &[ctin_exp::plan::RunId]) {
    for id in ids {
        let record = store.read_result(id).unwrap().unwrap();
        assert_eq!(record.status, RunStatus::Completed, "{id}");
        assert!(
            !store.run_dir(id).join("superseded").exists(),
            "committed once: {id}"
        );
        let epochs: Vec<u64> = store
            .read_history(id)
            .unwrap()
            .iter()
            .map(|e| e["epoch"].as_u64().unwrap())
            .collect();
        let once: Vec<u64> = (1..=epochs.len() as u64).collect();
        assert_eq!(epochs, once, "each epoch once in the history of {id}");
    }
}

fn small_grid(name: &str) -> String {
    TINY_GRID
        .replace("name: tiny", &format!("name: {name}"))
        .replace("model.name: [r_resnet, r_tcn]", "model.name: [r_tcn, sins]")
}

#[test]
fn slurm_runs_a_sweep_as_a_job_array_and_never_lets_a_shell_read_a_path() {
    let Some(_slurm) = slurm_asked_for() else {
        return;
    };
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
    let Some(_slurm) = slurm_asked_for() else {
        return;
    };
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
    let Some(_slurm) = slurm_asked_for() else {
        return;
    };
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

/// Waits until the controller has saved its job state since this call (so it holds every
/// launch made before): `StateSaveLocation/job_state` rewritten.
fn wait_for_saved_launches() {
    let state = slurm_dir().join("state/job_state");
    let since = std::time::SystemTime::now();
    let deadline = Instant::now() + Duration::from_secs(120);
    while std::fs::metadata(&state)
        .and_then(|m| m.modified())
        .map_or(true, |saved| saved <= since)
    {
        assert!(
            Instant::now() < deadline,
            "the controller never saved its state"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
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
    // The controller's saved state must hold the launches first: killed before it saved them
    // (it saves a few seconds after a change), a restarted slurmctld launches the tasks again,
    // slurmd refuses the duplicates and the node drains (ROBUSTNESS.md, finding 15).
    wait_for_saved_launches();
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
    let Some(_slurm) = slurm_asked_for() else {
        return;
    };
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
    let Some((trials, _slurm)) = trials_asked_for() else {
        return;
    };
    let clean = crate::sweep::reference_report(&crate::sweep::chaos_grid("chaos"));
    for trial in trials {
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

/// The chaos grid, one run per seed of `seeds` (e.g. `[1]`), each `epochs` epochs long, with
/// `policy` (a YAML mapping, or empty) added: long enough to outlast a Slurm fault.
fn long_chaos_grid(epochs: usize, seeds: &str, policy: &str) -> String {
    let grid = crate::sweep::chaos_grid("chaos")
        .replace(
            "epochs: 4, batch_size: 16, patience: 4,",
            &format!("epochs: {epochs}, batch_size: 16, patience: {epochs},"),
        )
        .replace("seeds: [1, 2, 3]", &format!("seeds: {seeds}"));
    if policy.is_empty() {
        grid
    } else {
        format!("{grid}policy: {policy}\n")
    }
}

/// The state `sinfo` gives the single node (`idle`, `mixed`, `down*`, …).
fn node_state() -> String {
    let output = std::process::Command::new("sinfo")
        .args(["--noheader", "--format", "%T"])
        .output()
        .unwrap();
    String::from_utf8_lossy(&output.stdout).trim().to_string()
}

/// Kills -9 the node's slurmd (its tasks' slurmstepd go on running them), waits until the
/// controller declares the node down (`SlurmdTimeout`, 30 s in `.ci/slurm-up.sh`; Slurm then
/// requeues its tasks) or `down` passes, whichever is later, and starts slurmd again: the
/// node registers, returns to service (`ReturnToService=2`), and the tasks' old starts are
/// killed there. Whether the node was declared down, and how long slurmd was down.
fn restart_slurmd(
    down: Duration,
    until_node_down: bool,
    mut when_declared_down: impl FnMut(),
) -> (bool, Duration) {
    let pid: u32 = std::fs::read_to_string(slurm_dir().join("run/slurmd.pid"))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    crate::sweep::kill("-9", pid);
    // Whatever happens below, the next test finds a node.
    let _back = SlurmdBack;
    let killed = Instant::now();
    let mut declared_down = false;
    while killed.elapsed() < down || (until_node_down && !declared_down) {
        assert!(
            killed.elapsed() < Duration::from_secs(180),
            "the controller never declared the node down: {}",
            node_state()
        );
        if !declared_down && node_state().starts_with("down") {
            declared_down = true;
            when_declared_down();
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    (declared_down, killed.elapsed())
}

/// Starts slurmd when dropped: at the end of [`restart_slurmd`], and after a failed assertion in
/// it, so a failed test does not leave the later ones without a node. (A slurmd already running
/// refuses to start a second time.)
struct SlurmdBack;

impl Drop for SlurmdBack {
    fn drop(&mut self) {
        let started = std::process::Command::new("slurmd").status();
        if !matches!(started, Ok(status) if status.success()) && !std::thread::panicking() {
            panic!("slurmd did not start again: {started:?}");
        }
    }
}

/// The driver's output once it exits, or a panic with what it said if it has not within
/// `limit` (it is killed first): a sweep that never ends fails the test instead of hanging CI.
fn wait_for_driver(mut driver: std::process::Child, limit: Duration) -> std::process::Output {
    let deadline = Instant::now() + limit;
    while driver.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = driver.kill();
            let output = driver.wait_with_output().unwrap();
            panic!(
                "the driver did not finish within {} s: {}",
                limit.as_secs(),
                String::from_utf8_lossy(&output.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    driver.wait_with_output().unwrap()
}

/// A report's files by name (`crate::sweep::report_files`).
type Report = std::collections::BTreeMap<String, Vec<u8>>;

/// One trial of a node failure: the long chaos sweep `grid` with its node's slurmd killed -9
/// `after` a run's first checkpoint and started again once `down` has passed (and, with
/// `until_node_down`, the node was declared down).
fn node_failure_trial(
    grid: &str,
    after: Duration,
    down: Duration,
    until_node_down: bool,
) -> NodeFailure {
    let dir = tempfile::tempdir().unwrap();
    let (driver, store, ids, in_flight) =
        chaos_sweep_with_a_run_in_flight(dir.path(), grid, std::process::Stdio::piped());
    std::thread::sleep(after);
    // Whether the run was still training when Slurm declared the node down (its old start may
    // then commit while slurmd stays down: the requeued start finds the result, also a pass).
    let mut unfinished_when_down = false;
    let (declared_down, down) = restart_slurmd(down, until_node_down, || {
        unfinished_when_down = store.read_result(&in_flight).unwrap().is_none();
    });
    if declared_down {
        assert!(
            unfinished_when_down,
            "the run finished before the node was declared down: lengthen the grid"
        );
    }
    let output = wait_for_driver(driver, Duration::from_secs(600));
    let told = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(output.status.success(), "{told}");
    assert_all_completed(&store, &ids);
    NodeFailure {
        declared_down,
        down,
        resubmitted: told.contains("resubmitted (retry"),
        logs: task_logs(store.root()),
        report: crate::sweep::timeless_report(dir.path(), "after"),
    }
}

/// What a node-failure trial saw: whether the node was declared down, how long slurmd was
/// down, the tasks' logs and the timeless report (to compare with the uninterrupted sweep's).
struct NodeFailure {
    declared_down: bool,
    down: Duration,
    /// The driver resubmitted the run: Slurm's requeued start was refused (its credential had
    /// been revoked when the node, back, killed the old start).
    resubmitted: bool,
    logs: String,
    report: Report,
}

/// 160 epochs of one run, well beyond the 40 s the controller takes to declare the node down
/// (the killed slurmd's task trains on meanwhile). 40 epochs took 65 to 80 s here until R-TCN went
/// channels-last with a fused PReLU (2026-12-21); then the run finished before the node was down,
/// and 80 did on a Zen 5 EPYC once evaluation stopped copying R-TCN's weights through burn's
/// permute (2026-12-25).
fn node_failure_grid() -> String {
    long_chaos_grid(160, "[1]", "")
}

#[test]
fn slurm_a_node_whose_slurmd_is_killed_comes_back_and_its_requeued_task_resumes() {
    let Some(_slurm) = slurm_asked_for() else {
        return;
    };
    let grid = node_failure_grid();
    // The uninterrupted reference beside the sweep (the local run uses the second core).
    let (clean, trial) = std::thread::scope(|scope| {
        let reference = scope.spawn(|| crate::sweep::reference_report(&grid));
        let trial = node_failure_trial(&grid, Duration::ZERO, Duration::ZERO, true);
        (reference.join().unwrap(), trial)
    });
    crate::sweep::assert_same_report(&clean, &trial.report);
    assert!(trial.declared_down);
    assert!(
        trial.logs.contains("resumed from its checkpoint"),
        "the requeued task resumed: {}",
        trial.logs
    );
}

/// Two runs (seeds, two tasks of one array) of `epochs` epochs under a two-minute `--time`,
/// warned `warning_s` before it.
fn time_limit_grid(epochs: usize, warning_s: u64) -> String {
    long_chaos_grid(
        epochs,
        "[1, 2]",
        &format!("{{ sbatch_args: ['--time=2'], slurm_warning_s: {warning_s} }}"),
    )
}

/// One trial of the time limit: the sweep of `grid` on Slurm, never touched; its tasks are
/// warned before their time limit, checkpoint, requeue themselves and resume. Returns how many
/// times a task requeued itself, and the timeless report.
fn time_limit_trial(grid: &str) -> (usize, Report) {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "chaos.yaml", grid);
    let output = ctin_exp(dir.path(), &["run", "chaos.yaml", "--executor", "slurm"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let store = ResultsDir::new(dir.path().join("results/chaos"));
    assert_all_completed(&store, &crate::sweep::planned_ids(&store));
    let logs = task_logs(store.root());
    // The console's lines (stdout's JSON events repeat the resume, not the requeue).
    let notes = |text: &str| {
        logs.lines()
            .filter(|l| l.starts_with("  note") && l.contains(text))
            .count()
    };
    // A start's last lines can be lost to Slurm's kill after the requeue (its note is printed
    // once `scontrol requeue` returns): every requeue noted was followed by a resumed start.
    let requeued = notes("its next start resumes there");
    assert!(
        notes("resumed from its checkpoint") >= requeued,
        "every requeued start resumed, in the task's one log (appended to): {logs}"
    );
    (requeued, crate::sweep::timeless_report(dir.path(), "after"))
}

#[test]
fn slurm_a_task_stopped_by_its_time_limit_requeues_itself_and_resumes_from_its_checkpoint() {
    let Some(_slurm) = slurm_asked_for() else {
        return;
    };
    // Warned 50 s before a 120 s limit: Slurm warns at its first check (every 30 s) with less
    // than 80 s left, 40 to 70 s into each start; each run must train well past that, beside
    // the other and the reference. 50 epochs took 100 s or more here until R-TCN went
    // channels-last with a fused PReLU (2026-12-21), after which a run could finish unwarned;
    // 100 epochs could too on a Zen 5 EPYC once evaluation stopped copying R-TCN's weights
    // through burn's permute (2026-12-25).
    let grid = time_limit_grid(200, 50);
    let (clean, (requeued, after)) = std::thread::scope(|scope| {
        let reference = scope.spawn(|| crate::sweep::reference_report(&grid));
        let trial = time_limit_trial(&grid);
        (reference.join().unwrap(), trial)
    });
    crate::sweep::assert_same_report(&clean, &after);
    assert!(
        requeued >= 1,
        "the time limit stopped the task at least once"
    );
}

/// The trials of ROBUSTNESS.md's figures: `CTIN_EXP_SLURM_TRIALS=N` of them (none without),
/// from trial `CTIN_EXP_SLURM_TRIAL_START` (default 0; each trial's settings follow its number,
/// so a long run can go on where an earlier one stopped).
fn trials_asked_for() -> Option<(std::ops::Range<u64>, std::sync::MutexGuard<'static, ()>)> {
    let number = |name: &str| std::env::var(name).ok().and_then(|n| n.parse::<u64>().ok());
    let trials = number("CTIN_EXP_SLURM_TRIALS")?;
    let start = number("CTIN_EXP_SLURM_TRIAL_START").unwrap_or(0);
    let slurm = slurm_asked_for().expect("CTIN_EXP_SLURM_TRIALS needs CTIN_EXP_SLURM_TESTS=1");
    Some((start..start + trials, slurm))
}

/// The long run behind ROBUSTNESS.md's node-failure figure: slurmd killed -9 0 to 4 s after
/// the run's first checkpoint, started again 0 to 45 s after the node was declared down.
#[test]
fn slurm_node_failure_trials() {
    let Some((trials, _slurm)) = trials_asked_for() else {
        return;
    };
    let grid = node_failure_grid();
    let clean = crate::sweep::reference_report(&grid);
    for trial in trials {
        let after = Duration::from_secs(trial % 5);
        let extra = Duration::from_secs(5 * (trial % 10));
        let started = Instant::now();
        // At least until the node is declared down (about 40 s), up to 45 s more.
        let seen = node_failure_trial(&grid, after, Duration::from_secs(35) + extra, true);
        crate::sweep::assert_same_report(&clean, &seen.report);
        assert!(seen.declared_down);
        eprintln!(
            "trial {trial}: slurmd killed {} s after the first checkpoint, down for {:.0} s; \
             sweep {:.0} s; resumed from a checkpoint: {}; resubmitted by the driver: {}; \
             committed once, report identical",
            after.as_secs(),
            seen.down.as_secs_f64(),
            started.elapsed().as_secs_f64(),
            seen.logs.contains("resumed from its checkpoint"),
            seen.resubmitted
        );
    }
}

/// The long run behind ROBUSTNESS.md's time-limit figure: two runs of 50 epochs under a
/// two-minute limit, warned 30 to 50 s before it (the warning is the policy's, not part of a
/// run: one uninterrupted reference serves every trial).
#[test]
fn slurm_time_limit_trials() {
    let Some((trials, _slurm)) = trials_asked_for() else {
        return;
    };
    let clean = crate::sweep::reference_report(&time_limit_grid(50, 30));
    for trial in trials {
        let warning_s = 30 + 2 * (trial % 11);
        let started = Instant::now();
        let (requeued, report) = time_limit_trial(&time_limit_grid(50, warning_s));
        crate::sweep::assert_same_report(&clean, &report);
        eprintln!(
            "trial {trial}: 2 runs of 50 epochs, warned {warning_s} s before a 120 s limit; sweep \
             {:.0} s; the tasks requeued themselves {requeued} time(s), each resumed; committed \
             once, report identical",
            started.elapsed().as_secs_f64(),
        );
    }
}

#[test]
fn slurm_a_task_killed_outside_the_sweep_is_resubmitted_by_the_driver_and_resumes() {
    let Some(_slurm) = slurm_asked_for() else {
        return;
    };
    let grid = crate::sweep::chaos_grid("chaos");
    let dir = tempfile::tempdir().unwrap();
    let (clean, output, store, ids) = std::thread::scope(|scope| {
        let reference = scope.spawn(|| crate::sweep::reference_report(&grid));
        let (driver, store, ids, victim) =
            chaos_sweep_with_a_run_in_flight(dir.path(), &grid, std::process::Stdio::piped());
        // Not the driver's doing, not Slurm's: the task fails without a result.
        crate::sweep::kill("-9", crate::sweep::run_pid(&store, &victim).unwrap());
        let output = wait_for_driver(driver, Duration::from_secs(600));
        (reference.join().unwrap(), output, store, ids)
    });
    let told = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{told}");
    assert!(told.contains("resubmitted (retry 1 of 2)"), "{told}");
    assert_all_completed(&store, &ids);
    assert!(task_logs(store.root()).contains("resumed from its checkpoint"));
    crate::sweep::assert_same_report(&clean, &crate::sweep::timeless_report(dir.path(), "after"));
}
