//! The networks: one [`Architecture`] per file of `model/`, listed once in [`ARCHITECTURES`].
//!
//! An architecture says which `model.name`s it builds, how (from the run's `model.*` spec and the
//! window length), what one window's forward pass costs, and which knob values it refuses at
//! plan time. What the rest of the crate knows of a model before building it (its spelling,
//! display name, family, per-window or per-sample output, uncertainty head) is written once in
//! `spec::ModelKind::facts`; the widths of each preset in the architecture's own config.
//!
//! Adding a network: its file here (the module, its config with `from_spec` and `flops`, its
//! `ARCHITECTURE`), a line in [`ARCHITECTURES`], a variant of [`Network`] with its arm in
//! [`Network::forward`], and in `spec/` its `ModelKind` variant with its facts row and its knobs
//! (with their defaults in `defaults.yaml`). `tests/models.rs` checks that every network of the
//! facts table has exactly one architecture here.

use super::{Network, ctin, init_seeded, lstm, resnet1d, tcn};
use crate::spec::{ModelKind, ModelSpec, RangeError};
use burn::tensor::Device;

/// One architecture of `model/`, and the networks it builds.
pub struct Architecture {
    /// The `model.name`s it builds (CTIN's file builds `ctin` and `ctin_conv`).
    pub kinds: &'static [ModelKind],
    /// The network for windows of the given length, from the run's model spec.
    pub build: fn(&ModelSpec, usize, &Device) -> Network,
    /// Multiply-adds × 2 of one window's forward pass (see `model::flops`).
    pub flops: fn(&ModelSpec, usize) -> u64,
    /// Plan-time checks of the knobs on the widths they resolve to: what would otherwise fail
    /// inside burn at the first forward pass, with the key path and what was expected.
    pub check_knobs: fn(&ModelSpec, usize) -> Result<(), RangeError>,
}

/// Every architecture.
pub const ARCHITECTURES: [&Architecture; 4] = [
    &resnet1d::ARCHITECTURE,
    &tcn::ARCHITECTURE,
    &lstm::ARCHITECTURE,
    &ctin::ARCHITECTURE,
];

/// The architecture that builds `kind`; `None` for the baselines and null models.
pub fn architecture(kind: ModelKind) -> Option<&'static Architecture> {
    ARCHITECTURES
        .into_iter()
        .find(|architecture| architecture.kinds.contains(&kind))
}

impl Architecture {
    /// The network a run spec names, for windows of `window` samples, its initial weights drawn
    /// from `seed` alone (see [`init_seeded`]).
    pub fn init(&self, spec: &ModelSpec, window: usize, seed: u64, device: &Device) -> Network {
        init_seeded(seed, || (self.build)(spec, window, device))
    }
}

/// A knob check's refusal at `model.<path>`.
pub(crate) fn knob_error(path: &str, message: String) -> RangeError {
    RangeError {
        path: format!("model.{path}"),
        message,
    }
}
