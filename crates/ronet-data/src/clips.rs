//! The VoD clip table and the paper's train/test split (docs/architecture.md §2.2), overridable by
//! `clips.toml`.
//!
//! Source: the View-of-Delft odometry clip lists as used by the CAO-RONet release
//! (`preprocess/odometry_split_info.yaml`, frame ranges of the 24 contiguous VoD clips); the paper's
//! sequence numbers 00..23 are the clips' indices in this order, and its test set is
//! {00, 03, 04, 07, 23} = {delft_1, delft_4, delft_6, delft_9, delft_27}.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};

/// Which part of the experiment a sequence belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    Train,
    Test,
    /// Neither (e.g. a radar-sequence folder without a `split` key).
    Unassigned,
}

impl Split {
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
            Split::Unassigned => "unassigned",
        }
    }
}

/// One clip: a contiguous, inclusive range of VoD frame ids.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClipSpec {
    pub name: String,
    pub first_frame: u32,
    pub last_frame: u32,
    pub split: Split,
}

/// The clip table of a data root.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClipTable {
    /// Where the table comes from (free text, kept for reports).
    #[serde(default)]
    pub source: String,
    #[serde(rename = "clip")]
    pub clips: Vec<ClipSpec>,
}

/// (name, first, last) of the 24 VoD clips, in the paper's sequence order.
const VOD_CLIPS: [(&str, u32, u32); 24] = [
    ("delft_1", 0, 543),
    ("delft_2", 544, 1311),
    ("delft_3", 1312, 1802),
    ("delft_4", 1803, 2199),
    ("delft_6", 2200, 2531),
    ("delft_7", 2532, 2797),
    ("delft_8", 2798, 3276),
    ("delft_9", 3277, 3574),
    ("delft_10", 3575, 3609),
    ("delft_11", 3610, 4047),
    ("delft_12", 4049, 4386),
    ("delft_13", 4387, 4651),
    ("delft_14", 4652, 5085),
    ("delft_16", 6334, 6570),
    ("delft_18", 6571, 6758),
    ("delft_19", 6759, 7542),
    ("delft_20", 7543, 7899),
    ("delft_21", 7900, 8197),
    ("delft_22", 8198, 8480),
    ("delft_23", 8481, 8748),
    ("delft_24", 8749, 9095),
    ("delft_25", 9096, 9517),
    ("delft_26", 9518, 9775),
    ("delft_27", 9776, 9930),
];

/// Paper sequence numbers of the test set (Table I): 00, 03, 04, 07, 23.
const VOD_TEST_INDICES: [usize; 5] = [0, 3, 4, 7, 23];

/// File name of the override table in a data root.
pub const CLIPS_FILE: &str = "clips.toml";

impl ClipTable {
    /// The built-in VoD table with the paper's split.
    pub fn vod() -> ClipTable {
        let clips = VOD_CLIPS
            .iter()
            .enumerate()
            .map(|(i, &(name, first_frame, last_frame))| ClipSpec {
                name: name.to_owned(),
                first_frame,
                last_frame,
                split: if VOD_TEST_INDICES.contains(&i) {
                    Split::Test
                } else {
                    Split::Train
                },
            })
            .collect();
        ClipTable {
            source: "View-of-Delft clip lists (CAO-RONet preprocess/odometry_split_info.yaml); \
                     test = paper sequences 00, 03, 04, 07, 23"
                .to_owned(),
            clips,
        }
    }

    /// `<root>/clips.toml` if present, the built-in VoD table otherwise.
    pub fn for_root(root: &Path) -> Result<ClipTable> {
        let path = root.join(CLIPS_FILE);
        if path.is_file() {
            Self::read(&path)
        } else {
            Ok(Self::vod())
        }
    }

