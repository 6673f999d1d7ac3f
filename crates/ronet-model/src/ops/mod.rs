//! Custom ops: farthest point sampling, ball query, kNN, Mamba's selective scan and causal
//! convolution, the PointNet layers' training-mode BatchNorm + ReLU, LeakyReLU, and the row gather
//! of the neighbourhoods.
//!
//! Three parts (STYLE §3): the plain-Rust reference — `ronet_data::neighbors`, [`scan`], [`conv`],
//! [`norm`], [`leaky`], [`gather`] —
//! (the specification and the test oracle), the backend-extension trait [`PointOps`] whose default
//! bodies run that reference on the host for any backend (Flex, NdArray, via [`host`]), and an
//! `Autodiff` implementation (indices carry no gradient; the other ops have hand-written
//! backwards). [`naive`] holds the plain tensor versions. With the `wgpu` feature the CubeCL backend
//! implements the index ops, the scan and the convolution as GPU kernels (module `cube`; the layer
//! ops run only on Flex, [`fuses_layer_ops`]), and the macro generates the lazy
//! `Fusion` implementation from each op's output metadata; callers only use the `Tensor`-level
//! functions below, whatever the backend.
//!
//! Index outputs use the device's default int dtype (I32 on Flex and CubeCL, I64 on NdArray).

mod autodiff;
pub mod conv;
#[cfg(feature = "wgpu")]
mod cube;
#[cfg(feature = "wgpu")]
mod fusion_meta;
pub mod gather;
pub mod host;
pub mod leaky;
pub mod naive;
pub mod norm;
pub mod scan;
mod scan_math;

use burn::backend::tensor::{FloatTensor, IntTensor};
use burn::backend::{Backend, Dispatch, backend_extension};
use burn::prelude::*;

pub use crate::choices::Grouping;

/// Backend extension for the point-cloud ops and the selective scan.
///
/// Every default body reads the inputs to the host and runs the reference, which is exact for the
/// index ops and the fastest option on the CPU backends (the data is already in host memory).
#[backend_extension(
    Flex: cfg(feature = "flex"),
    NdArray: cfg(feature = "ndarray"),
    Cube: cfg(feature = "wgpu"),
    Fusion: cfg(feature = "wgpu"),
    Autodiff
)]
pub trait PointOps: Backend {
    /// How the host bodies read a float tensor: a copy by default.
    const READ_FLOATS: host::ReadFloats<Self> = host::copied::<Self>;

    /// `points [B, N, 3]` → `[B, m]` FPS indices starting at point 0 (cycled when `m > N`).
    #[fusion(meta = crate::ops::fusion_meta::fps_meta)]
    fn farthest_point_sample(points: FloatTensor<Self>, m: usize) -> IntTensor<Self> {
        host::farthest_point_sample::<Self>(points, m)
    }

    /// `points [B, N, 3]`, `queries [B, Q, 3]` → `[B, Q, k]` nearest points, nearest first.
    /// With `exclude_self` the queries are the points themselves and query i never returns i.
    #[fusion(meta = crate::ops::fusion_meta::knn_meta)]
    fn knn(
        points: FloatTensor<Self>,
        queries: FloatTensor<Self>,
        k: usize,
        exclude_self: bool,
    ) -> IntTensor<Self> {
        host::knn::<Self>(points, queries, k, exclude_self)
    }

    /// `points [B, N, 3]`, `queries [B, Q, 3]` → `[B, Q, k]`: the k nearest with `d² < radius²`,
    /// padded with the nearest (see `ronet_data::neighbors::ball_query`), or with
    /// `first_in_order` the first k in point order, padded with the first
    /// (`ronet_data::neighbors::ball_query_first`, pointnet2's semantics).
    #[fusion(meta = crate::ops::fusion_meta::ball_query_meta)]
    fn ball_query(
        points: FloatTensor<Self>,
        queries: FloatTensor<Self>,
        radius: f32,
        k: usize,
        first_in_order: bool,
    ) -> IntTensor<Self> {
        host::ball_query::<Self>(points, queries, radius, k, first_in_order)
    }

