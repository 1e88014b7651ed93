//! Matrix products between strided views of plain `f32` buffers, written into a buffer the caller
//! owns ([`multiply`]) or into a new one that is never zeroed first ([`new_products`]), through
//! the same `gemm` crate burn's CPU backend multiplies with.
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
#[allow(unsafe_code)] // gemm's unsafe entry point, behind the checks above it
pub fn multiply(
    dst: ViewMut<'_>,
    lhs: View<'_>,
    rhs: View<'_>,
    accumulate: bool,
    threads: Threads,
) {
    check_chain(dst.rows, dst.cols, &lhs, &rhs);
    dst.check();
    let start = dst.offset.min(dst.values.len());
    // SAFETY: `check` proved that every element (r, c) of the destination, at
    // offset + r·row_stride + c, lies inside its slice (and, where there is one, that the offset
    // does), and that its rows do not overlap. It is borrowed mutably, so no factor aliases it.
    // An initialised slice may be read, so `accumulate` is sound.
    unsafe {
        gemm_into(
            dst.values.as_mut_ptr().add(start),
            dst.row_stride,
            lhs,
            rhs,
            accumulate,
            threads,
        )
    }
}

/// Panics unless `lhs · rhs` is a `rows × cols` matrix and both factors fit their buffers.
fn check_chain(rows: usize, cols: usize, lhs: &View<'_>, rhs: &View<'_>) {
    assert!(
        lhs.cols == rhs.rows && rows == lhs.rows && cols == rhs.cols,
        "matrix product: {} × {} times {} × {} into {} × {}",
        lhs.rows,
        lhs.cols,
        rhs.rows,
        rhs.cols,
        rows,
        cols
    );
    lhs.check("left factor");
    rhs.check("right factor");
}

/// `lhs · rhs` (`rows × cols`, `rows = lhs.rows`, `cols = rhs.cols`) into the row-major matrix at
/// `dst` with `row_stride`, or added onto it when `accumulate`.
///
/// # Safety
/// The factors were checked (`check_chain`). Unless the product is empty, every `dst +
/// r·row_stride + c` (r < rows, c < cols) is a valid place for an f32 write that no other
/// thread touches meanwhile, `row_stride ≥ cols` where there are two rows or more, and
/// `row_stride` fits an isize. With `accumulate` those places are initialised; without it they
/// may be uninitialised: they are written, never read (gemm reads its destination only when
/// asked to add onto it, as BLAS does with β = 0, so no garbage NaN leaks through a 0·dst).
#[allow(unsafe_code)]
unsafe fn gemm_into(
    dst: *mut f32,
    row_stride: usize,
    lhs: View<'_>,
    rhs: View<'_>,
    accumulate: bool,
    threads: Threads,
) {
    let (m, n, k) = (lhs.rows, rhs.cols, lhs.cols);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            for r in 0..m {
                for c in 0..n {
                    // SAFETY: a place of the destination (the caller's contract).
                    unsafe { dst.add(r * row_stride + c).write(0.0) };
                }
            }
        }
        return;
    }
    if narrow_with_unit_stride_rows(&lhs, &rhs) {
        let mut column_major = vec![0.0f32; m * n];
        // SAFETY: a fresh, initialised buffer of m·n values, which the product below writes
        // whole as an m × n column-major matrix (row stride 1, column stride m): every place
        // r + c·m < m·n. Its factors are the caller's, checked.
        unsafe { gemm_strided(column_major.as_mut_ptr(), [1, m], lhs, rhs, false, threads) };
        for r in 0..m {
            for c in 0..n {
                let value = column_major[c * m + r];
                // SAFETY: a place of the destination (the caller's contract); with `accumulate`
                // it is initialised.
                unsafe {
                    let place = dst.add(r * row_stride + c);
                    place.write(if accumulate {
                        place.read() + value
                    } else {
                        value
                    });
                }
            }
        }
        return;
    }
    // SAFETY: the caller's contract, passed on: a row-major destination with unit column stride.
    unsafe { gemm_strided(dst, [row_stride, 1], lhs, rhs, accumulate, threads) }
}

/// The f32 lanes of the micro-kernels gemm picks on this CPU (it dispatches on its own, as
/// `tests/bench` reports): AVX-512's 16, AVX2 + FMA's 8, SSE's 4.
fn gemm_lanes() -> usize {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return 16;
        }
        if std::arch::is_x86_feature_detected!("fma") {
            return 8;
        }
    }
    4
}

/// Whether `lhs · rhs` has few columns (at most half of gemm's vector: the attention's head
/// width of 8 on AVX-512) and many rows, with a left factor whose rows are adjacent (a
/// transposed view: the attention's Pᵀ·dO and dSᵀ·Q). gemm multiplies a row-major destination
/// as its transpose, its vectors along the few columns: half of each 16-lane vector idles (the
/// `x1x6` kernel, a quarter of a CTIN step on AVX-512). Written column-major instead, its
/// vectors run along the rows, which this left factor holds adjacent, so nothing is packed; the
/// m × n result is then copied across (m·n values, against the product's m·n·k). CTIN trained
/// 12 % faster with it on a Zen 5 EPYC with AVX-512. Where 8 columns fill gemm's vector (AVX2),
/// nothing changes.
fn narrow_with_unit_stride_rows(lhs: &View<'_>, rhs: &View<'_>) -> bool {
    let (m, n, lanes) = (lhs.rows, rhs.cols, gemm_lanes());
    2 * n <= lanes && m >= 2 * lanes && lhs.row_stride == 1 && lhs.col_stride != 1
}

