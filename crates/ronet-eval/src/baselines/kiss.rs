//! A KISS-ICP-style pipeline (Vizzo et al., RA-L 2023), adapted to sparse radar: constant-velocity
//! prediction, a voxel-hash local map of recent frames, an adaptive correspondence threshold from the
//! history of model deviations, point-to-point ICP against the map with a Geman–McClure kernel, and
//! no second down-sampling of the (already sparse) scan.
//!
//! As in KISS-ICP, a point's correspondence is the nearest map point in the 27 voxels around it,
//! looked up in the voxel hash itself (no search structure built per frame); a voxel takes a new
//! point only while it holds fewer than `max_points_per_voxel` and none closer than
//! `voxel_m / √max_points_per_voxel`; scan points beyond `max_range_m` are left out, and map voxels
//! whose first point is farther than that from the current pose are dropped.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use nalgebra::{Matrix3, Vector3};
use ronet_data::geometry::{Pose, inverse, rotation, rotation_angle, translation};
use serde::{Deserialize, Serialize};

use super::BaselineError;
use super::cloud::Cloud;
use super::doppler::VelocityConfig;
use super::icp::{IterationConfig, Kernel, Solution, gauss_newton};
use super::solver::{Jacobian3, Unobservable, skew};
use ronet_data::geometry::transform_point;

/// KISS parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KissConfig {
    pub voxel_m: f64,
    pub max_points_per_voxel: usize,
    /// Map points farther than this from the current pose are dropped.
    pub max_range_m: f64,
    /// Threshold before enough motion has been seen, and the motion that counts as "enough".
    pub initial_threshold_m: f64,
    pub min_motion_m: f64,
    pub max_iterations: usize,
    pub convergence_m: f64,
    /// A registration with fewer correspondences fails (the frame then takes the prediction).
    pub min_correspondences: usize,
}

/// `kiss-doppler` parameters: KISS's, the ego-velocity estimate's, and the sensor's noise levels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KissDopplerConfig {
    pub kiss: KissConfig,
    pub velocity: VelocityConfig,
    /// σ of a point's position (m): the scale of the geometric residuals against the Doppler term,
    /// and the floor of the adaptive threshold.
    pub position_noise_m: f64,
    /// σ of a radial velocity as the Doppler term counts it (m/s): its weight, relative to
    /// `position_noise_m`. The raw noise of a radar's v_r is ~0.1 m/s, but what a frame's points
    /// share (scan timing, mounting angle, multipath) makes the ego velocity far less certain than
    /// that over √N points. Estimates of either level from a sequence's own residuals do worse
    /// than the constants (docs/doppler-real.md).
    pub velocity_noise_mps: f64,
    /// A point whose v_r misses the one the ego velocity implies by more than this (m/s) is
    /// moving, and is neither registered nor mapped.
    pub moving_threshold_mps: f64,
}

/// What kiss-doppler keeps of a frame's velocity: the ego velocity, its information
/// `Σ r̂ r̂ᵀ / σ_v²` over the static points, and the frame's time.
#[derive(Debug, Clone, Copy)]
pub struct FrameVelocity {
    pub velocity: Vector3<f64>,
    pub information: Matrix3<f64>,
    pub time_s: f64,
}

/// The static points of a frame (`|v_r + r̂ · v| ≤ moving_threshold_mps`) and the velocity's
/// information `Σ r̂ r̂ᵀ / σ_v²` over them.
pub fn static_points(
    points: &[Vector3<f64>],
    v_r: &[f64],
    velocity: &Vector3<f64>,
    cfg: &KissDopplerConfig,
) -> (Vec<Vector3<f64>>, Matrix3<f64>) {
    let mut kept = Vec::with_capacity(points.len());
    let mut information = Matrix3::zeros();
    for (p, v) in points.iter().zip(v_r) {
        let dir = p / p.norm().max(1e-6);
        if (v + dir.dot(velocity)).abs() <= cfg.moving_threshold_mps {
            kept.push(*p);
            information += dir * dir.transpose();
        }
    }
    (kept, information / cfg.velocity_noise_mps.powi(2))
}

