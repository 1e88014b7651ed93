//! Evaluation: velocities → trajectories → the metrics of REFERENCE.md §5.
//!
//! Everything here is a pure function of arrays and the sequence's own timestamps; no sample rate
//! is assumed anywhere (RoNIN hard-codes 200 Hz, which is wrong for 100 Hz datasets and for TUM-VI).

pub mod metrics;
pub mod trajectory;
pub mod uncertainty;

pub use metrics::{Metric, MetricConvention, MetricsSpec, SequenceMetrics, compute_metrics};
pub use trajectory::integrate_velocity;
pub use uncertainty::Calibration;
