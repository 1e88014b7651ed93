//! The metrics: the one table of what the reports show ([`Metric`] and its [`MetricFacts`]),
//! and their conventions and knobs as a grid chooses them (`eval.*`); `eval` computes them.

use serde::{Deserialize, Serialize};

/// A metric of the tables, figures and claims; its serde spelling is its results-table column.
/// How a sequence's value is reduced is `eval.convention` ([`MetricConvention`]), and how it is
/// shown its heading's unit (`SequenceMetrics::value` gives PDE in %).
/// Every metric is an error: lower is better, in every table, bold mark and claim.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    Ate,
    TRte,
    DRte,
    Pde,
    VelocityMse,
}

/// What the reports need to know of a metric, written once per metric in [`Metric::facts`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MetricFacts {
    /// The results table's column (serde's spelling; a test holds the two equal).
    pub column: &'static str,
    /// The tables' heading, with the unit the values are shown in.
    pub heading: &'static str,
}

impl Metric {
    /// Every metric, in the order of the tables' columns.
    pub const ALL: [Metric; 5] = [
        Metric::Ate,
        Metric::TRte,
        Metric::DRte,
        Metric::Pde,
        Metric::VelocityMse,
    ];

    /// The trajectory errors (ATE, T-RTE, D-RTE): the first entries of [`Metric::ALL`].
    pub const TRAJECTORY_ERRORS: usize = 3;

    /// The one table of the metrics' facts.
    pub const fn facts(self) -> MetricFacts {
        // What each value of a test sequence is: `eval::metrics::SequenceMetrics`.
        let (column, heading) = match self {
            Metric::Ate => ("ate", "ATE (m)"),
            Metric::TRte => ("t_rte", "T-RTE (m)"),
            Metric::DRte => ("d_rte", "D-RTE (m)"),
            Metric::Pde => ("pde", "PDE (%)"),
            Metric::VelocityMse => ("velocity_mse", "vel. MSE"),
        };
        MetricFacts { column, heading }
    }

    /// The results table's column.
    pub fn column(self) -> &'static str {
        self.facts().column
    }

    /// The tables' heading.
    pub fn heading(self) -> &'static str {
        self.facts().heading
    }

    /// The metric's position in [`Metric::ALL`] (the tables' column order).
    pub fn index(self) -> usize {
        self as usize
    }
}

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
