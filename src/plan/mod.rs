//! Grid expansion into a deterministic list of runs, each identified by a content hash.
//!
//! Invariants (tested in `tests/plan.rs`):
//! - the plan has `product(len of each axis) × len(seeds)` runs, in a fixed order: axes in file
//!   order, the last axis varying fastest, seeds innermost;
//! - a RunId depends only on the resolved run spec, so reordering YAML keys, spelling `5e-4` as
//!   `0.0005`, or moving a value from `base` into an axis of one value changes no RunId;
//! - RunIds within a plan are unique (two points that resolve to the same spec are refused).

pub mod warm_start;

use crate::spec::{Grid, RunSpec, SpecError};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;

/// Bumped whenever training, evaluation or the result format change meaning, so that results
/// computed by older code are not mistaken for current ones. Part of every RunId. (Finer than
/// this, every result records the code that made it, `crate::CODE_VERSION`, and `run
/// --rerun-stale` retrains those another version made.) 4: the bounded IVL+CNL, selection on
/// `train.select_on`, RoNIN's losses and weight-normalised R-TCN, CTIN's paper readings.
pub const RESULT_SCHEMA: u32 = 4;

/// A stable content hash of a resolved run spec (16 hex digits of BLAKE3).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct RunId(pub String);

impl RunId {
    /// The id of a spec; `data_fingerprint` identifies a file dataset's contents (see
    /// [`crate::data::source::fingerprint`]), so a changed dataset never reuses old results.
    pub fn of(spec: &RunSpec, data_fingerprint: Option<&str>) -> RunId {
        let canonical = canonical_json(spec);
        let mut hasher = blake3::Hasher::new();
        hasher.update(format!("ctin-exp result schema {RESULT_SCHEMA}\n").as_bytes());
        hasher.update(canonical.as_bytes());
        if let Some(fingerprint) = data_fingerprint {
            hasher.update(format!("\ndata {fingerprint}").as_bytes());
        }
        RunId(hasher.finalize().to_hex()[..16].to_string())
    }

    /// The id of a run: its spec, its data and, with `test_on`, its test data.
    pub fn of_run(spec: &RunSpec, data: Option<&str>, test_data: Option<&str>) -> RunId {
        match test_data {
            None => RunId::of(spec, data),
            Some(test) => {
                let both = format!("{}\ntest data {test}", data.unwrap_or("synthetic"));
                RunId::of(spec, Some(&both))
            }
        }
    }

    /// The id of a run's training: what training reads of the spec (the evaluation keys left
    /// out, `spec::evaluation::training_view`) and of the data. Never equal to a run's id
    /// (another prefix is hashed), so the two cannot be confused in `trainings/`.
    pub fn of_training(spec: &RunSpec, data: Option<&str>) -> RunId {
        let view = crate::spec::evaluation::training_view(spec);
        let mut hasher = blake3::Hasher::new();
        hasher.update(format!("ctin-exp training, result schema {RESULT_SCHEMA}\n").as_bytes());
        hasher.update(canonical_json(&view).as_bytes());
        if let Some(fingerprint) = data {
            hasher.update(format!("\ndata {fingerprint}").as_bytes());
        }
        RunId(hasher.finalize().to_hex()[..16].to_string())
    }

    /// True for strings that could be a RunId (used before turning one into a path).
    pub fn is_valid(text: &str) -> bool {
        text.len() == 16
            && text
                .chars()
                .all(|c| c.is_ascii_hexdigit() && !c.is_ascii_uppercase())
    }
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// JSON with keys sorted at every level (serde_json's map is a BTreeMap without `preserve_order`).
pub fn canonical_json(spec: &RunSpec) -> String {
    let value = serde_json::to_value(spec).expect("a RunSpec always serialises");
    serde_json::to_string(&value).expect("a JSON value always serialises")
}

/// One run of the plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedRun {
    pub id: RunId,
    /// Short human label, e.g. `model.name=r_tcn seed=2`.
    pub label: String,
    /// The axis values of this run (axis key → value as YAML text), without the seed.
    pub axes: BTreeMap<String, String>,
    pub seed: u64,
    pub spec: RunSpec,
    /// Fingerprint of a file dataset's contents (`None` for the synthetic source).
    pub data_fingerprint: Option<String>,
    /// Fingerprint of the `test_on` dataset's contents (`None` without one, or synthetic).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub test_fingerprint: Option<String>,
    /// The id of the network's training ([`RunId::of_training`]): runs with the same one
    /// differ only in evaluation keys and share one training. `None` for the baselines, which
    /// fit (or need) nothing worth sharing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training: Option<RunId>,
    /// The run of the grid this one re-evaluates, for a run `ctin-exp evaluate` added to the
    /// plan (it differs from that run in evaluation keys only, and stays in the plan while that
    /// run does).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub evaluation_of: Option<RunId>,
    /// The run whose best weights this one starts from (`train.init_from`, resolved when
    /// planned; see [`warm_start`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parent: Option<warm_start::ParentRun>,
}

