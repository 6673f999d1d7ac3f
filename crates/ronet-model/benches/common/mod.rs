//! Helpers shared by the benchmarks: medians and random frame pairs shaped like a preset's input.

#![allow(dead_code)]

use std::time::Duration;

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ronet_data::preprocess::SampledFrame;
use ronet_model::{ModelConfig, PairBatch};

pub fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

/// A random frame shaped like `config`'s input (points in front of the radar, features in [-1, 1]).
pub fn frame(rng: &mut ChaCha8Rng, config: &ModelConfig) -> SampledFrame {
    let n = config.num_points;
    SampledFrame {
        positions: (0..n)
            .map(|_| {
                [
                    rng.random_range(2.0..60.0),
                    rng.random_range(-30.0..30.0),
                    rng.random_range(-2.0..2.0),
                ]
            })
            .collect(),
        features: (0..n * config.features.len())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect(),
        valid_points: n,
        indices: (0..n).collect(),
    }
}

/// `count` pairs of random frames (seeded), batched for `config`.
pub fn pairs(config: &ModelConfig, count: usize, device: &Device) -> PairBatch {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let frames: Vec<SampledFrame> = (0..count + 1).map(|_| frame(&mut rng, config)).collect();
    PairBatch::from_frames(frames.windows(2).map(|w| (&w[0], &w[1])), config, device).unwrap()
}
