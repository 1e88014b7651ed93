//! Matrix products of burn's CPU tensors into buffers of our own, the factors read where they
//! lie (transposed, swapped and sliced views included), through [`super::product`].
//!
//! burn's matmul makes its output with `FlexTensor::empty`, which zero-fills a byte vector and
//! then copies it into an aligned one: two passes over the output before the product writes it
//! (`memmove` and `memset` were a quarter of an R-TCN step and a tenth of a CTIN step in a
//! profile). Ours are made by [`super::product::new_products`], which writes each output once
//! and never zeroes it. [`matmul4`] serves the fused attention's batched products;
//! [`matmul_rows`] is the plain `[n, k] × [k, m]` product as one autodiff node (forward and both
//! gradients through the same path), which the batched convolution and the linear layers of the
//! networks run, and [`affine_rows`] the same with a bias added in the node (a layer with a bias).

use burn::backend::TensorMetadata;
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::nn::Linear;
use burn::tensor::{DType, Tensor};
use std::borrow::Cow;

use super::flex_buffers::from_values;
use super::flex_buffers::{new_written, values};
use super::product::{Layout, Spread, Threads, View, ViewMut, multiply, new_products};
use rayon::prelude::*;

type Tracked = Autodiff<Flex>;

/// The matrices in the last two dimensions of a tensor, read where they lie: the one at leading
/// indices `[0, ..]` and the strides of the leading dimensions, found once per product rather
/// than once per matrix.
struct Matrices<'a> {
    first: View<'a>,
    leading_strides: Vec<usize>,
}

impl<'a> Matrices<'a> {
    /// `None` where a stride is negative (a flipped view).
    fn of(tensor: &'a FlexTensor) -> Option<Matrices<'a>> {
        let shape = tensor.shape();
        let rank = shape.num_dims();
        let strides: Vec<usize> = tensor
            .layout()
            .strides()
            .iter()
            .map(|&s| usize::try_from(s).ok())
            .collect::<Option<_>>()?;
        Some(Matrices {
            first: View {
                values: tensor.storage::<f32>(),
                offset: tensor.layout().start_offset(),
                rows: shape[rank - 2],
                cols: shape[rank - 1],
                row_stride: strides[rank - 2],
                col_stride: strides[rank - 1],
            },
            leading_strides: strides[..rank - 2].to_vec(),
        })
    }

    /// The matrix at the leading indices `leading`.
    fn at(&self, leading: &[usize]) -> View<'a> {
        debug_assert_eq!(leading.len(), self.leading_strides.len());
        let offset: usize = leading
            .iter()
            .zip(&self.leading_strides)
            .map(|(i, s)| i * s)
            .sum();
        View {
            offset: self.first.offset + offset,
            ..self.first
        }
    }
}

/// `t`, or a contiguous copy of it where a stride is negative.
fn readable(t: &FlexTensor) -> Cow<'_, FlexTensor> {
    if Matrices::of(t).is_some() {
        Cow::Borrowed(t)
    } else {
        Cow::Owned(t.to_contiguous())
    }
}

const NO_FLIP: &str = "`readable` left no negative stride";

/// `lhs · rhs` for rank-4 f32 tensors, `[B, h, m, k] × [B, h, k, n]` → `[B, h, m, n]`, the
/// `B·h` products in parallel on the run's pool.
pub fn matmul4(lhs: &FlexTensor, rhs: &FlexTensor) -> FlexTensor {
    let [batch, heads, m, k] = lhs.shape().dims::<4>();
    let [rhs_batch, rhs_heads, rhs_k, n] = rhs.shape().dims::<4>();
    assert!(
        (batch, heads, k) == (rhs_batch, rhs_heads, rhs_k),
        "matmul4: [{batch}, {heads}, {m}, {k}] times [{rhs_batch}, {rhs_heads}, {rhs_k}, {n}]"
    );
    let (lhs, rhs) = (readable(lhs), readable(rhs));
    let (lhs, rhs) = (
        Matrices::of(&lhs).expect(NO_FLIP),
        Matrices::of(&rhs).expect(NO_FLIP),
    );
    let out = new_products(
        batch * heads,
        m,
        n,
        Layout::Stacked,
        Spread::AcrossMatrices,
        |index| {
            let leading = [index / heads, index % heads];
            (lhs.at(&leading), rhs.at(&leading))
        },
    );
    from_values(out, [batch, heads, m, n])
}

