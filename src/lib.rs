//! ctin-exp: experiment orchestration for ablation studies of neural inertial-navigation models.
//!
//! The crate is built in floors, bottom first; a module imports only modules of floors below
//! its own (never a peer's, never one above), so the import graph has no cycle and each floor
//! can be read knowing only the ones under it. [`FLOORS`] is the list; `tests/floors.rs` reads
//! every `crate::` path in `src/` and fails on an upward import or a module without a floor.
//!
//! 0. `fsio` (atomic writes, file modes, sealed files), `allocator` (the C allocator's tuning),
//!    `error` (the kinds of failure every layer's error type answers)
//! 1. `spec`: the grid language → typed run configs, the metric conventions, claims as written
//! 2. `data` (sequences, sources, splits, windows, the cache), `eval` (trajectories, metrics)
//! 3. `model`: the networks (burn), their fused kernels, the checks that need their widths
//! 4. `plan`: expansion into runs and RunIds (it fingerprints datasets and checks the models'
//!    knobs, so it sits above both)
//! 5. `store`: the results directory and the commit protocol (a record names its planned run)
//! 6. `baselines`: SINS, PDR, RIDI and the null models (they produce the store's results)
//! 7. `sched`: executors and the local and Slurm schedulers
//! 8. `train`: one run's training and evaluation (the in-process executor)
//! 9. `analysis`: polars tables, the paper's numbers, statistics, claims, compare
//! 10. `estimate` (the plan's wall-time estimate, measured by training), `report` (pages, figures)
//! 11. `cli`: the command line's shape (clap)
//! 12. `commands`: what each command does, one file per command
//!
//! `main.rs` sits above all. The order departs from "spec → plan → data/model/…" where the code
//! says otherwise: expansion needs the data's fingerprints and the models' resolved widths.

/// The floors of the crate, bottom first (see the crate's documentation).
pub const FLOORS: &[&[&str]] = &[
    &["fsio", "allocator", "error"],
    &["spec"],
    &["data", "eval"],
    &["model"],
    &["plan"],
    &["store"],
    &["baselines"],
    &["sched"],
    &["train"],
    &["analysis"],
    &["estimate", "report"],
    &["cli"],
    &["commands"],
];

pub mod allocator;
pub mod analysis;
pub mod baselines;
pub mod cli;
pub mod commands;
pub mod data;
pub mod error;
pub mod estimate;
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
