//! ICP, point-to-point and point-to-plane, frame to frame (Besl & McKay 1992; Chen & Medioni 1992),
//! solved by damped Gauss–Newton on SE(3) with an optional robust kernel.

use nalgebra::Vector3;
use ronet_data::geometry::Pose;
use serde::{Deserialize, Serialize};

use super::BaselineError;
use super::cloud::{Cloud, sorted_eigen};
use super::solver::{NormalEquations, Unobservable, exp_se3, point_jacobian};

/// Robust kernel on the residual norm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kernel {
    None,
    /// Quadratic within the scale, linear beyond.
    Huber,
    /// `w = (k / (k + r²))²` as in KISS-ICP: outliers fade out smoothly.
    GemanMcclure,
}

impl Kernel {
    /// IRLS weight of a residual with squared norm `r2` for kernel scale `k` (metres).
    pub fn weight(self, r2: f64, k: f64) -> f64 {
        match self {
            Kernel::None => 1.0,
            Kernel::Huber => {
                let r = r2.sqrt();
                if r <= k { 1.0 } else { k / r }
            }
            Kernel::GemanMcclure => {
                let k2 = k * k;
                (k2 / (k2 + r2)).powi(2)
            }
        }
    }
}

/// Shared iteration settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IterationConfig {
    pub max_iterations: usize,
    /// Pairs farther apart than this (after applying the current estimate) are not used.
    pub max_correspondence_m: f64,
    /// Stop when an increment is smaller than both.
    pub convergence_translation_m: f64,
    pub convergence_rotation_deg: f64,
    /// Fewer usable correspondences than this is a failure.
    pub min_correspondences: usize,
    pub kernel: Kernel,
    pub kernel_scale_m: f64,
}

/// A registration's result: the pose, and which directions the scans could not determine (left at
/// the guess; empty when every direction was observable).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solution {
    pub pose: Pose,
    pub unobservable: Unobservable,
}

/// Iterates `accumulate` (which fills the normal equations at the current estimate and returns the
/// number of correspondences) until the increment is small; the unobservable directions are those
/// of the last iteration.
pub fn gauss_newton(
    guess: &Pose,
    cfg: &IterationConfig,
    mut accumulate: impl FnMut(&Pose, &mut NormalEquations) -> usize,
) -> Result<Solution, BaselineError> {
    let mut t = *guess;
    let mut unobservable = Unobservable::default();
    for _ in 0..cfg.max_iterations {
        let mut ne = NormalEquations::default();
        let found = accumulate(&t, &mut ne);
        if found < cfg.min_correspondences {
            return Err(BaselineError::TooFewCorrespondences {
                found,
                needed: cfg.min_correspondences,
            });
        }
        let (delta, axes) = ne.step(1e-4);
        unobservable = axes;
        if !delta.iter().all(|v| v.is_finite()) {
            return Err(BaselineError::NotFinite);
        }
        t = exp_se3(&delta) * t;
        let rot = Vector3::new(delta[0], delta[1], delta[2])
            .norm()
            .to_degrees();
        let trans = Vector3::new(delta[3], delta[4], delta[5]).norm();
        if rot < cfg.convergence_rotation_deg && trans < cfg.convergence_translation_m {
            break;
        }
    }
    Ok(Solution {
        pose: t,
        unobservable,
    })
}

/// Point-to-point parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Po2poConfig {
    pub iteration: IterationConfig,
}

/// `target_from_source` minimising `Σ ρ(‖T p − q‖²)` over nearest-neighbour pairs.
pub fn icp_point_to_point(
    source: &Cloud,
    target: &Cloud,
    guess: &Pose,
    cfg: &Po2poConfig,
) -> Result<Solution, BaselineError> {
    let it = &cfg.iteration;
    let max_d2 = it.max_correspondence_m.powi(2);
    gauss_newton(guess, it, |t, ne| {
        let mut found = 0;
        for (pt, j, d2) in target.matches(&source.points, t, max_d2) {
            let r = pt - target.points[j];
            let w = it.kernel.weight(d2, it.kernel_scale_m);
            ne.add_point(&pt, &r, w);
            found += 1;
        }
        found
    })
}

/// Point-to-plane parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Po2plConfig {
    pub iteration: IterationConfig,
    /// Neighbours for a target normal.
    pub normal_neighbors: usize,
    /// A neighbourhood is a plane when its smallest eigenvalue is below this fraction of the middle one;
    /// other points (lines, blobs: common in sparse radar) fall back to a point-to-point residual.
    pub planarity_ratio: f64,
}

/// Unit normals of the points whose neighbourhood is planar (`None` elsewhere). In a planar scan
/// (a 2-D sensor, [`Cloud::scan_plane`]) every neighbourhood is flat along the scan's normal, and
/// such normals would leave the motion within the plane unobservable: there a normal is the
/// in-plane normal of a neighbourhood that is a line in the plane (point-to-line, as 2-D ICP).
pub fn normals(cloud: &Cloud, k: usize, planarity_ratio: f64) -> Vec<Option<Vector3<f64>>> {
    let planar_scan = cloud.scan_plane().is_some();
    cloud
        .local_covariances(k)
        .into_iter()
        .map(|(_, c)| {
            if cloud.len() < 3 {
                return None;
            }
            let (values, vectors) = sorted_eigen(&c);
            if planar_scan {
                // values[0] ≈ 0 along the scan normal; the line's normal is the middle one.
                return (values[2] > 1e-9 && values[1] < planarity_ratio * values[2])
                    .then(|| vectors.column(1).into_owned());
            }
            (values[1] > 1e-9 && values[0] < planarity_ratio * values[1])
                .then(|| vectors.column(0).into_owned())
        })
        .collect()
}

/// `target_from_source` minimising `Σ ρ((n_q · (T p − q))²)`, point-to-point where `q` has no normal.
pub fn icp_point_to_plane(
    source: &Cloud,
    target: &Cloud,
    guess: &Pose,
    cfg: &Po2plConfig,
) -> Result<Solution, BaselineError> {
    let normals = normals(target, cfg.normal_neighbors, cfg.planarity_ratio);
    let it = &cfg.iteration;
    let max_d2 = it.max_correspondence_m.powi(2);
    gauss_newton(guess, it, |t, ne| {
        let mut found = 0;
        for (pt, j, d2) in target.matches(&source.points, t, max_d2) {
            let r = pt - target.points[j];
            let jac = point_jacobian(&pt);
            match normals[j] {
                Some(n) => {
                    let rn = n.dot(&r);
                    let w = it.kernel.weight(rn * rn, it.kernel_scale_m);
                    ne.add1(&(jac.transpose() * n), rn, w);
                }
                None => {
                    let w = it.kernel.weight(d2, it.kernel_scale_m);
                    ne.add3(&jac, &r, &(nalgebra::Matrix3::identity() * w));
                }
            }
            found += 1;
        }
        found
    })
}
