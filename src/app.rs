//! The commands, as library functions: the binary parses arguments, calls one of these, prints
//! the error chain and exits with [`AppError::exit_code`].

use crate::cli::{CacheOptions, Cli, Command, DataCommand, Locations, PolicyOverrides};
use crate::data::cache::DatasetCache;
use crate::plan::{self, Plan, RunId};
use crate::report::html::ReportError;
use crate::sched::{
    AttemptEnd, ConsoleReporter, EventLog, Executor, MockExecutor, ProcessExecutor, Reporter,
    StopFlag, SweepOptions, Tee, run_sweep,
};
use crate::spec::{Grid, SpecError};
use crate::store::{ResultsDir, RunState, RunStatus, StoreError};
use crate::train::TrainExecutor;
use std::io::{Read, Write};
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
    /// A file that could not be written.
    #[error("{0}")]
    Write(String),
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
    Slurm(String),
    #[error("{regressions} regression(s) beyond {threshold_pct} % or in a claim's verdict (see {})", page.display())]
    Regression {
        regressions: usize,
        threshold_pct: f64,
        page: PathBuf,
    },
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
            AppError::Interrupted { .. } => exit::INTERRUPTED,
            AppError::Regression { .. } => exit::REGRESSION,
            AppError::Store(_)
            | AppError::Report(_)
            | AppError::Output(_)
            | AppError::Write(_)
            | AppError::Slurm(_) => exit::INTERNAL,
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
        Command::RunOne {
            run_dir,
            watch_stdin,
            cache,
        } => run_one(&run_dir, watch_stdin, &cache),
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
        } => {
            let store = results_dir(&results)?;
            let plan = store.read_plan()?;
            let out = out.unwrap_or_else(|| default_report_dir(&plan.grid_name));
            let options = crate::report::ReportOptions {
                templates_dir: Some(templates),
                without_timings,
            };
            let output = crate::report::render_report(&store, &out, &options)?;
            print_report_location(&output)
        }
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

/// Inspects one recording or a dataset root; exits with INVALID_INPUT if any check fails.
fn data_inspect(path: &Path, subject_pattern: Option<&str>) -> Result<(), AppError> {
    use crate::data::{asl, source};
    let Some((format, recordings)) = source::detect(path) else {
        let expected: Vec<String> = source::FILE_FORMATS
            .iter()
            .map(|f| format!("{} ({})", f.format().name(), f.facts().layout))
            .collect();
        return Err(AppError::Data(format!(
            "{}: no recording found; expected one of: {}",
            path.display(),
            expected.join("; ")
        )));
    };
    let pattern = subject_pattern.unwrap_or(format.facts().default_subject_pattern);
    let pattern = regex::Regex::new(pattern)
        .map_err(|e| AppError::Usage(format!("--subject-pattern: {e}")))?;
    let rules = asl::SegmentRules {
        max_gap_s: 0.25,
        min_segment_s: 20.0,
    };
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "{}: format {}, {} recording(s)",
        path.display(),
        format.format().name(),
        recordings.len()
    )?;
    writeln!(
        out,
        "  {:<28} {:<10} {:>8} {:>8} {:>9} {:>8}  device orientation",
        "sequence", "subject", "samples", "rate Hz", "length s", "path m"
    )?;
    let mut failures = 0;
    let mut subjects = std::collections::BTreeSet::new();
    for recording in &recordings {
        let name = &recording.name;
        let subject = source::subject_of(&pattern, name).unwrap_or_else(|| name.clone());
        match format.load(recording, &subject, rules) {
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
            "{failures} of {} recording(s) failed the checks (see above)",
            recordings.len()
        )));
    }
    writeln!(
        out,
        "all checks passed: monotonic timestamps, finite values, m/s² units, unit quaternions in the documented order, matching lengths"
    )?;
    Ok(())
}

