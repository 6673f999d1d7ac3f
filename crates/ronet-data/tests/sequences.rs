//! Sequences from VoD trees and radar-sequence folders: the ground-truth chain, the split table,
//! gap/jump detection and bad input.

mod common;

use common::{VodTree, ahead_points, write_folder};
use nalgebra::Vector3;
use ronet_data::geometry::{Pose, inverse, pose_from_ypr, rotation_angle, translation};
use ronet_data::sequence::SplitReason;
use ronet_data::{Calib, DataError, Split, load_sequences};

const TWO_CLIPS: &str = r#"
source = "test"
[[clip]]
name = "a"
first_frame = 0
last_frame = 9
split = "train"
[[clip]]
name = "b"
first_frame = 10
last_frame = 14
split = "test"
"#;

#[test]
fn pose_chain_matches_a_hand_computed_case() {
    // Camera moves 1 m along its optical axis (camera z). In radar coordinates that is the third row
    // of camera_from_radar's rotation: R_cr⁻¹ · (0, 0, 1).
    let dir = tempfile::tempdir().unwrap();
    let tree = VodTree::new(dir.path());
    tree.clips(TWO_CLIPS);
    tree.frame(0, &ahead_points(), Pose::identity());
    tree.frame(
        1,
        &ahead_points(),
        pose_from_ypr(Vector3::new(0.0, 0.0, 1.0), 0.0, 0.0, 0.0),
    );
    let set = load_sequences(dir.path()).unwrap();
    let seq = &set.sequences[0];
    assert_eq!(
        (seq.name.as_str(), seq.len(), seq.split),
        ("a", 2, Split::Train)
    );
    let t = translation(&seq.poses[1]);
    let expected = Vector3::new(0.99390751, -0.01183297, 0.1095802);
    assert!((t - expected).norm() < 1e-3, "{t:?}");
    assert!(rotation_angle(&seq.poses[1]) < 1e-6);
    // Target of pair 0 maps frame-0 points into frame 1: the inverse motion.
    let target = seq.target(0);
    assert!((translation(&target) + expected).norm() < 1e-3);
    assert!((seq.path_length_m() - 1.0).abs() < 1e-6);
}

#[test]
fn targets_chain_back_to_the_poses() {
    let dir = tempfile::tempdir().unwrap();
    let tree = VodTree::new(dir.path());
    tree.clips(TWO_CLIPS);
    let c_inv = inverse(&Calib::vod().camera_from_radar);
    for k in 0..8u32 {
        let kf = k as f64;
        let odom_from_radar = pose_from_ypr(
            Vector3::new(0.4 * kf, 0.05 * kf * kf, 0.01 * kf),
            0.03 * kf,
            0.002 * kf,
            -0.001 * kf,
        );
        tree.frame(k, &ahead_points(), odom_from_radar * c_inv);
    }
    let seq = &load_sequences(dir.path()).unwrap().sequences[0];
    let mut pose = Pose::identity();
    for k in 0..seq.pair_count() {
        pose *= inverse(&seq.target(k)); // pose_{k+1} = pose_k · inv(T_k)
        assert!((pose - seq.poses[k + 1]).abs().max() < 1e-9, "pair {k}");
    }
}

#[test]
fn missing_frame_splits_the_sequence_and_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let tree = VodTree::new(dir.path());
    tree.clips(TWO_CLIPS);
    tree.straight_run(0, 10, 0.3);
    std::fs::remove_file(tree.vod.radar_path(4)).unwrap();
    tree.straight_run(10, 5, 0.3);
    let set = load_sequences(dir.path()).unwrap();
    let names: Vec<(&str, usize)> = set
        .sequences
        .iter()
        .map(|s| (s.name.as_str(), s.len()))
        .collect();
    assert_eq!(names, [("a.1", 4), ("a.2", 5), ("b", 5)]);
    assert_eq!(set.cuts.len(), 1);
    assert!(
        matches!(&set.cuts[0].reason, SplitReason::MissingFrames { first, count: 1, .. } if first == "00004")
    );
    assert!(
        set.cuts[0].to_string().contains("00004 is missing"),
        "{}",
        set.cuts[0]
    );
    // Each part starts at identity.
    assert!(translation(&set.sequences[1].poses[0]).norm() < 1e-9);
}