/// The step's translation from two frames' velocities (`doppler_translation` over the real dt) with
/// its information relative to a point correspondence of noise `position_noise_m`:
/// `cov(d) = dt²/4 · (I_k⁻¹ + R I_{k+1}⁻¹ Rᵀ)`, each `I` kept invertible (a 2-D sensor has no
/// information along its normal), then `σ_p² · cov⁻¹`.
pub fn doppler_step_between(
    previous: &FrameVelocity,
    current: &FrameVelocity,
    previous_from_current: &Matrix3<f64>,
    cfg: &KissDopplerConfig,
) -> Option<DopplerStep> {
    let dt = current.time_s - previous.time_s;
    let inv = |i: &Matrix3<f64>| (i + Matrix3::identity() * 1e-6).try_inverse();
    let (a, b) = (inv(&previous.information)?, inv(&current.information)?);
    let r = previous_from_current;
    let cov = (a + r * b * r.transpose()) * (dt * dt / 4.0);
    let information = cov.try_inverse()? * cfg.position_noise_m.powi(2);
    let translation =
        super::doppler::doppler_translation(&previous.velocity, &current.velocity, r, dt);
    (translation
        .iter()
        .chain(information.iter())
        .all(|v| v.is_finite())
        && dt > 0.0)
        .then_some(DopplerStep {
            translation,
            information,
            min_threshold_m: cfg.position_noise_m,
        })
}

/// A measured translation of the step to the next frame (`previous_from_current`, in the previous
/// frame's coordinates) and its information matrix in units of one point correspondence (KISS's
/// point residuals have unit weight), for kiss-doppler.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DopplerStep {
    pub translation: Vector3<f64>,
    pub information: Matrix3<f64>,
    /// The adaptive threshold never goes below this (the sensor's position noise).
    pub min_threshold_m: f64,
}

type Key = (i64, i64, i64);

/// A multiply–rotate hash of the three voxel indices (the default SipHash costs more than the
/// distance computations of a lookup).
#[derive(Debug, Default, Clone, Copy)]
struct VoxelHasher(u64);

impl Hasher for VoxelHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.write_u64(u64::from(*b));
        }
    }

    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(21) ^ v).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }

    fn write_i64(&mut self, v: i64) {
        self.write_u64(v as u64);
    }
}

/// Voxel hash map of points in the odometry frame.
#[derive(Debug, Default)]
struct VoxelMap {
    voxels: HashMap<Key, Vec<Vector3<f64>>, BuildHasherDefault<VoxelHasher>>,
}

impl VoxelMap {
    fn key(p: &Vector3<f64>, voxel: f64) -> Key {
        (
            (p.x / voxel).floor() as i64,
            (p.y / voxel).floor() as i64,
            (p.z / voxel).floor() as i64,
        )
    }

    fn add(&mut self, points: impl Iterator<Item = Vector3<f64>>, cfg: &KissConfig) {
        let spacing = cfg.voxel_m / (cfg.max_points_per_voxel.max(1) as f64).sqrt();
        let min_d2 = spacing * spacing;
        for p in points {
            let v = self.voxels.entry(Self::key(&p, cfg.voxel_m)).or_default();
            if v.len() < cfg.max_points_per_voxel
                && v.iter().all(|q| (q - p).norm_squared() >= min_d2)
            {
                v.push(p);
            }
        }
    }

