//! Preprocessing into model inputs: rotation into the navigation frame, velocity targets, sliding
//! windows with random shift and heading augmentation, and stitching window predictions back into
//! one velocity per sample.

use super::{Sequence, TestGroup};
use crate::spec::{FrameRotation, OrientationSource, PreprocessSpec};
use nalgebra::{UnitQuaternion, Vector3};
use rand::RngExt;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;

/// Input channels per sample: gyro xyz then acc xyz, navigation frame.
pub const CHANNELS: usize = 6;

/// What a model predicts for a window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetKind {
    /// One velocity for the whole window: its mean ground-truth velocity (R-ResNet).
    Window,
    /// One velocity per sample (R-TCN, CTIN, R-LSTM).
    PerSample,
}

/// A sequence ready for windowing: navigation-frame features and ground-truth velocity.
#[derive(Debug, Clone)]
pub struct PreparedSequence {
    pub name: String,
    pub subject: String,
    pub attachment: String,
    pub group: Option<TestGroup>,
    pub times: Vec<f64>,
    /// `per_sample`: gyro ‖ acc rotated by each sample's own orientation.
    /// `window_start`: body-frame gyro ‖ acc, rotated per window when batching.
    pub features: Vec<[f32; CHANNELS]>,
    /// The selected orientation per sample (`window_start` only; empty otherwise).
    pub orientation: Vec<UnitQuaternion<f32>>,
    pub rotation: FrameRotation,
    pub velocity: Vec<[f64; 2]>,
    pub positions: Vec<[f64; 2]>,
}

impl PreparedSequence {
    /// Navigation-frame sample `start + t` of the window starting at `start`.
    pub fn window_sample(&self, start: usize, t: usize) -> [f32; CHANNELS] {
        let f = self.features[start + t];
        match self.rotation {
            FrameRotation::PerSample => f,
            FrameRotation::WindowStart => {
                let r = &self.orientation[start];
                let g = r * Vector3::new(f[0], f[1], f[2]);
                let a = r * Vector3::new(f[3], f[4], f[5]);
                [g.x, g.y, g.z, a.x, a.y, a.z]
            }
        }
    }

    pub fn len(&self) -> usize {
        self.times.len()
    }

    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }
}

/// A run that asks for the device's orientation estimate of a sequence that has none.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "sequence {sequence} has no device orientation estimate; set preprocess.orientation_train and \
     preprocess.orientation_test to ground_truth"
)]
pub struct NoDeviceOrientation {
    pub sequence: String,
}

/// The orientation per sample that `source` selects (the Rotation Matrix Selector). Fails if the
/// device orientation is asked for and the sequence has none.
pub fn select_orientation(
    sequence: &Sequence,
    source: OrientationSource,
    device_max_error_deg: f64,
) -> Result<&[UnitQuaternion<f64>], NoDeviceOrientation> {
    let missing_device = || NoDeviceOrientation {
        sequence: sequence.name.clone(),
    };
    Ok(match source {
        OrientationSource::GroundTruth => &sequence.orientation_truth,
        OrientationSource::Device => sequence
            .orientation_device
            .as_ref()
            .ok_or_else(missing_device)?,
        OrientationSource::DeviceIfAccurate => match &sequence.orientation_device {
            Some(device) if final_heading_error_deg(sequence, device) < device_max_error_deg => {
                device
            }
            _ => &sequence.orientation_truth,
        },
    })
}

/// Rotates IMU samples into the navigation frame with the chosen orientation source.
pub fn prepare(
    sequence: &Sequence,
    orientation: OrientationSource,
    device_max_error_deg: f64,
    rotation: FrameRotation,
    group: Option<TestGroup>,
) -> Result<PreparedSequence, NoDeviceOrientation> {
    let orientations = select_orientation(sequence, orientation, device_max_error_deg)?;
    let pack = |g: Vector3<f64>, a: Vector3<f64>| {
        [
            g.x as f32, g.y as f32, g.z as f32, a.x as f32, a.y as f32, a.z as f32,
        ]
    };
    let (features, window_orientation) = match rotation {
        FrameRotation::PerSample => {
            let rotated = (0..sequence.len())
                .map(|i| {
                    pack(
                        orientations[i] * sequence.gyro[i],
                        orientations[i] * sequence.acc[i],
                    )
                })
                .collect();
            (rotated, Vec::new())
        }
        FrameRotation::WindowStart => {
            let body = (0..sequence.len())
                .map(|i| pack(sequence.gyro[i], sequence.acc[i]))
                .collect();
            (body, orientations.iter().map(|q| q.cast::<f32>()).collect())
        }
    };
    Ok(PreparedSequence {
        name: sequence.name.clone(),
        subject: sequence.subject.clone(),
        attachment: sequence.attachment.clone(),
        group,
        times: sequence.times.clone(),
        features,
        orientation: window_orientation,
        rotation,
        velocity: sequence.velocity_xy(),
        positions: sequence.positions_xy(),
    })
}

