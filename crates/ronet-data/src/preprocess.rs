//! Per-frame preprocessing (docs/architecture.md §2.4): FoV crop, height crop, FPS to N points with
//! padding, feature selection by name. Deterministic for a given FPS start index.

use serde::{Deserialize, Serialize};

use crate::cloud::{Field, PointCloud, field_list};
use crate::error::{DataError, Result};
use crate::neighbors::fps_cycled;
use crate::vod::Calib;

/// What preprocessing does; a section of every experiment config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PreprocessConfig {
    /// Points per frame after sampling (N).
    pub num_points: usize,
    /// Keep only points that project into the camera image (needs a calib; skipped where the source
    /// has none, e.g. radar-sequence folders that are already cropped).
    pub fov_crop: bool,
    pub z_min_m: f32,
    pub z_max_m: f32,
    /// Per-point features after xyz, by name; empty for geometry-only models.
    pub features: Vec<Field>,
}

/// `[crop]`: the geometric part of preprocessing (the point count and features come from the model).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CropConfig {
    pub fov_crop: bool,
    pub z_min_m: f32,
    pub z_max_m: f32,
}

impl Default for CropConfig {
    fn default() -> Self {
        let p = PreprocessConfig::default();
        CropConfig {
            fov_crop: p.fov_crop,
            z_min_m: p.z_min_m,
            z_max_m: p.z_max_m,
        }
    }
}

impl CropConfig {
    /// Steps 1–2 of preprocessing: the FoV crop (when enabled and a calib is given), then the
    /// height crop (bounds inclusive).
    pub fn apply(&self, cloud: &PointCloud, calib: Option<&Calib>) -> PointCloud {
        let (lo, hi) = (self.z_min_m, self.z_max_m);
        let fov = calib.filter(|_| self.fov_crop);
        cloud.retain(|p| {
            let xyz = [p[0], p[1], p[2]];
            fov.is_none_or(|c| c.in_camera_fov(xyz)) && (lo..=hi).contains(&p[2])
        })
    }

    /// The ranges of `[crop]`: finite bounds with `z_min_m < z_max_m`.
    pub fn check_ranges(&self, prefix: &str, r: &mut crate::ranges::Ranges) {
        use crate::ranges::key;
        let (lo, hi) = (self.z_min_m, self.z_max_m);
        r.relation(
            lo.is_finite() && hi.is_finite() && lo < hi,
            format!(
                "`{}` = {lo} and `{}` = {hi}: must be finite with z_min_m < z_max_m (else every frame is empty)",
                key(prefix, "z_min_m"),
                key(prefix, "z_max_m")
            ),
        );
    }

    /// The full preprocessing for a model of `num_points` points with `features`.
    pub fn preprocess(&self, num_points: usize, features: &[Field]) -> PreprocessConfig {
        PreprocessConfig {
            num_points,
            fov_crop: self.fov_crop,
            z_min_m: self.z_min_m,
            z_max_m: self.z_max_m,
            features: features.to_vec(),
        }
    }
}

/// Points per frame the network sees (every preset's `num_points`) and the classical methods keep
/// at most (`[input] max_points`), unless configured otherwise.
pub const DEFAULT_POINTS: usize = 256;

impl Default for PreprocessConfig {
    fn default() -> Self {
        Self {
            num_points: DEFAULT_POINTS,
            fov_crop: true,
            z_min_m: -3.0,
            z_max_m: 3.0,
            features: vec![Field::Vr, Field::Rcs],
        }
    }
}

/// A frame ready for the network: exactly N points.
///
/// When the cropped frame had `n < N` points, all n are kept and the rest are *whole-point duplicates*
/// in FPS order (`indices[i] = fps_order[i % n]`). Max-pooling over the N points therefore equals
/// max-pooling over the n originals; a mean must use the first `valid_points` entries, which are the
/// n distinct points.
#[derive(Debug, Clone, PartialEq)]
pub struct SampledFrame {
    /// `[N][3]` positions in the radar frame.
    pub positions: Vec<[f32; 3]>,
    /// `N × F` features, row-major, in the order of [`PreprocessConfig::features`].
    pub features: Vec<f32>,
    /// Distinct points before padding (`min(n, N)`).
    pub valid_points: usize,
    /// Index into the cropped cloud of each sampled point.
    pub indices: Vec<usize>,
}

impl SampledFrame {
    pub fn num_features(&self) -> usize {
        if self.positions.is_empty() {
            0
        } else {
            self.features.len() / self.positions.len()
        }
    }
}

impl PreprocessConfig {
    /// Fails with a message naming both sides if `available` lacks a configured feature.
    pub fn check_fields(&self, available: &[Field], source_name: &str) -> Result<()> {
        match self.features.iter().find(|f| !available.contains(f)) {
            None => Ok(()),
            Some(f) => Err(DataError::MissingField {
                what: "the preprocessing config".into(),
                field: f.name().into(),
                source_name: source_name.into(),
                available: field_list(available),
            }),
        }
    }

    /// Steps 1–2, [`CropConfig::apply`].
    pub fn crop(&self, cloud: &PointCloud, calib: Option<&Calib>) -> PointCloud {
        self.crop_config().apply(cloud, calib)
    }

