//! What a finished run persists: `result.json`.

use crate::data::TestGroup;
use crate::data::summary::DatasetSummary;
use crate::eval::SequenceMetrics;
use crate::plan::RunId;
use crate::spec::RunSpec;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// How a run ended. Every one of these is a result, committed once.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunStatus {
    /// Trained (early-stopped or at the epoch limit) and evaluated.
    Completed,
    /// The loss became non-finite; nothing was evaluated.
    Diverged,
    /// The run raised an error or panicked; `message` says why.
    Failed,
    /// The wall-time budget (`train.max_wall_s`) ran out; the best epoch's weights so far were
    /// evaluated.
    TimedOut,
}

impl RunStatus {
    pub fn name(self) -> &'static str {
        match self {
            RunStatus::Completed => "completed",
            RunStatus::Diverged => "diverged",
            RunStatus::Failed => "failed",
            RunStatus::TimedOut => "timed_out",
        }
    }
}

/// Metrics of one test sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceResult {
    pub sequence: String,
    pub subject: String,
    pub attachment: String,
    pub group: TestGroup,
    pub metrics: SequenceMetrics,
    /// Wall time of inference over the whole sequence (s).
    pub inference_s: f64,
    /// How the predicted σ describes the velocity errors, for a model whose loss trains its
    /// covariance head (`cnl`, `ivl_cnl`); absent otherwise (and in results written before).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<crate::eval::Calibration>,
}

/// A null model's results on the test sequences of the learned run it was run beside.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NullModelResult {
    /// `still` or `mean_velocity`.
    pub model: crate::spec::ModelKind,
    pub sequences: Vec<SequenceResult>,
}

/// The committed result of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    pub run_id: RunId,
    pub label: String,
    pub axes: BTreeMap<String, String>,
    pub seed: u64,
    pub status: RunStatus,
    pub message: Option<String>,
    /// Epochs trained before stopping.
    pub epochs: usize,
    /// 1-based epoch whose weights were evaluated.
    pub best_epoch: Option<usize>,
    pub best_val_loss: Option<f64>,
    pub trainable_params: Option<usize>,
    /// FLOPs of one window's forward pass, counted analytically (`model::flops`); `None` for
    /// the non-learned baselines and for results written before it was recorded.
    #[serde(default)]
    pub flops_per_window: Option<u64>,
    pub train_seconds: f64,
    /// `ctin-exp` version that produced the result (`crate::CODE_VERSION`).
    pub code_version: String,
    /// A hash of the product's files that produced it (`crate::CODE_FINGERPRINT`); `None` in
    /// results written before it was recorded (stale for `run --rerun-stale`).
    #[serde(default)]
    pub code_fingerprint: Option<String>,
    /// Which executor produced it (`local` trains for real; `mock` fabricates for tests).
    pub executor: String,
    pub spec: RunSpec,
    /// Fingerprint of the file dataset the run read (`None` for the synthetic source).
    pub data_fingerprint: Option<String>,
    /// What the run's splits held (Table 1); `None` where nothing was loaded (a run that failed
    /// first) and in results written before it was recorded.
    #[serde(default)]
    pub dataset: Option<DatasetSummary>,
    pub sequences: Vec<SequenceResult>,
    /// The null models on the same test sequences, for a learned run (empty otherwise, and in
    /// results written before they were run): committed with the run, so they are never
    /// computed twice or lost apart from it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub null_models: Vec<NullModelResult>,
    /// Fingerprint of the `test_on` dataset the run was tested on (absent without one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub test_fingerprint: Option<String>,
    /// The run whose training this run evaluated, where another run of the same training
    /// (`plan::PlannedRun::training`) trained it: its folder holds the history and the model.
    /// This run trained nothing itself (`train_seconds` 0; `epochs` and `best_epoch` are the
    /// training's). Absent for a run that trained its own model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trained_in: Option<RunId>,
}

impl RunRecord {
    /// True if this binary's code made the result (the same product fingerprint).
    pub fn made_by_this_code(&self) -> bool {
        self.code_fingerprint.as_deref() == Some(crate::CODE_FINGERPRINT)
    }

    /// The code that made it, for people: its version and fingerprint.
    pub fn code_label(&self) -> String {
        match &self.code_fingerprint {
            Some(print) => format!(
                "{} (code {})",
                self.code_version,
                &print[..print.len().min(8)]
            ),
            None => self.code_version.clone(),
        }
    }

