//! The explicit map from the authors' tensor names to ronet's parameter paths, module by module,
//! and the tensors their forward never reads.

use std::collections::BTreeMap;

use super::Rule;
use crate::config::ModelConfig;

/// The authors' tensors that their forward never reads (the parity fixture's manifest lists the
/// same), ignored on purpose: the SubFold `encoder.generate_anchor` (84 230 parameters), the
/// BatchNorms of the CAM weight nets (built with `bn=False`), `weightnet2/3`, the weight nets inside
/// the aggregation's `PointNetFeaturePropagation`, `a_x`/`a_q`, and BatchNorm step counters.
pub fn is_unused(name: &str) -> bool {
    name == "a_x"
        || name == "a_q"
        || name.ends_with(".num_batches_tracked")
        || name.starts_with("encoder.generate_anchor.")
        || (name.starts_with("fc_layer.weightnet") && name.contains(".mlp_bns."))
        || name.starts_with("fc_layer.weightnet2.")
        || name.starts_with("fc_layer.weightnet3.")
        || name.starts_with("fc_layer.propagation.weightnet.")
        || name.starts_with("fc_layer.propagation_.weightnet.")
}

/// ronet parameter path → rule, for a network of `config` ([`ModelConfig::authors_code`] sizes).
pub fn weight_map(config: &ModelConfig) -> BTreeMap<String, Rule> {
    let mut m = WeightMap::default();
    m.set_abstraction("backbone", "mse_layer", &config.backbone);
    m.completion();
    m.registration_and_aggregation(config);
    m.set_abstraction(
        "propagation.set_abstraction",
        "mse_layer2",
        &config.propagation.set_abstraction,
    );
    m.clip_window(config);
    m.heads(config);
    m.put("loss_weights.w_t".into(), Rule::Copy("w_x".into()));
    m.put("loss_weights.w_q".into(), Rule::Copy("w_q".into()));
    m.0
}

/// The map being built: one method per kind of layer (ours, theirs), one per module.
#[derive(Default)]
struct WeightMap(BTreeMap<String, Rule>);

impl WeightMap {
    fn put(&mut self, ours: String, rule: Rule) {
        self.0.insert(ours, rule);
    }

    /// A BatchNorm of ronet's ChannelNorm from PyTorch's, optionally absorbing a conv bias.
    fn norm(&mut self, ours: &str, theirs: &str, bias: Option<&str>) {
        self.put(
            format!("{ours}.gamma"),
            Rule::Copy(format!("{theirs}.weight")),
        );
        self.put(format!("{ours}.beta"), Rule::Copy(format!("{theirs}.bias")));
        self.put(
            format!("{ours}.running_var"),
            Rule::Copy(format!("{theirs}.running_var")),
        );
        let mean = format!("{theirs}.running_mean");
        let rule = match bias {
            Some(bias) => Rule::MeanMinusBias {
                mean,
                bias: bias.into(),
            },
            None => Rule::Copy(mean),
        };
        self.put(format!("{ours}.running_mean"), rule);
    }

    fn layer_norm(&mut self, ours: &str, theirs: &str) {
        self.put(
            format!("{ours}.gamma"),
            Rule::Copy(format!("{theirs}.weight")),
        );
        self.put(format!("{ours}.beta"), Rule::Copy(format!("{theirs}.bias")));
    }

    /// A linear layer from a weight of `kernel` trailing axes ([`Rule::Linear`]).
    fn linear(&mut self, ours: &str, theirs: &str, kernel: usize, bias: bool) {
        self.put(
            format!("{ours}.weight"),
            Rule::Linear(format!("{theirs}.weight"), kernel),
        );
        if bias {
            self.put(format!("{ours}.bias"), Rule::Copy(format!("{theirs}.bias")));
        }
    }

    /// PointNet shared MLP: 1×1 convs without bias, each followed by a BatchNorm.
    fn point_mlp(&mut self, ours: &str, convs: &str, bns: &str, layers: usize) {
        for l in 0..layers {
            self.linear(
                &format!("{ours}.linears.{l}"),
                &format!("{convs}.{l}"),
                2,
                false,
            );
            self.norm(&format!("{ours}.norms.{l}"), &format!("{bns}.{l}"), None);
        }
    }

    fn mlp(&mut self, ours: &str, theirs: &str, layers: usize) {
        for l in 0..layers {
            self.linear(
                &format!("{ours}.linears.{l}"),
                &format!("{theirs}.{l}"),
                2,
                true,
            );
        }
    }

    fn mamba(&mut self, ours: &str, theirs: &str) {
        self.linear(
            &format!("{ours}.in_proj"),
            &format!("{theirs}.in_proj"),
            0,
            false,
        );
        self.put(
            format!("{ours}.conv_weight"),
            Rule::Depthwise(format!("{theirs}.conv1d.weight")),
        );
        self.put(
            format!("{ours}.conv_bias"),
            Rule::Copy(format!("{theirs}.conv1d.bias")),
        );
        self.linear(
            &format!("{ours}.x_proj"),
            &format!("{theirs}.x_proj"),
            0,
            false,
        );
        self.linear(
            &format!("{ours}.dt_proj"),
            &format!("{theirs}.dt_proj"),
            0,
            true,
        );
        self.put(
            format!("{ours}.a_log"),
            Rule::Copy(format!("{theirs}.A_log")),
        );
        self.put(format!("{ours}.d_skip"), Rule::Copy(format!("{theirs}.D")));
        self.linear(
            &format!("{ours}.out_proj"),
            &format!("{theirs}.out_proj"),
            0,
            false,
        );
    }

