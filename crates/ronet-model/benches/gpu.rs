//! `cargo bench -p ronet-model --features wgpu --bench gpu`: the custom ops at the network's real
//! sizes on wgpu (the CubeCL kernels) against flex (the host references), in one process, medians of
//! repeated runs with fresh inputs; with `RONET_BENCH_NETWORK=1` also the `paper` forward and training
//! step at batch 1 and 16. On Mesa's software Vulkan only correctness matters (the "GPU" is the
//! same two cores); on a real GPU this is the table of docs/gpu.md.
//!
//! Without the `wgpu` feature it prints the flex column alone. `RONET_BENCH_QUICK=1` runs fewer
//! repetitions.

mod common;

use std::time::{Duration, Instant};

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::Distribution;
use common::{median, pairs};
use ronet_model::ModelConfig;
use ronet_model::loss::{LossWeights, PoseTargets, TranslationNorm};
use ronet_model::ops::{
    Grouping, ScanInput, ball_query, causal_conv_silu, farthest_point_sample, knn, selective_scan,
};

#[global_allocator]
static ALLOCATOR: ronet_model::alloc::Allocator = ronet_model::alloc::Allocator;

/// Median time of `f(input)` over `reps` fresh inputs (Fusion may cache a repeated graph), after one
/// warm-up that also compiles the kernels.
fn time<I, T>(reps: usize, mut make: impl FnMut() -> I, mut f: impl FnMut(I) -> T) -> Duration {
    std::hint::black_box(f(make()));
    median(
        (0..reps)
            .map(|_| {
                let input = make();
                let start = Instant::now();
                std::hint::black_box(f(input));
                start.elapsed()
            })
            .collect(),
    )
}

fn floats<const D: usize>(t: Tensor<D>) -> f32 {
    t.sum().into_scalar::<f32>()
}

fn ints<const D: usize>(t: Tensor<D, Int>) -> i64 {
    t.sum().into_scalar::<i64>()
}

fn uniform<const D: usize>(shape: [usize; D], lo: f64, hi: f64, device: &Device) -> Tensor<D> {
    Tensor::random(shape, Distribution::Uniform(lo, hi), device)
}

fn scan_input(device: &Device, (s, l, e, n): (usize, usize, usize, usize)) -> ScanInput {
    ScanInput {
        u: uniform([s, l, e], -1.0, 1.0, device),
        delta: uniform([s, l, e], -3.0, 0.0, device),
        delta_bias: Tensor::zeros([e], device),
        a: uniform([e, n], -4.0, -0.5, device),
        b: uniform([s, l, n], -1.0, 1.0, device),
        c: uniform([s, l, n], -1.0, 1.0, device),
        d: Tensor::ones([e], device),
        z: uniform([s, l, e], -1.0, 1.0, device),
    }
}

fn devices() -> Vec<(&'static str, Device)> {
    #[allow(unused_mut)]
    let mut devices = vec![("flex", Device::flex())];
    #[cfg(feature = "wgpu")]
    match ronet_model::Backend::Wgpu.device() {
        Ok(device) => devices.push(("wgpu", device)),
        Err(e) => eprintln!("wgpu column skipped: {e}"),
    }
    devices
}

type Case<'a> = (&'a str, Box<dyn Fn(&Device) -> Duration + 'a>);

fn main() {
    let quick = std::env::var_os("RONET_BENCH_QUICK").is_some();
    let reps = move |full: usize| if quick { 3.min(full) } else { full };
    let devices = devices();
    let names: Vec<&str> = devices.iter().map(|d| d.0).collect();
    print_header(&names);
    for (label, run) in &op_cases(&reps) {
        let times: Vec<Duration> = devices.iter().map(|(_, d)| run(d)).collect();
        print_row(label, &times);
    }
    if std::env::var_os("RONET_BENCH_NETWORK").is_some() {
        network_rows(&devices, &reps);
    }
}

fn print_header(names: &[&str]) {
    println!(
        "## ronet-model custom ops: {} ({} CPU threads)\n",
        names.join(" vs "),
        rayon::current_num_threads()
    );
    println!(
        "| op (real sizes) | {} |{}",
        names.join(" | "),
        if names.len() == 2 {
            " wgpu / flex |"
        } else {
            ""
        }
    );
    println!(
        "|---|{}",
        "---:|".repeat(names.len() + usize::from(names.len() == 2))
    );
}

