//! Host kernels of Mamba's causal depthwise convolution with the SiLU after it (`causal_conv1d_fn`
//! with `activation="silu"`): `out[t, e] = SiLU(bias[e] + Σ_k w[k, e] · x[t − K + 1 + k, e])`,
//! zero before the first step. One pass forward, one backward — instead of the pad, K slices,
//! K products and K sums (each a full pass with its own backward) of the plain tensor version.

use rayon::prelude::*;

use super::scan::{SUM_BLOCK, sigmoid, sum_in_order};

/// Sizes: `s` sequences of `l` steps, `e` channels, kernel width `k`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvDims {
    pub s: usize,
    pub l: usize,
    pub e: usize,
    pub k: usize,
}

/// Gradients: `x [S, L, E]`, `weight [K, E]`, `bias [E]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvGrads {
    pub x: Vec<f32>,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

/// Pre-activations of one sequence, `[L, E]`.
fn pre_activation(x: &[f32], weight: &[f32], bias: &[f32], dims: ConvDims) -> Vec<f32> {
    let ConvDims { l, e, k, .. } = dims;
    // Row by row: a cycled iterator does not vectorise.
    let mut pre = Vec::with_capacity(l * e);
    for _ in 0..l {
        pre.extend_from_slice(&bias[..e]);
    }
    for t in 0..l {
        for tap in 0..k {
            // Tap `tap` reads step t − (k − 1) + tap.
            let Some(src) = (t + tap).checked_sub(k - 1) else {
                continue;
            };
            let (row, w) = (&x[src * e..][..e], &weight[tap * e..][..e]);
            for ((p, &x), &w) in pre[t * e..][..e].iter_mut().zip(row).zip(w) {
                *p += w * x;
            }
        }
    }
    pre
}

/// The forward: `out [S, L, E]` from row-major `x [S, L, E]`, `weight [K, E]`, `bias [E]`.
pub fn conv_forward(x: &[f32], weight: &[f32], bias: &[f32], dims: ConvDims) -> Vec<f32> {
    let (l, e) = (dims.l, dims.e);
    let mut out = vec![0.0f32; dims.s * l * e];
    out.par_chunks_mut(l * e)
        .enumerate()
        .for_each(|(seq, out)| {
            let pre = pre_activation(&x[seq * l * e..][..l * e], weight, bias, dims);
            for (o, p) in out.iter_mut().zip(pre) {
                *o = p * sigmoid(p);
            }
        });
    out
}

/// The backward for `grad_out [S, L, E]`.
pub fn conv_backward(
    x: &[f32],
    weight: &[f32],
    bias: &[f32],
    grad_out: &[f32],
    dims: ConvDims,
) -> ConvGrads {
    let ConvDims { s, l, e, k } = dims;
    let mut gx = vec![0.0f32; s * l * e];
    let parts: Vec<Vec<f32>> = gx
        .par_chunks_mut(SUM_BLOCK * l * e)
        .enumerate()
        .map(|(block, gx)| {
            let mut shared = vec![0.0f32; (k + 1) * e];
            for (i, gx) in gx.chunks_mut(l * e).enumerate() {
                let seq = block * SUM_BLOCK + i;
                let x = &x[seq * l * e..][..l * e];
                let mut g_pre = pre_activation(x, weight, bias, dims);
                // SiLU'(p) = σ(p)(1 + p(1 − σ(p))).
                for (g, &go) in g_pre.iter_mut().zip(&grad_out[seq * l * e..][..l * e]) {
                    let sig = sigmoid(*g);
                    *g = go * sig * (1.0 + *g * (1.0 - sig));
                }
                let (g_w, g_b) = shared.split_at_mut(k * e);
                for t in 0..l {
                    let g_t = &g_pre[t * e..][..e];
                    for (b, &g) in g_b.iter_mut().zip(g_t) {
                        *b += g;
                    }
                    for tap in 0..k {
                        let Some(src) = (t + tap).checked_sub(k - 1) else {
                            continue;
                        };
                        let (w, gw) = (&weight[tap * e..][..e], &mut g_w[tap * e..][..e]);
                        let (x_src, gx_src) = (&x[src * e..][..e], &mut gx[src * e..][..e]);
                        for (((gx, gw), (&w, &xv)), &g) in
                            gx_src.iter_mut().zip(gw).zip(w.iter().zip(x_src)).zip(g_t)
                        {
                            *gx += g * w;
                            *gw += g * xv;
                        }
                    }
                }
            }
            shared
        })
        .collect();
    let shared = sum_in_order(parts, (k + 1) * e);
    ConvGrads {
        x: gx,
        weight: shared[..k * e].to_vec(),
        bias: shared[k * e..].to_vec(),
    }
}