#[test]
fn pose_jump_splits_the_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let tree = VodTree::new(dir.path());
    tree.clips(TWO_CLIPS);
    let c_inv = inverse(&Calib::vod().camera_from_radar);
    for k in 0..10u32 {
        let x = 0.3 * k as f64 + if k >= 6 { 5.0 } else { 0.0 };
        tree.frame(
            k,
            &ahead_points(),
            pose_from_ypr(Vector3::new(x, 0.0, 0.0), 0.0, 0.0, 0.0) * c_inv,
        );
    }
    let set = load_sequences(dir.path()).unwrap();
    assert_eq!(
        set.sequences.iter().map(|s| s.len()).collect::<Vec<_>>(),
        [6, 4]
    );
    let SplitReason::PoseJump {
        from, to, step_m, ..
    } = &set.cuts[0].reason
    else {
        panic!("{:?}", set.cuts)
    };
    assert_eq!((from.as_str(), to.as_str()), ("00005", "00006"));
    assert!((step_m - 5.3).abs() < 1e-6);
    assert!(set.cuts[0].to_string().contains("5.30 m"));
}

#[test]
fn builtin_split_applies_without_clips_toml() {
    let dir = tempfile::tempdir().unwrap();
    let tree = VodTree::new(dir.path());
    tree.straight_run(1803, 3, 0.3); // delft_4, a test clip
    tree.straight_run(544, 3, 0.3); // delft_2, train
    let set = load_sequences(dir.path()).unwrap();
    let got: Vec<(&str, Split)> = set
        .sequences
        .iter()
        .map(|s| (s.name.as_str(), s.split))
        .collect();
    assert_eq!(got, [("delft_2", Split::Train), ("delft_4", Split::Test)]);
    assert_eq!(set.absent_clips.len(), 22);
}

#[test]
fn poses_read_from_lidar_folder_when_radar_has_none() {
    let dir = tempfile::tempdir().unwrap();
    let tree = VodTree::new(dir.path());
    tree.clips(TWO_CLIPS);
    tree.straight_run(0, 3, 0.5);
    let lidar = dir.path().join("lidar/training");
    std::fs::create_dir_all(&lidar).unwrap();
    std::fs::rename(dir.path().join("radar/training/pose"), lidar.join("pose")).unwrap();
    let seq = &load_sequences(dir.path()).unwrap().sequences[0];
    assert!((seq.path_length_m() - 1.0).abs() < 1e-9);
}

#[test]
fn malformed_pose_file_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let tree = VodTree::new(dir.path());
    tree.clips(TWO_CLIPS);
    tree.straight_run(0, 3, 0.5);
    std::fs::write(
        tree.vod.pose_path(1),
        r#"{"mapToCamera": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}"#,
    )
    .unwrap();
    let err = load_sequences(dir.path()).unwrap_err();
    assert!(matches!(err, DataError::MissingOdomPose { .. }), "{err}");
    assert!(err.to_string().contains("00001.json"), "{err}");
}

#[test]
fn radar_file_of_wrong_size_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let tree = VodTree::new(dir.path());
    tree.clips(TWO_CLIPS);
    tree.straight_run(0, 3, 0.5);
    std::fs::write(tree.vod.radar_path(2), [0u8; 29]).unwrap();
    let seq = &load_sequences(dir.path()).unwrap().sequences[0];
    let err = seq.read_frame(2).unwrap_err();
    assert!(
        err.to_string().contains("00002.bin") && err.to_string().contains("29 bytes"),
        "{err}"
    );
}

fn straight_poses(n: usize, step: f64) -> Vec<Pose> {
    (0..n)
        .map(|k| pose_from_ypr(Vector3::new(step * k as f64, 0.0, 0.0), 0.0, 0.0, 0.0))
        .collect()
}

#[test]
fn radar_sequence_folders_load_with_fields() {
    let dir = tempfile::tempdir().unwrap();
    let frames = vec![vec![[5.0f32, 0.0, 0.0], [6.0, 1.0, 0.5]]; 4];
    write_folder(
        &dir.path().join("s1"),
        "s1",
        &straight_poses(4, 0.25),
        &frames,
    );
    write_folder(
        &dir.path().join("s0"),
        "s0",
        &straight_poses(4, 0.5),
        &frames,
    );
    let set = load_sequences(dir.path()).unwrap();
    let names: Vec<&str> = set.sequences.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["s0", "s1"]);
    assert!((set.sequences[1].path_length_m() - 0.75).abs() < 1e-9);
    let cloud = set.sequences[0].read_frame(3).unwrap();
    assert_eq!(cloud.len(), 2);
    assert_eq!(cloud.xyz(1), [6.0, 1.0, 0.5]);
    // A single folder opens as itself.
    assert_eq!(
        load_sequences(&dir.path().join("s1"))
            .unwrap()
            .sequences
            .len(),
        1
    );
}

