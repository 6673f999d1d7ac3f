//! The model configuration: every size of docs/architecture.md §3 and every ablation switch, with
//! the `paper`, `small` and `tiny` presets. A checkpoint stores the resolved config as TOML beside
//! its weights, so inference rebuilds the exact network.

use ronet_data::cloud::Field;
use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result};

/// The complete network configuration (serialised as `model.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Which preset this config started from (`paper`, `small`, `tiny`, or a custom name).
    pub preset: String,
    /// Points per frame after preprocessing (N).
    pub num_points: usize,
    /// Per-point input features, in order (default `[v_r, rcs]`); empty = geometry only.
    pub features: Vec<Field>,
    /// The normalization in every PointNet MLP (backbone, propagation, aggregation read-out);
    /// absent = `batch`.
    #[serde(default)]
    pub norm: NormKind,
    /// Which K points every ball query returns (backbone, LCM, propagation); absent = `nearest`.
    #[serde(default)]
    pub grouping: Grouping,
    /// `(shift, scale)` per input feature: the network sees `(f − shift) / scale`. Computed from
    /// the training split by `ronet-train` (`training.normalize_features`) and stored here, so a
    /// checkpoint carries it; absent = the raw values (the paper and the authors' code).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feature_scaling: Option<Vec<FeatureScaling>>,
    pub backbone: SetAbstractionConfig,
    pub completion: CompletionConfig,
    /// Large-scale points W sampled from Q for hierarchical matching; `0` = hierarchy off (B1/B3).
    pub large_scale_points: usize,
    pub registration: RegistrationConfig,
    pub aggregation: AggregationConfig,
    pub propagation: PropagationConfig,
    pub clip_window: ClipWindowConfig,
    pub head: PoseHeadConfig,
    /// `authors-code`: reproduce the authors' released code where ronet deliberately differs
    /// (set by `ronet-model import`; docs/authors-code.md lists each difference); absent = ronet's.
    #[serde(default, skip_serializing_if = "Compat::is_ronet")]
    pub compat: Compat,
}

pub use crate::choices::{CodeQuirks, Compat, Grouping, NormKind};

/// Affine scaling of one input feature: the network sees `(f − shift) / scale`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureScaling {
    pub shift: f32,
    pub scale: f32,
}

// Each module's config lives beside its module; re-exported here, where the model config gathers them.
pub use crate::modules::aggregation::AggregationConfig;
pub use crate::modules::clip_window::{ClipWindowConfig, ClipWindowMode, WindowKind};
pub use crate::modules::completion::CompletionConfig;
pub use crate::modules::mamba::MambaSizes;
pub use crate::modules::pose_head::PoseHeadConfig;
pub use crate::modules::propagation::PropagationConfig;
pub use crate::modules::registration::RegistrationConfig;
pub use crate::modules::set_abstraction::{Scale, SetAbstractionConfig};

impl ModelConfig {
    /// The preset of this name.
    pub fn preset(name: &str) -> Result<ModelConfig> {
        match name {
            "paper" => Ok(Self::paper()),
            "small" => Ok(Self::small()),
            "tiny" => Ok(Self::tiny()),
            "authors-code" => Ok(Self::authors_code()),
            _ => Err(ModelError::UnknownPreset(name.to_string())),
        }
    }

    /// docs/architecture.md §3 sizes (~15.5 M parameters, ~71 GFLOP per pair):
    /// `configs/model/paper.toml`.
    pub fn paper() -> ModelConfig {
        embedded_preset("paper", include_str!("../../../configs/model/paper.toml"))
    }

    /// The `paper` sizes as the authors' code builds and runs them (what `ronet-model import`
    /// produces): input features `[v_r, RCS, RCS]` raw, pointnet2's ball query (`first`), LCM
    /// `Δf = f̄ − f` without an MLP, and [`Compat::AuthorsCode`].
    pub fn authors_code() -> ModelConfig {
        let mut c = Self::paper();
        c.preset = "authors-code".into();
        c.features = vec![Field::Vr, Field::Rcs, Field::Rcs];
        c.grouping = Grouping::First;
        c.norm = NormKind::Batch;
        c.completion.feature_mlp = false;
        c.compat = Compat::AuthorsCode;
        c
    }

    /// Quarter widths (~1.2 M parameters, ~3.2 nominal GFLOP per pair): trains on a 2-core CPU;
    /// `configs/model/small.toml`.
    pub fn small() -> ModelConfig {
        embedded_preset("small", include_str!("../../../configs/model/small.toml"))
    }

    /// ~66 k parameters, 48 points: for tests; `configs/model/tiny.toml`.
    pub fn tiny() -> ModelConfig {
        embedded_preset("tiny", include_str!("../../../configs/model/tiny.toml"))
    }

