//! The causal depthwise convolution's kernels and the ordered row sum of per-sequence gradients.

use cubecl::prelude::*;

use super::scan::sigmoid;

/// Causal depthwise conv + SiLU for (sequence, channel) `ABSOLUTE_POS` (see `conv::conv_forward`).
#[cube(launch)]
pub(crate) fn conv_forward_kernel<F: Float>(
    x: &Tensor<F>,
    weight: &Tensor<F>,
    bias: &Tensor<F>,
    out: &mut Tensor<F>,
    #[comptime] taps: usize,
    #[define(F)] _dtype: ElemType,
) {
    let pos = ABSOLUTE_POS;
    let l = x.shape(1);
    let e = x.shape(2);
    if pos >= x.shape(0) * e {
        terminate!();
    }
    let s = pos / e;
    let ch = pos % e;
    for t in 0..l {
        let pre = conv_pre_activation::<F>(x, weight, bias, s, t, ch, taps);
        out[(s * l + t) * e + ch] = pre * sigmoid::<F>(pre);
    }
}

/// `bias[ch] + Σ_tap weight[tap, ch] · x[s, t − (taps − 1) + tap, ch]`, zero before the first step.
#[cube]
pub(crate) fn conv_pre_activation<F: Float>(
    x: &Tensor<F>,
    weight: &Tensor<F>,
    bias: &Tensor<F>,
    s: usize,
    t: usize,
    ch: usize,
    #[comptime] taps: usize,
) -> F {
    let l = x.shape(1);
    let e = x.shape(2);
    let mut pre = bias[ch];
    for tap in 0..taps {
        if t + tap + 1 >= taps {
            pre += weight[tap * e + ch] * x[(s * l + t + tap + 1 - taps) * e + ch];
        }
    }
    pre
}

/// Backward of the convolution for (sequence, channel): `dx` and this sequence's share of
/// `dweight [K, E]`, `dbias [E]`.
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn conv_backward_kernel<F: Float>(
    x: &Tensor<F>,
    weight: &Tensor<F>,
    bias: &Tensor<F>,
    grad_out: &Tensor<F>,
    g_x: &mut Tensor<F>,
    part_w: &mut Tensor<F>,
    part_b: &mut Tensor<F>,
    #[comptime] l: usize,
    #[comptime] taps: usize,
    #[define(F)] _dtype: ElemType,
) {
    let pos = ABSOLUTE_POS;
    let e = x.shape(2);
    if pos >= x.shape(0) * e {
        terminate!();
    }
    let s = pos / e;
    let ch = pos % e;
    // ∂/∂pre at every step: SiLU'(p) = σ(p)(1 + p(1 − σ(p))).
    let mut g_pre = Array::<F>::new(l);
    let mut gb = F::new(0.0);
    for t in 0..l {
        let pre = conv_pre_activation::<F>(x, weight, bias, s, t, ch, taps);
        let sig = sigmoid::<F>(pre);
        let g = grad_out[(s * l + t) * e + ch] * sig * (F::new(1.0) + pre * (F::new(1.0) - sig));
        g_pre[t] = g;
        gb += g;
    }
    for tap in 0..taps {
        let mut gw = F::new(0.0);
        for t in 0..l {
            if t + tap + 1 >= taps {
                gw += g_pre[t] * x[(s * l + t + tap + 1 - taps) * e + ch];
            }
        }
        part_w[(s * taps + tap) * e + ch] = gw;
    }
    for src in 0..l {
        // Step `src` feeds step t = src + taps − 1 − tap through tap `tap`.
        let mut gx = F::new(0.0);
        for tap in 0..taps {
            let t = src + taps - 1 - tap;
            if t < l {
                gx += weight[tap * e + ch] * g_pre[t];
            }
        }
        g_x[(s * l + src) * e + ch] = gx;
    }
    part_b[s * e + ch] = gb;
}

/// `out[w] = Σ_s parts[s · width + w]` over `rows` rows, summed in row order.
#[cube(launch)]
pub(crate) fn sum_rows_kernel<F: Float>(
    parts: &Tensor<F>,
    out: &mut Tensor<F>,
    rows: u32,
    width: u32,
    #[define(F)] _dtype: ElemType,
) {
    let w = ABSOLUTE_POS;
    let width = width as usize;
    if w >= width {
        terminate!();
    }
    let mut total = F::new(0.0);
    for s in 0..rows as usize {
        total += parts[s * width + w];
    }
    out[w] = total;
}
