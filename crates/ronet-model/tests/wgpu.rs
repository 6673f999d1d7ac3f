//! The GPU path (`--features wgpu`, on any Vulkan adapter; CI uses Mesa's software one): the index
//! ops at the network's real sizes, and the tiny network's forward and one training step on wgpu
//! against flex. The op-by-op parity cases are in `ops.rs`, which runs each of them on wgpu too when
//! the feature is on.

#![cfg(feature = "wgpu")]

mod common;

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ronet_data::neighbors;
use ronet_model::checkpoint::{load, save};
use ronet_model::loss::{LossWeights, PoseTargets, TranslationNorm};
use ronet_model::ops::{Grouping, ball_query, farthest_point_sample, knn};
use ronet_model::{CaoRonet, ModelConfig, PairBatch};

use common::floats;

fn wgpu() -> Device {
    ronet_model::Backend::Wgpu
        .device()
        .expect("the wgpu tests need a Vulkan adapter (apt-get install mesa-vulkan-drivers)")
}

fn ints<const D: usize>(t: Tensor<D, Int>) -> Vec<i64> {
    t.into_data()
        .convert::<i64>()
        .try_into_vec::<i64>()
        .unwrap()
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn index_ops_at_the_real_sizes_equal_the_reference() {
    // The paper's batch: 16 frames of 320 points (plus a cloud larger than one cube's 256 units).
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let device = wgpu();
    for (batch, n, m, k) in [(16, 320, 160, 16), (2, 1000, 300, 24)] {
        let clouds: Vec<Vec<[f32; 3]>> = (0..batch)
            .map(|_| {
                (0..n)
                    .map(|_| std::array::from_fn(|_| rng.random_range(-40.0f32..40.0)))
                    .collect()
            })
            .collect();
        let flat: Vec<f32> = clouds.iter().flatten().flatten().copied().collect();
        let points = Tensor::<3>::from_data(TensorData::new(flat, [batch, n, 3]), &device);
        let fps = ints(farthest_point_sample(points.clone(), m));
        let want: Vec<i64> = clouds
            .iter()
            .flat_map(|c| neighbors::fps_cycled(c, m, 0))
            .map(|i| i as i64)
            .collect();
        assert_eq!(fps, want, "FPS [{batch}, {n}] -> {m}");
        let queries = farthest_point_sample(points.clone(), m);
        let queries = ronet_model::ops::gather_points(points.clone(), queries);
        let got_knn = ints(knn(points.clone(), queries.clone(), k));
        let got_ball = ints(ball_query(
            points.clone(),
            queries.clone(),
            4.0,
            k,
            Grouping::Nearest,
        ));
        let got_first = ints(ball_query(
            points.clone(),
            queries.clone(),
            4.0,
            k,
            Grouping::First,
        ));
        let q = floats(queries);
        let (mut want_knn, mut want_ball, mut want_first) = (Vec::new(), Vec::new(), Vec::new());
        for (b, cloud) in clouds.iter().enumerate() {
            for query in q[b * m * 3..(b + 1) * m * 3].chunks(3) {
                let query = [query[0], query[1], query[2]];
                want_knn.extend(neighbors::knn(cloud, query, k).iter().map(|p| p.0 as i64));
                want_ball.extend(
                    neighbors::ball_query(cloud, query, 4.0, k)
                        .iter()
                        .map(|p| p.0 as i64),
                );
                want_first.extend(
                    neighbors::ball_query_first(cloud, query, 4.0, k)
                        .iter()
                        .map(|p| p.0 as i64),
                );
            }
        }
        assert_eq!(got_knn, want_knn, "kNN [{batch}, {n}], k = {k}");
        assert_eq!(got_ball, want_ball, "ball query [{batch}, {n}], k = {k}");
        assert_eq!(
            got_first, want_first,
            "ball query, first in order [{batch}, {n}], k = {k}"
        );
    }
}

fn batch(config: &ModelConfig, device: &Device) -> (PairBatch, PoseTargets) {
    let (frames, targets) = common::sequence(config, 5, 1);
    let batch =
        PairBatch::from_frames(frames.windows(2).map(|w| (&w[0], &w[1])), config, device).unwrap();
    (batch, PoseTargets::from_poses(&targets, device))
}

/// The tiny network's initial weights, saved once, loaded on each device.
fn tiny_on(devices: &[&Device]) -> Vec<CaoRonet> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.bpk");
    let flex = Device::flex();
    flex.seed(5);
    save(&ModelConfig::tiny().init(&flex), &path).unwrap();
    devices.iter().map(|d| load(&path, d).unwrap()).collect()
}

fn outputs(model: &CaoRonet, device: &Device) -> Vec<f32> {
    let (input, _) = batch(model.config(), device);
    let out = model.forward_clips(&input, 5);
    let mut v = floats(out.rotation);
    v.extend(floats(out.translation));
    v
}

#[test]
fn tiny_forward_on_wgpu_equals_flex() {
    let (flex, gpu) = (Device::flex(), wgpu());
    let models = tiny_on(&[&flex, &gpu]);
    let (want, got) = (outputs(&models[0], &flex), outputs(&models[1], &gpu));
    let diff = max_abs_diff(&want, &got);
    eprintln!("tiny forward, wgpu vs flex: max |diff| {diff:.2e}");
    assert!(diff < 1e-4, "max |diff| {diff}: {got:?} vs {want:?}");
}

#[test]
fn one_training_step_on_wgpu_matches_flex() {
    let (flex, gpu) = (Device::flex().autodiff(), wgpu().autodiff());
    let models = tiny_on(&[&flex, &gpu]);
    let mut results = Vec::new();
    for (model, device) in models.into_iter().zip([&flex, &gpu]) {
        let (input, targets) = batch(model.config(), device);
        let out = model.forward_clips(&input, 5);
        let loss = LossWeights::new(device)
            .loss(&out, &targets, TranslationNorm::L2)
            .total;
        let value = loss.clone().into_scalar::<f32>();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        let model = AdamConfig::new().init().step(1e-3, model, grads);
        results.push((value, outputs(&model, device)));
    }
    let ((loss_flex, after_flex), (loss_gpu, after_gpu)) = (&results[0], &results[1]);
    let diff = max_abs_diff(after_flex, after_gpu);
    eprintln!(
        "one tiny training step: loss flex {loss_flex:.6}, wgpu {loss_gpu:.6}; outputs after the \
         step differ by at most {diff:.2e}"
    );
    assert!(
        (loss_flex - loss_gpu).abs() <= 1e-4 * loss_flex.abs().max(1.0),
        "loss {loss_gpu} on wgpu vs {loss_flex} on flex"
    );
    assert!(diff < 1e-3, "outputs after one step differ by {diff}");
}
