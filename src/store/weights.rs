//! The committed weights of a run, for a run that starts from them (a warm start,
//! `train.init_from`; see `plan::warm_start`).

use super::{ResultsDir, RunState, RunStatus, StoreError};
use crate::plan::RunId;
use std::path::PathBuf;

/// What a results folder holds of one run's trained weights.
#[derive(Debug)]
pub enum CommittedWeights {
    /// Committed with a model: the best epoch's weights (in the folder of the run that trained
    /// them, which for a shared training may be another run's).
    Ready { model: PathBuf },
    /// No result yet; `running` while an attempt holds it.
    NoResult { running: bool },
    /// Committed without weights to start from: why (its status and message).
    NoWeights(String),
}

impl ResultsDir {
    /// The weights `id`'s committed result evaluated, if it has any.
    pub fn committed_weights(&self, id: &RunId) -> Result<CommittedWeights, StoreError> {
        let Some(record) = self.read_result(id)? else {
            let running = matches!(self.state(id)?, RunState::Running);
            return Ok(CommittedWeights::NoResult { running });
        };
        let evaluated = matches!(record.status, RunStatus::Completed | RunStatus::TimedOut)
            && record.best_epoch.is_some();
        if !evaluated {
            let why = record.message.clone().unwrap_or_default();
            return Ok(CommittedWeights::NoWeights(format!(
                "it ended {}{}",
                record.status.name(),
                if why.is_empty() {
                    String::new()
                } else {
                    format!(" ({why})")
                }
            )));
        }
        let model = self.model_path(record.trained_in.as_ref().unwrap_or(id));
        if !model.is_file() {
            return Ok(CommittedWeights::NoWeights(format!(
                "its weights, {}, are gone",
                model.display()
            )));
        }
        Ok(CommittedWeights::Ready { model })
    }
}
