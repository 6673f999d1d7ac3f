//! Host bodies of [`PointOps`](super::PointOps) for any backend: read the inputs, run the plain-Rust
//! reference, write the result back with the device's default dtypes.
//!
//! The index ops call `ronet_data::neighbors` (the specification). The selective-scan kernels
//! ([`scan_forward`], [`scan_backward`]) work on row-major slices and are themselves the reference the
//! naive tensor loop is checked against.

use burn::backend::tensor::{FloatTensor, IntTensor};
use burn::backend::{Backend, TensorMetadata, get_or_init_device_settings};
use burn::tensor::{DType, TensorData, read_sync};
use rayon::prelude::*;
use ronet_data::neighbors;

pub(crate) fn farthest_point_sample<B: Backend>(points: FloatTensor<B>, m: usize) -> IntTensor<B> {
    let device = points.device();
    let [batch, n, _] = points.shape().dims::<3>();
    let xyz = read_points::<B>(points);
    let idx: Vec<i64> = xyz
        .par_chunks(n)
        .flat_map_iter(|cloud| neighbors::fps_cycled(cloud, m, 0).into_iter().map(|i| i as i64))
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
    assert!(!exclude_self || q == n, "knn excluding self needs queries == points");
    assert!(!exclude_self || n > 1, "knn excluding self needs at least two points");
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
) -> IntTensor<B> {
    let device = points.device();
    let [batch, n, _] = points.shape().dims::<3>();
    let [_, q, _] = queries.shape().dims::<3>();
    let (xyz, qs) = (read_points::<B>(points), read_points::<B>(queries));
    let idx = per_query(&xyz, &qs, n, q, |cloud, query, _| {
        neighbors::ball_query(cloud, query, radius, k)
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
            search(cloud, *query, flat % q).into_iter().map(|(i, _)| i as i64)
        })
        .collect()
}

pub(crate) fn selective_scan<B: Backend>(
    u: FloatTensor<B>,
    delta: FloatTensor<B>,
    a: FloatTensor<B>,
    b: FloatTensor<B>,
    c: FloatTensor<B>,
) -> FloatTensor<B> {
    let device = u.device();
    let dims = ScanDims::of::<B>(&u, &a);
    let inputs = ScanInputs::read::<B>(u, delta, a, b, c);
    let y = scan_forward(&inputs.as_ref(), dims);
    float_tensor::<B, _>(y, [dims.s, dims.l, dims.e], &device)
}

#[allow(clippy::type_complexity)]
pub(crate) fn selective_scan_backward<B: Backend>(
    u: FloatTensor<B>,
    delta: FloatTensor<B>,
    a: FloatTensor<B>,
    b: FloatTensor<B>,
    c: FloatTensor<B>,
    grad_y: FloatTensor<B>,
) -> (FloatTensor<B>, FloatTensor<B>, FloatTensor<B>, FloatTensor<B>, FloatTensor<B>) {
    let device = u.device();
    let dims = ScanDims::of::<B>(&u, &a);
    let inputs = ScanInputs::read::<B>(u, delta, a, b, c);
    let grad_y = read_floats::<B>(grad_y);
    let g = scan_backward(&inputs.as_ref(), &grad_y, dims);
    let (s, l, e, n) = (dims.s, dims.l, dims.e, dims.n);
    (
        float_tensor::<B, _>(g.u, [s, l, e], &device),
        float_tensor::<B, _>(g.delta, [s, l, e], &device),
        float_tensor::<B, _>(g.a, [e, n], &device),
        float_tensor::<B, _>(g.b, [s, l, n], &device),
        float_tensor::<B, _>(g.c, [s, l, n], &device),
    )
}

/// Sizes of one scan: `s` sequences of `l` steps, `e` channels, `n` states per channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanDims {
    pub s: usize,
    pub l: usize,
    pub e: usize,
    pub n: usize,
}

