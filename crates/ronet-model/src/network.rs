//! CAO-RONet (paper Fig. 2): backbone → LCM → frame context → large scale → CAM (registration +
//! aggregation, two scales) → propagation → state → COM over the clip window → pose heads.
//!
//! Padding (frames with fewer than N points, `ronet_data::preprocess`): the duplicates are whole
//! points, so every max pool (backbone groups, frame context, the state g_t) equals the pool over
//! the distinct points; the heads' mean over points is masked with `PairBatch::source_valid`.
//! Neighbourhood ops do see a duplicate as a neighbour at distance 0 (as the authors' code does).

use burn::prelude::*;

use crate::batch::PairBatch;
use crate::config::{ClipWindowMode, CodeQuirks, ModelConfig, WindowKind};

use crate::modules::aggregation::Aggregation;
use crate::modules::clip_window::ClipWindowOptimizer;
use crate::modules::completion::Completion;
use crate::modules::pose_head::PoseHead;
use crate::modules::propagation::Propagation;
use crate::modules::registration::Registration;
use crate::modules::set_abstraction::SetAbstraction;
use crate::ops::{farthest_point_sample, farthest_point_sample_skipping_origin, gather_points};
use crate::pose::PoseOutput;

/// The network; build it with [`ModelConfig::init`].
#[derive(Module, Debug)]
pub struct CaoRonet {
    pub(crate) backbone: SetAbstraction,
    pub(crate) completion: Option<Completion>,
    pub(crate) registration_dense: Registration,
    pub(crate) registration_large: Option<Registration>,
    pub(crate) aggregation_dense: Option<Aggregation>,
    pub(crate) aggregation_large: Option<Aggregation>,
    pub(crate) propagation: Option<Propagation>,
    pub(crate) clip_window: ClipWindowOptimizer,
    pub(crate) head: PoseHead,
    #[module(skip)]
    config: ModelConfig,
    /// `config.compat.quirks()` unless [`CaoRonet::with_quirks`] changed them.
    #[module(skip)]
    quirks: CodeQuirks,
}

/// What the per-pair part of the network produces for each pair.
#[derive(Debug, Clone)]
pub struct PairEncoding {
    /// Mean over points of the propagation output (or of G without it), `[B, D_s]`; frame k's
    /// padding duplicates are left out (every other point of G counts once).
    pub pooled: Tensor<2>,
    /// The state g_t = max over points, `[B, D_s]`.
    pub state: Tensor<2>,
}

impl PairEncoding {
    /// The encodings one after the other along the batch (pairs encoded in several passes).
    pub fn cat(parts: Vec<PairEncoding>) -> PairEncoding {
        let (pooled, state) = parts.into_iter().map(|p| (p.pooled, p.state)).unzip();
        PairEncoding {
            pooled: Tensor::cat(pooled, 0),
            state: Tensor::cat(state, 0),
        }
    }
}

impl ModelConfig {
    /// Builds the network (parameters from the device's RNG: seed the device first).
    pub fn init(&self, device: &Device) -> CaoRonet {
        self.validate()
            .expect("ModelConfig::init needs a valid config (call validate first)");
        let c = self.local_channels();
        let frame = self.frame_channels();
        let d_e = self.registration.out_channels();
        let large = self.large_scale_points > 0;
        let (norm, grouping, quirks) = (self.norm, self.grouping, self.compat.quirks());
        let aggregation = |on: bool| {
            (self.aggregation.enabled && on)
                .then(|| self.aggregation.init(d_e, norm, quirks, device))
        };
        CaoRonet {
            backbone: self
                .backbone
                .init(self.features.len(), norm, grouping, device),
            completion: self
                .completion
                .enabled
                .then(|| self.completion.init(c, grouping, quirks, device)),
            registration_dense: self.registration.init(frame, c, device),
            registration_large: large.then(|| self.registration.init(frame, c, device)),
            aggregation_dense: aggregation(true),
            aggregation_large: aggregation(large),
            propagation: self
                .propagation
                .enabled
                .then(|| self.propagation.init(frame, d_e, norm, grouping, device)),
            clip_window: self.clip_window.init(self.state_channels(), device),
            head: self.head.init(2 * self.state_channels(), device),
            config: self.clone(),
            quirks,
        }
    }
}

