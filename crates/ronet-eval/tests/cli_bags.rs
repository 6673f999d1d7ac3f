//! `ronet-eval` on ROS bags (as the folder they came from; interrupted) and on mixed trajectory
//! formats (a TUM file against a KITTI one is refused; a folder pairs by its frame times).

use std::path::Path;
use std::process::Command;

use ronet_eval::Trajectory;

mod cli_common;
use cli_common::*;

/// `--data BAG` gives the table of the radar-sequence folder the bag was exported from (ROS 1 and
/// MCAP); without --gt-topic it runs the odometry and writes the trajectory, scoring nothing.
#[test]
fn a_bag_evaluates_like_the_folder_it_came_from() {
    use ronet_data::bag::write::{BagCompression, ExportOptions, export};
    use ronet_data::bag::{BagFormat, BagOptions, convert};
    use ronet_data::synth::{SynthOptions, generate};
    let tmp = tempfile::tempdir().unwrap();
    let tree = tmp.path().join("synth");
    let options = SynthOptions::vod_like(1, 80, 5);
    generate(&tree, &options, false).unwrap();
    let drive = &ronet_data::load_sequences(&tree).unwrap().sequences[0];
    let first = tmp.path().join("drive.mcap");
    export(drive, &first, &ExportOptions::default()).unwrap();
    let folder = tmp.path().join("drive");
    let gt = BagOptions {
        gt_topic: Some("/odom".into()),
        ..Default::default()
    };
    convert(&first, &gt, &folder).unwrap();
    let rows = |data: &Path, bag: bool| -> serde_json::Value {
        let mut args: Vec<std::ffi::OsString> = vec![
            "--data".into(),
            data.into(),
            "--method".into(),
            "icp-po2po,doppler".into(),
            "--json".into(),
        ];
        if bag {
            args.extend(["--gt-topic".into(), "/odom".into()]);
        } else {
            args.extend(["--split".into(), "all".into()]);
        }
        let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
        let mut doc = json(&eval(&args));
        let mut methods = doc["methods"].take();
        for m in methods.as_array_mut().into_iter().flatten() {
            m.as_object_mut().unwrap().remove("ms_per_frame"); // a timing, not a result
        }
        methods
    };
    let want = rows(&folder, false);
    assert!(
        want[0]["mean"]["t_rel"].as_f64().is_some(),
        "the drive is long enough for the table: {want}"
    );
    let folder_set = ronet_data::load_sequences(&folder).unwrap();
    for (format, ext) in [(BagFormat::Ros1, "bag"), (BagFormat::Mcap, "mcap")] {
        let bag = tmp.path().join(format!("drive.{ext}"));
        let export_options = ExportOptions {
            format,
            compression: BagCompression::Lz4,
            ..Default::default()
        };
        export(&folder_set.sequences[0], &bag, &export_options).unwrap();
        assert_close(&rows(&bag, true), &want, ext);
    }
    // As the TI mmWave ROS driver records (`intensity`, `velocity`, every header stamp the same):
    // timed by the record times with a note by default, refused naming --stamps receive with
    // --stamps header.
    let ti_dir = tmp.path().join("ti");
    std::fs::create_dir_all(&ti_dir).unwrap();
    let ti = ti_dir.join("drive.bag");
    let ti_options = ExportOptions {
        format: BagFormat::Ros1,
        scan_stamps: ronet_data::bag::write::ScanStamps::Constant(1_000_000_000),
        field_names: vec![
            ("v_r".into(), "velocity".into()),
            ("rcs".into(), "intensity".into()),
        ],
        ..Default::default()
    };
    export(&folder_set.sequences[0], &ti, &ti_options).unwrap();
    assert_close(&rows(&ti, true), &want, "TI-style bag");
    let args = |stamps: &str| -> Vec<std::ffi::OsString> {
        [ti.as_os_str(), "--gt-topic".as_ref(), "/odom".as_ref()]
            .into_iter()
            .map(Into::into)
            .chain([
                "--method".into(),
                "doppler".into(),
                "--stamps".into(),
                stamps.into(),
            ])
            .collect()
    };
    let run = |stamps: &str| {
        let mut all: Vec<std::ffi::OsString> = vec!["--data".into()];
        all.extend(args(stamps));
        let all: Vec<&std::ffi::OsStr> = all.iter().map(|a| a.as_os_str()).collect();
        eval(&all)
    };
    let auto = run("auto");
    let stderr = String::from_utf8_lossy(&auto.stderr);
    assert!(auto.status.success(), "{stderr}");
    assert!(
        stderr.contains("note: topic `/radar/points`: all 80 header stamps are the same"),
        "{stderr}"
    );
    let header = run("header");
    let stderr = String::from_utf8_lossy(&header.stderr);
    assert!(
        !header.status.success() && stderr.contains("--stamps receive"),
        "{stderr}"
    );
    // Without --gt-topic: the odometry, nothing scored, the trajectory as TUM at the scans' times.
    let traj = tmp.path().join("odometry");
    let out = eval(&[
        "--data".as_ref(),
        first.as_os_str(),
        "--method".as_ref(),
        "kiss".as_ref(),
        "--out".as_ref(),
        traj.as_os_str(),
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("no ground truth: odometry only") && text.contains("| kiss | 80 |"),
        "{text}"
    );
    let tum = std::fs::read_to_string(traj.join("kiss/drive.txt")).unwrap();
    let stamps: Vec<f64> = tum
        .lines()
        .map(|l| l.split_whitespace().next().unwrap().parse().unwrap())
        .collect();
    let want: Vec<f64> = drive.frames.iter().map(|f| f.time_s).collect();
    assert_eq!(stamps.len(), 80);
    assert!(
        stamps.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-6),
        "{stamps:?}"
    );
}

