//! SINS: strap-down inertial navigation. The specific force is rotated into the navigation frame,
//! gravity removed, and the result integrated twice from the ground-truth initial position and
//! velocity. With real sensor errors it drifts without bound (position error grows roughly with
//! the cube of time under a constant bias), which is what the paper's Table 2 shows.

use super::registry::{Baseline, BaselineError, Tracker};
use crate::data::Sequence;
use crate::spec::{ModelKind, RunSpec};
use crate::spec::{SinsAttitude, SinsSpec};
use nalgebra::{UnitQuaternion, Vector3};

/// Integrates one sequence; returns the 3-D position per sample.
///
/// `orientation` is the selected orientation per sample; with [`SinsAttitude::Gyro`] only its
/// first sample is used and the rest is propagated from the gyro (body rates, midpoint rule).
/// `start_velocity` is the ground-truth velocity over the first sample interval. Semi-implicit
/// Euler (velocity first, then position): with exact inputs it reproduces positions whose
/// accelerations are central second differences, as the synthetic source's are.
pub fn integrate(
    spec: &SinsSpec,
    times: &[f64],
    gyro: &[Vector3<f64>],
    acc: &[Vector3<f64>],
    orientation: &[UnitQuaternion<f64>],
    start_position: Vector3<f64>,
    start_velocity: Vector3<f64>,
) -> Vec<Vector3<f64>> {
    let gravity = Vector3::new(0.0, 0.0, spec.gravity);
    let mut attitude = orientation[0];
    let (mut p, mut v) = (start_position, start_velocity);
    let mut positions = Vec::with_capacity(times.len());
    positions.push(p);
    for i in 0..times.len().saturating_sub(1) {
        let dt = times[i + 1] - times[i];
        if i > 0 {
            let a = attitude * acc[i] - gravity;
            v += a * dt;
        }
        p += v * dt;
        positions.push(p);
        attitude = match spec.attitude {
            SinsAttitude::Selected => orientation[i + 1],
            SinsAttitude::Gyro => {
                attitude * UnitQuaternion::from_scaled_axis(0.5 * (gyro[i] + gyro[i + 1]) * dt)
            }
        };
    }
    positions
}

/// SINS (see `baselines::registry`): nothing to fit.
pub const BASELINE: Baseline = Baseline {
    kinds: &[ModelKind::Sins],
    fit: |_, _| Ok(Box::new(Sins)),
};

struct Sins;

impl Tracker for Sins {
    fn track(
        &self,
        spec: &RunSpec,
        sequence: &Sequence,
        orientation: &[UnitQuaternion<f64>],
    ) -> Result<Vec<[f64; 2]>, BaselineError> {
        let dt = sequence.times[1] - sequence.times[0];
        let start_velocity = (sequence.position[1] - sequence.position[0]) / dt;
        Ok(integrate(
            &spec.baseline.sins,
            &sequence.times,
            &sequence.gyro,
            &sequence.acc,
            orientation,
            sequence.position[0],
            start_velocity,
        )
        .iter()
        .map(|p| [p.x, p.y])
        .collect())
    }
}
