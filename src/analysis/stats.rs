//! Whether a difference between two methods is larger than the noise: a paired bootstrap over
//! test sequences (both methods are tested on the same sequences) that also resamples each
//! method's seeds, so that both sources of variation widen the interval. The one bootstrap of
//! the crate: the report's comparisons, `compare` and the claims' verdicts all draw from it.

use super::METRICS;
use polars::prelude::*;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::collections::BTreeMap;

/// Bootstrap resamples per comparison.
pub const RESAMPLES: usize = 1000;

/// Per method: seed → sequence → every metric of [`METRICS`], in its order.
pub type SeedSequenceErrors = BTreeMap<u64, BTreeMap<String, [f64; METRICS.len()]>>;

/// Every method's [`SeedSequenceErrors`], by (dataset, group, method).
pub type MethodErrors = BTreeMap<(String, String, String), SeedSequenceErrors>;

/// The metrics of every run × sequence, by (dataset, group, method).
pub fn errors_by_method(table: &DataFrame) -> PolarsResult<MethodErrors> {
    let mut out = MethodErrors::new();
    if table.height() == 0 {
        return Ok(out);
    }
    let text = |name: &str| super::text_column(table, name);
    let (dataset, group, method, sequence) = (
        text("dataset")?,
        text("group")?,
        text("method")?,
        text("sequence")?,
    );
    let seed = table.column("seed")?.u64()?.clone();
    let metrics: Vec<Float64Chunked> = METRICS
        .iter()
        .map(|m| Ok(table.column(m.column())?.f64()?.clone()))
        .collect::<PolarsResult<_>>()?;
    for i in 0..table.height() {
        let key = (
            dataset.get(i).unwrap_or_default().to_string(),
            group.get(i).unwrap_or_default().to_string(),
            method.get(i).unwrap_or_default().to_string(),
        );
        let errors = std::array::from_fn(|m| metrics[m].get(i).unwrap_or(f64::NAN));
        out.entry(key)
            .or_default()
            .entry(seed.get(i).unwrap_or(0))
            .or_default()
            .insert(sequence.get(i).unwrap_or_default().to_string(), errors);
    }
    Ok(out)
}

/// The bootstrap estimate of `other − reference` in one metric.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Difference {
    /// Mean over the shared sequences of each method's mean over seeds.
    pub reference_mean: f64,
    pub other_mean: f64,
    /// `other_mean − reference_mean`.
    pub difference: f64,
    /// 95 % percentile interval of the difference.
    pub low: f64,
    pub high: f64,
}

impl Difference {
    /// True when the interval excludes zero: the difference is larger than the noise.
    pub fn is_clear(&self) -> bool {
        self.low > 0.0 || self.high < 0.0
    }
}

/// A paired comparison of two methods over the sequences both were tested on.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// Sequences both methods have, in every seed used.
    pub sequences: usize,
    pub reference_seeds: usize,
    pub other_seeds: usize,
    /// Per trajectory error (ATE, T-RTE, D-RTE); `None` with fewer than two sequences and fewer
    /// than two seeds on either side (nothing to resample).
    pub errors: [Option<Difference>; super::TRAJECTORY_ERRORS],
}

/// Two methods' values of one metric on the sequences both have in every seed: seeds ×
/// sequences per method, the columns in the same (sequence) order.
#[derive(Debug, Clone, PartialEq)]
pub struct Paired {
    /// The sequences of the columns, sorted.
    pub sequences: Vec<String>,
    pub reference: Vec<Vec<f64>>,
    pub other: Vec<Vec<f64>>,
}

impl Paired {
    /// The paired matrices of metric `m` (an index into [`METRICS`]), over the sequences both
    /// sides have a finite value of it for.
    pub fn of(reference: &SeedSequenceErrors, other: &SeedSequenceErrors, m: usize) -> Paired {
        let mut shared: Vec<&String> = match reference.values().next() {
            Some(first) => first.keys().collect(),
            None => Vec::new(),
        };
        // A sequence counts where every seed of both sides has a finite value of the metric (a
        // D-RTE over a path shorter than its window has none): the bootstrap and the signed-rank
        // test then see the same sequences.
        let finite = |runs: &SeedSequenceErrors, s: &String| {
            runs.values()
                .all(|r| r.get(s).is_some_and(|values| values[m].is_finite()))
        };
        shared.retain(|s| finite(reference, s) && finite(other, s));
        if other.is_empty() {
            shared.clear();
        }
        let matrix = |runs: &SeedSequenceErrors| -> Vec<Vec<f64>> {
            runs.values()
                .map(|by_sequence| shared.iter().map(|s| by_sequence[*s][m]).collect())
                .collect()
        };
        Paired {
            sequences: shared.iter().map(|s| s.to_string()).collect(),
            reference: matrix(reference),
            other: matrix(other),
        }
    }

    /// Whether resampling can say anything: two or more sequences, or two or more seeds on each
    /// side.
    pub fn resamplable(&self) -> bool {
        !self.sequences.is_empty()
            && (self.sequences.len() >= 2 || (self.reference.len() >= 2 && self.other.len() >= 2))
    }

