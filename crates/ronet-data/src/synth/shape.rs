//! What the world is made of: surface materials (their RCS and scattering) and 2-D shapes the
//! sensor's rays are cast against.

use nalgebra::Vector2;

/// What a surface is made of: sets its RCS and how it scatters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Material {
    Facade,
    Car,
    Pole,
    Trunk,
    Foliage,
    Bush,
    Kerb,
    Pedestrian,
    Cyclist,
}

impl Material {
    /// (mean RCS in dBsm, spread) of one detection off this surface.
    pub fn rcs_dbsm(self) -> (f64, f64) {
        match self {
            Material::Facade => (-18.0, 9.0),
            Material::Car => (-3.0, 7.0),
            Material::Pole => (-11.0, 5.0),
            Material::Trunk => (-19.0, 5.0),
            Material::Foliage => (-31.0, 7.0),
            Material::Bush => (-29.0, 7.0),
            Material::Kerb => (-35.0, 5.0),
            Material::Pedestrian => (-16.0, 4.0),
            Material::Cyclist => (-13.0, 4.0),
        }
    }

    /// Mean number of fixed scattering centres per metre of outline (times the profile's
    /// `scatterer_density_scale`). Thin objects carry dense centres so a pole still gives a point or
    /// two; smooth panels (kerbs, car doors) few.
    pub fn scatterers_per_m(self) -> f64 {
        match self {
            Material::Facade => 2.0,
            Material::Car => 2.5,
            Material::Pole => 8.0,
            Material::Trunk => 4.0,
            Material::Foliage | Material::Bush => 1.0,
            Material::Kerb => 0.3,
            Material::Pedestrian => 5.0,
            Material::Cyclist => 4.0,
        }
    }

    /// Probability that a ray passes through.
    pub fn transmission(self) -> f64 {
        match self {
            Material::Foliage => 0.55,
            Material::Bush => 0.35,
            // The radar sees past road users: a bicycle is mostly air, a pedestrian is narrow against
            // the beam, and returns come from under and around cars (multipath below the chassis).
            Material::Cyclist => 0.6,
            Material::Pedestrian => 0.5,
            Material::Car => 0.25,
            _ => 0.0,
        }
    }

    /// True for road users (candidates for multipath ghosts).
    pub fn is_road_user(self) -> bool {
        matches!(
            self,
            Material::Car | Material::Pedestrian | Material::Cyclist
        )
    }
}

/// A 2D footprint extruded between two heights.
#[derive(Debug, Clone, Copy)]
pub enum Shape {
    Segment {
        a: Vector2<f64>,
        b: Vector2<f64>,
    },
    Circle {
        centre: Vector2<f64>,
        radius: f64,
    },
    /// An oriented rectangle: centre, half length/width, yaw.
    Rect {
        centre: Vector2<f64>,
        half: Vector2<f64>,
        yaw: f64,
    },
}

impl Shape {
    pub(crate) fn bounds(&self) -> (Vector2<f64>, f64) {
        match *self {
            Shape::Segment { a, b } => (0.5 * (a + b), 0.5 * (b - a).norm()),
            Shape::Circle { centre, radius } => (centre, radius),
            Shape::Rect { centre, half, .. } => (centre, half.norm()),
        }
    }

    /// Length of the outline that carries scatterers (the segment, the circumference, the perimeter).
    pub fn perimeter(&self) -> f64 {
        match *self {
            Shape::Segment { a, b } => (b - a).norm(),
            Shape::Circle { radius, .. } => std::f64::consts::TAU * radius,
            Shape::Rect { half, .. } => 4.0 * (half.x + half.y),
        }
    }

    /// The outline point at arc length `u` (from `a` for segments, from angle 0 for circles, from the
    /// front-left corner counter-clockwise for rectangles, in the shape's current pose).
    pub fn point_at(&self, u: f64) -> Vector2<f64> {
        match *self {
            Shape::Segment { a, b } => a + (b - a).normalize() * u,
            Shape::Circle { centre, radius } => {
                centre + radius * Vector2::new((u / radius).cos(), (u / radius).sin())
            }
            Shape::Rect { centre, half, yaw } => {
                let corners = [
                    (half.x, half.y),
                    (-half.x, half.y),
                    (-half.x, -half.y),
                    (half.x, -half.y),
                ];
                let mut rest = u.rem_euclid(self.perimeter());
                let mut local = Vector2::new(half.x, half.y);
                for i in 0..4 {
                    let (a, b) = (corners[i], corners[(i + 1) % 4]);
                    let (a, b) = (Vector2::new(a.0, a.1), Vector2::new(b.0, b.1));
                    let len = (b - a).norm();
                    if rest <= len {
                        local = a + (b - a) * (rest / len);
                        break;
                    }
                    rest -= len;
                }
                let (c, s) = (yaw.cos(), yaw.sin());
                centre + Vector2::new(c * local.x - s * local.y, s * local.x + c * local.y)
            }
        }
    }

    /// Range along the unit ray `origin + t·dir` to the first hit with t > 0.
    pub fn intersect(&self, origin: Vector2<f64>, dir: Vector2<f64>) -> Option<f64> {
        match *self {
            Shape::Segment { a, b } => ray_segment(origin, dir, a, b),
            Shape::Circle { centre, radius } => {
                let oc = origin - centre;
                let b = oc.dot(&dir);
                let disc = b * b - (oc.norm_squared() - radius * radius);
                if disc < 0.0 {
                    return None;
                }
                let t = -b - disc.sqrt();
                (t > 0.0).then_some(t)
            }
            Shape::Rect { centre, half, yaw } => {
                let (c, s) = (yaw.cos(), yaw.sin());
                let corner = |u: f64, v: f64| centre + Vector2::new(c * u - s * v, s * u + c * v);
                let k = [
                    corner(half.x, half.y),
                    corner(-half.x, half.y),
                    corner(-half.x, -half.y),
                    corner(half.x, -half.y),
                ];
                (0..4)
                    .filter_map(|i| ray_segment(origin, dir, k[i], k[(i + 1) % 4]))
                    .reduce(f64::min)
            }
        }
    }
}

fn ray_segment(o: Vector2<f64>, d: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>) -> Option<f64> {
    let e = b - a;
    let denom = d.x * e.y - d.y * e.x;
    if denom.abs() < 1e-12 {
        return None;
    }
    let ao = a - o;
    let t = (ao.x * e.y - ao.y * e.x) / denom;
    let u = (ao.x * d.y - ao.y * d.x) / denom;
    (t > 0.0 && (0.0..=1.0).contains(&u)).then_some(t)
}

/// `shape` moved to `centre` (turned to `yaw`, for a rectangle).
pub(crate) fn moved(shape: Shape, centre: Vector2<f64>, yaw: f64) -> Shape {
    match shape {
        Shape::Circle { radius, .. } => Shape::Circle { centre, radius },
        Shape::Rect { half, .. } => Shape::Rect { centre, half, yaw },
        Shape::Segment { .. } => shape,
    }
}
