//! Sequences of consecutive radar frames with ground-truth poses, from a VoD root
//! (docs/architecture.md §2.1–2.2) or from radar-sequence folders (§2.3), with gap/jump detection
//! that splits a sequence and reports it.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::Serialize;

use crate::clips::{ClipTable, Split};
use crate::cloud::{Field, PointCloud};
use crate::error::{DataError, Result};
use crate::geometry::{Pose, inverse, rotation_angle, translation};
use crate::preprocess::PreprocessConfig;
use crate::radar_sequence::RadarSequenceDir;
use crate::vod::{Calib, VodRoot};

/// The largest plausible motion between consecutive frames; a bigger step splits the sequence.
pub const MAX_STEP_M: f64 = 3.0;
pub const MAX_STEP_DEG: f64 = 15.0;
/// A time gap between consecutive frames of more than this many times the sequence's median
/// spacing splits it like a missing frame (a short drop-out, e.g. nuScenes' 0.16 s at 13 Hz, is
/// bridged with the real dt instead).
pub const MAX_GAP_FACTOR: f64 = 2.5;
/// The frame rate of VoD's radar (and of the synthetic VoD trees), which store no timestamps: frame
/// `id` is at `id / VOD_FRAME_RATE_HZ` seconds.
pub const VOD_FRAME_RATE_HZ: f64 = 13.0;

/// One frame of a sequence: where its points are and how they map into the camera.
#[derive(Debug, Clone)]
pub struct FrameRef {
    /// The frame's name as on disk (`01047` for VoD, `000012` for radar-sequence folders).
    pub name: String,
    pub radar_path: PathBuf,
    /// Camera calibration for the FoV crop; `None` where the source has none (already cropped data).
    pub calib: Option<Arc<Calib>>,
    /// When the scan was taken, in seconds (`timestamps.txt` of a radar-sequence folder, else the
    /// frame's index over the nominal frame rate).
    pub time_s: f64,
}

/// Consecutive frames with poses: `poses[k]` is radar frame k in radar frame 0 (`first_from_radar_k`).
#[derive(Debug, Clone)]
pub struct Sequence {
    pub name: String,
    pub split: Split,
    pub fields: Vec<Field>,
    pub frames: Vec<FrameRef>,
    pub poses: Vec<Pose>,
}

impl Sequence {
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Number of (k, k+1) pairs.
    pub fn pair_count(&self) -> usize {
        self.len().saturating_sub(1)
    }

    /// Target of pair k: `T = radar_{k+1}_from_radar_k = inv(P_{k+1}) · P_k` (maps frame-k points into
    /// frame k+1; docs/architecture.md §2.5).
    pub fn target(&self, k: usize) -> Pose {
        inverse(&self.poses[k + 1]) * self.poses[k]
    }

    /// Ground-truth path length in metres (sum of consecutive position distances).
    pub fn path_length_m(&self) -> f64 {
        crate::geometry::path_length(&self.poses)
    }

    pub fn read_frame(&self, k: usize) -> Result<PointCloud> {
        PointCloud::read_bin(&self.frames[k].radar_path, &self.fields)
    }
}

/// Why a sequence was cut.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SplitReason {
    /// Frames `first..=last` (names as on disk) are missing.
    MissingFrames {
        first: String,
        last: String,
        count: usize,
    },
    PoseJump {
        from: String,
        to: String,
        step_m: f64,
        step_deg: f64,
    },
    /// The crop left frame `frame` without a point.
    EmptyAfterCrop { frame: String },
    /// No scan for `gap_s` seconds between frames `from` and `to`, more than [`MAX_GAP_FACTOR`]
    /// times the sequence's median spacing `median_s`.
    TimeGap {
        from: String,
        to: String,
        gap_s: f64,
        median_s: f64,
    },
}

/// One place where a sequence was cut instead of bridged.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SequenceCut {
    pub sequence: String,
    #[serde(flatten)]
    pub reason: SplitReason,
}

