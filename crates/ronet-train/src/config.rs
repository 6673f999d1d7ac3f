//! The experiment config: one complete TOML file per experiment (`configs/*.toml`). Every section is
//! required, unknown keys are refused, and the resolved form (the model preset expanded, overrides
//! applied) is written into the run directory as `config.toml`.

use std::path::Path;

use burn::optim::decay::WeightDecayConfig;
use burn::optim::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamConfig, AdamWConfig, ModuleOptimizer};
use ronet_data::ranges::Ranges;
use ronet_data::toml_merge::merge;
use ronet_data::{AugmentConfig, CropConfig, DataConfig};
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
    /// `[synth]` (optional): the simulated tree `data.root` is, which the quickstart generates
    /// when the root is absent or from another simulator version.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub synth: Option<ronet_data::synth::SynthOptions>,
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
/// use, or decoupled: AdamW) and a learning-rate schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimizerConfig {
    /// The peak learning rate (after any warm-up).
    pub lr: f64,
    /// `exponential-per-epoch`: the rate is multiplied by this after every epoch (ignored by
    /// `cosine`).
    pub lr_decay: f64,
    /// Absent = `exponential-per-epoch` (the paper's).
    #[serde(default)]
    pub schedule: Schedule,
    /// The rate rises linearly over the first this many steps (0 = none).
    #[serde(default)]
    pub warmup_steps: usize,
    pub weight_decay: f64,
    /// `coupled` (absent; the paper's: L2 added to the gradient, so Adam rescales it) or
    /// `decoupled` (AdamW: the weights shrink by `lr × weight_decay` per step).
    #[serde(default)]
    pub weight_decay_mode: WeightDecayMode,
    pub beta_1: f64,
    pub beta_2: f64,
    pub epsilon: f64,
    /// Clip the gradient norm of each parameter to this (0 = off).
    pub grad_clip_norm: f64,
}

/// The learning rate over the run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Schedule {
    /// `lr × lr_decay^epoch` (the paper: 0.9 per epoch of its ~860 steps).
    #[default]
    ExponentialPerEpoch,
    /// Half a cosine from `lr` to 0 over the planned steps (`training.epochs` × the steps per
    /// epoch), after the warm-up; per step.
    Cosine,
}

impl std::fmt::Display for Schedule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Schedule::ExponentialPerEpoch => "exponential-per-epoch",
            Schedule::Cosine => "cosine",
        })
    }
}

/// How weight decay enters the update.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WeightDecayMode {
    #[default]
    Coupled,
    Decoupled,
}

impl std::fmt::Display for WeightDecayMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            WeightDecayMode::Coupled => "coupled",
            WeightDecayMode::Decoupled => "decoupled",
        })
    }
}

/// `[training]`: how long and how much per step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingConfig {
    pub epochs: usize,
    /// Clips per optimizer step.
    pub batch_clips: usize,
    /// Pairs per clip (L).
    pub clip_len: usize,
    /// How a batch of clips trains (absent: `clip-window`).
    #[serde(
        default,
        rename = "loop",
        skip_serializing_if = "TrainingLoop::is_clip_window"
    )]
    pub training_loop: TrainingLoop,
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
    /// Scale every input feature to zero mean and unit variance over the training split's frames
    /// (velocities, which the sequence flip negates, keep a zero shift and are scaled by their
    /// RMS); the numbers go into the model config (`feature_scaling`), so the checkpoint carries
    /// them. Absent = raw values (the paper's).
    #[serde(default)]
    pub normalize_features: bool,
    /// Start from this checkpoint's weights (`ronet-train --init-from`) with a fresh optimizer and
    /// schedule; its model config must be the run's (its feature scaling is kept). Absent = a
    /// fresh initialisation from `seed`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_from: Option<std::path::PathBuf>,
    /// The training pairs the `init_from` weights have already seen (the learning curves' x axis
    /// starts there); 0 without a warm start.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub init_pairs_seen: usize,
}

