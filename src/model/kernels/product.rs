//! Matrix products between strided views of plain `f32` buffers, written into a buffer the caller
//! owns, through the same `gemm` crate burn's CPU backend multiplies with.
//!
//! The fused LSTM ([`super::recurrent`]) makes its products over all steps of a window here: the
//! input projection of every step, and backwards the input's and the weights' gradients, reading
//! transposed and offset views of its own buffers where they lie and writing into (or adding
//! onto) buffers it owns, with no tensor made for any of them. (Its per-step products go through
//! [`super::packed_product`].) The views are checked before the product is made, so a wrong
//! stride is a panic naming the view, never a read or write outside a buffer (tested in
//! `tests/kernels.rs` against a plain triple loop, and with views that do not fit their
//! buffers).

/// A `rows × cols` matrix in a buffer: element (r, c) is `values[offset + r·row_stride +
/// c·col_stride]`. A transposed view swaps the strides; nothing is copied.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    pub values: &'a [f32],
    pub offset: usize,
    pub rows: usize,
    pub cols: usize,
    pub row_stride: usize,
    pub col_stride: usize,
}

impl<'a> View<'a> {
    /// The whole of `values` as a row-major `rows × cols` matrix.
    pub fn row_major(values: &'a [f32], rows: usize, cols: usize) -> View<'a> {
        View {
            values,
            offset: 0,
            rows,
            cols,
            row_stride: cols,
            col_stride: 1,
        }
    }

    /// Element (r, c).
    pub fn at(&self, r: usize, c: usize) -> f32 {
        self.values[self.offset + r * self.row_stride + c * self.col_stride]
    }

    /// The same elements as a `cols × rows` matrix.
    pub fn transposed(self) -> View<'a> {
        View {
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
            ..self
        }
    }

    /// Panics unless every element lies inside `values`.
    pub(super) fn check(&self, what: &str) {
        check_bounds(
            what,
            self.values.len(),
            self.offset,
            [self.rows, self.cols],
            [self.row_stride, self.col_stride],
        );
    }
}

/// The destination: a `rows × cols` matrix with unit column stride whose rows do not overlap
/// (`row_stride ≥ cols`), so that every element is written by one thread only.
#[derive(Debug)]
pub struct ViewMut<'a> {
    pub values: &'a mut [f32],
    pub offset: usize,
    pub rows: usize,
    pub cols: usize,
    pub row_stride: usize,
}

impl<'a> ViewMut<'a> {
    /// The whole of `values` as a row-major `rows × cols` matrix.
    pub fn row_major(values: &'a mut [f32], rows: usize, cols: usize) -> ViewMut<'a> {
        ViewMut {
            values,
            offset: 0,
            rows,
            cols,
            row_stride: cols,
        }
    }

    pub(super) fn check(&self) {
        assert!(
            self.rows <= 1 || self.row_stride >= self.cols,
            "matrix product: the destination's rows overlap (row stride {} < {} columns)",
            self.row_stride,
            self.cols
        );
        check_bounds(
            "destination",
            self.values.len(),
            self.offset,
            [self.rows, self.cols],
            [self.row_stride, 1],
        );
    }
}

/// Panics unless the last element of a `dims` matrix with `strides`, from `offset`, lies inside a
/// buffer of `len` values (all others lie before it, strides being non-negative).
fn check_bounds(what: &str, len: usize, offset: usize, dims: [usize; 2], strides: [usize; 2]) {
    if dims[0] == 0 || dims[1] == 0 {
        return;
    }
    // gemm takes strides as isize (and negates negative ones): a stride past isize::MAX would
    // wrap, even on a dimension of one where it multiplies nothing.
    assert!(
        strides.iter().all(|&s| isize::try_from(s).is_ok()),
        "matrix product: the {what}'s strides {} and {} do not fit an isize",
        strides[0],
        strides[1]
    );
    let last = (dims[0] - 1)
        .checked_mul(strides[0])
        .and_then(|a| (dims[1] - 1).checked_mul(strides[1]).map(|b| (a, b)))
        .and_then(|(a, b)| a.checked_add(b))
        .and_then(|a| a.checked_add(offset));
    assert!(
        matches!(last, Some(last) if last < len),
        "matrix product: the {what} ({} × {}, strides {} and {}, from {offset}) does not fit its \
         buffer of {len} values",
        dims[0],
        dims[1],
        strides[0],
        strides[1]
    );
}

/// Whether a product may split its work over the run's thread pool.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Threads {
    /// On the calling thread: the caller already runs products in parallel.
    One,
    /// On every thread of the current rayon pool (the run's `threads`).
    Pool,
}

/// `dst = lhs · rhs`, or `dst += lhs · rhs` when `accumulate`. Panics (before touching anything)
/// when the shapes do not chain or a view does not fit its buffer.
#[allow(unsafe_code)] // the one call of gemm's unsafe entry point, behind the checks above it
pub fn multiply(
    dst: ViewMut<'_>,
    lhs: View<'_>,
    rhs: View<'_>,
    accumulate: bool,
    threads: Threads,
) {
    assert!(
        lhs.cols == rhs.rows && dst.rows == lhs.rows && dst.cols == rhs.cols,
        "matrix product: {} × {} times {} × {} into {} × {}",
        lhs.rows,
        lhs.cols,
        rhs.rows,
        rhs.cols,
        dst.rows,
        dst.cols
    );
    dst.check();
    lhs.check("left factor");
    rhs.check("right factor");
    let (m, n, k) = (dst.rows, dst.cols, lhs.cols);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            for r in 0..m {
                let start = dst.offset + r * dst.row_stride;
                dst.values[start..start + n].fill(0.0);
            }
        }
        return;
    }
    let parallelism = match threads {
        Threads::One => gemm::Parallelism::None,
        Threads::Pool => gemm::Parallelism::Rayon(0),
    };
    let stride = |s: usize| s as isize; // `check` proved every stride fits an isize
    // gemm computes dst := alpha·dst + beta·lhs·rhs, reading dst only when asked to.
    // SAFETY: `check` proved that every element (r, c) of the three views, at
    // offset + r·row_stride + c·col_stride, lies inside its slice, so each pointer below plus any
    // offset gemm forms from these dimensions and strides stays inside its allocation. The
    // destination is borrowed mutably, so neither factor aliases it, and its rows do not overlap
    // (checked), so gemm's threads write disjoint elements. f32 is one of gemm's element types.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.values.as_mut_ptr().add(dst.offset),
            1,
            stride(dst.row_stride),
            accumulate,
            lhs.values.as_ptr().add(lhs.offset),
            stride(lhs.col_stride),
            stride(lhs.row_stride),
            rhs.values.as_ptr().add(rhs.offset),
            stride(rhs.col_stride),
            stride(rhs.row_stride),
            1.0f32,
            1.0f32,
            false,
            false,
            false,
            parallelism,
        );
    }
}
