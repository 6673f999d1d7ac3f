//! The fused ops as plain tensor code. The selective scan is a per-step loop of ordinary tensor ops (how `burn-mamba` writes
//! it): the autodiff cross-check of the custom op's backward, and the baseline of the scan
//! benchmark. Under Burn's autodiff every step's slice allocates a full-size gradient, so its
//! backward is quadratic in the sequence length — use [`super::selective_scan`] in models.

use burn::prelude::*;
use burn::tensor::activation::{silu, softplus};

use super::ScanInput;

/// Same contract and shapes as [`super::selective_scan`].
pub fn selective_scan_naive(input: ScanInput) -> Tensor<3> {
    let ScanInput {
        u,
        delta,
        delta_bias,
        a,
        b,
        c,
        d,
        z,
    } = input;
    let [s, l, e] = u.dims();
    let [_, n] = a.dims();
    let dt = softplus(delta + delta_bias.clone().reshape([1, 1, e]), 1.0);
    let decay = (dt.clone().unsqueeze_dim::<4>(3) * a.reshape([1, 1, e, n])).exp(); // [S, L, E, N]
    let drive = (dt * u.clone()).unsqueeze_dim::<4>(3) * b.unsqueeze_dim::<4>(2); // [S, L, E, N]
    let mut h: Tensor<3> = Tensor::zeros([s, e, n], &decay.device());
    let mut ys = Vec::with_capacity(l);
    for t in 0..l {
        let decay_t = decay.clone().narrow(1, t, 1).reshape([s, e, n]);
        let drive_t = drive.clone().narrow(1, t, 1).reshape([s, e, n]);
        h = decay_t * h + drive_t;
        let c_t = c.clone().narrow(1, t, 1); // [S, 1, N]
        ys.push((h.clone() * c_t).sum_dim(2).reshape([s, 1, e]));
    }
    let y = Tensor::cat(ys, 1) + u * d.reshape([1, 1, e]);
    y * silu(z)
}

/// Same contract and shapes as [`super::causal_conv_silu`]: left zero padding, K slices.
pub fn causal_conv_silu_naive(x: Tensor<3>, weight: Tensor<2>, bias: Tensor<1>) -> Tensor<3> {
    let [s, l, e] = x.dims();
    let k = weight.dims()[0];
    let padded = Tensor::cat(vec![Tensor::zeros([s, k - 1, e], &x.device()), x], 1);
    let mut out = bias.reshape([1, 1, e]).expand([s, l, e]);
    for tap in 0..k {
        let w = weight.clone().narrow(0, tap, 1).reshape([1, 1, e]);
        out = out + padded.clone().narrow(1, tap, l) * w;
    }
    silu(out)
}
