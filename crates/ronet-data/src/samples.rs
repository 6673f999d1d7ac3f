//! Samples, clips and augmentation (docs/architecture.md §2.5).
//!
//! A sample is a pair (frame k, frame k+1) with target `T = radar_{k+1}_from_radar_k`. A training item
//! is a clip of L consecutive pairs, clips non-overlapping (stride L) inside a sequence; leftover pairs
//! are dropped. Sequence flip adds every sequence reversed in time (pairs swapped, targets inverted,
//! radial velocities negated).
//! Random rigid offsets move one frame's points and update the target consistently. Everything random
//! draws from a ChaCha8 stream derived from (seed, epoch, clip), so an epoch is reproducible on its own.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng, seq::SliceRandom};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::geometry::{Pose, inverse, pose_from_ypr, rotation_angle, transform_point_f32};
use crate::preprocess::{PreprocessConfig, SampledFrame};
use crate::sequence::Sequence;

/// One frame pair ready for the network.
#[derive(Debug, Clone, PartialEq)]
pub struct PairSample {
    /// Frame k (in the clip's time direction).
    pub source: SampledFrame,
    /// Frame k+1.
    pub target: SampledFrame,
    /// `T = target_from_source`: maps source-frame points into the target frame.
    pub target_from_source: Pose,
}

/// A clip of consecutive pairs of one sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipSample {
    pub sequence: String,
    pub pairs: Vec<PairSample>,
}

/// Where a clip lies: pairs `first_pair..first_pair + len` of a sequence, counted in the clip's own
/// time direction (for a reversed clip, pair j joins frames `n-1-j` → `n-2-j`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClipRef {
    pub sequence: usize,
    pub first_pair: usize,
    pub len: usize,
    pub reversed: bool,
}

impl ClipRef {
    /// `(source frame, target frame)` indices of the clip's j-th pair.
    pub fn frames(&self, sequence_len: usize, j: usize) -> (usize, usize) {
        let k = self.first_pair + j;
        if self.reversed {
            (sequence_len - 1 - k, sequence_len - 2 - k)
        } else {
            (k, k + 1)
        }
    }

    /// `target_from_source` of the clip's j-th pair in `sequence` (the clip's own sequence):
    /// `poses[k] = first_from_k`, so it is `inv(P_t) · P_s` in either direction.
    pub fn target_from_source(&self, sequence: &Sequence, j: usize) -> Pose {
        let (s, t) = self.frames(sequence.len(), j);
        inverse(&sequence.poses[t]) * sequence.poses[s]
    }
}

/// Non-overlapping clips of `clip_len` pairs in every sequence, and with `flip` the same over the
/// time-reversed sequences (listed after all forward clips).
pub fn clip_refs(sequences: &[Sequence], clip_len: usize, flip: bool) -> Vec<ClipRef> {
    assert!(clip_len > 0, "clip length must be positive");
    let directions: &[bool] = if flip { &[false, true] } else { &[false] };
    let mut out = Vec::new();
    for &reversed in directions {
        for (s, seq) in sequences.iter().enumerate() {
            for c in 0..seq.pair_count() / clip_len {
                out.push(ClipRef {
                    sequence: s,
                    first_pair: c * clip_len,
                    len: clip_len,
                    reversed,
                });
            }
        }
    }
    out
}

/// Augmentation settings; a section of every training config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AugmentConfig {
    /// Add every training sequence reversed in time.
    pub sequence_flip: bool,
    /// Start FPS at a random point (training) instead of index 0.
    pub random_fps_start: bool,
    /// Standard deviations of the random rigid offset A (0 disables that component).
    pub offset_translation_std_m: f64,
    pub offset_yaw_std_deg: f64,
    pub offset_pitch_std_deg: f64,
    pub offset_roll_std_deg: f64,
    /// Reflect a clip across the radar's x–z plane (y → −y) with probability 1/2: a mirrored
    /// world is as valid a scene, its ego motion mirrored (yaw, roll and t_y negated), and radial
    /// velocities and RCS are unchanged. Left and right turns become equally common, so the network
    /// cannot learn a heading bias from drives that turn one way more often. Off by default (the
    /// paper has no such augmentation).
    #[serde(default)]
    pub lateral_mirror: bool,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self {
            sequence_flip: true,
            random_fps_start: true,
            offset_translation_std_m: 0.01,
            offset_yaw_std_deg: 0.0,
            offset_pitch_std_deg: 0.0,
            offset_roll_std_deg: 0.0,
            lateral_mirror: false,
        }
    }
}

