//! The custom ops against the plain-Rust reference (`ronet_data::neighbors`, `ops::host`) on every
//! CPU backend, gathers backpropagating on autodiff, and the scan's backward against finite
//! differences and the autodiff of the naive loop.

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ronet_data::neighbors;
use ronet_model::ops::host::{ScanDims, ScanSlices, scan_backward, scan_forward};
use ronet_model::ops::naive::selective_scan_naive;
use ronet_model::ops::{
    ball_query, farthest_point_sample, gather_points, knn, knn_excluding_self, selective_scan,
};

fn devices() -> Vec<(&'static str, Device)> {
    #[allow(deprecated)]
    let ndarray = Device::ndarray();
    vec![("flex", Device::flex()), ("ndarray", ndarray)]
}

fn cloud(rng: &mut ChaCha8Rng, n: usize, scale: f32) -> Vec<[f32; 3]> {
    (0..n)
        .map(|_| std::array::from_fn(|_| rng.random_range(-scale..scale)))
        .collect()
}

fn points_tensor(clouds: &[Vec<[f32; 3]>], device: &Device) -> Tensor<3> {
    let n = clouds[0].len();
    let flat: Vec<f32> = clouds.iter().flatten().flatten().copied().collect();
    Tensor::from_data(TensorData::new(flat, [clouds.len(), n, 3]), device)
}

fn ints<const D: usize>(t: Tensor<D, Int>) -> Vec<i64> {
    t.into_data().convert::<i64>().try_into_vec::<i64>().unwrap()
}

fn floats<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().unwrap()
}

#[test]
fn index_ops_equal_the_reference_on_random_clouds() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for (name, device) in devices() {
        for trial in 0..10 {
            let n = 20 + 13 * trial;
            // Quantised coordinates create exact distance ties, which must break to the lower index.
            let clouds: Vec<Vec<[f32; 3]>> = (0..3)
                .map(|_| cloud(&mut rng, n, 10.0).into_iter().map(|p| p.map(|v| v.round())).collect())
                .collect();
            let queries: Vec<Vec<[f32; 3]>> = (0..3).map(|_| cloud(&mut rng, 17, 12.0)).collect();
            let pts = points_tensor(&clouds, &device);
            let qs = points_tensor(&queries, &device);
            let m = 16;
            let fps = ints(farthest_point_sample(pts.clone(), m));
            let knn_idx = ints(knn(pts.clone(), qs.clone(), 5));
            let self_idx = ints(knn_excluding_self(pts.clone(), 4));
            let ball = ints(ball_query(pts.clone(), qs.clone(), 4.0, 6));
            for (b, c) in clouds.iter().enumerate() {
                let expect: Vec<i64> =
                    neighbors::fps_cycled(c, m, 0).iter().map(|&i| i as i64).collect();
                assert_eq!(&fps[b * m..(b + 1) * m], &expect[..], "{name} fps trial {trial}");
                for (j, q) in queries[b].iter().enumerate() {
                    let row = |v: &[i64], k: usize| v[(b * 17 + j) * k..][..k].to_vec();
                    let ids = |r: Vec<(usize, f32)>| r.iter().map(|&(i, _)| i as i64).collect::<Vec<_>>();
                    assert_eq!(row(&knn_idx, 5), ids(neighbors::knn(c, *q, 5)), "{name} knn");
                    assert_eq!(row(&ball, 6), ids(neighbors::ball_query(c, *q, 4.0, 6)), "{name} ball");
                }
                for (i, p) in c.iter().enumerate() {
                    let got = &self_idx[(b * n + i) * 4..][..4];
                    let want: Vec<i64> =
                        neighbors::knn_excluding(c, *p, 4, i).iter().map(|&(j, _)| j as i64).collect();
                    assert_eq!(got, &want[..], "{name} knn excluding self");
                }
            }
        }
    }
}

#[test]
fn fps_pads_by_cycling_when_asked_for_more_points_than_exist() {
    for (name, device) in devices() {
        let pts = points_tensor(&[vec![[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [1.0, 0.0, 0.0]]], &device);
        assert_eq!(ints(farthest_point_sample(pts, 7)), vec![0, 1, 2, 0, 1, 2, 0], "{name}");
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
        assert_eq!(g_feats.iter().sum::<f32>(), 2.0 * 2.0 * 16.0 * 4.0, "{name}");
        assert_eq!(g_feats.iter().filter(|&&g| g != 0.0).count(), 2 * 16 * 4, "{name}");
        // Coordinates gathered by the indices get a gradient through the gather (not the FPS).
        let g_pts = floats(pts.grad(&grads).expect("points get a gradient through the gather"));
        assert_eq!(g_pts.iter().filter(|&&g| g != 0.0).count(), 2 * 16 * 3, "{name}");
    }
}

fn tracked<const D: usize>(t: Tensor<D>) -> Tensor<D> {
    if t.device().is_autodiff() { t.require_grad() } else { t }
}

struct ScanCase {
    u: Vec<f32>,
    delta: Vec<f32>,
    a: Vec<f32>,
    b: Vec<f32>,
    c: Vec<f32>,
    dims: ScanDims,
}

impl ScanCase {
    fn random(seed: u64, dims: ScanDims) -> ScanCase {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let ScanDims { s, l, e, n } = dims;
        let mut v = |len: usize, lo: f32, hi: f32| -> Vec<f32> {
            (0..len).map(|_| rng.random_range(lo..hi)).collect()
        };
        ScanCase {
            u: v(s * l * e, -1.0, 1.0),
            delta: v(s * l * e, 0.05, 0.8),
            a: v(e * n, -3.0, -0.2),
            b: v(s * l * n, -1.0, 1.0),
            c: v(s * l * n, -1.0, 1.0),
            dims,
        }
    }

    fn slices(&self) -> ScanSlices<'_> {
        ScanSlices { u: &self.u, delta: &self.delta, a: &self.a, b: &self.b, c: &self.c }
    }

    fn tensors(&self, device: &Device) -> [Tensor<3>; 4] {
        let ScanDims { s, l, e, n } = self.dims;
        let t = |v: &Vec<f32>, shape: [usize; 3]| {
            tracked(Tensor::<3>::from_data(TensorData::new(v.clone(), shape), device))
        };
        [t(&self.u, [s, l, e]), t(&self.delta, [s, l, e]), t(&self.b, [s, l, n]), t(&self.c, [s, l, n])]
    }

    fn a_tensor(&self, device: &Device) -> Tensor<2> {
        let ScanDims { e, n, .. } = self.dims;
        tracked(Tensor::<2>::from_data(TensorData::new(self.a.clone(), [e, n]), device))
    }

    /// `Σ w ⊙ y` with fixed weights w, in f64 from the host forward.
    fn objective(&self, w: &[f32]) -> f64 {
        let y = scan_forward(&self.slices(), self.dims);
        y.iter().zip(w).map(|(&y, &w)| y as f64 * w as f64).sum()
    }
}

