//! The data part of an experiment: which root, which sequences train, validate and test, and the
//! crop. `ronet-train` writes it into a run's `config.toml` (tables `[data]` and `[crop]`), and
//! `ronet-eval --ckpt` reads those two tables back, so evaluation sees the data exactly as training did.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::clips::Split;
use crate::error::{DataError, Result};
use crate::preprocess::CropConfig;
use crate::sequence::{Sequence, SequenceSet, is_part_of, load_sequences};

/// Which sequences of a root a role takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SplitSelection {
    Train,
    Test,
    /// Sequences without a split (radar-sequence folders without a `split` key).
    Unassigned,
    /// Every sequence of the root.
    All,
    /// The sequences named in `[data] validation`.
    Validation,
}

impl SplitSelection {
    pub fn name(self) -> &'static str {
        match self {
            SplitSelection::Train => "train",
            SplitSelection::Test => "test",
            SplitSelection::Unassigned => "unassigned",
            SplitSelection::All => "all",
            SplitSelection::Validation => "validation",
        }
    }

    fn admits(self, split: Split) -> bool {
        match self {
            SplitSelection::Train => split == Split::Train,
            SplitSelection::Test => split == Split::Test,
            SplitSelection::Unassigned => split == Split::Unassigned,
            SplitSelection::All | SplitSelection::Validation => true,
        }
    }
}

/// `[data]`: the root and the three roles of its sequences.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    /// A VoD root, a synthetic VoD tree or a folder of radar-sequence folders (relative paths are
    /// taken from the working directory).
    pub root: PathBuf,
    /// Where training sequences come from; the validation sequences are always left out.
    pub train: SplitSelection,
    /// When given, training takes only these sequences of `train`, by name (every part of a
    /// sequence split at a gap or an empty frame counts as the sequence): e.g. some sensors of a
    /// folder of radar-sequence folders.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub train_sequences: Vec<String>,
    /// Sequences held out of training and used for model selection, by name. Never test sequences.
    pub validation: Vec<String>,
    /// What `ronet-eval --ckpt` evaluates by default (never touched by training).
    pub test: SplitSelection,
}

impl DataConfig {
    /// `root` with its own split: train and test as the root assigns them, no validation (what
    /// `ronet-eval` takes for a root given without a run).
    pub fn of_root(root: &Path) -> DataConfig {
        DataConfig {
            root: root.to_owned(),
            train: SplitSelection::Train,
            train_sequences: Vec::new(),
            validation: Vec::new(),
            test: SplitSelection::Test,
        }
    }

    /// The training sequences: those of `train` (only those of `train_sequences` when given), the
    /// validation ones left out.
    pub fn training(&self, set: &SequenceSet) -> Result<Vec<Sequence>> {
        let chosen = self.pick(set, self.train, true)?;
        if self.train_sequences.is_empty() {
            return Ok(chosen);
        }
        for name in &self.train_sequences {
            if !chosen.iter().any(|s| is_part_of(&s.name, name)) {
                let known: Vec<&str> = chosen.iter().map(|s| s.name.as_str()).collect();
                return Err(DataError::InvalidArgument {
                    path: self.root.clone(),
                    message: format!(
                        "`train_sequences` names `{name}`, which is not a `{}` sequence besides the validation ones (those are: {})",
                        self.train.name(),
                        known.join(", ")
                    ),
                });
            }
        }
        Ok(chosen
            .into_iter()
            .filter(|s| self.train_sequences.iter().any(|n| is_part_of(&s.name, n)))
            .collect())
    }

    /// The one way from the data root to the sequences a command reads: every sequence of `root`
    /// loaded, split at gaps and at the frames `crop` leaves without a point (so training,
    /// validation and evaluation read the same frames), and the sequences `selection` takes. The
    /// split set comes too: its training sequences ([`Self::training`]) and its cuts.
    pub fn load(
        &self,
        crop: &CropConfig,
        selection: SplitSelection,
    ) -> Result<(SequenceSet, Vec<Sequence>)> {
        let set = load_sequences(&self.root)?.split_at_empty_frames(crop)?;
        let selected = self.select(&set, selection)?;
        Ok((set, selected))
    }