#[test]
fn folder_with_missing_frame_is_split() {
    let dir = tempfile::tempdir().unwrap();
    let frames = vec![vec![[5.0f32, 0.0, 0.0]]; 6];
    write_folder(dir.path(), "s", &straight_poses(6, 0.25), &frames);
    std::fs::remove_file(dir.path().join("frames/000002.bin")).unwrap();
    let set = load_sequences(dir.path()).unwrap();
    assert_eq!(
        set.sequences.iter().map(|s| s.len()).collect::<Vec<_>>(),
        [2, 3]
    );
    assert!(set.cuts[0].to_string().contains("000002"));
}

/// A frame that the crop empties splits the sequence there, as a missing frame
/// does, and the cut says which frame; a validation name still takes the parts.
#[test]
fn a_frame_the_crop_empties_splits_the_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let mut frames = vec![vec![[5.0f32, 0.0, 0.0], [6.0, 1.0, 0.5]]; 7];
    frames[3] = vec![[5.0, 0.0, 9.0]]; // above z_max_m = 3
    write_folder(dir.path(), "s", &straight_poses(7, 0.25), &frames);
    let crop = ronet_data::CropConfig::default();
    let whole = load_sequences(dir.path()).unwrap();
    assert_eq!(whole.sequences.len(), 1);
    let set = whole.split_at_empty_frames(&crop).unwrap();
    let parts: Vec<(&str, usize)> = set
        .sequences
        .iter()
        .map(|s| (s.name.as_str(), s.len()))
        .collect();
    assert_eq!(parts, [("s.1", 3), ("s.2", 3)]);
    assert!(matches!(
        &set.cuts[0].reason,
        SplitReason::EmptyAfterCrop { frame } if frame == "000003"
    ));
    assert!(
        set.cuts[0]
            .to_string()
            .contains("no point left after the crop")
    );
    // The second part's poses start at its own first frame (frame 4 of the folder).
    assert!(translation(&set.sequences[1].poses[0]).norm() < 1e-12);
    assert!((set.sequences[1].path_length_m() - 0.5).abs() < 1e-9);
    let data = ronet_data::DataConfig {
        root: dir.path().to_owned(),
        train: ronet_data::SplitSelection::All,
        train_sequences: Vec::new(),
        validation: vec!["s".into()],
        test: ronet_data::SplitSelection::Test,
    };
    let validation = data
        .select(&set, ronet_data::SplitSelection::Validation)
        .unwrap();
    assert_eq!(validation.len(), 2);
    // With nothing to remove the set is unchanged.
    let frames = vec![vec![[5.0f32, 0.0, 0.0]]; 4];
    let other = tempfile::tempdir().unwrap();
    write_folder(other.path(), "t", &straight_poses(4, 0.25), &frames);
    let set = load_sequences(other.path())
        .unwrap()
        .split_at_empty_frames(&crop)
        .unwrap();
    assert_eq!(set.sequences[0].name, "t");
    assert!(set.cuts.is_empty());
}

/// `timestamps.txt` gives each frame its time; a drop-out of up to 2.5x the median spacing is
/// bridged (the frames keep their real times), a longer one splits the sequence and is reported.
#[test]
fn timestamps_give_frame_times_and_long_gaps_split() {
    let dir = tempfile::tempdir().unwrap();
    let frames = vec![vec![[5.0f32, 0.0, 0.0]]; 8];
    write_folder(dir.path(), "s", &straight_poses(8, 0.25), &frames);
    // Without the file: k / frame_rate_hz.
    let set = load_sequences(dir.path()).unwrap();
    assert_eq!(set.sequences[0].frames[3].time_s, 3.0 / 13.0);
    // 0.1 s spacing, a 0.2 s drop-out after frame 2 (bridged), a 0.3 s one after frame 5 (split).
    let times = [10.0, 10.1, 10.2, 10.4, 10.5, 10.6, 10.9, 11.0];
    let text: String = times.iter().map(|t| format!("{t}\n")).collect();
    std::fs::write(dir.path().join("timestamps.txt"), text).unwrap();
    let set = load_sequences(dir.path()).unwrap();
    let parts: Vec<Vec<f64>> = set
        .sequences
        .iter()
        .map(|s| s.frames.iter().map(|f| f.time_s).collect())
        .collect();
    assert_eq!(parts, [times[..6].to_vec(), times[6..].to_vec()]);
    assert_eq!(set.cuts.len(), 1);
    let SplitReason::TimeGap {
        gap_s, median_s, ..
    } = set.cuts[0].reason
    else {
        panic!("{:?}", set.cuts)
    };
    assert!((gap_s - 0.3).abs() < 1e-9 && (median_s - 0.1).abs() < 1e-9);
    let said = set.cuts[0].to_string();
    assert!(said.contains("000005") && said.contains("000006"), "{said}");
}

