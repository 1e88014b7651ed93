//! The command line (clap derive). Each subcommand maps to one function in [`crate::app`].

use clap::{Parser, Subcommand};
use std::path::PathBuf;

const AFTER_HELP: &str = "\
Examples:
  ctin-exp run experiments/quick.yaml          train every run of the grid, then write the report
  ctin-exp plan experiments/quick.yaml         list the runs, their ids, and which are already done
  ctin-exp status results/quick                state of each run in a results directory
  ctin-exp report results/quick                (re)render reports/quick/index.html
  ctin-exp compare results/last results/quick  what changed since last night (exit 6 on regression)

Results go to results/<grid name>/ and the report to reports/<grid name>/index.html unless
--results / --report say otherwise. Running the same grid again trains only runs without a result.

Exit codes:
  0  success: every run completed (or was already done)
  1  an unexpected error (I/O, a bug); the message says what failed
  2  invalid input: the grid file, a command-line argument, or a results directory that is not one
  3  the sweep ended but some runs failed, diverged or ran out of their wall-time budget
     (their results are recorded), or have no result (running elsewhere, or the result
     could not be written)
  4  the results directory is in use by another `ctin-exp run`
  5  stopped by SIGINT / SIGTERM / SIGHUP: the runs in flight wrote checkpoints; the same
     command resumes them (a second Ctrl-C exits at once, with 130)
  6  compare: NEW regressed against BASE beyond the threshold";

