//! Normal Distributions Transform, point-to-distribution (Biber & Straßer 2003; Magnusson 2009):
//! the target becomes voxel Gaussians; the source is scored against the Gaussians of the 2 x 2 x 2
//! voxels nearest to each point. The NDT score `Σ −exp(−m/2)`, `m = xᵀ Σ⁻¹ x`, is maximised by iteratively
//! reweighted Gauss–Newton (weight `exp(−m/2)` on the Mahalanobis residual), which has the same
//! stationary points.

use std::collections::HashMap;

use nalgebra::{Matrix3, Vector3};
use ronet_data::geometry::Pose;
use serde::{Deserialize, Serialize};

use super::BaselineError;
use super::cloud::{Cloud, mean_covariance, regularise};
use super::icp::{IterationConfig, Solution, gauss_newton};
use super::solver::point_jacobian;
use ronet_data::geometry::transform_point;

/// NDT parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NdtConfig {
    pub iteration: IterationConfig,
    /// Edge of a voxel (m): large, because radar is sparse.
    pub voxel_m: f64,
    /// Voxels with fewer points carry no Gaussian.
    pub min_points_per_voxel: usize,
    /// Eigenvalue floor relative to the largest, and absolute (m²).
    pub eigenvalue_ratio: f64,
    pub eigenvalue_min_m2: f64,
    /// The target is the last this many scans, each moved into the latest one's frame by the
    /// estimated steps (a sliding-window submap, as radar NDT odometry uses it); 1 is frame to
    /// frame.
    pub submap_scans: usize,
}

type Key = (i64, i64, i64);

fn key(p: &Vector3<f64>, voxel: f64) -> Key {
    (
        (p.x / voxel).floor() as i64,
        (p.y / voxel).floor() as i64,
        (p.z / voxel).floor() as i64,
    )
}

/// The target's voxel Gaussians: (mean, inverse covariance) per occupied voxel.
pub fn voxel_gaussians(
    points: &[Vector3<f64>],
    cfg: &NdtConfig,
) -> HashMap<Key, (Vector3<f64>, Matrix3<f64>)> {
    let mut cells: HashMap<Key, Vec<Vector3<f64>>> = HashMap::new();
    for p in points {
        cells.entry(key(p, cfg.voxel_m)).or_default().push(*p);
    }
    cells
        .into_iter()
        .filter(|(_, pts)| pts.len() >= cfg.min_points_per_voxel)
        .filter_map(|(k, pts)| {
            let (mean, cov) = mean_covariance(pts.iter());
            let cov = regularise(
                &cov,
                cfg.eigenvalue_ratio,
                cfg.eigenvalue_min_m2,
                false,
                None,
            );
            cov.try_inverse().map(|inv| (k, (mean, inv)))
        })
        .collect()
}

/// `target_from_source` maximising the NDT score of the source in the target's voxel Gaussians.
/// The target is plain points: NDT needs no neighbour search in it, so a submap of many scans is
/// not put into a k-d tree each frame.
pub fn ndt(
    source: &Cloud,
    target: &[Vector3<f64>],
    guess: &Pose,
    cfg: &NdtConfig,
) -> Result<Solution, BaselineError> {
    let grid = voxel_gaussians(target, cfg);
    if grid.is_empty() {
        return Err(BaselineError::TooFewPoints {
            source_points: source.len(),
            target_points: target.len(),
            needed: cfg.min_points_per_voxel,
        });
    }
    let it = &cfg.iteration;
    let max_d2 = it.max_correspondence_m.powi(2);
    gauss_newton(guess, it, |t, ne| {
        let mut found = 0;
        for p in &source.points {
            let pt = transform_point(t, p);
            // The 2 x 2 x 2 block of voxels nearest to the point (Magnusson's neighbourhood).
            let base = key(&pt, cfg.voxel_m);
            let side = |c: f64, k: i64| {
                if c / cfg.voxel_m - k as f64 >= 0.5 {
                    1
                } else {
                    -1
                }
            };
            let step = (side(pt.x, base.0), side(pt.y, base.1), side(pt.z, base.2));
            let mut used = false;
            for corner in 0..8 {
                let k = (
                    base.0 + if corner & 1 != 0 { step.0 } else { 0 },
                    base.1 + if corner & 2 != 0 { step.1 } else { 0 },
                    base.2 + if corner & 4 != 0 { step.2 } else { 0 },
                );
                let Some((mean, inv)) = grid.get(&k) else {
                    continue;
                };
                let x = pt - mean;
                if x.norm_squared() > max_d2 {
                    continue;
                }
                let m = (x.transpose() * inv * x)[0];
                let w = (-0.5 * m).exp();
                if w < 1e-6 {
                    continue;
                }
                ne.add3(&point_jacobian(&pt), &x, &(inv * w));
                used = true;
            }
            found += usize::from(used);
        }
        found
    })
}
