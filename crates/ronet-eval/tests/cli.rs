//! `ronet-eval --est/--gt` end to end: JSON, the --out folder, and errors as one line with exit 1.

use std::path::Path;
use std::process::Command;

use ronet_data::geometry::Pose;
use ronet_eval::Trajectory;

mod cli_common;
use cli_common::*;

/// `ronet-eval --method METHODS --json` on the five forward-looking sequences of
/// `../shared/data/doppler-real` (the three nuScenes front radars, RadarScenes radar2 and radar3).
fn on_forward_real_sequences(root: &Path, methods: &str, extra: &[&str]) -> serde_json::Value {
    let mut args: Vec<&std::ffi::OsStr> = vec![
        "--method".as_ref(),
        methods.as_ref(),
        "--data".as_ref(),
        root.as_os_str(),
        "--split".as_ref(),
        "all".as_ref(),
        "--seqs".as_ref(),
        "nus_0061_front,nus_0103_front,nus_0655_front,rs105_radar2,rs105_radar3".as_ref(),
        "--json".as_ref(),
    ];
    args.extend(extra.iter().map(std::ffi::OsStr::new));
    json(&eval(&args))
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
    let v = on_forward_real_sequences(&root, "icp-po2pl,gicp,ndt", &[]);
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

/// `--seeds` is refused where there is nothing to run again and score: trajectory files, a
/// sequence without ground truth, and a count of 0.
#[test]
fn seeds_are_refused_where_nothing_is_repeated() {
    let dir = tempfile::tempdir().unwrap();
    let (gt, est) = gt_and_est_dirs(dir.path());
    write_traj(&gt.join("a.txt"), &curve(30, 0.01));
    write_traj(&est.join("a.txt"), &curve(30, 0.01));
    fails_with(
        &[
            "--est".as_ref(),
            est.as_os_str(),
            "--gt".as_ref(),
            gt.as_os_str(),
            "--seeds".as_ref(),
            "3".as_ref(),
        ],
        "trajectory files (--est, --gt) are scored once",
    );
    let seq = dir.path().join("seq");
    folder(&seq, 12, None);
    std::fs::remove_file(seq.join("poses.txt")).unwrap();
    fails_with(
        &[
            "--method".as_ref(),
            "icp-po2po".as_ref(),
            "--data".as_ref(),
            seq.as_os_str(),
            "--seeds".as_ref(),
            "2".as_ref(),
        ],
        "no scores for --seeds to average",
    );
    let out = eval(&["--seeds".as_ref(), "0".as_ref()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("--seeds") && err.contains("at least 1"),
        "{err}"
    );
}

/// kiss-doppler with its default noise levels, over three seeds: below kiss on t_rel on every
/// forward-looking real sequence in each run, and on the forward mean of both metrics
/// (docs/doppler-real.md: the levels hold on a dataset they were not chosen on).
#[test]
fn kiss_doppler_is_below_kiss_on_every_forward_real_sequence() {
    let Some(root) = shared("doppler-real") else {
        return;
    };
    let v = on_forward_real_sequences(&root, "kiss,kiss-doppler", &["--seeds", "3"]);
    let (kiss, doppler) = (&v["methods"][0], &v["methods"][1]);
    assert_eq!(doppler["method"], "kiss-doppler", "{v}");
    let runs = doppler["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 3, "{v}");
    let kiss_t: Vec<f64> = kiss["sequences"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["t_rel"].as_f64().unwrap())
        .collect();
    assert_eq!(kiss_t.len(), 5);
    for run in runs {
        for (i, t) in run["t_rel"].as_array().unwrap().iter().enumerate() {
            let t = t.as_f64().unwrap();
            assert!(
                t < kiss_t[i],
                "seed {}: {}: kiss-doppler {t} against kiss {}",
                run["seed"],
                kiss["sequences"][i]["name"],
                kiss_t[i]
            );
        }
    }
    for metric in ["t_rel", "r_rel"] {
        let (k, d) = (
            kiss["mean"][metric].as_f64().unwrap(),
            doppler["mean"][metric].as_f64().unwrap(),
        );
        assert!(
            d < k,
            "forward mean {metric}: kiss-doppler {d} against kiss {k}"
        );
    }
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
