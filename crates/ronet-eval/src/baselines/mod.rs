//! Classical radar odometry baselines on the same frames, preprocessing and metric as the network
//! (docs/architecture.md §5.3): ICP point-to-point and point-to-plane, GICP, NDT (the paper's Table
//! I rows), a KISS-ICP-style scan-to-map pipeline, Doppler ego-velocity, and Doppler-aided ICP.
//!
//! Frame-to-frame methods start from a constant-velocity guess (the previous step). A frame that
//! cannot be registered (too few points or correspondences, an empty frame) keeps the
//! constant-velocity guess for that step; every such fallback is counted and reported, never NaN.

pub mod cloud;
pub mod doppler;
pub mod gicp;
pub mod icp;
pub mod kiss;
pub mod ndt;
pub mod run;
pub mod solver;

use nalgebra::Vector3;
use ronet_data::geometry::Pose;
use ronet_data::ranges::{Ranges, key};
use serde::{Deserialize, Serialize};

use cloud::Cloud;
use doppler::{
    DopplerConfig, DopplerIcpConfig, VelocityConfig, doppler_icp_step, doppler_step, ego_velocity,
};
use gicp::{GicpConfig, gicp};
use icp::{
    IterationConfig, Po2plConfig, Po2poConfig, Solution, icp_point_to_plane, icp_point_to_point,
};
use kiss::{FrameVelocity, Kiss, KissConfig, KissDopplerConfig};
use ndt::{NdtConfig, ndt};
use solver::Unobservable;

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

/// The classical methods.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    IcpPo2po,
    IcpPo2pl,
    Gicp,
    Ndt,
    Kiss,
    Doppler,
    DopplerIcp,
    KissDoppler,
    /// Predictor without a sensor: identity every step.
    ZeroMotion,
    /// Predictor without a sensor: the mean step of the training split every step.
    ConstantVelocity,
}

impl Method {
    pub const ALL: [Method; 8] = [
        Method::IcpPo2po,
        Method::IcpPo2pl,
        Method::Gicp,
        Method::Ndt,
        Method::Kiss,
        Method::Doppler,
        Method::DopplerIcp,
        Method::KissDoppler,
    ];

    /// The sensorless predictors, the floor a learned model must beat.
    pub const PREDICTORS: [Method; 2] = [Method::ZeroMotion, Method::ConstantVelocity];

    pub fn name(self) -> &'static str {
        match self {
            Method::IcpPo2po => "icp-po2po",
            Method::IcpPo2pl => "icp-po2pl",
            Method::Gicp => "gicp",
            Method::Ndt => "ndt",
            Method::Kiss => "kiss",
            Method::Doppler => "doppler",
            Method::DopplerIcp => "doppler-icp",
            Method::KissDoppler => "kiss-doppler",
            Method::ZeroMotion => "zero-motion",
            Method::ConstantVelocity => "constant-velocity",
        }
    }

    /// Every name `--method` takes, comma-separated (the classical methods, the predictors, `all`).
    pub fn known_names() -> String {
        Method::ALL
            .iter()
            .chain(&Method::PREDICTORS)
            .map(|m| m.name())
            .chain(["all"])
            .collect::<Vec<_>>()
            .join(", ")
    }

    pub fn parse(name: &str) -> Option<Method> {
        Method::ALL
            .into_iter()
            .chain(Method::PREDICTORS)
            .find(|m| m.name() == name)
    }

    /// True for the methods that need radial velocities.
    pub fn needs_velocity(self) -> bool {
        matches!(
            self,
            Method::Doppler | Method::DopplerIcp | Method::KissDoppler
        )
    }
}

/// What the methods see of each frame: the crop of the network's preprocessing, then at most
/// `max_points` points by farthest point sampling (no padding: duplicates would double-weight points).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputConfig {
    pub max_points: usize,
}

impl Default for InputConfig {
    fn default() -> Self {
        Self {
            max_points: ronet_data::preprocess::DEFAULT_POINTS,
        }
    }
}

/// Every method's parameters: the `[baselines]` TOML section, one table per method.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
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

    pub fn read(path: &std::path::Path) -> crate::Result<BaselineConfig> {
        let text = std::fs::read_to_string(path).map_err(|e| crate::EvalError::Io {
            path: path.to_owned(),
            error: e,
        })?;
        let malformed = |message: String| crate::EvalError::MalformedProtocol {
            path: path.to_owned(),
            message,
        };
        let config: BaselineConfig = toml::from_str(&text).map_err(|e| malformed(e.to_string()))?;
        config.check_ranges().map_err(malformed)?;
        Ok(config)
    }

    /// Every numeric key in its range (issue 21 item 11): e.g. `kernel_scale_m = nan` silently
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
        r.within("gicp.epsilon", gicp.epsilon, f64::MIN_POSITIVE, 1.0, true);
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

