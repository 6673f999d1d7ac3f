//! `ronet-eval --est/--gt` end to end: JSON, the --out folder, and errors as one line with exit 1.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use nalgebra::Vector3;
use ronet_data::geometry::{Pose, pose_from_ypr};
use ronet_eval::Trajectory;

fn shared(name: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(name);
    if p.is_dir() {
        Some(p)
    } else {
        eprintln!(
            "skipping: {} not found (real data lives in ../shared/data)",
            p.display()
        );
        None
    }
}

fn eval(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ronet-eval"))
        .args(args)
        .output()
        .unwrap()
}

fn json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Empty `gt/` and `est/` folders in `dir`.
fn gt_and_est_dirs(dir: &Path) -> (PathBuf, PathBuf) {
    let (gt, est) = (dir.join("gt"), dir.join("est"));
    std::fs::create_dir_all(&gt).unwrap();
    std::fs::create_dir_all(&est).unwrap();
    (gt, est)
}

fn write_traj(path: &Path, poses: &[Pose]) {
    std::fs::write(path, Trajectory::from_poses(poses.to_vec()).to_kitti()).unwrap();
}

fn curve(n: usize, yaw_per_frame: f64) -> Vec<Pose> {
    let mut poses = vec![Pose::identity()];
    let step = pose_from_ypr(Vector3::new(0.4, 0.0, 0.0), yaw_per_frame, 0.0, 0.0);
    for _ in 1..n {
        let last = *poses.last().unwrap();
        poses.push(last * step);
    }
    poses
}

/// The line for the registration methods: on every forward-looking real sequence (the three
/// nuScenes front radars and RadarScenes radar2 / radar3) no t_rel above 0.5 m/m. Before the
/// in-plane normals point-to-plane was at 1.00 on all five (no motion, silently); before its submap
/// NDT was at 1.30 on nuScenes 0061 and 0.63 on radar2. GICP on the two RadarScenes radars stays
/// below 0.35: with its plane covariances scaled by the neighbourhood's size a step that started
/// short stayed short (radar2 0.511, radar3 0.438 m/m); at unit size, as in the original GICP,
/// 0.218 / 0.277 (docs/doppler-real.md).
#[test]
fn registration_on_the_real_forward_radars_stays_below_half_the_distance() {
    let Some(root) = shared("doppler-real") else {
        return;
    };
    let v = json(&eval(&[
        "--method".as_ref(),
        "icp-po2pl,gicp,ndt".as_ref(),
        "--data".as_ref(),
        root.as_os_str(),
        "--split".as_ref(),
        "all".as_ref(),
        "--seqs".as_ref(),
        "nus_0061_front,nus_0103_front,nus_0655_front,rs105_radar2,rs105_radar3".as_ref(),
        "--json".as_ref(),
    ]));
    let methods = v["methods"].as_array().unwrap();
    assert_eq!(methods.len(), 3, "{v}");
    for m in methods {
        let sequences = m["sequences"].as_array().unwrap();
        assert_eq!(sequences.len(), 5, "{v}");
        for s in sequences {
            let t = s["t_rel"].as_f64().unwrap();
            assert!(t < 0.5, "{} on {}: t_rel {t}", m["method"], s["name"]);
            let radarscenes = s["name"].as_str().unwrap().starts_with("rs105_");
            if m["method"] == "gicp" && radarscenes {
                assert!(t < 0.35, "{}: gicp t_rel {t}", s["name"]);
            }
        }
    }
}

/// The ground truth scored against itself: exactly 0 with the rigid form; with the tool's form
/// (the default) the rounding of a general inverse and of `acos` near 1, as the tool gives.
#[test]
fn real_ground_truth_against_itself_is_zero() {
    let Some(root) = shared("vod-real-xyz") else {
        return;
    };
    for form in ["tool", "rigid"] {
        let v = json(&eval(&[
            "--est".as_ref(),
            root.as_os_str(),
            "--gt".as_ref(),
            root.as_os_str(),
            "--rotation-form".as_ref(),
            form.as_ref(),
            "--json".as_ref(),
        ]));
        assert_eq!(v["preset"], "vod");
        let names: Vec<&str> = v["sequences"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["name"].as_str().unwrap())
            .collect();
        assert_eq!(
            names,
            ["delft_12", "delft_19", "delft_23", "delft_24", "delft_26"]
        );
        let mut rows = v["sequences"].as_array().unwrap().clone();
        rows.push(v["mean"].clone());
        for s in &rows {
            let (t, r) = (s["t_rel"].as_f64().unwrap(), s["r_rel"].as_f64().unwrap());
            if form == "rigid" {
                assert_eq!((t, r), (0.0, 0.0), "{s}");
            } else {
                assert!(t < 1e-12 && r < 1e-6, "{s}");
            }
        }
    }
}

