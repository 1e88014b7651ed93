//! The fused operations (`model::kernels`) against burn's own layers, forward and backward; the
//! allocator's reuse of freed memory; the fast exponential.

use burn::tensor::{Device, Tensor, TensorData};
use ctin_exp::model::Noise;
use ctin_exp::spec::SizePreset;

/// A tensor of a fixed, unstructured sequence in [-1.5, 1.5), different for each seed.
fn unstructured_tensor(shape: [usize; 3], seed: u64, device: &Device) -> Tensor<3> {
    let n: usize = shape.iter().product();
    let values: Vec<f32> = (0..n)
        .map(|i| {
            let x = ((i as u64 + 1) * 2_654_435_761 + seed * 40_503) % 10_007;
            x as f32 / 10_007.0 * 3.0 - 1.5
        })
        .collect();
    Tensor::<3>::from_data(TensorData::new(values, shape), device)
}

fn flat(t: Tensor<3>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap()
}

/// Every element within `tolerance`, relative to 1 + |theirs|.
fn assert_close_relative(what: &str, ours: &[f32], theirs: &[f32], tolerance: f32) {
    assert_eq!(ours.len(), theirs.len(), "{what}");
    let worst = ours
        .iter()
        .zip(theirs)
        .map(|(a, b)| (a - b).abs() / (1.0 + b.abs()))
        .fold(0.0f32, f32::max);
    assert!(worst < tolerance, "{what}: differs by {worst}");
}

/// The faster LSTM forward (`model::recurrent`) against burn's own, on the same module: outputs,
/// the input's gradient and every weight's and bias's gradient agree to float rounding; forwards
/// and backwards in time, with and without biases, for windows shorter than a slicing block and
/// as long as the paper's, and for the BiLSTM CTIN uses.
#[test]
fn the_fast_lstm_matches_burns_forward_and_gradients() {
    use burn::nn::{BiLstm, BiLstmConfig, Linear, Lstm, LstmConfig};
    use ctin_exp::model::recurrent;
    let device = Device::flex().autodiff();
    let tensor = |shape: [usize; 3], seed: u64| unstructured_tensor(shape, seed, &device);
    let assert_close =
        |what: &str, ours: &[f32], theirs: &[f32]| assert_close_relative(what, ours, theirs, 1e-5);
    // Every parameter's gradient, flattened, in a fixed order.
    let linear_grads = |linear: &Linear, gradients: &burn::tensor::Gradients| -> Vec<f32> {
        let mut out = linear
            .weight
            .val()
            .grad(gradients)
            .unwrap()
            .into_data()
            .try_into_vec::<f32>()
            .unwrap();
        if let Some(bias) = &linear.bias {
            out.extend(
                bias.val()
                    .grad(gradients)
                    .unwrap()
                    .into_data()
                    .try_into_vec::<f32>()
                    .unwrap(),
            );
        }
        out
    };
    let lstm_grads = |lstm: &Lstm, gradients: &burn::tensor::Gradients| -> Vec<f32> {
        let gates = [
            &lstm.input_gate,
            lstm.forget_gate.as_ref().unwrap(),
            &lstm.output_gate,
            &lstm.cell_gate,
        ];
        gates
            .iter()
            .flat_map(|g| {
                let mut v = linear_grads(&g.input_transform, gradients);
                v.extend(linear_grads(&g.hidden_transform, gradients));
                v
            })
            .collect()
    };
    // The batch is split over the pool's threads: 3 sequences over 2 threads and 5 over 3 make
    // uneven shares, 2 over 4 a share per sequence with threads left idle.
    for (d_in, h, t, reverse, bias, batch, threads) in [
        (6, 16, 40, false, true, 3, 2),
        (12, 8, 40, true, true, 5, 3),
        (5, 4, 3, false, false, 2, 4),
        (6, 8, 200, true, true, 3, 1),
        (3, 5, 1, false, true, 4, 2),
        (3, 5, 1, true, true, 4, 2),
        // Widths past one block of the cell's passes (`vector::BLOCK`), with and without a tail.
        (6, 37, 20, false, true, 3, 2),
        (4, 64, 12, true, true, 2, 2),
    ] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let lstm = LstmConfig::new(d_in, h, bias)
            .with_reverse(reverse)
            .init(&device);
        let weights = tensor([batch, t, h], 7);
        let run = |fast: bool| {
            let x = tensor([batch, t, d_in], 1).require_grad();
            let out = if fast {
                recurrent::lstm_forward(&lstm, x.clone())
            } else {
                lstm.forward(x.clone(), None).0
            };
            let gradients = (out.clone() * weights.clone()).sum().backward();
            let dx = flat(x.grad(&gradients).unwrap());
            (flat(out), dx, lstm_grads(&lstm, &gradients))
        };
        let (ours, theirs) = (pool.install(|| run(true)), run(false));
        let case = format!(
            "d_in {d_in}, H {h}, T {t}, reverse {reverse}, bias {bias}, batch {batch} on {threads} threads"
        );
        assert_close(&format!("{case}: output"), &ours.0, &theirs.0);
        // Evaluation (no autodiff: the pass that keeps only one step's state) agrees too.
        let evaluation = {
            use burn::module::Module;
            let x = unstructured_tensor([batch, t, d_in], 1, &Device::flex());
            pool.install(|| flat(recurrent::lstm_forward(&lstm.valid(), x)))
        };
        assert_close(&format!("{case}: evaluation"), &evaluation, &theirs.0);
        assert_close(&format!("{case}: input gradient"), &ours.1, &theirs.1);
        assert_close(&format!("{case}: parameter gradients"), &ours.2, &theirs.2);
    }
    let bilstm = BiLstmConfig::new(8, 4, true).init(&device);
    let weights = tensor([2, 30, 8], 9);
    let run = |fast: bool, bilstm: &BiLstm| {
        let x = tensor([2, 30, 8], 3).require_grad();
        let out = if fast {
            recurrent::bilstm_forward(bilstm, x.clone())
        } else {
            bilstm.forward(x.clone(), None).0
        };
        let gradients = (out.clone() * weights.clone()).sum().backward();
        let mut params = lstm_grads(&bilstm.forward, &gradients);
        params.extend(lstm_grads(&bilstm.reverse, &gradients));
        (flat(out), flat(x.grad(&gradients).unwrap()), params)
    };
    let (ours, theirs) = (run(true, &bilstm), run(false, &bilstm));
    assert_close("BiLSTM output", &ours.0, &theirs.0);
    assert_close("BiLSTM input gradient", &ours.1, &theirs.1);
    assert_close("BiLSTM parameter gradients", &ours.2, &theirs.2);

    // A NaN in one sequence's input poisons that sequence from its step on, as in burn's, and
    // no other sequence.
    let lstm = LstmConfig::new(4, 6, true).init(&device);
    let mut values = flat(tensor([2, 10, 4], 5));
    values[(10 + 3) * 4 + 1] = f32::NAN; // sequence 1, step 3
    let x = Tensor::<3>::from_data(TensorData::new(values, [2, 10, 4]), &device);
    let nan_pattern =
        |out: Tensor<3>| -> Vec<bool> { flat(out).iter().map(|v| v.is_nan()).collect() };
    let ours = nan_pattern(recurrent::lstm_forward(&lstm, x.clone()));
    let theirs = nan_pattern(lstm.forward(x, None).0);
    assert_eq!(ours, theirs);
    assert!(
        ours[..10 * 6].iter().all(|&nan| !nan),
        "sequence 0 stays finite"
    );
    assert!(
        ours[(10 + 3) * 6..].iter().all(|&nan| nan),
        "sequence 1 is NaN from step 3"
    );
}

/// The fused PReLU (`model::kernels::prelu`, R-TCN's) against burn's own on the same module:
/// output, the input's gradient and the slope's, over several parallel chunks, with zeros (not
/// scaled) and a NaN (passed through) in the input; in evaluation too.
#[test]
fn the_fused_prelu_matches_burns_forward_and_gradients() {
    use burn::module::Module;
    use burn::nn::PReluConfig;
    use ctin_exp::model::kernels::prelu::prelu;
    let device = Device::flex().autodiff();
    let module = PReluConfig::new().with_alpha(0.3).init(&device);
    let mut values = flat(unstructured_tensor([3, 50, 300], 4, &device));
    values[7] = 0.0;
    values[40_000] = -0.0;
    let weights = unstructured_tensor([3, 50, 300], 8, &device);
    let run = |fast: bool, values: Vec<f32>| {
        let x =
            Tensor::<3>::from_data(TensorData::new(values, [3, 50, 300]), &device).require_grad();
        let y = if fast {
            prelu(&module, x.clone())
        } else {
            module.forward(x.clone())
        };
        let gradients = (y.clone() * weights.clone()).sum().backward();
        let slope = module
            .alpha
            .val()
            .grad(&gradients)
            .unwrap()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        (flat(y), flat(x.grad(&gradients).unwrap()), slope)
    };
    let (ours, theirs) = (run(true, values.clone()), run(false, values.clone()));
    assert_close_relative("PReLU output", &ours.0, &theirs.0, 1e-6);
    assert_close_relative("PReLU input gradient", &ours.1, &theirs.1, 1e-6);
    assert_close_relative("PReLU slope gradient", &ours.2, &theirs.2, 1e-4);
    let evaluation = {
        let x = Tensor::<3>::from_data(
            TensorData::new(values.clone(), [3, 50, 300]),
            &Device::flex(),
        );
        flat(prelu(&module.valid(), x))
    };
    assert_close_relative("PReLU evaluation", &evaluation, &theirs.0, 1e-6);
    // In place only when nothing else holds the input: a tensor the caller kept is unchanged.
    let kept = Tensor::<3>::from_data(
        TensorData::new(values.clone(), [3, 50, 300]),
        &Device::flex(),
    );
    let _ = prelu(&module.valid(), kept.clone());
    assert_eq!(flat(kept), values, "the caller's input is unchanged");
    let mut with_nan = values;
    with_nan[12_345] = f32::NAN;
    let (ours, theirs) = (run(true, with_nan.clone()), run(false, with_nan));
    assert!(ours.0[12_345].is_nan(), "NaN passes through");
    assert!(
        ours.2[0].is_nan() && theirs.2[0].is_nan(),
        "a NaN input makes the slope's gradient NaN, as in burn's: {} and {}",
        ours.2[0],
        theirs.2[0]
    );
}

/// A reproducible stream of numbers below the bound each call names (a linear congruential
/// generator: shapes and flags for the product tests, no crate needed).
fn small_numbers(seed: u64) -> impl FnMut(usize) -> usize {
    let mut state = seed;
    move |bound: usize| {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((state >> 33) as usize) % bound
    }
}