/// One frame after backbone, completion and frame context.
struct EncodedFrame {
    /// Q: `[B, Q, 3]` and `[B, Q, 2C]`.
    dense_xyz: Tensor<3>,
    dense_f: Tensor<3>,
    /// R ⊂ Q: `[B, W, 3]` and `[B, W, 2C]` (None with the hierarchy off).
    large: Option<(Tensor<3>, Tensor<3>)>,
}

impl EncodedFrame {
    /// Two batches of frames as one, `a`'s first.
    fn cat(a: EncodedFrame, b: EncodedFrame) -> EncodedFrame {
        let cat = |x: Tensor<3>, y: Tensor<3>| Tensor::cat(vec![x, y], 0);
        EncodedFrame {
            dense_xyz: cat(a.dense_xyz, b.dense_xyz),
            dense_f: cat(a.dense_f, b.dense_f),
            large: match (a.large, b.large) {
                (Some((ax, af)), Some((bx, bf))) => Some((cat(ax, bx), cat(af, bf))),
                _ => None,
            },
        }
    }
}

/// Pair `p`'s window in a sequence: states `start..=p`.
pub fn window_start(kind: WindowKind, length: usize, p: usize) -> usize {
    match kind {
        WindowKind::Clip => p - p % length,
        WindowKind::Sliding => (p + 1).saturating_sub(length),
    }
}

/// The clip window of a batch of sequences as it moves along them: what it keeps of each earlier
/// state of the current window (chronological, each `[B, D_s]`) and the pairs since the start.
#[derive(Debug, Clone, Default)]
pub struct Window {
    kept: Vec<Tensor<2>>,
    pairs: usize,
}

impl Window {
    /// The kept states cut from the autodiff graph: the next pairs see them as constants (the
    /// authors' loop detaches its history between optimizer steps).
    pub fn detach(&mut self) {
        for state in &mut self.kept {
            *state = state.clone().detach();
        }
    }
}

impl CaoRonet {
    /// ĝ of the next pair of each sequence from its raw state `[B, D_s]`; the window moves on (it
    /// empties where a new window starts, [`window_start`]).
    pub fn advance_window(&self, window: &mut Window, state: Tensor<2>) -> Tensor<2> {
        let c = &self.config.clip_window;
        let keep = window.pairs - window_start(c.window, c.length, window.pairs);
        let drop = window.kept.len().saturating_sub(keep);
        window.kept.drain(..drop);
        window.kept.push(state);
        window.pairs += 1;
        let (refined, kept) = self.refine_newest(Tensor::stack::<3>(window.kept.clone(), 1));
        *window.kept.last_mut().expect("just pushed") = kept;
        refined
    }

    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// The same network with these behaviours of the authors' code on or off: what
    /// `ronet-model parity` uses to measure each one's effect (a checkpoint stores only
    /// `config.compat`, so a saved network has `config.compat.quirks()` again).
    pub fn with_quirks(mut self, quirks: CodeQuirks) -> CaoRonet {
        self.quirks = quirks;
        if let Some(lcm) = &mut self.completion {
            lcm.quirks = quirks;
        }
        for agg in [&mut self.aggregation_dense, &mut self.aggregation_large]
            .into_iter()
            .flatten()
        {
            agg.quirks = quirks;
        }
        self
    }

    pub fn quirks(&self) -> CodeQuirks {
        self.quirks
    }

