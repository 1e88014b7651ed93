//! Element-wise kernels of the fused operations, and the means to compile them for the CPU's
//! vector units.
//!
//! The crate is built for the baseline x86-64 (SSE2, 4 lanes, no FMA), so that one binary runs on
//! every node of a cluster. [`with_vector_units`] runs a closure through pulp's runtime dispatch:
//! the closure is compiled again for AVX-512 (F, BW, CD, DQ, VL: pulp's `V4`) and for AVX2 + FMA
//! (`V3`), and the copy for the widest units the CPU has runs. The kernels below are
//! `#[inline(always)]` so they are compiled into each copy; loops written without a
//! loop-carried dependency or a call then vectorise to the copy's width.
//!
//! `CTIN_EXP_SIMD=avx512|avx2|baseline` forces one copy ([`VECTOR_SWITCH`]): the tests run the
//! fused kernels' equivalence checks under each path the CPU has (`tests/kernels.rs`), so every
//! copy stays correct whichever machine the suite runs on. (burn's matrix products, gemm's, pick
//! their own micro-kernels the same way, AVX-512 included; the switch does not reach them.)

use std::sync::OnceLock;

/// The environment variable that forces the fused kernels' vector units.
pub const VECTOR_SWITCH: &str = "CTIN_EXP_SIMD";

/// The vector units a copy of the fused kernels is compiled for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VectorPath {
    /// AVX-512 F/BW/CD/DQ/VL (x86-64-v4): 16 lanes of f32.
    Avx512,
    /// AVX2 + FMA (x86-64-v3): 8 lanes.
    Avx2,
    /// The build's baseline (SSE2 on x86-64): 4 lanes, no FMA.
    Baseline,
}

impl VectorPath {
    pub const ALL: [VectorPath; 3] = [VectorPath::Avx512, VectorPath::Avx2, VectorPath::Baseline];

    /// The name the switch takes and the benchmarks print.
    pub fn name(self) -> &'static str {
        match self {
            VectorPath::Avx512 => "avx512",
            VectorPath::Avx2 => "avx2",
            VectorPath::Baseline => "baseline",
        }
    }

    /// True where this CPU has these units.
    pub fn available(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            VectorPath::Avx512 => pulp::x86::V4::try_new().is_some(),
            #[cfg(target_arch = "x86_64")]
            VectorPath::Avx2 => pulp::x86::V3::try_new().is_some(),
            #[cfg(not(target_arch = "x86_64"))]
            VectorPath::Avx512 | VectorPath::Avx2 => false,
            VectorPath::Baseline => true,
        }
    }

    /// The widest units this CPU has.
    pub fn widest() -> VectorPath {
        Self::ALL
            .into_iter()
            .find(|path| path.available())
            .unwrap_or(VectorPath::Baseline)
    }
}

/// A value of [`VECTOR_SWITCH`] that names no path, or one this CPU lacks.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{VECTOR_SWITCH}={value}: {why} (expected avx512, avx2 or baseline; this CPU's widest is {widest})"
)]
pub struct VectorSwitchError {
    pub value: String,
    pub why: &'static str,
    pub widest: &'static str,
}

/// The path [`VECTOR_SWITCH`] asks for: `None` when it is unset (or empty), an error when it
/// names no path or one this CPU lacks (which would die of an illegal instruction).
pub fn requested_path() -> Result<Option<VectorPath>, VectorSwitchError> {
    let Ok(value) = std::env::var(VECTOR_SWITCH) else {
        return Ok(None);
    };
    if value.is_empty() {
        return Ok(None);
    }
    let refuse = |why| VectorSwitchError {
        value: value.clone(),
        why,
        widest: VectorPath::widest().name(),
    };
    let path = VectorPath::ALL
        .into_iter()
        .find(|path| path.name() == value)
        .ok_or_else(|| refuse("not a vector path"))?;
    if !path.available() {
        return Err(refuse("this CPU does not have these units"));
    }
    Ok(Some(path))
}

/// The path the fused kernels run on in this process, chosen once: the switch's, else the
/// widest this CPU has. (A switch that cannot be honoured is refused when `ctin-exp` starts,
/// `main.rs`; a library caller that ignored that gets the widest path.)
pub fn vector_path() -> VectorPath {
    static PATH: OnceLock<VectorPath> = OnceLock::new();
    *PATH.get_or_init(|| {
        requested_path()
            .ok()
            .flatten()
            .unwrap_or_else(VectorPath::widest)
    })
}

