//! What a run prepares once before its first step: the data (training clips and their sampling
//! odds, the validation sequences), the model config with its input scaling, and the plan (steps
//! and learning rates).

use std::path::Path;

use rayon::prelude::*;
use ronet_data::samples::{ClipRef, clip_refs, clip_rotation_deg};
use ronet_data::sequence::is_part_of;
use ronet_data::toml_merge::first_difference;
use ronet_data::{Dataset, Sequence, SplitSelection};
use ronet_eval::baselines::{BaselineConfig, Method, odometer};
use ronet_eval::{EvalOptions, Odometer, Protocol, SequenceInput, evaluate, score};
use ronet_model::ModelConfig;
use ronet_model::config::FeatureScaling;

use crate::config::TrainConfig;
use crate::error::{Result, TrainError};

/// Everything the loop needs, prepared once.
pub(crate) struct Setup {
    pub(crate) model_config: ModelConfig,
    pub(crate) train: Dataset,
    pub(crate) validation: Dataset,
    /// Training sequences scored in inference mode at every validation (the curves' training fit).
    pub(crate) fit: Dataset,
    pub(crate) clips: Vec<ClipRef>,
    /// Sampling odds of the clips (`training.turn_weight_per_deg`); `None` = uniform.
    pub(crate) clip_weights: Option<Vec<f64>>,
    pub(crate) protocol: Protocol,
    /// Where the data's sequences were split (gaps, jumps, frames the crop empties), for the log.
    pub(crate) cuts: Vec<String>,
}

pub(crate) fn setup(config: &TrainConfig, config_path: &Path) -> Result<Setup> {
    let mut model_config = config.model_config(config_path)?;
    let preprocess = model_config.preprocess(&config.crop);
    let (set, validation) = config.data.load(&config.crop, SplitSelection::Validation)?;
    let cuts = set.cuts.iter().map(|c| c.to_string()).collect();
    let train = config.data.training(&set)?;
    let clips = clip_refs(
        &train,
        config.training.clip_len,
        config.augment.sequence_flip,
    );
    if clips.is_empty() {
        return Err(TrainError::Config {
            path: config_path.into(),
            message: format!(
                "no clip of {} pairs fits in the training sequences of {}",
                config.training.clip_len,
                config.data.root.display()
            ),
        });
    }
    let per_deg = config.training.turn_weight_per_deg;
    let clip_weights = (per_deg > 0.0).then(|| {
        clips
            .iter()
            .map(|clip| 1.0 + per_deg * clip_rotation_deg(&train, clip))
            .collect()
    });
    let fit = fit_sequences(&train, config.validation.fit.as_deref(), &config.data.root)?;
    let protocol = Protocol::preset(config.validation.protocol);
    // Checked now, not after the first epoch: the metric needs segments of its shortest length.
    for (key, sequences) in [("data.validation", &validation), ("validation.fit", &fit)] {
        if !sequences.is_empty() && !has_segments(sequences, &protocol)? {
            return Err(TrainError::Config {
                path: config_path.into(),
                message: format!(
                    "{key}: {} shorter than the protocol's shortest segment ({} m), so the metric has nothing to score; choose longer sequences",
                    sequences
                        .iter()
                        .map(|s| s.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", "),
                    protocol
                        .segment_lengths_m
                        .iter()
                        .copied()
                        .fold(f64::INFINITY, f64::min)
                ),
            });
        }
    }
    let train = Dataset::new(train, preprocess.clone())?;
    if config.training.normalize_features {
        model_config.feature_scaling = Some(feature_scaling(&train, config)?);
    }
    Ok(Setup {
        model_config,
        clip_weights,
        train,
        validation: Dataset::new(validation, preprocess.clone())?,
        fit: Dataset::new(fit, preprocess)?,
        clips,
        protocol,
        cuts,
    })
}

/// Whether the protocol finds a segment in `sequences` (their ground truth scored against itself).
fn has_segments(sequences: &[Sequence], protocol: &Protocol) -> Result<bool> {
    let inputs: Vec<SequenceInput<'_>> = sequences
        .iter()
        .map(|s| SequenceInput {
            name: &s.name,
            gt: &s.poses,
            est: &s.poses,
        })
        .collect();
    let report = score(&inputs, protocol, &EvalOptions::default())?;
    Ok(report.mean.t_rel.is_some())
}

