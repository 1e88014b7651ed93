//! The commands, as library functions: the binary parses arguments, calls one of these, prints
//! the error chain and exits with [`AppError::exit_code`].

use crate::cli::{Cli, Command, DataCommand, ExecutorChoice, Locations};
use crate::plan::{self, Plan};
use crate::report::html::ReportError;
use crate::sched::{ConsoleReporter, Executor, MockExecutor, SweepOptions, run_sweep};
use crate::spec::{Grid, SpecError};
use crate::store::{ResultsDir, RunState, StoreError};
use crate::train::TrainExecutor;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Documented exit codes (also in `ctin-exp --help`).
pub mod exit {
    pub const OK: i32 = 0;
    pub const INTERNAL: i32 = 1;
    pub const INVALID_INPUT: i32 = 2;
    pub const RUNS_FAILED: i32 = 3;
    pub const BUSY: i32 = 4;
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
    /// A file that could not be written.
    #[error("{0}")]
    Write(String),
    #[error(
        "{failed} run(s) failed and {diverged} diverged; their results are recorded (see the report)"
    )]
    RunsFailed { failed: usize, diverged: usize },
    #[error("failed to write to standard output: {0}")]
    Output(#[from] std::io::Error),
}

impl AppError {
    pub fn exit_code(&self) -> i32 {
        match self {
            AppError::Spec(_)
            | AppError::NotResults { .. }
            | AppError::Usage(_)
            | AppError::Data(_) => exit::INVALID_INPUT,
            AppError::Store(StoreError::Busy { .. }) => exit::BUSY,
            AppError::RunsFailed { .. } => exit::RUNS_FAILED,
            AppError::Store(_) | AppError::Report(_) | AppError::Output(_) | AppError::Write(_) => {
                exit::INTERNAL
            }
        }
    }
}

/// Runs one command line.
pub fn run(cli: Cli) -> Result<(), AppError> {
    match cli.command {
        Command::Run {
            grid,
            locations,
            jobs,
            executor,
            verbose,
        } => {
            let executor: Box<dyn Executor> = match executor {
                ExecutorChoice::Local => Box::new(TrainExecutor),
                ExecutorChoice::Mock => Box::new(MockExecutor::default()),
            };
            run_grid(&grid, &locations, jobs, executor.as_ref(), verbose)
        }
        Command::Plan {
            grid,
            locations,
            json,
        } => plan_grid(&grid, &locations, json),
        Command::Report {
            results,
            out,
            templates,
        } => {
            let store = results_dir(&results)?;
            let plan = store.read_plan()?;
            let out = out.unwrap_or_else(|| default_report_dir(&plan.grid_name));
            let output = crate::report::render_report(&store, &out, Some(&templates))?;
            print_report_location(&output)
        }
        Command::Status { results } => status(&results),
        Command::Data { command } => match command {
            DataCommand::Synth { out, grid, seed } => data_synth(&out, grid.as_deref(), seed),
            DataCommand::Inspect {
                path,
                subject_pattern,
            } => data_inspect(&path, subject_pattern.as_deref()),
        },
    }
}

/// Writes the synthetic dataset to `out` in the RoNIN layout: into a temporary sibling folder
/// first, renamed into place at the end, so an interrupted run leaves no partial dataset.
fn data_synth(out: &Path, grid: Option<&Path>, seed: Option<u64>) -> Result<(), AppError> {
    if out.exists() {
        return Err(AppError::Usage(format!(
            "{} exists; choose a new folder",
            out.display()
        )));
    }
    let grid = match grid {
        Some(file) => Grid::load(file)?,
        None => Grid::parse(Path::new("<defaults>"), "name: synth\n".into())?,
    };
    let mut spec = grid.resolve(&vec![0; grid.axes.len()], 0)?.dataset;
    if spec.format != crate::spec::DatasetFormat::Synthetic {
        return Err(AppError::Usage(format!(
            "the grid's dataset is {}, not synthetic",
            spec.format.name()
        )));
    }
    if let Some(seed) = seed {
        spec.seed = seed;
    }
    let name = out
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("synthetic");
    let partial = out.with_file_name(format!(".{name}.partial-{}", std::process::id()));
    let sequences = crate::data::synthetic::generate(&spec);
    for sequence in &sequences {
        crate::data::ronin::write(&partial.join(&sequence.name), sequence)
            .map_err(|e| AppError::Write(e.to_string()))?;
    }
    std::fs::rename(&partial, out).map_err(|e| {
        AppError::Write(format!(
            "failed to move {} to {}: {e}",
            partial.display(),
            out.display()
        ))
    })?;
    let mut stdout = std::io::stdout().lock();
    let seen: Vec<String> = crate::data::synthetic::subjects(&spec)
        .into_iter()
        .take(spec.seen_subjects)
        .map(|s| s.name)
        .collect();
    writeln!(
        stdout,
        "wrote {} sequences of {} s to {} (RoNIN layout); seen subjects: {}; use it with\n  dataset: {{ format: ronin, root: {}, unseen_subjects: [...] }}",
        sequences.len(),
        spec.duration_s,
        out.display(),
        seen.join(", "),
        out.display()
    )?;
    Ok(())
}

