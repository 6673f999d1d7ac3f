//! Pairs, clips, sequence flip and rigid offsets (docs/architecture.md §2.5).

mod common;

use common::write_folder;
use nalgebra::Vector3;
use ronet_data::geometry::{Pose, inverse, pose_from_ypr, transform_point_f32};
use ronet_data::samples::{
    PairFrame, apply_offset, clip_refs, clip_rng, clip_rotation_deg, epoch_order, mirror_pair,
    weighted_epoch_order,
};
use ronet_data::{AugmentConfig, Dataset, PairSample, PreprocessConfig, load_sequences};

/// A static scene seen from a car that drives and turns: frame k holds the world points in radar k.
fn moving_sequence(dir: &std::path::Path, n: usize) -> Dataset {
    let world: Vec<Vector3<f64>> = (0..40)
        .map(|i| {
            let a = i as f64 * 0.7;
            Vector3::new(
                15.0 + 10.0 * a.sin(),
                8.0 * (1.3 * a).cos(),
                0.3 * (i % 5) as f64 - 0.6,
            )
        })
        .collect();
    let poses: Vec<Pose> = (0..n)
        .map(|k| {
            let k = k as f64;
            pose_from_ypr(Vector3::new(0.5 * k, 0.02 * k * k, 0.0), 0.02 * k, 0.0, 0.0)
        })
        .collect();
    let frames: Vec<Vec<[f32; 3]>> = poses
        .iter()
        .map(|p| {
            let inv = inverse(p);
            world
                .iter()
                .map(|w| transform_point_f32(&inv, [w.x as f32, w.y as f32, w.z as f32]))
                .collect()
        })
        .collect();
    write_folder(dir, "moving", &poses, &frames);
    let set = load_sequences(dir).unwrap();
    let pre = PreprocessConfig {
        num_points: 32,
        features: vec![],
        ..Default::default()
    };
    Dataset::new(set.sequences, pre).unwrap()
}

/// Largest distance between `T · source[i]` and the same world point in the target frame. Both frames
/// hold the same 40 world points; `indices` say which, so the check needs no correspondence search.
fn residual(pair: &PairSample) -> f32 {
    let mut worst = 0.0f32;
    let mut matched = 0;
    for (i, &si) in pair.source.indices.iter().enumerate() {
        let Some(j) = pair.target.indices.iter().position(|&ti| ti == si) else {
            continue;
        };
        matched += 1;
        let p = transform_point_f32(&pair.target_from_source, pair.source.positions[i]);
        let q = pair.target.positions[j];
        worst = worst.max((0..3).map(|d| (p[d] - q[d]).abs()).fold(0.0, f32::max));
    }
    assert!(matched >= 20, "only {matched} common points");
    worst
}

#[test]
fn target_maps_source_points_into_the_target_frame() {
    let dir = tempfile::tempdir().unwrap();
    let data = moving_sequence(dir.path(), 12);
    for k in 0..11 {
        assert!(residual(&data.pair(0, k).unwrap()) < 1e-4, "pair {k}");
    }
}

#[test]
fn clips_are_non_overlapping_runs_of_l_pairs() {
    let dir = tempfile::tempdir().unwrap();
    let data = moving_sequence(dir.path(), 13); // 12 pairs → 2 clips of 5, 2 pairs dropped
    let refs = clip_refs(&data.sequences, 5, false);
    assert_eq!(
        refs.iter()
            .map(|c| (c.first_pair, c.reversed))
            .collect::<Vec<_>>(),
        [(0, false), (5, false)]
    );
    let clip = data
        .clip(&refs[1], &AugmentConfig::none(), &mut clip_rng(0, 0, 1))
        .unwrap();
    assert_eq!(clip.pairs.len(), 5);
    assert_eq!(clip.pairs[0], data.pair(0, 5).unwrap());
    let with_flip = clip_refs(&data.sequences, 5, true);
    assert_eq!(with_flip.len(), 4);
    assert!(with_flip[2].reversed && with_flip[2].first_pair == 0);
}

#[test]
fn flipped_clip_swaps_frames_and_inverts_targets() {
    let dir = tempfile::tempdir().unwrap();
    let data = moving_sequence(dir.path(), 11); // 10 pairs
    let refs = clip_refs(&data.sequences, 5, true);
    let reversed = refs
        .iter()
        .find(|c| c.reversed && c.first_pair == 0)
        .unwrap();
    let clip = data
        .clip(reversed, &AugmentConfig::none(), &mut clip_rng(0, 0, 0))
        .unwrap();
    // Reversed pair j joins frames 10-j → 9-j: the forward pair 9-j with frames swapped.
    for (j, pair) in clip.pairs.iter().enumerate() {
        let forward = data.pair(0, 9 - j).unwrap();
        assert_eq!(pair.source, forward.target);
        assert_eq!(pair.target, forward.source);
        let identity = pair.target_from_source * forward.target_from_source;
        assert!((identity - Pose::identity()).abs().max() < 1e-9, "pair {j}");
        assert!(residual(pair) < 1e-4);
    }
}