/// One frame for the methods.
#[derive(Debug)]
pub struct RadarFrame {
    pub cloud: Cloud,
    /// Raw radial velocity per point, where the data has it.
    pub radial_velocity: Option<Vec<f64>>,
    /// When the scan was taken, in seconds: the constant-velocity guess and the Doppler
    /// integration use the real time between scans.
    pub time_s: f64,
}

/// `step` for an interval `factor` times as long: translation and rotation angle scaled (the
/// constant-velocity guess across a dropped scan). Unchanged within 1e-9 of 1, so nominal frame
/// times that differ only by rounding leave it bit-identical.
pub fn scale_step(step: &Pose, factor: f64) -> Pose {
    if (factor - 1.0).abs() <= 1e-9 || !factor.is_finite() {
        return *step;
    }
    let r = crate::trajectory::nearest_rotation(&step.fixed_view::<3, 3>(0, 0).into_owned());
    let mut out = Pose::identity();
    out.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(nalgebra::Rotation3::new(r.scaled_axis() * factor).matrix());
    out.fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&(ronet_data::geometry::translation(step) * factor));
    out
}

/// One step of an odometer: the motion from the previous frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub target_from_source: Pose,
    /// Set when the step could not be registered and is the constant-velocity guess.
    pub fallback: Option<BaselineError>,
    /// The directions the registration could not determine, kept from the guess.
    pub unobservable: Unobservable,
}

impl Step {
    fn registered(solution: Solution) -> Step {
        Step {
            target_from_source: solution.pose,
            fallback: None,
            unobservable: solution.unobservable,
        }
    }

    fn predicted(t: Pose) -> Step {
        Step {
            target_from_source: t,
            fallback: None,
            unobservable: Unobservable::default(),
        }
    }

    fn guessed(guess: Pose, why: BaselineError) -> Step {
        Step {
            target_from_source: guess,
            fallback: Some(why),
            unobservable: Unobservable::default(),
        }
    }
}

/// A classical method running over a sequence: frames in, `target_from_source` of each step out
/// (the learned model's streaming counterpart is `ronet_model::Odometer`).
pub trait BaselineOdometer {
    /// Consumes the next frame; returns the step from the previous frame (None for the first frame).
    fn push(&mut self, frame: RadarFrame) -> Option<Step>;
}

/// A registration function: (source, its velocity, target, its velocity, guess, seconds between
/// the two scans) → target_from_source; called only with at least 3 points on each side.
type RegisterFn<'a> = dyn Fn(
        &Cloud,
        Option<&Vector3<f64>>,
        &Cloud,
        Option<&Vector3<f64>>,
        &Pose,
        f64,
    ) -> Result<Solution, BaselineError>
    + 'a;

/// Frame-to-frame registration with a constant-velocity initial guess (and, for the Doppler
/// methods, each frame's ego velocity).
struct FrameToFrame<'a> {
    register: Box<RegisterFn<'a>>,
    velocity_config: Option<doppler::VelocityConfig>,
    previous: Option<RadarFrame>,
    previous_velocity: Option<Vector3<f64>>,
    /// The last registered step and the seconds it took (None before the first).
    last_step: Pose,
    last_dt: Option<f64>,
    frames: u64,
}

impl<'a> FrameToFrame<'a> {
    fn new(
        register: Box<RegisterFn<'a>>,
        velocity_config: Option<doppler::VelocityConfig>,
    ) -> Self {
        FrameToFrame {
            register,
            velocity_config,
            previous: None,
            previous_velocity: None,
            last_step: Pose::identity(),
            last_dt: None,
            frames: 0,
        }
    }
}