/// Runs `work` compiled for the vector units of [`vector_path`]. Everything `work` calls must
/// be `#[inline(always)]` (or small enough to be inlined) to share the wider code.
#[inline(always)]
pub fn with_vector_units<R>(work: impl FnOnce() -> R) -> R {
    with_vector_units_and_fma(
        #[inline(always)]
        |_| work(),
    )
}

/// How a kernel's polynomials multiply and add: fused (one instruction, one rounding) in the
/// AVX-512 and AVX2 + FMA copies, separate in the baseline's, where SSE2 has no FMA and
/// `f32::mul_add` would be a call to the C library per element. The compiler cannot fuse
/// `a * b + c` on its own (it would change the rounding), and stable Rust has no "fuse where
/// the target can" operation, so the copy says which it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MulAdd {
    fused: bool,
}

impl MulAdd {
    /// `a * b + c` with two roundings, as written.
    pub const SEPARATE: MulAdd = MulAdd { fused: false };

    /// a·b + c: one `vfmadd` where fused (the flag is a constant in each copy, so the branch
    /// folds away).
    #[inline(always)]
    pub fn apply(self, a: f32, b: f32, c: f32) -> f32 {
        if self.fused {
            a.mul_add(b, c)
        } else {
            a * b + c
        }
    }
}

/// [`with_vector_units`], `work` told whether its copy has FMA.
#[inline(always)]
pub fn with_vector_units_and_fma<R>(work: impl FnOnce(MulAdd) -> R) -> R {
    const FUSED: MulAdd = MulAdd { fused: true };
    match vector_path() {
        #[cfg(target_arch = "x86_64")]
        VectorPath::Avx512 => match pulp::x86::V4::try_new() {
            Some(simd) => simd.vectorize(
                #[inline(always)]
                || work(FUSED),
            ),
            None => work(MulAdd::SEPARATE),
        },
        #[cfg(target_arch = "x86_64")]
        VectorPath::Avx2 => match pulp::x86::V3::try_new() {
            Some(simd) => simd.vectorize(
                #[inline(always)]
                || work(FUSED),
            ),
            None => work(MulAdd::SEPARATE),
        },
        _ => work(MulAdd::SEPARATE),
    }
}

/// Runs `op` with the vector type of [`vector_path`]'s units: AVX-512's 16 lanes, AVX2's 8 (with
/// FMA), or the baseline's emulated 4 (which the compiler maps onto SSE). For kernels that hold
/// explicit vectors in registers ([`super::packed_product`]) rather than loops the compiler
/// vectorises ([`with_vector_units`]); everything `op` calls must be `#[inline(always)]` too.
pub fn with_simd<Op: pulp::WithSimd>(op: Op) -> Op::Output {
    use pulp::Simd;
    match vector_path() {
        #[cfg(target_arch = "x86_64")]
        VectorPath::Avx512 => match pulp::x86::V4::try_new() {
            Some(simd) => Simd::vectorize(simd, op),
            None => Simd::vectorize(pulp::Scalar128b, op),
        },
        #[cfg(target_arch = "x86_64")]
        VectorPath::Avx2 => match pulp::x86::V3::try_new() {
            Some(simd) => Simd::vectorize(simd, op),
            None => Simd::vectorize(pulp::Scalar128b, op),
        },
        _ => Simd::vectorize(pulp::Scalar128b, op),
    }
}

/// Elements per block of the element-wise passes that read and write several slices of one
/// buffer (the LSTM cell's gates), where [`copies_into_blocks`]. Such a loop over the slices is
/// vectorised only behind run-time checks that the slices do not overlap and that the trip
/// count is long enough for the vectorised body; on AVX-512 (16 lanes) the LSTM cell ran its
/// scalar copy, a third of the AVX2 copy's speed on an Ice Lake Xeon. A block copied into arrays
/// on the stack has neither check: the arrays cannot overlap and their length is a constant, so
/// the block's loop is vectorised at every width.
pub const BLOCK: usize = 16;

