//! Writing the run directory ([`ronet_data::run_layout`] names its entries and shows the layout):
//! the config, the checkpoints, `last/` (swapped in whole), the metrics, the lock.
//!
//! Every file is written to a temporary name and renamed; `last/` is built beside itself and swapped
//! in whole, so an interruption at any moment leaves either the previous or the new checkpoint, never
//! a mix. (Between the two renames of the swap the previous one is `.last.old`, which resume accepts.)

use std::io::{Read as _, Seek as _, Write as _};
use std::path::{Path, PathBuf};

use burn::optim::ModuleOptimizer;
use ronet_data::output::{MARKER, OutputKind, StagedDir, check_replaceable, write_atomic};
use ronet_data::run_layout as layout;

use ronet_model::checkpoint;
use ronet_model::training::Trainee;
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::error::{Result, TrainError};

/// The run's `last/` folder (model, optimizer and training state, written as one unit).
const LAST_CHECKPOINT: OutputKind = OutputKind {
    name: "ronet-train last checkpoint",
    unmarked_entries: layout::LAST_ENTRIES,
};

/// Everything ronet-train writes into a run directory (and `eval/`, the quickstart's report).
const RUN_ENTRIES: &[&str] = layout::ENTRIES;

/// A run directory: marked when created; an unmarked one holding only run entries is an earlier
/// ronet-train's.
pub const RUN_DIR: OutputKind = OutputKind {
    name: "ronet-train run",
    unmarked_entries: RUN_ENTRIES,
};

/// Whether `name` is something ronet-train writes into a run directory: an entry, the marker, or a
/// temporary file of an atomic write (`.<entry>.tmp-<pid>`).
fn is_run_entry(name: &str) -> bool {
    RUN_ENTRIES.contains(&name)
        || name == MARKER
        || name.strip_prefix('.').is_some_and(|rest| {
            rest.split_once(".tmp-")
                .is_some_and(|(entry, _)| RUN_ENTRIES.contains(&entry))
        })
}

/// A CSV file of a header and rows, written atomically.
fn write_csv(path: &Path, header: &str, rows: impl Iterator<Item = String>) -> Result<()> {
    let mut text = format!("{header}\n");
    for row in rows {
        text.push_str(&row);
        text.push('\n');
    }
    Ok(write_atomic(path, text.as_bytes())?)
}

/// A held run directory lock: `run.lock`, locked by the operating system for as long as its file
/// is open; dropping it removes the file and releases the lock.
#[derive(Debug)]
pub struct RunLock {
    path: PathBuf,
    _file: std::fs::File,
}

impl Drop for RunLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Whether `file` is still the file at `path` (not removed or replaced since it was opened).
fn still_at(file: &std::fs::File, path: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        match (file.metadata(), std::fs::metadata(path)) {
            (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        let _ = (file, path);
        true
    }
}

/// Sums over the steps of the epoch in progress (kept in the state, so a resumed epoch reports the
/// same means as an uninterrupted one).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EpochSums {
    pub steps: usize,
    pub pairs: usize,
    pub loss: f64,
    pub translation: f64,
    pub rotation: f64,
    /// Seconds spent loading and batching data, and in the model (forward, backward, step).
    pub data_seconds: f64,
    pub model_seconds: f64,
}

/// The best validation result so far.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Best {
    pub epoch: usize,
    pub t_rel: f64,
    pub r_rel: f64,
}

impl Best {
    /// What model selection minimises: t_rel (m/m) + r_rel (deg/m).
    pub fn score(&self) -> f64 {
        self.t_rel + self.r_rel
    }
}

/// One `metrics.csv` row: an epoch's training means and its validation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochRow {
    /// 1-based.
    pub epoch: usize,
    /// Optimizer steps so far.
    pub step: usize,
    pub loss: f64,
    pub loss_t: f64,
    pub loss_q: f64,
    /// Training pairs seen so far, counting those of the `training.init_from` weights.
    #[serde(default)]
    pub pairs: usize,
    pub lr: f64,
    pub w_t: f64,
    pub w_q: f64,
    pub val_t_rel: Option<f64>,
    pub val_r_rel: Option<f64>,
    /// The paper's metric on the fit sequences (`validation.fit`), in inference mode.
    #[serde(default)]
    pub fit_t_rel: Option<f64>,
    #[serde(default)]
    pub fit_r_rel: Option<f64>,
    pub pairs_per_s: f64,
    /// Fraction of the step time spent outside the model (loading, preprocessing, batching).
    pub data_fraction: f64,
    /// Seconds of the epoch's end spent scoring validation and fit (not in `pairs_per_s`).
    #[serde(default)]
    pub eval_seconds: f64,
    pub seconds: f64,
}