/// `lhs · rhs` for rank-2 f32 tensors, `[n, k] × [k, m]` → `[n, m]`, one product on the pool.
/// `transpose_*` multiplies by the factor's transpose instead (a view: nothing is copied).
fn matmul2(
    lhs: &FlexTensor,
    rhs: &FlexTensor,
    transpose_lhs: bool,
    transpose_rhs: bool,
) -> FlexTensor {
    let (lhs, rhs) = (readable(lhs), readable(rhs));
    fn oriented(view: View<'_>, transpose: bool) -> View<'_> {
        if transpose { view.transposed() } else { view }
    }
    let lhs = oriented(Matrices::of(&lhs).expect(NO_FLIP).first, transpose_lhs);
    let rhs = oriented(Matrices::of(&rhs).expect(NO_FLIP).first, transpose_rhs);
    let (rows, cols) = (lhs.rows, rhs.cols);
    let out = new_products(
        1,
        rows,
        cols,
        Layout::Stacked,
        Spread::WithinProducts,
        |_| (lhs, rhs),
    );
    from_values(out, [rows, cols])
}

/// `lhs.matmul(rhs)` for `[n, k] × [k, m]`, as one autodiff node on burn's CPU backend with f32
/// tensors (its backward: dlhs = dy · rhsᵀ, drhs = lhsᵀ · dy, the same products); burn's own
/// matmul elsewhere.
pub fn matmul_rows(lhs: Tensor<2>, rhs: Tensor<2>) -> Tensor<2> {
    let plain = |l: &FlexTensor, r: &FlexTensor| matmul2(l, r, false, false);
    product_node(ProductStep, &lhs, &rhs, plain).unwrap_or_else(|| lhs.matmul(rhs))
}

/// `lhs · rhs + bias` for `[n, k] × [k, m]` and a bias `[m]` added to every row, as one autodiff
/// node on burn's CPU backend with f32 tensors: the output starts as the bias's rows (written in
/// parallel) and the product is added onto it, where a product and then burn's broadcast add
/// (on one thread, into another buffer) made two more passes over it. Its backward: the
/// product's two gradients, and dbias = the column sums of dy. burn's operations elsewhere.
pub fn affine_rows(lhs: Tensor<2>, rhs: Tensor<2>, bias: Tensor<1>) -> Tensor<2> {
    let floats = [lhs.dtype(), rhs.dtype(), bias.dtype()];
    if floats.iter().all(|&d| d == DType::F32) {
        if let (Ok(l), Ok(r), Ok(b)) = (
            lhs.clone().try_into_primitive::<Tracked>(),
            rhs.clone().try_into_primitive::<Tracked>(),
            bias.clone().try_into_primitive::<Tracked>(),
        ) {
            let prepared = AffineStep
                .prepare::<NoCheckpointing>([l.node(), r.node(), b.node()])
                .compute_bound()
                .stateful();
            let (lp, rp) = (l.primitive().clone(), r.primitive().clone());
            let output = affine_forward(&lp, &rp, b.primitive());
            let output = match prepared {
                OpsKind::Tracked(prep) => prep.finish((lp, rp), output),
                OpsKind::UnTracked(prep) => prep.finish(output),
            };
            return Tensor::from_primitive::<Tracked>(output);
        }
        if let (Ok(l), Ok(r), Ok(b)) = (
            lhs.clone().try_into_primitive::<Flex>(),
            rhs.clone().try_into_primitive::<Flex>(),
            bias.clone().try_into_primitive::<Flex>(),
        ) {
            return Tensor::from_primitive::<Flex>(affine_forward(&l, &r, &b));
        }
    }
    lhs.matmul(rhs) + bias.unsqueeze_dim(0)
}

/// Rows per parallel task where the bias is written and where its gradient is summed.
const AFFINE_ROWS_PER_TASK: usize = 256;

/// [`affine_rows`]' forward: the bias's rows, then the product added onto them on the pool.
fn affine_forward(lhs: &FlexTensor, rhs: &FlexTensor, bias: &FlexTensor) -> FlexTensor {
    let (lhs, rhs) = (readable(lhs), readable(rhs));
    let lhs = Matrices::of(&lhs).expect(NO_FLIP).first;
    let rhs = Matrices::of(&rhs).expect(NO_FLIP).first;
    let bias = values(bias);
    let (rows, cols) = (lhs.rows, rhs.cols);
    assert_eq!(
        bias.len(),
        cols,
        "affine_rows: a bias of {} for {cols} columns",
        bias.len()
    );
    let mut out = new_written(rows * cols, AFFINE_ROWS_PER_TASK * cols, |_, out| {
        for _ in 0..out.len() / cols {
            out.extend(&bias);
        }
    });
    multiply(
        ViewMut::row_major(&mut out, rows, cols),
        lhs,
        rhs,
        true,
        Threads::Pool,
    );
    from_values(out, [rows, cols])
}

#[derive(Debug)]
struct AffineStep;

impl Backward<Flex, 3> for AffineStep {
    /// The product's two factors (the bias's gradient needs only dy).
    type State = (FlexTensor, FlexTensor);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<Flex>(&ops.node);
        let [lhs_node, rhs_node, bias_node] = ops.parents;
        let (lhs, rhs) = ops.state;
        if let Some(node) = bias_node {
            grads.register::<Flex>(node.id, column_sums(&grad));
        }
        let ids = [lhs_node, rhs_node].map(|node| node.map(|n| n.id));
        product_gradients(grads, ids, (&lhs, &rhs), &grad);
    }
}

