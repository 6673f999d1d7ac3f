//! Classical radar odometry baselines on the same frames, preprocessing and metric as the network
//! (docs/architecture.md §5.3): ICP point-to-point and point-to-plane, GICP, NDT (the paper's Table
//! I rows), a KISS-ICP-style scan-to-map pipeline, Doppler ego-velocity, and Doppler-aided ICP.
//!
//! Frame-to-frame methods start from a constant-velocity guess (the previous step). A frame that
//! cannot be registered (too few points or correspondences, an empty frame) keeps the
//! constant-velocity guess for that step; every such fallback is counted and reported, never NaN.

pub mod cloud;
pub mod config;
pub mod doppler;
pub mod gicp;
pub mod icp;
pub mod kiss;
pub mod method;
pub mod ndt;
pub mod odometer;
pub mod solver;

use ronet_data::geometry::Pose;

pub use config::{BaselineConfig, InputConfig, mean_step};
pub use method::Method;
pub use odometer::{Classical, RadarFrame, odometer, scale_step};

/// Why one registration failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BaselineError {
    #[error("too few points (source {source_points}, target {target_points}; need {needed})")]
    TooFewPoints {
        source_points: usize,
        target_points: usize,
        needed: usize,
    },
    #[error("too few correspondences ({found}; need {needed})")]
    TooFewCorrespondences { found: usize, needed: usize },
    #[error("the solution is not finite")]
    NotFinite,
    #[error(
        "implausible step of {step_m:.2} m / {step_deg:.1} deg (limit {limit_m} m / {limit_deg} deg)"
    )]
    ImplausibleStep {
        step_m: f64,
        step_deg: f64,
        limit_m: f64,
        limit_deg: f64,
    },
}

/// The largest motion accepted between consecutive radar frames is the one a sequence may have
/// (~40 m/s at 13 Hz, or a spin): a larger registration result is a divergence and falls back to
/// the constant-velocity guess, so one bad frame cannot fling the trajectory away through the
/// velocity model.
pub use ronet_data::sequence::{MAX_STEP_DEG, MAX_STEP_M};

/// Rejects steps beyond [`MAX_STEP_M`] / [`MAX_STEP_DEG`].
pub fn check_step(t: &Pose) -> Result<(), BaselineError> {
    let step_m = ronet_data::geometry::translation(t).norm();
    let step_deg = ronet_data::geometry::rotation_angle(t).to_degrees();
    if !(step_m.is_finite() && step_deg.is_finite()) {
        return Err(BaselineError::NotFinite);
    }
    if step_m > MAX_STEP_M || step_deg > MAX_STEP_DEG {
        return Err(BaselineError::ImplausibleStep {
            step_m,
            step_deg,
            limit_m: MAX_STEP_M,
            limit_deg: MAX_STEP_DEG,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn sequence(steps: &[Pose]) -> ronet_data::Sequence {
        let mut poses = vec![Pose::identity()];
        for step in steps {
            // poses[k+1] = poses[k] · inv(T_k) for T_k = radar_{k+1}_from_radar_k.
            let next = poses.last().unwrap() * ronet_data::geometry::inverse(step);
            poses.push(next);
        }
        ronet_data::Sequence {
            name: "s".into(),
            split: ronet_data::Split::Train,
            fields: Vec::new(),
            frames: Vec::new(),
            poses,
        }
    }

    /// `max_iterations = 0`, `kernel_scale_m = nan` (which silently gave the
    /// zero-motion result), `max_correspondence_m = -1` and `max_points = 0` were accepted.
    #[test]
    fn baseline_values_out_of_range_are_refused_naming_file_and_key() {
        let shipped =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/baselines.toml");
        assert_eq!(
            BaselineConfig::read(&shipped).unwrap(),
            BaselineConfig::default()
        );
        let text = BaselineConfig::default().to_toml();
        let dir = tempfile::tempdir().unwrap();
        for (from, to, key) in [
            (
                "max_iterations = 20",
                "max_iterations = 0",
                "icp_po2po.iteration.max_iterations",
            ),
            (
                "kernel_scale_m = 0.3",
                "kernel_scale_m = nan",
                "icp_po2po.iteration.kernel_scale_m",
            ),
            (
                "max_correspondence_m = 1.5",
                "max_correspondence_m = -1.0",
                "icp_po2po.iteration.max_correspondence_m",
            ),
            ("max_points = 256", "max_points = 0", "input.max_points"),
            (
                "prior_weight = 400.0",
                "prior_weight = -1.0",
                "doppler_icp.prior_weight",
            ),
        ] {
            let bad = text.replacen(from, to, 1);
            assert_ne!(bad, text, "{from}");
            let path = dir.path().join("b.toml");
            std::fs::write(&path, bad).unwrap();
            let err = BaselineConfig::read(&path).unwrap_err().to_string();
            assert!(err.contains("b.toml") && err.contains(key), "{key}: {err}");
        }
    }

    #[test]
    fn mean_step_averages_translation_and_rotation() {
        let a = ronet_data::geometry::pose_from_ypr(Vector3::new(1.0, 0.0, 0.0), 0.02, 0.0, 0.0);
        let b = ronet_data::geometry::pose_from_ypr(Vector3::new(3.0, 0.2, 0.0), 0.04, 0.0, 0.0);
        let mean = mean_step(&[sequence(&[a, b])]).unwrap();
        let t = ronet_data::geometry::translation(&mean);
        assert!((t - Vector3::new(2.0, 0.1, 0.0)).norm() < 1e-9, "{t}");
        let yaw = ronet_data::geometry::rotation_angle(&mean);
        assert!((yaw - 0.03).abs() < 1e-9, "{yaw}");
        assert!(mean_step(&[]).is_none());
        // A rotation orthonormal only to ~1e-7 (as printed in a pose file) still gives a finite mean.
        let mut c = ronet_data::geometry::pose_from_ypr(Vector3::zeros(), 0.0, 0.0, 0.0);
        c[(0, 0)] += 2e-7;
        c[(1, 1)] += 2e-7;
        c[(2, 2)] += 2e-7;
        let mean = mean_step(&[sequence(&[c, c])]).unwrap();
        assert!(mean.iter().all(|v| v.is_finite()), "{mean}");
    }

    /// The defaults are the shipped file; a file with one key changes that key and nothing else;
    /// an unknown key in a partial file is still refused, naming the file and the key.
    #[test]
    fn a_parameter_file_changes_only_its_keys_over_the_shipped_defaults() {
        let defaults = BaselineConfig::default();
        assert_eq!(
            defaults.input.max_points,
            ronet_data::preprocess::DEFAULT_POINTS
        );
        assert_eq!(
            toml::from_str::<BaselineConfig>(&defaults.to_toml()).unwrap(),
            defaults
        );
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mine.toml");
        std::fs::write(&path, "[gicp.iteration]\nmax_iterations = 7\n").unwrap();
        let mine = BaselineConfig::read(&path).unwrap();
        let mut want = defaults.clone();
        want.gicp.iteration.max_iterations = 7;
        assert_eq!(mine, want);
        std::fs::write(&path, "[gicp]\nmax_iteration = 7\n").unwrap();
        let err = BaselineConfig::read(&path).unwrap_err().to_string();
        assert!(
            err.contains("mine.toml") && err.contains("max_iteration"),
            "{err}"
        );
    }
}
