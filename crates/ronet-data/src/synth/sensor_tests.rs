//! Tests of `sensor.rs`.

use super::*;
use crate::synth::ego::{EgoSample, odom_from_radar};
use rand::SeedableRng;

/// One scan 30 m down a generated street, standing still, with only the measurement error of
/// `profile` (no clutter, ghosts, ground returns or traffic, all of which draw from the RNG).
fn standing_scan(profile: &Profile, rng_seed: u64) -> Vec<Detection> {
    let p = Profile {
        moving_cars_per_100m: 0.0,
        cyclists_per_100m: 0.0,
        pedestrians_per_100m: 0.0,
        facade_ghost_prob: 0.0,
        ground_ghost_prob: 0.0,
        ground_return_prob: 0.0,
        clutter_per_frame: 0.0,
        ..profile.clone()
    };
    let world = World::generate(&p, 200.0, 10.0, &mut ChaCha8Rng::seed_from_u64(3));
    let e = EgoSample {
        time_s: 0.0,
        s: 30.0,
        speed_mps: 0.0,
        pitch: 0.0,
        roll: 0.0,
    };
    let scan = Scan {
        profile: &p,
        odom_from_radar: odom_from_radar(&world.route, &e, p.radar_lever_arm_m),
        radar_velocity: Vector3::zeros(),
        degraded: false,
    };
    scan.run(
        &world,
        &world.at_time(0.0),
        &mut ChaCha8Rng::seed_from_u64(rng_seed),
    )
}

fn angles(d: &Detection) -> (f64, f64) {
    let [x, y, z] = d.xyz.map(f64::from);
    (y.atan2(x), (z / (x * x + y * y + z * z).sqrt()).asin())
}

#[test]
fn measurement_biases_stay_with_the_scatterer_and_white_noise_does_not() {
    let exact = Profile {
        range_noise_m: 0.0,
        azimuth_noise_deg: 0.0,
        elevation_noise_deg: 0.0,
        range_bias_m: 0.0,
        azimuth_bias_deg: 0.0,
        elevation_bias_deg: 0.0,
        ..Profile::preset(super::super::profile::ProfileName::VodLike)
    };
    let biased = Profile {
        azimuth_bias_deg: 1.0,
        elevation_bias_deg: 1.0,
        ..exact.clone()
    };
    let truth = standing_scan(&exact, 1);
    assert!(truth.len() > 100, "{} detections", truth.len());
    // Two frames of a radar standing still (another RNG for the second): the biased points are
    // where they were, so frame-to-frame they look noise-free ... (The RNG still decides which
    // returns pass through foliage, so compare the points both frames have.)
    let sorted = |d: &[Detection]| {
        let mut xyz: Vec<[u32; 3]> = d.iter().map(|d| d.xyz.map(f32::to_bits)).collect();
        xyz.sort_unstable();
        xyz
    };
    let common = |a: &[[u32; 3]], b: &[[u32; 3]]| {
        a.iter().filter(|p| b.binary_search(p).is_ok()).count() as f64 / a.len() as f64
    };
    let (first, second) = (standing_scan(&biased, 1), standing_scan(&biased, 2));
    assert_eq!(first.len(), truth.len());
    let same = common(&sorted(&first), &sorted(&second));
    assert!(same > 0.8, "only {same} of the points are where they were");
    // ... but they are off the truth by about the bias in each angle.
    let n = truth.len() as f64;
    let (mut az2, mut el2) = (0.0, 0.0);
    for (t, b) in truth.iter().zip(&first) {
        let ((at, et), (ab, eb)) = (angles(t), angles(b));
        az2 += (ab - at).powi(2) / n;
        el2 += (eb - et).powi(2) / n;
    }
    let (az_std, el_std) = (az2.sqrt().to_degrees(), el2.sqrt().to_degrees());
    assert!((0.8..1.2).contains(&az_std), "azimuth error std {az_std}°");
    assert!(
        (0.8..1.2).contains(&el_std),
        "elevation error std {el_std}°"
    );
    // White noise is drawn anew each frame.
    let white = Profile {
        elevation_noise_deg: 1.0,
        ..exact
    };
    let (a, b) = (
        sorted(&standing_scan(&white, 1)),
        sorted(&standing_scan(&white, 2)),
    );
    assert_eq!(common(&a, &b), 0.0);
}

#[test]
fn speckle_is_fixed_by_the_geometry_and_well_distributed() {
    // Same scatterer, same geometry: same draws (a radar standing still sees the same returns).
    assert_eq!(speckle(7, 0.3, 20.0), speckle(7, 0.3, 20.0));
    // A different aspect cell or scatterer draws anew.
    assert_ne!(
        speckle(7, 0.3, 20.0),
        speckle(7, 0.3 + 3.0 * SPECKLE_ASPECT_RAD, 20.0)
    );
    assert_ne!(speckle(7, 0.3, 20.0), speckle(8, 0.3, 20.0));
    let n = 20_000;
    let draws: Vec<Speckle> = (0..n).map(|i| speckle(i, 0.1 * i as f64, 30.0)).collect();
    let below_half = draws.iter().filter(|d| d.draw < 0.5).count() as f64 / n as f64;
    assert!(
        (below_half - 0.5).abs() < 0.02,
        "uniform draw: {below_half}"
    );
    let moments = |x: &dyn Fn(&Speckle) -> f64| {
        let mean = draws.iter().map(x).sum::<f64>() / n as f64;
        let var = draws.iter().map(|d| (x(d) - mean).powi(2)).sum::<f64>() / n as f64;
        (mean, var)
    };
    for (name, (mean, var)) in [
        ("fluctuation", moments(&|d| d.fluctuation)),
        ("range", moments(&|d| d.range)),
        ("azimuth", moments(&|d| d.azimuth)),
        ("elevation", moments(&|d| d.elevation)),
    ] {
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{name} not standard normal: mean {mean}, var {var}"
        );
    }
    // The two normals are independent draws, not one reused.
    let cov = draws
        .iter()
        .map(|d| d.fluctuation * d.elevation)
        .sum::<f64>()
        / n as f64;
    assert!(
        cov.abs() < 0.03,
        "fluctuation and elevation correlate: {cov}"
    );
}