/// The strided matrix products (`model::kernels::product` over gemm, and the fused LSTM's packed
/// one, `packed_product`) against a plain triple loop, over shapes (narrow ones among them),
/// offsets, padded and transposed views, with and without accumulating, on one thread and on
/// the pool; nothing outside the destination view is written. The last cases are large enough
/// for a product on the pool to be split into one band per thread (tall ones by rows, wide
/// ones by columns, narrow ones through the column-major path), on pools of 2 and 3 threads,
/// so a band that missed its rows, overlapped its neighbour's or ran past the last shows.
#[test]
fn the_strided_product_matches_a_plain_triple_loop() {
    use ctin_exp::model::kernels::packed_product::multiply_packed_once;
    use ctin_exp::model::kernels::product::{Threads, View, ViewMut, multiply};
    let pools = [2, 3].map(|threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
    });
    let mut next = small_numbers(12_345u64);
    for case in 0..336 {
        // Every fourth product narrow (≤ 8 columns, many rows: the attention's head width),
        // which gemm makes column-major when the left factor is transposed.
        let (m, n, k) = match case {
            // Above three times gemm's threading threshold (48·48·256): split into bands.
            300.. => match case % 3 {
                0 => (next(400) + 800, next(40) + 30, next(40) + 80),
                1 => (next(40) + 30, next(400) + 800, next(40) + 80),
                _ => (next(3000) + 3000, next(4) + 5, next(40) + 120),
            },
            _ if case % 4 == 0 => (next(60) + 32, next(8) + 1, next(50)),
            _ => (next(40), next(70) + 1, next(50)),
        };
        let (lhs_t, rhs_t) = (next(2) == 1, next(2) == 1);
        let (pad_lhs, pad_rhs, pad_dst) = (next(5), next(5), next(5));
        let (off_lhs, off_rhs, off_dst) = (next(7), next(7), next(7));
        let accumulate = next(2) == 1;
        let threads = if case >= 300 || next(2) == 1 {
            Threads::Pool
        } else {
            Threads::One
        };
        let lhs_t = lhs_t || (case >= 300 && case % 3 == 2);
        // A matrix stored as `stored_rows × stored_cols` (+ padding), viewed as `rows × cols`.
        let matrix =
            |rows: usize, cols: usize, transposed: bool, pad: usize, offset: usize, seed: f32| {
                let (stored_rows, stored_cols) = if transposed {
                    (cols, rows)
                } else {
                    (rows, cols)
                };
                let stride = stored_cols + pad;
                let values: Vec<f32> = (0..offset + stored_rows * stride)
                    .map(|i| (i as f32 * 0.37 + seed).sin() * 2.0)
                    .collect();
                let (row_stride, col_stride) = if transposed { (1, stride) } else { (stride, 1) };
                (values, row_stride, col_stride)
            };
        let (a, a_rs, a_cs) = matrix(m, k, lhs_t, pad_lhs, off_lhs, 1.0);
        let (b, b_rs, b_cs) = matrix(k, n, rhs_t, pad_rhs, off_rhs, 2.0);
        let dst_stride = n + pad_dst;
        let before: Vec<f32> = (0..off_dst + m * dst_stride)
            .map(|i| i as f32 * 0.01 - 1.0)
            .collect();
        let mut ours = before.clone();
        let mut expected = before.clone();
        for r in 0..m {
            for c in 0..n {
                let product: f32 = (0..k)
                    .map(|j| a[off_lhs + r * a_rs + j * a_cs] * b[off_rhs + j * b_rs + c * b_cs])
                    .sum();
                let at = off_dst + r * dst_stride + c;
                expected[at] = if accumulate {
                    expected[at] + product
                } else {
                    product
                };
            }
        }
        let lhs = View {
            values: &a,
            offset: off_lhs,
            rows: m,
            cols: k,
            row_stride: a_rs,
            col_stride: a_cs,
        };
        let rhs = View {
            values: &b,
            offset: off_rhs,
            rows: k,
            cols: n,
            row_stride: b_rs,
            col_stride: b_cs,
        };
        let destination = |values| ViewMut {
            values,
            offset: off_dst,
            rows: m,
            cols: n,
            row_stride: dst_stride,
        };
        pools[case % 2].install(|| multiply(destination(&mut ours), lhs, rhs, accumulate, threads));
        // The fused LSTM's packed product (its left factor's rows contiguous) on the same views.
        let mut packed = before.clone();
        if !lhs_t {
            multiply_packed_once(destination(&mut packed), lhs, rhs, accumulate);
        } else {
            packed.clone_from(&expected);
        }
        for (what, result) in [("gemm", &ours), ("packed", &packed)] {
            for (i, (o, e)) in result.iter().zip(&expected).enumerate() {
                assert!(
                    (o - e).abs() <= 1e-4 * (1.0 + e.abs()),
                    "case {case}, {what} ({m}×{k} · {k}×{n}, accumulate {accumulate}): element {i} is {o}, expected {e}"
                );
            }
        }
    }
}

/// `new_products` writes every value of its buffer and reads none: against the zeroed buffer
/// that `multiply` overwrites, in both layouts and both spreads, with empty products and a depth
/// of 0 among them, and with the memory it is handed poisoned with NaN first (the block just freed
/// is the one the allocator hands back), so a product that added onto its destination, or left a
/// value unwritten, shows as NaN.
#[test]
fn products_into_new_buffers_write_every_value_and_read_none() {
    use ctin_exp::model::kernels::product::{
        Layout, Spread, Threads, View, ViewMut, multiply, new_products,
    };
    let mut next = small_numbers(99_991u64);
    let mut poisoned = 0;
    for case in 0..400 {
        // The last cases are large enough for gemm to split a product over the pool.
        let large = case >= 390;
        let (count, rows, cols, depth) = if large {
            (1 + next(3), 150 + next(100), 40 + next(40), 60 + next(60))
        } else {
            (next(4), next(12), next(12), next(10))
        };
        let layout = if next(2) == 1 {
            Layout::Stacked
        } else {
            Layout::SideBySide
        };
        let spread = if next(2) == 1 {
            Spread::AcrossMatrices
        } else {
            Spread::WithinProducts
        };
        let (lhs_t, rhs_t) = (next(2) == 1, next(2) == 1);
        let values = |i: usize, n: usize, seed: f32| -> Vec<f32> {
            (0..n)
                .map(|j| ((i * 31 + j) as f32 * 0.37 + seed).sin())
                .collect()
        };
        let lefts: Vec<Vec<f32>> = (0..count).map(|i| values(i, rows * depth, 1.0)).collect();
        let rights: Vec<Vec<f32>> = (0..count).map(|i| values(i, depth * cols, 2.0)).collect();
        // A stored transposed matrix, `cols × rows` row-major, viewed as `rows × cols`.
        fn view(v: &[f32], r: usize, c: usize, transposed: bool) -> View<'_> {
            if transposed {
                View {
                    values: v,
                    offset: 0,
                    rows: r,
                    cols: c,
                    row_stride: 1,
                    col_stride: r,
                }
            } else {
                View::row_major(v, r, c)
            }
        }
        let factors = |i: usize| {
            (
                view(&lefts[i], rows, depth, lhs_t),
                view(&rights[i], depth, cols, rhs_t),
            )
        };
        let len = count * rows * cols;
        let mut expected = vec![0.0f32; len];
        for i in 0..count {
            let (offset, row_stride) = match layout {
                Layout::Stacked => (i * rows * cols, cols),
                Layout::SideBySide => (i * cols, count * cols),
            };
            let (lhs, rhs) = factors(i);
            let dst = ViewMut {
                values: &mut expected,
                offset,
                rows,
                cols,
                row_stride,
            };
            multiply(dst, lhs, rhs, false, Threads::One);
        }
        // The block `new_products` allocates is the one this frees (same size, nothing between).
        let poison = vec![f32::NAN; len];
        let poison_at = poison.as_ptr() as usize;
        drop(poison);
        let ours = new_products(count, rows, cols, layout, spread, factors);
        if len > 0 && ours.as_ptr() as usize == poison_at {
            poisoned += 1;
        }
        assert_eq!(ours.len(), len, "case {case}: the buffer's length");
        for (at, (o, e)) in ours.iter().zip(&expected).enumerate() {
            assert!(
                !o.is_nan(),
                "case {case} ({count} × {rows} × {cols}, depth {depth}, {layout:?}, {spread:?}): \
                 value {at} is NaN: the product read its destination, or left it unwritten"
            );
            assert!(
                (o - e).abs() <= 1e-5 * (1.0 + e.abs()),
                "case {case} ({layout:?}, {spread:?}): value {at} is {o}, the zeroed path's {e}"
            );
        }
    }
    // Without the poison landing the test would prove nothing about unwritten values.
    assert!(
        poisoned > 100,
        "the allocator handed back the poisoned block in only {poisoned} cases"
    );
}

/// `new_written` hands back exactly what its chunks wrote, on memory poisoned with NaN first, and
/// refuses (panics) a chunk that writes fewer or more values than it holds.
#[test]
fn a_buffer_written_by_chunks_holds_what_they_wrote_and_refuses_a_short_one() {
    use ctin_exp::model::kernels::flex_buffers::new_written;
    for (len, chunk) in [
        (0, 4),
        (1, 1),
        (7, 3),
        (64, 8),
        (100, 7),
        (1000, 1000),
        (1000, 33),
    ] {
        let pattern = |i: usize| {
            if i.is_multiple_of(5) {
                0.0
            } else {
                i as f32 * 0.5
            }
        };
        drop(vec![f32::NAN; len]);
        let written = new_written(len, chunk, |c, out| {
            let start = c * chunk;
            let end = (start + chunk).min(len);
            // Values and zeros in runs, as the convolution's gather writes them.
            let mut at = start;
            while at < end {
                if pattern(at) == 0.0 {
                    out.zeros(1);
                    at += 1;
                } else {
                    let run = (at..end).take_while(|&i| pattern(i) != 0.0).count();
                    let values: Vec<f32> = (at..at + run).map(pattern).collect();
                    out.extend(&values);
                    at += run;
                }
            }
        });
        let expected: Vec<f32> = (0..len).map(pattern).collect();
        assert_eq!(written, expected, "{len} values in chunks of {chunk}");
    }
    for (what, count) in [("short", 2), ("long", 4)] {
        let refused = std::panic::catch_unwind(|| {
            new_written(9, 3, |c, out| out.zeros(if c == 1 { count } else { 3 }))
        });
        assert!(refused.is_err(), "a {what} chunk was accepted");
    }
}

