//! `ronet-model train-step`: the authors' training on a checkpoint of their network (`ronet-model
//! import --pytorch`), its quantities written under their tensor names and in their layouts, so
//! that they can be set beside what their code computes (`../shared/parity/train` is such a
//! record; docs/authors-code.md, "Training").
//!
//! * Pair: one step of `clip_util_odm.train_one_epoch_seq` (j = 0, no history) — the forward with
//!   batch statistics, `RadarOdmLoss` (translation as their per-component L1), backward, one
//!   `Adam(lr 1e-3, betas (0.9, 0.999), eps 1e-8, weight_decay 1e-4)` step with the decay added to
//!   the gradient. Writes `loss.npy` (1,), `loss_q.npy`, `loss_x.npy` (), the train-mode outputs
//!   `odm_q.npy` (1, 4) and `odm_t.npy` (1, 3), `grads/<name>.npy` for
//!   every parameter with a gradient and `after/<name>.npy` for every parameter after the step.
//! * Clip: their loop over one clip of 5 pairs from a fresh optimizer
//!   ([`crate::training::authors_clip_steps`]); writes `steps.json` (per step j: `loss`, `loss_q`,
//!   `loss_x`) and `after/`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::optim::AdamConfig;
use burn::optim::decay::WeightDecayConfig;
use burn::prelude::*;
use nalgebra::Matrix4;
use ronet_data::Field;
use ronet_data::geometry::Pose;

use crate::batch::PairBatch;
use crate::checkpoint;
use crate::config::ModelConfig;
use crate::error::ModelError;
use crate::import::{Quantity, to_authors};
use crate::loss::{PoseTargets, TranslationNorm};
use crate::npy::{self, Array, NpyError};
use crate::training::Trainee;
use crate::training::{NonFiniteStep, StepLoss, authors_clip_steps, gradients, named_gradients};

/// The authors' optimizer settings (`main_odm.train`, `configs.yaml`).
pub const AUTHORS_LR: f64 = 1e-3;
pub const AUTHORS_WEIGHT_DECAY: f32 = 1e-4;

/// Pairs in the authors' training clip.
pub const CLIP_PAIRS: usize = 5;

