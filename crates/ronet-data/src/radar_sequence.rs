//! The generic radar-sequence folder (docs/architecture.md §2.3), for other datasets and
//! `vod-real-xyz`:
//!
//! ```text
//! <seq>/sequence.toml      name, fields = ["x","y","z", ...], frames, frame_rate_hz, source [, split]
//! <seq>/frames/NNNNNN.bin  float32 LE, len(fields) values per point
//! <seq>/poses.txt          KITTI 3x4 row-major per line: pose of frame k in frame 0
//! <seq>/calib.txt          optional KITTI-style calib (P2, Tr_velo_to_cam) enabling the FoV crop
//! <seq>/timestamps.txt     optional: the time of each frame in seconds, one per line, increasing
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::clips::Split;
use crate::cloud::{Field, field_list};
use crate::error::{DataError, Result};
use crate::geometry::Pose;
use crate::kitti_poses::read_kitti_poses;
use crate::vod::Calib;

fn unassigned() -> Split {
    Split::Unassigned
}

/// The contents of `sequence.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequenceMeta {
    pub name: String,
    pub fields: Vec<String>,
    pub frames: usize,
    pub frame_rate_hz: f64,
    #[serde(default)]
    pub source: String,
    #[serde(default = "unassigned")]
    pub split: Split,
}

/// An opened radar-sequence folder.
#[derive(Debug, Clone)]
pub struct RadarSequenceDir {
    pub dir: PathBuf,
    pub meta: SequenceMeta,
    pub fields: Vec<Field>,
}

impl RadarSequenceDir {
    pub fn detect(dir: &Path) -> bool {
        dir.join("sequence.toml").is_file()
    }

    pub fn open(dir: &Path) -> Result<RadarSequenceDir> {
        let path = dir.join("sequence.toml");
        let text = std::fs::read_to_string(&path).map_err(|e| DataError::io(&path, e))?;
        let bad = |message: String| DataError::MalformedSequenceToml {
            path: path.clone(),
            message,
        };
        let meta: SequenceMeta = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
        let fields = meta
            .fields
            .iter()
            .map(|name| Field::parse(name))
            .collect::<Result<Vec<_>>>()
            .map_err(|e| bad(e.to_string()))?;
        if !fields.starts_with(&[Field::X, Field::Y, Field::Z]) {
            return Err(bad(format!(
                "fields must start with x, y, z, got [{}]",
                field_list(&fields)
            )));
        }
        if !(meta.frame_rate_hz.is_finite() && meta.frame_rate_hz > 0.0) {
            return Err(bad(format!(
                "frame_rate_hz must be positive, got {}",
                meta.frame_rate_hz
            )));
        }
        Ok(RadarSequenceDir {
            dir: dir.to_owned(),
            meta,
            fields,
        })
    }

    pub fn frame_name(k: usize) -> String {
        format!("{k:06}")
    }

    pub fn frame_path(&self, k: usize) -> PathBuf {
        self.dir
            .join("frames")
            .join(format!("{}.bin", Self::frame_name(k)))
    }

    pub fn poses_path(&self) -> PathBuf {
        self.dir.join("poses.txt")
    }

    /// Whether the folder has ground truth (`poses.txt`).
    pub fn has_poses(&self) -> bool {
        self.poses_path().is_file()
    }

    /// `poses.txt`, checked to hold one pose per frame of `sequence.toml`.
    pub fn read_poses(&self) -> Result<Vec<Pose>> {
        let path = self.poses_path();
        if !path.exists() {
            return Err(DataError::Missing {
                path,
                message: "no poses.txt: this folder has no ground truth (a bag converted without \
                          --gt-topic); `ronet-eval --data FOLDER --method …` runs odometry on it \
                          without scoring"
                    .into(),
            });
        }
        let poses = read_kitti_poses(&path)?;
        if poses.len() != self.meta.frames {
            return Err(DataError::PoseCountMismatch {
                path,
                count: poses.len(),
                frames: self.meta.frames,
            });
        }
        Ok(poses)
    }

    pub fn timestamps_path(&self) -> PathBuf {
        self.dir.join("timestamps.txt")
    }

    /// The time of each frame in seconds: `timestamps.txt` when the folder has one (one number per
    /// frame of `sequence.toml`, finite and strictly increasing), else `k / frame_rate_hz`.
    pub fn read_times(&self) -> Result<Vec<f64>> {
        let path = self.timestamps_path();
        if !path.is_file() {
            let rate = self.meta.frame_rate_hz;
            return Ok((0..self.meta.frames).map(|k| k as f64 / rate).collect());
        }
        let text = std::fs::read_to_string(&path).map_err(|e| DataError::io(&path, e))?;
        let bad = |message: String| DataError::MalformedTimestamps {
            path: path.clone(),
            message,
        };
        let lines: Vec<(usize, &str)> = (text.lines().map(str::trim).enumerate())
            .filter(|(_, line)| !line.is_empty())
            .collect();
        if lines.len() != self.meta.frames {
            return Err(bad(format!(
                "{} times for the {} frames of sequence.toml",
                lines.len(),
                self.meta.frames
            )));
        }
        let mut times = Vec::with_capacity(self.meta.frames);
        for (i, line) in lines {
            let t: f64 = line
                .parse()
                .ok()
                .filter(|t: &f64| t.is_finite())
                .ok_or_else(|| bad(format!("line {}: `{line}` is not a time in seconds", i + 1)))?;
            if let Some(&prev) = times.last()
                && t <= prev
            {
                return Err(bad(format!(
                    "line {}: {t} does not come after {prev}; times must increase",
                    i + 1
                )));
            }
            times.push(t);
        }
        Ok(times)
    }

    /// `calib.txt` if the folder has one.
    pub fn read_calib(&self) -> Result<Option<Calib>> {
        let path = self.dir.join("calib.txt");
        if path.is_file() {
            Calib::read(&path).map(Some)
        } else {
            Ok(None)
        }
    }
}