impl ScanDims {
    fn of<B: Backend>(u: &FloatTensor<B>, a: &FloatTensor<B>) -> Self {
        let [s, l, e] = u.shape().dims::<3>();
        let [_, n] = a.shape().dims::<2>();
        ScanDims { s, l, e, n }
    }
}

/// Row-major scan inputs: `u`, `delta` `[S, L, E]`; `a` `[E, N]`; `b`, `c` `[S, L, N]`.
#[derive(Debug, Clone, Copy)]
pub struct ScanSlices<'a> {
    pub u: &'a [f32],
    pub delta: &'a [f32],
    pub a: &'a [f32],
    pub b: &'a [f32],
    pub c: &'a [f32],
}

struct ScanInputs {
    u: Vec<f32>,
    delta: Vec<f32>,
    a: Vec<f32>,
    b: Vec<f32>,
    c: Vec<f32>,
}

impl ScanInputs {
    fn read<B: Backend>(
        u: FloatTensor<B>,
        delta: FloatTensor<B>,
        a: FloatTensor<B>,
        b: FloatTensor<B>,
        c: FloatTensor<B>,
    ) -> Self {
        ScanInputs {
            u: read_floats::<B>(u),
            delta: read_floats::<B>(delta),
            a: read_floats::<B>(a),
            b: read_floats::<B>(b),
            c: read_floats::<B>(c),
        }
    }

    fn as_ref(&self) -> ScanSlices<'_> {
        ScanSlices { u: &self.u, delta: &self.delta, a: &self.a, b: &self.b, c: &self.c }
    }
}

/// Gradients of the scan, laid out like its inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanGrads {
    pub u: Vec<f32>,
    pub delta: Vec<f32>,
    pub a: Vec<f32>,
    pub b: Vec<f32>,
    pub c: Vec<f32>,
}

/// Forward scan, `y [S, L, E]`; sequences run in parallel, each channel's `N` states stay in registers.
pub fn scan_forward(x: &ScanSlices<'_>, dims: ScanDims) -> Vec<f32> {
    let ScanDims { l, e, n, .. } = dims;
    let mut y = vec![0.0f32; dims.s * l * e];
    y.par_chunks_mut(l * e).enumerate().for_each(|(s, y)| {
        let (u, delta) = (&x.u[s * l * e..][..l * e], &x.delta[s * l * e..][..l * e]);
        let (b, c) = (&x.b[s * l * n..][..l * n], &x.c[s * l * n..][..l * n]);
        let mut h = vec![0.0f32; n];
        for ch in 0..e {
            h.fill(0.0);
            let a = &x.a[ch * n..][..n];
            for t in 0..l {
                let d = delta[t * e + ch];
                let du = d * u[t * e + ch];
                let (b_t, c_t) = (&b[t * n..][..n], &c[t * n..][..n]);
                let mut acc = 0.0f32;
                for j in 0..n {
                    h[j] = (d * a[j]).exp() * h[j] + du * b_t[j];
                    acc += h[j] * c_t[j];
                }
                y[t * e + ch] = acc;
            }
        }
    });
    y
}

/// Backward scan: recomputes each channel's states, then runs the adjoint recurrence
/// `g_t = y'_t C_t + exp(Δ_{t+1} A) ⊙ g_{t+1}` in reverse (Mamba's `selective_scan_bwd`).
pub fn scan_backward(x: &ScanSlices<'_>, grad_y: &[f32], dims: ScanDims) -> ScanGrads {
    let ScanDims { s, l, e, n } = dims;
    let mut g = ScanGrads {
        u: vec![0.0; s * l * e],
        delta: vec![0.0; s * l * e],
        a: vec![0.0; e * n],
        b: vec![0.0; s * l * n],
        c: vec![0.0; s * l * n],
    };
    let per_seq = g
        .u
        .par_chunks_mut(l * e)
        .zip(g.delta.par_chunks_mut(l * e))
        .zip(g.b.par_chunks_mut(l * n).zip(g.c.par_chunks_mut(l * n)))
        .enumerate();
    g.a = per_seq
        .fold(
            || vec![0.0f32; e * n],
            |mut ga, (seq, ((gu, gd), (gb, gc)))| {
                let out = SeqGrads { u: gu, delta: gd, a: &mut ga, b: gb, c: gc };
                backward_one(x, &grad_y[seq * l * e..][..l * e], dims, seq, out);
                ga
            },
        )
        .reduce(
            || vec![0.0f32; e * n],
            |mut acc, part| {
                acc.iter_mut().zip(part).for_each(|(a, p)| *a += p);
                acc
            },
        );
    g
}

