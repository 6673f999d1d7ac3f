//! `ronet-eval`: the paper's odometry metric over trajectory files, with reports and plots.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context as _, bail};
use clap::Parser;
use ronet_data::output::{check_not_an_input, check_replaceable};
use ronet_data::{
    CropConfig, DataConfig, PreprocessConfig, RunExperiment, Sequence, SequenceSet, Split,
    SplitSelection, load_sequences, sequence::is_part_of,
};
use ronet_eval::baselines::run::evaluate_methods;
use ronet_eval::baselines::{BaselineConfig, Method};
use ronet_eval::inputs::{pair_by_name, read_collection};
use ronet_eval::learned::evaluate_checkpoint;
use ronet_eval::output::{RESULTS, SequenceTracks, results_markdown, write_outputs};
use ronet_eval::report::{methods_json, report_json};
use ronet_eval::trajectory::associate_by_time;
use ronet_eval::{
    EvalError, EvalOptions, MethodReport, Preset, Protocol, RotationForm, SequenceInput,
    TrajectoryFormat, evaluate,
};
use ronet_model::Backend;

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
    /// How a segment's rotation error is computed (default: the preset's or protocol file's, `tool`).
    #[arg(long, value_enum)]
    rotation_form: Option<RotationForm>,
    /// Trajectory file format (detected from the first line when not given).
    #[arg(long, value_enum)]
    format: Option<TrajectoryFormat>,
    /// Ignore estimate poses beyond the end of the ground truth instead of failing.
    #[arg(long)]
    allow_longer: bool,
    /// TUM estimate and ground truth are paired by timestamp: each ground-truth pose with the
    /// estimate pose nearest in time, when within this many seconds (KITTI files pair by line).
    #[arg(long, default_value_t = 0.02, value_name = "SECONDS")]
    max_time_diff: f64,
    /// Write results.md/.csv/.json, protocol.toml, trajectories and plots to this folder, which may
    /// only be new, empty or an earlier --out (replaced whole; never a file or an input).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON document instead of the tables.
    #[arg(long)]
    json: bool,
    /// Classical methods to run, comma-separated: icp-po2po, icp-po2pl, gicp, ndt, kiss, doppler,
    /// doppler-icp, kiss-doppler (or `all` for these eight), and the sensorless predictors
    /// zero-motion and constant-velocity (the mean step of the data's training sequences).
    #[arg(long, value_delimiter = ',')]
    method: Vec<String>,
    /// A CAO-RONet checkpoint (`runs/NAME/model.bpk`, with `model.toml` beside it): runs the
    /// streaming odometer (method `ronet`). Data, crop and split default to the run's config.toml.
    #[arg(long)]
    ckpt: Option<PathBuf>,
    /// Where the checkpoint runs.
    #[arg(long, value_enum, default_value = "flex")]
    backend: Backend,
    /// Pairs per forward batch of the checkpoint.
    #[arg(long, default_value_t = 16)]
    batch: usize,
    /// Data for --method/--ckpt: a VoD root, a synthetic VoD tree, a folder of radar-sequence
    /// folders, or a ROS 1 bag / MCAP file (with --topic, --gt-topic; converted in one pass into
    /// a temporary radar-sequence folder, whose sequence is evaluated whole: --split all).
    #[arg(long)]
    data: Option<PathBuf>,
    #[command(flatten)]
    bag: ronet_data::bag::BagArgs,
    /// Which sequences of --data: test, train, all, or (with --ckpt) validation, the run's
    /// validation sequences. Default: test, or the run's `[data] test` with --ckpt.
    #[arg(long, value_enum)]
    split: Option<SplitArg>,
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
    Validation,
}

impl SplitArg {
    fn selection(self) -> SplitSelection {
        match self {
            SplitArg::Test => SplitSelection::Test,
            SplitArg::Train => SplitSelection::Train,
            SplitArg::All => SplitSelection::All,
            SplitArg::Validation => SplitSelection::Validation,
        }
    }
}