#[derive(Debug, Parser)]
#[command(name = "ctin-exp", version, about = "Ablation studies of neural inertial-navigation models (CTIN, RoNIN baselines)", after_help = AFTER_HELP)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Train every run of a grid that has no result yet, then render the report.
    #[command(
        after_help = "Examples:\n  ctin-exp run experiments/quick.yaml --jobs 2\n  ctin-exp run experiments/quick.yaml model.name=r_tcn,r_lstm train.epochs=5 seeds=1,2,3"
    )]
    Run {
        /// The grid file (YAML).
        grid: PathBuf,
        /// Overrides, Hydra style: `key=value` sets a value, `key=a,b` sweeps it as an axis,
        /// `seeds=1,2,3` sets the seeds (e.g. `model.name=ctin,r_resnet train.lr=1e-4`).
        overrides: Vec<String>,
        #[command(flatten)]
        locations: Locations,
        /// Runs trained at once (default: the grid's `policy.cores`, else the machine's cores, /
        /// threads per run).
        #[arg(long)]
        jobs: Option<usize>,
        #[command(flatten)]
        policy: PolicyOverrides,
        /// Print one line per epoch.
        #[arg(long, short)]
        verbose: bool,
        #[command(flatten)]
        cache: CacheOptions,
    },
    /// Evaluate the committed runs of a sweep again under other evaluation settings (test_on,
    /// eval.*, preprocess.orientation_test, preprocess.eval_step), without training; the new
    /// results join the folder's report.
    #[command(
        after_help = "Examples:\n  ctin-exp evaluate results/quick test_on=tumvi,synthetic\n  ctin-exp evaluate results/quick preprocess.orientation_test=ground_truth eval.perturb.gyro_bias_rad_s=0.01,0.05"
    )]
    Evaluate {
        /// The sweep's results directory.
        results: PathBuf,
        /// Evaluation settings, Hydra style: `key=value`, or `key=a,b` for one evaluation per
        /// value; `roots.NAME=PATH` places a `test_on` dataset.
        overrides: Vec<String>,
        /// Report directory (default: reports/<grid name>).
        #[arg(long)]
        report: Option<PathBuf>,
        /// Directory whose templates override the built-in ones.
        #[arg(long, default_value = "templates")]
        templates: PathBuf,
        /// Runs evaluated at once (default: the grid's `policy.cores`, else the machine's cores).
        #[arg(long)]
        jobs: Option<usize>,
        #[command(flatten)]
        policy: PolicyOverrides,
        /// Print one line per epoch.
        #[arg(long, short)]
        verbose: bool,
        #[command(flatten)]
        cache: CacheOptions,
    },
    /// Carry out one run of a results directory (what `run` starts per run, and what a Slurm task
    /// executes): take its lock, train or resume, commit. Idempotent: a run with a result exits 0.
    #[command(after_help = "Example:\n  ctin-exp run-one results/quick/runs/1a2b3c4d5e6f7a8b")]
    RunOne {
        /// The run's folder, `RESULTS/runs/<run id>`.
        run_dir: PathBuf,
        /// Treat the end of standard input as a stop request (the driver holds the other end, so
        /// a killed driver stops its runs instead of orphaning them).
        #[arg(long)]
        watch_stdin: bool,
        /// Inside a Slurm task (the task script passes it): on SIGUSR1, Slurm's warning before
        /// the time limit, checkpoint and requeue this task, which resumes on its next start.
        #[arg(long)]
        slurm_requeue: bool,
        #[command(flatten)]
        cache: CacheOptions,
    },
    /// Dry run: list every run with its id, whether a result exists, and an estimated wall time
    /// from throughput measured on this machine (a few training steps per network set-up, kept
    /// in the cache folder as throughput.json). Writes no results. Datasets that are missing are
    /// listed (with the path looked for); `run` refuses such a grid.
    #[command(
        after_help = "Examples:\n  ctin-exp plan experiments/quick.yaml\n  ctin-exp plan experiments/table2.yaml roots.ridi=/data/RIDI --no-estimate"
    )]
    Plan {
        grid: PathBuf,
        /// Overrides, as for `run` (`key=value`, `key=a,b`, `seeds=1,2`).
        overrides: Vec<String>,
        #[command(flatten)]
        locations: Locations,
        /// Also print each run's resolved spec as JSON.
        #[arg(long)]
        json: bool,
        /// Runs at once for the estimate, as for `run` (default: the grid's `policy.cores`, else
        /// the machine's cores, / threads per run).
        #[arg(long)]
        jobs: Option<usize>,
        /// List the runs only: no dataset is decoded and no throughput measured (file datasets
        /// are still fingerprinted, as for every plan).
        #[arg(long)]
        no_estimate: bool,
        #[command(flatten)]
        cache: CacheOptions,
    },
    /// Render the HTML report of a results directory.
    #[command(after_help = "Example:\n  ctin-exp report results/quick --out reports/quick")]
    Report {
        results: PathBuf,
        /// Report directory (default: reports/<grid name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Directory whose templates override the built-in ones.
        #[arg(long, default_value = "templates")]
        templates: PathBuf,
        /// Leave out wall-clock measurements (train and inference times), so that reports of the
        /// same results computed at different times are byte-identical.
        #[arg(long)]
        without_timings: bool,
    },
    /// Compare two results directories (e.g. last night's and tonight's): per-run and per-method
    /// deltas, bootstrap intervals, regressions; an HTML page, a Markdown summary on stdout.
    #[command(
        after_help = "Example:\n  ctin-exp compare results/nightly-prev results/nightly --threshold 5\n\nExit code 6 when a run or method regressed: an error (ATE, T-RTE, D-RTE, PDE) grew by\nmore than the threshold, or a run evaluated in BASE has no evaluation in NEW."
    )]
    Compare {
        /// The reference results directory.
        base: PathBuf,
        /// The results directory to judge.
        new: PathBuf,
        /// Relative growth of an error, in %, that counts as a regression.
        #[arg(long, default_value_t = 5.0)]
        threshold: f64,
        /// Where the page (index.html) and summary.md go.
        #[arg(long, default_value = "reports/compare")]
        out: PathBuf,
        /// Directory whose templates override the built-in ones.
        #[arg(long, default_value = "templates")]
        templates: PathBuf,
    },
    /// Show the state of each run of a results directory.
    #[command(after_help = "Example:\n  ctin-exp status results/quick")]
    Status { results: PathBuf },
    /// Datasets: write the synthetic source to disk, or check a folder of recordings.
    Data {
        #[command(subcommand)]
        command: DataCommand,
    },
}

