//! The one integration-test binary (one link for the whole suite). Each module tests one area.

mod baselines;
mod cli;
mod common;
mod data;
mod loaders;
mod manifests;
mod metrics;
mod plan;
mod resume;
mod sched;
mod slurm;
mod spec;
mod sweep;
mod train;