    /// The map point nearest to `q` in the 3 × 3 × 3 voxels around it, with its squared distance.
    fn nearest(&self, q: &Vector3<f64>, voxel: f64) -> Option<(Vector3<f64>, f64)> {
        let (x, y, z) = Self::key(q, voxel);
        let mut best: Option<(Vector3<f64>, f64)> = None;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(points) = self.voxels.get(&(x + dx, y + dy, z + dz)) else {
                        continue;
                    };
                    for p in points {
                        let d2 = (p - q).norm_squared();
                        if best.is_none_or(|(_, b)| d2 < b) {
                            best = Some((*p, d2));
                        }
                    }
                }
            }
        }
        best
    }

    fn remove_far(&mut self, origin: &Vector3<f64>, max_range: f64) {
        self.voxels.retain(|_, pts| {
            pts.first()
                .is_some_and(|p| (p - origin).norm() <= max_range)
        });
    }
}

/// KISS's adaptive threshold: 3σ of the deviation between predicted and estimated motion.
#[derive(Debug, Default)]
struct AdaptiveThreshold {
    sum_sq: f64,
    samples: usize,
}

impl AdaptiveThreshold {
    fn update(&mut self, model_deviation: &Pose, max_range: f64, min_motion: f64) {
        let theta = rotation_angle(model_deviation);
        let dt = translation(model_deviation).norm();
        let err = 2.0 * max_range * (theta / 2.0).sin() + dt;
        if dt > min_motion || self.samples > 0 {
            self.sum_sq += err * err;
            self.samples += 1;
        }
    }

    /// 3σ, or `initial` before any sample; never below `floor` (kiss-doppler: the sensor's position
    /// noise; 0 for plain KISS).
    fn value(&self, initial: f64, floor: f64) -> f64 {
        let value = if self.samples == 0 {
            initial
        } else {
            3.0 * (self.sum_sq / self.samples as f64).sqrt()
        };
        value.max(floor)
    }
}

/// The KISS-ICP odometer: consumes frames, returns each frame's pose in the first frame.
#[derive(Debug)]
pub struct Kiss {
    cfg: KissConfig,
    map: VoxelMap,
    threshold: AdaptiveThreshold,
    poses: Vec<Pose>,
    /// The time of each of `poses`, in seconds.
    times: Vec<f64>,
}

impl Kiss {
    pub fn new(cfg: KissConfig) -> Kiss {
        Kiss {
            cfg,
            map: VoxelMap::default(),
            threshold: AdaptiveThreshold::default(),
            poses: Vec::new(),
            times: Vec::new(),
        }
    }

    /// The constant-velocity step to the frame at `time_s` (`previous_from_current`: the last
    /// step scaled to the time since the last frame; the identity before two frames).
    pub fn predicted_step(&self, time_s: f64) -> Pose {
        let n = self.poses.len();
        if n >= 2 {
            let factor = (time_s - self.times[n - 1]) / (self.times[n - 1] - self.times[n - 2]);
            super::scale_step(&(inverse(&self.poses[n - 2]) * self.poses[n - 1]), factor)
        } else {
            Pose::identity()
        }
    }

    /// The last pose and the prediction of the one at `time_s`: the constant-velocity step, with
    /// its translation replaced by the Doppler one where given.
    fn predict(&self, time_s: f64, doppler: Option<&DopplerStep>) -> (Pose, Pose) {
        let mut step = self.predicted_step(time_s);
        if let Some(d) = doppler {
            step.fixed_view_mut::<3, 1>(0, 3).copy_from(&d.translation);
        }
        let last = self.poses.last().copied().unwrap_or_else(Pose::identity);
        (last, last * step)
    }

    /// Adds a frame at `pose` and returns the step from the previous one (None for the first).
    fn accept(&mut self, frame: &Cloud, time_s: f64, pose: Pose, last: Pose) -> Option<Pose> {
        let max_range = self.cfg.max_range_m;
        self.map.add(
            frame
                .points
                .iter()
                .filter(|p| p.norm() <= max_range)
                .map(|p| transform_point(&pose, p)),
            &self.cfg,
        );
        self.map
            .remove_far(&translation(&pose), self.cfg.max_range_m);
        self.poses.push(pose);
        self.times.push(time_s);
        (self.poses.len() > 1).then(|| inverse(&pose) * last)
    }

