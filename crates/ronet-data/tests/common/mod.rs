//! Test fixtures: small VoD trees and radar-sequence folders written into temp directories.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use ronet_data::geometry::{Pose, pose_from_ypr};
use ronet_data::kitti_poses::format_kitti_poses;
use ronet_data::{Calib, Field, FramePoses, PointCloud, VodRoot};

/// `../shared/data/<name>` if present; prints one line and returns None otherwise.
pub fn shared_data(name: &str) -> Option<PathBuf> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(name);
    if path.is_dir() {
        Some(path)
    } else {
        eprintln!(
            "skipping: {} not found (real data lives in ../shared/data)",
            path.display()
        );
        None
    }
}

/// A VoD tree being written.
pub struct VodTree {
    pub root: PathBuf,
    pub vod: VodRoot,
}

impl VodTree {
    pub fn new(root: &Path) -> VodTree {
        for d in [
            "radar/training/velodyne",
            "radar/training/calib",
            "radar/training/pose",
        ] {
            std::fs::create_dir_all(root.join(d)).unwrap();
        }
        VodTree {
            root: root.to_owned(),
            vod: VodRoot::open(root).unwrap(),
        }
    }

    /// Writes frame `id` with `points` (7 values each) and the given camera pose in odom.
    pub fn frame(&self, id: u32, points: &[[f32; 7]], odom_from_camera: Pose) {
        let cloud = PointCloud::new(
            Field::VOD.to_vec(),
            points.iter().flatten().copied().collect(),
        );
        std::fs::write(self.vod.radar_path(id), cloud.to_bin_bytes()).unwrap();
        std::fs::write(self.vod.calib_path(id), Calib::vod().to_kitti_text()).unwrap();
        let poses = FramePoses {
            odom_from_camera,
            map_from_camera: Some(odom_from_camera),
            utm_from_camera: None,
        };
        std::fs::write(self.vod.pose_path(id), poses.to_vod_text()).unwrap();
    }

    /// Frames `first..first+n` moving forward along the radar x axis by `step_m` each.
    pub fn straight_run(&self, first: u32, n: u32, step_m: f64) {
        let c = Calib::vod().camera_from_radar;
        let c_inv = c.try_inverse().unwrap();
        for k in 0..n {
            let odom_from_radar =
                pose_from_ypr(Vector3::new(step_m * k as f64, 0.0, 0.0), 0.0, 0.0, 0.0);
            self.frame(first + k, &ahead_points(), odom_from_radar * c_inv);
        }
    }

    pub fn clips(&self, text: &str) {
        std::fs::write(self.root.join("clips.toml"), text).unwrap();
    }
}

/// A few points ahead of the radar, inside the camera FoV.
pub fn ahead_points() -> Vec<[f32; 7]> {
    (0..12)
        .map(|i| {
            [
                5.0 + i as f32,
                (i as f32 - 6.0) * 0.5,
                0.2 * (i % 3) as f32,
                -10.0,
                -1.0,
                0.0,
                0.0,
            ]
        })
        .collect()
}

/// Writes a radar-sequence folder with xyz frames and the given poses.
pub fn write_folder(dir: &Path, name: &str, poses: &[Pose], frames: &[Vec<[f32; 3]>]) {
    std::fs::create_dir_all(dir.join("frames")).unwrap();
    let toml = format!(
        "name = \"{name}\"\nfields = [\"x\", \"y\", \"z\"]\nframes = {}\nframe_rate_hz = 13.0\nsource = \"test\"\n",
        poses.len()
    );
    std::fs::write(dir.join("sequence.toml"), toml).unwrap();
    std::fs::write(dir.join("poses.txt"), format_kitti_poses(poses)).unwrap();
    for (k, f) in frames.iter().enumerate() {
        let bytes: Vec<u8> = f.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(dir.join(format!("frames/{k:06}.bin")), bytes).unwrap();
    }
}
