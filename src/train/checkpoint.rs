//! Training checkpoints: everything a run needs to continue exactly where it stopped.
//!
//! A checkpoint holds the weights (batch-norm statistics included), Adam's moments, the best
//! epoch's weights, the early-stopping and learning-rate schedule state, and the position in the
//! epoch (batches done and the loss accumulated over them). Random streams need no saving: every
//! epoch's data order and every batch's augmentation and dropout are drawn from generators seeded
//! by (run seed, epoch, batch), so a resumed run draws exactly what the uninterrupted one drew.
//!
//! The file is sealed (`store::sealed`: magic, JSON header, payload, BLAKE3), written atomically,
//! and the previous one is kept: an unreadable latest checkpoint falls back to the one before.

use super::early_stopping::EarlyStopping;
use super::schedule::LrSchedule;
use crate::plan::RunId;
use crate::store::{ResultsDir, StoreError, sealed};
use serde::{Deserialize, Serialize};

const MAGIC: &[u8; 8] = b"CTINCKPT";

/// The training state beside the tensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// The run the checkpoint belongs to (a copied file of another run is refused).
    pub run_id: String,
    /// Epochs fully trained and validated.
    pub epochs_done: usize,
    /// Batches of epoch `epochs_done + 1` already trained (0 at an epoch boundary).
    pub batches_done: usize,
    /// Σ batch loss × batch windows, and the windows, over those batches.
    pub partial_loss_sum: f64,
    pub partial_windows: usize,
    pub stopper: EarlyStopping,
    pub schedule: LrSchedule,
    pub best_epoch: Option<usize>,
    pub best_val_loss: Option<f64>,
    /// Training wall time over every attempt so far (s); the wall-time budget counts it.
    pub train_seconds: f64,
    /// Byte lengths of the payload's sections: weights, optimizer, best weights (0 = none yet).
    pub sections: [usize; 3],
}

#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    pub progress: Progress,
    /// burnpack bytes of the network (`Module::into_record`).
    pub weights: Vec<u8>,
    /// burnpack bytes of the optimizer (`ModuleOptimizer::into_bytes`).
    pub optimizer: Vec<u8>,
    /// burnpack bytes of the best epoch's network; empty before the first improvement.
    pub best_weights: Vec<u8>,
}

impl Checkpoint {
    pub fn encode(&self) -> Vec<u8> {
        let mut progress = self.progress.clone();
        progress.sections = [
            self.weights.len(),
            self.optimizer.len(),
            self.best_weights.len(),
        ];
        let header = serde_json::to_vec(&progress).expect("progress always serialises");
        let mut payload =
            Vec::with_capacity(self.weights.len() + self.optimizer.len() + self.best_weights.len());
        payload.extend_from_slice(&self.weights);
        payload.extend_from_slice(&self.optimizer);
        payload.extend_from_slice(&self.best_weights);
        sealed::seal(MAGIC, &header, &payload)
    }

    pub fn decode(bytes: &[u8], run: &RunId) -> Result<Checkpoint, CheckpointError> {
        let (header, payload) = sealed::open(bytes, MAGIC)?;
        let progress: Progress = serde_json::from_slice(header)?;
        if progress.run_id != run.0 {
            return Err(CheckpointError::ForeignRun {
                found: progress.run_id,
                expected: run.0.clone(),
            });
        }
        let [weights, optimizer, best] = progress.sections;
        if weights
            .checked_add(optimizer)
            .and_then(|n| n.checked_add(best))
            != Some(payload.len())
        {
            return Err(CheckpointError::Sections);
        }
        let (weights_bytes, rest) = payload.split_at(weights);
        let (optimizer_bytes, best_bytes) = rest.split_at(optimizer);
        Ok(Checkpoint {
            weights: weights_bytes.to_vec(),
            optimizer: optimizer_bytes.to_vec(),
            best_weights: best_bytes.to_vec(),
            progress,
        })
    }
}

/// Why a checkpoint was passed over (the run then resumes from an older one, or afresh).
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error(transparent)]
    Sealed(#[from] sealed::SealError),
    #[error("header: {0}")]
    Header(#[from] serde_json::Error),
    #[error("belongs to run {found}, not {expected}")]
    ForeignRun { found: String, expected: String },
    #[error("sections do not add up to the payload")]
    Sections,
    #[error(transparent)]
    Weights(#[from] crate::model::WeightsError),
    #[error("optimizer: {0}")]
    Optimizer(String),
}

/// Writes a run's checkpoint (the previous one is kept as the fallback).
pub fn save(store: &ResultsDir, checkpoint: &Checkpoint) -> Result<(), StoreError> {
    let id = RunId(checkpoint.progress.run_id.clone());
    store.write_checkpoint(&id, &checkpoint.encode())
}

/// How far the newest readable checkpoint of a run has come: (epochs done, batches of the next
/// epoch done); `None` without one. A later position is progress.
pub fn position(store: &ResultsDir, run: &RunId) -> Option<(usize, usize)> {
    load_latest(store, run, |c| {
        Ok((c.progress.epochs_done, c.progress.batches_done))
    })
    .0
}

/// The newest readable checkpoint of a run, and a note for each unreadable one passed over.
/// `accept` does the checks only the caller can (that the weights load into the network);
/// a checkpoint it rejects is passed over like a corrupt one.
pub fn load_latest<T>(
    store: &ResultsDir,
    run: &RunId,
    mut accept: impl FnMut(Checkpoint) -> Result<T, CheckpointError>,
) -> (Option<T>, Vec<String>) {
    let mut notes = Vec::new();
    for path in [
        store.checkpoint_path(run),
        store.previous_checkpoint_path(run),
    ] {
        let bytes = match std::fs::read(&path) {
            Ok(bytes) => bytes,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => {
                notes.push(format!("{}: unreadable ({e}); passed over", path.display()));
                continue;
            }
        };
        match Checkpoint::decode(&bytes, run).and_then(&mut accept) {
            Ok(state) => return (Some(state), notes),
            Err(why) => notes.push(format!("{}: {why}; passed over", path.display())),
        }
    }
    (None, notes)
}
