//! ROS bags: bags these tests write themselves (ROS 1 with ronet's writer, MCAP with the `mcap`
//! crate's), read back through `inspect`, `convert` and the PointCloud2 / ground-truth decoders.

use std::path::Path;

use nalgebra::Vector3;
use ronet_data::bag::pointcloud2::{self, FieldMap};
use ronet_data::bag::wire::{Encoding, Header, PointCloud2Msg, PointFieldMsg, encode};
use ronet_data::bag::write::{BagCompression, ExportOptions, export};
use ronet_data::bag::{BagFormat, BagOptions, convert, inspect};
use ronet_data::geometry::{Pose, inverse, pose_from_ypr};
use ronet_data::synth::{SynthOptions, generate};
use ronet_data::{Field, load_sequences};

mod bag_common;
use bag_common::*;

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
