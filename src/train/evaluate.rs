//! Evaluation of a trained network on test sequences: window predictions → one velocity per
//! sample → trajectory → metrics.

use crate::data::windows::{self, PreparedSequence, TargetKind, WindowRef};
use crate::eval::{Calibration, MetricsSpec, compute_metrics, integrate_velocity};
use crate::model::{Network, Noise};
use crate::store::{SequenceResult, SequenceTrajectory};
use burn::tensor::{Device, Tensor, TensorData};
use std::time::Instant;

/// Windows per inference batch (bounded memory, whatever the sequence length); the throughput
/// measurement times batches of the same size.
pub const INFERENCE_BATCH: usize = 256;

/// Predicted per-sample velocity of one sequence, and with `with_sigma` (a network with an
/// uncertainty head) the predicted per-axis σ per sample: overlapping windows' log σ averaged
/// like their velocities. `network` must be in evaluation mode (`valid()`), `device` a plain
/// (non-autodiff) device.
///
/// (Long: one batching loop for both kinds of target, velocity and σ read from the same pass.)
pub fn predict_velocity(
    network: &Network,
    sequence: &PreparedSequence,
    window: usize,
    step: usize,
    with_sigma: bool,
    device: &Device,
) -> (Vec<[f64; 2]>, Option<Vec<[f64; 2]>>) {
    let starts = windows::evaluation_starts(sequence.len(), window, step);
    let kind = network.target_kind();
    let sequences = std::slice::from_ref(sequence);
    let mut per_window: Vec<[f64; 2]> = Vec::new();
    let mut per_sample: Vec<Vec<[f64; 2]>> = Vec::new();
    let mut log_sigma_per_sample: Vec<Vec<[f64; 2]>> = Vec::new();
    let rows = |output: Tensor<3>| {
        let [b, _, t] = output.dims();
        let values = output
            .into_data()
            .try_into_vec::<f32>()
            .expect("the network outputs f32");
        (b, t, values)
    };
    for chunk in starts.chunks(INFERENCE_BATCH) {
        let refs: Vec<WindowRef> = chunk
            .iter()
            .map(|&start| WindowRef { sequence: 0, start })
            .collect();
        let batch = windows::make_batch(sequences, &refs, window, kind, None);
        let input = Tensor::<3>::from_data(
            TensorData::new(batch.inputs, [batch.size, windows::CHANNELS, window]),
            device,
        );
        // [b, 2, T] each; the σ head only where asked for (one pass either way).
        let (output, log_sigma) = if with_sigma {
            let prediction = network.predict(input, &mut Noise::Eval);
            (prediction.velocity, prediction.log_sigma)
        } else {
            (network.forward(input, &mut Noise::Eval), None)
        };
        let (b, t, values) = rows(output);
        let per_sample_of = |values: &[f32], i: usize| -> Vec<[f64; 2]> {
            let row = &values[i * 2 * t..(i + 1) * 2 * t];
            (0..t).map(|k| [row[k] as f64, row[t + k] as f64]).collect()
        };
        for i in 0..b {
            match kind {
                TargetKind::Window => {
                    let row = &values[i * 2 * t..(i + 1) * 2 * t];
                    per_window.push([row[0] as f64, row[1] as f64])
                }
                TargetKind::PerSample => per_sample.push(per_sample_of(&values, i)),
            }
        }
        if let Some(log_sigma) = log_sigma {
            let (b, _, values) = rows(log_sigma);
            log_sigma_per_sample.extend((0..b).map(|i| per_sample_of(&values, i)));
        }
    }
    let velocity = match kind {
        TargetKind::Window => {
            windows::stitch_window_predictions(&sequence.times, &starts, window, &per_window)
        }
        TargetKind::PerSample => {
            windows::stitch_sample_predictions(sequence.len(), &starts, window, &per_sample)
        }
    };
    // Only per-sample networks have the head (CTIN): its σ is stitched as their velocity is.
    let sigma = (with_sigma && kind == TargetKind::PerSample && !log_sigma_per_sample.is_empty())
        .then(|| {
            windows::stitch_sample_predictions(
                sequence.len(),
                &starts,
                window,
                &log_sigma_per_sample,
            )
            .into_iter()
            .map(|[x, y]| [x.exp(), y.exp()])
            .collect()
        });
    (velocity, sigma)
}

/// Evaluates one test sequence: predicted velocity integrated from the ground-truth start, and
/// with `with_sigma` (a loss that trains the covariance head) the calibration of its σ.
/// Returns its metrics and its (thinned) trajectory.
pub fn evaluate_sequence(
    network: &Network,
    sequence: &PreparedSequence,
    window: usize,
    step: usize,
    metrics: &MetricsSpec,
    with_sigma: bool,
    device: &Device,
) -> (SequenceResult, SequenceTrajectory) {
    let started = Instant::now();
    let (velocity, sigma) = predict_velocity(network, sequence, window, step, with_sigma, device);
    let inference_s = started.elapsed().as_secs_f64();
    let positions = integrate_velocity(&sequence.times, &velocity, sequence.positions[0]);
    let metrics = compute_metrics(
        metrics,
        &sequence.times,
        &positions,
        &sequence.positions,
        &velocity,
        &sequence.velocity,
    );
    let group = sequence.group.expect("test sequences carry their group");
    let trajectory = SequenceTrajectory::thinned(
        &sequence.name,
        group,
        &sequence.times,
        &positions,
        &sequence.positions,
    );
    let result = SequenceResult {
        sequence: sequence.name.clone(),
        subject: sequence.subject.clone(),
        attachment: sequence.attachment.clone(),
        group,
        metrics,
        inference_s,
        calibration: sigma.and_then(|sigma| Calibration::of(&velocity, &sequence.velocity, &sigma)),
    };
    (result, trajectory)
}
