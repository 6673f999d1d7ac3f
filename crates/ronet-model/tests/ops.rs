//! The custom ops against the plain-Rust reference (`ronet_data::neighbors`, `ops::host`) on every
//! CPU backend (and on wgpu with `--features wgpu`), gathers backpropagating on autodiff, and the
//! scan's backward against finite differences and the autodiff of the naive loop, the fused batch
//! norm against the tensor ops it replaces.

mod common;

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ronet_data::neighbors;
use ronet_model::ops::naive::{causal_conv_silu_naive, selective_scan_naive};
use ronet_model::ops::scan::{ScanDims, ScanSlices, scan_backward, scan_forward};
use ronet_model::ops::{
    Grouping, ScanInput, ball_query, batch_norm_rows, causal_conv_silu, farthest_point_sample,
    farthest_point_sample_skipping_origin, gather_points, knn, knn_excluding_self, leaky_relu,
    selective_scan,
};

use common::{cloud, floats, ints, points_tensor};

/// The CPU backends, and wgpu's CubeCL kernels with `--features wgpu`.
fn devices() -> Vec<(&'static str, Device)> {
    #[allow(deprecated)]
    let ndarray = Device::ndarray();
    #[allow(unused_mut)]
    let mut devices = vec![("flex", Device::flex()), ("ndarray", ndarray)];
    #[cfg(feature = "wgpu")]
    devices.push((
        "wgpu",
        ronet_model::Backend::Wgpu
            .device()
            .expect("the wgpu tests need a Vulkan adapter (apt-get install mesa-vulkan-drivers)"),
    ));
    devices
}

#[test]
fn index_ops_equal_the_reference_on_random_clouds() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for (name, device) in devices() {
        for trial in 0..10 {
            let n = 20 + 13 * trial;
            // Quantised coordinates create exact distance ties, which must break to the lower index.
            let clouds: Vec<Vec<[f32; 3]>> = (0..3)
                .map(|_| {
                    cloud(&mut rng, n, 10.0)
                        .into_iter()
                        .map(|p| p.map(|v| v.round()))
                        .collect()
                })
                .collect();
            let queries: Vec<Vec<[f32; 3]>> = (0..3).map(|_| cloud(&mut rng, 17, 12.0)).collect();
            let pts = points_tensor(&clouds, &device);
            let qs = points_tensor(&queries, &device);
            let m = 16;
            let fps = ints(farthest_point_sample(pts.clone(), m));
            let knn_idx = ints(knn(pts.clone(), qs.clone(), 5));
            let self_idx = ints(knn_excluding_self(pts.clone(), 4));
            let ball = ints(ball_query(
                pts.clone(),
                qs.clone(),
                4.0,
                6,
                Grouping::Nearest,
            ));
            let first = ints(ball_query(pts.clone(), qs.clone(), 4.0, 6, Grouping::First));
            for (b, c) in clouds.iter().enumerate() {
                let expect: Vec<i64> = neighbors::fps_cycled(c, m, 0)
                    .iter()
                    .map(|&i| i as i64)
                    .collect();
                assert_eq!(
                    &fps[b * m..(b + 1) * m],
                    &expect[..],
                    "{name} fps trial {trial}"
                );
                for (j, q) in queries[b].iter().enumerate() {
                    let row = |v: &[i64], k: usize| v[(b * 17 + j) * k..][..k].to_vec();
                    let ids =
                        |r: Vec<(usize, f32)>| r.iter().map(|&(i, _)| i as i64).collect::<Vec<_>>();
                    assert_eq!(
                        row(&knn_idx, 5),
                        ids(neighbors::knn(c, *q, 5)),
                        "{name} knn"
                    );
                    assert_eq!(
                        row(&ball, 6),
                        ids(neighbors::ball_query(c, *q, 4.0, 6)),
                        "{name} ball"
                    );
                    assert_eq!(
                        row(&first, 6),
                        ids(neighbors::ball_query_first(c, *q, 4.0, 6)),
                        "{name} ball, first in order"
                    );
                }
                for (i, p) in c.iter().enumerate() {
                    let got = &self_idx[(b * n + i) * 4..][..4];
                    let want: Vec<i64> = neighbors::knn_excluding(c, *p, 4, i)
                        .iter()
                        .map(|&(j, _)| j as i64)
                        .collect();
                    assert_eq!(got, &want[..], "{name} knn excluding self");
                }
            }
        }
    }
}