#[test]
fn scan_forward_equals_the_naive_loop_on_every_backend() {
    let dims = ScanDims { s: 3, l: 9, e: 5, n: 4 };
    let case = ScanCase::random(1, dims);
    let reference = scan_forward(&case.slices(), dims);
    for (name, device) in devices() {
        let [u, d, b, c] = case.tensors(&device);
        let a = case.a_tensor(&device);
        let op = floats(selective_scan(u.clone(), d.clone(), a.clone(), b.clone(), c.clone()));
        let naive = floats(selective_scan_naive(u, d, a, b, c));
        for ((x, y), r) in op.iter().zip(&naive).zip(&reference) {
            assert!((x - r).abs() < 1e-6, "{name}: op {x} vs reference {r}");
            assert!((y - r).abs() < 1e-5, "{name}: naive {y} vs reference {r}");
        }
    }
}

#[test]
fn scan_backward_matches_finite_differences() {
    let dims = ScanDims { s: 2, l: 7, e: 3, n: 4 };
    let case = ScanCase::random(2, dims);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let w: Vec<f32> = (0..dims.s * dims.l * dims.e).map(|_| rng.random_range(-1.0..1.0)).collect();
    let g = scan_backward(&case.slices(), &w, dims);
    let check = |grad: &[f32], field: fn(&mut ScanCase) -> &mut Vec<f32>, what: &str| {
        for i in (0..grad.len()).step_by(3) {
            let h = 1e-3f32;
            let (mut plus, mut minus) = (clone(&case), clone(&case));
            field(&mut plus)[i] += h;
            field(&mut minus)[i] -= h;
            let numeric = (plus.objective(&w) - minus.objective(&w)) / (2.0 * h as f64);
            let err = (numeric - grad[i] as f64).abs();
            assert!(err < 2e-3 * (1.0 + numeric.abs()), "{what}[{i}]: fd {numeric} vs {}", grad[i]);
        }
    };
    check(&g.u, |c| &mut c.u, "du");
    check(&g.delta, |c| &mut c.delta, "ddelta");
    check(&g.a, |c| &mut c.a, "da");
    check(&g.b, |c| &mut c.b, "db");
    check(&g.c, |c| &mut c.c, "dc");
}

fn clone(c: &ScanCase) -> ScanCase {
    ScanCase {
        u: c.u.clone(),
        delta: c.delta.clone(),
        a: c.a.clone(),
        b: c.b.clone(),
        c: c.c.clone(),
        dims: c.dims,
    }
}

#[test]
fn scan_backward_matches_the_autodiff_of_the_naive_loop() {
    let dims = ScanDims { s: 4, l: 12, e: 6, n: 5 };
    let case = ScanCase::random(4, dims);
    for (name, device) in devices() {
        let device = device.autodiff();
        let weights = Tensor::<3>::random(
            [dims.s, dims.l, dims.e],
            burn::tensor::Distribution::Uniform(-1.0, 1.0),
            &device,
        );
        let grads_of = |naive: bool| {
            let [u, d, b, c] = case.tensors(&device);
            let a = case.a_tensor(&device);
            let y = if naive {
                selective_scan_naive(u.clone(), d.clone(), a.clone(), b.clone(), c.clone())
            } else {
                selective_scan(u.clone(), d.clone(), a.clone(), b.clone(), c.clone())
            };
            let grads = (y * weights.clone()).sum().backward();
            let g3 = |t: &Tensor<3>| floats(t.grad(&grads).unwrap());
            (g3(&u), g3(&d), floats(a.grad(&grads).unwrap()), g3(&b), g3(&c))
        };
        let (op, naive) = (grads_of(false), grads_of(true));
        let pairs = [(&op.0, &naive.0), (&op.1, &naive.1), (&op.2, &naive.2), (&op.3, &naive.3), (&op.4, &naive.4)];
        for (k, (x, y)) in pairs.into_iter().enumerate() {
            for (p, q) in x.iter().zip(y.iter()) {
                assert!((p - q).abs() < 1e-4 * (1.0 + q.abs()), "{name} grad {k}: {p} vs {q}");
            }
        }
    }
}
