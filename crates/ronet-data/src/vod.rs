//! View-of-Delft on disk (docs/architecture.md §2.1): radar `.bin`, KITTI-style calib, three-line
//! pose JSON.
//!
//! ```text
//! <root>/radar/training/velodyne/NNNNN.bin   float32 LE × 7: x y z RCS v_r v_r_compensated time
//! <root>/radar/training/calib/NNNNN.txt      P2 (3x4 intrinsics), Tr_velo_to_cam (radar → camera, 3x4)
//! <root>/radar/training/pose/NNNNN.json      {"odomToCamera":[16]} {"mapToCamera":[16]} {"UTMToCamera":[16]}
//! <root>/lidar/training/pose/NNNNN.json      the same pose files (where the devkit reads them)
//! ```

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3x4, Vector4};

use crate::cloud::{Field, PointCloud};
use crate::error::{DataError, Result};
use crate::geometry::{Pose, pose_from_3x4, pose_from_4x4};
use crate::kitti_poses::parse_finite_numbers;

/// Camera image size of VoD (pixels); the FoV crop keeps `0 < u <= WIDTH`, `0 < v <= HEIGHT`.
pub const IMAGE_WIDTH: f64 = 1936.0;
pub const IMAGE_HEIGHT: f64 = 1216.0;

/// P2 and `Tr_velo_to_cam` as published in every VoD radar calib file.
pub const VOD_P2: [f64; 12] = [
    1495.468642,
    0.0,
    961.272442,
    0.0,
    0.0,
    1495.468642,
    624.89592,
    0.0,
    0.0,
    0.0,
    1.0,
    0.0,
];
pub const VOD_CAMERA_FROM_RADAR: [f64; 12] = [
    -0.013857,
    -0.9997468,
    0.01772762,
    0.05283124,
    0.10934269,
    -0.01913807,
    -0.99381983,
    0.98100483,
    0.99390751,
    -0.01183297,
    0.1095802,
    1.44445002,
];

/// Camera intrinsics and the radar → camera extrinsics of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Calib {
    /// Camera projection matrix P2 (3x4).
    pub p2: Matrix3x4<f64>,
    /// `Tr_velo_to_cam` of the radar calib, padded to 4x4.
    pub camera_from_radar: Pose,
}

impl Calib {
    /// The calibration shipped with every VoD radar frame.
    pub fn vod() -> Calib {
        Calib {
            p2: Matrix3x4::from_row_slice(&VOD_P2),
            camera_from_radar: pose_from_3x4(&VOD_CAMERA_FROM_RADAR),
        }
    }

    /// Reads a KITTI-style calib file; needs `P2` and `Tr_velo_to_cam`, ignores other keys
    /// (VoD leaves `Tr_imu_to_velo` empty).
    pub fn read(path: &Path) -> Result<Calib> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        Self::parse(path, &text)
    }

    pub fn parse(path: &Path, text: &str) -> Result<Calib> {
        let mut p2 = None;
        let mut tr = None;
        for (i, line) in text.lines().enumerate() {
            let Some((key, rest)) = line.split_once(':') else {
                continue;
            };
            let key = key.trim();
            if key != "P2" && key != "Tr_velo_to_cam" {
                continue;
            }
            let numbers =
                parse_numbers::<12>(rest).map_err(|message| DataError::MalformedCalib {
                    path: path.to_owned(),
                    line: i + 1,
                    key: key.to_owned(),
                    expected: 12,
                    message,
                })?;
            if key == "P2" {
                p2 = Some(Matrix3x4::from_row_slice(&numbers));
            } else {
                tr = Some(DataError::unless_rigid(
                    pose_from_3x4(&numbers),
                    path,
                    || format!(":{} (`{key}`)", i + 1),
                )?);
            }
        }
        let missing = |key| DataError::MissingCalibKey {
            path: path.to_owned(),
            key,
        };
        Ok(Calib {
            p2: p2.ok_or_else(|| missing("P2"))?,
            camera_from_radar: tr.ok_or_else(|| missing("Tr_velo_to_cam"))?,
        })
    }

    /// The calib file text in VoD's layout (P0..P3 equal to P2, identity R0_rect, empty Tr_imu_to_velo).
    pub fn to_kitti_text(&self) -> String {
        let p2: Vec<String> = (0..3)
            .flat_map(|r| (0..4).map(move |c| (r, c)))
            .map(|(r, c)| fmt_num(self.p2[(r, c)]))
            .collect();
        let tr: Vec<String> = crate::geometry::pose_to_3x4(&self.camera_from_radar)
            .iter()
            .map(|&v| fmt_num(v))
            .collect();
        let p = p2.join(" ");
        format!(
            "P0: {p}\nP1: {p}\nP2: {p}\nP3: {p}\nR0_rect: 1.0 0.0 0.0 0.0 1.0 0.0 0.0 0.0 1.0\nTr_velo_to_cam: {}\nTr_imu_to_velo: \n",
            tr.join(" ")
        )
    }

    /// Projects a radar-frame point into the image: `(u, v, depth)` with depth along the optical axis.
    pub fn project(&self, p: [f32; 3]) -> (f64, f64, f64) {
        let cam = self.camera_from_radar * Vector4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
        let uvw = self.p2 * cam;
        (uvw.x / uvw.z, uvw.y / uvw.z, uvw.z)
    }

    /// True if the point projects into the camera image in front of the camera
    /// (docs/architecture.md §2.4 step 1; the authors' code has no depth check, we add it).
    pub fn in_camera_fov(&self, p: [f32; 3]) -> bool {
        let (u, v, depth) = self.project(p);
        depth > 0.0 && u > 0.0 && u <= IMAGE_WIDTH && v > 0.0 && v <= IMAGE_HEIGHT
    }
}

