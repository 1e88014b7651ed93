//! How long a plan will take on this machine: each run's work, counted from its dataset
//! (training windows per epoch, validation and test windows), divided by its network's
//! throughput measured here ([`crate::train::throughput`]), laid out on the sweep's parallel
//! slots in plan order as the scheduler takes them.
//!
//! The figure is an upper bound for the networks (every epoch trained: early stopping usually
//! ends runs sooner) and leaves out dataset decoding (once per dataset, then cached) and the
//! non-learned baselines (seconds each).

use crate::data::cache::DatasetCache;
use crate::data::prepare::{PrepareError, split_data};
use crate::data::windows;
use crate::fsio::FileError;
use crate::plan::{Plan, PlannedRun};
use crate::spec::RunSpec;
use crate::train::throughput::{self, PoolError, Throughput, throughput_key};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

/// Throughputs measured on this machine, kept in a JSON file so that a second `plan` measures
/// nothing. Entries from another CPU or another version of ctin-exp are not reused.
#[derive(Debug)]
pub struct ThroughputStore {
    file: Option<PathBuf>,
    machine: String,
    entries: BTreeMap<String, Throughput>,
    /// Keys measured by this process (the rest came from the file).
    measured_now: Vec<String>,
}

#[derive(Debug, Serialize, Deserialize)]
struct StoreFile {
    machine: String,
    entries: BTreeMap<String, Throughput>,
}

impl ThroughputStore {
    /// `file`: where measurements are kept (`None`: in memory only).
    pub fn open(file: Option<PathBuf>) -> ThroughputStore {
        let machine = machine_id();
        let entries = file
            .as_ref()
            .and_then(|f| std::fs::read(f).ok())
            .and_then(|bytes| serde_json::from_slice::<StoreFile>(&bytes).ok())
            .filter(|stored| stored.machine == machine)
            .map(|stored| stored.entries)
            .unwrap_or_default();
        ThroughputStore {
            file,
            machine,
            entries,
            measured_now: Vec::new(),
        }
    }

    pub fn file(&self) -> Option<&PathBuf> {
        self.file.as_ref()
    }

    /// This machine's throughput for a run's network (measured now if not known yet).
    pub fn get(&mut self, spec: &RunSpec) -> Result<Option<Throughput>, PoolError> {
        if !spec.model.name.is_network() {
            return Ok(None);
        }
        let key = throughput_key(spec);
        if let Some(known) = self.entries.get(&key) {
            return Ok(Some(*known));
        }
        eprintln!(
            "measuring {} ({} widths, loss {}, batch {}, {} thread(s)) on this machine: a few \
             training steps",
            spec.model.name.display_name(),
            spec.model.preset.name(),
            spec.loss.name(),
            spec.train.batch_size,
            spec.threads
        );
        let Some(measured) = throughput::measure(spec)? else {
            return Ok(None);
        };
        self.entries.insert(key.clone(), measured);
        self.measured_now.push(key);
        Ok(Some(measured))
    }

    /// True if `spec`'s throughput was measured by this process.
    pub fn measured_now(&self, spec: &RunSpec) -> bool {
        self.measured_now.contains(&throughput_key(spec))
    }

    /// Writes the file (atomically) if anything new was measured; a failure to write only
    /// costs the next `plan` a measurement.
    pub fn save(&self) -> Result<(), FileError> {
        let Some(file) = &self.file else {
            return Ok(());
        };
        if self.measured_now.is_empty() {
            return Ok(());
        }
        let stored = StoreFile {
            machine: self.machine.clone(),
            entries: self.entries.clone(),
        };
        let bytes = serde_json::to_vec_pretty(&stored).expect("throughputs always serialise");
        if let Some(folder) = file.parent() {
            crate::fsio::modes::create_dir_all(folder)
                .map_err(crate::fsio::io_error("create", folder))?;
        }
        crate::fsio::atomic::write_atomic(file, &bytes)
    }
}

/// The CPU model, its core count and this build of the program (its version, and the size and
/// modification time of the executable, which change with every build): a measurement is only
/// reused for the same.
fn machine_id() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| {
            info.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, name)| name.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let build = std::env::current_exe()
        .and_then(std::fs::metadata)
        .map(|m| {
            let modified = m
                .modified()
                .ok()
                .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                .map_or(0, |d| d.as_secs());
            format!("{} bytes, built {modified}", m.len())
        })
        .unwrap_or_default();
    format!(
        "{cpu}; {} cores; ctin-exp {} ({build})",
        crate::plan::machine_cores(),
        crate::CODE_VERSION
    )
}