impl BaselineOdometer for FrameToFrame<'_> {
    fn push(&mut self, frame: RadarFrame) -> Option<Step> {
        let velocity = match (&self.velocity_config, &frame.radial_velocity) {
            (Some(cfg), Some(v_r)) => {
                Some(ego_velocity(&frame.cloud.points, v_r, cfg, self.frames))
            }
            _ => None,
        };
        self.frames += 1;
        let velocity_ok = velocity.as_ref().and_then(|v| v.as_ref().ok()).copied();
        let previous_velocity = std::mem::replace(&mut self.previous_velocity, velocity_ok);
        let previous = self.previous.replace(frame)?;
        let current = self.previous.as_ref().expect("just stored");
        let dt = current.time_s - previous.time_s;
        let guess = match self.last_dt {
            Some(last_dt) => scale_step(&self.last_step, dt / last_dt),
            None => self.last_step,
        };
        let (source, target) = (&previous.cloud, &current.cloud);
        let result = if source.len() < 3 || target.len() < 3 {
            Err(BaselineError::TooFewPoints {
                source_points: source.len(),
                target_points: target.len(),
                needed: 3,
            })
        } else if let Some(Err(e)) = velocity {
            Err(e)
        } else {
            (self.register)(
                source,
                previous_velocity.as_ref(),
                target,
                velocity_ok.as_ref(),
                &guess,
                dt,
            )
        };
        Some(match result.and_then(|s| check_step(&s.pose).map(|()| s)) {
            Ok(s) => {
                self.last_step = s.pose;
                self.last_dt = Some(dt);
                Step::registered(s)
            }
            Err(e) => Step::guessed(guess, e),
        })
    }
}

struct KissOdometer(Kiss);

impl BaselineOdometer for KissOdometer {
    fn push(&mut self, frame: RadarFrame) -> Option<Step> {
        kiss_step(&mut self.0, &frame.cloud, frame.time_s, None)
    }
}

/// One frame through KISS (guided by a Doppler step where given); a frame that cannot be
/// registered keeps the prediction.
fn kiss_step(
    kiss: &mut Kiss,
    cloud: &Cloud,
    time_s: f64,
    doppler: Option<&kiss::DopplerStep>,
) -> Option<Step> {
    let n = cloud.len();
    let result = if n < 3 {
        Err(BaselineError::TooFewPoints {
            source_points: n,
            target_points: n,
            needed: 3,
        })
    } else {
        kiss.push_guided(cloud, time_s, doppler)
    };
    match result {
        Ok(step) => step.map(Step::registered),
        Err(e) => kiss
            .push_prediction(cloud, time_s, doppler)
            .map(|guess| Step::guessed(guess, e)),
    }
}

/// KISS with the Doppler ego velocity: moving points dropped by their radial velocity, the step's
/// translation from the two frames' velocities as the prediction and as a term of the registration
/// (weighted by the velocities' information, relative to the position noise), the adaptive
/// threshold floored at the position noise. A frame without a velocity estimate is plain KISS.
struct KissDopplerOdometer<'a> {
    kiss: Kiss,
    cfg: &'a KissDopplerConfig,
    previous: Option<FrameVelocity>,
    frames: u64,
}

impl BaselineOdometer for KissDopplerOdometer<'_> {
    fn push(&mut self, frame: RadarFrame) -> Option<Step> {
        let cfg = self.cfg;
        let velocity = frame
            .radial_velocity
            .as_ref()
            .filter(|v_r| frame.cloud.len() >= 3 && v_r.len() == frame.cloud.len())
            .and_then(|v_r| {
                let v = ego_velocity(&frame.cloud.points, v_r, &cfg.velocity, self.frames).ok()?;
                let (kept, information) = kiss::static_points(&frame.cloud.points, v_r, &v, cfg);
                let current = FrameVelocity {
                    velocity: v,
                    information,
                    time_s: frame.time_s,
                };
                Some((Cloud::new(kept), current))
            });
        self.frames += 1;
        let (cloud, doppler) = match velocity {
            Some((kept, current)) => {
                let rotation = self
                    .kiss
                    .predicted_step(frame.time_s)
                    .fixed_view::<3, 3>(0, 0)
                    .into_owned();
                let doppler = self
                    .previous
                    .replace(current)
                    .and_then(|p| kiss::doppler_step_between(&p, &current, &rotation, cfg));
                let cloud = if kept.len() >= 3 { kept } else { frame.cloud };
                (cloud, doppler)
            }
            None => {
                self.previous = None;
                (frame.cloud, None)
            }
        };
        kiss_step(&mut self.kiss, &cloud, frame.time_s, doppler.as_ref())
    }
}

/// A predictor: the same step every frame.
struct Repeat {
    step: Pose,
    started: bool,
}

