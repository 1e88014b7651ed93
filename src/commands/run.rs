//! `ctin-exp run`: a grid expanded, its results folder opened, and its runs scheduled by the
//! local executors or Slurm until each is committed.

use super::{AppError, default_report_dir, default_results_dir, load_plan, print_report_location};
use crate::cli::{CacheOptions, Locations, PolicyOverrides};
use crate::data::cache::DatasetCache;
use crate::plan::Plan;
use crate::sched::{
    ConsoleReporter, EventLog, Executor, MockExecutor, ProcessExecutor, StopFlag, SweepOptions,
    SweepSummary, Tee, run_sweep,
};
use crate::store::{ResultsDir, RunStatus};
use crate::train::TrainExecutor;
use std::path::Path;

/// How a sweep's runs are carried out. The local scheduler hands runs one by one to an
/// [`Executor`]; Slurm is not one: its driver submits the whole plan as one job array, which
/// the cluster schedules, and then watches the shared results folder for the commits (so it
/// needs the plan and the store, not one run at a time).
enum Driver {
    Local(Box<dyn Executor>),
    Slurm,
}

/// The driver a policy names; the process executor passes the cache options on to its runs.
fn driver_for(policy: &crate::spec::Policy, cache: &CacheOptions) -> Result<Driver, AppError> {
    use crate::spec::ExecutorKind;
    Ok(Driver::Local(match policy.executor {
        ExecutorKind::InProcess => Box::new(TrainExecutor::new(DatasetCache::new(cache.folder()))),
        ExecutorKind::Mock => Box::new(MockExecutor::default()),
        ExecutorKind::Process => {
            let mut executor = ProcessExecutor::this_binary(cache.as_args()).map_err(|source| {
                AppError::System {
                    what: "cannot find the ctin-exp binary".into(),
                    source,
                }
            })?;
            executor.timeout = policy.timeout_s.map(std::time::Duration::from_secs_f64);
            executor.retries = policy.retries;
            Box::new(executor)
        }
        ExecutorKind::Slurm => return Ok(Driver::Slurm),
    }))
}

pub(super) fn run_grid(
    grid_file: &Path,
    grid_overrides: &[String],
    locations: &Locations,
    jobs: Option<usize>,
    overrides: &PolicyOverrides,
    cache: &CacheOptions,
    verbose: bool,
) -> Result<(), AppError> {
    let mut plan = load_plan(grid_file, grid_overrides)?;
    if jobs == Some(0) {
        return Err(AppError::Usage("--jobs must be at least 1".into()));
    }
    apply_policy_overrides(&mut plan.policy, overrides)?;
    let results = locations
        .results
        .clone()
        .unwrap_or_else(|| default_results_dir(&plan.grid_name));
    let store = ResultsDir::new(&results);
    let _lock = store.lock_sweep()?;
    refuse_another_grids_folder(&store, &plan)?;
    keep_added_evaluations(&store, &mut plan);
    store.write_plan(&plan)?;
    retire_selected(&plan, &store, overrides)?;
    sweep_and_report(
        &plan, &plan, &store, jobs, overrides, locations, cache, verbose,
    )
}

/// Carries out `to_run` (the runs of `plan` to carry out now), then writes `plan`'s report;
/// the sweep's outcome decides the exit code. `run` and `evaluate` end here.
#[allow(clippy::too_many_arguments)]
pub(super) fn sweep_and_report(
    plan: &Plan,
    to_run: &Plan,
    store: &ResultsDir,
    jobs: Option<usize>,
    overrides: &PolicyOverrides,
    locations: &Locations,
    cache: &CacheOptions,
    verbose: bool,
) -> Result<(), AppError> {
    let store = store.clone();
    let cores = plan.sweep_cores(jobs);
    let stop = StopFlag::on_signals().map_err(|source| AppError::System {
        what: "failed to install signal handlers".into(),
        source,
    })?;
    let summary = sweep(to_run, &store, cores, &stop, overrides, cache, verbose)?;
    if overrides.detach {
        return Ok(());
    }
    let out = locations
        .report
        .clone()
        .unwrap_or_else(|| default_report_dir(&plan.grid_name));
    let report_options = crate::report::ReportOptions {
        templates_dir: Some(locations.templates.clone()),
        without_timings: false,
        pause_between_files: None,
    };
    let report = crate::report::render_report(&store, &out, &report_options)
        .map_err(AppError::from)
        .and_then(|output| print_report_location(&output));
    let sweep = if let Some(signal) = stop.requested() {
        Err(AppError::Interrupted {
            signal,
            interrupted: summary.interrupted,
        })
    } else if !summary.all_succeeded() {
        Err(AppError::RunsFailed {
            failed: summary.failed,
            diverged: summary.diverged,
            timed_out: summary.timed_out,
            unfinished: summary.not_finished + summary.interrupted,
        })
    } else {
        Ok(())
    };
    match (sweep, report) {
        // The sweep's own outcome decides the exit code (3 or 5 say what to do next); a report
        // that could not be written then (a full disk, say) is told, not hidden.
        (Err(sweep), Err(report)) => {
            eprintln!("warning: {report}");
            Err(sweep)
        }
        (sweep, report) => sweep.and(report),
    }
}

