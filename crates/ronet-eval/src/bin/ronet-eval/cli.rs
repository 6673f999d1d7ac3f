//! The command line of `ronet-eval`: its flags, and what is wrong with a combination of them.

use std::path::PathBuf;

use clap::Parser;
use ronet_data::SplitSelection;
use ronet_eval::{Preset, RotationForm, TrajectoryFormat};
use ronet_model::Backend;

#[derive(Parser, Debug)]
#[command(
    name = "ronet-eval",
    version,
    about = "Evaluate radar odometry with the CAO-RONet paper's protocol (t_rel in m/m, r_rel in deg/m)"
)]
pub struct Cli {
    /// Estimated trajectory: a file, or a folder of per-sequence files paired with --gt by file stem.
    #[arg(long)]
    pub est: Option<PathBuf>,
    /// Ground truth: a file, a folder of per-sequence files, or a folder of radar-sequence folders.
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Protocol preset: vod (the paper's tables) or kitti.
    #[arg(long, value_enum, default_value = "vod")]
    pub preset: Preset,
    /// A protocol file (as written to protocol.toml) instead of the preset.
    #[arg(long)]
    pub protocol: Option<PathBuf>,
    /// How a segment's rotation error is computed (default: the preset's or protocol file's, `tool`).
    #[arg(long, value_enum)]
    pub rotation_form: Option<RotationForm>,
    /// Trajectory file format (detected from the first line when not given).
    #[arg(long, value_enum)]
    pub format: Option<TrajectoryFormat>,
    /// Ignore estimate poses beyond the end of the ground truth instead of failing.
    #[arg(long)]
    pub allow_longer: bool,
    /// TUM estimate and ground truth are paired by timestamp: each ground-truth pose with the
    /// estimate pose nearest in time, when within this many seconds. KITTI files pair by line; a
    /// radar-sequence folder's poses by time with a TUM file (its frame times), by line with a
    /// KITTI one; a TUM file against a KITTI file is refused.
    #[arg(long, default_value_t = 0.02, value_name = "SECONDS")]
    pub max_time_diff: f64,
    /// Write results.md/.csv/.json, protocol.toml, trajectories and plots to this folder, which may
    /// only be new, empty or an earlier --out (replaced whole; never a file or an input).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON document instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Classical methods to run, comma-separated: icp-po2po, icp-po2pl, gicp, ndt, kiss, doppler,
    /// doppler-icp, kiss-doppler (or `all` for these eight), and the sensorless predictors
    /// zero-motion and constant-velocity (the mean step of the data's training sequences).
    #[arg(long, value_delimiter = ',')]
    pub method: Vec<String>,
    /// A CAO-RONet checkpoint (`runs/NAME/model.bpk`, with `model.toml` beside it): runs the
    /// streaming odometer (method `ronet`). Data, crop and split default to the run's config.toml.
    #[arg(long)]
    pub ckpt: Option<PathBuf>,
    /// Where the checkpoint runs.
    #[arg(long, value_enum, default_value = "flex")]
    pub backend: Backend,
    /// Pairs per forward batch of the checkpoint (at least 1).
    #[arg(long, default_value_t = 16, value_parser = at_least_one)]
    pub batch: usize,
    /// Data for --method/--ckpt: a VoD root, a synthetic VoD tree, a folder of radar-sequence
    /// folders, or a ROS 1 bag / MCAP file (with --topic, --gt-topic; converted in one pass into
    /// a temporary radar-sequence folder, whose sequence is evaluated whole: --split all).
    #[arg(long)]
    pub data: Option<PathBuf>,
    #[command(flatten)]
    pub bag: ronet_data::bag::BagArgs,
    /// Which sequences of --data: test, train, all, or (with --ckpt) validation, the run's
    /// validation sequences. Default: test, or the run's `[data] test` with --ckpt.
    #[arg(long, value_enum)]
    pub split: Option<SplitArg>,
    /// Only these sequences (comma-separated names).
    #[arg(long, value_delimiter = ',')]
    pub seqs: Vec<String>,
    /// Method parameters (TOML with [icp_po2po], [gicp], ... tables; defaults for what is left out).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Run each randomized method (doppler, doppler-icp, kiss-doppler: the RANSAC of their ego
    /// velocity) this many times, with its configured seed and the next ones, and report the mean
    /// over the runs (each run's scores in the notes and the JSON). On sparse scans one seed's
    /// trajectory can be a lucky or an unlucky draw.
    #[arg(long, default_value_t = 1, value_parser = at_least_one)]
    pub seeds: usize,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum SplitArg {
    Test,
    Train,
    All,
    Validation,
}

impl SplitArg {
    pub fn selection(self) -> SplitSelection {
        match self {
            SplitArg::Test => SplitSelection::Test,
            SplitArg::Train => SplitSelection::Train,
            SplitArg::All => SplitSelection::All,
            SplitArg::Validation => SplitSelection::Validation,
        }
    }
}

/// What is wrong with a combination of modes that `run` does not accept.
pub fn mode_conflict(
    cli: &Cli,
    est: &Option<PathBuf>,
    gt: &Option<PathBuf>,
    data: &Option<PathBuf>,
    ckpt: &Option<PathBuf>,
) -> String {
    let files = est.is_some() || gt.is_some();
    if files && (ckpt.is_some() || data.is_some() || !cli.method.is_empty()) {
        return "--est/--gt evaluate trajectory files; they do not combine with --ckpt, --method or --data (run them separately)".into();
    }
    match (est, gt) {
        (Some(_), None) => return "--est needs --gt (the ground truth to score it against)".into(),
        (None, Some(_)) => return "--gt needs --est (the estimate to score)".into(),
        _ => {}
    }
    if !cli.method.is_empty() && data.is_none() {
        return "--method needs --data ROOT (the sequences to run it on)".into();
    }
    if data.is_some() {
        return "--data needs --method NAME[,NAME...] or --ckpt (what to run on it)".into();
    }
    "nothing to evaluate: pass --est EST and --gt GT, --method NAME[,NAME...] and --data ROOT, or --ckpt runs/NAME/model.bpk".into()
}

/// A count of at least 1.
fn at_least_one(text: &str) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(e.to_string()),
    }
}
