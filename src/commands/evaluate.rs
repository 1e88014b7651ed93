//! `ctin-exp evaluate RESULTS [key=value ...]`: the committed runs of a sweep evaluated again
//! under other evaluation settings (`spec::evaluation`: `test_on`, `eval.*`,
//! `preprocess.orientation_test`, `preprocess.eval_step`), without training. Each new
//! evaluation is a run of its own, added to the folder's plan beside the run it re-evaluates
//! (`PlannedRun::evaluation_of`), with its own id and committed result, so `report`, `compare`
//! and `status` see it and a kill -9 loses nothing: the plan is written before anything runs,
//! each result is committed once, and the same command again carries out what is left.

use super::run::sweep_and_report;
use super::{AppError, results_dir};
use crate::cli::{CacheOptions, Locations, PolicyOverrides};
use crate::plan::{Plan, PlannedRun, variant_label};
use crate::spec::evaluation::is_evaluation_key;
use crate::spec::{Grid, RunSpec};
use crate::store::{ResultsDir, RunStatus};
use std::collections::BTreeMap;
use std::path::Path;

pub(super) fn evaluate(
    results: &Path,
    overrides: &[String],
    locations: &Locations,
    jobs: Option<usize>,
    policy: &PolicyOverrides,
    cache: &CacheOptions,
    verbose: bool,
) -> Result<(), AppError> {
    if policy.rerun_failed || policy.rerun_stale || policy.force.is_some() || policy.detach {
        return Err(AppError::Usage(
            "evaluate takes no --force, --rerun-failed, --rerun-stale or --detach: it adds \
             evaluations and carries out those without a result"
                .into(),
        ));
    }
    if jobs == Some(0) {
        return Err(AppError::Usage("--jobs must be at least 1".into()));
    }
    let keys = override_keys(overrides)?;
    let store = results_dir(results)?;
    let _lock = store.lock_sweep()?;
    let mut plan = store.read_plan()?;
    super::run::apply_policy_overrides(&mut plan.policy, policy)?;
    let added = evaluations(&plan, &store, overrides, &keys)?;
    if added.is_empty() {
        return Err(AppError::Usage(format!(
            "{}: nothing new to evaluate (a run must be committed, a network's training finished, \
             and the values must differ from the runs' own; run the sweep first)",
            results.display()
        )));
    }
    let known: std::collections::HashSet<_> = plan.runs.iter().map(|r| r.id.clone()).collect();
    let fresh: Vec<PlannedRun> = added
        .iter()
        .filter(|r| !known.contains(&r.id))
        .cloned()
        .collect();
    for key in &keys {
        if !plan.axis_keys.contains(key) {
            plan.axis_keys.push(key.clone());
        }
    }
    plan.runs.extend(fresh);
    // Written before anything runs: a killed `evaluate` leaves a plan that names every
    // evaluation it was asked for, and the same command (or `run`, `report`) finds them.
    store.write_plan(&plan)?;
    let to_run = Plan {
        runs: added,
        ..plan.clone()
    };
    sweep_and_report(
        &plan, &to_run, &store, jobs, policy, locations, cache, verbose,
    )
}

/// The keys the overrides set, each refused unless it is an evaluation key (or a dataset's
/// `roots.NAME`, which says where a `test_on` dataset lives).
fn override_keys(overrides: &[String]) -> Result<Vec<String>, AppError> {
    if overrides.is_empty() {
        return Err(AppError::Usage(
            "evaluate needs at least one key=value, e.g. test_on=tumvi or \
             preprocess.orientation_test=ground_truth,device"
                .into(),
        ));
    }
    let mut keys = Vec::new();
    for text in overrides {
        let Some((key, _)) = text.split_once('=') else {
            return Err(AppError::Usage(format!(
                "`{text}`: expected key=value (or key=a,b for several evaluations)"
            )));
        };
        let key = key.trim();
        if key.starts_with("roots.") {
            continue;
        }
        if !is_evaluation_key(key) {
            return Err(AppError::Usage(format!(
                "`{text}`: {key} is not an evaluation key; evaluate tests trained models again \
                 and can set only test_on, eval.*, preprocess.orientation_test and \
                 preprocess.eval_step (to change what is trained, edit the grid and run it)"
            )));
        }
        keys.push(key.to_string());
    }
    Ok(keys)
}

