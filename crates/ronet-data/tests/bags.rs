//! ROS bags: bags these tests write themselves (ROS 1 with ronet's writer, MCAP with the `mcap`
//! crate's), read back through `inspect`, `convert` and the PointCloud2 / ground-truth decoders.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use ronet_data::bag::pointcloud2::{self, FieldMap};
use ronet_data::bag::wire::{Encoding, Header, PointCloud2Msg, PointFieldMsg, encode};
use ronet_data::bag::write::{BagCompression, BagWriter, ExportOptions, export};
use ronet_data::bag::{BagFormat, BagOptions, convert, inspect};
use ronet_data::geometry::{Pose, inverse, pose_from_ypr};
use ronet_data::radar_sequence::RadarSequenceDir;
use ronet_data::synth::{SynthOptions, generate};
use ronet_data::{Field, load_sequences};

/// A bag of arbitrary messages in either format, in small chunks (so that a cut-off file still
/// holds whole chunks before the cut); channel i is `topics[i]`.
struct TestBag(BagWriter);

impl TestBag {
    fn new(path: &Path, format: BagFormat, topics: &[(&str, &str)]) -> TestBag {
        let mut w = BagWriter::create(path, format, BagCompression::None, Some(2048)).unwrap();
        for (topic, datatype) in topics {
            w.channel(topic, datatype).unwrap();
        }
        TestBag(w)
    }

    fn encoding(&self) -> Encoding {
        self.0.encoding()
    }

    fn put(&mut self, topic: usize, time_ns: i64, data: &[u8]) {
        self.0.write(topic, time_ns as u64, data).unwrap();
    }

    fn finish(self) {
        self.0.finish().unwrap();
    }
}

