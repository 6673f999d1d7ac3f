//! Typed errors of ronet-data. Every variant that comes from a file names the file and what is wrong.

use std::path::{Path, PathBuf};

use crate::geometry::Pose;

/// Result alias for ronet-data.
pub type Result<T, E = DataError> = std::result::Result<T, E>;

/// What can go wrong between files on disk and point arrays.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    // Not `source`: the message carries the cause, and a chained source would print it twice.
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },

    #[error(
        "{path}: radar file is {len_bytes} bytes, not a multiple of {point_bytes} ({fields} float32 fields per point)"
    )]
    MalformedRadarFile {
        path: PathBuf,
        len_bytes: u64,
        point_bytes: usize,
        fields: usize,
    },

    #[error("{path}: point {point} has a non-finite {field} ({value})")]
    NonFinitePoint {
        path: PathBuf,
        point: usize,
        field: &'static str,
        value: f32,
    },

    #[error(
        "{path}: point {point} has {field} = {value:e}, beyond ±{limit:e} (no radar measures that: \
         the file is corrupt or not float32 values)"
    )]
    PointOutOfRange {
        path: PathBuf,
        point: usize,
        field: &'static str,
        value: f32,
        limit: f32,
    },

    #[error("{path}: calib file has no `{key}` line")]
    MissingCalibKey { path: PathBuf, key: &'static str },

    #[error("{path}:{line}: calib `{key}` needs {expected} numbers: {message}")]
    MalformedCalib {
        path: PathBuf,
        line: usize,
        key: String,
        expected: usize,
        message: String,
    },

    #[error(
        "{path}: pose file holds no JSON object (expected odomToCamera, mapToCamera, UTMToCamera, one per line)"
    )]
    EmptyPoseFile { path: PathBuf },

    #[error("{path}: pose file is not valid JSON: {message}")]
    MalformedPoseJson { path: PathBuf, message: String },

    #[error("{path}: pose file has no `odomToCamera` object")]
    MissingOdomPose { path: PathBuf },

    #[error("{path}: `{key}` must be an array of 16 numbers (row-major 4x4): {message}")]
    MalformedPoseArray {
        path: PathBuf,
        key: String,
        message: String,
    },

    #[error("{path}:{line}: expected 12 numbers (row-major 3x4 pose), got {message}: `{content}`")]
    MalformedPoseLine {
        path: PathBuf,
        line: usize,
        message: String,
        content: String,
    },

    #[error("{path}{place}: not a rigid transform: {message}")]
    NotRigid {
        path: PathBuf,
        /// `:LINE` or ` (key)`.
        place: String,
        message: String,
    },

    #[error("{path}: {message}")]
    MalformedSequenceToml { path: PathBuf, message: String },

    #[error("{path}: {message}")]
    MalformedTimestamps { path: PathBuf, message: String },

    #[error("{path}: {message}")]
    MalformedClipsToml { path: PathBuf, message: String },

    #[error("{path}: not a ronet-train run config: {message}")]
    MalformedRunConfig { path: PathBuf, message: String },

    #[error("{path}: {count} poses for {frames} frames")]
    PoseCountMismatch {
        path: PathBuf,
        count: usize,
        frames: usize,
    },

    #[error("unknown point field `{name}` (known: x, y, z, rcs, v_r, v_r_compensated, time)")]
    UnknownField { name: String },

    #[error("{what} needs field `{field}`, but {source_name} only has [{available}]")]
    MissingField {
        what: String,
        field: String,
        source_name: String,
        available: String,
    },

    #[error(
        "{path}: not a VoD root (no radar/training/velodyne) nor a radar-sequence folder (no sequence.toml)"
    )]
    UnknownLayout { path: PathBuf },

    #[error("{path}: {message}")]
    Missing { path: PathBuf, message: String },

    #[error("frame {frame}: 0 points left after cropping; an empty frame cannot be sampled")]
    EmptyFrame { frame: String },

    #[error("{path}: {message}")]
    InvalidArgument { path: PathBuf, message: String },

    #[error("{path}{}: {message}", byte_at(.offset))]
    MalformedBag {
        path: PathBuf,
        /// Where in the file, when known.
        offset: Option<u64>,
        message: String,
    },
}

fn byte_at(offset: &Option<u64>) -> String {
    offset.map_or(String::new(), |o| format!(" (byte {o})"))
}

impl DataError {
    /// `pose` if it is rigid ([`crate::geometry::rigid_violation`]), else [`DataError::NotRigid`]
    /// at `path` + `place` (`:LINE`, `` (`key`)``): the one check of every pose reader.
    pub(crate) fn unless_rigid(
        pose: Pose,
        path: &Path,
        place: impl FnOnce() -> String,
    ) -> Result<Pose> {
        match crate::geometry::rigid_violation(&pose) {
            Some(message) => Err(DataError::NotRigid {
                path: path.to_owned(),
                place: place(),
                message,
            }),
            None => Ok(pose),
        }
    }

    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            error: source,
        }
    }
}
