//! What kind of failure an error is, so that each layer's error type says it once and the exit
//! code is derived from it in one place (`commands::AppError::exit_code`).
//!
//! Each layer has its own typed error (`SpecError`, `DataError`, `PrepareError`,
//! `WeightsError`, `CheckpointError`, `TrainError`, `StoreError`, `SlurmError`, `PlotError`,
//! `ReportError`, …); each answers [`ErrorKind`] through a `kind()` method.

/// Whether the user can fix a failure by changing what they gave, or something broke.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// What the user gave is wrong: a grid, a manifest, an argument, a dataset file. Exit 2.
    Input,
    /// Something broke that the input does not explain: a disk, a library, a peer process. Exit 1.
    Broken,
}