#[test]
fn out_folder_holds_reports_protocol_trajectories_and_plots() {
    let dir = tempfile::tempdir().unwrap();
    let (gt_dir, est_dir) = gt_and_est_dirs(dir.path());
    let out = dir.path().join("out");
    for (name, yaw) in [("seq_2", 0.002), ("seq_10", -0.003)] {
        write_traj(&gt_dir.join(format!("{name}.txt")), &curve(400, yaw));
        write_traj(&est_dir.join(format!("{name}.txt")), &curve(400, yaw * 1.2));
    }
    let out_s = eval(&[
        "--est".as_ref(),
        est_dir.as_os_str(),
        "--gt".as_ref(),
        gt_dir.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--json".as_ref(),
    ]);
    let stdout = json(&out_s);
    let names: Vec<&str> = stdout["sequences"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["seq_2", "seq_10"], "natural order");
    assert!(stdout["mean"]["r_rel"].as_f64().unwrap() > 0.0);
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(file, stdout);
    for f in [
        "results.md",
        "results.csv",
        "protocol.toml",
        "trajectories/kitti/est/seq_2.txt",
        "trajectories/tum/est/seq_10.tum",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    for stem in ["trajectory_seq_2", "trajectory_seq_10", "error_vs_length"] {
        let png = std::fs::read(out.join(format!("plots/{stem}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{stem}.png is a PNG");
        let svg = std::fs::read_to_string(out.join(format!("plots/{stem}.svg"))).unwrap();
        assert!(
            svg.contains("<svg") && svg.contains("ground truth") || stem == "error_vs_length",
            "{stem}.svg"
        );
    }
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert_eq!(
        csv.lines().count(),
        1 + 2 + 1,
        "header, two sequences, mean"
    );
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(
        md.contains("| est |") && md.contains("seq_10 t_rel"),
        "{md}"
    );
    // The written protocol reproduces the run; the written trajectory reproduces the input.
    let again = json(&eval(&[
        "--est".as_ref(),
        out.join("trajectories/kitti/est").as_os_str(),
        "--gt".as_ref(),
        gt_dir.as_os_str(),
        "--protocol".as_ref(),
        out.join("protocol.toml").as_os_str(),
        "--json".as_ref(),
    ]));
    assert_eq!(again["mean"], stdout["mean"]);
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .filter(|n| n.to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn kitti_preset_is_selectable() {
    let dir = tempfile::tempdir().unwrap();
    let gt = dir.path().join("gt.txt");
    write_traj(&gt, &curve(3000, 0.001));
    let v = json(&eval(&[
        "--est".as_ref(),
        gt.as_os_str(),
        "--gt".as_ref(),
        gt.as_os_str(),
        "--preset".as_ref(),
        "kitti".as_ref(),
        "--json".as_ref(),
    ]));
    assert_eq!(v["preset"], "kitti");
    assert_eq!(v["protocol"]["averaging"], "pooled");
    assert_eq!(v["per_length"][7]["length_m"], 800.0);
}

fn fails_with(args: &[&std::ffi::OsStr], needle: &str) {
    let out = eval(args);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(err.contains(needle), "{err}");
}

#[test]
fn errors_are_one_line_and_name_the_input() {
    let dir = tempfile::tempdir().unwrap();
    let (gt_dir, est_dir) = gt_and_est_dirs(dir.path());
    write_traj(&gt_dir.join("a.txt"), &curve(50, 0.0));
    write_traj(&gt_dir.join("b.txt"), &curve(50, 0.0));
    write_traj(&est_dir.join("a.txt"), &curve(50, 0.0));
    fails_with(
        &[
            "--est".as_ref(),
            est_dir.as_os_str(),
            "--gt".as_ref(),
            gt_dir.as_os_str(),
        ],
        "sequence `b` is in the ground truth but not in the estimates",
    );
    write_traj(&est_dir.join("b.txt"), &curve(60, 0.0));
    fails_with(
        &[
            "--est".as_ref(),
            est_dir.as_os_str(),
            "--gt".as_ref(),
            gt_dir.as_os_str(),
        ],
        "--allow-longer",
    );
    let ok = eval(&[
        "--est".as_ref(),
        est_dir.as_os_str(),
        "--gt".as_ref(),
        gt_dir.as_os_str(),
        "--allow-longer".as_ref(),
    ]);
    assert!(ok.status.success());
    std::fs::write(
        est_dir.join("b.txt"),
        "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n",
    )
    .unwrap();
    fails_with(
        &[
            "--est".as_ref(),
            est_dir.as_os_str(),
            "--gt".as_ref(),
            gt_dir.as_os_str(),
        ],
        "b.txt:2",
    );
    fails_with(&["--gt".as_ref(), gt_dir.as_os_str()], "--gt needs --est");
    std::fs::write(
        est_dir.join("b.txt"),
        Trajectory::from_poses(curve(50, 0.0)).to_kitti(),
    )
    .unwrap();
    std::fs::write(
        est_dir.join("b.tum"),
        Trajectory::from_poses(curve(50, 0.0)).to_tum(10.0),
    )
    .unwrap();
    fails_with(
        &[
            "--est".as_ref(),
            est_dir.as_os_str(),
            "--gt".as_ref(),
            gt_dir.as_os_str(),
        ],
        "sequence `b` has two trajectories",
    );
}

/// `--out` replaces only an earlier ronet-eval output folder — never a file, a
/// folder of the user's, or an input of the same command — and refuses before evaluating.
#[test]
fn out_never_replaces_a_file_a_user_folder_or_an_input() {
    let dir = tempfile::tempdir().unwrap();
    let (gt_dir, est_dir) = gt_and_est_dirs(dir.path());
    write_traj(&gt_dir.join("seq.txt"), &curve(300, 0.002));
    write_traj(&est_dir.join("seq.txt"), &curve(300, 0.0025));
    let run = |out: &Path| {
        eval(&[
            "--est".as_ref(),
            est_dir.as_os_str(),
            "--gt".as_ref(),
            gt_dir.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ])
    };
    let file = dir.path().join("notes.txt");
    std::fs::write(&file, "mine").unwrap();
    let user = dir.path().join("mine");
    std::fs::create_dir_all(&user).unwrap();
    std::fs::write(user.join("thesis.tex"), "mine").unwrap();
    for (out, needle) in [
        (file.as_path(), "not a folder"),
        (user.as_path(), "did not write"),
        (est_dir.as_path(), "did not write"),
        (dir.path(), "did not write"),
    ] {
        let o = run(out);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{}: {err}", out.display());
        assert!(err.contains(needle), "{}: {err}", out.display());
    }
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "mine");
    assert_eq!(
        std::fs::read_to_string(user.join("thesis.tex")).unwrap(),
        "mine"
    );
    assert!(est_dir.join("seq.txt").is_file() && gt_dir.join("seq.txt").is_file());
    assert!(!dir.path().join(".notes.txt.old").exists());

    // An earlier results folder is replaced; one holding an input is not, even though it is ours.
    let out = dir.path().join("eval");
    assert!(run(&out).status.success());
    assert!(run(&out).status.success(), "replacing its own output");
    let inside = out.join("trajectories/kitti/est");
    let o = eval(&[
        "--est".as_ref(),
        inside.as_os_str(),
        "--gt".as_ref(),
        gt_dir.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("input"), "{err}");
    assert!(inside.join("seq.txt").is_file());
}

/// A checkpoint that does not exist is named as such, and `.mpk` (Burn's older
/// format) gets the way to a `.bpk`.
#[test]
fn a_missing_checkpoint_is_named_and_mpk_explained() {
    let dir = tempfile::tempdir().unwrap();
    let mpk = dir.path().join("model.mpk");
    fails_with(
        &["--ckpt".as_ref(), mpk.as_os_str()],
        "model.mpk: no such checkpoint file: ronet checkpoints are Burn 0.22 burnpack files",
    );
    let bpk = dir.path().join("model.bpk");
    fails_with(
        &["--ckpt".as_ref(), bpk.as_os_str()],
        "model.bpk: no such checkpoint file",
    );
}

/// An I/O error's cause is printed once, and `--method` lists every name it takes.
#[test]
fn an_io_cause_is_printed_once_and_unknown_methods_list_all_names() {
    let dir = tempfile::tempdir().unwrap();
    let out = eval(&[
        "--est".as_ref(),
        dir.path().as_os_str(),
        "--gt".as_ref(),
        dir.path().as_os_str(),
        "--protocol".as_ref(),
        dir.path().as_os_str(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert_eq!(err.matches("os error").count(), 1, "{err}");
    fails_with(
        &[
            "--method".as_ref(),
            "nosuch".as_ref(),
            "--data".as_ref(),
            dir.path().as_os_str(),
        ],
        "zero-motion, constant-velocity, all",
    );
}

/// Conflicting modes say what conflicts, not "nothing to evaluate".
#[test]
fn conflicting_modes_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().as_os_str();
    fails_with(
        &[
            "--est".as_ref(),
            p,
            "--gt".as_ref(),
            p,
            "--ckpt".as_ref(),
            p,
        ],
        "do not combine with --ckpt, --method or --data",
    );
    fails_with(&["--est".as_ref(), p], "--est needs --gt");
    fails_with(
        &["--method".as_ref(), "kiss".as_ref()],
        "--method needs --data",
    );
    fails_with(&["--data".as_ref(), p], "--data needs --method");
}

/// A radar-sequence folder `dir` of `n` xyz frames driving 0.4 m per frame past a few points,
/// frame `k` replaced by `odd` where given.
fn folder(dir: &Path, n: usize, odd: Option<(usize, Vec<[f32; 3]>)>) {
    std::fs::create_dir_all(dir.join("frames")).unwrap();
    let toml = format!(
        "name = \"s\"\nfields = [\"x\", \"y\", \"z\"]\nframes = {n}\nframe_rate_hz = 13.0\nsource = \"test\"\n"
    );
    std::fs::write(dir.join("sequence.toml"), toml).unwrap();
    let poses = curve(n, 0.0);
    std::fs::write(
        dir.join("poses.txt"),
        ronet_data::kitti_poses::format_kitti_poses(&poses),
    )
    .unwrap();
    let landmarks: Vec<[f32; 3]> = (0..40)
        .map(|i| {
            let a = i as f32 * 0.7;
            [
                8.0 + 3.0 * a.cos() + i as f32 * 0.5,
                6.0 * a.sin(),
                0.1 * (i % 5) as f32,
            ]
        })
        .collect();
    for (k, pose) in poses.iter().enumerate() {
        let points: Vec<[f32; 3]> = match &odd {
            Some((j, points)) if *j == k => points.clone(),
            _ => {
                let radar_from_world = ronet_data::geometry::inverse(pose);
                landmarks
                    .iter()
                    .map(|p| {
                        let q = radar_from_world
                            * nalgebra::Vector4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
                        [q.x as f32, q.y as f32, q.z as f32]
                    })
                    .collect()
            }
        };
        let bytes: Vec<u8> = points
            .iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        std::fs::write(dir.join(format!("frames/{k:06}.bin")), bytes).unwrap();
    }
}

/// `ronet-eval --method icp-po2po --data DIR --split all --json`.
fn icp_on_folder(dir: &Path) -> Output {
    eval(&[
        "--method".as_ref(),
        "icp-po2po".as_ref(),
        "--data".as_ref(),
        dir.as_os_str(),
        "--split".as_ref(),
        "all".as_ref(),
        "--json".as_ref(),
    ])
}

/// A huge finite coordinate is refused where it is read, naming the file and the
/// point (it made kNN panic at 1e20 and the poses NaN at 1e19).
#[test]
fn a_huge_coordinate_is_refused_naming_the_frame() {
    let dir = tempfile::tempdir().unwrap();
    let mut points = vec![[5.0f32, 0.0, 0.0]; 10];
    points[3] = [1e20, 0.0, 0.0];
    folder(dir.path(), 8, Some((5, points)));
    let o = icp_on_folder(dir.path());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("000005.bin") && err.contains("point 3") && !err.contains("panicked"),
        "{err}"
    );
}

/// A frame that the crop empties splits the sequence with a note; the evaluation
/// goes on over both parts.
#[test]
fn a_frame_the_crop_empties_splits_the_evaluation_with_a_note() {
    let dir = tempfile::tempdir().unwrap();
    folder(dir.path(), 12, Some((6, vec![[5.0, 0.0, 8.0]])));
    let o = icp_on_folder(dir.path());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("note: s: frame 000006 has no point left after the crop"),
        "{err}"
    );
    let report = json(&o).to_string();
    assert!(report.contains("s.1") && report.contains("s.2"), "{report}");
}

/// A TUM estimate with every other pose (correct times) scores as well as the
/// full one (paired by line it scored t_rel 0.545 instead of 0.048), and says what was paired.
#[test]
fn a_tum_estimate_with_every_other_pose_pairs_by_time() {
    let dir = tempfile::tempdir().unwrap();
    let (gt_dir, est_dir) = gt_and_est_dirs(dir.path());
    let gt = curve(400, 0.002);
    let est = curve(400, 0.0022);
    let tum = |poses: Vec<Pose>, keep: &dyn Fn(usize) -> bool| {
        let text = Trajectory::from_poses(poses).to_tum(10.0);
        text.lines()
            .enumerate()
            .filter(|(k, _)| keep(*k))
            .map(|(_, l)| format!("{l}\n"))
            .collect::<String>()
    };
    std::fs::write(gt_dir.join("s.tum"), tum(gt, &|_| true)).unwrap();
    let full = est_dir.join("full.tum");
    std::fs::write(&full, tum(est.clone(), &|_| true)).unwrap();
    let half = est_dir.join("half.tum");
    std::fs::write(&half, tum(est, &|k| k % 2 == 0)).unwrap();
    let gt_file = gt_dir.join("s.tum");
    let score = |est: &Path| {
        let report = json(&eval(&[
            "--est".as_ref(),
            est.as_os_str(),
            "--gt".as_ref(),
            gt_file.as_os_str(),
            "--json".as_ref(),
        ]));
        let t_rel = report["mean"]["t_rel"].as_f64().unwrap();
        (t_rel, report.to_string())
    };
    let (t_full, _) = score(&full);
    let (t_half, text) = score(&half);
    assert!(
        (t_half - t_full).abs() < 0.1 * t_full,
        "every other pose {t_half}, all poses {t_full}"
    );
    assert!(text.contains("200 of 400 ground-truth"), "{text}");
}

/// A run's config.toml holds `data.root` as the run was given it (relative to
/// where ronet-train ran); `--ckpt` finds it from any working directory through the run folder's
/// parents.
#[test]
fn ckpt_finds_a_relative_data_root_from_another_working_directory() {
    let dir = tempfile::tempdir().unwrap();
    let synth = ronet_data::synth::SynthOptions::vod_like(2, 60, 5);
    ronet_data::synth::generate(&dir.path().join("data/synth"), &synth, false).unwrap();
    let run = dir.path().join("runs/tiny");
    std::fs::create_dir_all(&run).unwrap();
    let ckpt = run.join("model.bpk");
    let device = burn::prelude::Device::flex();
    ronet_model::checkpoint::save(&ronet_model::ModelConfig::tiny().init(&device), &ckpt).unwrap();
    let config = "[data]\nroot = \"data/synth\"\ntrain = \"train\"\nvalidation = []\ntest = \"all\"\n\n\
                  [crop]\nfov_crop = true\nz_min_m = -3.0\nz_max_m = 3.0\n";
    std::fs::write(run.join("config.toml"), config).unwrap();
    let elsewhere = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ronet-eval"))
        .current_dir(elsewhere.path())
        .args(["--ckpt".as_ref(), ckpt.as_os_str(), "--json".as_ref()])
        .output()
        .unwrap();
    let report = json(&out).to_string();
    assert!(
        report.contains("synth_00") && report.contains("\"method\":\"ronet\""),
        "{report}"
    );
}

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

/// The same JSON document up to float rounding (poses pass through quaternions in a bag: 1e-15).
fn assert_close(got: &serde_json::Value, want: &serde_json::Value, what: &str) {
    use serde_json::Value;
    match (got, want) {
        (Value::Number(a), Value::Number(b)) => {
            let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
            assert!(
                (a - b).abs() <= 1e-9 * b.abs().max(1.0),
                "{what}: {a} vs {b}"
            );
        }
        (Value::Array(a), Value::Array(b)) => {
            assert_eq!(a.len(), b.len(), "{what}");
            a.iter().zip(b).for_each(|(a, b)| assert_close(a, b, what));
        }
        (Value::Object(a), Value::Object(b)) => {
            assert_eq!(
                a.keys().collect::<Vec<_>>(),
                b.keys().collect::<Vec<_>>(),
                "{what}"
            );
            for (k, v) in a {
                assert_close(v, &b[k], &format!("{what}.{k}"));
            }
        }
        _ => assert_eq!(got, want, "{what}"),
    }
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
