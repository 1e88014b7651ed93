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
        let Noise::Train(rng) = self else {
            return input;
        };
        if p <= 0.0 {
            return input;
        }
        let shape = input.shape();
        let threshold = (p * 4_294_967_296.0).min(u32::MAX as f64) as u32;
        let keep = (1.0 / (1.0 - p)) as f32;
        let mut bits = vec![0u32; shape.num_elements()];
        rng.fill(&mut bits[..]);
        let mask: Vec<f32> = bits
            .iter()
            .map(|&b| if b >= threshold { keep } else { 0.0 })
            .collect();
        let mask = Tensor::<D>::from_data(TensorData::new(mask, shape), &input.device());
        input * mask
    }
}