/// Whether the passes over several slices of one buffer go block by block through the stack
/// ([`BLOCK`]): on AVX-512, where the loops over the slices stayed scalar. On AVX2 those loops
/// vectorise, and the copies would cost 5–10 % of an R-LSTM step (measured on the same Xeon
/// with `CTIN_EXP_SIMD=avx2`). The baseline path (SSE2, kept for old CPUs, not for speed) goes
/// block by block too, so that the block code is tested on every CPU: the tests force each path
/// this CPU has, and every x86-64 CPU has the baseline.
pub fn copies_into_blocks() -> bool {
    matches!(vector_path(), VectorPath::Avx512 | VectorPath::Baseline)
}

/// `values` (at most [`BLOCK`] of them) as a block, zeros past their end; a whole block is one
/// fixed-size copy.
#[inline(always)]
pub fn load_block(values: &[f32]) -> [f32; BLOCK] {
    match <&[f32; BLOCK]>::try_from(values) {
        Ok(whole) => *whole,
        Err(_) => {
            let mut block = [0.0; BLOCK];
            block[..values.len()].copy_from_slice(values);
            block
        }
    }
}

/// The first `dst.len()` values of `block` into `dst`, as [`load_block`] reads them.
#[inline(always)]
pub fn store_block(dst: &mut [f32], block: &[f32; BLOCK]) {
    let len = dst.len();
    match <&mut [f32; BLOCK]>::try_from(&mut *dst) {
        Ok(whole) => *whole = *block,
        Err(_) => dst.copy_from_slice(&block[..len]),
    }
}

/// The spans `0..BLOCK, BLOCK..2·BLOCK, …` of `0..len`, the last one shorter.
#[inline(always)]
pub fn blocks(len: usize) -> impl Iterator<Item = std::ops::Range<usize>> {
    (0..len)
        .step_by(BLOCK)
        .map(move |start| start..(start + BLOCK).min(len))
}

/// eˣ for x ≤ 0, within 2 ulp, as straight-line arithmetic the compiler vectorises (the C
/// library's `expf` is a call per element: 14 % of a CTIN step in a profile, with the sigmoids').
/// x = n·ln 2 + r with n the integer nearest x / ln 2, so |r| ≤ ln 2 / 2; eʳ by its Taylor series
/// to r⁷ (remainder < 6·10⁻⁹), 2ⁿ from the exponent bits. Below −87 the result is clamped to
/// e⁻⁸⁷ ≈ 1.6·10⁻³⁸ (2ⁿ must stay normal), which is 0 beside the row maximum's e⁰ = 1.
#[inline(always)]
pub fn exp_non_positive(x: f32) -> f32 {
    exp_non_positive_with(x, MulAdd::SEPARATE)
}

/// [`exp_non_positive`] with its multiply-adds done as `mul_add` says: fused, the polynomial is
/// half the instructions (the attention's softmax spends most of its pass here).
#[inline(always)]
pub fn exp_non_positive_with(x: f32, mul_add: MulAdd) -> f32 {
    const LN2_HI: f32 = 0.693_145_75; // ln 2 split so n·LN2_HI is exact
    const LN2_LO: f32 = 1.428_606_8e-6;
    // Adding 1.5·2²³ rounds x·log₂e to the nearest integer n in the low bits of the sum, with no
    // float-to-integer conversion (Rust's saturating `as` does not vectorise).
    const SHIFTER: f32 = 12_582_912.0;
    let m = |a: f32, b: f32, c: f32| mul_add.apply(a, b, c);
    let x = x.max(-87.0);
    let shifted = m(x, std::f32::consts::LOG2_E, SHIFTER);
    let nf = shifted - SHIFTER;
    let r = m(-nf, LN2_LO, m(-nf, LN2_HI, x));
    let mut p = 1.0 / 5040.0;
    for c in [
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = m(r, p, c);
    }
    // The sum's low 23 bits are 2²² + n; shifted into the exponent field, only n + 127 remains.
    p * f32::from_bits(shifted.to_bits().wrapping_add(127) << 23)
}

/// Σ values, in eight running sums so the compiler can keep them in one vector register (one
/// running sum is a chain of dependent additions).
#[inline(always)]
pub fn sum(values: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 8];
    let chunks = values.chunks_exact(8);
    let rest: f32 = chunks.remainder().iter().sum();
    for chunk in chunks {
        for (lane, &x) in lanes.iter_mut().zip(chunk) {
            *lane += x;
        }
    }
    lanes.iter().sum::<f32>() + rest
}

