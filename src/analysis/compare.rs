//! Two results directories side by side (last night's and tonight's): per-run deltas of every
//! metric, matched by run label (axis values and seed, which survive code changes that alter
//! RunIds), per-method paired bootstrap intervals, and the regressions beyond a threshold.

use super::claims::{self, Claim, ClaimResult, Verdict};
use super::{METRICS, stats};
use crate::store::{RunRecord, RunStatus};
use polars::prelude::*;
use std::collections::{BTreeMap, BTreeSet};

/// Metrics a regression is judged on: ATE, T-RTE, D-RTE and PDE (errors; higher is worse).
pub const JUDGED: [usize; 4] = [0, 1, 2, 3];

/// One run key in either directory.
#[derive(Debug, Clone, PartialEq)]
pub struct RunDelta {
    /// The run's label (`model.name=ctin seed=2`).
    pub key: String,
    pub base_status: Option<RunStatus>,
    pub new_status: Option<RunStatus>,
    /// Mean over the run's test sequences per entry of [`METRICS`], where it was evaluated.
    pub base: Option<Vec<f64>>,
    pub new: Option<Vec<f64>>,
    /// Why this run counts as a regression (empty if it does not).
    pub regressions: Vec<String>,
}

impl RunDelta {
    /// Relative change of metric `m` in %, where both sides have it.
    pub fn change_pct(&self, m: usize) -> Option<f64> {
        let (base, new) = (self.base.as_ref()?[m], self.new.as_ref()?[m]);
        Some(relative_change_pct(base, new))
    }
}

/// (new − base) / base in %; an unchanged zero is 0, a change from zero infinite.
pub fn relative_change_pct(base: f64, new: f64) -> f64 {
    if new == base {
        0.0
    } else {
        (new - base) / base.abs() * 100.0
    }
}

/// One method on one dataset's test group, base against new.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodDelta {
    pub dataset: String,
    pub group: String,
    pub method: String,
    /// Base is the reference: differences are new − base.
    pub comparison: stats::Comparison,
    pub regressions: Vec<String>,
}

/// One claim instance judged in either directory.
#[derive(Debug, Clone, PartialEq)]
pub struct ClaimDelta {
    /// The instance as both sides name it ([`ClaimResult::key`]).
    pub key: String,
    pub base: Option<ClaimResult>,
    pub new: Option<ClaimResult>,
}

impl ClaimDelta {
    pub fn base_verdict(&self) -> Option<Verdict> {
        self.base.as_ref().map(|c| c.verdict)
    }

    pub fn new_verdict(&self) -> Option<Verdict> {
        self.new.as_ref().map(|c| c.verdict)
    }

    /// Judged on both sides, with different verdicts.
    pub fn changed(&self) -> bool {
        self.base.is_some() && self.new.is_some() && self.base_verdict() != self.new_verdict()
    }

    /// A conclusion that stopped holding: reproduced in base, refuted or inconclusive in new.
    pub fn is_regression(&self) -> bool {
        self.base_verdict() == Some(Verdict::Reproduced)
            && matches!(
                self.new_verdict(),
                Some(Verdict::Refuted | Verdict::Inconclusive)
            )
    }
}

/// Everything `ctin-exp compare` reports.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    pub threshold_pct: f64,
    pub runs: Vec<RunDelta>,
    pub methods: Vec<MethodDelta>,
    /// Every claim instance of either side: the changed verdicts first.
    pub claims: Vec<ClaimDelta>,
}

impl Comparison {
    pub fn regressions(&self) -> usize {
        self.runs
            .iter()
            .filter(|r| !r.regressions.is_empty())
            .count()
            + self
                .methods
                .iter()
                .filter(|m| !m.regressions.is_empty())
                .count()
            + self.claims.iter().filter(|c| c.is_regression()).count()
    }
}

/// Pairs the claim instances of two directories by key, the changed verdicts first (then in
/// base's order, then the instances only new has).
pub fn claim_deltas(base: Vec<ClaimResult>, new: Vec<ClaimResult>) -> Vec<ClaimDelta> {
    let mut new_by_key: BTreeMap<String, ClaimResult> =
        new.iter().map(|c| (c.key(), c.clone())).collect();
    let mut deltas: Vec<ClaimDelta> = base
        .into_iter()
        .map(|b| ClaimDelta {
            key: b.key(),
            new: new_by_key.remove(&b.key()),
            base: Some(b),
        })
        .collect();
    deltas.extend(new.into_iter().filter_map(|n| {
        new_by_key.remove(&n.key()).map(|n| ClaimDelta {
            key: n.key(),
            base: None,
            new: Some(n),
        })
    }));
    // A stable sort keeps each part in its order.
    deltas.sort_by_key(|d| !d.changed());
    deltas
}