/// The field table of packed float32 points with these fields, in this order.
fn float32_fields(names: &[&str]) -> Vec<PointFieldMsg> {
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
fn cloud_msg(encoding: Encoding, stamp: i64, frame: &str, points: &[[f32; 5]]) -> Vec<u8> {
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
fn le_bytes(points: &[[f32; 5]]) -> Vec<u8> {
    points
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect()
}

fn scan_points(k: usize) -> Vec<[f32; 5]> {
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
fn body_pose(t: f64) -> Pose {
    pose_from_ypr(Vector3::new(5.0 * t, 0.4 * t * t, 0.0), 0.1 * t, 0.0, 0.0)
}

const SEC: i64 = 1_000_000_000;

fn frames_of(dir: &Path) -> (RadarSequenceDir, Vec<Vec<u8>>, Vec<Pose>, String) {
    let seq = RadarSequenceDir::open(dir).unwrap();
    let frames = (0..seq.meta.frames)
        .map(|k| std::fs::read(seq.frame_path(k)).unwrap())
        .collect();
    let poses = seq.read_poses().unwrap();
    let times = std::fs::read_to_string(seq.timestamps_path()).unwrap();
    (seq, frames, poses, times)
}

fn assert_poses_close(a: &[Pose], b: &[Pose], tol: f64) {
    assert_eq!(a.len(), b.len());
    for (k, (a, b)) in a.iter().zip(b).enumerate() {
        let d = (a - b).abs().max();
        assert!(d < tol, "pose {k}: differs by {d}");
    }
}

/// A synthetic drive exported to every format and compression and read back gives the folder it
/// came from: the same bytes in every frame, the same times, poses within 1e-9.
#[test]
fn a_drive_round_trips_through_every_bag_format() {
    let tmp = tempfile::tempdir().unwrap();
    let tree = tmp.path().join("synth");
    let options = SynthOptions::vod_like(1, 25, 3);
    generate(&tree, &options, false).unwrap();
    let vod = &load_sequences(&tree).unwrap().sequences[0];

    // The VoD drive → MCAP → the source folder A.
    let first = tmp.path().join("first.mcap");
    export(vod, &first, &ExportOptions::default()).unwrap();
    let source = tmp.path().join("A");
    let bag_options = BagOptions {
        gt_topic: Some("/odom".into()),
        ..Default::default()
    };
    let report = convert(&first, &bag_options, &source).unwrap();
    assert_eq!((report.scans, report.frames), (25, 25));
    let (a_seq, a_frames, a_poses, a_times) = frames_of(&source);
    assert_eq!(a_seq.fields, vod.fields, "fields in the cloud's own order");
    for (k, frame) in a_frames.iter().enumerate() {
        assert_eq!(
            *frame,
            vod.read_frame(k).unwrap().to_bin_bytes(),
            "frame {k}: the points bit for bit"
        );
    }
    assert_poses_close(&a_poses, &vod.poses, 1e-9);

    // A → every format and compression → B == A.
    let a = &load_sequences(&source).unwrap().sequences[0];
    for (ext, compression) in [
        ("bag", BagCompression::None),
        ("bag", BagCompression::Bz2),
        ("bag", BagCompression::Lz4),
        ("mcap", BagCompression::None),
        ("mcap", BagCompression::Lz4),
        ("mcap", BagCompression::Zstd),
    ] {
        let format = if ext == "bag" {
            BagFormat::Ros1
        } else {
            BagFormat::Mcap
        };
        let path = tmp.path().join(format!("{compression:?}.{ext}"));
        let export_options = ExportOptions {
            format,
            compression,
            ..Default::default()
        };
        export(a, &path, &export_options).unwrap();
        assert_eq!(BagFormat::detect(&path), Some(format));
        let out = tmp.path().join(format!("B-{compression:?}-{ext}"));
        convert(&path, &bag_options, &out).unwrap();
        let (_, frames, poses, times) = frames_of(&out);
        assert!(frames == a_frames, "{ext} {compression:?}: frames differ");
        assert_eq!(times, a_times, "{ext} {compression:?}");
        assert_poses_close(&poses, &a_poses, 1e-9);
        let summary = inspect(&path).unwrap();
        let radar = summary
            .topics
            .iter()
            .find(|t| t.topic == "/radar/points")
            .unwrap();
        assert_eq!(radar.count, 25);
        assert!((radar.rate_hz() - 13.0).abs() < 1e-6, "{}", radar.rate_hz());
    }
}

/// Every PointField datatype, big-endian data, padding inside a point and at the end of a row,
/// two rows, and NaN points of a non-dense cloud (dropped and counted), in both encodings.
#[test]
fn point_cloud2_is_decoded_from_its_field_table() {
    use pointcloud2::*;
    for encoding in [Encoding::Ros1, Encoding::Cdr] {
        for big in [false, true] {
            // x f64 @0, y f32 @8, z i16 @12, (pad 2) rcs i8 @16, v_r u16 @18, intensity u32 @20,
            // snr i32 @24, power u8 @28, pad to a 32-byte point; rows of 3 points + 8 bytes.
            let layout = [
                ("x", 0, FLOAT64),
                ("y", 8, FLOAT32),
                ("z", 12, INT16),
                ("rcs", 16, INT8),
                ("doppler", 18, UINT16),
                ("intensity", 20, UINT32),
                ("snr", 24, INT32),
                ("power", 28, UINT8),
            ];
            let fields: Vec<PointFieldMsg> = layout
                .iter()
                .map(|&(name, offset, datatype)| PointFieldMsg {
                    name: name.into(),
                    offset,
                    datatype,
                    count: 1,
                })
                .collect();
            let (step, row_step) = (32usize, 3 * 32 + 8);
            let mut data = vec![0xAAu8; 2 * row_step];
            let put = |data: &mut Vec<u8>, at: usize, bytes: &[u8]| {
                let mut b = bytes.to_vec();
                if big {
                    b.reverse();
                }
                data[at..at + b.len()].copy_from_slice(&b);
            };
            for row in 0..2 {
                for p in 0..3 {
                    let at = row * row_step + p * step;
                    let i = (row * 3 + p) as f64;
                    let x = if row == 1 && p == 1 {
                        f64::NAN
                    } else {
                        1.5 + i
                    };
                    put(&mut data, at, &x.to_le_bytes());
                    put(&mut data, at + 8, &(-2.25f32 - i as f32).to_le_bytes());
                    put(&mut data, at + 12, &(-(i as i16) - 300).to_le_bytes());
                    put(&mut data, at + 16, &(-(i as i8) - 7).to_le_bytes());
                    put(&mut data, at + 18, &(600u16 + i as u16).to_le_bytes());
                }
            }
            let msg = encode::point_cloud2(
                encoding,
                &PointCloud2Msg {
                    header: Header {
                        stamp_ns: 7 * SEC + 5,
                        frame_id: "radar".into(),
                    },
                    height: 2,
                    width: 3,
                    fields,
                    is_bigendian: big,
                    point_step: step as u32,
                    row_step: row_step as u32,
                    data: &data,
                    is_dense: false,
                },
            );
            let decoded = PointCloud2Msg::decode(&msg, encoding).unwrap();
            assert_eq!(decoded.header.stamp_ns, 7 * SEC + 5);
            assert_eq!(decoded.header.frame_id, "radar");
            let map = FieldMap {
                overrides: vec![(Field::Vr, "doppler".into())],
            };
            let resolved = map.resolve(&decoded.fields).unwrap();
            let names: Vec<&str> = resolved.iter().map(|(_, f)| f.name.as_str()).collect();
            assert_eq!(
                names,
                ["x", "y", "z", "rcs", "doppler"],
                "rcs is `rcs` itself"
            );
            let out = decode_cloud(&decoded, &resolved).unwrap();
            assert_eq!(out.dropped_non_finite, 1, "{encoding:?} big={big}");
            assert_eq!(out.cloud.len(), 5);
            let want_index = [0.0, 1.0, 2.0, 3.0, 5.0];
            for (p, &i) in want_index.iter().enumerate() {
                assert_eq!(
                    out.cloud.point(p),
                    [
                        1.5 + i as f32,
                        -2.25 - i as f32,
                        -i as f32 - 300.0,
                        -i as f32 - 7.0,
                        600.0 + i as f32
                    ],
                    "{encoding:?} big={big} point {p}"
                );
            }
            // The remaining datatypes: u32 intensity and i32 snr hold the 0xAA padding (beyond any
            // RCS: refused, naming the field), u8 power reads 170.
            for name in ["intensity", "snr"] {
                let map = FieldMap {
                    overrides: vec![(Field::Rcs, name.into())],
                };
                let r = map.resolve(&decoded.fields).unwrap();
                let out = decode_cloud(&decoded, &r);
                // 0xAAAAAAAA as u32 is beyond what RCS can be: refused, naming the field.
                let err = out.unwrap_err();
                assert!(err.contains(name), "{err}");
            }
            let map = FieldMap {
                overrides: vec![(Field::Rcs, "power".into())],
            };
            let r = map.resolve(&decoded.fields).unwrap();
            let out = decode_cloud(&decoded, &r).unwrap();
            let rcs = out.cloud.column(Field::Rcs).unwrap();
            assert_eq!(rcs, 4, "fields after x, y, z in the message's order");
            assert_eq!(out.cloud.point(0)[rcs], 170.0);
        }
    }
}

#[test]
fn a_missing_field_is_named() {
    let fields = float32_fields(&["x", "y", "intensity"]);
    let err = FieldMap::default().resolve(&fields).unwrap_err();
    assert!(
        err.contains("no `z` field") && err.contains("x, y, intensity"),
        "{err}"
    );
    let mut with_z = fields.clone();
    with_z.push(PointFieldMsg {
        name: "z".into(),
        offset: 12,
        datatype: pointcloud2::FLOAT32,
        count: 1,
    });
    let map = FieldMap {
        overrides: vec![FieldMap::parse_override("v_r=doppler").unwrap()],
    };
    let err = map.resolve(&with_z).unwrap_err();
    assert!(
        err.contains("--field v_r=doppler") && err.contains("no field `doppler`"),
        "{err}"
    );
    assert!(FieldMap::parse_override("x=foo").is_err());
    assert!(FieldMap::parse_override("speed").is_err());
}

/// Writes a drive of `n` scans on `/radar` with Odometry of `base_link` on `/odom` and the
/// mounting on `/tf_static`; `order` permutes the scans as written.
fn drive_bag(path: &Path, format: BagFormat, n: usize, order: &[usize], extra_radar: bool) -> Pose {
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

/// Out-of-order stamps are put in order, the poses are the ground truth interpolated at each scan
/// and composed with the mounting from /tf_static; two radars need --topic.
#[test]
fn scans_are_ordered_and_posed_at_their_stamps() {
    let tmp = tempfile::tempdir().unwrap();
    for format in [BagFormat::Ros1, BagFormat::Mcap] {
        let path = tmp.path().join(format!("drive-{format:?}"));
        let order = [3, 0, 1, 2, 5, 4, 6, 7, 9, 8];
        let mount = drive_bag(&path, format, 10, &order, true);
        let mut options = BagOptions {
            gt_topic: Some("/odom".into()),
            ..Default::default()
        };
        let out = tmp.path().join(format!("seq-{format:?}"));
        let err = convert(&path, &options, &out).unwrap_err().to_string();
        assert!(
            err.contains("2 PointCloud2 topics") && err.contains("/radar_rear"),
            "{err}"
        );
        options.topic = Some("/radar".into());
        let report = convert(&path, &options, &out).unwrap();
        assert_eq!(report.frames, 10);
        let (seq, frames, poses, times) = frames_of(&out);
        assert_eq!(
            seq.fields,
            [Field::X, Field::Y, Field::Z, Field::Rcs, Field::Vr]
        );
        for (k, bytes) in frames.iter().enumerate() {
            let want = le_bytes(&scan_points(k));
            assert_eq!(*bytes, want, "frame {k} holds scan {k}");
        }
        let want_times: String = (0..10)
            .map(|k| format!("{:.9}\n", 0.05 + k as f64 * 0.1))
            .collect();
        assert_eq!(times, want_times);
        // Scan stamps fall between the 20 Hz ground-truth samples: interpolated, not snapped.
        let sensor = |k: usize| body_pose(0.05 + k as f64 * 0.1) * mount;
        let s0 = inverse(&sensor(0));
        let want: Vec<Pose> = (0..10).map(|k| s0 * sensor(k)).collect();
        // Linear interpolation of a curved path between samples 50 ms apart: ~1e-4 m.
        assert_poses_close(&poses, &want, 2e-3);
    }
}

/// A TF ground truth of two hops (map → odom → base_link) with --gt-frames, the extrinsic given
/// on the command line, and scans outside the ground truth's range left out and counted.
#[test]
fn tf_chains_extrinsics_and_the_time_range() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("tf.mcap");
    let mut bag = TestBag::new(
        &path,
        BagFormat::Mcap,
        &[
            ("/radar", "sensor_msgs/PointCloud2"),
            ("/tf", "tf2_msgs/TFMessage"),
        ],
    );
    let enc = bag.encoding();
    let map_from_odom = pose_from_ypr(Vector3::new(100.0, -50.0, 1.0), 0.7, 0.0, 0.0);
    for i in 0..=20 {
        let t = SEC + i as i64 * SEC / 10; // ground truth from 1 s to 3 s
        let msg = encode::tf_message(
            enc,
            &[
                (t, "map", "odom", map_from_odom),
                (t, "odom", "base_link", body_pose(t as f64 * 1e-9)),
            ],
        );
        bag.put(1, t, &msg);
    }
    for k in 0..40 {
        let t = k as i64 * SEC / 10; // scans from 0 s to 3.9 s
        bag.put(0, t, &cloud_msg(enc, t, "radar", &scan_points(k)));
    }
    bag.finish();
    let mut options = BagOptions {
        gt_topic: Some("/tf".into()),
        ..Default::default()
    };
    let out = tmp.path().join("seq");
    let err = convert(&path, &options, &out).unwrap_err().to_string();
    assert!(
        err.contains("--gt-frames") && err.contains("odom → base_link"),
        "{err}"
    );
    options.gt_frames = Some(("map".into(), "base_link".into()));
    let err = convert(&path, &options, &out).unwrap_err().to_string();
    assert!(
        err.contains("--extrinsic") && err.contains("`radar`"),
        "{err}"
    );
    let mount = ronet_data::bag::parse_extrinsic("1.5 -0.2 0.8 0 0 90").unwrap();
    options.extrinsic = Some(mount);
    let report = convert(&path, &options, &out).unwrap();
    assert_eq!(report.outside_ground_truth, (10, 9), "{report:?}");
    assert_eq!(report.frames, 21);
    assert!(report.to_text().contains("10 scans before and 9 after"));
    let (_, _, poses, _) = frames_of(&out);
    // The ground truth is sampled at exactly the scan stamps here: exact up to rounding.
    let sensor = |k: usize| map_from_odom * body_pose(1.0 + k as f64 * 0.1) * mount;
    let s0 = inverse(&sensor(0));
    let want: Vec<Pose> = (0..21).map(|k| s0 * sensor(k)).collect();
    assert_poses_close(&poses, &want, 1e-9);
}

/// A bag cut off while recording (MCAP, or a ROS 1 bag whose index was never written) keeps the
/// scans of the chunks before the cut and says where the cut is; nothing panics.
#[test]
fn truncated_bags() {
    let tmp = tempfile::tempdir().unwrap();
    for format in [BagFormat::Mcap, BagFormat::Ros1] {
        let whole = tmp.path().join(format!("whole-{format:?}"));
        drive_bag(&whole, format, 10, &(0..10).collect::<Vec<_>>(), false);
        let bytes = std::fs::read(&whole).unwrap();
        let cut = tmp.path().join(format!("cut-{format:?}"));
        std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
        let options = BagOptions {
            gt_topic: Some("/odom".into()),
            ..Default::default()
        };
        let out = tmp.path().join(format!("out-{format:?}"));
        let report = convert(&cut, &options, &out).unwrap();
        let t = report.truncation.clone().expect("reported");
        assert!(
            t.offset > 0 && t.offset <= bytes.len() as u64 / 3,
            "{format:?}: {t:?}"
        );
        assert!(report.frames >= 2 && report.frames < 10, "{report:?}");
        assert!(report.to_text().contains("truncated at byte"));
        // The kept scans are the first ones, unchanged.
        let (_, frames, _, _) = frames_of(&out);
        for (k, bytes) in frames.iter().enumerate() {
            let want = le_bytes(&scan_points(k));
            assert_eq!(*bytes, want, "{format:?} frame {k}");
        }
        if format == BagFormat::Ros1 {
            assert!(t.message.contains("not closed"), "{t:?}");
        }
    }
    // Cut inside the first chunk: nothing to convert, and the error says why.
    for (format, cut_at) in [(BagFormat::Ros1, 4200), (BagFormat::Mcap, 120)] {
        let bytes = std::fs::read(tmp.path().join(format!("whole-{format:?}"))).unwrap();
        let cut = tmp.path().join(format!("first-chunk-{format:?}"));
        std::fs::write(&cut, &bytes[..cut_at]).unwrap();
        for topic in [None, Some("/radar".to_owned())] {
            let options = BagOptions {
                topic: topic.clone(),
                ..Default::default()
            };
            let out = tmp.path().join("out-first-chunk");
            let err = convert(&cut, &options, &out).unwrap_err().to_string();
            assert!(
                err.contains("PointCloud2") && err.contains("the bag is truncated at byte"),
                "{format:?} {topic:?}: {err}"
            );
            assert!(!out.exists());
        }
    }
    // Not a bag at all.
    let junk = tmp.path().join("junk.bag");
    std::fs::write(&junk, b"hello").unwrap();
    let err = inspect(&junk).unwrap_err().to_string();
    assert!(err.contains("junk.bag") && err.contains("MCAP"), "{err}");
}

/// A corrupt message is named by topic and index, and the output folder is not created.
#[test]
fn a_corrupt_message_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let path: PathBuf = tmp.path().join("bad.bag");
    let mut bag = TestBag::new(
        &path,
        BagFormat::Ros1,
        &[
            ("/radar", "sensor_msgs/PointCloud2"),
            ("/odom", "nav_msgs/Odometry"),
        ],
    );
    let enc = bag.encoding();
    bag.put(0, 0, &cloud_msg(enc, 0, "radar", &scan_points(0)));
    let mut short = cloud_msg(enc, SEC, "radar", &scan_points(1));
    short.truncate(short.len() - 30);
    bag.put(0, SEC, &short);
    bag.finish();
    let options = BagOptions {
        gt_topic: Some("/odom".into()),
        ..Default::default()
    };
    let out = tmp.path().join("out");
    let err = convert(&path, &options, &out).unwrap_err().to_string();
    assert!(
        err.contains("bad.bag") && err.contains("/radar message 1") && err.contains("data"),
        "{err}"
    );
    assert!(!out.exists());
    assert!(
        !tmp.path().join(".out.partial").exists(),
        "the staging folder is removed"
    );
}

/// The MCAP records after the magic: (offset, opcode, length) up to the first chunk's end.
fn mcap_records(bytes: &[u8]) -> Vec<(usize, u8, u64)> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap());
        out.push((at, bytes[at], len));
        if bytes[at] == 0x06 {
            break;
        }
        at += 9 + len as usize;
    }
    out
}

