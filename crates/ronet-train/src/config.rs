//! The experiment config: one complete TOML file per experiment (`configs/*.toml`). Every section is
//! required, unknown keys are refused, and the resolved form (the model preset expanded, overrides
//! applied) is written into the run directory as `config.toml`.

use std::path::Path;

use burn::optim::AdamConfig;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::grad_clipping::GradientClippingConfig;
use ronet_data::{AugmentConfig, CropConfig, DataConfig, PreprocessConfig};
use ronet_eval::Preset;
use ronet_model::ModelConfig;
use ronet_model::loss::TranslationNorm;
use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError};

/// A whole experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Seeds the parameter initialisation, the clip order and every augmentation draw.
    pub seed: u64,
    pub data: DataConfig,
    pub crop: CropConfig,
    pub model: ModelSection,
    pub augment: AugmentConfig,
    pub optimizer: OptimizerConfig,
    pub training: TrainingConfig,
    pub validation: ValidationConfig,
}

/// `[model]`: a preset, and keys of its config to change (any key of `configs/model/*.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSection {
    pub preset: String,
    #[serde(default)]
    pub overrides: toml::Table,
}

/// `[optimizer]`: Adam with weight decay (coupled, as PyTorch's `Adam(weight_decay=…)` the authors
/// use) and a learning rate multiplied by `lr_decay` after every epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimizerConfig {
    pub lr: f64,
    pub lr_decay: f64,
    pub weight_decay: f64,
    pub beta_1: f64,
    pub beta_2: f64,
    pub epsilon: f64,
    /// Clip the gradient norm of each parameter to this (0 = off).
    pub grad_clip_norm: f64,
}

/// `[training]`: how long and how much per step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingConfig {
    pub epochs: usize,
    /// Clips per optimiser step.
    pub batch_clips: usize,
    /// Pairs per clip (L).
    pub clip_len: usize,
    pub translation_norm: TranslationNorm,
    /// Stop after this many steps per epoch (0 = every clip).
    pub max_steps_per_epoch: usize,
    /// Stop training after this many minutes of training (0 = no bound); the run then validates,
    /// keeps its best and last checkpoints and ends normally.
    pub max_minutes: f64,
    /// Also write the resumable `last/` checkpoint every this many steps (0 = at epoch ends only).
    pub checkpoint_every_steps: usize,
    /// Draw each epoch's clips with odds `1 + turn_weight_per_deg × (the clip's mean rotation per
    /// pair in degrees)` instead of uniformly (0, the default); with `max_steps_per_epoch` an epoch
    /// then sees the turns more often than the straight stretches that make most of a drive.
    #[serde(default)]
    pub turn_weight_per_deg: f64,
}

/// `[validation]`: the real metric on the validation sequences after every `every_epochs` epochs
/// (and after the last); the best checkpoint minimises `t_rel + r_rel` (m/m + deg/m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidationConfig {
    pub every_epochs: usize,
    /// Pairs per forward batch in validation.
    pub batch_pairs: usize,
    pub protocol: Preset,
}

impl TrainConfig {
    /// Reads and checks a config file; errors name the file.
    pub fn read(path: &Path) -> Result<TrainConfig> {
        let text = std::fs::read_to_string(path).map_err(|error| TrainError::Io {
            path: path.into(),
            error,
        })?;
        let config = Self::parse(&text, path)?;
        Ok(config)
    }

    pub fn parse(text: &str, path: &Path) -> Result<TrainConfig> {
        let config: TrainConfig = toml::from_str(text).map_err(|e| TrainError::Config {
            path: path.into(),
            message: e.to_string(),
        })?;
        config.check().map_err(|message| TrainError::Config {
            path: path.into(),
            message,
        })?;
        config.model_config(path)?;
        Ok(config)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("train config serialises")
    }