#[test]
fn offsets_keep_points_and_target_consistent() {
    let dir = tempfile::tempdir().unwrap();
    let data = moving_sequence(dir.path(), 8);
    let augment = AugmentConfig {
        offset_translation_std_m: 0.5,
        offset_yaw_std_deg: 5.0,
        offset_pitch_std_deg: 1.0,
        offset_roll_std_deg: 1.0,
        ..AugmentConfig::default()
    };
    let mut rng = clip_rng(7, 0, 0);
    for _ in 0..20 {
        let a = augment.draw_offset(&mut rng);
        for which in [PairFrame::Source, PairFrame::Target] {
            let mut pair = data.pair(0, 3).unwrap();
            let before = pair.clone();
            apply_offset(&mut pair, &a, which);
            assert_ne!(pair, before, "the offset reaches the points");
            assert!(residual(&pair) < 1e-5, "{which:?}: {}", residual(&pair));
        }
    }
    // And through the clip loader with random FPS starts.
    for c in clip_refs(&data.sequences, 3, true) {
        let clip = data.clip(&c, &augment, &mut clip_rng(7, 1, 0)).unwrap();
        for pair in &clip.pairs {
            assert!(residual(pair) < 1e-5);
        }
    }
}

/// The lateral mirror keeps `T · source = target`, negates yaw and t_y (a left turn becomes a right
/// one), and reaches about half the clips through the loader.
#[test]
fn lateral_mirror_keeps_points_and_target_consistent() {
    use ronet_data::geometry::yaw;
    let dir = tempfile::tempdir().unwrap();
    let data = moving_sequence(dir.path(), 12);
    let plain = data.pair(0, 4).unwrap();
    let mut mirrored = plain.clone();
    mirror_pair(&mut mirrored, &[]);
    assert!(residual(&mirrored) < 1e-5, "{}", residual(&mirrored));
    let (t0, t1) = (plain.target_from_source, mirrored.target_from_source);
    assert!(yaw(&t0).abs() > 0.01, "the drive turns");
    assert!((yaw(&t1) + yaw(&t0)).abs() < 1e-12);
    assert!((t1[(1, 3)] + t0[(1, 3)]).abs() < 1e-12 && t1[(0, 3)] == t0[(0, 3)]);
    assert!((t1.fixed_view::<3, 3>(0, 0).determinant() - 1.0).abs() < 1e-12);
    for (p, q) in plain
        .source
        .positions
        .iter()
        .zip(&mirrored.source.positions)
    {
        assert_eq!([p[0], -p[1], p[2]], *q);
    }

    let augment = AugmentConfig {
        lateral_mirror: true,
        ..AugmentConfig::default()
    };
    let refs = clip_refs(&data.sequences, 2, true);
    let mut flipped_yaw = 0;
    for (i, c) in refs.iter().enumerate() {
        let clip = data
            .clip(c, &augment, &mut clip_rng(3, 0, i as u64))
            .unwrap();
        let unmirrored = data
            .clip(c, &AugmentConfig::none(), &mut clip_rng(0, 0, 0))
            .unwrap();
        for (pair, plain) in clip.pairs.iter().zip(&unmirrored.pairs) {
            assert!(residual(pair) < 1e-5);
            if yaw(&pair.target_from_source) * yaw(&plain.target_from_source) < 0.0 {
                flipped_yaw += 1;
            }
        }
    }
    let pairs = refs.len() * 2;
    assert!(
        pairs / 5 < flipped_yaw && flipped_yaw < pairs * 4 / 5,
        "{flipped_yaw} of {pairs} pairs mirrored"
    );
}

#[test]
fn augmentation_is_seeded() {
    let dir = tempfile::tempdir().unwrap();
    let data = moving_sequence(dir.path(), 12);
    let refs = clip_refs(&data.sequences, 5, true);
    let augment = AugmentConfig {
        offset_yaw_std_deg: 2.0,
        ..AugmentConfig::default()
    };
    let load = |seed, epoch| {
        data.clip(&refs[1], &augment, &mut clip_rng(seed, epoch, 1))
            .unwrap()
    };
    assert_eq!(load(3, 2), load(3, 2));
    assert_ne!(load(3, 2), load(3, 3));
    assert_ne!(load(3, 2), load(4, 2));
    assert_eq!(epoch_order(50, 1, 2), epoch_order(50, 1, 2));
    assert_ne!(epoch_order(50, 1, 2), epoch_order(50, 1, 3));
}