    /// Per sequence, each method's mean over its seeds: (reference, other).
    pub fn seed_means(&self) -> Vec<(f64, f64)> {
        let mean =
            |m: &[Vec<f64>], j: usize| m.iter().map(|row| row[j]).sum::<f64>() / m.len() as f64;
        (0..self.sequences.len())
            .map(|j| (mean(&self.reference, j), mean(&self.other, j)))
            .collect()
    }

    /// The two-level stratified bootstrap: [`RESAMPLES`] draws of (reference mean, other mean),
    /// each from the test sequences resampled in pairs (the same picks for both methods) and
    /// each method's seeds resampled on their own (a seed's weight is how often it was drawn).
    /// Returns the means of the data as they are, then the draws.
    pub fn bootstrap(&self, rng: &mut StdRng) -> ((f64, f64), Vec<(f64, f64)>) {
        let (a, b) = (&self.reference, &self.other);
        let sequences = self.sequences.len();
        let mean_of = |m: &[Vec<f64>], seed_weights: &[f64], picks: &[usize]| -> f64 {
            let total: f64 = seed_weights.iter().sum();
            let mut sum = 0.0;
            for &j in picks {
                let column: f64 = m.iter().zip(seed_weights).map(|(row, w)| w * row[j]).sum();
                sum += column / total;
            }
            sum / picks.len() as f64
        };
        let all: Vec<usize> = (0..sequences).collect();
        let observed = (
            mean_of(a, &vec![1.0; a.len()], &all),
            mean_of(b, &vec![1.0; b.len()], &all),
        );
        let mut draws = Vec::with_capacity(RESAMPLES);
        let mut picks = vec![0; sequences];
        let (mut wa, mut wb) = (vec![0.0; a.len()], vec![0.0; b.len()]);
        for _ in 0..RESAMPLES {
            picks
                .iter_mut()
                .for_each(|p| *p = rng.random_range(0..sequences));
            for weights in [&mut wa, &mut wb] {
                let n = weights.len();
                weights.iter_mut().for_each(|w| *w = 0.0);
                for _ in 0..n {
                    weights[rng.random_range(0..n)] += 1.0;
                }
            }
            draws.push((mean_of(a, &wa, &picks), mean_of(b, &wb, &picks)));
        }
        (observed, draws)
    }

    /// `statistic(reference mean, other mean)` on the data as they are and its 95 % bootstrap
    /// interval over [`Paired::bootstrap`]'s draws from the generator of `label`, with the two
    /// means: `(means, value, low, high)`; `None` where nothing can be resampled. Every
    /// interval of the crate is drawn here, so two that share a label share their draws.
    pub fn interval(
        &self,
        label: &str,
        statistic: impl Fn(f64, f64) -> f64,
    ) -> Option<((f64, f64), f64, f64, f64)> {
        if !self.resamplable() {
            return None;
        }
        let (means, draws) = self.bootstrap(&mut labelled_rng(label));
        let mut values: Vec<f64> = draws.iter().map(|(r, o)| statistic(*r, *o)).collect();
        let (low, high) = interval_95(&mut values);
        Some((means, statistic(means.0, means.1), low, high))
    }
}

/// The generator of one comparison: seeded from its label, so the same inputs give the same
/// interval and a report its same bytes.
pub fn labelled_rng(label: &str) -> StdRng {
    StdRng::from_seed(*blake3::hash(label.as_bytes()).as_bytes())
}

/// The 2.5 % and 97.5 % points of `draws` (sorted in place).
pub fn interval_95(draws: &mut [f64]) -> (f64, f64) {
    draws.sort_by(f64::total_cmp);
    let last = draws.len() - 1;
    let at = |q: f64| draws[((q * last as f64).round() as usize).min(last)];
    (at(0.025), at(0.975))
}

/// The bootstrap interval of `other − reference` in metric `m`; `None` where nothing can be
/// resampled. `label` names the comparison (it seeds the generator).
pub fn difference(
    reference: &SeedSequenceErrors,
    other: &SeedSequenceErrors,
    m: usize,
    label: &str,
) -> Option<Difference> {
    let paired = Paired::of(reference, other, m);
    let ((reference_mean, other_mean), difference, low, high) = paired
        .interval(&format!("{label}:{m}"), |reference, other| {
            other - reference
        })?;
    Some(Difference {
        reference_mean,
        other_mean,
        difference,
        low,
        high,
    })
}

/// Compares `other` against `reference` in the trajectory errors: sequences are resampled in
/// pairs, each method's seeds independently. `label` seeds the generator.
pub fn compare(
    reference: &SeedSequenceErrors,
    other: &SeedSequenceErrors,
    label: &str,
) -> Comparison {
    let sequences = Paired::of(reference, other, 0).sequences.len();
    Comparison {
        sequences,
        reference_seeds: reference.len(),
        other_seeds: other.len(),
        errors: std::array::from_fn(|m| difference(reference, other, m, label)),
    }
}
