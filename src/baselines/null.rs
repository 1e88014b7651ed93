//! The null models: what a method that learned nothing scores. `still` predicts no motion (the
//! trajectory stays at its start); `mean_velocity` predicts the training split's mean
//! navigation-frame velocity at every instant. They are run beside every learned model, on the
//! same test sequences, so a report can say where a metric cannot tell a model that learned the
//! walk from one that did not (in a small room, ATE of standing still is small).

use super::registry::{Baseline, BaselineError, Tracker};
use super::{sequence_result, track_tests};
use crate::data::{DatasetSplits, Sequence};
use crate::spec::{ModelKind, RunSpec};
use crate::store::NullModelResult;
use nalgebra::UnitQuaternion;

/// The mean horizontal ground-truth velocity over every sample of the training split (zero if
/// it has none).
fn mean_velocity(train: &[Sequence]) -> [f64; 2] {
    let (mut sum, mut count) = ([0.0, 0.0], 0usize);
    for sequence in train {
        for v in sequence.velocity_xy() {
            sum[0] += v[0];
            sum[1] += v[1];
            count += 1;
        }
    }
    if count == 0 {
        return [0.0, 0.0];
    }
    [sum[0] / count as f64, sum[1] / count as f64]
}

/// The trajectory of a null model on `sequence`: the start position, moved by `velocity`
/// (zero for `still`) from the first sample on.
fn track(sequence: &Sequence, velocity: [f64; 2]) -> Vec<[f64; 2]> {
    let start = [sequence.position[0].x, sequence.position[0].y];
    let t0 = sequence.times[0];
    sequence
        .times
        .iter()
        .map(|t| {
            let dt = t - t0;
            [start[0] + velocity[0] * dt, start[1] + velocity[1] * dt]
        })
        .collect()
}

/// The constant velocity `model` (a null model) predicts after seeing `splits`.
fn velocity_of_model(model: ModelKind, splits: &DatasetSplits) -> [f64; 2] {
    match model {
        ModelKind::MeanVelocity => mean_velocity(&splits.train),
        _ => [0.0, 0.0],
    }
}

/// Both null models on the run's test sequences, for the record of a learned run (they cost
/// milliseconds, and need nothing but the splits the run already holds; no trajectory is kept:
/// the report draws the runs' own).
pub fn beside(spec: &RunSpec, splits: &DatasetSplits) -> Vec<NullModelResult> {
    let metrics = spec.eval.metrics();
    ModelKind::NULL_MODELS
        .iter()
        .map(|&model| {
            let tracker = NullModel {
                velocity: velocity_of_model(model, splits),
            };
            let sequences = track_tests(spec, splits, &tracker, ground_truth_orientation)
                .expect("a null model tracks every sequence")
                .into_iter()
                .map(|t| {
                    sequence_result(&metrics, t.group, t.sequence, &t.positions, t.inference_s)
                })
                .collect();
            NullModelResult { model, sequences }
        })
        .collect()
}

/// A null model reads no orientation; the ground truth's stands in (every sequence has it).
fn ground_truth_orientation(sequence: &Sequence) -> Result<&[UnitQuaternion<f64>], BaselineError> {
    Ok(&sequence.orientation_truth)
}

/// Both null models (see `baselines::registry`): fitted to the training split's mean velocity
/// (`still`: zero).
pub const BASELINE: Baseline = Baseline {
    kinds: &ModelKind::NULL_MODELS,
    fit: |spec, splits| {
        Ok(Box::new(NullModel {
            velocity: velocity_of_model(spec.model.name, splits),
        }))
    },
};

/// A null model, fitted: the constant velocity it predicts.
struct NullModel {
    velocity: [f64; 2],
}

impl Tracker for NullModel {
    fn track(
        &self,
        _spec: &RunSpec,
        sequence: &Sequence,
        _orientation: &[UnitQuaternion<f64>],
    ) -> Result<Vec<[f64; 2]>, BaselineError> {
        Ok(track(sequence, self.velocity))
    }
}