#[test]
fn malformed_timestamps_name_the_file_and_line() {
    for (text, expected) in [
        ("0.0\n0.1\nabc\n", "line 3"),
        ("0.0\n0.1\n0.1\n", "line 3"),
        ("0.0\n0.2\n0.1\n", "line 3"),
        ("0.0\ninf\n0.2\n", "line 2"),
        ("0.0\n0.1\n", "2 times for the 3 frames"),
        ("0.0\n0.1\n0.2\n0.05\n", "4 times for the 3 frames"),
    ] {
        let dir = folder_with_edit("poses.txt", |t| t.to_owned());
        std::fs::write(dir.path().join("timestamps.txt"), text).unwrap();
        let err = load_sequences(dir.path()).unwrap_err();
        assert!(
            matches!(err, DataError::MalformedTimestamps { .. }),
            "{err:?}"
        );
        let said = err.to_string();
        assert!(
            said.contains("timestamps.txt") && said.contains(expected),
            "{text:?}: {said}"
        );
    }
}

/// Two folders of one sequence name (a copy, or a link to the folder) are refused, naming both:
/// each was evaluated and the mean counted the sequence twice.
#[test]
fn a_sequence_name_twice_in_a_root_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let frames = vec![vec![[5.0f32, 0.0, 0.0]]; 3];
    write_folder(
        &dir.path().join("a"),
        "s",
        &straight_poses(3, 0.25),
        &frames,
    );
    std::os::unix::fs::symlink(dir.path().join("a"), dir.path().join("b")).unwrap();
    let err = load_sequences(dir.path()).unwrap_err().to_string();
    assert!(
        err.contains("b/sequence.toml") && err.contains("sequence `s` again") && err.contains("/a"),
        "{err}"
    );
}

/// A `frames/` that cannot be listed (here a link loop) is an error naming it; the sequence was
/// dropped as if every frame were missing ("0 sequences").
#[test]
fn unreadable_frames_folder_is_named() {
    let dir = folder_with_edit("poses.txt", |t| t.to_owned());
    let frames = dir.path().join("frames");
    std::fs::remove_dir_all(&frames).unwrap();
    std::os::unix::fs::symlink(&frames, &frames).unwrap();
    let err = load_sequences(dir.path()).unwrap_err().to_string();
    assert!(
        err.contains("frames") && err.contains("symbolic links"),
        "{err}"
    );
}

/// A three-frame radar-sequence folder whose `file` is rewritten by `edit`.
fn folder_with_edit(file: &str, edit: impl FnOnce(&str) -> String) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let frames = vec![vec![[5.0f32, 0.0, 0.0]]; 3];
    write_folder(dir.path(), "s", &straight_poses(3, 0.25), &frames);
    let path = dir.path().join(file);
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, edit(&text)).unwrap();
    dir
}

#[test]
fn poses_txt_line_without_12_numbers_names_line() {
    // Line 3 loses its last number.
    let dir = folder_with_edit("poses.txt", |t| {
        t.trim_end().rsplit_once(' ').unwrap().0.to_owned()
    });
    let err = load_sequences(dir.path()).unwrap_err();
    assert!(
        matches!(err, DataError::MalformedPoseLine { line: 3, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("poses.txt:3"), "{err}");
}

#[test]
fn pose_count_must_match_sequence_toml() {
    let dir = folder_with_edit("sequence.toml", |t| t.replace("frames = 3", "frames = 4"));
    let err = load_sequences(dir.path()).unwrap_err();
    assert!(err.to_string().contains("3 poses for 4 frames"), "{err}");
}

#[test]
fn unknown_field_in_sequence_toml_is_rejected() {
    let dir = folder_with_edit("sequence.toml", |t| {
        t.replace("\"z\"]", "\"z\", \"doppler\"]")
    });
    let err = load_sequences(dir.path()).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("sequence.toml") && msg.contains("doppler"),
        "{msg}"
    );
}

#[test]
fn unknown_layout_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let err = load_sequences(dir.path()).unwrap_err();
    assert!(matches!(err, DataError::UnknownLayout { .. }), "{err}");
    let err = load_sequences(&dir.path().join("nope")).unwrap_err();
    assert!(err.to_string().contains("no such file"), "{err}");
}

/// A relative data root that is not there says where it was looked for and how to fix it (a
/// config's `data.root` is taken from the working directory, not from the config's folder).
#[test]
fn a_missing_relative_root_says_where_it_looked() {
    let err = load_sequences(std::path::Path::new("no/such/root"))
        .unwrap_err()
        .to_string();
    let looked = std::env::current_dir().unwrap().join("no/such/root");
    assert!(
        err.contains(&format!("looked for {}", looked.display()))
            && err.contains("working directory")
            && err.contains("absolute path"),
        "{err}"
    );
}