    /// The record of `run` as `executor` ended it with `status`, before any metrics: the identity
    /// fields copied from the plan, counters empty. Callers fill in what the run produced.
    pub fn for_run(run: &crate::plan::PlannedRun, executor: &str, status: RunStatus) -> RunRecord {
        RunRecord {
            run_id: run.id.clone(),
            label: run.label.clone(),
            axes: run.axes.clone(),
            seed: run.seed,
            status,
            message: None,
            epochs: 0,
            best_epoch: None,
            best_val_loss: None,
            trainable_params: None,
            flops_per_window: crate::model::Network::flops(
                &run.spec.model,
                run.spec.preprocess.window,
            ),
            train_seconds: 0.0,
            code_version: crate::CODE_VERSION.to_string(),
            code_fingerprint: Some(crate::CODE_FINGERPRINT.to_string()),
            executor: executor.to_string(),
            spec: run.spec.clone(),
            data_fingerprint: run.data_fingerprint.clone(),
            dataset: None,
            sequences: Vec::new(),
            null_models: Vec::new(),
            test_fingerprint: run.test_fingerprint.clone(),
            trained_in: None,
        }
    }
}

/// A network's finished training, `trainings/<training id>/trained.json`: written once, after
/// the best weights are in the home run's `model.bpk` and before any evaluation of them, so an
/// evaluation that finds it finds the model. (See `train::shared`.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingRecord {
    pub training: RunId,
    /// The run whose folder holds the training's history, checkpoints and `model.bpk`.
    pub trained_in: RunId,
    /// The run whose attempt finished the training (its `train_seconds` are that run's; the
    /// home's own evaluation, if another run took the training over, trained nothing).
    pub trained_by: RunId,
    /// `completed`, `timed_out` (the best weights so far) or `diverged` (no weights).
    pub status: RunStatus,
    pub message: Option<String>,
    pub epochs: usize,
    pub best_epoch: Option<usize>,
    pub best_val_loss: Option<f64>,
    pub trainable_params: Option<usize>,
    pub train_seconds: f64,
    pub code_version: String,
    pub code_fingerprint: Option<String>,
}

impl TrainingRecord {
    /// True where the training left weights to evaluate.
    pub fn has_model(&self) -> bool {
        self.best_epoch.is_some() && self.status != RunStatus::Diverged
    }
}

/// The evaluated trajectories of one run, `runs/<id>/trajectories.json`, written before the
/// run's `result.json` (so a committed result has them), for the report's overlay figures.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TrajectoryFile {
    pub sequences: Vec<SequenceTrajectory>,
}

/// One test sequence's predicted and ground-truth 2-D trajectory, thinned to
/// [`TRAJECTORY_STEP_S`] (enough for a figure; a full-rate copy would be as large as the data).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceTrajectory {
    pub sequence: String,
    pub group: TestGroup,
    pub times: Vec<f64>,
    pub predicted: Vec<[f64; 2]>,
    pub truth: Vec<[f64; 2]>,
}

/// Seconds between the kept samples of a stored trajectory.
pub const TRAJECTORY_STEP_S: f64 = 0.2;

impl SequenceTrajectory {
    /// Keeps one sample every [`TRAJECTORY_STEP_S`] and the last one.
    pub fn thinned(
        sequence: &str,
        group: TestGroup,
        times: &[f64],
        predicted: &[[f64; 2]],
        truth: &[[f64; 2]],
    ) -> SequenceTrajectory {
        let mut keep = Vec::new();
        let mut next = f64::NEG_INFINITY;
        for (i, &t) in times.iter().enumerate() {
            if t >= next {
                keep.push(i);
                next = t + TRAJECTORY_STEP_S;
            }
        }
        if let (Some(&last), n) = (keep.last(), times.len())
            && n > 0
            && last != n - 1
        {
            keep.push(n - 1);
        }
        SequenceTrajectory {
            sequence: sequence.to_string(),
            group,
            times: keep.iter().map(|&i| times[i]).collect(),
            predicted: keep.iter().map(|&i| predicted[i]).collect(),
            truth: keep.iter().map(|&i| truth[i]).collect(),
        }
    }
}
