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

mod conv;
mod points;
mod scan;

use conv::*;
use points::*;
use scan::*;

use super::PointOps;
use super::fusion_meta::INDEX_DTYPE;

/// Units per cube of the FPS kernel (a power of two).
const FPS_BLOCK: usize = 256;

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
