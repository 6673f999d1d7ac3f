//! `ronet-eval`: the paper's odometry metric over trajectory files, with reports and plots.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context as _, bail};
use clap::Parser;
use ronet_data::{PreprocessConfig, Sequence, Split, load_sequences};
use ronet_eval::baselines::run::evaluate_methods;
use ronet_eval::baselines::{BaselineConfig, Method};
use ronet_eval::inputs::{pair_by_name, read_collection};
use ronet_eval::output::{SequenceTracks, results_markdown, write_outputs};
use ronet_eval::report::{methods_json, report_json};
use ronet_eval::{
    EvalError, EvalOptions, MethodReport, Preset, Protocol, SequenceInput, TrajectoryFormat,
    evaluate,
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
    /// Classical methods to run, comma-separated: icp-po2po, icp-po2pl, gicp, ndt, kiss, doppler,
    /// doppler-icp (or `all`).
    #[arg(long, value_delimiter = ',')]
    method: Vec<String>,
    /// Data for --method: a VoD root, a synthetic VoD tree, or a folder of radar-sequence folders.
    #[arg(long)]
    data: Option<PathBuf>,
    /// Which sequences of --data: test, train or all.
    #[arg(long, value_enum, default_value = "test")]
    split: SplitArg,
    /// Only these sequences (comma-separated names).
    #[arg(long, value_delimiter = ',')]
    seqs: Vec<String>,
    /// Method parameters (TOML with [icp_po2po], [gicp], ... tables; defaults for what is left out).
    #[arg(long)]
    config: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum SplitArg {
    Test,
    Train,
    All,
}

/// The rows of the table and the tracks to plot, with the JSON document to print.
struct Evaluated {
    rows: Vec<MethodReport>,
    tracks: Vec<SequenceTracks>,
    json: serde_json::Value,
}

fn from_files(
    cli: &Cli,
    est_path: &Path,
    gt_path: &Path,
    protocol: &Protocol,
) -> anyhow::Result<Evaluated> {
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
        protocol,
        &EvalOptions {
            allow_longer: cli.allow_longer,
        },
    )?;
    let method = est_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "estimate".into());
    let json = report_json(&report);
    let tracks = pairs
        .iter()
        .map(|(g, e)| SequenceTracks {
            name: g.name.clone(),
            gt: g.trajectory.poses.clone(),
            estimates: vec![(method.clone(), e.trajectory.poses.clone())],
        })
        .collect();
    Ok(Evaluated {
        rows: vec![MethodReport {
            method,
            report,
            ms_per_frame: None,
        }],
        tracks,
        json,
    })
}

fn select_sequences(cli: &Cli, data: &Path) -> anyhow::Result<Vec<Sequence>> {
    let set = load_sequences(data).with_context(|| format!("reading {}", data.display()))?;
    for cut in &set.cuts {
        eprintln!("note: {cut}");
    }
    let all = set.sequences.len();
    let chosen: Vec<Sequence> = set
        .sequences
        .into_iter()
        .filter(|s| match cli.split {
            SplitArg::All => true,
            SplitArg::Test => s.split == Split::Test,
            SplitArg::Train => s.split == Split::Train,
        })
        .filter(|s| cli.seqs.is_empty() || cli.seqs.iter().any(|n| n == &s.name))
        .collect();
    if let Some(missing) = cli
        .seqs
        .iter()
        .find(|n| !chosen.iter().any(|s| &s.name == *n))
    {
        bail!(
            "sequence `{missing}` is not among the {:?} sequences of {}",
            cli.split,
            data.display()
        );
    }
    if chosen.is_empty() {
        bail!(
            "no {:?} sequences among the {all} of {} (radar-sequence folders without a split key are `unassigned`: use --split all)",
            cli.split,
            data.display()
        );
    }
    Ok(chosen)
}

fn from_methods(cli: &Cli, data: &Path, protocol: &Protocol) -> anyhow::Result<Evaluated> {
    let methods = if cli.method.iter().any(|m| m == "all") {
        Method::ALL.to_vec()
    } else {
        cli.method
            .iter()
            .map(|m| Method::parse(m).ok_or_else(|| EvalError::UnknownMethod(m.clone())))
            .collect::<Result<_, _>>()?
    };
    let config = match &cli.config {
        Some(path) => BaselineConfig::read(path)?,
        None => BaselineConfig::default(),
    };
    let sequences = select_sequences(cli, data)?;
    let (rows, tracks) = evaluate_methods(
        &methods,
        &config,
        &sequences,
        &PreprocessConfig::default(),
        protocol,
    )?;
    let json = methods_json(&rows);
    Ok(Evaluated { rows, tracks, json })
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let protocol = match &cli.protocol {
        Some(path) => Protocol::read(path)?,
        None => Protocol::preset(cli.preset),
    };
    let evaluated = match (&cli.est, &cli.gt, &cli.data) {
        (Some(est), Some(gt), None) if cli.method.is_empty() => {
            from_files(&cli, est, gt, &protocol)?
        }
        (None, None, Some(data)) if !cli.method.is_empty() => from_methods(&cli, data, &protocol)?,
        _ => bail!(
            "nothing to evaluate: pass --est EST and --gt GT, or --method NAME[,NAME...] and --data ROOT"
        ),
    };
    let Evaluated { rows, tracks, json } = evaluated;
    if let Some(out) = &cli.out {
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
