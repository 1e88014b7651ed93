//! Warm starts (issue 26): `train.init_from` names the run whose best weights a run starts from.
//! The parent's RunId is part of the child's; a parent that cannot be found, is ambiguous, is
//! another network or is uncommitted (in another sweep) is a plan-time error at the value;
//! parents are planned and trained first; `--force` on a parent retrains its children too.
//!
//! Whether a child really starts from its parent's weights is told by a learning rate too small
//! to move any weight (1e-12, far below f32's resolution of weights near 0.1): the child's best
//! weights are then its starting weights, byte for byte. Were `init_from` ignored, they would be
//! its own initialisation, which is not its parent's.

use crate::common::{ctin_exp, stderr, stdout, write};
use ctin_exp::plan::{Plan, RunId};
use ctin_exp::spec::Grid;
use ctin_exp::store::ResultsDir;
use std::path::Path;

/// Pre-training on synthetic walks, training from scratch on the TUM-VI rooms, and fine-tuning
/// there from the pre-training (a zip of the dataset and the start), for each seed.
const WARM_GRID: &str = "\
name: warm
base:
  dataset: { subjects: 3, seen_subjects: 2, sequences_per_subject: 3, duration_s: 30.0 }
  preprocess: { train_step: 20, eval_step: 50 }
  model: { name: r_tcn, preset: tiny }
  train: { epochs: 2, batch_size: 32, patience: 2, max_windows_per_epoch: 192 }
zip:
  - dataset.manifest: [synthetic, tumvi, tumvi]
    train.init_from: [null, null, \"dataset.manifest=synthetic seed={seed}\"]
    train.lr: [1.0e-3, 1.0e-12, 1.0e-12]
seeds: [1]
";

fn crate_dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn plan_of(dir: &Path, text: &str) -> Result<Plan, ctin_exp::spec::SpecError> {
    let file = write(dir, "grid.yaml", text);
    let grid = Grid::load(&file)?;
    ctin_exp::plan::expand(&grid)
}

/// The run of `plan` whose label contains every part.
fn run_labelled<'a>(plan: &'a Plan, parts: &[&str]) -> &'a ctin_exp::plan::PlannedRun {
    let found: Vec<_> = plan
        .runs
        .iter()
        .filter(|r| parts.iter().all(|p| r.label.contains(p)))
        .collect();
    assert_eq!(found.len(), 1, "{parts:?} in {:?}", labels(plan));
    found[0]
}

/// The weights of a run's `model.bpk`, every parameter's values in the network's own order
/// (loaded into the run's network: the file's header order and parameter ids are not the
/// network's, so its bytes cannot be compared).
fn weights_of(store: &ResultsDir, run: &ctin_exp::plan::PlannedRun) -> Vec<f32> {
    use burn::module::{Module, ModuleVisitor, Param};
    use burn::tensor::{Device, Tensor};
    struct Collect(Vec<f32>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.0.extend(
                param
                    .val()
                    .into_data()
                    .try_to_vec::<f32>()
                    .expect("f32 weights"),
            );
        }
    }
    let bytes = std::fs::read(store.model_path(&run.id)).unwrap();
    let template = ctin_exp::model::init_network(&run.spec, &Device::flex()).unwrap();
    let network = ctin_exp::model::load_network(template, &bytes).unwrap();
    let mut collect = Collect(Vec::new());
    network.visit(&mut collect);
    collect.0
}

/// The largest difference between two networks' weights (of one architecture).
fn weight_distance(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "the same architecture");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// At lr 1e-12 a weight moves by about 1e-12 per step (Adam's step is about lr): far below
/// anything a different initialisation or 1e-3 training gives.
const UNMOVED: f32 = 1e-7;

fn labels(plan: &Plan) -> Vec<&str> {
    plan.runs.iter().map(|r| r.label.as_str()).collect()
}

const FINE_TUNED: &str = "train.init_from=dataset.manifest";
const PRE_TRAINED: &str = "dataset.manifest=synthetic train.init_from=null";