impl std::fmt::Display for SequenceCut {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.reason {
            SplitReason::MissingFrames {
                first,
                last,
                count: 1,
            } if first == last => {
                write!(
                    f,
                    "{}: frame {first} is missing; sequence split there",
                    self.sequence
                )
            }
            SplitReason::MissingFrames { first, last, count } => {
                write!(
                    f,
                    "{}: {count} frames {first}..{last} are missing; sequence split there",
                    self.sequence
                )
            }
            SplitReason::PoseJump {
                from,
                to,
                step_m,
                step_deg,
            } => write!(
                f,
                "{}: pose jumps {step_m:.2} m / {step_deg:.1} deg from frame {from} to {to} \
                 (limit {MAX_STEP_M} m / {MAX_STEP_DEG} deg); sequence split there",
                self.sequence
            ),
            SplitReason::EmptyAfterCrop { frame } => write!(
                f,
                "{}: frame {frame} has no point left after the crop; sequence split there",
                self.sequence
            ),
            SplitReason::TimeGap {
                from,
                to,
                gap_s,
                median_s,
            } => write!(
                f,
                "{}: no scan for {gap_s:.3} s from frame {from} to {to} (more than \
                 {MAX_GAP_FACTOR}x the median spacing of {median_s:.4} s); sequence split there",
                self.sequence
            ),
        }
    }
}

/// The sequences of a data root plus every cut that was made.
#[derive(Debug, Clone, Default)]
pub struct SequenceSet {
    pub sequences: Vec<Sequence>,
    pub cuts: Vec<SequenceCut>,
    /// Clips of the table with no frame on disk at all (e.g. a partial download).
    pub absent_clips: Vec<String>,
}

impl SequenceSet {
    pub fn by_split(&self, split: Split) -> impl Iterator<Item = &Sequence> {
        self.sequences.iter().filter(move |s| s.split == split)
    }

    /// Splits every sequence at the frames that `preprocess`'s crop leaves without a point, as a
    /// missing frame splits it, and records each in `cuts`: training, validation and evaluation
    /// read the same frames, and one unusable frame never stops them. Reads every frame once.
    pub fn split_at_empty_frames(mut self, preprocess: &PreprocessConfig) -> Result<SequenceSet> {
        let mut sequences = Vec::with_capacity(self.sequences.len());
        for seq in std::mem::take(&mut self.sequences) {
            let mut slots = Vec::with_capacity(seq.len());
            let mut any_empty = false;
            for (k, frame) in seq.frames.iter().enumerate() {
                let cropped = preprocess.crop(&seq.read_frame(k)?, frame.calib.as_deref());
                any_empty |= cropped.is_empty();
                slots.push(if cropped.is_empty() {
                    Err(Unusable::Empty(frame.name.clone()))
                } else {
                    Ok(Candidate {
                        frame: frame.clone(),
                        world_from_radar: seq.poses[k],
                    })
                });
            }
            if !any_empty {
                sequences.push(seq);
                continue;
            }
            // The steps between the kept frames were checked when the sequence was built, so only
            // the empty frames cut it here.
            let run = Run {
                name: &seq.name,
                split: seq.split,
                fields: &seq.fields,
                // The gaps were cut when the sequence was built.
                median_spacing_s: None,
            };
            sequences.extend(split_runs(run, slots, &mut self.cuts));
        }
        self.sequences = sequences;
        Ok(self)
    }
}

/// Whether sequence `name` is `clip` or one of the parts a split made of it (`clip.1`, `clip.2.1`).
pub fn is_part_of(name: &str, clip: &str) -> bool {
    match name.strip_prefix(clip) {
        Some("") => true,
        Some(rest) => rest
            .strip_prefix('.')
            .is_some_and(|rest| rest.split('.').all(|n| n.parse::<usize>().is_ok())),
        None => false,
    }
}

/// A frame candidate with its pose in some world frame (odom for VoD, frame 0 for folders).
struct Candidate {
    frame: FrameRef,
    world_from_radar: Pose,
}

/// A frame that is on disk, or why one cannot be used.
type Slot = std::result::Result<Candidate, Unusable>;

/// A frame [`split_runs`] cuts a sequence at, by its name.
enum Unusable {
    /// Not on disk; consecutive missing frames make one cut.
    Missing(String),
    /// On disk, but the crop leaves no point of it.
    Empty(String),
}

/// What [`split_runs`] cuts: a named run of frame slots.
struct Run<'a> {
    name: &'a str,
    split: Split,
    fields: &'a [Field],
    /// The median time between consecutive frames (adjacent slots both on disk), which
    /// [`MAX_GAP_FACTOR`] times cuts at; `None` with fewer than two such frames.
    median_spacing_s: Option<f64>,
}

