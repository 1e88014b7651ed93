//! The significance test of the claims: Wilcoxon's signed-rank test on paired differences, and
//! Holm's step-down correction over a family of tests.
//!
//! Conventions follow scipy's `wilcoxon`, so its figures can be checked against ours: zero
//! differences are dropped (`zero_method="wilcox"`), tied magnitudes get their mean rank, and the
//! p-value is two-sided. Up to [`EXACT_MAX_N`] differences it is exact: the null distribution of
//! W⁺ is counted over every sign pattern of the ranks as they are, mean ranks of ties included
//! (the exact permutation test, what scipy's `method="exact"` gives without ties and its
//! permutation method with them). Above, it is the normal approximation with the tie correction
//! and no continuity correction (`method="approx"`). The normal approximation is not used for
//! small tied samples: there it can give p-values no sign pattern reaches (four differences of
//! +1: 0.046 against the exact 0.125).

/// The most non-zero differences whose null distribution is counted exactly (scipy's limit).
pub const EXACT_MAX_N: usize = 50;

/// The outcome of one signed-rank test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignedRank {
    /// Non-zero differences tested.
    pub n: usize,
    /// The sum of the ranks of the positive differences.
    pub w_plus: f64,
    /// Two-sided p-value; 1 where nothing was tested.
    pub p_value: f64,
    /// Whether the p-value is exact (at most [`EXACT_MAX_N`] differences; else the normal
    /// approximation).
    pub exact: bool,
}

/// Wilcoxon's signed-rank test of "the differences are symmetric about zero".
pub fn signed_rank(differences: &[f64]) -> SignedRank {
    let mut nonzero: Vec<f64> = differences
        .iter()
        .copied()
        .filter(|d| *d != 0.0 && d.is_finite())
        .collect();
    let n = nonzero.len();
    if n == 0 {
        return SignedRank {
            n,
            w_plus: 0.0,
            p_value: 1.0,
            exact: true,
        };
    }
    nonzero.sort_by(|a, b| a.abs().total_cmp(&b.abs()));
    // Mean ranks over runs of equal magnitude, kept doubled (i + 1 + j, an integer) for the
    // exact count; the tie sizes feed the normal approximation's variance correction.
    let mut doubled_ranks = vec![0usize; n];
    let mut ties = Vec::new();
    let mut i = 0;
    while i < n {
        let mut j = i + 1;
        while j < n && nonzero[j].abs() == nonzero[i].abs() {
            j += 1;
        }
        doubled_ranks[i..j].iter_mut().for_each(|r| *r = i + 1 + j);
        ties.push(j - i);
        i = j;
    }
    let doubled_w_plus: usize = nonzero
        .iter()
        .zip(&doubled_ranks)
        .filter(|(d, _)| **d > 0.0)
        .map(|(_, r)| r)
        .sum();
    let w_plus = doubled_w_plus as f64 / 2.0;
    let total = (n * (n + 1)) as f64 / 2.0;
    let (p_value, exact) = if n <= EXACT_MAX_N {
        // Both tails are the same by symmetry: take the smaller of W⁺ and W⁻.
        let smaller = doubled_w_plus.min(n * (n + 1) - doubled_w_plus);
        ((2.0 * rank_sum_cdf(&doubled_ranks, smaller)).min(1.0), true)
    } else {
        let mean = total / 2.0;
        let tie_term: f64 = ties.iter().map(|&t| (t * t * t - t) as f64).sum::<f64>() / 48.0;
        let variance = (n * (n + 1) * (2 * n + 1)) as f64 / 24.0 - tie_term;
        let z = (w_plus - mean) / variance.sqrt();
        ((2.0 * normal_upper_tail(z.abs())).min(1.0), false)
    };
    SignedRank {
        n,
        w_plus,
        p_value,
        exact,
    }
}

/// P(W⁺ ≤ w) under the null for `n` untied differences (ranks 1..n).
pub fn exact_cdf(n: usize, w: usize) -> f64 {
    let ranks: Vec<usize> = (1..=n).collect();
    rank_sum_cdf(&ranks, w)
}

/// P(sum of the ranks given a positive sign ≤ w) under the null, for integer `ranks`: every one
/// of the 2ⁿ sign patterns is equally likely, and the patterns with rank sum s are counted by
/// dynamic programming (probabilities, so nothing overflows).
pub fn rank_sum_cdf(ranks: &[usize], w: usize) -> f64 {
    let top: usize = ranks.iter().sum();
    let mut probability = vec![0.0f64; top + 1];
    probability[0] = 1.0;
    for &rank in ranks {
        for s in (0..=top).rev() {
            let with = if s >= rank {
                probability[s - rank]
            } else {
                0.0
            };
            probability[s] = 0.5 * (probability[s] + with);
        }
    }
    probability[..=w.min(top)].iter().sum()
}

/// P(Z > z) for a standard normal Z.
pub fn normal_upper_tail(z: f64) -> f64 {
    0.5 * libm::erfc(z / std::f64::consts::SQRT_2)
}

/// Holm's step-down adjustment: the i-th smallest of m p-values is multiplied by m − i + 1, and
/// the adjusted values are made non-decreasing in that order (capped at 1). Controls the
/// family-wise error rate for any dependence between the tests. The result is in input order.
pub fn holm(p_values: &[f64]) -> Vec<f64> {
    let m = p_values.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| p_values[a].total_cmp(&p_values[b]));
    let mut adjusted = vec![1.0; m];
    let mut running = 0.0f64;
    for (i, &index) in order.iter().enumerate() {
        let scaled = (p_values[index] * (m - i) as f64).min(1.0);
        running = running.max(scaled);
        adjusted[index] = running;
    }
    adjusted
}
