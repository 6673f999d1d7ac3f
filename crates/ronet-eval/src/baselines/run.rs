//! Running the classical methods over sequences: the same crop as the network, each method timed per
//! frame, trajectories chained from the relative steps and scored with the report of [`crate::report`].

use std::time::Instant;

use nalgebra::Vector3;
use ronet_data::geometry::Pose;
use ronet_data::neighbors::farthest_point_sample;
use ronet_data::{Field, PointCloud, PreprocessConfig, Sequence};

use super::cloud::Cloud;
use super::{BaselineConfig, InputConfig, Method, RadarFrame, odometer};
use crate::Protocol;
use crate::error::{EvalError, Result};
use crate::output::SequenceTracks;
use crate::report::{EvalOptions, MethodReport, SequenceInput, evaluate};
use crate::trajectory::Trajectory;

/// One frame's points (radar frame) and raw radial velocities, ready to become a [`RadarFrame`].
#[derive(Debug, Clone)]
pub struct FrameData {
    pub points: Vec<Vector3<f64>>,
    pub radial_velocity: Option<Vec<f64>>,
    pub time_s: f64,
}

impl FrameData {
    pub fn to_frame(&self) -> RadarFrame {
        RadarFrame {
            cloud: Cloud::new(self.points.clone()),
            radial_velocity: self.radial_velocity.clone(),
            time_s: self.time_s,
        }
    }
}

/// Reads and crops every frame of a sequence, keeping at most `input.max_points` by FPS from index 0.
pub fn load_frames(
    seq: &Sequence,
    preprocess: &PreprocessConfig,
    input: &InputConfig,
) -> Result<Vec<FrameData>> {
    (0..seq.len())
        .map(|k| {
            let frame = &seq.frames[k];
            let cropped = preprocess.crop(&seq.read_frame(k)?, frame.calib.as_deref());
            Ok(FrameData::sampled(&cropped, input, frame.time_s))
        })
        .collect()
}

impl FrameData {
    /// A cropped cloud's points and radial velocities, at most `input.max_points` by FPS from
    /// index 0.
    pub fn sampled(cropped: &PointCloud, input: &InputConfig, time_s: f64) -> FrameData {
        let positions = cropped.positions();
        let keep: Vec<usize> = if positions.len() > input.max_points {
            farthest_point_sample(&positions, input.max_points, 0)
        } else {
            (0..positions.len()).collect()
        };
        let points = keep
            .iter()
            .map(|&i| Vector3::from(positions[i].map(f64::from)))
            .collect();
        let radial_velocity = cropped
            .column(Field::Vr)
            .map(|c| keep.iter().map(|&i| cropped.point(i)[c] as f64).collect());
        FrameData {
            points,
            radial_velocity,
            time_s,
        }
    }
}

/// The trajectory one method estimates for one sequence, its time per frame and its fallbacks.
#[derive(Debug, Clone)]
pub struct SequenceRun {
    pub poses: Vec<Pose>,
    pub seconds: f64,
    pub frames: usize,
    /// (step index, reason) of every step that fell back to the constant-velocity guess.
    pub fallbacks: Vec<(usize, String)>,
    /// (step index, axes) of every registered step with directions it could not determine.
    pub unobservable: Vec<(usize, String)>,
}

/// Runs `method` over the frames of one sequence.
pub fn run_sequence(method: Method, cfg: &BaselineConfig, frames: &[FrameData]) -> SequenceRun {
    let mut odo = odometer(method, cfg);
    let mut steps = Vec::with_capacity(frames.len());
    let mut fallbacks = Vec::new();
    let mut unobservable = Vec::new();
    let mut seconds = 0.0;
    for (k, data) in frames.iter().enumerate() {
        let frame = data.to_frame();
        let started = Instant::now();
        let result = odo.push(frame);
        seconds += started.elapsed().as_secs_f64();
        if let Some(step) = result {
            if let Some(why) = step.fallback {
                fallbacks.push((k, why.to_string()));
            }
            if !step.unobservable.is_empty() {
                unobservable.push((k, step.unobservable.to_string()));
            }
            steps.push(step.target_from_source);
        }
    }
    SequenceRun {
        poses: Trajectory::from_relative(&steps).poses,
        seconds,
        frames: frames.len(),
        fallbacks,
        unobservable,
    }
}

/// Runs every method over every sequence and scores them; returns the reports (one per method, in
/// order) and the tracks for plotting.
pub fn evaluate_methods(
    methods: &[Method],
    cfg: &BaselineConfig,
    sequences: &[Sequence],
    preprocess: &PreprocessConfig,
    protocol: &Protocol,
) -> Result<(Vec<MethodReport>, Vec<SequenceTracks>)> {
    if methods.contains(&Method::ConstantVelocity) && cfg.mean_step.is_none() {
        return Err(EvalError::NoMeanStep);
    }
    for &m in methods {
        if m.needs_velocity()
            && let Some(seq) = sequences.iter().find(|s| !s.fields.contains(&Field::Vr))
        {
            return Err(EvalError::MissingVelocity {
                method: m.name().into(),
                sequence: seq.name.clone(),
                fields: ronet_data::cloud::field_list(&seq.fields),
            });
        }
    }
    let mut tracks: Vec<SequenceTracks> = Vec::with_capacity(sequences.len());
    let mut runs: Vec<Vec<SequenceRun>> = vec![Vec::new(); methods.len()];
    for seq in sequences {
        let frames = load_frames(seq, preprocess, &cfg.input)?;
        let mut estimates = Vec::new();
        for (i, &m) in methods.iter().enumerate() {
            let run = run_sequence(m, cfg, &frames);
            estimates.push((m.name().to_owned(), run.poses.clone()));
            runs[i].push(run);
        }
        tracks.push(SequenceTracks {
            name: seq.name.clone(),
            gt: seq.poses.clone(),
            estimates,
            times: Some(seq.frames.iter().map(|f| f.time_s).collect()),
        });
    }
    let mut reports = Vec::with_capacity(methods.len());
    for (i, &m) in methods.iter().enumerate() {
        let inputs: Vec<SequenceInput<'_>> = sequences
            .iter()
            .zip(&runs[i])
            .map(|(s, r)| SequenceInput {
                name: &s.name,
                gt: &s.poses,
                est: &r.poses,
            })
            .collect();
        let mut report = evaluate(&inputs, protocol, &EvalOptions::default())?;
        for (seq, run) in sequences.iter().zip(&runs[i]) {
            if let Some((k, why)) = run.fallbacks.first() {
                report.notes.push(format!(
                    "{}: {} of {} steps kept the constant-velocity guess (first at frame {k}: {why})",
                    seq.name,
                    run.fallbacks.len(),
                    run.frames.saturating_sub(1)
                ));
            }
            if let Some((k, axes)) = run.unobservable.first() {
                report.notes.push(format!(
                    "{}: {} of {} steps could not determine some directions and kept them from the guess (degenerate geometry; first at frame {k}: {axes})",
                    seq.name,
                    run.unobservable.len(),
                    run.frames.saturating_sub(1)
                ));
            }
        }
        let (seconds, frames) = runs[i]
            .iter()
            .fold((0.0, 0), |(s, f), r| (s + r.seconds, f + r.frames));
        reports.push(MethodReport {
            method: m.name().to_owned(),
            report,
            ms_per_frame: Some(1000.0 * seconds / frames.max(1) as f64),
        });
    }
    Ok((reports, tracks))
}
