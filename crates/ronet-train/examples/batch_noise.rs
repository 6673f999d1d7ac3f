//! How much a checkpoint's prediction for a pair depends on the other pairs of its training batch.
//!
//! ```text
//! cargo build --release --workspace --examples
//! ./target/release/examples/batch_noise RUN/config.toml RUN/last/model.bpk [PAIRS] [BATCHES]
//! ```
//!
//! `PAIRS` (default 50) training pairs, drawn with a fixed seed, run in training mode (a BatchNorm
//! normalizes with the statistics of the batch) inside `BATCHES` (default 5) different random
//! batches: each batch holds five of them and five training clips drawn and augmented as the
//! trainer draws them (sequence flips included), `training.batch_clips` × `clip_len` pairs in all
//! when that is 10. Printed: the spread of each pair's predicted forward translation and yaw across
//! the batches (RMS over the pairs of the per-pair standard deviation) beside the RMS error of the
//! same pairs against the truth, in training mode and in inference mode (running statistics). A
//! spread near the error means the batch, not the pair, sets much of what the loss sees; with a
//! per-frame norm (`norm = "group" | "layer"`) the spread is 0 up to rounding.

use std::path::Path;

use anyhow::bail;
use burn::module::Module;
use rand::seq::{IndexedRandom, SliceRandom};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ronet_data::geometry::{self, Pose};
use ronet_data::samples::clip_refs;
use ronet_data::{Dataset, PairSample, load_sequences};
use ronet_model::pose::output_poses;
use ronet_model::{Backend, CaoRonet, ModelConfig, PairBatch, checkpoint};
use ronet_train::TrainConfig;

/// Pairs of the measured set per batch; the rest of the batch is other training clips.
const MEASURED_PER_BATCH: usize = 5;
const OTHERS_PER_BATCH: usize = 5;

fn yaw_deg(pose: &Pose) -> f64 {
    geometry::yaw(pose).to_degrees()
}

fn main() {
    if let Err(e) = run() {
        eprintln!("batch_noise: {e:#}");
        std::process::exit(1);
    }
}

/// Forward translation (m) and yaw (deg) of every pair of one batch.
fn predict(
    model: &CaoRonet,
    config: &ModelConfig,
    pairs: &[&PairSample],
    device: &burn::prelude::Device,
) -> anyhow::Result<Vec<(f64, f64)>> {
    let batch = PairBatch::from_samples(pairs.iter().copied(), config, device)?;
    let output = model.forward_clips(&batch, 1);
    let poses = output_poses(&output);
    if device.is_autodiff() {
        // The autodiff graph of a forward is only released by a backward pass.
        let _ = (output.translation.sum() + output.rotation.sum()).backward();
    }
    Ok(poses.iter().map(|p| (p[(0, 3)], yaw_deg(p))).collect())
}

/// Picks forward translation or yaw from a `(t_x, yaw)` prediction.
type Axis = fn(&(f64, f64)) -> f64;

fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (n, sum) = values.fold((0usize, 0.0), |(n, s), v| (n + 1, s + v * v));
    (sum / n.max(1) as f64).sqrt()
}

