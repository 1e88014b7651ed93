//! How a sweep is carried out, as opposed to what each run is: the grid's `policy:` section,
//! overridable on the command line. None of it is part of a RunId: the same runs carried out
//! another way give the same results.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Policy {
    /// CPU cores the sweep may use; null = the machine's. Runs at once = cores / threads per run.
    pub cores: Option<usize>,
    /// Who carries out each run.
    pub executor: ExecutorKind,
    /// Wall-clock limit per run attempt in seconds, enforced by stopping (then killing) its
    /// process; null = none. (`train.max_wall_s` is the run's own budget, inside training.)
    pub timeout_s: Option<f64>,
    /// Attempts after the first for infrastructure failures only: a run process killed by a
    /// signal it was not sent by the sweep (the OOM killer, a lost node). A run that fails or
    /// diverges is a result and is never retried.
    pub retries: usize,
    /// Start no new run once one has failed or diverged.
    pub fail_fast: bool,
    /// The order runs start in.
    pub order: RunOrder,
    /// Extra `sbatch` arguments for the Slurm executor (e.g. `--partition=cpu`,
    /// `--time=08:00:00`), each passed to sbatch as one argument, never through a shell.
    pub sbatch_args: Vec<String>,
    /// Seconds before a Slurm time limit (`--time` among `sbatch_args`) at which Slurm warns a
    /// task (SIGUSR1, `--signal=B:USR1@N`): the task checkpoints and requeues itself, and its
    /// next start resumes there. Slurm checks limits about every 30 s, so the warning comes up
    /// to that much later than asked for; the task needs the rest to write its checkpoint.
    /// At least 30 s, and at most the `--time` of `sbatch_args` less 40 s (Slurm warns up to
    /// 30 s early; a start needs some time to train).
    pub slurm_warning_s: u64,
}

impl Default for Policy {
    fn default() -> Self {
        Policy {
            cores: None,
            executor: ExecutorKind::Process,
            timeout_s: None,
            retries: 2,
            fail_fast: false,
            order: RunOrder::Plan,
            sbatch_args: Vec::new(),
            slurm_warning_s: 120,
        }
    }
}

impl Policy {
    /// Range checks serde cannot express, for the grid's `policy:` and the command line's
    /// overrides alike, from the one schema (`spec::schema::POLICY_KEYS`): the first
    /// violation's key (under `policy.`) and what was expected.
    pub fn validate(&self) -> Result<(), super::RangeError> {
        super::schema::check(super::schema::POLICY_KEYS, self, "")?;
        // Slurm sends the warning at its first check (every 30 s) at which the time left is
        // under the warning plus 30 s: with a warning that long, a start would be warned at
        // once, and a requeued one (started in step with those checks) trains nothing.
        if let Some(limit) = time_limit_s(&self.sbatch_args)
            && self.slurm_warning_s + SLURM_CHECK_S + WARNING_MARGIN_S > limit
        {
            return Err(super::RangeError {
                path: "slurm_warning_s".into(),
                message: format!(
                    "expected at most {} s (the time limit of sbatch_args, {limit} s, less \
                     Slurm's {SLURM_CHECK_S} s between checks and {WARNING_MARGIN_S} s to \
                     train), got {}",
                    limit.saturating_sub(SLURM_CHECK_S + WARNING_MARGIN_S),
                    self.slurm_warning_s
                ),
            });
        }
        Ok(())
    }
}

/// Seconds a Slurm task has, at least, between its start and its time limit's warning: to get
/// from its shell to the handler that catches the warning (uncaught, SIGUSR1 kills it) and to
/// train a little.
const WARNING_MARGIN_S: u64 = 10;

/// How often Slurm's controller checks time limits (its `PERIODIC_TIMEOUT`); it warns a job
/// once the time left is under the warning plus this.
const SLURM_CHECK_S: u64 = 30;

/// The time limit (s) that sbatch arguments set (`--time=T`, `--time T`, `-t T`, `-tT`), in
/// any of Slurm's forms: `M`, `M:S`, `H:M:S`, `D-H`, `D-H:M`, `D-H:M:S`. `None` without one, for
/// `UNLIMITED` / `INFINITE`, and for a form Slurm would refuse itself.
pub fn time_limit_s(sbatch_args: &[String]) -> Option<u64> {
    let mut value = None;
    for (i, arg) in sbatch_args.iter().enumerate() {
        if let Some(v) = arg.strip_prefix("--time=") {
            value = Some(v);
        } else if arg == "--time" || arg == "-t" {
            value = sbatch_args.get(i + 1).map(String::as_str);
        } else if let Some(v) = arg.strip_prefix("-t") {
            value = Some(v);
        }
    }
    let value = value?.trim();
    let (days, clock) = match value.split_once('-') {
        Some((days, clock)) => (Some(days.parse::<u64>().ok()?), clock),
        None => (None, value),
    };
    let parts: Vec<u64> = clock
        .split(':')
        .map(|p| p.parse::<u64>().ok())
        .collect::<Option<_>>()?;
    let seconds = match (days, parts.as_slice()) {
        (None, [m]) => m * 60,
        (None, [m, s]) => m * 60 + s,
        (None, [h, m, s]) => h * 3600 + m * 60 + s,
        (Some(d), [h]) => d * 86400 + h * 3600,
        (Some(d), [h, m]) => d * 86400 + h * 3600 + m * 60,
        (Some(d), [h, m, s]) => d * 86400 + h * 3600 + m * 60 + s,
        _ => return None,
    };
    Some(seconds)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum ExecutorKind {
    /// One `ctin-exp run-one` process per run: a crash or a kill cannot take the sweep down,
    /// and a timeout can stop it.
    Process,
    /// Every run in the driver's own process (fastest to start; a crash ends the sweep).
    InProcess,
    /// Fabricated results in milliseconds, labelled as such (tests).
    Mock,
    /// A Slurm job array of `ctin-exp run-one` tasks, results through the shared filesystem.
    Slurm,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum RunOrder {
    /// The plan's order (axes in file order, last fastest, seeds innermost).
    Plan,
    /// Cheapest first by FLOPs per window × epochs (the non-learned baselines before any
    /// network), so early results arrive early.
    CheapestFirst,
}
