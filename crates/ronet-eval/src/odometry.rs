//! One interface for every method: the learned network and each classical method are an
//! [`Odometer`], fed the same cropped [`Scan`]s, and [`evaluate`] runs any set of them over
//! sequences and scores them with the paper's metric. `ronet-eval`, the trainer's validation and the
//! quickstart all evaluate through it.

use std::time::Instant;

use nalgebra::Vector3;
use rayon::prelude::*;
use ronet_data::geometry::Pose;
use ronet_data::{CropConfig, Field, PointCloud, Sequence};

use crate::Protocol;
use crate::baselines::BaselineError;
use crate::baselines::solver::Unobservable;
use crate::error::{EvalError, Result};
use crate::output::SequenceTracks;
use crate::report::{EvalOptions, MethodReport, SequenceInput, mean_of_runs, score};
use crate::trajectory::Trajectory;

/// One radar scan as every method receives it: the cropped cloud with all the data's fields, in
/// the radar frame. Each method samples it to its own input (the network to exactly N points, the
/// classical methods to at most `[input] max_points`).
#[derive(Debug, Clone)]
pub struct Scan {
    /// `SEQUENCE/FRAME`, for messages.
    pub name: String,
    pub cloud: PointCloud,
    /// When the scan was taken, in seconds: the constant-velocity guess and the Doppler
    /// integration use the real time between scans.
    pub time_s: f64,
}

impl Scan {
    /// A scan of `points` (and their radial velocities, fields `x y z v_r`).
    pub fn from_points(
        name: impl Into<String>,
        points: &[Vector3<f64>],
        radial_velocity: Option<&[f64]>,
        time_s: f64,
    ) -> Scan {
        let mut fields = vec![Field::X, Field::Y, Field::Z];
        if radial_velocity.is_some() {
            fields.push(Field::Vr);
        }
        let values = points
            .iter()
            .enumerate()
            .flat_map(|(i, p)| {
                let v = radial_velocity.map(|v| v[i] as f32);
                [p.x as f32, p.y as f32, p.z as f32].into_iter().chain(v)
            })
            .collect();
        Scan {
            name: name.into(),
            cloud: PointCloud::new(fields, values),
            time_s,
        }
    }
}

/// Every frame of a sequence, read and cropped.
pub fn read_scans(seq: &Sequence, crop: &CropConfig) -> Result<Vec<Scan>> {
    (0..seq.len())
        .into_par_iter()
        .map(|k| {
            let frame = &seq.frames[k];
            Ok(Scan {
                name: format!("{}/{}", seq.name, frame.name),
                cloud: crop.apply(&seq.read_frame(k)?, frame.calib.as_deref()),
                time_s: frame.time_s,
            })
        })
        .collect()
}

/// One step of an odometer: the motion from the previous scan.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub target_from_source: Pose,
    /// Set when the step could not be registered and is the constant-velocity guess.
    pub fallback: Option<BaselineError>,
    /// The directions the registration could not determine, kept from the guess.
    pub unobservable: Unobservable,
}

impl Step {
    /// A step taken as it is (a prediction, or the network's output).
    pub fn predicted(target_from_source: Pose) -> Step {
        Step {
            target_from_source,
            fallback: None,
            unobservable: Unobservable::default(),
        }
    }
}

/// A radar odometry method: the scans of one sequence in order in, the motion between consecutive
/// scans out. The classical methods ([`crate::baselines::odometer`]) and the learned network
/// ([`crate::learned::Learned`]) implement it.
pub trait Odometer {
    /// The method's name in reports, tables and output folders.
    fn name(&self) -> &str;

    /// The point fields the method needs beyond x, y, z.
    fn required_fields(&self) -> Vec<Field> {
        Vec::new()
    }

    /// Starts a new sequence: the next scan is a first one.
    fn reset(&mut self);

    /// Consumes the next scan; returns the step from the previous scan (None for the first).
    fn push(&mut self, scan: &Scan) -> Result<Option<Step>>;

    /// Every step of one sequence (`scans.len() − 1` of them) after a [`Self::reset`]: the same as
    /// pushing the scans one by one (the network batches them).
    fn run(&mut self, scans: &[Scan]) -> Result<Vec<Step>> {
        self.reset();
        let mut steps = Vec::with_capacity(scans.len().saturating_sub(1));
        for scan in scans {
            steps.extend(self.push(scan)?);
        }
        Ok(steps)
    }
}

/// The trajectory one method estimates for one sequence, its time and its fallbacks.
#[derive(Debug, Clone)]
pub struct SequenceRun {
    pub poses: Vec<Pose>,
    /// The method's time over the sequence: its sampling of the scans and its steps (reading and
    /// cropping excluded, as they are shared).
    pub seconds: f64,
    pub frames: usize,
    /// (step index, reason) of every step that fell back to the constant-velocity guess.
    pub fallbacks: Vec<(usize, String)>,
    /// (step index, axes) of every registered step with directions it could not determine.
    pub unobservable: Vec<(usize, String)>,
}

/// Runs `odometer` over the scans of one sequence named `sequence`.
pub fn run_sequence(
    odometer: &mut (impl Odometer + ?Sized),
    sequence: &str,
    scans: &[Scan],
) -> Result<SequenceRun> {
    let started = Instant::now();
    let steps = odometer.run(scans).map_err(|e| EvalError::Method {
        method: odometer.name().to_owned(),
        sequence: sequence.to_owned(),
        error: Box::new(e),
    })?;
    let seconds = started.elapsed().as_secs_f64();
    let mut fallbacks = Vec::new();
    let mut unobservable = Vec::new();
    for (i, step) in steps.iter().enumerate() {
        // Step i ends at scan i + 1.
        if let Some(why) = &step.fallback {
            fallbacks.push((i + 1, why.to_string()));
        }
        if !step.unobservable.is_empty() {
            unobservable.push((i + 1, step.unobservable.to_string()));
        }
    }
    let relative: Vec<Pose> = steps.iter().map(|s| s.target_from_source).collect();
    Ok(SequenceRun {
        poses: Trajectory::from_relative(&relative).poses,
        seconds,
        frames: scans.len(),
        fallbacks,
        unobservable,
    })
}

