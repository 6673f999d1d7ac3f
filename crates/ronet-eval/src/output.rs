//! The `--out DIR` folder: `results.md`, `results.csv`, `results.json`, `protocol.toml`, the
//! trajectories (KITTI and TUM) and the plots. Built in a staging folder and swapped in whole, so a
//! crash never leaves a folder that looks complete.

use std::path::{Path, PathBuf};

use ronet_data::geometry::Pose;
use ronet_data::output::{OutputKind, StagedDir, write_atomic};

use crate::error::{EvalError, Result};
use crate::plot::{self, Track};
use crate::report::{MethodReport, csv, details_table, markdown_table};
use crate::trajectory::Trajectory;

/// One sequence's ground truth and every method's estimate of it (same order as the reports).
#[derive(Debug, Clone)]
pub struct SequenceTracks {
    pub name: String,
    pub gt: Vec<Pose>,
    /// (method, estimated poses)
    pub estimates: Vec<(String, Vec<Pose>)>,
    /// Each frame's time in seconds where known (the data's scan times): the TUM files carry them.
    pub times: Option<Vec<f64>>,
}

/// Frame rate used for TUM timestamps of trajectories without their own.
pub const TUM_FRAME_RATE_HZ: f64 = 13.0;

fn file_safe(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The Markdown results document.
pub fn results_markdown(rows: &[MethodReport]) -> String {
    let mut out = String::from("# Odometry results\n\n");
    if let Some(first) = rows.first() {
        let p = &first.report.protocol;
        out.push_str(&format!(
            "Protocol `{}`: segments {:?} m, first frames every {}, averaging {}, rotation form {}; t_rel in m/m, r_rel in deg/m.\n\n",
            p.preset,
            p.segment_lengths_m,
            p.step_frames,
            p.averaging.name(),
            p.rotation_form.name()
        ));
    }
    out.push_str(&markdown_table(rows));
    for row in rows {
        out.push_str(&format!(
            "\n## {}\n\n{}",
            row.method,
            details_table(&row.report)
        ));
        for note in &row.report.notes {
            out.push_str(&format!("\n- {note}"));
        }
        if !row.report.notes.is_empty() {
            out.push('\n');
        }
    }
    out
}

/// What `ronet-eval --out` writes; it replaces only a folder of this kind (or an empty one).
pub const RESULTS: OutputKind = OutputKind {
    name: "ronet-eval results",
    unmarked_entries: &[
        "plots",
        "protocol.toml",
        "results.csv",
        "results.json",
        "results.md",
        "trajectories",
    ],
};

/// Writes everything into `out` (replacing an earlier `out` of [`RESULTS`], nothing else); returns
/// the files written, relative to `out`.
pub fn write_outputs(
    out: &Path,
    rows: &[MethodReport],
    tracks: &[SequenceTracks],
    json: &serde_json::Value,
) -> Result<Vec<PathBuf>> {
    let staged = StagedDir::new(out, RESULTS)?;
    let dir = staged.path().to_owned();
    let mut written = Vec::new();
    let mut put = |name: &str, bytes: &[u8]| -> Result<()> {
        write_atomic(&dir.join(name), bytes)?;
        written.push(PathBuf::from(name));
        Ok(())
    };
    put("results.md", results_markdown(rows).as_bytes())?;
    put("results.csv", csv(rows).as_bytes())?;
    put(
        "results.json",
        (serde_json::to_string_pretty(json).expect("json serialises") + "\n").as_bytes(),
    )?;
    if let Some(first) = rows.first() {
        put("protocol.toml", first.report.protocol.to_toml().as_bytes())?;
    }
    for seq in tracks {
        for (method, poses) in &seq.estimates {
            let traj = Trajectory {
                poses: poses.clone(),
                timestamps: seq
                    .times
                    .as_ref()
                    .filter(|t| t.len() >= poses.len())
                    .map(|t| t[..poses.len()].to_vec()),
            };
            let texts = [
                ("kitti", "txt", traj.to_kitti()),
                ("tum", "tum", traj.to_tum(TUM_FRAME_RATE_HZ)),
            ];
            for (format, ext, text) in texts {
                let folder = format!("trajectories/{format}/{}", file_safe(method));
                std::fs::create_dir_all(dir.join(&folder))
                    .map_err(|e| EvalError::io(dir.join(&folder), e))?;
                put(
                    &format!("{folder}/{}.{ext}", file_safe(&seq.name)),
                    text.as_bytes(),
                )?;
            }
        }
    }
    std::fs::create_dir_all(dir.join("plots")).map_err(|e| EvalError::io(dir.join("plots"), e))?;
    for seq in tracks {
        let estimates: Vec<Track<'_>> = seq
            .estimates
            .iter()
            .map(|(m, p)| Track { label: m, poses: p })
            .collect();
        let stem = dir
            .join("plots")
            .join(format!("trajectory_{}", file_safe(&seq.name)));
        for p in plot::trajectories(&stem, &seq.name, &seq.gt, &estimates)? {
            written.push(p.strip_prefix(&dir).expect("inside the folder").to_owned());
        }
    }
    for p in plot::error_vs_length(&dir.join("plots/error_vs_length"), rows)? {
        written.push(p.strip_prefix(&dir).expect("inside the folder").to_owned());
    }
    staged.publish()?;
    Ok(written)
}