/// The median time between consecutive slots that are both usable.
fn median_spacing(slots: &[Slot]) -> Option<f64> {
    let mut dts: Vec<f64> = slots
        .windows(2)
        .filter_map(|w| match (&w[0], &w[1]) {
            (Ok(a), Ok(b)) => Some(b.frame.time_s - a.frame.time_s),
            _ => None,
        })
        .collect();
    if dts.is_empty() {
        return None;
    }
    dts.sort_by(f64::total_cmp);
    Some(dts[dts.len() / 2])
}

/// Why consecutive frames `prev`, `c` may not be one step: a time gap over [`MAX_GAP_FACTOR`]
/// times the median spacing, else a pose step over [`MAX_STEP_M`] / [`MAX_STEP_DEG`].
fn cut_between(
    prev: &Candidate,
    c: &Candidate,
    median_spacing_s: Option<f64>,
) -> Option<SplitReason> {
    let (from, to) = (prev.frame.name.clone(), c.frame.name.clone());
    let gap_s = c.frame.time_s - prev.frame.time_s;
    if let Some(median_s) = median_spacing_s.filter(|m| gap_s > MAX_GAP_FACTOR * m) {
        return Some(SplitReason::TimeGap {
            from,
            to,
            gap_s,
            median_s,
        });
    }
    let step = inverse(&prev.world_from_radar) * c.world_from_radar;
    let (step_m, step_deg) = (
        translation(&step).norm(),
        rotation_angle(&step).to_degrees(),
    );
    (step_m > MAX_STEP_M || step_deg > MAX_STEP_DEG).then_some(SplitReason::PoseJump {
        from,
        to,
        step_m,
        step_deg,
    })
}

/// Splits runs of frames at missing frames and implausible pose steps. Runs shorter than two frames
/// make no pair and are dropped. Parts are named `name` if there is one, `name.1`, `name.2`... else.
fn split_runs(run: Run<'_>, frames: Vec<Slot>, cuts: &mut Vec<SequenceCut>) -> Vec<Sequence> {
    let Run {
        name,
        split,
        fields,
        median_spacing_s,
    } = run;
    let mut runs: Vec<Vec<Candidate>> = vec![Vec::new()];
    let mut previous_missing = false;
    for slot in frames {
        let c = match slot {
            Ok(c) => c,
            Err(Unusable::Empty(frame)) => {
                cuts.push(SequenceCut {
                    sequence: name.to_owned(),
                    reason: SplitReason::EmptyAfterCrop { frame },
                });
                runs.push(Vec::new());
                previous_missing = false;
                continue;
            }
            Err(Unusable::Missing(frame)) => {
                match cuts.last_mut() {
                    Some(SequenceCut {
                        reason: SplitReason::MissingFrames { last, count, .. },
                        ..
                    }) if previous_missing => {
                        *last = frame;
                        *count += 1;
                    }
                    _ => {
                        let reason = SplitReason::MissingFrames {
                            first: frame.clone(),
                            last: frame,
                            count: 1,
                        };
                        cuts.push(SequenceCut {
                            sequence: name.to_owned(),
                            reason,
                        });
                        runs.push(Vec::new());
                    }
                }
                previous_missing = true;
                continue;
            }
        };
        previous_missing = false;
        let run = runs.last_mut().expect("runs is never empty");
        if let Some(prev) = run.last()
            && let Some(reason) = cut_between(prev, &c, median_spacing_s)
        {
            cuts.push(SequenceCut {
                sequence: name.to_owned(),
                reason,
            });
            runs.push(Vec::new());
        }
        runs.last_mut().expect("runs is never empty").push(c);
    }
    let runs: Vec<Vec<Candidate>> = runs.into_iter().filter(|r| r.len() >= 2).collect();
    let numbered = runs.len() > 1;
    runs.into_iter()
        .enumerate()
        .map(|(i, run)| {
            let first_from_world = inverse(&run[0].world_from_radar);
            let poses = run
                .iter()
                .map(|c| first_from_world * c.world_from_radar)
                .collect();
            Sequence {
                name: if numbered {
                    format!("{name}.{}", i + 1)
                } else {
                    name.to_owned()
                },
                split,
                fields: fields.to_vec(),
                frames: run.into_iter().map(|c| c.frame).collect(),
                poses,
            }
        })
        .collect()
}

