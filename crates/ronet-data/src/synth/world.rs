//! The simulated world: a procedural street route with façades, parked cars, poles, trees, bushes,
//! kerbs, and moving cars, cyclists and pedestrians. Ground is the plane z = 0 of the odom frame.

use nalgebra::Vector2;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::profile::Profile;
use super::route::{Route, range};
use super::shape::{Material, Shape, moved};

/// Scatterers on façades sit in the lowest metres (ground floors: doors, windows, bikes, bins).
const FACADE_SCATTER_HEIGHT_M: f64 = 4.0;

/// How an object moves.
#[derive(Debug, Clone, Copy)]
pub enum Motion {
    Static,
    /// Along the route at a lateral offset; negative speed drives against the route direction.
    AlongRoute {
        s0: f64,
        speed_mps: f64,
        lateral_m: f64,
    },
    /// A straight line (pedestrians crossing).
    Line {
        start: Vector2<f64>,
        velocity: Vector2<f64>,
        t0: f64,
        t1: f64,
    },
}

/// One object of the world.
#[derive(Debug, Clone)]
pub struct Object {
    pub shape: Shape,
    pub z_min: f64,
    pub z_max: f64,
    pub material: Material,
    pub motion: Motion,
    /// Fixed scattering centres on the outline (sorted by `u`), moving with the object.
    pub scatterers: Vec<Scatterer>,
}

/// A fixed scattering centre: where along the object's outline (metres, see [`Shape::point_at`]),
/// how high above the ground, and how bright. Radar returns come from such persistent centres, which
/// is what makes consecutive scans registrable.
#[derive(Debug, Clone, Copy)]
pub struct Scatterer {
    pub u: f64,
    pub z: f64,
    pub rcs_dbsm: f64,
    /// Seeds this scatterer's speckle: its RCS fluctuation and detection draws are a fixed function
    /// of the viewing geometry (see `sensor::speckle`), so a radar standing still sees the same points.
    pub speckle_seed: u64,
}

/// An object where it is at one instant, with its velocity (odom frame, m/s).
#[derive(Debug, Clone, Copy)]
pub struct Placed<'a> {
    pub scatterers: &'a [Scatterer],
    pub shape: Shape,
    pub centre: Vector2<f64>,
    pub radius: f64,
    pub z_min: f64,
    pub z_max: f64,
    pub material: Material,
    pub velocity: Vector2<f64>,
}

/// Everything the radar can see.
#[derive(Debug, Clone)]
pub struct World {
    pub route: Route,
    pub objects: Vec<Object>,
    /// Façade segments only (mirror planes for multipath ghosts).
    pub facades: Vec<(Vector2<f64>, Vector2<f64>)>,
}

impl World {
    /// Builds the street scene along a route of at least `length_m`, for `duration_s` of traffic.
    pub fn generate(
        profile: &Profile,
        length_m: f64,
        duration_s: f64,
        rng: &mut ChaCha8Rng,
    ) -> World {
        let route = Route::generate(profile, length_m + 150.0, rng);
        let mut world = World {
            route,
            objects: Vec::new(),
            facades: Vec::new(),
        };
        for side in [1.0, -1.0] {
            world.add_facades(profile, side, rng);
            world.add_roadside(profile, side, rng);
        }
        world.add_traffic(profile, duration_s, rng);
        world.add_scatterers(profile, rng);
        world
    }

