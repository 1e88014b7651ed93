//! The fused LSTM's per-step product, `[n, H] × [H, 4H]` with the same right factor at every
//! step of the window: packed once into panels of the vector units' width, then multiplied in
//! register blocks of 6 rows × 2 vectors.
//!
//! Through gemm ([`super::product`]) each of a window's 200 steps repacked the weights and
//! reached about 32 GFLOP/s at these sizes on one Zen 3 core (`[64, 64] × [64, 256]`). Here the
//! weights are packed once per layer and per share of the batch, and each step's block of 6
//! sequences keeps its 12 running sums in registers across the whole depth: every pair of
//! vector loads of the weights feeds 12 fused multiply-adds. Only safe indexing; the slices are
//! cut to their lengths first so the bounds checks leave the inner loop. Tested against a triple
//! loop (`tests/kernels.rs`) on every vector path the CPU has.

use pulp::{Simd, WithSimd, bytemuck};

use super::product::{View, ViewMut};
use super::vector::with_simd;

/// Rows of the left factor per register block: 6 rows × 2 vectors are 12 accumulators, which
/// with 2 vectors of the right factor and one broadcast fit AVX2's 16 registers.
const BLOCK_ROWS: usize = 6;

/// A right factor `[depth, cols]` packed for `S`'s vectors: panel j holds columns
/// `j·2L .. (j+1)·2L` (L lanes), row by row, two vectors a row, zero past the last column.
pub struct PackedRight<S: Simd> {
    panels: Vec<S::f32s>,
    depth: usize,
    cols: usize,
}

impl<S: Simd> PackedRight<S> {
    pub fn new(rhs: View<'_>) -> PackedRight<S> {
        rhs.check("right factor");
        let lanes = S::F32_LANES;
        let width = 2 * lanes;
        let count = if rhs.rows == 0 {
            0
        } else {
            rhs.cols.div_ceil(width)
        };
        let mut flat = vec![0.0f32; count * rhs.rows * width];
        for (j, panel) in flat.chunks_exact_mut((rhs.rows * width).max(1)).enumerate() {
            for (k, row) in panel.chunks_exact_mut(width).enumerate() {
                for (c, value) in row.iter_mut().enumerate() {
                    let col = j * width + c;
                    if col < rhs.cols {
                        *value = rhs.at(k, col);
                    }
                }
            }
        }
        let panels = flat
            .chunks_exact(lanes)
            .map(|vector| bytemuck::pod_read_unaligned(bytemuck::cast_slice(vector)))
            .collect();
        PackedRight {
            panels,
            depth: rhs.rows,
            cols: rhs.cols,
        }
    }
}

/// `dst = lhs · rhs`, or `dst += lhs · rhs` when `accumulate`, on the calling thread. The left
/// factor's rows must be contiguous (`col_stride` 1). Panics, before writing anything, when the
/// shapes do not chain or a view does not fit its buffer.
#[inline(always)]
pub fn multiply_packed<S: Simd>(
    simd: S,
    dst: ViewMut<'_>,
    lhs: View<'_>,
    rhs: &PackedRight<S>,
    accumulate: bool,
) {
    assert!(
        lhs.cols == rhs.depth && dst.rows == lhs.rows && dst.cols == rhs.cols,
        "packed product: {} × {} times {} × {} into {} × {}",
        lhs.rows,
        lhs.cols,
        rhs.depth,
        rhs.cols,
        dst.rows,
        dst.cols
    );
    assert!(
        lhs.col_stride == 1 || lhs.cols <= 1,
        "packed product: the left factor's rows must be contiguous"
    );
    dst.check();
    lhs.check("left factor");
    let mut dst = dst;
    if lhs.cols == 0 {
        // No terms: the product is zero.
        if !accumulate {
            for r in 0..dst.rows {
                let start = dst.offset + r * dst.row_stride;
                dst.values[start..start + dst.cols].fill(0.0);
            }
        }
        return;
    }
    // The block's rows of the left factor, interleaved: element k of row i at k·R + i, so the
    // inner loop reads each depth's R values from one place.
    let mut interleaved = vec![0.0f32; BLOCK_ROWS * lhs.cols];
    let mut first = 0;
    while first < lhs.rows {
        let rows = (lhs.rows - first).min(BLOCK_ROWS);
        let (dst, scratch) = (&mut dst, &mut interleaved);
        match rows {
            6 => block::<S, 6>(simd, dst, first, &lhs, rhs, accumulate, scratch),
            5 => block::<S, 5>(simd, dst, first, &lhs, rhs, accumulate, scratch),
            4 => block::<S, 4>(simd, dst, first, &lhs, rhs, accumulate, scratch),
            3 => block::<S, 3>(simd, dst, first, &lhs, rhs, accumulate, scratch),
            2 => block::<S, 2>(simd, dst, first, &lhs, rhs, accumulate, scratch),
            _ => block::<S, 1>(simd, dst, first, &lhs, rhs, accumulate, scratch),
        }
        first += rows;
    }
}