/// `validation.fit`: the named training sequences (every part of one split at a gap counts), or the
/// first two when absent.
fn fit_sequences(
    train: &[Sequence],
    names: Option<&[String]>,
    root: &Path,
) -> Result<Vec<Sequence>> {
    let Some(names) = names else {
        return Ok(train.iter().take(2).cloned().collect());
    };
    for name in names {
        if !train.iter().any(|s| is_part_of(&s.name, name)) {
            let known: Vec<&str> = train.iter().map(|s| s.name.as_str()).collect();
            return Err(ronet_data::DataError::InvalidArgument {
                path: root.into(),
                message: format!(
                    "validation.fit names `{name}`, which is not a training sequence (those are: {})",
                    known.join(", ")
                ),
            }
            .into());
        }
    }
    Ok(train
        .iter()
        .filter(|s| names.iter().any(|n| is_part_of(&s.name, n)))
        .cloned()
        .collect())
}

/// A classical method's score on a set of sequences: a horizontal line of the learning curves.
#[derive(Debug, Clone, PartialEq)]
pub struct Level {
    /// `validation` or `fit`.
    pub set: String,
    pub method: String,
    pub t_rel: f64,
    pub r_rel: f64,
}

impl Level {
    pub const CSV_HEADER: &'static str = "set,method,t_rel,r_rel";

    pub fn csv(&self) -> String {
        format!(
            "{},{},{:.6},{:.6}",
            self.set, self.method, self.t_rel, self.r_rel
        )
    }
}

/// `validation.levels` run on the validation and fit sequences (same frames and crop as the
/// network), and the methods left out because a sequence lacks a field they need.
pub(crate) fn levels(setup: &Setup, config: &TrainConfig) -> Result<(Vec<Level>, Vec<String>)> {
    let baselines = BaselineConfig::default().with_mean_step_of(&setup.train.sequences);
    let mut odometers: Vec<Box<dyn Odometer>> = Vec::new();
    let mut skipped = Vec::new();
    for method in config
        .validation
        .levels
        .iter()
        .filter_map(|n| Method::parse(n))
    {
        let odometer = odometer(method, &baselines)?;
        let all_have = |field| {
            setup
                .validation
                .sequences
                .iter()
                .chain(&setup.fit.sequences)
                .all(|s| s.fields.contains(field))
        };
        if odometer.required_fields().iter().all(all_have) {
            odometers.push(Box::new(odometer));
        } else {
            skipped.push(method);
        }
    }
    let protocol = Protocol::preset(config.validation.protocol);
    let crop = setup.validation.preprocess.crop_config();
    let mut levels = Vec::new();
    for (set, data) in [("validation", &setup.validation), ("fit", &setup.fit)] {
        if odometers.is_empty() || data.sequences.is_empty() {
            continue;
        }
        let (reports, _) = evaluate(&mut odometers, &data.sequences, &crop, &protocol)?;
        for r in reports {
            if let (Some(t_rel), Some(r_rel)) = (r.report.mean.t_rel, r.report.mean.r_rel) {
                levels.push(Level {
                    set: set.into(),
                    method: r.method,
                    t_rel,
                    r_rel,
                });
            }
        }
    }
    Ok((
        levels,
        skipped.iter().map(|m| m.name().to_owned()).collect(),
    ))
}

/// `training.normalize_features`: mean and standard deviation of each feature over every valid
/// point of the training frames (cropped and sampled as the network sees them); a velocity that the
/// sequence flip negates keeps shift 0 and is scaled by its RMS, so a flipped clip stays the exact
/// negation.
pub fn feature_scaling(train: &Dataset, config: &TrainConfig) -> Result<Vec<FeatureScaling>> {
    let features = &train.preprocess.features;
    let f = features.len();
    let frames: Vec<(usize, usize)> = train
        .sequences
        .iter()
        .enumerate()
        .flat_map(|(s, seq)| (0..seq.len()).map(move |k| (s, k)))
        .collect();
    // Per feature: count, sum, sum of squares (f64, summed in frame order: reproducible).
    let moments = frames
        .par_iter()
        .map(|&(s, k)| {
            let frame = train.frame(s, k, None)?;
            let mut m = vec![[0.0f64; 3]; f];
            for row in frame
                .features
                .chunks_exact(f.max(1))
                .take(frame.valid_points)
            {
                for (acc, &v) in m.iter_mut().zip(row) {
                    let v = f64::from(v);
                    acc[0] += 1.0;
                    acc[1] += v;
                    acc[2] += v * v;
                }
            }
            Ok(m)
        })
        .collect::<ronet_data::Result<Vec<_>>>()?;
    Ok((0..f)
        .map(|i| {
            let [n, sum, squares] = moments.iter().fold([0.0; 3], |a, m| {
                [a[0] + m[i][0], a[1] + m[i][1], a[2] + m[i][2]]
            });
            let negated_by_flip = config.augment.sequence_flip && features[i].is_velocity();
            let n = n.max(1.0); // no points at all: shift 0, scale 1
            let mean = sum / n;
            let shift = if negated_by_flip { 0.0 } else { mean };
            // RMS about the shift: E[(v − shift)²].
            let spread = (squares / n - 2.0 * shift * mean + shift * shift)
                .max(0.0)
                .sqrt();
            FeatureScaling {
                shift: shift as f32,
                scale: if spread > 1e-6 { spread as f32 } else { 1.0 },
            }
        })
        .collect())
}