/// A view that does not fit its buffer, shapes that do not chain, or a destination whose rows
/// overlap: refused with a panic before anything is read or written.
#[test]
fn the_strided_product_refuses_views_outside_their_buffers() {
    use ctin_exp::model::kernels::product::{Threads, View, ViewMut, multiply};
    let a = vec![1.0f32; 12];
    let b = vec![1.0f32; 12];
    let attempt = |dst_len: usize, dst_stride: usize, lhs: View<'_>, rhs: View<'_>| {
        let mut dst = vec![7.0f32; dst_len];
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            multiply(
                ViewMut {
                    values: &mut dst,
                    offset: 0,
                    rows: lhs.rows,
                    cols: rhs.cols,
                    row_stride: dst_stride,
                },
                lhs,
                rhs,
                false,
                Threads::One,
            )
        }));
        (outcome.is_err(), dst.iter().all(|&v| v == 7.0))
    };
    let fits = View::row_major(&a, 3, 4);
    let fits_rhs = View::row_major(&b, 4, 3);
    assert_eq!(
        attempt(9, 3, fits, fits_rhs),
        (false, false),
        "a product that fits is made"
    );
    let long = View { rows: 4, ..fits };
    let long_rhs = View {
        rows: 4,
        cols: 3,
        row_stride: 3,
        col_stride: 1,
        values: &b,
        offset: 0,
    };
    assert_eq!(
        attempt(12, 3, long, long_rhs),
        (true, true),
        "left factor past its buffer"
    );
    let shifted = View {
        offset: 1,
        ..fits_rhs
    };
    assert_eq!(
        attempt(9, 3, fits, shifted),
        (true, true),
        "right factor past its buffer"
    );
    assert_eq!(
        attempt(8, 3, fits, fits_rhs),
        (true, true),
        "destination past its buffer"
    );
    assert_eq!(
        attempt(9, 2, fits, fits_rhs),
        (true, true),
        "destination rows overlapping"
    );
    // One row, so the stride multiplies nothing, but gemm would see it wrapped to −1.
    let huge = View {
        rows: 1,
        row_stride: usize::MAX,
        ..fits
    };
    assert_eq!(
        attempt(9, 3, huge, fits_rhs),
        (true, true),
        "a stride past isize::MAX"
    );
    let wrong = View::row_major(&b, 3, 4);
    assert_eq!(
        attempt(12, 4, fits, wrong),
        (true, true),
        "shapes that do not chain"
    );
    // A new buffer's products are refused the same way, on any matrix of them.
    use ctin_exp::model::kernels::product::{Layout, Spread, new_products};
    for spread in [Spread::AcrossMatrices, Spread::WithinProducts] {
        for (what, bad) in [
            ("shapes that do not chain", wrong),
            ("past its buffer", shifted),
        ] {
            let refused = std::panic::catch_unwind(|| {
                new_products(3, 3, 3, Layout::SideBySide, spread, |i| {
                    (fits, if i == 2 { bad } else { fits_rhs })
                })
            });
            assert!(refused.is_err(), "new_products: {what} ({spread:?})");
        }
    }
}

/// The fused LSTM's sigmoid and tanh against f64's: within a few units in the last place
/// wherever the result is a normal f32 of some size, exact in sign and limits, NaN kept.
#[test]
fn the_fast_sigmoid_and_tanh_are_close_to_exact() {
    use ctin_exp::model::vector::{
        MulAdd, sigmoid, sigmoid_with, tanh, tanh_with, with_vector_units_and_fma,
    };
    let ulps = |ours: f32, exact: f64| {
        let ulp = f32::EPSILON as f64 * exact.abs().max(f32::MIN_POSITIVE as f64);
        (ours as f64 - exact).abs() / ulp
    };
    // Separate multiply-adds, and this process's copy's own (fused where it has FMA), as the
    // LSTM cell calls them.
    let this_copy = with_vector_units_and_fma(|mul_add| mul_add);
    for mul_add in [MulAdd::SEPARATE, this_copy] {
        let (mut worst_sigmoid, mut worst_tanh) = (0.0f64, 0.0f64);
        for i in 0..=2_000_000u32 {
            let x = -40.0f32 + 80.0 * i as f32 / 2_000_000.0;
            let xd = x as f64;
            let exact = 1.0 / (1.0 + (-xd).exp());
            worst_sigmoid = worst_sigmoid.max(ulps(sigmoid_with(x, mul_add), exact));
            worst_tanh = worst_tanh.max(ulps(tanh_with(x, mul_add), xd.tanh()));
        }
        assert!(
            worst_sigmoid <= 6.0,
            "sigmoid ({mul_add:?}): worst error {worst_sigmoid} ulp"
        );
        assert!(
            worst_tanh <= 12.0,
            "tanh ({mul_add:?}): worst error {worst_tanh} ulp"
        );
    }
    for tiny in [1e-30f32, -1e-30, 1e-8, -3e-5] {
        assert!(
            ulps(tanh(tiny), (tiny as f64).tanh()) <= 1.0,
            "tanh({tiny})"
        );
    }
    assert_eq!((tanh(0.0), tanh(50.0), tanh(-50.0)), (0.0, 1.0, -1.0));
    assert_eq!((tanh(f32::INFINITY), tanh(f32::NEG_INFINITY)), (1.0, -1.0));
    assert_eq!(
        (sigmoid(0.0), sigmoid(100.0), sigmoid(f32::INFINITY)),
        (0.5, 1.0, 1.0)
    );
    for x in [-100.0f32, f32::NEG_INFINITY] {
        assert!((0.0..2e-38).contains(&sigmoid(x)), "sigmoid({x})");
    }
    assert!(sigmoid(f32::NAN).is_nan() && tanh(f32::NAN).is_nan());
}

/// The batched convolution (`model::batched_conv`) against burn's own, on the same module:
/// outputs, the input's gradient and the weight's and bias's gradients agree to float rounding,
/// for every kernel, stride, padding, dilation and grouping the networks use and some they do
/// not; grouped ones in evaluation (no autodiff) too, where they are batched as well.
#[test]
fn the_batched_convolution_matches_burns_forward_and_gradients() {
    use burn::module::Module;
    use burn::nn::PaddingConfig1d;
    use burn::nn::conv::Conv1dConfig;
    use burn::tensor::ops::PadMode;
    use ctin_exp::model::batched_conv;
    let device = Device::flex().autodiff();
    let tensor = |shape: [usize; 3], seed: u64| unstructured_tensor(shape, seed, &device);
    let assert_close =
        |what: &str, ours: &[f32], theirs: &[f32]| assert_close_relative(what, ours, theirs, 1e-4);
    // (in, out, kernel, stride, padding, dilation, bias, length, groups): R-ResNet's input
    // convolution, its k3 / stride 2 / 1×1 downsample shapes down to 7 samples, R-TCN's causal
    // dilated one (left padding only), CTIN's same-padded ones, the local attention's grouped
    // key convolution, and odd lengths where a stride drops a sample.
    for (cin, cout, kernel, stride, padding, dilation, bias, length, groups) in [
        (6, 8, 7, 2, (3, 3), 1, false, 200, 1),
        (8, 8, 3, 1, (1, 1), 1, false, 50, 1),
        (8, 16, 3, 2, (1, 1), 1, false, 13, 1),
        (8, 16, 1, 2, (0, 0), 1, false, 13, 1),
        (16, 12, 1, 1, (0, 0), 1, true, 7, 1),
        (6, 10, 3, 1, (8, 0), 4, true, 40, 1),
        (5, 7, 5, 3, (2, 1), 2, true, 31, 1),
        (8, 8, 3, 1, (1, 1), 1, false, 50, 4),
        (12, 6, 3, 2, (1, 1), 1, true, 25, 3),
        (12, 6, 3, 2, (1, 2), 1, true, 25, 1),
        (12, 6, 3, 2, (1, 2), 1, false, 25, 3),
        (6, 4, 5, 1, (4, 0), 2, true, 17, 2),
    ] {
        let conv = Conv1dConfig::new(cin, cout, kernel)
            .with_stride(stride)
            .with_dilation(dilation)
            .with_padding(PaddingConfig1d::Explicit(padding.0, padding.1))
            .with_bias(bias)
            .with_groups(groups)
            .init(&device);
        // burn's reference: its convolution without padding, on the input padded by burn's pad
        // and cut to the samples the taps read. (burn 0.22's grouped convolution gets the
        // weight's gradient wrong where a stride leaves input samples unread, padded or not: this
        // test's (1, 2) case, where its (1, 1) twin, the same convolution, agrees.)
        let span = dilation * (kernel - 1) + 1;
        let read = (length + padding.0 + padding.1 - span) / stride * stride + span;
        let mut unpadded = Conv1dConfig::new(cin, cout, kernel)
            .with_stride(stride)
            .with_dilation(dilation)
            .with_padding(PaddingConfig1d::Valid)
            .with_bias(bias)
            .with_groups(groups)
            .init(&device);
        unpadded.weight = conv.weight.clone();
        unpadded.bias = conv.bias.clone();
        let run = |batched: bool| {
            let x = tensor([3, cin, length], 1).require_grad();
            let out = if batched {
                batched_conv::conv1d(&conv, x.clone())
            } else {
                let padded = x.clone().pad([(0, 0), padding], PadMode::Constant(0.0));
                unpadded.forward(padded.slice([0..3, 0..cin, 0..read]))
            };
            let weights = tensor(out.dims(), 7);
            let gradients = (out.clone() * weights).sum().backward();
            let mut parameters = flat(conv.weight.val().grad(&gradients).unwrap());
            if let Some(bias) = &conv.bias {
                let grad = bias.val().grad(&gradients).unwrap();
                parameters.extend(grad.into_data().try_into_vec::<f32>().unwrap());
            }
            (
                out.dims(),
                flat(out),
                flat(x.grad(&gradients).unwrap()),
                parameters,
            )
        };
        let (ours, theirs) = (run(true), run(false));
        let case = format!(
            "{cin}→{cout}, k {kernel}, stride {stride}, padding {padding:?}, dilation {dilation}, length {length}, groups {groups}"
        );
        assert_eq!(ours.0, theirs.0, "{case}: shape");
        assert_close(&format!("{case}: output"), &ours.1, &theirs.1);
        assert_close(&format!("{case}: input gradient"), &ours.2, &theirs.2);
        assert_close(&format!("{case}: parameter gradients"), &ours.3, &theirs.3);
        let evaluation = {
            let x = unstructured_tensor([3, cin, length], 1, &Device::flex());
            flat(batched_conv::conv1d(&conv.valid(), x))
        };
        assert_close(&format!("{case}: evaluation"), &evaluation, &theirs.1);
    }
}

