//! Evaluation sweeps (issue 26): runs that differ only in evaluation keys share one training;
//! `evaluate` adds evaluations of a finished sweep without training and survives kill -9; the
//! test-IMU perturbations; the cross-dataset matrix and the robustness figure in the report.

use crate::common::{ctin_exp, ctin_exp_command, stderr, stdout, write};
use ctin_exp::data::perturb::perturb_sequence;
use ctin_exp::plan::RunId;
use ctin_exp::spec::evaluation::is_evaluation_key;
use ctin_exp::spec::{Grid, PerturbSpec};
use ctin_exp::store::ResultsDir;
use nalgebra::Vector3;
use std::path::Path;
use std::time::{Duration, Instant};

/// One small network trained on synthetic walks, tested on synthetic walks and on the TUM-VI
/// rooms (`test_on`), with the device's orientation and the ground truth's: four evaluations
/// of one training. The manifests are found in `./datasets` (the tests run in the crate).
const SHARED_GRID: &str = "\
name: shared
base:
  dataset: { manifest: synthetic, subjects: 3, seen_subjects: 2, sequences_per_subject: 4, duration_s: 30.0 }
  preprocess: { train_step: 20, eval_step: 50 }
  model: { name: r_tcn, preset: tiny }
  train: { epochs: 3, batch_size: 32, patience: 2, max_windows_per_epoch: 256 }
test_on: [synthetic, tumvi]
axes:
  preprocess.orientation_test: [device, ground_truth]
seeds: [1]
";

/// The files named `name` under the results' run folders.
fn run_files(results: &Path, name: &str) -> Vec<String> {
    let Ok(runs) = std::fs::read_dir(results.join("runs")) else {
        return Vec::new();
    };
    let mut found: Vec<String> = runs
        .flatten()
        .filter(|run| run.path().join(name).exists())
        .map(|run| run.file_name().to_string_lossy().into_owned())
        .collect();
    found.sort();
    found
}

/// The finished trainings of a results folder.
fn finished_trainings(results: &Path) -> usize {
    std::fs::read_dir(results.join("trainings"))
        .map(|dirs| {
            dirs.flatten()
                .filter(|d| d.path().join("trained.json").exists())
                .count()
        })
        .unwrap_or(0)
}

/// The run ids of a results folder's plan, in plan order (`sweep::planned_ids`).
fn plan_ids(results: &Path) -> Vec<RunId> {
    crate::sweep::planned_ids(&ResultsDir::new(results))
}

/// The committed result of every run of the plan, in plan order (each must have one).
fn planned_records(results: &Path) -> Vec<ctin_exp::store::RunRecord> {
    let store = ResultsDir::new(results);
    plan_ids(results)
        .iter()
        .map(|id| store.read_result(id).unwrap().expect("a committed result"))
        .collect()
}

