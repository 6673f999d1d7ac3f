//! ronet-train: training CAO-RONet from one complete TOML config per experiment.
//!
//! * [`config`]: the experiment config ([`TrainConfig`]), model preset + overrides, Adam settings;
//! * [`trainer`]: the training loop ([`train`]) and the backends;
//! * [`run`]: the run directory (best and last checkpoints, resumable state, metrics, log).

pub mod config;
pub mod error;
pub mod run_dir;
pub mod trainer;

pub use config::TrainConfig;
pub use error::{Result, TrainError};
pub use ronet_model::Backend;
pub use run_dir::RunDir;
pub use trainer::{Outcome, TrainOptions, train};
