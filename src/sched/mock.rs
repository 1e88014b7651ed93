//! A mock executor: deterministic fake histories and metrics derived from the RunId, so that the
//! CLI, the scheduler and the reports are tested end to end in milliseconds. Its results say
//! `executor: mock` and are never mixed up with trained ones.

use super::{Executor, Outcome, RunContext, RunEvent};
use crate::data::TestGroup;
use crate::data::summary::DatasetSummary;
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
    /// (Long: one branch per behaviour the mock executor can be told to fake (fail, diverge,
    /// panic, time out, sleep), for the scheduler's tests.)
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
        // The synthetic source's subjects after `seen_subjects` are unseen; a file dataset has
        // an unseen group where its spec names one (unseen subjects, or split lists that may
        // hold one), as a real split of it would.
        let unseen = match dataset.root {
            None => dataset.subjects.saturating_sub(dataset.seen_subjects),
            Some(_) => {
                usize::from(!dataset.unseen_subjects.is_empty() || dataset.split_lists.is_some())
            }
        };
        // As many test sequences as the 8:1:1 split of the synthetic source would give.
        let seen_sequences = dataset.seen_subjects * dataset.sequences_per_subject;
        let groups = [
            (TestGroup::Seen, (seen_sequences / 10).max(1)),
            (TestGroup::Unseen, unseen * dataset.sequences_per_subject),
        ];
        let mut sequences = Vec::new();
        let mut trajectories = Vec::new();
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
                let name = format!("mock_{}_{k}", group.name());
                // The report draws the first sequences of each group: only those get a path.
                if k < MOCK_TRAJECTORIES_PER_GROUP {
                    trajectories.push(fake_trajectory(&name, group, ate, dataset.duration_s));
                }
                sequences.push(SequenceResult {
                    sequence: name,
                    subject: format!("mock_{}", group.name()),
                    attachment: "handheld".into(),
                    group,
                    metrics,
                    inference_s: 0.001,
                    calibration: None,
                });
            }
        }
        if let Err(e) = context.store.write_trajectories(
            &run.id,
            &crate::store::TrajectoryFile {
                sequences: trajectories,
            },
        ) {
            return failed(format!("failed to write trajectories: {e}"));
        }
        let test_count = |group| sequences.iter().filter(|s| s.group == group).count();
        let summary = DatasetSummary {
            name: crate::data::summary::dataset_name(dataset),
            format: dataset.format.name().to_string(),
            rate_hz: dataset.rate_hz,
            subjects: dataset.subjects,
            unseen_subjects: unseen,
            train_sequences: seen_sequences - 2 * test_count(TestGroup::Seen),
            val_sequences: test_count(TestGroup::Seen),
            test_seen_sequences: test_count(TestGroup::Seen),
            test_unseen_sequences: test_count(TestGroup::Unseen),
            duration_s: (dataset.subjects * dataset.sequences_per_subject) as f64
                * dataset.duration_s,
            attachments: vec!["handheld".into()],
            ground_truth: crate::data::summary::ground_truth_source(dataset.format).into(),
            orientation_train: run.spec.preprocess.orientation_train,
            orientation_test: run.spec.preprocess.orientation_test,
        };
        RunRecord {
            epochs: self.epochs,
            best_epoch: Some(self.epochs),
            best_val_loss: Some(val),
            trainable_params: Some(1000),
            sequences,
            dataset: Some(summary),
            ..RunRecord::for_run(run, self.name(), RunStatus::Completed)
        }
    }
}

/// Test sequences per group the mock draws a trajectory for.
const MOCK_TRAJECTORIES_PER_GROUP: usize = 2;

/// A loop of 24 points as the ground truth, and a copy that drifts outwards by up to `error`
/// metres as the "prediction".
fn fake_trajectory(
    name: &str,
    group: TestGroup,
    error: f64,
    duration_s: f64,
) -> crate::store::SequenceTrajectory {
    let n = 24;
    let (mut times, mut truth, mut predicted) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..n {
        let f = i as f64 / (n - 1) as f64;
        let angle = f * std::f64::consts::TAU;
        let (x, y) = (8.0 * angle.cos() - 8.0, 5.0 * angle.sin());
        times.push(f * duration_s);
        truth.push([x, y]);
        predicted.push([x * (1.0 + 0.05 * error * f), y + error * f]);
    }
    crate::store::SequenceTrajectory {
        sequence: name.to_string(),
        group,
        times,
        predicted,
        truth,
    }
}
