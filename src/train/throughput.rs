//! Training and inference throughput of a run's network, measured on this machine: what `plan`
//! turns into an estimated wall time. The measured step is the trainer's own (the run's model,
//! loss, batch size, Adam and dropout, in a thread pool of the run's size), on random windows:
//! the cost of a step does not depend on the values.

use super::evaluate::INFERENCE_BATCH;
use super::losses::Objective;
use super::trainer::{adam, batch_tensors};
use crate::data::windows::{Batch, CHANNELS, TargetKind};
use crate::model::registry::Architecture;
use crate::model::{Noise, target_kind};
use crate::spec::RunSpec;
use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::Device;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// Windows per second of one run's network on this machine.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Throughput {
    /// Training windows per second (forward, backward and Adam step at the run's batch size).
    pub train_windows_per_s: f64,
    /// Inference windows per second (the evaluation's forward pass, batches of 256).
    pub inference_windows_per_s: f64,
}

/// What decides a network's throughput: the model (name, preset, widths, dropout), the loss,
/// the window, the batch size and the threads. Runs that differ only in other settings (seed,
/// learning rate, dataset) share one measurement.
pub fn throughput_key(spec: &RunSpec) -> String {
    let key = serde_json::json!({
        "model": spec.model,
        "loss": spec.loss,
        "window": spec.preprocess.window,
        "batch": spec.train.batch_size,
        "threads": spec.threads,
    });
    key.to_string()
}

/// How many steps are timed: `warmup` untimed steps first (allocation, first-touch page faults),
/// then timed ones until `measure_for` has passed and at least `min_steps` were timed, at most
/// `max_steps`; the median counts.
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    pub warmup: usize,
    pub min_steps: usize,
    pub max_steps: usize,
    pub measure_for: Duration,
}

impl Timing {
    /// For `plan`'s estimate: a slow model costs a few steps.
    pub const QUICK: Timing = Timing {
        warmup: 1,
        min_steps: 2,
        max_steps: 6,
        measure_for: Duration::from_millis(1500),
    };
    /// For the benchmark suite (`tests/bench/reference/models.py` times PyTorch the same way).
    pub const THOROUGH: Timing = Timing {
        warmup: 2,
        min_steps: 3,
        max_steps: 30,
        measure_for: Duration::from_secs(4),
    };
}

/// A measurement that could not start its threads.
#[derive(Debug, thiserror::Error)]
#[error("cannot start a thread pool of {threads} threads: {source}")]
pub struct PoolError {
    pub threads: usize,
    pub source: rayon::ThreadPoolBuildError,
}

/// Measures a network run's throughput with [`Timing::QUICK`]; `None` for a non-learned
/// baseline.
pub fn measure(spec: &RunSpec) -> Result<Option<Throughput>, PoolError> {
    measure_with(spec, Timing::QUICK)
}

/// Measures a network run's throughput, training then inference, each timed as `timing` says.
pub fn measure_with(spec: &RunSpec, timing: Timing) -> Result<Option<Throughput>, PoolError> {
    let Some(architecture) = crate::model::registry::architecture(spec.model.name) else {
        return Ok(None);
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(spec.threads.max(1))
        .build()
        .map_err(|source| PoolError {
            threads: spec.threads,
            source,
        })?;
    Ok(Some(
        pool.install(|| measure_here(spec, architecture, timing)),
    ))
}

fn measure_here(spec: &RunSpec, architecture: &Architecture, timing: Timing) -> Throughput {
    let plain = Device::flex();
    let device = plain.clone().autodiff();
    let kind = target_kind(spec.model.name);
    let window = spec.preprocess.window;
    let batch_size = spec.train.batch_size.max(2);
    let mut rng = StdRng::seed_from_u64(0);

    let objective = Objective::for_run(spec);
    let mut network = architecture.init(&spec.model, window, spec.seed, &device);
    let mut optimizer = adam(spec);
    let mut train_step = |rng: &mut StdRng| {
        let (input, target) =
            batch_tensors(random_batch(batch_size, window, kind, rng), kind, &device);
        let prediction = network.predict(input, &mut Noise::Train(rng));
        let value = objective.loss(prediction, target, false);
        let gradients = GradientsParams::from_grads(value.backward(), &network);
        network = optimizer.step(spec.train.lr, network.clone(), gradients);
    };
    let train_s = time_steps(timing, || train_step(&mut rng));

    let evaluation = network.valid();
    let infer_step = |rng: &mut StdRng| {
        let (input, _) = batch_tensors(
            random_batch(INFERENCE_BATCH, window, kind, rng),
            kind,
            &plain,
        );
        let output = evaluation.forward(input, &mut Noise::Eval);
        // Reading the values back is part of the evaluation's cost.
        let _ = output.into_data();
    };
    let infer_s = time_steps(timing, || infer_step(&mut rng));
    Throughput {
        train_windows_per_s: batch_size as f64 / train_s,
        inference_windows_per_s: INFERENCE_BATCH as f64 / infer_s,
    }
}

/// Seconds per step: the median of the timed steps.
fn time_steps(timing: Timing, mut step: impl FnMut()) -> f64 {
    for _ in 0..timing.warmup {
        step();
    }
    let started = Instant::now();
    let mut times = Vec::new();
    while times.len() < timing.min_steps
        || (started.elapsed() < timing.measure_for && times.len() < timing.max_steps)
    {
        let t = Instant::now();
        step();
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    times[times.len() / 2].max(1e-9)
}

/// A batch of random windows in the layout the network takes (sensor-like magnitudes, so batch
/// norm and the activations see ordinary values).
fn random_batch(size: usize, window: usize, kind: TargetKind, rng: &mut StdRng) -> Batch {
    let targets_per_window = match kind {
        TargetKind::Window => 2,
        TargetKind::PerSample => 2 * window,
    };
    Batch {
        size,
        window,
        inputs: (0..size * CHANNELS * window)
            .map(|_| rng.random_range(-2.0..2.0))
            .collect(),
        targets: (0..size * targets_per_window)
            .map(|_| rng.random_range(-1.5..1.5))
            .collect(),
    }
}
