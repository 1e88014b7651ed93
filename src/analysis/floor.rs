//! The floor every learned model must clear: the null model `still` (no motion). Where a
//! learned model's interval against it does not lie below zero on a metric, that metric cannot
//! tell it from a model that learned nothing; where even the best method does not clear it, the
//! metric does not discriminate on that dataset at all (in a 3 × 3 m room ATE is small for
//! anything that stays near the start), and the report says which metrics do.

use super::claims;
use super::stats::{self, SeedSequenceErrors};
use super::{METRICS, SummaryRow};
use crate::spec::ModelKind;
use std::collections::{BTreeMap, BTreeSet};

/// One dataset × test group that has `still` beside learned models.
#[derive(Debug, Clone, PartialEq)]
pub struct FloorCheck {
    pub dataset: String,
    pub group: String,
    /// The `still` method it compares against.
    pub still: String,
    /// (learned method, metric index) whose interval against `still` does not lie below zero.
    pub not_below: BTreeSet<(String, usize)>,
    /// Metrics where the best learned method (by mean) does not clear `still`: the warning.
    pub undiscriminating: Vec<usize>,
    /// Metrics where it does.
    pub discriminating: Vec<usize>,
    /// Nothing could be resampled (one test sequence, and one seed on a side): no metric can
    /// tell a learned model from `still` here, and nothing is marked.
    pub untestable: bool,
    /// Paired test sequences.
    pub sequences: usize,
}

/// Checks every dataset × group of `summary` that has a `still` method and learned ones.
pub fn floor_checks(
    summary: &[SummaryRow],
    errors: &BTreeMap<(String, String, String), SeedSequenceErrors>,
) -> Vec<FloorCheck> {
    let cells = super::by_cell(summary);
    let model_of = |row: &SummaryRow| serde_yaml::from_str::<ModelKind>(&row.model).ok();
    let mut checks = Vec::new();
    for ((dataset, group), rows) in cells {
        let stills: Vec<&&SummaryRow> = rows
            .iter()
            .filter(|r| model_of(r) == Some(ModelKind::Still))
            .collect();
        let learned: Vec<&&SummaryRow> = rows
            .iter()
            .filter(|r| model_of(r).is_some_and(ModelKind::is_learned))
            .collect();
        let Some(first_still) = stills.first() else {
            continue;
        };
        if learned.is_empty() {
            continue;
        }
        // A learned method's `still` is the one with the same evaluation settings: its label's
        // settings (after the name) are all among the method's.
        let still_of = |method: &str| -> &str {
            let settings: BTreeSet<&str> = method.split(' ').collect();
            stills
                .iter()
                .find(|s| s.method.split(' ').skip(1).all(|t| settings.contains(t)))
                .unwrap_or(first_still)
                .method
                .as_str()
        };
        let key = |method: &str| (dataset.to_string(), group.to_string(), method.to_string());
        // Whether `method` beats its `still` on metric m beyond the noise, on the very draws the
        // claim "method better than Still" is judged on; None where nothing can be resampled.
        let clears = |method: &str, m: usize| {
            let still = still_of(method);
            let paired = stats::Paired::of(&errors[&key(still)], &errors[&key(method)], m);
            let label = claims::bootstrap_label(dataset, group, method, still, m);
            claims::effect_interval(&paired, &label).map(|(_, low, _)| low > 0.0)
        };
        let mut check = FloorCheck {
            dataset: dataset.to_string(),
            group: group.to_string(),
            still: first_still.method.clone(),
            not_below: BTreeSet::new(),
            undiscriminating: Vec::new(),
            discriminating: Vec::new(),
            untestable: learned.iter().all(|r| clears(&r.method, 0).is_none()),
            sequences: stats::Paired::of(
                &errors[&key(still_of(&learned[0].method))],
                &errors[&key(&learned[0].method)],
                0,
            )
            .sequences
            .len(),
        };
        if check.untestable {
            checks.push(check);
            continue;
        }
        for m in 0..METRICS.len() {
            let mut best: Option<(&str, f64, Option<bool>)> = None;
            for row in &learned {
                let clear = clears(&row.method, m);
                if clear == Some(false) {
                    check.not_below.insert((row.method.clone(), m));
                }
                if best.is_none_or(|(_, mean, _)| row.metrics[m].0 < mean) {
                    best = Some((&row.method, row.metrics[m].0, clear));
                }
            }
            match best {
                Some((_, _, Some(true))) => check.discriminating.push(m),
                _ => check.undiscriminating.push(m),
            }
        }
        checks.push(check);
    }
    checks
}