    fn check(&self) -> std::result::Result<(), String> {
        let t = &self.training;
        let o = &self.optimizer;
        let checks = [
            (t.epochs > 0, "training.epochs must be at least 1"),
            (t.batch_clips > 0, "training.batch_clips must be at least 1"),
            (t.clip_len > 0, "training.clip_len must be at least 1"),
            (t.max_minutes >= 0.0, "training.max_minutes must be >= 0"),
            (
                t.turn_weight_per_deg >= 0.0 && t.turn_weight_per_deg.is_finite(),
                "training.turn_weight_per_deg must be >= 0",
            ),
            (o.lr > 0.0 && o.lr.is_finite(), "optimizer.lr must be > 0"),
            (
                o.lr_decay > 0.0 && o.lr_decay <= 1.0,
                "optimizer.lr_decay must be in (0, 1]",
            ),
            (o.weight_decay >= 0.0, "optimizer.weight_decay must be >= 0"),
            (
                o.grad_clip_norm >= 0.0,
                "optimizer.grad_clip_norm must be >= 0",
            ),
            (
                self.validation.every_epochs > 0,
                "validation.every_epochs must be at least 1",
            ),
            (
                self.validation.batch_pairs > 0,
                "validation.batch_pairs must be at least 1",
            ),
            (
                !self.data.validation.is_empty(),
                "data.validation must name at least one sequence (model selection never uses the test split)",
            ),
        ];
        match checks.iter().find(|(ok, _)| !ok) {
            Some((_, message)) => Err((*message).to_owned()),
            None => Ok(()),
        }
    }

    /// The model: the preset's config with `[model.overrides]` merged in, validated.
    pub fn model_config(&self, origin: &Path) -> Result<ModelConfig> {
        let config_error = |message: String| TrainError::Config {
            path: origin.into(),
            message,
        };
        let preset = ModelConfig::preset(&self.model.preset)
            .map_err(|e| config_error(format!("[model] preset: {e}")))?;
        let mut table: toml::Table =
            toml::from_str(&preset.to_toml()).expect("a preset's TOML parses");
        merge(&mut table, &self.model.overrides);
        let text = toml::to_string(&table).expect("a merged table serialises");
        ModelConfig::from_toml(&text, &format!("{} [model.overrides]", origin.display()))
            .map_err(|e| config_error(e.to_string()))
    }

    /// The preprocessing: the crop of `[crop]` with the model's point count and features.
    pub fn preprocess(&self, model: &ModelConfig) -> PreprocessConfig {
        self.crop.preprocess(model.num_points, &model.features)
    }

    /// Adam as configured.
    pub fn adam(&self) -> AdamConfig {
        let o = &self.optimizer;
        let mut adam = AdamConfig::new()
            .with_beta_1(o.beta_1 as f32)
            .with_beta_2(o.beta_2 as f32)
            .with_epsilon(o.epsilon as f32);
        if o.weight_decay > 0.0 {
            adam = adam.with_weight_decay(Some(WeightDecayConfig::new(o.weight_decay as f32)));
        }
        if o.grad_clip_norm > 0.0 {
            adam = adam
                .with_grad_clipping(Some(GradientClippingConfig::Norm(o.grad_clip_norm as f32)));
        }
        adam
    }

    /// The learning rate of `epoch` (0-based).
    pub fn learning_rate(&self, epoch: usize) -> f64 {
        self.optimizer.lr * self.optimizer.lr_decay.powi(epoch as i32)
    }
}

/// Recursively merges `over` into `base` (tables merge key by key, anything else replaces).
fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (key, value) in over {
        match (base.get_mut(key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(key.clone(), value.clone());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_merge_into_nested_tables() {
        let mut base: toml::Table = toml::from_str("a = 1\n[t]\nx = 1\ny = 2\n").unwrap();
        let over: toml::Table = toml::from_str("[t]\ny = 3\n").unwrap();
        merge(&mut base, &over);
        assert_eq!(base["a"].as_integer(), Some(1));
        assert_eq!(base["t"]["x"].as_integer(), Some(1));
        assert_eq!(base["t"]["y"].as_integer(), Some(3));
    }
}