impl PlannedRun {
    /// True for a run of a file dataset that could not be read when planned (only in a plan
    /// from [`expand_listing_missing`]; such a plan is never run).
    pub fn data_missing(&self) -> bool {
        self.spec.dataset.root.is_some() && self.data_fingerprint.is_none()
    }

    /// The label without the seed: runs that differ only by seed share a variant.
    pub fn variant(&self) -> String {
        variant_label(&self.axes)
    }
}

/// The variant of a set of axis values; `base` when the grid has no axes.
pub fn variant_label(axes: &BTreeMap<String, String>) -> String {
    if axes.is_empty() {
        return "base".to_string();
    }
    axes.iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The expanded grid, frozen to `plan.json` before anything runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub grid_name: String,
    pub grid_description: String,
    pub grid_file: String,
    /// Axis keys in file order (columns of the report's tables).
    pub axis_keys: Vec<String>,
    pub runs: Vec<PlannedRun>,
    /// The grid's `policy:` (how the sweep is carried out; no part of any RunId).
    #[serde(default)]
    pub policy: crate::spec::Policy,
    /// The grid's own `claims:` (the paper's are built in; see `analysis::claims`). Not part
    /// of any RunId: a claim is judged on results, it changes none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub claims: Vec<crate::spec::ClaimSpec>,
}

impl Plan {
    /// Threads per run of the sweep (the most any run asks for): runs at once = cores / this.
    pub fn threads_per_run(&self) -> usize {
        self.runs.iter().map(|r| r.spec.threads).max().unwrap_or(1)
    }

    /// Cores a sweep of this plan uses: `--jobs` runs × threads per run, else the grid's
    /// `policy.cores`, else the machine's.
    pub fn sweep_cores(&self, jobs: Option<usize>) -> usize {
        match jobs {
            Some(jobs) => jobs * self.threads_per_run(),
            None => self.policy.cores.unwrap_or_else(machine_cores),
        }
    }
}

/// The file a sweep's plan is frozen to, in its results folder (the store writes and reads it;
/// a warm start reads another sweep's).
pub const PLAN_FILE: &str = "plan.json";

/// Where `run` puts a grid's sweep unless `--results` says otherwise: `results/<grid name>`,
/// relative to the current folder (a warm start from another grid looks there too).
pub fn default_results_dir(grid_name: &str) -> std::path::PathBuf {
    std::path::Path::new("results").join(grid_name)
}

/// The cores this process may use.
pub fn machine_cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// The most runs one grid may expand to: ten times the largest sweep the benchmark suite plans
/// (10,000 runs), and a guard against a grid whose axes multiply to billions.
pub const MAX_RUNS: usize = 100_000;

/// Expands a grid into its plan, validating every run: every combination of the dimensions
/// (free axes and zip groups) that no exclude rule drops, then the include entries, each × every
/// seed. The first invalid run stops expansion with an error naming where the offending value
/// was written. File datasets must exist: their folders are listed and fingerprinted here (once
/// per folder).
pub fn expand(grid: &Grid) -> Result<Plan, SpecError> {
    expand_with(grid, false).map(|(plan, _)| plan)
}

/// Like [`expand`], but a file dataset that cannot be read (a missing root) does not stop the
/// expansion: its runs are listed without a data fingerprint, and each such dataset's error
/// (the path looked for, and where the grid set it) is returned once. For `plan`, which shows
/// what a grid would run; `run` uses [`expand`] and refuses.
pub fn expand_listing_missing(grid: &Grid) -> Result<(Plan, Vec<SpecError>), SpecError> {
    expand_with(grid, true)
}

