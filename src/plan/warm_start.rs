//! Warm starts: `train.init_from` names the run whose best weights a run starts from, and
//! planning resolves it to that run (its *parent*).
//!
//! What a user writes, `{KEY}` standing for this run's own value of an axis (or its seed):
//! - `dataset.manifest=synthetic model.name={model.name} seed={seed}`: the one run of this
//!   grid whose axis values (and seed) include these;
//! - `1a2b3c4d5e6f7a8b`: the run of this grid with that RunId;
//! - `LOCATION#SELECTOR`, either form after the `#`: a committed run of another sweep, where
//!   LOCATION is a grid file (`pretrain.yaml`, relative to this grid's folder, like `extends`;
//!   its sweep is in `results/<its name>`, where `run` puts it) or a results folder
//!   (`results/pretrain`, relative to the current folder, like `--results`).
//!
//! Planning checks what can be checked before anything trains, each refusal a [`SpecError`]
//! at the `init_from` value: the selector names exactly one run; the parent is a network with
//! the same architecture (`model.*` and `preprocess.window`, so its weights fit); no run is its
//! own ancestor; a parent of another sweep is committed with weights. It then writes the
//! parent's identity (its training's id, [`ParentRun::identity`]) into the child's spec, so it
//! is part of the child's RunId and of its training's, and orders the plan parents first. A parent of this plan need not
//! have finished: the schedulers start a child once its parent has committed.

use super::{PLAN_FILE, PlannedRun, RunId};
use crate::spec::SpecError;
use crate::spec::claims::same_written_value;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The run a run starts from, as planning resolved `train.init_from`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParentRun {
    /// The parent run, whose committed result leads to its weights.
    pub id: RunId,
    /// What the child's config records (`train.init_from`) and so its RunId: the parent's
    /// training id, which every evaluation of that training shares (so adding a `test_on`
    /// value to the parent's grid changes no child), or its RunId where it has none.
    pub identity: RunId,
    /// The parent's label, for messages and the report.
    pub label: String,
    /// The results folder holding it, for a run of another sweep (absolute); `None` for a run
    /// of this plan, in this sweep's folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub results: Option<PathBuf>,
}

/// Why a reference names no usable parent: the message, put at the `init_from` value by
/// [`link`]'s `error_at`.
#[derive(Debug, Clone)]
struct Refusal(String);

impl From<&str> for Refusal {
    fn from(message: &str) -> Self {
        Refusal(message.to_string())
    }
}

/// A [`Refusal`] with a formatted message.
macro_rules! refuse {
    ($($message:tt)*) => {
        Refusal(format!($($message)*))
    };
}

