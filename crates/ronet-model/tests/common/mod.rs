//! Synthetic frame pairs for the model tests: a random static scene seen from two poses.

#![allow(dead_code)]

use burn::prelude::*;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ronet_data::geometry::{Pose, pose_from_ypr, transform_point_f32};
use ronet_data::preprocess::SampledFrame;
use ronet_model::ModelConfig;

/// `n` points uniform in the cube of half-side `scale`.
pub fn cloud(rng: &mut ChaCha8Rng, n: usize, scale: f32) -> Vec<[f32; 3]> {
    (0..n)
        .map(|_| std::array::from_fn(|_| rng.random_range(-scale..scale)))
        .collect()
}

/// Clouds of equal size as one `[B, N, 3]` tensor.
pub fn points_tensor(clouds: &[Vec<[f32; 3]>], device: &Device) -> Tensor<3> {
    let n = clouds[0].len();
    let flat: Vec<f32> = clouds.iter().flatten().flatten().copied().collect();
    Tensor::from_data(TensorData::new(flat, [clouds.len(), n, 3]), device)
}

/// An integer tensor's values, in row-major order.
pub fn ints<const D: usize>(t: Tensor<D, Int>) -> Vec<i64> {
    t.into_data()
        .convert::<i64>()
        .try_into_vec::<i64>()
        .unwrap()
}

/// A tensor's values as `f32`, in row-major order.
pub fn floats<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap()
}

pub fn frame(positions: Vec<[f32; 3]>, rng: &mut ChaCha8Rng, features: usize) -> SampledFrame {
    let n = positions.len();
    SampledFrame {
        features: (0..n * features)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect(),
        valid_points: n,
        indices: (0..n).collect(),
        positions,
    }
}

/// `frames + 1` frames of one sequence moving forward with a gentle turn, and the `frames` targets
/// `T_k = frame_k+1_from_frame_k`.
pub fn sequence(config: &ModelConfig, pairs: usize, seed: u64) -> (Vec<SampledFrame>, Vec<Pose>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = config.num_points;
    let world: Vec<[f32; 3]> = (0..n)
        .map(|_| {
            [
                rng.random_range(2.0..40.0),
                rng.random_range(-15.0..15.0),
                rng.random_range(-1.5..2.0),
            ]
        })
        .collect();
    let mut frames = Vec::new();
    let mut targets = Vec::new();
    let mut world_from_frame = Pose::identity();
    for k in 0..=pairs {
        let frame_from_world = world_from_frame.try_inverse().unwrap();
        let pts = world
            .iter()
            .map(|p| transform_point_f32(&frame_from_world, *p))
            .collect();
        frames.push(frame(pts, &mut rng, config.features.len()));
        if k < pairs {
            let step = pose_from_ypr(
                Vector3::new(rng.random_range(0.5..1.5), rng.random_range(-0.1..0.1), 0.0),
                rng.random_range(-0.05..0.05),
                0.0,
                0.0,
            );
            // frame_{k+1} = frame_k · step, so T_k = frame_{k+1}_from_frame_k = step⁻¹.
            world_from_frame *= step;
            targets.push(step.try_inverse().unwrap());
        }
    }
    (frames, targets)
}
