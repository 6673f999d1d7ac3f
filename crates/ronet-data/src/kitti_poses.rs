//! KITTI pose files: one pose per line, 12 numbers of the row-major 3x4 `[R | t]`, any whitespace,
//! optionally preceded by a frame index (13 numbers). Blank lines and `#` comments are skipped.

use std::fmt::Write as _;
use std::path::Path;

use crate::error::{DataError, Result};
use crate::geometry::{Pose, pose_from_3x4, pose_to_3x4};

/// Reads a KITTI pose file.
pub fn read_kitti_poses(path: &Path) -> Result<Vec<Pose>> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    parse_kitti_poses(path, &text)
}

/// Parses KITTI pose text; `path` only names the source in errors.
pub fn parse_kitti_poses(path: &Path, text: &str) -> Result<Vec<Pose>> {
    Ok(parse_kitti_lines(path, text)?
        .into_iter()
        .map(|(_, p)| p)
        .collect())
}

/// The lines of a trajectory text that hold data, trimmed, with their 1-based numbers: blank lines
/// and `#` comments are skipped (KITTI and TUM files alike).
pub fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, line)| (i + 1, line.trim()))
        .filter(|(_, content)| !content.is_empty() && !content.starts_with('#'))
}

/// Like [`parse_kitti_poses`], with the 1-based line number of each pose (for later checks that
/// point at the line). Every pose must be rigid ([`crate::geometry::rigid_violation`]).
pub fn parse_kitti_lines(path: &Path, text: &str) -> Result<Vec<(usize, Pose)>> {
    let mut poses = Vec::new();
    for (line, content) in data_lines(text) {
        let bad = |message: String| DataError::MalformedPoseLine {
            path: path.to_owned(),
            line,
            message,
            content: content.chars().take(200).collect(),
        };
        let numbers = parse_finite_numbers(content).map_err(bad)?;
        let values: &[f64] = match numbers.len() {
            12 => &numbers,
            13 => &numbers[1..],
            n => return Err(bad(format!("{n} numbers"))),
        };
        let array: [f64; 12] = values.try_into().expect("length checked above");
        let pose = DataError::unless_rigid(pose_from_3x4(&array), path, || format!(":{line}"))?;
        poses.push((line, pose));
    }
    Ok(poses)
}

/// The whitespace-separated numbers of a line; the message names the first word that is not a
/// finite number (shared by the KITTI, TUM and calib readers).
pub fn parse_finite_numbers(text: &str) -> std::result::Result<Vec<f64>, String> {
    text.split_whitespace()
        .map(|word| match word.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => Err(format!("a non-finite value `{word}`")),
            Err(_) => Err(format!("`{word}`, which is not a number")),
        })
        .collect()
}

/// KITTI text at full precision (shortest representation that round-trips an f64).
pub fn format_kitti_poses(poses: &[Pose]) -> String {
    let mut out = String::with_capacity(poses.len() * 200);
    for pose in poses {
        let words: Vec<String> = pose_to_3x4(pose).iter().map(|v| format!("{v:e}")).collect();
        let _ = writeln!(out, "{}", words.join(" "));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::pose_from_ypr;
    use nalgebra::Vector3;

    #[test]
    fn round_trips_at_full_precision() {
        let poses = vec![
            Pose::identity(),
            pose_from_ypr(Vector3::new(0.1234567890123, -2.0, 1e-9), 0.3, 0.01, -0.02),
        ];
        let back = parse_kitti_poses(Path::new("p.txt"), &format_kitti_poses(&poses)).unwrap();
        assert_eq!(back, poses);
    }

    #[test]
    fn a_pose_that_is_not_rigid_is_refused_with_its_line() {
        // A rotation scaled by 1.01.
        let text = "1 0 0 0 0 1 0 0 0 0 1 0\n1.01 0 0 0 0 1.01 0 0 0 0 1.01 0\n";
        let err = parse_kitti_poses(Path::new("seq/poses.txt"), text)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("seq/poses.txt:2: not a rigid transform") && err.contains("det"),
            "{err}"
        );
        // Printed to six decimals, a rotation is still one.
        let printed = "0.999848 -0.017452 0 0 0.017452 0.999848 0 0 0 0 1 0\n";
        parse_kitti_poses(Path::new("p.txt"), printed).unwrap();
    }

    #[test]
    fn accepts_leading_index_tabs_and_blank_lines() {
        let text = "0\t1 0 0 0  0 1 0 0 0 0 1 0\n\n# comment\n1 1 0 0 5 0 1 0 0 0 0 1 0\n";
        let poses = parse_kitti_poses(Path::new("p.txt"), text).unwrap();
        assert_eq!(poses.len(), 2);
        assert_eq!(poses[1][(0, 3)], 5.0);
    }

    #[test]
    fn rejects_line_without_12_numbers_with_its_line_number() {
        let text = "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n";
        let err = parse_kitti_poses(Path::new("seq/poses.txt"), text).unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(err, DataError::MalformedPoseLine { line: 2, .. }),
            "{msg}"
        );
        assert!(
            msg.contains("seq/poses.txt:2") && msg.contains("11 numbers"),
            "{msg}"
        );
        let err = parse_kitti_poses(Path::new("p.txt"), "1 0 0 0 0 1 0 0 0 0 1 nan").unwrap_err();
        assert!(err.to_string().contains("non-finite"), "{err}");
        let err = parse_kitti_poses(Path::new("p.txt"), "1 0 0 0 0 1 0 0 0 0 1 x").unwrap_err();
        assert!(err.to_string().contains("not a number"), "{err}");
    }
}
