//! Models: one file per architecture, each a `#[derive(Module)]` struct with a config and
//! `init(&device)`, and shape comments on `forward`.
//!
//! Every network maps a window `[B, 6, W]` (gyro ‖ acc, navigation frame, channels first) to
//! velocities `[B, 2, T]`: `T = 1` for networks that predict one velocity per window (R-ResNet),
//! `T = W` for those that predict one per sample (R-TCN, R-LSTM, CTIN).
//!
//! Convolutions are called through [`batched_conv::conv1d`], not `Conv1d::forward`: in training
//! it is one product over the whole batch (R-ResNet and R-TCN train 1.3–2× faster with it), its
//! taps gathered by one parallel autodiff node. R-ResNet keeps its activations channels-last
//! (`batched_conv::conv1d_rows`) and normalises them with [`batch_norm`]'s fused batch norm +
//! shortcut + ReLU, which runs on every thread of the run (burn's runs element-wise work on one).
//! Attention goes through [`fused_attention`] (`attention`, or `multi_head_attention` for burn's
//! `MultiHeadAttention`), not burn's forward: one autodiff node with its own backward pass in
//! place of burn's chain of full-size element-wise nodes over the scores.
//! CTIN's residual adds, with the dropout of their branch, and the layer norms after them are
//! one node each ([`layer_norm`]), parallel over the rows, where burn's autodiff ran nine
//! element-wise nodes per norm on one thread.
//! Their element-wise loops use [`vector`]'s kernels, run through its AVX-512 / AVX2 + FMA
//! dispatch.
//! Training processes also set the C allocator up with `crate::allocator` (kept freed memory).

pub mod attention;
pub mod checks;
pub mod ctin;
// The fused operations the architectures are built from, apart from the architectures; their
// old paths (`model::batched_conv`, …) stay valid.
pub mod kernels;
pub use kernels::{
    batch_norm, batched_conv, flex_buffers, fused_attention, layer_norm, recurrent, vector,
};
pub mod dropout;
pub mod flops;
pub mod lstm;
pub mod registry;
pub mod resnet1d;
pub mod tcn;
pub mod weight_norm;
pub mod weights;

pub use dropout::Noise;
pub use weights::{WeightsError, init_network, load_network, network_bytes, trainable_params};

use crate::data::windows::{CHANNELS, TargetKind};
use crate::spec::{ModelKind, ModelSpec};
use burn::module::{Module, ModuleVisitor, Param};
use burn::nn::PaddingConfig1d;
use burn::nn::conv::{Conv1d, Conv1dConfig};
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
/// is built through [`registry::Architecture::init`], so nothing draws from the generator
/// outside the lock.
static INIT_LOCK: Mutex<()> = Mutex::new(());

/// Forces lazily initialised parameters to be drawn now (under [`INIT_LOCK`]).
struct Materialize;

impl ModuleVisitor for Materialize {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let _ = param.val();
    }
}

/// Builds a module with `build` under [`INIT_LOCK`], burn's generator seeded with `seed`, and
/// materialises its parameters there: its initial weights are a function of `seed` alone, even
/// beside other threads drawing from the generator.
pub fn init_seeded<M: Module>(seed: u64, build: impl FnOnce() -> M) -> M {
    let _guard = INIT_LOCK
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    Device::flex().seed(seed);
    let module = build();
    module.visit(&mut Materialize);
    module
}

impl Network {
    /// Builds the network a run spec names, for windows of `window` samples, its initial weights
    /// drawn from `seed` alone; a baseline or null model has none.
    pub fn init(
        spec: &ModelSpec,
        window: usize,
        seed: u64,
        device: &Device,
    ) -> Result<Network, NotANetwork> {
        let architecture = registry::architecture(spec.name).ok_or(NotANetwork(spec.name))?;
        Ok(architecture.init(spec, window, seed, device))
    }

    /// FLOPs of one window's forward pass of the network a spec names (see [`flops`]), from its
    /// configuration alone; `None` for the non-learned baselines.
    pub fn flops(spec: &ModelSpec, window: usize) -> Option<u64> {
        registry::architecture(spec.name).map(|architecture| (architecture.flops)(spec, window))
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
    pub fn predict(&self, input: Tensor<3>, noise: &mut Noise) -> Prediction {
        match self {
            Network::Ctin(net) => {
                let (velocity, log_sigma) = net.forward_with_uncertainty(input, noise);
                Prediction {
                    velocity,
                    log_sigma: Some(log_sigma),
                    log_variances: Some(net.loss_log_variances()),
                }
            }
            other => Prediction {
                velocity: other.forward(input, noise),
                log_sigma: None,
                log_variances: None,
            },
        }
    }

    /// The learned loss weights [s_v, s_c] of `ivl_cnl` (raw, before the loss clamps them),
    /// where the network has them (CTIN).
    pub fn loss_log_variances(&self) -> Option<Tensor<1>> {
        match self {
            Network::Ctin(net) => Some(net.loss_log_variances()),
            _ => None,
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
    // RIDI's regression is fitted to windows, one velocity each, batched as a per-window
    // network's targets.
    if kind.predicts_per_window() || kind == ModelKind::Ridi {
        TargetKind::Window
    } else {
        TargetKind::PerSample
    }
}

/// A 1-D convolution with "same" padding for odd kernels.
pub(crate) fn same_conv(
    cin: usize,
    cout: usize,
    kernel: usize,
    groups: usize,
    device: &Device,
) -> Conv1d {
    Conv1dConfig::new(cin, cout, kernel)
        .with_groups(groups)
        .with_padding(PaddingConfig1d::Explicit(kernel / 2, kernel / 2))
        .init(device)
}

/// A `model.name` that names a baseline or null model where a network was needed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{} is not a network: it runs as a baseline, without weights", .0.name())]
pub struct NotANetwork(pub ModelKind);

/// What a network gave for a batch: velocities, and where it has the heads, log σ and the
/// learned loss weights.
pub struct Prediction {
    pub velocity: Tensor<3>,
    pub log_sigma: Option<Tensor<3>>,
    pub log_variances: Option<Tensor<1>>,
}