/// (Long: one walk over the grid's points that resolves, fingerprints, labels and checks each run;
/// its steps share the point's state, and the order of the checks is the order of the errors a
/// user sees.)
fn expand_with(grid: &Grid, list_missing: bool) -> Result<(Plan, Vec<SpecError>), SpecError> {
    let mut fingerprints: BTreeMap<(String, String), Option<String>> = BTreeMap::new();
    let mut missing: Vec<SpecError> = Vec::new();
    let dimensions = grid.dimensions();
    let sizes: Vec<usize> = dimensions
        .iter()
        .map(|axes| grid.axes[axes[0]].values.len())
        .collect();
    let total = sizes
        .iter()
        .fold(1usize, |n, &size| n.saturating_mul(size))
        .saturating_add(grid.includes.len())
        .saturating_mul(grid.seeds.len().max(1));
    if total > MAX_RUNS {
        let at = crate::spec::KeyPath::keys(["axes"]);
        return Err(SpecError::new(
            &grid.file,
            crate::spec::locate::locate(&grid.source, &at),
            at,
            format!(
                "the grid expands to {total} runs (axes × seeds, before exclusions); at most \
                 {MAX_RUNS} are planned: narrow the axes or split the grid"
            ),
        ));
    }
    let mut runs = Vec::new();
    // Where each run was written (its point of the axes, or its include entry), for the errors
    // found once every run is known (`warm_start::link`).
    let mut origins: Vec<Origin> = Vec::new();
    let mut seen: BTreeMap<RunId, String> = BTreeMap::new();
    let mut add = |axes: BTreeMap<String, String>,
                   seed: u64,
                   spec: crate::spec::RunSpec,
                   origin: Origin,
                   error_at: &dyn Fn(crate::spec::KeyPath, String) -> SpecError|
     -> Result<(), SpecError> {
        // What needs the networks' resolved widths is checked here, above the spec layer.
        crate::model::checks::check_spec(&spec)
            .map_err(|e| error_at(crate::spec::KeyPath::keys(e.path.split('.')), e.message))?;
        let data_fingerprint = match dataset_fingerprint(&spec.dataset, &mut fingerprints) {
            Ok(fingerprint) => fingerprint,
            Err((DataPart::Files, e)) => {
                let at_grid = error_at(crate::spec::KeyPath::keys(["dataset", "root"]), e.clone());
                let error = grid.root_error(&spec, &e, at_grid);
                if !list_missing {
                    return Err(error);
                }
                missing.push(error);
                None
            }
            Err((DataPart::Lists, e)) => {
                let error = error_at(crate::spec::KeyPath::keys(["dataset", "split_lists"]), e);
                if !list_missing {
                    return Err(error);
                }
                missing.push(error);
                None
            }
        };
        let test_fingerprint = match &spec.test_on {
            None => None,
            Some(test) => match dataset_fingerprint(&test.dataset, &mut fingerprints) {
                Ok(fingerprint) => fingerprint,
                Err((_, e)) => {
                    let error = error_at(
                        crate::spec::KeyPath::keys(["test_on"]),
                        format!("the test dataset `{}`: {e}", test.manifest),
                    );
                    if !list_missing {
                        return Err(error);
                    }
                    missing.push(error);
                    None
                }
            },
        };
        let id = RunId::of_run(
            &spec,
            data_fingerprint.as_deref(),
            test_fingerprint.as_deref(),
        );
        let training = spec
            .model
            .name
            .is_network()
            .then(|| RunId::of_training(&spec, data_fingerprint.as_deref()));
        let mut label = variant_label(&axes);
        label.push_str(&format!(" seed={seed}"));
        if let Some(first) = seen.insert(id.clone(), label.clone()) {
            return Err(SpecError::new(
                &grid.file,
                None,
                crate::spec::KeyPath::keys(["axes"]),
                format!(
                    "runs `{first}` and `{label}` resolve to the same configuration (RunId {id}); remove one"
                ),
            ));
        }
        runs.push(PlannedRun {
            id,
            label,
            axes,
            seed,
            spec,
            data_fingerprint,
            test_fingerprint,
            training,
            evaluation_of: None,
            parent: None,
        });
        origins.push(origin);
        Ok(())
    };

    let mut position = vec![0usize; sizes.len()];
    let mut choice = vec![0usize; grid.axes.len()];
    loop {
        for (dimension, &at) in dimensions.iter().zip(&position) {
            for &axis in dimension {
                choice[axis] = at;
            }
        }
        if !grid.is_excluded(&choice) {
            let axes: BTreeMap<String, String> = grid
                .axes
                .iter()
                .zip(&choice)
                .map(|(axis, &i)| (axis.key.clone(), value_text(&axis.values[i])))
                .collect();
            for &seed in &grid.seeds {
                let spec = grid.resolve(&choice, seed)?;
                let origin = Origin::Point(choice.clone());
                add(axes.clone(), seed, spec, origin, &|path, message| {
                    grid.error_at(&choice, path, message)
                })?;
            }
        }
        if !advance(&mut position, &sizes) {
            break;
        }
    }
    for (index, include) in grid.includes.iter().enumerate() {
        let axes: BTreeMap<String, String> = include
            .values
            .iter()
            .map(|(key, _, value)| (key.clone(), value_text(value)))
            .collect();
        for &seed in &grid.seeds {
            let spec = grid.resolve_include(index, seed)?;
            add(
                axes.clone(),
                seed,
                spec,
                Origin::Include(index),
                &|path, message| grid.include_error_at(index, path, message),
            )?;
        }
    }
    warm_start::link(&mut runs, &grid.file, &|i, message| {
        let at = crate::spec::KeyPath::keys(["train", "init_from"]);
        match &origins[i] {
            Origin::Point(choice) => grid.error_at(choice, at, message),
            Origin::Include(index) => grid.include_error_at(*index, at, message),
        }
    })?;
    let mut axis_keys: Vec<String> = grid.axes.iter().map(|a| a.key.clone()).collect();
    for include in &grid.includes {
        for (key, ..) in &include.values {
            if !axis_keys.contains(key) {
                axis_keys.push(key.clone());
            }
        }
    }
    let plan = Plan {
        grid_name: grid.name.clone(),
        grid_description: grid.description.clone(),
        grid_file: grid.file.display().to_string(),
        axis_keys,
        runs,
        policy: grid.policy.clone(),
        claims: grid.claims.clone(),
    };
    Ok((plan, missing))
}

