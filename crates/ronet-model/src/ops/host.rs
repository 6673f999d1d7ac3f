//! Host bodies of [`PointOps`](super::PointOps) for any backend: read the inputs, run the plain-Rust
//! reference, write the result back with the device's default dtypes.
//!
//! The index ops call `ronet_data::neighbors` (the specification); the other ops call the kernels
//! of [`super::scan`], [`super::conv`], [`super::norm`], [`super::leaky`], [`super::gather`], reading
//! their inputs as [`PointOps::READ_FLOATS`] says.

use burn::backend::tensor::{FloatTensor, IntTensor};
use burn::backend::{Backend, TensorMetadata, get_or_init_device_settings};
use burn::tensor::{DType, Shape, TensorData, read_sync};
use rayon::prelude::*;
use ronet_data::neighbors;

use super::PointOps;
use super::conv::{ConvDims, conv_backward, conv_forward};
use super::gather::{gather_backward, gather_forward};
use super::leaky::{leaky_backward, leaky_forward};
use super::norm::{NormStats, norm_backward, norm_forward};
use super::scan::{ScanDims, ScanSlices, scan_backward, scan_forward};

pub(crate) fn farthest_point_sample<B: Backend>(points: FloatTensor<B>, m: usize) -> IntTensor<B> {
    let device = points.device();
    let [batch, n, _] = points.shape().dims::<3>();
    let xyz = read_points::<B>(points);
    let idx: Vec<i64> = xyz
        .par_chunks(n)
        .flat_map_iter(|cloud| {
            neighbors::fps_cycled(cloud, m, 0)
                .into_iter()
                .map(|i| i as i64)
        })
        .collect();
    int_tensor::<B, _>(idx, [batch, m], &device)
}

pub(crate) fn knn<B: Backend>(
    points: FloatTensor<B>,
    queries: FloatTensor<B>,
    k: usize,
    exclude_self: bool,
) -> IntTensor<B> {
    let device = points.device();
    let [batch, n, _] = points.shape().dims::<3>();
    let [_, q, _] = queries.shape().dims::<3>();
    assert!(
        !exclude_self || q == n,
        "knn excluding self needs queries == points"
    );
    assert!(
        !exclude_self || n > 1,
        "knn excluding self needs at least two points"
    );
    let (xyz, qs) = (read_points::<B>(points), read_points::<B>(queries));
    let idx = per_query(&xyz, &qs, n, q, |cloud, query, i| {
        if exclude_self {
            neighbors::knn_excluding(cloud, query, k, i)
        } else {
            neighbors::knn(cloud, query, k)
        }
    });
    int_tensor::<B, _>(idx, [batch, q, k], &device)
}

pub(crate) fn ball_query<B: Backend>(
    points: FloatTensor<B>,
    queries: FloatTensor<B>,
    radius: f32,
    k: usize,
    first_in_order: bool,
) -> IntTensor<B> {
    let device = points.device();
    let [batch, n, _] = points.shape().dims::<3>();
    let [_, q, _] = queries.shape().dims::<3>();
    let (xyz, qs) = (read_points::<B>(points), read_points::<B>(queries));
    let idx = per_query(&xyz, &qs, n, q, |cloud, query, _| {
        if first_in_order {
            neighbors::ball_query_first(cloud, query, radius, k)
        } else {
            neighbors::ball_query(cloud, query, radius, k)
        }
    });
    int_tensor::<B, _>(idx, [batch, q, k], &device)
}

/// Runs `search(cloud, query, query_index)` for every query of every batch element, in parallel.
fn per_query(
    xyz: &[[f32; 3]],
    queries: &[[f32; 3]],
    n: usize,
    q: usize,
    search: impl Fn(&[[f32; 3]], [f32; 3], usize) -> Vec<(usize, f32)> + Sync,
) -> Vec<i64> {
    queries
        .par_iter()
        .enumerate()
        .flat_map_iter(|(flat, query)| {
            let cloud = &xyz[(flat / q) * n..(flat / q + 1) * n];
            search(cloud, *query, flat % q)
                .into_iter()
                .map(|(i, _)| i as i64)
        })
        .collect()
}

/// The eight scan inputs as backend tensors, in [`ScanSlices`] order.
pub(crate) type ScanTensors<B> = [FloatTensor<B>; 8];

pub(crate) fn selective_scan<B: PointOps>(inputs: ScanTensors<B>) -> FloatTensor<B> {
    let read = B::READ_FLOATS;
    let device = inputs[0].device();
    let dims = scan_dims::<B>(&inputs);
    let host = inputs.map(read);
    let out = scan_forward(&slices(&host), dims);
    float_tensor::<B>(out, [dims.s, dims.l, dims.e], &device)
}

