//! The methods' parameters (`configs/baselines.toml`): one table per method, defaults for what a
//! file leaves out, every value range-checked naming the file and the key.

use nalgebra::Vector3;
use ronet_data::geometry::Pose;
use ronet_data::ranges::{Ranges, key};
use ronet_data::toml_merge::merge;
use serde::{Deserialize, Serialize};

use super::doppler::{DopplerConfig, DopplerIcpConfig, VelocityConfig};
use super::gicp::GicpConfig;
use super::icp::{IterationConfig, Po2plConfig, Po2poConfig};
use super::kiss::{KissConfig, KissDopplerConfig};
use super::method::Method;
use super::ndt::NdtConfig;

/// What the methods see of each frame: the crop of the network's preprocessing, then at most
/// `max_points` points by farthest point sampling (no padding: duplicates would double-weight points).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputConfig {
    pub max_points: usize,
}

/// Every method's parameters, one table per method. The defaults are `configs/baselines.toml`,
/// embedded: the one place they are written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaselineConfig {
    pub input: InputConfig,
    pub icp_po2po: Po2poConfig,
    pub icp_po2pl: Po2plConfig,
    pub gicp: GicpConfig,
    pub ndt: NdtConfig,
    pub kiss: KissConfig,
    pub doppler: DopplerConfig,
    pub doppler_icp: DopplerIcpConfig,
    pub kiss_doppler: KissDopplerConfig,
    /// The step `constant-velocity` repeats: the mean step of the data's training split, filled in
    /// by the runner ([`mean_step`]); not a parameter.
    #[serde(skip)]
    pub mean_step: Option<Pose>,
}

const DEFAULTS_TOML: &str = include_str!("../../../../configs/baselines.toml");

fn defaults_table() -> toml::Table {
    toml::from_str(DEFAULTS_TOML).expect("configs/baselines.toml is valid TOML (tested)")
}

impl BaselineConfig {
    /// The seed of `method`'s RANSAC (its ego velocity's `velocity.seed`); `None` for the methods
    /// whose result does not depend on a seed.
    pub fn seed_of(&self, method: Method) -> Option<u64> {
        match method {
            Method::Doppler => Some(self.doppler.velocity.seed),
            Method::DopplerIcp => Some(self.doppler_icp.velocity.seed),
            Method::KissDoppler => Some(self.kiss_doppler.velocity.seed),
            _ => None,
        }
    }

    /// The same parameters with every RANSAC seed moved on by `offset` (run `offset` of
    /// `ronet-eval --seeds`).
    pub fn with_seed_offset(&self, offset: u64) -> BaselineConfig {
        let mut config = self.clone();
        for velocity in [
            &mut config.doppler.velocity,
            &mut config.doppler_icp.velocity,
            &mut config.kiss_doppler.velocity,
        ] {
            velocity.seed = velocity.seed.wrapping_add(offset);
        }
        config
    }
}

impl Default for BaselineConfig {
    /// `configs/baselines.toml`.
    fn default() -> Self {
        BaselineConfig::deserialize(toml::Value::Table(defaults_table()))
            .expect("configs/baselines.toml sets every key (tested)")
    }
}

/// The mean relative pose over every pair of `sequences`: mean translation, and the rotation whose
/// axis-angle vector is the mean of the pairs' (exact enough for the small steps between frames).
pub fn mean_step(sequences: &[ronet_data::Sequence]) -> Option<Pose> {
    let (mut t, mut w, mut n) = (Vector3::zeros(), Vector3::zeros(), 0usize);
    for seq in sequences {
        for k in 0..seq.poses.len().saturating_sub(1) {
            let step = seq.target(k);
            t += ronet_data::geometry::translation(&step);
            // Project first: a pose read from a file is orthonormal only to its printed digits,
            // and the log of a slightly non-orthonormal matrix can be NaN.
            let r =
                crate::trajectory::nearest_rotation(&step.fixed_view::<3, 3>(0, 0).into_owned());
            w += r.scaled_axis();
            n += 1;
        }
    }
    (n > 0).then(|| {
        let (t, w) = (t / n as f64, w / n as f64);
        let mut pose = Pose::identity();
        pose.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(nalgebra::Rotation3::new(w).matrix());
        pose.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
        pose
    })
}

impl IterationConfig {
    fn check_ranges(&self, prefix: &str, r: &mut Ranges) {
        let k = |name| key(prefix, name);
        r.at_least(&k("max_iterations"), self.max_iterations, 1);
        r.positive(&k("max_correspondence_m"), self.max_correspondence_m);
        r.non_negative(
            &k("convergence_translation_m"),
            self.convergence_translation_m,
        );
        r.non_negative(
            &k("convergence_rotation_deg"),
            self.convergence_rotation_deg,
        );
        // A rigid motion needs three points; fewer is no estimate at all.
        r.at_least(&k("min_correspondences"), self.min_correspondences, 3);
        r.positive(&k("kernel_scale_m"), self.kernel_scale_m);
    }
}

