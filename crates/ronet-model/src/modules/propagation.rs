//! Propagation (authors' code, not in the paper; docs/architecture.md §3.7): a second multi-scale
//! set abstraction over the frame-1 points of G with input `[frame-1 features; G; relative xyz]`,
//! CMFlow/RaFlow's flow-embedding stage. Off = the state is pooled from G directly.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::set_abstraction::{SetAbstraction, SetAbstractionConfig};
use crate::choices::{Grouping, NormKind};

/// Propagation set abstraction over the frame-1 points (code, not in the paper;
/// docs/architecture.md §3.7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PropagationConfig {
    /// `false` = the state is pooled from G directly (the paper's description).
    pub enabled: bool,
    pub set_abstraction: SetAbstractionConfig,
}

#[derive(Module, Debug)]
pub struct Propagation {
    set_abstraction: SetAbstraction,
}

impl PropagationConfig {
    /// `frame_channels` = 2C, `embedding_channels` = D_e.
    pub fn init(
        &self,
        frame_channels: usize,
        embedding_channels: usize,
        norm: NormKind,
        grouping: Grouping,
        device: &Device,
    ) -> Propagation {
        Propagation {
            set_abstraction: self.set_abstraction.init(
                frame_channels + embedding_channels,
                norm,
                grouping,
                device,
            ),
        }
    }
}

impl Propagation {
    /// # Shapes
    /// - `xyz [B, P, 3]`, `frame_features [B, P, 2C]`, `embeddings [B, P, D_e]` → `[B, P, D_s]`
    pub fn forward(
        &self,
        xyz: Tensor<3>,
        frame_features: Tensor<3>,
        embeddings: Tensor<3>,
    ) -> Tensor<3> {
        self.set_abstraction
            .forward(xyz, Tensor::cat(vec![frame_features, embeddings], 2))
    }
}