    /// Scatters fixed centres over every object's outline: a Poisson number from the material's
    /// density, uniform along the outline, heights biased low, RCS per centre.
    fn add_scatterers(&mut self, profile: &Profile, rng: &mut ChaCha8Rng) {
        for o in &mut self.objects {
            let length = o.shape.perimeter();
            let mean = length * o.material.scatterers_per_m() * profile.scatterer_density_scale;
            let n = if mean > 0.0 {
                rand_distr::Poisson::new(mean)
                    .map(|d| rng.sample(d) as usize)
                    .unwrap_or(0)
            } else {
                0
            };
            let (rcs_mean, rcs_spread) = o.material.rcs_dbsm();
            let top = o.z_max.min(o.z_min + FACADE_SCATTER_HEIGHT_M);
            let mut centres: Vec<Scatterer> = (0..n)
                .map(|_| {
                    // Low parts scatter most (bumpers, wheels, ground floors, trunks' bases).
                    let v: f64 = rng.random();
                    let shape = v * v;
                    Scatterer {
                        u: rng.random_range(0.0..length.max(1e-9)),
                        z: o.z_min + (top - o.z_min) * shape,
                        rcs_dbsm: rcs_mean
                            + rng.sample::<f64, _>(rand_distr::StandardNormal) * rcs_spread,
                        speckle_seed: rng.random(),
                    }
                })
                .collect();
            centres.sort_by(|a, b| a.u.total_cmp(&b.u));
            o.scatterers = centres;
        }
    }

    fn push_static(&mut self, shape: Shape, z: [f64; 2], material: Material) {
        self.objects.push(Object {
            shape,
            z_min: z[0],
            z_max: z[1],
            material,
            motion: Motion::Static,
            scatterers: Vec::new(),
        });
    }

    /// Building blocks: façade polylines at a per-block offset, broken by gaps (side streets, yards).
    fn add_facades(&mut self, profile: &Profile, side: f64, rng: &mut ChaCha8Rng) {
        let length = self.route.length_m();
        let mut s = 0.0;
        while s < length {
            let block = rng.random_range(12.0..45.0);
            let offset = range(rng, profile.facade_offset_m);
            let height = rng.random_range(5.0..18.0);
            let gap = rng.random::<f64>() < profile.facade_gap_prob;
            let end = (s + block).min(length);
            let mut prev: Option<Vector2<f64>> = None;
            let mut t = s;
            while !gap && t <= end {
                let q = self.route.offset(t, side * offset);
                // Skip pieces that would cut across the road on the inside of a curve.
                if self.route.clearance(q, t, 60.0) < offset * 0.8 {
                    prev = None;
                } else {
                    if let Some(p) = prev {
                        self.push_static(
                            Shape::Segment { a: p, b: q },
                            [0.0, height],
                            Material::Facade,
                        );
                        self.facades.push((p, q));
                    }
                    prev = Some(q);
                }
                t += 3.0;
            }
            s = end + rng.random_range(2.0..10.0);
        }
    }

    /// Kerbs, parked cars, poles, trees and bushes along one side of the road.
    fn add_roadside(&mut self, profile: &Profile, side: f64, rng: &mut ChaCha8Rng) {
        let length = self.route.length_m();
        let lateral_clear =
            |w: &World, q: Vector2<f64>, s: f64, min: f64| w.route.clearance(q, s, 40.0) >= min;
        // Kerb: a low continuous edge 3.8 m from the lane centre.
        let mut s = 0.0;
        while s + 4.0 < length {
            let (a, b) = (
                self.route.offset(s, side * 3.8),
                self.route.offset(s + 4.0, side * 3.8),
            );
            if lateral_clear(self, a, s, 3.0) {
                self.push_static(Shape::Segment { a, b }, [0.0, 0.15], Material::Kerb);
            }
            s += 4.0;
        }
        // Parked cars in 6 m slots at 2.9 m.
        let mut s = rng.random_range(0.0..6.0);
        while s < length {
            if rng.random::<f64>() < profile.parked_car_prob {
                let p = self.route.at(s);
                let centre = self.route.offset(s, side * rng.random_range(2.7..3.1));
                if lateral_clear(self, centre, s, 2.5) {
                    let half =
                        Vector2::new(rng.random_range(2.0..2.4), rng.random_range(0.85..0.95));
                    let yaw = p.heading + rng.random_range(-0.05..0.05);
                    self.push_static(
                        Shape::Rect { centre, half, yaw },
                        [0.15, rng.random_range(1.4..1.8)],
                        Material::Car,
                    );
                }
            }
            s += 6.0;
        }
        let place =
            |w: &mut World,
             spacing: [f64; 2],
             lateral: [f64; 2],
             rng: &mut ChaCha8Rng,
             f: &mut dyn FnMut(&mut World, Vector2<f64>, &mut ChaCha8Rng)| {
                let mut s = range(rng, spacing) * rng.random::<f64>();
                while s < length {
                    let q = w.route.offset(s, side * range(rng, lateral));
                    if lateral_clear(w, q, s, 3.0) {
                        f(w, q, rng);
                    }
                    s += range(rng, spacing);
                }
            };
        place(
            self,
            profile.pole_spacing_m,
            [4.3, 4.8],
            rng,
            &mut |w, q, rng| {
                let h = rng.random_range(3.5..8.0);
                w.push_static(
                    Shape::Circle {
                        centre: q,
                        radius: 0.08,
                    },
                    [0.0, h],
                    Material::Pole,
                );
            },
        );
        place(
            self,
            profile.tree_spacing_m,
            [4.8, 6.5],
            rng,
            &mut |w, q, rng| {
                let trunk = rng.random_range(2.0..3.5);
                w.push_static(
                    Shape::Circle {
                        centre: q,
                        radius: 0.2,
                    },
                    [0.0, trunk],
                    Material::Trunk,
                );
                let crown = rng.random_range(1.2..2.5);
                w.push_static(
                    Shape::Circle {
                        centre: q,
                        radius: crown,
                    },
                    [trunk * 0.7, trunk + 2.0 * crown],
                    Material::Foliage,
                );
            },
        );
        place(
            self,
            profile.bush_spacing_m,
            [5.0, 7.0],
            rng,
            &mut |w, q, rng| {
                let r = rng.random_range(0.4..1.2);
                w.push_static(
                    Shape::Circle {
                        centre: q,
                        radius: r,
                    },
                    [0.0, rng.random_range(0.6..1.5)],
                    Material::Bush,
                );
            },
        );
    }