    /// The preprocessing of this model's input: the crop of `crop` with the model's point count and
    /// features (the one place the two meet; training and `ronet-eval --ckpt` both call it).
    pub fn preprocess(&self, crop: &ronet_data::CropConfig) -> ronet_data::PreprocessConfig {
        crop.preprocess(self.num_points, &self.features)
    }

    /// Backbone channels per point, C.
    pub fn local_channels(&self) -> usize {
        self.backbone.out_channels()
    }

    /// Per-point channels after the frame context is appended, 2C.
    pub fn frame_channels(&self) -> usize {
        2 * self.local_channels()
    }

    /// Points of Q: N raw plus M completion points when LCM is on.
    pub fn dense_points(&self) -> usize {
        self.num_points
            + if self.completion.enabled {
                self.completion.anchors
            } else {
                0
            }
    }

    /// Points carried into propagation and pooling: Q, plus W with the hierarchy on.
    pub fn matched_points(&self) -> usize {
        self.dense_points() + self.large_scale_points
    }

    /// Size of the state g_t (the propagation output, or the registration embedding without it).
    pub fn state_channels(&self) -> usize {
        if self.propagation.enabled {
            self.propagation.set_abstraction.out_channels()
        } else {
            self.registration.out_channels()
        }
    }

    /// Checks every size that would otherwise fail deep inside a forward pass.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: String| Err(ModelError::InvalidConfig(what));
        if self.num_points < 2 {
            return bad(format!(
                "num_points is {}, need at least 2",
                self.num_points
            ));
        }
        let sa = [
            ("backbone", &self.backbone),
            ("propagation", &self.propagation.set_abstraction),
        ];
        for (name, sa) in sa {
            if sa.scales.is_empty() || sa.group_mlp.is_empty() {
                return bad(format!(
                    "{name}: needs at least one scale and one group_mlp width"
                ));
            }
            if sa
                .scales
                .iter()
                .any(|s| s.k == 0 || s.radius_m.is_nan() || s.radius_m <= 0.0)
            {
                return bad(format!("{name}: every scale needs k >= 1 and radius_m > 0"));
            }
        }
        if let Some(scaling) = &self.feature_scaling {
            if scaling.len() != self.features.len() {
                return bad(format!(
                    "feature_scaling has {} entries for {} features",
                    scaling.len(),
                    self.features.len()
                ));
            }
            if scaling
                .iter()
                .any(|s| !(s.shift.is_finite() && s.scale.is_finite() && s.scale > 0.0))
            {
                return bad("feature_scaling needs finite shifts and finite scales > 0".into());
            }
        }
        let completion = &self.completion;
        if completion.enabled && (completion.anchors == 0 || completion.anchors > self.num_points) {
            return bad(format!(
                "completion.anchors is {}, need 1..={} (num_points)",
                completion.anchors, self.num_points
            ));
        }
        if self.large_scale_points > self.dense_points() {
            return bad(format!(
                "large_scale_points is {}, more than the {} points of Q",
                self.large_scale_points,
                self.dense_points()
            ));
        }
        if self.registration.mlp.is_empty() || self.registration.k == 0 {
            return bad("registration needs k >= 1 and at least one mlp width".into());
        }
        let smallest = if self.large_scale_points > 0 {
            self.large_scale_points
        } else {
            self.dense_points()
        };
        if self.aggregation.enabled && self.aggregation.k + 1 > smallest {
            return bad(format!(
                "aggregation.k is {}, but the smallest matched set has {smallest} points",
                self.aggregation.k
            ));
        }
        let window = &self.clip_window;
        if window.length == 0 {
            return bad("clip_window.length must be at least 1".into());
        }
        if self.compat == Compat::AuthorsCode && window.window != WindowKind::Clip {
            return bad(
                "compat = \"authors-code\" needs clip_window.window = \"clip\" (the code has no other)"
                    .into(),
            );
        }
        self.check_ranges().map_err(ModelError::InvalidConfig)?;
        if window.mode == ClipWindowMode::CrossAttention
            && !self
                .state_channels()
                .is_multiple_of(window.attention_heads.max(1))
        {
            return bad(format!(
                "clip_window.attention_heads ({}) must divide the state size {}",
                window.attention_heads,
                self.state_channels()
            ));
        }
        Ok(())
    }

    /// The numeric keys that [`Self::validate`]'s structural checks leave open, each in its range.
    fn check_ranges(&self) -> std::result::Result<(), String> {
        use ronet_data::ranges::Ranges;
        let mut r = Ranges::new();
        let widths = [
            ("backbone.group_mlp", &self.backbone.group_mlp),
            ("backbone.point_mlp", &self.backbone.point_mlp),
            ("registration.mlp", &self.registration.mlp),
            (
                "propagation.set_abstraction.group_mlp",
                &self.propagation.set_abstraction.group_mlp,
            ),
            (
                "propagation.set_abstraction.point_mlp",
                &self.propagation.set_abstraction.point_mlp,
            ),
            ("head.hidden", &self.head.hidden),
        ];
        for (key, widths) in widths {
            r.relation(
                widths.iter().all(|&w| w >= 1),
                format!("`{key}` = {widths:?}: every width must be at least 1"),
            );
        }
        for (key, sa) in [
            ("backbone", &self.backbone),
            (
                "propagation.set_abstraction",
                &self.propagation.set_abstraction,
            ),
        ] {
            for (i, scale) in sa.scales.iter().enumerate() {
                r.positive(
                    &format!("{key}.scales[{i}].radius_m"),
                    scale.radius_m as f64,
                );
            }
        }
        r.positive("completion.radius_m", self.completion.radius_m as f64);
        r.at_least("completion.k", self.completion.k, 1);
        r.at_least(
            "registration.weight_hidden",
            self.registration.weight_hidden,
            1,
        );
        r.positive(
            "aggregation.weight_eps_m",
            self.aggregation.weight_eps_m as f64,
        );
        for (key, m) in [
            ("aggregation.mamba", &self.aggregation.mamba),
            ("clip_window.mamba", &self.clip_window.mamba),
        ] {
            r.at_least(&format!("{key}.d_state"), m.d_state, 1);
            r.at_least(&format!("{key}.d_conv"), m.d_conv, 1);
            r.at_least(&format!("{key}.expand"), m.expand, 1);
        }
        r.at_least("clip_window.ffn_ratio", self.clip_window.ffn_ratio, 1);
        r.at_least(
            "clip_window.attention_heads",
            self.clip_window.attention_heads,
            1,
        );
        r.non_negative(
            "head.rotation_residual_scale",
            self.head.rotation_residual_scale,
        );
        r.finish()
    }

    /// Parses a `model.toml` text; `origin` names the file in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<ModelConfig> {
        let config: ModelConfig = toml::from_str(text).map_err(|e| ModelError::ConfigParse {
            path: origin.into(),
            message: e.to_string(),
        })?;
        config.validate().map_err(|e| ModelError::ConfigParse {
            path: origin.into(),
            message: e.to_string(),
        })?;
        Ok(config)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a model config always serialises")
    }
}

