//! Closed-form checks of the paper's metric (docs/architecture.md §5.1) and of the report's
//! bad-input rules.

use nalgebra::{Rotation3, Unit, Vector3};
use ronet_data::geometry::{Pose, pose_from_ypr};
use ronet_eval::metric::segments;
use ronet_eval::{EvalError, EvalOptions, Preset, Protocol, SequenceInput, Trajectory, score};

/// Frames `step` metres apart along x.
fn line(n: usize, step: f64) -> Vec<Pose> {
    (0..n)
        .map(|k| pose_from_ypr(Vector3::new(step * k as f64, 0.0, 0.0), 0.0, 0.0, 0.0))
        .collect()
}

/// The chain of `gt`'s relative poses, each one modified by `f(k, T)`.
fn perturbed(gt: &[Pose], f: impl Fn(usize, Pose) -> Pose) -> Vec<Pose> {
    let targets: Vec<Pose> = gt
        .windows(2)
        .enumerate()
        .map(|(k, w)| f(k, w[1].try_inverse().unwrap() * w[0]))
        .collect();
    Trajectory::from_relative(&targets).poses
}

fn vod() -> Protocol {
    Protocol::preset(Preset::Vod)
}

fn one(name: &str, gt: &[Pose], est: &[Pose], protocol: &Protocol) -> ronet_eval::Report {
    score(
        &[SequenceInput { name, gt, est }],
        protocol,
        &EvalOptions::default(),
    )
    .unwrap()
}

#[test]
fn identical_trajectories_score_exactly_zero() {
    let gt: Vec<Pose> = (0..600)
        .map(|k| {
            let k = k as f64;
            pose_from_ypr(
                Vector3::new(0.3 * k, 3.0 * (0.01 * k).sin(), 0.0),
                0.004 * k,
                0.001,
                -0.002,
            )
        })
        .collect();
    // The tool's acos form gives ~1e-9 rad/m where the deltas are equal up to rounding (as the
    // tool does); the rigid form gives exactly 0.
    let r = one("s", &gt, &gt, &vod());
    assert!(r.sequences[0].segments > 50);
    assert!(
        r.mean.t_rel.unwrap() < 1e-12 && r.mean.r_rel.unwrap() < 1e-6,
        "{:?}",
        r.mean
    );
    let rigid = Protocol {
        rotation_form: ronet_eval::RotationForm::Rigid,
        ..vod()
    };
    let r = one("s", &gt, &gt, &rigid);
    assert_eq!((r.mean.t_rel, r.mean.r_rel), (Some(0.0), Some(0.0)));
}

#[test]
fn one_percent_scale_error_gives_t_rel_0_01() {
    let gt = line(4000, 0.05);
    let est: Vec<Pose> = gt
        .iter()
        .map(|p| {
            let mut q = *p;
            q[(0, 3)] *= 1.01;
            q
        })
        .collect();
    let r = one("s", &gt, &est, &vod());
    let t = r.mean.t_rel.unwrap();
    // Each segment is len + 0.05 m long (first frame strictly beyond len): 0.01 · (1 + 0.05/len).
    assert!((t - 0.01).abs() < 5e-5, "{t}");
    assert_eq!(r.mean.r_rel, Some(0.0));
    assert!((r.mean.t_rel_percent.unwrap() - 1.0).abs() < 5e-3);
}

#[test]
fn constant_yaw_bias_gives_the_predicted_r_rel() {
    let step = 0.3;
    let bias = 0.01f64.to_radians();
    let gt = line(700, step);
    let est = perturbed(&gt, |_, t| {
        t * pose_from_ypr(Vector3::zeros(), bias, 0.0, 0.0)
    });
    let p = vod();
    let r = one("s", &gt, &est, &p);
    // A segment spans last − first frames (about len/step + 1), so its yaw error is that many biases.
    let segs = &r.sequences[0].segment_list;
    let expected: f64 = segs
        .iter()
        .map(|s| (s.last - s.first) as f64 * bias / s.length_m)
        .sum::<f64>()
        / segs.len() as f64;
    let got = r.mean.r_rel.unwrap();
    assert!(
        (got - expected.to_degrees()).abs() < 1e-9,
        "{got} vs {}",
        expected.to_degrees()
    );
    // About bias / step per metre.
    assert!((got - (bias / step).to_degrees()).abs() / got < 0.02);
}

