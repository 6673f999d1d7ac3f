//! ronet-train: training CAO-RONet from one complete TOML config per experiment.
//!
//! * [`config`]: the experiment config ([`TrainConfig`]), model preset + overrides, Adam settings;
//! * [`trainer`]: the training loop ([`train`]) in its phases;
//! * [`setup`]: what a run prepares once (data, clips, input scaling, the plan);
//! * [`curves`]: the learning curves (validation and training fit against pairs seen);
//! * [`run_dir`]: the run directory (best and last checkpoints, resumable state, metrics, log);
//! * `resume`: where a run starts (fresh, resumed, or refused); `progress`: the bars and peak memory.

pub mod config;
pub mod curves;
pub mod error;
mod progress;
mod resume;
pub mod run_dir;
pub mod setup;
pub mod trainer;

pub use config::TrainConfig;
pub use error::{Result, TrainError};
pub use ronet_model::Backend;
pub use run_dir::RunDir;
pub use trainer::{Outcome, TrainOptions, train};