/// The column sums of `grad: [n, m]` → `[m]`: per block of rows in parallel, the blocks' sums
/// then added in order (so the result does not depend on the threads).
fn column_sums(grad: &FlexTensor) -> FlexTensor {
    let [rows, cols] = grad.shape().dims::<2>();
    let grad = values(grad);
    let block = (AFFINE_ROWS_PER_TASK * cols).max(1);
    let partials: Vec<Vec<f32>> = grad
        .par_chunks(block)
        .map(|rows| {
            let mut sums = vec![0.0f32; cols];
            for row in rows.chunks_exact(cols.max(1)) {
                for (sum, v) in sums.iter_mut().zip(row) {
                    *sum += v;
                }
            }
            sums
        })
        .collect();
    let mut sums = vec![0.0f32; cols];
    for partial in &partials {
        for (sum, v) in sums.iter_mut().zip(partial) {
            *sum += v;
        }
    }
    debug_assert!(rows == 0 || cols == 0 || !partials.is_empty());
    from_values(sums, [cols])
}

/// The gradients of `lhs · rhs` for the factors that want one: dlhs = dy · rhsᵀ, drhs = lhsᵀ · dy.
fn product_gradients(
    grads: &mut Gradients,
    [lhs_node, rhs_node]: [Option<NodeId>; 2],
    (lhs, rhs): (&FlexTensor, &FlexTensor),
    grad: &FlexTensor,
) {
    if let Some(id) = lhs_node {
        grads.register::<Flex>(id, matmul2(grad, rhs, false, true));
    }
    if let Some(id) = rhs_node {
        grads.register::<Flex>(id, matmul2(lhs, grad, true, false));
    }
}

/// `forward` of two f32 factors on burn's CPU backend: as one autodiff node of `step`, whose
/// state is the two factors, or on the plain backend without one. `None` elsewhere (another
/// backend or element type), for the caller's own fallback.
fn product_node<const L: usize, const R: usize, const O: usize, S>(
    step: S,
    lhs: &Tensor<L>,
    rhs: &Tensor<R>,
    forward: impl Fn(&FlexTensor, &FlexTensor) -> FlexTensor,
) -> Option<Tensor<O>>
where
    S: Backward<Flex, 2, State = (FlexTensor, FlexTensor)>,
{
    if lhs.dtype() != DType::F32 || rhs.dtype() != DType::F32 {
        return None;
    }
    if let (Ok(l), Ok(r)) = (
        lhs.clone().try_into_primitive::<Tracked>(),
        rhs.clone().try_into_primitive::<Tracked>(),
    ) {
        let prepared = step
            .prepare::<NoCheckpointing>([l.node(), r.node()])
            .compute_bound()
            .stateful();
        let (lp, rp) = (l.primitive().clone(), r.primitive().clone());
        let output = forward(&lp, &rp);
        let output = match prepared {
            OpsKind::Tracked(prep) => prep.finish((lp, rp), output),
            OpsKind::UnTracked(prep) => prep.finish(output),
        };
        return Some(Tensor::from_primitive::<Tracked>(output));
    }
    if let (Ok(l), Ok(r)) = (
        lhs.clone().try_into_primitive::<Flex>(),
        rhs.clone().try_into_primitive::<Flex>(),
    ) {
        return Some(Tensor::from_primitive::<Flex>(forward(&l, &r)));
    }
    None
}

#[derive(Debug)]
struct ProductStep;

impl Backward<Flex, 2> for ProductStep {
    /// The two factors.
    type State = (FlexTensor, FlexTensor);

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<Flex>(&ops.node);
        let (lhs, rhs) = ops.state;
        let ids = ops.parents.map(|node| node.map(|n| n.id));
        product_gradients(grads, ids, (&lhs, &rhs), &grad);
    }
}

