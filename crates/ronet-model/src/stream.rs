//! Streaming inference: frame in, relative pose out, with the clip window kept across calls.
//!
//! The window follows docs/architecture.md §3.9: with `window = "clip"` it is emptied every L pairs
//! counted from the sequence start (pairs 0, L, 2L, …), with `"sliding"` it keeps the last L
//! states; both start empty at every new sequence ([`StreamingNetwork::reset`]). It holds the raw states g
//! (the refined ones with `compat = "authors-code"`, [`CaoRonet::refine_newest`]). This is what
//! `ronet-eval --ckpt` and the trainer's validation call.

use burn::prelude::*;
use ronet_data::geometry::Pose;
use ronet_data::preprocess::SampledFrame;

use crate::batch::{PairBatch, check_frame};
use crate::error::Result;
use crate::network::{CaoRonet, Window, window_start};
use crate::pose::output_poses;

#[derive(Debug)]
pub struct StreamingNetwork {
    model: CaoRonet,
    device: Device,
    previous: Option<SampledFrame>,
    window: Window,
}

impl StreamingNetwork {
    /// Inference runs on `device` without autodiff (a training device is stripped of it, so
    /// BatchNorm uses its running statistics); the model is moved there.
    pub fn new(model: CaoRonet, device: &Device) -> StreamingNetwork {
        let device = device.clone().without_autodiff();
        StreamingNetwork {
            model: model.valid().to_device(&device),
            device,
            previous: None,
            window: Window::default(),
        }
    }

    pub fn model(&self) -> &CaoRonet {
        &self.model
    }

    /// Starts a new sequence: forgets the previous frame and the window.
    pub fn reset(&mut self) {
        self.previous = None;
        self.window = Window::default();
    }

    /// Feeds the next frame of the sequence. Returns `T = frame_k+1_from_frame_k` from the second
    /// frame on (None for the first).
    pub fn push(&mut self, frame: SampledFrame) -> Result<Option<Pose>> {
        check_frame(&frame, self.model.config())?;
        let Some(previous) = self.previous.replace(frame) else {
            return Ok(None);
        };
        let current = self.previous.as_ref().expect("just stored");
        let config = self.model.config();
        let batch = PairBatch::from_frames([(&previous, current)], config, &self.device)?;
        let encoding = self.model.encode_pairs(&batch);
        let refined = self.model.advance_window(&mut self.window, encoding.state);
        let output = self.model.predict(encoding.pooled, refined);
        Ok(output_poses(&output).pop())
    }

    /// All relative poses of one sequence (`frames.len() − 1` of them), the same as pushing the
    /// frames one by one after a reset, but with the per-pair network batched `batch_size` pairs at
    /// a time and the windows of equal length refined together.
    pub fn run_sequence(
        &mut self,
        frames: &[SampledFrame],
        batch_size: usize,
    ) -> Result<Vec<Pose>> {
        self.reset();
        if frames.len() < 2 {
            return Ok(Vec::new());
        }
        let config = self.model.config().clone();
        let (mut pooled, mut states) = (Vec::new(), Vec::new());
        for chunk in frames
            .windows(2)
            .collect::<Vec<_>>()
            .chunks(batch_size.max(1))
        {
            let batch = PairBatch::from_frames(
                chunk.iter().map(|w| (&w[0], &w[1])),
                &config,
                &self.device,
            )?;
            let encoding = self.model.encode_pairs(&batch);
            pooled.push(encoding.pooled);
            states.push(encoding.state);
        }
        let (pooled, states) = (Tensor::cat(pooled, 0), Tensor::cat(states, 0)); // [P, D]
        let pairs = frames.len() - 1;
        let (kind, length) = (config.clip_window.window, config.clip_window.length);
        let mut poses = vec![Pose::identity(); pairs];
        // What each pair's window keeps of its state; a window's pairs are refined in order, so
        // every earlier state of a window of length t is final when the windows of length t run.
        let mut kept: Vec<Tensor<2>> = (0..pairs).map(|p| states.clone().narrow(0, p, 1)).collect();
        for t in 1..=length.min(pairs) {
            let group: Vec<usize> = (0..pairs)
                .filter(|&p| p + 1 - window_start(kind, length, p) == t)
                .collect();
            if group.is_empty() {
                continue;
            }
            let windows: Vec<Tensor<3>> = group
                .iter()
                .map(|&p| Tensor::cat(kept[p + 1 - t..=p].to_vec(), 0).unsqueeze_dim(0))
                .collect();
            let (refined, keep) = self.model.refine_newest(Tensor::cat(windows, 0)); // [G, t, D]
            let rows = Tensor::from_data(
                TensorData::new(
                    group.iter().map(|&p| p as i64).collect::<Vec<_>>(),
                    [group.len()],
                ),
                &self.device,
            );
            let output = self.model.predict(pooled.clone().select(0, rows), refined);
            for (i, (&p, pose)) in group.iter().zip(output_poses(&output)).enumerate() {
                poses[p] = pose;
                kept[p] = keep.clone().narrow(0, i, 1);
            }
        }
        Ok(poses)
    }
}
