//! `ronet-eval`: the paper's odometry metric over trajectory files, with reports and plots.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context as _, bail};
use clap::Parser;
use ronet_eval::inputs::{pair_by_name, read_collection};
use ronet_eval::output::{SequenceTracks, results_markdown, write_outputs};
use ronet_eval::report::report_json;
use ronet_eval::{
    EvalOptions, MethodReport, Preset, Protocol, SequenceInput, TrajectoryFormat, evaluate,
};

#[derive(Parser, Debug)]
#[command(
    name = "ronet-eval",
    version,
    about = "Evaluate radar odometry with the CAO-RONet paper's protocol (t_rel in m/m, r_rel in deg/m)"
)]
struct Cli {
    /// Estimated trajectory: a file, or a folder of per-sequence files paired with --gt by file stem.
    #[arg(long)]
    est: Option<PathBuf>,
    /// Ground truth: a file, a folder of per-sequence files, or a folder of radar-sequence folders.
    #[arg(long)]
    gt: Option<PathBuf>,
    /// Protocol preset: vod (the paper's tables) or kitti.
    #[arg(long, value_enum, default_value = "vod")]
    preset: Preset,
    /// A protocol file (as written to protocol.toml) instead of the preset.
    #[arg(long)]
    protocol: Option<PathBuf>,
    /// Trajectory file format (detected from the first line when not given).
    #[arg(long, value_enum)]
    format: Option<TrajectoryFormat>,
    /// Ignore estimate poses beyond the end of the ground truth instead of failing.
    #[arg(long)]
    allow_longer: bool,
    /// Write results.md/.csv/.json, protocol.toml, trajectories and plots here (replaced whole).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON document instead of the tables.
    #[arg(long)]
    json: bool,
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (Some(est_path), Some(gt_path)) = (&cli.est, &cli.gt) else {
        bail!("nothing to evaluate: pass --est EST and --gt GT");
    };
    let protocol = match &cli.protocol {
        Some(path) => Protocol::read(path)?,
        None => Protocol::preset(cli.preset),
    };
    let est = read_collection(est_path, cli.format)
        .with_context(|| format!("reading estimates {}", est_path.display()))?;
    let gt = read_collection(gt_path, cli.format)
        .with_context(|| format!("reading ground truth {}", gt_path.display()))?;
    let pairs = pair_by_name(est, gt)?;
    let inputs: Vec<SequenceInput<'_>> = pairs
        .iter()
        .map(|(g, e)| SequenceInput {
            name: &g.name,
            gt: &g.trajectory.poses,
            est: &e.trajectory.poses,
        })
        .collect();
    let report = evaluate(
        &inputs,
        &protocol,
        &EvalOptions {
            allow_longer: cli.allow_longer,
        },
    )?;
    let method = est_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "estimate".into());
    let json = report_json(&report);
    let rows = vec![MethodReport {
        method: method.clone(),
        report,
        ms_per_frame: None,
    }];
    if let Some(out) = &cli.out {
        let tracks: Vec<SequenceTracks> = pairs
            .iter()
            .map(|(g, e)| SequenceTracks {
                name: g.name.clone(),
                gt: g.trajectory.poses.clone(),
                estimates: vec![(method.clone(), e.trajectory.poses.clone())],
            })
            .collect();
        let files = write_outputs(out, &rows, &tracks, &json)
            .with_context(|| format!("writing {}", out.display()))?;
        eprintln!("wrote {} files to {}", files.len(), out.display());
    }
    if cli.json {
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else {
        print!("{}", results_markdown(&rows));
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