#[test]
fn a_warm_start_names_its_parent_in_its_run_id_and_is_planned_after_it() {
    let dir = tempfile::tempdir().unwrap();
    let plan = plan_of(dir.path(), WARM_GRID).unwrap();
    assert_eq!(plan.runs.len(), 3);
    let parent = run_labelled(&plan, &[PRE_TRAINED]);
    let child = run_labelled(&plan, &[FINE_TUNED]);
    let scratch = run_labelled(&plan, &["dataset.manifest=tumvi", "train.init_from=null"]);
    let linked = child.parent.as_ref().expect("the child has a parent");
    assert_eq!(linked.id, parent.id);
    assert!(linked.results.is_none(), "a run of this plan");
    // The child's config names the parent's training (which its evaluations would share).
    let training = parent.training.as_ref().expect("a network's training");
    assert_eq!(child.spec.train.init_from.as_ref(), Some(&training.0));
    assert!(scratch.parent.is_none() && scratch.spec.train.init_from.is_none());
    let position = |id: &RunId| plan.runs.iter().position(|r| &r.id == id).unwrap();
    assert!(
        position(&parent.id) < position(&child.id),
        "{:?}",
        labels(&plan)
    );
    // A run without a warm start serialises no `init_from`: its RunId is what it was before.
    let json = ctin_exp::plan::canonical_json(&scratch.spec);
    assert!(!json.contains("init_from"), "{json}");

    // The parent's identity is part of the child's: another pre-training, another child (and
    // the same run from scratch).
    let other = plan_of(
        dir.path(),
        &WARM_GRID.replace("train.lr: [1.0e-3,", "train.lr: [2.0e-3,"),
    )
    .unwrap();
    assert_ne!(run_labelled(&other, &[PRE_TRAINED]).id, parent.id);
    assert_ne!(run_labelled(&other, &[FINE_TUNED]).id, child.id);
    assert_eq!(
        run_labelled(&other, &["dataset.manifest=tumvi", "train.init_from=null"]).id,
        scratch.id
    );
    // Named by its RunId instead of its axis values, the same parent: the same child.
    let by_id = plan_of(
        dir.path(),
        &WARM_GRID.replace("dataset.manifest=synthetic seed={seed}", &parent.id.0),
    )
    .unwrap();
    assert_eq!(
        run_labelled(&by_id, &[&format!("train.init_from={}", parent.id)])
            .spec
            .train
            .init_from,
        child.spec.train.init_from
    );
    // Its training id too: two evaluations of the child still share one training.
    let evaluated = plan_of(
        dir.path(),
        &format!("{WARM_GRID}test_on: [synthetic, tumvi]\n"),
    )
    .unwrap();
    let children: Vec<_> = evaluated
        .runs
        .iter()
        .filter(|r| r.label.contains(FINE_TUNED))
        .collect();
    assert_eq!(children.len(), 2);
    assert_eq!(children[0].training, children[1].training);
    assert!(children.iter().all(|c| c.parent.is_some()));
}

#[test]
fn a_warm_start_that_names_no_run_several_runs_another_network_or_itself_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let refused = |text: &str, expected: &str| {
        let file = write(dir.path(), "grid.yaml", text);
        let output = ctin_exp(
            crate_dir(),
            &["plan", file.to_str().unwrap(), "--no-estimate"],
        );
        let said = stderr(&output);
        assert_eq!(output.status.code(), Some(2), "{said}");
        assert!(said.contains(expected), "expected {expected:?} in: {said}");
        // The error names the file and the line of the value.
        assert!(said.contains("grid.yaml:"), "{said}");
        assert!(said.contains("init_from"), "{said}");
    };
    let selector = "\"dataset.manifest=synthetic seed={seed}\"";
    refused(
        &WARM_GRID.replace(selector, "\"dataset.manifest=ridi seed={seed}\""),
        "names no run of this grid",
    );
    refused(
        &WARM_GRID
            .replace(selector, "\"dataset.manifest=synthetic\"")
            .replace("seeds: [1]", "seeds: [1, 2]"),
        "names 2 runs of this grid",
    );
    refused(
        &WARM_GRID.replace(selector, "\"dataset.manifest=synthetic seed={sed}\""),
        "{sed} names no axis of this run",
    );
    refused(
        &WARM_GRID
            .replace(
                "  model: { name: r_tcn, preset: tiny }\n",
                "  model: { preset: tiny }\n",
            )
            .replace("zip:\n", "axes:\n  model.name: [r_tcn, r_lstm]\nzip:\n")
            .replace(
                selector,
                "\"dataset.manifest=synthetic model.name=r_lstm seed={seed}\"",
            ),
        "a warm start needs the same `model.*`",
    );
    refused(
        "name: cycle\nbase: { model: { name: r_tcn, preset: tiny } }\ninclude:\n  - { train.lr: 1.0e-3, train.init_from: \"train.lr=2.0e-3\" }\n  - { train.lr: 2.0e-3, train.init_from: \"train.lr=1.0e-3\" }\n",
        "form a cycle",
    );
    refused(
        "name: base\nbase: { model: { name: r_tcn, preset: tiny } }\naxes:\n  model.name: [pdr, r_tcn]\n  train.init_from: [null, \"model.name=pdr\"]\nexclude:\n  - { model.name: pdr, train.init_from: \"model.name=pdr\" }\n",
        "is the baseline `pdr`",
    );
    refused(
        &WARM_GRID.replace(
            selector,
            &format!("\"{}#seed=1\"", dir.path().join("nowhere").display()),
        ),
        "no sweep has run in",
    );
}

