//! Trajectory inputs of `ronet-eval --est/--gt`: a file, a folder of per-sequence files paired by file
//! stem (`delft_4.txt`), or a folder of radar-sequence folders (their `poses.txt`, named by folder).

use std::path::{Path, PathBuf};

use ronet_data::radar_sequence::RadarSequenceDir;

use crate::error::{EvalError, Result};
use crate::trajectory::{Trajectory, TrajectoryFormat};

/// A trajectory with the sequence name it goes by.
#[derive(Debug, Clone)]
pub struct NamedTrajectory {
    pub name: String,
    pub path: PathBuf,
    pub trajectory: Trajectory,
    /// A radar-sequence folder's frame times (`timestamps.txt`, else k / frame_rate_hz): its
    /// `poses.txt` pairs by time with a TUM estimate, by line with a KITTI one.
    pub frame_times: Option<Vec<f64>>,
}

impl NamedTrajectory {
    /// Gives a radar-sequence folder's poses its frame times when `other` has timestamps, so
    /// that the two pair by time.
    pub fn times_like(&mut self, other: &NamedTrajectory) {
        if other.trajectory.timestamps.is_some()
            && self.trajectory.timestamps.is_none()
            && let Some(times) = &self.frame_times
        {
            self.trajectory.timestamps = Some(times.clone());
        }
    }
}

/// Orders `delft_4` before `delft_12`.
pub fn natural_key(s: &str) -> Vec<(String, u64)> {
    let mut out = Vec::new();
    let mut text = String::new();
    let mut digits = String::new();
    for c in s.chars() {
        if c.is_ascii_digit() {
            digits.push(c);
        } else {
            if !digits.is_empty() {
                out.push((
                    std::mem::take(&mut text),
                    digits.parse().unwrap_or(u64::MAX),
                ));
                digits.clear();
            }
            text.push(c);
        }
    }
    out.push((text, digits.parse().unwrap_or(0)));
    out
}

fn is_trajectory_file(p: &Path) -> bool {
    p.is_file()
        && p.extension()
            .is_some_and(|e| e == "txt" || e == "kitti" || e == "tum")
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Reads every trajectory a path stands for.
pub fn read_collection(
    path: &Path,
    format: Option<TrajectoryFormat>,
) -> Result<Vec<NamedTrajectory>> {
    let read = |name: String, file: PathBuf| -> Result<NamedTrajectory> {
        let trajectory = Trajectory::read(&file, format)?;
        Ok(NamedTrajectory {
            name,
            path: file,
            trajectory,
            frame_times: None,
        })
    };
    // `poses.txt` of a radar-sequence folder, with the folder's frame times when it has them.
    let read_folder = |folder: &Path| -> Result<NamedTrajectory> {
        let mut named = read(folder_name(folder), folder.join("poses.txt"))?;
        if RadarSequenceDir::detect(folder) {
            let times = RadarSequenceDir::open(folder).and_then(|dir| dir.read_times());
            named.frame_times = Some(times?);
        }
        Ok(named)
    };
    if path.is_file() {
        return Ok(vec![read(stem(path), path.to_owned())?]);
    }
    if !path.is_dir() {
        return Err(EvalError::io(
            path,
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or directory"),
        ));
    }
    if path.join("poses.txt").is_file() {
        return Ok(vec![read_folder(path)?]);
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| EvalError::io(path, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort_by_key(|p| {
        natural_key(
            &p.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
        )
    });
    let mut out = Vec::new();
    for entry in entries {
        if is_trajectory_file(&entry) {
            out.push(read(stem(&entry), entry)?);
        } else if entry.join("poses.txt").is_file() {
            out.push(read_folder(&entry)?);
        }
    }
    if out.is_empty() {
        return Err(EvalError::NoTrajectories {
            path: path.to_owned(),
        });
    }
    for (i, a) in out.iter().enumerate() {
        if let Some(b) = out[i + 1..].iter().find(|b| b.name == a.name) {
            return Err(EvalError::DuplicateSequence {
                name: a.name.clone(),
                first: a.path.clone(),
                second: b.path.clone(),
            });
        }
    }
    Ok(out)
}

fn folder_name(p: &Path) -> String {
    p.canonicalize()
        .ok()
        .and_then(|c| c.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| stem(p))
}

/// Pairs estimates with ground truth by name, in ground-truth order. Two single trajectories pair
/// whatever their names (the ground truth's name is used).
pub fn pair_by_name(
    est: Vec<NamedTrajectory>,
    gt: Vec<NamedTrajectory>,
) -> Result<Vec<(NamedTrajectory, NamedTrajectory)>> {
    if est.len() == 1 && gt.len() == 1 {
        let (mut e, g) = (
            est.into_iter().next().expect("one"),
            gt.into_iter().next().expect("one"),
        );
        e.name = g.name.clone();
        return Ok(vec![(g, e)]);
    }
    if let Some(e) = est.iter().find(|e| !gt.iter().any(|g| g.name == e.name)) {
        return Err(EvalError::UnpairedSequence {
            name: e.name.clone(),
            present: "the estimates".into(),
            absent: "the ground truth".into(),
        });
    }
    let mut est = est;
    gt.into_iter()
        .map(|g| {
            let at = est.iter().position(|e| e.name == g.name).ok_or_else(|| {
                EvalError::UnpairedSequence {
                    name: g.name.clone(),
                    present: "the ground truth".into(),
                    absent: "the estimates".into(),
                }
            })?;
            Ok((g, est.swap_remove(at)))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order_puts_4_before_12() {
        let mut names = vec!["delft_12", "delft_4", "delft_1", "a"];
        names.sort_by_key(|n| natural_key(n));
        assert_eq!(names, ["a", "delft_1", "delft_4", "delft_12"]);
    }
}
