//! Writing outputs so that an interrupted run never leaves something that looks complete: files go
//! to a temporary name and are renamed into place; folders are built beside the target and swapped in.

use std::path::{Path, PathBuf};

use crate::error::{DataError, Result};
use crate::interrupt::{RemoveOnInterrupt, remove_on_interrupt};

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(|e| DataError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| DataError::io(path, e))
}

/// Writes `text` to stdout. A reader that stopped reading (`ronet-eval … | head`, `… | grep -q`) is
/// not an error: the command has nothing more to say to it. Every binary prints its results here,
/// never with `print!`, which panics on a closed pipe.
pub fn print_stdout(text: &str) -> std::io::Result<()> {
    use std::io::Write as _;
    let mut stdout = std::io::stdout().lock();
    match stdout
        .write_all(text.as_bytes())
        .and_then(|()| stdout.flush())
    {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => other,
    }
}

/// The file inside every folder ronet writes whole: its first line names the kind of output
/// (`ronet-eval results`, …). Only a folder marked with the same kind is ever replaced.
pub const MARKER: &str = ".ronet-output";

/// What a [`StagedDir`] writes and may replace.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OutputKind {
    /// The marker's first line.
    pub name: &'static str,
    /// The entries such a folder held before folders were marked: a folder holding nothing else
    /// is taken as one written by an earlier ronet.
    pub unmarked_entries: &'static [&'static str],
}

/// A folder being built at a hidden sibling of its final place (`.<name>.partial`).
#[derive(Debug)]
pub struct StagedDir {
    staging: PathBuf,
    target: PathBuf,
    kind: OutputKind,
    _interrupt: RemoveOnInterrupt,
}

/// Whether `path` may be replaced by an output of `kind`: absent, an empty folder, or a folder
/// ronet wrote as that kind. Never a file, never another folder.
pub fn check_replaceable(path: &Path, kind: OutputKind) -> Result<()> {
    let refuse = |why: String| {
        Err(DataError::InvalidArgument {
            path: path.to_owned(),
            message: format!("{why}; not replacing it (choose another output folder)"),
        })
    };
    let meta = match std::fs::symlink_metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(DataError::io(path, e)),
        Ok(meta) => meta,
    };
    if !meta.is_dir() {
        return refuse("exists and is not a folder".into());
    }
    let entries: Vec<String> = std::fs::read_dir(path)
        .map_err(|e| DataError::io(path, e))?
        .map(|e| {
            e.map(|e| e.file_name().to_string_lossy().into_owned())
                .map_err(|err| DataError::io(path, err))
        })
        .collect::<Result<_>>()?;
    if entries.is_empty() {
        return Ok(());
    }
    let marker = path.join(MARKER);
    if let Ok(text) = std::fs::read_to_string(&marker) {
        let written = text.lines().next().unwrap_or_default().trim().to_string();
        if written == kind.name {
            return Ok(());
        }
        return refuse(format!(
            "holds {written}, not {} (its {MARKER} says so)",
            kind.name
        ));
    }
    if entries
        .iter()
        .all(|e| kind.unmarked_entries.contains(&e.as_str()))
    {
        return Ok(());
    }
    refuse(format!(
        "is a folder ronet did not write as {} (no {MARKER} in it)",
        kind.name
    ))
}

/// Refuses an output folder `out` that is, holds or lies inside one of the command's `inputs`.
pub fn check_not_an_input(out: &Path, inputs: &[&Path]) -> Result<()> {
    let resolve = |p: &Path| std::fs::canonicalize(p).ok();
    // `out` may not exist yet: resolve its nearest existing ancestor and append the rest.
    let out_abs = match resolve(out) {
        Some(p) => p,
        None => {
            let parent = out.parent().filter(|p| !p.as_os_str().is_empty());
            match (parent.and_then(resolve), out.file_name()) {
                (Some(parent), Some(name)) => parent.join(name),
                _ => std::env::current_dir()
                    .map_err(|e| DataError::io(out, e))?
                    .join(out),
            }
        }
    };
    for input in inputs {
        let Some(input_abs) = resolve(input) else {
            continue;
        };
        if input_abs.starts_with(&out_abs) || out_abs.starts_with(&input_abs) {
            return Err(DataError::InvalidArgument {
                path: out.to_owned(),
                message: format!(
                    "the output folder would replace the input {} of the same command",
                    input.display()
                ),
            });
        }
    }
    Ok(())
}

