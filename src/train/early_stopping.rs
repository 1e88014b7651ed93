//! Early stopping on the validation loss (the paper: patience 30).

/// What to do after an epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopDecision {
    /// The loss improved on the best by more than `min_delta`: keep these weights.
    Improved,
    /// No improvement, patience not yet exhausted.
    Continue,
    /// `patience` epochs in a row without improvement: stop.
    Stop,
}

/// Stops after `patience` consecutive epochs whose loss is not below `best − min_delta`.
/// The first epoch always improves (on +∞).
#[derive(Debug, Clone)]
pub struct EarlyStopping {
    pub patience: usize,
    pub min_delta: f64,
    best: f64,
    epochs_without_improvement: usize,
}

impl EarlyStopping {
    pub fn new(patience: usize, min_delta: f64) -> Self {
        EarlyStopping {
            patience,
            min_delta,
            best: f64::INFINITY,
            epochs_without_improvement: 0,
        }
    }

    pub fn best(&self) -> f64 {
        self.best
    }

    pub fn update(&mut self, loss: f64) -> StopDecision {
        if loss < self.best - self.min_delta {
            self.best = loss;
            self.epochs_without_improvement = 0;
            return StopDecision::Improved;
        }
        self.epochs_without_improvement += 1;
        if self.epochs_without_improvement >= self.patience {
            StopDecision::Stop
        } else {
            StopDecision::Continue
        }
    }
}