#[test]
fn pure_rotation_about_a_tilted_axis_is_measured_in_full() {
    let step = 0.3;
    let bias = 0.02f64.to_radians();
    let axis = Unit::new_normalize(Vector3::new(1.0, 1.0, 1.0));
    let rot = Rotation3::from_axis_angle(&axis, bias);
    let mut twist = Pose::identity();
    twist.fixed_view_mut::<3, 3>(0, 0).copy_from(rot.matrix());
    let gt = line(700, step);
    let est = perturbed(&gt, |_, t| t * twist);
    let r = one("s", &gt, &est, &vod());
    for s in &r.sequences[0].segment_list {
        let frames = (s.last - s.first) as f64;
        assert!((s.r_err - frames * bias / s.length_m).abs() < 1e-9, "{s:?}");
    }
}

#[test]
fn first_frame_stride_and_last_frame_rule() {
    // 100 frames 1 m apart: dist[k] = k; first frames 0, 13, …, 91; last = f + len + 1 must be < 100.
    let gt = line(100, 1.0);
    let segs = segments(&gt, &gt, &vod());
    let count = |len: f64| segs.iter().filter(|s| s.length_m == len).count();
    assert_eq!([20.0, 40.0, 60.0, 80.0, 100.0].map(count), [7, 5, 3, 2, 0]);
    assert_eq!(segs.len(), 17);
    assert!(
        segs.iter()
            .all(|s| s.first % 13 == 0 && s.last as f64 == s.first as f64 + s.length_m + 1.0)
    );
    let kitti = segments(
        &line(1000, 1.0),
        &line(1000, 1.0),
        &Protocol::preset(Preset::Kitti),
    );
    assert!(kitti.iter().all(|s| s.first % 10 == 0));
    assert_eq!(kitti.iter().filter(|s| s.length_m == 800.0).count(), 20); // f <= 198
}

#[test]
fn perturbing_one_relative_pose_changes_only_the_segments_that_contain_it() {
    let gt: Vec<Pose> = (0..500)
        .map(|k| {
            let k = k as f64;
            pose_from_ypr(
                Vector3::new(0.35 * k, 0.0005 * k * k, 0.0),
                0.003 * k,
                0.0,
                0.0,
            )
        })
        .collect();
    let k0 = 200;
    let kick = pose_from_ypr(Vector3::new(0.2, -0.1, 0.0), 0.02, 0.0, 0.0);
    let est = perturbed(&gt, |k, t| if k == k0 { t * kick } else { t });
    // The rigid form: exactly unchanged outside (the tool's acos form moves by ~1e-9 there).
    let rigid = Protocol {
        rotation_form: ronet_eval::RotationForm::Rigid,
        ..vod()
    };
    let base = segments(&gt, &gt, &rigid);
    let hit = segments(&gt, &est, &rigid);
    assert_eq!(base.len(), hit.len());
    let (mut inside, mut outside) = (0, 0);
    for (a, b) in base.iter().zip(&hit) {
        let changed = (a.t_err - b.t_err).abs().max((a.r_err - b.r_err).abs());
        if a.first <= k0 && k0 < a.last {
            inside += 1;
            assert!(
                changed > 1e-5,
                "segment {a:?} contains pair {k0} but did not change"
            );
        } else {
            outside += 1;
            assert!(
                changed < 1e-9,
                "segment {a:?} does not contain pair {k0} but changed by {changed}"
            );
        }
    }
    assert!(inside > 5 && outside > 20, "{inside} / {outside}");
}

#[test]
fn too_short_sequence_has_zero_segments_and_no_nan() {
    let long = line(200, 0.5);
    let short = line(20, 0.5); // 9.5 m < 20 m
    let inputs = [
        SequenceInput {
            name: "long",
            gt: &long,
            est: &long,
        },
        SequenceInput {
            name: "short",
            gt: &short,
            est: &short,
        },
    ];
    let r = score(&inputs, &vod(), &EvalOptions::default()).unwrap();
    let s = &r.sequences[1];
    assert_eq!((s.segments, s.t_rel, s.r_rel), (0, None, None));
    assert_eq!(r.mean.sequences, 1);
    assert_eq!(r.mean.t_rel, Some(0.0));
    assert!(
        r.notes
            .iter()
            .any(|n| n.contains("short") && n.contains("0 segments")),
        "{:?}",
        r.notes
    );
    let json = serde_json::to_string(&r).unwrap();
    assert!(!json.contains("NaN") && !json.contains("nan"));
}

