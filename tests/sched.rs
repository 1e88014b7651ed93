//! The local scheduler: failures are results, the sweep goes on, commits happen once.

use ctin_exp::plan::{PlannedRun, expand};
use ctin_exp::sched::{
    Executor, MockExecutor, Outcome, Reporter, RunContext, RunEvent, StopFlag, SweepOptions,
    run_sweep,
};
use ctin_exp::spec::Grid;
use ctin_exp::store::{ResultsDir, RunState, RunStatus};
use std::path::Path;

/// The mock executor, except that the run with this label panics.
struct PanicsOn(&'static str);

impl Executor for PanicsOn {
    fn name(&self) -> &'static str {
        "mock"
    }
    fn execute(&self, run: &PlannedRun, context: &RunContext) -> Outcome {
        if run.label == self.0 {
            panic!("injected failure");
        }
        MockExecutor::default().execute(run, context)
    }
}

#[derive(Default)]
struct Collect(Vec<RunEvent>);

impl Reporter for Collect {
    fn report(&mut self, event: &RunEvent) {
        self.0.push(event.clone());
    }
}

fn plan() -> ctin_exp::plan::Plan {
    let text = "name: s\naxes:\n  model.name: [r_resnet, r_tcn]\nseeds: [1, 2, 3]\n";
    expand(&Grid::parse(Path::new("s.yaml"), text.into()).unwrap()).unwrap()
}

#[test]
fn a_panicking_run_is_recorded_as_failed_and_the_sweep_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let store = ResultsDir::new(dir.path());
    let plan = plan();
    let mut events = Collect::default();
    let options = SweepOptions {
        cores: 2,
        ..SweepOptions::default()
    };
    let summary = run_sweep(
        &plan,
        &store,
        &PanicsOn("model.name=r_tcn seed=2"),
        &options,
        &mut events,
    )
    .unwrap();
    assert_eq!((summary.completed, summary.failed), (5, 1));
    let failed = plan
        .runs
        .iter()
        .find(|r| r.label == "model.name=r_tcn seed=2")
        .unwrap();
    let record = store.read_result(&failed.id).unwrap().unwrap();
    assert_eq!(record.status, RunStatus::Failed);
    assert!(record.message.unwrap().contains("injected failure"));
    // Every run is committed exactly once; a second sweep runs nothing.
    for run in &plan.runs {
        assert!(matches!(store.state(&run.id).unwrap(), RunState::Done(_)));
    }
    let again = run_sweep(
        &plan,
        &store,
        &MockExecutor::default(),
        &options,
        &mut Collect::default(),
    )
    .unwrap();
    assert_eq!(again.already_done, 6);
    assert_eq!(again.completed, 0);
}

#[test]
fn a_result_is_never_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    let store = ResultsDir::new(dir.path());
    let plan = plan();
    let run = &plan.runs[0];
    let (sender, _receiver) = std::sync::mpsc::channel();
    let _lock = store.begin_attempt(&run.id).unwrap().unwrap();
    let context = RunContext {
        store: &store,
        events: sender,
        stop: StopFlag::new(),
    };
    let mut record = MockExecutor::default()
        .execute(run, &context)
        .record()
        .unwrap();
    assert!(store.commit_result(&record).unwrap());
    record.status = RunStatus::Failed;
    assert!(
        !store.commit_result(&record).unwrap(),
        "the second commit is refused"
    );
    assert_eq!(
        store.read_result(&run.id).unwrap().unwrap().status,
        RunStatus::Completed
    );
    // A live attempt holds the run: another attempt cannot take it.
    assert!(store.begin_attempt(&plan.runs[1].id).unwrap().is_some());
    let held = store.begin_attempt(&run.id).unwrap();
    assert!(
        held.is_none(),
        "flock is per open file: a second attempt sees the lock"
    );
}

#[test]
fn a_second_sweep_on_the_same_results_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let store = ResultsDir::new(dir.path());
    let _first = store.lock_sweep().unwrap();
    let error = store.lock_sweep().unwrap_err();
    assert!(
        error
            .to_string()
            .contains("in use by another `ctin-exp run`"),
        "{error}"
    );
}
