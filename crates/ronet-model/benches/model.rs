//! `cargo bench -p ronet-model --bench model`: one run printing the table of docs/performance.md —
//! forward latency per frame pair (batch 1) per preset and CPU backend, a `small` training step,
//! the custom scan against the naive loop (forward + backward), and the achieved GFLOP/s of the
//! `paper` forward next to a large matmul measured in the same process. Medians of repeated runs.
//!
//! `RONET_BENCH_QUICK=1` runs fewer repetitions.

mod common;

use std::time::{Duration, Instant};

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::Distribution;
use common::{median, pairs};
use ronet_model::loss::{LossWeights, PoseTargets, TranslationNorm};
use ronet_model::ops::naive::selective_scan_naive;
use ronet_model::ops::{ScanInput, selective_scan};
use ronet_model::{ModelConfig, Summary};

#[global_allocator]
static ALLOCATOR: ronet_model::alloc::Allocator = ronet_model::alloc::Allocator;

fn time<T>(reps: usize, mut f: impl FnMut() -> T) -> Duration {
    f(); // warm-up
    median(
        (0..reps)
            .map(|_| {
                let start = Instant::now();
                std::hint::black_box(f());
                start.elapsed()
            })
            .collect(),
    )
}

/// Side of the square matmul the achieved rates are compared with.
const MATMUL_SIZE: usize = 1024;

/// GFLOP/s of one `MATMUL_SIZE`³ matmul on flex (the median of three, after a warm-up).
fn matmul_rate(x: &Tensor<2>, y: &Tensor<2>) -> f64 {
    let t = time(3, || sync(x.clone().matmul(y.clone())));
    2.0 * (MATMUL_SIZE as f64).powi(3) / t.as_secs_f64() / 1e9
}

/// `f` run `reps` times on flex, each run followed by the matmul ([`matmul_rate`]): the median
/// time, and the median over the runs of `gflop / t` as a fraction of the matmul measured
/// right after it. This machine's speed drifts within seconds, so a rate measured minutes
/// apart from the matmul moves the fraction more than any change to the code does.
fn time_against_matmul<T>(reps: usize, gflop: f64, mut f: impl FnMut() -> T) -> (Duration, f64) {
    let device = Device::flex();
    let square = || Tensor::<2>::random([MATMUL_SIZE, MATMUL_SIZE], Distribution::Default, &device);
    let (x, y) = (square(), square());
    f(); // warm-up
    let (times, fractions) = (0..reps)
        .map(|_| {
            let start = Instant::now();
            std::hint::black_box(f());
            let t = start.elapsed();
            (t, gflop / t.as_secs_f64() / matmul_rate(&x, &y))
        })
        .unzip();
    (median(times), median_f64(fractions))
}

