//! Multi-scale set abstraction without down-sampling (docs/architecture.md §3.1; also the
//! propagation stage §3.7): every point queries its ball neighbourhood at each scale, a shared MLP
//! runs on `[x_j − x_i, feat_j]`, max over the K neighbours, a per-point MLP, scales concatenated.
//!
//! The first linear layer is factorised: `W·[x_j − x_i; f_j] = (W_x x_j + W_f f_j) − W_x x_i`, so it
//! runs once per point and is gathered per neighbour instead of running on N·K rows. The result is
//! the same function (same parameters, same BatchNorm statistics); for the propagation stage with
//! its 1027-wide input this removes most of the authors' 31 GFLOP.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::layers::{PointMlp, linear_rows};
use crate::choices::{Grouping, NormKind};
use crate::ops::{ball_query, gather_groups};

/// Multi-scale set abstraction (PointNet++ MSG without down-sampling), docs/architecture.md §3.1
/// and §3.7.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetAbstractionConfig {
    /// `(radius in m, neighbours K)` per scale.
    pub scales: Vec<Scale>,
    /// Widths of the per-neighbour MLP (linear + BatchNorm + ReLU), input excluded.
    pub group_mlp: Vec<usize>,
    /// Widths of the per-point MLP after the max over K.
    pub point_mlp: Vec<usize>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scale {
    pub radius_m: f32,
    pub k: usize,
}

impl SetAbstractionConfig {
    /// Channels per point of the output (scales concatenated).
    pub fn out_channels(&self) -> usize {
        let last = self
            .point_mlp
            .last()
            .or(self.group_mlp.last())
            .copied()
            .unwrap_or(0);
        self.scales.len() * last
    }
}

/// One scale: ball query, grouped MLP, max over K, point MLP.
#[derive(Module, Debug)]
pub struct ScaleBranch {
    group_mlp: PointMlp,
    point_mlp: PointMlp,
    radius_m: f32,
    k: usize,
    #[module(skip)]
    grouping: Grouping,
}

/// All scales of a [`SetAbstractionConfig`].
#[derive(Module, Debug)]
pub struct SetAbstraction {
    branches: Vec<ScaleBranch>,
    in_features: usize,
}

impl SetAbstractionConfig {
    /// Input per point: xyz plus `in_features` channels.
    pub fn init(
        &self,
        in_features: usize,
        norm: NormKind,
        grouping: Grouping,
        device: &Device,
    ) -> SetAbstraction {
        let branches = self
            .scales
            .iter()
            .map(|&Scale { radius_m, k }| {
                let group_mlp = PointMlp::new(3 + in_features, &self.group_mlp, norm, device);
                let point_mlp =
                    PointMlp::new(group_mlp.out_channels(), &self.point_mlp, norm, device);
                ScaleBranch {
                    group_mlp,
                    point_mlp,
                    radius_m,
                    k,
                    grouping,
                }
            })
            .collect();
        SetAbstraction {
            branches,
            in_features,
        }
    }
}

impl SetAbstraction {
    /// # Shapes
    /// - `xyz`: `[B, P, 3]`, `features`: `[B, P, F]` (F may be 0)
    /// - output: `[B, P, scales × width]`
    pub fn forward(&self, xyz: Tensor<3>, features: Tensor<3>) -> Tensor<3> {
        let [batch, points, _] = xyz.dims();
        let [_, points_f, channels] = features.dims();
        assert_eq!(
            (points_f, channels),
            (points, self.in_features),
            "set abstraction input"
        );
        let input = Tensor::cat(vec![xyz.clone(), features], 2); // [B, P, 3 + F]
        let outs = self
            .branches
            .iter()
            .map(|branch| branch.forward(&xyz, &input, batch, points))
            .collect();
        Tensor::cat(outs, 2)
    }
}

impl ScaleBranch {
    fn forward(
        &self,
        xyz: &Tensor<3>,
        input: &Tensor<3>,
        batch: usize,
        points: usize,
    ) -> Tensor<3> {
        let idx = ball_query(
            xyz.clone(),
            xyz.clone(),
            self.radius_m,
            self.k,
            self.grouping,
        ); // [B, P, K]
        let first = &self.group_mlp.linears[0];
        let per_point = linear_rows(first, input.clone()); // [B, P, c1]: W_x x_j + W_f f_j
        let w_xyz = first.weight.val().narrow(0, 0, 3); // [3, c1]
        let c1 = w_xyz.dims()[1];
        let centre = xyz.clone().reshape([batch * points, 3]).matmul(w_xyz); // W_x x_i
        let centre = centre.reshape([batch, points, c1]);
        let grouped = gather_groups(per_point, idx) - centre.unsqueeze_dim::<4>(2); // [B, P, K, c1]
        let grouped = self.group_mlp.finish_first(grouped);
        let [_, _, _, width] = grouped.dims();
        let pooled = grouped.max_dim(2).reshape([batch, points, width]);
        self.point_mlp.forward(pooled)
    }
}
