//! Host kernels of a training-mode BatchNorm over the rows of a channel-last `[R, C]` tensor, with
//! the ReLU of the PointNet layers after it:
//!
//! ```text
//! μ = mean over rows of x,  σ² = mean over rows of (x − μ)²             [C]
//! out = ReLU((x − μ) · γ / √(σ² + ε) + β)                              [R, C]
//! ```
//!
//! As Burn tensor ops this is six passes forward (mean, centring, square, mean, scale, shift) and
//! more than twice that backward, each writing a fresh `[R, C]` tensor on one thread. Here it is two
//! passes each way, on every core: the statistics, then the output; the backward's two sums
//! (`Σ g`, `Σ g (x − μ)`), then `∂x`:
//!
//! ```text
//! g = ∂out ⊙ [out > 0],  x̂ = (x − μ) / √(σ² + ε)
//! ∂β = Σ g,  ∂γ = Σ g x̂,  ∂x = γ / √(σ² + ε) · (g − ∂β / R − x̂ ∂γ / R)
//! ```
//!
//! Sums over rows run per fixed block of [`ROW_BLOCK`] rows, the blocks' partial sums added in block
//! order, so the result does not depend on the number of threads (training is bitwise
//! reproducible, which `--resume` relies on).

use std::ops::Range;

use rayon::prelude::*;

use super::scan::sum_in_order;

/// PyTorch's BatchNorm ε.
pub const NORM_EPS: f32 = 1e-5;

/// Rows per partial sum and per parallel task.
pub const ROW_BLOCK: usize = 256;

/// Batch statistics of `x [R, C]`: mean and biased variance per channel.
#[derive(Debug, Clone, PartialEq)]
pub struct NormStats {
    pub mean: Vec<f32>,
    pub var: Vec<f32>,
}

/// Gradients: `x [R, C]`, `gamma [C]`, `beta [C]`.
#[derive(Debug, Clone, PartialEq)]
pub struct NormGrads {
    pub x: Vec<f32>,
    pub gamma: Vec<f32>,
    pub beta: Vec<f32>,
}

/// `Σ_rows add(row, acc)` into a `width`-wide accumulator, per block of rows, in block order.
fn row_sums(rows: usize, width: usize, add: impl Fn(Range<usize>, &mut [f32]) + Sync) -> Vec<f32> {
    let parts: Vec<Vec<f32>> = (0..rows.div_ceil(ROW_BLOCK))
        .into_par_iter()
        .map(|block| {
            let mut acc = vec![0.0f32; width];
            add(
                block * ROW_BLOCK..rows.min((block + 1) * ROW_BLOCK),
                &mut acc,
            );
            acc
        })
        .collect();
    sum_in_order(parts, width)
}

fn rows_of(x: &[f32], channels: usize) -> usize {
    assert!(
        channels > 0 && x.len().is_multiple_of(channels),
        "batch norm: {} values are not rows of {channels} channels",
        x.len()
    );
    x.len() / channels
}

/// `1 / √(σ² + ε)` per channel.
fn inverse_std(var: &[f32]) -> Vec<f32> {
    var.iter().map(|v| 1.0 / (v + NORM_EPS).sqrt()).collect()
}

/// The statistics of `x [R, C]` (two passes: the mean, then the squared deviations from it).
pub fn batch_stats(x: &[f32], channels: usize) -> NormStats {
    let rows = rows_of(x, channels);
    let c = channels;
    let n = rows.max(1) as f32;
    let sum = row_sums(rows, c, |range, acc| {
        for row in x[range.start * c..range.end * c].chunks_exact(c) {
            acc.iter_mut().zip(row).for_each(|(a, &v)| *a += v);
        }
    });
    let mean: Vec<f32> = sum.iter().map(|s| s / n).collect();
    let squares = row_sums(rows, c, |range, acc| {
        for row in x[range.start * c..range.end * c].chunks_exact(c) {
            for ((a, &v), &m) in acc.iter_mut().zip(row).zip(&mean) {
                *a += (v - m) * (v - m);
            }
        }
    });
    let var = squares.iter().map(|s| s / n).collect();
    NormStats { mean, var }
}

/// The forward: `out [R, C]` and the batch statistics.
pub fn norm_forward(
    x: &[f32],
    gamma: &[f32],
    beta: &[f32],
    channels: usize,
    relu: bool,
) -> (Vec<f32>, NormStats) {
    let stats = batch_stats(x, channels);
    let scale: Vec<f32> = gamma
        .iter()
        .zip(&stats.var)
        .map(|(g, v)| g / (v + NORM_EPS).sqrt())
        .collect();
    let mut out = vec![0.0f32; x.len()];
    out.par_chunks_mut(ROW_BLOCK * channels)
        .zip(x.par_chunks(ROW_BLOCK * channels))
        .for_each(|(out, x)| {
            for (out, x) in out.chunks_exact_mut(channels).zip(x.chunks_exact(channels)) {
                for ((o, &v), ((&m, &s), &b)) in out
                    .iter_mut()
                    .zip(x)
                    .zip(stats.mean.iter().zip(&scale).zip(beta))
                {
                    let y = (v - m) * s + b;
                    *o = if relu && y <= 0.0 { 0.0 } else { y };
                }
            }
        });
    (out, stats)
}