impl EpochRow {
    pub const CSV_HEADER: &'static str = "epoch,step,pairs,loss,loss_t,loss_q,lr,w_t,w_q,val_t_rel,val_r_rel,fit_t_rel,fit_r_rel,pairs_per_s,data_fraction,eval_seconds,seconds";

    pub fn csv(&self) -> String {
        let opt = |v: Option<f64>| v.map(|v| format!("{v:.6}")).unwrap_or_default();
        format!(
            "{},{},{},{:.6},{:.6},{:.6},{:.6e},{:.6},{:.6},{},{},{},{},{:.3},{:.4},{:.1},{:.1}",
            self.epoch,
            self.step,
            self.pairs,
            self.loss,
            self.loss_t,
            self.loss_q,
            self.lr,
            self.w_t,
            self.w_q,
            opt(self.val_t_rel),
            opt(self.val_r_rel),
            opt(self.fit_t_rel),
            opt(self.fit_r_rel),
            self.pairs_per_s,
            self.data_fraction,
            self.eval_seconds,
            self.seconds
        )
    }
}

/// Where training stands: enough to continue exactly where a checkpoint was written.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// The epoch in progress (0-based); `epochs` when training is complete.
    pub epoch: usize,
    /// Steps of `epoch` already done.
    pub step_in_epoch: usize,
    pub global_step: usize,
    /// Training pairs seen, counting those of the `training.init_from` weights.
    #[serde(default)]
    pub pairs_seen: usize,
    /// Seconds of training (for `training.max_minutes`), summed over resumed runs.
    pub train_seconds: f64,
    /// Set when `training.max_minutes` ended the run.
    pub stopped_by_time: bool,
    pub running: EpochSums,
    pub best: Option<Best>,
    pub history: Vec<EpochRow>,
    /// CRC-32 of the values of the run's `config.toml` as this run wrote it ([`config_crc32`]):
    /// `--resume` refuses a record edited since, whose epochs would then not be what trained them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config_crc32: Option<String>,
}

/// The CRC-32 of a config's values (its canonical TOML: comments and layout do not count).
pub fn config_crc32(config: &TrainConfig) -> String {
    format!("{:08x}", crc32fast::hash(config.to_toml().as_bytes()))
}

#[derive(Debug, Clone)]
pub struct RunDir {
    pub path: PathBuf,
}

impl RunDir {
    pub fn new(path: &Path) -> RunDir {
        RunDir { path: path.into() }
    }

    pub fn config(&self) -> PathBuf {
        self.path.join(layout::CONFIG)
    }

    /// The best checkpoint (what `ronet-eval --ckpt` takes).
    pub fn best(&self) -> PathBuf {
        self.path.join(layout::WEIGHTS)
    }

    pub fn last(&self) -> PathBuf {
        self.path.join(layout::LAST)
    }

    pub fn metrics(&self) -> PathBuf {
        self.path.join(layout::METRICS)
    }

    pub fn levels(&self) -> PathBuf {
        self.path.join(layout::LEVELS)
    }

    /// `curves.svg` and `curves.png` without the extension.
    pub fn curves(&self) -> PathBuf {
        self.path.join(layout::CURVES)
    }

    pub fn log_file(&self) -> PathBuf {
        self.path.join(layout::LOG)
    }

    /// The lock file held for the life of a run ([`RunDir::lock`]).
    pub fn lock_file(&self) -> PathBuf {
        self.path.join(layout::LOCK)
    }

    /// The quickstart's report.
    pub fn eval(&self) -> PathBuf {
        self.path.join(layout::EVAL)
    }

    /// Locks the run directory for this process: an exclusive lock of the operating system on
    /// `run.lock` (which holds the pid, for the message), held while the [`RunLock`] lives. A second
    /// run into the same directory is refused while the first lives; the system releases the lock
    /// of a process that ends however it ends, so a `run.lock` left by a kill — whatever it holds,
    /// an empty file or a pid that another process now has — is taken over, with a note.
    pub fn lock(&self) -> Result<RunLock> {
        let path = self.lock_file();
        let io = |error| TrainError::io(path.clone(), error);
        loop {
            let mut file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(io)?;
            match file.try_lock() {
                Ok(()) => {}
                Err(std::fs::TryLockError::WouldBlock) => {
                    let text = std::fs::read_to_string(&path).unwrap_or_default();
                    return Err(TrainError::RunLocked {
                        run_dir: self.path.clone(),
                        holder: text.trim().to_string(),
                    });
                }
                Err(std::fs::TryLockError::Error(error)) => return Err(io(error)),
            }
            // The run before may have removed its lock file between the open and the lock: this
            // lock is then on a removed file, and the path is opened anew.
            if !still_at(&file, &path) {
                continue;
            }
            let mut left = String::new();
            let _ = file.read_to_string(&mut left);
            if !left.trim().is_empty() {
                eprintln!(
                    "{}: left by process {}, which no longer holds it (a run that was killed): taking it over",
                    path.display(),
                    left.trim()
                );
            }
            file.set_len(0).map_err(io)?;
            file.seek(std::io::SeekFrom::Start(0)).map_err(io)?;
            writeln!(file, "{}", std::process::id()).map_err(io)?;
            return Ok(RunLock { path, _file: file });
        }
    }