/// gemm's `dst = lhs · rhs` (or `+=` when `accumulate`) with the destination's strides
/// `[row stride, column stride]`.
///
/// # Safety
/// As [`gemm_into`]'s, for every place `dst + r·strides[0] + c·strides[1]`, which no two (r, c)
/// share.
#[allow(unsafe_code)]
unsafe fn gemm_strided(
    dst: *mut f32,
    strides: [usize; 2],
    lhs: View<'_>,
    rhs: View<'_>,
    accumulate: bool,
    threads: Threads,
) {
    if threads == Threads::Pool
        && let Some(split) = Bands::of(&lhs, &rhs, rayon::current_num_threads())
    {
        // SAFETY: the bands cover disjoint rows (or columns) of the destination, each a part of
        // the caller's places, with the factors' matching rows (or columns).
        unsafe { split.run(dst, strides, lhs, rhs, accumulate) };
        return;
    }
    let (m, n, k) = (lhs.rows, rhs.cols, lhs.cols);
    let parallelism = match threads {
        Threads::One => gemm::Parallelism::None,
        Threads::Pool => gemm::Parallelism::Rayon(0),
    };
    let stride = |s: usize| s as isize; // `check` proved every stride fits an isize
    // gemm computes dst := alpha·dst + beta·lhs·rhs, reading dst only when asked to.
    // SAFETY: `check` proved that every element (r, c) of both factors, at
    // offset + r·row_stride + c·col_stride, lies inside its slice, so each pointer below plus any
    // offset gemm forms from these dimensions and strides stays inside its allocation; the
    // caller vouches for the destination's places, which neither factor aliases (they are
    // shared borrows, it is written). Its rows do not overlap, so gemm's threads write disjoint
    // elements. f32 is one of gemm's element types.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            stride(strides[1]),
            stride(strides[0]),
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

/// A product on the pool split into one band of the destination per thread, each band a
/// single-threaded gemm call: its rows when the product is taller than wide, else its columns.
///
/// gemm's own threading splits each `kc`-deep slice of the product into micro-tile jobs, with
/// two rayon rounds (packing, then the jobs) per slice; one band per thread waits once per
/// product. Measured alone on a Zen 5 EPYC (AVX-512), the split was within the noise: R-ResNet
/// `cpu` at 2 threads trained 2 % faster and evaluated 2 % slower over three A B B A rounds
/// (what kept R-ResNet from its second thread was the serial weight reorder, see
/// `batched_conv::taps_major`). Each band packs the whole of the other factor, a cost of
/// (other side)·k against its (band)·(other side)·k of work. Each element is still one gemm
/// call's sum over the whole depth, so results agree with a single thread's to float rounding
/// (bit for bit wherever gemm picks the same depth blocks).
#[derive(Debug, Clone, Copy)]
struct Bands {
    /// Along the destination's rows (else its columns).
    rows: bool,
    /// Rows (or columns) per band, a multiple of [`Bands::ALIGN`] except the last band's.
    width: usize,
    count: usize,
}

impl Bands {
    /// Band widths are multiples of this (AVX-512's vector of f32), so a band boundary splits
    /// at most one of gemm's micro-tiles: finer than a tile height, for bands of equal work.
    const ALIGN: usize = 16;

    /// The split of `lhs · rhs` over `threads`, or `None` where gemm's own is left to decide:
    /// one thread, a product below gemm's own threading threshold (too small to share), or
    /// too few rows and columns for one aligned band per thread.
    fn of(lhs: &View<'_>, rhs: &View<'_>, threads: usize) -> Option<Bands> {
        let (m, n, k) = (lhs.rows, rhs.cols, lhs.cols);
        let work = m.saturating_mul(n).saturating_mul(k);
        if threads < 2 || work < threads.saturating_mul(gemm::get_threading_threshold()) {
            return None;
        }
        let rows = m >= n;
        let length = if rows { m } else { n };
        let width = length.div_ceil(threads).div_ceil(Self::ALIGN) * Self::ALIGN;
        let count = length.div_ceil(width);
        (count >= 2).then_some(Bands { rows, width, count })
    }

    /// The bands' products in parallel on the pool, each on one thread.
    ///
    /// # Safety
    /// As [`gemm_strided`]'s.
    #[allow(unsafe_code)]
    unsafe fn run(
        self,
        dst: *mut f32,
        strides: [usize; 2],
        lhs: View<'_>,
        rhs: View<'_>,
        accumulate: bool,
    ) {
        use rayon::prelude::*;
        let length = if self.rows { lhs.rows } else { rhs.cols };
        let base = Destination(dst);
        (0..self.count).into_par_iter().for_each(|band| {
            let first = band * self.width;
            let width = self.width.min(length - first);
            let (lhs, rhs, offset) = if self.rows {
                let lhs = View {
                    offset: lhs.offset + first * lhs.row_stride,
                    rows: width,
                    ..lhs
                };
                (lhs, rhs, first * strides[0])
            } else {
                let rhs = View {
                    offset: rhs.offset + first * rhs.col_stride,
                    cols: width,
                    ..rhs
                };
                (lhs, rhs, first * strides[1])
            };
            // SAFETY: band `band` is the destination's rows (or columns) first..first + width,
            // the places dst + r·strides[0] + c·strides[1] with r (or c) in that range: places
            // of the caller's, which no other band shares, at `offset` from `dst`. Its factor is
            // the same rows (or columns) of the caller's, inside the checked view.
            unsafe { gemm_strided(base.at(offset), strides, lhs, rhs, accumulate, Threads::One) };
        });
    }
}

/// Where the matrices of [`new_products`] lie in the buffer it returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// `[count, rows, cols]`: one matrix after the other (a batch of products).
    Stacked,
    /// `[rows, count · cols]`: matrix i is columns `i·cols..(i+1)·cols` of every row (the
    /// groups of a grouped product side by side, as the next layer reads them).
    SideBySide,
}