/// The backward for `grad_out [R, C]`, from the forward's input, output and statistics.
pub fn norm_backward(
    x: &[f32],
    out: &[f32],
    gamma: &[f32],
    stats: &NormStats,
    grad_out: &[f32],
    channels: usize,
    relu: bool,
) -> NormGrads {
    let rows = rows_of(x, channels);
    let c = channels;
    let n = rows.max(1) as f32;
    let inv_std = inverse_std(&stats.var);
    let mean = &stats.mean;
    // ∂/∂(pre-ReLU value) of one element.
    let pre = |g: f32, out: f32| if relu && out <= 0.0 { 0.0 } else { g };
    let block = |range: Range<usize>| range.start * c..range.end * c;
    // [Σ g | Σ g (x − μ)].
    let sums = row_sums(rows, 2 * c, |range, acc| {
        let (sum_g, sum_gx) = acc.split_at_mut(c);
        let span = block(range);
        let rows = x[span.clone()]
            .chunks_exact(c)
            .zip(out[span.clone()].chunks_exact(c))
            .zip(grad_out[span].chunks_exact(c));
        for ((x, out), grad) in rows {
            for (((sg, sgx), (&x, &m)), (&out, &grad)) in sum_g
                .iter_mut()
                .zip(sum_gx.iter_mut())
                .zip(x.iter().zip(mean))
                .zip(out.iter().zip(grad))
            {
                let g = pre(grad, out);
                *sg += g;
                *sgx += g * (x - m);
            }
        }
    });
    let beta = sums[..c].to_vec();
    let gamma_grad: Vec<f32> = sums[c..]
        .iter()
        .zip(&inv_std)
        .map(|(s, is)| s * is)
        .collect();
    // ∂x = a (g − ∂β / R) − (x − μ) b with a = γ / √(σ² + ε), b = a ∂γ / (R √(σ² + ε)).
    let a: Vec<f32> = gamma.iter().zip(&inv_std).map(|(g, is)| g * is).collect();
    let mean_g: Vec<f32> = beta.iter().map(|b| b / n).collect();
    let b: Vec<f32> = a
        .iter()
        .zip(&gamma_grad)
        .zip(&inv_std)
        .map(|((a, gg), is)| a * gg / n * is)
        .collect();
    let mut gx = vec![0.0f32; x.len()];
    let chunk = ROW_BLOCK * c;
    gx.par_chunks_mut(chunk)
        .zip(x.par_chunks(chunk))
        .zip(out.par_chunks(chunk).zip(grad_out.par_chunks(chunk)))
        .for_each(|((gx, x), (out, grad))| {
            let rows = gx
                .chunks_exact_mut(c)
                .zip(x.chunks_exact(c))
                .zip(out.chunks_exact(c).zip(grad.chunks_exact(c)));
            for ((gx, x), (out, grad)) in rows {
                for ((gx, (&x, &m)), ((&out, &grad), ((&a, &mg), &b))) in gx
                    .iter_mut()
                    .zip(x.iter().zip(mean))
                    .zip(out.iter().zip(grad).zip(a.iter().zip(&mean_g).zip(&b)))
                {
                    *gx = a * (pre(grad, out) - mg) - (x - m) * b;
                }
            }
        });
    NormGrads {
        x: gx,
        gamma: gamma_grad,
        beta,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic values in (−1.5, 2.5) (ReLU zeroes some, not most).
    fn values(len: usize, seed: u32) -> Vec<f32> {
        let unit = crate::ops::scan::tests::values(len, seed);
        unit.into_iter().map(|v| 2.0 * v + 0.5).collect()
    }

    /// The forward in f64, straight from the definition.
    fn reference(x: &[f32], gamma: &[f32], beta: &[f32], c: usize, relu: bool) -> Vec<f64> {
        let rows = x.len() / c;
        let mut out = vec![0.0f64; x.len()];
        for ch in 0..c {
            let col: Vec<f64> = (0..rows).map(|r| x[r * c + ch] as f64).collect();
            let mean = col.iter().sum::<f64>() / rows as f64;
            let var = col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / rows as f64;
            for r in 0..rows {
                let y = (col[r] - mean) / (var + NORM_EPS as f64).sqrt() * gamma[ch] as f64
                    + beta[ch] as f64;
                out[r * c + ch] = if relu { y.max(0.0) } else { y };
            }
        }
        out
    }

    #[test]
    fn forward_matches_the_definition() {
        // 700 rows: two full blocks and a partial one.
        let (rows, c) = (700, 5);
        let x = values(rows * c, 1);
        let (gamma, beta) = (values(c, 2), values(c, 3));
        for relu in [false, true] {
            let (out, stats) = norm_forward(&x, &gamma, &beta, c, relu);
            let want = reference(&x, &gamma, &beta, c, relu);
            for (o, w) in out.iter().zip(&want) {
                assert!((*o as f64 - w).abs() < 1e-5, "{o} vs {w}");
            }
            assert_eq!(stats.mean.len(), c);
            assert!(stats.var.iter().all(|v| *v > 0.0));
        }
    }

    /// ∂L/∂input by central differences of the f64 reference, L = Σ out ⊙ w, without the ReLU
    /// (whose kinks a nudge can cross).
    #[test]
    fn backward_matches_finite_differences() {
        let (rows, c) = (300, 3);
        let x = values(rows * c, 4);
        let (gamma, beta) = (values(c, 5), values(c, 6));
        let w = values(rows * c, 7);
        let (out, stats) = norm_forward(&x, &gamma, &beta, c, false);
        let g = norm_backward(&x, &out, &gamma, &stats, &w, c, false);
        let loss = |x: &[f32], gamma: &[f32], beta: &[f32]| -> f64 {
            reference(x, gamma, beta, c, false)
                .iter()
                .zip(&w)
                .map(|(o, w)| o * *w as f64)
                .sum()
        };
        let close = |got: f32, fd: f64| (got as f64 - fd).abs() <= 1e-3 * (1.0 + fd.abs());
        let h = 1e-3f32;
        let nudged = |v: &[f32], i: usize, d: f32| {
            let mut v = v.to_vec();
            v[i] += d;
            v
        };
        for i in [0, 1, 2, 400, 899] {
            let fd = (loss(&nudged(&x, i, h), &gamma, &beta)
                - loss(&nudged(&x, i, -h), &gamma, &beta))
                / (2.0 * h as f64);
            assert!(close(g.x[i], fd), "x[{i}]: {} vs {fd}", g.x[i]);
        }
        for ch in 0..c {
            let fd = (loss(&x, &nudged(&gamma, ch, h), &beta)
                - loss(&x, &nudged(&gamma, ch, -h), &beta))
                / (2.0 * h as f64);
            assert!(close(g.gamma[ch], fd), "γ[{ch}]: {} vs {fd}", g.gamma[ch]);
            let fd = (loss(&x, &gamma, &nudged(&beta, ch, h))
                - loss(&x, &gamma, &nudged(&beta, ch, -h)))
                / (2.0 * h as f64);
            assert!(close(g.beta[ch], fd), "β[{ch}]: {} vs {fd}", g.beta[ch]);
        }
    }

    /// With the ReLU, the backward is the plain norm's for the gradient zeroed where the output is.
    #[test]
    fn the_relu_masks_the_gradient_where_the_output_is_zero() {
        let (rows, c) = (600, 4);
        let x = values(rows * c, 11);
        let (gamma, beta) = (values(c, 12), values(c, 13));
        let w = values(rows * c, 14);
        let (out, stats) = norm_forward(&x, &gamma, &beta, c, true);
        let (plain, plain_stats) = norm_forward(&x, &gamma, &beta, c, false);
        assert_eq!(stats, plain_stats);
        let zeros = out.iter().filter(|&&o| o == 0.0).count();
        assert!(
            zeros > rows * c / 10 && zeros < rows * c * 9 / 10,
            "{zeros} zeros"
        );
        for (o, p) in out.iter().zip(&plain) {
            assert_eq!(*o, p.max(0.0));
        }
        let masked: Vec<f32> = w
            .iter()
            .zip(&out)
            .map(|(w, o)| if *o > 0.0 { *w } else { 0.0 })
            .collect();
        let with_relu = norm_backward(&x, &out, &gamma, &stats, &w, c, true);
        let without = norm_backward(&x, &plain, &gamma, &stats, &masked, c, false);
        assert_eq!(with_relu, without);
    }

    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let (rows, c) = (2000, 16);
        let x = values(rows * c, 8);
        let (gamma, beta) = (values(c, 9), values(c, 10));
        let run = || {
            let (out, stats) = norm_forward(&x, &gamma, &beta, c, true);
            let g = norm_backward(&x, &out, &gamma, &stats, &x, c, true);
            (out, stats, g)
        };
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(run);
        let three = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap()
            .install(run);
        assert_eq!(one, three);
    }
}
