//! Dropout with masks drawn from the run's own random stream.
//!
//! burn's backend RNG is one global stream per process, so two runs training side by side in one
//! process would interleave their draws and neither would be reproducible. Masks drawn here from
//! a per-run generator (32 random bits per element, compared with a threshold, filled in bulk)
//! keep every run deterministic whatever runs beside it.

use burn::tensor::{Tensor, TensorData};
use rand::RngExt;
use rand::rngs::StdRng;

/// The source of training noise for one forward pass: `Train` draws masks, `Eval` draws none.
pub enum Noise<'a> {
    Train(&'a mut StdRng),
    Eval,
}

impl Noise<'_> {
    /// Inverted dropout: zero each element with probability `p`, scale the rest by 1/(1-p).
    pub fn dropout<const D: usize>(&mut self, input: Tensor<D>, p: f64) -> Tensor<D> {
        let shape = input.shape();
        let Some(mask) = self.mask(shape.num_elements(), p) else {
            return input;
        };
        let mask = Tensor::<D>::from_data(TensorData::new(mask, shape), &input.device());
        input * mask
    }

    /// The multipliers of [`Noise::dropout`] for `elements` values, row-major: 1/(1-p) with
    /// probability 1 − p, else 0; `None` where nothing is dropped (evaluation, or p ≤ 0). For the
    /// fused operations that apply the mask inside their own pass (`kernels::layer_norm`); the
    /// draws are the same as `dropout`'s on a tensor of as many elements.
    pub fn mask(&mut self, elements: usize, p: f64) -> Option<Vec<f32>> {
        let Noise::Train(rng) = self else {
            return None;
        };
        if p <= 0.0 {
            return None;
        }
        let threshold = (p * 4_294_967_296.0).min(u32::MAX as f64) as u32;
        let keep = (1.0 / (1.0 - p)) as f32;
        let mut bits = vec![0u32; elements];
        rng.fill(&mut bits[..]);
        Some(
            bits.iter()
                .map(|&b| if b >= threshold { keep } else { 0.0 })
                .collect(),
        )
    }
}