/// The convolution's weight reordered for its product (`batched_conv::reorder_taps_major`)
/// against burn's permute of the same weight, grouped and not, with more output channels than
/// one 16-column block and a partial last block; its inverse (`reorder_from_taps_major`) undoes
/// it; and in training the reorder's autodiff node gives the weight the gradient burn's permute
/// gives it, through a loss that weighs every element differently (so a gradient reordered the
/// wrong way round shows).
#[test]
fn the_convolution_weight_reorder_matches_burns_permute() {
    use ctin_exp::model::batched_conv::{reorder_from_taps_major, reorder_taps_major, taps_major};
    for (channels_out, group_in, kernel, groups) in [(33, 5, 3, 1), (38, 4, 3, 2), (7, 9, 1, 1)] {
        let device = Device::flex();
        let weight = unstructured_tensor([channels_out, group_in, kernel], 5, &device);
        let group_out = channels_out / groups;
        let burns = weight
            .clone()
            .reshape([groups, group_out, group_in, kernel])
            .permute([0, 3, 2, 1])
            .reshape([groups, kernel * group_in, group_out]);
        let ours = reorder_taps_major(
            &flat(weight.clone()),
            [channels_out, group_in, kernel],
            groups,
        );
        let case = format!("{channels_out} × {group_in} × {kernel}, {groups} groups");
        assert_eq!(ours, flat(burns.clone()), "{case}");
        let dims = [channels_out, group_in, kernel];
        assert_eq!(
            reorder_from_taps_major(&ours, dims, groups),
            flat(weight.clone()),
            "{case}: the inverse"
        );
        // The dispatching entry point: untracked, so the reorder; its shape as burn's.
        let dispatched = taps_major(weight.clone(), groups);
        assert_eq!(dispatched.dims(), burns.dims(), "{case}: shape");
        assert_eq!(flat(dispatched), ours, "{case}: through taps_major");
        // Tracked: the same values, and the gradient of Σ w·reordered back to burn's.
        let tracked = Device::flex().autodiff();
        let weights = unstructured_tensor([groups, kernel * group_in, group_out], 9, &tracked);
        let gradient = |reorder: &dyn Fn(Tensor<3>) -> Tensor<3>| {
            let weight = Tensor::<3>::from_data(weight.to_data(), &tracked).require_grad();
            let reordered = reorder(weight.clone());
            let values = flat(reordered.clone());
            let grads = (reordered * weights.clone()).sum().backward();
            (
                values,
                flat(weight.grad(&grads).expect("a weight gradient")),
            )
        };
        let (ours, burns) = (
            gradient(&|w| taps_major(w, groups)),
            gradient(&|w| {
                w.reshape([groups, group_out, group_in, kernel])
                    .permute([0, 3, 2, 1])
                    .reshape([groups, kernel * group_in, group_out])
            }),
        );
        assert_eq!(ours.0, burns.0, "{case}: tracked values");
        assert_eq!(ours.1, burns.1, "{case}: the weight's gradient");
    }
}

/// The fused batch norm (`model::batch_norm`) against burn's `BatchNorm` followed by burn's add
/// and ReLU, on rows spanning several parallel blocks: outputs, the gradients of the input, the
/// shortcut, γ and β, and the running statistics after two training steps agree to float
/// rounding; in evaluation (no autodiff) the running statistics normalise.
#[test]
fn the_fused_batch_norm_matches_burns_batch_norm_add_and_relu() {
    use burn::module::Module;
    use burn::nn::BatchNormConfig;
    use ctin_exp::model::batch_norm::{batch_norm_rows, batch_norm_rows_reference};
    let assert_close =
        |what: &str, ours: &[f32], theirs: &[f32]| assert_close_relative(what, ours, theirs, 1e-4);
    let device = Device::flex().autodiff();
    let rows_of = |rows: usize, channels: usize, seed: u64, device: &Device| {
        unstructured_tensor([1, rows, channels], seed, device).reshape([rows, channels])
    };
    let values = |t: Tensor<2>| t.into_data().try_into_vec::<f32>().unwrap();
    // (rows, channels, shortcut, relu): one block, a block and a bit, R-ResNet's shapes.
    for (rows, channels, with_shortcut, relu) in [
        (5, 3, false, false),
        (300, 8, true, true),
        (700, 32, false, true),
        (448, 64, true, false),
    ] {
        let case = format!("{rows} × {channels}, shortcut {with_shortcut}, relu {relu}");
        // Two modules alike (clones would share their running statistics), γ and β away from 1
        // and 0 so that their use is tested.
        let make = || {
            let mut bn = BatchNormConfig::new(channels).init(&device);
            bn.gamma = bn.gamma.map(|_| {
                (rows_of(1, channels, 11, &device).reshape([channels]) + 1.0).require_grad()
            });
            bn.beta = bn.beta.map(|_| {
                rows_of(1, channels, 13, &device)
                    .reshape([channels])
                    .require_grad()
            });
            bn
        };
        let run = |fused: bool, bn: &burn::nn::BatchNorm| {
            let mut outputs = Vec::new();
            let mut gradients = Vec::new();
            // Two steps, so the running statistics blend twice; an offset mean tests centring.
            for step in 0..2 {
                let x = (rows_of(rows, channels, 3 + step, &device) * 4.0 + 20.0).require_grad();
                let shortcut = rows_of(rows, channels, 5 + step, &device).require_grad();
                let shortcut_in = with_shortcut.then(|| shortcut.clone());
                let y = if fused {
                    batch_norm_rows(bn, x.clone(), shortcut_in, relu)
                } else {
                    batch_norm_rows_reference(bn, x.clone(), shortcut_in, relu)
                };
                let weights = rows_of(rows, channels, 7 + step, &device);
                let grads = (y.clone() * weights).sum().backward();
                outputs.extend(values(y));
                gradients.extend(values(x.grad(&grads).unwrap()));
                if with_shortcut {
                    gradients.extend(values(
                        shortcut.grad(&grads).unwrap().reshape([1, rows * channels]),
                    ));
                }
                for parameter in [&bn.gamma, &bn.beta] {
                    let grad = parameter.val().grad(&grads).unwrap();
                    gradients.extend(grad.into_data().try_into_vec::<f32>().unwrap());
                }
            }
            let mut running = bn
                .running_mean
                .value_sync()
                .into_data()
                .try_into_vec::<f32>()
                .unwrap();
            running.extend(
                bn.running_var
                    .value_sync()
                    .into_data()
                    .try_into_vec::<f32>()
                    .unwrap(),
            );
            (outputs, gradients, running)
        };
        let bn = make();
        let (ours, theirs) = (run(true, &bn), run(false, &make()));
        assert_close(&format!("{case}: output"), &ours.0, &theirs.0);
        assert_close(&format!("{case}: gradients"), &ours.1, &theirs.1);
        assert_close(&format!("{case}: running statistics"), &ours.2, &theirs.2);

        // Evaluation: the same module's running statistics, on a device without autodiff.
        let plain = Device::flex();
        let bn = bn.valid();
        let x = rows_of(rows, channels, 17, &plain) * 4.0 + 20.0;
        let shortcut = with_shortcut.then(|| rows_of(rows, channels, 19, &plain));
        let ours = values(batch_norm_rows(&bn, x.clone(), shortcut.clone(), relu));
        let theirs = values(batch_norm_rows_reference(&bn, x, shortcut, relu));
        assert_close(&format!("{case}: evaluation"), &ours, &theirs);
    }
    // A NaN in the input reaches the output (burn's ReLU keeps it; `f32::max` would not), so
    // that a run fed bad data is seen to diverge.
    let mut poisoned = vec![0.5f32; 40 * 4];
    poisoned[3 * 4 + 1] = f32::NAN;
    let x = Tensor::<2>::from_data(TensorData::new(poisoned.clone(), [40, 4]), &device);
    // In evaluation too: the running statistics, on the plain device.
    let plain = Device::flex();
    let plain_x = Tensor::<2>::from_data(TensorData::new(poisoned, [40, 4]), &plain);
    let plain_bn = BatchNormConfig::new(4).init(&plain);
    let eval_mask = |y: Tensor<2>| values(y).iter().map(|v| v.is_nan()).collect::<Vec<_>>();
    let ours = eval_mask(batch_norm_rows(&plain_bn, plain_x.clone(), None, true));
    let theirs = eval_mask(batch_norm_rows_reference(&plain_bn, plain_x, None, true));
    assert!(ours.iter().any(|&nan| nan), "evaluation lost the NaN");
    assert_eq!(ours, theirs, "NaN positions in evaluation");
    let nan_mask = |fused: bool| {
        let bn = BatchNormConfig::new(4).init(&device);
        let y = if fused {
            batch_norm_rows(&bn, x.clone(), None, true)
        } else {
            batch_norm_rows_reference(&bn, x.clone(), None, true)
        };
        values(y).iter().map(|v| v.is_nan()).collect::<Vec<_>>()
    };
    let (ours, theirs) = (nan_mask(true), nan_mask(false));
    assert!(ours.iter().any(|&nan| nan), "the NaN was lost");
    assert_eq!(ours, theirs, "NaN positions");
}