    /// Registers a frame (radar coordinates) taken at `time_s` against the local map and returns
    /// `target_from_source` for the step from the previous frame (None for the first).
    pub fn push(&mut self, frame: &Cloud, time_s: f64) -> Result<Option<Solution>, BaselineError> {
        self.push_guided(frame, time_s, None)
    }

    /// [`Self::push`] with a measured translation of the step (kiss-doppler): it replaces the
    /// constant-velocity one in the prediction and pulls the registration with its information.
    pub fn push_guided(
        &mut self,
        frame: &Cloud,
        time_s: f64,
        doppler: Option<&DopplerStep>,
    ) -> Result<Option<Solution>, BaselineError> {
        let (last, prediction) = self.predict(time_s, doppler);
        if self.poses.is_empty() || self.map.voxels.is_empty() {
            return Ok(self
                .accept(frame, time_s, prediction, last)
                .map(|pose| Solution {
                    pose,
                    unobservable: Unobservable::default(),
                }));
        }
        let cfg = &self.cfg;
        let floor = doppler.map_or(0.0, |d| d.min_threshold_m);
        let sigma = self.threshold.value(cfg.initial_threshold_m, floor);
        let (map, voxel) = (&self.map, cfg.voxel_m);
        let points: Vec<Vector3<f64>> = frame
            .points
            .iter()
            .filter(|p| p.norm() <= cfg.max_range_m)
            .copied()
            .collect();
        let it = IterationConfig {
            max_iterations: cfg.max_iterations,
            max_correspondence_m: 3.0 * sigma,
            convergence_translation_m: cfg.convergence_m,
            convergence_rotation_deg: f64::INFINITY,
            min_correspondences: cfg.min_correspondences,
            kernel: Kernel::GemanMcclure,
            kernel_scale_m: sigma / 3.0,
        };
        let max_d2 = it.max_correspondence_m.powi(2);
        let solved = gauss_newton(&prediction, &it, |t, ne| {
            let mut found = 0;
            for p in &points {
                let pt = transform_point(t, p);
                let Some((q, d2)) = map.nearest(&pt, voxel).filter(|&(_, d2)| d2 <= max_d2) else {
                    continue;
                };
                let w = it.kernel.weight(d2, it.kernel_scale_m);
                ne.add_point(&pt, &(pt - q), w);
                found += 1;
            }
            if let Some(d) = doppler {
                // The step's translation in the last frame, R_lastᵀ (t − t_last), against the
                // measured one; the pose's translation moves as t' = t + ω × t + v.
                let r_last_t = rotation(&last).transpose();
                let tt = translation(t);
                let residual = r_last_t * (tt - translation(&last)) - d.translation;
                let mut jac = Jacobian3::zeros();
                jac.fixed_view_mut::<3, 3>(0, 0)
                    .copy_from(&(r_last_t * -skew(&tt)));
                jac.fixed_view_mut::<3, 3>(0, 3).copy_from(&r_last_t);
                ne.add3(&jac, &residual, &d.information);
            }
            found
        })?;
        let estimate = solved.pose;
        super::check_step(&(inverse(&estimate) * last))?;
        self.threshold.update(
            &(inverse(&prediction) * estimate),
            cfg.max_range_m,
            cfg.min_motion_m,
        );
        Ok(self
            .accept(frame, time_s, estimate, last)
            .map(|pose| Solution {
                pose,
                unobservable: solved.unobservable,
            }))
    }

    /// Keeps going after a frame that could not be registered: the prediction stands in for its pose.
    pub fn push_prediction(
        &mut self,
        frame: &Cloud,
        time_s: f64,
        doppler: Option<&DopplerStep>,
    ) -> Option<Pose> {
        let (last, prediction) = self.predict(time_s, doppler);
        self.accept(frame, time_s, prediction, last)
    }
}