fn fmt_num(v: f64) -> String {
    let s = format!("{v}");
    if s.contains('.') || s.contains('e') {
        s
    } else {
        format!("{s}.0")
    }
}

fn parse_numbers<const N: usize>(text: &str) -> std::result::Result<[f64; N], String> {
    let numbers = parse_finite_numbers(text).map_err(|m| format!("got {m}"))?;
    numbers
        .as_slice()
        .try_into()
        .map_err(|_| format!("got {} values", numbers.len()))
}

/// The three poses of a VoD pose file. Despite the names in the file, each maps *camera* coordinates
/// into the named frame (`odomToCamera` is the camera pose in odom).
#[derive(Debug, Clone, PartialEq)]
pub struct FramePoses {
    pub odom_from_camera: Pose,
    pub map_from_camera: Option<Pose>,
    pub utm_from_camera: Option<Pose>,
}

impl FramePoses {
    pub fn read(path: &Path) -> Result<FramePoses> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        Self::parse(path, &text)
    }

    /// Parses a stream of JSON objects (one per line in VoD, any whitespace accepted).
    pub fn parse(path: &Path, text: &str) -> Result<FramePoses> {
        let mut odom = None;
        let mut map = None;
        let mut utm = None;
        let mut objects = 0;
        for value in serde_json::Deserializer::from_str(text).into_iter::<serde_json::Value>() {
            let value = value.map_err(|e| DataError::MalformedPoseJson {
                path: path.to_owned(),
                message: e.to_string(),
            })?;
            let serde_json::Value::Object(object) = value else {
                return Err(DataError::MalformedPoseJson {
                    path: path.to_owned(),
                    message: format!("expected a JSON object, got `{value}`"),
                });
            };
            objects += 1;
            for (key, array) in object {
                let slot = match key.as_str() {
                    "odomToCamera" => &mut odom,
                    "mapToCamera" => &mut map,
                    "UTMToCamera" => &mut utm,
                    _ => continue,
                };
                *slot = Some(parse_pose_array(path, &key, &array)?);
            }
        }
        if objects == 0 {
            return Err(DataError::EmptyPoseFile {
                path: path.to_owned(),
            });
        }
        Ok(FramePoses {
            odom_from_camera: odom.ok_or_else(|| DataError::MissingOdomPose {
                path: path.to_owned(),
            })?,
            map_from_camera: map,
            utm_from_camera: utm,
        })
    }

    /// The file text in VoD's layout: three objects, one per line.
    pub fn to_vod_text(&self) -> String {
        let fmt = |p: &Pose| {
            let v: Vec<String> = p.transpose().iter().map(|v| format!("{v:?}")).collect();
            format!("[{}]", v.join(", "))
        };
        let mut lines = vec![format!(
            "{{\"odomToCamera\": {}}}",
            fmt(&self.odom_from_camera)
        )];
        if let Some(p) = &self.map_from_camera {
            lines.push(format!("{{\"mapToCamera\": {}}}", fmt(p)));
        }
        if let Some(p) = &self.utm_from_camera {
            lines.push(format!("{{\"UTMToCamera\": {}}}", fmt(p)));
        }
        lines.join("\n")
    }
}

