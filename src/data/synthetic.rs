//! Synthetic pedestrian IMU source: the embedded default, so every grid runs with no data.
//!
//! Each subject has a gait (step frequency, step length, bounce, sway) and a device attachment
//! with its own motion relative to the body. A walk is a sequence of straight stretches, turns and
//! stops; the IMU is derived from the kinematics (specific force = body-frame rotation of
//! acceleration plus gravity, gyro = body angular rate) and corrupted with a random-walk bias,
//! white noise and a per-axis scale, as in the paper's IMU model. The device's own orientation
//! estimate drifts in heading like a game rotation vector. Everything is a pure function of the
//! seed.

use super::Sequence;
use crate::spec::DatasetSpec;
use nalgebra::{UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::f64::consts::{PI, TAU};

/// Gravity magnitude used by the simulation (m/s²), Z up.
pub const GRAVITY: f64 = 9.81;

/// How a device is carried; each moves differently relative to the walker's body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Attachment {
    Handheld,
    Pocket,
    Bag,
    Body,
}

impl Attachment {
    pub const ALL: [Attachment; 4] = [
        Attachment::Handheld,
        Attachment::Pocket,
        Attachment::Bag,
        Attachment::Body,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Attachment::Handheld => "handheld",
            Attachment::Pocket => "pocket",
            Attachment::Bag => "bag",
            Attachment::Body => "body",
        }
    }
}

/// One simulated person and their device.
#[derive(Debug, Clone)]
pub struct Subject {
    pub name: String,
    pub attachment: Attachment,
    /// Steps per second at the nominal speed.
    pub step_hz: f64,
    /// Metres per step at the nominal speed.
    pub step_length_m: f64,
    /// Vertical bounce amplitude per step (m).
    pub bounce_m: f64,
    /// Lateral sway amplitude per stride (m).
    pub sway_m: f64,
    /// Heading offset of the device relative to the walking direction (rad).
    pub device_yaw_offset: f64,
    pub sensor: SensorModel,
    /// Heading drift of the device orientation estimate (rad/s).
    pub yaw_drift_rate: f64,
}

/// The IMU error model: scale ∘ truth + bias (random walk from a random start) + white noise.
#[derive(Debug, Clone)]
pub struct SensorModel {
    /// White-noise standard deviation per sample: m/s², rad/s.
    pub acc_noise: f64,
    pub gyro_noise: f64,
    /// Bias random-walk intensity: m/s² per √s, rad/s per √s.
    pub acc_bias_walk: f64,
    pub gyro_bias_walk: f64,
    /// Initial bias drawn uniformly in ±range per axis.
    pub acc_bias_range: f64,
    pub gyro_bias_range: f64,
    /// Per-axis scale factor of the accelerometer.
    pub acc_scale: Vector3<f64>,
}

impl SensorModel {
    /// A perfect sensor: the IMU equals the kinematics (for consistency tests).
    pub fn ideal() -> Self {
        SensorModel {
            acc_noise: 0.0,
            gyro_noise: 0.0,
            acc_bias_walk: 0.0,
            gyro_bias_walk: 0.0,
            acc_bias_range: 0.0,
            gyro_bias_range: 0.0,
            acc_scale: Vector3::new(1.0, 1.0, 1.0),
        }
    }
}

impl Subject {
    pub fn nominal_speed(&self) -> f64 {
        self.step_hz * self.step_length_m
    }
}

