//! The radar model: ray casting with occlusion, detection probability from RCS and range, noise in
//! range/azimuth/elevation, speckle (RCS fluctuation, detection and angle/range biases fixed by the
//! viewing geometry), Doppler, multipath ghosts and clutter.

use nalgebra::{Vector2, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Poisson};

use super::profile::Profile;
use super::shape::Shape;
use super::world::{Placed, World};
use crate::geometry::{Pose, inverse};

/// Half-width of the radar's elevation beam (deg): surfaces outside it are not illuminated.
const ELEVATION_BEAM_HALF_DEG: f64 = 14.0;
/// Nearest range the radar reports (m).
const MIN_RANGE_M: f64 = 1.0;

/// One detection in the radar frame, with what the simulator knows about it.
#[derive(Debug, Clone, Copy)]
pub struct Detection {
    pub xyz: [f32; 3],
    pub rcs_dbsm: f32,
    pub v_r: f32,
    pub v_r_compensated: f32,
    /// True for returns off static surfaces (not clutter, not moving objects).
    pub is_static: bool,
}

/// A return before measurement noise: where it is (odom frame) and how fast that point moves.
#[derive(Debug, Clone, Copy)]
struct Return {
    point: Vector3<f64>,
    velocity: Vector3<f64>,
    rcs: f64,
    /// The part of the measurement error that stays with the scatterer while its speckle cell does.
    bias: MeasurementBias,
    is_static: bool,
    /// Off a vehicle or person: bright, curved bodies whose returns bounce off walls.
    road_user: bool,
}

/// A scatterer in an azimuth cell, placed at this frame's time.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    /// Index into the visible objects.
    object: usize,
    pos: Vector2<f64>,
    range: f64,
    z: f64,
    rcs_dbsm: f64,
    speckle_seed: u64,
}

/// One azimuth cell of a scan: its scatterers, the hits of its central ray (range, object, nearest
/// first), the range of a road-surface return if one is drawn, and the ray's direction and azimuth.
#[derive(Debug, Clone, Copy)]
struct Cell<'c> {
    candidates: &'c [Candidate],
    hits: &'c [(f64, usize)],
    ground: Option<f64>,
    dir: Vector2<f64>,
    az: f64,
}

/// The radar at one frame.
#[derive(Debug)]
pub struct Scan<'a> {
    pub profile: &'a Profile,
    pub odom_from_radar: Pose,
    /// Radar velocity in odom (m/s).
    pub radar_velocity: Vector3<f64>,
    /// A degraded stretch: half the rays lost, triple clutter.
    pub degraded: bool,
}

/// Aspect-angle and range cells over which a scatterer's speckle stays the same.
const SPECKLE_ASPECT_RAD: f64 = 0.035; // 2 degrees
const SPECKLE_RANGE_M: f64 = 1.5;

/// Range, azimuth and elevation errors that stay with a scatterer while its speckle cell does.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct MeasurementBias {
    range_m: f64,
    azimuth_rad: f64,
    elevation_rad: f64,
}

/// What a scatterer's speckle cell fixes: all of it is a function of the geometry, not of time.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Speckle {
    /// Standard-normal RCS fluctuation.
    fluctuation: f64,
    /// Uniform draw against the detection probability.
    draw: f64,
    /// Standard-normal range, azimuth and elevation errors: the estimates are biased by the other
    /// scatterers in the same resolution cell (glint), ground multipath and the antenna pattern, all
    /// of which change with the geometry, not from frame to frame.
    range: f64,
    azimuth: f64,
    elevation: f64,
}