/// An MCAP drive that converts, its bytes, and the options converting it.
fn mcap_drive(dir: &Path) -> (Vec<u8>, BagOptions) {
    let whole = dir.join("whole.mcap");
    drive_bag(
        &whole,
        BagFormat::Mcap,
        10,
        &(0..10).collect::<Vec<_>>(),
        false,
    );
    let options = BagOptions {
        gt_topic: Some("/odom".into()),
        ..Default::default()
    };
    convert(&whole, &options, &dir.join("whole")).unwrap();
    (std::fs::read(&whole).unwrap(), options)
}

/// A record length of 2^62 in an MCAP file (in the header record or a chunk) is refused, naming
/// the file, before anything is allocated (the process aborted allocating 4.6e18 bytes).
#[test]
fn mcap_lengths_beyond_the_file_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let (bytes, options) = mcap_drive(tmp.path());
    let records = mcap_records(&bytes);
    let chunk = records.iter().find(|r| r.1 == 0x06).expect("a chunk").0;
    for (name, at) in [("header", records[0].0), ("chunk", chunk)] {
        let mut damaged = bytes.clone();
        damaged[at + 1..at + 9].copy_from_slice(&(1u64 << 62).to_le_bytes());
        let path = tmp.path().join(format!("long-{name}.mcap"));
        std::fs::write(&path, &damaged).unwrap();
        let out = tmp.path().join(format!("out-long-{name}"));
        let err = convert(&path, &options, &out).unwrap_err().to_string();
        assert!(
            err.contains(&format!("long-{name}.mcap")) && err.contains("exceeds limit"),
            "{name}: {err}"
        );
        assert!(!out.exists());
    }
}

