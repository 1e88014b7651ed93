//! The cross-dataset matrix (runs with `test_on`): per method, rows the dataset it trained on,
//! columns the dataset it was tested on, the diagonal marked; and the robustness curves (runs
//! with an `eval.perturb.*` axis): a metric against the perturbation, per method.
//!
//! Both reduce a run to the mean of its test sequences (seen and unseen pooled: the subjects
//! of another dataset are all unseen) and a cell or a point to the mean over its runs (seeds).

use super::{dataset_label, method};
use crate::data::summary::dataset_name;
use crate::store::{RunRecord, RunStatus};
use std::collections::BTreeMap;

/// The name of the dataset a run was tested on: its `test_on` manifest's, else the training
/// dataset's own.
pub fn tested_on(record: &RunRecord) -> String {
    match &record.spec.test_on {
        Some(test) => dataset_name(&test.dataset),
        None => dataset_name(&record.spec.dataset),
    }
}

/// True for a run tested on another dataset than it trained on.
pub fn is_cross_dataset(record: &RunRecord) -> bool {
    tested_on(record) != dataset_name(&record.spec.dataset)
}

/// The records, each evaluation once: a run that repeats an earlier one's evaluation (the same
/// method, training dataset, test dataset and seed: `test_on` naming the dataset a run of the
/// grid already tests on, say) is left out, so no seed is counted twice.
pub fn each_evaluation_once(records: &[RunRecord]) -> Vec<&RunRecord> {
    let mut seen = std::collections::HashSet::new();
    records
        .iter()
        .filter(|r| {
            seen.insert((
                dataset_label(r),
                tested_on(r),
                method::MethodKey::of(r).label(),
                r.seed,
            ))
        })
        .collect()
}

/// A run's mean of every metric (`analysis::METRICS`, in their order and units) over its test
/// sequences; `None` for a run without any.
fn run_means(record: &RunRecord) -> Option<[f64; METRIC_COUNT]> {
    let n = record.sequences.len();
    (n > 0 && matches!(record.status, RunStatus::Completed | RunStatus::TimedOut)).then(|| {
        super::METRICS.map(|metric| {
            record
                .sequences
                .iter()
                .map(|s| s.metrics.value(metric))
                .sum::<f64>()
                / n as f64
        })
    })
}

const METRIC_COUNT: usize = super::METRICS.len();

/// One cell of the matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct MatrixCell {
    pub ate: f64,
    pub t_rte: f64,
    /// Runs (seeds) averaged.
    pub runs: usize,
}

/// One method's matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodMatrix {
    pub method: String,
    /// Training datasets (rows) and test datasets (columns), in name order.
    pub trained_on: Vec<String>,
    pub tested_on: Vec<String>,
    /// `cells[row][column]`; `None` where no run trained on the row was tested on the column.
    pub cells: Vec<Vec<Option<MatrixCell>>>,
}

impl MethodMatrix {
    /// True for a cell on the diagonal: the dataset trained on is the one tested on.
    pub fn is_diagonal(&self, row: usize, column: usize) -> bool {
        // A training dataset's label may carry `dataset.*` settings after its name.
        self.trained_on[row].split(' ').next() == Some(self.tested_on[column].as_str())
    }
}