/// The run config beside a checkpoint ([`RunExperiment::beside`]), after checking that the
/// checkpoint is there.
fn run_data(ckpt: &Path) -> anyhow::Result<Option<(PathBuf, RunExperiment)>> {
    if !ckpt.is_file() {
        let hint = if ckpt.extension().is_some_and(|e| e == "mpk") {
            ": ronet checkpoints are Burn 0.22 burnpack files, NAME.bpk beside NAME.toml \
             (ronet-train writes runs/NAME/model.bpk; Burn 0.22 has no .mpk recorder)"
        } else {
            ""
        };
        bail!("{}: no such checkpoint file{hint}", ckpt.display());
    }
    Ok(RunExperiment::beside(ckpt)?)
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
    if !(cli.max_time_diff.is_finite() && cli.max_time_diff >= 0.0) {
        bail!(
            "--max-time-diff {}: expected a number of seconds >= 0",
            cli.max_time_diff
        );
    }
    let mut time_notes = Vec::new();
    let pairs: Vec<_> = pair_by_name(est, gt)?
        .into_iter()
        .map(|(mut g, mut e)| {
            if let Some((gt, est, note)) =
                associate_by_time(&g.name, &g.trajectory, &e.trajectory, cli.max_time_diff)?
            {
                (g.trajectory, e.trajectory) = (gt, est);
                time_notes.push(note);
            }
            Ok((g, e))
        })
        .collect::<ronet_eval::Result<_>>()?;
    let inputs: Vec<SequenceInput<'_>> = pairs
        .iter()
        .map(|(g, e)| SequenceInput {
            name: &g.name,
            gt: &g.trajectory.poses,
            est: &e.trajectory.poses,
        })
        .collect();
    let mut report = evaluate(
        &inputs,
        protocol,
        &EvalOptions {
            allow_longer: cli.allow_longer,
        },
    )?;
    report.notes.splice(0..0, time_notes);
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
            times: e.trajectory.timestamps.clone(),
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

/// The evaluated sequences of `data` and the training sequences (for `constant-velocity`).
/// Sequences are split at the frames the crop of `preprocess` empties (as training splits them).
fn select_sequences(
    cli: &Cli,
    data: &DataConfig,
    selection: SplitSelection,
    preprocess: &PreprocessConfig,
) -> anyhow::Result<(Vec<Sequence>, Vec<Sequence>)> {
    let root = &data.root;
    let set: SequenceSet = load_sequences(root)
        .and_then(|set| set.split_at_empty_frames(preprocess))
        .with_context(|| format!("reading {}", root.display()))?;
    for cut in &set.cuts {
        eprintln!("note: {cut}");
    }
    let chosen = data.select(&set, selection).map_err(|e| {
        anyhow::anyhow!(
            "{e} (radar-sequence folders without a split key are `unassigned`: use --split all)"
        )
    })?;
    let chosen: Vec<Sequence> = chosen
        .into_iter()
        .filter(|s| cli.seqs.is_empty() || cli.seqs.iter().any(|n| is_part_of(&s.name, n)))
        .collect();
    if let Some(missing) = cli
        .seqs
        .iter()
        .find(|n| !chosen.iter().any(|s| is_part_of(&s.name, n)))
    {
        bail!(
            "sequence `{missing}` is not among the `{}` sequences of {}",
            selection.name(),
            root.display()
        );
    }
    let training = data
        .training(&set)
        .unwrap_or_else(|_| set.by_split(Split::Train).cloned().collect());
    Ok((chosen, training))
}

fn parse_methods(cli: &Cli) -> anyhow::Result<Vec<Method>> {
    let mut methods = Vec::new();
    for name in &cli.method {
        if name == "all" {
            methods.extend(Method::ALL);
        } else {
            methods.push(Method::parse(name).ok_or_else(|| EvalError::UnknownMethod {
                name: name.clone(),
                known: Method::known_names(),
            })?);
        }
    }
    Ok(methods)
}

fn baseline_config(cli: &Cli, training: &[Sequence]) -> anyhow::Result<BaselineConfig> {
    let config = match &cli.config {
        Some(path) => BaselineConfig::read(path)?,
        None => BaselineConfig::default(),
    };
    Ok(config.with_mean_step_of(training))
}

/// Whether two paths name the same file or folder (as written, when either does not exist).
fn same_path(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    }
}

/// `--ckpt` (with any `--method` rows beside it).
fn from_checkpoint(cli: &Cli, ckpt: &Path, protocol: &Protocol) -> anyhow::Result<Evaluated> {
    let recorded = run_data(ckpt)?;
    let (data, crop) = match (&recorded, &cli.data) {
        (Some((_, run)), data) => {
            let mut d = run.data.clone();
            if let Some(root) = data.as_ref().filter(|root| !same_path(root, &d.root)) {
                // Another root: the run's validation names are its own, and only
                // `--split validation` asks for them.
                d.root = root.clone();
                if !matches!(cli.split, Some(SplitArg::Validation)) {
                    d.validation.clear();
                }
            }
            (d, run.crop.clone())
        }
        (None, Some(root)) => (DataConfig::of_root(root), CropConfig::default()),
        (None, None) => bail!(
            "{}: no run config.toml beside the checkpoint, so pass --data ROOT",
            ckpt.display()
        ),
    };
    if let Some((path, _)) = &recorded {
        eprintln!(
            "data ({}) and crop from {}",
            data.root.display(),
            path.display()
        );
    }
    if let Some(out) = &cli.out {
        check_not_an_input(out, &[&data.root])?;
    }
    let selection = cli.split.map(SplitArg::selection).unwrap_or(data.test);
    let (sequences, training) = select_sequences(cli, &data, selection, &crop.preprocess(1, &[]))?;
    let device = cli.backend.device()?;
    let methods = parse_methods(cli)?;
    let config = baseline_config(cli, &training)?;
    let (rows, tracks) = evaluate_checkpoint(
        ckpt, &device, &crop, &sequences, &methods, &config, protocol, cli.batch,
    )?;
    let json = methods_json(&rows);
    Ok(Evaluated { rows, tracks, json })
}