fn parse_pose_array(path: &Path, key: &str, value: &serde_json::Value) -> Result<Pose> {
    let bad = |message: String| DataError::MalformedPoseArray {
        path: path.to_owned(),
        key: key.to_owned(),
        message,
    };
    let array = value
        .as_array()
        .ok_or_else(|| bad(format!("got `{value}`")))?;
    if array.len() != 16 {
        return Err(bad(format!("got {} values", array.len())));
    }
    let mut numbers = [0.0; 16];
    for (slot, v) in numbers.iter_mut().zip(array) {
        *slot = v
            .as_f64()
            .filter(|x| x.is_finite())
            .ok_or_else(|| bad(format!("`{v}` is not a finite number")))?;
    }
    DataError::unless_rigid(pose_from_4x4(&numbers), path, || format!(" (`{key}`)"))
}

/// Where the files of a VoD root are.
#[derive(Debug, Clone)]
pub struct VodRoot {
    pub root: PathBuf,
    pub velodyne_dir: PathBuf,
    pub calib_dir: PathBuf,
    /// `radar/training/pose`, or `lidar/training/pose` when the radar one is absent.
    pub pose_dir: PathBuf,
}

impl VodRoot {
    /// True if `root` looks like a VoD root (has `radar/training/velodyne`).
    pub fn detect(root: &Path) -> bool {
        root.join("radar/training/velodyne").is_dir()
    }

    pub fn open(root: &Path) -> Result<VodRoot> {
        if !Self::detect(root) {
            return Err(DataError::UnknownLayout {
                path: root.to_owned(),
            });
        }
        let radar = root.join("radar/training");
        let radar_pose = radar.join("pose");
        let lidar_pose = root.join("lidar/training/pose");
        let pose_dir = if !radar_pose.is_dir() && lidar_pose.is_dir() {
            lidar_pose
        } else {
            radar_pose
        };
        Ok(VodRoot {
            root: root.to_owned(),
            velodyne_dir: radar.join("velodyne"),
            calib_dir: radar.join("calib"),
            pose_dir,
        })
    }

