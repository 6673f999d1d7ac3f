//! The classical methods as [`Odometer`]s: each scan sampled to the method's input, the state of
//! each kind of method (frame to frame, NDT's submap, KISS's map, a predictor), and the step it
//! returns (with the reason for a fallback).

use std::collections::VecDeque;

use nalgebra::Vector3;
use ronet_data::geometry::{Pose, inverse, transform_point};
use ronet_data::neighbors::farthest_point_sample;
use ronet_data::{Field, PointCloud};

use super::cloud::Cloud;
use super::doppler::{self, doppler_icp_step, doppler_step, ego_velocity};
use super::gicp::gicp;
use super::icp::{Solution, icp_point_to_plane, icp_point_to_point};
use super::kiss::{self, FrameVelocity, Kiss, KissDopplerConfig};
use super::ndt::{NdtConfig, ndt};
use super::solver::Unobservable;
use super::{BaselineConfig, BaselineError, InputConfig, Method, check_step};
use crate::error::{EvalError, Result};
use crate::odometry::{Odometer, Scan, Step};

/// One scan as the classical methods take it: at most `[input] max_points` points.
#[derive(Debug)]
pub struct RadarFrame {
    pub cloud: Cloud,
    /// Raw radial velocity per point, where the data has it.
    pub radial_velocity: Option<Vec<f64>>,
    pub time_s: f64,
}

impl RadarFrame {
    /// A cropped cloud's points and radial velocities, at most `input.max_points` by FPS from
    /// index 0 (no padding: duplicates would double-weight points).
    pub fn sampled(cropped: &PointCloud, input: &InputConfig, time_s: f64) -> RadarFrame {
        let positions = cropped.positions();
        let keep: Vec<usize> = if positions.len() > input.max_points {
            farthest_point_sample(&positions, input.max_points, 0)
        } else {
            (0..positions.len()).collect()
        };
        let points = keep
            .iter()
            .map(|&i| Vector3::from(positions[i].map(f64::from)))
            .collect();
        let radial_velocity = cropped
            .column(Field::Vr)
            .map(|c| keep.iter().map(|&i| cropped.point(i)[c] as f64).collect());
        RadarFrame {
            cloud: Cloud::new(points),
            radial_velocity,
            time_s,
        }
    }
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

fn registered(solution: Solution) -> Step {
    Step {
        target_from_source: solution.pose,
        fallback: None,
        unobservable: solution.unobservable,
    }
}

fn guessed(guess: Pose, why: BaselineError) -> Step {
    Step {
        target_from_source: guess,
        fallback: Some(why),
        unobservable: Unobservable::default(),
    }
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

/// The constant-velocity guess of the registering odometers: the last registered step (identity
/// before the first) scaled to the interval of the next one.
struct ConstantVelocity {
    last_step: Pose,
    /// Seconds the last registered step took (None before the first).
    last_dt: Option<f64>,
}

impl Default for ConstantVelocity {
    fn default() -> Self {
        ConstantVelocity {
            last_step: Pose::identity(), // not Matrix4's default, which is zero
            last_dt: None,
        }
    }
}

impl ConstantVelocity {
    fn guess(&self, dt: f64) -> Pose {
        match self.last_dt {
            Some(last_dt) => scale_step(&self.last_step, dt / last_dt),
            None => self.last_step,
        }
    }

    /// The step of a registration from `guess`: its solution if it is plausible (then the next
    /// guess), else the guess, with the reason.
    fn step(&mut self, result: Result<Solution, BaselineError>, guess: Pose, dt: f64) -> Step {
        match result.and_then(|s| check_step(&s.pose).map(|()| s)) {
            Ok(s) => {
                self.last_step = s.pose;
                self.last_dt = Some(dt);
                registered(s)
            }
            Err(e) => guessed(guess, e),
        }
    }
}

/// The registrations need three points on each side.
fn enough_points(source: usize, target: usize) -> Result<(), BaselineError> {
    if source < 3 || target < 3 {
        return Err(BaselineError::TooFewPoints {
            source_points: source,
            target_points: target,
            needed: 3,
        });
    }
    Ok(())
}

/// Frame-to-frame registration with a constant-velocity initial guess (and, for the Doppler
/// methods, each frame's ego velocity).
struct FrameToFrame<'a> {
    register: Box<RegisterFn<'a>>,
    velocity_config: Option<doppler::VelocityConfig>,
    previous: Option<RadarFrame>,
    previous_velocity: Option<Vector3<f64>>,
    prior: ConstantVelocity,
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
            prior: ConstantVelocity::default(),
            frames: 0,
        }
    }
}

impl FrameToFrame<'_> {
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
        let guess = self.prior.guess(dt);
        let (source, target) = (&previous.cloud, &current.cloud);
        let result = enough_points(source.len(), target.len()).and_then(|()| match velocity {
            Some(Err(e)) => Err(e),
            _ => (self.register)(
                source,
                previous_velocity.as_ref(),
                target,
                velocity_ok.as_ref(),
                &guess,
                dt,
            ),
        });
        Some(self.prior.step(result, guess, dt))
    }
}

/// NDT scan to submap: the target is the last `submap_scans` scans, each moved into the latest
/// one's frame by the estimated steps, so that the voxel Gaussians are fed several scans' points
/// (a single radar scan leaves most voxels with too few points for a Gaussian). The current scan
/// is registered into the submap from the constant-velocity guess.
struct NdtOdometer<'a> {
    cfg: &'a NdtConfig,
    /// Oldest first, all in the frame of the latest scan.
    submap: VecDeque<Vec<Vector3<f64>>>,
    last_time_s: Option<f64>,
    prior: ConstantVelocity,
}

