//! The training loss (paper Eq. 12; docs/architecture.md §4).
//!
//! `L = L_t·exp(−w_t) + w_t + L_q·exp(−w_q) + w_q` with learnable `w_t = 0`, `w_q = −2.5` at init;
//! `L_q = ‖q − q_gt‖₂` (q_gt with w ≥ 0, q normalized), `L_t = ‖t − t_gt‖₂` (paper) or the code's
//! per-component L1; both as `sqrt(x² + 1e-10)` (the code's smooth form), averaged over the batch.

use burn::module::Param;
use burn::prelude::*;
use ronet_data::geometry::Pose;
use serde::{Deserialize, Serialize};

use crate::pose::{PoseOutput, quaternion_translation};

const SMOOTH: f64 = 1e-10;

/// Norm of the translation error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum TranslationNorm {
    /// `‖t − t_gt‖₂` (the paper).
    #[default]
    L2,
    /// Mean over the three axes of `|t − t_gt|` (the authors' code).
    L1,
}

/// The two learnable loss weights, trained beside the network ([`crate::training::Trainee`]) and
/// kept out of it: an inference checkpoint does not carry the training objective.
#[derive(Module, Debug)]
pub struct LossWeights {
    pub w_t: Param<Tensor<1>>,
    pub w_q: Param<Tensor<1>>,
}

/// The loss weights under the paths the import map, `NAME.loss.bpk` and checkpoints written while
/// they were part of the network give them: `loss_weights.w_t`, `loss_weights.w_q`.
#[derive(Module, Debug)]
pub(crate) struct NamedLossWeights {
    pub(crate) loss_weights: LossWeights,
}

impl LossWeights {
    pub fn new(device: &Device) -> LossWeights {
        LossWeights {
            w_t: Param::from_tensor(Tensor::from_floats([0.0], device)),
            w_q: Param::from_tensor(Tensor::from_floats([-2.5], device)),
        }
    }
}

/// Targets for a batch: unit quaternions with w ≥ 0 `[B, 4]` and translations `[B, 3]`.
#[derive(Debug, Clone)]
pub struct PoseTargets {
    pub rotation: Tensor<2>,
    pub translation: Tensor<2>,
}

impl PoseTargets {
    pub fn from_poses(poses: &[Pose], device: &Device) -> PoseTargets {
        let (mut q, mut t) = (Vec::new(), Vec::new());
        for pose in poses {
            let (quat, trans) = quaternion_translation(pose);
            q.extend(quat.map(|v| v as f32));
            t.extend(trans.map(|v| v as f32));
        }
        let b = poses.len();
        PoseTargets {
            rotation: Tensor::from_data(TensorData::new(q, [b, 4]), device),
            translation: Tensor::from_data(TensorData::new(t, [b, 3]), device),
        }
    }
}

impl PoseTargets {
    /// The targets at `rows`, in that order.
    pub fn select(&self, rows: &[usize]) -> PoseTargets {
        let index = crate::batch::row_index(rows, &self.rotation.device());
        PoseTargets {
            rotation: self.rotation.clone().select(0, index.clone()),
            translation: self.translation.clone().select(0, index),
        }
    }
}

/// Loss and its parts (all `[1]`).
#[derive(Debug, Clone)]
pub struct LossParts {
    pub total: Tensor<1>,
    pub translation: Tensor<1>,
    pub rotation: Tensor<1>,
}

impl LossWeights {
    pub fn loss(
        &self,
        output: &PoseOutput,
        target: &PoseTargets,
        norm: TranslationNorm,
    ) -> LossParts {
        let dt = output.translation.clone() - target.translation.clone();
        let translation = match norm {
            TranslationNorm::L2 => (dt.powi_scalar(2).sum_dim(1) + SMOOTH).sqrt().mean(),
            TranslationNorm::L1 => (dt.powi_scalar(2) + SMOOTH).sqrt().mean(),
        };
        let dq = output.rotation.clone() - target.rotation.clone();
        let rotation = (dq.powi_scalar(2).sum_dim(1) + SMOOTH).sqrt().mean();
        let (w_t, w_q) = (self.w_t.val(), self.w_q.val());
        let total = translation.clone() * w_t.clone().neg().exp()
            + w_t
            + rotation.clone() * w_q.clone().neg().exp()
            + w_q;
        LossParts {
            total,
            translation,
            rotation,
        }
    }
}
