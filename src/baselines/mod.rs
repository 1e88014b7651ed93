//! The non-learned baselines of the paper's Table 2 (SINS, PDR and RIDI) and the null models
//! (`still`, `mean_velocity`). A grid names them as `model.name: sins | pdr | ridi | still |
//! mean_velocity`; they run on the same test sequences as the networks and give
//! the same per-sequence metrics, so their rows sit in the same tables and figures.

pub mod null;
pub mod pdr;
pub mod registry;
pub mod ridi;
pub mod sins;

pub use registry::BaselineError;

use crate::data::windows::select_orientation;
use crate::data::{DatasetSplits, Sequence, TestGroup};
use crate::eval::{MetricsSpec, compute_metrics};
use crate::spec::RunSpec;
use crate::store::{SequenceResult, SequenceTrajectory};
use nalgebra::{UnitQuaternion, Vector3};
use std::time::Instant;

/// The body axis whose navigation-frame direction is the most horizontal on average: the axis
/// that points where the device "faces" (x for a phone held in front, z for one upright in a
/// pocket or on the chest). Its horizontal direction is the device heading.
pub fn flattest_axis(orientation: &[UnitQuaternion<f64>]) -> Vector3<f64> {
    let flatness = |axis: &Vector3<f64>| {
        orientation
            .iter()
            .map(|q| (q * axis).xy().norm())
            .sum::<f64>()
    };
    // On a tie (a phone lying flat has x and y equally horizontal) the earlier axis wins: x,
    // the axis a device estimate's heading conventionally refers to.
    let mut best = Vector3::x();
    for axis in [Vector3::y(), Vector3::z()] {
        if flatness(&axis) > flatness(&best) + 1e-9 * orientation.len() as f64 {
            best = axis;
        }
    }
    best
}

/// The heading (rad, from +x towards +y) of body `axis` under orientation `q`.
pub fn heading_of(q: &UnitQuaternion<f64>, axis: &Vector3<f64>) -> f64 {
    let d = (q * axis).xy();
    d.y.atan2(d.x)
}

/// Forward differences of positions (the last repeated): the velocity whose forward-Euler
/// integration gives those positions back, so the velocity metric and the trajectory agree.
pub fn velocity_of(times: &[f64], positions: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let n = times.len();
    let mut velocity: Vec<[f64; 2]> = (0..n.saturating_sub(1))
        .map(|i| {
            let dt = times[i + 1] - times[i];
            [
                (positions[i + 1][0] - positions[i][0]) / dt,
                (positions[i + 1][1] - positions[i][1]) / dt,
            ]
        })
        .collect();
    let last = velocity.last().copied().unwrap_or([0.0, 0.0]);
    velocity.push(last);
    velocity
}

/// What a baseline run produced: per test sequence results and trajectories, and how long
/// fitting took (RIDI).
pub struct BaselineOutcome {
    pub sequences: Vec<SequenceResult>,
    pub trajectories: Vec<SequenceTrajectory>,
    pub fit_seconds: f64,
}

/// Runs `baseline` (the one `spec.model.name` names, see [`registry::baseline`]) on `splits`:
/// fits it on the training split, then tracks every test sequence.
pub fn run(
    baseline: &registry::Baseline,
    spec: &RunSpec,
    splits: &DatasetSplits,
) -> Result<BaselineOutcome, registry::BaselineError> {
    let p = &spec.preprocess;
    let metrics = spec.eval.metrics();
    let started = Instant::now();
    let tracker = (baseline.fit)(spec, splits)?;
    let fit_seconds = started.elapsed().as_secs_f64();
    let orientation = |sequence| {
        select_orientation(sequence, p.orientation_test, p.device_max_error_deg)
            .map_err(BaselineError::from)
    };
    let (sequences, trajectories) = track_tests(spec, splits, tracker.as_ref(), orientation)?
        .into_iter()
        .map(|t| result(&metrics, t.group, t.sequence, &t.positions, t.inference_s))
        .unzip();
    Ok(BaselineOutcome {
        sequences,
        trajectories,
        fit_seconds,
    })
}

/// One test sequence tracked by a baseline.
struct Tracked<'s> {
    group: TestGroup,
    sequence: &'s Sequence,
    positions: Vec<[f64; 2]>,
    /// Tracking time (s).
    inference_s: f64,
}

/// Every test sequence of `splits` tracked by `tracker`, each in the orientation `orientation`
/// selects for it, and timed.
fn track_tests<'s>(
    spec: &RunSpec,
    splits: &'s DatasetSplits,
    tracker: &dyn registry::Tracker,
    orientation: impl Fn(&'s Sequence) -> Result<&'s [UnitQuaternion<f64>], BaselineError>,
) -> Result<Vec<Tracked<'s>>, BaselineError> {
    splits
        .test
        .iter()
        .map(|(group, sequence)| {
            let orientation = orientation(sequence)?;
            let begun = Instant::now();
            let positions = tracker.track(spec, sequence, orientation)?;
            Ok(Tracked {
                group: *group,
                sequence,
                positions,
                inference_s: begun.elapsed().as_secs_f64(),
            })
        })
        .collect()
}

/// A tracked sequence's metrics, and its thinned trajectory for the report's figures.
fn result(
    metrics: &MetricsSpec,
    group: TestGroup,
    sequence: &Sequence,
    positions: &[[f64; 2]],
    inference_s: f64,
) -> (SequenceResult, SequenceTrajectory) {
    let truth = sequence.positions_xy();
    let trajectory =
        SequenceTrajectory::thinned(&sequence.name, group, &sequence.times, positions, &truth);
    (
        sequence_result(metrics, group, sequence, positions, inference_s),
        trajectory,
    )
}

/// A tracked sequence's metrics. The velocity the metric compares is the positions' own
/// forward difference, so the velocity and the trajectory agree.
fn sequence_result(
    metrics: &MetricsSpec,
    group: TestGroup,
    sequence: &Sequence,
    positions: &[[f64; 2]],
    inference_s: f64,
) -> SequenceResult {
    SequenceResult {
        sequence: sequence.name.clone(),
        subject: sequence.subject.clone(),
        attachment: sequence.attachment.clone(),
        group,
        metrics: compute_metrics(
            metrics,
            &sequence.times,
            positions,
            &sequence.positions_xy(),
            &velocity_of(&sequence.times, positions),
            &sequence.velocity_xy(),
        ),
        inference_s,
        calibration: None,
    }
}