/// The windows one run processes, from its dataset's splits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunWork {
    /// Training windows per epoch (after `train.max_windows_per_epoch`).
    pub train_windows: usize,
    /// Validation windows, evaluated after every epoch.
    pub val_windows: usize,
    /// Test windows (both test groups, at the evaluation step).
    pub test_windows: usize,
}

impl RunWork {
    /// Seconds of a network run: every epoch trained and validated (or the run's wall-time
    /// budget, if smaller), then the test evaluation.
    pub fn seconds(&self, spec: &RunSpec, speed: &Throughput) -> f64 {
        let epoch = self.train_windows as f64 / speed.train_windows_per_s
            + self.val_windows as f64 / speed.inference_windows_per_s;
        let mut training = epoch * spec.train.epochs as f64;
        if let Some(budget) = spec.train.max_wall_s {
            training = training.min(budget);
        }
        training + self.test_windows as f64 / speed.inference_windows_per_s
    }
}

/// Counts a run's windows from its dataset (loaded through `cache`, so a dataset is decoded
/// once per plan and a cached one not at all).
pub fn run_work(spec: &RunSpec, cache: &DatasetCache) -> Result<RunWork, PrepareError> {
    let splits = split_data(spec, cache)?;
    let p = &spec.preprocess;
    let strided = |len: usize, step: usize| {
        if len < p.window {
            0
        } else {
            (len - p.window) / step.max(1) + 1
        }
    };
    let train: usize = splits
        .train
        .iter()
        .map(|s| strided(s.len(), p.train_step))
        .sum();
    let val: usize = splits
        .val
        .iter()
        .map(|s| strided(s.len(), p.train_step))
        .sum();
    let test: usize = splits
        .test
        .iter()
        .map(|(_, s)| windows::evaluation_starts(s.len(), p.window, p.eval_step).len())
        .sum();
    Ok(RunWork {
        train_windows: spec
            .train
            .max_windows_per_epoch
            .map_or(train, |cap| train.min(cap)),
        val_windows: val,
        test_windows: test,
    })
}

/// One run's estimate.
#[derive(Debug, Clone, PartialEq)]
pub enum RunEstimate {
    /// Has a result already: nothing to do.
    Done,
    /// Seconds of work of a network.
    Seconds(f64),
    /// A non-learned baseline: seconds, not estimated.
    Baseline,
    /// Seconds of work of a network whose dataset is missing, from the dataset's published
    /// size, and what was assumed.
    Assumed { seconds: f64, assumption: String },
    /// No estimate, and why (its dataset is missing or cannot be read).
    Unknown(String),
}

impl RunEstimate {
    /// The run's seconds of work, estimated or assumed.
    pub fn seconds(&self) -> Option<f64> {
        match self {
            RunEstimate::Seconds(s) | RunEstimate::Assumed { seconds: s, .. } => Some(*s),
            _ => None,
        }
    }
}

/// A run's windows from its dataset's published size (for a paper dataset whose copy is
/// missing): the seen subjects' recording split 8:1:1, the unseen subjects' tested, at the
/// run's window steps. `None` for a dataset whose size is not known.
pub fn assumed_work(spec: &RunSpec) -> Option<(RunWork, String)> {
    let name = crate::data::summary::dataset_name(&spec.dataset);
    let size = crate::analysis::paper::assumed_size(&name)?;
    let p = &spec.preprocess;
    let samples = size.hours * 3600.0 * size.rate_hz;
    let seen = samples * (1.0 - size.unseen_share);
    let windows = |samples: f64, step: usize| (samples / step.max(1) as f64) as usize;
    let train = windows(0.8 * seen, p.train_step);
    let work = RunWork {
        train_windows: spec
            .train
            .max_windows_per_epoch
            .map_or(train, |cap| train.min(cap)),
        val_windows: windows(0.1 * seen, p.train_step),
        test_windows: windows(0.1 * seen + samples * size.unseen_share, p.eval_step),
    };
    let assumption = format!(
        "{name} is missing: assumed its published size, {} at {} Hz, {:.0} % of it unseen \
         subjects, the rest split 8:1:1 ({} training windows an epoch at step {})",
        size.source,
        size.rate_hz,
        100.0 * size.unseen_share,
        work.train_windows,
        p.train_step
    );
    Some((work, assumption))
}