/// Resolves every run's `train.init_from` (see the module's comment). `error_at(i, message)`
/// is the error at run `i`'s `init_from` value, where the grid wrote it.
///
/// (Long: three passes over the plan, each needing the one before: find every parent, order
/// them (refusing cycles), then give each child its parent's final RunId and its own.)
pub(super) fn link(
    runs: &mut Vec<PlannedRun>,
    grid_file: &Path,
    error_at: &dyn Fn(usize, String) -> SpecError,
) -> Result<(), SpecError> {
    if runs.iter().all(|run| run.spec.train.init_from.is_none()) {
        return Ok(());
    }
    // 1. Find each parent: an index into this plan, or a run of another sweep.
    let mut sweeps: BTreeMap<PathBuf, Result<super::Plan, Refusal>> = BTreeMap::new();
    let mut parent_of: Vec<Option<Parent>> = Vec::with_capacity(runs.len());
    for (index, run) in runs.iter().enumerate() {
        let Some(written) = &run.spec.train.init_from else {
            parent_of.push(None);
            continue;
        };
        let error = |refusal: Refusal| error_at(index, refusal.0);
        if !run.spec.model.name.is_network() {
            return Err(error(Refusal(format!(
                "`{}` is not a network: only a network's training starts from weights (set \
                 init_from on the networks' runs only)",
                run.spec.model.name.name()
            ))));
        }
        let reference = substitute(written, run).map_err(error)?;
        let parent = match reference.split_once('#') {
            None => {
                let candidates = runs.iter().enumerate().filter(|(j, _)| *j != index);
                let j = select(&reference, candidates, "this grid").map_err(error)?;
                Parent::Here(j)
            }
            Some((location, selector)) => {
                let folder = results_folder(location.trim(), grid_file).map_err(error)?;
                let plan = sweeps
                    .entry(folder.clone())
                    .or_insert_with(|| read_sweep(&folder))
                    .as_ref()
                    .map_err(|refusal| error(refusal.clone()))?;
                let place = format!("the sweep in {}", folder.display());
                let j = select(selector, plan.runs.iter().enumerate(), &place).map_err(error)?;
                let found = &plan.runs[j];
                compatible(found, run).map_err(error)?;
                // Whether it is committed with weights is for the store to say: the commands
                // check it before anything runs (`commands::check_parents_committed`).
                let absolute = std::path::absolute(&folder).unwrap_or(folder);
                Parent::Elsewhere(ParentRun {
                    id: found.id.clone(),
                    identity: found.training.clone().unwrap_or_else(|| found.id.clone()),
                    label: found.label.clone(),
                    results: Some(absolute),
                })
            }
        };
        parent_of.push(Some(parent));
    }
    // 2. Depths (a run of this plan after its parent), refusing a run that is its own ancestor.
    let mut depth: Vec<Option<usize>> = vec![None; runs.len()];
    for start in 0..runs.len() {
        let mut chain = vec![start];
        let mut at = start;
        while depth[at].is_none() {
            match &parent_of[at] {
                Some(Parent::Here(j)) => {
                    if chain.contains(j) {
                        let labels: Vec<&str> =
                            chain.iter().map(|&k| runs[k].label.as_str()).collect();
                        // Blamed on a run of the cycle (the start may only lead into it).
                        return Err(error_at(
                            *j,
                            format!(
                                "the warm starts form a cycle (`{}` → back to `{}`): a run \
                                 cannot start from its own descendant",
                                labels.join("` → `"),
                                runs[*j].label
                            ),
                        ));
                    }
                    chain.push(*j);
                    at = *j;
                }
                _ => depth[at] = Some(0),
            }
        }
        // Unwind the chain: each is one deeper than the run it starts from.
        let mut below = depth[at].unwrap_or(0);
        for &k in chain.iter().rev().skip(1) {
            below += 1;
            depth[k] = Some(below);
        }
    }
    // 3. Parents before children: each child takes its parent's final RunId into its spec.
    let mut order: Vec<usize> = (0..runs.len()).collect();
    order.sort_by_key(|&i| depth[i].unwrap_or(0));
    for &i in &order {
        let parent = match parent_of[i].take() {
            None => continue,
            Some(Parent::Elsewhere(parent)) => parent,
            Some(Parent::Here(j)) => {
                compatible(&runs[j], &runs[i]).map_err(|r| error_at(i, r.0))?;
                ParentRun {
                    id: runs[j].id.clone(),
                    identity: runs[j]
                        .training
                        .clone()
                        .unwrap_or_else(|| runs[j].id.clone()),
                    label: runs[j].label.clone(),
                    results: None,
                }
            }
        };
        let run = &mut runs[i];
        run.spec.train.init_from = Some(parent.identity.0.clone());
        run.id = RunId::of_run(
            &run.spec,
            run.data_fingerprint.as_deref(),
            run.test_fingerprint.as_deref(),
        );
        if run.training.is_some() {
            run.training = Some(RunId::of_training(
                &run.spec,
                run.data_fingerprint.as_deref(),
            ));
        }
        run.parent = Some(parent);
    }
    // Two references that name the same parent make the same run.
    let mut seen: BTreeMap<&RunId, &str> = BTreeMap::new();
    for (i, run) in runs.iter().enumerate() {
        if let Some(first) = seen.insert(&run.id, &run.label) {
            return Err(error_at(
                i,
                format!(
                    "runs `{first}` and `{}` start from the same run with the same settings \
                     (RunId {}); remove one",
                    run.label, run.id
                ),
            ));
        }
    }
    let mut ordered: Vec<(usize, PlannedRun)> =
        std::mem::take(runs).into_iter().enumerate().collect();
    ordered.sort_by_key(|(i, _)| depth[*i].unwrap_or(0));
    runs.extend(ordered.into_iter().map(|(_, run)| run));
    Ok(())
}

