//! Training errors: each names the file, the step or the setting that is wrong.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },

    #[error("{path}: {message}")]
    Config { path: PathBuf, message: String },

    #[error(transparent)]
    Data(#[from] ronet_data::DataError),

    #[error(transparent)]
    Model(#[from] ronet_model::ModelError),

    #[error(transparent)]
    Eval(#[from] ronet_eval::EvalError),

    #[error(
        "{run_dir} already holds a run (last checkpoint at epoch {epoch}); pass --resume to continue it, or choose another --run-dir"
    )]
    RunExists { run_dir: PathBuf, epoch: usize },

    #[error(
        "{run_dir} holds a run's files ({files}) but no resumable checkpoint (last/state.toml); pass --overwrite to replace them, or choose another --run-dir"
    )]
    RunWithoutCheckpoint { run_dir: PathBuf, files: String },

    #[error(
        "{run_dir} is in use by another ronet-train (run.lock holds process {holder}); wait for it, or choose another --run-dir"
    )]
    RunLocked { run_dir: PathBuf, holder: String },

    #[error("{run_dir}: nothing to resume (no `last/` checkpoint); start without --resume")]
    NothingToResume { run_dir: PathBuf },

    #[error(
        "{run_dir}/config.toml was changed after the run wrote it (its values are not those its epochs were trained with); restore it, or start a new run"
    )]
    RunConfigEdited { run_dir: PathBuf },

    #[error(
        "{run_dir}/config.toml differs from {config} in `{key}`; resume with the run's own config (or start a new run)"
    )]
    ResumeConfigMismatch {
        run_dir: PathBuf,
        config: PathBuf,
        key: String,
    },

    #[error(
        "{ckpt}: cannot start from this checkpoint: its network differs from the run's in `{key}` ({detail}); choose a checkpoint of the same model, or change the run's [model] to match"
    )]
    IncompatibleInit {
        ckpt: PathBuf,
        key: String,
        detail: String,
    },

    #[error("{path}: corrupt or foreign checkpoint state: {message}")]
    BadState { path: PathBuf, message: String },

    #[error(
        "non-finite loss ({value}) at epoch {epoch}, step {step}: stopped; {} (lower optimizer.lr or set optimizer.grad_clip_norm)",
        kept.as_ref().map_or("no checkpoint had been written yet".to_owned(), |k| format!("the last good checkpoint is kept in {}", k.display()))
    )]
    NonFiniteLoss {
        value: f32,
        epoch: usize,
        step: usize,
        kept: Option<PathBuf>,
    },

    #[error(
        "validation gave no segments (sequences {sequences} are shorter than the protocol's shortest length); choose longer validation sequences"
    )]
    NoValidationSegments { sequences: String },
}

impl TrainError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, error: std::io::Error) -> TrainError {
        TrainError::Io {
            path: path.into(),
            error,
        }
    }
}

pub type Result<T, E = TrainError> = std::result::Result<T, E>;
