//! ctin-exp: experiment orchestration for ablation studies of neural inertial-navigation models.
//!
//! The pipeline, one module per stage:
//! `spec` (grid YAML → typed run specs) → `plan` (expansion, RunIds) → `sched` (executors, the
//! local scheduler) → `train` / `model` / `data` / `eval` (one run) → `store` (results on disk,
//! the commit protocol) → `analysis` (polars tables) → `report` (HTML, SVG figures).
//! `app` ties them together for the command line; `allocator` tunes the C allocator for training.

pub mod allocator;
pub mod analysis;
pub mod app;
pub mod baselines;
pub mod cli;
pub mod data;
pub mod eval;
pub mod fsio;
pub mod model;
pub mod plan;
pub mod report;
pub mod sched;
pub mod spec;
pub mod store;
pub mod train;

/// The code a result was made by, recorded in every result and printed in every report: the
/// crate version, then (built from a git checkout) `+git.<commit>`, and `.dirty` where the
/// product's files differed from that commit (see `build.rs`).
pub const CODE_VERSION: &str = env!("CTIN_EXP_CODE_VERSION");

/// A hash of the product's files (`src`, `templates`, `Cargo.*`, `build.rs`) this binary was
/// built from: results whose fingerprint differs were made by other code. `run --rerun-stale`
/// retrains them and reports warn where a table mixes them; a commit that changes only tests or
/// documentation leaves it as it is.
pub const CODE_FINGERPRINT: &str = env!("CTIN_EXP_CODE_FINGERPRINT");

/// The crate's own version (without the git part of [`CODE_VERSION`]).
pub const CRATE_VERSION: &str = env!("CARGO_PKG_VERSION");
