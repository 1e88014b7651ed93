//! The floor every learned model must clear: the null model `still` (no motion). Where a
//! learned model's interval against it does not lie below zero on a metric, that metric cannot
//! tell it from a model that learned nothing; where even the best method does not clear it, the
//! metric does not discriminate on that dataset at all (in a 3 × 3 m room ATE is small for
//! anything that stays near the start), and the report says which metrics do.

use super::claims;
use super::method::MethodKey;
use super::stats::{self, MethodErrors};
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
/// `keys` gives each method label's [`MethodKey`] (`method::method_keys`).
///
/// (Long: per dataset × group: pairs each learned method with the null model and marks it, the
/// marks' rules beside each other.)
pub fn floor_checks(
    summary: &[SummaryRow],
    errors: &MethodErrors,
    keys: &BTreeMap<String, MethodKey>,
) -> Vec<FloorCheck> {
    let model_of = |row: &SummaryRow| keys.get(&row.method).map(|k| k.model);
    let mut checks = Vec::new();
    for ((dataset, group), rows) in super::by_cell(summary) {
        let stills: Vec<&SummaryRow> = rows
            .iter()
            .copied()
            .filter(|r| model_of(r) == Some(ModelKind::Still))
            .collect();
        let learned: Vec<&SummaryRow> = rows
            .iter()
            .copied()
            .filter(|r| model_of(r).is_some_and(ModelKind::is_learned))
            .collect();
        let (Some(first_still), false) = (stills.first(), learned.is_empty()) else {
            continue;
        };
        // A learned method's `still` is the one with its evaluation settings (a null model's
        // settings are its `eval.*` axis values, all among the learned method's).
        let still_of = |method: &str| -> &str {
            let settings = keys.get(method).map(|k| &k.settings);
            stills
                .iter()
                .find(|s| {
                    keys.get(&s.method).is_some_and(|still| {
                        still
                            .settings
                            .iter()
                            .all(|(k, v)| settings.and_then(|s| s.get(k)) == Some(v))
                    })
                })
                .unwrap_or(first_still)
                .method
                .as_str()
        };
        let key = |method: &str| (dataset.to_string(), group.to_string(), method.to_string());
        // Per learned method and metric: whether it beats its `still` beyond the noise, on the
        // very draws the claim "method better than Still" is judged on (None where nothing can
        // be resampled). Each is drawn once.
        let clears: Vec<Vec<Option<bool>>> = learned
            .iter()
            .map(|row| {
                let still = still_of(&row.method);
                (0..METRICS.len())
                    .map(|m| {
                        let paired =
                            stats::Paired::of(&errors[&key(still)], &errors[&key(&row.method)], m);
                        let label = claims::bootstrap_label(dataset, group, &row.method, still, m);
                        claims::effect_interval(&paired, &label).map(|(_, low, _)| low > 0.0)
                    })
                    .collect()
            })
            .collect();
        let mut check = FloorCheck {
            dataset: dataset.to_string(),
            group: group.to_string(),
            still: first_still.method.clone(),
            not_below: BTreeSet::new(),
            undiscriminating: Vec::new(),
            discriminating: Vec::new(),
            untestable: clears.iter().all(|c| c[0].is_none()),
            sequences: stats::Paired::of(
                &errors[&key(still_of(&learned[0].method))],
                &errors[&key(&learned[0].method)],
                0,
            )
            .sequences
            .len(),
        };
        if !check.untestable {
            for m in 0..METRICS.len() {
                for (row, clear) in learned.iter().zip(&clears) {
                    if clear[m] == Some(false) {
                        check.not_below.insert((row.method.clone(), m));
                    }
                }
                // The best learned method by mean (the first of equals).
                let best = (0..learned.len())
                    .min_by(|&a, &b| learned[a].metrics[m].0.total_cmp(&learned[b].metrics[m].0))
                    .expect("learned is not empty");
                match clears[best][m] {
                    Some(true) => check.discriminating.push(m),
                    _ => check.undiscriminating.push(m),
                }
            }
        }
        checks.push(check);
    }
    checks
}
