//! RIDI: regression of velocity from IMU windows in a gravity-aligned, heading-stabilised frame,
//! then integration (Yan et al., 2018; RoNIN's `baseline_ridi.py` is a simplified port).
//!
//! RIDI regresses with a support-vector machine on an RBF kernel. Exact SVR needs the kernel of
//! every pair of training windows; here the RBF kernel is approximated by random Fourier
//! features (Rahimi & Recht, 2007) and the regression is ridge least squares on them: kernel
//! ridge regression, RIDI's closest practical equivalent at hundreds of thousands of windows.
//!
//! Features of a window starting at sample s: the navigation-frame gyro and acceleration turned
//! by −ψ_s (ψ_s the device heading at s), averaged over ten blocks of the window, plus each
//! channel's standard deviation. Target: the window's mean ground-truth velocity in that frame.
//! A prediction is turned back by +ψ_s. One regressor per device attachment where the training
//! split has them, and a pooled one for the rest.

use super::registry::{Baseline, BaselineError, Tracker};
use super::{flattest_axis, heading_of};
use crate::data::DatasetSplits;
use crate::data::Sequence;
use crate::data::windows::{evaluation_starts, select_orientation, stitch_window_predictions};
use crate::eval::integrate_velocity;
use crate::spec::RidiSpec;
use crate::spec::{ModelKind, RunSpec};
use nalgebra::{DMatrix, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal, Uniform};
use std::collections::BTreeMap;

const BLOCKS: usize = 10;
const FEATURES: usize = 6 * BLOCKS + 6;

/// One sequence with the orientation that rotates it (selected per split) and the body axis
/// whose direction is its heading.
pub struct Oriented<'a> {
    pub sequence: &'a Sequence,
    pub orientation: &'a [UnitQuaternion<f64>],
    pub axis: Vector3<f64>,
}

impl<'a> Oriented<'a> {
    pub fn new(sequence: &'a Sequence, orientation: &'a [UnitQuaternion<f64>]) -> Self {
        Oriented {
            sequence,
            orientation,
            axis: flattest_axis(orientation),
        }
    }
}

/// Window features (see the module docs) and the heading they were turned by.
pub fn window_features(input: &Oriented, start: usize, window: usize) -> ([f64; FEATURES], f64) {
    let psi = heading_of(&input.orientation[start], &input.axis);
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -psi);
    let block = (window / BLOCKS).max(1);
    let mut features = [0.0; FEATURES];
    let mut sum = [0.0; 6];
    let mut sum_sq = [0.0; 6];
    for t in 0..window {
        let i = start + t;
        let q = turn * input.orientation[i];
        let g = q * input.sequence.gyro[i];
        let a = q * input.sequence.acc[i];
        let sample = [g.x, g.y, g.z, a.x, a.y, a.z];
        let b = (t / block).min(BLOCKS - 1);
        for c in 0..6 {
            features[b * 6 + c] += sample[c] / block as f64;
            sum[c] += sample[c];
            sum_sq[c] += sample[c] * sample[c];
        }
    }
    for c in 0..6 {
        let mean = sum[c] / window as f64;
        features[6 * BLOCKS + c] = (sum_sq[c] / window as f64 - mean * mean).max(0.0).sqrt();
    }
    (features, psi)
}

/// The window's mean ground-truth horizontal velocity, turned by −ψ.
fn window_target(sequence: &Sequence, start: usize, window: usize, psi: f64) -> [f64; 2] {
    let end = start + window - 1;
    let dt = sequence.times[end] - sequence.times[start];
    let d = (sequence.position[end] - sequence.position[start]).xy() / dt;
    let (s, c) = (-psi).sin_cos();
    [c * d.x - s * d.y, s * d.x + c * d.y]
}

/// A fitted regressor: standardisation, random features, and ridge weights per output.
#[derive(Debug, Clone)]
pub struct Regressor {
    mean: Vec<f64>,
    scale: Vec<f64>,
    projection: DMatrix<f64>, // [features × FEATURES]
    phase: Vec<f64>,
    weights: DMatrix<f64>, // [features × 2]
}

