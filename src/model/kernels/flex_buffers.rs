//! The buffers of burn's CPU tensors (`FlexTensor`, f32), as the fused operations
//! ([`super::fused_attention`], [`super::batch_norm`], [`super::batched_conv`]) read and write
//! them: in place where the buffer allows, copied only where it must be; and [`record`], which
//! makes a fused operation's output a node of the autodiff graph.

use burn::backend::TensorMetadata;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::ops::{Backward, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Flex};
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

/// A new buffer of `len` values, written whole and once: chunk `i` (`chunk` values; the last may
/// be shorter) by `fill(i, writer)`, the chunks in parallel. A zeroed buffer that is then
/// overwritten is written twice, the zeroing on one thread.
///
/// Panics (with nothing returned) if a chunk's `fill` writes fewer or more values than the chunk
/// holds: the buffer takes its length only once every value has been written.
#[allow(unsafe_code)]
pub fn new_written(
    len: usize,
    chunk: usize,
    fill: impl Fn(usize, &mut Writer<'_>) + Sync,
) -> Vec<f32> {
    use rayon::prelude::*;
    let mut out = Vec::<f32>::with_capacity(len);
    if len > 0 {
        out.spare_capacity_mut()[..len]
            .par_chunks_mut(chunk.max(1))
            .enumerate()
            .for_each(|(i, part)| {
                let mut writer = Writer { part, written: 0 };
                fill(i, &mut writer);
                assert_eq!(
                    writer.written,
                    writer.part.len(),
                    "new_written: chunk {i} wrote {} of its {} values",
                    writer.written,
                    writer.part.len()
                );
            });
    }
    // SAFETY: the chunks cover 0..len, and each was asserted written whole by its writer, which
    // writes its values in order from the chunk's start and never past its end; a panic in any
    // chunk unwinds past this line and drops the buffer at length 0.
    unsafe { out.set_len(len) };
    out
}

/// Writes one chunk of [`new_written`]'s buffer from its start, in order.
pub struct Writer<'a> {
    part: &'a mut [std::mem::MaybeUninit<f32>],
    written: usize,
}

impl Writer<'_> {
    /// The chunk's length in values (the last chunk's may be shorter than the others').
    pub fn len(&self) -> usize {
        self.part.len()
    }

    /// True for a chunk of no values.
    pub fn is_empty(&self) -> bool {
        self.part.is_empty()
    }

    /// Appends `values`. Panics past the chunk's end.
    pub fn extend(&mut self, values: &[f32]) {
        // One copy (a memcpy), where a loop of `write`s stayed a scalar loop.
        self.part[self.written..self.written + values.len()].write_copy_of_slice(values);
        self.written += values.len();
    }

    /// Appends `count` zeros. Panics past the chunk's end.
    pub fn zeros(&mut self, count: usize) {
        self.part[self.written..self.written + count].fill(std::mem::MaybeUninit::new(0.0));
        self.written += count;
    }
}

/// A fused operation's `output` recorded in the autodiff graph: with the backward pass's state
/// (made by `state`, only when a parent needs gradients) where the operation is tracked, without
/// it where it is not.
pub fn record<Step, const N: usize>(
    prepared: OpsKind<Step, Flex, Step::State, NoCheckpointing, N>,
    state: impl FnOnce() -> Step::State,
    output: FlexTensor,
) -> FloatTensor<Autodiff<Flex>>
where
    Step: Backward<Flex, N>,
{
    match prepared {
        OpsKind::Tracked(prep) => prep.finish(state(), output),
        OpsKind::UnTracked(prep) => prep.finish(output),
    }
}
