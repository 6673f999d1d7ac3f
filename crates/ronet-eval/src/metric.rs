//! The odometry metric of the paper's tables (docs/architecture.md §5.1), plus per-pair RTE/RAE and
//! ATE.
//!
//! For each first frame `f = 0, step, 2·step, …` and each length `len`, the last frame `l` is the
//! first index with `dist[l] > dist[f] + len` (`dist` = cumulative ground-truth path length); the
//! segment is skipped if there is none, or if the estimate has no pose `l`. Then
//! `E = inv(inv(P_est[f]) · P_est[l]) · (inv(P_gt[f]) · P_gt[l])`, `t_err = ‖E_t‖ / len` (m/m) and
//! `r_err = acos(clamp((tr(E_R) − 1) / 2, −1, 1)) / len` (rad/m, reported in deg/m), every inverse a
//! general 4×4 inverse of the matrices as read, as the paper's evaluation tool computes them
//! ([`RotationForm::Tool`]); [`RotationForm::Rigid`] is the accurate form for exact rotations.

use nalgebra::Vector3;
use ronet_data::geometry::{Pose, inverse, rotation, transform_point, translation};
use serde::{Deserialize, Serialize};

use crate::align::umeyama_se3;
use crate::error::{EvalError, Result};

/// How per-segment errors become one number for a set of sequences.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Averaging {
    /// Mean per sequence, then the unweighted mean over sequences (the paper's tables, "macro").
    SequenceMean,
    /// One mean over all segments of all sequences (the KITTI devkit, "micro").
    Pooled,
}

impl Averaging {
    pub fn name(self) -> &'static str {
        match self {
            Averaging::SequenceMean => "sequence-mean",
            Averaging::Pooled => "pooled",
        }
    }
}

/// Alignment applied before the absolute trajectory error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Alignment {
    None,
    Se3,
}

/// Named protocol presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// The paper's tables: 20..160 m step 20, first frames every 13, sequence mean.
    Vod,
    /// KITTI odometry: 100..800 m step 100, first frames every 10, pooled.
    Kitti,
}

/// How a segment's error `E = inv(Δ_est) · Δ_gt` is computed.
///
/// Trajectories stored as text are rounded (KITTI files usually to 6 digits), so their rotation
/// blocks are not exactly orthonormal, and the two forms differ: a block scaled by `1 + ε` gives the
/// tool form an angle of about `√(3ε)` (1.7e-3 rad for ε = 1e-6) where the rigid form gives 0. On
/// the authors' published trajectories the difference is up to 0.5 % of r_rel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum RotationForm {
    /// The paper's tool (`evaluation_delft.py`) and the KITTI devkit: `inv` a general 4×4 inverse,
    /// `acos(clamp((E₀₀ + E₁₁ + E₂₂ − 1) / 2))` and `‖E_t‖` on the raw entries (in double precision;
    /// the devkit's C++ takes the angle in single precision).
    #[default]
    Tool,
    /// `E_R = R_estᵀ R_gt`, `E_t = R_estᵀ (t_gt − t_est)`, the angle in the atan2 form: the same for
    /// exact rotations, accurate near zero and exactly 0 for equal deltas.
    Rigid,
}

impl RotationForm {
    pub fn name(self) -> &'static str {
        match self {
            RotationForm::Tool => "tool",
            RotationForm::Rigid => "rigid",
        }
    }

    /// Translation (m) and rotation angle (rad) of `E = inv(delta_est) · delta_gt`.
    pub fn error(self, delta_est: &Pose, delta_gt: &Pose) -> (f64, f64) {
        match self {
            RotationForm::Tool => tool_error(delta_est, delta_gt),
            RotationForm::Rigid => relative_error(delta_est, delta_gt),
        }
    }
}

/// Everything that defines the metric; written to `protocol.toml` beside every result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Protocol {
    /// The preset this started from (informative).
    pub preset: String,
    pub segment_lengths_m: Vec<f64>,
    pub step_frames: usize,
    pub averaging: Averaging,
    pub ate_alignment: Alignment,
    /// Absent from protocol files written before it existed: the tool's form, as the presets.
    #[serde(default)]
    pub rotation_form: RotationForm,
}