impl BaselineOdometer for Repeat {
    fn push(&mut self, _frame: RadarFrame) -> Option<Step> {
        std::mem::replace(&mut self.started, true).then(|| Step::predicted(self.step))
    }
}

/// A fresh odometer for one sequence.
///
/// # Panics
/// For `constant-velocity` without `cfg.mean_step` (the runner fills it in or refuses first).
pub fn odometer<'a>(method: Method, cfg: &'a BaselineConfig) -> Box<dyn BaselineOdometer + 'a> {
    fn geometric<'a>(
        f: impl Fn(&Cloud, &Cloud, &Pose) -> Result<Solution, BaselineError> + 'a,
    ) -> FrameToFrame<'a> {
        let step: Box<RegisterFn<'a>> = Box::new(move |s, _, t, _, g, _| f(s, t, g));
        FrameToFrame::new(step, None)
    }
    match method {
        Method::IcpPo2po => Box::new(geometric(move |s, t, g| {
            icp_point_to_point(s, t, g, &cfg.icp_po2po)
        })),
        Method::IcpPo2pl => Box::new(geometric(move |s, t, g| {
            icp_point_to_plane(s, t, g, &cfg.icp_po2pl)
        })),
        Method::Gicp => Box::new(geometric(move |s, t, g| gicp(s, t, g, &cfg.gicp))),
        Method::Ndt => Box::new(geometric(move |s, t, g| ndt(s, t, g, &cfg.ndt))),
        Method::Kiss => Box::new(KissOdometer(Kiss::new(cfg.kiss.clone()))),
        Method::KissDoppler => Box::new(KissDopplerOdometer {
            kiss: Kiss::new(cfg.kiss_doppler.kiss.clone()),
            cfg: &cfg.kiss_doppler,
            previous: None,
            frames: 0,
        }),
        Method::ZeroMotion => Box::new(Repeat {
            step: Pose::identity(),
            started: false,
        }),
        Method::ConstantVelocity => Box::new(Repeat {
            step: cfg
                .mean_step
                .expect("constant-velocity needs the mean training step"),
            started: false,
        }),
        Method::Doppler | Method::DopplerIcp => {
            let velocity = if method == Method::Doppler {
                cfg.doppler.velocity.clone()
            } else {
                cfg.doppler_icp.velocity.clone()
            };
            let step: Box<RegisterFn<'a>> = Box::new(move |s, vs, t, vt, g, dt| {
                let (Some(vs), Some(vt)) = (vs, vt) else {
                    return Err(BaselineError::TooFewCorrespondences {
                        found: 0,
                        needed: 3,
                    });
                };
                if method == Method::Doppler {
                    doppler_step(s, t, vs, vt, g, dt, &cfg.doppler)
                } else {
                    doppler_icp_step(s, t, vs, vt, g, dt, &cfg.doppler_icp)
                }
            });
            Box::new(FrameToFrame::new(step, Some(velocity)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    /// Issue 21 item 11: `max_iterations = 0`, `kernel_scale_m = nan` (which silently gave the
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

    #[test]
    fn predictors_repeat_their_step_from_the_second_frame() {
        let step = ronet_data::geometry::pose_from_ypr(Vector3::new(0.5, 0.0, 0.0), 0.0, 0.0, 0.0);
        let cfg = BaselineConfig {
            mean_step: Some(step),
            ..BaselineConfig::default()
        };
        let frame = || RadarFrame {
            cloud: Cloud::new(Vec::new()),
            radial_velocity: None,
            time_s: 0.0,
        };
        for (method, expected) in [
            (Method::ZeroMotion, Pose::identity()),
            (Method::ConstantVelocity, step),
        ] {
            let mut odo = odometer(method, &cfg);
            assert!(odo.push(frame()).is_none(), "{method:?}: first frame");
            for _ in 0..3 {
                let got = odo.push(frame()).unwrap();
                assert_eq!(got.target_from_source, expected, "{method:?}");
                assert!(got.fallback.is_none());
            }
            assert_eq!(Method::parse(method.name()), Some(method));
        }
    }

    #[test]
    fn shipped_baselines_toml_equals_the_defaults() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/baselines.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let parsed: BaselineConfig = toml::from_str(&text).unwrap();
        assert_eq!(
            parsed,
            BaselineConfig::default(),
            "{} differs from the defaults",
            path.display()
        );
        assert_eq!(
            toml::from_str::<BaselineConfig>(&BaselineConfig::default().to_toml()).unwrap(),
            BaselineConfig::default()
        );
    }
}