/// The fused layer norm (`model::layer_norm`) against burn's multiply (the dropout mask), add
/// and `LayerNorm`, as CTIN's decoder ran them: outputs and the gradients of the input, the
/// branch, γ and β agree to float rounding, with and without a branch and a mask, on rows
/// spanning several parallel blocks; then in evaluation (no autodiff); and a NaN in a dropped
/// element of the branch still reaches the output, as through burn's multiply.
#[test]
fn the_fused_layer_norm_matches_burns_add_dropout_and_layer_norm() {
    use burn::module::Module;
    use ctin_exp::model::layer_norm::{
        Branch, new_layer_norm, residual_layer_norm, residual_layer_norm_reference,
    };
    use rand::SeedableRng;
    let assert_close =
        |what: &str, ours: &[f32], theirs: &[f32]| assert_close_relative(what, ours, theirs, 1e-4);
    let device = Device::flex().autodiff();
    let values = |t: Tensor<3>| t.into_data().try_into_vec::<f32>().unwrap();
    let vector = |t: Tensor<1>| t.into_data().try_into_vec::<f32>().unwrap();
    // (batch, samples, width, branch, dropout): one row block, several, CTIN's widths.
    for (batch, samples, width, with_branch, p) in [
        (1, 5, 3, false, 0.0),
        (2, 150, 32, true, 0.3),
        (3, 100, 64, true, 0.0),
        (1, 7, 16, true, 0.5),
        (2, 300, 64, false, 0.0),
    ] {
        let case = format!("[{batch}, {samples}, {width}], branch {with_branch}, p {p}");
        let shape = [batch, samples, width];
        let mut norm = new_layer_norm(width, &device);
        // γ and β away from 1 and 0, so that their use is tested.
        norm.gamma = norm.gamma.map(|_| {
            (unstructured_tensor([1, 1, width], 11, &device).reshape([width]) + 1.0).require_grad()
        });
        norm.beta = norm.beta.map(|b| {
            b.map(|_| {
                unstructured_tensor([1, 1, width], 13, &device)
                    .reshape([width])
                    .require_grad()
            })
        });
        let mask = {
            let mut rng = rand::rngs::StdRng::seed_from_u64(7);
            Noise::Train(&mut rng).mask(batch * samples * width, p)
        };
        let run = |fused: bool, norm: &burn::nn::LayerNorm, device: &Device| {
            // An offset and a spread, so that centring and scaling are tested.
            let tracked = |t: Tensor<3>| {
                if device.is_autodiff() {
                    t.require_grad()
                } else {
                    t
                }
            };
            let x = tracked(unstructured_tensor(shape, 3, device) * 4.0 + 20.0);
            let added = tracked(unstructured_tensor(shape, 5, device));
            let branch = with_branch.then(|| Branch {
                values: added.clone(),
                mask: mask.clone(),
            });
            let y = if fused {
                residual_layer_norm(norm, x.clone(), branch)
            } else {
                residual_layer_norm_reference(norm, x.clone(), branch)
            };
            (x, added, y)
        };
        let training = |fused: bool| {
            let (x, added, y) = run(fused, &norm, &device);
            let weights = unstructured_tensor(shape, 7, &device);
            let grads = (y.clone() * weights).sum().backward();
            let mut gradients = values(x.grad(&grads).unwrap());
            if with_branch {
                gradients.extend(values(added.grad(&grads).unwrap()));
            }
            gradients.extend(vector(norm.gamma.val().grad(&grads).unwrap()));
            let beta = norm.beta.as_ref().unwrap().val();
            gradients.extend(vector(beta.grad(&grads).unwrap()));
            (values(y), gradients)
        };
        let (ours, theirs) = (training(true), training(false));
        assert_close(&format!("{case}: output"), &ours.0, &theirs.0);
        assert_close(&format!("{case}: gradients"), &ours.1, &theirs.1);

        let plain = Device::flex();
        let plain_norm = norm.valid();
        let ours = values(run(true, &plain_norm, &plain).2);
        let theirs = values(run(false, &plain_norm, &plain).2);
        assert_close(&format!("{case}: evaluation"), &ours, &theirs);
    }
    // A NaN in the branch where the mask drops it: 0 · NaN is NaN, in training and evaluation.
    for device in [Device::flex().autodiff(), Device::flex()] {
        let norm = new_layer_norm(4, &device);
        let mut poisoned = vec![0.5f32; 3 * 4];
        poisoned[4 + 1] = f32::NAN;
        let mut mask = vec![2.0f32; 3 * 4];
        mask[4 + 1] = 0.0;
        let nan_rows = |fused: bool| {
            let x = unstructured_tensor([1, 3, 4], 3, &device);
            let branch = Some(Branch {
                values: Tensor::<3>::from_data(
                    TensorData::new(poisoned.clone(), [1, 3, 4]),
                    &device,
                ),
                mask: Some(mask.clone()),
            });
            let y = if fused {
                residual_layer_norm(&norm, x, branch)
            } else {
                residual_layer_norm_reference(&norm, x, branch)
            };
            values(y).iter().map(|v| v.is_nan()).collect::<Vec<_>>()
        };
        let (ours, theirs) = (nan_rows(true), nan_rows(false));
        assert!(ours[4..8].iter().all(|&nan| nan), "the NaN was lost");
        assert_eq!(ours, theirs, "NaN positions");
    }
}

/// The attention heads' split and merge (`kernels::layout::swap_middle`) against burn's
/// `swap_dims(1, 2)`: the same values bit for bit, and the same gradient through a loss that
/// weighs every element differently, tracked and not, down to one head and one sample.
#[test]
fn the_heads_swap_matches_burns_swap_dims() {
    use ctin_exp::model::kernels::layout::swap_middle;
    let device = Device::flex().autodiff();
    for dims in [[2, 7, 3, 5], [1, 1, 4, 8], [3, 5, 1, 2]] {
        let [a, x, y, d] = dims;
        let input = || unstructured_tensor([a, x * y, d], 3, &device).reshape(dims);
        let loss_weights = unstructured_tensor([a, y * x, d], 8, &device).reshape([a, y, x, d]);
        let run = |ours: bool| {
            let input = input().require_grad();
            let swapped = if ours {
                swap_middle(input.clone())
            } else {
                input.clone().swap_dims(1, 2)
            };
            let value = flat(swapped.clone().reshape([a, y * x, d]));
            let grads = (swapped * loss_weights.clone()).sum().backward();
            let gradient = flat(input.grad(&grads).unwrap().reshape([a, x * y, d]));
            (value, gradient)
        };
        let (ours, burns) = (run(true), run(false));
        assert_eq!(ours.0, burns.0, "{dims:?}: values");
        assert_eq!(ours.1, burns.1, "{dims:?}: gradient");
        let plain = Tensor::<4>::from_data(input().into_data(), &Device::flex());
        assert_eq!(
            flat(swap_middle(plain).reshape([a, y * x, d])),
            burns.0,
            "{dims:?}: plain"
        );
    }
}

/// The local attention's fused neighbourhood sum (`kernels::local_attention`) against burn's own
/// operations (`neighbourhood_sum_reference`): outputs, and the gradients of the values and the
/// weights through a loss that weighs every output differently, for odd and even kernels, one
/// group and several, and a window narrower than the kernel (every neighbour near an end); on
/// the plain backend (evaluation) too; and a NaN weight for a neighbour beyond the window's end
/// makes its output NaN, as burn's zero padding does.
#[test]
fn the_fused_neighbourhood_sum_matches_burns_operations() {
    use ctin_exp::model::kernels::local_attention::{
        neighbourhood_sum, neighbourhood_sum_reference,
    };
    let device = Device::flex().autodiff();
    // (batch, width, channels, groups, kernel)
    for (batch, width, channels, groups, kernel) in [
        (3, 17, 8, 1, 3),
        (2, 12, 12, 4, 5),
        (4, 9, 6, 2, 4),
        (2, 2, 4, 2, 5),
    ] {
        let case = format!("[{batch}, {width}, {channels}], {groups} groups, kernel {kernel}");
        let values_of = |seed| unstructured_tensor([batch, width, channels], seed, &device);
        let weights_of = |seed| {
            unstructured_tensor([batch, width, groups * kernel], seed, &device)
                .reshape([batch, width, groups, kernel])
        };
        let loss_weights = values_of(11);
        let run = |fused: bool| {
            let (values, weights) = (values_of(3).require_grad(), weights_of(5).require_grad());
            let y = if fused {
                neighbourhood_sum(values.clone(), weights.clone())
            } else {
                neighbourhood_sum_reference(values.clone(), weights.clone())
            };
            let grads = (y.clone() * loss_weights.clone()).sum().backward();
            let dweights = weights
                .grad(&grads)
                .unwrap()
                .reshape([batch, width, groups * kernel]);
            (flat(y), flat(values.grad(&grads).unwrap()), flat(dweights))
        };
        let (ours, theirs) = (run(true), run(false));
        assert_close_relative(&format!("{case}: output"), &ours.0, &theirs.0, 1e-6);
        assert_close_relative(
            &format!("{case}: values' gradient"),
            &ours.1,
            &theirs.1,
            1e-5,
        );
        assert_close_relative(
            &format!("{case}: weights' gradient"),
            &ours.2,
            &theirs.2,
            1e-5,
        );
        let plain = Device::flex();
        let evaluation = neighbourhood_sum(
            Tensor::<3>::from_data(values_of(3).into_data(), &plain),
            Tensor::<4>::from_data(weights_of(5).into_data(), &plain),
        );
        assert_close_relative(
            &format!("{case}: evaluation"),
            &flat(evaluation),
            &theirs.0,
            1e-6,
        );
    }
    // Sample 0's neighbour 0 lies before the window: burn multiplies its weight by a zero pad.
    let (batch, width, channels, groups, kernel) = (1, 6, 4, 2, 3);
    let values = unstructured_tensor([batch, width, channels], 3, &device);
    let mut weights: Vec<f32> = flat(unstructured_tensor([1, width, groups * kernel], 5, &device));
    weights[0] = f32::NAN; // sample 0, group 0, neighbour 0
    let weights = Tensor::<4>::from_data(
        TensorData::new(weights, [batch, width, groups, kernel]),
        &device,
    );
    let ours = flat(neighbourhood_sum(values.clone(), weights.clone()));
    let theirs = flat(neighbourhood_sum_reference(values, weights));
    for (i, (o, t)) in ours.iter().zip(&theirs).enumerate() {
        assert_eq!(
            o.is_nan(),
            t.is_nan(),
            "element {i}: {o} against burn's {t}"
        );
    }
    assert!(
        ours[0].is_nan() && !ours[2].is_nan(),
        "group 0 of sample 0 only: {ours:?}"
    );
}

