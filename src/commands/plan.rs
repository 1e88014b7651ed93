//! `ctin-exp plan`: the runs a grid expands to, and an estimate of their wall time.

use super::{AppError, default_results_dir, warn_unused_roots};
use crate::cli::{CacheOptions, Locations};
use crate::data::cache::DatasetCache;
use crate::plan;
use crate::spec::Grid;
use crate::store::{ResultsDir, RunState};
use std::io::Write;
use std::path::Path;

/// `estimate`: where datasets and measured throughputs are cached, or `None` to list only.
///
/// (Long: the plan command's output in order: the runs, the data it is missing, then the
/// estimate.)
pub(super) fn plan_grid(
    grid_file: &Path,
    grid_overrides: &[String],
    locations: &Locations,
    json: bool,
    jobs: Option<usize>,
    estimate: Option<&CacheOptions>,
) -> Result<(), AppError> {
    if jobs == Some(0) {
        return Err(AppError::Usage("--jobs must be at least 1".into()));
    }
    let mut grid = Grid::load(grid_file)?;
    grid.apply_overrides(grid_overrides)?;
    let (plan, missing) = plan::expand_listing_missing(&grid)?;
    super::check_parents_committed(&plan, &grid)?;
    warn_unused_roots(&grid, &plan);
    let results = locations
        .results
        .clone()
        .unwrap_or_else(|| default_results_dir(&plan.grid_name));
    let store = ResultsDir::new(&results);
    let mut states = Vec::with_capacity(plan.runs.len());
    for run in &plan.runs {
        states.push(store.state(&run.id)?);
    }
    // What each run costs: a training, or only an evaluation (of a training another run of
    // the plan trains, or that has finished). Only trainings are estimated.
    let mut trainings_seen = std::collections::HashSet::new();
    let mut roles = Vec::with_capacity(plan.runs.len());
    for (run, state) in plan.runs.iter().zip(&states) {
        let role = match &run.training {
            _ if matches!(state, RunState::Done(_)) => Role::Done,
            None => Role::Trains,
            Some(training) if store.read_training(training)?.is_some() => Role::EvaluatesFinished,
            Some(training) if !trainings_seen.insert(training.clone()) => Role::EvaluatesShared,
            Some(_) => Role::Trains,
        };
        roles.push(role);
    }
    let to_do: Vec<bool> = roles.iter().map(|role| *role == Role::Trains).collect();
    let threads = plan.threads_per_run();
    let cores = plan.sweep_cores(jobs);
    let estimated = estimate.map(|cache| {
        let mut throughputs = crate::estimate::ThroughputStore::open(
            cache.folder().map(|folder| folder.join("throughput.json")),
        );
        let datasets = DatasetCache::new(cache.folder());
        let estimated =
            crate::estimate::estimate(&plan, &to_do, cores, &mut throughputs, &datasets);
        (estimated, throughputs)
    });

    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "grid {} ({}): {} runs; results in {}",
        plan.grid_name,
        plan.grid_file,
        plan.runs.len(),
        results.display()
    )?;
    let mut done = 0;
    for (index, (run, state)) in plan.runs.iter().zip(&states).enumerate() {
        let state_text = match state {
            _ if run.data_missing() => "no dataset".to_string(),
            RunState::Pending if roles[index] == Role::EvaluatesFinished => {
                "to evaluate".to_string()
            }
            RunState::Pending if roles[index] == Role::EvaluatesShared => {
                "to evaluate (shared)".to_string()
            }
            RunState::Pending => "to run".to_string(),
            RunState::Running => "running elsewhere".to_string(),
            RunState::Done(status) => {
                done += 1;
                format!("done ({})", status.name())
            }
        };
        let id = if run.data_missing() {
            "-".repeat(16)
        } else {
            run.id.to_string()
        };
        let time = match estimated.as_ref().map(|(e, _)| &e.runs[index]) {
            Some(crate::estimate::RunEstimate::Seconds(s)) => {
                format!("~{}", crate::estimate::human_duration(*s))
            }
            Some(crate::estimate::RunEstimate::Assumed { seconds, .. }) => {
                format!("~{}*", crate::estimate::human_duration(*seconds))
            }
            Some(crate::estimate::RunEstimate::Baseline) => "seconds".to_string(),
            _ => String::new(),
        };
        writeln!(out, "  {id}  {state_text:<18} {time:>12}  {}", run.label)?;
        if let Some(parent) = &run.parent {
            let of = parent
                .results
                .as_ref()
                .map(|folder| format!(" of {}", folder.display()))
                .unwrap_or_default();
            writeln!(
                out,
                "  {:16}  starts from the weights of {} `{}`{of}",
                "", parent.id, parent.label
            )?;
        }
        if json {
            writeln!(out, "{}", plan::canonical_json(&run.spec))?;
        }
    }
    writeln!(
        out,
        "{done} of {} runs already have a result",
        plan.runs.len()
    )?;
    let trainings: std::collections::HashSet<&plan::RunId> = plan
        .runs
        .iter()
        .filter_map(|r| r.training.as_ref())
        .collect();
    let networks = plan.runs.iter().filter(|r| r.training.is_some()).count();
    if networks > trainings.len() {
        let to_train = roles.iter().filter(|r| **r == Role::Trains).count();
        let evaluate_only = roles
            .iter()
            .filter(|r| matches!(r, Role::EvaluatesShared | Role::EvaluatesFinished))
            .count();
        writeln!(
            out,
            "{networks} network runs share {} trainings (they differ only in evaluation keys): \
             {to_train} to train, {evaluate_only} to evaluate a training without training",
            trainings.len()
        )?;
    }
    let warm = plan.runs.iter().filter(|r| r.parent.is_some()).count();
    if warm > 0 {
        writeln!(
            out,
            "{warm} runs start from another run's best weights (train.init_from); each starts \
             once its parent has a result (parents are planned first)"
        )?;
    }
    if !missing.is_empty() {
        writeln!(
            out,
            "missing datasets (`ctin-exp run` refuses this grid until they are there):"
        )?;
        for error in &missing {
            writeln!(out, "  {error}")?;
        }
        writeln!(
            out,
            "  give a dataset's folder with roots.MANIFEST=PATH (e.g. roots.ridi=/data/RIDI), \
             dataset.root=PATH, or link it at the manifest's root"
        )?;
    }
    if let Some((estimated, throughputs)) = &estimated {
        write_estimate(&mut out, estimated, throughputs, threads)?;
        if let Err(why) = throughputs.save() {
            eprintln!("warning: the measured throughputs were not kept: {why}");
        }
    }
    Ok(())
}

