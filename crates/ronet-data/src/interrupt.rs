//! Folders removed when the process is interrupted (SIGINT, SIGTERM, SIGHUP): the temporary copy
//! of a converted bag, the staging folder of an output being built. Their `Drop` removes them on
//! an error or a panic; a signal ends the process without running it, which left them behind
//! (`ronet-eval --data BAG` stopped by Ctrl-C kept a 92 MB copy in the temp folder).
//!
//! The first [`remove_on_interrupt`] starts a thread that waits for those signals; on one it
//! removes every folder still registered and ends the process as the signal would have
//! (exit status 128 + the signal's number).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, Once};

/// Registered folders by id; a staging folder is removed only while it holds ronet's marker.
static FOLDERS: Mutex<Vec<(u64, PathBuf, Option<&'static str>)>> = Mutex::new(Vec::new());
static NEXT_ID: AtomicU64 = AtomicU64::new(0);
static WATCH: Once = Once::new();

/// A folder removed if the process is interrupted while this lives; dropping it unregisters the
/// folder (which stays, or is removed by its owner).
#[derive(Debug)]
pub struct RemoveOnInterrupt {
    id: u64,
}

impl Drop for RemoveOnInterrupt {
    fn drop(&mut self) {
        if let Ok(mut folders) = FOLDERS.lock() {
            folders.retain(|(id, _, _)| *id != self.id);
        }
    }
}

/// Registers `folder` for removal on an interrupt; with a `marker`, it is removed only if it holds
/// that file then (a staging folder holds ronet's output marker once it is ronet's to remove).
pub fn remove_on_interrupt(folder: &Path, marker: Option<&'static str>) -> RemoveOnInterrupt {
    WATCH.call_once(watch);
    let id = NEXT_ID.fetch_add(1, Ordering::Relaxed);
    FOLDERS
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push((id, folder.to_owned(), marker));
    RemoveOnInterrupt { id }
}

#[cfg(unix)]
fn watch() {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP]) else {
        return; // no handler: the folders stay behind, as without this module
    };
    std::thread::spawn(move || {
        if let Some(signal) = signals.forever().next() {
            let folders = FOLDERS.lock().unwrap_or_else(|e| e.into_inner());
            for (_, folder, marker) in folders.iter() {
                if marker.is_none_or(|m| folder.join(m).is_file()) {
                    // The other threads run on and may add a file while the folder is emptied
                    // (then removing it fails as not empty): again, until it is gone.
                    for _ in 0..100 {
                        if std::fs::remove_dir_all(folder).is_ok() || !folder.exists() {
                            break;
                        }
                    }
                }
            }
            std::process::exit(128 + signal);
        }
    });
}

#[cfg(not(unix))]
fn watch() {}