    /// Causal depthwise conv + SiLU (see [`causal_conv_silu`] and [`conv`]).
    #[fusion(dtype = x, shape = x)]
    fn causal_conv_silu(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        host::causal_conv_silu::<Self>([x, weight, bias])
    }

    /// Gradients of [`causal_conv_silu`] for `grad_out`: `(dx, dweight, dbias)`.
    #[fusion(meta = crate::ops::fusion_meta::conv_backward_meta)]
    fn causal_conv_silu_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        grad_out: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        let [gx, gw, gb] = host::causal_conv_silu_backward::<Self>([x, weight, bias, grad_out]);
        (gx, gw, gb)
    }

    /// The fused selective scan (see [`selective_scan`] and [`scan`]).
    #[allow(clippy::too_many_arguments)]
    #[fusion(dtype = u, shape = u)]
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
        host::selective_scan::<Self>([u, delta, delta_bias, a, b, c, d, z])
    }

    /// Gradients of [`selective_scan`] for `grad_out`, in input order. The hidden states are
    /// recomputed, never stored, so memory stays at the size of the inputs.
    #[allow(clippy::too_many_arguments, clippy::type_complexity)]
    #[fusion(meta = crate::ops::fusion_meta::scan_backward_meta)]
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
        let [gu, gdelta, gbias, ga, gb, gc, gd, gz] =
            host::selective_scan_backward::<Self>([u, delta, delta_bias, a, b, c, d, z], grad_out);
        (gu, gdelta, gbias, ga, gb, gc, gd, gz)
    }

    /// Rows of `values [R, C]` picked by `index [M]` → `[M, C]` (see [`gather_points`]).
    #[fusion(meta = crate::ops::fusion_meta::gather_rows_meta)]
    fn gather_rows(values: FloatTensor<Self>, index: IntTensor<Self>) -> FloatTensor<Self> {
        host::gather_rows::<Self>(values, index)
    }

    /// Gradient of [`gather_rows`] for `grad_out [M, C]`: `[rows, C]`.
    #[fusion(meta = crate::ops::fusion_meta::gather_rows_backward_meta)]
    fn gather_rows_backward(
        index: IntTensor<Self>,
        grad_out: FloatTensor<Self>,
        rows: usize,
    ) -> FloatTensor<Self> {
        host::gather_rows_backward::<Self>(index, grad_out, rows)
    }

    /// LeakyReLU with `slope` below zero (see [`leaky_relu`](fn@leaky_relu)).
    #[fusion(dtype = x, shape = x)]
    fn fused_leaky_relu(x: FloatTensor<Self>, slope: f32) -> FloatTensor<Self> {
        host::leaky_relu::<Self>(x, slope)
    }

    /// Gradient of [`fused_leaky_relu`] for `grad_out`, from its output.
    #[fusion(dtype = out, shape = out)]
    fn fused_leaky_relu_backward(
        out: FloatTensor<Self>,
        grad_out: FloatTensor<Self>,
        slope: f32,
    ) -> FloatTensor<Self> {
        host::leaky_relu_backward::<Self>([out, grad_out], slope)
    }

    /// Training-mode BatchNorm over the rows of `x [R, C]`, ReLU after it when `relu` (see
    /// [`batch_norm_rows`](fn@batch_norm_rows) and [`norm`]): the output and the batch statistics `[2, C]` (mean, then
    /// the biased variance).
    #[fusion(meta = crate::ops::fusion_meta::norm_meta)]
    fn batch_norm_rows(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        relu: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        let [out, stats] = host::batch_norm_rows::<Self>([x, gamma, beta], relu);
        (out, stats)
    }

    /// Gradients of [`batch_norm_rows`] for `grad_out`, from its input, output and statistics:
    /// `(dx, dgamma, dbeta)`.
    #[fusion(meta = crate::ops::fusion_meta::norm_backward_meta)]
    fn batch_norm_rows_backward(
        x: FloatTensor<Self>,
        out: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        stats: FloatTensor<Self>,
        grad_out: FloatTensor<Self>,
        relu: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        let [gx, gg, gb] =
            host::batch_norm_rows_backward::<Self>([x, out, gamma, stats, grad_out], relu);
        (gx, gg, gb)
    }
}

