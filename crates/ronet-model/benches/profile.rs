//! `cargo bench --workspace --bench profile [-- step|paper N]`: N training steps of the issue-22
//! profile (`small`, 10 single-pair clips, BatchNorm: `configs/synth.toml`'s batch) and their
//! median, or N `paper` forwards. Under `perf record` it is the profile's driver
//! (docs/performance.md).

mod common;

use std::time::{Duration, Instant};

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use common::{median, pairs};
use ronet_model::ModelConfig;
use ronet_model::loss::{PoseTargets, TranslationNorm};

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let what = args.first().map_or("step", String::as_str);
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(8);
    if what == "paper" {
        let device = Device::flex();
        let config = ModelConfig::paper();
        let model = config.init(&device);
        let batch = pairs(&config, 1, &device);
        for i in 0..n {
            let start = Instant::now();
            let t = model.forward_clips(&batch, 1).translation.sum();
            let _ = t.into_scalar::<f32>();
            println!("paper forward {i}: {:.3} s", start.elapsed().as_secs_f64());
        }
        return;
    }
    let device = Device::flex().autodiff();
    let mut config = ModelConfig::small();
    config.norm = ronet_model::config::NormKind::Batch;
    let mut model = config.init(&device);
    let batch = pairs(&config, 10, &device);
    let poses = vec![ronet_data::geometry::Pose::identity(); 10];
    let targets = PoseTargets::from_poses(&poses, &device);
    let mut optim = AdamConfig::new().init();
    let mut times = Vec::new();
    for i in 0..=n {
        let start = Instant::now();
        let out = model.forward_clips(&batch, 1);
        let loss = model.loss(&out, &targets, TranslationNorm::L2).total;
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-4, model.clone(), grads);
        if i > 0 {
            times.push(start.elapsed()); // step 0 warms up
        }
    }
    let t: Duration = median(times);
    println!(
        "training step, `small`, 10 single-pair clips, {} threads: median of {n} {:.0} ms, {:.2} pairs/s",
        rayon::current_num_threads(),
        t.as_secs_f64() * 1e3,
        10.0 / t.as_secs_f64()
    );
}
