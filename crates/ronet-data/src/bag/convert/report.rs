//! What `convert` did, as the one line `ronet-data convert` prints.

use std::fmt::Write as _;
use std::path::PathBuf;

use crate::bag::{Clock, Truncation};
use crate::cloud::{Field, field_list};

/// What [`convert`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvertReport {
    pub out: PathBuf,
    pub topic: String,
    pub frame_id: String,
    pub fields: Vec<Field>,
    /// Scans read from the topic.
    pub scans: usize,
    /// Scans in the folder.
    pub frames: usize,
    pub dropped_non_finite_points: usize,
    /// Scans left out because the ground truth does not cover their stamp: before, after.
    pub outside_ground_truth: (usize, usize),
    /// Scans left out because an earlier scan has the same stamp.
    pub duplicate_stamps: usize,
    pub truncation: Option<Truncation>,
    /// Whether the folder has poses (a ground-truth topic was given).
    pub ground_truth: bool,
    /// The clock that timed the scans, and why when `--stamps auto` did not take the header's.
    pub clock: Clock,
    pub stamp_note: Option<String>,
}

impl ConvertReport {
    pub fn to_text(&self) -> String {
        let mut out = format!(
            "{}: {} frames from {} scans of {} (frame `{}`, fields [{}])",
            self.out.display(),
            self.frames,
            self.scans,
            self.topic,
            self.frame_id,
            field_list(&self.fields)
        );
        let (before, after) = self.outside_ground_truth;
        if before + after > 0 {
            let _ = write!(
                out,
                "; {before} scans before and {after} after the ground truth's time range left out"
            );
        }
        if self.duplicate_stamps > 0 {
            let _ = write!(
                out,
                "; {} scans with a repeated stamp left out",
                self.duplicate_stamps
            );
        }
        if self.dropped_non_finite_points > 0 {
            let _ = write!(
                out,
                "; {} points with non-finite coordinates dropped",
                self.dropped_non_finite_points
            );
        }
        if let Some(note) = &self.stamp_note {
            let _ = write!(out, "; note: {note}");
        } else if self.clock == Clock::Receive {
            out.push_str("; scans timed by the bag's record times");
        }
        if !self.ground_truth {
            out.push_str("; no ground truth (no --gt-topic): no poses.txt, nothing to score");
        }
        if let Some(t) = &self.truncation {
            let _ = write!(
                out,
                "; the bag is truncated at byte {} ({}): the scans before it are kept",
                t.offset, t.message
            );
        }
        out
    }
}