/// `training.loop`: what one step of a batch of clips is (docs/training.md, "Two training loops").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrainingLoop {
    /// ronet's: one optimizer step on the loss of every pair of the clips, the gradient flowing
    /// through each clip's window into the states of its earlier pairs.
    #[default]
    ClipWindow,
    /// The authors' (`clip_util_odm.train_one_epoch_seq`): `clip_len` optimizer steps, step j on
    /// pair j of every clip, the window's earlier states held as constants (detached).
    Authors,
}

impl TrainingLoop {
    fn is_clip_window(&self) -> bool {
        *self == TrainingLoop::ClipWindow
    }

    /// One line for the plan and `--summary`.
    pub fn describe(self, t: &TrainingConfig) -> String {
        match self {
            TrainingLoop::ClipWindow => format!(
                "clip-window loop: 1 optimizer step per batch of {} clips of {} pairs, the gradient through each clip's window",
                t.batch_clips, t.clip_len
            ),
            TrainingLoop::Authors => format!(
                "authors' loop: {} optimizer steps per batch of {} clips, step j on pair j of every clip, the window's earlier states detached",
                t.clip_len, t.batch_clips
            ),
        }
    }
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

fn is_default_levels(levels: &Vec<String>) -> bool {
    *levels == default_levels()
}

/// The classical methods whose levels the learning curves draw, unless `validation.levels` says.
fn default_levels() -> Vec<String> {
    ["icp-po2po", "kiss", "doppler-icp"]
        .map(String::from)
        .to_vec()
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
    /// Training sequences scored like the validation ones at every validation, in inference mode
    /// on the same frames each time: the learning curves' training fit. Absent = the first two
    /// training sequences; `[]` = none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit: Option<Vec<String>>,
    /// Classical methods (ronet-eval's names) run once at the start on the validation and fit
    /// sequences: the learning curves' horizontal levels. Methods that need v_r are left out on data
    /// without it.
    #[serde(default = "default_levels", skip_serializing_if = "is_default_levels")]
    pub levels: Vec<String>,
}

impl TrainConfig {
    /// Reads and checks a config file; errors name the file.
    pub fn read(path: &Path) -> Result<TrainConfig> {
        Self::read_with(path, &[])
    }