/// An MCAP chunk whose bytes were changed under its CRC (the first scan's first x moved by 8 m) is
/// refused by convert and inspect before any of its scans is converted.
#[test]
fn a_changed_mcap_chunk_fails_its_crc() {
    let tmp = tempfile::tempdir().unwrap();
    let (bytes, options) = mcap_drive(tmp.path());
    let x = scan_points(0)[0][0];
    let mut points = le_bytes(&scan_points(0));
    let at = bytes
        .windows(points.len())
        .position(|w| w == points.as_slice())
        .expect("scan 0 stored uncompressed");
    points[..4].copy_from_slice(&(x + 8.0).to_le_bytes());
    let mut damaged = bytes.clone();
    damaged[at..at + points.len()].copy_from_slice(&points);
    let path = tmp.path().join("bad-crc.mcap");
    std::fs::write(&path, &damaged).unwrap();
    let out = tmp.path().join("out-bad-crc");
    let err = convert(&path, &options, &out).unwrap_err().to_string();
    assert!(
        err.contains("bad-crc.mcap") && err.contains("CRC failed"),
        "{err}"
    );
    assert!(!out.exists());
    let err = inspect(&path).unwrap_err().to_string();
    assert!(err.contains("CRC failed"), "{err}");
}

/// A PointCloud2 of width 0 and four billion rows is an empty scan, read at once (visiting every
/// row took seconds per message: a bag of them would not finish).
#[test]
fn an_empty_cloud_of_billions_of_rows_is_read_at_once() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("tall.bag");
    let mut bag = TestBag::new(
        &path,
        BagFormat::Ros1,
        &[
            ("/radar", "sensor_msgs/PointCloud2"),
            ("/odom", "nav_msgs/Odometry"),
        ],
    );
    let enc = bag.encoding();
    let fields = float32_fields(&["x", "y", "z"]);
    for k in 0..200i64 {
        let msg = encode::point_cloud2(
            enc,
            &PointCloud2Msg {
                header: Header {
                    stamp_ns: k * SEC / 10,
                    frame_id: "radar".into(),
                },
                height: 4_000_000_000,
                width: 0,
                fields: fields.clone(),
                is_bigendian: false,
                point_step: 12,
                row_step: 0,
                data: &[],
                is_dense: true,
            },
        );
        bag.put(0, k * SEC / 10, &msg);
    }
    bag.finish();
    let report = inspect(&path).unwrap().to_text();
    assert!(report.contains("/radar"), "{report}");
    let out = tmp.path().join("out");
    let converted = convert(&path, &BagOptions::default(), &out).unwrap();
    assert_eq!(converted.frames, 200);
    let seq = RadarSequenceDir::open(&out).unwrap();
    assert!((0..200).all(|k| std::fs::read(seq.frame_path(k)).unwrap().is_empty()));
}