impl Protocol {
    pub fn preset(preset: Preset) -> Protocol {
        match preset {
            Preset::Vod => Protocol {
                preset: "vod".into(),
                segment_lengths_m: (1..=8).map(|i| 20.0 * i as f64).collect(),
                step_frames: 13,
                averaging: Averaging::SequenceMean,
                ate_alignment: Alignment::Se3,
                rotation_form: RotationForm::Tool,
            },
            Preset::Kitti => Protocol {
                preset: "kitti".into(),
                segment_lengths_m: (1..=8).map(|i| 100.0 * i as f64).collect(),
                step_frames: 10,
                averaging: Averaging::Pooled,
                ate_alignment: Alignment::Se3,
                rotation_form: RotationForm::Tool,
            },
        }
    }

    pub fn validate(&self) -> Result<()> {
        if self.step_frames == 0 {
            return Err(EvalError::InvalidProtocol(
                "step_frames must be at least 1".into(),
            ));
        }
        if self.segment_lengths_m.is_empty()
            || self
                .segment_lengths_m
                .iter()
                .any(|l| !(l.is_finite() && *l > 0.0))
        {
            return Err(EvalError::InvalidProtocol(format!(
                "segment_lengths_m must be positive and non-empty, got {:?}",
                self.segment_lengths_m
            )));
        }
        Ok(())
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a protocol serialises")
    }

    pub fn read(path: &std::path::Path) -> Result<Protocol> {
        let text = std::fs::read_to_string(path).map_err(|e| EvalError::io(path, e))?;
        let protocol: Protocol =
            toml::from_str(&text).map_err(|e| EvalError::MalformedProtocol {
                path: path.to_owned(),
                message: e.to_string(),
            })?;
        protocol
            .validate()
            .map_err(|e| EvalError::MalformedProtocol {
                path: path.to_owned(),
                message: e.to_string(),
            })?;
        Ok(protocol)
    }
}

/// One evaluated segment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Segment {
    pub first: usize,
    pub last: usize,
    pub length_m: f64,
    /// m/m
    pub t_err: f64,
    /// rad/m
    pub r_err: f64,
}

/// [`RotationForm::Tool`]: `E = inv(delta_est) · delta_gt` with the general inverse,
/// `(‖E_t‖, acos(clamp((E₀₀ + E₁₁ + E₂₂ − 1) / 2, −1, 1)))`. A singular `delta_est` (no inverse)
/// falls back to the rigid inverse.
pub fn tool_error(delta_est: &Pose, delta_gt: &Pose) -> (f64, f64) {
    let e = inverse(delta_est) * delta_gt;
    let d = 0.5 * (e[(0, 0)] + e[(1, 1)] + e[(2, 2)] - 1.0);
    (translation(&e).norm(), d.clamp(-1.0, 1.0).acos())
}

/// [`RotationForm::Rigid`]: translation (m) and rotation angle (rad) of
/// `E = inv(delta_est) · delta_gt`.
///
/// With rotations `R_e`, `R_g` this is `E_R = R_eᵀ R_g`, `E_t = R_eᵀ (t_g − t_e)`, and the angle is
/// `atan2(‖vee(E_R − E_Rᵀ)‖ / 2, (tr E_R − 1) / 2)`: the same value as the devkit's
/// `acos(clamp((tr − 1) / 2))` for a rotation, but accurate near zero and exactly 0 when the two
/// deltas are equal (`RᵀR` is exactly symmetric in floating point, the acos form gives ~1e-8).
pub fn relative_error(delta_est: &Pose, delta_gt: &Pose) -> (f64, f64) {
    let r_e = rotation(delta_est);
    let e_r = r_e.transpose() * rotation(delta_gt);
    let e_t = r_e.transpose() * (translation(delta_gt) - translation(delta_est));
    let skew = e_r - e_r.transpose();
    let sin = 0.5 * Vector3::new(skew[(2, 1)], skew[(0, 2)], skew[(1, 0)]).norm();
    let cos = 0.5 * (e_r.trace() - 1.0);
    (e_t.norm(), sin.atan2(cos))
}

/// Cumulative ground-truth path length: `dist[0] = 0`.
pub fn cumulative_distance(gt: &[Pose]) -> Vec<f64> {
    let mut dist = Vec::with_capacity(gt.len());
    let mut d = 0.0;
    for (i, p) in gt.iter().enumerate() {
        if i > 0 {
            d += (translation(p) - translation(&gt[i - 1])).norm();
        }
        dist.push(d);
    }
    dist
}

