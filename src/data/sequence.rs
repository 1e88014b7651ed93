//! One recording: timestamps, body-frame IMU, orientations and ground-truth positions.

use nalgebra::{UnitQuaternion, Vector3};

/// A recording as every source delivers it, before any preprocessing.
///
/// Frames: IMU vectors are in the device (body) frame; orientations rotate body → navigation
/// frame (Z up); positions are in the navigation frame, metres.
#[derive(Debug, Clone)]
pub struct Sequence {
    /// Unique within its dataset, e.g. `s03_w2`.
    pub name: String,
    /// Who carried the device; the unit of the seen/unseen split.
    pub subject: String,
    /// How the device was carried (`handheld`, `pocket`, `bag`, `body`).
    pub attachment: String,
    /// Seconds, strictly increasing.
    pub times: Vec<f64>,
    /// Angular rate, rad/s, body frame.
    pub gyro: Vec<Vector3<f64>>,
    /// Specific force including gravity, m/s², body frame.
    pub acc: Vec<Vector3<f64>>,
    /// Ground-truth orientation (motion capture or simulation).
    pub orientation_truth: Vec<UnitQuaternion<f64>>,
    /// The device's own orientation estimate (drifts in heading, like a game rotation vector),
    /// aligned to the ground truth at the first sample; `None` where the format has none.
    pub orientation_device: Option<Vec<UnitQuaternion<f64>>>,
    /// Ground-truth position, metres.
    pub position: Vec<Vector3<f64>>,
}

impl Sequence {
    pub fn len(&self) -> usize {
        self.times.len()
    }

    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Mean sample rate from the timestamps (never assumed).
    pub fn rate_hz(&self) -> f64 {
        let n = self.len();
        (n - 1) as f64 / (self.times[n - 1] - self.times[0])
    }

    pub fn duration_s(&self) -> f64 {
        self.times[self.len() - 1] - self.times[0]
    }

    /// Horizontal ground-truth positions.
    pub fn positions_xy(&self) -> Vec<[f64; 2]> {
        self.position.iter().map(|p| [p.x, p.y]).collect()
    }

    /// Horizontal ground-truth velocity per sample from positions: central differences inside,
    /// one-sided at the ends, each on the samples' own time steps.
    pub fn velocity_xy(&self) -> Vec<[f64; 2]> {
        let n = self.len();
        (0..n)
            .map(|i| {
                let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
                let dt = self.times[b] - self.times[a];
                let d = self.position[b] - self.position[a];
                [d.x / dt, d.y / dt]
            })
            .collect()
    }
}

/// A device orientation estimate rotated about the vertical so that it agrees with the ground
/// truth at the first sample: game rotation vectors start their heading at an arbitrary zero
/// (RoNIN aligns them the same way).
pub fn align_to_truth(
    truth_at_start: UnitQuaternion<f64>,
    device: Vec<UnitQuaternion<f64>>,
) -> Vec<UnitQuaternion<f64>> {
    let Some(first) = device.first() else {
        return device;
    };
    let align = truth_at_start * first.inverse();
    device.into_iter().map(|q| align * q).collect()
}
