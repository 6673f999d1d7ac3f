//! Profiling driver: `small` training steps (10 single-pair clips) and `paper` forwards, for perf.

mod common;

use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use common::pairs;
use ronet_model::ModelConfig;
use ronet_model::loss::{PoseTargets, TranslationNorm};

fn main() {
    let what = std::env::args().nth(1).unwrap_or_else(|| "step".into());
    let n: usize = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    if what == "step" {
        let device = Device::flex().autodiff();
        let mut config = ModelConfig::small();
        config.norm = ronet_model::config::NormKind::Batch;
        let mut model = config.init(&device);
        let batch = pairs(&config, 10, &device);
        let targets =
            PoseTargets::from_poses(&vec![ronet_data::geometry::Pose::identity(); 10], &device);
        let mut optim = AdamConfig::new().init();
        for i in 0..n {
            let start = Instant::now();
            let out = model.forward_clips(&batch, 1);
            let loss = model.loss(&out, &targets, TranslationNorm::L2).total;
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(1e-4, model.clone(), grads);
            eprintln!("step {i}: {:.3} s", start.elapsed().as_secs_f64());
        }
    } else {
        let device = Device::flex();
        let config = ModelConfig::paper();
        let model = config.init(&device);
        let batch = pairs(&config, 1, &device);
        for i in 0..n {
            let start = Instant::now();
            let t = model
                .forward_clips(&batch, 1)
                .translation
                .sum()
                .into_scalar::<f32>();
            eprintln!("fwd {i}: {:.3} s {t}", start.elapsed().as_secs_f64());
        }
    }
}