    fn set_abstraction(
        &mut self,
        ours: &str,
        theirs: &str,
        sa: &crate::config::SetAbstractionConfig,
    ) {
        for i in 0..sa.scales.len() {
            let (o, t) = (
                format!("{ours}.branches.{i}"),
                format!("{theirs}.ms_ls.{i}"),
            );
            self.point_mlp(
                &format!("{o}.group_mlp"),
                &format!("{t}.mlp_convs"),
                &format!("{t}.mlp_bns"),
                sa.group_mlp.len(),
            );
            self.point_mlp(
                &format!("{o}.point_mlp"),
                &format!("{t}.mlp2_convs"),
                &format!("{t}.mlp2_bns"),
                sa.point_mlp.len(),
            );
        }
    }

    fn completion(&mut self) {
        self.layer_norm("completion.norm_q", "encoder.norm_q");
        self.layer_norm("completion.norm_k", "encoder.norm_k");
        self.linear("completion.w_q", "encoder.attn.q_map", 0, false);
        self.linear("completion.w_k", "encoder.attn.k_map", 0, false);
    }

    /// CAM: Q1 → Q2 (the code's point-to-patch volume) and R1 → R2 (keypoint-to-keypoint), each
    /// registration with its aggregation.
    fn registration_and_aggregation(&mut self, config: &ModelConfig) {
        let layers = config.registration.mlp.len();
        for (ours, convs, weights, affine, blocks, propagation) in [
            (
                "dense",
                "mlp_convs",
                "weightnet1",
                "",
                "blocks",
                "propagation",
            ),
            (
                "large",
                "mlp_convs0",
                "weightnet0",
                "_",
                "blocks_",
                "propagation_",
            ),
        ] {
            let reg = format!("registration_{ours}");
            self.mlp(&format!("{reg}.mlp"), &format!("fc_layer.{convs}"), layers);
            self.mlp(
                &format!("{reg}.distance_weights"),
                &format!("fc_layer.{weights}.mlp_convs"),
                3,
            );
            self.mlp(
                &format!("{reg}.feature_weights"),
                &format!("fc_layer.{weights}_feat.mlp_convs"),
                3,
            );
            self.put(
                format!("{reg}.affine_scale"),
                Rule::Flatten(format!("fc_layer.affine_alpha{affine}")),
            );
            self.put(
                format!("{reg}.affine_shift"),
                Rule::Flatten(format!("fc_layer.affine_beta{affine}")),
            );
            self.put(
                format!("{reg}.beta"),
                Rule::OneMinus("fc_layer.alph".into()),
            );

            let agg = format!("aggregation_{ours}");
            self.layer_norm(
                &format!("{agg}.norm"),
                &format!("fc_layer.{blocks}.layers.0.norm"),
            );
            self.mamba(
                &format!("{agg}.mamba"),
                &format!("fc_layer.{blocks}.layers.0.mixer"),
            );
            self.layer_norm(
                &format!("{agg}.norm_out"),
                &format!("fc_layer.{blocks}.norm_f"),
            );
            let prop = format!("fc_layer.{propagation}");
            self.linear(
                &format!("{agg}.mlp.linears.0"),
                &format!("{prop}.mlp_convs.0"),
                1,
                false,
            );
            let bias = format!("{prop}.mlp_convs.0.bias");
            self.norm(
                &format!("{agg}.mlp.norms.0"),
                &format!("{prop}.mlp_bns.0"),
                Some(&bias),
            );
        }
    }

    fn clip_window(&mut self, config: &ModelConfig) {
        for i in 0..config.clip_window.blocks {
            let (o, t) = (format!("clip_window.ssm_blocks.{i}"), format!("attn.{i}"));
            self.layer_norm(&format!("{o}.norm"), &format!("{t}.attn.norm"));
            self.mamba(&format!("{o}.ssm"), &format!("{t}.attn.mamba"));
            self.layer_norm(&format!("{o}.ffn.norm"), &format!("{t}.norm2"));
            self.linear(&format!("{o}.ffn.up"), &format!("{t}.mlp.fc1"), 0, true);
            self.linear(&format!("{o}.ffn.down"), &format!("{t}.mlp.fc2"), 0, true);
        }
    }

    fn heads(&mut self, config: &ModelConfig) {
        let head_layers = config.head.hidden.len() + 1;
        for (ours, theirs) in [("rotation", "mp_q"), ("translation", "mp_t")] {
            for l in 0..head_layers {
                self.linear(
                    &format!("head.{ours}.linears.{l}"),
                    &format!("{theirs}.{l}.composed_module.0"),
                    1,
                    true,
                );
            }
        }
    }
}