    /// The per-pair network, all pairs of the batch at once.
    pub fn encode_pairs(&self, batch: &PairBatch) -> PairEncoding {
        let [b, n, _] = batch.source_xyz.dims();
        // Both frames share the backbone and LCM: run them as one batch of 2B.
        let xyz = Tensor::cat(vec![batch.source_xyz.clone(), batch.target_xyz.clone()], 0);
        let features = Tensor::cat(
            vec![batch.source_features.clone(), batch.target_features.clone()],
            0,
        );
        assert_eq!(
            n, self.config.num_points,
            "pair batch has {n} points per frame"
        );
        let frames = if self.quirks.norm_per_frame_side && xyz.device().is_autodiff() {
            let side = |t: &Tensor<3>, first: usize| t.clone().narrow(0, first, b);
            let (first, second) = (
                self.encode_frames(side(&xyz, 0), side(&features, 0)),
                self.encode_frames(side(&xyz, b), side(&features, b)),
            );
            EncodedFrame::cat(first, second)
        } else {
            self.encode_frames(xyz, features)
        };
        let split = |t: Tensor<3>| (t.clone().narrow(0, 0, b), t.narrow(0, b, b));
        let (xyz1, xyz2) = split(frames.dense_xyz);
        let (f1, f2) = split(frames.dense_f);

        let e_dense = self
            .registration_dense
            .forward(xyz1.clone(), f1.clone(), xyz2, f2);
        let e_dense = match &self.aggregation_dense {
            Some(agg) => agg.forward(xyz1.clone(), e_dense),
            None => e_dense,
        };
        let (mut g_xyz, mut g_f, mut g) = (vec![xyz1], vec![f1], vec![e_dense]);
        if let (Some((large_xyz, large_f)), Some(reg)) = (frames.large, &self.registration_large) {
            let (r_xyz1, r_xyz2) = split(large_xyz);
            let (r_f1, r_f2) = split(large_f);
            let e_large = reg.forward(r_xyz1.clone(), r_f1.clone(), r_xyz2, r_f2);
            let e_large = match &self.aggregation_large {
                Some(agg) => agg.forward(r_xyz1.clone(), e_large),
                None => e_large,
            };
            g_xyz.push(r_xyz1);
            g_f.push(r_f1);
            g.push(e_large);
        }
        // G: both scales along the points, [B, Q + W, D_e].
        let (g_xyz, g_f, g) = (
            Tensor::cat(g_xyz, 1),
            Tensor::cat(g_f, 1),
            Tensor::cat(g, 1),
        );
        let per_point = match &self.propagation {
            Some(prop) => prop.forward(g_xyz, g_f, g),
            None => g,
        };
        let [_, points, d_s] = per_point.dims();
        debug_assert_eq!(points, self.config.matched_points());
        // Max pooling ignores whole-point duplicates by itself; the mean needs the mask.
        let extra = points - n; // completion + large-scale points, never padding
        let device = per_point.device();
        let ones = Tensor::ones([b, extra], &device);
        let weights = Tensor::cat(vec![batch.source_valid.clone(), ones], 1);
        PairEncoding {
            pooled: masked_mean(per_point.clone(), weights),
            state: per_point.max_dim(1).reshape([b, d_s]),
        }
    }

    fn encode_frames(&self, xyz: Tensor<3>, features: Tensor<3>) -> EncodedFrame {
        let features = self.scale_features(features);
        let local = self.backbone.forward(xyz.clone(), features); // [2B, N, C]
        let (dense_xyz, dense_local) = match &self.completion {
            Some(lcm) => lcm.forward(xyz, local),
            None => (xyz, local),
        };
        let [batch, q, c] = dense_local.dims();
        let context = dense_local.clone().max_dim(1).expand([batch, q, c]); // frame-wide max
        let dense_f = Tensor::cat(vec![dense_local, context], 2); // [2B, Q, 2C]
        let w = self.config.large_scale_points;
        let large = (w > 0).then(|| {
            let xyz = dense_xyz.clone().detach();
            let idx = if self.quirks.fps_skips_origin {
                farthest_point_sample_skipping_origin(xyz, w)
            } else {
                farthest_point_sample(xyz, w)
            };
            (
                gather_points(dense_xyz.clone(), idx.clone()),
                gather_points(dense_f.clone(), idx),
            )
        });
        EncodedFrame {
            dense_xyz,
            dense_f,
            large,
        }
    }

    /// `(f − shift) / scale` per feature ([`ModelConfig::feature_scaling`]), `[B, N, F]`.
    fn scale_features(&self, features: Tensor<3>) -> Tensor<3> {
        let Some(scaling) = &self.config.feature_scaling else {
            return features;
        };
        let device = features.device();
        let f = scaling.len();
        let shift: Vec<f32> = scaling.iter().map(|s| s.shift).collect();
        let inverse: Vec<f32> = scaling.iter().map(|s| 1.0 / s.scale).collect();
        let row = |v: Vec<f32>| Tensor::<3>::from_data(TensorData::new(v, [1, 1, f]), &device);
        (features - row(shift)) * row(inverse)
    }