    /// The sequences of `set` that `selection` takes (`all` includes the validation ones). Fails
    /// when a validation name is not in the root, when a validation sequence is a test sequence, or
    /// when the selection is empty.
    pub fn select(&self, set: &SequenceSet, selection: SplitSelection) -> Result<Vec<Sequence>> {
        self.pick(set, selection, false)
    }

    fn pick(
        &self,
        set: &SequenceSet,
        selection: SplitSelection,
        without_validation: bool,
    ) -> Result<Vec<Sequence>> {
        let invalid = |message: String| DataError::InvalidArgument {
            path: self.root.clone(),
            message,
        };
        for name in &self.validation {
            match set.sequences.iter().find(|s| is_part_of(&s.name, name)) {
                None => {
                    let known: Vec<&str> = set.sequences.iter().map(|s| s.name.as_str()).collect();
                    return Err(invalid(format!(
                        "validation sequence `{name}` is not in the root (it has: {})",
                        known.join(", ")
                    )));
                }
                Some(s) if s.split == Split::Test => {
                    return Err(invalid(format!(
                        "validation sequence `{name}` is a test sequence; model selection must never see the test split"
                    )));
                }
                Some(_) => {}
            }
        }
        // A validation name takes every part of that sequence where a gap or an empty frame split it.
        let is_validation = |s: &Sequence| self.validation.iter().any(|v| is_part_of(&s.name, v));
        let chosen: Vec<Sequence> = set
            .sequences
            .iter()
            .filter(|s| match selection {
                SplitSelection::Validation => is_validation(s),
                _ => selection.admits(s.split) && !(without_validation && is_validation(s)),
            })
            .cloned()
            .collect();
        if chosen.is_empty() {
            let splits: Vec<String> = set
                .sequences
                .iter()
                .map(|s| format!("{} ({})", s.name, s.split.name()))
                .collect();
            return Err(invalid(format!(
                "no `{}` sequences{} (the root has: {})",
                selection.name(),
                if without_validation {
                    " besides the validation ones"
                } else {
                    ""
                },
                splits.join(", ")
            )));
        }
        Ok(chosen)
    }

    /// The root as given, for messages.
    pub fn root(&self) -> &Path {
        &self.root
    }
}

/// The `[data]` and `[crop]` tables of a run's config.toml (the rest is the trainer's).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct RunExperiment {
    pub data: DataConfig,
    pub crop: CropConfig,
}