/// How [`new_products`] uses the run's thread pool.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Spread {
    /// The matrices in parallel, each product on one thread: many small products.
    AcrossMatrices,
    /// One matrix after the other, each product on the whole pool: few large ones.
    WithinProducts,
}

/// A new buffer of `count` products of `rows × cols` each, laid out as `layout`: matrix `i` is
/// `lhs · rhs` for `(lhs, rhs) = factors(i)`.
///
/// Where a zeroed buffer that [`multiply`] then overwrites is written twice (the zeroing is
/// 3–6 % of a training step in a profile, all of it on one thread), this one is written once:
/// the products write every value of it, and only then does the buffer take its length, so no
/// value is ever read before it is written. Panics (with nothing returned) when a product's
/// factors do not chain to `rows × cols` or do not fit their buffers.
#[allow(unsafe_code)]
pub fn new_products<'a>(
    count: usize,
    rows: usize,
    cols: usize,
    layout: Layout,
    spread: Spread,
    factors: impl Fn(usize) -> (View<'a>, View<'a>) + Sync,
) -> Vec<f32> {
    let len = count
        .checked_mul(rows)
        .and_then(|n| n.checked_mul(cols))
        .expect("new_products: count × rows × cols overflows");
    if len == 0 {
        return Vec::new();
    }
    let (matrix_stride, row_stride) = match layout {
        Layout::Stacked => (rows * cols, cols),
        Layout::SideBySide => (cols, count * cols),
    };
    // The product of `len` ≤ isize::MAX values' worth of bytes was allocated, so the stride fits.
    let mut out = Vec::<f32>::with_capacity(len);
    let base = Destination(out.as_mut_ptr());
    let write = |i: usize, threads: Threads| {
        let (lhs, rhs) = factors(i);
        check_chain(rows, cols, &lhs, &rhs);
        // SAFETY: matrix i's (r, c) is out[i·matrix_stride + r·row_stride + c]. Stacked, that
        // is i·rows·cols + r·cols + c; side by side, i·cols + r·count·cols + c. Either way the
        // map from (i, r, c) to the index is one-to-one onto 0..len, so every place is inside
        // the capacity, and no two products (on whichever threads) write the same one. The
        // buffer is not read until `set_len` below, after every product has returned.
        unsafe {
            gemm_into(
                base.at(i * matrix_stride),
                row_stride,
                lhs,
                rhs,
                false,
                threads,
            )
        }
    };
    match spread {
        Spread::AcrossMatrices => {
            use rayon::prelude::*;
            (0..count)
                .into_par_iter()
                .for_each(|i| write(i, Threads::One));
        }
        Spread::WithinProducts => (0..count).for_each(|i| write(i, Threads::Pool)),
    }
    // SAFETY: the products above wrote all `len` values (the map onto 0..len is one-to-one and
    // there are count·rows·cols = len of them), each an f32. A panic in any of them unwinds past
    // this line, and the Vec is dropped with length 0, never read.
    unsafe { out.set_len(len) };
    out
}

/// The base pointer of [`new_products`]' buffer (or of a destination split into [`Bands`]),
/// shared by the threads that write disjoint parts of it.
struct Destination(*mut f32);

// SAFETY: the pointer is only offset and written through by `new_products` and `Bands::run`, whose
// products write disjoint places (see there); the buffer outlives every thread's use of it.
#[allow(unsafe_code)]
unsafe impl Sync for Destination {}

impl Destination {
    /// The place `offset` values from the base.
    ///
    /// # Safety
    /// `offset` lies within the buffer's capacity.
    #[allow(unsafe_code)]
    unsafe fn at(&self, offset: usize) -> *mut f32 {
        // SAFETY: the caller's contract.
        unsafe { self.0.add(offset) }
    }
}
