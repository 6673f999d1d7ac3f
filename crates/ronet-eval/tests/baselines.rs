//! Each classical method on synthetic pairs with a known transform (clean and with 20 % outliers)
//! and on degenerate input.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ronet_data::geometry::transform_point;
use ronet_data::geometry::{Pose, inverse, pose_from_ypr, rotation_angle, translation};
use ronet_eval::baselines::cloud::Cloud;
use ronet_eval::baselines::doppler::{doppler_icp_step, ego_velocity};
use ronet_eval::baselines::gicp::gicp;
use ronet_eval::baselines::icp::{Solution, icp_point_to_plane, icp_point_to_point};
use ronet_eval::baselines::kiss::Kiss;
use ronet_eval::baselines::ndt::ndt;
use ronet_eval::baselines::{BaselineConfig, BaselineError, Method, odometer};
use ronet_eval::odometry::{Odometer, Scan, SequenceRun, run_sequence};

/// A street-like scene: two façades, a kerb line, poles and a car, ~260 points, in radar coordinates.
fn scene(rng: &mut ChaCha8Rng) -> Vec<Vector3<f64>> {
    let mut pts = Vec::new();
    for i in 0..80 {
        let x = 4.0 + i as f64 * 0.6;
        pts.push(Vector3::new(
            x,
            9.0 + 0.05 * (i % 3) as f64,
            rng.random_range(-0.5..4.0),
        ));
        pts.push(Vector3::new(x + 0.3, -11.0, rng.random_range(-0.5..5.0)));
        if i % 2 == 0 {
            pts.push(Vector3::new(x, -3.8, -0.45));
        }
    }
    for k in 0..8 {
        for h in 0..4 {
            pts.push(Vector3::new(
                8.0 + 7.0 * k as f64,
                4.5 * if k % 2 == 0 { 1.0 } else { -1.0 },
                -0.5 + h as f64,
            ));
        }
    }
    for i in 0..12 {
        pts.push(Vector3::new(
            20.0 + 0.4 * i as f64,
            2.9,
            0.2 + 0.1 * (i % 4) as f64,
        ));
    }
    pts
}

struct Pair {
    source: Vec<Vector3<f64>>,
    target: Vec<Vector3<f64>>,
    truth: Pose, // target_from_source
}

fn pair(outlier_fraction: f64, noise_m: f64, seed: u64) -> Pair {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let world = scene(&mut rng);
    // The radar moves 0.6 m forward and yaws 1.5°: target_from_source = inv(motion).
    let motion = pose_from_ypr(Vector3::new(0.6, 0.05, 0.0), 1.5f64.to_radians(), 0.0, 0.0);
    let truth = inverse(&motion);
    let jitter = |rng: &mut ChaCha8Rng| {
        Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ) * noise_m
    };
    let source: Vec<Vector3<f64>> = world.iter().map(|p| p + jitter(&mut rng)).collect();
    let mut target: Vec<Vector3<f64>> = world
        .iter()
        .map(|p| transform_point(&truth, p) + jitter(&mut rng))
        .collect();
    let outliers = (outlier_fraction * target.len() as f64) as usize;
    for i in 0..outliers {
        // Replace points by clutter anywhere in the field of view.
        target[(i * 7) % world.len()] = Vector3::new(
            rng.random_range(3.0..60.0),
            rng.random_range(-20.0..20.0),
            rng.random_range(-2.0..3.0),
        );
    }
    Pair {
        source,
        target,
        truth,
    }
}

fn error(estimate: &Pose, truth: &Pose) -> (f64, f64) {
    let e = inverse(estimate) * truth;
    (translation(&e).norm(), rotation_angle(&e).to_degrees())
}

type Register = fn(&Cloud, &Cloud, &Pose) -> Result<Solution, BaselineError>;

fn methods() -> Vec<(&'static str, Register)> {
    vec![
        ("icp-po2po", |s, t, g| {
            icp_point_to_point(s, t, g, &BaselineConfig::default().icp_po2po)
        }),
        ("icp-po2pl", |s, t, g| {
            icp_point_to_plane(s, t, g, &BaselineConfig::default().icp_po2pl)
        }),
        ("gicp", |s, t, g| {
            gicp(s, t, g, &BaselineConfig::default().gicp)
        }),
        ("ndt", |s, t, g| {
            ndt(s, &t.points, g, &BaselineConfig::default().ndt)
        }),
    ]
}

