//! R-LSTM: RoNIN's LSTM baseline (Sachini/ronin `source/model_temporal.py`, the plain variant of
//! the paper's Table 3), one velocity per sample.
//!
//! A stack of unidirectional LSTM layers over the window, then two per-sample linear layers
//! (hidden → 10 → 2) with no activation between them, as the reference describes. burn's LSTM
//! gates have a bias on both the input and the hidden transform, like PyTorch's, so the `paper`
//! preset has PyTorch's parameter count: 205,832.

use super::Network;
use super::kernels::matmul::linear;
use super::registry::Architecture;
use super::{Noise, flops};
use crate::data::windows::CHANNELS;
use crate::spec::ModelKind;
use crate::spec::{ModelSpec, SizePreset};
use burn::module::Module;
use burn::nn::{Linear, LinearConfig, Lstm, LstmConfig};
use burn::tensor::{Device, Tensor};

#[derive(Debug, Clone, PartialEq)]
pub struct RLstmConfig {
    /// Hidden units per LSTM layer (RoNIN: 100).
    pub hidden: usize,
    /// Stacked LSTM layers (RoNIN: 3).
    pub layers: usize,
    /// Width of the first linear layer of the head (RoNIN: 10).
    pub head: usize,
    /// Dropout between LSTM layers (RoNIN: none).
    pub dropout: f64,
}

impl RLstmConfig {
    /// `paper`: RoNIN's 3 × 100; `cpu`: 2 × 64; `tiny`: 1 × 16 (tests).
    pub fn preset(preset: SizePreset, dropout: Option<f64>) -> Self {
        let (hidden, layers) = match preset {
            SizePreset::Paper => (100, 3),
            SizePreset::Cpu => (64, 2),
            SizePreset::Tiny => (16, 1),
        };
        RLstmConfig {
            hidden,
            layers,
            head: 10,
            dropout: dropout.unwrap_or(0.0),
        }
    }

    /// The preset a run spec names, with its `model.r_lstm.*` knobs applied.
    pub fn from_spec(spec: &ModelSpec) -> Self {
        let preset = Self::preset(spec.preset, spec.dropout);
        RLstmConfig {
            hidden: spec.r_lstm.hidden.unwrap_or(preset.hidden),
            layers: spec.r_lstm.layers.unwrap_or(preset.layers),
            ..preset
        }
    }

    /// Multiply-adds × 2 of one window's forward pass (see [`flops`] for what is counted).
    pub fn flops(&self, window: usize) -> u64 {
        let recurrent: u64 = (0..self.layers)
            .map(|i| {
                let input = if i == 0 { CHANNELS } else { self.hidden };
                flops::lstm(input, self.hidden, window)
            })
            .sum();
        recurrent
            + flops::linear(self.hidden, self.head, window)
            + flops::linear(self.head, 2, window)
    }

    pub fn init(&self, device: &Device) -> RLstm {
        let layers = (0..self.layers)
            .map(|i| {
                let input = if i == 0 { CHANNELS } else { self.hidden };
                LstmConfig::new(input, self.hidden, true).init(device)
            })
            .collect();
        RLstm {
            layers,
            linear1: LinearConfig::new(self.hidden, self.head).init(device),
            linear2: LinearConfig::new(self.head, 2).init(device),
            dropout: self.dropout,
        }
    }
}

#[derive(Module, Debug)]
pub struct RLstm {
    layers: Vec<Lstm>,
    linear1: Linear,
    linear2: Linear,
    dropout: f64,
}

impl RLstm {
    /// `[B, 6, W]` → `[B, 2, W]`
    pub fn forward(&self, x: Tensor<3>, noise: &mut Noise) -> Tensor<3> {
        let mut x = x.swap_dims(1, 2); // [B, W, 6]
        for (i, layer) in self.layers.iter().enumerate() {
            if i > 0 {
                x = noise.dropout(x, self.dropout);
            }
            x = super::recurrent::lstm_forward(layer, x); // [B, W, hidden]
        }
        let x = linear(&self.linear2, linear(&self.linear1, x)); // [B, W, 2]
        x.swap_dims(1, 2) // [B, 2, W]
    }
}

/// R-LSTM (see `model::registry`).
pub const ARCHITECTURE: Architecture = Architecture {
    kinds: &[ModelKind::RLstm],
    build: |spec, _window, device| Network::Lstm(RLstmConfig::from_spec(spec).init(device)),
    flops: |spec, window| RLstmConfig::from_spec(spec).flops(window),
    // Its knobs do not constrain one another; each knob's range is the schema's
    // (`spec::schema`).
    check_knobs: |_, _| Ok(()),
};