/// A preset from its file in `configs/model/`, embedded at build time: the files are the one
/// source of the presets' sizes (a malformed file fails every test that builds a model).
fn embedded_preset(name: &str, text: &str) -> ModelConfig {
    ModelConfig::from_toml(text, &format!("configs/model/{name}.toml"))
        .unwrap_or_else(|e| panic!("the embedded preset does not parse: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_round_trip_through_toml() {
        for name in ["paper", "small", "tiny"] {
            let config = ModelConfig::preset(name).unwrap();
            config.validate().unwrap();
            let back = ModelConfig::from_toml(&config.to_toml(), "test").unwrap();
            assert_eq!(back, config, "{name}");
        }
    }

    #[test]
    fn paper_sizes_follow_the_architecture() {
        let c = ModelConfig::paper();
        assert_eq!(c.local_channels(), 256);
        assert_eq!(c.frame_channels(), 512);
        assert_eq!(c.dense_points(), 320);
        assert_eq!(c.matched_points(), 384);
        assert_eq!(c.state_channels(), 256);
    }

    #[test]
    fn rejects_unknown_keys_and_bad_sizes() {
        let mut text = ModelConfig::tiny().to_toml();
        text.push_str("\nbogus = 1\n");
        let err = ModelConfig::from_toml(&text, "m.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("m.toml") && err.contains("bogus"), "{err}");
        let mut c = ModelConfig::tiny();
        c.large_scale_points = 1000;
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("large_scale_points")
        );
        assert!(ModelConfig::preset("huge").is_err());
    }

    /// Numeric keys out of range are refused at load, naming the file and key.
    #[test]
    fn values_out_of_range_name_the_file_and_key() {
        let text = ModelConfig::tiny().to_toml();
        for (from, to, key) in [
            (
                "weight_eps_m = 0.1",
                "weight_eps_m = -1.0",
                "aggregation.weight_eps_m",
            ),
            ("d_state = 4", "d_state = 0", "aggregation.mamba.d_state"),
            ("radius_m = 4.0", "radius_m = nan", "radius_m"),
        ] {
            let bad = text.replacen(from, to, 1);
            assert_ne!(bad, text, "{from}");
            let err = ModelConfig::from_toml(&bad, "m.toml")
                .unwrap_err()
                .to_string();
            assert!(err.contains("m.toml") && err.contains(key), "{key}: {err}");
        }
    }
}
