//! Evaluation of a trained network on test sequences: window predictions → one velocity per
//! sample → trajectory → metrics.

use crate::data::windows::{self, PreparedSequence, TargetKind, WindowRef};
use crate::eval::{MetricsSpec, compute_metrics, integrate_velocity};
use crate::model::{Network, Noise};
use crate::store::{SequenceResult, SequenceTrajectory};
use burn::tensor::{Device, Tensor, TensorData};
use std::time::Instant;

/// Windows per inference batch (bounded memory, whatever the sequence length); the throughput
/// measurement times batches of the same size.
pub const INFERENCE_BATCH: usize = 256;

/// Predicted per-sample velocity of one sequence. `network` must be in evaluation mode
/// (`valid()`), `device` a plain (non-autodiff) device.
pub fn predict_velocity(
    network: &Network,
    sequence: &PreparedSequence,
    window: usize,
    step: usize,
    device: &Device,
) -> Vec<[f64; 2]> {
    let starts = windows::evaluation_starts(sequence.len(), window, step);
    let kind = network.target_kind();
    let sequences = std::slice::from_ref(sequence);
    let mut per_window: Vec<[f64; 2]> = Vec::new();
    let mut per_sample: Vec<Vec<[f64; 2]>> = Vec::new();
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
        let output = network.forward(input, &mut Noise::Eval); // [b, 2, T]
        let [b, _, t] = output.dims();
        let values = output
            .into_data()
            .try_into_vec::<f32>()
            .expect("the network outputs f32");
        for i in 0..b {
            let row = &values[i * 2 * t..(i + 1) * 2 * t];
            match kind {
                TargetKind::Window => per_window.push([row[0] as f64, row[1] as f64]),
                TargetKind::PerSample => {
                    per_sample.push((0..t).map(|k| [row[k] as f64, row[t + k] as f64]).collect())
                }
            }
        }
    }
    match kind {
        TargetKind::Window => {
            windows::stitch_window_predictions(&sequence.times, &starts, window, &per_window)
        }
        TargetKind::PerSample => {
            windows::stitch_sample_predictions(sequence.len(), &starts, window, &per_sample)
        }
    }
}

/// Evaluates one test sequence: predicted velocity integrated from the ground-truth start.
/// Returns its metrics and its (thinned) trajectory.
pub fn evaluate_sequence(
    network: &Network,
    sequence: &PreparedSequence,
    window: usize,
    step: usize,
    metrics: &MetricsSpec,
    device: &Device,
) -> (SequenceResult, SequenceTrajectory) {
    let started = Instant::now();
    let velocity = predict_velocity(network, sequence, window, step, device);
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
    };
    (result, trajectory)
}
