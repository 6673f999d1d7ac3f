//! `ronet-eval`: the paper's odometry metric over trajectory files, with reports and plots.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context as _, bail};
use clap::Parser;
use ronet_data::output::{check_not_an_input, check_replaceable, print_stdout};
use ronet_data::{
    CropConfig, DataConfig, DataError, RunExperiment, Sequence, Split, SplitSelection,
    sequence::is_part_of,
};
use ronet_eval::baselines::{BaselineConfig, Method, odometer};
use ronet_eval::inputs::{pair_by_name, read_collection};
use ronet_eval::learned::Learned;
use ronet_eval::output::{RESULTS, SequenceTracks, results_markdown, write_outputs};
use ronet_eval::report::{methods_json, report_json};
use ronet_eval::trajectory::associate_by_time;
use ronet_eval::{
    EvalError, EvalOptions, MethodReport, Odometer, Protocol, SequenceInput, evaluate_seeded, score,
};
mod cli;
use cli::{Cli, SplitArg, mode_conflict};

#[global_allocator]
static ALLOCATOR: ronet_model::alloc::Allocator = ronet_model::alloc::Allocator;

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
            g.times_like(&e);
            e.times_like(&g);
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
    let mut report = score(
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
            runs: Vec::new(),
        }],
        tracks,
        json,
    })
}

/// The evaluated sequences of `data` and the training sequences (for `constant-velocity`).
/// Sequences are split at the frames `crop` empties (as training splits them).
fn select_sequences(
    cli: &Cli,
    data: &DataConfig,
    selection: SplitSelection,
    crop: &CropConfig,
) -> anyhow::Result<(Vec<Sequence>, Vec<Sequence>)> {
    let root = &data.root;
    let (set, chosen) = data.load(crop, selection).map_err(|e| match e {
        DataError::InvalidArgument { .. } => anyhow::anyhow!(
            "{e} (radar-sequence folders without a split key are `unassigned`: use --split all)"
        ),
        other => anyhow::Error::new(other).context(format!("reading {}", root.display())),
    })?;
    for cut in &set.cuts {
        eprintln!("note: {cut}");
    }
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

/// Methods as odometers, in `--method`'s order.
type Odometers<'a> = Vec<Box<dyn Odometer + 'a>>;

/// The configs of `--seeds N`'s runs: `config` with its seeds moved on by 0, 1, … N − 1.
fn seeded_configs(cli: &Cli, config: &BaselineConfig) -> Vec<BaselineConfig> {
    (0..cli.seeds as u64)
        .map(|k| config.with_seed_offset(k))
        .collect()
}

/// `--method`'s classical methods as odometers with the config `seeded[0]`, a randomized one once
/// per config of `seeded` (tagged with its seed) when there is more than one; the others once,
/// untagged.
fn classical<'a>(
    methods: &[Method],
    seeded: &'a [BaselineConfig],
) -> anyhow::Result<(Odometers<'a>, Vec<Option<u64>>)> {
    let (mut odometers, mut seeds) = (Vec::new(), Vec::new());
    for &m in methods {
        if seeded[0].seed_of(m).is_some() && seeded.len() > 1 {
            for config in seeded {
                odometers.push(Box::new(odometer(m, config)?) as Box<dyn Odometer>);
                seeds.push(config.seed_of(m));
            }
        } else {
            odometers.push(Box::new(odometer(m, &seeded[0])?) as Box<dyn Odometer>);
            seeds.push(None);
        }
    }
    Ok((odometers, seeds))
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
    let (sequences, training) = select_sequences(cli, &data, selection, &crop)?;
    let device = cli.backend.device()?;
    let methods = parse_methods(cli)?;
    let seeded = seeded_configs(cli, &baseline_config(cli, &training)?);
    let mut odometers: Odometers = vec![Box::new(Learned::load(ckpt, &device, &crop, cli.batch)?)];
    let (classical, mut seeds) = classical(&methods, &seeded)?;
    odometers.extend(classical);
    seeds.insert(0, None);
    let (rows, tracks) = evaluate_seeded(&mut odometers, &seeds, &sequences, &crop, protocol)?;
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
    let crop = CropConfig::default();
    let (sequences, training) = select_sequences(cli, &data, selection, &crop)?;
    let seeded = seeded_configs(cli, &baseline_config(cli, &training)?);
    let (mut odometers, seeds) = classical(&methods, &seeded)?;
    let (rows, tracks) = evaluate_seeded(&mut odometers, &seeds, &sequences, &crop, protocol)?;
    let json = methods_json(&rows);
    Ok(Evaluated { rows, tracks, json })
}

/// A radar-sequence folder without ground truth (a bag without --gt-topic): the methods' odometry,
/// nothing scored; with --out each method's trajectory as TUM (`METHOD/NAME.txt`, the scans'
/// times).
fn odometry_only(cli: &Cli, dir: &Path) -> anyhow::Result<()> {
    use ronet_data::radar_sequence::RadarSequenceDir;
    use ronet_eval::odometry::run_sequence;
    let methods = parse_methods(cli)?;
    if cli.ckpt.is_some() || methods.is_empty() {
        bail!(
            "{}: no ground truth (no poses.txt), so nothing to score: --method NAME[,NAME...] runs \
             the odometry and --out DIR writes the trajectories",
            dir.display()
        );
    }
    if cli.seeds > 1 {
        bail!(
            "{}: no ground truth (no poses.txt), so there are no scores for --seeds to average: \
             leave it out (each method runs once, with the seed of its config)",
            dir.display()
        );
    }
    if methods.contains(&Method::ConstantVelocity) {
        bail!("constant-velocity needs training sequences with ground truth (their mean step)");
    }
    let seq = RadarSequenceDir::open(dir)?;
    let times = seq.read_times()?;
    let calib = seq.read_calib()?;
    let crop = CropConfig::default();
    let config = baseline_config(cli, &[])?;
    let scans = (0..seq.meta.frames)
        .map(|k| {
            let cloud = ronet_data::PointCloud::read_bin(&seq.frame_path(k), &seq.fields)?;
            Ok(ronet_eval::Scan {
                name: format!("{}/{k}", seq.meta.name),
                cloud: crop.apply(&cloud, calib.as_ref()),
                time_s: times[k],
            })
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
    for (method, mut odometer) in methods
        .iter()
        .zip(classical(&methods, std::slice::from_ref(&config))?.0)
    {
        let run = run_sequence(odometer.as_mut(), &seq.meta.name, &scans)?;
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
    print_stdout(&text)?;
    Ok(())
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
            if let Some(split) = cli.split {
                bail!(
                    "--split {}: selects sequences of --data or --ckpt; with --est and --gt every \
                     trajectory given is scored (pass folders holding only those to score)",
                    split.selection().name()
                );
            }
            if cli.seeds > 1 {
                bail!(
                    "--seeds repeats the randomized methods of --method; trajectory files \
                     (--est, --gt) are scored once"
                );
            }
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
        print_stdout(&format!("{}\n", serde_json::to_string_pretty(&json)?))?;
    } else {
        print_stdout(&results_markdown(&rows))?;
    }
    Ok(())
}

fn main() -> ExitCode {
    ronet_model::backend::setup_threads();
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
