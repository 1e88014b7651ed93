//! Trajectory metrics, each under the convention it is named by (REFERENCE.md §5).
//!
//! The paper's ATE formula omits a square and public code bases disagree, so the convention is a
//! value recorded with every result row and printed in every report, never an implicit choice.

use super::trajectory::{cumulative_path_length, distance};
use serde::{Deserialize, Serialize};

// The conventions are configuration (a grid chooses one), so they live in the spec layer.
pub use crate::spec::metrics::{Metric, MetricConvention, MetricsSpec};

/// Metrics of one predicted trajectory against its ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SequenceMetrics {
    /// Absolute trajectory error (m).
    pub ate: f64,
    /// Time-normalised relative trajectory error over `rte_seconds` (m).
    pub t_rte: f64,
    /// Distance-normalised relative trajectory error over `drte_metres` of path (m).
    pub d_rte: f64,
    /// Position drift error: final position error / ground-truth path length (fraction, not %).
    pub pde: f64,
    /// Mean squared velocity error over all samples and both axes ((m/s)², torch `MSELoss` style).
    pub velocity_mse: f64,
    /// T-RTE window actually used, in frames (from the sequence's rate).
    pub rte_frames: usize,
    /// Ground-truth path length (m).
    pub path_length_m: f64,
    /// Sequence duration (s).
    pub duration_s: f64,
}

impl SequenceMetrics {
    /// The value of `metric`, in the unit its heading shows (PDE in %).
    pub fn value(&self, metric: Metric) -> f64 {
        match metric {
            Metric::Ate => self.ate,
            Metric::TRte => self.t_rte,
            Metric::DRte => self.d_rte,
            Metric::Pde => self.pde * 100.0,
            Metric::VelocityMse => self.velocity_mse,
        }
    }
}

/// Computes every metric of one sequence. `times` in seconds; positions and velocities 2-D.
///
/// Panics if the arrays disagree in length or hold fewer than 2 samples: callers validate
/// sequences long before evaluation, so a mismatch here is a programming error.
pub fn compute_metrics(
    spec: &MetricsSpec,
    times: &[f64],
    predicted_positions: &[[f64; 2]],
    true_positions: &[[f64; 2]],
    predicted_velocity: &[[f64; 2]],
    true_velocity: &[[f64; 2]],
) -> SequenceMetrics {
    let n = times.len();
    assert!(n >= 2, "a trajectory needs at least two samples");
    assert_eq!(predicted_positions.len(), n);
    assert_eq!(true_positions.len(), n);
    assert_eq!(predicted_velocity.len(), n);
    assert_eq!(true_velocity.len(), n);

    let duration_s = times[n - 1] - times[0];
    let rate_hz = (n - 1) as f64 / duration_s;
    let rte_frames = (spec.rte_seconds * rate_hz).round().max(1.0) as usize;
    let path = cumulative_path_length(true_positions);
    let path_length_m = path[n - 1];

    SequenceMetrics {
        ate: absolute_trajectory_error(spec.convention, predicted_positions, true_positions),
        t_rte: time_relative_error(
            spec.convention,
            predicted_positions,
            true_positions,
            rte_frames,
        ),
        d_rte: distance_relative_error(
            spec.convention,
            predicted_positions,
            true_positions,
            &path,
            spec.drte_metres,
        ),
        pde: distance(predicted_positions[n - 1], true_positions[n - 1]) / path_length_m.max(1e-9),
        velocity_mse: velocity_mse(predicted_velocity, true_velocity),
        rte_frames,
        path_length_m,
        duration_s,
    }
}

/// ATE: reduction of ‖p̂_t − p_t‖ over all t.
pub fn absolute_trajectory_error(
    convention: MetricConvention,
    predicted: &[[f64; 2]],
    truth: &[[f64; 2]],
) -> f64 {
    let sum: f64 = predicted
        .iter()
        .zip(truth)
        .map(|(a, b)| distance(*a, *b).powi(2))
        .sum();
    convention.reduce(sum / predicted.len() as f64)
}

/// Squared norm of the relative displacement error between frames `i` and `j`.
fn relative_error_sq(predicted: &[[f64; 2]], truth: &[[f64; 2]], i: usize, j: usize) -> f64 {
    let dx = (predicted[j][0] - predicted[i][0]) - (truth[j][0] - truth[i][0]);
    let dy = (predicted[j][1] - predicted[i][1]) - (truth[j][1] - truth[i][1]);
    dx * dx + dy * dy
}

/// T-RTE over a window of `delta` frames. A sequence not longer than the window contributes its
/// end-to-end drift scaled by `delta / n` (RoNIN's rule for sequences shorter than a minute).
pub fn time_relative_error(
    convention: MetricConvention,
    predicted: &[[f64; 2]],
    truth: &[[f64; 2]],
    delta: usize,
) -> f64 {
    let n = predicted.len();
    if n <= delta {
        let end_to_end = convention.reduce(relative_error_sq(predicted, truth, 0, n - 1));
        return end_to_end * delta as f64 / n as f64;
    }
    let count = n - delta;
    let sum: f64 = (0..count)
        .map(|t| relative_error_sq(predicted, truth, t, t + delta))
        .sum();
    convention.reduce(sum / count as f64)
}

/// D-RTE: for each start t, the window ends at the first frame where the ground-truth path length
/// from t reaches `metres`; starts with no such frame are left out. Returns 0 for a trajectory that
/// never covers `metres` (a stationary sequence has no distance-normalised error).
pub fn distance_relative_error(
    convention: MetricConvention,
    predicted: &[[f64; 2]],
    truth: &[[f64; 2]],
    cumulative_path: &[f64],
    metres: f64,
) -> f64 {
    let n = predicted.len();
    let mut end = 0usize;
    let mut sum = 0.0;
    let mut count = 0usize;
    for start in 0..n {
        end = end.max(start + 1);
        // Path length is non-decreasing, so the end index only moves forward: O(n) overall.
        while end < n && cumulative_path[end] - cumulative_path[start] < metres {
            end += 1;
        }
        if end >= n {
            break;
        }
        sum += relative_error_sq(predicted, truth, start, end);
        count += 1;
    }
    if count == 0 {
        0.0
    } else {
        convention.reduce(sum / count as f64)
    }
}

/// Mean squared error over all samples and both axes.
pub fn velocity_mse(predicted: &[[f64; 2]], truth: &[[f64; 2]]) -> f64 {
    let sum: f64 = predicted
        .iter()
        .zip(truth)
        .map(|(a, b)| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2))
        .sum();
    sum / (2 * predicted.len()) as f64
}