/// Rows `first..first + R` of the product, panel by panel.
#[inline(always)]
fn block<S: Simd, const R: usize>(
    simd: S,
    dst: &mut ViewMut<'_>,
    first: usize,
    lhs: &View<'_>,
    rhs: &PackedRight<S>,
    accumulate: bool,
    interleaved: &mut [f32],
) {
    let lanes = S::F32_LANES;
    let depth = rhs.depth;
    let interleaved = &mut interleaved[..R * depth];
    for i in 0..R {
        let start = lhs.offset + (first + i) * lhs.row_stride;
        let row = &lhs.values[start..start + depth];
        for (k, &value) in row.iter().enumerate() {
            interleaved[k * R + i] = value;
        }
    }
    let zero = simd.splat_f32s(0.0);
    for (j, panel) in rhs.panels.chunks_exact(2 * depth).enumerate() {
        let panel = &panel[..2 * depth];
        let col = j * 2 * lanes;
        let width = (rhs.cols - col).min(2 * lanes);
        // The panel's columns of row i of dst: up to two vectors' worth.
        let span = |i: usize| {
            let start = dst.offset + (first + i) * dst.row_stride + col;
            start..start + width
        };
        let mut sums = [[zero; 2]; R];
        if accumulate {
            for (i, sum) in sums.iter_mut().enumerate() {
                let existing = &dst.values[span(i)];
                let (low, high) = existing.split_at(width.min(lanes));
                *sum = [load(simd, low), load(simd, high)];
            }
        }
        for (right, left) in panel.chunks_exact(2).zip(interleaved.chunks_exact(R)) {
            let (right_low, right_high) = (right[0], right[1]);
            for (sum, &left) in sums.iter_mut().zip(left) {
                let left = simd.splat_f32s(left);
                sum[0] = simd.mul_add_e_f32s(left, right_low, sum[0]);
                sum[1] = simd.mul_add_e_f32s(left, right_high, sum[1]);
            }
        }
        for (i, sum) in sums.iter().enumerate() {
            let out = &mut dst.values[span(i)];
            let (low, high) = out.split_at_mut(width.min(lanes));
            store(simd, low, sum[0]);
            store(simd, high, sum[1]);
        }
    }
}

/// A vector from `values` (up to one vector's lanes; zeros past their end). A whole vector is
/// one unaligned load; pulp's partial load, a call, only for a shorter tail.
#[inline(always)]
fn load<S: Simd>(simd: S, values: &[f32]) -> S::f32s {
    if values.len() == S::F32_LANES {
        bytemuck::pod_read_unaligned(bytemuck::cast_slice(values))
    } else {
        simd.partial_load_f32s(values)
    }
}

/// The first `values.len()` lanes of `vector` into `values`, as [`load`] reads them.
#[inline(always)]
fn store<S: Simd>(simd: S, values: &mut [f32], vector: S::f32s) {
    if values.len() == S::F32_LANES {
        bytemuck::cast_slice_mut::<f32, u8>(values).copy_from_slice(bytemuck::bytes_of(&vector));
    } else {
        simd.partial_store_f32s(values, vector);
    }
}

/// Packs `rhs` and makes one product on [`with_simd`]'s units: the packed product as a single
/// call (what the tests compare with a triple loop).
pub fn multiply_packed_once(dst: ViewMut<'_>, lhs: View<'_>, rhs: View<'_>, accumulate: bool) {
    struct Once<'a> {
        dst: ViewMut<'a>,
        lhs: View<'a>,
        rhs: View<'a>,
        accumulate: bool,
    }
    impl WithSimd for Once<'_> {
        type Output = ();
        #[inline(always)]
        fn with_simd<S: Simd>(self, simd: S) {
            let packed = PackedRight::<S>::new(self.rhs);
            multiply_packed(simd, self.dst, self.lhs, &packed, self.accumulate);
        }
    }
    with_simd(Once {
        dst,
        lhs,
        rhs,
        accumulate,
    });
}
