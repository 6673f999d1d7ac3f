//! The ego lane's centre line: a procedural route of straights, curves and junction turns.

use nalgebra::Vector2;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::profile::Profile;

/// Arc-length spacing of the route polyline.
pub(crate) const ROUTE_STEP_M: f64 = 0.5;

/// A point of the route centre line (the ego lane).
#[derive(Debug, Clone, Copy)]
pub struct RoutePoint {
    pub pos: Vector2<f64>,
    pub heading: f64,
    /// Signed curvature (1/m, positive = turning left).
    pub curvature: f64,
}

/// The ego lane's centre line, sampled every [`ROUTE_STEP_M`].
#[derive(Debug, Clone)]
pub struct Route {
    pub points: Vec<RoutePoint>,
}

impl Route {
    /// Straights, gentle curves and junction turns until `length_m` is covered.
    pub fn generate(profile: &Profile, length_m: f64, rng: &mut ChaCha8Rng) -> Route {
        let mut points = vec![RoutePoint {
            pos: Vector2::zeros(),
            heading: 0.0,
            curvature: 0.0,
        }];
        // "Straights" bend gently, as real streets do.
        let gentle = |rng: &mut ChaCha8Rng| {
            let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
            sign / range(rng, profile.straight_radius_m)
        };
        let first = gentle(rng);
        let mut pieces = vec![(range(rng, profile.straight_length_m), first)];
        let mut total = pieces[0].0;
        while total < length_m {
            let left = if rng.random::<bool>() { 1.0 } else { -1.0 };
            let (radius, angle) = if rng.random::<f64>() < profile.junction_turn_prob {
                (
                    rng.random_range(8.0..14.0),
                    rng.random_range(75.0f64..95.0).to_radians(),
                )
            } else {
                let r = rng.random_range(profile.curve_radius_m[0]..=profile.curve_radius_m[1]);
                (r, rng.random_range(15.0f64..60.0).to_radians())
            };
            pieces.push((radius * angle, left / radius));
            let straight = range(rng, profile.straight_length_m);
            let k = gentle(rng);
            pieces.push((straight, k));
            total += radius * angle + straight;
        }
        for (length, curvature) in pieces {
            let steps = (length / ROUTE_STEP_M).ceil() as usize;
            for _ in 0..steps {
                let last = *points.last().expect("route starts with a point");
                let heading = last.heading + curvature * ROUTE_STEP_M;
                let mid = 0.5 * (last.heading + heading);
                let pos = last.pos + ROUTE_STEP_M * Vector2::new(mid.cos(), mid.sin());
                points.push(RoutePoint {
                    pos,
                    heading,
                    curvature,
                });
            }
        }
        Route { points }
    }

    pub fn length_m(&self) -> f64 {
        (self.points.len() - 1) as f64 * ROUTE_STEP_M
    }

    /// The centre-line point at arc length `s` (clamped to the route), linearly interpolated.
    pub fn at(&self, s: f64) -> RoutePoint {
        let x = (s / ROUTE_STEP_M).clamp(0.0, (self.points.len() - 1) as f64);
        let i = (x.floor() as usize).min(self.points.len() - 2);
        let f = x - i as f64;
        let (a, b) = (self.points[i], self.points[i + 1]);
        RoutePoint {
            pos: a.pos + f * (b.pos - a.pos),
            heading: a.heading + f * (b.heading - a.heading),
            curvature: b.curvature,
        }
    }

    /// The point at arc length `s` moved `lateral` metres to the left.
    pub fn offset(&self, s: f64, lateral: f64) -> Vector2<f64> {
        let p = self.at(s);
        p.pos + lateral * Vector2::new(-p.heading.sin(), p.heading.cos())
    }

    /// Distance from `q` to the nearest route point within ±`window_m` of arc length `s`.
    pub(crate) fn clearance(&self, q: Vector2<f64>, s: f64, window_m: f64) -> f64 {
        let lo = ((s - window_m) / ROUTE_STEP_M).max(0.0) as usize;
        let hi = (((s + window_m) / ROUTE_STEP_M) as usize).min(self.points.len() - 1);
        self.points[lo..=hi]
            .iter()
            .map(|p| (p.pos - q).norm())
            .fold(f64::INFINITY, f64::min)
    }
}

/// A draw uniform in `[r[0], r[1])`, or `r[0]` when the range is empty.
pub(crate) fn range(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    if r[0] >= r[1] {
        r[0]
    } else {
        rng.random_range(r[0]..r[1])
    }
}
