//! Doppler ego-velocity (Kellner et al. 2013): static points satisfy `v_r = −r̂ · v` for the radar's
//! velocity `v`; 3-point RANSAC finds the static majority, least squares refines on its inliers, and
//! a zero-velocity test catches standstill. `doppler` integrates it with the rotation from ICP;
//! `doppler-icp` is ICP with the Doppler translation as prior and initial guess.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ronet_data::geometry::{Pose, inverse, rotation, translation};
use serde::{Deserialize, Serialize};

use super::BaselineError;
use super::cloud::Cloud;
use super::icp::{Po2poConfig, Solution, gauss_newton, icp_point_to_point};
use super::solver::skew;

/// Ego-velocity estimation parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VelocityConfig {
    pub ransac_iterations: usize,
    /// |v_r + r̂·v| below this is a static inlier.
    pub inlier_threshold_mps: f64,
    pub min_inliers: usize,
    /// Median |v_r| below this means standing still.
    pub zero_velocity_mps: f64,
    pub seed: u64,
}

fn solve_velocity(dirs: &[Vector3<f64>], v_r: &[f64], idx: &[usize]) -> Option<Vector3<f64>> {
    let a = DMatrix::from_fn(idx.len(), 3, |i, j| -dirs[idx[i]][j]);
    let b = DVector::from_iterator(idx.len(), idx.iter().map(|&i| v_r[i]));
    let x = a.svd(true, true).solve(&b, 1e-9).ok()?;
    let v = Vector3::new(x[0], x[1], x[2]);
    v.iter().all(|c| c.is_finite()).then_some(v)
}

/// The radar's velocity (radar frame, m/s) from one frame's points and raw radial velocities.
pub fn ego_velocity(
    points: &[Vector3<f64>],
    v_r: &[f64],
    cfg: &VelocityConfig,
    frame: u64,
) -> Result<Vector3<f64>, BaselineError> {
    let n = points.len();
    if n < 3 {
        return Err(BaselineError::TooFewPoints {
            source_points: n,
            target_points: n,
            needed: 3,
        });
    }
    let mut abs: Vec<f64> = v_r.iter().map(|v| v.abs()).collect();
    abs.sort_by(f64::total_cmp);
    if abs[n / 2] < cfg.zero_velocity_mps {
        return Ok(Vector3::zeros());
    }
    let dirs: Vec<Vector3<f64>> = points.iter().map(|p| p / p.norm().max(1e-6)).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ frame.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let inliers_of = |v: &Vector3<f64>| -> Vec<usize> {
        (0..n)
            .filter(|&i| (v_r[i] + dirs[i].dot(v)).abs() < cfg.inlier_threshold_mps)
            .collect()
    };
    let mut best: Vec<usize> = Vec::new();
    for _ in 0..cfg.ransac_iterations {
        let s = [
            rng.random_range(0..n),
            rng.random_range(0..n),
            rng.random_range(0..n),
        ];
        if s[0] == s[1] || s[1] == s[2] || s[0] == s[2] {
            continue;
        }
        let Some(v) = solve_velocity(&dirs, v_r, &s) else {
            continue;
        };
        let inliers = inliers_of(&v);
        if inliers.len() > best.len() {
            best = inliers;
        }
    }
    if best.len() < cfg.min_inliers.max(3) {
        return Err(BaselineError::TooFewCorrespondences {
            found: best.len(),
            needed: cfg.min_inliers.max(3),
        });
    }
    let v = solve_velocity(&dirs, v_r, &best).ok_or(BaselineError::NotFinite)?;
    // One more round on the refined model's inliers.
    let refined = inliers_of(&v);
    if refined.len() >= cfg.min_inliers.max(3) {
        solve_velocity(&dirs, v_r, &refined).ok_or(BaselineError::NotFinite)
    } else {
        Ok(v)
    }
}

/// `doppler` parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DopplerConfig {
    pub velocity: VelocityConfig,
    /// The rotation comes from point-to-point ICP with these settings.
    pub icp: Po2poConfig,
}

/// `k_from_k+1` translation from the velocities of both frames: `d = dt · (v_k + R v_{k+1}) / 2`.
pub fn doppler_translation(
    v_k: &Vector3<f64>,
    v_next: &Vector3<f64>,
    k_from_next: &Matrix3<f64>,
    dt: f64,
) -> Vector3<f64> {
    dt * 0.5 * (v_k + k_from_next * v_next)
}

/// `target_from_source` from a rotation (of `target_from_source`) and the Doppler translation.
pub fn compose(target_from_source_rotation: &Matrix3<f64>, d: &Vector3<f64>) -> Pose {
    let mut k_from_next = Pose::identity();
    k_from_next
        .fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&target_from_source_rotation.transpose());
    k_from_next.fixed_view_mut::<3, 1>(0, 3).copy_from(d);
    inverse(&k_from_next)
}

/// `doppler`: rotation from ICP, translation from the two frames' Doppler velocities integrated
/// over the `dt` seconds between the scans.
pub fn doppler_step(
    source: &Cloud,
    target: &Cloud,
    v_k: &Vector3<f64>,
    v_next: &Vector3<f64>,
    guess: &Pose,
    dt: f64,
    cfg: &DopplerConfig,
) -> Result<Solution, BaselineError> {
    let icp = icp_point_to_point(source, target, guess, &cfg.icp)?;
    let r = rotation(&icp.pose);
    let d = doppler_translation(v_k, v_next, &r.transpose(), dt);
    // The translation is measured; only the rotation's directions can be unobservable.
    Ok(Solution {
        pose: compose(&r, &d),
        unobservable: icp.unobservable.rotation_only(),
    })
}

/// `doppler-icp` parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DopplerIcpConfig {
    pub velocity: VelocityConfig,
    pub icp: Po2poConfig,
    /// Weight of the Doppler translation prior, in units of one point correspondence per m².
    pub prior_weight: f64,
}

/// ICP started from, and pulled towards, the Doppler translation over the `dt` seconds between
/// the scans.
pub fn doppler_icp_step(
    source: &Cloud,
    target: &Cloud,
    v_k: &Vector3<f64>,
    v_next: &Vector3<f64>,
    guess: &Pose,
    dt: f64,
    cfg: &DopplerIcpConfig,
) -> Result<Solution, BaselineError> {
    let r = rotation(guess);
    let prior = compose(&r, &doppler_translation(v_k, v_next, &r.transpose(), dt));
    let t_prior = translation(&prior);
    let it = &cfg.icp.iteration;
    let max_d2 = it.max_correspondence_m.powi(2);
    gauss_newton(&prior, it, |t, ne| {
        let mut found = 0;
        for (pt, j, d2) in target.matches(&source.points, t, max_d2) {
            let w = it.kernel.weight(d2, it.kernel_scale_m);
            ne.add_point(&pt, &(pt - target.points[j]), w);
            found += 1;
        }
        // The translation of T moves as t' = t + ω × t + v under the increment.
        let tt = translation(t);
        let mut jac = super::solver::Jacobian3::zeros();
        jac.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-skew(&tt)));
        jac.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&Matrix3::identity());
        ne.add3(
            &jac,
            &(tt - t_prior),
            &(Matrix3::identity() * cfg.prior_weight),
        );
        found
    })
}
