//! PDR: pedestrian dead reckoning. Steps are detected on the magnitude of the specific force in
//! the manner of the Adaptiv step counter (low-pass filter, alternating peaks and troughs, a step
//! accepted when its swing and pace fit the recent steps); each step moves the walker one stride
//! along the device's heading.
//!
//! The device heading is the horizontal direction of the body axis that lies flattest on
//! average (x for a phone held in front, z for one upright in a pocket or strapped to the
//! chest), averaged over each step so that a swinging leg does not swing the trajectory, plus a
//! constant offset that aligns it with the ground-truth walking direction over the first
//! `align_seconds` (as SINS is given the ground-truth initial velocity).

use super::flattest_axis;
use super::registry::{Baseline, BaselineError, Tracker};
use crate::data::Sequence;
use crate::spec::PdrSpec;
use crate::spec::{ModelKind, RunSpec};
use nalgebra::{UnitQuaternion, Vector2, Vector3};

/// A second-order Butterworth low-pass filter, run forwards then backwards (zero phase: the
/// detected peaks are not delayed).
pub fn lowpass_zero_phase(signal: &[f64], cutoff_hz: f64, rate_hz: f64) -> Vec<f64> {
    let k = (std::f64::consts::PI * cutoff_hz / rate_hz).tan();
    let q = std::f64::consts::FRAC_1_SQRT_2;
    let norm = 1.0 / (1.0 + k / q + k * k);
    let b0 = k * k * norm;
    let (b1, b2) = (2.0 * b0, b0);
    let a1 = 2.0 * (k * k - 1.0) * norm;
    let a2 = (1.0 - k / q + k * k) * norm;
    let pass = |input: &mut dyn Iterator<Item = f64>| -> Vec<f64> {
        let mut out = Vec::with_capacity(signal.len());
        // Start in the steady state of the first value, so the filter does not ring at the ends.
        let mut first = true;
        let (mut x1, mut x2, mut y1, mut y2) = (0.0, 0.0, 0.0, 0.0);
        for x in input {
            if first {
                (x1, x2, y1, y2) = (x, x, x, x);
                first = false;
            }
            let y = b0 * x + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2;
            (x2, x1, y2, y1) = (x1, x, y1, y);
            out.push(y);
        }
        out
    };
    let forward = pass(&mut signal.iter().copied());
    let mut backward = pass(&mut forward.iter().rev().copied());
    backward.reverse();
    backward
}

fn median(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    Some(sorted[sorted.len() / 2])
}

