//! COM, the clip-window optimizer (paper §III-D, Eq. 9–11; docs/architecture.md §3.9) — the
//! state-space refinement of the current ego-motion state from the window's earlier states. (Named
//! "clip-window optimizer" after the paper; it has nothing to do with the training optimizer.)
//!
//! The window holds the raw states `g` in chronological order, current last. Each of the I blocks
//! (bidirectional, the paper): `Ĝ = G + SSM(LN(G)) + flip(SSM(LN(flip(G))))`, `G ← Ĝ + FFN(LN(Ĝ))`,
//! SSM = Mamba with the same weights in both directions (code). Variants: uni-directional (no flipped
//! branch, Tab. C2), cross-attention (the current state attends to the window, Tab. C1), and off.
//! A window of one element runs through the same blocks (the code skips COM there).

use burn::nn::attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig};
use burn::nn::{Gelu, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::mamba::{Mamba, MambaConfig, MambaSizes};

/// How COM relates the current state to the window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClipWindowMode {
    /// No optimization: `ĝ_t = g_t` (ablation A1–A3).
    Off,
    /// Forward-in-time SSM only (Tab. C2).
    Unidirectional,
    /// Forward + reversed SSM with shared weights (the paper, Tab. C4).
    Bidirectional,
    /// The current state attends to the window (Tab. C1).
    CrossAttention,
}

/// Which states the window holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WindowKind {
    /// Reset every L frames from the sequence start (the paper).
    Clip,
    /// The last L states, reset only at a new sequence (Tab. C3).
    Sliding,
}

/// COM, the clip-window optimizer (docs/architecture.md §3.9).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClipWindowConfig {
    pub mode: ClipWindowMode,
    pub window: WindowKind,
    /// Window length L (also the training clip length).
    pub length: usize,
    /// Blocks I.
    pub blocks: usize,
    pub mamba: MambaSizes,
    /// Feed-forward width as a multiple of the state size.
    pub ffn_ratio: usize,
    /// Heads of the cross-attention variant.
    pub attention_heads: usize,
}

#[derive(Module, Debug)]
pub struct FeedForward {
    norm: LayerNorm,
    up: Linear,
    gelu: Gelu,
    down: Linear,
}

impl FeedForward {
    fn new(d: usize, ratio: usize, device: &Device) -> FeedForward {
        FeedForward {
            norm: LayerNormConfig::new(d).init(device),
            up: LinearConfig::new(d, d * ratio).init(device),
            gelu: Gelu::new(),
            down: LinearConfig::new(d * ratio, d).init(device),
        }
    }

    /// `x + FFN(LN(x))`.
    fn residual<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        x.clone()
            + self
                .down
                .forward(self.gelu.forward(self.up.forward(self.norm.forward(x))))
    }
}

/// One SSM block over the window.
#[derive(Module, Debug)]
pub struct SsmBlock {
    norm: LayerNorm,
    ssm: Mamba,
    ffn: FeedForward,
    bidirectional: bool,
}

/// One cross-attention block: the current state queries the window.
#[derive(Module, Debug)]
pub struct AttentionBlock {
    norm_query: LayerNorm,
    norm_window: LayerNorm,
    attention: MultiHeadAttention,
    ffn: FeedForward,
}

#[derive(Module, Debug)]
pub struct ClipWindowOptimizer {
    ssm_blocks: Vec<SsmBlock>,
    attention_blocks: Vec<AttentionBlock>,
}

impl ClipWindowConfig {
    /// `d` = state size D_s.
    pub fn init(&self, d: usize, device: &Device) -> ClipWindowOptimizer {
        let ssm_block = |bidirectional| SsmBlock {
            norm: LayerNormConfig::new(d).init(device),
            ssm: MambaConfig::new(d, self.mamba).init(device),
            ffn: FeedForward::new(d, self.ffn_ratio, device),
            bidirectional,
        };
        let attention_block = || AttentionBlock {
            norm_query: LayerNormConfig::new(d).init(device),
            norm_window: LayerNormConfig::new(d).init(device),
            attention: MultiHeadAttentionConfig::new(d, self.attention_heads)
                .with_dropout(0.0)
                .init(device),
            ffn: FeedForward::new(d, self.ffn_ratio, device),
        };
        let (mut ssm_blocks, mut attention_blocks) = (Vec::new(), Vec::new());
        for _ in 0..self.blocks {
            match self.mode {
                ClipWindowMode::Off => {}
                ClipWindowMode::Unidirectional => ssm_blocks.push(ssm_block(false)),
                ClipWindowMode::Bidirectional => ssm_blocks.push(ssm_block(true)),
                ClipWindowMode::CrossAttention => attention_blocks.push(attention_block()),
            }
        }
        ClipWindowOptimizer {
            ssm_blocks,
            attention_blocks,
        }
    }
}

impl ClipWindowOptimizer {
    /// The refined current state ĝ_t.
    ///
    /// # Shapes
    /// - `window`: `[B, T, D]`, chronological, current state last (T ≥ 1) → `[B, D]`
    pub fn forward(&self, window: Tensor<3>) -> Tensor<2> {
        let [batch, t, d] = window.dims();
        assert!(t >= 1, "clip window is empty");
        let mut states = window;
        for block in &self.ssm_blocks {
            states = block.forward(states);
        }
        let mut current = states.clone().narrow(1, t - 1, 1); // [B, 1, D]
        for block in &self.attention_blocks {
            current = block.forward(current, states.clone());
        }
        current.reshape([batch, d])
    }
}

impl SsmBlock {
    fn forward(&self, g: Tensor<3>) -> Tensor<3> {
        let mut refined = g.clone() + self.ssm.forward(self.norm.forward(g.clone()));
        if self.bidirectional {
            let flipped = g.flip([1]);
            refined = refined + self.ssm.forward(self.norm.forward(flipped)).flip([1]);
        }
        self.ffn.residual(refined)
    }
}

impl AttentionBlock {
    fn forward(&self, current: Tensor<3>, window: Tensor<3>) -> Tensor<3> {
        let query = self.norm_query.forward(current.clone());
        let window = self.norm_window.forward(window);
        let attended = self
            .attention
            .forward(MhaInput::new(query, window.clone(), window))
            .context;
        self.ffn.residual(current + attended)
    }
}
