//! Realism statistics of radar data (docs/architecture.md §2.6), for synthetic and real data alike,
//! printed next to the real VoD targets of `../shared/data/REAL_STATS.md`.

use std::fmt::Write as _;

use serde::Serialize;

use crate::cloud::{Field, PointCloud};
use crate::geometry::{Pose, inverse, translation, yaw};

/// Collects per-frame and per-point quantities.
#[derive(Debug, Default, Clone)]
pub struct StatsAccumulator {
    points_per_frame: Vec<f64>,
    range_m: Vec<f64>,
    z_m: Vec<f64>,
    azimuth_deg: Vec<f64>,
    rcs_dbsm: Vec<f64>,
    static_abs_v_r_compensated: Vec<f64>,
    raw_points: usize,
    raw_within_32deg: usize,
    step_m: Vec<f64>,
    abs_yaw_deg: Vec<f64>,
}

impl StatsAccumulator {
    /// Adds one frame: the raw cloud, the cropped cloud, and which raw points are static (if known).
    pub fn add_frame(
        &mut self,
        raw: &PointCloud,
        cropped: &PointCloud,
        is_static: Option<&[bool]>,
    ) {
        self.points_per_frame.push(cropped.len() as f64);
        for i in 0..cropped.len() {
            let [x, y, z] = cropped.xyz(i).map(f64::from);
            self.range_m.push((x * x + y * y + z * z).sqrt());
            self.z_m.push(z);
            self.azimuth_deg.push(y.atan2(x).to_degrees());
        }
        let rcs = raw.column(Field::Rcs);
        let vc = raw.column(Field::VrCompensated);
        for i in 0..raw.len() {
            let p = raw.point(i);
            self.raw_points += 1;
            if p[1].atan2(p[0]).to_degrees().abs() <= 32.0 {
                self.raw_within_32deg += 1;
            }
            if let Some(c) = rcs {
                self.rcs_dbsm.push(p[c] as f64);
            }
            if let (Some(c), Some(mask)) = (vc, is_static)
                && mask[i]
            {
                self.static_abs_v_r_compensated.push((p[c] as f64).abs());
            }
        }
    }

    /// Adds the ego motion between two consecutive poses (`first_from_k`, `first_from_k+1`).
    pub fn add_step(&mut self, prev: &Pose, next: &Pose) {
        let step = inverse(prev) * next;
        self.step_m.push(translation(&step).norm());
        self.abs_yaw_deg.push(yaw(&step).to_degrees().abs());
    }

    pub fn finish(&self) -> RealismStats {
        let q = |v: &[f64]| Quantiles::of(v);
        RealismStats {
            target: RealTarget::Vod,
            frames: self.points_per_frame.len(),
            points_per_frame: q(&self.points_per_frame),
            range_m: q(&self.range_m),
            z_m: q(&self.z_m),
            azimuth_deg: q(&self.azimuth_deg),
            rcs_dbsm: (!self.rcs_dbsm.is_empty()).then(|| q(&self.rcs_dbsm)),
            static_abs_v_r_compensated: (!self.static_abs_v_r_compensated.is_empty())
                .then(|| q(&self.static_abs_v_r_compensated)),
            raw_fraction_within_32deg: self.raw_within_32deg as f64 / self.raw_points.max(1) as f64,
            step_m: q(&self.step_m),
            abs_yaw_deg: q(&self.abs_yaw_deg),
        }
    }
}

/// p5, p10, p25, p50, p75, p90, p95 of a sample (nearest-rank on the sorted values).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Quantiles {
    pub p5: f64,
    pub p10: f64,
    pub p25: f64,
    pub p50: f64,
    pub p75: f64,
    pub p90: f64,
    pub p95: f64,
    pub max: f64,
}

