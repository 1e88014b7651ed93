//! What a finished run persists: `result.json`.

use crate::data::TestGroup;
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
}

impl RunStatus {
    pub fn name(self) -> &'static str {
        match self {
            RunStatus::Completed => "completed",
            RunStatus::Diverged => "diverged",
            RunStatus::Failed => "failed",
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
    pub train_seconds: f64,
    /// `ctin-exp` version that produced the result.
    pub code_version: String,
    /// Which executor produced it (`local` trains for real; `mock` fabricates for tests).
    pub executor: String,
    pub spec: RunSpec,
    /// Fingerprint of the file dataset the run read (`None` for the synthetic source).
    pub data_fingerprint: Option<String>,
    pub sequences: Vec<SequenceResult>,
}

impl RunRecord {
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
            train_seconds: 0.0,
            code_version: crate::CODE_VERSION.to_string(),
            executor: executor.to_string(),
            spec: run.spec.clone(),
            data_fingerprint: run.data_fingerprint.clone(),
            sequences: Vec::new(),
        }
    }
}