impl RunExperiment {
    /// The run config of the checkpoint `weights` ([`crate::run_layout::config_of_checkpoint`]);
    /// `None` when there is none. Its `data.root` is as the run was given it: a relative root that
    /// is not there from the working directory is looked up from the run folder's parent folders (the folder
    /// the run was started in is one of them for a run directory below it, as `runs/NAME`).
    pub fn beside(weights: &Path) -> Result<Option<(PathBuf, RunExperiment)>> {
        let Some(path) = crate::run_layout::config_of_checkpoint(weights) else {
            return Ok(None);
        };
        let io = |error| DataError::Io {
            path: path.clone(),
            error,
        };
        let text = std::fs::read_to_string(&path).map_err(io)?;
        let malformed = |message: String| DataError::MalformedRunConfig {
            path: path.clone(),
            message,
        };
        let mut run: RunExperiment = toml::from_str(&text).map_err(|e| malformed(e.to_string()))?;
        let mut ranges = crate::ranges::Ranges::new();
        run.crop.check_ranges("crop", &mut ranges);
        ranges.finish().map_err(|e| malformed(e.to_string()))?;
        let root = &run.data.root;
        if root.is_relative() && !root.exists() {
            let absolute = std::path::absolute(&path).map_err(io)?;
            if let Some(found) = absolute
                .ancestors()
                .skip(1)
                .map(|a| a.join(root))
                .find(|p| p.exists())
            {
                run.data.root = found;
            }
        }
        Ok(Some((path, run)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sequence::Sequence;

    fn sequence(name: &str, split: Split) -> Sequence {
        Sequence {
            name: name.into(),
            split,
            frames: Vec::new(),
            poses: Vec::new(),
            fields: Vec::new(),
        }
    }

    fn set() -> SequenceSet {
        SequenceSet {
            sequences: vec![
                sequence("a", Split::Train),
                sequence("b", Split::Train),
                sequence("c", Split::Test),
                sequence("d", Split::Unassigned),
            ],
            cuts: Vec::new(),
            absent_clips: Vec::new(),
        }
    }

    fn config(validation: &[&str]) -> DataConfig {
        DataConfig {
            root: "root".into(),
            train: SplitSelection::Train,
            train_sequences: Vec::new(),
            validation: validation.iter().map(|s| s.to_string()).collect(),
            test: SplitSelection::Test,
        }
    }

    fn names(s: &[Sequence]) -> Vec<&str> {
        s.iter().map(|s| s.name.as_str()).collect()
    }

    #[test]
    fn train_sequences_narrow_the_training_set_by_name() {
        let cfg = DataConfig {
            train: SplitSelection::All,
            train_sequences: vec!["a".into(), "d".into()],
            ..config(&["b"])
        };
        assert_eq!(names(&cfg.training(&set()).unwrap()), ["a", "d"]);
        // A validation sequence (or one not in the root) cannot be named for training.
        for bad in ["b", "nowhere"] {
            let cfg = DataConfig {
                train_sequences: vec![bad.into()],
                ..cfg.clone()
            };
            let err = cfg.training(&set()).unwrap_err().to_string();
            assert!(
                err.contains(&format!("`{bad}`")) && err.contains("root"),
                "{err}"
            );
        }
    }

    #[test]
    fn roles_never_overlap() {
        let cfg = config(&["b"]);
        let set = set();
        assert_eq!(names(&cfg.training(&set).unwrap()), ["a"]);
        let all = DataConfig {
            train: SplitSelection::All,
            ..cfg.clone()
        };
        assert_eq!(names(&all.training(&set).unwrap()), ["a", "c", "d"]);
        assert_eq!(
            names(&cfg.select(&set, SplitSelection::Validation).unwrap()),
            ["b"]
        );
        assert_eq!(
            names(&cfg.select(&set, SplitSelection::Test).unwrap()),
            ["c"]
        );
        assert_eq!(
            names(&cfg.select(&set, SplitSelection::All).unwrap()),
            ["a", "b", "c", "d"]
        );
    }

    #[test]
    fn bad_validation_names_are_refused() {
        let err = config(&["zz"]).training(&set()).unwrap_err();
        assert!(err.to_string().contains("`zz` is not in the root"), "{err}");
        let err = config(&["c"])
            .select(&set(), SplitSelection::Train)
            .unwrap_err();
        assert!(err.to_string().contains("is a test sequence"), "{err}");
        let err = config(&[])
            .select(&set(), SplitSelection::Validation)
            .unwrap_err();
        assert!(
            err.to_string().contains("no `validation` sequences"),
            "{err}"
        );
    }

    #[test]
    fn the_run_config_beside_a_checkpoint_is_found_checked_and_its_root_resolved() {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("runs/a");
        std::fs::create_dir_all(run.join("last")).unwrap();
        std::fs::create_dir_all(dir.path().join("data/tree")).unwrap();
        let weights = run.join("last/model.bpk");
        assert!(RunExperiment::beside(&weights).unwrap().is_none());
        let config = run.join(crate::run_layout::CONFIG);
        let text = |z_max: f32| {
            format!(
                "seed = 0\n[data]\nroot = \"data/tree\"\ntrain = \"train\"\nvalidation = []\n\
                 test = \"test\"\n[crop]\nfov_crop = true\nz_min_m = -3.0\nz_max_m = {z_max:?}\n\
                 [training]\nepochs = 2\n"
            )
        };
        std::fs::write(&config, text(3.0)).unwrap();
        // From last/, the run folder's config; the relative root from the folder above `runs/`.
        let (found, experiment) = RunExperiment::beside(&weights).unwrap().unwrap();
        assert_eq!(found, run.join("last/..").join(crate::run_layout::CONFIG));
        assert!(experiment.data.root.ends_with("data/tree") && experiment.data.root.is_absolute());
        std::fs::write(&config, text(-5.0)).unwrap();
        let error = RunExperiment::beside(&weights).unwrap_err().to_string();
        assert!(
            error.contains("config.toml: not a ronet-train run config")
                && error.contains("z_min_m"),
            "{error}"
        );
    }
}