pub(crate) fn selective_scan_backward<B: PointOps>(
    inputs: ScanTensors<B>,
    grad_out: FloatTensor<B>,
) -> ScanTensors<B> {
    let read = B::READ_FLOATS;
    let device = inputs[0].device();
    let dims = scan_dims::<B>(&inputs);
    let host = inputs.map(read);
    let g = scan_backward(&slices(&host), &read(grad_out), dims);
    let ScanDims { s, l, e, n } = dims;
    let seq = |v: Vec<f32>, w: usize| float_tensor::<B>(v, [s, l, w], &device);
    [
        seq(g.u, e),
        seq(g.delta, e),
        float_tensor::<B>(g.delta_bias, [e], &device),
        float_tensor::<B>(g.a, [e, n], &device),
        seq(g.b, n),
        seq(g.c, n),
        float_tensor::<B>(g.d, [e], &device),
        seq(g.z, e),
    ]
}

fn scan_dims<B: Backend>(inputs: &ScanTensors<B>) -> ScanDims {
    let [s, l, e] = inputs[0].shape().dims::<3>();
    let [_, n] = inputs[3].shape().dims::<2>();
    ScanDims { s, l, e, n }
}

fn slices<B: Backend>(host: &[HostFloats<B>; 8]) -> ScanSlices<'_> {
    let [u, delta, delta_bias, a, b, c, d, z] = host;
    ScanSlices {
        u,
        delta,
        delta_bias,
        a,
        b,
        c,
        d,
        z,
    }
}

pub(crate) fn causal_conv_silu<B: PointOps>(
    [x, weight, bias]: [FloatTensor<B>; 3],
) -> FloatTensor<B> {
    let read = B::READ_FLOATS;
    let device = x.device();
    let dims = conv_dims::<B>(&x, &weight);
    let [x, weight, bias] = [x, weight, bias].map(read);
    float_tensor::<B>(
        conv_forward(&x, &weight, &bias, dims),
        [dims.s, dims.l, dims.e],
        &device,
    )
}

pub(crate) fn causal_conv_silu_backward<B: PointOps>(
    [x, weight, bias, grad_out]: [FloatTensor<B>; 4],
) -> [FloatTensor<B>; 3] {
    let read = B::READ_FLOATS;
    let device = x.device();
    let dims = conv_dims::<B>(&x, &weight);
    let [x, weight, bias, grad_out] = [x, weight, bias, grad_out].map(read);
    let g = conv_backward(&x, &weight, &bias, &grad_out, dims);
    [
        float_tensor::<B>(g.x, [dims.s, dims.l, dims.e], &device),
        float_tensor::<B>(g.weight, [dims.k, dims.e], &device),
        float_tensor::<B>(g.bias, [dims.e], &device),
    ]
}

/// How a body reads a float tensor on the host: [`copied`] for any backend, [`flex_floats`] in place.
pub type ReadFloats<B> = fn(FloatTensor<B>) -> HostFloats<B>;

/// A float tensor's values on the host: read out, or the tensor itself kept with a view of its
/// memory.
pub enum HostFloats<B: Backend> {
    Read(Vec<f32>),
    InPlace(FloatTensor<B>, fn(&FloatTensor<B>) -> &[f32]),
}

impl<B: Backend> std::fmt::Debug for HostFloats<B> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = match self {
            HostFloats::Read(_) => "Read",
            HostFloats::InPlace(..) => "InPlace",
        };
        write!(f, "HostFloats::{kind}({} values)", self.len())
    }
}

impl<B: Backend> std::ops::Deref for HostFloats<B> {
    type Target = [f32];

    fn deref(&self) -> &[f32] {
        match self {
            HostFloats::Read(values) => values,
            HostFloats::InPlace(tensor, view) => view(tensor),
        }
    }
}

/// The tensor's values read to the host (without a copy where the backend can hand over a
/// tensor nothing else holds).
pub(crate) fn copied<B: Backend>(t: FloatTensor<B>) -> HostFloats<B> {
    HostFloats::Read(read_floats::<B>(t))
}

/// A Flex tensor's values in place when they are contiguous `f32`s, else read out.
#[cfg(feature = "flex")]
pub(crate) fn flex_floats(t: FloatTensor<burn::backend::Flex>) -> HostFloats<burn::backend::Flex> {
    if t.as_slice::<f32>().is_none() {
        return copied::<burn::backend::Flex>(t);
    }
    fn view(t: &FloatTensor<burn::backend::Flex>) -> &[f32] {
        t.as_slice::<f32>().expect("checked: contiguous f32")
    }
    HostFloats::InPlace(t, view)
}