/// The evaluations of every committed run of the plan (a network's with a finished training,
/// or a baseline's, which trains nothing) under the overrides: one run per combination of
/// their values, labelled with the run's axes and the overrides' keys.
fn evaluations(
    plan: &Plan,
    store: &ResultsDir,
    overrides: &[String],
    keys: &[String],
) -> Result<Vec<PlannedRun>, AppError> {
    let mut added = Vec::new();
    let mut added_ids = std::collections::HashSet::new();
    for original in &plan.runs {
        let Some(record) = store.read_result(&original.id)? else {
            continue;
        };
        if !matches!(record.status, RunStatus::Completed | RunStatus::TimedOut) {
            continue;
        }
        if let Some(training) = &original.training
            && store.read_training(training)?.is_none()
        {
            eprintln!(
                "note: run {} ({}) has no finished shared training to evaluate (retired, or \
                 committed by a version before trainings were shared); left out",
                original.id, original.label
            );
            continue;
        }
        let mut grid = base_grid(plan, original)?;
        grid.apply_overrides(overrides)?;
        let expanded = crate::plan::expand(&grid)?;
        for mut run in expanded.runs {
            // A warm start keeps the parent it was planned with (the one-run grid has no
            // parent to find): its config, hence its ids, are the original's but for the
            // evaluation keys.
            if original.parent.is_some() {
                run.spec.train.init_from = original.spec.train.init_from.clone();
                run.parent = original.parent.clone();
                run.id = crate::plan::RunId::of_run(
                    &run.spec,
                    run.data_fingerprint.as_deref(),
                    run.test_fingerprint.as_deref(),
                );
                run.training = run.training.as_ref().map(|_| {
                    crate::plan::RunId::of_training(&run.spec, run.data_fingerprint.as_deref())
                });
            }
            // Only evaluation keys changed, so the training is the same, unless the data the
            // run trained on changed since (its fingerprint is part of the training's id).
            if run.training != original.training {
                return Err(AppError::Usage(format!(
                    "run {} ({}): its training dataset has changed since it was trained, so \
                     its model cannot be evaluated as the same training; run the grid to train \
                     on the new data",
                    original.id, original.label
                )));
            }
            let mut axes: BTreeMap<String, String> = original.axes.clone();
            for key in keys {
                axes.insert(key.clone(), value_of(&run.spec, key));
            }
            run.label = format!("{} seed={}", variant_label(&axes), run.seed);
            run.axes = axes;
            // An evaluation of an evaluation evaluates the grid's run too: the plan keeps it
            // while that run is in the grid.
            run.evaluation_of = Some(
                original
                    .evaluation_of
                    .clone()
                    .unwrap_or_else(|| original.id.clone()),
            );
            // Two runs that differ only in a key the overrides set give one evaluation.
            if run.id != original.id && added_ids.insert(run.id.clone()) {
                added.push(run);
            }
        }
    }
    Ok(added)
}

/// A grid of one run: its resolved spec as the base (so defaults and manifests under it change
/// nothing), its seed, anchored at the sweep's grid file (where `test_on` names are looked up).
fn base_grid(plan: &Plan, original: &PlannedRun) -> Result<Grid, AppError> {
    let mut base = serde_yaml::to_value(&original.spec).expect("a spec always serialises");
    if let Some(map) = base.as_mapping_mut() {
        match &original.spec.test_on {
            Some(test) => {
                map.insert("test_on".into(), test.manifest.clone().into());
            }
            None => {
                map.remove("test_on");
            }
        }
        map.remove("seed");
        // Resolved, it names the parent's id, which a grid of one run cannot find: the
        // evaluations take the original's parent back after expansion.
        if let Some(train) = map.get_mut("train").and_then(|t| t.as_mapping_mut()) {
            train.remove("init_from");
        }
    }
    let mut grid = serde_yaml::Mapping::new();
    grid.insert("name".into(), plan.grid_name.clone().into());
    grid.insert("base".into(), base);
    grid.insert("seeds".into(), vec![original.seed].into());
    let text = serde_yaml::to_string(&grid).expect("a grid always serialises");
    Ok(Grid::parse(Path::new(&plan.grid_file), text)?)
}

/// An evaluation key's value in a spec, as the labels write axis values.
fn value_of(spec: &RunSpec, key: &str) -> String {
    if key == "test_on" {
        return spec
            .test_on
            .as_ref()
            .map_or("null".into(), |t| t.manifest.clone());
    }
    let mut value = serde_yaml::to_value(spec).expect("a spec always serialises");
    for part in key.split('.') {
        value = value.get(part).cloned().unwrap_or(serde_yaml::Value::Null);
    }
    crate::plan::value_text(&value)
}