#[test]
fn every_method_recovers_a_known_transform() {
    let p = pair(0.0, 0.0, 1);
    let (s, t) = (Cloud::new(p.source.clone()), Cloud::new(p.target.clone()));
    for (name, register) in methods() {
        let est = register(&s, &t, &Pose::identity()).unwrap();
        assert!(est.unobservable.is_empty(), "{name}: {}", est.unobservable);
        let (dt, dr) = error(&est.pose, &p.truth);
        // Stated tolerances: 2 cm and 0.1° on noise-free data from an identity guess.
        assert!(dt < 0.02 && dr < 0.1, "{name}: {dt:.4} m, {dr:.4} deg");
    }
}

#[test]
fn methods_tolerate_noise_and_20_percent_outliers() {
    let p = pair(0.2, 0.05, 2);
    let (s, t) = (Cloud::new(p.source.clone()), Cloud::new(p.target.clone()));
    for (name, register) in methods() {
        let est = register(&s, &t, &Pose::identity()).unwrap().pose;
        let (dt, dr) = error(&est, &p.truth);
        // Stated tolerances with 5 cm noise and 20 % clutter: 10 cm and 0.5°.
        assert!(dt < 0.10 && dr < 0.5, "{name}: {dt:.4} m, {dr:.4} deg");
    }
}

#[test]
fn kiss_tracks_a_constant_motion_with_outliers() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let world = scene(&mut rng);
    let motion = pose_from_ypr(Vector3::new(0.4, 0.0, 0.0), 0.5f64.to_radians(), 0.0, 0.0);
    let mut kiss = Kiss::new(BaselineConfig::default().kiss);
    let mut pose = Pose::identity();
    for k in 0..15 {
        let radar_from_world = inverse(&pose);
        let mut frame: Vec<Vector3<f64>> = world
            .iter()
            .map(|p| transform_point(&radar_from_world, p))
            .collect();
        for i in 0..frame.len() / 5 {
            frame[(i * 5 + k) % world.len()] = Vector3::new(
                rng.random_range(3.0..60.0),
                rng.random_range(-20.0..20.0),
                0.0,
            );
        }
        let step = kiss.push(&Cloud::new(frame), k as f64 / 13.0).unwrap();
        if let Some(t) = step {
            let (dt, dr) = error(&t.pose, &inverse(&motion));
            assert!(dt < 0.05 && dr < 0.2, "frame {k}: {dt:.4} m, {dr:.4} deg");
        }
        pose *= motion;
    }
}

#[test]
fn ego_velocity_ignores_moving_points() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let v = Vector3::new(6.0, 0.3, 0.0);
    let points: Vec<Vector3<f64>> = scene(&mut rng);
    let v_r: Vec<f64> = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let u = p / p.norm();
            let moving = if i % 5 == 0 {
                rng.random_range(-8.0..8.0)
            } else {
                0.0
            }; // 20 % movers
            -u.dot(&v) + moving + rng.random_range(-0.03..0.03)
        })
        .collect();
    let est = ego_velocity(
        &points,
        &v_r,
        &BaselineConfig::default().doppler.velocity,
        0,
    )
    .unwrap();
    assert!((est - v).norm() < 0.05, "{est:?}");
    let still = ego_velocity(
        &points,
        &vec![0.01; points.len()],
        &BaselineConfig::default().doppler.velocity,
        0,
    )
    .unwrap();
    assert_eq!(still, Vector3::zeros(), "zero-velocity test");
}

#[test]
fn doppler_icp_recovers_the_transform() {
    let p = pair(0.2, 0.05, 5);
    let (s, t) = (Cloud::new(p.source.clone()), Cloud::new(p.target.clone()));
    // Velocities that integrate (at 13 Hz) to the true motion.
    let motion = inverse(&p.truth);
    let v = translation(&motion) * 13.0;
    let est = doppler_icp_step(
        &s,
        &t,
        &v,
        &v,
        &Pose::identity(),
        1.0 / 13.0,
        &BaselineConfig::default().doppler_icp,
    )
    .unwrap()
    .pose;
    let (dt, dr) = error(&est, &p.truth);
    assert!(dt < 0.05 && dr < 0.5, "{dt:.4} m, {dr:.4} deg");
}