fn from_methods(cli: &Cli, root: &Path, protocol: &Protocol) -> anyhow::Result<Evaluated> {
    let methods = parse_methods(cli)?;
    let data = DataConfig::of_root(root);
    let selection = match cli.split.unwrap_or(SplitArg::Test) {
        SplitArg::Validation => {
            bail!("--split validation needs --ckpt (a run's validation sequences)")
        }
        other => other.selection(),
    };
    let preprocess = PreprocessConfig::default();
    let (sequences, training) = select_sequences(cli, &data, selection, &preprocess)?;
    let config = baseline_config(cli, &training)?;
    let (rows, tracks) = evaluate_methods(&methods, &config, &sequences, &preprocess, protocol)?;
    let json = methods_json(&rows);
    Ok(Evaluated { rows, tracks, json })
}

/// A radar-sequence folder without ground truth (a bag without --gt-topic): the methods' odometry,
/// nothing scored; with --out each method's trajectory as TUM (`METHOD/NAME.txt`, the scans'
/// times).
fn odometry_only(cli: &Cli, dir: &Path) -> anyhow::Result<()> {
    use ronet_data::radar_sequence::RadarSequenceDir;
    use ronet_eval::baselines::run::{FrameData, run_sequence};
    let methods = parse_methods(cli)?;
    if cli.ckpt.is_some() || methods.is_empty() {
        bail!(
            "{}: no ground truth (no poses.txt), so nothing to score: --method NAME[,NAME...] runs \
             the odometry and --out DIR writes the trajectories",
            dir.display()
        );
    }
    if methods.contains(&Method::ConstantVelocity) {
        bail!("constant-velocity needs training sequences with ground truth (their mean step)");
    }
    let seq = RadarSequenceDir::open(dir)?;
    let times = seq.read_times()?;
    let calib = seq.read_calib()?;
    let preprocess = PreprocessConfig::default();
    let config = baseline_config(cli, &[])?;
    let frames = (0..seq.meta.frames)
        .map(|k| {
            let cloud = ronet_data::PointCloud::read_bin(&seq.frame_path(k), &seq.fields)?;
            let cropped = preprocess.crop(&cloud, calib.as_ref());
            Ok(FrameData::sampled(&cropped, &config.input, times[k]))
        })
        .collect::<ronet_data::Result<Vec<_>>>()?;
    let staged = match &cli.out {
        Some(out) => Some(ronet_data::output::StagedDir::new(out, RESULTS)?),
        None => None,
    };
    let mut text = format!(
        "{}: {} frames, no ground truth: odometry only\n\n| method | frames | path of the estimate (m) | ms/frame | guessed steps |\n|---|---:|---:|---:|---:|\n",
        seq.meta.name, seq.meta.frames
    );
    for &method in &methods {
        let run = run_sequence(method, &config, &frames);
        let path = ronet_data::geometry::path_length(&run.poses);
        text.push_str(&format!(
            "| {} | {} | {path:.1} | {:.2} | {} |\n",
            method.name(),
            run.frames,
            run.seconds * 1e3 / run.frames.max(1) as f64,
            run.fallbacks.len()
        ));
        if let Some(staged) = &staged {
            let folder = staged.path().join(method.name());
            std::fs::create_dir_all(&folder)
                .with_context(|| format!("creating {}", folder.display()))?;
            let trajectory = ronet_eval::Trajectory {
                poses: run.poses,
                timestamps: Some(times.clone()),
            };
            ronet_data::output::write_atomic(
                &folder.join(format!("{}.txt", seq.meta.name)),
                trajectory.to_tum(seq.meta.frame_rate_hz).as_bytes(),
            )?;
        }
    }
    if let Some(staged) = staged {
        let out = staged.publish()?;
        eprintln!("wrote the trajectories (TUM) to {}", out.display());
    }
    emit(&text)?;
    Ok(())
}

