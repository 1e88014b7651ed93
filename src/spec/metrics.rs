//! The metrics' conventions and knobs, as a grid chooses them (`eval.*`); `eval` computes them.

use serde::{Deserialize, Serialize};

/// How a set of 2-D position errors is reduced to one number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Hash, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum MetricConvention {
    /// sqrt(mean_t ‖e_t‖²): Sturm et al. 2012, TLIO "rmse", RNIN-VIO.
    Rmse,
    /// sqrt(mean over all 2N coordinates of e²) = rmse / √2: Sachini/ronin `source/metric.py`.
    Ronin,
}

impl MetricConvention {
    pub fn name(self) -> &'static str {
        match self {
            MetricConvention::Rmse => "rmse",
            MetricConvention::Ronin => "ronin",
        }
    }

    /// Reduces a mean of squared error norms to the convention's figure.
    pub fn reduce(self, mean_squared_norm: f64) -> f64 {
        match self {
            MetricConvention::Rmse => mean_squared_norm.sqrt(),
            // Averaging over 2 coordinates instead of over error vectors halves the mean.
            MetricConvention::Ronin => (mean_squared_norm / 2.0).sqrt(),
        }
    }
}

/// The knobs of the metrics, recorded with every result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MetricsSpec {
    pub convention: MetricConvention,
    /// T-RTE window in seconds (the paper: 60 s), converted to frames with the sequence's own rate.
    pub rte_seconds: f64,
    /// D-RTE window in metres of ground-truth path (the paper: 1 m).
    pub drte_metres: f64,
}

impl Default for MetricsSpec {
    fn default() -> Self {
        MetricsSpec {
            convention: MetricConvention::Rmse,
            rte_seconds: 60.0,
            drte_metres: 1.0,
        }
    }
}