/// The local attention's fused branch mix (`kernels::local_attention::mix_branches`) against
/// burn's broadcast products and add: the output bit for bit (the same two products and one
/// add), and the gradients of both contexts and of the branch weights through a loss that
/// weighs every output differently; on the plain backend too.
#[test]
fn the_fused_branch_mix_matches_burns_operations() {
    use ctin_exp::model::kernels::local_attention::{mix_branches, mix_branches_reference};
    let device = Device::flex().autodiff();
    for (batch, width, channels) in [(3, 7, 16), (1, 1, 3), (2, 25, 64)] {
        let case = format!("[{batch}, {width}, {channels}]");
        let loss_weights = unstructured_tensor([batch, width, channels], 13, &device);
        let run = |fused: bool| {
            let s = unstructured_tensor([batch, width, channels], 3, &device).require_grad();
            let d = unstructured_tensor([batch, width, channels], 5, &device).require_grad();
            let a = unstructured_tensor([batch, 2, channels], 7, &device).require_grad();
            let y = if fused {
                mix_branches(s.clone(), d.clone(), a.clone())
            } else {
                mix_branches_reference(s.clone(), d.clone(), a.clone())
            };
            let grads = (y.clone() * loss_weights.clone()).sum().backward();
            let gradient = |t: &Tensor<3>| flat(t.grad(&grads).unwrap());
            (flat(y), gradient(&s), gradient(&d), gradient(&a))
        };
        let (ours, theirs) = (run(true), run(false));
        assert_eq!(ours.0, theirs.0, "{case}: output");
        assert_close_relative(
            &format!("{case}: static gradient"),
            &ours.1,
            &theirs.1,
            1e-6,
        );
        assert_close_relative(
            &format!("{case}: dynamic gradient"),
            &ours.2,
            &theirs.2,
            1e-6,
        );
        assert_close_relative(
            &format!("{case}: branch gradient"),
            &ours.3,
            &theirs.3,
            1e-5,
        );
        let plain = Device::flex();
        let on_plain = |seed, dims| {
            Tensor::<3>::from_data(unstructured_tensor(dims, seed, &device).into_data(), &plain)
        };
        let evaluation = mix_branches(
            on_plain(3, [batch, width, channels]),
            on_plain(5, [batch, width, channels]),
            on_plain(7, [batch, 2, channels]),
        );
        assert_eq!(flat(evaluation), theirs.0, "{case}: plain backend");
    }
}

/// R-ResNet as it runs (channels-last, the batched convolution, the fused batch norm) against
/// `forward_reference`, burn's own layers channels first as RoNIN's code reads, on copies of one
/// module: outputs and the input's gradient in training (which passes back through every
/// layer), then the evaluation outputs, which read the running statistics both updated; for
/// R-ResNet and R-ResNet-Atts.
#[test]
fn r_resnet_channels_last_matches_burns_layers_channels_first() {
    use burn::module::Module;
    use ctin_exp::model::resnet1d::ResNet1dConfig;
    let device = Device::flex().autodiff();
    let values = |t: Tensor<2>| t.into_data().try_into_vec::<f32>().unwrap();
    for attention in [false, true] {
        let config = ResNet1dConfig {
            attention,
            ..ResNet1dConfig::preset(SizePreset::Tiny, 64, Some(0.0))
        };
        // Seeded: how far rounding is magnified through ten layers depends on the weights, so a
        // draw from the shared generator (which other tests advance) made the test flaky.
        let base = ctin_exp::model::init_seeded(1, || config.init(&device));
        let run = |fast: bool| {
            // A copy of its own (clones would share their running statistics).
            let network = config.init(&device).load_record(base.clone().into_record());
            let forward = |x: Tensor<3>, network: &ctin_exp::model::resnet1d::ResNet1d| {
                if fast {
                    network.forward(x, &mut Noise::Eval)
                } else {
                    network.forward_reference(x, &mut Noise::Eval)
                }
            };
            let x = unstructured_tensor([16, 6, 64], 3, &device).require_grad();
            let y = forward(x.clone(), &network);
            let weights = unstructured_tensor([1, 16, 2], 7, &device).reshape([16, 2]);
            let grads = (y.clone() * weights).sum().backward();
            let gradient = flat(x.grad(&grads).unwrap());
            let evaluation = network.valid();
            let x = unstructured_tensor([5, 6, 64], 9, &Device::flex());
            (values(y), gradient, values(forward(x, &evaluation)))
        };
        let (ours, theirs) = (run(true), run(false));
        let case = format!("attention {attention}");
        assert_close_relative(&format!("{case}: output"), &ours.0, &theirs.0, 1e-4);
        // Batch norm's backward pass subtracts per-channel means, which magnifies rounding over
        // ten layers: R-ResNet-Atts' input gradients differ by 1.6e-4 at this batch (8e-4 at a
        // batch of 5); a wrong formula differs by far more (see the fused batch norm's test).
        assert_close_relative(&format!("{case}: input gradient"), &ours.1, &theirs.1, 1e-3);
        assert_close_relative(&format!("{case}: evaluation"), &ours.2, &theirs.2, 1e-4);
    }
}

/// The fused attention (`model::fused_attention`) against burn's own `MultiHeadAttention` on the
/// same module: outputs, the inputs' gradients and every projection's weight and bias gradients
/// agree to float rounding, for the decoder's causal self-attention and its cross-attention
/// (fewer or more keys than queries), down to one sample; and without autodiff (evaluation).
#[test]
fn the_fused_attention_matches_burns_attention_and_gradients() {
    use burn::nn::attention::{MhaInput, MultiHeadAttentionConfig, generate_autoregressive_mask};
    use ctin_exp::model::fused_attention::{self, multi_head_attention};
    for device in [Device::flex().autodiff(), Device::flex()] {
        let tracked = device.is_autodiff();
        let tensor = |shape: [usize; 3], seed: u64| unstructured_tensor(shape, seed, &device);
        let assert_close = |what: &str, ours: &[f32], theirs: &[f32]| {
            assert_close_relative(what, ours, theirs, 1e-4)
        };
        // (batch, heads, d_model, queries, keys, causal)
        for (batch, heads, width, queries, keys, causal) in [
            (2, 2, 8, 7, 7, true),
            (3, 4, 16, 5, 9, false),
            (2, 2, 8, 9, 4, false),
            (2, 1, 4, 1, 1, true),
            (2, 8, 64, 40, 40, true),
        ] {
            let mha = MultiHeadAttentionConfig::new(width, heads)
                .with_dropout(0.0)
                .init(&device);
            let run = |fused: bool| {
                let mut query = tensor([batch, queries, width], 3);
                let mut context = if causal {
                    query.clone()
                } else {
                    tensor([batch, keys, width], 5)
                };
                if tracked {
                    query = query.require_grad();
                    if !causal {
                        context = context.require_grad();
                    }
                }
                let out = if fused {
                    multi_head_attention(&mha, query.clone(), context.clone(), causal)
                } else {
                    let input = MhaInput::new(query.clone(), context.clone(), context.clone());
                    let input = if causal {
                        input.mask_attn(generate_autoregressive_mask(batch, queries, &device))
                    } else {
                        input
                    };
                    mha.forward(input).context
                };
                if !tracked {
                    return (out.dims(), flat(out), Vec::new());
                }
                let gradients = (out.clone() * tensor(out.dims(), 7)).sum().backward();
                let mut grads = flat(query.grad(&gradients).unwrap());
                if !causal {
                    grads.extend(flat(context.grad(&gradients).unwrap()));
                }
                for linear in [&mha.query, &mha.key, &mha.value, &mha.output] {
                    let weight = linear.weight.val().grad(&gradients).unwrap();
                    grads.extend(weight.into_data().try_into_vec::<f32>().unwrap());
                    let bias = linear
                        .bias
                        .as_ref()
                        .unwrap()
                        .val()
                        .grad(&gradients)
                        .unwrap();
                    grads.extend(bias.into_data().try_into_vec::<f32>().unwrap());
                }
                (out.dims(), flat(out), grads)
            };
            let (ours, theirs) = (run(true), run(false));
            let case = format!(
                "autodiff {tracked}, batch {batch}, {heads} heads, width {width}, {queries} queries, {keys} keys, causal {causal}"
            );
            assert_eq!(ours.0, theirs.0, "{case}: shape");
            assert_close(&format!("{case}: output"), &ours.1, &theirs.1);
            assert_eq!(ours.2.len(), theirs.2.len(), "{case}: gradients");
            assert_close(&format!("{case}: gradients"), &ours.2, &theirs.2);

            // The fallback in burn's operations (other backends and dtypes) agrees as well.
            let width_per_head = width / heads;
            let split = |length: usize, seed: u64| {
                let t = tensor([batch * heads, length, width_per_head], seed).reshape([
                    batch,
                    heads,
                    length,
                    width_per_head,
                ]);
                if tracked { t.require_grad() } else { t }
            };
            let (q, k, v) = (split(queries, 11), split(keys, 12), split(keys, 13));
            let output = |fused: bool| {
                let out = if fused {
                    fused_attention::attention(q.clone(), k.clone(), v.clone(), causal)
                } else {
                    fused_attention::attention_reference(q.clone(), k.clone(), v.clone(), causal)
                };
                let values = out.clone().into_data().try_into_vec::<f32>().unwrap();
                if !tracked {
                    return (values, Vec::new());
                }
                let gradients = out.sum().backward();
                let mut grads = Vec::new();
                for input in [&q, &k, &v] {
                    let grad = input.grad(&gradients).unwrap().into_data();
                    grads.extend(grad.try_into_vec::<f32>().unwrap());
                }
                (values, grads)
            };
            let (fused, reference) = (output(true), output(false));
            assert_close(&format!("{case}: reference output"), &fused.0, &reference.0);
            assert_close(
                &format!("{case}: reference gradients"),
                &fused.1,
                &reference.1,
            );
        }
    }
}

/// Under the allocator settings `ctin-exp` makes at start-up, a large buffer freed and allocated
/// again reuses the same pages: a thread allocating 48 MiB three times over takes (almost) no page
/// faults after its first round. With glibc's defaults each round is a fresh mapping (above its
/// 32 MiB largest mmap threshold), 12,288 faults of 4 KiB pages, as training steps were.
///
/// It runs in a fresh process of this test binary, as `ctin-exp` applies the settings: before
/// other threads have heaps of their own. In this process, with tests running beside it, the new
/// thread could be handed another thread's heap, which is capped at 64 MiB.
#[test]
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn freed_memory_is_reused_without_page_faults() {
    const PROBE: &str = "CTIN_EXP_ALLOCATOR_PROBE";
    const NAME: &str = "kernels::freed_memory_is_reused_without_page_faults";
    if std::env::var_os(PROBE).is_none() {
        let output = std::process::Command::new(std::env::current_exe().expect("the test binary"))
            .args(["--exact", NAME, "--test-threads", "1", "--nocapture"])
            .env(PROBE, "1")
            .output()
            .expect("run the test binary");
        let stdout = String::from_utf8_lossy(&output.stdout);
        assert!(
            output.status.success() && stdout.contains("1 passed"),
            "the probe process did not pass its one test:\n{stdout}{}",
            String::from_utf8_lossy(&output.stderr)
        );
        return;
    }
    assert!(ctin_exp::allocator::keep_freed_memory());
    let faults = std::thread::spawn(|| {
        const SIZE: usize = 48 << 20;
        let touch = |value: u8| {
            let buffer = vec![value; SIZE];
            assert!(buffer.iter().step_by(4096).all(|&b| b == value));
        };
        touch(1); // the heap grows once
        let before = thread_minor_faults();
        for value in 2..5 {
            touch(value);
        }
        thread_minor_faults() - before
    })
    .join()
    .expect("the allocating thread");
    assert!(
        faults < 1000,
        "{faults} page faults in three rounds of 48 MiB (12,288 per round if none is reused)"
    );
}