/// A TUM estimate against a KITTI ground-truth file is refused (paired by line it scored t_rel
/// 0.545 for 0.048, and a shift of the stamps by 1000 s went unnoticed); against a radar-sequence
/// folder it pairs by the folder's frame times, and a KITTI estimate by line.
#[test]
fn tum_against_kitti_is_refused_and_a_folder_pairs_by_its_frame_times() {
    let dir = tempfile::tempdir().unwrap();
    let poses = curve(400, 0.002);
    let gt_file = dir.path().join("gt.txt");
    write_traj(&gt_file, &poses);
    let folder = dir.path().join("seq");
    std::fs::create_dir_all(folder.join("frames")).unwrap();
    std::fs::write(
        folder.join("sequence.toml"),
        "name = \"seq\"\nfields = [\"x\", \"y\", \"z\"]\nframes = 400\nframe_rate_hz = 10.0\n",
    )
    .unwrap();
    write_traj(&folder.join("poses.txt"), &poses);
    let tum = |shift_s: f64, path: &Path| {
        let times = (0..poses.len())
            .map(|k| k as f64 / 10.0 + shift_s)
            .collect();
        let traj = Trajectory {
            poses: poses.clone(),
            timestamps: Some(times),
        };
        std::fs::write(path, traj.to_tum(10.0)).unwrap();
    };
    let (est_tum, est_shifted) = (dir.path().join("est.tum"), dir.path().join("late.tum"));
    tum(0.0, &est_tum);
    tum(1000.0, &est_shifted);
    let args = |est: &Path, gt: &Path| -> Vec<std::ffi::OsString> {
        vec![
            "--est".into(),
            est.into(),
            "--gt".into(),
            gt.into(),
            "--rotation-form".into(),
            "rigid".into(),
            "--json".into(),
        ]
    };
    let run = |est: &Path, gt: &Path| {
        let a = args(est, gt);
        eval(&a.iter().map(|s| s.as_os_str()).collect::<Vec<_>>())
    };
    for (est, gt, timed) in [
        (&est_tum, &gt_file, "the estimate has"),
        (&gt_file, &est_tum, "the ground truth has"),
    ] {
        let a = args(est, gt);
        fails_with(
            &a.iter().map(|s| s.as_os_str()).collect::<Vec<_>>(),
            &format!("{timed} timestamps (TUM)"),
        );
    }
    for est in [&est_tum, &gt_file] {
        let v = json(&run(est, &folder));
        assert!(v["mean"]["t_rel"].as_f64().unwrap() < 1e-9, "{v}");
    }
    let a = args(&est_shifted, &folder);
    fails_with(
        &a.iter().map(|s| s.as_os_str()).collect::<Vec<_>>(),
        "no estimate pose lies within",
    );
    // --split selects sequences of --data or --ckpt: with --est / --gt it was silently ignored.
    let mut a = args(&gt_file, &folder);
    a.extend(["--split".into(), "train".into()]);
    fails_with(
        &a.iter().map(|s| s.as_os_str()).collect::<Vec<_>>(),
        "--split train: selects sequences of --data or --ckpt",
    );
    // A batch of no pairs was accepted.
    let out = eval(&[
        "--ckpt".as_ref(),
        gt_file.as_os_str(),
        "--batch".as_ref(),
        "0".as_ref(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("--batch") && err.contains("at least 1"),
        "{err}"
    );
}

/// SIGTERM while `ronet-eval --data BAG` runs removes the bag's converted copy from the temp
/// folder and exits with 128 + 15 (the copy, 92 MB for a real bag, was left behind).
#[test]
fn an_interrupted_bag_evaluation_leaves_no_copy_behind() {
    use ronet_data::bag::write::{ExportOptions, export};
    use ronet_data::synth::{SynthOptions, generate};
    let tmp = tempfile::tempdir().unwrap();
    let tree = tmp.path().join("synth");
    generate(&tree, &SynthOptions::vod_like(1, 80, 5), false).unwrap();
    let drive = &ronet_data::load_sequences(&tree).unwrap().sequences[0];
    let bag = tmp.path().join("long.mcap");
    let options = ExportOptions {
        repeat: 40,
        ..Default::default()
    };
    export(drive, &bag, &options).unwrap();
    let temp = tmp.path().join("temp");
    std::fs::create_dir(&temp).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_ronet-eval"))
        .args(["--data".as_ref(), bag.as_os_str()])
        .args(["--gt-topic", "/odom", "--method", "kiss"])
        .env("TMPDIR", &temp)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while std::fs::read_dir(&temp).unwrap().next().is_none() {
        assert!(started.elapsed().as_secs() < 60, "no copy appeared");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    std::thread::sleep(std::time::Duration::from_millis(200));
    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let status = child.wait().unwrap();
    assert_eq!(
        status.code(),
        Some(143),
        "{status:?}: ended before the signal?"
    );
    let left: Vec<_> = std::fs::read_dir(&temp).unwrap().collect();
    assert!(left.is_empty(), "{left:?}");
}