/// The plan's estimate.
#[derive(Debug, Clone)]
pub struct PlanEstimate {
    /// One per run of the plan, in plan order.
    pub runs: Vec<RunEstimate>,
    /// Runs at once: max(1, cores / threads per run).
    pub slots: usize,
    /// Wall time of the runs to do on `slots` slots, in plan order.
    pub wall_s: f64,
    /// Their total run time.
    pub run_s: f64,
    /// The throughputs used, one per distinct network set-up: (a run that uses it, its speed).
    pub throughputs: Vec<(PlannedRun, Throughput)>,
    /// What one epoch costs, one per distinct dataset × network set-up.
    pub epochs: Vec<EpochCost>,
    /// How each dataset found was split, one line per distinct dataset and split rule.
    pub splits: Vec<String>,
}

/// One line saying how a run's dataset splits: its sequences per part, the test groups, and
/// the rule that made them.
pub fn split_line(spec: &RunSpec, cache: &DatasetCache) -> Result<String, PrepareError> {
    use crate::data::TestGroup;
    let splits = split_data(spec, cache)?;
    let group = |g| splits.test.iter().filter(|(t, _)| *t == g).count();
    let d = &spec.dataset;
    let rule = crate::data::split::SplitRule::of(d).describe(d);
    Ok(format!(
        "{}: {} train, {} validation, {} seen-test and {} unseen-test sequences ({rule})",
        crate::data::summary::dataset_name(d),
        splits.train.len(),
        splits.val.len(),
        group(TestGroup::Seen),
        group(TestGroup::Unseen),
    ))
}

/// One epoch of one kind of run: its dataset, network set-up, windows and time.
#[derive(Debug, Clone, PartialEq)]
pub struct EpochCost {
    /// The dataset's name (its manifest's).
    pub dataset: String,
    /// A run of this kind (its spec names the network set-up).
    pub run: PlannedRun,
    pub train_windows: usize,
    /// Training and validation time of one epoch (s).
    pub seconds: f64,
    /// True if the windows come from the dataset's published size, its copy being missing.
    pub assumed: bool,
}

/// Estimates the runs of `plan` for which `to_do` is true.
///
/// (Long: one pass over the runs that shares the counted work and measured throughputs between
/// runs of the same dataset and network.)
pub fn estimate(
    plan: &Plan,
    to_do: &[bool],
    cores: usize,
    store: &mut ThroughputStore,
    cache: &DatasetCache,
) -> PlanEstimate {
    let threads = plan.threads_per_run();
    let slots = (cores / threads.max(1)).max(1);
    // Shared by every run of the same dataset and windowing (an error too, hence the `Arc`).
    let mut work: BTreeMap<String, Result<RunWork, Arc<PrepareError>>> = BTreeMap::new();
    let mut throughputs: Vec<(PlannedRun, Throughput)> = Vec::new();
    let mut epochs: Vec<EpochCost> = Vec::new();
    let (mut splits, mut split_keys): (Vec<String>, Vec<String>) = (Vec::new(), Vec::new());
    let mut runs = Vec::with_capacity(plan.runs.len());
    for (run, &to_do) in plan.runs.iter().zip(to_do) {
        if !to_do {
            runs.push(RunEstimate::Done);
            continue;
        }
        let spec = &run.spec;
        let key = serde_json::json!({ "dataset": spec.dataset }).to_string();
        if !run.data_missing() && !split_keys.contains(&key) {
            split_keys.push(key);
            if let Ok(text) = split_line(spec, cache) {
                splits.push(text);
            }
        }
        if !spec.model.name.is_network() {
            runs.push(RunEstimate::Baseline);
            continue;
        }
        if run.data_missing() {
            let estimate = match assumed_work(spec) {
                None => RunEstimate::Unknown("its dataset is missing (see above)".into()),
                Some((work, assumption)) => match store.get(spec) {
                    Ok(speed) => {
                        let speed = speed.expect("a network has a throughput");
                        remember(&mut throughputs, run, speed);
                        remember_epoch(&mut epochs, run, &work, &speed, true);
                        RunEstimate::Assumed {
                            seconds: work.seconds(spec, &speed),
                            assumption,
                        }
                    }
                    Err(why) => RunEstimate::Unknown(why.to_string()),
                },
            };
            runs.push(estimate);
            continue;
        }
        // The windows depend on the dataset and the windowing only.
        let key = serde_json::json!({
            "dataset": spec.dataset, "window": spec.preprocess.window,
            "train_step": spec.preprocess.train_step, "eval_step": spec.preprocess.eval_step,
            "cap": spec.train.max_windows_per_epoch,
        })
        .to_string();
        let counted = work
            .entry(key)
            .or_insert_with(|| run_work(spec, cache).map_err(Arc::new))
            .clone();
        runs.push(match counted {
            Err(why) => RunEstimate::Unknown(why.to_string()),
            Ok(counted) => match store.get(spec) {
                Ok(speed) => {
                    let speed = speed.expect("a network has a throughput");
                    remember(&mut throughputs, run, speed);
                    remember_epoch(&mut epochs, run, &counted, &speed, false);
                    RunEstimate::Seconds(counted.seconds(spec, &speed))
                }
                Err(why) => RunEstimate::Unknown(why.to_string()),
            },
        });
    }
    let seconds: Vec<f64> = runs.iter().filter_map(RunEstimate::seconds).collect();
    let wall_s = wall_time(&seconds, slots);
    let run_s = seconds.iter().sum();
    PlanEstimate {
        runs,
        slots,
        wall_s,
        run_s,
        throughputs,
        epochs,
        splits,
    }
}