/// Minor page faults of the calling thread so far (`/proc/thread-self/stat`, field 10).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn thread_minor_faults() -> u64 {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").expect("/proc/thread-self/stat");
    // The command name (field 2) is in parentheses and may hold spaces: count after it.
    let after_name = &stat[stat
        .rfind(')')
        .expect("stat has the command in parentheses")
        + 2..];
    after_name
        .split(' ')
        .nth(7) // fields 3, 4, … 10
        .and_then(|field| field.parse().ok())
        .expect("minflt in /proc/thread-self/stat")
}

/// The attention softmax's exponential, against f64's over its whole domain (x ≤ 0): within 2
/// units in the last place wherever e^x is a normal f32, and tiny (never NaN) below.
#[test]
fn the_fast_exponential_is_within_two_ulp() {
    use ctin_exp::model::vector::{
        MulAdd, exp_non_positive, exp_non_positive_with, with_vector_units_and_fma,
    };
    let inputs: Vec<f32> = (0..=2_000_000u32)
        .map(|i| -87.0f32 * i as f32 / 2_000_000.0)
        .collect();
    // As the kernels call it: in the copy for this process's vector units, with its FMA where it
    // has one (AVX-512, AVX2), and with separate multiplies and adds.
    let (fused, separate, path_fuses) = with_vector_units_and_fma(|mul_add| {
        let of = |m: MulAdd| -> Vec<f32> {
            inputs
                .iter()
                .map(|&x| exp_non_positive_with(x, m))
                .collect()
        };
        (
            of(mul_add),
            of(MulAdd::SEPARATE),
            mul_add != MulAdd::SEPARATE,
        )
    });
    let widest = ctin_exp::model::vector::vector_path();
    assert_eq!(
        path_fuses,
        widest != ctin_exp::model::vector::VectorPath::Baseline,
        "{widest:?}"
    );
    for (what, values) in [("fused", &fused), ("separate", &separate)] {
        let mut worst = 0.0f64;
        for (&x, &ours) in inputs.iter().zip(values.iter()) {
            let exact = (x as f64).exp();
            let ulp = f32::EPSILON as f64 * exact;
            worst = worst.max((ours as f64 - exact).abs() / ulp);
        }
        assert!(worst <= 2.0, "{what}: worst error {worst} ulp");
    }
    // The separate form is the plain one, bit for bit.
    for (&x, &y) in inputs.iter().zip(&separate).step_by(997) {
        assert_eq!(exp_non_positive(x).to_bits(), y.to_bits(), "e^{x}");
    }
    for x in [-87.5f32, -100.0, -1e30, f32::NEG_INFINITY] {
        let y = exp_non_positive(x);
        assert!((0.0..2e-38).contains(&y), "e^{x} → {y}");
    }
    assert_eq!(exp_non_positive(0.0), 1.0);
}

/// In a run of these tests forced onto one path (below), the kernels really run on it.
#[test]
fn the_vector_path_is_the_one_the_switch_asks_for() {
    use ctin_exp::model::kernels::vector::{VectorPath, requested_path, vector_path};
    let asked = requested_path().expect("the switch names a path this CPU has");
    assert_eq!(vector_path(), asked.unwrap_or_else(VectorPath::widest));
}

/// The fused kernels' equivalence tests above, run again (in a child process of this test
/// binary: the path is chosen once per process) on each vector path this CPU has, forced by
/// `CTIN_EXP_SIMD`: the AVX-512, AVX2 and baseline copies of every kernel stay correct on any
/// machine the suite runs on. A path the CPU lacks is reported, not run (it would die of an
/// illegal instruction), and the switch naming it is refused by `ctin-exp` with exit 2.
#[test]
fn the_fused_kernels_match_burn_on_every_vector_path_this_cpu_has() {
    use ctin_exp::model::kernels::vector::{VECTOR_SWITCH, VectorPath};
    if std::env::var_os(VECTOR_SWITCH).is_some() {
        return; // the child run itself
    }
    let mut ran = Vec::new();
    for path in VectorPath::ALL {
        if !path.available() {
            eprintln!("{}: this CPU does not have it; not run here", path.name());
            let refused = crate::common::ctin_exp_command(
                std::path::Path::new(env!("CARGO_MANIFEST_DIR")),
                &["data", "list"],
            )
            .env(VECTOR_SWITCH, path.name())
            .output()
            .unwrap();
            assert_eq!(refused.status.code(), Some(2), "{}", path.name());
            assert!(
                crate::common::stderr(&refused).contains("this CPU does not have these units"),
                "{}",
                crate::common::stderr(&refused)
            );
            continue;
        }
        let output = std::process::Command::new(std::env::current_exe().unwrap())
            .args([
                "kernels::",
                "--skip",
                "freed_memory",
                "--skip",
                "every_vector_path",
                "--test-threads",
                "2",
            ])
            .env(VECTOR_SWITCH, path.name())
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&output.stdout);
        assert!(
            output.status.success(),
            "{VECTOR_SWITCH}={}: {said}{}",
            path.name(),
            String::from_utf8_lossy(&output.stderr)
        );
        assert!(
            said.contains("the_fused_attention_matches_burns_attention_and_gradients ... ok")
                && said.contains("the_vector_path_is_the_one_the_switch_asks_for ... ok"),
            "{said}"
        );
        ran.push(path.name());
    }
    assert!(ran.contains(&"baseline"), "{ran:?}");
    let refused = crate::common::ctin_exp_command(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")),
        &["data", "list"],
    )
    .env(VECTOR_SWITCH, "avx1024")
    .output()
    .unwrap();
    assert_eq!(refused.status.code(), Some(2));
    assert!(crate::common::stderr(&refused).contains("not a vector path"));
}

/// CTIN's attention modules channels-last (`forward_rows`, as CTIN and R-ResNet-Atts run them)
/// against their channels-first `forward` composed of burn's layers, on one module: outputs, the
/// input's gradient and every parameter's gradient agree to float rounding, for both ways the
/// local attention weighs its neighbours, one group or several, k = 3 or 5; then in evaluation.
#[test]
fn the_attention_modules_channels_last_match_their_channels_first_forms() {
    use burn::module::{Module, ModuleVisitor, Param};
    use ctin_exp::model::attention::{GlobalAttention, LocalAttention};
    use ctin_exp::spec::LocalWeights;
    /// Every parameter's gradient, in the module's order.
    struct Gradients<'a> {
        grads: &'a burn::tensor::Gradients,
        found: Vec<f32>,
    }
    impl ModuleVisitor for Gradients<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            // A tensor outside the graph (batch norm's running statistics) stands as one
            // sentinel value, which the other form must match.
            match param.val().grad(self.grads) {
                Some(grad) => self
                    .found
                    .extend(grad.into_data().try_into_vec::<f32>().unwrap()),
                None => self.found.push(-12345.0),
            }
        }
    }
    let device = Device::flex().autodiff();
    let run = |forward: &dyn Fn(Tensor<3>, bool) -> Tensor<3>,
               visit: &dyn Fn(&mut Gradients),
               channels_last: bool,
               [b, c, w]: [usize; 3]| {
        let x = unstructured_tensor([b, c, w], 1, &device).require_grad();
        let y = if channels_last {
            forward(x.clone().swap_dims(1, 2), true).swap_dims(1, 2)
        } else {
            forward(x.clone(), false)
        };
        let weights = unstructured_tensor(y.dims(), 7, &device);
        let grads = (y.clone() * weights).sum().backward();
        let mut parameters = Gradients {
            grads: &grads,
            found: Vec::new(),
        };
        visit(&mut parameters);
        (flat(y), flat(x.grad(&grads).unwrap()), parameters.found)
    };
    let compare = |case: &str,
                   ours: (Vec<f32>, Vec<f32>, Vec<f32>),
                   theirs: (Vec<f32>, Vec<f32>, Vec<f32>)| {
        assert_close_relative(&format!("{case}: output"), &ours.0, &theirs.0, 1e-4);
        assert_close_relative(&format!("{case}: input gradient"), &ours.1, &theirs.1, 1e-3);
        assert_close_relative(
            &format!("{case}: parameter gradients"),
            &ours.2,
            &theirs.2,
            1e-3,
        );
    };
    // (channels, kernel, groups, weights, length)
    for (c, k, g, weighting, w) in [
        (8, 3, 4, LocalWeights::Relu, 20),
        (8, 3, 4, LocalWeights::Softmax, 20),
        (6, 5, 1, LocalWeights::Softmax, 9),
        (12, 5, 3, LocalWeights::Relu, 13),
    ] {
        let module = LocalAttention::new(c, k, g, weighting, &device);
        let forward = |x: Tensor<3>, rows: bool| {
            if rows {
                module.forward_rows(x)
            } else {
                module.forward(x)
            }
        };
        let visit = |v: &mut Gradients| module.visit(v);
        let case = format!("local attention, {c} channels, k {k}, {g} groups, {weighting:?}");
        compare(
            &case,
            run(&forward, &visit, true, [3, c, w]),
            run(&forward, &visit, false, [3, c, w]),
        );
        // Evaluation: the running statistics, on the plain backend.
        let plain = module.valid();
        let x = unstructured_tensor([2, c, w], 5, &Device::flex());
        let ours = flat(
            plain
                .forward_rows(x.clone().swap_dims(1, 2))
                .swap_dims(1, 2),
        );
        assert_close_relative(
            &format!("{case}: evaluation"),
            &ours,
            &flat(plain.forward(x)),
            1e-4,
        );
    }
    for (c, heads, w) in [(8, 4, 20), (6, 1, 7)] {
        let module = GlobalAttention::new(c, heads, &device);
        let forward = |x: Tensor<3>, rows: bool| {
            if rows {
                module.forward_rows(x)
            } else {
                module.forward(x)
            }
        };
        let visit = |v: &mut Gradients| module.visit(v);
        let case = format!("global attention, {c} channels, {heads} heads");
        compare(
            &case,
            run(&forward, &visit, true, [3, c, w]),
            run(&forward, &visit, false, [3, c, w]),
        );
    }
}