/// Where the grid wrote a run: a point of its axes (the value chosen of each), or an include.
enum Origin {
    Point(Vec<usize>),
    Include(usize),
}

/// Which part of a file dataset could not be read: its files or its split lists.
enum DataPart {
    Files,
    Lists,
}

/// The fingerprint of a dataset's files (and split lists), read once per folder: `None` for
/// the synthetic source.
fn dataset_fingerprint(
    dataset: &crate::spec::DatasetSpec,
    fingerprints: &mut BTreeMap<(String, String), Option<String>>,
) -> Result<Option<String>, (DataPart, String)> {
    let Some(root) = &dataset.root else {
        return Ok(None);
    };
    let key = (dataset.format.name().to_string(), root.clone());
    let data = match fingerprints.get(&key) {
        Some(known) => known.clone(),
        None => {
            let read = crate::data::source::fingerprint(std::path::Path::new(root), dataset.format);
            fingerprints.insert(key, read.as_ref().ok().cloned());
            Some(read.map_err(|e| (DataPart::Files, e.to_string()))?)
        }
    };
    // A folder that failed once is refused once (its error was returned then).
    let Some(data) = data else {
        return Ok(None);
    };
    // The split lists are part of what a run was trained and tested on.
    match &dataset.split_lists {
        Some(lists) => crate::data::source::lists_fingerprint(std::path::Path::new(lists))
            .map(|lists| Some(format!("{data}+{lists}")))
            .map_err(|e| (DataPart::Lists, e.to_string())),
        None => Ok(Some(data)),
    }
}

/// Odometer step over the dimensions, last fastest. Returns false after the last combination.
fn advance(choice: &mut [usize], sizes: &[usize]) -> bool {
    for i in (0..choice.len()).rev() {
        choice[i] += 1;
        if choice[i] < sizes[i] {
            return true;
        }
        choice[i] = 0;
    }
    false
}

// Axis values as label text are the spec layer's (its errors print them too).
pub use crate::spec::value_text;
