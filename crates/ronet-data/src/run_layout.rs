//! The run directory's layout, the one place its entries are named. `ronet-train` writes a run
//! through `ronet_train::RunDir`, which takes every path from here; `ronet-eval --ckpt` finds the
//! config of a checkpoint with [`config_of_checkpoint`].
//!
//! ```text
//! runs/NAME/config.toml         the experiment config as run (ronet-eval --ckpt reads [data] and [crop])
//! runs/NAME/model.bpk, .toml    the best checkpoint on validation (the network; model.loss.bpk
//!                               beside it holds the loss weights, for a warm start)
//! runs/NAME/last/               the resumable state: model.bpk + model.toml + model.loss.bpk,
//!                               optimizer.bpk, state.toml
//! runs/NAME/metrics.csv         one row per epoch
//! runs/NAME/levels.csv          the classical methods' scores on the validation and fit sequences
//! runs/NAME/curves.svg, .png    the learning curves (validation and fit against pairs seen)
//! runs/NAME/train.log           what happened, in order
//! runs/NAME/run.lock            held while a run writes the folder
//! runs/NAME/eval/               the quickstart's report
//! ```
//!
//! `last/` is built beside itself and swapped in whole; between the two renames of the swap the
//! previous one is `.last.old`, which resume accepts.

use std::path::{Path, PathBuf};

/// The experiment config as run.
pub const CONFIG: &str = "config.toml";
/// The weights of a checkpoint folder (a run, its `last/`, an import).
pub const WEIGHTS: &str = "model.bpk";
/// The model config beside [`WEIGHTS`].
pub const WEIGHTS_CONFIG: &str = "model.toml";
/// The loss weights beside [`WEIGHTS`] (training state, not part of the network).
pub const LOSS_WEIGHTS: &str = "model.loss.bpk";
pub const LAST: &str = "last";
/// The previous `last/` between the two renames of its swap.
pub const LAST_OLD: &str = ".last.old";
/// A `last/` being built.
pub const LAST_PARTIAL: &str = ".last.partial";
/// In `last/`: the optimizer's state.
pub const OPTIMIZER: &str = "optimizer.bpk";
/// In `last/`: the training state (epoch, step, history).
pub const STATE: &str = "state.toml";
pub const METRICS: &str = "metrics.csv";
pub const LEVELS: &str = "levels.csv";
/// `curves.svg` and `curves.png`, without the extension.
pub const CURVES: &str = "curves";
pub const LOG: &str = "train.log";
pub const LOCK: &str = "run.lock";
pub const EVAL: &str = "eval";

/// Every entry of a run directory.
pub const ENTRIES: &[&str] = &[
    CONFIG,
    WEIGHTS,
    WEIGHTS_CONFIG,
    LOSS_WEIGHTS,
    LAST,
    LAST_OLD,
    LAST_PARTIAL,
    METRICS,
    LEVELS,
    "curves.svg",
    "curves.png",
    LOG,
    LOCK,
    EVAL,
];

/// Every entry of `last/`.
pub const LAST_ENTRIES: &[&str] = &[WEIGHTS, WEIGHTS_CONFIG, LOSS_WEIGHTS, OPTIMIZER, STATE];

/// The [`CONFIG`] that goes with the checkpoint `weights`: the one in its folder, else the run's
/// above it when `weights` is in its `last/` (or `.last.old`). None when there is none.
pub fn config_of_checkpoint(weights: &Path) -> Option<PathBuf> {
    let dir = weights.parent().unwrap_or(Path::new("."));
    let beside = dir.join(CONFIG);
    if beside.is_file() {
        return Some(beside);
    }
    let in_last = dir.file_name().is_some_and(|n| n == LAST || n == LAST_OLD);
    let run = dir.join("..").join(CONFIG);
    (in_last && run.is_file()).then_some(run)
}