fn frame(points: Vec<Vector3<f64>>) -> Scan {
    let n = points.len();
    Scan::from_points("test/0", &points, Some(&vec![-1.0; n]), 0.0)
}

/// The scans of a drive at `times`, `frame(t)` giving each one's points and radial velocities.
fn scans_at(times: &[f64], frame: impl Fn(f64) -> (Vec<Vector3<f64>>, Vec<f64>)) -> Vec<Scan> {
    times
        .iter()
        .map(|&t| {
            let (points, v_r) = frame(t);
            Scan::from_points(format!("drive/{t}"), &points, Some(&v_r), t)
        })
        .collect()
}

/// `method` with the default parameters over `scans`.
fn run(method: Method, scans: &[Scan]) -> SequenceRun {
    let cfg = BaselineConfig::default();
    let mut odo = odometer(method, &cfg).unwrap();
    run_sequence(&mut odo, "drive", scans).unwrap()
}

#[test]
fn degenerate_input_gives_an_error_or_the_constant_velocity_guess_never_nan() {
    let cfg = BaselineConfig::default();
    let good = || frame(pair(0.0, 0.0, 1).source);
    let line: Vec<Vector3<f64>> = (0..50)
        .map(|i| Vector3::new(5.0 + i as f64 * 0.5, 0.0, 0.0))
        .collect();
    let cases: Vec<(&str, Vec<Vector3<f64>>)> = vec![
        ("empty", vec![]),
        (
            "two points",
            vec![Vector3::new(5.0, 0.0, 0.0), Vector3::new(6.0, 1.0, 0.0)],
        ),
        ("collinear", line),
    ];
    for method in Method::ALL {
        for (what, points) in &cases {
            let mut odo = odometer(method, &cfg).unwrap();
            assert!(
                odo.push(&good()).unwrap().is_none(),
                "the first frame has no step"
            );
            let step = odo.push(&frame(points.clone())).unwrap().expect("a step");
            assert!(
                step.target_from_source.iter().all(|v| v.is_finite()),
                "{}: {what}: NaN pose",
                method.name()
            );
            if *what != "collinear" {
                assert!(
                    step.fallback.is_some(),
                    "{}: {what} should fall back",
                    method.name()
                );
            }
            // And it keeps going afterwards.
            let next = odo.push(&good()).unwrap().expect("a step");
            assert!(
                next.target_from_source.iter().all(|v| v.is_finite()),
                "{}: after {what}",
                method.name()
            );
        }
    }
    // The registration functions themselves refuse too few points with a clear error.
    let two = Cloud::new(vec![
        Vector3::new(5.0, 0.0, 0.0),
        Vector3::new(6.0, 1.0, 0.0),
    ]);
    let cfg = BaselineConfig::default();
    let err = icp_point_to_point(&two, &two, &Pose::identity(), &cfg.icp_po2po).unwrap_err();
    assert!(err.to_string().contains("too few"), "{err}");
}

/// A drive at a constant 8 m/s along x with one dropped scan (0.1 s spacing, 0.2 s after frame 2):
/// the Doppler methods integrate over the real 0.2 s, and a frame that cannot be registered after
/// the drop-out gets the constant-velocity guess scaled to it (twice the last step).
#[test]
fn real_frame_times_set_the_doppler_integral_and_the_constant_velocity_guess() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let world = scene(&mut rng);
    let speed = 8.0;
    let times = [0.0, 0.1, 0.2, 0.4, 0.5];
    let frame = |t: f64| {
        let radar_from_world = inverse(&pose_from_ypr(
            Vector3::new(speed * t, 0.0, 0.0),
            0.0,
            0.0,
            0.0,
        ));
        let points: Vec<Vector3<f64>> = world
            .iter()
            .map(|p| transform_point(&radar_from_world, p))
            .collect();
        // Static points seen from a radar moving at v: v_r = −r̂ · v.
        let v = Vector3::new(speed, 0.0, 0.0);
        let radial_velocity: Vec<f64> = points.iter().map(|p| -p.normalize().dot(&v)).collect();
        (points, radial_velocity)
    };
    let frames = scans_at(&times, frame);
    let forward = |poses: &[Pose], k: usize| translation(&(inverse(&poses[k]) * poses[k + 1])).x;
    for method in [Method::Doppler, Method::DopplerIcp] {
        let run = run(method, &frames);
        assert!(run.fallbacks.is_empty(), "{method:?}: {:?}", run.fallbacks);
        for (k, dt) in [(1, 0.1), (2, 0.2), (3, 0.1)] {
            let d = forward(&run.poses, k);
            assert!(
                (d - speed * dt).abs() < 0.02,
                "{method:?} step {k}: {d} m over {dt} s"
            );
        }
    }
    // Frame 3 has too few points to register (the steps into and out of it fall back): the guess
    // is the last registered step (0.1 s) scaled to 0.2 s, then to 0.1 s.
    let mut frames = frames;
    let (points, _) = frame(times[3]);
    frames[3] = Scan::from_points("drive/3", &points[..2], None, times[3]);
    let run = run(Method::IcpPo2po, &frames);
    let fell_back: Vec<usize> = run.fallbacks.iter().map(|f| f.0).collect();
    assert_eq!(fell_back, [3, 4], "{:?}", run.fallbacks);
    for (k, dt) in [(2, 0.2), (3, 0.1)] {
        let d = forward(&run.poses, k);
        assert!((d - speed * dt).abs() < 0.02, "guess over {dt} s: {d} m");
    }
}