/// A scatterer's speckle seen from `aspect` (world angle from the scatterer to the radar) at
/// `range`. Real speckle is a fixed function of the geometry, not of time: a radar standing still
/// sees the same returns frame after frame, and a moving one sees them change as the aspect and
/// range change. Each scatterer's grid of cells is offset by its own seed, so cells do not switch
/// for every scatterer at once.
fn speckle(seed: u64, aspect: f64, range: f64) -> Speckle {
    let offset = |k: u64| (splitmix(seed ^ k) >> 11) as f64 / (1u64 << 53) as f64;
    let a = (aspect / SPECKLE_ASPECT_RAD + offset(1)).floor() as i64;
    let r = (range / SPECKLE_RANGE_M + offset(2)).floor() as i64;
    let key =
        splitmix(seed ^ splitmix(a as u64 ^ 0x9e37_79b9_7f4a_7c15) ^ splitmix((r as u64) << 1));
    let unit = |k: u64| ((splitmix(key ^ k) >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    // Box–Muller, one pair of uniforms per normal.
    let gauss =
        |a: u64, b: u64| (-2.0 * unit(a).ln()).sqrt() * (std::f64::consts::TAU * unit(b)).cos();
    Speckle {
        fluctuation: gauss(3, 4),
        draw: unit(5),
        range: gauss(6, 7),
        azimuth: gauss(8, 9),
        elevation: gauss(10, 11),
    }
}

/// SplitMix64 finaliser: a well-mixed 64-bit hash.
fn splitmix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn normal(rng: &mut ChaCha8Rng, std: f64) -> f64 {
    if std > 0.0 {
        Normal::new(0.0, std).expect("std is positive").sample(rng)
    } else {
        0.0
    }
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

impl Scan<'_> {
    fn origin(&self) -> Vector3<f64> {
        self.odom_from_radar.fixed_view::<3, 1>(0, 3).into_owned()
    }

    /// Azimuth spacing of the rays (rad).
    fn ray_width_rad(&self) -> f64 {
        2.0 * self.profile.azimuth_fov_deg.to_radians() / self.profile.rays as f64
    }

    fn heading(&self) -> f64 {
        self.odom_from_radar[(1, 0)].atan2(self.odom_from_radar[(0, 0)])
    }

    /// Simulates the scan against `objects` (the world placed at this frame's time).
    pub fn run(
        &self,
        world: &World,
        objects: &[Placed<'_>],
        rng: &mut ChaCha8Rng,
    ) -> Vec<Detection> {
        let p = self.profile;
        let o2 = self.origin().xy();
        let heading = self.heading();
        let forward = Vector2::new(heading.cos(), heading.sin());
        let visible: Vec<&Placed<'_>> = objects
            .iter()
            .filter(|o| {
                let d = o.centre - o2;
                d.norm() - o.radius < p.max_range_m && d.dot(&forward) > -o.radius
            })
            .collect();
        let cells = self.scatterers_by_cell(&visible);
        let mut returns = Vec::new();
        let mut hits: Vec<(f64, usize)> = Vec::new();
        for (i, candidates) in cells.iter().enumerate() {
            // A degraded stretch loses half the cells; a road-surface return may appear in any cell.
            if self.degraded && rng.random::<bool>() {
                continue;
            }
            let ground = (rng.random::<f64>() < p.ground_return_prob)
                .then(|| rng.random_range(3.0..p.ground_return_max_range_m));
            if candidates.is_empty() && ground.is_none() {
                continue;
            }
            let az = -p.azimuth_fov_deg.to_radians() + (i as f64 + 0.5) * self.ray_width_rad();
            let dir = Vector2::new((heading + az).cos(), (heading + az).sin());
            hits.clear();
            hits.extend(visible.iter().enumerate().filter_map(|(k, o)| {
                o.shape
                    .intersect(o2, dir)
                    .filter(|&t| t < p.max_range_m && t > MIN_RANGE_M)
                    .map(|t| (t, k))
            }));
            hits.sort_by(|a, b| a.0.total_cmp(&b.0));
            let cell = Cell {
                candidates,
                hits: &hits,
                ground,
                dir,
                az,
            };
            self.trace_cell(&visible, &cell, rng, &mut returns);
        }
        let mut ghosts = Vec::new();
        for r in &returns {
            self.ghosts(world, r, rng, &mut ghosts);
        }
        returns.extend(ghosts);
        self.clutter(rng, &mut returns);
        returns
            .into_iter()
            .filter_map(|r| self.measure(&r, rng))
            .collect()
    }

    /// Every scatterer of the visible objects, filed under the azimuth cell (ray) it falls in.
    fn scatterers_by_cell(&self, visible: &[&Placed<'_>]) -> Vec<Vec<Candidate>> {
        let p = self.profile;
        let fov = p.azimuth_fov_deg.to_radians();
        let width = self.ray_width_rad();
        let (o2, heading) = (self.origin().xy(), self.heading());
        let mut cells: Vec<Vec<Candidate>> = vec![Vec::new(); p.rays];
        for (k, o) in visible.iter().enumerate() {
            for s in o.scatterers {
                let pos = o.shape.point_at(s.u);
                let d = pos - o2;
                let range = d.norm();
                if !(MIN_RANGE_M..p.max_range_m).contains(&range) {
                    continue;
                }
                let az = (d.y.atan2(d.x) - heading + std::f64::consts::PI)
                    .rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                if az.abs() >= fov {
                    continue;
                }
                let cell = (((az + fov) / width) as usize).min(p.rays - 1);
                cells[cell].push(Candidate {
                    object: k,
                    pos,
                    range,
                    z: s.z,
                    rcs_dbsm: s.rcs_dbsm,
                    speckle_seed: s.speckle_seed,
                });
            }
        }
        cells
    }

    /// One azimuth cell: the ray's hits give the opaque occluders (each shadows the elevations it
    /// covers behind it); every scatterer of the cell that is lit by the beam and not shadowed may be
    /// detected, with a probability from its RCS, range, azimuth and incidence.
    fn trace_cell(
        &self,
        objects: &[&Placed<'_>],
        cell: &Cell<'_>,
        rng: &mut ChaCha8Rng,
        out: &mut Vec<Return>,
    ) {
        let Cell {
            candidates,
            hits,
            ground,
            dir,
            az,
        } = *cell;
        let p = self.profile;
        let h = self.origin().z;
        let beam = ELEVATION_BEAM_HALF_DEG.to_radians();
        // (range, lowest, highest elevation) of the opaque surfaces on this ray.
        let occluders: Vec<(f64, f64, f64)> = hits
            .iter()
            .take(6)
            .filter(|&&(_, k)| rng.random::<f64>() >= objects[k].material.transmission())
            .map(|&(t, k)| {
                (
                    t,
                    ((objects[k].z_min - h) / t).atan(),
                    ((objects[k].z_max - h) / t).atan(),
                )
            })
            .collect();
        let shadowed = |range: f64, el: f64| {
            occluders
                .iter()
                .any(|&(t, lo, hi)| t < range - 0.3 && lo <= el && el <= hi)
        };
        for c in candidates {
            let el = ((c.z - h) / c.range).atan();
            if el.abs() > beam || shadowed(c.range, el) {
                continue;
            }
            let o = objects[c.object];
            // Walls seen at grazing angles mostly reflect away from the radar.
            let strength = incidence_cos(&o.shape, dir).max(0.12).sqrt();
            let aspect = {
                let d = self.origin().xy() - c.pos;
                d.y.atan2(d.x)
            };
            let speckle = speckle(c.speckle_seed, aspect, c.range);
            let rcs = c.rcs_dbsm + speckle.fluctuation * p.rcs_fluctuation_db;
            if speckle.draw < self.detection_probability(rcs, c.range, az, strength) {
                let is_static = o.velocity.norm() == 0.0;
                out.push(Return {
                    point: Vector3::new(c.pos.x, c.pos.y, c.z),
                    velocity: Vector3::new(o.velocity.x, o.velocity.y, 0.0),
                    rcs,
                    bias: MeasurementBias {
                        range_m: speckle.range * p.range_bias_m,
                        azimuth_rad: speckle.azimuth * p.azimuth_bias_deg.to_radians(),
                        elevation_rad: speckle.elevation * p.elevation_bias_deg.to_radians(),
                    },
                    is_static,
                    road_user: o.material.is_road_user(),
                });
            }
        }
        // A scatterer on the road surface (asphalt roughness, markings, drains), visible unless a
        // nearer opaque object covers its depression angle.
        if let Some(r_g) = ground.filter(|&r| !shadowed(r, (-h / r).atan())) {
            let rcs = p.ground_rcs_dbsm + normal(rng, 5.0);
            if rng.random::<f64>() < self.detection_probability(rcs, r_g, az, 1.0) {
                let g = self.origin().xy() + r_g * dir;
                out.push(Return {
                    point: Vector3::new(g.x, g.y, 0.0),
                    velocity: Vector3::zeros(),
                    rcs,
                    bias: MeasurementBias::default(),
                    is_static: true,
                    road_user: false,
                });
            }
        }
    }

    /// Detection probability of a return of `rcs` at range `t` and azimuth `az`.
    fn detection_probability(&self, rcs: f64, t: f64, az: f64, gain: f64) -> f64 {
        let p = self.profile;
        let threshold = p.rcs_threshold_at_5m_dbsm
            + p.range_loss_db_per_decade * (t / 5.0).max(0.2).log10()
            + p.edge_gain_loss_db * (az / p.azimuth_fov_deg.to_radians()).powi(2);
        gain * sigmoid((rcs - threshold) / p.detection_softness_db)
    }

    /// Multipath: a road user's return also seen mirrored across a nearby façade, or across the ground.
    fn ghosts(&self, world: &World, r: &Return, rng: &mut ChaCha8Rng, out: &mut Vec<Return>) {
        let p = self.profile;
        let origin = self.origin();
        let range = (r.point - origin).norm();
        if r.road_user
            && rng.random::<f64>() < p.facade_ghost_prob
            && let Some((a, b)) = nearest_facade(world, r.point.xy(), 15.0)
        {
            let e = (b - a).normalize();
            let mirror = |v: Vector2<f64>, about: Vector2<f64>| {
                about + 2.0 * e * e.dot(&(v - about)) - (v - about)
            };
            let m = mirror(r.point.xy(), a);
            let vel = 2.0 * e * e.dot(&r.velocity.xy()) - r.velocity.xy();
            out.push(Return {
                point: Vector3::new(m.x, m.y, r.point.z),
                velocity: Vector3::new(vel.x, vel.y, 0.0),
                rcs: r.rcs - 8.0 + normal(rng, 3.0),
                bias: r.bias,
                is_static: r.is_static,
                road_user: false,
            });
        }
        if range < 35.0 && rng.random::<f64>() < p.ground_ghost_prob {
            out.push(Return {
                point: Vector3::new(r.point.x, r.point.y, -r.point.z),
                rcs: r.rcs - 6.0,
                road_user: false,
                ..*r
            });
        }
    }

    /// Uniform false alarms over the field of view with random Doppler.
    fn clutter(&self, rng: &mut ChaCha8Rng, out: &mut Vec<Return>) {
        let p = self.profile;
        let mean = p.clutter_per_frame * if self.degraded { 3.0 } else { 1.0 };
        if mean <= 0.0 {
            return;
        }
        let count = Poisson::new(mean).expect("mean is positive").sample(rng) as usize;
        let fov = p.azimuth_fov_deg.to_radians();
        for _ in 0..count {
            let r = rng.random_range(MIN_RANGE_M..p.max_range_m * 0.8);
            let az = rng.random_range(-fov..fov);
            let el = rng.random_range(-10.0f64..10.0).to_radians();
            let local = Vector3::new(
                r * el.cos() * az.cos(),
                r * el.cos() * az.sin(),
                r * el.sin(),
            );
            let point = (self.odom_from_radar * local.push(1.0)).xyz();
            let speed = normal(rng, 1.5);
            let velocity = speed * (point - self.origin()).normalize();
            out.push(Return {
                point,
                velocity,
                rcs: -37.0 + normal(rng, 6.0),
                bias: MeasurementBias::default(),
                is_static: false,
                road_user: false,
            });
        }
    }

    /// Noise in range/azimuth/elevation and velocity, then the radar-frame detection.
    fn measure(&self, r: &Return, rng: &mut ChaCha8Rng) -> Option<Detection> {
        let p = self.profile;
        let radar_from_odom = inverse(&self.odom_from_radar);
        let local = (radar_from_odom * r.point.push(1.0)).xyz();
        let range = local.norm() + r.bias.range_m + normal(rng, p.range_noise_m);
        if range < MIN_RANGE_M {
            return None;
        }
        let az = local.y.atan2(local.x)
            + r.bias.azimuth_rad
            + normal(rng, p.azimuth_noise_deg.to_radians());
        let el = (local.z / local.norm()).asin()
            + r.bias.elevation_rad
            + normal(rng, p.elevation_noise_deg.to_radians());
        // A 2-D sensor has no elevation: the point is reported on its plane at the measured range.
        let unit = if p.planar {
            Vector3::new(az.cos(), az.sin(), 0.0)
        } else {
            Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
        };
        let xyz = range * unit;
        // Radial velocity of the true point relative to the radar (positive = receding).
        let true_unit = (r.point - self.origin()).normalize();
        let v_r =
            true_unit.dot(&(r.velocity - self.radar_velocity)) + normal(rng, p.velocity_noise_mps);
        // Compensation as the radar does it: with its own velocity along the *measured* direction.
        let radar_velocity_local = radar_from_odom.fixed_view::<3, 3>(0, 0) * self.radar_velocity;
        let v_r_compensated = v_r + unit.dot(&radar_velocity_local);
        Some(Detection {
            xyz: [xyz.x as f32, xyz.y as f32, xyz.z as f32],
            rcs_dbsm: r.rcs as f32,
            v_r: v_r as f32,
            v_r_compensated: v_r_compensated as f32,
            is_static: r.is_static,
        })
    }
}

/// |cos| of the angle between the ray and the surface normal (1 for round and box shapes).
fn incidence_cos(shape: &Shape, dir: Vector2<f64>) -> f64 {
    match *shape {
        Shape::Segment { a, b } => {
            let e = (b - a).normalize();
            (dir.x * e.y - dir.y * e.x).abs()
        }
        _ => 1.0,
    }
}

fn nearest_facade(
    world: &World,
    q: Vector2<f64>,
    max_dist: f64,
) -> Option<(Vector2<f64>, Vector2<f64>)> {
    let mut best = None;
    let mut best_d = max_dist;
    for &(a, b) in &world.facades {
        let e = b - a;
        let u = ((q - a).dot(&e) / e.norm_squared()).clamp(0.0, 1.0);
        let d = (a + u * e - q).norm();
        if d < best_d {
            best_d = d;
            best = Some((a, b));
        }
    }
    best
}

#[cfg(test)]
#[path = "sensor_tests.rs"]
mod tests;