fn evaluated(record: &RunRecord) -> bool {
    matches!(record.status, RunStatus::Completed | RunStatus::TimedOut)
        && !record.sequences.is_empty()
}

fn run_means(record: &RunRecord) -> Vec<f64> {
    let n = record.sequences.len() as f64;
    (0..METRICS.len())
        .map(|k| {
            record
                .sequences
                .iter()
                .map(|s| super::metric_values(&s.metrics)[k])
                .sum::<f64>()
                / n
        })
        .collect()
}

/// Compares `new` against `base`. A run regresses when it was evaluated in base and is not in
/// new (failed, diverged, missing), or when a judged metric grew by more than `threshold_pct`;
/// a method regresses when its mean over seeds and sequences did.
///
/// (Long: the comparison's rules (missing runs, per-run and per-method regressions) applied in one
/// pass over the matched runs.)
pub fn compare(
    base: &[RunRecord],
    new: &[RunRecord],
    axis_keys: &[String],
    claims: &[Claim],
    threshold_pct: f64,
) -> PolarsResult<Comparison> {
    let by_key = |records: &[RunRecord]| -> BTreeMap<String, RunRecord> {
        records
            .iter()
            .map(|r| (r.label.clone(), r.clone()))
            .collect()
    };
    let (base_runs, new_runs) = (by_key(base), by_key(new));
    let keys: BTreeSet<&String> = base_runs.keys().chain(new_runs.keys()).collect();
    let mut runs = Vec::new();
    for key in keys {
        let (b, n) = (base_runs.get(key), new_runs.get(key));
        let b_means = b.filter(|r| evaluated(r)).map(run_means);
        let n_means = n.filter(|r| evaluated(r)).map(run_means);
        let mut delta = RunDelta {
            key: key.clone(),
            base_status: b.map(|r| r.status),
            new_status: n.map(|r| r.status),
            base: b_means,
            new: n_means,
            regressions: Vec::new(),
        };
        if delta.base.is_some() && delta.new.is_none() {
            delta.regressions.push(match delta.new_status {
                Some(status) => format!("evaluated in base, {} in new", status.name()),
                None => "evaluated in base, no result in new".into(),
            });
        }
        for m in JUDGED {
            if let Some(change) = delta.change_pct(m)
                && change > threshold_pct
            {
                delta
                    .regressions
                    .push(format!("{} {change:+.1} %", METRICS[m].heading()));
            }
        }
        runs.push(delta);
    }

    let base_errors = stats::errors_by_method(&super::results_table(base, axis_keys)?)?;
    let new_errors = stats::errors_by_method(&super::results_table(new, axis_keys)?)?;
    // Both sides are corrected over the union of their instances, so that a claim judged on the
    // same evidence keeps its verdict when the other side has more claims.
    let mut base_claims = claims::instances(claims, base, &base_errors).results;
    let mut new_claims = claims::instances(claims, new, &new_errors).results;
    let family = base_claims
        .iter()
        .chain(&new_claims)
        .map(ClaimResult::key)
        .collect::<BTreeSet<_>>()
        .len();
    claims::correct(&mut base_claims, family);
    claims::correct(&mut new_claims, family);
    let claims = claim_deltas(base_claims, new_claims);
    let mut methods = Vec::new();
    for (key, reference) in &base_errors {
        let Some(other) = new_errors.get(key) else {
            continue;
        };
        let (dataset, group, method) = key;
        let comparison = stats::compare(reference, other, &format!("{dataset}|{group}|{method}"));
        let mut regressions = Vec::new();
        for (m, difference) in comparison.errors.iter().enumerate() {
            if let Some(d) = difference {
                let change = relative_change_pct(d.reference_mean, d.other_mean);
                if change > threshold_pct {
                    regressions.push(format!(
                        "{} {change:+.1} %{}",
                        METRICS[m].heading(),
                        if d.is_clear() {
                            ", larger than the noise"
                        } else {
                            ", within the noise"
                        }
                    ));
                }
            }
        }
        methods.push(MethodDelta {
            dataset: dataset.clone(),
            group: group.clone(),
            method: method.clone(),
            comparison,
            regressions,
        });
    }
    Ok(Comparison {
        threshold_pct,
        runs,
        methods,
        claims,
    })
}
