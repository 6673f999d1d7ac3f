//! Ego motion along the route: cruise speeds with stops and starts, curve speed limits, accel limits,
//! and small pitch/roll jitter on top of the VoD radar mounting.

use nalgebra::{Vector2, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::profile::Profile;
use super::route::Route;
use crate::geometry::{Pose, pose_from_ypr};

/// Radar height above the ground (m); VoD's radar sits in the front bumper.
pub const RADAR_HEIGHT_M: f64 = 0.55;
/// Mounting of the radar relative to the odom up axis, as measured on real VoD ground truth.
const MOUNT_PITCH_DEG: f64 = -0.57;
const MOUNT_ROLL_DEG: f64 = 0.09;
const SUBSTEPS: usize = 10;

/// The ego state at one frame.
#[derive(Debug, Clone, Copy)]
pub struct EgoSample {
    pub time_s: f64,
    /// Arc length along the route (m).
    pub s: f64,
    pub speed_mps: f64,
    pub pitch: f64,
    pub roll: f64,
}

/// Drives `frames` frames `dt_s` apart along the route.
pub fn drive(
    route: &Route,
    profile: &Profile,
    frames: usize,
    dt_s: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<EgoSample> {
    let h = dt_s / SUBSTEPS as f64;
    let jitter = Jitter::new(profile.pitch_roll_jitter_deg.to_radians(), rng);
    let mut s = 0.0;
    let mut v: f64 = rng.random_range(0.0..profile.cruise_speed_max_mps * 0.5);
    let mut cruise = cruise_speed(profile, rng);
    let mut until_new_cruise = rng.random_range(8.0..25.0);
    let mut stopped_for = 0.0;
    let mut stopping = false;
    let mut out = Vec::with_capacity(frames);
    for f in 0..frames {
        let t = f as f64 * dt_s;
        let (pitch, roll) = jitter.at(t, v);
        out.push(EgoSample {
            time_s: t,
            s,
            speed_mps: v,
            pitch,
            roll,
        });
        for _ in 0..SUBSTEPS {
            until_new_cruise -= h;
            if until_new_cruise <= 0.0 {
                cruise = cruise_speed(profile, rng);
                until_new_cruise = rng.random_range(8.0..25.0);
            }
            if !stopping
                && stopped_for <= 0.0
                && rng.random::<f64>() < profile.stops_per_min / 60.0 * h
            {
                stopping = true;
            }
            if stopping && v <= 1e-3 {
                stopping = false;
                stopped_for =
                    rng.random_range(profile.stop_duration_s[0]..=profile.stop_duration_s[1]);
            }
            let target = if stopping || stopped_for > 0.0 {
                0.0
            } else {
                cruise.min(curve_limit(route, profile, s, v))
            };
            stopped_for = (stopped_for - h).max(0.0);
            v = if target > v {
                (v + profile.accel_mps2 * h).min(target)
            } else {
                (v - profile.decel_mps2 * h).max(target)
            };
            s = (s + v * h).min(route.length_m());
        }
    }
    out
}

/// Skewed towards slow speeds (city driving): the median is a third of the way up the range.
fn cruise_speed(profile: &Profile, rng: &mut ChaCha8Rng) -> f64 {
    let u: f64 = rng.random();
    profile.cruise_speed_min_mps
        + (profile.cruise_speed_max_mps - profile.cruise_speed_min_mps) * u.powf(1.5)
}

/// The highest speed that keeps lateral acceleration in bounds over the braking distance ahead.
fn curve_limit(route: &Route, profile: &Profile, s: f64, v: f64) -> f64 {
    let lookahead = v * v / (2.0 * profile.decel_mps2) + 8.0;
    let mut limit = f64::INFINITY;
    let mut ds = 0.0;
    while ds <= lookahead {
        let k = route.at(s + ds).curvature.abs();
        if k > 1e-6 {
            limit = limit.min((profile.lateral_accel_max_mps2 / k).sqrt());
        }
        ds += 2.0;
    }
    limit
}

/// Body pitch/roll: a few random sinusoids, larger when moving.
#[derive(Debug)]
struct Jitter {
    amplitude: f64,
    waves: [(f64, f64, f64, f64); 3],
}

impl Jitter {
    fn new(amplitude: f64, rng: &mut ChaCha8Rng) -> Jitter {
        let mut wave = || {
            let tau = std::f64::consts::TAU;
            (
                rng.random_range(0.3..2.0),
                rng.random_range(0.0..tau),
                rng.random_range(0.3..2.0),
                rng.random_range(0.0..tau),
            )
        };
        Jitter {
            amplitude,
            waves: [wave(), wave(), wave()],
        }
    }

    fn at(&self, t: f64, speed: f64) -> (f64, f64) {
        let scale = self.amplitude * (0.3 + 0.7 * (speed / 10.0).min(1.0)) / 3.0;
        let pitch: f64 = self
            .waves
            .iter()
            .map(|w| (std::f64::consts::TAU * w.0 * t + w.1).sin())
            .sum();
        let roll: f64 = self
            .waves
            .iter()
            .map(|w| (std::f64::consts::TAU * w.2 * t + w.3).sin())
            .sum();
        (scale * pitch, scale * roll)
    }
}

/// `odom_from_radar` at an ego sample: the route is the path of the rear axle, the point the car
/// turns about; the radar sits `lever_arm_m` ahead of it on the car's axis.
pub fn odom_from_radar(route: &Route, e: &EgoSample, lever_arm_m: f64) -> Pose {
    let p = route.at(e.s);
    let radar = p.pos + lever_arm_m * Vector2::new(p.heading.cos(), p.heading.sin());
    pose_from_ypr(
        Vector3::new(radar.x, radar.y, RADAR_HEIGHT_M),
        p.heading,
        MOUNT_PITCH_DEG.to_radians() + e.pitch,
        MOUNT_ROLL_DEG.to_radians() + e.roll,
    )
}

/// The radar's velocity in odom at an ego sample (the time derivative of [`odom_from_radar`]'s
/// position): the speed along the heading plus, in a turn, yaw rate × lever arm to the side.
pub fn radar_velocity(route: &Route, e: &EgoSample, lever_arm_m: f64) -> Vector3<f64> {
    // The route's heading is piecewise linear in arc length: a short central difference is exact
    // inside a piece.
    const DS: f64 = 0.01;
    let heading = route.at(e.s).heading;
    let heading_per_m = (route.at(e.s + DS).heading - route.at(e.s - DS).heading) / (2.0 * DS);
    let yaw_rate = e.speed_mps * heading_per_m;
    let forward = Vector3::new(heading.cos(), heading.sin(), 0.0);
    let left = Vector3::new(-heading.sin(), heading.cos(), 0.0);
    e.speed_mps * forward + yaw_rate * lever_arm_m * left
}