/// The evaluation: every odometer over every sequence (each scan read and cropped once with `crop`,
/// shared by all), the trajectories scored with `protocol`. Returns one report row per odometer (in
/// order, its time per frame, its fallbacks as notes) and the tracks for the plots.
pub fn evaluate(
    odometers: &mut [Box<dyn Odometer + '_>],
    sequences: &[Sequence],
    crop: &CropConfig,
    protocol: &Protocol,
) -> Result<(Vec<MethodReport>, Vec<SequenceTracks>)> {
    for odometer in odometers.iter() {
        for field in odometer.required_fields() {
            if let Some(seq) = sequences.iter().find(|s| !s.fields.contains(&field)) {
                return Err(EvalError::MissingField {
                    method: odometer.name().to_owned(),
                    field,
                    sequence: seq.name.clone(),
                    fields: ronet_data::cloud::field_list(&seq.fields),
                });
            }
        }
    }
    let mut tracks: Vec<SequenceTracks> = Vec::with_capacity(sequences.len());
    let mut runs: Vec<Vec<SequenceRun>> = vec![Vec::new(); odometers.len()];
    for seq in sequences {
        let scans = read_scans(seq, crop)?;
        let mut estimates = Vec::new();
        for (odometer, runs) in odometers.iter_mut().zip(&mut runs) {
            let run = run_sequence(odometer.as_mut(), &seq.name, &scans)?;
            estimates.push((odometer.name().to_owned(), run.poses.clone()));
            runs.push(run);
        }
        tracks.push(SequenceTracks {
            name: seq.name.clone(),
            gt: seq.poses.clone(),
            estimates,
            times: Some(seq.frames.iter().map(|f| f.time_s).collect()),
        });
    }
    let mut reports = Vec::with_capacity(odometers.len());
    for (odometer, runs) in odometers.iter().zip(&runs) {
        let inputs: Vec<SequenceInput<'_>> = sequences
            .iter()
            .zip(runs)
            .map(|(s, r)| SequenceInput {
                name: &s.name,
                gt: &s.poses,
                est: &r.poses,
            })
            .collect();
        let mut report = score(&inputs, protocol, &EvalOptions::default())?;
        for (seq, run) in sequences.iter().zip(runs) {
            report.notes.extend(run_notes(&seq.name, run));
        }
        let (seconds, frames) = runs
            .iter()
            .fold((0.0, 0), |(s, f), r| (s + r.seconds, f + r.frames));
        reports.push(MethodReport {
            method: odometer.name().to_owned(),
            report,
            ms_per_frame: Some(1000.0 * seconds / frames.max(1) as f64),
            runs: Vec::new(),
        });
    }
    Ok((reports, tracks))
}

/// [`evaluate`] where some odometers are runs of one randomized method with different seeds:
/// `seeds[i]` is odometer `i`'s seed when it is one of those runs (consecutive, of one name), else
/// `None`. The rows of a method's runs become one, their mean ([`mean_of_runs`]); the tracks keep
/// the first run's trajectories.
pub fn evaluate_seeded(
    odometers: &mut [Box<dyn Odometer + '_>],
    seeds: &[Option<u64>],
    sequences: &[Sequence],
    crop: &CropConfig,
    protocol: &Protocol,
) -> Result<(Vec<MethodReport>, Vec<SequenceTracks>)> {
    assert_eq!(
        odometers.len(),
        seeds.len(),
        "one seed (or None) per odometer"
    );
    let (rows, mut tracks) = evaluate(odometers, sequences, crop, protocol)?;
    let mut merged: Vec<MethodReport> = Vec::with_capacity(rows.len());
    let mut keep = Vec::with_capacity(rows.len());
    let mut group: Vec<(u64, MethodReport)> = Vec::new();
    for (row, seed) in rows.into_iter().zip(seeds) {
        let continues =
            seed.is_some() && group.first().is_some_and(|(_, g)| g.method == row.method);
        if !continues {
            merged.extend(mean_of_runs(&std::mem::take(&mut group)));
        }
        keep.push(!continues);
        match seed {
            Some(seed) => group.push((*seed, row)),
            None => merged.push(row),
        }
    }
    merged.extend(mean_of_runs(&group));
    for t in &mut tracks {
        let mut kept = keep.iter();
        t.estimates.retain(|_| *kept.next().unwrap_or(&true));
    }
    Ok((merged, tracks))
}

/// The notes of one run: how many steps kept the guess, and how many could not determine some
/// directions.
fn run_notes(sequence: &str, run: &SequenceRun) -> Vec<String> {
    let steps = run.frames.saturating_sub(1);
    let mut notes = Vec::new();
    if let Some((k, why)) = run.fallbacks.first() {
        notes.push(format!(
            "{sequence}: {} of {steps} steps kept the constant-velocity guess (first at frame {k}: {why})",
            run.fallbacks.len(),
        ));
    }
    if let Some((k, axes)) = run.unobservable.first() {
        notes.push(format!(
            "{sequence}: {} of {steps} steps could not determine some directions and kept them from the guess (degenerate geometry; first at frame {k}: {axes})",
            run.unobservable.len(),
        ));
    }
    notes
}