/// A parent while planning: a run of this plan (its index) or one of another sweep.
enum Parent {
    Here(usize),
    Elsewhere(ParentRun),
}

/// `{KEY}` replaced by this run's value of axis KEY (as its label writes it), `{seed}` by its
/// seed.
fn substitute(written: &str, run: &PlannedRun) -> Result<String, Refusal> {
    let mut out = String::new();
    let mut rest = written;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        let after = &rest[open + 1..];
        let close = after.find('}').ok_or_else(|| {
            refuse!("`{written}`: a `{{` without its `}}` (write `{{KEY}}` for this run's value of an axis)")
        })?;
        let key = &after[..close];
        let value = match key {
            "seed" => run.seed.to_string(),
            _ => run.axes.get(key).cloned().ok_or_else(|| {
                refuse!(
                    "`{written}`: {{{key}}} names no axis of this run (its axes: {}); write the \
                     value itself, or `{{seed}}`",
                    if run.axes.is_empty() {
                        "none".to_string()
                    } else {
                        run.axes.keys().cloned().collect::<Vec<_>>().join(", ")
                    }
                )
            })?,
        };
        out.push_str(&value);
        rest = &after[close + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

/// The index of the one run among `candidates` that `selector` names: a RunId, or `KEY=VALUE`
/// pairs that its axis values (and `seed`) include.
fn select<'a>(
    selector: &str,
    candidates: impl Iterator<Item = (usize, &'a PlannedRun)>,
    place: &str,
) -> Result<usize, Refusal> {
    let selector = selector.trim();
    let candidates: Vec<(usize, &PlannedRun)> = candidates.collect();
    if RunId::is_valid(selector) {
        return candidates
            .iter()
            .find(|(_, run)| run.id.0 == selector)
            .map(|(j, _)| *j)
            .ok_or_else(|| {
                refuse!(
                    "no run of {place} has RunId {selector} (a run of this grid that itself \
                     starts from another is named by its axis values: its RunId is only known \
                     once its own parent is)"
                )
            });
    }
    let pairs = pairs(selector)?;
    let matching: Vec<&(usize, &PlannedRun)> = candidates
        .iter()
        .filter(|(_, run)| {
            pairs.iter().all(|(key, value)| match key.as_str() {
                "seed" => same_written_value(&run.seed.to_string(), value),
                _ => run
                    .axes
                    .get(key)
                    .is_some_and(|axis| same_written_value(axis, value)),
            })
        })
        .collect();
    // Runs that differ only in evaluation keys share one training, so one set of weights: any
    // of them is the parent (the first, so the choice is the same every time).
    let one_training = matching
        .first()
        .and_then(|(_, run)| run.training.as_ref())
        .is_some_and(|training| {
            matching
                .iter()
                .all(|(_, run)| run.training.as_ref() == Some(training))
        });
    match matching.as_slice() {
        [(j, _), ..] if one_training => Ok(*j),
        [(j, _)] => Ok(*j),
        [] => Err(refuse!(
            "`{selector}` names no run of {place}{}",
            candidates
                .first()
                .map(|(_, run)| format!(" (its runs are labelled like `{}`)", run.label))
                .unwrap_or_else(|| " (it has no runs)".into())
        )),
        many => Err(refuse!(
            "`{selector}` names {} runs of {place} (`{}`{}): add keys (such as `seed={{seed}}`) \
             until it names one",
            many.len(),
            many.iter()
                .take(3)
                .map(|(_, run)| run.label.as_str())
                .collect::<Vec<_>>()
                .join("`, `"),
            if many.len() > 3 { ", …" } else { "" }
        )),
    }
}

/// `KEY=VALUE` pairs separated by spaces; a value may hold spaces (`[64, 64]`): a word that
/// does not start a new `KEY=` goes on the value before it.
fn pairs(selector: &str) -> Result<Vec<(String, String)>, Refusal> {
    let mut pairs: Vec<(String, String)> = Vec::new();
    for word in selector.split_whitespace() {
        let new_key = word.split_once('=').filter(|(key, _)| {
            !key.is_empty()
                && key
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '.')
        });
        match (new_key, pairs.last_mut()) {
            (Some((key, value)), _) => pairs.push((key.to_string(), value.to_string())),
            (None, Some((_, value))) => {
                value.push(' ');
                value.push_str(word);
            }
            (None, None) => {
                return Err(refuse!(
                    "`{selector}`: expected a RunId or KEY=VALUE pairs naming a run by its axis \
                     values (`model.name=r_tcn seed=1`)"
                ));
            }
        }
    }
    if pairs.is_empty() {
        return Err("expected a RunId or KEY=VALUE pairs naming a run, got nothing".into());
    }
    Ok(pairs)
}

/// The results folder a LOCATION names: a grid file's sweep, or a results folder.
fn results_folder(location: &str, grid_file: &Path) -> Result<PathBuf, Refusal> {
    if location.is_empty() {
        return Err("expected a grid file or results folder before `#` (`pretrain.yaml#…`)".into());
    }
    let is_grid = location.ends_with(".yaml") || location.ends_with(".yml");
    if !is_grid {
        return Ok(PathBuf::from(location));
    }
    let file = grid_file.parent().unwrap_or(Path::new("")).join(location);
    let grid = crate::spec::Grid::load(&file)
        .map_err(|e| refuse!("the grid `{location}` it names could not be read: {e}"))?;
    Ok(super::default_results_dir(&grid.name))
}

/// Another sweep's plan, as its results folder holds it.
fn read_sweep(folder: &Path) -> Result<super::Plan, Refusal> {
    let file = folder.join(PLAN_FILE);
    let bytes = match std::fs::read(&file) {
        Ok(bytes) => bytes,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(Refusal(format!(
                "no sweep has run in {}: it has no {PLAN_FILE} (run that grid first, or name \
                 the results folder it ran in)",
                folder.display()
            )));
        }
        Err(e) => return Err(Refusal(format!("failed to read {}: {e}", file.display()))),
    };
    let plan: super::Plan = serde_json::from_slice(&bytes)
        .map_err(|e| Refusal(format!("{} is not a plan: {e}", file.display())))?;
    if let Some(bad) = plan.runs.iter().find(|r| !RunId::is_valid(&r.id.0)) {
        return Err(Refusal(format!(
            "{} is not a plan: {:?} is not a RunId",
            file.display(),
            bad.id.0
        )));
    }
    Ok(plan)
}

/// A child can load its parent's weights: both networks, the same architecture and widths.
fn compatible(parent: &PlannedRun, child: &PlannedRun) -> Result<(), Refusal> {
    let (p, c) = (&parent.spec, &child.spec);
    if !p.model.name.is_network() {
        return Err(refuse!(
            "run `{}` is the baseline `{}`: only a network's weights can be started from",
            parent.label,
            p.model.name.name()
        ));
    }
    if p.model != c.model || p.preprocess.window != c.preprocess.window {
        return Err(refuse!(
            "run `{}` is a different network ({} with window {} against this run's {} with \
             window {}, or other `model.*` settings): a warm start needs the same `model.*` and \
             `preprocess.window` as its parent",
            parent.label,
            p.model.name.name(),
            p.preprocess.window,
            c.model.name.name(),
            c.preprocess.window
        ));
    }
    Ok(())
}
