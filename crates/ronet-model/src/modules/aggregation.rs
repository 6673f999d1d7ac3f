//! CAM correlation aggregation (paper §III-C, Eq. 7–8; docs/architecture.md §3.6), per scale.
//!
//! The K nearest neighbours of each point within its own set (never the point itself) are ordered
//! by x, by y and by z; the three orders make a 3K-long sequence of embeddings run through one
//! Mamba block (`LN_f(e + Mamba(LN(e)))`, pre-LN, residual, final LN, as the code's `MixerModel`);
//! the outputs are averaged with normalized inverse-distance weights `w_ij ∝ 1/(‖x_i − x_ij‖ + ε)`
//! and `ê_i = MLP([e_i; Σ_j w_ij ê_ij])`. (The code includes the point itself three times with
//! 1/d² weights, so its aggregation collapses to a self read-out; we follow the paper's intent,
//! and the code only with `compat = "authors-code"`.)
//!
//! `LN` and `in_proj` act on each token alone, and every token is one of the set's embeddings, so
//! they run once per point and are gathered into the sequences (the same function, ~3K× cheaper).

use burn::nn::{LayerNorm, LayerNormConfig};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::layers::PointMlp;
use super::mamba::{Mamba, MambaConfig, MambaSizes};
use crate::choices::{CodeQuirks, NormKind};
use crate::ops::{gather_groups, knn, knn_excluding_self};

/// CAM correlation aggregation (docs/architecture.md §3.6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AggregationConfig {
    /// `false` = aggregation off (Tab. B4): the registration embeddings go on unchanged.
    pub enabled: bool,
    /// Self-neighbours K (the sequence is 3K long).
    pub k: usize,
    pub mamba: MambaSizes,
    /// ε of the inverse-distance weights `1 / (d + ε)`, in metres.
    pub weight_eps_m: f32,
}

#[derive(Module, Debug)]
pub struct Aggregation {
    norm: LayerNorm,
    mamba: Mamba,
    norm_out: LayerNorm,
    mlp: PointMlp,
    k: usize,
    weight_eps_m: f32,
    #[module(skip)]
    pub(crate) quirks: CodeQuirks,
}

impl AggregationConfig {
    /// `channels` = D_e, the registration embedding width.
    pub fn init(
        &self,
        channels: usize,
        norm: NormKind,
        quirks: CodeQuirks,
        device: &Device,
    ) -> Aggregation {
        Aggregation {
            norm: LayerNormConfig::new(channels).init(device),
            mamba: MambaConfig::new(channels, self.mamba).init(device),
            norm_out: LayerNormConfig::new(channels).init(device),
            mlp: PointMlp::new(2 * channels, &[channels], norm, device),
            k: self.k,
            weight_eps_m: self.weight_eps_m,
            quirks,
        }
    }
}

impl Aggregation {
    /// # Shapes
    /// - `xyz`: `[B, P, 3]`, `e`: `[B, P, D]` → `[B, P, D]`
    pub fn forward(&self, xyz: Tensor<3>, e: Tensor<3>) -> Tensor<3> {
        let [batch, points, d] = e.dims();
        assert_eq!(
            xyz.dims(),
            [batch, points, 3],
            "aggregation: xyz [B, P, 3] beside e [B, P, D]"
        );
        let seq_idx = self.sequence_indices(xyz.clone()); // [B, P, 3K]
        let len = seq_idx.dims()[2];
        let (x, z) = self.mamba.in_projection(self.norm.forward(e.clone())); // [B, P, E] each
        let inner = x.dims()[2];
        let tokens = |t: Tensor<3>, width: usize| {
            gather_groups(t, seq_idx.clone()).reshape([batch * points, len, width])
        };
        let (x, z) = (tokens(x, inner), tokens(z, inner));
        let residual = tokens(e.clone(), d);
        let encoded = self
            .norm_out
            .forward(residual + self.mamba.forward_projected(x, z));
        let encoded = encoded.reshape([batch, points, len, d]);

        let neighbor_xyz = gather_groups(xyz.clone(), seq_idx); // [B, P, 3K, 3]
        let squared = (neighbor_xyz - xyz.unsqueeze_dim::<4>(2))
            .powi_scalar(2)
            .sum_dim(3); // [B, P, 3K, 1]
        let inv = if self.quirks.aggregation_inverse_square {
            // The code's PointNetFeaturePropagation: 1 / (d² + 1e-8).
            (squared + 1e-8).recip()
        } else {
            // sqrt(d² + 1e-12): a padding duplicate sits at distance 0, where sqrt has no gradient.
            ((squared + 1e-12).sqrt() + self.weight_eps_m as f64).recip()
        };
        let weights = inv.clone() / inv.sum_dim(2);
        let aggregated = (encoded * weights).sum_dim(2).reshape([batch, points, d]);
        self.mlp.forward(Tensor::cat(vec![e, aggregated], 2))
    }

    /// Self-kNN ordered by x, then by y, then by z, concatenated: `[B, P, 3K]` point indices.
    fn sequence_indices(&self, xyz: Tensor<3>) -> Tensor<3, Int> {
        let xyz = xyz.detach();
        let idx = if self.quirks.aggregation_includes_self {
            knn(xyz.clone(), xyz.clone(), self.k) // [B, P, K]
        } else {
            knn_excluding_self(xyz.clone(), self.k)
        };
        let neighbors = gather_groups(xyz, idx.clone()); // [B, P, K, 3]
        let [batch, points, k, _] = neighbors.dims();
        let orders = (0..3)
            .map(|axis| {
                let key = neighbors
                    .clone()
                    .narrow(3, axis, 1)
                    .reshape([batch, points, k]);
                let (_, order) = key.sort_with_indices(2);
                idx.clone().gather(2, order)
            })
            .collect();
        Tensor::cat(orders, 2)
    }
}
