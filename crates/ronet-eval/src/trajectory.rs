//! Trajectories on disk: KITTI (12 numbers of the row-major 3x4 per line, optional leading index) and
//! TUM (`t x y z qx qy qz qw`), both written at full precision; and chaining relative poses.

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};
use ronet_data::geometry::{Pose, inverse, rotation, translation};
use ronet_data::kitti_poses::{
    data_lines, format_kitti_poses, parse_finite_numbers, parse_kitti_lines,
};
use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result};

/// The tolerance of every rotation read (`ronet_data::geometry::RIGID_TOLERANCE`).
pub use ronet_data::geometry::RIGID_TOLERANCE as ROTATION_TOLERANCE;

/// A file format for trajectories.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum TrajectoryFormat {
    Kitti,
    Tum,
}

/// Poses of frames 0..n (pose of frame k in some fixed frame), with timestamps where the file had them.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    pub poses: Vec<Pose>,
    pub timestamps: Option<Vec<f64>>,
}

impl Trajectory {
    pub fn from_poses(poses: Vec<Pose>) -> Trajectory {
        Trajectory {
            poses,
            timestamps: None,
        }
    }

    /// `pose_0 = I`, `pose_{k+1} = pose_k · inv(T_k)` for targets `T_k = radar_{k+1}_from_radar_k`
    /// (docs/architecture.md §2.5).
    pub fn from_relative(targets: &[Pose]) -> Trajectory {
        let mut poses = Vec::with_capacity(targets.len() + 1);
        poses.push(Pose::identity());
        for t in targets {
            let last = *poses.last().expect("starts with the identity");
            poses.push(last * inverse(t));
        }
        Trajectory::from_poses(poses)
    }

    pub fn len(&self) -> usize {
        self.poses.len()
    }

    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Reads a trajectory, detecting the format from the first data line (12/13 numbers: KITTI,
    /// 8: TUM) unless `format` is given. Every rotation is checked.
    pub fn read(path: &Path, format: Option<TrajectoryFormat>) -> Result<Trajectory> {
        let text = std::fs::read_to_string(path).map_err(|e| EvalError::io(path, e))?;
        let format = format.unwrap_or_else(|| detect_format(&text));
        let traj = match format {
            // parse_kitti_lines checks every pose is rigid.
            TrajectoryFormat::Kitti => Trajectory::from_poses(
                parse_kitti_lines(path, &text)?
                    .into_iter()
                    .map(|(_, p)| p)
                    .collect(),
            ),
            TrajectoryFormat::Tum => parse_tum(path, &text)?,
        };
        if traj.is_empty() {
            return Err(EvalError::EmptyTrajectory {
                path: path.to_owned(),
            });
        }
        Ok(traj)
    }

    /// KITTI text at full precision.
    pub fn to_kitti(&self) -> String {
        format_kitti_poses(&self.poses)
    }

    /// TUM text at full precision; frames without timestamps get `k / frame_rate_hz`.
    pub fn to_tum(&self, frame_rate_hz: f64) -> String {
        let mut out = String::with_capacity(self.poses.len() * 120);
        for (k, pose) in self.poses.iter().enumerate() {
            let t = self
                .timestamps
                .as_ref()
                .map_or(k as f64 / frame_rate_hz, |ts| ts[k]);
            let p = translation(pose);
            let q = UnitQuaternion::from_rotation_matrix(&nearest_rotation(&rotation(pose)));
            let v = [t, p.x, p.y, p.z, q.i, q.j, q.k, q.w];
            let words: Vec<String> = v.iter().map(|x| format!("{x:e}")).collect();
            let _ = writeln!(out, "{}", words.join(" "));
        }
        out
    }
}

fn detect_format(text: &str) -> TrajectoryFormat {
    match data_lines(text)
        .next()
        .map(|(_, l)| l.split_whitespace().count())
    {
        Some(8) => TrajectoryFormat::Tum,
        _ => TrajectoryFormat::Kitti,
    }
}

fn parse_tum(path: &Path, text: &str) -> Result<Trajectory> {
    let mut poses = Vec::new();
    let mut times = Vec::new();
    for (line, content) in data_lines(text) {
        let bad = |message: String| EvalError::MalformedTumLine {
            path: path.to_owned(),
            line,
            message,
            content: content.chars().take(200).collect(),
        };
        let v = parse_finite_numbers(content).map_err(bad)?;
        if v.len() != 8 {
            return Err(bad(format!("{} numbers", v.len())));
        }
        let q = Quaternion::new(v[7], v[4], v[5], v[6]);
        if (q.norm() - 1.0).abs() > ROTATION_TOLERANCE {
            let message = format!("quaternion norm {:.6}, not 1", q.norm());
            return Err(EvalError::NotARotation {
                path: path.to_owned(),
                line,
                message,
            });
        }
        let r = UnitQuaternion::from_quaternion(q).to_rotation_matrix();
        let mut pose = Pose::identity();
        pose.fixed_view_mut::<3, 3>(0, 0).copy_from(r.matrix());
        pose.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&Vector3::new(v[1], v[2], v[3]));
        if let Some(&previous) = times.last()
            && v[0] <= previous
        {
            return Err(EvalError::TimeNotIncreasing {
                path: path.to_owned(),
                line,
                time: v[0],
                previous,
            });
        }
        poses.push(pose);
        times.push(v[0]);
    }
    Ok(Trajectory {
        poses,
        timestamps: Some(times),
    })
}