/// The run's length: steps per epoch, the planned steps and their learning rates.
pub(crate) struct Plan {
    pub(crate) steps_per_epoch: usize,
    pub(crate) planned: usize,
    pub(crate) summed_lr: f64,
    /// The step by which half of the summed rate is spent.
    pub(crate) half_spent: usize,
}

impl Plan {
    pub(crate) fn new(config: &TrainConfig, clips: usize) -> Plan {
        let t = &config.training;
        let all = clips.div_ceil(t.batch_clips);
        let steps_per_epoch = if t.max_steps_per_epoch > 0 {
            all.min(t.max_steps_per_epoch)
        } else {
            all
        };
        let planned = config.planned_steps(steps_per_epoch);
        let rates: Vec<f64> = config.learning_rates(planned, steps_per_epoch).collect();
        let total: f64 = rates.iter().sum();
        let summed_lr = config.optimizer_steps_per_batch() as f64 * total;
        let half_spent = rates
            .iter()
            .scan(0.0, |spent, rate| {
                *spent += rate;
                Some(*spent)
            })
            .position(|spent| spent >= 0.5 * total)
            .map_or(planned, |step| step + 1);
        Plan {
            steps_per_epoch,
            planned,
            summed_lr,
            half_spent,
        }
    }

    pub(crate) fn line(&self, config: &TrainConfig) -> String {
        let (t, o) = (&config.training, &config.optimizer);
        let warmup = match o.warmup_steps {
            0 => String::new(),
            n => format!(" after {n} warm-up steps"),
        };
        let time_bound = if t.max_minutes > 0.0 {
            format!(", at most {} min of training", t.max_minutes)
        } else {
            String::new()
        };
        format!(
            "plan: {} steps ({} epochs of {}), {}; {} schedule from lr {:.2e}{}, summed lr {:.4} (half of it spent by step {}), {} weight decay {}{}",
            self.planned,
            t.epochs,
            self.steps_per_epoch,
            t.training_loop.describe(t),
            o.schedule,
            o.lr,
            warmup,
            self.summed_lr,
            self.half_spent,
            o.weight_decay_mode,
            o.weight_decay,
            time_bound
        )
    }
}

/// The model config a warm start trains: the run's, with the checkpoint's input scaling (the
/// weights were learnt with it). Refuses a checkpoint whose network differs, naming the first key.
pub(crate) fn init_compatible(
    ckpt: &Path,
    theirs: &ronet_model::ModelConfig,
    ours: &ronet_model::ModelConfig,
) -> Result<ronet_model::ModelConfig> {
    let refuse = |key: String, detail: String| TrainError::IncompatibleInit {
        ckpt: ckpt.into(),
        key,
        detail,
    };
    match (&theirs.feature_scaling, &ours.feature_scaling) {
        (Some(_), None) => {
            return Err(refuse(
                "feature_scaling".into(),
                "the checkpoint's inputs are scaled and this run's are not (set training.normalize_features = true)".into(),
            ));
        }
        (None, Some(_)) => {
            return Err(refuse(
                "feature_scaling".into(),
                "this run scales its inputs and the checkpoint's were not (set training.normalize_features = false)".into(),
            ));
        }
        _ => {}
    }
    let mut merged = ours.clone();
    merged.feature_scaling = theirs.feature_scaling.clone();
    let table = |c: &ronet_model::ModelConfig| -> toml::Table {
        toml::from_str(&c.to_toml()).expect("a model config parses")
    };
    if let Some((key, a, b)) = first_difference(&table(theirs), &table(&merged)) {
        return Err(refuse(key, format!("the checkpoint has {a}, this run {b}")));
    }
    Ok(merged)
}
