//! The commands, as library functions, one file per command: the binary parses arguments, calls
//! [`run`], prints the error chain and exits with [`AppError::exit_code`], the one place where an
//! error becomes an exit code.

mod compare;
mod data;
mod evaluate;
mod plan;
mod report;
mod run;
mod run_one;
mod status;

use compare::compare;
use data::{data_inspect, data_list, data_synth};
use plan::plan_grid;
use report::report;
use run::run_grid;
use run_one::run_one;
use status::status;

use crate::cli::{Cli, Command, DataCommand};
use crate::error::ErrorKind;
use crate::plan::Plan;
use crate::report::html::ReportError;
use crate::sched::slurm::SlurmError;
use crate::spec::{Grid, SpecError};
use crate::store::{ResultsDir, StoreError};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Documented exit codes (also in `ctin-exp --help`).
pub mod exit {
    pub const OK: i32 = 0;
    pub const INTERNAL: i32 = 1;
    pub const INVALID_INPUT: i32 = 2;
    pub const RUNS_FAILED: i32 = 3;
    pub const BUSY: i32 = 4;
    pub const INTERRUPTED: i32 = 5;
    pub const REGRESSION: i32 = 6;
}

#[derive(Debug, thiserror::Error)]
pub enum AppError {
    #[error(transparent)]
    Spec(#[from] SpecError),
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("failed to render the report: {0}")]
    Report(#[from] ReportError),
    #[error("{} is not a results directory: {}", path.display(), why)]
    NotResults { path: PathBuf, why: String },
    #[error("invalid argument: {0}")]
    Usage(String),
    /// A dataset that fails its checks.
    #[error("{0}")]
    Data(String),
    /// What the operating system refused: signal handlers, the program's own path, a rename.
    #[error("{what}: {source}")]
    System {
        what: String,
        source: std::io::Error,
    },
    /// A dataset's files that could not be written.
    #[error(transparent)]
    DatasetWrite(#[from] crate::data::DataError),
    #[error("run {id}: the result could not be committed (see the message above)")]
    CommitFailed { id: String },
    #[error(
        "{failed} run(s) failed, {diverged} diverged and {timed_out} ran out of time (their \
         results are recorded, see the report); {unfinished} have no result yet"
    )]
    RunsFailed {
        failed: usize,
        diverged: usize,
        timed_out: usize,
        unfinished: usize,
    },
    #[error(
        "stopped by signal {signal}: {interrupted} run(s) were checkpointed or not started; run \
         the same command again to resume them"
    )]
    Interrupted { signal: i32, interrupted: usize },
    #[error("failed to write to standard output: {0}")]
    Output(#[from] std::io::Error),
    /// Slurm could not be reached or refused the job.
    #[error("Slurm: {0}")]
    Slurm(#[from] SlurmError),
    #[error("{regressions} regression(s) beyond {threshold_pct} % or in a claim's verdict (see {})", page.display())]
    Regression {
        regressions: usize,
        threshold_pct: f64,
        page: PathBuf,
    },
}

impl AppError {
    /// The one place where an error becomes an exit code: the outcomes of a sweep have codes of
    /// their own; every other error by its kind (see `crate::error`).
    pub fn exit_code(&self) -> i32 {
        let kind = match self {
            AppError::Store(StoreError::Busy { .. }) => return exit::BUSY,
            AppError::RunsFailed { .. } => return exit::RUNS_FAILED,
            AppError::Interrupted { .. } => return exit::INTERRUPTED,
            AppError::Regression { .. } => return exit::REGRESSION,
            AppError::Spec(e) => e.kind(),
            AppError::Store(e) => e.kind(),
            AppError::Report(e) => e.kind(),
            AppError::Slurm(e) => e.kind(),
            AppError::NotResults { .. } | AppError::Usage(_) | AppError::Data(_) => {
                ErrorKind::Input
            }
            AppError::Output(_)
            | AppError::System { .. }
            | AppError::DatasetWrite(_)
            | AppError::CommitFailed { .. } => ErrorKind::Broken,
        };
        match kind {
            ErrorKind::Input => exit::INVALID_INPUT,
            ErrorKind::Broken => exit::INTERNAL,
        }
    }
}

/// Runs one command line.
pub fn run(cli: Cli) -> Result<(), AppError> {
    match cli.command {
        Command::Run {
            grid,
            overrides,
            locations,
            jobs,
            policy,
            verbose,
            cache,
        } => run_grid(
            &grid, &overrides, &locations, jobs, &policy, &cache, verbose,
        ),
        Command::Evaluate {
            results,
            overrides,
            report,
            templates,
            jobs,
            policy,
            verbose,
            cache,
        } => {
            let locations = crate::cli::Locations {
                results: Some(results.clone()),
                report,
                templates,
            };
            evaluate::evaluate(
                &results, &overrides, &locations, jobs, &policy, &cache, verbose,
            )
        }
        Command::RunOne {
            run_dir,
            watch_stdin,
            slurm_requeue,
            cache,
        } => run_one(&run_dir, watch_stdin, slurm_requeue, &cache),
        Command::Plan {
            grid,
            overrides,
            locations,
            json,
            jobs,
            no_estimate,
            cache,
        } => {
            let estimate = (!no_estimate).then_some(&cache);
            plan_grid(&grid, &overrides, &locations, json, jobs, estimate)
        }
        Command::Report {
            results,
            out,
            templates,
            without_timings,
        } => report(&results, out, templates, without_timings),
        Command::Compare {
            base,
            new,
            threshold,
            out,
            templates,
        } => compare(&base, &new, threshold, &out, &templates),
        Command::Status { results } => status(&results),
        Command::Data { command } => match command {
            DataCommand::Synth { out, grid, seed } => data_synth(&out, grid.as_deref(), seed),
            DataCommand::Inspect {
                path,
                subject_pattern,
            } => data_inspect(&path, subject_pattern.as_deref()),
            DataCommand::List { manifests, cache } => data_list(&manifests, cache.folder()),
        },
    }
}

// Where `run` puts a grid's results unless told (`plan::warm_start` looks there too).
use crate::plan::default_results_dir;

/// A warm start from another sweep needs its parent committed, with weights, before the
/// child is planned: a parent of another sweep is not run by this one, so a child of one that
/// has no result would never start (`plan::warm_start` found the parent; the store says whether
/// its weights are there).
pub fn check_parents_committed(plan: &Plan, grid: &Grid) -> Result<(), SpecError> {
    let at = crate::spec::KeyPath::keys(["train", "init_from"]);
    let mut checked = std::collections::BTreeSet::new();
    for run in &plan.runs {
        let Some(parent) = &run.parent else {
            continue;
        };
        let Some(folder) = &parent.results else {
            continue;
        };
        if !checked.insert(&parent.id) {
            continue;
        }
        let what = format!(
            "run `{}` starts from run `{}` ({}) of the sweep in {}, which",
            run.label,
            parent.label,
            parent.id,
            folder.display()
        );
        let refusal = match ResultsDir::new(folder).committed_weights(&parent.id) {
            Ok(crate::store::CommittedWeights::Ready { .. }) => continue,
            Ok(crate::store::CommittedWeights::NoResult { running }) => format!(
                "{what} has no result yet{}: a warm start from another sweep needs its parent \
                 committed (finish that sweep first)",
                if running { " (it is running)" } else { "" }
            ),
            Ok(crate::store::CommittedWeights::NoWeights(why)) => {
                format!("{what} left no weights to start from: {why}")
            }
            Err(e) => format!("{what} could not be read: {e}"),
        };
        let position = crate::spec::locate::locate(&grid.source, &at);
        return Err(SpecError::new(&grid.file, position, at, refusal));
    }
    Ok(())
}

fn default_report_dir(grid_name: &str) -> PathBuf {
    Path::new("reports").join(grid_name)
}

/// Loads a grid, applies `key=value` overrides, and expands it. Nothing is written: bad input
/// leaves no trace on disk.
pub fn load_plan(grid_file: &Path, overrides: &[String]) -> Result<Plan, SpecError> {
    let mut grid = Grid::load(grid_file)?;
    grid.apply_overrides(overrides)?;
    let plan = crate::plan::expand(&grid)?;
    check_parents_committed(&plan, &grid)?;
    warn_unused_roots(&grid, &plan);
    Ok(plan)
}

/// A `roots:` name that matches no manifest of the plan is most likely misspelt: say so.
fn warn_unused_roots(grid: &Grid, plan: &Plan) {
    let (unused, used) = grid.unused_roots(plan.runs.iter().map(|r| &r.spec));
    for name in unused {
        let uses = if used.is_empty() {
            "no manifest".to_string()
        } else {
            format!("the manifests {}", used.join(", "))
        };
        eprintln!("warning: roots.{name} is not used: this grid's runs use {uses}");
    }
}

fn print_report_location(output: &crate::report::ReportOutput) -> Result<(), AppError> {
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "report: {} ({} of {} runs have results)",
        output.index.display(),
        output.runs_committed,
        output.runs_planned
    )?;
    Ok(())
}

fn results_dir(path: &Path) -> Result<ResultsDir, AppError> {
    let store = ResultsDir::new(path);
    if !store.plan_path().is_file() {
        return Err(AppError::NotResults {
            path: path.to_path_buf(),
            why: format!(
                "{} does not exist (run `ctin-exp run GRID` first)",
                store.plan_path().display()
            ),
        });
    }
    Ok(store)
}