/// Angle between the device's and the true orientation at the last sample, in degrees (both
/// are aligned at the first sample, so this is the accumulated drift).
pub fn final_heading_error_deg(sequence: &Sequence, device: &[UnitQuaternion<f64>]) -> f64 {
    let last = sequence.len() - 1;
    device[last]
        .angle_to(&sequence.orientation_truth[last])
        .to_degrees()
}

/// Where a window starts: which sequence and which sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WindowRef {
    pub sequence: usize,
    pub start: usize,
}

/// All window starts of a split at a fixed stride (no shift): validation and the base of training.
pub fn strided_windows(
    sequences: &[PreparedSequence],
    window: usize,
    step: usize,
) -> Vec<WindowRef> {
    let mut out = Vec::new();
    for (s, sequence) in sequences.iter().enumerate() {
        if sequence.len() < window {
            continue;
        }
        out.extend(
            (0..=sequence.len() - window)
                .step_by(step)
                .map(|start| WindowRef { sequence: s, start }),
        );
    }
    out
}

/// One epoch's training windows: strided starts, each shifted by a uniform offset in
/// [-step/2, step/2) when `random_shift` (clamped to the sequence), in shuffled order, optionally
/// capped to a random subset.
pub fn epoch_windows(
    sequences: &[PreparedSequence],
    spec: &PreprocessSpec,
    cap: Option<usize>,
    rng: &mut StdRng,
) -> Vec<WindowRef> {
    let mut windows = strided_windows(sequences, spec.window, spec.train_step);
    if spec.random_shift && spec.train_step > 1 {
        let half = (spec.train_step / 2) as i64;
        for w in &mut windows {
            let last = (sequences[w.sequence].len() - spec.window) as i64;
            let shifted = w.start as i64 + rng.random_range(-half..half.max(1));
            w.start = shifted.clamp(0, last) as usize;
        }
    }
    windows.shuffle(rng);
    if let Some(cap) = cap {
        windows.truncate(cap);
    }
    windows
}

/// A batch in the layout models take: inputs `[B, CHANNELS, W]` and targets `[B, 2]`
/// (window targets) or `[B, 2, W]` (per-sample targets), row-major.
#[derive(Debug, Clone)]
pub struct Batch {
    pub size: usize,
    pub window: usize,
    pub inputs: Vec<f32>,
    pub targets: Vec<f32>,
}

/// Training-time perturbation of one window.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Augmentation {
    /// Rotation about the vertical axis (rad), of features and targets alike.
    pub yaw: f32,
    /// Added to every navigation-frame gyro (rad/s) and acc (m/s²) sample of the window.
    pub gyro_bias: [f32; 3],
    pub acc_bias: [f32; 3],
}

impl Augmentation {
    /// Draws the augmentation a spec asks for: a uniform heading when `random_yaw`, biases
    /// uniform in ±`bias_gyro` / ±`bias_acc` per axis.
    pub fn draw(spec: &PreprocessSpec, rng: &mut StdRng) -> Augmentation {
        let mut uniform = |half: f64| {
            if half > 0.0 {
                rng.random_range(-half..half) as f32
            } else {
                0.0
            }
        };
        let gyro_bias = [
            uniform(spec.bias_gyro),
            uniform(spec.bias_gyro),
            uniform(spec.bias_gyro),
        ];
        let acc_bias = [
            uniform(spec.bias_acc),
            uniform(spec.bias_acc),
            uniform(spec.bias_acc),
        ];
        let yaw = if spec.random_yaw {
            rng.random_range(0.0..std::f32::consts::TAU)
        } else {
            0.0
        };
        Augmentation {
            yaw,
            gyro_bias,
            acc_bias,
        }
    }
}

