//! Network inputs: frame pairs from `ronet_data` samples as device tensors.

use burn::prelude::*;
use ronet_data::preprocess::SampledFrame;
use ronet_data::samples::PairSample;

use crate::config::ModelConfig;
use crate::error::{ModelError, Result};

/// A batch of B frame pairs.
#[derive(Debug, Clone)]
pub struct PairBatch {
    /// Frame k positions `[B, N, 3]` and features `[B, N, F]`.
    pub source_xyz: Tensor<3>,
    pub source_features: Tensor<3>,
    /// Frame k+1.
    pub target_xyz: Tensor<3>,
    pub target_features: Tensor<3>,
    /// `[B, N]`: 1 for frame k's distinct points, 0 for its padding duplicates (see
    /// `SampledFrame::valid_points`), so means over points ignore the padding.
    pub source_valid: Tensor<2>,
}

/// Positions and features of frames, flattened for one tensor.
#[derive(Debug, Default)]
struct FrameStack {
    xyz: Vec<f32>,
    features: Vec<f32>,
    valid: Vec<f32>,
    frames: usize,
}

/// Checks that a preprocessed frame has the model's point count and feature width.
pub fn check_frame(frame: &SampledFrame, config: &ModelConfig) -> Result<()> {
    let expected = config.num_points;
    if frame.positions.len() != expected {
        return Err(ModelError::WrongPointCount {
            got: frame.positions.len(),
            expected,
        });
    }
    let f = config.features.len();
    if frame.features.len() != expected * f {
        return Err(ModelError::WrongFeatureCount {
            got: frame.features.len() / expected,
            expected: f,
        });
    }
    Ok(())
}

impl FrameStack {
    fn push(&mut self, frame: &SampledFrame, config: &ModelConfig) -> Result<()> {
        check_frame(frame, config)?;
        self.xyz.extend(frame.positions.iter().flatten());
        self.features.extend(&frame.features);
        let n = frame.positions.len();
        let valid = frame.valid_points.max(1);
        self.valid
            .extend((0..n).map(|i| if i < valid { 1.0 } else { 0.0 }));
        self.frames += 1;
        Ok(())
    }

    fn into_tensors(self, config: &ModelConfig, device: &Device) -> (Tensor<3>, Tensor<3>) {
        let (n, f) = (config.num_points, config.features.len());
        let xyz = Tensor::from_data(TensorData::new(self.xyz, [self.frames, n, 3]), device);
        let features = if f == 0 {
            Tensor::zeros([self.frames, n, 0], device)
        } else {
            Tensor::from_data(TensorData::new(self.features, [self.frames, n, f]), device)
        };
        (xyz, features)
    }
}

impl PairBatch {
    /// Pairs `(source, target)` of preprocessed frames.
    pub fn from_frames<'a>(
        pairs: impl IntoIterator<Item = (&'a SampledFrame, &'a SampledFrame)>,
        config: &ModelConfig,
        device: &Device,
    ) -> Result<PairBatch> {
        let (mut sources, mut targets) = (FrameStack::default(), FrameStack::default());
        for (source, target) in pairs {
            sources.push(source, config)?;
            targets.push(target, config)?;
        }
        let valid = std::mem::take(&mut sources.valid);
        let valid = TensorData::new(valid, [sources.frames, config.num_points]);
        let source_valid = Tensor::from_data(valid, device);
        let (source_xyz, source_features) = sources.into_tensors(config, device);
        let (target_xyz, target_features) = targets.into_tensors(config, device);
        Ok(PairBatch {
            source_xyz,
            source_features,
            target_xyz,
            target_features,
            source_valid,
        })
    }

    pub fn from_samples<'a>(
        samples: impl IntoIterator<Item = &'a PairSample>,
        config: &ModelConfig,
        device: &Device,
    ) -> Result<PairBatch> {
        Self::from_frames(
            samples.into_iter().map(|s| (&s.source, &s.target)),
            config,
            device,
        )
    }

    /// Pairs `start..start + len` of the batch.
    pub fn narrow(&self, start: usize, len: usize) -> PairBatch {
        PairBatch {
            source_xyz: self.source_xyz.clone().narrow(0, start, len),
            source_features: self.source_features.clone().narrow(0, start, len),
            target_xyz: self.target_xyz.clone().narrow(0, start, len),
            target_features: self.target_features.clone().narrow(0, start, len),
            source_valid: self.source_valid.clone().narrow(0, start, len),
        }
    }

    /// The pairs at `rows`, in that order.
    pub fn select(&self, rows: &[usize]) -> PairBatch {
        let index = row_index(rows, &self.source_xyz.device());
        let pick3 = |t: &Tensor<3>| t.clone().select(0, index.clone());
        PairBatch {
            source_xyz: pick3(&self.source_xyz),
            source_features: pick3(&self.source_features),
            target_xyz: pick3(&self.target_xyz),
            target_features: pick3(&self.target_features),
            source_valid: self.source_valid.clone().select(0, index.clone()),
        }
    }

    pub fn len(&self) -> usize {
        self.source_xyz.dims()[0]
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// `rows` as an index tensor for `Tensor::select`.
pub(crate) fn row_index(rows: &[usize], device: &Device) -> Tensor<1, Int> {
    let rows: Vec<i64> = rows.iter().map(|&r| r as i64).collect();
    let n = rows.len();
    Tensor::from_data(TensorData::new(rows, [n]), device)
}