/// `kernels::matmul::matmul4`, the attention's products into buffers of its own, against burn's
/// matmul: contiguous factors, swapped (transposed) and sliced views read in place, a flipped
/// view (negative strides), and empty dimensions.
#[test]
fn the_rank_four_product_matches_burns_matmul_on_every_kind_of_view() {
    use burn::backend::Flex;
    use burn::backend::flex::FlexTensor;
    use ctin_exp::model::kernels::matmul::matmul4;
    let device = Device::flex();
    let tensor4 = |shape: [usize; 4], seed: u64| {
        unstructured_tensor([shape[0] * shape[1], shape[2], shape[3]], seed, &device).reshape(shape)
    };
    let ours = |a: Tensor<4>, b: Tensor<4>| {
        let (a, b): (FlexTensor, FlexTensor) = (
            a.try_into_primitive::<Flex>().unwrap(),
            b.try_into_primitive::<Flex>().unwrap(),
        );
        Tensor::<4>::from_primitive::<Flex>(matmul4(&a, &b))
    };
    let check = |case: &str, a: Tensor<4>, b: Tensor<4>| {
        let theirs = a.clone().matmul(b.clone());
        let ours = ours(a, b);
        assert_eq!(ours.dims(), theirs.dims(), "{case}: shape");
        let values = |t: Tensor<4>| t.into_data().try_into_vec::<f32>().unwrap();
        assert_close_relative(case, &values(ours), &values(theirs), 1e-5);
    };
    check(
        "contiguous",
        tensor4([2, 3, 5, 4], 1),
        tensor4([2, 3, 4, 6], 2),
    );
    check(
        "swapped right factor",
        tensor4([2, 3, 5, 4], 1),
        tensor4([2, 3, 6, 4], 2).swap_dims(2, 3),
    );
    check(
        "heads swapped with samples",
        tensor4([2, 7, 3, 4], 1).swap_dims(1, 2),
        tensor4([2, 3, 4, 5], 2),
    );
    check(
        "sliced",
        tensor4([3, 3, 9, 4], 1).slice([1..3, 0..2, 2..7, 0..4]),
        tensor4([2, 2, 4, 8], 2).slice([0..2, 0..2, 0..4, 3..8]),
    );
    check(
        "flipped",
        tensor4([2, 2, 5, 4], 1).flip([2, 3]),
        tensor4([2, 2, 4, 3], 2),
    );
    // (burn cannot reshape an empty tensor to rank 4: zeros of the shape instead.)
    let empty = |shape: [usize; 4]| Tensor::<4>::zeros(shape, &device);
    check("no depth", empty([2, 2, 5, 0]), empty([2, 2, 0, 3]));
    check("no rows", empty([2, 2, 0, 4]), tensor4([2, 2, 4, 3], 2));
}

/// `kernels::matmul::matmul_rows` (one autodiff node) and `linear` against burn's matmul and
/// `Linear`: outputs and both factors' gradients (the weight's and bias's for `linear`), for
/// contiguous factors, a transposed right factor and a swapped left one, and a flipped factor;
/// on the plain backend too.
#[test]
fn the_product_node_matches_burns_matmul_and_linear_with_gradients() {
    use burn::nn::LinearConfig;
    use ctin_exp::model::kernels::matmul::{linear, matmul_rows};
    let device = Device::flex().autodiff();
    let matrix = |rows: usize, cols: usize, seed: u64, device: &Device| {
        unstructured_tensor([1, rows, cols], seed, device).reshape([rows, cols])
    };
    let values = |t: Tensor<2>| t.into_data().try_into_vec::<f32>().unwrap();
    type Orient = fn(Tensor<2>) -> Tensor<2>;
    let plain: Orient = |t| t;
    let transposed: Orient = |t| t.transpose();
    let flipped: Orient = |t| t.flip([0]);
    // (n, k, m, how the left factor is made from its stored form, the right one, and whether
    // the left or right one is stored transposed)
    for (n, k, m, lhs_form, rhs_form, stored_transposed, case) in [
        (7, 5, 3, plain, plain, [false, false], "contiguous"),
        (
            64,
            33,
            17,
            plain,
            transposed,
            [false, true],
            "transposed right factor",
        ),
        (
            9,
            12,
            20,
            transposed,
            plain,
            [true, false],
            "swapped left factor",
        ),
        (
            6,
            4,
            5,
            flipped,
            plain,
            [false, false],
            "flipped left factor",
        ),
    ] {
        let stored = |rows: usize, cols: usize, side: usize, seed: u64| {
            // Stored so that its form gives [rows, cols].
            if stored_transposed[side] {
                matrix(cols, rows, seed, &device)
            } else {
                matrix(rows, cols, seed, &device)
            }
        };
        let (a, b) = (
            stored(n, k, 0, 1).require_grad(),
            stored(k, m, 1, 2).require_grad(),
        );
        let weights = matrix(n, m, 3, &device);
        let run = |ours: bool| {
            let (l, r) = (lhs_form(a.clone()), rhs_form(b.clone()));
            let y = if ours { matmul_rows(l, r) } else { l.matmul(r) };
            let grads = (y.clone() * weights.clone()).sum().backward();
            (
                values(y),
                values(a.grad(&grads).unwrap().reshape([n * k, 1])),
                values(b.grad(&grads).unwrap().reshape([k * m, 1])),
            )
        };
        let (ours, theirs) = (run(true), run(false));
        assert_close_relative(&format!("{case}: output"), &ours.0, &theirs.0, 1e-5);
        assert_close_relative(&format!("{case}: left gradient"), &ours.1, &theirs.1, 1e-5);
        assert_close_relative(&format!("{case}: right gradient"), &ours.2, &theirs.2, 1e-5);
        let evaluation = {
            let (l, r) = (
                lhs_form(stored(n, k, 0, 1).inner()),
                rhs_form(stored(k, m, 1, 2).inner()),
            );
            values(matmul_rows(l, r))
        };
        assert_close_relative(&format!("{case}: evaluation"), &evaluation, &theirs.0, 1e-5);
    }
    for bias in [true, false] {
        let module = LinearConfig::new(6, 4).with_bias(bias).init(&device);
        let x = unstructured_tensor([3, 5, 6], 4, &device).require_grad();
        let weights = unstructured_tensor([3, 5, 4], 5, &device);
        let run = |ours: bool| {
            let y = if ours {
                linear(&module, x.clone())
            } else {
                module.forward(x.clone())
            };
            let grads = (y.clone() * weights.clone()).sum().backward();
            let mut parameters = flat(module.weight.val().grad(&grads).unwrap().unsqueeze());
            if let Some(b) = &module.bias {
                parameters.extend(flat(b.val().grad(&grads).unwrap().unsqueeze()));
            }
            (flat(y), flat(x.grad(&grads).unwrap()), parameters)
        };
        let (ours, theirs) = (run(true), run(false));
        let case = format!("linear, bias {bias}");
        assert_close_relative(&format!("{case}: output"), &ours.0, &theirs.0, 1e-5);
        assert_close_relative(&format!("{case}: input gradient"), &ours.1, &theirs.1, 1e-5);
        assert_close_relative(
            &format!("{case}: parameter gradients"),
            &ours.2,
            &theirs.2,
            1e-5,
        );
    }
}

/// `kernels::max_pool::max_pool_rows` (channels-last, one autodiff node) against burn's
/// `MaxPool1d` channels-first: outputs and the input's gradient, for R-ResNet's pooling and
/// other kernels, strides, paddings and dilations, odd lengths; without autodiff too; and a NaN,
/// which is its taps' output in both.
#[test]
fn the_channels_last_max_pool_matches_burns() {
    use burn::nn::PaddingConfig1d;
    use burn::nn::pool::MaxPool1dConfig;
    use ctin_exp::model::kernels::max_pool::max_pool_rows;
    let device = Device::flex().autodiff();
    // (kernel, stride, padding, dilation, length)
    for (kernel, stride, padding, dilation, length) in [
        (3, 2, (1, 1), 1, 100),
        (3, 2, (1, 1), 1, 13),
        (2, 1, (0, 0), 1, 9),
        (3, 3, (2, 1), 2, 20),
        (5, 2, (2, 2), 1, 5),
    ] {
        let pool = MaxPool1dConfig::new(kernel)
            .with_stride(stride)
            .with_dilation(dilation)
            .with_padding(PaddingConfig1d::Explicit(padding.0, padding.1))
            .init();
        let case = format!(
            "k {kernel}, stride {stride}, padding {padding:?}, dilation {dilation}, length {length}"
        );
        let run = |ours: bool| {
            let x = unstructured_tensor([3, 7, length], 1, &device).require_grad();
            let y = if ours {
                max_pool_rows(&pool, x.clone().swap_dims(1, 2)).swap_dims(1, 2)
            } else {
                pool.forward(x.clone())
            };
            let weights = unstructured_tensor(y.dims(), 2, &device);
            let grads = (y.clone() * weights).sum().backward();
            (y.dims(), flat(y), flat(x.grad(&grads).unwrap()))
        };
        let (ours, theirs) = (run(true), run(false));
        assert_eq!(ours.0, theirs.0, "{case}: shape");
        assert_close_relative(&format!("{case}: output"), &ours.1, &theirs.1, 1e-6);
        assert_close_relative(&format!("{case}: input gradient"), &ours.2, &theirs.2, 1e-6);
        let x = unstructured_tensor([2, 7, length], 3, &Device::flex());
        let evaluation = flat(max_pool_rows(&pool, x.clone().swap_dims(1, 2)).swap_dims(1, 2));
        assert_close_relative(
            &format!("{case}: evaluation"),
            &evaluation,
            &flat(pool.forward(x)),
            1e-6,
        );
    }
    // A NaN: its taps' output, in both.
    let pool = MaxPool1dConfig::new(3)
        .with_stride(2)
        .with_padding(PaddingConfig1d::Explicit(1, 1))
        .init();
    let mut values = flat(unstructured_tensor([1, 2, 9], 4, &Device::flex()));
    values[4] = f32::NAN;
    let x = Tensor::<3>::from_data(TensorData::new(values, [1, 2, 9]), &Device::flex());
    let ours = flat(max_pool_rows(&pool, x.clone().swap_dims(1, 2)).swap_dims(1, 2));
    let theirs = flat(pool.forward(x));
    let nan_at = |v: &[f32]| v.iter().map(|x| x.is_nan()).collect::<Vec<_>>();
    assert!(nan_at(&ours).iter().any(|&n| n), "the NaN was lost");
    assert_eq!(nan_at(&ours), nan_at(&theirs), "NaN positions");
}
