//! Generator profiles: every tunable number of the simulator, in one place, with units in the names.

use serde::{Deserialize, Serialize};

/// Which preset a run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ProfileName {
    /// Calibrated against real VoD statistics (`../shared/data/REAL_STATS.md`).
    VodLike,
    /// Slow, static, low-noise streets: a sanity check for learning.
    Easy,
    /// More traffic, occlusion, noise, ghosts and degraded stretches.
    Hard,
    /// A 2-D automotive radar (no elevation: z = 0, 13 Hz, ~100–250 points, ±60°) on a car at
    /// 10–22 m/s, checked against the real 2-D sequences of `../shared/data/doppler-real`.
    #[value(name = "auto-2d")]
    #[serde(rename = "auto-2d")]
    Auto2d,
}

impl ProfileName {
    pub fn name(self) -> &'static str {
        match self {
            ProfileName::VodLike => "vod-like",
            ProfileName::Easy => "easy",
            ProfileName::Hard => "hard",
            ProfileName::Auto2d => "auto-2d",
        }
    }
}

/// Every parameter of the simulator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    // Ego motion.
    pub cruise_speed_min_mps: f64,
    pub cruise_speed_max_mps: f64,
    pub accel_mps2: f64,
    pub decel_mps2: f64,
    pub lateral_accel_max_mps2: f64,
    /// Expected stops per minute of driving, and their duration range.
    pub stops_per_min: f64,
    pub stop_duration_s: [f64; 2],
    pub pitch_roll_jitter_deg: f64,
    /// How far ahead of the point the car turns about (the rear axle, which follows the lane) the
    /// radar sits, so that in a turn the radar also slides sideways by yaw rate × this.
    pub radar_lever_arm_m: f64,
    // Route and world.
    pub straight_length_m: [f64; 2],
    /// Radius of the gentle bend of "straight" pieces.
    pub straight_radius_m: [f64; 2],
    pub curve_radius_m: [f64; 2],
    /// Probability that a route piece is a junction turn (tight, ~90°) rather than a gentle curve.
    pub junction_turn_prob: f64,
    pub facade_offset_m: [f64; 2],
    pub facade_gap_prob: f64,
    pub parked_car_prob: f64,
    pub pole_spacing_m: [f64; 2],
    pub tree_spacing_m: [f64; 2],
    pub bush_spacing_m: [f64; 2],
    /// Moving road users per 100 m of route.
    pub moving_cars_per_100m: f64,
    pub cyclists_per_100m: f64,
    pub pedestrians_per_100m: f64,
    // Sensor.
    /// Azimuth cells (rays) over the field of view: the angular resolution of occlusion.
    pub rays: usize,
    /// Multiplies every material's scatterers per metre (the overall point density).
    pub scatterer_density_scale: f64,
    pub max_range_m: f64,
    pub azimuth_fov_deg: f64,
    /// Detection threshold: RCS needed at 5 m (dBsm), rising `range_loss_db_per_decade`·log10(r/5)
    /// (40 for point targets; less for beam-filling surfaces such as façades).
    pub rcs_threshold_at_5m_dbsm: f64,
    pub range_loss_db_per_decade: f64,
    pub detection_softness_db: f64,
    /// Antenna gain loss at the edge of the azimuth FoV (dB, quadratic in azimuth).
    pub edge_gain_loss_db: f64,
    /// Per-frame (white) measurement noise.
    pub range_noise_m: f64,
    pub azimuth_noise_deg: f64,
    pub elevation_noise_deg: f64,
    /// Measurement errors that stay with a scatterer while its speckle cell (2° of aspect, 1.5 m of
    /// range) does: consecutive frames see it at the same wrong place, as a real radar does (glint
    /// from other scatterers in the resolution cell, ground multipath in elevation).
    pub range_bias_m: f64,
    pub azimuth_bias_deg: f64,
    pub elevation_bias_deg: f64,
    pub velocity_noise_mps: f64,
    /// Speckle: std of a scatterer's RCS fluctuation (dB), fixed per 2° of aspect and 1.5 m of range.
    pub rcs_fluctuation_db: f64,
    /// Probability that a return off a vehicle/person also appears mirrored across a near façade,
    /// and across the ground.
    pub facade_ghost_prob: f64,
    pub ground_ghost_prob: f64,
    /// Probability per ray of a road-surface scatterer, its farthest range and mean RCS.
    pub ground_return_prob: f64,
    pub ground_return_max_range_m: f64,
    pub ground_rcs_dbsm: f64,
    /// Mean uniform clutter detections per frame.
    pub clutter_per_frame: f64,
    /// Fraction of frames inside a degraded stretch (half the rays lost, triple clutter).
    pub degraded_fraction: f64,
    /// A 2-D sensor: it measures range and azimuth only and reports every point at z = 0 of its
    /// frame (as RadarScenes and nuScenes radars do). Absent in profile files that predate it.
    #[serde(default)]
    pub planar: bool,
}

