//! The learned model as a method: the streaming [`Odometer`] over each sequence, its relative poses
//! chained into a trajectory and scored with the same report as the classical methods. The trainer's
//! validation and `ronet-eval --ckpt` both call [`evaluate_odometer`].

use std::time::Instant;

use std::path::Path;

use burn::prelude::*;
use rayon::prelude::*;
use ronet_data::geometry::Pose;
use ronet_data::{CropConfig, Dataset, SampledFrame, Sequence};
use ronet_model::Odometer;

use crate::Protocol;
use crate::baselines::run::evaluate_methods;
use crate::baselines::{BaselineConfig, Method};
use crate::error::{EvalError, Result};
use crate::output::SequenceTracks;
use crate::report::{EvalOptions, MethodReport, SequenceInput, evaluate};
use crate::trajectory::Trajectory;

/// The method name of the learned model in reports and JSON.
pub const METHOD_NAME: &str = "ronet";

/// Every frame of one sequence, preprocessed as for inference (FPS from point 0, no augmentation).
pub fn sequence_frames(dataset: &Dataset, sequence: usize) -> Result<Vec<SampledFrame>> {
    let len = dataset.sequences[sequence].len();
    (0..len)
        .into_par_iter()
        .map(|k| dataset.frame(sequence, k, None).map_err(EvalError::from))
        .collect()
}

/// Runs the odometer over every sequence of `dataset` (pairs batched `batch` at a time) and scores
/// the trajectories. Returns the report row (time per frame = the network's time, preprocessing
/// excluded) and each sequence's estimated poses.
pub fn evaluate_odometer(
    odometer: &mut Odometer,
    dataset: &Dataset,
    protocol: &Protocol,
    batch: usize,
) -> Result<(MethodReport, Vec<Vec<Pose>>)> {
    let (mut seconds, mut frames) = (0.0, 0usize);
    let mut trajectories = Vec::with_capacity(dataset.sequences.len());
    for s in 0..dataset.sequences.len() {
        let input = sequence_frames(dataset, s)?;
        let started = Instant::now();
        let steps = odometer
            .run_sequence(&input, batch)
            .map_err(|e| EvalError::Model {
                sequence: dataset.sequences[s].name.clone(),
                error: e,
            })?;
        seconds += started.elapsed().as_secs_f64();
        frames += input.len();
        trajectories.push(Trajectory::from_relative(&steps).poses);
    }
    let inputs: Vec<SequenceInput<'_>> = dataset
        .sequences
        .iter()
        .zip(&trajectories)
        .map(|(seq, est)| SequenceInput {
            name: &seq.name,
            gt: &seq.poses,
            est,
        })
        .collect();
    let report = evaluate(&inputs, protocol, &EvalOptions::default())?;
    Ok((
        MethodReport {
            method: METHOD_NAME.into(),
            report,
            ms_per_frame: Some(1000.0 * seconds / frames.max(1) as f64),
        },
        trajectories,
    ))
}

/// A checkpoint (`model.bpk` + `model.toml`) over `sequences`, with `methods` run beside it on the
/// same frames and crop: the report rows (`ronet` first) and the tracks for the plots.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_checkpoint(
    ckpt: &Path,
    device: &Device,
    crop: &CropConfig,
    sequences: &[Sequence],
    methods: &[Method],
    config: &BaselineConfig,
    protocol: &Protocol,
    batch: usize,
) -> Result<(Vec<MethodReport>, Vec<SequenceTracks>)> {
    let model = ronet_model::checkpoint::load(ckpt, device)?;
    let preprocess = model.config().preprocess(crop);
    let dataset = Dataset::new(sequences.to_vec(), preprocess.clone())?;
    let mut odometer = Odometer::new(model, device);
    let (row, estimates) = evaluate_odometer(&mut odometer, &dataset, protocol, batch)?;
    let (mut rows, mut tracks) = if methods.is_empty() {
        let tracks = sequences
            .iter()
            .map(|s| SequenceTracks {
                name: s.name.clone(),
                gt: s.poses.clone(),
                estimates: Vec::new(),
                times: Some(s.frames.iter().map(|f| f.time_s).collect()),
            })
            .collect();
        (Vec::new(), tracks)
    } else {
        evaluate_methods(methods, config, sequences, &preprocess, protocol)?
    };
    for (track, poses) in tracks.iter_mut().zip(estimates) {
        track.estimates.insert(0, (METHOD_NAME.to_owned(), poses));
    }
    rows.insert(0, row);
    Ok((rows, tracks))
}
