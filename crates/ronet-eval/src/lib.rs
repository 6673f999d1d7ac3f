//! ronet-eval: evaluate radar odometry the way the CAO-RONet paper's tables do.
//!
//! * [`trajectory`]: KITTI and TUM trajectory files, chaining relative poses;
//! * [`metric`]: the protocol (presets `vod` and `kitti`), segments, RTE/RAE, ATE;
//! * [`align`]: Umeyama SE(3) alignment;
//! * [`baselines`]: the classical radar odometry methods and their runner;
//! * [`learned`]: a CAO-RONet checkpoint (the streaming odometer) as a method;
//! * [`report`]: [`evaluate`] → [`Report`], tables, CSV, JSON;
//! * [`plot`]: bird's-eye trajectories and error-vs-length plots (SVG and PNG);
//! * [`output`]: the `--out` folder;
//! * [`inputs`]: pairing per-sequence files by name.

pub mod align;
pub mod baselines;
pub mod error;
pub mod inputs;
pub mod learned;
pub mod metric;
pub mod output;
pub mod plot;
pub mod report;
pub mod trajectory;

pub use error::{EvalError, Result};
pub use metric::{Alignment, Averaging, Preset, Protocol, RotationForm};
pub use report::{EvalOptions, MethodReport, Report, SequenceInput, evaluate};
pub use trajectory::{Trajectory, TrajectoryFormat};
