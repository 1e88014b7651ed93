//! Test-time perturbations of the IMU (`eval.perturb.*`, robustness curves): what a worse
//! sensor would have read on the same walk. Only the test sequences are perturbed, after the
//! split, in the device frame, before any frame rotation; their timestamps, ground truth and
//! orientations (the device's estimate included) stay as recorded, so a curve measures how a
//! model copes with its input, not how a device filter would.
//!
//! The draws are seeded by the run's seed and the sequence's name: the same run perturbs the
//! same sequence the same way whatever the order or the other sequences, and two methods at
//! one setting see the same perturbed samples.

use super::split::TestGroup;
use crate::data::sequence::Sequence;
use crate::spec::PerturbSpec;
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};

/// Perturbs every test sequence as `perturb` says (nothing at all when it is empty).
pub fn perturb_tests(perturb: &PerturbSpec, seed: u64, tests: &mut [(TestGroup, Sequence)]) {
    if perturb.is_none() {
        return;
    }
    for (_, sequence) in tests {
        perturb_sequence(perturb, seed, sequence);
    }
}

/// One sequence: dropped samples held first (a logger repeats what it last received, noise
/// and bias included), then the bias and the white noise of the sensor added.
pub fn perturb_sequence(perturb: &PerturbSpec, seed: u64, sequence: &mut Sequence) {
    let hash = blake3::hash(format!("perturb {seed} {}", sequence.name).as_bytes());
    let mut rng = StdRng::from_seed(*hash.as_bytes());
    if perturb.dropped_share > 0.0 {
        // The first sample is always received: there is nothing before it to hold.
        for i in 1..sequence.len() {
            if rng.random::<f64>() < perturb.dropped_share {
                sequence.gyro[i] = sequence.gyro[i - 1];
                sequence.acc[i] = sequence.acc[i - 1];
            }
        }
    }
    let gyro_noise = Normal::new(0.0, perturb.gyro_noise_rad_s).expect("a checked deviation");
    let acc_noise = Normal::new(0.0, perturb.acc_noise_m_s2).expect("a checked deviation");
    let gyro_bias = Vector3::repeat(perturb.gyro_bias_rad_s);
    let acc_bias = Vector3::repeat(perturb.acc_bias_m_s2);
    for (gyro, acc) in sequence.gyro.iter_mut().zip(sequence.acc.iter_mut()) {
        *gyro += gyro_bias;
        *acc += acc_bias;
        if perturb.gyro_noise_rad_s > 0.0 {
            *gyro += Vector3::from_fn(|_, _| gyro_noise.sample(&mut rng));
        }
        if perturb.acc_noise_m_s2 > 0.0 {
            *acc += Vector3::from_fn(|_, _| acc_noise.sample(&mut rng));
        }
    }
}