/// Keeps the epoch cost of the first run of each dataset × network set-up.
fn remember_epoch(
    epochs: &mut Vec<EpochCost>,
    run: &PlannedRun,
    work: &RunWork,
    speed: &Throughput,
    assumed: bool,
) {
    let dataset = crate::data::summary::dataset_name(&run.spec.dataset);
    let key = throughput_key(&run.spec);
    if epochs
        .iter()
        .any(|e| e.dataset == dataset && throughput_key(&e.run.spec) == key)
    {
        return;
    }
    epochs.push(EpochCost {
        dataset,
        run: run.clone(),
        train_windows: work.train_windows,
        seconds: work.train_windows as f64 / speed.train_windows_per_s
            + work.val_windows as f64 / speed.inference_windows_per_s,
        assumed,
    });
}

/// Keeps the first run of each network set-up with its throughput (for the plan's listing).
fn remember(throughputs: &mut Vec<(PlannedRun, Throughput)>, run: &PlannedRun, speed: Throughput) {
    let key = throughput_key(&run.spec);
    if !throughputs
        .iter()
        .any(|(r, _)| throughput_key(&r.spec) == key)
    {
        throughputs.push((run.clone(), speed));
    }
}

/// Wall time of runs of `seconds` each on `slots` parallel slots, handed out in order to the
/// first slot that frees up (as the local scheduler and a Slurm array both do).
pub fn wall_time(seconds: &[f64], slots: usize) -> f64 {
    let mut free_at = vec![0.0f64; slots.max(1)];
    for s in seconds {
        let slot = free_at
            .iter_mut()
            .min_by(|a, b| a.total_cmp(b))
            .expect("at least one slot");
        *slot += s;
    }
    free_at.into_iter().fold(0.0, f64::max)
}

/// A duration for people: `45 s`, `12 min`, `3 h 20 min`, `2 d 4 h` (rounded to the unit shown,
/// so 3,599 s is `1 h 0 min`, not `60 min`).
pub fn human_duration(seconds: f64) -> String {
    let seconds = seconds.max(0.0);
    if seconds < 59.5 {
        return format!("{} s", seconds.round());
    }
    let minutes = (seconds / 60.0).round() as u64;
    if minutes < 60 {
        return format!("{minutes} min");
    }
    if minutes < 24 * 60 {
        return format!("{} h {} min", minutes / 60, minutes % 60);
    }
    let hours = (seconds / 3600.0).round() as u64;
    format!("{} d {} h", hours / 24, hours % 24)
}