/// What a run of the plan costs, for its line and the estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Done,
    /// Trains its network (or runs its baseline).
    Trains,
    /// Evaluates a training that another run of this plan trains first.
    EvaluatesShared,
    /// Evaluates a training that has finished.
    EvaluatesFinished,
}

/// The estimate's summary lines under the plan's list.
///
/// (Long: one paragraph of output per part of the estimate, in the order printed.)
fn write_estimate(
    out: &mut impl Write,
    estimated: &crate::estimate::PlanEstimate,
    throughputs: &crate::estimate::ThroughputStore,
    threads: usize,
) -> Result<(), AppError> {
    use crate::estimate::{RunEstimate, human_duration};
    let count = |kind: fn(&RunEstimate) -> bool| estimated.runs.iter().filter(|r| kind(r)).count();
    let networks = count(|r| r.seconds().is_some());
    let baselines = count(|r| matches!(r, RunEstimate::Baseline));
    writeln!(
        out,
        "estimate: {networks} network run(s) to train, {} at a time ({} thread(s) per run): \
         about {} wall time ({} of run time) if every run trains all its epochs; early stopping \
         usually ends them sooner. Not counted: decoding a dataset the first time, and \
         {baselines} non-learned baseline run(s) (seconds each).",
        estimated.slots,
        threads,
        human_duration(estimated.wall_s),
        human_duration(estimated.run_s)
    )?;
    // Runs without an estimate, and those estimated from an assumed size, counted once per
    // reason.
    let mut unknown: Vec<(&str, &str, usize)> = Vec::new();
    for run in &estimated.runs {
        let (kind, why) = match run {
            RunEstimate::Unknown(why) => ("not estimated", why),
            RunEstimate::Assumed { assumption, .. } => ("estimated (*) as if", assumption),
            _ => continue,
        };
        match unknown.iter_mut().find(|(k, w, _)| *k == kind && w == why) {
            Some((.., n)) => *n += 1,
            None => unknown.push((kind, why, 1)),
        }
    }
    for (kind, why, n) in unknown {
        writeln!(out, "  {n} run(s) {kind}: {why}")?;
    }
    if !estimated.splits.is_empty() {
        writeln!(out, "datasets as split for these runs:")?;
        for line in &estimated.splits {
            writeln!(out, "  {line}")?;
        }
    }
    if !estimated.epochs.is_empty() {
        writeln!(
            out,
            "cost of one epoch (training and validation) on this machine:"
        )?;
        for epoch in &estimated.epochs {
            let spec = &epoch.run.spec;
            writeln!(
                out,
                "  {} on {}{}: {} training windows, {} an epoch, up to {} for its {} epochs",
                spec.model.name.display_name(),
                epoch.dataset,
                if epoch.assumed { " (assumed size)" } else { "" },
                epoch.train_windows,
                human_duration(epoch.seconds),
                human_duration(epoch.seconds * spec.train.epochs as f64),
                spec.train.epochs
            )?;
        }
    }
    let seconds: Vec<f64> = estimated
        .runs
        .iter()
        .filter_map(RunEstimate::seconds)
        .collect();
    if seconds.len() > 1 {
        let per_node = estimated.slots;
        let nodes: Vec<String> = [1, 4, 16, 64]
            .iter()
            .map(|&n| {
                let wall = crate::estimate::wall_time(&seconds, n * per_node);
                format!("{n} node(s): {}", human_duration(wall))
            })
            .collect();
        writeln!(
            out,
            "on a Slurm cluster of nodes like this one ({per_node} run(s) at a time each; `--executor slurm`): {}",
            nodes.join(", ")
        )?;
    }
    if !estimated.throughputs.is_empty() {
        let kept = match throughputs.file() {
            Some(file) => format!("kept in {}", file.display()),
            None => "not kept: --no-cache".to_string(),
        };
        writeln!(out, "throughput measured on this machine ({kept}):")?;
        for (run, speed) in &estimated.throughputs {
            let spec = &run.spec;
            let when = if throughputs.measured_now(spec) {
                "measured now"
            } else {
                "measured earlier"
            };
            writeln!(
                out,
                "  {} ({} widths, loss {}, batch {} × {} samples, {} thread(s)): {:.0} windows/s \
                 training, {:.0} windows/s inference ({when})",
                spec.model.name.display_name(),
                spec.model.preset.name(),
                spec.loss.name(),
                spec.train.batch_size,
                spec.preprocess.window,
                spec.threads,
                speed.train_windows_per_s,
                speed.inference_windows_per_s,
            )?;
        }
    }
    Ok(())
}
