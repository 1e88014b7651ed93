//! Grid expansion into a deterministic list of runs, each identified by a content hash.
//!
//! Invariants (tested in `tests/plan.rs`):
//! - the plan has `product(len of each axis) × len(seeds)` runs, in a fixed order: axes in file
//!   order, the last axis varying fastest, seeds innermost;
//! - a RunId depends only on the resolved run spec, so reordering YAML keys, spelling `5e-4` as
//!   `0.0005`, or moving a value from `base` into an axis of one value changes no RunId;
//! - RunIds within a plan are unique (two points that resolve to the same spec are refused).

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
    let mut seen: BTreeMap<RunId, String> = BTreeMap::new();
    let mut add = |axes: BTreeMap<String, String>,
                   seed: u64,
                   spec: crate::spec::RunSpec,
                   error_at: &dyn Fn(crate::spec::KeyPath, String) -> SpecError|
     -> Result<(), SpecError> {
        // What needs the networks' resolved widths is checked here, above the spec layer.
        crate::model::checks::check_spec(&spec)
            .map_err(|e| error_at(crate::spec::KeyPath::keys(e.path.split('.')), e.message))?;
        let data_fingerprint = match &spec.dataset.root {
            None => None,
            Some(root) => {
                let key = (spec.dataset.format.name().to_string(), root.clone());
                if !fingerprints.contains_key(&key) {
                    let fingerprint = match crate::data::source::fingerprint(
                        std::path::Path::new(root),
                        spec.dataset.format,
                    ) {
                        Ok(fingerprint) => Some(fingerprint),
                        Err(e) => {
                            let at_grid = error_at(
                                crate::spec::KeyPath::keys(["dataset", "root"]),
                                e.to_string(),
                            );
                            let error = grid.root_error(&spec, &e.to_string(), at_grid);
                            if !list_missing {
                                return Err(error);
                            }
                            missing.push(error);
                            None
                        }
                    };
                    fingerprints.insert(key.clone(), fingerprint);
                }
                let data = fingerprints.get(&key).cloned().flatten();
                // The split lists are part of what a run was trained and tested on.
                match (data, &spec.dataset.split_lists) {
                    (Some(data), Some(lists)) => {
                        match crate::data::source::lists_fingerprint(std::path::Path::new(lists)) {
                            Ok(lists) => Some(format!("{data}+{lists}")),
                            Err(e) => {
                                let error = error_at(
                                    crate::spec::KeyPath::keys(["dataset", "split_lists"]),
                                    e.to_string(),
                                );
                                if !list_missing {
                                    return Err(error);
                                }
                                missing.push(error);
                                None
                            }
                        }
                    }
                    (data, _) => data,
                }
            }
        };
        let id = RunId::of(&spec, data_fingerprint.as_deref());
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
        });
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
                add(axes.clone(), seed, spec, &|path, message| {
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
            add(axes.clone(), seed, spec, &|path, message| {
                grid.include_error_at(index, path, message)
            })?;
        }
    }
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
