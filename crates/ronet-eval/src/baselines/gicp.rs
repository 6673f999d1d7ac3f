//! Generalized ICP (Segal, Hähnel & Thrun 2009): per-point covariances from neighbours, regularised
//! plane-to-plane, plus an optional anisotropic sensor-noise term for radar (range noise along the
//! ray, angular noise across it, as in APD-GICP).

use nalgebra::{Matrix3, Vector3};
use ronet_data::geometry::{Pose, rotation};
use serde::{Deserialize, Serialize};

use super::BaselineError;
use super::cloud::{Cloud, regularise};
use super::icp::{IterationConfig, Solution, gauss_newton};
use super::solver::point_jacobian;
use ronet_data::geometry::transform_point;

/// GICP parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GicpConfig {
    pub iteration: IterationConfig,
    pub covariance_neighbors: usize,
    /// Eigenvalue floor relative to the largest eigenvalue.
    pub epsilon: f64,
    /// Replace each covariance's shape by the plane (ε, 1, 1) as in the original GICP, instead of
    /// keeping the measured shape with its eigenvalues floored.
    pub plane_to_plane: bool,
    /// Add the radar's measurement noise to each point's covariance.
    pub sensor_noise: bool,
    pub range_noise_m: f64,
    pub angle_noise_deg: f64,
}

/// Anisotropic radar noise of a point: `σ_r²` along the ray, `(r·σ_θ)²` across it.
pub fn sensor_covariance(
    p: &Vector3<f64>,
    range_noise_m: f64,
    angle_noise_deg: f64,
) -> Matrix3<f64> {
    let r = p.norm().max(1e-3);
    let u = p / r;
    let along = u * u.transpose();
    let across = Matrix3::identity() - along;
    along * range_noise_m.powi(2) + across * (r * angle_noise_deg.to_radians()).powi(2)
}

fn covariances(cloud: &Cloud, cfg: &GicpConfig) -> Vec<Matrix3<f64>> {
    let plane = cloud.scan_plane();
    cloud
        .local_covariances(cfg.covariance_neighbors)
        .into_iter()
        .zip(&cloud.points)
        .map(|((_, c), p)| {
            let mut cov = if cfg.plane_to_plane {
                // The plane shape at unit size, as in the original GICP (Segal et al. 2009:
                // diag(ε, 1, 1) m²). Scaled by the neighbourhood's size it gave dense clusters (in
                // sparse radar often vehicles and clutter) most of the weight, and a step that
                // started short stayed short (docs/doppler-real.md: RadarScenes radar2, from 0.7×
                // the true step GICP ended at 0.70× where po2po recovered to 0.93×).
                regularise(&c, cfg.epsilon, 1e-6, true, plane.as_ref())
            } else {
                regularise(&c, cfg.epsilon, 1e-4, false, plane.as_ref())
            };
            if cfg.sensor_noise {
                cov += sensor_covariance(p, cfg.range_noise_m, cfg.angle_noise_deg);
            }
            cov
        })
        .collect()
}

/// `target_from_source` minimising `Σ ρ(dᵀ (C_q + R C_p Rᵀ)⁻¹ d)`, `d = T p − q`.
pub fn gicp(
    source: &Cloud,
    target: &Cloud,
    guess: &Pose,
    cfg: &GicpConfig,
) -> Result<Solution, BaselineError> {
    let cs = covariances(source, cfg);
    let ct = covariances(target, cfg);
    let it = &cfg.iteration;
    let max_d2 = it.max_correspondence_m.powi(2);
    gauss_newton(guess, it, |t, ne| {
        let r = rotation(t);
        let mut found = 0;
        for (p, c_p) in source.points.iter().zip(&cs) {
            let pt = transform_point(t, p);
            let Some((j, d2)) = target.nearest(&pt) else {
                continue;
            };
            if d2 > max_d2 {
                continue;
            }
            let d = pt - target.points[j];
            let Some(m) = (ct[j] + r * c_p * r.transpose()).try_inverse() else {
                continue;
            };
            // The kernel acts on the Euclidean residual, as in ICP: Mahalanobis distances of
            // plane-shaped covariances say little about whether a pair is an outlier.
            let w = it.kernel.weight(d2, it.kernel_scale_m);
            ne.add3(&point_jacobian(&pt), &d, &(m * w));
            found += 1;
        }
        found
    })
}
