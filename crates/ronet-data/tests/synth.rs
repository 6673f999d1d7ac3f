//! The synthetic VoD generator: reproducible, readable by the VoD reader, physically consistent, and
//! inside the realism targets of docs/architecture.md §2.6.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{DMatrix, DVector, Vector3};
use ronet_data::geometry::{inverse, translation};
use ronet_data::synth::{FRAME_RATE_HZ, ProfileName, SynthOptions, generate, is_current};
use ronet_data::{Field, Sequence, Split, load_sequences};

fn options(profile: ProfileName, sequences: usize, frames: usize, seed: u64) -> SynthOptions {
    SynthOptions {
        profile,
        ..SynthOptions::vod_like(sequences, frames, seed)
    }
}

fn tree_bytes(root: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_owned()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                out.insert(
                    path.strip_prefix(root).unwrap().display().to_string(),
                    std::fs::read(&path).unwrap(),
                );
            }
        }
    }
    out
}

#[test]
fn same_seed_gives_byte_identical_trees() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    generate(&a, &options(ProfileName::VodLike, 2, 40, 5), false).unwrap();
    generate(&b, &options(ProfileName::VodLike, 2, 40, 5), false).unwrap();
    generate(&c, &options(ProfileName::VodLike, 2, 40, 6), false).unwrap();
    let (ta, tb, tc) = (tree_bytes(&a), tree_bytes(&b), tree_bytes(&c));
    assert_eq!(
        ta.len(),
        2 * 40 * 3 + 3,
        "velodyne + calib + pose per frame, clips.toml, synth.toml, the .ronet-output marker"
    );
    assert!(ta == tb, "same seed must give identical bytes");
    assert_ne!(
        ta.get("radar/training/velodyne/00000.bin"),
        tc.get("radar/training/velodyne/00000.bin")
    );
}

#[test]
fn extra_training_drives_leave_the_first_drives_and_their_split_as_they_were() {
    let dir = tempfile::tempdir().unwrap();
    let (plain, extended) = (dir.path().join("plain"), dir.path().join("extended"));
    generate(&plain, &options(ProfileName::VodLike, 5, 20, 2), false).unwrap();
    let more = SynthOptions {
        extra_train: 2,
        ..options(ProfileName::VodLike, 5, 20, 2)
    };
    generate(&extended, &more, false).unwrap();
    let (a, b) = (tree_bytes(&plain), tree_bytes(&extended));
    assert_eq!(
        b.len(),
        a.len() + 2 * 20 * 3,
        "two more drives of twenty frames"
    );
    for (name, bytes) in a.iter().filter(|(n, _)| n.starts_with("radar/")) {
        assert!(b.get(name) == Some(bytes), "{name} differs");
    }
    let splits = |root: &Path| -> Vec<(String, Split)> {
        load_sequences(root)
            .unwrap()
            .sequences
            .iter()
            .map(|s| (s.name.clone(), s.split))
            .collect()
    };
    let (sa, sb) = (splits(&plain), splits(&extended));
    assert_eq!(sb[..5], sa[..]);
    assert_eq!(sa[4], ("synth_04".to_string(), Split::Test));
    assert_eq!(
        sb[5..],
        [
            ("synth_05".to_string(), Split::Train),
            ("synth_06".to_string(), Split::Train)
        ]
    );
    let meta = std::fs::read_to_string(extended.join("synth.toml")).unwrap();
    assert!(meta.contains("extra_train = 2"), "{meta}");
}

#[test]
fn a_tree_is_current_only_for_the_options_and_simulator_that_wrote_it() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("t");
    let written = options(ProfileName::VodLike, 1, 3, 0);
    assert!(!is_current(&root, &written), "no tree yet");
    generate(&root, &written, false).unwrap();
    assert!(is_current(&root, &written));
    assert!(!is_current(&root, &options(ProfileName::VodLike, 1, 3, 1)));
    assert!(!is_current(&root, &options(ProfileName::Easy, 1, 3, 0)));
    // A tree from before the simulator version was recorded (or from another version).
    let meta = root.join("synth.toml");
    let text = std::fs::read_to_string(&meta).unwrap();
    let older: String = text
        .lines()
        .filter(|l| !l.starts_with("simulator ="))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_ne!(older, text, "synth.toml records the simulator version");
    std::fs::write(&meta, older).unwrap();
    assert!(!is_current(&root, &written));
}