#[test]
fn pointnet2_fps_never_picks_a_point_at_the_origin_after_the_first() {
    for (name, device) in devices() {
        // Point 1 (2 cm from the origin) is the farthest from point 0: plain FPS picks it second.
        let cloud = vec![
            [10.0, 0.0, 0.0],
            [0.02, 0.0, 0.0],
            [5.0, 1.0, 0.0],
            [8.0, -3.0, 0.0],
        ];
        let pts = points_tensor(std::slice::from_ref(&cloud), &device);
        assert_eq!(
            ints(farthest_point_sample(pts.clone(), 3)),
            vec![0, 1, 2],
            "{name}"
        );
        assert_eq!(
            ints(farthest_point_sample_skipping_origin(pts, 3)),
            vec![0, 2, 3],
            "{name}"
        );
        // Index 0 is always the first pick, even at the origin.
        let mut at_origin = cloud;
        at_origin[0] = [0.0, 0.0, 0.0];
        let pts = points_tensor(&[at_origin], &device);
        assert_eq!(
            ints(farthest_point_sample_skipping_origin(pts, 2))[0],
            0,
            "{name}"
        );
    }
}

#[test]
fn fps_pads_by_cycling_when_asked_for_more_points_than_exist() {
    for (name, device) in devices() {
        let pts = points_tensor(
            &[vec![[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [1.0, 0.0, 0.0]]],
            &device,
        );
        assert_eq!(
            ints(farthest_point_sample(pts, 7)),
            vec![0, 1, 2, 0, 1, 2, 0],
            "{name}"
        );
    }
}

#[test]
fn gathers_with_op_indices_backpropagate_on_autodiff() {
    for (name, device) in devices() {
        let device = device.autodiff();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let clouds = vec![cloud(&mut rng, 64, 5.0), cloud(&mut rng, 64, 5.0)];
        let pts = points_tensor(&clouds, &device).require_grad();
        let feats = Tensor::<3>::ones([2, 64, 4], &device).require_grad();
        let idx = farthest_point_sample(pts.clone(), 16);
        let picked = (gather_points(feats.clone(), idx.clone()) * 2.0).sum()
            + gather_points(pts.clone(), idx).sum();
        let grads = picked.backward();
        let g_feats = floats(feats.grad(&grads).expect("features get a gradient"));
        assert_eq!(
            g_feats.iter().sum::<f32>(),
            2.0 * 2.0 * 16.0 * 4.0,
            "{name}"
        );
        assert_eq!(
            g_feats.iter().filter(|&&g| g != 0.0).count(),
            2 * 16 * 4,
            "{name}"
        );
        // Coordinates gathered by the indices get a gradient through the gather (not the FPS).
        let g_pts = floats(
            pts.grad(&grads)
                .expect("points get a gradient through the gather"),
        );
        assert_eq!(
            g_pts.iter().filter(|&&g| g != 0.0).count(),
            2 * 16 * 3,
            "{name}"
        );
    }
}

fn tracked<const D: usize>(t: Tensor<D>) -> Tensor<D> {
    if t.device().is_autodiff() {
        t.require_grad()
    } else {
        t
    }
}

/// Inputs in `ScanSlices` order: u, delta, delta_bias, a, b, c, d, z.
#[derive(Clone)]
struct ScanCase {
    v: [Vec<f32>; 8],
    dims: ScanDims,
}

impl ScanCase {
    fn random(seed: u64, dims: ScanDims) -> ScanCase {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let ScanDims { s, l, e, n } = dims;
        let mut v = |len: usize, lo: f32, hi: f32| -> Vec<f32> {
            (0..len).map(|_| rng.random_range(lo..hi)).collect()
        };
        let (sle, sln) = (s * l * e, s * l * n);
        ScanCase {
            v: [
                v(sle, -1.0, 1.0),
                v(sle, -3.0, 1.0),
                v(e, -1.0, 0.5),
                v(e * n, -3.0, -0.2),
                v(sln, -1.0, 1.0),
                v(sln, -1.0, 1.0),
                v(e, 0.5, 1.5),
                v(sle, -2.0, 2.0),
            ],
            dims,
        }
    }

    fn slices(&self) -> ScanSlices<'_> {
        let [u, delta, delta_bias, a, b, c, d, z] = &self.v;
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

    fn shapes(&self) -> [Vec<usize>; 8] {
        let ScanDims { s, l, e, n } = self.dims;
        [
            vec![s, l, e],
            vec![s, l, e],
            vec![e],
            vec![e, n],
            vec![s, l, n],
            vec![s, l, n],
            vec![e],
            vec![s, l, e],
        ]
    }

    /// The inputs as (tracked) tensors, and the same tensors for reading gradients afterwards.
    fn input(&self, device: &Device) -> (ScanInput, ScanInput) {
        let shapes = self.shapes();
        let t3 = |i: usize| {
            let sh: [usize; 3] = shapes[i].clone().try_into().unwrap();
            tracked(Tensor::<3>::from_data(
                TensorData::new(self.v[i].clone(), sh),
                device,
            ))
        };
        let t1 = |i: usize| {
            tracked(Tensor::<1>::from_data(
                TensorData::new(self.v[i].clone(), [shapes[i][0]]),
                device,
            ))
        };
        let a = tracked(Tensor::<2>::from_data(
            TensorData::new(self.v[3].clone(), [shapes[3][0], shapes[3][1]]),
            device,
        ));
        let input = ScanInput {
            u: t3(0),
            delta: t3(1),
            delta_bias: t1(2),
            a,
            b: t3(4),
            c: t3(5),
            d: t1(6),
            z: t3(7),
        };
        (input.clone(), input)
    }

    /// `Σ w ⊙ out` with fixed weights w, in f64 from the host forward.
    fn objective(&self, w: &[f32]) -> f64 {
        let y = scan_forward(&self.slices(), self.dims);
        y.iter().zip(w).map(|(&y, &w)| y as f64 * w as f64).sum()
    }
}

#[test]
fn scan_forward_equals_the_naive_loop_on_every_backend() {
    let dims = ScanDims {
        s: 3,
        l: 9,
        e: 5,
        n: 4,
    };
    let case = ScanCase::random(1, dims);
    let reference = scan_forward(&case.slices(), dims);
    for (name, device) in devices() {
        let (input, _) = case.input(&device);
        let op = floats(selective_scan(input.clone()));
        let naive = floats(selective_scan_naive(input));
        for ((x, y), r) in op.iter().zip(&naive).zip(&reference) {
            assert!((x - r).abs() < 1e-6, "{name}: op {x} vs reference {r}");
            assert!((y - r).abs() < 1e-5, "{name}: naive {y} vs reference {r}");
        }
    }
}

#[test]
fn scan_backward_matches_finite_differences() {
    let dims = ScanDims {
        s: 2,
        l: 7,
        e: 3,
        n: 4,
    };
    let case = ScanCase::random(2, dims);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let w: Vec<f32> = (0..dims.s * dims.l * dims.e)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let g = scan_backward(&case.slices(), &w, dims);
    let analytic = [&g.u, &g.delta, &g.delta_bias, &g.a, &g.b, &g.c, &g.d, &g.z];
    let names = ["u", "delta", "delta_bias", "a", "b", "c", "d", "z"];
    for (k, grad) in analytic.into_iter().enumerate() {
        assert_eq!(grad.len(), case.v[k].len(), "{}", names[k]);
        for i in (0..grad.len()).step_by(2) {
            let h = 1e-3f32;
            let (mut plus, mut minus) = (case.clone(), case.clone());
            plus.v[k][i] += h;
            minus.v[k][i] -= h;
            let numeric = (plus.objective(&w) - minus.objective(&w)) / (2.0 * h as f64);
            let err = (numeric - grad[i] as f64).abs();
            assert!(
                err < 3e-3 * (1.0 + numeric.abs()),
                "d{}[{i}]: fd {numeric} vs {}",
                names[k],
                grad[i]
            );
        }
    }
}

#[test]
fn scan_backward_matches_the_autodiff_of_the_naive_loop() {
    let dims = ScanDims {
        s: 4,
        l: 12,
        e: 6,
        n: 5,
    };
    let case = ScanCase::random(4, dims);
    for (name, device) in devices() {
        let device = device.autodiff();
        let weights = Tensor::<3>::random(
            [dims.s, dims.l, dims.e],
            burn::tensor::Distribution::Uniform(-1.0, 1.0),
            &device,
        );
        let run = |naive: bool| {
            let (input, keep) = case.input(&device);
            let y = if naive {
                selective_scan_naive(input)
            } else {
                selective_scan(input)
            };
            let grads = (y * weights.clone()).sum().backward();
            let g3 = |t: &Tensor<3>| floats(t.grad(&grads).unwrap());
            let g1 = |t: &Tensor<1>| floats(t.grad(&grads).unwrap());
            vec![
                g3(&keep.u),
                g3(&keep.delta),
                g1(&keep.delta_bias),
                floats(keep.a.grad(&grads).unwrap()),
                g3(&keep.b),
                g3(&keep.c),
                g1(&keep.d),
                g3(&keep.z),
            ]
        };
        let (op, naive) = (run(false), run(true));
        for (k, (x, y)) in op.iter().zip(&naive).enumerate() {
            for (p, q) in x.iter().zip(y) {
                assert!(
                    (p - q).abs() < 1e-4 * (1.0 + q.abs()),
                    "{name} grad {k}: {p} vs {q}"
                );
            }
        }
    }
}

#[test]
fn causal_conv_equals_the_naive_version_forward_and_backward() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let (s, l, e, k) = (3, 10, 7, 4);
    let mut v =
        |len: usize| -> Vec<f32> { (0..len).map(|_| rng.random_range(-1.0..1.0)).collect() };
    let (x, w, b, go) = (v(s * l * e), v(k * e), v(e), v(s * l * e));
    for (name, device) in devices() {
        let device = device.autodiff();
        let run = |naive: bool| {
            let xt = Tensor::<3>::from_data(TensorData::new(x.clone(), [s, l, e]), &device)
                .require_grad();
            let wt =
                Tensor::<2>::from_data(TensorData::new(w.clone(), [k, e]), &device).require_grad();
            let bt =
                Tensor::<1>::from_data(TensorData::new(b.clone(), [e]), &device).require_grad();
            let g = Tensor::<3>::from_data(TensorData::new(go.clone(), [s, l, e]), &device);
            let out = if naive {
                causal_conv_silu_naive(xt.clone(), wt.clone(), bt.clone())
            } else {
                causal_conv_silu(xt.clone(), wt.clone(), bt.clone())
            };
            let grads = (out.clone() * g).sum().backward();
            vec![
                floats(out),
                floats(xt.grad(&grads).unwrap()),
                floats(wt.grad(&grads).unwrap()),
                floats(bt.grad(&grads).unwrap()),
            ]
        };
        let (op, naive) = (run(false), run(true));
        for (part, (x, y)) in ["out", "dx", "dweight", "dbias"]
            .iter()
            .zip(op.iter().zip(&naive))
        {
            assert_eq!(x.len(), y.len());
            for (p, q) in x.iter().zip(y) {
                assert!(
                    (p - q).abs() < 1e-5 * (1.0 + q.abs()),
                    "{name} {part}: {p} vs {q}"
                );
            }
        }
    }
}