    pub fn read(path: &Path) -> Result<ClipTable> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        Self::parse(path, &text)
    }

    pub fn parse(path: &Path, text: &str) -> Result<ClipTable> {
        let bad = |message: String| DataError::MalformedClipsToml {
            path: path.to_owned(),
            message,
        };
        let table: ClipTable = toml::from_str(text).map_err(|e| bad(e.to_string()))?;
        let mut names = std::collections::HashSet::new();
        for clip in &table.clips {
            if clip.first_frame > clip.last_frame {
                return Err(bad(format!(
                    "clip `{}` ends ({}) before it starts ({})",
                    clip.name, clip.last_frame, clip.first_frame
                )));
            }
            if !names.insert(clip.name.as_str()) {
                return Err(bad(format!("clip `{}` is listed twice", clip.name)));
            }
        }
        // A frame in two clips could be in train and test at once.
        let mut by_start: Vec<&ClipSpec> = table.clips.iter().collect();
        by_start.sort_by_key(|c| (c.first_frame, c.last_frame));
        for pair in by_start.windows(2) {
            if pair[1].first_frame <= pair[0].last_frame {
                return Err(bad(format!(
                    "clips `{}` ({}..={}) and `{}` ({}..={}) share frames",
                    pair[0].name,
                    pair[0].first_frame,
                    pair[0].last_frame,
                    pair[1].name,
                    pair[1].first_frame,
                    pair[1].last_frame
                )));
            }
        }
        Ok(table)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a clip table always serialises")
    }

    pub fn by_split(&self, split: Split) -> impl Iterator<Item = &ClipSpec> {
        self.clips.iter().filter(move |c| c.split == split)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_table_matches_the_paper_split() {
        let table = ClipTable::vod();
        assert_eq!(table.clips.len(), 24);
        let frames = |c: &ClipSpec| (c.last_frame - c.first_frame + 1) as usize;
        assert_eq!(table.clips.iter().map(frames).sum::<usize>(), 8682);
        let test: Vec<&str> = table
            .by_split(Split::Test)
            .map(|c| c.name.as_str())
            .collect();
        assert_eq!(
            test,
            ["delft_1", "delft_4", "delft_6", "delft_9", "delft_27"]
        );
        assert_eq!(table.by_split(Split::Test).map(frames).sum::<usize>(), 1726);
        assert_eq!(table.by_split(Split::Train).count(), 19);
        for pair in table.clips.windows(2) {
            assert!(
                pair[0].last_frame < pair[1].first_frame,
                "clips overlap: {pair:?}"
            );
        }
    }

    #[test]
    fn clips_toml_round_trips() {
        let table = ClipTable::vod();
        let back = ClipTable::parse(Path::new("clips.toml"), &table.to_toml()).unwrap();
        assert_eq!(back, table);
    }

    #[test]
    fn overlapping_clips_are_refused() {
        let text = "[[clip]]\nname = \"a\"\nfirst_frame = 0\nlast_frame = 10\nsplit = \"train\"\n\
                    [[clip]]\nname = \"b\"\nfirst_frame = 10\nlast_frame = 20\nsplit = \"test\"\n";
        let err = ClipTable::parse(Path::new("r/clips.toml"), text)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("r/clips.toml")
                && err.contains("`a` (0..=10) and `b` (10..=20) share frames"),
            "{err}"
        );
        let apart = text.replace("first_frame = 10", "first_frame = 11");
        ClipTable::parse(Path::new("r/clips.toml"), &apart).unwrap();
    }

    #[test]
    fn rejects_bad_clips_toml() {
        let text = "[[clip]]\nname = \"a\"\nfirst_frame = 5\nlast_frame = 2\nsplit = \"train\"\n";
        let err = ClipTable::parse(Path::new("r/clips.toml"), text).unwrap_err();
        assert!(
            err.to_string().contains("r/clips.toml") && err.to_string().contains("ends"),
            "{err}"
        );
        let text = "[[clip]]\nname = \"a\"\nfirst_frame = 0\nlast_frame = 2\nsplit = \"val\"\n";
        assert!(ClipTable::parse(Path::new("clips.toml"), text).is_err());
    }
}
