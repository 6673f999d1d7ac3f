//! Does the radial velocity reach the predicted step? Every pair of a sequence as inference runs it,
//! three times: with the frames' v_r as recorded, with v_r set to zero in both frames, and with v_r
//! doubled. Per bin of true step length, the mean true and predicted step length and the mean
//! translation error of each.
//!
//! ```text
//! cargo build --release --workspace --examples
//! ./target/release/examples/doppler_response RUN/config.toml MODEL.bpk synth_07 [synth_09 ...]
//! ```
//!
//! A network that reads its speed from the Doppler velocities predicts a step near zero with v_r
//! zeroed and about twice the step with v_r doubled; one that reads it from the geometry predicts
//! the same step in all three. The stopped bin (true step under 2 cm) is the case the Doppler
//! velocities decide on their own: every static point reads v_r = 0.

use std::path::Path;

use anyhow::bail;
use burn::module::Module;
use ronet_data::geometry::translation;
use ronet_data::{Dataset, Field, PairSample, SplitSelection, load_sequences};
use ronet_model::pose::output_poses;
use ronet_model::{Backend, PairBatch, checkpoint};
use ronet_train::TrainConfig;

/// Pairs per forward pass (running statistics: the batch does not change the result).
const BATCH: usize = 16;

/// Upper edges of the true step-length bins (m per pair).
const BINS: [(f64, &str); 4] = [
    (0.02, "stopped (< 0.02 m)"),
    (0.3, "0.02-0.3 m"),
    (0.6, "0.3-0.6 m"),
    (f64::INFINITY, "> 0.6 m"),
];

fn main() {
    if let Err(e) = run() {
        eprintln!("doppler_response: {e:#}");
        std::process::exit(1);
    }
}

/// Multiplies every v_r of a frame pair by `factor`.
fn scale_vr(pair: &PairSample, vr: usize, features: usize, factor: f32) -> PairSample {
    let mut pair = pair.clone();
    for frame in [&mut pair.source, &mut pair.target] {
        for row in frame.features.chunks_exact_mut(features) {
            row[vr] *= factor;
        }
    }
    pair
}

fn run() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [config_path, weights, sequences @ ..] = args.as_slice() else {
        bail!("usage: doppler_response RUN/config.toml MODEL.bpk SEQUENCE [SEQUENCE ...]");
    };
    if sequences.is_empty() {
        bail!("usage: doppler_response RUN/config.toml MODEL.bpk SEQUENCE [SEQUENCE ...]");
    }
    let config_path = Path::new(config_path);
    let config = TrainConfig::read(config_path)?;
    let set = load_sequences(&config.data.root)?;
    let chosen: Vec<_> = config
        .data
        .select(&set, SplitSelection::All)?
        .into_iter()
        .filter(|s| sequences.contains(&s.name))
        .collect();
    if chosen.len() != sequences.len() {
        bail!(
            "{}: not every one of {} is a sequence there",
            config.data.root.display(),
            sequences.join(", ")
        );
    }
    let device = Backend::Flex.device()?;
    let model = checkpoint::load(Path::new(weights), &device)?.valid();
    let model_config = model.config().clone();
    let Some(vr) = model_config.features.iter().position(|f| *f == Field::Vr) else {
        bail!("{weights}: the model has no v_r input");
    };
    let features = model_config.features.len();
    let data = Dataset::new(chosen, model_config.preprocess(&config.crop))?;

    let factors = [1.0f32, 0.0, 2.0];
    // Per bin: pairs, sum of true lengths, per factor the sums of predicted lengths and errors.
    let mut sums = vec![(0usize, 0.0f64, [0.0f64; 3], [0.0f64; 3]); BINS.len()];
    for s in 0..data.sequences.len() {
        let pairs = data.sequences[s].len().saturating_sub(1);
        for first in (0..pairs).step_by(BATCH) {
            let samples = (first..(first + BATCH).min(pairs))
                .map(|k| data.pair(s, k))
                .collect::<Result<Vec<_>, _>>()?;
            let mut predicted = Vec::new();
            for factor in factors {
                let scaled: Vec<PairSample> = samples
                    .iter()
                    .map(|p| scale_vr(p, vr, features, factor))
                    .collect();
                let batch = PairBatch::from_samples(scaled.iter(), &model_config, &device)?;
                predicted.push(output_poses(&model.forward_clips(&batch, 1)));
            }
            for (i, sample) in samples.iter().enumerate() {
                let truth = translation(&sample.target_from_source);
                let length = truth.norm();
                let bin = BINS.iter().position(|(edge, _)| length < *edge).unwrap();
                let entry = &mut sums[bin];
                entry.0 += 1;
                entry.1 += length;
                for (f, poses) in predicted.iter().enumerate() {
                    let estimate = translation(&poses[i]);
                    entry.2[f] += estimate.norm();
                    entry.3[f] += (estimate - truth).norm();
                }
            }
        }
    }
    println!(
        "{} ({}), mean step length in m: true | predicted as recorded, with v_r = 0, with v_r x 2 | mean translation error of each",
        sequences.join(", "),
        weights
    );
    println!(
        "| true step | pairs | true | predicted | v_r = 0 | v_r x 2 | error | error, v_r = 0 | error, v_r x 2 |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for ((_, label), (n, truth, predicted, error)) in BINS.iter().zip(&sums) {
        if *n == 0 {
            continue;
        }
        let m = *n as f64;
        println!(
            "| {label} | {n} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
            truth / m,
            predicted[0] / m,
            predicted[1] / m,
            predicted[2] / m,
            error[0] / m,
            error[1] / m,
            error[2] / m
        );
    }
    Ok(())
}
