//! The attention heads' split and merge, `[B, W, h, d] ↔ [B, h, W, d]`, as one parallel copy
//! each way, an autodiff operation whose backward pass is the same copy the other way.
//!
//! burn's `swap_dims(1, 2)` is a view, and the `reshape` after it (or, backwards, before it)
//! copies the view element by element through a strided iterator on one thread: the merge of
//! every attention's heads in its forward pass, and the split's gradient in its backward pass
//! (an R-ResNet-Atts training step at 2 threads spent a twentieth of its samples there, on a
//! Zen 5 EPYC). Here each copy moves whole runs of `d` values, in parallel over the output's
//! rows. Values are moved, never computed, so results are bit for bit burn's. Other backends and
//! element types take burn's `swap_dims`.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::tensor::{DType, Tensor};

use super::flex_buffers::{from_values, new_written, values};

type Tracked = Autodiff<Flex>;

/// `x: [A, X, Y, d]` → `[A, Y, X, d]` with a buffer of its own (`x.swap_dims(1, 2)`, made
/// contiguous).
pub fn swap_middle(x: Tensor<4>) -> Tensor<4> {
    let dims = x.dims();
    let swapped = [dims[0], dims[2], dims[1], dims[3]];
    if x.dtype() == DType::F32 {
        if let Ok(t) = x.clone().try_into_primitive::<Tracked>() {
            let output = swap_buffer(t.primitive(), dims);
            // The backward pass needs no state: the gradient is swapped back by shape alone.
            let output = SwapMiddleStep { swapped }
                .prepare::<NoCheckpointing>([t.node()])
                .compute_bound()
                .stateless(output);
            return Tensor::from_primitive::<Tracked>(output);
        }
        if let Ok(t) = x.clone().try_into_primitive::<Flex>() {
            return Tensor::from_primitive::<Flex>(swap_buffer(&t, dims));
        }
    }
    x.swap_dims(1, 2)
}

/// The copy: `tensor` of `dims` `[A, X, Y, d]` into a new `[A, Y, X, d]` buffer, one output row
/// `[X, d]` per parallel task, each written once in order ([`new_written`]: no zeroing first).
fn swap_buffer(tensor: &FlexTensor, dims: [usize; 4]) -> FlexTensor {
    let [outer, first, second, width] = dims;
    let source = values(tensor);
    let out = new_written(source.len(), first * width, |row, out| {
        let (a, y) = (row / second, row % second);
        for x in 0..first {
            out.extend(&source[((a * first + x) * second + y) * width..][..width]);
        }
    });
    from_values(out, [outer, second, first, width])
}

#[derive(Debug)]
struct SwapMiddleStep {
    /// The output's `[A, Y, X, d]`.
    swapped: [usize; 4],
}

impl Backward<Flex, 1> for SwapMiddleStep {
    type State = ();

    fn backward(
        self,
        ops: Ops<Self::State, 1>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<Flex>(&ops.node);
        if let [Some(node)] = ops.parents {
            grads.register::<Flex>(node.id, swap_buffer(&grad, self.swapped));
        }
    }
}