impl Regressor {
    fn random_features(&self, x: &[f64; FEATURES]) -> Vec<f64> {
        let standard: Vec<f64> = (0..FEATURES)
            .map(|k| (x[k] - self.mean[k]) / self.scale[k])
            .collect();
        let d = self.phase.len();
        let amplitude = (2.0 / d as f64).sqrt();
        (0..d)
            .map(|j| {
                let dot: f64 = (0..FEATURES)
                    .map(|k| self.projection[(j, k)] * standard[k])
                    .sum();
                amplitude * (dot + self.phase[j]).cos()
            })
            .collect()
    }

    /// Fits on windows `x` with targets `y`; `None` if there are too few windows.
    pub fn fit(
        spec: &RidiSpec,
        x: &[[f64; FEATURES]],
        y: &[[f64; 2]],
        seed: u64,
    ) -> Option<Regressor> {
        let n = x.len();
        if n < 10 {
            return None;
        }
        let mean: Vec<f64> = (0..FEATURES)
            .map(|k| x.iter().map(|r| r[k]).sum::<f64>() / n as f64)
            .collect();
        let scale: Vec<f64> = (0..FEATURES)
            .map(|k| {
                let var = x.iter().map(|r| (r[k] - mean[k]).powi(2)).sum::<f64>() / n as f64;
                var.sqrt().max(1e-9)
            })
            .collect();
        let d = spec.features;
        let sigma = spec.bandwidth * (FEATURES as f64).sqrt();
        let mut rng = StdRng::seed_from_u64(seed);
        let normal = Normal::new(0.0, 1.0 / sigma).expect("positive bandwidth");
        let uniform = Uniform::new(0.0, std::f64::consts::TAU).expect("a valid range");
        let projection = DMatrix::from_fn(d, FEATURES, |_, _| normal.sample(&mut rng));
        let phase: Vec<f64> = (0..d).map(|_| uniform.sample(&mut rng)).collect();
        let mut model = Regressor {
            mean,
            scale,
            projection,
            phase,
            weights: DMatrix::zeros(d, 2),
        };
        let mut z = DMatrix::zeros(n, d);
        for (i, row) in x.iter().enumerate() {
            for (j, v) in model.random_features(row).into_iter().enumerate() {
                z[(i, j)] = v;
            }
        }
        let targets = DMatrix::from_fn(n, 2, |i, j| y[i][j]);
        let mut gram = z.transpose() * &z;
        for j in 0..d {
            gram[(j, j)] += spec.ridge * n as f64;
        }
        let rhs = z.transpose() * targets;
        model.weights = gram.cholesky()?.solve(&rhs);
        Some(model)
    }

    /// The predicted heading-frame velocity of one window's features.
    pub fn predict(&self, x: &[f64; FEATURES]) -> [f64; 2] {
        let z = self.random_features(x);
        let mut out = [0.0; 2];
        for (j, zj) in z.iter().enumerate() {
            out[0] += zj * self.weights[(j, 0)];
            out[1] += zj * self.weights[(j, 1)];
        }
        out
    }
}

/// Regressors per attachment (where `per_attachment`) and a pooled one.
pub struct Ridi {
    pooled: Regressor,
    by_attachment: BTreeMap<String, Regressor>,
}

