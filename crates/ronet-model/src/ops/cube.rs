//! [`PointOps`] as CubeCL kernels for Burn's GPU backends (`--features wgpu`): every op runs on the
//! device, with no host round trip.
//!
//! The kernels follow the host references line by line (same distance order, same tie rules, same
//! recurrences), so the index ops return exactly the reference's indices and the float ops agree to
//! rounding (the GPU's `exp` instead of the host's polynomial). Launch shapes:
//!
//! - FPS: one cube per cloud, its units striding over the points, a shared-memory arg-max per pick.
//! - kNN / ball query: one unit per query, the k best kept sorted in registers.
//! - Scan forward and the causal convolution: one unit per (sequence, channel).
//! - Scan backward: one unit per (sequence, channel) for the per-channel gradients and one per
//!   (sequence, state) for `dB`, `dC`, each recomputing the states it needs (no `[S, L, E, N]`
//!   tensor in memory); per-channel parameter gradients are written per sequence and summed over the
//!   sequences in a fixed order, so results are reproducible run to run.
//!
//! Index outputs are I32 (the CubeCL backends' default int dtype).

use burn::backend::TensorMetadata;
use burn::backend::cubecl::dtype_to_storage_type;
use burn::backend::tensor::{FloatTensor, IntTensor};
use burn::tensor::{DType, Shape};
use burn_cubecl::CubeBackend;
use burn_cubecl::kernel::into_contiguous;
use burn_cubecl::ops::numeric::empty_device_dtype;
use burn_cubecl::tensor::CubeTensor;
use cubecl::calculate_cube_count_elemwise;
use cubecl::prelude::*;

use super::PointOps;

/// Index dtype of every index op on CubeCL backends (and of the Fusion metadata below).
pub(crate) const INDEX_DTYPE: DType = DType::I32;

/// Units per cube of the FPS kernel (a power of two).
const FPS_BLOCK: usize = 256;

#[cube]
fn squared_distance<F: Float>(points: &Tensor<F>, i: usize, x: F, y: F, z: F) -> F {
    let dx = points[i * 3] - x;
    let dy = points[i * 3 + 1] - y;
    let dz = points[i * 3 + 2] - z;
    dx * dx + dy * dy + dz * dz
}

#[cube]
fn sigmoid<F: Float>(x: F) -> F {
    F::new(1.0) / (F::new(1.0) + (-x).exp())
}

/// `max(x, 0) + ln(1 + e^{−|x|})`.
#[cube]
fn softplus<F: Float>(x: F) -> F {
    x.max(F::new(0.0)) + (-(x.abs())).exp().log1p()
}

/// FPS of cloud `CUBE_POS_X` (see `ronet_data::neighbors::fps_cycled`).
#[cube(launch)]
fn fps_kernel<F: Float, I: Int>(
    points: &Tensor<F>,
    dist: &mut Tensor<F>,
    out: &mut Tensor<I>,
    #[comptime] block: usize,
    #[define(F, I)] _dtypes: [ElemType; 2],
) {
    let b = CUBE_POS_X as usize;
    let tid = UNIT_POS_X as usize;
    let n = points.shape(1);
    let m = out.shape(1);
    let cloud = b * n;
    let mut sd = Shared::<[F]>::new_slice(block);
    let mut si = Shared::<[u32]>::new_slice(block);
    let mut j = tid;
    while j < n {
        dist[cloud + j] = F::new(3.0e38);
        j += block;
    }
    let mut picks = m;
    if n < m {
        picks = n;
    }
    let mut far = 0u32;
    for k in 0..picks {
        if tid == 0 {
            out[b * m + k] = I::cast_from(far);
        }
        let f = cloud + far as usize;
        let px = points[f * 3];
        let py = points[f * 3 + 1];
        let pz = points[f * 3 + 2];
        let mut best_d = F::new(-1.0);
        let mut best_i = u32::cast_from(n);
        let mut j = tid;
        while j < n {
            let d = squared_distance::<F>(points, cloud + j, px, py, pz);
            let mut dj = dist[cloud + j];
            if d < dj {
                dj = d;
                dist[cloud + j] = d;
            }
            if dj > best_d {
                best_d = dj;
                best_i = j as u32;
            }
            j += block;
        }
        sd[tid] = best_d;
        si[tid] = best_i;
        sync_cube();
        let mut stride = (block / 2).runtime();
        while stride > 0 {
            if tid < stride {
                let od = sd[tid + stride];
                let oi = si[tid + stride];
                let md = sd[tid];
                let mi = si[tid];
                if od > md || (od == md && oi < mi) {
                    sd[tid] = od;
                    si[tid] = oi;
                }
            }
            sync_cube();
            stride /= 2;
        }
        far = si[0];
        sync_cube();
    }
    // m > n: the whole FPS order again and again.
    if tid == 0 {
        let mut k = picks;
        while k < m {
            out[b * m + k] = out[b * m + k - n];
            k += 1;
        }
    }
}

