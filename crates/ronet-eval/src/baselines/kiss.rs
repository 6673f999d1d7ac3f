//! A KISS-ICP-style pipeline (Vizzo et al., RA-L 2023), adapted to sparse radar: constant-velocity
//! prediction, a voxel-hash local map of recent frames, an adaptive correspondence threshold from the
//! history of model deviations, point-to-point ICP against the map with a Geman–McClure kernel, and
//! no second down-sampling of the (already sparse) scan.

use std::collections::HashMap;

use nalgebra::Vector3;
use ronet_data::geometry::{Pose, inverse, rotation_angle, translation};
use serde::{Deserialize, Serialize};

use super::cloud::Cloud;
use super::icp::{IterationConfig, Kernel, Solution, gauss_newton};
use super::solver::Unobservable;
use super::{BaselineError, transform};

/// KISS parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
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
}

impl Default for KissConfig {
    fn default() -> Self {
        Self {
            voxel_m: 1.0,
            max_points_per_voxel: 20,
            max_range_m: 100.0,
            initial_threshold_m: 2.0,
            min_motion_m: 0.1,
            max_iterations: 50,
            convergence_m: 1e-4,
        }
    }
}

type Key = (i64, i64, i64);

/// Voxel hash map of points in the odometry frame.
#[derive(Debug, Default)]
struct VoxelMap {
    voxels: HashMap<Key, Vec<Vector3<f64>>>,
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
        for p in points {
            let v = self.voxels.entry(Self::key(&p, cfg.voxel_m)).or_default();
            if v.len() < cfg.max_points_per_voxel {
                v.push(p);
            }
        }
    }

    fn remove_far(&mut self, origin: &Vector3<f64>, max_range: f64) {
        self.voxels.retain(|_, pts| {
            pts.first()
                .is_some_and(|p| (p - origin).norm() <= max_range)
        });
    }

    fn points(&self) -> Vec<Vector3<f64>> {
        let mut keys: Vec<&Key> = self.voxels.keys().collect();
        keys.sort_unstable(); // deterministic order
        keys.into_iter()
            .flat_map(|k| self.voxels[k].iter().copied())
            .collect()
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

    fn value(&self, initial: f64) -> f64 {
        if self.samples == 0 {
            initial
        } else {
            3.0 * (self.sum_sq / self.samples as f64).sqrt()
        }
    }
}

/// The KISS-ICP odometer: consumes frames, returns each frame's pose in the first frame.
#[derive(Debug, Default)]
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
            ..Kiss::default()
        }
    }

    /// The last pose and the constant-velocity prediction of the one at `time_s` (the last step
    /// scaled to the time since the last frame).
    fn predict(&self, time_s: f64) -> (Pose, Pose) {
        let n = self.poses.len();
        let velocity = if n >= 2 {
            let factor = (time_s - self.times[n - 1]) / (self.times[n - 1] - self.times[n - 2]);
            super::scale_step(&(inverse(&self.poses[n - 2]) * self.poses[n - 1]), factor)
        } else {
            Pose::identity()
        };
        let last = self.poses.last().copied().unwrap_or_else(Pose::identity);
        (last, last * velocity)
    }

    /// Adds a frame at `pose` and returns the step from the previous one (None for the first).
    fn accept(&mut self, frame: &Cloud, time_s: f64, pose: Pose, last: Pose) -> Option<Pose> {
        self.map
            .add(frame.points.iter().map(|p| transform(&pose, p)), &self.cfg);
        self.map
            .remove_far(&translation(&pose), self.cfg.max_range_m);
        self.poses.push(pose);
        self.times.push(time_s);
        (self.poses.len() > 1).then(|| inverse(&pose) * last)
    }

    /// Registers a frame (radar coordinates) taken at `time_s` against the local map and returns
    /// `target_from_source` for the step from the previous frame (None for the first).
    pub fn push(&mut self, frame: &Cloud, time_s: f64) -> Result<Option<Solution>, BaselineError> {
        let (last, prediction) = self.predict(time_s);
        if self.poses.is_empty() || self.map.voxels.is_empty() {
            return Ok(self
                .accept(frame, time_s, prediction, last)
                .map(|pose| Solution {
                    pose,
                    unobservable: Unobservable::default(),
                }));
        }
        let cfg = &self.cfg;
        let sigma = self.threshold.value(cfg.initial_threshold_m);
        let map = Cloud::new(self.map.points());
        let it = IterationConfig {
            max_iterations: cfg.max_iterations,
            max_correspondence_m: 3.0 * sigma,
            convergence_translation_m: cfg.convergence_m,
            convergence_rotation_deg: f64::INFINITY,
            min_correspondences: 6,
            kernel: Kernel::GemanMcclure,
            kernel_scale_m: sigma / 3.0,
        };
        let max_d2 = it.max_correspondence_m.powi(2);
        let solved = gauss_newton(&prediction, &it, |t, ne| {
            let mut found = 0;
            for (pt, j, d2) in map.matches(&frame.points, t, max_d2) {
                let w = it.kernel.weight(d2, it.kernel_scale_m);
                ne.add_point(&pt, &(pt - map.points[j]), w);
                found += 1;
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
    pub fn push_prediction(&mut self, frame: &Cloud, time_s: f64) -> Option<Pose> {
        let (last, prediction) = self.predict(time_s);
        self.accept(frame, time_s, prediction, last)
    }
}
