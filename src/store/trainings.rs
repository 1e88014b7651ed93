//! `trainings/<training id>/`: one network training shared by every run that differs from
//! another only in evaluation keys (`spec::evaluation`). The training itself (its history,
//! checkpoints and `model.bpk`) lives in the folder of its home run, the first run that began
//! to train it; this folder holds only what the runs agree on: who trains it now (a lock), where
//! it lives (`home`), and that it has finished (`trained.json`, written once).

use super::atomic::write_new_atomic;
use super::{ResultsDir, StoreError, TrainingRecord, io_error, read_json_if_present};
use crate::plan::RunId;
use std::fs::{self, File};
use std::io;
use std::path::PathBuf;

/// Held by the one attempt that trains a shared training; released on drop or by the kernel
/// when that process dies, so a waiting run takes the training over where it stopped.
#[derive(Debug)]
pub struct TrainingLock {
    _file: File,
}

impl ResultsDir {
    /// The folder of one shared training.
    pub fn training_dir(&self, training: &RunId) -> PathBuf {
        self.root().join("trainings").join(&training.0)
    }

    /// Creates the training's folder (refusing a symbolic link where a folder belongs, as run
    /// folders do) and returns it.
    fn prepare_training_dir(&self, training: &RunId) -> Result<PathBuf, StoreError> {
        let dir = self.training_dir(training);
        super::create_own_folders(&[&self.root().join("trainings"), &dir])?;
        Ok(dir)
    }

    /// Takes the training's lock, or `None` while another attempt holds it.
    pub fn try_lock_training(&self, training: &RunId) -> Result<Option<TrainingLock>, StoreError> {
        let path = self.prepare_training_dir(training)?.join("training.lock");
        Ok(super::try_lock(&path, "open the training lock")?
            .map(|file| TrainingLock { _file: file }))
    }

    /// The training's home run: the one recorded, else `candidate`, recorded now (the first
    /// writer wins; called under the training's lock).
    pub fn claim_training_home(
        &self,
        training: &RunId,
        candidate: &RunId,
    ) -> Result<RunId, StoreError> {
        let path = self.prepare_training_dir(training)?.join("home");
        let read = |path: &PathBuf| -> Result<Option<RunId>, StoreError> {
            match fs::read_to_string(path) {
                Ok(text) if RunId::is_valid(text.trim()) => Ok(Some(RunId(text.trim().into()))),
                Ok(text) => Err(StoreError::Corrupt {
                    path: path.clone(),
                    message: format!("expected a run id (16 lowercase hex digits), got {text:?}"),
                }),
                Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(None),
                Err(e) => Err(io_error("read", path)(e)),
            }
        };
        if let Some(home) = read(&path)? {
            return Ok(home);
        }
        write_new_atomic(&path, candidate.0.as_bytes()).map_err(StoreError::from)?;
        Ok(read(&path)?.unwrap_or_else(|| candidate.clone()))
    }

    /// The training's home run, if one began to train it.
    pub fn training_home(&self, training: &RunId) -> Option<RunId> {
        let text = fs::read_to_string(self.training_dir(training).join("home")).ok()?;
        RunId::is_valid(text.trim()).then(|| RunId(text.trim().into()))
    }

    /// The finished training, if it has finished.
    pub fn read_training(&self, training: &RunId) -> Result<Option<TrainingRecord>, StoreError> {
        read_json_if_present(self.training_dir(training).join("trained.json"))
    }

    /// Records the training as finished, once: false (nothing written) if it already was.
    pub fn commit_training(&self, record: &TrainingRecord) -> Result<bool, StoreError> {
        let path = self
            .prepare_training_dir(&record.training)?
            .join("trained.json");
        let json = serde_json::to_vec_pretty(record).expect("a record always serialises");
        write_new_atomic(&path, &json).map_err(StoreError::from)
    }

    /// Moves a finished training's record aside (`superseded/trained-N.json`), so the next run
    /// of it trains again (`run --force`, `--rerun-failed`, `--rerun-stale`). The results that
    /// evaluated it keep their own records. Returns false if it had none.
    ///
    /// Its home is let go too, with the home's checkpoints: the next training starts afresh,
    /// in the folder of whichever run begins it.
    pub fn retire_training(&self, training: &RunId) -> Result<bool, StoreError> {
        let dir = self.training_dir(training);
        let retired = super::retire_file(
            &dir.join("trained.json"),
            &dir.join("superseded"),
            "trained",
        )?;
        if retired {
            if let Some(home) = self.training_home(training) {
                self.remove_checkpoints(&home)?;
            }
            super::remove_if_present(&dir.join("home"))?;
        }
        Ok(retired)
    }
}
