//! ronet-eval: evaluate radar odometry the way the CAO-RONet paper's tables do.
//!
//! * [`trajectory`]: KITTI and TUM trajectory files, chaining relative poses;
//! * [`metric`]: the protocol (presets `vod` and `kitti`), segments, RTE/RAE, ATE;
//! * [`align`]: Umeyama SE(3) alignment;
//! * [`odometry`]: the one [`Odometer`] interface of every method, and [`evaluate`]: odometers
//!   over sequences, scored ([`evaluate_seeded`]: a randomized method's runs with several seeds,
//!   as their mean);
//! * [`baselines`]: the classical radar odometry methods;
//! * [`learned`]: a CAO-RONet checkpoint as an odometer;
//! * [`report`]: [`score`] (trajectories → [`Report`]), tables, CSV, JSON;
//! * [`plot`]: bird's-eye trajectories and error-vs-length plots (SVG and PNG);
//! * [`output`]: the `--out` folder;
//! * [`inputs`]: pairing per-sequence files by name.

pub mod align;
pub mod baselines;
pub mod error;
pub mod inputs;
pub mod learned;
pub mod metric;
pub mod odometry;
pub mod output;
pub mod plot;
pub mod report;
pub mod trajectory;

pub use error::{EvalError, Result};
pub use metric::{Alignment, Averaging, Preset, Protocol, RotationForm};
pub use odometry::{Odometer, Scan, Step, evaluate, evaluate_seeded};
pub use report::{EvalOptions, MethodReport, Report, SequenceInput, score};
pub use trajectory::{Trajectory, TrajectoryFormat};