/// The `k` nearest points of query `ABSOLUTE_POS` with `d² < max_d2`, nearest first, lower index on
/// ties (or with `first_in_order` the first `k` in point order), padded with the first of them;
/// with none inside, the nearest point of all `k` times (see
/// `ronet_data::neighbors::{knn, knn_excluding, ball_query, ball_query_first}`).
#[cube(launch)]
fn neighbors_kernel<F: Float, I: Int>(
    points: &Tensor<F>,
    queries: &Tensor<F>,
    out: &mut Tensor<I>,
    max_d2: f32,
    #[comptime] k: usize,
    #[comptime] exclude_self: bool,
    #[comptime] first_in_order: bool,
    #[define(F, I)] _dtypes: [ElemType; 2],
) {
    let pos = ABSOLUTE_POS;
    let n = points.shape(1);
    let q = queries.shape(1);
    if pos >= queries.shape(0) * q {
        terminate!();
    }
    let cloud = (pos / q) * n;
    let own = pos % q;
    let qx = queries[pos * 3];
    let qy = queries[pos * 3 + 1];
    let qz = queries[pos * 3 + 2];
    let limit = F::cast_from(max_d2);
    let mut bd = Array::<F>::new(k);
    let mut bi = Array::<u32>::new(k);
    let mut count = 0usize;
    let mut near_d = F::new(3.0e38);
    let mut near_i = 0u32;
    for i in 0..n {
        let mut allowed = true;
        if exclude_self {
            allowed = i != own;
        }
        if allowed {
            let d = squared_distance::<F>(points, cloud + i, qx, qy, qz);
            if d < near_d {
                near_d = d;
                near_i = i as u32;
            }
            if first_in_order {
                if d < limit && count < k {
                    bd[count] = d;
                    bi[count] = i as u32;
                    count += 1;
                }
            } else if d < limit && (count < k || d < bd[k - 1]) {
                let mut j = count;
                if count == k {
                    j = k - 1;
                }
                loop {
                    if j == 0 {
                        break;
                    }
                    if bd[j - 1] <= d {
                        break;
                    }
                    bd[j] = bd[j - 1];
                    bi[j] = bi[j - 1];
                    j -= 1;
                }
                bd[j] = d;
                bi[j] = i as u32;
                if count < k {
                    count += 1;
                }
            }
        }
    }
    for j in 0..k {
        let mut idx = near_i;
        if count > 0 {
            idx = bi[0];
            if j < count {
                idx = bi[j];
            }
        }
        out[pos * k + j] = I::cast_from(idx);
    }
}