/// Inspects one sequence folder or a dataset root; exits with INVALID_INPUT if any check fails.
fn data_inspect(path: &Path, subject_pattern: Option<&str>) -> Result<(), AppError> {
    use crate::data::{asl, ridi, ronin, source};
    use crate::spec::DatasetFormat;
    const FORMATS: [DatasetFormat; 3] = [
        DatasetFormat::Ronin,
        DatasetFormat::Ridi,
        DatasetFormat::Asl,
    ];
    let is_sequence = |format: DatasetFormat| match format {
        DatasetFormat::Ronin => path.join("data.hdf5").is_file(),
        DatasetFormat::Ridi => ridi::data_file(path).is_file(),
        _ => asl::is_recording(path),
    };
    let single = FORMATS
        .into_iter()
        .find(|&f| is_sequence(f))
        .map(|f| (f, vec![path.to_path_buf()]));
    let root = || {
        FORMATS.into_iter().find_map(|f| {
            source::sequence_folders(path, f)
                .ok()
                .map(|folders| (f, folders))
        })
    };
    let Some((format, folders)) = single.or_else(root) else {
        return Err(AppError::Data(format!(
            "{}: no RoNIN (data.hdf5 + info.json), RIDI (processed/data.csv) or ASL (mav0/imu0/data.csv + \
             ground truth) sequence found",
            path.display()
        )));
    };
    let pattern = subject_pattern.unwrap_or(format.default_subject_pattern());
    let pattern = regex::Regex::new(pattern)
        .map_err(|e| AppError::Usage(format!("--subject-pattern: {e}")))?;
    let rules = asl::SegmentRules {
        max_gap_s: 0.25,
        min_segment_s: 20.0,
    };
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "{}: format {}, {} folder(s)",
        path.display(),
        format.name(),
        folders.len()
    )?;
    writeln!(
        out,
        "  {:<28} {:<10} {:>8} {:>8} {:>9} {:>8}  device orientation",
        "sequence", "subject", "samples", "rate Hz", "length s", "path m"
    )?;
    let mut failures = 0;
    let mut subjects = std::collections::BTreeSet::new();
    for folder in &folders {
        let name = folder
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
            .to_string();
        let subject = pattern
            .captures(&name)
            .and_then(|c| c.get(1))
            .map(|m| m.as_str().to_string())
            .unwrap_or_else(|| name.clone());
        let loaded = match format {
            DatasetFormat::Ronin => ronin::load(folder, &name, &subject).map(|s| vec![s]),
            DatasetFormat::Ridi => ridi::load(folder, &name, &subject).map(|s| vec![s]),
            _ => asl::load(folder, &name, &subject, rules),
        };
        match loaded {
            Ok(sequences) => {
                for s in sequences {
                    let path_m: f64 = s
                        .position
                        .windows(2)
                        .map(|w| (w[1] - w[0]).xy().norm())
                        .sum();
                    let device = if s.orientation_device.is_some() {
                        "yes"
                    } else {
                        "no"
                    };
                    writeln!(
                        out,
                        "  {:<28} {:<10} {:>8} {:>8.1} {:>9.1} {:>8.1}  {device}",
                        s.name,
                        s.subject,
                        s.len(),
                        s.rate_hz(),
                        s.duration_s(),
                        path_m
                    )?;
                    subjects.insert(s.subject.clone());
                }
            }
            Err(e) => {
                failures += 1;
                writeln!(out, "  {name:<28} FAILED: {e}")?;
            }
        }
    }
    writeln!(
        out,
        "subjects: {}",
        subjects.into_iter().collect::<Vec<_>>().join(", ")
    )?;
    if failures > 0 {
        return Err(AppError::Data(format!(
            "{failures} of {} folder(s) failed the checks (see above)",
            folders.len()
        )));
    }
    writeln!(
        out,
        "all checks passed: monotonic timestamps, finite values, m/s² units, unit quaternions in w,x,y,z order, matching lengths"
    )?;
    Ok(())
}

