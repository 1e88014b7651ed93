//! The buffers of burn's CPU tensors (`FlexTensor`, f32), as the fused operations
//! ([`super::fused_attention`], [`super::batch_norm`], [`super::batched_conv`]) read and write
//! them: in place where the buffer allows, copied only where it must be.

use burn::backend::TensorMetadata;
use burn::backend::flex::FlexTensor;
use burn::tensor::TensorData;
use std::borrow::Cow;

/// `tensor` with a contiguous buffer of exactly its elements, to be changed in place through
/// `storage_mut`. A product's fresh output already is one, so nothing is copied; anything else is
/// copied once (and a shared buffer once more by `storage_mut`'s copy-on-write). Going through
/// `TensorData` instead copied every buffer: a fifth of a CTIN step in a profile.
pub fn contiguous(tensor: FlexTensor) -> FlexTensor {
    let elements = tensor.shape().num_elements();
    let exact = tensor.layout().contiguous_offsets() == Some((0, elements))
        && tensor.bytes().len() == elements * std::mem::size_of::<f32>();
    if exact {
        tensor
    } else {
        tensor.to_contiguous()
    }
}

/// The f32 values of a tensor in row-major order, borrowed when they are one contiguous run,
/// copied otherwise.
pub fn values(tensor: &FlexTensor) -> Cow<'_, [f32]> {
    match tensor.as_slice::<f32>() {
        Some(values) => Cow::Borrowed(values),
        None => Cow::Owned(tensor.to_contiguous().storage::<f32>().to_vec()),
    }
}

/// A tensor of `shape` over `values` (row-major), taking the vector's buffer.
pub fn from_values<const D: usize>(values: Vec<f32>, shape: [usize; D]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}