/// Lists the manifests of `folder` with what is found at their roots, and the cache's contents.
fn data_list(folder: &Path, cache: Option<PathBuf>) -> Result<(), AppError> {
    use crate::data::source;
    use crate::spec::manifest;
    let mut out = std::io::stdout().lock();
    let manifests = manifest::list(folder);
    writeln!(
        out,
        "{}: {} dataset manifest(s)",
        folder.display(),
        manifests.len()
    )?;
    writeln!(
        out,
        "  {:<14} {:<9} {:>7} {:>5}  {:<34} root",
        "name", "format", "rate Hz", "step", "orientation train / test"
    )?;
    let mut broken = 0;
    for (file, parsed) in manifests {
        let m = match parsed {
            Ok(m) => m,
            Err(e) => {
                broken += 1;
                writeln!(out, "  INVALID {e}")?;
                continue;
            }
        };
        let name = |s: crate::spec::OrientationSource| {
            serde_json::to_value(s)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default()
        };
        let orientation = format!(
            "{} / {}",
            name(m.orientation.train),
            name(m.orientation.test)
        );
        let rate = m
            .rate_hz
            .map(|r| format!("{r}"))
            .unwrap_or_else(|| "-".into());
        let root = match &m.root {
            None => "(generated)".to_string(),
            Some(root) => {
                let path = manifest::normalise(&file.parent().unwrap_or(Path::new("")).join(root));
                match source::discover(&path, m.format) {
                    Ok(found) => format!("{} ({} recordings)", path.display(), found.len()),
                    Err(_) if !path.exists() => format!("{} (missing)", path.display()),
                    Err(e) => format!("{} ({})", path.display(), e.message),
                }
            }
        };
        writeln!(
            out,
            "  {:<14} {:<9} {:>7} {:>5}  {:<34} {root}",
            m.name,
            m.format.name(),
            rate,
            m.train_step,
            orientation
        )?;
    }
    match cache {
        None => writeln!(out, "cache: off")?,
        Some(dir) => {
            let entries: Vec<u64> = std::fs::read_dir(&dir)
                .into_iter()
                .flatten()
                .filter_map(Result::ok)
                .filter(|e| e.path().extension().is_some_and(|x| x == "bin"))
                .filter_map(|e| e.metadata().ok().map(|m| m.len()))
                .collect();
            writeln!(
                out,
                "cache: {} ({} decoded dataset(s), {:.1} MiB)",
                dir.display(),
                entries.len(),
                entries.iter().sum::<u64>() as f64 / (1024.0 * 1024.0)
            )?;
        }
    }
    if broken > 0 {
        return Err(AppError::Data(format!(
            "{broken} manifest(s) in {} do not parse (see above)",
            folder.display()
        )));
    }
    Ok(())
}

fn default_results_dir(grid_name: &str) -> PathBuf {
    Path::new("results").join(grid_name)
}

fn default_report_dir(grid_name: &str) -> PathBuf {
    Path::new("reports").join(grid_name)
}

/// Loads a grid, applies `key=value` overrides, and expands it. Nothing is written: bad input
/// leaves no trace on disk.
pub fn load_plan(grid_file: &Path, overrides: &[String]) -> Result<Plan, SpecError> {
    let mut grid = Grid::load(grid_file)?;
    grid.apply_overrides(overrides)?;
    let plan = plan::expand(&grid)?;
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
            let mut executor = ProcessExecutor::this_binary(cache.as_args())
                .map_err(|e| AppError::Write(format!("cannot find the ctin-exp binary: {e}")))?;
            executor.timeout = policy.timeout_s.map(std::time::Duration::from_secs_f64);
            executor.retries = policy.retries;
            Box::new(executor)
        }
        ExecutorKind::Slurm => return Ok(Driver::Slurm),
    }))
}