#[test]
fn a_child_starts_from_its_parents_best_weights_after_it_and_is_retrained_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write(dir.path(), "grid.yaml", WARM_GRID);
    let results = dir.path().join("results");
    let report = dir.path().join("report");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "run",
            grid.to_str().unwrap(),
            "--results",
            results.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
            // A worker free for the child from the start: only the parent's commit holds it.
            "--jobs",
            "3",
        ];
        args.extend_from_slice(extra);
        let output = ctin_exp(crate_dir(), &args);
        assert!(output.status.success(), "{}", stderr(&output));
        output
    };
    run(&[]);
    let store = ResultsDir::new(&results);
    let plan = store.read_plan().unwrap();
    let parent = run_labelled(&plan, &[PRE_TRAINED]);
    let child = run_labelled(&plan, &[FINE_TUNED]);
    let scratch = run_labelled(&plan, &["dataset.manifest=tumvi", "train.init_from=null"]);
    let weights = |id: &RunId| {
        let run = plan.runs.iter().find(|r| &r.id == id).unwrap();
        weights_of(&store, run)
    };
    let distance = weight_distance(&weights(&child.id), &weights(&parent.id));
    assert!(
        distance < UNMOVED,
        "the fine-tuning starts from (and, at lr 1e-12, keeps) the pre-training's best weights: \
         {distance}"
    );
    let distance = weight_distance(&weights(&scratch.id), &weights(&parent.id));
    assert!(
        distance > 1e-3,
        "the run from scratch starts from its own initialisation: {distance}"
    );
    // With a worker free for it, the child still started only once its parent had committed:
    // started earlier, it would have waited for the parent ("waits for …") or ended without a
    // result ("has no result yet"). (The events of two workers may interleave either way
    // round between a commit and its event, so their order proves nothing.)
    let events = std::fs::read_to_string(results.join("events.jsonl")).unwrap();
    assert!(
        events.lines().any(|l| l.contains(&child.id.0)
            && l.contains("starts from the best weights of its parent run")),
        "{events}"
    );
    assert!(
        !events.contains("has no result yet") && !events.contains("waits for its parent"),
        "{events}"
    );
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(
        html.contains("warm starts"),
        "the conventions box names them"
    );

    // Training the parent again retrains its child (its weights came from the old parent),
    // not the run from scratch.
    let before = store.read_result(&scratch.id).unwrap().unwrap();
    let forced = run(&["--force", &parent.id.0]);
    assert!(
        stderr(&forced).contains("1 of them start from the weights of a run moved aside"),
        "{}",
        stderr(&forced)
    );
    assert_eq!(store.read_result(&scratch.id).unwrap().unwrap(), before);
    assert!(weight_distance(&weights(&child.id), &weights(&parent.id)) < UNMOVED);
    let superseded = store.run_dir(&child.id).join("superseded");
    assert!(
        superseded.is_dir(),
        "the child's first result was kept aside"
    );

    // `evaluate` re-evaluates the warm-started run like any other, keeping its parent.
    let evaluated = ctin_exp(
        crate_dir(),
        &[
            "evaluate",
            results.to_str().unwrap(),
            "eval.rte_seconds=30",
            "--report",
            report.to_str().unwrap(),
        ],
    );
    assert!(evaluated.status.success(), "{}", stderr(&evaluated));
    let after = store.read_plan().unwrap();
    assert_eq!(after.runs.len(), 6, "{:?}", labels(&after));
    let evaluation = run_labelled(&after, &[FINE_TUNED, "eval.rte_seconds=30"]);
    assert_eq!(evaluation.parent.as_ref().map(|p| &p.id), Some(&parent.id));
    assert_eq!(
        evaluation.training, child.training,
        "an evaluation of the child's training"
    );
    assert!(store.read_result(&evaluation.id).unwrap().is_some());
}

