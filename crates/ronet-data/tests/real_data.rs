//! The real VoD data in ../shared/data (skipped, with one line, when absent).

mod common;

use std::process::Command;

use common::shared_data;
use ronet_data::{Field, PreprocessConfig, VodRoot, load_sequences};

#[test]
fn vod_example_frames_have_the_published_point_counts() {
    let Some(root) = shared_data("vod-example") else {
        return;
    };
    let vod = VodRoot::open(&root).unwrap();
    assert_eq!(vod.frame_ids().unwrap(), [549, 1047, 1201]);
    let calib = vod.read_calib(549).unwrap();
    for (id, raw) in [(549, 322), (1047, 352), (1201, 242)] {
        let cloud = vod.read_radar(id).unwrap();
        assert_eq!(cloud.len(), raw, "frame {id}");
        let time = cloud.column(Field::Time).unwrap();
        assert!((0..cloud.len()).all(|i| cloud.point(i)[time] == 0.0));
        assert_eq!(
            vod.read_calib(id).unwrap(),
            calib,
            "the three calib files are identical"
        );
        let poses = vod.read_poses(id).unwrap();
        assert!(poses.map_from_camera.is_some() && poses.utm_from_camera.is_some());
        let sampled = PreprocessConfig::default()
            .run(&cloud, Some(&calib), &id.to_string())
            .unwrap();
        assert_eq!(sampled.positions.len(), 256);
    }
}

#[test]
fn inspect_json_reports_raw_and_cropped_counts() {
    let Some(root) = shared_data("vod-example") else {
        return;
    };
    let out = Command::new(env!("CARGO_BIN_EXE_ronet-data"))
        .arg("inspect")
        .arg(&root)
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let frames: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .filter(|v: &serde_json::Value| v["kind"] == "frame")
        .collect();
    let got: Vec<(String, u64, u64)> = frames
        .iter()
        .map(|f| {
            (
                f["frame"].as_str().unwrap().to_owned(),
                f["points_raw"].as_u64().unwrap(),
                f["points_cropped"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        got,
        [
            ("00549".into(), 322, 223),
            ("01047".into(), 352, 221),
            ("01201".into(), 242, 181)
        ]
    );
}

#[test]
fn vod_real_xyz_clips_load_with_their_frame_counts() {
    let Some(root) = shared_data("vod-real-xyz") else {
        return;
    };
    let set = load_sequences(&root).unwrap();
    assert!(set.cuts.is_empty(), "{:?}", set.cuts);
    let got: Vec<(&str, usize)> = set
        .sequences
        .iter()
        .map(|s| (s.name.as_str(), s.len()))
        .collect();
    assert_eq!(
        got,
        [
            ("delft_12", 337),
            ("delft_19", 783),
            ("delft_23", 267),
            ("delft_24", 346),
            ("delft_26", 257)
        ]
    );
    for seq in &set.sequences {
        assert_eq!(seq.fields, [Field::X, Field::Y, Field::Z]);
        assert!(
            seq.path_length_m() > 10.0,
            "{} {}",
            seq.name,
            seq.path_length_m()
        );
    }
    // delft_26 mostly stands still; delft_24 is the longest drive.
    assert!(set.sequences[4].path_length_m() < 40.0);
    assert!(set.sequences[3].path_length_m() > 200.0);
    // The default features need v_r and rcs, which this data lacks: a clear error naming both.
    let err =
        ronet_data::Dataset::new(set.sequences.clone(), PreprocessConfig::default()).unwrap_err();
    assert!(
        err.to_string().contains("v_r") && err.to_string().contains("delft_12"),
        "{err}"
    );
    let geometry = PreprocessConfig {
        features: vec![],
        ..Default::default()
    };
    let data = ronet_data::Dataset::new(set.sequences, geometry).unwrap();
    let pair = data.pair(0, 0).unwrap();
    assert_eq!(pair.source.positions.len(), 256);
}

/// The real Doppler sequences: the 2-D sensors are reported as such, their real scan
/// times are read (nuScenes drops scans, bridged: no sequence is split), and v_r is present.
#[test]
fn doppler_real_sequences_are_2d_with_real_times() {
    let Some(root) = shared_data("doppler-real") else {
        return;
    };
    let set = load_sequences(&root).unwrap();
    assert!(set.cuts.is_empty(), "{:?}", set.cuts);
    assert_eq!(set.sequences.len(), 7);
    for seq in &set.sequences {
        assert!(seq.fields.contains(&Field::Vr), "{}", seq.name);
        let dts: Vec<f64> = seq
            .frames
            .windows(2)
            .map(|w| w[1].time_s - w[0].time_s)
            .collect();
        let max = dts.iter().copied().fold(0.0, f64::max);
        let min = dts.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(min > 0.05 && max < 0.2, "{}: dt {min}..{max}", seq.name);
    }
    // nuScenes scene-0061 drops scans: its longest gap is about twice its spacing.
    let nus = &set.sequences[0];
    assert_eq!(nus.name, "nus_0061_front");
    let gaps: Vec<f64> = nus
        .frames
        .windows(2)
        .map(|w| w[1].time_s - w[0].time_s)
        .collect();
    assert!(gaps.iter().any(|&g| g > 0.12), "{gaps:?}");

    let out = Command::new(env!("CARGO_BIN_EXE_ronet-data"))
        .arg("inspect")
        .arg(&root)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("7 of 7 sequences have no elevation"),
        "{text}"
    );
    assert!(
        text.contains("| rs105_radar2 |") && text.contains("none (2-D"),
        "{text}"
    );
}

/// The bands the `auto-2d` synthetic profile is checked against hold for the real forward-looking
/// 2-D sequences they were taken from.
#[test]
fn real_forward_2d_sequences_are_inside_their_own_targets() {
    let Some(root) = shared_data("doppler-real") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    for name in [
        "rs105_radar2",
        "rs105_radar3",
        "nus_0061_front",
        "nus_0103_front",
        "nus_0655_front",
    ] {
        std::os::unix::fs::symlink(root.join(name), dir.path().join(name)).unwrap();
    }
    let mut stats = ronet_data::inspect::inspect(dir.path(), &PreprocessConfig::default())
        .unwrap()
        .stats;
    stats.target = ronet_data::stats::RealTarget::Automotive2d;
    assert!(
        stats.within_targets(),
        "outside: {:?}\n{}",
        stats.failures(),
        stats.to_table()
    );
}