/// The matrices of a sweep's methods, in label order; empty unless a run has `test_on`.
pub fn matrices(records: &[RunRecord]) -> Vec<MethodMatrix> {
    if records.iter().all(|r| r.spec.test_on.is_none()) {
        return Vec::new();
    }
    // method → (trained on, tested on) → (ATE sum, T-RTE sum, runs)
    type Sums = BTreeMap<(String, String), (f64, f64, usize)>;
    let mut methods: BTreeMap<String, Sums> = BTreeMap::new();
    for record in each_evaluation_once(records) {
        let Some(means) = run_means(record) else {
            continue;
        };
        let (ate, t_rte) = (means[0], means[1]);
        let cell = methods
            .entry(method::MethodKey::of(record).label())
            .or_default()
            .entry((dataset_label(record), tested_on(record)))
            .or_default();
        *cell = (cell.0 + ate, cell.1 + t_rte, cell.2 + 1);
    }
    methods
        .into_iter()
        .map(|(method, sums)| {
            let mut trained_on: Vec<String> = sums.keys().map(|(t, _)| t.clone()).collect();
            let mut tested_on: Vec<String> = sums.keys().map(|(_, t)| t.clone()).collect();
            trained_on.dedup();
            tested_on.sort();
            tested_on.dedup();
            let cells = trained_on
                .iter()
                .map(|row| {
                    tested_on
                        .iter()
                        .map(|column| {
                            sums.get(&(row.clone(), column.clone()))
                                .map(|&(a, t, n)| MatrixCell {
                                    ate: a / n as f64,
                                    t_rte: t / n as f64,
                                    runs: n,
                                })
                        })
                        .collect()
                })
                .collect();
            MethodMatrix {
                method,
                trained_on,
                tested_on,
                cells,
            }
        })
        .collect()
}

/// One method's robustness curve for one perturbation: (perturbation, mean ATE, mean T-RTE)
/// per value, ascending.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustnessCurve {
    /// The perturbation's key (`eval.perturb.gyro_bias_rad_s`).
    pub key: String,
    /// The dataset tested on.
    pub dataset: String,
    /// The method without the perturbation's own setting.
    pub method: String,
    /// (perturbation, the mean of each of `analysis::METRICS`) per value, ascending.
    pub points: Vec<(f64, [f64; METRIC_COUNT])>,
}

/// The curves of every `eval.perturb.*` axis of the sweep (same-dataset runs only), by key,
/// dataset and method.
pub fn robustness_curves(records: &[RunRecord], axis_keys: &[String]) -> Vec<RobustnessCurve> {
    let mut curves = Vec::new();
    for key in axis_keys.iter().filter(|k| k.starts_with("eval.perturb.")) {
        // (dataset, method) → perturbation value (as bits, to order exactly) → sums
        type Points = BTreeMap<u64, (f64, [f64; METRIC_COUNT], usize)>;
        let mut groups: BTreeMap<(String, String), Points> = BTreeMap::new();
        for record in each_evaluation_once(records)
            .into_iter()
            .filter(|r| !is_cross_dataset(r))
        {
            // Read from the spec: a run without the axis (one `evaluate` perturbed) has the
            // default, no perturbation, and is the curve's first point.
            let (Some(value), Some(means)) = (spec_number(record, key), run_means(record)) else {
                continue;
            };
            let mut method_key = method::MethodKey::of(record);
            method_key.settings.remove(key);
            let point = groups
                .entry((dataset_label(record), method_key.label()))
                .or_default()
                .entry(ordered_bits(value))
                .or_insert((value, [0.0; METRIC_COUNT], 0));
            for (sum, mean) in point.1.iter_mut().zip(means) {
                *sum += mean;
            }
            point.2 += 1;
        }
        for ((dataset, method), points) in groups {
            curves.push(RobustnessCurve {
                key: key.clone(),
                dataset,
                method,
                points: points
                    .into_values()
                    .map(|(x, sums, n)| (x, sums.map(|sum| sum / n as f64)))
                    .collect(),
            });
        }
    }
    curves
}

/// A run's value of the perturbation `key` (`eval.perturb.<name>`), read through the key's
/// one schema entry; `None` for another key.
fn spec_number(record: &RunRecord, key: &str) -> Option<f64> {
    let entry = crate::spec::schema::RUN_KEYS
        .iter()
        .find(|entry| entry.path == key && key.starts_with("eval.perturb."))?;
    match (entry.get)(&record.spec) {
        crate::spec::schema::Value::Real(value) => value,
        _ => None,
    }
}

/// A key that orders non-negative finite reals as the reals are ordered (their bit patterns
/// do, for non-negative values).
fn ordered_bits(value: f64) -> u64 {
    value.max(0.0).to_bits()
}