/// Subjects of a dataset; attachments cycle so that seen and unseen subjects differ in device.
pub fn subjects(spec: &DatasetSpec) -> Vec<Subject> {
    (0..spec.subjects)
        .map(|i| {
            let mut rng = StdRng::seed_from_u64(mix(spec.seed, 0x5ab1ec7, i as u64));
            let attachment = Attachment::ALL[i % Attachment::ALL.len()];
            let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            Subject {
                name: format!("s{i:02}"),
                attachment,
                step_hz: rng.random_range(1.6..2.1),
                step_length_m: rng.random_range(0.5..0.75),
                bounce_m: rng.random_range(0.02..0.05),
                sway_m: rng.random_range(0.01..0.04),
                device_yaw_offset: match attachment {
                    Attachment::Handheld | Attachment::Body => rng.random_range(-0.1..0.1),
                    Attachment::Pocket => sign * PI / 2.0,
                    Attachment::Bag => rng.random_range(-PI..PI),
                },
                sensor: SensorModel {
                    acc_noise: rng.random_range(0.03..0.12),
                    gyro_noise: rng.random_range(0.003..0.015),
                    acc_bias_walk: rng.random_range(0.0005..0.003),
                    gyro_bias_walk: rng.random_range(0.00005..0.0003),
                    acc_bias_range: 0.1,
                    gyro_bias_range: 0.01,
                    acc_scale: Vector3::from_fn(|_, _| 1.0 + rng.random_range(-0.02..0.02)),
                },
                yaw_drift_rate: sign * rng.random_range(1.0..6.0_f64).to_radians() / 60.0,
            }
        })
        .collect()
}

/// Every sequence of the dataset, in subject-major order.
pub fn generate(spec: &DatasetSpec) -> Vec<Sequence> {
    let subjects = subjects(spec);
    let mut sequences = Vec::with_capacity(subjects.len() * spec.sequences_per_subject);
    for (s, subject) in subjects.iter().enumerate() {
        for w in 0..spec.sequences_per_subject {
            let seed = mix(spec.seed, s as u64, w as u64);
            sequences.push(walk(
                subject,
                &format!("{}_w{w}", subject.name),
                spec.duration_s,
                spec.rate_hz,
                seed,
            ));
        }
    }
    sequences
}

/// Splits a 64-bit seed into independent streams per (a, b).
fn mix(seed: u64, a: u64, b: u64) -> u64 {
    let mut hasher = blake3::Hasher::new();
    hasher.update(&seed.to_le_bytes());
    hasher.update(&a.to_le_bytes());
    hasher.update(&b.to_le_bytes());
    let bytes = hasher.finalize();
    u64::from_le_bytes(bytes.as_bytes()[..8].try_into().expect("8 bytes"))
}

/// The walker's commanded motion per sample before smoothing: speed factor and yaw rate.
fn motion_plan(n: usize, dt: f64, rng: &mut StdRng) -> (Vec<f64>, Vec<f64>) {
    let mut speed = Vec::with_capacity(n);
    let mut yaw_rate = Vec::with_capacity(n);
    while speed.len() < n {
        let roll: f64 = rng.random();
        let (factor, rate, seconds) = if roll < 0.1 {
            (0.0, 0.0, rng.random_range(1.0..3.0)) // a stop
        } else if roll < 0.5 {
            let angle = rng.random_range(30.0_f64..180.0).to_radians();
            let rate = rng.random_range(0.7..1.6);
            let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            (rng.random_range(0.5..0.9), sign * rate, angle / rate) // a turn, walked slower
        } else {
            (
                rng.random_range(0.6..1.25),
                0.0,
                rng.random_range(3.0..10.0),
            ) // a straight stretch
        };
        let samples = ((seconds / dt).round() as usize).max(1);
        for _ in 0..samples {
            speed.push(factor);
            yaw_rate.push(rate);
        }
    }
    speed.truncate(n);
    yaw_rate.truncate(n);
    (speed, yaw_rate)
}

/// Two passes of a first-order lag: a C¹-smooth version of a piecewise-constant command.
fn smooth(signal: &mut [f64], dt: f64, tau: f64) {
    let alpha = dt / (tau + dt);
    for _ in 0..2 {
        let mut state = signal[0];
        for value in signal.iter_mut() {
            state += alpha * (*value - state);
            *value = state;
        }
    }
}

/// Simulates one walk of `subject`.
pub fn walk(subject: &Subject, name: &str, duration_s: f64, rate_hz: f64, seed: u64) -> Sequence {
    walk_with_steps(subject, name, duration_s, rate_hz, seed).0
}

