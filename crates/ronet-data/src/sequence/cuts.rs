//! Where a sequence is cut instead of bridged: missing frames, frames the crop empties, time gaps
//! over [`MAX_GAP_FACTOR`] times the median spacing and pose steps over [`MAX_STEP_M`] /
//! [`MAX_STEP_DEG`]; each cut is reported as a [`SequenceCut`] and the parts are named `clip.1`, ….

use serde::Serialize;

use super::{FrameRef, Sequence};
use crate::clips::Split;
use crate::cloud::Field;
use crate::geometry::{Pose, inverse, rotation_angle, translation};

/// The largest plausible motion between consecutive frames; a bigger step splits the sequence.
pub const MAX_STEP_M: f64 = 3.0;
pub const MAX_STEP_DEG: f64 = 15.0;
/// A time gap between consecutive frames of more than this many times the sequence's median
/// spacing splits it like a missing frame (a short drop-out, e.g. nuScenes' 0.16 s at 13 Hz, is
/// bridged with the real dt instead).
pub const MAX_GAP_FACTOR: f64 = 2.5;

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
pub(super) struct Candidate {
    pub(super) frame: FrameRef,
    pub(super) world_from_radar: Pose,
}

/// A frame that is on disk, or why one cannot be used.
pub(super) type Slot = std::result::Result<Candidate, Unusable>;

/// A frame [`split_runs`] cuts a sequence at, by its name.
pub(super) enum Unusable {
    /// Not on disk; consecutive missing frames make one cut.
    Missing(String),
    /// On disk, but the crop leaves no point of it.
    Empty(String),
}

/// What [`split_runs`] cuts: a named run of frame slots.
pub(super) struct Run<'a> {
    pub(super) name: &'a str,
    pub(super) split: Split,
    pub(super) fields: &'a [Field],
    /// The median time between consecutive frames (adjacent slots both on disk), which
    /// [`MAX_GAP_FACTOR`] times cuts at; `None` with fewer than two such frames.
    pub(super) median_spacing_s: Option<f64>,
}

/// The median time between consecutive slots that are both usable.
pub(super) fn median_spacing(slots: &[Slot]) -> Option<f64> {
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
pub(super) fn split_runs(
    run: Run<'_>,
    frames: Vec<Slot>,
    cuts: &mut Vec<SequenceCut>,
) -> Vec<Sequence> {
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
