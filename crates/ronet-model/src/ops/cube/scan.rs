//! The selective scan's kernels: forward, and the backward per channel and per state.

use cubecl::prelude::*;

#[cube]
pub(crate) fn sigmoid<F: Float>(x: F) -> F {
    F::new(1.0) / (F::new(1.0) + (-x).exp())
}

/// `max(x, 0) + ln(1 + e^{−|x|})`.
#[cube]
pub(crate) fn softplus<F: Float>(x: F) -> F {
    x.max(F::new(0.0)) + (-(x.abs())).exp().log1p()
}

/// The fused selective scan forward for (sequence, channel) `ABSOLUTE_POS` (see `scan::scan_forward`).
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn scan_forward_kernel<F: Float>(
    u: &Tensor<F>,
    delta: &Tensor<F>,
    delta_bias: &Tensor<F>,
    a: &Tensor<F>,
    b: &Tensor<F>,
    c: &Tensor<F>,
    d: &Tensor<F>,
    z: &Tensor<F>,
    out: &mut Tensor<F>,
    #[comptime] n: usize,
    #[define(F)] _dtype: ElemType,
) {
    let pos = ABSOLUTE_POS;
    let l = u.shape(1);
    let e = u.shape(2);
    if pos >= u.shape(0) * e {
        terminate!();
    }
    let s = pos / e;
    let ch = pos % e;
    let mut h = Array::<F>::new(n);
    for j in 0..n {
        h[j] = F::new(0.0);
    }
    let bias = delta_bias[ch];
    let skip = d[ch];
    for t in 0..l {
        let i = (s * l + t) * e + ch;
        let dt = softplus::<F>(delta[i] + bias);
        let ut = u[i];
        let row = (s * l + t) * n;
        let mut y = skip * ut;
        for j in 0..n {
            h[j] = (dt * a[ch * n + j]).exp() * h[j] + dt * ut * b[row + j];
            y += h[j] * c[row + j];
        }
        let zt = z[i];
        out[i] = y * zt * sigmoid::<F>(zt);
    }
}

/// Scan backward, per (sequence, channel): `du`, `d delta`, `dz`, and this sequence's share of
/// `dA [E, N]`, `dD [E]`, `d delta_bias [E]` (see `scan::backward_one`).
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn scan_backward_channel_kernel<F: Float>(
    u: &Tensor<F>,
    delta: &Tensor<F>,
    delta_bias: &Tensor<F>,
    a: &Tensor<F>,
    b: &Tensor<F>,
    c: &Tensor<F>,
    d: &Tensor<F>,
    z: &Tensor<F>,
    grad_out: &Tensor<F>,
    g_u: &mut Tensor<F>,
    g_delta: &mut Tensor<F>,
    g_z: &mut Tensor<F>,
    part_a: &mut Tensor<F>,
    part_d: &mut Tensor<F>,
    part_bias: &mut Tensor<F>,
    #[comptime] l: usize,
    #[comptime] n: usize,
    #[define(F)] _dtype: ElemType,
) {
    let pos = ABSOLUTE_POS;
    let e = u.shape(2);
    if pos >= u.shape(0) * e {
        terminate!();
    }
    let s = pos / e;
    let ch = pos % e;
    let bias = delta_bias[ch];
    let skip = d[ch];
    let mut dts = Array::<F>::new(l);
    let mut us = Array::<F>::new(l);
    let mut gys = Array::<F>::new(l);
    let mut hs = Array::<F>::new(l);
    let mut g_dt = Array::<F>::new(l);
    let mut g_us = Array::<F>::new(l);
    let mut y0 = Array::<F>::new(l);
    for t in 0..l {
        let i = (s * l + t) * e + ch;
        dts[t] = softplus::<F>(delta[i] + bias);
        us[t] = u[i];
        let zt = z[i];
        gys[t] = grad_out[i] * zt * sigmoid::<F>(zt);
        g_dt[t] = F::new(0.0);
        g_us[t] = gys[t] * skip;
        y0[t] = F::new(0.0);
    }
    for j in 0..n {
        let aj = a[ch * n + j];
        let mut h = F::new(0.0);
        for t in 0..l {
            let row = (s * l + t) * n + j;
            h = (dts[t] * aj).exp() * h + dts[t] * us[t] * b[row];
            hs[t] = h;
            y0[t] += h * c[row];
        }
        let mut carry = F::new(0.0);
        let mut ga = F::new(0.0);
        for back in 0..l {
            let t = l - 1 - back;
            let row = (s * l + t) * n + j;
            let b_tj = b[row];
            let gh = gys[t] * c[row] + carry;
            let mut h_prev = F::new(0.0);
            if t > 0 {
                h_prev = hs[t - 1];
            }
            let dec = (dts[t] * aj).exp();
            let g_exponent = gh * h_prev * dec;
            g_dt[t] += g_exponent * aj + gh * b_tj * us[t];
            ga += g_exponent * dts[t];
            g_us[t] += gh * dts[t] * b_tj;
            carry = dec * gh;
        }
        part_a[(s * e + ch) * n + j] = ga;
    }
    let mut gd = F::new(0.0);
    let mut gbias = F::new(0.0);
    for t in 0..l {
        let i = (s * l + t) * e + ch;
        let y1 = y0[t] + skip * us[t];
        let zt = z[i];
        let sig = sigmoid::<F>(zt);
        g_z[i] = grad_out[i] * y1 * sig * (F::new(1.0) + zt * (F::new(1.0) - sig));
        let g_pre = g_dt[t] * sigmoid::<F>(delta[i] + bias);
        g_delta[i] = g_pre;
        gbias += g_pre;
        gd += gys[t] * us[t];
        g_u[i] = g_us[t];
    }
    part_d[s * e + ch] = gd;
    part_bias[s * e + ch] = gbias;
}

