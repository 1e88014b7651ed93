//! The one integration-test binary (one link for the whole suite). Each module tests one area.

mod baselines;
mod browser;
mod claims;
mod cli;
mod common;
mod corpus;
mod data;
mod faults;
mod floors;
mod fuzz;
mod grammar;
mod guide;
mod loaders;
mod manifests;
mod metrics;
mod plan;
mod protocol;
mod report;
mod resume;
mod sched;
mod security;
mod slurm;
mod spec;
mod sweep;
mod train;