    /// The geometric part: what [`Self::crop`] does.
    pub fn crop_config(&self) -> CropConfig {
        CropConfig {
            fov_crop: self.fov_crop,
            z_min_m: self.z_min_m,
            z_max_m: self.z_max_m,
        }
    }

    /// Steps 3–4: FPS (from `start`) to exactly N points, padding small frames, and feature selection.
    /// `frame` names the frame in the error for an empty cloud.
    pub fn sample(&self, cropped: &PointCloud, start: usize, frame: &str) -> Result<SampledFrame> {
        if cropped.is_empty() {
            return Err(DataError::EmptyFrame {
                frame: frame.to_owned(),
            });
        }
        self.check_fields(cropped.fields(), frame)?;
        let columns: Vec<usize> = self
            .features
            .iter()
            .map(|&f| cropped.column(f).expect("checked above"))
            .collect();
        let all = cropped.positions();
        let indices = fps_cycled(&all, self.num_points, start % all.len());
        let positions = indices.iter().map(|&i| all[i]).collect();
        let features = indices
            .iter()
            .flat_map(|&i| columns.iter().map(move |&c| cropped.point(i)[c]))
            .collect();
        Ok(SampledFrame {
            positions,
            features,
            valid_points: all.len().min(self.num_points),
            indices,
        })
    }

    /// Crop, then sample from index 0 (the evaluation setting).
    pub fn run(
        &self,
        cloud: &PointCloud,
        calib: Option<&Calib>,
        frame: &str,
    ) -> Result<SampledFrame> {
        self.sample(&self.crop(cloud, calib), 0, frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(points: &[[f32; 7]]) -> PointCloud {
        PointCloud::new(
            Field::VOD.to_vec(),
            points.iter().flatten().copied().collect(),
        )
    }

    #[test]
    fn crops_fov_and_height() {
        let c = cloud(&[
            [10.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],  // ahead: kept
            [-10.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0], // behind: out of the image
            [10.0, 0.0, 3.0, 3.0, 0.0, 0.0, 0.0],  // z = 3 exactly: kept (inclusive)
            [40.0, 0.0, 3.5, 4.0, 0.0, 0.0, 0.0],  // too high
        ]);
        let cfg = PreprocessConfig::default();
        let out = cfg.crop(&c, Some(&Calib::vod()));
        let rcs: Vec<f32> = (0..out.len()).map(|i| out.point(i)[3]).collect();
        assert_eq!(rcs, vec![1.0, 3.0]);
        assert_eq!(cfg.crop(&c, None).len(), 3, "no calib: height crop only");
    }

    #[test]
    fn pads_small_frames_without_changing_max_pooling() {
        let c = cloud(&[
            [1.0, 2.0, 0.0, -5.0, 1.5, 0.0, 0.0],
            [5.0, -2.0, 1.0, 7.0, -0.5, 0.0, 0.0],
            [9.0, 0.0, -1.0, 0.0, 0.25, 0.0, 0.0],
        ]);
        let cfg = PreprocessConfig {
            num_points: 8,
            ..Default::default()
        };
        let s = cfg.sample(&c, 0, "f").unwrap();
        assert_eq!(s.positions.len(), 8);
        assert_eq!(s.valid_points, 3);
        assert_eq!(s.num_features(), 2);
        let mut distinct = s.indices[..3].to_vec();
        distinct.sort_unstable();
        assert_eq!(distinct, vec![0, 1, 2]);
        let max = |n: usize, col: usize| {
            (0..n)
                .map(|i| s.features[2 * i + col])
                .fold(f32::MIN, f32::max)
        };
        assert_eq!(max(8, 0), max(3, 0));
        assert_eq!(max(8, 1), max(3, 1));
        // v_r then rcs, by name.
        assert_eq!(&s.features[..2], &[1.5, -5.0]);
    }

    #[test]
    fn empty_frame_is_an_explicit_error() {
        let err = PreprocessConfig::default()
            .sample(&PointCloud::empty(Field::VOD.to_vec()), 0, "01234")
            .unwrap_err();
        assert!(
            matches!(err, DataError::EmptyFrame { .. }) && err.to_string().contains("01234"),
            "{err}"
        );
    }

    #[test]
    fn missing_feature_names_both_sides() {
        let xyz = PointCloud::new(vec![Field::X, Field::Y, Field::Z], vec![1.0, 2.0, 0.0]);
        let err = PreprocessConfig::default()
            .sample(&xyz, 0, "delft_12")
            .unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("v_r") && msg.contains("delft_12") && msg.contains("x, y, z"),
            "{msg}"
        );
        let geometry_only = PreprocessConfig {
            features: vec![],
            ..Default::default()
        };
        assert_eq!(
            geometry_only.sample(&xyz, 0, "f").unwrap().features.len(),
            0
        );
    }

    #[test]
    fn config_uses_field_names() {
        let text = toml::to_string(&PreprocessConfig::default()).unwrap();
        assert!(text.contains(r#"features = ["v_r", "rcs"]"#), "{text}");
        assert_eq!(
            toml::from_str::<PreprocessConfig>(&text).unwrap(),
            PreprocessConfig::default()
        );
    }
}