/// Scan backward, per (sequence, state): `dB`, `dC` (sums over the channels, so owned by one unit).
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn scan_backward_state_kernel<F: Float>(
    u: &Tensor<F>,
    delta: &Tensor<F>,
    delta_bias: &Tensor<F>,
    a: &Tensor<F>,
    b: &Tensor<F>,
    c: &Tensor<F>,
    z: &Tensor<F>,
    grad_out: &Tensor<F>,
    g_b: &mut Tensor<F>,
    g_c: &mut Tensor<F>,
    #[comptime] l: usize,
    #[comptime] n: usize,
    #[define(F)] _dtype: ElemType,
) {
    let pos = ABSOLUTE_POS;
    let e = u.shape(2);
    if pos >= u.shape(0) * n {
        terminate!();
    }
    let s = pos / n;
    let j = pos % n;
    let mut hs = Array::<F>::new(l);
    let mut sum_b = Array::<F>::new(l);
    let mut sum_c = Array::<F>::new(l);
    for t in 0..l {
        sum_b[t] = F::new(0.0);
        sum_c[t] = F::new(0.0);
    }
    for ch in 0..e {
        let aj = a[ch * n + j];
        let bias = delta_bias[ch];
        let mut h = F::new(0.0);
        for t in 0..l {
            let i = (s * l + t) * e + ch;
            let dt = softplus::<F>(delta[i] + bias);
            h = (dt * aj).exp() * h + dt * u[i] * b[(s * l + t) * n + j];
            hs[t] = h;
        }
        let mut carry = F::new(0.0);
        for back in 0..l {
            let t = l - 1 - back;
            let i = (s * l + t) * e + ch;
            let dt = softplus::<F>(delta[i] + bias);
            let zt = z[i];
            let gy = grad_out[i] * zt * sigmoid::<F>(zt);
            let gh = gy * c[(s * l + t) * n + j] + carry;
            sum_c[t] += gy * hs[t];
            sum_b[t] += gh * dt * u[i];
            carry = (dt * aj).exp() * gh;
        }
    }
    for t in 0..l {
        g_b[(s * l + t) * n + j] = sum_b[t];
        g_c[(s * l + t) * n + j] = sum_c[t];
    }
}