#[test]
fn synthetic_tree_reads_back_as_vod_with_its_clips() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("synth");
    generate(&out, &options(ProfileName::Easy, 5, 30, 1), false).unwrap();
    let set = load_sequences(&out).unwrap();
    assert!(set.cuts.is_empty(), "{:?}", set.cuts);
    let got: Vec<(&str, Split, usize)> = set
        .sequences
        .iter()
        .map(|s| (s.name.as_str(), s.split, s.len()))
        .collect();
    assert_eq!(got[0], ("synth_00", Split::Train, 30));
    assert_eq!(got[4], ("synth_04", Split::Test, 30));
    assert_eq!(set.by_split(Split::Test).count(), 1);
    let cloud = set.sequences[2].read_frame(7).unwrap();
    assert_eq!(cloud.fields(), Field::VOD);
    assert!(cloud.len() > 50);
    let poses = std::fs::read_to_string(out.join("radar/training/pose/00000.json")).unwrap();
    assert_eq!(
        poses.lines().count(),
        3,
        "odom, map and UTM objects, one per line"
    );
}

/// The radar velocity of frame k solved from its points: `v_r − v_r_compensated = −r̂ · v_radar`.
fn doppler_velocity(seq: &Sequence, k: usize) -> Vector3<f64> {
    let column = |field| seq.fields.iter().position(|&f| f == field).unwrap();
    let (vr, vc) = (column(Field::Vr), column(Field::VrCompensated));
    let cloud = seq.read_frame(k).unwrap();
    let n = cloud.len();
    let mut a = DMatrix::zeros(n, 3);
    let mut b = DVector::zeros(n);
    for i in 0..n {
        let p = Vector3::from(cloud.xyz(i).map(f64::from));
        a.set_row(i, &(-p / p.norm()).transpose());
        b[i] = (cloud.point(i)[vr] - cloud.point(i)[vc]) as f64;
    }
    let x = a.svd(true, true).solve(&b, 1e-9).unwrap();
    Vector3::new(x[0], x[1], x[2])
}

#[test]
fn doppler_agrees_with_the_ground_truth_motion() {
    // v_r − v_r_compensated = −r̂ · v_radar for every point: solving for v_radar must give the motion
    // of the ground-truth poses (finite difference over one frame).
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("s");
    generate(&out, &options(ProfileName::VodLike, 1, 60, 3), false).unwrap();
    let seq = &load_sequences(&out).unwrap().sequences[0];
    let mut checked = 0;
    for k in 10..50 {
        let v = doppler_velocity(seq, k);
        let step = inverse(&seq.poses[k]) * seq.poses[k + 1];
        let v_gt = translation(&step) * FRAME_RATE_HZ;
        assert!(
            (v - v_gt).norm() < 0.2,
            "frame {k}: doppler {v:?} vs poses {v_gt:?}"
        );
        checked += 1;
    }
    assert_eq!(checked, 40);
}

/// The sideways step of the radar in turns (|yaw| > 0.5° per frame), as the distance ahead of the
/// turning centre it implies: `(t_y − t_x·tan(yaw/2)) / sin(yaw)` (the real clips give 3.25 m), with
/// the frames it used.
fn lever_arms(root: &Path) -> Vec<(f64, usize, usize)> {
    let mut out = Vec::new();
    for (s, seq) in load_sequences(root).unwrap().sequences.iter().enumerate() {
        for k in 0..seq.len() - 1 {
            let step = inverse(&seq.poses[k]) * seq.poses[k + 1];
            let yaw = step[(1, 0)].atan2(step[(0, 0)]);
            let (tx, ty) = (step[(0, 3)], step[(1, 3)]);
            if yaw.abs().to_degrees() > 0.5 && tx > 0.1 {
                out.push(((ty - tx * (yaw / 2.0).tan()) / yaw.sin(), s, k));
            }
        }
    }
    out
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn the_radar_sits_ahead_of_the_turning_centre_and_its_doppler_slides_sideways() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("s");
    generate(&out, &options(ProfileName::VodLike, 3, 200, 5), false).unwrap();
    let arms = lever_arms(&out);
    assert!(arms.len() > 30, "only {} turning frames", arms.len());
    let arm = median(arms.iter().map(|a| a.0).collect());
    assert!((arm - 3.25).abs() < 0.1, "lever arm {arm} m");

    // In the turns the Doppler velocity has the sideways component of the poses.
    let set = load_sequences(&out).unwrap();
    let (mut sideways, mut agree) = (Vec::new(), 0);
    for &(_, s, k) in &arms {
        let seq = &set.sequences[s];
        let v = doppler_velocity(seq, k);
        let v_gt = translation(&(inverse(&seq.poses[k]) * seq.poses[k + 1])) * FRAME_RATE_HZ;
        agree += usize::from((v.y - v_gt.y).abs() < 0.2);
        sideways.push(v_gt.y.abs() / v_gt.x);
    }
    // Doppler is instantaneous, a pose step is over one frame: they differ where a turn begins or ends.
    assert!(
        agree * 10 >= arms.len() * 9,
        "sideways Doppler velocity agrees with the poses in {agree} of {} turning frames",
        arms.len()
    );
    // A point on the rear axle would slide by half the yaw of a frame (tan ≈ 0.004–0.02); the real
    // clips' radar slides 18–24° sideways in their turns.
    let slide = median(sideways);
    assert!(slide > 0.1, "median sideways/forward {slide}");

    // Without the lever arm the radar turns about itself.
    let mut profile = options(ProfileName::VodLike, 1, 1, 0).profile();
    profile.radar_lever_arm_m = 0.0;
    let out = dir.path().join("at-the-axle");
    let options = SynthOptions {
        custom: Some(profile),
        ..options(ProfileName::VodLike, 3, 200, 5)
    };
    generate(&out, &options, false).unwrap();
    let arm = median(lever_arms(&out).iter().map(|a| a.0).collect());
    assert!(arm.abs() < 0.1, "lever arm {arm} m without one");
}

