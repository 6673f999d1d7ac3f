//! What the CLI tests of `ronet-eval` share: running the binary, reading its JSON, writing
//! trajectories and radar-sequence folders.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use nalgebra::Vector3;
use ronet_data::geometry::{Pose, pose_from_ypr};
use ronet_eval::Trajectory;

pub fn shared(name: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(name);
    if p.is_dir() {
        Some(p)
    } else {
        eprintln!(
            "skipping: {} not found (real data lives in ../shared/data)",
            p.display()
        );
        None
    }
}

pub fn eval(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ronet-eval"))
        .args(args)
        .output()
        .unwrap()
}

pub fn json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Empty `gt/` and `est/` folders in `dir`.
pub fn gt_and_est_dirs(dir: &Path) -> (PathBuf, PathBuf) {
    let (gt, est) = (dir.join("gt"), dir.join("est"));
    std::fs::create_dir_all(&gt).unwrap();
    std::fs::create_dir_all(&est).unwrap();
    (gt, est)
}

pub fn write_traj(path: &Path, poses: &[Pose]) {
    std::fs::write(path, Trajectory::from_poses(poses.to_vec()).to_kitti()).unwrap();
}

pub fn curve(n: usize, yaw_per_frame: f64) -> Vec<Pose> {
    let mut poses = vec![Pose::identity()];
    let step = pose_from_ypr(Vector3::new(0.4, 0.0, 0.0), yaw_per_frame, 0.0, 0.0);
    for _ in 1..n {
        let last = *poses.last().unwrap();
        poses.push(last * step);
    }
    poses
}

pub fn fails_with(args: &[&std::ffi::OsStr], needle: &str) {
    let out = eval(args);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(err.contains(needle), "{err}");
}

/// A radar-sequence folder `dir` of `n` xyz frames driving 0.4 m per frame past a few points,
/// frame `k` replaced by `odd` where given.
pub fn folder(dir: &Path, n: usize, odd: Option<(usize, Vec<[f32; 3]>)>) {
    std::fs::create_dir_all(dir.join("frames")).unwrap();
    let toml = format!(
        "name = \"s\"\nfields = [\"x\", \"y\", \"z\"]\nframes = {n}\nframe_rate_hz = 13.0\nsource = \"test\"\n"
    );
    std::fs::write(dir.join("sequence.toml"), toml).unwrap();
    let poses = curve(n, 0.0);
    std::fs::write(
        dir.join("poses.txt"),
        ronet_data::kitti_poses::format_kitti_poses(&poses),
    )
    .unwrap();
    let landmarks: Vec<[f32; 3]> = (0..40)
        .map(|i| {
            let a = i as f32 * 0.7;
            [
                8.0 + 3.0 * a.cos() + i as f32 * 0.5,
                6.0 * a.sin(),
                0.1 * (i % 5) as f32,
            ]
        })
        .collect();
    for (k, pose) in poses.iter().enumerate() {
        let points: Vec<[f32; 3]> = match &odd {
            Some((j, points)) if *j == k => points.clone(),
            _ => {
                let radar_from_world = ronet_data::geometry::inverse(pose);
                landmarks
                    .iter()
                    .map(|p| {
                        let q = radar_from_world
                            * nalgebra::Vector4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
                        [q.x as f32, q.y as f32, q.z as f32]
                    })
                    .collect()
            }
        };
        let bytes: Vec<u8> = points
            .iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        std::fs::write(dir.join(format!("frames/{k:06}.bin")), bytes).unwrap();
    }
}

/// `ronet-eval --method icp-po2po --data DIR --split all --json`.
pub fn icp_on_folder(dir: &Path) -> Output {
    eval(&[
        "--method".as_ref(),
        "icp-po2po".as_ref(),
        "--data".as_ref(),
        dir.as_os_str(),
        "--split".as_ref(),
        "all".as_ref(),
        "--json".as_ref(),
    ])
}

/// The same JSON document up to float rounding (poses pass through quaternions in a bag: 1e-15).
pub fn assert_close(got: &serde_json::Value, want: &serde_json::Value, what: &str) {
    use serde_json::Value;
    match (got, want) {
        (Value::Number(a), Value::Number(b)) => {
            let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
            assert!(
                (a - b).abs() <= 1e-9 * b.abs().max(1.0),
                "{what}: {a} vs {b}"
            );
        }
        (Value::Array(a), Value::Array(b)) => {
            assert_eq!(a.len(), b.len(), "{what}");
            a.iter().zip(b).for_each(|(a, b)| assert_close(a, b, what));
        }
        (Value::Object(a), Value::Object(b)) => {
            assert_eq!(
                a.keys().collect::<Vec<_>>(),
                b.keys().collect::<Vec<_>>(),
                "{what}"
            );
            for (k, v) in a {
                assert_close(v, &b[k], &format!("{what}.{k}"));
            }
        }
        _ => assert_eq!(got, want, "{what}"),
    }
}