/// A bag path that cannot be read is named with the reason, by convert as by inspect.
#[test]
fn a_missing_bag_is_named_as_missing() {
    let tmp = tempfile::tempdir().unwrap();
    let nope = tmp.path().join("nope.bag");
    let options = BagOptions::default();
    for err in [
        convert(&nope, &options, &tmp.path().join("out"))
            .unwrap_err()
            .to_string(),
        inspect(&nope).unwrap_err().to_string(),
    ] {
        assert!(
            err.contains("nope.bag") && err.contains("No such file") && !err.contains("MCAP"),
            "{err}"
        );
    }
    let err = inspect(tmp.path()).unwrap_err().to_string();
    assert!(err.contains("not a ROS 1 bag"), "{err}");
}

/// An export the format cannot hold (zstd in a ROS 1 bag, bz2 in an MCAP, no lap at all) is
/// refused naming the bag asked for, and leaves nothing beside it (the error named the temporary
/// file, which stayed).
#[test]
fn an_impossible_export_is_refused_and_leaves_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let tree = tmp.path().join("synth");
    generate(&tree, &SynthOptions::vod_like(1, 10, 3), false).unwrap();
    let drive = &load_sequences(&tree).unwrap().sequences[0];
    for (name, format, compression, repeat, says) in [
        (
            "x.bag",
            BagFormat::Ros1,
            BagCompression::Zstd,
            1,
            "no zstd chunks",
        ),
        (
            "x.mcap",
            BagFormat::Mcap,
            BagCompression::Bz2,
            1,
            "no bz2 chunks",
        ),
        (
            "y.bag",
            BagFormat::Ros1,
            BagCompression::None,
            0,
            "--repeat 0",
        ),
    ] {
        let path = tmp.path().join(name);
        let options = ExportOptions {
            format,
            compression,
            repeat,
            ..Default::default()
        };
        let err = export(drive, &path, &options).unwrap_err().to_string();
        assert!(
            err.starts_with(&path.display().to_string()) && err.contains(says),
            "{err}"
        );
        let left: Vec<_> = std::fs::read_dir(tmp.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .filter(|n| n != "synth")
            .collect();
        assert!(left.is_empty(), "{left:?}");
    }
}