fn median_f64(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn sync<const D: usize>(t: Tensor<D>) -> f32 {
    t.sum().into_scalar::<f32>()
}

/// Device name and device of every CPU backend measured.
type Backends = [(&'static str, Device); 2];

fn main() {
    // As the binaries run: this thread is one of rayon's workers and runs the steps.
    ronet_model::backend::setup_threads();
    let quick = std::env::var_os("RONET_BENCH_QUICK").is_some();
    let reps = move |full: usize| if quick { 3.min(full) } else { full };
    #[allow(deprecated)]
    let backends = [("flex", Device::flex()), ("ndarray", Device::ndarray())];

    println!(
        "## ronet-model benchmark ({} threads)\n",
        rayon::current_num_threads()
    );
    println!("| measurement | flex | ndarray |\n|---|---:|---:|");
    let (paper_flex, paper_paired) = forward_rows(&backends, &reps);
    let (step_flex, step_paired) = training_row(&backends, &reps);
    let ratio_flex = scan_row(&backends, &reps);
    let matmul_flex = matmul_row(&backends, &reps);
    let summary = Summary::of(&ModelConfig::paper().init(&Device::flex()));
    let secs = paper_flex.as_secs_f64();
    let achieved = summary.executed_flops() / 1e9 / secs;
    println!(
        "\n`paper` forward on flex: {:.3} s per pair; nominal {:.1} GFLOP → {:.0} GFLOP/s effective, \
         executed {:.1} GFLOP → {:.0} GFLOP/s achieved = {:.0} % of the 1024³ matmul ({:.0} GFLOP/s)",
        secs,
        summary.nominal_flops() / 1e9,
        summary.nominal_flops() / 1e9 / secs,
        summary.executed_flops() / 1e9,
        achieved,
        100.0 * achieved / matmul_flex,
        matmul_flex
    );
    println!(
        "`paper` forward against the matmul run right after each forward: median {:.0} %",
        100.0 * paper_paired
    );
    let small = Summary::of(&ModelConfig::small().init(&Device::flex()));
    let step_secs = step_flex.as_secs_f64();
    let step_gflop = step_gflop(&small);
    println!(
        "`small` training step on flex: {:.3} s per step of {TRAINING_PAIRS} pairs ({:.2} pairs/s); \
         forward + backward ≈ 3 × {:.2} GFLOP per pair executed → {:.1} GFLOP/s achieved = {:.0} % \
         of the 1024³ matmul",
        step_secs,
        TRAINING_PAIRS as f64 / step_secs,
        small.executed_flops() / 1e9,
        step_gflop / step_secs,
        100.0 * step_gflop / step_secs / matmul_flex,
    );
    println!(
        "`small` training step against the matmul run right after each step: median {:.0} %",
        100.0 * step_paired
    );
    println!(
        "targets: paper forward <= 1.0 s ({}), custom scan >= 5x the naive loop on flex ({})",
        if secs <= 1.0 { "met" } else { "NOT met" },
        if ratio_flex >= 5.0 { "met" } else { "NOT met" }
    );
}

/// Forward per pair of each preset; returns `paper`'s time on flex and its fraction of the
/// matmul run after each forward ([`time_against_matmul`]).
fn forward_rows(backends: &Backends, reps: &dyn Fn(usize) -> usize) -> (Duration, f64) {
    let mut paper_flex = (Duration::ZERO, 0.0);
    for preset in ["paper", "small", "tiny"] {
        let config = ModelConfig::preset(preset).unwrap();
        let mut cells = Vec::new();
        for (name, device) in backends {
            let model = config.init(device);
            let batch = pairs(&config, 1, device);
            let runs = match preset {
                "paper" => reps(5),
                "small" => reps(9),
                _ => reps(15),
            };
            let forward = || sync(model.forward_clips(&batch, 1).translation);
            let t = if preset == "paper" && *name == "flex" {
                let gflop = Summary::of(&model).executed_flops() / 1e9;
                let (t, fraction) = time_against_matmul(runs, gflop, forward);
                paper_flex = (t, fraction);
                t
            } else {
                time(runs, forward)
            };
            cells.push(format!("{:.1} ms", t.as_secs_f64() * 1e3));
        }
        println!(
            "| forward per pair, `{preset}`, batch 1 | {} | {} |",
            cells[0], cells[1]
        );
    }

    paper_flex
}

/// Pairs in the benchmark's training step: 4 clips of 5.
const TRAINING_PAIRS: usize = 20;

/// Executed GFLOP of one training step of `small`: forward + backward of the matrix products. The
/// backward computes two products (the input's and the weight's gradient) per forward one, so 3×
/// the forward's executed FLOPs.
fn step_gflop(small: &Summary) -> f64 {
    3.0 * small.executed_flops() * TRAINING_PAIRS as f64 / 1e9
}

/// Training step of `small`: 4 clips of 5 pairs, forward + backward + Adam; returns flex's time
/// and its fraction of the matmul run after each step ([`time_against_matmul`]).
fn training_row(backends: &Backends, reps: &dyn Fn(usize) -> usize) -> (Duration, f64) {
    let mut cells = Vec::new();
    let mut step_flex = (Duration::ZERO, 0.0);
    for (name, device) in backends {
        let device = device.clone().autodiff();
        let config = ModelConfig::small();
        let mut model = config.init(&device);
        let batch = pairs(&config, TRAINING_PAIRS, &device);
        let targets = PoseTargets::from_poses(
            &vec![ronet_data::geometry::Pose::identity(); TRAINING_PAIRS],
            &device,
        );
        let mut optim = AdamConfig::new().init();
        let gflop = step_gflop(&Summary::of(&model));
        let step = || {
            let out = model.forward_clips(&batch, 5);
            let loss = LossWeights::new(&device)
                .loss(&out, &targets, TranslationNorm::L2)
                .total;
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(1e-4, model.clone(), grads);
        };
        let t = if *name == "flex" {
            let (t, fraction) = time_against_matmul(reps(5), gflop, step);
            step_flex = (t, fraction);
            t
        } else {
            time(reps(5), step)
        };
        cells.push(format!("{:.0} ms", t.as_secs_f64() * 1e3));
    }
    println!(
        "| training step, `small`, 4 clips × 5 pairs | {} | {} |",
        cells[0], cells[1]
    );
    step_flex
}

/// Scan: custom op vs the naive per-step loop, forward + backward, CAM-like shape; returns the
/// ratio on flex.
fn scan_row(backends: &Backends, reps: &dyn Fn(usize) -> usize) -> f64 {
    let (s, l, e, n) = (64, 24, 256, 16);
    let mut cells = Vec::new();
    let mut ratio_flex = 0.0;
    for (name, device) in backends {
        let device = device.clone().autodiff();
        let rand3 = |shape: [usize; 3], lo: f64, hi: f64| {
            Tensor::<3>::random(shape, Distribution::Uniform(lo, hi), &device)
        };
        let input = ScanInput {
            u: rand3([s, l, e], -1.0, 1.0),
            delta: rand3([s, l, e], -3.0, 0.0),
            delta_bias: Tensor::zeros([e], &device),
            a: Tensor::<2>::random([e, n], Distribution::Uniform(-4.0, -0.5), &device),
            b: rand3([s, l, n], -1.0, 1.0),
            c: rand3([s, l, n], -1.0, 1.0),
            d: Tensor::ones([e], &device),
            z: rand3([s, l, e], -1.0, 1.0),
        };
        let run = |naive: bool| {
            let mut input = input.clone();
            input.u = input.u.require_grad();
            input.a = input.a.require_grad();
            let (u, a) = (input.u.clone(), input.a.clone());
            let y = if naive {
                selective_scan_naive(input)
            } else {
                selective_scan(input)
            };
            let grads = y.sum().backward();
            sync(u.grad(&grads).unwrap()) + sync(a.grad(&grads).unwrap())
        };
        let custom = time(reps(7), || run(false));
        let naive = time(reps(5), || run(true));
        let ratio = naive.as_secs_f64() / custom.as_secs_f64();
        if *name == "flex" {
            ratio_flex = ratio;
        }
        cells.push(format!(
            "{:.1} ms vs {:.1} ms (×{ratio:.1})",
            custom.as_secs_f64() * 1e3,
            naive.as_secs_f64() * 1e3
        ));
    }
    println!(
        "| scan fwd+bwd [{s}×{l}×{e}, N={n}]: custom vs naive loop | {} | {} |",
        cells[0], cells[1]
    );

    ratio_flex
}

/// Matmul rate in the same process; returns flex's GFLOP/s.
fn matmul_row(backends: &Backends, reps: &dyn Fn(usize) -> usize) -> f64 {
    let mut cells = Vec::new();
    let mut matmul_flex = 0.0;
    let size = MATMUL_SIZE;
    for (name, device) in backends {
        let x = Tensor::<2>::random([size, size], Distribution::Default, device);
        let y = Tensor::<2>::random([size, size], Distribution::Default, device);
        let t = time(reps(15), || sync(x.clone().matmul(y.clone())));
        let gflops = 2.0 * (size as f64).powi(3) / t.as_secs_f64() / 1e9;
        if *name == "flex" {
            matmul_flex = gflops;
        }
        cells.push(format!("{gflops:.0} GFLOP/s"));
    }
    println!("| matmul {size}³ | {} | {} |", cells[0], cells[1]);

    matmul_flex
}