/// The largest of `values` (−∞ for none), in eight running maxima as [`sum`].
#[inline(always)]
pub fn max(values: &[f32]) -> f32 {
    let mut lanes = [f32::NEG_INFINITY; 8];
    let chunks = values.chunks_exact(8);
    let rest = chunks
        .remainder()
        .iter()
        .fold(f32::NEG_INFINITY, |m, &x| m.max(x));
    for chunk in chunks {
        for (lane, &x) in lanes.iter_mut().zip(chunk) {
            *lane = lane.max(x);
        }
    }
    lanes.iter().fold(rest, |m, &x| m.max(x))
}

/// Σ a·b, as [`sum`].
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 8];
    let (a_chunks, b_chunks) = (a.chunks_exact(8), b.chunks_exact(8));
    let rest: f32 = a_chunks
        .remainder()
        .iter()
        .zip(b_chunks.remainder())
        .map(|(a, b)| a * b)
        .sum();
    for (a, b) in a_chunks.zip(b_chunks) {
        for ((lane, &a), &b) in lanes.iter_mut().zip(a).zip(b) {
            *lane += a * b;
        }
    }
    lanes.iter().sum::<f32>() + rest
}

/// The logistic function 1 / (1 + e⁻ˣ), from [`exp_non_positive`] of −|x| so that no exponent is
/// positive (no overflow), within a few ulp down to x = −87; below, where the exponential is
/// clamped, it is e⁻⁸⁷ ≈ 1.6·10⁻³⁸ instead of a smaller subnormal or 0. NaN stays NaN, as the C
/// library's would.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    sigmoid_with(x, MulAdd::SEPARATE)
}

/// [`sigmoid`], its exponential's multiply-adds as `mul_add` says.
#[inline(always)]
pub fn sigmoid_with(x: f32, mul_add: MulAdd) -> f32 {
    let e = exp_non_positive_with(-x.abs(), mul_add);
    let s = 1.0 / (1.0 + e);
    // For x < 0, e·s = eˣ / (1 + eˣ) keeps its relative precision where 1 − s would not.
    let y = if x >= 0.0 { s } else { e * s };
    if x.is_nan() { x } else { y }
}

/// tanh x, from [`exp_non_positive`] of −2|x|, within a few ulp of the C library's; NaN stays
/// NaN. Near 0, where 1 − e⁻²ˣ would cancel, its Taylor series to x⁷ (remainder < 10⁻¹¹ relative
/// below 1/16).
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    tanh_with(x, MulAdd::SEPARATE)
}

/// [`tanh`], its exponential's multiply-adds as `mul_add` says.
#[inline(always)]
pub fn tanh_with(x: f32, mul_add: MulAdd) -> f32 {
    let a = x.abs();
    let e = exp_non_positive_with(-2.0 * a, mul_add);
    let far = (1.0 - e) / (1.0 + e);
    let a2 = a * a;
    let near = a * (1.0 + a2 * (-1.0 / 3.0 + a2 * (2.0 / 15.0 + a2 * (-17.0 / 315.0))));
    let y = if a < 0.0625 { near } else { far };
    if x.is_nan() { x } else { y.copysign(x) }
}

/// Σ over rows of `term(column, a, b)` for two `[N, C]` buffers read side by side, per column:
/// f32 partial sums per block of `rows_per_block` rows (in parallel), added up in f64: the
/// parameter gradients of the norms (`batch_norm`, `layer_norm`) and batch norm's statistics.
pub fn column_sums(
    a: &[f32],
    b: &[f32],
    channels: usize,
    rows_per_block: usize,
    term: impl Fn(usize, f32, f32) -> f32 + Sync,
) -> Vec<f64> {
    use rayon::prelude::*;
    let block = rows_per_block.max(1) * channels;
    let partials: Vec<Vec<f32>> = a
        .par_chunks(block)
        .zip(b.par_chunks(block))
        .map(|(a, b)| {
            with_vector_units(
                #[inline(always)]
                || {
                    let mut sums = vec![0.0f32; channels];
                    let sums_of_block = &mut sums[..channels];
                    for (a, b) in a.chunks_exact(channels).zip(b.chunks_exact(channels)) {
                        let (a, b) = (&a[..channels], &b[..channels]);
                        for c in 0..channels {
                            sums_of_block[c] += term(c, a[c], b[c]);
                        }
                    }
                    sums
                },
            )
        })
        .collect();
    let mut total = vec![0.0f64; channels];
    for partial in partials {
        for (t, p) in total.iter_mut().zip(partial) {
            *t += p as f64;
        }
    }
    total
}
