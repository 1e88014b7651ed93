//! The buffers of burn's CPU tensors (`FlexTensor`, f32), as the fused operations
//! ([`super::fused_attention`], [`super::batch_norm`], [`super::batched_conv`]) read and write
//! them: in place where the buffer allows, copied only where it must be.

use burn::backend::TensorMetadata;
use burn::backend::flex::FlexTensor;
use burn::tensor::TensorData;
use rayon::prelude::*;
use std::borrow::Cow;

use super::product::{Threads, View, ViewMut, multiply};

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

/// The matrix `[rows, cols]` at index `(b, h)` of a rank-4 tensor, read where it lies (a swapped
/// or sliced view included); `None` where a stride is negative (a flipped view).
fn matrix_view(tensor: &FlexTensor, b: usize, h: usize) -> Option<View<'_>> {
    let [_, _, rows, cols] = tensor.shape().dims::<4>();
    let strides: Vec<usize> = tensor
        .layout()
        .strides()
        .iter()
        .map(|&s| usize::try_from(s).ok())
        .collect::<Option<_>>()?;
    Some(View {
        values: tensor.storage::<f32>(),
        offset: tensor.layout().start_offset() + b * strides[0] + h * strides[1],
        rows,
        cols,
        row_stride: strides[2],
        col_stride: strides[3],
    })
}

/// `lhs · rhs` for rank-4 f32 tensors, `[B, h, m, k] × [B, h, k, n]` → `[B, h, m, n]`, the
/// factors read in place (transposed or swapped views too), the `B·h` products in parallel on
/// the run's pool, into a buffer of our own. burn's matmul makes its output with
/// `FlexTensor::empty`, which zero-fills a byte vector and then copies it into an aligned one:
/// two passes over an attention's `[B, h, W, W]` scores before the product writes them (a tenth
/// of a CTIN step in a profile, as `memmove`).
pub fn matmul4(lhs: &FlexTensor, rhs: &FlexTensor) -> FlexTensor {
    let [batch, heads, m, k] = lhs.shape().dims::<4>();
    let [rhs_batch, rhs_heads, rhs_k, n] = rhs.shape().dims::<4>();
    assert!(
        (batch, heads, k) == (rhs_batch, rhs_heads, rhs_k),
        "matmul4: [{batch}, {heads}, {m}, {k}] times [{rhs_batch}, {rhs_heads}, {rhs_k}, {n}]"
    );
    /// A flipped view (negative stride) is read from a copy.
    fn readable(t: &FlexTensor) -> Cow<'_, FlexTensor> {
        if matrix_view(t, 0, 0).is_some() {
            Cow::Borrowed(t)
        } else {
            Cow::Owned(t.to_contiguous())
        }
    }
    let (lhs, rhs) = (readable(lhs), readable(rhs));
    let mut out = vec![0.0f32; batch * heads * m * n];
    if m > 0 && n > 0 {
        out.par_chunks_mut(m * n)
            .enumerate()
            .for_each(|(index, dst)| {
                let (b, h) = (index / heads, index % heads);
                let no_flip = "`readable` left no negative stride";
                multiply(
                    ViewMut::row_major(dst, m, n),
                    matrix_view(&lhs, b, h).expect(no_flip),
                    matrix_view(&rhs, b, h).expect(no_flip),
                    false,
                    Threads::One,
                );
            });
    }
    from_values(out, [batch, heads, m, n])
}
