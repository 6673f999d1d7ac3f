//! The network's leaf choices, which the modules take and the model config composes: the
//! normalization of the PointNet MLPs, which neighbours a ball query returns, and whose behaviour
//! the network follows where ronet and the authors' code differ.

use serde::{Deserialize, Serialize};

/// Whose behaviour the network follows where ronet and the authors' code deliberately differ.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Compat {
    /// ronet's choices (each documented where it is made).
    #[default]
    Ronet,
    /// The authors' code (NEU-REAL/CAO-RONet @ 6e02682), for models imported from it: the LCM
    /// attention values in the code's `.view` layout; the aggregation over the K nearest including
    /// the point itself with normalized `1/(d² + 1e-8)` weights; COM skipped for the first state of
    /// a window and the window holding the refined states; FPS never picking a point at the origin
    /// ([`CodeQuirks`]).
    AuthorsCode,
}

impl Compat {
    pub fn is_ronet(&self) -> bool {
        *self == Compat::Ronet
    }

    /// The behaviours of the authors' code this mode switches on.
    pub fn quirks(self) -> CodeQuirks {
        let on = self == Compat::AuthorsCode;
        CodeQuirks {
            lcm_value_layout: on,
            aggregation_includes_self: on,
            aggregation_inverse_square: on,
            com_skips_first_state: on,
            com_keeps_refined: on,
            fps_skips_origin: on,
            norm_per_frame_side: on,
        }
    }
}

/// The authors' code's behaviours where ronet differs, one switch each ([`Compat::quirks`];
/// `CaoRonet::with_quirks` sets them one by one, to measure what each changes).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CodeQuirks {
    /// LCM attention values in the code's `.view(B, M, 1, 3)` layout of the `[B, 3, M]` offsets.
    pub lcm_value_layout: bool,
    /// CAM aggregation: the K nearest include the point itself.
    pub aggregation_includes_self: bool,
    /// CAM aggregation: weights `1/(d² + 1e-8)` instead of `1/(d + ε)` (both normalized).
    pub aggregation_inverse_square: bool,
    /// COM passes the first state of a window through unrefined.
    pub com_skips_first_state: bool,
    /// The COM window keeps the refined states instead of the raw ones.
    pub com_keeps_refined: bool,
    /// The network's FPS (LCM anchors, large-scale points) never picks a point at the origin
    /// (pointnet2's CUDA op).
    pub fps_skips_origin: bool,
    /// In training, the backbone's BatchNorm takes its statistics over the first frames of the
    /// pairs and over the second frames apart (the code runs it once per frame), not over both
    /// together. Inference uses the running statistics either way.
    pub norm_per_frame_side: bool,
}

impl CodeQuirks {
    /// Each switch by name, for tables.
    pub fn switches(&mut self) -> [(&'static str, &mut bool); 7] {
        [
            ("LCM value layout", &mut self.lcm_value_layout),
            (
                "aggregation includes the point",
                &mut self.aggregation_includes_self,
            ),
            (
                "aggregation 1/d² weights",
                &mut self.aggregation_inverse_square,
            ),
            (
                "COM skips a window's first state",
                &mut self.com_skips_first_state,
            ),
            (
                "COM window keeps refined states",
                &mut self.com_keeps_refined,
            ),
            ("FPS skips points at the origin", &mut self.fps_skips_origin),
            (
                "training: BatchNorm statistics per frame side",
                &mut self.norm_per_frame_side,
            ),
        ]
    }
}

/// The normalization layer of the PointNet MLPs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NormKind {
    /// BatchNorm: statistics over every frame and point of the batch in training, running
    /// statistics at inference (the paper and the authors' code).
    #[default]
    Batch,
    /// GroupNorm per frame: statistics over the frame's points (and neighbours) and a group of
    /// channels (8, 4, 2 or 1 groups, the largest that divides the width); the same in training
    /// and inference, and no frame's statistics depend on the rest of the batch.
    Group,
    /// LayerNorm per point over its channels.
    Layer,
}

/// Which neighbours a ball query returns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Grouping {
    /// The K nearest within the radius, padded with the nearest.
    #[default]
    Nearest,
    /// pointnet2's CUDA op (the authors' code): the first K in point order within the radius,
    /// padded with the first. Points arrive in FPS order, so the K spread over the whole ball.
    First,
}
