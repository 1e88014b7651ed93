//! Whether a predicted σ means anything: the velocity errors of a test sequence judged against
//! the per-axis standard deviations the covariance head predicted with them.
//!
//! The conventions (named in the report's conventions box):
//! - the covariance is diagonal, one σ per horizontal axis and sample, as CTIN's head predicts
//!   it; overlapping windows' log σ are averaged per sample like their velocities;
//! - *coverage at kσ*: the share of samples whose error on an axis lies within k σ of zero
//!   (a calibrated Gaussian: 68.3 / 95.4 / 99.7 % at 1 / 2 / 3σ, [`expected_coverage`]);
//! - *NEES*: the mean over samples of eᵀ Σ⁻¹ e = (eₓ/σₓ)² + (e_y/σ_y)² (2 when calibrated,
//!   above 2 when σ is too small, below when too large);
//! - *log-likelihood*: the mean over samples of the log density of e under N(0, Σ), in nats
//!   (higher is better; it rewards a σ that is both calibrated and small);
//! - samples whose error or σ is not finite, or whose σ is not positive, are left out and
//!   counted ([`Calibration::skipped`]).
//!
//! These are the checks TLIO's authors apply to their learned covariance.

use serde::{Deserialize, Serialize};

/// The multiples of σ the calibration curve is drawn at: 0.1σ to 3σ.
pub const CURVE_SIGMAS: [f64; 30] = [
    0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 1.9,
    2.0, 2.1, 2.2, 2.3, 2.4, 2.5, 2.6, 2.7, 2.8, 2.9, 3.0,
];

/// The share of a Gaussian's values within `k` standard deviations of its mean.
pub fn expected_coverage(k: f64) -> f64 {
    libm::erf(k / std::f64::consts::SQRT_2)
}

/// How the predicted σ of one sequence (or of several, pooled) describes its velocity errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Samples judged.
    pub samples: usize,
    /// Samples left out: an error or σ not finite, or σ not positive.
    pub skipped: usize,
    /// Per axis (x, y): the share of samples whose error is within 1σ, 2σ and 3σ.
    pub within_sigma: [[f64; 3]; 2],
    /// Both axes pooled: the share of errors within k σ for each k of [`CURVE_SIGMAS`].
    pub curve: Vec<f64>,
    /// Mean normalised estimation error squared (ideal 2 for the 2-D velocity).
    pub nees: f64,
    /// Mean log-likelihood per sample of the 2-D error (nats).
    pub log_likelihood: f64,
}

impl Calibration {
    /// The calibration of `predicted` velocities against `truth`, with the predicted per-axis
    /// standard deviations `sigma`, all per sample; `None` when no sample can be judged.
    pub fn of(predicted: &[[f64; 2]], truth: &[[f64; 2]], sigma: &[[f64; 2]]) -> Option<Self> {
        assert_eq!(predicted.len(), truth.len());
        assert_eq!(predicted.len(), sigma.len());
        let mut within = [[0usize; 3]; 2];
        let mut curve = vec![0usize; CURVE_SIGMAS.len()];
        let (mut samples, mut skipped) = (0usize, 0usize);
        let (mut nees, mut log_likelihood) = (0.0f64, 0.0f64);
        let log_2pi = (2.0 * std::f64::consts::PI).ln();
        for ((p, t), s) in predicted.iter().zip(truth).zip(sigma) {
            let z = [(p[0] - t[0]) / s[0], (p[1] - t[1]) / s[1]];
            let judged =
                z.iter().all(|z| z.is_finite()) && s.iter().all(|s| s.is_finite() && *s > 0.0);
            if !judged {
                skipped += 1;
                continue;
            }
            samples += 1;
            for axis in 0..2 {
                let distance = z[axis].abs();
                for (k, count) in within[axis].iter_mut().enumerate() {
                    *count += usize::from(distance <= (k + 1) as f64);
                }
                for (threshold, count) in CURVE_SIGMAS.iter().zip(&mut curve) {
                    *count += usize::from(distance <= *threshold);
                }
            }
            let squared = z[0] * z[0] + z[1] * z[1];
            nees += squared;
            log_likelihood += -0.5 * squared - s[0].ln() - s[1].ln() - log_2pi;
        }
        if samples == 0 {
            return None;
        }
        let n = samples as f64;
        Some(Calibration {
            samples,
            skipped,
            within_sigma: within.map(|axis| axis.map(|c| c as f64 / n)),
            curve: curve.iter().map(|c| *c as f64 / (2.0 * n)).collect(),
            nees: nees / n,
            log_likelihood: log_likelihood / n,
        })
    }

    /// Several sequences' calibrations as one, each weighted by the samples it judged (the
    /// statistics of all their samples together); `None` for none.
    pub fn pooled<'a>(parts: impl IntoIterator<Item = &'a Calibration>) -> Option<Calibration> {
        let parts: Vec<&Calibration> = parts.into_iter().collect();
        let samples: usize = parts.iter().map(|c| c.samples).sum();
        if samples == 0 {
            return None;
        }
        let weight = |c: &Calibration| c.samples as f64 / samples as f64;
        let mean = |value: &dyn Fn(&Calibration) -> f64| -> f64 {
            parts.iter().map(|c| value(c) * weight(c)).sum()
        };
        let mut within_sigma = [[0.0; 3]; 2];
        for (axis, row) in within_sigma.iter_mut().enumerate() {
            for (k, cell) in row.iter_mut().enumerate() {
                *cell = mean(&|c| c.within_sigma[axis][k]);
            }
        }
        Some(Calibration {
            samples,
            skipped: parts.iter().map(|c| c.skipped).sum(),
            within_sigma,
            curve: (0..CURVE_SIGMAS.len())
                .map(|k| mean(&|c| c.curve.get(k).copied().unwrap_or(f64::NAN)))
                .collect(),
            nees: mean(&|c| c.nees),
            log_likelihood: mean(&|c| c.log_likelihood),
        })
    }
}