    /// Frame ids of all radar `.bin` files, ascending.
    pub fn frame_ids(&self) -> Result<Vec<u32>> {
        let dir = &self.velodyne_dir;
        let mut ids = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))? {
            let path = entry.map_err(|e| DataError::io(dir, e))?.path();
            if path.extension().is_some_and(|e| e == "bin")
                && let Some(id) = path
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .and_then(|s| s.parse().ok())
            {
                ids.push(id);
            }
        }
        ids.sort_unstable();
        Ok(ids)
    }

    pub fn frame_name(id: u32) -> String {
        format!("{id:05}")
    }

    pub fn radar_path(&self, id: u32) -> PathBuf {
        self.velodyne_dir
            .join(format!("{}.bin", Self::frame_name(id)))
    }

    pub fn calib_path(&self, id: u32) -> PathBuf {
        self.calib_dir.join(format!("{}.txt", Self::frame_name(id)))
    }

    pub fn pose_path(&self, id: u32) -> PathBuf {
        self.pose_dir.join(format!("{}.json", Self::frame_name(id)))
    }

    /// True if the frame's radar, calib and pose files all exist.
    pub fn has_frame(&self, id: u32) -> bool {
        self.radar_path(id).is_file()
            && self.calib_path(id).is_file()
            && self.pose_path(id).is_file()
    }

    pub fn read_radar(&self, id: u32) -> Result<PointCloud> {
        PointCloud::read_bin(&self.radar_path(id), &Field::VOD)
    }

    pub fn read_calib(&self, id: u32) -> Result<Calib> {
        Calib::read(&self.calib_path(id))
    }

    pub fn read_poses(&self, id: u32) -> Result<FramePoses> {
        FramePoses::read(&self.pose_path(id))
    }

    /// `odom_from_radar(k) = odom_from_camera(k) · camera_from_radar` (docs/architecture.md §2.1).
    pub fn odom_from_radar(&self, id: u32) -> Result<Pose> {
        let poses = self.read_poses(id)?;
        let calib = self.read_calib(id)?;
        Ok(poses.odom_from_camera * calib.camera_from_radar)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const POSE: &str = r#"{"odomToCamera": [1, 0, 0, 1, 0, 1, 0, 2, 0, 0, 1, 3, 0, 0, 0, 1]}
{"mapToCamera": [1, 0, 0, 10, 0, 1, 0, 20, 0, 0, 1, 30, 0, 0, 0, 1]}
{"UTMToCamera": [1, 0, 0, 100, 0, 1, 0, 200, 0, 0, 1, 300, 0, 0, 0, 1]}"#;

    #[test]
    fn reads_all_three_pose_objects() {
        let p = FramePoses::parse(Path::new("p.json"), POSE).unwrap();
        assert_eq!(p.odom_from_camera[(1, 3)], 2.0);
        assert_eq!(p.map_from_camera.unwrap()[(0, 3)], 10.0);
        assert_eq!(p.utm_from_camera.unwrap()[(2, 3)], 300.0);
        let again = FramePoses::parse(Path::new("p.json"), &p.to_vod_text()).unwrap();
        assert_eq!(again, p);
    }

    #[test]
    fn a_pose_that_is_not_rigid_is_refused_with_its_key() {
        // A rotation ×1.05, and a bottom row 0.5 0 0 1.
        let scaled =
            r#"{"odomToCamera": [1.05, 0, 0, 1, 0, 1.05, 0, 2, 0, 0, 1.05, 3, 0, 0, 0, 1]}"#;
        let err = FramePoses::parse(Path::new("pose/00001.json"), scaled)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("pose/00001.json (`odomToCamera`): not a rigid transform"),
            "{err}"
        );
        let bottom = r#"{"odomToCamera": [1, 0, 0, 1, 0, 1, 0, 2, 0, 0, 1, 3, 0.5, 0, 0, 1]}"#;
        let err = FramePoses::parse(Path::new("p.json"), bottom)
            .unwrap_err()
            .to_string();
        assert!(err.contains("bottom row"), "{err}");
    }

    #[test]
    fn rejects_pose_file_without_objects() {
        let err = FramePoses::parse(Path::new("pose/00001.json"), "  \n").unwrap_err();
        assert!(matches!(err, DataError::EmptyPoseFile { .. }), "{err}");
        assert!(err.to_string().contains("pose/00001.json"));
    }

    #[test]
    fn rejects_pose_file_without_odom() {
        let text = r#"{"mapToCamera": [1, 0, 0, 10, 0, 1, 0, 20, 0, 0, 1, 30, 0, 0, 0, 1]}"#;
        let err = FramePoses::parse(Path::new("p.json"), text).unwrap_err();
        assert!(matches!(err, DataError::MissingOdomPose { .. }), "{err}");
    }

    #[test]
    fn rejects_pose_array_not_16_numbers() {
        let err =
            FramePoses::parse(Path::new("p.json"), r#"{"odomToCamera": [1, 0, 0]}"#).unwrap_err();
        assert!(
            err.to_string().contains("16 numbers") && err.to_string().contains("3 values"),
            "{err}"
        );
        let err = FramePoses::parse(Path::new("p.json"), r#"{"odomToCamera": "eye"}"#).unwrap_err();
        assert!(matches!(err, DataError::MalformedPoseArray { .. }), "{err}");
        let bad = r#"{"odomToCamera": [1, 0, 0, 1, 0, 1, 0, 2, 0, 0, 1, 3, 0, 0, 0, "x"]}"#;
        assert!(FramePoses::parse(Path::new("p.json"), bad).is_err());
        assert!(FramePoses::parse(Path::new("p.json"), "{ not json").is_err());
    }

    #[test]
    fn calib_round_trips_and_needs_tr_velo_to_cam() {
        let calib = Calib::vod();
        let back = Calib::parse(Path::new("c.txt"), &calib.to_kitti_text()).unwrap();
        assert_eq!(back, calib);
        let text = "P2: 1 0 0 0 0 1 0 0 0 0 1 0\nTr_imu_to_velo: \n";
        let err = Calib::parse(Path::new("calib/00007.txt"), text).unwrap_err();
        assert!(
            matches!(
                err,
                DataError::MissingCalibKey {
                    key: "Tr_velo_to_cam",
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("calib/00007.txt"));
        let err = Calib::parse(Path::new("c.txt"), "P2: 1 2 3\nTr_velo_to_cam: 1").unwrap_err();
        assert!(
            matches!(err, DataError::MalformedCalib { line: 1, .. }),
            "{err}"
        );
    }

    #[test]
    fn points_ahead_project_into_the_image() {
        let calib = Calib::vod();
        assert!(calib.in_camera_fov([20.0, 0.0, 0.0]));
        assert!(!calib.in_camera_fov([-20.0, 0.0, 0.0]), "behind the car");
        assert!(!calib.in_camera_fov([5.0, 20.0, 0.0]), "far to the left");
    }
}