/// The poses of `gt` and `est` at the same times, when both have timestamps (TUM): each
/// ground-truth pose with the estimate pose nearest in time, if that is within `max_dt_s` and no
/// nearer ground-truth pose claims it. Times are strictly increasing (checked on reading), so the
/// pairs keep their order. Returns the paired `(gt, est)` and what was paired, or `None` when
/// neither trajectory has timestamps (then poses pair by their order); one with timestamps and one
/// without is an error.
pub fn associate_by_time(
    sequence: &str,
    gt: &Trajectory,
    est: &Trajectory,
    max_dt_s: f64,
) -> Result<Option<(Trajectory, Trajectory, String)>> {
    let mixed = |timed, untimed| EvalError::MixedTimestamps {
        sequence: sequence.to_owned(),
        timed,
        untimed,
    };
    let (gt_t, est_t) = match (&gt.timestamps, &est.timestamps) {
        (Some(g), Some(e)) => (g, e),
        (None, None) => return Ok(None),
        (Some(_), None) => return Err(mixed("ground truth", "estimate")),
        (None, Some(_)) => return Err(mixed("estimate", "ground truth")),
    };
    // For each estimate time, the nearest ground-truth index (both sorted: one merge pass).
    let nearest = |times: &[f64], t: f64, from: usize| {
        let mut j = from;
        while j + 1 < times.len() && (times[j + 1] - t).abs() <= (times[j] - t).abs() {
            j += 1;
        }
        j
    };
    let mut pairs: Vec<(usize, usize)> = Vec::new();
    let mut g = 0;
    for (e, &t) in est_t.iter().enumerate() {
        g = nearest(gt_t, t, g);
        let dt = (gt_t[g] - t).abs();
        if dt > max_dt_s {
            continue;
        }
        match pairs.last_mut() {
            // Two estimates nearest to one ground-truth pose: the nearer one keeps it.
            Some((last_g, last_e)) if *last_g == g => {
                if dt < (gt_t[g] - est_t[*last_e]).abs() {
                    *last_e = e;
                }
            }
            _ => pairs.push((g, e)),
        }
    }
    if pairs.is_empty() {
        return Err(EvalError::NoTimeMatch {
            sequence: sequence.to_owned(),
            max_dt_s,
            est_first: est_t[0],
            est_last: *est_t.last().expect("not empty"),
            gt_first: gt_t[0],
            gt_last: *gt_t.last().expect("not empty"),
        });
    }
    let pick = |traj: &Trajectory, times: &[f64], index: fn(&(usize, usize)) -> usize| Trajectory {
        poses: pairs.iter().map(|p| traj.poses[index(p)]).collect(),
        timestamps: Some(pairs.iter().map(|p| times[index(p)]).collect()),
    };
    let paired_gt = pick(gt, gt_t, |p| p.0);
    let paired_est = pick(est, est_t, |p| p.1);
    let note = format!(
        "{sequence}: paired by timestamp (within {max_dt_s} s): {} of {} ground-truth and {} estimate poses",
        pairs.len(),
        gt.len(),
        est.len()
    );
    Ok(Some((paired_gt, paired_est, note)))
}