/// `scene` flattened onto z = 0, as a 2-D radar sees it, and moved within the plane.
fn planar_pair(seed: u64) -> Pair {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut world = scene(&mut rng);
    // Drop the stacked pole points: a flat scan sees each pole once.
    world.dedup_by(|a, b| (a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9);
    for p in &mut world {
        p.z = 0.0;
    }
    let motion = pose_from_ypr(Vector3::new(0.6, 0.05, 0.0), 1.5f64.to_radians(), 0.0, 0.0);
    let truth = inverse(&motion);
    let target = world.iter().map(|p| transform_point(&truth, p)).collect();
    Pair {
        source: world,
        target,
        truth,
    }
}

/// On a planar scan the plane's normals leave the in-plane motion unobservable; ronet's
/// point-to-plane takes line normals within the plane there, and recovers the motion at least as
/// well as point-to-point; GICP likewise; nothing is NaN.
#[test]
fn planar_scans_are_registered_within_their_plane() {
    let p = planar_pair(4);
    let (s, t) = (Cloud::new(p.source.clone()), Cloud::new(p.target.clone()));
    assert!(s.scan_plane().is_some());
    let cfg = BaselineConfig::default();
    let po2po = icp_point_to_point(&s, &t, &Pose::identity(), &cfg.icp_po2po).unwrap();
    let (po2po_t, _) = error(&po2po.pose, &p.truth);
    for (name, register) in methods() {
        let est = register(&s, &t, &Pose::identity()).unwrap();
        let (dt, dr) = error(&est.pose, &p.truth);
        assert!(dt.is_finite() && dr.is_finite(), "{name}");
        if name == "icp-po2pl" || name == "gicp" {
            assert!(
                dt <= po2po_t + 0.01 && dr < 0.2,
                "{name}: {dt:.4} m, {dr:.4} deg (po2po {po2po_t:.4} m)"
            );
        }
        // Nothing moves the estimate out of the scan's plane.
        let z = translation(&est.pose).z;
        assert!(z.abs() < 1e-6, "{name}: z = {z}");
    }
}

/// A corridor: two walls along x (normals ±y only). Point-to-plane cannot see the motion along
/// the corridor (nor z and pitch): it reports them and keeps them from the guess instead of fitting.
#[test]
fn a_corridor_keeps_the_unobservable_motion_from_the_guess() {
    let mut walls = Vec::new();
    for i in 0..60 {
        for h in 0..4 {
            let x = 2.0 + i as f64 * 0.8;
            walls.push(Vector3::new(x, 4.0, 0.3 + 0.7 * h as f64));
            walls.push(Vector3::new(x + 0.4, -4.0, 0.1 + 0.7 * h as f64));
        }
    }
    let motion = pose_from_ypr(Vector3::new(0.6, 0.05, 0.0), 0.5f64.to_radians(), 0.0, 0.0);
    let truth = inverse(&motion);
    let target: Vec<Vector3<f64>> = walls.iter().map(|p| transform_point(&truth, p)).collect();
    let (s, t) = (Cloud::new(walls), Cloud::new(target));
    // The guess: the right lateral motion and yaw, 0.5 m forward instead of 0.6.
    let guess = inverse(&pose_from_ypr(
        Vector3::new(0.5, 0.05, 0.0),
        0.5f64.to_radians(),
        0.0,
        0.0,
    ));
    let est = icp_point_to_plane(&s, &t, &guess, &BaselineConfig::default().icp_po2pl).unwrap();
    assert!(est.unobservable.contains("x"), "{}", est.unobservable);
    let forward = -translation(&est.pose).x;
    assert!(
        (forward - 0.5).abs() < 0.02,
        "kept {forward} m forward, the guess had 0.5"
    );
    let lateral = translation(&(inverse(&est.pose) * truth)).y;
    assert!(
        lateral.abs() < 0.01,
        "the observable lateral motion is fitted: {lateral}"
    );
    // Through the odometer the degeneracy is reported with the step.
    let cfg = BaselineConfig::default();
    let mut odo = odometer(Method::IcpPo2pl, &cfg).unwrap();
    assert!(odo.push(&frame(s.points.clone())).unwrap().is_none());
    let step = odo.push(&frame(t.points.clone())).unwrap().unwrap();
    assert!(
        step.fallback.is_none() && step.unobservable.contains("x"),
        "{step:?}"
    );
}

/// Collinear points (a fence): the rotation about the line is unobservable for point-to-point;
/// reported, finite, and the motion along the fence's normal is still fitted.
#[test]
fn a_collinear_scan_reports_the_rotation_about_its_line() {
    let fence: Vec<Vector3<f64>> = (0..40)
        .map(|i| Vector3::new(3.0 + i as f64 * 0.5, 3.0, 0.5))
        .collect();
    let truth = inverse(&pose_from_ypr(Vector3::new(0.0, 0.2, 0.0), 0.0, 0.0, 0.0));
    let target: Vec<Vector3<f64>> = fence.iter().map(|p| transform_point(&truth, p)).collect();
    let (s, t) = (Cloud::new(fence), Cloud::new(target));
    let cfg = BaselineConfig::default();
    let est = icp_point_to_point(&s, &t, &Pose::identity(), &cfg.icp_po2po).unwrap();
    assert!(!est.unobservable.is_empty());
    assert!(est.pose.iter().all(|v| v.is_finite()));
    let lateral = translation(&est.pose).y;
    assert!((lateral + 0.2).abs() < 0.01, "{lateral}");
}

/// kiss-doppler on a drive past a moving car: the car's points (radial velocities that no static
/// point would have) are dropped, and the steps follow the true motion, including across a
/// dropped scan.
#[test]
fn kiss_doppler_drops_moving_points_and_tracks_the_motion() {
    use ronet_eval::baselines::kiss::static_points;
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let world = scene(&mut rng);
    let speed = 6.0;
    let car_velocity = Vector3::new(-8.0, 0.0, 0.0); // oncoming, in the world
    let times: Vec<f64> = (0..30)
        .map(|k| 0.1 * k as f64 + if k > 14 { 0.1 } else { 0.0 })
        .collect();
    let frame = |t: f64| {
        let world_from_radar = pose_from_ypr(Vector3::new(speed * t, 0.0, 0.0), 0.0, 0.0, 0.0);
        let radar_from_world = inverse(&world_from_radar);
        let v = Vector3::new(speed, 0.0, 0.0);
        let mut points = Vec::new();
        let mut radial_velocity = Vec::new();
        for p in &world {
            let q = transform_point(&radar_from_world, p);
            radial_velocity.push(-q.normalize().dot(&v));
            points.push(q);
        }
        for i in 0..15 {
            let p = Vector3::new(30.0 + 0.3 * i as f64, -1.5, 0.5) + car_velocity * t;
            let q = transform_point(&radar_from_world, &p);
            radial_velocity.push(q.normalize().dot(&(car_velocity - v)));
            points.push(q);
        }
        (points, radial_velocity)
    };
    let cfg = BaselineConfig::default().kiss_doppler;
    let (points, v_r) = frame(times[3]);
    let (kept, information) = static_points(&points, &v_r, &Vector3::new(speed, 0.0, 0.0), &cfg);
    assert_eq!(kept.len(), world.len(), "the 15 car points are dropped");
    assert!(information.determinant() > 0.0);
    let frames = scans_at(&times, frame);
    let run = run(Method::KissDoppler, &frames);
    assert!(run.fallbacks.is_empty(), "{:?}", run.fallbacks);
    for k in 1..frames.len() - 1 {
        let step = translation(&(inverse(&run.poses[k]) * run.poses[k + 1])).x;
        let truth = speed * (times[k + 1] - times[k]);
        assert!(
            (step - truth).abs() < 0.02,
            "step {k}: {step} m, true {truth} m"
        );
    }
}

/// A radar-like sequence through [`scene`]: every scan keeps a random third of its points, with
/// 5 cm of noise (~90 points), so that one scan fills few of NDT's 3 m voxels with enough points for
/// a Gaussian; the radar drives 0.4 m and yaws 0.5° per scan. Returns the scans in radar
/// coordinates and the true `target_from_source` step.
fn sparse_drive(scans: usize, seed: u64) -> (Vec<Vec<Vector3<f64>>>, Pose) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let world = scene(&mut rng);
    let motion = pose_from_ypr(Vector3::new(0.4, 0.0, 0.0), 0.5f64.to_radians(), 0.0, 0.0);
    let mut pose = Pose::identity();
    let mut out = Vec::new();
    for _ in 0..scans {
        let radar_from_world = inverse(&pose);
        let mut scan = Vec::new();
        for p in &world {
            if rng.random_bool(0.35) {
                let noise = Vector3::from_fn(|_, _| rng.random_range(-0.05..0.05));
                scan.push(transform_point(&radar_from_world, p) + noise);
            }
        }
        out.push(scan);
        pose *= motion;
    }
    (out, inverse(&motion))
}

