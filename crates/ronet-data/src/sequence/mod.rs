//! Sequences of consecutive radar frames with ground-truth poses, from a VoD root
//! (docs/architecture.md §2.1–2.2) or from radar-sequence folders (§2.3), with gap/jump detection
//! that splits a sequence and reports it.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::clips::{ClipTable, Split};
use crate::cloud::{Field, PointCloud};
use crate::error::{DataError, Result};
use crate::geometry::{Pose, inverse};
use crate::preprocess::CropConfig;
use crate::radar_sequence::RadarSequenceDir;
use crate::vod::{Calib, VodRoot};

mod cuts;
use cuts::{Candidate, Run, Unusable, median_spacing, split_runs};
pub use cuts::{MAX_GAP_FACTOR, MAX_STEP_DEG, MAX_STEP_M, SequenceCut, SplitReason, is_part_of};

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

    /// Splits every sequence at the frames that `crop` leaves without a point, as a
    /// missing frame splits it, and records each in `cuts`: training, validation and evaluation
    /// read the same frames, and one unusable frame never stops them. Reads every frame once.
    pub fn split_at_empty_frames(mut self, crop: &CropConfig) -> Result<SequenceSet> {
        let mut sequences = Vec::with_capacity(self.sequences.len());
        for seq in std::mem::take(&mut self.sequences) {
            let mut slots = Vec::with_capacity(seq.len());
            let mut any_empty = false;
            for (k, frame) in seq.frames.iter().enumerate() {
                let cropped = crop.apply(&seq.read_frame(k)?, frame.calib.as_deref());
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
    // Each frame absent from `frames/` splits the sequence; a `frames/` that cannot be listed (a
    // link loop, no permission) is an error, not a sequence of missing frames.
    let frames_dir = dir.dir.join("frames");
    std::fs::read_dir(&frames_dir).map_err(|e| DataError::io(&frames_dir, e))?;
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
            let message = match std::env::current_dir() {
                Ok(cwd) if path.is_relative() => format!(
                    "no such file or directory (looked for {}: a relative data root is taken from \
                     the working directory; run from the folder it is relative to, or give it as \
                     an absolute path)",
                    cwd.join(path).display()
                ),
                _ => "no such file or directory".into(),
            };
            return Err(DataError::Missing {
                path: path.to_owned(),
                message,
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
                let mut names: HashMap<String, &PathBuf> = HashMap::new();
                for dir in dirs {
                    let seq = RadarSequenceDir::open(dir)?;
                    // A copy or a link of a folder would be scored, and averaged, twice.
                    if let Some(first) = names.insert(seq.meta.name.clone(), dir) {
                        return Err(DataError::InvalidArgument {
                            path: dir.join("sequence.toml"),
                            message: format!(
                                "sequence `{}` again (also in {}); each sequence of a root needs \
                                 its own name: remove the copy or rename one",
                                seq.meta.name,
                                first.display()
                            ),
                        });
                    }
                    folder_sequences(&seq, &mut set)?;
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