/// Gait amplitude (0 standing, 1 walking at full stride) from which a gait cycle counts as a
/// step in [`walk_with_steps`]: below it the bounce is too faint to be a footfall.
pub const STEP_AMPLITUDE: f64 = 0.3;

/// [`walk`], and the times of the walker's steps: the foot strikes at the bottom of each bounce
/// (gait phase π mod 2π) while the gait amplitude is at least [`STEP_AMPLITUDE`].
///
/// (Long: one integration loop of the walker's motion; the gait, heading, IMU and orientation
/// error advance together sample by sample.)
pub fn walk_with_steps(
    subject: &Subject,
    name: &str,
    duration_s: f64,
    rate_hz: f64,
    seed: u64,
) -> (Sequence, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let dt = 1.0 / rate_hz;
    let n = (duration_s * rate_hz).round() as usize + 1;
    let times: Vec<f64> = (0..n).map(|i| i as f64 * dt).collect();

    let (mut speed_factor, mut yaw_rate) = motion_plan(n, dt, &mut rng);
    smooth(&mut speed_factor, dt, 0.6);
    smooth(&mut yaw_rate, dt, 0.25);

    // Kinematics of the body: heading, step phase, and position with bounce and sway.
    let heading0 = rng.random_range(-PI..PI);
    let start = Vector3::new(
        rng.random_range(-5.0..5.0),
        rng.random_range(-5.0..5.0),
        1.2,
    );
    let nominal = subject.nominal_speed();
    let mut heading = Vec::with_capacity(n);
    let mut phase = Vec::with_capacity(n);
    let mut amplitude = Vec::with_capacity(n);
    let mut position = Vec::with_capacity(n);
    let (mut psi, mut phi, mut horizontal) = (heading0, 0.0_f64, start.xy());
    let mut steps = Vec::new();
    for i in 0..n {
        let factor = speed_factor[i];
        // Walking faster means longer and somewhat quicker steps; the gait fades out in a stop.
        let step_hz = subject.step_hz * (0.7 + 0.3 * factor.min(1.3));
        let amp = factor.min(1.0);
        let forward = nalgebra::Vector2::new(psi.cos(), psi.sin());
        let left = nalgebra::Vector2::new(-psi.sin(), psi.cos());
        let surge = 0.04 * subject.step_length_m * amp * phi.sin();
        let sway = subject.sway_m * amp * (phi / 2.0).sin();
        let xy = horizontal + forward * surge + left * sway;
        let z = start.z + subject.bounce_m * amp * phi.cos();
        position.push(Vector3::new(xy.x, xy.y, z));
        heading.push(psi);
        phase.push(phi);
        amplitude.push(amp);
        horizontal += forward * (factor * nominal * dt);
        psi += yaw_rate[i] * dt;
        let next = phi + TAU * step_hz * dt;
        let strikes = |p: f64| ((p - PI) / TAU).floor();
        if strikes(next) > strikes(phi) && amp >= STEP_AMPLITUDE {
            steps.push(times[i]);
        }
        phi = next;
    }

    // Device orientation: heading of the walker, the attachment's pose, and its motion with the gait.
    let orientation_truth: Vec<UnitQuaternion<f64>> = (0..n)
        .map(|i| device_orientation(subject, heading[i], phase[i], amplitude[i]))
        .collect();

    // Navigation-frame acceleration by second differences of the sampled positions, so that
    // integrating it twice with the same scheme reproduces the trajectory exactly.
    let acc_nav: Vec<Vector3<f64>> = (0..n)
        .map(|i| {
            let a = i.saturating_sub(1).min(n - 3);
            (position[a + 2] - 2.0 * position[a + 1] + position[a]) / (dt * dt)
        })
        .collect();

    let gyro_truth: Vec<Vector3<f64>> = (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
            let relative = orientation_truth[a].inverse() * orientation_truth[b];
            relative.scaled_axis() / (times[b] - times[a])
        })
        .collect();

    // Sensor model: scale ∘ (truth) + bias (random walk) + white noise.
    let sensor = &subject.sensor;
    let acc_white = Normal::new(0.0, sensor.acc_noise).expect("non-negative noise");
    let gyro_white = Normal::new(0.0, sensor.gyro_noise).expect("non-negative noise");
    let acc_walk = Normal::new(0.0, sensor.acc_bias_walk * dt.sqrt()).expect("non-negative walk");
    let gyro_walk = Normal::new(0.0, sensor.gyro_bias_walk * dt.sqrt()).expect("non-negative walk");
    let mut acc_bias =
        Vector3::from_fn(|_, _| (2.0 * rng.random::<f64>() - 1.0) * sensor.acc_bias_range);
    let mut gyro_bias =
        Vector3::from_fn(|_, _| (2.0 * rng.random::<f64>() - 1.0) * sensor.gyro_bias_range);
    let gravity = Vector3::new(0.0, 0.0, GRAVITY);
    let mut acc = Vec::with_capacity(n);
    let mut gyro = Vec::with_capacity(n);
    for i in 0..n {
        let specific_force = orientation_truth[i].inverse_transform_vector(&(acc_nav[i] + gravity));
        let noise_a = Vector3::from_fn(|_, _| acc_white.sample(&mut rng));
        let noise_g = Vector3::from_fn(|_, _| gyro_white.sample(&mut rng));
        acc.push(sensor.acc_scale.component_mul(&specific_force) + acc_bias + noise_a);
        gyro.push(gyro_truth[i] + gyro_bias + noise_g);
        acc_bias += Vector3::from_fn(|_, _| acc_walk.sample(&mut rng));
        gyro_bias += Vector3::from_fn(|_, _| gyro_walk.sample(&mut rng));
    }

    // The device's estimate: truth with a heading error that drifts linearly plus a random walk.
    let yaw_walk = Normal::new(0.0, 0.002 * dt.sqrt()).expect("positive walk");
    let mut yaw_error = 0.0;
    let orientation_device: Vec<UnitQuaternion<f64>> = (0..n)
        .map(|i| {
            let error = UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                yaw_error + subject.yaw_drift_rate * times[i],
            );
            yaw_error += yaw_walk.sample(&mut rng);
            error * orientation_truth[i]
        })
        .collect();

    let sequence = Sequence {
        name: name.to_string(),
        subject: subject.name.clone(),
        attachment: subject.attachment.name().to_string(),
        times,
        gyro,
        acc,
        orientation_truth,
        orientation_device: Some(orientation_device),
        position,
    };
    (sequence, steps)
}

