//! How much of the true yaw a checkpoint predicts, pair by pair, on one sequence.
//!
//! ```text
//! cargo build --release --workspace --examples
//! ./target/release/examples/yaw_response RUN/config.toml RUN/last/model.bpk synth_07
//! ```
//!
//! Every pair `(k, k+1)` of the sequence, without augmentation, goes through the network as
//! inference runs it (BatchNorm's running statistics). Printed: the least-squares line of predicted
//! on true yaw, with an intercept (slope 1 = the turns are predicted, 0 = a constant; the intercept
//! is the bias on straight road), the mean error (a yaw bias turns the
//! heading on straight roads too) and the RMS error, beside the RMS of the true yaw (the error of
//! predicting none). The metric's r_rel says how far the heading drifts; this says why.

use std::path::Path;

use anyhow::bail;
use burn::module::Module;
use ronet_data::{Dataset, SplitSelection, load_sequences};
use ronet_model::pose::output_poses;
use ronet_model::{Backend, PairBatch, checkpoint};
use ronet_train::TrainConfig;

#[path = "common/yaw.rs"]
mod yaw;
use yaw::{line_fit, yaw_deg};

/// Pairs per forward pass (running statistics: the batch does not change the result).
const BATCH: usize = 16;

fn main() {
    if let Err(e) = run() {
        eprintln!("yaw_response: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [config_path, weights, sequence] = args.as_slice() else {
        bail!("usage: yaw_response RUN/config.toml MODEL.bpk SEQUENCE");
    };
    let config_path = Path::new(config_path);
    let config = TrainConfig::read(config_path)?;
    let model_config = config.model_config(config_path)?;
    let set = load_sequences(&config.data.root)?;
    let chosen: Vec<_> = config
        .data
        .select(&set, SplitSelection::All)?
        .into_iter()
        .filter(|s| &s.name == sequence)
        .collect();
    if chosen.is_empty() {
        bail!("{}: no sequence {sequence}", config.data.root.display());
    }
    let data = Dataset::new(chosen, model_config.preprocess(&config.crop))?;
    let device = Backend::Flex.device()?;
    let model = checkpoint::load(Path::new(weights), &device)?.valid();

    let pairs = data.sequences[0].len().saturating_sub(1);
    if pairs == 0 {
        bail!("{sequence}: fewer than two frames");
    }
    let (mut truth, mut predicted) = (Vec::new(), Vec::new());
    for first in (0..pairs).step_by(BATCH) {
        let samples = (first..(first + BATCH).min(pairs))
            .map(|k| data.pair(0, k))
            .collect::<Result<Vec<_>, _>>()?;
        truth.extend(samples.iter().map(|p| yaw_deg(&p.target_from_source)));
        let batch = PairBatch::from_samples(samples.iter(), &model_config, &device)?;
        predicted.extend(
            output_poses(&model.forward_clips(&batch, 1))
                .iter()
                .map(yaw_deg),
        );
    }
    let n = truth.len() as f64;
    let (slope, intercept) = line_fit(&truth, &predicted);
    let errors: Vec<f64> = predicted.iter().zip(&truth).map(|(p, t)| p - t).collect();
    let bias = errors.iter().sum::<f64>() / n;
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    let true_rms = (truth.iter().map(|t| t * t).sum::<f64>() / n).sqrt();
    println!(
        "{sequence}: {} pairs, true yaw RMS {true_rms:.3} deg; predicted = {slope:.3} × true \
         {intercept:+.3} deg; mean error {bias:+.3} deg, RMS error {rms:.3} deg",
        truth.len(),
    );
    Ok(())
}