/// All segments of one sequence under `protocol`; `est` may be shorter than `gt`.
pub fn segments(gt: &[Pose], est: &[Pose], protocol: &Protocol) -> Vec<Segment> {
    let dist = cumulative_distance(gt);
    let mut out = Vec::new();
    for first in (0..gt.len().min(est.len())).step_by(protocol.step_frames) {
        let gt_inv = inverse(&gt[first]);
        let est_inv = inverse(&est[first]);
        for &len in &protocol.segment_lengths_m {
            // First index with dist > dist[first] + len (dist is non-decreasing).
            let last = dist.partition_point(|&d| d <= dist[first] + len);
            if last >= gt.len() || last >= est.len() {
                continue;
            }
            let (t, r) = protocol
                .rotation_form
                .error(&(est_inv * est[last]), &(gt_inv * gt[last]));
            out.push(Segment {
                first,
                last,
                length_m: len,
                t_err: t / len,
                r_err: r / len,
            });
        }
    }
    out
}

/// mean / median / RMSE / max of a sample; `None` for an empty sample (never NaN).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorStats {
    pub mean: f64,
    pub median: f64,
    pub rmse: f64,
    pub max: f64,
}

impl ErrorStats {
    pub fn of(values: &[f64]) -> Option<ErrorStats> {
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        let mid = sorted.len() / 2;
        let median = if sorted.len() % 2 == 1 {
            sorted[mid]
        } else {
            0.5 * (sorted[mid - 1] + sorted[mid])
        };
        Some(ErrorStats {
            mean: values.iter().sum::<f64>() / n,
            median,
            rmse: (values.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
            max: sorted[sorted.len() - 1],
        })
    }
}

/// Errors of consecutive pairs: RTE (m) and RAE (deg) of `inv(est step) · gt step`.
pub fn pair_errors(gt: &[Pose], est: &[Pose]) -> (Vec<f64>, Vec<f64>) {
    let n = gt.len().min(est.len());
    (1..n)
        .map(|k| {
            let (t, r) = relative_error(
                &(inverse(&est[k - 1]) * est[k]),
                &(inverse(&gt[k - 1]) * gt[k]),
            );
            (t, r.to_degrees())
        })
        .unzip()
}

/// Position errors (m) after aligning the estimate to the ground truth.
pub fn absolute_errors(gt: &[Pose], est: &[Pose], alignment: Alignment) -> Vec<f64> {
    let n = gt.len().min(est.len());
    let pg: Vec<Vector3<f64>> = gt[..n].iter().map(translation).collect();
    let pe: Vec<Vector3<f64>> = est[..n].iter().map(translation).collect();
    let gt_from_est = match alignment {
        Alignment::None => Pose::identity(),
        Alignment::Se3 => umeyama_se3(&pe, &pg),
    };
    pe.iter()
        .zip(&pg)
        .map(|(e, g)| {
            let a = transform_point(&gt_from_est, e);
            (a - g).norm()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use ronet_data::geometry::pose_from_ypr;

    /// Frames `step` metres apart along x.
    fn line(n: usize, step: f64) -> Vec<Pose> {
        (0..n)
            .map(|k| pose_from_ypr(Vector3::new(step * k as f64, 0.0, 0.0), 0.0, 0.0, 0.0))
            .collect()
    }

    #[test]
    fn relative_error_agrees_with_the_acos_form() {
        let a = pose_from_ypr(Vector3::new(1.0, 2.0, 0.1), 0.3, 0.05, -0.02);
        let b = pose_from_ypr(Vector3::new(1.1, 1.9, 0.1), 0.35, 0.04, -0.01);
        let e = inverse(&a) * b;
        let (t, r) = relative_error(&a, &b);
        assert!((t - translation(&e).norm()).abs() < 1e-12);
        assert!((r - ronet_data::geometry::rotation_angle(&e)).abs() < 1e-9);
        assert_eq!(relative_error(&a, &a), (0.0, 0.0));
    }

    #[test]
    fn last_frame_is_the_first_beyond_the_length() {
        let gt = line(50, 1.0);
        let p = Protocol {
            segment_lengths_m: vec![20.0],
            step_frames: 13,
            ..Protocol::preset(Preset::Vod)
        };
        let segs = segments(&gt, &gt, &p);
        // dist[k] = k; first with dist > f + 20 is f + 21; f = 0, 13, 26 fit (26 + 21 = 47 < 50), 39 does not.
        let got: Vec<(usize, usize)> = segs.iter().map(|s| (s.first, s.last)).collect();
        assert_eq!(got, [(0, 21), (13, 34), (26, 47)]);
    }
}