fn default_results_dir(grid_name: &str) -> PathBuf {
    Path::new("results").join(grid_name)
}

fn default_report_dir(grid_name: &str) -> PathBuf {
    Path::new("reports").join(grid_name)
}

/// Loads and expands a grid. Nothing is written: bad input leaves no trace on disk.
pub fn load_plan(grid_file: &Path) -> Result<Plan, SpecError> {
    let grid = Grid::load(grid_file)?;
    plan::expand(&grid)
}

fn run_grid(
    grid_file: &Path,
    locations: &Locations,
    jobs: Option<usize>,
    executor: &dyn Executor,
    verbose: bool,
) -> Result<(), AppError> {
    let plan = load_plan(grid_file)?;
    if jobs == Some(0) {
        return Err(AppError::Usage("--jobs must be at least 1".into()));
    }
    let results = locations
        .results
        .clone()
        .unwrap_or_else(|| default_results_dir(&plan.grid_name));
    let store = ResultsDir::new(&results);
    let _lock = store.lock_sweep()?;
    store.write_plan(&plan)?;

    let mut options = SweepOptions::default();
    if let Some(jobs) = jobs {
        let threads = plan.runs.iter().map(|r| r.spec.threads).max().unwrap_or(1);
        options.cores = jobs * threads;
    }
    let mut reporter = ConsoleReporter::new(verbose);
    let summary = run_sweep(&plan, &store, executor, &options, &mut reporter)?;

    let out = locations
        .report
        .clone()
        .unwrap_or_else(|| default_report_dir(&plan.grid_name));
    let output = crate::report::render_report(&store, &out, Some(&locations.templates))?;
    print_report_location(&output)?;
    if summary.failed > 0 || summary.diverged > 0 {
        return Err(AppError::RunsFailed {
            failed: summary.failed,
            diverged: summary.diverged,
        });
    }
    Ok(())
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

fn plan_grid(grid_file: &Path, locations: &Locations, json: bool) -> Result<(), AppError> {
    let plan = load_plan(grid_file)?;
    let results = locations
        .results
        .clone()
        .unwrap_or_else(|| default_results_dir(&plan.grid_name));
    let store = ResultsDir::new(&results);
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
    for run in &plan.runs {
        let state = store.state(&run.id)?;
        let state_text = match &state {
            RunState::Pending => "to run".to_string(),
            RunState::Running => "running elsewhere".to_string(),
            RunState::Done(status) => {
                done += 1;
                format!("done ({})", status.name())
            }
        };
        writeln!(out, "  {}  {:<18} {}", run.id, state_text, run.label)?;
        if json {
            writeln!(out, "{}", plan::canonical_json(&run.spec))?;
        }
    }
    writeln!(
        out,
        "{done} of {} runs already have a result",
        plan.runs.len()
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

fn status(results: &Path) -> Result<(), AppError> {
    let store = results_dir(results)?;
    let plan = store.read_plan()?;
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "grid {}: {} runs in {}",
        plan.grid_name,
        plan.runs.len(),
        results.display()
    )?;
    let mut counts = std::collections::BTreeMap::<String, usize>::new();
    for run in &plan.runs {
        let (state, detail) = match store.state(&run.id)? {
            RunState::Pending => ("pending".to_string(), String::new()),
            RunState::Running => ("running".to_string(), String::new()),
            RunState::Done(status) => {
                let record = store
                    .read_result(&run.id)?
                    .expect("a done run has a result");
                let detail = record.message.unwrap_or_else(|| match record.best_epoch {
                    Some(best) => format!("best epoch {best} of {}", record.epochs),
                    None => String::new(),
                });
                (status.name().to_string(), detail)
            }
        };
        writeln!(out, "  {}  {:<10} {}  {}", run.id, state, run.label, detail)?;
        *counts.entry(state).or_default() += 1;
    }
    let totals: Vec<String> = counts.iter().map(|(k, v)| format!("{v} {k}")).collect();
    writeln!(out, "{}", totals.join(", "))?;
    Ok(())
}