impl Ridi {
    /// Trains on windows of `train` every `step` samples (thinned evenly to at most
    /// `spec.max_train_windows`).
    pub fn train(
        spec: &RidiSpec,
        train: &[Oriented],
        window: usize,
        step: usize,
        seed: u64,
    ) -> Result<Ridi, BaselineError> {
        let mut samples: Vec<(&str, [f64; FEATURES], [f64; 2])> = Vec::new();
        let total: usize = train
            .iter()
            .map(|s| s.sequence.len().saturating_sub(window) / step + 1)
            .sum();
        let thin = total.div_ceil(spec.max_train_windows.max(1)).max(1);
        for input in train {
            let n = input.sequence.len();
            if n < window {
                continue;
            }
            for start in (0..=n - window).step_by(step * thin) {
                let (features, psi) = window_features(input, start, window);
                let target = window_target(input.sequence, start, window, psi);
                samples.push((input.sequence.attachment.as_str(), features, target));
            }
        }
        let fit = |subset: &[&(&str, [f64; FEATURES], [f64; 2])]| {
            let x: Vec<[f64; FEATURES]> = subset.iter().map(|s| s.1).collect();
            let y: Vec<[f64; 2]> = subset.iter().map(|s| s.2).collect();
            Regressor::fit(spec, &x, &y, seed)
        };
        let all: Vec<_> = samples.iter().collect();
        let pooled = fit(&all).ok_or(BaselineError::TooFewWindows {
            windows: samples.len(),
            window,
        })?;
        let mut by_attachment = BTreeMap::new();
        if spec.per_attachment {
            let mut names: Vec<&str> = samples.iter().map(|s| s.0).collect();
            names.sort();
            names.dedup();
            if names.len() > 1 {
                for name in names {
                    let subset: Vec<_> = samples.iter().filter(|s| s.0 == name).collect();
                    if let Some(model) = fit(&subset) {
                        by_attachment.insert(name.to_string(), model);
                    }
                }
            }
        }
        Ok(Ridi {
            pooled,
            by_attachment,
        })
    }

    /// Predicted navigation-frame velocity of the windows starting at `starts`.
    pub fn predict(&self, input: &Oriented, starts: &[usize], window: usize) -> Vec<[f64; 2]> {
        let model = self
            .by_attachment
            .get(&input.sequence.attachment)
            .unwrap_or(&self.pooled);
        starts
            .iter()
            .map(|&start| {
                let (features, psi) = window_features(input, start, window);
                let v = model.predict(&features);
                let (s, c) = psi.sin_cos();
                [c * v[0] - s * v[1], s * v[0] + c * v[1]]
            })
            .collect()
    }
}

/// RIDI (see `baselines::registry`): fitted to the training split's windows.
pub const BASELINE: Baseline = Baseline {
    kinds: &[ModelKind::Ridi],
    fit: fit_to_splits,
};

/// RIDI's regression fitted to the training split, each sequence in the orientation
/// `preprocess.orientation_train` selects.
fn fit_to_splits(
    spec: &RunSpec,
    splits: &DatasetSplits,
) -> Result<Box<dyn Tracker>, BaselineError> {
    let p = &spec.preprocess;
    let oriented: Vec<Oriented> = splits
        .train
        .iter()
        .map(|s| {
            select_orientation(s, p.orientation_train, p.device_max_error_deg)
                .map(|o| Oriented::new(s, o))
        })
        .collect::<Result<_, _>>()?;
    let model = Ridi::train(
        &spec.baseline.ridi,
        &oriented,
        p.window,
        p.train_step,
        spec.seed,
    )?;
    Ok(Box::new(model))
}

impl Tracker for Ridi {
    fn track(
        &self,
        spec: &RunSpec,
        sequence: &Sequence,
        orientation: &[UnitQuaternion<f64>],
    ) -> Result<Vec<[f64; 2]>, BaselineError> {
        let window = spec.preprocess.window;
        let starts = evaluation_starts(sequence.len(), window, spec.preprocess.eval_step);
        if starts.is_empty() {
            return Err(BaselineError::TooShort {
                sequence: sequence.name.clone(),
                samples: sequence.len(),
                window,
            });
        }
        let input = Oriented::new(sequence, orientation);
        let per_window = self.predict(&input, &starts, window);
        let velocity = stitch_window_predictions(&sequence.times, &starts, window, &per_window);
        Ok(integrate_velocity(
            &sequence.times,
            &velocity,
            // The start position, without building the whole ground-truth track.
            [sequence.position[0].x, sequence.position[0].y],
        ))
    }
}