/// The fused selective scan forward for (sequence, channel) `ABSOLUTE_POS` (see `scan::scan_forward`).
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
fn scan_forward_kernel<F: Float>(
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
fn scan_backward_channel_kernel<F: Float>(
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
fn scan_backward_state_kernel<F: Float>(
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

/// Causal depthwise conv + SiLU for (sequence, channel) `ABSOLUTE_POS` (see `conv::conv_forward`).
#[cube(launch)]
fn conv_forward_kernel<F: Float>(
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
fn conv_pre_activation<F: Float>(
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
fn conv_backward_kernel<F: Float>(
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
fn sum_rows_kernel<F: Float>(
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

fn empty_like(like: &CubeTensor, shape: impl Into<Shape>, dtype: DType) -> CubeTensor {
    empty_device_dtype(
        like.client.clone(),
        like.device.clone(),
        shape.into(),
        dtype,
    )
}

/// Cube count and dim for one unit per element of `units`.
fn elementwise(like: &CubeTensor, units: usize) -> (CubeCount, CubeDim) {
    let dim = CubeDim::new(&like.client, units);
    (calculate_cube_count_elemwise(&like.client, units, dim), dim)
}

/// Contiguous `parts [S, ...]` summed over the first axis → `shape` (the remaining elements).
fn sum_over_sequences(parts: CubeTensor, shape: impl Into<Shape>) -> CubeTensor {
    let shape = shape.into();
    let width = shape.num_elements();
    let rows = parts.shape().num_elements() / width.max(1);
    let dtype = parts.dtype;
    let out = empty_like(&parts, shape, dtype);
    let (count, dim) = elementwise(&parts, width);
    sum_rows_kernel::launch(
        &out.client,
        count,
        dim,
        parts.into_tensor_arg(),
        out.clone().into_tensor_arg(),
        rows as u32,
        width as u32,
        dtype_to_storage_type(dtype),
    );
    out
}

fn neighbors(
    points: CubeTensor,
    queries: CubeTensor,
    k: usize,
    max_d2: f32,
    exclude_self: bool,
    first_in_order: bool,
) -> CubeTensor {
    let (points, queries) = (into_contiguous(points), into_contiguous(queries));
    let [b, q, _] = queries.shape().dims::<3>();
    let out = empty_like(&points, [b, q, k], INDEX_DTYPE);
    if k == 0 || b * q == 0 {
        return out;
    }
    let (count, dim) = elementwise(&points, b * q);
    let dtypes = [
        dtype_to_storage_type(points.dtype),
        dtype_to_storage_type(INDEX_DTYPE),
    ];
    neighbors_kernel::launch(
        &out.client,
        count,
        dim,
        points.into_tensor_arg(),
        queries.into_tensor_arg(),
        out.clone().into_tensor_arg(),
        max_d2,
        k,
        exclude_self,
        first_in_order,
        dtypes,
    );
    out
}

impl PointOps for CubeBackend {
    fn farthest_point_sample(points: FloatTensor<Self>, m: usize) -> IntTensor<Self> {
        let points = into_contiguous(points);
        let [b, n, _] = points.shape().dims::<3>();
        let out = empty_like(&points, [b, m], INDEX_DTYPE);
        if m == 0 || b == 0 {
            return out;
        }
        let dist = empty_like(&points, [b, n], points.dtype);
        let dtypes = [
            dtype_to_storage_type(points.dtype),
            dtype_to_storage_type(INDEX_DTYPE),
        ];
        fps_kernel::launch(
            &out.client,
            CubeCount::Static(b as u32, 1, 1),
            CubeDim::new_1d(FPS_BLOCK as u32),
            points.into_tensor_arg(),
            dist.into_tensor_arg(),
            out.clone().into_tensor_arg(),
            FPS_BLOCK,
            dtypes,
        );
        out
    }

    fn knn(
        points: FloatTensor<Self>,
        queries: FloatTensor<Self>,
        k: usize,
        exclude_self: bool,
    ) -> IntTensor<Self> {
        let [_, n, _] = points.shape().dims::<3>();
        let [_, q, _] = queries.shape().dims::<3>();
        assert!(
            !exclude_self || (q == n && n > 1),
            "knn excluding self needs queries == points and at least two points"
        );
        neighbors(points, queries, k, f32::MAX, exclude_self, false)
    }

    fn ball_query(
        points: FloatTensor<Self>,
        queries: FloatTensor<Self>,
        radius: f32,
        k: usize,
        first_in_order: bool,
    ) -> IntTensor<Self> {
        neighbors(points, queries, k, radius * radius, false, first_in_order)
    }

    fn causal_conv_silu(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let [x, weight, bias] = [x, weight, bias].map(into_contiguous);
        let [s, l, e] = x.shape().dims::<3>();
        let [taps, _] = weight.shape().dims::<2>();
        let out = empty_like(&x, [s, l, e], x.dtype);
        let (count, dim) = elementwise(&x, s * e);
        let dtype = dtype_to_storage_type(x.dtype);
        conv_forward_kernel::launch(
            &out.client,
            count,
            dim,
            x.into_tensor_arg(),
            weight.into_tensor_arg(),
            bias.into_tensor_arg(),
            out.clone().into_tensor_arg(),
            taps,
            dtype,
        );
        out
    }

    fn causal_conv_silu_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        grad_out: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        let [x, weight, bias, grad_out] = [x, weight, bias, grad_out].map(into_contiguous);
        let [s, l, e] = x.shape().dims::<3>();
        let [taps, _] = weight.shape().dims::<2>();
        let dtype = x.dtype;
        let g_x = empty_like(&x, [s, l, e], dtype);
        let part_w = empty_like(&x, [s, taps, e], dtype);
        let part_b = empty_like(&x, [s, e], dtype);
        let (count, dim) = elementwise(&x, s * e);
        conv_backward_kernel::launch(
            &g_x.client,
            count,
            dim,
            x.into_tensor_arg(),
            weight.into_tensor_arg(),
            bias.into_tensor_arg(),
            grad_out.into_tensor_arg(),
            g_x.clone().into_tensor_arg(),
            part_w.clone().into_tensor_arg(),
            part_b.clone().into_tensor_arg(),
            l,
            taps,
            dtype_to_storage_type(dtype),
        );
        (
            g_x,
            sum_over_sequences(part_w, [taps, e]),
            sum_over_sequences(part_b, [e]),
        )
    }

    fn selective_scan(
        u: FloatTensor<Self>,
        delta: FloatTensor<Self>,
        delta_bias: FloatTensor<Self>,
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        c: FloatTensor<Self>,
        d: FloatTensor<Self>,
        z: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let [u, delta, delta_bias, a, b, c, d, z] =
            [u, delta, delta_bias, a, b, c, d, z].map(into_contiguous);
        let [s, l, e] = u.shape().dims::<3>();
        let [_, n] = a.shape().dims::<2>();
        let out = empty_like(&u, [s, l, e], u.dtype);
        let (count, dim) = elementwise(&u, s * e);
        let dtype = dtype_to_storage_type(u.dtype);
        scan_forward_kernel::launch(
            &out.client,
            count,
            dim,
            u.into_tensor_arg(),
            delta.into_tensor_arg(),
            delta_bias.into_tensor_arg(),
            a.into_tensor_arg(),
            b.into_tensor_arg(),
            c.into_tensor_arg(),
            d.into_tensor_arg(),
            z.into_tensor_arg(),
            out.clone().into_tensor_arg(),
            n,
            dtype,
        );
        out
    }

    fn selective_scan_backward(
        u: FloatTensor<Self>,
        delta: FloatTensor<Self>,
        delta_bias: FloatTensor<Self>,
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        c: FloatTensor<Self>,
        d: FloatTensor<Self>,
        z: FloatTensor<Self>,
        grad_out: FloatTensor<Self>,
    ) -> (
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
    ) {
        let [u, delta, delta_bias, a, b, c, d, z, grad_out] =
            [u, delta, delta_bias, a, b, c, d, z, grad_out].map(into_contiguous);
        let [s, l, e] = u.shape().dims::<3>();
        let [_, n] = a.shape().dims::<2>();
        let dtype = u.dtype;
        let storage = dtype_to_storage_type(dtype);
        let seq = |w: usize| empty_like(&u, [s, l, w], dtype);
        let (g_u, g_delta, g_z, g_b, g_c) = (seq(e), seq(e), seq(e), seq(n), seq(n));
        let part_a = empty_like(&u, [s, e, n], dtype);
        let part_d = empty_like(&u, [s, e], dtype);
        let part_bias = empty_like(&u, [s, e], dtype);
        let (count, dim) = elementwise(&u, s * e);
        scan_backward_channel_kernel::launch(
            &u.client,
            count,
            dim,
            u.clone().into_tensor_arg(),
            delta.clone().into_tensor_arg(),
            delta_bias.clone().into_tensor_arg(),
            a.clone().into_tensor_arg(),
            b.clone().into_tensor_arg(),
            c.clone().into_tensor_arg(),
            d.into_tensor_arg(),
            z.clone().into_tensor_arg(),
            grad_out.clone().into_tensor_arg(),
            g_u.clone().into_tensor_arg(),
            g_delta.clone().into_tensor_arg(),
            g_z.clone().into_tensor_arg(),
            part_a.clone().into_tensor_arg(),
            part_d.clone().into_tensor_arg(),
            part_bias.clone().into_tensor_arg(),
            l,
            n,
            storage,
        );
        let (count, dim) = elementwise(&u, s * n);
        scan_backward_state_kernel::launch(
            &u.client.clone(),
            count,
            dim,
            u.into_tensor_arg(),
            delta.into_tensor_arg(),
            delta_bias.into_tensor_arg(),
            a.into_tensor_arg(),
            b.into_tensor_arg(),
            c.into_tensor_arg(),
            z.into_tensor_arg(),
            grad_out.into_tensor_arg(),
            g_b.clone().into_tensor_arg(),
            g_c.clone().into_tensor_arg(),
            l,
            n,
            storage,
        );
        (
            g_u,
            g_delta,
            sum_over_sequences(part_bias, [e]),
            sum_over_sequences(part_a, [e, n]),
            g_b,
            g_c,
            sum_over_sequences(part_d, [e]),
            g_z,
        )
    }
}

// Fusion metadata (the output shapes and dtypes, known before the kernels run).

use burn::backend::fusion::custom::TensorSpec;

pub(crate) fn fps_meta(points: &TensorSpec, m: &usize) -> TensorSpec {
    TensorSpec::new(Shape::new([points.shape[0], *m]), INDEX_DTYPE)
}

pub(crate) fn knn_meta(
    _points: &TensorSpec,
    queries: &TensorSpec,
    k: &usize,
    _exclude_self: &bool,
) -> TensorSpec {
    TensorSpec::new(
        Shape::new([queries.shape[0], queries.shape[1], *k]),
        INDEX_DTYPE,
    )
}

pub(crate) fn ball_query_meta(
    _points: &TensorSpec,
    queries: &TensorSpec,
    _radius: &f32,
    k: &usize,
    _first_in_order: &bool,
) -> TensorSpec {
    TensorSpec::new(
        Shape::new([queries.shape[0], queries.shape[1], *k]),
        INDEX_DTYPE,
    )
}

pub(crate) fn conv_backward_meta(
    x: &TensorSpec,
    weight: &TensorSpec,
    bias: &TensorSpec,
    _grad_out: &TensorSpec,
) -> (TensorSpec, TensorSpec, TensorSpec) {
    (x.clone(), weight.clone(), bias.clone())
}

#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub(crate) fn scan_backward_meta(
    u: &TensorSpec,
    delta: &TensorSpec,
    delta_bias: &TensorSpec,
    a: &TensorSpec,
    b: &TensorSpec,
    c: &TensorSpec,
    d: &TensorSpec,
    z: &TensorSpec,
    _grad_out: &TensorSpec,
) -> (
    TensorSpec,
    TensorSpec,
    TensorSpec,
    TensorSpec,
    TensorSpec,
    TensorSpec,
    TensorSpec,
    TensorSpec,
) {
    (
        u.clone(),
        delta.clone(),
        delta_bias.clone(),
        a.clone(),
        b.clone(),
        c.clone(),
        d.clone(),
        z.clone(),
    )
}
