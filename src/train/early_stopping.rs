//! Early stopping on the validation loss (the paper: patience 30).

use serde::{Deserialize, Serialize};

/// What to do after an epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopDecision {
    /// The loss improved on the best by more than `min_delta`: keep these weights.
    Improved,
    /// No improvement, patience not yet exhausted (or still within the warm-up).
    Continue,
    /// `patience` epochs in a row without improvement, after the warm-up: stop.
    Stop,
}

/// Stops after `patience` consecutive epochs whose loss is not below `best − min_delta`, but
/// never within the first `min_epochs` epochs. The first finite loss always improves. Plain data,
/// so a checkpoint carries it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EarlyStopping {
    pub patience: usize,
    pub min_delta: f64,
    pub min_epochs: usize,
    best: Option<f64>,
    epochs_without_improvement: usize,
    epochs: usize,
}

impl EarlyStopping {
    pub fn new(patience: usize, min_delta: f64) -> Self {
        EarlyStopping {
            patience,
            min_delta,
            min_epochs: 0,
            best: None,
            epochs_without_improvement: 0,
            epochs: 0,
        }
    }

    /// No stop before epoch `min_epochs` (a warm-up during which the loss may rise).
    pub fn with_min_epochs(mut self, min_epochs: usize) -> Self {
        self.min_epochs = min_epochs;
        self
    }

    /// The best loss so far (+∞ before the first finite one).
    pub fn best(&self) -> f64 {
        self.best.unwrap_or(f64::INFINITY)
    }

    pub fn update(&mut self, loss: f64) -> StopDecision {
        self.epochs += 1;
        let improved =
            loss.is_finite() && self.best.is_none_or(|best| loss < best - self.min_delta);
        if improved {
            self.best = Some(loss);
            self.epochs_without_improvement = 0;
            return StopDecision::Improved;
        }
        self.epochs_without_improvement += 1;
        if self.epochs_without_improvement >= self.patience && self.epochs >= self.min_epochs {
            StopDecision::Stop
        } else {
            StopDecision::Continue
        }
    }
}