/// Run again means trained again, but only where nothing else refers to the training: a
/// shared training of a retired run is retired (to be trained afresh) once every run of it in
/// the plan is without a result. Retiring only some of them (a run that failed at evaluation,
/// say) keeps the training, and they evaluate it again: the others' results name its model.
fn retire_trainings_left_without_results(
    plan: &Plan,
    store: &ResultsDir,
    retired: &std::collections::BTreeSet<crate::plan::RunId>,
) -> Result<(), AppError> {
    for training in retired {
        let still_referred = plan
            .runs
            .iter()
            .filter(|r| r.training.as_ref() == Some(training))
            .any(|r| store.result_path(&r.id).exists());
        if !still_referred {
            store.retire_training(training)?;
        }
    }
    Ok(())
}

/// The runs `evaluate` added to this folder's plan (`PlannedRun::evaluation_of`) stay in it
/// while the runs they evaluate do: a `run` of the grid rewrites the plan, and their results
/// would otherwise drop out of the report.
fn keep_added_evaluations(store: &ResultsDir, plan: &mut Plan) {
    let Ok(existing) = store.read_plan() else {
        return;
    };
    let ids: std::collections::HashSet<crate::plan::RunId> =
        plan.runs.iter().map(|r| r.id.clone()).collect();
    for run in existing.runs {
        let evaluates_a_run_here = run
            .evaluation_of
            .as_ref()
            .is_some_and(|original| ids.contains(original));
        if evaluates_a_run_here && !ids.contains(&run.id) {
            for key in run.axes.keys() {
                if !plan.axis_keys.contains(key) {
                    plan.axis_keys.push(key.clone());
                }
            }
            plan.runs.push(run);
        }
    }
}

/// A results folder holds one grid's sweep: a grid of another name would replace its plan and
/// mix two sweeps' results in one report. (The same grid, edited, is the usual way to extend a
/// sweep. A plan that cannot be read, from an older version say, is replaced as before.)
fn refuse_another_grids_folder(store: &ResultsDir, plan: &Plan) -> Result<(), AppError> {
    if !store.plan_path().exists() {
        return Ok(());
    }
    match store.read_plan() {
        Ok(existing) if existing.grid_name != plan.grid_name => Err(AppError::Usage(format!(
            "{} holds the sweep of grid `{}`; grid `{}` would mix two sweeps in one folder: \
             give it its own folder with --results",
            store.root().display(),
            existing.grid_name,
            plan.grid_name
        ))),
        _ => Ok(()),
    }
}

/// The command line's policy options over the grid's `policy:`, validated together.
pub(super) fn apply_policy_overrides(
    policy: &mut crate::spec::Policy,
    overrides: &PolicyOverrides,
) -> Result<(), AppError> {
    if let Some(executor) = overrides.executor {
        policy.executor = executor;
    }
    // Checked with the rest of the policy, against the one schema.
    if let Some(timeout) = overrides.timeout {
        policy.timeout_s = Some(timeout);
    }
    if let Some(retries) = overrides.retries {
        policy.retries = retries;
    }
    policy.fail_fast |= overrides.fail_fast;
    if let Some(order) = overrides.order {
        policy.order = order;
    }
    if let Err(e) = policy.validate() {
        return Err(AppError::Usage(format!(
            "policy.{} (the grid's or the command line's): {}",
            e.path, e.message
        )));
    }
    Ok(())
}