/// Body → navigation rotation of the device for a walker heading `psi` at gait phase `phi`.
fn device_orientation(subject: &Subject, psi: f64, phi: f64, amp: f64) -> UnitQuaternion<f64> {
    let (roll, pitch) = match subject.attachment {
        // Held in front, screen up and tilted towards the face, nodding with each step.
        Attachment::Handheld => (
            0.03 * amp * (phi / 2.0).sin(),
            -0.35 + 0.05 * amp * phi.sin(),
        ),
        // Upright in a trouser pocket, swinging with the leg once per stride.
        Attachment::Pocket => (0.08 * amp * phi.sin(), 1.4 + 0.45 * amp * (phi / 2.0).sin()),
        // Hanging in a bag: slow, lagging sway.
        Attachment::Bag => (
            0.15 * amp * (phi / 2.0 + 0.6).sin(),
            0.1 * amp * (phi / 2.0).cos(),
        ),
        // Strapped to the chest, upright.
        Attachment::Body => (
            0.02 * amp * (phi / 2.0).sin(),
            PI / 2.0 + 0.03 * amp * phi.sin(),
        ),
    };
    let yaw = psi + subject.device_yaw_offset + 0.05 * amp * (phi / 2.0).sin();
    UnitQuaternion::from_euler_angles(roll, pitch, yaw)
}