#[derive(Debug, thiserror::Error)]
pub enum TrainStepError {
    #[error(transparent)]
    Checkpoint(#[from] ModelError),
    #[error(transparent)]
    Npy(#[from] NpyError),
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    #[error(
        "{path}: not the authors' network (preset `{preset}`; `{key}` differs: {detail}); train-step \
         runs a checkpoint of `ronet-model import --pytorch`"
    )]
    NotAuthorsNetwork {
        path: PathBuf,
        preset: String,
        key: String,
        detail: String,
    },
    #[error("{0} exists and is not empty; not writing into it (choose another --out)")]
    OutNotEmpty(PathBuf),
    #[error("writing {path}: {message}")]
    Write { path: PathBuf, message: String },
    #[error("the loss is not finite: {0}")]
    NonFinite(#[from] NonFiniteStep),
}

type Result<T> = std::result::Result<T, TrainStepError>;

/// What a train-step run computed.
#[derive(Debug, Clone)]
pub struct TrainStepReport {
    /// One loss per optimizer step (one in pair mode).
    pub steps: Vec<StepLoss>,
    /// Files written, relative to the output directory.
    pub files: usize,
}

/// The authors' optimizer: Adam with coupled weight decay (L2 added to the gradient).
pub fn authors_optimizer() -> burn::optim::ModuleOptimizer {
    AdamConfig::new()
        .with_beta_1(0.9)
        .with_beta_2(0.999)
        .with_epsilon(1e-8)
        .with_weight_decay(Some(WeightDecayConfig::new(AUTHORS_WEIGHT_DECAY)))
        .init()
}

/// Loads `ckpt` (a checkpoint directory or its `model.bpk`, with the loss weights the import
/// wrote beside it) on `device`, refusing any network but the authors'
/// ([`ModelConfig::authors_code`]): the names written are theirs.
pub fn load_authors_network(ckpt: &Path, device: &Device) -> Result<Trainee> {
    let weights = checkpoint::weights_path(ckpt);
    let trainee = checkpoint::load_trainee(&weights, device)?;
    let model = &trainee.network;
    let table = |c: &ModelConfig| -> toml::Table {
        toml::from_str(&c.to_toml()).expect("a model config parses")
    };
    let authors = ModelConfig::authors_code();
    if let Some((key, ours, theirs)) =
        ronet_data::toml_merge::first_difference(&table(model.config()), &table(&authors))
    {
        return Err(TrainStepError::NotAuthorsNetwork {
            path: weights,
            preset: model.config().preset.clone(),
            key,
            detail: format!("{ours} here, {theirs} in the authors' network"),
        });
    }
    Ok(trainee)
}

/// Runs the pair step (`clip = false`) or the clip loop on the network of `ckpt` with the inputs
/// of `inputs`, and writes the results under `out` (created; refused when it holds anything).
pub fn run(
    ckpt: &Path,
    inputs: &Path,
    out: &Path,
    clip: bool,
    device: &Device,
) -> Result<TrainStepReport> {
    let device = device.clone().autodiff();
    let trainee = load_authors_network(ckpt, &device)?;
    if std::fs::read_dir(out).is_ok_and(|mut entries| entries.next().is_some()) {
        return Err(TrainStepError::OutNotEmpty(out.into()));
    }
    let config = trainee.network.config().clone();
    let mut files = BTreeMap::new();
    let mut optim = authors_optimizer();
    let (trainee, steps) = if clip {
        let (batch, targets) = read_clip(inputs, &config, &device)?;
        let (trainee, steps) = authors_clip_steps(
            trainee,
            &mut optim,
            AUTHORS_LR,
            &batch,
            &targets,
            CLIP_PAIRS,
            TranslationNorm::L1,
        )?;
        files.insert("steps.json".to_string(), steps_json(&steps).into_bytes());
        (trainee, steps)
    } else {
        let (batch, targets) = read_pair(inputs, &config, &device)?;
        let output = trainee.network.forward_clips(&batch, 1);
        files.insert(
            "odm_q.npy".into(),
            npy::tensor_bytes(output.rotation.clone()),
        );
        files.insert(
            "odm_t.npy".into(),
            npy::tensor_bytes(output.translation.clone()),
        );
        let parts = trainee
            .loss_weights
            .loss(&output, &targets, TranslationNorm::L1);
        let loss = StepLoss::of(&parts);
        if !loss.total.is_finite() {
            return Err(NonFiniteStep {
                step: 0,
                loss: loss.total,
            }
            .into());
        }
        let grads = gradients(&trainee, &parts);
        let named = to_authors(
            &config,
            &named_gradients(&trainee, &grads),
            Quantity::Gradient,
        );
        for (name, g) in named {
            files.insert(
                format!("grads/{name}.npy"),
                npy::to_bytes(&g.shape, &g.values),
            );
        }
        files.insert("loss.npy".into(), npy::to_bytes(&[1], &[loss.total]));
        files.insert("loss_q.npy".into(), npy::to_bytes(&[], &[loss.rotation]));
        files.insert("loss_x.npy".into(), npy::to_bytes(&[], &[loss.translation]));
        (optim.step(AUTHORS_LR, trainee, grads), vec![loss])
    };
    let values = crate::training::named_values(&trainee);
    for (name, v) in to_authors(&config, &values, Quantity::Value) {
        if !name.contains("running_") {
            files.insert(
                format!("after/{name}.npy"),
                npy::to_bytes(&v.shape, &v.values),
            );
        }
    }
    write_all(out, &files)?;
    Ok(TrainStepReport {
        steps,
        files: files.len(),
    })
}

fn write_all(out: &Path, files: &BTreeMap<String, Vec<u8>>) -> Result<()> {
    for (name, bytes) in files {
        let path = out.join(name);
        let fail = |message: String| TrainStepError::Write {
            path: path.clone(),
            message,
        };
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| fail(e.to_string()))?;
        }
        ronet_data::output::write_atomic(&path, bytes).map_err(|e| fail(e.to_string()))?;
    }
    Ok(())
}

/// `steps.json`: `{"steps": [{"j", "loss", "loss_q", "loss_x"}, …]}` (the losses are finite).
fn steps_json(steps: &[StepLoss]) -> String {
    let rows: Vec<String> = steps
        .iter()
        .enumerate()
        .map(|(j, s)| {
            format!(
                "  {{\"j\": {j}, \"loss\": {}, \"loss_q\": {}, \"loss_x\": {}}}",
                s.total, s.rotation, s.translation
            )
        })
        .collect();
    format!("{{\"steps\": [\n{}\n]}}\n", rows.join(",\n"))
}

