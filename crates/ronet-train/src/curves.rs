//! Learning curves: a run's `metrics.csv` (validation and training fit against pairs seen) and
//! `levels.csv` (the classical methods on the same sequences) drawn as `curves.svg` / `.png`, for
//! one run by the trainer after every validation, for several overlaid by `ronet-train curves`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use ronet_eval::plot::{Curve, CurveLevel, learning_curves};

use crate::error::{Result, TrainError};
use crate::run_dir::RunDir;

/// A run's curves and levels as its files hold them.
#[derive(Debug, Clone)]
pub struct RunCurves {
    pub curve: Curve,
    pub levels: Vec<CurveLevel>,
}

/// A CSV file with a header row: each row as column name → value.
fn read_csv(path: &Path) -> Result<Vec<HashMap<String, String>>> {
    let text = std::fs::read_to_string(path).map_err(|error| TrainError::io(path, error))?;
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header: Vec<&str> = lines
        .next()
        .ok_or_else(|| TrainError::Config {
            path: path.into(),
            message: "empty file (no header row)".into(),
        })?
        .split(',')
        .collect();
    Ok(lines
        .map(|line| {
            header
                .iter()
                .zip(line.split(','))
                .map(|(k, v)| (k.trim().to_owned(), v.trim().to_owned()))
                .collect()
        })
        .collect())
}

/// A column's number in a row; `None` when empty (no validation at that epoch).
fn number(row: &HashMap<String, String>, key: &str, path: &Path) -> Result<Option<f64>> {
    match row.get(key).map(String::as_str) {
        None | Some("") => Ok(None),
        Some(v) => v.parse().map(Some).map_err(|_| TrainError::Config {
            path: path.into(),
            message: format!("column `{key}`: `{v}` is not a number"),
        }),
    }
}

/// Reads `metrics.csv` and `levels.csv` (optional) of the run in `dir`, labelled with the
/// folder's name.
pub fn read_run(dir: &Path) -> Result<RunCurves> {
    let run = RunDir::new(dir);
    let label = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| dir.display().to_string());
    let metrics = run.metrics();
    let rows = read_csv(&metrics)?;
    if rows.first().is_some_and(|r| !r.contains_key("pairs")) {
        return Err(TrainError::Config {
            path: metrics,
            message: "no `pairs` column: written by a ronet-train without learning curves".into(),
        });
    }
    let mut curve = Curve {
        label,
        ..Curve::default()
    };
    for row in &rows {
        let Some(pairs) = number(row, "pairs", &metrics)? else {
            continue;
        };
        for (set, t, r) in [
            (&mut curve.validation, "val_t_rel", "val_r_rel"),
            (&mut curve.fit, "fit_t_rel", "fit_r_rel"),
        ] {
            if let (Some(t), Some(r)) = (number(row, t, &metrics)?, number(row, r, &metrics)?) {
                set.push((pairs, t, r));
            }
        }
    }
    let mut levels = Vec::new();
    if run.levels().is_file() {
        let path = run.levels();
        for row in read_csv(&path)? {
            let (Some(t_rel), Some(r_rel)) =
                (number(&row, "t_rel", &path)?, number(&row, "r_rel", &path)?)
            else {
                continue;
            };
            let set = row.get("set").cloned().unwrap_or_default();
            let method = row.get("method").cloned().unwrap_or_default();
            levels.push(CurveLevel {
                method: method.clone(),
                label: format!("{method} ({set})"),
                fit: set == "fit",
                t_rel,
                r_rel,
            });
        }
    }
    Ok(RunCurves { curve, levels })
}

/// Draws the runs overlaid into `<stem>.svg` / `.png`, the levels of the first run that has any.
pub fn write(stem: &Path, runs: &[RunCurves]) -> Result<Vec<PathBuf>> {
    let curves: Vec<Curve> = runs.iter().map(|r| r.curve.clone()).collect();
    let levels = runs
        .iter()
        .find(|r| !r.levels.is_empty())
        .map(|r| r.levels.clone())
        .unwrap_or_default();
    Ok(learning_curves(stem, &curves, &levels)?)
}

/// The run's own `curves.svg` / `.png` from its files.
pub fn write_run(run: &RunDir) -> Result<()> {
    write(&run.curves(), &[read_run(&run.path)?])?;
    Ok(())
}