impl Quantiles {
    pub fn of(values: &[f64]) -> Quantiles {
        if values.is_empty() {
            return Quantiles::default();
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let at = |p: f64| v[((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
        Quantiles {
            p5: at(0.05),
            p10: at(0.10),
            p25: at(0.25),
            p50: at(0.5),
            p75: at(0.75),
            p90: at(0.90),
            p95: at(0.95),
            max: v[v.len() - 1],
        }
    }
}

/// Which real data the statistics are compared with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RealTarget {
    /// The VoD radar (`../shared/data/REAL_STATS.md`).
    #[default]
    Vod,
    /// The forward-looking 2-D radars of `../shared/data/doppler-real` (RadarScenes radar2 and
    /// radar3, the three nuScenes front-radar scenes; `ronet-data inspect` over those five).
    Automotive2d,
}

impl RealTarget {
    fn name(self) -> &'static str {
        match self {
            RealTarget::Vod => "real VoD",
            RealTarget::Automotive2d => "real 2-D radar",
        }
    }
}

/// The statistics of docs/architecture.md §2.6.
#[derive(Debug, Clone, Serialize)]
pub struct RealismStats {
    /// What [`Self::within_targets`] and the table compare with.
    pub target: RealTarget,
    pub frames: usize,
    /// After the FoV + height crop.
    pub points_per_frame: Quantiles,
    pub range_m: Quantiles,
    pub z_m: Quantiles,
    pub azimuth_deg: Quantiles,
    /// Raw points (before cropping), where the data has RCS.
    pub rcs_dbsm: Option<Quantiles>,
    /// |v_r_compensated| of raw static points, where known.
    pub static_abs_v_r_compensated: Option<Quantiles>,
    pub raw_fraction_within_32deg: f64,
    pub step_m: Quantiles,
    pub abs_yaw_deg: Quantiles,
}

/// One row of the comparison: a measured value, the real value and the accepted band.
struct Check {
    name: &'static str,
    value: f64,
    real: &'static str,
    lo: f64,
    hi: f64,
}

impl Check {
    fn new(name: &'static str, value: f64, real: &'static str, lo: f64, hi: f64) -> Check {
        Check {
            name,
            value,
            real,
            lo,
            hi,
        }
    }
}

impl RealismStats {
    fn checks(&self) -> Vec<Check> {
        match self.target {
            RealTarget::Vod => self.vod_checks(),
            RealTarget::Automotive2d => self.automotive_2d_checks(),
        }
    }

    /// Against the five forward-looking real 2-D sequences (4,007 frames; inspect's default crop,
    /// which has no FoV crop there): points/frame p5 125, p50 203; range p10 8.4, p50 32.0, p90
    /// 75.8 m; z 0; ego step p50 1.32 m; RCS p5 −22.2, p50 −6.3, p95 13.5 dBsm.
    fn automotive_2d_checks(&self) -> Vec<Check> {
        let c = Check::new;
        let mut rows = vec![
            c(
                "points/frame p5",
                self.points_per_frame.p5,
                "125",
                80.0,
                f64::INFINITY,
            ),
            c(
                "points/frame p50",
                self.points_per_frame.p50,
                "203",
                150.0,
                260.0,
            ),
            c(
                "range p10 (m)",
                self.range_m.p10,
                "8.4",
                8.4 * 0.7,
                8.4 * 1.3,
            ),
            c(
                "range p50 (m)",
                self.range_m.p50,
                "32.0",
                32.0 * 0.7,
                32.0 * 1.3,
            ),
            c(
                "range p90 (m)",
                self.range_m.p90,
                "75.8",
                75.8 * 0.7,
                75.8 * 1.3,
            ),
            c("z p5 (m)", self.z_m.p5, "0", -1e-3, 1e-3),
            c("z p95 (m)", self.z_m.p95, "0", -1e-3, 1e-3),
            c("ego step p50 (m)", self.step_m.p50, "1.32", 0.9, 1.6),
        ];
        if let Some(r) = &self.rcs_dbsm {
            rows.push(c("RCS p5 (dBsm)", r.p5, "-22.2", -28.0, -16.0));
            rows.push(c("RCS p50 (dBsm)", r.p50, "-6.3", -11.0, -2.0));
            rows.push(c("RCS p95 (dBsm)", r.p95, "13.5", 8.0, 18.0));
        }
        rows
    }

    fn vod_checks(&self) -> Vec<Check> {
        let c = Check::new;
        let mut rows = vec![
            c(
                "points/frame p5",
                self.points_per_frame.p5,
                "134",
                100.0,
                f64::INFINITY,
            ),
            c(
                "points/frame p50",
                self.points_per_frame.p50,
                "230",
                200.0,
                260.0,
            ),
            c(
                "range p10 (m)",
                self.range_m.p10,
                "7.0",
                7.0 * 0.7,
                7.0 * 1.3,
            ),
            c(
                "range p50 (m)",
                self.range_m.p50,
                "24.2",
                24.0 * 0.7,
                24.0 * 1.3,
            ),
            c(
                "range p90 (m)",
                self.range_m.p90,
                "65",
                65.0 * 0.7,
                65.0 * 1.3,
            ),
            c("z p5 (m)", self.z_m.p5, "-2.09", -2.7, -1.5),
            c("z p95 (m)", self.z_m.p95, "2.31", 1.7, 2.9),
            c("ego step p50 (m)", self.step_m.p50, "0.30", 0.2, 0.4),
        ];
        if let Some(r) = &self.rcs_dbsm {
            rows.push(c("RCS p5 (dBsm)", r.p5, "-40 .. -33", -46.0, -30.0));
            rows.push(c("RCS p50 (dBsm)", r.p50, "-15 .. -10", -17.0, -8.0));
            rows.push(c("RCS p95 (dBsm)", r.p95, "+2 .. +15", 0.0, 16.0));
        }
        if let Some(v) = &self.static_abs_v_r_compensated {
            rows.push(c("static |v_r_comp| p95 (m/s)", v.p95, "~0.1", 0.0, 0.2));
        }
        rows
    }

    /// True if every checked quantity is inside its target band.
    pub fn within_targets(&self) -> bool {
        self.checks()
            .iter()
            .all(|c| (c.lo..=c.hi).contains(&c.value))
    }

    /// The names of the quantities outside their band.
    pub fn failures(&self) -> Vec<&'static str> {
        self.checks()
            .into_iter()
            .filter(|c| !(c.lo..=c.hi).contains(&c.value))
            .map(|c| c.name)
            .collect()
    }

    /// A Markdown table: measured value, real VoD value, target band, ok.
    pub fn to_table(&self) -> String {
        let mut out = format!(
            "| quantity | this data | {} | target | ok |\n|---|---|---|---|---|\n",
            self.target.name()
        );
        for c in self.checks() {
            let band = match (c.lo.is_finite(), c.hi.is_finite()) {
                (true, true) => format!("{:.2} .. {:.2}", c.lo, c.hi),
                (true, false) => format!(">= {:.0}", c.lo),
                _ => format!("<= {:.2}", c.hi),
            };
            let ok = if (c.lo..=c.hi).contains(&c.value) {
                "yes"
            } else {
                "NO"
            };
            let _ = writeln!(
                out,
                "| {} | {:.2} | {} | {} | {} |",
                c.name, c.value, c.real, band, ok
            );
        }
        let q = |q: &Quantiles| {
            format!(
                "{:.2} / {:.2} / {:.2} / {:.2} / {:.2}",
                q.p5, q.p25, q.p50, q.p75, q.p95
            )
        };
        let _ = writeln!(out, "\nframes: {}; p5/p25/p50/p75/p95:", self.frames);
        let _ = writeln!(
            out,
            "- points/frame: {} (real 134 / 179 / 230 / 286 / 390)",
            q(&self.points_per_frame)
        );
        let _ = writeln!(
            out,
            "- range (m): {} (real 5.1 / 12.6 / 24.2 / 42.9 / 77.3)",
            q(&self.range_m)
        );
        let _ = writeln!(
            out,
            "- z (m): {} (real -2.09 / -0.78 / -0.32 / 0.50 / 2.31)",
            q(&self.z_m)
        );
        let _ = writeln!(
            out,
            "- azimuth (deg): {} (real p5 -31.5, p50 -2.2, p95 30.2)",
            q(&self.azimuth_deg)
        );
        let _ = writeln!(
            out,
            "- ego step (m): {} max {:.2} (real 0.00 / 0.14 / 0.30 / 0.49 / 0.88, max 1.23)",
            q(&self.step_m),
            self.step_m.max
        );
        let _ = writeln!(
            out,
            "- |yaw| per frame (deg): {} max {:.2} (real p50 0.09, p75 0.26, p95 1.59, max 5.1)",
            q(&self.abs_yaw_deg),
            self.abs_yaw_deg.max
        );
        if let Some(r) = &self.rcs_dbsm {
            let _ = writeln!(
                out,
                "- RCS, raw points (dBsm): {} (real p5 -40..-33, p50 -15..-10, p95 +2..+15)",
                q(r)
            );
        }
        let _ = writeln!(
            out,
            "- raw points within ±32° azimuth: {:.0} % (real about 80 %)",
            100.0 * self.raw_fraction_within_32deg
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_ramp() {
        let v: Vec<f64> = (0..=100).map(f64::from).collect();
        let q = Quantiles::of(&v);
        assert_eq!((q.p5, q.p50, q.p95, q.max), (5.0, 50.0, 95.0, 100.0));
        assert_eq!(Quantiles::of(&[]), Quantiles::default());
    }
}