    /// Moving cars (oncoming lane), cyclists (bike lane), pedestrians (walking along and crossing).
    fn add_traffic(&mut self, profile: &Profile, duration_s: f64, rng: &mut ChaCha8Rng) {
        let length = self.route.length_m();
        let count = |per_100m: f64, rng: &mut ChaCha8Rng| {
            let mean = per_100m * length / 100.0;
            (mean + rng.random_range(-0.5..0.5) * mean.sqrt())
                .round()
                .max(0.0) as usize
        };
        let along = |rng: &mut ChaCha8Rng, speed: [f64; 2], lateral: f64, oncoming: bool| {
            let v = rng.random_range(speed[0]..speed[1]);
            let s0 = rng.random_range(0.0..length + if oncoming { v * duration_s } else { 0.0 });
            Motion::AlongRoute {
                s0,
                speed_mps: if oncoming { -v } else { v },
                lateral_m: lateral,
            }
        };
        for _ in 0..count(profile.moving_cars_per_100m, rng) {
            let motion = along(rng, [5.0, 12.0], 3.3, true);
            let half = Vector2::new(rng.random_range(2.0..2.4), 0.9);
            let shape = Shape::Rect {
                centre: Vector2::zeros(),
                half,
                yaw: 0.0,
            };
            self.objects.push(Object {
                shape,
                z_min: 0.15,
                z_max: 1.6,
                material: Material::Car,
                motion,
                scatterers: Vec::new(),
            });
        }
        for _ in 0..count(profile.cyclists_per_100m, rng) {
            let oncoming = rng.random::<bool>();
            let motion = along(rng, [2.5, 6.0], if oncoming { 2.2 } else { -2.2 }, oncoming);
            let shape = Shape::Rect {
                centre: Vector2::zeros(),
                half: Vector2::new(0.9, 0.3),
                yaw: 0.0,
            };
            self.objects.push(Object {
                shape,
                z_min: 0.0,
                z_max: 1.8,
                material: Material::Cyclist,
                motion,
                scatterers: Vec::new(),
            });
        }
        for _ in 0..count(profile.pedestrians_per_100m, rng) {
            let shape = Shape::Circle {
                centre: Vector2::zeros(),
                radius: 0.3,
            };
            let motion = if rng.random::<f64>() < 0.7 {
                let side = if rng.random::<bool>() { 5.2 } else { -5.2 };
                let oncoming = rng.random::<bool>();
                along(rng, [0.8, 1.6], side, oncoming)
            } else {
                // Crossing the road somewhere, at some time.
                let s = rng.random_range(0.0..length);
                let p = self.route.at(s);
                let normal = Vector2::new(-p.heading.sin(), p.heading.cos());
                let dir = if rng.random::<bool>() { 1.0 } else { -1.0 };
                let speed = rng.random_range(0.8..1.6);
                let t0 = rng.random_range(0.0..duration_s.max(1.0));
                let start = self.route.offset(s, -dir * 6.0);
                Motion::Line {
                    start,
                    velocity: dir * speed * normal,
                    t0,
                    t1: t0 + 12.0 / speed,
                }
            };
            self.objects.push(Object {
                shape,
                z_min: 0.0,
                z_max: rng.random_range(1.5..1.9),
                material: Material::Pedestrian,
                motion,
                scatterers: Vec::new(),
            });
        }
    }