    /// Reads a config file and applies `--set` overrides (`section.key=value`, the value in TOML
    /// syntax, a bare word taken as a string), each checked like a key of the file.
    pub fn read_with(path: &Path, overrides: &[String]) -> Result<TrainConfig> {
        let text = std::fs::read_to_string(path).map_err(|error| TrainError::io(path, error))?;
        if overrides.is_empty() {
            return Self::parse(&text, path);
        }
        let config_error = |message: String| TrainError::Config {
            path: path.into(),
            message,
        };
        let mut table: toml::Table =
            toml::from_str(&text).map_err(|e| config_error(e.to_string()))?;
        for assignment in overrides {
            set_key(&mut table, assignment)
                .map_err(|message| config_error(format!("--set {assignment}: {message}")))?;
        }
        let text = toml::to_string(&table).expect("a table serialises");
        Self::parse(&text, path)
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

    /// Every numeric key in its range, all problems at once.
    fn check(&self) -> std::result::Result<(), String> {
        let (t, o, v) = (&self.training, &self.optimizer, &self.validation);
        let mut r = Ranges::new();
        self.crop.check_ranges("crop", &mut r);
        self.augment.check_ranges("augment", &mut r);
        r.positive("optimizer.lr", o.lr);
        r.above_zero_up_to("optimizer.lr_decay", o.lr_decay, 1.0);
        r.non_negative("optimizer.weight_decay", o.weight_decay);
        r.within("optimizer.beta_1", o.beta_1, 0.0, 1.0, false);
        r.within("optimizer.beta_2", o.beta_2, 0.0, 1.0, false);
        r.positive("optimizer.epsilon", o.epsilon);
        r.non_negative("optimizer.grad_clip_norm", o.grad_clip_norm);
        r.at_least("training.epochs", t.epochs, 1);
        r.at_least("training.batch_clips", t.batch_clips, 1);
        r.at_least("training.clip_len", t.clip_len, 1);
        r.non_negative("training.max_minutes", t.max_minutes);
        r.non_negative("training.turn_weight_per_deg", t.turn_weight_per_deg);
        r.at_least("validation.every_epochs", v.every_epochs, 1);
        r.at_least("validation.batch_pairs", v.batch_pairs, 1);
        for name in &v.levels {
            r.relation(
                ronet_eval::baselines::Method::parse(name).is_some(),
                format!(
                    "validation.levels: unknown method `{name}` (known: {})",
                    ronet_eval::baselines::Method::known_names()
                ),
            );
        }
        r.relation(
            t.init_pairs_seen == 0 || t.init_from.is_some(),
            "training.init_pairs_seen counts the pairs of training.init_from's weights; it needs training.init_from".into(),
        );
        r.relation(
            !self.data.validation.is_empty(),
            "data.validation must name at least one sequence (model selection never uses the test split)"
                .into(),
        );
        r.finish()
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

    /// The optimizer as configured: Adam with coupled weight decay, or AdamW.
    pub fn optimizer(&self) -> ModuleOptimizer {
        let o = &self.optimizer;
        let clipping = (o.grad_clip_norm > 0.0)
            .then_some(GradientClippingConfig::Norm(o.grad_clip_norm as f32));
        match o.weight_decay_mode {
            WeightDecayMode::Coupled => {
                let decay =
                    (o.weight_decay > 0.0).then(|| WeightDecayConfig::new(o.weight_decay as f32));
                AdamConfig::new()
                    .with_beta_1(o.beta_1 as f32)
                    .with_beta_2(o.beta_2 as f32)
                    .with_epsilon(o.epsilon as f32)
                    .with_weight_decay(decay)
                    .with_grad_clipping(clipping)
                    .init()
            }
            WeightDecayMode::Decoupled => AdamWConfig::new()
                .with_beta_1(o.beta_1 as f32)
                .with_beta_2(o.beta_2 as f32)
                .with_epsilon(o.epsilon as f32)
                .with_weight_decay(o.weight_decay as f32)
                .with_grad_clipping(clipping)
                .init(),
        }
    }

    /// The learning rate of step `global_step` (0-based) in `epoch` (0-based), with
    /// `steps_per_epoch` steps in a full epoch.
    pub fn learning_rate(&self, epoch: usize, global_step: usize, steps_per_epoch: usize) -> f64 {
        let o = &self.optimizer;
        let warmup = if global_step < o.warmup_steps {
            (global_step + 1) as f64 / o.warmup_steps as f64
        } else {
            1.0
        };
        let decayed = match o.schedule {
            Schedule::ExponentialPerEpoch => o.lr_decay.powi(epoch as i32),
            Schedule::Cosine => {
                let total = self.planned_steps(steps_per_epoch);
                let span = total.saturating_sub(o.warmup_steps).max(1);
                let t = global_step.saturating_sub(o.warmup_steps).min(span) as f64 / span as f64;
                0.5 * (1.0 + (std::f64::consts::PI * t).cos())
            }
        };
        o.lr * warmup * decayed
    }

    /// `training.epochs` full epochs.
    pub fn planned_steps(&self, steps_per_epoch: usize) -> usize {
        self.training.epochs * steps_per_epoch
    }

    /// The learning rates of the first `steps` steps of a run without time stops.
    pub fn learning_rates(
        &self,
        steps: usize,
        steps_per_epoch: usize,
    ) -> impl Iterator<Item = f64> + '_ {
        (0..steps).map(move |g| self.learning_rate(g / steps_per_epoch.max(1), g, steps_per_epoch))
    }

    /// Optimizer steps per step of a batch of clips: `clip_len` with the authors' loop, else 1.
    pub fn optimizer_steps_per_batch(&self) -> usize {
        match self.training.training_loop {
            TrainingLoop::ClipWindow => 1,
            TrainingLoop::Authors => self.training.clip_len,
        }
    }

    /// Their sum over every optimizer step (the authors' loop takes `clip_len` at each rate): what
    /// a schedule has to spend (compare runs on it; more steps on a spent schedule add nothing).
    pub fn summed_learning_rate(&self, steps: usize, steps_per_epoch: usize) -> f64 {
        let per_batch = self.optimizer_steps_per_batch() as f64;
        per_batch * self.learning_rates(steps, steps_per_epoch).sum::<f64>()
    }
}

/// `a.b.c=value`: sets (or adds) key `c` of table `a.b`; the value is parsed as TOML, a bare word
/// that is not TOML as a string.
fn set_key(table: &mut toml::Table, assignment: &str) -> std::result::Result<(), String> {
    let (path, value) = assignment
        .split_once('=')
        .ok_or("expected KEY=VALUE, e.g. optimizer.schedule=cosine")?;
    let keys: Vec<&str> = path.trim().split('.').collect();
    if keys.iter().any(|k| k.is_empty()) {
        return Err(format!("`{path}` is not a key path"));
    }
    let value = value.trim();
    let value = toml::from_str::<toml::Table>(&format!("v = {value}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(value.to_owned()));
    let (last, parents) = keys.split_last().expect("at least one key");
    let mut current = table;
    for key in parents {
        let entry = current
            .entry(key.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        current = match entry {
            toml::Value::Table(t) => t,
            _ => return Err(format!("`{key}` is not a table")),
        };
    }
    current.insert(last.to_string(), value);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_assigns_typed_values_and_bare_words() {
        let mut t: toml::Table = toml::from_str("[o]\nlr = 1.0\n").unwrap();
        set_key(&mut t, "o.lr=0.5").unwrap();
        set_key(&mut t, "o.schedule=cosine").unwrap();
        set_key(&mut t, "model.overrides.head.rotation_residual_scale = 1.0").unwrap();
        assert_eq!(t["o"]["lr"].as_float(), Some(0.5));
        assert_eq!(t["o"]["schedule"].as_str(), Some("cosine"));
        assert_eq!(
            t["model"]["overrides"]["head"]["rotation_residual_scale"].as_float(),
            Some(1.0)
        );
        assert!(set_key(&mut t, "o.lr.x=1").is_err());
        assert!(set_key(&mut t, "o.lr").is_err());
    }

    fn synth() -> TrainConfig {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/synth.toml");
        TrainConfig::read(&path).unwrap()
    }

    #[test]
    fn exponential_schedule_decays_per_epoch_and_sums_as_a_geometric_series() {
        let mut config = synth();
        config.optimizer.schedule = Schedule::ExponentialPerEpoch;
        config.optimizer.warmup_steps = 0;
        let o = &config.optimizer;
        assert_eq!(config.learning_rate(0, 0, 50), o.lr);
        assert_eq!(config.learning_rate(0, 49, 50), o.lr);
        assert!((config.learning_rate(2, 100, 50) - o.lr * o.lr_decay.powi(2)).abs() < 1e-15);
        // 23 whole epochs of 50 steps: 50 lr (1 - d^23) / (1 - d).
        let expected = 50.0 * o.lr * (1.0 - o.lr_decay.powi(23)) / (1.0 - o.lr_decay);
        assert!((config.summed_learning_rate(1150, 50) - expected).abs() < 1e-9);
    }

    #[test]
    fn cosine_schedule_warms_up_then_falls_to_zero_over_the_planned_steps() {
        let mut config = synth();
        config.optimizer.schedule = Schedule::Cosine;
        config.optimizer.warmup_steps = 10;
        config.training.epochs = 4;
        let lr = config.optimizer.lr;
        let at = |g: usize| config.learning_rate(g / 50, g, 50);
        assert!((at(0) - lr / 10.0).abs() < 1e-15);
        assert!((at(9) - lr).abs() < 1e-15);
        assert!((at(10) - lr).abs() < 1e-15);
        assert!((at(105) - lr / 2.0).abs() < 1e-12, "{}", at(105));
        assert!(at(199) < lr * 1e-3);
        assert!(at(150) < at(100) && at(100) < at(50));
        // Warm-up (5.5 lr) plus half of the 190 cosine steps (95 lr), give or take one step.
        let sum = config.summed_learning_rate(200, 50);
        assert!((sum / lr - 100.5).abs() < 1.0, "{}", sum / lr);
    }
}
