//! Training and evaluation of one run: the local executor.

pub mod checkpoint;
pub mod early_stopping;
pub mod evaluate;
pub mod losses;
pub mod schedule;
mod shared;
mod state;
pub mod throughput;
pub mod trainer;
mod warm_start;

pub use early_stopping::{EarlyStopping, StopDecision};
pub use trainer::TrainExecutor;