/// Each custom op at the sizes the network runs it.
fn op_cases<'a>(reps: &'a dyn Fn(usize) -> usize) -> Vec<Case<'a>> {
    // 16 pairs = 32 frames of 320 points; the backbone's first scale: 256 queries, k = 32.
    let (frames, n, m, k) = (32, 320, 256, 32);
    let scan = (1024, 24, 512, 16);
    vec![
        (
            "FPS [32, 320] → 256",
            Box::new(move |d: &Device| {
                time(
                    reps(15),
                    || uniform([frames, n, 3], -40.0, 40.0, d),
                    |p| ints(farthest_point_sample(p, m)),
                )
            }),
        ),
        (
            "ball query [32, 320], 256 queries, r 4 m, k 32",
            Box::new(move |d: &Device| {
                time(
                    reps(15),
                    || {
                        let p = uniform([frames, n, 3], -40.0, 40.0, d);
                        (p.clone(), p.slice([0..frames, 0..m, 0..3]))
                    },
                    |(p, q)| ints(ball_query(p, q, 4.0, k, Grouping::Nearest)),
                )
            }),
        ),
        (
            "kNN [32, 320], 320 queries, k 8",
            Box::new(move |d: &Device| {
                time(
                    reps(15),
                    || uniform([frames, n, 3], -40.0, 40.0, d),
                    |p| ints(knn(p.clone(), p, 8)),
                )
            }),
        ),
        (
            "selective scan fwd [1024, 24, 512], N 16",
            Box::new(move |d: &Device| {
                time(
                    reps(7),
                    || scan_input(d, scan),
                    |x| floats(selective_scan(x)),
                )
            }),
        ),
        (
            "selective scan fwd + bwd [1024, 24, 512], N 16",
            Box::new(move |d: &Device| {
                let d = d.clone().autodiff();
                time(
                    reps(5),
                    || {
                        let mut x = scan_input(&d, scan);
                        x.u = x.u.require_grad();
                        x.delta = x.delta.require_grad();
                        x.b = x.b.require_grad();
                        x
                    },
                    |x| {
                        let u = x.u.clone();
                        let grads = selective_scan(x).sum().backward();
                        u.grad(&grads).map(floats)
                    },
                )
            }),
        ),
        (
            "causal conv + SiLU fwd [1024, 24, 512], K 4",
            Box::new(move |d: &Device| {
                time(
                    reps(7),
                    || {
                        (
                            uniform([1024, 24, 512], -1.0, 1.0, d),
                            uniform([4, 512], -0.5, 0.5, d),
                            uniform([512], -0.1, 0.1, d),
                        )
                    },
                    |(x, w, b)| floats(causal_conv_silu(x, w, b)),
                )
            }),
        ),
    ]
}

/// The `paper` network's forward and training step, batch 1 and 16 (`RONET_BENCH_NETWORK`).
fn network_rows(devices: &[(&str, Device)], reps: &dyn Fn(usize) -> usize) {
    let config = ModelConfig::paper();
    for batch in [1, 16] {
        let times: Vec<Duration> = devices
            .iter()
            .map(|(_, d)| {
                let model = config.init(d);
                let input = pairs(&config, batch, d);
                time(
                    reps(5),
                    || (),
                    |_| floats(model.forward_clips(&input, 1).translation),
                )
            })
            .collect();
        print_row(&format!("`paper` forward, batch {batch}"), &times);
        let times: Vec<Duration> = devices
            .iter()
            .map(|(_, d)| {
                let d = d.clone().autodiff();
                let mut model = config.init(&d);
                let input = pairs(&config, batch, &d);
                let targets = PoseTargets::from_poses(
                    &vec![ronet_data::geometry::Pose::identity(); batch],
                    &d,
                );
                let mut optim = AdamConfig::new().init();
                time(
                    reps(3),
                    || (),
                    |_| {
                        let out = model.forward_clips(&input, 1);
                        let loss = LossWeights::new(&targets.rotation.device())
                            .loss(&out, &targets, TranslationNorm::L2)
                            .total;
                        let value = loss.clone().into_scalar::<f32>();
                        let grads = GradientsParams::from_grads(loss.backward(), &model);
                        model = optim.step(1e-4, model.clone(), grads);
                        value
                    },
                )
            })
            .collect();
        print_row(&format!("`paper` training step, batch {batch}"), &times);
    }
}

fn print_row(label: &str, times: &[Duration]) {
    let cells: Vec<String> = times
        .iter()
        .map(|t| format!("{:.2} ms", t.as_secs_f64() * 1e3))
        .collect();
    let ratio = if times.len() == 2 {
        format!(" ×{:.2} |", times[1].as_secs_f64() / times[0].as_secs_f64())
    } else {
        String::new()
    };
    println!("| {label} | {} |{ratio}", cells.join(" | "));
}
