//! LCM, local completion (paper §III-B, docs/architecture.md §3.2): M anchors by FPS, each with a
//! ball neighbourhood; a feature offset `Δf` and a coordinate offset predicted by attention across
//! the anchors generate M new points beside the N raw ones.
//!
//! Paper: `Δf_i = MLP(f_i − f̄_i)` (code: `f̄_i − f_i`, switch `feature_mlp`). Offset
//! `Δx̂_i = x̄_i − x_i` (code's sign). Attention `A = softmax((LN(Δf) W_q)(LN(f) W_k)ᵀ / √d)` over
//! the M anchors with value row i = anchor i's own offset (the code's `.view` scrambles the rows; we
//! do not). New points `{s_i + A·ΔX̂, f_i + Δf_i}`; gradients flow into their coordinates.

use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::softmax;
use serde::{Deserialize, Serialize};

use super::layers::{Activation, Mlp};
use crate::choices::{CodeQuirks, Grouping};
use crate::ops::{
    ball_query, farthest_point_sample, farthest_point_sample_skipping_origin, gather_groups,
    gather_points,
};

/// LCM, local completion (docs/architecture.md §3.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CompletionConfig {
    /// `false` = LCM off (ablation A1/A6): Q is the N raw points.
    pub enabled: bool,
    /// Anchors M (FPS from the N points).
    pub anchors: usize,
    pub radius_m: f32,
    pub k: usize,
    /// Paper: `Δf = MLP(f − f̄)`; `false` = the authors' code, `Δf = f̄ − f` (no MLP).
    pub feature_mlp: bool,
}

#[derive(Module, Debug)]
pub struct Completion {
    feature_mlp: Option<Mlp>,
    norm_q: LayerNorm,
    norm_k: LayerNorm,
    w_q: Linear,
    w_k: Linear,
    anchors: usize,
    radius_m: f32,
    k: usize,
    #[module(skip)]
    grouping: Grouping,
    #[module(skip)]
    pub(crate) quirks: CodeQuirks,
}

impl CompletionConfig {
    /// `channels` = C, the backbone's per-point width.
    pub fn init(
        &self,
        channels: usize,
        grouping: Grouping,
        quirks: CodeQuirks,
        device: &Device,
    ) -> Completion {
        let feature_mlp = self.feature_mlp.then(|| {
            Mlp::new(
                channels,
                &[channels, channels],
                Activation::Relu,
                false,
                device,
            )
        });
        Completion {
            feature_mlp,
            norm_q: LayerNormConfig::new(channels).init(device),
            norm_k: LayerNormConfig::new(channels).init(device),
            w_q: LinearConfig::new(channels, channels)
                .with_bias(false)
                .init(device),
            w_k: LinearConfig::new(channels, channels)
                .with_bias(false)
                .init(device),
            anchors: self.anchors,
            radius_m: self.radius_m,
            k: self.k,
            grouping,
            quirks,
        }
    }
}

impl Completion {
    /// Returns Q = the raw points followed by the M new ones.
    ///
    /// # Shapes
    /// - `xyz`: `[B, N, 3]`, `features`: `[B, N, C]`
    /// - output: `([B, N + M, 3], [B, N + M, C])`
    pub fn forward(&self, xyz: Tensor<3>, features: Tensor<3>) -> (Tensor<3>, Tensor<3>) {
        let [batch, n, channels] = features.dims();
        assert_eq!(
            xyz.dims(),
            [batch, n, 3],
            "local completion: xyz [B, N, 3] beside [B, N, C]"
        );
        let m = self.anchors;
        let anchor_idx = if self.quirks.fps_skips_origin {
            farthest_point_sample_skipping_origin(xyz.clone(), m)
        } else {
            farthest_point_sample(xyz.clone(), m)
        }; // [B, M]
        let s = gather_points(xyz.clone(), anchor_idx.clone()); // [B, M, 3]
        let f = gather_points(features.clone(), anchor_idx); // [B, M, C]
        let group_idx = ball_query(xyz.clone(), s.clone(), self.radius_m, self.k, self.grouping); // [B, M, K]
        let group_xyz = gather_groups(xyz.clone(), group_idx.clone()); // [B, M, K, 3]
        let group_f = gather_groups(features.clone(), group_idx); // [B, M, K, C]
        let f_bar = group_f.max_dim(2).reshape([batch, m, channels]);
        let delta_f = match &self.feature_mlp {
            Some(mlp) => mlp.forward(f.clone() - f_bar),
            None => f_bar - f.clone(),
        };
        let x_bar = group_xyz.mean_dim(2).reshape([batch, m, 3]);
        let offsets = x_bar - s.clone(); // [B, M, 3]
        let values = if self.quirks.lcm_value_layout {
            // The code hands the offsets over channel-first, [B, 3, M], and reads them with
            // `.view(B, M, 1, 3)`: value row r is elements 3r..3r+2 of [dx_0.., dy_0.., dz_0..].
            offsets.swap_dims(1, 2).reshape([batch, m, 3])
        } else {
            offsets
        };
        let query = self.w_q.forward(self.norm_q.forward(delta_f.clone()));
        let key = self.w_k.forward(self.norm_k.forward(f.clone()));
        let scores = query.matmul(key.swap_dims(1, 2)) / (channels as f64).sqrt(); // [B, M, M]
        let delta_x = softmax(scores, 2).matmul(values); // [B, M, 3]
        let new_xyz = s + delta_x;
        let new_f = f + delta_f;
        (
            Tensor::cat(vec![xyz, new_xyz], 1),
            Tensor::cat(vec![features, new_f], 1),
        )
    }
}