/// A staging folder that was never published (an error, a panic) is removed: only ours, marked.
impl Drop for StagedDir {
    fn drop(&mut self) {
        if self.staging.join(MARKER).is_file() {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

impl StagedDir {
    /// Starts a fresh staging folder for `target`, refusing a target it may not replace
    /// ([`check_replaceable`]); a stale staging folder of an interrupted run is removed.
    pub fn new(target: &Path, kind: OutputKind) -> Result<StagedDir> {
        check_replaceable(target, kind)?;
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "out".into());
        let staging = target.with_file_name(format!(".{name}.partial"));
        if staging.exists() {
            check_replaceable(&staging, kind)?;
            std::fs::remove_dir_all(&staging).map_err(|e| DataError::io(&staging, e))?;
        }
        let interrupt = remove_on_interrupt(&staging, Some(MARKER));
        std::fs::create_dir_all(&staging).map_err(|e| DataError::io(&staging, e))?;
        write_atomic(
            &staging.join(MARKER),
            format!(
                "{}\nWritten whole by ronet, which replaces this folder only with another {}.\n",
                kind.name, kind.name
            )
            .as_bytes(),
        )?;
        Ok(StagedDir {
            staging,
            target: target.to_owned(),
            kind,
            _interrupt: interrupt,
        })
    }

    /// Where to write the contents.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// Replaces `target` (if any) by the staged folder.
    pub fn publish(self) -> Result<PathBuf> {
        // Again: something may have appeared at the target while the folder was being built.
        check_replaceable(&self.target, self.kind)?;
        if self.target.exists() {
            let old = self.staging.with_extension("old");
            std::fs::rename(&self.target, &old).map_err(|e| DataError::io(&self.target, e))?;
            std::fs::rename(&self.staging, &self.target)
                .map_err(|e| DataError::io(&self.target, e))?;
            std::fs::remove_dir_all(&old).map_err(|e| DataError::io(&old, e))?;
        } else {
            std::fs::rename(&self.staging, &self.target)
                .map_err(|e| DataError::io(&self.target, e))?;
        }
        Ok(self.target.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const KIND: OutputKind = OutputKind {
        name: "test output",
        unmarked_entries: &["old.txt"],
    };

    #[test]
    fn an_output_folder_replaces_only_its_own_kind() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("notes.txt");
        std::fs::write(&file, "mine").unwrap();
        let err = StagedDir::new(&file, KIND).unwrap_err().to_string();
        assert!(
            err.contains("not a folder") && err.contains("notes.txt"),
            "{err}"
        );
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "mine");

        let data = dir.path().join("data");
        std::fs::create_dir_all(data.join("radar")).unwrap();
        let err = StagedDir::new(&data, KIND).unwrap_err().to_string();
        assert!(err.contains("did not write"), "{err}");
        assert!(data.join("radar").is_dir());

        let other = OutputKind {
            name: "other output",
            unmarked_entries: &[],
        };
        let out = dir.path().join("out");
        StagedDir::new(&out, other).unwrap().publish().unwrap();
        let err = StagedDir::new(&out, KIND).unwrap_err().to_string();
        assert!(err.contains("holds other output"), "{err}");
        StagedDir::new(&out, other).unwrap().publish().unwrap();
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(left.len(), 3, "no staging folder left behind");
    }

    #[test]
    fn an_output_folder_may_not_be_an_input() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        std::fs::create_dir_all(data.join("seq")).unwrap();
        for out in [data.clone(), dir.path().to_path_buf(), data.join("seq")] {
            assert!(
                check_not_an_input(&out, &[&data]).is_err(),
                "{}",
                out.display()
            );
        }
        check_not_an_input(&dir.path().join("eval"), &[&data]).unwrap();
        check_not_an_input(&dir.path().join("new/eval"), &[&data]).unwrap();
    }

    #[test]
    fn staged_dir_replaces_the_target_whole() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out");
        std::fs::create_dir_all(&target).unwrap();
        std::fs::write(target.join("old.txt"), "old").unwrap();
        let staged = StagedDir::new(&target, KIND).unwrap();
        write_atomic(&staged.path().join("new.txt"), b"new").unwrap();
        assert!(
            target.join("old.txt").exists(),
            "target untouched until publish"
        );
        staged.publish().unwrap();
        assert!(!target.join("old.txt").exists());
        assert_eq!(
            std::fs::read_to_string(target.join("new.txt")).unwrap(),
            "new"
        );
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(left.len(), 1, "no staging or backup folder left");
    }
}