impl Profile {
    /// A complete profile from a TOML file (every key required, unknown keys rejected).
    pub fn read(path: &std::path::Path) -> crate::Result<Profile> {
        let text = std::fs::read_to_string(path).map_err(|e| crate::DataError::Io {
            path: path.to_owned(),
            error: e,
        })?;
        Profile::parse(&text, path)
    }

    /// [`Profile::read`] of a text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &std::path::Path) -> crate::Result<Profile> {
        let invalid = |message: String| crate::DataError::InvalidArgument {
            path: origin.to_owned(),
            message,
        };
        let profile: Profile = toml::from_str(text).map_err(|e| invalid(e.to_string()))?;
        profile.check_ranges().map_err(invalid)?;
        Ok(profile)
    }

    /// Every key in its range: probabilities in [0, 1], sizes, rates and noise
    /// levels >= 0 or > 0, `[lo, hi]` pairs ordered, biases and dB levels finite.
    pub fn check_ranges(&self) -> Result<(), String> {
        let mut r = crate::ranges::Ranges::new();
        for (key, v) in [
            ("cruise_speed_max_mps", self.cruise_speed_max_mps),
            ("accel_mps2", self.accel_mps2),
            ("decel_mps2", self.decel_mps2),
            ("lateral_accel_max_mps2", self.lateral_accel_max_mps2),
            ("scatterer_density_scale", self.scatterer_density_scale),
            ("max_range_m", self.max_range_m),
            ("ground_return_max_range_m", self.ground_return_max_range_m),
        ] {
            r.positive(key, v);
        }
        for (key, v) in [
            ("cruise_speed_min_mps", self.cruise_speed_min_mps),
            ("stops_per_min", self.stops_per_min),
            ("pitch_roll_jitter_deg", self.pitch_roll_jitter_deg),
            ("radar_lever_arm_m", self.radar_lever_arm_m),
            ("moving_cars_per_100m", self.moving_cars_per_100m),
            ("cyclists_per_100m", self.cyclists_per_100m),
            ("pedestrians_per_100m", self.pedestrians_per_100m),
            ("range_loss_db_per_decade", self.range_loss_db_per_decade),
            ("detection_softness_db", self.detection_softness_db),
            ("edge_gain_loss_db", self.edge_gain_loss_db),
            ("range_noise_m", self.range_noise_m),
            ("azimuth_noise_deg", self.azimuth_noise_deg),
            ("elevation_noise_deg", self.elevation_noise_deg),
            ("velocity_noise_mps", self.velocity_noise_mps),
            ("rcs_fluctuation_db", self.rcs_fluctuation_db),
            ("clutter_per_frame", self.clutter_per_frame),
        ] {
            r.non_negative(key, v);
        }
        for (key, v) in [
            ("junction_turn_prob", self.junction_turn_prob),
            ("facade_gap_prob", self.facade_gap_prob),
            ("parked_car_prob", self.parked_car_prob),
            ("facade_ghost_prob", self.facade_ghost_prob),
            ("ground_ghost_prob", self.ground_ghost_prob),
            ("ground_return_prob", self.ground_return_prob),
            ("degraded_fraction", self.degraded_fraction),
        ] {
            r.within(key, v, 0.0, 1.0, true);
        }
        for (key, v) in [
            ("rcs_threshold_at_5m_dbsm", self.rcs_threshold_at_5m_dbsm),
            ("range_bias_m", self.range_bias_m),
            ("azimuth_bias_deg", self.azimuth_bias_deg),
            ("elevation_bias_deg", self.elevation_bias_deg),
            ("ground_rcs_dbsm", self.ground_rcs_dbsm),
        ] {
            r.finite(key, v);
        }
        for (key, [lo, hi]) in [
            ("stop_duration_s", self.stop_duration_s),
            ("straight_length_m", self.straight_length_m),
            ("straight_radius_m", self.straight_radius_m),
            ("curve_radius_m", self.curve_radius_m),
            ("facade_offset_m", self.facade_offset_m),
            ("pole_spacing_m", self.pole_spacing_m),
            ("tree_spacing_m", self.tree_spacing_m),
            ("bush_spacing_m", self.bush_spacing_m),
        ] {
            r.relation(
                lo.is_finite() && hi.is_finite() && 0.0 < lo && lo <= hi,
                format!("`{key}` = [{lo}, {hi}]: must be 0 < lo <= hi"),
            );
        }
        r.relation(
            self.cruise_speed_min_mps <= self.cruise_speed_max_mps,
            format!(
                "`cruise_speed_min_mps` = {} is above `cruise_speed_max_mps` = {}",
                self.cruise_speed_min_mps, self.cruise_speed_max_mps
            ),
        );
        r.at_least("rays", self.rays, 1);
        r.within(
            "azimuth_fov_deg",
            self.azimuth_fov_deg,
            f64::MIN_POSITIVE,
            360.0,
            true,
        );
        r.finish()
    }

    /// A built-in profile: its file in `configs/synth/`, embedded at build time (the files are the
    /// one source of the presets; a malformed one fails every test that generates data).
    pub fn preset(name: ProfileName) -> Profile {
        let text = match name {
            ProfileName::VodLike => include_str!("../../../../configs/synth/vod-like.toml"),
            ProfileName::Easy => include_str!("../../../../configs/synth/easy.toml"),
            ProfileName::Hard => include_str!("../../../../configs/synth/hard.toml"),
            ProfileName::Auto2d => include_str!("../../../../configs/synth/auto-2d.toml"),
        };
        let origin = format!("configs/synth/{}.toml", name.name());
        Profile::parse(text, origin.as_ref())
            .unwrap_or_else(|e| panic!("the embedded profile does not parse: {e}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_parses() {
        for name in [
            ProfileName::VodLike,
            ProfileName::Easy,
            ProfileName::Hard,
            ProfileName::Auto2d,
        ] {
            Profile::preset(name).check_ranges().unwrap();
        }
    }

    /// A value out of its range is refused naming the file and the key.
    #[test]
    fn values_out_of_range_are_refused_naming_file_and_key() {
        let dir = tempfile::tempdir().unwrap();
        let good = toml::to_string(&Profile::preset(ProfileName::VodLike)).unwrap();
        for (from, to, key) in [
            (
                "facade_gap_prob = 0.1",
                "facade_gap_prob = 1.5",
                "facade_gap_prob",
            ),
            ("rays = ", "rays = 0 #", "rays"),
            ("range_noise_m = ", "range_noise_m = nan #", "range_noise_m"),
            (
                "curve_radius_m = [",
                "curve_radius_m = [900.0, 10.0] #",
                "curve_radius_m",
            ),
        ] {
            assert!(good.contains(from), "{from}");
            let path = dir.path().join("p.toml");
            std::fs::write(&path, good.replacen(from, to, 1)).unwrap();
            let err = Profile::read(&path).unwrap_err().to_string();
            assert!(err.contains("p.toml") && err.contains(key), "{err}");
        }
    }
}
