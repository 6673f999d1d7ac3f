//! Typed errors of ronet-eval: each names the input that failed.

use std::path::PathBuf;

pub type Result<T, E = EvalError> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Data(#[from] ronet_data::DataError),

    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },

    #[error(
        "{path}:{line}: expected 8 numbers `t x y z qx qy qz qw` (TUM), got {message}: `{content}`"
    )]
    MalformedTumLine {
        path: PathBuf,
        line: usize,
        message: String,
        content: String,
    },

    #[error(
        "{path}:{line}: timestamp {time} is not after the previous pose's {previous} (TUM times must increase)"
    )]
    TimeNotIncreasing {
        path: PathBuf,
        line: usize,
        time: f64,
        previous: f64,
    },

    #[error(
        "sequence `{sequence}`: the {timed} has timestamps (TUM) and the {untimed} none (KITTI), so \
         their poses cannot be paired by time, and pairing them by line would score poses of \
         different times against each other; give both as TUM, or both as KITTI with one pose per \
         line for the same frames"
    )]
    MixedTimestamps {
        sequence: String,
        timed: &'static str,
        untimed: &'static str,
    },

    #[error(
        "sequence `{sequence}`: no estimate pose lies within {max_dt_s} s of a ground-truth pose \
         (the estimate's times run {est_first}..{est_last} s, the ground truth's {gt_first}..{gt_last} s; \
         --max-time-diff widens the tolerance)"
    )]
    NoTimeMatch {
        sequence: String,
        max_dt_s: f64,
        est_first: f64,
        est_last: f64,
        gt_first: f64,
        gt_last: f64,
    },

    #[error("{path}:{line}: not a rotation: {message}")]
    NotARotation {
        path: PathBuf,
        line: usize,
        message: String,
    },

    #[error("{path}: no poses")]
    EmptyTrajectory { path: PathBuf },

    #[error(
        "sequence `{sequence}`: the estimate has {est} poses, the ground truth only {gt} \
         (pass --allow-longer to ignore the extra poses)"
    )]
    EstimateLonger {
        sequence: String,
        est: usize,
        gt: usize,
    },

    #[error("sequence `{name}` is in {present} but not in {absent}")]
    UnpairedSequence {
        name: String,
        present: String,
        absent: String,
    },

    #[error("sequence `{name}` has two trajectories: {first} and {second}")]
    DuplicateSequence {
        name: String,
        first: PathBuf,
        second: PathBuf,
    },

    #[error("{path}: no trajectory files (*.txt, *.kitti, *.tum, or folders with poses.txt)")]
    NoTrajectories { path: PathBuf },

    #[error("{path}: {message}")]
    MalformedProtocol { path: PathBuf, message: String },

    #[error("invalid protocol: {0}")]
    InvalidProtocol(String),

    #[error(
        "method {method} needs {}, but sequence `{sequence}` only has [{fields}]",
        describe_field(*.field)
    )]
    MissingField {
        method: String,
        field: ronet_data::Field,
        sequence: String,
        fields: String,
    },

    #[error("unknown method `{name}` (known: {known})")]
    UnknownMethod { name: String, known: String },

    #[error(
        "constant-velocity repeats the mean step of the training split, and there is none here (no train sequences in the data)"
    )]
    NoMeanStep,

    #[error(transparent)]
    Model(#[from] ronet_model::ModelError),

    // Not `source`: the message carries the cause, and a chained source would print it twice.
    #[error("{method} on sequence `{sequence}`: {error}")]
    Method {
        method: String,
        sequence: String,
        error: Box<EvalError>,
    },

    #[error("plot {path}: {message}")]
    Plot { path: PathBuf, message: String },
}

/// A point field as a method's need is worded.
fn describe_field(field: ronet_data::Field) -> String {
    match field {
        ronet_data::Field::Vr => "radial velocities (v_r)".into(),
        other => format!("the point field `{other}`"),
    }
}

impl EvalError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            error: source,
        }
    }
}