/// NDT registers each scan into a submap of the last `ndt.submap_scans` scans: on sparse scans,
/// where frame-to-frame NDT has too few points per voxel (1.30 m/m on nuScenes 0061), it
/// tracks every step once the submap has filled (seeds 1, 2, 3, 11: 0.021–0.029 m of a 0.4 m
/// step; frame to frame 0.75–2.2 m).
#[test]
fn ndt_tracks_sparse_scans_through_its_submap() {
    let (scans, truth) = sparse_drive(40, 11);
    let mean_error = |cfg: &BaselineConfig| {
        let mut odo = odometer(Method::Ndt, cfg).unwrap();
        let mut errors = Vec::new();
        for (k, points) in scans.iter().enumerate() {
            let scan = Scan::from_points(format!("sparse/{k}"), points, None, k as f64 / 13.0);
            let step = odo.push(&scan).unwrap();
            if let Some(step) = step.filter(|_| k >= 10) {
                errors.push(error(&step.target_from_source, &truth).0);
            }
        }
        errors.iter().sum::<f64>() / errors.len() as f64
    };
    let cfg = BaselineConfig::default();
    let mut frame_to_frame = cfg.clone();
    frame_to_frame.ndt.submap_scans = 1;
    let (submap, single) = (mean_error(&cfg), mean_error(&frame_to_frame));
    eprintln!("mean step error: submap {submap:.4} m, frame to frame {single:.4} m");
    assert!(
        submap < 0.06,
        "submap {submap:.4} m (frame to frame {single:.4} m)"
    );
}

/// The predictors return their step from the second scan on, never a fallback.
#[test]
fn predictors_repeat_their_step_from_the_second_frame() {
    let step = ronet_data::geometry::pose_from_ypr(Vector3::new(0.5, 0.0, 0.0), 0.0, 0.0, 0.0);
    let cfg = BaselineConfig {
        mean_step: Some(step),
        ..BaselineConfig::default()
    };
    let frame = || Scan::from_points("empty/0", &[], None, 0.0);
    for (method, expected) in [
        (Method::ZeroMotion, Pose::identity()),
        (Method::ConstantVelocity, step),
    ] {
        let mut odo = odometer(method, &cfg).unwrap();
        assert!(
            odo.push(&frame()).unwrap().is_none(),
            "{method:?}: first frame"
        );
        for _ in 0..3 {
            let got = odo.push(&frame()).unwrap().unwrap();
            assert_eq!(got.target_from_source, expected, "{method:?}");
            assert!(got.fallback.is_none());
        }
        assert_eq!(Method::parse(method.name()), Some(method));
    }
}
