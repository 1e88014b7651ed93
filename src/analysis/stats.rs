//! Whether a difference between two methods is larger than the noise: a paired bootstrap over
//! test sequences (both methods are tested on the same sequences) that also resamples each
//! method's seeds, so that both sources of variation widen the interval.

use super::{METRICS, TRAJECTORY_ERRORS};
use polars::prelude::*;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::collections::BTreeMap;

/// Bootstrap resamples per comparison.
pub const RESAMPLES: usize = 1000;

/// Per method: seed → sequence → trajectory errors (ATE, T-RTE, D-RTE).
pub type SeedSequenceErrors = BTreeMap<u64, BTreeMap<String, [f64; TRAJECTORY_ERRORS]>>;

/// The trajectory errors of every run × sequence, by (dataset, group, method).
pub fn errors_by_method(
    table: &DataFrame,
) -> PolarsResult<BTreeMap<(String, String, String), SeedSequenceErrors>> {
    let mut out: BTreeMap<(String, String, String), SeedSequenceErrors> = BTreeMap::new();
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
    let metrics: Vec<Float64Chunked> = METRICS[..TRAJECTORY_ERRORS]
        .iter()
        .map(|(m, _)| Ok(table.column(m)?.f64()?.clone()))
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

/// The bootstrap estimate of `other − reference` in one trajectory error.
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
    /// Per trajectory error; `None` with fewer than two sequences and fewer than two seeds on
    /// either side (nothing to resample).
    pub errors: [Option<Difference>; TRAJECTORY_ERRORS],
}

/// Compares `other` against `reference`: sequences are resampled in pairs, each method's seeds
/// independently. `label` seeds the generator, so the same inputs give the same interval.
pub fn compare(
    reference: &SeedSequenceErrors,
    other: &SeedSequenceErrors,
    label: &str,
) -> Comparison {
    // Sequences every seed of both methods has.
    let mut shared: Vec<&String> = match reference.values().next() {
        Some(first) => first.keys().collect(),
        None => Vec::new(),
    };
    shared.retain(|s| {
        reference.values().all(|m| m.contains_key(*s)) && other.values().all(|m| m.contains_key(*s))
    });
    let matrix = |runs: &SeedSequenceErrors, m: usize| -> Vec<Vec<f64>> {
        runs.values()
            .map(|by_sequence| shared.iter().map(|s| by_sequence[*s][m]).collect())
            .collect()
    };
    let resamplable = shared.len() >= 2 || (reference.len() >= 2 && other.len() >= 2);
    let errors = std::array::from_fn(|m| {
        if shared.is_empty() || other.is_empty() || !resamplable {
            return None;
        }
        let mut rng =
            StdRng::from_seed(*blake3::hash(format!("{label}:{m}").as_bytes()).as_bytes());
        Some(bootstrap(
            &matrix(reference, m),
            &matrix(other, m),
            &mut rng,
        ))
    });
    Comparison {
        sequences: shared.len(),
        reference_seeds: reference.len(),
        other_seeds: other.len(),
        errors,
    }
}

/// `a` and `b` are seeds × sequences with the same sequence columns.
fn bootstrap(a: &[Vec<f64>], b: &[Vec<f64>], rng: &mut StdRng) -> Difference {
    let sequences = a[0].len();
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
    let reference_mean = mean_of(a, &vec![1.0; a.len()], &all);
    let other_mean = mean_of(b, &vec![1.0; b.len()], &all);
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
        draws.push(mean_of(b, &wb, &picks) - mean_of(a, &wa, &picks));
    }
    draws.sort_by(f64::total_cmp);
    let at = |q: f64| draws[((q * (RESAMPLES - 1) as f64).round() as usize).min(RESAMPLES - 1)];
    Difference {
        reference_mean,
        other_mean,
        difference: other_mean - reference_mean,
        low: at(0.025),
        high: at(0.975),
    }
}