/// What is wrong with a combination of modes that `run` does not accept.
fn mode_conflict(
    cli: &Cli,
    est: &Option<PathBuf>,
    gt: &Option<PathBuf>,
    data: &Option<PathBuf>,
    ckpt: &Option<PathBuf>,
) -> String {
    let files = est.is_some() || gt.is_some();
    if files && (ckpt.is_some() || data.is_some() || !cli.method.is_empty()) {
        return "--est/--gt evaluate trajectory files; they do not combine with --ckpt, --method or --data (run them separately)".into();
    }
    match (est, gt) {
        (Some(_), None) => return "--est needs --gt (the ground truth to score it against)".into(),
        (None, Some(_)) => return "--gt needs --est (the estimate to score)".into(),
        _ => {}
    }
    if !cli.method.is_empty() && data.is_none() {
        return "--method needs --data ROOT (the sequences to run it on)".into();
    }
    if data.is_some() {
        return "--data needs --method NAME[,NAME...] or --ckpt (what to run on it)".into();
    }
    "nothing to evaluate: pass --est EST and --gt GT, --method NAME[,NAME...] and --data ROOT, or --ckpt runs/NAME/model.bpk".into()
}

fn run() -> anyhow::Result<()> {
    let mut cli = Cli::parse();
    // A bag is converted first and stands in for --data until the end of the run.
    let _converted = match &cli.data {
        Some(path) if ronet_data::bag::BagFormat::detect(path).is_some() => {
            let options = cli.bag.options().map_err(anyhow::Error::msg)?;
            let converted = ronet_data::bag::convert_to_temp(path, &options)
                .with_context(|| format!("cannot read {}", path.display()))?;
            eprintln!("{}", converted.report.to_text());
            cli.data = Some(converted.root.clone());
            cli.split.get_or_insert(SplitArg::All);
            Some(converted)
        }
        _ => None,
    };
    let mut protocol = match &cli.protocol {
        Some(path) => Protocol::read(path)?,
        None => Protocol::preset(cli.preset),
    };
    if let Some(form) = cli.rotation_form {
        protocol.rotation_form = form;
    }
    if let Some(out) = &cli.out {
        // Before any work: an --out that ronet may not replace, or that is one of the command's
        // inputs, fails now rather than after the evaluation.
        check_replaceable(out, RESULTS)?;
        let inputs: Vec<&Path> = [
            &cli.est,
            &cli.gt,
            &cli.data,
            &cli.ckpt,
            &cli.config,
            &cli.protocol,
        ]
        .into_iter()
        .flatten()
        .map(PathBuf::as_path)
        .collect();
        check_not_an_input(out, &inputs)?;
    }
    if let Some(data) = &cli.data
        && ronet_data::radar_sequence::RadarSequenceDir::detect(data)
        && !ronet_data::radar_sequence::RadarSequenceDir::open(data)?.has_poses()
    {
        return odometry_only(&cli, data);
    }
    let evaluated = match (&cli.est, &cli.gt, &cli.data, &cli.ckpt) {
        (Some(est), Some(gt), None, None) if cli.method.is_empty() => {
            from_files(&cli, est, gt, &protocol)?
        }
        (None, None, _, Some(ckpt)) => from_checkpoint(&cli, ckpt, &protocol)?,
        (None, None, Some(data), None) if !cli.method.is_empty() => {
            from_methods(&cli, data, &protocol)?
        }
        (est, gt, data, ckpt) => bail!("{}", mode_conflict(&cli, est, gt, data, ckpt)),
    };
    let Evaluated { rows, tracks, json } = evaluated;
    if let Some(out) = &cli.out {
        let files = write_outputs(out, &rows, &tracks, &json)
            .with_context(|| format!("writing {}", out.display()))?;
        eprintln!("wrote {} files to {}", files.len(), out.display());
    }
    if cli.json {
        emit(&format!("{}\n", serde_json::to_string_pretty(&json)?))?;
    } else {
        emit(&results_markdown(&rows))?;
    }
    Ok(())
}

/// Prints `text` to stdout; a reader that stopped reading (`ronet-eval … | head`) is not an error.
fn emit(text: &str) -> anyhow::Result<()> {
    use std::io::Write as _;
    let mut stdout = std::io::stdout().lock();
    match stdout
        .write_all(text.as_bytes())
        .and_then(|()| stdout.flush())
    {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => Ok(other?),
    }
}

fn main() -> ExitCode {
    ronet_model::backend::flush_denormals();
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
