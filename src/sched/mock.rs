//! A mock executor: deterministic fake histories and metrics derived from the RunId, so that the
//! CLI, the scheduler and the reports are tested end to end in milliseconds. Its results say
//! `executor: mock` and are never mixed up with trained ones.

use super::{Executor, Outcome, RunContext, RunEvent};
use crate::data::TestGroup;
use crate::eval::SequenceMetrics;
use crate::plan::PlannedRun;
use crate::store::{RunRecord, RunStatus, SequenceResult};

pub struct MockExecutor {
    /// Fake epochs per run.
    pub epochs: usize,
}

impl Default for MockExecutor {
    fn default() -> Self {
        MockExecutor { epochs: 3 }
    }
}

/// A number in [0, 1) from the run id and a salt.
fn unit(run: &PlannedRun, salt: &str) -> f64 {
    let hash = blake3::hash(format!("{}:{salt}", run.id).as_bytes());
    let bits = u64::from_le_bytes(hash.as_bytes()[..8].try_into().expect("8 bytes"));
    (bits >> 11) as f64 / (1u64 << 53) as f64
}

impl Executor for MockExecutor {
    fn name(&self) -> &'static str {
        "mock"
    }

    fn execute(&self, run: &PlannedRun, context: &RunContext) -> Outcome {
        Outcome::ended(self.fabricate(run, context))
    }
}

impl MockExecutor {
    fn fabricate(&self, run: &PlannedRun, context: &RunContext) -> RunRecord {
        let failed = |message: String| {
            super::executor::failed_record(run, self.name(), RunStatus::Failed, message, 0.0)
        };
        if let Err(e) = context.store.reset_history(&run.id) {
            return failed(format!("failed to reset history: {e}"));
        }
        let mut val = 1.0 + unit(run, "val");
        for epoch in 1..=self.epochs {
            val *= 0.8;
            let line =
                serde_json::json!({ "epoch": epoch, "train_loss": val * 1.1, "val_loss": val });
            if let Err(e) = context.store.append_history(&run.id, &line) {
                return failed(format!("failed to write history: {e}"));
            }
            context.emit(RunEvent::Epoch {
                id: run.id.clone(),
                epoch,
                train_loss: val * 1.1,
                val_loss: val,
                seconds: 0.0,
            });
        }
        let dataset = &run.spec.dataset;
        let unseen = dataset.subjects - dataset.seen_subjects;
        let groups = [
            (TestGroup::Seen, 2usize),
            (TestGroup::Unseen, unseen.min(3)),
        ];
        let mut sequences = Vec::new();
        for (group, count) in groups {
            for k in 0..count {
                let salt = format!("{}{k}", group.name());
                let ate = 1.0 + 3.0 * unit(run, &format!("ate{salt}"));
                let metrics = SequenceMetrics {
                    ate,
                    t_rte: ate * (0.8 + 0.4 * unit(run, &format!("trte{salt}"))),
                    d_rte: 0.1 + 0.2 * unit(run, &format!("drte{salt}")),
                    pde: 0.02 + 0.1 * unit(run, &format!("pde{salt}")),
                    velocity_mse: 0.05 + 0.1 * unit(run, &format!("mse{salt}")),
                    rte_frames: (run.spec.eval.rte_seconds * dataset.rate_hz).round() as usize,
                    path_length_m: 50.0,
                    duration_s: dataset.duration_s,
                };
                sequences.push(SequenceResult {
                    sequence: format!("mock_{}_{k}", group.name()),
                    subject: format!("mock_{}", group.name()),
                    attachment: "handheld".into(),
                    group,
                    metrics,
                    inference_s: 0.001,
                });
            }
        }
        RunRecord {
            epochs: self.epochs,
            best_epoch: Some(self.epochs),
            best_val_loss: Some(val),
            trainable_params: Some(1000),
            sequences,
            ..RunRecord::for_run(run, self.name(), RunStatus::Completed)
        }
    }
}