impl KissConfig {
    fn check_ranges(&self, prefix: &str, r: &mut Ranges) {
        let k = |name| key(prefix, name);
        r.positive(&k("voxel_m"), self.voxel_m);
        r.at_least(&k("max_points_per_voxel"), self.max_points_per_voxel, 1);
        r.positive(&k("max_range_m"), self.max_range_m);
        r.positive(&k("initial_threshold_m"), self.initial_threshold_m);
        r.non_negative(&k("min_motion_m"), self.min_motion_m);
        r.at_least(&k("max_iterations"), self.max_iterations, 1);
        r.non_negative(&k("convergence_m"), self.convergence_m);
        r.at_least(&k("min_correspondences"), self.min_correspondences, 3);
    }
}

impl VelocityConfig {
    fn check_ranges(&self, prefix: &str, r: &mut Ranges) {
        let k = |name| key(prefix, name);
        r.at_least(&k("ransac_iterations"), self.ransac_iterations, 1);
        r.positive(&k("inlier_threshold_mps"), self.inlier_threshold_mps);
        // Three radial velocities determine a 3-D velocity.
        r.at_least(&k("min_inliers"), self.min_inliers, 3);
        r.non_negative(&k("zero_velocity_mps"), self.zero_velocity_mps);
    }
}

impl BaselineConfig {
    /// With `constant-velocity`'s step: the [`mean_step`] of the training sequences.
    pub fn with_mean_step_of(mut self, training: &[ronet_data::Sequence]) -> BaselineConfig {
        self.mean_step = mean_step(training);
        self
    }

    /// A parameter file: its keys merged over the shipped defaults (a file needs only the keys it
    /// changes), then every value range-checked; errors name the file and the key.
    pub fn read(path: &std::path::Path) -> crate::Result<BaselineConfig> {
        let text = std::fs::read_to_string(path).map_err(|e| crate::EvalError::Io {
            path: path.to_owned(),
            error: e,
        })?;
        let malformed = |message: String| crate::EvalError::MalformedProtocol {
            path: path.to_owned(),
            message,
        };
        let over: toml::Table = toml::from_str(&text).map_err(|e| malformed(e.to_string()))?;
        let mut table = defaults_table();
        merge(&mut table, &over);
        let config = BaselineConfig::deserialize(toml::Value::Table(table))
            .map_err(|e| malformed(e.to_string()))?;
        config.check_ranges().map_err(malformed)?;
        Ok(config)
    }

    /// Every numeric key in its range: e.g. `kernel_scale_m = nan` silently
    /// gave the zero-motion result, `max_iterations = 0` no estimate.
    pub fn check_ranges(&self) -> Result<(), String> {
        let mut r = Ranges::new();
        r.at_least("input.max_points", self.input.max_points, 3);
        self.icp_po2po
            .iteration
            .check_ranges("icp_po2po.iteration", &mut r);
        let po2pl = &self.icp_po2pl;
        po2pl.iteration.check_ranges("icp_po2pl.iteration", &mut r);
        r.at_least("icp_po2pl.normal_neighbors", po2pl.normal_neighbors, 3);
        r.within(
            "icp_po2pl.planarity_ratio",
            po2pl.planarity_ratio,
            0.0,
            1.0,
            true,
        );
        let gicp = &self.gicp;
        gicp.iteration.check_ranges("gicp.iteration", &mut r);
        r.at_least("gicp.covariance_neighbors", gicp.covariance_neighbors, 3);
        r.above_zero_up_to("gicp.epsilon", gicp.epsilon, 1.0);
        r.non_negative("gicp.range_noise_m", gicp.range_noise_m);
        r.non_negative("gicp.angle_noise_deg", gicp.angle_noise_deg);
        let ndt = &self.ndt;
        ndt.iteration.check_ranges("ndt.iteration", &mut r);
        r.positive("ndt.voxel_m", ndt.voxel_m);
        r.at_least("ndt.min_points_per_voxel", ndt.min_points_per_voxel, 3);
        r.within(
            "ndt.eigenvalue_ratio",
            ndt.eigenvalue_ratio,
            f64::MIN_POSITIVE,
            1.0,
            true,
        );
        r.positive("ndt.eigenvalue_min_m2", ndt.eigenvalue_min_m2);
        r.at_least("ndt.submap_scans", ndt.submap_scans, 1);
        self.kiss.check_ranges("kiss", &mut r);
        let kd = &self.kiss_doppler;
        kd.kiss.check_ranges("kiss_doppler.kiss", &mut r);
        kd.velocity.check_ranges("kiss_doppler.velocity", &mut r);
        r.positive("kiss_doppler.position_noise_m", kd.position_noise_m);
        r.positive("kiss_doppler.velocity_noise_mps", kd.velocity_noise_mps);
        r.positive("kiss_doppler.moving_threshold_mps", kd.moving_threshold_mps);
        let doppler = &self.doppler;
        doppler.velocity.check_ranges("doppler.velocity", &mut r);
        doppler
            .icp
            .iteration
            .check_ranges("doppler.icp.iteration", &mut r);
        let dicp = &self.doppler_icp;
        dicp.velocity.check_ranges("doppler_icp.velocity", &mut r);
        dicp.icp
            .iteration
            .check_ranges("doppler_icp.icp.iteration", &mut r);
        r.non_negative("doppler_icp.prior_weight", dicp.prior_weight);
        r.finish()
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("baseline config serialises")
    }
}
