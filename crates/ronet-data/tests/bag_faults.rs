//! Damaged and impossible bags (ROS 1 and MCAP, written by these tests): cut, corrupt, lengths
//! beyond the file, a changed chunk under its CRC, a cloud of billions of empty rows, a missing
//! file, an export the format cannot hold. Each is refused naming the bag, or read as far as it
//! is whole.

use std::path::{Path, PathBuf};

use ronet_data::bag::wire::{Header, PointCloud2Msg, encode};
use ronet_data::bag::write::{BagCompression, ExportOptions, export};
use ronet_data::bag::{BagFormat, BagOptions, convert, inspect};
use ronet_data::load_sequences;
use ronet_data::radar_sequence::RadarSequenceDir;
use ronet_data::synth::{SynthOptions, generate};

mod bag_common;
use bag_common::*;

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
