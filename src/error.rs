//! What kind of failure an error is, so that each layer's error type says it once and the exit
//! code is derived from it in one place (`commands::AppError::exit_code`).
//!
//! Each layer has its own typed error. Those that can end a command (`SpecError`, `StoreError`,
//! `ReportError`, `SlurmError`) answer [`ErrorKind`] through a `kind()` method. Those of one run
//! (`PrepareError`, `BaselineError`, `WeightsError`, `CheckpointError`, `TrainError`, …) end
//! the run, not the command: the run is committed as failed with the error's message, and the
//! sweep's exit code (3) says so.

/// Whether the user can fix a failure by changing what they gave, or something broke.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// What the user gave is wrong: a grid, a manifest, an argument, a dataset file. Exit 2.
    Input,
    /// Something broke that the input does not explain: a disk, a library, a peer process. Exit 1.
    Broken,
}
