//! Where a run starts: a fresh state in a new run directory (or one cleared by `--overwrite`), the
//! latest complete checkpoint of a run whose recorded config matches in everything but its length
//! (`--resume`), or a refusal naming why; and [`TrainOptions`], how a run is made to run.

use std::path::{Path, PathBuf};

use ronet_model::Backend;

use crate::config::TrainConfig;
use crate::error::{Result, TrainError};
use crate::run_dir::{RunDir, RunLock, TrainState, config_crc32};

/// How to run (everything that is not the experiment itself).
#[derive(Debug, Clone)]
pub struct TrainOptions {
    pub run_dir: PathBuf,
    pub backend: Backend,
    pub resume: bool,
    /// Remove what an earlier run wrote into `run_dir` first ([`RunDir::clear`]).
    pub overwrite: bool,
    /// Draw progress bars on stderr; without them (not a terminal) a progress line is printed
    /// every tenth of an epoch.
    pub progress: bool,
    /// Testing aid: return after this many optimizer steps of this invocation without any of the
    /// end-of-run work, as a crash there would.
    pub stop_after_steps: Option<usize>,
}

/// Locks an existing run directory, clears it for `--overwrite`, and decides where training
/// starts: a fresh state, or (with `--resume`) the latest complete checkpoint of a run whose
/// recorded config matches this one in everything but its length.
pub(crate) fn open_run(
    config: &TrainConfig,
    config_path: &Path,
    options: &TrainOptions,
) -> Result<(RunDir, Option<RunLock>, TrainState, Option<PathBuf>)> {
    let run = RunDir::new(&options.run_dir);
    // Held until the run ends: a second ronet-train into this directory is refused meanwhile.
    // A folder that is not a run directory is never written into (nor locked).
    run.check_is_run()?;
    let lock = if run.path.is_dir() {
        Some(run.lock()?)
    } else {
        None
    };
    if options.overwrite && !options.resume && run.path.exists() {
        run.clear()?;
    }
    let (state, resume_from) = match (options.resume, run.read_state()?) {
        (true, Some((mut state, dir))) => {
            let recorded = run.read_config()?;
            if let Some(crc) = &state.config_crc32
                && *crc != config_crc32(&recorded)
            {
                return Err(TrainError::RunConfigEdited {
                    run_dir: run.path.clone(),
                });
            }
            let recorded = with_resumable_keys(&recorded, config);
            if let Some(key) = first_difference(&recorded, config) {
                return Err(TrainError::ResumeConfigMismatch {
                    run_dir: run.path.clone(),
                    config: config_path.into(),
                    key,
                });
            }
            let budget_s = config.training.max_minutes * 60.0;
            if state.stopped_by_time && (budget_s == 0.0 || state.train_seconds < budget_s) {
                // Resumed with more time: the time-stopped epoch counts as done, training goes on.
                state.stopped_by_time = false;
            }
            (state, Some(dir))
        }
        (true, None) => {
            return Err(TrainError::NothingToResume {
                run_dir: run.path.clone(),
            });
        }
        (false, Some((state, _))) => {
            return Err(TrainError::RunExists {
                run_dir: run.path.clone(),
                epoch: state.epoch,
            });
        }
        (false, None) => {
            // A run's files without a resumable checkpoint (a run killed in its first epoch, or a
            // `last/` deleted by hand) still hold a best model: never replaced without --overwrite.
            let files = run.run_files()?;
            if !files.is_empty() {
                return Err(TrainError::RunWithoutCheckpoint {
                    run_dir: run.path.clone(),
                    files: files.join(", "),
                });
            }
            (TrainState::default(), None)
        }
    };
    Ok((run, lock, state, resume_from))
}

/// The first key path where two configs differ.
fn first_difference(a: &TrainConfig, b: &TrainConfig) -> Option<String> {
    let table = |c: &TrainConfig| -> toml::Table { toml::from_str(&c.to_toml()).expect("parses") };
    ronet_data::toml_merge::first_difference(&table(a), &table(b)).map(|(key, ..)| key)
}

/// Keys a resumed run may change: how long to train.
fn with_resumable_keys(run: &TrainConfig, new: &TrainConfig) -> TrainConfig {
    let mut run = run.clone();
    run.training.epochs = new.training.epochs;
    run.training.max_minutes = new.training.max_minutes;
    run
}
