//! Can the network fit the turns it is shown, and does inference see what training saw?
//!
//! ```text
//! cargo build --release --workspace --examples
//! ./target/release/examples/overfit configs/synth.toml [PAIRS] [STEPS] [--set KEY=VALUE ...]
//! ```
//!
//! The `PAIRS` (default 100) training pairs with the largest |yaw| (no augmentation) train a fresh
//! model of the config (its norm, input scaling, rotation residual, optimizer and seed) for `STEPS`
//! (default 150) steps of `training.batch_clips` pairs at the config's constant `lr`, the pairs
//! reshuffled every pass. Every 25 steps the same pairs are scored twice: in **training mode**
//! (a BatchNorm normalizes with the statistics of each batch; batches of the same size, one fixed
//! shuffle of the pairs) and in **inference mode** (running statistics, as `ronet-eval` runs it). Printed per mode: the yaw line (predicted on true, with an
//! intercept) and RMS yaw error beside the true yaw RMS, and the RMS translation error beside the
//! true translation RMS. A model that fits in training mode and not in inference mode has a norm
//! problem, not a capacity problem; one that fits neither cannot learn the turns at all.

use std::path::Path;

use anyhow::bail;
use burn::module::Module;
use burn::optim::GradientsParams;
use burn::prelude::Device;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use ronet_data::geometry::Pose;
use ronet_data::{Dataset, PairSample, load_sequences};
use ronet_model::loss::PoseTargets;
use ronet_model::pose::output_poses;
use ronet_model::training::Trainee;
use ronet_model::{Backend, CaoRonet, ModelConfig, PairBatch};
use ronet_train::TrainConfig;
use ronet_train::setup::feature_scaling;

#[path = "common/yaw.rs"]
mod yaw;
use yaw::{line_fit, yaw_deg};

fn main() {
    if let Err(e) = run() {
        eprintln!("overfit: {e:#}");
        std::process::exit(1);
    }
}

/// Predicted poses of `pairs`, batch by batch.
fn predict(
    model: &CaoRonet,
    config: &ModelConfig,
    batches: &[Vec<&PairSample>],
    device: &Device,
) -> anyhow::Result<Vec<Pose>> {
    let mut poses = Vec::new();
    for pairs in batches {
        let batch = PairBatch::from_samples(pairs.iter().copied(), config, device)?;
        let output = model.forward_clips(&batch, 1);
        poses.extend(output_poses(&output));
        if device.is_autodiff() {
            // The autodiff graph of a forward is only released by a backward pass.
            let _ = (output.translation.sum() + output.rotation.sum()).backward();
        }
    }
    Ok(poses)
}

/// One line of scores: the yaw fit with an intercept, the RMS yaw and translation errors.
fn score(mode: &str, predicted: &[Pose], truth: &[Pose]) -> String {
    let n = truth.len() as f64;
    let (t_yaw, p_yaw): (Vec<f64>, Vec<f64>) = truth
        .iter()
        .zip(predicted)
        .map(|(t, p)| (yaw_deg(t), yaw_deg(p)))
        .unzip();
    let (slope, intercept) = line_fit(&t_yaw, &p_yaw);
    let rms = |v: &mut dyn Iterator<Item = f64>| (v.map(|e| e * e).sum::<f64>() / n).sqrt();
    let yaw_err = rms(&mut t_yaw.iter().zip(&p_yaw).map(|(t, p)| p - t));
    let t_err = rms(&mut truth
        .iter()
        .zip(predicted)
        .map(|(t, p)| (p.fixed_view::<3, 1>(0, 3) - t.fixed_view::<3, 1>(0, 3)).norm()));
    format!(
        "{mode}: yaw = {slope:.3} × true {intercept:+.3} deg, RMS yaw error {yaw_err:.3} deg; \
         RMS translation error {t_err:.3} m"
    )
}