/// Builds a batch. `augment[i]`, when given, perturbs window i: biases added to the
/// navigation-frame samples, then a rotation about the vertical axis of features and targets
/// alike (gyro and acc xy, velocity xy), the heading augmentation of RoNIN and CTIN.
pub fn make_batch(
    sequences: &[PreparedSequence],
    windows: &[WindowRef],
    window: usize,
    target: TargetKind,
    augment: Option<&[Augmentation]>,
) -> Batch {
    let b = windows.len();
    let mut inputs = vec![0f32; b * CHANNELS * window];
    let target_len = match target {
        TargetKind::Window => 2,
        TargetKind::PerSample => 2 * window,
    };
    let mut targets = vec![0f32; b * target_len];
    for (i, w) in windows.iter().enumerate() {
        let sequence = &sequences[w.sequence];
        let aug = augment.map(|a| a[i]).unwrap_or_default();
        let (sin, cos) = aug.yaw.sin_cos();
        let rotate = |x: f32, y: f32| (cos * x - sin * y, sin * x + cos * y);
        let bias = [
            aug.gyro_bias[0],
            aug.gyro_bias[1],
            aug.gyro_bias[2],
            aug.acc_bias[0],
            aug.acc_bias[1],
            aug.acc_bias[2],
        ];
        let base = i * CHANNELS * window;
        for t in 0..window {
            let mut f = sequence.window_sample(w.start, t);
            for (value, b) in f.iter_mut().zip(bias) {
                *value += b;
            }
            let (gx, gy) = rotate(f[0], f[1]);
            let (ax, ay) = rotate(f[3], f[4]);
            for (c, value) in [gx, gy, f[2], ax, ay, f[5]].into_iter().enumerate() {
                inputs[base + c * window + t] = value;
            }
        }
        match target {
            TargetKind::Window => {
                let mean = mean_velocity(sequence, w.start, window);
                let (vx, vy) = rotate(mean[0] as f32, mean[1] as f32);
                targets[i * 2] = vx;
                targets[i * 2 + 1] = vy;
            }
            TargetKind::PerSample => {
                for t in 0..window {
                    let v = sequence.velocity[w.start + t];
                    let (vx, vy) = rotate(v[0] as f32, v[1] as f32);
                    targets[i * target_len + t] = vx;
                    targets[i * target_len + window + t] = vy;
                }
            }
        }
    }
    Batch {
        size: b,
        window,
        inputs,
        targets,
    }
}

/// Mean ground-truth velocity over a window: its displacement over its duration.
pub fn mean_velocity(sequence: &PreparedSequence, start: usize, window: usize) -> [f64; 2] {
    let end = start + window - 1;
    let dt = sequence.times[end] - sequence.times[start];
    let (a, b) = (sequence.positions[start], sequence.positions[end]);
    [(b[0] - a[0]) / dt, (b[1] - a[1]) / dt]
}

/// Evaluation window starts: every `step` samples, plus one window flush with the end so every
/// sample is covered.
pub fn evaluation_starts(len: usize, window: usize, step: usize) -> Vec<usize> {
    if len < window {
        return Vec::new();
    }
    let mut starts: Vec<usize> = (0..=len - window).step_by(step).collect();
    if *starts.last().expect("len ≥ window") != len - window {
        starts.push(len - window);
    }
    starts
}

/// Per-sample velocity from one prediction per window: each prediction belongs to its window's
/// centre time; samples between centres are linearly interpolated, samples before the first
/// (after the last) centre take the first (last) prediction.
pub fn stitch_window_predictions(
    times: &[f64],
    starts: &[usize],
    window: usize,
    predictions: &[[f64; 2]],
) -> Vec<[f64; 2]> {
    assert_eq!(starts.len(), predictions.len());
    let centres: Vec<f64> = starts
        .iter()
        .map(|&s| 0.5 * (times[s] + times[s + window - 1]))
        .collect();
    let mut out = Vec::with_capacity(times.len());
    let mut k = 0;
    for &t in times {
        while k + 1 < centres.len() && centres[k + 1] <= t {
            k += 1;
        }
        let v = if t <= centres[0] {
            predictions[0]
        } else if k + 1 >= centres.len() {
            predictions[centres.len() - 1]
        } else {
            let f = (t - centres[k]) / (centres[k + 1] - centres[k]);
            let (a, b) = (predictions[k], predictions[k + 1]);
            [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
        };
        out.push(v);
    }
    out
}

/// Per-sample velocity from per-sample window predictions (`predictions[w]` holds `window`
/// velocities): each sample averages every window that covers it.
pub fn stitch_sample_predictions(
    len: usize,
    starts: &[usize],
    window: usize,
    predictions: &[Vec<[f64; 2]>],
) -> Vec<[f64; 2]> {
    let mut sum = vec![[0.0f64; 2]; len];
    let mut count = vec![0u32; len];
    for (&start, prediction) in starts.iter().zip(predictions) {
        for t in 0..window {
            sum[start + t][0] += prediction[t][0];
            sum[start + t][1] += prediction[t][1];
            count[start + t] += 1;
        }
    }
    sum.iter()
        .zip(&count)
        .map(|(s, &c)| [s[0] / c as f64, s[1] / c as f64])
        .collect()
}
