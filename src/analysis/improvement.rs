//! CTIN's improvement over the RoNIN variants (the right-hand block of the paper's Table 2) and
//! its mean over datasets (the paper's headline figures), computed from unrounded means.

use super::method::MethodKey;
use super::{SummaryRow, TRAJECTORY_ERRORS};
use std::collections::BTreeMap;

/// Models whose improvement is reported: CTIN and its convolution ablation.
pub const CTIN_MODELS: [&str; 2] = ["ctin", "ctin_conv"];

/// What CTIN is compared against: RoNIN's networks (and the attention-ablated ResNet).
pub const RONIN_MODELS: [&str; 4] = ["r_lstm", "r_resnet", "r_tcn", "r_resnet_atts"];

/// (baseline − ours) / baseline, in %: positive when ours has the smaller error. The paper's
/// rule, applied to unrounded values.
pub fn improvement_pct(baseline: f64, ours: f64) -> f64 {
    (baseline - ours) / baseline * 100.0
}

/// A CTIN method and the RoNIN method it is compared with.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct Pair {
    /// The CTIN method's label, and its model.
    pub ours: String,
    pub ours_model: String,
    /// The RoNIN method's label, and its model.
    pub baseline: String,
    pub baseline_model: String,
}

impl Pair {
    /// The RoNIN model the paper compares with, where this is one of the paper's own pairs
    /// (CTIN itself, not its convolution ablation).
    pub fn paper_baseline(&self) -> Option<&str> {
        (self.ours_model == "ctin").then_some(self.baseline_model.as_str())
    }
}

/// One CTIN method against one RoNIN method on one dataset's test group.
#[derive(Debug, Clone, PartialEq)]
pub struct Improvement {
    pub dataset: String,
    pub group: String,
    pub pair: Pair,
    /// Per trajectory error (ATE, T-RTE, D-RTE), from the means over seeds.
    pub pct: [f64; TRAJECTORY_ERRORS],
}

/// CTIN method × RoNIN method pairs that share a dataset and test group: like with like (the
/// same other axis values, e.g. both `loss=mse`) where the sweep has such pairs, else every pair
/// (as the paper, which compares CTIN trained with its own loss against RoNIN's). `keys` gives
/// each method's settings ([`super::method::method_keys`]); a method it lacks has none.
pub fn improvements(rows: &[SummaryRow], keys: &BTreeMap<String, MethodKey>) -> Vec<Improvement> {
    let none = BTreeMap::new();
    let settings = |method: &str| keys.get(method).map_or(&none, |k| &k.settings);
    let candidates = |ours: &SummaryRow, baseline: &SummaryRow| {
        RONIN_MODELS.contains(&baseline.model.as_str())
            && baseline.dataset == ours.dataset
            && baseline.group == ours.group
    };
    let pairs: Vec<(&SummaryRow, &SummaryRow)> = rows
        .iter()
        .filter(|r| CTIN_MODELS.contains(&r.model.as_str()))
        .flat_map(|ours| {
            rows.iter()
                .filter(move |b| candidates(ours, b))
                .map(move |b| (ours, b))
        })
        .collect();
    let alike = |(ours, baseline): &(&SummaryRow, &SummaryRow)| {
        settings(&baseline.method) == settings(&ours.method)
    };
    super::method::like_with_like(pairs, alike)
        .into_iter()
        .map(|(ours, baseline)| Improvement {
            dataset: ours.dataset.clone(),
            group: ours.group.clone(),
            pair: Pair {
                ours: ours.method.clone(),
                ours_model: ours.model.clone(),
                baseline: baseline.method.clone(),
                baseline_model: baseline.model.clone(),
            },
            pct: std::array::from_fn(|m| improvement_pct(baseline.metrics[m].0, ours.metrics[m].0)),
        })
        .collect()
}

/// The mean improvement of one pair over every dataset that has both, per test group.
#[derive(Debug, Clone, PartialEq)]
pub struct MeanImprovement {
    pub group: String,
    pub pair: Pair,
    /// Plain mean of the per-dataset percentages (the paper's rule).
    pub pct: [f64; TRAJECTORY_ERRORS],
    pub datasets: usize,
}

/// Mean rows: the per-dataset percentages of each pair and group averaged (not recomputed from
/// pooled errors), sorted by group, then pair.
pub fn mean_improvements(improvements: &[Improvement]) -> Vec<MeanImprovement> {
    let mut pairs: BTreeMap<(&str, &Pair), Vec<&Improvement>> = BTreeMap::new();
    for i in improvements {
        pairs
            .entry((i.group.as_str(), &i.pair))
            .or_default()
            .push(i);
    }
    pairs
        .into_iter()
        .map(|((group, pair), items)| MeanImprovement {
            group: group.to_string(),
            pair: pair.clone(),
            pct: std::array::from_fn(|m| {
                items.iter().map(|i| i.pct[m]).sum::<f64>() / items.len() as f64
            }),
            datasets: items.len(),
        })
        .collect()
}