#[test]
fn empty_frame_after_crop_is_reported_with_its_name() {
    let dir = tempfile::tempdir().unwrap();
    let frames = vec![vec![[5.0f32, 0.0, 0.0]], vec![[5.0f32, 0.0, 9.0]]]; // second: above the crop
    let poses = vec![Pose::identity(), Pose::identity()];
    write_folder(dir.path(), "e", &poses, &frames);
    let set = load_sequences(dir.path()).unwrap();
    let data = Dataset::new(
        set.sequences,
        PreprocessConfig {
            features: vec![],
            ..Default::default()
        },
    )
    .unwrap();
    let err = data.pair(0, 0).unwrap_err();
    assert!(
        err.to_string().contains("e/000001") && err.to_string().contains("0 points"),
        "{err}"
    );
}

/// Time reversal reverses every velocity: a reversed clip's radial velocities are negated (else the
/// Doppler feature says "forward" while the target says "backward"), other features are unchanged.
#[test]
fn flipped_clip_negates_radial_velocities() {
    use ronet_data::Field;
    use ronet_data::synth::{SynthOptions, generate};
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("synth");
    let options = SynthOptions::vod_like(2, 30, 1);
    generate(&root, &options, false).unwrap();
    let preprocess = PreprocessConfig {
        features: vec![Field::Vr, Field::Rcs, Field::VrCompensated],
        ..PreprocessConfig::default()
    };
    let data = Dataset::new(load_sequences(&root).unwrap().sequences, preprocess).unwrap();
    let n = data.sequences[0].len();
    let reversed = clip_refs(&data.sequences, 5, true)
        .into_iter()
        .find(|c| c.reversed && c.sequence == 0 && c.first_pair == 0)
        .unwrap();
    let clip = data
        .clip(&reversed, &AugmentConfig::none(), &mut clip_rng(0, 0, 0))
        .unwrap();
    let forward = data.frame(0, n - 1, None).unwrap();
    let flipped = &clip.pairs[0].source;
    assert_eq!(flipped.positions, forward.positions);
    let moving = forward.features.chunks(3).filter(|f| f[0] != 0.0).count();
    assert!(moving > 10, "the synthetic frame has radial velocities");
    for (f, b) in forward.features.chunks(3).zip(flipped.features.chunks(3)) {
        assert_eq!(b[0], -f[0], "v_r negated");
        assert_eq!(b[1], f[1], "rcs kept");
        assert_eq!(b[2], -f[2], "v_r_compensated negated");
    }
    // Forward clips keep their velocities.
    let ahead = clip_refs(&data.sequences, 5, false)[0];
    let clip = data
        .clip(&ahead, &AugmentConfig::none(), &mut clip_rng(0, 0, 0))
        .unwrap();
    assert_eq!(
        clip.pairs[0].source.features,
        data.frame(0, 0, None).unwrap().features
    );
}

#[test]
fn a_weighted_epoch_order_visits_every_clip_once_and_heavy_clips_first() {
    // Clip 0..10 weigh 10, the other 90 weigh 1: a tenth of the clips, half of the weight.
    let weights: Vec<f64> = (0..100).map(|i| if i < 10 { 10.0 } else { 1.0 }).collect();
    let mut heavy_in_first_ten = 0;
    for epoch in 0..200 {
        let order = weighted_epoch_order(&weights, 7, epoch);
        let mut sorted = order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..100).collect::<Vec<_>>(), "not a permutation");
        heavy_in_first_ten += order[..10].iter().filter(|&&i| i < 10).count();
    }
    // Uniform order: 1 heavy clip among the first ten on average; weighted: about five.
    let mean = heavy_in_first_ten as f64 / 200.0;
    assert!(
        (4.0..7.0).contains(&mean),
        "{mean} heavy clips among the first ten"
    );
    assert_eq!(
        weighted_epoch_order(&weights, 7, 3),
        weighted_epoch_order(&weights, 7, 3)
    );
    assert_ne!(
        weighted_epoch_order(&weights, 7, 3),
        weighted_epoch_order(&weights, 7, 4)
    );
}

#[test]
fn a_clip_rotation_is_its_mean_angle_per_pair_in_either_direction() {
    let dir = tempfile::tempdir().unwrap();
    let data = moving_sequence(dir.path(), 12);
    // The car turns 0.02 rad per frame.
    for clip in clip_refs(&data.sequences, 5, true) {
        let deg = clip_rotation_deg(&data.sequences, &clip);
        assert!(
            (deg - 0.02f64.to_degrees()).abs() < 1e-9,
            "{deg} for {clip:?}"
        );
    }
}
