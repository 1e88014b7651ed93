//! The baselines and null models: one [`Baseline`] per file of `baselines/`, listed once in
//! [`BASELINES`].
//!
//! A baseline is fitted to the run's splits (RIDI learns a regression, the mean-velocity null
//! model averages the training split, SINS and PDR have nothing to fit) and then tracks each test
//! sequence. Adding one: its file (the method, its `BASELINE`), a line here, and in `spec/` its
//! `ModelKind` variant with its facts row and its knobs under `baseline.*` (defaults in
//! `defaults.yaml`). `tests/baselines.rs` checks that every model of the facts table is either a
//! network of `model::registry` or exactly one baseline here.

use super::{null, pdr, ridi, sins};
use crate::data::windows::NoDeviceOrientation;
use crate::data::{DatasetSplits, Sequence};
use crate::spec::{ModelKind, RunSpec};
use nalgebra::UnitQuaternion;

/// Why a baseline could not fit or track; every case is the data's or the config's.
#[derive(Debug, thiserror::Error)]
pub enum BaselineError {
    #[error(transparent)]
    Orientation(#[from] NoDeviceOrientation),
    #[error("RIDI has {windows} training windows of {window} samples; expected at least 10")]
    TooFewWindows { windows: usize, window: usize },
    #[error("sequence {sequence} has {samples} samples, fewer than preprocess.window ({window})")]
    TooShort {
        sequence: String,
        samples: usize,
        window: usize,
    },
}

/// A baseline fitted to a run's splits, ready to track its test sequences.
pub trait Tracker {
    /// The 2-D trajectory of one test sequence, given the orientation the run selects for it.
    fn track(
        &self,
        spec: &RunSpec,
        sequence: &Sequence,
        orientation: &[UnitQuaternion<f64>],
    ) -> Result<Vec<[f64; 2]>, BaselineError>;
}

/// Fits a baseline to a run's splits (most have nothing to fit).
pub type Fit = fn(&RunSpec, &DatasetSplits) -> Result<Box<dyn Tracker>, BaselineError>;

/// One baseline of `baselines/`, and the `model.name`s it runs.
pub struct Baseline {
    pub kinds: &'static [ModelKind],
    pub fit: Fit,
}

/// Every baseline.
pub const BASELINES: [&Baseline; 4] = [
    &sins::BASELINE,
    &pdr::BASELINE,
    &ridi::BASELINE,
    &null::BASELINE,
];

/// The baseline that runs `kind`; `None` for the networks.
pub fn baseline(kind: ModelKind) -> Option<&'static Baseline> {
    BASELINES
        .into_iter()
        .find(|baseline| baseline.kinds.contains(&kind))
}
