//! `ronet-data inspect`: what a data root holds, frame by frame and sequence by sequence.

use std::path::Path;

use serde::Serialize;

use crate::cloud::field_list;
use crate::error::Result;
use crate::preprocess::PreprocessConfig;
use crate::sequence::{DataRoot, SequenceCut, SequenceSet};
use crate::stats::{RealismStats, StatsAccumulator};
use crate::vod::VodRoot;

/// One frame on disk.
#[derive(Debug, Clone, Serialize)]
pub struct FrameInfo {
    pub frame: String,
    /// The sequence the frame belongs to, if any.
    pub sequence: Option<String>,
    pub points_raw: usize,
    /// After the FoV (where a calib exists) and height crop of the default preprocessing.
    pub points_cropped: usize,
    /// Points after sampling to N (N, or 0 for an empty frame).
    pub points_sampled: usize,
    pub empty_after_crop: bool,
}

/// One sequence.
#[derive(Debug, Clone, Serialize)]
pub struct SequenceInfo {
    pub sequence: String,
    pub split: &'static str,
    pub frames: usize,
    pub first_frame: String,
    pub last_frame: String,
    pub path_length_m: f64,
    pub fields: String,
    /// `max z − min z` over the sequence's raw points: 0 for a 2-D sensor (no elevation).
    pub z_span_m: f32,
    /// The median frame rate from the frames' times (`timestamps.txt` where the folder has one).
    pub rate_hz: f64,
    /// The longest time between consecutive frames, in seconds.
    pub max_gap_s: f64,
}

impl SequenceInfo {
    /// A sequence whose points all have the same z: a 2-D sensor, or data with the elevation
    /// dropped (what every 3-D method then cannot observe: z, roll and pitch).
    pub fn has_no_elevation(&self) -> bool {
        self.z_span_m <= 1e-3
    }
}

/// Range of z over the raw points of each sequence, by name.
type ZRanges = std::collections::HashMap<String, (f32, f32)>;

fn add_z(ranges: &mut ZRanges, sequence: &str, cloud: &crate::cloud::PointCloud) {
    let entry = ranges
        .entry(sequence.to_owned())
        .or_insert((f32::INFINITY, f32::NEG_INFINITY));
    for i in 0..cloud.len() {
        let z = cloud.xyz(i)[2];
        entry.0 = entry.0.min(z);
        entry.1 = entry.1.max(z);
    }
}

/// Everything `inspect` reports.
#[derive(Debug, Clone)]
pub struct InspectReport {
    pub layout: &'static str,
    pub frames: Vec<FrameInfo>,
    pub sequences: Vec<SequenceInfo>,
    pub cuts: Vec<SequenceCut>,
    pub absent_clips: Vec<String>,
    pub stats: RealismStats,
}

/// Reads every frame and sequence of a data root.
pub fn inspect(path: &Path, preprocess: &PreprocessConfig) -> Result<InspectReport> {
    let root = DataRoot::open(path)?;
    let set = root.sequences()?;
    let mut acc = StatsAccumulator::default();
    let mut z_ranges = ZRanges::new();
    let frames = match &root {
        DataRoot::Vod(vod) => vod_frames(vod, &set, preprocess, &mut acc, &mut z_ranges)?,
        DataRoot::Folders(_) => folder_frames(&set, preprocess, &mut acc, &mut z_ranges)?,
    };
    for seq in &set.sequences {
        for w in seq.poses.windows(2) {
            acc.add_step(&w[0], &w[1]);
        }
    }
    let sequences = set
        .sequences
        .iter()
        .map(|s| {
            let mut dts: Vec<f64> = s
                .frames
                .windows(2)
                .map(|w| w[1].time_s - w[0].time_s)
                .collect();
            dts.sort_by(f64::total_cmp);
            let (lo, hi) = z_ranges.get(&s.name).copied().unwrap_or((0.0, 0.0));
            SequenceInfo {
                sequence: s.name.clone(),
                split: s.split.name(),
                frames: s.len(),
                first_frame: s.frames[0].name.clone(),
                last_frame: s.frames[s.len() - 1].name.clone(),
                path_length_m: s.path_length_m(),
                fields: field_list(&s.fields),
                z_span_m: if hi >= lo { hi - lo } else { 0.0 },
                rate_hz: 1.0 / dts[dts.len() / 2],
                max_gap_s: dts[dts.len() - 1],
            }
        })
        .collect();
    Ok(InspectReport {
        layout: if matches!(root, DataRoot::Vod(_)) {
            "vod"
        } else {
            "radar-sequence folders"
        },
        frames,
        sequences,
        cuts: set.cuts,
        absent_clips: set.absent_clips,
        stats: acc.finish(),
    })
}

fn frame_info(
    frame: String,
    sequence: Option<String>,
    raw: usize,
    cropped: usize,
    n: usize,
) -> FrameInfo {
    FrameInfo {
        frame,
        sequence,
        points_raw: raw,
        points_cropped: cropped,
        points_sampled: if cropped > 0 { n } else { 0 },
        empty_after_crop: cropped == 0,
    }
}