#[derive(Debug, Subcommand)]
pub enum DataCommand {
    /// Write the synthetic dataset in the RoNIN layout (one folder per sequence).
    #[command(
        after_help = "Example:\n  ctin-exp data synth datasets/synthetic --grid experiments/quick.yaml"
    )]
    Synth {
        /// Folder to create (it must not exist yet).
        out: PathBuf,
        /// Take the `dataset:` settings from this grid's base (default: the embedded defaults).
        #[arg(long)]
        grid: Option<PathBuf>,
        /// Override the generator's seed.
        #[arg(long)]
        seed: Option<u64>,
    },
    /// Check one recording or a dataset root (RoNIN, RIDI, ASL, OxIOD or IDOL layout): format,
    /// rate, duration, subjects, and every validation check, per sequence.
    #[command(after_help = "Example:\n  ctin-exp data inspect ../shared/datasets/tumvi-room-asl")]
    Inspect {
        path: PathBuf,
        /// Subject pattern (one capture group) applied to sequence names.
        #[arg(long)]
        subject_pattern: Option<String>,
    },
    /// List the dataset manifests (and whether their files are there) and the decoded-dataset cache.
    #[command(after_help = "Example:\n  ctin-exp data list --manifests datasets")]
    List {
        /// Folder of manifests (`<name>.yaml`).
        #[arg(long, default_value = "datasets")]
        manifests: PathBuf,
        #[command(flatten)]
        cache: CacheOptions,
    },
}

/// Where decoded datasets are cached between runs and sweeps.
#[derive(Debug, Clone, clap::Args)]
pub struct CacheOptions {
    /// Cache folder (default: $XDG_CACHE_HOME/ctin-exp/datasets or ~/.cache/ctin-exp/datasets).
    #[arg(long)]
    pub cache_dir: Option<PathBuf>,
    /// Keep decoded datasets in memory only (runs of this sweep still share them).
    #[arg(long, conflicts_with = "cache_dir")]
    pub no_cache: bool,
}

impl CacheOptions {
    /// The same options as command-line arguments (passed on to `run-one`).
    pub fn as_args(&self) -> Vec<std::ffi::OsString> {
        if self.no_cache {
            vec!["--no-cache".into()]
        } else if let Some(dir) = &self.cache_dir {
            vec!["--cache-dir".into(), dir.clone().into_os_string()]
        } else {
            Vec::new()
        }
    }

    /// The on-disk cache folder these options select, if any.
    pub fn folder(&self) -> Option<PathBuf> {
        if self.no_cache {
            None
        } else {
            self.cache_dir
                .clone()
                .or_else(crate::data::cache::default_folder)
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct Locations {
    /// Results directory (default: results/<grid name>).
    #[arg(long)]
    pub results: Option<PathBuf>,
    /// Report directory (default: reports/<grid name>).
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Directory whose templates override the built-in ones.
    #[arg(long, default_value = "templates")]
    pub templates: PathBuf,
}

/// Command-line overrides of the grid's `policy:` section, and which finished runs to redo.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct PolicyOverrides {
    /// Who carries out each run: `process` (one `run-one` process per run, the default),
    /// `in-process`, `mock` (fabricated results in milliseconds, for tests) or `slurm`.
    #[arg(long, value_enum)]
    pub executor: Option<crate::spec::ExecutorKind>,
    /// Per-run wall-clock limit in seconds (the run is stopped, then killed, and recorded as
    /// timed out).
    #[arg(long)]
    pub timeout: Option<f64>,
    /// Retries of a run whose process was killed by a signal the sweep did not send.
    #[arg(long)]
    pub retries: Option<usize>,
    /// Start no new run once one has failed or diverged.
    #[arg(long)]
    pub fail_fast: bool,
    /// Order in which runs start.
    #[arg(long, value_enum)]
    pub order: Option<crate::spec::RunOrder>,
    /// With `--executor slurm`: submit the job array and return at once (a later `run` of the
    /// same grid attaches to it; `status` shows progress).
    #[arg(long)]
    pub detach: bool,
    /// Run again every run whose result is failed, diverged or timed out (the old result is kept
    /// under `runs/<id>/superseded/`).
    #[arg(long)]
    pub rerun_failed: bool,
    /// Run again every run whose result was made by other code than this binary's (its
    /// `code_version` differs: another commit, or other uncommitted changes); old results kept
    /// as with --rerun-failed.
    #[arg(long)]
    pub rerun_stale: bool,
    /// Run again the runs whose id starts with, or whose label contains, this text (any status;
    /// old results kept as with --rerun-failed).
    #[arg(long, value_name = "FILTER")]
    pub force: Option<String>,
}