fn run() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (config_path, weights) = match args.as_slice() {
        [c, w, ..] if args.len() <= 4 => (Path::new(c), Path::new(w)),
        _ => bail!("usage: batch_noise RUN/config.toml MODEL.bpk [PAIRS] [BATCHES]"),
    };
    let number = |i: usize, default: usize| -> anyhow::Result<usize> {
        match args.get(i) {
            Some(v) => v
                .parse()
                .ok()
                .filter(|&n| n > 0)
                .ok_or_else(|| anyhow::anyhow!("{v}: not a positive count")),
            None => Ok(default),
        }
    };
    let (count, repeats) = (number(2, 50)?, number(3, 5)?);
    let config = TrainConfig::read(config_path)?;
    let set = load_sequences(&config.data.root)?;
    let train = config.data.training(&set)?;
    let device = Backend::Flex.device()?;
    let training_device = device.clone().autodiff();
    let model = checkpoint::load(weights, &training_device)?;
    let model_config = model.config().clone();
    let data = Dataset::new(train, model_config.preprocess(&config.crop))?;
    let clips = clip_refs(&data.sequences, 1, config.augment.sequence_flip);
    if clips.len() < count {
        bail!(
            "{}: only {} training pairs",
            config.data.root.display(),
            clips.len()
        );
    }

    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let forward: Vec<_> = clips.iter().filter(|c| !c.reversed).collect();
    let measured = forward
        .choose_multiple(&mut rng, count)
        .map(|c| data.pair(c.sequence, c.first_pair))
        .collect::<Result<Vec<_>, _>>()?;
    let truth: Vec<(f64, f64)> = measured
        .iter()
        .map(|p| (p.target_from_source[(0, 3)], yaw_deg(&p.target_from_source)))
        .collect();

    // Training mode: every pair in `repeats` different batches.
    let mut seen = vec![Vec::new(); count];
    for _ in 0..repeats {
        let mut order: Vec<usize> = (0..count).collect();
        order.shuffle(&mut rng);
        for group in order.chunks(MEASURED_PER_BATCH) {
            let others = (0..OTHERS_PER_BATCH)
                .map(|_| {
                    let clip = &clips[rng.random_range(0..clips.len())];
                    let mut clip_rng = ChaCha8Rng::seed_from_u64(rng.random());
                    data.clip(clip, &config.augment, &mut clip_rng)
                })
                .collect::<Result<Vec<_>, _>>()?;
            let mut pairs: Vec<&PairSample> = group.iter().map(|&i| &measured[i]).collect();
            pairs.extend(others.iter().flat_map(|c| &c.pairs));
            let predicted = predict(&model, &model_config, &pairs, &training_device)?;
            for (&i, p) in group.iter().zip(predicted) {
                seen[i].push(p);
            }
        }
    }
    // Inference mode (running statistics): the batch does not matter.
    let inference_model = model.valid();
    let mut inference = Vec::new();
    for chunk in measured.chunks(16) {
        let pairs: Vec<&PairSample> = chunk.iter().collect();
        inference.extend(predict(&inference_model, &model_config, &pairs, &device)?);
    }

    let spread = |axis: Axis| {
        rms(seen.iter().map(|runs| {
            let mean = runs.iter().map(axis).sum::<f64>() / runs.len() as f64;
            (runs.iter().map(|r| (axis(r) - mean).powi(2)).sum::<f64>() / runs.len() as f64).sqrt()
        }))
    };
    let train_error = |axis: Axis| {
        rms(seen
            .iter()
            .zip(&truth)
            .flat_map(|(runs, t)| runs.iter().map(move |r| axis(r) - axis(t))))
    };
    let inference_error =
        |axis: Axis| rms(inference.iter().zip(&truth).map(|(p, t)| axis(p) - axis(t)));
    let t_x: Axis = |p| p.0;
    let yaw: Axis = |p| p.1;
    println!(
        "{count} training pairs, each in {repeats} random batches of {} (norm = {:?})",
        MEASURED_PER_BATCH + OTHERS_PER_BATCH,
        model_config.norm
    );
    println!(
        "t_x: spread across batches {:.4} m; RMS error in training mode {:.4} m, in inference mode {:.4} m (true t_x RMS {:.4} m)",
        spread(t_x),
        train_error(t_x),
        inference_error(t_x),
        rms(truth.iter().map(t_x))
    );
    println!(
        "yaw: spread across batches {:.4} deg; RMS error in training mode {:.4} deg, in inference mode {:.4} deg (true yaw RMS {:.4} deg)",
        spread(yaw),
        train_error(yaw),
        inference_error(yaw),
        rms(truth.iter().map(yaw))
    );
    Ok(())
}