pub(crate) fn batch_norm_rows<B: PointOps>(
    [x, gamma, beta]: [FloatTensor<B>; 3],
    relu: bool,
) -> [FloatTensor<B>; 2] {
    let read = B::READ_FLOATS;
    let device = x.device();
    let [rows, c] = x.shape().dims::<2>();
    let (out, stats) = norm_forward(&read(x), &read(gamma), &read(beta), c, relu);
    let stats = [stats.mean, stats.var].concat();
    [
        float_tensor::<B>(out, [rows, c], &device),
        float_tensor::<B>(stats, [2, c], &device),
    ]
}

pub(crate) fn batch_norm_rows_backward<B: PointOps>(
    [x, out, gamma, stats, grad_out]: [FloatTensor<B>; 5],
    relu: bool,
) -> [FloatTensor<B>; 3] {
    let read = B::READ_FLOATS;
    let device = x.device();
    let [rows, c] = x.shape().dims::<2>();
    let stats = read(stats);
    let stats = NormStats {
        mean: stats[..c].to_vec(),
        var: stats[c..].to_vec(),
    };
    let g = norm_backward(
        &read(x),
        &read(out),
        &read(gamma),
        &stats,
        &read(grad_out),
        c,
        relu,
    );
    [
        float_tensor::<B>(g.x, [rows, c], &device),
        float_tensor::<B>(g.gamma, [c], &device),
        float_tensor::<B>(g.beta, [c], &device),
    ]
}

pub(crate) fn leaky_relu<B: PointOps>(x: FloatTensor<B>, slope: f32) -> FloatTensor<B> {
    let read = B::READ_FLOATS;
    let (device, shape) = (x.device(), x.shape());
    float_tensor::<B>(leaky_forward(&read(x), slope), shape, &device)
}

pub(crate) fn leaky_relu_backward<B: PointOps>(
    [out, grad_out]: [FloatTensor<B>; 2],
    slope: f32,
) -> FloatTensor<B> {
    let read = B::READ_FLOATS;
    let (device, shape) = (out.device(), out.shape());
    let gx = leaky_backward(&read(out), &read(grad_out), slope);
    float_tensor::<B>(gx, shape, &device)
}

pub(crate) fn gather_rows<B: PointOps>(
    values: FloatTensor<B>,
    index: IntTensor<B>,
) -> FloatTensor<B> {
    let read = B::READ_FLOATS;
    let device = values.device();
    let [_, c] = values.shape().dims::<2>();
    let index = read_index::<B>(index);
    let out = gather_forward(&read(values), c, &index);
    float_tensor::<B>(out, [index.len(), c], &device)
}

pub(crate) fn gather_rows_backward<B: PointOps>(
    index: IntTensor<B>,
    grad_out: FloatTensor<B>,
    rows: usize,
) -> FloatTensor<B> {
    let read = B::READ_FLOATS;
    let device = grad_out.device();
    let [_, c] = grad_out.shape().dims::<2>();
    let grad = gather_backward(&read(grad_out), c, &read_index::<B>(index), rows);
    float_tensor::<B>(grad, [rows, c], &device)
}

fn read_index<B: Backend>(t: IntTensor<B>) -> Vec<usize> {
    read_sync(B::int_into_data(t))
        .expect("reading an index tensor back to the host")
        .convert::<i64>()
        .into_vec::<i64>()
        .expect("i64 data")
        .into_iter()
        .map(|i| usize::try_from(i).expect("gather: a negative row index"))
        .collect()
}

fn conv_dims<B: Backend>(x: &FloatTensor<B>, weight: &FloatTensor<B>) -> ConvDims {
    let [s, l, e] = x.shape().dims::<3>();
    let [k, _] = weight.shape().dims::<2>();
    ConvDims { s, l, e, k }
}

fn read_floats<B: Backend>(t: FloatTensor<B>) -> Vec<f32> {
    read_sync(B::float_into_data(t))
        .expect("reading a float tensor back to the host")
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32 data")
}

fn read_points<B: Backend>(t: FloatTensor<B>) -> Vec<[f32; 3]> {
    read_floats::<B>(t)
        .chunks_exact(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect()
}

fn int_tensor<B: Backend, const D: usize>(
    values: Vec<i64>,
    shape: [usize; D],
    device: &B::Device,
) -> IntTensor<B> {
    let dtype = get_or_init_device_settings::<B>(device).int_dtype;
    B::int_from_data(
        TensorData::new(values, shape).convert_dtype(DType::from(dtype)),
        device,
    )
}

fn float_tensor<B: Backend>(
    values: Vec<f32>,
    shape: impl Into<Shape>,
    device: &B::Device,
) -> FloatTensor<B> {
    let dtype = get_or_init_device_settings::<B>(device).float_dtype;
    B::float_from_data(
        TensorData::new(values, shape).convert_dtype(DType::from(dtype)),
        device,
    )
}
