//! Errors of the model crate.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("--backend: {0}")]
    BackendUnavailable(String),
    #[error("unknown model preset `{0}` (known: paper, small, tiny, authors-code)")]
    UnknownPreset(String),
    #[error("invalid model config: {0}")]
    InvalidConfig(String),
    #[error("{path}: not a valid model config: {message}")]
    ConfigParse { path: PathBuf, message: String },
    #[error("{weights}: no model config beside it (expected {config})")]
    MissingConfig { weights: PathBuf, config: PathBuf },
    #[error(
        "{path}: {what} does not match the checksum recorded when the checkpoint was saved \
         (CRC-32 {found:08x}, recorded {recorded:08x}): {hint}"
    )]
    ChecksumMismatch {
        path: PathBuf,
        what: &'static str,
        found: u32,
        recorded: u32,
        hint: &'static str,
    },
    #[error("{path}: cannot read checkpoint weights: {message}")]
    BadWeights { path: PathBuf, message: String },
    #[error(
        "{path}: the weights do not fit the network of its config (preset `{preset}`): {message}"
    )]
    Mismatch {
        path: PathBuf,
        preset: String,
        message: String,
    },
    #[error(transparent)]
    Data(#[from] ronet_data::error::DataError),
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("model needs feature `{feature:?}`, which {source_name} does not have")]
    MissingFeature {
        feature: ronet_data::cloud::Field,
        source_name: String,
    },
    #[error("frame has {got} points, the model expects {expected} (num_points)")]
    WrongPointCount { got: usize, expected: usize },
    #[error("frame has {got} features per point, the model expects {expected}")]
    WrongFeatureCount { got: usize, expected: usize },
}

pub type Result<T, E = ModelError> = std::result::Result<T, E>;
