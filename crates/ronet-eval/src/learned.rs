//! The learned model as an [`Odometer`]: each scan sampled as the network was trained (FPS from
//! point 0 to exactly N points, the model's features), the pairs run through the
//! [`StreamingNetwork`] (batched over a whole sequence).

use std::path::Path;

use burn::prelude::*;
use rayon::prelude::*;
use ronet_data::{CropConfig, Field, PreprocessConfig, SampledFrame};
use ronet_model::{CaoRonet, StreamingNetwork};

use crate::error::Result;
use crate::odometry::{Odometer, Scan, Step};

/// The method name of the learned model in reports and JSON.
pub const METHOD_NAME: &str = "ronet";

/// A CAO-RONet model as a method.
#[derive(Debug)]
pub struct Learned {
    network: StreamingNetwork,
    preprocess: PreprocessConfig,
    /// Pairs per network call in [`Odometer::run`].
    batch: usize,
}

impl Learned {
    /// `model` on `device` (inference mode), scans sampled with `preprocess` (its crop is the
    /// caller's: [`crate::evaluate`] crops every scan once for all methods).
    pub fn new(
        model: CaoRonet,
        device: &Device,
        preprocess: PreprocessConfig,
        batch: usize,
    ) -> Learned {
        Learned {
            network: StreamingNetwork::new(model, device),
            preprocess,
            batch,
        }
    }

    /// A checkpoint (`model.bpk` + `model.toml`), for data cropped with `crop`.
    pub fn load(ckpt: &Path, device: &Device, crop: &CropConfig, batch: usize) -> Result<Learned> {
        let model = ronet_model::checkpoint::load(ckpt, device)?;
        let preprocess = model.config().preprocess(crop);
        Ok(Learned::new(model, device, preprocess, batch))
    }

    /// How a cropped scan becomes the network's input.
    pub fn preprocess(&self) -> &PreprocessConfig {
        &self.preprocess
    }
}

fn sample(preprocess: &PreprocessConfig, scan: &Scan) -> Result<SampledFrame> {
    Ok(preprocess.sample(&scan.cloud, 0, &scan.name)?)
}

impl Odometer for Learned {
    fn name(&self) -> &str {
        METHOD_NAME
    }

    fn required_fields(&self) -> Vec<Field> {
        self.preprocess.features.clone()
    }

    fn reset(&mut self) {
        self.network.reset();
    }

    fn push(&mut self, scan: &Scan) -> Result<Option<Step>> {
        let frame = sample(&self.preprocess, scan)?;
        Ok(self.network.push(frame)?.map(Step::predicted))
    }

    fn run(&mut self, scans: &[Scan]) -> Result<Vec<Step>> {
        let preprocess = &self.preprocess;
        let frames = scans
            .par_iter()
            .map(|scan| sample(preprocess, scan))
            .collect::<Result<Vec<_>>>()?;
        let poses = self.network.run_sequence(&frames, self.batch)?;
        Ok(poses.into_iter().map(Step::predicted).collect())
    }
}