#[test]
fn the_evaluation_keys_are_left_out_of_the_training_id_and_kept_in_the_run_id() {
    for key in [
        "eval",
        "eval.rte_seconds",
        "eval.perturb.gyro_bias_rad_s",
        "test_on",
        "preprocess.orientation_test",
        "preprocess.eval_step",
    ] {
        assert!(is_evaluation_key(key), "{key}");
    }
    for key in [
        "evaluation",
        "preprocess.orientation_train",
        "train.lr",
        "test_only",
    ] {
        assert!(!is_evaluation_key(key), "{key}");
    }
    let dir = tempfile::tempdir().unwrap();
    let plan_of = |axes: &str| {
        let text = SHARED_GRID
            .replace("test_on: [synthetic, tumvi]\n", "")
            .replace(
                "  preprocess.orientation_test: [device, ground_truth]\n",
                axes,
            );
        let file = write(dir.path(), "grid.yaml", &text);
        let grid = Grid::load(&file).unwrap();
        ctin_exp::plan::expand(&grid).unwrap()
    };
    let evaluation = plan_of(
        "  preprocess.orientation_test: [device, ground_truth]\n  eval.rte_seconds: [30, 60]\n  eval.perturb.acc_noise_m_s2: [0, 0.5]\n",
    );
    assert_eq!(evaluation.runs.len(), 8);
    let trainings: std::collections::BTreeSet<_> =
        evaluation.runs.iter().map(|r| r.training.clone()).collect();
    assert_eq!(trainings.len(), 1, "one training for eight evaluations");
    assert!(trainings.iter().all(Option::is_some));
    let ids: std::collections::BTreeSet<_> = evaluation.runs.iter().map(|r| &r.id).collect();
    assert_eq!(ids.len(), 8, "each evaluation has its own id");
    assert!(!ids.contains(evaluation.runs[0].training.as_ref().unwrap()));
    let training = plan_of("  train.lr: [1e-3, 5e-4]\n  preprocess.eval_step: [50, 100]\n");
    let trainings: std::collections::BTreeSet<_> =
        training.runs.iter().map(|r| r.training.clone()).collect();
    assert_eq!(trainings.len(), 2, "a training key parts the trainings");
    // An unperturbed run keeps the id it had before the perturbations existed: its spec
    // serialises no `perturb` and no `test_on`.
    let json = ctin_exp::plan::canonical_json(&evaluation.runs[0].spec);
    assert!(
        !json.contains("perturb") && !json.contains("test_on"),
        "{json}"
    );
}

#[test]
fn a_perturbation_adds_its_bias_holds_dropped_samples_and_is_the_same_for_the_same_seed() {
    let text = "name: d\nbase:\n  dataset: { subjects: 1, seen_subjects: 1, sequences_per_subject: 3, duration_s: 20.0 }\n";
    let dataset = Grid::parse(Path::new("d.yaml"), text.into())
        .unwrap()
        .resolve(&[], 0)
        .unwrap()
        .dataset;
    let walk = || ctin_exp::data::synthetic::generate(&dataset).remove(0);
    let clean = walk();
    let mut biased = walk();
    let bias = PerturbSpec {
        gyro_bias_rad_s: 0.05,
        acc_bias_m_s2: 0.2,
        ..PerturbSpec::default()
    };
    perturb_sequence(&bias, 7, &mut biased);
    for i in 0..clean.len() {
        let dg = biased.gyro[i] - clean.gyro[i];
        let da = biased.acc[i] - clean.acc[i];
        assert!(
            (dg - Vector3::repeat(0.05)).norm() < 1e-12,
            "gyro at {i}: {dg}"
        );
        assert!(
            (da - Vector3::repeat(0.2)).norm() < 1e-12,
            "acc at {i}: {da}"
        );
    }
    assert_eq!(biased.times, clean.times);
    assert_eq!(biased.position, clean.position);
    let dropping = PerturbSpec {
        dropped_share: 0.3,
        ..PerturbSpec::default()
    };
    let mut dropped = walk();
    perturb_sequence(&dropping, 7, &mut dropped);
    let held = (1..dropped.len())
        .filter(|&i| dropped.gyro[i] != clean.gyro[i])
        .inspect(|&i| assert_eq!(dropped.gyro[i], dropped.gyro[i - 1], "sample {i} held"))
        .count();
    let share = held as f64 / (dropped.len() - 1) as f64;
    assert!(
        (0.25..0.35).contains(&share),
        "held {share:.3} of the samples"
    );
    let mut again = walk();
    perturb_sequence(&dropping, 7, &mut again);
    assert_eq!(again.gyro, dropped.gyro, "the same seed, the same draws");
    let mut other = walk();
    perturb_sequence(&dropping, 8, &mut other);
    assert_ne!(other.gyro, dropped.gyro, "another seed, other draws");
    let noisy = PerturbSpec {
        gyro_noise_rad_s: 0.1,
        ..PerturbSpec::default()
    };
    let mut noised = walk();
    perturb_sequence(&noisy, 7, &mut noised);
    let n = clean.len() as f64;
    let variance: f64 = (0..clean.len())
        .map(|i| (noised.gyro[i] - clean.gyro[i]).norm_squared())
        .sum::<f64>()
        / (3.0 * n);
    assert!(
        (variance.sqrt() - 0.1).abs() < 0.01,
        "noise σ {}",
        variance.sqrt()
    );
}