    /// Every object present at time `t`, placed, with velocity.
    pub fn at_time(&self, t: f64) -> Vec<Placed<'_>> {
        self.objects
            .iter()
            .filter_map(|o| self.place(o, t))
            .collect()
    }

    fn place<'a>(&self, o: &'a Object, t: f64) -> Option<Placed<'a>> {
        let (shape, velocity) = match o.motion {
            Motion::Static => (o.shape, Vector2::zeros()),
            Motion::AlongRoute {
                s0,
                speed_mps,
                lateral_m,
            } => {
                let s = s0 + speed_mps * t;
                if s < 0.0 || s > self.route.length_m() {
                    return None;
                }
                let p = self.route.at(s);
                let centre = self.route.offset(s, lateral_m);
                let heading = if speed_mps < 0.0 {
                    p.heading + std::f64::consts::PI
                } else {
                    p.heading
                };
                let velocity = speed_mps.abs() * Vector2::new(heading.cos(), heading.sin());
                (moved(o.shape, centre, heading), velocity)
            }
            Motion::Line {
                start,
                velocity,
                t0,
                t1,
            } => {
                if t < t0 || t > t1 {
                    return None;
                }
                let centre = start + (t - t0) * velocity;
                (
                    moved(o.shape, centre, velocity.y.atan2(velocity.x)),
                    velocity,
                )
            }
        };
        let (centre, radius) = shape.bounds();
        Some(Placed {
            scatterers: &o.scatterers,
            shape,
            centre,
            radius,
            z_min: o.z_min,
            z_max: o.z_max,
            material: o.material,
            velocity,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::route::ROUTE_STEP_M;
    use rand::SeedableRng;

    #[test]
    fn ray_hits_nearest_face_of_a_rect() {
        let rect = Shape::Rect {
            centre: Vector2::new(10.0, 0.0),
            half: Vector2::new(2.0, 1.0),
            yaw: 0.0,
        };
        let t = rect
            .intersect(Vector2::zeros(), Vector2::new(1.0, 0.0))
            .unwrap();
        assert!((t - 8.0).abs() < 1e-9, "{t}");
        assert!(
            rect.intersect(Vector2::zeros(), Vector2::new(-1.0, 0.0))
                .is_none()
        );
        let circle = Shape::Circle {
            centre: Vector2::new(0.0, 5.0),
            radius: 1.0,
        };
        assert!(
            (circle
                .intersect(Vector2::zeros(), Vector2::new(0.0, 1.0))
                .unwrap()
                - 4.0)
                .abs()
                < 1e-9
        );
    }

    #[test]
    fn route_is_continuous_and_long_enough() {
        let profile = Profile::preset(super::super::profile::ProfileName::VodLike);
        let route = Route::generate(&profile, 500.0, &mut ChaCha8Rng::seed_from_u64(3));
        assert!(route.length_m() >= 500.0);
        for w in route.points.windows(2) {
            assert!(((w[1].pos - w[0].pos).norm() - ROUTE_STEP_M).abs() < 1e-3);
        }
    }
}