#[test]
fn batch_norm_rows_equals_the_tensor_ops_forward_and_backward() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    // 700 rows: more than two of the kernel's row blocks; C = 6 leaves vector tails.
    let (rows, c) = (700, 6);
    let mut v = |len: usize, lo: f32, hi: f32| -> Vec<f32> {
        (0..len).map(|_| rng.random_range(lo..hi)).collect()
    };
    let (x, gamma, beta, go) = (
        v(rows * c, -1.0, 3.0),
        v(c, 0.5, 1.5),
        v(c, -0.5, 0.5),
        v(rows * c, -1.0, 1.0),
    );
    for (name, device) in devices() {
        let device = device.autodiff();
        for relu in [false, true] {
            let run = |fused: bool| {
                let xt = Tensor::<2>::from_data(TensorData::new(x.clone(), [rows, c]), &device)
                    .require_grad();
                let gt = Tensor::<1>::from_data(TensorData::new(gamma.clone(), [c]), &device)
                    .require_grad();
                let bt = Tensor::<1>::from_data(TensorData::new(beta.clone(), [c]), &device)
                    .require_grad();
                let g = Tensor::<2>::from_data(TensorData::new(go.clone(), [rows, c]), &device);
                let (out, mean, var) = if fused {
                    batch_norm_rows(xt.clone(), gt.clone(), bt.clone(), relu)
                } else {
                    let mean = xt.clone().mean_dim(0);
                    let var = (xt.clone() - mean.clone()).powi_scalar(2).mean_dim(0);
                    let scale = gt.clone().unsqueeze_dim(0) / (var.clone() + 1e-5).sqrt();
                    let y = (xt.clone() - mean.clone()) * scale + bt.clone().unsqueeze_dim(0);
                    let y = if relu {
                        burn::tensor::activation::relu(y)
                    } else {
                        y
                    };
                    (y, mean.squeeze_dim(0), var.squeeze_dim(0))
                };
                let grads = (out.clone() * g).sum().backward();
                vec![
                    floats(out),
                    floats(mean),
                    floats(var),
                    floats(xt.grad(&grads).unwrap()),
                    floats(gt.grad(&grads).unwrap()),
                    floats(bt.grad(&grads).unwrap()),
                ]
            };
            let (op, plain) = (run(true), run(false));
            for (part, (x, y)) in ["out", "mean", "var", "dx", "dgamma", "dbeta"]
                .iter()
                .zip(op.iter().zip(&plain))
            {
                assert_eq!(x.len(), y.len(), "{name} {part}");
                for (p, q) in x.iter().zip(y) {
                    assert!(
                        (p - q).abs() < 2e-5 * (1.0 + q.abs()),
                        "{name} relu {relu} {part}: {p} vs {q}"
                    );
                }
            }
        }
    }
}