/// Sample indices of the detected steps (at the filtered |a| peaks).
pub fn detect_steps(spec: &PdrSpec, times: &[f64], acc: &[Vector3<f64>]) -> Vec<usize> {
    let n = times.len();
    if n < 3 {
        return Vec::new();
    }
    let rate = (n - 1) as f64 / (times[n - 1] - times[0]);
    let magnitude: Vec<f64> = acc.iter().map(|a| a.norm()).collect();
    let filtered = lowpass_zero_phase(&magnitude, spec.lowpass_hz, rate);
    let mut steps: Vec<usize> = Vec::new();
    let (mut swings, mut paces): (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
    let mut trough = filtered[0];
    for i in 1..n - 1 {
        let (before, here, after) = (filtered[i - 1], filtered[i], filtered[i + 1]);
        if here <= before && here < after {
            trough = trough.min(here);
            continue;
        }
        if !(here >= before && here > after) {
            continue;
        }
        // A peak: is it a step?
        let swing = here - trough;
        let recent = |v: &Vec<f64>| v[v.len().saturating_sub(spec.history)..].to_vec();
        let swing_floor = median(&recent(&swings)).map_or(0.0, |m| 0.5 * m);
        if swing < spec.min_jerk.max(swing_floor) {
            continue;
        }
        let accept = match steps.last() {
            None => true,
            Some(&last) => {
                let pace = times[i] - times[last];
                let pace_floor = match recent(&paces) {
                    p if p.len() >= 3 => median(&p).map_or(0.0, |m| 0.6 * m),
                    _ => 0.0,
                };
                if pace > spec.max_step_s {
                    paces.clear(); // after a stop, the pace starts afresh
                    true
                } else if pace >= spec.min_step_s.max(pace_floor) {
                    paces.push(pace);
                    true
                } else {
                    false
                }
            }
        };
        if accept {
            steps.push(i);
            swings.push(swing);
            trough = here;
        }
    }
    steps
}

/// The trajectory of one sequence: 2-D positions per sample, and the detected steps.
pub fn track(
    spec: &PdrSpec,
    times: &[f64],
    acc: &[Vector3<f64>],
    orientation: &[UnitQuaternion<f64>],
    truth_xy: &[[f64; 2]],
) -> (Vec<[f64; 2]>, Vec<usize>) {
    let n = times.len();
    let steps = detect_steps(spec, times, acc);
    let axis = flattest_axis(orientation);
    let direction = |i: usize| -> Vector2<f64> { (orientation[i] * axis).xy() };

    // Heading offset: circular mean of (walking direction − device direction) while walking.
    let mut offset = Vector2::new(0.0, 0.0);
    for i in 1..n {
        if times[i] - times[0] > spec.align_seconds {
            break;
        }
        let walked = Vector2::new(
            truth_xy[i][0] - truth_xy[i - 1][0],
            truth_xy[i][1] - truth_xy[i - 1][1],
        );
        let device = direction(i);
        if walked.norm() > 0.0 && device.norm() > 1e-6 {
            let angle = walked.y.atan2(walked.x) - device.y.atan2(device.x);
            offset += Vector2::new(angle.cos(), angle.sin()) * walked.norm();
        }
    }
    let offset_angle = if offset.norm() > 0.0 {
        offset.y.atan2(offset.x)
    } else {
        0.0
    };

    // Step k covers (steps[k-1], steps[k]]; the first step the half second before it.
    let mut positions = vec![truth_xy[0]; n];
    let mut at = Vector2::new(truth_xy[0][0], truth_xy[0][1]);
    let mut filled = 0;
    for (k, &end) in steps.iter().enumerate() {
        let begin = match k {
            0 => times
                .iter()
                .position(|&t| t >= times[end] - 0.5)
                .unwrap_or(0),
            _ => steps[k - 1],
        };
        let mean: Vector2<f64> = (begin..=end).map(direction).sum();
        let heading = mean.y.atan2(mean.x) + offset_angle;
        let stride = Vector2::new(heading.cos(), heading.sin()) * spec.stride_m;
        for position in positions.iter_mut().take(begin).skip(filled) {
            *position = [at.x, at.y];
        }
        let span = (times[end] - times[begin]).max(1e-9);
        for (i, position) in positions.iter_mut().enumerate().take(end + 1).skip(begin) {
            let p = at + stride * ((times[i] - times[begin]) / span);
            *position = [p.x, p.y];
        }
        at += stride;
        filled = end + 1;
    }
    for position in positions.iter_mut().skip(filled) {
        *position = [at.x, at.y];
    }
    (positions, steps)
}

/// PDR (see `baselines::registry`): nothing to fit.
pub const BASELINE: Baseline = Baseline {
    kinds: &[ModelKind::Pdr],
    fit: |_, _| Ok(Box::new(Pdr)),
};

struct Pdr;

impl Tracker for Pdr {
    fn track(
        &self,
        spec: &RunSpec,
        sequence: &Sequence,
        orientation: &[UnitQuaternion<f64>],
    ) -> Result<Vec<[f64; 2]>, BaselineError> {
        let truth = sequence.positions_xy();
        Ok(track(
            &spec.baseline.pdr,
            &sequence.times,
            &sequence.acc,
            orientation,
            &truth,
        )
        .0)
    }
}