/// Builds the sequences of a VoD root from its clip table (`clips.toml` or the built-in one).
pub fn vod_sequences(root: &VodRoot, table: &ClipTable) -> Result<SequenceSet> {
    let mut set = SequenceSet::default();
    let mut last_calib: Option<Arc<Calib>> = None;
    for clip in &table.clips {
        let ids: Vec<u32> = (clip.first_frame..=clip.last_frame).collect();
        if !ids.iter().any(|&id| root.radar_path(id).is_file()) {
            set.absent_clips.push(clip.name.clone());
            continue;
        }
        let mut frames = Vec::with_capacity(ids.len());
        for id in ids {
            if !root.has_frame(id) {
                frames.push(Err(Unusable::Missing(VodRoot::frame_name(id))));
                continue;
            }
            let calib = root.read_calib(id)?;
            let calib = match &last_calib {
                Some(c) if **c == calib => c.clone(),
                _ => Arc::new(calib),
            };
            last_calib = Some(calib.clone());
            let odom_from_camera = root.read_poses(id)?.odom_from_camera;
            frames.push(Ok(Candidate {
                world_from_radar: odom_from_camera * calib.camera_from_radar,
                frame: FrameRef {
                    name: VodRoot::frame_name(id),
                    radar_path: root.radar_path(id),
                    calib: Some(calib),
                    time_s: f64::from(id) / VOD_FRAME_RATE_HZ,
                },
            }));
        }
        let run = Run {
            name: &clip.name,
            split: clip.split,
            fields: &Field::VOD,
            median_spacing_s: median_spacing(&frames),
        };
        set.sequences.extend(split_runs(run, frames, &mut set.cuts));
    }
    Ok(set)
}

/// Builds the sequences of one radar-sequence folder (§2.3).
pub fn folder_sequences(dir: &RadarSequenceDir, set: &mut SequenceSet) -> Result<()> {
    let poses = dir.read_poses()?;
    let times = dir.read_times()?;
    let calib = dir.read_calib()?.map(Arc::new);
    let mut frames = Vec::with_capacity(poses.len());
    for (k, (pose, time_s)) in poses.into_iter().zip(times).enumerate() {
        let path = dir.frame_path(k);
        if !path.is_file() {
            frames.push(Err(Unusable::Missing(RadarSequenceDir::frame_name(k))));
            continue;
        }
        frames.push(Ok(Candidate {
            world_from_radar: pose,
            frame: FrameRef {
                name: RadarSequenceDir::frame_name(k),
                radar_path: path,
                calib: calib.clone(),
                time_s,
            },
        }));
    }
    let run = Run {
        name: &dir.meta.name,
        split: dir.meta.split,
        fields: &dir.fields,
        median_spacing_s: median_spacing(&frames),
    };
    set.sequences.extend(split_runs(run, frames, &mut set.cuts));
    Ok(())
}

/// What kind of data root a path is.
#[derive(Debug, Clone)]
pub enum DataRoot {
    Vod(VodRoot),
    /// One or more radar-sequence folders (the root itself, or its sub-folders).
    Folders(Vec<PathBuf>),
}

impl DataRoot {
    /// Detects the layout: a VoD root, a radar-sequence folder, or a folder of them.
    pub fn open(path: &Path) -> Result<DataRoot> {
        if !path.exists() {
            return Err(DataError::Missing {
                path: path.to_owned(),
                message: "no such file or directory".into(),
            });
        }
        if VodRoot::detect(path) {
            return Ok(DataRoot::Vod(VodRoot::open(path)?));
        }
        if RadarSequenceDir::detect(path) {
            return Ok(DataRoot::Folders(vec![path.to_owned()]));
        }
        let entries = std::fs::read_dir(path).map_err(|e| DataError::io(path, e))?;
        let mut dirs: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| RadarSequenceDir::detect(p))
            .collect();
        if dirs.is_empty() {
            return Err(DataError::UnknownLayout {
                path: path.to_owned(),
            });
        }
        dirs.sort();
        Ok(DataRoot::Folders(dirs))
    }

    /// Every sequence of the root, split at gaps and jumps.
    pub fn sequences(&self) -> Result<SequenceSet> {
        match self {
            DataRoot::Vod(root) => vod_sequences(root, &ClipTable::for_root(&root.root)?),
            DataRoot::Folders(dirs) => {
                let mut set = SequenceSet::default();
                for dir in dirs {
                    folder_sequences(&RadarSequenceDir::open(dir)?, &mut set)?;
                }
                Ok(set)
            }
        }
    }
}

/// Opens a data root and builds its sequences.
pub fn load_sequences(path: &Path) -> Result<SequenceSet> {
    DataRoot::open(path)?.sequences()
}
