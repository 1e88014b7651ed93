//! Models: one file per architecture, each a `#[derive(Module)]` struct with a config and
//! `init(&device)`, and shape comments on `forward`.
//!
//! Every network maps a window `[B, 6, W]` (gyro ‖ acc, navigation frame, channels first) to
//! velocities `[B, 2, T]`: `T = 1` for networks that predict one velocity per window (R-ResNet),
//! `T = W` for those that predict one per sample (R-TCN, R-LSTM, CTIN).

pub mod ctin;
pub mod dropout;
pub mod lstm;
pub mod resnet1d;
pub mod tcn;

pub use dropout::Noise;

use crate::data::windows::{CHANNELS, TargetKind};
use crate::spec::{ModelKind, ModelSpec};
use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor};
use std::sync::Mutex;

/// Any of the architectures, behind one type so the training loop is written once.
// A handful of these exist per run, so the variants' size difference costs nothing; boxing would
// need a `Module` impl for `Box`.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum Network {
    ResNet(resnet1d::ResNet1d),
    Tcn(tcn::Tcn),
    Lstm(lstm::RLstm),
    Ctin(ctin::Ctin),
}

/// burn's flex backend draws parameter initialisations from one process-wide generator. Seeding
/// it and materialising every parameter under this lock makes a network's initial weights a
/// function of its seed alone, even with other networks initialising beside it. Every network
/// is built through [`Network::init`], so nothing draws from the generator outside the lock.
static INIT_LOCK: Mutex<()> = Mutex::new(());

/// Forces lazily initialised parameters to be drawn now (under [`INIT_LOCK`]).
struct Materialize;

impl ModuleVisitor for Materialize {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let _ = param.val();
    }
}

impl Network {
    /// Builds the network a run spec names, for windows of `window` samples, its initial weights
    /// drawn from `seed` alone.
    pub fn init(spec: &ModelSpec, window: usize, seed: u64, device: &Device) -> Network {
        let _guard = INIT_LOCK
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        Device::flex().seed(seed);
        let network = Self::build(spec, window, device);
        network.visit(&mut Materialize);
        network
    }

    fn build(spec: &ModelSpec, window: usize, device: &Device) -> Network {
        match spec.name {
            ModelKind::RResnet => {
                let config = resnet1d::ResNet1dConfig::preset(spec.preset, window, spec.dropout);
                Network::ResNet(config.init(device))
            }
            ModelKind::RTcn => {
                let config = tcn::TcnConfig::preset(spec.preset, spec.dropout);
                Network::Tcn(config.init(device))
            }
            ModelKind::RLstm => {
                let config = lstm::RLstmConfig::preset(spec.preset, spec.dropout);
                Network::Lstm(config.init(device))
            }
            ModelKind::Ctin | ModelKind::CtinConv => {
                let attention = spec.name == ModelKind::Ctin;
                let config = ctin::CtinConfig::preset(spec.preset, window, attention, spec.dropout);
                Network::Ctin(config.init(device))
            }
            ModelKind::Sins | ModelKind::Pdr | ModelKind::Ridi => unreachable!(
                "{} is a non-learned baseline: the trainer runs it without a network",
                spec.name.name()
            ),
        }
    }

    /// `[B, 6, W]` → `[B, 2, T]`. `noise` draws dropout masks while training; `None` evaluates.
    pub fn forward(&self, input: Tensor<3>, noise: &mut Noise) -> Tensor<3> {
        debug_assert_eq!(input.dims()[1], CHANNELS);
        match self {
            Network::ResNet(net) => {
                let batch = input.dims()[0];
                net.forward(input, noise).reshape([batch, 2, 1])
            }
            Network::Tcn(net) => net.forward(input, noise),
            Network::Lstm(net) => net.forward(input, noise),
            Network::Ctin(net) => net.forward(input, noise),
        }
    }

    /// [`Network::forward`], with the uncertainty head's log σ `[B, 2, T]` and the learned loss
    /// weights where the network has them (CTIN).
    pub fn predict(&self, input: Tensor<3>, noise: &mut Noise) -> crate::train::losses::Prediction {
        match self {
            Network::Ctin(net) => {
                let (velocity, log_sigma) = net.forward_with_uncertainty(input, noise);
                crate::train::losses::Prediction {
                    velocity,
                    log_sigma: Some(log_sigma),
                    log_variances: Some(net.loss_log_variances()),
                }
            }
            other => crate::train::losses::Prediction {
                velocity: other.forward(input, noise),
                log_sigma: None,
                log_variances: None,
            },
        }
    }

    pub fn target_kind(&self) -> TargetKind {
        match self {
            Network::ResNet(_) => TargetKind::Window,
            Network::Tcn(_) | Network::Lstm(_) | Network::Ctin(_) => TargetKind::PerSample,
        }
    }
}

/// What a model predicts per window, known before building it (for batching).
pub fn target_kind(kind: ModelKind) -> TargetKind {
    match kind {
        ModelKind::RResnet | ModelKind::Ridi => TargetKind::Window,
        ModelKind::RTcn
        | ModelKind::RLstm
        | ModelKind::Ctin
        | ModelKind::CtinConv
        | ModelKind::Sins
        | ModelKind::Pdr => TargetKind::PerSample,
    }
}
