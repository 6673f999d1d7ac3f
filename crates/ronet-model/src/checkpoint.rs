//! Checkpoints: `NAME.bpk` (Burn's burnpack weights) plus `NAME.toml` (the resolved
//! [`ModelConfig`]) beside it, both written atomically (temp file + rename), so a crash never leaves
//! a half-written file under the final name. [`load`] rebuilds the exact network from the TOML and
//! refuses weights that do not fit it.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use ronet_data::output::write_atomic;

use crate::config::ModelConfig;
use crate::error::{ModelError, Result};
use crate::network::CaoRonet;

/// The config file beside a weights file: `model.bpk` → `model.toml`.
pub fn config_path(weights: &Path) -> PathBuf {
    weights.with_extension("toml")
}

/// Writes `path` (weights, should end in `.bpk`) and its config TOML beside it.
pub fn save(model: &CaoRonet, path: &Path) -> Result<()> {
    let config = model.config();
    let header = format!(
        "# ronet-model checkpoint config for {} ({} parameters)\n",
        path.file_name()
            .map(|n| n.to_string_lossy())
            .unwrap_or_default(),
        crate::summary::count_trainable(model)
    );
    // `valid()` first: it folds the BatchNorm running statistics' pending update into their value
    // (a `RunningState` records its value one update late), so a checkpoint written mid-training
    // holds the statistics the model actually has.
    let bytes = model
        .valid()
        .into_record()
        .into_bytes()
        .map_err(|e| ModelError::BadWeights {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    write_atomic(
        &config_path(path),
        format!("{header}{}", config.to_toml()).as_bytes(),
    )?;
    write_atomic(path, &bytes)?;
    Ok(())
}

/// Reads the config beside `path`, builds that network on `device` and loads the weights.
pub fn load(path: &Path, device: &Device) -> Result<CaoRonet> {
    let config = load_config(path)?;
    let bytes = std::fs::read(path).map_err(|error| ModelError::Io {
        path: path.into(),
        error,
    })?;
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes)).map_err(|e| {
        ModelError::BadWeights {
            path: path.into(),
            message: e.to_string(),
        }
    })?;
    config
        .init(device)
        .try_load_record(record)
        .map_err(|e| ModelError::Mismatch {
            path: path.into(),
            preset: config.preset.clone(),
            message: e.to_string(),
        })
}

/// The [`ModelConfig`] stored beside the weights `path`.
pub fn load_config(path: &Path) -> Result<ModelConfig> {
    let config_file = config_path(path);
    if !config_file.is_file() {
        return Err(ModelError::MissingConfig {
            weights: path.into(),
            config: config_file,
        });
    }
    let text = std::fs::read_to_string(&config_file).map_err(|error| ModelError::Io {
        path: config_file.clone(),
        error,
    })?;
    ModelConfig::from_toml(&text, &config_file.display().to_string())
}