/// Every radar file of a VoD root, including frames outside any clip.
fn vod_frames(
    vod: &VodRoot,
    set: &SequenceSet,
    preprocess: &PreprocessConfig,
    acc: &mut StatsAccumulator,
    z_ranges: &mut ZRanges,
) -> Result<Vec<FrameInfo>> {
    let owner: std::collections::HashMap<&str, &str> = set
        .sequences
        .iter()
        .flat_map(|s| {
            s.frames
                .iter()
                .map(move |f| (f.name.as_str(), s.name.as_str()))
        })
        .collect();
    let mut out = Vec::new();
    for id in vod.frame_ids()? {
        let raw = vod.read_radar(id)?;
        let calib = vod.read_calib(id)?;
        let cropped = preprocess.crop(&raw, Some(&calib));
        acc.add_frame(&raw, &cropped, None);
        let name = VodRoot::frame_name(id);
        let sequence = owner.get(name.as_str()).map(|s| s.to_string());
        if let Some(seq) = &sequence {
            add_z(z_ranges, seq, &raw);
        }
        out.push(frame_info(
            name,
            sequence,
            raw.len(),
            cropped.len(),
            preprocess.num_points,
        ));
    }
    Ok(out)
}

fn folder_frames(
    set: &SequenceSet,
    preprocess: &PreprocessConfig,
    acc: &mut StatsAccumulator,
    z_ranges: &mut ZRanges,
) -> Result<Vec<FrameInfo>> {
    let mut out = Vec::new();
    for seq in &set.sequences {
        for (k, frame) in seq.frames.iter().enumerate() {
            let raw = seq.read_frame(k)?;
            add_z(z_ranges, &seq.name, &raw);
            let cropped = preprocess.crop(&raw, frame.calib.as_deref());
            acc.add_frame(&raw, &cropped, None);
            out.push(frame_info(
                frame.name.clone(),
                Some(seq.name.clone()),
                raw.len(),
                cropped.len(),
                preprocess.num_points,
            ));
        }
    }
    Ok(out)
}

impl InspectReport {
    /// JSON Lines: one object per frame, per sequence, per cut, then a summary.
    pub fn to_json_lines(&self) -> String {
        let mut lines = Vec::new();
        let tagged = |kind: &str, v: serde_json::Value| {
            let mut v = v;
            v.as_object_mut()
                .expect("reports serialise to objects")
                .insert("kind".into(), kind.into());
            v.to_string()
        };
        for f in &self.frames {
            lines.push(tagged(
                "frame",
                serde_json::to_value(f).expect("frame info serialises"),
            ));
        }
        for s in &self.sequences {
            lines.push(tagged(
                "sequence",
                serde_json::to_value(s).expect("sequence info serialises"),
            ));
        }
        for c in &self.cuts {
            let mut v = serde_json::to_value(c).expect("cut serialises");
            v.as_object_mut()
                .expect("object")
                .insert("message".into(), c.to_string().into());
            lines.push(tagged("cut", v));
        }
        let summary = serde_json::json!({
            "layout": self.layout,
            "frames": self.frames.len(),
            "sequences": self.sequences.len(),
            "empty_frames": self.frames.iter().filter(|f| f.empty_after_crop).count(),
            "absent_clips": self.absent_clips,
            "stats": self.stats,
        });
        lines.push(tagged("summary", summary));
        lines.join("\n") + "\n"
    }

    /// A human-readable report.
    pub fn to_text(&self) -> String {
        use std::fmt::Write as _;
        let mut out = String::new();
        let empty = self.frames.iter().filter(|f| f.empty_after_crop).count();
        let _ = writeln!(
            out,
            "layout: {}; {} frames on disk, {} empty after cropping",
            self.layout,
            self.frames.len(),
            empty
        );
        if self.frames.len() <= 20 {
            let _ = writeln!(
                out,
                "\n| frame | sequence | raw | cropped |\n|---|---|---|---|"
            );
            for f in &self.frames {
                let seq = f.sequence.as_deref().unwrap_or("-");
                let _ = writeln!(
                    out,
                    "| {} | {} | {} | {} |",
                    f.frame, seq, f.points_raw, f.points_cropped
                );
            }
        }
        let _ = writeln!(
            out,
            "\n{} sequences:\n| sequence | split | frames | first | last | path (m) | rate (Hz) | longest gap (s) | elevation |\n|---|---|---|---|---|---|---|---|---|",
            self.sequences.len()
        );
        for s in &self.sequences {
            let elevation = if s.has_no_elevation() {
                "none (2-D: z is constant)".to_owned()
            } else {
                format!("z span {:.1} m", s.z_span_m)
            };
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {:.1} | {:.2} | {:.3} | {} |",
                s.sequence,
                s.split,
                s.frames,
                s.first_frame,
                s.last_frame,
                s.path_length_m,
                s.rate_hz,
                s.max_gap_s,
                elevation
            );
        }
        let flat: Vec<&str> = self
            .sequences
            .iter()
            .filter(|s| s.has_no_elevation())
            .map(|s| s.sequence.as_str())
            .collect();
        if !flat.is_empty() {
            let _ = writeln!(
                out,
                "note: {} of {} sequences have no elevation ({}): a 2-D sensor; z, roll and pitch cannot be observed from them",
                flat.len(),
                self.sequences.len(),
                flat.join(", ")
            );
        }
        for c in &self.cuts {
            let _ = writeln!(out, "cut: {c}");
        }
        if !self.absent_clips.is_empty() {
            let _ = writeln!(
                out,
                "clips with no frames on disk: {}",
                self.absent_clips.join(", ")
            );
        }
        let _ = writeln!(
            out,
            "\nstatistics (default crop):\n{}",
            self.stats.to_table()
        );
        out
    }
}