    /// Creates the folder (if needed) and marks it as a run directory.
    pub fn create(&self) -> Result<()> {
        std::fs::create_dir_all(&self.path)
            .map_err(|error| TrainError::io(self.path.clone(), error))?;
        let marker = self.path.join(MARKER);
        if !marker.is_file() {
            let text = format!(
                "{}\nWritten by ronet-train, which replaces what it wrote here only with --overwrite.\n",
                RUN_DIR.name
            );
            write_atomic(&marker, text.as_bytes())?;
        }
        Ok(())
    }

    /// Refuses a folder that is not a run directory: one that holds something and is neither
    /// marked as a run nor holding only what a run writes.
    pub fn check_is_run(&self) -> Result<()> {
        Ok(check_replaceable(&self.path, RUN_DIR)?)
    }

    /// The entries of the folder, by name (none when it does not exist).
    fn entries(&self) -> Result<Vec<String>> {
        let io = |error| TrainError::io(self.path.clone(), error);
        match std::fs::read_dir(&self.path) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
            Err(e) => Err(io(e)),
            Ok(dir) => dir
                .map(|e| {
                    e.map(|e| e.file_name().to_string_lossy().into_owned())
                        .map_err(io)
                })
                .collect(),
        }
    }

    /// What a run wrote here besides its lock and marker (a run's files without a resumable
    /// checkpoint still hold a best model and its config).
    pub fn run_files(&self) -> Result<Vec<String>> {
        Ok(self
            .entries()?
            .into_iter()
            .filter(|n| is_run_entry(n) && n != layout::LOCK && n != MARKER)
            .collect())
    }

    /// The folder holding the latest complete `last/` checkpoint, if any.
    pub fn last_complete(&self) -> Option<PathBuf> {
        let last = self.last();
        let old = self.path.join(layout::LAST_OLD);
        [last, old]
            .into_iter()
            .find(|d| d.join(layout::STATE).is_file())
    }

    /// Reads the state of the latest complete checkpoint.
    pub fn read_state(&self) -> Result<Option<(TrainState, PathBuf)>> {
        let Some(dir) = self.last_complete() else {
            return Ok(None);
        };
        let path = dir.join(layout::STATE);
        let text =
            std::fs::read_to_string(&path).map_err(|error| TrainError::io(path.clone(), error))?;
        let state = toml::from_str(&text).map_err(|e| TrainError::BadState {
            path,
            message: e.to_string(),
        })?;
        Ok(Some((state, dir)))
    }

    /// Writes `last/` (network, loss weights, optimizer state, training state) as one unit.
    pub fn write_last(
        &self,
        trainee: &Trainee,
        optim: &ModuleOptimizer,
        state: &TrainState,
    ) -> Result<()> {
        let staged = StagedDir::new(&self.last(), LAST_CHECKPOINT)?;
        checkpoint::save_trainee(trainee, &staged.path().join(layout::WEIGHTS))?;
        let optim_path = staged.path().join(layout::OPTIMIZER);
        let bytes = optim.into_bytes().map_err(|e| TrainError::BadState {
            path: optim_path.clone(),
            message: e.to_string(),
        })?;
        write_atomic(&optim_path, &bytes)?;
        let state_toml = toml::to_string(state).expect("train state serialises");
        write_atomic(&staged.path().join(layout::STATE), state_toml.as_bytes())?;
        staged.publish()?;
        Ok(())
    }

    /// The network, loss weights and optimizer of the checkpoint folder `dir`
    /// ([`RunDir::read_state`]'s), the optimizer's state read into `fresh` (the run's configured
    /// optimizer).
    pub fn read_last(
        &self,
        dir: &Path,
        device: &burn::prelude::Device,
        fresh: ModuleOptimizer,
    ) -> Result<(Trainee, ModuleOptimizer)> {
        let weights = dir.join(layout::WEIGHTS);
        let network = checkpoint::load(&weights, device)?;
        let Some(loss_weights) = checkpoint::load_loss_weights(&weights, device)? else {
            return Err(TrainError::BadState {
                path: checkpoint::loss_weights_path(&weights),
                message: "missing: the loss weights of the run (without them a resume would \
                          restart the objective)"
                    .into(),
            });
        };
        let model = Trainee {
            network,
            loss_weights,
        };
        let path = dir.join(layout::OPTIMIZER);
        let bytes = std::fs::read(&path).map_err(|error| TrainError::io(path.clone(), error))?;
        let optim = fresh
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes))
            .map_err(|e| TrainError::BadState {
                path,
                message: e.to_string(),
            })?;
        Ok((model, optim))
    }

    /// The experiment config the run recorded.
    pub fn read_config(&self) -> Result<TrainConfig> {
        let path = self.config();
        let text =
            std::fs::read_to_string(&path).map_err(|error| TrainError::io(path.clone(), error))?;
        TrainConfig::parse(&text, &path)
    }

    /// Writes the experiment config as run, with a header saying where it came from.
    pub fn write_config(&self, config: &TrainConfig, source: &Path) -> Result<()> {
        let header = format!(
            "# ronet-train run config (from {}); `ronet-eval --ckpt {}` reads [data] and [crop]\n",
            source.display(),
            self.best().display()
        );
        let text = format!("{header}{}", config.to_toml());
        Ok(write_atomic(&self.config(), text.as_bytes())?)
    }

    /// `--overwrite`: removes what ronet-train wrote here (not the lock this process holds, not the
    /// marker). A folder that is not a run directory, or a run directory holding anything else (a
    /// file of the user's), is refused before anything is removed, naming what is in the way.
    pub fn clear(&self) -> Result<()> {
        self.check_is_run()?;
        let foreign: Vec<String> = self
            .entries()?
            .into_iter()
            .filter(|n| !is_run_entry(n))
            .collect();
        if !foreign.is_empty() {
            return Err(TrainError::Config {
                path: self.path.clone(),
                message: format!(
                    "--overwrite removes only what ronet-train wrote, and this run directory also holds {}; move them out or choose another --run-dir",
                    foreign.join(", ")
                ),
            });
        }
        for name in self.run_files()? {
            let path = self.path.join(&name);
            let removed = if path.is_dir() && !path.is_symlink() {
                std::fs::remove_dir_all(&path)
            } else {
                std::fs::remove_file(&path)
            };
            removed.map_err(|error| TrainError::io(path, error))?;
        }
        Ok(())
    }

    pub fn write_best(&self, trainee: &Trainee) -> Result<()> {
        Ok(checkpoint::save_trainee(trainee, &self.best())?)
    }

    pub fn write_metrics(&self, rows: &[EpochRow]) -> Result<()> {
        write_csv(
            &self.metrics(),
            EpochRow::CSV_HEADER,
            rows.iter().map(EpochRow::csv),
        )
    }

    pub fn write_levels(&self, levels: &[crate::setup::Level]) -> Result<()> {
        use crate::setup::Level;
        write_csv(
            &self.levels(),
            Level::CSV_HEADER,
            levels.iter().map(Level::csv),
        )
    }

    /// Appends one line to `train.log`.
    pub fn log(&self, line: &str) -> Result<()> {
        let path = self.log_file();
        let io = |error| TrainError::io(path.clone(), error);
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io)?;
        writeln!(file, "{line}").map_err(io)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_locked_run_directory_refuses_a_second_run_until_released() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::new(dir.path());
        let lock = run.lock().unwrap();
        let err = run.lock().unwrap_err().to_string();
        assert!(
            err.contains("in use by another ronet-train")
                && err.contains(&std::process::id().to_string()),
            "{err}"
        );
        drop(lock);
        assert!(!run.lock_file().exists(), "the lock goes with the run");
        drop(run.lock().unwrap());
    }

    /// A `run.lock` that no process holds is taken over whatever it says: the pid of a process
    /// that has gone, an empty file (a disk full when it was written), or a pid that a live process
    /// has now (here this test's own; both of those were refused forever).
    #[test]
    fn a_lock_no_process_holds_is_taken_over() {
        // Above Linux's pid_max (4194304): no process has it.
        for left in ["99999999\n", "", &format!("{}\n", std::process::id())] {
            let dir = tempfile::tempdir().unwrap();
            let run = RunDir::new(dir.path());
            std::fs::write(run.lock_file(), left).unwrap();
            let lock = run.lock().unwrap();
            assert_eq!(
                std::fs::read_to_string(run.lock_file()).unwrap().trim(),
                std::process::id().to_string(),
                "{left:?}"
            );
            assert!(run.lock().is_err(), "{left:?}: held now");
            drop(lock);
            assert!(!run.lock_file().exists());
        }
    }
}
