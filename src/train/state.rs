//! What a training run carries from epoch to epoch, what its checkpoints hold, and resuming it
//! from the newest usable checkpoint.

use super::EarlyStopping;
use super::checkpoint::{self, Checkpoint, CheckpointError, Progress};
use super::schedule::LrSchedule;
use super::trainer::TrainError;
use crate::model::{Network, load_network, network_bytes};
use crate::plan::PlannedRun;
use crate::sched::{RunContext, RunEvent};
use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::tensor::Bytes;

/// What a run carries from epoch to epoch, and what its checkpoints hold.
pub(super) struct Training {
    pub(super) network: Network,
    pub(super) optimizer: ModuleOptimizer,
    pub(super) stopper: EarlyStopping,
    pub(super) schedule: LrSchedule,
    /// The best epoch's weights (on the plain device), its epoch and validation loss.
    pub(super) best: Option<(Network, usize, f64)>,
    pub(super) epochs_done: usize,
    /// Training wall time of earlier attempts (s).
    pub(super) earlier_seconds: f64,
}

/// Where in an epoch a resumed run starts.
#[derive(Default)]
pub(super) struct EpochStart {
    pub(super) batch: usize,
    pub(super) loss_sum: f64,
    pub(super) windows: usize,
}

impl Training {
    pub(super) fn checkpoint(
        &self,
        run: &PlannedRun,
        context: &RunContext,
        at: &EpochStart,
        train_seconds: f64,
    ) -> Result<(), TrainError> {
        let best_weights = match &self.best {
            Some((network, ..)) => network_bytes(network)?,
            None => Vec::new(),
        };
        let optimizer = self
            .optimizer
            .into_bytes()
            .map_err(|e| TrainError::Optimizer(e.to_string()))?
            .to_vec();
        let checkpoint = Checkpoint {
            progress: Progress {
                run_id: run.id.0.clone(),
                epochs_done: self.epochs_done,
                batches_done: at.batch,
                partial_loss_sum: at.loss_sum,
                partial_windows: at.windows,
                stopper: self.stopper.clone(),
                schedule: self.schedule.clone(),
                best_epoch: self.best.as_ref().map(|b| b.1),
                best_val_loss: self.best.as_ref().map(|b| b.2),
                train_seconds,
                sections: [0; 3],
            },
            weights: network_bytes(&self.network)?,
            optimizer,
            best_weights,
        };
        Ok(checkpoint::save(context.store, &checkpoint)?)
    }
}

/// Restores a run's newest usable checkpoint into `fresh` (a newly initialised run), or returns
/// `fresh` as it is. `template` builds a network like `fresh`'s for each set of weights a
/// checkpoint holds (see [`load_network`]). Notes on unusable checkpoints go to the run's events.
pub(super) fn resume(
    run: &PlannedRun,
    context: &RunContext,
    fresh: Training,
    template: impl Fn() -> Network,
) -> Result<(Training, EpochStart), TrainError> {
    let (restored, notes) = checkpoint::load_latest(context.store, &run.id, |c| {
        let network = load_network(template(), &c.weights)?;
        let optimizer = fresh
            .optimizer
            .clone()
            .from_bytes(Bytes::from_bytes_vec(c.optimizer.clone()))
            .map_err(|e| CheckpointError::Optimizer(e.to_string()))?;
        let best = match (c.progress.best_epoch, c.progress.best_val_loss) {
            (Some(epoch), Some(loss)) if !c.best_weights.is_empty() => Some((
                load_network(template(), &c.best_weights)?.valid(),
                epoch,
                loss,
            )),
            _ => None,
        };
        Ok((c.progress, network, optimizer, best))
    });
    for note in notes {
        context.emit(RunEvent::Note {
            id: run.id.clone(),
            message: format!("checkpoint {note}"),
        });
    }
    let Some((progress, network, optimizer, best)) = restored else {
        context.store.reset_history(&run.id)?;
        return Ok((fresh, EpochStart::default()));
    };
    // The history holds what the checkpoint holds; epochs trained after it are trained again.
    context
        .store
        .truncate_history(&run.id, progress.epochs_done)?;
    context.emit(RunEvent::Note {
        id: run.id.clone(),
        message: format!(
            "resumed from its checkpoint after epoch {}, batch {}",
            progress.epochs_done, progress.batches_done
        ),
    });
    let start = EpochStart {
        batch: progress.batches_done,
        loss_sum: progress.partial_loss_sum,
        windows: progress.partial_windows,
    };
    Ok((
        Training {
            network,
            optimizer,
            stopper: progress.stopper,
            schedule: progress.schedule,
            best,
            epochs_done: progress.epochs_done,
            earlier_seconds: progress.train_seconds,
        },
        start,
    ))
}