    /// COM over a window of raw states, `[B, T, D_s]` chronological → ĝ `[B, D_s]`.
    pub fn refine_state(&self, window: Tensor<3>) -> Tensor<2> {
        if self.config.clip_window.mode == ClipWindowMode::Off {
            let [b, t, d] = window.dims();
            return window.narrow(1, t - 1, 1).reshape([b, d]);
        }
        self.clip_window.forward(window)
    }

    /// ĝ for the newest state of a window, and what the window keeps of that state for the pairs
    /// after it. `window` `[B, T, D]`: the kept states, chronological, then the newest raw state.
    /// ronet refines every window (of one state too) and keeps the raw states; the authors' code
    /// (`compat = "authors-code"`) passes a lone state through unrefined and keeps the refined ones.
    pub fn refine_newest(&self, window: Tensor<3>) -> (Tensor<2>, Tensor<2>) {
        let [b, t, d] = window.dims();
        let newest = window.clone().narrow(1, t - 1, 1).reshape([b, d]);
        let refined = if t == 1 && self.quirks.com_skips_first_state {
            newest.clone()
        } else {
            self.refine_state(window)
        };
        let kept = if self.quirks.com_keeps_refined {
            refined.clone()
        } else {
            newest
        };
        (refined, kept)
    }

    /// Heads on `[pooled; ĝ]`.
    pub fn predict(&self, pooled: Tensor<2>, refined: Tensor<2>) -> PoseOutput {
        let (rotation, translation) = self.head.forward(Tensor::cat(vec![pooled, refined], 1));
        PoseOutput {
            rotation,
            translation,
        }
    }

    /// A batch of clips of L consecutive pairs each (clip-major: pair `j` of clip `i` is row
    /// `i·L + j`), every clip starting at a window reset. Returns the poses in the same order.
    pub fn forward_clips(&self, batch: &PairBatch, clip_len: usize) -> PoseOutput {
        self.clip_poses(self.encode_pairs(batch), clip_len)
    }

    /// [`Self::forward_clips`] after [`Self::encode_pairs`]: the clip window and the heads on the
    /// encodings of clips of `clip_len` pairs (clip-major), however the pairs were encoded.
    pub fn clip_poses(&self, encoding: PairEncoding, clip_len: usize) -> PoseOutput {
        let [rows, d] = encoding.state.dims();
        assert!(
            clip_len > 0 && rows % clip_len == 0,
            "{rows} pairs are not clips of {clip_len}"
        );
        let clips = rows / clip_len;
        let states = encoding.state.reshape([clips, clip_len, d]);
        let mut window = Window::default();
        let refined: Vec<Tensor<2>> = (0..clip_len)
            .map(|t| {
                let state = states.clone().narrow(1, t, 1).reshape([clips, d]);
                self.advance_window(&mut window, state)
            })
            .collect();
        let refined = Tensor::stack::<3>(refined, 1).reshape([rows, d]);
        self.predict(encoding.pooled, refined)
    }
}

/// Mean over points with weights: `values [B, P, C]`, `weights [B, P]` (≥ 0, not all 0) → `[B, C]`.
pub fn masked_mean(values: Tensor<3>, weights: Tensor<2>) -> Tensor<2> {
    let [b, _, c] = values.dims();
    let total = weights.clone().sum_dim(1); // [B, 1]
    let weighted = (values * weights.unsqueeze_dim::<3>(2))
        .sum_dim(1)
        .reshape([b, c]);
    weighted / total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masked_mean_leaves_out_padding_rows() {
        let device = Device::flex();
        let values = Tensor::<3>::from_floats([[[1.0, 2.0], [3.0, 4.0], [100.0, 100.0]]], &device);
        let weights = Tensor::<2>::from_floats([[1.0, 1.0, 0.0]], &device);
        let mean = masked_mean(values, weights).into_data().convert::<f32>();
        assert_eq!(mean.try_into_vec::<f32>().unwrap(), vec![2.0, 3.0]);
    }
}