#[test]
fn leaky_relu_equals_burns_forward_and_backward() {
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let (rows, c) = (300, 7);
    let mut v =
        |len: usize| -> Vec<f32> { (0..len).map(|_| rng.random_range(-2.0..2.0)).collect() };
    let (mut x, go) = (v(rows * c), v(rows * c));
    x[0] = 0.0;
    for (name, device) in devices() {
        let device = device.autodiff();
        let run = |fused: bool| {
            let xt = Tensor::<2>::from_data(TensorData::new(x.clone(), [rows, c]), &device)
                .require_grad();
            let g = Tensor::<2>::from_data(TensorData::new(go.clone(), [rows, c]), &device);
            let out = if fused {
                leaky_relu(xt.clone() * 1.0, 0.1)
            } else {
                burn::tensor::activation::leaky_relu(xt.clone() * 1.0, 0.1)
            };
            let grads = (out.clone() * g).sum().backward();
            vec![floats(out), floats(xt.grad(&grads).unwrap())]
        };
        let (op, plain) = (run(true), run(false));
        assert_eq!(op, plain, "{name}");
    }
}

#[test]
fn gather_points_equals_select_forward_and_backward() {
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    let (batch, n, m, c) = (3, 50, 400, 9);
    let values: Vec<f32> = (0..batch * n * c)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    // Many repeats, so the backward adds several rows into most sources.
    let index: Vec<i64> = (0..batch * m)
        .map(|_| rng.random_range(0..n as i64))
        .collect();
    let go: Vec<f32> = (0..batch * m * c)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    for (name, device) in devices() {
        let device = device.autodiff();
        let run = |op: bool| {
            let v = Tensor::<3>::from_data(TensorData::new(values.clone(), [batch, n, c]), &device)
                .require_grad();
            let idx =
                Tensor::<2, Int>::from_data(TensorData::new(index.clone(), [batch, m]), &device);
            let g = Tensor::<3>::from_data(TensorData::new(go.clone(), [batch, m, c]), &device);
            let out = if op {
                gather_points(v.clone() * 1.0, idx)
            } else {
                let offsets =
                    Tensor::<1, Int>::arange(0..batch as i64, &device).mul_scalar(n as i64);
                let flat = (idx + offsets.unsqueeze_dim::<2>(1)).reshape([batch * m]);
                (v.clone() * 1.0)
                    .reshape([batch * n, c])
                    .select(0, flat)
                    .reshape([batch, m, c])
            };
            let grads = (out.clone() * g).sum().backward();
            vec![floats(out), floats(v.grad(&grads).unwrap())]
        };
        let (op, select) = (run(true), run(false));
        assert_eq!(op, select, "{name}");
    }
}
