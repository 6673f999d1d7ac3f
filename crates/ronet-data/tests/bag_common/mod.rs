//! Bags these tests write themselves, and the helpers that read them back (shared by `bags.rs` and
//! `bag_faults.rs`).
#![allow(dead_code)]

use std::path::Path;

use nalgebra::Vector3;
use ronet_data::bag::BagFormat;
use ronet_data::bag::pointcloud2;
use ronet_data::bag::wire::{Encoding, Header, PointCloud2Msg, PointFieldMsg, encode};
use ronet_data::bag::write::{BagCompression, BagWriter};
use ronet_data::geometry::{Pose, pose_from_ypr};
use ronet_data::radar_sequence::RadarSequenceDir;

/// A bag of arbitrary messages in either format, in small chunks (so that a cut-off file still
/// holds whole chunks before the cut); channel i is `topics[i]`.
pub struct TestBag(BagWriter);

impl TestBag {
    pub fn new(path: &Path, format: BagFormat, topics: &[(&str, &str)]) -> TestBag {
        let mut w = BagWriter::create(path, format, BagCompression::None, Some(2048)).unwrap();
        for (topic, datatype) in topics {
            w.channel(topic, datatype).unwrap();
        }
        TestBag(w)
    }

    pub fn encoding(&self) -> Encoding {
        self.0.encoding()
    }

    pub fn put(&mut self, topic: usize, time_ns: i64, data: &[u8]) {
        self.0.write(topic, time_ns as u64, data).unwrap();
    }

    pub fn finish(self) {
        self.0.finish().unwrap();
    }
}

/// The field table of packed float32 points with these fields, in this order.
pub fn float32_fields(names: &[&str]) -> Vec<PointFieldMsg> {
    names
        .iter()
        .enumerate()
        .map(|(i, n)| PointFieldMsg {
            name: (*n).into(),
            offset: 4 * i as u32,
            datatype: pointcloud2::FLOAT32,
            count: 1,
        })
        .collect()
}

/// A float32 cloud of `points` `[x, y, z, rcs, v_r]` as a PointCloud2 message.
pub fn cloud_msg(encoding: Encoding, stamp: i64, frame: &str, points: &[[f32; 5]]) -> Vec<u8> {
    let fields = float32_fields(&["x", "y", "z", "rcs", "v_r"]);
    let bytes = le_bytes(points);
    let n = points.len() as u32;
    encode::point_cloud2(
        encoding,
        &PointCloud2Msg {
            header: Header {
                stamp_ns: stamp,
                frame_id: frame.into(),
            },
            height: 1,
            width: n,
            fields,
            is_bigendian: false,
            point_step: 20,
            row_step: 20 * n,
            data: &bytes,
            is_dense: true,
        },
    )
}

/// Points as the float32 little-endian bytes of a packed cloud (and of a frame `.bin`).
pub fn le_bytes(points: &[[f32; 5]]) -> Vec<u8> {
    points
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect()
}

pub fn scan_points(k: usize) -> Vec<[f32; 5]> {
    (0..20)
        .map(|i| {
            let a = i as f32 * 0.3 + k as f32 * 0.01;
            [
                10.0 + 5.0 * a.sin(),
                3.0 * a.cos(),
                0.1 * i as f32,
                -5.0 + i as f32,
                -2.0,
            ]
        })
        .collect()
}

/// The body's pose at time `t` seconds: a drive that turns.
pub fn body_pose(t: f64) -> Pose {
    pose_from_ypr(Vector3::new(5.0 * t, 0.4 * t * t, 0.0), 0.1 * t, 0.0, 0.0)
}

pub const SEC: i64 = 1_000_000_000;

pub fn frames_of(dir: &Path) -> (RadarSequenceDir, Vec<Vec<u8>>, Vec<Pose>, String) {
    let seq = RadarSequenceDir::open(dir).unwrap();
    let frames = (0..seq.meta.frames)
        .map(|k| std::fs::read(seq.frame_path(k)).unwrap())
        .collect();
    let poses = seq.read_poses().unwrap();
    let times = std::fs::read_to_string(seq.timestamps_path()).unwrap();
    (seq, frames, poses, times)
}

pub fn assert_poses_close(a: &[Pose], b: &[Pose], tol: f64) {
    assert_eq!(a.len(), b.len());
    for (k, (a, b)) in a.iter().zip(b).enumerate() {
        let d = (a - b).abs().max();
        assert!(d < tol, "pose {k}: differs by {d}");
    }
}

/// Writes a drive of `n` scans on `/radar` with Odometry of `base_link` on `/odom` and the
/// mounting on `/tf_static`; `order` permutes the scans as written.
pub fn drive_bag(
    path: &Path,
    format: BagFormat,
    n: usize,
    order: &[usize],
    extra_radar: bool,
) -> Pose {
    let mut topics = vec![
        ("/radar", "sensor_msgs/PointCloud2"),
        ("/odom", "nav_msgs/Odometry"),
        ("/tf_static", "tf2_msgs/TFMessage"),
    ];
    if extra_radar {
        topics.push(("/radar_rear", "sensor_msgs/PointCloud2"));
    }
    let mut bag = TestBag::new(path, format, &topics);
    let enc = bag.encoding();
    let mount = pose_from_ypr(Vector3::new(2.0, 0.3, 0.5), 0.05, 0.0, 0.0);
    bag.put(
        2,
        0,
        &encode::tf_message(enc, &[(0, "base_link", "radar", mount)]),
    );
    // Ground truth at 20 Hz from 0 s to 2 s; scans at 10 Hz from 0.05 s, written between the
    // ground-truth messages as a recorder would (in `order`).
    let mut scans = order.iter().take(n);
    for i in 0..=40 {
        let t = i as i64 * SEC / 20;
        let msg = encode::odometry(enc, t, "odom", "base_link", &body_pose(t as f64 * 1e-9));
        bag.put(1, t, &msg);
        if i % 2 == 1
            && let Some(&k) = scans.next()
        {
            let t = SEC / 20 + k as i64 * SEC / 10;
            bag.put(0, t, &cloud_msg(enc, t, "radar", &scan_points(k)));
            if extra_radar {
                bag.put(
                    3,
                    t,
                    &cloud_msg(enc, t, "radar_rear", &scan_points(k + 100)),
                );
            }
        }
    }
    bag.finish();
    mount
}
