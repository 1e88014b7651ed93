//! The significance test of the claims: Wilcoxon's signed-rank test on paired differences, and
//! Holm's step-down correction over a family of tests.
//!
//! Conventions follow scipy's `wilcoxon` with `method="exact"` (no ties, up to [`EXACT_MAX_N`]
//! differences) or `method="approx"` (otherwise), so its figures can be checked against ours:
//! zero differences are dropped (`zero_method="wilcox"`), tied magnitudes get their mean rank,
//! the p-value is two-sided, exact where the null distribution of W⁺ can be counted over every
//! sign pattern, else from the normal approximation with the tie correction and no continuity
//! correction. (scipy's default `method="auto"` runs a permutation test for small samples with
//! ties or zeros instead; the normal approximation is the textbook rule there.)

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
    /// Whether the p-value is exact (else the normal approximation).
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
    // Mean ranks over runs of equal magnitude; the tie sizes feed the variance correction.
    let mut ranks = vec![0.0; n];
    let mut ties = Vec::new();
    let mut i = 0;
    while i < n {
        let mut j = i + 1;
        while j < n && nonzero[j].abs() == nonzero[i].abs() {
            j += 1;
        }
        let mean_rank = (i + 1 + j) as f64 / 2.0;
        ranks[i..j].iter_mut().for_each(|r| *r = mean_rank);
        ties.push(j - i);
        i = j;
    }
    let w_plus: f64 = nonzero
        .iter()
        .zip(&ranks)
        .filter(|(d, _)| **d > 0.0)
        .map(|(_, r)| r)
        .sum();
    let tied = ties.iter().any(|&t| t > 1);
    let total = (n * (n + 1)) as f64 / 2.0;
    let (p_value, exact) = if n <= EXACT_MAX_N && !tied {
        // Both tails are the same by symmetry: take the smaller of W⁺ and W⁻.
        let smaller = w_plus.min(total - w_plus).round() as usize;
        ((2.0 * exact_cdf(n, smaller)).min(1.0), true)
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

/// P(W⁺ ≤ w) under the null for `n` differences: every one of the 2ⁿ sign patterns is equally
/// likely, and the number of patterns with rank sum s is counted by dynamic programming
/// (probabilities, so nothing overflows).
pub fn exact_cdf(n: usize, w: usize) -> f64 {
    let top = n * (n + 1) / 2;
    let mut probability = vec![0.0f64; top + 1];
    probability[0] = 1.0;
    for rank in 1..=n {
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