struct SeqGrads<'a> {
    u: &'a mut [f32],
    delta: &'a mut [f32],
    a: &'a mut [f32],
    b: &'a mut [f32],
    c: &'a mut [f32],
}

fn backward_one(x: &ScanSlices<'_>, gy: &[f32], dims: ScanDims, seq: usize, g: SeqGrads<'_>) {
    let ScanDims { l, e, n, .. } = dims;
    let (u, delta) = (&x.u[seq * l * e..][..l * e], &x.delta[seq * l * e..][..l * e]);
    let (b, c) = (&x.b[seq * l * n..][..l * n], &x.c[seq * l * n..][..l * n]);
    // States h_t and decays exp(Δ_t A) of one channel for every step.
    let (mut hs, mut decay) = (vec![0.0f32; l * n], vec![0.0f32; l * n]);
    let mut carry = vec![0.0f32; n];
    for ch in 0..e {
        let a = &x.a[ch * n..][..n];
        for t in 0..l {
            let d = delta[t * e + ch];
            let du = d * u[t * e + ch];
            for j in 0..n {
                let dec = (d * a[j]).exp();
                let prev = if t == 0 { 0.0 } else { hs[(t - 1) * n + j] };
                decay[t * n + j] = dec;
                hs[t * n + j] = dec * prev + du * b[t * n + j];
            }
        }
        carry.fill(0.0);
        for t in (0..l).rev() {
            let (d, ut, gyt) = (delta[t * e + ch], u[t * e + ch], gy[t * e + ch]);
            let (mut gd, mut gu) = (0.0f32, 0.0f32);
            for j in 0..n {
                let gh = gyt * c[t * n + j] + carry[j];
                g.c[t * n + j] += gyt * hs[t * n + j];
                let prev = if t == 0 { 0.0 } else { hs[(t - 1) * n + j] };
                let dec = decay[t * n + j];
                let g_decay = gh * prev * dec; // ∂/∂(Δ A) of exp(Δ A) h_{t-1}
                gd += g_decay * a[j] + gh * b[t * n + j] * ut;
                g.a[ch * n + j] += g_decay * d;
                g.b[t * n + j] += gh * d * ut;
                gu += gh * d * b[t * n + j];
                carry[j] = dec * gh;
            }
            g.delta[t * e + ch] = gd;
            g.u[t * e + ch] = gu;
        }
    }
}

fn read_floats<B: Backend>(t: FloatTensor<B>) -> Vec<f32> {
    read_sync(B::float_into_data(t))
        .expect("reading a float tensor back to the host")
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32 data")
}

fn read_points<B: Backend>(t: FloatTensor<B>) -> Vec<[f32; 3]> {
    read_floats::<B>(t).chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect()
}

fn int_tensor<B: Backend, const D: usize>(
    values: Vec<i64>,
    shape: [usize; D],
    device: &B::Device,
) -> IntTensor<B> {
    let dtype = get_or_init_device_settings::<B>(device).int_dtype;
    B::int_from_data(TensorData::new(values, shape).convert_dtype(DType::from(dtype)), device)
}

fn float_tensor<B: Backend, const D: usize>(
    values: Vec<f32>,
    shape: [usize; D],
    device: &B::Device,
) -> FloatTensor<B> {
    let dtype = get_or_init_device_settings::<B>(device).float_dtype;
    B::float_from_data(TensorData::new(values, shape).convert_dtype(DType::from(dtype)), device)
}