#[test]
fn a_grid_with_test_on_and_an_orientation_axis_trains_once_and_evaluates_four_times() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write(dir.path(), "grid.yaml", SHARED_GRID);
    let results = dir.path().join("results");
    let report = dir.path().join("report");
    let args = |command: &'static str| {
        vec![
            command.to_string(),
            grid.display().to_string(),
            "--results".into(),
            results.display().to_string(),
            "--report".into(),
            report.display().to_string(),
        ]
    };
    let cwd = Path::new(env!("CARGO_MANIFEST_DIR"));
    let plan_args = args("plan");
    let plan_args: Vec<&str> = plan_args.iter().map(String::as_str).collect();
    let planned = ctin_exp(cwd, &[plan_args.as_slice(), &["--no-estimate"]].concat());
    assert!(planned.status.success(), "{}", stderr(&planned));
    let said = stdout(&planned);
    assert!(
        said.contains("4 network runs share 1 trainings")
            && said.contains("1 to train, 3 to evaluate"),
        "{said}"
    );
    let run_args = args("run");
    let run_args: Vec<&str> = run_args.iter().map(String::as_str).collect();
    let ran = ctin_exp(cwd, &run_args);
    assert!(ran.status.success(), "{}", stderr(&ran));
    // The local scheduler starts a run of a training once the run training it is done, so no
    // attempt (and no per-run timeout) waits for another's training.
    let events = std::fs::read_to_string(results.join("events.jsonl")).unwrap();
    assert!(events.contains("\"sweep_finished\""));
    assert!(!events.contains("waits for its training"), "{events}");
    // One training: one history, one model, one finished training; four results.
    assert_eq!(run_files(&results, "result.json").len(), 4);
    assert_eq!(
        run_files(&results, "history.jsonl").len(),
        1,
        "trained once"
    );
    assert_eq!(run_files(&results, "model.bpk").len(), 1);
    assert_eq!(finished_trainings(&results), 1);
    let records = planned_records(&results);
    let trained_here: Vec<_> = records.iter().filter(|r| r.trained_in.is_none()).collect();
    assert_eq!(
        trained_here.len(),
        1,
        "one run trained, three evaluated its model"
    );
    let home = &trained_here[0].run_id;
    for record in &records {
        assert_eq!(record.status, ctin_exp::store::RunStatus::Completed);
        assert_eq!(record.epochs, trained_here[0].epochs);
        assert_eq!(record.best_epoch, trained_here[0].best_epoch);
        if record.trained_in.is_some() {
            assert_eq!(record.trained_in.as_ref(), Some(home));
            assert_eq!(record.train_seconds, 0.0, "an evaluation trains nothing");
        }
    }
    // Tested on TUM-VI: its rooms, not synthetic walks.
    let tumvi: Vec<_> = records
        .iter()
        .filter(|r| {
            r.spec
                .test_on
                .as_ref()
                .is_some_and(|t| t.manifest == "tumvi")
        })
        .collect();
    assert_eq!(tumvi.len(), 2);
    for record in &tumvi {
        assert!(record.test_fingerprint.is_some());
        assert!(
            record
                .sequences
                .iter()
                .all(|s| s.subject.starts_with("room")),
            "{:?}",
            record
                .sequences
                .iter()
                .map(|s| &s.subject)
                .collect::<Vec<_>>()
        );
    }
    // The two orientations evaluate the same model differently.
    let ate = |orientation: &str| {
        tumvi
            .iter()
            .find(|r| r.axes["preprocess.orientation_test"] == orientation)
            .map(|r| r.sequences[0].metrics.ate)
            .unwrap()
    };
    assert_ne!(ate("device"), ate("ground_truth"));
    // The report: the matrix with its diagonal, Table 2 without the cross-dataset runs.
    let page = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(page.contains("id=\"cross-dataset\""), "no matrix");
    assert!(page.contains("<th>synthetic</th><th>tumvi</th>"));
    assert!(report.join("cross_dataset_matrix.svg").exists());

    // A finished sweep run again with another evaluation value trains nothing.
    let rerun = ctin_exp(
        cwd,
        &[run_args.as_slice(), &["preprocess.eval_step=100"]].concat(),
    );
    assert!(rerun.status.success(), "{}", stderr(&rerun));
    assert_eq!(run_files(&results, "result.json").len(), 8);
    assert_eq!(
        run_files(&results, "history.jsonl").len(),
        1,
        "nothing trained again"
    );
    assert_eq!(finished_trainings(&results), 1);
}