/// Carries out the plan's runs with the policy's driver (local or Slurm), reporting to the
/// console and the results' `events.jsonl`.
fn sweep(
    plan: &Plan,
    store: &ResultsDir,
    cores: usize,
    stop: &StopFlag,
    overrides: &PolicyOverrides,
    cache: &CacheOptions,
    verbose: bool,
) -> Result<SweepSummary, AppError> {
    let options = SweepOptions {
        cores,
        stop: stop.clone(),
        fail_fast: plan.policy.fail_fast,
        order: plan.policy.order,
    };
    let mut reporter = Tee(vec![
        Box::new(ConsoleReporter::new(verbose)),
        Box::new(EventLog::new(&store.root().join("events.jsonl"))),
    ]);
    Ok(match driver_for(&plan.policy, cache)? {
        Driver::Slurm => {
            let threads = plan.threads_per_run();
            let slurm_options = crate::sched::slurm::SlurmOptions {
                program: std::env::current_exe().map_err(|source| AppError::System {
                    what: "cannot find the ctin-exp binary".into(),
                    source,
                })?,
                extra_args: cache.as_args(),
                slots: (cores / threads).max(1),
                sbatch_args: plan.policy.sbatch_args.clone(),
                warning_s: plan.policy.slurm_warning_s,
                retries: plan.policy.retries,
                detach: overrides.detach,
                stop: stop.clone(),
            };
            crate::sched::slurm::run_sweep(plan, store, &slurm_options, &mut reporter)?
        }
        Driver::Local(executor) => {
            if overrides.detach {
                return Err(AppError::Usage(
                    "--detach needs --executor slurm (a local sweep ends with its driver)".into(),
                ));
            }
            run_sweep(plan, store, executor.as_ref(), &options, &mut reporter)?
        }
    })
}

/// `--rerun-failed` / `--rerun-stale` / `--force`: moves the selected runs' results aside so
/// they run again.
fn retire_selected(
    plan: &Plan,
    store: &ResultsDir,
    overrides: &PolicyOverrides,
) -> Result<(), AppError> {
    if !overrides.rerun_failed && !overrides.rerun_stale && overrides.force.is_none() {
        return Ok(());
    }
    let mut retired = 0;
    let mut retired_trainings = std::collections::BTreeSet::new();
    // A run that starts from a retired run's weights is retired with it (the plan lists
    // parents first): its weights came from a model that is being trained again.
    let mut retired_runs = std::collections::BTreeSet::new();
    let mut descendants = 0;
    for run in &plan.runs {
        let parent_retired = run
            .parent
            .as_ref()
            .is_some_and(|parent| parent.results.is_none() && retired_runs.contains(&parent.id));
        let forced = overrides
            .force
            .as_deref()
            .is_some_and(|f| run.id.0.starts_with(f) || run.label.contains(f));
        let result = if overrides.rerun_failed || overrides.rerun_stale {
            store.read_result(&run.id)?
        } else {
            None
        };
        let failed = overrides.rerun_failed
            && matches!(
                result.as_ref().map(|r| r.status),
                Some(RunStatus::Failed | RunStatus::Diverged | RunStatus::TimedOut)
            );
        let stale =
            overrides.rerun_stale && result.as_ref().is_some_and(|r| !r.made_by_this_code());
        if (forced || failed || stale || parent_retired) && store.retire_result(&run.id)? {
            retired += 1;
            retired_trainings.extend(run.training.clone());
            retired_runs.insert(run.id.clone());
            if parent_retired && !(forced || failed || stale) {
                descendants += 1;
            }
        }
    }
    if descendants > 0 {
        eprintln!(
            "{descendants} of them start from the weights of a run moved aside (train.init_from)"
        );
    }
    retire_trainings_left_without_results(plan, store, &retired_trainings)?;
    if let Some(filter) = &overrides.force
        && retired == 0
        && !overrides.rerun_failed
        && !overrides.rerun_stale
    {
        let matched = plan
            .runs
            .iter()
            .any(|r| r.id.0.starts_with(filter.as_str()) || r.label.contains(filter.as_str()));
        if !matched {
            return Err(AppError::Usage(format!(
                "--force {filter:?} matches no run of the plan (give an id prefix or part of a label)"
            )));
        }
    }
    eprintln!("{retired} finished run(s) moved aside to run again");
    Ok(())
}