/// A float array of `shape` from `dir/name`, each value finite.
fn read_array(dir: &Path, name: &str, shape: &[usize]) -> Result<(PathBuf, Array)> {
    let path = dir.join(name);
    let array = Array::read(&path)?;
    if array.shape != shape {
        return Err(TrainStepError::Input {
            path,
            message: format!("shape {:?}, expected {shape:?}", array.shape),
        });
    }
    Ok((path, array))
}

/// `dir/name`: channel-first frames ([`npy::read_channels_first`]).
fn read_frames(
    dir: &Path,
    name: &str,
    frames: usize,
    fields: &[Field],
    n: usize,
    device: &Device,
) -> Result<Tensor<3>> {
    Ok(npy::read_channels_first(
        &dir.join(name),
        frames,
        fields,
        n,
        device,
    )?)
}

/// `gt_trans.npy`: `count` rigid transforms `[count, 4, 4]` (frame 2 from frame 1 of each pair).
fn read_transforms(dir: &Path, count: usize) -> Result<Vec<Pose>> {
    let (path, array) = read_array(dir, "gt_trans.npy", &[count, 4, 4])?;
    let mut poses = Vec::with_capacity(count);
    for (k, m) in array.values.chunks(16).enumerate() {
        let pose = Matrix4::from_row_slice(&m.iter().map(|&v| f64::from(v)).collect::<Vec<_>>());
        let r = pose.fixed_view::<3, 3>(0, 0).into_owned();
        let orthonormal = (r.transpose() * r - nalgebra::Matrix3::identity())
            .abs()
            .max()
            < 1e-4
            && (r.determinant() - 1.0).abs() < 1e-4;
        let last_row = [pose[(3, 0)], pose[(3, 1)], pose[(3, 2)], pose[(3, 3)]];
        if !m.iter().all(|v| v.is_finite()) || !orthonormal || last_row != [0.0, 0.0, 0.0, 1.0] {
            return Err(TrainStepError::Input {
                path,
                message: format!("matrix {k} is not a rigid transform [R t; 0 0 0 1]"),
            });
        }
        poses.push(pose);
    }
    Ok(poses)
}

/// The pair inputs: `pc1 pc2 ft1 ft2` (1, C, N) and `gt_trans` (1, 4, 4).
fn read_pair(
    dir: &Path,
    config: &ModelConfig,
    device: &Device,
) -> Result<(PairBatch, PoseTargets)> {
    let n = config.num_points;
    let xyz = [Field::X, Field::Y, Field::Z];
    let batch = PairBatch {
        source_xyz: read_frames(dir, "pc1.npy", 1, &xyz, n, device)?,
        target_xyz: read_frames(dir, "pc2.npy", 1, &xyz, n, device)?,
        source_features: read_frames(dir, "ft1.npy", 1, &config.features, n, device)?,
        target_features: read_frames(dir, "ft2.npy", 1, &config.features, n, device)?,
        source_valid: Tensor::ones([1, n], device),
    };
    let targets = PoseTargets::from_poses(&read_transforms(dir, 1)?, device);
    Ok((batch, targets))
}

/// The clip inputs: `frames_pc frames_ft` (6, C, N) and `gt_trans` (5, 4, 4): pair j is frame j
/// to frame j + 1.
fn read_clip(
    dir: &Path,
    config: &ModelConfig,
    device: &Device,
) -> Result<(PairBatch, PoseTargets)> {
    let (n, frames) = (config.num_points, CLIP_PAIRS + 1);
    let xyz = [Field::X, Field::Y, Field::Z];
    let pc = read_frames(dir, "frames_pc.npy", frames, &xyz, n, device)?;
    let ft = read_frames(dir, "frames_ft.npy", frames, &config.features, n, device)?;
    let batch = PairBatch {
        source_xyz: pc.clone().narrow(0, 0, CLIP_PAIRS),
        source_features: ft.clone().narrow(0, 0, CLIP_PAIRS),
        target_xyz: pc.narrow(0, 1, CLIP_PAIRS),
        target_features: ft.narrow(0, 1, CLIP_PAIRS),
        source_valid: Tensor::ones([CLIP_PAIRS, n], device),
    };
    let targets = PoseTargets::from_poses(&read_transforms(dir, CLIP_PAIRS)?, device);
    Ok((batch, targets))
}