#[test]
fn vod_like_statistics_are_inside_the_targets() {
    let dir = tempfile::tempdir().unwrap();
    let report = generate(
        &dir.path().join("s"),
        &options(ProfileName::VodLike, 5, 300, 0),
        false,
    )
    .unwrap();
    assert!(
        report.stats.within_targets(),
        "outside: {:?}\n{}",
        report.stats.failures(),
        report.stats.to_table()
    );
}

#[test]
fn every_profile_generates_usable_frames() {
    for profile in [ProfileName::Easy, ProfileName::Hard] {
        let dir = tempfile::tempdir().unwrap();
        let report = generate(&dir.path().join("s"), &options(profile, 2, 60, 2), false).unwrap();
        assert!(
            report.stats.points_per_frame.p50 > 50.0,
            "{profile:?}: {}",
            report.stats.to_table()
        );
        assert!(
            report.stats.step_m.max < 1.5,
            "{profile:?}: implausible ego step"
        );
    }
}

#[test]
fn refuses_to_overwrite_without_force_and_force_replaces_only_a_synth_tree() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("s");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("keep.txt"), "mine").unwrap();
    let err = generate(&out, &options(ProfileName::Easy, 1, 5, 0), false).unwrap_err();
    assert!(err.to_string().contains("--force"), "{err}");
    assert_eq!(
        std::fs::read_to_string(out.join("keep.txt")).unwrap(),
        "mine"
    );
    // --force replaces a synth tree, never a folder of the user's (nor a file).
    let err = generate(&out, &options(ProfileName::Easy, 1, 5, 0), true).unwrap_err();
    assert!(err.to_string().contains("did not write"), "{err}");
    assert_eq!(
        std::fs::read_to_string(out.join("keep.txt")).unwrap(),
        "mine"
    );
    let file = dir.path().join("notes.txt");
    std::fs::write(&file, "mine").unwrap();
    let err = generate(&file, &options(ProfileName::Easy, 1, 5, 0), true).unwrap_err();
    assert!(err.to_string().contains("not a folder"), "{err}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "mine");
    std::fs::remove_file(&file).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
    generate(&out, &options(ProfileName::Easy, 1, 5, 0), false).unwrap();
    generate(&out, &options(ProfileName::Easy, 1, 5, 1), true).unwrap();
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["s"], "no .partial folder left behind");
    let err = generate(
        &dir.path().join("t"),
        &options(ProfileName::Easy, 0, 5, 0),
        false,
    )
    .unwrap_err();
    assert!(err.to_string().contains("at least 1 sequence"), "{err}");
}

/// The 2-D automotive profile's statistics are inside the bands of the real 2-D
/// radars (tests/real_data.rs checks the real sequences themselves against the same bands), and
/// every point lies on the sensor's plane.
#[test]
fn auto_2d_statistics_are_inside_the_real_2d_targets() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("s");
    let report = generate(&root, &options(ProfileName::Auto2d, 5, 300, 0), false).unwrap();
    assert_eq!(
        report.stats.target,
        ronet_data::stats::RealTarget::Automotive2d
    );
    assert!(
        report.stats.within_targets(),
        "outside: {:?}\n{}",
        report.stats.failures(),
        report.stats.to_table()
    );
    let set = load_sequences(&root).unwrap();
    let cloud = set.sequences[0].read_frame(10).unwrap();
    assert!(cloud.len() > 50);
    assert!((0..cloud.len()).all(|i| cloud.xyz(i)[2] == 0.0));
}
