//! Checkpoints: `NAME.bpk` (Burn's burnpack weights) plus `NAME.toml` (the resolved
//! [`ModelConfig`]) beside it, both written atomically (temp file + rename), so a crash never leaves
//! a half-written file under the final name. [`load`] rebuilds the exact network from the TOML and
//! refuses weights that do not fit it.
//!
//! The TOML ends with a `[checksum]` table: the CRC-32 of the `.bpk` bytes and of the config as
//! ronet writes it. [`load`] verifies both, so a corrupted weights file or an edited config (e.g.
//! `features` in another order, which would load and silently compute something else) is refused.
//! Checkpoints written before the table existed load unverified. To run a deliberately edited
//! config, delete its `config_crc32` line.
//!
//! The weights are the network's alone. Training writes the learnable loss weights beside them,
//! `NAME.loss.bpk` ([`save_trainee`]), so that a resume or a warm start continues the objective;
//! checkpoints written while the loss weights were part of the network hold them inside and still
//! load ([`load`] sets them aside, [`load_loss_weights`] reads them).

use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use ronet_data::output::write_atomic;

use crate::config::ModelConfig;
use crate::error::{ModelError, Result};
use crate::loss::{LossWeights, NamedLossWeights};
use crate::network::CaoRonet;
use crate::training::Trainee;

/// The weights file of a checkpoint in a folder (a run, `last/`, an import): `model.toml` beside it.
pub const WEIGHTS_FILE: &str = ronet_data::run_layout::WEIGHTS;

/// The weights a `--ckpt` names: a checkpoint folder's `model.bpk`, or the file itself.
pub fn weights_path(ckpt: &Path) -> PathBuf {
    if ckpt.is_dir() {
        ckpt.join(WEIGHTS_FILE)
    } else {
        ckpt.to_path_buf()
    }
}

/// The config file beside a weights file: `model.bpk` → `model.toml`.
pub fn config_path(weights: &Path) -> PathBuf {
    weights.with_extension("toml")
}

/// The loss weights beside a weights file: `model.bpk` → `model.loss.bpk`.
pub fn loss_weights_path(weights: &Path) -> PathBuf {
    weights.with_extension("loss.bpk")
}

/// [`save`] of the network, and its loss weights beside it ([`loss_weights_path`]).
pub fn save_trainee(trainee: &Trainee, path: &Path) -> Result<()> {
    let loss = loss_weights_path(path);
    let bytes = NamedLossWeights {
        loss_weights: trainee.loss_weights.clone(),
    }
    .into_record()
    .into_bytes()
    .map_err(|e| ModelError::BadWeights {
        path: loss.clone(),
        message: e.to_string(),
    })?;
    save(&trainee.network, path)?;
    write_atomic(&loss, &bytes)?;
    Ok(())
}

/// The loss weights training left with the weights `path`: its `NAME.loss.bpk`, or inside the
/// weights of an older checkpoint; None when neither has them (a model for inference).
pub fn load_loss_weights(path: &Path, device: &Device) -> Result<Option<LossWeights>> {
    let beside = loss_weights_path(path);
    if !beside.is_file() {
        return loss_weights_in(path, read(path)?, device);
    }
    match loss_weights_in(&beside, read(&beside)?, device)? {
        Some(weights) => Ok(Some(weights)),
        None => Err(ModelError::BadWeights {
            path: beside,
            message: "holds no loss_weights.w_t and loss_weights.w_q".into(),
        }),
    }
}

/// The loss weights in the burnpack `bytes` of `file`, if it holds them.
fn loss_weights_in(file: &Path, bytes: Vec<u8>, device: &Device) -> Result<Option<LossWeights>> {
    let record = record_of(file, bytes)?.allow_unused(true);
    let fresh = NamedLossWeights {
        loss_weights: LossWeights::new(device),
    };
    Ok(fresh.try_load_record(record).ok().map(|n| n.loss_weights))
}

/// The network of `path` with its loss weights ([`load_loss_weights`]), or fresh ones where it
/// has none.
pub fn load_trainee(path: &Path, device: &Device) -> Result<Trainee> {
    let network = load(path, device)?;
    Ok(match load_loss_weights(path, device)? {
        Some(loss_weights) => Trainee {
            network,
            loss_weights,
        },
        None => Trainee::new(network, device),
    })
}

fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|error| ModelError::Io {
        path: path.into(),
        error,
    })
}

fn record_of(path: &Path, bytes: Vec<u8>) -> Result<ModuleRecord> {
    ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes)).map_err(|e| ModelError::BadWeights {
        path: path.into(),
        message: e.to_string(),
    })
}