/// Bags as the TI mmWave ROS driver records them (`intensity` and `velocity` fields, header
/// stamps all equal) and with the other unusable stamps drivers write: `--stamps auto` times the
/// scans by the record times and says why, `--stamps header` refuses naming `--stamps receive`,
/// and header stamps that only lag the record times are kept.
#[test]
fn unusable_header_stamps_fall_back_to_the_record_times() {
    use ronet_data::bag::StampSource;
    use ronet_data::bag::write::ScanStamps;

    let tmp = tempfile::tempdir().unwrap();
    let tree = tmp.path().join("synth");
    generate(&tree, &SynthOptions::vod_like(1, 30, 4), false).unwrap();
    let drive = &load_sequences(&tree).unwrap().sequences[0];
    let frame_times: String = (0..30)
        .map(|k| format!("{:.9}\n", drive.frames[k].time_s))
        .collect();
    let ti_names = vec![
        ("v_r".to_string(), "velocity".to_string()),
        ("rcs".to_string(), "intensity".to_string()),
    ];
    let convert_with = |path: &Path, stamps: StampSource, out: &str| {
        let options = BagOptions {
            gt_topic: Some("/odom".into()),
            stamps,
            ..Default::default()
        };
        convert(path, &options, &tmp.path().join(out))
    };
    for (i, (stamps, why)) in [
        (ScanStamps::Constant(5_000_000_000), "are the same"),
        (ScanStamps::Zero, "are 0"),
        (ScanStamps::Repeated(3), "repeat an earlier one"),
    ]
    .into_iter()
    .enumerate()
    {
        for format in [BagFormat::Ros1, BagFormat::Mcap] {
            let path = tmp.path().join(format!("ti-{i}-{format:?}"));
            let export_options = ExportOptions {
                format,
                scan_stamps: stamps,
                field_names: ti_names.clone(),
                ..Default::default()
            };
            export(drive, &path, &export_options).unwrap();
            let summary = inspect(&path).unwrap().to_text();
            assert!(
                summary.contains("intensity:f32 velocity:f32")
                    && summary.contains(why)
                    && summary.contains("| record times |"),
                "{summary}"
            );
            let report = convert_with(&path, StampSource::Auto, &format!("auto-{i}-{format:?}"))
                .unwrap_or_else(|e| panic!("{stamps:?} {format:?}: {e}"));
            assert_eq!(report.frames, 30, "{stamps:?}");
            let text = report.to_text();
            assert!(
                text.contains("note: topic `/radar/points`") && text.contains(why),
                "{text}"
            );
            let (seq, _, poses, times) = frames_of(&report.out);
            assert_eq!(times, frame_times, "the record times are the frame times");
            assert!(seq.fields.contains(&Field::Vr) && seq.fields.contains(&Field::Rcs));
            assert_poses_close(&poses, &drive.poses, 1e-9);

            let err = convert_with(&path, StampSource::Header, &format!("h-{i}-{format:?}"))
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("--stamps receive") && err.contains(why),
                "{err}"
            );
            let report =
                convert_with(&path, StampSource::Receive, &format!("r-{i}-{format:?}")).unwrap();
            assert_eq!((report.frames, report.stamp_note.clone()), (30, None));
        }
    }

    // Header stamps 40 ms behind the record times: usable, kept; the first scan, now before the
    // ground truth's first sample, is left out.
    let path = tmp.path().join("lagging.mcap");
    let export_options = ExportOptions {
        scan_stamps: ScanStamps::Lagging(40_000_000),
        ..Default::default()
    };
    export(drive, &path, &export_options).unwrap();
    let report = convert_with(&path, StampSource::Auto, "lagging").unwrap();
    assert_eq!(report.stamp_note, None);
    assert_eq!((report.frames, report.outside_ground_truth), (29, (1, 0)));
    let (_, _, _, times) = frames_of(&report.out);
    let lagged: String = (1..30)
        .map(|k| format!("{:.9}\n", drive.frames[k].time_s - 0.04))
        .collect();
    assert_eq!(times, lagged);
}