/// Flex lends its tensors' memory: the host bodies read their inputs in place (other backends copy
/// them to the host, since autodiff keeps them alive and a read cannot take them over).
#[cfg(feature = "flex")]
impl PointOps for burn::backend::Flex {
    const READ_FLOATS: host::ReadFloats<Self> = host::flex_floats;
}

#[cfg(feature = "ndarray")]
#[allow(deprecated)]
impl PointOps for burn::backend::NdArray {}

/// Farthest point sampling: `points [B, N, 3]` → `[B, m]` indices, first pick index 0, ties to the
/// lower index; cycled in FPS order when `m > N` (the reference is `ronet_data::neighbors::fps_cycled`).
pub fn farthest_point_sample(points: Tensor<3>, m: usize) -> Tensor<2, Int> {
    check_xyz(&points, "farthest_point_sample");
    Tensor::from_dispatch(<Dispatch as PointOps>::farthest_point_sample(
        points.into_dispatch(),
        m,
    ))
}

/// pointnet2's FPS (the authors' code): as [`farthest_point_sample`], but no point within
/// √1e-3 m of the origin (`x² + y² + z² ≤ 1e-3`) is picked after the first pick, index 0. Such a
/// point is moved onto point 0, at distance 0 from the picked set; only when every point left is at
/// distance 0 (fewer usable points than `m`) can it be picked, where pointnet2 picks index 0.
pub fn farthest_point_sample_skipping_origin(points: Tensor<3>, m: usize) -> Tensor<2, Int> {
    check_xyz(&points, "farthest_point_sample_skipping_origin");
    let [b, n, _] = points.dims();
    let near = points
        .clone()
        .powi_scalar(2)
        .sum_dim(2)
        .lower_equal_elem(1e-3)
        .expand([b, n, 3]);
    let first = points.clone().narrow(1, 0, 1).expand([b, n, 3]);
    farthest_point_sample(points.mask_where(near, first), m)
}

/// k nearest neighbours: `points [B, N, 3]`, `queries [B, Q, 3]` → `[B, Q, k]`, nearest first.
pub fn knn(points: Tensor<3>, queries: Tensor<3>, k: usize) -> Tensor<3, Int> {
    check_pair(&points, &queries, "knn");
    Tensor::from_dispatch(<Dispatch as PointOps>::knn(
        points.into_dispatch(),
        queries.into_dispatch(),
        k,
        false,
    ))
}

/// k nearest neighbours of every point in its own set, never the point itself: `[B, N, 3]` →
/// `[B, N, k]` (a whole-point duplicate of the point is a neighbour at distance 0).
pub fn knn_excluding_self(points: Tensor<3>, k: usize) -> Tensor<3, Int> {
    check_xyz(&points, "knn_excluding_self");
    let dispatch = points.into_dispatch();
    Tensor::from_dispatch(<Dispatch as PointOps>::knn(
        dispatch.clone(),
        dispatch,
        k,
        true,
    ))
}

/// Ball query: `points [B, N, 3]`, `queries [B, Q, 3]` → `[B, Q, k]`, the neighbours chosen as
/// `grouping` says.
pub fn ball_query(
    points: Tensor<3>,
    queries: Tensor<3>,
    radius: f32,
    k: usize,
    grouping: Grouping,
) -> Tensor<3, Int> {
    check_pair(&points, &queries, "ball_query");
    Tensor::from_dispatch(<Dispatch as PointOps>::ball_query(
        points.into_dispatch(),
        queries.into_dispatch(),
        radius,
        k,
        grouping == Grouping::First,
    ))
}