#[test]
fn a_warm_start_from_another_sweep_needs_it_committed_and_loads_its_weights() {
    let dir = tempfile::tempdir().unwrap();
    let synthetic = crate_dir().join("datasets/synthetic.yaml");
    let manifest = synthetic.display();
    let pre = write(
        dir.path(),
        "pre.yaml",
        &format!(
            "name: pre\nbase:\n  dataset: {{ manifest: {manifest}, subjects: 3, seen_subjects: 2, sequences_per_subject: 3, duration_s: 30.0 }}\n  preprocess: {{ train_step: 20, eval_step: 50 }}\n  model: {{ name: r_tcn, preset: tiny }}\n  train: {{ epochs: 2, batch_size: 32, patience: 2, max_windows_per_epoch: 192 }}\nseeds: [1, 2]\n"
        ),
    );
    // The grid form: `pre.yaml` beside this grid, its sweep where `run` puts it
    // (results/pre under the current folder, here the temporary one).
    let fine = write(
        dir.path(),
        "fine.yaml",
        &std::fs::read_to_string(&pre)
            .unwrap()
            .replace("name: pre", "name: fine")
            .replace("seeds: [1, 2]", "seeds: [2]")
            .replace(
                "max_windows_per_epoch: 192 }",
                "max_windows_per_epoch: 192, lr: 1.0e-12, init_from: \"pre.yaml#seed={seed}\" }",
            ),
    );
    let ctin = |args: &[&str]| ctin_exp(dir.path(), args);
    let early = ctin(&["plan", "fine.yaml", "--no-estimate"]);
    assert_eq!(early.status.code(), Some(2), "{}", stderr(&early));
    assert!(
        stderr(&early).contains("no sweep has run in results/pre"),
        "{}",
        stderr(&early)
    );
    assert!(!dir.path().join("results/fine").exists(), "nothing written");
    // Planned but not run (its plan written, as `run` writes it before anything runs): the
    // parent has no result yet.
    let pre_plan = ctin_exp::plan::expand(&Grid::load(&pre).unwrap()).unwrap();
    std::fs::create_dir_all(dir.path().join("results/pre")).unwrap();
    ResultsDir::new(dir.path().join("results/pre"))
        .write_plan(&pre_plan)
        .unwrap();
    let uncommitted = ctin(&["plan", "fine.yaml", "--no-estimate"]);
    assert_eq!(uncommitted.status.code(), Some(2));
    assert!(
        stderr(&uncommitted).contains("has no result yet"),
        "{}",
        stderr(&uncommitted)
    );
    let ran = ctin(&["run", "pre.yaml", "--report", "report-pre"]);
    assert!(ran.status.success(), "{}", stderr(&ran));
    let shown = ctin(&["plan", fine.to_str().unwrap(), "--no-estimate"]);
    assert!(shown.status.success(), "{}", stderr(&shown));
    assert!(
        stdout(&shown).contains("starts from the weights of"),
        "{}",
        stdout(&shown)
    );
    let ran = ctin(&["run", "fine.yaml", "--report", "report-fine"]);
    assert!(ran.status.success(), "{}", stderr(&ran));
    let parents = ResultsDir::new(dir.path().join("results/pre"));
    let children = ResultsDir::new(dir.path().join("results/fine"));
    let parent = run_labelled(&parents.read_plan().unwrap(), &["seed=2"]).clone();
    let child = children.read_plan().unwrap().runs[0].clone();
    assert_eq!(child.parent.as_ref().map(|p| &p.id), Some(&parent.id));
    let distance = weight_distance(
        &weights_of(&children, &child),
        &weights_of(&parents, &parent),
    );
    assert!(
        distance < UNMOVED,
        "seed 2's child starts from seed 2's pre-training: {distance}"
    );
}

#[test]
fn slurm_submits_the_children_as_an_array_that_waits_for_their_parents() {
    let Some(_slurm) = crate::slurm::slurm_asked_for() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // Two pre-trainings and their two fine-tunings: two generations, two arrays.
    let grid = write(
        dir.path(),
        "grid.yaml",
        &WARM_GRID.replace("seeds: [1]", "seeds: [1, 2]"),
    );
    let results = dir.path().join("results");
    let output = ctin_exp(
        crate_dir(),
        &[
            "run",
            grid.to_str().unwrap(),
            "--results",
            results.to_str().unwrap(),
            "--report",
            dir.path().join("report").to_str().unwrap(),
            "--executor",
            "slurm",
        ],
    );
    let said = stderr(&output);
    assert!(output.status.success(), "{said}");
    let first = said
        .split("submitted Slurm job array ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .unwrap_or_else(|| panic!("no job submitted: {said}"));
    assert!(
        said.contains(&format!(
            "of 2 task(s), to start after job {first} (their warm starts' parents)"
        )),
        "{said}"
    );
    let store = ResultsDir::new(&results);
    let plan = store.read_plan().unwrap();
    for seed in ["seed=1", "seed=2"] {
        let parent = run_labelled(&plan, &[PRE_TRAINED, seed]);
        let child = run_labelled(&plan, &[FINE_TUNED, seed]);
        let distance = weight_distance(&weights_of(&store, child), &weights_of(&store, parent));
        assert!(distance < UNMOVED, "{seed}: {distance}");
    }
    let lists = std::fs::read_to_string(results.join("slurm/runs-2.txt")).unwrap();
    assert_eq!(
        lists.lines().count(),
        2,
        "the second array holds the children: {lists}"
    );
    // No child started before its parent had committed (it would have ended without a result
    // and been resubmitted, in a third list).
    assert!(!results.join("slurm/runs-3.txt").exists(), "{said}");
    assert!(!said.contains("has no result yet"), "{said}");
}
