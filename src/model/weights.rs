//! A network's weights: building one for a run, counting what it trains, and the burnpack bytes
//! that checkpoints and `model.bpk` hold.

use super::{Network, NotANetwork};
use crate::spec::RunSpec;
use burn::module::{Module, ModuleVisitor, Param};
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device, Tensor};

/// Weights that could not be written or read back.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    #[error("failed to serialise the weights: {0}")]
    Serialise(String),
    #[error("weights: {0}")]
    Decode(String),
    #[error("weights do not fit the network: {0}")]
    Mismatch(String),
}

/// Builds the network for a spec with deterministic initial weights; a baseline has none.
pub fn init_network(spec: &RunSpec, device: &Device) -> Result<Network, NotANetwork> {
    Network::init(&spec.model, spec.preprocess.window, spec.seed, device)
}

/// Counts parameters that receive gradients (batch-norm running statistics are not parameters).
/// `network` must live on an autodiff device: on a plain one nothing requires a gradient.
pub fn trainable_params(network: &Network) -> usize {
    struct Count(usize);
    impl ModuleVisitor for Count {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if param.val().is_require_grad() {
                self.0 += param.lazy_shape().num_elements();
            }
        }
    }
    let mut count = Count(0);
    network.visit(&mut count);
    count.0
}

/// The network's weights as burnpack bytes (what checkpoints and `model.bpk` hold).
///
/// Through `valid()`: burn's running statistics (batch norm's mean and variance) keep their
/// latest update apart until something synchronises them, and a record reads the synchronised
/// value. A checkpoint written right after a training batch (a run stopped mid-epoch) would
/// otherwise lose that batch's update, and the resumed run would evaluate with other running
/// statistics than the uninterrupted one. `valid()` synchronises them (in place: the training
/// network shares them, and its next update synchronises them the same way).
pub fn network_bytes(network: &Network) -> Result<Vec<u8>, WeightsError> {
    let bytes = network
        .valid()
        .into_record()
        .into_bytes()
        .map_err(|e| WeightsError::Serialise(e.to_string()))?;
    Ok(bytes.to_vec())
}

/// `template` with the weights of `bytes` (burnpack), or why they do not fit it; never a panic
/// on corrupt bytes (the checkpoint fuzz target holds it to that).
///
/// It consumes the template: burn applies a record to the running statistics (batch norm's) in
/// place, and a module shares those with its clones, so loading into a clone of a network still
/// in use would change that network's statistics too. (Loading a checkpoint's best weights into
/// a clone of the template its training weights were loaded into gave the resumed run the best
/// epoch's running statistics.) Build one template per load.
pub fn load_network(template: Network, bytes: &[u8]) -> Result<Network, WeightsError> {
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes.to_vec()))
        .map_err(|e| WeightsError::Decode(e.to_string()))?;
    template
        .try_load_record(record)
        .map_err(|e| WeightsError::Mismatch(e.to_string()))
}