fn run() -> anyhow::Result<()> {
    let usage = "usage: overfit CONFIG.toml [PAIRS] [STEPS] [--set KEY=VALUE ...]";
    let (mut args, mut overrides) = (Vec::new(), Vec::new());
    let mut raw = std::env::args().skip(1);
    while let Some(arg) = raw.next() {
        if arg == "--set" {
            overrides.push(raw.next().ok_or_else(|| anyhow::anyhow!("{usage}"))?);
        } else {
            args.push(arg);
        }
    }
    let Some(config_path) = args.first().filter(|_| args.len() <= 3) else {
        bail!("{usage}");
    };
    let number = |i: usize, default: usize| -> anyhow::Result<usize> {
        match args.get(i) {
            Some(v) => v
                .parse()
                .map_err(|_| anyhow::anyhow!("{v:?} is not a whole number")),
            None => Ok(default),
        }
    };
    let (wanted, steps) = (number(1, 100)?, number(2, 150)?);
    let config_path = Path::new(config_path);
    let config = TrainConfig::read_with(config_path, &overrides)?;
    let mut model_config = config.model_config(config_path)?;
    let set = load_sequences(&config.data.root)?;
    let train = Dataset::new(
        config.data.training(&set)?,
        model_config.preprocess(&config.crop),
    )?;
    if config.training.normalize_features {
        model_config.feature_scaling = Some(feature_scaling(&train, &config)?);
    }

    // The pairs with the largest |yaw|.
    let mut candidates: Vec<(usize, usize, f64)> = train
        .sequences
        .iter()
        .enumerate()
        .flat_map(|(s, seq)| {
            (0..seq.len().saturating_sub(1)).map(move |k| (s, k, yaw_deg(&seq.target(k)).abs()))
        })
        .collect();
    candidates.sort_by(|a, b| b.2.total_cmp(&a.2));
    candidates.truncate(wanted);
    let pairs = candidates
        .iter()
        .map(|&(s, k, _)| train.pair(s, k))
        .collect::<Result<Vec<_>, _>>()?;
    let truth: Vec<Pose> = pairs.iter().map(|p| p.target_from_source).collect();
    let true_yaw_rms =
        (truth.iter().map(|t| yaw_deg(t).powi(2)).sum::<f64>() / truth.len().max(1) as f64).sqrt();
    let true_t_rms = (truth
        .iter()
        .map(|t| t.fixed_view::<3, 1>(0, 3).norm_squared())
        .sum::<f64>()
        / truth.len().max(1) as f64)
        .sqrt();
    let batch_size = config.training.batch_clips * config.training.clip_len;
    println!(
        "{} pairs with |yaw| {:.2}..{:.2} deg (true yaw RMS {true_yaw_rms:.3} deg, translation \
         RMS {true_t_rms:.3} m), batches of {batch_size}, lr {:.1e}, norm {:?}, {steps} steps",
        pairs.len(),
        candidates.last().map_or(0.0, |c| c.2),
        candidates.first().map_or(0.0, |c| c.2),
        config.optimizer.lr,
        model_config.norm,
    );

    let device = Backend::Flex.device()?;
    let training_device = device.clone().autodiff();
    training_device.seed(config.seed);
    let mut trainee = Trainee::new(model_config.init(&training_device), &training_device);
    let mut optim = config.optimizer();
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut order: Vec<usize> = (0..pairs.len()).collect();
    let mut batches: Vec<Vec<&PairSample>> = Vec::new();
    let mut scoring_order = order.clone();
    scoring_order.shuffle(&mut ChaCha8Rng::seed_from_u64(config.seed ^ 0x5c0e));
    let fixed: Vec<Vec<&PairSample>> = scoring_order
        .chunks(batch_size)
        .map(|c| c.iter().map(|&i| &pairs[i]).collect())
        .collect();
    let fixed_truth: Vec<Pose> = fixed
        .iter()
        .flatten()
        .map(|p| p.target_from_source)
        .collect();
    for step in 1..=steps {
        if batches.is_empty() {
            order.shuffle(&mut rng);
            batches = order
                .chunks(batch_size)
                .rev()
                .map(|c| c.iter().map(|&i| &pairs[i]).collect())
                .collect();
        }
        let chosen = batches.pop().expect("a batch");
        let batch =
            PairBatch::from_samples(chosen.iter().copied(), &model_config, &training_device)?;
        let poses: Vec<Pose> = chosen.iter().map(|p| p.target_from_source).collect();
        let targets = PoseTargets::from_poses(&poses, &training_device);
        let output = trainee.network.forward_clips(&batch, 1);
        let parts = trainee
            .loss_weights
            .loss(&output, &targets, config.training.translation_norm);
        let grads = GradientsParams::from_grads(parts.total.backward(), &trainee);
        trainee = optim.step(config.optimizer.lr, trainee, grads);
        let model = &trainee.network;
        if step % 25 == 0 || step == steps {
            let in_training = predict(model, &model_config, &fixed, &training_device)?;
            let in_inference = predict(&model.valid(), &model_config, &fixed, &device)?;
            println!("step {step}:");
            println!("  {}", score("training mode ", &in_training, &fixed_truth));
            println!("  {}", score("inference mode", &in_inference, &fixed_truth));
        }
    }
    Ok(())
}