/// The rotation nearest to `m` (nalgebra's iterative projection, bounded: its unbounded form never
/// returns for a matrix with a NaN).
pub fn nearest_rotation(m: &Matrix3<f64>) -> Rotation3<f64> {
    Rotation3::from_matrix_eps(m, f64::EPSILON, 1000, Rotation3::identity())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ronet_data::geometry::pose_from_ypr;

    fn sample() -> Vec<Pose> {
        (0..5)
            .map(|k| {
                pose_from_ypr(
                    Vector3::new(k as f64 * 0.3, 0.1, -0.02),
                    0.2 * k as f64,
                    0.01,
                    -0.03,
                )
            })
            .collect()
    }

    fn write(dir: &tempfile::TempDir, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn tum_output_of_a_nan_pose_terminates() {
        let mut pose = Pose::identity();
        pose[(0, 1)] = f64::NAN;
        let text = Trajectory::from_poses(vec![Pose::identity(), pose]).to_tum(13.0);
        assert_eq!(text.lines().count(), 2);
    }

    #[test]
    fn kitti_and_tum_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let traj = Trajectory::from_poses(sample());
        let k = Trajectory::read(&write(&dir, "a.txt", &traj.to_kitti()), None).unwrap();
        assert_eq!(k, traj);
        let t = Trajectory::read(&write(&dir, "a.tum", &traj.to_tum(10.0)), None).unwrap();
        assert_eq!(t.timestamps.as_ref().unwrap()[3], 0.3);
        for (a, b) in t.poses.iter().zip(&traj.poses) {
            assert!((a - b).abs().max() < 1e-12);
        }
    }

    fn timed(times: &[f64]) -> Trajectory {
        Trajectory {
            poses: times
                .iter()
                .map(|&t| pose_from_ypr(Vector3::new(t, 0.0, 0.0), 0.0, 0.0, 0.0))
                .collect(),
            timestamps: Some(times.to_vec()),
        }
    }

    /// TUM poses pair by time, not by line.
    #[test]
    fn tum_poses_pair_by_timestamp() {
        let gt = timed(&[0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]);
        // Every other pose, with a little clock jitter.
        let est = timed(&[0.0, 0.201, 0.399, 0.6, 0.8]);
        let (g, e, note) = associate_by_time("s", &gt, &est, 0.02).unwrap().unwrap();
        assert_eq!(
            g.timestamps.as_deref(),
            Some(&[0.0, 0.2, 0.4, 0.6, 0.8][..])
        );
        assert_eq!(e.len(), 5);
        assert!(
            note.contains("5 of 10 ground-truth and 5 estimate poses"),
            "{note}"
        );
        // A pose outside the tolerance is left out; two estimates near one pose: the nearer.
        let est = timed(&[0.0, 0.15, 0.29, 0.3, 0.5]);
        let (g, e, _) = associate_by_time("s", &gt, &est, 0.02).unwrap().unwrap();
        assert_eq!(g.timestamps.as_deref(), Some(&[0.0, 0.3, 0.5][..]));
        assert_eq!(e.timestamps.as_deref(), Some(&[0.0, 0.3, 0.5][..]));
        // Shifted past the tolerance: nothing pairs, and the error says how the times differ.
        let est = timed(&[100.0, 100.1]);
        let err = associate_by_time("s", &gt, &est, 0.02).unwrap_err();
        assert!(err.to_string().contains("100..100.1"), "{err}");
        // Without timestamps on both sides, poses pair by order; on one side only, nothing pairs
        // (paired by line, a TUM estimate against a KITTI ground truth scored t_rel 0.545 for 0.048).
        let plain = Trajectory::from_poses(gt.poses.clone());
        assert!(
            associate_by_time("s", &plain, &plain, 0.02)
                .unwrap()
                .is_none()
        );
        for (g, e, timed) in [
            (&gt, &plain, "the ground truth has"),
            (&plain, &gt, "the estimate has"),
        ] {
            let err = associate_by_time("s", g, e, 0.02).unwrap_err().to_string();
            assert!(
                err.contains(timed) && err.contains("cannot be paired"),
                "{err}"
            );
        }
    }

    #[test]
    fn tum_times_must_increase() {
        let dir = tempfile::tempdir().unwrap();
        for (name, text) in [
            ("swapped.tum", "0.2 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 0 1\n"),
            ("repeated.tum", "0.1 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 0 1\n"),
        ] {
            let err = Trajectory::read(&write(&dir, name, text), None).unwrap_err();
            assert!(
                matches!(err, EvalError::TimeNotIncreasing { line: 2, .. })
                    && err.to_string().contains(name),
                "{err}"
            );
        }
    }

    #[test]
    fn chaining_relative_poses_inverts_the_targets() {
        let poses = sample();
        let targets: Vec<Pose> = poses.windows(2).map(|w| inverse(&w[1]) * w[0]).collect();
        let chained = Trajectory::from_relative(&targets);
        let first_inv = inverse(&poses[0]);
        for (c, p) in chained.poses.iter().zip(&poses) {
            assert!((c - first_inv * p).abs().max() < 1e-12);
        }
    }

    #[test]
    fn rejects_rotation_blocks_that_are_not_rotations() {
        let dir = tempfile::tempdir().unwrap();
        let text = "1 0 0 0 0 1 0 0 0 0 1 0\n1.1 0 0 0 0 1 0 0 0 0 1 0\n";
        let err = Trajectory::read(&write(&dir, "e.txt", text), None).unwrap_err();
        assert!(
            matches!(err, EvalError::Data(ronet_data::DataError::NotRigid { .. })),
            "{err}"
        );
        assert!(err.to_string().contains("e.txt:2"), "{err}");
        let mirror = "-1 0 0 0 0 1 0 0 0 0 1 0\n";
        assert!(
            Trajectory::read(&write(&dir, "m.txt", mirror), None).is_err(),
            "det -1 is a reflection"
        );
        let tum = "0 0 0 0 0 0 0 2\n";
        let err = Trajectory::read(&write(&dir, "q.tum", tum), None).unwrap_err();
        assert!(err.to_string().contains("quaternion norm"), "{err}");
    }

    #[test]
    fn rejects_malformed_lines_with_number_and_content() {
        let dir = tempfile::tempdir().unwrap();
        let err = Trajectory::read(
            &write(&dir, "a.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0\n"),
            None,
        )
        .unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("a.txt:2") && msg.contains("`1 0 0 0 0 1 0`"),
            "{msg}"
        );
        let err = Trajectory::read(
            &write(&dir, "b.tum", "0 0 0 0 0 0 0 1\n0.1 0 0 inf 0 0 0 1\n"),
            None,
        )
        .unwrap_err();
        assert!(
            err.to_string().contains("b.tum:2") && err.to_string().contains("non-finite"),
            "{err}"
        );
        let err = Trajectory::read(&write(&dir, "c.txt", "\n# nothing\n"), None).unwrap_err();
        assert!(matches!(err, EvalError::EmptyTrajectory { .. }), "{err}");
    }
}
