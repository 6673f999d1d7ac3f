//! `cargo bench --workspace --bench profile [-- step|paper|repro|allocators N | against EXE N]`: N
//! training steps of the profile in docs/performance.md (`small`, 10 single-pair clips, BatchNorm:
//! `configs/synth.toml`'s batch) and their median, or N `paper` forwards; `repro` hashes each
//! step's gradients and parameters; `allocators` runs `step N` as child processes on the system
//! allocator and on ronet's ([`ronet_model::alloc`]), `against`
//! runs another build of this bench (`EXE`, e.g. from an older commit) and this one, alternating,
//! seven rounds, with the median of the paired ratios. Under `perf record` it is the profile's driver
//! (docs/performance.md).

mod common;

use std::process::Command;
use std::time::{Duration, Instant};

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use common::{median, pairs};
use ronet_model::loss::{LossWeights, PoseTargets, TranslationNorm};
use ronet_model::{CaoRonet, ModelConfig, PairBatch};

#[global_allocator]
static ALLOCATOR: ronet_model::alloc::Allocator = ronet_model::alloc::Allocator;

fn main() {
    // As the binaries run: this thread is one of rayon's workers and runs the steps.
    ronet_model::backend::setup_threads();
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let what = args.first().map_or("step", String::as_str);
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(8);
    if what == "allocators" {
        compare_allocators(n);
        return;
    }
    if what == "against" {
        let baseline = args.get(1).expect("profile against BASELINE_EXE [N]");
        let n = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(8);
        compare_against(baseline, n);
        return;
    }
    if what == "repro" {
        repro(n);
        return;
    }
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
    let (mut model, batch, targets) = small_step();
    let mut optim = AdamConfig::new().init();
    let mut times = Vec::new();
    for i in 0..=n {
        let start = Instant::now();
        let out = model.forward_clips(&batch, 1);
        let loss = LossWeights::new(&targets.rotation.device())
            .loss(&out, &targets, TranslationNorm::L2)
            .total;
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-4, model.clone(), grads);
        if i > 0 {
            times.push(start.elapsed()); // step 0 warms up
        }
    }
    let t: Duration = median(times);
    println!(
        "training step, `small`, 10 single-pair clips, {} threads, {} allocator: median of {n} {:.0} ms, {:.2} pairs/s",
        rayon::current_num_threads(),
        ronet_model::alloc::name(),
        t.as_secs_f64() * 1e3,
        10.0 / t.as_secs_f64()
    );
}

/// The profile's step: the `small` model with BatchNorm (seeded weights), 10 single-pair clips and
/// their targets, on Flex with autodiff.
fn small_step() -> (CaoRonet, PairBatch, PoseTargets) {
    let device = Device::flex().autodiff();
    let mut config = ModelConfig::small();
    config.norm = ronet_model::config::NormKind::Batch;
    device.seed(1);
    let model = config.init(&device);
    let batch = pairs(&config, 10, &device);
    let poses = vec![ronet_data::geometry::Pose::identity(); 10];
    let targets = PoseTargets::from_poses(&poses, &device);
    (model, batch, targets)
}

/// `step n` in child processes, system allocator and ronet's alternating, in [`ROUNDS`] rounds.
fn compare_allocators(n: usize) {
    let exe = std::env::current_exe().expect("the bench binary's path");
    let env = ronet_model::alloc::ENV.to_str().expect("an ASCII name");
    let mut system = Command::new(&exe);
    system.env(env, "system");
    let mut ronet = Command::new(&exe);
    ronet.env_remove(env);
    alternate(
        ["system allocator", "ronet's allocator"],
        [system, ronet],
        n,
    );
}

/// `step n` of another build of this bench (`baseline`, e.g. built from an older commit) and of
/// this one, alternating, in [`ROUNDS`] rounds: a before/after measurement in one sitting.
fn compare_against(baseline: &str, n: usize) {
    let exe = std::env::current_exe().expect("the bench binary's path");
    alternate(
        ["baseline", "this build"],
        [Command::new(baseline), Command::new(exe)],
        n,
    );
}

/// Rounds of [`alternate`]: the machine's speed drifts over minutes (a VM on a shared host), so
/// many short paired rounds say more than a few long ones.
const ROUNDS: usize = 7;

/// Runs each command with `step n`, alternating, [`ROUNDS`] rounds; prints every run, the medians
/// of the runs' step medians, and the median over rounds of the first's step time over the
/// second's (each round's two runs sit side by side, so a drift of the machine's speed cancels).
fn alternate(labels: [&str; 2], mut commands: [Command; 2], n: usize) {
    for command in &mut commands {
        command.args(["step", &n.to_string()]);
    }
    let mut ms: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    for round in 0..ROUNDS {
        for (which, command) in commands.iter_mut().enumerate() {
            let out = command
                .output()
                .unwrap_or_else(|e| panic!("running {command:?}: {e}"));
            let text = String::from_utf8_lossy(&out.stdout);
            let line = text
                .lines()
                .find(|l| l.starts_with("training step"))
                .unwrap_or_else(|| {
                    panic!(
                        "no step line from {command:?}: {text}{}",
                        String::from_utf8_lossy(&out.stderr)
                    )
                });
            println!("round {round}, {}: {line}", labels[which]);
            let step_ms = line
                .split("median of ")
                .nth(1)
                .and_then(|rest| rest.split_whitespace().nth(1))
                .and_then(|v| v.parse().ok())
                .expect("a median in ms");
            ms[which].push(step_ms);
        }
    }
    let middle = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let ratios = ms[0].iter().zip(&ms[1]).map(|(a, b)| a / b).collect();
    let [first, second] = ms.map(middle);
    println!(
        "median step: {} {first:.0} ms, {} {second:.0} ms; median of the {ROUNDS} paired ratios: {:.2}x the pairs/s",
        labels[0],
        labels[1],
        middle(ratios)
    );
}

/// `repro N`: N training steps of the profile's `small` model from a seeded start; prints a hash of
/// the gradients and of the parameters (BatchNorm running statistics included) after each step, to
/// compare runs, e.g. one alone and one on a loaded machine.
fn repro(n: usize) {
    struct Hash<'a> {
        grads: Option<&'a GradientsParams>,
        hash: u64,
    }
    impl burn::module::ModuleVisitor for Hash<'_> {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            let tensor = match self.grads {
                Some(grads) => grads.get::<D>(param.id),
                None => Some(param.val()),
            };
            if let Some(t) = tensor {
                let data = t.into_data();
                for v in data.as_slice::<f32>().expect("f32 tensors") {
                    self.hash = (self.hash ^ v.to_bits() as u64).wrapping_mul(0x100000001b3);
                }
            }
        }
    }
    let hash = |model: &CaoRonet, grads: Option<&GradientsParams>| {
        let mut h = Hash {
            grads,
            hash: 0xcbf29ce484222325,
        };
        model.visit(&mut h);
        h.hash
    };
    let (mut model, batch, targets) = small_step();
    let mut optim = AdamConfig::new().init();
    for i in 0..n {
        let out = model.forward_clips(&batch, 1);
        let loss = LossWeights::new(&targets.rotation.device())
            .loss(&out, &targets, TranslationNorm::L2)
            .total;
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        let g = hash(&model, Some(&grads));
        model = optim.step(1e-3, model.clone(), grads);
        println!(
            "step {i}: gradients {g:016x}, parameters {:016x}",
            hash(&model, None)
        );
    }
}
