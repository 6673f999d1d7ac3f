//! The float kernels of the selective scan ([`super::scan`]): a branch-free `exp`, sigmoid and
//! softplus, a lane-parallel sum, and the transpose the layouts need.
//! Each takes `FMA` so that one body serves the baseline build and the AVX2 / AVX-512 builds.

/// `exp(x)` (clamped to [−87, 88]) as `2^k · e^f`: `k` rounded by the 1.5·2²³ trick, `f = x − k ln 2`
/// in two parts (Cody–Waite), `e^f` by a degree-7 polynomial on |f| <= ln2/2. No branches, so loops
/// over it vectorise; relative error about 1e-7.
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    exp_with::<false>(x)
}

/// `a · b + c`: fused, with one rounding, in the builds with fused multiply-add (`FMA`), two
/// roundings otherwise.
#[inline(always)]
pub(super) fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// [`fast_exp`], its products and sums fused where `FMA`.
#[inline(always)]
pub(super) fn exp_with<const FMA: bool>(x: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5 · 2^23
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let x = x.clamp(-87.0, 88.0);
    // k = round(x / ln 2): the sum's low mantissa bits hold k + 2^22 (so k needs no float→int cast).
    let shifted = madd::<FMA>(x, std::f32::consts::LOG2_E, MAGIC);
    let k = shifted - MAGIC;
    let f = madd::<FMA>(-k, LN2_LO, madd::<FMA>(-k, LN2_HI, x));
    // Horner, from the highest power.
    let p = [
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ]
    .iter()
    .fold(1.0 / 5040.0, |p, &c| madd::<FMA>(f, p, c));
    let two_k = (shifted
        .to_bits()
        .wrapping_sub(MAGIC.to_bits())
        .wrapping_add(127))
        << 23;
    p * f32::from_bits(two_k)
}

#[inline(always)]
pub(crate) fn sigmoid(x: f32) -> f32 {
    sigmoid_with::<false>(x)
}

#[inline(always)]
pub(super) fn sigmoid_with<const FMA: bool>(x: f32) -> f32 {
    1.0 / (1.0 + exp_with::<FMA>(-x))
}

/// `softplus(x) = max(x, 0) + ln(1 + e^{−|x|})` without branches (equal to PyTorch's thresholded
/// form to f32 precision); `ln(1 + y)` for y in (0, 1] by the atanh series `2(s + s³/3 + …)`,
/// `s = y / (2 + y)`.
#[inline(always)]
pub(super) fn softplus<const FMA: bool>(x: f32) -> f32 {
    let tiny = exp_with::<FMA>(-x.abs()); // ln(1 + tiny) with s = tiny / (2 + tiny): no cancellation
    let s = tiny / (2.0 + tiny);
    let s2 = s * s;
    let ln = 2.0
        * s
        * (1.0 + s2 * (1.0 / 3.0 + s2 * (0.2 + s2 * (1.0 / 7.0 + s2 * (1.0 / 9.0 + s2 / 11.0)))));
    x.max(0.0) + ln
}

/// Row-major `[rows, cols]` → `[cols, rows]`; here `[E, N]` → `[N, E]`, so every inner loop runs
/// over the channels (contiguous, vectorised).
pub(crate) fn transpose(v: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0.0; v.len()];
    for r in 0..rows {
        for c in 0..cols {
            out[c * rows + r] = v[r * cols + c];
        }
    }
    out
}

/// Sum with eight independent accumulators (vectorises; a plain `sum` of f32 does not).
#[inline(always)]
pub(super) fn lane_sum(v: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = v.chunks_exact(8);
    let tail: f32 = chunks.remainder().iter().sum();
    for chunk in chunks {
        for (a, &x) in acc.iter_mut().zip(chunk) {
            *a += x;
        }
    }
    acc.iter().sum::<f32>() + tail
}
