//! PReLU with one learned slope (R-TCN's, as RoNIN's `nn.PReLU()`), as one autodiff operation.
//!
//! burn computes PReLU as a comparison, a product and a masked select, each a full-size
//! temporary and a graph node, and its backward pass walks them again: in an R-TCN profile the
//! masked selects alone were 12 % of a training step at 2 threads, single-threaded below burn's
//! parallel threshold. Here the forward pass is one vectorised pass, parallel over fixed chunks
//! and in place where nothing else holds the input's buffer (evaluation on the plain backend), and the backward pass one more, in the gradient's buffer, that makes the input's gradient and the slope's partial sums
//! (chunk by chunk in a fixed order, so the slope's gradient does not depend on the thread
//! count). Same selection as burn's: y = a·x where x < 0, else x (so NaN passes as x, and 0 is
//! not scaled). Other backends, element types and per-channel slopes take burn's own.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::nn::PRelu;
use burn::tensor::{DType, Tensor};
use rayon::prelude::*;

use super::flex_buffers::{contiguous, from_values, values};
use super::vector::with_vector_units;

type Tracked = Autodiff<Flex>;

/// Elements per parallel task: large enough that a task is worth its scheduling, and fixed, so
/// the slope gradient's sum has one order.
const CHUNK: usize = 16 * 1024;

/// `module.forward(x)`, fused where `module` has a single slope.
pub fn prelu<const D: usize>(module: &PRelu, x: Tensor<D>) -> Tensor<D> {
    let alpha = module.alpha.val();
    if alpha.dims()[0] == 1 && x.dtype() == DType::F32 && alpha.dtype() == DType::F32 {
        if let (Ok(xp), Ok(ap)) = (
            x.clone().try_into_primitive::<Tracked>(),
            alpha.clone().try_into_primitive::<Tracked>(),
        ) {
            let prepared = PreluStep
                .prepare::<NoCheckpointing>([xp.node(), ap.node()])
                .compute_bound()
                .stateful();
            let (x_values, slope) = (xp.primitive().clone(), slope_of(ap.primitive()));
            let output = match prepared {
                OpsKind::Tracked(prep) => {
                    let output = forward(x_values.clone(), slope);
                    prep.finish((x_values, slope), output)
                }
                OpsKind::UnTracked(prep) => prep.finish(forward(x_values, slope)),
            };
            return Tensor::from_primitive::<Tracked>(output);
        }
        if let (Ok(xp), Ok(ap)) = (
            x.clone().try_into_primitive::<Flex>(),
            alpha.try_into_primitive::<Flex>(),
        ) {
            let slope = slope_of(&ap);
            // The caller's tensor let go, so the output can take its buffer.
            drop(x);
            return Tensor::from_primitive::<Flex>(forward(xp, slope));
        }
    }
    module.forward(x)
}

/// The single slope's value.
fn slope_of(alpha: &FlexTensor) -> f32 {
    values(alpha)[0]
}

/// y = a·x where x < 0, else x; in `x`'s own buffer when nothing else holds it (evaluation),
/// else in a copy (training keeps `x` for the backward pass).
fn forward(x: FlexTensor, slope: f32) -> FlexTensor {
    let mut out = contiguous(x);
    out.storage_mut::<f32>()
        .par_chunks_mut(CHUNK)
        .for_each(|values| {
            // `move`: the slope copied into the closure, not read through a reference the
            // compiler cannot tell apart from `values` (which kept the loop scalar).
            with_vector_units(
                #[inline(always)]
                move || {
                    for value in values.iter_mut() {
                        let scaled = slope * *value;
                        *value = if *value < 0.0 { scaled } else { *value };
                    }
                },
            )
        });
    out
}

#[derive(Debug)]
struct PreluStep;

impl Backward<Flex, 2> for PreluStep {
    /// The input and the slope.
    type State = (FlexTensor, f32);

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<Flex>(&ops.node);
        let (x, slope) = ops.state;
        let [x_node, alpha_node] = ops.parents;
        let xs = values(&x);
        // dx = dy where x ≥ 0 (or NaN), a·dy where x < 0, in the gradient's own buffer;
        // da = Σ_{x<0} x·dy, taken before dy is overwritten.
        let mut dx = contiguous(grad);
        let partial: Vec<f32> = dx
            .storage_mut::<f32>()
            .par_chunks_mut(CHUNK)
            .zip(xs.par_chunks(CHUNK))
            .map(|(dy, x)| {
                with_vector_units(
                    #[inline(always)]
                    move || {
                        // Eight running sums, as `vector::sum`, so the loop vectorises.
                        // As burn's: the gradient masked to x < 0, times x, so a NaN or an
                        // infinite input makes the slope's gradient NaN as it does there.
                        let negative = |x: f32, dy: f32| x * if x < 0.0 { dy } else { 0.0 };
                        let mut lanes = [0.0f32; 8];
                        let (x8, dy8) = (x.chunks_exact(8), dy.chunks_exact(8));
                        let rest: f32 = x8
                            .remainder()
                            .iter()
                            .zip(dy8.remainder())
                            .map(|(&x, &dy)| negative(x, dy))
                            .sum();
                        for (x, dy) in x8.zip(dy8) {
                            for ((lane, &x), &dy) in lanes.iter_mut().zip(x).zip(dy) {
                                *lane += negative(x, dy);
                            }
                        }
                        for (d, &x) in dy.iter_mut().zip(x) {
                            let scaled = slope * *d;
                            *d = if x < 0.0 { scaled } else { *d };
                        }
                        lanes.iter().sum::<f32>() + rest
                    },
                )
            })
            .collect();
        if let Some(node) = x_node {
            grads.register::<Flex>(node.id, dx);
        }
        if let Some(node) = alpha_node {
            let sum: f32 = partial.iter().sum();
            grads.register::<Flex>(node.id, from_values(vec![sum], [1]));
        }
    }
}
