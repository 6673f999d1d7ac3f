//! ronet-data: everything between radar files on disk and the point arrays that the network and the
//! classical baselines consume. Sections (§) are those of `docs/architecture.md`.
//!
//! * [`vod`]: View-of-Delft radar `.bin`, calib and three-line pose files (§2.1);
//! * [`clips`]: the 24-clip table and the paper's split (§2.2), overridable by `clips.toml`;
//! * [`radar_sequence`]: the generic radar-sequence folder format (§2.3);
//! * [`sequence`]: sequences with ground-truth radar poses, split at gaps and pose jumps;
//! * [`preprocess`]: FoV and height crop, FPS to N points with padding, features by name (§2.4);
//! * [`neighbors`]: reference FPS / kNN / ball query, the oracle of the model's custom ops;
//! * [`samples`]: pairs, clips, sequence flip and rigid offsets (§2.5);
//! * [`synth`]: the synthetic VoD generator (§2.6);
//! * [`stats`]: the realism statistics of radar data, synthetic or real, against the real targets;
//! * [`inspect`]: per-frame and per-sequence statistics of a data root;
//! * [`output`]: atomic files and staged output folders;
//! * [`experiment`]: the `[data]` and `[crop]` of an experiment, one load → split → select;
//! * [`run_layout`]: the run directory's entries, written by ronet-train and read by ronet-eval;
//! * [`bag`]: ROS 1 bags and ROS 2 MCAP files as sources of radar sequences;
//! * [`toml_merge`]: a config file's keys merged over the shipped defaults.

pub mod bag;
pub mod clips;
pub mod cloud;
pub mod error;
pub mod experiment;
pub mod geometry;
pub mod inspect;
pub mod interrupt;

pub mod kitti_poses;
pub mod neighbors;
pub mod output;
pub mod preprocess;
pub mod radar_sequence;
pub mod ranges;
pub mod run_layout;
pub mod samples;
pub mod sequence;
pub mod stats;
pub mod synth;
pub mod toml_merge;

pub mod vod;

pub use clips::{ClipSpec, ClipTable, Split};
pub use cloud::{Field, PointCloud};
pub use error::{DataError, Result};
pub use experiment::{DataConfig, RunExperiment, SplitSelection};
pub use geometry::Pose;
pub use preprocess::{CropConfig, PreprocessConfig, SampledFrame};
pub use samples::{AugmentConfig, ClipRef, ClipSample, Dataset, PairSample};
pub use sequence::{DataRoot, Sequence, SequenceSet, load_sequences};
pub use vod::{Calib, FramePoses, VodRoot};