#[test]
fn shorter_estimate_evaluates_the_overlap_and_says_so() {
    let gt = line(300, 0.5);
    let r = one("s", &gt, &gt[..200], &vod());
    assert!(r.sequences[0].segment_list.iter().all(|s| s.last < 200));
    assert!(r.sequences[0].segments > 0);
    assert!(r.notes[0].contains("200 of 300 poses"), "{:?}", r.notes);
}

#[test]
fn longer_estimate_is_an_error_unless_allowed() {
    let gt = line(300, 0.5);
    let est = line(310, 0.5);
    let inputs = [SequenceInput {
        name: "delft_4",
        gt: &gt,
        est: &est,
    }];
    let err = score(&inputs, &vod(), &EvalOptions::default()).unwrap_err();
    assert!(
        matches!(
            err,
            EvalError::EstimateLonger {
                est: 310,
                gt: 300,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("delft_4") && err.to_string().contains("--allow-longer"));
    let r = score(&inputs, &vod(), &EvalOptions { allow_longer: true }).unwrap();
    assert_eq!(r.mean.t_rel, Some(0.0));
}

#[test]
fn sequence_mean_and_pooled_averaging_differ_as_defined() {
    let a = line(400, 0.5);
    let b = line(100, 0.5);
    let scale = |gt: &[Pose], s: f64| -> Vec<Pose> {
        gt.iter()
            .map(|p| {
                let mut q = *p;
                q[(0, 3)] *= s;
                q
            })
            .collect()
    };
    let (ea, eb) = (scale(&a, 1.01), scale(&b, 1.05));
    let inputs = [
        SequenceInput {
            name: "a",
            gt: &a,
            est: &ea,
        },
        SequenceInput {
            name: "b",
            gt: &b,
            est: &eb,
        },
    ];
    let mut p = vod();
    let macro_ = score(&inputs, &p, &EvalOptions::default()).unwrap();
    let (ta, tb) = (
        macro_.sequences[0].t_rel.unwrap(),
        macro_.sequences[1].t_rel.unwrap(),
    );
    assert!((macro_.mean.t_rel.unwrap() - (ta + tb) / 2.0).abs() < 1e-12);
    p.averaging = ronet_eval::Averaging::Pooled;
    let micro = score(&inputs, &p, &EvalOptions::default()).unwrap();
    let (na, nb) = (
        macro_.sequences[0].segments as f64,
        macro_.sequences[1].segments as f64,
    );
    assert!((micro.mean.t_rel.unwrap() - (ta * na + tb * nb) / (na + nb)).abs() < 1e-12);
}

#[test]
fn pair_errors_and_ate_of_a_known_offset() {
    // Every relative translation 0.1 m too long along x: RTE = 0.1 m for every pair.
    let gt = line(101, 1.0);
    let est = perturbed(&gt, |_, t| {
        pose_from_ypr(Vector3::new(-0.1, 0.0, 0.0), 0.0, 0.0, 0.0) * t
    });
    let r = one("s", &gt, &est, &vod());
    let rte = r.sequences[0].rte_m.unwrap();
    assert!(
        (rte.mean - 0.1).abs() < 1e-9
            && (rte.rmse - 0.1).abs() < 1e-9
            && (rte.median - 0.1).abs() < 1e-9
    );
    assert!(r.sequences[0].rae_deg.unwrap().max < 1e-9);
    // Positions 1.1·k vs k, best rigid fit: ATE RMSE of a centred 0.1·(k − 50) ramp ≈ 0.1 · 29.15.
    let ate = r.sequences[0].ate_m.unwrap();
    assert!((ate.rmse - 0.1 * (850.0f64).sqrt()).abs() < 1e-6, "{ate:?}");
}

#[test]
fn invalid_protocols_are_rejected() {
    let mut p = vod();
    p.step_frames = 0;
    assert!(matches!(
        score(&[], &p, &EvalOptions::default()),
        Err(EvalError::InvalidProtocol(_))
    ));
    let mut p = vod();
    p.segment_lengths_m = vec![20.0, -1.0];
    assert!(score(&[], &p, &EvalOptions::default()).is_err());
    let p = vod();
    assert_eq!(toml::from_str::<Protocol>(&p.to_toml()).unwrap(), p);
}

/// A planar drive written as KITTI text with 6 decimals: each rotation block becomes
/// `[[c', −s', 0], [s', c', 0], [0, 0, 1]]` with `c'`, `s'` the rounded cos and sin of the yaw, i.e.
/// `ρ · Rot(θ')` in the plane (`ρ = √(c'² + s'²)`, `θ' = atan2(s', c')`). For a segment from `f` to
/// `l` against the exact ground truth, with `δ = (θ_l − θ_f) − (θ'_l − θ'_f)`, the hand computation
/// gives: the tool's form (general inverse, acos of the raw trace) `acos(clamp((ρ_f / ρ_l) · cos δ))`,
/// the rigid form `|δ|` (the scales cancel).
#[test]
fn rounded_text_rotations_get_the_tools_rotation_error() {
    use ronet_eval::RotationForm;
    let yaw = |k: usize| 0.0173 * k as f64 + 0.3 * (0.05 * k as f64).sin();
    let gt: Vec<Pose> = (0..400)
        .map(|k| {
            let k_f = k as f64;
            pose_from_ypr(
                Vector3::new(k_f, 4.0 * (0.02 * k_f).sin(), 0.0),
                yaw(k),
                0.0,
                0.0,
            )
        })
        .collect();
    let text: String = gt
        .iter()
        .map(|p| {
            let row = |r: usize| (0..4).map(move |c| format!("{:.6}", p[(r, c)]));
            (0..3).flat_map(row).collect::<Vec<_>>().join(" ") + "\n"
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rounded.txt");
    std::fs::write(&path, text).unwrap();
    let est = Trajectory::read(&path, None).unwrap().poses;

    let scale = |p: &Pose| p[(0, 0)].hypot(p[(1, 0)]);
    let angle = |p: &Pose| p[(1, 0)].atan2(p[(0, 0)]);
    let mut tool_rel = Vec::new();
    let mut rigid_rel = Vec::new();
    for form in [RotationForm::Tool, RotationForm::Rigid] {
        let protocol = Protocol {
            rotation_form: form,
            ..vod()
        };
        let segs = segments(&gt, &est, &protocol);
        assert!(segs.len() > 150, "{}", segs.len());
        for s in &segs {
            let (f, l) = (&est[s.first], &est[s.last]);
            let delta = (yaw(s.last) - yaw(s.first)) - (angle(l) - angle(f));
            let delta = delta.sin().atan2(delta.cos()); // the yaws wrap at ±π
            let expected = match form {
                RotationForm::Tool => (scale(f) / scale(l) * delta.cos()).clamp(-1.0, 1.0).acos(),
                RotationForm::Rigid => delta.abs(),
            };
            let got = s.r_err * s.length_m;
            // acos near 1 turns rounding of the trace (~1e-16) into ~1e-8 at an angle of 0.
            assert!(
                (got - expected).abs() < 5e-8,
                "{form:?} {}..{}: {got:e} vs {expected:e}",
                s.first,
                s.last
            );
            match form {
                RotationForm::Tool => tool_rel.push(s.r_err),
                RotationForm::Rigid => rigid_rel.push(s.r_err),
            }
        }
    }
    // The rounding alone costs the tool's form far more than the rigid form.
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(
        mean(&tool_rel) > 10.0 * mean(&rigid_rel),
        "{} {}",
        mean(&tool_rel),
        mean(&rigid_rel)
    );
}

#[test]
fn both_presets_use_the_tools_form_and_old_protocol_files_still_read() {
    use ronet_eval::RotationForm;
    for preset in [Preset::Vod, Preset::Kitti] {
        assert_eq!(Protocol::preset(preset).rotation_form, RotationForm::Tool);
    }
    let old = "preset = \"vod\"\nsegment_lengths_m = [20.0]\nstep_frames = 13\n\
               averaging = \"sequence-mean\"\nate_alignment = \"se3\"\n";
    let p: Protocol = toml::from_str(old).unwrap();
    assert_eq!(p.rotation_form, RotationForm::Tool);
    let rigid = Protocol {
        rotation_form: RotationForm::Rigid,
        ..vod()
    };
    assert!(rigid.to_toml().contains("rotation_form = \"rigid\""));
}