/// Inputs of the fused selective scan (mamba_ssm's `selective_scan_fn(u, delta, A, B, C, D, z,
/// delta_bias, delta_softplus=True)`).
///
/// # Shapes
/// - `u`, `delta`, `z`: `[S, L, E]` (sequences, steps, channels)
/// - `delta_bias`, `d`: `[E]`
/// - `a`: `[E, N]` (N = state size; negative for a stable scan)
/// - `b`, `c`: `[S, L, N]`
#[derive(Debug, Clone)]
pub struct ScanInput {
    pub u: Tensor<3>,
    pub delta: Tensor<3>,
    pub delta_bias: Tensor<1>,
    pub a: Tensor<2>,
    pub b: Tensor<3>,
    pub c: Tensor<3>,
    pub d: Tensor<1>,
    pub z: Tensor<3>,
}

/// Mamba-1's selective scan with the discretisation, `D` skip and gate fused in:
/// `Δ = softplus(delta + delta_bias)`, `h_t = exp(Δ_t A) ⊙ h_{t−1} + Δ_t B_t u_t` (`h_0 = 0`),
/// `out_t = (h_t C_t + D ⊙ u_t) ⊙ SiLU(z_t)` → `[S, L, E]`.
///
/// Differentiable in every input, with a hand-written backward on autodiff devices.
pub fn selective_scan(input: ScanInput) -> Tensor<3> {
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
    let [e_a, n] = a.dims();
    assert_eq!(
        delta.dims(),
        [s, l, e],
        "selective_scan: delta must match u [S, L, E]"
    );
    assert_eq!(
        z.dims(),
        [s, l, e],
        "selective_scan: z must match u [S, L, E]"
    );
    assert_eq!(
        (delta_bias.dims(), d.dims()),
        ([e], [e]),
        "selective_scan: delta_bias, d are [E]"
    );
    assert_eq!(e_a, e, "selective_scan: a must be [E, N] with E = {e}");
    assert_eq!(b.dims(), [s, l, n], "selective_scan: b must be [S, L, N]");
    assert_eq!(c.dims(), [s, l, n], "selective_scan: c must be [S, L, N]");
    Tensor::from_dispatch(<Dispatch as PointOps>::selective_scan(
        u.into_dispatch(),
        delta.into_dispatch(),
        delta_bias.into_dispatch(),
        a.into_dispatch(),
        b.into_dispatch(),
        c.into_dispatch(),
        d.into_dispatch(),
        z.into_dispatch(),
    ))
}

/// Mamba's causal depthwise convolution followed by SiLU: `out[t, e] = SiLU(bias[e] +
/// Σ_k weight[k, e] · x[t − K + 1 + k, e])` with zeros before the first step (tap 0 = oldest).
///
/// # Shapes
/// - `x`: `[S, L, E]`, `weight`: `[K, E]`, `bias`: `[E]` → `[S, L, E]`
pub fn causal_conv_silu(x: Tensor<3>, weight: Tensor<2>, bias: Tensor<1>) -> Tensor<3> {
    let [_, _, e] = x.dims();
    let [_, e_w] = weight.dims();
    assert_eq!(
        (e_w, bias.dims()[0]),
        (e, e),
        "causal_conv_silu: weight [K, E], bias [E]"
    );
    Tensor::from_dispatch(<Dispatch as PointOps>::causal_conv_silu(
        x.into_dispatch(),
        weight.into_dispatch(),
        bias.into_dispatch(),
    ))
}

/// LeakyReLU, `x` where `x ≥ 0`, else `slope · x`, with `0 < slope < 1`: one pass each way on
/// Flex (Burn's `leaky_relu` elsewhere, see [`fuses_layer_ops`]).
pub fn leaky_relu<const D: usize>(x: Tensor<D>, slope: f32) -> Tensor<D> {
    assert!(
        slope > 0.0 && slope < 1.0,
        "leaky_relu: slope {slope} is not in (0, 1)"
    );
    if !fuses_layer_ops(&x.device()) {
        return burn::tensor::activation::leaky_relu(x, slope as f64);
    }
    Tensor::from_dispatch(<Dispatch as PointOps>::fused_leaky_relu(
        x.into_dispatch(),
        slope,
    ))
}