/// Columns `first..first + cols` of `view`.
fn column_block(view: View<'_>, first: usize, cols: usize) -> View<'_> {
    View {
        offset: view.offset + first * view.col_stride,
        cols,
        ..view
    }
}

/// A grouped product: `lhs: [g, n, k]` (group i's rows) times `rhs: [g, k, m]` → `[n, g·m]`,
/// group i's product in columns `i·m..(i + 1)·m`: a grouped convolution's output rows, written
/// where they belong instead of as `[g, n, m]` and then copied across. One autodiff node on
/// burn's CPU backend with f32 tensors; burn's batched matmul and a copy elsewhere.
pub fn grouped_matmul_rows(lhs: Tensor<3>, rhs: Tensor<3>) -> Tensor<2> {
    let [groups, rows, depth] = lhs.dims();
    let [rhs_groups, rhs_depth, cols] = rhs.dims();
    assert!(
        (groups, depth) == (rhs_groups, rhs_depth),
        "grouped product: [{groups}, {rows}, {depth}] times [{rhs_groups}, {rhs_depth}, {cols}]"
    );
    product_node(GroupedProductStep, &lhs, &rhs, grouped_forward).unwrap_or_else(|| {
        lhs.matmul(rhs)
            .swap_dims(0, 1)
            .reshape([rows, groups * cols])
    })
}

/// [`grouped_matmul_rows`]'s product: one product per group, each on the pool.
fn grouped_forward(lhs: &FlexTensor, rhs: &FlexTensor) -> FlexTensor {
    let [groups, rows, _] = lhs.shape().dims::<3>();
    let cols = rhs.shape().dims::<3>()[2];
    let (lhs, rhs) = (readable(lhs), readable(rhs));
    let (lhs, rhs) = (
        Matrices::of(&lhs).expect(NO_FLIP),
        Matrices::of(&rhs).expect(NO_FLIP),
    );
    let out = new_products(
        groups,
        rows,
        cols,
        Layout::SideBySide,
        Spread::WithinProducts,
        |group| (lhs.at(&[group]), rhs.at(&[group])),
    );
    from_values(out, [rows, groups * cols])
}

#[derive(Debug)]
struct GroupedProductStep;

impl Backward<Flex, 2> for GroupedProductStep {
    /// The two factors, `[g, n, k]` and `[g, k, m]`.
    type State = (FlexTensor, FlexTensor);

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<Flex>(&ops.node); // [n, g·m]
        let [lhs_node, rhs_node] = ops.parents;
        let (lhs, rhs) = ops.state;
        let [groups, rows, depth] = lhs.shape().dims::<3>();
        let cols = rhs.shape().dims::<3>()[2];
        let (lhs, rhs, grad) = (readable(&lhs), readable(&rhs), readable(&grad));
        let (lhs, rhs) = (
            Matrices::of(&lhs).expect(NO_FLIP),
            Matrices::of(&rhs).expect(NO_FLIP),
        );
        let grad_view = Matrices::of(&grad).expect(NO_FLIP).first;
        // Group i's part of the output's gradient, `[n, m]`.
        let grad_of = |group: usize| column_block(grad_view, group * cols, cols);
        if let Some(node) = lhs_node {
            // d lhs_i = dy_i · rhs_iᵀ
            let d = new_products(
                groups,
                rows,
                depth,
                Layout::Stacked,
                Spread::WithinProducts,
                |group| (grad_of(group), rhs.at(&[group]).transposed()),
            );
            grads.register::<Flex>(node.id, from_values(d, [groups, rows, depth]));
        }
        if let Some(node) = rhs_node {
            // d rhs_i = lhs_iᵀ · dy_i
            let d = new_products(
                groups,
                depth,
                cols,
                Layout::Stacked,
                Spread::WithinProducts,
                |group| (lhs.at(&[group]).transposed(), grad_of(group)),
            );
            grads.register::<Flex>(node.id, from_values(d, [groups, depth, cols]));
        }
    }
}

/// `module.forward(x)` for `x: [.., d_in]` → `[.., d_out]`, its product through [`matmul_rows`]
/// over the rows of all leading dimensions.
pub fn linear<const D: usize>(module: &Linear, x: Tensor<D>) -> Tensor<D> {
    let mut dims = x.dims();
    let weight = module.weight.val();
    let [d_in, d_out] = weight.dims();
    assert_eq!(
        dims[D - 1],
        d_in,
        "linear layer of {d_in} inputs given {dims:?}"
    );
    let rows: usize = dims[..D - 1].iter().product();
    let x = x.reshape([rows, d_in]);
    let y = match &module.bias {
        Some(bias) => affine_rows(x, weight, bias.val()),
        None => matmul_rows(x, weight),
    };
    dims[D - 1] = d_out;
    y.reshape(dims)
}