impl AugmentConfig {
    /// The ranges of `[augment]`: standard deviations finite and >= 0.
    pub fn check_ranges(&self, prefix: &str, r: &mut crate::ranges::Ranges) {
        use crate::ranges::key;
        for (name, v) in [
            ("offset_translation_std_m", self.offset_translation_std_m),
            ("offset_yaw_std_deg", self.offset_yaw_std_deg),
            ("offset_pitch_std_deg", self.offset_pitch_std_deg),
            ("offset_roll_std_deg", self.offset_roll_std_deg),
        ] {
            r.non_negative(&key(prefix, name), v);
        }
    }

    /// No augmentation at all (evaluation).
    pub fn none() -> Self {
        Self {
            sequence_flip: false,
            random_fps_start: false,
            offset_translation_std_m: 0.0,
            offset_yaw_std_deg: 0.0,
            offset_pitch_std_deg: 0.0,
            offset_roll_std_deg: 0.0,
            lateral_mirror: false,
        }
    }

    fn has_offset(&self) -> bool {
        [
            self.offset_translation_std_m,
            self.offset_yaw_std_deg,
            self.offset_pitch_std_deg,
            self.offset_roll_std_deg,
        ]
        .iter()
        .any(|&s| s > 0.0)
    }

    /// Draws a random rigid offset A.
    pub fn draw_offset(&self, rng: &mut impl Rng) -> Pose {
        let mut normal = |std: f64| {
            if std > 0.0 {
                Normal::new(0.0, std).expect("std is positive").sample(rng)
            } else {
                0.0
            }
        };
        let t = Vector3::new(
            normal(self.offset_translation_std_m),
            normal(self.offset_translation_std_m),
            normal(self.offset_translation_std_m),
        );
        let yaw = normal(self.offset_yaw_std_deg).to_radians();
        let pitch = normal(self.offset_pitch_std_deg).to_radians();
        let roll = normal(self.offset_roll_std_deg).to_radians();
        pose_from_ypr(t, yaw, pitch, roll)
    }
}

/// Which frame of a pair an offset moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PairFrame {
    Source,
    Target,
}

/// Moves one frame's points by `a` and updates the target so that `T · source = target` still holds:
/// target frame `p ← A p, T ← A T`; source frame `p ← A p, T ← T A⁻¹`.
pub fn apply_offset(pair: &mut PairSample, a: &Pose, which: PairFrame) {
    let frame = match which {
        PairFrame::Source => {
            pair.target_from_source *= inverse(a);
            &mut pair.source
        }
        PairFrame::Target => {
            pair.target_from_source = a * pair.target_from_source;
            &mut pair.target
        }
    };
    for p in &mut frame.positions {
        *p = transform_point_f32(a, *p);
    }
}

/// Reflects a pair across the radar's x–z plane: `p ← M p` in both frames (and the `y` feature
/// columns, `y_columns`, negated), `T ← M T M` with `M = diag(1, −1, 1)`, so `T · source = target`
/// still holds and `T` stays a proper rotation (yaw, roll and t_y change sign).
pub fn mirror_pair(pair: &mut PairSample, y_columns: &[usize]) {
    let m = Pose::from_diagonal(&nalgebra::Vector4::new(1.0, -1.0, 1.0, 1.0));
    pair.target_from_source = m * pair.target_from_source * m;
    for frame in [&mut pair.source, &mut pair.target] {
        for p in &mut frame.positions {
            p[1] = -p[1];
        }
        let width = frame.num_features();
        if width > 0 {
            for point in frame.features.chunks_mut(width) {
                for &c in y_columns {
                    point[c] = -point[c];
                }
            }
        }
    }
}

/// The RNG of one clip in one epoch: independent of the order clips are visited in.
pub fn clip_rng(seed: u64, epoch: u64, clip: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(epoch.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ clip);
    rng
}

/// A seeded permutation of `0..n` for one epoch.
pub fn epoch_order(n: usize, seed: u64, epoch: u64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut clip_rng(seed, epoch, u64::MAX));
    order
}