/// Whether `device` is Flex's, where the fused layer ops ([`batch_norm_rows`],
/// [`leaky_relu`](fn@leaky_relu), [`gather_points`]) read their inputs in place and beat Burn's
/// tensor ops. Elsewhere Burn's ops serve better: on a GPU its fusion of them, on NdArray its
/// own kernels (the host round trip copies every input and output there: the `small` training
/// step ran at half the speed).
pub fn fuses_layer_ops(device: &Device) -> bool {
    #[cfg(feature = "flex")]
    {
        matches!(
            device.clone().inner().as_dispatch(),
            burn::backend::DispatchDevice::Flex(_)
        )
    }
    #[cfg(not(feature = "flex"))]
    {
        let _ = device;
        false
    }
}

/// Training-mode BatchNorm of the channel-last `x [R, C]` (batch statistics, ε 1e-5), `gamma`,
/// `beta` `[C]`, with a ReLU after it when `relu`: the output `[R, C]` and the batch mean and biased
/// variance `[C]` (for the running statistics). One op with a hand-written backward on autodiff
/// devices; the statistics carry no gradient.
pub fn batch_norm_rows(
    x: Tensor<2>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    relu: bool,
) -> (Tensor<2>, Tensor<1>, Tensor<1>) {
    let [_, c] = x.dims();
    assert_eq!(
        (gamma.dims(), beta.dims()),
        ([c], [c]),
        "batch_norm_rows: gamma, beta are [C] with C = {c}"
    );
    let (out, stats) = <Dispatch as PointOps>::batch_norm_rows(
        x.into_dispatch(),
        gamma.into_dispatch(),
        beta.into_dispatch(),
        relu,
    );
    let stats: Tensor<2> = Tensor::from_dispatch(stats);
    let [mean, var] = [0, 1].map(|row| stats.clone().narrow(0, row, 1).reshape([c]));
    (Tensor::from_dispatch(out), mean, var)
}

/// Rows of `values [B, N, C]` picked by `indices [B, M]` → `[B, M, C]` (differentiable in `values`).
///
/// A row `select` on the flattened batch (whole rows copied; ~10× faster on Flex than an
/// element-wise `gather` for wide features); on Flex one op whose backward sums each row's sources
/// in parallel ([`gather`]), where `select`'s adds them one by one on one thread.
pub fn gather_points(values: Tensor<3>, indices: Tensor<2, Int>) -> Tensor<3> {
    let [batch, n, channels] = values.dims();
    let [batch_i, m] = indices.dims();
    assert_eq!(batch, batch_i, "gather_points: batch sizes differ");
    let device = indices.device();
    let offsets = Tensor::<1, Int>::arange(0..batch as i64, &device).mul_scalar(n as i64);
    let flat = (indices + offsets.unsqueeze_dim::<2>(1)).reshape([batch * m]);
    let rows = values.reshape([batch * n, channels]);
    let picked: Tensor<2> = if fuses_layer_ops(&device) {
        Tensor::from_dispatch(<Dispatch as PointOps>::gather_rows(
            rows.into_dispatch(),
            flat.into_dispatch(),
        ))
    } else {
        rows.select(0, flat)
    };
    picked.reshape([batch, m, channels])
}

/// Neighbourhoods of `values [B, N, C]` picked by `indices [B, Q, K]` → `[B, Q, K, C]`.
pub fn gather_groups(values: Tensor<3>, indices: Tensor<3, Int>) -> Tensor<4> {
    let [batch, q, k] = indices.dims();
    let [_, _, channels] = values.dims();
    gather_points(values, indices.reshape([batch, q * k])).reshape([batch, q, k, channels])
}

fn check_xyz(points: &Tensor<3>, op: &str) {
    let [_, n, three] = points.dims();
    assert!(
        three == 3 && n > 0,
        "{op}: points must be [B, N > 0, 3], got {:?}",
        points.dims()
    );
}

fn check_pair(points: &Tensor<3>, queries: &Tensor<3>, op: &str) {
    check_xyz(points, op);
    let [b, _, three] = queries.dims();
    assert!(
        three == 3 && b == points.dims()[0],
        "{op}: queries must be [B, Q, 3] with the points' batch, got {:?} and {:?}",
        queries.dims(),
        points.dims()
    );
}