/// Writes `path` (weights, should end in `.bpk`) and its config TOML beside it.
pub fn save(model: &CaoRonet, path: &Path) -> Result<()> {
    let config = model.config();
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy())
        .unwrap_or_default();
    let header = format!(
        "# ronet-model checkpoint config for {name} ({} parameters)\n",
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
    let text = config.to_toml();
    let checksum = format!(
        "\n[checksum]\n# CRC-32 of {name} and of the config above, verified on load\nweights_crc32 = \"{:08x}\"\nconfig_crc32 = \"{:08x}\"\n",
        crc32fast::hash(&bytes),
        crc32fast::hash(text.as_bytes())
    );
    write_atomic(
        &config_path(path),
        format!("{header}{text}{checksum}").as_bytes(),
    )?;
    write_atomic(path, &bytes)?;
    Ok(())
}

/// The `[checksum]` table of a checkpoint's TOML (each value absent in older checkpoints).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Checksums {
    weights: Option<u32>,
    config: Option<u32>,
}

/// Splits a checkpoint's TOML into the config and its checksums, verifying the config's.
fn parse_checkpoint_toml(text: &str, config_file: &Path) -> Result<(ModelConfig, Checksums)> {
    let origin = config_file.display().to_string();
    let parse_error = |message: String| ModelError::ConfigParse {
        path: config_file.into(),
        message,
    };
    let mut table: toml::Table = toml::from_str(text).map_err(|e| parse_error(e.to_string()))?;
    let mut sums = Checksums::default();
    if let Some(value) = table.remove("checksum") {
        let toml::Value::Table(sum_table) = value else {
            return Err(parse_error("`checksum` must be a table".into()));
        };
        for (key, value) in sum_table {
            let slot = match key.as_str() {
                "weights_crc32" => &mut sums.weights,
                "config_crc32" => &mut sums.config,
                _ => return Err(parse_error(format!("unknown key `checksum.{key}`"))),
            };
            let hex = value.as_str().and_then(|s| u32::from_str_radix(s, 16).ok());
            *slot = Some(hex.ok_or_else(|| {
                parse_error(format!("`checksum.{key}` must be 8 hex digits in quotes"))
            })?);
        }
    }
    let config = ModelConfig::from_toml(&toml::to_string(&table).expect("a table"), &origin)?;
    if let Some(recorded) = sums.config {
        let found = crc32fast::hash(config.to_toml().as_bytes());
        if found != recorded {
            return Err(ModelError::ChecksumMismatch {
                path: config_file.into(),
                what: "the config",
                found,
                recorded,
                hint: "a value was changed since the weights were saved, and the weights would \
                       compute something else with it (to use an edited config on purpose, delete \
                       the `config_crc32` line)",
            });
        }
    }
    Ok((config, sums))
}

/// Reads the config beside `path`, builds that network on `device` and loads the weights.
pub fn load(path: &Path, device: &Device) -> Result<CaoRonet> {
    let (config, sums) = read_config(path)?;
    let bytes = read(path)?;
    if let Some(recorded) = sums.weights {
        let found = crc32fast::hash(&bytes);
        if found != recorded {
            return Err(ModelError::ChecksumMismatch {
                path: path.into(),
                what: "the weights file",
                found,
                recorded,
                hint: "it was corrupted or replaced after saving; use an intact copy",
            });
        }
    }
    let network = config.init(device);
    let record = record_of(path, bytes.clone())?;
    let held = record.len();
    network.clone().try_load_record(record).or_else(|strict| {
        // An older checkpoint: the network's tensors and exactly the two loss weights.
        let tensors = network.clone().into_record().len();
        let legacy = held == tensors + 2
            && loss_weights_in(path, bytes.clone(), device).is_ok_and(|w| w.is_some());
        if !legacy {
            return Err(ModelError::Mismatch {
                path: path.into(),
                preset: config.preset.clone(),
                message: strict.to_string(),
            });
        }
        network
            .try_load_record(record_of(path, bytes)?.allow_unused(true))
            .map_err(|e| ModelError::Mismatch {
                path: path.into(),
                preset: config.preset.clone(),
                message: e.to_string(),
            })
    })
}

/// The [`ModelConfig`] stored beside the weights `path` (its checksum verified).
pub fn load_config(path: &Path) -> Result<ModelConfig> {
    Ok(read_config(path)?.0)
}

fn read_config(path: &Path) -> Result<(ModelConfig, Checksums)> {
    let config_file = config_path(path);
    if !config_file.is_file() {
        return Err(ModelError::MissingConfig {
            weights: path.into(),
            config: config_file,
        });
    }
    read_config_with_checksums(&config_file)
}

/// A model config TOML: a checkpoint's (its `config_crc32` verified) or one written by hand.
pub fn read_config_file(config_file: &Path) -> Result<ModelConfig> {
    Ok(read_config_with_checksums(config_file)?.0)
}

fn read_config_with_checksums(config_file: &Path) -> Result<(ModelConfig, Checksums)> {
    let text = std::fs::read_to_string(config_file).map_err(|error| ModelError::Io {
        path: config_file.into(),
        error,
    })?;
    parse_checkpoint_toml(&text, config_file)
}