/// A seeded order of `0..weights.len()` for one epoch in which index i comes early with odds
/// proportional to `weights[i]` (weighted sampling without replacement, Efraimidis–Spirakis: sort by
/// `ln(u) / w` for uniform u), so the first clips of an epoch over-represent the heavy ones and a full
/// epoch still visits every clip once. Equal weights give a uniform random order (not the one of
/// [`epoch_order`]).
///
/// # Panics
/// If a weight is not finite and positive.
pub fn weighted_epoch_order(weights: &[f64], seed: u64, epoch: u64) -> Vec<usize> {
    let mut rng = clip_rng(seed, epoch, u64::MAX);
    let mut keyed: Vec<(f64, usize)> = weights
        .iter()
        .enumerate()
        .map(|(i, &w)| {
            assert!(w.is_finite() && w > 0.0, "clip weight {w} of clip {i}");
            // u in (0, 1]: ln(u) is finite and ≤ 0.
            let u = 1.0 - rng.random::<f64>();
            (u.ln() / w, i)
        })
        .collect();
    keyed.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// Mean rotation angle per pair of a clip, in degrees (the same for a clip and its reversal).
pub fn clip_rotation_deg(sequences: &[Sequence], clip: &ClipRef) -> f64 {
    let seq = &sequences[clip.sequence];
    let total: f64 = (0..clip.len)
        .map(|j| rotation_angle(&clip.target_from_source(seq, j)).to_degrees())
        .sum();
    total / clip.len as f64
}

/// Sequences plus the preprocessing that turns their frames into samples.
#[derive(Debug, Clone)]
pub struct Dataset {
    pub sequences: Vec<Sequence>,
    pub preprocess: PreprocessConfig,
}

impl Dataset {
    /// Fails early if a sequence lacks a configured feature.
    pub fn new(sequences: Vec<Sequence>, preprocess: PreprocessConfig) -> Result<Dataset> {
        for seq in &sequences {
            preprocess.check_fields(&seq.fields, &seq.name)?;
        }
        Ok(Dataset {
            sequences,
            preprocess,
        })
    }

    /// One frame cropped and sampled from `start` (taken modulo the cropped size).
    pub fn frame(
        &self,
        sequence: usize,
        k: usize,
        start: Option<&mut ChaCha8Rng>,
    ) -> Result<SampledFrame> {
        let seq = &self.sequences[sequence];
        let frame = &seq.frames[k];
        let cropped = self
            .preprocess
            .crop(&seq.read_frame(k)?, frame.calib.as_deref());
        let start = match start {
            Some(rng) if !cropped.is_empty() => rng.random_range(0..cropped.len()),
            _ => 0,
        };
        self.preprocess
            .sample(&cropped, start, &format!("{}/{}", seq.name, frame.name))
    }

    /// The pair `(k, k+1)` of a sequence, without augmentation.
    pub fn pair(&self, sequence: usize, k: usize) -> Result<PairSample> {
        Ok(PairSample {
            source: self.frame(sequence, k, None)?,
            target: self.frame(sequence, k + 1, None)?,
            target_from_source: self.sequences[sequence].target(k),
        })
    }

    /// Loads a clip. With `augment`, FPS starts and offsets are drawn from `rng`: one offset A per clip
    /// (as in the authors' code), applied per pair to the source or the target frame by a coin flip.
    pub fn clip(
        &self,
        clip: &ClipRef,
        augment: &AugmentConfig,
        rng: &mut ChaCha8Rng,
    ) -> Result<ClipSample> {
        let seq = &self.sequences[clip.sequence];
        let offset = augment.has_offset().then(|| augment.draw_offset(rng));
        // Drawn only when enabled, so configs without the mirror keep their random streams.
        let mirrored = augment.lateral_mirror && rng.random::<bool>();
        let y_columns: Vec<usize> = (0..self.preprocess.features.len())
            .filter(|&i| self.preprocess.features[i] == crate::cloud::Field::Y)
            .collect();
        // Time runs backwards in a reversed clip, so every velocity does too.
        let velocity_columns: Vec<usize> = if clip.reversed {
            self.preprocess
                .features
                .iter()
                .enumerate()
                .filter(|(_, f)| f.is_velocity())
                .map(|(i, _)| i)
                .collect()
        } else {
            Vec::new()
        };
        let reverse_velocities = |frame: &mut SampledFrame| {
            let width = self.preprocess.features.len();
            for point in frame.features.chunks_mut(width.max(1)) {
                for &c in &velocity_columns {
                    point[c] = -point[c];
                }
            }
        };
        let mut pairs = Vec::with_capacity(clip.len);
        for j in 0..clip.len {
            let (s, t) = clip.frames(seq.len(), j);
            let random_start = augment.random_fps_start;
            let mut source = self.frame(clip.sequence, s, random_start.then_some(&mut *rng))?;
            let mut target = self.frame(clip.sequence, t, random_start.then_some(&mut *rng))?;
            if !velocity_columns.is_empty() {
                reverse_velocities(&mut source);
                reverse_velocities(&mut target);
            }
            let mut pair = PairSample {
                source,
                target,
                target_from_source: clip.target_from_source(seq, j),
            };
            if mirrored {
                mirror_pair(&mut pair, &y_columns);
            }
            if let Some(a) = &offset {
                let which = if rng.random::<bool>() {
                    PairFrame::Target
                } else {
                    PairFrame::Source
                };
                apply_offset(&mut pair, a, which);
            }
            pairs.push(pair);
        }
        Ok(ClipSample {
            sequence: seq.name.clone(),
            pairs,
        })
    }
}