fn run_grid(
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
    // The command line overrides the grid's policy.
    let policy = &mut plan.policy;
    if let Some(executor) = overrides.executor {
        policy.executor = executor;
    }
    if let Some(timeout) = overrides.timeout {
        if !(timeout.is_finite() && timeout > 0.0) {
            return Err(AppError::Usage(format!(
                "--timeout must be a positive number of seconds, got {timeout}"
            )));
        }
        policy.timeout_s = Some(timeout);
    }
    if let Some(retries) = overrides.retries {
        policy.retries = retries;
    }
    policy.fail_fast |= overrides.fail_fast;
    if let Some(order) = overrides.order {
        policy.order = order;
    }
    if let Err((key, message)) = policy.validate() {
        return Err(AppError::Usage(format!(
            "policy.{key} (the grid's or the command line's): {message}"
        )));
    }
    let results = locations
        .results
        .clone()
        .unwrap_or_else(|| default_results_dir(&plan.grid_name));
    let store = ResultsDir::new(&results);
    let _lock = store.lock_sweep()?;
    store.write_plan(&plan)?;
    retire_selected(&plan, &store, overrides)?;

    let cores = plan.sweep_cores(jobs);
    let options = SweepOptions {
        cores,
        stop: StopFlag::on_signals()
            .map_err(|e| AppError::Write(format!("failed to install signal handlers: {e}")))?,
        fail_fast: plan.policy.fail_fast,
        order: plan.policy.order,
    };
    let mut reporter = Tee(vec![
        Box::new(ConsoleReporter::new(verbose)),
        Box::new(EventLog::new(&store.root().join("events.jsonl"))),
    ]);
    let summary = match driver_for(&plan.policy, cache)? {
        Driver::Slurm => {
            let threads = plan.threads_per_run();
            let slurm_options = crate::sched::slurm::SlurmOptions {
                program: std::env::current_exe().map_err(|e| {
                    AppError::Write(format!("cannot find the ctin-exp binary: {e}"))
                })?,
                extra_args: cache.as_args(),
                slots: (cores / threads).max(1),
                sbatch_args: plan.policy.sbatch_args.clone(),
                detach: overrides.detach,
                stop: options.stop.clone(),
            };
            crate::sched::slurm::run_sweep(&plan, &store, &slurm_options, &mut reporter)
                .map_err(|e| AppError::Slurm(e.to_string()))?
        }
        Driver::Local(executor) => {
            if overrides.detach {
                return Err(AppError::Usage(
                    "--detach needs --executor slurm (a local sweep ends with its driver)".into(),
                ));
            }
            run_sweep(&plan, &store, executor.as_ref(), &options, &mut reporter)?
        }
    };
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
    };
    let report = crate::report::render_report(&store, &out, &report_options)
        .map_err(AppError::from)
        .and_then(|output| print_report_location(&output));
    let sweep = if let Some(signal) = options.stop.requested() {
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
    for run in &plan.runs {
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
        if (forced || failed || stale) && store.retire_result(&run.id)? {
            retired += 1;
        }
    }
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

/// `run-one RUN_DIR`: one attempt at one run, its events as JSON lines on stdout.
fn run_one(run_dir: &Path, watch_stdin: bool, cache: &CacheOptions) -> Result<(), AppError> {
    let not_a_run = |why: &str| AppError::NotResults {
        path: run_dir.to_path_buf(),
        why: why.to_string(),
    };
    let id = run_dir
        .file_name()
        .and_then(|n| n.to_str())
        .filter(|n| RunId::is_valid(n))
        .ok_or_else(|| not_a_run("expected RESULTS/runs/<16-hex-digit run id>"))?;
    let results = run_dir
        .parent()
        .filter(|p| p.file_name().is_some_and(|n| n == "runs"))
        .and_then(Path::parent)
        .ok_or_else(|| not_a_run("expected RESULTS/runs/<run id>"))?;
    let store = results_dir(results)?;
    let plan = store.read_plan()?;
    let run = plan
        .runs
        .iter()
        .find(|r| r.id.0 == id)
        .ok_or_else(|| not_a_run("its plan.json has no run with this id"))?;
    let stop = StopFlag::on_signals()
        .map_err(|e| AppError::Write(format!("failed to install signal handlers: {e}")))?;
    if watch_stdin {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut sink = [0u8; 256];
            // Until the other end closes (or breaks): then stop as if sent SIGHUP.
            while matches!(std::io::stdin().read(&mut sink), Ok(n) if n > 0) {}
            stop.request(signal_hook::consts::SIGHUP);
        });
    }
    let executor = TrainExecutor::new(DatasetCache::new(cache.folder()));
    let (sender, receiver) = std::sync::mpsc::channel();
    let printer = std::thread::spawn(move || {
        let mut console = ConsoleReporter::new(true);
        for event in receiver {
            let mut out = std::io::stdout().lock();
            let _ = writeln!(
                out,
                "{}",
                serde_json::to_string(&event).expect("events always serialise")
            );
            let _ = out.flush();
            console.report(&event);
        }
    });
    let end = crate::sched::attempt(run, &store, &executor, &sender, &stop);
    drop(sender);
    let _ = printer.join();
    match end {
        AttemptEnd::Committed(_) | AttemptEnd::AlreadyDone => Ok(()),
        AttemptEnd::Interrupted => Err(AppError::Interrupted {
            signal: stop.requested().unwrap_or(0),
            interrupted: 1,
        }),
        AttemptEnd::CommitFailed => Err(AppError::Write(format!(
            "run {id}: the result could not be committed (see the message above)"
        ))),
    }
}

/// `compare BASE NEW`: the comparison page and summary, the summary on standard output, and
/// exit code 6 on a regression.
fn compare(
    base: &Path,
    new: &Path,
    threshold: f64,
    out: &Path,
    templates: &Path,
) -> Result<(), AppError> {
    if !(threshold.is_finite() && threshold >= 0.0) {
        return Err(AppError::Usage(format!(
            "--threshold must be a percentage of at least 0, not {threshold}"
        )));
    }
    let (base_store, new_store) = (results_dir(base)?, results_dir(new)?);
    let output = crate::report::compare::render_compare(
        &base_store,
        &new_store,
        out,
        threshold,
        Some(templates),
    )?;
    let mut stdout = std::io::stdout().lock();
    writeln!(stdout, "{}", output.markdown.trim_end())?;
    writeln!(
        stdout,
        "\n{} run(s) matched; comparison written to {}",
        output.matched_runs,
        output.index.display()
    )?;
    if output.regressions > 0 {
        return Err(AppError::Regression {
            regressions: output.regressions,
            threshold_pct: threshold,
            page: output.index,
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

/// `estimate`: where datasets and measured throughputs are cached, or `None` to list only.
fn plan_grid(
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
    let to_do: Vec<bool> = plan
        .runs
        .iter()
        .zip(&states)
        .map(|(_, state)| !matches!(state, RunState::Done(_)))
        .collect();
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
        if json {
            writeln!(out, "{}", plan::canonical_json(&run.spec))?;
        }
    }
    writeln!(
        out,
        "{done} of {} runs already have a result",
        plan.runs.len()
    )?;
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

/// The estimate's summary lines under the plan's list.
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
            RunState::Running => {
                let epochs = store.history_epochs(&run.id);
                let detail = match store.heartbeat_age_s(&run.id) {
                    Some(age) => format!("{epochs} epoch(s) done, heartbeat {age:.0} s ago"),
                    None => format!("{epochs} epoch(s) done"),
                };
                ("running".to_string(), detail)
            }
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