#[test]
fn evaluate_adds_results_without_training_and_a_kill_during_it_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let text = SHARED_GRID
        .replace("test_on: [synthetic, tumvi]\n", "")
        .replace(
            "axes:\n  preprocess.orientation_test: [device, ground_truth]\n",
            "axes:\n  model.name: [r_tcn, r_lstm]\n",
        )
        .replace(
            "model: { name: r_tcn, preset: tiny }",
            "model: { preset: tiny }",
        );
    let grid = write(dir.path(), "grid.yaml", &text);
    let results = dir.path().join("results");
    let report = dir.path().join("report");
    let cwd = Path::new(env!("CARGO_MANIFEST_DIR"));
    let (grid, results_text, report_text) = (
        grid.display().to_string(),
        results.display().to_string(),
        report.display().to_string(),
    );
    let ran = ctin_exp(
        cwd,
        &[
            "run",
            &grid,
            "--results",
            &results_text,
            "--report",
            &report_text,
        ],
    );
    assert!(ran.status.success(), "{}", stderr(&ran));
    assert_eq!(run_files(&results, "history.jsonl").len(), 2);
    let histories = run_files(&results, "history.jsonl");

    // Not an evaluation key: refused before anything, with exit 2.
    let refused = ctin_exp(
        cwd,
        &[
            "evaluate",
            &results_text,
            "train.lr=1e-2",
            "--report",
            &report_text,
        ],
    );
    assert_eq!(refused.status.code(), Some(2), "{}", stderr(&refused));
    assert!(stderr(&refused).contains("train.lr is not an evaluation key"));
    assert_eq!(run_files(&results, "result.json").len(), 2, "nothing added");

    // Two models × two gyro biases (a bias of 0 is the runs themselves): four evaluations;
    // killed -9 once the first is committed, then carried to its end by the same command.
    let evaluate = [
        "evaluate",
        results_text.as_str(),
        "eval.perturb.gyro_bias_rad_s=0,0.02,0.2",
        "--report",
        report_text.as_str(),
        "--jobs",
        "1",
    ];
    let mut child = ctin_exp_command(cwd, &evaluate)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(300);
    while run_files(&results, "result.json").len() < 3 {
        assert!(Instant::now() < deadline, "no evaluation committed in time");
        if child.try_wait().unwrap().is_some() {
            break; // finished before the kill: the rerun below has nothing left to do
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill(); // SIGKILL
    let _ = child.wait();
    let planned = plan_ids(&results);
    assert_eq!(
        planned.len(),
        6,
        "the plan names every evaluation before any runs"
    );
    let again = ctin_exp(cwd, &evaluate);
    assert!(again.status.success(), "{}", stderr(&again));
    assert_eq!(run_files(&results, "result.json").len(), 6);
    assert_eq!(
        run_files(&results, "history.jsonl"),
        histories,
        "nothing trained"
    );
    let store = ResultsDir::new(&results);
    for id in &planned {
        let record = store
            .read_result(id)
            .unwrap()
            .expect("every evaluation committed");
        assert_eq!(&record.run_id, id);
    }
    // The robustness figure: one per perturbation axis, both models in it.
    let figure = report.join("synthetic_robustness_gyro-bias-rad-s.svg");
    let svg = std::fs::read_to_string(&figure).expect("a robustness figure");
    assert!(svg.contains("R-TCN") && svg.contains("R-LSTM"));
    // A `run` of the grid keeps the evaluations in the plan (and the report).
    let rerun = ctin_exp(
        cwd,
        &[
            "run",
            &grid,
            "--results",
            &results_text,
            "--report",
            &report_text,
        ],
    );
    assert!(rerun.status.success(), "{}", stderr(&rerun));
    assert_eq!(plan_ids(&results).len(), 6);
    assert!(
        stderr(&rerun).contains("6 already done"),
        "{}",
        stderr(&rerun)
    );

    // Tested again on the dataset they trained on: new runs, but the same evaluations, which
    // the tables count once (no seed twice).
    let same = ctin_exp(
        cwd,
        &[
            "evaluate",
            &results_text,
            "test_on=synthetic",
            "--report",
            &report_text,
        ],
    );
    assert!(same.status.success(), "{}", stderr(&same));
    let records = planned_records(&results);
    // Every run so far, the perturbed ones too, once more with `test_on`.
    assert_eq!(records.len(), 12);
    let once = ctin_exp::analysis::cross_dataset::each_evaluation_once(&records);
    assert_eq!(once.len(), 6, "the six repeats are left out");
    assert!(once.iter().all(|r| r.spec.test_on.is_none()));
    // The same values again: every evaluation already done, none twice.
    let again = ctin_exp(
        cwd,
        &[
            "evaluate",
            &results_text,
            "test_on=synthetic",
            "--report",
            &report_text,
        ],
    );
    assert!(again.status.success(), "{}", stderr(&again));
    assert!(
        stderr(&again).contains("6 already done, 0 to run"),
        "{}",
        stderr(&again)
    );
    assert_eq!(plan_ids(&results).len(), 12);
}

#[test]
fn forcing_one_run_of_a_shared_training_evaluates_it_again_and_forcing_all_trains_it_again() {
    let dir = tempfile::tempdir().unwrap();
    let text = SHARED_GRID.replace("test_on: [synthetic, tumvi]\n", "");
    let grid = write(dir.path(), "grid.yaml", &text);
    let results = dir.path().join("results");
    let cwd = Path::new(env!("CARGO_MANIFEST_DIR"));
    let (grid, results_text) = (grid.display().to_string(), results.display().to_string());
    let run = |extra: &[&str]| {
        let report = results_text.clone() + "-report";
        let base = [
            "run",
            grid.as_str(),
            "--results",
            results_text.as_str(),
            "--report",
            report.as_str(),
        ];
        let output = ctin_exp(cwd, &[base.as_slice(), extra].concat());
        assert!(output.status.success(), "{}", stderr(&output));
        output
    };
    run(&[]);
    let store = ResultsDir::new(&results);
    let plan = store.read_plan().unwrap();
    let training = plan.runs[0].training.clone().unwrap();
    let home = store.training_home(&training).unwrap();
    let follower = plan.runs.iter().find(|r| r.id != home).unwrap();
    let history = std::fs::read(store.history_path(&home)).unwrap();
    let trained = std::fs::read(store.training_dir(&training).join("trained.json")).unwrap();
    // One run of the two again: the other's result names the model, so it is evaluated again.
    run(&["--force", &follower.id.0]);
    assert!(follower_result_superseded(&store, &follower.id));
    assert_eq!(std::fs::read(store.history_path(&home)).unwrap(), history);
    let after = std::fs::read(store.training_dir(&training).join("trained.json")).unwrap();
    assert_eq!(after, trained, "the training was kept");
    // Both: trained again, the old training kept aside.
    run(&["--force", "seed=1"]);
    let superseded = store
        .training_dir(&training)
        .join("superseded/trained-1.json");
    assert_eq!(std::fs::read(&superseded).unwrap(), trained);
    assert!(
        store.read_training(&training).unwrap().is_some(),
        "trained afresh"
    );
    assert_eq!(run_files(&results, "result.json").len(), 2);
}

fn follower_result_superseded(store: &ResultsDir, id: &RunId) -> bool {
    store.run_dir(id).join("superseded/result-1.json").exists()
        && store.read_result(id).unwrap().is_some()
}