impl NdtOdometer<'_> {
    fn push(&mut self, frame: RadarFrame) -> Option<Step> {
        let RadarFrame { cloud, time_s, .. } = frame;
        let Some(last_time_s) = self.last_time_s.replace(time_s) else {
            self.submap.push_back(cloud.points);
            return None;
        };
        let dt = time_s - last_time_s;
        let guess = self.prior.guess(dt);
        let map: Vec<Vector3<f64>> = self.submap.iter().flatten().copied().collect();
        // The submap is the target: the current scan is its source, so the solution is the
        // inverse of the step.
        let result = enough_points(cloud.len(), map.len()).and_then(|()| {
            ndt(&cloud, &map, &inverse(&guess), self.cfg).map(|s| Solution {
                pose: inverse(&s.pose),
                ..s
            })
        });
        let step = self.prior.step(result, guess, dt);
        for scan in &mut self.submap {
            for p in scan.iter_mut() {
                *p = transform_point(&step.target_from_source, p);
            }
        }
        self.submap.push_back(cloud.points);
        while self.submap.len() > self.cfg.submap_scans {
            self.submap.pop_front();
        }
        Some(step)
    }
}

struct KissOdometer(Kiss);

impl KissOdometer {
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
    let result = enough_points(n, n).and_then(|()| kiss.push_guided(cloud, time_s, doppler));
    match result {
        Ok(step) => step.map(registered),
        Err(e) => kiss
            .push_prediction(cloud, time_s, doppler)
            .map(|guess| guessed(guess, e)),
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

impl KissDopplerOdometer<'_> {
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

impl Repeat {
    fn push(&mut self, _frame: RadarFrame) -> Option<Step> {
        std::mem::replace(&mut self.started, true).then(|| Step::predicted(self.step))
    }
}

/// What one kind of method keeps between scans.
enum State<'a> {
    FrameToFrame(Box<FrameToFrame<'a>>),
    Ndt(NdtOdometer<'a>),
    Kiss(KissOdometer),
    KissDoppler(KissDopplerOdometer<'a>),
    Repeat(Repeat),
}

impl State<'_> {
    fn push(&mut self, frame: RadarFrame) -> Option<Step> {
        match self {
            State::FrameToFrame(s) => s.push(frame),
            State::Ndt(s) => s.push(frame),
            State::Kiss(s) => s.push(frame),
            State::KissDoppler(s) => s.push(frame),
            State::Repeat(s) => s.push(frame),
        }
    }
}

/// A classical method as an [`Odometer`].
pub struct Classical<'a> {
    method: Method,
    cfg: &'a BaselineConfig,
    state: State<'a>,
}

impl std::fmt::Debug for Classical<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Classical")
            .field("method", &self.method)
            .finish_non_exhaustive()
    }
}

impl Odometer for Classical<'_> {
    fn name(&self) -> &str {
        self.method.name()
    }

    fn required_fields(&self) -> Vec<Field> {
        if self.method.needs_velocity() {
            vec![Field::Vr]
        } else {
            Vec::new()
        }
    }

    fn reset(&mut self) {
        self.state = state(self.method, self.cfg);
    }

    fn push(&mut self, scan: &Scan) -> Result<Option<Step>> {
        let frame = RadarFrame::sampled(&scan.cloud, &self.cfg.input, scan.time_s);
        Ok(self.state.push(frame))
    }
}

/// `method` with the parameters of `cfg`; `constant-velocity` needs `cfg.mean_step`
/// ([`BaselineConfig::with_mean_step_of`]).
pub fn odometer(method: Method, cfg: &BaselineConfig) -> Result<Classical<'_>> {
    if method == Method::ConstantVelocity && cfg.mean_step.is_none() {
        return Err(EvalError::NoMeanStep);
    }
    Ok(Classical {
        method,
        cfg,
        state: state(method, cfg),
    })
}

/// The state of `method` before its first scan.
fn state<'a>(method: Method, cfg: &'a BaselineConfig) -> State<'a> {
    fn geometric<'a>(
        f: impl Fn(&Cloud, &Cloud, &Pose) -> Result<Solution, BaselineError> + 'a,
    ) -> Box<FrameToFrame<'a>> {
        let step: Box<RegisterFn<'a>> = Box::new(move |s, _, t, _, g, _| f(s, t, g));
        Box::new(FrameToFrame::new(step, None))
    }
    match method {
        Method::IcpPo2po => State::FrameToFrame(geometric(move |s, t, g| {
            icp_point_to_point(s, t, g, &cfg.icp_po2po)
        })),
        Method::IcpPo2pl => State::FrameToFrame(geometric(move |s, t, g| {
            icp_point_to_plane(s, t, g, &cfg.icp_po2pl)
        })),
        Method::Gicp => State::FrameToFrame(geometric(move |s, t, g| gicp(s, t, g, &cfg.gicp))),
        Method::Ndt => State::Ndt(NdtOdometer {
            cfg: &cfg.ndt,
            submap: VecDeque::new(),
            last_time_s: None,
            prior: ConstantVelocity::default(),
        }),
        Method::Kiss => State::Kiss(KissOdometer(Kiss::new(cfg.kiss.clone()))),
        Method::KissDoppler => State::KissDoppler(KissDopplerOdometer {
            kiss: Kiss::new(cfg.kiss_doppler.kiss.clone()),
            cfg: &cfg.kiss_doppler,
            previous: None,
            frames: 0,
        }),
        Method::ZeroMotion => State::Repeat(Repeat {
            step: Pose::identity(),
            started: false,
        }),
        Method::ConstantVelocity => State::Repeat(Repeat {
            step: cfg
                .mean_step
                .expect("odometer() refuses constant-velocity without a mean step"),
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
            State::FrameToFrame(Box::new(FrameToFrame::new(step, Some(velocity))))
        }
    }
}
