//! Element-wise kernels of the fused operations, and the means to compile them for the CPU's
//! vector units.
//!
//! The crate is built for the baseline x86-64 (SSE2, 4 lanes, no FMA), so that one binary runs on
//! every node of a cluster. [`with_vector_units`] runs a closure through pulp's runtime dispatch:
//! the closure is compiled a second time for AVX2 + FMA (8 lanes) and that copy runs where the CPU
//! has them. The kernels below are `#[inline(always)]` so they are compiled into that copy; loops
//! written without a loop-carried dependency or a call then vectorise 8 wide.

/// Runs `work` compiled for AVX2 + FMA where the CPU has them, else as built. Everything `work`
/// calls must be `#[inline(always)]` (or small enough to be inlined) to share the wider code.
#[inline(always)]
pub fn with_vector_units<R>(work: impl FnOnce() -> R) -> R {
    pulp::Arch::new().dispatch(work)
}

/// eˣ for x ≤ 0, within 2 ulp, as straight-line arithmetic the compiler vectorises (the C
/// library's `expf` is a call per element: 14 % of a CTIN step in a profile, with the sigmoids').
/// x = n·ln 2 + r with n the integer nearest x / ln 2, so |r| ≤ ln 2 / 2; eʳ by its Taylor series
/// to r⁷ (remainder < 6·10⁻⁹), 2ⁿ from the exponent bits. Below −87 the result is clamped to
/// e⁻⁸⁷ ≈ 1.6·10⁻³⁸ (2ⁿ must stay normal), which is 0 beside the row maximum's e⁰ = 1.
#[inline(always)]
pub fn exp_non_positive(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_145_75; // ln 2 split so n·LN2_HI is exact
    const LN2_LO: f32 = 1.428_606_8e-6;
    // Adding 1.5·2²³ rounds x·log₂e to the nearest integer n in the low bits of the sum, with no
    // float-to-integer conversion (Rust's saturating `as` does not vectorise).
    const SHIFTER: f32 = 12_582_912.0;
    let x = x.max(-87.0);
    let shifted = x * std::f32::consts::LOG2_E + SHIFTER;
    let nf = shifted - SHIFTER;
    let r = x - nf * LN2_HI - nf * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0
                        + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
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
